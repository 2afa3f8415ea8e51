"""Calling numba-compiled kernels: compile (or load from numba's cache) once per process, under a lock, and say so
when it compiles.

Used by `ridelab.simulation.kernels.loop` (the closed loop) and `ridelab.roads.kernels` (the road's recursions).
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__: list[str] = []  # internal: no public names (see the API reference)

_COMPILE_LOCK = threading.Lock()
#: Whether this process has said that it compiles (said once).
_ANNOUNCED: list[bool] = []


@dataclass(frozen=True)
class Callee:
    """A compiled function passed to a kernel as a first-class function (a function pointer, not compiled into it).

    Parameters
    ----------
    kernel : numba dispatcher
        The compiled function.
    signature : numba signature
        The signature the kernel calls it with (compiled or loaded before the kernel is).
    """

    kernel: Any
    signature: Any


def _types(args: Sequence[Any]) -> tuple[Any, ...]:
    """The numba types of a kernel's arguments: a `Callee` is a function pointer of its signature."""
    from numba import typeof, types

    return tuple(types.FunctionType(a.signature) if isinstance(a, Callee) else typeof(a) for a in args)


class WarmUpEndError(Exception):
    """Raised by a warm-up (`warm_up`) at the first kernel call it cannot make: what it was to compile is compiled."""


#: The kernels (`KERNELS` keys) this process is warming up (`warm_up`); empty: not a warm-up.
_WARMING: set[str] = set()


def warm_up(names: Sequence[str], part: Callable[[], Any]) -> None:
    """Run `part` only to compile the kernels `names` (keys of `KERNELS`, each writes numba's on-disk cache).

    Every kernel call on the way compiles what it needs of `names`; a kernel (or a function it calls by pointer)
    that is neither named, nor loaded, nor in the on-disk cache ends the warm-up there (`WarmUpEndError`), as does a call
    that needs one: a warm-up never compiles what another warm-up compiles beside it.
    """
    _WARMING.update(names)
    try:
        part()
    except WarmUpEndError:
        pass
    finally:
        _WARMING.clear()


def stand_in(kernel: Any, stub: Any, signature: Any) -> Any:
    """What a kernel passes for a part it never calls: `kernel` itself when it is ready for `signature` (loaded in
    this process or in numba's on-disk cache: a run that calls it compiles it anyway), else `stub`, an empty function
    of the same signature (which then compiles: a fraction of a second to seconds), and `stub` in a warm-up that
    names it (`warm_up`: it compiles what it names). Never called, so the choice changes no number; it saves
    compiling the stub in a run that calls the part somewhere else.
    """
    if _WARMING and _key(stub) in _WARMING:
        return stub
    args = getattr(signature, "args", signature)
    if args in kernel.overloads:
        return kernel
    if args in stub.overloads:  # (the stub already loaded: no look at the cache's index on disk, call after call)
        return stub
    return kernel if _in_cache(kernel, signature, strict=True) else stub


def _key(kernel: Any) -> str:
    """The `KERNELS` key of a compiled kernel (its function's name if it has none)."""
    import importlib

    for key, (module, name) in KERNELS.items():
        mod = sys.modules.get(module) or importlib.import_module(module)
        if getattr(mod, name, None) is kernel:
            return key
    return str(kernel.py_func.__name__)


def _ready(kernel: Any, sig: Any) -> bool:
    """Make `kernel` ready for `sig` in a warm-up: compiled if named, loaded if cached; False if it would compile."""
    args = getattr(sig, "args", sig)
    if args in kernel.overloads:
        return True
    if _key(kernel) in _WARMING or _in_cache(kernel, sig, strict=True):
        kernel.compile(sig)
        return True
    return False


