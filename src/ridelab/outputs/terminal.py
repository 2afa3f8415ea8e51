"""What the command line prints (rich tables and lines): a run's results, changes, comfort, road holding, events,
predictive control, faults, the estimator checks, the design and its margins; a road's, an estimate's and an
identification's summary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich import box
from rich.table import Table

from ridelab.models.registry import MODELS
from ridelab.outputs.document import consistency_reason
from ridelab.outputs.files import unit

__all__: list[str] = []  # internal: no public names (see the API reference)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _pct(v: float | None) -> str:
    """A change [%], or "n/a" where it is undefined (null: the passive RMS is zero)."""
    return "n/a" if v is None else f"{v:+.2f}"


def title(metrics: dict[str, Any]) -> str:
    sc = metrics["scenario"]
    preset = sc["vehicle"]["preset"] + (" (estimated parameters)" if sc["vehicle"]["preset"] == "special-vehicle" else "")
    f = metrics["design"]["modal_frequencies_hz"]
    modes = ", ".join(f"{k.replace('_', ' ')} {v:.2f} Hz" for k, v in f.items())
    r = sc["road"]
    iso = f"ISO class {r['iso_class'] or '-'} (Gq(n0) = {r['gq_n0']:.4g} m³)"
    road = iso if r.get("kind", "iso") == "iso" else f"road {r['kind']} (the filters' road model: {iso})"
    speed = f"{r['speed_kmh']:g} km/h"
    profile = r.get("speed_profile")
    if profile and any(v != r["speed_kmh"] for _, v in profile):
        kmh = [v for _, v in profile]
        speed = f"{min(kmh):g}-{max(kmh):g} km/h (speed_profile; designed at {r['speed_kmh']:g})"
    return (
        f"{sc['name']}: {road}, "
        f"{speed}, seed {sc['road']['seed']}, r = {sc['lqr']['force']:.5g} N⁻²\n"
        f"vehicle {sc['vehicle'].get('model', 'half')} car, {preset}: {modes}"
    )


def _table(title: str) -> Table:
    return Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)


def results_table(metrics: dict[str, Any]) -> Table:
    """RMS per controller, simulated beside exact, with units."""
    ctrl = metrics["controllers"]
    names = list(ctrl)
    simulated = "rms" in ctrl[names[0]]
    nonlinear = metrics["scenario"].get("plant", {}).get("model", "linear") != "linear"
    exact = "exact (stationary, linear plant)" if nonlinear else "exact (stationary, no simulation error)"
    t = _table(title(metrics) + "\nRMS per controller" + (f": simulated | {exact}" if simulated else ", exact"))
    t.add_column("signal", no_wrap=True)
    t.add_column("unit", no_wrap=True)
    for c in names:
        if simulated:
            t.add_column(f"{c} sim", justify="right", no_wrap=True)
        t.add_column(f"{c} exact", justify="right", no_wrap=True)
    first = ctrl[names[0]]
    for s in first["rms"] if simulated else first["rms_exact"] or {}:
        row = [s, unit(s)]
        for c in names:
            if simulated:
                row.append(_fmt(ctrl[c]["rms"][s]))
            ex = ctrl[c]["rms_exact"]
            row.append("n/a" if ex is None else _fmt(ex[s]))
        t.add_row(*row)
    return t


def changes_table(metrics: dict[str, Any]) -> Table | None:
    """Change against passive, simulated and exact, beside the paper's published LQG change."""
    ctrl = metrics["controllers"]
    changed = [c for c in ctrl if c != "passive"]
    if not changed:
        return None
    simulated = "change_pct" in ctrl[changed[0]]
    linear_note = "" if metrics["scenario"].get("plant", {}).get("model", "linear") == "linear" else "; exact = the linear plant"
    t = _table("Δ% = change vs passive on the same road; paper = the paper's published LQG Δ%" + linear_note)
    t.add_column("signal", no_wrap=True)
    for c in changed:
        if simulated:
            t.add_column(f"{c} sim", justify="right", no_wrap=True)
        t.add_column(f"{c} exact", justify="right", no_wrap=True)
    t.add_column("paper", justify="right", style="dim", no_wrap=True)
    first = ctrl[changed[0]]
    published = MODELS[metrics["scenario"]["vehicle"].get("model", "half")].published_change_pct
    for s in (first["change_pct"] if simulated else first["change_pct_exact"]) or {}:
        row = [s]
        for c in changed:
            if simulated:
                row.append(_pct(ctrl[c]["change_pct"][s]))
            ex = ctrl[c]["change_pct_exact"]
            row.append("n/a" if ex is None else _pct(ex[s]))
        row.append(f"{published[s]:+.2f}" if s in published else "")
        t.add_row(*row)
    return t


