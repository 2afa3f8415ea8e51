"""The scenario schema (docs/reference/scenario.md): its sections and keys, with their types, ranges, defaults and
units.

A scenario is a TOML file; every section and key is optional and defaults to
the built-in paper scenario (`ridelab scenario show` prints it). Unknown keys
are errors. Every failure is a `ridelab.errors.ScenarioError` naming
the key, the value and what is allowed.
"""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Annotated, Any, Literal, TypeAlias

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from ridelab.errors import ScenarioError
from ridelab.models.registry import DEFAULT_MODEL, MODELS, unit_of
from ridelab.models.vehicle import Vehicle, signal_unit
from ridelab.roads.spec import ISO_CLASSES, RoadSpec, iso_gq_n0

__all__ = [
    "Scenario",
    "VehicleSection",
    "RoadSection",
    "LqrSection",
    "KalmanSection",
    "SimulationSection",
    "ControllerSection",
    "PlantSection",
    "FaultSection",
    "ValidationSection",
    "LogSection",
]

#: Default noise std of each sensor of every vehicle model (docs/explanation/method.md#kalman-filter) [m/s^2, rad/s^2, m].
DEFAULT_NOISE_STD: dict[str, float] = {k: v for m in MODELS.values() for k, v in m.noise_std.items()}

Pos = Annotated[float, Field(gt=0)]
NonNeg = Annotated[float, Field(ge=0)]
IsoClass = Literal["A", "B", "C", "D", "E", "F", "G", "H"]
IsoClassOrAuto = Literal["A", "B", "C", "D", "E", "F", "G", "H", "auto"]
if TYPE_CHECKING:
    Sensor: TypeAlias = str
    VehicleKind: TypeAlias = str
    Preset: TypeAlias = str
else:
    #: Every sensor of every vehicle model (which belong to the scenario's model is checked in check_scenario).
    Sensor = Literal[tuple(DEFAULT_NOISE_STD)]
    VehicleKind = Literal[tuple(MODELS)]
    Preset = Literal[tuple(dict.fromkeys(p for m in MODELS.values() for p in m.presets))]

assert set(IsoClass.__args__) == set(ISO_CLASSES)  # type: ignore[attr-defined]
#: The built-in controllers (docs/reference/scenario.md): no `[controller.<name>]` table needed.
CONTROLLERS = ("passive", "lqr", "lqg")
_DEFAULT_CONTROLLERS: tuple[str, ...] = ("passive", "lqr", "lqg", "lqg_robust")
#: The built-in scenario's named controller (docs/reference/scenario.md): the paper's LQG with loop transfer recovery.
DEFAULT_CONTROLLER_TABLES: dict[str, dict[str, Any]] = {"lqg_robust": {"kind": "lqg", "ltr": "auto", "disk_margin": 0.5}}


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def _vehicle_keys() -> dict[str, Any]:
    """Every parameter key of every vehicle model, optional (those its parameters allow to be 0, `MAY_BE_ZERO`: a
    damper, an anti-roll bar).
    """
    out: dict[str, Any] = {}
    for m in MODELS.values():
        for key in m.keys:
            kind = NonNeg if key.startswith(getattr(m.params, "MAY_BE_ZERO", ())) else Pos
            out.setdefault(key, (kind | None, Field(None, description=unit_of(key))))
    return out


class _VehicleKeys(_Section):
    """`[vehicle]`: the model (`quarter`, `half`, `full`), a preset, and any parameter overridden (SI units)."""

    model: VehicleKind = Field(DEFAULT_MODEL, description="the vehicle model: quarter, half or full car")
    preset: Preset = Field("special-vehicle", description="the parameter set the keys below start from")

    def overrides(self) -> dict[str, float]:
        """The parameters given."""
        return {k: v for k, v in self.model_dump(exclude={"model", "preset"}).items() if v is not None}

    def params(self) -> Any:
        """The preset with the given keys overriding it (the model's parameter dataclass)."""
        return MODELS[self.model].params_for(self.preset, self.overrides())

    def build(self) -> Vehicle:
        """The vehicle model (ScenarioError naming the key of an invalid parameter)."""
        try:
            return MODELS[self.model].build(self.params())
        except ValueError as exc:  # a preset override made a parameter invalid
            key = str(exc).split(" ", 1)[0]
            raise ScenarioError(f"vehicle.{key}", getattr(self, key, None), str(exc).split(": ", 1)[-1]) from None


