"""Constrained model predictive control: the sampled LQ cost over a horizon, the force limit hard, the suspension
travel and the tyre load soft (`mpc_problem`, `solve`, `kkt_residual`).

At each sample `t_k` the controller minimises, over the next `N` moves `U = [u_0; ...; u_{N-1}]` held over one step
each (ZOH), the sampled LQ cost of `ridelab.control.dlqr` with the DARE solution `P` as terminal cost

```text
J(U) = sum_{j<N} [x_j; u_j]' Md [x_j; u_j] + x_N' P x_N,   x_{j+1} = Ad x_j + Bd u_j,   x_0 = x(k|k)
```

subject to `lo <= u_j <= hi` (the force limit, hard), and applies `u_0`. Condensed (the states eliminated,
`X = Sx x_0 + Su U`):

```text
J / 2 = 1/2 U' H U + (F x_0)' U + const,   H = Su' Qb Su + Rb + Su' Nb + Nb' Su,   F = Su' Qb Sx + Nb' Sx
```

with `Qb = blkdiag(Qd, ..., Qd, P)`, `Rb = blkdiag(Rd)` and `Nb` the `Nd` blocks coupling `x_j` and `u_j`. Without an
active constraint the minimiser is `U = -H^-1 F x_0` and its first move is the dLQR law `u_0 = -K x_0` exactly (the
DARE terminal cost makes the tail of the horizon infinite; tested to 1e-9).

Soft rows `c_lo <= a_i' U + b_i' x_0 <= c_hi` (a predicted suspension deflection within `travel_limit` either way, a
predicted tyre load `F_static - kt t >= 0`, at steps `j = 1..N`) enter as the exact quadratic penalty of their
excess `e`, `1/2 rho_i e^2`: the problem stays a box QP on a piecewise quadratic. With `soft_penalty = s` a violation
as large as its limit costs `s` times the sampled cost of holding a force equal to the corner's static load over one
step (`soft_weights`).

The solver (`solve_compiled`, compiled, called every sample by `ridelab.kernel.plant_loop`): the unconstrained
minimiser if it is feasible and violates no soft row (most samples); else Newton's method on the piecewise quadratic
(the violated rows' penalties added, `V`) around a primal active-set method for the box (the bounds held, `W`), both
warm-started from the previous sample's sets shifted by one step; the Cholesky factor of the smaller block (held or
free) is updated as the working set changes. The result satisfies the KKT conditions of the whole problem to
rounding (`kkt_residual`) unless an iteration cap is reached (counted). The method and what it measures:
`docs/explanation/mpc.md` (the site's "Predictive control and its solver").

References: J. B. Rawlings, D. Q. Mayne, M. M. Diehl, *Model Predictive Control: Theory, Computation, and Design*,
2nd ed., 2017, ch. 1-2 (condensing, terminal cost); J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed.,
2006, sec. 16.5 (primal active-set method); E. C. Kerrigan, J. M. Maciejowski, *Soft constraints and exact penalty
functions in MPC*, 2000.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ridelab.kernel_records import MpcArrays
from ridelab.models.statespace import Array

__all__ = [
    "SoftRow", "MpcProblem", "prediction", "condense", "mpc_problem", "soft_weights", "Solution", "solve",
    "kkt_residual",
]

_FAST = {"reassoc", "contract"}  # (as the kernel: sums reassociated; inf and NaN kept: the bounds may be infinite)
#: Inner (active-set) iterations per QP and outer (penalty set) iterations per sample before giving up.
MAX_INNER = 200
MAX_OUTER = 30
#: The factored block (held or free) is switched for the other when it is larger by more than this many variables.
SWITCH_MARGIN = 4
#: A penalty row counts as violated beyond this share of its limit's scale (keeps rows at zero violation in place).
SOFT_TOL = 1e-12


@dataclass(frozen=True)
class SoftRow:
    """One kind of soft constraint row, repeated at every predicted step `j = 1..N`: `lower <= y <= upper`.

    Parameters
    ----------
    output : str
        The design model's output `y` (a suspension or a tyre deflection) [m].
    lower : float
        Its lower limit [m] (`-inf`: none).
    upper : float
        Its upper limit [m] (`inf`: none).
    weight : float
        `rho` of the penalty `1/2 rho e^2`, `e` the excess beyond a limit [cost per m^2].
    label : str
        What it stands for (`travel_front`, `tyre_load_rear`).
    """

    output: str
    lower: float
    upper: float
    weight: float
    label: str


@dataclass(frozen=True)
class MpcProblem:
    """The condensed QP of one MPC design (the module's equations).

    `nz = N n_u` moves, `nx` design states, `ns` soft rows.

    Parameters
    ----------
    horizon : int
        `N`, the prediction horizon [steps].
    n_u : int
        Forces per move.
    H : ndarray, shape (nz, nz)
        Hessian of `J / 2` [cost per N^2].
    Hinv : ndarray, shape (nz, nz)
        Its inverse.
    F : ndarray, shape (nz, nx)
        The linear term's map, `q = F x_0`.
    G : ndarray, shape (nz, nx)
        The unconstrained minimiser's map, `U = G x_0 = -H^-1 F x_0`.
    lo : ndarray, shape (nz,)
        The moves' lower bounds [N] (`-inf`: none).
    hi : ndarray, shape (nz,)
        The moves' upper bounds [N] (`inf`: none).
    A_soft : ndarray, shape (ns, nz)
        The soft rows on the moves: `c_lo <= A_soft U + B_soft x_0 <= c_hi`, step after step.
    B_soft : ndarray, shape (ns, nx)
        The soft rows on the state.
    c_lo : ndarray, shape (ns,)
        Their lower limits [m].
    c_hi : ndarray, shape (ns,)
        Their upper limits [m].
    rho : ndarray, shape (ns,)
        Their penalty weights [cost per m^2].
    rows_per_step : int
        Soft rows per predicted step.
    labels : tuple of str
        The soft rows' kinds (one step's).
    states : tuple of str
        The names of the design states `x_0`.
    P : ndarray, shape (nx, nx)
        The terminal cost, the DARE solution.
    """

    horizon: int
    n_u: int
    H: Array
    Hinv: Array
    F: Array
    G: Array
    lo: Array
    hi: Array
    A_soft: Array
    B_soft: Array
    c_lo: Array
    c_hi: Array
    rho: Array
    rows_per_step: int
    labels: tuple[str, ...]
    states: tuple[str, ...]
    P: Array

    @property
    def gain(self) -> Array:
        """The unconstrained law's gain `K`, shape (n_u, nx): `u_0 = -K x_0`."""
        return np.asarray(-self.G[: self.n_u])

    @property
    def constrained(self) -> bool:
        """Whether any bound is finite or any soft row exists (else the law is `-K x` exactly)."""
        return bool(np.isfinite(self.lo).any() or np.isfinite(self.hi).any() or self.c_lo.size > 0)

    @property
    def reach(self) -> Array:
        """Each soft row's largest `|A_soft U|` within the bounds, shape (ns,): `sum_j |A_rj| max(|lo_j|, |hi_j|)`
        (`inf` with an unbounded move); a row whose limits lie beyond it is never violated by the moves.
        """
        m = np.maximum(np.abs(self.lo), np.abs(self.hi))
        with np.errstate(invalid="ignore"):
            r = np.where(np.abs(self.A_soft) > 0, np.abs(self.A_soft) * m, 0.0).sum(axis=1)
        return np.asarray(r, dtype=float)

    def excess(self, U: Array, x0: Array) -> Array:
        """Each soft row's signed excess beyond its limits, shape (ns,): `y - c_hi` above, `y - c_lo` below, else 0.

        Parameters
        ----------
        U : ndarray, shape (nz,)
            The moves [N].
        x0 : ndarray, shape (nx,)
            The design state.

        Returns
        -------
        ndarray, shape (ns,)
            The excess [m].
        """
        y = self.A_soft @ U + self.B_soft @ x0
        return np.where(y > self.c_hi, y - self.c_hi, np.where(y < self.c_lo, y - self.c_lo, 0.0))

    def cost(self, U: Array, x0: Array) -> float:
        """The objective the solver minimises, without its constant: `1/2 U'HU + (F x0)'U` plus the soft rows' penalties.

        Parameters
        ----------
        U : ndarray, shape (nz,)
            The moves [N].
        x0 : ndarray, shape (nx,)
            The design state.

        Returns
        -------
        float
            Half the LQ cost over the horizon, up to a constant [cost].
        """
        v = self.excess(U, x0)
        return float(0.5 * U @ self.H @ U + (self.F @ x0) @ U + 0.5 * np.sum(self.rho * v * v))


