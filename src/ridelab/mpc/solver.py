"""The compiled solver of the condensed MPC problem (numba): one strictly convex QP by a primal active-set method in
the range space, warm-started from the previous sample; its KKT residual.

The soft rows' exact penalty `1/2 rho dist(y, [c_lo, c_hi])^2` is `min_s 1/2 rho (y - s)^2` over `c_lo <= s <= c_hi`:
with one variable `s` per soft row the problem is a QP in `w = [z; s]` with only hard rows (Kerrigan & Maciejowski's
exact penalty as a bound), `1/2 w'Hw w + (Fw x)'w` (`ridelab.mpc.problem.MpcProblem.Hw`). Its rows `r`:
`l_r <= a_r'w <= u_r`, each variable's bounds (a unit row: the force limit, the first moves also within `rate_step`
of the forces applied over the previous step; a soft row's limits) and the rate rows (`a_r = e_p - e_m`,
`|z_p - z_m| <= d`). With the working set `W` of rows held at a bound (linearly independent) and `M = Hw^-1`
(closed form: `MpcProblem.Mw`), the minimiser on `A_W w = b_W` is

```text
w* = w_u + M A_W' mu,   (A_W M A_W') mu = b_W - A_W w_u,   w_u = -M Fw x = Gw x
```

and `Hw w* + Fw x = A_W' mu`: `mu_r` is the multiplier of row `r` (>= 0 held at its lower bound, <= 0 at its upper at
the optimum). The Cholesky factor of `S = A_W M A_W'` is updated as rows join (a row appended) and leave (Givens
rotations). The method ends in finitely many steps at the minimiser (a strictly convex QP; no outer loop). While no
soft row and no rate row is held and most moves are (a force limit reached over much of the horizon), the factor of
the free moves' block of `H` is the smaller one: `free_block_qp` works on it (the soft rows' values equal their rows'
then, without penalty) and hands over to the range space where a soft row's value reaches its limit.
Reference: J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed., 2006, sec. 16.5 (the primal active-set
method) and 16.2 (the range-space method); E. C. Kerrigan, J. M. Maciejowski, *Soft constraints and exact penalty
functions in MPC*, 2000.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)

_FAST = {"reassoc", "contract"}  # (as the kernel: sums reassociated; inf and NaN kept: the bounds may be infinite)
#: Active-set iterations per QP before giving up (each holds or frees one row).
MAX_INNER = 500
#: A row joins the working set only if its pivot in the factor of `S` is above this share of its diagonal (else it
#: depends on the rows held: a warm start's row is dropped).
PIVOT_TOL = 1e-12
#: A held row's multiplier counts as of the wrong sign beyond this share of its gradient's scale (`_grad_scale`).
MU_TOL = 1e-11
#: Iterative refinement steps of each minimiser on the working set.
REFINE = 1
#: ... made only where a row held is off its bound by more than this share of its scale.
REFINE_TOL = 1e-14
#: A row is met by a step only if the step moves it by more than this share of the moves' scale (less is rounding).
STEP_TOL = 1e-12


# ----------------------------------------------------------------------------------------------------------------------
# the rows: r < nz the bounds of move r, r = nz + d the rate row z[d_plus[d]] - z[d_minus[d]]


@njit(fastmath=_FAST, cache=True)
def _dot(r: int, nz: int, dp: Array, dm: Array, v: Array) -> float:  # pragma: no cover - compiled
    """`a_r' v`."""
    if r < nz:
        return float(v[r])
    return float(v[dp[r - nz]] - v[dm[r - nz]])


@njit(fastmath=_FAST, cache=True)
def _bound(r: int, side: int, nz: int, lo_k: Array, hi_k: Array, d_hi: Array) -> float:  # pragma: no cover - compiled
    """Row `r`'s lower (`side` < 0) or upper bound."""
    if r < nz:
        return float(lo_k[r] if side < 0 else hi_k[r])
    return float(-d_hi[r - nz] if side < 0 else d_hi[r - nz])


