"""The compiled solver of the condensed MPC problem (numba): a primal active-set method for the box-constrained
QP with an outer loop over the violated soft rows, warm-started from the previous sample; its KKT residual.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)

_FAST = {"reassoc", "contract"}  # (as the kernel: sums reassociated; inf and NaN kept: the bounds may be infinite)
#: Inner (active-set) iterations per QP and outer (penalty set) iterations per sample before giving up.
MAX_INNER = 200
MAX_OUTER = 30
#: The factored block (held or free) is switched for the other when it is larger by more than this many variables.
SWITCH_MARGIN = 4
#: A penalty row counts as violated beyond this share of its limit's scale (keeps rows at zero violation in place).
SOFT_TOL = 1e-12


# ----------------------------------------------------------------------------------------------------------------------
# the compiled solver


@njit(fastmath=_FAST, cache=True)
def _chol_rows(M: Array, idx: Array, start: int, n: int, C: Array, dinv: Array) -> bool:  # pragma: no cover - compiled
    """Rows `start..n-1` of the Cholesky factor `C C' = M[idx[:n], idx[:n]]` (rows before `start` already
    there: `start = 0` factors it whole, `start = n - 1` appends one variable), `dinv` the reciprocal diagonal;
    False if not positive definite.
    """
    for a in range(start, n):
        ia = idx[a]
        for b in range(a + 1):
            acc = M[ia, idx[b]]
            for q in range(b):
                acc -= C[a, q] * C[b, q]
            if a == b:
                if acc <= 0.0:
                    return False
                d = np.sqrt(acc)
                C[a, a] = d
                dinv[a] = 1.0 / d
            else:
                C[a, b] = acc * dinv[b]
    return True


@njit(fastmath=_FAST, cache=True)
def _chol_delete(C: Array, dinv: Array, idx: Array, n: int, p: int) -> None:  # pragma: no cover - compiled
    """Remove variable `p` of `n` from the factor `C C' = M[idx, idx]` and from `idx`: its row dropped, the
    rows below it made triangular again by Givens rotations of column pairs `(k, k+1)`, `k = p..n-2` (orthogonal:
    the product is kept, the diagonal stays positive).
    """
    for i in range(p, n - 1):  # the rows below p move up by one (each keeps its n columns)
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
def _chol_solve_vec(C: Array, dinv: Array, nf: int, b: Array, x: Array) -> None:  # pragma: no cover - compiled
    """`x = (C C')^-1 b` on the first `nf` entries (`C`, `dinv` from `_chol_rows`)."""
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
def _transfer(src: Array, n_src: int, p: int, dst: Array, n_dst: int, factored: int, M: Array, C: Array,
              dinv: Array) -> bool:  # fmt: skip  # pragma: no cover - compiled
    """Move the variable at position `p` of the block `src` (`n_src` long) to the end of `dst`, keeping the
    factor of the block it is of: `factored` 1 (`src`'s: its row deleted) or 2 (`dst`'s, of `M`: a row
    appended). False if the appended factor is not positive definite.
    """
    j = src[p]
    if factored == 1:
        _chol_delete(C, dinv, src, n_src, p)
    else:
        for i in range(p, n_src - 1):
            src[i] = src[i + 1]
    dst[n_dst] = j
    return factored != 2 or _chol_rows(M, dst, n_dst, n_dst + 1, C, dinv)


@njit(fastmath=_FAST, cache=True)
def box_qp(
    Hm: Array, qv: Array, lo: Array, hi: Array, z: Array, W: Array, max_iter: int, C: Array, rhs: Array, zt: Array,
    idx: Array, Hinv: Array, zu: Array, use_inverse: bool, idx_a: Array, mu: Array, dinv: Array,
) -> tuple[int, bool]:  # pragma: no cover - compiled
    """Minimise `1/2 z'Hz + q'z` over `lo <= z <= hi` by the primal active-set method from the feasible `z` with
    the working set `W` (int8: -1 held at `lo`, +1 at `hi`, 0 free; `z` is set to the bounds held).

    Each iteration minimises over the free entries with the held ones `A` fixed, steps to that minimiser as far as
    the bounds allow (holding the first bound met), and at a minimiser drops the held bound whose multiplier has the
    wrong sign (most negative first). The minimiser with `A` held: with `use_inverse` (`Hinv = H^-1` and the
    unconstrained minimiser `zu = -H^-1 q` given) and no more bounds held than free, by the Schur complement of the
    held block, `mu = (Hinv_AA)^-1 (z_A - zu_A)`, `z = zu + Hinv_:A mu`, the gradient on the held ones
    `g_A = mu` (a Cholesky factor of the held block); else by the free block `H_FF z_F = -(q_F + H_FA z_A)` (a
    Cholesky factor of the free block). The factor is made once per call and then updated as the sets change: a
    variable joining its block appends a row, one leaving it is deleted by Givens rotations (`O(n^2)` each); the
    blocks keep the order in which their variables joined. The other block is factored afresh when it becomes the
    smaller by more than `SWITCH_MARGIN`. Returns `(iterations, converged)`; `z` and `W` in place.
    """
    n = z.shape[0]
    nf = 0
    na = 0
    for i in range(n):
        if W[i] < 0:
            z[i] = lo[i]
        elif W[i] > 0:
            z[i] = hi[i]
        else:
            z[i] = min(max(z[i], lo[i]), hi[i])
        if W[i] == 0:
            idx[nf] = i
            nf += 1
        else:
            idx_a[na] = i
            na += 1
    q_max = h_max = z_max = 0.0
    for i in range(n):  # (|H_ij| <= max H_ii: H is positive definite)
        q_max, h_max, z_max = max(q_max, abs(qv[i])), max(h_max, Hm[i, i]), max(z_max, abs(z[i]))
    tol = 1e-12 * (q_max + n * h_max * z_max) + 1e-300
    schur = use_inverse and na <= nf
    fresh = True  # the factor of the chosen block is to be made
    for it in range(max_iter):
        if use_inverse and not fresh and ((schur and na > nf + SWITCH_MARGIN) or (not schur and nf > na + SWITCH_MARGIN)):
            schur = not schur
            fresh = True
        if fresh:
            if schur:
                if na > 0 and not _chol_rows(Hinv, idx_a, 0, na, C, dinv):
                    return it + 1, False
            elif nf > 0 and not _chol_rows(Hm, idx, 0, nf, C, dinv):
                return it + 1, False
            fresh = False
        if schur:
            for a in range(na):
                rhs[a] = z[idx_a[a]] - zu[idx_a[a]]
            _chol_solve_vec(C, dinv, na, rhs, mu)
            for f in range(nf):
                i = idx[f]
                acc = zu[i]
                for a in range(na):
                    acc += Hinv[i, idx_a[a]] * mu[a]
                zt[f] = acc
        else:
            for f in range(nf):
                i = idx[f]
                acc = -qv[i]
                for a in range(na):
                    acc -= Hm[i, idx_a[a]] * z[idx_a[a]]
                rhs[f] = acc
            _chol_solve_vec(C, dinv, nf, rhs, zt)
        alpha = 1.0
        block = -1
        side = 0
        for f in range(nf):
            i = idx[f]
            d = zt[f] - z[i]
            if d > 0.0 and z[i] + d > hi[i]:
                t = (hi[i] - z[i]) / d
                if t < alpha:
                    alpha, block, side = t, f, 1
            elif d < 0.0 and z[i] + d < lo[i]:
                t = (lo[i] - z[i]) / d
                if t < alpha:
                    alpha, block, side = t, f, -1
        for f in range(nf):
            i = idx[f]
            z[i] += alpha * (zt[f] - z[i])
        if block >= 0:  # hold the bound met: the variable leaves the free block for the held one
            j = idx[block]
            W[j] = side
            z[j] = hi[j] if side > 0 else lo[j]
            ok = _transfer(idx, nf, block, idx_a, na, 2 if schur else 1, Hinv, C, dinv)
            nf -= 1
            na += 1
            if not ok:
                return it + 1, False
            continue
        worst = -tol
        aw = -1
        for a in range(na):
            j = idx_a[a]
            if schur:
                g = mu[a]
            else:
                g = qv[j]
                for i in range(n):
                    g += Hm[j, i] * z[i]
            lam = g if W[j] < 0 else -g  # the multiplier of the held bound (>= 0 at the optimum)
            if lam < worst:
                worst, aw = lam, a
        if aw < 0:
            return it + 1, True
        W[idx_a[aw]] = 0  # free the bound: the variable leaves the held block for the free one
        ok = _transfer(idx_a, na, aw, idx, nf, 1 if schur else 2, Hm, C, dinv)
        na -= 1
        nf += 1
        if not ok:
            return it + 1, False
    return max_iter, False


@njit(fastmath=_FAST, cache=True)
def _rows(A_s: Array, z: Array, b_lo: Array, b_hi: Array, reach: Array, n_u: int, rows_per_step: int,
          sr: Array) -> bool:  # fmt: skip  # pragma: no cover - compiled
    """`sr`: each soft row's signed excess `s - b_hi` above, `s - b_lo` below, else 0, with `s = A_s z` (a row
    of predicted step `j` (1-based) depends on the first `j` moves only: `A_s` is block lower triangular). A row
    whose limits lie beyond its `reach` (the largest `|A_s z|` the bounds allow) is within them: not summed.
    Returns whether any row is beyond a limit.
    """
    any_out = False
    for r in range(b_lo.shape[0]):
        if b_hi[r] >= reach[r] and b_lo[r] <= -reach[r]:
            sr[r] = 0.0
            continue
        m = (r // rows_per_step + 1) * n_u
        acc = 0.0
        for j in range(m):
            acc += A_s[r, j] * z[j]
        e = acc - b_hi[r] if acc > b_hi[r] else (acc - b_lo[r] if acc < b_lo[r] else 0.0)
        sr[r] = e
        any_out = any_out or e != 0.0
    return any_out


@njit(fastmath=_FAST, cache=True)
def solve_compiled(
    H: Array, Hinv: Array, F: Array, G: Array, lo: Array, hi: Array, A_s: Array, B_s: Array, c_lo: Array, c_hi: Array,
    rho: Array, reach: Array, x: Array, z: Array, W: Array, V: Array, n_u: int, rows_per_step: int, warm: bool,
    work: tuple[Any, ...],
) -> tuple[int, int, bool, bool]:  # pragma: no cover - compiled
    """The MPC problem's minimiser `z` (nz,) at the design state `x` (nx,) (module doc), in place.

    `z` (nz,), `W` (nz,) int8 and `V` (ns,) int8 (+1 above its upper limit, -1 below its lower, 0 within) hold
    the previous sample's solution, working set and penalised soft rows; `warm`: shift them one step (the last move
    repeated) and start there, else start cold. `work`: `solver_work` (its `sr` holds the soft rows' signed
    excess at the solution after the call). Returns `(inner iterations, outer iterations, converged, active)` with
    `active` whether any constraint shaped the solution (a bound held or a soft row penalised).
    """
    Hv, qv, b_lo, b_hi, C, rhs, zt, idx, zu, sr, idx_a, mu, q_pen, dinv = work
    nz = z.shape[0]
    ns = c_lo.shape[0]
    nx = x.shape[0]
    # the unconstrained minimiser U = G x: the solution when it is feasible and violates no soft row
    feasible = True
    for i in range(nz):
        acc = 0.0
        for j in range(nx):
            acc += G[i, j] * x[j]
        zu[i] = acc
        feasible = feasible and lo[i] <= acc <= hi[i]
    for i in range(ns):  # the rows' room for A U: c - B x
        acc = 0.0
        for j in range(nx):
            acc += B_s[i, j] * x[j]
        b_lo[i] = c_lo[i] - acc
        b_hi[i] = c_hi[i] - acc
    if feasible and ns > 0:
        feasible = not _rows(A_s, zu, b_lo, b_hi, reach, n_u, rows_per_step, sr)
    if feasible:
        for i in range(nz):
            z[i] = zu[i]
            W[i] = 0
        for i in range(ns):
            V[i] = 0
            sr[i] = 0.0
        return 0, 0, True, False
    for i in range(nz):
        acc = 0.0
        for j in range(nx):
            acc += F[i, j] * x[j]
        qv[i] = acc
    if warm:  # shift by one move (the last one repeated), the sets with it
        for i in range(nz - n_u):
            z[i] = z[i + n_u]
            W[i] = W[i + n_u]
        for i in range(ns - rows_per_step):
            V[i] = V[i + rows_per_step]
    else:
        for i in range(nz):
            z[i] = zu[i]
            W[i] = 0
        for i in range(ns):
            V[i] = 0
    inner = 0
    converged = False
    outer = 0
    scale_b = 0.0
    for i in range(ns):
        scale_b = max(scale_b, abs(b_lo[i]) if np.isfinite(b_lo[i]) else 0.0, abs(b_hi[i]) if np.isfinite(b_hi[i]) else 0.0)
    while outer < MAX_OUTER:
        outer += 1
        penalised = False
        for r in range(ns):
            penalised = penalised or V[r] != 0
        if penalised:  # the penalised rows: H + rho a a', q - rho b a (b the limit's room on its side)
            for i in range(nz):
                q_pen[i] = qv[i]
                for j in range(nz):
                    Hv[i, j] = H[i, j]
            for r in range(ns):
                if V[r] != 0:
                    w = rho[r]
                    b = b_hi[r] if V[r] > 0 else b_lo[r]
                    for i in range(nz):
                        wa = w * A_s[r, i]
                        q_pen[i] -= wa * b
                        for j in range(nz):
                            Hv[i, j] += wa * A_s[r, j]
            # (`not penalised`, not a literal: one compiled box_qp for both calls)
            it, ok = box_qp(Hv, q_pen, lo, hi, z, W, MAX_INNER, C, rhs, zt, idx, Hinv, zu, not penalised, idx_a, mu, dinv)
        else:
            it, ok = box_qp(H, qv, lo, hi, z, W, MAX_INNER, C, rhs, zt, idx, Hinv, zu, not penalised, idx_a, mu, dinv)
        inner += it
        changed = False
        if ns > 0:
            _rows(A_s, z, b_lo, b_hi, reach, n_u, rows_per_step, sr)
            tol = SOFT_TOL * scale_b
            for r in range(ns):
                e = sr[r]
                if e > 0.0:
                    v = 1
                elif e < 0.0:
                    v = -1
                else:  # within its limits: a penalised row stays so while at its limit (to rounding)
                    v = 0
                    if V[r] != 0:
                        m = (r // rows_per_step + 1) * n_u
                        acc = 0.0
                        for j in range(m):
                            acc += A_s[r, j] * z[j]
                        gap = acc - b_hi[r] if V[r] > 0 else b_lo[r] - acc
                        v = V[r] if gap > -tol else 0
                if v != V[r]:
                    changed = True
                    V[r] = v
        if not changed and ok:
            converged = True
            break
    active = False
    for i in range(nz):
        active = active or W[i] != 0
    for r in range(ns):
        active = active or V[r] != 0
    return inner, outer, converged, active


@njit(cache=True)
def solver_work(nz: int, ns: int) -> tuple[Any, ...]:  # pragma: no cover - compiled
    """The solver's work buffers (allocated once per loop)."""
    return (np.empty((nz, nz)), np.empty(nz), np.empty(ns), np.empty(ns), np.empty((nz, nz)), np.empty(nz), np.empty(nz),
            np.empty(nz, dtype=np.int64), np.empty(nz), np.zeros(ns), np.empty(nz, dtype=np.int64), np.empty(nz),
            np.empty(nz), np.empty(nz))  # fmt: skip


