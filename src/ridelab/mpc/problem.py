"""Constrained model predictive control: the sampled LQ cost over a horizon, the force limit hard, the suspension
travel and the tyre load soft (`mpc_problem`, `solve`, `kkt_residual`).

At each sample `t_k` the controller minimises, over the next `N` moves `U = [u_0; ...; u_{N-1}]` held over one step
each (ZOH), the sampled LQ cost of `ridelab.control.lq.dlqr` with the DARE solution `P` as terminal cost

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

The solver (`ridelab.mpc.solver.solve_compiled`, compiled, called every sample by
`ridelab.simulation.kernels.loop`): the unconstrained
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

import numpy as np

from ridelab.models.statespace import Array
from ridelab.simulation.kernels.records import MpcArrays

__all__ = [
    "SoftRow",
    "MpcProblem",
    "prediction",
    "condense",
    "mpc_problem",
    "soft_weights",
    "Solution",
    "solve",
    "kkt_residual",
]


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
    >>> from ridelab.control.lq import discrete_lqr_gain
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
    from ridelab.mpc.solver import solve_compiled, solver_work  # (numba: imported when a QP is solved here)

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
