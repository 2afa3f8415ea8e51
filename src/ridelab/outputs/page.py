"""`ridelab report`: one self-contained HTML page of a run, for colleagues without Python.

The page (Jinja2 template `templates/report.html.j2`) holds the scenario, the change against passive beside the
paper's published values, the RMS values, ISO 2631 comfort, the estimator's consistency, margins, robustness when
a `robustness.json` is there, plant events and fault degradation when present, and every figure of the run
embedded as PNG data: no network, no scripts.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from typing import Any

__all__: list[str] = []  # internal: no public names (see the API reference)

#: Figures of a run folder and their captions, in page order.
FIGURES = {
    "fig_performance.png": "Time histories of the performance outputs, every controller (the paper's Fig. 2).",
    "fig_frequency_response.png": "Road-to-output frequency responses (road in phase on every track).",
    "fig_psd.png": "Response PSDs: simulated (Welch) over exact.",
    "fig_consistency.png": "Estimator consistency: NEES and NIS against their 95 % bands, innovation whiteness.",
    "fig_estimation.png": "True against estimated design states.",
    "fig_robustness.png": "Body-acceleration change over the parameter sweep; input sensitivity.",
}





def _png_size(data: bytes) -> tuple[int, int]:
    """Width and height of a PNG from its IHDR chunk [px]."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)


def _f(v: Any, fmt: str = ".4g") -> str:
    return "n/a" if v is None else format(v, fmt)


