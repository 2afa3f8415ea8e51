"""The first run after an install against a warm one, and each compiled kernel's cold compile (issue 27).

Makes a fresh virtualenv in a temporary folder and installs this checkout into it (``pip install .``: numba's cache
starts empty, as for a new user). Then, side by side in one run:

1. **Each kernel's cold compile**: for every compiled kernel the second scenario below calls
   (``ridelab.pipeline.kernels_for``), its warm-up alone (``ridelab.pipeline.kernel_warmups``, which compiles that
   kernel and no other) in a fresh process with an empty numba cache (``NUMBA_CACHE_DIR``), timed from the call (the
   scenario's design excluded). Target: each <= 10 s.
2. **First run against warm**, for the built-in paper scenario and for ``benchmarks/data/first_run_limits_faults_mpc.toml``
   (the paper scenario on the nonlinear plant with actuator limits and lag, bump stops and tyre lift-off, a faulty
   body accelerometer and a constrained MPC beside passive, LQG and clipped dLQG): ``ridelab run`` three times, each
   scenario with its own empty numba cache; the first compiles the kernels it calls (side by side in worker processes),
   the next two load them. Prints each run's wall time and the ratio first / best warm. Target: <= 2.

Run: ``python benchmarks/bench_first_run.py [--skip-kernels]`` (several minutes: the install and the compiles).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = {"paper scenario": None, "limits, faults, MPC": ROOT / "benchmarks" / "data" / "first_run_limits_faults_mpc.toml"}
TARGET_RATIO = 2.0
TARGET_COMPILE_S = 10.0
ROAD = ("road_pieces", "road_assemble", "ar1")


def timed(argv: list[str], cwd: Path, env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=cwd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def kernel_names(py: Path, scenario: Path) -> list[str]:
    code = ("import json, ridelab; from ridelab import pipeline; "
            f"print(json.dumps(pipeline.kernels_for(pipeline.design(ridelab.load_scenario({str(scenario)!r})))))")
    out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, check=True).stdout
    return list(json.loads(out.strip().splitlines()[-1]))


def cold_compile(py: Path, scenario: Path, names: list[str], work: Path) -> float:
    """Seconds of one kernel's warm-up alone, in a fresh process with an empty numba cache."""
    code = (
        "import time, ridelab; from ridelab import pipeline\n"
        f"d = pipeline.design(ridelab.load_scenario({str(scenario)!r}))\n"
        f"parts = pipeline.kernel_warmups(d, {names!r})\n"
        "t0 = time.perf_counter()\n"
        "for part in parts: part()\n"
        "print(time.perf_counter() - t0)\n"
    )
    with tempfile.TemporaryDirectory(dir=work) as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, check=True, env=env).stdout
    return float(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-kernels", action="store_true", help="only the first runs")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="ridelab-first-run-") as tmp:
        work = Path(tmp)
        venv = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        py = venv / "bin" / "python"
        t_install = timed([str(py), "-m", "pip", "install", "-q", str(ROOT)], work, dict(os.environ))
        print(f"pip install .  {t_install:6.1f} s\n")
        mpc_case = CASES["limits, faults, MPC"]
        assert mpc_case is not None
        if not args.skip_kernels:
            print(f"each kernel's cold compile, alone (target <= {TARGET_COMPILE_S:g} s):")
            worst = 0.0
            names = kernel_names(py, mpc_case)
            # (the road's two kernels are one warm-up: the second needs the first's pieces)
            groups = [[n for n in names if n in ROAD]] + [[n] for n in names if n not in ROAD]
            for group in (g for g in groups if g):
                name = " + ".join(group)
                t = cold_compile(py, mpc_case, group, work)
                worst = max(worst, t)
                print(f"  {name:32s} {t:6.1f} s  {'ok' if t <= TARGET_COMPILE_S else 'OVER'}")
            print(f"  worst {worst:.1f} s: target {'met' if worst <= TARGET_COMPILE_S else 'NOT met'}\n")
        ridelab = venv / "bin" / "ridelab"
        for case, scenario in CASES.items():
            with tempfile.TemporaryDirectory(dir=work) as cache:
                env = dict(os.environ, NUMBA_CACHE_DIR=cache)
                argv = [str(ridelab), "run", *([str(scenario)] if scenario else []), "--out"]
                runs = [timed([*argv, str(work / f"out{i}")], work, env) for i in range(3)]
            first, warm = runs[0], min(runs[1:])
            print(f"{case}: ridelab run " + ", ".join(f"#{i + 1} {t:.1f} s" for i, t in enumerate(runs)))
            verdict = "met" if first <= TARGET_RATIO * warm else "NOT met"
            print(f"  first / warm = {first / warm:.2f}  (target <= {TARGET_RATIO:g}: {verdict})")


if __name__ == "__main__":
    main()
