"""The likelihood of a vehicle's free scenario keys given its logs (docs/how-to/identification.md).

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
(`ridelab.recorded.model.log_model`: the vehicle and the OU road discretised exactly at the log's period, the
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

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.recorded.model import log_model
from ridelab.recorded.spectra import (
    CoreSpectrum,
    LogSpectra,
    SegmentClass,
    autocovariance,
    core_spectrum,
    density_grid,
    expected_periodogram,
)
from ridelab.scenario.schema import Scenario

__all__ = [
    "Likelihood",
    "spectral_nis",
]
#: The step in `log theta` of the spectra's central differences (gradient, Fisher information).
DERIVATIVE_STEP = 1e-4
#: The step in `log theta` of the observed information's second differences of the log-likelihood.
HESSIAN_STEP = 2e-3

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


# --- the scenario's keys ----------------------------------------------------------------------------------------

_FREE_FORMS = "vehicle.<key> (or the bare [vehicle] key), road.gq_n0 or kalman.noise_std.<sensor>"


def canonical_key(sc: Scenario, key: str) -> str:
    """A free key in its full form: a bare `[vehicle]` key (`<key>`) as `vehicle.<key>`; any other key as given
    (`value_of` checks it)."""
    if "." not in key and key in sc.vehicle.params().as_dict():
        return "vehicle." + key
    return key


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
            m = log_model(car, sc.road.spec(), g.speed, g.period, g.sensors, [std[s] for s in g.sensors], prior=False,
                          coherence=sc.road.coherence)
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
