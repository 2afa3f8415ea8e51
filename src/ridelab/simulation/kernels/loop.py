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
chunk of realisations per thread; the kernels release the GIL). The module also holds
the time-varying filter's gain schedule (`gain_schedule`); the road's
compiled recursions are in `ridelab.roads.kernels`.

Per sample `k` (docs/explanation/method.md#kalman-filter timing): sample `y[k]` (the force applied since
`t_{k-1}` acts), update, compute `u[k]`, clip, hold it over the step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ridelab.models.statespace import Array
from ridelab.mpc.solver import solver_work
from ridelab.simulation.kernels.ops import _combined, _copy, _fill, _gemv, _put
from ridelab.simulation.kernels.records import ControllerArrays, PlantArrays, PlantInputs, PlantRecords

__all__: list[str] = []  # internal: no public names (see the API reference)

#: Floating-point licences of the branch-free tail: reassociation (vectorised dot products) and fused multiply-add;
#: NaN and infinity keep their meaning.
_FAST = {"reassoc", "contract"}

#: Below this many lanes the covariance recursions run lane by lane with the matrix rows innermost (a loop along
#: the lanes of one or two iterations costs more than its work); from it on, along the lanes (vectorised).
FEW = 4

#: Feedback kinds of `plant_loop` (as in `ridelab.simulation.loop`).
OPEN_LOOP, FULL_STATE, ESTIMATED = 0, 1, 2


@njit(cache=True)
def _mv(A: Array, x: Array, out: Array, sign: float, add: bool) -> None:  # pragma: no cover - compiled
    """`out = sign A x` or `out += sign A x`, without allocating."""
    for i in range(A.shape[0]):
        acc = 0.0
        for j in range(A.shape[1]):
            acc += A[i, j] * x[j]
        if add:
            out[i] += sign * acc
        else:
            out[i] = sign * acc


@njit(cache=True)
def _nl_forces(
    p: Array,
    rv: Array,
    Mnl: Array,
    lim: float,
    kb: Array,
    kt: Array,
    fs: Array,
    lift_off: bool,
    z: Array,
    f: Array,
    on: Array,
) -> bool:  # pragma: no cover - compiled
    """`_nl_from` at the plant state `p`: `z = Mnl p` (into `z`) first."""
    for i in range(Mnl.shape[0]):
        acc = 0.0
        for j in range(p.size):
            acc += Mnl[i, j] * p[j]
        z[i] = acc
    return _nl_from(z, rv, lim, kb, kt, fs, lift_off, f, on)


