"""The nonlinear truth plant's limits in the compiled loop (numba): bump-stop and tyre lift-off forces from the
deflections and wheel heights, and the ETD2 substeps of a step where a limit is active (`ridelab.models.nonlinear`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, typeof, types

from ridelab.models.statespace import Array
from ridelab.simulation.kernels.ops import _col, _gemv
from ridelab.simulation.kernels.records import PlantArrays, PlantInputs

__all__: list[str] = []  # internal: no public names (see the API reference)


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


@njit(cache=True)
def limit_substeps(
    plant: PlantArrays, inp: PlantInputs, k: int, o: int, p: Array, p_new: Array, u_c: Array, dz: Array, dz_new: Array,
    contact: Array, air: Array, counts: Array, w_count: float, cols: Any,
) -> None:  # pragma: no cover - compiled
    """Step `k` of every realisation (`R` columns, the first at `o` of the batch) where a limit is active at either end
    of the exact linear step `p -> p_new` (n_p, R): the ETD2 substeps from `p` instead, into `p_new`, with the bump-stop,
    contact and lift-off events into `counts` (weighted by `w_count`); `dz` (2 n_c, R) is `Mnl p` (given), `dz_new`
    `Mnl p_new` (computed here); `contact`, `air` (n_c, R) the corners' state, kept from step to step; `cols`: one
    realisation's column buffers `(pc, a, rc, uc, zc, f0, f1, on)`.
    """
    (E, G1u, G1n, G2n, _E_full, _G1u_full, substeps, _force_limit, _lag, _lag_gamma, Mnl, lim, bump_k, kt,
     static_load, lift_off) = plant
    _p0, _r, r0s, r1s, inc_sub, _inc_full = inp
    pc, a, rc, uc, zc, f0, f1, on = cols
    n_p = p.shape[0]
    R = p.shape[1]
    nc = kt.size
    h_frac = 1.0 / substeps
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


@njit(cache=True)
def no_substeps(
    plant: PlantArrays, inp: PlantInputs, k: int, o: int, p: Array, p_new: Array, u_c: Array, dz: Array, dz_new: Array,
    contact: Array, air: Array, counts: Array, w_count: float, cols: Any,
) -> None:  # pragma: no cover - compiled
    """The substeps of a plant without limits (never called: the loop calls its substeps only where a limit is)."""


def substeps_signature(plant: PlantArrays, inp: PlantInputs, counts: Array) -> Any:
    """The numba signature of the substeps for the loop's arrays (its own buffers: C-contiguous float64 and bool)."""
    f2, f1, b2 = types.float64[:, ::1], types.float64[::1], types.boolean[:, ::1]
    cols = types.Tuple((f1, f1, f1, f1, f1, f1, f1, types.boolean[::1]))
    return types.void(typeof(plant), typeof(inp), types.int64, types.int64, f2, f2, f2, f2, f2, b2, b2, typeof(counts),
                      types.float64, cols)


def kernel_substeps(plant: PlantArrays, inp: PlantInputs, counts: Array) -> tuple[Any, Any]:
    """The substeps to pass to the loop and their signature: `limit_substeps` for a plant with a travel limit or tyre
    lift-off, else `no_substeps`."""
    active = bool(np.isfinite(plant.travel_limit) or plant.lift_off)
    return (limit_substeps if active else no_substeps), substeps_signature(plant, inp, counts)