#: `[vehicle]` (every model's keys; which belong to the chosen model is checked in `check_scenario`).
VehicleSection = create_model("VehicleSection", __base__=_VehicleKeys, __module__=__name__, **_vehicle_keys())


class RoadSection(_Section):
    """`[road]`: ISO 8608 class (geometric mean) or explicit `gq_n0`."""

    iso_class: IsoClassOrAuto | None = Field(
        None, description="ISO 8608 class (its geometric-mean level), or \"auto\": fitted to a log"
    )
    gq_n0: Pos | Literal["auto"] | None = Field(None, description="m^3, or \"auto\": fitted to a log (ridelab estimate)")
    speed_kmh: Pos = Field(30.0, description="km/h")
    n0: Pos = Field(0.1, description="cycles/m")
    cutoff: Pos = Field(0.01, description="cycles/m")
    seed: Annotated[int, Field(ge=0)] = Field(
        1, description="the seed of every random stream of a run (road, noise, checks, faults)"
    )
    generator: Literal["ou", "harmonic", "fft"] = Field(
        "ou", description="the random road: exact OU samples, harmonic superposition or shaped FFT"
    )
    waviness: Annotated[float, Field(gt=1.0, le=4.0, description="-, the PSD's exponent w (harmonic, fft)")] = 2.0
    kind: Literal["iso", "bump", "pothole", "ramp", "step", "sweep", "csv", "crg"] = Field(
        "iso", description="the random ISO road, an event, or a measured track (csv, OpenCRG)"
    )
    position: NonNeg | None = Field(None, description="m (default 10)")
    height: Pos | None = Field(None, description="m")
    length: Pos | None = Field(None, description="m")
    n_start: Pos | None = Field(None, description="cycles/m")
    n_end: Pos | None = Field(None, description="cycles/m")
    file: str | None = Field(None, description="a measured track's file (kind csv or crg), relative to the scenario file")
    lateral: float | None = Field(None, description="m, positive left (crg)")
    side: Literal["both", "left", "right"] = Field("both", description="the wheel track(s) an event is on (full car)")
    coherence: Literal["isotropic", "identical", "independent"] | None = Field(
        None, description="the full car's two tracks: the isotropic surface's coherence (default), identical or independent"
    )
    speed_profile: list[Annotated[list[NonNeg], Field(min_length=2, max_length=2)]] | None = Field(
        None, description="[[s, km/h], ...]: the truth's speed over time, straight lines between the points (the "
        "controllers and filters are designed at speed_kmh)",
    )

    @property
    def varying_speed(self) -> bool:
        """Whether the truth drives at another speed than `speed_kmh` somewhere (`speed_profile`; a profile at
        `speed_kmh` throughout is the constant-speed run)."""
        return self.speed_profile is not None and any(v != self.speed_kmh for _, v in self.speed_profile)

    def coherence_for(self, two_tracks: bool) -> str | None:
        """The coherence model of the wheel tracks: as set, else `"isotropic"` for a vehicle with two tracks."""
        if not two_tracks:
            return None
        return self.coherence or "isotropic"

    @property
    def random(self) -> bool:
        """Whether the road is the random ISO road, not an event or a measured track."""
        return self.kind == "iso"

    @property
    def exact(self) -> bool:
        """Whether the exact statistics apply: the random ISO road with the OU road's PSD (waviness 2)."""
        return not self.not_exact_reason()

    def not_exact_reason(self) -> str:
        """Why the exact statistics do not apply ("" when they do)."""
        if not self.random:
            return f"road.kind = {self.kind!r} is not a random road"
        if self.waviness != 2.0:
            return f"road.waviness = {self.waviness:g}: the exact statistics are the OU road's (waviness 2)"
        if self.varying_speed:
            return "road.speed_profile: the exact statistics are those of a constant speed"
        return ""

    @property
    def auto(self) -> bool:
        """Whether the road level is to be fitted to a log (`gq_n0 = "auto"` or `iso_class = "auto"`,
        docs/how-to/recorded-data.md).
        """
        return self.gq_n0 == "auto" or self.iso_class == "auto"

    def resolved_gq_n0(self) -> float:
        """`Gq(n0)` [m^3]: explicit, else the class's geometric mean (default class E; also the start of the fit
        of `"auto"`).
        """
        if isinstance(self.gq_n0, float):
            return self.gq_n0
        return iso_gq_n0(self.iso_class if self.iso_class not in (None, "auto") else "E")

    def spec(self) -> RoadSpec:
        """The road's statistics."""
        return RoadSpec(gq_n0=self.resolved_gq_n0(), n0=self.n0, cutoff=self.cutoff, waviness=self.waviness)

    @property
    def speed(self) -> float:
        """Speed [m/s]."""
        return self.speed_kmh / 3.6


