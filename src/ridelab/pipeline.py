"""From a scenario to designed controllers, simulated runs and metrics.

This is the library form of ``ridelab run``: :func:`design` builds and checks
everything (before any output is written), :func:`run` simulates and
:func:`metrics_document` assembles ``metrics.json`` (SPEC 9).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ridelab import __version__
from ridelab.analysis import (
    DiscreteLoop,
    design_model_rms,
    exact_rms,
    frequency_response,
    integrate_psd,
    loop_system,
    sampled_lq_cost_rate,
)
from ridelab.comfort import comfort_class, comfort_from_rms, comfort_from_signals
from ridelab.config import DAMPING_KEYS, ESTIMATING_KINDS, Scenario
from ridelab.control import LqrDesign, dlqr, lqr
from ridelab.controllers import PASSIVE, ControllerDesign
from ridelab.damping import damping_gain, relative_velocities
from ridelab.errors import DesignError, ScenarioError
from ridelab.estimation import KalmanDesign, discretise, gain_sequence, kalman, stationary_covariance
from ridelab.faults import FaultSpec, draw_faults
from ridelab.margins import disk_margin, margins
from ridelab.metrics import (
    change_pct,
    estimation_errors,
    estimation_errors_predicted,
    first_index,
    rms_table,
    road_holding,
    strict_json,
    working_space,
)
from ridelab.models.actuator import with_actuator
from ridelab.models.design import DesignModel, preview_augmented, preview_order_for, road_augmented
from ridelab.models.nonlinear import NonlinearPlant, nonlinear_plant
from ridelab.models.statespace import Array, StateSpace, zoh
from ridelab.models.vehicle import Vehicle
from ridelab.parallel import in_parallel
from ridelab.recovery import DEFAULT_DISK_MARGIN, auto_recovery
from ridelab.road import (
    RoadSpec,
    TrackSource,
    WheelInputs,
    combine_tracks,
    deterministic_wheel_inputs,
    event_height,
    iso_wheel_inputs,
    ou_source,
    read_profile_crg,
    read_profile_csv,
    source_held_inputs,
    source_wheel_inputs_runs,
    track_sources,
)
from ridelab.simulation import Events, Trajectory, simulate, simulate_plant, step_increments
from ridelab.validation import Consistency, design_model_consistency, plant_consistency

#: Samples per period of the fastest mode that ``dt`` must allow.
STEPS_PER_PERIOD = 10


@dataclass(frozen=True)
class Design:
    """Everything designed for one scenario.

    Parameters
    ----------
    scenario : Scenario
    car : Vehicle — the vehicle model (its corners, performance outputs, sensors, modes)
    vehicle : StateSpace — ``car.system`` (inputs forces + road heights)
    truth : StateSpace — the linear truth: the vehicle behind the actuators of ``[plant]
        actuator_bandwidth_hz`` if set (inputs force commands + road heights), else the vehicle
    road : RoadSpec
    speed : float — [m/s]
    model : DesignModel — road-augmented design model
    lqr : LqrDesign — the scenario's ``[lqr]`` design (the paper's)
    kalman : KalmanDesign — the scenario's ``[kalman]`` filter (the paper's)
    controllers : dict of str to ControllerDesign — ``passive`` first, then every listed controller
    road_input : str — how the truth receives the road (``[plant] road_input``)
    """

    scenario: Scenario
    car: Vehicle
    vehicle: StateSpace
    truth: StateSpace
    road: RoadSpec
    speed: float
    model: DesignModel
    lqr: LqrDesign
    kalman: KalmanDesign
    controllers: dict[str, ControllerDesign]
    road_input: str

    @property
    def n_steps(self) -> int:
        """Number of simulation steps."""
        s = self.scenario.simulation
        return round(s.duration / s.dt)

    @property
    def dt(self) -> float:
        """Control step [s]."""
        return self.scenario.simulation.dt

    @property
    def params(self) -> Any:
        """The vehicle's parameters (its model's dataclass)."""
        return self.car.params

    @property
    def delay(self) -> float:
        """Rear-axle delay ``L/u`` [s] (0 for one axle)."""
        return self.car.length / self.speed

    @property
    def signals(self) -> tuple[str, ...]:
        """The reported signals (``controllers.<c>.rms``), the vehicle's."""
        return self.car.rms_signals

    @property
    def change_signals(self) -> tuple[str, ...]:
        """The reported signals with a change against passive."""
        return self.car.change_signals

    @property
    def coherence(self) -> str | None:
        """The coherence model of the wheel tracks (``[road] coherence``; None: the vehicle has one track)."""
        return self.scenario.road.coherence_for("right" in self.car.sides)

    @property
    def track_width(self) -> float:
        """Distance between the left and the right wheel track [m] (0: one track)."""
        sides = self.car.sides
        return sides["left"] - sides.get("right", sides["left"])

    @property
    def road_parts(self) -> list[tuple[TrackSource, float, float, Array]]:
        """The independent road processes of the tracks: ``(source, to_left, to_right, P)`` with ``P`` (n_roads, 2)
        how its road under the front and the rear axle enters the road inputs (:func:`ridelab.road.track_sources`);
        one ISO road on every corner for a vehicle with one track."""
        if self.coherence is None:
            return [(ou_source(self.road, self.speed), 1.0, 1.0, self.car.axle_map)]
        T = self.car.track_map
        return [(src, wl, wr, T @ np.array([[wl, 0.0], [0.0, wl], [wr, 0.0], [0.0, wr]]))
                for src, wl, wr in track_sources(self.road, self.speed, self.coherence, self.track_width)]  # fmt: skip

    @property
    def sources(self) -> list[tuple[TrackSource, Array]]:
        """The road processes as :func:`ridelab.analysis.loop_system` takes them (empty: one ISO road, one track)."""
        return [] if self.coherence is None else [(src, P) for src, _, _, P in self.road_parts]

    def weights(self, lq: Any) -> dict[str, float]:
        """The LQR weights of ``lq`` (a resolved ``[lqr]`` section) on the vehicle's performance outputs."""
        return performance_weights(self.car, lq)

    def listed(self) -> list[ControllerDesign]:
        """The scenario's controllers, in the order of ``[simulation] controllers``."""
        return [self.controllers[c] for c in self.scenario.simulation.controllers]

    def estimating(self) -> list[ControllerDesign]:
        """The listed controllers that run a Kalman filter."""
        return [c for c in self.listed() if c.estimates]


