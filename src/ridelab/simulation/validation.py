"""Estimator validation: NEES, NIS and innovation whiteness over a Monte Carlo batch.

For a consistent filter (Bar-Shalom, Li, Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, Wiley 2001, section 5.4):

* NEES `eps_k = e_k' P(k|k)^-1 e_k` averaged over `N` runs is distributed
  as `chi2(N n) / N` (`n` states); its two-sided 95% band is
  `[chi2.ppf(0.025, N n), chi2.ppf(0.975, N n)] / N`.
* NIS `nu_k' S_k^-1 nu_k` likewise with `m` sensors,
  `S_k = Cy P(k|k-1) Cy' + Rv`.
* The whitened innovations `S_k^-1/2 nu_k` are white: their normalised
  autocorrelation at lags 1..20, pooled over runs and sensors, lies within
  `+-1.96/sqrt(K)` (`K` pooled samples) at 95% per lag.

Two truths are offered: the filter's own design model (independent rear road,
Van Loan road noise) — the filter must pass there, and a mistuned filter must
fail — and the scenario's plant (one road, rear delayed), where the design
model's independent rear road is an approximation and the check says how much
it costs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.control.kalman import GainSchedule, KalmanDesign, gain_schedule
from ridelab.models.design import LOOKAHEAD_SENSOR, sensor_rows, state_map
from ridelab.models.statespace import Array, StateSpace, psd_factor, stationary_covariance, zoh
from ridelab.simulation.loop import linear_batch

__all__ = [
    "Consistency", "chi2_band", "evaluate", "design_model_consistency", "plant_consistency",
    "steady_innovation_covariance", "scaled_filter",
]

#: Lags of the whiteness test.
WHITENESS_LAGS = 20


@dataclass(frozen=True)
class Consistency:
    """Result of a Monte Carlo consistency check.

    Parameters
    ----------
    truth : str
        `"design-model"` or `"plant"`.
    n_runs : int
        Monte Carlo runs.
    n_steps : int
        Steps used per run.
    nees_mean : float
        Time average of the run-averaged NEES (expected `n`).
    nees_band : (float, float)
        95% band of the run-averaged NEES at one step.
    nees_inside_pct : float
        Share of steps whose run-averaged NEES is inside the band [%].
    nis_mean : float
        Time average of the run-averaged NIS (expected `m`).
    nis_band : (float, float)
        95% band of the run-averaged NIS at one step.
    nis_inside_pct : float
        Share of steps whose run-averaged NIS is inside the band [%].
    whiteness : array, shape (20,)
        Normalised autocorrelation at lags 1..20.
    whiteness_max : float
        `max |whiteness|`.
    whiteness_bound : float
        `1.96/sqrt(K)`.
    whiteness_bound_family : float
        Bonferroni bound for all 20 lags at once, `z(1 - 0.025/20)/sqrt(K)`.
    rms_error : array, shape (n,)
        Per-state RMS estimation error [state units].
    predicted_std : array, shape (n,)
        Per-state pooled predicted std [state units].
    n_states : int
        The filter's state count.
    n_sensors : int
        Its sensor count.
    nees_series : array, shape (n_steps,)
        Run-averaged NEES per step.
    nis_series : array, shape (n_steps,)
        Run-averaged NIS per step.
    states : tuple of str
        Names of the estimated states (for the per-state report).
    nees_dof : int
        The NEES's degrees of freedom per run (0: `n_states`; fewer where `P(k|k)` is singular to rounding,
        `PINV_RTOL`).
    """

    truth: str
    n_runs: int
    n_steps: int
    nees_mean: float
    nees_band: tuple[float, float]
    nees_inside_pct: float
    nis_mean: float
    nis_band: tuple[float, float]
    nis_inside_pct: float
    whiteness: Array
    whiteness_max: float
    whiteness_bound: float
    whiteness_bound_family: float
    rms_error: Array
    predicted_std: Array
    n_states: int
    n_sensors: int
    nees_series: Array
    nis_series: Array
    states: tuple[str, ...] = ()
    nees_dof: int = 0

    @property
    def nees_ok(self) -> bool:
        """Time-averaged NEES inside the per-step 95% band."""
        return self.nees_band[0] <= self.nees_mean <= self.nees_band[1]

    @property
    def nis_ok(self) -> bool:
        """Time-averaged NIS inside the per-step 95% band."""
        return self.nis_band[0] <= self.nis_mean <= self.nis_band[1]

    @property
    def white(self) -> bool:
        """All 20 lags inside the family-wise (Bonferroni) 95% bound."""
        return self.whiteness_max <= self.whiteness_bound_family

    @property
    def consistent(self) -> bool:
        """NEES, NIS and whiteness all pass."""
        return self.nees_ok and self.nis_ok and self.white

    def as_dict(self) -> dict[str, object]:
        """The `metrics.json` form (docs/reference/outputs.md keys plus details)."""
        return {
            "truth": self.truth,
            "n_runs": self.n_runs,
            "n_steps": self.n_steps,
            "nees_mean": self.nees_mean,
            "nees_band": list(self.nees_band),
            "nees_expected": self.nees_dof or self.n_states,
            "nees_inside_pct": self.nees_inside_pct,
            "nis_mean": self.nis_mean,
            "nis_band": list(self.nis_band),
            "nis_expected": self.n_sensors,
            "nis_inside_pct": self.nis_inside_pct,
            "whiteness_max": self.whiteness_max,
            "whiteness_bound": self.whiteness_bound,
            "whiteness_bound_family": self.whiteness_bound_family,
            "whiteness": [float(x) for x in self.whiteness],
            "consistent": self.consistent,
            "rms_error": dict(zip(self._names(), map(float, self.rms_error), strict=True)),
            "predicted_std": dict(zip(self._names(), map(float, self.predicted_std), strict=True)),
        }

    def _names(self) -> tuple[str, ...]:
        return self.states if len(self.states) == self.n_states else tuple(f"x{i}" for i in range(self.n_states))


#: Eigenvalues of `P(k|k)` below this share of its largest are directions the filter knows (the NEES leaves them
#: out, its degrees of freedom with them) when `P` is singular to rounding.
PINV_RTOL = 1e-10


def chi2_band(dof_per_run: int, n_runs: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided band of a run-averaged chi-square statistic: `chi2.ppf(., N dof) / N`.

    (`scipy.special.chdtri`, the inverse survival function: `chi2.ppf(p, k) = chdtri(k, 1 - p)`;
    scipy.stats is not imported, it takes ~0.6 s.)

    Parameters
    ----------
    dof_per_run : int
        Degrees of freedom of one run's statistic.
    n_runs : int
        Runs averaged `N`.
    level : float
        Probability inside the band.

    Returns
    -------
    tuple of float
        The lower and the upper end.
    """
    from scipy.special import chdtri

    a = (1.0 - level) / 2.0
    k = dof_per_run * n_runs
    return float(chdtri(k, 1.0 - a) / n_runs), float(chdtri(k, a) / n_runs)


