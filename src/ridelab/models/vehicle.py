"""What ridelab needs of a vehicle model, whatever its wheels and actuators.

Every vehicle model (today the half car, :func:`ridelab.models.halfcar.vehicle`)
builds a :class:`Vehicle`: its named continuous state-space model (with the
roles of its inputs: actuator forces and road heights), its wheel stations
(:class:`Corner`: which force, road, deflection and tyre outputs belong to a
wheel, its tyre stiffness, static load and position along the vehicle), the
performance outputs of the LQR cost, the sensors a scenario may choose, the
accelerations reported beside the estimated states and the modal frequencies.
Modules outside :mod:`ridelab.models` use these alone: a new vehicle is a new
builder, not a branch in the pipeline.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from ridelab.models.statespace import StateSpace


@dataclass(frozen=True)
class Corner:
    """One wheel station.

    Parameters
    ----------
    name : str — used in output keys (``dlc_<name>``, ``three_sigma_<name>``), e.g. ``"front"``
    force : str — its actuator's force input [N]
    road : str — the road-height input under its tyre [m]
    suspension : str — its suspension-deflection output [m]
    tyre : str — its tyre-deflection output ``zu - q`` [m]
    tyre_stiffness : float — ``kt`` [N/m]
    static_load : float — static tyre load [N]
    road_offset : float — distance behind the foremost axle [m] (its road input is the foremost one delayed by
        ``road_offset / speed``)
    body_velocity : str — the output of the absolute vertical velocity of the body point above it [m/s]
    wheel_velocity : str — the output of its wheel's absolute vertical velocity [m/s]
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

    def __post_init__(self) -> None:
        for key in ("tyre_stiffness", "static_load"):
            if not getattr(self, key) > 0:
                raise ValueError(f"corner {self.name!r}: {key} = {getattr(self, key)!r}: must be > 0")
        if not self.road_offset >= 0:
            raise ValueError(f"corner {self.name!r}: road_offset = {self.road_offset!r}: must be >= 0 m")


@dataclass(frozen=True)
class Vehicle:
    """A vehicle model as the rest of ridelab sees it.

    Parameters
    ----------
    kind : str — the model (``"half"``)
    system : StateSpace — continuous model; inputs ``forces`` [N] and ``roads`` [m] (its roles), outputs the
        named signals [m/s^2, rad/s^2, m, N]
    corners : tuple of Corner — in the order of ``system.forces`` and ``system.roads``
    performance : tuple of str — outputs of the LQR cost, in weight order (q1, q2, ...)
    sensors : tuple of str — outputs a scenario may measure
    accelerations : mapping of str to str — acceleration estimates reported beside the states, by name, to the
        output they equal
    modes_hz : mapping of str to float — undamped natural frequencies of the passive vehicle [Hz]
    """

    kind: str
    system: StateSpace
    corners: tuple[Corner, ...]
    performance: tuple[str, ...]
    sensors: tuple[str, ...]
    accelerations: Mapping[str, str]
    modes_hz: Mapping[str, float]

    def __post_init__(self) -> None:
        s = self.system
        if tuple(c.force for c in self.corners) != s.forces or tuple(c.road for c in self.corners) != s.roads:
            raise ValueError(f"corners must list the forces {s.forces} and roads {s.roads} in order")
        missing = [o for c in self.corners for o in (c.suspension, c.tyre, c.body_velocity, c.wheel_velocity)
                   if o not in s.outputs]  # fmt: skip
        missing += [o for o in (*self.performance, *self.sensors, *self.accelerations.values()) if o not in s.outputs]
        if missing:
            raise ValueError(f"outputs {missing} are not outputs of the model {s.outputs}")
        object.__setattr__(self, "accelerations", MappingProxyType(dict(self.accelerations)))
        object.__setattr__(self, "modes_hz", MappingProxyType(dict(self.modes_hz)))

    @property
    def length(self) -> float:
        """Distance from the foremost to the rearmost axle [m] (the wheelbase)."""
        return max(c.road_offset for c in self.corners)
