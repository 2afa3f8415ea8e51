"""Command line: `ridelab run`, `ridelab scenario show`.

Thin wiring of library calls. Bad input exits with status 2 and one line on
stderr naming the key, the value and what is allowed.
"""

from __future__ import annotations

import glob
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console

from ridelab import single_blas_thread  # noqa: F401 (before numpy loads)
from ridelab.errors import ScenarioError
from ridelab.scenario.schema import Scenario
from ridelab.version import __version__

__all__ = ["main"]

app = typer.Typer(
    name="ridelab",
    help="Design and judge active vehicle suspensions (ISO 8608 roads, half-car LQR/LQG with a Kalman filter).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=True,
    rich_markup_mode=None,  # (help texts are plain: a unit written "[m]" is shown, not taken for markup)
)
scenario_app = typer.Typer(help="Inspect scenarios.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(scenario_app, name="scenario")


ScenarioArg = Annotated[Path | None, typer.Argument(help="Scenario TOML file; default: the built-in paper scenario.")]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="Output folder.")]


T = TypeVar("T")


def _load(scenario: Path | None, out: Path | None = None) -> Scenario:
    """The scenario (built-in if None), after checking that `out` can be a folder."""
    from ridelab.scenario import files as config

    if out is not None and out.exists() and not out.is_dir():
        raise ScenarioError("--out", str(out), "is a file: give a folder (created if missing)")
    sc = config.builtin() if scenario is None else config.load_scenario(scenario)
    for w in sc.warnings():
        sys.stderr.write(f"ridelab: warning: {w}\n")
    return sc


def _write(out: Path, write: Callable[[], list[Path]]) -> None:
    """Run `write` (atomic), report the files or fail with one line."""
    try:
        written = write()
    except OSError as exc:
        _fail(ScenarioError("--out", str(out), f"cannot be written ({exc.strerror or exc})"))
        return
    _console().print("wrote " + ", ".join(str(p) for p in written))


def _guarded(out: Path, work: Callable[[], T]) -> T:
    """Run `work`; a bad input or an unwritable `out` ends the command with one line (exit 2)."""
    try:
        return work()
    except ScenarioError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(ScenarioError("--out", str(out), f"cannot be written ({exc.strerror or exc})"))
    raise AssertionError("unreachable")  # (_fail exits)


def _fail(exc: ScenarioError) -> None:
    sys.stderr.write(f"ridelab: error: {exc}\n")
    raise typer.Exit(code=2)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"ridelab {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")] = False,
) -> None:
    """ridelab command line."""


@app.command()
def run(
    scenario: ScenarioArg = None,
    out: OutOpt = Path("ridelab-out"),
    figures: Annotated[bool, typer.Option(help="Write the figures.")] = True,
    timeseries: Annotated[str, typer.Option(help="Time-series format: csv or parquet (lossless, about half the size).")] = "csv",
    timeseries_every: Annotated[int, typer.Option(help="Keep every N-th step of the time series.")] = 1,
) -> None:
    """Simulate passive, LQR and LQG on the scenario's road; print the table; write metrics.json, timeseries.csv, figures."""
    from ridelab.outputs import files as report

    try:
        if timeseries not in report.TIMESERIES_FORMATS:
            raise ScenarioError("--timeseries", timeseries, f"one of {', '.join(report.TIMESERIES_FORMATS)}")
        if timeseries_every < 1:
            raise ScenarioError("--timeseries-every", timeseries_every, "an integer >= 1 (steps)")
        ready = Path(tempfile.mkdtemp(prefix="ridelab-ready-"))
        try:
            result = _simulate(_load(scenario, out), ready, figures, (timeseries, timeseries_every))
            _print_tables(result.metrics)
            _write(out, lambda: report.write_outputs(result, out, figures=figures, timeseries_format=timeseries,
                                                     every=timeseries_every, ready=ready))  # fmt: skip
        finally:
            shutil.rmtree(ready, ignore_errors=True)
    except ScenarioError as exc:
        _fail(exc)
        return


