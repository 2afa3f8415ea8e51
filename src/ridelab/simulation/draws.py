"""The run's random inputs: the seed's independent streams, the road under the axles (random, an event or a
measured track) and the unit sensor noise (`wheel_road`, `wheel_roads`, `unit_noise`)."""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Sequence

import numpy as np

from ridelab.control.scenario import Design
from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.roads.continuous import source_wheel_inputs_runs
from ridelab.roads.events import deterministic_wheel_inputs, event_height, event_profile, linear_road_drive
from ridelab.roads.inputs import RoadDrive, WheelInputs, combine_tracks, iso_wheel_inputs, source_held_inputs
from ridelab.roads.measured import read_profile_crg, read_profile_csv
from ridelab.roads.profiles import RoadProfile
from ridelab.scenario.schema import Scenario

__all__ = ["Streams", "streams", "named_stream", "wheel_road", "unit_noise"]


def wheel_road(d: Design, rng: np.random.Generator, n_steps: int | None = None) -> WheelInputs:
    """The scenario's road under both axles (rear delayed exactly), as the truth plant receives it.

    Continuous road (default): with the exact path integrals through the truth
    vehicle on the plant's integration grid (`[plant] substeps` for the
    nonlinear plant); held road: the samples only. A road event or a measured
    track (`[road] kind`): its heights at the axles, held over each step.

    Parameters
    ----------
    d : Design
        The scenario's design.
    rng : numpy.random.Generator
        The road's random stream.
    n_steps : int or None
        Number of control steps (default the scenario's duration).

    Returns
    -------
    WheelInputs
        The road under the axles.
    """
    n = d.n_steps if n_steps is None else n_steps
    r = d.scenario.road
    if r.random and r.varying_speed:
        return _varying_road(d, rng, n)
    if r.random:
        return wheel_roads(d, rng, n, 1)[0]
    return dataclasses.replace(_deterministic_road(d, n), axles=d.vehicle.track_map)


def _varying_road(d: Design, rng: np.random.Generator, n: int) -> WheelInputs:
    """The random road at `[road] speed_profile` (`ridelab.roads.varying`): each independent road process of the
    tracks through the truth's columns of its own road, combined as `wheel_roads` combines them."""
    from ridelab.roads.varying import speed_profile_of, varying_wheel_inputs

    v = d.truth
    B_roads = v.B[:, v.input_index(v.roads)]
    m = d.scenario.plant.substeps if d.scenario.plant.model == "nonlinear" else 1
    profile = speed_profile_of(d.scenario.road.speed_profile or [])
    parts = [(varying_wheel_inputs(src, d.speed, profile, d.vehicle.length, d.dt, n, v.A, B_roads @ P, rng, m), wl, wr)
             for src, wl, wr, P in d.road_parts]  # fmt: skip
    combined = parts[0][0] if d.coherence is None else combine_tracks(parts)
    return dataclasses.replace(combined, axles=d.vehicle.track_map)


