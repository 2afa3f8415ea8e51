"""The time-varying Kalman filter's gain schedule (numba): the Riccati recursion from the prior until the gain is
steady (`ridelab.control.kalman.gain_schedule` calls it).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ridelab.models.statespace import Array
from ridelab.simulation.kernels.ops import _copy

__all__: list[str] = []  # internal: no public names (see the API reference)



@njit(cache=True)
def _mm(A: Array, B: Array, out: Array, transpose_b: bool) -> None:  # pragma: no cover - compiled
    """`out = A B` (or `A B'`) in loops (numba's BLAS-backed products cost seconds of compile each)."""
    n, k = A.shape
    m = B.shape[0] if transpose_b else B.shape[1]
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for q in range(k):
                acc += A[i, q] * (B[j, q] if transpose_b else B[q, j])
            out[i, j] = acc


@njit(cache=True)
def _chol_solve(S: Array, B: Array, X: Array, C: Array) -> None:  # pragma: no cover - compiled
    """`X = S^-1 B` for a symmetric positive definite `S` (m, m), `B` (m, n): Cholesky `S = C C'` (into
    `C`), then the two triangular solves, column by column.
    """
    m = S.shape[0]
    for i in range(m):
        for j in range(i + 1):
            acc = S[i, j]
            for q in range(j):
                acc -= C[i, q] * C[j, q]
            C[i, j] = np.sqrt(acc) if i == j else acc / C[j, j]
        for j in range(i + 1, m):
            C[i, j] = 0.0
    for c in range(B.shape[1]):
        for i in range(m):  # C z = b
            acc = B[i, c]
            for q in range(i):
                acc -= C[i, q] * X[q, c]
            X[i, c] = acc / C[i, i]
        for i in range(m - 1, -1, -1):  # C' x = z
            acc = X[i, c]
            for q in range(i + 1, m):
                acc -= C[q, i] * X[q, c]
            X[i, c] = acc / C[i, i]


@njit(cache=True)
def gain_schedule(
    Ad: Array, Cy: Array, Qd: Array, Rv: Array, P0: Array, n_steps: int, L_ss: Array, tol: float
) -> tuple[Array, Array, Array]:
    """The time-varying filter from the prior `P0`: gains `L[k]` (n, nx, ny), priors `P(k|k-1)` (n + 1, nx, nx)
    and `P(k|k)` (n, nx, nx) (Joseph form): the recursion `plant_loop` runs off the steady state. It stops
    after the first gain within `tol` of `L_ss` (`max |L_k - L_ss| <= tol`; `tol < 0`: never), so `n` is
    at most `n_steps`.

    `S = Cy P Cy' + Rv`, `L = P Cy' S^-1` (Cholesky), `P(k|k) = (I - L Cy) P (I - L Cy)' + L Rv L'`,
    `P(k+1|k) = Ad P(k|k) Ad' + Qd`, both symmetrised; written in loops (compiles in a fraction of the time).
    """  # pragma: no cover - compiled
    nx = Ad.shape[0]
    ny = Cy.shape[0]
    L = np.empty((n_steps, nx, ny))
    Pp_seq = np.empty((n_steps + 1, nx, nx))
    Pf_seq = np.empty((n_steps, nx, nx))
    Pp = P0.copy()
    CP = np.empty((ny, nx))
    S = np.empty((ny, ny))
    X = np.empty((ny, nx))
    Ch = np.empty((ny, ny))
    IKC = np.empty((nx, nx))
    T = np.empty((nx, nx))
    Pf = np.empty((nx, nx))
    LR = np.empty((nx, ny))
    for k in range(n_steps):
        _copy(Pp_seq[k], Pp)  # (a slice assignment would compile numba's broadcasting setitem)
        _mm(Cy, Pp, CP, False)  # Cy P
        _mm(CP, Cy, S, True)  # Cy P Cy'
        for i in range(ny):
            for j in range(ny):
                S[i, j] += Rv[i, j]
        _chol_solve(S, CP, X, Ch)  # X = S^-1 Cy P = L'
        dev = 0.0
        for i in range(nx):
            for j in range(ny):
                L[k, i, j] = X[j, i]
                dev = max(dev, abs(X[j, i] - L_ss[i, j]))
        Lk = L[k]
        for i in range(nx):  # I - L Cy
            for j in range(nx):
                acc = 1.0 if i == j else 0.0
                for q in range(ny):
                    acc -= Lk[i, q] * Cy[q, j]
                IKC[i, j] = acc
        _mm(IKC, Pp, T, False)
        _mm(T, IKC, Pf, True)
        _mm(Lk, Rv, LR, False)
        for i in range(nx):
            for j in range(nx):
                acc = 0.0
                for q in range(ny):
                    acc += LR[i, q] * Lk[j, q]
                Pf[i, j] += acc
        for i in range(nx):
            for j in range(i + 1):
                v = 0.5 * (Pf[i, j] + Pf[j, i])
                Pf[i, j] = v
                Pf[j, i] = v
        _copy(Pf_seq[k], Pf)
        _mm(Ad, Pf, T, False)
        _mm(T, Ad, Pp, True)
        for i in range(nx):
            for j in range(nx):
                Pp[i, j] += Qd[i, j]
        for i in range(nx):
            for j in range(i + 1):
                v = 0.5 * (Pp[i, j] + Pp[j, i])
                Pp[i, j] = v
                Pp[j, i] = v
        if dev <= tol:  # settled: the schedule ends with this gain (and the prior after it)
            _copy(Pp_seq[k + 1], Pp)
            return L[: k + 1].copy(), Pp_seq[: k + 2].copy(), Pf_seq[: k + 1].copy()
    _copy(Pp_seq[n_steps], Pp)
    return L, Pp_seq, Pf_seq