def _weight_unit(output: str) -> str:
    u = signal_unit(output)
    return f"({u})^-2" if "/" in u else f"{u}^-2"


class _LqrKeys(_Section):
    """`[lqr]`: the weight of each performance output of the vehicle and the force weight `r`.

    The half car's are the paper's eq. 14 q1..q5; a weight left unset is the model's default.
    """

    force: Pos = Field(7.7323e-4, description="N^-2")

    def weights(self) -> dict[str, float]:
        """Performance-output weights by output name (those set: the scenario fills in its model's defaults)."""
        return {k: v for k, v in self.model_dump(exclude={"force"}).items() if v is not None}


#: `[lqr]` (every model's performance outputs; which belong to the chosen model is checked in check_scenario).
_WEIGHT_KEYS: dict[str, Any] = {
    k: (NonNeg | None, Field(None, description=_weight_unit(k))) for m in MODELS.values() for k in m.weights
}
LqrSection = create_model("LqrSection", __base__=_LqrKeys, __module__=__name__, **_WEIGHT_KEYS)


class KalmanSection(_Section):
    """`[kalman]`: the sensors, their noise, and the gain kind."""

    sensors: list[Sensor] = Field(default_factory=lambda: list(MODELS[DEFAULT_MODEL].sensors), min_length=1,
                                  description="the sensors the filter measures (default: the vehicle model's)")  # fmt: skip
    noise_std: list[Pos] | None = Field(None, description="each sensor's noise std, in its unit (default per sensor)")
    gain: Literal["steady-state", "time-varying"] = Field(
        "steady-state", description="the DARE's steady gain, or the time-varying filter from the stationary prior"
    )
    road_model: Literal["continuous", "held"] = Field(
        "continuous", description="the road noise by Van Loan (a moving road), or held over a step"
    )
    gating: bool = Field(True, description="leave a sensor's sample out when its innovation is outside the gate")
    gate_probability: Annotated[float, Field(gt=0.5, lt=1)] = Field(
        0.9999, description="the gate: the chi-square probability of a healthy innovation inside it"
    )
    partial_updates: bool = Field(True, description="update with the rows present when some are missing (else skip)")

    def gate(self) -> float:
        """The innovation gate on `nu_j^2 / S_jj`: the chi-square(1) quantile of `gate_probability` (inf: no
        gating). `chi2.ppf(p, 1) = chdtri(1, 1 - p)` (scipy.stats takes ~0.6 s to import).
        """
        from scipy.special import chdtri

        return float(chdtri(1, 1.0 - self.gate_probability)) if self.gating else float("inf")

    def resolved_noise_std(self) -> list[float]:
        """Noise std per sensor: given, else the default of each (docs/explanation/method.md#kalman-filter)."""
        if self.noise_std is not None:
            return list(self.noise_std)
        return [DEFAULT_NOISE_STD[s] for s in self.sensors]


class SimulationSection(_Section):
    """`[simulation]`: step, length, start-up discard and controllers."""

    dt: Pos = Field(0.001, description="s")
    duration: Pos = Field(60.0, description="s")
    discard: NonNeg = Field(5.0, description="s")
    controllers: list[str] = Field(default_factory=lambda: list(_DEFAULT_CONTROLLERS), min_length=1,
                                   description="the controllers compared: built-in or [controller.<name>] tables")  # fmt: skip


