"""The compiled filter and smoother of a log (numba): `log_forward` and `log_smooth_segment`, the
recursions of `ridelab.recorded.estimation` on its structured model.

The delay line is a ring buffer: logical entry `D_j` of track `t` sits at the physical index
`base + t N + (j - 1 + head) mod N`, and the shift `D_j <- D_{j-1}` is `head <- head - 1`, so the
transition `F` (physical) is the identity but for its *new rows* — the core (vehicle, front road, a fractional
delay's newest entry `D_1`) and each track's `D_1` slot, which reuses the slot of the discarded `D_N` —
given on the logical columns `cols` (`Fn`). Each step `k` has its model `step_model[k]` (`Fn`, `cols`, `Gu`, `Q`
and `shift`: the entries the ring shifts by — at a constant speed one model that shifts by one every step; at a
varying speed (`ridelab.recorded.varying_speed`) one per step, shifting by the points it stores, 0 to 2). Products
with `F` touch those rows and columns only:
`O(n n_new |cols|)` instead of `O(n^2)`. The sensor rows `H` and the reported rows `E` are sparse (CSR on
logical columns, mapped to the ring each sample). Per sample, with the `m_k` sensors present:

```text
nu = y - H x - Du u[k-1],  S = H P H' + R,  K = P H' S^-1
x <- x + K nu,  P <- P - K S K'        (= P - P H' S^-1 H P, the optimal gain's Joseph form; kept symmetric)
x <- F x + Gu u[k],  P <- F P F' + Q
```

The smoother (Bryson-Frazier, `ridelab.recorded.estimation`) runs backwards over segments of the log: each is
filtered again from its checkpoint (`P(k|k-1)`, `x(k|k-1)` and the ring's head, kept every `seg` samples by
the forward pass) into small buffers, then smoothed, so memory is `O(seg n m)`, not `O(n_samples n^2)`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)


@njit(cache=True, inline="always")
def _phys(i: int, head: int, base: int, N: int, T: int) -> int:  # pragma: no cover - compiled
    """The physical index of logical state `i` with the ring's `head`."""
    if N == 0 or i < base or i >= base + T * N:
        return i
    t = (i - base) // N
    j = (i - base) - t * N
    return base + t * N + (j + head) % N


@njit(cache=True)
def _map(idx: Array, out: Array, head: int, base: int, N: int, T: int) -> None:  # pragma: no cover - compiled
    for q in range(idx.size):
        out[q] = _phys(idx[q], head, base, N, T)


@njit(cache=True)
def _predict(x: Array, P: Array, u: Array, Fn: Array, cols: Array, new: Array, Gu: Array, Q: Array, shift: int,
             head: int, base: int, N: int, T: int, Tmp: Array, pc: Array, pn: Array,
             xn: Array) -> int:  # fmt: skip  # pragma: no cover
    """`x <- F x + Gu u`, `P <- F P F' + Q` in place; returns the new head (`shift`: the entries the ring shifts by,
    the points stored in the step).
    `Tmp` (n_new, n), `pc`, `pn`, `xn` work arrays.
    """
    n = P.shape[0]
    nn, nb = Fn.shape
    _map(cols, pc, head, base, N, T)
    h2 = (head - shift) % N if N > 0 else 0
    _map(new, pn, h2, base, N, T)
    for a in range(nn):
        v = 0.0
        for b in range(nb):
            v += Fn[a, b] * x[pc[b]]
        for f in range(Gu.shape[1]):
            v += Gu[a, f] * u[f]
        xn[a] = v
        for j in range(n):
            Tmp[a, j] = 0.0
        for b in range(nb):
            f = Fn[a, b]
            if f != 0.0:
                row = pc[b]
                for j in range(n):
                    Tmp[a, j] += f * P[row, j]
    for a in range(nn):
        x[pn[a]] = xn[a]
    # rows and columns of the new entries; their block: Tmp F' + Q
    blk = np.empty((nn, nn))
    for a in range(nn):
        for a2 in range(nn):
            v = Q[a, a2]
            for b in range(nb):
                v += Tmp[a, pc[b]] * Fn[a2, b]
            blk[a, a2] = v
    for a in range(nn):
        r = pn[a]
        for j in range(n):
            P[r, j] = Tmp[a, j]
            P[j, r] = Tmp[a, j]
    for a in range(nn):
        for a2 in range(nn):
            v = 0.5 * (blk[a, a2] + blk[a2, a])
            P[pn[a], pn[a2]] = v
    return h2


