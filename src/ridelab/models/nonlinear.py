"""Nonlinear truth plant: actuator limit and lag, bump stops, tyre lift-off.

On top of the linear half car (SPEC 3), with ``delta = zsf - zuf`` the
suspension deflection and ``t = zu - q`` the tyre deflection of an axle:

* actuator: the command is clipped to ``+-force_limit`` and, with a bandwidth
  ``f_a``, passes a first-order lag ``dF/dt = (u_c - F) 2 pi f_a``; the force
  applied is ``F``;
* bump stop: beyond ``|delta| > travel_limit`` a stiff spring ``k_bs`` acts in
  parallel with the suspension: ``F_bs = -k_bs (delta -+ travel_limit)``
  (acting on body and axle like the actuator force);
* tyre lift-off: the tyre force is ``max(0, F_static + kt (q - zu))``; the
  dynamic part differs from the linear ``-kt t`` by the correction
  ``f_lift = max(0, kt t - F_static)`` pushing the wheel up.

With ``p`` the linear state (vehicle, plus the actuator forces if lagged),
``dp/dt = A p + B_in [u_c, r] + B_nl f_nl(p, r)``. Each control step is
split into ``substeps`` of length ``h`` advanced by the second-order
exponential integrator (ETD2, Cox & Matthews, J. Comput. Phys. 176, 2002)::

    a      = E p + G1 [u_c, r, f_nl(p)]
    p(h)   = a + G2_nl (f_nl(a) - f_nl(p))

with ``E = e^{A h}``, ``G1 = int_0^h e^{A s} ds B`` and
``G2 = int_0^h e^{A (h - s)} (s/h) ds B``. Where no limit is active
``f_nl = 0`` and the step is the exact matrix-exponential step of the linear
plant: the nonlinear plant reproduces the linear one to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ridelab.models.actuator import ACTUATOR_STATES
from ridelab.models.halfcar import HalfCarParams, acceleration_rows
from ridelab.models.statespace import Array, StateSpace


@dataclass(frozen=True)
class NonlinearPlant:
    """Discretised nonlinear half car for one control step ``dt``.

    Parameters
    ----------
    vehicle : StateSpace — the linear half car
    n_p : int — plant state size (8, or 10 with actuator lag)
    E, G1, G2 : arrays — substep matrices, shapes (n_p, n_p), (n_p, 8), (n_p, 8) for inputs
        ``[u_c (2), r (2), f_nl (4)]``
    substeps : int
    force_limit : float — [N] (inf: none)
    lag : bool — actuator forces are states ``p[8:10]``
    lag_gamma : float — ``(1 - e^{-w dt})/(w dt)``: the step average of the lag's free response
    travel_limit : float — [m] (inf: none)
    bump_stiffness : array, shape (2,) — bump-stop stiffness per axle [N/m]
    lift_off : bool
    defl_rows : array, shape (2, n_p) — ``delta`` of each axle from ``p``
    tyre_rows : array, shape (2, n_p) — ``zu`` of each axle from ``p``
    kt : array, shape (2,) — tyre stiffness [N/m]
    static_load : array, shape (2,) — static tyre loads [N]
    """

    vehicle: StateSpace
    n_p: int
    E: Array
    G1: Array
    G2: Array
    substeps: int
    force_limit: float
    lag: bool
    lag_gamma: float
    travel_limit: float
    bump_stiffness: Array
    lift_off: bool
    defl_rows: Array
    tyre_rows: Array
    kt: Array
    static_load: Array

    @property
    def states(self) -> tuple[str, ...]:
        """Names of the plant state ``p``: the vehicle's, then the actuator forces if lagged."""
        return self.vehicle.states + (ACTUATOR_STATES if self.lag else ())

    def nl_forces(self, p: Array, r: Array) -> Array:
        """``[F_bs_front, F_bs_rear, f_lift_front, f_lift_rear]`` [N], shape (..., 4).

        Parameters
        ----------
        p : array, shape (..., n_p); r : array, shape (..., 2)
        """
        delta = p @ self.defl_rows.T
        over = np.maximum(np.abs(delta) - self.travel_limit, 0.0) * np.sign(delta)
        bump = -self.bump_stiffness * over
        if self.lift_off:
            t = p @ self.tyre_rows.T - r
            lift = np.maximum(self.kt * t - self.static_load, 0.0)
        else:
            lift = np.zeros_like(bump)
        return np.concatenate([bump, lift], axis=-1)

    def output_nl_rows(self, outputs: list[str], p: HalfCarParams) -> Array:
        """How ``f_nl`` enters each named vehicle output, shape (n_outputs, 4)."""
        acc = acceleration_rows(p)
        B = self.vehicle.B
        iu, ir = self.vehicle.input_index(self.vehicle.forces), self.vehicle.input_index(self.vehicle.roads)
        Bnl = np.hstack([B[4:8, iu], B[4:8, ir] / self.kt])  # bump acts like the actuator, lift like the tyre
        rows = [acc[o] @ Bnl if o in acc else np.zeros(4) for o in outputs]
        return np.array(rows)


