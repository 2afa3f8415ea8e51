"""Designing a scenario's controllers: the models, the LQR and Kalman designs, every listed controller, checked
before anything is simulated or written (`design`, `Design`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.analysis import loop_system
from ridelab.control.controllers import PASSIVE, ControllerDesign
from ridelab.control.damping import damping_gain, relative_velocities
from ridelab.control.kalman import KalmanDesign, gain_schedule, kalman, start_schedule
from ridelab.control.lq import LqrDesign, dlqr, lqr
from ridelab.control.recovery import DEFAULT_DISK_MARGIN, auto_recovery
from ridelab.errors import DesignError, ScenarioError
from ridelab.models.actuator import with_actuator
from ridelab.models.design import LOOKAHEAD_SENSOR, DesignModel, preview_augmented, preview_order_for, road_augmented
from ridelab.models.statespace import Array, StateSpace, stationary_covariance, zoh
from ridelab.models.vehicle import Vehicle
from ridelab.mpc.problem import MpcProblem, SoftRow, mpc_problem, soft_weights
from ridelab.roads.spec import RoadSpec, TrackSource, ou_source, track_sources
from ridelab.scenario.schema import (
    DAMPING_KEYS,
    DEFAULT_HORIZON,
    DEFAULT_MOVES,
    DEFAULT_PREVIEW_NOISE_STD,
    DEFAULT_SOFT_PENALTY,
    ESTIMATING_KINDS,
    Scenario,
)

__all__ = ["Design", "design", "performance_weights"]

#: An MPC's soft travel limit when its table sets none: this share of `[plant] travel_limit` (measured on the paper
#: scenario at 2 kN, 0.08 m stops: at the stops themselves 6 contacts as clipped dLQG; at 0.95 of them 4, the body
#: better: the quadratic penalty acts only beyond its limit, and 20 ms ahead a contact is too close to avoid).
TRAVEL_MARGIN = 0.95
#: Samples per period of the fastest mode that `dt` must allow.
STEPS_PER_PERIOD = 10

#: A look-ahead filter's start (`ridelab.control.kalman.start_schedule`): its time-varying gain from the stationary
#: prior is handed over to the steady gain once within this share of it (measured on the paper scenario with a 5 m
#: look-ahead: 2.7 s of time-varying gain, 5 s to compute; at 1e-2 1.2 s and 2.2 s, but the plant check's NEES over
#: 2-6 s was 13.3 against its band's 11.0 where at 1e-3 it is 5.46, the steady filter's own level).
START_RTOL = 1e-3


@dataclass(frozen=True)
class Design:
    """Everything designed for one scenario.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    vehicle : Vehicle
        The vehicle model (its corners, performance outputs, sensors, modes).
    system : StateSpace
        `vehicle.system`, its state-space model (inputs forces + road heights).
    truth : StateSpace
        The linear truth: the vehicle behind the actuators of `[plant] actuator_bandwidth_hz` if set (inputs force
        commands + road heights), else the vehicle.
    road : RoadSpec
        The scenario's random road.
    speed : float
        Vehicle speed [m/s].
    model : DesignModel
        Road-augmented design model.
    lqr : LqrDesign
        The scenario's `[lqr]` design (the paper's).
    kalman : KalmanDesign
        The scenario's `[kalman]` filter (the paper's).
    controllers : dict of str to ControllerDesign
        `passive` first, then every listed controller.
    road_input : str
        How the truth receives the road (`[plant] road_input`).
    """

    scenario: Scenario
    vehicle: Vehicle
    system: StateSpace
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
        return self.vehicle.params

    @property
    def delay(self) -> float:
        """Rear-axle delay `L/u` [s] (0 for one axle)."""
        return self.vehicle.length / self.speed

    @property
    def signals(self) -> tuple[str, ...]:
        """The reported signals (`controllers.<c>.rms`), the vehicle's."""
        return self.vehicle.rms_signals

    @property
    def change_signals(self) -> tuple[str, ...]:
        """The reported signals with a change against passive."""
        return self.vehicle.change_signals

    @property
    def coherence(self) -> str | None:
        """The coherence model of the wheel tracks (`[road] coherence`; None: the vehicle has one track)."""
        return self.scenario.road.coherence_for("right" in self.vehicle.sides)

    @property
    def track_width(self) -> float:
        """Distance between the left and the right wheel track [m] (0: one track)."""
        sides = self.vehicle.sides
        return sides["left"] - sides.get("right", sides["left"])

    @property
    def road_parts(self) -> list[tuple[TrackSource, float, float, Array]]:
        """The independent road processes of the tracks: `(source, to_left, to_right, P)` with `P` (n_roads, 2)
        how its road under the front and the rear axle enters the road inputs (`ridelab.roads.spec.track_sources`);
        one ISO road on every corner for a vehicle with one track.
        """
        if self.coherence is None:
            return [(ou_source(self.road, self.speed), 1.0, 1.0, self.vehicle.axle_map)]
        T = self.vehicle.track_map
        return [(src, wl, wr, T @ np.array([[wl, 0.0], [0.0, wl], [wr, 0.0], [0.0, wr]]))
                for src, wl, wr in track_sources(self.road, self.speed, self.coherence, self.track_width)]  # fmt: skip

    @property
    def sources(self) -> list[tuple[TrackSource, Array]]:
        """The road processes as `ridelab.control.analysis.loop_system` takes them (empty: one ISO road, one track)."""
        return [] if self.coherence is None else [(src, P) for src, _, _, P in self.road_parts]

    def weights(self, lq: Any) -> dict[str, float]:
        """The LQR weights of `lq` (a resolved `[lqr]` section) on the vehicle's performance outputs."""
        return performance_weights(self.vehicle, lq)

    def listed(self) -> list[ControllerDesign]:
        """The scenario's controllers, in the order of `[simulation] controllers`."""
        return [self.controllers[c] for c in self.scenario.simulation.controllers]

    def estimating(self) -> list[ControllerDesign]:
        """The listed controllers that run a Kalman filter."""
        return [c for c in self.listed() if c.estimates]

    def model_of(self, ctrl: ControllerDesign) -> DesignModel:
        """The design model of a controller (the scenario's unless it models the actuator or the preview)."""
        return self.model if ctrl.model is None else ctrl.model


