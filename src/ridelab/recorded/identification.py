"""Identification: the vehicle from its own logs (docs/how-to/identification.md) — maximum likelihood over free scenario
keys, with standard errors, an identifiability check and cross-validation (`identify`).

**The likelihood is the debiased Whittle likelihood** (Sykulski et al. 2019, "The debiased Whittle likelihood",
Biometrika 106(2)) of the sensors' tapered segment periodograms. Each sensor's mean is subtracted and the sensor
prewhitened by a fixed filter `a` fitted to it (Yule-Walker AR(8): `y_f(t) = sum_j a_j y(t - j)`, undefined
where a sample it uses is missing); each log is cut into half-overlapping segments of `L` samples
(`SEGMENT_S`, `segment_length`), tapered by a periodic Hann window `h` (`sum h^2 = 1`) times each
sensor's sample pattern (0 where `y_f` is undefined: `w_a(t)`) and transformed,
`d_k,a = sum_t w_a(t) y_f,a(t) e^(-j w_k t)` at `w_k = 2 pi k / L`; then:

```text
l(theta) = - sum_segments sum_k [ m log pi + log det I_k(theta) + d_k^H I_k(theta)^-1 d_k ],   k = 2, 4, .. < L/2
```

where `I_k,ab = E[d_k,a d_k,b^*] = sum_|tau|<L c_ab(tau) G_ab(tau) e^(-j w_k tau)` is the *expected* periodogram
under the model: `c` the prewhitened sensors' autocovariance, `G_ab(tau) = sum_s w_a(s + tau) w_b(s)` the
tapers'. Why not the plain Whittle form `I_k = S(w_k)`: the half car's sensor spectrum is nearly rank one (one
road, seen by the front axle and, delayed, by the rear) and the wheelbase delay turns its direction every `1/tau`
Hz; a finite record smears that direction into the orthogonal one where only the sensors' noise lives, and on data
drawn from the model itself the whitened plain periodogram is 5-50x its expectation (tapering alone: 2-3x), which
biases every estimate. `E[d d^H]` includes that smearing, and the gaps, exactly, so the score has mean zero at the
truth. Why prewhiten: a scattered missing sample makes the sample pattern broadband, and without it the power of the
low frequencies leaks through it over the band (gq on a log with 1 % empty cells: errors of 3-8 % beside a reported
0.6 %, measured; within 1.5 % with it) — still, scattered gaps cost information on the cross-sensor structure: with
the example logger's faults the springs' std is 5-10x a complete log's (a dropout costs only its length).

`c` comes from the spectrum `S(w)` of the same exact discrete model the estimator filters with
(`ridelab.recorded.estimation.log_model`: the vehicle and the OU road discretised exactly at the log's period, the
rear axle's road the front's delayed, each stored piece with its ends and moments), evaluated on its core: a delay
line entry `j` samples old is `z^-(j-1)` times the ring's newest entry, so the wheelbase delay enters exactly as
`e^(-j w (j-1))` and `S` is a small core-sized solve per frequency; `c` is its inverse FFT
(`autocovariance`, with the prewhitening's `A_a(w) S_ab(w) A_b(w)^*`).

Why this and not the filter's innovations (the time-domain form, which handles gaps without loss): per evaluation
this costs ~8 000 core solves and `L/4` 6x6 factorisations per segment pattern (a 120 s, 500 Hz log: ~0.1 s),
the log itself is transformed once; the time-domain filter costs `O(N n^2 m)` with `n` ~ 470 states at 500 Hz
(~20 s per evaluation, `benchmarks/bench_estimate.py`), and a fit needs ~200 evaluations. Its other prices: (1)
the offsets move only frequency 0, which the Hann taper keeps within bins 0 and 1 — left out, so the offsets drop
out and are estimated apart as the sensors' means; (2) the ordinates of overlapping tapered segments and of
neighbouring bins are correlated (only the even bins are used, which keeps that small): the Hessian of `l` counts
them as independent, so the standard errors are the sandwich `kappa * H^-1` with `kappa` the taper's variance
factor (`segment_taper`, 1.14) — exact where the spectrum is smooth over a few bins, and checked for coverage
in `benchmarks/bench_identify.py`; (3) with logged actuator forces their response `T(w_k) u_k` is subtracted from
each segment's transform, which neglects the forces' transient across the segment's edges and gaps (passive logs
are exact).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.recorded.estimation import LogModel, log_model
from ridelab.recorded.logs import Log
from ridelab.scenario.schema import Scenario

__all__ = [
    "Identified", "identify", "identify_scenario", "identified_toml", "LogSpectra", "log_spectra",
    "Likelihood", "spectral_nis",
]

#: The segments' length [s] (rounded to a power of two of samples; shorter for a log under three segments): the
#: longer, the less the record smears the wheelbase delay's turning direction (the tyres' std on two 120 s logs at
#: 500 Hz: 0.36 % with 4 s, 0.29 % with 8 s, 0.20 % with 16 s, 0.12 % with 32 s; the springs' unchanged, measured).
SEGMENT_S = 32.0
#: The shortest final segment a log may give [s] (a log must hold three half-overlapping ones).
MIN_SEGMENT_S = 4.0
#: The search's first stages' segment lengths [s]: short segments smooth the likelihood (broad resonances, cheap
#: evaluations) and bring a start that is several times off near the estimate; the last stage uses SEGMENT_S.
COARSE_SEGMENTS_S = (1.0,)
#: The autocovariance is taken from the density on a grid of this span [s] at first (at most twice the segment),
#: doubled while its value at half the span exceeds ALIAS_RTOL of its value at 0 (`autocovariance`).
AUTOCOVARIANCE_S = 16.0
ALIAS_RTOL = 1e-5
#: An eigenvalue of the Fisher information below this fraction of the largest: a direction the logs cannot see.
IDENTIFIABLE_RTOL = 1e-10
#: The step in `log theta` of the spectra's central differences (gradient, Fisher information).
DERIVATIVE_STEP = 1e-4
#: The step in `log theta` of the observed information's second differences of the log-likelihood.
HESSIAN_STEP = 2e-3
#: The order of each sensor's prewhitening filter (Yule-Walker AR): a missing sample then leaves out this many
#: more, but a flat spectrum leaks no power through the gaps (see `log_spectra`).
PREWHITENING_ORDER = 8
#: The search's iteration limit and the largest change of any `log theta` in one iteration.
MAX_ITERATIONS = 60
MAX_LOG_STEP = 0.7
#: Convergence: the Newton decrement `g' F^-1 g` (the likelihood still to gain, x2) below this.
DECREMENT_TOL = 1e-6

#: Physical bounds of the free keys by the key's kind (SI): the search stays inside.
BOUNDS: dict[str, tuple[float, float]] = {
    "mass": (1.0, 1e5),  # [kg]
    "inertia": (1.0, 1e6),  # [kg m^2]
    "spring": (1e2, 1e8),  # [N/m]
    "tyre": (1e3, 1e9),  # [N/m]
    "damper": (1.0, 1e7),  # [N s/m]
    "cg_to": (0.05, 20.0),  # [m]
    "gq_n0": (1e-9, 1e-1),  # [m^3]
}


def bounds_of(key: str, start: float) -> tuple[float, float]:
    """The search's bounds of `key` [SI]: `BOUNDS` by the key's kind, else (a sensor noise std, any other
    vehicle key) `start / 1000 .. start * 1000`.
    """
    name = key.rsplit(".", 1)[-1]
    for kind, b in BOUNDS.items():
        if kind in name:
            return b
    return start / 1e3, start * 1e3


@dataclass(frozen=True)
class CoreSpectrum:
    """The sampled sensors' spectral model of a `LogModel` on its core (no ring buffers).

    `x_c[k+1] = sum_l A_l x_c[k-l] + Gu u[k] + w`, `y = sum_l C_l x_c[k-l] + Du u[k-1] + v`: `A` (n_lags,
    n_c, n_c) and `C` (n_lags, m, n_c) per delay `l` [samples] in `lags`; `Q` (n_c, n_c) the core's noise,
    `R` (m,) the sensors'; `Gu` (n_c, n_f), `Du` (m, n_f) the logged forces' paths.
    """

    lags: Array
    A: Array
    C: Array
    Q: Array
    R: Array
    Gu: Array
    Du: Array

    def _resolvent(self, omega: Array) -> tuple[Array, Array, Array]:
        """`z = e^{j w}`, `M(z) = z I - A(z)` (n_w, n_c, n_c) and `C(z)` (n_w, m, n_c)."""
        w = np.asarray(omega, dtype=float)
        z = np.exp(1j * w)
        zl = np.exp(-1j * np.outer(w, self.lags.astype(float)))  # (n_w, n_lags): z^-l
        n_c, m = self.A.shape[1], self.C.shape[1]
        M = -(zl @ self.A.reshape(self.lags.size, -1)).reshape(w.size, n_c, n_c)
        M[:, np.arange(n_c), np.arange(n_c)] += z[:, None]
        Cz = (zl @ self.C.reshape(self.lags.size, -1)).reshape(w.size, m, n_c)
        return z, M, Cz

    def force_response(self, omega: Array) -> Array:
        """The sensors' response to the forces, `C(z) (z I - A(z))^-1 Gu + Du z^-1`, shape (n_w, m, n_f)."""
        z, M, Cz = self._resolvent(omega)
        G = np.linalg.solve(M, np.broadcast_to(self.Gu, (z.size, *self.Gu.shape)))
        return np.asarray(Cz @ G + self.Du[None] / z[:, None, None])

    def density(self, omega: Array) -> Array:
        """`S(w) = C(z) (z I - A(z))^-1 Q (.)^H C(z)^H + diag(R)`, `z = e^{j w}`; shape (n_w, m, m) [sensor
        units^2 per (rad/sample)/(2 pi)]: `c(0) = (1/2 pi) integral of S over (-pi, pi)`.
        """
        _, M, Cz = self._resolvent(omega)
        T = np.swapaxes(np.linalg.solve(np.swapaxes(M, 1, 2), np.swapaxes(Cz, 1, 2)), 1, 2)  # C(z) (zI - A(z))^-1
        S = T @ (0.5 * (self.Q + self.Q.T)) @ np.conj(np.swapaxes(T, 1, 2))
        return np.asarray(S + np.diag(self.R)[None])


