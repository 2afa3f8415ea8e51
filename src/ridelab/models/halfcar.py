"""Four-degree-of-freedom half-car model (paper eqs. 3-7, docs/explanation/vehicles.md).

Equations of motion (displacements up, pitch `phi` nose down, so the body
points above the axles are `zsf = zs - lf*phi` and `zsr = zs + lr*phi`;
actuator force `u` pushes the body up and the wheel down):

```text
muf*ddzuf = ktf*(qf-zuf) - Fsf - uf
mur*ddzur = ktr*(qr-zur) - Fsr - ur
ms *ddzs  = Fsf + Fsr + uf + ur
J  *ddphi = -lf*(Fsf + uf) + lr*(Fsr + ur)
Fsf = csf*(dzuf-dzsf) + ksf*(zuf-zsf),  Fsr likewise
```

State `x = [zuf, zur, zs, phi, dzuf, dzur, dzs, dphi]`; inputs
`[force_front, force_rear, road_front, road_rear]`. The outputs are a
catalogue of named signals (see `OUTPUTS`); the paper's `Y` of eq. (7)
is `PAPER_OUTPUTS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import StateSpace
from ridelab.models.vehicle import Corner, Params, Vehicle

__all__ = ["HalfCarParams", "half_car", "modal_frequencies", "static_tyre_loads", "vehicle"]

STATES = ("zuf", "zur", "zs", "phi", "dzuf", "dzur", "dzs", "dphi")
FORCES = ("force_front", "force_rear")
ROADS = ("road_front", "road_rear")
INPUTS = FORCES + ROADS

#: Paper eq. (7): Y = [ddzuf, ddzur, ddzs, ddphi, zuf-qf, zur-qr, zsf-zuf, zsr-zur].
PAPER_OUTPUTS = (
    "wheel_acc_front",
    "wheel_acc_rear",
    "body_acc",
    "pitch_acc",
    "tyre_front",
    "tyre_rear",
    "susp_front",
    "susp_rear",
)
#: Absolute vertical velocities of the body points above the axles and of the wheels [m/s] (for damping laws).
VELOCITIES = ("body_vel_front", "body_vel_rear", "wheel_vel_front", "wheel_vel_rear")
#: Every named output of `half_car` (units: m/s^2, rad/s^2, m, N, m/s).
OUTPUTS = (*PAPER_OUTPUTS, "body_acc_front", "body_acc_rear", *FORCES, *VELOCITIES)
#: Performance outputs of the LQR cost (paper eq. 14), in weight order q1..q5.
PERFORMANCE = ("body_acc", "susp_front", "susp_rear", "tyre_front", "tyre_rear")
#: Sensors a scenario may choose (docs/explanation/vehicles.md).
SENSORS = (
    "body_acc",
    "pitch_acc",
    "body_acc_front",
    "body_acc_rear",
    "wheel_acc_front",
    "wheel_acc_rear",
    "susp_front",
    "susp_rear",
)


def acceleration_rows(p: HalfCarParams) -> dict[str, np.ndarray]:
    """Acceleration outputs as combinations of `[ddzuf, ddzur, ddzs, ddphi]`."""
    lf, lr = p.cg_to_front, p.cg_to_rear
    return {
        "wheel_acc_front": np.array([1.0, 0, 0, 0]),
        "wheel_acc_rear": np.array([0, 1.0, 0, 0]),
        "body_acc": np.array([0, 0, 1.0, 0]),
        "pitch_acc": np.array([0, 0, 0, 1.0]),
        "body_acc_front": np.array([0, 0, 1.0, -lf]),
        "body_acc_rear": np.array([0, 0, 1.0, lr]),
    }


#: Accelerations that are reported beside the estimated states.
ACCELERATIONS = {"ddzuf": "wheel_acc_front", "ddzur": "wheel_acc_rear", "ddzs": "body_acc", "ddphi": "pitch_acc"}


@dataclass(frozen=True)
class HalfCarParams(Params):
    """Physical parameters of the half car (one side of the vehicle).

    Parameters
    ----------
    sprung_mass : float
        Body mass `ms` [kg].
    pitch_inertia : float
        Body pitch moment of inertia `J` [kg m^2].
    unsprung_mass_front : float
        Front axle mass `muf` [kg].
    unsprung_mass_rear : float
        Rear axle mass `mur` [kg].
    spring_front : float
        Front suspension stiffness `ksf` [N/m].
    spring_rear : float
        Rear suspension stiffness `ksr` [N/m].
    damper_front : float
        Front suspension damping `csf` [N s/m].
    damper_rear : float
        Rear suspension damping `csr` [N s/m].
    tyre_front : float
        Front tyre stiffness `ktf` [N/m].
    tyre_rear : float
        Rear tyre stiffness `ktr` [N/m].
    cg_to_front : float
        Centre of gravity to the front axle `lf` [m].
    cg_to_rear : float
        Centre of gravity to the rear axle `lr` [m].
    """

    sprung_mass: float
    pitch_inertia: float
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

    @property
    def wheelbase(self) -> float:
        """Axle distance `lf + lr` [m]."""
        return self.cg_to_front + self.cg_to_rear


#: Estimate for one side of a ~6 t 4x4 off-road truck (docs/explanation/results.md). The paper's
#: Table 1 is missing from our copy: these are NOT the paper's values, only a
#: plausible special vehicle (bounce ~1.3 Hz, pitch ~1.8 Hz, wheel hop ~7.6/8.9 Hz).
SPECIAL_VEHICLE = HalfCarParams(
    sprung_mass=3000.0,
    pitch_inertia=8400.0,
    unsprung_mass_front=300.0,
    unsprung_mass_rear=400.0,
    spring_front=120e3,
    spring_rear=160e3,
    damper_front=8e3,
    damper_rear=10e3,
    tyre_front=900e3,
    tyre_rear=900e3,
    cg_to_front=1.6,
    cg_to_rear=2.2,
)

#: Light passenger car: the half-car benchmark used widely in the active
#: suspension literature of H. Gao and co-workers, e.g. H. Li, H. Liu, H. Gao,
#: P. Shi, "Reliable fuzzy control for active suspension systems with actuator
#: delay and fault", IEEE Trans. Fuzzy Systems 20(2), 2012, 342-357 (Table I:
#: ms 690 kg, I 1222 kg m^2, mf 40 kg, mr 45 kg, ksf 18 kN/m, ksr 22 kN/m,
#: bf = br 1 kN s/m, ktf = ktr 200 kN/m, a 1.3 m, b 1.5 m).
PASSENGER_CAR = HalfCarParams(
    sprung_mass=690.0,
    pitch_inertia=1222.0,
    unsprung_mass_front=40.0,
    unsprung_mass_rear=45.0,
    spring_front=18e3,
    spring_rear=22e3,
    damper_front=1e3,
    damper_rear=1e3,
    tyre_front=200e3,
    tyre_rear=200e3,
    cg_to_front=1.3,
    cg_to_rear=1.5,
)

PRESETS: dict[str, HalfCarParams] = {"special-vehicle": SPECIAL_VEHICLE, "passenger-car": PASSENGER_CAR}


def half_car(p: HalfCarParams) -> StateSpace:
    """State-space half car `dx = A x + B [u; r]`, `y = C x + D [u; r]`.

    Parameters
    ----------
    p : HalfCarParams
        The half car's masses [kg], pitch inertia [kg m^2], springs and tyres [N/m], dampers [N s/m] and axle
        distances [m].

    Returns
    -------
    StateSpace
        States `STATES`, inputs `INPUTS` (forces [N], road
        heights [m]), outputs `OUTPUTS`.

    Notes
    -----
    With generalised coordinates `g = [zuf, zur, zs, phi]` the front
    deflection is `zuf - zsf = e_f . g` with `e_f = [1, 0, -1, lf]` (rear:
    `e_r = [0, 1, -1, -lr]`); the suspension and actuator forces act on `g`
    through `-e_f` and `-e_r`, so `M ddg + Cs dg + (Ks + Kt) g = Kt r - [e_f e_r] u`
    with `Ks = ksf e_f e_f' + ksr e_r e_r'` and `Cs` likewise.
    """
    lf, lr = p.cg_to_front, p.cg_to_rear
    e_f = np.array([1.0, 0.0, -1.0, lf])
    e_r = np.array([0.0, 1.0, -1.0, -lr])
    M = np.diag([p.unsprung_mass_front, p.unsprung_mass_rear, p.sprung_mass, p.pitch_inertia])
    Ks = p.spring_front * np.outer(e_f, e_f) + p.spring_rear * np.outer(e_r, e_r)
    Cs = p.damper_front * np.outer(e_f, e_f) + p.damper_rear * np.outer(e_r, e_r)
    Kt = np.zeros((4, 2))
    Kt[0, 0], Kt[1, 1] = p.tyre_front, p.tyre_rear
    Ktg = Kt @ np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    Gu = -np.column_stack([e_f, e_r])
    Minv = np.diag(1.0 / np.diag(M))

    A = np.zeros((8, 8))
    A[:4, 4:] = np.eye(4)
    A[4:, :4] = -Minv @ (Ks + Ktg)
    A[4:, 4:] = -Minv @ Cs
    B = np.zeros((8, 4))
    B[4:, :2] = Minv @ Gu
    B[4:, 2:] = Minv @ Kt

    # Output rows by name: accelerations are rows of [A B]; displacements are
    # linear in g and r.
    acc = {name: (A[4 + i], B[4 + i]) for i, name in enumerate(("wheel_acc_front", "wheel_acc_rear", "body_acc", "pitch_acc"))}
    zero_x, zero_u = np.zeros(8), np.zeros(4)
    rows: dict[str, tuple[np.ndarray, np.ndarray]] = dict(acc)
    rows["tyre_front"] = (np.r_[1.0, 0, 0, 0, 0, 0, 0, 0], np.array([0, 0, -1.0, 0]))
    rows["tyre_rear"] = (np.r_[0, 1.0, 0, 0, 0, 0, 0, 0], np.array([0, 0, 0, -1.0]))
    rows["susp_front"] = (np.r_[-e_f, np.zeros(4)], zero_u)
    rows["susp_rear"] = (np.r_[-e_r, np.zeros(4)], zero_u)
    ddzs, ddphi = acc["body_acc"], acc["pitch_acc"]
    rows["body_acc_front"] = (ddzs[0] - lf * ddphi[0], ddzs[1] - lf * ddphi[1])
    rows["body_acc_rear"] = (ddzs[0] + lr * ddphi[0], ddzs[1] + lr * ddphi[1])
    rows["force_front"] = (zero_x, np.array([1.0, 0, 0, 0]))
    rows["force_rear"] = (zero_x, np.array([0, 1.0, 0, 0]))
    rows["body_vel_front"] = (np.r_[np.zeros(4), 0, 0, 1.0, -lf], zero_u)
    rows["body_vel_rear"] = (np.r_[np.zeros(4), 0, 0, 1.0, lr], zero_u)
    rows["wheel_vel_front"] = (np.r_[np.zeros(4), 1.0, 0, 0, 0], zero_u)
    rows["wheel_vel_rear"] = (np.r_[np.zeros(4), 0, 1.0, 0, 0], zero_u)
    C = np.array([rows[o][0] for o in OUTPUTS])
    D = np.array([rows[o][1] for o in OUTPUTS])
    return StateSpace(A=A, B=B, C=C, D=D, states=STATES, inputs=INPUTS, outputs=OUTPUTS, forces=FORCES, roads=ROADS)


def modal_frequencies(p: HalfCarParams) -> dict[str, float]:
    """Undamped natural frequencies of the passive half car [Hz].

    Solves `det(K - w^2 M) = 0` with the tyres grounded and classifies the
    four modes by their dominant coordinate (energy share).

    Parameters
    ----------
    p : HalfCarParams
        The half car.

    Returns
    -------
    dict
        `{"bounce", "pitch", "wheel_hop_front", "wheel_hop_rear"}` [Hz].
    """
    import scipy.linalg as sla

    lf, lr = p.cg_to_front, p.cg_to_rear
    e_f = np.array([1.0, 0.0, -1.0, lf])
    e_r = np.array([0.0, 1.0, -1.0, -lr])
    M = np.diag([p.unsprung_mass_front, p.unsprung_mass_rear, p.sprung_mass, p.pitch_inertia])
    K = p.spring_front * np.outer(e_f, e_f) + p.spring_rear * np.outer(e_r, e_r)
    K[0, 0] += p.tyre_front
    K[1, 1] += p.tyre_rear
    w2, V = sla.eigh(K, M)
    names = ("wheel_hop_front", "wheel_hop_rear", "bounce", "pitch")
    out: dict[str, float] = {}
    for j in range(4):
        energy = np.diag(M) * V[:, j] ** 2
        out[names[int(np.argmax(energy))]] = float(np.sqrt(w2[j]) / (2 * np.pi))
    return out


#: Standard gravity [m/s^2] (ISO 80000-3).
G0 = 9.80665


def static_tyre_loads(p: HalfCarParams) -> tuple[float, float]:
    """Static tyre loads of the half car's front and rear tyres.

    Parameters
    ----------
    p : HalfCarParams
        The half car.

    Returns
    -------
    tuple of float
        `(ms lr/L + muf) g` and `(ms lf/L + mur) g` [N].
    """
    L = p.wheelbase
    return (
        (p.sprung_mass * p.cg_to_rear / L + p.unsprung_mass_front) * G0,
        (p.sprung_mass * p.cg_to_front / L + p.unsprung_mass_rear) * G0,
    )


#: The paper's LQG-vs-passive changes [%] (section 4 of the paper).
PAPER_CHANGE_PCT = {"body_acc": -35.36, "susp_front": 27.92, "susp_rear": 22.38, "tyre_front": 28.43, "tyre_rear": 16.12}
#: Signals whose RMS is reported (docs/reference/outputs.md, `controllers.<c>.rms`).
RMS_SIGNALS = ("body_acc", "pitch_acc", "susp_front", "susp_rear", "tyre_front", "tyre_rear", "force_front", "force_rear")
#: A mode's name by its dominant state (messages).
STATE_MODES = {
    "zuf": "front wheel hop", "dzuf": "front wheel hop", "zur": "rear wheel hop", "dzur": "rear wheel hop",
    "zs": "body bounce", "dzs": "body bounce", "phi": "pitch", "dphi": "pitch", "qf": "front road", "qr": "rear road",
}  # fmt: skip


def vehicle(p: HalfCarParams) -> Vehicle:
    """The half car as a `ridelab.models.vehicle.Vehicle` (docs/explanation/vehicles.md).

    Two corners (front at 0, rear at the wheelbase), the paper's performance outputs and sensors.

    Parameters
    ----------
    p : HalfCarParams
        The half car.

    Returns
    -------
    Vehicle
        The model with its corners, performance outputs, sensors and names.
    """
    Ff, Fr = static_tyre_loads(p)
    corners = tuple(
        Corner(
            name=a,
            force=f"force_{a}",
            road=f"road_{a}",
            suspension=f"susp_{a}",
            tyre=f"tyre_{a}",
            tyre_stiffness=kt,
            static_load=load,
            road_offset=off,
            body_velocity=f"body_vel_{a}",
            wheel_velocity=f"wheel_vel_{a}",
            road_state=q,
            spring=ks,
        )
        for a, kt, load, off, q, ks in (
            ("front", p.tyre_front, Ff, 0.0, "qf", p.spring_front),
            ("rear", p.tyre_rear, Fr, p.wheelbase, "qr", p.spring_rear),
        )
    )
    return Vehicle(
        kind="half", params=p, system=half_car(p), corners=corners, performance=PERFORMANCE, sensors=SENSORS,
        accelerations=ACCELERATIONS, modes_hz=modal_frequencies(p), rms_signals=RMS_SIGNALS,
        comfort={"vertical": "body_acc", "pitch": "pitch_acc"}, acceleration_outputs=tuple(acceleration_rows(p)),
        state_modes=STATE_MODES,
    )  # fmt: skip