@njit(cache=True)
def _nl_from(
    z: Array, rv: Array, lim: float, kb: Array, kt: Array, fs: Array, lift_off: bool, f: Array, on: Array
) -> bool:  # pragma: no cover - compiled
    """Bump-stop and lift-off forces `f = [F_bs per corner, f_lift per corner]` [N] (into `f`) from the
    deflections and wheel heights `z = [delta per corner, zu per corner]` [m] (`Mnl p`) and the road heights
    `rv` [m] under the corners; `on` (2 n_c) says which are active (contact per corner, then airborne per
    corner). Returns whether any is.
    """
    nc = kt.size
    any_on = False
    for c in range(nc):
        d = z[c]
        hit = d > lim or d < -lim
        f[c] = -kb[c] * (d - lim if d > lim else d + lim) if hit else 0.0
        lift = False
        f[nc + c] = 0.0
        if lift_off:
            load = kt[c] * (z[nc + c] - rv[c]) - fs[c]
            lift = load > 0.0
            if lift:
                f[nc + c] = load
        on[c] = hit
        on[nc + c] = lift
        any_on = any_on or hit or lift
    return any_on


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _rows(M: Array, X: Array, Y: Array) -> None:  # pragma: no cover - compiled
    """`Y = M X` for `X` (n_in, m) and `Y` (n_out, m) whose rows hold every lane side by side (the flat views of
    (n, k, R) arrays): each output row a sum of contiguous input rows (vectorised for one lane as for many; zeros of
    `M` skipped).
    """
    n_out, n_in = M.shape
    m = X.shape[1]
    for i in range(n_out):
        for t in range(m):
            Y[i, t] = 0.0
        for q in range(n_in):
            c = M[i, q]
            if c != 0.0:
                for t in range(m):
                    Y[i, t] += c * X[q, t]


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _cross_lanes(Pp: Array, Cy: Array, Rv_diag: Array, HT: Array, S: Array) -> None:  # pragma: no cover - compiled
    """`H' = Cy Pp` (ny, nx, R) (`H = Pp Cy'`, `Pp` symmetric) and the prior innovation variances
    `S_jj = Cy_j H_j + Rv_jj` (ny, R) of every lane, into the buffers.
    """
    nx, _, R = Pp.shape
    ny = Cy.shape[0]
    _rows(Cy, Pp.reshape(nx, nx * R), HT.reshape(ny, nx * R))
    if R < FEW:
        for b in range(R):
            for j in range(ny):
                acc = Rv_diag[j]
                for i in range(nx):
                    acc += Cy[j, i] * HT[j, i, b]
                S[j, b] = acc
        return
    for j in range(ny):
        for b in range(R):
            S[j, b] = Rv_diag[j]
        for i in range(nx):
            c = Cy[j, i]
            if c != 0.0:
                for b in range(R):
                    S[j, b] += c * HT[j, i, b]


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _update_lanes(
    Pp: Array, HT: Array, Cy: Array, Rv_diag: Array, use: Array, nu: Array, Pf: Array, dx: Array, w: Any
) -> None:  # pragma: no cover - compiled
    """The update with the used rows of every lane, one scalar row after the other in Joseph form.

    With a diagonal `Rv` the update with the used rows equals their scalar
    updates one after the other (sequential processing: Bierman, *Factorization
    Methods for Discrete Sequential Estimation*, 1977, ch. II; Grewal & Andrews,
    *Kalman Filtering*, 4th ed., sec. 4.2). For each used row `a`, from the
    current `P` and `dx` (`h = P Cy_a'`, `s = Cy_a h + Rv_aa`, `L = h / s`):

    ```text
    dx += L (nu_a - Cy_a dx)
    P   = (I - L Cy_a) P (I - L Cy_a)' + L Rv_aa L'  =  P + L (s L - h)' - h L'
    ```

    (the Joseph form expanded: the same polynomial in the gain, so just as
    insensitive to an error in it). An unused row has `L = 0` in its lanes, so
    the lanes run branch-free; a row no lane uses is skipped. Into `Pf`
    (nx, nx, R) and `dx` (nx, R) = `x(k|k) - x(k|k-1)`, from the prior `Pp`
    and `H' = Cy Pp` (`_cross_lanes`); `use`, `nu` (ny, R); `w`
    holds the work buffers `(h, L, T, s, e, g)`: three (nx, R), three (R,).
    """
    h, L, T, s, e, g = w
    nx, _, R = Pp.shape
    ny = Cy.shape[0]
    Pf2 = Pf.reshape(nx, nx * R)
    Pp2 = Pp.reshape(nx, nx * R)
    for i in range(nx):
        for t in range(nx * R):
            Pf2[i, t] = Pp2[i, t]
        for b in range(R):
            dx[i, b] = 0.0
    fresh = True  # no row applied yet: P is the prior, whose H is known
    for a in range(ny):
        any_used = False
        for b in range(R):
            any_used = any_used or use[a, b]
        if not any_used:
            continue
        if fresh:
            for i in range(nx):
                for b in range(R):
                    h[i, b] = HT[a, i, b]
        else:  # h = P Cy_a' = Cy_a P (P symmetric)
            _rows(Cy[a : a + 1], Pf2, h.reshape(1, nx * R))
        fresh = False
        for b in range(R):  # s, and the innovation left after the rows before: e = nu_a - Cy_a dx
            s[b] = Rv_diag[a]
            e[b] = nu[a, b]
        if R < FEW:
            for b in range(R):
                sb = s[b]
                eb = e[b]
                for i in range(nx):
                    c = Cy[a, i]
                    sb += c * h[i, b]
                    eb -= c * dx[i, b]
                s[b] = sb
                e[b] = eb
        else:
            for i in range(nx):
                c = Cy[a, i]
                if c != 0.0:
                    for b in range(R):
                        s[b] += c * h[i, b]
                        e[b] -= c * dx[i, b]
        for b in range(R):  # 1/s on a used row, 0 on an unused one
            g[b] = 1.0 / s[b] if use[a, b] else 0.0
        for i in range(nx):  # L = h / s, T = s L - h, dx += L e
            for b in range(R):
                li = h[i, b] * g[b]
                L[i, b] = li
                T[i, b] = s[b] * li - h[i, b]
                dx[i, b] += li * e[b]
        # P += L T' - h L' (lane by lane: along the rows of one lane, or along the lanes when there are several)
        if R < 4:
            for b in range(R):
                for i in range(nx):
                    li = L[i, b]
                    hi = h[i, b]
                    for j in range(nx):
                        Pf[i, j, b] += li * T[j, b] - hi * L[j, b]
        else:
            for i in range(nx):
                for j in range(nx):
                    for b in range(R):
                        Pf[i, j, b] += L[i, b] * T[j, b] - h[i, b] * L[j, b]
    _symmetric(Pf)


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _symmetric(P: Array) -> None:  # pragma: no cover - compiled
    """Each lane of `P` (n, n, R) made symmetric to the last bit (the mean of its two triangles)."""
    n, _, R = P.shape
    if R < FEW:
        for b in range(R):
            for i in range(n):
                for j in range(i + 1, n):
                    v = 0.5 * (P[i, j, b] + P[j, i, b])
                    P[i, j, b] = v
                    P[j, i, b] = v
        return
    for i in range(n):
        for j in range(i + 1, n):
            for b in range(R):
                v = 0.5 * (P[i, j, b] + P[j, i, b])
                P[i, j, b] = v
                P[j, i, b] = v


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _predict_lanes(Ad: Array, Pf: Array, Qd: Array, T: Array, U: Array, Pp: Array, P_ss: Array, dev: Array) -> None:
    """`Pp = Ad Pf Ad' + Qd` of every lane and its `dev = max |Pp - P_ss|`, into the buffers (`T`, `U`
    (nx, nx, R) work): `T = Ad Pf`, `U = T' = Pf Ad'` (lane by lane), `Pp = Ad U`, symmetric to the last bit.
    """  # pragma: no cover - compiled
    nx, _, R = Pf.shape
    _rows(Ad, Pf.reshape(nx, nx * R), T.reshape(nx, nx * R))
    if R < FEW:
        for b in range(R):
            for i in range(nx):
                for j in range(nx):
                    U[j, i, b] = T[i, j, b]
    else:
        for i in range(nx):
            for j in range(nx):
                for b in range(R):
                    U[j, i, b] = T[i, j, b]
    _rows(Ad, U.reshape(nx, nx * R), Pp.reshape(nx, nx * R))
    if R < FEW:
        for b in range(R):
            d = 0.0
            for i in range(nx):
                for j in range(i, nx):
                    v = 0.5 * (Pp[i, j, b] + Pp[j, i, b]) + 0.5 * (Qd[i, j] + Qd[j, i])
                    Pp[i, j, b] = v
                    Pp[j, i, b] = v
                    d = max(d, abs(v - P_ss[i, j]))
            dev[b] = d
        return
    for b in range(R):
        dev[b] = 0.0
    for i in range(nx):
        for j in range(i, nx):
            q0 = 0.5 * (Qd[i, j] + Qd[j, i])
            for b in range(R):
                v = 0.5 * (Pp[i, j, b] + Pp[j, i, b]) + q0
                Pp[i, j, b] = v
                Pp[j, i, b] = v
                dev[b] = max(dev[b], abs(v - P_ss[i, j]))


