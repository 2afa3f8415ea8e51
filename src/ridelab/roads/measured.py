"""Measured road profiles read from files: text tables (ridelab's CSV, profilers' exports) and OpenCRG
(docs/how-to/measured-road.md).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ridelab.roads.profiles import RoadProfile

__all__ = [
    "read_profile_csv",
    "read_profile_crg",
]


def read_profile_csv(
    path: str | os.PathLike[str], columns: Sequence[str] | None = None, units: Sequence[str] | None = None
) -> tuple[RoadProfile, RoadProfile | None]:
    """A measured road from a text table (`ridelab.roads.text_profiles.read_profile_text`).

    ridelab's CSV `distance_m,height_m[,height_right_m]` or a profiler's numeric export.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    columns : sequence of str or None
        The distance column and one or two elevation columns, by header name or 1-based number.
    units : sequence of str or None
        `m`, `mm`, `ft` or `in`, for every column or the distance's and the elevations'.

    Returns
    -------
    tuple of (RoadProfile, RoadProfile or None)
        The left (or only) wheel path and, with two elevation columns, the right one [m].

    Raises
    ------
    ScenarioError
        Naming the file and line (`read_profile_text`).
    """
    from ridelab.roads.text_profiles import read_profile_text

    return read_profile_text(path, columns, units)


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
