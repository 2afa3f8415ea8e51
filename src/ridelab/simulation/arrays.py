"""The compiled kernels' inputs built from the models (docs/explanation/method.md#truth-plant): the truth plant's step
(linear, or nonlinear with its substeps and the road at their ends), the controller's and filter's matrices with
the sensor noise, and realisations stacked along the batch axis.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.control.kalman import KalmanDesign
from ridelab.models.design import LOOKAHEAD_SENSOR, sensor_rows, state_map
from ridelab.models.nonlinear import NonlinearPlant
from ridelab.models.statespace import Array, StateSpace, zoh
from ridelab.mpc.problem import kernel_arrays
from ridelab.roads.inputs import WheelInputs
from ridelab.simulation.faults import FaultSamples
from ridelab.simulation.kernels.records import ControllerArrays, PlantArrays, PlantInputs

__all__ = [
    "KernelPlant",
    "linear_kernel_plant",
    "nonlinear_kernel_plant",
    "sensor_noise",
    "add_sensor_noise",
    "static_state",
    "step_increments",
]

#: Built-in controller names (docs/reference/scenario.md: they need no `[controller.<name>]` table).

#: Feedback kinds of the kernel (`ridelab.simulation.kernels.loop`).
OPEN_LOOP, FULL_STATE, ESTIMATED = 0, 1, 2
_KINDS = {"none": OPEN_LOOP, "state": FULL_STATE, "estimate": ESTIMATED}


def step_increments(vehicle: StateSpace, road: WheelInputs, dt: float) -> Array:
    """The road's exact increment of the vehicle state over each control step.

    Continuous road: the path integrals of `road.drive` summed over the
    integration steps of one control step (`sum_i e^{A h (m-1-i)} inc[k m + i]`);
    held road (`road.drive is None`): `Gr r[k]` of the ZOH vehicle.

    Parameters
    ----------
    vehicle : StateSpace
        The vehicle (inputs forces + road heights).
    road : WheelInputs
        The road under the wheels.
    dt : float
        Control step [s].

    Returns
    -------
    array, shape (n_steps, n)
        The increments.
    """
    ir = vehicle.input_index(vehicle.roads)
    n_steps = road.t.shape[0]
    drive = road.drive
    if drive is None:
        _, G = zoh(vehicle.A, vehicle.B, dt)
        return np.asarray(road.r @ G[:, ir].T)
    m = round(dt / drive.h)
    if abs(m * drive.h - dt) > 1e-9 * dt:
        raise ValueError(f"the road drive's step {drive.h} s does not divide dt = {dt} s")
    inc = drive.increments[: n_steps * m].reshape(n_steps, m, -1)
    if m == 1:
        return np.asarray(inc[:, 0])
    import scipy.linalg as sla

    E = sla.expm(vehicle.A * drive.h)
    total = inc[:, 0]
    for i in range(1, m):
        total = total @ E.T + inc[:, i]
    return np.asarray(total)


def sensor_noise(ctrl: ControllerDesign, noise: Mapping[str, Array] | None, n_steps: int) -> Array:
    """The noise on a controller's sensors: unit noise per sensor name times its std.

    Parameters
    ----------
    ctrl : ControllerDesign
        The controller (its sensors and their noise std).
    noise : mapping of str to array, or None
        Unit noise per sensor name, shape (n_steps,) (None: zeros).
    n_steps : int
        Number of steps.

    Returns
    -------
    array, shape (n_steps, n_sensors)
        The noise in the sensors' units.
    """
    kf = ctrl.kalman
    return add_sensor_noise(np.zeros((n_steps, 0 if kf is None else len(kf.sensors))), ctrl, noise)


def add_sensor_noise(d: Array, ctrl: ControllerDesign, noise: Mapping[str, Array] | None) -> Array:
    """Add the noise on the controller's sensors to `d`, in place.

    Parameters
    ----------
    d : array, shape (n_steps, n_sensors)
        Noise-free measurements.
    ctrl : ControllerDesign
        The controller (its sensors and their noise std).
    noise : mapping of str to array, or None
        Unit noise per sensor name, shape (n_steps,) (None: nothing added).

    Returns
    -------
    array, shape (n_steps, n_sensors)
        `d` itself, with the noise added.
    """
    kf = ctrl.kalman
    if kf is None or noise is None:
        return d
    for j, (s, sd) in enumerate(zip(kf.sensors, kf.noise_std, strict=True)):
        d[:, j] += sd * noise[s][: d.shape[0]]
    return d


def static_state(vehicle: StateSpace, r0: Array) -> Array:
    """Equilibrium `x = -A^-1 Br r0` of the vehicle resting on road heights `r0`.

    Parameters
    ----------
    vehicle : StateSpace
        The vehicle (inputs forces + road heights).
    r0 : array, shape (n_roads,)
        Road heights under the tyres [m].

    Returns
    -------
    array, shape (n,)
        The static state.
    """
    Br = vehicle.B[:, vehicle.input_index(vehicle.roads)]
    return np.asarray(-np.linalg.solve(vehicle.A, Br @ r0), dtype=float)


def n_counts(n_corners: int) -> int:
    """Rows of the kernel's event counts: saturated actuator-steps, covariance repairs, then per corner bump-stop
    contacts, lift-offs and airborne time (in substeps).
    """
    return 2 + 3 * n_corners


def plant_road(plant: NonlinearPlant, road: WheelInputs, dt: float) -> tuple[Array, Array, Array, Array]:
    """The road as the plant's substeps receive it.

    Returns
    -------
    r0s : array, shape (n_steps, m, n_roads)
        Road heights at each substep's start [m].
    r1s : array, shape (n_steps, m, n_roads)
        Road heights at each substep's end [m].
    inc_sub : array, shape (n_steps, m, n_p)
        Exact increment of the plant state per substep.
    inc_full : array, shape (n_steps, n_p)
        The same over the whole control step.
    """
    m = plant.substeps
    r = road.r
    n_steps = r.shape[0]
    n_p = plant.n_p
    nc = plant.n_corners
    if road.drive is None:
        Gr = plant.G1[:, nc : 2 * nc]
        r0s = np.repeat(r[:, None, :], m, axis=1)
        one = r @ Gr.T
        inc_sub = np.repeat(one[:, None, :], m, axis=1)
        Esum = sum(np.linalg.matrix_power(plant.E, i) for i in range(m))
        return r0s, r0s, inc_sub, one @ np.asarray(Esum).T
    drive = road.drive
    if abs(drive.h * m - dt) > 1e-9 * dt:
        raise ValueError(f"the road drive's step {drive.h} s is not dt / substeps = {dt / m} s")
    sub = road.at_roads(drive.front, drive.rear, drive.front_right, drive.rear_right)
    idx = np.arange(n_steps)[:, None] * m + np.arange(m)[None, :]
    inc_sub = np.zeros((n_steps, m, n_p))
    k = min(n_p, drive.increments.shape[1])  # a drive through the lagged truth has zero actuator columns
    inc_sub[:, :, :k] = drive.increments[idx][:, :, :k]
    total = inc_sub[:, 0]
    for i in range(1, m):
        total = total @ plant.E.T + inc_sub[:, i]
    return sub[idx], sub[idx + 1], inc_sub, total


@dataclass(frozen=True)
class KernelPlant:
    """A truth plant as the compiled kernel takes it (`ridelab.simulation.kernels.loop`), one realisation.

    Parameters
    ----------
    states : tuple of str
        Names of the plant state `p`.
    vehicle : StateSpace
        The outputs' source (its states are the first of `p`).
    r : array, shape (n_steps, n_roads)
        Road samples under the tyres [m].
    lag : bool
        The actuator forces are plant states.
    arrays : PlantArrays
        The plant's matrices and limits.
    inputs : PlantInputs
        The realisation's arrays, batch axis last (`R = 1`).
    nl_rows : callable
        Sensor names to their rows on the nonlinear forces, shape (n, 2 n_corners).
    """

    states: tuple[str, ...]
    vehicle: StateSpace
    r: Array
    lag: bool
    arrays: PlantArrays
    inputs: PlantInputs
    nl_rows: Any


def _c(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=float)


def _one(p0: Array, r: Array, r0s: Array, r1s: Array, inc_sub: Array, inc_full: Array) -> PlantInputs:
    """One realisation's inputs with the batch axis (length 1) last, contiguous."""
    return PlantInputs(*(_c(a)[..., None] for a in (p0, r, r0s, r1s, inc_sub, inc_full)))


