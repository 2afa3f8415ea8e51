"""The compiled filter and smoother of a log (numba): :func:`log_forward` and :func:`log_smooth_segment`, the
recursions of :mod:`ridelab.log_estimation` on its structured model.

The transition ``F`` has two kinds of rows: the core rows (``Fc`` on the columns ``cols``) and the others, which
copy one entry (``x[i] <- x[src[i]]``: the delay line's shift, the constant offsets); products with ``F`` are
index copies plus small products, ``O(n^2)``. The sensor rows ``H`` and the reported rows ``E`` are sparse (CSR:
``ptr``, ``idx``, ``val``). Per sample, with the ``m_k`` sensors present (``mask``)::

    nu = y - H x - Du u[k-1],  S = H P H' + R,  K = P H' S^-1
    x <- x + K nu,  P <- P - K S K'        (= P - P H' S^-1 H P: the optimal gain's Joseph form, kept symmetric)
    x <- F x + Gu u[k],  P <- F P F' + Q

The smoother (Bryson-Frazier, :mod:`ridelab.log_estimation`) runs backwards over segments of the log: each is
filtered again from its checkpoint (``P(k|k-1)`` and ``x(k|k-1)`` kept every ``seg`` samples by the forward
pass) into small buffers, then smoothed, so memory is ``O(seg n m)``, not ``O(n_samples n^2)``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ridelab.models.statespace import Array


@njit(cache=True)
def _predict(P: Array, A: Array, Fc: Array, cols: Array, core: Array, src: Array, Q: Array) -> None:  # pragma: no cover
    """``P <- F P F' + Q`` in place (``A``: an (n, n) work array)."""
    n = P.shape[0]
    nc, nb = Fc.shape
    for i in range(n):
        s = src[i]
        for j in range(n):
            A[i, j] = P[s, j]
    for a in range(nc):
        i = core[a]
        for j in range(n):
            acc = 0.0
            for b in range(nb):
                acc += Fc[a, b] * P[cols[b], j]
            A[i, j] = acc
    for i in range(n):
        for j in range(n):
            P[i, j] = A[i, src[j]]
        for a in range(nc):
            acc = 0.0
            for b in range(nb):
                acc += A[i, cols[b]] * Fc[a, b]
            P[i, core[a]] = acc
    for a in range(nc):
        for b in range(nc):
            P[core[a], core[b]] += Q[a, b]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True)
def _predict_mean(x: Array, w: Array, Fc: Array, cols: Array, core: Array, src: Array, Gu: Array, u: Array) -> None:  # pragma: no cover
    """``x <- F x + Gu u`` in place (``w``: an (n,) work array)."""
    n = x.size
    for i in range(n):
        w[i] = x[src[i]]
    for a in range(Fc.shape[0]):
        acc = 0.0
        for b in range(Fc.shape[1]):
            acc += Fc[a, b] * x[cols[b]]
        for f in range(Gu.shape[1]):
            acc += Gu[a, f] * u[f]
        w[core[a]] = acc
    for i in range(n):
        x[i] = w[i]


@njit(cache=True)
def _adjoint(lam: Array, L: Array, B: Array, w: Array, Fc: Array, cols: Array, core: Array, rest: Array, src: Array) -> None:  # pragma: no cover
    """``lam <- F' lam``, ``L <- F' L F`` in place (``B``: (n, n) and ``w``: (n,) work arrays)."""
    n = lam.size
    nc, nb = Fc.shape
    for i in range(n):
        w[i] = 0.0
    for i in rest:
        w[src[i]] += lam[i]
    for a in range(nc):
        for b in range(nb):
            w[cols[b]] += Fc[a, b] * lam[core[a]]
    for i in range(n):
        lam[i] = w[i]
    for i in range(n):
        for j in range(n):
            B[i, j] = 0.0
    for i in rest:
        s = src[i]
        for j in range(n):
            B[s, j] += L[i, j]
    for a in range(nc):
        i = core[a]
        for b in range(nb):
            f = Fc[a, b]
            c = cols[b]
            for j in range(n):
                B[c, j] += f * L[i, j]
    for i in range(n):
        for j in range(n):
            L[i, j] = 0.0
    for j in rest:
        s = src[j]
        for i in range(n):
            L[i, s] += B[i, j]
    for a in range(nc):
        j = core[a]
        for b in range(nb):
            f = Fc[a, b]
            c = cols[b]
            for i in range(n):
                L[i, c] += B[i, j] * f
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (L[i, j] + L[j, i])
            L[i, j] = v
            L[j, i] = v


