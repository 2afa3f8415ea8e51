"""``ridelab identify`` against the truth over many seeds, beside the Cramér–Rao bound, and its time (issue 18).

The issue's study: logs ridelab generates (the continuous-road truth of docs/explanation/method.md#truth-plant, sampled
exactly, the default sensor
noise, six sensors) of the paper's vehicle (the "special-vehicle" preset) on class E at 30 km/h, two logs of 120 s
at 500 Hz per seed; the fit starts from another preset ("passenger-car": springs 6.7x, dampers 8-10x and tyres
4.5x too soft) with the masses and geometry known, and from a road level 4x too low; free: both springs, dampers,
tyres and the road level (7 keys).

Printed: per key the largest error over the seeds (targets: springs, dampers, tyres within 1 %, road level 5 %),
the mean error with its standard error (the bias, beside the statistical interval), the mean reported standard
error, the Cramér–Rao bound (the plain Whittle Fisher information of the exact spectrum at every Fourier frequency
of the whole records, at the truth) and the coverage of the 95 % intervals over every key-seed pair (target 90-99 %);
then the time of one identification with the cross-validation (target 60 s), and (``--plain``) the same fit with the
plain Whittle form ``I_k = S(w_k)`` on the same segments, whose bias the debiasing removes.

First the documented example (``examples/data/identify.toml``): each true value against its interval.

``--gaps``: each seed's two logs also with what real logs have (1 % empty cells, 0.5 % lost rows and a 0.2 s
dropout of every sensor), identified both ways: the std with the gaps over the std of the same logs complete
(target <= 1.2), the accuracy and the coverage on the logs with gaps (issue 28), the times side by side.
``--rate``/``--duration`` change the logs (default 500 Hz, 120 s; the exact likelihood's passes cost ~ the state's
size, which grows with the rate: a 20-seed study at 500 Hz takes hours on 2 cores, at 100 Hz minutes).

Run: ``python benchmarks/bench_identify.py [--seeds N] [--quick] [--plain] [--example] [--gaps] [--rate HZ]
[--duration S]`` (``--quick``: 3 seeds)
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ridelab.recorded import identification as idn
from ridelab.recorded import likelihood as lkh
from ridelab.recorded import spectra as spc
from ridelab.recorded.logs import Log
from ridelab.recorded.model import log_model
from ridelab.recorded.synthetic import simulated_log
from ridelab.scenario.files import parse_scenario

KEYS = ("vehicle.spring_front", "vehicle.spring_rear", "vehicle.damper_front", "vehicle.damper_rear",
        "vehicle.tyre_front", "vehicle.tyre_rear", "road.gq_n0")  # fmt: skip
TARGET_REL = {"spring": 0.01, "damper": 0.01, "tyre": 0.01, "gq_n0": 0.05}
RATE_HZ, DURATION_S = 500.0, 120.0
EXACT = spc.expected_periodogram


def scenarios():  # type: ignore[no-untyped-def]
    truth = parse_scenario({"road": {"iso_class": "E"}})
    known = {k: v for k, v in truth.vehicle.params().as_dict().items() if not k.startswith(("spring", "damper", "tyre"))}
    start = parse_scenario({"vehicle": {"preset": "passenger-car", **known}, "road": {"gq_n0": 1e-3}})
    return truth, start


def cramer_rao(truth, logs) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The std of ``log theta`` from the plain Whittle Fisher information of the exact spectrum over every Fourier
    frequency of each whole record (the issue's bound), at the truth."""
    sensors = tuple(truth.kalman.sensors)
    z = np.log([lkh.value_of(truth, k) for k in KEYS])
    step = 1e-4
    F = np.zeros((len(KEYS), len(KEYS)))
    for log in logs:
        n = log.n
        w = 2 * np.pi * np.arange(1, n // 2) / n

        def density(zz: np.ndarray, log=log, w=w) -> np.ndarray:  # type: ignore[no-untyped-def]
            sc = lkh.with_values(truth, dict(zip(KEYS, np.exp(zz), strict=True)))
            std = dict(zip(sc.kalman.sensors, sc.kalman.resolved_noise_std(), strict=True))
            m = log_model(sc.car(), sc.road.spec(), log.speed, log.period, sensors, [std[s] for s in sensors], prior=False)
            return spc.core_spectrum(m).density(w)

        Si = np.linalg.inv(density(z))
        dS = []
        for i in range(len(KEYS)):
            e = np.zeros(len(KEYS))
            e[i] = step
            dS.append(Si @ ((density(z + e) - density(z - e)) / (2 * step)))
        for i in range(len(KEYS)):
            for j in range(len(KEYS)):
                F[i, j] += float(np.real(np.einsum("kab,kba->", dS[i], dS[j])))
    return np.sqrt(np.diag(np.linalg.inv(F)))


def plain_whittle(c: tuple[np.ndarray, np.ndarray], taper: spc.Taper, cls: spc.SegmentClass) -> np.ndarray:
    """The plain Whittle form: the (prewhitened) density itself at the bins, ``sum_tau c(tau) e^(-j w_k tau)`` —
    the smearing of the finite, tapered record ignored (the final 32 s stage only: the coarse 1 s stage's
    autocovariance does not decay within a segment)."""
    if taper.L < 4096:
        return EXACT(c, taper, cls)
    Ik = np.fft.fft(c[0] + c[1], axis=0)[taper.bins]
    return 0.5 * (Ik + np.conj(np.swapaxes(Ik, 1, 2)))


def with_gaps(log: Log, seed: int) -> Log:
    """The log with 1 % empty cells, 0.5 % lost rows and a 0.2 s dropout of every sensor (at a quarter of it)."""
    rng = np.random.default_rng(seed)
    lost = rng.random(log.n) < 0.005
    a, b = log.n // 4, log.n // 4 + round(0.2 / log.period)
    lost[a:b] = True
    sensors = {s: np.where((rng.random(log.n) < 0.01) | lost, np.nan, v) for s, v in log.sensors.items()}
    return Log(file=log.file, t=log.t, period=log.period, sensors=sensors, forces=log.forces, speed=log.speed,
               lost_rows=int(lost.sum()))  # fmt: skip


def study(n_seeds: int, plain: bool, rate: float, duration: float, gaps: bool) -> None:
    truth, start = scenarios()
    true = np.array([lkh.value_of(truth, k) for k in KEYS])
    errors, stds, times, ratios, times_c = [], [], [], [], []
    crb = None
    for seed in range(1, n_seeds + 1):
        logs = [simulated_log(truth, rate, duration, 100 * seed + j)[0] for j in (0, 1)]
        if crb is None:
            crb = cramer_rao(truth, logs)
        if gaps:
            t0 = time.perf_counter()
            rc = idn.identify(start, KEYS, logs, validate=False)
            times_c.append(time.perf_counter() - t0)
            logs = [with_gaps(lg, 100 * seed + j) for j, lg in enumerate(logs)]
        t0 = time.perf_counter()
        r = idn.identify(start, KEYS, logs, validate=False)
        times.append(time.perf_counter() - t0)
        errors.append(np.log(r.values / true))
        stds.append(r.log_std)
        z = errors[-1] / r.log_std
        extra = ""
        if gaps:
            ratios.append(r.log_std / rc.log_std)
            extra = f" (complete {times_c[-1]:.1f} s); std with gaps / complete " + " ".join(f"{v:.3f}" for v in ratios[-1])
        print(f"seed {seed:2d}: {times[-1]:5.1f} s, {r.iterations} iterations, converged {r.converged}; "
              "z " + " ".join(f"{v:+.2f}" for v in z) + extra + ("" if r.converged else f" ({r.message})"),
              flush=True)  # fmt: skip
    E, S = np.array(errors), np.array(stds)
    inside = np.abs(E) <= 1.96 * S
    assert crb is not None
    print(f"\n{n_seeds} seeds, two {duration:g} s logs at {rate:g} Hz each{' with gaps' if gaps else ''}; start: the "
          "passenger-car preset")  # fmt: skip
    print(f"{'key':24s} {'max |err| %':>11s} {'target %':>8s} {'bias % (se)':>16s} {'mean se %':>9s} {'CRB %':>7s} "
          f"{'se/CRB':>6s} {'inside':>6s}")  # fmt: skip
    for i, k in enumerate(KEYS):
        kind = next(t for t in TARGET_REL if t in k)
        bias, bias_se = 100 * E[:, i].mean(), 100 * E[:, i].std(ddof=1) / np.sqrt(len(E)) if len(E) > 1 else float("nan")
        print(f"{k:24s} {100 * np.abs(np.expm1(E[:, i])).max():11.4f} {100 * TARGET_REL[kind]:8.1f} "
              f"{bias:+8.4f} ({bias_se:.4f}) {100 * S[:, i].mean():9.4f} {100 * crb[i]:7.4f} "
              f"{S[:, i].mean() / crb[i]:6.2f} {inside[:, i].mean():6.0%}")  # fmt: skip
    ok_acc = all(np.abs(np.expm1(E[:, i])).max() <= TARGET_REL[next(t for t in TARGET_REL if t in k)]
                 for i, k in enumerate(KEYS))  # fmt: skip
    cov = inside.mean()
    print(f"accuracy targets met: {ok_acc}; coverage of the 95 % intervals over {inside.size} key-seed pairs: "
          f"{cov:.1%} (target 90-99 %: {'met' if 0.90 <= cov <= 0.99 else 'NOT met'})")  # fmt: skip
    print("spread of the errors / the mean reported se (1 = honest): "
          + " ".join(f"{E[:, i].std(ddof=1) / S[:, i].mean():.2f}" for i in range(len(KEYS))) if len(E) > 1 else "")
    print(f"identification without cross-validation: median {np.median(times):.1f} s"
          + (f" with the gaps (target 120 s: {'met' if np.median(times) <= 120 else 'NOT met'}), "
             f"{np.median(times_c):.1f} s complete" if gaps else ""))  # fmt: skip
    if gaps:
        Rt = np.array(ratios)
        print(f"std with the gaps / std of the same logs complete: median {np.median(Rt):.3f}, max {Rt.max():.3f} "
              f"(target <= 1.2: {'met' if Rt.max() <= 1.2 else 'NOT met'})")  # fmt: skip
        return
    logs = [simulated_log(truth, rate, duration, 100 * (n_seeds + 1) + j)[0] for j in (0, 1)]
    t0 = time.perf_counter()
    r = idn.identify(start, KEYS, logs, validate=True)
    t = time.perf_counter() - t0
    print(f"one identification with the cross-validation: {t:.1f} s (target 60 s: {'met' if t <= 60 else 'NOT met'}); "
          "spectral NIS " + ", ".join(f"{v['nis']:.4f} / cv {v['nis_cross_validated']:.4f}" for v in r.validation))  # fmt: skip

    if plain:
        exact = spc.expected_periodogram
        spc.expected_periodogram = plain_whittle  # type: ignore[assignment]
        try:
            Ep = []
            for seed in range(1, min(n_seeds, 3) + 1):
                logs = [simulated_log(truth, rate, duration, 100 * seed + j)[0] for j in (0, 1)]
                rp = idn.identify(start, KEYS, logs, validate=False)
                Ep.append(np.log(rp.values / true) / rp.log_std)
        finally:
            spc.expected_periodogram = exact
        print("plain Whittle (I_k = S(w_k)) on the same logs, error / its own se, mean over seeds: "
              + " ".join(f"{k.split('.')[1]} {v:+.1f}" for k, v in zip(KEYS, np.mean(Ep, axis=0), strict=True)))


def example() -> None:
    """``examples/data/identify.toml`` (the documented example): each true value against its 95 % interval."""
    from pathlib import Path

    from ridelab.scenario.files import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "data" / "identify.toml")
    keys = [k for k in KEYS if k.startswith("vehicle.")]
    t0 = time.perf_counter()
    r = idn.identify_scenario(sc, keys)
    truth, _ = scenarios()
    print(f"example (examples/data/identify.toml, {time.perf_counter() - t0:.1f} s): converged {r.converged}")
    for k, (a, b) in zip(r.keys, r.ci95(), strict=True):
        true = lkh.value_of(truth, k)
        print(f"  {k:24s} true {true:.6g} in [{a:.6g}, {b:.6g}]: {'inside' if a <= true <= b else 'OUTSIDE'}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plain", action="store_true")
    ap.add_argument("--example", action="store_true", help="only the documented example")
    ap.add_argument("--gaps", action="store_true", help="also with gaps: the std ratio and the coverage with them")
    ap.add_argument("--rate", type=float, default=RATE_HZ)
    ap.add_argument("--duration", type=float, default=DURATION_S)
    a = ap.parse_args()
    if not a.gaps:
        example()
    if not a.example:
        study(3 if a.quick else a.seeds, a.plain, a.rate, a.duration, a.gaps)


if __name__ == "__main__":
    main()