def evaluate(
    errors: Array,
    innovations: Array,
    P_filt: Array,
    S: Array,
    truth: str,
    lags: int = WHITENESS_LAGS,
    states: tuple[str, ...] = (),
) -> Consistency:
    """Consistency statistics from Monte Carlo errors and innovations.

    Parameters
    ----------
    errors : array, shape (n_steps, n, n_runs)
        `x(k|k) - x(k)` (runs last: the kernel's batch layout).
    innovations : array, shape (n_steps, m, n_runs)
        `y - y(k|k-1)` per run.
    P_filt : array, shape (n_steps, n, n) or (n, n)
        Predicted `P(k|k)`.
    S : array, shape (n_steps, m, m) or (m, m)
        Predicted innovation covariance.
    truth : str
        Label of the truth used.
    lags : int
        Whiteness lags 1..lags.
    states : tuple of str
        State names, optional.

    Returns
    -------
    Consistency
        NEES, NIS and whiteness against their bands.
    """
    n_steps, n, n_runs = errors.shape
    m = innovations.shape[1]
    P3 = np.broadcast_to(P_filt, (n_steps, n, n))

    def whiten(x: Array, M: Array) -> Array:
        # L_k^-1 x_k with M_k = L_k L_k' (every run a right-hand side)
        Li = np.linalg.inv(np.linalg.cholesky(M))
        return np.asarray(np.matmul(Li, x))  # broadcast over the steps when M is one matrix

    dof = n
    try:
        w_e = whiten(errors, np.asarray(P_filt))
    except np.linalg.LinAlgError:  # P(k|k) singular to rounding (a delay chain the filter knows exactly): the NEES
        # on the directions it is uncertain in, P's eigenvectors above PINV_RTOL of its largest eigenvalue
        lam, V = np.linalg.eigh(0.5 * (P3 + np.swapaxes(P3, 1, 2)))
        dof = int(np.sum(lam[-1] > PINV_RTOL * lam[-1, -1]))
        lam, V = lam[:, n - dof :], V[:, :, n - dof :]
        w_e = np.matmul(np.swapaxes(V, 1, 2), errors) / np.sqrt(lam)[:, :, None]
    w = whiten(innovations, np.asarray(S))  # (n_steps, m, n_runs), white with unit variance if consistent
    nees = np.einsum("kir,kir->k", w_e, w_e) / n_runs
    sq = np.einsum("kir,kir->k", w, w)  # per step (also the lagged sums of squares below, as cumulative sums)
    nis = sq / n_runs
    nb, sb = chi2_band(dof, n_runs), chi2_band(m, n_runs)
    rho = np.empty(lags)
    csq = np.concatenate([[0.0], np.cumsum(sq)])
    flat = np.ascontiguousarray(w).reshape(-1)  # (steps outermost: a lag of j steps is a shift of j m R entries)
    row = m * n_runs
    for lag in range(1, lags + 1):
        aa, bb = csq[n_steps - lag] - csq[0], csq[n_steps] - csq[lag]
        lagged = float(np.dot(flat[: (n_steps - lag) * row], flat[lag * row :]))  # (one BLAS dot product)
        rho[lag - 1] = lagged / float(np.sqrt(aa * bb))
    K = n_steps * n_runs * m
    from scipy.special import ndtri  # the standard normal quantile (norm.ppf)

    return Consistency(
        truth=truth,
        n_runs=n_runs,
        n_steps=n_steps,
        nees_mean=float(nees.mean()),
        nees_band=nb,
        nees_inside_pct=float(100.0 * np.mean((nees >= nb[0]) & (nees <= nb[1]))),
        nis_mean=float(nis.mean()),
        nis_band=sb,
        nis_inside_pct=float(100.0 * np.mean((nis >= sb[0]) & (nis <= sb[1]))),
        whiteness=rho,
        whiteness_max=float(np.abs(rho).max()),
        whiteness_bound=float(1.96 / np.sqrt(K)),
        whiteness_bound_family=float(ndtri(1.0 - 0.025 / lags) / np.sqrt(K)),
        rms_error=np.sqrt(np.einsum("kir,kir->i", errors, errors) / (n_steps * n_runs)),
        predicted_std=np.sqrt(np.mean(np.diagonal(P3, axis1=1, axis2=2), axis=0)),
        n_states=n,
        n_sensors=m,
        nees_series=nees,
        nis_series=nis,
        states=states,
        nees_dof=0 if dof == n else dof,
    )