@njit(cache=True)
def _update(
    x: Array, P: Array, y: Array, u_prev: Array, mask: Array, Hp: Array, Hi: Array, Hv: Array, Du: Array, R: Array,
    PHt: Array, K: Array, nu: Array, Si: Array,
) -> tuple[int, float, float]:  # pragma: no cover - compiled
    """The update with the present sensors (``mask``): ``x``, ``P`` in place; ``PHt``, ``K`` (n, m), ``nu`` (m,),
    ``Si`` (m, m) hold the present sensors first. Returns ``(m_k, nu' S^-1 nu, log det S)``."""
    n = x.size
    m = y.size
    sel = np.empty(m, dtype=np.int64)
    mk = 0
    for i in range(m):
        if mask[i]:
            sel[mk] = i
            mk += 1
    if mk == 0:
        return 0, 0.0, 0.0
    for a in range(mk):
        s = sel[a]
        acc = y[s]
        for q in range(Hp[s], Hp[s + 1]):
            acc -= Hv[q] * x[Hi[q]]
        for f in range(Du.shape[1]):
            acc -= Du[s, f] * u_prev[f]
        nu[a] = acc
        for i in range(n):
            v = 0.0
            for q in range(Hp[s], Hp[s + 1]):
                v += P[i, Hi[q]] * Hv[q]
            PHt[i, a] = v
    S = np.empty((mk, mk))
    for a in range(mk):
        s = sel[a]
        for b in range(mk):
            v = 0.0
            for q in range(Hp[s], Hp[s + 1]):
                v += Hv[q] * PHt[Hi[q], b]
            S[a, b] = v
        S[a, a] += R[s]
    for a in range(mk):
        for b in range(a + 1, mk):
            v = 0.5 * (S[a, b] + S[b, a])
            S[a, b] = v
            S[b, a] = v
    Lc = np.linalg.cholesky(S)
    logdet = 0.0
    for a in range(mk):
        logdet += 2.0 * np.log(Lc[a, a])
    Sinv = np.linalg.inv(S)
    for a in range(mk):
        for b in range(mk):
            Si[a, b] = 0.5 * (Sinv[a, b] + Sinv[b, a])
    nis = 0.0
    for a in range(mk):
        for b in range(mk):
            nis += nu[a] * Si[a, b] * nu[b]
    for i in range(n):
        for b in range(mk):
            v = 0.0
            for a in range(mk):
                v += PHt[i, a] * Si[a, b]
            K[i, b] = v
    for i in range(n):
        v = 0.0
        for a in range(mk):
            v += K[i, a] * nu[a]
        x[i] += v
    # P <- P - K (P H')' (symmetric: the upper triangle, mirrored)
    for i in range(n):
        for j in range(i, n):
            v = 0.0
            for a in range(mk):
                v += K[i, a] * PHt[j, a]
            P[i, j] -= v
            if j != i:
                P[j, i] = P[i, j]
    return mk, nis, logdet


@njit(cache=True)
def _rows_times(Ep: Array, Ei: Array, Ev: Array, M: Array, out: Array) -> None:  # pragma: no cover - compiled
    """``out = E M`` for CSR rows ``E`` and a dense (n, n) ``M``."""
    n = M.shape[1]
    for r in range(Ep.size - 1):
        for j in range(n):
            out[r, j] = 0.0
        for q in range(Ep[r], Ep[r + 1]):
            c, v = Ei[q], Ev[q]
            for j in range(n):
                out[r, j] += v * M[c, j]


@njit(cache=True)
def _rows_dot(Ep: Array, Ei: Array, Ev: Array, x: Array, out: Array) -> None:  # pragma: no cover - compiled
    for r in range(Ep.size - 1):
        v = 0.0
        for q in range(Ep[r], Ep[r + 1]):
            v += Ev[q] * x[Ei[q]]
        out[r] = v


