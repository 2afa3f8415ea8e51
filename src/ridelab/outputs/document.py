"""`metrics.json` (docs/reference/outputs.md): the document of a designed scenario from its exact statistics, its simulated
trajectories and its estimator checks (`metrics_document`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ridelab.control.analysis import sampled_lq_cost_rate
from ridelab.control.controllers import ControllerDesign
from ridelab.control.exact import exact_change_pct, exact_statistics, frequency_response_document
from ridelab.control.margins import disk_margin, margins
from ridelab.control.scenario import Design
from ridelab.simulation.comfort import comfort_class, comfort_from_rms, comfort_from_signals
from ridelab.simulation.loop import Events, Trajectory
from ridelab.simulation.metrics import (
    change_pct,
    estimation_errors,
    estimation_errors_predicted,
    first_index,
    rms_table,
    road_holding,
    strict_json,
    working_space,
)
from ridelab.simulation.validation import Consistency
from ridelab.version import __version__

__all__: list[str] = []  # internal: no public names (see the API reference)


def controller_facts(d: Design, ctrl: ControllerDesign, exact_change: dict[str, float] | None) -> dict[str, Any]:
    """`controllers.<name>.design`: kind, gain, sampled LQ cost, margins at the plant input, what recovery cost."""
    lq = d.scenario.lqr_for(ctrl.name)
    if not ctrl.linear:  # (a semi-active law: its cost and margins are those of no linear loop)
        return {**ctrl.facts, "states": list(ctrl.states), "K": None if ctrl.K is None else ctrl.K.tolist(),
                "margins": None, "sampled_lq_cost_per_s": None}  # fmt: skip
    cost = sampled_lq_cost_rate(d.model_of(ctrl), ctrl, d.weights(lq), lq.force, d.dt)
    if ctrl.feedback == "none":
        return {"kind": ctrl.kind, "sampled_lq_cost_per_s": cost}
    assert ctrl.K is not None
    m = margins(d.truth, ctrl, d.dt)
    facts: dict[str, Any] = {
        **ctrl.facts,
        "sampled_lq_cost_per_s": cost,
        "states": list(ctrl.states),
        "K": ctrl.K.tolist(),
        "margins": margins_document(m),
    }
    if ctrl.kalman is not None:
        facts["sensors"] = list(ctrl.kalman.sensors)
        facts["noise_std"] = list(ctrl.kalman.noise_std)
    ltr = facts.get("ltr")
    if ltr is not None and ltr["level"] > 0 and exact_change is not None and ctrl.plain_kalman is not None:
        plain = dataclasses.replace(ctrl, kalman=ctrl.plain_kalman)
        plain_change = exact_change_pct(d, plain)
        without = ltr.get("disk_margin_without")
        facts["ltr"] = {
            **ltr,
            "disk_margin_without": disk_margin(d.truth, plain, d.dt) if without is None else without,
            "change_pct_exact_without": plain_change,
            "cost_pp": {s: exact_change[s] - plain_change[s] for s in d.change_signals},
        }
    return facts


#: A multiloop disk margin below this is flagged in the run's verdict (below it the loop is guaranteed only for gains
#: within 0.74-1.35, phases within +-17 deg, at the actuators together).
MARGIN_FLOOR = 0.3


def verdict_document(controllers: dict[str, dict[str, Any]], vertical: str) -> dict[str, Any]:
    """`metrics.json`'s `verdict`: each controller's change of the vertical comfort signal against passive (exact
    where defined, else simulated) beside its multiloop disk margin at the plant input, the controllers whose margin
    is below `MARGIN_FLOOR` named as fragile, and the line the terminal and the report print first.

    Parameters
    ----------
    controllers : dict
        `metrics.json`'s `controllers` blocks.
    vertical : str
        The vertical comfort signal (`design.comfort_signals.vertical`).

    Returns
    -------
    dict
        `signal`, `margin_floor`, `fragile` (names), `controllers` (`change_pct`, `disk_margin`, `fragile` each) and
        `text`.
    """
    rows: dict[str, dict[str, Any]] = {}
    parts = []
    for name, entry in controllers.items():
        if name == "passive":
            continue
        ch = (entry.get("change_pct_exact") or entry.get("change_pct") or {}).get(vertical)
        dm = ((entry.get("design") or {}).get("margins") or {}).get("disk_margin")
        alpha = None if dm is None else float(dm["alpha"])
        weak = alpha is not None and alpha < MARGIN_FLOOR
        rows[name] = {"change_pct": ch, "disk_margin": alpha, "fragile": weak}
        change = "n/a" if ch is None else f"{ch:+.1f} %"
        if alpha is None:
            margin = "no linear loop"
        elif weak:
            hint = '; ltr = "auto" recovers it' if "estimation" in entry else ""
            margin = f"disk margin {alpha:.3g} — FRAGILE, below {MARGIN_FLOOR:g}{hint}"
        else:
            margin = f"disk margin {alpha:.3g}"
        parts.append(f"{name} {change} ({margin})")
    fragile = [n for n, r in rows.items() if r["fragile"]]
    text = f"{vertical} against passive: " + "; ".join(parts) if parts else "passive only"
    if fragile:
        text = f"FRAGILE: {', '.join(fragile)} — " + text
    return {"signal": vertical, "margin_floor": MARGIN_FLOOR, "fragile": fragile, "controllers": rows, "text": text}


def run_lq_cost(weights: dict[str, float], force_weight: float, rms: dict[str, float], forces: tuple[str, ...]) -> float:
    """The LQ cost rate of a run [cost units / s]: `sum_i q_i rms(z_i)^2 + r sum_j rms(u_j)^2` over the record after
    the discard, the sample mean of the integrand of `ridelab.control.analysis.sampled_lq_cost_rate` (the performance
    outputs and the applied forces are reported signals of every vehicle).
    """
    return float(sum(w * rms[k] ** 2 for k, w in weights.items()) + force_weight * sum(rms[f] ** 2 for f in forces))


def margins_document(m: dict[str, Any]) -> dict[str, Any]:
    """The JSON form of `ridelab.control.margins.margins` (no frequency arrays)."""
    return {k: v for k, v in m.items() if k not in ("frequency_hz", "sigma_max_S")}


def metrics_document(
    d: Design,
    trajs: dict[str, Trajectory] | None,
    checks: dict[str, dict[str, Consistency]] | None,
) -> dict[str, Any]:
    """The `metrics.json` document (docs/reference/outputs.md); `trajs=None` for the exact-only form."""
    sc = d.scenario
    controllers = list(sc.simulation.controllers)
    start = first_index(sc.simulation.dt, sc.simulation.discard)
    record = sc.simulation.duration - sc.simulation.discard
    # exact statistics describe the random road; for an event or a measured track they do not apply (null)
    exact = {
        c: exact_statistics(d, d.controllers[c])
        for c in dict.fromkeys(["passive", *controllers]) if sc.road.exact and d.controllers[c].linear
    }  # fmt: skip
    passive_exact = exact["passive"]["rms_exact"] if exact else None
    passive = rms_table(trajs["passive"], start, d.signals) if trajs is not None else None
    out: dict[str, Any] = {}
    for c in controllers:
        ctrl = d.controllers[c]
        ex = exact.get(c)
        entry: dict[str, Any] = {}
        if trajs is not None and passive is not None:
            tr = trajs[c]
            entry["rms"] = rms_table(tr, start, d.signals)
            if c != "passive":
                entry["change_pct"] = change_pct(entry["rms"], passive, d.change_signals)
            lq = sc.lqr_for(c)
            entry["lq_cost_run_per_s"] = run_lq_cost(d.weights(lq), lq.force, entry["rms"], d.vehicle.system.forces)
        entry["rms_exact"] = ex["rms_exact"] if ex else None
        if ctrl.constrained:
            entry["rms_exact_law"] = ("unconstrained: the exact statistics are those of its law without constraints "
                                      "(the dLQR gain on the same feedback); rms is the constrained run")  # fmt: skip
        if c != "passive":
            entry["change_pct_exact"] = (change_pct(ex["rms_exact"], passive_exact, d.change_signals) if ex and passive_exact
                                         else None)  # fmt: skip
        entry["rms_design_model"] = ex["rms_design_model"] if ex else None
        if trajs is not None:
            tr = trajs[c]
            axes = d.vehicle.comfort
            comfort = comfort_from_signals(
                tr.signals[axes["vertical"]][start:], sc.simulation.dt,
                pitch=tr.signals[axes["pitch"]][start:] if "pitch" in axes else None,
                roll=tr.signals[axes["roll"]][start:] if "roll" in axes else None,
            )  # fmt: skip
            a_w_exact = ex["a_w"] if ex else None
            class_exact = None if a_w_exact is None else comfort_class(a_w_exact)
            entry["comfort"] = {**comfort.as_dict(), "a_w_exact": a_w_exact, "class_exact": class_exact}
            sim = entry["rms"]
            entry["road_holding"] = {
                **road_holding(d.vehicle.corners, sim),
                "exact": road_holding(d.vehicle.corners, ex["rms_exact"]) if ex else None,
            }
            peaks = {k.suspension: float(np.abs(tr.signals[k.suspension][start:]).max()) for k in d.vehicle.corners}
            entry["travel"] = {
                **working_space(d.vehicle.corners, sim, peaks),
                "exact": working_space(d.vehicle.corners, ex["rms_exact"]) if ex else None,
            }
        elif ex is None:  # exact only, for a law that is not linear: nothing to say without simulating
            entry["comfort"] = entry["road_holding"] = entry["travel"] = None
        else:
            entry["comfort"] = comfort_from_rms(ex["a_w"], ex["a_w_pitch"], record, ex["a_w_roll"]).as_dict()
            entry["road_holding"] = road_holding(d.vehicle.corners, ex["rms_exact"])
            entry["travel"] = working_space(d.vehicle.corners, ex["rms_exact"])
        if ctrl.kalman is not None:
            if trajs is not None:
                est: dict[str, Any] = estimation_errors(trajs[c], ctrl.kalman, d.model_of(ctrl).sys,
                                                        d.vehicle.accelerations, start, ctrl.P_filt)  # fmt: skip
            else:
                est = {"predicted_std": estimation_errors_predicted(ctrl.kalman, d.model_of(ctrl).sys, d.vehicle.accelerations,
                                                                    ctrl.P_filt)}  # fmt: skip
            entry["estimation"] = est
        entry["design"] = controller_facts(d, ctrl, entry.get("change_pct_exact"))
        out[c] = entry
    doc: dict[str, Any] = strict_json(
        {
            "version": __version__,
            "scenario": sc.resolved(),
            "controllers": out,
            "frequency_response": frequency_response_document(d, controllers),
            "design": {
                "states": list(d.lqr.states),
                "inputs": list(d.lqr.inputs),
                "K": d.lqr.K.tolist(),
                "lqr_weights": {**d.weights(sc.lqr), "force": sc.lqr.force},
                "lqr_poles_hz": sorted(float(abs(p) / (2 * np.pi)) for p in d.lqr.poles),
                "modal_frequencies_hz": dict(d.vehicle.modes_hz),
                "comfort_signals": dict(d.vehicle.comfort),
                "kalman_gain": sc.kalman.gain,
                "sensors": list(d.kalman.sensors),
                "noise_std": list(d.kalman.noise_std),
                "rear_delay_s": d.delay,
                "road_sigma_m": float(np.sqrt(d.road.variance)),
                "road_input": d.road_input,
            },
            "seed": sc.road.seed,
            "exact_statistics": "applicable" if sc.road.exact else f"not applicable: {sc.road.not_exact_reason()}",
            "nonlinear_controllers": [c for c in controllers if not d.controllers[c].linear],
            "constrained_controllers": [c for c in controllers if d.controllers[c].constrained],
            "verdict": verdict_document(out, d.vehicle.comfort["vertical"]),
        }
    )  # fmt: skip
    if checks is not None:
        add_consistency(doc, checks)
    return doc


def add_plant_metrics(
    metrics: dict[str, Any], d: Design, trajs: dict[str, Trajectory], events: dict[str, Events], fault_free: dict[str, Trajectory]
) -> None:
    """Add `events` per controller, `estimation.rejected_pct` and the fault degradation (in place)."""
    sc = d.scenario
    start = first_index(sc.simulation.dt, sc.simulation.discard)
    for c, entry in metrics["controllers"].items():
        ev = events.get(c)
        if ev is None:
            continue
        entry["events"] = ev.as_dict()
        if "estimation" in entry and ev.rejected_pct is not None:
            entry["estimation"]["rejected_pct"] = ev.rejected_pct
    for c, clean in fault_free.items():
        if c not in metrics["controllers"]:
            continue
        entry = metrics["controllers"][c]
        ctrl = d.controllers[c]
        assert ctrl.kalman is not None
        clean_rms = rms_table(clean, start, d.signals)
        clean_est = estimation_errors(clean, ctrl.kalman, d.model_of(ctrl).sys, d.vehicle.accelerations, start,
                                      ctrl.P_filt)["rms_error"]  # fmt: skip
        faulty_est = entry["estimation"]["rms_error"]
        entry["faults"] = {
            "rms_fault_free": clean_rms,
            "degradation_pct": {s: 100.0 * (entry["rms"][s] / clean_rms[s] - 1.0) for s in d.change_signals},
            "estimation_rms_error_fault_free": clean_est,
            "estimation_degradation_pct": {s: 100.0 * (faulty_est[s] / clean_est[s] - 1.0) for s in clean_est},
        }


def add_consistency(metrics: dict[str, Any], checks: dict[str, dict[str, Consistency]]) -> None:
    """Add each estimator's consistency (plant and design model) to its `estimation` entry (in place)."""
    for c, per in checks.items():
        entry = metrics["controllers"].get(c)
        if entry is not None and "estimation" in entry:
            entry["estimation"]["consistency"] = strict_json(per["plant"].as_dict())
            entry["estimation"]["consistency_design_model"] = strict_json(per["design-model"].as_dict())


