"""The compiled closed-loop kernel (numba): one time loop for the linear and the nonlinear plant.

:func:`plant_loop` advances one realisation of the sampled-data loop: the
truth plant (ETD2 substeps that reduce to the exact linear step wherever no
limit is active, see :mod:`ridelab.models.nonlinear`), the sensors with their
faults, and the controller: none, state feedback on the true design state, or
state feedback on the estimate of a fault-tolerant Kalman filter (gating,
partial updates, a covariance check every non-steady step). It is compiled
once (``cache=True``: later processes load it from the cache) and called by
:func:`ridelab.simulation.simulate_plant`; its arithmetic is that of the
documented loop there, step for step.

Per sample ``k`` (SPEC 5 timing): sample ``y[k]`` (the force applied since
``t_{k-1}`` acts), update, compute ``u[k]``, clip, hold it over the step.
"""

from __future__ import annotations

import sys
import threading
from typing import Any

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

#: Feedback kinds of :func:`plant_loop` (as in :mod:`ridelab.simulation`).
OPEN_LOOP, FULL_STATE, ESTIMATED = 0, 1, 2


@njit(cache=True, inline="always")
def _mv(A: Array, x: Array, out: Array, sign: float, add: bool) -> None:  # pragma: no cover - compiled
    """``out = sign A x`` or ``out += sign A x``, without allocating."""
    for i in range(A.shape[0]):
        acc = 0.0
        for j in range(A.shape[1]):
            acc += A[i, j] * x[j]
        if add:
            out[i] += sign * acc
        else:
            out[i] = sign * acc


@njit(cache=True, inline="always")
def _nl_forces(
    p: Array, rv: Array, Mnl: Array, lim: float, kb: Array, kt: Array, fs: Array, lift_off: bool, f: Array
) -> tuple[bool, bool, bool, bool, bool]:  # pragma: no cover - compiled
    """Bump-stop and lift-off forces ``f = [F_bs_f, F_bs_r, f_lift_f, f_lift_r]`` [N] (into ``f``), and which are active."""
    d0 = 0.0
    d1 = 0.0
    z0 = 0.0
    z1 = 0.0
    for j in range(p.size):
        d0 += Mnl[0, j] * p[j]
        d1 += Mnl[1, j] * p[j]
        z0 += Mnl[2, j] * p[j]
        z1 += Mnl[3, j] * p[j]
    c0 = d0 > lim or d0 < -lim
    c1 = d1 > lim or d1 < -lim
    f[0] = -kb[0] * (d0 - lim if d0 > lim else d0 + lim) if c0 else 0.0
    f[1] = -kb[1] * (d1 - lim if d1 > lim else d1 + lim) if c1 else 0.0
    a0 = False
    a1 = False
    f[2] = 0.0
    f[3] = 0.0
    if lift_off:
        l0 = kt[0] * (z0 - rv[0]) - fs[0]
        l1 = kt[1] * (z1 - rv[1]) - fs[1]
        a0 = l0 > 0.0
        a1 = l1 > 0.0
        if a0:
            f[2] = l0
        if a1:
            f[3] = l1
    return c0 or c1 or a0 or a1, c0, c1, a0, a1


@njit(cache=True, inline="always")
def _mm(A: Array, B: Array, out: Array, transpose_b: bool) -> None:  # pragma: no cover - compiled
    """``out = A B`` (or ``A B'``), without allocating."""
    n, k = A.shape
    if transpose_b:  # inner loop over contiguous rows of A and B
        m = B.shape[0]
        for i in range(n):
            for j in range(m):
                acc = 0.0
                for q in range(k):
                    acc += A[i, q] * B[j, q]
                out[i, j] = acc
    else:  # i-q-j order: the inner loop runs along contiguous rows of B and out (vectorises)
        m = B.shape[1]
        for i in range(n):
            for j in range(m):
                out[i, j] = 0.0
            for q in range(k):
                a = A[i, q]
                if a != 0.0:
                    for j in range(m):
                        out[i, j] += a * B[q, j]


