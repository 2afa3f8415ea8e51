"""Ride metrics from simulated time histories (docs/explanation/method.md#truth-plant).

RMS values are taken over the samples at `t >= discard`; the change of a
controller against passive on the same road is `100 (rms / rms_passive - 1)`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ridelab.control.kalman import KalmanDesign
from ridelab.models.statespace import Array, StateSpace
from ridelab.models.vehicle import Corner
from ridelab.simulation.loop import Trajectory

__all__ = [
    "rms", "rms_table", "change_pct", "estimation_errors", "estimation_errors_predicted", "road_holding",
    "working_space", "worst_dlc", "welch_psd", "strict_json",
]


def first_index(dt: float, discard: float) -> int:
    """Index of the first sample with `t_k = k dt >= discard`."""
    return int(np.ceil(discard / dt - 1e-9))


def rms(x: Array, start: int = 0) -> float:
    """Root mean square of `x[start:]` along axis 0 (about zero, not the mean).

    Parameters
    ----------
    x : array, shape (n_steps, ...)
        A record [its unit].
    start : int
        The first sample counted (after the discard).

    Returns
    -------
    float
        The RMS [the record's unit].
    """
    return float(np.sqrt(np.mean(np.square(x[start:]))))


def rms_table(tr: Trajectory, start: int, signals: Sequence[str]) -> dict[str, float]:
    """RMS of each named signal from `start` on.

    Parameters
    ----------
    tr : Trajectory
        A recorded run.
    start : int
        First sample of the statistics (after the discard).
    signals : sequence of str
        The outputs to evaluate.

    Returns
    -------
    dict of str to float
        RMS per signal [signal units].
    """
    return {s: rms(tr.signals[s], start) for s in signals}


def change_pct(rms_c: Mapping[str, float], rms_passive: Mapping[str, float], signals: Sequence[str]) -> dict[str, float]:
    """Change `100 (rms / rms_passive - 1)` [%] of each signal.

    NaN (`null` in `metrics.json`) where the passive RMS is zero (a full car's roll on identical tracks: there is
    no change to speak of).

    Parameters
    ----------
    rms_c : mapping of str to float
        A controller's RMS per signal.
    rms_passive : mapping of str to float
        The passive suspension's RMS per signal.
    signals : sequence of str
        The signals compared.

    Returns
    -------
    dict of str to float
        The change per signal [%].
    """
    return {s: 100.0 * (rms_c[s] / rms_passive[s] - 1.0) if rms_passive[s] > 0 else float("nan") for s in signals}


def estimation_errors_predicted(
    kf: KalmanDesign, design: StateSpace, accelerations: Mapping[str, str], P_filt: Array | None = None
) -> dict[str, float]:
    """The filter's predicted std of each design state and acceleration (no simulation).

    Parameters
    ----------
    kf : KalmanDesign
        The filter.
    design : StateSpace
        The design model (for the acceleration rows).
    accelerations : mapping of str to str
        The vehicle's acceleration estimates by name, to the output they equal.
    P_filt : array, shape (n, n), optional
        Covariance to use (default the steady filtered one).

    Returns
    -------
    dict of str to float
        Predicted std per state and acceleration [state units].
    """
    P = kf.P_filt if P_filt is None else P_filt
    # (a state known exactly, e.g. a modelled actuator force, has P_jj = 0 up to rounding: -3e-30 is 0)
    std = {s: float(np.sqrt(max(P[j, j], 0.0))) for j, s in enumerate(design.states)}
    Ca = design.C[design.output_index(list(accelerations.values()))]
    Pa = Ca @ P @ Ca.T
    for j, name in enumerate(accelerations):
        std[name] = float(np.sqrt(max(Pa[j, j], 0.0)))
    return std


def estimation_errors(
    tr: Trajectory,
    kf: KalmanDesign,
    design: StateSpace,
    accelerations: Mapping[str, str],
    start: int,
    P_filt: Array | None = None,
) -> dict[str, dict[str, float]]:
    """RMS estimation error of each design state and acceleration beside its predicted std.

    The accelerations (the vehicle's, e.g. `ddzuf, ddzur, ddzs, ddphi`) are computed from the
    estimated state with the design model's output rows
    (`a = Ca xa + Da u`; the force term cancels in the error).

    Parameters
    ----------
    tr : Trajectory
        An `lqg` run (`x_est` set).
    kf : KalmanDesign
        The filter that produced the estimates.
    design : StateSpace
        The design model (for the acceleration rows).
    accelerations : mapping of str to str
        Acceleration estimates by name, to the output they equal.
    start : int
        First sample of the statistics.
    P_filt : array, shape (n, n), optional
        Covariance to compare with (default the steady one).

    Returns
    -------
    dict
        `{"rms_error": {name: value}, "predicted_std": {name: value}}`.
    """
    if tr.x_est is None:
        raise ValueError("the trajectory has no estimate")
    preview = kf.model.preview_states  # (a preview model's delay states have no truth: not compared)
    err = tr.x_est - tr.design_state(design.states, kf.model.road_states, preview)
    rms_err = {s: rms(err[:, j], start) for j, s in enumerate(design.states) if s not in preview}
    std = estimation_errors_predicted(kf, design, accelerations, P_filt)
    if not preview:  # an acceleration's error needs the error of every state it depends on
        acc_err = err @ design.C[design.output_index(list(accelerations.values()))].T
        for j, name in enumerate(accelerations):
            rms_err[name] = rms(acc_err[:, j], start)
    else:
        std = {k: v for k, v in std.items() if k in rms_err}
    return {"rms_error": rms_err, "predicted_std": std}


def road_holding(corners: Sequence[Corner], rms_tyre: Mapping[str, float]) -> dict[str, float]:
    """Dynamic load coefficient and implied lift-off probability per wheel station.

    `DLC = RMS(F_dyn) / F_static` with `F_dyn = kt (q - zu)`; for a Gaussian
    response the share of time the tyre would need to pull on the road is
    `P(F_dyn < -F_static) = Phi(-1/DLC)`.

    Parameters
    ----------
    corners : sequence of Corner
        The vehicle's wheel stations (their tyre stiffness and static load).
    rms_tyre : mapping
        RMS tyre deflection [m] by each corner's tyre output.

    Returns
    -------
    dict of str to float
        `dlc_<corner>` [-], `lift_off_probability_<corner>` [-], `static_load_<corner>` [N].
    """
    dlc = {c.name: c.tyre_stiffness * rms_tyre[c.tyre] / c.static_load for c in corners}
    return {
        **{f"dlc_{k}": v for k, v in dlc.items()},
        **{f"lift_off_probability_{k}": _normal_cdf(-1.0 / v) if v > 0 else 0.0 for k, v in dlc.items()},
        **{f"static_load_{c.name}": c.static_load for c in corners},
    }


def worst_dlc(corners: Sequence[Corner], rms_tyre: Mapping[str, float]) -> float:
    """The largest dynamic load coefficient of the wheel stations (see `road_holding`).

    Parameters
    ----------
    corners : sequence of Corner
        The vehicle's wheel stations.
    rms_tyre : mapping of str to float
        RMS tyre deflection [m] by each corner's tyre output.

    Returns
    -------
    float
        The worst DLC [-].
    """
    return max(c.tyre_stiffness * rms_tyre[c.tyre] / c.static_load for c in corners)


def _normal_cdf(x: float) -> float:
    """Standard normal distribution function `Phi(x) = erfc(-x / sqrt 2) / 2` (no scipy.stats import: ~0.6 s)."""
    import math

    return 0.5 * math.erfc(-x / math.sqrt(2.0))


def working_space(
    corners: Sequence[Corner], rms_susp: Mapping[str, float], peaks: Mapping[str, float] | None = None
) -> dict[str, float]:
    """Suspension working space per wheel station: 3 sigma of the deflection and, from a record, the peak.

    Parameters
    ----------
    corners : sequence of Corner
        The vehicle's wheel stations.
    rms_susp : mapping of str to float
        RMS suspension deflection [m] by each corner's suspension output.
    peaks : mapping of str to float, optional
        Peak deflection [m] by the same outputs (from a record).

    Returns
    -------
    dict of str to float
        `three_sigma_<corner>` and `peak_<corner>` [m].
    """
    out = {f"three_sigma_{c.name}": 3.0 * rms_susp[c.suspension] for c in corners}
    if peaks is not None:
        out.update({f"peak_{c.name}": peaks[c.suspension] for c in corners})
    return out


def strict_json(obj: Any) -> Any:
    """A JSON-ready copy with no `NaN`/`Infinity`: non-finite floats become `None`.

    An infinite value (a margin without a crossing) is flagged by a sibling
    key `"<key>_infinite": true` (for a list holding one, on the list's key).

    Parameters
    ----------
    obj : object
        Nested dicts, lists, tuples, numbers, numpy scalars and arrays, strings.

    Returns
    -------
    object
        The same structure of plain Python values, safe for `json.dumps(..., allow_nan=False)`.
    """
    if isinstance(obj, dict):
        out: dict[str, Any] = {}
        for k, v in obj.items():
            if (isinstance(v, float) and np.isinf(v)) or (
                isinstance(v, list) and any(isinstance(x, float) and np.isinf(x) for x in v)
            ):
                out[f"{k}_infinite"] = True
            out[k] = strict_json(v)
        return out
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def welch_psd(x: Array, dt: float, segment_s: float) -> tuple[Array, Array]:
    """One-sided PSD estimate by Welch's method: Hann segments overlapping by half, averaged periodograms.

    No detrending. `G(f_j) = 2 dt / (sum w^2) * mean_s |sum_k w_k x_{s,k} e^{-2 pi i j k / N}|^2` (the ends
    `j = 0` and, for an even `N`, `j = N/2` not doubled); Welch, IEEE Trans. Audio Electroacoust. 15(2), 1967.
    The same estimate as `scipy.signal.welch(x, fs=1/dt, nperseg=N, detrend=False)` (tested), without loading
    scipy.signal (~0.5 s).

    Parameters
    ----------
    x : array, shape (n,)
        Signal [unit].
    dt : float
        Sample period [s].
    segment_s : float
        Segment length [s] (at most the record).

    Returns
    -------
    f : array, shape (N // 2 + 1,)
        Frequencies [Hz].
    G : array, shape (N // 2 + 1,)
        PSD [unit^2/Hz].
    """
    x = np.asarray(x, dtype=float)
    N = min(x.size, round(segment_s / dt))
    step = N - N // 2  # overlap N // 2 samples
    starts = np.arange(0, x.size - N + 1, step)
    w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(N) / N)  # periodic Hann (scipy's "hann" for spectra)
    segments = x[starts[:, None] + np.arange(N)[None, :]] * w
    P = np.mean(np.abs(np.fft.rfft(segments, axis=1)) ** 2, axis=0) * (2.0 * dt / np.sum(w * w))
    P[0] *= 0.5
    if N % 2 == 0:
        P[-1] *= 0.5
    return np.fft.rfftfreq(N, dt), P