def context(metrics: dict[str, Any], robustness: dict[str, Any] | None, figures: dict[str, bytes], source: str) -> dict[str, Any]:
    """The template's values from a run's `metrics.json` (and `robustness.json`) and its figures."""
    from ridelab.models.registry import MODELS
    from ridelab.outputs.document import consistency_reason
    from ridelab.outputs.files import unit
    from ridelab.outputs.terminal import vertical_signal
    from ridelab.version import __version__

    sc = metrics["scenario"]
    ctrl = metrics["controllers"]
    names = list(ctrl)
    changed = [c for c in names if c != "passive"]
    simulated = "rms" in ctrl[names[0]]
    model = sc["vehicle"].get("model", "half")
    published = dict(MODELS[model].published_change_pct)
    first_change = next((ctrl[c].get("change_pct_exact") or ctrl[c].get("change_pct") for c in changed), None) or {}
    vertical = vertical_signal(metrics)
    change_rows = []
    for s in first_change:
        values: list[dict[str, str]] = []
        for c in changed:
            for key in (("change_pct", "change_pct_exact") if simulated else ("change_pct_exact",)):
                v = (ctrl[c].get(key) or {}).get(s)
                values.append({"text": _f(v, "+.2f"), "cls": "" if v is None else ("good" if v < 0 else "bad")})
        change_rows.append({"signal": s, "cells": values, "paper": _f(published.get(s), "+.2f") if s in published else ""})
    signals = list((ctrl[names[0]].get("rms") or ctrl[names[0]].get("rms_exact") or {}).keys())
    rms_rows = []
    for s in signals:
        cells: list[str] = []
        for c in names:
            if simulated:
                cells.append(_f(ctrl[c]["rms"][s]))
            cells.append(_f((ctrl[c].get("rms_exact") or {}).get(s)))
        rms_rows.append({"signal": s, "unit": unit(s), "cells": cells})
    comfort_rows = []
    for c in names:
        cf = ctrl[c].get("comfort") or {}
        comfort_rows.append({"name": c, "cells": [_f(cf.get("a_w")), cf.get("class", "n/a"), _f(cf.get("vdv")),
                                                   _f(cf.get("mtvv")), _f(cf.get("a_v"))]})  # fmt: skip
    consistency_rows = []
    for c in names:
        est = ctrl[c].get("estimation") or {}
        for truth, key in (("plant", "consistency"), ("design model", "consistency_design_model")):
            k = est.get(key)
            if k:
                consistency_rows.append([c, truth, _f(k.get("nees_mean"), ".2f"), _band(k.get("nees_band")),
                                         _f(k.get("nis_mean"), ".2f"), _band(k.get("nis_band")),
                                         "yes" if k.get("consistent") else f"no: {consistency_reason(ctrl[c], k)}"])  # fmt: skip
    margin_rows = []
    for c in changed:
        des = ctrl[c].get("design") or {}
        dm = (des.get("margins") or {}).get("disk_margin")
        ltr = des.get("ltr")
        rec = f"q = {ltr['level']:.4g} N s^0.5" if ltr and ltr.get("level") else "-"
        if dm is None:
            margin_rows.append([c, "n/a", "n/a", "n/a", rec])
            continue
        lo, hi = dm["gain_range"]
        margin_rows.append([c, _f(dm["alpha"], ".3f"), f"{_f(lo, '.3f')} – {_f(hi, '.3f')}", _f(dm["phase_deg"], ".1f"), rec])
    robustness_rows = []
    for c, w in ((robustness or {}).get("worst_case") or {}).items():
        robustness_rows.append([c, "yes" if w["stable_everywhere"] else "NO: " + ", ".join(w["unstable_at"]),
                                _f(w["max_spectral_radius"], ".6f"), w["max_spectral_radius_at"],
                                _f(w.get("worst_body_acc_change_pct"), "+.2f")])  # fmt: skip
    event_rows = []
    for c in names:
        ev = ctrl[c].get("events")
        if ev is None:
            continue
        deg = (ctrl[c].get("faults") or {}).get("degradation_pct", {}).get(vertical)
        event_rows.append([c, _f(ev["saturation_pct"], ".2f"), ev["bump_stop_contacts"], ev["lift_off_events"],
                           _f(ev["airborne_s"], ".3f"), ev["covariance_repairs"], _f(deg, "+.2f")])  # fmt: skip
    figs = []
    for fname, caption in FIGURES.items():
        data = figures.get(fname)
        if data is not None:
            w, h = _png_size(data)
            scale = min(1.0, 1100.0 / w)
            figs.append({"data": base64.b64encode(data).decode("ascii"), "caption": caption,
                         "width": round(w * scale), "height": round(h * scale)})  # fmt: skip
    r = sc["road"]
    road = (f"ISO 8608 class {r.get('iso_class') or '-'} (Gq(n0) = {r['gq_n0']:.4g} m³)" if r.get("kind", "iso") == "iso"
            else f"road {r['kind']}") + f" at {r['speed_kmh']:g} km/h"  # fmt: skip
    sim = sc["simulation"]
    return {
        "name": sc["name"], "version": __version__, "vehicle": f"{model} car, {sc['vehicle']['preset']}", "road": road,
        "seed": metrics["seed"], "dt": sim["dt"], "duration": sim["duration"], "discard": sim["discard"],
        "summary": _summary(ctrl, changed, vertical, metrics.get("verdict")), "controllers": names, "changed": changed,
        "simulated": simulated,
        "published": bool(published) and bool(set(published) & set(first_change)), "change_rows": change_rows,
        "rms_rows": rms_rows, "comfort_rows": comfort_rows, "consistency_rows": consistency_rows,
        "margin_rows": margin_rows, "robustness_rows": robustness_rows, "event_rows": event_rows, "figures": figs,
        "exact_applicable": metrics.get("exact_statistics", "applicable") == "applicable",
        "exact_note": metrics.get("exact_statistics", ""), "source": source,
    }  # fmt: skip


def _band(b: Any) -> str:
    return "n/a" if not b else f"[{b[0]:.2f}, {b[1]:.2f}]"


def _summary(ctrl: dict[str, Any], changed: list[str], vertical: str, verdict: dict[str, Any] | None = None) -> str:
    """The run's verdict (`metrics.json`'s `verdict`: fragile controllers first), else one sentence per controller:
    its change of `vertical` (the body acceleration) and its disk margin."""
    if verdict is not None:
        return str(verdict["text"]) + "."
    parts = []
    for c in changed:
        ch = ctrl[c].get("change_pct_exact") or ctrl[c].get("change_pct") or {}
        dm = ((ctrl[c].get("design") or {}).get("margins") or {}).get("disk_margin")
        margin = f", disk margin {dm['alpha']:.2f}" if dm else ""
        if ch.get(vertical) is not None:
            parts.append(f"{c}: body acceleration {ch[vertical]:+.1f} % against passive{margin}")
    return "; ".join(parts) + "." if parts else "Passive only."