def performance_weights(car: Vehicle, lq: Any) -> dict[str, float]:
    """The weights of a resolved `[lqr]` section on the vehicle's performance outputs, in weight order.

    Parameters
    ----------
    car : Vehicle
        The vehicle (its performance outputs and default weights).
    lq : LqrSection
        The resolved `[lqr]` keys (a controller's own over the scenario's).

    Returns
    -------
    dict of str to float
        Weight per performance output [1/unit^2].
    """
    w = lq.weights()
    return {k: float(w[k]) for k in car.performance}


def fastest_mode(A: Array, states: tuple[str, ...], names: Any = None) -> tuple[float, str]:
    """Frequency `|lambda|/(2 pi)` [Hz] and name of the fastest mode of `A` (`names`: a mode's name by its
    dominant state, e.g. `Vehicle.state_modes`; else the state's name).
    """
    lam, V = np.linalg.eig(A)
    j = int(np.argmax(np.abs(lam)))
    dominant = states[int(np.argmax(np.abs(V[:, j])))]
    return float(np.abs(lam[j]) / (2 * np.pi)), (names or {}).get(dominant, dominant)


def design(sc: Scenario) -> Design:
    """Build the models and design every controller of the scenario.

    Everything is checked before anything is simulated: the vehicle's parameters, the step against the fastest mode,
    each gain, filter and recovery level, each sampled loop's stability.

    Parameters
    ----------
    sc : Scenario
        A validated scenario.

    Returns
    -------
    Design
        The models, the scenario's LQR and filter and every listed controller (`Design.controllers`, passive first).

    Raises
    ------
    ScenarioError
        If a parameter is out of range or `dt` is too coarse for the
        fastest mode (of the passive vehicle or the LQR closed loop).
    DesignError
        If a gain or a filter cannot be designed, the sampled loop is unstable
        or a recovery target cannot be reached.

    Examples
    --------
    >>> from ridelab.scenario.files import builtin
    >>> d = design(builtin())
    >>> list(d.controllers), d.controllers["lqg"].feedback
    (['passive', 'lqr', 'lqg', 'lqg_robust'], 'estimate')
    """
    if sc.road.auto:
        key = "road.gq_n0" if sc.road.gq_n0 == "auto" else "road.iso_class"
        raise ScenarioError(key, "auto", "a road level to simulate with (\"auto\" is fitted to a log: ridelab estimate)")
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
        scenario=sc, vehicle=car, system=car.system, truth=truth, road=road, speed=speed, model=model,
        lqr=lq, kalman=kf, controllers=controllers,
        road_input=sc.plant.road_input,
    )  # fmt: skip