@njit(fastmath=_FAST, error_model="numpy", cache=True)
def _definite_lanes(P: Array, Lc: Array, jit: Array, inv: Array, ok: Array) -> None:  # pragma: no cover - compiled
    """Whether each lane's `P + 1e-12 tr(P)/nx I` has a Cholesky factor (into `ok` (R,); `Lc` (nx, nx, R),
    `jit` and `inv` (R,) work).
    """
    nx, _, R = P.shape
    if R < FEW:  # lane by lane, the rows innermost
        for b in range(R):
            tr = 0.0
            for i in range(nx):
                tr += P[i, i, b]
            jb = tr * (1e-12 / nx)
            good = True
            for j in range(nx):
                s = P[j, j, b] + jb
                for q in range(j):
                    s -= Lc[j, q, b] * Lc[j, q, b]
                if not s > 0.0:  # (also NaN)
                    good = False
                    s = 1.0
                Lc[j, j, b] = np.sqrt(s)
                r = 1.0 / Lc[j, j, b]
                for i in range(j + 1, nx):
                    t = P[i, j, b]
                    for q in range(j):
                        t -= Lc[i, q, b] * Lc[j, q, b]
                    Lc[i, j, b] = t * r
            ok[b] = good
        return
    for b in range(R):
        ok[b] = True
        jit[b] = 0.0
    for i in range(nx):
        for b in range(R):
            jit[b] += P[i, i, b]
    for b in range(R):
        jit[b] *= 1e-12 / nx
    for j in range(nx):
        for b in range(R):
            inv[b] = P[j, j, b] + jit[b]
        for q in range(j):
            for b in range(R):
                inv[b] -= Lc[j, q, b] * Lc[j, q, b]
        for b in range(R):
            s = inv[b]
            if not s > 0.0:  # (also NaN)
                ok[b] = False
                s = 1.0
            Lc[j, j, b] = np.sqrt(s)
            inv[b] = 1.0 / Lc[j, j, b]
        for i in range(j + 1, nx):
            for b in range(R):
                Lc[i, j, b] = P[i, j, b]
            for q in range(j):
                for b in range(R):
                    Lc[i, j, b] -= Lc[i, q, b] * Lc[j, q, b]
            for b in range(R):
                Lc[i, j, b] *= inv[b]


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
def _max_abs_diff(A: Array, B: Array, diff: bool) -> float:  # pragma: no cover - compiled
    """`max |A - B|` (`diff`), or `max |A|`, over 2-D `A` (array expressions compile numba's ufunc
    machinery: seconds).
    """
    v = 0.0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            x = abs(A[i, j] - B[i, j]) if diff else abs(A[i, j])
            if x > v:
                v = x
    return v


