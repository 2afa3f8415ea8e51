"""Constrained MPC (kind ``mpc``) against clipped LQG on the paper vehicle: the cost of the QP per step, and what the
constraints buy.

1. Speed: the paper scenario on the nonlinear plant (2 kN force limit, 0.08 m travel to the bump stops, class E,
   30 km/h), 60 s at 1 kHz, one process: the clipped dLQG run through the compiled kernel beside the MPC run with
   horizons 10, 20 and 50 steps (the QP solved in the kernel every sample, warm-started). Prints seconds, us per step,
   the ratio to the dLQG run (issue 19's target: within 5x at N = 20), the share of samples a constraint shaped, the
   active-set iterations per QP and the worst KKT residual of any solve.
2. What it buys: for force limits 500 N .. unlimited, passive, clipped LQG, clipped dLQG, MPC (N = 20) and MPC with
   the 0.456 s wheelbase preview (beside the clipped ``preview_lqg``) and MPC with a look-ahead road sensor 5 m ahead
   of the front wheels (``mpc_ahead``, 1 mm noise) on the same road: the body acceleration's change
   against passive [%], the rear suspension travel's, the bump-stop contacts and the LQ cost rate of the run
   (``controllers.<c>.lq_cost_run_per_s``). ``--travel 0.03`` reruns the table with the issue's tighter bump stops.
   ``--figure PATH`` draws the table (:func:`ridelab.outputs.plots.fig_mpc_limits`).

Run: ``python benchmarks/bench_mpc.py [--quick] [--travel 0.08] [--figure examples/data/figures/fig_mpc_limits.png]``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from ridelab.control.scenario import design
from ridelab.outputs.document import run_lq_cost
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.arrays import nonlinear_kernel_plant
from ridelab.simulation.draws import streams, unit_noise, wheel_road
from ridelab.simulation.loop import controller_records, qp_events
from ridelab.simulation.metrics import first_index
from ridelab.simulation.scenario import simulate_scenario, truth_plant

TARGET_RATIO = 5.0
LIMITS = (500.0, 1000.0, 2000.0, 4000.0, None)
COLUMNS = ("passive", "lqg", "dlqg", "mpc", "preview_lqg", "mpc_preview", "mpc_ahead")
#: The look-ahead sensor of the table's ``mpc_ahead``: 5 m ahead of the front wheels (0.6 s at 30 km/h), 1 mm noise.
AHEAD_M = 5.0


def scenario(limit: float | None, travel: float, duration: float, controllers: dict[str, dict[str, Any]],
             builtin: tuple[str, ...] = ()) -> Any:  # fmt: skip
    plant: dict[str, Any] = {"model": "nonlinear", "travel_limit": travel}
    if limit is not None:
        plant["force_limit"] = limit
    return parse_scenario({
        "simulation": {"duration": duration, "discard": 5.0, "controllers": ["passive", *builtin, *controllers]},
        "validation": {"enabled": False}, "plant": plant, "controller": controllers,
    })  # fmt: skip


def speed(duration: float, travel: float) -> None:
    print(f"1. speed: paper vehicle, nonlinear plant (2 kN, {travel} m travel), {duration:.0f} s at 1 kHz, one process:")
    print("   the compiled loop alone (truth, filter, law) on the same road and noise, best of 5 interleaved")
    ctrls = {"dlqg": {"kind": "dlqg"}, **{f"mpc{h}": {"kind": "mpc", "horizon": h} for h in (10, 20, 50)}}
    d = design(scenario(2000.0, travel, duration, ctrls))
    seqs = streams(d.scenario)
    road = wheel_road(d, np.random.default_rng(seqs.road))
    noise = unit_noise(np.random.default_rng(seqs.noise), d.n_steps, sensors=d.vehicle.sensors)
    kp = nonlinear_kernel_plant(truth_plant(d), road, d.dt)
    start = first_index(d.dt, d.scenario.simulation.discard)
    n = d.n_steps

    def run(name: str) -> tuple[float, Any]:
        t = time.perf_counter()
        rec = controller_records(kp, d.controllers[name], noise, None, start)
        return time.perf_counter() - t, rec

    run("dlqg")
    run("mpc10")  # (compile / load the kernels)
    best = {name: np.inf for name in d.controllers if name != "passive"}
    recs: dict[str, Any] = {}
    for _ in range(5):  # interleaved, best of five each (the machine is shared: the ratio is what counts)
        for name in best:
            if name == "mpc50" and best[name] < np.inf:
                continue
            t, recs[name] = run(name)
            best[name] = min(best[name], t)
    t_lqg = best["dlqg"]
    print(f"   clipped dLQG: {t_lqg:.3f} s ({1e6 * t_lqg / n:.2f} us/step)")
    # the whole simulation of the scenario as `ridelab run` does it (the road drawn, passive beside the controller)
    whole = {}
    for name, table in (("dlqg", {"kind": "dlqg"}), ("mpc", {"kind": "mpc", "horizon": 20})):
        dd = design(scenario(2000.0, travel, duration, {name: table}))
        simulate_scenario(dd)
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            simulate_scenario(dd)
            ts.append(time.perf_counter() - t0)
        whole[name] = min(ts)
    print("   horizon   s        us/step   x dLQG   active %   iters/QP   worst KKT   not converged")
    for h in (10, 20, 50):
        t, rec = best[f"mpc{h}"], recs[f"mpc{h}"]
        q = qp_events(rec.qp, n - start)
        flag = f"  (target <= {TARGET_RATIO:.0f}x: {'met' if t / t_lqg <= TARGET_RATIO else 'NOT met'})" if h == 20 else ""
        print(f"   {h:7d}   {t:6.3f}   {1e6 * t / n:7.2f}   {t / t_lqg:6.2f}   {q['constraint_active_pct']:8.1f}   "
              f"{q['qp_iterations_mean']:8.2f}   {q['qp_kkt_worst']:9.1e}   {q['qp_not_converged']:.0f}{flag}")  # fmt: skip
    print(f"   the whole simulation (road, passive and the controller, as ridelab run): dLQG {whole['dlqg']:.3f} s, "
          f"MPC N = 20 {whole['mpc']:.3f} s: {whole['mpc'] / whole['dlqg']:.2f}x")  # fmt: skip


def table(duration: float, travel: float, limits: tuple[float | None, ...]) -> list[dict[str, Any]]:
    ctrls = {"dlqg": {"kind": "dlqg"}, "mpc": {"kind": "mpc"}, "preview_lqg": {"kind": "preview_lqg"},
             "mpc_preview": {"kind": "mpc", "preview": "wheelbase"},
             "mpc_ahead": {"kind": "mpc", "preview": "lookahead", "preview_distance": AHEAD_M}}  # fmt: skip
    rows: list[dict[str, Any]] = []
    print(f"\n2. against the force limit: nonlinear plant, travel to the bump stops {travel} m, {duration:.0f} s "
          "(5 s discarded), one road")  # fmt: skip
    print("   limit N   controller     body_acc %   susp_rear %   tyre_rear %   bump stops   lift-offs   LQ cost/s   active %")
    for lim in limits:
        d = design(scenario(lim, travel, duration, ctrls, ("lqg",)))
        sim = simulate_scenario(d)
        start = first_index(d.dt, d.scenario.simulation.discard)
        lq = d.scenario.lqr
        rms = {c: {s: float(np.sqrt(np.mean(tr.signals[s][start:] ** 2))) for s in d.signals}
               for c, tr in sim.trajectories.items()}  # fmt: skip
        for c in COLUMNS:
            ev = sim.events[c]
            row = {
                "limit_n": lim, "controller": c,
                "body_acc_pct": 100.0 * (rms[c]["body_acc"] / rms["passive"]["body_acc"] - 1.0),
                "susp_rear_pct": 100.0 * (rms[c]["susp_rear"] / rms["passive"]["susp_rear"] - 1.0),
                "tyre_rear_pct": 100.0 * (rms[c]["tyre_rear"] / rms["passive"]["tyre_rear"] - 1.0),
                "bump_stop_contacts": ev.bump_stop_contacts, "lift_off_events": ev.lift_off_events,
                "lq_cost_per_s": run_lq_cost(d.weights(lq), lq.force, rms[c], d.vehicle.system.forces),
                "active_pct": ev.qp["constraint_active_pct"] if ev.qp else None,
            }  # fmt: skip
            rows.append(row)
            act = "-" if row["active_pct"] is None else f"{row['active_pct']:.1f}"
            print(f"   {'none' if lim is None else f'{lim:.0f}':>7s}   {c:12s}   {row['body_acc_pct']:+10.2f}   "
                  f"{row['susp_rear_pct']:+11.2f}   {row['tyre_rear_pct']:+11.2f}   {row['bump_stop_contacts']:10d}   "
                  f"{row['lift_off_events']:9d}   "
                  f"{row['lq_cost_per_s']:9.0f}   {act:>8s}")  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="20 s records, three limits")
    ap.add_argument("--travel", type=float, default=0.08)
    ap.add_argument("--figure", default=None)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-table", action="store_true")
    a = ap.parse_args()
    duration = 20.0 if a.quick else 60.0
    if not a.no_speed:
        speed(duration, a.travel)
    if a.no_table:
        return
    rows = table(duration, a.travel, (1000.0, 2000.0, None) if a.quick else LIMITS)
    if a.figure:
        from ridelab.outputs.plots import fig_mpc_limits

        fig_mpc_limits(rows, a.figure, f"paper vehicle, class E, 30 km/h, bump stops at {a.travel} m")
        print(f"\nwrote {a.figure}")


if __name__ == "__main__":
    main()
