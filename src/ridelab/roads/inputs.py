"""The wheel inputs: the road under each axle (the rear wheels on the front's road, delayed) as sampled or held
heights and their rates.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.models.statespace import Array
from ridelab.roads.profiles import PROFILE_GENERATORS, RoadProfile
from ridelab.roads.spec import RoadSpec, TrackSource

__all__ = [
    "RoadDrive",
    "WheelInputs",
    "wheel_inputs",
    "iso_wheel_inputs",
]


@dataclass(frozen=True)
class RoadDrive:
    """What a continuous road delivers to a linear plant over each integration step.

    For a plant `dx/dt = A x + B_road [qf(t), qr(t)]` (and any other input
    held), the exact increment of the state over `[t_i, t_i + h)` is
    `x[i+1] = e^{A h} x[i] + (held-input terms) + increments[i]` with

    `increments[i] = int_0^h e^{A (h - s)} B_road [qf(t_i + s), qr(t_i + s)] ds`

    (docs/explanation/method.md#truth-plant): the road moves within the step.

    Parameters
    ----------
    h : float
        Integration step [s].
    increments : array, shape (n_sub, n)
        Per step `i`, the road's exact contribution [state units].
    front : array, shape (n_sub + 1,)
        Road height under the front tyre at `t_i = i h` [m].
    rear : array, shape (n_sub + 1,)
        Road height under the rear tyre at `t_i = i h` [m].
    front_right : array, shape (n_sub + 1,), or None
        The right wheel track's `front`, where it differs.
    rear_right : array, shape (n_sub + 1,), or None
        The right wheel track's `rear`, where it differs.
    """

    h: float
    increments: Array
    front: Array
    rear: Array
    front_right: Array | None = None
    rear_right: Array | None = None


@dataclass(frozen=True)
class WheelInputs:
    """Road heights under the axles at the simulation instants.

    Parameters
    ----------
    t : array, shape (n_steps,)
        Sample times `k dt` [s].
    front : array, shape (n_steps,)
        Road height under the front axle [m].
    rear : array, shape (n_steps,)
        Road height under the rear axle [m].
    delay : float
        Rear delay `L/u` [s].
    drive : RoadDrive or None
        The continuous road's exact path integrals through the truth plant (`None`: the road is held over each
        step, `[plant] road_input = "held"`).
    axles : array, shape (n_roads, 4) or None
        Which axle and wheel track each road input of the vehicle is at, over `[front, rear, front_right,
        rear_right]` (`ridelab.models.vehicle.Vehicle.track_map`); None: the inputs are `[front, rear]`.
    front_right : array, shape (n_steps,), or None
        The right wheel track's road under the axles, where it differs from the left (`front`) [m]; None:
        the same road on both tracks.
    rear_right : array, shape (n_steps,), or None
        The right wheel track's road under the axles, where it differs from the left (`rear`) [m]; None:
        the same road on both tracks.
    """

    t: Array
    front: Array
    rear: Array
    delay: float
    drive: RoadDrive | None = None
    axles: Array | None = None
    front_right: Array | None = None
    rear_right: Array | None = None

    def at_roads(self, front: Array, rear: Array, front_right: Array | None = None, rear_right: Array | None = None) -> Array:
        """The vehicle's road inputs from axle samples `front`, `rear` (n,) of the left track (and of the right,
        if it differs), shape (n, n_roads) [m].
        """
        if self.axles is None:
            return np.column_stack([front, rear])
        fr = front if front_right is None else front_right
        rr = rear if rear_right is None else rear_right
        return np.ascontiguousarray(np.column_stack([front, rear, fr, rr]) @ self.axles.T)

    @property
    def r(self) -> Array:
        """The road under each tyre (the vehicle's road inputs), shape (n_steps, n_roads) [m]."""
        return self.at_roads(self.front, self.rear, self.front_right, self.rear_right)


def wheel_inputs(
    profile: RoadProfile, speed: float, wheelbase: float, dt: float, n_steps: int, start: float = 0.0
) -> WheelInputs:
    """Front and rear road heights for a vehicle at constant speed.

    The front axle is at `start + u t_k`, the rear `wheelbase` behind, so
    `qr(t) = qf(t - L/u)` exactly; positions between profile samples are
    linearly interpolated.

    Parameters
    ----------
    profile : RoadProfile
        The road under both axles (one wheel track).
    speed : float
        Vehicle speed `u` [m/s].
    wheelbase : float
        `lf + lr` [m].
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    start : float
        Front-axle position at t = 0 [m].

    Returns
    -------
    WheelInputs
        The heights held over each step (`drive = None`).
    """
    t = np.arange(n_steps) * dt
    s_front = start + speed * t
    return WheelInputs(
        t=t,
        front=profile.at(s_front),
        rear=profile.at(s_front - wheelbase),
        delay=wheelbase / speed,
    )


def iso_wheel_inputs(
    spec: RoadSpec,
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    rng: np.random.Generator,
    generator: str = "ou",
) -> WheelInputs:
    """Exact ISO-road wheel inputs: one stationary profile, the rear delayed.

    The profile is sampled exactly at the union of the front positions
    `u k dt` and the rear positions `u k dt - L` (for an integer number of
    steps of delay these coincide, so no interpolation happens at all).

    Parameters
    ----------
    spec : RoadSpec
        The random road.
    speed : float
        Vehicle speed [m/s].
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    rng : numpy.random.Generator
        The road's random stream.
    generator : str
        How the profile is drawn, a key of `PROFILE_GENERATORS` (`"ou"`: exact OU samples).

    Returns
    -------
    WheelInputs
        Front and rear heights held over each step (`drive = None`).
    """
    d = sum(split_delay(wheelbase / speed, dt))
    k = np.arange(n_steps, dtype=float)
    grid = np.arange(-int(d), n_steps, dtype=float) if d == round(d) else np.union1d(k, k - d)
    profile = PROFILE_GENERATORS[generator](spec, grid * speed * dt, rng)
    # both axles sit exactly on grid points: index, do not interpolate
    front = profile.height[np.searchsorted(grid, k)]
    rear = profile.height[np.searchsorted(grid, k - d)]
    return WheelInputs(t=k * dt, front=front, rear=rear, delay=wheelbase / speed)


def combine_tracks(parts: Sequence[tuple[WheelInputs, float, float]]) -> WheelInputs:
    """The road of two wheel tracks from independent road processes: `(inputs, to_left, to_right)` each (the
    weights of `track_sources`); the heights and the exact increments add up.
    """
    first = parts[0][0]

    def mix(get: Callable[[Any], Array], side: int) -> Array:
        return np.asarray(sum(p[1 + side] * get(p[0]) for p in parts))

    drive = None
    if first.drive is not None:
        drives = [(p[0].drive, p[1], p[2]) for p in parts]
        drive = RoadDrive(
            h=first.drive.h, increments=np.asarray(sum(dv.increments for dv, _, _ in drives if dv is not None)),
            front=mix(lambda w: w.drive.front, 0), rear=mix(lambda w: w.drive.rear, 0),
            front_right=mix(lambda w: w.drive.front, 1), rear_right=mix(lambda w: w.drive.rear, 1),
        )  # fmt: skip
    return WheelInputs(
        t=first.t, front=mix(lambda w: w.front, 0), rear=mix(lambda w: w.rear, 0), delay=first.delay, drive=drive,
        front_right=mix(lambda w: w.front, 1), rear_right=mix(lambda w: w.rear, 1),
    )  # fmt: skip


def sample_source(source: TrackSource, times: Array, rng: np.random.Generator) -> Array:
    """Exact samples of a road process's height at increasing `times` [s] (from its stationary law; the exact
    Gaussian transition between neighbours, one per distinct interval), shape (n,) [m].
    """
    from ridelab.models.statespace import van_loan

    t = np.asarray(times, dtype=float)
    gaps = np.diff(t)
    keys, inverse = np.unique(np.round(gaps, 12), return_inverse=True)
    steps = []
    for g in keys:
        Phi, Q = van_loan(source.A, source.noise, float(g))
        w, V = np.linalg.eigh(0.5 * (Q + Q.T))
        steps.append((Phi, V * np.sqrt(np.maximum(w, 0.0))))
    P0 = source.stationary_covariance()
    w, V = np.linalg.eigh(P0)
    xi = rng.standard_normal((t.size, source.m))
    s = (V * np.sqrt(np.maximum(w, 0.0))) @ xi[0]
    q = np.empty(t.size)
    q[0] = source.c @ s
    for i, k in enumerate(inverse):
        Phi, L = steps[k]
        s = Phi @ s + L @ xi[i + 1]
        q[i + 1] = source.c @ s
    return q


def source_held_inputs(
    source: TrackSource, speed: float, wheelbase: float, dt: float, n_steps: int, rng: np.random.Generator
) -> WheelInputs:
    """Held-road samples of a road process under the front axle at `k dt` and the rear at `k dt - L/u`
    (`sample_source` on the union of the two grids).
    """
    d = sum(split_delay(wheelbase / speed, dt))
    k = np.arange(n_steps, dtype=float)
    grid = np.arange(-int(d), n_steps, dtype=float) if d == round(d) else np.union1d(k, k - d)
    q = sample_source(source, grid * dt, rng)
    return WheelInputs(t=k * dt, front=q[np.searchsorted(grid, k)], rear=q[np.searchsorted(grid, k - d)],
                       delay=wheelbase / speed)  # fmt: skip


def split_delay(delay: float, h: float) -> tuple[int, float]:
    """The rear axle's delay in steps: `delay / h = d + eps` with `d` integer and `0 <= eps < 1` (snapped to an
    integer within 1e-9 of one: a delay of a whole number of steps is exact).
    """
    x = delay / h
    r = round(x)
    if abs(x - r) < 1e-9 * max(1.0, x):
        return int(r), 0.0
    d = int(np.floor(x))
    return d, float(x - d)