@njit(cache=True)
def _adjoint(lam: Array, L: Array, Fn: Array, cols: Array, new: Array, shift: int, head: int, base: int, N: int,
             T: int, pc: Array, pn: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`lam <- F' lam`, `L <- F' L F` in place, for `F` the step from `head` (`F = I + D`, `D` nonzero on
    the new rows only: `F' L F = L + L D + D' L + D' L D`).
    """
    n = lam.size
    nn, nb = Fn.shape
    _map(cols, pc, head, base, N, T)
    h2 = (head - shift) % N if N > 0 else 0
    _map(new, pn, h2, base, N, T)
    # the support of D: the columns cols and the new rows (identity removed)
    sup = np.empty(nb + nn, dtype=np.int64)
    ns = 0
    for b in range(nb + nn):  # (each once: a column may be named twice)
        c = pc[b] if b < nb else pn[b - nb]
        found = False
        for q in range(ns):
            if sup[q] == c:
                found = True
        if not found:
            sup[ns] = c
            ns += 1
    D = np.zeros((nn, ns))
    for a in range(nn):
        for b in range(nb):
            for q in range(ns):
                if sup[q] == pc[b]:
                    D[a, q] += Fn[a, b]
        for q in range(ns):
            if sup[q] == pn[a]:
                D[a, q] -= 1.0
    # lam <- lam + D' lam
    dl = np.zeros(ns)
    for q in range(ns):
        v = 0.0
        for a in range(nn):
            v += D[a, q] * lam[pn[a]]
        dl[q] = v
    for q in range(ns):
        lam[sup[q]] += dl[q]
    # M = L D (n, ns) from the original L; then L + M + M' + D' M[new]
    M = np.zeros((n, ns))
    for i in range(n):
        for q in range(ns):
            v = 0.0
            for a in range(nn):
                v += L[i, pn[a]] * D[a, q]
            M[i, q] = v
    DM = np.zeros((ns, ns))
    for q in range(ns):
        for q2 in range(ns):
            v = 0.0
            for a in range(nn):
                v += D[a, q] * M[pn[a], q2]
            DM[q, q2] = v
    for q in range(ns):
        c = sup[q]
        for i in range(n):
            L[i, c] += M[i, q]
            L[c, i] += M[i, q]
    for q in range(ns):
        for q2 in range(ns):
            L[sup[q], sup[q2]] += 0.5 * (DM[q, q2] + DM[q2, q])


@njit(cache=True)
def _row_times(ptr: Array, idx: Array, val: Array, r: int, M: Array, out: Array) -> None:  # pragma: no cover
    """`out = row r of a CSR matrix (ptr, idx, val) times M` (n,); M symmetric or not, read by its rows."""
    for j in range(out.size):
        out[j] = 0.0
    for q in range(ptr[r], ptr[r + 1]):
        c, w = idx[q], val[q]
        for j in range(out.size):
            out[j] += w * M[c, j]


@njit(cache=True)
def _update(
    x: Array, P: Array, y: Array, u_prev: Array, mask: Array, Hp: Array, Hq: Array, Hv: Array, Du: Array, R: Array,
    PHt: Array, K: Array, nu: Array, Si: Array,
) -> tuple[int, float, float]:  # pragma: no cover - compiled
    """The update with the present sensors (`mask`; `Hq`: the sensor rows' columns, physical): `x`, `P` in
    place; `PHt = (P H')'` and `K'` (m, n), `nu` (m,), `Si` (m, m) hold the present sensors first (rows
    contiguous in the state, so every product below runs along memory). Returns `(m_k, nu' S^-1 nu, log det S)`.
    """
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
            acc -= Hv[q] * x[Hq[q]]
        for f in range(Du.shape[1]):
            acc -= Du[s, f] * u_prev[f]
        nu[a] = acc
        _row_times(Hp, Hq, Hv, s, P, PHt[a])  # (P H')' row a: P symmetric
    S = np.empty((mk, mk))
    for a in range(mk):
        for b in range(mk):
            sb = sel[b]
            v = 0.0
            for q in range(Hp[sb], Hp[sb + 1]):
                v += Hv[q] * PHt[a, Hq[q]]
            S[a, b] = v
    for a in range(mk):
        for b in range(a + 1, mk):
            v = 0.5 * (S[a, b] + S[b, a])
            S[a, b] = v
            S[b, a] = v
        S[a, a] += R[sel[a]]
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
    for a in range(mk):
        for i in range(n):
            K[a, i] = 0.0
        for b in range(mk):
            w = Si[a, b]
            for i in range(n):
                K[a, i] += w * PHt[b, i]
    for a in range(mk):
        w = nu[a]
        for i in range(n):
            x[i] += K[a, i] * w
    # P <- P - K (P H')'
    for i in range(n):
        for a in range(mk):
            w = K[a, i]
            for j in range(n):
                P[i, j] -= w * PHt[a, j]
    return mk, nis, logdet


@njit(cache=True)
def _rows(Ep: Array, Eq: Array, Ev: Array, x: Array, M: Array, out_x: Array, out_M: Array) -> None:  # pragma: no cover
    """`out_x = E x` and `out_M = E M` for CSR rows `E` (physical columns `Eq`)."""
    for r in range(Ep.size - 1):
        v = 0.0
        for q in range(Ep[r], Ep[r + 1]):
            v += Ev[q] * x[Eq[q]]
        out_x[r] = v
        _row_times(Ep, Eq, Ev, r, M, out_M[r])


@njit(cache=True)
def _buffers(n: int, m: int, nn: int, n_cols: int, n_h: int, n_e: int) -> tuple[Array, ...]:  # pragma: no cover
    """The work arrays of one pass: `Tmp` (nn, n), the physical columns `pc` (n_cols,) and new rows `pn` (nn,),
    `xn` (nn,), the sensors' and reported rows' physical columns `Hq` (n_h,), `Eq` (n_e,), `PHt`, `K`
    (m, n), `nu` (m,), `Si` (m, m).
    """
    return (np.empty((nn, n)), np.empty(n_cols, dtype=np.int64), np.empty(nn, dtype=np.int64), np.empty(nn),
            np.empty(n_h, dtype=np.int64), np.empty(n_e, dtype=np.int64), np.empty((m, n)), np.empty((m, n)),
            np.empty(m), np.empty((m, m)))  # fmt: skip


@njit(cache=True)
def log_forward(
    Fn: Array, cols: Array, new: Array, Gu: Array, Q: Array, shift: Array, step_model: Array, base: int, N: int,
    T: int, P0: Array, Hp: Array,
    Hi: Array, Hv: Array, Du: Array, R: Array, Y: Array, U: Array, Ep: Array, Ei: Array, Ev: Array, Edu: Array,
    keep: bool, seg: int, nis: Array, dof: Array, innov: Array, istd: Array, f_mean: Array, f_var: Array,
    ck_P: Array, ck_x: Array, ck_h: Array,
) -> float:  # pragma: no cover - compiled
    """The filter over the log (module docstring); returns the log-likelihood. `Fn` (n_models, n_new, n_cols),
    `cols` (n_models, n_cols), `Gu` (n_models, n_new, n_forces), `Q` (n_models, n_new, n_new), `shift` (n_models,),
    `step_model` (n_samples,): each step's model (the last unused). Writes `nis`, `dof`, `innov`,
    `istd` (n_samples, m; NaN where missing) and, with `keep`, the reported rows' filtered mean and variance
    (`f_mean`, `f_var`: (n_samples, n_report)) and the checkpoints `ck_P` (n_seg, n, n), `ck_x` (n_seg, n),
    `ck_h` (n_seg,) every `seg` samples. `P0` is logical (the ring starts at head 0: physical = logical).
    """
    n_steps, m = Y.shape
    n = P0.shape[0]
    x = np.zeros(n)
    P = P0.copy()
    head = 0
    Tmp, pc, pn, xn, Hq, Eq, PHt, K, nu, Si = _buffers(n, m, Fn.shape[1], cols.shape[1], Hi.size, Ei.size)
    mask = np.empty(m, dtype=np.bool_)
    u_prev = np.zeros(U.shape[1])
    nr = Ep.size - 1
    EP = np.empty((nr, n))
    Ex = np.empty(nr)
    ll = 0.0
    log2pi = np.log(2.0 * np.pi)
    for k in range(n_steps):
        if keep and k % seg == 0:
            c = k // seg
            ck_h[c] = head
            for i in range(n):
                ck_x[c, i] = x[i]
                for j in range(n):
                    ck_P[c, i, j] = P[i, j]
        _map(Hi, Hq, head, base, N, T)
        for i in range(m):
            mask[i] = np.isfinite(Y[k, i])
        mk, q, logdet = _update(x, P, Y[k], u_prev, mask, Hp, Hq, Hv, Du, R, PHt, K, nu, Si)
        nis[k] = q
        dof[k] = mk
        if mk > 0:
            ll -= 0.5 * (logdet + q + mk * log2pi)
        a = 0
        for i in range(m):
            if mask[i]:
                innov[k, i] = nu[a]
                v = 0.0
                for qq in range(Hp[i], Hp[i + 1]):
                    v += Hv[qq] * PHt[a, Hq[qq]]
                istd[k, i] = np.sqrt(v + R[i])
                a += 1
            else:
                innov[k, i] = np.nan
                istd[k, i] = np.nan
        if keep:
            _map(Ei, Eq, head, base, N, T)
            _rows(Ep, Eq, Ev, x, P, Ex, EP)
            for r in range(nr):
                v = 0.0
                for qq in range(Ep[r], Ep[r + 1]):
                    v += EP[r, Eq[qq]] * Ev[qq]
                f_var[k, r] = v
                mean = Ex[r]
                for f in range(Edu.shape[1]):
                    mean += Edu[r, f] * u_prev[f]
                f_mean[k, r] = mean
        for f in range(U.shape[1]):
            u_prev[f] = U[k, f]
        s = step_model[k]
        head = _predict(x, P, U[k], Fn[s], cols[s], new, Gu[s], Q[s], shift[s], head, base, N, T, Tmp, pc, pn, xn)
    return ll


@njit(cache=True)
def log_smooth_segment(
    Fn: Array, cols: Array, new: Array, Gu: Array, Q: Array, shift: Array, step_model: Array, base: int, N: int,
    T: int, Hp: Array, Hi: Array,
    Hv: Array, Du: Array, R: Array, Y: Array, U: Array, Ep: Array, Ei: Array, Ev: Array, Edu: Array, every: Array,
    a0: int, b0: int, P_start: Array, x_start: Array, h_start: int, lam: Array, Lam: Array, s_mean: Array,
    s_var: Array,
) -> None:  # pragma: no cover - compiled
    """Smooth the samples `a0 .. b0 - 1`: filter them again from the checkpoint (`P_start`, `x_start`,
    `h_start`: `P(a0|a0-1)`, `x(a0|a0-1)`, the head), then run the Bryson-Frazier recursion backwards from
    `lam`, `Lam` (the adjoint at `b0`, physical; updated in place to the one at `a0`), writing the reported
    rows' smoothed mean and variance (`s_mean`, `s_var`; a row with `every[r]` false only at sample 0: a
    constant's variance).
    """
    n_seg = b0 - a0
    m = Y.shape[1]
    n = P_start.shape[0]
    nr = Ep.size - 1
    nf = U.shape[1]
    x = x_start.copy()
    P = P_start.copy()
    head = h_start
    Tmp, pc, pn, xn, Hq, Eq, PHt, K_k, nu_k, Si_k = _buffers(n, m, Fn.shape[1], cols.shape[1], Hi.size, Ei.size)
    Ks = np.empty((n_seg, m, n))
    Sis = np.empty((n_seg, m, m))
    nus = np.empty((n_seg, m))
    masks = np.empty((n_seg, m), dtype=np.bool_)
    mks = np.empty(n_seg, dtype=np.int64)
    heads = np.empty(n_seg, dtype=np.int64)
    p_mean = np.empty((n_seg, nr))
    V = np.empty((n_seg, nr, n))
    mask = np.empty(m, dtype=np.bool_)
    u_prev = np.zeros(nf)
    if a0 > 0:
        for f in range(nf):
            u_prev[f] = U[a0 - 1, f]
    for t in range(n_seg):
        k = a0 + t
        heads[t] = head
        _map(Ei, Eq, head, base, N, T)
        _rows(Ep, Eq, Ev, x, P, p_mean[t], V[t])
        _map(Hi, Hq, head, base, N, T)
        for i in range(m):
            mask[i] = np.isfinite(Y[k, i])
            masks[t, i] = mask[i]
        mk, _q, _ld = _update(x, P, Y[k], u_prev, mask, Hp, Hq, Hv, Du, R, PHt, K_k, nu_k, Si_k)
        mks[t] = mk
        for a in range(mk):
            for i in range(n):
                Ks[t, a, i] = K_k[a, i]
        for a in range(mk):
            nus[t, a] = nu_k[a]
            for b in range(mk):
                Sis[t, a, b] = Si_k[a, b]
        for f in range(nf):
            u_prev[f] = U[k, f]
        s = step_model[k]
        head = _predict(x, P, U[k], Fn[s], cols[s], new, Gu[s], Q[s], shift[s], head, base, N, T, Tmp, pc, pn, xn)
    W = np.empty((m, n))
    g = np.empty(m)
    sel = np.empty(m, dtype=np.int64)
    VL = np.empty((nr, n))
    n_total = Y.shape[0]
    for t in range(n_seg - 1, -1, -1):
        k = a0 + t
        head = heads[t]
        if k < n_total - 1:
            s = step_model[k]
            _adjoint(lam, Lam, Fn[s], cols[s], new, shift[s], head, base, N, T, pc, pn)
        _map(Hi, Hq, head, base, N, T)
        _map(Ei, Eq, head, base, N, T)
        mk = mks[t]
        if mk > 0:
            c = 0
            for i in range(m):
                if masks[t, i]:
                    sel[c] = i
                    c += 1
            # lam <- lam + H' (S^-1 nu - K' lam)
            for a in range(mk):
                v = 0.0
                for b in range(mk):
                    v += Sis[t, a, b] * nus[t, b]
                for i in range(n):
                    v -= Ks[t, a, i] * lam[i]
                g[a] = v
            for a in range(mk):
                s = sel[a]
                for q in range(Hp[s], Hp[s + 1]):
                    lam[Hq[q]] += Hv[q] * g[a]
            # W = Lam K; Lam <- Lam - H' W' - W H + H' (K' W + S^-1) H
            for a in range(mk):  # (Lam symmetric: W' = K' Lam, each row of Lam read once)
                for i in range(n):
                    W[a, i] = 0.0
            for j in range(n):
                for a in range(mk):
                    w = Ks[t, a, j]
                    for i in range(n):
                        W[a, i] += w * Lam[j, i]
            for a in range(mk):
                s = sel[a]
                for q in range(Hp[s], Hp[s + 1]):
                    cq, h = Hq[q], Hv[q]
                    for j in range(n):
                        Lam[cq, j] -= h * W[a, j]
                    for j in range(n):
                        Lam[j, cq] -= h * W[a, j]
            # (every increment is symmetric to the last bit: the expanded form's antisymmetric rounding would grow
            # from sample to sample otherwise)
            KW = np.empty((mk, mk))
            for a in range(mk):
                for b in range(mk):
                    v = 0.0
                    for j in range(n):
                        v += Ks[t, a, j] * W[b, j]
                    KW[a, b] = v
            for a in range(mk):
                for b in range(mk):
                    v = 0.5 * (KW[a, b] + KW[b, a]) + 0.5 * (Sis[t, a, b] + Sis[t, b, a])
                    sa, sb = sel[a], sel[b]
                    for q in range(Hp[sa], Hp[sa + 1]):
                        for r in range(Hp[sb], Hp[sb + 1]):
                            Lam[Hq[q], Hq[r]] += Hv[q] * v * Hv[r]
        # smoothed: E x = p_mean + V lam; var = diag(E P E') - diag(V Lam V') (V Lam: each row of Lam read once)
        for r in range(nr):
            for i in range(n):
                VL[r, i] = 0.0
        for j in range(n):
            for r in range(nr):
                if every[r] or k == 0:
                    vj = V[t, r, j]
                    for i in range(n):
                        VL[r, i] += vj * Lam[j, i]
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
                    prior += V[t, r, Eq[q]] * Ev[q]
                quad = 0.0
                for i in range(n):
                    quad += VL[r, i] * V[t, r, i]
                s_var[k, r] = prior - quad