@njit(fastmath=_FAST, cache=True)
def kkt_compiled(H: Array, F: Array, lo: Array, hi: Array, A_s: Array, rho: Array, x: Array, z: Array, sr: Array,
                 g: Array) -> float:  # fmt: skip  # pragma: no cover - compiled
    """`kkt_residual` in the kernel, with the soft rows' signed excess `sr` at `z` given
    (`MpcProblem.excess`; the solver leaves it in its work buffer); `g` (nz,): a work buffer for the gradient.
    """
    nz, ns, nx = z.shape[0], sr.shape[0], x.shape[0]
    q_max = 0.0
    hz_max = 0.0
    for i in range(nz):
        q = 0.0
        for j in range(nx):
            q += F[i, j] * x[j]
        hz = 0.0
        for j in range(nz):
            hz += H[i, j] * z[j]
        g[i] = q + hz
        q_max = max(q_max, abs(q))
        hz_max = max(hz_max, abs(hz))
    for r in range(ns):
        if sr[r] != 0.0:
            w = rho[r] * sr[r]
            for i in range(nz):
                g[i] += w * A_s[r, i]
    scale = q_max + hz_max
    if scale == 0.0:
        scale = 1.0
    worst = 0.0
    for i in range(nz):
        span = max(abs(hi[i] - lo[i]), 1.0) if np.isfinite(hi[i] - lo[i]) else 1.0
        if z[i] < lo[i] or z[i] > hi[i]:
            worst = max(worst, max(lo[i] - z[i], z[i] - hi[i]) / span)
        if abs(z[i] - lo[i]) <= 1e-12:
            res = max(0.0, -g[i])
        elif abs(z[i] - hi[i]) <= 1e-12:
            res = max(0.0, g[i])
        else:
            res = abs(g[i])
        worst = max(worst, res / scale)
    return worst
