"""The model check's false-alarm rate on logs from ridelab's own continuous truth, and a wrong vehicle caught (issue 28).

40 logs (each its own road and noise: `ridelab.recorded.synthetic.simulated_log`, the paper's half car on class E at
30 km/h, six sensors, 30 s at 250 Hz after the truth has settled), each estimated with the right model at the true
road level, complete and with what real logs have (1 % empty cells, 0.5 % lost rows — rows of NaN — and a 0.2 s
dropout of the front deflection sensor): how often the verdict says "not consistent" (its stated level: 5 %; with 40
logs its statistical error is +-3.4 %, so 2-8 % is what "at its level" can be told apart from here), and which test
said so; the NIS mean and each sensor's normalised innovation variance averaged over the logs with their standard
error (a modelling difference shows as a mean away from 1). Then the same logs with a vehicle 30 % heavier and
30 % softer: how often it is caught.

Run: ``python benchmarks/bench_model_check.py [--logs 40]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ridelab.recorded.estimation import CHECK_LEVEL, consistency, forward
from ridelab.recorded.logs import Log
from ridelab.recorded.model import log_model
from ridelab.recorded.synthetic import simulated_log
from ridelab.scenario.files import parse_scenario

RATE_HZ = 250.0
DURATION_S = 30.0


def with_gaps(log: Log, rng: np.random.Generator, rate_hz: float) -> Log:
    sensors = {}
    lost = rng.random(log.n) < 0.005
    for s, y in log.sensors.items():
        y = y.copy()
        y[rng.random(log.n) < 0.01] = np.nan
        y[lost] = np.nan
        sensors[s] = y
    a = log.n // 2
    sensors["susp_front"][a : a + round(0.2 * rate_hz)] = np.nan
    return Log(file=log.file, t=log.t, period=log.period, sensors=sensors, forces=log.forces, speed=log.speed,
               lost_rows=log.lost_rows)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", type=int, default=40)
    ap.add_argument("--rate", type=float, default=RATE_HZ, help="the logs' sample rate [Hz]")
    ap.add_argument("--duration", type=float, default=DURATION_S, help="each log's length [s]")
    args = ap.parse_args()
    sc = parse_scenario({})
    p = sc.vehicle.params()
    wrong_car = parse_scenario({"vehicle": {"sprung_mass": 1.3 * p.sprung_mass, "spring_front": 0.7 * p.spring_front,
                                            "spring_rear": 0.7 * p.spring_rear}}).car()  # fmt: skip
    sensors = tuple(sc.kalman.sensors)
    noise = sc.kalman.resolved_noise_std()
    t0 = time.perf_counter()
    alarms = {"complete": [], "with gaps": []}
    caught = {"complete": 0, "with gaps": 0}
    model = wrong = None
    nvar: dict[str, list[dict[str, float]]] = {"complete": [], "with gaps": []}
    nis: dict[str, list[float]] = {"complete": [], "with gaps": []}
    for i in range(args.logs):
        log, drawn = simulated_log(sc, args.rate, args.duration, seed=100 + i)
        if model is None:
            model = log_model(drawn.car(), drawn.road.spec(), log.speed, log.period, sensors, noise)
            wrong = log_model(wrong_car, drawn.road.spec(), log.speed, log.period, sensors, noise)
        assert wrong is not None
        for name, lg in (("complete", log), ("with gaps", with_gaps(log, np.random.default_rng(i), args.rate))):
            fw = forward(model, lg, keep=False)
            c = consistency(fw, sensors)
            nvar[name].append(c["normalised_innovation_var"])
            nis[name].append(c["nis_mean"] / float(fw.dof[fw.dof > 0].mean()))  # (its expectation: the mean dof)
            if not c["consistent"]:
                alarms[name].append(c["reason"])
            caught[name] += not consistency(forward(wrong, lg, keep=False), sensors)["consistent"]
    n = args.logs
    sd = np.sqrt(CHECK_LEVEL * (1 - CHECK_LEVEL) / n)
    assert model is not None
    print(f"{n} logs of {args.duration:g} s at {args.rate:g} Hz from ridelab's continuous truth "
          f"({time.perf_counter() - t0:.0f} s; the model: {len(model.states)} states, "
          f"{1 + any(x.startswith('moment1_') for x in model.states)} moments of the rear's road)")  # fmt: skip
    for name in alarms:
        k = len(alarms[name])
        print(f"  {name}: 'not consistent' on {k} of {n} ({100 * k / n:.1f} %; stated level {100 * CHECK_LEVEL:g} % "
              f"+- {100 * sd:.1f} %: {'within 2-8 %' if 0.02 <= k / n <= 0.08 else 'OUTSIDE 2-8 %'}); "
              f"the wrong vehicle caught on {caught[name]} of {n}")  # fmt: skip
        for r in alarms[name]:
            print(f"    {r}")
        # a modelling difference shows as a mean over the logs away from 1 by more than its standard error
        v = np.array(nis[name])
        print(f"    NIS mean / its expectation over the logs {v.mean():.4f} +- {v.std(ddof=1) / np.sqrt(n):.4f} (se); "
              "per sensor, the normalised innovation variance: " + ", ".join(
                  f"{s} {np.mean([x[s] for x in nvar[name]]):.4f} +- "
                  f"{np.std([x[s] for x in nvar[name]], ddof=1) / np.sqrt(n):.4f}" for s in sensors))  # fmt: skip


if __name__ == "__main__":
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    main()
