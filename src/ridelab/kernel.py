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
from typing import Any

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

#: Feedback kinds of :func:`plant_loop` (as in :mod:`ridelab.simulation`).
OPEN_LOOP, FULL_STATE, ESTIMATED = 0, 1, 2


@njit(cache=True)
def _nl_forces(
    p: Array, rv: Array, Mnl: Array, lim: float, kb: Array, kt: Array, fs: Array, lift_off: bool
) -> tuple[Array, bool, bool, bool, bool, bool]:  # pragma: no cover - compiled
    """Bump-stop and lift-off forces ``[F_bs_f, F_bs_r, f_lift_f, f_lift_r]`` [N] and which are active."""
    q = Mnl @ p
    d0, d1, z0, z1 = q[0], q[1], q[2], q[3]
    c0 = d0 > lim or d0 < -lim
    c1 = d1 > lim or d1 < -lim
    f = np.zeros(4)
    if c0:
        f[0] = -kb[0] * (d0 - lim if d0 > lim else d0 + lim)
    if c1:
        f[1] = -kb[1] * (d1 - lim if d1 > lim else d1 + lim)
    a0 = False
    a1 = False
    if lift_off:
        l0 = kt[0] * (z0 - rv[0]) - fs[0]
        l1 = kt[1] * (z1 - rv[1]) - fs[1]
        a0 = l0 > 0.0
        a1 = l1 > 0.0
        if a0:
            f[2] = l0
        if a1:
            f[3] = l1
    return f, c0 or c1 or a0 or a1, c0, c1, a0, a1


@njit(cache=True)
def _positive_definite(P: Array) -> bool:  # pragma: no cover - compiled
    """Cholesky succeeds (in place on a copy)."""
    n = P.shape[0]
    Lc = np.zeros((n, n))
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
    recursion does, until ``P`` is back at ``P_ss``.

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
    p = p0.copy()
    xp = xp0.copy()
    Pp = P0.copy()
    u_c = np.zeros(nu)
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
        L_ss = np.linalg.solve(S_ss, Cy @ P_ss).T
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
    xf = np.zeros(nx)
    F_now = np.zeros(nu)
    for k in range(n_steps):
        Pst[k] = p
        if lag:
            F_now = p[n_p - nu :].copy()
        else:
            F_now = u_c.copy()
        rk = r[k]
        w_count = 1.0 if k >= count_from else 0.0
        u_cmd = np.zeros(nu)
        if feedback == ESTIMATED:
            fk = _nl_forces(p, rk, Mnl, lim, bump_k, kt, static_load, lift_off)[0]
            y = Cs @ p + Ds_u @ F_now + Ds_nl @ fk + d[k]
            for j in range(ny):
                if k >= stuck_at[j]:
                    if k == stuck_at[j]:
                        held[j] = y[j]
                    y[j] = held[j]
            ok = np.zeros(ny, dtype=np.bool_)
            for j in range(ny):
                ok[j] = np.isfinite(y[j]) and not missing[k, j]
                if not ok[j]:
                    y[j] = 0.0
            nu_k = y - Cy @ xp - Dy @ F_now
            if steady:
                S_diag = S_ss_diag
            else:
                CP = Cy @ Pp
                S_diag = np.zeros(ny)
                for j in range(ny):
                    s = Rv_diag[j]
                    for i in range(nx):
                        s += CP[j, i] * Cy[j, i]
                    S_diag[j] = s
            use = np.zeros(ny, dtype=np.bool_)
            all_ok = True
            for j in range(ny):
                use[j] = ok[j] and nu_k[j] * nu_k[j] <= gate * S_diag[j]
                all_ok = all_ok and ok[j]
            if not partial and not all_ok:
                use[:] = False
            n_use = 0
            for j in range(ny):
                if use[j]:
                    n_use += 1
            if steady and n_use == ny:
                xf = xp + L_ss @ nu_k
                Pf = Pf_ss
            else:
                steady = False
                if n_use > 0:
                    idx = np.nonzero(use)[0]
                    Cu = Cy[idx]
                    Ru = Rv[idx][:, idx]
                    Su = Cu @ Pp @ Cu.T + Ru
                    Lk = np.linalg.solve(Su, Cu @ Pp).T
                    xf = xp + Lk @ nu_k[idx]
                    IKC = eye - Lk @ Cu
                    Pf = IKC @ Pp @ IKC.T + Lk @ Ru @ Lk.T
                    Pf = 0.5 * (Pf + Pf.T)
                else:
                    xf = xp.copy()
                    Pf = Pp.copy()
                if not _positive_definite(Pf + 1e-12 * np.trace(Pf) / nx * eye):
                    w, V = np.linalg.eigh(Pf)
                    Pf = (V * np.maximum(w, 1e-18)) @ V.T
                    counts[7] += w_count
            for j in range(ny):
                used[k, j] = use[j]
            XF[k] = xf
            NU[k] = nu_k
            u_cmd = -(K @ xf)
        elif feedback == FULL_STATE:
            u_cmd = -(K @ (Mp @ p + Mr @ rk))
        for i in range(nu):
            u_c[i] = min(max(u_cmd[i], -force_limit), force_limit)
            if abs(u_cmd[i]) >= force_limit:
                counts[0] += w_count
        if lag:
            F_rec[k] = p[n_p - nu :]
            F_avg = u_c + (p[n_p - nu :] - u_c) * lag_gamma
        else:
            F_rec[k] = u_c
            F_avg = u_c.copy()
        base_u = G1u @ u_c
        done = False
        if active:
            on0 = _nl_forces(p, r0s[k, 0], Mnl, lim, bump_k, kt, static_load, lift_off)[1]
            if not on0:
                a_full = E_full @ p + G1u_full @ u_c + inc_full[k]
                on1 = _nl_forces(a_full, r1s[k, substeps - 1], Mnl, lim, bump_k, kt, static_load, lift_off)[1]
                if not on1:
                    p = a_full
                    contact[:] = False
                    air[:] = False
                    done = True
        if not done:
            for i in range(substeps):
                base = base_u + inc_sub[k, i]
                if active:
                    f0, on0, _, _, _, _ = _nl_forces(p, r0s[k, i], Mnl, lim, bump_k, kt, static_load, lift_off)
                    if on0:
                        a = E @ p + base + G1n @ f0
                    else:
                        a = E @ p + base
                    f1, on1, _, _, _, _ = _nl_forces(a, r1s[k, i], Mnl, lim, bump_k, kt, static_load, lift_off)
                    if on0 or on1:
                        p = a + G2n @ (f1 - f0)
                    else:
                        p = a
                    _, _, c0, c1, a0, a1 = _nl_forces(p, r1s[k, i], Mnl, lim, bump_k, kt, static_load, lift_off)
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
                else:
                    p = E @ p + base
        if feedback == ESTIMATED:
            if commanded:
                xp = Ad @ xf + Bd @ u_c
            else:
                xp = Ad @ xf + Bd @ F_avg
            if not steady:
                Pp = Ad @ Pf @ Ad.T + Qd
                Pp = 0.5 * (Pp + Pp.T)
                if ny > 0 and np.abs(Pp - P_ss).max() <= tol_back:  # back at the fixed point
                    steady = True
                    Pp = P_ss.copy()
    return Pst, F_rec, XF, used, counts, NU


