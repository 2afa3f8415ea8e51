"""Road profiles as a profilometer's software reads them: the ISO 8608 displacement PSD, its fit and class, and
the International Roughness Index (docs/how-to/recorded-data.md).

ISO 8608:2016 (`iso8608_fit`):

```text
Gd(n) = Gd(n0) (n / n0)^(-w),   n0 = 0.1 cycles/m
```

fitted by least squares in log-log to the Welch PSD of the profile (Hann
window, 50 % overlap, segments detrended linearly) averaged in one-third-octave
bands, over the bands the record supports within 0.011-2.83 cycles/m; the class
follows from `Gd(n0)` against the bounds of `ridelab.roads.spec.ISO_CLASSES`.

IRI (ASTM E1926; M. W. Sayers, "On the calculation of International Roughness
Index from longitudinal road profile", Transportation Research Record 1501,
1995) (`iri`): the golden quarter car, per unit sprung mass:

```text
z1'' = -k2 (z1 - z2) - c (z1' - z2')
mu z2'' = k2 (z1 - z2) + c (z1' - z2') - k1 (z2 - y)
```

`k1 = 653 s^-2`, `k2 = 63.3 s^-2`, `c = 6 s^-1`, `mu = 0.15`, at
80 km/h, driven by the slope of the profile smoothed by a 250 mm moving
average; the states `Z = (Z1, Z2, Z3, Z4)` are the sprung and unsprung
"slopes" `z1/x, z2/x` and their rates (the equations driven by the slope), the
transition exact over each sample interval (the slope held: the profile a
straight line between samples), the start `Z1 = Z3` = the slope of the first
11 m, and `IRI = mean |Z1 - Z3|` over the samples [m/m, reported as m/km].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.roads.profiles import RoadProfile
from ridelab.roads.spec import ISO_CLASSES

__all__ = [
    "Iso8608Fit", "iso8608_fit", "iso_class_of", "welch_psd", "third_octave_centres", "IriResult",
    "IriSegment", "iri", "golden_car", "sine_iri", "TrackAnalysis", "analyse_track", "analyse_profile",
    "load_profile", "mri_document",
]

#: ISO 8608 reference spatial frequency [cycles/m].
N0 = 0.1
#: The spatial frequencies ISO 8608 fits over [cycles/m]: 2^-6.5 .. 2^1.5 (0.011 .. 2.83), eight octaves.
ISO_BAND = (2.0**-6.5, 2.0**1.5)
#: Largest deviation of a sample spacing from the median one that the analysis accepts (relative).
SPACING_RTOL = 0.01
#: A one-third-octave band is supported when its lower edge is at least this many Welch bins (the lowest bins carry
#: the window's and the detrend's bias) and its upper edge at most half the profile's Nyquist frequency.
MIN_BAND_BINS = 4
#: Fewest supported bands a fit takes.
MIN_BANDS = 3

#: The golden car (ASTM E1926): tyre and suspension rates [s^-2], damping [s^-1], unsprung mass ratio.
GOLDEN_K1, GOLDEN_K2, GOLDEN_C, GOLDEN_MU = 653.0, 63.3, 6.0, 0.15
#: Its speed [m/s] (80 km/h), the moving average's base [m] and the initialisation length [m].
IRI_SPEED = 80.0 / 3.6
IRI_BASE_M = 0.25
IRI_INIT_M = 11.0


def even_spacing(profile: RoadProfile) -> tuple[float, bool]:
    """The profile's median sample spacing [m], and whether every spacing is within `SPACING_RTOL` of it."""
    step = np.diff(profile.distance)
    dx = float(np.median(step))
    return dx, bool(np.max(np.abs(step - dx)) <= SPACING_RTOL * dx)


def evenly_spaced(profile: RoadProfile) -> tuple[Array, float]:
    """The heights [m] on an even grid and its spacing [m]: the profile itself, or (uneven spacing) the straight
    lines between its samples resampled at its median spacing from its first sample."""
    dx, even = even_spacing(profile)
    if even:
        return np.asarray(profile.height), dx
    x = profile.distance
    grid = x[0] + dx * np.arange(int(np.floor((x[-1] - x[0]) / dx + 1e-9)) + 1)
    return np.interp(grid, x, profile.height), dx


