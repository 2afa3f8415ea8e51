"""Closed-loop simulation (docs/explanation/method.md#truth-plant).

The truth plant is advanced exactly over each step with the force held
(zero-order hold) and the road as it is: moving within the step (the
default; its exact contribution `e[k]` comes with the wheel inputs, see
`ridelab.roads.continuous.continuous_wheel_inputs`) or held at its sample values
(`[plant] road_input = "held"`, `e[k] = Gr r[k]`):

```text
x[k+1] = Phi x[k] + Gu u[k] + e[k]
```

and every controller of a run sees the same road and the same sensor noise.
The loop itself is the compiled kernel `ridelab.simulation.kernels.loop` over
plain arrays (all exogenous terms precomputed), one realisation
(`run_controller`) or a batch (`run_arrays` on
`stack_realisations`, `linear_batch`), a chunk per core.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.control.kalman import GainSchedule, KalmanDesign
from ridelab.models.design import state_map
from ridelab.models.nonlinear import NonlinearPlant
from ridelab.models.statespace import Array, StateSpace
from ridelab.mpc.problem import kernel_arrays
from ridelab.roads.inputs import WheelInputs
from ridelab.simulation.arrays import (
    _KINDS,
    ESTIMATED,
    KernelPlant,
    _c,
    _linear_arrays,
    _no_schedule,
    controller_arrays,
    linear_kernel_plant,
    n_counts,
    nonlinear_kernel_plant,
    steady_filter,
)
from ridelab.simulation.faults import FaultSamples
from ridelab.simulation.kernels.records import QP_ROWS, QP_STATS, ControllerArrays, PlantArrays, PlantInputs, PlantRecords

__all__ = [
    "simulate",
    "Trajectory",
    "Events",
    "simulate_plant",
    "run_batch",
]


def linear_batch(
    Phi: Array,
    Gu: Array,
    p0: Array,
    inc: Array,
    K: Array,
    Cs: Array,
    Ds_u: Array,
    d: Array,
    kf: KalmanDesign,
    xp0: Array,
    schedule: GainSchedule | None = None,
    out: tuple[Array, Array, Array] | None = None,
) -> tuple[Array, Array, Array]:
    """Independent realisations of an LQG loop on a linear truth, batched in the compiled kernel (a chunk per core).

    Truth `s[k+1] = Phi s[k] + Gu u[k] + inc[k]`, sensors `y = Cs s + Ds_u u[k-1] + d[k]`,
    `u[k] = -K x(k|k)` from the filter `kf` started at `x(0|-1) = xp0`: with its steady gain, or
    the time-varying gains of `schedule` first (shared by every realisation: healthy sensors).
    `ridelab.simulation.kernels.loop` with the batch axis innermost (last), no limits, no faults.

    Parameters
    ----------
    Phi : (ns, ns); Gu : (ns, n_forces); p0 : (ns, R) — initial truth states
    inc : (n, ns, R)
        Exogenous increment of the truth per step.
    K : (n_forces, nx)
        Gain on the estimate.
    Cs : (m, ns); Ds_u : (m, n_forces); d : (n, m, R) — sensor rows, force feed-through, additive part
    kf : KalmanDesign; xp0 : (nx, R)
    schedule : GainSchedule or None
        The time-varying filter (`ridelab.control.kalman.gain_schedule`).
    out : (S, XF, NU) or None
        Arrays of the returned shapes to write into (a caller running many batches saves the first touch of fresh
        memory, about a third of a batch's time here); None: new arrays.

    Returns
    -------
    S : (n, ns, R); XF : (n, nx, R) — x(k|k); NU : (n, m, R) — innovations (the forces are `-K XF`: not kept)
    """
    n, ns, R = inc.shape
    nx = kf.model.Ad.shape[0]
    m = Cs.shape[0]
    P0 = kf.P_pred
    if schedule is None:
        L_s, Pp_s = _no_schedule(nx, m)
    else:
        L_s, Pp_s = schedule.L, schedule.P_pred
        P0 = Pp_s[0]
    nu = Gu.shape[1]
    zr = np.zeros((n, nu, R))  # never read: no limits, no state feedback (calloc: untouched pages cost nothing)
    plant = _linear_arrays(Phi, Gu)
    inputs = PlantInputs(p0=_c(p0), r=zr, r0s=zr[:, None], r1s=zr[:, None], inc_sub=_c(inc)[:, None], inc_full=_c(inc))
    L_ss, Pf_ss, S_diag, steady0 = steady_filter(kf, P0)
    ctrl = ControllerArrays(
        K=_c(K), Mp=np.zeros((1, ns)), Mr=np.zeros((1, nu)), Cs=_c(Cs), Ds_u=_c(Ds_u), Ds_nl=np.zeros((m, 2 * nu)), d=_c(d),
        missing=np.zeros((n, m, R), dtype=np.bool_), stuck_at=np.full((m, R), n, dtype=np.int64), Ad=_c(kf.model.Ad),
        Bd=_c(kf.model.Bd), Cy=_c(kf.Cy), Dy=_c(kf.Dy), Qd=_c(kf.model.Qd), Rv=_c(kf.Rv), P0=_c(P0), P_ss=_c(kf.P_pred),
        L_ss=L_ss, Pf_ss=Pf_ss, S_ss_diag=S_diag, steady0=steady0,
        L_sched=_c(L_s), Pp_sched=_c(Pp_s), xp0=_c(xp0), gate=np.inf, partial=True, commanded=True, count_from=0,
        healthy=bool(np.isfinite(d).all()), Vrel=np.zeros((nu, 1)), c_lo=0.0, c_hi=0.0, semi=False,
        mpc=kernel_arrays(None, nx),
    )  # fmt: skip
    shapes = ((n, ns, R), (n, nx, R), (n, m, R))
    if out is not None and any(a.shape != s or a.dtype != np.float64 or not a.flags.c_contiguous
                               for a, s in zip(out, shapes, strict=True)):  # fmt: skip
        raise ValueError(f"out must be C-contiguous float arrays of shapes {shapes}")
    S, XF, NU = out if out is not None else tuple(np.empty(s) for s in shapes)
    outputs = PlantRecords(Pst=S, F_rec=np.zeros((0, nu, R)), XF=XF, used=np.zeros((0, m, R), dtype=np.bool_),
                           counts=np.zeros((n_counts(nu), R)), NU=NU)  # fmt: skip
    run_batch(ESTIMATED, plant, inputs, ctrl, outputs)
    return S, XF, NU


def run_batch(feedback: int, plant: PlantArrays, inputs: PlantInputs, ctrl: ControllerArrays,
              outputs: PlantRecords) -> None:  # fmt: skip
    """Run the loop over a batch (batch axis last), one chunk of realisations per core.

    The fixed recursion (`ridelab.simulation.kernels.linear.linear_steps`) runs where the loop is one from its first step,
    else the general `ridelab.simulation.kernels.loop` and, from the step it becomes one, the fixed recursion. The
    kernels release the GIL; each thread writes its own columns of `outputs`.

    Parameters
    ----------
    feedback : int
        How the law is fed: `OPEN_LOOP`, `FULL_STATE` or `ESTIMATED`.
    plant : PlantArrays
        The truth plant's arrays.
    inputs : PlantInputs
        Road, noise and fault inputs of every realisation (batch axis last).
    ctrl : ControllerArrays
        The controller's arrays.
    outputs : PlantRecords
        Preallocated records, written in place.
    """
    R = inputs.p0.shape[-1]
    n_workers = max(1, min(R // 8 if R >= 16 else 1, os.cpu_count() or 1))
    bounds = np.linspace(0, R, n_workers + 1).round().astype(int)
    from ridelab.compiled import run_compiled
    from ridelab.simulation.kernels.linear import linear_steps  # (numba imported on first use)

    fixed = _fixed_recursion(feedback, plant, inputs, ctrl)
    if not fixed:
        from ridelab.simulation.kernels.loop import plant_loop

        callees = loop_callees(feedback, plant, inputs, ctrl, outputs)
    n_steps = inputs.r.shape[0]
    # the fixed recursion: the whole record (the law's schedule), or the general loop's steady tail (no schedule)
    linear = _linear_records(feedback, plant, inputs, ctrl, ctrl.L_sched if fixed else ctrl.L_sched[:0])
    if fixed:
        outputs.counts[:] = 0.0  # (no events on this loop)

    def chunk(lo: int, hi: int) -> None:
        if fixed:  # from t_0: the plant's and the filter's start, no force before t_0 (copies: updated in place)
            k, p, xp, u = 0, inputs.p0[:, lo:hi].copy(), ctrl.xp0[:, lo:hi].copy(), np.zeros((ctrl.K.shape[0], hi - lo))
        else:  # the general loop until it is the fixed recursion (if it ever is)
            k, p, xp, u = run_compiled(plant_loop, [feedback, plant, inputs, ctrl, int(lo), int(hi), outputs,
                                                    solver_buffers(ctrl), *callees])  # fmt: skip
        if k < n_steps:
            run_compiled(linear_steps, [int(k), *linear, outputs, int(lo), p, xp, u])

    pairs = [(int(a), int(b)) for a, b in itertools.pairwise(bounds)]
    if len(pairs) == 1:
        chunk(*pairs[0])
        return
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        list(pool.map(lambda ab: chunk(*ab), pairs))


def solver_buffers(ctrl: ControllerArrays) -> tuple[Array, ...]:
    """The QP solver's work buffers for one call of the general loop (each thread its own): numpy arrays as
    `ridelab.mpc.solver.solver_work` makes them.

    Parameters
    ----------
    ctrl : ControllerArrays
        The controller's arrays (its QP's sizes; an empty QP: empty buffers).

    Returns
    -------
    tuple of array
        The buffers, as `ridelab.mpc.solver.solve_compiled` takes them.
    """
    from ridelab.mpc.solver import solver_work

    q = ctrl.mpc
    nw = q.lo.shape[0] + q.c_lo.shape[0]
    return tuple(solver_work.py_func(nw, q.c_lo.shape[0], nw + q.d_hi.shape[0]))


def loop_callees(feedback: int, plant: PlantArrays, inputs: PlantInputs, ctrl: ControllerArrays,
                 outputs: PlantRecords) -> list[Any]:
    """The parts `ridelab.simulation.kernels.loop` calls through pointers, for this loop: the QP's step and its
    solver, the filters' step (sensors, gate, update), their own covariance update and prediction, and the limits'
    substeps (`ridelab.compiled.Callee`s), each compiled apart from the loop and only for a loop that calls it (else
    an empty function of the same signature).

    Parameters
    ----------
    feedback : int
        How the law is fed: `OPEN_LOOP`, `FULL_STATE` or `ESTIMATED`.
    plant : PlantArrays
        The truth plant's arrays.
    inputs : PlantInputs
        Road, noise and fault inputs (batch axis last).
    ctrl : ControllerArrays
        The controller's arrays.
    outputs : PlantRecords
        The records the loop writes.

    Returns
    -------
    list of Callee
        The loop's last six arguments.
    """
    from ridelab.compiled import Callee
    from ridelab.simulation.kernels.covariance import kernel_own
    from ridelab.simulation.kernels.estimate import kernel_estimate
    from ridelab.simulation.kernels.limits import kernel_substeps
    from ridelab.simulation.kernels.predictive import kernel_solver, kernel_step

    estimating = feedback == ESTIMATED
    update, predict = kernel_own(ctrl, estimating)
    estimate = kernel_estimate(plant, inputs, ctrl, outputs.counts, estimating)
    return [Callee(*kernel_step(ctrl.mpc, outputs.qp)), Callee(*kernel_solver(ctrl.mpc)), Callee(*estimate),
            Callee(*update), Callee(*predict),
            Callee(*kernel_substeps(plant, inputs, outputs.counts))]  # fmt: skip


def _fixed_recursion(feedback: int, plant: PlantArrays, inputs: PlantInputs, c: ControllerArrays) -> bool:
    """Whether the loop is its fixed recursion from the first step (`ridelab.simulation.kernels.linear.linear_steps` runs it
    all): a linear, limit-free plant, healthy sensors, no gate, a linear law, a filter on its steady gain (from the
    steady prior) or on a schedule as long as the record; else the general kernel runs it.
    """
    if plant.lag or np.isfinite(plant.force_limit) or np.isfinite(plant.travel_limit) or plant.lift_off:
        return False
    if not c.healthy or c.gate != np.inf or c.semi or c.mpc.on:
        return False
    n_s = c.L_sched.shape[0]
    if feedback == ESTIMATED:
        return c.Cy.shape[0] > 0 and ((n_s == 0 and c.steady0) or (n_s >= inputs.r.shape[0] and not c.steady0))
    return True


def _linear_records(
    feedback: int, plant: PlantArrays, inputs: PlantInputs, c: ControllerArrays, L_sched: Array
) -> tuple[Any, Any, Any]:
    """The plant, law and inputs of `ridelab.simulation.kernels.linear.linear_steps` from the general kernel's records, with
    the gain schedule `L_sched` (n_s, nx, ny).
    """
    from ridelab.simulation.kernels.linear import LinearLaw, LinearPlant, LoopInputs

    law = LinearLaw(feedback=int(feedback), K=c.K, Mp=c.Mp, Mr=c.Mr, Cs=c.Cs, Ds_u=c.Ds_u, Cy=c.Cy, Dy=c.Dy, L_ss=c.L_ss,
                    L_sched=L_sched, Ad=c.Ad, Bd=c.Bd)  # fmt: skip
    return (LinearPlant(E=plant.E_full, G=plant.G1u_full), law,
            LoopInputs(p0=inputs.p0, xp0=c.xp0, r=inputs.r, d=c.d, inc=inputs.inc_full))  # fmt: skip


@dataclass(frozen=True)
class Trajectory:
    """One controller's run.

    Parameters
    ----------
    controller : str
        The controller's name.
    t : array, shape (n_steps,)
        The sample times [s].
    x : array, shape (n_steps, n_states)
        Truth states (vehicle, and actuator forces if lagged).
    u : array, shape (n_steps, n_forces)
        Forces [N].
    r : array, shape (n_steps, n_roads)
        Road heights under the tyres [m].
    signals : dict of str to array, shape (n_steps,)
        Named outputs.
    x_est : array, shape (n_steps, n_design_states) or None
        Filtered estimate (lqg).
    states : tuple of str
        Truth state names.
    """

    controller: str
    t: Array
    x: Array
    u: Array
    r: Array
    signals: dict[str, Array]
    x_est: Array | None
    states: tuple[str, ...]

    def design_state(self, names: tuple[str, ...], road_states: tuple[str, ...], unmapped: tuple[str, ...] = ()) -> Array:
        """The true value of named design states (truth states or the road heights `road_states`, in road-input
        order; zero for the `unmapped`), shape (n_steps, len(names)).
        """
        M, N = state_map(names, self.states, road_states, unmapped, n_roads=self.r.shape[1])
        return np.asarray(self.x @ M.T + self.r @ N.T)


def _outputs(Cz: Array, Dzu: Array, Dzr: Array, X: Array, U: Array, r: Array) -> Array:
    """The recorded outputs `z = Cz x + Dzu u + Dzr r`, one contiguous row per signal, shape (n_signals, n_steps)."""
    Z = Cz @ X.T
    Z += Dzu @ U.T
    Z += Dzr @ r.T
    return Z


def simulate(
    vehicle: StateSpace,
    road: WheelInputs,
    dt: float,
    controllers: Sequence[ControllerDesign],
    noise: Mapping[str, Array] | None,
    signals: Sequence[str],
    ahead: Mapping[str, Array] | None = None,
) -> dict[str, Trajectory]:
    """Simulate every controller on the same road and sensor noise (linear plant, healthy sensors).

    The compiled kernel (`ridelab.simulation.kernels.loop`) on the exact ZOH
    step of the linear truth, no limits, no gating.

    Parameters
    ----------
    vehicle : StateSpace
        Truth model, inputs forces + road heights.
    road : WheelInputs
        Road under each axle at `t_k = k dt` (with its `ridelab.roads.inputs.RoadDrive`
        for the continuous road; without, the road is held over each step).
    dt : float
        Sample period [s].
    controllers : sequence of ControllerDesign
        The controllers to run (`Design.controllers`), each on the same road and noise.
    noise : mapping of sensor name to array, shape (n_steps,), or None
        Unit-variance noise per sensor; each controller scales it by its sensors' std.
    signals : sequence of str
        Vehicle outputs to record.
    ahead : mapping of controller name to array, shape (n_steps,), or None
        The road a look-ahead sensor reads.

    Returns
    -------
    dict of str to Trajectory
        Each controller's run, by its name.
    """
    iu = vehicle.input_index(vehicle.forces)
    ir = vehicle.input_index(vehicle.roads)
    r = road.r
    kp = linear_kernel_plant(vehicle, road, dt)
    iy = vehicle.output_index(signals)
    Cz, Dzu, Dzr = vehicle.C[iy], vehicle.D[np.ix_(iy, iu)], vehicle.D[np.ix_(iy, ir)]
    out: dict[str, Trajectory] = {}
    for c in controllers:
        S, U, XF, _, _ = run_controller(kp, c, noise, None, 0, ahead=None if ahead is None else ahead.get(c.name))
        Z = _outputs(Cz, Dzu, Dzr, S, U, r)
        out[c.name] = Trajectory(
            controller=c.name,
            t=road.t,
            x=S,
            u=U,
            r=r,
            signals={name: Z[j] for j, name in enumerate(signals)},
            x_est=XF if c.feedback == "estimate" else None,
            states=vehicle.states,
        )
    return out


@dataclass(frozen=True)
class Events:
    """Limit and estimator events of one run, counted after `discard`.

    Parameters
    ----------
    saturation_pct : float
        Share of actuator-time at the force limit [%].
    bump_stop_contacts : int
        Entries into bump-stop contact (every corner).
    lift_off_events : int
        Tyre lift-offs (every corner).
    airborne_s : float
        Time with a tyre in the air, summed over the corners [s].
    covariance_repairs : int
        Steps whose `P(k|k)` had to be repaired.
    rejected_pct : float
        Share of sensor samples kept out of the update [%] (lqg).
    per_corner : dict
        The counts per corner (`bump_stop_contacts_<corner>`, `lift_off_events_<corner>`,
        `airborne_s_<corner>`; the half car's corners are its axles). `metrics.json` has them under
        `events.per_corner` and, as before, `events.per_axle` (docs/reference/outputs.md: nothing renamed).
    qp : dict or None
        A predictive law's solves (`qp_events`; `metrics.json` has them beside the rest).
    """

    saturation_pct: float
    bump_stop_contacts: int
    lift_off_events: int
    airborne_s: float
    covariance_repairs: int
    rejected_pct: float | None
    per_corner: dict[str, float]
    qp: dict[str, float] | None = None

    def as_dict(self) -> dict[str, float | int | dict[str, float]]:
        """`metrics.json` form (`controllers.<c>.events`)."""
        d: dict[str, float | int | dict[str, float]] = {
            "saturation_pct": self.saturation_pct,
            "bump_stop_contacts": self.bump_stop_contacts,
            "lift_off_events": self.lift_off_events,
            "airborne_s": self.airborne_s,
            "covariance_repairs": self.covariance_repairs,
            "per_corner": self.per_corner,
            "per_axle": self.per_corner,  # (the first name, kept: the half car's corners are its axles)
        }
        if self.qp is not None:
            d.update(self.qp)
        return d


def qp_events(stats: Array, n_counted: int) -> dict[str, float]:
    """A predictive law's events from the kernel's `qp` record (`ridelab.simulation.kernels.records.QP_ROWS`) over
    `n_counted` samples: `constraint_active_pct` (samples whose moves a constraint shaped [%]),
    `qp_solves_pct` (samples that needed the QP, not the unconstrained minimiser [%]), `qp_iterations_mean` (active-set
    iterations per QP solved), `qp_not_converged` (solves that reached an iteration cap) and `qp_kkt_worst` (the
    worst relative KKT residual of any solve).
    """
    s = dict(zip(QP_ROWS, (float(v) for v in stats), strict=True))
    return {
        "constraint_active_pct": 100.0 * s["active_samples"] / n_counted,
        "qp_solves_pct": 100.0 * s["qp_solves"] / n_counted,
        "qp_iterations_mean": s["inner_iterations"] / s["qp_solves"] if s["qp_solves"] else 0.0,
        "qp_not_converged": s["not_converged"],
        "qp_kkt_worst": s["kkt_worst"],
    }


def run_controller(
    kp: KernelPlant,
    c: ControllerDesign,
    noise: Mapping[str, Array] | None,
    faults: FaultSamples | None,
    start: int,
    gate: float = np.inf,
    partial: bool = True,
    ahead: Array | None = None,
) -> tuple[Array, Array, Array, Array, Array]:
    """One controller on a kernel plant: `(p, F, x(k|k), rows used, event counts)`.

    See `ridelab.simulation.kernels.loop` and `controller_arrays`.
    """
    rec = controller_records(kp, c, noise, faults, start, gate, partial, ahead)
    return rec.Pst, rec.F_rec, rec.XF, rec.used, rec.counts


def controller_records(
    kp: KernelPlant,
    c: ControllerDesign,
    noise: Mapping[str, Array] | None,
    faults: FaultSamples | None,
    start: int,
    gate: float = np.inf,
    partial: bool = True,
    ahead: Array | None = None,
) -> PlantRecords:
    """`run_controller`'s records, the batch axis dropped (no innovations; `qp`: a predictive law's solves)."""
    ctrl = controller_arrays(kp, c, noise, faults, start, gate, partial, ahead)
    records = run_arrays(_KINDS[c.feedback], kp.arrays, kp.inputs, ctrl, innovations=False)
    return PlantRecords(*(o[..., 0] for o in records))


def run_arrays(
    feedback: int, plant: PlantArrays, inputs: PlantInputs, ctrl: ControllerArrays, innovations: bool = True
) -> PlantRecords:
    """The records of a batch (batch axis last): `(p, F, x(k|k), rows used, counts, innovations)`.

    `innovations=False` keeps no innovations (an empty record: less memory to touch).
    """
    n_steps, R = inputs.r.shape[0], inputs.p0.shape[-1]
    n_p, nx, ny, n_f = inputs.p0.shape[0], ctrl.Ad.shape[0], ctrl.Cy.shape[0], ctrl.K.shape[0]
    nc = plant.Mnl.shape[0] // 2  # (2 n_c, n_p): a corner's deflection and wheel rows
    outputs = PlantRecords(
        Pst=np.empty((n_steps, n_p, R)), F_rec=np.empty((n_steps, n_f, R)), XF=np.zeros((n_steps, nx, R)),
        used=np.zeros((n_steps, ny, R), dtype=np.bool_), counts=np.zeros((n_counts(nc), R)),
        NU=np.zeros((n_steps if innovations else 0, ny, R)), qp=np.zeros((QP_STATS if ctrl.mpc.on else 0, R)),
    )  # fmt: skip
    run_batch(feedback, plant, inputs, ctrl, outputs)
    return outputs


def simulate_plant(
    plant: NonlinearPlant,
    road: WheelInputs,
    dt: float,
    controllers: Sequence[ControllerDesign],
    noise: Mapping[str, Array] | None,
    faults: Mapping[str, FaultSamples] | None,
    signals: Sequence[str],
    start: int,
    gate: float = np.inf,
    partial: bool = True,
    ahead: Mapping[str, Array] | None = None,
) -> dict[str, tuple[Trajectory, Events]]:
    """Simulate every controller on the nonlinear plant (and/or with sensor faults).

    Parameters
    ----------
    plant : NonlinearPlant
        From `ridelab.models.nonlinear.nonlinear_plant`.
    road : WheelInputs
        With a drive of step `dt / plant.substeps` (continuous road) or none (held).
    dt : float
        Control step [s].
    controllers : sequence of ControllerDesign
        The designs to run, each on the same road and noise.
    noise : mapping of str to array, or None
        Unit noise per sensor name, shape (n_steps,) (None: noise-free sensors).
    faults : mapping of str to FaultSamples, or None
        Per controller name, the faults on its sensors (None: healthy sensors).
    signals : sequence of str
        Outputs to record.
    start : int
        First step of the event counts (after discard).
    gate : float
        Innovation gate on `nu_j^2 / S_jj` (inf: no gating).
    partial : bool
        Update with the rows present (else skip the update when any is missing).
    ahead : mapping of str to array, or None
        Per controller name, the road a look-ahead sensor reads, shape (n_steps,).

    Returns
    -------
    dict of str to tuple of (Trajectory, Events)
        Per controller name, its trajectory and its events.
    """
    v = plant.vehicle
    iu, ir = v.input_index(v.forces), v.input_index(v.roads)
    r = road.r
    n_steps = r.shape[0]
    kp = nonlinear_kernel_plant(plant, road, dt)
    iy = v.output_index(signals)
    Cz, Dzu, Dzr = v.C[iy], v.D[np.ix_(iy, iu)], v.D[np.ix_(iy, ir)]
    Dnl = plant.output_nl_rows(list(signals))
    names = [c.name for c in plant.car.corners]
    nc, nv = len(names), len(v.states)
    out: dict[str, tuple[Trajectory, Events]] = {}
    n_counted = max(1, n_steps - start)
    for c in controllers:
        fs = None if faults is None else faults.get(c.name)
        rec = controller_records(kp, c, noise, fs, start, gate, partial, None if ahead is None else ahead.get(c.name))
        Pst, F, XF, used, counts = rec.Pst, rec.F_rec, rec.XF, rec.used, rec.counts
        f = plant.nl_forces(Pst, r)
        Z = _outputs(Cz, Dzu, Dzr, Pst[:, :nv], F, r)
        Z += Dnl @ f.T
        est = c.feedback == "estimate"
        tr = Trajectory(
            controller=c.name, t=road.t, x=Pst, u=F, r=r, signals={name: Z[j] for j, name in enumerate(signals)},
            x_est=XF if est else None, states=plant.states,
        )  # fmt: skip
        rejected = float(100.0 * (1.0 - used[start:].mean())) if est and used.shape[1] else None
        contacts, lifts, air = counts[2 : 2 + nc], counts[2 + nc : 2 + 2 * nc], counts[2 + 2 * nc : 2 + 3 * nc] * dt
        per_corner = {
            **{f"bump_stop_contacts_{a}": float(x) for a, x in zip(names, contacts, strict=True)},
            **{f"lift_off_events_{a}": float(x) for a, x in zip(names, lifts, strict=True)},
            **{f"airborne_s_{a}": float(x) for a, x in zip(names, air, strict=True)},
        }
        ev = Events(
            saturation_pct=float(100.0 * counts[0] / (len(iu) * n_counted)),
            bump_stop_contacts=int(contacts.sum()),
            lift_off_events=int(lifts.sum()),
            airborne_s=float(air.sum()),
            covariance_repairs=int(counts[1]),
            rejected_pct=rejected,
            per_corner=per_corner,
            qp=qp_events(rec.qp, n_counted) if rec.qp.size else None,
        )
        out[c.name] = (tr, ev)
    return out