def comfort_table(metrics: dict[str, Any]) -> Table:
    """ISO 2631-1 comfort per controller."""
    ctrl = metrics["controllers"]
    t = _table(
        "Ride comfort, ISO 2631-1:1997 (a_w: Wk-weighted RMS, m/s²; VDV, m/s^1.75; MTVV: largest 1 s running RMS, "
        "m/s²; a_w pitch, roll: We-weighted, rad/s²)"
    )
    t.add_column("controller", no_wrap=True)
    roll = any(e["comfort"] is not None and "a_w_roll" in e["comfort"] for e in ctrl.values())
    cols = ("a_w", "comfort class (Annex C)", "VDV", "MTVV", "crest", "a_w pitch", *(("a_w roll",) if roll else ()), "a_v")
    for col in cols:
        t.add_column(col, justify="right", no_wrap=True)

    def opt(v: float | None) -> str:
        return _fmt(v) if v is not None else "-"

    for c, e in ctrl.items():
        cf = e["comfort"]
        if cf is None:  # (exact statistics of a law that is not linear)
            t.add_row(c, *["n/a"] * len(cols))
            continue
        crest = cf.get("crest_factor")
        t.add_row(
            c, _fmt(cf["a_w"]), cf["class"], _fmt(cf["vdv"]), opt(cf.get("mtvv")),
            f"{crest:.2f}" if crest is not None else "-", opt(cf["a_w_pitch"]),
            *((opt(cf.get("a_w_roll")),) if roll else ()), _fmt(cf["a_v"]),
        )  # fmt: skip
    return t


def holding_table(metrics: dict[str, Any]) -> Table:
    """Road holding (dynamic load coefficient, lift-off probability) and working space."""
    ctrl = metrics["controllers"]
    known: dict[str, Any] = next((e["road_holding"] for e in ctrl.values() if e["road_holding"] is not None), {})
    corners = [k[len("dlc_") :] for k in known if k.startswith("dlc_")]
    t = _table(f"Road holding and suspension working space ({' / '.join(corners)})")
    t.add_column("controller", no_wrap=True)
    for col in ("DLC", "lift-off %", "3σ travel mm", "peak travel mm"):
        t.add_column(col, justify="right", no_wrap=True)

    def per(d: dict[str, Any], key: str, fmt: str, scale: float) -> str:
        return " / ".join(format(scale * d[f"{key}_{c}"], fmt) for c in corners)

    for c, e in ctrl.items():
        rh, tr = e["road_holding"], e["travel"]
        if rh is None or tr is None:
            t.add_row(c, *["n/a"] * 4)
            continue
        peak = per(tr, "peak", ".1f", 1e3) if corners and f"peak_{corners[0]}" in tr else "-"
        t.add_row(c, per(rh, "dlc", ".3f", 1.0), per(rh, "lift_off_probability", ".2f", 100.0),
                  per(tr, "three_sigma", ".1f", 1e3), peak)  # fmt: skip
    return t


def events_table(metrics: dict[str, Any]) -> Table | None:
    """Limit and estimator events per controller (nonlinear plant or faults)."""
    ctrl = metrics["controllers"]
    if not any("events" in e for e in ctrl.values()):
        return None
    t = _table("Events after discard: actuator saturation, bump stops, tyre lift-off; estimator rejections")
    t.add_column("controller", no_wrap=True)
    for col in ("saturation %", "bump-stop contacts", "lift-offs", "airborne s", "P repairs", "rejected %"):
        t.add_column(col, justify="right", no_wrap=True)
    for c, e in ctrl.items():
        ev = e.get("events")
        if ev is None:
            continue
        rej = e.get("estimation", {}).get("rejected_pct")
        counts = (
            str(ev["bump_stop_contacts"]),
            str(ev["lift_off_events"]),
            f"{ev['airborne_s']:.3f}",
            str(ev["covariance_repairs"]),
        )
        t.add_row(c, f"{ev['saturation_pct']:.2f}", *counts, f"{rej:.2f}" if rej is not None else "-")
    return t


