"""The first ``ridelab run`` after an install against a warm one (issue 16: first run <= 2x a warm run).

Makes a fresh virtualenv in a temporary folder, installs this checkout into it (``pip install .``: numba's cache
starts empty, as for a new user), then times ``ridelab run`` (the built-in paper scenario, with its figures) three
times: the first run compiles the kernels it calls (or loads them), the next two load them from numba's cache.
Prints the install time, each run's wall time and the ratio first / best warm. Run:
``python benchmarks/bench_first_run.py`` (a few minutes: the install and the compile).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = 2.0


def timed(argv: list[str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="ridelab-first-run-") as tmp:
        work = Path(tmp)
        venv = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        py = venv / "bin" / "python"
        t_install = timed([str(py), "-m", "pip", "install", "-q", str(ROOT)], work)
        ridelab = venv / "bin" / "ridelab"
        runs = [timed([str(ridelab), "run", "--out", str(work / f"out{i}")], work) for i in range(3)]
    first, warm = runs[0], min(runs[1:])
    print(f"pip install .                     {t_install:8.1f} s")
    for i, t in enumerate(runs):
        print(f"ridelab run #{i + 1} ({'cold cache' if i == 0 else 'warm cache'})     {t:8.1f} s")
    verdict = "met" if first <= TARGET * warm else "NOT met"
    print(f"first / warm = {first / warm:.1f}  (target <= {TARGET:g}: {verdict})")


if __name__ == "__main__":
    main()