def _deterministic_road(d: Design, n: int) -> WheelInputs:
    """A road event or a measured track under the axles and wheel tracks.

    An event is on both wheel tracks, or on the one `[road] side` names (the other flat); a measured CSV track
    with `height_right_m` gives the right track its own road; an OpenCRG road is read along each wheel track
    (`[road] lateral` is the vehicle's centre line, the tracks at the corners' mean lateral positions). Held
    (`[plant] road_input = "held"`): the heights at the axles, held over each step. Continuous (default): the
    profile is a straight line between its samples (an event: sampled every `ridelab.roads.events.EVENT_SPACING_M`)
    and the truth receives the exact increments of that road over each integration step
    (`ridelab.roads.events.linear_road_drive`).
    """
    r = d.scenario.road
    L = d.vehicle.length
    sides = d.vehicle.sides
    start = 0.0
    if r.kind in ("csv", "crg"):  # a measured track
        assert r.file is not None
        if r.kind == "csv":
            track, right = read_profile_csv(r.file)
        else:
            track = read_profile_crg(r.file, (r.lateral or 0.0) + sides["left"])
            right = read_profile_crg(r.file, (r.lateral or 0.0) + sides["right"]) if "right" in sides else None
        start = float(track.distance[0]) + L  # the rear axle on the track's first sample
        need = start + d.speed * d.dt * (n if d.road_input == "continuous" else n - 1)  # (continuous: the last step too)
        if need > track.distance[-1]:
            raise ScenarioError(
                "road.file", r.file, f"a track of at least {need - track.distance[0]:g} m (wheelbase + speed x duration): "
                f"it covers {track.distance[-1] - track.distance[0]:g} m",
            )  # fmt: skip
    else:
        assert r.height is not None
        position, length, n1, n2 = 10.0 if r.position is None else r.position, r.length or 0.0, r.n_start or 0.0, r.n_end or 0.0
        if r.side != "both" and "right" not in sides:
            raise ScenarioError("road.side", r.side, f'"both": the {d.vehicle.kind} car has one wheel track')

        def height(s: Array) -> Array:
            return event_height(r.kind, s, position, r.height or 0.0, length, n1, n2)

        lo, hi = -L - 1.0, d.speed * d.dt * n + 1.0
        bump = event_profile(height, lo, hi, (position, position + length))
        flat = RoadProfile(distance=np.array([lo, hi]), height=np.zeros(2))
        track, right = (bump, None) if r.side == "both" else (bump, flat) if r.side == "left" else (flat, bump)
    held = deterministic_wheel_inputs(track.at, d.speed, L, d.dt, n, start, right.at if right is not None else None)
    if d.road_input != "continuous":
        return held
    v = d.truth
    m = d.scenario.plant.substeps if d.scenario.plant.model == "nonlinear" else 1
    tracks = {"left": track, "right": right if right is not None else track}
    profiles = [tracks["right" if c.lateral < 0 else "left"] for c in d.vehicle.corners]
    offsets = [c.road_offset for c in d.vehicle.corners]
    inc = linear_road_drive(profiles, offsets, d.speed, start, d.dt, n, v.A, v.B[:, v.input_index(v.roads)], m)
    sub = deterministic_wheel_inputs(track.at, d.speed, L, d.dt / m, n * m + 1, start,
                                     right.at if right is not None else None)  # fmt: skip
    drive = RoadDrive(h=d.dt / m, increments=inc, front=sub.front, rear=sub.rear, front_right=sub.front_right,
                      rear_right=sub.rear_right)  # fmt: skip
    return dataclasses.replace(held, drive=drive)


def wheel_roads(
    d: Design, rng: np.random.Generator, n_steps: int, n_runs: int, substeps: int | None = None
) -> list[WheelInputs]:
    """`n_runs` independent roads as `wheel_road` gives one (the continuous road drawn in one pass), on the
    truth plant's integration grid (`substeps`: the scenario's plant unless given). The road at the control
    steps and its path integrals over each control step do not depend on `substeps` (the same numbers of `rng`:
    `ridelab.roads.continuous.source_wheel_inputs_runs`).

    Each independent road process of the tracks (`Design.road_parts`; one ISO road on a vehicle with one
    track) is drawn — held: the ISO road by `[road] generator`, a shaped process exactly; continuous: with its
    exact path integrals through the truth's columns of its own road — and two tracks are combined
    (`ridelab.roads.inputs.combine_tracks`).
    """
    L = d.vehicle.length
    v = d.truth
    B_roads = v.B[:, v.input_index(v.roads)]
    if substeps is None:
        substeps = d.scenario.plant.substeps if d.scenario.plant.model == "nonlinear" else 1
    m = substeps
    gen = d.scenario.road.generator
    per_source = []
    for src, wl, wr, P in d.road_parts:
        if d.road_input == "continuous":
            runs = source_wheel_inputs_runs(src, d.speed, L, d.dt, n_steps, v.A, B_roads @ P, rng, n_runs, m)
        elif src.m == 1:  # the ISO road itself (one state): any generator
            runs = [iso_wheel_inputs(d.road, d.speed, L, d.dt, n_steps, rng, gen) for _ in range(n_runs)]
        else:
            runs = [source_held_inputs(src, d.speed, L, d.dt, n_steps, rng) for _ in range(n_runs)]
        per_source.append((runs, wl, wr))
    if d.coherence is None:
        combined = per_source[0][0]
    else:
        combined = [combine_tracks([(runs[r], wl, wr) for runs, wl, wr in per_source]) for r in range(n_runs)]
    return [dataclasses.replace(w, axles=d.vehicle.track_map) for w in combined]


def unit_noise(rng: np.random.Generator, n_steps: int, n_runs: int | None = None, *, sensors: Sequence[str]) -> dict[str, Array]:
    """Unit-variance white noise per sensor name (every sensor the vehicle has, `Vehicle.sensors`, in that order).

    Each controller scales the series of its sensors by their std, so two
    filters that measure the same sensor see the same noise.

    Parameters
    ----------
    rng : numpy.random.Generator
        The noise stream.
    n_steps : int
        Number of samples.
    n_runs : int or None
        Number of realisations (None: one, without a run axis).
    sensors : sequence of str
        The sensor names.

    Returns
    -------
    dict of str to array
        Per sensor, shape (n_steps,) or (n_steps, n_runs).
    """
    shape = (n_steps, len(sensors)) if n_runs is None else (n_steps, n_runs, len(sensors))
    w = rng.standard_normal(shape)
    return {s: w[..., j] for j, s in enumerate(sensors)}


