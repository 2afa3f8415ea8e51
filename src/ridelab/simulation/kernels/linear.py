"""The compiled loop of a linear, limit-free plant with healthy sensors (numba): small, so it compiles in seconds.

Most runs are this case: the linear truth (docs/explanation/method.md#truth-plant), or the nonlinear plant with
no limit set, sensors without faults, no innovation gate, a linear law (open
loop, state feedback, or state feedback on a Kalman filter whose gain is the
steady one or a data-independent schedule). Then the loop is a fixed recursion
per step `k` (docs/explanation/method.md#kalman-filter timing: sample, update, compute, hold):

```text
nu   = Cs p + (Ds_u - Dy) u[k-1] - Cy xp + d[k]        (innovation)
xf   = xp + L_k nu,   u[k] = -K xf                     (update, law)
xp  <- (Ad - Bd K) xf                                  (prediction)
p   <- E p + G u[k] + inc[k]                           (exact step of the truth)
```

with `L_k` the schedule's gain while it lasts, then the steady gain; state
feedback: `u[k] = -K (Mp p + Mr r[k])`; open loop `u = 0`.
`linear_steps` runs it for a batch of realisations (batch axis innermost,
one realisation is a batch of one: `linear_steps` from its first step, the state
buffers made by the caller); the general kernel
(`ridelab.simulation.kernels.loop`: limits, faults, gating, covariance
recursions) runs the same steps once its filters are steady.
`ridelab.simulation.loop.run_batch` picks the kernel. (One compiled function
and its few helpers: numba optimises every callee again inside each caller, so
a wrapper around it would cost seconds of compile.)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ridelab.models.statespace import Array
from ridelab.simulation.kernels.ops import _closed, _copy, _fill, _gemv, _put, _put_value
from ridelab.simulation.kernels.records import PlantRecords

__all__: list[str] = []  # internal: no public names (see the API reference)

#: Feedback kinds (as in `ridelab.simulation.loop` and `ridelab.simulation.kernels.loop`).
OPEN_LOOP, FULL_STATE, ESTIMATED = 0, 1, 2


class LinearPlant(NamedTuple):
    """The truth's exact step `p <- E p + G u + inc[k]` over one control step.

    Parameters
    ----------
    E : array, shape (n_p, n_p); G : array, shape (n_p, n_forces)
    """

    E: Array
    G: Array


class LinearLaw(NamedTuple):
    """A linear law and, for `feedback = ESTIMATED`, its filter.

    Parameters
    ----------
    feedback : int
        `OPEN_LOOP`, `FULL_STATE` or `ESTIMATED`.
    K : array, shape (n_forces, nx)
        Gain [N per state unit].
    Mp, Mr : array, shape (nx, n_p), (nx, n_roads)
        The design state from the plant state and the road (state feedback).
    Cs, Ds_u : array, shape (ny, n_p), (ny, n_forces)
        The sensors of the truth.
    Cy, Dy : array, shape (ny, nx), (ny, n_forces)
        The filter's sensor model.
    L_ss : array, shape (nx, ny)
        Steady gain; L_sched : array, shape (n_s, nx, ny) — the schedule's gains.
    Ad, Bd : array, shape (nx, nx), (nx, n_forces)
        The filter's model.
    """

    feedback: int
    K: Array
    Mp: Array
    Mr: Array
    Cs: Array
    Ds_u: Array
    Cy: Array
    Dy: Array
    L_ss: Array
    L_sched: Array
    Ad: Array
    Bd: Array


class LoopInputs(NamedTuple):
    """Per realisation (batch axis last).

    Parameters
    ----------
    p0 : array, shape (n_p, R)
        Truth at t_0; xp0 : array, shape (nx, R) — `x(0|-1)`.
    r : array, shape (n, n_roads, R)
        Road under the tyres [m] (state feedback).
    d : array, shape (n, ny, R)
        The sensors' additive part (road feed-through, noise) [sensor units].
    inc : array, shape (n, n_p, R)
        The road's exact increment of the truth per step.
    """

    p0: Array
    xp0: Array
    r: Array
    d: Array
    inc: Array


@njit(cache=True, nogil=True)
def linear_steps(
    k0: int, plant: LinearPlant, law: LinearLaw, inp: LoopInputs, rec: PlantRecords, o: int, p: Array, xp: Array, u: Array
) -> None:  # pragma: no cover - compiled
    """Steps `k0..n-1` of the fixed recursion (module docstring) for the realisations `o .. o + R` of the
    records (`ridelab.simulation.kernels.records.PlantRecords`; `counts` is not touched: this loop has no events), from
    the current plant state `p` (n_p, R), prior `xp` (nx, R) and force `u` (n_forces, R) (updated in place).
    """
    n_steps = inp.inc.shape[0]
    n_p, R = p.shape
    nx = xp.shape[0]
    ny = law.Cy.shape[0]
    DsDy = law.Ds_u - law.Dy
    ABK = _closed(law.Ad, law.Bd, law.K)
    neg_Cy = -law.Cy  # (signs folded into the matrices: every product below is out (+)= A X)
    neg_K = -law.K
    rec_p, rec_f, rec_x, rec_u, rec_nu = (rec.Pst.shape[0] > 0, rec.F_rec.shape[0] > 0, rec.XF.shape[0] > 0,
                                          rec.used.shape[0] > 0, rec.NU.shape[0] > 0)  # fmt: skip
    n_s = law.L_sched.shape[0]
    nu_k = np.empty((ny, R))
    xf = np.empty((nx, R))
    des = np.empty((law.Mp.shape[0], R))
    rk = np.empty((inp.r.shape[1], R))
    pn = np.empty((n_p, R))
    for k in range(k0, n_steps):
        if rec_p:
            _put(rec.Pst, k, o, p)
        if law.feedback == ESTIMATED:
            dk = inp.d[k]
            for j in range(ny):
                for b in range(R):
                    nu_k[j, b] = dk[j, o + b]
            _gemv(law.Cs, p, nu_k, True)
            _gemv(neg_Cy, xp, nu_k, True)
            _gemv(DsDy, u, nu_k, True)
            _copy(xf, xp)
            if k < n_s:
                _gemv(law.L_sched[k], nu_k, xf, True)
            else:
                _gemv(law.L_ss, nu_k, xf, True)
            _gemv(neg_K, xf, u, False)
            _gemv(ABK, xf, xp, False)
            if rec_nu:
                _put(rec.NU, k, o, nu_k)
            if rec_u:
                _put_value(rec.used, k, o, R, True)
            if rec_x:
                _put(rec.XF, k, o, xf)
        elif law.feedback == FULL_STATE:
            for i in range(inp.r.shape[1]):
                for b in range(R):
                    rk[i, b] = inp.r[k, i, o + b]
            _gemv(law.Mp, p, des, False)
            _gemv(law.Mr, rk, des, True)
            _gemv(neg_K, des, u, False)
        else:
            _fill(u, 0.0)
        if rec_f:
            _put(rec.F_rec, k, o, u)
        ik = inp.inc[k]
        for i in range(n_p):
            for b in range(R):
                pn[i, b] = ik[i, o + b]
        _gemv(plant.E, p, pn, True)
        _gemv(plant.G, u, pn, True)
        _copy(p, pn)