def performance_weights(car: Vehicle, lq: Any) -> dict[str, float]:
    """The weights of a resolved ``[lqr]`` section on the vehicle's performance outputs, in weight order."""
    w = lq.weights()
    return {k: float(w[k]) for k in car.performance}


def fastest_mode(A: Array, states: tuple[str, ...], names: Any = None) -> tuple[float, str]:
    """Frequency ``|lambda|/(2 pi)`` [Hz] and name of the fastest mode of ``A`` (``names``: a mode's name by its
    dominant state, e.g. ``Vehicle.state_modes``; else the state's name)."""
    lam, V = np.linalg.eig(A)
    j = int(np.argmax(np.abs(lam)))
    dominant = states[int(np.argmax(np.abs(V[:, j])))]
    return float(np.abs(lam[j]) / (2 * np.pi)), (names or {}).get(dominant, dominant)


def design(sc: Scenario) -> Design:
    """Build the models and design every controller of the scenario.

    Raises
    ------
    ScenarioError
        If a parameter is out of range or ``dt`` is too coarse for the
        fastest mode (of the passive vehicle or the LQR closed loop).
    DesignError
        If a gain or a filter cannot be designed, the sampled loop is unstable
        or a recovery target cannot be reached.
    """
    car = sc.car()
    vehicle = car.system
    road = sc.road.spec()
    speed = sc.road.speed
    model = road_augmented(vehicle, road, speed, car.road_states, car.road_noises)
    dt = sc.simulation.dt
    f, name = fastest_mode(vehicle.A, vehicle.states, car.state_modes)
    lq = lqr(model.forces, performance_weights(car, sc.lqr), sc.lqr.force)
    f_cl, name_cl = fastest_mode(model.forces.A - model.forces.B @ lq.K, model.sys.states, car.state_modes)
    if f_cl > f:
        f, name = f_cl, f"{name_cl} (LQR closed loop)"
    if dt > 1.0 / (STEPS_PER_PERIOD * f):
        raise ScenarioError(
            "simulation.dt",
            dt,
            f"too coarse for the fastest mode, {name} at {f:.3g} Hz: must be <= {1.0 / (STEPS_PER_PERIOD * f):.3g} s "
            f"({STEPS_PER_PERIOD} steps per period)",
        )
    kf = kalman(model, sc.kalman.sensors, sc.kalman.resolved_noise_std(), dt, sc.kalman.road_model)
    n_steps = round(sc.simulation.duration / dt)
    bw = sc.plant.actuator_bandwidth_hz
    truth = vehicle if bw is None else with_actuator(vehicle, bw)
    builder = _Builder(sc, car, truth, model, dt, n_steps, lq, kf)
    controllers = {"passive": PASSIVE}
    for c in sc.simulation.controllers:
        if c != "passive":
            controllers[c] = builder.build(c)
    return Design(
        scenario=sc, car=car, vehicle=vehicle, truth=truth, road=road, speed=speed, model=model,
        lqr=lq, kalman=kf, controllers=controllers,
        road_input=sc.plant.road_input,
    )  # fmt: skip


