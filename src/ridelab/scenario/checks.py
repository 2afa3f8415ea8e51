"""The scenario's checks across keys (docs/reference/scenario.md): what the schema's types and ranges cannot say —
the vehicle's keys and sensors, each controller's table, the MPC's keys, the run's size. Each failure is a
`ridelab.errors.ScenarioError` naming the key, the value and what is allowed.
"""

from __future__ import annotations

import math
from typing import Any

from ridelab.errors import ScenarioError
from ridelab.models.registry import MODELS
from ridelab.roads.events import EVENT_KEYS
from ridelab.roads.spec import iso_gq_n0
from ridelab.scenario.schema import (
    _KALMAN_KEYS,
    _LQR_KEYS,
    _NAME_CHARS,
    CONTROLLERS,
    DAMPING_KEYS,
    DEFAULT_HORIZON,
    MPC_KEYS,
    ControllerSection,
    Scenario,
)

__all__ = [
    "check_scenario",
]


#: Most steps one run may take (memory: ~1 kB per step over all controllers).
MAX_STEPS = 2_000_000
#: Most run-steps of the estimator's Monte Carlo batch (memory: ~0.3 kB each).
MAX_VALIDATION_STEPS = 5_000_000


def check_scenario(sc: Scenario) -> None:
    """Check what the schema cannot express: the rules across keys.

    Parameters
    ----------
    sc : Scenario
        A scenario the schema accepted.

    Raises
    ------
    ScenarioError
        Naming the key, its value and what is allowed.
    """
    _check_vehicle(sc)
    for key, x in sc.log.scale.items():
        if not math.isfinite(x) or x == 0.0:
            raise ScenarioError(f"log.scale.{key}", x, "a finite non-zero number (SI value = logged value * scale)")
    if sc.log.speed is not None and sc.log.speed_kmh is not None:
        raise ScenarioError("log.speed", sc.log.speed, "give either speed (a column) or speed_kmh (a number), not both")
    r = sc.road
    if r.auto and r.iso_class is not None and r.gq_n0 is not None and r.iso_class != r.gq_n0:
        raise ScenarioError("road.gq_n0" if r.gq_n0 != "auto" else "road.iso_class",
                            r.gq_n0 if r.gq_n0 != "auto" else r.iso_class,
                            'give either a road level or "auto" (fitted to a log by ridelab estimate), not both')  # fmt: skip
    if (isinstance(r.gq_n0, float) and isinstance(r.iso_class, str) and r.iso_class != "auto"
            and abs(r.gq_n0 - iso_gq_n0(r.iso_class)) > 1e-9 * r.gq_n0):  # fmt: skip
        raise ScenarioError(
            "road.gq_n0",
            r.gq_n0,
            f"give either iso_class or gq_n0, not both (class {r.iso_class} is {iso_gq_n0(r.iso_class):g} m^3)",
        )
    shape_keys = ("position", "height", "length", "n_start", "n_end", "file", "lateral")
    needs = {"iso": (), "csv": ("file",), "crg": ("file",), **EVENT_KEYS}[r.kind]
    for key in needs:
        if getattr(r, key) is None:
            raise ScenarioError(f"road.{key}", None, f"road kind {r.kind!r} needs {', '.join(needs)}")
    for key in shape_keys:
        optional = (key == "position" and r.kind in EVENT_KEYS) or (key == "lateral" and r.kind == "crg")
        if getattr(r, key) is not None and key not in needs and not optional:
            raise ScenarioError(f"road.{key}", getattr(r, key), f"does not belong to road kind {r.kind!r}")
    two_tracks = "right" in sc.car().sides
    if r.coherence is not None and not two_tracks:
        allowed = 'belongs to a vehicle with two wheel tracks ([vehicle] model = "full")'
        raise ScenarioError("road.coherence", r.coherence, allowed)
    if r.random and r.coherence_for(two_tracks) == "isotropic" and r.generator != "ou":
        raise ScenarioError(
            "road.generator", r.generator,
            'draws a track on its own: two coherent wheel tracks (road.coherence = "isotropic", the full car\'s default) '
            'are drawn by "ou" (or set coherence = "identical" or "independent")',
        )  # fmt: skip
    if r.side != "both" and r.kind not in EVENT_KEYS:
        raise ScenarioError("road.side", r.side, f"belongs to the road events ({', '.join(EVENT_KEYS)}): one wheel track")
    if r.waviness != 2.0 and (not r.random or r.generator == "ou"):
        allowed = ('belongs to the random road (kind = "iso")' if not r.random else
                   'the OU road (generator = "ou") has waviness 2: use generator = "harmonic" or "fft" for another')  # fmt: skip
        raise ScenarioError("road.waviness", r.waviness, allowed)
    if r.speed_profile is not None:
        _check_speed_profile(sc)
    if not r.random and r.generator != "ou":
        raise ScenarioError("road.generator", r.generator, 'belongs to the random road (kind = "iso")')
    if r.generator != "ou" and sc.plant.road_input != "held":
        raise ScenarioError(
            "road.generator", r.generator,
            'needs [plant] road_input = "held" (the continuous road moves within a step by the OU road\'s exact law)',
        )  # fmt: skip
    k = sc.kalman
    if len(set(k.sensors)) != len(k.sensors):
        raise ScenarioError("kalman.sensors", k.sensors, "each sensor at most once")
    if k.noise_std is not None and len(k.noise_std) != len(k.sensors):
        raise ScenarioError(
            "kalman.noise_std",
            k.noise_std,
            f"one std per sensor: {len(k.noise_std)} values for {len(k.sensors)} sensors {k.sensors}",
        )
    pl = sc.plant
    if pl.model == "linear":
        for key in ("force_limit", "travel_limit", "bump_stop_stiffness"):
            if getattr(pl, key) is not None:
                raise ScenarioError(f"plant.{key}", getattr(pl, key), 'needs plant.model = "nonlinear"')
        if pl.tyre_lift_off:
            raise ScenarioError("plant.tyre_lift_off", True, 'needs plant.model = "nonlinear"')
    if pl.bump_stop_stiffness is not None and pl.travel_limit is None:
        raise ScenarioError("plant.bump_stop_stiffness", pl.bump_stop_stiffness, "needs plant.travel_limit")
    measured = set(k.sensors).union(*(t.given().get("sensors", []) for t in sc.controller.values()))
    for fname, f in sc.faults.items():
        if fname not in measured:
            raise ScenarioError(
                "faults",
                fname,
                f"each faulty sensor must be measured by a filter (kalman.sensors or a controller's): {sorted(measured)}",
            )
        for j, (a, b) in enumerate(f.dropouts):
            if not a < b:
                raise ScenarioError(
                    f"faults.{fname}.dropouts[{j}]", [a, b], "each window must be [start, end] with start < end (s)"
                )
    s = sc.simulation
    if len(set(s.controllers)) != len(s.controllers):
        raise ScenarioError("simulation.controllers", s.controllers, "each controller at most once")
    for i, c in enumerate(s.controllers):
        if c not in CONTROLLERS and c not in sc.controller:
            raise ScenarioError(
                f"simulation.controllers[{i}]", c,
                f"a built-in controller ({', '.join(map(repr, CONTROLLERS))}) or one defined in a [controller.{c}] table",
            )  # fmt: skip
    for cname, t in sc.controller.items():
        _check_controller(sc, cname, t)
    if s.discard >= s.duration:
        raise ScenarioError("simulation.discard", s.discard, f"must be < simulation.duration = {s.duration} s")
    if s.dt > (s.duration - s.discard) / 10:
        raise ScenarioError(
            "simulation.dt", s.dt, f"must leave at least 10 steps after discard (<= {(s.duration - s.discard) / 10:g} s)"
        )
    n = round(s.duration / s.dt)
    if n > MAX_STEPS:
        raise ScenarioError(
            "simulation.duration", s.duration, f"at most {MAX_STEPS} steps of dt = {s.dt} s ({MAX_STEPS * s.dt:g} s)"
        )
    v = sc.validation
    if v.enabled and v.runs * round((v.duration + s.discard) / s.dt) > MAX_VALIDATION_STEPS:
        raise ScenarioError(
            "validation.runs",
            v.runs,
            f"runs x (duration + discard)/dt must stay <= {MAX_VALIDATION_STEPS} steps: fewer runs or a shorter duration",
        )


