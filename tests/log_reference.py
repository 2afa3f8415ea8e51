"""A dense reference of the log estimator (test oracle): the textbook Kalman filter on the dense transition and the
Rauch-Tung-Striebel smoother with its gain ``J = P(k|k) F' P(k+1|k)^-1`` (a different algorithm from ridelab's
compiled Bryson-Frazier smoother on a ring buffer), every covariance kept."""

from __future__ import annotations

import numpy as np

from ridelab.models.statespace import psd_factor
from ridelab.recorded.logs import Log


def dense_transition(model):  # type: ignore[no-untyped-def]
    """The logical ``F`` (n, n), ``Gu`` (n, n_forces) and ``Q`` (n, n) of a LogModel."""
    n = model.n
    F = np.zeros((n, n))
    for i in range(n):
        F[i, model.src[i]] = 1.0
    F[model.core_rows] = 0.0
    F[np.ix_(model.core_rows, model.cols)] = model.Fc
    G = np.zeros((n, model.Gu.shape[1]))
    G[model.core_rows] = model.Gu
    Q = np.zeros((n, n))
    Q[np.ix_(model.core_rows, model.core_rows)] = model.Q
    return F, G, Q


def step_transition(model, k: int):  # type: ignore[no-untyped-def]
    """Step ``k``'s logical ``F``, ``Gu``, ``Q`` of a StepModels (the varying-speed model), from its sparse rows: the
    rings shift by as many entries as the step stores points, then the new rows are set on their columns."""
    n = model.n
    F = np.eye(n)
    base, N, R = model.ring
    s = int(model.shift[k])
    for r in range(R if s else 0):
        for j in range(N - 1, s - 1, -1):  # entry j+1 (state base + r N + j) takes entry j+1-s's
            F[base + r * N + j] = 0.0
            F[base + r * N + j, base + r * N + j - s] = 1.0
    F[model.new] = 0.0
    for a, row in enumerate(model.new):
        for b, col in enumerate(model.cols[k]):
            F[row, col] += model.Fn[k, a, b]
    G = np.zeros((n, model.Gu.shape[2]))
    G[model.new] = model.Gu[k]
    Q = np.zeros((n, n))
    Q[np.ix_(model.new, model.new)] = model.Q[k]
    return F, G, Q


def reference_estimate(model, Y, U, steps=None, smooth=True):  # type: ignore[no-untyped-def]
    """Filtered and smoothed means and covariances of the reported rows, and the log-likelihood.

    Y : (n_steps, m) with NaN where missing; U : (n_steps, n_forces); steps: each step's ``(F, G, Q)`` (a model at a
    varying speed), else the LogModel's one; with ``smooth`` False the smoothed numbers are None (a varying-speed
    model's ``P(k+1|k)`` is singular, a point stored a copy of the front's road: ``fixed_point_smooth`` instead)."""
    steps = [dense_transition(model)] * Y.shape[0] if steps is None else [*steps, steps[-1]]  # (the last: unused)
    n_steps, _m = Y.shape
    n = model.n
    E, Edu = model.report, model.report_du
    xp = np.zeros(n)
    Pp = model.P0.copy()
    XP, PP, XF, PF = [], [], [], []
    ll = 0.0
    u_prev = np.zeros(U.shape[1])
    for k in range(n_steps):
        XP.append(xp)
        PP.append(Pp)
        idx = np.flatnonzero(np.isfinite(Y[k]))
        x, P = xp, Pp
        if idx.size:
            H = model.H[idx]
            nu = Y[k, idx] - H @ xp - model.Du[idx] @ u_prev
            S = H @ Pp @ H.T + np.diag(model.R[idx])
            K = Pp @ H.T @ np.linalg.inv(S)
            x = xp + K @ nu
            IKH = np.eye(n) - K @ H
            P = IKH @ Pp @ IKH.T + K @ np.diag(model.R[idx]) @ K.T  # Joseph
            ll -= 0.5 * (np.linalg.slogdet(2 * np.pi * S)[1] + nu @ np.linalg.solve(S, nu))
        XF.append(x)
        PF.append(P)
        u_prev = U[k]
        F, G, Q = steps[k]
        xp = F @ x + G @ U[k]
        Pp = F @ P @ F.T + Q
    du = np.vstack([np.zeros((1, U.shape[1])), U[:-1]]) @ Edu.T
    f_mean = np.array(XF) @ E.T + du
    f_var = np.array([np.diag(E @ P @ E.T) for P in PF])
    if not smooth:
        return f_mean, f_var, None, None, ll
    xs, Ps = XF[-1], PF[-1]
    XS, PS = [xs], [Ps]
    for k in range(n_steps - 2, -1, -1):
        F = steps[k][0]
        J = np.linalg.solve(PP[k + 1].T, (PF[k] @ F.T).T).T  # P(k|k) F' P(k+1|k)^-1
        xs = XF[k] + J @ (xs - XP[k + 1])
        Ps = PF[k] + J @ (Ps - PP[k + 1]) @ J.T
        XS.append(xs)
        PS.append(Ps)
    XS.reverse()
    PS.reverse()
    s_mean = np.array(XS) @ E.T + du
    s_var = np.array([np.diag(E @ P @ E.T) for P in PS])
    return f_mean, f_var, s_mean, s_var, ll


