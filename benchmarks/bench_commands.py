"""Wall-clock time of the everyday commands, side by side in one run (issue 8: ``ridelab run`` < 2 s, ``ridelab
analyze`` < 1 s on the 2-core machine with a warm cache).

Each command runs as a fresh process (what a user waits for: interpreter start, imports, loading the compiled
kernels from numba's cache, the work, writing the files); the best of three is kept (the machine is shared).
The first call compiles the kernels if the cache is cold and is not counted. Run:
``python benchmarks/bench_commands.py``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time

COMMANDS = [
    ("python -c pass (interpreter start)", [sys.executable, "-c", "pass"], None),
    ("import ridelab.cli (imports alone)", [sys.executable, "-c", "import ridelab.cli"], None),
    ("ridelab run", ["run"], 2.0),
    ("ridelab run --no-figures", ["run", "--no-figures"], None),
    ("ridelab analyze", ["analyze"], 1.0),
    ("ridelab analyze --no-figures", ["analyze", "--no-figures"], None),
]


def wall(argv: list[str], n: int = 3) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    with tempfile.TemporaryDirectory() as out:
        rows = []
        for name, argv, target in COMMANDS:
            if argv[0] != sys.executable:
                argv = [sys.executable, "-m", "ridelab", *argv, "-o", out]
                subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # warm the cache
            rows.append((name, wall(argv), target))
    print(f"{'command':<40}{'wall [s]':>10}   target")
    for name, t, target in rows:
        verdict = "" if target is None else f"< {target:g} s: {'met' if t < target else 'NOT met'}"
        print(f"{name:<40}{t:>10.2f}   {verdict}")


if __name__ == "__main__":
    main()
