"""The vehicle models a scenario may choose (`[vehicle] model`), and what each brings to a scenario.

Each `VehicleModel` names its parameter set and presets, builds its
`ridelab.models.vehicle.Vehicle`, and gives the scenario defaults that
depend on the model: the LQR weights of its performance outputs, the default
sensors and every sensor's default noise (docs/explanation/method.md#kalman-filter), and the
parameter groups of the robustness sweep. A new vehicle is a new entry here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

from ridelab.models import fullcar, halfcar, quartercar
from ridelab.models.vehicle import Vehicle

__all__ = ["VehicleModel"]


@dataclass(frozen=True)
class VehicleModel:
    """One selectable vehicle model.

    Parameters
    ----------
    name : str
        Its `[vehicle] model` value.
    params : type
        Its frozen parameter dataclass (keys are scenario keys, SI units).
    presets : mapping of str to params
        Named parameter sets (the first is the default).
    build : callable
        Params to `Vehicle`.
    weights : mapping of str to float
        Default LQR weight of each performance output (paper eq. 14 for the half car) [1/output unit^2].
    sensors : tuple of str
        The default sensor set.
    noise_std : mapping of str to float
        Default noise std of every sensor it has [sensor units].
    sweeps : mapping of str to tuple of str
        Robustness-sweep groups: a name to the parameters scaled together.
    published_change_pct : mapping of str to float
        Published LQG changes vs passive to show beside ridelab's (the paper's, for the half car) [%].
    """

    name: str
    params: type
    presets: Mapping[str, Any]
    build: Callable[[Any], Vehicle]
    weights: Mapping[str, float]
    sensors: tuple[str, ...]
    noise_std: Mapping[str, float]
    sweeps: Mapping[str, tuple[str, ...]]
    published_change_pct: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key in ("presets", "weights", "noise_std", "sweeps", "published_change_pct"):
            object.__setattr__(self, key, MappingProxyType(dict(getattr(self, key))))

    @property
    def keys(self) -> tuple[str, ...]:
        """Its parameter keys, in order."""
        return tuple(f.name for f in fields(self.params))

    def params_for(self, preset: str, overrides: Mapping[str, float]) -> Any:
        """The preset's parameters with `overrides` applied (ValueError naming the key of an invalid value)."""
        return self.params(**{**self.presets[preset].as_dict(), **overrides})


def unit_of(key: str) -> str:
    """The SI unit of a vehicle parameter key, by its name."""
    for prefix, unit in (("anti_roll", "N m/rad"), ("damper", "N s/m"), ("spring", "N/m"), ("tyre", "N/m"),
                         ("pitch_inertia", "kg m^2"), ("roll_inertia", "kg m^2"), ("sprung_mass", "kg"),
                         ("unsprung_mass", "kg"), ("cg_to", "m"), ("track", "m")):  # fmt: skip
        if key.startswith(prefix):
            return unit
    return ""


#: Factor ranges of the robustness sweep's parameter groups (one group at a time; a vehicle model names its groups and
#: the parameters each scales together, `VehicleModel.sweeps`; `ridelab.studies.robustness` sweeps them).
SWEEP_FACTORS: dict[str, tuple[float, float]] = {
    "sprung_mass": (0.7, 1.3),
    "pitch_inertia": (0.8, 1.2),
    "roll_inertia": (0.8, 1.2),
    "spring": (0.8, 1.2),
    "damper": (0.7, 1.3),
    "tyre": (0.9, 1.1),
    "anti_roll": (0.7, 1.3),
}


_HALF_NOISE = {
    "body_acc": 0.05, "pitch_acc": 0.05, "body_acc_front": 0.05, "body_acc_rear": 0.05, "wheel_acc_front": 0.5,
    "wheel_acc_rear": 0.5, "susp_front": 0.001, "susp_rear": 0.001,
}  # fmt: skip

HALF = VehicleModel(
    name="half", params=halfcar.HalfCarParams, presets=halfcar.PRESETS, build=halfcar.vehicle,
    weights={"body_acc": 8000.0, "susp_front": 100.0, "susp_rear": 100.0, "tyre_front": 10.0, "tyre_rear": 10.0},
    sensors=("body_acc", "pitch_acc", "wheel_acc_front", "wheel_acc_rear", "susp_front", "susp_rear"),
    noise_std=_HALF_NOISE,
    sweeps={
        "sprung_mass": ("sprung_mass",), "pitch_inertia": ("pitch_inertia",), "spring": ("spring_front", "spring_rear"),
        "damper": ("damper_front", "damper_rear"), "tyre": ("tyre_front", "tyre_rear"),
    },
    published_change_pct=halfcar.PAPER_CHANGE_PCT,
)  # fmt: skip

QUARTER = VehicleModel(
    name="quarter", params=quartercar.QuarterCarParams, presets=quartercar.PRESETS, build=quartercar.vehicle,
    weights={"body_acc": 8000.0, "susp": 100.0, "tyre": 10.0}, sensors=("body_acc", "wheel_acc", "susp"),
    noise_std={"body_acc": 0.05, "wheel_acc": 0.5, "susp": 0.001},
    sweeps={"sprung_mass": ("sprung_mass",), "spring": ("spring",), "damper": ("damper",), "tyre": ("tyre",)},
)  # fmt: skip

_CORNERS = [c for c, _ in fullcar.CORNERS]
FULL = VehicleModel(
    name="full", params=fullcar.FullCarParams, presets=fullcar.PRESETS, build=fullcar.vehicle,
    # twice the half car's body weight (the body is both sides): on identical tracks the full car's LQR is the half
    # car's on each side (tested); roll unweighted unless asked
    weights={"body_acc": 16000.0, "roll_acc": 0.0, **{f"susp_{c}": 100.0 for c in _CORNERS},
             **{f"tyre_{c}": 10.0 for c in _CORNERS}},
    sensors=("body_acc", "pitch_acc", "roll_acc", *(f"wheel_acc_{c}" for c in _CORNERS), *(f"susp_{c}" for c in _CORNERS)),
    noise_std={"body_acc": 0.05, "pitch_acc": 0.05, "roll_acc": 0.05, **{f"body_acc_{c}": 0.05 for c in _CORNERS},
               **{f"wheel_acc_{c}": 0.5 for c in _CORNERS}, **{f"susp_{c}": 0.001 for c in _CORNERS}},
    sweeps={
        "sprung_mass": ("sprung_mass",), "pitch_inertia": ("pitch_inertia",), "roll_inertia": ("roll_inertia",),
        "spring": ("spring_front", "spring_rear"), "damper": ("damper_front", "damper_rear"),
        "tyre": ("tyre_front", "tyre_rear"),
    },
)  # fmt: skip

#: Every vehicle model by its `[vehicle] model` name (the half car is the default).
MODELS: dict[str, VehicleModel] = {m.name: m for m in (QUARTER, HALF, FULL)}
DEFAULT_MODEL = "half"
