"""The filter's covariance recursions in the compiled loop (numba), every realisation of a batch side by side (its
lanes, the batch axis innermost): the innovation variances, the sequential Joseph-form update, the prediction, the
positive-definiteness check and its repair.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, typeof, types

from ridelab.compiled import stand_in
from ridelab.models.statespace import Array
from ridelab.simulation.kernels.ops import _FAST
from ridelab.simulation.kernels.records import ControllerArrays

__all__: list[str] = []  # internal: no public names (see the API reference)

#: Below this many lanes the covariance recursions run lane by lane with the matrix rows innermost (a loop along
#: the lanes of one or two iterations costs more than its work); from it on, along the lanes (vectorised).
FEW = 4


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _rows(M: Array, X: Array, Y: Array) -> None:  # pragma: no cover - compiled
    """`Y = M X` for `X` (n_in, m) and `Y` (n_out, m) whose rows hold every lane side by side (the flat views of
    (n, k, R) arrays): each output row a sum of contiguous input rows (vectorised for one lane as for many; zeros of
    `M` skipped).
    """
    n_out, n_in = M.shape
    m = X.shape[1]
    for i in range(n_out):
        for t in range(m):
            Y[i, t] = 0.0
        for q in range(n_in):
            c = M[i, q]
            if c != 0.0:
                for t in range(m):
                    Y[i, t] += c * X[q, t]


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _cross_lanes(Pp: Array, Cy: Array, Rv_diag: Array, HT: Array, S: Array) -> None:  # pragma: no cover - compiled
    """`H' = Cy Pp` (ny, nx, R) (`H = Pp Cy'`, `Pp` symmetric) and the prior innovation variances
    `S_jj = Cy_j H_j + Rv_jj` (ny, R) of every lane, into the buffers.
    """
    nx, _, R = Pp.shape
    ny = Cy.shape[0]
    _rows(Cy, Pp.reshape(nx, nx * R), HT.reshape(ny, nx * R))
    if R < FEW:
        for b in range(R):
            for j in range(ny):
                acc = Rv_diag[j]
                for i in range(nx):
                    acc += Cy[j, i] * HT[j, i, b]
                S[j, b] = acc
        return
    for j in range(ny):
        for b in range(R):
            S[j, b] = Rv_diag[j]
        for i in range(nx):
            c = Cy[j, i]
            if c != 0.0:
                for b in range(R):
                    S[j, b] += c * HT[j, i, b]


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _update_lanes(
    Pp: Array, HT: Array, Cy: Array, Rv_diag: Array, use: Array, nu: Array, Pf: Array, dx: Array, w: Any
) -> None:  # pragma: no cover - compiled
    """The update with the used rows of every lane, one scalar row after the other in Joseph form.

    With a diagonal `Rv` the update with the used rows equals their scalar
    updates one after the other (sequential processing: Bierman, *Factorization
    Methods for Discrete Sequential Estimation*, 1977, ch. II; Grewal & Andrews,
    *Kalman Filtering*, 4th ed., sec. 4.2). For each used row `a`, from the
    current `P` and `dx` (`h = P Cy_a'`, `s = Cy_a h + Rv_aa`, `L = h / s`):

    ```text
    dx += L (nu_a - Cy_a dx)
    P   = (I - L Cy_a) P (I - L Cy_a)' + L Rv_aa L'  =  P + L (s L - h)' - h L'
    ```

    (the Joseph form expanded: the same polynomial in the gain, so just as
    insensitive to an error in it). An unused row has `L = 0` in its lanes, so
    the lanes run branch-free; a row no lane uses is skipped. Into `Pf`
    (nx, nx, R) and `dx` (nx, R) = `x(k|k) - x(k|k-1)`, from the prior `Pp`
    and `H' = Cy Pp` (`_cross_lanes`); `use`, `nu` (ny, R); `w`
    holds the work buffers `(h, L, T, s, e, g)`: three (nx, R), three (R,).
    """
    h, L, T, s, e, g = w
    nx, _, R = Pp.shape
    ny = Cy.shape[0]
    Pf2 = Pf.reshape(nx, nx * R)
    Pp2 = Pp.reshape(nx, nx * R)
    for i in range(nx):
        for t in range(nx * R):
            Pf2[i, t] = Pp2[i, t]
        for b in range(R):
            dx[i, b] = 0.0
    fresh = True  # no row applied yet: P is the prior, whose H is known
    for a in range(ny):
        any_used = False
        for b in range(R):
            any_used = any_used or use[a, b]
        if not any_used:
            continue
        if fresh:
            for i in range(nx):
                for b in range(R):
                    h[i, b] = HT[a, i, b]
        else:  # h = P Cy_a' = Cy_a P (P symmetric)
            _rows(Cy[a : a + 1], Pf2, h.reshape(1, nx * R))
        fresh = False
        for b in range(R):  # s, and the innovation left after the rows before: e = nu_a - Cy_a dx
            s[b] = Rv_diag[a]
            e[b] = nu[a, b]
        if R < FEW:
            for b in range(R):
                sb = s[b]
                eb = e[b]
                for i in range(nx):
                    c = Cy[a, i]
                    sb += c * h[i, b]
                    eb -= c * dx[i, b]
                s[b] = sb
                e[b] = eb
        else:
            for i in range(nx):
                c = Cy[a, i]
                if c != 0.0:
                    for b in range(R):
                        s[b] += c * h[i, b]
                        e[b] -= c * dx[i, b]
        for b in range(R):  # 1/s on a used row, 0 on an unused one
            g[b] = 1.0 / s[b] if use[a, b] else 0.0
        for i in range(nx):  # L = h / s, T = s L - h, dx += L e
            for b in range(R):
                li = h[i, b] * g[b]
                L[i, b] = li
                T[i, b] = s[b] * li - h[i, b]
                dx[i, b] += li * e[b]
        # P += L T' - h L' (lane by lane: along the rows of one lane, or along the lanes when there are several)
        if R < 4:
            for b in range(R):
                for i in range(nx):
                    li = L[i, b]
                    hi = h[i, b]
                    for j in range(nx):
                        Pf[i, j, b] += li * T[j, b] - hi * L[j, b]
        else:
            for i in range(nx):
                for j in range(nx):
                    for b in range(R):
                        Pf[i, j, b] += L[i, b] * T[j, b] - h[i, b] * L[j, b]
    _symmetric(Pf)


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _symmetric(P: Array) -> None:  # pragma: no cover - compiled
    """Each lane of `P` (n, n, R) made symmetric to the last bit (the mean of its two triangles)."""
    n, _, R = P.shape
    if R < FEW:
        for b in range(R):
            for i in range(n):
                for j in range(i + 1, n):
                    v = 0.5 * (P[i, j, b] + P[j, i, b])
                    P[i, j, b] = v
                    P[j, i, b] = v
        return
    for i in range(n):
        for j in range(i + 1, n):
            for b in range(R):
                v = 0.5 * (P[i, j, b] + P[j, i, b])
                P[i, j, b] = v
                P[j, i, b] = v


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _predict_lanes(Ad: Array, Pf: Array, Qd: Array, T: Array, U: Array, Pp: Array, P_ss: Array, dev: Array) -> None:
    """`Pp = Ad Pf Ad' + Qd` of every lane and its `dev = max |Pp - P_ss|`, into the buffers (`T`, `U`
    (nx, nx, R) work): `T = Ad Pf`, `U = T' = Pf Ad'` (lane by lane), `Pp = Ad U`, symmetric to the last bit.
    """  # pragma: no cover - compiled
    nx, _, R = Pf.shape
    _rows(Ad, Pf.reshape(nx, nx * R), T.reshape(nx, nx * R))
    if R < FEW:
        for b in range(R):
            for i in range(nx):
                for j in range(nx):
                    U[j, i, b] = T[i, j, b]
    else:
        for i in range(nx):
            for j in range(nx):
                for b in range(R):
                    U[j, i, b] = T[i, j, b]
    _rows(Ad, U.reshape(nx, nx * R), Pp.reshape(nx, nx * R))
    if R < FEW:
        for b in range(R):
            d = 0.0
            for i in range(nx):
                for j in range(i, nx):
                    v = 0.5 * (Pp[i, j, b] + Pp[j, i, b]) + 0.5 * (Qd[i, j] + Qd[j, i])
                    Pp[i, j, b] = v
                    Pp[j, i, b] = v
                    d = max(d, abs(v - P_ss[i, j]))
            dev[b] = d
        return
    for b in range(R):
        dev[b] = 0.0
    for i in range(nx):
        for j in range(i, nx):
            q0 = 0.5 * (Qd[i, j] + Qd[j, i])
            for b in range(R):
                v = 0.5 * (Pp[i, j, b] + Pp[j, i, b]) + q0
                Pp[i, j, b] = v
                Pp[j, i, b] = v
                dev[b] = max(dev[b], abs(v - P_ss[i, j]))


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _definite_lanes(P: Array, Lc: Array, jit: Array, inv: Array, ok: Array) -> None:  # pragma: no cover - compiled
    """Whether each lane's `P + 1e-12 tr(P)/nx I` has a Cholesky factor (into `ok` (R,); `Lc` (nx, nx, R),
    `jit` and `inv` (R,) work).
    """
    nx, _, R = P.shape
    if R < FEW:  # lane by lane, the rows innermost
        for b in range(R):
            tr = 0.0
            for i in range(nx):
                tr += P[i, i, b]
            jb = tr * (1e-12 / nx)
            good = True
            for j in range(nx):
                s = P[j, j, b] + jb
                for q in range(j):
                    s -= Lc[j, q, b] * Lc[j, q, b]
                if not s > 0.0:  # (also NaN)
                    good = False
                    s = 1.0
                Lc[j, j, b] = np.sqrt(s)
                r = 1.0 / Lc[j, j, b]
                for i in range(j + 1, nx):
                    t = P[i, j, b]
                    for q in range(j):
                        t -= Lc[i, q, b] * Lc[j, q, b]
                    Lc[i, j, b] = t * r
            ok[b] = good
        return
    for b in range(R):
        ok[b] = True
        jit[b] = 0.0
    for i in range(nx):
        for b in range(R):
            jit[b] += P[i, i, b]
    for b in range(R):
        jit[b] *= 1e-12 / nx
    for j in range(nx):
        for b in range(R):
            inv[b] = P[j, j, b] + jit[b]
        for q in range(j):
            for b in range(R):
                inv[b] -= Lc[j, q, b] * Lc[j, q, b]
        for b in range(R):
            s = inv[b]
            if not s > 0.0:  # (also NaN)
                ok[b] = False
                s = 1.0
            Lc[j, j, b] = np.sqrt(s)
            inv[b] = 1.0 / Lc[j, j, b]
        for i in range(j + 1, nx):
            for b in range(R):
                Lc[i, j, b] = P[i, j, b]
            for q in range(j):
                for b in range(R):
                    Lc[i, j, b] -= Lc[i, q, b] * Lc[j, q, b]
            for b in range(R):
                Lc[i, j, b] *= inv[b]


@njit(cache=True)
def _clip_lane(P: Array, b: int) -> None:  # pragma: no cover - compiled
    """Lane `b` of `P` (nx, nx, R) with its eigenvalues clipped at 1e-18, in place."""
    w, V = np.linalg.eigh(np.ascontiguousarray(P[:, :, b]))
    n = w.size
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += V[i, k] * max(w[k], 1e-18) * V[j, k]
            P[i, j, b] = acc


@njit(cache=True)
def _set_lane(P: Array, b: int, M: Array) -> None:  # pragma: no cover - compiled
    """`P[:, :, b] = M`."""
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            P[i, j, b] = M[i, j]


#: The stages of `own_update` (and `own_predict`'s).
CROSS, UPDATE, REPAIR, PREDICT = 0, 1, 2, 3


@njit(cache=True)
def own_update(stage: int, b: int, mats: Any, bufs: Any, use: Array, nu: Array) -> None:  # pragma: no cover - compiled
    """One stage of the filters' own covariance update, every lane side by side (the loop passes it by pointer; the
    prediction is `own_predict`, compiled apart: each compiles in a few seconds).

    `mats`: `(Cy, Ad, Qd, P_ss)`; `bufs`: the loop's buffers `(Pp, Pf, HT, S, Rv_diag, dx, work, Lc, jit, inv, ok, T,
    U, dev)`.

    `CROSS`: `HT = (Pp Cy')'` and the innovation variances `S` (ny, R) of the priors `Pp` (nx, nx, R);
    `UPDATE`: the sequential Joseph-form update with the rows `use` (ny, R) and innovations `nu` into `Pf` and the
    state correction `dx` (nx, R), then the positive-definiteness check of `Pf` into `ok` (R,). (The repair of a lane
    that fails it is `own_predict`'s: the eigen-decomposition it calls compiles in seconds of its own.)
    """
    Cy, _Ad, _Qd, _P_ss = mats
    Pp, Pf, HT, S, Rv_diag, dx, work, Lc, jit, inv, ok, _T, _U, _dev = bufs
    if stage == CROSS:
        _cross_lanes(Pp, Cy, Rv_diag, HT, S)
    elif stage == UPDATE:
        _update_lanes(Pp, HT, Cy, Rv_diag, use, nu, Pf, dx, work)
        _definite_lanes(Pf, Lc, jit, inv, ok)


@njit(cache=True)
def own_predict(stage: int, b: int, mats: Any, bufs: Any, use: Array, nu: Array) -> None:  # pragma: no cover - compiled
    """The filters' own covariance prediction, every lane side by side, and the repair of one lane (the arguments as
    `own_update`'s). `PREDICT`: `Pp = Ad Pf Ad' + Qd` and each lane's distance `dev` (R,) from `P_ss`; `REPAIR`: lane
    `b`'s `Pf` made positive definite (its eigenvalues clipped at 1e-18).
    """
    _Cy, Ad, Qd, P_ss = mats
    Pp, Pf, _HT, _S, _Rv_diag, _dx, _work, _Lc, _jit, _inv, _ok, T, U, dev = bufs
    if stage == REPAIR:
        _clip_lane(Pf, b)
    else:
        _predict_lanes(Ad, Pf, Qd, T, U, Pp, P_ss, dev)


@njit(cache=True)
def no_own_filter(stage: int, b: int, mats: Any, bufs: Any, use: Array, nu: Array) -> None:  # pragma: no cover - compiled
    """The recursions of a loop without a filter (never called: only an estimating loop has its own recursions; it
    stands for `own_update` and `own_predict`)."""


def own_signature(ctrl: ControllerArrays) -> Any:
    """The numba signature of `own_update` and `own_predict` for the loop's arrays (its own buffers: C-contiguous
    float64 and bool)."""
    f3, f2, f1 = types.float64[:, :, ::1], types.float64[:, ::1], types.float64[::1]
    work = types.Tuple((f2, f2, f2, f1, f1, f1))
    mats = types.Tuple((typeof(ctrl.Cy), typeof(ctrl.Ad), typeof(ctrl.Qd), typeof(ctrl.P_ss)))
    bufs = types.Tuple((f3, f3, f3, f2, f1, f2, work, f3, f1, f1, types.boolean[::1], f3, f3, f1))
    return types.void(types.int64, types.int64, mats, bufs, types.boolean[:, ::1], f2)


def kernel_own(ctrl: ControllerArrays, estimating: bool) -> tuple[tuple[Any, Any], tuple[Any, Any]]:
    """The update and the prediction to pass to the loop, each with its signature: `own_update` and `own_predict`
    for an estimating loop, else their stand-ins (`ridelab.compiled.stand_in`: each itself if ready, else
    `no_own_filter`)."""
    sig = own_signature(ctrl)
    if estimating:
        return (own_update, sig), (own_predict, sig)
    return (stand_in(own_update, no_own_filter, sig), sig), (stand_in(own_predict, no_own_filter, sig), sig)
