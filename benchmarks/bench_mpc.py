"""Constrained MPC (kind ``mpc``) against clipped LQG on the paper vehicle: the cost of the QP per step, and what the
constraints buy.

1. Speed: the paper scenario on the nonlinear plant (2 kN force limit, 0.08 m travel to the bump stops, class E,
   30 km/h), 60 s at 1 kHz, one process: the clipped dLQG run through the compiled kernel beside the MPC run with
   horizons 10, 20 and 50 steps and 0.3 s (300 steps; beyond 20 steps 20 free moves, `ridelab.mpc.blocking`), the
   last also with a force rate limit of 200 kN/s (the QP solved in the kernel every sample, warm-started). Prints
   seconds, us per step, the ratio to the dLQG run (issue 19's target: within 5x at N = 20; issue 30's: within 10x at
   0.3 s, worst KKT residual <= 1e-9), the share of samples a constraint shaped, the active-set iterations per QP and
   the worst KKT residual of any solve.
2. What it buys: for force limits 500 N .. unlimited, passive, clipped LQG, clipped dLQG, MPC (N = 20) and MPC with
   the 0.456 s wheelbase preview (beside the clipped ``preview_lqg``) and MPC with a look-ahead road sensor 5 m ahead
   of the front wheels (``mpc_ahead``, 1 mm noise) on the same road: the body acceleration's change
   against passive [%], the rear suspension travel's, the bump-stop contacts and the LQ cost rate of the run
   (``controllers.<c>.lq_cost_run_per_s``). ``--travel 0.03`` reruns the table with the issue's tighter bump stops.
   ``--figure PATH`` draws the table (:func:`ridelab.outputs.plots.fig_mpc_limits`).
3. Issue 30's tight-stop target (``--targets``): 0.03 m to the bump stops, 2 kN: the 0.3 s look-ahead MPC (5 m
   ahead, recovered by default) against clipped dLQG (fewer bump-stop contacts) and against its own law without
   constraints on the same plant (no force limit, soft limits beyond reach: at least half its body-acceleration
   gain), beside the 0.3 s MPC without preview.

Run: ``python benchmarks/bench_mpc.py [--quick] [--travel 0.08] [--targets] [--no-table]
[--figure examples/data/figures/fig_mpc_limits.png]``.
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
#: Issue 30: a 0.3 s horizon at 1 kHz within this many times the dLQG loop's time per step; its worst KKT residual.
TARGET_RATIO_LONG = 10.0
TARGET_KKT = 1e-9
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
    ctrls = {"dlqg": {"kind": "dlqg"}, **{f"mpc{h}": {"kind": "mpc", "horizon": h} for h in (10, 20, 50)},
             "mpc300": {"kind": "mpc", "horizon_s": 0.3}, "mpc300r": {"kind": "mpc", "horizon_s": 0.3, "force_rate_limit": 2e5}}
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
    print("   horizon          moves   s        us/step   x dLQG   active %   iters/QP   worst KKT   not converged")
    for key, label in (("mpc10", "10"), ("mpc20", "20"), ("mpc50", "50"), ("mpc300", "300 (0.3 s)"),
                       ("mpc300r", "300, rate")):  # fmt: skip
        t, rec = best[key], recs[key]
        q = qp_events(rec.qp, n - start)
        prob = d.controllers[key].mpc
        flag = ""
        if key == "mpc20":
            flag = f"  (target <= {TARGET_RATIO:.0f}x: {'met' if t / t_lqg <= TARGET_RATIO else 'NOT met'})"
        elif key.startswith("mpc300"):
            ok = t / t_lqg <= TARGET_RATIO_LONG and q["qp_kkt_worst"] <= TARGET_KKT
            flag = f"  (target <= {TARGET_RATIO_LONG:.0f}x, KKT <= {TARGET_KKT:.0e}: {'met' if ok else 'NOT met'})"
        print(f"   {label:14s}   {len(prob.knots):5d}   {t:6.3f}   {1e6 * t / n:7.2f}   {t / t_lqg:6.2f}   "
              f"{q['constraint_active_pct']:8.1f}   {q['qp_iterations_mean']:8.2f}   {q['qp_kkt_worst']:9.1e}   "
              f"{q['qp_not_converged']:.0f}{flag}")  # fmt: skip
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


def targets(duration: float) -> None:
    """Issue 30's tight-stop target: 0.03 m stops, 2 kN (module doc, 3.)."""
    ahead = {"kind": "mpc", "horizon_s": 0.3, "preview": "lookahead", "preview_distance": AHEAD_M}
    ctrls = {"dlqg": {"kind": "dlqg"}, "mpc300": {"kind": "mpc", "horizon_s": 0.3}, "mpc300_ahead": ahead}
    free = {"mpc300_ahead_free": {**ahead, "travel_limit": 10.0}, "mpc300_free": {"kind": "mpc", "horizon_s": 0.3,
                                                                                  "travel_limit": 10.0}}  # fmt: skip
    print(f"\n3. tight stops (0.03 m), 2 kN, {duration:.0f} s (5 s discarded), one road: 0.3 s horizons (20 free moves)")
    res: dict[str, tuple[float, int]] = {}
    for lim, cs in ((2000.0, ctrls), (None, free)):
        d = design(scenario(lim, 0.03, duration, cs))
        sim = simulate_scenario(d)
        start = first_index(d.dt, d.scenario.simulation.discard)
        rms = {c: float(np.sqrt(np.mean(tr.signals["body_acc"][start:] ** 2))) for c, tr in sim.trajectories.items()}
        for c in cs:
            res[c] = (100.0 * (rms[c] / rms["passive"] - 1.0), sim.events[c].bump_stop_contacts)
        res.setdefault("passive", (0.0, sim.events["passive"].bump_stop_contacts))
    print("   controller                         body_acc %   bump stops")
    for c, label in (("passive", "passive"), ("dlqg", "clipped dLQG, 2 kN"), ("mpc300", "MPC 0.3 s, 2 kN"),
                     ("mpc300_free", "its law without constraints"), ("mpc300_ahead", "look-ahead MPC 0.3 s, 2 kN"),
                     ("mpc300_ahead_free", "its law without constraints")):  # fmt: skip
        print(f"   {label:32s}   {res[c][0]:+10.2f}   {res[c][1]:10d}")
    for c in ("mpc300", "mpc300_ahead"):
        fewer = res[c][1] < res["dlqg"][1]
        half = res[c][0] <= 0.5 * res[f"{c}_free"][0]
        print(f"   {c}: contacts {res[c][1]} against clipped dLQG's {res['dlqg'][1]} ({'fewer' if fewer else 'NOT fewer'}); "
              f"body {res[c][0]:+.2f} % against half its unconstrained law's {0.5 * res[f'{c}_free'][0]:+.2f} % "
              f"({'met' if half else 'NOT met'})")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="20 s records, three limits")
    ap.add_argument("--travel", type=float, default=0.08)
    ap.add_argument("--figure", default=None)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--no-table", action="store_true")
    ap.add_argument("--targets", action="store_true", help="issue 30's tight-stop targets (3.)")
    a = ap.parse_args()
    duration = 20.0 if a.quick else 60.0
    if not a.no_speed:
        speed(duration, a.travel)
    if a.targets:
        targets(duration)
    if a.no_table:
        return
    rows = table(duration, a.travel, (1000.0, 2000.0, None) if a.quick else LIMITS)
    if a.figure:
        from ridelab.outputs.plots import fig_mpc_limits

        fig_mpc_limits(rows, a.figure, f"paper vehicle, class E, 30 km/h, bump stops at {a.travel} m")
        print(f"\nwrote {a.figure}")


if __name__ == "__main__":
    main()