def prediction(Ad: Array, Bd: Array, horizon: int) -> tuple[Array, Array]:
    """The prediction `X = Sx x_0 + Su U` of the states `X = [x_0; ...; x_N]`.

    Parameters
    ----------
    Ad : ndarray, shape (n, n)
        The sampled model's transition.
    Bd : ndarray, shape (n, m)
        Its input matrix (the force held over the step).
    horizon : int
        `N` [steps].

    Returns
    -------
    Sx : ndarray, shape ((N+1) n, n)
        The free response.
    Su : ndarray, shape ((N+1) n, N m)
        The forced response.
    """
    n, m = Bd.shape
    Sx = np.zeros(((horizon + 1) * n, n))
    Su = np.zeros(((horizon + 1) * n, horizon * m))
    Ak = np.eye(n)
    for j in range(horizon + 1):
        Sx[j * n : (j + 1) * n] = Ak
        Ak = Ad @ Ak
    for j in range(1, horizon + 1):  # x_j = Ad x_{j-1} + Bd u_{j-1}
        Su[j * n : (j + 1) * n] = Ad @ Su[(j - 1) * n : j * n]
        Su[j * n : (j + 1) * n, (j - 1) * m : j * m] += Bd
    return Sx, Su


def condense(Ad: Array, Bd: Array, Qd: Array, Nd: Array, Rd: Array, P: Array, horizon: int) -> tuple[Array, Array]:
    """The condensed cost's `H` and `F` (the module's equations).

    Parameters
    ----------
    Ad : ndarray, shape (n, n)
        The sampled model's transition.
    Bd : ndarray, shape (n, m)
        Its input matrix.
    Qd : ndarray, shape (n, n)
        The sampled cost's state weight.
    Nd : ndarray, shape (n, m)
        Its cross weight.
    Rd : ndarray, shape (m, m)
        Its force weight.
    P : ndarray, shape (n, n)
        The terminal cost (the DARE solution).
    horizon : int
        `N` [steps], at least 1.

    Returns
    -------
    H : ndarray, shape (N m, N m)
        The Hessian of `J / 2`.
    F : ndarray, shape (N m, n)
        The linear term's map.

    Raises
    ------
    ValueError
        If `horizon < 1`.

    Examples
    --------
    A horizon of one step is the Riccati step: the first move is the dLQR gain.

    >>> import numpy as np
    >>> from ridelab.control import discrete_lqr_gain
    >>> A, B, Q, R, N0 = np.array([[1.2]]), np.array([[0.5]]), np.array([[2.0]]), np.array([[0.3]]), np.zeros((1, 1))
    >>> K, P = discrete_lqr_gain(A, B, Q, R, N0)
    >>> H, F = condense(A, B, Q, N0, R, P, 1)
    >>> bool(np.isclose(F[0, 0] / H[0, 0], K[0, 0]))
    True
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 step, got {horizon}")
    n, m = Bd.shape
    Sx, Su = prediction(Ad, Bd, horizon)
    Qb = np.zeros(((horizon + 1) * n,) * 2)
    Nb = np.zeros(((horizon + 1) * n, horizon * m))
    Rb = np.zeros((horizon * m,) * 2)
    for j in range(horizon):
        Qb[j * n : (j + 1) * n, j * n : (j + 1) * n] = Qd
        Nb[j * n : (j + 1) * n, j * m : (j + 1) * m] = Nd
        Rb[j * m : (j + 1) * m, j * m : (j + 1) * m] = Rd
    Qb[horizon * n :, horizon * n :] = P
    SQ = Su.T @ Qb
    H = SQ @ Su + Rb + Su.T @ Nb + Nb.T @ Su
    F = SQ @ Sx + Nb.T @ Sx
    return 0.5 * (H + H.T), F


def mpc_problem(
    Ad: Array, Bd: Array, Qd: Array, Nd: Array, Rd: Array, P: Array, horizon: int, force_limit: float,
    C_out: Array, soft: tuple[SoftRow, ...], outputs: tuple[str, ...], states: tuple[str, ...],
) -> MpcProblem:  # fmt: skip
    """The condensed problem of a design model with its sampled cost and the DARE solution as terminal cost.

    Parameters
    ----------
    Ad : ndarray, shape (n, n)
        The sampled model's state transition, as for `condense`.
    Bd : ndarray, shape (n, m)
        Its force columns.
    Qd : ndarray, shape (n, n)
        The sampled cost's state weight.
    Nd : ndarray, shape (n, m)
        Its cross weight.
    Rd : ndarray, shape (m, m)
        Its force weight.
    P : ndarray, shape (n, n)
        The terminal cost (the DARE's solution).
    horizon : int
        `N` [steps], at least 1.
    force_limit : float
        `|u| <= force_limit` on every move [N] (`inf`: none).
    C_out : ndarray, shape (n_out, nx)
        The design model's outputs that the soft rows name (`outputs`), without force feed-through.
    soft : tuple of SoftRow
        The soft rows of one predicted step.
    outputs : tuple of str
        The names of the rows of `C_out`.
    states : tuple of str
        The design states' names.

    Returns
    -------
    MpcProblem
        The condensed problem with its bounds and soft rows.
    """
    H, F = condense(Ad, Bd, Qd, Nd, Rd, P, horizon)
    n, m = Bd.shape
    Sx, Su = prediction(Ad, Bd, horizon)
    nz = horizon * m
    rows_a, rows_b, c_lo, c_hi, rho = [], [], [], [], []
    for j in range(1, horizon + 1):
        Sxj, Suj = Sx[j * n : (j + 1) * n], Su[j * n : (j + 1) * n]
        for s in soft:
            c = C_out[outputs.index(s.output)]
            rows_a.append(c @ Suj)
            rows_b.append(c @ Sxj)
            c_lo.append(s.lower)
            c_hi.append(s.upper)
            rho.append(s.weight)
    Hinv = np.linalg.inv(H)
    lim = float(force_limit)
    return MpcProblem(
        horizon=horizon, n_u=m, H=H, Hinv=Hinv, F=F, G=-Hinv @ F, lo=np.full(nz, -lim), hi=np.full(nz, lim),
        A_soft=np.array(rows_a).reshape(-1, nz), B_soft=np.array(rows_b).reshape(-1, n), c_lo=np.array(c_lo, dtype=float),
        c_hi=np.array(c_hi, dtype=float),
        rho=np.array(rho, dtype=float), rows_per_step=len(soft), labels=tuple(s.label for s in soft), states=states, P=P,
    )  # fmt: skip


def soft_weights(Rd: Array, static_load: float, limit: float, soft_penalty: float) -> float:
    """The penalty weight `rho` of a soft row.

    A violation as large as `limit` costs `soft_penalty` times the sampled cost of holding a force equal to
    `static_load` over one step, `rho limit^2 / 2 = s r F_static^2` with `r` the mean of `diag(Rd)` (the objective is
    half the cost `J`).

    Parameters
    ----------
    Rd : ndarray, shape (m, m)
        The sampled cost's force weight [1/N^2].
    static_load : float
        The corner's static tyre load [N].
    limit : float
        The row's limit [m].
    soft_penalty : float
        `s`, dimensionless.

    Returns
    -------
    float
        `rho` [cost per m^2].
    """
    r = float(np.mean(np.diag(Rd)))
    return 2.0 * soft_penalty * r * (static_load / limit) ** 2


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
            it, ok = box_qp(Hv, q_pen, lo, hi, z, W, MAX_INNER, C, rhs, zt, idx, Hinv, zu, False, idx_a, mu, dinv)
        else:
            it, ok = box_qp(H, qv, lo, hi, z, W, MAX_INNER, C, rhs, zt, idx, Hinv, zu, True, idx_a, mu, dinv)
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


@dataclass(frozen=True)
class Solution:
    """One solve (`solve`).

    Parameters
    ----------
    z : ndarray, shape (nz,)
        The moves [N].
    W : ndarray of int8, shape (nz,)
        The working set: -1 held at the lower bound, +1 at the upper, 0 free.
    V : ndarray of int8, shape (ns,)
        The penalised soft rows: +1 above, -1 below, 0 within.
    inner : int
        Active-set iterations.
    outer : int
        Penalty-set (Newton) iterations.
    converged : bool
        Whether it stopped at a minimiser (not at an iteration cap).
    active : bool
        Whether a constraint shaped the moves.
    """

    z: Array
    W: Array
    V: Array
    inner: int
    outer: int
    converged: bool
    active: bool


def solve(problem: MpcProblem, x: Array, previous: Solution | None = None) -> Solution:
    """The MPC moves at the design state `x`: `solve_compiled`, warm from `previous` (shifted one step) or cold.

    Parameters
    ----------
    problem : MpcProblem
        The condensed problem.
    x : ndarray, shape (nx,)
        The design state.
    previous : Solution or None
        The previous sample's solution (a warm start), or None.

    Returns
    -------
    Solution
        The moves, the sets and the iterations.
    """
    p = problem
    nz, ns = p.H.shape[0], p.c_lo.shape[0]
    if previous is None:
        z, W, V = np.zeros(nz), np.zeros(nz, dtype=np.int8), np.zeros(ns, dtype=np.int8)
    else:
        z, W, V = previous.z.copy(), previous.W.copy(), previous.V.copy()
    inner, outer, ok, active = solve_compiled(
        p.H, p.Hinv, p.F, p.G, p.lo, p.hi, p.A_soft, p.B_soft, p.c_lo, p.c_hi, p.rho, p.reach,
        np.ascontiguousarray(x, dtype=float), z, W, V,
        p.n_u, p.rows_per_step, previous is not None, solver_work(nz, ns),
    )  # fmt: skip
    return Solution(z=z, W=W, V=V, inner=inner, outer=outer, converged=ok, active=active)


def kkt_residual(problem: MpcProblem, x: Array, z: Array) -> float:
    """The KKT residual of `z` for the problem at `x`, relative to `max |q| + max |H z|` (0 at the minimiser).

    The largest of `|g_i|` on a free move, `max(0, -g_i)` at its lower bound and `max(0, g_i)` at its upper, `g` the
    objective's gradient (the penalised soft rows in it); a bound violated counts too.

    Parameters
    ----------
    problem : MpcProblem
        The condensed problem.
    x : ndarray, shape (nx,)
        The design state.
    z : ndarray, shape (nz,)
        The moves [N].

    Returns
    -------
    float
        The relative residual.
    """
    p = problem
    v = p.excess(z, x)
    q = p.F @ x
    g = p.H @ z + q + p.A_soft.T @ (p.rho * v)
    span = np.maximum(np.abs(p.hi - p.lo), 1.0)
    at_lo = np.isclose(z, p.lo, rtol=0.0, atol=1e-12) & np.isfinite(p.lo)
    at_hi = np.isclose(z, p.hi, rtol=0.0, atol=1e-12) & np.isfinite(p.hi)
    r = np.where(at_lo, np.maximum(0.0, -g), np.where(at_hi, np.maximum(0.0, g), np.abs(g)))
    infeas = np.maximum(0.0, np.maximum(p.lo - z, z - p.hi)) / span
    scale = float(np.abs(q).max() + np.abs(p.H @ z).max()) or 1.0
    return float(max(r.max() / scale, infeas.max()))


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


def kernel_arrays(problem: MpcProblem | None, nx: int) -> MpcArrays:
    """The kernel's record of a predictive law (`problem`), or an empty one (`None`: no QP; `nx` design states)."""
    if problem is None or not problem.constrained:  # (no constraint: the law is -K x exactly)
        e1, e2 = np.zeros(0), np.zeros((0, nx))
        return MpcArrays(on=False, H=np.zeros((0, 0)), Hinv=np.zeros((0, 0)), F=e2, G=e2, lo=e1, hi=e1,
                         A_s=np.zeros((0, 0)), B_s=e2, c_lo=e1, c_hi=e1, rho=e1, reach=e1, rows_per_step=0)  # fmt: skip
    p = problem
    c = np.ascontiguousarray
    return MpcArrays(on=True, H=c(p.H), Hinv=c(p.Hinv), F=c(p.F), G=c(p.G), lo=c(p.lo), hi=c(p.hi), A_s=c(p.A_soft),
                     B_s=c(p.B_soft), c_lo=c(p.c_lo), c_hi=c(p.c_hi), rho=c(p.rho), reach=c(p.reach),
                     rows_per_step=int(p.rows_per_step))  # fmt: skip