@njit(cache=True)
def _clip_lane(P: Array, b: int) -> None:  # pragma: no cover - compiled
    """Lane `b` of `P` (nx, nx, R) with its eigenvalues clipped at 1e-18, in place."""
    w, V = np.linalg.eigh(np.ascontiguousarray(P[:, :, b]))
    n = w.size
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += V[i, k] * max(w[k], 1e-18) * V[j, k]
            P[i, j, b] = acc


#: Filter modes of one realisation in `plant_loop`: the steady gain, the shared gain schedule, its own
#: covariance recursion (after a missing or rejected row, until back at the steady state).
STEADY, SCHEDULED, OWN = 0, 1, 2


@njit(cache=True)
def _set_lane(P: Array, b: int, M: Array) -> None:  # pragma: no cover - compiled
    """`P[:, :, b] = M`."""
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            P[i, j, b] = M[i, j]


@njit(cache=True)
def _col(X: Array, b: int, out: Array) -> Array:  # pragma: no cover - compiled
    """Column `b` of `X` (n, R) into the vector `out`."""
    for i in range(X.shape[0]):
        out[i] = X[i, b]
    return out




@njit(cache=True, nogil=True)
def plant_loop(
    feedback: int, plant: PlantArrays, inp: PlantInputs, ctrl: ControllerArrays, b_lo: int, b_hi: int, rec: PlantRecords,
    predictive: Any,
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
    """
    (E, G1u, G1n, G2n, E_full, G1u_full, substeps, force_limit, lag, lag_gamma, Mnl, travel_limit, bump_k,
     kt, static_load, lift_off) = plant
    p0, r, r0s, r1s, inc_sub, inc_full = inp
    (K, Mp, Mr, Cs, Ds_u, Ds_nl, d, missing, stuck_at, Ad, Bd, Cy, Dy, Qd, Rv, P0, P_ss, L_ss, _Pf_ss,
     S_ss_diag, steady0, L_sched, Pp_sched, xp0, gate, partial, commanded, count_from, healthy, Vrel, c_lo,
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
    h_frac = 1.0 / substeps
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
    lim = travel_limit
    active = np.isfinite(lim) or lift_off
    Rv_diag = np.zeros(ny)
    for j in range(ny):
        Rv_diag[j] = Rv[j, j]
    # the steady filter (DARE fixed point: L_ss, Pf_ss, S_ss_diag and whether the prior is at it, steady0, come
    # taken from the KalmanDesign: ridelab.simulation.arrays.steady_filter; linear algebra here would cost the compile seconds)
    tol_back = 1e-9 * _max_abs_diff(P_ss, np.zeros((1, 1)), False) if ny > 0 else 0.0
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
    # a linear, limit-free loop with healthy sensors and no gate is time invariant once every filter of the batch is
    # steady: the rest of the record runs branch-free (`healthy`: no missing, stuck or non-finite sample)
    invariant = (healthy and not active and not lag and not np.isfinite(force_limit) and gate == np.inf and not semi
                 and not qp.on)  # fmt: skip
    # a predictive law (qp.on): each realisation's moves, working set and violated soft rows (warm starts), the
    # solver's buffers and its statistics (ridelab.simulation.kernels.records.QP_ROWS)
    nz, ns_q = qp.lo.shape[0], qp.c_lo.shape[0]
    Zq = np.zeros((R, nz))
    Wq = np.zeros((R, nz), dtype=np.int8)
    Vq = np.zeros((R, ns_q), dtype=np.int8)
    xq = np.zeros(qp.F.shape[1])
    gq = np.zeros(nz)
    q_work = solver_work(nz, ns_q)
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
            # y = Cs p + Ds_u F + Ds_nl f_nl + d[k]
            _gemv(Cs, p, y, False)
            _gemv(Ds_u, F_now, y, True)
            if active:
                for b in range(R):
                    _nl_from(_col(dz, b, zc), _col(r[k], b + o, rc), lim, bump_k, kt, static_load, lift_off, fk, on)
                    for j in range(ny):
                        acc = 0.0
                        for q in range(2 * nc):
                            acc += Ds_nl[j, q] * fk[q]
                        y[j, b] += acc
            dk = d[k]
            mk = missing[k]
            for j in range(ny):
                for b in range(R):
                    yj = y[j, b] + dk[j, b + o]
                    if k >= stuck_at[j, b + o]:
                        if k == stuck_at[j, b + o]:
                            held[j, b] = yj
                        yj = held[j, b]
                    ok = np.isfinite(yj) and not mk[j, b + o]
                    y[j, b] = yj if ok else 0.0
                    use[j, b] = ok
            # innovation nu = y - Cy xp - Dy F
            for j in range(ny):
                for b in range(R):
                    nu_k[j, b] = y[j, b]
            _gemv(neg_Cy, xp, nu_k, True)
            _gemv(neg_Dy, F_now, nu_k, True)
            Pp_k = Pp_sched[k] if k < Pp_sched.shape[0] else P_ss
            if k < n_s:
                for j in range(ny):
                    acc = 0.0
                    for i in range(nx):
                        for q in range(nx):
                            acc += Cy[j, i] * Pp_k[i, q] * Cy[j, q]
                    S_sched_diag[j] = Rv_diag[j] + acc
            # rows kept: present and inside the gate nu_j^2 <= gate S_jj (S_jj = Rv_jj + Cy_j Pp Cy_j' in mode OWN,
            # with H = Pp Cy' kept for the update)
            if _any_in(mode, OWN):
                _cross_lanes(Pp_own, Cy, Rv_diag, HT_own, S_own)
            uniform = True
            for b in range(R):
                mb = mode[b]
                all_ok = True
                for j in range(ny):
                    all_ok = all_ok and use[j, b]
                for j in range(ny):
                    if mb == STEADY:
                        s_jj = S_ss_diag[j]
                    elif mb == SCHEDULED:
                        s_jj = S_sched_diag[j]
                    else:
                        s_jj = S_own[j, b]
                    use[j, b] = use[j, b] and nu_k[j, b] * nu_k[j, b] <= gate * s_jj
                n_b = 0
                for j in range(ny):
                    if not partial and not all_ok:
                        use[j, b] = False
                    if use[j, b]:
                        n_b += 1
                n_use[b] = n_b
                uniform = uniform and mb == mode[0] and mb != OWN and n_b == ny
            if uniform and R > 0:  # the whole batch on one gain: xf = xp + L nu
                L_k = L_ss if mode[0] == STEADY else L_sched[k]
                for i in range(nx):
                    for b in range(R):
                        xf[i, b] = xp[i, b]
                _gemv(L_k, nu_k, xf, True)
            else:
                entered = False
                for b in range(R):
                    mb = mode[b]
                    if mb != OWN and n_use[b] == ny:
                        L_k = L_ss if mb == STEADY else L_sched[k]
                        for i in range(nx):
                            acc = xp[i, b]
                            for j in range(ny):
                                acc += L_k[i, j] * nu_k[j, b]
                            xf[i, b] = acc
                        continue
                    # a row missing or gated: this realisation's own recursion from its prior
                    if mb == STEADY:
                        _set_lane(Pp_own, b, P_ss)
                    elif mb == SCHEDULED:
                        _set_lane(Pp_own, b, Pp_k)
                    entered = entered or mb != OWN
                    mode[b] = OWN
                # the own updates, side by side (sequential rows, Joseph form), and their covariance checks (every
                # lane is computed; those not in their own recursion are ignored)
                if _any_in(mode, OWN):
                    if entered:
                        _cross_lanes(Pp_own, Cy, Rv_diag, HT_own, S_own)
                    _update_lanes(Pp_own, HT_own, Cy, Rv_diag, use, nu_k, Pf_own, dx, work)
                    _definite_lanes(Pf_own, Lc_buf, jit, inv, pd_ok)
                    for b in range(R):
                        if mode[b] != OWN:
                            continue
                        for i in range(nx):
                            xf[i, b] = xp[i, b] + dx[i, b]
                        if not pd_ok[b]:  # keep P(k|k) positive definite
                            _clip_lane(Pf_own, b)
                            counts[1, b + o] += w_count
            if rec_u:
                _put(used, k, o, use)
            if rec_nu:
                _put(NU, k, o, nu_k)
            if rec_x:
                _put(XF, k, o, xf)
            _gemv(neg_K, xf, u_cmd, False)
            if qp.on:
                predictive(qp, xf, Zq, Wq, Vq, xq, gq, q_work, u_cmd, k > 0, qp_rec, o, w_count, rec_qp)
        elif feedback == FULL_STATE:
            _gemv(Mp, p, des, False)
            for i in range(nr):
                for b in range(R):
                    rk_b[i, b] = r[k, i, b + o]
            _gemv(Mr, rk_b, des, True)
            _gemv(neg_K, des, u_cmd, False)
            if qp.on:
                predictive(qp, des, Zq, Wq, Vq, xq, gq, q_work, u_cmd, k > 0, qp_rec, o, w_count, rec_qp)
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
            _gemv(Mnl, p_new, dz_new, False)
            for b in range(R):
                on0 = _nl_from(_col(dz, b, zc), _col(r0s[k, 0], b + o, rc), lim, bump_k, kt, static_load, lift_off, f0,
                               on)  # fmt: skip
                on1 = _nl_from(_col(dz_new, b, zc), _col(r1s[k, substeps - 1], b + o, rc), lim, bump_k, kt,
                               static_load, lift_off, f1, on)  # fmt: skip
                if not on0 and not on1:
                    for c in range(nc):
                        contact[c, b] = False
                        air[c, b] = False
                    continue
                # substeps (ETD2) for this realisation
                _col(p, b, pc)
                _col(u_c, b, uc)
                for i in range(substeps):
                    on0 = _nl_forces(pc, _col(r0s[k, i], b + o, rc), Mnl, lim, bump_k, kt, static_load, lift_off, zc, f0,
                                     on)  # fmt: skip
                    _mv(E, pc, a, 1.0, False)
                    _mv(G1u, uc, a, 1.0, True)
                    for j in range(n_p):
                        a[j] += inc_sub[k, i, j, b + o]
                    if on0:
                        _mv(G1n, f0, a, 1.0, True)
                    _col(r1s[k, i], b + o, rc)
                    on1 = _nl_forces(a, rc, Mnl, lim, bump_k, kt, static_load, lift_off, zc, f1, on)
                    for j in range(n_p):
                        pc[j] = a[j]
                    if on0 or on1:
                        for j in range(2 * nc):
                            f1[j] -= f0[j]
                        _mv(G2n, f1, pc, 1.0, True)
                    _nl_forces(pc, rc, Mnl, lim, bump_k, kt, static_load, lift_off, zc, f0, on)
                    for c in range(nc):  # counts: [saturation, repairs, contacts per corner, lift-offs, airborne]
                        if on[c] and not contact[c, b]:
                            counts[2 + c, b + o] += w_count
                        if on[nc + c] and not air[c, b]:
                            counts[2 + nc + c, b + o] += w_count
                        if on[nc + c]:
                            counts[2 + 2 * nc + c, b + o] += w_count * h_frac
                        contact[c, b] = on[c]
                        air[c, b] = on[nc + c]
                for j in range(n_p):
                    p_new[j, b] = pc[j]
        p, p_new = p_new, p
        if feedback == ESTIMATED:
            _gemv(Ad, xf, xp, False)
            _gemv(Bd, u_c if commanded else F_avg, xp, True)
            # Pp = Ad Pf Ad' + Qd, side by side; a realisation back at the fixed point returns to the steady gain
            if _any_in(mode, OWN):
                _predict_lanes(Ad, Pf_own, Qd, T_pred, U_pred, Pp_own, P_ss, dev)
                for b in range(R):
                    if mode[b] == OWN and ny > 0 and dev[b] <= tol_back:
                        mode[b] = STEADY
            # then the schedule's next prior (after the prediction above, which is of the lanes already in their own
            # recursion): past the schedule's end a lane continues from it in its own recursion, or it is steady
            if k + 1 < Pp_sched.shape[0]:
                Pn = Pp_sched[k + 1]
                back = _max_abs_diff(Pn, P_ss, True) <= tol_back
                for b in range(R):
                    if mode[b] == SCHEDULED:
                        if back:
                            mode[b] = STEADY
                        elif k + 1 >= n_s:
                            mode[b] = OWN
                            _set_lane(Pp_own, b, Pn)
    return n_steps, p, xp, u_c



@njit(cache=True)
def _mm(A: Array, B: Array, out: Array, transpose_b: bool) -> None:  # pragma: no cover - compiled
    """`out = A B` (or `A B'`) in loops (numba's BLAS-backed products cost seconds of compile each)."""
    n, k = A.shape
    m = B.shape[0] if transpose_b else B.shape[1]
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for q in range(k):
                acc += A[i, q] * (B[j, q] if transpose_b else B[q, j])
            out[i, j] = acc


@njit(cache=True)
def _chol_solve(S: Array, B: Array, X: Array, C: Array) -> None:  # pragma: no cover - compiled
    """`X = S^-1 B` for a symmetric positive definite `S` (m, m), `B` (m, n): Cholesky `S = C C'` (into
    `C`), then the two triangular solves, column by column.
    """
    m = S.shape[0]
    for i in range(m):
        for j in range(i + 1):
            acc = S[i, j]
            for q in range(j):
                acc -= C[i, q] * C[j, q]
            C[i, j] = np.sqrt(acc) if i == j else acc / C[j, j]
        for j in range(i + 1, m):
            C[i, j] = 0.0
    for c in range(B.shape[1]):
        for i in range(m):  # C z = b
            acc = B[i, c]
            for q in range(i):
                acc -= C[i, q] * X[q, c]
            X[i, c] = acc / C[i, i]
        for i in range(m - 1, -1, -1):  # C' x = z
            acc = X[i, c]
            for q in range(i + 1, m):
                acc -= C[q, i] * X[q, c]
            X[i, c] = acc / C[i, i]


@njit(cache=True)
def gain_schedule(
    Ad: Array, Cy: Array, Qd: Array, Rv: Array, P0: Array, n_steps: int, L_ss: Array, tol: float
) -> tuple[Array, Array, Array]:
    """The time-varying filter from the prior `P0`: gains `L[k]` (n, nx, ny), priors `P(k|k-1)` (n + 1, nx, nx)
    and `P(k|k)` (n, nx, nx) (Joseph form): the recursion `plant_loop` runs off the steady state. It stops
    after the first gain within `tol` of `L_ss` (`max |L_k - L_ss| <= tol`; `tol < 0`: never), so `n` is
    at most `n_steps`.

    `S = Cy P Cy' + Rv`, `L = P Cy' S^-1` (Cholesky), `P(k|k) = (I - L Cy) P (I - L Cy)' + L Rv L'`,
    `P(k+1|k) = Ad P(k|k) Ad' + Qd`, both symmetrised; written in loops (compiles in a fraction of the time).
    """  # pragma: no cover - compiled
    nx = Ad.shape[0]
    ny = Cy.shape[0]
    L = np.empty((n_steps, nx, ny))
    Pp_seq = np.empty((n_steps + 1, nx, nx))
    Pf_seq = np.empty((n_steps, nx, nx))
    Pp = P0.copy()
    CP = np.empty((ny, nx))
    S = np.empty((ny, ny))
    X = np.empty((ny, nx))
    Ch = np.empty((ny, ny))
    IKC = np.empty((nx, nx))
    T = np.empty((nx, nx))
    Pf = np.empty((nx, nx))
    LR = np.empty((nx, ny))
    for k in range(n_steps):
        _copy(Pp_seq[k], Pp)  # (a slice assignment would compile numba's broadcasting setitem)
        _mm(Cy, Pp, CP, False)  # Cy P
        _mm(CP, Cy, S, True)  # Cy P Cy'
        for i in range(ny):
            for j in range(ny):
                S[i, j] += Rv[i, j]
        _chol_solve(S, CP, X, Ch)  # X = S^-1 Cy P = L'
        dev = 0.0
        for i in range(nx):
            for j in range(ny):
                L[k, i, j] = X[j, i]
                dev = max(dev, abs(X[j, i] - L_ss[i, j]))
        Lk = L[k]
        for i in range(nx):  # I - L Cy
            for j in range(nx):
                acc = 1.0 if i == j else 0.0
                for q in range(ny):
                    acc -= Lk[i, q] * Cy[q, j]
                IKC[i, j] = acc
        _mm(IKC, Pp, T, False)
        _mm(T, IKC, Pf, True)
        _mm(Lk, Rv, LR, False)
        for i in range(nx):
            for j in range(nx):
                acc = 0.0
                for q in range(ny):
                    acc += LR[i, q] * Lk[j, q]
                Pf[i, j] += acc
        for i in range(nx):
            for j in range(i + 1):
                v = 0.5 * (Pf[i, j] + Pf[j, i])
                Pf[i, j] = v
                Pf[j, i] = v
        _copy(Pf_seq[k], Pf)
        _mm(Ad, Pf, T, False)
        _mm(T, Ad, Pp, True)
        for i in range(nx):
            for j in range(nx):
                Pp[i, j] += Qd[i, j]
        for i in range(nx):
            for j in range(i + 1):
                v = 0.5 * (Pp[i, j] + Pp[j, i])
                Pp[i, j] = v
                Pp[j, i] = v
        if dev <= tol:  # settled: the schedule ends with this gain (and the prior after it)
            _copy(Pp_seq[k + 1], Pp)
            return L[: k + 1].copy(), Pp_seq[: k + 2].copy(), Pf_seq[: k + 1].copy()
    _copy(Pp_seq[n_steps], Pp)
    return L, Pp_seq, Pf_seq
