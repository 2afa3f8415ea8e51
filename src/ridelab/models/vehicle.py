"""What ridelab needs of a vehicle model, whatever its wheels and actuators.

Every vehicle model (`ridelab.models.quartercar`, `ridelab.models.halfcar`,
`ridelab.models.fullcar`) builds a `Vehicle`: its named continuous
state-space model (with the roles of its inputs: actuator forces and road
heights), its wheel stations (`Corner`: which force, road, deflection
and tyre outputs belong to a wheel, its tyre stiffness, static load and
position on the vehicle), the performance outputs of the LQR cost, the sensors
a scenario may choose, the signals reported, the comfort axes, the
accelerations reported beside the estimated states and the modal frequencies.
Modules outside `ridelab.models` use these alone: a new vehicle is a new
builder (registered in `ridelab.models.registry`), not a branch in the
pipeline.

The road under the corners: every corner's tyre runs on a wheel track (its
lateral position) at its axle (its distance behind the foremost axle). A
corner's road input is the road of its track delayed by `road_offset /
speed`; `Vehicle.axle_map` says which of the (at most two) axles a road
input belongs to.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from ridelab.models.statespace import Array, StateSpace

__all__ = ["Params", "Corner", "Vehicle"]


class Params:
    """What every vehicle model's parameter dataclass shares: validation and the scenario-key form.

    Each value is finite and positive (`>= 0` for the keys starting with one of `MAY_BE_ZERO`, e.g. dampers).
    """

    MAY_BE_ZERO: ClassVar[tuple[str, ...]] = ("damper",)

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            zero_ok = f.name.startswith(self.MAY_BE_ZERO)
            if not (np.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
                raise ValueError(f"{f.name} = {v!r}: must be finite and {'>= 0' if zero_ok else '> 0'}")

    def as_dict(self) -> dict[str, float]:
        """Parameters by scenario key."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}  # type: ignore[arg-type]


@dataclass(frozen=True)
class Corner:
    """One wheel station.

    Parameters
    ----------
    name : str
        Used in output keys (`dlc_<name>`, `three_sigma_<name>`), e.g. `"front"`.
    force : str
        Its actuator's force input [N].
    road : str
        The road-height input under its tyre [m].
    suspension : str
        Its suspension-deflection output [m].
    tyre : str
        Its tyre-deflection output `zu - q` [m].
    tyre_stiffness : float
        `kt` [N/m].
    static_load : float
        Static tyre load [N].
    road_offset : float
        Distance behind the foremost axle [m] (its road input is its track's road at the foremost axle delayed by
        `road_offset / speed`).
    body_velocity : str
        The output of the absolute vertical velocity of the body point above it [m/s].
    wheel_velocity : str
        The output of its wheel's absolute vertical velocity [m/s].
    road_state : str
        The name of its road height in the road-augmented design state (e.g. `"qf"`).
    spring : float
        Its suspension stiffness [N/m] (the default bump stop is ten times it).
    lateral : float
        Lateral position of its wheel track [m], positive left (0: the vehicle's centre line).
    """

    name: str
    force: str
    road: str
    suspension: str
    tyre: str
    tyre_stiffness: float
    static_load: float
    road_offset: float
    body_velocity: str
    wheel_velocity: str
    road_state: str
    spring: float
    lateral: float = 0.0

    def __post_init__(self) -> None:
        for key in ("tyre_stiffness", "static_load", "spring"):
            if not getattr(self, key) > 0:
                raise ValueError(f"corner {self.name!r}: {key} = {getattr(self, key)!r}: must be > 0")
        if not self.road_offset >= 0:
            raise ValueError(f"corner {self.name!r}: road_offset = {self.road_offset!r}: must be >= 0 m")
        if not np.isfinite(self.lateral):
            raise ValueError(f"corner {self.name!r}: lateral = {self.lateral!r}: must be finite")


