"""Figures (the only module that imports matplotlib).

* `fig_performance` — like the paper's Fig. 2: the five performance
  outputs, passive vs every controller, over time.
* `fig_estimation` — true vs Kalman-estimated design states (every estimating controller).
* `fig_frequency_response` — road-to-output magnitude, modes marked.
* `fig_psd` — simulated (Welch) over exact response PSDs.
* `fig_consistency` — NEES/NIS against their bands, innovation whiteness.
* `fig_robustness` — parameter sweep and input sensitivity.
* `fig_road_psd` — a profile's ISO 8608 PSD, its fit, the class bands.
* `fig_iri` — a profile's IRI along the road.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

__all__ = [
    "fig_performance", "fig_estimation", "fig_frequency_response", "fig_psd", "fig_consistency",
    "fig_robustness", "fig_tuning", "fig_sweep", "fig_road_psd", "fig_iri", "fig_log_states",
    "fig_log_innovations", "fig_log_road", "fig_identified", "fig_identified_psd", "fig_mpc_limits",
]

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ridelab.simulation.loop import Trajectory

if TYPE_CHECKING:
    from ridelab.control.scenario import Design
    from ridelab.roads.roughness import IriResult, Iso8608Fit
    from ridelab.simulation.validation import Consistency
    from ridelab.studies.robustness import SweepPoint
    from ridelab.studies.tuning import TuningResult

_ANGLES = ("phi", "theta")


def _signal_unit(name: str) -> tuple[str, float]:
    """Display unit and scale of an output (`ridelab.models.vehicle.signal_unit`; deflections in mm)."""
    from ridelab.models.vehicle import signal_unit

    u = signal_unit(name)
    return ("mm", 1e3) if u == "m" else (u.replace("^2", "²"), 1.0)


def _state_unit(name: str) -> tuple[str, float]:
    """Display unit and scale of a design state, by its name: angles (`phi`, `theta`) mrad, their rates rad/s,
    displacements and road heights mm, velocities m/s, actuator forces (`F...`) N.
    """
    if name.startswith("F"):
        return "N", 1.0
    if name in _ANGLES:
        return "mrad", 1e3
    if name.startswith("d"):
        return ("rad/s", 1.0) if name[1:] in _ANGLES else ("m/s", 1.0)
    return "mm", 1e3


def _subplots(*args: Any, **kwargs: Any) -> tuple[Any, Any]:
    """`plt.subplots` with fixed margins and gaps in inches (a layout engine draws every figure twice or more to
    place it; these figures have known contents).
    """
    fig, axes = plt.subplots(*args, **kwargs)
    w, h = fig.get_size_inches()
    rows, cols = (*args, 1, 1)[:2]
    left, right, bottom, top, gap_w, gap_h = 0.75, 0.2, 0.5, 0.6, 0.75, 0.75  # room for a suptitle
    axis_w = (w - left - right - (cols - 1) * gap_w) / cols
    axis_h = (h - bottom - top - (rows - 1) * gap_h) / rows
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                        wspace=gap_w / axis_w, hspace=gap_h / axis_h)  # fmt: skip
    return fig, axes


def _save(fig: Any, path: Path, dpi: int) -> None:
    """Write a PNG fast (zlib level 1: a somewhat larger file, several times less time) and free the figure."""
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 1})
    plt.close(fig)


def _log_ticks(ax: Any) -> None:
    """Log axes with a few ticks: majors at most every decade of ~7, unlabelled minors at 2 and 5.

    matplotlib's default puts a tick artist (line and label) at every integer multiple, on every decade:
    on axes spanning many decades drawing them is most of a figure's time.
    """
    from matplotlib.ticker import LogLocator, NullFormatter

    for axis, scale in ((ax.xaxis, ax.get_xscale()), (ax.yaxis, ax.get_yscale())):
        if scale == "log":
            axis.set_major_locator(LogLocator(base=10.0, numticks=7))
            axis.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0), numticks=7))
            axis.set_minor_formatter(NullFormatter())


def _thin(x: np.ndarray, y: np.ndarray, width_px: int = 1200) -> tuple[np.ndarray, np.ndarray]:
    """A line of many points reduced to its minimum and maximum per pixel column (drawn, it looks the same).

    Parameters
    ----------
    x : array, shape (n,)
        Abscissae, increasing.
    y : array, shape (n,)
        Ordinates.
    width_px : int
        Columns to keep (more than the figure's width in pixels).
    """
    n = x.size
    if n <= 4 * width_px:
        return x, y
    per = n // width_px
    m = per * width_px
    yb = y[:m].reshape(width_px, per)
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)
    base = np.arange(width_px) * per
    first, second = np.minimum(lo, hi) + base, np.maximum(lo, hi) + base
    idx = np.concatenate([np.stack([first, second], axis=1).ravel(), np.arange(m, n)])
    return x[idx], y[idx]


def _window(t: np.ndarray, start: int, seconds: float) -> slice:
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    return slice(start, min(t.size, start + round(seconds / dt)))


def fig_performance(
    trajs: dict[str, Trajectory], signals: tuple[str, ...], start: int, path: Path, seconds: float = 10.0
) -> None:
    """A panel of time histories per performance output, every controller of the run.

    The half car's five are the paper's Fig. 2 (passive vs LQG).

    Parameters
    ----------
    trajs : dict of str to Trajectory
        By controller name (passive drawn grey).
    signals : tuple of str
        The outputs drawn (the vehicle's performance outputs).
    start : int
        First sample shown (after `discard`).
    path : Path
        PNG to write.
    seconds : float
        Length of the window shown [s].
    """
    fig, axes = _subplots(len(signals), 1, figsize=(9, 2.2 * len(signals)), sharex=True, squeeze=False)
    axes = axes[:, 0]
    first = next(iter(trajs.values()))
    w = _window(first.t, start, seconds)
    for j, (ax, sig) in enumerate(zip(axes, signals, strict=True)):
        title, (unit, scale) = f"{chr(ord('a') + j)}) {sig.replace('_', ' ')}", _signal_unit(sig)
        for i, (name, tr) in enumerate(trajs.items()):
            style = {"color": "0.45" if name == "passive" else f"C{i}", "lw": 0.9}
            label = name + (" (Kalman filter)" if tr.x_est is not None else "")
            ax.plot(*_thin(tr.t[w], tr.signals[sig][w] * scale), label=label, **style)
        ax.set_title(title, loc="left", fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    _save(fig, path, 110)


def fig_estimation(
    trajs: list[Trajectory],
    states_of: list[tuple[str, ...]],
    road_states: tuple[str, ...],
    start: int,
    path: Path,
    seconds: float = 5.0,
    unmapped: tuple[str, ...] = (),
) -> None:
    """True vs estimated design states of every estimating run, one panel per state (of the first run).

    Parameters
    ----------
    trajs : list of Trajectory
        Each with `x_est`.
    states_of : list of tuple of str
        The names of each run's estimated states.
    road_states : tuple of str
        The design states that are road heights (in road-input order).
    start : int
        First sample shown.
    path : Path
        PNG to write.
    seconds : float
        Window length [s].
    unmapped : tuple of str
        Design states without a truth (a preview model's delay states): not drawn.
    """
    if not trajs or any(tr.x_est is None for tr in trajs):
        raise ValueError("every trajectory needs an estimate")
    tr = trajs[0]
    design_states = tuple(s for s in states_of[0] if s not in unmapped)
    truth = tr.design_state(design_states, road_states)
    w = _window(tr.t, start, seconds)
    n = len(design_states)
    fig, axes = _subplots((n + 1) // 2, 2, figsize=(11, 2.0 * ((n + 1) // 2)), sharex=True)
    for j, (ax, name) in enumerate(zip(axes.flat, design_states, strict=False)):
        unit, scale = _state_unit(name)
        ax.plot(*_thin(tr.t[w], truth[w, j] * scale), color="k", lw=0.9, label="true")
        for i, (te, names) in enumerate(zip(trajs, states_of, strict=True)):
            assert te.x_est is not None
            if name in names:
                ax.plot(*_thin(te.t[w], te.x_est[w, names.index(name)] * scale), color=f"C{i}", lw=0.9, ls="--",
                        label=f"{te.controller} estimate")  # fmt: skip
        ax.set_title(name, loc="left", fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    _save(fig, path, 110)


def _mark_modes(ax: plt.Axes, modes: dict[str, float]) -> None:
    for k, f in modes.items():
        ax.axvline(f, color="0.6", ls=":", lw=0.8)
        ax.text(
            f,
            1.0,
            k.replace("wheel_hop_", "hop ").replace("_", " "),
            transform=ax.get_xaxis_transform(),
            rotation=90,
            va="top",
            ha="right",
            fontsize=7,
            color="0.4",
        )


def fig_frequency_response(design: Design, controllers: list[str], path: Path) -> None:
    """Road-to-output magnitude, 0.1-30 Hz, log axes, passive / LQR / LQG (the road in phase on every wheel track).

    Body acceleration and the body's rotations (pitch, roll) per metre of road,
    suspension deflection per metre, dynamic tyre load `kt |zu - q|` per metre
    (every corner); the modal frequencies marked.

    Parameters
    ----------
    design : Design
        The scenario's design.
    controllers : list of str
        The controllers drawn.
    path : Path
        PNG to write.
    """
    from ridelab.control.exact import controller_loop
    from ridelab.control.frequency import frequency_response

    f = np.geomspace(0.1, 30.0, 600)
    delay = design.delay
    car = design.vehicle
    rotations = [o for axis, o in car.comfort.items() if axis != "vertical"]
    corners = car.corners
    signals = [car.comfort["vertical"], *rotations, *(k.suspension for k in corners), *(k.tyre for k in corners)]
    kt = {k.tyre: k.tyre_stiffness for k in corners}
    modes = dict(car.modes_hz)
    fig, axes = _subplots(2, 2, figsize=(11, 7.5), sharex=True)
    panels = [
        (axes[0, 0], [car.comfort["vertical"]], "body acceleration", "(m/s²)/m"),
        (axes[0, 1], rotations, "body rotation: " + (", ".join(rotations) or "none (no rotation)"), "(rad/s²)/m"),
        (axes[1, 0], [k.suspension for k in corners], "suspension deflection", "m/m"),
        (axes[1, 1], [k.tyre for k in corners], "dynamic tyre load", "N/m"),
    ]
    styles = ("-", ":", "-.", (0, (5, 1)))
    for i, c in enumerate(dict.fromkeys(["passive", *(c for c in controllers if design.controllers[c].linear)])):
        loop = controller_loop(design, design.controllers[c], signals)
        H = np.abs(frequency_response(loop, f, delay))
        color, ls = ("0.3", "-") if c == "passive" else (f"C{i}", "--" if design.controllers[c].estimates else "-")
        for ax, names, _, _ in panels:
            top = max(float(H[:, signals.index(nm)].max()) for nm in names) if names else 0.0
            for k, name in enumerate(names):
                if H[:, signals.index(name)].max() < 1e-8 * top:  # (no response to this road: e.g. roll, in phase)
                    continue
                ax.loglog(f, H[:, signals.index(name)] * kt.get(name, 1.0), color=color,
                          ls=ls if k == 0 else styles[k % len(styles)], lw=1.0,
                          label=f"{c} {name}" if len(names) > 1 else c)  # fmt: skip
    for ax, names, title, unit in panels:
        if not names:
            ax.set_visible(False)
            continue
        _log_ticks(ax)
        ax.set_title(title, loc="left", fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3, which="both")
        _mark_modes(ax, modes)
        ax.legend(fontsize=7, loc="lower left")
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    fig.suptitle(f"Road-to-output frequency response (rear axle's input delayed {delay:.3f} s)", fontsize=11)
    _save(fig, path, 110)


def fig_psd(design: Design, trajs: dict[str, Trajectory], start: int, path: Path) -> None:
    """Response PSDs: Welch estimate of the simulation over the exact PSD.

    Parameters
    ----------
    design : Design
        The scenario's design.
    trajs : dict of str to Trajectory
        By controller name.
    start : int
        First sample of the estimate (after `discard`).
    path : Path
        PNG to write.
    """
    from ridelab.control.exact import controller_loop
    from ridelab.control.frequency import response_psd
    from ridelab.simulation.metrics import welch_psd

    dt = design.scenario.simulation.dt
    delay = design.delay
    car = design.vehicle
    first = car.corners[0]
    rotation = [o for axis, o in car.comfort.items() if axis != "vertical"][:1] or [car.corners[-1].suspension]
    signals = [car.comfort["vertical"], *rotation, first.suspension, first.tyre]
    from ridelab.models.vehicle import signal_unit

    units = {s: (f"({u})²/Hz" if "/" in u else f"{u}²/Hz").replace("^2", "²") for s in signals for u in [signal_unit(s)]}
    f = np.geomspace(0.1, min(50.0, 0.5 / dt), 500)
    fig, axes = _subplots(2, 2, figsize=(11, 7.5), sharex=True)
    for i, c in enumerate(trajs):
        linear = design.controllers[c].linear  # (a semi-active law has no exact PSD: its simulation alone)
        G = (
            response_psd(controller_loop(design, design.controllers[c], signals), f, design.road, design.speed, delay)
            if linear
            else None
        )
        for j, (ax, s) in enumerate(zip(axes.flat, signals, strict=True)):
            x = trajs[c].signals[s][start:]
            fw, Pw = welch_psd(x, dt, 8.0)
            keep = (fw >= f[0]) & (fw <= f[-1])
            ax.loglog(fw[keep], Pw[keep], color=f"C{i}", lw=0.7, alpha=0.5, label=f"{c} simulated (Welch)" if j == 0 else None)
            if G is not None:
                ax.loglog(f, G[:, j], color=f"C{i}", lw=1.3, label=f"{c} exact" if j == 0 else None)
    for ax, s in zip(axes.flat, signals, strict=True):
        _log_ticks(ax)
        ax.set_title(s, loc="left", fontsize=10)
        ax.set_ylabel(units[s])
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    for ax in axes[1]:
        ax.set_xlabel("frequency [Hz]")
    _save(fig, path, 110)


def fig_consistency(by_controller: dict[str, dict[str, Consistency]], path: Path) -> None:
    """NEES and NIS per step against their 95% bands, and innovation whiteness (a row per filter and truth).

    Parameters
    ----------
    by_controller : dict of str to dict of str to Consistency
        Per estimating controller, its checks by truth.
    path : Path
        PNG to write.
    """
    checks = {f"{c} on {truth}": chk for c, per in by_controller.items() for truth, chk in per.items()}
    fig, axes = _subplots(len(checks), 3, figsize=(13, 3.3 * len(checks)), squeeze=False)
    for row, (name, c) in enumerate(checks.items()):
        k = np.arange(c.nees_series.size)
        for ax, series, band, label, expected in (
            (axes[row, 0], c.nees_series, c.nees_band, "NEES", c.nees_dof or c.n_states),
            (axes[row, 1], c.nis_series, c.nis_band, "NIS", c.n_sensors),
        ):
            ax.plot(*_thin(k, series), lw=0.5, color="C0")
            ax.axhspan(*band, color="C2", alpha=0.2, label="95% band")
            ax.axhline(expected, color="k", lw=0.8, ls="--")
            ax.set_title(f"{name}: {label} ({c.n_runs} runs), mean {series.mean():.2f}", loc="left", fontsize=8)
            ax.set_xlabel("step")
            ax.legend(fontsize=7, loc="upper right")
        ax = axes[row, 2]
        lags = np.arange(1, c.whiteness.size + 1)
        ax.vlines(lags, 0.0, c.whiteness, color="C0", lw=2.0)  # one artist for every lag (bars: one each)
        for b, ls, label in ((c.whiteness_bound, "--", "±1.96/√K"), (c.whiteness_bound_family, ":", "family-wise 95%")):
            ax.axhline(b, color="C3", ls=ls, lw=0.8, label=label)
            ax.axhline(-b, color="C3", ls=ls, lw=0.8)
        ax.set_title(f"{name}: innovation autocorrelation", loc="left", fontsize=8)
        ax.legend(fontsize=7, loc="lower right")
        ax.set_xlabel("lag [steps]")
    _save(fig, path, 100)


def fig_robustness(points: list[SweepPoint], marg: dict[str, dict[str, Any]], path: Path, signal: str) -> None:
    """The change of `signal` vs parameter factor (unstable points marked) and sigma_max(S).

    Parameters
    ----------
    points : list of SweepPoint
        The one-at-a-time sweep.
    marg : dict
        Per controller, `ridelab.control.margins.margins`.
    path : Path
        PNG to write.
    signal : str
        The signal whose change is drawn (the body acceleration).
    """
    params = list(dict.fromkeys(p.parameter for p in points))
    fig, axes = _subplots(2, 3, figsize=(13, 7))
    for ax, name in zip(axes.flat, params, strict=False):
        pts = [p for p in points if p.parameter == name]
        f = np.array([p.factor for p in pts])
        for i, c in enumerate(pts[0].change_pct):
            ch = np.array([np.nan if (v := p.change_pct[c][signal]) is None else v for p in pts], dtype=float)
            ax.plot(f, ch, "o-", color=f"C{i}", label=c)
            bad = np.array([p.spectral_radius[c] >= 1 for p in pts])
            if bad.any():
                ax.plot(f[bad], np.zeros(bad.sum()), "x", color=f"C{i}", ms=10, mew=2, label=f"{c} unstable")
        ax.axvline(1.0, color="0.6", ls=":")
        ax.set_title(f"{name} × factor", loc="left", fontsize=10)
        ax.set_ylabel(f"{signal} change vs passive [%]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes.flat[len(params)] if len(params) < 6 else axes.flat[-1]
    for i, (c, m) in enumerate(marg.items()):
        ax.semilogx(m["frequency_hz"], 20 * np.log10(m["sigma_max_S"]), color=f"C{i}",
                    label=f"{c}: disk margin α = {m['disk_margin']['alpha']:.3g}")  # fmt: skip
    ax.set_title("σmax of the input sensitivity S = (I + L)⁻¹", loc="left", fontsize=10)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("dB")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    _save(fig, path, 100)


def fig_tuning(res: TuningResult, path: Path) -> None:
    """Comfort against working space, coloured by tyre load; the front, the scenario's weights and passive marked.

    Parameters
    ----------
    res : TuningResult
        The search.
    path : Path
        PNG to write.
    """
    fig, axes = _subplots(1, 2, figsize=(13, 5.5))
    pts = res.points
    comfort_label = "body acceleration RMS [m/s²]" if res.comfort == "body_acc" else "ISO 2631-1 a_w (Wk) [m/s²]"
    if pts:
        b = np.array([p.comfort for p in pts])
        tr = np.array([1e3 * p.travel for p in pts])
        dlc = np.array([p.dlc for p in pts])
        for ax, x, label in ((axes[0], tr, "working space 3σ [mm]"), (axes[1], dlc, "dynamic tyre load coefficient")):
            sc = ax.scatter(x, b, c=dlc if ax is axes[0] else tr, s=6, cmap="viridis", alpha=0.6)
            fig.colorbar(sc, ax=ax, label="DLC" if ax is axes[0] else "travel 3σ [mm]")
            if res.front:
                f = np.array(res.front)
                ax.scatter(x[f], b[f], s=14, facecolors="none", edgecolors="C3", lw=0.8, label="front (feasible, non-dominated)")
            ax.set_xlabel(label)
            ax.set_ylabel(comfort_label)
            ax.grid(alpha=0.3)
    for ax, key in ((axes[0], "travel"), (axes[1], "dlc")):
        for p, style, name in ((res.reference, ("k", "*"), "scenario's weights"), (res.passive, ("0.4", "s"), "passive")):
            xm = 1e3 * p.travel if key == "travel" else p.dlc
            ax.plot([xm], [p.comfort], marker=style[1], color=style[0], ms=11, ls="none", label=name)
        if res.best is not None:
            p = res.points[res.best]
            xm = 1e3 * p.travel if key == "travel" else p.dlc
            ax.plot([xm], [p.comfort], marker="D", color="C1", ms=9, ls="none", label="chosen (beats the weights)")
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(res.verdict(), fontsize=8)
    _save(fig, path, 100)


def fig_sweep(table: Any, keys: list[str], column: str, path: Path) -> None:
    """One output over the swept keys: a line over one numeric key (one line per value of a second), or a heatmap.

    Parameters
    ----------
    table : pyarrow.Table
        The sweep table.
    keys : list of str
        The swept keys (one or two drawn).
    column : str
        The output column drawn.
    path : Path
        PNG to write.
    """
    data = {k: table.column(k).to_pylist() for k in [*keys, column]}
    y = np.array([np.nan if v is None else v for v in data[column]], dtype=float)
    fig, ax = _subplots(1, 1, figsize=(8, 5))
    numeric = [k for k in keys if all(isinstance(v, int | float) for v in data[k])]
    if len(numeric) >= 2 and len(set(data[numeric[0]])) * len(set(data[numeric[1]])) == len(y):
        xs, ys = sorted(set(data[numeric[0]])), sorted(set(data[numeric[1]]))
        Z = np.full((len(ys), len(xs)), np.nan)
        for a, b, v in zip(data[numeric[0]], data[numeric[1]], y, strict=True):
            Z[ys.index(b), xs.index(a)] = v
        mesh = ax.pcolormesh(xs, ys, Z, shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=column)
        ax.set_xlabel(numeric[0])
        ax.set_ylabel(numeric[1])
    elif numeric:
        x = np.array(data[numeric[0]], dtype=float)
        others = [k for k in keys if k != numeric[0]]
        groups = sorted(set(map(str, data[others[0]]))) if others else [""]
        for g in groups:
            sel = np.array([not others or str(v) == g for v in (data[others[0]] if others else [None] * len(x))])
            order = np.argsort(x[sel])
            ax.plot(x[sel][order], y[sel][order], "o-", ms=3, label=f"{others[0]} = {g}" if others else None)
        ax.set_xlabel(numeric[0])
        ax.set_ylabel(column)
        if others:
            ax.legend(fontsize=7)
    else:
        labels = [" / ".join(str(data[k][i]) for k in keys) for i in range(len(y))]
        ax.bar(range(len(y)), y)
        ax.set_xticks(range(len(y)), labels, rotation=60, ha="right", fontsize=7)
        ax.set_ylabel(column)
    ax.grid(alpha=0.3)
    ax.set_title(f"{column} over {', '.join(keys)}", loc="left", fontsize=10)
    _save(fig, path, 100)


def fig_road_psd(fits: dict[str, Iso8608Fit], path: Path, title: str = "") -> None:
    """ISO 8608 displacement PSD of one or two wheel tracks over the class boundaries.

    Welch, the one-third-octave band values and the fitted line over its band, over the class boundaries drawn
    as ISO 8608 draws them: lines `G (n/n0)^-2` at each class's lower and upper bounds of `Gd(n0)`, the class
    letters between them.

    Parameters
    ----------
    fits : dict of str to Iso8608Fit
        Per track name.
    path : Path
        PNG to write.
    title : str
        The figure's title.
    """
    from ridelab.roads.roughness import ISO_BAND, N0
    from ridelab.roads.spec import ISO_CLASSES

    fig, ax = _subplots(1, 1, figsize=(8.5, 6.0))
    n = np.geomspace(ISO_BAND[0], ISO_BAND[1], 50)
    bounds = sorted({b for lo, _, hi in ISO_CLASSES.values() for b in (lo, hi) if b is not None})
    for b in bounds:
        ax.loglog(n, b * (n / N0) ** -2.0, color="0.6", lw=0.8)
    for name, (_, mid, _) in ISO_CLASSES.items():
        ax.text(ISO_BAND[1] * 0.9, mid * (ISO_BAND[1] * 0.9 / N0) ** -2.0, name, color="0.4", fontsize=9,
                ha="right", va="center")  # fmt: skip
    for i, (track, f) in enumerate(fits.items()):
        keep = (f.n >= ISO_BAND[0] / 2) & (f.n <= ISO_BAND[1] * 2)
        ax.loglog(f.n[keep], f.psd[keep], color=f"C{i}", lw=0.6, alpha=0.4)
        ax.loglog(f.centres, f.band_psd, "o", color=f"C{i}", ms=4,
                  label=f"{track}: one-third-octave bands")  # fmt: skip
        nb = np.geomspace(*f.band, 20)
        ax.loglog(nb, f.gd_n0_m3 * (nb / N0) ** -f.waviness, color=f"C{i}", lw=1.6,
                  label=f"fit: Gd(n0) = {f.gd_n0_m3 * 1e6:.4g}e-6 m³, w = {f.waviness:.2f}, class {f.iso_class}")  # fmt: skip
    _log_ticks(ax)
    ax.set_xlabel("spatial frequency n [cycles/m]")
    ax.set_ylabel("displacement PSD Gd(n) [m³]")
    ax.set_title(title or "ISO 8608 displacement PSD", loc="left", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower left")
    _save(fig, path, 110)


def fig_iri(iris: dict[str, IriResult], path: Path, title: str = "") -> None:
    """IRI along the road: per segment (steps) and the golden car's rectified slope averaged over 10 m, per track.

    Parameters
    ----------
    iris : dict of str to IriResult
        Per track name.
    path : Path
        PNG to write.
    title : str
        The figure's title.
    """
    fig, ax = _subplots(1, 1, figsize=(10.0, 4.5))
    for i, (track, r) in enumerate(iris.items()):
        dx = float(np.median(np.diff(r.distance))) if r.distance.size > 1 else 1.0
        k = max(1, round(10.0 / dx))
        m = r.rectified.size // k
        if m > 0:
            x = r.distance[: m * k].reshape(m, k).mean(axis=1)
            ax.plot(x, r.rectified[: m * k].reshape(m, k).mean(axis=1), color=f"C{i}", lw=0.6, alpha=0.5,
                    label=f"{track}: 10 m means")  # fmt: skip
        edges = [s.start_m for s in r.segments] + [r.segments[-1].end_m]
        vals = [s.iri_m_per_km for s in r.segments]
        ax.stairs(vals, edges, baseline=None, color=f"C{i}", lw=1.6,
                  label=f"{track}: segments, overall {r.iri_m_per_km:.3g} m/km")  # fmt: skip
    ax.set_xlabel("distance [m]")
    ax.set_ylabel("IRI [m/km]")
    ax.set_ylim(bottom=0.0)
    ax.set_title(title or "International Roughness Index (ASTM E1926)", loc="left", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    _save(fig, path, 110)


def fig_log_states(t: np.ndarray, names: list[str], smoothed: np.ndarray, std: np.ndarray, filtered: np.ndarray,
                   measured: dict[str, np.ndarray], path: Path) -> None:  # fmt: skip
    """A log's estimated states (smoothed with its ±2σ band, filtered thin) beside the measured sensors.

    The sensors are drawn with their offsets removed.

    Parameters
    ----------
    t : array, shape (n,)
        Time [s].
    names : list of str
        The states drawn.
    smoothed : array, shape (n, len(names))
        Smoothed estimates [SI].
    std : array, shape (n, len(names))
        Their std [SI].
    filtered : array, shape (n, len(names))
        Filtered estimates [SI].
    measured : dict of str to array
        Per sensor name, shape (n,) [SI].
    path : Path
        PNG to write.
    """
    rows = max(len(names), len(measured))
    fig, axes = _subplots(rows, 2, figsize=(12.0, 1.9 * rows + 1.0), sharex=True, squeeze=False)
    for i, s in enumerate(names):
        ax = axes[i, 0]
        unit, k = _state_unit(s)
        j = slice(None, None, max(1, t.size // 2400))  # (a band: every few samples, the same ones above and below)
        ax.fill_between(t[j], (smoothed[j, i] - 2 * std[j, i]) * k, (smoothed[j, i] + 2 * std[j, i]) * k, color="C0",
                        alpha=0.25, lw=0, label="smoothed ±2σ" if i == 0 else None)  # fmt: skip
        ax.plot(*_thin(t, filtered[:, i] * k), color="C1", lw=0.5, alpha=0.7, label="filtered" if i == 0 else None)
        ax.plot(*_thin(t, smoothed[:, i] * k), color="C0", lw=0.8, label="smoothed" if i == 0 else None)
        ax.set_title(s, loc="left", fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for i, (s, y) in enumerate(measured.items()):
        ax = axes[i, 1]
        unit, k = _signal_unit(s)
        ok = np.isfinite(y)
        ax.plot(*_thin(t[ok], y[ok] * k), color="0.3", lw=0.5)
        ax.set_title(f"{s} (measured, offset removed)", loc="left", fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in axes[len(names):, 0]:
        ax.set_visible(False)
    for ax in axes[len(measured):, 1]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    _save(fig, path, 100)


def fig_log_innovations(t: np.ndarray, sensors: tuple[str, ...], nu: np.ndarray, nu_std: np.ndarray, path: Path) -> None:
    """Each sensor's innovation `y - y(k|k-1)` with its ±2σ (from the filter's `S`); NaN where missing.

    Parameters
    ----------
    t : array, shape (n,)
        Time [s].
    sensors : tuple of str
        The sensors, in column order.
    nu : array, shape (n, n_sensors)
        Innovations [SI].
    nu_std : array, shape (n, n_sensors)
        Their predicted std [SI].
    path : Path
        PNG to write.
    """
    fig, axes = _subplots(len(sensors), 1, figsize=(10.0, 1.7 * len(sensors) + 1.0), sharex=True, squeeze=False)
    for i, s in enumerate(sensors):
        ax = axes[i, 0]
        unit, k = _signal_unit(s)
        ok = np.isfinite(nu[:, i])
        ax.plot(*_thin(t[ok], nu[ok, i] * k), color="C0", lw=0.5)
        ax.plot(*_thin(t[ok], 2 * nu_std[ok, i] * k), color="C3", lw=0.8)
        ax.plot(*_thin(t[ok], -2 * nu_std[ok, i] * k), color="C3", lw=0.8)
        inside = float(np.mean(np.abs(nu[ok, i]) <= 2 * nu_std[ok, i])) * 100 if ok.any() else float("nan")
        ax.set_title(f"{s}: innovation and ±2σ ({inside:.1f} % inside)", loc="left", fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    _save(fig, path, 100)


def fig_log_road(distance: np.ndarray, heights: dict[str, tuple[np.ndarray, np.ndarray]], path: Path) -> None:
    """The road profile reconstructed from a log: smoothed height per track with its ±2σ band, along the distance.

    Parameters
    ----------
    distance : array, shape (n,)
        Distance along the road [m].
    heights : dict of str to (array, array)
        Per track, the smoothed height and its std, shapes (n,) [m].
    path : Path
        PNG to write.
    """
    fig, ax = _subplots(1, 1, figsize=(11.0, 4.5))
    for i, (track, (h, sd)) in enumerate(heights.items()):
        j = slice(None, None, max(1, distance.size // 2400))
        ax.fill_between(distance[j], (h[j] - 2 * sd[j]) * 1e3, (h[j] + 2 * sd[j]) * 1e3, color=f"C{i}", alpha=0.25, lw=0)
        ax.plot(*_thin(distance, h * 1e3), color=f"C{i}", lw=0.8, label=f"{track}: smoothed, ±2σ")
    ax.set_xlabel("distance [m] (front axle, from the log's start)")
    ax.set_ylabel("road height [mm]")
    ax.set_title("road profile from the log", loc="left", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    _save(fig, path, 110)


def fig_identified(keys: list[str], value: np.ndarray, ci95: np.ndarray, start: np.ndarray, path: Path) -> None:
    """Each identified parameter: the start against the estimate, and the estimate's 95 % interval.

    Left, on a log scale: the search's start against the estimate; right: the interval in per cent of the
    estimate.

    Parameters
    ----------
    keys : list of str
        The free keys.
    value : array, shape (n_keys,)
        The estimates [SI].
    ci95 : array, shape (n_keys, 2)
        Their 95 % intervals [SI].
    start : array, shape (n_keys,)
        The search's starts [SI].
    path : Path
        PNG to write.
    """
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10.0, 0.42 * len(keys) + 1.5), sharey=True)
    fig.subplots_adjust(left=0.17, right=0.98, bottom=0.5 / (0.42 * len(keys) + 1.5) + 0.08, top=0.85, wspace=0.08)
    y = np.arange(len(keys))[::-1]
    ax0.plot(start / value, y, "x", color="C3", label="start")
    ax0.plot(np.ones(len(keys)), y, "o", color="C0", label="estimate")
    ax0.set_xscale("log")
    ax0.set_yticks(y, [k.split(".", 1)[-1] for k in keys], fontsize=8)
    ax0.set_xlabel("value / estimate")
    ax0.set_title("identified parameters: start and estimate", loc="left", fontsize=10)
    ax0.legend(fontsize=7, loc="best")
    lo, hi = 100 * (ci95[:, 0] / value - 1), 100 * (ci95[:, 1] / value - 1)
    ax1.errorbar(np.zeros(len(keys)), y, xerr=[-lo, hi], fmt="o", color="C0", capsize=3)
    for yi, h in zip(y, hi, strict=True):
        ax1.annotate(f"±{h:.3g} %", (h, yi), xytext=(4, 3), textcoords="offset points", fontsize=7)
    ax1.set_xlim(-1.3 * max(float(np.max(-lo)), 1e-9), 1.6 * max(float(np.max(hi)), 1e-9))
    ax1.set_xlabel("95 % interval [% of the estimate]")
    ax1.set_title("and its interval", loc="left", fontsize=10)
    for ax in (ax0, ax1):
        ax.grid(alpha=0.3, which="both")
    _save(fig, path, 110)


def fig_identified_psd(pairs: list[Any], path: Path) -> None:
    """Each sensor's PSD in every log, measured beside the identified model's expectation of it.

    Measured: the segments' mean tapered periodogram (`ridelab.recorded.likelihood.SpectraPair`).

    Parameters
    ----------
    pairs : list of SpectraPair
        Per log.
    path : Path
        PNG to write.
    """
    from ridelab.models.vehicle import signal_unit

    sensors = list(dict.fromkeys(s for p in pairs for s in p.sensors))
    cols = 3 if len(sensors) > 4 else 2 if len(sensors) > 1 else 1
    rows = -(-len(sensors) // cols)
    fig, axes = _subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, s in zip(axes.ravel(), sensors, strict=False):
        for i, p in enumerate(pairs):
            if s not in p.sensors:
                continue
            j = p.sensors.index(s)
            ax.loglog(p.frequency_hz, p.measured[:, j], color=f"C{i}", lw=0.6, alpha=0.6,
                      label=f"{Path(p.file).name}: measured")  # fmt: skip
            ax.loglog(p.frequency_hz, p.model[:, j], color="k" if i == 0 else f"C{i}", lw=1.0, ls="--",
                      label="identified model" if i == 0 else None)  # fmt: skip
        ax.set_title(s, loc="left", fontsize=9)
        ax.set_xlabel("frequency [Hz]", fontsize=8)
        ax.set_ylabel(f"PSD [({signal_unit(s)})²/Hz]", fontsize=8)  # (SI, as the spectra are)
        ax.grid(alpha=0.3, which="both")
    for ax in axes.ravel()[len(sensors):]:
        ax.set_visible(False)
    axes.ravel()[0].legend(fontsize=6, loc="lower left")
    _save(fig, path, 110)


def fig_mpc_limits(rows: list[dict[str, Any]], path: str | Path, title: str = "") -> None:
    """Each controller against the actuator's force limit (`benchmarks/bench_mpc.py`'s table).

    The body acceleration's change against passive [%], the bump-stop contacts and the LQ cost rate of the run.

    Parameters
    ----------
    rows : list of dict
        With `limit_n` (None: unlimited), `controller`, `body_acc_pct`, `bump_stop_contacts`, `lq_cost_per_s`.
    path : str or Path
        PNG to write.
    title : str
        The figure's title.
    """
    limits = list(dict.fromkeys(r["limit_n"] for r in rows))
    finite = [lim for lim in limits if lim is not None]
    x_of = {lim: (lim if lim is not None else 2.0 * max(finite, default=1000.0)) for lim in limits}
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = _subplots(1, 3, figsize=(13.0, 3.8))
    for i, c in enumerate(ctrls):
        mine = [r for r in rows if r["controller"] == c]
        x = [x_of[r["limit_n"]] for r in mine]
        ls = "--" if "preview" in c else "-"
        for ax, key in zip(axes, ("body_acc_pct", "bump_stop_contacts", "lq_cost_per_s"), strict=True):
            ax.plot(x, [r[key] for r in mine], ls, marker="o", ms=3.5, color="0.3" if c == "passive" else f"C{i}", label=c)
    ticks = [x_of[lim] for lim in limits]
    labels = [f"{lim:.0f}" if lim is not None else "none" for lim in limits]
    for ax, lab in zip(axes, ("body acceleration vs passive [%]", "bump-stop contacts", "LQ cost of the run [1/s]"),
                       strict=True):  # fmt: skip
        ax.set_xscale("log")
        ax.set_xticks(ticks, labels)
        ax.minorticks_off()
        ax.set_xlabel("force limit [N]")
        ax.set_title(lab, loc="left", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    _save(fig, Path(path), 110)