def consistency_reason(entry: dict[str, Any], c: dict[str, Any]) -> str:
    """Why an estimator check failed, in words: which statistic left its band and, for a filter with loop transfer
    recovery that over-states its uncertainty, that this is by design.

    Parameters
    ----------
    entry : dict
        The controller's block of `metrics.json` (`controllers.<name>`).
    c : dict
        One of its consistency checks (`estimation.consistency` or `consistency_design_model`).

    Returns
    -------
    str
        Empty for a consistent filter.
    """
    if c["consistent"]:
        return ""
    parts = []
    for stat in ("nees", "nis"):
        mean, (lo, hi) = c[f"{stat}_mean"], c[f"{stat}_band"]
        if mean < lo:
            parts.append(f"{stat.upper()} {mean:.2f} below its band's {lo:.2f}")
        elif mean > hi:
            parts.append(f"{stat.upper()} {mean:.2f} above its band's {hi:.2f}")
    if c["whiteness_max"] > c["whiteness_bound_family"]:
        parts.append(f"innovations coloured ({c['whiteness_max']:.4f} > {c['whiteness_bound_family']:.4f})")
    why = "; ".join(parts) or "outside a band"
    ltr = (entry.get("design") or {}).get("ltr") or {}
    low = c["nis_mean"] < c["nis_band"][0] or c["nees_mean"] < c["nees_band"][0]
    if ltr.get("level", 0) > 0 and low:
        why += (": by design — loop transfer recovery adds fictitious actuator noise to the filter, so it over-states its "
                "uncertainty")  # fmt: skip
    return why