def predictive_lines(metrics: dict[str, Any]) -> list[str]:
    """One line per constrained predictive controller: what its exact statistics are of, and (run) how often a
    constraint shaped its moves and how well its QPs were solved.
    """
    lines = []
    for name, entry in metrics["controllers"].items():
        if "rms_exact_law" not in entry:
            continue
        mpc = entry.get("design", {}).get("mpc", {})
        ev = entry.get("events") or {}
        moves = mpc.get("moves", mpc.get("horizon_steps"))
        horizon = f"horizon {mpc.get('horizon_steps')} steps ({1e3 * mpc.get('horizon_s', 0.0):.0f} ms, {moves} free moves)"
        rate = mpc.get("force_rate_limit_n_per_s")
        if rate is not None:
            horizon += f", force rate <= {rate:.3g} N/s"
        law = "dLQR gain" if moves == mpc.get("horizon_steps") else "the blocked plan's first move"
        head = (f"{name}: MPC, {horizon}, preview {mpc.get('preview', 'none')}; exact statistics: of its law without "
                f"constraints ({law})")  # fmt: skip
        if "constraint_active_pct" in ev:
            head += (f"; run: a constraint active in {ev['constraint_active_pct']:.1f} % of samples, "
                     f"{ev['qp_iterations_mean']:.2f} active-set iterations per QP, worst KKT residual "
                     f"{ev['qp_kkt_worst']:.1e}, {ev['qp_not_converged']:.0f} QPs at an iteration cap, "
                     f"LQ cost {entry.get('lq_cost_run_per_s', float('nan')):.0f} /s")  # fmt: skip
        lines.append(head)
    return lines


def fault_lines(metrics: dict[str, Any]) -> list[str]:
    """How much the sensor faults cost each estimating controller against the same run with healthy sensors."""
    lines = []
    for c, entry in metrics["controllers"].items():
        f = entry.get("faults")
        if f is None:
            continue
        deg = f["degradation_pct"]
        est = f["estimation_degradation_pct"]
        worst = max(est, key=lambda k: abs(est[k]))
        lines.append(
            f"Sensor faults vs healthy sensors ({c}, same road and noise): "
            + ", ".join(f"{k} {v:+.2f} %" for k, v in deg.items())
            + f"; estimation error: ddzs {est['ddzs']:+.1f} %, worst {worst} {est[worst]:+.1f} %"
        )
    return lines


def consistency_lines(metrics: dict[str, Any]) -> list[str]:
    """One line per estimator check: NEES, NIS and whiteness against their bands."""
    lines = []
    for name, entry in metrics["controllers"].items():
        est = entry.get("estimation", {})
        for key, label in (("consistency_design_model", "its own design model"), ("consistency", "the scenario's plant")):
            c = est.get(key)
            if c is None:
                continue
            verdict = "CONSISTENT" if c["consistent"] else f"NOT consistent ({consistency_reason(entry, c)})"
            lines.append(
                f"{name}: Kalman filter on {label} ({c['n_runs']} runs): {verdict} — "
                f"NEES {c['nees_mean']:.2f} (95% band [{c['nees_band'][0]:.2f}, {c['nees_band'][1]:.2f}], "
                f"n = {c['nees_expected']}), "
                f"NIS {c['nis_mean']:.2f} ([{c['nis_band'][0]:.2f}, {c['nis_band'][1]:.2f}], m = {c['nis_expected']}), "
                f"whiteness max {c['whiteness_max']:.4f} vs {c['whiteness_bound_family']:.4f} (lags 1-20)"
            )
    return lines


