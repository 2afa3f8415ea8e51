"""Road input (ISO 8608) as filtered white noise, and the wheel inputs.

Spatial displacement PSD (one-sided), ISO 8608:2016:

```text
Gq(n) = Gq(n0) * (n/n0)^(-W),   n0 = 0.1 cycles/m,  W = 2
```

The generator is the paper's eq. (2) with its noise scaled so that the road
matches ISO 8608 (docs/explanation/method.md#road):

```text
dq/dt = -a q + b w(t),   a = 2 pi nq u,   b = 2 pi n0 sqrt(Gq(n0) u)
```

with `w` of *one-sided* PSD 1 (two-sided intensity 1/2). Its spatial PSD is
`Gq(n0) n0^2 / (n^2 + nq^2)` and its stationary variance
`pi Gq(n0) n0^2 / (2 nq)` (class E: sigma = 80.2 mm).

As a process in distance `s` the same road is an Ornstein-Uhlenbeck process
with spatial rate `alpha = 2 pi nq`; it is sampled exactly at any set of
positions (`q_{i+1} = e^{-alpha ds} q_i + sqrt(var (1 - e^{-2 alpha ds})) xi_i`)
from the stationary distribution, so the front and rear wheel samples (the rear
`L = lf + lr` behind) are exact samples of one profile for any delay.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ridelab.models.statespace import PSD_RTOL, psd_factor

__all__ = [
    "RoadSpec", "RoadProfile", "sample_ou_profile", "harmonic_profile", "fft_profile", "iso_gq_n0",
    "RoadDrive", "WheelInputs", "wheel_inputs", "iso_wheel_inputs", "continuous_wheel_inputs",
    "deterministic_wheel_inputs", "read_profile_csv", "read_profile_crg", "event_profile", "TrackSource",
    "track_sources", "isotropic_coherence",
]

Array = NDArray[Any]

#: ISO 8608 classes: (lower, geometric mean, upper) of Gq(n0) [m^3], n0 = 0.1 cycles/m.
ISO_CLASSES: dict[str, tuple[float | None, float, float | None]] = {
    "A": (None, 16e-6, 32e-6),
    "B": (32e-6, 64e-6, 128e-6),
    "C": (128e-6, 256e-6, 512e-6),
    "D": (512e-6, 1024e-6, 2048e-6),
    "E": (2048e-6, 4096e-6, 8192e-6),
    "F": (8192e-6, 16384e-6, 32768e-6),
    "G": (32768e-6, 65536e-6, 131072e-6),
    "H": (131072e-6, 262144e-6, None),
}


def iso_gq_n0(iso_class: str) -> float:
    """Geometric-mean `Gq(n0)` of an ISO 8608 class [m^3].

    Parameters
    ----------
    iso_class : str
        One of `"A"` .. `"H"`.

    Returns
    -------
    float
        `Gq(n0)` at `n0 = 0.1` cycles/m [m^3]: `16e-6 * 4^k` for class number `k` (A = 0, so E = 4096e-6;
        ISO 8608's table of classes).
    """
    return ISO_CLASSES[iso_class][1]


@dataclass(frozen=True)
class RoadSpec:
    """Statistics of an ISO 8608 road as filtered white noise.

    Parameters
    ----------
    gq_n0 : float
        Displacement PSD at `n0` [m^3].
    n0 : float
        Reference spatial frequency [cycles/m] (ISO: 0.1).
    cutoff : float
        Spatial cut-off `nq` of the filter [cycles/m].
    waviness : float
        The PSD's exponent `w` (ISO 8608: 2, the OU road's; the harmonic and FFT generators draw any `1 < w <=
        4`).
    """

    gq_n0: float
    n0: float = 0.1
    cutoff: float = 0.01
    waviness: float = 2.0

    def psd(self, n: Array) -> Array:
        """ISO spatial PSD `Gq(n0) (n/n0)^-w` [m^3], one-sided; `n` [cycles/m]."""
        n = np.asarray(n, dtype=float)
        return self.gq_n0 * (n / self.n0) ** -self.waviness

    def model_psd(self, n: Array) -> Array:
        """PSD of the road model `Gq(n0) n0^w / (n^2 + nq^2)^(w/2)` [m^3] (w = 2: the filtered white noise's
        `Gq(n0) n0^2 / (n^2 + nq^2)`).
        """
        n = np.asarray(n, dtype=float)
        if self.waviness == 2.0:
            return self.gq_n0 * self.n0**2 / (n**2 + self.cutoff**2)
        return self.gq_n0 * self.n0**self.waviness / (n**2 + self.cutoff**2) ** (self.waviness / 2.0)

    @property
    def variance(self) -> float:
        """Stationary variance: `pi Gq(n0) n0^2 / (2 nq)` [m^2] for w = 2; in general
        `Gq(n0) n0^w nq^(1-w) B(1/2, (w-1)/2) / 2` (the model PSD's integral, `_band_power` to infinity).
        """
        if self.waviness == 2.0:
            return float(np.pi * self.gq_n0 * self.n0**2 / (2.0 * self.cutoff))
        from scipy.special import beta

        w = self.waviness
        return float(self.gq_n0 * self.n0**w * self.cutoff ** (1.0 - w) * 0.5 * beta(0.5, (w - 1.0) / 2.0))

    @property
    def spatial_rate(self) -> float:
        """OU rate in distance `alpha = 2 pi nq` [1/m]."""
        return float(2.0 * np.pi * self.cutoff)

    def rate(self, speed: float) -> float:
        """Time-domain pole `a = 2 pi nq u` [1/s] at `speed` [m/s]."""
        return self.spatial_rate * speed

    def noise_gain(self, speed: float) -> float:
        """Noise gain `b = 2 pi n0 sqrt(Gq(n0) u)` [m s^-1/2] at `speed` [m/s]."""
        return float(2.0 * np.pi * self.n0 * np.sqrt(self.gq_n0 * speed))

    def noise_intensity(self) -> float:
        """Two-sided intensity of `w` that makes the road match ISO: 1/2."""
        return 0.5


@dataclass(frozen=True)
class TrackSource:
    """A linear Markov road process in time: `ds = A s dt + b dW`, the height `q = c . s` [m].

    `W` is of two-sided intensity `w`. The ISO road is the one-state OU (`ou_source`); the sum and difference
    processes of two coherent wheel tracks are the OU through a first-order shaping filter (`track_sources`).

    Parameters
    ----------
    A : array, shape (m, m)
        State matrix [1/s].
    b : array, shape (m,)
        Noise input [m s^-1/2].
    c : array, shape (m,)
        Height output [-].
    w : float
        Two-sided intensity of `dW/dt`.
    """

    A: Array
    b: Array
    c: Array
    w: float

    @property
    def m(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def noise(self) -> Array:
        """Continuous intensity `b w b'`, shape (m, m)."""
        return np.asarray(np.outer(self.b, self.b) * self.w)

    def stationary_covariance(self) -> Array:
        """`P` with `A P + P A' + b w b' = 0`, shape (m, m) [m^2 and state units]."""
        import scipy.linalg as sla

        P = sla.solve_continuous_lyapunov(self.A, -self.noise)
        return np.asarray(0.5 * (P + P.T))


def ou_source(spec: RoadSpec, speed: float) -> TrackSource:
    """The ISO road at `speed` [m/s] as a one-state `TrackSource`: `dq = -a q dt + b dW`."""
    return TrackSource(A=np.array([[-spec.rate(speed)]]), b=np.array([spec.noise_gain(speed)]), c=np.array([1.0]),
                       w=spec.noise_intensity())  # fmt: skip


#: Coherence models of two wheel tracks (`[road] coherence`).
COHERENCE_MODELS = ("isotropic", "identical", "independent")
#: The fitted corner of the isotropic coherence, `x_c` in `gamma = 1 / (1 + (2 pi n B / x_c)^2)` (fit below).
ISOTROPIC_XC = 1.183


def isotropic_coherence(n: Array, track: float) -> Array:
    """Normalised cross-spectrum `G_LR(n)/G(n)` of two parallel tracks on an isotropic surface.

    For waviness 2 (the ISO 8608 slope): `x K1(x)`, `x = 2 pi n B` (K1 the modified Bessel function of the second
    kind), real and from 1 at long wavelengths to 0 at short ones.

    Reference: C. J. Dodds, J. D. Robson, "The description of road surface roughness", J. Sound Vib. 31(2), 1973,
    175-183 (the isotropic surface; its cross-spectrum `int S2(n, n_y) e^{j 2 pi n_y B} dn_y` for
    `S2 ~ |n|^-3` is this closed form).

    Parameters
    ----------
    n : array, shape (n_freq,)
        Spatial frequencies [cycles/m].
    track : float
        Distance `B` between the tracks [m].

    Returns
    -------
    array, shape (n_freq,)
        The coherence function `gamma(n)` [-].
    """
    from scipy.special import k1

    x = 2.0 * np.pi * np.asarray(n, dtype=float) * track
    with np.errstate(invalid="ignore"):
        return np.where(x > 0, x * k1(np.maximum(x, 1e-300)), 1.0)


def model_coherence(n: Array, track: float) -> Array:
    """ridelab's rational coherence `G_LR/G = 1 / (1 + (2 pi n B / x_c)^2)`, `x_c` = `ISOTROPIC_XC` fitted
    to `isotropic_coherence` (largest difference 0.033 over all `n`: tested). Rational, so that the tracks
    are a finite-state process and the exact statistics stay exact.
    """
    x = 2.0 * np.pi * np.asarray(n, dtype=float) * track / ISOTROPIC_XC
    return 1.0 / (1.0 + x**2)


def track_sources(spec: RoadSpec, speed: float, coherence: str, track: float) -> list[tuple[TrackSource, float, float]]:
    """Independent road processes of two wheel tracks and how each enters them.

    `"isotropic"`: the half sum `qs` and half difference `qd` of the tracks are independent (a real
    cross-spectrum), `G_s = G (1 + gamma)/2`, `G_d = G (1 - gamma)/2` with `gamma` of `model_coherence`:
    two independent ISO OU roads through `F_s = (s + sqrt(2) w_c)/(sqrt(2)(s + w_c))` and
    `F_d = s/(sqrt(2)(s + w_c))`, `w_c = 2 pi u x_c/(2 pi B)` (`|F_s|^2 + |F_d|^2 = 1`: each track keeps the
    ISO PSD exactly; `|F_s|^2 - |F_d|^2 = gamma`); `q_left = qs + qd`, `q_right = qs - qd`.
    `"identical"`: one road on both tracks. `"independent"`: a road of its own on each.

    Parameters
    ----------
    spec : RoadSpec
        The random road of each track.
    speed : float
        Vehicle speed [m/s].
    coherence : str
        One of `COHERENCE_MODELS`.
    track : float
        Distance between the wheel tracks [m].

    Returns
    -------
    list of tuple of (TrackSource, float, float)
        Each independent process with its weights into the left and the right track `(source, to_left, to_right)`.
    """
    ou = ou_source(spec, speed)
    if coherence == "identical":
        return [(ou, 1.0, 1.0)]
    if coherence == "independent":
        return [(ou, 1.0, 0.0), (ou, 0.0, 1.0)]
    if coherence != "isotropic":
        raise ValueError(f"coherence {coherence!r}: one of {COHERENCE_MODELS}")
    wc = speed * ISOTROPIC_XC / track
    A = np.array([[ou.A[0, 0], 0.0], [1.0, -wc]])  # s = [q, x]: the OU and the filter state dx = -w_c x + q
    b = np.array([ou.b[0], 0.0])
    r2 = np.sqrt(2.0)
    s_sum = TrackSource(A=A, b=b, c=np.array([1.0, (r2 - 1.0) * wc]) / r2, w=ou.w)
    s_diff = TrackSource(A=A, b=b, c=np.array([1.0, -wc]) / r2, w=ou.w)
    return [(s_sum, 1.0, 1.0), (s_diff, 1.0, -1.0)]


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
    from ridelab.road_kernels import ar1  # (numba is imported only by what runs compiled code)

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


@dataclass(frozen=True)
class RoadDrive:
    """What a continuous road delivers to a linear plant over each integration step.

    For a plant `dx/dt = A x + B_road [qf(t), qr(t)]` (and any other input
    held), the exact increment of the state over `[t_i, t_i + h)` is
    `x[i+1] = e^{A h} x[i] + (held-input terms) + increments[i]` with

    `increments[i] = int_0^h e^{A (h - s)} B_road [qf(t_i + s), qr(t_i + s)] ds`

    (docs/explanation/method.md#truth-plant): the road moves within the step.

    Parameters
    ----------
    h : float
        Integration step [s].
    increments : array, shape (n_sub, n)
        Per step `i`, the road's exact contribution [state units].
    front : array, shape (n_sub + 1,)
        Road height under the front tyre at `t_i = i h` [m].
    rear : array, shape (n_sub + 1,)
        Road height under the rear tyre at `t_i = i h` [m].
    front_right : array, shape (n_sub + 1,), or None
        The right wheel track's `front`, where it differs.
    rear_right : array, shape (n_sub + 1,), or None
        The right wheel track's `rear`, where it differs.
    """

    h: float
    increments: Array
    front: Array
    rear: Array
    front_right: Array | None = None
    rear_right: Array | None = None


@dataclass(frozen=True)
class WheelInputs:
    """Road heights under the axles at the simulation instants.

    Parameters
    ----------
    t : array, shape (n_steps,)
        Sample times `k dt` [s].
    front : array, shape (n_steps,)
        Road height under the front axle [m].
    rear : array, shape (n_steps,)
        Road height under the rear axle [m].
    delay : float
        Rear delay `L/u` [s].
    drive : RoadDrive or None
        The continuous road's exact path integrals through the truth plant (`None`: the road is held over each
        step, `[plant] road_input = "held"`).
    axles : array, shape (n_roads, 4) or None
        Which axle and wheel track each road input of the vehicle is at, over `[front, rear, front_right,
        rear_right]` (`ridelab.models.vehicle.Vehicle.track_map`); None: the inputs are `[front, rear]`.
    front_right : array, shape (n_steps,), or None
        The right wheel track's road under the axles, where it differs from the left (`front`) [m]; None:
        the same road on both tracks.
    rear_right : array, shape (n_steps,), or None
        The right wheel track's road under the axles, where it differs from the left (`rear`) [m]; None:
        the same road on both tracks.
    """

    t: Array
    front: Array
    rear: Array
    delay: float
    drive: RoadDrive | None = None
    axles: Array | None = None
    front_right: Array | None = None
    rear_right: Array | None = None

    def at_roads(self, front: Array, rear: Array, front_right: Array | None = None, rear_right: Array | None = None) -> Array:
        """The vehicle's road inputs from axle samples `front`, `rear` (n,) of the left track (and of the right,
        if it differs), shape (n, n_roads) [m].
        """
        if self.axles is None:
            return np.column_stack([front, rear])
        fr = front if front_right is None else front_right
        rr = rear if rear_right is None else rear_right
        return np.ascontiguousarray(np.column_stack([front, rear, fr, rr]) @ self.axles.T)

    @property
    def r(self) -> Array:
        """The road under each tyre (the vehicle's road inputs), shape (n_steps, n_roads) [m]."""
        return self.at_roads(self.front, self.rear, self.front_right, self.rear_right)


def wheel_inputs(
    profile: RoadProfile, speed: float, wheelbase: float, dt: float, n_steps: int, start: float = 0.0
) -> WheelInputs:
    """Front and rear road heights for a vehicle at constant speed.

    The front axle is at `start + u t_k`, the rear `wheelbase` behind, so
    `qr(t) = qf(t - L/u)` exactly; positions between profile samples are
    linearly interpolated.

    Parameters
    ----------
    profile : RoadProfile
        The road under both axles (one wheel track).
    speed : float
        Vehicle speed `u` [m/s].
    wheelbase : float
        `lf + lr` [m].
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    start : float
        Front-axle position at t = 0 [m].

    Returns
    -------
    WheelInputs
        The heights held over each step (`drive = None`).
    """
    t = np.arange(n_steps) * dt
    s_front = start + speed * t
    return WheelInputs(
        t=t,
        front=profile.at(s_front),
        rear=profile.at(s_front - wheelbase),
        delay=wheelbase / speed,
    )


def iso_wheel_inputs(
    spec: RoadSpec,
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    rng: np.random.Generator,
    generator: str = "ou",
) -> WheelInputs:
    """Exact ISO-road wheel inputs: one stationary profile, the rear delayed.

    The profile is sampled exactly at the union of the front positions
    `u k dt` and the rear positions `u k dt - L` (for an integer number of
    steps of delay these coincide, so no interpolation happens at all).

    Parameters
    ----------
    spec : RoadSpec
        The random road.
    speed : float
        Vehicle speed [m/s].
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    rng : numpy.random.Generator
        The road's random stream.
    generator : str
        How the profile is drawn, a key of `PROFILE_GENERATORS` (`"ou"`: exact OU samples).

    Returns
    -------
    WheelInputs
        Front and rear heights held over each step (`drive = None`).
    """
    d = sum(split_delay(wheelbase / speed, dt))
    k = np.arange(n_steps, dtype=float)
    grid = np.arange(-int(d), n_steps, dtype=float) if d == round(d) else np.union1d(k, k - d)
    profile = PROFILE_GENERATORS[generator](spec, grid * speed * dt, rng)
    # both axles sit exactly on grid points: index, do not interpolate
    front = profile.height[np.searchsorted(grid, k)]
    rear = profile.height[np.searchsorted(grid, k - d)]
    return WheelInputs(t=k * dt, front=front, rear=rear, delay=wheelbase / speed)


@dataclass(frozen=True)
class PathIntegralLaw:
    """Joint Gaussian law of the road over one interval of length `ell` and its path integrals.

    Over `[t, t + ell]` with `q(t) = q0` given, the vector
    `w = [y_f, y_r, q(t + ell)]` with `y_j = int_0^ell e^{A (ell - s)} b_j q(t + s) ds`
    (`b_j` the plant's road column `j`) is Gaussian with mean `gamma q0` and
    covariance `cov`. Both follow from one exponential of the augmented system
    `d/dt [y_f; y_r; q] = [[A, 0, b_f], [0, A, b_r], [0, 0, -a]] [y_f; y_r; q] + [0; 0; b] w(t)`
    by Van Loan's method.

    Parameters
    ----------
    ell : float
        Interval length [s].
    gamma : array, shape (2 n + 1,)
        Conditional mean per metre of `q0` (a road of `m` states, `source_law`: shape (2 n + m, m), per
        unit of its start state).
    cov : array, shape (2 n + 1, 2 n + 1)
        Conditional covariance [state units^2, m^2] (`2 n + m` for `m` states).
    sqrt_cov : array, shape (2 n + 1, r)
        `S` with `S S' = cov`: the eigen-factor of numerical rank `r` (components below 1e-15 of the largest
        are dropped: they are below double precision, and the path integrals over a short interval have few that are
        not; `ell = 0`: `r = 0`).
    exp_a : array, shape (n, n)
        `e^{A ell}`.
    """

    ell: float
    gamma: Array
    cov: Array
    sqrt_cov: Array
    exp_a: Array


def path_integral_law(spec: RoadSpec, speed: float, A: Array, B_road: Array, ell: float) -> PathIntegralLaw:
    """The `PathIntegralLaw` of the ISO (OU) road over an interval of length `ell` [s] (`ell = 0` allowed):
    `source_law` of `ou_source`, with `gamma` a vector (the road has one state).

    Parameters
    ----------
    spec : RoadSpec; speed : float [m/s]
    A : array, shape (n, n)
        Plant matrix [1/s].
    B_road : array, shape (n, 2)
        Plant columns of the front and rear road heights.
    ell : float
        [s].
    """
    law = source_law(ou_source(spec, speed), A, B_road, ell)
    return PathIntegralLaw(ell=law.ell, gamma=law.gamma[:, 0].copy(), cov=law.cov, sqrt_cov=law.sqrt_cov, exp_a=law.exp_a)


def source_law(source: TrackSource, A: Array, B_road: Array, ell: float) -> PathIntegralLaw:
    """The joint law over `[t, t + ell]` of a road process's path integrals and end state, given its start state.

    With the road state `s` (`m` states, height `q = c.s`), `w = [y_f, y_r, s(t + ell)]`,
    `y_j = int_0^ell e^{A (ell - u)} b_j q(t + u) du`, is Gaussian with mean `gamma s(t)` (`gamma` of shape
    (2 n + m, m)) and covariance `cov`: one exponential of
    `d/dt [y_f; y_r; s] = [[A, 0, b_f c'], [0, A, b_r c'], [0, 0, A_s]] [y_f; y_r; s] + [0; 0; b_s] w` (Van Loan).

    Reference: C. F. Van Loan, IEEE Trans. Automatic Control 23(3), 1978.
    """
    from ridelab.models.statespace import van_loan

    n, m = A.shape[0], source.m
    N = 2 * n + m
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[n : 2 * n, n : 2 * n] = A
    M[:n, 2 * n :] = np.outer(B_road[:, 0], source.c)
    M[n : 2 * n, 2 * n :] = np.outer(B_road[:, 1], source.c)
    M[2 * n :, 2 * n :] = source.A
    Qc = np.zeros_like(M)
    Qc[2 * n :, 2 * n :] = source.noise
    if ell > 0:
        Phi, cov = van_loan(M, Qc, ell)
    else:
        Phi, cov = np.eye(N), np.zeros_like(M)
    return PathIntegralLaw(
        ell=float(ell), gamma=Phi[:, 2 * n :].copy(), cov=cov, sqrt_cov=psd_factor(cov), exp_a=Phi[:n, :n].copy()
    )


def continuous_wheel_inputs(
    spec: RoadSpec,
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    A: Array,
    B_road: Array,
    rng: np.random.Generator,
    substeps: int = 1,
) -> WheelInputs:
    """Exact ISO-road wheel inputs with the continuous road's path integrals (docs/explanation/method.md#truth-plant).

    The road is one stationary OU profile; with the integration step
    `h = dt / substeps` and the rear delay `tau = (d + eps) h` (`d`
    integer, `0 <= eps < 1`), every front step `[j h, (j + 1) h]` of road
    time is split at the rear's sample point `(j + 1 - eps) h` into
    `A_j` (length `(1 - eps) h`) and `B_j` (`eps h`). Over each part the
    road's end value and the path integrals through the plant's front and
    rear road columns are drawn from their joint law
    (`path_integral_law`). The front wheel receives
    `e^{A eps h} y_f(A_j) + y_f(B_j)` over step `j`, the rear wheel, `tau`
    later, `e^{A (1 - eps) h} y_r(B_{i-d-1}) + y_r(A_{i-d})` over step `i`.
    Nothing is held and nothing interpolated: the plant sampled every `h`
    is the continuous plant on the continuous road.

    Parameters
    ----------
    spec : RoadSpec
        The random road (OU generator).
    speed : float
        Vehicle speed [m/s].
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Control step [s].
    n_steps : int
        Number of control steps.
    A : array, shape (n, n)
        The truth plant's state matrix [1/s].
    B_road : array, shape (n, 2)
        The truth plant's front and rear road columns.
    rng : numpy.random.Generator
        The road's random stream.
    substeps : int
        Integration steps per control step (the nonlinear plant's substeps).

    Returns
    -------
    WheelInputs
        Control-step samples `front`, `rear` and the `RoadDrive` on the
        integration grid (`n_steps * substeps` steps).
    """
    return source_wheel_inputs_runs(ou_source(spec, speed), speed, wheelbase, dt, n_steps, A, B_road, rng, 1, substeps)[0]


def source_wheel_inputs_runs(
    source: TrackSource,
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    A: Array,
    B_road: Array,
    rng: np.random.Generator,
    n_runs: int,
    substeps: int = 1,
) -> list[WheelInputs]:
    """`n_runs` independent realisations of `continuous_wheel_inputs`, drawn in one vectorised pass, for any
    road process (`TrackSource`, `m` states; the ISO road: `ou_source`): the road under the front and
    the rear axle and its exact path integrals through the plant's columns `B_road` (n, 2), started from the
    process's stationary law. One run draws the same numbers as `continuous_wheel_inputs`.

    **One road for every plant** (common random numbers): the road is always drawn on the control steps `dt`
    from `rng` — the same numbers whatever `substeps` is; with `substeps > 1` the integration grid
    `dt / substeps` is then filled in conditionally on those pieces (`refine_pieces`, the Gaussian
    bridge), from a stream of its own (`rng.spawn`), so that the road at the control steps and its path
    integrals over every control step are the same for any number of substeps.
    """
    from ridelab.compiled import run_compiled
    from ridelab.road_kernels import road_assemble, road_pieces  # (numba is imported only by what runs compiled code)

    m = int(substeps)
    R = int(n_runs)
    d_steps, eps = split_delay(wheelbase / speed, dt)
    law_a = source_law(source, A, B_road, (1.0 - eps) * dt)
    law_b = source_law(source, A, B_road, eps * dt)
    J = n_steps + d_steps + 1  # front steps j = -(d+1) .. n_steps-1
    Za = rng.standard_normal((R, J, law_a.sqrt_cov.shape[1]))
    Zb = rng.standard_normal((R, J, law_b.sqrt_cov.shape[1]))
    P0 = source.stationary_covariance()
    w, V = np.linalg.eigh(P0)
    s0 = rng.standard_normal((R, source.m)) @ (V * np.sqrt(np.maximum(w, 0.0))).T
    c = np.ascontiguousarray
    W = run_compiled(road_pieces, [Za, Zb, c(law_a.sqrt_cov), c(law_b.sqrt_cov), c(law_a.gamma), c(law_b.gamma), c(s0)])
    Ea, Eb, d_grid = law_a.exp_a, law_b.exp_a, d_steps
    if m > 1:
        W, s0, Ea, Eb, d_grid = refine_pieces(W, s0, source, A, B_road, dt, m, wheelbase / speed, rng.spawn(1)[0])
    front_sub, rear_sub, inc = run_compiled(road_assemble, [c(W), c(s0), c(source.c, dtype=float), c(Ea), c(Eb),
                                                            int(d_grid)])  # fmt: skip
    k = np.arange(n_steps)
    h = dt / m

    def run(r: int) -> WheelInputs:
        drive = RoadDrive(h=h, increments=inc[r], front=front_sub[r], rear=rear_sub[r])
        return WheelInputs(t=k * dt, front=front_sub[r, k * m], rear=rear_sub[r, k * m], delay=wheelbase / speed, drive=drive)

    return [run(r) for r in range(R)]


#: Relative singular value of the coarse piece's factor below which the bridge does not condition on a direction:
#: the coarse piece is drawn from its covariance's eigen-factor without the eigenvalues below 1e-15 of the largest
#: (`source_law`), so it determines only the directions above sqrt(1e-15); the others are left to the fine noise
#: (conditioning on them would amplify what the coarse factor did not resolve into the fine road's heights).
BRIDGE_RCOND = float(np.sqrt(PSD_RTOL))


@dataclass(frozen=True)
class BridgeLaw:
    """The law of the fine pieces inside one coarse piece of the road, given the coarse piece (the Gaussian bridge).

    A coarse piece of length `ell` (start state `s0`, vector `C = [Y_f, Y_r, s_end]`) is the composition of
    `p` fine pieces `w_i = [y_f,i, y_r,i, s_i]` (their path integrals over the fine interval and the state at its
    end): `Y = sum_i e^{A (ell - t_i)} y_i` (`t_i` the end of piece `i`), `s_end = s_p`. Stacked, the fine
    vector is `F = G s0 + L z` (`z` standard normal: the chain of the fine laws) and `C = T F`; given `C` and
    `s0`, `F = K0 s0 + K1 C + Q z*` with `K1 = L M^+`, `M = T L`, `K0 = G - K1 T G`, `Q` a factor of
    `L (I - M^+ M) L'` and `z*` standard normal (Matheron's update in the noise coordinates: exact conditioning,
    to `BRIDGE_RCOND`); the last piece is then set to what the coarse piece leaves,
    `y_p = Y - sum_{i<p} E_i y_i`, `s_p = s_end`, so that the fine pieces compose to the coarse one to rounding.

    Parameters
    ----------
    K0 : array, shape (p (2 n + m), m); K1 : array, shape (p (2 n + m), 2 n + m); Q : array, shape (p (2 n + m), r)
    after : array, shape (p, n, n)
        `E_i = e^{A (ell - t_i)}`, the transition from the end of piece `i` to the end of the coarse piece.
    p : int
        Fine pieces.
    """

    K0: Array
    K1: Array
    Q: Array
    after: Array
    p: int


def bridge_law(laws: Sequence[PathIntegralLaw], m: int) -> BridgeLaw:
    """`BridgeLaw` of the fine pieces with the laws `laws` (in order; `m` road states) that make up one
    coarse piece.
    """
    p = len(laws)
    n = laws[0].exp_a.shape[0]
    nw = 2 * n + m
    r = [lw.sqrt_cov.shape[1] for lw in laws]
    cols = np.concatenate([[0], np.cumsum(r)]).astype(int)
    G = np.zeros((p * nw, m))
    L = np.zeros((p * nw, int(cols[-1])))
    s_mean = np.eye(m)  # the state at the current piece's start: s_mean s0 + s_noise z
    s_noise = np.zeros((m, int(cols[-1])))
    for i, lw in enumerate(laws):
        rows = slice(i * nw, (i + 1) * nw)
        G[rows] = lw.gamma @ s_mean
        L[rows] = lw.gamma @ s_noise
        L[rows, cols[i] : cols[i + 1]] += lw.sqrt_cov
        s_mean, s_noise = G[rows][2 * n :], L[rows][2 * n :]
    T = np.zeros((nw, p * nw))
    afters = np.empty((p, n, n))
    after = np.eye(n)  # e^{A (ell - t_i)}: the transitions of the pieces after piece i
    for i in range(p - 1, -1, -1):
        o = i * nw
        afters[i] = after
        T[:n, o : o + n] = after
        T[n : 2 * n, o + n : o + 2 * n] = after
        after = after @ laws[i].exp_a
    T[2 * n :, (p - 1) * nw + 2 * n :] = np.eye(m)
    M = T @ L
    U, sv, Vt = np.linalg.svd(M, full_matrices=True)
    k = int((sv > BRIDGE_RCOND * sv.max()).sum()) if sv.size and sv.max() > 0 else 0
    M_pinv = Vt[:k].T @ (U[:, :k] / sv[:k]).T
    K1 = L @ M_pinv
    K0 = G - K1 @ T @ G
    null = Vt[k:].T  # the noise directions that leave C unchanged
    Qfull = L @ null
    return BridgeLaw(K0=K0, K1=K1, Q=psd_factor(Qfull @ Qfull.T), after=afters, p=p)


def refine_pieces(
    W: Array, s0: Array, source: TrackSource, A: Array, B_road: Array, dt: float, m: int, delay: float,
    rng: np.random.Generator,
) -> tuple[Array, Array, Array, Array, int]:  # fmt: skip
    """The road's pieces on the grid `h = dt / m` given its pieces on the grid `dt` (`BridgeLaw`).

    The fine front and rear sample points include the coarse ones, so every coarse piece is a run of fine pieces:
    with `tau / dt = d + eps` and `tau / h = d_h + eps_h`, `q = d_h - m d`, the coarse part `A_j` holds the
    fine parts `A, B, A, ..., A` of the fine steps `j m .. (j + 1) m - q - 1` (`m - q` of them, `m - q - 1`
    B's between) and `B_j` the rest of the step, `B, A, ..., B`. Each run is drawn from its law given the coarse
    piece; its last state is set to the coarse piece's end state (the same road at the coarse points, exactly).

    Parameters
    ----------
    W : (R, 2 J, 2 n + ms)
        Coarse pieces (`ridelab.road_kernels.road_pieces`); s0 : (R, ms) — start state.
    source : TrackSource; A : (n, n); B_road : (n, 2); dt : float [s]; m : int — substeps; delay : float [s]
    rng : numpy.random.Generator
        The bridge's own stream.

    Returns
    -------
    W_fine : (R, 2 J_h, 2 n + ms); s0_fine : (R, ms); Ea, Eb : (n, n) — the fine parts' transitions;
    d_h : int
        Whole fine steps of the delay.
    """
    d, _ = split_delay(delay, dt)
    h = dt / m
    d_h, eps_h = split_delay(delay, h)
    q = d_h - m * d
    if not 0 <= q < m:
        raise ValueError(f"the rear delay {delay} s splits inconsistently on dt = {dt} s and dt / {m}")
    fa = source_law(source, A, B_road, (1.0 - eps_h) * h)
    fb = source_law(source, A, B_road, eps_h * h)
    in_a = [fa if i % 2 == 0 else fb for i in range(2 * (m - q) - 1)]
    in_b = [fb if i % 2 == 0 else fa for i in range(2 * q + 1)]
    ms = source.m
    R, J2, nw = W.shape
    J = J2 // 2
    Wc = W.reshape(R, J, 2, nw)
    starts_a = np.concatenate([s0[:, None, :], Wc[:, :-1, 1, nw - ms :]], axis=1)
    starts_b = Wc[:, :, 0, nw - ms :]
    n = A.shape[0]
    parts = []
    for part, pieces, starts in ((0, in_a, starts_a), (1, in_b, starts_b)):
        law = bridge_law(pieces, ms)
        C = Wc[:, :, part, :]
        F = starts @ law.K0.T + C @ law.K1.T
        if law.Q.shape[1]:
            F += rng.standard_normal((R, J, law.Q.shape[1])) @ law.Q.T
        F = F.reshape(R, J, law.p, nw)
        # the last fine piece: what the coarse piece leaves (the pieces compose to it to rounding), its end state
        rest = C[:, :, : 2 * n].copy()
        for i in range(law.p - 1):
            rest[..., :n] -= F[:, :, i, :n] @ law.after[i].T
            rest[..., n : 2 * n] -= F[:, :, i, n : 2 * n] @ law.after[i].T
        F[:, :, -1, : 2 * n] = rest
        F[:, :, -1, nw - ms :] = C[:, :, nw - ms :]
        parts.append(F)
    fine = np.concatenate(parts, axis=2).reshape(R, J * 2 * m, nw)
    drop = (d + 1) * m - (d_h + 1)  # fine front steps before the first one the assembly needs
    s0_fine = s0 if drop == 0 else fine[:, 2 * drop - 1, nw - ms :]
    return np.ascontiguousarray(fine[:, 2 * drop :]), np.ascontiguousarray(s0_fine), fa.exp_a, fb.exp_a, d_h


def combine_tracks(parts: Sequence[tuple[WheelInputs, float, float]]) -> WheelInputs:
    """The road of two wheel tracks from independent road processes: `(inputs, to_left, to_right)` each (the
    weights of `track_sources`); the heights and the exact increments add up.
    """
    first = parts[0][0]

    def mix(get: Callable[[Any], Array], side: int) -> Array:
        return np.asarray(sum(p[1 + side] * get(p[0]) for p in parts))

    drive = None
    if first.drive is not None:
        drives = [(p[0].drive, p[1], p[2]) for p in parts]
        drive = RoadDrive(
            h=first.drive.h, increments=np.asarray(sum(dv.increments for dv, _, _ in drives if dv is not None)),
            front=mix(lambda w: w.drive.front, 0), rear=mix(lambda w: w.drive.rear, 0),
            front_right=mix(lambda w: w.drive.front, 1), rear_right=mix(lambda w: w.drive.rear, 1),
        )  # fmt: skip
    return WheelInputs(
        t=first.t, front=mix(lambda w: w.front, 0), rear=mix(lambda w: w.rear, 0), delay=first.delay, drive=drive,
        front_right=mix(lambda w: w.front, 1), rear_right=mix(lambda w: w.rear, 1),
    )  # fmt: skip


def sample_source(source: TrackSource, times: Array, rng: np.random.Generator) -> Array:
    """Exact samples of a road process's height at increasing `times` [s] (from its stationary law; the exact
    Gaussian transition between neighbours, one per distinct interval), shape (n,) [m].
    """
    from ridelab.models.statespace import van_loan

    t = np.asarray(times, dtype=float)
    gaps = np.diff(t)
    keys, inverse = np.unique(np.round(gaps, 12), return_inverse=True)
    steps = []
    for g in keys:
        Phi, Q = van_loan(source.A, source.noise, float(g))
        w, V = np.linalg.eigh(0.5 * (Q + Q.T))
        steps.append((Phi, V * np.sqrt(np.maximum(w, 0.0))))
    P0 = source.stationary_covariance()
    w, V = np.linalg.eigh(P0)
    xi = rng.standard_normal((t.size, source.m))
    s = (V * np.sqrt(np.maximum(w, 0.0))) @ xi[0]
    q = np.empty(t.size)
    q[0] = source.c @ s
    for i, k in enumerate(inverse):
        Phi, L = steps[k]
        s = Phi @ s + L @ xi[i + 1]
        q[i + 1] = source.c @ s
    return q


def source_held_inputs(
    source: TrackSource, speed: float, wheelbase: float, dt: float, n_steps: int, rng: np.random.Generator
) -> WheelInputs:
    """Held-road samples of a road process under the front axle at `k dt` and the rear at `k dt - L/u`
    (`sample_source` on the union of the two grids).
    """
    d = sum(split_delay(wheelbase / speed, dt))
    k = np.arange(n_steps, dtype=float)
    grid = np.arange(-int(d), n_steps, dtype=float) if d == round(d) else np.union1d(k, k - d)
    q = sample_source(source, grid * dt, rng)
    return WheelInputs(t=k * dt, front=q[np.searchsorted(grid, k)], rear=q[np.searchsorted(grid, k - d)],
                       delay=wheelbase / speed)  # fmt: skip


def split_delay(delay: float, h: float) -> tuple[int, float]:
    """The rear axle's delay in steps: `delay / h = d + eps` with `d` integer and `0 <= eps < 1` (snapped to an
    integer within 1e-9 of one: a delay of a whole number of steps is exact).
    """
    x = delay / h
    r = round(x)
    if abs(x - r) < 1e-9 * max(1.0, x):
        return int(r), 0.0
    d = int(np.floor(x))
    return d, float(x - d)


#: Largest gap between two samples of a measured profile, in median sample spacings.
MAX_GAP_SPACINGS = 10.0
#: Largest plausible height of a measured profile about its median [m].
MAX_HEIGHT_M = 2.0


#: Columns a profile CSV may have after `distance_m,height_m` (an estimate's `road_profile.csv` has the stds).
PROFILE_EXTRA_COLUMNS = ("height_right_m", "height_std_m", "height_right_std_m")


def read_profile_csv(path: str | os.PathLike[str]) -> tuple[RoadProfile, RoadProfile | None]:
    """A measured road from a CSV file `distance_m,height_m[,height_right_m]`.

    A header line, then one sample per line; `#` starts a comment; the std columns of an estimate's
    `road_profile.csv` are read past. Wheel inputs follow with `wheel_inputs` (linear interpolation at the
    axle positions for any speed and step).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.

    Returns
    -------
    tuple of (RoadProfile, RoadProfile or None)
        The left (or only) wheel track and, if the file has `height_right_m`, the right one.

    Raises
    ------
    ScenarioError
        Naming the file and line: a header other than the above, a line that is
        not two (three) numbers, a non-finite value, a distance that does not
        increase, a gap of more than `MAX_GAP_SPACINGS` median spacings, a
        height more than `MAX_HEIGHT_M` from the median, fewer than two samples.
    """
    from ridelab.errors import ScenarioError

    name = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError("road.profile", name, f"cannot be read ({exc.strerror or exc})") from None
    rows: list[tuple[int, list[float]]] = []
    header: list[str] | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            extra = fields[2:]
            if (
                fields[:2] != ["distance_m", "height_m"]
                or len(set(extra)) != len(extra)
                or not set(extra) <= set(PROFILE_EXTRA_COLUMNS)
            ):
                raise ScenarioError(f"{name}:{lineno}", line, "header distance_m,height_m[,height_right_m] (an "
                                    f"estimate's road_profile.csv may add {', '.join(PROFILE_EXTRA_COLUMNS[1:])})")  # fmt: skip
            header = fields
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            values = []
        if len(values) != len(header):
            raise ScenarioError(f"{name}:{lineno}", line, f"{len(header)} numbers: {','.join(header)}")
        if not all(np.isfinite(values)):
            raise ScenarioError(f"{name}:{lineno}", line, "finite numbers (no NaN or infinity)")
        if rows and values[0] <= rows[-1][1][0]:
            raise ScenarioError(f"{name}:{lineno}", line, f"a distance greater than the line before's {rows[-1][1][0]:g} m")
        rows.append((lineno, values))
    if len(rows) < 2:
        raise ScenarioError("road.profile", name, "at least two samples after the header")
    data = np.array([v for _, v in rows])
    lines = [n for n, _ in rows]
    step = np.diff(data[:, 0])
    limit = MAX_GAP_SPACINGS * float(np.median(step))
    for j in np.flatnonzero(step > limit)[:1]:
        raise ScenarioError(
            f"{name}:{lines[j + 1]}", float(data[j + 1, 0]),
            f"a gap of {step[j]:g} m after line {lines[j]}: at most {MAX_GAP_SPACINGS:g} median spacings ({limit:g} m)",
        )  # fmt: skip
    for col in [j for j, h in enumerate(header or []) if h in ("height_m", "height_right_m")]:
        dev = np.abs(data[:, col] - np.median(data[:, col]))
        for j in np.flatnonzero(dev > MAX_HEIGHT_M)[:1]:
            raise ScenarioError(f"{name}:{lines[j]}", float(data[j, col]),
                                f"a height within {MAX_HEIGHT_M:g} m of the profile's median (metres, not mm?)")  # fmt: skip
    left = RoadProfile(distance=data[:, 0], height=data[:, 1])
    cols = header or []
    right = RoadProfile(distance=data[:, 0], height=data[:, cols.index("height_right_m")]) if "height_right_m" in cols else None
    return left, right


#: Deterministic road events (`[road] kind`): the keys each takes besides `position`.
EVENT_KEYS: dict[str, tuple[str, ...]] = {
    "bump": ("height", "length"),
    "pothole": ("height", "length"),
    "ramp": ("height", "length"),
    "step": ("height",),
    "sweep": ("height", "length", "n_start", "n_end"),
}


def event_height(
    kind: str,
    s: Array,
    position: float,
    height: float,
    length: float = 0.0,
    n_start: float = 0.0,
    n_end: float = 0.0,
) -> Array:
    """Road height of a deterministic event along the path [m], zero before it.

    With `x = s - position` [m]: `bump` a half sine `h sin(pi x / l)` on
    `0 <= x <= l`; `pothole` the same downwards; `ramp` rising linearly to
    `h` over `l` and staying; `step` `h` from `x = 0` on; `sweep`
    `h sin(2 pi (n_start x + (n_end - n_start) x^2 / (2 l)))` on `0 <= x <= l`
    (the spatial frequency rising linearly from `n_start` to `n_end` [cycles/m]).

    Parameters
    ----------
    kind : str
        A key of `EVENT_KEYS`.
    s : array
        Positions along the path [m].
    position : float
        Where the event starts [m].
    height : float
        Height, depth or amplitude [m].
    length : float
        [m]; n_start, n_end : float — [cycles/m].
    """
    x = np.asarray(s, dtype=float) - position
    inside = (x >= 0) & (x <= length)
    if kind in ("bump", "pothole"):
        sign = 1.0 if kind == "bump" else -1.0
        return np.where(inside, sign * height * np.sin(np.pi * np.clip(x, 0.0, length) / length), 0.0)
    if kind == "ramp":
        return height * np.clip(x / length, 0.0, 1.0)
    if kind == "step":
        return np.where(x >= 0, height, 0.0)
    if kind == "sweep":
        xc = np.clip(x, 0.0, length)
        phase = n_start * xc + (n_end - n_start) * xc**2 / (2.0 * length)
        return np.where(inside, height * np.sin(2.0 * np.pi * phase), 0.0)
    raise ValueError(f"road event {kind!r}: one of {list(EVENT_KEYS)}")


def deterministic_wheel_inputs(
    height_at: Callable[[Array], Array],
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    start: float = 0.0,
    height_right_at: Callable[[Array], Array] | None = None,
) -> WheelInputs:
    """Wheel inputs of a road given as a height function of the path position (held over each step).

    The front axle is at `start + u t_k`, the rear `wheelbase` behind: `qr(t) = qf(t - L/u)` exactly.

    Parameters
    ----------
    height_at : callable
        Road height [m] of the (left) wheel track as a function of the path position [m] (vectorised).
    speed : float
        Vehicle speed [m/s].
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    start : float
        Front-axle position at t = 0 [m].
    height_right_at : callable or None
        The right wheel track's height, where it differs from `height_at` (the left).

    Returns
    -------
    WheelInputs
        The heights under the axles (`right_front`, `right_rear` set when `height_right_at` is given).
    """
    t = np.arange(n_steps) * dt
    s = start + speed * t
    fr = None if height_right_at is None else np.asarray(height_right_at(s))
    rr = None if height_right_at is None else np.asarray(height_right_at(s - wheelbase))
    return WheelInputs(t=t, front=np.asarray(height_at(s)), rear=np.asarray(height_at(s - wheelbase)),
                       delay=wheelbase / speed, front_right=fr, rear_right=rr)  # fmt: skip


def read_profile_crg(path: str | os.PathLike[str], lateral: float = 0.0) -> RoadProfile:
    """A measured road from an ASAM OpenCRG file: the elevation along its reference line.

    Read through the optional package `pycrg` (`pip install 'ridelab[crg]'`; the OpenCRG C library's loader, its
    modifiers applied), at the file's own increment along the road.

    Parameters
    ----------
    path : str or os.PathLike
        The `.crg` file.
    lateral : float
        Lateral position of the wheel track from the reference line [m] (positive left).

    Returns
    -------
    RoadProfile
        The elevation along the reference line at `lateral` [m].

    Raises
    ------
    ScenarioError
        Naming the file: no `pycrg`, not an OpenCRG file, or a lateral position outside the road.
    """
    from ridelab.errors import ScenarioError

    name = str(path)
    try:
        import pycrg
    except ImportError:
        needs = "an OpenCRG file needs the optional package pycrg: pip install 'ridelab[crg]'"
        raise ScenarioError("road.file", name, needs) from None
    try:
        surface = pycrg.RoadSurface.open(name)
    except (OSError, RuntimeError) as exc:
        raise ScenarioError("road.file", name, f"a readable OpenCRG file ({exc})") from None
    try:
        (u0, u1), (v0, v1) = surface.u_range(), surface.v_range()
        du = surface.increments()[0]
        if not v0 <= lateral <= v1:
            raise ScenarioError("road.lateral", lateral, f"a lateral position on the road, {v0:g} to {v1:g} m (positive left)")
        u = u0 + du * np.arange(int(np.floor((u1 - u0) / du + 1e-9)) + 1)
        z = np.asarray(surface.uv_to_z_many(u, np.full(u.size, float(lateral))), dtype=float)
    finally:
        surface.close()
    return RoadProfile(distance=u, height=z)


#: Spacing [m] at which a road event (a height function of the path) is sampled for the continuous truth, its kinks
#: (the event's start and end) on the grid: straight lines between (the default events: well below 1e-4 of the
#: event's height from the function, and the vehicle's response with them).
EVENT_SPACING_M = 0.005


def event_profile(height_at: Callable[[Array], Array], lo: float, hi: float, kinks: Sequence[float] = ()) -> RoadProfile:
    """A road event as a straight-line profile for the continuous truth.

    `height_at` is sampled every `EVENT_SPACING_M` over `[lo, hi]` and at its `kinks` (where it is not smooth).

    Parameters
    ----------
    height_at : callable
        Road height [m] as a function of the path position [m] (vectorised).
    lo : float
        Where the span sampled starts [m].
    hi : float
        Where it ends [m].
    kinks : sequence of float
        Positions where the height is not smooth [m] (sampled exactly).

    Returns
    -------
    RoadProfile
        The sampled profile (straight lines between samples).
    """
    n = max(2, int(np.ceil((hi - lo) / EVENT_SPACING_M)) + 1)
    x = np.union1d(np.linspace(lo, hi, n), [k for k in kinks if lo < k < hi])
    return RoadProfile(distance=x, height=np.asarray(height_at(x), dtype=float))


def _ramp_responses(A: Array, b: Array, taus: Array) -> Array:
    """`int_0^tau e^{A (tau - s)} b s ds` for every `tau` [s], shape (len(taus), n): the state a unit ramp
    input through `b` leaves after `tau`. By the eigen-decomposition `A = V diag(l) V^-1` (each mode
    `(e^{l tau} - 1 - l tau) / l^2`, its series for small `l tau`), or one matrix exponential per `tau` when
    `V` is ill-conditioned.
    """
    taus = np.asarray(taus, dtype=float)
    n = A.shape[0]
    if taus.size == 0:
        return np.zeros((0, n))
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        c = np.linalg.solve(V, b.astype(complex))
        x = np.outer(taus, lam)
        small = np.abs(x) < 1e-3
        safe = np.where(small, 1.0, lam[None, :])
        phi = np.where(small, taus[:, None] ** 2 * (0.5 + x / 6.0 + x**2 / 24.0),
                       (np.expm1(x) - x) / safe**2)  # fmt: skip
        return np.asarray(((phi * c[None, :]) @ V.T).real)
    from scipy.linalg import expm

    M = np.zeros((taus.size, n + 2, n + 2))
    M[:, :n, :n] = A
    M[:, :n, n] = b
    M[:, n, n + 1] = 1.0
    return np.asarray(expm(M * taus[:, None, None])[:, :n, n + 1])


def linear_road_drive(
    profiles: Sequence[RoadProfile], offsets: Sequence[float], speed: float, start: float, dt: float, n_steps: int,
    A: Array, B_road: Array, substeps: int = 1,
) -> Array:  # fmt: skip
    """The exact increments of a linear plant over each integration step on a straight-line road (docs/explanation/method.md for
    deterministic roads): road input `i` is the profile `profiles[i]` (straight between its samples) under a
    wheel `offsets[i]` [m] behind the front axle, which is at `start + u t`.

    Over a step `[t_j, t_j + h]` the input is `r(t_j) + r'(t_j+) s` plus a ramp `dr' (s - beta)_+` from each
    profile sample it passes at `t_j + beta`; the increment is
    `Gamma_0 b r(t_j) + Gamma_1 b r'(t_j+) + sum dr' R(h - beta) b` with `Gamma_0 = int e^{A (h - s)} ds`,
    `Gamma_1 b = R(h) b` and `R` the ramp response (`_ramp_responses`) — no hold, no interpolation error.

    Parameters
    ----------
    profiles : sequence of RoadProfile
        Per road input.
    offsets : sequence of float
        Per road input, how far behind the front axle [m].
    speed : float [m/s]; start : float — front axle at t = 0 [m]; dt : float [s]; n_steps : int
    A : array, shape (n, n); B_road : array, shape (n, n_inputs) — the plant and its road columns
    substeps : int
        Integration steps per control step.

    Returns
    -------
    array, shape (n_steps * substeps, n) — the road's contribution to the state per integration step
    """
    from scipy.linalg import expm

    n = A.shape[0]
    h = dt / substeps
    n_sub = n_steps * substeps
    t = np.arange(n_sub + 1) * h
    inc = np.zeros((n_sub, n))
    for i, (p, off) in enumerate(zip(profiles, offsets, strict=True)):
        b = B_road[:, i]
        M = np.zeros((n + 2, n + 2))
        M[:n, :n], M[:n, n], M[n, n + 1] = A, b, 1.0
        E = expm(M * h)
        g0, g1 = E[:n, n], E[:n, n + 1]  # Gamma_0 b, Gamma_1 b
        x, y = p.distance, p.height
        slope = np.diff(y) / np.diff(x) * speed  # [m/s] in time, per segment
        s = start + speed * t - off
        if s[0] < x[0] - 1e-9 or s[-1] > x[-1] + 1e-9:
            raise ValueError(f"road input {i}: positions {s[0]:g}..{s[-1]:g} m outside the profile {x[0]:g}..{x[-1]:g} m")
        # the segment each step starts on (a sample within 1e-9 of a step from its start counts as passed: rounding
        # of the positions must not pick the segment before it, nor make it a ramp inside the step)
        seg = np.clip(np.searchsorted(x, s[:-1] + 1e-9 * speed * h, side="right") - 1, 0, slope.size - 1)
        inc += np.outer(np.interp(s[:-1], x, y), g0) + np.outer(slope[seg], g1)
        # the profile's inner samples the wheel passes strictly inside a step: a ramp each
        xb = x[1:-1]
        tb = (xb - start + off) / speed
        j = np.floor(tb / h + 1e-9).astype(np.int64)
        inside = (j >= 0) & (j < n_sub) & (tb - j * h > 1e-9 * h)
        if inside.any():
            jb = j[inside]
            dslope = (slope[1:] - slope[:-1])[inside]
            R = _ramp_responses(A, b, (jb + 1) * h - tb[inside])
            np.add.at(inc, jb, R * dslope[:, None])
    return inc