class _Builder:
    """Designs the controllers of one scenario (reusing the scenario's own LQR and filter where they apply)."""

    def __init__(
        self, sc: Scenario, car: Vehicle, truth: StateSpace, model: DesignModel, dt: float, n_steps: int, lq: LqrDesign,
        kf: KalmanDesign,
    ) -> None:  # fmt: skip
        self.sc, self.vehicle, self.truth, self.model, self.dt, self.n_steps = sc, car, truth, model, dt, n_steps
        self.base_lqr, self.base_kf = lq, kf

    def models_actuator(self, name: str) -> bool:
        """Whether controller `name` is designed with the `[plant]` actuator lag in its model: its table's
        `actuator_model`, else (absent) a predictive law on a plant with an actuator (its prediction follows the
        force the actuator will deliver, not the one commanded).
        """
        table = self.sc.controller.get(name)
        if table is None or self.sc.plant.actuator_bandwidth_hz is None:
            return False
        return bool(table.actuator_model) if table.actuator_model is not None else table.kind == "mpc"

    def model_for(self, name: str) -> DesignModel:
        """The scenario's design model, or with the actuator in it (`models_actuator`), or the wheelbase
        preview's (kind `preview_lqg`: each rear corner's road the front one's through a Pade delay) or the
        look-ahead's, on the vehicle with its actuator where it is modelled.
        """
        table = self.sc.controller.get(name)
        car = self.vehicle
        system = car.system
        if self.models_actuator(name):
            bw = self.sc.plant.actuator_bandwidth_hz
            assert bw is not None
            system = with_actuator(car.system, bw)
        if table is not None and table.lookahead:
            u = self.sc.road.speed
            assert table.preview_distance is not None  # (checked with the scenario)
            lead = lookahead_distance(table.preview_distance, u, self.dt)
            offsets = tuple(c.road_offset for c in car.corners)
            orders = tuple(preview_order_for((o + lead) / u) if table.preview_order is None else table.preview_order
                           for o in offsets)  # fmt: skip
            return preview_augmented(
                system, self.sc.road.spec(), u, car.road_states, car.road_noises, offsets,
                tuple(c.lateral for c in car.corners), max(orders), lead=lead, orders=orders,
            )  # fmt: skip
        if table is not None and table.wheelbase_preview:
            # default: the Pade order that follows the wheelbase delay up to PREVIEW_BANDWIDTH_HZ (above wheel hop)
            order = preview_order_for(car.length / self.sc.road.speed) if table.preview_order is None else table.preview_order
            return preview_augmented(
                system, self.sc.road.spec(), self.sc.road.speed, car.road_states, car.road_noises,
                tuple(c.road_offset for c in car.corners), tuple(c.lateral for c in car.corners), order,
            )  # fmt: skip
        if system is car.system:
            return self.model
        return road_augmented(system, self.sc.road.spec(), self.sc.road.speed, car.road_states, car.road_noises)

    def gain(self, name: str, model: DesignModel, discrete: bool) -> LqrDesign:
        lq = self.sc.lqr_for(name)
        if not discrete and lq == self.sc.lqr and model is self.model:
            return self.base_lqr
        weights = performance_weights(self.vehicle, lq)
        if discrete:
            return dlqr(model.forces, weights, lq.force, self.dt)
        return lqr(model.forces, weights, lq.force)

    def filter(self, name: str, model: DesignModel, q: float) -> KalmanDesign:
        kal = self.sc.kalman_for(name)
        if q == 0 and model is self.model and (kal.sensors, kal.resolved_noise_std(), kal.road_model) == (
            self.sc.kalman.sensors, self.sc.kalman.resolved_noise_std(), self.sc.kalman.road_model,
        ):  # fmt: skip
            return self.base_kf
        sensors, std = list(kal.sensors), kal.resolved_noise_std()
        table = self.sc.controller.get(name)
        if table is not None and table.lookahead:  # its road sensor beside the vehicle's
            sensors.append(LOOKAHEAD_SENSOR)
            std.append(DEFAULT_PREVIEW_NOISE_STD if table.preview_noise_std is None else table.preview_noise_std)
        return kalman(model, sensors, std, self.dt, kal.road_model, ltr=q)

    def damping(self, name: str) -> ControllerDesign:
        """A damping law (`ridelab.control.damping`): state feedback on the vehicle's states (zero on the road states)."""
        t = self.sc.controller[name]
        blend = {"skyhook": 1.0, "groundhook": 0.0}.get(t.kind, t.blend)
        c_sky, c_ground = t.c_sky or 0.0, t.c_ground or 0.0
        assert blend is not None
        Kv = damping_gain(self.vehicle, c_sky, c_ground, blend)
        states = self.model.sys.states
        K = np.zeros((Kv.shape[0], len(states)))
        K[:, [states.index(s) for s in self.vehicle.system.states]] = Kv
        facts: dict[str, Any] = {"kind": t.kind, "c_sky": c_sky, "c_ground": c_ground, "blend": blend, "unit": "N s/m"}
        if not t.semi_active:
            ctrl = ControllerDesign(name=name, kind=t.kind, feedback="state", K=K, states=states, model=self.model, facts=facts)
            self._check_stable(name, ctrl)
            return ctrl
        assert t.damper_range is not None
        V = np.zeros_like(K)  # each actuator's relative velocity v_body - v_wheel from the design state
        V[:, [states.index(s) for s in self.vehicle.system.states]] = relative_velocities(self.vehicle)
        rng = (float(t.damper_range[0]), float(t.damper_range[1]))
        facts.update({"semi_active": True, "damper_range": list(rng)})
        return ControllerDesign(name=name, kind=t.kind, feedback="state", K=K, states=states, model=self.model, facts=facts,
                                damper_range=rng, relative_velocity=V)  # fmt: skip

    def _check_stable(self, name: str, ctrl: ControllerDesign) -> None:
        loop = loop_system(self.truth, ctrl, self.dt, (), self.sc.plant.road_input, self.vehicle.axle_map)  # (stability)
        rho = float(np.abs(np.linalg.eigvals(loop.A)).max())
        if rho >= 1.0:
            raise DesignError(f"controller.{name}", ctrl.kind, f"the sampled loop is unstable (spectral radius {rho:.6g})")

    def build(self, name: str) -> ControllerDesign:
        sc = self.sc
        kind = sc.kind_of(name)
        if kind in DAMPING_KEYS:
            return self.damping(name)
        discrete = kind in ("dlqr", "dlqg", "mpc")
        model = self.model_for(name)
        lq = self.gain(name, model, discrete)
        self._check_sampled(name, model, lq)
        table = sc.controller.get(name)
        facts: dict[str, Any] = {
            "kind": kind, "gain_design": "discrete (sampled cost)" if discrete else "continuous",
            "actuator_model": self.models_actuator(name),
        }  # fmt: skip
        if model.preview_states:
            facts["preview"] = {"pade_order": model.preview_order, "states": list(model.preview_states),
                                "delay_s": self.vehicle.length / sc.road.speed}  # fmt: skip
        if model.lookahead_s > 0:
            assert table is not None
            facts["preview"].update({
                "kind": "lookahead", "distance_m": model.lookahead_s * sc.road.speed, "lead_s": model.lookahead_s,
                "noise_std_m": DEFAULT_PREVIEW_NOISE_STD if table.preview_noise_std is None else table.preview_noise_std,
                "sensor": LOOKAHEAD_SENSOR,
            })  # fmt: skip
        problem = None
        if kind == "mpc":
            assert table is not None
            problem = self.predictive(name, table, model, lq)
            facts["mpc"] = mpc_facts(problem, lq, table, self.dt)
        if not (kind in ESTIMATING_KINDS or (table is not None and table.estimates)):
            return ControllerDesign(name=name, kind=kind, feedback="state", K=lq.K, states=lq.states, model=model, facts=facts,
                                    mpc=problem)  # fmt: skip
        ltr = None if table is None else table.recovery

        def with_level(q: float) -> ControllerDesign:
            kf = self.filter(name, model, q)
            return ControllerDesign(name=name, kind=kind, feedback="estimate", K=lq.K, kalman=kf, states=lq.states, model=model,
                                    mpc=problem)  # fmt: skip

        if ltr == "auto":
            assert table is not None
            target = table.disk_margin if table.disk_margin is not None else DEFAULT_DISK_MARGIN
            rec = auto_recovery(with_level, self.truth, self.dt, target, f"controller.{name}.disk_margin")
            ctrl, q = rec.design, rec.level
            facts["ltr"] = {
                "mode": "auto", "level": q, "unit": "N s^0.5", "target_disk_margin": target, "disk_margin": rec.disk_margin,
                "previous_level": rec.previous_level, "previous_disk_margin": rec.previous_disk_margin,
                "evaluations": rec.evaluations, "disk_margin_without": rec.disk_margin_without,
                "by_default": table.ltr is None,
            }  # fmt: skip
        else:
            q = 0.0 if ltr is None else float(ltr)
            ctrl = with_level(q)
            if ltr is not None:
                facts["ltr"] = {"mode": "level", "level": q, "unit": "N s^0.5"}
        kf = ctrl.kalman
        assert kf is not None
        schedule, P_filt = None, kf.P_filt
        kal = sc.kalman_for(name)
        if kal.gain == "time-varying":  # from the stationary prior: the filter knows nothing at t_0
            schedule = gain_schedule(kf, stationary_covariance(kf.model.Ad, kf.model.Qd), self.n_steps)
            P_filt = schedule.P_filt[-1]
        elif model.lookahead_s > 0 and "gain" not in kal.model_fields_set:
            # a look-ahead sensor trusted to a millimetre: the filter starts from the stationary prior, its gain
            # time-varying until within START_RTOL of the steady one (else its first samples are gated out)
            schedule = start_schedule(kf, stationary_covariance(kf.model.Ad, kf.model.Qd), self.n_steps, START_RTOL)
            facts["start"] = {"prior": "stationary", "time_varying_s": schedule.L.shape[0] * self.dt,
                              "handover_rtol": START_RTOL}  # fmt: skip
        plain = kf if q == 0 else self.filter(name, model, 0.0)
        return dataclasses.replace(ctrl, schedule=schedule, P_filt=P_filt, plain_kalman=plain, facts=facts)

    def predictive(self, name: str, table: Any, model: DesignModel, lq: LqrDesign) -> MpcProblem:
        """The MPC problem of a kind `mpc` table on its design model, with the sampled cost and terminal cost of its
        dLQR design `lq`: the force limit (the table's, else `[plant] force_limit`) and the force rate limit
        (`force_rate_limit`) hard; the suspension travel (the table's `travel_limit`, else `TRAVEL_MARGIN` of the
        plant's) and the tyre load (`tyre_load = true`) soft; `moves` free moves (else `DEFAULT_MOVES`, or every step
        of a shorter horizon), linear between them (`ridelab.mpc.blocking`).
        """
        car = self.vehicle
        horizon = table.horizon if table.horizon is not None else (
            round(table.horizon_s / self.dt) if table.horizon_s is not None else DEFAULT_HORIZON)  # fmt: skip
        limit = table.force_limit if table.force_limit is not None else self.sc.plant.force_limit
        travel = table.travel_limit
        if travel is None and self.sc.plant.travel_limit is not None:  # inside the bump stops: a soft limit acts only
            travel = TRAVEL_MARGIN * self.sc.plant.travel_limit  # beyond itself

        s = table.soft_penalty if table.soft_penalty is not None else DEFAULT_SOFT_PENALTY
        Ad, Bd = zoh(model.forces.A, model.forces.B, self.dt)
        rows: list[SoftRow] = []
        for c in car.corners:
            if travel is not None:
                w = soft_weights(lq.R, c.static_load, travel, s)
                rows.append(SoftRow(c.suspension, -travel, travel, w, f"travel_{c.name}"))
            if table.tyre_load:  # F_static + kt (q - zu) >= 0: the tyre deflection zu - q <= F_static / kt
                static_defl = c.static_load / c.tyre_stiffness
                rows.append(SoftRow(c.tyre, -np.inf, static_defl, soft_weights(lq.R, c.static_load, static_defl, s),
                                    f"tyre_load_{c.name}"))  # fmt: skip
        sys = model.forces
        outs = tuple(dict.fromkeys(r.output for r in rows))
        io = sys.output_index(list(outs))
        if np.abs(sys.D[io]).max(initial=0.0) > 0.0:
            raise DesignError(f"controller.{name}", "mpc", "a constrained output has a force feed-through")
        moves = table.moves if table.moves is not None else min(int(horizon), DEFAULT_MOVES)
        rate_step = np.inf if table.force_rate_limit is None else float(table.force_rate_limit) * self.dt
        return mpc_problem(Ad, Bd, lq.Q, lq.N, lq.R, lq.P, int(horizon), np.inf if limit is None else float(limit),
                           sys.C[io], tuple(rows), outs, sys.states, moves=int(moves), rate_step=rate_step)  # fmt: skip

    def _check_sampled(self, name: str, model: DesignModel, lq: LqrDesign) -> None:
        Ad, Bd = zoh(model.forces.A, model.forces.B, self.dt)
        rho = float(np.max(np.abs(np.linalg.eigvals(Ad - Bd @ lq.K))))
        if rho >= 1.0:
            key = "simulation.dt" if name in ("lqr", "lqg") else f"controller.{name}"
            raise DesignError(key, self.dt, f"the sampled LQR loop is unstable (spectral radius {rho:.4f}): use a smaller dt")


