"""Deployable controllers: a designed estimating controller as data (JSON, MATLAB .mat) and as dependency-free C99.

The timing contract (docs/explanation/method.md#kalman-filter, the compiled kernel's,
`ridelab.simulation.kernels.loop`), at every sample `t_k`:

```text
sample   y[k] (NaN: a missing sample)
update   nu = y - Cy x(k|k-1) - Dy u[k-1];  rows used: finite, and nu_j^2 <= gate S_jj (gating);
         all used and the filter steady: x(k|k) = x(k|k-1) + L nu (the steady gain);
         else its own covariance recursion: the used rows one scalar row after the other in Joseph form
         (from P(k|k-1) = P_ss when it leaves the steady state), without partial updates none when a row is missing
compute  u[k] = clip(-K x(k|k), +-force_limit)
hold     u[k] over [t_k, t_k + dt)
predict  x(k+1|k) = Ad x(k|k) + Bd u[k];  P(k+1|k) = Ad P(k|k) Ad' + Qd, back to the steady gain when within
         1e-9 max|P_ss| of P_ss
```

The C code (`ridelab.outputs.c_export.c_source`) does exactly this with fixed-size arrays (no allocation, no library but libm).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.models.vehicle import signal_unit
from ridelab.mpc.problem import MpcProblem
from ridelab.outputs.c_export import TIMING, _ident, c_source

__all__ = [
    "ExportedController",
    "exported",
    "controller_export",
    "write_export",
    "write_mat",
    "RecordedRun",
    "recorded_run",
]

#: Export formats of `ridelab export`.
FORMATS = ("json", "mat", "c")


@dataclass(frozen=True)
class ExportedController:
    """A discrete estimating controller, all a target needs to run it.

    Parameters
    ----------
    name : str
        The controller's name in the scenario.
    kind : str
        Its kind (`lqg`, `dlqg`, `preview_lqg`, `mpc`, ...).
    dt : float
        Sample period [s].
    Ad : array, shape (n, n)
        The filter's discrete design model (forces held).
    Bd : array, shape (n, m)
        Its force columns.
    Cy : array, shape (p, n)
        Sensor rows.
    Dy : array, shape (p, m)
        Sensor force feed-through.
    L : array, shape (n, p)
        The steady filter gain.
    K : array, shape (m, n)
        The state-feedback gain [N per state unit].
    Qd : array, shape (n, n)
        Process noise per sample.
    Rv : array, shape (p,)
        Sensor noise variance per sample (diagonal).
    P_ss : array, shape (n, n)
        Steady `P(k|k-1)`.
    P0 : array, shape (n, n)
        The prior `P(0|-1)` (`P_ss`: steady from the start).
    states : tuple of str
        The design states.
    sensors : tuple of str
        The sensors, in the order of `y`.
    forces : tuple of str
        The forces, in the order of `u`.
    sensor_units : tuple of str
        Each sensor's SI unit.
    gate : float
        Innovation gate on `nu_j^2 / S_jj` (inf: none).
    partial : bool
        Update with the rows present.
    force_limit : float
        [N] (inf: none).
    mpc : MpcProblem or None
        A predictive law's QP (`ridelab.mpc`): `u[k]` its first move at `x(k|k)` (then clipped to
        `force_limit`) instead of `-K x(k|k)`.
    """

    name: str
    kind: str
    dt: float
    Ad: Array
    Bd: Array
    Cy: Array
    Dy: Array
    L: Array
    K: Array
    Qd: Array
    Rv: Array
    P_ss: Array
    P0: Array
    states: tuple[str, ...]
    sensors: tuple[str, ...]
    forces: tuple[str, ...]
    sensor_units: tuple[str, ...]
    gate: float
    partial: bool
    force_limit: float
    mpc: MpcProblem | None = None

    def as_dict(self) -> dict[str, Any]:
        """The JSON form (matrices as nested lists; an infinite gate or limit as `null` with a flag)."""
        out: dict[str, Any] = {
            "name": self.name, "kind": self.kind, "dt_s": self.dt, "states": list(self.states),
            "sensors": list(self.sensors), "sensor_units": list(self.sensor_units), "forces": list(self.forces),
            "force_unit": "N", "timing": TIMING,
            **{k: np.asarray(getattr(self, k)).tolist() for k in ("Ad", "Bd", "Cy", "Dy", "L", "K", "Qd", "Rv", "P_ss",
                                                                    "P0")},
            "gate": self.gate, "partial_updates": self.partial, "force_limit_N": self.force_limit,
        }  # fmt: skip
        if self.mpc is not None:
            q = self.mpc
            out["mpc"] = {
                "horizon_steps": q.horizon, "rows_per_step": q.rows_per_step, "soft_rows": list(q.labels),
                "knots_steps": list(q.knots),
                "objective": "1/2 z'Hz + (F x)'z + sum 1/2 rho e^2, e the excess of A_soft z + B_soft x beyond "
                             "[c_lo, c_hi]; lo <= z <= hi; |z[:n_forces] - u_prev| <= force_rate_step_N; "
                             "|z[rate_plus] - z[rate_minus]| <= rate_bound_N; u = z[:n_forces] (z the free moves at "
                             "knots_steps, the moves linear between them)",
                "force_rate_step_N": float(q.rate_step) if np.isfinite(q.rate_step) else None,
                "rate_plus": q.d_plus.tolist(), "rate_minus": q.d_minus.tolist(), "rate_bound_N": q.d_hi.tolist(),
                **{k: np.asarray(getattr(q, k)).tolist() for k in ("H", "F", "lo", "hi", "A_soft", "B_soft", "c_lo", "c_hi",
                                                                    "rho")},
            }  # fmt: skip
        return out




def exported(ctrl: ControllerDesign, dt: float, gate: float, partial: bool, force_limit: float) -> ExportedController:
    """The deployable form of an estimating controller (`feedback == "estimate"`).

    Parameters
    ----------
    ctrl : ControllerDesign
        The controller (with a filter).
    dt : float
        Sample period [s].
    gate : float
        Innovation gate (inf: none).
    partial : bool
        Update with the rows present.
    force_limit : float
        [N] (inf: none).

    Returns
    -------
    ExportedController
        Its matrices and names.

    Raises
    ------
    ScenarioError
        For a controller without a filter (nothing to deploy on sensors: its law needs the true state).
    """
    kf = ctrl.kalman
    if ctrl.feedback != "estimate" or kf is None or ctrl.K is None:
        raise ScenarioError("--controller", ctrl.name, "an estimating controller (kind lqg, dlqg, preview_lqg or mpc on "
                            "the estimate): the others feed back the true state")  # fmt: skip
    P0 = kf.P_pred if ctrl.schedule is None else ctrl.schedule.P_pred[0]
    return ExportedController(
        name=ctrl.name, kind=ctrl.kind, dt=dt, Ad=kf.model.Ad, Bd=kf.model.Bd, Cy=kf.Cy, Dy=kf.Dy, L=kf.L, K=ctrl.K,
        Qd=kf.model.Qd, Rv=np.diag(kf.Rv).copy(), P_ss=kf.P_pred, P0=P0, states=tuple(kf.model.states),
        sensors=tuple(kf.sensors), forces=tuple(kf.model.inputs), sensor_units=tuple(signal_unit(s) for s in kf.sensors),
        gate=float(gate), partial=bool(partial), force_limit=float(force_limit),
        mpc=ctrl.mpc if ctrl.constrained else None,
    )  # fmt: skip


def write_mat(e: ExportedController, path: str) -> None:
    """Write a MATLAB `.mat` file (`scipy.io.savemat`): every matrix by its name, the names as cell arrays.

    Parameters
    ----------
    e : ExportedController
        The controller.
    path : str
        The file to write.
    """
    import scipy.io

    data: dict[str, Any] = {k: np.atleast_2d(np.asarray(getattr(e, k), dtype=float)) for k in
                            ("Ad", "Bd", "Cy", "Dy", "L", "K", "Qd", "P_ss", "P0")}  # fmt: skip
    data["Rv"] = np.asarray(e.Rv, dtype=float)[:, None]
    data.update({"dt": e.dt, "gate": e.gate, "partial_updates": float(e.partial), "force_limit": e.force_limit,
                 "states": np.array(e.states, dtype=object), "sensors": np.array(e.sensors, dtype=object),
                 "forces": np.array(e.forces, dtype=object), "timing": TIMING, "name": e.name})  # fmt: skip
    scipy.io.savemat(path, data)


def controller_export(d: Any, name: str) -> ExportedController:
    """The deployable form of the scenario's controller `name`.

    Its gate, partial updates and force limit come from the scenario.

    Parameters
    ----------
    d : Design
        The scenario's design (`ridelab.control.scenario.design`).
    name : str
        A listed estimating controller.

    Returns
    -------
    ExportedController
        Its matrices and names.
    """
    if name not in d.controllers:
        raise ScenarioError("--controller", name, f"a controller of the scenario: {', '.join(d.controllers)}")
    sc = d.scenario
    kal = sc.kalman_for(name)
    limit = sc.plant.force_limit if sc.plant.model == "nonlinear" and sc.plant.force_limit is not None else float("inf")
    return exported(d.controllers[name], d.dt, kal.gate(), kal.partial_updates, limit)


def write_export(e: ExportedController, fmt: str, folder: Any) -> list[Any]:
    """Write `e` in `fmt` (`FORMATS`) into `folder`.

    Parameters
    ----------
    e : ExportedController
        The controller.
    fmt : str
        `"json"`, `"mat"` or `"c"`.
    folder : path-like
        The output folder (created).

    Returns
    -------
    list of Path
        The files written.
    """
    import json
    from pathlib import Path

    from ridelab.simulation.metrics import strict_json

    out = Path(folder)
    c = _ident(e.name)
    if fmt == "json":
        path = out / f"ridelab_{c}.json"
        path.write_text(json.dumps(strict_json(e.as_dict()), indent=1, allow_nan=False) + "\n", encoding="utf-8")
        return [path]
    if fmt == "mat":
        path = out / f"ridelab_{c}.mat"
        write_mat(e, str(path))
        return [path]
    if fmt == "c":
        header, source = c_source(e)
        h, s = out / f"ridelab_{c}.h", out / f"ridelab_{c}.c"
        h.write_text(header, encoding="utf-8")
        s.write_text(source, encoding="utf-8")
        return [h, s]
    raise ScenarioError("--format", fmt, f"one of {', '.join(FORMATS)}")


@dataclass(frozen=True)
class RecordedRun:
    """What an exported controller sees and does on a recorded run of the compiled loop, to check a deployment with.

    Parameters
    ----------
    y : ndarray, shape (n_steps, n_sensors)
        The sensor samples at each `t_k`, in the export's sensor order and units (NaN where a sample is missing).
    u : ndarray, shape (n_steps, n_forces)
        The forces the controller commanded from them [N].
    """

    y: Array
    u: Array


def recorded_run(d: Any, name: str, n_steps: int, seed: int, faults: Any = None) -> RecordedRun:
    """The sensor samples and forces of a controller on a recorded run, to check an exported controller with.

    Controller `name` on `n_steps` of the scenario's road, run through the compiled kernel on the linear truth: fed `y`
    one sample after the other, an exported controller (`c_source`) must give `u`.

    Parameters
    ----------
    d : Design
        The scenario's design (`ridelab.control.scenario.design`).
    name : str
        An estimating controller of it.
    n_steps : int
        Samples to record.
    seed : int
        The seed of the road and of the sensor noise (two child streams).
    faults : FaultSamples or None
        Sensor faults on the run (`ridelab.simulation.faults.draw_faults`), or None.

    Returns
    -------
    RecordedRun
        The samples `y` and the forces `u`.
    """
    from ridelab.simulation.arrays import controller_arrays, linear_kernel_plant
    from ridelab.simulation.draws import unit_noise, wheel_road
    from ridelab.simulation.loop import run_controller

    e = controller_export(d, name)
    road_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)
    road = wheel_road(d, np.random.default_rng(road_seq), n_steps)
    kp = linear_kernel_plant(d.truth, road, d.dt)
    c = d.controllers[name]
    noise = unit_noise(np.random.default_rng(noise_seq), n_steps, sensors=d.vehicle.sensors)
    S, F, _, _, _ = run_controller(kp, c, noise, faults, 0, e.gate, e.partial)
    arr = controller_arrays(kp, c, noise, faults, 0, e.gate, e.partial)
    F_prev = np.vstack([np.zeros((1, F.shape[1])), F[:-1]])  # (the sensors see the force held since t_{k-1})
    y = S @ arr.Cs.T + F_prev @ arr.Ds_u.T + arr.d[..., 0]
    y[arr.missing[..., 0]] = np.nan
    return RecordedRun(y=y, u=F)
