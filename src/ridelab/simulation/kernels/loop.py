"""The general compiled closed-loop kernel (numba): limits, faults, gating and covariance recursions.

`plant_loop` advances `R` realisations of the sampled-data loop at once
(the batch axis innermost; one realisation is `R = 1`): the truth plant
(ETD2 substeps that reduce to the exact linear step wherever no limit is
active, see `ridelab.models.nonlinear`), the sensors with their faults,
and the controller: none, state feedback on the true design state, or state
feedback on the estimate of a fault-tolerant Kalman filter (gating, partial
updates, Joseph form, a covariance check every non-steady step). Once every
filter of the batch is steady on a linear, limit-free, healthy loop, it returns
the step and its state, and the caller runs the rest of the record branch-free
in `ridelab.simulation.kernels.linear.linear_steps` (kept out of this kernel: numba
optimises every callee again inside its caller), which also runs on its own
from the first step a loop that is fixed from the start (most runs: that small
kernel compiles in seconds, and this one only when a run needs it). Both are
compiled once (`cache=True`: later processes load them from the cache) and
called through `ridelab.simulation.loop.run_batch`, which picks the kernel (a
chunk of realisations per thread; the kernels release the GIL). The time-varying filter's gain schedule is in
`ridelab.simulation.kernels.schedule`, the road's compiled recursions in `ridelab.roads.kernels`.

Per sample `k` (docs/explanation/method.md#kalman-filter timing): sample `y[k]` (the force applied since
`t_{k-1}` acts), update, compute `u[k]`, clip, hold it over the step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ridelab.models.statespace import Array
from ridelab.simulation.kernels.covariance import PREDICT, _set_lane
from ridelab.simulation.kernels.ops import _combined, _fill, _gemv, _put
from ridelab.simulation.kernels.records import ControllerArrays, PlantArrays, PlantInputs, PlantRecords

__all__: list[str] = []  # internal: no public names (see the API reference)


#: Feedback kinds of `plant_loop` (as in `ridelab.simulation.loop`).
OPEN_LOOP, FULL_STATE, ESTIMATED = 0, 1, 2


@njit(cache=True)
def _any_in(mode: Array, which: int) -> bool:  # pragma: no cover - compiled
    """Whether a lane is in mode `which`."""
    for b in range(mode.size):
        if mode[b] == which:
            return True
    return False


@njit(cache=True)
def _any_other(mode: Array, which: int) -> bool:  # pragma: no cover - compiled
    """Whether a lane is in a mode other than `which`."""
    for b in range(mode.size):
        if mode[b] != which:
            return True
    return False


@njit(cache=True)
def _max_abs_diff(A: Array, B: Array) -> float:  # pragma: no cover - compiled
    """`max |A - B|` over 2-D `A` and `B` (array expressions compile numba's ufunc machinery: seconds)."""
    v = 0.0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            x = abs(A[i, j] - B[i, j])
            if x > v:
                v = x
    return v


#: Filter modes of one realisation in `plant_loop`: the steady gain, the shared gain schedule, its own
#: covariance recursion (after a missing or rejected row, until back at the steady state).
STEADY, SCHEDULED, OWN = 0, 1, 2






@njit(cache=True, nogil=True)
def plant_loop(
    feedback: int, plant: PlantArrays, inp: PlantInputs, ctrl: ControllerArrays, b_lo: int, b_hi: int, rec: PlantRecords,
    q_work: Any, predictive: Any, solver: Any, estimate: Any, own: Any, own_next: Any, substeps_of: Any,
) -> tuple[int, Array, Array, Array]:  # pragma: no cover - compiled
    """`R` realisations of the loop at once, the batch axis innermost; the records (`ridelab.simulation.kernels.records`)
    as `ridelab.simulation.loop.run_controller` builds them (one realisation: `R = 1`).

    Shared by every realisation: the plant, controller and filter matrices, the
    limits and the gain schedule. Per realisation (last axis `R`): `p0` (n_p, R),
    `r` (n, 2, R), `r0s`/`r1s` (n, substeps, 2, R) road at the substep ends,
    `inc_sub` (n, substeps, n_p, R), `inc_full` (n, n_p, R), `d` (n, ny, R),
    `missing` (n, ny, R), `stuck_at` (ny, R), `xp0` (nx, R); `healthy`: no sample is missing,
    stuck or non-finite (the caller knows). A call runs the realisations
    `b_lo <= b < b_hi` (a thread per chunk; each writes only its own columns).

    A semi-active state feedback (`semi`) clips each command to what a damper
    of coefficient `c_lo..c_hi` [N s/m] can give at its relative velocity
    `v = Vrel des` [m/s]: `F in [-c_hi v, -c_lo v]` (never power into the car).

    `P0` is the prior `P(0|-1)`, `P_ss` the steady `P(k|k-1)` (DARE). Each
    realisation's filter is in one of three modes: the steady gain (`P` at
    `P_ss` and every row used: no covariance update), the shared gain schedule
    (time-varying filter from `P0`, data independent: `L_sched[k]` (n_s, nx, ny)
    with the priors `Pp_sched[k]` (n_s + 1, nx, nx), while every row is used), or
    its own Riccati/Joseph recursion (after a missing or gated row, or past the
    schedule), until its `P` is back at `P_ss`. While every realisation runs
    the same gain the step is done for the whole batch at once.

    The results go into the caller's arrays (so that a batch split over threads
    writes into one array, and nothing is allocated per call); a record the caller
    does not need may have no steps (length 0 on its first axis) and is skipped:
    `Pst` (n_steps, n_p, R) plant state; `F_rec` (n_steps, 2, R) force applied
    from t_k [N]; `XF` (n_steps, nx, R) x(k|k); `used` (n_steps, ny, R) rows used;
    `counts` (2 + 3 n_c, R) events, zeroed here: saturated actuator-steps, covariance repairs, then per corner
    bump-stop contacts, lift-offs and airborne substep fractions (see simulate_plant); `NU` (n_steps, ny, R)
    innovations `y - Cy x(k|k-1) - Dy F` (0 where a row is missing).

    `q_work` is the QP solver's work tuple (`ridelab.mpc.solver.solver_work`, this call's own). Six parts are
    compiled apart and passed in as function pointers (so that each compiles on its own, and only for a run that
    needs it): `predictive`, the QP's step (`ridelab.simulation.kernels.predictive`), which calls `solver`
    (`ridelab.mpc.solver.solve_compiled`); `estimate`, the filters' sensors, gating and update
    (`ridelab.simulation.kernels.estimate.estimate_update`), which calls `own` and `own_next`, the filters' own
    covariance update and prediction (`ridelab.simulation.kernels.covariance`); `substeps_of`, the ETD2 substeps of
    a step where a limit is active (`ridelab.simulation.kernels.limits.limit_substeps`).
    """
    (_E, G1u, _G1n, _G2n, E_full, G1u_full, _substeps, force_limit, lag, lag_gamma, Mnl, travel_limit, _bump_k,
     kt, _static_load, lift_off) = plant
    p0, r, _r0s, _r1s, _inc_sub, inc_full = inp
    (K, Mp, Mr, _Cs, _Ds_u, _Ds_nl, _d, _missing, _stuck_at, Ad, Bd, Cy, Dy, Qd, Rv, P0, P_ss, _L_ss, _Pf_ss,
     _S_ss_diag, steady0, L_sched, Pp_sched, xp0, gate, _partial, commanded, count_from, healthy, Vrel, c_lo,
     c_hi, semi, qp) = ctrl
    Pst, F_rec, XF, used, counts, NU, qp_rec = rec
    # (signs folded into the matrices: every product is out (+)= A X)
    neg_Cy, neg_Dy, neg_K = _combined(Cy, -1.0, Cy, 0.0), _combined(Dy, -1.0, Dy, 0.0), _combined(K, -1.0, K, 0.0)
    n_steps = r.shape[0]
    n_p = p0.shape[0]
    o = b_lo  # this call's realisations: b_lo <= o + b < b_hi
    R = b_hi - b_lo
    nx = Ad.shape[0]
    ny = Cy.shape[0]
    n_f = G1u.shape[1]  # forces (actuators)
    nc = kt.size
    nr = r.shape[1]
    rec_p, rec_f, rec_x, rec_u, rec_nu = (Pst.shape[0] > 0, F_rec.shape[0] > 0, XF.shape[0] > 0, used.shape[0] > 0,
                                          NU.shape[0] > 0)  # fmt: skip
    for i in range(counts.shape[0]):
        for b in range(R):
            counts[i, o + b] = 0.0
    # state and work buffers: the loop allocates nothing on the steady, limit-free step
    p = p0[:, o : o + R].copy()
    p_new = np.empty((n_p, R))
    xp = xp0[:, o : o + R].copy()
    rk_b = np.zeros((nr, R))
    xf = np.zeros((nx, R))
    des = np.zeros((Mp.shape[0], R))
    v_rel = np.zeros((n_f, R))
    u_c = np.zeros((n_f, R))
    u_cmd = np.zeros((n_f, R))
    F_now = np.zeros((n_f, R))
    F_avg = np.zeros((n_f, R))
    y = np.zeros((ny, R))
    nu_k = np.zeros((ny, R))
    use = np.zeros((ny, R), dtype=np.bool_)
    held = np.zeros((ny, R))
    n_use = np.zeros(R, dtype=np.int64)
    contact = np.zeros((nc, R), dtype=np.bool_)
    dz = np.zeros((2 * nc, R))  # Mnl p at t_k and (dz_new) at the end of the step
    dz_new = np.zeros((2 * nc, R))
    air = np.zeros((nc, R), dtype=np.bool_)
    # one realisation's column buffers (the per-realisation paths)
    pc = np.empty(n_p)
    a = np.empty(n_p)
    rc = np.empty(nr)
    uc = np.empty(n_f)
    zc = np.empty(2 * nc)
    f0 = np.zeros(2 * nc)
    f1 = np.zeros(2 * nc)
    fk = np.zeros(2 * nc)
    on = np.zeros(2 * nc, dtype=np.bool_)
    cols = (pc, a, rc, uc, zc, f0, f1, on)
    lim = travel_limit
    active = np.isfinite(lim) or lift_off
    Rv_diag = np.zeros(ny)
    for j in range(ny):
        Rv_diag[j] = Rv[j, j]
    # the steady filter (DARE fixed point: L_ss, Pf_ss, S_ss_diag and whether the prior is at it, steady0, come
    # taken from the KalmanDesign: ridelab.simulation.arrays.steady_filter; linear algebra here would cost the compile seconds)
    tol_back = 1e-9 * _max_abs_diff(P_ss, np.zeros(P_ss.shape)) if ny > 0 else 0.0  # (1e-9 max|P_ss|)
    n_s = L_sched.shape[0]
    mode0 = STEADY if steady0 else (SCHEDULED if n_s > 0 else OWN)
    mode = np.full(R, mode0, dtype=np.int64)
    # each realisation's own covariances (mode OWN), and the buffers of its update and prediction
    # (lanes: the batch axis innermost, so that the recursions of all realisations run vectorised side by side)
    Pp_own = np.empty((nx, nx, R))
    Pf_own = np.empty((nx, nx, R))
    for b in range(R):
        _set_lane(Pp_own, b, P0)
        _set_lane(Pf_own, b, P0)
    S_sched_diag = np.zeros(ny)
    work = (np.zeros((nx, R)), np.zeros((nx, R)), np.zeros((nx, R)), np.zeros(R), np.zeros(R), np.zeros(R))
    HT_own = np.zeros((ny, nx, R))  # (Pp Cy')' of each realisation's own prior
    S_own = np.zeros((ny, R))
    dx = np.zeros((nx, R))
    T_pred = np.zeros((nx, nx, R))
    U_pred = np.zeros((nx, nx, R))
    Lc_buf = np.zeros((nx, nx, R))
    dev = np.zeros(R)
    jit = np.zeros(R)
    inv = np.zeros(R)
    pd_ok = np.ones(R, dtype=np.bool_)
    mats = (Cy, Ad, Qd, P_ss)
    bufs = (Pp_own, Pf_own, HT_own, S_own, Rv_diag, dx, work, Lc_buf, jit, inv, pd_ok, T_pred, U_pred, dev)
    sense = (y, nu_k, use, held, n_use, S_sched_diag, mode, neg_Cy, neg_Dy, zc, rc, fk, on)
    # a linear, limit-free loop with healthy sensors and no gate is time invariant once every filter of the batch is
    # steady: the rest of the record runs branch-free (`healthy`: no missing, stuck or non-finite sample)
    invariant = (healthy and not active and not lag and not np.isfinite(force_limit) and gate == np.inf and not semi
                 and not qp.on)  # fmt: skip
    # a predictive law (qp.on): each realisation's moves, working set and violated soft rows (warm starts), the
    # solver's buffers and its statistics (ridelab.simulation.kernels.records.QP_ROWS)
    nw = qp.lo.shape[0] + qp.c_lo.shape[0]
    Zq = np.zeros((R, nw))
    Wq = np.zeros((R, nw + qp.d_hi.shape[0]), dtype=np.int8)
    uq = np.zeros(n_f)
    xq = np.zeros(qp.Fw.shape[1])
    gq = np.zeros(2 * nw)
    rec_qp = qp_rec.shape[0] > 0
    if rec_qp:
        for i in range(qp_rec.shape[0]):
            for b in range(R):
                qp_rec[i, o + b] = 0.0
    for k in range(n_steps):
        if invariant and (feedback != ESTIMATED or (ny > 0 and not _any_other(mode, STEADY))):
            return k, p, xp, u_c  # the rest is the fixed recursion: the caller runs linear_steps from step k
        if rec_p:
            _put(Pst, k, o, p)
        for i in range(n_f):
            for b in range(R):
                F_now[i, b] = p[n_p - n_f + i, b] if lag else u_c[i, b]
        w_count = 1.0 if k >= count_from else 0.0
        if active:  # deflections and wheel heights of every realisation at t_k (Mnl p)
            _gemv(Mnl, p, dz, False)
        if feedback == ESTIMATED:
            estimate(k, o, w_count, plant, inp, ctrl, p, F_now, dz, xp, xf, sense, mats, bufs, own, own_next, counts)
            if rec_u:
                _put(used, k, o, use)
            if rec_nu:
                _put(NU, k, o, nu_k)
            if rec_x:
                _put(XF, k, o, xf)
            _gemv(neg_K, xf, u_cmd, False)
            if qp.on:
                predictive(qp, xf, Zq, Wq, xq, gq, q_work, u_cmd, u_c, uq, k > 0, qp_rec, o, w_count, rec_qp, solver)
        elif feedback == FULL_STATE:
            _gemv(Mp, p, des, False)
            for i in range(nr):
                for b in range(R):
                    rk_b[i, b] = r[k, i, b + o]
            _gemv(Mr, rk_b, des, True)
            _gemv(neg_K, des, u_cmd, False)
            if qp.on:
                predictive(qp, des, Zq, Wq, xq, gq, q_work, u_cmd, u_c, uq, k > 0, qp_rec, o, w_count, rec_qp, solver)
            if semi:  # a damper only dissipates: F in [-c_hi v, -c_lo v] with v its relative velocity
                _gemv(Vrel, des, v_rel, False)
                for i in range(n_f):
                    for b in range(R):
                        damp_hi = -c_hi * v_rel[i, b]
                        damp_lo = -c_lo * v_rel[i, b]
                        u_cmd[i, b] = min(max(u_cmd[i, b], min(damp_hi, damp_lo)), max(damp_hi, damp_lo))
        else:
            _fill(u_cmd, 0.0)
        for i in range(n_f):
            for b in range(R):
                uc_ib = min(max(u_cmd[i, b], -force_limit), force_limit)
                u_c[i, b] = uc_ib
                if abs(u_cmd[i, b]) >= force_limit or (qp.on and (u_cmd[i, b] <= qp.lo[i] or u_cmd[i, b] >= qp.hi[i])):
                    counts[0, b + o] += w_count
                F_avg[i, b] = uc_ib + (p[n_p - n_f + i, b] - uc_ib) * lag_gamma if lag else uc_ib
                if rec_f:
                    F_rec[k, i, b + o] = p[n_p - n_f + i, b] if lag else uc_ib
        # the whole step at once (exact linear step) unless a limit is active at either end
        _gemv(E_full, p, p_new, False)
        _gemv(G1u_full, u_c, p_new, True)
        ik = inc_full[k]
        for i in range(n_p):
            for b in range(R):
                p_new[i, b] += ik[i, b + o]
        if active:  # a limit active at either end of the step: substeps
            substeps_of(plant, inp, k, o, p, p_new, u_c, dz, dz_new, contact, air, counts, w_count, cols)
        p, p_new = p_new, p
        if feedback == ESTIMATED:
            _gemv(Ad, xf, xp, False)
            _gemv(Bd, u_c if commanded else F_avg, xp, True)
            # Pp = Ad Pf Ad' + Qd, side by side; a realisation back at the fixed point returns to the steady gain
            if _any_in(mode, OWN):
                own_next(PREDICT, 0, mats, bufs, use, nu_k)
                for b in range(R):
                    if mode[b] == OWN and ny > 0 and dev[b] <= tol_back:
                        mode[b] = STEADY
            # then the schedule's next prior (after the prediction above, which is of the lanes already in their own
            # recursion): past the schedule's end a lane continues from it in its own recursion, or it is steady
            if k + 1 < Pp_sched.shape[0]:
                Pn = Pp_sched[k + 1]
                back = _max_abs_diff(Pn, P_ss) <= tol_back
                for b in range(R):
                    if mode[b] == SCHEDULED:
                        if back:
                            mode[b] = STEADY
                        elif k + 1 >= n_s:
                            mode[b] = OWN
                            _set_lane(Pp_own, b, Pn)
    return n_steps, p, xp, u_c
