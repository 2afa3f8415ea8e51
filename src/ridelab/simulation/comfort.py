"""Ride comfort to ISO 2631-1:1997: frequency weighting, a_w, VDV, crest factor, class.

Frequency weightings (ISO 2631-1:1997, Annex A), with `p = j 2 pi f`:

```text
band limiting   Hh = 1 / (1 + sqrt2 w1/p + (w1/p)^2)          (high pass, f1)
                Hl = 1 / (1 + sqrt2 p/w2 + (p/w2)^2)          (low pass, f2)
a-v transition  Ht = (1 + p/w3) / (1 + p/(Q4 w4) + (p/w4)^2)
upward step     Hs = (1 + p/(Q5 w5) + (p/w5)^2) / (1 + p/(Q6 w6) + (p/w6)^2) * (w5/w6)^2
W = Hh Hl Ht Hs
```

=====  ====  ===  ====  ====  ====  ====  ====  ====  ====
name   f1    f2   f3    f4    Q4    f5    Q5    f6    Q6
=====  ====  ===  ====  ====  ====  ====  ====  ====  ====
Wk     0.4   100  12.5  12.5  0.63  2.37  0.91  3.35  0.91   vertical (z), seat
Wd     0.4   100  2.0   2.0   0.63  -     -     -     -      horizontal (x, y)
We     0.4   100  1.0   1.0   0.63  -     -     -     -      rotational (rx, ry, rz)
=====  ====  ===  ====  ====  ====  ====  ====  ====  ====

Comfort reactions (Annex C) by weighted RMS acceleration `a_w`: less than
0.315 m/s^2 not uncomfortable; 0.315-0.63 a little uncomfortable; 0.5-1 fairly
uncomfortable; 0.8-1.6 uncomfortable; 1.25-2.5 very uncomfortable; greater
than 2 extremely uncomfortable. The ranges overlap; `comfort_class`
gives the highest class whose range starts at or below `a_w`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array

__all__ = [
    "Comfort", "weighting", "weighted_signal", "comfort_class", "total_value", "mtvv", "comfort_from_signals",
    "comfort_from_rms",
]

_PARAMS: dict[str, dict[str, float]] = {
    "Wk": {"f1": 0.4, "f2": 100.0, "f3": 12.5, "f4": 12.5, "Q4": 0.63, "f5": 2.37, "Q5": 0.91, "f6": 3.35, "Q6": 0.91},
    "Wd": {"f1": 0.4, "f2": 100.0, "f3": 2.0, "f4": 2.0, "Q4": 0.63},
    "We": {"f1": 0.4, "f2": 100.0, "f3": 1.0, "f4": 1.0, "Q4": 0.63},
}
#: Weightings `weighting` knows.
WEIGHTINGS = tuple(_PARAMS)

#: Annex C: (lower bound of the range [m/s^2], reaction), in increasing order.
COMFORT_CLASSES = (
    (0.0, "not uncomfortable"),
    (0.315, "a little uncomfortable"),
    (0.5, "fairly uncomfortable"),
    (0.8, "uncomfortable"),
    (1.25, "very uncomfortable"),
    (2.0, "extremely uncomfortable"),
)

#: Multiplying factor for pitch (ry) vibration in the point vibration total value
#: (ISO 2631-1:1997, 8.2.3, seated, supporting seat surface) [m/rad].
K_PITCH = 0.4
#: Multiplying factor of roll (rx) on the seat, ISO 2631-1:1997 8.2.3 / Table 1 [m/rad].
K_ROLL = 0.63


def weighting(name: str, f_hz: Array | float) -> Array:
    """Complex gain of an ISO 2631-1 frequency weighting.

    Parameters
    ----------
    name : str
        `"Wk"`, `"Wd"` or `"We"`.
    f_hz : float or array
        Frequency [Hz], > 0.

    Returns
    -------
    array of complex, shape of `f_hz`
        The weighting's complex gain at each frequency (dimensionless).

    Examples
    --------
    >>> round(abs(weighting("Wk", 6.3)), 3)
    1.054
    """
    try:
        c = _PARAMS[name]
    except KeyError:
        raise ValueError(f"unknown weighting {name!r}; known: {', '.join(WEIGHTINGS)}") from None
    f = np.asarray(f_hz, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = 2j * np.pi * f
        w = {k: 2 * np.pi * v for k, v in c.items() if k.startswith("f")}
        Hh = 1.0 / (1.0 + np.sqrt(2.0) * w["f1"] / p + (w["f1"] / p) ** 2)
        Hl = 1.0 / (1.0 + np.sqrt(2.0) * p / w["f2"] + (p / w["f2"]) ** 2)
        Ht = (1.0 + p / w["f3"]) / (1.0 + p / (c["Q4"] * w["f4"]) + (p / w["f4"]) ** 2)
        H = Hh * Hl * Ht
        if "f5" in c:
            Hs = (1.0 + p / (c["Q5"] * w["f5"]) + (p / w["f5"]) ** 2) / (1.0 + p / (c["Q6"] * w["f6"]) + (p / w["f6"]) ** 2)
            H = H * Hs * (w["f5"] / w["f6"]) ** 2
    return np.where(f > 0, H, 0.0)


def weighted_signal(x: Array, dt: float, name: str) -> Array:
    """Apply a weighting to a sampled signal in the frequency domain.

    The record is zero-padded to twice its length, multiplied by the exact
    complex gain at every FFT bin and transformed back.

    Parameters
    ----------
    x : array, shape (n,)
        Acceleration [m/s^2 or rad/s^2].
    dt : float
        Sample period [s].
    name : str
        Weighting name.

    Returns
    -------
    array, shape (n,)
        The weighted acceleration [m/s^2 or rad/s^2].
    """
    n = x.size
    nfft = 2 * n
    X = np.fft.rfft(x, nfft)
    return np.fft.irfft(X * _bin_gains(name, nfft, float(dt)), nfft)[:n]


@functools.lru_cache(maxsize=8)
def _bin_gains(name: str, nfft: int, dt: float) -> Array:
    """The weighting's complex gain at every bin of an `nfft`-point real FFT of step `dt` [s] (read-only; the same
    for every controller of a run: computed once).
    """
    g = weighting(name, np.fft.rfftfreq(nfft, dt))
    g.flags.writeable = False
    return g


def comfort_class(a_w: float) -> str:
    """ISO 2631-1 Annex C reaction for a weighted RMS acceleration.

    Parameters
    ----------
    a_w : float
        Frequency-weighted RMS acceleration [m/s^2].

    Returns
    -------
    str
        The likely reaction, from "not uncomfortable" to "extremely uncomfortable".
    """
    label = COMFORT_CLASSES[0][1]
    for lower, name in COMFORT_CLASSES:
        if a_w >= lower:
            label = name
    return label


@dataclass(frozen=True)
class Comfort:
    """Comfort figures of one record.

    Parameters
    ----------
    a_w : float
        Weighted RMS vertical acceleration (Wk) [m/s^2].
    vdv : float
        Vibration dose value `(int a_w(t)^4 dt)^(1/4)` [m/s^1.75].
    crest_factor : float
        `max |a_w(t)| / a_w`.
    a_w_pitch : float or None
        Weighted RMS pitch acceleration (We) [rad/s^2] (None: the vehicle has no pitch).
    a_v : float
        `sqrt(a_w^2 + (0.4 a_w_pitch)^2 + (0.63 a_w_roll)^2)` [m/s^2] (ISO 2631-1:1997 8.2.3 and Table 1: the
        seat's rotational axes with `k = 0.4` (pitch, ry) and `0.63` (roll, rx) m/rad).
    mtvv : float or None
        Maximum transient vibration value: the largest running RMS of `a_w(t)` over `tau = 1 s` (ISO 2631-1:1997
        6.3.1, linear integration) [m/s^2]; None from exact statistics or a record shorter than `tau`.
    a_w_roll : float or None
        Weighted RMS roll acceleration (We) [rad/s^2] (None: the vehicle has no roll).
    """

    a_w: float
    vdv: float
    crest_factor: float | None
    a_w_pitch: float | None
    a_v: float
    mtvv: float | None = None
    a_w_roll: float | None = None

    @property
    def comfort_class(self) -> str:
        """Annex C reaction for `a_w`."""
        return comfort_class(self.a_w)

    def as_dict(self) -> dict[str, float | str | None]:
        """`metrics.json` form."""
        d: dict[str, float | str | None] = {
            "a_w": self.a_w,
            "vdv": self.vdv,
            "crest_factor": self.crest_factor,
            "class": self.comfort_class,
            "a_w_pitch": self.a_w_pitch,
            "a_v": self.a_v,
            "mtvv": self.mtvv,
        }
        if self.crest_factor is None:
            del d["crest_factor"]
        if self.mtvv is None:
            del d["mtvv"]
        if self.a_w_roll is not None:
            d["a_w_roll"] = self.a_w_roll
        return d


def total_value(a_w: float, a_w_pitch: float | None, a_w_roll: float | None) -> float:
    """Vibration total value `sqrt(a_w^2 + (k_p a_w_pitch)^2 + (k_r a_w_roll)^2)` (ISO 2631-1:1997 eq. 10).

    Parameters
    ----------
    a_w : float
        Weighted vertical RMS acceleration (W_k) [m/s^2].
    a_w_pitch : float or None
        Weighted pitch RMS acceleration (W_e) [rad/s^2]; None: the vehicle has no pitch (counts 0).
    a_w_roll : float or None
        Weighted roll RMS acceleration (W_e) [rad/s^2]; None: the vehicle has no roll (counts 0).

    Returns
    -------
    float
        The total value [m/s^2].
    """
    return float(np.sqrt(a_w**2 + (K_PITCH * (a_w_pitch or 0.0)) ** 2 + (K_ROLL * (a_w_roll or 0.0)) ** 2))


def comfort_from_signals(body_acc: Array, dt: float, pitch: Array | None = None, roll: Array | None = None) -> Comfort:
    """ISO 2631-1 figures from sampled body accelerations.

    Parameters
    ----------
    body_acc : array, shape (n,)
        Vertical acceleration [m/s^2].
    dt : float
        The sample period [s].
    pitch : array, shape (n,), or None
        Pitch acceleration [rad/s^2] (None: no pitch).
    roll : array, shape (n,), or None
        Roll acceleration [rad/s^2] (None: no roll).

    Returns
    -------
    Comfort
        `a_w` (Wk-weighted RMS) [m/s^2], VDV [m/s^1.75], crest factor, MTVV [m/s^2], the pitch and roll We-weighted
        RMS [rad/s^2], the total value `a_v` and the ISO 2631-1 Annex C class.
    """
    aw_t = weighted_signal(body_acc, dt, "Wk")
    a_w = float(np.sqrt(np.mean(aw_t**2)))

    def rotational(x: Array | None) -> float | None:
        return None if x is None else float(np.sqrt(np.mean(weighted_signal(x, dt, "We") ** 2)))

    a_p, a_r = rotational(pitch), rotational(roll)
    return Comfort(
        a_w=a_w,
        vdv=float(np.sum(aw_t**4) * dt) ** 0.25,
        crest_factor=float(np.max(np.abs(aw_t)) / a_w) if a_w > 0 else None,
        a_w_pitch=a_p,
        a_v=total_value(a_w, a_p, a_r),
        mtvv=mtvv(aw_t, dt),
        a_w_roll=a_r,
    )


#: Integration time of the running RMS of the MTVV [s] (ISO 2631-1:1997 6.3.1: "tau = 1 s is recommended").
MTVV_TAU = 1.0


def mtvv(a_w_t: Array, dt: float, tau: float = MTVV_TAU) -> float | None:
    """Maximum transient vibration value `max_t0 sqrt(1/tau int_{t0-tau}^{t0} a_w(t)^2 dt)`.

    ISO 2631-1:1997 eqs. (4)-(5), linear integration over the last `tau` seconds.

    Parameters
    ----------
    a_w_t : array, shape (n,)
        Frequency-weighted acceleration [m/s^2].
    dt : float
        Sample period [s].
    tau : float
        Integration time [s].

    Returns
    -------
    float or None
        The MTVV [m/s^2], or None for a record shorter than `tau`.
    """
    m = round(tau / dt)
    if a_w_t.size < m or m < 1:
        return None
    c = np.concatenate([[0.0], np.cumsum(np.asarray(a_w_t, dtype=float) ** 2)])
    return float(np.sqrt(max(float(np.max(c[m:] - c[:-m])), 0.0) / m))


def comfort_from_rms(a_w: float, a_w_pitch: float | None, duration: float, a_w_roll: float | None = None) -> Comfort:
    """Comfort figures from exact weighted RMS values (stationary Gaussian response).

    The VDV is its expectation over `duration` seconds,
    `(3 a_w^4 duration)^(1/4)` (`E[a^4] = 3 sigma^4`); no crest factor.

    Parameters
    ----------
    a_w : float
        Weighted vertical RMS acceleration [m/s^2].
    a_w_pitch : float or None
        Weighted pitch RMS acceleration [rad/s^2] (None: no pitch).
    duration : float
        Exposure for the VDV [s].
    a_w_roll : float or None
        Weighted roll RMS acceleration [rad/s^2] (None: no roll).

    Returns
    -------
    Comfort
        `a_w`, the total value, the expected VDV and the Annex C class (no MTVV or crest factor).
    """
    return Comfort(
        a_w=a_w,
        vdv=float((3.0 * a_w**4 * duration) ** 0.25),
        crest_factor=None,
        a_w_pitch=a_w_pitch,
        a_v=total_value(a_w, a_w_pitch, a_w_roll),
        a_w_roll=a_w_roll,
    )