def _check_speed_profile(sc: Scenario) -> None:
    """`[road] speed_profile`: times from 0, increasing; a speed somewhere; the random road's continuous truth; no
    controller whose design assumes the speed (a preview by the wheelbase delay or a look-ahead distance)."""
    r = sc.road
    pts = r.speed_profile or []
    if not pts or pts[0][0] != 0.0:
        raise ScenarioError("road.speed_profile", pts, "[[0, km/h], [s, km/h], ...]: points from time 0")
    for j in range(1, len(pts)):
        if not pts[j][0] > pts[j - 1][0]:
            raise ScenarioError(f"road.speed_profile[{j}]", list(pts[j]), f"a time after the point before's {pts[j - 1][0]:g} s")
    if max(v for _, v in pts) <= 0.0:
        raise ScenarioError("road.speed_profile", pts, "a speed above 0 somewhere")
    if not r.varying_speed:
        return
    if not r.random or r.generator != "ou" or sc.plant.road_input != "continuous":
        raise ScenarioError("road.speed_profile", pts, 'a varying speed drives the random road on the continuous truth '
                            '(kind = "iso", generator = "ou", [plant] road_input = "continuous")')  # fmt: skip
    for cname in sc.simulation.controllers:
        t = sc.controller.get(cname)
        if t is not None and (t.wheelbase_preview or t.lookahead):
            raise ScenarioError(f"controller.{cname}.kind", t.kind, "a controller without preview with a varying speed "
                                "(its preview is designed for speed_kmh's wheelbase delay and look-ahead time)")  # fmt: skip


