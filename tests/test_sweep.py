"""Sweeps (issue 8): specification, exact evaluation, incremental Parquet, resume after an interruption, Dask."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ridelab.control.exact import exact_change_pct
from ridelab.control.scenario import design
from ridelab.errors import ScenarioError
from ridelab.scenario.files import parse_scenario
from ridelab.studies.sweep import evaluate_point, load_sweep, run_sweep

BASE = '[simulation]\ncontrollers = ["passive", "lqr", "lqg"]\n'


def _files(tmp: Path, sweep: str) -> Path:
    (tmp / "base.toml").write_text(BASE, encoding="utf-8")
    p = tmp / "sweep.toml"
    p.write_text('scenario = "base.toml"\n' + sweep, encoding="utf-8")
    return p


GRID = """method = "grid"
[parameters]
"road.speed_kmh" = [20.0, 30.0, 40.0]
"lqr.force" = { min = 3e-4, max = 3e-3, log = true, num = 4 }
"""


def test_grid_points_and_values_equal_a_direct_evaluation(tmp_path: Path) -> None:
    spec = load_sweep(_files(tmp_path, GRID))
    pts = spec.assignments()
    assert len(pts) == 12 and pts[0] == {"road.speed_kmh": 20.0, "lqr.force": pytest.approx(3e-4)}
    table = run_sweep(spec, tmp_path / "out")
    rows = table.to_pylist()
    assert [r["point"] for r in rows] == list(range(12))
    r = rows[5]
    d = design(parse_scenario({"simulation": {"controllers": ["passive", "lqr", "lqg"]},
                               "road": {"speed_kmh": r["road.speed_kmh"]}, "lqr": {"force": r["lqr.force"]}}))  # fmt: skip
    assert r["lqg.change_pct_exact.body_acc"] == pytest.approx(exact_change_pct(d, d.controllers["lqg"])["body_acc"], rel=1e-12)
    assert r["passive.disk_margin"] is None and 0 < r["lqr.disk_margin"] < 2 and r["error"] is None


def test_random_and_sobol_are_seeded(tmp_path: Path) -> None:
    for method in ("random", "sobol"):
        text = f'method = "{method}"\npoints = 5\nseed = 3\n[parameters]\n"road.speed_kmh" = {{ min = 10.0, max = 60.0 }}\n'
        text += '"kalman.sensors" = [["body_acc"], ["body_acc", "susp_front"]]\n'
        a = load_sweep(_files(tmp_path, text)).assignments()
        b = load_sweep(_files(tmp_path, text)).assignments()
        assert a == b and len(a) == 5
        assert all(10.0 <= p["road.speed_kmh"] < 60.0 for p in a)
        assert {p["kalman.sensors"] for p in a} <= {("body_acc",), ("body_acc", "susp_front")}


def test_a_bad_point_is_a_row_with_its_error(tmp_path: Path) -> None:
    spec = load_sweep(_files(tmp_path, 'method = "grid"\n[parameters]\n"road.speed_kmh" = [-5.0, 30.0]\n'))
    rows = run_sweep(spec, tmp_path / "out").to_pylist()
    assert rows[0]["error"] == "road.speed_kmh = -5.0: must be greater than 0 (km/h)"
    assert rows[0]["lqg.rms_exact.body_acc"] is None and rows[1]["error"] is None


def test_interrupted_sweep_resumes_without_loss(tmp_path: Path) -> None:
    spec = load_sweep(_files(tmp_path, GRID))
    whole = run_sweep(spec, tmp_path / "whole")
    part = tmp_path / "part"
    run_sweep(spec, part, chunk=4, stop_after=5)  # interrupted after 5 points (parts of 4 and 1)
    assert len(list(part.glob("part-*.parquet"))) == 2
    resumed = run_sweep(spec, part, chunk=4)
    assert resumed.to_pylist() == whole.to_pylist()


def test_killed_process_resumes(tmp_path: Path) -> None:
    # the real thing: kill the command line mid-way (SIGKILL, no clean-up), resume, compare
    sweep = _files(tmp_path, GRID.replace("num = 4", "num = 10"))  # 30 points, parts of 8
    out = tmp_path / "killed"
    exe = Path(sys.executable).with_name("ridelab")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "ridelab"]
    proc = subprocess.Popen([*cmd, "sweep", str(sweep), "--out", str(out), "--no-figures"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list((out / "sweep.parquet").glob("part-*.parquet")):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    parts = sorted((out / "sweep.parquet").glob("part-*.parquet"))
    assert parts  # something was written, and only whole parts
    spec = load_sweep(sweep)
    resumed = run_sweep(spec, out / "sweep.parquet")
    assert resumed.num_rows == 30
    assert resumed.to_pylist() == run_sweep(spec, tmp_path / "fresh").to_pylist()


def test_dask_cluster_gives_the_same_table(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    spec = load_sweep(_files(tmp_path, GRID))
    local = run_sweep(spec, tmp_path / "local")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        remote = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert remote.to_pylist() == local.to_pylist()


@pytest.mark.parametrize(
    ("text", "key", "allowed"),
    [
        ('colour = 1\n[parameters]\n"road.seed" = [1]\n', "colour", "unknown key"),
        ('method = "lhs"\n[parameters]\n"road.seed" = [1]\n', "method", "grid, random, sobol"),
        ("[parameters]\n", "parameters", "at least one dotted scenario key"),
        ('[parameters]\n"lqr.force" = { min = 1.0, max = 0.5, num = 3 }\n', "parameters.lqr.force.max", "must be > min"),
        ('[parameters]\n"lqr.force" = { min = 1e-4, max = 1e-3 }\n', "parameters.lqr.force.num", "num = an integer >= 2"),
        ('evaluate = "guess"\n[parameters]\n"road.seed" = [1]\n', "evaluate", "exact, simulate"),
    ],
)
def test_bad_sweep_files(tmp_path: Path, text: str, key: str, allowed: str) -> None:
    with pytest.raises(ScenarioError) as err:
        load_sweep(_files(tmp_path, text))
    assert str(err.value).startswith(f"{key} = ") and allowed in str(err.value)


def test_evaluate_point_by_simulation() -> None:
    row = evaluate_point(
        {"simulation": {"controllers": ["passive", "lqg"], "duration": 3.0, "discard": 1.0}, "validation": {"enabled": False}},
        {"road.seed": 2}, "simulate", 0,
    )  # fmt: skip
    assert row["error"] is None and row["lqg.rms.body_acc"] > 0 and "lqg.change_pct.body_acc" in row
    # the same numbers as `ridelab run` of that point (its simulation, without the Monte Carlo checks)
    from ridelab.pipeline import run
    from ridelab.scenario.files import parse_scenario

    m = run(parse_scenario({
        "simulation": {"controllers": ["passive", "lqg"], "duration": 3.0, "discard": 1.0}, "validation": {"enabled": False},
        "road": {"seed": 2},
    })).metrics["controllers"]  # fmt: skip
    for s in ("body_acc", "susp_front", "tyre_rear"):
        assert row[f"lqg.rms.{s}"] == m["lqg"]["rms"][s] and row[f"lqg.change_pct.{s}"] == m["lqg"]["change_pct"][s]
        assert row[f"passive.rms.{s}"] == m["passive"]["rms"][s] and row[f"passive.change_pct.{s}"] == 0.0


def test_exact_points_of_a_deterministic_road_say_why_they_have_no_values() -> None:
    base = {"road": {"kind": "bump", "height": 0.05, "length": 2.0}, "plant": {"road_input": "held"},
            "simulation": {"controllers": ["passive", "lqr"]}}  # fmt: skip
    row = evaluate_point(base, {"road.height": 0.1}, "exact", 0)
    assert row["error"] is not None and "exact statistics do not apply" in row["error"]
    assert "lqr.rms_exact.body_acc" not in row