#: Controller kinds of `[controller.<name>]` tables (docs/reference/scenario.md).
ControllerKind = Literal["lqr", "lqg", "dlqr", "dlqg", "preview_lqg", "mpc", "skyhook", "groundhook", "hybrid"]
#: Kinds that run a Kalman filter (and so take `[kalman]` keys and loop transfer recovery); `mpc` does unless
#: `feedback = "state"`.
ESTIMATING_KINDS = ("lqg", "dlqg", "preview_lqg")
#: Kinds designed by the LQ cost (they take `[lqr]` keys).
LQ_KINDS = ("lqr", "lqg", "dlqr", "dlqg", "preview_lqg", "mpc")
#: The keys of kind `mpc` alone (`ridelab.mpc`).
MPC_KEYS = ("horizon", "horizon_s", "feedback", "force_limit", "travel_limit", "tyre_load", "soft_penalty", "preview",
            "preview_distance", "preview_noise_std", "moves", "force_rate_limit")  # fmt: skip
#: `soft_penalty` when not given: a violation of a soft limit by the limit itself costs this many steps of a force
#: equal to the corner's static load (`ridelab.mpc.problem.soft_weights`).
DEFAULT_SOFT_PENALTY = 100.0
#: `preview_noise_std` when not given: a look-ahead height sensor's noise [m].
DEFAULT_PREVIEW_NOISE_STD = 1.0e-3
#: `horizon` when neither it nor `horizon_s` is given [steps].
DEFAULT_HORIZON = 20
#: `moves` when not given: the free moves of a horizon (`ridelab.mpc.blocking`; a shorter horizon has every step free).
DEFAULT_MOVES = 20
#: Damping laws (`ridelab.control.damping`) and the keys each needs.
DAMPING_KEYS: dict[str, tuple[str, ...]] = {
    "skyhook": ("c_sky",), "groundhook": ("c_ground",), "hybrid": ("c_sky", "c_ground", "blend"),
}  # fmt: skip
_LQR_KEYS = tuple(LqrSection.model_fields)
_KALMAN_KEYS = tuple(KalmanSection.model_fields)
_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")


