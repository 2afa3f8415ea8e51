"""One analysis over many input files: a folder per file, one summary table, resumable (docs/reference/outputs.md,
"Several files").

Each file's job writes its outputs into `DIR/<file name>/` and returns its summary row and its segment rows; its
outcome is kept in `DIR/.files/<file name>.json` (written atomically after its outputs), so that a run killed part
way resumes with the files not yet done. A file whose job raises a `ScenarioError` gets a row with that one-line
error (any other exception: "internal error" with its type and message) and the others carry on. Local worker
processes by default (`ridelab.parallel.in_pool`: each takes the next file), a Dask scheduler if one is given (as
`ridelab sweep` does). The tables are written at the end, in the order the files were given: `summary.csv` and
`summary.parquet`, and `segments.csv`.
"""

from __future__ import annotations

import csv
import glob
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ridelab.errors import ScenarioError

__all__ = [
    "FileJob",
    "input_files",
    "run_files",
    "segment_rows",
]

#: Where each file's outcome is kept (inside the output folder).
OUTCOMES = ".files"
SUMMARY_CSV = "summary.csv"
SUMMARY_PARQUET = "summary.parquet"
SEGMENTS_CSV = "segments.csv"
#: Files handed to the worker processes at a time (the progress bar moves between batches).
BATCH_PER_WORKER = 4


@dataclass(frozen=True)
class FileJob:
    """What to do with each file.

    Parameters
    ----------
    run : callable
        `run(file, folder) -> (row, segments)`: analyse `file`, write its outputs into `folder` (created by it), and
        return its summary row (column to value) and its segment rows; a module-level function (Dask pickles it).
    columns : tuple of (str, str)
        The summary's columns after `file`, each with its type: `"float64"`, `"string"` or `"bool"`.
    segment_columns : tuple of str
        The segment rows' columns after `file`.
    """

    run: Callable[[Path, Path], tuple[dict[str, Any], list[dict[str, Any]]]]
    columns: tuple[tuple[str, str], ...]
    segment_columns: tuple[str, ...]


def segment_rows(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """The segments table's rows of a profile analysis (`road.json`, or an estimate's `profile`).

    Per IRI segment its `start_m`, `end_m`, `iri_m_per_km` and, with a right path, `iri_right_m_per_km` and
    `mri_m_per_km`.

    Parameters
    ----------
    doc : dict
        The analysis: `iri_segments`, and `right` with `mri_segments` for two paths.

    Returns
    -------
    list of dict
        One row per segment.
    """
    right = doc.get("right")
    rows = []
    for j, s in enumerate(doc["iri_segments"]):
        seg = {"start_m": s["start_m"], "end_m": s["end_m"], "iri_m_per_km": s["iri_m_per_km"]}
        if right is not None:
            seg.update(iri_right_m_per_km=right["iri_segments"][j]["iri_m_per_km"],
                       mri_m_per_km=doc["mri_segments"][j]["mri_m_per_km"])  # fmt: skip
        rows.append(seg)
    return rows


def input_files(specs: Sequence[str], what: str = "profile") -> list[Path]:
    """The files named by `specs` (files, glob patterns, folders), in the order given, each once.

    A folder gives each file in it, by name, hidden ones left out.

    Parameters
    ----------
    specs : sequence of str
        Paths, patterns or folders.
    what : str
        The argument's name in errors.

    Returns
    -------
    list of Path
        The files.

    Raises
    ------
    ScenarioError
        A spec that names no file.
    """
    out: list[Path] = []
    for spec in specs:
        p = Path(spec)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and not q.name.startswith("."))
        elif p.is_file():
            found = [p]
        elif glob.has_magic(spec):
            found = sorted(Path(q) for q in glob.glob(spec) if Path(q).is_file())
        else:
            found = []
        if not found:
            raise ScenarioError(what, spec, "an existing file, a folder of files or a pattern that matches files")
        out.extend(q for q in found if q not in out)
    return out


def folder_names(files: Sequence[Path]) -> list[str]:
    """Each file's output folder name: its file name, `-2`, `-3`, ... after a name already taken."""
    names: list[str] = []
    for f in files:
        base, k = f.name, 1
        name = base
        while name in names:
            k += 1
            name = f"{base}-{k}"
        names.append(name)
    return names


