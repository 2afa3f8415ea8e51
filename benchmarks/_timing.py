"""Shared timing helper of the benchmark scripts (run them as ``python benchmarks/<script>.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any


def best_of(f: Callable[[], Any], n: int = 3) -> float:
    """The shortest of ``n`` wall-clock timings of ``f()`` [s] (the machine is shared: the minimum is the least noisy)."""
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)