class _Builder:
    """Designs the controllers of one scenario (reusing the scenario's own LQR and filter where they apply)."""

    def __init__(
        self, sc: Scenario, car: Vehicle, truth: StateSpace, model: DesignModel, dt: float, n_steps: int, lq: LqrDesign,
        kf: KalmanDesign,
    ) -> None:  # fmt: skip
        self.sc, self.car, self.truth, self.model, self.dt, self.n_steps = sc, car, truth, model, dt, n_steps
        self.base_lqr, self.base_kf = lq, kf

    def model_for(self, name: str) -> DesignModel:
        """The scenario's design model, or with the actuator in it (``actuator_model = true``), or the wheelbase
        preview's (kind ``preview_lqg``: each rear corner's road the front one's through a Pade delay)."""
        table = self.sc.controller.get(name)
        if table is not None and table.kind == "preview_lqg":
            car = self.car
            # default: the Pade order that follows the wheelbase delay up to PREVIEW_BANDWIDTH_HZ (above wheel hop)
            order = preview_order_for(car.length / self.sc.road.speed) if table.preview_order is None else table.preview_order
            return preview_augmented(
                car.system, self.sc.road.spec(), self.sc.road.speed, car.road_states, car.road_noises,
                tuple(c.road_offset for c in car.corners), tuple(c.lateral for c in car.corners), order,
            )  # fmt: skip
        if table is None or not table.actuator_model:
            return self.model
        bw = self.sc.plant.actuator_bandwidth_hz
        assert bw is not None  # checked with the scenario
        car = self.car
        return road_augmented(with_actuator(car.system, bw), self.sc.road.spec(), self.sc.road.speed, car.road_states,
                              car.road_noises)  # fmt: skip

    def gain(self, name: str, model: DesignModel, discrete: bool) -> LqrDesign:
        lq = self.sc.lqr_for(name)
        if not discrete and lq == self.sc.lqr and model is self.model:
            return self.base_lqr
        weights = performance_weights(self.car, lq)
        if discrete:
            return dlqr(model.forces, weights, lq.force, self.dt)
        return lqr(model.forces, weights, lq.force)

    def filter(self, name: str, model: DesignModel, q: float) -> KalmanDesign:
        kal = self.sc.kalman_for(name)
        if q == 0 and model is self.model and (kal.sensors, kal.resolved_noise_std(), kal.road_model) == (
            self.sc.kalman.sensors, self.sc.kalman.resolved_noise_std(), self.sc.kalman.road_model,
        ):  # fmt: skip
            return self.base_kf
        return kalman(model, kal.sensors, kal.resolved_noise_std(), self.dt, kal.road_model, ltr=q)

    def damping(self, name: str) -> ControllerDesign:
        """A damping law (:mod:`ridelab.damping`): state feedback on the vehicle's states (zero on the road states)."""
        t = self.sc.controller[name]
        blend = {"skyhook": 1.0, "groundhook": 0.0}.get(t.kind, t.blend)
        c_sky, c_ground = t.c_sky or 0.0, t.c_ground or 0.0
        assert blend is not None
        Kv = damping_gain(self.car, c_sky, c_ground, blend)
        states = self.model.sys.states
        K = np.zeros((Kv.shape[0], len(states)))
        K[:, [states.index(s) for s in self.car.system.states]] = Kv
        facts: dict[str, Any] = {"kind": t.kind, "c_sky": c_sky, "c_ground": c_ground, "blend": blend, "unit": "N s/m"}
        if not t.semi_active:
            ctrl = ControllerDesign(name=name, kind=t.kind, feedback="state", K=K, states=states, model=self.model, facts=facts)
            self._check_stable(name, ctrl)
            return ctrl
        assert t.damper_range is not None
        V = np.zeros_like(K)  # each actuator's relative velocity v_body - v_wheel from the design state
        V[:, [states.index(s) for s in self.car.system.states]] = relative_velocities(self.car)
        rng = (float(t.damper_range[0]), float(t.damper_range[1]))
        facts.update({"semi_active": True, "damper_range": list(rng)})
        return ControllerDesign(name=name, kind=t.kind, feedback="state", K=K, states=states, model=self.model, facts=facts,
                                damper_range=rng, relative_velocity=V)  # fmt: skip

    def _check_stable(self, name: str, ctrl: ControllerDesign) -> None:
        loop = loop_system(self.truth, ctrl, self.dt, (), self.sc.plant.road_input, self.car.axle_map)  # (stability)
        rho = float(np.abs(np.linalg.eigvals(loop.A)).max())
        if rho >= 1.0:
            raise DesignError(f"controller.{name}", ctrl.kind, f"the sampled loop is unstable (spectral radius {rho:.6g})")

    def build(self, name: str) -> ControllerDesign:
        sc = self.sc
        kind = sc.kind_of(name)
        if kind in DAMPING_KEYS:
            return self.damping(name)
        discrete = kind in ("dlqr", "dlqg")
        model = self.model_for(name)
        lq = self.gain(name, model, discrete)
        self._check_sampled(name, model, lq)
        table = sc.controller.get(name)
        facts: dict[str, Any] = {
            "kind": kind, "gain_design": "discrete (sampled cost)" if discrete else "continuous",
            "actuator_model": bool(table is not None and table.actuator_model),
        }  # fmt: skip
        if model.preview_states:
            facts["preview"] = {"pade_order": model.preview_order, "states": list(model.preview_states),
                                "delay_s": self.car.length / sc.road.speed}  # fmt: skip
        if kind not in ESTIMATING_KINDS:
            return ControllerDesign(name=name, kind=kind, feedback="state", K=lq.K, states=lq.states, model=model, facts=facts)
        ltr = None if table is None else table.ltr

        def with_level(q: float) -> ControllerDesign:
            kf = self.filter(name, model, q)
            return ControllerDesign(name=name, kind=kind, feedback="estimate", K=lq.K, kalman=kf, states=lq.states, model=model)

        if ltr == "auto":
            assert table is not None
            target = table.disk_margin if table.disk_margin is not None else DEFAULT_DISK_MARGIN
            rec = auto_recovery(with_level, self.truth, self.dt, target, f"controller.{name}.disk_margin")
            ctrl, q = rec.design, rec.level
            facts["ltr"] = {
                "mode": "auto", "level": q, "unit": "N s^0.5", "target_disk_margin": target, "disk_margin": rec.disk_margin,
                "previous_level": rec.previous_level, "previous_disk_margin": rec.previous_disk_margin,
                "evaluations": rec.evaluations, "disk_margin_without": rec.disk_margin_without,
            }  # fmt: skip
        else:
            q = 0.0 if ltr is None else float(ltr)
            ctrl = with_level(q)
            if ltr is not None:
                facts["ltr"] = {"mode": "level", "level": q, "unit": "N s^0.5"}
        kf = ctrl.kalman
        assert kf is not None
        gains, P_filt = None, kf.P_filt
        if sc.kalman_for(name).gain == "time-varying":
            P0 = stationary_covariance(kf.model.Ad, kf.model.Qd)
            gains, Ps = gain_sequence(kf, P0, self.n_steps)
            P_filt = Ps[-1]
        plain = kf if q == 0 else self.filter(name, model, 0.0)
        return dataclasses.replace(ctrl, gains=gains, P_filt=P_filt, plain_kalman=plain, facts=facts)

    def _check_sampled(self, name: str, model: DesignModel, lq: LqrDesign) -> None:
        Ad, Bd = zoh(model.forces.A, model.forces.B, self.dt)
        rho = float(np.max(np.abs(np.linalg.eigvals(Ad - Bd @ lq.K))))
        if rho >= 1.0:
            key = "simulation.dt" if name in ("lqr", "lqg") else f"controller.{name}"
            raise DesignError(key, self.dt, f"the sampled LQR loop is unstable (spectral radius {rho:.4f}): use a smaller dt")


