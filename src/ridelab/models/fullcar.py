"""Seven-degree-of-freedom full car: heave, pitch, roll and four wheels, an actuator at each corner.

Coordinates `g = [zufl, zufr, zurl, zurr, zs, phi, theta]` (displacements up; pitch `phi` nose down as in the
half car, `ridelab.models.halfcar`; roll `theta` left side up). The body point above corner `c` at
`(x_c, y_c)` (`x` = `lf` front, `-lr` rear; `y` = `+t/2` left, `-t/2` right) is
`z_bc = zs - x_c phi + y_c theta`; its suspension deflection `susp_c = z_bc - zu_c = -e_c . g`. With the
suspension force `Fs_c = ks_c e_c.g + cs_c e_c.dg` and the actuator force `u_c` (body up, wheel down), both
acting on `g` through `-e_c`:

```text
M ddg + Cs dg + (Ks + Karb + Kt) g = Kt r - [e_fl e_fr e_rl e_rr] u
Ks = sum_c ks_c e_c e_c',  Karb = sum_axles (k_arb / t^2) (e_left - e_right)(e_left - e_right)'
```

(an anti-roll bar of torsional stiffness `k_arb` [N m/rad] resists the difference of its axle's left and right
deflections, the relative roll `(susp_left - susp_right)/t`). State `x = [g, dg]`; inputs the four forces
`force_<corner>` [N] and road heights `road_<corner>` [m] (corners `front_left, front_right, rear_left,
rear_right`).

On identical left and right tracks the full car is the half car carrying half the body on each side (with no roll),
and with `J = ms lf lr` its corners are quarter cars (tested).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ridelab.models.halfcar import G0, PASSENGER_CAR, SPECIAL_VEHICLE, HalfCarParams
from ridelab.models.statespace import StateSpace
from ridelab.models.vehicle import Corner, Params, Vehicle

__all__ = ["FullCarParams", "full_car", "from_half_car", "modal_frequencies", "static_tyre_loads", "vehicle"]

#: Corner names and short tags (front/rear, left/right), in force and road order.
CORNERS = (("front_left", "fl"), ("front_right", "fr"), ("rear_left", "rl"), ("rear_right", "rr"))
COORDINATES = (*(f"zu{t}" for _, t in CORNERS), "zs", "phi", "theta")
STATES = (*COORDINATES, *(f"d{c}" for c in COORDINATES))
FORCES = tuple(f"force_{c}" for c, _ in CORNERS)
ROADS = tuple(f"road_{c}" for c, _ in CORNERS)
#: Every named output (m/s^2, rad/s^2, m, N, m/s).
OUTPUTS = (
    "body_acc", "pitch_acc", "roll_acc",
    *(f"{kind}_{c}" for kind in ("wheel_acc", "body_acc", "susp", "tyre", "force", "body_vel", "wheel_vel")
      for c, _ in CORNERS),
)  # fmt: skip
#: Performance outputs of the LQR cost.
PERFORMANCE = ("body_acc", "roll_acc", *(f"susp_{c}" for c, _ in CORNERS), *(f"tyre_{c}" for c, _ in CORNERS))
#: Sensors a scenario may choose.
SENSORS = (
    "body_acc", "pitch_acc", "roll_acc", *(f"{kind}_{c}" for kind in ("body_acc", "wheel_acc", "susp") for c, _ in CORNERS)
)  # fmt: skip
#: Signals whose RMS is reported.
RMS_SIGNALS = (
    "body_acc", "pitch_acc", "roll_acc", *(f"susp_{c}" for c, _ in CORNERS), *(f"tyre_{c}" for c, _ in CORNERS),
    *(f"force_{c}" for c, _ in CORNERS),
)  # fmt: skip
#: Accelerations reported beside the estimated states.
ACCELERATIONS = {
    **{f"ddzu{t}": f"wheel_acc_{c}" for c, t in CORNERS}, "ddzs": "body_acc", "ddphi": "pitch_acc", "ddtheta": "roll_acc",
}  # fmt: skip


@dataclass(frozen=True)
class FullCarParams(Params):
    """Physical parameters of the full car (per wheel where a key names an axle).

    Parameters
    ----------
    sprung_mass : float
        Body mass `ms` [kg].
    pitch_inertia : float
        Body pitch moment of inertia `J` [kg m^2].
    roll_inertia : float
        Body roll moment of inertia `Ix` [kg m^2].
    unsprung_mass_front : float
        Mass of each front wheel station [kg].
    unsprung_mass_rear : float
        Mass of each rear wheel station [kg].
    spring_front : float
        Suspension stiffness of each front wheel [N/m].
    spring_rear : float
        Suspension stiffness of each rear wheel [N/m].
    damper_front : float
        Suspension damping of each front wheel [N s/m].
    damper_rear : float
        Suspension damping of each rear wheel [N s/m].
    tyre_front : float
        Tyre stiffness of each front wheel [N/m].
    tyre_rear : float
        Tyre stiffness of each rear wheel [N/m].
    cg_to_front : float
        Centre of gravity to the front axle `lf` [m].
    cg_to_rear : float
        Centre of gravity to the rear axle `lr` [m].
    track_front : float
        Distance between the left and right front wheels `t` [m].
    track_rear : float
        Distance between the left and right rear wheels `t` [m].
    anti_roll_front : float
        Front anti-roll bar torsional stiffness [N m/rad] (0: none).
    anti_roll_rear : float
        Rear anti-roll bar torsional stiffness [N m/rad] (0: none).
    """

    sprung_mass: float
    pitch_inertia: float
    roll_inertia: float
    unsprung_mass_front: float
    unsprung_mass_rear: float
    spring_front: float
    spring_rear: float
    damper_front: float
    damper_rear: float
    tyre_front: float
    tyre_rear: float
    cg_to_front: float
    cg_to_rear: float
    track_front: float
    track_rear: float
    anti_roll_front: float = 0.0
    anti_roll_rear: float = 0.0

    MAY_BE_ZERO: ClassVar[tuple[str, ...]] = ("damper", "anti_roll")

    @property
    def wheelbase(self) -> float:
        """Axle distance `lf + lr` [m]."""
        return self.cg_to_front + self.cg_to_rear


def from_half_car(p: HalfCarParams, roll_inertia: float, track: float) -> FullCarParams:
    """The full car whose two sides are the half car `p` (so its body is twice the half car's).

    Parameters
    ----------
    p : HalfCarParams
        Each side of the car.
    roll_inertia : float
        Body roll inertia [kg m^2].
    track : float
        Track `t` of both axles [m].

    Returns
    -------
    FullCarParams
        The full car (no anti-roll bars).
    """
    return FullCarParams(
        sprung_mass=2.0 * p.sprung_mass, pitch_inertia=2.0 * p.pitch_inertia, roll_inertia=roll_inertia,
        unsprung_mass_front=p.unsprung_mass_front, unsprung_mass_rear=p.unsprung_mass_rear, spring_front=p.spring_front,
        spring_rear=p.spring_rear, damper_front=p.damper_front, damper_rear=p.damper_rear, tyre_front=p.tyre_front,
        tyre_rear=p.tyre_rear, cg_to_front=p.cg_to_front, cg_to_rear=p.cg_to_rear, track_front=track, track_rear=track,
    )  # fmt: skip


#: Presets: both sides of the half-car presets (`ridelab.models.halfcar`, where their sources are given). The
#: tracks and roll inertias are OUR estimates, not published values: the special vehicle (a ~6 t 4x4 truck) 1.9 m
#: and `Ix = ms (0.65 m)^2` (roll radius of gyration 0.65 m); the passenger car 1.5 m and `ms (0.55 m)^2`.
PRESETS: dict[str, FullCarParams] = {
    "special-vehicle": from_half_car(SPECIAL_VEHICLE, 2.0 * SPECIAL_VEHICLE.sprung_mass * 0.65**2, 1.9),
    "passenger-car": from_half_car(PASSENGER_CAR, 2.0 * PASSENGER_CAR.sprung_mass * 0.55**2, 1.5),
}


def _geometry(p: FullCarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per corner: longitudinal `x_c` [m], lateral `y_c` [m] and the deflection vectors `e_c` (4, 7)."""
    x = np.array([p.cg_to_front, p.cg_to_front, -p.cg_to_rear, -p.cg_to_rear])
    y = np.array([p.track_front / 2, -p.track_front / 2, p.track_rear / 2, -p.track_rear / 2])
    E = np.zeros((4, 7))
    for c in range(4):
        E[c, c] = 1.0
        E[c, 4:] = [-1.0, x[c], -y[c]]  # zu_c - z_bc
    return x, y, E


def matrices(p: FullCarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, damping and stiffness (suspension, anti-roll bars and tyres) on `g`, each shape (7, 7)."""
    _, _, E = _geometry(p)
    ks = np.array([p.spring_front, p.spring_front, p.spring_rear, p.spring_rear])
    cs = np.array([p.damper_front, p.damper_front, p.damper_rear, p.damper_rear])
    kt = np.array([p.tyre_front, p.tyre_front, p.tyre_rear, p.tyre_rear])
    M = np.diag([p.unsprung_mass_front, p.unsprung_mass_front, p.unsprung_mass_rear, p.unsprung_mass_rear,
                 p.sprung_mass, p.pitch_inertia, p.roll_inertia])  # fmt: skip
    K = E.T @ np.diag(ks) @ E
    for (left, right), k_arb, t in (((0, 1), p.anti_roll_front, p.track_front), ((2, 3), p.anti_roll_rear, p.track_rear)):
        d = E[left] - E[right]
        K += (k_arb / t**2) * np.outer(d, d)
    K[:4, :4] += np.diag(kt)
    return M, E.T @ np.diag(cs) @ E, K


def full_car(p: FullCarParams) -> StateSpace:
    """State-space full car `dx = A x + B [u; r]`, `y = C x + D [u; r]`.

    Parameters
    ----------
    p : FullCarParams
        The full car's masses [kg], inertias [kg m^2], springs, tyres and anti-roll bars [N/m], dampers [N s/m],
        axle distances and tracks [m].

    Returns
    -------
    StateSpace
        States `STATES`, inputs `FORCES` + `ROADS` (forces [N], road heights [m]), outputs `OUTPUTS`.
    """
    x_c, y_c, E = _geometry(p)
    M, Cs, K = matrices(p)
    kt = np.array([p.tyre_front, p.tyre_front, p.tyre_rear, p.tyre_rear])
    Minv = np.diag(1.0 / np.diag(M))
    Kt = np.zeros((7, 4))
    Kt[:4, :4] = np.diag(kt)
    A = np.zeros((14, 14))
    A[:7, 7:] = np.eye(7)
    A[7:, :7] = -Minv @ K
    A[7:, 7:] = -Minv @ Cs
    B = np.zeros((14, 8))
    B[7:, :4] = Minv @ (-E.T)
    B[7:, 4:] = Minv @ Kt
    acc = {name: (A[7 + i], B[7 + i]) for i, name in enumerate((*(f"wheel_acc_{c}" for c, _ in CORNERS),
                                                                "body_acc", "pitch_acc", "roll_acc"))}  # fmt: skip
    rows: dict[str, tuple[np.ndarray, np.ndarray]] = dict(acc)
    zx, zu = np.zeros(14), np.zeros(8)
    for j, (c, _) in enumerate(CORNERS):
        body_point = np.array([1.0, -x_c[j], y_c[j]])  # z_bc = [zs, phi, theta] . this
        rows[f"body_acc_{c}"] = (body_point @ np.array([A[11], A[12], A[13]]), body_point @ np.array([B[11], B[12], B[13]]))
        rows[f"susp_{c}"] = (np.r_[-E[j], np.zeros(7)], zu)
        tyre_x = np.zeros(14)
        tyre_x[j] = 1.0
        tyre_u = np.zeros(8)
        tyre_u[4 + j] = -1.0
        rows[f"tyre_{c}"] = (tyre_x, tyre_u)
        force_u = np.zeros(8)
        force_u[j] = 1.0
        rows[f"force_{c}"] = (zx, force_u)
        rows[f"body_vel_{c}"] = (np.r_[np.zeros(11), body_point], zu)
        wheel_v = np.zeros(14)
        wheel_v[7 + j] = 1.0
        rows[f"wheel_vel_{c}"] = (wheel_v, zu)
    C = np.array([rows[o][0] for o in OUTPUTS])
    D = np.array([rows[o][1] for o in OUTPUTS])
    return StateSpace(A=A, B=B, C=C, D=D, states=STATES, inputs=FORCES + ROADS, outputs=OUTPUTS, forces=FORCES,
                      roads=ROADS)  # fmt: skip


def modal_frequencies(p: FullCarParams) -> dict[str, float]:
    """Undamped natural frequencies of the passive full car [Hz] (`det(K - w^2 M) = 0`, tyres grounded).

    Each mode is named by its dominant coordinate (kinetic-energy share): `bounce`, `pitch`, `roll`, and per
    axle `wheel_hop_<axle>` (its wheels in phase) and `axle_tramp_<axle>` (in antiphase).

    Parameters
    ----------
    p : FullCarParams
        The full car.

    Returns
    -------
    dict
        Mode name to frequency [Hz].
    """
    import scipy.linalg as sla

    M, _, K = matrices(p)
    w2, V = sla.eigh(K, M)
    out: dict[str, float] = {}
    for j in range(7):
        energy = np.diag(M) * V[:, j] ** 2
        k = int(np.argmax(energy))
        if k >= 4:
            name = ("bounce", "pitch", "roll")[k - 4]
        else:
            axle = "front" if k < 2 else "rear"
            pair = V[:2, j] if k < 2 else V[2:4, j]
            name = f"{'wheel_hop' if pair[0] * pair[1] > 0 else 'axle_tramp'}_{axle}"
        while name in out:  # (a degenerate case names its second mode apart)
            name += "_2"
        out[name] = float(np.sqrt(max(w2[j], 0.0)) / (2 * np.pi))
    return out


def static_tyre_loads(p: FullCarParams) -> tuple[float, float]:
    """Static load of each front and each rear tyre.

    Parameters
    ----------
    p : FullCarParams
        The full car.

    Returns
    -------
    tuple of float
        `(ms lr / (2 L) + muf) g` and `(ms lf / (2 L) + mur) g` [N].
    """
    L = p.wheelbase
    return (
        (p.sprung_mass * p.cg_to_rear / (2 * L) + p.unsprung_mass_front) * G0,
        (p.sprung_mass * p.cg_to_front / (2 * L) + p.unsprung_mass_rear) * G0,
    )


#: A mode's name by its dominant state (messages).
STATE_MODES = {
    **{s: f"{'front' if t[0] == 'f' else 'rear'} wheel hop" for _, t in CORNERS for s in (f"zu{t}", f"dzu{t}")},
    "zs": "body bounce", "dzs": "body bounce", "phi": "pitch", "dphi": "pitch", "theta": "roll", "dtheta": "roll",
    **{f"q{t}": f"road {c.replace('_', ' ')}" for c, t in CORNERS},
}  # fmt: skip


def vehicle(p: FullCarParams) -> Vehicle:
    """The full car as a `ridelab.models.vehicle.Vehicle`: four corners.

    The front pair is at 0, the rear pair at the wheelbase; left tracks at `+t/2`, right at `-t/2`.

    Parameters
    ----------
    p : FullCarParams
        The full car.

    Returns
    -------
    Vehicle
        The model with its corners, performance outputs, sensors and names.
    """
    Ff, Fr = static_tyre_loads(p)
    _, y_c, _ = _geometry(p)
    corners = tuple(
        Corner(name=c, force=f"force_{c}", road=f"road_{c}", suspension=f"susp_{c}", tyre=f"tyre_{c}",
               tyre_stiffness=p.tyre_front if t[0] == "f" else p.tyre_rear, static_load=Ff if t[0] == "f" else Fr,
               road_offset=0.0 if t[0] == "f" else p.wheelbase, body_velocity=f"body_vel_{c}",
               wheel_velocity=f"wheel_vel_{c}", road_state=f"q{t}",
               spring=p.spring_front if t[0] == "f" else p.spring_rear, lateral=float(y_c[j]))
        for j, (c, t) in enumerate(CORNERS)
    )  # fmt: skip
    acc_outputs = ("body_acc", "pitch_acc", "roll_acc", *(f"{k}_{c}" for k in ("wheel_acc", "body_acc") for c, _ in CORNERS))
    return Vehicle(
        kind="full", params=p, system=full_car(p), corners=corners, performance=PERFORMANCE, sensors=SENSORS,
        accelerations=ACCELERATIONS, modes_hz=modal_frequencies(p), rms_signals=RMS_SIGNALS,
        comfort={"vertical": "body_acc", "pitch": "pitch_acc", "roll": "roll_acc"}, acceleration_outputs=acc_outputs,
        state_modes=STATE_MODES,
    )  # fmt: skip