def core_spectrum(model: LogModel) -> CoreSpectrum:
    """The `CoreSpectrum` of `model`: every ring entry replaced by the ring's newest entry, delayed."""
    base, N, R = model.ring
    core = list(map(int, model.core_rows))
    pos = {c: i for i, c in enumerate(core)}
    n, n_c, m = model.n, len(core), len(model.sensors)

    def where(col: int) -> tuple[int, int]:
        """(core index, delay) of state `col`: a core row itself, or a ring entry j: the ring's head j - 1 ago."""
        if col in pos:
            return pos[col], 0
        if N and base <= col < base + R * N:
            r, j = divmod(col - base, N)
            return pos[base + r * N], j
        raise ValueError(f"state {model.states[col]} is neither a core row nor a ring entry")

    offsets = {i for i, s in enumerate(model.states) if s.startswith("offset_")}
    entries_A: dict[int, Array] = {}
    for b, col in enumerate(model.cols):
        i, lag = where(int(col))
        entries_A.setdefault(lag, np.zeros((n_c, n_c)))[:, i] += model.Fc[:, b]
    entries_C: dict[int, Array] = {}
    for col in range(n):
        if col in offsets or not np.any(model.H[:, col]):
            continue
        i, lag = where(col)
        entries_C.setdefault(lag, np.zeros((m, n_c)))[:, i] += model.H[:, col]
    lags = np.array(sorted(set(entries_A) | set(entries_C)), dtype=np.int64)
    A = np.array([entries_A.get(int(lag), np.zeros((n_c, n_c))) for lag in lags])
    C = np.array([entries_C.get(int(lag), np.zeros((m, n_c))) for lag in lags])
    return CoreSpectrum(lags=lags, A=A, C=C, Q=model.Q, R=model.R, Gu=model.Gu, Du=model.Du)