@dataclass(frozen=True)
class Vehicle:
    """A vehicle model as the rest of ridelab sees it.

    Parameters
    ----------
    kind : str
        The model (`"quarter"`, `"half"`, `"full"`).
    params : object
        Its parameters (a frozen dataclass with `as_dict()`; SI units).
    system : StateSpace
        Continuous model; inputs `forces` [N] and `roads` [m] (its roles), outputs the named signals [m/s^2,
        rad/s^2, m, N, m/s].
    corners : tuple of Corner
        In the order of `system.forces` and `system.roads`.
    performance : tuple of str
        Outputs of the LQR cost, in weight order (q1, q2, ...).
    sensors : tuple of str
        Outputs a scenario may measure.
    accelerations : mapping of str to str
        Acceleration estimates reported beside the states, by name, to the output they equal.
    modes_hz : mapping of str to float
        Undamped natural frequencies of the passive vehicle [Hz].
    rms_signals : tuple of str
        The outputs whose RMS is reported (`controllers.<c>.rms`), forces last.
    comfort : mapping of str to str
        ISO 2631-1 axes to outputs: `"vertical"` (Wk, m/s^2) and any of `"pitch"`, `"roll"` (We, rad/s^2).
    acceleration_outputs : tuple of str
        The outputs that are accelerations (a bump-stop or lift-off force of the nonlinear plant acts on them,
        `nonlinear_rows`).
    state_modes : mapping of str to str
        A mode's name by the state that dominates it (for messages).
    """

    kind: str
    params: Any
    system: StateSpace
    corners: tuple[Corner, ...]
    performance: tuple[str, ...]
    sensors: tuple[str, ...]
    accelerations: Mapping[str, str]
    modes_hz: Mapping[str, float]
    rms_signals: tuple[str, ...]
    comfort: Mapping[str, str]
    acceleration_outputs: tuple[str, ...]
    state_modes: Mapping[str, str]

    def __post_init__(self) -> None:
        s = self.system
        if tuple(c.force for c in self.corners) != s.forces or tuple(c.road for c in self.corners) != s.roads:
            raise ValueError(f"corners must list the forces {s.forces} and roads {s.roads} in order")
        missing = [o for c in self.corners for o in (c.suspension, c.tyre, c.body_velocity, c.wheel_velocity)
                   if o not in s.outputs]  # fmt: skip
        named = (*self.performance, *self.sensors, *self.accelerations.values(), *self.rms_signals,
                 *self.comfort.values(), *self.acceleration_outputs)  # fmt: skip
        missing += [o for o in named if o not in s.outputs]
        if missing:
            raise ValueError(f"outputs {missing} are not outputs of the model {s.outputs}")
        if "vertical" not in self.comfort or set(self.comfort) - {"vertical", "pitch", "roll"}:
            raise ValueError(f"comfort axes {list(self.comfort)}: 'vertical' and any of 'pitch', 'roll'")
        if not set(self.comfort.values()) <= set(self.rms_signals):
            raise ValueError(f"the comfort outputs {list(self.comfort.values())} must be reported signals {self.rms_signals}")
        names = [c.road_state for c in self.corners]
        if len(set(names)) != len(names) or set(names) & set(s.states):
            raise ValueError(f"road states {names} must be distinct and not vehicle states")
        if len(self.axle_offsets) > 2:
            raise ValueError(f"corners at {len(self.axle_offsets)} axle positions {self.axle_offsets}: at most two")
        for key in ("accelerations", "modes_hz", "comfort", "state_modes"):
            object.__setattr__(self, key, MappingProxyType(dict(getattr(self, key))))

    @property
    def length(self) -> float:
        """Distance from the foremost to the rearmost axle [m] (the wheelbase; 0 for one axle)."""
        return max(c.road_offset for c in self.corners)

    @property
    def axle_offsets(self) -> tuple[float, ...]:
        """The distinct axle positions behind the foremost axle [m], front first."""
        return tuple(sorted({c.road_offset for c in self.corners}))

    @property
    def axle_map(self) -> Array:
        """Which axle each road input is at, shape (n_roads, 2): row `i` is `[1, 0]` for a corner on the
        foremost axle, `[0, 1]` on the rear one; the road inputs are `[q_front, q_rear] @ axle_map.T` for a
        road that is the same on every track (a one-axle vehicle has no rear column: zeros).
        """
        P = np.zeros((len(self.corners), 2))
        for i, c in enumerate(self.corners):
            P[i, 0 if c.road_offset == 0 else 1] = 1.0
        return P

    @property
    def track_map(self) -> Array:
        """Which axle and wheel track each road input is at, shape (n_roads, 4) over `[front, rear, front_right,
        rear_right]`: a corner right of the centre line (`lateral < 0`) on the right track, the others on the left
        (a vehicle on the centre line has one track).
        """
        P = np.zeros((len(self.corners), 4))
        A = self.axle_map
        for i, c in enumerate(self.corners):
            if c.lateral < 0:
                P[i, 2:] = A[i]
            else:
                P[i, :2] = A[i]
        return P

    @property
    def sides(self) -> dict[str, float]:
        """The lateral position of each wheel track [m]: `"left"` (and `"right"` for a vehicle with two), the mean
        of its corners' (positive left).
        """
        left = [c.lateral for c in self.corners if c.lateral >= 0]
        right = [c.lateral for c in self.corners if c.lateral < 0]
        return {"left": float(np.mean(left)), **({"right": float(np.mean(right))} if right else {})}

    @property
    def road_states(self) -> tuple[str, ...]:
        """The road heights in the road-augmented design state, in road-input order."""
        return tuple(c.road_state for c in self.corners)

    @property
    def road_noises(self) -> tuple[str, ...]:
        """The white-noise inputs of the design model's road states (`w_<corner>`), in road-input order."""
        return tuple(f"w_{c.name}" for c in self.corners)

    @property
    def change_signals(self) -> tuple[str, ...]:
        """The reported signals with a change against passive (not the forces: passive has none)."""
        return tuple(s for s in self.rms_signals if s not in self.system.forces)


