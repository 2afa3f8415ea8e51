"""The fast exact log filter against the dense one, side by side (issue 28): what each costs per sample, on a complete
log and on one with the gaps real logs have, and why.

The paper's half car at 500 Hz on class E at 30 km/h (ridelab's own truth: ``ridelab.recorded.synthetic.simulated_log``,
six sensors, 465 dynamic states): 40 s complete, and the same log with 1 % empty cells, 0.5 % lost rows and a 0.2 s
dropout. For each: the dense kernel's log-likelihood pass (``ridelab.recorded.estimation.log_likelihood``) and the fast filter's
(``ridelab.recorded.estimation.forward``, ``keep=False``; its steady solution and dense start included), the better
of two runs each, their agreement, and the rank of the covariance's deviation from the steady one. Also: the steady
solution's time and the closed loop's slowest modes (how long a deviation lives).

Run: ``python benchmarks/bench_log_filter.py``
"""

from __future__ import annotations

import time

import numpy as np

from ridelab.recorded.estimation import forward, log_likelihood
from ridelab.recorded.logs import Log
from ridelab.recorded.model import log_model
from ridelab.recorded.steady import _dense_dynamics, steady_filter
from ridelab.recorded.synthetic import simulated_log
from ridelab.scenario.files import parse_scenario

H_S = 0.002
SECONDS = 40.0


def drive() -> tuple:  # type: ignore[type-arg]
    log, drawn = simulated_log(parse_scenario({}), 1.0 / H_S, SECONDS, seed=1)
    sensors = tuple(drawn.kalman.sensors)
    Y = np.column_stack([log.sensors[s] for s in sensors])
    rng = np.random.default_rng(1)
    gaps = Y.copy()
    gaps[rng.random(Y.shape) < 0.01] = np.nan
    gaps[rng.random(Y.shape[0]) < 0.005] = np.nan
    a = Y.shape[0] // 4
    gaps[a : a + 100] = np.nan
    m = log_model(drawn.car(), drawn.road.spec(), log.speed, H_S, sensors, drawn.kalman.resolved_noise_std())
    return m, sensors, Y, gaps, log.speed


def as_log(Y: np.ndarray, sensors: tuple[str, ...], speed: float) -> Log:
    return Log(file="bench", t=np.arange(Y.shape[0]) * H_S, period=H_S, sensors={s: Y[:, i] for i, s in enumerate(sensors)},
               forces=np.zeros((Y.shape[0], 2)), speed=speed, lost_rows=0)  # fmt: skip


def main() -> None:
    m, sensors, Y, gaps, speed = drive()
    t0 = time.perf_counter()
    st = steady_filter(m)
    t_steady = time.perf_counter() - t0
    nd = m.n_dynamic
    F, _Q = _dense_dynamics(m, st.scale)
    H = m.H[:, :nd] * st.scale[None, :]
    K = st.PHt @ np.linalg.inv(st.S_bar)
    mod = np.sort(np.abs(np.linalg.eigvals(F - F @ K @ H)))[::-1]
    print(f"{nd} dynamic states, {len(sensors)} sensors, {H_S * 1e3:g} ms; steady solution {t_steady:.2f} s "
          f"({st.iterations} doublings, residual {st.residual:.1g})")  # fmt: skip
    print(f"closed loop's slowest modes (modulus per sample): {', '.join(f'{v:.5f}' for v in mod[:6])}; "
          f"{int((mod > 0.99).sum())} above 0.99, {int((mod > 0.95).sum())} above 0.95")  # fmt: skip
    forward(m, as_log(Y[:50], sensors, speed))  # (compile or load)
    log_likelihood(m, as_log(Y[:50], sensors, speed))
    for name, data in (("complete", Y), ("1 % empty cells, 0.5 % lost rows, a dropout", gaps)):
        log = as_log(data, sensors, speed)
        t_fast, t_dense = [], []
        for _ in range(2):  # (the better of two: a shared machine)
            t0 = time.perf_counter()
            fw = forward(m, log, keep=False)
            t_fast.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ll = log_likelihood(m, log)
            t_dense.append(time.perf_counter() - t0)
        n = data.shape[0]
        tf, td = min(t_fast), min(t_dense)
        print(f"\n{name} ({n} samples):")
        print(f"  dense kernel  {td:6.2f} s  {n / td:7.0f} samples/s")
        print(f"  fast filter   {tf:6.2f} s  {n / tf:7.0f} samples/s (the steady solution's {t_steady:.2f} s included); "
              f"dense / fast {td / tf:.2f}")  # fmt: skip
        r = fw.ranks[fw.ranks < nd]
        print(f"  the deviation's rank after the dense start: median {np.median(r):.0f}, mean {r.mean():.1f}, "
              f"max {r.max()}; log-likelihood agrees to {abs(fw.log_likelihood - ll) / abs(ll):.1g}")  # fmt: skip

if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)  # (as the command line runs: one BLAS thread)
    main()