def wheel_road(d: Design, rng: np.random.Generator, n_steps: int | None = None) -> WheelInputs:
    """The scenario's road under both axles (rear delayed exactly), as the truth plant receives it.

    Continuous road (default): with the exact path integrals through the truth
    vehicle on the plant's integration grid (``[plant] substeps`` for the
    nonlinear plant); held road: the samples only. A road event or a measured
    track (``[road] kind``): its heights at the axles, held over each step.
    """
    n = d.n_steps if n_steps is None else n_steps
    r = d.scenario.road
    if r.random:
        return wheel_roads(d, rng, n, 1)[0]
    return dataclasses.replace(_deterministic_road(d, n), axles=d.car.track_map)


def _deterministic_road(d: Design, n: int) -> WheelInputs:
    """A road event or a measured track under the axles and wheel tracks (held over each step).

    An event is on both wheel tracks, or on the one ``[road] side`` names (the other flat); a measured CSV track
    with ``height_right_m`` gives the right track its own road; an OpenCRG road is read along each wheel track
    (``[road] lateral`` is the vehicle's centre line, the tracks at the corners' mean lateral positions).
    """
    r = d.scenario.road
    L = d.car.length
    sides = d.car.sides
    if r.kind in ("csv", "crg"):  # a measured track
        assert r.file is not None
        if r.kind == "csv":
            track, right = read_profile_csv(r.file)
        else:
            track = read_profile_crg(r.file, (r.lateral or 0.0) + sides["left"])
            right = read_profile_crg(r.file, (r.lateral or 0.0) + sides["right"]) if "right" in sides else None
        start = float(track.distance[0]) + L  # the rear axle on the track's first sample
        need = start + d.speed * d.dt * (n - 1)
        if need > track.distance[-1]:
            raise ScenarioError(
                "road.file", r.file, f"a track of at least {need - track.distance[0]:g} m (wheelbase + speed x duration): "
                f"it covers {track.distance[-1] - track.distance[0]:g} m",
            )  # fmt: skip
        return deterministic_wheel_inputs(track.at, d.speed, L, d.dt, n, start, right.at if right is not None else None)
    assert r.height is not None
    position, length, n1, n2 = 10.0 if r.position is None else r.position, r.length or 0.0, r.n_start or 0.0, r.n_end or 0.0
    if r.side != "both" and "right" not in sides:
        raise ScenarioError("road.side", r.side, f'"both": the {d.car.kind} car has one wheel track')

    def height(s: Array) -> Array:
        return event_height(r.kind, s, position, r.height or 0.0, length, n1, n2)

    def flat(s: Array) -> Array:
        return np.zeros_like(s, dtype=float)

    if r.side == "both":
        return deterministic_wheel_inputs(height, d.speed, L, d.dt, n)
    left, right_at = (height, flat) if r.side == "left" else (flat, height)
    return deterministic_wheel_inputs(left, d.speed, L, d.dt, n, height_right_at=right_at)


def wheel_roads(
    d: Design, rng: np.random.Generator, n_steps: int, n_runs: int, substeps: int | None = None
) -> list[WheelInputs]:
    """``n_runs`` independent roads as :func:`wheel_road` gives one (the continuous road drawn in one pass), on the
    truth plant's integration grid (``substeps``: the scenario's plant unless given). The road at the control
    steps and its path integrals over each control step do not depend on ``substeps`` (the same numbers of ``rng``:
    :func:`ridelab.road.source_wheel_inputs_runs`).

    Each independent road process of the tracks (:attr:`Design.road_parts`; one ISO road on a vehicle with one
    track) is drawn — held: the ISO road by ``[road] generator``, a shaped process exactly; continuous: with its
    exact path integrals through the truth's columns of its own road — and two tracks are combined
    (:func:`ridelab.road.combine_tracks`).
    """
    L = d.car.length
    v = d.truth
    B_roads = v.B[:, v.input_index(v.roads)]
    if substeps is None:
        substeps = d.scenario.plant.substeps if d.scenario.plant.model == "nonlinear" else 1
    m = substeps
    gen = d.scenario.road.generator
    per_source = []
    for src, wl, wr, P in d.road_parts:
        if d.road_input == "continuous":
            runs = source_wheel_inputs_runs(src, d.speed, L, d.dt, n_steps, v.A, B_roads @ P, rng, n_runs, m)
        elif src.m == 1:  # the ISO road itself (one state): any generator
            runs = [iso_wheel_inputs(d.road, d.speed, L, d.dt, n_steps, rng, gen) for _ in range(n_runs)]
        else:
            runs = [source_held_inputs(src, d.speed, L, d.dt, n_steps, rng) for _ in range(n_runs)]
        per_source.append((runs, wl, wr))
    if d.coherence is None:
        combined = per_source[0][0]
    else:
        combined = [combine_tracks([(runs[r], wl, wr) for runs, wl, wr in per_source]) for r in range(n_runs)]
    return [dataclasses.replace(w, axles=d.car.track_map) for w in combined]


def unit_noise(rng: np.random.Generator, n_steps: int, n_runs: int | None = None, *, sensors: Sequence[str]) -> dict[str, Array]:
    """Unit-variance white noise per sensor name (every sensor the vehicle has, ``Vehicle.sensors``, in that order).

    Each controller scales the series of its sensors by their std, so two
    filters that measure the same sensor see the same noise.
    """
    shape = (n_steps, len(sensors)) if n_runs is None else (n_steps, n_runs, len(sensors))
    w = rng.standard_normal(shape)
    return {s: w[..., j] for j, s in enumerate(sensors)}


@dataclass(frozen=True)
class RunResult:
    """A simulated scenario.

    Parameters
    ----------
    design : Design
    road : WheelInputs
    trajectories : dict of str to Trajectory — per controller
    metrics : dict — the ``metrics.json`` document
    checks : dict of str to dict of str to Consistency — per estimating controller, the
        estimator checks (``"plant"``, ``"design-model"``)
    """

    design: Design
    road: WheelInputs
    trajectories: dict[str, Trajectory]
    metrics: dict[str, Any]
    checks: dict[str, dict[str, Consistency]] | None = None

    @property
    def start(self) -> int:
        """First sample index of the statistics (after ``discard``)."""
        s = self.design.scenario.simulation
        return first_index(s.dt, s.discard)