def _check_vehicle(sc: Scenario) -> None:
    """Every `[vehicle]`, `[lqr]` and sensor key belongs to the chosen vehicle model."""
    m = MODELS[sc.vehicle.model]
    if sc.vehicle.preset not in m.presets:
        raise ScenarioError("vehicle.preset", sc.vehicle.preset, f"a preset of the {m.name} model: {', '.join(m.presets)}")
    for key in sc.vehicle.overrides():
        if key not in m.keys:
            raise ScenarioError(f"vehicle.{key}", getattr(sc.vehicle, key),
                                f"not a parameter of the {m.name} model: allowed keys: {', '.join(m.keys)}")  # fmt: skip
    tables = [("lqr", sc.lqr.weights())] + [(f"controller.{n}", t.given()) for n, t in sc.controller.items()]
    for where, given in tables:
        for key in given:
            if key in _LQR_KEYS and key != "force" and key not in m.weights:
                allowed = f"not a performance output of the {m.name} model: {', '.join(m.weights)}"
                raise ScenarioError(f"{where}.{key}", given[key], allowed)
    sensor_lists = [("kalman.sensors", sc.kalman.sensors)]
    sensor_lists += [
        (f"controller.{n}.sensors", t.given()["sensors"]) for n, t in sc.controller.items() if "sensors" in t.given()
    ]
    for where, sensors in sensor_lists:
        for s in sensors:
            if s not in m.noise_std:
                raise ScenarioError(where, s, f"a sensor of the {m.name} model: {', '.join(m.noise_std)}")