# --- the data: tapered segments --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Taper:
    """A segment's Hann taper and the bins used.

    Parameters
    ----------
    h : array, shape (L,)
        The periodic Hann window scaled to `sum h^2 = 1`.
    bins : array of int, shape (n_b,)
        The even bins `2, 4, .. < L/2` (bin 0 and 1 hold the offsets).
    kappa : float
        The variance factor of a sum over the used ordinates of every half-overlapping segment
        (`segment_taper`).
    """

    h: Array
    bins: Array
    kappa: float

    @property
    def L(self) -> int:
        """Samples per segment."""
        return int(self.h.size)


def segment_length(period: float, n: int, segment_s: float = SEGMENT_S) -> int:
    """Samples per segment: the power of two nearest `segment_s / period`, halved until the log of `n` samples
    holds three half-overlapping segments (at least 64).
    """
    L = int(2 ** max(6, round(np.log2(segment_s / period))))
    while L > 64 and 2 * L > n:
        L //= 2
    return L


def segment_taper(L: int) -> Taper:
    """The `Taper` of segments of `L` samples.

    `kappa`: a smooth weighting `sum_p sum_k w_k |d_pk|^2` over segments starting every `L/2` and the even
    bins has the variance of `kappa` independent ordinates' sum, `kappa = sum_(Delta, j) |G(j, Delta)|^2` over
    the segments' offsets `Delta` in `{0, +-L/2}` and the bins' offsets `j` even, with
    `G(j, Delta) = sum_u h_u h_(u - Delta) e^(-2 pi i j u / L)` (the normalised covariance of two ordinates of a
    spectrum flat over a few bins; Percival & Walden 1993, sec. 6.17).
    """
    h = np.sin(np.pi * np.arange(L) / L) ** 2  # (the periodic Hann window, 0.5 - 0.5 cos(2 pi t / L))
    h = h / np.sqrt(np.sum(h**2))
    kappa = 0.0
    even = np.arange(0, L, 2)
    for delta in (0, L // 2):
        w = h * np.concatenate([np.zeros(delta), h[: L - delta]])  # h_u h_(u - Delta)
        G = np.fft.fft(w)[even]
        kappa += (1.0 if delta == 0 else 2.0) * float(np.sum(np.abs(G) ** 2))
    return Taper(h=h, bins=np.arange(2, L // 2 - 1, 2), kappa=kappa)


@dataclass(frozen=True)
class SegmentClass:
    """Segments of one log that share their sensors' sample pattern (every complete segment: one class).

    With `w_a(t) = h_t` where sensor `a` has a sample and 0 where not (the missing samples zero-filled),
    `E[d_k,a d_k,b^*] = sum_tau c_ab(tau) G_ab(tau) e^(-j w_k tau)`, `G_ab(tau) = sum_s w_a(s + tau) w_b(s)`.

    Parameters
    ----------
    G_pos : array, shape (L, m, m) or (L, 1, 1)
        `G(tau)`, `tau = 0 .. L-1`.
    G_neg : array, shape like G_pos
        `G(tau - L)`, `tau = 0 .. L-1` (0 at `tau = 0`).
    D : array, shape (P, n_b, m)
        The sensors' transforms `d_k` [SI].
    U : array, shape (P, n_b, n_f)
        The logged forces' [N] (zeros: a passive log).
    gram : array, shape (n_b, m, m)
        `sum_segments d_k d_k^H`.
    """

    G_pos: Array
    G_neg: Array
    D: Array
    U: Array
    gram: Array

    @property
    def n_segments(self) -> int:
        """Segments in the class."""
        return int(self.D.shape[0])


@dataclass(frozen=True)
class LogSpectra:
    """One log in the frequency domain: the tapered transforms of its segments.

    Parameters
    ----------
    file : str
        The log's file.
    period : float
        Sample period [s].
    speed : float
        Vehicle speed [m/s].
    sensors : tuple of str
        The sensors in the likelihood (those the log has: a column never logged drops out).
    taper : Taper
        The segments' data taper.
    classes : tuple of SegmentClass
        The segments grouped by their pattern of missing samples.
    n_samples : int
        The log's samples (time points) inside the segments used.
    means : array, shape (m,)
        Each sensor's mean over its logged samples (the offset estimate) [SI].
    counts : array of int, shape (m,)
        The samples in each mean.
    prewhitening : array, shape (m, p+1)
        Each sensor's prewhitening filter `a` (the transforms are of `sum_j a_j y(t - j)`; the model's density is
        filtered the same way).
    """

    file: str
    period: float
    speed: float
    sensors: tuple[str, ...]
    taper: Taper
    classes: tuple[SegmentClass, ...]
    n_samples: int
    means: Array
    counts: Array
    prewhitening: Array

    def response(self, omega: Array) -> Array:
        """The prewhitening filters' response (`filter_response`), shape (n_w, m)."""
        return filter_response(self.prewhitening, omega)

    @property
    def n_segments(self) -> int:
        """Segments used."""
        return sum(c.n_segments for c in self.classes)

    @property
    def passive(self) -> bool:
        """No logged force (the grams are the whole data)."""
        return not any(np.any(c.U) for c in self.classes)


def filter_response(a: Array, omega: Array) -> Array:
    """Each sensor's filter response `A_a(w) = sum_j a_aj e^(-j w j)` (a: (m, p+1)), shape (n_w, m)."""
    return np.exp(-1j * np.outer(omega, np.arange(a.shape[1]))) @ a.T


def _lag_windows(w: Array) -> tuple[Array, Array]:
    """`G(tau)` and `G(tau - L)` (`tau = 0 .. L-1`) of the masked tapers `w` (L, m), shapes (L, m, m)."""
    L = w.shape[0]
    W = np.fft.rfft(w, n=2 * L, axis=0)
    G = np.fft.irfft(W[:, :, None] * np.conj(W[:, None, :]), n=2 * L, axis=0)  # (2L, m, m): lags 0..L-1, -L..-1
    neg = np.zeros_like(G[:L])
    neg[1:] = G[L + 1 :]
    return np.ascontiguousarray(G[:L]), neg


def log_spectra(log: Log, sensors: Sequence[str], segment_s: float = SEGMENT_S,
                prewhitening_order: int = PREWHITENING_ORDER, min_segment_s: float = 0.0) -> LogSpectra:  # fmt: skip
    """The `LogSpectra` of `log` for `sensors`, in half-overlapping segments.

    Sensors the log never has a sample of are left out. In segments of `segment_length` samples, each sensor's
    mean is subtracted, its missing samples (empty cells, lost rows, dropouts) zero-filled and carried into the
    expected periodogram as the segment's sample pattern (`SegmentClass`); a segment where a sensor has fewer than
    half its samples is left out.

    Parameters
    ----------
    log : Log
        The recorded samples.
    sensors : sequence of str
        The sensors of the likelihood.
    segment_s : float
        Segment length [s] (shortened for a short log).
    prewhitening_order : int
        Order `p` of each sensor's prewhitening filter.
    min_segment_s : float
        The shortest segment accepted [s].

    Returns
    -------
    LogSpectra
        The log's segment transforms.

    Raises
    ------
    ScenarioError
        Naming the file: no sensor logged, a log too short for three half-overlapping segments of
        `min_segment_s`, or not one segment with every sensor at least half there.
    """
    used = tuple(s for s in sensors if np.isfinite(log.sensors[s]).any())
    if not used:
        raise ScenarioError(str(log.file), "no sensor samples", "a log with at least one sensor logged")
    L = segment_length(log.period, log.n - prewhitening_order, segment_s)
    if L * log.period < min_segment_s:
        raise ScenarioError(str(log.file), f"{log.n * log.period:.1f} s", f"a log of at least {2 * min_segment_s:g} s "
                            f"(three half-overlapping segments of {min_segment_s:g} s: the body's modes, ~1 Hz, need "
                            "that resolution)")  # fmt: skip
    taper = segment_taper(L)
    Y = np.column_stack([log.sensors[s] for s in used])
    logged = np.isfinite(Y)
    counts = logged.sum(axis=0)
    means = np.where(logged, Y, 0.0).sum(axis=0) / np.maximum(counts, 1)
    a = np.array([_prewhitening_filter(Y[:, j] - means[j], prewhitening_order) for j in range(len(used))])  # (m, p+1)
    Yf, fin = _prewhiten(np.where(logged, Y - means, np.nan), a)
    Y0 = np.where(fin, Yf, 0.0)
    p = prewhitening_order  # (the filter's first samples are undefined: the segments start after them)
    starts = [s for s in range(p, log.n - L + 1, L // 2) if fin[s : s + L].mean(axis=0).min() >= 0.5]
    if not starts:
        raise ScenarioError(str(log.file), f"{log.n * log.period:.1f} s", f"at least one stretch of {L * log.period:.2f} s "
                            f"({L} samples) with every sensor ({', '.join(used)}) at half its samples or more")  # fmt: skip
    h = taper.h[:, None]
    nf = log.forces.shape[1]
    groups: dict[bytes, list[int]] = {}
    for s in starts:
        groups.setdefault(b"" if fin[s : s + L].all() else fin[s : s + L].tobytes(), []).append(s)
    classes = []
    covered = np.zeros(log.n, dtype=bool)
    for key, ss in groups.items():
        D = np.array([np.fft.fft(h * Y0[s : s + L], axis=0)[taper.bins] for s in ss])
        Useg = np.array([log.forces[s : s + L] for s in ss])
        U = (np.fft.fft(Useg * h[None], axis=1)[:, taper.bins] if np.any(Useg)
             else np.zeros((len(ss), taper.bins.size, nf)))  # fmt: skip
        G_pos, G_neg = _lag_windows(h if not key else h * fin[ss[0] : ss[0] + L])
        if not key:
            G_pos, G_neg = G_pos[:, :1, :1], G_neg[:, :1, :1]  # (one taper for every sensor pair)
        classes.append(SegmentClass(G_pos=G_pos, G_neg=G_neg, D=D, U=U, gram=np.einsum("pka,pkb->kab", D, np.conj(D))))
        for s in ss:
            covered[s : s + L] = True
    n_samples = int(covered.sum())
    return LogSpectra(file=str(log.file), period=log.period, speed=log.speed, sensors=used, taper=taper,
                      classes=tuple(classes), n_samples=n_samples, means=means, counts=counts, prewhitening=a)  # fmt: skip


def _prewhitening_filter(y: Array, order: int) -> Array:
    """The Yule-Walker AR(`order`) prediction-error filter `[1, -phi_1, .., -phi_p]` of a demeaned sensor (NaN
    where missing: each lag's autocovariance over the pairs logged), shape (order + 1,).
    """
    from scipy.linalg import solve_toeplitz

    ok = np.isfinite(y)
    y0 = np.where(ok, y, 0.0)
    r = np.array([np.dot(y0[: y.size - k], y0[k:]) / max(1, int(np.sum(ok[: y.size - k] & ok[k:])))
                  for k in range(order + 1)])  # fmt: skip
    if r[0] <= 0:
        return np.concatenate([[1.0], np.zeros(order)])
    if order == 0:
        return np.ones(1)
    r[1:] *= 1.0 - 1e-9  # (a positive definite Toeplitz system for any sequence of estimates)
    phi = solve_toeplitz(r[:order], r[1:])
    return np.concatenate([[1.0], -phi])


def _prewhiten(Y: Array, a: Array) -> tuple[Array, Array]:
    """`y_f(t) = sum_j a_j y(t - j)` per sensor (Y: (n, m) with NaN where missing, a: (m, p+1)) and where it is
    defined (every sample it uses logged): shapes (n, m), (n, m).
    """
    n, m = Y.shape
    p = a.shape[1] - 1
    ok = np.isfinite(Y)
    Y0 = np.where(ok, Y, 0.0)
    out = np.zeros((n, m))
    fin = np.ones((n, m), dtype=bool)
    fin[:p] = False
    for j in range(p + 1):
        out[j:] += a[:, j] * Y0[: n - j]
        fin[j:] &= ok[: n - j]
    return out, fin


# --- the model: expected periodograms -------------------------------------------------------------------------------


def density_grid(spectrum: CoreSpectrum, period: float, L: int) -> Array:
    """The density `S(2 pi q / M)`, `q = 0 .. M/2`, shape (M/2 + 1, m, m), on the grid of
    `autocovariance`: `M` the power of two spanning `AUTOCOVARIANCE_S` (at most `2 L`), doubled
    while a sensor's `|c(M/2)|` exceeds `ALIAS_RTOL` of its `c(0)`.
    """
    M = int(min(2 * L, 2 ** np.ceil(np.log2(AUTOCOVARIANCE_S / period))))
    while True:
        S = spectrum.density(2 * np.pi * np.arange(M // 2 + 1) / M)  # w in [0, pi]: a real process's half
        if M >= 2 * L:
            return S
        diag = np.abs(np.fft.irfft(np.real(np.diagonal(S, axis1=1, axis2=2)), n=M, axis=0))  # (M, m): c_aa(tau)
        if (diag[M // 2] <= ALIAS_RTOL * diag[0]).all():
            return S
        M *= 2


def autocovariance(spectrum: CoreSpectrum, period: float, L: int, prewhitening: Array | None = None,
                   grid: Array | None = None) -> tuple[Array, Array]:  # fmt: skip
    """The sensors' autocovariance `c(tau)` for segments of `L` samples: `c_pos[tau] = c(tau)` and
    `c_neg[tau] = c(tau - L)`, `tau = 0 .. L-1`, shapes (L, m, m) [SI^2]; of the prewhitened sensors with
    `prewhitening` (m, p+1) (`LogSpectra`): `A_a(w) S_ab(w) A_b(w)^*`.

    `c(tau) = (1/M) sum_q S(2 pi q / M) e^(j 2 pi q tau / M)`, the inverse FFT of the density on `M` points
    (`density_grid`, or `grid` if given: its result, shared by logs of one period and speed): the
    autocovariance aliased at `M` lags, taken for `|tau| < M/2` (all `|tau| < L` when `M = 2 L`). The half
    car at 16 s: `|c(M/2)|` below 4e-6 of `c(0)` (its slowest mode, the road's, is barely seen by the sensors);
    the coarse stages' 2 s segments stop at `M = 2 L`, aliased by ~2e-2 — they only bring the search's start.
    """
    S = density_grid(spectrum, period, L) if grid is None else grid
    M = 2 * (S.shape[0] - 1)
    if prewhitening is not None:
        A = filter_response(prewhitening, 2 * np.pi * np.arange(M // 2 + 1) / M)  # (n_w, m)
        S = A[:, :, None] * S * np.conj(A[:, None, :])
    c = np.fft.irfft(S, n=M, axis=0)  # (M, m, m): c(tau), tau = 0 .. M-1 (negative lags at the end)
    K = min(L, M // 2 + (1 if M == 2 * L else 0))  # (lags |tau| < K; all of them when M = 2L)
    pos = np.zeros((L, *c.shape[1:]))
    neg = np.zeros_like(pos)
    pos[:K] = c[:K]
    k = np.arange(max(1, L - K + 1), L)  # tau - L in -(K-1) .. -1
    neg[k] = c[M + k - L]
    return pos, neg


def expected_periodogram(c: tuple[Array, Array], taper: Taper, cls: SegmentClass) -> Array:
    """`I_k = E[d_k d_k^H] = sum_(|tau| < L) c(tau) G(tau) e^(-j w_k tau)` at the taper's bins for a segment
    class (`SegmentClass`; `c` from `autocovariance`), shape (n_b, m, m): the lags `-(L-1) .. -1`
    folded onto `1 .. L-1` for an FFT of `L` points.
    """
    b = c[0] * cls.G_pos + c[1] * cls.G_neg
    Ik = np.fft.fft(b, axis=0)[taper.bins]
    return 0.5 * (Ik + np.conj(np.swapaxes(Ik, 1, 2)))


# --- the scenario's keys ----------------------------------------------------------------------------------------

_FREE_FORMS = "vehicle.<key>, road.gq_n0 or kalman.noise_std.<sensor>"


def value_of(sc: Scenario, key: str) -> float:
    """A free key's value in the scenario (the start of the search) [SI].

    Raises
    ------
    ScenarioError
        A key that is not one of the free forms, or not of the scenario's vehicle or sensors.
    """
    section, _, name = key.partition(".")
    if section == "vehicle":
        params = sc.vehicle.params().as_dict()
        if name not in params:
            known = ", ".join("vehicle." + k for k in params)
            raise ScenarioError("--free", key, f"a key of the {sc.vehicle.model} car: {known}")
        return float(params[name])
    if key == "road.gq_n0":
        return sc.road.resolved_gq_n0()
    if key.startswith("kalman.noise_std."):
        s = key.split(".", 2)[2]
        if s not in sc.kalman.sensors:
            raise ScenarioError("--free", key, f"a sensor of [kalman] sensors: {', '.join(sc.kalman.sensors)}")
        return float(dict(zip(sc.kalman.sensors, sc.kalman.resolved_noise_std(), strict=True))[s])
    raise ScenarioError("--free", key, _FREE_FORMS)


def with_values(sc: Scenario, values: dict[str, float]) -> Scenario:
    """The scenario with the keys `values` set [SI] (`value_of`'s forms)."""
    veh: dict[str, float] = {}
    road: dict[str, Any] = {}
    noise: dict[str, float] = {}
    for key, v in values.items():
        section, _, name = key.partition(".")
        if section == "vehicle":
            veh[name] = float(v)
        elif key == "road.gq_n0":
            road = {"gq_n0": float(v), "iso_class": None}
        elif key.startswith("kalman.noise_std."):
            noise[key.split(".", 2)[2]] = float(v)
        else:
            raise ScenarioError("--free", key, _FREE_FORMS)
    out = sc
    if veh:
        out = out.model_copy(update={"vehicle": out.vehicle.model_copy(update=veh)})
    if road:
        out = out.model_copy(update={"road": out.road.model_copy(update=road)})
    if noise:
        std = dict(zip(out.kalman.sensors, out.kalman.resolved_noise_std(), strict=True))
        std.update(noise)
        out = out.model_copy(update={"kalman": out.kalman.model_copy(update={"noise_std": [std[s] for s in out.kalman.sensors]})})
    return out


# --- the likelihood -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Group:
    """Logs sharing a period, a speed and a sensor set: one model evaluation serves them."""

    period: float
    speed: float
    sensors: tuple[str, ...]
    logs: tuple[int, ...]


class Likelihood:
    """The debiased Whittle log-likelihood (module docstring) of logs over free keys, as a function of `z = log theta`.

    `z` has shape (n_keys,); the last few model evaluations are cached by `z`. The data are blocks: one per
    segment class of each log (`SegmentClass`), in order.

    Parameters
    ----------
    sc : Scenario
        The fixed keys' values (and the free keys' starts).
    keys : sequence of str
        The free keys (`value_of`).
    data : sequence of LogSpectra
        The logs in the frequency domain.
    """

    def __init__(self, sc: Scenario, keys: Sequence[str], data: Sequence[LogSpectra]) -> None:
        self.sc, self.keys, self.data = sc, tuple(keys), tuple(data)
        groups: dict[tuple[float, float, tuple[str, ...]], list[int]] = {}
        for i, d in enumerate(self.data):
            groups.setdefault((round(d.period, 12), round(d.speed, 9), d.sensors), []).append(i)
        self.groups = tuple(_Group(p, v, s, tuple(ix)) for (p, v, s), ix in groups.items())
        self.blocks = tuple((i, c) for i, d in enumerate(self.data) for c in d.classes)
        self._cache: dict[tuple[float, ...], list[tuple[Array, Array | None]]] = {}
        self.evaluations = 0

    def scenario(self, z: Array) -> Scenario:
        """The scenario at `z` (the free keys at `exp z`)."""
        return with_values(self.sc, dict(zip(self.keys, np.exp(np.asarray(z, dtype=float)), strict=True)))

    def model(self, z: Array, keep: bool = True) -> list[tuple[Array, Array | None]]:
        """Per block: `I_k` (n_b, m, m) and the forces' response `T(w_k)` (n_b, m, n_f) or None (passive);
        `keep`: cache it (the search's points; not the derivatives' neighbours).
        """
        key = tuple(np.round(np.asarray(z, dtype=float), 15))
        if key in self._cache:
            return self._cache[key]
        sc = self.scenario(z)
        car = sc.car()
        std = dict(zip(sc.kalman.sensors, sc.kalman.resolved_noise_std(), strict=True))
        per_log: dict[int, tuple[CoreSpectrum, tuple[Array, Array]]] = {}
        for g in self.groups:
            m = log_model(car, sc.road.spec(), g.speed, g.period, g.sensors, [std[s] for s in g.sensors], prior=False)
            spec = core_spectrum(m)
            grids: dict[int, Array] = {}
            for i in g.logs:
                d = self.data[i]
                if d.taper.L not in grids:
                    grids[d.taper.L] = density_grid(spec, g.period, d.taper.L)
                per_log[i] = (spec, autocovariance(spec, g.period, d.taper.L, d.prewhitening, grids[d.taper.L]))
        out: list[tuple[Array, Array | None]] = []
        forces: dict[int, Array | None] = {}
        for i, cls in self.blocks:
            d = self.data[i]
            spec, c = per_log[i]
            if i not in forces:
                wk = 2 * np.pi * d.taper.bins / d.taper.L
                forces[i] = None if d.passive else d.response(wk)[:, :, None] * spec.force_response(wk)
            out.append((expected_periodogram(c, d.taper, cls), forces[i]))
        self.evaluations += 1
        if keep:
            if len(self._cache) >= 4:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = out
        return out

    def per_log(self, z: Array, keep: bool = True) -> Array:
        """Each log's log-likelihood at `z`, shape (n_logs,) (`keep`: `model`'s)."""
        out = np.zeros(len(self.data))
        for (i, cls), (Ik, T) in zip(self.blocks, self.model(z, keep), strict=True):
            out[i] += _whittle(Ik, _gram(cls, T), cls.n_segments)
        return out

    def __call__(self, z: Array) -> float:
        """The log-likelihood of every log at `z`."""
        return float(self.per_log(z).sum())

    def derivatives(self, z: Array, step: float = DERIVATIVE_STEP) -> tuple[float, Array, Array]:
        """The log-likelihood, its gradient and the (expected) Fisher information at `z`, the expected
        periodograms' derivatives by central differences of `step`; per block:

        ```text
        dl/dz_i = sum_k [ -P tr(I^-1 dI_i) + tr(I^-1 dI_i I^-1 A_k) ]
        F_ij = P sum_k tr(I^-1 dI_i I^-1 dI_j)  (+ 2 Re sum_p (dT_i u)^H I^-1 (dT_j u) with logged forces)
        ```

        `P` the block's segments, `A_k = sum_p e_pk e_pk^H` (`e = d - T u`); shapes (), (n_keys,),
        (n_keys, n_keys).
        """
        z = np.asarray(z, dtype=float)
        n = z.size
        base = self.model(z)
        Ii = [np.linalg.inv(Ik) for Ik, _ in base]
        X: list[list[Array]] = [[] for _ in self.blocks]  # I^-1 dI_i per block
        dTu: list[list[Array]] = [[] for _ in self.blocks]
        for i in range(n):
            e = np.zeros(n)
            e[i] = step
            plus, minus = self.model(z + e, keep=False), self.model(z - e, keep=False)
            for j, (_, blk) in enumerate(self.blocks):
                X[j].append(Ii[j] @ ((plus[j][0] - minus[j][0]) / (2 * step)))
                Tp, Tm = plus[j][1], minus[j][1]
                if Tp is not None and Tm is not None:
                    dTu[j].append(np.einsum("kaf,pkf->pka", (Tp - Tm) / (2 * step), blk.U))
        ll, grad, F = 0.0, np.zeros(n), np.zeros((n, n))
        for j, ((_, cls), (Ik, T)) in enumerate(zip(self.blocks, base, strict=True)):
            P = cls.n_segments
            A = _gram(cls, T)
            ll += _whittle(Ik, A, P)
            E = cls.D - np.einsum("kaf,pkf->pka", T, cls.U) if T is not None else cls.D
            IiE = np.einsum("kab,pkb->pka", Ii[j], E)
            for a in range(n):
                grad[a] += float(np.real(-P * np.einsum("kaa->", X[j][a]) + np.einsum("kab,kba->", X[j][a] @ Ii[j], A)))
                if dTu[j]:
                    grad[a] += 2.0 * float(np.real(np.sum(np.conj(IiE) * dTu[j][a])))
                for b in range(a, n):
                    v = P * float(np.real(np.einsum("kab,kba->", X[j][a], X[j][b])))
                    if dTu[j]:
                        v += 2.0 * float(np.real(np.sum(np.conj(dTu[j][a]) * np.einsum("kab,pkb->pka", Ii[j], dTu[j][b]))))
                    F[a, b] += v
                    F[b, a] = F[a, b]
        return ll, grad, F

    def observed_information(self, z: Array, step: float = 1e-3) -> Array:
        """`-d^2 l / dz dz'` from the expected periodograms' first and second derivatives (`step` in
        `log theta`: central differences, the mixed ones forward), per block:

        ```text
        -d2l/dz_i dz_j = sum_k [ P tr(I^-1 I_ij) - P tr(X_j X_i) - tr(I^-1 I_ij I^-1 A)
                                 + tr((X_j X_i + X_i X_j) I^-1 A) ],   X_i = I^-1 I_i
        ```

        `n (n + 3) / 2` model evaluations, where `hessian`'s second differences of `l` take `2 n^2`
        (tested equal to it); with logged forces (their response moves with `z` too) `hessian`'s.
        """
        if not all(self.data[i].passive for i, _ in self.blocks):
            return -self.hessian(z)
        z = np.asarray(z, dtype=float)
        n = z.size
        base = [Ik for Ik, _ in self.model(z)]
        Ii = [np.linalg.inv(Ik) for Ik in base]
        E = np.eye(n) * step
        plus, first, second = [], [], {}
        for i in range(n):
            up = [Ik for Ik, _ in self.model(z + E[i], keep=False)]
            dn = [Ik for Ik, _ in self.model(z - E[i], keep=False)]
            plus.append(up)
            first.append([(u - d) / (2 * step) for u, d in zip(up, dn, strict=True)])
            second[i, i] = [(u - 2 * b + d) / step**2 for u, b, d in zip(up, base, dn, strict=True)]
        for i in range(n):
            for j in range(i):
                both = [Ik for Ik, _ in self.model(z + E[i] + E[j], keep=False)]
                second[i, j] = [(b2 - pi - pj + b) / step**2
                                for b2, pi, pj, b in zip(both, plus[i], plus[j], base, strict=True)]  # fmt: skip
        info = np.zeros((n, n))
        for blk, ((_, cls), Inv) in enumerate(zip(self.blocks, Ii, strict=True)):
            P, B = cls.n_segments, Inv @ cls.gram  # (B = I^-1 A)
            X = [Inv @ first[i][blk] for i in range(n)]
            for i in range(n):
                for j in range(i + 1):
                    Y = Inv @ second[i, j][blk]
                    v = (P * np.einsum("kaa->", Y) - P * np.einsum("kab,kba->", X[j], X[i]) - np.einsum("kab,kba->", Y, B)
                         + np.einsum("kab,kba->", X[j] @ X[i] + X[i] @ X[j], B))  # fmt: skip
                    info[i, j] += float(np.real(v))
                    info[j, i] = info[i, j]
        return info

    def hessian(self, z: Array, step: float = HESSIAN_STEP) -> Array:
        """`d^2 l / dz dz'` by second differences of the log-likelihood (`step` in `log theta`), shape
        (n_keys, n_keys): the observed information is its negative.
        """
        z = np.asarray(z, dtype=float)
        n = z.size
        f0 = self(z)
        E = np.eye(n) * step

        def f(x: Array) -> float:
            return float(self.per_log(x, keep=False).sum())

        H = np.zeros((n, n))
        for i in range(n):
            H[i, i] = (f(z + E[i]) - 2 * f0 + f(z - E[i])) / step**2
            for j in range(i):
                H[i, j] = H[j, i] = (f(z + E[i] + E[j]) - f(z + E[i] - E[j]) - f(z - E[i] + E[j])
                                     + f(z - E[i] - E[j])) / (4 * step**2)  # fmt: skip
        return H


def _gram(cls: SegmentClass, T: Array | None) -> Array:
    """`A_k = sum_p e_pk e_pk^H` with `e = d - T u` (the passive log's `d d^H` precomputed)."""
    if T is None:
        return cls.gram
    E = cls.D - np.einsum("kaf,pkf->pka", T, cls.U)
    return np.einsum("pka,pkb->kab", E, np.conj(E))


def _whittle(Ik: Array, A: Array, P: int) -> float:
    """`-sum_k [P (m log pi + log det I_k) + tr(I_k^-1 A_k)]` (`-inf` where an `I_k` is not positive
    definite).
    """
    m = Ik.shape[1]
    try:
        L = np.linalg.cholesky(Ik)
    except np.linalg.LinAlgError:  # (not a covariance: a model the search must not step to)
        return -np.inf
    logdet = 2.0 * np.log(np.abs(np.diagonal(L, axis1=1, axis2=2))).sum(axis=1)
    tr = np.real(np.einsum("kaa->k", np.linalg.solve(Ik, A)))
    return float(-(P * (m * np.log(np.pi) + logdet) + tr).sum())


def spectral_nis(lik: Likelihood, z: Array, i: int) -> tuple[float, float]:
    """Log `i`'s normalised spectral innovation statistic at `z`, and its 95 % half-width under the model.

    The statistic is `mean_(p,k) e_pk^H I_k^-1 e_pk / m` (the frequency domain's NIS per sensor: 1 where the
    model is right); the half-width `1.96 sqrt(kappa / (P n_b m))` (each ordinate a sum of `m` unit
    exponentials).

    Parameters
    ----------
    lik : Likelihood
        The likelihood of the logs.
    z : array, shape (n_keys,)
        The free keys' `log theta`.
    i : int
        The log's index in `lik`'s data.

    Returns
    -------
    nis : float
        The statistic [-].
    half_width : float
        Its 95 % half-width [-].
    """
    total, count, m = 0.0, 0, 1
    for (j, cls), (Ik, T) in zip(lik.blocks, lik.model(z), strict=True):
        if j != i:
            continue
        m = Ik.shape[1]
        total += float(np.real(np.einsum("kaa->", np.linalg.solve(Ik, _gram(cls, T)))))
        count += cls.n_segments * Ik.shape[0]
    d = lik.data[i]
    return total / (count * m), 1.96 * float(np.sqrt(d.taper.kappa / (count * m)))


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


# --- the search -----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SpectraPair:
    """One log's sensor PSD, measured (the segments' mean tapered periodogram) and the model's expectation of it.

    Parameters
    ----------
    file : str; sensors : tuple of str
    frequency_hz : array, shape (n_b,)
    measured : array, shape (n_b, m)
        The measured one-sided PSD [SI unit^2/Hz].
    model : array, shape (n_b, m)
        The identified model's expectation of it [SI unit^2/Hz].
    """

    file: str
    sensors: tuple[str, ...]
    frequency_hz: Array
    measured: Array
    model: Array


def spectra_pairs(lik: Likelihood, z: Array) -> tuple[SpectraPair, ...]:
    """Each log's `SpectraPair` at `z`: `2 h sum_classes diag(A_k) / (P |A(w_k)|^2)` and the same of
    `P I_k` (the prewhitening filter's gain divided out).
    """
    meas = [np.zeros((d.taper.bins.size, len(d.sensors))) for d in lik.data]
    model = [np.zeros_like(a) for a in meas]
    for (i, cls), (Ik, T) in zip(lik.blocks, lik.model(z), strict=True):
        meas[i] += np.real(np.diagonal(_gram(cls, T), axis1=1, axis2=2))
        model[i] += cls.n_segments * np.real(np.diagonal(Ik, axis1=1, axis2=2))
    out = []
    for d, a, b in zip(lik.data, meas, model, strict=True):
        gain = np.abs(d.response(2 * np.pi * d.taper.bins / d.taper.L)) ** 2  # (the prewhitening undone)
        out.append(SpectraPair(file=d.file, sensors=d.sensors, frequency_hz=d.taper.bins / (d.taper.L * d.period),
                               measured=2 * d.period * a / (d.n_segments * gain),
                               model=2 * d.period * b / (d.n_segments * gain)))  # fmt: skip
    return tuple(out)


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
        The standard error of `log theta` (sandwich, module docstring).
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
        The logs' samples (time points) inside the segments used.
    kappa : float
        The taper's variance factor applied to the inverse observed information.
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
            "method": {"likelihood": "debiased Whittle on Hann-tapered half-overlapping segments (even bins)",
                       "segment_s": float(self.segment_s), "kappa": float(self.kappa)},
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
    keys = tuple(keys)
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
    kappa = max(d.taper.kappa for d in data)
    H = lik.observed_information(z)
    try:
        np.linalg.cholesky(H)
        cov = kappa * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        converged = False
        message += "; the observed information is not positive definite there (not a maximum): the expected one used"
        cov = kappa * np.linalg.inv(lik.derivatives(z)[2])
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
    n_samples = sum(d.n_samples for d in data)
    return Identified(keys=keys, values=np.exp(z), log_std=sd, start=start, correlation=corr,
                      log_likelihood=lik(z), iterations=iterations, converged=converged, message=message,
                      n_samples=n_samples, kappa=kappa, segment_s=data[0].taper.L * data[0].period, offsets=offsets,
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
        m = log_model(car, sc.road.spec(), d.speed, d.period, d.sensors, [std[s] for s in d.sensors], prior=False)
        S0 = np.real(np.diagonal(core_spectrum(m).density(np.zeros(1))[0]))
        for j, s in enumerate(d.sensors):
            acc = total.setdefault(s, [0.0, 0.0, 0.0])
            acc[0] += d.means[j] * d.counts[j]
            acc[1] += d.counts[j]
            acc[2] += S0[j] * d.counts[j]  # (sum of n S0: var of the sum)
    return {s: (a / n, float(np.sqrt(v)) / n) for s, (a, n, v) in total.items()}