def controller_loop(d: Design, ctrl: ControllerDesign, outputs: Sequence[str] | None = None) -> DiscreteLoop:
    """The discrete closed loop of one controller on the scenario's truth (SPEC 6); outputs: the reported signals."""
    return loop_system(d.truth, ctrl, d.dt, d.signals if outputs is None else outputs, d.road_input, d.car.axle_map,
                       d.sources)  # fmt: skip


def require_random_road(d: Design, what: str) -> None:
    """Exact statistics describe the random road: ``what`` (built on them) refuses a road event or a measured track."""
    if not d.scenario.road.random:
        allowed = f'{what} works on the exact statistics of the random road (kind = "iso")'
        raise ScenarioError("road.kind", d.scenario.road.kind, allowed)


def exact_statistics(d: Design, ctrl: ControllerDesign) -> dict[str, Any]:
    """Exact stationary statistics of one controller (no simulation).

    Returns
    -------
    dict
        ``rms_exact`` (the delayed-road plant, SPEC 6), ``rms_design_model``
        (Lyapunov with the design model as truth), ``a_w``, ``a_w_pitch`` and ``a_w_roll``
        (ISO 2631 Wk / We weighted RMS from the exact PSD; None for an axis the vehicle does not have).
    """
    rms = exact_rms(controller_loop(d, ctrl), d.road, d.speed, d.delay)
    axes = d.car.comfort
    weighting = {o: "Wk" if axis == "vertical" else "We" for axis, o in axes.items()}
    weighted = integrate_psd(controller_loop(d, ctrl, list(weighting)), d.road, d.speed, d.delay, weighting)
    model = _model(d, ctrl)
    filt = ctrl.kalman.model if ctrl.kalman is not None else d.kalman.model
    truth = discretise(model, d.dt, filt.road_model)

    def axis(name: str) -> float | None:
        return float(np.sqrt(weighted[axes[name]])) if name in axes else None

    return {
        "rms_exact": rms,
        "rms_design_model": design_model_rms(model.sys, truth, ctrl, d.signals),
        "a_w": axis("vertical"),
        "a_w_pitch": axis("pitch"),
        "a_w_roll": axis("roll"),
    }


def _model(d: Design, ctrl: ControllerDesign) -> DesignModel:
    """The design model of a controller (the scenario's unless it models the actuator)."""
    return d.model if ctrl.model is None else ctrl.model


def exact_loop_rms(d: Design, ctrl: ControllerDesign) -> dict[str, float]:
    """Exact stationary RMS of one controller on the scenario's (delayed-road) plant."""
    return exact_rms(controller_loop(d, ctrl), d.road, d.speed, d.delay)


def exact_change_pct(d: Design, ctrl: ControllerDesign, passive: dict[str, float] | None = None) -> dict[str, float]:
    """Exact change of every signal against exact passive [%] (``passive``: its RMS, if already known)."""
    ref = exact_loop_rms(d, PASSIVE) if passive is None else passive
    return change_pct(exact_loop_rms(d, ctrl), ref, d.change_signals)


#: Frequencies of the frequency-response table in ``metrics.json`` [Hz].
FREQUENCY_GRID_HZ = np.geomspace(0.1, 30.0, 121)


def frequency_response_document(d: Design, controllers: Sequence[str]) -> dict[str, Any]:
    """Road-to-output magnitudes (rear input delayed) per controller on :data:`FREQUENCY_GRID_HZ`.

    Units per metre of road: (m/s^2)/m, (rad/s^2)/m, m/m, N/m (forces). Linear laws only (a semi-active one has
    no frequency response).
    """
    f = FREQUENCY_GRID_HZ[FREQUENCY_GRID_HZ < 0.5 / d.dt]
    doc: dict[str, Any] = {"f_hz": f.tolist()}
    for c in dict.fromkeys(["passive", *(c for c in controllers if d.controllers[c].linear)]):
        H = np.abs(frequency_response(controller_loop(d, d.controllers[c]), f, d.delay))
        doc[c] = {s: H[:, j].tolist() for j, s in enumerate(d.signals)}
    return doc


def _true_filter_model(d: Design, ctrl: ControllerDesign) -> KalmanDesign:
    """The filter's design model with the noise the world really has (no fictitious recovery noise)."""
    kf = ctrl.kalman
    assert kf is not None
    return dataclasses.replace(kf, model=discretise(_model(d, ctrl), d.dt, kf.model.road_model))


@dataclass(frozen=True)
class PlantCheckInputs:
    """The realisations of the plant consistency check, shared by every filter of a run.

    Parameters
    ----------
    roads : array, shape (n_steps, n_roads, n_runs) — road samples under the tyres [m] (runs last: the kernel's layout)
    increments : array, shape (n_steps, n_truth, n_runs) — the road's exact increment of the truth state per step
    noise : dict of str to array, shape (n_steps, n_runs) — unit sensor noise per sensor name
    settle : int — first step used (the truth starts at rest)
    """

    roads: Array
    increments: Array
    noise: dict[str, Array]
    settle: int


def plant_check_inputs(d: Design, rng: np.random.Generator) -> PlantCheckInputs:
    """Draw the plant check's roads and sensor noise (``validation.runs`` of ``discard + validation.duration``)."""
    v = d.scenario.validation
    settle = first_index(d.dt, d.scenario.simulation.discard)
    n_plant = settle + round(v.duration / d.dt)
    runs = wheel_roads(d, rng, n_plant, v.runs, substeps=1)  # (the check's truth is the linear plant, step by step)
    roads = np.stack([w.r for w in runs], axis=2)
    incs = np.stack([step_increments(d.truth, w, d.dt) for w in runs], axis=2)
    noise = unit_noise(rng, n_plant, v.runs, sensors=d.car.sensors)
    return PlantCheckInputs(roads=roads, increments=incs, noise=noise, settle=settle)


