"""Loop transfer recovery at the plant input (Doyle & Stein 1979; docs/reference/scenario.md).

The LQG loop broken at the actuators can have almost no margin (Doyle 1978:
"guaranteed margins for LQG regulators — there are none"). Adding fictitious
white force noise of intensity `q^2` [N^2 s] at each actuator to the
filter's process noise, `Qc = G W G' + q^2 Bu Bu'` (see
`ridelab.control.kalman.kalman`), makes the filter trust the model less
where the force enters; as `q` grows the loop transfer at the plant input
approaches that of the full-state LQR.

`ltr = "auto"` chooses the smallest level on `LTR_GRID` (0, then 20
levels per decade from 1 to 1e7 N s^0.5) whose exact multiloop disk margin
(`ridelab.control.margins.disk_margin`) reaches the target, by bisection on
the grid (the margin rises with `q`; the tests check that on this grid).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.control.margins import disk_margin
from ridelab.errors import DesignError
from ridelab.models.statespace import StateSpace

__all__ = ["Recovery", "auto_recovery"]

#: Recovery levels `q` [N s^0.5] that `ltr = "auto"` chooses from.
LTR_GRID = np.concatenate([[0.0], 10.0 ** (np.arange(0, 141) / 20.0)])
#: Default target of `ltr = "auto"`.
DEFAULT_DISK_MARGIN = 0.5


@dataclass(frozen=True)
class Recovery:
    """Result of `auto_recovery`.

    Parameters
    ----------
    level : float
        Chosen `q` [N s^0.5].
    disk_margin : float
        Multiloop disk margin at `level`.
    target : float
        The target disk margin.
    previous_level : float or None
        The next smaller level on the grid (None if `level` is the first).
    previous_disk_margin : float or None
        Its disk margin (below the target).
    evaluations : int
        Filter designs and margin computations used.
    design : ControllerDesign
        The controller at `level`.
    disk_margin_without : float
        The disk margin with no recovery (level 0).
    """

    level: float
    disk_margin: float
    target: float
    previous_level: float | None
    previous_disk_margin: float | None
    evaluations: int
    design: ControllerDesign
    disk_margin_without: float


def auto_recovery(
    build: Callable[[float], ControllerDesign], vehicle: StateSpace, dt: float, target: float, key: str
) -> Recovery:
    """The smallest level of `LTR_GRID` whose disk margin reaches `target`.

    Parameters
    ----------
    build : callable
        `q` [N s^0.5] to the controller designed with that recovery level.
    vehicle : StateSpace
        The truth vehicle of the margins.
    dt : float
        Sample period [s].
    target : float
        Disk margin to reach, in (0, 2).
    key : str
        Scenario key for the error message.

    Returns
    -------
    Recovery
        The level chosen and its margin.

    Raises
    ------
    DesignError
        If even the largest level misses the target.
    """
    cache: dict[int, tuple[ControllerDesign, float]] = {}

    def at(i: int) -> float:
        if i not in cache:
            ctrl = build(float(LTR_GRID[i]))
            cache[i] = (ctrl, disk_margin(vehicle, ctrl, dt))
        return cache[i][1]

    last = LTR_GRID.size - 1
    if at(0) >= target:
        ctrl, a = cache[0]
        return Recovery(0.0, a, target, None, None, len(cache), ctrl, a)
    if at(last) < target:
        raise DesignError(
            key, target, f"not reached: disk margin {at(last):.3g} at the largest recovery level q = {LTR_GRID[last]:.3g} N s^0.5"
        )
    lo, hi = 0, last  # at(lo) < target <= at(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if at(mid) >= target:
            hi = mid
        else:
            lo = mid
    ctrl, a = cache[hi]
    return Recovery(float(LTR_GRID[hi]), a, target, float(LTR_GRID[lo]), cache[lo][1], len(cache), ctrl, cache[0][1])