def iso_class_of(gd_n0: float) -> str:
    """The ISO 8608 class (A..H) whose bounds hold `Gd(n0)` (a bound belongs to the lower class).

    Parameters
    ----------
    gd_n0 : float
        Displacement PSD at `n0 = 0.1` cycles/m [m^3].

    Returns
    -------
    str
        The class letter.
    """
    for name, (_, _, upper) in ISO_CLASSES.items():
        if upper is None or gd_n0 <= upper:
            return name
    raise AssertionError("unreachable")  # (class H has no upper bound)


def welch_psd(height: Array, spacing: float) -> tuple[Array, Array, float]:
    """One-sided displacement PSD of evenly spaced heights by Welch in distance.

    Segments of the largest power of two of samples that fits four times into the record (so at least seven
    overlapping segments are averaged), Hann window, 50 % overlap, each segment's linear trend removed.

    Parameters
    ----------
    height : array, shape (n,)
        Heights [m].
    spacing : float
        Sample spacing [m].

    Returns
    -------
    n : array, shape (n_bins,)
        Spatial frequencies [cycles/m] (from 0).
    gd : array, shape (n_bins,)
        `Gd(n)` [m^3].
    df : float
        Bin width [cycles/m].
    """
    from scipy.signal import welch

    h = np.asarray(height, dtype=float)
    nper = 1 << max(4, int(np.floor(np.log2(max(h.size // 4, 16)))))
    nper = min(nper, h.size)
    n, gd = welch(h, fs=1.0 / spacing, window="hann", nperseg=nper, noverlap=nper // 2, detrend="linear")
    return n, gd, 1.0 / (nper * spacing)


@dataclass(frozen=True)
class Iso8608Fit:
    """The ISO 8608 description of a profile.

    Parameters
    ----------
    gd_n0_m3 : float
        Fitted `Gd(n0)` [m^3].
    waviness : float
        Fitted `w` [-].
    band : tuple of float
        The fitted band's edges [cycles/m].
    iso_class : str
        A..H by `gd_n0_m3`.
    centres : array, shape (n_bands,)
        One-third-octave band centres used [cycles/m].
    band_psd : array, shape (n_bands,)
        The Welch PSD averaged over each band [m^3].
    n : array, shape (n_bins,)
        The Welch PSD's spatial frequencies [cycles/m] (for the figure).
    psd : array, shape (n_bins,)
        The Welch PSD [m^3] (for the figure).
    """

    gd_n0_m3: float
    waviness: float
    band: tuple[float, float]
    iso_class: str
    centres: Array
    band_psd: Array
    n: Array
    psd: Array

    def document(self) -> dict[str, Any]:
        """`road.json`'s `iso8608` object (docs/how-to/recorded-data.md), with the band values."""
        return {
            "gd_n0_m3": self.gd_n0_m3,
            "waviness": self.waviness,
            "band_cycles_per_m": [self.band[0], self.band[1]],
            "iso_class": self.iso_class,
            "bands": [
                {"centre_cycles_per_m": float(c), "gd_m3": float(g)} for c, g in zip(self.centres, self.band_psd, strict=True)
            ],
        }


def third_octave_centres() -> Array:
    """The one-third-octave band centres `2^(j/3)` whose bands tile `ISO_BAND`.

    Returns
    -------
    array, shape (n_bands,)
        Band centres [cycles/m].
    """
    return np.asarray(2.0 ** (np.arange(-19, 5) / 3.0))


def iso8608_fit(profile: RoadProfile, name: str = "profile") -> Iso8608Fit:
    """ISO 8608 fit of a profile (module docstring), unevenly spaced ones resampled at their median spacing.

    Bands: the one-third-octave bands of `third_octave_centres` whose lower edge lies at or above
    `MIN_BAND_BINS` Welch bins and whose upper edge at or below half the Nyquist frequency; each band's value
    is the mean of the Welch PSD over the bins inside it. The fit is the least-squares line through
    `(log n_c, log Gd_band)`.

    Parameters
    ----------
    profile : RoadProfile
        Heights [m].
    name : str
        The profile's name in error messages.

    Returns
    -------
    Iso8608Fit
        The band values, the fitted `Gd(n0)` [m^3] and waviness, and the ISO class.

    Raises
    ------
    ScenarioError
        Naming `name`: a record too short (or too coarse) for `MIN_BANDS` bands.
    """
    heights, dx = evenly_spaced(profile)
    n, gd, df = welch_psd(heights, dx)
    centres = third_octave_centres()
    lo, hi = centres * 2.0 ** (-1.0 / 6.0), centres * 2.0 ** (1.0 / 6.0)
    ok = (lo >= MIN_BAND_BINS * df * (1.0 - 1e-9)) & (hi <= 0.25 / dx * (1.0 + 1e-9))
    values = []
    for a, b in zip(lo[ok], hi[ok], strict=True):
        inside = (n >= a) & (n < b)
        values.append(float(gd[inside].mean()) if inside.any() else np.nan)
    band_psd = np.asarray(values)
    keep = np.isfinite(band_psd) & (band_psd > 0.0)
    c_used, g_used = centres[ok][keep], band_psd[keep]
    if c_used.size < MIN_BANDS:
        length = float(profile.distance[-1] - profile.distance[0])
        raise ScenarioError(
            name, f"{length:g} m at {dx:g} m spacing",
            f"a profile long and fine enough for {MIN_BANDS} one-third-octave bands of ISO 8608's 0.011-2.83 "
            f"cycles/m (this one supports {MIN_BAND_BINS * df:.3g}-{0.25 / dx:.3g} cycles/m: {MIN_BAND_BINS} Welch "
            "bins to half its Nyquist frequency)",
        )  # fmt: skip
    x, y = np.log10(c_used / N0), np.log10(g_used)
    slope, intercept = np.polyfit(x, y, 1)
    gd_n0 = float(10.0**intercept)
    band = (float(c_used[0] * 2.0 ** (-1.0 / 6.0)), float(c_used[-1] * 2.0 ** (1.0 / 6.0)))
    return Iso8608Fit(gd_n0_m3=gd_n0, waviness=float(-slope), band=band, iso_class=iso_class_of(gd_n0),
                      centres=c_used, band_psd=g_used, n=n[1:], psd=gd[1:])  # fmt: skip


def golden_car() -> tuple[Array, Array, Array]:
    """The golden car driven by the profile's slope `y'`: `dZ/dt = A Z + B y'`, and the row of `Z1 - Z3`.

    `Z = (Z1, Z2, Z3, Z4)`: sprung, its rate, unsprung, its rate (module docstring).

    Returns
    -------
    A : array, shape (4, 4)
        State matrix [1/s, 1/s^2].
    B : array, shape (4,)
        Slope input [1/s^2].
    C : array, shape (4,)
        The row of the rectified `Z1 - Z3`.
    """
    k1, k2, c, mu = GOLDEN_K1, GOLDEN_K2, GOLDEN_C, GOLDEN_MU
    A = np.array([[0.0, 1.0, 0.0, 0.0], [-k2, -c, k2, c], [0.0, 0.0, 0.0, 1.0],
                  [k2 / mu, c / mu, -(k1 + k2) / mu, -c / mu]])  # fmt: skip
    B = np.array([0.0, 0.0, 0.0, k1 / mu])
    C = np.array([1.0, 0.0, -1.0, 0.0])
    return A, B, C


def golden_car_gain(wavelength: Array) -> Array:
    """`|H|` of the golden car from the profile's slope to `Z1 - Z3` at 80 km/h for a sine of
    `wavelength` [m] (ω = 2π V / λ).
    """
    A, B, C = golden_car()
    w = 2.0 * np.pi * IRI_SPEED / np.atleast_1d(np.asarray(wavelength, dtype=float))
    H = np.array([C @ np.linalg.solve(1j * wk * np.eye(4) - A, B) for wk in w])
    return np.asarray(np.abs(H))


def sine_iri(amplitude: float, wavelength: float, spacing: float = 0.0) -> float:
    """The closed-form IRI of a long sine (docs/how-to/recorded-data.md).

    `1000 (2/π) |H(2πV/λ)| 2πA/λ · sinc(b/λ)` with `b` the moving average's base (250 mm, or its nearest whole
    number of samples at `spacing` > 0).

    Parameters
    ----------
    amplitude : float
        The sine's amplitude `A` [m].
    wavelength : float
        Its wavelength `λ` [m].
    spacing : float
        The profile's sample spacing [m] (0: continuous).

    Returns
    -------
    float
        The IRI [m/km].
    """
    base = IRI_BASE_M if spacing <= 0.0 else max(1, round(IRI_BASE_M / spacing)) * spacing
    slope = 2.0 * np.pi * amplitude / wavelength * float(np.sinc(base / wavelength))
    return float(1000.0 * (2.0 / np.pi) * golden_car_gain(np.array([wavelength]))[0] * abs(slope))


@dataclass(frozen=True)
class IriSegment:
    """One segment's IRI.

    Parameters
    ----------
    start_m : float
        Where the segment starts along the profile [m].
    end_m : float
        Where it ends [m].
    iri_m_per_km : float
        Its IRI [m/km].
    """

    start_m: float
    end_m: float
    iri_m_per_km: float


@dataclass(frozen=True)
class IriResult:
    """The IRI of a profile.

    Parameters
    ----------
    iri_m_per_km : float
        Over the whole profile [m/km].
    segments : tuple of IriSegment
        Per segment.
    distance : array, shape (n,)
        Where each rectified sample ends [m].
    rectified : array, shape (n,)
        `|Z1 - Z3|` per sample interval [m/km].
    """

    iri_m_per_km: float
    segments: tuple[IriSegment, ...]
    distance: Array
    rectified: Array

    def document(self) -> dict[str, Any]:
        """`road.json`'s IRI keys (docs/how-to/recorded-data.md)."""
        return {
            "iri_m_per_km": self.iri_m_per_km,
            "iri_segments": [{"start_m": s.start_m, "end_m": s.end_m, "iri_m_per_km": s.iri_m_per_km} for s in self.segments],
        }


def _transition(dt: float) -> tuple[Array, Array]:
    """The golden car's exact step over `dt` [s] with the slope held: `z <- Φ z + Γ y'`."""
    from scipy.linalg import expm

    A, B, _ = golden_car()
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A * dt, B * dt
    E = expm(M)
    return E[:4, :4], E[:4, 4]


def rectified_slope(distance: Array, height: Array) -> Array:
    """`|Z1 - Z3|` of the golden car after each sample interval [m/m] (module docstring), spacing even or not.

    The 250 mm moving average's slope over the interval from `x_j`, `(z(x_j + b) - z(x_j)) / b` with
    `b = k dx`, `k = max(1, round(0.25 / dx))` (`dx` the median spacing; `z` the straight lines between the
    samples, so that on an even grid it is ASTM E1926's `(y[j+k] - y[j]) / (k dx)`), held over the interval
    `[x_j, x_j+1]`; the start from the slope to the sample nearest 11 m; the exact transition over each interval's
    own length. A profile even to within `SPACING_RTOL` (a distance column's rounding) runs on its median spacing,
    as ASTM E1926 and the published implementations do with their constant sample interval. The golden car runs in
    its modes (`A = V diag(mu) V^-1`; per interval of `dt = dx_j / V`:
    `w <- e^(mu dt) w + (e^(mu dt) - 1) / mu (V^-1 B) y'`), exact as the real recursion is, in compiled code.

    Parameters
    ----------
    distance : array, shape (n,)
        Increasing positions [m].
    height : array, shape (n,)
        Heights [m].

    Returns
    -------
    array, shape (n_intervals,)
        `|Z1 - Z3|` [m/m] after each interval `[x_j, x_j+1]` whose moving-average base lies inside the profile.
    """
    from ridelab.compiled import run_compiled
    from ridelab.roads.kernels import modal_steps

    x, y = np.asarray(distance, dtype=float), np.asarray(height, dtype=float)
    dx = float(np.median(np.diff(x)))
    if np.max(np.abs(np.diff(x) - dx)) <= SPACING_RTOL * dx:  # (even to its rounding: ASTM's constant interval)
        x = x[0] + dx * np.arange(x.size)
    base = max(1, round(IRI_BASE_M / dx)) * dx
    m = int(np.searchsorted(x, x[-1] - base * (1.0 - 1e-9), side="right"))  # (intervals whose base fits)
    slope = (np.interp(x[:m] + base, x, y) - y[:m]) / base
    i11 = int(np.argmin(np.abs(x - (x[0] + IRI_INIT_M))))
    s0 = (y[i11] - y[0]) / (x[i11] - x[0]) if i11 > 0 else 0.0
    A, B, C = golden_car()
    mu, V = np.linalg.eig(A)
    g = np.linalg.solve(V, B.astype(complex))
    w0 = np.linalg.solve(V, np.array([s0, 0.0, s0, 0.0], dtype=complex))
    dt = np.diff(x[: m + 1]) / IRI_SPEED
    lam = np.exp(np.outer(dt, mu))
    drive = (lam - 1.0) / mu * g * slope[:, None]
    w = run_compiled(modal_steps, [np.ascontiguousarray(lam), w0, np.ascontiguousarray(drive)])
    return np.asarray(np.abs((w @ (C @ V)).real))


def iri(profile: RoadProfile, segment_m: float = 100.0, name: str = "profile") -> IriResult:
    """IRI of a profile, overall and per segment from the profile's start.

    The last segment may be shorter; the golden car runs once through the whole profile; a segment's IRI is the
    mean of the rectified slope over its length (each interval weighted by its length: the mean over the samples
    when the spacing is even).

    Parameters
    ----------
    profile : RoadProfile
        Heights [m], spacing even or not.
    segment_m : float
        Segment length [m].
    name : str
        The profile's name in error messages.

    Returns
    -------
    IriResult
        The IRI [m/km] overall and per segment, and the rectified slope.

    Raises
    ------
    ScenarioError
        A profile shorter than the 11 m initialisation, or a segment length that is not positive.
    """
    if not segment_m > 0.0:
        raise ScenarioError("--segment", segment_m, "a segment length > 0 (m)")
    dx, even = even_spacing(profile)
    length = float(profile.distance[-1] - profile.distance[0])
    if length < IRI_INIT_M + IRI_BASE_M:
        raise ScenarioError(name, f"{length:g} m", f"a profile of at least {IRI_INIT_M + IRI_BASE_M:g} m for the IRI")
    rs = 1000.0 * rectified_slope(profile.distance, profile.height)
    ends = profile.distance[1 : 1 + rs.size]  # (the car at the end of each interval)
    weight = np.full(rs.size, dx) if even else np.diff(profile.distance[: 1 + rs.size])  # (even: ASTM's mean)
    idx = ((ends - profile.distance[0] - 1e-9 * dx) // segment_m).astype(int)
    segments = []
    for j in range(int(idx.max()) + 1):
        sel = idx == j
        if sel.any():
            start = float(profile.distance[0] + j * segment_m)
            end = float(min(profile.distance[0] + (j + 1) * segment_m, ends[sel][-1]))
            segments.append(IriSegment(start_m=start, end_m=end,
                                       iri_m_per_km=float(np.average(rs[sel], weights=weight[sel]))))  # fmt: skip
    return IriResult(iri_m_per_km=float(np.average(rs, weights=weight)), segments=tuple(segments), distance=ends,
                     rectified=rs)  # fmt: skip


@dataclass(frozen=True)
class TrackAnalysis:
    """The analysis (docs/how-to/recorded-data.md) of one wheel track: its ISO 8608 fit and IRI.

    Parameters
    ----------
    iso8608 : Iso8608Fit
        The ISO 8608 fit.
    iri : IriResult
        The IRI.
    """

    iso8608: Iso8608Fit
    iri: IriResult

    def document(self) -> dict[str, Any]:
        return {"iso8608": self.iso8608.document(), **self.iri.document()}


def analyse_track(profile: RoadProfile, segment_m: float = 100.0, name: str = "profile") -> TrackAnalysis:
    """`iso8608_fit` and `iri` of one track.

    Parameters
    ----------
    profile : RoadProfile
        Evenly spaced heights [m].
    segment_m : float
        IRI segment length [m].
    name : str
        The track's name in error messages.

    Returns
    -------
    TrackAnalysis
        Both analyses.
    """
    return TrackAnalysis(iso8608=iso8608_fit(profile, name), iri=iri(profile, segment_m, name))


def road_document(
    left: TrackAnalysis, right: TrackAnalysis | None, profile: RoadProfile, source: str, segment_m: float
) -> dict[str, Any]:
    """`road.json` (docs/reference/outputs.md): `length_m`, `spacing_m`, `iso8608`, `iri_m_per_km`, `iri_segments`
    of the (left or only) track; `right` the same for a right track; `profile` the file, `segment_m`.
    """
    doc: dict[str, Any] = {
        "profile": source,
        "length_m": float(profile.distance[-1] - profile.distance[0]),
        "spacing_m": float(np.median(np.diff(profile.distance))),
        "segment_m": float(segment_m),
        **left.document(),
    }
    if right is not None:
        doc["right"] = right.document()
        doc.update(mri_document(left.iri, right.iri))
    return doc


def mri_document(left: IriResult, right: IriResult) -> dict[str, Any]:
    """The Mean Roughness Index of two wheel paths: the mean of their IRI, as road agencies report it.

    `road.json`'s `mri_m_per_km` and `mri_segments` [{`start_m`, `end_m`, `mri_m_per_km`}], segment by segment of
    the same distances.

    Parameters
    ----------
    left : IriResult
        The left path's IRI.
    right : IriResult
        The right path's, over the same segments.

    Returns
    -------
    dict
        `mri_m_per_km` [m/km] and `mri_segments`.
    """
    pairs = zip(left.segments, right.segments, strict=True)
    return {
        "mri_m_per_km": 0.5 * (left.iri_m_per_km + right.iri_m_per_km),
        "mri_segments": [{"start_m": a.start_m, "end_m": a.end_m, "mri_m_per_km": 0.5 * (a.iri_m_per_km + b.iri_m_per_km)}
                         for a, b in pairs],
    }  # fmt: skip


def load_profile(
    path: str, lateral: float = 0.0, columns: Sequence[str] | None = None, units: Sequence[str] | None = None
) -> tuple[RoadProfile, RoadProfile | None]:
    """A measured profile for `analyse_track`: OpenCRG or a text table.

    An OpenCRG file (suffix `.crg`: its reference line at `lateral`, positive left) or a text table
    (`ridelab.roads.text_profiles.read_profile_text`: ridelab's CSV, an estimate's `road_profile.csv`, a
    profiler's numeric export).

    Parameters
    ----------
    path : str
        The file.
    lateral : float
        An OpenCRG file's lateral position [m].
    columns : sequence of str or None
        A text table's distance and elevation columns, by name or 1-based number.
    units : sequence of str or None
        A text table's units (`m`, `mm`, `ft`, `in`).

    Returns
    -------
    tuple of (RoadProfile, RoadProfile or None)
        The left (or only) track and the right one if the file has it.
    """
    from ridelab.roads.measured import read_profile_crg
    from ridelab.roads.text_profiles import read_profile_text

    if str(path).lower().endswith(".crg"):
        return read_profile_crg(path, lateral), None
    return read_profile_text(path, columns, units)


def analyse_profile(path: str, segment_m: float = 100.0, lateral: float = 0.0, columns: Sequence[str] | None = None,
                    units: Sequence[str] | None = None) -> tuple[dict[str, Any], dict[str, TrackAnalysis]]:  # fmt: skip
    """`ridelab road`'s analysis of a profile file (`load_profile`).

    Each track's `analyse_track` (named `"track"`, or `"left"` and `"right"` for two) and the `road.json`
    document (`road_document`).

    Parameters
    ----------
    path : str
        A `.crg` file or a text table.
    segment_m : float
        IRI segment length [m].
    lateral : float
        An OpenCRG file's lateral position [m] (positive left).
    columns : sequence of str or None
        A text table's distance and elevation columns, by name or 1-based number.
    units : sequence of str or None
        A text table's units (`m`, `mm`, `ft`, `in`).

    Returns
    -------
    document : dict
        `road.json`.
    tracks : dict of str to TrackAnalysis
        Each track's analysis.
    """
    left, right = load_profile(path, lateral, columns, units)
    if right is None:
        tracks = {"track": analyse_track(left, segment_m, path)}
    else:
        tracks = {"left": analyse_track(left, segment_m, path), "right": analyse_track(right, segment_m, path)}
    first = next(iter(tracks.values()))
    return road_document(first, tracks.get("right"), left, path, segment_m), tracks