def signal_unit(name: str) -> str:
    """The SI unit of a vehicle output or road input by the naming the models share (ASCII): `pitch_acc*` and
    `roll_acc*` rad/s^2, other `*_acc*` m/s^2, `force*` N, `susp*`/`tyre*`/`road*` m, `*_vel*` m/s.
    """
    if name.startswith(("pitch_acc", "roll_acc")):
        return "rad/s^2"
    for prefix, u in (("force", "N"), ("susp", "m"), ("tyre", "m"), ("road", "m")):
        if name.startswith(prefix):
            return u
    return "m/s^2" if "_acc" in name else "m/s" if "_vel" in name else ""


def nonlinear_rows(vehicle: Vehicle, outputs: list[str] | tuple[str, ...]) -> Array:
    """How the nonlinear plant's forces `[F_bs (one per corner), f_lift (one per corner)]` [N] enter the named
    outputs, shape (n_outputs, 2 n_corners).

    A bump-stop force acts on body and wheel like its corner's actuator (the force input's feed-through); a
    lift-off correction on the wheel like its tyre (the road input's feed-through over `kt`). Only the
    accelerations see them (a deflection or a force output does not jump with a force).
    """
    s = vehicle.system
    iu, ir = s.input_index(s.forces), s.input_index(s.roads)
    kt = np.array([c.tyre_stiffness for c in vehicle.corners])
    rows = np.zeros((len(outputs), 2 * len(vehicle.corners)))
    for j, o in enumerate(outputs):
        if o in vehicle.acceleration_outputs:
            k = s.outputs.index(o)
            rows[j] = np.concatenate([s.D[k, iu], s.D[k, ir] / kt])
    return rows