def _no_schedule(nx: int, ny: int) -> tuple[Array, Array]:
    return np.zeros((0, nx, ny)), np.zeros((1, nx, nx))


def _linear_arrays(Phi: Array, Gu: Array) -> PlantArrays:
    """The kernel's plant arrays of a linear truth `x[k+1] = Phi x + Gu u + e[k]`: no substeps, no limits (a corner
    per actuator).
    """
    n, nc = Phi.shape[0], Gu.shape[1]
    znl = np.zeros((n, 2 * nc))
    return PlantArrays(
        E=_c(Phi), G1u=_c(Gu), G1n=znl, G2n=znl, E_full=_c(Phi), G1u_full=_c(Gu), substeps=1, force_limit=np.inf,
        lag=False, lag_gamma=0.0, Mnl=np.zeros((2 * nc, n)), travel_limit=np.inf, bump_k=np.zeros(nc), kt=np.zeros(nc),
        static_load=np.zeros(nc), lift_off=False,
    )  # fmt: skip


def linear_kernel_plant(vehicle: StateSpace, road: WheelInputs, dt: float) -> KernelPlant:
    """The linear truth `x[k+1] = Phi x + Gu u + e[k]` for the compiled kernel (exact ZOH step, the road's increment `e`).

    Parameters
    ----------
    vehicle : StateSpace
        The truth vehicle (inputs forces + road heights).
    road : WheelInputs
        The road under the wheels (continuous or held).
    dt : float
        Control step [s].

    Returns
    -------
    KernelPlant
        The plant's arrays and the road's increments per step.
    """
    iu = vehicle.input_index(vehicle.forces)
    Phi, G = zoh(vehicle.A, vehicle.B, dt)
    r = road.r
    e = step_increments(vehicle, road, dt)
    return KernelPlant(
        states=vehicle.states, vehicle=vehicle, r=r, lag=False, arrays=_linear_arrays(Phi, G[:, iu]),
        inputs=_one(static_state(vehicle, r[0]), r, r[:, None, :], r[:, None, :], e[:, None, :], e),
        nl_rows=lambda names: np.zeros((len(names), 2 * len(iu))),
    )  # fmt: skip


