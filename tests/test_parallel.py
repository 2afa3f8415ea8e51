"""ridelab.parallel: parts of a command at once in forked processes, the same results as one after the other."""

from __future__ import annotations

import os

import numpy as np
import pytest

from ridelab.errors import ScenarioError
from ridelab.parallel import WORKERS_ENV, in_parallel, in_pool, map_parallel, workers

fork_only = pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork on this platform")


def _pid_and_sum(n: int) -> tuple[int, float]:
    return os.getpid(), float(np.arange(n).sum())


@fork_only
def test_parts_run_in_their_own_processes_and_return_in_order(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(WORKERS_ENV, "2")
    out = in_parallel([lambda: _pid_and_sum(10), lambda: _pid_and_sum(100), lambda: _pid_and_sum(1000)])
    assert [s for _, s in out] == [45.0, 4950.0, 499500.0]
    pids = [p for p, _ in out]
    assert pids[0] == os.getpid() and len(set(pids)) == 3  # the first here, the others in children


def test_one_worker_runs_everything_here(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(WORKERS_ENV, "1")
    out = in_parallel([lambda: _pid_and_sum(10), lambda: _pid_and_sum(100)])
    assert [p for p, _ in out] == [os.getpid()] * 2 and [s for _, s in out] == [45.0, 4950.0]


@fork_only
def test_a_failing_child_raises_its_error_here(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(WORKERS_ENV, "2")

    def bad() -> None:
        raise ValueError("[road] class = 'Z': expected A..H")

    with pytest.raises(ValueError, match=r"expected A\.\.H"):
        in_parallel([lambda: 1, bad])


@pytest.mark.parametrize("value", ["0", "two", "-1"])
def test_bad_worker_count_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv(WORKERS_ENV, value)
    if not hasattr(os, "fork"):
        assert workers() == 1
        return
    with pytest.raises(ScenarioError, match=f"{WORKERS_ENV} = .{value}."):
        workers()


@pytest.mark.parametrize("n_workers", ["1", "2", "3"])
def test_map_parallel_is_map(monkeypatch: pytest.MonkeyPatch, n_workers: str) -> None:
    monkeypatch.setenv(WORKERS_ENV, n_workers)
    for items in ([], [3], list(range(10))):
        assert map_parallel(lambda x: x * x + 1, items) == [x * x + 1 for x in items]


@fork_only
@pytest.mark.parametrize("n_workers", ["2", "3"])
def test_a_pool_returns_in_order_with_at_most_its_processes(monkeypatch: pytest.MonkeyPatch, n_workers: str) -> None:
    import time

    monkeypatch.setenv(WORKERS_ENV, n_workers)

    def part(n: int) -> tuple[int, float]:
        time.sleep(0.05)  # (long enough that every process takes a part)
        return _pid_and_sum(n)

    sizes = list(range(1, 12))
    out = in_pool([lambda n=n: part(n) for n in sizes])  # type: ignore[misc]
    assert [s for _, s in out] == [float(n * (n - 1) // 2) for n in sizes]
    pids = {p for p, _ in out}
    assert os.getpid() in pids and 2 <= len(pids) <= int(n_workers)  # this process and at most n - 1 children


@fork_only
def test_a_failing_pooled_part_raises_its_error_here_after_the_others(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.setenv(WORKERS_ENV, "2")

    def bad() -> None:
        raise ValueError("[road] class = 'Z': expected A..H")

    def touch(i: int) -> int:
        (tmp_path / f"{i}").write_text("done")
        return i

    with pytest.raises(ValueError, match=r"expected A\.\.H"):
        in_pool([bad, *[lambda i=i: touch(i) for i in range(5)]])  # type: ignore[misc]
    assert sorted(p.name for p in tmp_path.iterdir()) == [str(i) for i in range(5)]  # (every other part ran)


def test_a_pool_of_one_runs_everything_here(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(WORKERS_ENV, "1")
    out = in_pool([lambda: _pid_and_sum(10), lambda: _pid_and_sum(100), lambda: _pid_and_sum(1000)])
    assert [p for p, _ in out] == [os.getpid()] * 3 and [s for _, s in out] == [45.0, 4950.0, 499500.0]