@njit(fastmath=_FAST, cache=True)
def _m_times(M: Array, r: int, nz: int, dp: Array, dm: Array, out: Array) -> None:  # pragma: no cover - compiled
    """`out = M a_r` (`M` symmetric: its rows, contiguous)."""
    if r < nz:
        for i in range(nz):
            out[i] = M[r, i]
    else:
        p, m = dp[r - nz], dm[r - nz]
        for i in range(nz):
            out[i] = M[p, i] - M[m, i]


@njit(fastmath=_FAST, cache=True)
def _grad_scale(Hm: Array, i: int, w: Array, wu: Array) -> float:  # pragma: no cover - compiled
    """The scale of the gradient's entry `i`, `sum_j |Hm_ij| (|w_j| + |wu_j|)` (`q = -Hm wu`): what its rounding is
    relative to (the variables' scales differ: forces [N] and soft rows' values [m])."""
    acc = 0.0
    for j in range(w.shape[0]):
        acc += abs(Hm[i, j]) * (abs(w[j]) + abs(wu[j]))
    return acc


# ----------------------------------------------------------------------------------------------------------------------
# the factor of S = A_W M A_W'


@njit(fastmath=_FAST, cache=True)
def _chol_append(C: Array, dinv: Array, n: int, s: Array, s_nn: float) -> bool:  # pragma: no cover - compiled
    """Append row `n` to the factor `C C' = S` of the first `n` rows: `s` (n,) the new row's entries `S[n, :n]`,
    `s_nn` its diagonal. False (nothing appended) if its pivot is not above `PIVOT_TOL s_nn` (a dependent row).
    """
    acc = s_nn
    for b in range(n):
        v = s[b]
        for q in range(b):
            v -= C[n, q] * C[b, q]
        v *= dinv[b]
        C[n, b] = v
        acc -= v * v
    if not acc > PIVOT_TOL * abs(s_nn):
        return False
    d = np.sqrt(acc)
    C[n, n] = d
    dinv[n] = 1.0 / d
    return True


