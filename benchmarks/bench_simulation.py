"""Simulation speed: ridelab's loop against scipy.signal.dlsim, side by side.

Prints wall-clock figures for one run of each and their ratios (the machine
is shared and noisy: read the ratios). Run: ``python benchmarks/bench_simulation.py``.
"""

from __future__ import annotations

import numpy as np
import scipy.signal as ss
from _timing import best_of

from ridelab.control.exact import exact_statistics
from ridelab.control.scenario import design
from ridelab.models.halfcar import RMS_SIGNALS, ROADS
from ridelab.models.nonlinear import nonlinear_plant
from ridelab.pipeline import analyze, run
from ridelab.scenario.files import builtin
from ridelab.simulation.arrays import step_increments
from ridelab.simulation.draws import unit_noise, wheel_road
from ridelab.simulation.loop import simulate, simulate_plant


def main() -> None:
    sc = builtin()
    d = design(sc)
    road = wheel_road(d, np.random.default_rng(1))
    n = road.t.size
    noise = unit_noise(np.random.default_rng(2), n, sensors=d.vehicle.sensors)
    v = d.system
    dt = sc.simulation.dt
    ir = v.input_index(ROADS)
    # dlsim on the same exactly sampled system: state input = the road's increments (continuous road)
    e = step_increments(v, road, dt)
    Phi = ss.cont2discrete((v.A, v.B[:, ir], v.C, v.D[:, ir]), dt, method="zoh")[0]
    sysd = ss.dlti(Phi, np.eye(8), v.C, np.zeros((v.C.shape[0], 8)), dt=dt)
    passive, lqr, lqg = (d.controllers[c] for c in ("passive", "lqr", "lqg"))

    t_dlsim = best_of(lambda: ss.dlsim(sysd, e))
    t_passive = best_of(lambda: simulate(v, road, dt, [passive], None, RMS_SIGNALS))
    t_lqr = best_of(lambda: simulate(v, road, dt, [lqr], None, RMS_SIGNALS))
    t_lqg = best_of(lambda: simulate(v, road, dt, [lqg], noise, RMS_SIGNALS))
    plain = nonlinear_plant(d.vehicle, dt, lift_off=False, substeps=1)
    limited = nonlinear_plant(d.vehicle, dt, force_limit=8000.0, actuator_bandwidth_hz=20.0, travel_limit=0.1)
    from ridelab.roads.continuous import continuous_wheel_inputs

    road_nl = continuous_wheel_inputs(d.road, d.speed, d.params.wheelbase, dt, n, v.A, v.B[:, ir], np.random.default_rng(1), 4)
    t_robust_lin = best_of(lambda: simulate_plant(plain, road, dt, [lqg], noise, None, RMS_SIGNALS, 0), n=1)
    t_robust_nl = best_of(lambda: simulate_plant(limited, road_nl, dt, [lqg], noise, None, RMS_SIGNALS, 0,
                                                 gate=15.1), n=1)  # fmt: skip
    t_design = best_of(lambda: design(sc))
    t_analyze = best_of(lambda: analyze(sc))
    t_exact = best_of(lambda: [exact_statistics(d, c) for c in d.controllers.values()])
    t_run = best_of(lambda: run(sc), n=1)
    n_c = len(d.controllers)

    print(f"paper scenario: {n} steps of {sc.simulation.dt * 1e3:g} ms")
    print(f"{'what':<42}{'seconds':>10}{'us/step':>10}{'vs dlsim':>10}")
    for name, t in [
        ("scipy.signal.dlsim, passive", t_dlsim),
        ("ridelab passive", t_passive),
        ("ridelab lqr (full state)", t_lqr),
        ("ridelab lqg (Kalman + LQR)", t_lqg),
        ("lqg, fault-tolerant kernel, linear", t_robust_lin),
        ("lqg, nonlinear plant (limits, lift-off)", t_robust_nl),
    ]:
        print(f"{name:<42}{t:>10.3f}{t / n * 1e6:>10.2f}{t / t_dlsim:>10.2f}")
    print(f"{'design (gains, filters, LTR search)':<42}{t_design:>10.3f}")
    print(f"{f'exact statistics, {n_c} controllers':<42}{t_exact:>10.3f}")
    print(f"{'analyze() (exact, no simulation)':<42}{t_analyze:>10.3f}")
    print(f"{f'run() whole scenario, {n_c} controllers':<42}{t_run:>10.3f}{'':>10}{t_run / t_dlsim:>10.2f}")
    print(f"ratio run() / analyze(): {t_run / t_analyze:.1f}")
    from ridelab.studies.tuning import tune

    t_tune = best_of(lambda: tune(d, "lqg", n_points=1000, max_dlc=1.0), n=1)
    rate = 1000 / t_tune
    print(f"{'ridelab tune, 1000 LQG designs (exact)':<42}{t_tune:>10.3f}   {rate:.0f} designs/s "
          f"(target >= 200/s: {'met' if rate >= 200 else 'NOT met'})")  # fmt: skip
    from ridelab.studies.tuning import rank_sensors

    t_sensors = best_of(lambda: rank_sensors(d), n=1)
    print(f"{'ridelab tune --sensors, 255 sensor sets':<42}{t_sensors:>10.3f}")
    t_aw = best_of(lambda: tune(d, "lqg", n_points=100, max_dlc=1.0, comfort="a_w"), n=1)
    print(f"{'ridelab tune --comfort a_w, 100 designs':<42}{t_aw:>10.3f}   {100 / t_aw:.0f} designs/s")


if __name__ == "__main__":
    main()
