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


def reference_estimate(model, Y, U):  # type: ignore[no-untyped-def]
    """Filtered and smoothed means and covariances of the reported rows, and the log-likelihood.

    Y : (n_steps, m) with NaN where missing; U : (n_steps, n_forces)."""
    F, G, Q = dense_transition(model)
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
        xp = F @ x + G @ U[k]
        Pp = F @ P @ F.T + Q
    xs, Ps = XF[-1], PF[-1]
    XS, PS = [xs], [Ps]
    for k in range(n_steps - 2, -1, -1):
        J = np.linalg.solve(PP[k + 1].T, (PF[k] @ F.T).T).T  # P(k|k) F' P(k+1|k)^-1
        xs = XF[k] + J @ (xs - XP[k + 1])
        Ps = PF[k] + J @ (Ps - PP[k + 1]) @ J.T
        XS.append(xs)
        PS.append(Ps)
    XS.reverse()
    PS.reverse()
    du = np.vstack([np.zeros((1, U.shape[1])), U[:-1]]) @ Edu.T
    f_mean = np.array(XF) @ E.T + du
    f_var = np.array([np.diag(E @ P @ E.T) for P in PF])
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


def as_log(Y: np.ndarray, U: np.ndarray, sensors: tuple[str, ...], h: float, speed: float) -> Log:
    return Log(file="test", t=np.arange(Y.shape[0]) * h, period=h, sensors={s: Y[:, i] for i, s in enumerate(sensors)},
               forces=U, speed=speed, lost_rows=0)  # fmt: skip
