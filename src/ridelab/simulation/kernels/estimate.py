"""The filters' step in the compiled loop (numba): the sensors' samples with their faults, the innovations, the gate
and the update of every realisation's filter (its steady gain, the shared schedule or its own covariance recursion).

`ridelab.simulation.kernels.loop.plant_loop` calls it by pointer (compiled apart, only for a loop with a filter);
the docstring there says what each mode is.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, typeof, types

from ridelab.compiled import stand_in
from ridelab.models.statespace import Array
from ridelab.simulation.kernels.covariance import CROSS, REPAIR, UPDATE, _set_lane, own_signature
from ridelab.simulation.kernels.limits import _nl_from
from ridelab.simulation.kernels.loop import OWN, SCHEDULED, STEADY, _any_in
from ridelab.simulation.kernels.ops import _col, _gemv
from ridelab.simulation.kernels.records import ControllerArrays, PlantArrays, PlantInputs

__all__: list[str] = []  # internal: no public names (see the API reference)

@njit(cache=True)
def estimate_update(
    k: int, o: int, w_count: float, plant: PlantArrays, inp: PlantInputs, ctrl: ControllerArrays, p: Array, F_now: Array,
    dz: Array, xp: Array, xf: Array, sense: Any, mats: Any, bufs: Any, own: Any, own_next: Any,
    counts: Array,
) -> None:  # pragma: no cover - compiled
    """Step `k` of every realisation's filter (`R` columns, the first at `o` of the batch): sample the sensors at the
    plant state `p` (n_p, R) with the force `F_now` (n_f, R) acting (and the limits' forces at the deflections `dz`),
    apply the faults, gate the innovations against the prior `xp` (nx, R) and update into `xf` (nx, R); covariance
    repairs counted into `counts` (weighted by `w_count`). `sense`: the loop's buffers `(y, nu, use, held, n_use,
    S_sched_diag, mode, neg_Cy, neg_Dy, zc, rc, fk, on)`; `mats`, `bufs`, `own`, `own_next`: the own recursions'
    (see `ridelab.simulation.kernels.covariance.own_update`; the repair is `own_next`'s, `own_predict`).
    """
    (_E, _G1u, _G1n, _G2n, _E_full, _G1u_full, _substeps, _force_limit, _lag, _lag_gamma, _Mnl, lim, bump_k, kt,
     static_load, lift_off) = plant
    r = inp[1]
    (_K, _Mp, _Mr, Cs, Ds_u, Ds_nl, d, missing, stuck_at, _Ad, _Bd, Cy, _Dy, _Qd, _Rv, _P0, P_ss, L_ss, _Pf_ss,
     S_ss_diag, _steady0, L_sched, Pp_sched, _xp0, gate, partial, _commanded, _count_from, _healthy, _Vrel, _c_lo,
     _c_hi, _semi, _qp) = ctrl
    y, nu_k, use, held, n_use, S_sched_diag, mode, neg_Cy, neg_Dy, zc, rc, fk, on = sense
    Pp_own, _Pf, _HT, S_own, Rv_diag, dx, _work, _Lc, _jit, _inv, pd_ok, _T, _U, _dev = bufs
    R = p.shape[1]
    ny = Cy.shape[0]
    nx = Cy.shape[1]
    nc = kt.size
    n_s = L_sched.shape[0]
    active = np.isfinite(lim) or lift_off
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
        own(CROSS, 0, mats, bufs, use, nu_k)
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
                own(CROSS, 0, mats, bufs, use, nu_k)
            own(UPDATE, 0, mats, bufs, use, nu_k)
            for b in range(R):
                if mode[b] != OWN:
                    continue
                for i in range(nx):
                    xf[i, b] = xp[i, b] + dx[i, b]
                if not pd_ok[b]:  # keep P(k|k) positive definite
                    own_next(REPAIR, b, mats, bufs, use, nu_k)
                    counts[1, b + o] += w_count


@njit(cache=True)
def no_estimate(
    k: int, o: int, w_count: float, plant: PlantArrays, inp: PlantInputs, ctrl: ControllerArrays, p: Array, F_now: Array,
    dz: Array, xp: Array, xf: Array, sense: Any, mats: Any, bufs: Any, own: Any, own_next: Any,
    counts: Array,
) -> None:  # pragma: no cover - compiled
    """The filters' step of a loop without a filter (never called)."""


def estimate_signature(plant: PlantArrays, inp: PlantInputs, ctrl: ControllerArrays, counts: Array) -> Any:
    """The numba signature of `estimate_update` for the loop's arrays (its own buffers: C-contiguous)."""
    f2, f1, b2, b1, i1 = (types.float64[:, ::1], types.float64[::1], types.boolean[:, ::1], types.boolean[::1],
                          types.int64[::1])  # fmt: skip
    sense = types.Tuple((f2, f2, b2, f2, i1, f1, i1, f2, f2, f1, f1, f1, b1))
    own = own_signature(ctrl)
    mats, bufs = own.args[2], own.args[3]
    return types.void(types.int64, types.int64, types.float64, typeof(plant), typeof(inp), typeof(ctrl), f2, f2, f2,
                      f2, f2, sense, mats, bufs, types.FunctionType(own), types.FunctionType(own),
                      typeof(counts))


def kernel_estimate(plant: PlantArrays, inp: PlantInputs, ctrl: ControllerArrays, counts: Array,
                    estimating: bool) -> tuple[Any, Any]:
    """The filters' step to pass to the loop and its signature: `estimate_update` for an estimating loop, else its
    stand-in (`ridelab.compiled.stand_in`: `estimate_update` if ready, else `no_estimate`)."""
    sig = estimate_signature(plant, inp, ctrl, counts)
    return (estimate_update if estimating else stand_in(estimate_update, no_estimate, sig)), sig
