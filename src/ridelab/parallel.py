"""Independent parts of one command at the same time, in forked worker processes (one per part, the first part here).

`ridelab run` has parts that need none of each other's results: the
estimators' Monte Carlo checks and the simulation with its metrics; the
figures and the CSV. Threads would not help (most of that time is spent holding
Python's interpreter lock); forked processes share the parent's memory
copy-on-write, so a part needs no input copied, only its result sent back
(pickled, through a pipe). Where `os.fork` does not exist (Windows), with one
core, or with `RIDELAB_WORKERS=1` in the environment, the parts run one after
the other in this process, with the same results. While parts run side by side
every process uses one BLAS thread (threadpoolctl).
"""

from __future__ import annotations

import functools
import itertools
import os
import pickle
import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from ridelab.errors import ScenarioError

__all__: list[str] = []  # internal: no public names (see the API reference)

#: Environment variable: the number of processes a command may use (1: everything in this process).
WORKERS_ENV = "RIDELAB_WORKERS"


def workers() -> int:
    """Processes a command may use: `RIDELAB_WORKERS` if set, else the cores (1 without `os.fork`)."""
    if not hasattr(os, "fork"):
        return 1
    value = os.environ.get(WORKERS_ENV, "").strip()
    if value:
        n = int(value) if value.isdigit() else 0
        if n < 1:
            raise ScenarioError(WORKERS_ENV, value, "expected a whole number of processes >= 1 (1: no worker processes)")
        return n
    return os.cpu_count() or 1


def in_parallel(parts: Sequence[Callable[[], Any]]) -> list[Any]:
    """The results of `parts` (functions of no arguments), in order.

    The first part runs in this process, each other in a child forked before it
    starts; a part that raises raises here (after every child has ended). Parts
    must not depend on each other's side effects in memory (a child's changes stay
    in the child); files they write are shared.
    """
    if len(parts) < 2 or workers() < 2:
        return [part() for part in parts]
    from threadpoolctl import threadpool_limits

    # one BLAS thread per process while the parts run side by side (children inherit it): BLAS worker threads in
    # every process oversubscribe the cores (measured: a 1000-point tune 14 s instead of 2.4 s)
    with threadpool_limits(limits=1):
        return _forked(parts)


def _spawn(work: Callable[[], bytes]) -> tuple[int, int]:
    """Fork a child that sends `work()` (bytes) through a pipe and leaves without cleanup handlers: `(pid, read end)`."""
    read_end, write_end = os.pipe()
    with warnings.catch_warnings():
        # Python >= 3.12 warns on a fork while other (here: idle BLAS) threads exist
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:
        os.close(read_end)
        code = 0
        try:
            payload = work()
            with os.fdopen(write_end, "wb") as f:
                f.write(payload)
        except BaseException:  # (the pipe is gone)
            code = 1
        os._exit(code)
    os.close(write_end)
    return pid, read_end


def _collect(children: Sequence[tuple[int, int]]) -> list[bytes]:
    """What each child (`_spawn`) sent, once it has ended (empty: it ended without sending)."""
    received = []
    for pid, read_end in children:
        with os.fdopen(read_end, "rb") as f:
            received.append(f.read())
        os.waitpid(pid, 0)
    return received


def _outcome(part: Callable[[], Any]) -> bytes:
    """`(ok, result or exception)` of one part, pickled: every failure goes back to the parent."""
    try:
        return pickle.dumps((True, part()), protocol=pickle.HIGHEST_PROTOCOL)
    except BaseException as exc:
        try:
            return pickle.dumps((False, exc))
        except Exception:  # an exception that does not pickle
            return pickle.dumps((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


def _taken(parts: Sequence[Callable[[], Any]], tokens: int) -> bytes:
    """`_take`'s list of `(index, ok, result or exception)`, pickled."""
    done = _take(parts, tokens)
    try:
        return pickle.dumps(done, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # a result or an exception that does not pickle
        return pickle.dumps([(i, False, RuntimeError(f"part {i}: its result does not pickle")) for i, _, _ in done])


def _forked(parts: Sequence[Callable[[], Any]]) -> list[Any]:
    sys.stdout.flush()
    sys.stderr.flush()
    children = [_spawn(functools.partial(_outcome, part)) for part in parts[1:]]
    try:
        first = parts[0]()
    finally:
        received = _collect(children)
    results = [first]
    for data in received:
        if not data:
            raise RuntimeError("a worker process ended without a result (killed?)")
        ok, value = pickle.loads(data)
        if not ok:
            raise value
        results.append(value)
    return results


def in_pool(parts: Sequence[Callable[[], Any]]) -> list[Any]:
    """The results of `parts` (functions of no arguments), in order, at most `workers()` at a time: this process
    and `workers() - 1` forked children each take the next part not yet taken (in the order given: put the longest
    first) until none is left.

    For more parts than cores (one compile per kernel): one process per part would run them all at once and slow
    each (measured: 14 kernel compiles on 2 cores, all at once 32.2 s and 62 s of CPU; two at a time 28.6 s and
    56 s). A part that raises raises here (after every child has ended); the rest as `in_parallel`.
    """
    n = min(workers(), len(parts))
    if n < 2:
        return [part() for part in parts]
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _pooled(parts, n)


def _take(parts: Sequence[Callable[[], Any]], tokens: int) -> list[tuple[int, bool, Any]]:
    """Run the parts whose indices this process reads from the pipe `tokens` (one byte each, taken one at a time by
    whoever reads first) until it is empty: `(index, ok, result or exception)`."""
    done: list[tuple[int, bool, Any]] = []
    while token := os.read(tokens, 1):
        i = token[0]
        try:
            done.append((i, True, parts[i]()))
        except Exception as exc:  # every failure goes back to the caller
            done.append((i, False, exc))
    return done


def _pooled(parts: Sequence[Callable[[], Any]], n: int) -> list[Any]:
    if len(parts) > 255:
        raise ValueError(f"in_pool takes at most 255 parts, got {len(parts)}")
    sys.stdout.flush()
    sys.stderr.flush()
    tokens_read, tokens_write = os.pipe()
    os.write(tokens_write, bytes(range(len(parts))))
    os.close(tokens_write)
    children = [_spawn(functools.partial(_taken, parts, tokens_read)) for _ in range(n - 1)]
    try:
        done = _take(parts, tokens_read)
    finally:
        os.close(tokens_read)
        received = _collect(children)
    for data in received:
        if not data:
            raise RuntimeError("a worker process ended without a result (killed?)")
        done.extend(pickle.loads(data))
    by_index = {i: (ok, value) for i, ok, value in done}
    if len(by_index) != len(parts):
        raise RuntimeError("a worker process ended before its parts were done (killed?)")
    for ok, value in by_index.values():
        if not ok:
            raise value
    return [by_index[i][1] for i in range(len(parts))]


def map_parallel(fn: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    """`[fn(x) for x in items]`, the items dealt in contiguous chunks to one process per core (`in_parallel`).

    For many independent evaluations of a few milliseconds each (a tuning sample, a sensor set): one fork per core,
    not per item.
    """
    n = max(1, min(workers(), len(items)))
    bounds = [round(i * len(items) / n) for i in range(n + 1)]
    chunks = [items[a:b] for a, b in itertools.pairwise(bounds)]

    def part(chunk: Sequence[Any]) -> Callable[[], list[Any]]:
        return lambda: [fn(x) for x in chunk]

    return [y for results in in_parallel([part(c) for c in chunks]) for y in results]