def _sqrtm_psd(Q: Array) -> Array:
    """`ridelab.models.statespace.psd_factor` of `Q` symmetrised (a process noise of rank 6 in 10 states, the
    paper's `Qd`, needs 6 normal numbers a step, not 10).
    """
    return psd_factor(0.5 * (Q + Q.T))


def design_model_consistency(
    truth: KalmanDesign, filt: KalmanDesign, K: Array, n_runs: int, n_steps: int, rng: np.random.Generator
) -> Consistency:
    """Monte Carlo check with the design model as truth.

    The truth `xa[k+1] = Ad xa + Bd u + w`, `y = Cy xa + Dy u[k-1] + v`
    starts from its stationary distribution `X`; the filter `filt` (which
    may be mistuned) starts from `x(0|-1) = 0` with prior `X` and runs its
    time-varying gains, so a correct filter is consistent from the first step.

    Parameters
    ----------
    truth : KalmanDesign
        Supplies the true `Ad, Bd, Qd, Cy, Rv`.
    filt : KalmanDesign
        The filter under test (same states and sensors).
    K : array, shape (nu, n)
        LQR gain closing the loop.
    n_runs : int
        Monte Carlo runs.
    n_steps : int
        Steps per run.
    rng : numpy.random.Generator
        The check's random stream.

    Returns
    -------
    Consistency
        The statistics (`truth = "design-model"`).
    """
    Ad, Bd, Qd = truth.model.Ad, truth.model.Bd, truth.model.Qd
    n, m = Ad.shape[0], truth.Cy.shape[0]
    X = stationary_covariance(Ad, Qd)
    # drawn in the kernel's layout, runs last: (n_steps, n, n_runs)
    Fq, Fx = _sqrtm_psd(Qd), _sqrtm_psd(X)
    e = np.matmul(Fq, rng.standard_normal((n_steps, Fq.shape[1], n_runs)))
    s0 = Fx @ rng.standard_normal((Fx.shape[1], n_runs))
    v = rng.standard_normal((n_steps, m, n_runs)) * np.sqrt(np.diag(truth.Rv))[:, None]
    X_filter = stationary_covariance(filt.model.Ad, filt.model.Qd)
    sched = gain_schedule(filt, X_filter, n_steps, rtol=None)
    S_, XF, NU = linear_batch(Ad, Bd, s0, e, K, truth.Cy, filt.Dy, v, filt, np.zeros((n, n_runs)), schedule=sched)
    S = filt.Cy @ sched.P_pred[:n_steps] @ filt.Cy.T + filt.Rv
    return evaluate(XF - S_, NU, sched.P_filt, S, "design-model", states=filt.model.states)