def run_compiled(kernel: Any, args: list[Any]) -> Any:
    """Call a compiled kernel; when it is neither loaded nor in numba's on-disk cache, say that it compiles first.

    The first call in a process compiles (or loads) under a lock, so threads that call the same kernel at once
    (a batch split over the cores, a threaded Dask worker) never race numba's compiler. A `Callee` argument is
    compiled (or loaded) for its signature first and passed as a function pointer.
    """
    callees = [a for a in args if isinstance(a, Callee)]
    sig = _types(args) if callees or _WARMING or not kernel.signatures else None
    if _WARMING:
        with _COMPILE_LOCK:
            ready = [_ready(c.kernel, c.signature) for c in callees]  # (each named one compiled, whatever follows)
            if not (_ready(kernel, sig) and all(ready)):
                raise WarmUpEndError
    if not callees:
        if not kernel.signatures:
            with _COMPILE_LOCK:
                if not kernel.signatures:
                    _compile(kernel, sig)
        return kernel(*args)
    if sig not in kernel.overloads:
        with _COMPILE_LOCK:
            for c in callees:
                if c.signature.args not in c.kernel.overloads:
                    _compile(c.kernel, c.signature)
            if sig not in kernel.overloads:
                _compile(kernel, sig)
    return kernel.overloads[sig].entry_point(*[a.kernel if isinstance(a, Callee) else a for a in args])


def _compile(kernel: Any, sig: Any) -> None:
    """Compile (or load from the cache) one signature, saying so once when it compiles."""
    if not _in_cache(kernel, sig):
        announce(getattr(kernel, "py_func", kernel).__module__)
    kernel.compile(sig)


def announce(module: str = "ridelab.simulation") -> None:
    """Say once per process (and its forked workers) that the compiled kernels are being compiled (the simulation's,
    or the kernel's module's: a road's recursions compile in a second or two)."""
    if not _ANNOUNCED:
        _ANNOUNCED.append(True)
        if module.startswith(("ridelab.simulation", "ridelab.mpc", "ridelab.recorded")):
            sys.stderr.write("ridelab: compiling the simulation kernels (once: ~10 s; 30-40 s with limits, faults or "
                             "MPC; then loaded from cache)\n")  # fmt: skip
        else:
            sys.stderr.write("ridelab: compiling a kernel (once, a few seconds; then loaded from cache)\n")


def _in_cache(kernel: Any, sig: Any, strict: bool = False) -> bool:
    """Whether numba's on-disk cache holds this signature (its index only: the code is loaded once, by the call);
    when numba's internals cannot tell, True (do not announce), or False with `strict`."""
    try:
        cache = kernel._cache
        key = cache._index_key(getattr(sig, "args", sig), kernel.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:  # numba internals moved
        return not strict


#: The compiled kernels a run may call, by name: `(module, function)`, imported (and numba with them) only by
#: `load_cached`.
KERNELS = {
    "linear_steps": ("ridelab.simulation.kernels.linear", "linear_steps"),
    "plant_loop": ("ridelab.simulation.kernels.loop", "plant_loop"),
    "predictive_moves": ("ridelab.simulation.kernels.predictive", "predictive_moves"),
    "no_moves": ("ridelab.simulation.kernels.predictive", "no_moves"),
    "solve_compiled": ("ridelab.mpc.solver", "solve_compiled"),
    "no_solve": ("ridelab.simulation.kernels.predictive", "no_solve"),
    "estimate_update": ("ridelab.simulation.kernels.estimate", "estimate_update"),
    "no_estimate": ("ridelab.simulation.kernels.estimate", "no_estimate"),
    "own_update": ("ridelab.simulation.kernels.covariance", "own_update"),
    "own_predict": ("ridelab.simulation.kernels.covariance", "own_predict"),
    "no_own_filter": ("ridelab.simulation.kernels.covariance", "no_own_filter"),
    "limit_substeps": ("ridelab.simulation.kernels.limits", "limit_substeps"),
    "no_substeps": ("ridelab.simulation.kernels.limits", "no_substeps"),
    "gain_schedule": ("ridelab.simulation.kernels.schedule", "gain_schedule"),
    "road_pieces": ("ridelab.roads.kernels", "road_pieces"),
    "road_assemble": ("ridelab.roads.kernels", "road_assemble"),
    "ar1": ("ridelab.roads.kernels", "ar1"),
    "piece_steps": ("ridelab.roads.kernels", "piece_steps"),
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