def _etd_matrices(A: Array, B: Array, h: float) -> tuple[Array, Array, Array]:
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n : n + m] = B * h
    M[n : n + m, n + m :] = np.eye(m)
    X = sla.expm(M)
    return X[:n, :n], X[:n, n : n + m], X[:n, n + m :]


def nonlinear_plant(
    vehicle: StateSpace,
    p: HalfCarParams,
    dt: float,
    *,
    force_limit: float | None = None,
    actuator_bandwidth_hz: float | None = None,
    travel_limit: float | None = None,
    bump_stop_stiffness: float | None = None,
    lift_off: bool = True,
    substeps: int = 4,
) -> NonlinearPlant:
    """Build the nonlinear plant for control step ``dt`` [s].

    Parameters
    ----------
    vehicle : StateSpace — linear half car (inputs forces + road heights)
    p : HalfCarParams
    dt : float — control step [s]
    force_limit : float or None — [N] per actuator
    actuator_bandwidth_hz : float or None — first-order lag bandwidth [Hz]
    travel_limit : float or None — suspension travel either way before the bump stop [m]
    bump_stop_stiffness : float or None — [N/m]; default 10 x the suspension spring of each axle
    lift_off : bool — tyre force never pulls
    substeps : int — ETD2 substeps per control step
    """
    iu, ir = vehicle.input_index(vehicle.forces), vehicle.input_index(vehicle.roads)
    A, Bu, Br = vehicle.A, vehicle.B[:, iu], vehicle.B[:, ir]
    kt = np.array([p.tyre_front, p.tyre_rear])
    Bnl_v = np.hstack([Bu, Br / kt])
    lag = actuator_bandwidth_hz is not None
    n = 8
    if lag:
        w = 2 * np.pi * float(actuator_bandwidth_hz)  # type: ignore[arg-type]
        Ap = np.zeros((10, 10))
        Ap[:8, :8], Ap[:8, 8:], Ap[8:, 8:] = A, Bu, -w * np.eye(2)
        Bin = np.zeros((10, 4))
        Bin[8:, :2], Bin[:8, 2:] = w * np.eye(2), Br
        Bnl = np.vstack([Bnl_v, np.zeros((2, 4))])
        n = 10
    else:
        Ap, Bin, Bnl = A, np.hstack([Bu, Br]), Bnl_v
    E, G1, G2 = _etd_matrices(Ap, np.hstack([Bin, Bnl]), dt / substeps)
    gamma = float((1.0 - np.exp(-w * dt)) / (w * dt)) if lag else 0.0
    C = vehicle.C
    io = vehicle.output_index
    pad = np.zeros((2, n - 8))
    defl = np.hstack([C[io(["susp_front", "susp_rear"])], pad])
    tyre = np.hstack([np.eye(2, 8), pad])  # zuf, zur
    L = p.wheelbase
    static = np.array(
        [(p.sprung_mass * p.cg_to_rear / L + p.unsprung_mass_front), (p.sprung_mass * p.cg_to_front / L + p.unsprung_mass_rear)]
    )
    if bump_stop_stiffness is not None:
        kbs = np.full(2, float(bump_stop_stiffness))
    else:
        kbs = 10.0 * np.array([p.spring_front, p.spring_rear])
    return NonlinearPlant(
        vehicle=vehicle, n_p=n, E=E, G1=G1, G2=G2, substeps=substeps,
        force_limit=np.inf if force_limit is None else float(force_limit), lag=lag, lag_gamma=gamma,
        travel_limit=np.inf if travel_limit is None else float(travel_limit), bump_stiffness=kbs, lift_off=lift_off,
        defl_rows=defl, tyre_rows=tyre, kt=kt, static_load=static * 9.80665,
    )  # fmt: skip
