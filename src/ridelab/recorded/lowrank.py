"""The fast exact log filter (numba): the offsets apart, the steady gain, the covariance's low-rank deviation
(`ridelab.recorded.steady` states the three pieces and solves the steady part).

Per sample `k`, with the sensors present `s` (`m_k` of them) and those missing `x` (scaled dynamic states; `E_s` the
rows of `I_m` of the present sensors):

```text
G = H_s L,   T = H_s A + E_s,   nu~ = y_s - H_s a - Du_s u[k-1]               (bias-free innovation)
S~ = S_bar_ss + G G',   P H_s' = P_bar H_s' + L G'                            (P = P_bar + L L')
nu = nu~ - T o^,   S = S~ + T J^-1 T'                                          (the full filter's innovation)
K = P H_s' S~^-1:   a += K nu~,   A -= K T,   J += T' S~^-1 T,   h += T' S~^-1 nu~,   o^ = J^-1 h
L_f = [(L - K_bar G) Z,  M C_x^-T]                                             (P_f = P_bar_f + L_f L_f')
a <- F a + Gu u[k],   A <- F A,   L <- F L_f
```

with `K_bar = P_bar H_s' S_bar_ss^-1`, `Z = I - G' C~^-T (C~ + C_bar)^-1 G` a square root of
`I - G' S~^-1 G` (`C~`, `C_bar` the Cholesky factors of `S~`, `S_bar_ss`: A. Andrews, "A square root formulation of
the Kalman covariance equations", AIAA J. 6(6), 1968), and for the missing rows `M = P_bar H_x' - K_bar S_bar_sx`,
`C_x C_x' = S_bar_xx - S_bar_xs S_bar_ss^-1 S_bar_sx` (the information of the rows not taken). The log-likelihood
is the full filter's, `-1/2 sum (nu' S^-1 nu + log det 2 pi S)`. Every `COMPRESS_EVERY` samples, or when `L` has
grown, its columns are rotated onto the eigenvectors of `L' L` and those below `RANK_TOL` (a variance in units of the
stationary one) dropped. A lost row (`m_k = 0`) is the case `s` empty.

The first `k_dense` samples carry the bias-free covariance `P` itself (the textbook update `P <- P - P H_s' S~^-1
H_s P` and the structured prediction): from the stationary prior the deviation has the rank of the whole state
until the delay line has shifted out the road before the log (`P_0 - P_bar` is full rank), where a dense step costs
a quarter of a low-rank one; then `L L' = P - P_bar` (its eigen-factor) and the low-rank steps.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

_FAST = {"reassoc", "contract"}  # (sums reassociated: the long products vectorise; inf and NaN kept)

__all__: list[str] = []  # internal: no public names (see the API reference)

#: Columns of the deviation whose variance (in units of each state's stationary variance) is below this are dropped.
RANK_TOL = 1e-14
#: The deviation is compressed at least this often (samples) while it has columns.
COMPRESS_EVERY = 64


@njit(cache=True)
def _chol(M: Array, k: int, C: Array) -> bool:  # pragma: no cover - compiled
    """Lower Cholesky factor `C` of the leading `k x k` block of `M`; False if not positive definite."""
    for j in range(k):
        s = M[j, j]
        for q in range(j):
            s -= C[j, q] * C[j, q]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        C[j, j] = d
        for i in range(j + 1, k):
            t = M[i, j]
            for q in range(j):
                t -= C[i, q] * C[j, q]
            C[i, j] = t / d
        for i in range(j):
            C[i, j] = 0.0
    return True


@njit(cache=True)
def _lower_solve(C: Array, k: int, B: Array, ncol: int) -> None:  # pragma: no cover - compiled
    """`B <- C^-1 B` for lower-triangular `C` (k x k) and the first `ncol` columns of `B` (k rows)."""
    for c in range(ncol):
        for i in range(k):
            t = B[i, c]
            for q in range(i):
                t -= C[i, q] * B[q, c]
            B[i, c] = t / C[i, i]


@njit(cache=True)
def _upper_solve(C: Array, k: int, B: Array, ncol: int) -> None:  # pragma: no cover - compiled
    """`B <- C^-T B` for lower-triangular `C` (k x k) and the first `ncol` columns of `B` (k rows)."""
    for c in range(ncol):
        for i in range(k - 1, -1, -1):
            t = B[i, c]
            for q in range(i + 1, k):
                t -= C[q, i] * B[q, c]
            B[i, c] = t / C[i, i]


@njit(cache=True)
def _symmetrise(M: Array, k: int) -> None:  # pragma: no cover - compiled
    """The leading `k x k` block of `M` made symmetric to the last bit (the mean of its two triangles)."""
    for i in range(k):
        for j in range(i):
            v = 0.5 * (M[i, j] + M[j, i])
            M[i, j] = v
            M[j, i] = v


@njit(cache=True)
def _product(A: Array, B: Array, n: int, k: int, c: int, out: Array) -> None:  # pragma: no cover - compiled
    """`out[:n, :c] = A[:n, :k] B[:k, :c]` (the small blocks of the sensors and offsets)."""
    for i in range(n):
        for j in range(c):
            v = 0.0
            for q in range(k):
                v += A[i, q] * B[q, j]
            out[i, j] = v


@njit(cache=True)
def _matvec(A: Array, x: Array, n: int, k: int, out: Array) -> None:  # pragma: no cover - compiled
    """`out[:n] = A[:n, :k] x[:k]`."""
    for i in range(n):
        v = 0.0
        for q in range(k):
            v += A[i, q] * x[q]
        out[i] = v


@njit(cache=True)
def _inverse(C: Array, k: int, out: Array) -> None:  # pragma: no cover - compiled
    """`out = (C C')^-1` (k x k) from the lower Cholesky factor `C`."""
    for i in range(k):
        for j in range(k):
            out[i, j] = 1.0 if i == j else 0.0
    _lower_solve(C, k, out, k)
    _upper_solve(C, k, out, k)
    _symmetrise(out, k)


@njit(cache=True)
def _shift(X: Array, ncol: int, order: Array, src: Array, gain: Array, core: Array, new: Array) -> None:  # pragma: no cover
    """`X <- F X` on the first `ncol` columns, the core rows' new values `new` (n_core, ncol) given: the delay line's
    rows in `order` (`X[i] = gain[i] X[src[i]]`, each read before it is written), then the core rows."""
    for q in range(order.size):
        i = order[q]
        g = gain[i]
        s = src[i]
        for c in range(ncol):
            X[i, c] = g * X[s, c]
    for a in range(core.size):
        r = core[a]
        for c in range(ncol):
            X[r, c] = new[a, c]


@njit(cache=True)
def _core(X: Array, ncol: int, Fc: Array, cols: Array, out: Array) -> None:  # pragma: no cover - compiled
    """`out = Fc X[cols]` on the first `ncol` columns (the core rows' new values, before `_shift`)."""
    for a in range(Fc.shape[0]):
        for c in range(ncol):
            out[a, c] = 0.0
        for b in range(cols.size):
            f = Fc[a, b]
            if f != 0.0:
                row = cols[b]
                for c in range(ncol):
                    out[a, c] += f * X[row, c]


@njit(cache=True)
def _compress(L: Array, r: int, tol: float, work: Array) -> int:  # pragma: no cover - compiled
    """Rotate the first `r` columns of `L` onto the eigenvectors of `L' L`, keep those above `tol`; the new `r`."""
    n = L.shape[0]
    Gm = np.zeros((r, r))
    for i in range(n):
        for p in range(r):
            lp = L[i, p]
            if lp != 0.0:
                for q in range(p, r):
                    Gm[p, q] += lp * L[i, q]
    for p in range(r):
        for q in range(p):
            Gm[p, q] = Gm[q, p]
    w, V = np.linalg.eigh(Gm)
    keep = 0
    for q in range(r):
        if w[q] > tol:
            keep += 1
    first = r - keep  # (eigh: ascending)
    for i in range(n):
        for c in range(keep):
            v = 0.0
            for p in range(r):
                v += L[i, p] * V[p, first + c]
            work[c] = v
        for c in range(keep):
            L[i, c] = work[c]
    return keep


@njit(fastmath=_FAST, cache=True)
def _dense_predict(P: Array, order: Array, src: Array, gain: Array, core: Array, cols: Array, Fc: Array, Qc: Array,
                   rows: Array, colsbuf: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`P <- F P F' + Q` in place (n_d, n_d): the rows (`F P`), then the columns (`(F P) F'`), then the core block's
    noise `Qc`; `rows` (n_core, n_d) and `colsbuf` (n_d, n_core) work."""
    n = P.shape[0]
    _core(P, n, Fc, cols, rows)
    _shift(P, n, order, src, gain, core, rows)
    for i in range(n):
        for a in range(core.size):
            v = 0.0
            for b in range(cols.size):
                v += P[i, cols[b]] * Fc[a, b]
            colsbuf[i, a] = v
    for i in range(n):
        for q in range(order.size):
            j = order[q]
            P[i, j] = gain[j] * P[i, src[j]]
        for a in range(core.size):
            P[i, core[a]] = colsbuf[i, a]
    for a in range(core.size):
        for b in range(core.size):
            P[core[a], core[b]] += Qc[a, b]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@njit(cache=True)
def _deviation(P: Array, P_bar: Array, tol: float, L: Array) -> int:  # pragma: no cover - compiled
    """`L L' = P - P_bar` (its eigen-factor, the eigenvalues above `tol`) into the first columns of `L`; their
    number."""
    n = P.shape[0]
    D = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            D[i, j] = P[i, j] - P_bar[i, j]
    w, V = np.linalg.eigh(D)
    r = 0
    for q in range(n - 1, -1, -1):
        if w[q] > tol:
            d = np.sqrt(w[q])
            for i in range(n):
                L[i, r] = V[i, q] * d
            r += 1
    return r


@njit(fastmath=_FAST, cache=True)
def _present(y: Array, sel: Array, mis: Array) -> tuple[int, int]:  # pragma: no cover - compiled
    """The sensors present (`sel`) and missing (`mis`) at a sample `y` (m,): their numbers."""
    mk = 0
    mx = 0
    for i in range(y.size):
        if np.isfinite(y[i]):
            sel[mk] = i
            mk += 1
        else:
            mis[mx] = i
            mx += 1
    return mk, mx


@njit(fastmath=_FAST, cache=True)
def _innovation(y: Array, u_prev: Array, mk: int, sel: Array, Hp: Array, Hi: Array, Hv: Array, Du: Array, a: Array,
                A: Array, T: Array, nut: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The bias-free innovation `nu~ = y_s - H_s a - Du_s u[k-1]` and `T = H_s A + E_s` (mk, m)."""
    m = A.shape[1]
    for p in range(mk):
        s = sel[p]
        for c in range(m):
            T[p, c] = 1.0 if c == s else 0.0
        v = y[s]
        for f in range(u_prev.size):
            v -= Du[s, f] * u_prev[f]
        for q in range(Hp[s], Hp[s + 1]):
            j, w = Hi[q], Hv[q]
            v -= w * a[j, 0]
            for c in range(m):
                T[p, c] += w * A[j, c]
        nut[p] = v


@njit(fastmath=_FAST, cache=True)
def _sensor_rows(mk: int, sel: Array, Hp: Array, Hi: Array, Hv: Array, X: Array, ncol: int,
                 out: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`out[:mk, :ncol] = H_s X[:, :ncol]` for the present sensors' rows of the CSR `H` (`Hp`, `Hi`, `Hv`)."""
    for p in range(mk):
        s = sel[p]
        for c in range(ncol):
            out[p, c] = 0.0
        for q in range(Hp[s], Hp[s + 1]):
            j, w = Hi[q], Hv[q]
            for c in range(ncol):
                out[p, c] += w * X[j, c]


@njit(fastmath=_FAST, cache=True)
def _gain_dense(mk: int, sel: Array, Hp: Array, Hi: Array, Hv: Array, R: Array, P: Array, PHT: Array, PH: Array,
                St: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`P H_s'` (into `PH` (n_d, mk) and its transpose `PHT`) and `S~ = H_s P H_s' + R_s` of the dense covariance."""
    nd = P.shape[0]
    _sensor_rows(mk, sel, Hp, Hi, Hv, P, nd, PHT)  # ((P H_s')' = H_s P: rows of P)
    for p in range(mk):
        for i in range(nd):
            PH[i, p] = PHT[p, i]
        for q in range(mk):
            v = R[sel[p]] if p == q else 0.0
            sq = sel[q]
            for qq in range(Hp[sq], Hp[sq + 1]):
                v += Hv[qq] * PHT[p, Hi[qq]]
            St[p, q] = v


@njit(fastmath=_FAST, cache=True)
def _gain_lowrank(mk: int, sel: Array, Hp: Array, Hi: Array, Hv: Array, S_bar: Array, L: Array, r: int, G: Array,
                  St: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`G = H_s L` and `S~ = S_bar_ss + G G'` of the low-rank covariance (`P H_s'`: `_lowrank_update`)."""
    _sensor_rows(mk, sel, Hp, Hi, Hv, L, r, G)
    for p in range(mk):
        for q in range(p + 1):
            v = S_bar[sel[p], sel[q]]
            for c in range(r):
                v += G[p, c] * G[q, c]
            St[p, q] = v
            St[q, p] = v


@njit(fastmath=_FAST, cache=True)
def _full_filter(mk: int, nut: Array, T: Array, o_hat: Array, Jinv: Array, St: Array, nu: Array, TJ: Array,
                 S: Array, C: Array, tmp: Array) -> tuple[float, float]:  # fmt: skip  # pragma: no cover - compiled
    """The full filter's innovation `nu = nu~ - T o^` and its variance `S = S~ + T J^-1 T'` (its factor into `C`):
    `(nu' S^-1 nu, log det S)`."""
    m = T.shape[1]
    for p in range(mk):
        v = nut[p]
        for c in range(m):
            v -= T[p, c] * o_hat[c]
        nu[p] = v
        for c in range(m):
            t = 0.0
            for d in range(m):
                t += T[p, d] * Jinv[d, c]
            TJ[p, c] = t
    for p in range(mk):
        for q in range(mk):
            v = St[p, q]
            for c in range(m):
                v += TJ[p, c] * T[q, c]
            S[p, q] = v
    _symmetrise(S, mk)
    if mk == 0:
        return 0.0, 0.0
    _chol(S, mk, C)
    logdet = 0.0
    for p in range(mk):
        logdet += 2.0 * np.log(C[p, p])
        tmp[p] = nu[p]
    for p in range(mk):  # (C^-1 nu)
        t = tmp[p]
        for q in range(p):
            t -= C[p, q] * tmp[q]
        tmp[p] = t / C[p, p]
    q_nis = 0.0
    for p in range(mk):
        q_nis += tmp[p] * tmp[p]
    return q_nis, logdet


@njit(fastmath=_FAST, cache=True)
def _bias_free_update(mk: int, St: Array, Ct: Array, Sti: Array, nut: Array, T: Array, PH: Array, a: Array, A: Array,
                      W: Array, tmp: Array, J: Array, h: Array, Cj: Array, Jinv: Array,
                      o_hat: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`K = P H_s' S~^-1`: `a += K nu~`, `A -= K T`; the offsets' `J += T' S~^-1 T`, `h += T' S~^-1 nu~`, `o^ = J^-1 h`
    (`Ct`: S~'s factor, `Sti` its inverse, `W = S~^-1 T`, all for what follows)."""
    nd, m = A.shape
    _symmetrise(St, mk)
    _chol(St, mk, Ct)
    _inverse(Ct, mk, Sti)
    _matvec(Sti, nut, mk, mk, tmp)  # (S~^-1 nu~)
    for i in range(nd):
        v = 0.0
        for p in range(mk):
            v += PH[i, p] * tmp[p]
        a[i, 0] += v
    _product(Sti, T, mk, mk, m, W)  # (W = S~^-1 T)
    for i in range(nd):
        for p in range(mk):
            w = PH[i, p]
            for c in range(m):
                A[i, c] -= w * W[p, c]
    for c in range(m):
        v = 0.0
        for p in range(mk):
            v += T[p, c] * tmp[p]
        h[c] += v
        for d in range(m):
            v = 0.0
            for p in range(mk):
                v += T[p, c] * W[p, d]
            J[c, d] += v
    _symmetrise(J, m)
    _chol(J, m, Cj)
    _inverse(Cj, m, Jinv)
    _matvec(Jinv, h, m, m, o_hat)


@njit(fastmath=_FAST, cache=True)
def _dense_update(mk: int, PH: Array, PHT: Array, Sti: Array, K: Array, P: Array) -> None:  # pragma: no cover - compiled
    """`P <- P - P H_s' S~^-1 H_s P` (`K = P H_s' S~^-1` into `K`; each row of P against the rows of `H_s P`)."""
    nd = P.shape[0]
    _product(PH, Sti, nd, mk, mk, K)
    for i in range(nd):
        for p in range(mk):
            w = K[i, p]
            for j in range(nd):
                P[i, j] -= w * PHT[p, j]


@njit(fastmath=_FAST, cache=True)
def _steady_rows(mk: int, sel: Array, S_bar: Array, PHt: Array, Sbi: Array, Cb: Array,
                 Kb: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """`S_bar_ss`'s factor `Cb`, its inverse `Sbi` and `K_bar = P_bar H_s' S_bar_ss^-1` (into `Kb`) of the present
    sensors `sel`."""
    nd = PHt.shape[0]
    for p in range(mk):
        for q in range(mk):
            Sbi[p, q] = S_bar[sel[p], sel[q]]
    _chol(Sbi, mk, Cb)
    _inverse(Cb, mk, Sbi)
    for i in range(nd):
        for p in range(mk):
            v = 0.0
            for q in range(mk):
                v += PHt[i, sel[q]] * Sbi[q, p]
            Kb[i, p] = v


@njit(fastmath=_FAST, cache=True)
def _lowrank_update(mk: int, mx: int, sel: Array, mis: Array, S_bar: Array, PHt: Array, L: Array, r: int, G: Array,
                    Ct: Array, Sbi: Array, Cb: Array, Kb: Array, W: Array, X: Array, GG: Array, PH: Array, lg: Array,
                    tmp: Array) -> int:  # fmt: skip  # pragma: no cover - compiled
    """`P H_s' = P_bar H_s' + L G'` (into `PH`) and the deviation's posterior factor in place, in one pass over the
    rows of `L`: `L <- [(L - K_bar G) Z, M C_x^-T]` (module docstring); its new number of columns. `Sbi`, `Cb`, `Kb`
    hold `_steady_rows` of `sel`."""
    nd = L.shape[0]
    if mk > 0 and r > 0:
        for p in range(mk):  # X = C~^-T (C~ + C_bar)^-1 G;  GG = G G'
            for q in range(mk):
                W[p, q] = Ct[p, q] + Cb[p, q]
                v = 0.0
                for c in range(r):
                    v += G[p, c] * G[q, c]
                GG[p, q] = v
            for c in range(r):
                X[p, c] = G[p, c]
        _lower_solve(W, mk, X, r)
        _upper_solve(Ct, mk, X, r)
    for i in range(nd):
        for p in range(mk):  # (L G')_i
            v = 0.0
            for c in range(r):
                v += L[i, c] * G[p, c]
            lg[p] = v
            PH[i, p] = PHt[i, sel[p]] + v
        if mk > 0 and r > 0:
            for p in range(mk):  # ((L - K_bar G) G')_i
                v = lg[p]
                for q in range(mk):
                    v -= Kb[i, q] * GG[q, p]
                tmp[p] = v
            for p in range(mk):
                w, t = Kb[i, p], tmp[p]
                for c in range(r):
                    L[i, c] -= w * G[p, c] + t * X[p, c]
    if mx == 0:
        return r
    # C_x C_x' = S_bar_xx - S_bar_xs S_bar_ss^-1 S_bar_sx;  M = P_bar H_x' - K_bar S_bar_sx; columns M C_x^-T
    for p in range(mx):
        for q in range(mx):
            v = S_bar[mis[p], mis[q]]
            for u1 in range(mk):
                for u2 in range(mk):
                    v -= S_bar[mis[p], sel[u1]] * Sbi[u1, u2] * S_bar[sel[u2], mis[q]]
            W[p, q] = v
    _symmetrise(W, mx)
    _chol(W, mx, Cb)
    for i in range(nd):
        for p in range(mx):
            v = PHt[i, mis[p]]
            for q in range(mk):
                v -= Kb[i, q] * S_bar[sel[q], mis[p]]
            tmp[p] = v
        for p in range(mx):  # (row of M C_x^-T: solve C_x y = M_i')
            t = tmp[p]
            for q in range(p):
                t -= Cb[p, q] * tmp[q]
            tmp[p] = t / Cb[p, p]
        for p in range(mx):
            L[i, r + p] = tmp[p]
    return r + mx


@njit(fastmath=_FAST, cache=True)
def _reported(k: int, dense: bool, P: Array, L: Array, r: int, a: Array, A: Array, o_hat: Array, Jinv: Array,
              u_prev: Array, Ep: Array, Ei: Array, Ev: Array, Eo: Array, Edu: Array, Pf_report: Array, EL: Array,
              EA: Array, f_mean: Array, f_var: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The reported rows at `x(k|k)`: `E_d (a + A o^) + E_o o^ + Edu u[k-1]`; variance `E_d P_f E_d' + C J^-1 C'`
    (`P_f = P` dense, else the steady posterior's `Pf_report` plus `|E_d L_f|^2`; `C = E_d A + E_o`)."""
    m = A.shape[1]
    for rr in range(Edu.shape[0]):
        for c in range(r):
            EL[c] = 0.0
        for c in range(m):
            EA[c] = Eo[rr, c]
        mean = 0.0
        var = 0.0 if dense else Pf_report[rr]
        for q in range(Ep[rr], Ep[rr + 1]):
            j, w = Ei[q], Ev[q]
            mean += w * a[j, 0]
            if dense:
                for q2 in range(Ep[rr], Ep[rr + 1]):
                    var += w * P[j, Ei[q2]] * Ev[q2]
            else:
                for c in range(r):
                    EL[c] += w * L[j, c]
            for c in range(m):
                EA[c] += w * A[j, c]
        for c in range(m):
            mean += EA[c] * o_hat[c]
        for f in range(u_prev.size):
            mean += Edu[rr, f] * u_prev[f]
        f_mean[k, rr] = mean
        for c in range(r):
            var += EL[c] * EL[c]
        for c in range(m):
            t = 0.0
            for d in range(m):
                t += Jinv[c, d] * EA[d]
            var += EA[c] * t
        f_var[k, rr] = var


@njit(fastmath=_FAST, cache=True)
def lowrank_forward(
    order: Array, src: Array, gain: Array, core: Array, cols: Array, Fc: Array, Gu: Array, Qc: Array, Hp: Array,
    Hi: Array, Hv: Array, Du: Array, R: Array, PHt: Array, S_bar: Array, P_bar: Array, P0: Array, k_dense: int,
    L0: Array, P_o0: Array, Y: Array, U: Array, Ep: Array, Ei: Array, Ev: Array, Eo: Array, Edu: Array,
    Pf_report: Array, keep: bool, nis: Array, dof: Array, terms: Array, innov: Array, istd: Array, f_mean: Array, f_var: Array,
    ranks: Array,
) -> float:  # pragma: no cover - compiled
    """The filter over the log (module docstring); returns the log-likelihood.

    Shapes: `n_d` dynamic states, `m` sensors, `n_r` reported rows. The transition: the delay line's rows `order`,
    their sources `src` and gains `gain` (n_d,), the core rows `core` (n_core,) with `Fc` (n_core, len(cols)) on the
    columns `cols`, the forces' `Gu` (n_core, n_f) and the noise `Qc` (n_core, n_core); the sensors' dynamic rows `H`
    as CSR (`Hp`, `Hi`, `Hv`), `Du` (m, n_f) and their noise variances `R` (m,); the steady `PHt` (n_d, m), `S_bar`
    (m, m) and `P_bar` (n_d, n_d); the stationary prior `P0` (n_d, n_d), carried dense for the first `k_dense`
    samples, or (`k_dense` 0) its deviation `L0` (n_d, r0); the offsets' prior variances `P_o0` (m,); the log `Y`
    (n, m; NaN where missing) and `U` (n, n_f). With `keep`, the reported rows' dynamic part as CSR (`Ep`, `Ei`,
    `Ev`), on the offsets `Eo` (n_r, m), on the force `Edu` (n_r, n_f) and their steady posterior variance
    `Pf_report` (n_r,) give `f_mean`, `f_var` (n, n_r). Always written: `nis`, `dof`, each sample's log-likelihood
    term `terms` (n,), `innov`, `istd` (n, m;
    NaN where missing) and the deviation's rank after each sample, `ranks` (n,; the state's size while dense).
    """
    n_steps, m = Y.shape
    nd = PHt.shape[0]
    nf = U.shape[1]
    n_core = core.size
    dense = k_dense > 0
    cap = nd + 2 * m + (0 if dense else L0.shape[1])
    L = np.zeros((nd, cap))
    r = 0
    if dense:
        P = P0.copy()
    else:
        P = np.zeros((1, 1))
        r = L0.shape[1]
        for i in range(nd):
            for c in range(r):
                L[i, c] = L0[i, c]
    a = np.zeros((nd, 1))
    A = np.zeros((nd, m))
    J = np.zeros((m, m))
    Jinv = np.zeros((m, m))
    h = np.zeros(m)
    o_hat = np.zeros(m)
    for i in range(m):
        J[i, i] = 1.0 / P_o0[i]
        Jinv[i, i] = P_o0[i]
    sel = np.empty(m, dtype=np.int64)
    mis = np.empty(m, dtype=np.int64)
    G, X = np.empty((m, cap)), np.empty((m, cap))
    T, St, Ct, Cb, Sfull, Cf, Sti, Sbi, W, TJ = (np.empty((m, m)), np.empty((m, m)), np.empty((m, m)), np.empty((m, m)),
                                                 np.empty((m, m)), np.empty((m, m)), np.empty((m, m)), np.empty((m, m)),
                                                 np.empty((m, m)), np.empty((m, m)))  # fmt: skip
    nut, nu, tmp = np.empty(m), np.empty(m), np.empty(m)
    PH, Kb, Kb_all = np.empty((nd, m)), np.empty((nd, m)), np.empty((nd, m))
    GG, lg, Sbi_all, Cb_all = np.empty((m, m)), np.empty(m), np.empty((m, m)), np.empty((m, m))
    for i in range(m):  # (the steady gain of a complete sample, once)
        sel[i] = i
    _steady_rows(m, sel, S_bar, PHt, Sbi_all, Cb_all, Kb_all)
    PHT = np.empty((m, nd))
    new_a, new_A, new_L = np.empty((n_core, 1)), np.empty((n_core, m)), np.empty((n_core, cap))
    rows_buf = np.empty((n_core, nd)) if dense else np.empty((n_core, 1))
    cols_buf = np.empty((nd, n_core)) if dense else np.empty((1, n_core))
    work, EL, EA = np.empty(cap), np.empty(cap), np.empty(m)
    u_prev = np.zeros(nf)
    ll = 0.0
    log2pi = np.log(2.0 * np.pi)
    r_last = r
    since = 0
    for k in range(n_steps):
        if dense and k == k_dense:  # (the prior at k: from here on its deviation)
            dense = False
            r = _deviation(P, P_bar, RANK_TOL, L)
            r_last = r
            since = 0
        mk, mx = _present(Y[k], sel, mis)
        _innovation(Y[k], u_prev, mk, sel, Hp, Hi, Hv, Du, a, A, T, nut)
        if dense:
            _gain_dense(mk, sel, Hp, Hi, Hv, R, P, PHT, PH, St)
        else:
            _gain_lowrank(mk, sel, Hp, Hi, Hv, S_bar, L, r, G, St)
            if mk > 0:
                _chol(St, mk, Ct)
            if mx == 0:
                r = _lowrank_update(mk, mx, sel, mis, S_bar, PHt, L, r, G, Ct, Sbi_all, Cb_all, Kb_all, W, X, GG,
                                    PH, lg, tmp)  # fmt: skip
            else:
                if mk > 0:
                    _steady_rows(mk, sel, S_bar, PHt, Sbi, Cb, Kb)
                r = _lowrank_update(mk, mx, sel, mis, S_bar, PHt, L, r, G, Ct, Sbi, Cb, Kb, W, X, GG, PH, lg, tmp)
        q_nis, logdet = _full_filter(mk, nut, T, o_hat, Jinv, St, nu, TJ, Sfull, Cf, tmp)
        term = -0.5 * (q_nis + logdet + mk * log2pi) if mk > 0 else 0.0
        ll += term
        terms[k] = term
        nis[k] = q_nis
        dof[k] = mk
        p = 0
        for i in range(m):
            if p < mk and sel[p] == i:
                innov[k, i] = nu[p]
                istd[k, i] = np.sqrt(Sfull[p, p])
                p += 1
            else:
                innov[k, i] = np.nan
                istd[k, i] = np.nan
        if mk > 0:
            _bias_free_update(mk, St, Ct, Sti, nut, T, PH, a, A, W, tmp, J, h, Cf, Jinv, o_hat)
        if dense and mk > 0:
            _dense_update(mk, PH, PHT, Sti, Kb, P)
        if keep:
            _reported(k, dense, P, L, r, a, A, o_hat, Jinv, u_prev, Ep, Ei, Ev, Eo, Edu, Pf_report, EL, EA, f_mean,
                      f_var)  # fmt: skip
        if not dense:
            since += 1
            if r > 0 and (since >= COMPRESS_EVERY or r > r_last + m or r > nd or r + m > cap):
                r = _compress(L, r, RANK_TOL, work)
                r_last = r
                since = 0
        ranks[k] = nd if dense else r
        # the prediction: a <- F a + Gu u[k], A <- F A, L <- F L_f (or P <- F P F' + Q)
        _core(a, 1, Fc, cols, new_a)
        for c in range(n_core):
            for f in range(nf):
                new_a[c, 0] += Gu[c, f] * U[k, f]
        _core(A, m, Fc, cols, new_A)
        _shift(a, 1, order, src, gain, core, new_a)
        _shift(A, m, order, src, gain, core, new_A)
        if dense:
            _dense_predict(P, order, src, gain, core, cols, Fc, Qc, rows_buf, cols_buf)
        else:
            _core(L, r, Fc, cols, new_L)
            _shift(L, r, order, src, gain, core, new_L)
        for f in range(nf):
            u_prev[f] = U[k, f]
    return ll
