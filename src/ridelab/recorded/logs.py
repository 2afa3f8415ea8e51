"""Recorded sensor logs (docs/how-to/recorded-data.md): a CSV or Parquet table read into ridelab's sensor names, SI units and
a regular time grid.

One row per sample: a time column [s], one column per sensor, optionally force
columns (`force_front`, ... [N]; absent: passive) and a speed column. The
sample period `h` is the median time step; row `i` goes to the grid index
`round((t_i - t_0) / h)`, so a gap of more than 1.5 periods is one or more
lost rows (every sensor missing there); an empty cell or NaN is a missing sample
of that sensor. `[log] columns` maps ridelab's names to the logger's and
`[log] scale` converts to SI (`SI value = logged value * scale`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array

__all__ = ["Log", "read_log", "log_from_section"]

#: Largest change of the speed column from one value to the next, relative to the first (or to
#: `SPEED_STEP_FLOOR_KMH`, so that a wheel-speed sensor's drop to 0 at a stop is not one): a jump no vehicle makes in a
#: sample period (a unit or a logging fault).
MAX_SPEED_STEP = 0.5
SPEED_STEP_FLOOR_KMH = 7.2
#: Largest relative spread of the speed over a log (docs/how-to/recorded-data.md: constant within 2 %).
SPEED_RTOL = 0.02


@dataclass(frozen=True)
class Log:
    """A log on its regular time grid.

    Parameters
    ----------
    file : str
        Where it was read from.
    t : array, shape (n,)
        The grid's times [s] (`t0 + k h`).
    period : float
        The sample period `h` [s] (the median time step).
    sensors : dict of str to array, shape (n,)
        Each sensor in SI units, NaN where missing.
    forces : array, shape (n, n_forces)
        The logged forces [N] (zeros for a passive log; held over lost rows).
    speed : float
        [m/s], constant within `SPEED_RTOL`.
    lost_rows : int
        Grid points without a row.
    speed_range : tuple of (float, float, float) or None
        The speed column's mean, least and greatest values [m/s] (None: the speed was given, not logged).
    speed_series : array, shape (n,), or None
        The speed at every sample [m/s] (a speed column, straight between its values; None: given, not logged).
    """

    file: str
    t: Array
    period: float
    sensors: dict[str, Array]
    forces: Array
    speed: float
    lost_rows: int
    speed_range: tuple[float, float, float] | None = None
    speed_series: Array | None = None

    @property
    def varying_speed(self) -> bool:
        """Whether the logged speed varies by more than `SPEED_RTOL` (what only a varying-speed model reads)."""
        if self.speed_range is None:
            return False
        _, lo, hi = self.speed_range
        return bool((hi - lo) > 2 * SPEED_RTOL * self.speed)

    @property
    def n(self) -> int:
        """Number of grid samples."""
        return int(self.t.size)

    def missing(self) -> dict[str, int]:
        """Missing samples per sensor (lost rows included)."""
        return {s: int(np.isnan(v).sum()) for s, v in self.sensors.items()}


def _read_table(path: str) -> dict[str, Array]:
    """The log's columns as float arrays (empty cells NaN): CSV (`,`, a header line) or Parquet (by suffix)."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError("log.file", path, "an existing CSV or Parquet file")
    try:
        if p.suffix.lower() in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            table = pq.read_table(p)
        else:
            import pyarrow.csv as pacsv

            if p.stat().st_size == 0:
                raise ScenarioError("log.file", path, "a log with a header line and rows (the file is empty)")
            table = pacsv.read_csv(p, convert_options=pacsv.ConvertOptions(strings_can_be_null=True))
    except ScenarioError:
        raise
    except Exception as exc:  # pyarrow's errors: not a table it can read
        raise ScenarioError("log.file", path, f"a CSV or Parquet table ({str(exc).splitlines()[0]})") from None
    out: dict[str, Array] = {}
    for name in table.column_names:
        col = table.column(name)
        try:
            out[name] = np.asarray(col.cast("float64").to_numpy(zero_copy_only=False), dtype=float)
        except Exception:
            out[name] = np.full(table.num_rows, np.nan) if col.null_count == table.num_rows else None  # type: ignore[assignment]
    if table.num_rows < 2:
        raise ScenarioError("log.file", path, f"a log of at least two rows ({table.num_rows} found)")
    return out