def steady_innovation_covariance(kf: KalmanDesign) -> Array:
    """`S = Cy P(k|k-1) Cy' + Rv` of the steady-state filter.

    Parameters
    ----------
    kf : KalmanDesign
        The filter.

    Returns
    -------
    array, shape (m, m)
        The innovation covariance [sensor units squared].
    """
    return np.asarray(kf.Cy @ kf.P_pred @ kf.Cy.T + kf.Rv)


def scaled_filter(kf: KalmanDesign, q_scale: float = 1.0, r_scale: float = 1.0) -> KalmanDesign:
    """The same filter designed with `Qd` and `Rv` scaled (a deliberately mistuned filter).

    Parameters
    ----------
    kf : KalmanDesign
        The filter.
    q_scale : float
        Factor on `Qd`.
    r_scale : float
        Factor on `Rv`.

    Returns
    -------
    KalmanDesign
        The mistuned filter (on the same model).
    """
    from dataclasses import replace

    from ridelab.control.kalman import steady_state_filter

    model = replace(kf.model, Qd=kf.model.Qd * q_scale)
    Rv = kf.Rv * r_scale
    L, P_pred, P_filt = steady_state_filter(model.Ad, kf.Cy, model.Qd, Rv)
    return replace(kf, model=model, Rv=Rv, L=L, P_pred=P_pred, P_filt=P_filt)


def preview_prior_mean(Ad: Array, Qd: Array, states: tuple[str, ...], preview: tuple[str, ...]) -> Array:
    """The map `x -> x'` that sets a preview model's delay states to their stationary law's mean given the others.

    With `Sigma` the stationary covariance of `x+ = Ad x + w`, `w ~ (0, Qd)`, `k` the other states and `p` the preview
    ones: `x'_k = x_k`, `x'_p = Sigma_pk Sigma_kk^+ x_k` (the conditional mean of a Gaussian; the pseudo-inverse: the
    heights' block may be singular).

    Parameters
    ----------
    Ad : ndarray, shape (n, n)
        The design model's transition.
    Qd : ndarray, shape (n, n)
        Its process noise covariance per step.
    states : tuple of str
        Its states' names.
    preview : tuple of str
        The preview (delay) states among them.

    Returns
    -------
    ndarray, shape (n, n)
        The map.
    """
    S = stationary_covariance(Ad, Qd)
    p = [i for i, s in enumerate(states) if s in preview]
    k = [i for i, s in enumerate(states) if s not in preview]
    T = np.zeros_like(S)
    T[k, k] = 1.0
    T[np.ix_(p, k)] = S[np.ix_(p, k)] @ np.linalg.pinv(S[np.ix_(k, k)], rcond=1e-12)
    return T


