"""Parameter sweeps over any scenario key (`ridelab sweep SWEEP.toml`).

A sweep file names a base scenario, the keys to vary and how:

```text
scenario = "my-car.toml"         # optional, relative to the sweep file; default the built-in scenario
method = "grid"                  # grid | random | sobol
points = 64                      # random / sobol: how many
seed = 0
evaluate = "exact"               # exact (exact statistics and margins) | simulate (ridelab run's simulation)

[parameters]
"road.speed_kmh" = [20.0, 30.0, 40.0]                      # a list: grid values (or choices to draw from)
"lqr.force" = { min = 1e-4, max = 1e-2, log = true }       # a range (grid: with num = ...)
"kalman.sensors" = [["body_acc"], ["body_acc", "susp_front"]]
```

Every point is the base scenario with the keys set, validated like any
scenario; one row per point holds its inputs and, per listed controller, the
exact RMS and change of every signal and the disk margin (`evaluate =
"simulate"`: the simulated ones too). Rows are written in chunks to a Parquet
dataset (`DIR/sweep.parquet/part-*.parquet`, each part written atomically),
so an interrupted sweep resumes with the points it has not done and loses
nothing. Locally the points of a chunk are dealt to a process per core; with a
Dask scheduler address the same points run on the cluster
(`dask.distributed`), giving the same table.
"""

from __future__ import annotations

import itertools
import math
import os
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.parallel import map_parallel

__all__ = ["Parameter", "SweepSpec", "load_sweep", "point_scenario", "evaluate_point", "run_sweep", "read_table"]

#: Sweep methods.
METHODS = ("grid", "random", "sobol")
#: How a point is evaluated.
EVALUATIONS = ("exact", "simulate")
_TOP_KEYS = {"scenario", "method", "points", "seed", "evaluate", "parameters"}


@dataclass(frozen=True)
class Parameter:
    """One swept key.

    Parameters
    ----------
    key : str
        Dotted scenario key, e.g. `"road.speed_kmh"`.
    values : tuple or None
        The grid values / choices.
    low : float or None
        A range's lower end.
    high : float or None
        A range's upper end.
    log : bool
        Log-uniform over the range.
    num : int or None
        Grid points of a range.
    """

    key: str
    values: tuple[Any, ...] | None = None
    low: float | None = None
    high: float | None = None
    log: bool = False
    num: int | None = None

    @property
    def numeric(self) -> bool:
        """Whether the key takes numbers (a range, or a list of numbers)."""
        if self.values is None:
            return True
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)

    def grid(self) -> list[Any]:
        """The values of a grid sweep."""
        if self.values is not None:
            return list(self.values)
        assert self.low is not None and self.high is not None and self.num is not None
        if self.log:
            return [float(v) for v in np.geomspace(self.low, self.high, self.num)]
        return [float(v) for v in np.linspace(self.low, self.high, self.num)]

    def at(self, u: float) -> Any:
        """The value at `u` in [0, 1) (random / Sobol draws)."""
        if self.values is not None:
            return self.values[min(int(u * len(self.values)), len(self.values) - 1)]
        assert self.low is not None and self.high is not None
        if self.log:
            return float(10 ** (math.log10(self.low) + u * (math.log10(self.high) - math.log10(self.low))))
        return float(self.low + u * (self.high - self.low))


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file.

    Parameters
    ----------
    base : dict
        The base scenario mapping (as read from TOML).
    parameters : tuple of Parameter
        The swept keys.
    method : str
        `"grid"`, `"random"` or `"sobol"`.
    points : int
        Points of a random or Sobol design.
    seed : int
        Seed of a random or Sobol design.
    evaluate : str
        `"exact"` (exact statistics) or `"simulate"` (also a simulated run).
    """

    base: dict[str, Any]
    parameters: tuple[Parameter, ...]
    method: str = "grid"
    points: int = 16
    seed: int = 0
    evaluate: str = "exact"

    def assignments(self) -> list[dict[str, Any]]:
        """Every point's key values, in a fixed order."""
        if self.method == "grid":
            grids = [p.grid() for p in self.parameters]
            return [dict(zip([p.key for p in self.parameters], combo, strict=True)) for combo in itertools.product(*grids)]
        n_dim = len(self.parameters)
        if self.method == "sobol":
            from scipy.stats import qmc

            m = math.ceil(math.log2(max(self.points, 2)))
            u = qmc.Sobol(d=n_dim, scramble=True, seed=self.seed).random_base2(m)[: self.points]
        else:
            u = np.random.default_rng(self.seed).random((self.points, n_dim))
        return [{p.key: p.at(float(x)) for p, x in zip(self.parameters, row, strict=True)} for row in u]


