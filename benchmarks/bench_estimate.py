"""``ridelab estimate``'s speed and what it finds on the example log (issue 17).

1. The example log of ``examples/data`` (60 s, 250 Hz, written by ``examples/recorded_log.py``): the fitted road
   level against the true one, the IRI of the smoothed profile against the true profile's, the time.
2. A 120 s, 500 Hz, six-sensor half-car log (the paper's vehicle on class E at 30 km/h, ridelab's truth), complete
   and with 1 % empty cells, 0.5 % lost rows and a 0.2 s dropout: samples per second of the whole estimate
   (road-level fit, filter, smoother, check), beside issue 28's targets (50 000 complete, 10 000 with gaps).
   ``--quick``: 20 s instead of 120 (the rate is per sample; the fit's passes are the same number).

Run: ``python benchmarks/bench_estimate.py [--quick]``
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ridelab.recorded.logs import Log
from ridelab.recorded.pipeline import estimate_log
from ridelab.roads.measured import read_profile_csv
from ridelab.roads.roughness import iri
from ridelab.scenario.files import load_scenario, parse_scenario

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "data"


def example() -> None:
    sc = load_scenario(EXAMPLE / "drive.toml")
    estimate_log(sc)  # (compile / load the kernels first)
    t0 = time.perf_counter()
    res = estimate_log(sc)
    t = time.perf_counter() - t0
    true_level = 4096e-6  # class E's geometric mean: the level the script drew the road with
    lv = res.level
    assert lv is not None
    true_iri = iri(read_profile_csv(EXAMPLE / "profile.csv")[0]).iri_m_per_km
    est_iri = res.analysis["left"].iri.iri_m_per_km if res.analysis else float("nan")
    print(f"example log: {res.log.n} samples at {res.log.period * 1e3:g} ms, {res.model.n} states, {t:.1f} s "
          f"({res.log.n / t:.0f} samples/s)")  # fmt: skip
    print(f"  road level {lv.gq_n0:.4g} m^3 (95 % {lv.ci95[0]:.4g}-{lv.ci95[1]:.4g}) against the true {true_level:.4g}: "
          f"{'inside' if lv.ci95[0] <= true_level <= lv.ci95[1] else 'OUTSIDE'}")  # fmt: skip
    print(f"  IRI of the smoothed profile {est_iri:.3f} m/km, of the true profile {true_iri:.3f} "
          f"({100 * (est_iri / true_iri - 1):+.2f} %)")  # fmt: skip
    print(f"  model check: {res.check['reason']}")


TARGET_GAPS = 10_000.0
TARGET_COMPLETE = 50_000.0


def rate(seconds: float) -> None:
    """The whole estimate (road-level fit, filter, smoother, check) on the 500 Hz log, complete and with what real logs
    have (1 % empty cells, 0.5 % lost rows, a 0.2 s dropout), side by side."""
    from ridelab.pipeline import run
    from ridelab.recorded.estimation import consistency, estimate, fit_road_level
    from ridelab.recorded.model import log_model

    h = 0.002
    sim = {"dt": h, "duration": seconds + 5.0, "discard": 0.0, "controllers": ["passive"]}
    sc = parse_scenario({"validation": {"enabled": False}, "simulation": sim})
    r = run(sc)
    d, tr = r.design, r.trajectories["passive"]
    k0 = round(5.0 / h)
    sensors = tuple(d.kalman.sensors)
    rows = d.vehicle.system.output_index(sensors)
    Y = (tr.x @ d.vehicle.system.C[rows].T + np.hstack([tr.u, tr.r]) @ d.vehicle.system.D[rows].T)[k0:]
    rng = np.random.default_rng(1)
    Y = Y + np.asarray(d.kalman.noise_std) * rng.standard_normal(Y.shape)
    gaps = Y.copy()
    gaps[rng.random(Y.shape) < 0.01] = np.nan
    gaps[rng.random(Y.shape[0]) < 0.005] = np.nan
    a = Y.shape[0] // 3
    gaps[a : a + round(0.2 / h)] = np.nan
    m = log_model(d.vehicle, d.road, d.speed, h, sensors, d.kalman.noise_std)
    print(f"\n{seconds:g} s at 500 Hz, six sensors: {Y.shape[0]} samples, {m.n} states")
    for name, data, target in (("complete", Y, TARGET_COMPLETE), ("with gaps", gaps, TARGET_GAPS)):
        log = Log(file="bench", t=np.arange(data.shape[0]) * h, period=h,
                  sensors={s: data[:, i] for i, s in enumerate(sensors)}, forces=np.zeros((data.shape[0], 2)),
                  speed=d.speed, lost_rows=0)  # fmt: skip
        t0 = time.perf_counter()
        lv = fit_road_level(m.at_level(1e-3), log)
        t1 = time.perf_counter()
        est = estimate(m.at_level(lv.gq_n0), log)
        consistency(est, sensors)
        t2 = time.perf_counter()
        n = log.n
        total = t2 - t0
        verdict = "met" if n / total >= target else "NOT met"
        print(f"  {name}: road-level fit {t1 - t0:.1f} s, filter + smoother + check {t2 - t1:.1f} s: {n / total:.0f} "
              f"samples/s (target >= {target:.0f}: {verdict}; without the fit {n / (t2 - t1):.0f})")  # fmt: skip


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)  # (as the command line runs: one BLAS thread)
    example()
    rate(20.0 if "--quick" in sys.argv else 120.0)
