"""Nonlinear truth plant: actuator limit and lag, bump stops, tyre lift-off.

On top of the linear vehicle (docs/explanation/vehicles.md; any `ridelab.models.vehicle.Vehicle`),
with `delta` the suspension deflection (half car front: `zsf - zuf`) and
`t = zu - q` the tyre deflection of a corner:

* actuator: the command is clipped to `+-force_limit` and, with a bandwidth
  `f_a`, passes a first-order lag `dF/dt = (u_c - F) 2 pi f_a`; the force
  applied is `F`;
* bump stop: beyond `|delta| > travel_limit` a stiff spring `k_bs` acts in
  parallel with the suspension: `F_bs = -k_bs (delta -+ travel_limit)`
  (acting on body and axle like the actuator force);
* tyre lift-off: the tyre force is `max(0, F_static + kt (q - zu))`; the
  dynamic part differs from the linear `-kt t` by the correction
  `f_lift = max(0, kt t - F_static)` pushing the wheel up.

With `p` the linear state (vehicle, plus the actuator forces if lagged),
`dp/dt = A p + B_in [u_c, r] + B_nl f_nl(p, r)`. Each control step is
split into `substeps` of length `h` advanced by the second-order
exponential integrator (ETD2, Cox & Matthews, J. Comput. Phys. 176, 2002):

```text
a      = E p + G1 [u_c, r, f_nl(p)]
p(h)   = a + G2_nl (f_nl(a) - f_nl(p))
```

with `E = e^{A h}`, `G1 = int_0^h e^{A s} ds B` and
`G2 = int_0^h e^{A (h - s)} (s/h) ds B`. Where no limit is active
`f_nl = 0` and the step is the exact matrix-exponential step of the linear
plant: the nonlinear plant reproduces the linear one to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ridelab.models.actuator import actuator_states
from ridelab.models.statespace import Array, StateSpace
from ridelab.models.vehicle import Vehicle, nonlinear_rows

__all__ = ["NonlinearPlant", "nonlinear_plant"]


@dataclass(frozen=True)
class NonlinearPlant:
    """Discretised nonlinear vehicle for one control step `dt` (`n_c` corners, one actuator each).

    Parameters
    ----------
    car : Vehicle
        The linear vehicle and its corners.
    n_p : int
        Plant state size (the vehicle's, plus `n_c` with actuator lag).
    E : array, shape (n_p, n_p)
        The substep's state transition.
    G1 : array, shape (n_p, 4 n_c)
        `int_0^h e^{A s} ds B` for the inputs `[u_c (n_c), r (n_c), f_nl (2 n_c)]` (held over the substep).
    G2 : array, shape (n_p, 4 n_c)
        `int_0^h e^{A (h - s)} (s/h) ds B`: the ETD2 correction for the inputs' change over the substep.
    substeps : int
        ETD2 substeps per control step.
    force_limit : float
        [N] (inf: none).
    lag : bool
        The actuator forces are the last `n_c` states of `p`.
    lag_gamma : float
        `(1 - e^{-w dt})/(w dt)`: the step average of the lag's free response.
    travel_limit : float
        [m] (inf: none).
    bump_stiffness : array, shape (n_c,)
        Bump-stop stiffness per corner [N/m].
    lift_off : bool
        The tyre force never pulls (the tyre leaves the road).
    defl_rows : array, shape (n_c, n_p)
        `delta` of each corner from `p`.
    tyre_rows : array, shape (n_c, n_p)
        `zu` of each corner from `p`.
    kt : array, shape (n_c,)
        Tyre stiffness [N/m].
    static_load : array, shape (n_c,)
        Static tyre loads [N].
    """

    car: Vehicle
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
    def vehicle(self) -> StateSpace:
        """The linear vehicle model."""
        return self.car.system

    @property
    def n_corners(self) -> int:
        """Number of corners `n_c`."""
        return len(self.car.corners)

    @property
    def states(self) -> tuple[str, ...]:
        """Names of the plant state `p`: the vehicle's, then the actuator forces if lagged."""
        return self.vehicle.states + (actuator_states(self.vehicle.forces) if self.lag else ())

    def nl_forces(self, p: Array, r: Array) -> Array:
        """`[F_bs per corner, f_lift per corner]` [N], shape (..., 2 n_c).

        Parameters
        ----------
        p : array, shape (..., n_p); r : array, shape (..., n_c)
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

    def output_nl_rows(self, outputs: list[str]) -> Array:
        """How `f_nl` enters each named vehicle output, shape (n_outputs, 2 n_c) (`nonlinear_rows`)."""
        return nonlinear_rows(self.car, outputs)


def _etd_matrices(A: Array, B: Array, h: float) -> tuple[Array, Array, Array]:
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * h
    M[:n, n : n + m] = B * h
    M[n : n + m, n + m :] = np.eye(m)
    X = sla.expm(M)
    return X[:n, :n], X[:n, n : n + m], X[:n, n + m :]


def nonlinear_plant(
    car: Vehicle,
    dt: float,
    *,
    force_limit: float | None = None,
    actuator_bandwidth_hz: float | None = None,
    travel_limit: float | None = None,
    bump_stop_stiffness: float | None = None,
    lift_off: bool = True,
    substeps: int = 4,
) -> NonlinearPlant:
    """Build the nonlinear plant for control step `dt` [s].

    Parameters
    ----------
    car : Vehicle
        The linear vehicle (inputs forces + road heights) and its corners.
    dt : float
        Control step [s].
    force_limit : float or None
        [N] per actuator.
    actuator_bandwidth_hz : float or None
        First-order lag bandwidth [Hz].
    travel_limit : float or None
        Suspension travel either way before the bump stop [m].
    bump_stop_stiffness : float or None
        [N/m]; default 10 x the suspension spring of each corner.
    lift_off : bool
        Tyre force never pulls.
    substeps : int
        ETD2 substeps per control step.

    Returns
    -------
    NonlinearPlant
        The substep matrices and the limits, as the compiled kernel steps them.
    """
    vehicle = car.system
    iu, ir = vehicle.input_index(vehicle.forces), vehicle.input_index(vehicle.roads)
    A, Bu, Br = vehicle.A, vehicle.B[:, iu], vehicle.B[:, ir]
    corners = car.corners
    nc, nv = len(corners), len(vehicle.states)
    kt = np.array([c.tyre_stiffness for c in corners])
    Bnl_v = np.hstack([Bu, Br / kt])  # a bump stop acts like the actuator, a lift-off like the tyre
    lag = actuator_bandwidth_hz is not None
    n = nv
    if lag:
        w = 2 * np.pi * float(actuator_bandwidth_hz)  # type: ignore[arg-type]
        n = nv + nc
        Ap = np.zeros((n, n))
        Ap[:nv, :nv], Ap[:nv, nv:], Ap[nv:, nv:] = A, Bu, -w * np.eye(nc)
        Bin = np.zeros((n, 2 * nc))
        Bin[nv:, :nc], Bin[:nv, nc:] = w * np.eye(nc), Br
        Bnl = np.vstack([Bnl_v, np.zeros((nc, 2 * nc))])
    else:
        Ap, Bin, Bnl = A, np.hstack([Bu, Br]), Bnl_v
    E, G1, G2 = _etd_matrices(Ap, np.hstack([Bin, Bnl]), dt / substeps)
    gamma = float((1.0 - np.exp(-w * dt)) / (w * dt)) if lag else 0.0
    C = vehicle.C
    io = vehicle.output_index
    pad = np.zeros((nc, n - nv))
    defl = np.hstack([C[io([c.suspension for c in corners])], pad])
    tyre = np.hstack([C[io([c.tyre for c in corners])], pad])  # zu: the tyre deflection zu - q without its road term
    static = np.array([c.static_load for c in corners])
    if bump_stop_stiffness is not None:
        kbs = np.full(nc, float(bump_stop_stiffness))
    else:
        kbs = 10.0 * np.array([c.spring for c in corners])
    return NonlinearPlant(
        car=car, n_p=n, E=E, G1=G1, G2=G2, substeps=substeps,
        force_limit=np.inf if force_limit is None else float(force_limit), lag=lag, lag_gamma=gamma,
        travel_limit=np.inf if travel_limit is None else float(travel_limit), bump_stiffness=kbs, lift_off=lift_off,
        defl_rows=defl, tyre_rows=tyre, kt=kt, static_load=static,
    )  # fmt: skip