def _strict(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _outcome(job: FileJob, file: Path, folder: Path, store: Path) -> dict[str, Any]:
    """Run one file's job and keep its outcome (the row, the segments or its one-line error)."""
    try:
        row, segments = job.run(file, folder)
        outcome = {"file": str(file), "row": row, "segments": segments, "error": None}
    except ScenarioError as exc:
        outcome = {"file": str(file), "row": {}, "segments": [], "error": f"{exc.key} = {exc.value!r}: {exc.allowed}"}
    except Exception as exc:  # (a file that breaks the analysis must not stop the others: its row says what broke)
        text = " ".join(f"{type(exc).__name__}: {exc}".split())
        outcome = {"file": str(file), "row": {}, "segments": [], "error": f"internal error on {file}: {text}"}
    tmp = store.with_name(f".{store.name}.tmp")
    tmp.write_text(json.dumps(outcome, default=_strict, allow_nan=False), encoding="utf-8")
    os.replace(tmp, store)  # atomic: a killed run keeps whole outcomes only
    return outcome


def _kept(store: Path, file: Path) -> dict[str, Any] | None:
    """A kept outcome of `file` (None: none, or another file's of the same name)."""
    if not store.is_file():
        return None
    outcome = json.loads(store.read_text(encoding="utf-8"))
    return outcome if outcome.get("file") == str(file) else None


def run_files(
    files: Sequence[Path],
    out: Path,
    job: FileJob,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    stop_after: int | None = None,
) -> list[dict[str, Any]]:
    """Run `job` on every file not yet done in `out` and write the tables (module docstring).

    Parameters
    ----------
    files : sequence of Path
        The inputs (`input_files`).
    out : Path
        The output folder (created; kept outcomes are reused).
    job : FileJob
        The analysis.
    scheduler : str or None
        A Dask scheduler address; None: local worker processes.
    progress : callable or None
        Called with (files done, files in all) as they finish.
    stop_after : int or None
        Stop after this many new files, as an interruption would (resume later); the tables are not written.

    Returns
    -------
    list of dict
        Each file's summary row (`file`, the job's columns, `error`), in the order given.
    """
    from ridelab.parallel import in_pool, workers

    out.mkdir(parents=True, exist_ok=True)
    (out / OUTCOMES).mkdir(exist_ok=True)
    names = folder_names(files)
    stores = [out / OUTCOMES / f"{n}.json" for n in names]
    outcomes: list[dict[str, Any] | None] = [_kept(s, f) for s, f in zip(stores, files, strict=True)]
    todo = [i for i, o in enumerate(outcomes) if o is None]
    if stop_after is not None:
        todo = todo[:stop_after]
    done = len(files) - sum(o is None for o in outcomes)
    if progress is not None:
        progress(done, len(files))
    client = None
    if scheduler is not None:
        from distributed import Client

        client = Client(scheduler)
    try:
        step = max(1, BATCH_PER_WORKER * workers())
        for a in range(0, len(todo), step):
            block = todo[a : a + step]
            if client is None:
                results = in_pool([_part(job, files[i], out / names[i], stores[i]) for i in block])
            else:
                futures = client.map(_outcome, [job] * len(block), [files[i] for i in block],
                                     [out / names[i] for i in block], [stores[i] for i in block], pure=False)  # fmt: skip
                results = client.gather(futures)
            for i, r in zip(block, results, strict=True):
                outcomes[i] = r
            done += len(block)
            if progress is not None:
                progress(done, len(files))
    finally:
        if client is not None:
            client.close()
    if stop_after is not None and any(o is None for o in outcomes):
        return []
    rows = [_summary_row(job, o) for o in outcomes if o is not None]
    _write_tables(out, job, rows, [o for o in outcomes if o is not None])
    return rows


def _part(job: FileJob, file: Path, folder: Path, store: Path) -> Callable[[], dict[str, Any]]:
    return lambda: _outcome(job, file, folder, store)


def _summary_row(job: FileJob, outcome: dict[str, Any]) -> dict[str, Any]:
    row = outcome["row"]
    return {"file": outcome["file"], **{c: row.get(c) for c, _ in job.columns}, "error": outcome["error"]}


def _write_tables(out: Path, job: FileJob, rows: list[dict[str, Any]], outcomes: list[dict[str, Any]]) -> None:
    """`summary.csv`, `summary.parquet` and `segments.csv`, each written whole then moved into place."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = ["file", *(c for c, _ in job.columns), "error"]
    arrow = {"float64": pa.float64(), "string": pa.string(), "bool": pa.bool_()}
    types = {"file": pa.string(), "error": pa.string(), **{c: arrow[t] for c, t in job.columns}}
    table = pa.Table.from_pylist(rows, schema=pa.schema([(n, types[n]) for n in names]))
    _atomic(out / SUMMARY_PARQUET, lambda p: pq.write_table(table, p))
    _atomic(out / SUMMARY_CSV, lambda p: _csv(p, names, rows))
    seg_names = ["file", *job.segment_columns]
    segs = [{"file": o["file"], **s} for o in outcomes for s in o["segments"]]
    _atomic(out / SEGMENTS_CSV, lambda p: _csv(p, seg_names, segs))


def _csv(path: Path, names: list[str], rows: list[dict[str, Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for r in rows:
            w.writerow(["" if r.get(n) is None else (f"{r[n]:.9g}" if isinstance(r[n], float) else r[n]) for n in names])


def _atomic(path: Path, write: Callable[[Path], None]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)
