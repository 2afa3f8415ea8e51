"""Identification: the vehicle from its own logs (docs/how-to/identification.md) — maximum likelihood over free scenario
keys: a frequency-domain search (`ridelab.recorded.likelihood`) for the start, then the exact time-domain likelihood
of the logs as they are (`ridelab.recorded.timedomain`), with standard errors from its observed information; an
identifiability check and cross-validation (`identify`, `identify_scenario`), and the identified scenario as TOML.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.recorded.likelihood import (
    _FREE_FORMS,
    Likelihood,
    SpectraPair,
    bounds_of,
    canonical_key,
    spectra_pairs,
    spectral_nis,
    value_of,
)
from ridelab.recorded.logs import Log
from ridelab.recorded.model import log_model
from ridelab.recorded.spectra import COARSE_SEGMENTS_S, MIN_SEGMENT_S, core_spectrum, log_spectra
from ridelab.scenario.schema import Scenario

__all__ = [
    "Identified",
    "identify",
    "identify_scenario",
    "identified_toml",
]
#: An eigenvalue of the Fisher information below this fraction of the largest: a direction the logs cannot see.
IDENTIFIABLE_RTOL = 1e-10
#: The search's iteration limit and the largest change of any `log theta` in one iteration.
MAX_ITERATIONS = 60
MAX_LOG_STEP = 0.7
#: Convergence: the Newton decrement `g' F^-1 g` (the likelihood still to gain, x2) below this.
DECREMENT_TOL = 1e-6
#: The likelihoods: of the estimate and its information, and of the search's start (`identified.json`'s `method`).
WHITTLE = "debiased Whittle on Hann-tapered half-overlapping segments (even bins)"
EXACT = ("exact time-domain (the fast exact filter's innovations, gaps as they are; BHHH steps from the debiased "
         "Whittle estimate; observed information by second differences)")  # fmt: skip


# --- identifiability ------------------------------------------------------------------------------------------------


def unidentifiable(F: Array, keys: Sequence[str]) -> str | None:
    """The combination of `keys` the Fisher information `F` cannot see, or None: the eigenvector of an eigenvalue
    below `IDENTIFIABLE_RTOL` of the largest, as its keys with components above 0.1 of its largest.
    """
    w, V = np.linalg.eigh(0.5 * (F + F.T))
    if w[-1] <= 0:
        return " ".join(keys)
    if w[0] > IDENTIFIABLE_RTOL * w[-1]:
        return None
    v = V[:, 0] / V[np.argmax(np.abs(V[:, 0])), 0]
    return " ".join(k if abs(c - 1) < 0.05 else f"{k} (x{c:.2g})" for k, c in zip(keys, v, strict=True) if abs(c) > 0.1)


def _refusal(keys: Sequence[str], combo: str) -> ScenarioError:
    parts = combo.split()
    plain = [p for p in parts if p.startswith(("vehicle.", "road.", "kalman."))]
    if len(plain) == 1:
        what = f"{plain[0]} changes nothing the logs measure: fix it (or log the sensor it belongs to)"
    else:
        what = (f"scaling {combo} together changes nothing the logs measure: fix one of them (a weighed mass, a "
                "measured spring) or give logs with the actuator forces")  # fmt: skip
    return ScenarioError("--free", ",".join(keys), what)


@dataclass(frozen=True)
class Identified:
    """An identification (docs/how-to/identification.md).

    Parameters
    ----------
    keys : tuple of str
        The free keys.
    values : array, shape (n_keys,)
        The estimate [SI].
    log_std : array, shape (n_keys,)
        The standard error of `log theta` (the exact likelihood's inverse observed information).
    start : array, shape (n_keys,)
        The search's start [SI].
    correlation : array, shape (n_keys, n_keys)
        The estimates' correlation matrix [-].
    log_likelihood : float
        At the estimate.
    iterations : int
        The search's iterations.
    converged : bool
        Whether the search met its tolerance.
    message : str
        The search's closing message.
    n_samples : int
        The logs' samples (time points).
    kappa : float
        The variance factor applied to the inverse observed information: 1 (the exact likelihood needs no sandwich;
        the spectral start's taper factor is `ridelab.recorded.spectra.Taper.kappa`).
    segment_s : float
        The first log's segment length [s].
    offsets : dict of str to (float, float)
        Each sensor's offset [SI] and its std (mean over every log).
    validation : list of dict
        Per log: its file, its spectral NIS under the fit on all logs and (two logs or more) under the fit on the
        others, with the 95 % band.
    scenario : Scenario
        The scenario with the estimates.
    spectra : tuple of SpectraPair
        Per log, the measured and the identified model's sensor PSD (the figure's).
    """

    keys: tuple[str, ...]
    values: Array
    log_std: Array
    start: Array
    correlation: Array
    log_likelihood: float
    iterations: int
    converged: bool
    message: str
    n_samples: int
    kappa: float
    segment_s: float
    offsets: dict[str, tuple[float, float]]
    validation: list[dict[str, Any]]
    scenario: Scenario
    spectra: tuple[SpectraPair, ...]

    def ci95(self) -> Array:
        """`exp(log theta +- 1.96 se)` [SI], shape (n_keys, 2)."""
        return np.column_stack([self.values * np.exp(-1.96 * self.log_std), self.values * np.exp(1.96 * self.log_std)])

    def document(self) -> dict[str, Any]:
        """`identified.json` (docs/how-to/identification.md; every value in the key's SI unit, `std` the value times the
        log's).
        """
        ci = self.ci95()
        return {
            "parameters": {k: {"value": float(v), "std": float(v * s), "ci95": [float(a), float(b)], "start": float(s0)}
                           for k, v, s, (a, b), s0 in zip(self.keys, self.values, self.log_std, ci, self.start, strict=True)},
            "correlation": {k: dict(zip(self.keys, map(float, row), strict=True))
                            for k, row in zip(self.keys, self.correlation, strict=True)},
            "log_likelihood": float(self.log_likelihood),
            "n_samples": int(self.n_samples),
            "iterations": int(self.iterations),
            "converged": bool(self.converged),
            "message": self.message,
            "validation": self.validation,
            "offsets": {s: {"value": float(v), "std": float(e)} for s, (v, e) in self.offsets.items()},
            "method": {"likelihood": EXACT, "start": WHITTLE, "segment_s": float(self.segment_s),
                       "kappa": float(self.kappa)},
        }  # fmt: skip


Progress = Callable[[int, float], None]


def _search(lik: Likelihood, z0: Array, lo: Array, hi: Array, progress: Progress | None,
            done: int = 0) -> tuple[Array, int, bool, str]:  # fmt: skip
    """Levenberg-Marquardt on Fisher scoring in `z` within `[lo, hi]`: `z <- z + (F + lam diag F)^-1 g`
    (each component at most `MAX_LOG_STEP`, clipped to the bounds); `lam` down 3x after a step that raises
    the likelihood, up 4x (same point) after one that does not. `done`: iterations counted before (progress).
    """
    z = z0.copy()
    ll, g, F = lik.derivatives(z)
    lam = 1e-3
    for it in range(1, MAX_ITERATIONS + 1):
        free = ~(((z <= lo + 1e-12) & (g < 0)) | ((z >= hi - 1e-12) & (g > 0)))
        if not free.any():
            return z, it - 1, True, "converged (every key on its bound)"
        Ff, gf = F[np.ix_(free, free)], g[free]
        decrement = float(gf @ np.linalg.solve(Ff, gf))
        if decrement < DECREMENT_TOL:
            return z, it - 1, True, "converged (the likelihood left to gain below 1e-6)"
        while True:
            step = np.zeros_like(z)
            step[free] = np.linalg.solve(Ff + lam * np.diag(np.diag(Ff)), gf)
            big = np.abs(step).max()
            if big > MAX_LOG_STEP:
                step *= MAX_LOG_STEP / big
            z_new = np.clip(z + step, lo, hi)
            ll_new = lik(z_new)
            if ll_new > ll:
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
            if lam > 1e8:
                return z, it, False, "no step raised the likelihood (a rough or flat likelihood near the estimate)"
        z = z_new
        if progress is not None:
            progress(done + it, ll_new)
        ll, g, F = lik.derivatives(z)
    return z, MAX_ITERATIONS, False, f"the iteration limit ({MAX_ITERATIONS}) reached"


def _log_spectral_fit(lik: Likelihood, z0: Array, lo: Array, hi: Array) -> Array:
    """The search's start: least squares of the log auto-spectra, `sum_(k, a) (log I_k,aa(z) - log Abar_k,aa)^2`
    with `Abar` the segments' mean periodogram (scipy's trust-region reflective within the bounds). Far from the
    estimate the likelihood (an Itakura-Saito divergence of the periodogram from the model) is ruled by the
    frequencies the model misses most, and scoring from a start several times off crawls or strays; the log
    spectral distance moves misplaced resonances smoothly.
    """
    from scipy.optimize import least_squares

    pairs = spectra_pairs(lik, z0)  # (the measured PSD does not depend on z for a passive log)
    target = [np.log(p.measured) for p in pairs]

    def residuals(z: Array) -> Array:
        return np.concatenate([(np.log(p.model) - t).ravel()
                               for p, t in zip(spectra_pairs(lik, z), target, strict=True)])  # fmt: skip

    return np.asarray(least_squares(residuals, np.clip(z0, lo, hi), bounds=(lo, hi), x_scale=1.0, diff_step=1e-4,
                                    max_nfev=50 * z0.size).x)  # fmt: skip


def identify(sc: Scenario, keys: Sequence[str], logs: Sequence[Log], progress: Progress | None = None,
             validate: bool = True) -> Identified:  # fmt: skip
    """Maximum likelihood of `logs` over the free `keys` (module docstring), searched in `log theta`.

    The search stays within `bounds_of` from the scenario's values.

    Parameters
    ----------
    sc : Scenario
        The vehicle, road and sensors (fixed keys) and the starts.
    keys : sequence of str
        `vehicle.<key>`, `road.gq_n0`, `kalman.noise_std.<sensor>`.
    logs : sequence of Log
        At any periods and speeds (the sensors `[kalman] sensors`).
    progress : callable or None
        Called with `(iteration, log-likelihood)` after every iteration.
    validate : bool
        With two logs or more, refit on all but each (cross-validation).

    Returns
    -------
    Identified
        The estimate, its standard errors and correlation, the validation and the identified scenario.

    Raises
    ------
    ScenarioError
        A key that is not free-able, a repeated key, a log without a complete segment, or a free set the logs cannot
        determine (the Fisher information's rank at the start, before any search; naming the combination).
    """
    keys = tuple(canonical_key(sc, k) for k in keys)
    if not keys:
        raise ScenarioError("--free", "", f"at least one key: {_FREE_FORMS}")
    if len(set(keys)) != len(keys):
        raise ScenarioError("--free", ",".join(keys), "each key once")
    if not logs:
        raise ScenarioError("log.file", None, "at least one log to identify from")
    start = np.array([value_of(sc, k) for k in keys])
    if np.any(start <= 0):
        bad = keys[int(np.argmax(start <= 0))]
        raise ScenarioError("--free", bad, f"a positive start (the search is on log {bad}): set it in the scenario")
    sensors = tuple(sc.kalman.sensors)
    data = [log_spectra(lg, sensors, min_segment_s=MIN_SEGMENT_S) for lg in logs]
    stages = [Likelihood(sc, keys, [log_spectra(lg, sensors, seg) for lg in logs]) for seg in COARSE_SEGMENTS_S]
    lik = Likelihood(sc, keys, data)
    z0 = np.log(start)
    ll0, _, F0 = (stages[0] if stages else lik).derivatives(z0)  # (the rank is the same at every segment length)
    if not np.isfinite(ll0) or not np.all(np.isfinite(F0)):
        raise ScenarioError("--free", ",".join(keys), "a start whose model has a proper spectrum: the scenario's "
                            "values give a sensor covariance that is not positive definite")  # fmt: skip
    combo = unidentifiable(F0, keys)
    if combo is not None:
        raise _refusal(keys, combo)
    b = np.array([bounds_of(k, s) for k, s in zip(keys, start, strict=True)])
    lo, hi = np.log(b[:, 0]), np.log(b[:, 1])
    z, iterations = _log_spectral_fit(stages[0] if stages else lik, z0, lo, hi), 0
    for stage in (*stages, lik):
        z, it, converged, message = _search(stage, z, lo, hi, progress, iterations)
        iterations += it
    from ridelab.recorded.timedomain import exact_fit  # (the exact likelihood from the spectral estimate)

    se = np.sqrt(np.abs(np.diag(np.linalg.inv(lik.derivatives(z)[2]))))  # (the spectral std: the first steps' scale)
    fit = exact_fit(lik.scenario, logs, z, se, lo, hi, progress, iterations)
    z, cov, log_likelihood = fit.z, np.linalg.inv(fit.information), fit.log_likelihood
    iterations += fit.steps
    converged, message = fit.converged, f"exact likelihood {fit.message} (spectral start: {message})"
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(sd, sd)
    at_bound = (z <= lo + 1e-9) | (z >= hi - 1e-9)
    if at_bound.any():
        converged = False
        message = "at a physical bound: " + ", ".join(
            f"{k} ({np.exp(a):.3g}..{np.exp(c):.3g})"
            for k, a, c, on in zip(keys, lo, hi, at_bound, strict=True) if on)  # fmt: skip
    validation = []
    for i, d in enumerate(data):
        nis, half = spectral_nis(lik, z, i)
        row: dict[str, Any] = {"file": d.file, "period_s": d.period, "segments": d.n_segments, "nis": nis,
                               "nis_band95": [1.0 - half, 1.0 + half]}  # fmt: skip
        if validate and len(data) > 1:
            others = Likelihood(sc, keys, [o for j, o in enumerate(data) if j != i])
            z_cv, _, ok, _ = _search(others, z, lo, hi, None)
            one = Likelihood(sc, keys, [d])
            row["nis_cross_validated"] = spectral_nis(one, z_cv, 0)[0]
            row["cross_validation_converged"] = ok
        row["consistent"] = bool(abs(row.get("nis_cross_validated", nis) - 1.0) <= half)
        validation.append(row)
    offsets = _offsets(lik, z)
    n_samples = fit.n_samples
    return Identified(keys=keys, values=np.exp(z), log_std=sd, start=start, correlation=corr,
                      log_likelihood=log_likelihood, iterations=iterations, converged=converged, message=message,
                      n_samples=n_samples, kappa=1.0, segment_s=data[0].taper.L * data[0].period, offsets=offsets,
                      validation=validation,
                      scenario=lik.scenario(z), spectra=spectra_pairs(lik, z))  # fmt: skip


def identify_scenario(sc: Scenario, keys: Sequence[str], progress: Progress | None = None) -> Identified:
    """`identify` on the scenario's logs (`[log] file`, one or several).

    `road.gq_n0 = "auto"` frees the road level (from class E's) if `keys` does not list it.

    Parameters
    ----------
    sc : Scenario
        The scenario with its `[log]` table.
    keys : sequence of str
        The free keys.
    progress : callable or None
        Called with `(iteration, log-likelihood)` after every iteration.

    Returns
    -------
    Identified
        As `identify`.

    Raises
    ------
    ScenarioError
        A bad log or `[log]` table, or what `identify` refuses.
    """
    from ridelab.recorded.logs import log_from_section

    files = sc.log.file if isinstance(sc.log.file, list) else [sc.log.file] if sc.log.file else []
    if not files:
        raise ScenarioError("log.file", None, "a log (or a list of logs) to identify from")
    keys = tuple(keys)
    if sc.road.auto and "road.gq_n0" not in keys:
        keys = (*keys, "road.gq_n0")
    car = sc.car()
    logs = [log_from_section(sc.log, tuple(sc.kalman.sensors), car.system.forces, sc.road.speed_kmh, str(f))
            for f in files]  # fmt: skip
    for lg in logs:
        if lg.varying_speed and lg.speed_range is not None:
            _, lo, hi = lg.speed_range
            raise ScenarioError("log.speed", f"{3.6 * lo:g}-{3.6 * hi:g} km/h in {lg.file}", "a speed constant within "
                                "2 % for identify (its likelihood is the constant-speed model's)")  # fmt: skip
    return identify(sc, keys, logs, progress)


def identified_toml(result: Identified, header: str = "") -> str:
    """The scenario with the identified values as TOML (`ridelab run` reads it), its logs' paths absolute.

    Parameters
    ----------
    result : Identified
        The identification.
    header : str
        Comment lines to start the file with.

    Returns
    -------
    str
        The TOML text.
    """
    from pathlib import Path

    from ridelab.scenario.files import to_toml

    sc = result.scenario
    files = sc.log.file if isinstance(sc.log.file, list) else [sc.log.file] if sc.log.file else []
    if files:
        absolute = [str(Path(f).resolve()) for f in files]
        given = absolute if isinstance(sc.log.file, list) else absolute[0]
        sc = sc.model_copy(update={"log": sc.log.model_copy(update={"file": given})})
    return to_toml(sc, header)


def _offsets(lik: Likelihood, z: Array) -> dict[str, tuple[float, float]]:
    """Each sensor's offset: its mean over every log's samples [SI], with the std `sqrt(S(0) / n)` of a mean of
    `n` samples of a process of density `S(0)` at frequency 0 (the model's, at `z`).
    """
    sc = lik.scenario(z)
    car = sc.car()
    std = dict(zip(sc.kalman.sensors, sc.kalman.resolved_noise_std(), strict=True))
    total: dict[str, list[float]] = {}
    for d in lik.data:
        m = log_model(car, sc.road.spec(), d.speed, d.period, d.sensors, [std[s] for s in d.sensors], prior=False,
                      coherence=sc.road.coherence)
        S0 = np.real(np.diagonal(core_spectrum(m).density(np.zeros(1))[0]))
        for j, s in enumerate(d.sensors):
            acc = total.setdefault(s, [0.0, 0.0, 0.0])
            acc[0] += d.means[j] * d.counts[j]
            acc[1] += d.counts[j]
            acc[2] += S0[j] * d.counts[j]  # (sum of n S0: var of the sum)
    return {s: (a / n, float(np.sqrt(v)) / n) for s, (a, n, v) in total.items()}