def run_validation(
    d: Design, ctrl: ControllerDesign, rng: np.random.Generator, inputs: PlantCheckInputs | None = None
) -> dict[str, Consistency]:
    """Monte Carlo estimator check of one filter, on its design-model truth and on the plant.

    ``inputs``: the plant check's realisations (drawn from ``rng`` if not given); the
    filter's initial errors and the design-model realisations come from ``rng``.
    """
    kf = ctrl.kalman
    assert kf is not None and ctrl.K is not None
    v = d.scenario.validation
    n_steps = round(v.duration / d.dt)
    pin = plant_check_inputs(d, rng) if inputs is None else inputs
    design_check = design_model_consistency(_true_filter_model(d, ctrl), kf, ctrl.K, v.runs, n_steps, rng)
    # plant: the filter starts with an error drawn from its own P(0|-1); skip the first
    # `discard` seconds all the same (the truth starts at rest, not stationary)
    noise = np.stack([pin.noise[s] * sd for s, sd in zip(kf.sensors, kf.noise_std, strict=True)], axis=1)
    plant_check = plant_consistency(d.truth, pin.roads, pin.increments, kf, ctrl.K, d.dt, noise, pin.settle, rng)
    return {"plant": plant_check, "design-model": design_check}


def run(sc: Scenario) -> RunResult:
    """Design, simulate every controller of the scenario and compute the metrics.

    The road and the sensor noise come from two independent streams of
    ``numpy.random.SeedSequence(road.seed)`` (a third feeds the estimators'
    Monte Carlo checks: the plant check's roads and noise, shared by every filter,
    and one child per controller name; a fourth the sensor faults, one child per
    sensor), so changing the sensors does not change the
    road, and a controller's numbers do not depend on which others run. Passive is always simulated as the reference
    for ``change_pct``.
    """
    d = design(sc)
    mc_seq = _streams(sc).monte_carlo

    def simulated() -> tuple[Simulated, dict[str, Any]]:
        sim = simulate_scenario(d)
        metrics = metrics_document(d, sim.trajectories, None)
        add_plant_metrics(metrics, d, sim.trajectories, sim.events, sim.fault_free)
        return sim, metrics

    # the Monte Carlo checks need nothing of the simulation: both at once (ridelab.parallel)
    checked = sc.validation.enabled and bool(d.estimating())
    parts: list[Callable[[], Any]] = [simulated, *([lambda: _validations(d, mc_seq)] if checked else [])]
    (sim, metrics), *rest = in_parallel(parts)
    checks = rest[0] if checked else None
    if checks is not None:
        add_consistency(metrics, checks)
    return RunResult(design=d, road=sim.road, trajectories=sim.trajectories, metrics=metrics, checks=checks)


@dataclass(frozen=True)
class Simulated:
    """The simulated part of :func:`run`: the road, every controller's trajectory, events and fault-free twins.

    Parameters
    ----------
    road : WheelInputs
    trajectories : dict of str to Trajectory — by controller name (passive included)
    events : dict of str to Events — limit and estimator events (nonlinear plant or faults; else empty)
    fault_free : dict of str to Trajectory — the estimating controllers again without the faults (when faulty)
    """

    road: WheelInputs
    trajectories: dict[str, Trajectory]
    events: dict[str, Events]
    fault_free: dict[str, Trajectory]


def simulate_scenario(d: Design) -> Simulated:
    """Simulate every controller of a design on the scenario's road, noise and faults (the streams of :func:`run`)."""
    sc = d.scenario
    streams = _streams(sc)
    road_seq, noise_seq, fault_seq = streams.road, streams.noise, streams.faults
    road = wheel_road(d, np.random.default_rng(road_seq))
    noise = unit_noise(np.random.default_rng(noise_seq), d.n_steps, sensors=d.car.sensors)
    to_run = list(d.controllers.values())
    dt = sc.simulation.dt
    events: dict[str, Events] = {}
    fault_free: dict[str, Trajectory] = {}
    if sc.plant.model == "linear" and not sc.faults:
        trajs = simulate(d.truth, road, dt, to_run, noise, d.signals)
    else:
        plant = truth_plant(d)
        start = first_index(dt, sc.simulation.discard)
        specs: dict[str, FaultSpec] = {
            k: FaultSpec(**{**f.model_dump(), "dropouts": tuple(tuple(w) for w in f.dropouts)}) for k, f in sc.faults.items()
        }
        seeds = dict(zip(d.car.sensors, fault_seq.spawn(len(d.car.sensors)), strict=True))
        faults = {
            c.name: draw_faults(specs, c.kalman.sensors, c.kalman.noise_std, dt, d.n_steps, seeds)
            for c in to_run if c.kalman is not None and sc.faults
        }  # fmt: skip
        gate = sc.kalman.gate()
        runs = simulate_plant(
            plant, road, dt, to_run, noise, faults or None, d.signals, start, gate=gate,
            partial=sc.kalman.partial_updates,
        )  # fmt: skip
        trajs = {c: tr for c, (tr, _) in runs.items()}
        events = {c: ev for c, (_, ev) in runs.items()}
        if faults:
            est = [c for c in to_run if c.name in faults]
            clean = simulate_plant(plant, road, dt, est, noise, None, d.signals, start, gate=gate)
            fault_free = {c: tr for c, (tr, _) in clean.items()}
    return Simulated(road=road, trajectories=trajs, events=events, fault_free=fault_free)


class _Streams(NamedTuple):
    road: np.random.SeedSequence
    noise: np.random.SeedSequence
    monte_carlo: np.random.SeedSequence
    faults: np.random.SeedSequence


def _streams(sc: Scenario) -> _Streams:
    """The run's four independent streams of ``SeedSequence(road.seed)`` (see :func:`run`)."""
    return _Streams(*np.random.SeedSequence(sc.road.seed).spawn(4))