def render(ctx: dict[str, Any]) -> str:
    """The HTML page (Jinja2, autoescaped)."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.PackageLoader("ridelab", "templates"), autoescape=True,
                             undefined=jinja2.StrictUndefined)  # fmt: skip
    return env.get_template("report.html.j2").render(**ctx)


def from_folder(folder: Path) -> str:
    """The page of a run folder (`metrics.json`, optionally `robustness.json`, and the figures there)."""
    folder = Path(folder)
    metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    rob_path = folder / "robustness.json"
    robustness = json.loads(rob_path.read_text(encoding="utf-8")) if rob_path.exists() else None
    figures = {name: (folder / name).read_bytes() for name in FIGURES if (folder / name).exists()}
    return render(context(metrics, robustness, figures, str(folder)))


#: Figures of an estimate folder (`ridelab estimate`) and their captions, in page order.
ESTIMATE_FIGURES = {
    "fig_log_states.png": "Estimated states (smoothed with ±2σ, filtered) beside the measured sensors (offsets removed).",
    "fig_log_innovations.png": "Innovations with their ±2σ.",
    "fig_log_road.png": "The road profile reconstructed from the log, ±2σ.",
    "fig_road_psd.png": "The reconstructed profile's ISO 8608 PSD against the classes.",
}


def estimate_context(doc: dict[str, Any], figures: dict[str, bytes], source: str) -> dict[str, Any]:
    """The estimate template's values from `estimate.json` and its figures."""
    from ridelab.version import __version__

    c = doc["consistency"]
    rows = [{"sensor": s, "nvar": _f(v, ".3f"), "missing": doc["missing"].get(s, 0),
             "offset": _f(doc["offsets"][s]["value"]), "offset_std": _f(doc["offsets"][s]["std"], ".2g")}
            for s, v in c["normalised_innovation_var"].items()]  # fmt: skip
    r, p = doc["road"], doc["profile"]
    profile = (f"The reconstructed profile: ISO 8608 class {p['iso8608']['iso_class']}, Gd(n0) = "
               f"{p['iso8608']['gd_n0_m3']:.4g} m³, waviness {p['iso8608']['waviness']:.3f}; IRI {p['iri_m_per_km']:.3f} m/km."
               if "iri_m_per_km" in p else f"The reconstructed profile: {p.get('note', '')}")  # fmt: skip
    figs = []
    for name, caption in ESTIMATE_FIGURES.items():
        data = figures.get(name)
        if data is not None:
            w, h = _png_size(data)
            figs.append({"data": base64.b64encode(data).decode("ascii"), "caption": caption, "width": w, "height": h})
    return {
        "log": Path(str(doc["log"])).name, "version": __version__, "vehicle": f"{doc.get('vehicle', '')} car",
        "n_samples": doc["n_samples"], "period": _f(doc["sample_period_s"]), "speed": _f(doc["speed_kmh"]),
        "lost_rows": doc.get("lost_rows", 0), "delay": _f(doc.get("wheelbase_delay_s")), "consistent": c["consistent"],
        "reason": c["reason"], "sensor_rows": rows, "nis_mean": _f(c["nis_mean"]),
        "nis_band": f"{_f(c['nis_band'][0])}-{_f(c['nis_band'][1])}", "whiteness": _f(c["whiteness_max"], ".3g"),
        "whiteness_bound": _f(c.get("whiteness_bound_family"), ".3g"), "gq_n0": _f(r["gq_n0"]),
        "gq_ci": f"{_f(r['gq_n0_ci95'][0])}-{_f(r['gq_n0_ci95'][1])}" if r.get("gq_n0_ci95") else "",
        "iso_class": r["iso_class"], "profile": profile, "figures": figs, "source": source,
    }  # fmt: skip


def from_estimate_folder(folder: Path) -> str:
    """The page of an estimate folder (`estimate.json` and the figures there)."""
    import jinja2

    folder = Path(folder)
    doc = json.loads((folder / "estimate.json").read_text(encoding="utf-8"))
    figures = {name: (folder / name).read_bytes() for name in ESTIMATE_FIGURES if (folder / name).exists()}
    env = jinja2.Environment(loader=jinja2.PackageLoader("ridelab", "templates"), autoescape=True,
                             undefined=jinja2.StrictUndefined)  # fmt: skip
    return env.get_template("estimate.html.j2").render(**estimate_context(doc, figures, str(folder)))