def _set(data: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    """A copy of the scenario mapping with the dotted `key` set."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    parts = key.split(".")
    node = out
    for part in parts[:-1]:
        child = node.get(part)
        child = dict(child) if isinstance(child, dict) else {}
        node[part] = child
        node = child
    node[parts[-1]] = value
    return out


def point_scenario(base: dict[str, Any], assignment: dict[str, Any]) -> dict[str, Any]:
    """The scenario mapping of one point.

    Parameters
    ----------
    base : dict
        The base scenario mapping.
    assignment : dict
        Dotted key to value.

    Returns
    -------
    dict
        A copy of `base` with every assigned key set.
    """
    data = base
    for k, v in assignment.items():
        data = _set(data, k, v)
    return data


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (every point's scenario is validated when it runs).

    Parameters
    ----------
    path : str or Path
        The sweep TOML file.

    Returns
    -------
    SweepSpec
        The parsed file.

    Raises
    ------
    ScenarioError
        On a missing file, bad TOML, an unknown key, or a bad parameter specification.
    """
    from ridelab.scenario.files import builtin_text, load_scenario

    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError("sweep", str(p), "file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError("sweep", str(p), f"not a readable TOML file ({exc})") from None
    for k in data:
        if k not in _TOP_KEYS:
            raise ScenarioError(k, data[k], f"unknown key; allowed keys: {', '.join(sorted(_TOP_KEYS))}")
    method = data.get("method", "grid")
    if method not in METHODS:
        raise ScenarioError("method", method, f"one of {', '.join(METHODS)}")
    evaluate = data.get("evaluate", "exact")
    if evaluate not in EVALUATIONS:
        raise ScenarioError("evaluate", evaluate, f"one of {', '.join(EVALUATIONS)}")
    points = data.get("points", 16)
    if not isinstance(points, int) or isinstance(points, bool) or points < 1 or points > 1_000_000:
        raise ScenarioError("points", points, "an integer from 1 to 1000000")
    seed = data.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ScenarioError("seed", seed, "an integer >= 0")
    if "scenario" in data:
        scen = (p.parent / str(data["scenario"])).resolve()
        load_scenario(scen)  # validates (one-line error naming the file)
        base = tomllib.loads(scen.read_text(encoding="utf-8"))
    else:
        base = tomllib.loads(builtin_text())
    params_raw = data.get("parameters")
    if not isinstance(params_raw, dict) or not params_raw:
        raise ScenarioError(
            "parameters", params_raw, 'a table of at least one dotted scenario key, e.g. "road.speed_kmh" = [20.0, 30.0]'
        )
    params = []
    for key, spec in params_raw.items():
        params.append(_parameter(key, spec, method))
    if "simulation.controllers" in params_raw:
        raise ScenarioError(
            "parameters.simulation.controllers",
            params_raw["simulation.controllers"],
            "the controllers are the table's columns: set them in the scenario",
        )
    return SweepSpec(base=base, parameters=tuple(params), method=method, points=points, seed=seed, evaluate=evaluate)


def _parameter(key: str, spec: Any, method: str) -> Parameter:
    where = f"parameters.{key}"
    if isinstance(spec, list):
        if not spec:
            raise ScenarioError(where, spec, "at least one value")
        return Parameter(key=key, values=tuple(tuple(v) if isinstance(v, list) else v for v in spec))
    if isinstance(spec, dict):
        extra = set(spec) - {"min", "max", "log", "num"}
        if extra:
            raise ScenarioError(
                f"{where}.{sorted(extra)[0]}", spec[sorted(extra)[0]], "unknown key; allowed keys: log, max, min, num"
            )
        lo, hi = spec.get("min"), spec.get("max")
        for name, v in (("min", lo), ("max", hi)):
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise ScenarioError(f"{where}.{name}", v, "a finite number")
        assert isinstance(lo, int | float) and isinstance(hi, int | float)
        if not lo < hi:
            raise ScenarioError(f"{where}.max", hi, f"must be > min = {lo}")
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise ScenarioError(f"{where}.log", log, "true or false")
        if log and lo <= 0:
            raise ScenarioError(f"{where}.min", lo, "must be > 0 with log = true")
        num = spec.get("num")
        if method == "grid" and (not isinstance(num, int) or isinstance(num, bool) or num < 2):
            raise ScenarioError(f"{where}.num", num, "a grid over a range needs num = an integer >= 2")
        return Parameter(key=key, low=float(lo), high=float(hi), log=log, num=num)
    raise ScenarioError(where, spec, "a list of values or a range table {min, max, log, num}")


def _cell(v: Any) -> Any:
    """An input value as a table cell: numbers stay numbers, lists become comma-joined strings."""
    if isinstance(v, tuple | list):
        return ",".join(str(x) for x in v)
    return v


def evaluate_point(base: dict[str, Any], assignment: dict[str, Any], evaluate: str, index: int) -> dict[str, Any]:
    """One row of the sweep table: `point`, the inputs, `error` and per listed controller the outputs.

    Output columns: `<controller>.rms_exact.<signal>` [signal units], `<controller>.change_pct_exact.<signal>`
    [%], `<controller>.disk_margin` [-]; with `evaluate = "simulate"` also `<controller>.rms.<signal>` and
    `<controller>.change_pct.<signal>` from the simulated run (None where not defined).

    Parameters
    ----------
    base : dict
        The base scenario mapping.
    assignment : dict
        Dotted key to value.
    evaluate : str
        `"exact"` or `"simulate"`.
    index : int
        The point's number.

    Returns
    -------
    dict
        Column name to value.
    """
    from ridelab.control.exact import exact_loop_rms
    from ridelab.control.margins import disk_margin
    from ridelab.control.scenario import design
    from ridelab.scenario.files import parse_scenario
    from ridelab.simulation.metrics import change_pct, first_index, rms_table
    from ridelab.simulation.scenario import simulate_scenario

    row: dict[str, Any] = {"point": index, **{k: _cell(v) for k, v in assignment.items()}, "error": None}
    try:
        sc = parse_scenario(point_scenario(base, assignment))
        d = design(sc)
    except ScenarioError as exc:
        row["error"] = str(exc)
        return row
    if evaluate == "exact" and not sc.road.exact:
        row["error"] = f'{sc.road.not_exact_reason()}: exact statistics do not apply; use evaluate = "simulate"'
        return row
    passive = exact_loop_rms(d, d.controllers["passive"]) if sc.road.exact else None  # (exact: the OU road's statistics only)
    sim: dict[str, dict[str, float]] | None = None
    if evaluate == "simulate":  # the simulation of `ridelab run` (same streams), without its Monte Carlo checks
        start = first_index(sc.simulation.dt, sc.simulation.discard)
        sim = {name: rms_table(tr, start, d.signals) for name, tr in simulate_scenario(d).trajectories.items()}
    for c in d.listed():
        if passive is not None and c.linear:
            rms = exact_loop_rms(d, c) if c.name != "passive" else passive
            ch = change_pct(rms, passive, d.change_signals)
            for s in d.signals:
                row[f"{c.name}.rms_exact.{s}"] = rms[s]
            for s in d.change_signals:
                row[f"{c.name}.change_pct_exact.{s}"] = ch[s] if c.name != "passive" else 0.0
        row[f"{c.name}.disk_margin"] = disk_margin(d.truth, c, d.dt) if c.feedback != "none" and c.linear else None
        if sim is not None:
            sim_ch = change_pct(sim[c.name], sim["passive"], d.change_signals)
            for s in d.signals:
                row[f"{c.name}.rms.{s}"] = sim[c.name][s]
            for s in d.change_signals:
                row[f"{c.name}.change_pct.{s}"] = sim_ch[s] if c.name != "passive" else 0.0
    return row


def columns(spec: SweepSpec) -> list[tuple[str, str]]:
    """The table's columns and their types (`int`, `float`, `str`), fixed before any point runs."""
    from ridelab.scenario.files import parse_scenario

    cols: list[tuple[str, str]] = [("point", "int")]
    cols += [(p.key, "float" if p.numeric else "str") for p in spec.parameters]
    cols.append(("error", "str"))
    try:
        base = parse_scenario(spec.base)
        car = base.car()
    except ScenarioError as exc:
        raise ScenarioError("scenario", "base", f"the base scenario is invalid: {exc}") from None
    signals, changes = car.rms_signals, car.change_signals  # (the base scenario's vehicle: the table's columns)
    for c in base.simulation.controllers:
        cols += [(f"{c}.rms_exact.{s}", "float") for s in signals]
        cols += [(f"{c}.change_pct_exact.{s}", "float") for s in changes]
        cols.append((f"{c}.disk_margin", "float"))
        if spec.evaluate == "simulate":
            cols += [(f"{c}.rms.{s}", "float") for s in signals]
            cols += [(f"{c}.change_pct.{s}", "float") for s in changes]
    return cols


def _schema(cols: list[tuple[str, str]]) -> Any:
    import pyarrow as pa

    kinds = {"int": pa.int64(), "float": pa.float64(), "str": pa.string()}
    return pa.schema([(name, kinds[k]) for name, k in cols])


def done_points(folder: Path) -> set[int]:
    """The point indices already written in `folder` (a Parquet dataset of parts)."""
    import pyarrow.parquet as pq

    done: set[int] = set()
    for part in sorted(folder.glob("part-*.parquet")):
        done.update(int(i) for i in pq.read_table(part, columns=["point"]).column("point").to_pylist())
    return done


def _write_part(folder: Path, rows: list[dict[str, Any]], cols: list[tuple[str, str]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _schema(cols)
    table = pa.Table.from_pylist([{name: r.get(name) for name, _ in cols} for r in rows], schema=schema)
    first = min(int(r["point"]) for r in rows)
    final = folder / f"part-{first:07d}.parquet"
    tmp = folder / f".part-{first:07d}.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, final)  # atomic: an interruption leaves whole parts only


def read_table(folder: Path) -> Any:
    """The sweep table, sorted by point.

    Parameters
    ----------
    folder : Path
        The Parquet dataset.

    Returns
    -------
    pyarrow.Table
        Every point's row.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = [pq.read_table(p) for p in sorted(folder.glob("part-*.parquet"))]
    if not parts:
        raise ScenarioError("sweep", str(folder), "no results yet")
    table = pa.concat_tables(parts)
    return table.sort_by("point")


def _chunks(items: Sequence[Any], size: int) -> Iterator[Sequence[Any]]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


def run_sweep(
    spec: SweepSpec,
    folder: Path,
    scheduler: str | None = None,
    chunk: int = 8,
    progress: Callable[[int, int], None] | None = None,
    stop_after: int | None = None,
) -> Any:
    """Evaluate every point not yet in `folder` and return the whole table, by point.

    Parameters
    ----------
    spec : SweepSpec
        The parsed sweep file.
    folder : Path
        The Parquet dataset (created; existing parts are kept and their points skipped).
    scheduler : str or None
        A Dask scheduler address; None: local processes (one per core).
    chunk : int
        Points per written part.
    progress : callable or None
        Called with (points done, points in all) after each part.
    stop_after : int or None
        Stop after this many new points, as an interruption would (resume later).

    Returns
    -------
    pyarrow.Table
        Every point's row, sorted by point.
    """
    folder.mkdir(parents=True, exist_ok=True)
    cols = columns(spec)
    todo = [(i, a) for i, a in enumerate(spec.assignments()) if i not in done_points(folder)]
    if stop_after is not None:
        todo = todo[:stop_after]
    n_all = len(spec.assignments())
    done = n_all - len(todo) if stop_after is None else len(done_points(folder))
    if progress is not None:
        progress(done, n_all)
    client = None
    if scheduler is not None:
        from distributed import Client

        client = Client(scheduler)
    try:
        for block in _chunks(todo, chunk):
            if client is None:  # local: the block's points dealt to a process per core (ridelab.parallel)
                rows = map_parallel(lambda ia: evaluate_point(spec.base, ia[1], spec.evaluate, ia[0]), block)
            else:
                futures = client.map(
                    evaluate_point, [spec.base] * len(block), [a for _, a in block], [spec.evaluate] * len(block),
                    [i for i, _ in block], pure=False,
                )  # fmt: skip
                rows = client.gather(futures)
            _write_part(folder, list(rows), cols)
            done += len(block)
            if progress is not None:
                progress(done, n_all)
    finally:
        if client is not None:
            client.close()
    return read_table(folder)