class _ControllerKeys(_Section):
    """The keys of a `[controller.<name>]` table of its own (the `[lqr]`/`[kalman]` overrides are added below).

    `ltr`: loop transfer recovery at the plant input, the fictitious force
    noise level `q` [N s^0.5] or `"auto"` (the smallest level on
    `ridelab.control.recovery.LTR_GRID` whose multiloop disk margin reaches
    `disk_margin`). `actuator_model`: design on the model with the
    `[plant]` actuator in it. `c_sky`, `c_ground` [N s/m], `blend`:
    the damping laws' keys (`ridelab.control.damping`).
    """

    kind: ControllerKind = Field(description="the controller kind (the keys below belong to some kinds only)")
    c_sky: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = Field(None, description="N s/m")
    c_ground: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = Field(None, description="N s/m")
    blend: Annotated[float, Field(ge=0, le=1)] | None = Field(None, description="share of skyhook, 0..1")
    semi_active: bool | None = Field(None, description="a damping law as a semi-active damper (needs damper_range)")
    damper_range: (
        Annotated[list[Annotated[float, Field(ge=0, allow_inf_nan=False)]], Field(min_length=2, max_length=2)] | None
    ) = Field(None, description="N s/m, [c_min, c_max]")
    ltr: float | Literal["auto"] | None = Field(
        None, description="N s^0.5, or 'auto' (absent: 'auto' for an mpc with preview on the estimate, else none; 0: none)"
    )
    disk_margin: Annotated[float, Field(gt=0, lt=2)] | None = Field(None, description="target alpha of ltr = 'auto'")
    actuator_model: bool | None = Field(
        None, description="design with the [plant] actuator lag in the model (absent: true for mpc on a plant with one)"
    )
    preview_order: Annotated[int, Field(ge=0, le=60)] | None = Field(
        None, description="Pade order of each wheelbase delay (preview_lqg; default: following it up to 12 Hz; 0: plain LQG)"
    )
    horizon: Annotated[int, Field(ge=1, le=500)] | None = Field(None, description="mpc: prediction horizon [steps]")
    horizon_s: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc: prediction horizon [s] (rounded to steps; instead of horizon)"
    )
    feedback: Literal["estimate", "state"] | None = Field(
        None, description="mpc: on the filter's estimate (default) or on the true state"
    )
    force_limit: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc: |u| <= force_limit on every move [N] (hard; default [plant] force_limit)"
    )
    travel_limit: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc: predicted suspension travel within +-travel_limit [m] (soft; default 0.95 [plant] travel_limit)"
    )
    tyre_load: bool | None = Field(None, description="mpc: predicted tyre load >= 0 (soft; default false)")
    soft_penalty: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc: weight of a soft violation (ridelab.mpc.problem.soft_weights; default 100)"
    )
    preview: Literal["none", "wheelbase", "lookahead"] | None = Field(
        None, description="mpc: the road ahead (none; the front road for the rear wheels; a look-ahead sensor)"
    )
    preview_distance: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc, preview = lookahead: its sensor's distance ahead of the front wheels [m]"
    )
    preview_noise_std: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc, preview = lookahead: its sensor's noise std [m] (default 1e-3)"
    )
    moves: Annotated[int, Field(ge=1, le=500)] | None = Field(
        None, description="mpc: free moves over the horizon, the forces linear between them (default: min(horizon, 20))"
    )
    force_rate_limit: Annotated[float, Field(gt=0, allow_inf_nan=False)] | None = Field(
        None, description="mpc: |du/dt| <= force_rate_limit at every step [N/s] (hard; default none)"
    )

    @field_validator("ltr", mode="before")
    @classmethod
    def _ltr(cls, v: Any) -> Any:
        if v is None or v == "auto":
            return v
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError('must be a recovery level >= 0 (N s^0.5) or "auto"')
        if not np.isfinite(v) or v < 0:
            raise ValueError("must be greater than or equal to 0 and finite")
        return float(v)

    def given(self) -> dict[str, Any]:
        """The keys set in the table."""
        return {k: v for k, v in self.model_dump().items() if v is not None}

    @property
    def estimates(self) -> bool:
        """Whether this kind runs a Kalman filter."""
        return self.kind in ESTIMATING_KINDS or (self.kind == "mpc" and self.feedback != "state")

    @property
    def recovery(self) -> float | Literal["auto"] | None:
        """The loop transfer recovery the design uses: the table's `ltr`; absent, `"auto"` for an MPC on the estimate
        with a preview (wheelbase or look-ahead: robust by default, measured fragile without it — its multiloop disk
        margin 0.079 and unstable at springs x0.8 on the paper scenario), else none. `ltr = 0` asks for none."""
        if self.ltr is None and self.kind == "mpc" and self.estimates and self.preview in ("wheelbase", "lookahead"):
            return "auto"
        return self.ltr

    @property
    def lookahead(self) -> bool:
        """Whether the design has a look-ahead road sensor (`mpc` with `preview = "lookahead"`)."""
        return self.kind == "mpc" and self.preview == "lookahead"

    @property
    def wheelbase_preview(self) -> bool:
        """Whether the design model previews the rear road from the front's (`preview_lqg`, `mpc` with
        `preview = "wheelbase"`).
        """
        return self.kind == "preview_lqg" or (self.kind == "mpc" and self.preview == "wheelbase")


def _overrides(*sections: type[BaseModel]) -> dict[str, Any]:
    """Every key of the given sections as an optional override: same type, constraints and unit, default None."""
    out: dict[str, Any] = {}
    for sec in sections:
        for name, f in sec.model_fields.items():
            ann: Any = Annotated[(f.annotation, *f.metadata)] if f.metadata else f.annotation
            out[name] = (ann | None, Field(None, description=f.description))
    return out


#: `[controller.<name>]`: a named controller (docs/reference/scenario.md), any `[lqr]`/`[kalman]` key overridden for it
#: alone.
ControllerSection = create_model(
    "ControllerSection", __base__=_ControllerKeys, __module__=__name__, **_overrides(LqrSection, KalmanSection)
)


