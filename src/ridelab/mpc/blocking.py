"""Move blocking: a long horizon's moves as a few free knots, linear between them (`knots`, `interpolation`,
`shift_map`).

Of the `N` moves `u_0 .. u_{N-1}` of a horizon (one per control step `dt`) only `n_b` are free, the *knots* at the
steps `tau_0 = 0 < tau_1 < ... < tau_{n_b-1} = N - 1`; in between, each force is the straight line between the two
knots around it (a first-order hold over the knots' grid):

```text
u_j = (1 - s) z_b + s z_{b+1},   s = (j - tau_b) / (tau_{b+1} - tau_b),   tau_b <= j <= tau_{b+1}
```

so `U = (T kron I_m) z` with `T` (N, n_b) the interpolation (`interpolation`). The first move is the knot `z_0`, at
the control rate; with `n_b = N` nothing is blocked (`T = I`) and the problem is the unblocked one exactly. The knots
are spaced geometrically (`tau_b + 1 ~ N^(b / (n_b - 1))`, at least one step apart): dense where the plan is applied
next, sparse where it is only foresight. A line between knots changes by the same amount every step, so a force rate
limit `|u_j - u_{j-1}| <= r dt` holds at every step exactly when it holds between neighbouring knots,
`|z_b - z_{b-1}| <= r dt (tau_b - tau_{b-1})`, and a force limit holds at every step when it holds at the knots.

Reference: R. Cagienard, P. Grieder, E. C. Kerrigan, M. Morari, *Move blocking strategies in receding horizon
control*, J. Process Control 17 (2007) 563-570 (blocked moves; here linear rather than held between the knots).
"""

from __future__ import annotations

import numpy as np

from ridelab.models.statespace import Array

__all__ = ["knots", "interpolation", "shift_map"]


def knots(horizon: int, moves: int) -> tuple[int, ...]:
    """The steps of the free moves: `moves` knots over a horizon of `horizon` steps, geometric, one step apart at least.

    Parameters
    ----------
    horizon : int
        `N` [steps], >= 1.
    moves : int
        `n_b`, the free moves, 1 <= moves; `moves >= horizon` is every step (nothing blocked).

    Returns
    -------
    tuple of int
        `tau_0 = 0 < ... < tau_{n_b-1} = N - 1` (one knot, `(0,)`, when `n_b = 1`) [steps].

    Raises
    ------
    ValueError
        If `horizon < 1` or `moves < 1`.

    Examples
    --------
    >>> knots(5, 9)
    (0, 1, 2, 3, 4)
    >>> knots(300, 8)
    (0, 1, 4, 11, 25, 58, 132, 299)
    """
    if horizon < 1 or moves < 1:
        raise ValueError(f"horizon and moves must be >= 1, got {horizon} and {moves}")
    if moves >= horizon:
        return tuple(range(horizon))
    if moves == 1:
        return (0,)
    tau = [round(float(horizon) ** (b / (moves - 1))) - 1 for b in range(moves)]
    for b in range(1, moves):  # one step apart at least, forward then back from the last (N - 1)
        tau[b] = max(tau[b], tau[b - 1] + 1)
    tau[-1] = horizon - 1
    for b in range(moves - 2, -1, -1):
        tau[b] = min(tau[b], tau[b + 1] - 1)
    return tuple(tau)


def interpolation(tau: tuple[int, ...], horizon: int) -> Array:
    """`T` (N, n_b): the moves `u_j = sum_b T[j, b] z_b`, linear between the knots `tau`, the last knot held after it.

    Parameters
    ----------
    tau : tuple of int
        The knots' steps (`knots`), increasing from 0, each < `horizon`.
    horizon : int
        `N` [steps].

    Returns
    -------
    ndarray, shape (N, n_b)
        Rows summing to 1; `T[tau_b, b] = 1`.
    """
    T = np.zeros((horizon, len(tau)))
    for b in range(len(tau)):
        T[tau[b], b] = 1.0
        if b + 1 < len(tau):
            gap = tau[b + 1] - tau[b]
            for j in range(tau[b] + 1, tau[b + 1]):
                s = (j - tau[b]) / gap
                T[j, b], T[j, b + 1] = 1.0 - s, s
    T[tau[-1] + 1 :, -1] = 1.0
    return T


def shift_map(tau: tuple[int, ...]) -> tuple[Array, Array]:
    """The warm start of the next sample: each knot's value on the previous sample's plan one step later.

    The knot `b` of the next sample is the step `tau_b + 1` of the previous plan: `(1 - w_b) z'_{i_b} + w_b z'_{i_b+1}`
    with `tau_{i_b} <= tau_b + 1 < tau_{i_b+1}` (the last knot held beyond itself: `i_b = n_b - 1`, `w_b = 0`). Where
    `w_b = 0` the knot falls on a previous one (its working set and soft rows shift with it); unblocked, `i_b = b + 1`
    and the last is repeated.

    Parameters
    ----------
    tau : tuple of int
        The knots' steps.

    Returns
    -------
    index : ndarray of int64, shape (n_b,)
        `i_b`.
    weight : ndarray, shape (n_b,)
        `w_b`, in [0, 1).
    """
    nb = len(tau)
    index = np.zeros(nb, dtype=np.int64)
    weight = np.zeros(nb)
    for b in range(nb):
        t = tau[b] + 1
        i = int(np.searchsorted(tau, t, side="right")) - 1
        if i >= nb - 1:
            index[b], weight[b] = nb - 1, 0.0
        else:
            index[b], weight[b] = i, (t - tau[i]) / (tau[i + 1] - tau[i])
    return index, weight