def _check_controller(sc: Scenario, name: str, t: ControllerSection) -> None:
    key = f"controller.{name}"
    if name in CONTROLLERS:
        raise ScenarioError(key, name, f"built-in controller ({', '.join(CONTROLLERS)}): needs no table, choose another name")
    if not name or not set(name) <= _NAME_CHARS:
        raise ScenarioError(key, name, "controller names use letters, digits, '_' and '-' only")
    given = t.given()
    if t.kind in DAMPING_KEYS:
        needs = DAMPING_KEYS[t.kind]
        if t.semi_active and t.damper_range is None:
            raise ScenarioError(f"{key}.damper_range", None, "semi_active = true needs damper_range = [c_min, c_max] (N s/m)")
        if t.damper_range is not None and not t.semi_active:
            raise ScenarioError(f"{key}.damper_range", t.damper_range, "belongs to semi_active = true")
        if t.damper_range is not None and t.damper_range[0] > t.damper_range[1]:
            raise ScenarioError(f"{key}.damper_range", t.damper_range, "[c_min, c_max] with c_min <= c_max")
        for k in needs:
            if given.get(k) is None:
                raise ScenarioError(f"{key}.{k}", None, f"kind {t.kind!r} needs {', '.join(needs)}")
        for k in ("ltr", "disk_margin", "actuator_model", "preview_order", *_LQR_KEYS, *_KALMAN_KEYS,
                  *DAMPING_KEYS["hybrid"], *MPC_KEYS):  # fmt: skip
            if k not in needs and given.get(k) is not None:
                allowed = f"does not belong to kind {t.kind!r}: it takes {', '.join(needs)}"
                raise ScenarioError(f"{key}.{k}", getattr(t, k), allowed)
        return
    for k in (*DAMPING_KEYS["hybrid"], "semi_active", "damper_range"):
        if given.get(k) is not None:
            raise ScenarioError(f"{key}.{k}", getattr(t, k), "belongs to kinds skyhook, groundhook and hybrid")
    if t.kind == "mpc":
        _check_mpc(sc, key, t)
    else:
        for k in MPC_KEYS:
            if given.get(k) is not None:
                raise ScenarioError(f"{key}.{k}", getattr(t, k), "belongs to kind mpc")
    if not t.wheelbase_preview and t.preview_order is not None:
        allowed = 'belongs to kind preview_lqg or mpc with preview = "wheelbase"'
        raise ScenarioError(f"{key}.preview_order", t.preview_order, allowed)
    if not t.estimates:
        for k in ("ltr", "disk_margin", *_KALMAN_KEYS):
            if t.given().get(k) is not None:
                raise ScenarioError(
                    f"{key}.{k}", getattr(t, k), f"does not belong to kind {t.kind!r} (no filter): allowed with kind lqg or dlqg"
                    + (' or mpc on the estimate (feedback = "estimate")' if t.kind == "mpc" else "")
                )
    if t.actuator_model and sc.plant.actuator_bandwidth_hz is None:
        raise ScenarioError(f"{key}.actuator_model", True, "needs an actuator to model: set [plant] actuator_bandwidth_hz")
    if t.disk_margin is not None and t.recovery != "auto":
        raise ScenarioError(f"{key}.disk_margin", t.disk_margin, 'is the target of ltr = "auto": set ltr = "auto" or drop it')
    kal = sc.kalman_for(name)
    if len(set(kal.sensors)) != len(kal.sensors):
        raise ScenarioError(f"{key}.sensors", kal.sensors, "each sensor at most once")
    if kal.noise_std is not None and len(kal.noise_std) != len(kal.sensors):
        raise ScenarioError(
            f"{key}.noise_std", kal.noise_std, f"one std per sensor: {len(kal.noise_std)} values for {len(kal.sensors)} sensors"
        )


def _check_mpc(sc: Scenario, key: str, t: Any) -> None:
    """The keys of a kind `mpc` table (beyond their types)."""
    if t.horizon is not None and t.horizon_s is not None:
        raise ScenarioError(f"{key}.horizon_s", t.horizon_s, "horizon (steps) or horizon_s (seconds), not both")
    if t.horizon_s is not None and round(t.horizon_s / sc.simulation.dt) < 1:
        raise ScenarioError(f"{key}.horizon_s", t.horizon_s, f"at least one step of simulation.dt = {sc.simulation.dt} s")
    steps = t.horizon if t.horizon is not None else (
        round(t.horizon_s / sc.simulation.dt) if t.horizon_s is not None else DEFAULT_HORIZON)  # fmt: skip
    if t.moves is not None and t.moves > steps:
        raise ScenarioError(f"{key}.moves", t.moves, f"at most the horizon's {steps} steps")
    if t.preview == "lookahead":
        if t.preview_distance is None:
            raise ScenarioError(f"{key}.preview_distance", None, 'preview = "lookahead" needs preview_distance (m ahead of '
                                "the front wheels)")  # fmt: skip
        if sc.vehicle.model == "full":
            raise ScenarioError(f"{key}.preview", "lookahead", "a look-ahead sensor on a vehicle with one wheel track "
                                "(vehicle.model quarter or half)")  # fmt: skip
        if not (sc.road.random and sc.road.exact):
            raise ScenarioError(f"{key}.preview", "lookahead", 'reads the random OU road ahead: [road] kind = "iso" '
                                "with waviness 2 (the exact road)")  # fmt: skip
        step = sc.road.speed * sc.simulation.dt
        if round(t.preview_distance / step) < 1:
            raise ScenarioError(f"{key}.preview_distance", t.preview_distance, f"at least one step ahead ({step:.4g} m)")
    else:
        for k in ("preview_distance", "preview_noise_std"):
            if getattr(t, k) is not None:
                raise ScenarioError(f"{key}.{k}", getattr(t, k), 'belongs to preview = "lookahead"')
    if t.preview in ("wheelbase", "lookahead") and t.feedback == "state":
        raise ScenarioError(f"{key}.feedback", "state", f'the {t.preview} preview needs the estimate (feedback = "estimate")')