@njit(fastmath=_FAST, cache=True, inline="always")  # (a call per soft row on the hot path: inlined, as it was written)
def _soft_row(A_s: Array, r: int, v: Array, c0: float, n_u: int, rps: int, nz: int) -> float:  # pragma: no cover - compiled
    """`c0 + A_s[r] v` over the knots row `r` depends on (the first `r // rps + 1`: `A_s` is block lower triangular)."""
    acc = c0
    for j in range(min((r // rps + 1) * n_u, nz)):
        acc += A_s[r, j] * v[j]
    return acc


@njit(fastmath=_FAST, cache=True)
def _chol_drop(C: Array, dinv: Array, idx: Array, n: int, p: int) -> None:  # pragma: no cover - compiled
    """Remove row `p` of `n` from the factor `C C'` and from `idx`: its row dropped, the rows below it made triangular
    again by Givens rotations of column pairs `(k, k+1)`, `k = p..n-2` (orthogonal: the product is kept, the diagonal
    stays positive)."""
    for i in range(p, n - 1):
        idx[i] = idx[i + 1]
        for k in range(i + 2):
            C[i, k] = C[i + 1, k]
    for k in range(p, n - 1):
        a, b = C[k, k], C[k, k + 1]
        r = np.sqrt(a * a + b * b)
        c, s = a / r, b / r
        for i in range(k, n - 1):
            t1, t2 = C[i, k], C[i, k + 1]
            C[i, k] = c * t1 + s * t2
            C[i, k + 1] = c * t2 - s * t1
        C[k, k + 1] = 0.0
        dinv[k] = 1.0 / C[k, k]


@njit(fastmath=_FAST, cache=True)
def _chol_delete(C: Array, dinv: Array, act: Array, MA: Array, n: int, p: int) -> None:  # pragma: no cover - compiled
    """Remove row `p` of `n` from the factor `C C' = S`, from `act` and from `MA` (`_chol_drop`, the rows of `MA`
    below `p` moved up with it)."""
    nz = MA.shape[1]
    for i in range(p, n - 1):
        for k in range(nz):
            MA[i, k] = MA[i + 1, k]
    _chol_drop(C, dinv, act, n, p)


@njit(fastmath=_FAST, cache=True)
def _chol_solve_vec(C: Array, dinv: Array, nf: int, b: Array, x: Array) -> None:  # pragma: no cover - compiled
    """`x = (C C')^-1 b` on the first `nf` entries (`C`, `dinv` a lower factor and its reciprocal diagonal)."""
    for i in range(nf):
        acc = b[i]
        for q in range(i):
            acc -= C[i, q] * x[q]
        x[i] = acc * dinv[i]
    for i in range(nf - 1, -1, -1):
        acc = x[i]
        for q in range(i + 1, nf):
            acc -= C[q, i] * x[q]
        x[i] = acc * dinv[i]


@njit(fastmath=_FAST, cache=True)
def _join(M: Array, r: int, nz: int, dp: Array, dm: Array, C: Array, dinv: Array, act: Array, MA: Array, na: int,
          s: Array) -> bool:  # fmt: skip  # pragma: no cover - compiled
    """Append row `r` to the working set's factor as its `na`-th (`MA[na] = M a_r`, `s` a work vector); False if it
    depends on the rows held."""
    _m_times(M, r, nz, dp, dm, MA[na])
    for k in range(na):
        s[k] = _dot(act[k], nz, dp, dm, MA[na])
    if not _chol_append(C, dinv, na, s, _dot(r, nz, dp, dm, MA[na])):
        return False
    act[na] = r
    return True


# ----------------------------------------------------------------------------------------------------------------------
# the QP


@njit(fastmath=_FAST, cache=True)
def active_set_qp(
    M: Array, zu: Array, Hm: Array, lo_k: Array, hi_k: Array, dp: Array, dm: Array, d_hi: Array, z: Array,
    W: Array, max_iter: int, C: Array, dinv: Array, act: Array, MA: Array, rhs: Array, mu: Array, zt: Array, dv: Array,
    lam: Array,
) -> tuple[int, bool]:  # pragma: no cover - compiled
    """Minimise `1/2 z'Hm z + q'z` over the rows by the primal active-set method in the range space (module doc)
    from the feasible `z` with the working set `W` (int8 over the rows: -1 held at the lower bound, +1 at the upper,
    0 free), `M = Hm^-1` and `zu = -M q` given.

    The working set is factored once (in row order; a row that depends on those before it is dropped), then updated:
    each iteration steps from `z` towards the minimiser with `W` held as far as the other rows allow (holding the
    first row met), and at that minimiser drops the held row whose multiplier has the wrong sign (most negative
    first). Returns `(iterations, converged)`; `z`, `W` in place, `lam` (rows) the multipliers `mu` of the rows held.
    """
    nz = z.shape[0]
    nh = W.shape[0]
    na = 0
    for r in range(nh):
        lam[r] = 0.0
        if W[r] != 0:
            if na >= nz or not _join(M, r, nz, dp, dm, C, dinv, act, MA, na, rhs):
                W[r] = 0
            else:
                na += 1
    for it in range(max_iter):
        for k in range(na):
            r = act[k]
            rhs[k] = _bound(r, W[r], nz, lo_k, hi_k, d_hi) - _dot(r, nz, dp, dm, zu)
        _chol_solve_vec(C, dinv, na, rhs, mu)
        for i in range(nz):
            zt[i] = zu[i]
        for k in range(na):  # (row by row: MA's rows are contiguous)
            f = mu[k]
            for i in range(nz):
                zt[i] += MA[k, i] * f
        for _ in range(REFINE):  # iterative refinement: the rows held met to rounding (S may be ill-conditioned)
            off = 0.0
            for k in range(na):
                r = act[k]
                rhs[k] = _bound(r, W[r], nz, lo_k, hi_k, d_hi) - _dot(r, nz, dp, dm, zt)
                off = max(off, abs(rhs[k]) / (abs(zt[r]) + 1.0) if r < nz else abs(rhs[k]) / (d_hi[r - nz] + 1.0))
            if off <= REFINE_TOL:
                break
            _chol_solve_vec(C, dinv, na, rhs, dv)
            for k in range(na):
                mu[k] += dv[k]
                f = dv[k]
                for i in range(nz):
                    zt[i] += MA[k, i] * f
        z_max = 0.0
        for i in range(nz):
            dv[i] = zt[i] - z[i]
            z_max = max(z_max, abs(zt[i]), abs(z[i]))
        alpha = 1.0
        block = -1
        side = 0
        ad_tol = STEP_TOL * z_max  # (a step within rounding of the moves' scale: none, as at a vertex)
        for r in range(nh):
            if W[r] != 0:
                continue
            ad = _dot(r, nz, dp, dm, dv)
            if ad > ad_tol:
                ub = _bound(r, 1, nz, lo_k, hi_k, d_hi)
                v = _dot(r, nz, dp, dm, z)
                if v + ad > ub:
                    t = max((ub - v) / ad, 0.0)
                    if t < alpha:
                        alpha, block, side = t, r, 1
            elif ad < -ad_tol:
                lb = _bound(r, -1, nz, lo_k, hi_k, d_hi)
                v = _dot(r, nz, dp, dm, z)
                if v + ad < lb:
                    t = max((lb - v) / ad, 0.0)
                    if t < alpha:
                        alpha, block, side = t, r, -1
        if block >= 0:  # hold the row met
            for i in range(nz):
                z[i] += alpha * dv[i]
            if block < nz:
                z[block] = hi_k[block] if side > 0 else lo_k[block]
            if na >= nz or not _join(M, block, nz, dp, dm, C, dinv, act, MA, na, rhs):
                return it + 1, False
            W[block] = side
            na += 1
            continue
        for i in range(nz):
            z[i] = zt[i]
        for k in range(na):  # the bounds held, exactly
            r = act[k]
            if r < nz:
                z[r] = lo_k[r] if W[r] < 0 else hi_k[r]
        worst = 0.0
        kw = -1
        for k in range(na):
            r = act[k]
            lk = mu[k] if W[r] < 0 else -mu[k]  # the multiplier of the held row (>= 0 at the optimum)
            if lk < 0.0:  # wrong in sign beyond rounding of its gradient's scale: the most negative, relative, first
                if r < nz:
                    gs = _grad_scale(Hm, r, z, zu)
                else:
                    gs = _grad_scale(Hm, dp[r - nz], z, zu) + _grad_scale(Hm, dm[r - nz], z, zu)
                rel = lk / (gs + 1e-300)
                if rel < -MU_TOL and rel < worst:
                    worst, kw = rel, k
        if kw < 0:
            for k in range(na):
                lam[act[k]] = mu[k]
            return it + 1, True
        W[act[kw]] = 0  # free the row
        _chol_delete(C, dinv, act, MA, na, kw)
        na -= 1
    return max_iter, False


@njit(fastmath=_FAST, cache=True)
def _free_join(H: Array, j: int, C: Array, dinv: Array, idx: Array, nf: int, s: Array) -> bool:  # pragma: no cover - compiled
    """Append move `j` to the free block's factor `C C' = H[idx, idx]` as its `nf`-th."""
    for k in range(nf):
        s[k] = H[j, idx[k]]
    if not _chol_append(C, dinv, nf, s, H[j, j]):
        return False
    idx[nf] = j
    return True


@njit(fastmath=_FAST, cache=True)
def free_block_qp(
    H: Array, qz: Array, zu: Array, A_s: Array, sb: Array, lo_k: Array, hi_k: Array, w: Array, W: Array, n_u: int,
    rows_per_step: int, max_iter: int, C: Array, dinv: Array, idx: Array, held: Array, rhs: Array, zt: Array, dv: Array,
    lam: Array,
) -> tuple[int, int]:  # pragma: no cover - compiled
    """The primal active-set method on the moves alone while no soft row is held and there is no rate row: the
    soft rows' values then equal their rows' (`s = A_s z + sb`, no penalty), the objective is `1/2 z'Hz + qz'z` and
    the minimiser with the held bounds fixed is the free block's, `H_FF z_F = -(q_F + H_FA z_A)` (a Cholesky factor of
    the free moves, `nf` of them, updated as moves join and leave: cheaper than the range space's of the held bounds
    when most are held). A soft row's value reaching its limit hands over (returns 2) at that point with the row held
    (`W`), to `active_set_qp`; the start hands over at once if a row's value is beyond its limit. Returns
    `(iterations, status)`: 1 the minimiser (`lam` the held bounds' multipliers), 2 handed over, 0 at the cap or not
    positive definite.
    """
    nz = H.shape[0]
    ns = sb.shape[0]
    rps = max(rows_per_step, 1)
    nf = 0
    na = 0
    for i in range(nz):
        if W[i] != 0:
            w[i] = lo_k[i] if W[i] < 0 else hi_k[i]
            held[na] = i
            na += 1
    for r in range(ns):  # every soft row's value its row's, within its limits
        acc = _soft_row(A_s, r, w, sb[r], n_u, rps, nz)
        if acc < lo_k[nz + r] or acc > hi_k[nz + r]:
            return 0, 2
        w[nz + r] = acc
    for i in range(nz):
        if W[i] == 0:
            if not _free_join(H, i, C, dinv, idx, nf, rhs):
                return 0, 0
            nf += 1
    for it in range(max_iter):
        for f in range(nf):  # the free block's minimiser with the held moves at their bounds
            i = idx[f]
            acc = -qz[i]
            for a in range(na):
                acc -= H[i, held[a]] * w[held[a]]
            rhs[f] = acc
        _chol_solve_vec(C, dinv, nf, rhs, dv)
        z_max = 0.0
        for i in range(nz):
            zt[i] = w[i]
        for f in range(nf):
            zt[idx[f]] = dv[f]
        for i in range(nz):
            dv[i] = zt[i] - w[i]
            z_max = max(z_max, abs(zt[i]), abs(w[i]))
        alpha = 1.0
        block = -1
        side = 0
        ad_tol = STEP_TOL * z_max
        for f in range(nf):
            i = idx[f]
            d = dv[i]
            if d > ad_tol and w[i] + d > hi_k[i]:
                t = max((hi_k[i] - w[i]) / d, 0.0)
                if t < alpha:
                    alpha, block, side = t, i, 1
            elif d < -ad_tol and w[i] + d < lo_k[i]:
                t = max((lo_k[i] - w[i]) / d, 0.0)
                if t < alpha:
                    alpha, block, side = t, i, -1
        for r in range(ns):  # a soft row's value, linear along the step
            ad = _soft_row(A_s, r, dv, 0.0, n_u, rps, nz)
            v = w[nz + r]
            if ad > 0.0 and v + ad > hi_k[nz + r]:
                t = max((hi_k[nz + r] - v) / ad, 0.0)
                if t < alpha:
                    alpha, block, side = t, nz + r, 1
            elif ad < 0.0 and v + ad < lo_k[nz + r]:
                t = max((lo_k[nz + r] - v) / ad, 0.0)
                if t < alpha:
                    alpha, block, side = t, nz + r, -1
        if block >= 0:
            for i in range(nz):
                w[i] += alpha * dv[i]
            for r in range(ns):
                w[nz + r] = _soft_row(A_s, r, w, sb[r], n_u, rps, nz)
            w[block] = hi_k[block] if side > 0 else lo_k[block]
            W[block] = side
            if block >= nz:  # a soft row met: held, and on to the range space
                return it + 1, 2
            for f in range(nf):
                if idx[f] == block:
                    _chol_drop(C, dinv, idx, nf, f)
                    break
            nf -= 1
            held[na] = block
            na += 1
            continue
        for i in range(nz):
            w[i] = zt[i]
        for r in range(ns):
            w[nz + r] = _soft_row(A_s, r, w, sb[r], n_u, rps, nz)
        worst = 0.0
        aw = -1
        for a in range(na):
            j = held[a]
            g = qz[j]
            gs = 0.0
            for i in range(nz):
                g += H[j, i] * w[i]
                gs += abs(H[j, i]) * (abs(w[i]) + abs(zu[i]))
            lam[j] = g
            lk = g if W[j] < 0 else -g
            rel = lk / (gs + 1e-300)
            if rel < -MU_TOL and rel < worst:
                worst, aw = rel, a
        if aw < 0:
            return it + 1, 1
        j = held[aw]
        W[j] = 0
        lam[j] = 0.0
        for a in range(aw, na - 1):
            held[a] = held[a + 1]
        na -= 1
        if not _free_join(H, j, C, dinv, idx, nf, rhs):
            return it + 1, 0
        nf += 1
    return max_iter, 0


@njit(fastmath=_FAST, cache=True)
def _feasible(w: Array, lo_k: Array, hi_k: Array, dp: Array, dm: Array, d_hi: Array) -> bool:  # pragma: no cover - compiled
    """Whether `w` meets every row."""
    for i in range(w.shape[0]):
        if not lo_k[i] <= w[i] <= hi_k[i]:
            return False
    for d in range(dp.shape[0]):
        if abs(w[dp[d]] - w[dm[d]]) > d_hi[d]:
            return False
    return True


@njit(fastmath=_FAST, cache=True)
def _project(w: Array, nz: int, lo_k: Array, hi_k: Array, dp: Array, dm: Array, d_hi: Array, A_s: Array,
             sb: Array, n_u: int, rows_per_step: int) -> None:  # fmt: skip  # pragma: no cover - compiled
    """Make `w` meet every row: each move clipped to its bounds, then knot after knot within its rate row of the one
    before (the rows run knot by knot; the interval is never empty: the knot before is within the force limit), then
    each soft row's variable the nearest to its row's value `A_s z + sb` within its limits (`sb = B_s x`; a row of
    knot `b` depends on the knots up to `b` only, `rows_per_step` rows a knot).
    """
    for i in range(nz):
        w[i] = min(max(w[i], lo_k[i]), hi_k[i])
    for d in range(dp.shape[0]):
        p, m = dp[d], dm[d]
        w[p] = min(max(w[p], max(lo_k[p], w[m] - d_hi[d])), min(hi_k[p], w[m] + d_hi[d]))
    rps = max(rows_per_step, 1)
    for r in range(A_s.shape[0]):
        w[nz + r] = min(max(_soft_row(A_s, r, w, sb[r], n_u, rps, nz), lo_k[nz + r]), hi_k[nz + r])


@njit(fastmath=_FAST, cache=True)
def _shift(w: Array, W: Array, nz: int, shift_index: Array, shift_weight: Array, n_u: int, rows_per_step: int,
           wp: Array, Wp: Array) -> None:  # fmt: skip  # pragma: no cover - compiled
    """The previous plan one step on (`ridelab.mpc.blocking.shift_map`): each knot its value there; the rows of the
    knots that fall on previous knots (their bounds, their soft rows, the rate rows between two such) their previous
    state, the others free."""
    nb = shift_index.shape[0]
    nw = w.shape[0]
    for i in range(nw):
        wp[i] = w[i]
    for i in range(W.shape[0]):
        Wp[i] = W[i]
        W[i] = 0
    for b in range(nb):
        i, f = shift_index[b], shift_weight[b]
        for a in range(n_u):
            if f == 0.0:
                w[b * n_u + a] = wp[i * n_u + a]
                W[b * n_u + a] = Wp[i * n_u + a]
            else:  # between two knots: held where both were held at the same bound
                w[b * n_u + a] = (1.0 - f) * wp[i * n_u + a] + f * wp[(i + 1) * n_u + a]
                if Wp[i * n_u + a] == Wp[(i + 1) * n_u + a]:
                    W[b * n_u + a] = Wp[i * n_u + a]
        for k in range(rows_per_step):
            r0, r1 = nz + i * rows_per_step + k, nz + min(i + 1, nb - 1) * rows_per_step + k
            if f == 0.0 or Wp[r0] == Wp[r1]:
                W[nz + b * rows_per_step + k] = Wp[r0]
        if W.shape[0] > nw and b > 0 and f == 0.0 and shift_weight[b - 1] == 0.0 and shift_index[b - 1] == i - 1:
            for a in range(n_u):
                W[nw + (b - 1) * n_u + a] = Wp[nw + (i - 1) * n_u + a]


@njit(fastmath=_FAST, cache=True)
def solve_compiled(
    Hw: Array, Mw: Array, Gw: Array, H: Array, F: Array, lo: Array, hi: Array, rate_step: float, dp: Array, dm: Array,
    d_hi: Array,
    A_s: Array, B_s: Array, c_lo: Array, c_hi: Array, shift_index: Array, shift_weight: Array, x: Array, u_prev: Array,
    w: Array, W: Array, n_u: int, rows_per_step: int, warm: bool, work: tuple[Any, ...],
) -> tuple[int, int, bool, bool]:  # pragma: no cover - compiled
    """The MPC problem's minimiser `w = [z; s]` (nw,) at the design state `x` (nx,) with the forces `u_prev` (n_u,)
    applied over the previous step (module doc), in place.

    `w` and `W` (nw + nd,) int8 hold the previous sample's solution and working set; `warm`: shift them one step
    (`ridelab.mpc.blocking.shift_map`) and start there, else start cold. `lo`, `hi` (nz,): the moves' bounds;
    `c_lo`, `c_hi` (ns,): the soft rows' limits. `work`: `solver_work` (after the call its `lo_k`, `hi_k` hold the
    variables' bounds at this sample, `lam` the rows' multipliers). Returns `(iterations, solved, converged,
    active)`: `solved` 1 if the QP ran (0: the unconstrained minimiser met every row), `active` whether a row is held.
    """
    C, rhs, zt, act, wu, MA, mu, dinv, lo_k, hi_k, wp, Wp, lam, dv, sb, held, qz = work
    nw = w.shape[0]
    nz = lo.shape[0]
    ns = c_lo.shape[0]
    nx = x.shape[0]
    for i in range(nz):
        lo_k[i], hi_k[i] = lo[i], hi[i]
    for i in range(n_u):  # the first move within rate_step of the force applied
        lo_k[i] = max(lo[i], u_prev[i] - rate_step)
        hi_k[i] = min(hi[i], u_prev[i] + rate_step)
    for r in range(ns):
        lo_k[nz + r], hi_k[nz + r] = c_lo[r], c_hi[r]
    for i in range(W.shape[0]):
        lam[i] = 0.0
    # the unconstrained minimiser w = Gw x: the solution when it meets every row (no soft row beyond its limits)
    for i in range(nw):
        acc = 0.0
        for j in range(nx):
            acc += Gw[i, j] * x[j]
        wu[i] = acc
    if _feasible(wu, lo_k, hi_k, dp, dm, d_hi):
        for i in range(nw):
            w[i] = wu[i]
        for i in range(W.shape[0]):
            W[i] = 0
        return 0, 0, True, False
    for r in range(ns):
        acc = 0.0
        for j in range(nx):
            acc += B_s[r, j] * x[j]
        sb[r] = acc
    if warm:
        _shift(w, W, nz, shift_index, shift_weight, n_u, rows_per_step, wp, Wp)
    else:
        for i in range(nw):
            w[i] = wu[i]
        for i in range(W.shape[0]):
            W[i] = 0
    _project(w, nz, lo_k, hi_k, dp, dm, d_hi, A_s, sb, n_u, rows_per_step)
    status = 2
    it = 0
    if dp.shape[0] == 0:  # no rate row: the moves' free block while no soft row is held (free_block_qp), where it is
        s_held = False  # the smaller factor (more moves held than free)
        n_held = 0
        for r in range(ns):
            s_held = s_held or W[nz + r] != 0
        for i in range(nz):
            n_held += W[i] != 0
        if not s_held and 2 * n_held > nz:
            for i in range(nz):
                acc = 0.0
                for j in range(nx):
                    acc += F[i, j] * x[j]
                qz[i] = acc
            it, status = free_block_qp(H, qz, wu, A_s, sb, lo_k, hi_k, w, W, n_u, rows_per_step, MAX_INNER, C, dinv, act,
                                       held, rhs, zt, dv, lam)  # fmt: skip
    ok = status == 1
    if status == 2:  # the range space, from where the free block handed over (or from the start)
        it2, ok = active_set_qp(Mw, wu, Hw, lo_k, hi_k, dp, dm, d_hi, w, W, MAX_INNER, C, dinv, act, MA, rhs, mu, zt, dv,
                                lam)  # fmt: skip
        it += it2
    for i in range(nz):  # (a move that reached its bound in a tie, by rounding beyond it: the bound is hard)
        w[i] = min(max(w[i], lo_k[i]), hi_k[i])
    active = False
    for i in range(W.shape[0]):
        active = active or W[i] != 0
    return it, 1, ok, active


@njit(cache=True)
def solver_work(nw: int, ns: int, nh: int) -> tuple[Any, ...]:  # pragma: no cover - compiled
    """The solver's work buffers (allocated once per loop) for `nw` variables, `ns` of them soft rows', `nh` rows."""
    return (np.zeros((nw, nw)), np.empty(nw), np.empty(nw), np.empty(nw, dtype=np.int64), np.empty(nw),
            np.zeros((nw, nw)), np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw),
            np.zeros(nh, dtype=np.int8), np.zeros(nh), np.empty(nw), np.empty(ns), np.empty(nw, dtype=np.int64),
            np.empty(nw))  # fmt: skip


@njit(fastmath=_FAST, cache=True)
def kkt_compiled(Hw: Array, Fw: Array, lo_k: Array, hi_k: Array, dp: Array, dm: Array, d_hi: Array, x: Array, w: Array,
                 W: Array, lam: Array, g: Array) -> float:  # fmt: skip  # pragma: no cover - compiled
    """The KKT residual of `w` with the solver's multipliers `lam` of the rows held (`W`), in the kernel, each entry
    relative to its own scale (the variables' units differ): the gradient `Hw w + Fw x` less `sum_W lam_r a_r` and a
    multiplier of the wrong sign relative to `|Fw x|_i + sum_j |Hw_ij w_j|` (a rate row: its two variables' sum),
    a row violated or held off its bound relative to its span; `lo_k`, `hi_k` the variables' bounds at the sample
    (the solver's), `g` (2 nw,) a work buffer (the residual's entries, then their scales).
    """
    nw, nx, nh = w.shape[0], x.shape[0], W.shape[0]
    res = g[:nw]
    g = g[nw:]
    for i in range(nw):
        q = 0.0
        for j in range(nx):
            q += Fw[i, j] * x[j]
        hz = 0.0
        sc = abs(q)
        for j in range(nw):
            hz += Hw[i, j] * w[j]
            sc += abs(Hw[i, j] * w[j])
        res[i] = q + hz
        g[i] = sc if sc > 0.0 else 1.0
    worst = 0.0
    for r in range(nh):
        if W[r] != 0:
            lk = lam[r] if W[r] < 0 else -lam[r]
            if r < nw:
                res[r] -= lam[r]
                worst = max(worst, max(0.0, -lk) / g[r])
            else:
                res[dp[r - nw]] -= lam[r]
                res[dm[r - nw]] += lam[r]
                worst = max(worst, max(0.0, -lk) / (g[dp[r - nw]] + g[dm[r - nw]]))
        v = _dot(r, nw, dp, dm, w)
        lb, ub = _bound(r, -1, nw, lo_k, hi_k, d_hi), _bound(r, 1, nw, lo_k, hi_k, d_hi)
        span = max(ub - lb, 1.0) if np.isfinite(ub - lb) else 1.0
        worst = max(worst, max(lb - v, v - ub, 0.0) / span)
        if W[r] != 0:
            worst = max(worst, abs(v - (lb if W[r] < 0 else ub)) / span)
    for i in range(nw):
        worst = max(worst, abs(res[i]) / g[i])
    return worst
