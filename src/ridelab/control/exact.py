"""Exact stationary statistics of a designed controller on the scenario's truth (docs/explanation/method.md#truth-plant): the
discrete closed loop, RMS, ISO 2631 weighted RMS, frequency responses; no simulation."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ridelab.control.analysis import DiscreteLoop, design_model_rms, exact_rms, loop_system
from ridelab.control.controllers import PASSIVE, ControllerDesign
from ridelab.control.frequency import frequency_response, integrate_psd
from ridelab.control.kalman import discretise
from ridelab.control.scenario import Design
from ridelab.errors import ScenarioError
from ridelab.simulation.metrics import change_pct

__all__ = ["exact_statistics", "exact_loop_rms", "exact_change_pct", "controller_loop"]


def controller_loop(d: Design, ctrl: ControllerDesign, outputs: Sequence[str] | None = None) -> DiscreteLoop:
    """The discrete closed loop of one controller on the scenario's truth.

    The loop of docs/explanation/method.md#truth-plant, driven by the road samples, their increments and the sensor
    noise.

    Parameters
    ----------
    d : Design
        The scenario's design.
    ctrl : ControllerDesign
        One of its controllers.
    outputs : sequence of str or None
        The loop's outputs (None: the reported signals).

    Returns
    -------
    DiscreteLoop
        The closed loop as a discrete LTI system.
    """
    return loop_system(d.truth, ctrl, d.dt, d.signals if outputs is None else outputs, d.road_input, d.vehicle.axle_map,
                       d.sources)  # fmt: skip


def require_random_road(d: Design, what: str) -> None:
    """Exact statistics describe the random road: `what` (built on them) refuses a road event or a measured track."""
    r = d.scenario.road
    if not r.random:
        allowed = f'{what} works on the exact statistics of the random road (kind = "iso")'
        raise ScenarioError("road.kind", r.kind, allowed)
    if not r.exact:
        raise ScenarioError("road.waviness", r.waviness, f"{what} works on the exact statistics of the OU road (waviness 2)")


def exact_statistics(d: Design, ctrl: ControllerDesign) -> dict[str, Any]:
    """Exact stationary statistics of one controller (no simulation).

    The closed loop on the scenario's truth, the rear road delayed exactly (docs/explanation/method.md#exact-statistics).

    Parameters
    ----------
    d : Design
        The scenario's design (`ridelab.control.scenario.design`).
    ctrl : ControllerDesign
        One of its controllers (`d.controllers[name]`).

    Returns
    -------
    dict
        `rms_exact` (the delayed-road plant), `rms_design_model` (Lyapunov with the design model as truth), `a_w`,
        `a_w_pitch` and `a_w_roll` (ISO 2631 Wk / We weighted RMS from the exact PSD; None for an axis the vehicle does
        not have), in the signals' units.

    Examples
    --------
    >>> from ridelab.scenario.files import builtin
    >>> from ridelab.control.scenario import design
    >>> d = design(builtin())
    >>> round(exact_statistics(d, d.controllers["lqg"])["rms_exact"]["body_acc"], 3)
    1.815
    """
    rms = exact_rms(controller_loop(d, ctrl), d.road, d.speed, d.delay)
    axes = d.vehicle.comfort
    weighting = {o: "Wk" if axis == "vertical" else "We" for axis, o in axes.items()}
    weighted = integrate_psd(controller_loop(d, ctrl, list(weighting)), d.road, d.speed, d.delay, weighting)
    model = d.model_of(ctrl)
    filt = ctrl.kalman.model if ctrl.kalman is not None else d.kalman.model
    truth = discretise(model, d.dt, filt.road_model)

    def axis(name: str) -> float | None:
        return float(np.sqrt(weighted[axes[name]])) if name in axes else None

    return {
        "rms_exact": rms,
        "rms_design_model": design_model_rms(model.sys, truth, ctrl, d.signals),
        "a_w": axis("vertical"),
        "a_w_pitch": axis("pitch"),
        "a_w_roll": axis("roll"),
    }


def exact_loop_rms(d: Design, ctrl: ControllerDesign) -> dict[str, float]:
    """Exact stationary RMS of one controller on the scenario's (delayed-road) plant.

    Parameters
    ----------
    d : Design
        The scenario's design.
    ctrl : ControllerDesign
        One of its controllers (a linear law).

    Returns
    -------
    dict of str to float
        The RMS of every reported signal, in its unit.
    """
    return exact_rms(controller_loop(d, ctrl), d.road, d.speed, d.delay)


def exact_change_pct(d: Design, ctrl: ControllerDesign, passive: dict[str, float] | None = None) -> dict[str, float]:
    """Exact change of every signal against exact passive [%].

    Parameters
    ----------
    d : Design
        The scenario's design.
    ctrl : ControllerDesign
        One of its controllers (a linear law).
    passive : dict of str to float or None
        The passive RMS, if already known (else computed).

    Returns
    -------
    dict of str to float
        `100 (rms / rms_passive - 1)` of every signal with a change [%].
    """
    ref = exact_loop_rms(d, PASSIVE) if passive is None else passive
    return change_pct(exact_loop_rms(d, ctrl), ref, d.change_signals)


#: Frequencies of the frequency-response table in `metrics.json` [Hz].
FREQUENCY_GRID_HZ = np.geomspace(0.1, 30.0, 121)


def frequency_response_document(d: Design, controllers: Sequence[str]) -> dict[str, Any]:
    """Road-to-output magnitudes (rear input delayed) per controller on `FREQUENCY_GRID_HZ`.

    Units per metre of road: (m/s^2)/m, (rad/s^2)/m, m/m, N/m (forces). Linear laws only (a semi-active one has
    no frequency response).
    """
    f = FREQUENCY_GRID_HZ[FREQUENCY_GRID_HZ < 0.5 / d.dt]
    doc: dict[str, Any] = {"f_hz": f.tolist()}
    for c in dict.fromkeys(["passive", *(c for c in controllers if d.controllers[c].linear)]):
        H = np.abs(frequency_response(controller_loop(d, d.controllers[c]), f, d.delay))
        doc[c] = {s: H[:, j].tolist() for j, s in enumerate(d.signals)}
    return doc
