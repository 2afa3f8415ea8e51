"""Constrained model predictive control: the sampled LQ cost over a horizon, the force limit and the force rate hard,
the suspension travel and the tyre load soft (`mpc_problem`, `solve`, `kkt_residual`).

At each sample `t_k` the controller minimises, over the next `N` moves `U = [u_0; ...; u_{N-1}]` held over one step
each (ZOH), the sampled LQ cost of `ridelab.control.lq.dlqr` with the DARE solution `P` as terminal cost

```text
J(U) = sum_{j<N} [x_j; u_j]' Md [x_j; u_j] + x_N' P x_N,   x_{j+1} = Ad x_j + Bd u_j,   x_0 = x(k|k)
```

and applies `u_0`. Of the `N` moves `n_b` are free, the knots `z` (`ridelab.mpc.blocking`: `U = (T kron I) z`,
linear between the knots, the first move at the control rate; `n_b = N`: every move free). Condensed (the states
eliminated step by step, `x_j = Phi_j x_0 + Gam_j z`):

```text
J / 2 = 1/2 z' H z + (F x_0)' z + const,   H = sum_j [Gam_j; T_j]' Md [Gam_j; T_j] + Gam_N' P Gam_N,
F = sum_j [Gam_j; T_j]' Md [Phi_j; 0] + Gam_N' P Phi_N
```

Without an active constraint and nothing blocked the minimiser is `z = -H^-1 F x_0` and its first move is the dLQR
law `u_0 = -K x_0` exactly (the DARE terminal cost makes the tail of the horizon infinite; tested to 1e-9).

Hard rows: `lo <= z <= hi` (the force limit, at the knots: every move between them too) and, with a force rate limit
`r`, `|u_0 - u_prev| <= r dt` (`u_prev` the forces applied over the previous step) and `|z_b - z_{b-1}| <= r dt
(tau_b - tau_{b-1})` between neighbouring knots (every step's change within `r dt`: the moves are linear between
them). Soft rows `c_lo <= a_i' z + b_i' x_0 <= c_hi` (a predicted suspension deflection within `travel_limit` either
way, a predicted tyre load `F_static - kt t >= 0`, at the steps `tau_b + 1` after each knot) enter as the exact
quadratic penalty of their excess `e`, `1/2 rho_i e^2`. With `soft_penalty = s` a violation as large as its limit
costs `s` times the sampled cost of holding a force equal to the corner's static load over one step
(`soft_weights`).

The solver (`ridelab.mpc.solver.solve_compiled`, compiled, called every sample by `ridelab.simulation.kernels.loop`):
the unconstrained minimiser if it meets every row (most samples); else one strictly convex QP, the soft rows' values
its variables beside the moves (`MpcProblem.Hw`), by a primal active-set method in the range space, warm-started from
the previous sample's plan one step on. The result satisfies the KKT conditions of the whole problem to rounding
(`kkt_residual`) unless the iteration cap is reached (counted). The method and what it measures:
`docs/explanation/mpc.md` (the site's "Predictive control and its solver").

References: J. B. Rawlings, D. Q. Mayne, M. M. Diehl, *Model Predictive Control: Theory, Computation, and Design*,
2nd ed., 2017, ch. 1-2 (condensing, terminal cost); J. Nocedal, S. J. Wright, *Numerical Optimization*, 2nd ed.,
2006, sec. 16.5 (primal active-set method); E. C. Kerrigan, J. M. Maciejowski, *Soft constraints and exact penalty
functions in MPC*, 2000; R. Cagienard et al., *Move blocking strategies in receding horizon control*, 2007.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ridelab.models.statespace import Array
from ridelab.mpc.blocking import interpolation, knots, shift_map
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
    """The condensed QP of one MPC design (the module's equations), over the free moves `z` (`ridelab.mpc.blocking`).

    `nz = n_b n_u` free moves (knot after knot, each knot's forces together), `nx` design states, `ns` soft rows,
    `nd` rate rows.

    Parameters
    ----------
    horizon : int
        `N`, the prediction horizon [steps].
    n_u : int
        Forces per move.
    knots : tuple of int
        The free moves' steps `tau_b` (`ridelab.mpc.blocking.knots`; every step: nothing blocked).
    H : ndarray, shape (nz, nz)
        Hessian of `J / 2` [cost per N^2].
    Hinv : ndarray, shape (nz, nz)
        Its inverse.
    F : ndarray, shape (nz, nx)
        The linear term's map, `q = F x_0`.
    G : ndarray, shape (nz, nx)
        The unconstrained minimiser's map, `z = G x_0 = -H^-1 F x_0`.
    lo : ndarray, shape (nz,)
        The moves' lower bounds [N] (`-inf`: none).
    hi : ndarray, shape (nz,)
        The moves' upper bounds [N] (`inf`: none).
    rate_step : float
        The largest change of a force from one step to the next, `r dt` [N] (`inf`: none): the first move within it
        of the force applied over the previous step, each knot within `rate_step (tau_b - tau_{b-1})` of the one
        before (the rate rows).
    d_plus : ndarray of int64, shape (nd,)
        The rate rows `z[d_plus] - z[d_minus]`, between one actuator's neighbouring knots.
    d_minus : ndarray of int64, shape (nd,)
        Their other move.
    d_hi : ndarray, shape (nd,)
        Their bound, `|z[d_plus] - z[d_minus]| <= d_hi` [N].
    A_soft : ndarray, shape (ns, nz)
        The soft rows on the moves: `c_lo <= A_soft z + B_soft x_0 <= c_hi`, at the steps `tau_b + 1`.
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
    shift_index : ndarray of int64, shape (n_b,)
        The warm start's knots (`ridelab.mpc.blocking.shift_map`).
    shift_weight : ndarray, shape (n_b,)
        Their weights.
    """

    horizon: int
    n_u: int
    knots: tuple[int, ...]
    H: Array
    Hinv: Array
    F: Array
    G: Array
    lo: Array
    hi: Array
    rate_step: float
    d_plus: Array
    d_minus: Array
    d_hi: Array
    A_soft: Array
    B_soft: Array
    c_lo: Array
    c_hi: Array
    rho: Array
    rows_per_step: int
    labels: tuple[str, ...]
    states: tuple[str, ...]
    P: Array
    shift_index: Array
    shift_weight: Array

    @property
    def gain(self) -> Array:
        """The unconstrained law's gain `K`, shape (n_u, nx): `u_0 = -K x_0`."""
        return np.asarray(-self.G[: self.n_u])

    @property
    def blocked(self) -> bool:
        """Whether fewer moves are free than the horizon has steps."""
        return len(self.knots) < self.horizon

    @property
    def constrained(self) -> bool:
        """Whether any bound is finite, a force rate limited or any soft row exists (else the law is `-K x` exactly)."""
        return bool(np.isfinite(self.lo).any() or np.isfinite(self.hi).any() or self.c_lo.size > 0
                    or np.isfinite(self.rate_step))  # fmt: skip

    @cached_property
    def Hw(self) -> Array:
        """The Hessian of the QP in `w = [z; s]` (`ridelab.mpc.solver`), shape (nz + ns, nz + ns):
        `[[H + A' R A, -A' R], [-R A, R]]`, `A = A_soft`, `R = diag(rho)`."""
        A, R = self.A_soft, np.diag(self.rho)
        return np.block([[self.H + A.T @ R @ A, -A.T @ R], [-R @ A, R]])

    @cached_property
    def Mw(self) -> Array:
        """`Hw^-1` in closed form (block elimination): `[[H^-1, H^-1 A'], [A H^-1, A H^-1 A' + R^-1]]`."""
        A, Hi = self.A_soft, self.Hinv
        return np.block([[Hi, Hi @ A.T], [A @ Hi, A @ Hi @ A.T + np.diag(1.0 / self.rho)]])

    @cached_property
    def Fw(self) -> Array:
        """The QP's linear term's map in `w`, shape (nz + ns, nx): `[F + A' R B; -R B]`, `B = B_soft`."""
        A, B, rho = self.A_soft, self.B_soft, self.rho
        return np.vstack([self.F + A.T @ (rho[:, None] * B), -rho[:, None] * B])

    @cached_property
    def Gw(self) -> Array:
        """The unconstrained minimiser's map in `w`, shape (nz + ns, nx): `[G; A G + B]` (each soft row's variable its
        row's value)."""
        return np.vstack([self.G, self.A_soft @ self.G + self.B_soft])

    def bounds(self, u_prev: Array) -> tuple[Array, Array]:
        """The moves' bounds at a sample: `lo`, `hi` with the first move within `rate_step` of `u_prev`.

        Parameters
        ----------
        u_prev : ndarray, shape (n_u,)
            The forces applied over the previous step [N] (within the force limit).

        Returns
        -------
        lo, hi : ndarray, shape (nz,)
            [N].
        """
        lo, hi = self.lo.copy(), self.hi.copy()
        m = self.n_u
        lo[:m] = np.maximum(lo[:m], u_prev - self.rate_step)
        hi[:m] = np.minimum(hi[:m], u_prev + self.rate_step)
        return lo, hi

    def excess(self, U: Array, x0: Array) -> Array:
        """Each soft row's signed excess beyond its limits, shape (ns,): `y - c_hi` above, `y - c_lo` below, else 0.

        Parameters
        ----------
        U : ndarray, shape (nz,)
            The free moves [N].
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
        """The objective the solver minimises, without its constant: `1/2 z'Hz + (F x0)'z` plus the soft rows' penalties.

        Parameters
        ----------
        U : ndarray, shape (nz,)
            The free moves [N].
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
    """The prediction `X = Sx x_0 + Su U` of the states `X = [x_0; ...; x_N]` (every move free).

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


def _condensed(
    Ad: Array, Bd: Array, Qd: Array, Nd: Array, Rd: Array, P: Array, horizon: int, T: Array, at: tuple[int, ...],
) -> tuple[Array, Array, list[tuple[Array, Array]]]:  # fmt: skip
    """`H`, `F` over the free moves `z` (`U = (T kron I) z`) step by step, and `(Phi_j, Gam_j)` of `x_j = Phi_j x_0 +
    Gam_j z` at the steps `at` (the soft rows'): the stage `[x_j; u_j]' Md [x_j; u_j]` summed, `x_N' P x_N` added.
    """
    n, m = Bd.shape
    nz = T.shape[1] * m
    Phi, Gam = np.eye(n), np.zeros((n, nz))
    H, F = np.zeros((nz, nz)), np.zeros((nz, n))
    kept: list[tuple[Array, Array]] = []
    for j in range(horizon):
        Tu = np.kron(T[j], np.eye(m))  # u_j = Tu z, (m, nz)
        GQ = Gam.T @ Qd
        H += GQ @ Gam + Gam.T @ Nd @ Tu + Tu.T @ Nd.T @ Gam + Tu.T @ Rd @ Tu
        F += GQ @ Phi + Tu.T @ Nd.T @ Phi
        Gam = Ad @ Gam + Bd @ Tu
        Phi = Ad @ Phi
        if j + 1 in at:
            kept.append((Phi, Gam))
    H += Gam.T @ P @ Gam
    F += Gam.T @ P @ Phi
    return 0.5 * (H + H.T), F, kept


def condense(
    Ad: Array, Bd: Array, Qd: Array, Nd: Array, Rd: Array, P: Array, horizon: int, T: Array | None = None,
) -> tuple[Array, Array]:  # fmt: skip
    """The condensed cost's `H` and `F` (the module's equations), over the free moves `z` with `U = (T kron I) z`.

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
    T : ndarray, shape (N, n_b), optional
        The moves' interpolation over the free ones (`ridelab.mpc.blocking.interpolation`); absent: every move free.

    Returns
    -------
    H : ndarray, shape (n_b m, n_b m)
        The Hessian of `J / 2`.
    F : ndarray, shape (n_b m, n)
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
    H, F, _ = _condensed(Ad, Bd, Qd, Nd, Rd, P, horizon, np.eye(horizon) if T is None else T, ())
    return H, F


def mpc_problem(
    Ad: Array, Bd: Array, Qd: Array, Nd: Array, Rd: Array, P: Array, horizon: int, force_limit: float,
    C_out: Array, soft: tuple[SoftRow, ...], outputs: tuple[str, ...], states: tuple[str, ...], *,
    moves: int | None = None, rate_step: float = np.inf,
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
    moves : int or None
        The free moves `n_b` (`ridelab.mpc.blocking.knots`); None: every step free.
    rate_step : float
        The largest change of a force over one step, `r dt` [N] (`inf`: none).

    Returns
    -------
    MpcProblem
        The condensed problem with its bounds, rate rows and soft rows.
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 step, got {horizon}")
    tau = knots(horizon, horizon if moves is None else moves)
    T = interpolation(tau, horizon)
    n, m = Bd.shape
    nb = len(tau)
    nz = nb * m
    H, F, kept = _condensed(Ad, Bd, Qd, Nd, Rd, P, horizon, T, tuple(t + 1 for t in tau))
    rows_a, rows_b, c_lo, c_hi, rho = [], [], [], [], []
    for Phi, Gam in kept:
        for s in soft:
            c = C_out[outputs.index(s.output)]
            rows_a.append(c @ Gam)
            rows_b.append(c @ Phi)
            c_lo.append(s.lower)
            c_hi.append(s.upper)
            rho.append(s.weight)
    d_plus, d_minus, d_hi = [], [], []
    if np.isfinite(rate_step):
        for b in range(1, nb):
            for a in range(m):
                d_plus.append(b * m + a)
                d_minus.append((b - 1) * m + a)
                d_hi.append(float(rate_step) * (tau[b] - tau[b - 1]))
    Hinv = np.linalg.inv(H)
    lim = float(force_limit)
    index, weight = shift_map(tau)
    return MpcProblem(
        horizon=horizon, n_u=m, knots=tau, H=H, Hinv=Hinv, F=F, G=-Hinv @ F, lo=np.full(nz, -lim), hi=np.full(nz, lim),
        rate_step=float(rate_step), d_plus=np.array(d_plus, dtype=np.int64), d_minus=np.array(d_minus, dtype=np.int64),
        d_hi=np.array(d_hi, dtype=float), A_soft=np.array(rows_a).reshape(-1, nz), B_soft=np.array(rows_b).reshape(-1, n),
        c_lo=np.array(c_lo, dtype=float), c_hi=np.array(c_hi, dtype=float), rho=np.array(rho, dtype=float),
        rows_per_step=len(soft), labels=tuple(s.label for s in soft), states=states, P=P, shift_index=index,
        shift_weight=weight,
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
        The free moves [N].
    s : ndarray, shape (ns,)
        Each soft row's value nearest its own within its limits [m] (`ridelab.mpc.solver`).
    W : ndarray of int8, shape (nz + ns + nd,)
        The working set over the moves' bounds, the soft rows' limits and the rate rows: -1 held at the lower bound,
        +1 at the upper, 0 free.
    inner : int
        Active-set iterations.
    outer : int
        1 if the QP ran, 0 if the unconstrained minimiser met every row.
    converged : bool
        Whether it stopped at the minimiser (not at the iteration cap).
    active : bool
        Whether a row is held (a bound, a rate or a soft row's limit shaped the moves).
    """

    z: Array
    s: Array
    W: Array
    inner: int
    outer: int
    converged: bool
    active: bool

    @property
    def V(self) -> Array:
        """The penalised soft rows, shape (ns,): +1 at or above the upper limit, -1 at or below the lower, 0 within."""
        return self.W[self.z.shape[0] : self.z.shape[0] + self.s.shape[0]]


def solve(problem: MpcProblem, x: Array, previous: Solution | None = None, u_prev: Array | None = None) -> Solution:
    """The MPC moves at the design state `x`: `solve_compiled`, warm from `previous` (shifted one step) or cold.

    Parameters
    ----------
    problem : MpcProblem
        The condensed problem.
    x : ndarray, shape (nx,)
        The design state.
    previous : Solution or None
        The previous sample's solution (a warm start), or None.
    u_prev : ndarray, shape (n_u,), optional
        The forces applied over the previous step [N] (the rate limit's reference); absent: the previous solution's
        first move, or zero without one.

    Returns
    -------
    Solution
        The moves, the sets and the iterations.
    """
    from ridelab.mpc.solver import solve_compiled, solver_work  # (numba: imported when a QP is solved here)

    q = kernel_arrays(problem, len(problem.states))
    nz, ns = q.lo.shape[0], q.c_lo.shape[0]
    nw, nh = nz + ns, nz + ns + q.d_hi.shape[0]
    if previous is None:
        w, W = np.zeros(nw), np.zeros(nh, dtype=np.int8)
    else:
        w, W = np.concatenate([previous.z, previous.s]), previous.W.copy()
    if u_prev is None:
        u_prev = previous.z[: problem.n_u] if previous is not None else np.zeros(problem.n_u)
    inner, outer, ok, active = solve_compiled(
        q.Hw, q.Mw, q.Gw, q.H, q.F, q.lo, q.hi, q.rate_step, q.d_plus, q.d_minus, q.d_hi, q.A_s, q.B_s, q.c_lo, q.c_hi,
        q.shift_index, q.shift_weight, np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u_prev, dtype=float),
        w, W, problem.n_u, q.rows_per_step, previous is not None, solver_work(nw, ns, nh),
    )  # fmt: skip
    return Solution(z=w[:nz], s=w[nz:], W=W, inner=inner, outer=outer, converged=ok, active=bool(active))


def kkt_residual(problem: MpcProblem, x: Array, z: Array, u_prev: Array | None = None) -> float:
    """The KKT residual of `z` for the problem at `x`, independent of the solver's multipliers (0 at the minimiser).

    The rows within `1e-9` of their span of a bound are taken as held; their multipliers are the non-negative least
    squares fit of the objective's gradient `g` (the penalised soft rows in it) to their outward normals
    (`scipy.optimize.nnls`); the residual is the largest entry of what is left, each relative to its own scale
    `|q_i| + sum_j |H_ij z_j| + sum_r |A_ri rho_r e_r|`, or a row violated, relative to its span. A convex
    problem's point with residual 0 is its minimiser.

    Parameters
    ----------
    problem : MpcProblem
        The condensed problem.
    x : ndarray, shape (nx,)
        The design state.
    z : ndarray, shape (nz,)
        The moves [N].
    u_prev : ndarray, shape (n_u,), optional
        The forces applied over the previous step [N] (the first move's rate bound); absent: zero.

    Returns
    -------
    float
        The relative residual.
    """
    from scipy.optimize import nnls

    p = problem
    nz = z.shape[0]
    lo, hi = p.bounds(np.zeros(p.n_u) if u_prev is None else np.asarray(u_prev, dtype=float))
    A = np.vstack([np.eye(nz), np.eye(nz)[p.d_plus] - np.eye(nz)[p.d_minus]])
    low = np.concatenate([lo, -p.d_hi])
    up = np.concatenate([hi, p.d_hi])
    v = p.excess(z, x)
    q = p.F @ x
    g = p.H @ z + q + p.A_soft.T @ (p.rho * v)
    a = A @ z
    span = np.where(np.isfinite(up - low), np.maximum(up - low, 1.0), 1.0)
    at_lo = np.isfinite(low) & (a - low <= 1e-9 * span)
    at_hi = np.isfinite(up) & (up - a <= 1e-9 * span)
    normals = np.vstack([-A[at_lo], A[at_hi]]).T  # g + N lam = 0 with lam >= 0
    # each entry relative to its own scale: |q_i| + sum_j |H_ij z_j| + sum_r |A_ri rho_r e_r|
    scale = np.abs(q) + np.abs(p.H * z).sum(axis=1) + np.abs(p.A_soft * (p.rho * v)[:, None]).sum(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    if normals.shape[1] > 0:
        lam, _ = nnls(normals / scale[:, None], -g / scale, maxiter=50 * max(normals.shape))
        g = g + normals @ lam
    infeas = np.maximum(0.0, np.maximum(low - a, a - up)) / span
    return float(max(np.abs(g / scale).max(), infeas.max()))


def kernel_arrays(problem: MpcProblem | None, nx: int) -> MpcArrays:
    """The kernel's record of a predictive law (`problem`), or an empty one (`None` or unconstrained: no QP, the law
    is `-K x` exactly; `nx` design states)."""
    if problem is None or not problem.constrained:
        e1, e2, ei = np.zeros(0), np.zeros((0, nx)), np.zeros(0, dtype=np.int64)
        return MpcArrays(on=False, Hw=np.zeros((0, 0)), Mw=np.zeros((0, 0)), Fw=e2, Gw=e2, H=np.zeros((0, 0)), F=e2, lo=e1,
                         hi=e1, rate_step=np.inf,
                         d_plus=ei, d_minus=ei, d_hi=e1, A_s=np.zeros((0, 0)), B_s=e2, c_lo=e1, c_hi=e1, shift_index=ei,
                         shift_weight=e1, rows_per_step=0)  # fmt: skip
    p = problem
    c = np.ascontiguousarray
    return MpcArrays(on=True, Hw=c(p.Hw), Mw=c(p.Mw), Fw=c(p.Fw), Gw=c(p.Gw), H=c(p.H), F=c(p.F), lo=c(p.lo), hi=c(p.hi),
                     rate_step=float(p.rate_step), d_plus=c(p.d_plus), d_minus=c(p.d_minus), d_hi=c(p.d_hi),
                     A_s=c(p.A_soft), B_s=c(p.B_soft), c_lo=c(p.c_lo), c_hi=c(p.c_hi), shift_index=c(p.shift_index),
                     shift_weight=c(p.shift_weight), rows_per_step=int(p.rows_per_step))  # fmt: skip
