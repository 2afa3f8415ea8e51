"""Calibrating the LQR force weight `r` to a target change (docs/explanation/results.md).

The paper does not give its control weight; ridelab finds the `r` for
which the exact stationary change of one signal against passive equals a
target (the paper's -35.36 % in body acceleration, for LQG), by a 1-D root
search (Brent) on `log10 r` using the exact statistics of
`ridelab.control.analysis` — no simulation noise.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ridelab.control.controllers import PASSIVE, ControllerDesign
from ridelab.control.exact import exact_change_pct, exact_loop_rms
from ridelab.control.lq import lqr
from ridelab.control.scenario import Design
from ridelab.errors import ScenarioError

__all__ = ["Calibration", "calibrate_force_weight"]

#: Search interval for `r` [1/N^2].
R_RANGE = (1e-9, 1e2)


@dataclass(frozen=True)
class Calibration:
    """Result of `calibrate_force_weight`.

    Parameters
    ----------
    force : float
        Calibrated `r` [1/N^2].
    signal : str
        The signal whose change was targeted.
    target_pct : float
        The target change [%].
    controller : str
        `"lqg"` or `"lqr"`.
    change_pct : dict
        Exact changes of every signal at `force` [%].
    evaluations : int
        Exact evaluations used by the search.
    """

    force: float
    signal: str
    target_pct: float
    controller: str
    change_pct: dict[str, float]
    evaluations: int


def calibrate_force_weight(
    d: Design, signal: str, target_pct: float, controller: str = "lqg", xtol: float = 1e-10
) -> Calibration:
    """Find `r` with exact `change_pct[signal] == target_pct` for `controller`.

    Parameters
    ----------
    d : Design
        The scenario's design (its weights q1..q5 are kept).
    signal : str
        One of the change signals, e.g. `"body_acc"`.
    target_pct : float
        Target change against passive [%].
    controller : str
        `"lqg"` (default) or `"lqr"`.
    xtol : float
        Tolerance on `log10 r`.

    Returns
    -------
    Calibration
        The force weight found and the exact changes there.

    Raises
    ------
    ScenarioError
        If the signal or controller is unknown, or no `r` in
        `R_RANGE` reaches the target.
    """
    if signal not in d.change_signals:
        raise ScenarioError("--target", signal, f"signal must be one of {', '.join(d.change_signals)}")
    if controller not in ("lqg", "lqr"):
        raise ScenarioError("--controller", controller, "must be 'lqg' or 'lqr'")
    weights = d.weights(d.scenario.lqr)
    sys = d.model.forces
    passive = exact_loop_rms(d, PASSIVE)  # does not depend on r
    count = 0
    if controller == "lqr":
        base = ControllerDesign(name="lqr", kind="lqr", feedback="state", K=d.lqr.K, states=d.lqr.states, model=d.model)
    else:
        base = ControllerDesign(name="lqg", kind="lqg", feedback="estimate", K=d.lqr.K, kalman=d.kalman, states=d.lqr.states,
                                model=d.model)  # fmt: skip

    def at(r: float) -> ControllerDesign:
        return dataclasses.replace(base, K=lqr(sys, weights, r).K)

    def change(log_r: float) -> float:
        nonlocal count
        count += 1
        return exact_change_pct(d, at(10.0**log_r), passive)[signal]

    lo, hi = np.log10(R_RANGE[0]), np.log10(R_RANGE[1])
    f_lo, f_hi = change(lo) - target_pct, change(hi) - target_pct
    if f_lo * f_hi > 0:
        reach = sorted((f_lo + target_pct, f_hi + target_pct))
        raise ScenarioError(
            "--target",
            f"{signal}={target_pct:g}",
            f"reachable by r in [{R_RANGE[0]:g}, {R_RANGE[1]:g}]: {reach[0]:.2f} to {reach[1]:.2f} %",
        )
    log_r = float(brentq(lambda x: change(x) - target_pct, lo, hi, xtol=xtol))
    r = 10.0**log_r
    final = exact_change_pct(d, at(r), passive)
    return Calibration(force=r, signal=signal, target_pct=target_pct, controller=controller, change_pct=final, evaluations=count)
