"""Linear-quadratic regulator with a cross term (paper section 4, docs/explanation/method.md#lqr).

Cost `J = E[z' Wq z + u' (r I) u]` on the performance outputs
`z = Cz xa + Dz u`. Expanding,

    Q = Cz' Wq Cz,   N = Cz' Wq Dz,   R = Dz' Wq Dz + r I,

and the optimal law is `u = -K xa` with `K = R^-1 (B' P + N')`, `P` the
stabilising solution of the continuous algebraic Riccati equation

    A' P + P A - (P B + N) R^-1 (B' P + N') + Q = 0.

`Dz' Wq Dz` alone is singular (both forces push the body the same way), so
`r > 0` is needed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ridelab.errors import DesignError
from ridelab.models.statespace import Array, StateSpace, stationary_covariance

__all__ = ["LqrDesign", "lqr", "dlqr", "sampled_cost", "care_residual", "dare_residual", "check_stabilisable"]


@dataclass(frozen=True)
class LqrDesign:
    """Result of `lqr`.

    Parameters
    ----------
    K : array, shape (n_inputs, n_states)
        Gain, `u = -K x` [N per state unit].
    P : array, shape (n_states, n_states)
        Riccati solution.
    Q : array, shape (n_states, n_states)
        The state weight actually used.
    R : array, shape (n_inputs, n_inputs)
        The force weight actually used [1/N^2].
    N : array, shape (n_states, n_inputs)
        The cross weight actually used.
    states : tuple of str
        Names of the states, in the order of `K`'s columns.
    inputs : tuple of str
        Names of the forces, in the order of `K`'s rows.
    poles : array, shape (n_states,)
        Closed-loop eigenvalues of `A - B K` [1/s].
    """

    K: Array
    P: Array
    Q: Array
    R: Array
    N: Array
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    poles: Array


def describe_mode(v: Array, states: tuple[str, ...]) -> str:
    """Name the states that dominate an eigenvector (for error messages)."""
    w = np.abs(v) / (np.abs(v).max() or 1.0)
    main = [states[i] for i in np.argsort(-w) if w[i] > 0.3][:3]
    return "+".join(main)


def check_stabilisable(A: Array, B: Array, states: tuple[str, ...], tol: float = 1e-9) -> None:
    """PBH test: every mode with `Re(lambda) >= 0` must be reachable.

    Parameters
    ----------
    A : array, shape (n, n)
        State matrix [1/s].
    B : array, shape (n, m)
        Input matrix of the forces.
    states : tuple of str
        State names (for the message).
    tol : float
        Relative tolerance of the rank test.

    Raises
    ------
    DesignError
        Naming the first unstabilisable mode (its eigenvalue and dominant states).
    """
    lam, V = np.linalg.eig(A)
    n = A.shape[0]
    for j, mu in enumerate(lam):
        if mu.real < -tol * max(1.0, abs(mu)):  # clearly stable relative to its own size (not to max |A|: a badly
            continue  # scaled block elsewhere, e.g. a companion-form delay model, must not make stable modes suspect
        M = np.hstack([A - mu * np.eye(n), B])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] < 1e-10 * s[0]:
            raise DesignError(
                "lqr",
                f"mode {describe_mode(V[:, j], states)} at {mu:.4g} 1/s",
                "every unstable or undamped mode must be moved by the actuators (not stabilisable)",
            )


def lqr(
    sys: StateSpace,
    weights: Mapping[str, float],
    force_weight: float,
) -> LqrDesign:
    """Design the continuous LQR on named performance outputs.

    Parameters
    ----------
    sys : StateSpace
        Plant whose inputs are all control inputs (e.g. the design model with
        only the forces) and whose outputs include the weighted ones.
    weights : mapping of str to float
        The weight `q_i` of each named output [1/unit^2].
    force_weight : float
        `r` on each input [1/N^2], > 0.

    Returns
    -------
    LqrDesign
        The gain, the Riccati solution, the weights used and the closed-loop poles.

    Raises
    ------
    DesignError
        If `R` is not positive definite, `Q - N R^-1 N'` is not positive
        semi-definite, or the plant is not stabilisable.
    """
    names = list(weights)
    idx = sys.output_index(names)
    Cz, Dz = sys.C[idx], sys.D[idx]
    Wq = np.diag([float(weights[k]) for k in names])
    if np.any(np.diag(Wq) < 0):
        raise DesignError("lqr", dict(weights), "weights must be >= 0")
    m = sys.B.shape[1]
    Q = Cz.T @ Wq @ Cz
    Q = 0.5 * (Q + Q.T)
    N = Cz.T @ Wq @ Dz
    R = Dz.T @ Wq @ Dz + force_weight * np.eye(m)
    R = 0.5 * (R + R.T)
    if np.linalg.eigvalsh(R).min() <= 0:
        raise DesignError("lqr.force", force_weight, "R = Dz' Wq Dz + r I must be positive definite: use r > 0")
    Qt = Q - N @ np.linalg.solve(R, N.T)
    if np.linalg.eigvalsh(0.5 * (Qt + Qt.T)).min() < -1e-9 * max(1.0, float(np.abs(Q).max())):
        raise DesignError("lqr", dict(weights), "Q - N R^-1 N' must be positive semi-definite")
    check_stabilisable(sys.A, sys.B, sys.states)
    try:
        P = sla.solve_continuous_are(sys.A, sys.B, Q, R, s=N)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError("lqr", dict(weights), f"the Riccati equation has no stabilising solution ({exc})") from None
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R, sys.B.T @ P + N.T)
    poles = np.linalg.eigvals(sys.A - sys.B @ K)
    if np.max(poles.real) >= 0:
        raise DesignError("lqr", dict(weights), "the closed loop is not stable")
    return LqrDesign(K=K, P=P, Q=Q, R=R, N=N, states=sys.states, inputs=sys.inputs, poles=poles)


def care_residual(sys: StateSpace, d: LqrDesign) -> float:
    """Relative residual of the CARE with cross term (0 for an exact solution).

    Parameters
    ----------
    sys : StateSpace
        The model the gain was designed on.
    d : LqrDesign
        The design.

    Returns
    -------
    float
        `max|X| / max|P|` with `X = A'P + PA - (PB + N) R^-1 (PB + N)' + Q`.
    """
    A, B, P, Q, R, N = sys.A, sys.B, d.P, d.Q, d.R, d.N
    PBN = P @ B + N
    res = A.T @ P + P @ A - PBN @ np.linalg.solve(R, PBN.T) + Q
    return float(np.abs(res).max() / max(np.abs(Q).max(), np.abs(A.T @ P).max()))


def sampled_cost(
    sys: StateSpace, weights: Mapping[str, float], force_weight: float, dt: float
) -> tuple[Array, Array, Array, Array, Array]:
    """The continuous LQR cost integrated exactly over one step with the force held.

    With `x(t_k + s) = e^{A s} x_k + int_0^s e^{A v} dv B u_k` (ZOH) and
    `Mc = [[Q, N], [N', R]]` the continuous weights of `lqr`,

    `int_0^dt [x; u]' Mc [x; u] dt = [x_k; u_k]' Md [x_k; u_k]`,
    `Md = int_0^dt e^{F' s} Mc e^{F s} ds`, `F = [[A, B], [0, 0]]`,

    by Van Loan's method (Van Loan 1978; Franklin, Powell, Workman, *Digital
    Control of Dynamic Systems*, 3rd ed., section 9.4.4).

    Parameters
    ----------
    sys : StateSpace
        The plant; its inputs are the control inputs (as for `lqr`).
    weights : mapping of str to float
        The weight of each named output [1/unit^2].
    force_weight : float
        `r` on each input [1/N^2], > 0.
    dt : float
        The sample period [s].

    Returns
    -------
    Ad : array, shape (n, n)
        ZOH state transition.
    Bd : array, shape (n, m)
        ZOH force columns.
    Qd : array, shape (n, n)
        State block of `Md`.
    Nd : array, shape (n, m)
        Cross block of `Md`.
    Rd : array, shape (m, m)
        Force block of `Md`.
    """
    from ridelab.models.statespace import van_loan, zoh

    names = list(weights)
    idx = sys.output_index(names)
    Cz, Dz = sys.C[idx], sys.D[idx]
    Wq = np.diag([float(weights[k]) for k in names])
    n, m = sys.B.shape
    Mc = np.block([[Cz.T @ Wq @ Cz, Cz.T @ Wq @ Dz], [Dz.T @ Wq @ Cz, Dz.T @ Wq @ Dz + force_weight * np.eye(m)]])
    F = np.zeros((n + m, n + m))
    F[:n, :n] = sys.A
    F[:n, n:] = sys.B
    _, Md = van_loan(F.T, 0.5 * (Mc + Mc.T), dt)
    Ad, Bd = zoh(sys.A, sys.B, dt)
    return Ad, Bd, Md[:n, :n], Md[:n, n:], Md[n:, n:]


def dlqr(sys: StateSpace, weights: Mapping[str, float], force_weight: float, dt: float) -> LqrDesign:
    """Discrete LQR, optimal for the sampled loop that is run (ZOH force, cost integrated over the step).

    Minimises `sum_k [x_k; u_k]' Md [x_k; u_k]` (see `sampled_cost`) on the exact
    ZOH model: `P` from the DARE with cross term
    `P = Ad' P Ad - (Ad' P Bd + Nd) (Rd + Bd' P Bd)^-1 (Bd' P Ad + Nd') + Qd`,
    `K = (Rd + Bd' P Bd)^-1 (Bd' P Ad + Nd')`, `u_k = -K x_k`.

    Parameters
    ----------
    sys : StateSpace
        Inputs are the control inputs (as for `lqr`).
    weights : mapping of str to float
        The weight of each named output [1/unit^2].
    force_weight : float
        `r` [1/N^2], > 0.
    dt : float
        Sample period [s].

    Returns
    -------
    LqrDesign
        `poles` are the discrete closed-loop eigenvalues of `Ad - Bd K`; `Q`, `R`,
        `N` the discrete weights `Qd`, `Rd`, `Nd`.

    Raises
    ------
    DesignError
        As `lqr`, and if the DARE has no stabilising solution.
    """
    lqr(sys, weights, force_weight)  # same checks on the weights and stabilisability
    Ad, Bd, Qd, Nd, Rd = sampled_cost(sys, weights, force_weight, dt)
    try:
        K, P = discrete_lqr_gain(Ad, Bd, Qd, Rd, Nd)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError("lqr", dict(weights), f"the discrete Riccati equation has no stabilising solution ({exc})") from None
    poles = np.linalg.eigvals(Ad - Bd @ K)
    if np.abs(poles).max() >= 1.0:
        raise DesignError("lqr", dict(weights), "the sampled closed loop is not stable")
    return LqrDesign(K=K, P=P, Q=Qd, R=Rd, N=Nd, states=sys.states, inputs=sys.inputs, poles=poles)


def discrete_lqr_gain(Ad: Array, Bd: Array, Qd: Array, Rd: Array, Nd: Array) -> tuple[Array, Array]:
    """Gain and Riccati solution of the discrete LQR with cross term (see `dlqr`).

    Returns
    -------
    K : array, shape (m, n); P : array, shape (n, n)
    """
    P = sla.solve_discrete_are(Ad, Bd, Qd, Rd, s=Nd)
    P = 0.5 * (P + P.T)
    # scipy's Schur solution loses digits on the slow road modes (|z| ~ 0.9995/ms): Newton-Hewer steps
    # `P = F' P F + [I; -K]' Md [I; -K]` with `F = Ad - Bd K` restore them (quadratic convergence)
    Md = np.block([[Qd, Nd], [Nd.T, Rd]])
    n = Ad.shape[0]
    for _ in range(4):
        K = np.linalg.solve(Rd + Bd.T @ P @ Bd, Bd.T @ P @ Ad + Nd.T)
        T = np.vstack([np.eye(n), -K])
        F = Ad - Bd @ K
        P_new = sla.solve_discrete_lyapunov(F.T, T.T @ Md @ T)
        P_new = 0.5 * (P_new + P_new.T)
        done = np.abs(P_new - P).max() <= 1e-13 * np.abs(P_new).max()
        P = P_new
        if done:
            break
    K = np.linalg.solve(Rd + Bd.T @ P @ Bd, Bd.T @ P @ Ad + Nd.T)
    return K, P


def dare_residual(Ad: Array, Bd: Array, Qd: Array, Rd: Array, Nd: Array, P: Array) -> float:
    """Relative residual `max|X| / max|P|` of the control DARE with cross term (0 for an exact solution).

    `X = Ad' P Ad - P - (Ad' P Bd + Nd)(Rd + Bd' P Bd)^-1 (Ad' P Bd + Nd)' + Qd`; the filter DARE is this one on
    the dual pair `(Ad', Cy')` with no cross term (`ridelab.control.kalman.dare_residual`).

    Parameters
    ----------
    Ad : array, shape (n, n)
        Discrete state matrix.
    Bd : array, shape (n, m)
        Discrete input matrix.
    Qd : array, shape (n, n)
        Sampled state weight.
    Rd : array, shape (m, m)
        Sampled input weight.
    Nd : array, shape (n, m)
        Sampled cross weight.
    P : array, shape (n, n)
        The solution to check.

    Returns
    -------
    float
        The relative residual.
    """
    S = Ad.T @ P @ Bd + Nd
    X = Ad.T @ P @ Ad - P - S @ np.linalg.solve(Rd + Bd.T @ P @ Bd, S.T) + Qd
    return float(np.abs(X).max() / np.abs(P).max())


def sampled_lq_cost(Ad: Array, Bd: Array, Qd: Array, Nd: Array, Rd: Array, W: Array, K: Array) -> float:
    """Stationary sampled cost per step `E[[x; u]' Md [x; u]]` of `u = -K x` with process noise `W` per step.

    `X = (Ad - Bd K) X (Ad - Bd K)' + W` and the cost is
    `tr([I; -K]' Md [I; -K] X)`: what `dlqr` minimises, for any `W`.
    """
    X = stationary_covariance(Ad - Bd @ K, W)
    T = np.vstack([np.eye(Ad.shape[0]), -K])
    Md = np.block([[Qd, Nd], [Nd.T, Rd]])
    return float(np.trace(T.T @ Md @ T @ X))