def nonlinear_kernel_plant(plant: NonlinearPlant, road: WheelInputs, dt: float) -> KernelPlant:
    """The nonlinear plant (ETD2 substeps, limits) for the compiled kernel.

    Parameters
    ----------
    plant : NonlinearPlant
        From `ridelab.models.nonlinear.nonlinear_plant`.
    road : WheelInputs
        With a drive of step `dt / plant.substeps` (continuous road) or none (held).
    dt : float
        Control step [s].

    Returns
    -------
    KernelPlant
        The plant's arrays and the road's inputs per substep.
    """
    v = plant.vehicle
    r = road.r
    nc = plant.n_corners
    p0 = np.zeros(plant.n_p)
    p0[: len(v.states)] = static_state(v, r[0])
    r0s, r1s, inc_sub, inc_full = plant_road(plant, road, dt)
    G1u, G1n, G2n = plant.G1[:, 0:nc], plant.G1[:, 2 * nc : 4 * nc], plant.G2[:, 2 * nc : 4 * nc]
    E_full = np.linalg.matrix_power(plant.E, plant.substeps)
    G1u_full = sum(np.linalg.matrix_power(plant.E, i) for i in range(plant.substeps)) @ G1u
    Mnl = np.vstack([plant.defl_rows, plant.tyre_rows])
    arrays = PlantArrays(
        E=_c(plant.E), G1u=_c(G1u), G1n=_c(G1n), G2n=_c(G2n), E_full=_c(E_full), G1u_full=_c(G1u_full),
        substeps=plant.substeps, force_limit=float(plant.force_limit),
        lag=plant.lag, lag_gamma=float(plant.lag_gamma), Mnl=_c(Mnl), travel_limit=float(plant.travel_limit),
        bump_k=_c(plant.bump_stiffness), kt=_c(plant.kt), static_load=_c(plant.static_load), lift_off=plant.lift_off,
    )  # fmt: skip
    return KernelPlant(
        states=plant.states, vehicle=v, r=r, lag=plant.lag, arrays=arrays, inputs=_one(p0, r, r0s, r1s, inc_sub, inc_full),
        nl_rows=lambda names: plant.output_nl_rows(list(names)),
    )  # fmt: skip