@njit(cache=True)
def _joseph_rows(
    Pp: Array, Cy: Array, Rv: Array, use: Array, nu_k: Array, xp: Array, xf: Array, Pf: Array, w: Any
) -> None:  # pragma: no cover - compiled
    """Update with the used rows, Joseph form, into ``xf`` and ``Pf``; ``w`` holds the work buffers (no allocation).

    ``S = Cu Pp Cu' + Ru`` (Cholesky), ``L = Pp Cu' S^-1``, ``xf = xp + L nu_u``,
    ``Pf = (I - L Cu) Pp (I - L Cu)' + L Ru L'``, symmetrised.
    """
    idx, CP, S, X, Lk, IKC, T, LR = w
    nx = Pp.shape[0]
    m = 0
    for j in range(use.size):
        if use[j]:
            idx[m] = j
            m += 1
    for a in range(m):  # CP = Cu Pp (rows of Pp contiguous in the inner loop)
        ra = idx[a]
        for i in range(nx):
            CP[a, i] = 0.0
        for q in range(nx):
            c = Cy[ra, q]
            if c != 0.0:
                for i in range(nx):
                    CP[a, i] += c * Pp[q, i]
    for a in range(m):  # S = CP Cu' + Ru, then its Cholesky factor in place (lower)
        for b in range(m):
            acc = Rv[idx[a], idx[b]]
            rb = idx[b]
            for q in range(nx):
                acc += CP[a, q] * Cy[rb, q]
            S[a, b] = acc
    for j in range(m):
        acc = S[j, j]
        for q in range(j):
            acc -= S[j, q] * S[j, q]
        S[j, j] = np.sqrt(acc)
        for i in range(j + 1, m):
            t = S[i, j]
            for q in range(j):
                t -= S[i, q] * S[j, q]
            S[i, j] = t / S[j, j]
    for i in range(nx):  # X = S^-1 CP, column by column (forward then back substitution)
        for a in range(m):
            t = CP[a, i]
            for q in range(a):
                t -= S[a, q] * X[q, i]
            X[a, i] = t / S[a, a]
        for a in range(m - 1, -1, -1):
            t = X[a, i]
            for q in range(a + 1, m):
                t -= S[q, a] * X[q, i]
            X[a, i] = t / S[a, a]
    for i in range(nx):  # L = X', xf = xp + L nu_u
        acc = xp[i]
        for a in range(m):
            Lk[i, a] = X[a, i]
            acc += X[a, i] * nu_k[idx[a]]
        xf[i] = acc
    for i in range(nx):  # IKC = I - L Cu
        for j in range(nx):
            acc = 1.0 if i == j else 0.0
            for a in range(m):
                acc -= Lk[i, a] * Cy[idx[a], j]
            IKC[i, j] = acc
    for i in range(nx):  # LR = L Ru
        for b in range(m):
            acc = 0.0
            for a in range(m):
                acc += Lk[i, a] * Rv[idx[a], idx[b]]
            LR[i, b] = acc
    _mm(IKC, Pp, T, False)
    _mm(T, IKC, Pf, True)
    for i in range(nx):
        for j in range(nx):
            acc = 0.0
            for b in range(m):
                acc += LR[i, b] * Lk[j, b]
            Pf[i, j] += acc
    for i in range(nx):
        for j in range(i + 1, nx):
            v = 0.5 * (Pf[i, j] + Pf[j, i])
            Pf[i, j] = v
            Pf[j, i] = v