def read_log(
    path: str,
    sensors: Sequence[str],
    forces: Sequence[str],
    time: str = "time_s",
    columns: dict[str, str] | None = None,
    scale: dict[str, float] | None = None,
    speed_kmh: float | None = None,
    speed_column: str | None = None,
) -> Log:
    """Read a log for the estimator (module docstring).

    Parameters
    ----------
    path : str
        CSV or Parquet file.
    sensors : sequence of str
        Ridelab sensor names the filter uses (each must be in the log).
    forces : sequence of str
        The vehicle's force names (read if present: all or none).
    time : str
        The time column [s] (logged name).
    columns : dict
        Ridelab name to logged name (names not in it are looked up as they are).
    scale : dict
        Ridelab name to the factor to SI.
    speed_kmh : float or None
        The speed [km/h] if not a column.
    speed_column : str or None
        The logged speed column [km/h after scale].

    Returns
    -------
    Log
        The samples on the log's own time grid, missing values NaN.

    Raises
    ------
    ScenarioError
        Naming the file, the column or the key: no time column, a time that does not increase, a sensor listed but
        absent (with the columns found), a column that is not numbers, a speed that varies by more than
        `SPEED_RTOL` or is missing, an empty file.
    """
    columns, scale = dict(columns or {}), dict(scale or {})
    data = _read_table(path)
    found = ", ".join(data)

    def column(name: str, key: str) -> Array:
        logged = columns.get(name, name)
        if logged not in data:
            raise ScenarioError(key, logged, f"a column of {path} (found: {found})")
        v = data[logged]
        if v is None:
            raise ScenarioError(key, logged, f"a column of numbers in {path}")
        return np.asarray(v * scale.get(name, 1.0), dtype=float)

    if time not in data or data[time] is None:
        raise ScenarioError("log.time", time, f"the time column [s] of {path} (found: {found})")
    t_raw = np.asarray(data[time], dtype=float)
    if not np.isfinite(t_raw).all():
        row = int(np.argmin(np.isfinite(t_raw)))
        raise ScenarioError("log.time", time, f"a time in every row of {path} (row {row} has none)")
    step = np.diff(t_raw)
    if (step <= 0).any():
        i = int(np.argmax(step <= 0)) + 1
        raise ScenarioError(f"{path}:{time}", float(t_raw[i]), f"a time that increases from row to row (row {i} after "
                            f"{float(t_raw[i - 1]):g} s)")  # fmt: skip
    h = float(np.median(step))
    k = np.rint((t_raw - t_raw[0]) / h).astype(np.int64)
    if (np.diff(k) < 1).any():
        i = int(np.argmax(np.diff(k) < 1)) + 1
        raise ScenarioError(f"{path}:{time}", float(t_raw[i]), f"rows at least a sample period apart (median {h:g} s)")
    n = int(k[-1]) + 1
    t = t_raw[0] + h * np.arange(n)

    def gridded(v: Array) -> Array:
        out = np.full(n, np.nan)
        out[k] = v
        return out

    sens = {s: gridded(column(s, f"log.columns.{s}")) for s in sensors}
    present = [f for f in forces if columns.get(f, f) in data]
    if present and len(present) != len(forces):
        raise ScenarioError("log.columns", [columns.get(f, f) for f in forces if f not in present],
                            f"every force column or none (a passive log) in {path} (found: {found})")  # fmt: skip
    F = np.zeros((n, len(forces)))
    for j, f in enumerate(present):
        g = gridded(column(f, f"log.columns.{f}"))
        # lost rows and empty cells: the force held from the sample before (ZOH, docs/explanation/method.md#kalman-filter)
        idx = np.maximum.accumulate(np.where(np.isfinite(g), np.arange(n), 0))
        F[:, j] = np.where(np.isfinite(g[idx]), g[idx], 0.0)
    speed_range: tuple[float, float, float] | None = None
    series = np.zeros(0)
    if speed_column is not None:
        sp = gridded(column(speed_column, "log.speed"))
        fix = np.flatnonzero(np.isfinite(sp))  # (a GPS speed: fixes between empty cells)
        if fix.size > 1:
            prev, nxt = sp[fix[:-1]], sp[fix[1:]]
            jump = np.flatnonzero(np.abs(nxt - prev) > MAX_SPEED_STEP * np.maximum(prev, SPEED_STEP_FLOOR_KMH))
            if jump.size:
                j = int(fix[jump[0] + 1])
                raise ScenarioError(f"{path}:{speed_column}", float(sp[j]),
                                    f"a speed that changes by at most {100 * MAX_SPEED_STEP:g} % from one value to the "
                                    f"next (sample {j} at {t[j]:g} s after {float(prev[jump[0]]):g} km/h)")  # fmt: skip
        if fix.size == 0:
            raise ScenarioError("log.speed", speed_column, f"a speed column with values in {path}")
        series = np.interp(np.arange(n), fix, sp[fix]) / 3.6  # (between a GPS speed's fixes: straight lines)
        sp = sp[fix]
        lo, hi, mid = float(sp.min()), float(sp.max()), float(np.median(sp))
        if hi <= 0:
            raise ScenarioError("log.speed", speed_column, f"a vehicle that moves in {path} (the speed is 0 throughout)")
        speed = (mid if mid > 0 else float(sp.mean())) / 3.6  # (the median; a log standing half the time: the mean)
        speed_range = (float(sp.mean()) / 3.6, lo / 3.6, hi / 3.6)
    elif speed_kmh is not None:
        speed = speed_kmh / 3.6
    else:
        raise ScenarioError("log.speed_kmh", None, "the log's speed: [log] speed_kmh or speed (a column)")
    return Log(file=path, t=t, period=h, sensors=sens, forces=F, speed=float(speed), lost_rows=n - int(k.size),
               speed_range=speed_range, speed_series=series if speed_column is not None else None)  # fmt: skip


def log_from_section(section: Any, sensors: Sequence[str], forces: Sequence[str], road_speed_kmh: float,
                     file: str | None = None) -> Log:  # fmt: skip
    """`read_log` with a scenario's `[log]` table.

    Parameters
    ----------
    section : LogSection
        The `[log]` table.
    sensors : sequence of str
        The sensors the filter uses.
    forces : sequence of str
        The vehicle's force names.
    road_speed_kmh : float
        `[road] speed_kmh`, the speed when the table gives none [km/h].
    file : str or None
        The file to read instead of the table's first.

    Returns
    -------
    Log
        As `read_log`.
    """
    files = section.file if isinstance(section.file, list) else [section.file] if section.file else []
    path = file or (files[0] if files else None)
    if path is None:
        raise ScenarioError("log.file", None, "a log to estimate from: [log] file or --log FILE")
    speed_kmh = section.speed_kmh if section.speed is None else None
    return read_log(str(path), sensors, forces, section.time, section.columns, section.scale,
                    speed_kmh if speed_kmh is not None or section.speed is not None else road_speed_kmh,
                    section.speed)  # fmt: skip