def _simulate(sc: Any, ready: Path | None = None, figures: bool = True, series: tuple[str, int] = ("csv", 1)) -> Any:
    """`pipeline.run` with the work dealt to two processes (`ridelab.parallel`): the simulation and the first
    estimators' Monte Carlo checks here, the other checks in a worker (a filter's check costs about what the
    simulation does). The compiled kernels the run needs are loaded from numba's cache before the fork, so the
    workers share them; those not in the cache are compiled first, side by side in worker processes (each writes numba's
    cache), and loaded here. `ready`: a folder to write, here, while the worker runs its checks, the time series
    (format and every how many steps: `series`) and, with `figures`, the figures that need only the design (the
    frequency response); `report.write_outputs(..., ready=)` takes them.
    """
    from ridelab import compiled, parallel, pipeline
    from ridelab.simulation import checks

    d = pipeline.design(sc)
    names = checks.checked(d)
    kernels = pipeline.kernels_for(d)
    missing = compiled.load_cached(kernels)
    if missing and parallel.workers() > 1:  # not in the cache (a new one: none is): compile them side by side
        if len(missing) == len(kernels):
            compiled.announce()
        parallel.in_pool(pipeline.kernel_warmups(d, missing))
        compiled.load_cached(missing)
    if parallel.workers() < 2 or not names:
        return pipeline.joined(d, pipeline.simulated(d), checks.estimator_checks(d))
    mine, theirs = names[: (len(names) - 1) // 2], names[(len(names) - 1) // 2 :]

    def here() -> tuple[Any, Any]:
        sim = pipeline.simulated(d)
        if ready is not None:
            from ridelab.outputs import files as report

            report.write_timeseries(pipeline.joined(d, sim, None), ready, *series)
            for draw in report.analysis_figures(d, list(d.controllers)) if figures else []:
                draw(ready)
        return sim, checks.estimator_checks(d, mine)

    (sim, first), second = parallel.in_parallel([here, lambda: checks.estimator_checks(d, theirs)])
    found = {**(first or {}), **(second or {})}
    return pipeline.joined(d, sim, {c: found[c] for c in names})


def _console() -> Console:
    return Console() if sys.stdout.isatty() else Console(width=130)


def _print_tables(metrics: dict[str, Any]) -> None:
    from ridelab.outputs import terminal

    console = _console()
    first = next(iter(metrics["controllers"].values()))
    if "rms" not in first and first["rms_exact"] is None:  # exact only, on a road event or a measured track
        console.print(f"{terminal.title(metrics)}\nexact statistics: {metrics['exact_statistics']}")
        statistics: tuple[Any, ...] = ()
    else:
        console.print(terminal.results_table(metrics))
        statistics = (terminal.changes_table(metrics), terminal.comfort_table(metrics), terminal.holding_table(metrics))
    if "verdict" in metrics:
        console.print(f"verdict — {metrics['verdict']['text']}", markup=False, highlight=False)
    tables = (
        *statistics,
        terminal.events_table(metrics),
        terminal.estimation_table(metrics),
        terminal.design_table(metrics),
    )
    for table in tables:
        if table is not None:
            console.print(table)
    for line in [*terminal.margin_lines(metrics), *terminal.predictive_lines(metrics), *terminal.fault_lines(metrics),
                 *terminal.consistency_lines(metrics)]:  # fmt: skip
        console.print(line)


@app.command()
def analyze(
    scenario: ScenarioArg = None,
    out: OutOpt = Path("ridelab-out"),
    figures: Annotated[bool, typer.Option(help="Write the frequency-response figure.")] = True,
) -> None:
    """Exact statistics, comfort and frequency responses without simulating; write DIR/metrics.json."""
    from ridelab import pipeline
    from ridelab.outputs import files as report

    try:
        sc = _load(scenario, out)
        d = pipeline.design(sc)
        # the figure needs only the design: drawn while the statistics are computed
        draw = report.analysis_figures(d, list(sc.simulation.controllers)) if figures else []
        metrics, written = report.write_analysis(d, out, draw)
    except ScenarioError as exc:
        _fail(exc)
        return
    except OSError as exc:
        _fail(ScenarioError("--out", str(out), f"cannot be written ({exc.strerror or exc})"))
        return
    _print_tables(metrics)
    _console().print("wrote " + ", ".join(str(p) for p in written))


@app.command("report")
def report_page(
    source: Annotated[
        Path | None,
        typer.Argument(
            help="A run folder (its metrics.json and figures), an estimate folder (ridelab estimate), or a "
            "scenario TOML file (run first); default: the built-in paper scenario."
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="The HTML file to write.")] = Path("ridelab-report.html"),
) -> None:
    """One self-contained HTML page of a run or an estimate (figures embedded, no network, no scripts), for colleagues."""
    import os
    import tempfile

    from ridelab.outputs import files as report
    from ridelab.outputs import page
    from ridelab.studies import robustness as rb

    def work() -> str:
        if out.exists() and out.is_dir():
            raise ScenarioError("--out", str(out), "is a folder: give the HTML file to write")
        if source is not None and source.is_dir():
            if (source / "estimate.json").exists() and not (source / "metrics.json").exists():
                html = page.from_estimate_folder(source)  # (an estimate folder: ridelab estimate)
            elif not (source / "metrics.json").exists():
                raise ScenarioError("source", str(source), "a run folder with a metrics.json (ridelab run), an estimate "
                                    "folder with an estimate.json (ridelab estimate), or a scenario file")  # fmt: skip
            else:
                html = page.from_folder(source)
        else:
            result = _simulate(_load(source))
            with tempfile.TemporaryDirectory(prefix="ridelab-report-") as tmp:
                folder = Path(tmp)
                report.write_outputs(result, folder)
                rb.report(result.design).write(folder)
                html = page.from_folder(folder)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp_file = out.with_name(f".{out.name}.tmp")
        tmp_file.write_text(html, encoding="utf-8")
        os.replace(tmp_file, out)
        return html

    html = _guarded(out, work)
    _console().print(f"wrote {out} ({len(html) // 1024} kB, self-contained)")


@app.command()
def export(
    scenario: ScenarioArg = None,
    controller: Annotated[str, typer.Option(help="The estimating controller to export (e.g. lqg_robust).")] = "lqg_robust",
    fmt: Annotated[str, typer.Option("--format", help="json, mat (MATLAB, scipy.io) or c (C99 .h/.c).")] = "json",
    out: OutOpt = Path("ridelab-out"),
) -> None:
    """Export a designed controller to run on a target: its discrete filter, gains, names, units and timing."""
    from ridelab import pipeline
    from ridelab.outputs import export as ex
    from ridelab.outputs import files as report

    def work() -> tuple[ex.ExportedController, list[Path]]:
        if fmt not in ex.FORMATS:
            raise ScenarioError("--format", fmt, f"one of {', '.join(ex.FORMATS)}")
        e = ex.controller_export(pipeline.design(_load(scenario, out)), controller)

        def fill(folder: Path) -> None:
            ex.write_export(e, fmt, folder)

        return e, report.write_files(out, fill)

    e, written = _guarded(out, work)
    _console().print(f"{controller} ({e.kind}): {len(e.states)} states, sensors {', '.join(e.sensors)}, dt = {e.dt:g} s")
    _console().print("wrote " + ", ".join(str(p) for p in written))


def _parse_target(target: str) -> tuple[str, float]:
    name, sep, value = target.partition("=")
    try:
        if not sep:
            raise ValueError
        return name.strip(), float(value)
    except ValueError:
        raise ScenarioError("--target", target, "expected SIGNAL=PERCENT, e.g. body_acc=-35.36") from None


@app.command()
def calibrate(
    scenario: ScenarioArg = None,
    target: Annotated[str, typer.Option(help="SIGNAL=PERCENT: the exact change against passive to reach.")] = "body_acc=-35.36",
    controller: Annotated[str, typer.Option(help="lqg (the paper's figure) or lqr.")] = "lqg",
) -> None:
    """Find the force weight r that gives the target change exactly (exact statistics, Brent's method)."""
    from rich.table import Table

    from ridelab import pipeline
    from ridelab.control import calibration
    from ridelab.models.registry import MODELS

    try:
        signal, pct = _parse_target(target)
        sc = _load(scenario)
        cal = calibration.calibrate_force_weight(pipeline.design(sc), signal, pct, controller)
    except ScenarioError as exc:
        _fail(exc)
        return
    console = _console()
    console.print(
        f"[bold]force = {cal.force:.5g}[/bold]  (r per N², {controller}: exact {signal} change {cal.change_pct[signal]:+.4f} %)"
    )
    t = Table(title=f"exact change vs passive at r = {cal.force:.5g}", title_justify="left")
    t.add_column("signal")
    t.add_column(f"{controller} Δ%", justify="right")
    t.add_column("paper LQG Δ%", justify="right")
    published = MODELS[sc.vehicle.model].published_change_pct
    for s in cal.change_pct:
        t.add_row(s, f"{cal.change_pct[s]:+.2f}", f"{published[s]:+.2f}" if s in published else "")
    console.print(t)
    console.print(f"put it in the scenario:  \\[lqr] force = {cal.force:.5g}")


@scenario_app.command("show")
def scenario_show() -> None:
    """Print the built-in paper scenario as TOML (copy it to start your own)."""
    from ridelab.scenario import files as config

    typer.echo(config.builtin_text(), nl=False)


@scenario_app.command("check")
def scenario_check(scenario: Annotated[Path, typer.Argument(help="Scenario TOML file.")]) -> None:
    """Validate a scenario file and design its controllers, without simulating."""
    from ridelab import pipeline

    try:
        pipeline.design(_load(scenario))
    except ScenarioError as exc:
        _fail(exc)
    typer.echo(f"{scenario}: ok")


@app.command()
def robustness(
    scenario: ScenarioArg = None,
    out: OutOpt = Path("ridelab-out"),
    figures: Annotated[bool, typer.Option(help="Write the robustness figure.")] = True,
) -> None:
    """Parameter sweep with every nominal controller (stability, exact changes) and stability margins at the plant input."""

    from rich.table import Table

    from ridelab import pipeline
    from ridelab.outputs import files as report
    from ridelab.studies import robustness as rb

    try:
        d = pipeline.design(_load(scenario, out))
        rep = rb.report(d)  # (linear loops: exact and margins)
    except ScenarioError as exc:
        _fail(exc)
        return
    ctrls, points, marg, doc = rep.controllers, rep.points, rep.margins, rep.document
    console = _console()
    t = Table(
        title=f"Nominal controllers on perturbed vehicles: |z|max of the loop and exact {rep.signal} change vs passive "
        "of the same vehicle",
        title_justify="left",
    )
    t.add_column("parameter", no_wrap=True)
    t.add_column("factor", justify="right", no_wrap=True)
    for c in ctrls:
        t.add_column(f"{c.name} |z|max", justify="right", no_wrap=True)
        t.add_column(f"{c.name} Δ%", justify="right", no_wrap=True)
    for p in points:
        row = [p.parameter, f"{p.factor:.2f}"]
        for c in ctrls:
            ch, rho = p.change_pct[c.name][rep.signal], p.spectral_radius[c.name]
            row += [f"{rho:.6f}", "UNSTABLE" if rho >= 1 else "n/a" if ch is None else f"{ch:+.2f}"]
        t.add_row(*row)
    console.print(t)
    m = Table(
        title="Stability margins at the plant input (loop-at-a-time with the other loop closed; disk margins, skew 0)",
        title_justify="left",
    )
    for col in ("controller", "loop", "gain margin dB", "phase margin °", "disk α", "disk gain range", "disk phase ±°"):
        m.add_column(col, no_wrap=True)
    for cname, mm in marg.items():
        for name, lm in mm["loop_at_a_time"].items():
            dm = lm["disk_margin"]
            m.add_row(cname, name, f"{lm['gain_margin_db']:.2f}", f"{lm['phase_margin_deg']:.2f}", f"{dm['alpha']:.4f}",
                      f"[{dm['gain_range'][0]:.3f}, {dm['gain_range'][1]:.3f}]", f"{dm['phase_deg']:.2f}")  # fmt: skip
        dm = mm["disk_margin"]
        m.add_row(cname, "both (multiloop, μ)", "", "", f"{dm['alpha']:.4f}",
                  f"[{dm['gain_range'][0]:.3f}, {dm['gain_range'][1]:.3f}]", f"{dm['phase_deg']:.2f}")  # fmt: skip
    console.print(m)
    for cname, w in doc["worst_case"].items():
        worst = w["worst_body_acc_change_pct"]
        no_change = "n/a (no exact statistics)" if not d.scenario.road.exact else "none stable"
        worst_txt = no_change if worst is None else f"{worst:+.2f} % at {w['worst_body_acc_change_at']}"
        verdict = (
            "[green]stable over the whole sweep[/green]"
            if w["stable_everywhere"]
            else f"[bold red]UNSTABLE at {', '.join(w['unstable_at'])}[/bold red]"
        )
        console.print(
            f"{cname}: {verdict}; worst body_acc change {worst_txt}; largest |z| {w['max_spectral_radius']:.6f} "
            f"at {w['max_spectral_radius_at']} (stability margin {w['stability_margin']:.2e})"
        )

    def draw(folder: Path) -> None:
        rep.write(folder, figures)

    _write(out, lambda: report.write_files(out, draw))


@app.command()
def tune(
    scenario: ScenarioArg = None,
    out: OutOpt = Path("ridelab-out"),
    controller: Annotated[str, typer.Option(help="The listed controller (kind lqr or lqg) whose weights are tuned.")] = "lqg",
    points: Annotated[int, typer.Option(help="Designs sampled (Sobol).")] = 1000,
    seed: Annotated[int, typer.Option(help="Scrambling seed of the Sobol sequence.")] = 0,
    span: Annotated[float, typer.Option(help="Each weight ranges over x [1/span, span] of the scenario's.")] = 100.0,
    max_dlc: Annotated[float, typer.Option(help="Dynamic tyre load coefficient limit.")] = 1.0 / 3.0,
    max_travel: Annotated[
        float | None, typer.Option(help="Working-space limit, 3 sigma [m]; default [plant] travel_limit.")
    ] = None,
    disk_margin: Annotated[float | None, typer.Option(help="Least multiloop disk margin (estimating controllers).")] = None,
    comfort: Annotated[
        str, typer.Option(help="Comfort objective: body_acc (RMS) or a_w (ISO 2631-1 Wk-weighted RMS, exact; slower).")
    ] = "body_acc",
    figures: Annotated[bool, typer.Option(help="Write the Pareto-front figure.")] = True,
    sensors: Annotated[
        bool, typer.Option("--sensors", help="Rank every subset of the sensors (or of --pool) instead: comfort, then margin.")
    ] = False,
    pool: Annotated[str | None, typer.Option(help="With --sensors: the candidate sensors, comma-separated.")] = None,
) -> None:
    """Pareto front of comfort, working space and tyre load over the LQR weights and r, by exact statistics."""
    import json

    from rich.table import Table

    from ridelab import pipeline
    from ridelab.outputs import files as report
    from ridelab.scenario import files as config
    from ridelab.studies import tuning

    if sensors:
        _rank_sensors(scenario, out, controller, disk_margin, pool)
        return
    try:
        sc = _load(scenario, out)
        d = pipeline.design(sc)
        res = tuning.tune(
            d, controller, points, seed, span, max_dlc=max_dlc, max_travel=max_travel, disk_margin=disk_margin,
            comfort=comfort,
        )  # fmt: skip
    except ScenarioError as exc:
        _fail(exc)
        return
    console = _console()
    console.print(
        f"{len(res.points)} designs evaluated exactly ({res.evaluations_per_s:.0f} designs/s), {res.unstable} unstable; "
        f"front: {len(res.front)} feasible non-dominated designs"
    )
    t = Table(title="Pareto front (by comfort), the scenario's weights and passive", title_justify="left")
    tuned = list(res.reference.lqr)  # the weights and r, by name
    vertical = d.vehicle.comfort["vertical"]  # (the body acceleration)
    for col in ("design", f"{res.comfort} m/s²", f"{vertical} Δ% vs passive", "travel 3σ mm", "DLC", *tuned):
        t.add_column(col, justify="right" if col != "design" else "left", no_wrap=True)

    def row(name: str, p: tuning.TuningPoint) -> list[str]:
        return [name, f"{p.comfort:.4g}", f"{p.change_pct.get(vertical, 0.0):+.2f}", f"{1e3 * p.travel:.1f}", f"{p.dlc:.3f}",
                *(f"{p.lqr[k]:.4g}" if k in p.lqr else "-" for k in tuned)]  # fmt: skip

    t.add_row(*row("passive", res.passive))
    t.add_row(*row("scenario's weights", res.reference))
    for j, i in enumerate(res.front[:15]):
        t.add_row(*row(f"front {j + 1}" + (" (chosen)" if i == res.best else ""), res.points[i]))
    console.print(t)
    console.print(res.verdict())
    chosen = res.best if res.best is not None else (res.front[0] if res.front else None)

    def draw(folder: Path) -> None:
        (folder / "tune.json").write_text(json.dumps(res.as_dict(), indent=2, allow_nan=False) + "\n", encoding="utf-8")
        if chosen is not None:
            lq = res.points[chosen].lqr
            name = controller if controller in sc.controller else None
            if name is None:
                tuned = sc.model_copy(update={"lqr": sc.lqr.model_copy(update=lq)})
            else:
                table = sc.controller[name].model_copy(update=lq)
                tuned = sc.model_copy(update={"controller": {**sc.controller, name: table}})
            why = "beats the scenario's weights" if chosen == res.best else "the most comfortable feasible front design"
            text = config.to_toml(tuned, f"ridelab tune: {why} ({controller}); {res.verdict()}")
            (folder / "tuned.toml").write_text(text, encoding="utf-8")
        if figures:
            from ridelab.outputs import plots

            plots.fig_tuning(res, folder / "fig_tuning.png")

    _write(out, lambda: report.write_files(out, draw))


def _rank_sensors(scenario: Path | None, out: Path, controller: str, min_margin: float | None, pool: str | None) -> None:
    """`ridelab tune --sensors`: every sensor subset's LQG comfort and margin; the fewest sensors near the best."""
    import json

    from rich.table import Table

    from ridelab import pipeline
    from ridelab.outputs import files as report
    from ridelab.studies import tuning

    try:
        candidates = None if pool is None else tuple(s.strip() for s in pool.split(",") if s.strip())
        d = pipeline.design(_load(scenario, out))
        ranked, rec = tuning.rank_sensors(d, controller, candidates, min_margin=min_margin)
    except ScenarioError as exc:
        _fail(exc)
        return
    console = _console()
    t = Table(title=f"Sensor sets for {controller} (its LQR gain, default sensor noise), by exact comfort", title_justify="left")
    for col in ("rank", "sensors", "body_acc Δ%", "disk α"):
        t.add_column(col, justify="right" if col != "sensors" else "left")
    for i, r in enumerate(ranked[:20]):
        ch = "-" if r.body_acc_change_pct is None else f"{r.body_acc_change_pct:+.2f}"
        t.add_row(str(i + 1), ", ".join(r.sensors), ch, "-" if r.disk_margin is None else f"{r.disk_margin:.3f}")
    console.print(t)
    if rec is not None:
        console.print(
            f"fewest sensors within 1 pp of the best: {', '.join(rec.sensors)} "
            f"(body_acc {rec.body_acc_change_pct:+.2f} %, disk margin {rec.disk_margin:.3f})"
        )
    else:
        console.print("no sensor set meets the margin within 1 pp of the best comfort")
    doc = {"ranked": [r.as_dict() for r in ranked], "recommended": None if rec is None else rec.as_dict()}

    def draw(folder: Path) -> None:
        (folder / "sensors.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")

    _write(out, lambda: report.write_files(out, draw))


@app.command()
def sweep(
    sweep_file: Annotated[Path, typer.Argument(help="Sweep TOML file (base scenario, parameters, method).")],
    out: OutOpt = Path("ridelab-out"),
    scheduler: Annotated[str | None, typer.Option(help="Dask scheduler address; default: this machine.")] = None,
    plot: Annotated[str | None, typer.Option(help="Output column to plot; default: a controller's body_acc change.")] = None,
    figures: Annotated[bool, typer.Option(help="Write the sweep figure.")] = True,
) -> None:
    """Sweep scenario keys (grid, random or Sobol), evaluated exactly or by simulation; results to Parquet, resumable."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from ridelab.studies import sweep as sw

    try:
        spec = sw.load_sweep(sweep_file)
        if out.exists() and not out.is_dir():
            raise ScenarioError("--out", str(out), "is a file: give a folder (created if missing)")
        cols = [c for c, _ in sw.columns(spec)]
        if plot is not None and plot not in cols:
            raise ScenarioError("--plot", plot, "an output column of the table, e.g. " + cols[-2])
    except ScenarioError as exc:
        _fail(exc)
        return
    folder = out / "sweep.parquet"
    console = _console()
    with Progress(
        TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=console, transient=True
    ) as bar:
        task = bar.add_task("sweep", total=None)

        def report(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        table = sw.run_sweep(spec, folder, scheduler=scheduler, progress=report)
    errors = sum(1 for e in table.column("error").to_pylist() if e)
    console.print(f"{table.num_rows} points in {folder} ({errors} with a design error, see the 'error' column)")
    if figures:
        from ridelab.outputs import plots

        column = plot or next(c for c in cols if ".change_pct_exact.body_acc" in c and not c.startswith("passive."))
        plots.fig_sweep(table, [p.key for p in spec.parameters], column, out / "fig_sweep.png")
        console.print(f"wrote {out / 'fig_sweep.png'}")


@app.command()
def estimate(
    scenario: Annotated[Path, typer.Argument(help="Scenario TOML file with a [log] table (and the vehicle, sensors, road).")],
    log: Annotated[list[Path] | None, typer.Option("--log", help="The log (CSV or Parquet) instead of [log] file; "
                                                   "repeated, a glob or a folder: several logs.")] = None,
    out: OutOpt = Path("ridelab-estimate"),
    scheduler: Annotated[str | None, typer.Option(help="Several logs: a Dask scheduler address; default: this "
                                                       "machine's cores.")] = None,
    figures: Annotated[bool, typer.Option(help="Write the figures.")] = True,
) -> None:
    """States, road profile and sensor offsets from a recorded log (Kalman filter and RTS smoother), with the model
    check; write DIR/states.parquet, road_profile.csv, estimate.json and figures (several logs: DIR/<log>/ each, and
    DIR/summary.csv, summary.parquet, segments.csv).
    """
    from ridelab.outputs import files as report
    from ridelab.outputs import terminal
    from ridelab.recorded import pipeline as log_pipeline
    from ridelab.studies import batch, log_files

    try:
        sc = _load(scenario, out)
    except ScenarioError as exc:
        _fail(exc)
        return
    listed = sc.log.file if sc.log is not None and isinstance(sc.log.file, list) else None
    specs = [str(p) for p in log] if log else listed
    if specs is None or (len(specs) == 1 and not Path(specs[0]).is_dir() and not glob.has_magic(specs[0])):
        one = None if not specs else specs[0]

        def work() -> tuple[list[str], list[Path]]:
            result = log_pipeline.estimate_log(sc, one)
            return terminal.estimate_lines(result.document), report.write_estimate(result, out, figures)

        lines, written = _guarded(out, work)
        console = _console()
        for line in lines:
            console.print(line, markup=False, highlight=False)
        console.print("wrote " + ", ".join(str(p) for p in written))
        return
    try:
        files = batch.input_files(specs, "log.file")
    except ScenarioError as exc:
        _fail(exc)
        return
    rows = _run_batch(files, out, log_files.estimate_job(sc, figures), scheduler, "logs")
    bad = [r for r in rows if r["error"]]
    for r in bad:
        _console().print(f"{r['file']}: {r['error']}", markup=False, highlight=False)
    n_not = sum(1 for r in rows if r["consistent"] is False)
    _console().print(f"{len(rows)} logs ({n_not} NOT consistent, {len(bad)} with an error, see the 'error' column): "
                     f"wrote {out / batch.SUMMARY_CSV}, {out / batch.SUMMARY_PARQUET}, {out / batch.SEGMENTS_CSV}")  # fmt: skip


@app.command()
def identify(
    scenario: Annotated[Path, typer.Argument(help="Scenario TOML file with a [log] table (one log or a list) and the "
                                                  "vehicle to start from.")],
    free: Annotated[str, typer.Option("--free", help="Comma-separated keys to identify: vehicle.<key> (or the bare "
                                                     "[vehicle] key), road.gq_n0, kalman.noise_std.<sensor>.")],
    out: OutOpt = Path("ridelab-identify"),
    figures: Annotated[bool, typer.Option(help="Write the figures.")] = True,
) -> None:
    """The vehicle from its own logs: maximum likelihood of the free keys with standard errors, 95 % intervals and
    cross-validation; write DIR/identified.json, identified.toml (ready for ridelab run) and figures.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from ridelab.outputs import files as report
    from ridelab.outputs import terminal
    from ridelab.recorded import identification

    keys = [k.strip() for k in free.split(",") if k.strip()]
    console = _console()

    def work() -> tuple[list[str], list[Path]]:
        sc = _load(scenario, out)
        if not sys.stderr.isatty():  # (a progress bar only on a terminal: a pipe or a file gets the result alone)
            result = identification.identify_scenario(sc, keys)
        else:
            columns = (TextColumn("identifying"), BarColumn(), TextColumn("iteration {task.completed:.0f}"),
                       TextColumn("log L {task.fields[ll]}"), TimeElapsedColumn())  # fmt: skip
            with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
                task = bar.add_task("fit", total=None, ll="-")
                result = identification.identify_scenario(
                    sc, keys, lambda it, ll: bar.update(task, completed=it, ll=f"{ll:.10g}"))
        header = (f"ridelab identify {scenario} --free {','.join(result.keys)}: "
                  + ("converged" if result.converged else "NOT converged: " + result.message))  # fmt: skip
        return terminal.identify_lines(result.document()), report.write_identified(result, out, figures, header)

    lines, written = _guarded(out, work)
    for line in lines:
        console.print(line, markup=False, highlight=False)
    console.print("wrote " + ", ".join(str(p) for p in written))


@app.command()
def road(
    profiles: Annotated[
        list[Path],
        typer.Argument(
            help="Measured profiles: ridelab's CSV distance_m,height_m[,height_right_m] (an estimate's "
            "road_profile.csv too), a profiler's numeric text (with or without a header; whitespace, comma, "
            "semicolon or tab separated; distance, then one or two elevations), an ERD text file or an OpenCRG file (.crg). "
            "Several files, a glob or a folder: a folder per file and summary tables.",
            metavar="PROFILE",
        ),
    ],
    segment: Annotated[float, typer.Option(help="IRI segment length [m].")] = 100.0,
    lateral: Annotated[float, typer.Option(help="OpenCRG: the lateral position of the track [m], positive left.")] = 0.0,
    columns: Annotated[
        str | None,
        typer.Option(help="A text table's distance column, then one or two elevation columns, by header name or "
                     "number (1 = first), e.g. 1,3 or dist,left,right."),
    ] = None,
    units: Annotated[
        str | None,
        typer.Option(help="A text table's units: m, mm, ft or in, for every column or the distance's and the "
                     "elevations' (ft,in); default metres, or a header name's suffix (height_mm)."),
    ] = None,
    out: OutOpt = Path("ridelab-road"),
    scheduler: Annotated[str | None, typer.Option(help="Several files: a Dask scheduler address; default: this "
                                                       "machine's cores.")] = None,
    figures: Annotated[bool, typer.Option(help="Write the PSD and IRI figures.")] = True,
) -> None:
    """ISO 8608 PSD, fit and class, and IRI (ASTM E1926; MRI for two wheel paths) of road profiles; write
    DIR/road.json and figures (several files: DIR/<file>/ each, and DIR/summary.csv, summary.parquet, segments.csv).
    """
    from ridelab.outputs import files as report
    from ridelab.outputs import terminal
    from ridelab.roads import roughness
    from ridelab.studies import batch, road_files

    cols = None if columns is None else tuple(c.strip() for c in columns.split(","))
    unit = None if units is None else tuple(u.strip() for u in units.split(","))
    if len(profiles) == 1 and not profiles[0].is_dir() and not glob.has_magic(str(profiles[0])):
        profile = profiles[0]

        def work() -> list[Path]:
            if out.exists() and not out.is_dir():
                raise ScenarioError("--out", str(out), "is a file: give a folder (created if missing)")
            if not profile.is_file():
                raise ScenarioError("profile", str(profile), "an existing profile file (a text table or OpenCRG)")
            doc, tracks = roughness.analyse_profile(str(profile), segment, lateral, cols, unit)
            for line in terminal.road_lines(doc):
                _console().print(line)
            return report.write_road(doc, tracks, out, figures)

        written = _guarded(out, work)
        _console().print("wrote " + ", ".join(str(p) for p in written))
        return
    try:
        files = batch.input_files([str(p) for p in profiles])
        if out.exists() and not out.is_dir():
            raise ScenarioError("--out", str(out), "is a file: give a folder (created if missing)")
    except ScenarioError as exc:
        _fail(exc)
        return
    rows = _run_batch(files, out, road_files.road_job(segment, lateral, cols, unit, figures), scheduler, "profiles")
    bad = [r for r in rows if r["error"]]
    for r in bad:
        _console().print(f"{r['file']}: {r['error']}", markup=False, highlight=False)
    _console().print(f"{len(rows)} profiles ({len(bad)} with an error, see the 'error' column): wrote "
                     f"{out / batch.SUMMARY_CSV}, {out / batch.SUMMARY_PARQUET}, {out / batch.SEGMENTS_CSV}")  # fmt: skip


def _run_batch(files: list[Path], out: Path, job: Any, scheduler: str | None, what: str) -> list[dict[str, Any]]:
    """`ridelab.studies.batch.run_files` with a progress bar on a terminal."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from ridelab.studies import batch

    if not sys.stderr.isatty():
        return batch.run_files(files, out, job, scheduler=scheduler)
    columns = (TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task(what, total=len(files))
        return batch.run_files(files, out, job, scheduler=scheduler,
                               progress=lambda done, total: bar.update(task, completed=done, total=total))  # fmt: skip


def main() -> None:
    """Console-script entry point."""
    app()
