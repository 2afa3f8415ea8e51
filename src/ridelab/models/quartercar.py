"""Two-degree-of-freedom quarter car: one wheel station, one actuator.

Equations of motion (displacements up; the actuator force `u` pushes the
body up and the wheel down):

```text
mu*ddzu = kt*(q - zu) - Fs - u
ms*ddzs = Fs + u
Fs = cs*(dzu - dzs) + ks*(zu - zs)
```

State `x = [zu, zs, dzu, dzs]`; inputs `[force, road]`; outputs
`body_acc` [m/s^2], `wheel_acc` [m/s^2], `susp = zs - zu` [m],
`tyre = zu - q` [m], `force` [N], `body_vel`, `wheel_vel` [m/s] (the same sign conventions as the half car,
`ridelab.models.halfcar`, whose corners it reproduces when the half car's
pitch inertia decouples its axles, `J = ms lf lr`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.models.halfcar import G0, PASSENGER_CAR, SPECIAL_VEHICLE, HalfCarParams
from ridelab.models.statespace import StateSpace
from ridelab.models.vehicle import Corner, Params, Vehicle

__all__ = ["QuarterCarParams", "quarter_car", "front_corner", "rear_corner", "modal_frequencies", "vehicle"]

STATES = ("zu", "zs", "dzu", "dzs")
INPUTS = ("force", "road")
OUTPUTS = ("body_acc", "wheel_acc", "susp", "tyre", "force", "body_vel", "wheel_vel")
#: Performance outputs of the LQR cost, in weight order.
PERFORMANCE = ("body_acc", "susp", "tyre")
#: Sensors a scenario may choose.
SENSORS = ("body_acc", "wheel_acc", "susp")
#: Accelerations reported beside the estimated states.
ACCELERATIONS = {"ddzu": "wheel_acc", "ddzs": "body_acc"}


@dataclass(frozen=True)
class QuarterCarParams(Params):
    """Physical parameters of a quarter car (one wheel station).

    Parameters
    ----------
    sprung_mass : float
        The body mass the station carries `ms` [kg].
    unsprung_mass : float
        Wheel and axle share `mu` [kg].
    spring : float
        Suspension stiffness `ks` [N/m].
    damper : float
        Suspension damping `cs` [N s/m].
    tyre : float
        Tyre stiffness `kt` [N/m].
    """

    sprung_mass: float
    unsprung_mass: float
    spring: float
    damper: float
    tyre: float



def front_corner(p: HalfCarParams) -> QuarterCarParams:
    """The front wheel station of a half car as a quarter car.

    The body share is `ms lr / L` (the mass the front axle carries statically), with the front axle's mass,
    spring, damper and tyre.

    Parameters
    ----------
    p : HalfCarParams
        The half car.

    Returns
    -------
    QuarterCarParams
        The front corner.
    """
    return QuarterCarParams(
        sprung_mass=p.sprung_mass * p.cg_to_rear / p.wheelbase, unsprung_mass=p.unsprung_mass_front,
        spring=p.spring_front, damper=p.damper_front, tyre=p.tyre_front,
    )  # fmt: skip


def rear_corner(p: HalfCarParams) -> QuarterCarParams:
    """The rear wheel station of a half car as a quarter car (body share `ms lf / L`).

    Parameters
    ----------
    p : HalfCarParams
        The half car.

    Returns
    -------
    QuarterCarParams
        The rear corner.
    """
    return QuarterCarParams(
        sprung_mass=p.sprung_mass * p.cg_to_front / p.wheelbase, unsprung_mass=p.unsprung_mass_rear,
        spring=p.spring_rear, damper=p.damper_rear, tyre=p.tyre_rear,
    )  # fmt: skip


#: Presets: the front wheel stations of the half-car presets (`ridelab.models.halfcar`, where their sources
#: are given), so that a quarter-car study and a half-car study of the same vehicle agree where they should.
PRESETS: dict[str, QuarterCarParams] = {
    "special-vehicle": front_corner(SPECIAL_VEHICLE),
    "passenger-car": front_corner(PASSENGER_CAR),
}


def quarter_car(p: QuarterCarParams) -> StateSpace:
    """State-space quarter car `dx = A x + B [u; q]`, `y = C x + D [u; q]`.

    Parameters
    ----------
    p : QuarterCarParams
        The quarter car's masses [kg], spring and tyre [N/m] and damper [N s/m].

    Returns
    -------
    StateSpace
        States `STATES`, inputs `INPUTS` (force [N], road height [m]), outputs `OUTPUTS`.
    """
    ms, mu, ks, cs, kt = p.sprung_mass, p.unsprung_mass, p.spring, p.damper, p.tyre
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [-(ks + kt) / mu, ks / mu, -cs / mu, cs / mu],
            [ks / ms, -ks / ms, cs / ms, -cs / ms],
        ]
    )
    B = np.array([[0.0, 0.0], [0.0, 0.0], [-1.0 / mu, kt / mu], [1.0 / ms, 0.0]])
    C = np.vstack([A[3], A[2], [-1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], np.zeros(4), [0, 0, 0, 1.0], [0, 0, 1.0, 0]])
    D = np.vstack([B[3], B[2], [0.0, 0.0], [0.0, -1.0], [1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    return StateSpace(A=A, B=B, C=C, D=D, states=STATES, inputs=INPUTS, outputs=OUTPUTS, forces=("force",),
                      roads=("road",))  # fmt: skip


def modal_frequencies(p: QuarterCarParams) -> dict[str, float]:
    """Undamped natural frequencies of the passive quarter car [Hz].

    The roots of `det(K - w^2 M) = 0` with `M = diag(mu, ms)`,
    `K = [[ks + kt, -ks], [-ks, ks]]`:
    `w^2 = (b -+ sqrt(b^2 - 4 ks kt / (ms mu))) / 2`, `b = ks/ms + (ks + kt)/mu`.

    Parameters
    ----------
    p : QuarterCarParams
        The quarter car.

    Returns
    -------
    dict
        `{"bounce", "wheel_hop"}` [Hz].
    """
    ms, mu, ks, kt = p.sprung_mass, p.unsprung_mass, p.spring, p.tyre
    b = ks / ms + (ks + kt) / mu
    root = np.sqrt(b * b - 4.0 * ks * kt / (ms * mu))
    return {"bounce": float(np.sqrt(0.5 * (b - root)) / (2 * np.pi)), "wheel_hop": float(np.sqrt(0.5 * (b + root)) / (2 * np.pi))}


#: Signals whose RMS is reported.
RMS_SIGNALS = ("body_acc", "susp", "tyre", "force")
#: A mode's name by its dominant state (messages).
STATE_MODES = {"zu": "wheel hop", "dzu": "wheel hop", "zs": "body bounce", "dzs": "body bounce", "q": "road"}


def vehicle(p: QuarterCarParams) -> Vehicle:
    """The quarter car as a `ridelab.models.vehicle.Vehicle`: one wheel station (`"wheel"`).

    Parameters
    ----------
    p : QuarterCarParams
        The quarter car.

    Returns
    -------
    Vehicle
        The model with its corner, performance outputs, sensors and names.
    """
    load = (p.sprung_mass + p.unsprung_mass) * G0
    corner = Corner(name="wheel", force="force", road="road", suspension="susp", tyre="tyre", tyre_stiffness=p.tyre,
                    static_load=load, road_offset=0.0, body_velocity="body_vel", wheel_velocity="wheel_vel",
                    road_state="q", spring=p.spring)  # fmt: skip
    return Vehicle(
        kind="quarter", params=p, system=quarter_car(p), corners=(corner,), performance=PERFORMANCE, sensors=SENSORS,
        accelerations=ACCELERATIONS, modes_hz=modal_frequencies(p), rms_signals=RMS_SIGNALS,
        comfort={"vertical": "body_acc"}, acceleration_outputs=("body_acc", "wheel_acc"), state_modes=STATE_MODES,
    )  # fmt: skip