@dataclasses.dataclass(frozen=True)
class Streams:
    """The run's four independent random streams.

    Parameters
    ----------
    road : numpy.random.SeedSequence
        The road's draw.
    noise : numpy.random.SeedSequence
        The sensors' noise.
    monte_carlo : numpy.random.SeedSequence
        The estimator checks' runs.
    faults : numpy.random.SeedSequence
        The sensor faults.
    """
    road: np.random.SeedSequence
    noise: np.random.SeedSequence
    monte_carlo: np.random.SeedSequence
    faults: np.random.SeedSequence


def streams(sc: Scenario) -> Streams:
    """The run's four independent streams of `SeedSequence(road.seed)` (see `run`).

    Parameters
    ----------
    sc : Scenario
        The scenario (its `[road] seed`).

    Returns
    -------
    Streams
        Road, noise, Monte Carlo and fault streams.
    """
    return Streams(*np.random.SeedSequence(sc.road.seed).spawn(4))


def named_stream(parent: np.random.SeedSequence, name: str) -> np.random.SeedSequence:
    """A child stream of `parent` keyed by a name, so a controller's Monte Carlo batch does not depend on the others.

    Parameters
    ----------
    parent : numpy.random.SeedSequence
        The parent stream.
    name : str
        The key (a controller's name).

    Returns
    -------
    numpy.random.SeedSequence
        The child, the same for the same parent and name.
    """
    return np.random.SeedSequence(parent.entropy, spawn_key=(*parent.spawn_key, zlib.crc32(name.encode("utf-8"))))


def road_ahead(d: Design, front: Array, steps: int, rng: np.random.Generator) -> Array:
    """What a look-ahead sensor reads: the road under the front wheels `steps` samples later, shape of `front`
    ((n_steps,) or (n_steps, n_runs)) [m].

    Inside the record it is the front road itself, `front[k + steps]`; beyond its end the road continues by its
    own law from the last sample (the OU road sampled every `dt` is the AR(1) recursion
    `q[k+1] = phi q[k] + sqrt(var (1 - phi^2)) xi`, `phi = e^{-a dt}`: exact), drawn from `rng` — a stream of
    its own, so that the other controllers' road does not depend on it.
    """
    spec = d.road
    phi = float(np.exp(-spec.rate(d.speed) * d.dt))
    sd = float(np.sqrt(spec.variance * (1.0 - phi * phi)))
    n = front.shape[0]
    out = np.empty_like(front)
    k = min(steps, n)
    out[: n - k] = front[k:]
    q = front[-1].copy() if front.ndim > 1 else np.array(front[-1])
    for i in range(n - k, n):
        q = phi * q + sd * rng.standard_normal(np.shape(q))
        out[i] = q
    return out


def lookahead_draws(
    d: Design, roads: Array, lead_s: float, road_seq: np.random.SeedSequence, noise_seq: np.random.SeedSequence
) -> tuple[Array, Array]:  # fmt: skip
    """A look-ahead sensor's road and unit noise on a record of the road under the wheels.

    Parameters
    ----------
    d : Design
        The scenario's design (one wheel track).
    roads : array, shape (n_steps, n_roads) or (n_steps, n_roads, n_runs)
        The road under the wheels [m].
    lead_s : float
        The sensor's lead (`ControllerDesign.lookahead_s`) [s], a whole number of steps.
    road_seq : numpy.random.SeedSequence
        The road's stream, whose named child draws the road beyond the record (nothing else drawn from it changes).
    noise_seq : numpy.random.SeedSequence
        The noise's stream, whose named child draws the sensor's noise (nothing else drawn from it changes).

    Returns
    -------
    ahead : array, shape (n_steps,) or (n_steps, n_runs)
        What the sensor reads (`road_ahead`) [m].
    unit : array, the same shape
        Its unit-variance noise.
    """
    from ridelab.models.design import LOOKAHEAD_SENSOR

    front = roads[:, front_road_index(d)]
    steps = round(lead_s / d.dt)
    ahead = road_ahead(d, front, steps, np.random.default_rng(named_stream(road_seq, f"ahead-{steps}")))
    unit = np.random.default_rng(named_stream(noise_seq, LOOKAHEAD_SENSOR)).standard_normal(front.shape)
    return ahead, unit


def front_road_index(d: Design) -> int:
    """The road input under the foremost wheel (one wheel track: a look-ahead sensor reads the road ahead of it)."""
    front = [c for c in d.vehicle.corners if c.road_offset == 0]
    return d.vehicle.system.roads.index(front[0].road)
