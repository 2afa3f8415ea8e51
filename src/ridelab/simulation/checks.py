"""The estimators' Monte Carlo checks of a run: each filter on its design model and on the plant, on realisations
shared by every filter (`estimator_checks`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.control.kalman import KalmanDesign, discretise
from ridelab.control.scenario import Design
from ridelab.models.design import LOOKAHEAD_SENSOR
from ridelab.models.statespace import Array
from ridelab.simulation.arrays import step_increments
from ridelab.simulation.draws import lookahead_draws, named_stream, streams, unit_noise, wheel_roads
from ridelab.simulation.metrics import first_index
from ridelab.simulation.validation import Consistency, design_model_consistency, plant_consistency

__all__: list[str] = []  # internal: no public names (see the API reference)


def _true_filter_model(d: Design, ctrl: ControllerDesign) -> KalmanDesign:
    """The filter's design model with the noise the world really has (no fictitious recovery noise)."""
    kf = ctrl.kalman
    assert kf is not None
    return dataclasses.replace(kf, model=discretise(d.model_of(ctrl), d.dt, kf.model.road_model))


@dataclass(frozen=True)
class PlantCheckInputs:
    """The realisations of the plant consistency check, shared by every filter of a run.

    Parameters
    ----------
    roads : array, shape (n_steps, n_roads, n_runs)
        Road samples under the tyres [m] (runs last: the kernel's layout).
    increments : array, shape (n_steps, n_truth, n_runs)
        The road's exact increment of the truth state per step.
    noise : dict of str to array, shape (n_steps, n_runs)
        Unit sensor noise per sensor name.
    settle : int
        First step used (the truth starts at rest).
    seq : numpy.random.SeedSequence
        A child of the realisations' stream: what a look-ahead sensor reads beyond them and its noise come from its
        named children (`ridelab.simulation.draws.named_stream`), drawing nothing from the rest.
    """

    roads: Array
    increments: Array
    noise: dict[str, Array]
    settle: int
    seq: np.random.SeedSequence


def plant_check_inputs(d: Design, rng: np.random.Generator) -> PlantCheckInputs:
    """Draw the plant check's roads and sensor noise (`validation.runs` of `discard + validation.duration`); a
    look-ahead sensor's draws come from the run's Monte Carlo stream's child `"look-ahead check"`.
    """
    v = d.scenario.validation
    settle = first_index(d.dt, d.scenario.simulation.discard)
    n_plant = settle + round(v.duration / d.dt)
    runs = wheel_roads(d, rng, n_plant, v.runs, substeps=1)  # (the check's truth is the linear plant, step by step)
    roads = np.stack([w.r for w in runs], axis=2)
    incs = np.stack([step_increments(d.truth, w, d.dt) for w in runs], axis=2)
    noise = unit_noise(rng, n_plant, v.runs, sensors=d.vehicle.sensors)
    seq = named_stream(streams(d.scenario).monte_carlo, "look-ahead check")
    return PlantCheckInputs(roads=roads, increments=incs, noise=noise, settle=settle, seq=seq)


def run_validation(
    d: Design, ctrl: ControllerDesign, rng: np.random.Generator, inputs: PlantCheckInputs | None = None
) -> dict[str, Consistency]:
    """Monte Carlo estimator check of one filter, on its design-model truth and on the plant.

    `inputs`: the plant check's realisations (drawn from `rng` if not given); the
    filter's initial errors and the design-model realisations come from `rng`.
    """
    kf = ctrl.kalman
    assert kf is not None and ctrl.K is not None
    v = d.scenario.validation
    n_steps = round(v.duration / d.dt)
    pin = plant_check_inputs(d, rng) if inputs is None else inputs
    design_check = design_model_consistency(_true_filter_model(d, ctrl), kf, ctrl.K, v.runs, n_steps, rng)
    # plant: the filter starts with an error drawn from its own P(0|-1); skip the first
    # `discard` seconds all the same (the truth starts at rest, not stationary)
    ahead = None
    if ctrl.lookahead_s > 0:  # the sensor of the road ahead: that road and its unit noise from streams of their own
        ahead, unit = lookahead_draws(d, pin.roads, ctrl.lookahead_s, pin.seq, pin.seq)
        pin = dataclasses.replace(pin, noise={**pin.noise, LOOKAHEAD_SENSOR: unit})
    noise = np.stack([pin.noise[s] * sd for s, sd in zip(kf.sensors, kf.noise_std, strict=True)], axis=1)
    plant_check = plant_consistency(d.truth, pin.roads, pin.increments, kf, ctrl.K, d.dt, noise, pin.settle, rng, ahead,
                                    ctrl.schedule)  # fmt: skip
    return {"plant": plant_check, "design-model": design_check}


def checked(d: Design) -> list[str]:
    """The controllers whose estimators `estimator_checks` checks (none when `[validation]` is off)."""
    return [c.name for c in d.estimating()] if d.scenario.validation.enabled else []


def estimator_checks(d: Design, names: Sequence[str] | None = None) -> dict[str, dict[str, Consistency]] | None:
    """Every estimator's Monte Carlo check (`[validation]`), on realisations of the plant shared by all, from the
    run's Monte Carlo stream (`ridelab.simulation.draws.streams`; one child per controller name, so a controller's check
    does not depend on which others run); None when the checks are off or no listed controller estimates.

    `names`: only these of `checked` (each gives what it gives in the whole set: a caller may deal the
    filters out to processes and join the dictionaries).
    """
    todo = checked(d) if names is None else [c for c in checked(d) if c in names]
    if not todo:
        return None
    mc_seq = streams(d.scenario).monte_carlo
    pin = plant_check_inputs(d, np.random.default_rng(named_stream(mc_seq, "plant-check realisations")))
    return {c: run_validation(d, d.controllers[c], np.random.default_rng(named_stream(mc_seq, c)), pin) for c in todo}