def lookahead_distance(distance: float, speed: float, dt: float) -> float:
    """A look-ahead sensor's distance ahead of the front wheels [m], rounded to whole steps of the road under them
    (`speed dt` each: its reading is the front road a whole number of samples later, exactly).
    """
    return round(distance / (speed * dt)) * speed * dt


def mpc_facts(problem: MpcProblem, lq: LqrDesign, table: Any, dt: float) -> dict[str, Any]:
    """`controllers.<name>.design.mpc`: the horizon, the limits, the soft rows and their weights, and how far the
    QP's unconstrained first move is from the dLQR gain (relative; rounding when it is the dLQR law).
    """
    K = problem.gain
    lim = float(problem.hi[0]) if problem.hi.size else float("inf")
    return {
        "horizon_steps": problem.horizon, "horizon_s": problem.horizon * dt,
        "moves": len(problem.knots), "knots_steps": list(problem.knots),
        "force_limit_n": lim if np.isfinite(lim) else None,
        "force_rate_limit_n_per_s": problem.rate_step / dt if np.isfinite(problem.rate_step) else None,
        "soft_rows": [{"label": lab, "weight": float(w)}
                      for lab, w in zip(problem.labels, problem.rho[: problem.rows_per_step], strict=True)],
        "soft_penalty": table.soft_penalty if table.soft_penalty is not None else DEFAULT_SOFT_PENALTY,
        "preview": table.preview or "none",
        "unconstrained_gain_rel_error": float(np.abs(K - lq.K).max() / np.abs(lq.K).max()),
        "constrained": problem.constrained,
    }  # fmt: skip
