"""A log at a varying speed (docs/how-to/recorded-data.md): the estimator's model per step at the step's speed, and the
dense time-varying Kalman filter and Rauch–Tung–Striebel smoother over it.

The road is a process in distance; over step `k` the front axle covers `ds_k = h (v_k + v_k+1) / 2` (the speed column
straight between its samples, exact for a speed that is), so the step's model is `ridelab.recorded.model.log_model`
at `u_k = ds_k / h` — the OU road at that speed over the distance the step covers. Where the vehicle stands (`u_k`
below `STOP_MPS`) the road input is frozen: the model at speed 0 (the road neither moves nor gathers noise). So far a
vehicle without a rear axle (the quarter car): a delay line by distance is not built yet.

For each step `k` with its model `(F_k, Q_k)`, the Joseph-form filter and the RTS smoother

```text
x(k|k) = x(k|k-1) + K nu,   P(k|k) = (I - K H) P(k|k-1) (I - K H)' + K R K',   K = P H' S^-1
x(k+1|k) = F_k x(k|k) + G_k u_k,   P(k+1|k) = F_k P(k|k) F_k' + Q_k
x(k|N) = x(k|k) + J (x(k+1|N) - x(k+1|k)),   J = P(k|k) F_k' P(k+1|k)^-1
```

(R. E. Kalman 1960; H. E. Rauch, F. Tung, C. T. Striebel, AIAA J. 3(8), 1965), the stationary prior at the first
step's speed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.recorded.estimation import Estimate
from ridelab.recorded.logs import Log
from ridelab.recorded.model import LogModel, log_model

__all__ = [
    "STOP_MPS",
    "fit_varying_level",
    "models_at_level",
    "step_models",
    "step_speeds",
    "varying_estimate",
]

#: Below this speed [m/s] the vehicle stands: the road input is frozen and the profile has no samples.
STOP_MPS = 0.5


def step_speeds(log: Log) -> Array:
    """Each step's speed `u_k = (v_k + v_k+1) / 2`, 0 where below `STOP_MPS`.

    Parameters
    ----------
    log : Log
        The samples (its `speed_series`, else its constant speed).

    Returns
    -------
    array, shape (n_samples - 1,)
        The speeds [m/s].
    """
    if log.speed_series is None:
        return np.full(log.n - 1, log.speed)
    v = np.asarray(log.speed_series, dtype=float)
    u = 0.5 * (v[1:] + v[:-1])
    return np.where(u < STOP_MPS, 0.0, u)


def step_models(vehicle: Any, road: Any, log: Log, sensors: tuple[str, ...], noise_std: list[float],
                offset_std: dict[str, float] | None) -> tuple[LogModel, list[tuple[Array, Array, Array]], Array]:  # fmt: skip
    """The first step's model and each distinct step speed's transition, with each step's index into them.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle that drove the log (no rear axle, so far).
    road : RoadSpec
        The road level and cut-off.
    log : Log
        The samples and their speed.
    sensors : tuple of str
        The sensors the filter uses.
    noise_std : list of float
        Their white-noise std [SI].
    offset_std : dict or None
        Prior std of each sensor's offset [SI].

    Returns
    -------
    model : LogModel
        At the first step's speed: its prior, sensors, noise and reported rows.
    mats : list of (F, G, Q)
        Each distinct speed's transition (n, n), force input (n, n_forces) and noise (n, n).
    index : array of int, shape (n_samples - 1,)
        Each step's entry of `mats`.

    Raises
    ------
    ScenarioError
        A vehicle with a rear axle (its road delayed by distance is not built yet).
    """
    series = np.asarray(log.speed_series if log.speed_series is not None else [log.speed])
    if vehicle.length > 0:
        raise ScenarioError("log.speed", f"{3.6 * float(series.min()):g}-{3.6 * float(series.max()):g} km/h",
                            f"a speed constant within 2 % for a vehicle with a rear axle (a varying speed's delay line "
                            f"by distance is not built yet; the {vehicle.kind} car has a wheelbase)")  # fmt: skip
    u = step_speeds(log)
    speeds, index = np.unique(u, return_inverse=True)
    first = log_model(vehicle, road, float(max(u[0], STOP_MPS)), log.period, sensors, noise_std, offset_std)
    mats = []
    for sp in speeds:
        m = log_model(vehicle, road, float(sp), log.period, sensors, noise_std, offset_std, prior=False)
        mats.append(m.dense_transition())
    return first, mats, np.asarray(index).ravel()


def varying_estimate(model: LogModel, mats: list[tuple[Array, Array, Array]], index: Array, log: Log,
                     keep: bool = True) -> Estimate:  # fmt: skip
    """The time-varying filter and (with `keep`) smoother over `log` (module docstring).

    Parameters
    ----------
    model : LogModel
        The first step's model: its prior, sensors, noise and reported rows.
    mats : list of (F, G, Q)
        Each distinct step speed's transition (n, n), force input (n, n_forces) and noise (n, n).
    index : array of int, shape (n_samples - 1,)
        Each step's entry of `mats`.
    log : Log
        The samples.
    keep : bool
        Smooth and keep the filtered and smoothed rows (else the innovations and the likelihood only).

    Returns
    -------
    Estimate
        As `ridelab.recorded.estimation.estimate`.
    """
    from ridelab.compiled import run_compiled
    from ridelab.recorded.kernels import tv_forward

    c = np.ascontiguousarray
    Y = c(np.column_stack([log.sensors[s] for s in model.sensors]), dtype=float)
    U = c(log.forces, dtype=float)
    n_steps, m = Y.shape
    n = model.n
    E, Edu = model.report, model.report_du
    nis, dof = np.zeros(n_steps), np.zeros(n_steps, dtype=np.int64)
    innov, istd = np.empty((n_steps, m)), np.empty((n_steps, m))
    rows = n_steps if keep else 0
    XP, XF = np.empty((rows, n)), np.empty((rows, n))
    PP, PF = np.empty((rows, n, n)), np.empty((rows, n, n))
    Fs, Gs, Qs = (c(np.array([mt[i] for mt in mats]), dtype=float) for i in range(3))
    ll = run_compiled(tv_forward, [Fs, Gs, Qs, c(index, dtype=np.int64), c(model.P0), c(model.H), c(model.Du),
                                   c(model.R), Y, U, bool(keep), nis, dof, innov, istd, XP, PP, XF, PF])  # fmt: skip
    if not keep:
        e = np.zeros((0, E.shape[0]))
        return Estimate(names=model.report_names, filtered=e, filtered_std=e, smoothed=e, smoothed_std=e,
                        road=np.zeros((0, 0)), road_std=np.zeros((0, 0)), innovations=innov, innovation_std=istd,
                        nis=nis, dof=dof, log_likelihood=float(ll))  # fmt: skip
    xs, Ps = XF[-1], PF[-1]
    XS, PS = [xs], [Ps]
    for k in range(n_steps - 2, -1, -1):
        F = mats[index[k]][0]
        J = np.linalg.lstsq(PP[k + 1].T, (PF[k] @ F.T).T, rcond=None)[0].T  # P(k|k) F' P(k+1|k)^-1 (least squares: robust)
        xs = XF[k] + J @ (xs - XP[k + 1])
        Ps = PF[k] + J @ (Ps - PP[k + 1]) @ J.T
        XS.append(xs)
        PS.append(Ps)
    XS.reverse()
    PS.reverse()
    du = np.vstack([np.zeros((1, U.shape[1])), U[:-1]]) @ Edu.T
    f_mean = XF @ E.T + du
    f_var = np.einsum("ij,kjl,il->ki", E, PF, E)
    s_mean = np.array(XS) @ E.T + du
    s_var = np.einsum("ij,kjl,il->ki", E, np.array(PS), E)
    roads = list(model.road_report)
    return Estimate(
        names=model.report_names, filtered=f_mean, filtered_std=np.sqrt(np.maximum(f_var, 0.0)), smoothed=s_mean,
        smoothed_std=np.sqrt(np.maximum(s_var, 0.0)), road=s_mean[:, roads],
        road_std=np.sqrt(np.maximum(s_var[:, roads], 0.0)), innovations=innov, innovation_std=istd, nis=nis, dof=dof,
        log_likelihood=float(ll),
    )  # fmt: skip


def models_at_level(model: LogModel, mats: list[tuple[Array, Array, Array]],
              gq_n0: float) -> tuple[LogModel, list[tuple[Array, Array, Array]]]:  # fmt: skip
    """The models at road level `gq_n0` [m^3]: the process noise and the dynamic prior scale with it.

    Parameters
    ----------
    model : LogModel
        The first step's model.
    mats : list of (F, G, Q)
        Each distinct step speed's transition, force input and noise.
    gq_n0 : float
        The road level [m^3].

    Returns
    -------
    tuple of (LogModel, list of (F, G, Q))
        Both at `gq_n0`.
    """
    k = gq_n0 / model.gq_n0
    return model.at_level(gq_n0), [(F, G, Q * k) for F, G, Q in mats]


def fit_varying_level(model: LogModel, mats: list[tuple[Array, Array, Array]], index: Array, log: Log,
                      bounds: tuple[float, float] = (1e-7, 1.0)) -> Any:  # fmt: skip
    """`Gq(n0)` maximising the log's likelihood under the per-step models, with its 95 % interval.

    `ridelab.recorded.estimation.fit_road_level`'s search and interval.

    Parameters
    ----------
    model : LogModel
        The first step's model.
    mats : list of (F, G, Q)
        Each distinct step speed's transition, force input and noise (at `model`'s level).
    index : array of int, shape (n_samples - 1,)
        Each step's entry of `mats`.
    log : Log
        The samples.
    bounds : tuple of float
        The search interval of `Gq(n0)` [m^3].

    Returns
    -------
    RoadLevel
        The estimate, its interval and class.
    """
    from ridelab.recorded.estimation import fit_level

    def ll(gq_n0: float) -> float:
        m, ms = models_at_level(model, mats, gq_n0)
        return varying_estimate(m, ms, index, log, keep=False).log_likelihood

    return fit_level(ll, model.gq_n0, bounds)
