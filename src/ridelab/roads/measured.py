"""Measured road profiles read from files: ridelab's CSV and OpenCRG (docs/how-to/measured-road.md).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ridelab.roads.profiles import RoadProfile

__all__ = [
    "read_profile_csv",
    "read_profile_crg",
]


#: Largest gap between two samples of a measured profile, in median sample spacings.
MAX_GAP_SPACINGS = 10.0
#: Largest plausible height of a measured profile about its median [m].
MAX_HEIGHT_M = 2.0


#: Columns a profile CSV may have after `distance_m,height_m` (an estimate's `road_profile.csv` has the stds).
PROFILE_EXTRA_COLUMNS = ("height_right_m", "height_std_m", "height_right_std_m")


def read_profile_csv(path: str | os.PathLike[str]) -> tuple[RoadProfile, RoadProfile | None]:
    """A measured road from a CSV file `distance_m,height_m[,height_right_m]`.

    A header line, then one sample per line; `#` starts a comment; the std columns of an estimate's
    `road_profile.csv` are read past. Wheel inputs follow with `wheel_inputs` (linear interpolation at the
    axle positions for any speed and step).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.

    Returns
    -------
    tuple of (RoadProfile, RoadProfile or None)
        The left (or only) wheel track and, if the file has `height_right_m`, the right one.

    Raises
    ------
    ScenarioError
        Naming the file and line: a header other than the above, a line that is
        not two (three) numbers, a non-finite value, a distance that does not
        increase, a gap of more than `MAX_GAP_SPACINGS` median spacings, a
        height more than `MAX_HEIGHT_M` from the median, fewer than two samples.
    """
    from ridelab.errors import ScenarioError

    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError("road.profile", name, f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:  # (a binary file)
        raise ScenarioError("road.profile", name, f"a text table (byte {exc.start} is not UTF-8 text)") from None
    rows: list[tuple[int, list[float]]] = []
    header: list[str] | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            extra = fields[2:]
            if (
                fields[:2] != ["distance_m", "height_m"]
                or len(set(extra)) != len(extra)
                or not set(extra) <= set(PROFILE_EXTRA_COLUMNS)
            ):
                raise ScenarioError(f"{name}:{lineno}", line, "header distance_m,height_m[,height_right_m] (an "
                                    f"estimate's road_profile.csv may add {', '.join(PROFILE_EXTRA_COLUMNS[1:])})")  # fmt: skip
            header = fields
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            values = []
        if len(values) != len(header):
            raise ScenarioError(f"{name}:{lineno}", line, f"{len(header)} numbers: {','.join(header)}")
        if not all(np.isfinite(values)):
            raise ScenarioError(f"{name}:{lineno}", line, "finite numbers (no NaN or infinity)")
        if rows and values[0] <= rows[-1][1][0]:
            raise ScenarioError(f"{name}:{lineno}", line, f"a distance greater than the line before's {rows[-1][1][0]:g} m")
        rows.append((lineno, values))
    if len(rows) < 2:
        raise ScenarioError("road.profile", name, "at least two samples after the header")
    data = np.array([v for _, v in rows])
    lines = [n for n, _ in rows]
    step = np.diff(data[:, 0])
    limit = MAX_GAP_SPACINGS * float(np.median(step))
    for j in np.flatnonzero(step > limit)[:1]:
        raise ScenarioError(
            f"{name}:{lines[j + 1]}", float(data[j + 1, 0]),
            f"a gap of {step[j]:g} m after line {lines[j]}: at most {MAX_GAP_SPACINGS:g} median spacings ({limit:g} m)",
        )  # fmt: skip
    for col in [j for j, h in enumerate(header or []) if h in ("height_m", "height_right_m")]:
        dev = np.abs(data[:, col] - np.median(data[:, col]))
        for j in np.flatnonzero(dev > MAX_HEIGHT_M)[:1]:
            raise ScenarioError(f"{name}:{lines[j]}", float(data[j, col]),
                                f"a height within {MAX_HEIGHT_M:g} m of the profile's median (metres, not mm?)")  # fmt: skip
    left = RoadProfile(distance=data[:, 0], height=data[:, 1])
    cols = header or []
    right = RoadProfile(distance=data[:, 0], height=data[:, cols.index("height_right_m")]) if "height_right_m" in cols else None
    return left, right


def read_profile_crg(path: str | os.PathLike[str], lateral: float = 0.0) -> RoadProfile:
    """A measured road from an ASAM OpenCRG file: the elevation along its reference line.

    Read through the optional package `pycrg` (`pip install 'ridelab[crg]'`; the OpenCRG C library's loader, its
    modifiers applied), at the file's own increment along the road.

    Parameters
    ----------
    path : str or os.PathLike
        The `.crg` file.
    lateral : float
        Lateral position of the wheel track from the reference line [m] (positive left).

    Returns
    -------
    RoadProfile
        The elevation along the reference line at `lateral` [m].

    Raises
    ------
    ScenarioError
        Naming the file: no `pycrg`, not an OpenCRG file, or a lateral position outside the road.
    """
    from ridelab.errors import ScenarioError

    name = str(path)
    try:
        import pycrg
    except ImportError:
        needs = "an OpenCRG file needs the optional package pycrg: pip install 'ridelab[crg]'"
        raise ScenarioError("road.file", name, needs) from None
    try:
        surface = pycrg.RoadSurface.open(name)
    except (OSError, RuntimeError) as exc:
        raise ScenarioError("road.file", name, f"a readable OpenCRG file ({exc})") from None
    try:
        (u0, u1), (v0, v1) = surface.u_range(), surface.v_range()
        du = surface.increments()[0]
        if not v0 <= lateral <= v1:
            raise ScenarioError("road.lateral", lateral, f"a lateral position on the road, {v0:g} to {v1:g} m (positive left)")
        u = u0 + du * np.arange(int(np.floor((u1 - u0) / du + 1e-9)) + 1)
        z = np.asarray(surface.uv_to_z_many(u, np.full(u.size, float(lateral))), dtype=float)
    finally:
        surface.close()
    return RoadProfile(distance=u, height=z)