def plant_consistency(
    vehicle: StateSpace,
    roads: Array,
    increments: Array,
    kf: KalmanDesign,
    K: Array,
    dt: float,
    noise: Array,
    start: int,
    rng: np.random.Generator,
    ahead: Array | None = None,
    schedule: GainSchedule | None = None,
) -> Consistency:
    """Monte Carlo check on the scenario's plant (one road, rear delayed).

    The filter starts from the true design state plus an error drawn from its
    own `P(k|k-1)`, so that a filter whose model were right would be
    consistent from the first step; the slow, weakly observable height modes
    (time constant ~10 s) need no settling time then; a preview model's delay
    states (no truth) at their stationary law's mean given the rest
    (`preview_prior_mean`). A filter that starts from a prior of its own
    (`schedule`: the time-varying gain from the stationary prior) starts as it
    does in the loop, at the prior's mean, zero, and runs that schedule.

    Parameters
    ----------
    vehicle : StateSpace
        Truth half car (inputs forces + road heights).
    roads : array, shape (n_steps, 2, n_runs)
        Road heights under the axles per run [m] (runs last).
    increments : array, shape (n_steps, n_vehicle, n_runs)
        The road's exact increment of the vehicle state per step (`ridelab.simulation.arrays.step_increments`).
    kf : KalmanDesign
        Steady-state filter.
    K : array, shape (2, n)
        LQR gain.
    dt : float
        Sample period [s].
    noise : array, shape (n_steps, m, n_runs)
        Sensor noise per run.
    start : int
        First step used.
    rng : numpy.random.Generator
        For the initial estimation error.
    ahead : array, shape (n_steps, n_runs) or None
        The road a look-ahead sensor reads per run [m].
    schedule : GainSchedule or None
        The filter's time-varying start (`ridelab.control.kalman.start_schedule`), or None (its steady gain).

    Returns
    -------
    Consistency
        The statistics (`truth = "plant"`).
    """
    iu, ir = vehicle.input_index(vehicle.forces), vehicle.input_index(vehicle.roads)
    Phi, G = zoh(vehicle.A, vehicle.B, dt)
    n_runs = roads.shape[2]
    Br = vehicle.B[:, ir]
    s0 = -np.linalg.solve(vehicle.A, Br @ roads[0])  # (n_vehicle, n_runs): at rest on the first road samples
    preview = kf.model.preview_states  # (a preview model's delay states: no truth to compare them with)
    Mx, Nr = state_map(kf.model.states, vehicle.states, kf.model.road_states, preview)
    Cs, Dsr, Dsu = sensor_rows(vehicle, kf.sensors)
    d = np.matmul(Dsr, roads) + noise
    if ahead is not None:  # a look-ahead sensor's road (ridelab.simulation.draws.road_ahead), (n_steps, n_runs)
        d[:, kf.sensors.index(LOOKAHEAD_SENSOR)] += ahead
    Fp = _sqrtm_psd(kf.P_pred)
    xp0 = Mx @ s0 + Nr @ roads[0] + Fp @ rng.standard_normal((Fp.shape[1], n_runs))
    if schedule is not None:  # its own prior's mean
        xp0 = np.zeros_like(xp0)
    elif preview:  # the preview states (no truth) start at their stationary law's mean given the rest of the estimate
        xp0 = preview_prior_mean(kf.model.Ad, kf.model.Qd, kf.model.states, preview) @ xp0
    S_, XF, NU = linear_batch(Phi, G[:, iu], s0, increments, K, Cs, Dsu, d, kf, xp0, schedule)
    errors = XF - (np.matmul(Mx, S_) + np.matmul(Nr, roads))
    keep = [i for i, s in enumerate(kf.model.states) if s not in preview]  # NEES of the states the truth has
    return evaluate(errors[start:, keep], NU[start:], kf.P_filt[np.ix_(keep, keep)], steady_innovation_covariance(kf),
                    "plant", states=tuple(kf.model.states[i] for i in keep))  # fmt: skip
