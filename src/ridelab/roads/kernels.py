"""The road's compiled recursions (numba): the continuous road's pieces and their assembly into wheel drives, and
first-order recursions.

The continuous road (docs/explanation/method.md#truth-plant) is drawn interval by interval of its
sampling grid: per front step `j` the two parts `A_j` (up to the rear's
sample point) and `B_j` (the rest), each a joint Gaussian vector
`w = [y_f, y_r, s_end]` of the path integrals through the plant's front and
rear road columns and the road state at its end (`ridelab.roads.continuous.PathIntegralLaw`).
`road_pieces` draws these vectors, `road_assemble` turns a sequence
of them into the road under each axle and the exact increments the plant
receives (the rear ones `tau` later). Between the two, a finer grid can be
filled in conditionally on the pieces (`ridelab.roads.continuous.refine_pieces`), so
that every integration step of a plant sees the same road at the control steps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)


@njit(cache=True)
def road_pieces(
    Za: Array, Zb: Array, Sa: Array, Sb: Array, Ga: Array, Gb: Array, s0: Array
) -> Array:  # pragma: no cover - compiled
    """The pieces of the continuous road from their unit normals.

    Per run `r` and front step `j` (`J` of them), with the road state `s[j]` at the step's start:
    `w_a = Ga s[j] + Sa Za[r, j]` (part `A_j`; its last `m` entries the state at the split `s_mid`),
    `w_b = Gb s_mid + Sb Zb[r, j]` (part `B_j`; its last `m` entries `s[j + 1]`).

    Parameters
    ----------
    Za, Zb : (R, J, ra), (R, J, rb)
        Unit normals.
    Sa, Sb : (2 n + m, ra), (2 n + m, rb)
        The parts' law factors.
    Ga, Gb : (2 n + m, m)
        The parts' conditional means per unit start state.
    s0 : (R, m)
        Start states.

    Returns
    -------
    W : (R, 2 J, 2 n + m)
        `W[r, 2 j] = w_a`, `W[r, 2 j + 1] = w_b`.
    """
    R, J, ra = Za.shape
    rb = Zb.shape[2]
    nw, m = Ga.shape
    W = np.empty((R, 2 * J, nw))
    st = np.empty(m)
    for r in range(R):
        for i in range(m):
            st[i] = s0[r, i]
        for j in range(J):
            _piece(W, r, 2 * j, Ga, Sa, Za[r, j], st, ra)
            _piece(W, r, 2 * j + 1, Gb, Sb, Zb[r, j], st, rb)
    return W


@njit(cache=True)
def _piece(W: Array, r: int, o: int, G: Array, S: Array, z: Array, st: Array, rk: int) -> None:  # pragma: no cover
    """`W[r, o] = G st + S z`; then `st` = its last `m` entries (the state at the piece's end)."""
    nw, m = G.shape
    for i in range(nw):
        acc = 0.0
        for k in range(rk):
            acc += S[i, k] * z[k]
        for k in range(m):
            acc += G[i, k] * st[k]
        W[r, o, i] = acc
    for i in range(m):
        st[i] = W[r, o, nw - m + i]


@njit(fastmath={"reassoc", "contract"}, error_model="numpy", cache=True)
def road_assemble(W: Array, s0: Array, c: Array, Ea: Array, Eb: Array, d_steps: int) -> tuple[Array, Array, Array]:
    """The road under the axles and the plant's exact increments from the road's pieces (`road_pieces`).

    With `J = N + d + 1` front steps `j` (`d` whole steps of the rear delay), pieces `ya[j] = W[:, 2 j]` and
    `yb[j] = W[:, 2 j + 1]` (`[y_f, y_r, s_end]`), the road height `q = c . s`: the front axle is at the start
    of `A_j` (step `i = j - d - 1`), the rear at its end; the front wheel's increment over step `i` is
    `Eb ya_f[i + d + 1] + yb_f[i + d + 1]`, the rear's `Ea yb_r[i] + ya_r[i + 1]` (`Ea`, `Eb` the state
    transitions `e^{A ell}` over the two parts).

    Parameters
    ----------
    W : (R, 2 J, 2 n + m); s0 : (R, m) — the state at the start of `A_0`; c : (m,) — the height's row
    Ea, Eb : (n, n); d_steps : int

    Returns
    -------
    front, rear : (R, N + 1)
        Road under the axles on the grid [m]; inc : (R, N, n) — increments [state units].
    """
    R = W.shape[0]
    J = W.shape[1] // 2
    n = Ea.shape[0]
    m = c.size
    nq = 2 * n
    off = d_steps + 1
    N = J - off
    front = np.empty((R, N + 1))
    rear = np.empty((R, N + 1))
    inc = np.zeros((R, N, n))
    for r in range(R):
        for j in range(J):
            q = 0.0
            qm = 0.0
            for i in range(m):
                start = s0[r, i] if j == 0 else W[r, 2 * j - 1, nq + i]
                q += c[i] * start
                qm += c[i] * W[r, 2 * j, nq + i]
            if j <= N:
                rear[r, j] = qm
            if j >= off:
                ii = j - off
                front[r, ii] = q
                for i in range(n):  # front: Eb ya_f + yb_f
                    acc = W[r, 2 * j + 1, i]
                    for k in range(n):
                        acc += Eb[i, k] * W[r, 2 * j, k]
                    inc[r, ii, i] += acc
        q = 0.0
        for i in range(m):
            q += c[i] * W[r, 2 * J - 1, nq + i]
        front[r, N] = q
        for ii in range(N):  # rear: Ea yb_r[i] + ya_r[i + 1]
            for i in range(n):
                acc = W[r, 2 * (ii + 1), n + i]
                for k in range(n):
                    acc += Ea[i, k] * W[r, 2 * ii + 1, n + k]
                inc[r, ii, i] += acc
    return front, rear, inc


@njit(cache=True)
def ar1(a: Array, x0: Array, drive: Array) -> Array:  # pragma: no cover - compiled
    """`x[:, 0] = x0`, `x[:, j + 1] = a[j] x[:, j] + drive[:, j]`: first-order recursions, shape (R, J + 1).

    Parameters
    ----------
    a : (J,) coefficients; x0 : (R,) initial values; drive : (R, J)
    """
    R, J = drive.shape
    x = np.empty((R, J + 1))
    for r in range(R):
        v = x0[r]
        x[r, 0] = v
        for j in range(J):
            v = a[j] * v + drive[r, j]
            x[r, j + 1] = v
    return x


@njit(cache=True)
def modal_steps(lam: Array, w0: Array, drive: Array) -> Array:  # pragma: no cover - compiled
    """`w[0] = lam[0] w0 + drive[0]`, `w[j] = lam[j] w[j - 1] + drive[j]`: decoupled complex first-order recursions
    with a coefficient per step (a linear system in its modes over steps of any length), shape (J, M).

    Parameters
    ----------
    lam : (J, M) complex each step's mode multipliers; w0 : (M,) complex the modes before the first step;
    drive : (J, M) complex each step's input to each mode
    """
    J, M = drive.shape
    w = np.empty((J, M), dtype=np.complex128)
    v = w0.copy()
    for j in range(J):
        for i in range(M):
            v[i] = lam[j, i] * v[i] + drive[j, i]
            w[j, i] = v[i]
    return w


@njit(cache=True)
def piece_steps(gamma: Array, S: Array, Phi: Array, xi: Array, z0: Array, front_step: Array, rear_step: Array,
                inc: Array, states: Array, acc: Array, last: Array) -> None:  # pragma: no cover - compiled
    """A chunk of the varying-speed road's pieces (`ridelab.roads.varying.piece_drive`), drawn in order and added to
    each integration step's increment.

    Piece `e`: `w = gamma[e] z + S[e] xi[e]` (`[y_f, y_r, z_end]`), `z <- z_end`; the front's step `front_step[e]`
    (-1: none) accumulates `acc[0] <- Phi[e, :n, :n] acc[0] + y_f` and the rear's `acc[1] <- Phi[e, n:2n, n:2n] acc[1]
    + y_r`, flushed into `inc[step]` when the step changes (`last` holds the steps being accumulated).

    Parameters
    ----------
    gamma : (p, N, m); S : (p, N, N); Phi : (p, N, N); xi : (p, N); z0 : (m,) — the state before the chunk
    front_step, rear_step : (p,) int; inc : (K, n) — increments (updated); states : (p, m) — each piece's end state
    (written); acc : (2, n), last : (2,) int — the open accumulators (updated)
    """
    p, N, m = gamma.shape
    n = acc.shape[1]
    z = z0.copy()
    w = np.empty(N)
    tmp = np.empty(n)
    for e in range(p):
        for i in range(N):
            v = 0.0
            for j in range(m):
                v += gamma[e, i, j] * z[j]
            for j in range(N):
                v += S[e, i, j] * xi[e, j]
            w[i] = v
        for j in range(m):
            z[j] = w[2 * n + j]
            states[e, j] = z[j]
        for a in range(2):
            k = front_step[e] if a == 0 else rear_step[e]
            if k < 0:
                continue
            if k != last[a]:
                if last[a] >= 0:
                    for i in range(n):
                        inc[last[a], i] += acc[a, i]
                for i in range(n):
                    acc[a, i] = 0.0
                last[a] = k
            o = a * n
            for i in range(n):
                v = w[o + i]
                for j in range(n):
                    v += Phi[e, o + i, o + j] * acc[a, j]
                tmp[i] = v
            for i in range(n):
                acc[a, i] = tmp[i]
