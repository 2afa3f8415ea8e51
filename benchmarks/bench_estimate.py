"""``ridelab estimate``'s speed and what it finds on the example log (issue 17).

1. The example log of ``examples/data`` (60 s, 250 Hz, written by ``examples/recorded_log.py``): the fitted road
   level against the true one, the IRI of the smoothed profile against the true profile's, the time.
2. A 120 s, 500 Hz, six-sensor half-car log (the paper's vehicle on class E at 30 km/h, ridelab's truth), complete
   and with 1 % empty cells, 0.5 % lost rows and a 0.2 s dropout: samples per second of the whole estimate
   (road-level fit, filter, smoother, check), beside issue 28's targets (50 000 complete, 10 000 with gaps).
   ``--quick``: 20 s instead of 120 (the rate is per sample; the fit's passes are the same number).
3. The six-sensor half car at 20-60-20 km/h (a model per step) beside its estimate at a constant 40 km/h: samples
   per second of the whole estimate and of its parts (issue 29's target: 2 000 at the varying speed).
4. ``--long``: a 20-minute drive at 500 Hz (600 000 samples, with the same gaps): the whole estimate's time and its
   peak memory (the estimating process's peak resident set, the log loaded from a file: issue 28's target 2 GB).
5. ``--varying-level``: the road level of the half car's 150 s drives at 20-60-20 km/h with a stop, eight seeds at
   100 Hz and at 50 Hz: its error over its interval's std (mean and spread) and the estimate over the truth.

Run: ``python benchmarks/bench_estimate.py [--quick] [--long | --varying | --varying-level]``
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


def drive(seconds: float, h: float = 0.002) -> tuple:  # type: ignore[type-arg]
    """The 500 Hz half-car log of `seconds` (ridelab's truth, six sensors), complete and with the gaps; the design."""
    from ridelab.pipeline import run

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
    return Y, gaps, d


def _log(data: np.ndarray, sensors: tuple[str, ...], h: float, speed: float) -> Log:
    return Log(file="bench", t=np.arange(data.shape[0]) * h, period=h, sensors={s: data[:, i] for i, s in enumerate(sensors)},
               forces=np.zeros((data.shape[0], 2)), speed=speed, lost_rows=0)  # fmt: skip


def _whole(m, log: Log, sensors: tuple[str, ...]) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """The whole estimate: its fit's and the rest's times [s]."""
    from ridelab.recorded.estimation import consistency, estimate, fit_road_level

    t0 = time.perf_counter()
    lv = fit_road_level(m.at_level(1e-3), log)
    t1 = time.perf_counter()
    est = estimate(m.at_level(lv.gq_n0), log)
    consistency(est, sensors)
    return t1 - t0, time.perf_counter() - t1


def rate(seconds: float) -> None:
    """The whole estimate (road-level fit, filter, smoother, check) on the 500 Hz log, complete and with what real logs
    have (1 % empty cells, 0.5 % lost rows, a 0.2 s dropout), side by side."""
    from ridelab.recorded.model import log_model

    h = 0.002
    Y, gaps, d = drive(seconds, h)
    sensors = tuple(d.kalman.sensors)
    m = log_model(d.vehicle, d.road, d.speed, h, sensors, d.kalman.noise_std)
    print(f"\n{seconds:g} s at 500 Hz, six sensors: {Y.shape[0]} samples, {m.n} states")
    for name, data, target in (("complete", Y, TARGET_COMPLETE), ("with gaps", gaps, TARGET_GAPS)):
        log = _log(data, sensors, h, d.speed)
        t_fit, t_rest = _whole(m, log, sensors)
        n = log.n
        total = t_fit + t_rest
        verdict = "met" if n / total >= target else "NOT met"
        print(f"  {name}: road-level fit {t_fit:.1f} s, filter + smoother + check {t_rest:.1f} s: {n / total:.0f} "
              f"samples/s (target >= {target:.0f}: {verdict}; without the fit {n / t_rest:.0f})")  # fmt: skip


def long_drive(seconds: float = 1200.0) -> None:
    """A 20-minute drive with the gaps: written to a file, estimated in a process of its own (its peak memory)."""
    import subprocess
    import tempfile

    h = 0.002
    _Y, gaps, _d = drive(seconds, h)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.npy"
        np.save(path, gaps)
        del _Y, gaps
        out = subprocess.run([sys.executable, __file__, "--long-child", str(path), str(seconds)], check=True,
                             capture_output=True, text=True).stdout  # fmt: skip
    print(out.strip())


def long_child(path: str, seconds: float) -> None:
    """The estimate of the saved log (`long_drive`), its time and this process's peak resident set."""
    import resource

    from ridelab.recorded.model import log_model
    from ridelab.scenario.files import parse_scenario as parse

    h = 0.002
    sc = parse({})  # (drive's scenario: the paper's, passive)
    sensors = tuple(sc.kalman.sensors)
    gaps = np.load(path)
    speed = sc.road.speed_kmh / 3.6
    m = log_model(sc.car(), sc.road.spec(), speed, h, sensors, sc.kalman.resolved_noise_std())
    log = _log(gaps, sensors, h, speed)
    t_fit, t_rest = _whole(m, log, sensors)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # (kB on Linux)
    print(f"\n{seconds / 60:g} minutes at 500 Hz with the gaps ({log.n} samples, {m.n} states): the whole estimate "
          f"{t_fit + t_rest:.0f} s (fit {t_fit:.0f} s, filter + smoother + check {t_rest:.0f} s; {log.n / (t_fit + t_rest):.0f} "
          f"samples/s); peak memory {peak:.2f} GB (target <= 2 GB: {'met' if peak <= 2 else 'NOT met'})")  # fmt: skip


def varying(seconds: float) -> None:
    """The six-sensor half car's log at 500 Hz driving 20-60-20 km/h (ridelab's truth), estimated with a model per
    step (`ridelab.recorded.varying_speed`: the rear's road delayed by distance), beside the same vehicle's estimate
    of as many samples at a constant 40 km/h: samples per second of the whole estimate (model, road-level fit,
    filter, smoother, check) and of its parts (issue 29's target: >= 2 000 samples/s)."""
    from ridelab.recorded.estimation import consistency, estimate, fit_road_level
    from ridelab.recorded.model import log_model
    from ridelab.recorded.synthetic import simulated_log
    from ridelab.recorded.varying_speed import step_speeds, varying_log_model

    rows = []
    for profile in ([[0.0, 20.0], [seconds / 2, 60.0], [seconds, 20.0]], None):
        road = {"speed_kmh": 40.0, **({"speed_profile": profile} if profile else {})}
        sc = parse_scenario({"road": road})
        log, _ = simulated_log(sc, 500.0, seconds, seed=5)
        sensors, noise = tuple(sc.kalman.sensors), sc.kalman.resolved_noise_std()
        t0 = time.perf_counter()
        if log.varying_speed:  # (what `ridelab estimate` runs: ridelab.recorded.pipeline.estimate_log)
            m = varying_log_model(sc.car(), sc.road.spec(), log.period, step_speeds(log), sensors, noise)
        else:
            m = log_model(sc.car(), sc.road.spec(), log.speed, log.period, sensors, noise)
        t1 = time.perf_counter()
        m = m.at_level(fit_road_level(m, log).gq_n0)
        t2 = time.perf_counter()
        est = estimate(m, log)
        consistency(est, sensors)
        t3 = time.perf_counter()
        rows.append((log.n, m.n, t1 - t0, t2 - t1, t3 - t2))
    (n_v, s_v, *tv), (n_c, s_c, *tc) = rows
    for name, n, states, (tm, tf, te) in (("20-60-20 km/h", n_v, s_v, tv), ("40 km/h", n_c, s_c, tc)):
        print(f"\nhalf car, six sensors, {seconds:g} s at 500 Hz, {name} ({states} states): the whole estimate "
              f"{n / (tm + tf + te):.0f} samples/s (model {tm:.1f} s, level fit {tf:.1f} s, filter + smoother + check "
              f"{te:.1f} s: {n / te:.0f} samples/s)", end="")  # fmt: skip
    rate_v = n_v / sum(tv)
    print(f"\nvarying / constant speed, the whole estimate: {rate_v / (n_c / sum(tc)):.2f}; issue 29's target "
          f">= 2 000 samples/s at a varying speed: {'met' if rate_v >= 2000 else 'NOT met'}")  # fmt: skip


def varying_level(rates: tuple[float, ...] = (100.0, 50.0), seeds: int = 8) -> None:
    """The road level at a varying speed: the half car driving 20 -> 60 -> 20 km/h with a 3 s stop (150 s of
    ridelab's truth, one road and noise per seed), its level fitted; the error of `log Gq(n0)` over its interval's
    std (`z`, N(0, 1) for an unbiased fit with an honest interval) and the estimate over the truth, mean and spread
    over the seeds, per log rate."""
    from ridelab.recorded.estimation import fit_road_level
    from ridelab.recorded.synthetic import simulated_log
    from ridelab.recorded.varying_speed import step_speeds, varying_log_model

    profile = [[0.0, 20.0], [40.0, 60.0], [80.0, 20.0], [100.0, 20.0], [100.9, 1.8], [100.92, 0.0], [104.0, 0.0],
               [104.02, 1.8], [105.0, 20.0], [160.0, 20.0]]  # fmt: skip
    sc = parse_scenario({"road": {"speed_profile": profile}})
    true = sc.road.spec().gq_n0
    for r in rates:
        z, q = [], []
        for seed in range(seeds):
            log, _ = simulated_log(sc, r, 150.0, seed)
            m = varying_log_model(sc.car(), sc.road.spec(), log.period, step_speeds(log), tuple(sc.kalman.sensors),
                                  sc.kalman.resolved_noise_std())  # fmt: skip
            lv = fit_road_level(m, log)
            sd = np.log(lv.ci95[1] / lv.ci95[0]) / (2 * 1.96)
            z.append(np.log(lv.gq_n0 / true) / sd)
            q.append(lv.gq_n0 / true)
        print(f"\nroad level at a varying speed, half car, {r:g} Hz, {seeds} drives: z {np.mean(z):+.2f} +- "
              f"{np.std(z, ddof=1):.2f}, estimate / truth {np.mean(q):.4f} +- {np.std(q, ddof=1):.4f}", end="")
    print()


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)  # (as the command line runs: one BLAS thread)
    if "--long-child" in sys.argv:
        i = sys.argv.index("--long-child")
        long_child(sys.argv[i + 1], float(sys.argv[i + 2]))
    elif "--long" in sys.argv:
        long_drive()
    elif "--varying-level" in sys.argv:
        varying_level()
    elif "--varying" in sys.argv:
        varying(20.0 if "--quick" in sys.argv else 120.0)
    else:
        example()
        rate(20.0 if "--quick" in sys.argv else 120.0)
        varying(20.0 if "--quick" in sys.argv else 120.0)
