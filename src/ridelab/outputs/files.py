"""Writing a run's outputs (docs/reference/outputs.md): metrics.json, the time series, the figures, road.json, an
estimate's and an identification's files.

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

from ridelab.control.scenario import Design
from ridelab.models.vehicle import signal_unit
from ridelab.outputs.tables import write_csv
from ridelab.parallel import in_parallel, workers
from ridelab.pipeline import RunResult

__all__ = [
    "write_outputs",
    "write_analysis",
    "write_road",
    "write_estimate",
    "write_identified",
]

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
    est, model, rows = result.estimate, result.model, result.profile_rows
    distance = next(iter(result.profiles.values())).distance
    header, cols = ["distance_m", "height_m", "height_std_m"], [distance, est.road[rows, 0], est.road_std[rows, 0]]
    if len(model.tracks) > 1:
        header += ["height_right_m", "height_right_std_m"]
        cols += [est.road[rows, 1], est.road_std[rows, 1]]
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
        rows = result.profile_rows
        plots.fig_log_road(d, {t: (est.road[rows, i], est.road_std[rows, i]) for i, t in enumerate(model.tracks)},
                           tmp / FIG_LOG_ROAD)  # fmt: skip
        if result.analysis is not None:
            plots.fig_road_psd({k: a.iso8608 for k, a in result.analysis.items()}, tmp / FIG_ROAD_PSD,
                               "ISO 8608 PSD of the road estimated from the log")  # fmt: skip

    def fill(tmp: Path) -> None:
        in_parallel([lambda: tables(tmp), *([lambda: draw_states(tmp), lambda: draw_rest(tmp)] if figures else [])])

    return write_files(out_dir, fill)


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