def design_table(metrics: dict[str, Any]) -> Table:
    """Per controller: kind, how its gain was designed, its sampled LQ cost and its margins at the plant input."""
    t = _table(
        "Designs: LQ cost = exact cost per second of the sampled loop on its own weights (design model as truth); "
        "disk margin at the plant input, μ (a scalar block per actuator; beyond two its D-scaled upper bound) | "
        "unstructured σ bound"
    )
    for col in ("controller", "kind", "gain", "actuator", "LTR q N s^0.5", "LQ cost 1/s", "disk α", "α σ-bound", "gains"):
        t.add_column(col, justify="left" if col in ("controller", "kind", "gain") else "right", no_wrap=True)
    for c, e in metrics["controllers"].items():
        dsg = e.get("design", {})
        m = (dsg.get("margins") or {}).get("disk_margin")
        ltr = dsg.get("ltr")
        gains = "-"
        if m is not None:
            hi = m["gain_range"][1]
            gains = f"{m['gain_range'][0]:.3f}-{hi:.3f}" if hi is not None else f">{m['gain_range'][0]:.3f}"
        cost = dsg.get("sampled_lq_cost_per_s")
        t.add_row(
            c, dsg.get("kind", c), dsg.get("gain_design", "-"), "model" if dsg.get("actuator_model") else "-",
            f"{ltr['level']:.4g}" if ltr else "-", f"{cost:.7g}" if cost is not None else "-",
            f"{m['alpha']:.4f}" if m else "-", f"{m.get('alpha_unstructured', float('nan')):.4f}" if m else "-", gains,
        )  # fmt: skip
    return t


def vertical_signal(metrics: dict[str, Any]) -> str:
    """The vehicle's vertical comfort signal (the body acceleration) of a `metrics.json` document: its
    `design.comfort_signals.vertical`; a document from before that key: the first reported signal (that one for
    every vehicle).
    """
    named = (metrics.get("design", {}).get("comfort_signals") or {}).get("vertical")
    if named:
        return str(named)
    first = next(iter(metrics["controllers"].values()))
    return next(iter(first.get("rms_exact") or first.get("rms") or {"": None}))


def margin_lines(metrics: dict[str, Any]) -> list[str]:
    """One line per controller: its multiloop disk margin at the plant input (and its recovery level)."""
    lines = []
    vertical = vertical_signal(metrics)
    for name, entry in metrics["controllers"].items():
        m = entry.get("design", {}).get("margins")
        if m is None:
            continue
        dm = m["disk_margin"]
        hi = dm["gain_range"][1]
        rng = f"gains {dm['gain_range'][0]:.3f}-{hi:.3f}" if hi is not None else f"gains above {dm['gain_range'][0]:.3f}"
        ltr = entry["design"].get("ltr")
        extra = ""
        if ltr is not None:
            extra = f"; loop transfer recovery q = {ltr['level']:.4g} N s^0.5"
            if "cost_pp" in ltr:
                extra += (
                    f" (costs {ltr['cost_pp'][vertical]:+.2f} pp {vertical}; "
                    f"disk margin {ltr['disk_margin_without']:.4f} without)"
                )
        lines.append(f"{name}: disk margin at the plant input α = {dm['alpha']:.4f} ({rng}, ±{dm['phase_deg']:.1f}°){extra}")
    return lines


