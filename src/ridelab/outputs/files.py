"""Writing a run's outputs (docs/reference/outputs.md) and the terminal table.

Outputs are written into a temporary folder beside `DIR` and moved in only
when all of them are complete, so a failure never leaves a half-written file.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rich import box
from rich.table import Table

from ridelab.control.scenario import Design
from ridelab.models.registry import MODELS
from ridelab.models.vehicle import signal_unit
from ridelab.outputs.document import consistency_reason
from ridelab.outputs.tables import write_csv
from ridelab.parallel import in_parallel, workers
from ridelab.pipeline import RunResult

__all__ = ["write_outputs", "write_analysis", "write_road", "write_estimate", "write_identified"]

FIG_FREQUENCY = "fig_frequency_response.png"
FIG_PSD = "fig_psd.png"
FIG_CONSISTENCY = "fig_consistency.png"
ROAD_FILE = "road.json"
FIG_ROAD_PSD = "fig_road_psd.png"
FIG_IRI = "fig_iri.png"

METRICS_FILE = "metrics.json"
TIMESERIES_FILE = "timeseries.csv"
FIG_PERFORMANCE = "fig_performance.png"
FIG_ESTIMATION = "fig_estimation.png"


def unit(signal: str) -> str:
    """The unit of a reported signal for the tables (`ridelab.models.vehicle.signal_unit`, squares as ²)."""
    return signal_unit(signal).replace("^2", "²")


def timeseries(result: RunResult) -> tuple[list[str], np.ndarray]:
    """Columns and rows of `timeseries.csv`: one row per step after discard.

    Returns
    -------
    header : list of str
        `t`, the road under each tyre (the vehicle's road inputs: half car `road_front, road_rear`),
        `<controller>.<signal>...`.
    data : array, shape (n_rows, n_columns)
    """
    k0 = result.start
    controllers = list(result.metrics["controllers"])
    d = result.design
    r = result.road.r
    header = ["t", *d.system.roads]
    cols = [result.road.t[k0:], *(r[k0:, j] for j in range(r.shape[1]))]
    for c in controllers:
        tr = result.trajectories[c]
        for s in d.signals:
            header.append(f"{c}.{s}")
            cols.append(tr.signals[s][k0:])
    return header, np.column_stack(cols)


#: A figure: draws itself into a folder.
Drawer = Callable[[Path], None]


def write_analysis(design: Design, out_dir: Path, figures: Sequence[Drawer] = ()) -> tuple[dict[str, Any], list[Path]]:
    """`ridelab analyze`'s outputs, written atomically into `out_dir`.

    The exact-only `metrics.json` of `design` is computed while the `figures` are drawn (`drawing_parts`).

    Parameters
    ----------
    design : Design
        The scenario's design.
    out_dir : Path
        The output folder.
    figures : sequence of callable
        The figure drawers.

    Returns
    -------
    document : dict
        The `metrics.json` document.
    files : list of Path
        The files written.
    """
    from ridelab.outputs.document import metrics_document

    def document(tmp: Path) -> dict[str, Any]:
        metrics = metrics_document(design, None, None)
        _write_json(metrics, tmp / METRICS_FILE)
        return metrics

    done: list[dict[str, Any]] = []

    def fill(tmp: Path) -> None:
        done.append(in_parallel([lambda: document(tmp), *drawing_parts(figures, tmp)])[0])

    written = write_files(out_dir, fill)
    return done[0], written


def _write_json(doc: dict[str, Any], path: Path) -> None:
    """A document as strict JSON (no NaN or Infinity: a non-finite number fails here, never in a reader)."""
    path.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def drawing_parts(figures: Sequence[Drawer], folder: Path) -> list[Callable[[], None]]:
    """The figures as parts for `ridelab.parallel.in_parallel`: dealt round-robin to one part per core (each
    part loads matplotlib once and draws its figures into `folder`).
    """
    n = min(len(figures), max(1, workers()))
    groups = [list(figures[i::n]) for i in range(n)]

    def part(group: list[Drawer]) -> Callable[[], None]:
        def draw() -> None:
            for fig in group:
                fig(folder)

        return draw

    return [part(g) for g in groups]


def write_files(out_dir: Path, fill: Callable[[Path], None]) -> list[Path]:
    """Let `fill(folder)` write files into a temporary folder, then move them into `out_dir`."""
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".ridelab-", dir=parent))
    try:
        fill(tmp)
        out_dir.mkdir(parents=True, exist_ok=True)
        written = []
        for f in sorted(tmp.iterdir()):
            os.replace(f, out_dir / f.name)
            written.append(out_dir / f.name)
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: Formats of the time series (`ridelab run --timeseries`).
TIMESERIES_FORMATS = ("csv", "parquet")
TIMESERIES_PARQUET = "timeseries.parquet"


def write_timeseries(result: RunResult, folder: Path, fmt: str = "csv", every: int = 1) -> Path:
    """The time series into `folder`: `timeseries.csv` (9 significant digits) or `timeseries.parquet` (float64
    columns, lossless: byte-stream split and zstd, about half the CSV's size on the paper run), every `every`-th
    step after discard.
    """
    header, data = timeseries(result)
    data = data[:: max(1, int(every))]
    path = folder / timeseries_name(fmt)
    if fmt == "csv":
        write_csv(path, header, data, digits=9)
        return path
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({h: data[:, j] for j, h in enumerate(header)}), path, compression="zstd", compression_level=9,
                   use_byte_stream_split=True, use_dictionary=False)  # fmt: skip
    return path


def write_outputs(
    result: RunResult,
    out_dir: Path,
    figures: bool = True,
    timeseries_format: str = "csv",
    every: int = 1,
    ready: Path | None = None,
) -> list[Path]:
    """Write `metrics.json`, the time series (`write_timeseries`) and the figures into `out_dir`.

    Everything is written to a temporary folder first and moved into
    `out_dir` at the end; on any failure `out_dir` is left as it was. The
    figures are drawn beside the time series (`drawing_parts`). Files already written into the folder
    `ready` while the run was computed (the time series once simulated, the frequency response from the design alone:
    `ready_parts`) are moved in, not written again.

    Parameters
    ----------
    result : RunResult
        The simulated scenario.
    out_dir : Path
        The output folder.
    figures : bool
        Draw the figures.
    timeseries_format : str
        `"csv"` or `"parquet"`.
    every : int
        Write every `every`-th sample of the time series.
    ready : Path or None
        A folder of parts already written.

    Returns
    -------
    list of Path
        The files written.
    """
    done = sorted(ready.iterdir()) if ready is not None else []
    names = {f.name for f in done}

    def files(tmp: Path) -> None:
        if timeseries_name(timeseries_format) not in names:
            write_timeseries(result, tmp, timeseries_format, every)
        _write_json(result.metrics, tmp / METRICS_FILE)

    def fill(tmp: Path) -> None:
        for f in done:
            shutil.move(f, tmp / f.name)
        todo = run_figures(result, skip=sorted(names)) if figures else []
        in_parallel([lambda: files(tmp), *drawing_parts(todo, tmp)])

    return write_files(out_dir, fill)


def timeseries_name(fmt: str) -> str:
    """The time series' file name in format `fmt` (`TIMESERIES_FORMATS`)."""
    return TIMESERIES_FILE if fmt == "csv" else TIMESERIES_PARQUET


def run_figures(result: RunResult, skip: Sequence[str] = ()) -> list[Drawer]:
    """Every figure of a run but those named in `skip` (file names, drawn already), the most expensive first, so
    that dealing them out balances the parts (matplotlib is loaded by the part that draws).
    """
    plots = _Plots()
    d = result.design
    out: list[tuple[str, Drawer]] = []
    if d.scenario.road.exact:  # (simulated over exact PSD: the exact one is the OU road's)
        out.append((FIG_PSD, lambda folder: plots.fig_psd(d, result.trajectories, result.start, folder / FIG_PSD)))
    if result.checks is not None:
        checks = result.checks
        out.append((FIG_CONSISTENCY, lambda folder: plots.fig_consistency(checks, folder / FIG_CONSISTENCY)))
    out.extend((FIG_FREQUENCY, f) for f in analysis_figures(d, list(result.trajectories)))
    estimated = [c for c in d.listed() if c.estimates]
    if estimated:
        out.append((FIG_ESTIMATION, lambda folder: plots.fig_estimation(
            [result.trajectories[c.name] for c in estimated], [c.states for c in estimated], d.vehicle.road_states,
            result.start, folder / FIG_ESTIMATION, unmapped=tuple(s for c in estimated for s in c.preview_states),
        )))  # fmt: skip
    out.append((FIG_PERFORMANCE, lambda folder: plots.fig_performance(result.trajectories, d.vehicle.performance,
                                                                      result.start, folder / FIG_PERFORMANCE)))  # fmt: skip
    return [draw for name, draw in out if name not in skip]


class _Plots:
    """`ridelab.outputs.plots` loaded on first use (so that only the process that draws loads matplotlib)."""

    def __getattr__(self, name: str) -> Any:
        from ridelab.outputs import plots

        return getattr(plots, name)


def analysis_figures(design: Design, controllers: list[str]) -> list[Drawer]:
    """The figures of `ridelab analyze`."""
    plots = _Plots()
    return [lambda folder: plots.fig_frequency_response(design, controllers, folder / FIG_FREQUENCY)]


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
    return (
        f"{sc['name']}: {road}, "
        f"{sc['road']['speed_kmh']:g} km/h, seed {sc['road']['seed']}, r = {sc['lqr']['force']:.5g} N⁻²\n"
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
        horizon = f"horizon {mpc.get('horizon_steps')} steps ({1e3 * mpc.get('horizon_s', 0.0):.0f} ms)"
        head = (f"{name}: MPC, {horizon}, preview {mpc.get('preview', 'none')}; exact statistics: of its law without "
                "constraints (dLQR gain)")  # fmt: skip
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


def write_road(doc: dict[str, Any], tracks: dict[str, Any], out_dir: Path, figures: bool = True) -> list[Path]:
    """`ridelab road`'s outputs (docs/how-to/recorded-data.md), atomically into `out_dir`.

    `road.json` and, with `figures`, the PSD with the class bands and the IRI along the road of the `tracks`,
    drawn side by side.

    Parameters
    ----------
    doc : dict
        The document (`ridelab.roads.roughness.road_document`).
    tracks : dict of str to TrackAnalysis
        Per track name.
    out_dir : Path
        The output folder.
    figures : bool
        Draw the figures.

    Returns
    -------
    list of Path
        The files written.
    """
    plots = _Plots()
    name = Path(str(doc.get("profile", ""))).name

    def fill(tmp: Path) -> None:
        _write_json(doc, tmp / ROAD_FILE)
        if figures:
            in_parallel([
                lambda: plots.fig_road_psd({k: t.iso8608 for k, t in tracks.items()}, tmp / FIG_ROAD_PSD,
                                           f"ISO 8608 displacement PSD: {name}"),
                lambda: plots.fig_iri({k: t.iri for k, t in tracks.items()}, tmp / FIG_IRI, f"IRI (ASTM E1926): {name}"),
            ])  # fmt: skip

    return write_files(out_dir, fill)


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
    return out


#: `ridelab estimate`'s files (docs/how-to/recorded-data.md).
STATES_FILE = "states.parquet"
PROFILE_FILE = "road_profile.csv"
ESTIMATE_FILE = "estimate.json"
FIG_LOG_STATES = "fig_log_states.png"
FIG_LOG_INNOVATIONS = "fig_log_innovations.png"
FIG_LOG_ROAD = "fig_log_road.png"


def states_table(result: Any) -> tuple[list[str], np.ndarray]:
    """`states.parquet`'s columns: `time_s`; per design state `<state>`, `<state>_std`, `<state>_filtered`,
    `<state>_filtered_std`; per acceleration `dd<state>` and `dd<state>_std` (smoothed).
    """
    est, model = result.estimate, result.model
    header, cols = ["time_s"], [result.log.t]
    for j in range(model.n_design):
        s = est.names[j]
        header += [s, f"{s}_std", f"{s}_filtered", f"{s}_filtered_std"]
        cols += [est.smoothed[:, j], est.smoothed_std[:, j], est.filtered[:, j], est.filtered_std[:, j]]
    for j in range(model.n_design, model.n_design + model.n_acc):
        s = est.names[j]
        header += [s, f"{s}_std"]
        cols += [est.smoothed[:, j], est.smoothed_std[:, j]]
    return header, np.column_stack(cols)


def profile_table(result: Any) -> tuple[list[str], np.ndarray]:
    """`road_profile.csv`: `distance_m`, `height_m`, `height_std_m` (the first track), and for a second track
    `height_right_m`, `height_right_std_m`.
    """
    est, model = result.estimate, result.model
    distance = next(iter(result.profiles.values())).distance
    header, cols = ["distance_m", "height_m", "height_std_m"], [distance, est.road[:, 0], est.road_std[:, 0]]
    if len(model.tracks) > 1:
        header += ["height_right_m", "height_right_std_m"]
        cols += [est.road[:, 1], est.road_std[:, 1]]
    return header, np.column_stack(cols)


def write_estimate(result: Any, out_dir: Path, figures: bool = True) -> list[Path]:
    """`ridelab estimate`'s outputs (docs/how-to/recorded-data.md), atomically into `out_dir`.

    `states.parquet`, `road_profile.csv`, `estimate.json` and, with `figures`, the states beside the sensors, the
    innovations, the road profile and (when the profile is long enough for it) its PSD against the ISO classes.

    Parameters
    ----------
    result : LogResult
        The estimated log (`ridelab.recorded.pipeline.estimate_log`).
    out_dir : Path
        The output folder.
    figures : bool
        Draw the figures.

    Returns
    -------
    list of Path
        The files written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    plots = _Plots()
    est, model, log = result.estimate, result.model, result.log

    def tables(tmp: Path) -> None:
        header, data = states_table(result)
        pq.write_table(pa.table({h: data[:, j] for j, h in enumerate(header)}), tmp / STATES_FILE, compression="zstd")
        header, data = profile_table(result)
        write_csv(tmp / PROFILE_FILE, header, data, digits=9)
        _write_json(result.document, tmp / ESTIMATE_FILE)

    def draw_states(tmp: Path) -> None:
        car = result.scenario.car()  # (the states its modes are named by, then the first corner's road)
        wanted = [*dict.fromkeys(car.state_modes), car.corners[0].road_state]
        keep = [est.names.index(s) for s in wanted if s in est.names[: model.n_design]][:6]
        offsets = {s: result.document["offsets"][s]["value"] or 0.0 for s in model.sensors}
        measured = {s: log.sensors[s] - offsets[s] for s in model.sensors}
        plots.fig_log_states(log.t, [est.names[j] for j in keep], est.smoothed[:, keep], est.smoothed_std[:, keep],
                             est.filtered[:, keep], measured, tmp / FIG_LOG_STATES)  # fmt: skip

    def draw_rest(tmp: Path) -> None:
        plots.fig_log_innovations(log.t, model.sensors, est.innovations, est.innovation_std, tmp / FIG_LOG_INNOVATIONS)
        d = next(iter(result.profiles.values())).distance
        plots.fig_log_road(d, {t: (est.road[:, i], est.road_std[:, i]) for i, t in enumerate(model.tracks)},
                           tmp / FIG_LOG_ROAD)  # fmt: skip
        if result.analysis is not None:
            plots.fig_road_psd({k: a.iso8608 for k, a in result.analysis.items()}, tmp / FIG_ROAD_PSD,
                               "ISO 8608 PSD of the road estimated from the log")  # fmt: skip

    def fill(tmp: Path) -> None:
        in_parallel([lambda: tables(tmp), *([lambda: draw_states(tmp), lambda: draw_rest(tmp)] if figures else [])])

    return write_files(out_dir, fill)


def estimate_lines(doc: dict[str, Any]) -> list[str]:
    """The terminal summary of `estimate.json`, the consistency verdict first."""
    c = doc["consistency"]
    verdict = "CONSISTENT: " if c["consistent"] else "NOT consistent: "
    out = [verdict + c["reason"]]
    out.append(f"NIS mean {c['nis_mean']:.4g} (95 % band {c['nis_band95'][0]:.4g}-{c['nis_band95'][1]:.4g}), "
               f"whiteness max {c['whiteness_max']:.3g} (bound {c['whiteness_bound_family']:.3g})")  # fmt: skip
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


IDENTIFIED_FILE = "identified.json"
IDENTIFIED_SCENARIO = "identified.toml"
FIG_IDENTIFIED = "fig_identified.png"
FIG_IDENTIFIED_PSD = "fig_identified_psd.png"


def write_identified(result: Any, out_dir: Path, figures: bool = True, header: str = "") -> list[Path]:
    """`ridelab identify`'s outputs (docs/how-to/identification.md), atomically into `out_dir`.

    `identified.json`, `identified.toml` (the scenario with the identified values) and, with `figures`, the
    parameters against their starts and the sensors' measured PSD beside the identified model's.

    Parameters
    ----------
    result : Identified
        The identification.
    out_dir : Path
        The output folder.
    figures : bool
        Draw the figures.
    header : str
        Comment lines at the top of `identified.toml`.

    Returns
    -------
    list of Path
        The files written.
    """
    from ridelab.recorded.identification import identified_toml

    plots = _Plots()

    def fill(tmp: Path) -> None:
        _write_json(result.document(), tmp / IDENTIFIED_FILE)
        (tmp / IDENTIFIED_SCENARIO).write_text(identified_toml(result, header), encoding="utf-8")
        if figures:
            plots.fig_identified(list(result.keys), result.values, result.ci95(), result.start, tmp / FIG_IDENTIFIED)
            plots.fig_identified_psd(list(result.spectra), tmp / FIG_IDENTIFIED_PSD)

    return write_files(out_dir, fill)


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