class PlantSection(_Section):
    """`[plant]`: the truth plant — linear or with actuator and travel limits and tyre lift-off.

    See docs/explanation/vehicles.md.
    """

    model: Literal["linear", "nonlinear"] = Field(
        "linear", description="the linear truth, or with force limit and lag, bump stops and tyre lift-off"
    )
    force_limit: Pos | None = Field(None, description="N")
    actuator_bandwidth_hz: Pos | None = Field(None, description="Hz")
    travel_limit: Pos | None = Field(None, description="m")
    bump_stop_stiffness: Pos | None = Field(None, description="N/m")
    tyre_lift_off: bool | None = Field(None, description="tyre force never pulls (default: with the nonlinear plant)")
    substeps: Annotated[int, Field(ge=1, le=64)] = Field(
        4, description="the nonlinear plant's integration steps per control step"
    )
    road_input: Literal["continuous", "held"] = Field(
        "continuous", description="the road moves within a step (default), or is held"
    )

    @property
    def lift_off(self) -> bool:
        """Tyre lift-off on (default for the nonlinear plant)."""
        return self.model == "nonlinear" if self.tyre_lift_off is None else self.tyre_lift_off


class FaultSection(_Section):
    """`[faults.<sensor>]`: faults of one sensor."""

    dropouts: list[Annotated[list[NonNeg], Field(min_length=2, max_length=2)]] = Field(default_factory=list, description="s")
    nan_rate: Annotated[float, Field(ge=0, lt=1)] = Field(0.0, description="share of the samples that are NaN")
    spike_rate: Annotated[float, Field(ge=0, lt=1)] = Field(0.0, description="share of the samples carrying a spike")
    spike_size: Pos = Field(20.0, description="noise std")
    stuck_from: NonNeg | None = Field(None, description="s")
    bias_rate: float = Field(0.0, description="sensor units per s")


class ValidationSection(_Section):
    """`[validation]`: size of the Monte Carlo batch of the estimator check."""

    runs: Annotated[int, Field(ge=2, le=1000)] = Field(20, description="Monte Carlo runs of each filter's check")
    duration: Pos = Field(10.0, description="s")
    enabled: bool = Field(True, description="run the estimators' checks")


def _default_tables() -> dict[str, ControllerSection]:
    return {k: ControllerSection.model_validate(v) for k, v in DEFAULT_CONTROLLER_TABLES.items()}


class LogSection(_Section):
    """`[log]` (docs/how-to/recorded-data.md): a recorded log and how its columns map to ridelab's sensors."""

    file: str | list[str] | None = Field(None, description="CSV or Parquet, relative to the scenario file")
    time: str = Field("time_s", description="the log's time column [s]")
    columns: dict[str, str] = Field(default_factory=dict, description="ridelab sensor name to the log's column")
    scale: dict[str, float] = Field(default_factory=dict, description="a column's SI value per logged unit")
    speed_kmh: Pos | None = Field(None, description="km/h")
    speed: str | None = Field(None, description="the log's speed column [km/h] (instead of speed_kmh)")
    offset_std: dict[str, Pos] = Field(default_factory=dict, description="prior std of a sensor's constant offset, in its unit")


