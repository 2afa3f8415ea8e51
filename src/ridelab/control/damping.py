"""Skyhook, groundhook and hybrid damping laws: the classic controllers beside LQG (docs/reference/scenario.md).

Each actuator `i` acts between the body and the wheel of its wheel station
(pushing the body up and the wheel down, `ridelab.models.halfcar`). The
active laws, with `v_b,i` the absolute vertical velocity of the body point
above the station and `v_w,i` that of its wheel [m/s]:

```text
skyhook     F_i = -c_sky v_b,i                       (a damper to the sky on the body)
groundhook  F_i =  c_ground v_w,i                    (a damper to the ground on the wheel)
hybrid      F_i =  blend (-c_sky v_b,i) + (1 - blend) c_ground v_w,i
```

(Karnopp, Crosby & Harwood, "Vibration control using semi-active force
generators", J. Eng. Industry 96(2), 1974; Valasek et al., "Extended ground-hook
— new concept of semi-active control of truck's suspension", Vehicle System
Dynamics 27, 1997; Ahmadian & Pare, "A quarter-car experimental analysis of
alternative semiactive control methods", J. Intelligent Material Systems and
Structures 11(8), 2000, for the hybrid blend.) Being linear in the state they
are state feedback `u = -K x` on the vehicle's own states, so every analysis
of ridelab (exact statistics, margins, simulation, robustness) treats them like
the LQR. Their semi-active variants (`semi_active = true`) clip the force to
what a damper of coefficient `c_min..c_max` can give at the station's relative
velocity `v`, `F in [-c_max v, -c_min v]` (the simulation kernel does it each
step): nonlinear, so only simulation describes them.
"""

from __future__ import annotations

import numpy as np

from ridelab.models.statespace import Array
from ridelab.models.vehicle import Vehicle

__all__ = ["damping_gain", "relative_velocities"]


def damping_gain(car: Vehicle, c_sky: float, c_ground: float, blend: float) -> Array:
    """The gain `K` of `u = -K x` (one row per actuator, one column per vehicle state) of the hybrid law.

    Skyhook is `blend = 1`, groundhook `blend = 0`.

    Parameters
    ----------
    car : Vehicle
        Its corners name the body- and wheel-velocity outputs of each actuator's station.
    c_sky : float
        Skyhook damping [N s/m], >= 0.
    c_ground : float
        Groundhook damping [N s/m], >= 0.
    blend : float
        Share of skyhook, in [0, 1].

    Returns
    -------
    array, shape (n_actuators, n_states)
        The gain [N per state unit].
    """
    if not (c_sky >= 0 and c_ground >= 0 and 0 <= blend <= 1):
        raise ValueError(f"c_sky = {c_sky}, c_ground = {c_ground} must be >= 0 and blend = {blend} in [0, 1]")
    Vb, Vw = _velocity_rows(car)
    # F = -blend c_sky v_b + (1 - blend) c_ground v_w = -K x
    return np.asarray(blend * c_sky * Vb - (1.0 - blend) * c_ground * Vw)


def _velocity_rows(car: Vehicle) -> tuple[Array, Array]:
    """Each station's body and wheel velocity [m/s] as rows over the vehicle's states, shapes (n_actuators, n_states)."""
    sys = car.system
    jb = sys.output_index([c.body_velocity for c in car.corners])
    jw = sys.output_index([c.wheel_velocity for c in car.corners])
    if np.any(sys.D[jb + jw] != 0):
        raise ValueError("the velocity outputs of the wheel stations must not feed through an input")
    return sys.C[jb], sys.C[jw]


def relative_velocities(car: Vehicle) -> Array:
    """Each actuator's relative velocity `v = v_body - v_wheel` [m/s] of its station, as rows over the states.

    What a semi-active damper's force range depends on (`F in [-c_max v, -c_min v]`, Karnopp et al. 1974).

    Parameters
    ----------
    car : Vehicle
        The vehicle (its corners' velocity outputs).

    Returns
    -------
    array, shape (n_actuators, n_states)
        The rows.
    """
    Vb, Vw = _velocity_rows(car)
    return np.asarray(Vb - Vw)
