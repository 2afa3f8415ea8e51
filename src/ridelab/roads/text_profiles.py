"""Road profiles from text tables as profilers export them (docs/how-to/measured-road.md).

ridelab's own CSV (`distance_m,height_m[,height_right_m]`, an estimate's `road_profile.csv` too) and numeric text
without a header or with a header of other names: whitespace-, comma-, semicolon- or tab-separated (a semicolon file
may write decimal commas), `#` starting a comment. The first column is the distance, then one or two elevation
columns, unless `columns` picks them (by name or by 1-based number). Units are metres unless `units` says otherwise
(`m`, `mm`, `ft`, `in`; one for every column, or the distance's and the elevations' as two), or a header name ends in
one (`height_mm`, `Elevation (in)`, `z [mm]`), or a line of units follows the names (`m;mm;mm`). A file that is not
UTF-8 is read as Latin-1 (a Windows export's header). Elevations may carry a grade and an altitude: units are judged by the
slope (`MAX_MEDIAN_SLOPE`), not by the height. Spacing may be uneven (ridelab.roads.roughness analyses it exactly).

ProVAL's and LTPP's ERD text files too (UMTRI's Engineering Research Division format: "The ERD File
Specification", University of Michigan Transportation Research Institute, umtri.umich.edu): the line `ERDFILEV2.00`,
a format line of comma-separated numbers — the channels, the samples per channel, ..., the distance between samples
(the sixth) —, keyword lines (an 8-character keyword, then one 8-character field per channel: `SHORTNAM` the channels'
names, `UNITSNAM` their units, `XUNITS` the distance's), `END`, then the samples as text, the channels of a sample
together. The elevation channels are the one or two there are, or those `columns` names (by `SHORTNAM` or number).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.roads.profiles import RoadProfile

__all__ = [
    "UNITS_M",
    "read_profile_text",
]

#: Length units a profile's columns may be in, in metres.
UNITS_M = {"m": 1.0, "mm": 1e-3, "ft": 0.3048, "in": 0.0254}
#: Largest gap between two samples of a measured profile, in median sample spacings.
MAX_GAP_SPACINGS = 10.0
#: Largest median |dz/dx| of a road in metres over metres: a grade of 30 %. Heights in mm read as metres give slopes
#: a thousand times a road's (a class A road's median |slope| is ~2e-3, class H's ~0.1 at 0.25 m spacing).
MAX_MEDIAN_SLOPE = 0.3
#: Columns of ridelab's profile CSV after `distance_m,height_m` (an estimate's `road_profile.csv` has the stds).
PROFILE_EXTRA_COLUMNS = ("height_right_m", "height_std_m", "height_right_std_m")
#: Bytes looked at for a NUL (a binary file).
_SNIFF_BYTES = 8192

_UNIT_SUFFIX = re.compile(r"(?:[_\s\(\[])(mm|m|ft|in)[\)\]]?\s*$", re.IGNORECASE)


def _text_of(path: str | os.PathLike[str]) -> str:
    """The file's text; a one-line error for a missing, unreadable, binary or empty file."""
    name = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ScenarioError("road.profile", name, f"cannot be read ({exc.strerror or exc})") from None
    nul = raw.find(b"\x00", 0, _SNIFF_BYTES)
    if nul >= 0:
        raise ScenarioError("road.profile", name, f"a text table (byte {nul} is a NUL: a binary file)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # (a profiler's export in a Windows code page: its header's umlauts)
    if not text.strip():
        raise ScenarioError("road.profile", name, "a text table with samples (the file is empty)")
    return text


def _separator(line: str) -> str | None:
    """The field separator of a data line: `;`, `,`, tab, or None (whitespace)."""
    for sep in (";", ",", "\t"):
        if sep in line:
            return sep
    return None


def _fields(line: str, sep: str | None) -> list[str]:
    return [f.strip() for f in line.split(sep)] if sep is not None else line.split()


def _numbers(fields: list[str], decimal_comma: bool) -> list[float] | None:
    try:
        return [float(f.replace(",", ".") if decimal_comma else f) for f in fields]
    except ValueError:
        return None


def _unit_hint(name: str) -> str | None:
    m = _UNIT_SUFFIX.search(name)
    return m.group(1).lower() if m else None


def _pick(spec: str, names: list[str] | None, n_fields: int, file: str) -> int:
    """The 0-based column `spec` names (a header name or a 1-based number)."""
    if spec.isdigit():
        j = int(spec) - 1
        if not 0 <= j < n_fields:
            raise ScenarioError("--columns", spec, f"a column number 1..{n_fields} of {file}")
        return j
    if names is None or spec not in names:
        have = ", ".join(names) if names else "none: the file has no header, give numbers"
        raise ScenarioError("--columns", spec, f"a column of {file} (names: {have})")
    return names.index(spec)


def _columns(names: list[str] | None, n_fields: int, columns: Sequence[str] | None, file: str,
             header_line: int) -> list[int]:  # fmt: skip
    """Distance, then one or two elevation columns (0-based)."""
    if columns is not None:
        if not 2 <= len(columns) <= 3:
            raise ScenarioError("--columns", ",".join(columns), "a distance and one or two elevation columns")
        picked = [_pick(c.strip(), names, n_fields, file) for c in columns]
        if len(set(picked)) != len(picked):
            raise ScenarioError("--columns", ",".join(columns), "different columns")
        return picked
    if names is not None and names[:2] == ["distance_m", "height_m"]:  # ridelab's CSV, an estimate's profile
        extra = names[2:]
        if len(set(extra)) != len(extra) or not set(extra) <= set(PROFILE_EXTRA_COLUMNS):
            raise ScenarioError(f"{file}:{header_line}", ",".join(names), "header distance_m,height_m[,height_right_m] (an "
                                f"estimate's road_profile.csv may add {', '.join(PROFILE_EXTRA_COLUMNS[1:])})")  # fmt: skip
        return [0, 1] + ([names.index("height_right_m")] if "height_right_m" in names else [])
    if n_fields > 3:
        have = f" ({', '.join(names)})" if names else ""
        raise ScenarioError("--columns", f"{n_fields} columns{have} in {file}",
                            "the distance and one or two elevation columns to use, by name or number (1 = first)")  # fmt: skip
    if n_fields < 2:
        raise ScenarioError(file, f"{n_fields} column", "a distance and one or two elevation columns")
    return list(range(n_fields))


def _scales(names: list[str] | None, picked: list[int], units: Sequence[str] | None) -> list[float]:
    """Each picked column's factor to metres."""
    if units is not None:
        if len(units) not in (1, 2) or any(u not in UNITS_M for u in units):
            raise ScenarioError("--units", ",".join(units), f"one of {', '.join(UNITS_M)}, or the distance's and the "
                                "elevations' (e.g. ft,in)")  # fmt: skip
        dist, elev = units[0], units[-1]
        return [UNITS_M[dist]] + [UNITS_M[elev]] * (len(picked) - 1)
    if names is None:
        return [1.0] * len(picked)
    return [UNITS_M[_unit_hint(names[j]) or "m"] for j in picked]


def read_profile_text(
    path: str | os.PathLike[str], columns: Sequence[str] | None = None, units: Sequence[str] | None = None
) -> tuple[RoadProfile, RoadProfile | None]:
    """A measured road from a text table (module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    columns : sequence of str or None
        The distance column, then one or two elevation columns, each a header name or a 1-based number (default:
        ridelab's names, else the first column and the one or two after it).
    units : sequence of str or None
        `m`, `mm`, `ft` or `in`: one for every column, or the distance's and the elevations' (default: a header
        name's suffix, else metres).

    Returns
    -------
    tuple of (RoadProfile, RoadProfile or None)
        The left (or only) wheel path and the right one if two elevation columns are read [m].

    Raises
    ------
    ScenarioError
        A one-line error naming the file (and the line): unreadable, binary, empty, no numbers, a line with other
        fields than the first data line, a non-finite value, a distance that does not increase, a gap of more than
        `MAX_GAP_SPACINGS` median spacings, slopes of a road in other units (`MAX_MEDIAN_SLOPE`), fewer than two
        samples; bad `columns` or `units`.
    """
    name = str(path)
    text = _text_of(path)
    lines = text.splitlines()
    if text.lstrip().startswith("ERDFILEV"):
        return _read_erd(lines, name, columns, units)
    names: list[str] | None = None
    header_line = 0
    sep: str | None = None
    decimal_comma = False
    first = -1
    unit_row: list[str] | None = None
    for i, raw in enumerate(lines):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        s = _separator(line)
        f = _fields(line, s)
        comma = s == ";" and any("," in x for x in f)
        if _numbers(f, comma) is not None:
            sep, decimal_comma, first = s, comma, i
            break
        if names is not None and all(x.strip("[]()").lower() in UNITS_M for x in f):
            unit_row = [x.strip("[]()").lower() for x in f]  # (a units line under the names)
            continue
        names, header_line, unit_row = f, i + 1, None  # (the last non-numeric line before the numbers names the columns)
    if first < 0:
        raise ScenarioError("road.profile", name, "a text table of numbers (no line of numbers found)")
    n_fields = len(_fields(lines[first].split("#", 1)[0].strip(), sep))
    if names is not None and len(names) != n_fields:
        if columns is None and names[:2] == ["distance_m", "height_m"]:
            raise ScenarioError(f"{name}:{first + 1}", lines[first].strip(), f"{len(names)} numbers: {','.join(names)}")
        names = None  # (a title, not the columns' names)
    picked = _columns(names, n_fields, columns, name, header_line)
    if unit_row is not None and names is not None and len(unit_row) == len(names):
        names = [f"{a} [{u}]" for a, u in zip(names, unit_row, strict=True)]  # (read as the names' suffixes)
    scale = _scales(names, picked, units)
    data, rows = _parse(lines, first, sep, decimal_comma, n_fields, name)
    data = data[:, picked] * np.asarray(scale)
    _check(data, rows, name)
    left = RoadProfile(distance=data[:, 0], height=data[:, 1])
    right = RoadProfile(distance=data[:, 0], height=data[:, 2]) if data.shape[1] == 3 else None
    return left, right


def _parse(lines: list[str], first: int, sep: str | None, decimal_comma: bool, n_fields: int,
           name: str) -> tuple[Array, Array]:  # fmt: skip
    """The table's numbers `(n_rows, n_fields)` and each row's line number; the first bad line as an error."""
    body = [(i + 1, ln.split("#", 1)[0].strip()) for i, ln in enumerate(lines[first:], start=first)]
    body = [(i, ln) for i, ln in body if ln]
    rows = np.array([i for i, _ in body])
    joined = "\n".join(ln for _, ln in body)
    if decimal_comma:
        joined = joined.replace(",", ".")
    if sep is not None:
        joined = joined.replace(sep, " ")
    try:  # the fast path: every line the same count of numbers
        flat = np.array(joined.split(), dtype=float)
        if flat.size == n_fields * len(body):
            data = flat.reshape(len(body), n_fields)
            if all(len(_fields(ln, sep)) == n_fields for _, ln in body[:: max(1, len(body) // 64)]):
                return data, rows
    except ValueError:
        pass
    for lineno, ln in body:  # the slow path: find the line
        f = _fields(ln, sep)
        v = _numbers(f, decimal_comma)
        if v is None or len(v) != n_fields:
            raise ScenarioError(f"{name}:{lineno}", ln, f"{n_fields} numbers, as on line {rows[0]}")
    data = np.array([_numbers(_fields(ln, sep), decimal_comma) for _, ln in body], dtype=float)
    return data, rows


def _check(data: Array, rows: Array, name: str) -> None:
    """Finite values, increasing distances, no long gap, slopes of a road in metres."""
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
    if bad.size:
        raise ScenarioError(f"{name}:{rows[bad[0]]}", data[bad[0]].tolist(), "finite numbers (no NaN or infinity)")
    if data.shape[0] < 2:
        raise ScenarioError("road.profile", name, "at least two samples")
    step = np.diff(data[:, 0])
    j = np.flatnonzero(step <= 0)
    if j.size:
        raise ScenarioError(f"{name}:{rows[j[0] + 1]}", float(data[j[0] + 1, 0]),
                            f"a distance greater than the line before's {data[j[0], 0]:g} m")  # fmt: skip
    limit = MAX_GAP_SPACINGS * float(np.median(step))
    for j in np.flatnonzero(step > limit)[:1]:
        raise ScenarioError(f"{name}:{rows[j + 1]}", float(data[j + 1, 0]),
                            f"a gap of {step[j]:g} m after line {rows[j]}: at most {MAX_GAP_SPACINGS:g} median "
                            f"spacings ({limit:g} m)")  # fmt: skip
    for col in range(1, data.shape[1]):
        med = float(np.median(np.abs(np.diff(data[:, col]) / step)))
        if med > MAX_MEDIAN_SLOPE:
            raise ScenarioError(name, f"median |slope| {med:.3g}",
                                f"a road's slopes (median |dz/dx| <= {MAX_MEDIAN_SLOPE:g}): give the units with "
                                "--units (heights in mm, distance in m: --units m,mm)")  # fmt: skip


#: ERD unit names read as `UNITS_M` keys.
_ERD_UNITS = {"m": "m", "mm": "mm", "ft": "ft", "feet": "ft", "in": "in", "inch": "in", "inches": "in"}


def _erd_fields(value: str) -> list[str]:
    """A keyword line's per-channel fields (8 characters each), stripped."""
    return [value[i : i + 8].strip() for i in range(0, len(value), 8)]


def _read_erd(lines: list[str], name: str, columns: Sequence[str] | None,
              units: Sequence[str] | None) -> tuple[RoadProfile, RoadProfile | None]:  # fmt: skip
    """An ERD text file (module docstring)."""
    body = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip()]
    if len(body) < 3:
        raise ScenarioError("road.profile", name, "an ERD file: ERDFILEV2.00, a format line, END, then the samples")
    fmt_line, fmt = body[1]
    try:
        fields = [float(f) for f in fmt.split(",") if f.strip()]
    except ValueError:
        fields = []
    if len(fields) < 6 or fields[0] < 1 or fields[1] < 2 or not fields[5] > 0:
        raise ScenarioError(f"{name}:{fmt_line}", fmt.strip(), "an ERD format line: the channels, the samples, ..., "
                            "the distance between samples (the sixth number, > 0)")  # fmt: skip
    n_chan, n_samp, dx = int(fields[0]), int(fields[1]), fields[5]
    keys: dict[str, str] = {}
    end = None
    for lineno, ln in body[2:]:
        if ln.strip() == "END":
            end = lineno
            break
        keys[ln[:8].strip().upper()] = ln[8:]
    if end is None:
        raise ScenarioError("road.profile", name, "an ERD header that ends in a line END")
    if not any(i > end for i, _ in body):  # (nothing after END: the samples are in a binary .bin file)
        raise ScenarioError("road.profile", name, "an ERD file with its samples as text after END (binary ERD: "
                            "export the profile as text)")  # fmt: skip
    flat = " ".join(ln for i, ln in body if i > end).replace(",", " ").split()
    try:
        values = np.array(flat, dtype=float)
    except ValueError:
        bad = next(i for i, ln in body if i > end and _numbers(ln.replace(",", " ").split(), False) is None)
        raise ScenarioError(f"{name}:{bad}", lines[bad - 1].strip(), "numbers after END") from None
    if values.size != n_chan * n_samp:
        raise ScenarioError(name, f"{values.size} numbers after END",
                            f"{n_chan} channels x {n_samp} samples = {n_chan * n_samp} (the format line)")  # fmt: skip
    data = values.reshape(n_samp, n_chan)
    chan_names = _erd_fields(keys.get("SHORTNAM", ""))[:n_chan]
    chan_names += [""] * (n_chan - len(chan_names))
    if columns is not None:
        if not 1 <= len(columns) <= 2:
            raise ScenarioError("--columns", ",".join(columns), "one or two of an ERD file's channels (its distance "
                                "is its header's)")  # fmt: skip
        picked = [_pick(c.strip(), chan_names if any(chan_names) else None, n_chan, name) for c in columns]
    elif n_chan <= 2:
        picked = list(range(n_chan))
    else:
        raise ScenarioError("--columns", f"{n_chan} channels ({', '.join(chan_names)}) in {name}",
                            "the one or two elevation channels to use, by SHORTNAM or number (1 = first)")  # fmt: skip
    if units is not None:
        scale = _scales(None, [0, *picked], units)
    else:
        unit_names = _erd_fields(keys.get("UNITSNAM", ""))
        x_unit = keys.get("XUNITS", "m").strip().lower() or "m"
        if x_unit not in _ERD_UNITS:
            raise ScenarioError(f"{name}:XUNITS", x_unit, f"a length unit ({', '.join(_ERD_UNITS)}), or --units")
        scale = [UNITS_M[_ERD_UNITS[x_unit]]]
        for j in picked:
            u = (unit_names[j] if j < len(unit_names) else "").lower() or "m"
            if u not in _ERD_UNITS:
                raise ScenarioError(f"{name}:UNITSNAM", u, f"a length unit ({', '.join(_ERD_UNITS)}), or --units")
            scale.append(UNITS_M[_ERD_UNITS[u]])
    table = np.column_stack([dx * np.arange(n_samp), data[:, picked]]) * np.asarray(scale)
    rows = np.arange(n_samp) + end + 1  # (a sample's line if one per line)
    _check(table, rows, name)
    left = RoadProfile(distance=table[:, 0], height=table[:, 1])
    right = RoadProfile(distance=table[:, 0], height=table[:, 2]) if table.shape[1] == 3 else None
    return left, right