@njit(cache=True)
def covariance_sequence(Ad: Array, Cy: Array, Qd: Array, Rv: Array, P0: Array, n_steps: int) -> tuple[Array, Array]:
    """The filter's ``P(k|k-1)`` and ``P(k|k)`` from the prior ``P(0|-1) = P0`` (Joseph form), shapes (n_steps, n, n).

    The same recursion as :func:`plant_loop` runs when it is not at the steady state (data independent).
    """  # pragma: no cover - compiled
    n = Ad.shape[0]
    Pp_seq = np.empty((n_steps, n, n))
    Pf_seq = np.empty((n_steps, n, n))
    Pp = P0.copy()
    eye = np.eye(n)
    for k in range(n_steps):
        Pp_seq[k] = Pp
        S = Cy @ Pp @ Cy.T + Rv
        Lk = np.linalg.solve(S, Cy @ Pp).T
        IKC = eye - Lk @ Cy
        Pf = IKC @ Pp @ IKC.T + Lk @ Rv @ Lk.T
        Pf = 0.5 * (Pf + Pf.T)
        Pf_seq[k] = Pf
        Pp = Ad @ Pf @ Ad.T + Qd
        Pp = 0.5 * (Pp + Pp.T)
    return Pp_seq, Pf_seq


def run_compiled(kernel: Any, args: list[Any]) -> Any:
    """Call a compiled kernel; when it is neither loaded nor in numba's on-disk cache, say that it compiles first."""
    if not kernel.signatures and not _in_cache(kernel, args):
        sys.stderr.write("ridelab: compiling the simulation kernel (once, ~20 s; later runs load it from the cache)\n")
    return kernel(*args)


def _in_cache(kernel: Any, args: list[Any]) -> bool:
    from numba import typeof

    try:
        sig = tuple(typeof(a) for a in args)
        return kernel._cache.load_overload(sig, kernel.targetctx) is not None
    except Exception:  # numba internals moved: just do not announce
        return True
