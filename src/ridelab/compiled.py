"""Calling numba-compiled kernels: compile (or load from numba's cache) once per process, under a lock, and say so
when it compiles.

Used by `ridelab.simulation.kernels.loop` (the closed loop) and `ridelab.roads.kernels` (the road's recursions).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from typing import Any

__all__: list[str] = []  # internal: no public names (see the API reference)

_COMPILE_LOCK = threading.Lock()
#: Whether this process has said that it compiles (said once).
_ANNOUNCED: list[bool] = []


def run_compiled(kernel: Any, args: list[Any]) -> Any:
    """Call a compiled kernel; when it is neither loaded nor in numba's on-disk cache, say that it compiles first.

    The first call in a process compiles (or loads) under a lock, so threads that call the same kernel at once
    (a batch split over the cores, a threaded Dask worker) never race numba's compiler.
    """
    if not kernel.signatures:
        with _COMPILE_LOCK:
            if not kernel.signatures:
                if not _in_cache(kernel, args):
                    announce()
                from numba import typeof

                kernel.compile(tuple(typeof(a) for a in args))
    return kernel(*args)


def announce() -> None:
    """Say once per process (and its forked workers) that the compiled kernels are being compiled."""
    if not _ANNOUNCED:
        _ANNOUNCED.append(True)
        sys.stderr.write("ridelab: compiling the simulation kernels (once: ~10 s, up to a minute with limits, faults "
                         "or MPC; then loaded from cache)\n")


def _in_cache(kernel: Any, args: list[Any]) -> bool:
    """Whether numba's on-disk cache holds this signature (its index only: the code is loaded once, by the call)."""
    from numba import typeof

    try:
        sig = tuple(typeof(a) for a in args)
        cache = kernel._cache
        key = cache._index_key(sig, kernel.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # numba internals moved: just do not announce
        return True


#: The compiled kernels a run may call, by name: `(module, function)`, imported (and numba with them) only by
#: `load_cached`.
KERNELS = {
    "linear_steps": ("ridelab.simulation.kernels.linear", "linear_steps"),
    "plant_loop": ("ridelab.simulation.kernels.loop", "plant_loop"),
    "gain_schedule": ("ridelab.simulation.kernels.loop", "gain_schedule"),
    "road_pieces": ("ridelab.roads.kernels", "road_pieces"),
    "road_assemble": ("ridelab.roads.kernels", "road_assemble"),
    "ar1": ("ridelab.roads.kernels", "ar1"),
}


def load_cached(names: Sequence[str]) -> list[str]:
    """Load every signature of the kernels `names` (keys of `KERNELS`) that numba's on-disk cache holds into
    this process (before forking workers, which then share them); returns the names with none there yet (all of
    them: a cold cache).
    """
    import importlib

    missing = []
    with _COMPILE_LOCK:
        for k in names:
            module, name = KERNELS[k]
            kernel = getattr(importlib.import_module(module), name)
            sigs = _cached_signatures(kernel)
            if not (sigs or kernel.signatures):
                missing.append(k)
            for sig in sigs:
                if sig not in kernel.signatures:
                    kernel.compile(sig)  # (found in the cache: loaded, not compiled)
    return missing


def _cached_signatures(kernel: Any) -> list[Any]:
    """The signatures of `kernel` in numba's on-disk cache for this machine's code generator (none if unknown)."""
    try:
        cache = kernel._cache
        magic = kernel.targetctx.codegen().magic_tuple()
        return [key[0] for key in cache._cache_file._load_index() if key[1] == magic]
    except Exception:  # numba internals moved: load nothing ahead
        return []
