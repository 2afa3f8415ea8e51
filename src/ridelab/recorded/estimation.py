"""State estimation on a recorded log (docs/how-to/recorded-data.md): the vehicle's states, the road under its wheels and
every sensor's offset, filtered and smoothed, with their std, the log's likelihood and the model check.

The model is `ridelab.recorded.model.log_model`. The filter starts from the stationary prior of `[x_v, q, d]` (the road's level
scales it: every noise of the model is the road's) and the offsets' prior;
at each sample it updates with the sensors present (a missing sample or a lost
row: no update of that sensor) in Joseph form. The smoother is the
Bryson-Frazier (adjoint) form of the Rauch-Tung-Striebel smoother (G. J.
Bierman, "Fixed interval smoothing with discrete measurements", Int. J. Control
18(1), 1973):

```text
lam_k = H' S^-1 nu + (I - K H)' F' lam_{k+1},        lam_N = 0
Lam_k = H' S^-1 H + (I - K H)' F' Lam_{k+1} F (I - K H),   Lam_N = 0
x_s(k) = x(k|k-1) + P(k|k-1) lam_k,    P_s(k) = P(k|k-1) - P(k|k-1) Lam_k P(k|k-1)
```

(no covariance inverse; only the reported rows of `P(k|k-1)` are kept).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ridelab.models.statespace import Array
from ridelab.recorded.logs import Log
from ridelab.recorded.model import LogModel

if TYPE_CHECKING:
    from ridelab.recorded.varying_speed import StepModels

__all__ = [
    "Estimate",
    "estimate",
    "Forward",
    "forward",
    "log_likelihood",
    "RoadLevel",
    "fit_road_level",
    "fit_level",
    "consistency",
]


@dataclass(frozen=True)
class Estimate:
    """Filtered and smoothed estimates of a log.

    Parameters
    ----------
    names : tuple of str
        The reported quantities (`LogModel.report_names`).
    filtered : array, shape (n, n_report)
        The filtered estimates `x(k|k)` [SI].
    filtered_std : array, shape (n, n_report)
        Their std [SI].
    smoothed : array, shape (n, n_report)
        The smoothed estimates (Rauch–Tung–Striebel) [SI].
    smoothed_std : array, shape (n, n_report)
        Their std [SI].
    road : array, shape (n, n_tracks)
        Smoothed road under each track's front axle [m].
    road_std : array, shape (n, n_tracks)
        Its std [m].
    innovations : array, shape (n, n_sensors)
        `y - y(k|k-1)` (NaN where missing).
    innovation_std : array, shape (n, n_sensors)
        `sqrt(S_ii)` (NaN where missing).
    nis : array, shape (n,)
        `nu' S^-1 nu` of the sensors present.
    dof : array of int, shape (n,)
        The number of sensors present at each sample.
    log_likelihood : float
        Of the log under the model.
    """

    names: tuple[str, ...]
    filtered: Array
    filtered_std: Array
    smoothed: Array
    smoothed_std: Array
    road: Array
    road_std: Array
    innovations: Array
    innovation_std: Array
    nis: Array
    dof: Array
    log_likelihood: float


def _measurements(model: LogModel | StepModels, log: Log) -> Array:
    """The log's sensors in the model's order, shape (n, n_sensors), NaN where missing."""
    return np.column_stack([log.sensors[s] for s in model.sensors])


def log_likelihood(model: LogModel | StepModels, log: Log) -> float:
    """The Gaussian log-likelihood of the log's innovations under `model` (the filter only).

    Parameters
    ----------
    model : LogModel
        The estimator's model.
    log : Log
        The recorded samples.

    Returns
    -------
    float
        `-1/2 sum_k (nu' S^-1 nu + log det(2 pi S))` over the samples.
    """
    return float(_run(model, log, keep=False).log_likelihood)


def estimate(model: LogModel | StepModels, log: Log) -> Estimate:
    """Filter and smoother over the whole log (module docstring).

    Parameters
    ----------
    model : LogModel
        The estimator's model.
    log : Log
        The recorded samples.

    Returns
    -------
    Estimate
        Filtered and smoothed states with their std, the road, the innovations and the likelihood.
    """
    return _run(model, log, keep=True)


#: The fewest samples per smoothing segment (`segment_length`).
SEGMENT = 512


def segment_length(n_steps: int, n: int, m: int, n_report: int) -> int:
    """Samples per smoothing segment: the smoother keeps a checkpoint `P(k|k-1)` (n x n) at the start of each
    segment and, for the segment it smooths, each sample's gain and reported rows (`(m + n_report) n` numbers), so its
    memory is `8 (n_steps / seg) n^2 + 8 seg (m + n_report) n` bytes, least at `seg = sqrt(n_steps n / (m +
    n_report))` (at least `SEGMENT`). The smoothed numbers do not depend on it (each segment is filtered again from
    its checkpoint by the same operations). By the formula, a 20-minute log at 500 Hz (600 000 samples, 471 states,
    six sensors, 17 reported rows) holds 2.1 GB of checkpoints at 512 samples per segment, and at its best length
    (3 506) 0.3 GB of checkpoints and 0.3 GB of segment.
    """
    return max(SEGMENT, int(np.ceil(np.sqrt(n_steps * n / max(m + n_report, 1)))))


def _csr(M: Array) -> tuple[Array, Array, Array]:
    """A dense (rows, n) matrix as CSR `(ptr, idx, val)` of its nonzeros."""
    ptr, idx, val = [0], [], []
    for row in M:
        nz = np.flatnonzero(row)
        idx.extend(nz.tolist())
        val.extend(row[nz].tolist())
        ptr.append(len(idx))
    return np.asarray(ptr, dtype=np.int64), np.asarray(idx, dtype=np.int64), np.asarray(val, dtype=float)


def _run(model: LogModel | StepModels, log: Log, keep: bool) -> Estimate:
    """The compiled filter (and, with `keep`, the smoother) of `ridelab.recorded.kernels` over the log."""
    from ridelab.compiled import run_compiled
    from ridelab.recorded.kernels import log_forward, log_smooth_segment

    c = np.ascontiguousarray
    Y = c(_measurements(model, log), dtype=float)
    U = c(log.forces, dtype=float)
    n_steps, m = Y.shape
    n = model.n
    Hp, Hi, Hv = _csr(model.H)
    Ep, Ei, Ev = _csr(model.report)
    nr = model.report.shape[0]
    structure = model.kernel_steps(n_steps)
    nis, dof = np.zeros(n_steps), np.zeros(n_steps, dtype=np.int64)
    innov, istd = np.empty((n_steps, m)), np.empty((n_steps, m))
    seg = segment_length(n_steps, n, m, nr)
    n_seg = -(-n_steps // seg)
    f_mean, f_var = (np.empty((n_steps, nr)), np.empty((n_steps, nr))) if keep else (np.empty((0, nr)), np.empty((0, nr)))
    ck_P, ck_x = (np.empty((n_seg, n, n)), np.empty((n_seg, n))) if keep else (np.empty((0, n, n)), np.empty((0, n)))
    ck_h = np.zeros(n_seg if keep else 0, dtype=np.int64)
    ll = run_compiled(log_forward, [*structure, c(model.P0), Hp, Hi, Hv, c(model.Du), c(model.R), Y, U, Ep, Ei, Ev,
                                    c(model.report_du), bool(keep), seg, nis, dof, innov, istd, f_mean, f_var,
                                    ck_P, ck_x, ck_h])  # fmt: skip
    if not keep:
        e = np.zeros((0, nr))
        return Estimate(names=model.report_names, filtered=e, filtered_std=e, smoothed=e, smoothed_std=e,
                        road=np.zeros((0, 0)), road_std=np.zeros((0, 0)), innovations=innov, innovation_std=istd,
                        nis=nis, dof=dof, log_likelihood=float(ll))  # fmt: skip
    every = np.array([not name.startswith("offset_") for name in model.report_names])
    s_mean, s_var = np.empty((n_steps, nr)), np.empty((n_steps, nr))
    lam, Lam = np.zeros(n), np.zeros((n, n))
    for j in range(n_seg - 1, -1, -1):
        a0, b0 = j * seg, min(n_steps, (j + 1) * seg)
        run_compiled(log_smooth_segment, [*structure, Hp, Hi, Hv, c(model.Du), c(model.R), Y, U, Ep, Ei, Ev,
                                          c(model.report_du), every, a0, b0, c(ck_P[j]), c(ck_x[j]), int(ck_h[j]), lam,
                                          Lam, s_mean, s_var])  # fmt: skip
    s_var[:, ~every] = s_var[0, ~every]  # (a constant: the same variance at every sample)
    roads = list(model.road_report)
    return Estimate(
        names=model.report_names, filtered=f_mean, filtered_std=np.sqrt(np.maximum(f_var, 0.0)), smoothed=s_mean,
        smoothed_std=np.sqrt(np.maximum(s_var, 0.0)), road=s_mean[:, roads],
        road_std=np.sqrt(np.maximum(s_var[:, roads], 0.0)), innovations=innov, innovation_std=istd, nis=nis, dof=dof,
        log_likelihood=float(ll),
    )  # fmt: skip


@dataclass(frozen=True)
class Forward:
    """The fast exact filter's pass over a log (`forward`).

    Parameters
    ----------
    log_likelihood : float
        Of the log under the model.
    nis : array, shape (n,)
        `nu' S^-1 nu` of the sensors present.
    dof : array of int, shape (n,)
        The number of sensors present at each sample.
    terms : array, shape (n,)
        Each sample's term of the log-likelihood, `log p(y_k | y_0..k-1) = -1/2 (nu' S^-1 nu + log det 2 pi S)` (0
        on a lost row; their sum is `log_likelihood`).
    innovations : array, shape (n, n_sensors)
        `y - y(k|k-1)` (NaN where missing).
    innovation_std : array, shape (n, n_sensors)
        `sqrt(S_ii)` (NaN where missing).
    filtered : array, shape (n, n_report)
        The reported rows' `x(k|k)` [SI] (no rows without `keep`).
    filtered_var : array, shape (n, n_report)
        Their variance [SI^2].
    ranks : array of int, shape (n,)
        The rank of the covariance's deviation from the steady one after each sample.
    """

    log_likelihood: float
    nis: Array
    dof: Array
    terms: Array
    innovations: Array
    innovation_std: Array
    filtered: Array
    filtered_var: Array
    ranks: Array


def _shift_order(src: Array, core: Array, nd: int) -> Array:
    """The delay line's rows (`x[i] <- x[src[i]]`, not core rows) in an order where each is read before it is written:
    deepest in its chain first."""
    is_core = np.zeros(nd, dtype=bool)
    is_core[core] = True
    rows = [i for i in range(nd) if not is_core[i] and src[i] != i]
    depth = {}
    for i in rows:
        d, j = 0, i
        while not is_core[src[j]] and src[j] != j:
            j = src[j]
            d += 1
        depth[i] = d
    return np.array(sorted(rows, key=lambda i: -depth[i]), dtype=np.int64)


#: Samples the fast filter carries its covariance dense from the stationary prior, beyond twice the delay line's
#: length (`forward`: until the road before the log has shifted out and the deviation's rank has fallen).
DENSE_START = 256


def forward(model: LogModel, log: Log, keep: bool = True, dense_start: bool = True) -> Forward:
    """The log filter in its fast exact form: the dense Joseph-form filter's numbers to its rounding.

    The offsets apart, the steady covariance and its low-rank deviation (`ridelab.recorded.lowrank`,
    `ridelab.recorded.steady`; docs/how-to/recorded-data.md: exact, and fast).

    Parameters
    ----------
    model : LogModel
        The estimator's model.
    log : Log
        The recorded samples.
    keep : bool
        Also the reported rows' filtered means and variances (else only the likelihood and the innovations).
    dense_start : bool
        Carry the covariance dense for the first `DENSE_START` + 2 N samples (N: the delay line's length), then its
        deviation from the steady one (False: the deviation from the first sample; the same numbers).

    Returns
    -------
    Forward
        The likelihood, the innovations and (with `keep`) the filtered reported rows.

    Notes
    -----
    Not yet what `estimate` and `fit_road_level` run (`benchmarks/bench_log_filter.py`, the paper's half car at
    500 Hz, 465 dynamic states, 20 000 samples, two runs): on a complete log 1.37-1.48x the dense kernel's rate (the
    deviation's rank 2 after the dense start; 1.2-1.3 s of it the steady solution), on one with 1 % empty cells,
    0.5 % lost rows and a dropout 0.62-0.74x (its rank stays at a median of 74-77: the closed loop has 44 modes above
    0.99 per sample, the slowest 0.99985, so a missing sample's deviation lives for thousands of samples).
    """
    from ridelab.compiled import run_compiled
    from ridelab.recorded.lowrank import lowrank_forward
    from ridelab.recorded.steady import steady_filter

    c = np.ascontiguousarray
    st = steady_filter(model)
    nd = model.n_dynamic
    sc = st.scale
    core = np.asarray(model.core_rows, dtype=np.int64)
    cols = np.asarray(model.cols, dtype=np.int64)
    if np.any(cols >= nd) or np.any(core >= nd):
        raise ValueError("the log model's dynamics read an offset")
    src = np.asarray(model.src[:nd], dtype=np.int64)
    gain = sc[src] / sc
    Fc = model.Fc * sc[cols][None, :] / sc[core][:, None]
    Gu = model.Gu / sc[core][:, None]
    Hp, Hi, Hv = _csr(model.H[:, :nd] * sc[None, :])
    Ep, Ei, Ev = _csr(model.report[:, :nd] * sc[None, :])
    Eo = c(model.report[:, nd:])
    P_o0 = c(np.diag(model.P0)[nd:])
    Y = c(_measurements(model, log), dtype=float)
    U = c(log.forces, dtype=float)
    n_steps, m = Y.shape
    nr = model.report.shape[0]
    nis, dof, ranks = np.zeros(n_steps), np.zeros(n_steps, dtype=np.int64), np.zeros(n_steps, dtype=np.int64)
    terms = np.zeros(n_steps)
    innov, istd = np.empty((n_steps, m)), np.empty((n_steps, m))
    f_mean, f_var = (np.empty((n_steps, nr)), np.empty((n_steps, nr))) if keep else (np.empty((0, nr)), np.empty((0, nr)))
    Qc = model.Q / np.outer(sc[core], sc[core])
    P0 = model.P0[:nd, :nd] / np.outer(sc, sc)
    _base, N, _rings = model.ring
    k_dense = min(n_steps, DENSE_START + 2 * N) if dense_start else 0
    ll = run_compiled(lowrank_forward, [_shift_order(src, core, nd), src, c(gain), core, cols, c(Fc), c(Gu), c(Qc), Hp,
                                        Hi, Hv, c(model.Du), c(model.R), c(st.PHt), c(st.S_bar), c(st.P_bar), c(P0),
                                        int(k_dense), c(st.L0), P_o0, Y, U, Ep, Ei, Ev, Eo, c(model.report_du),
                                        c(st.Pf_report), bool(keep), nis, dof, terms, innov, istd, f_mean, f_var,
                                        ranks])  # fmt: skip
    return Forward(log_likelihood=float(ll), nis=nis, dof=dof, terms=terms, innovations=innov, innovation_std=istd,
                   filtered=f_mean, filtered_var=f_var, ranks=ranks)  # fmt: skip


@dataclass(frozen=True)
class RoadLevel:
    """The road level by maximum likelihood, its 95 % interval and ISO class.

    Parameters
    ----------
    gq_n0 : float
        The estimate of `Gq(n0)` [m^3].
    ci95 : tuple of float
        Its 95 % interval [m^3] (likelihood ratio, 2 dlogL = 3.84).
    iso_class : str
        The ISO 8608 class of the estimate.
    log_likelihood : float
        The log-likelihood at the estimate.
    """

    gq_n0: float
    ci95: tuple[float, float]
    iso_class: str
    log_likelihood: float


#: The road level's search (`fit_road_level`): its tolerance in `z = log Gq(n0)` (0.5 % in `Gq(n0)`), the step of the
#: curvature's central difference, the first stencil's half-width, and the coarse stage's share of the log (at least
#: `COARSE_MIN` samples; a log shorter than twice that has no coarse stage).
LEVEL_XATOL = 5e-3
LEVEL_DZ = 0.05
LEVEL_FIRST_STEP = 0.5
COARSE_SHARE = 0.1
COARSE_MIN = 2000


def _maximise(f: Any, z: float, step: float, lo: float, hi: float) -> tuple[float, float, float]:
    """`(z*, f(z*), f''(z*))` of a smooth one-dimensional `f` by Newton steps on a three-point stencil.

    Each iteration evaluates `f` at `z - s, z, z + s` (cached), moves to the stencil parabola's vertex (at most
    `4 s`; uphill by `4 s` where it is not concave), then takes a stencil half as wide as the move (at most
    `LEVEL_FIRST_STEP`) and `LEVEL_DZ` once the moves are small;
    it ends on the `LEVEL_DZ` stencil whose parabola has its vertex between its outer points: `z*` that vertex,
    `f(z*)` the parabola's value there and `f''` the stencil's central difference. `z` stays in
    `[lo + LEVEL_DZ, hi - LEVEL_DZ]`.
    """
    seen: dict[float, float] = {}

    def at(x: float) -> float:
        if x not in seen:
            seen[x] = float(f(x))
        return seen[x]

    a, b = lo + LEVEL_DZ, hi - LEVEL_DZ
    z = min(max(z, a), b)
    s = step
    curv = 0.0
    for _ in range(60):
        s = min(s, max(z - lo, LEVEL_DZ), max(hi - z, LEVEL_DZ))
        f0, f1, f2 = at(z - s), at(z), at(z + s)
        curv = (f0 - 2.0 * f1 + f2) / s**2
        slope = (f2 - f0) / (2.0 * s)
        move = min(max(-slope / curv, -4.0 * s), 4.0 * s) if curv < 0 else float(np.sign(slope)) * 4.0 * s
        z_new = min(max(z + move, a), b)
        if s <= LEVEL_DZ and curv < 0 and abs(z_new - z) <= s:
            # the vertex of a parabola through three points 0.05 apart, within them: its error is the cubic term's,
            # far below LEVEL_XATOL; the value there is the parabola's
            return z_new, f1 - 0.5 * slope**2 / curv, curv
        if abs(z_new - z) <= LEVEL_XATOL:
            s = LEVEL_DZ  # (the centre stays: two new points)
            continue
        # (small moves: the curvature's stencil; large ones: a stencil half as wide as the move, up to the first
        # one's, so that a start far from the maximum (a first tenth unlike the rest) is left in a few steps)
        s = LEVEL_DZ if abs(move) < 2.0 * LEVEL_DZ else max(LEVEL_DZ, min(0.5 * abs(move), LEVEL_FIRST_STEP))
        z = z_new
    return z, at(z), curv


def _first_samples(log: Log, n: int) -> Log:
    """The log's first `n` samples."""
    return replace(log, t=log.t[:n], sensors={k: v[:n] for k, v in log.sensors.items()}, forces=log.forces[:n])


def fit_road_level(model: LogModel | StepModels, log: Log, bounds: tuple[float, float] = (1e-7, 1.0)) -> RoadLevel:
    """`Gq(n0)` maximising the log's likelihood, with its 95 % interval.

    A one-parameter search in `z = log Gq(n0)` (`_maximise`: Newton steps on a three-point stencil, to 0.5 % in
    `Gq(n0)`) from the model's level, each evaluation one pass of the filter; on a long log it first finds the
    maximum of its first tenth's likelihood (a tenth of the cost per pass: the full log's search then starts within
    its interval and takes two or three stencils). The 95 % interval from the log-likelihood's curvature at the optimum
    (`z0 +- 1.96 / sqrt(-l''(z0))`, a central difference of 0.05 in `z`; for a log of thousands of samples the
    likelihood-ratio interval is the same).

    Parameters
    ----------
    model : LogModel
        The estimator's model (at any road level).
    log : Log
        The recorded samples.
    bounds : tuple of float
        The search interval of `Gq(n0)` [m^3].

    Returns
    -------
    RoadLevel
        The estimate, its interval and class.
    """
    n_coarse = max(COARSE_MIN, round(COARSE_SHARE * log.n))
    coarse = None
    if log.n >= 2 * n_coarse:
        piece = _first_samples(log, n_coarse)
        coarse = lambda g: log_likelihood(model.at_level(g), piece)  # noqa: E731
    return fit_level(lambda g: log_likelihood(model.at_level(g), log), model.gq_n0, bounds, coarse)


def fit_level(loglik: Any, start: float, bounds: tuple[float, float] = (1e-7, 1.0), coarse: Any = None) -> RoadLevel:
    """The road level maximising a log-likelihood of `Gq(n0)`, with its 95 % interval (`fit_road_level`'s search).

    Parameters
    ----------
    loglik : callable
        `loglik(gq_n0)`: the log's log-likelihood at a road level [m^3].
    start : float
        The search's start [m^3].
    bounds : tuple of float
        The search interval of `Gq(n0)` [m^3].
    coarse : callable or None
        A cheaper log-likelihood (a part of the log) whose maximum the search starts from.

    Returns
    -------
    RoadLevel
        The estimate, its interval (`z0 +- 1.96 / sqrt(-l''(z0))` in `z = log Gq(n0)`) and class.
    """
    from ridelab.roads.roughness import iso_class_of

    lo, hi = float(np.log(bounds[0])), float(np.log(bounds[1]))
    z, step = float(np.log(start)), LEVEL_FIRST_STEP
    if coarse is not None:
        z, _, _ = _maximise(lambda x: coarse(float(np.exp(x))), z, step, lo, hi)
        step = LEVEL_DZ
    z0, l0, curv = _maximise(lambda x: loglik(float(np.exp(x))), z, step, lo, hi)
    half = 1.96 / np.sqrt(-curv) if curv < 0 else np.inf
    g = float(np.exp(z0))
    ci = (float(np.exp(max(z0 - half, lo))), float(np.exp(min(z0 + half, hi))))
    return RoadLevel(gq_n0=g, ci95=ci, iso_class=iso_class_of(g), log_likelihood=l0)


#: The model check's level: the probability that it says "not consistent" on a log the model explains, shared
#: equally by its three tests (Bonferroni: each at a third of it).
CHECK_LEVEL = 0.05


def consistency(est: Estimate | Forward, sensors: Sequence[str], lags: int = 20, level: float = CHECK_LEVEL) -> dict[str, Any]:
    """The model check (docs/how-to/recorded-data.md) of a log's innovations.

    Three tests, each at `level / 3`, so that the verdict says "not consistent" on a log the model explains with
    probability at most `level` (Bonferroni; measured: `benchmarks/bench_model_check.py`): the mean NIS against its
    two-sided band (chi-square of the log's degrees of freedom over its samples); each sensor's normalised
    innovation variance `mean(nu^2 / S_ii)` against its two-sided band (Bonferroni over the sensors); the
    innovations' whiteness (each sensor's normalised innovations at lags 1..`lags` against the family's bound,
    Bonferroni over sensors and lags, normal approximation of the correlation). The verdict names the sensors whose
    innovations are too large (or too small), and for whiteness the sensor and the lag.

    Parameters
    ----------
    est : Estimate or Forward
        The filter's output on the log.
    sensors : sequence of str
        The sensor names, in column order.
    lags : int
        Largest lag of the whiteness test.
    level : float
        The verdict's false-alarm probability.

    Returns
    -------
    dict
        The `consistency` block of `estimate.json` (docs/reference/outputs.md).
    """
    from scipy.special import chdtri, ndtri

    test_level = level / 3.0
    have = est.dof > 0
    n_s = int(have.sum())
    total = int(est.dof.sum())
    nis_mean = float(est.nis[have].mean()) if n_s else float("nan")
    band95 = (float(chdtri(total, 0.975) / n_s), float(chdtri(total, 0.025) / n_s))
    band = (float(chdtri(total, 1.0 - test_level / 2) / n_s), float(chdtri(total, test_level / 2) / n_s))
    m = len(sensors)
    z = est.innovations / est.innovation_std  # (NaN where missing)
    per_sensor = test_level / max(m, 1)
    nvar: dict[str, float] = {}
    too_large, too_small = [], []
    rho_max, n_min, worst = 0.0, None, ("", 0)
    for i, s in enumerate(sensors):
        zi = z[:, i]
        ok = np.isfinite(zi)
        ni = int(ok.sum())
        v = float(np.mean(zi[ok] ** 2)) if ni else float("nan")
        nvar[s] = v
        lo_i, hi_i = chdtri(ni, 1.0 - per_sensor / 2) / ni, chdtri(ni, per_sensor / 2) / ni
        if v > hi_i:
            too_large.append(f"{s} ({v:.3g} > {hi_i:.3g})")
        elif v < lo_i:
            too_small.append(f"{s} ({v:.3g} < {lo_i:.3g})")
        zz = np.where(ok, zi, 0.0)
        for lag in range(1, lags + 1):
            pairs = ok[lag:] & ok[:-lag]
            npairs = int(pairs.sum())
            if npairs < 2:
                continue
            r = float(np.dot(zz[lag:], zz[:-lag]) / np.sqrt(np.dot(zz[lag:] ** 2, pairs) * np.dot(zz[:-lag] ** 2, pairs)))
            if abs(r) > rho_max:
                rho_max, worst = abs(r), (s, lag)
            n_min = npairs if n_min is None else min(n_min, npairs)
    nn = max(n_min or 1, 1)
    bound = float(1.96 / np.sqrt(nn))
    family = float(ndtri(1.0 - test_level / 2 / (lags * max(m, 1))) / np.sqrt(nn))
    reasons = []
    if too_large:
        reasons.append("innovations too large on " + ", ".join(too_large))
    if too_small:
        reasons.append("innovations too small on " + ", ".join(too_small))
    if not band[0] <= nis_mean <= band[1]:
        reasons.append(f"NIS mean {nis_mean:.4g} outside its band [{band[0]:.4g}, {band[1]:.4g}]")
    if rho_max > family:
        reasons.append(f"innovations not white on {worst[0]} at lag {worst[1]} (|rho| {rho_max:.3g} > {family:.3g})")
    return {
        "nis_mean": nis_mean,
        "nis_band95": [band95[0], band95[1]],
        "nis_band": [band[0], band[1]],
        "whiteness_max": rho_max,
        "whiteness_sensor": worst[0] or None,
        "whiteness_lag": worst[1] or None,
        "whiteness_bound": bound,
        "whiteness_bound_family": family,
        "normalised_innovation_var": nvar,
        "levels": {"verdict": level, "nis_mean": test_level, "innovation_var": test_level, "whiteness": test_level},
        "consistent": not reasons,
        "reason": "; ".join(reasons) if reasons else "the model explains the log",
    }