@njit(cache=True)
def log_forward(
    Fc: Array, cols: Array, core: Array, src: Array, Gu: Array, Q: Array, P0: Array, Hp: Array, Hi: Array, Hv: Array,
    Du: Array, R: Array, Y: Array, U: Array, Ep: Array, Ei: Array, Ev: Array, Edu: Array, keep: bool, seg: int,
    nis: Array, dof: Array, innov: Array, istd: Array, f_mean: Array, f_var: Array, ck_P: Array, ck_x: Array,
) -> float:  # pragma: no cover - compiled
    """The filter over the log (module docstring); returns the log-likelihood. Writes ``nis``, ``dof``, ``innov``,
    ``istd`` (n_samples, m; NaN where missing) and, with ``keep``, the reported rows' filtered mean and variance
    (``f_mean``, ``f_var``: (n_samples, n_report)) and the checkpoints ``ck_P`` (n_seg, n, n), ``ck_x`` (n_seg, n)
    every ``seg`` samples."""
    n_steps, m = Y.shape
    n = P0.shape[0]
    x = np.zeros(n)
    P = P0.copy()
    A = np.empty((n, n))
    w = np.empty(n)
    PHt = np.empty((n, m))
    K = np.empty((n, m))
    nu = np.empty(m)
    Si = np.empty((m, m))
    mask = np.empty(m, dtype=np.bool_)
    u_prev = np.zeros(U.shape[1])
    nr = Ep.size - 1
    EP = np.empty((nr, n))
    ll = 0.0
    log2pi = np.log(2.0 * np.pi)
    for k in range(n_steps):
        if keep and k % seg == 0:
            c = k // seg
            for i in range(n):
                ck_x[c, i] = x[i]
                for j in range(n):
                    ck_P[c, i, j] = P[i, j]
        for i in range(m):
            mask[i] = np.isfinite(Y[k, i])
        mk, q, logdet = _update(x, P, Y[k], u_prev, mask, Hp, Hi, Hv, Du, R, PHt, K, nu, Si)
        nis[k] = q
        dof[k] = mk
        if mk > 0:
            ll -= 0.5 * (logdet + q + mk * log2pi)
        a = 0
        for i in range(m):
            if mask[i]:
                innov[k, i] = nu[a]
                # S_ii = (H P H')_ii + R_i, from PHt before the update: sum_q Hv P H'
                v = 0.0
                for qq in range(Hp[i], Hp[i + 1]):
                    v += Hv[qq] * PHt[Hi[qq], a]
                istd[k, i] = np.sqrt(v + R[i])
                a += 1
            else:
                innov[k, i] = np.nan
                istd[k, i] = np.nan
        if keep:
            _rows_dot(Ep, Ei, Ev, x, f_mean[k])
            _rows_times(Ep, Ei, Ev, P, EP)
            for r in range(nr):
                v = 0.0
                for qq in range(Ep[r], Ep[r + 1]):
                    v += EP[r, Ei[qq]] * Ev[qq]
                f_var[k, r] = v
                for f in range(Edu.shape[1]):
                    f_mean[k, r] += Edu[r, f] * u_prev[f]
        for f in range(U.shape[1]):
            u_prev[f] = U[k, f]
        _predict_mean(x, w, Fc, cols, core, src, Gu, U[k])
        _predict(P, A, Fc, cols, core, src, Q)
    return ll


