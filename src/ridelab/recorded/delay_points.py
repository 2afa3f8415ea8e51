"""Where a vehicle at a varying speed stores the road for its rear axle (`ridelab.recorded.varying_speed`): the delay
line by distance.

The front axle's position `s_k` at each sample is known from the speed column (`s_k = sum h u_j`); the rear axle is
`L` behind it. The points stored are the rear axle's positions at its samples, `R_k = s_k - L`: the front crosses
`R_k` within some step (at `tau` after the step's start) and stores the road there and the integral of the heights
since the last point, so the rear's road over its step `k` is exactly the piece the front crossed between `R_k` and
`R_k+1`. Two rules thin the points where they would crowd (the rear's steps there span a point, or none, and see the
road between the points as the Markov road's bridge): at most `MAX_PER_STEP` points in one step of the front (a
deceleration within the wheelbase's delay), and no two closer than `L / MAX_POINTS` (a crawl: the delay line's
length bounded).

Before the log the vehicle drove at its first moving speed for ever (the prior's run-in): points every `j` samples
(`j` the fewest whose distance reaches the closest spacing), the last at the front axle's position at the log's
start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array

__all__ = ["MAX_PER_STEP", "MAX_POINTS", "STOP_MPS", "PointPlan", "point_plan"]

#: Below this speed [m/s] the vehicle stands: the road input is frozen and the profile has no samples.
STOP_MPS = 0.5
#: The most points the front axle stores in one step.
MAX_PER_STEP = 2
#: The most points over the wheelbase (their closest spacing `L / MAX_POINTS`).
MAX_POINTS = 512


@dataclass(frozen=True)
class PointPlan:
    """The points and what each axle does with them, step by step (the run-in period first).

    Parameters
    ----------
    speeds : array, shape (n_all,)
        Each step's speed [m/s] (the run-in's, then the log's).
    m : int
        The run-in's steps (one period of its points).
    front : array, shape (n_all + 1,)
        The front axle's position at each sample [m] (the log's first at 0).
    points : array, shape (n_points,)
        The points' positions [m], increasing.
    stored : array of int, shape (n_all,)
        The points stored before each step starts.
    push : array of int, shape (n_all,)
        The points the front stores within each step (0 .. `MAX_PER_STEP`).
    tau : array, shape (n_all, MAX_PER_STEP)
        When within the step it stores them [s] (increasing; `h` beyond `push`).
    cross : array of bool, shape (n_all,)
        Whether the rear axle passes a point within the step.
    t1 : array, shape (n_all,)
        When it passes it [s] (0 where none).
    ell : array, shape (n_all,)
        The distance from the rear axle at the step's end to the next point ahead of it [m].
    jb : array of int, shape (n_all,)
        The logical ring entry (1 the newest, before the step) of that next point.
    jc : array of int, shape (n_all,)
        The logical ring entry of the point passed (`jb` where none).
    N : int
        The ring's length (entries kept).
    spacing : float
        The closest spacing of points [m].
    """

    speeds: Array
    m: int
    front: Array
    points: Array
    stored: Array
    push: Array
    tau: Array
    cross: Array
    t1: Array
    ell: Array
    jb: Array
    jc: Array
    N: int
    spacing: float


def point_plan(u: Array, h: float, L: float) -> PointPlan:
    """The points and both axles' steps (module docstring).

    Parameters
    ----------
    u : array, shape (n_steps,)
        Each step's speed [m/s] (0 where the vehicle stands).
    h : float
        The sample period [s].
    L : float
        The wheelbase [m] (0: no rear axle, no points).

    Returns
    -------
    PointPlan
        The plan, after a run-in at the first moving speed.

    Raises
    ------
    ScenarioError
        A log in which the vehicle never moves, or a wheelbase shorter than two steps' travel.
    """
    moving = u[u > 0]
    if moving.size == 0:
        raise ScenarioError("log.speed", "0 km/h throughout", f"a log in which the vehicle moves (at {STOP_MPS:g} m/s "
                            "or more)")  # fmt: skip
    u_p = float(moving[0])
    if L <= 0:
        n_all = u.size + 1
        z, zi = np.zeros(n_all), np.zeros(n_all, dtype=np.int64)
        front = np.concatenate([[-u_p * h, 0.0], np.cumsum(u * h)])
        return PointPlan(np.concatenate([[u_p], u]), 1, front, np.zeros(0), zi, zi, np.full((n_all, MAX_PER_STEP), h),
                         z.astype(bool), z, z, zi, zi, 0, 0.0)  # fmt: skip
    if 2 * float(u.max()) * h > L:
        raise ScenarioError("log.speed", f"{3.6 * float(u.max()):g} km/h", f"a wheelbase ({L:g} m) longer than two "
                            f"samples' travel ({2 * float(u.max()) * h:g} m at the log's top speed)")  # fmt: skip
    gap = L / MAX_POINTS
    j = max(1, math.ceil(gap / (u_p * h) - 1e-9))
    m, M = j, j * u_p * h
    speeds = np.concatenate([np.full(m, u_p), u])
    n_all = speeds.size
    s = np.empty(n_all + 1)
    s[: m + 1] = (np.arange(m + 1) - m) * u_p * h
    s[m + 1 :] = np.cumsum(u * h)
    tol = 1e-9 * max(gap, float(speeds.max()) * h)
    # the run-in's points (stored before the log; the last at 0, at the run-in's end), then the rear's positions
    n_pre = math.ceil((L + 2 * M) / M) + 2
    pos, step, when = [-i * M for i in range(n_pre, 0, -1)] + [0.0], [-1] * n_pre + [m - 1], [h] * n_pre + [h]
    last, count, prev = 0.0, 0, -1
    rear = s[m:] - L
    for k, R in enumerate(rear):
        final = k == rear.size - 1 and R > last + tol  # (the rear's last position: always a point)
        if not final and (R - last < gap * (1 - 1e-9) or R <= last + tol):
            continue
        i = int(np.searchsorted(s, R - tol, side="left")) - 1  # (the step whose end reaches R: not a standing one)
        count = count + 1 if i == prev else 1
        if count > MAX_PER_STEP:
            if not final:
                continue
            pos.pop()  # (the final point instead of the step's last)
            step.pop()
            when.pop()
            count -= 1
        prev = i
        pos.append(float(R))
        step.append(i)
        when.append(min(max((R - s[i]) / speeds[i], 0.0), h))
        last = float(R)
    p, a = np.asarray(pos), np.asarray(step)
    stored = np.searchsorted(a, np.arange(n_all), side="left")  # (points stored in earlier steps)
    push = np.bincount(a[a >= 0], minlength=n_all)[:n_all].astype(np.int64)
    tau = np.full((n_all, MAX_PER_STEP), h)
    for q in range(MAX_PER_STEP):  # (the q-th point of each step that stores more than q: the points are in order)
        has = push > q
        tau[has, q] = np.asarray(when)[stored[has] + q]
    # the rear: a point is ahead of it (b) until a step starts within `tol` of it or beyond it; the step that passes
    # it (c, within `(r0 - tol, r1 - tol)`: each point passed by one step) restarts the rear's interval there, at once
    # (`t1 = 0`) where the rear stood on it at the step's start
    r0, r1 = s[:-1] - L, s[1:] - L
    b = np.searchsorted(p, r1 - tol, side="left")
    c = b - 1
    cross = (c >= 0) & (p[np.maximum(c, 0)] > r0 - tol)
    ell = np.maximum(p[b] - r1, 0.0)
    t1 = np.where(cross, (p[np.maximum(c, 0)] - r0) / np.where(speeds > 0, speeds, 1.0), 0.0)
    jb = stored - b
    jc = np.where(cross, stored - c, jb)
    N = int(max(jb.max(), jc.max(), MAX_PER_STEP))
    return PointPlan(speeds, m, s, p, stored, push, tau, cross, np.clip(t1, 0.0, h), ell, jb, jc, N, gap)
