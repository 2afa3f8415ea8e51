"""Road profiles drawn from the ISO 8608 model: the exact Ornstein-Uhlenbeck sample, the harmonic sum and
the FFT synthesis (docs/explanation/method.md#road).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array
from ridelab.roads.spec import RoadSpec

__all__ = [
    "RoadProfile",
    "sample_ou_profile",
    "harmonic_profile",
    "fft_profile",
]


@dataclass(frozen=True)
class RoadProfile:
    """A road height profile along distance.

    Parameters
    ----------
    distance : array, shape (n_points,)
        Strictly increasing positions [m].
    height : array, shape (n_points,)
        Road height at those positions [m].
    """

    distance: Array
    height: Array

    def __post_init__(self) -> None:
        d = np.array(self.distance, dtype=float)
        h = np.array(self.height, dtype=float)
        if d.ndim != 1 or d.shape != h.shape or d.size < 2:
            raise ValueError("distance and height must be 1-D arrays of the same length >= 2")
        if np.any(np.diff(d) <= 0):
            raise ValueError("distance must be strictly increasing")
        d.setflags(write=False)
        h.setflags(write=False)
        object.__setattr__(self, "distance", d)
        object.__setattr__(self, "height", h)

    def at(self, s: Array) -> Array:
        """Height at positions `s` [m], linearly interpolated (exact at the samples)."""
        s = np.asarray(s, dtype=float)
        if s.size and (s.min() < self.distance[0] - 1e-9 or s.max() > self.distance[-1] + 1e-9):
            raise ValueError("positions outside the profile")
        return np.interp(s, self.distance, self.height)


def sample_ou_profile(spec: RoadSpec, positions: Array, rng: np.random.Generator) -> RoadProfile:
    """Exact sample of the ISO road at the given positions.

    Parameters
    ----------
    spec : RoadSpec
        The road: ISO level `Gq(n0)`, `n0`, cut-off and speed.
    positions : array, shape (n_points,)
        Strictly increasing [m].
    rng : numpy.random.Generator
        The road's random stream.

    Returns
    -------
    RoadProfile
        Heights from the stationary distribution at `positions[0]` and the
        exact OU transition between neighbours.
    """
    if spec.waviness != 2.0:
        raise ValueError(f"the OU road has waviness 2, not {spec.waviness:g} (the harmonic or FFT generator draws others)")
    s = np.asarray(positions, dtype=float)
    ds = np.diff(s)
    phi = np.exp(-spec.spatial_rate * ds)
    sd = np.sqrt(spec.variance * (1.0 - phi**2))
    xi = rng.standard_normal(s.size)
    q = np.sqrt(spec.variance) * xi[:1]
    # first-order recursion q[i+1] = phi_i q[i] + sd_i xi[i+1]
    from ridelab.compiled import run_compiled
    from ridelab.roads.kernels import ar1  # (numba is imported only by what runs compiled code)

    q = run_compiled(ar1, [np.ascontiguousarray(phi), q[:1], np.ascontiguousarray((sd * xi[1:])[None])])[0]
    return RoadProfile(distance=s, height=q)


def _band_power(spec: RoadSpec, lo: Array, hi: Array) -> Array:
    """`int_lo^hi G(n) dn` of the model PSD (`RoadSpec.model_psd`) [m^2], per band, in closed form:
    `Gq(n0) n0^2 / nq (atan(hi/nq) - atan(lo/nq))` for w = 2; in general, with `n = nq tan(phi)`,
    `int_0^x (n^2 + nq^2)^(-w/2) dn = nq^(1-w) B(x^2/(x^2 + nq^2); 1/2, (w-1)/2) / 2` (the incomplete beta).
    """
    if spec.waviness == 2.0:
        c = spec.gq_n0 * spec.n0**2 / spec.cutoff
        return np.asarray(c * (np.arctan(np.asarray(hi) / spec.cutoff) - np.arctan(np.asarray(lo) / spec.cutoff)))
    from scipy.special import beta, betainc

    w, nq = spec.waviness, spec.cutoff
    a, b = 0.5, (w - 1.0) / 2.0

    def F(x: Array) -> Array:
        x = np.asarray(x, dtype=float)
        return np.asarray(nq ** (1.0 - w) * 0.5 * beta(a, b) * betainc(a, b, x**2 / (x**2 + nq**2)))

    return np.asarray(spec.gq_n0 * spec.n0**w * (F(hi) - F(lo)))


def harmonic_profile(spec: RoadSpec, positions: Array, rng: np.random.Generator, n_bands: int = 400) -> RoadProfile:
    """A road by harmonic superposition with jittered frequencies, at the given positions.

    `q(x) = sum_k A_k cos(2 pi n_k x + phi_k)` over `n_bands` log-spaced bands
    of the spatial frequency from `nq / 20` (below: one band from 0) to the
    positions' Nyquist frequency `1 / (2 min dx)`; `n_k` uniform within band
    `k` (so the profile never repeats), `phi_k` uniform, `A_k = sqrt(2 P_k)`
    with `P_k` the band's exact share of the model PSD (`RoadSpec.model_psd`):
    the expected PSD is the model's, the variance exact up to the power above
    Nyquist (the spectral representation of Shinozuka & Jan, "Digital simulation
    of random processes and its applications", J. Sound Vib. 25(1), 1972).
    About 7 us per position with the default 400 bands (numpy); with fewer, a band of the analysis holds fewer
    harmonics and its power moves by about one harmonic's share (200 bands: 8 % in an octave near 1 cycle/m).

    Parameters
    ----------
    spec : RoadSpec
        The road: ISO level, `n0`, cut-off and waviness.
    positions : array, shape (n_points,)
        Strictly increasing [m].
    rng : numpy.random.Generator
        The road's random stream (frequencies and phases).
    n_bands : int
        Number of harmonics.

    Returns
    -------
    RoadProfile
        The heights at `positions` [m].
    """
    s = np.asarray(positions, dtype=float)
    n_hi = 0.5 / float(np.diff(s).min()) if s.size > 1 else 1.0
    n_lo = min(spec.cutoff / 20.0, 0.5 * n_hi)
    edges = np.concatenate([[0.0], np.geomspace(n_lo, n_hi, n_bands)])
    lo, hi = edges[:-1], edges[1:]
    amp = np.sqrt(2.0 * _band_power(spec, lo, hi))
    freq = lo + rng.random(lo.size) * (hi - lo)
    phase = rng.random(lo.size) * 2.0 * np.pi
    q = np.empty(s.size)
    step = max(1, 2_000_000 // lo.size)  # positions per block (a block's cosines: ~16 MB)
    for a in range(0, s.size, step):
        x = s[a : a + step] - s[0]
        q[a : a + step] = np.cos(2.0 * np.pi * np.outer(x, freq) + phase) @ amp
    return RoadProfile(distance=s, height=q)


def fft_profile(spec: RoadSpec, positions: Array, rng: np.random.Generator) -> RoadProfile:
    """A road by a shaped FFT of Gaussian white noise, at the given positions.

    On a uniform grid of the positions' smallest spacing `dx` (at most 2^21
    points over their span) and a period `M dx` of at least twice the span (so
    nothing repeats within it), `q_j = sum_k a_k cos(2 pi k j / M) + b_k sin(2 pi k j / M)`
    with independent `a_k, b_k ~ N(0, P_k)`, `P_k` the exact model-PSD power
    of bin `k` (one inverse real FFT): a Gaussian profile whose PSD is the
    model's; positions between grid points are interpolated linearly (the wheel
    positions of ridelab's grids are grid points whenever the rear delay is a
    whole number of steps).

    Parameters
    ----------
    spec : RoadSpec
        The road: ISO level, `n0`, cut-off and waviness.
    positions : array, shape (n_points,)
        Strictly increasing [m].
    rng : numpy.random.Generator
        The road's random stream (the Fourier coefficients).

    Returns
    -------
    RoadProfile
        The heights at `positions` [m].
    """
    s = np.asarray(positions, dtype=float)
    span = float(s[-1] - s[0]) if s.size > 1 else 1.0
    dx = max(float(np.diff(s).min()) if s.size > 1 else 1.0, span / 2**21)
    M = 1 << int(np.ceil(np.log2(2.0 * (span / dx + 1.0))))
    dn = 1.0 / (M * dx)
    k = np.arange(M // 2 + 1)
    lo, hi = np.maximum(k - 0.5, 0.0) * dn, np.minimum(k + 0.5, M / 2) * dn
    P = _band_power(spec, lo, hi)
    a = rng.standard_normal(k.size) * np.sqrt(P)
    b = rng.standard_normal(k.size) * np.sqrt(P)
    b[0] = b[-1] = 0.0  # the mean and the Nyquist bin are real
    c = 0.5 * M * (a - 1j * b)
    c[0], c[-1] = M * a[0], M * a[-1]
    grid = np.fft.irfft(c, n=M)
    q = np.interp(s - s[0], np.arange(M) * dx, grid)
    return RoadProfile(distance=s, height=q)


#: How a scenario's random road profile is drawn (`[road] generator`): all with the model PSD.
PROFILE_GENERATORS: dict[str, Callable[[RoadSpec, Array, np.random.Generator], RoadProfile]] = {
    "ou": sample_ou_profile,
    "harmonic": harmonic_profile,
    "fft": fft_profile,
}
