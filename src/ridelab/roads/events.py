"""Deterministic road events (bump, pothole, step, sine) and the wheel drives of any deterministic profile.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ridelab.models.statespace import Array
from ridelab.roads.inputs import WheelInputs
from ridelab.roads.profiles import RoadProfile

__all__ = [
    "deterministic_wheel_inputs",
    "event_profile",
]


#: Deterministic road events (`[road] kind`): the keys each takes besides `position`.
EVENT_KEYS: dict[str, tuple[str, ...]] = {
    "bump": ("height", "length"),
    "pothole": ("height", "length"),
    "ramp": ("height", "length"),
    "step": ("height",),
    "sweep": ("height", "length", "n_start", "n_end"),
}


def event_height(
    kind: str,
    s: Array,
    position: float,
    height: float,
    length: float = 0.0,
    n_start: float = 0.0,
    n_end: float = 0.0,
) -> Array:
    """Road height of a deterministic event along the path [m], zero before it.

    With `x = s - position` [m]: `bump` a half sine `h sin(pi x / l)` on
    `0 <= x <= l`; `pothole` the same downwards; `ramp` rising linearly to
    `h` over `l` and staying; `step` `h` from `x = 0` on; `sweep`
    `h sin(2 pi (n_start x + (n_end - n_start) x^2 / (2 l)))` on `0 <= x <= l`
    (the spatial frequency rising linearly from `n_start` to `n_end` [cycles/m]).

    Parameters
    ----------
    kind : str
        A key of `EVENT_KEYS`.
    s : array
        Positions along the path [m].
    position : float
        Where the event starts [m].
    height : float
        Height, depth or amplitude [m].
    length : float
        [m]; n_start, n_end : float — [cycles/m].
    """
    x = np.asarray(s, dtype=float) - position
    inside = (x >= 0) & (x <= length)
    if kind in ("bump", "pothole"):
        sign = 1.0 if kind == "bump" else -1.0
        return np.where(inside, sign * height * np.sin(np.pi * np.clip(x, 0.0, length) / length), 0.0)
    if kind == "ramp":
        return height * np.clip(x / length, 0.0, 1.0)
    if kind == "step":
        return np.where(x >= 0, height, 0.0)
    if kind == "sweep":
        xc = np.clip(x, 0.0, length)
        phase = n_start * xc + (n_end - n_start) * xc**2 / (2.0 * length)
        return np.where(inside, height * np.sin(2.0 * np.pi * phase), 0.0)
    raise ValueError(f"road event {kind!r}: one of {list(EVENT_KEYS)}")


def deterministic_wheel_inputs(
    height_at: Callable[[Array], Array],
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    start: float = 0.0,
    height_right_at: Callable[[Array], Array] | None = None,
) -> WheelInputs:
    """Wheel inputs of a road given as a height function of the path position (held over each step).

    The front axle is at `start + u t_k`, the rear `wheelbase` behind: `qr(t) = qf(t - L/u)` exactly.

    Parameters
    ----------
    height_at : callable
        Road height [m] of the (left) wheel track as a function of the path position [m] (vectorised).
    speed : float
        Vehicle speed [m/s].
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    start : float
        Front-axle position at t = 0 [m].
    height_right_at : callable or None
        The right wheel track's height, where it differs from `height_at` (the left).

    Returns
    -------
    WheelInputs
        The heights under the axles (`right_front`, `right_rear` set when `height_right_at` is given).
    """
    t = np.arange(n_steps) * dt
    s = start + speed * t
    fr = None if height_right_at is None else np.asarray(height_right_at(s))
    rr = None if height_right_at is None else np.asarray(height_right_at(s - wheelbase))
    return WheelInputs(t=t, front=np.asarray(height_at(s)), rear=np.asarray(height_at(s - wheelbase)),
                       delay=wheelbase / speed, front_right=fr, rear_right=rr)  # fmt: skip


#: Spacing [m] at which a road event (a height function of the path) is sampled for the continuous truth, its kinks
#: (the event's start and end) on the grid: straight lines between (the default events: well below 1e-4 of the
#: event's height from the function, and the vehicle's response with them).
EVENT_SPACING_M = 0.005


def event_profile(height_at: Callable[[Array], Array], lo: float, hi: float, kinks: Sequence[float] = ()) -> RoadProfile:
    """A road event as a straight-line profile for the continuous truth.

    `height_at` is sampled every `EVENT_SPACING_M` over `[lo, hi]` and at its `kinks` (where it is not smooth).

    Parameters
    ----------
    height_at : callable
        Road height [m] as a function of the path position [m] (vectorised).
    lo : float
        Where the span sampled starts [m].
    hi : float
        Where it ends [m].
    kinks : sequence of float
        Positions where the height is not smooth [m] (sampled exactly).

    Returns
    -------
    RoadProfile
        The sampled profile (straight lines between samples).
    """
    n = max(2, int(np.ceil((hi - lo) / EVENT_SPACING_M)) + 1)
    x = np.union1d(np.linspace(lo, hi, n), [k for k in kinks if lo < k < hi])
    return RoadProfile(distance=x, height=np.asarray(height_at(x), dtype=float))


def _ramp_responses(A: Array, b: Array, taus: Array) -> Array:
    """`int_0^tau e^{A (tau - s)} b s ds` for every `tau` [s], shape (len(taus), n): the state a unit ramp
    input through `b` leaves after `tau`. By the eigen-decomposition `A = V diag(l) V^-1` (each mode
    `(e^{l tau} - 1 - l tau) / l^2`, its series for small `l tau`), or one matrix exponential per `tau` when
    `V` is ill-conditioned.
    """
    taus = np.asarray(taus, dtype=float)
    n = A.shape[0]
    if taus.size == 0:
        return np.zeros((0, n))
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        c = np.linalg.solve(V, b.astype(complex))
        x = np.outer(taus, lam)
        small = np.abs(x) < 1e-3
        safe = np.where(small, 1.0, lam[None, :])
        phi = np.where(small, taus[:, None] ** 2 * (0.5 + x / 6.0 + x**2 / 24.0),
                       (np.expm1(x) - x) / safe**2)  # fmt: skip
        return np.asarray(((phi * c[None, :]) @ V.T).real)
    from scipy.linalg import expm

    M = np.zeros((taus.size, n + 2, n + 2))
    M[:, :n, :n] = A
    M[:, :n, n] = b
    M[:, n, n + 1] = 1.0
    return np.asarray(expm(M * taus[:, None, None])[:, :n, n + 1])


def linear_road_drive(
    profiles: Sequence[RoadProfile], offsets: Sequence[float], speed: float, start: float, dt: float, n_steps: int,
    A: Array, B_road: Array, substeps: int = 1,
) -> Array:  # fmt: skip
    """The exact increments of a linear plant over each integration step on a straight-line road (docs/explanation/method.md for
    deterministic roads): road input `i` is the profile `profiles[i]` (straight between its samples) under a
    wheel `offsets[i]` [m] behind the front axle, which is at `start + u t`.

    Over a step `[t_j, t_j + h]` the input is `r(t_j) + r'(t_j+) s` plus a ramp `dr' (s - beta)_+` from each
    profile sample it passes at `t_j + beta`; the increment is
    `Gamma_0 b r(t_j) + Gamma_1 b r'(t_j+) + sum dr' R(h - beta) b` with `Gamma_0 = int e^{A (h - s)} ds`,
    `Gamma_1 b = R(h) b` and `R` the ramp response (`_ramp_responses`) — no hold, no interpolation error.

    Parameters
    ----------
    profiles : sequence of RoadProfile
        Per road input.
    offsets : sequence of float
        Per road input, how far behind the front axle [m].
    speed : float [m/s]; start : float — front axle at t = 0 [m]; dt : float [s]; n_steps : int
    A : array, shape (n, n); B_road : array, shape (n, n_inputs) — the plant and its road columns
    substeps : int
        Integration steps per control step.

    Returns
    -------
    array, shape (n_steps * substeps, n) — the road's contribution to the state per integration step
    """
    from scipy.linalg import expm

    n = A.shape[0]
    h = dt / substeps
    n_sub = n_steps * substeps
    t = np.arange(n_sub + 1) * h
    inc = np.zeros((n_sub, n))
    for i, (p, off) in enumerate(zip(profiles, offsets, strict=True)):
        b = B_road[:, i]
        M = np.zeros((n + 2, n + 2))
        M[:n, :n], M[:n, n], M[n, n + 1] = A, b, 1.0
        E = expm(M * h)
        g0, g1 = E[:n, n], E[:n, n + 1]  # Gamma_0 b, Gamma_1 b
        x, y = p.distance, p.height
        slope = np.diff(y) / np.diff(x) * speed  # [m/s] in time, per segment
        s = start + speed * t - off
        if s[0] < x[0] - 1e-9 or s[-1] > x[-1] + 1e-9:
            raise ValueError(f"road input {i}: positions {s[0]:g}..{s[-1]:g} m outside the profile {x[0]:g}..{x[-1]:g} m")
        # the segment each step starts on (a sample within 1e-9 of a step from its start counts as passed: rounding
        # of the positions must not pick the segment before it, nor make it a ramp inside the step)
        seg = np.clip(np.searchsorted(x, s[:-1] + 1e-9 * speed * h, side="right") - 1, 0, slope.size - 1)
        inc += np.outer(np.interp(s[:-1], x, y), g0) + np.outer(slope[seg], g1)
        # the profile's inner samples the wheel passes strictly inside a step: a ramp each
        xb = x[1:-1]
        tb = (xb - start + off) / speed
        j = np.floor(tb / h + 1e-9).astype(np.int64)
        inside = (j >= 0) & (j < n_sub) & (tb - j * h > 1e-9 * h)
        if inside.any():
            jb = j[inside]
            dslope = (slope[1:] - slope[:-1])[inside]
            R = _ramp_responses(A, b, (jb + 1) * h - tb[inside])
            np.add.at(inc, jb, R * dslope[:, None])
    return inc