@njit(cache=True)
def log_smooth_segment(
    Fc: Array, cols: Array, core: Array, rest: Array, src: Array, Gu: Array, Q: Array, Hp: Array, Hi: Array, Hv: Array,
    Du: Array, R: Array, Y: Array, U: Array, Ep: Array, Ei: Array, Ev: Array, Edu: Array, every: Array, a0: int,
    b0: int, P_start: Array, x_start: Array, lam: Array, Lam: Array, s_mean: Array, s_var: Array,
) -> None:  # pragma: no cover - compiled
    """Smooth the samples ``a0 .. b0 - 1``: filter them again from the checkpoint (``P_start``, ``x_start`` =
    ``P(a0|a0-1)``, ``x(a0|a0-1)``), then run the Bryson-Frazier recursion backwards from ``lam``, ``Lam`` (the
    adjoint at ``b0``, updated in place to the one at ``a0``), writing the reported rows' smoothed mean and variance
    (``s_mean``, ``s_var``; a row with ``every[r]`` false only at sample 0: a constant's variance)."""
    n_seg = b0 - a0
    m = Y.shape[1]
    n = P_start.shape[0]
    nr = Ep.size - 1
    nf = U.shape[1]
    x = x_start.copy()
    P = P_start.copy()
    A = np.empty((n, n))
    w = np.empty(n)
    PHt = np.empty((n, m))
    nu_k = np.empty(m)
    Si_k = np.empty((m, m))
    K_k = np.empty((n, m))
    Ks = np.empty((n_seg, n, m))
    Sis = np.empty((n_seg, m, m))
    nus = np.empty((n_seg, m))
    masks = np.empty((n_seg, m), dtype=np.bool_)
    mks = np.empty(n_seg, dtype=np.int64)
    p_mean = np.empty((n_seg, nr))
    V = np.empty((n_seg, nr, n))
    mask = np.empty(m, dtype=np.bool_)
    u_prev = np.zeros(nf)
    if a0 > 0:
        for f in range(nf):
            u_prev[f] = U[a0 - 1, f]
    for t in range(n_seg):
        k = a0 + t
        _rows_dot(Ep, Ei, Ev, x, p_mean[t])
        _rows_times(Ep, Ei, Ev, P, V[t])
        for i in range(m):
            mask[i] = np.isfinite(Y[k, i])
            masks[t, i] = mask[i]
        mk, _q, _ld = _update(x, P, Y[k], u_prev, mask, Hp, Hi, Hv, Du, R, PHt, K_k, nu_k, Si_k)
        mks[t] = mk
        for i in range(n):
            for a in range(mk):
                Ks[t, i, a] = K_k[i, a]
        for a in range(mk):
            nus[t, a] = nu_k[a]
            for b in range(mk):
                Sis[t, a, b] = Si_k[a, b]
        for f in range(nf):
            u_prev[f] = U[k, f]
        _predict_mean(x, w, Fc, cols, core, src, Gu, U[k])
        _predict(P, A, Fc, cols, core, src, Q)
    B = np.empty((n, n))
    W = np.empty((n, m))
    g = np.empty(m)
    sel = np.empty(m, dtype=np.int64)
    VL = np.empty(n)
    n_total = Y.shape[0]
    for t in range(n_seg - 1, -1, -1):
        k = a0 + t
        if k < n_total - 1:
            _adjoint(lam, Lam, B, w, Fc, cols, core, rest, src)
        mk = mks[t]
        if mk > 0:
            c = 0
            for i in range(m):
                if masks[t, i]:
                    sel[c] = i
                    c += 1
            # lam <- H' (S^-1 nu - K' lam) + lam
            for a in range(mk):
                v = 0.0
                for b in range(mk):
                    v += Sis[t, a, b] * nus[t, b]
                for i in range(n):
                    v -= Ks[t, i, a] * lam[i]
                g[a] = v
            for a in range(mk):
                s = sel[a]
                for q in range(Hp[s], Hp[s + 1]):
                    lam[Hi[q]] += Hv[q] * g[a]
            # W = Lam K; Lam <- Lam - H' W' - W H + H' (K' W + S^-1) H
            for i in range(n):
                for a in range(mk):
                    v = 0.0
                    for j in range(n):
                        v += Lam[i, j] * Ks[t, j, a]
                    W[i, a] = v
            for a in range(mk):
                s = sel[a]
                for q in range(Hp[s], Hp[s + 1]):
                    c, h = Hi[q], Hv[q]
                    for j in range(n):
                        Lam[c, j] -= h * W[j, a]
                        Lam[j, c] -= h * W[j, a]
            for a in range(mk):
                for b in range(mk):
                    v = Sis[t, a, b]
                    for j in range(n):
                        v += Ks[t, j, a] * W[j, b]
                    sa, sb = sel[a], sel[b]
                    for q in range(Hp[sa], Hp[sa + 1]):
                        for r in range(Hp[sb], Hp[sb + 1]):
                            Lam[Hi[q], Hi[r]] += Hv[q] * v * Hv[r]
        # smoothed: E x = p_mean + V lam; var = diag(E P E') - diag(V Lam V')
        for r in range(nr):
            v = p_mean[t, r]
            for j in range(n):
                v += V[t, r, j] * lam[j]
            for f in range(nf):
                v += Edu[r, f] * (U[k - 1, f] if k > 0 else 0.0)
            s_mean[k, r] = v
            if every[r] or k == 0:
                prior = 0.0
                for q in range(Ep[r], Ep[r + 1]):
                    prior += V[t, r, Ei[q]] * Ev[q]
                for i in range(n):
                    vl = 0.0
                    for j in range(n):
                        vl += V[t, r, j] * Lam[j, i]
                    VL[i] = vl
                quad = 0.0
                for i in range(n):
                    quad += VL[i] * V[t, r, i]
                s_var[k, r] = prior - quad
