"""The ISO 8608 road model: its classes, the road as filtered white noise, its tracks and their coherence.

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

from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array

__all__ = [
    "RoadSpec",
    "iso_gq_n0",
    "TrackSource",
    "track_sources",
    "isotropic_coherence",
]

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
