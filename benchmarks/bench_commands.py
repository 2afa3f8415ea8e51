"""Wall-clock time of the everyday commands, side by side in one run, as ratios to ``B`` = the wall time of
``python -c "import numpy, scipy.linalg"`` in the same environment (issue 16: ``ridelab run --no-figures`` <= 4 B,
``ridelab run`` <= 6 B, ``ridelab analyze`` <= 3 B; the machine is shared and noisy, so the ratios are what counts).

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

#: (label, argv, target as a multiple of B or None)
COMMANDS = [
    ("B: import numpy, scipy.linalg", [sys.executable, "-c", "import numpy, scipy.linalg"], None),
    ("python -c pass (interpreter start)", [sys.executable, "-c", "pass"], None),
    ("import ridelab.cli (imports alone)", [sys.executable, "-c", "import ridelab.cli"], None),
    ("ridelab --help", ["--help"], None),
    ("ridelab run", ["run"], 6.0),
    ("ridelab run --no-figures", ["run", "--no-figures"], 4.0),
    ("ridelab analyze", ["analyze"], 3.0),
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
                argv = [sys.executable, "-m", "ridelab", *argv, *([] if argv == ["--help"] else ["-o", out])]
                subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # warm the cache
            rows.append((name, wall(argv), target))
    base = rows[0][1]
    print(f"{'command':<40}{'wall [s]':>10}{'/ B':>8}   target")
    for name, t, target in rows:
        verdict = "" if target is None else f"<= {target:g} B: {'met' if t <= target * base else 'NOT met'}"
        print(f"{name:<40}{t:>10.2f}{t / base:>8.1f}   {verdict}")


if __name__ == "__main__":
    main()
