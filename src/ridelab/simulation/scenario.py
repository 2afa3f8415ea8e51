"""Simulating a designed scenario: every controller on the run's road, sensor noise and faults, on the
scenario's truth plant (`simulate_scenario`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.control.scenario import Design
from ridelab.models.design import LOOKAHEAD_SENSOR
from ridelab.models.nonlinear import NonlinearPlant, nonlinear_plant
from ridelab.roads.inputs import WheelInputs
from ridelab.simulation.draws import lookahead_draws, streams, unit_noise, wheel_road
from ridelab.simulation.faults import FaultSpec, draw_faults
from ridelab.simulation.loop import Events, Trajectory, simulate, simulate_plant
from ridelab.simulation.metrics import first_index

__all__: list[str] = []  # internal: no public names (see the API reference)


@dataclass(frozen=True)
class Simulated:
    """The simulated part of `run`: the road, every controller's trajectory, events and fault-free twins.

    Parameters
    ----------
    road : WheelInputs
    trajectories : dict of str to Trajectory
        By controller name (passive included).
    events : dict of str to Events
        Limit and estimator events (nonlinear plant or faults; else empty).
    fault_free : dict of str to Trajectory
        The estimating controllers again without the faults (when faulty).
    """

    road: WheelInputs
    trajectories: dict[str, Trajectory]
    events: dict[str, Events]
    fault_free: dict[str, Trajectory]


def simulate_scenario(d: Design) -> Simulated:
    """Simulate every controller of a design on the scenario's road, noise and faults (`ridelab.simulation.draws.streams`)."""
    sc = d.scenario
    seqs = streams(sc)
    road_seq, noise_seq, fault_seq = seqs.road, seqs.noise, seqs.faults
    road = wheel_road(d, np.random.default_rng(road_seq))
    noise = unit_noise(np.random.default_rng(noise_seq), d.n_steps, sensors=d.vehicle.sensors)
    to_run = list(d.controllers.values())
    ahead = lookahead_inputs(d, road.r, to_run, road_seq, noise_seq, noise)
    dt = sc.simulation.dt
    events: dict[str, Events] = {}
    fault_free: dict[str, Trajectory] = {}
    if sc.plant.model == "linear" and not sc.faults and not any(c.constrained for c in to_run):
        trajs = simulate(d.truth, road, dt, to_run, noise, d.signals, ahead)
    else:
        plant = truth_plant(d)
        start = first_index(dt, sc.simulation.discard)
        specs: dict[str, FaultSpec] = {
            k: FaultSpec(**{**f.model_dump(), "dropouts": tuple(tuple(w) for w in f.dropouts)}) for k, f in sc.faults.items()
        }
        seeds = dict(zip(d.vehicle.sensors, fault_seq.spawn(len(d.vehicle.sensors)), strict=True))
        faults = {
            c.name: draw_faults(specs, c.kalman.sensors, c.kalman.noise_std, dt, d.n_steps, seeds)
            for c in to_run if c.kalman is not None and sc.faults
        }  # fmt: skip
        gate = sc.kalman.gate()
        runs = simulate_plant(
            plant, road, dt, to_run, noise, faults or None, d.signals, start, gate=gate,
            partial=sc.kalman.partial_updates, ahead=ahead,
        )  # fmt: skip
        trajs = {c: tr for c, (tr, _) in runs.items()}
        events = {c: ev for c, (_, ev) in runs.items()}
        if faults:
            est = [c for c in to_run if c.name in faults]
            clean = simulate_plant(plant, road, dt, est, noise, None, d.signals, start, gate=gate, ahead=ahead)
            fault_free = {c: tr for c, (tr, _) in clean.items()}
    return Simulated(road=road, trajectories=trajs, events=events, fault_free=fault_free)


def lookahead_inputs(
    d: Design, r: np.ndarray, controllers: list[ControllerDesign], road_seq: np.random.SeedSequence,
    noise_seq: np.random.SeedSequence, noise: dict[str, np.ndarray],
) -> dict[str, np.ndarray]:  # fmt: skip
    """The road each look-ahead sensor reads (by controller name; `ridelab.simulation.draws.road_ahead`), `r`
    (n_steps, n_roads) the road under the wheels; the road beyond the record and the sensors' unit noise
    (`noise[LOOKAHEAD_SENSOR]`, added in place) come from streams of their own (named children of the road's and the
    noise's), so that no other controller's inputs depend on them.
    """
    out: dict[str, np.ndarray] = {}
    for c in controllers:
        if c.lookahead_s > 0:  # (the noise is one stream: the same for every look-ahead sensor)
            out[c.name], noise[LOOKAHEAD_SENSOR] = lookahead_draws(d, r, c.lookahead_s, road_seq, noise_seq)
    return out


def truth_plant(d: Design) -> NonlinearPlant:
    """The scenario's truth plant for `ridelab.simulation.loop.simulate_plant`.

    The linear plant is the nonlinear one with every limit off and one step per
    sample (the exact step of docs/explanation/method.md#truth-plant).
    """
    pl = d.scenario.plant
    dt = d.scenario.simulation.dt
    if pl.model == "linear":
        return nonlinear_plant(d.vehicle, dt, actuator_bandwidth_hz=pl.actuator_bandwidth_hz, lift_off=False, substeps=1)
    return nonlinear_plant(
        d.vehicle, dt, force_limit=pl.force_limit, actuator_bandwidth_hz=pl.actuator_bandwidth_hz,
        travel_limit=pl.travel_limit, bump_stop_stiffness=pl.bump_stop_stiffness, lift_off=pl.lift_off, substeps=pl.substeps,
    )  # fmt: skip
