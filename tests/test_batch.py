"""Many files at once: a folder per file, the summary and segment tables, workers, Dask, resuming, bad files
(ridelab.studies.batch; docs/reference/outputs.md, "Several files")."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app
from ridelab.studies import batch, road_files

runner = CliRunner()


def _profiles(folder: Path) -> list[Path]:
    """Three good profiles (one with two wheel paths) and one that is not a profile."""
    folder.mkdir()
    rng = np.random.default_rng(5)
    paths = []
    for k in range(3):
        x = 0.25 * np.arange(1600)
        h = np.cumsum(np.cumsum(rng.standard_normal(x.size)) * (1 + k) * 1e-4)
        cols = [x, h] if k != 1 else [x, h, 0.8 * h + 1e-3 * rng.standard_normal(x.size)]
        p = folder / f"road{k}.txt"
        np.savetxt(p, np.column_stack(cols), fmt="%.6f")
        paths.append(p)
    bad = folder / "notes.txt"
    bad.write_text("measured on a sunny day\n")
    paths.insert(2, bad)
    return paths


def _tables(out: Path) -> tuple[str, str]:
    return (out / batch.SUMMARY_CSV).read_text(), (out / batch.SEGMENTS_CSV).read_text()


def test_inputs_are_files_globs_and_folders_each_once(tmp_path: Path) -> None:
    paths = _profiles(tmp_path / "p")
    got = batch.input_files([str(paths[0]), str(tmp_path / "p" / "road*.txt"), str(tmp_path / "p")])
    assert got[0] == paths[0] and sorted(got) == sorted(paths) and len(got) == len(set(got))
    with pytest.raises(Exception, match="an existing file, a folder"):
        batch.input_files([str(tmp_path / "none*.txt")])
    assert batch.folder_names([Path("a/x.csv"), Path("b/x.csv"), Path("c/y.csv")]) == ["x.csv", "x.csv-2", "y.csv"]


def test_the_summary_has_every_file_a_bad_one_with_its_error(tmp_path: Path) -> None:
    paths = _profiles(tmp_path / "p")
    rows = batch.run_files(paths, tmp_path / "o", road_files.road_job(figures=False))
    assert [r["file"] for r in rows] == [str(p) for p in paths]  # (in the order given)
    bad = rows[2]
    assert bad["error"].startswith("road.profile = ") and "no line of numbers" in bad["error"] and bad["iri_m_per_km"] is None
    for r, p in zip(rows, paths, strict=True):
        if r["error"] is None:  # each good file's row is its own road.json
            doc = json.loads((tmp_path / "o" / p.name / "road.json").read_text())
            assert r["iri_m_per_km"] == doc["iri_m_per_km"] and r["iso_class"] == doc["iso8608"]["iso_class"]
    two = rows[1]
    assert two["mri_m_per_km"] == pytest.approx(0.5 * (two["iri_m_per_km"] + two["iri_right_m_per_km"]), rel=1e-12)
    doc2 = json.loads((tmp_path / "o" / paths[1].name / "road.json").read_text())
    conforms(doc2, "road")  # (the MRI keys in the schema)
    assert [s["mri_m_per_km"] for s in doc2["mri_segments"]] == pytest.approx(
        [0.5 * (a["iri_m_per_km"] + b["iri_m_per_km"]) for a, b in zip(doc2["iri_segments"], doc2["right"]["iri_segments"],
                                                                       strict=True)], rel=1e-12)  # fmt: skip
    assert rows[0]["mri_m_per_km"] is None and not (tmp_path / "o" / "notes.txt").exists()
    import pyarrow.parquet as pq

    table = pq.read_table(tmp_path / "o" / batch.SUMMARY_PARQUET)
    assert table.column_names[0] == "file" and table.column_names[-1] == "error" and table.num_rows == 4
    with (tmp_path / "o" / batch.SEGMENTS_CSV).open() as fh:
        segs = list(csv.DictReader(fh))
    assert {s["file"] for s in segs} == {str(p) for p in paths if p.name != "notes.txt"}
    mine = [s for s in segs if s["file"] == str(paths[1])]
    assert len(mine) == 4 and all(float(s["mri_m_per_km"]) > 0 for s in mine)  # (400 m in segments of 100 m)


def _breaks(file: Path, folder: Path) -> tuple[dict, list]:  # type: ignore[type-arg]
    if "1" in file.name:
        raise ZeroDivisionError("a bug\non two lines")
    return {"length_m": 1.0}, []


def test_a_file_that_breaks_the_analysis_does_not_stop_the_others(tmp_path: Path) -> None:
    paths = _profiles(tmp_path / "p")
    job = batch.FileJob(run=_breaks, columns=(("length_m", "float64"),), segment_columns=())
    rows = batch.run_files(paths, tmp_path / "o", job)
    assert rows[1]["error"] == f"internal error on {paths[1]}: ZeroDivisionError: a bug on two lines"
    assert [r["length_m"] for r in rows] == [1.0, None, 1.0, 1.0]


def test_two_workers_and_one_process_give_the_same_tables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    paths = _profiles(tmp_path / "p")
    monkeypatch.setenv("RIDELAB_WORKERS", "1")
    batch.run_files(paths, tmp_path / "one", road_files.road_job(figures=False))
    monkeypatch.setenv("RIDELAB_WORKERS", "2")
    batch.run_files(paths, tmp_path / "two", road_files.road_job(figures=False))
    assert _tables(tmp_path / "one") == _tables(tmp_path / "two")


def test_a_killed_run_resumes_to_the_same_tables(tmp_path: Path) -> None:
    paths = _profiles(tmp_path / "p")
    job = road_files.road_job(figures=False)
    assert batch.run_files(paths, tmp_path / "o", job, stop_after=2) == []  # (killed after two files)
    assert not (tmp_path / "o" / batch.SUMMARY_CSV).exists()
    kept = sorted(p.name for p in (tmp_path / "o" / batch.OUTCOMES).iterdir())
    assert kept == ["road0.txt.json", "road1.txt.json"]
    seen: list[tuple[int, int]] = []
    batch.run_files(paths, tmp_path / "o", job, progress=lambda d, n: seen.append((d, n)))
    assert seen[0] == (2, 4) and seen[-1] == (4, 4)  # (the resumed run starts from the two done)
    batch.run_files(paths, tmp_path / "fresh", job)
    assert _tables(tmp_path / "o") == _tables(tmp_path / "fresh")


def test_a_dask_cluster_gives_the_same_tables(tmp_path: Path) -> None:
    import pickle

    from ridelab.scenario.files import parse_scenario
    from ridelab.studies import log_files

    distributed = pytest.importorskip("distributed")
    for job in (road_files.road_job(), log_files.estimate_job(parse_scenario({}))):  # (what a cluster's processes get)
        again = pickle.loads(pickle.dumps(job))
        assert again.columns == job.columns and again.run.keywords.keys() == job.run.keywords.keys()  # type: ignore[attr-defined]
    paths = _profiles(tmp_path / "p")
    batch.run_files(paths, tmp_path / "local", road_files.road_job(figures=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        batch.run_files(paths, tmp_path / "dask", road_files.road_job(figures=False), scheduler=cluster.scheduler_address)
    assert _tables(tmp_path / "local") == _tables(tmp_path / "dask")


def test_road_command_on_a_folder(tmp_path: Path) -> None:
    paths = _profiles(tmp_path / "p")
    res = runner.invoke(app, ["road", str(tmp_path / "p"), "--out", str(tmp_path / "o"), "--no-figures"])
    assert res.exit_code == 0, res.output
    assert "4 profiles (1 with an error" in res.output and f"{paths[2]}: road.profile" in res.output
    assert (tmp_path / "o" / "road0.txt" / "road.json").is_file() and (tmp_path / "o" / batch.SUMMARY_PARQUET).is_file()
    res = runner.invoke(app, ["road", str(tmp_path / "nothing*.csv"), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1 and "a pattern that matches files" in res.stderr