def _validations(d: Design, mc_seq: np.random.SeedSequence) -> dict[str, dict[str, Consistency]]:
    """Every estimator's Monte Carlo check, on realisations of the plant shared by all (streams keyed by name)."""
    pin = plant_check_inputs(d, np.random.default_rng(_named_stream(mc_seq, "plant-check realisations")))
    return {c.name: run_validation(d, c, np.random.default_rng(_named_stream(mc_seq, c.name)), pin) for c in d.estimating()}


def add_consistency(metrics: dict[str, Any], checks: dict[str, dict[str, Consistency]]) -> None:
    """Add each estimator's consistency (plant and design model) to its ``estimation`` entry (in place)."""
    for c, per in checks.items():
        entry = metrics["controllers"].get(c)
        if entry is not None and "estimation" in entry:
            entry["estimation"]["consistency"] = strict_json(per["plant"].as_dict())
            entry["estimation"]["consistency_design_model"] = strict_json(per["design-model"].as_dict())


def _named_stream(parent: np.random.SeedSequence, name: str) -> np.random.SeedSequence:
    """A child stream of ``parent`` keyed by a name, so a controller's Monte Carlo batch does not depend on the others."""
    return np.random.SeedSequence(parent.entropy, spawn_key=(*parent.spawn_key, zlib.crc32(name.encode("utf-8"))))


def truth_plant(d: Design) -> NonlinearPlant:
    """The scenario's truth plant for :func:`ridelab.simulation.simulate_plant`.

    The linear plant is the nonlinear one with every limit off and one step per
    sample (the exact step of SPEC 6).
    """
    pl = d.scenario.plant
    dt = d.scenario.simulation.dt
    if pl.model == "linear":
        return nonlinear_plant(d.car, dt, actuator_bandwidth_hz=pl.actuator_bandwidth_hz, lift_off=False, substeps=1)
    return nonlinear_plant(
        d.car, dt, force_limit=pl.force_limit, actuator_bandwidth_hz=pl.actuator_bandwidth_hz,
        travel_limit=pl.travel_limit, bump_stop_stiffness=pl.bump_stop_stiffness, lift_off=pl.lift_off, substeps=pl.substeps,
    )  # fmt: skip


def add_plant_metrics(
    metrics: dict[str, Any], d: Design, trajs: dict[str, Trajectory], events: dict[str, Events], fault_free: dict[str, Trajectory]
) -> None:
    """Add ``events`` per controller, ``estimation.rejected_pct`` and the fault degradation (in place)."""
    sc = d.scenario
    start = first_index(sc.simulation.dt, sc.simulation.discard)
    for c, entry in metrics["controllers"].items():
        ev = events.get(c)
        if ev is None:
            continue
        entry["events"] = ev.as_dict()
        if "estimation" in entry and ev.rejected_pct is not None:
            entry["estimation"]["rejected_pct"] = ev.rejected_pct
    for c, clean in fault_free.items():
        if c not in metrics["controllers"]:
            continue
        entry = metrics["controllers"][c]
        ctrl = d.controllers[c]
        assert ctrl.kalman is not None
        clean_rms = rms_table(clean, start, d.signals)
        clean_est = estimation_errors(clean, ctrl.kalman, _model(d, ctrl).sys, d.car.accelerations, start,
                                      ctrl.P_filt)["rms_error"]  # fmt: skip
        faulty_est = entry["estimation"]["rms_error"]
        entry["faults"] = {
            "rms_fault_free": clean_rms,
            "degradation_pct": {s: 100.0 * (entry["rms"][s] / clean_rms[s] - 1.0) for s in d.change_signals},
            "estimation_rms_error_fault_free": clean_est,
            "estimation_degradation_pct": {s: 100.0 * (faulty_est[s] / clean_est[s] - 1.0) for s in clean_est},
        }


@dataclass(frozen=True)
class AnalysisResult:
    """An analysed scenario: the design and its exact-only ``metrics.json`` document."""

    design: Design
    metrics: dict[str, Any]


def analyze(sc: Scenario) -> AnalysisResult:
    """Exact statistics, comfort and predicted estimation quality without simulating.

    The document has the layout of :func:`run`, with ``rms_exact`` and
    without the simulated ``rms``.
    """
    d = design(sc)
    return AnalysisResult(design=d, metrics=metrics_document(d, None, None))


def controller_facts(d: Design, ctrl: ControllerDesign, exact_change: dict[str, float] | None) -> dict[str, Any]:
    """``controllers.<name>.design``: kind, gain, sampled LQ cost, margins at the plant input, what recovery cost."""
    lq = d.scenario.lqr_for(ctrl.name)
    if not ctrl.linear:  # (a semi-active law: its cost and margins are those of no linear loop)
        return {**ctrl.facts, "states": list(ctrl.states), "K": None if ctrl.K is None else ctrl.K.tolist(),
                "margins": None, "sampled_lq_cost_per_s": None}  # fmt: skip
    cost = sampled_lq_cost_rate(_model(d, ctrl), ctrl, d.weights(lq), lq.force, d.dt)
    if ctrl.feedback == "none":
        return {"kind": ctrl.kind, "sampled_lq_cost_per_s": cost}
    assert ctrl.K is not None
    m = margins(d.truth, ctrl, d.dt)
    facts: dict[str, Any] = {
        **ctrl.facts,
        "sampled_lq_cost_per_s": cost,
        "states": list(ctrl.states),
        "K": ctrl.K.tolist(),
        "margins": margins_document(m),
    }
    if ctrl.kalman is not None:
        facts["sensors"] = list(ctrl.kalman.sensors)
        facts["noise_std"] = list(ctrl.kalman.noise_std)
    ltr = facts.get("ltr")
    if ltr is not None and ltr["level"] > 0 and exact_change is not None and ctrl.plain_kalman is not None:
        plain = dataclasses.replace(ctrl, kalman=ctrl.plain_kalman)
        plain_change = exact_change_pct(d, plain)
        without = ltr.get("disk_margin_without")
        facts["ltr"] = {
            **ltr,
            "disk_margin_without": disk_margin(d.truth, plain, d.dt) if without is None else without,
            "change_pct_exact_without": plain_change,
            "cost_pp": {s: exact_change[s] - plain_change[s] for s in d.change_signals},
        }
    return facts