def steady_filter(kf: KalmanDesign | None, P0: Array) -> tuple[Array, Array, Array, bool]:
    """What the kernel's steady filter needs of `kf`: its gain `L`, `P(k|k)`, `diag(S)` with
    `S = Cy P_ss Cy' + Rv`, and whether the prior `P0` is at the fixed point (None: no filter).
    """
    if kf is None:
        n = P0.shape[0]
        return np.zeros((n, 0)), np.zeros((n, n)), np.zeros(0), False
    P_ss, Pf = kf.P_pred, kf.P_filt
    S_diag = np.einsum("ij,jk,ik->i", kf.Cy, P_ss, kf.Cy) + np.diag(kf.Rv)
    scale = float(np.abs(P_ss).max())
    drift = np.abs(kf.model.Ad @ Pf @ kf.model.Ad.T + kf.model.Qd - P_ss).max()
    steady0 = bool(np.abs(P0 - P_ss).max() <= 1e-9 * scale and drift <= 1e-9 * scale)
    return _c(kf.L), _c(Pf), _c(S_diag), steady0


def controller_arrays(
    kp: KernelPlant,
    c: ControllerDesign,
    noise: Mapping[str, Array] | None,
    faults: FaultSamples | None,
    start: int,
    gate: float = np.inf,
    partial: bool = True,
    ahead: Array | None = None,
) -> ControllerArrays:
    """One realisation's controller arrays on a kernel plant (batch axis of length 1).

    The filter runs from its steady `P(k|k-1)`, or, with time-varying gains
    (`c.schedule`), from its prior `P(0|-1)` (the model's stationary covariance).
    A filter whose model has the actuator is driven by the commands, else by the
    force applied. `ahead` (n_steps,): the road a look-ahead sensor reads [m] (`ridelab.simulation.draws.road_ahead`).
    """
    v = kp.vehicle
    iu = v.input_index(v.forces)
    r = kp.r
    n_steps = r.shape[0]
    n_p = len(kp.states)
    nu = len(iu)
    kind = _KINDS[c.feedback]
    kf = c.kalman
    nx = max(len(c.states), 1)
    nr = r.shape[1]
    Mp, Mr = (state_map(c.states, kp.states, c.road_states, c.preview_states, n_roads=nr) if c.K is not None
              else (np.zeros((1, n_p)), np.zeros((1, nr))))  # fmt: skip
    commanded = not kp.lag or any(s in c.states for s in kp.states[len(v.states) :])
    if kf is not None and kind == ESTIMATED:
        Cs_v, Dsr, Ds_u = sensor_rows(v, kf.sensors)
        ny = len(kf.sensors)
        Cs = np.hstack([Cs_v, np.zeros((ny, n_p - len(v.states)))])
        real = [j for j, s in enumerate(kf.sensors) if s != LOOKAHEAD_SENSOR]
        Ds_nl = np.zeros((ny, 2 * nu))
        Ds_nl[real] = kp.nl_rows([kf.sensors[j] for j in real])
        d = add_sensor_noise(r @ Dsr.T, c, noise)
        if LOOKAHEAD_SENSOR in kf.sensors:  # the road ahead, exogenous (ridelab.simulation.draws.road_ahead)
            if ahead is None:
                raise ValueError(f"controller {c.name!r}: its look-ahead sensor needs the road ahead")
            d[:, kf.sensors.index(LOOKAHEAD_SENSOR)] += ahead
        if faults is not None:
            d = d + faults.additive + faults.corrupt
            missing, stuck_at = faults.missing, faults.stuck_at
        else:
            missing, stuck_at = np.zeros((n_steps, ny), dtype=bool), np.full(ny, n_steps, dtype=np.int64)
        Ad, Bd, Cy, Dy, Qd, Rv, P_ss = kf.model.Ad, kf.model.Bd, kf.Cy, kf.Dy, kf.model.Qd, kf.Rv, kf.P_pred
        if np.any(Rv != np.diag(np.diag(Rv))):  # the kernel updates one row after the other (exact for independent rows)
            raise ValueError(f"controller {c.name!r}: the sensor noises must be independent (a diagonal Rv)")
        if c.schedule is None:
            P0 = P_ss
            L_s, Pp_s = _no_schedule(Ad.shape[0], ny)
        else:  # the time-varying filter from its prior: data independent, computed once (at design time)
            L_s, Pp_s = c.schedule.L, c.schedule.P_pred
            P0 = Pp_s[0]
    else:
        ny = 0
        Cs, Ds_u, Ds_nl, d = np.zeros((0, n_p)), np.zeros((0, nu)), np.zeros((0, 2 * nu)), np.zeros((n_steps, 0))
        missing, stuck_at = np.zeros((n_steps, 0), dtype=bool), np.zeros(0, dtype=np.int64)
        Ad, Bd, Cy, Dy = np.eye(nx), np.zeros((nx, nu)), np.zeros((0, nx)), np.zeros((0, nu))
        Qd, Rv = np.zeros((nx, nx)), np.zeros((0, 0))
        P0 = P_ss = np.eye(nx)
        L_s, Pp_s = _no_schedule(nx, 0)
    K = np.zeros((nu, nx)) if c.K is None else c.K
    L_ss, Pf_ss, S_diag, steady0 = steady_filter(kf if kind == ESTIMATED else None, P0)
    return ControllerArrays(
        K=_c(K), Mp=_c(Mp), Mr=_c(Mr), Cs=_c(Cs), Ds_u=_c(Ds_u), Ds_nl=_c(Ds_nl), d=_c(d)[..., None],
        missing=np.ascontiguousarray(missing, dtype=np.bool_)[..., None],
        stuck_at=np.ascontiguousarray(stuck_at, dtype=np.int64)[..., None],
        Ad=_c(Ad), Bd=_c(Bd), Cy=_c(Cy), Dy=_c(Dy), Qd=_c(Qd), Rv=_c(Rv), P0=_c(P0), P_ss=_c(P_ss),
        L_ss=L_ss, Pf_ss=Pf_ss, S_ss_diag=S_diag, steady0=steady0, L_sched=_c(L_s),
        Pp_sched=_c(Pp_s), xp0=np.zeros((Ad.shape[0], 1)), gate=float(gate), partial=bool(partial),
        commanded=bool(commanded), count_from=int(start), healthy=faults is None and bool(np.isfinite(d).all()),
        Vrel=_c(c.relative_velocity if c.relative_velocity is not None else np.zeros((nu, Mp.shape[0]))),
        c_lo=float(c.damper_range[0]) if c.damper_range else 0.0, c_hi=float(c.damper_range[1]) if c.damper_range else 0.0,
        semi=c.damper_range is not None, mpc=kernel_arrays(c.mpc, Mp.shape[0]),
    )  # fmt: skip


def stack_realisations(
    parts: Sequence[tuple[PlantInputs, ControllerArrays]],
) -> tuple[PlantInputs, ControllerArrays]:
    """Realisations of one plant and controller as one batch.

    `parts`: `(KernelPlant.inputs, ControllerArrays)` per realisation; their per-realisation
    arrays are joined along the batch axis (last), the shared ones taken from the first.
    """
    inputs = PlantInputs(*(np.ascontiguousarray(np.concatenate(a, axis=-1)) for a in zip(*(p[0] for p in parts),
                                                                                            strict=True)))  # fmt: skip
    cs = [p[1] for p in parts]

    def join(f: str) -> Array:
        return np.ascontiguousarray(np.concatenate([getattr(c, f) for c in cs], axis=-1))

    return inputs, cs[0]._replace(
        d=join("d"), missing=join("missing"), stuck_at=join("stuck_at"), xp0=join("xp0"),
        healthy=all(c.healthy for c in cs),
    )  # fmt: skip