@njit(cache=True)
def _positive_definite(P: Array, Lc: Array) -> bool:  # pragma: no cover - compiled
    """Cholesky succeeds (into the buffer ``Lc``)."""
    n = P.shape[0]
    for j in range(n):
        s = P[j, j]
        for k in range(j):
            s -= Lc[j, k] * Lc[j, k]
        if not s > 0.0:
            return False
        Lc[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            t = P[i, j]
            for k in range(j):
                t -= Lc[i, k] * Lc[j, k]
            Lc[i, j] = t / Lc[j, j]
    return True


@njit(cache=True, nogil=True)
def plant_loop(
    feedback: int,
    E: Array,
    G1u: Array,
    G1n: Array,
    G2n: Array,
    E_full: Array,
    G1u_full: Array,
    substeps: int,
    p0: Array,
    force_limit: float,
    lag: bool,
    lag_gamma: float,
    Mnl: Array,
    travel_limit: float,
    bump_k: Array,
    kt: Array,
    static_load: Array,
    lift_off: bool,
    r: Array,
    r0s: Array,
    r1s: Array,
    inc_sub: Array,
    inc_full: Array,
    K: Array,
    Mp: Array,
    Mr: Array,
    Cs: Array,
    Ds_u: Array,
    Ds_nl: Array,
    d: Array,
    missing: Array,
    stuck_at: Array,
    Ad: Array,
    Bd: Array,
    Cy: Array,
    Dy: Array,
    Qd: Array,
    Rv: Array,
    P0: Array,
    P_ss: Array,
    L_sched: Array,
    Pp_sched: Array,
    xp0: Array,
    gate: float,
    partial: bool,
    commanded: bool,
    count_from: int,
) -> tuple[Array, Array, Array, Array, Array, Array]:  # pragma: no cover - compiled
    """One realisation of the loop; arguments and results as :func:`ridelab.simulation.simulate_plant` builds them.

    ``P0`` is the prior ``P(0|-1)``, ``P_ss`` the steady ``P(k|k-1)`` (DARE):
    while ``P`` is at ``P_ss`` and every sensor row is used the steady gain
    runs without a covariance update; otherwise the full Riccati/Joseph
    recursion does, until ``P`` is back at ``P_ss``. A gain schedule (time-varying
    filter from ``P0``, data independent): ``L_sched[k]`` (n_s, nx, ny) with the priors
    ``Pp_sched[k]`` (n_s + 1, nx, nx) replaces that recursion while every row is
    used (``n_s = 0``: none); a missing row leaves the schedule for the recursion.

    Returns
    -------
    Pst : (n_steps, n_p) plant state; F : (n_steps, 2) force applied from t_k [N];
    XF : (n_steps, nx) x(k|k); used : (n_steps, ny) rows used; counts : (8,) events (see simulate_plant);
    NU : (n_steps, ny) innovations ``y - Cy x(k|k-1) - Dy F`` (0 where a row is missing)
    """
    n_steps = r.shape[0]
    n_p = p0.size
    nx = Ad.shape[0]
    ny = Cy.shape[0]
    nu = 2
    h_frac = 1.0 / substeps
    Pst = np.empty((n_steps, n_p))
    F_rec = np.zeros((n_steps, nu))
    XF = np.zeros((n_steps, nx))
    used = np.zeros((n_steps, ny), dtype=np.bool_)
    NU = np.zeros((n_steps, ny))
    counts = np.zeros(8)
    # state and work buffers: the steady, limit-free step allocates nothing
    p = p0.copy()
    p_new = np.empty(n_p)
    a = np.empty(n_p)
    xp = xp0.copy()
    xf = np.zeros(nx)
    des = np.zeros(Mp.shape[0])
    Pp = P0.copy()
    u_c = np.zeros(nu)
    u_cmd = np.zeros(nu)
    F_now = np.zeros(nu)
    F_avg = np.zeros(nu)
    f0 = np.zeros(4)
    f1 = np.zeros(4)
    fk = np.zeros(4)
    y = np.zeros(ny)
    nu_k = np.zeros(ny)
    ok = np.zeros(ny, dtype=np.bool_)
    use = np.zeros(ny, dtype=np.bool_)
    S_diag = np.zeros(ny)
    held = np.zeros(ny)
    contact = np.zeros(2, dtype=np.bool_)
    air = np.zeros(2, dtype=np.bool_)
    eye = np.eye(nx)
    lim = travel_limit
    active = np.isfinite(lim) or lift_off
    Rv_diag = np.zeros(ny)
    for j in range(ny):
        Rv_diag[j] = Rv[j, j]
    # the steady filter (DARE fixed point)
    if ny > 0:
        S_ss = Cy @ P_ss @ Cy.T + Rv
        L_ss = np.ascontiguousarray(np.linalg.solve(S_ss, Cy @ P_ss).T)
        IKC_ss = eye - L_ss @ Cy
        Pf_ss = IKC_ss @ P_ss @ IKC_ss.T + L_ss @ Rv @ L_ss.T
        S_ss_diag = np.zeros(ny)
        for j in range(ny):
            S_ss_diag[j] = S_ss[j, j]
        scale = np.abs(P_ss).max()
        tol_back = 1e-9 * scale
        steady = np.abs(Pp - P_ss).max() <= tol_back and np.abs(Ad @ Pf_ss @ Ad.T + Qd - P_ss).max() <= 1e-9 * scale
    else:
        L_ss = np.zeros((nx, 0))
        Pf_ss = np.zeros((nx, nx))
        S_ss_diag = np.zeros(0)
        tol_back = 0.0
        steady = False
    Pf = Pf_ss.copy()
    # work buffers of the non-steady update and prediction (allocation-free)
    work = (
        np.zeros(max(ny, 1), dtype=np.int64), np.zeros((ny, nx)), np.zeros((ny, ny)), np.zeros((ny, nx)),
        np.zeros((nx, ny)), np.zeros((nx, nx)), np.zeros((nx, nx)), np.zeros((nx, ny)),
    )  # fmt: skip
    Pf_buf = np.zeros((nx, nx))
    Pp_buf = np.zeros((nx, nx))
    T_pred = np.zeros((nx, nx))
    Pj = np.zeros((nx, nx))
    Lc_buf = np.zeros((nx, nx))
    n_s = L_sched.shape[0]
    on_sched = n_s > 0 and not steady
    for k in range(n_steps):
        Pst[k] = p
        for i in range(nu):
            F_now[i] = p[n_p - nu + i] if lag else u_c[i]
        rk = r[k]
        w_count = 1.0 if k >= count_from else 0.0
        if feedback == ESTIMATED:
            # y = Cs p + Ds_u F + Ds_nl f_nl + d[k]
            _mv(Cs, p, y, 1.0, False)
            _mv(Ds_u, F_now, y, 1.0, True)
            if active:
                _nl_forces(p, rk, Mnl, lim, bump_k, kt, static_load, lift_off, fk)
                _mv(Ds_nl, fk, y, 1.0, True)
            for j in range(ny):
                y[j] += d[k, j]
                if k >= stuck_at[j]:
                    if k == stuck_at[j]:
                        held[j] = y[j]
                    y[j] = held[j]
                ok[j] = np.isfinite(y[j]) and not missing[k, j]
                if not ok[j]:
                    y[j] = 0.0
            # innovation nu = y - Cy xp - Dy F
            for j in range(ny):
                nu_k[j] = y[j]
            _mv(Cy, xp, nu_k, -1.0, True)
            _mv(Dy, F_now, nu_k, -1.0, True)
            if on_sched:
                Pp = Pp_sched[k]
            if steady:
                for j in range(ny):
                    S_diag[j] = S_ss_diag[j]
            else:
                for j in range(ny):  # S_jj = Rv_jj + Cy_j Pp Cy_j'
                    acc = Rv_diag[j]
                    for i in range(nx):
                        ci = Cy[j, i]
                        if ci != 0.0:
                            row = 0.0
                            for q in range(nx):
                                row += Pp[i, q] * Cy[j, q]
                            acc += ci * row
                    S_diag[j] = acc
            all_ok = True
            n_use = 0
            for j in range(ny):
                use[j] = ok[j] and nu_k[j] * nu_k[j] <= gate * S_diag[j]
                all_ok = all_ok and ok[j]
            if not partial and not all_ok:
                use[:] = False
            for j in range(ny):
                if use[j]:
                    n_use += 1
            if steady and n_use == ny:
                for i in range(nx):
                    xf[i] = xp[i]
                _mv(L_ss, nu_k, xf, 1.0, True)
            elif on_sched and n_use == ny:
                for i in range(nx):
                    xf[i] = xp[i]
                _mv(L_sched[k], nu_k, xf, 1.0, True)
            else:
                steady = False
                on_sched = False
                if n_use > 0:
                    _joseph_rows(Pp, Cy, Rv, use, nu_k, xp, xf, Pf_buf, work)
                    Pf = Pf_buf
                else:
                    xf[:] = xp
                    Pf = Pp.copy()
                jitter = 1e-12 * np.trace(Pf) / nx
                for i in range(nx):
                    for j in range(nx):
                        Pj[i, j] = Pf[i, j] + (jitter if i == j else 0.0)
                if not _positive_definite(Pj, Lc_buf):
                    w, V = np.linalg.eigh(Pf)
                    Pf = (V * np.maximum(w, 1e-18)) @ V.T
                    counts[7] += w_count
            for j in range(ny):
                used[k, j] = use[j]
                NU[k, j] = nu_k[j]
            XF[k] = xf
            _mv(K, xf, u_cmd, -1.0, False)
        elif feedback == FULL_STATE:
            _mv(Mp, p, des, 1.0, False)
            _mv(Mr, rk, des, 1.0, True)
            _mv(K, des, u_cmd, -1.0, False)
        else:
            u_cmd[:] = 0.0
        for i in range(nu):
            u_c[i] = min(max(u_cmd[i], -force_limit), force_limit)
            if abs(u_cmd[i]) >= force_limit:
                counts[0] += w_count
            if lag:
                F_rec[k, i] = p[n_p - nu + i]
                F_avg[i] = u_c[i] + (p[n_p - nu + i] - u_c[i]) * lag_gamma
            else:
                F_rec[k, i] = u_c[i]
                F_avg[i] = u_c[i]
        # the whole step at once (exact linear step) unless a limit is active at either end
        _mv(E_full, p, p_new, 1.0, False)
        _mv(G1u_full, u_c, p_new, 1.0, True)
        for i in range(n_p):
            p_new[i] += inc_full[k, i]
        done = True
        if active:
            on0 = _nl_forces(p, r0s[k, 0], Mnl, lim, bump_k, kt, static_load, lift_off, f0)[0]
            on1 = _nl_forces(p_new, r1s[k, substeps - 1], Mnl, lim, bump_k, kt, static_load, lift_off, f1)[0]
            done = not on0 and not on1
            if done:
                contact[:] = False
                air[:] = False
        if done:
            for i in range(n_p):
                p[i] = p_new[i]
        else:
            for i in range(substeps):
                on0 = _nl_forces(p, r0s[k, i], Mnl, lim, bump_k, kt, static_load, lift_off, f0)[0]
                _mv(E, p, a, 1.0, False)
                _mv(G1u, u_c, a, 1.0, True)
                for j in range(n_p):
                    a[j] += inc_sub[k, i, j]
                if on0:
                    _mv(G1n, f0, a, 1.0, True)
                on1 = _nl_forces(a, r1s[k, i], Mnl, lim, bump_k, kt, static_load, lift_off, f1)[0]
                for j in range(n_p):
                    p[j] = a[j]
                if on0 or on1:
                    for j in range(4):
                        f1[j] -= f0[j]
                    _mv(G2n, f1, p, 1.0, True)
                _, c0, c1, a0, a1 = _nl_forces(p, r1s[k, i], Mnl, lim, bump_k, kt, static_load, lift_off, f0)
                if c0 and not contact[0]:
                    counts[1] += w_count
                if c1 and not contact[1]:
                    counts[2] += w_count
                if a0 and not air[0]:
                    counts[3] += w_count
                if a1 and not air[1]:
                    counts[4] += w_count
                if a0:
                    counts[5] += w_count * h_frac
                if a1:
                    counts[6] += w_count * h_frac
                contact[0] = c0
                contact[1] = c1
                air[0] = a0
                air[1] = a1
        if feedback == ESTIMATED:
            _mv(Ad, xf, xp, 1.0, False)
            _mv(Bd, u_c if commanded else F_avg, xp, 1.0, True)
            if on_sched:
                Pp = Pp_sched[k + 1]
                if k + 1 >= n_s:
                    on_sched = False
                    Pp = Pp.copy()
                if np.abs(Pp - P_ss).max() <= tol_back:
                    steady = True
                    on_sched = False
                    Pp = P_ss.copy()
            elif not steady:
                # Pp = Ad Pf Ad' + Qd, symmetrised, into its own buffer
                _mm(Ad, Pf, T_pred, False)
                _mm(T_pred, Ad, Pp_buf, True)
                dev = 0.0
                for i in range(nx):
                    for j in range(i, nx):
                        v = 0.5 * (Pp_buf[i, j] + Pp_buf[j, i]) + 0.5 * (Qd[i, j] + Qd[j, i])
                        Pp_buf[i, j] = v
                        Pp_buf[j, i] = v
                        dev = max(dev, abs(v - P_ss[i, j]))
                Pp = Pp_buf
                if ny > 0 and dev <= tol_back:  # back at the fixed point
                    steady = True
                    Pp = P_ss.copy()
    return Pst, F_rec, XF, used, counts, NU


@njit(cache=True)
def _mvb(A: Array, X: Array, out: Array, sign: float) -> None:  # pragma: no cover - compiled
    """``out += sign A X`` for a batch of vectors ``X`` (n, R), the batch axis innermost (vectorises), no allocation."""
    n_batch = X.shape[1]
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            c = sign * A[i, j]
            if c != 0.0:
                for b in range(n_batch):
                    out[i, b] += c * X[j, b]


@njit(cache=True, nogil=True)
def lqg_batch(
    Phi: Array,
    Gu: Array,
    Cs: Array,
    Ds_u: Array,
    Cy: Array,
    Dy: Array,
    Ad: Array,
    Bd: Array,
    K: Array,
    L_ss: Array,
    L_sched: Array,
    x0: Array,
    xp0: Array,
    inc: Array,
    d: Array,
) -> tuple[Array, Array, Array, Array]:  # pragma: no cover - compiled
    """Many realisations of the healthy linear LQG loop at once, the batch axis innermost (vectorised).

    The same loop as :func:`plant_loop` with no limits, no faults and no gating
    (SPEC 5 timing; the filter's gain ``L_sched[k]`` while ``k < n_s``, then the
    steady ``L_ss``: the time-varying filter of a healthy batch is data
    independent, so every realisation shares it)::

        y = Cs x + Ds_u u[k-1] + d[k];  nu = y - Cy xp - Dy u[k-1];  xf = xp + L nu
        u[k] = -K xf;  x <- Phi x + Gu u[k] + inc[k];  xp <- Ad xf + Bd u[k]

    Parameters
    ----------
    x0 : (ns, R); xp0 : (nx, R); inc : (n, ns, R); d : (n, m, R) — batch innermost

    Returns
    -------
    S : (n, ns, R); U : (n, 2, R); XF : (n, nx, R); NU : (n, m, R)
    """
    n = inc.shape[0]
    ns, R = x0.shape
    nx = Ad.shape[0]
    m = Cy.shape[0]
    nu_ = K.shape[0]
    n_s = L_sched.shape[0]
    S = np.empty((n, ns, R))
    U = np.empty((n, nu_, R))
    XF = np.empty((n, nx, R))
    NU = np.empty((n, m, R))
    x = x0.copy()
    x_new = np.empty((ns, R))
    xp = xp0.copy()
    xf = np.empty((nx, R))
    u = np.zeros((nu_, R))
    nu_k = np.empty((m, R))
    DsDy = Ds_u - Dy
    for k in range(n):
        L = L_sched[k] if k < n_s else L_ss
        S[k] = x
        # nu = d + Cs x - Cy xp + (Ds_u - Dy) u[k-1]
        nu_k[:, :] = d[k]
        _mvb(Cs, x, nu_k, 1.0)
        _mvb(Cy, xp, nu_k, -1.0)
        _mvb(DsDy, u, nu_k, 1.0)
        NU[k] = nu_k
        xf[:, :] = xp  # xf = xp + L nu
        _mvb(L, nu_k, xf, 1.0)
        XF[k] = xf
        u[:, :] = 0.0  # u = -K xf
        _mvb(K, xf, u, -1.0)
        U[k] = u
        x_new[:, :] = inc[k]  # x <- Phi x + Gu u + inc
        _mvb(Phi, x, x_new, 1.0)
        _mvb(Gu, u, x_new, 1.0)
        x[:, :] = x_new
        xp[:, :] = 0.0  # xp <- Ad xf + Bd u
        _mvb(Ad, xf, xp, 1.0)
        _mvb(Bd, u, xp, 1.0)
    return S, U, XF, NU


@njit(cache=True)
def gain_schedule(Ad: Array, Cy: Array, Qd: Array, Rv: Array, P0: Array, n_steps: int) -> tuple[Array, Array, Array]:
    """The time-varying filter from the prior ``P0``: gains ``L[k]`` (n, nx, ny), priors ``P(k|k-1)`` (n + 1, nx, nx)
    and ``P(k|k)`` (n, nx, nx) (Joseph form): the recursion :func:`plant_loop` runs off the steady state.
    """  # pragma: no cover - compiled
    nx = Ad.shape[0]
    ny = Cy.shape[0]
    L = np.empty((n_steps, nx, ny))
    Pp_seq = np.empty((n_steps + 1, nx, nx))
    Pf_seq = np.empty((n_steps, nx, nx))
    Pp = P0.copy()
    eye = np.eye(nx)
    for k in range(n_steps):
        Pp_seq[k] = Pp
        S = Cy @ Pp @ Cy.T + Rv
        Lk = np.linalg.solve(S, Cy @ Pp).T
        L[k] = Lk
        IKC = eye - Lk @ Cy
        Pf = IKC @ Pp @ IKC.T + Lk @ Rv @ Lk.T
        Pf = 0.5 * (Pf + Pf.T)
        Pf_seq[k] = Pf
        Pp = Ad @ Pf @ Ad.T + Qd
        Pp = 0.5 * (Pp + Pp.T)
    Pp_seq[n_steps] = Pp
    return L, Pp_seq, Pf_seq


def filter_schedule(Ad: Array, Cy: Array, Qd: Array, Rv: Array, P0: Array, n_steps: int) -> tuple[Array, Array, Array]:
    """:func:`gain_schedule` on contiguous copies of its arguments: ``(L, P(k|k-1), P(k|k))``."""
    args: list[Any] = [np.ascontiguousarray(a, dtype=float) for a in (Ad, Cy, Qd, Rv, P0)]
    L, Pp, Pf = run_compiled(gain_schedule, [*args, int(n_steps)])
    return L, Pp, Pf


_COMPILE_LOCK = threading.Lock()
#: Whether this process has said that it compiles (said once).
_ANNOUNCED: list[bool] = []


def run_compiled(kernel: Any, args: list[Any]) -> Any:
    """Call a compiled kernel; when it is neither loaded nor in numba's on-disk cache, say that it compiles first.

    The first call in a process compiles (or loads) under a lock, so threads that call the same kernel at once
    (a batch split over the cores, a threaded Dask worker) never race numba's compiler.
    """
    if not kernel.signatures:
        with _COMPILE_LOCK:
            if not kernel.signatures:
                if not _in_cache(kernel, args) and not _ANNOUNCED:
                    _ANNOUNCED.append(True)
                    sys.stderr.write("ridelab: compiling the simulation kernels (once, ~20-40 s; then loaded from cache)\n")
                from numba import typeof

                kernel.compile(tuple(typeof(a) for a in args))
    return kernel(*args)


def _in_cache(kernel: Any, args: list[Any]) -> bool:
    from numba import typeof

    try:
        sig = tuple(typeof(a) for a in args)
        return kernel._cache.load_overload(sig, kernel.targetctx) is not None
    except Exception:  # numba internals moved: just do not announce
        return True