def margins_document(m: dict[str, Any]) -> dict[str, Any]:
    """The JSON form of :func:`ridelab.margins.margins` (no frequency arrays)."""
    return {k: v for k, v in m.items() if k not in ("frequency_hz", "sigma_max_S")}


def metrics_document(
    d: Design,
    trajs: dict[str, Trajectory] | None,
    checks: dict[str, dict[str, Consistency]] | None,
) -> dict[str, Any]:
    """The ``metrics.json`` document (SPEC 9); ``trajs=None`` for the exact-only form."""
    sc = d.scenario
    controllers = list(sc.simulation.controllers)
    start = first_index(sc.simulation.dt, sc.simulation.discard)
    record = sc.simulation.duration - sc.simulation.discard
    # exact statistics describe the random road; for an event or a measured track they do not apply (null)
    exact = {
        c: exact_statistics(d, d.controllers[c])
        for c in dict.fromkeys(["passive", *controllers]) if sc.road.random and d.controllers[c].linear
    }  # fmt: skip
    passive_exact = exact["passive"]["rms_exact"] if exact else None
    passive = rms_table(trajs["passive"], start, d.signals) if trajs is not None else None
    out: dict[str, Any] = {}
    for c in controllers:
        ctrl = d.controllers[c]
        ex = exact.get(c)
        entry: dict[str, Any] = {}
        if trajs is not None and passive is not None:
            tr = trajs[c]
            entry["rms"] = rms_table(tr, start, d.signals)
            if c != "passive":
                entry["change_pct"] = change_pct(entry["rms"], passive, d.change_signals)
        entry["rms_exact"] = ex["rms_exact"] if ex else None
        if c != "passive":
            entry["change_pct_exact"] = (change_pct(ex["rms_exact"], passive_exact, d.change_signals) if ex and passive_exact
                                         else None)  # fmt: skip
        entry["rms_design_model"] = ex["rms_design_model"] if ex else None
        if trajs is not None:
            tr = trajs[c]
            axes = d.car.comfort
            comfort = comfort_from_signals(
                tr.signals[axes["vertical"]][start:], sc.simulation.dt,
                pitch=tr.signals[axes["pitch"]][start:] if "pitch" in axes else None,
                roll=tr.signals[axes["roll"]][start:] if "roll" in axes else None,
            )  # fmt: skip
            a_w_exact = ex["a_w"] if ex else None
            class_exact = None if a_w_exact is None else comfort_class(a_w_exact)
            entry["comfort"] = {**comfort.as_dict(), "a_w_exact": a_w_exact, "class_exact": class_exact}
            sim = entry["rms"]
            entry["road_holding"] = {
                **road_holding(d.car.corners, sim),
                "exact": road_holding(d.car.corners, ex["rms_exact"]) if ex else None,
            }
            peaks = {k.suspension: float(np.abs(tr.signals[k.suspension][start:]).max()) for k in d.car.corners}
            entry["travel"] = {
                **working_space(d.car.corners, sim, peaks),
                "exact": working_space(d.car.corners, ex["rms_exact"]) if ex else None,
            }
        elif ex is None:  # exact only, for a law that is not linear: nothing to say without simulating
            entry["comfort"] = entry["road_holding"] = entry["travel"] = None
        else:
            entry["comfort"] = comfort_from_rms(ex["a_w"], ex["a_w_pitch"], record, ex["a_w_roll"]).as_dict()
            entry["road_holding"] = road_holding(d.car.corners, ex["rms_exact"])
            entry["travel"] = working_space(d.car.corners, ex["rms_exact"])
        if ctrl.kalman is not None:
            if trajs is not None:
                est: dict[str, Any] = estimation_errors(trajs[c], ctrl.kalman, _model(d, ctrl).sys, d.car.accelerations, start,
                                                        ctrl.P_filt)  # fmt: skip
            else:
                est = {"predicted_std": estimation_errors_predicted(ctrl.kalman, _model(d, ctrl).sys, d.car.accelerations,
                                                                    ctrl.P_filt)}  # fmt: skip
            entry["estimation"] = est
        entry["design"] = controller_facts(d, ctrl, entry.get("change_pct_exact"))
        out[c] = entry
    doc: dict[str, Any] = strict_json(
        {
            "version": __version__,
            "scenario": sc.resolved(),
            "controllers": out,
            "frequency_response": frequency_response_document(d, controllers),
            "design": {
                "states": list(d.lqr.states),
                "inputs": list(d.lqr.inputs),
                "K": d.lqr.K.tolist(),
                "lqr_weights": {**d.weights(sc.lqr), "force": sc.lqr.force},
                "lqr_poles_hz": sorted(float(abs(p) / (2 * np.pi)) for p in d.lqr.poles),
                "modal_frequencies_hz": dict(d.car.modes_hz),
                "kalman_gain": sc.kalman.gain,
                "sensors": list(d.kalman.sensors),
                "noise_std": list(d.kalman.noise_std),
                "rear_delay_s": d.delay,
                "road_sigma_m": float(np.sqrt(d.road.variance)),
                "road_input": d.road_input,
            },
            "seed": sc.road.seed,
            "exact_statistics": "applicable" if sc.road.random
            else f"not applicable: road.kind = {sc.road.kind!r} is not a random road",
            "nonlinear_controllers": [c for c in controllers if not d.controllers[c].linear],
        }
    )  # fmt: skip
    if checks is not None:
        add_consistency(doc, checks)
    return doc