def model_log(m, n_steps: int, rng: np.random.Generator, missing: float = 0.05, forces: bool = True) -> tuple:  # type: ignore[no-untyped-def]
    """A log drawn from the estimator's own model (the reference test's data): Y (n, m) with NaN, U (n, n_forces)."""
    F0 = psd_factor(m.P0)
    x = F0 @ rng.standard_normal(F0.shape[1])
    Fq = psd_factor(m.Q)
    nf = m.Gu.shape[1]
    U = 50.0 * rng.standard_normal((n_steps, nf)) if forces else np.zeros((n_steps, nf))
    Y = np.empty((n_steps, len(m.sensors)))
    for k in range(n_steps):
        Y[k] = m.H @ x + np.sqrt(m.R) * rng.standard_normal(len(m.sensors)) + (m.Du @ U[k - 1] if k else 0.0)
        x = m.predict_mean(x, U[k])
        x[m.core_rows] += Fq @ rng.standard_normal(Fq.shape[1])
    Y[rng.random(Y.shape) < missing] = np.nan
    Y[n_steps // 3] = np.nan  # a lost row
    return Y, U


def fixed_point_smooth(model, Y, U, steps, at: int):  # type: ignore[no-untyped-def]
    """The smoothed mean and variance of the reported rows at sample ``at`` by the fixed-point smoother: the state
    augmented at ``at`` with a copy of itself, which the Kalman filter (Joseph form) carries, unchanged, to the end —
    no covariance inverted but the innovations' (an oracle for a model whose ``P(k+1|k)`` is singular)."""
    n = model.n
    x, P = np.zeros(2 * n), np.zeros((2 * n, 2 * n))
    P[:n, :n] = model.P0
    u_prev = np.zeros(U.shape[1])
    for k in range(Y.shape[0]):
        if k == at:
            x[n:], P[n:], P[:, n:] = x[:n], P[:n], P[:, :n]
        idx = np.flatnonzero(np.isfinite(Y[k]))
        if idx.size:
            H = np.zeros((idx.size, 2 * n))
            H[:, :n] = model.H[idx]
            nu = Y[k, idx] - H @ x - model.Du[idx] @ u_prev
            S = H @ P @ H.T + np.diag(model.R[idx])
            K = P @ H.T @ np.linalg.inv(S)
            x = x + K @ nu
            IKH = np.eye(2 * n) - K @ H
            P = IKH @ P @ IKH.T + K @ np.diag(model.R[idx]) @ K.T
        u_prev = U[k]
        if k < Y.shape[0] - 1:
            F, G, Q = steps[k]
            x[:n] = F @ x[:n] + G @ U[k]
            P[:n] = F @ P[:n]
            P[:, :n] = P[:, :n] @ F.T
            P[:n, :n] += Q
    E = model.report
    du = model.report_du @ U[at - 1] if at else 0.0
    return E @ x[n:] + du, np.diag(E @ P[n:, n:] @ E.T)


def step_model_log(m, steps, rng: np.random.Generator, missing: float = 0.05) -> tuple:  # type: ignore[no-untyped-def]
    """A log drawn from a varying-speed model's own steps ``(F, G, Q)`` (n_steps - 1 of them): Y (n, m) with NaN,
    U (n, n_forces)."""
    n_steps = len(steps) + 1
    F0 = psd_factor(m.P0)
    x = F0 @ rng.standard_normal(F0.shape[1])
    U = 50.0 * rng.standard_normal((n_steps, m.Gu.shape[2]))
    Y = np.empty((n_steps, len(m.sensors)))
    for k in range(n_steps):
        Y[k] = m.H @ x + np.sqrt(m.R) * rng.standard_normal(len(m.sensors)) + (m.Du @ U[k - 1] if k else 0.0)
        if k < n_steps - 1:
            F, G, Q = steps[k]
            Fq = psd_factor(Q)
            x = F @ x + G @ U[k] + Fq @ rng.standard_normal(Fq.shape[1])
    Y[rng.random(Y.shape) < missing] = np.nan
    Y[n_steps // 3] = np.nan  # a lost row
    return Y, U


def as_log(Y: np.ndarray, U: np.ndarray, sensors: tuple[str, ...], h: float, speed: float) -> Log:
    return Log(file="test", t=np.arange(Y.shape[0]) * h, period=h, sensors={s: Y[:, i] for i, s in enumerate(sensors)},
               forces=U, speed=speed, lost_rows=0)  # fmt: skip