def estimation_table(metrics: dict[str, Any]) -> Table | None:
    """Estimation error per state beside the filter's predicted std, per estimating controller."""
    ests = {c: e["estimation"] for c, e in metrics["controllers"].items() if "rms_error" in e.get("estimation", {})}
    if not ests:
        return None
    t = Table(
        title="State estimation: RMS error vs the filter's predicted std (P(k|k)), per estimating controller",
        title_justify="left",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    t.add_column("state")
    for c in ests:
        t.add_column(f"{c} RMS error", justify="right")
        t.add_column(f"{c} predicted std", justify="right")
        t.add_column("ratio", justify="right")
    keys = list(dict.fromkeys(k for est in ests.values() for k in est["rms_error"]))  # (designs may differ in states)
    for k in keys:
        row = [k]
        for est in ests.values():
            if k not in est["rms_error"]:
                row += ["-", "-", "-"]
                continue
            v, p = est["rms_error"][k], est["predicted_std"][k]
            row += [_fmt(v), _fmt(p), f"{v / p:.2f}" if p > 0 else "-"]
        t.add_row(*row)
    return t


def road_lines(doc: dict[str, Any]) -> list[str]:
    """The terminal summary of `road.json`: per track the ISO 8608 fit and class and the IRI."""
    out = [f"profile {doc['profile']}: {doc['length_m']:.6g} m at {doc['spacing_m']:.4g} m spacing"]
    for track, t in (("left" if "right" in doc else "track", doc), ("right", doc.get("right"))):
        if t is None:
            continue
        iso = t["iso8608"]
        lo, hi = iso["band_cycles_per_m"]
        out.append(f"{track}: ISO 8608 class {iso['iso_class']}, Gd(n0) = {iso['gd_n0_m3']:.4g} m^3, "
                   f"w = {iso['waviness']:.3f} (fitted over {lo:.3g}-{hi:.3g} cycles/m); "
                   f"IRI {t['iri_m_per_km']:.3f} m/km over {len(t['iri_segments'])} segments of "
                   f"{doc['segment_m']:g} m")  # fmt: skip
    if "mri_m_per_km" in doc:
        out.append(f"MRI (the two paths' mean IRI) {doc['mri_m_per_km']:.3f} m/km")
    return out


def estimate_lines(doc: dict[str, Any]) -> list[str]:
    """The terminal summary of `estimate.json`, the consistency verdict first."""
    c = doc["consistency"]
    verdict = "CONSISTENT: " if c["consistent"] else "NOT consistent: "
    out = [verdict + c["reason"]]
    lv = c["levels"]
    out.append(f"NIS mean {c['nis_mean']:.4g} (band {c['nis_band'][0]:.4g}-{c['nis_band'][1]:.4g}), "
               f"whiteness max {c['whiteness_max']:.3g} (bound {c['whiteness_bound_family']:.3g}); each test at "
               f"{100 * lv['nis_mean']:.3g} %, the verdict at {100 * lv['verdict']:.3g} %")  # fmt: skip
    out.append("normalised innovation variance: " + ", ".join(
        f"{s} {v:.3g}" if v is not None else f"{s} -" for s, v in c["normalised_innovation_var"].items()))  # fmt: skip
    r = doc["road"]
    ci = f" (95 % {r['gq_n0_ci95'][0]:.4g}-{r['gq_n0_ci95'][1]:.4g})" if r["gq_n0_ci95"] else " (given)"
    out.append(f"road: Gq(n0) = {r['gq_n0']:.4g} m^3{ci}, ISO class {r['iso_class']}")
    out.append("offsets: " + ", ".join(f"{s} {o['value']:.4g} ± {o['std']:.2g}" for s, o in doc["offsets"].items()))
    p = doc["profile"]
    if "iri_m_per_km" in p:
        out.append(f"estimated profile: ISO 8608 class {p['iso8608']['iso_class']}, w = {p['iso8608']['waviness']:.3f}, "
                   f"IRI {p['iri_m_per_km']:.3f} m/km")  # fmt: skip
    else:
        out.append(f"estimated profile: {p['note']}")
    out.append(f"{doc['n_samples']} samples at {doc['sample_period_s']:.4g} s, {doc['speed_kmh']:.4g} km/h, "
               f"{doc['lost_rows']} lost rows; log-likelihood {doc['log_likelihood']:.6g}")  # fmt: skip
    return out


def identify_lines(doc: dict[str, Any]) -> list[str]:
    """The terminal summary of `identified.json`: whether the search converged, then each parameter."""
    out = [("CONVERGED: " if doc["converged"] else "NOT converged: ") + doc["message"]
           + f" ({doc['iterations']} iterations, {doc['n_samples']} samples, log-likelihood {doc['log_likelihood']:.8g})"]
    width = max(len(k) for k in doc["parameters"])
    for k, p in doc["parameters"].items():
        rel = 100 * p["std"] / p["value"]
        out.append(f"{k:<{width}}  {p['value']:.6g}  ± {rel:.3g} %  (95 % {p['ci95'][0]:.6g}-{p['ci95'][1]:.6g}; "
                   f"start {p['start']:.4g})")  # fmt: skip
    for v in doc["validation"]:
        cv = f", cross-validated {v['nis_cross_validated']:.4f}" if "nis_cross_validated" in v else ""
        out.append(f"{Path(v['file']).name}: spectral NIS {v['nis']:.4f}{cv} (95 % band {v['nis_band95'][0]:.4f}-"
                   f"{v['nis_band95'][1]:.4f}) {'consistent' if v['consistent'] else 'NOT consistent'}")  # fmt: skip
    return out
