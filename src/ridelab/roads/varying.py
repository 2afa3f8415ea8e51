"""The continuous road under the wheels at a varying speed, sampled without error (docs/explanation/method.md#truth-plant;
`[road] speed_profile`).

The road is a process in distance. The front axle is at `s(t) = int v dt` (the speed profile's straight lines between
its points, integrated exactly), the rear at `s(t) - L`. The integration steps' front and rear positions, merged and
sorted, cut the road into pieces each crossed by the front within one step and by the rear within one step, each at
its step's speed (`u = ds / h`: each step's road law taken over the distance the step covers). Over a piece of length
`l`, with the road's state `z` in distance (`dz/dsigma = A_s z + b_s w`), the vector `[y_f, y_r, z(l)]` of the path
integrals through the plant's front and rear road columns, each to the piece's end in its axle's time,

```text
d/dsigma [y_f; y_r; z] = [[A / u_f, 0, b_f c' / u_f], [0, A / u_r, b_r c' / u_r], [0, 0, A_s]] [y_f; y_r; z] + [0; 0; b_s] w
```

is Gaussian given the piece's start state (one exponential, Van Loan); the pieces are drawn in distance order, and a
step's increment is its pieces' path integrals carried to the step's end, `Y <- e^{A l / u} Y + y` piece by piece. At a
constant speed the pieces are `ridelab.roads.continuous`'s parts `A_j`, `B_j` and their laws the same (tested). Where the
vehicle stands, a step covers no road: the road under the axles is held (its increment `int_0^h e^{A t} dt B q`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array
from ridelab.roads.inputs import RoadDrive, WheelInputs
from ridelab.roads.spec import TrackSource

__all__ = [
    "SpeedProfile",
    "varying_wheel_inputs",
]

#: Boundaries closer than this [m] are one (a whole delay at a constant speed puts the rear's exactly on the front's).
MERGE_M = 1e-9
#: Pieces whose laws are computed at a time (memory: each piece's exponential is `(2 (2 n + m))^2`).
CHUNK = 2048


@dataclass(frozen=True)
class SpeedProfile:
    """A speed over time: straight lines between points, the last speed held after the last point.

    Parameters
    ----------
    t : array, shape (n_points,)
        Times from 0, increasing [s].
    kmh : array, shape (n_points,)
        Speeds at those times, >= 0 [km/h].
    """

    t: Array
    kmh: Array

    def speed(self, t: Array) -> Array:
        """The speed at times `t` [m/s], shape as `t`."""
        return np.interp(t, self.t, self.kmh) / 3.6

    def distance(self, t: Array) -> Array:
        """`s(t) = int_0^t v dt` [m] at times `t` (exact for the straight lines), shape as `t`."""
        tp, vp = np.asarray(self.t, dtype=float), np.asarray(self.kmh, dtype=float) / 3.6
        cum = np.concatenate([[0.0], np.cumsum(np.diff(tp) * 0.5 * (vp[1:] + vp[:-1]))])
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(tp, t, side="right") - 1, 0, tp.size - 1)
        nxt = np.minimum(i + 1, tp.size - 1)
        last = i == tp.size - 1
        slope = np.where(last, 0.0, (vp[nxt] - vp[i]) / np.where(last, 1.0, tp[nxt] - tp[i]))
        tau = t - tp[i]
        return np.asarray(cum[i] + vp[i] * tau + 0.5 * slope * tau**2)


def in_distance(source: TrackSource, speed: float) -> TrackSource:
    """The road process `source` (in time at `speed` [m/s]) in distance: `A / u`, `b / sqrt(u)`."""
    return TrackSource(A=source.A / speed, b=source.b / np.sqrt(speed), c=source.c, w=source.w)


@dataclass(frozen=True)
class PiecePlan:
    """The pieces of road a run's axles cross (module docstring).

    Parameters
    ----------
    bounds : array, shape (n_pieces + 1,)
        The pieces' ends in distance [m], increasing.
    front_step : array of int, shape (n_pieces,)
        The integration step in which the front crosses each piece (-1: it does not).
    rear_step : array of int, shape (n_pieces,)
        The same for the rear.
    u_front : array, shape (n_pieces,)
        The front's speed over the piece [m/s] (1 where it does not cross it).
    u_rear : array, shape (n_pieces,)
        The rear's.
    front_at : array of int, shape (n_steps + 1,)
        The bound the front is at at each grid time.
    rear_at : array of int, shape (n_steps + 1,)
        The rear's.
    h : float
        The integration step [s].
    """

    bounds: Array
    front_step: Array
    rear_step: Array
    u_front: Array
    u_rear: Array
    front_at: Array
    rear_at: Array
    h: float


def piece_plan(s: Array, wheelbase: float, h: float) -> PiecePlan:
    """The pieces of road between the front's positions `s` (n_steps + 1,) [m] on the grid `h` [s] and the rear's,
    `s - wheelbase`."""
    s = np.asarray(s, dtype=float)
    r = s - wheelbase
    allb = np.sort(np.concatenate([s, r]))
    keep = np.concatenate([[True], np.diff(allb) > MERGE_M])
    bounds = allb[keep]
    at = lambda x: np.clip(np.searchsorted(bounds, x - MERGE_M, side="left"), 0, bounds.size - 1)  # noqa: E731
    front_at, rear_at = at(s), at(r)
    lo = bounds[:-1]
    n_pieces = lo.size
    front_step = np.full(n_pieces, -1, dtype=np.int64)
    rear_step = np.full(n_pieces, -1, dtype=np.int64)
    for at_k, step in ((front_at, front_step), (rear_at, rear_step)):  # (the pieces between its bounds at k, k + 1)
        step[at_k[0] : at_k[-1]] = np.repeat(np.arange(at_k.size - 1), np.diff(at_k))
    ds = np.diff(s)
    u_front = np.where(front_step >= 0, ds[np.maximum(front_step, 0)] / h, 1.0)
    u_rear = np.where(rear_step >= 0, ds[np.maximum(rear_step, 0)] / h, 1.0)
    return PiecePlan(bounds=bounds, front_step=front_step, rear_step=rear_step, u_front=u_front, u_rear=u_rear,
                     front_at=front_at, rear_at=rear_at, h=float(h))  # fmt: skip


def piece_laws(plan: PiecePlan, source: TrackSource, A: Array, B_road: Array, lo: int,
               hi: int) -> tuple[Array, Array, Array]:  # fmt: skip
    """The laws of pieces `lo:hi`: the mean's `gamma` (p, N, m) of the start state, the covariance (p, N, N) and the
    transition `Phi` (p, N, N) over each piece (its blocks `e^{A l / u}`), `N = 2 n + m`; one exponential each."""
    from scipy.linalg import expm

    n, m = A.shape[0], source.m
    N = 2 * n + m
    key = np.column_stack([np.diff(plan.bounds)[lo:hi], plan.u_front[lo:hi], plan.u_rear[lo:hi]])
    uniq, back = np.unique(key, axis=0, return_inverse=True)  # (a held speed repeats its pieces: one exponential)
    ell, uf, ur = uniq[:, 0], uniq[:, 1], uniq[:, 2]
    p = ell.size
    M = np.zeros((p, N, N))
    M[:, :n, :n] = A[None] / uf[:, None, None]
    M[:, :n, 2 * n :] = np.outer(B_road[:, 0], source.c)[None] / uf[:, None, None]
    M[:, n : 2 * n, n : 2 * n] = A[None] / ur[:, None, None]
    M[:, n : 2 * n, 2 * n :] = np.outer(B_road[:, 1], source.c)[None] / ur[:, None, None]
    M[:, 2 * n :, 2 * n :] = source.A
    Qc = np.zeros((N, N))
    Qc[2 * n :, 2 * n :] = source.noise
    big = np.zeros((p, 2 * N, 2 * N))  # Van Loan: expm([[-M, Qc], [0, M']] l) = [[., F12], [0, F22]]
    big[:, :N, :N] = -M
    big[:, :N, N:] = Qc
    big[:, N:, N:] = np.swapaxes(M, 1, 2)
    E = expm(big * ell[:, None, None])
    Phi = np.swapaxes(E[:, N:, N:], 1, 2)
    cov = Phi @ E[:, :N, N:]
    back = back.ravel()
    return (np.ascontiguousarray(Phi[:, :, 2 * n :][back]), (0.5 * (cov + np.swapaxes(cov, 1, 2)))[back],
            np.ascontiguousarray(Phi[back]))  # fmt: skip


def piece_drive(plan: PiecePlan, dist: TrackSource, A: Array, B_road: Array, z0: Array,
                rng: np.random.Generator) -> tuple[Array, Array]:  # fmt: skip
    """The road's pieces drawn in distance order from the state `z0` at the first bound, and each integration step's
    increment (module docstring).

    Parameters
    ----------
    plan : PiecePlan
        The pieces.
    dist : TrackSource
        The road process in distance.
    A : array, shape (n, n)
        The plant's state matrix [1/s].
    B_road : array, shape (n, 2)
        Its front and rear road columns.
    z0 : array, shape (m,)
        The road's state at the first bound.
    rng : numpy.random.Generator
        The pieces' normals.

    Returns
    -------
    increments : array, shape (n_steps, n)
        Per integration step, the road's exact contribution to the plant's state [state units].
    states : array, shape (n_pieces + 1, m)
        The road's state at every bound.
    """
    from ridelab.compiled import run_compiled
    from ridelab.roads.kernels import piece_steps

    n, m = A.shape[0], dist.m
    n_pieces = plan.bounds.size - 1
    states = np.empty((n_pieces + 1, m))
    states[0] = np.asarray(z0, dtype=float)
    inc = np.zeros((plan.front_at.size - 1, n))
    acc = np.zeros((2, n))
    last = np.full(2, -1, dtype=np.int64)
    c = np.ascontiguousarray
    for lo in range(0, n_pieces, CHUNK):
        hi = min(lo + CHUNK, n_pieces)
        gamma, cov, Phi = piece_laws(plan, dist, A, B_road, lo, hi)
        wv, Vv = np.linalg.eigh(cov)
        S = Vv * np.sqrt(np.maximum(wv, 0.0))[:, None, :]
        xi = rng.standard_normal((hi - lo, 2 * n + m))
        run_compiled(piece_steps, [c(gamma), c(S), c(Phi), xi, c(states[lo]), c(plan.front_step[lo:hi]),
                                   c(plan.rear_step[lo:hi]), inc, states[lo + 1 : hi + 1], acc, last])  # fmt: skip
    for a in range(2):
        if last[a] >= 0:
            inc[last[a]] += acc[a]
    standing = np.flatnonzero(plan.front_at[1:] == plan.front_at[:-1])
    if standing.size:  # (a step that covers no road: the road under the axles held, `int_0^h e^{A t} dt B q`)
        from scipy.linalg import expm

        aug = np.zeros((2 * n, 2 * n))
        aug[:n, :n], aug[:n, n:] = A, np.eye(n)
        gam = expm(aug * plan.h)[:n, n:]
        q = states @ dist.c
        for k in standing:
            inc[k] += gam @ (B_road[:, 0] * q[plan.front_at[k]] + B_road[:, 1] * q[plan.rear_at[k]])
    return inc, states


def varying_wheel_inputs(
    source: TrackSource,
    design_speed: float,
    profile: SpeedProfile,
    wheelbase: float,
    dt: float,
    n_steps: int,
    A: Array,
    B_road: Array,
    rng: np.random.Generator,
    substeps: int = 1,
) -> WheelInputs:
    """Exact wheel inputs of one road process at the speed `profile` (module docstring).

    Parameters
    ----------
    source : TrackSource
        The road process in time at `design_speed` (`ou_source`, or a coherent track's part).
    design_speed : float
        The speed `source` is written for [m/s].
    profile : SpeedProfile
        The vehicle's speed over time.
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Control step [s].
    n_steps : int
        Control steps.
    A : array, shape (n, n)
        The truth plant's state matrix [1/s].
    B_road : array, shape (n, 2)
        Its front and rear road columns.
    rng : numpy.random.Generator
        The road's random stream.
    substeps : int
        Integration steps per control step.

    Returns
    -------
    WheelInputs
        The road under the axles at the control steps, and the `RoadDrive` on the integration grid.
    """
    dist = in_distance(source, design_speed)
    h = dt / substeps
    K = n_steps * substeps
    plan = piece_plan(profile.distance(h * np.arange(K + 1)), wheelbase, h)
    w0, V0 = np.linalg.eigh(dist.stationary_covariance())
    z0 = V0 @ (np.sqrt(np.maximum(w0, 0.0)) * rng.standard_normal(dist.m))
    inc, states = piece_drive(plan, dist, A, B_road, z0, rng)
    q = states @ dist.c
    front, rear = q[plan.front_at], q[plan.rear_at]
    drive = RoadDrive(h=h, increments=inc, front=front, rear=rear)
    k = np.arange(n_steps) * substeps
    return WheelInputs(t=np.arange(n_steps) * dt, front=front[k], rear=rear[k], delay=wheelbase / design_speed,
                       drive=drive)  # fmt: skip


def speed_profile_of(points: Sequence[Sequence[float]]) -> SpeedProfile:
    """`[road] speed_profile`'s points `[[t, kmh], ...]` as a `SpeedProfile`."""
    a = np.asarray(points, dtype=float)
    return SpeedProfile(t=a[:, 0].copy(), kmh=a[:, 1].copy())
