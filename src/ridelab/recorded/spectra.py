"""A log's spectra for identification (docs/how-to/identification.md): the sensors prewhitened, cut into tapered
half-overlapping segments and transformed; the model's spectrum on its core, its autocovariance and the expected
periodogram of a segment with its gaps (see `ridelab.recorded.likelihood` for why).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.recorded.logs import Log
from ridelab.recorded.model import LogModel

__all__ = [
    "LogSpectra",
    "log_spectra",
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
#: The order of each sensor's prewhitening filter (Yule-Walker AR): a missing sample then leaves out this many
#: more, but a flat spectrum leaks no power through the gaps (see `log_spectra`).
PREWHITENING_ORDER = 8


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