class Scenario(_Section):
    """A whole scenario file."""

    name: str = "paper-e30"
    vehicle: VehicleSection = Field(default_factory=VehicleSection)
    road: RoadSection = Field(default_factory=RoadSection)
    lqr: LqrSection = Field(default_factory=LqrSection)
    kalman: KalmanSection = Field(default_factory=KalmanSection)
    simulation: SimulationSection = Field(default_factory=SimulationSection)
    validation: ValidationSection = Field(default_factory=ValidationSection)
    plant: PlantSection = Field(default_factory=PlantSection)
    faults: dict[Sensor, FaultSection] = Field(default_factory=dict)
    controller: dict[str, ControllerSection] = Field(default_factory=lambda: dict(_default_tables()))
    log: LogSection = Field(default_factory=LogSection)

    @model_validator(mode="before")
    @classmethod
    def _merge_default_tables(cls, data: Any) -> Any:
        """A scenario's `[controller.<name>]` tables add to the built-in `lqg_robust` (or replace it by name);
        the defaults that depend on the vehicle model (its LQR weights and sensors) are filled in.
        """
        if not isinstance(data, dict):
            return data
        if isinstance(data.get("controller"), dict):
            data = {**data, "controller": {**DEFAULT_CONTROLLER_TABLES, **data["controller"]}}
        veh = data.get("vehicle", {})
        m = MODELS.get(veh.get("model", DEFAULT_MODEL) if isinstance(veh, dict) else DEFAULT_MODEL)
        if m is not None:
            lq, kal = data.get("lqr", {}), data.get("kalman", {})
            if isinstance(lq, dict):
                data = {**data, "lqr": {**m.weights, **lq}}
            if isinstance(kal, dict) and "sensors" not in kal:
                data = {**data, "kalman": {**kal, "sensors": list(m.sensors)}}
        return data

    def car(self) -> Vehicle:
        """The vehicle model of `[vehicle]`."""
        return self.vehicle.build()

    def lqr_for(self, name: str) -> LqrSection:
        """The `[lqr]` settings of a controller: the scenario's, with its table's overrides."""
        t = self.controller.get(name)
        over = {} if t is None else {k: v for k, v in t.given().items() if k in _LQR_KEYS}
        return self.lqr.model_copy(update=over)

    def kalman_for(self, name: str) -> KalmanSection:
        """The `[kalman]` settings of a controller: the scenario's, with its table's overrides."""
        t = self.controller.get(name)
        over = {} if t is None else {k: v for k, v in t.given().items() if k in _KALMAN_KEYS}
        if "sensors" in over and "noise_std" not in over:
            over["noise_std"] = None  # new sensors: their defaults, not the scenario's list
        return self.kalman.model_copy(update=over)

    def kind_of(self, name: str) -> str:
        """A controller's kind: built-ins are their own kind."""
        t = self.controller.get(name)
        return name if t is None else t.kind

    def estimating(self) -> list[str]:
        """The listed controllers that run a Kalman filter, in order."""
        return [c for c in self.simulation.controllers if self.kind_of(c) in ESTIMATING_KINDS
                or (c in self.controller and self.controller[c].estimates)]  # fmt: skip

    def warnings(self) -> list[str]:
        """Non-fatal remarks (a `[controller.<name>]` table that no run lists)."""
        listed = set(self.simulation.controllers)
        defaults = _default_tables()
        return [
            f"controller.{name}: defined but not listed in simulation.controllers {self.simulation.controllers}: ignored"
            for name, t in self.controller.items()
            if name not in listed and not (name in defaults and t == defaults[name])
        ]

    def resolved(self) -> dict[str, Any]:
        """Every section and key with every default filled in (for metrics.json)."""
        d = self.model_dump()
        d["vehicle"] = {"model": self.vehicle.model, "preset": self.vehicle.preset, **self.vehicle.params().as_dict()}
        d["lqr"] = {**self.lqr.weights(), "force": self.lqr.force}
        d["road"]["gq_n0"] = self.road.resolved_gq_n0()
        if self.road.gq_n0 is None and self.road.iso_class is None:
            d["road"]["iso_class"] = "E"
        d["kalman"]["noise_std"] = self.kalman.resolved_noise_std()
        d["plant"]["tyre_lift_off"] = self.plant.lift_off
        d["controller"] = {name: t.given() for name, t in self.controller.items()}
        if self.log == LogSection():
            del d["log"]  # (a scenario without a log: metrics.json's scenario as before)
        return d


def _document_keys() -> None:
    """Every section's docstring gets its keys as numpydoc `Parameters` (from the schema, as the reference page)."""
    from ridelab.scenario.keys import field_parameters

    for cls in (VehicleSection, RoadSection, LqrSection, KalmanSection, SimulationSection, ControllerSection,
                PlantSection, FaultSection, ValidationSection, LogSection, Scenario):  # fmt: skip
        summary = (inspect.getdoc(cls) or "").strip()
        cls.__doc__ = f"{summary}\n\n{field_parameters(cls)}\n"


_document_keys()
