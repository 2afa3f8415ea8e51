"""`ridelab road` at the size of a road agency's survey (issue 29): one 100 km profile at 0.25 m spacing (400 000
samples: reading, ISO 8608, IRI per 100 m, road.json; target <= 10 s), and many such files on the worker processes
against the time of one file per core (target: <= 2x, i.e. the files' time / (files / workers x one file's time)).

Each profile is a rough road with a grade and an altitude, written as headerless whitespace text (a profiler's
export). Both runs are the command itself (`ridelab road`, figures off), measured side by side in this process.

Run: ``python benchmarks/bench_road.py [--km 100] [--files 100] [--workers 2]`` (about 2 min per 100 files of 100 km
on two cores).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from ridelab.cli import app


def write_profile(path: Path, km: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(km * 4000) + 1
    x = 0.25 * np.arange(n)
    h = np.cumsum(np.cumsum(rng.standard_normal(n)) * 2e-4)
    np.savetxt(path, np.column_stack([x, 412.0 + 0.02 * x + h - h.mean()]), fmt="%.3f %.5f")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--km", type=float, default=100.0, help="each profile's length [km]")
    ap.add_argument("--files", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    runner = CliRunner()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "survey"
        folder.mkdir()
        first = folder / "p000.txt"
        write_profile(first, args.km, 0)
        for i in range(1, args.files):  # (the same road under other names: writing 100 fresh ones takes longer than the run)
            os.link(first, folder / f"p{i:03d}.txt")
        os.environ["RIDELAB_WORKERS"] = "1"
        runner.invoke(app, ["road", str(first), "--out", str(Path(tmp) / "warm"), "--no-figures"])  # (the IRI kernel)
        t0 = time.perf_counter()
        res = runner.invoke(app, ["road", str(first), "--out", str(Path(tmp) / "one"), "--no-figures"])
        one = time.perf_counter() - t0
        assert res.exit_code == 0, res.output
        os.environ["RIDELAB_WORKERS"] = str(args.workers)
        t0 = time.perf_counter()
        res = runner.invoke(app, ["road", str(folder), "--out", str(Path(tmp) / "many"), "--no-figures"])
        many = time.perf_counter() - t0
        assert res.exit_code == 0 and "(0 with an error" in res.output, res.output
    n = int(args.km * 4000) + 1
    print(f"one profile of {args.km:g} km ({n} samples): {one:.2f} s (target <= 10 s: "
          f"{'met' if one <= 10 else 'NOT met'})")
    ideal = args.files / args.workers * one
    print(f"{args.files} profiles on {args.workers} workers: {many:.1f} s; one file per core would take {ideal:.1f} s: "
          f"ratio {many / ideal:.2f} (target <= 2: {'met' if many / ideal <= 2 else 'NOT met'})")


if __name__ == "__main__":
    main()
