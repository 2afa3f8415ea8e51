"""Identification (docs/how-to/identification.md): the debiased Whittle likelihood's parts against closed forms and
dense references,
recovery and interval coverage on ridelab's own truth, the identifiability refusals and the command."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from log_reference import dense_transition
from output_schemas import conforms
from ridelab.cli import app
from ridelab.errors import ScenarioError
from ridelab.models.statespace import psd_factor
from ridelab.recorded import identification as idn
from ridelab.recorded import likelihood as lkh
from ridelab.recorded import spectra as spc
from ridelab.recorded.logs import Log
from ridelab.recorded.model import log_model
from ridelab.recorded.synthetic import simulated_log
from ridelab.scenario.files import load_scenario, parse_scenario

runner = CliRunner()
pytestmark = pytest.mark.xdist_group("identification")  # (one process: the logs and the fits are shared)

RATE_HZ = 50.0  # (the wheel hop, 9 Hz, below the 25 Hz Nyquist frequency; the model samples exactly, aliasing included)
KEYS = ("vehicle.spring_front", "vehicle.spring_rear", "vehicle.damper_front", "vehicle.damper_rear", "road.gq_n0")
START = np.array([1.3, 0.8, 1.25, 0.75, 2.0])  # the start, relative to the truth


def _truth():  # type: ignore[no-untyped-def]
    return parse_scenario({"road": {"iso_class": "E"}})


def _true_values() -> np.ndarray:
    return np.array([lkh.value_of(_truth(), k) for k in KEYS])


def _start():  # type: ignore[no-untyped-def]
    return lkh.with_values(_truth(), dict(zip(KEYS, _true_values() * START, strict=True)))


# --- closed forms and dense references --------------------------------------------------------------------------


def _ar1() -> spc.CoreSpectrum:
    a, q, r = 0.95, 0.3, 0.2
    return spc.CoreSpectrum(lags=np.array([0]), A=np.array([[[a]]]), C=np.array([[[1.0]]]), Q=np.array([[q]]),
                            R=np.array([r]), Gu=np.zeros((1, 0)), Du=np.zeros((1, 0)))  # fmt: skip


def _ar1_covariance(L: int) -> np.ndarray:
    a, q, r = 0.95, 0.3, 0.2
    tau = np.abs(np.arange(L)[:, None] - np.arange(L)[None, :])
    return a**tau * q / (1 - a**2) + r * (tau == 0)


def _one_sensor_log(y: np.ndarray) -> Log:
    return Log(file="ar1", t=np.arange(y.size), period=1.0, sensors={"y": y}, forces=np.zeros((y.size, 0)), speed=1.0,
               lost_rows=0)  # fmt: skip


@pytest.mark.parametrize("missing", [False, True])
def test_expected_periodogram_of_an_ar1_equals_the_dense_quadratic_form(missing: bool) -> None:
    # closed form: x[k+1] = a x[k] + w, y = x + v has c(0) = q / (1 - a^2) + r, c(tau) = a^|tau| q / (1 - a^2);
    # E[d_k d_k^*] = w' diag(e^-jwt) C diag(e^jwt) w with the Toeplitz covariance C written out densely and w the
    # taper, zero where a sample is missing (a segment with a 10-sample gap and scattered empty cells)
    L = 256
    y = np.ones(2 * L)
    if missing:
        y[40:50] = np.nan
        y[[7, 100, 201]] = np.nan
    data = spc.log_spectra(_one_sensor_log(y), ["y"], segment_s=L, prewhitening_order=0)
    assert data.taper.L == L and data.n_segments == 3
    cls = data.classes[0]
    w = data.taper.h * (np.isfinite(y[:L]) if missing else 1.0)
    freq = 2 * np.pi * data.taper.bins / L
    E = w[None, :] * np.exp(-1j * np.outer(freq, np.arange(L)))  # (n_b, L): d_k = E y
    dense = np.real(np.einsum("kt,ts,ks->k", E, _ar1_covariance(L), np.conj(E)))
    got = spc.expected_periodogram(spc.autocovariance(_ar1(), 1.0, L), data.taper, cls)[:, 0, 0]
    assert np.allclose(got.real, dense, rtol=1e-9, atol=0)
    assert np.abs(got.imag).max() <= 1e-12 * dense.max()


def test_prewhitened_expected_periodogram_equals_the_dense_quadratic_form() -> None:
    # the same closed form through the sensor's prewhitening filter y_f(t) = sum_j a_j y(t - j) (fitted to an AR(1)
    # draw with a gap): E[d d^*] = e' A C A' e with A the dense filter matrix over the segment and the p samples
    # before it, w zero where y_f is undefined (its first p samples and after the gap)
    L, p = 256, 3
    rng = np.random.default_rng(4)
    n = 2 * L + p
    x = np.zeros(n)
    for k in range(1, n):
        x[k] = 0.95 * x[k - 1] + np.sqrt(0.3) * rng.standard_normal()
    y = x + np.sqrt(0.2) * rng.standard_normal(n)
    y[60:63] = np.nan
    data = spc.log_spectra(_one_sensor_log(y), ["y"], segment_s=L, prewhitening_order=p)
    assert data.taper.L == L
    a = data.prewhitening[0]
    assert a[0] == 1.0 and a[1] < -0.3  # (a whitening filter of a low-pass sequence: not the identity)
    cls = data.classes[0]  # (the first segment, samples p .. p + L - 1: y_f undefined from the gap to p after it)
    defined = np.ones(L, dtype=bool)
    defined[60 - p : 63] = False
    A = np.zeros((L, L + p))  # y_f over the segment from y over its p samples before and itself
    for t in range(L):
        A[t, t : t + p + 1] = a[::-1]
    C = _ar1_covariance(L + p)
    w = data.taper.h * defined
    freq = 2 * np.pi * data.taper.bins / L
    E = w[None, :] * np.exp(-1j * np.outer(freq, np.arange(L)))
    dense = np.real(np.einsum("kt,ts,ks->k", E, A @ C @ A.T, np.conj(E)))
    got = spc.expected_periodogram(spc.autocovariance(_ar1(), 1.0, L, data.prewhitening), data.taper, cls)[:, 0, 0]
    assert np.allclose(got.real, dense, rtol=1e-8, atol=0)


def test_expected_periodogram_of_white_noise_is_its_variance() -> None:
    white = spc.CoreSpectrum(lags=np.array([0]), A=np.zeros((1, 1, 1)), C=np.zeros((1, 1, 1)), Q=np.zeros((1, 1)),
                             R=np.array([0.2]), Gu=np.zeros((1, 0)), Du=np.zeros((1, 0)))  # fmt: skip
    data = spc.log_spectra(_one_sensor_log(np.ones(1024)), ["y"], segment_s=256, prewhitening_order=0)
    got = spc.expected_periodogram(spc.autocovariance(white, 1.0, 256), data.taper, data.classes[0])
    assert np.allclose(got[:, 0, 0].real, 0.2, rtol=1e-12)  # (sum h^2 = 1)


@pytest.mark.parametrize("period", [0.004, 0.02])
def test_core_spectrum_equals_the_dense_models_transfer(period: float) -> None:
    # reference: the log model's dense transition (tests/log_reference.py), S = H (zI - F)^-1 Q (.)^H H' + R at a few
    # frequencies; ridelab evaluates only the core, the delay line's entries as powers of z (a whole delay at 4 ms,
    # a fractional one with moments at 20 ms)
    sc = _truth()
    m = log_model(sc.car(), sc.road.spec(), sc.road.speed, period, tuple(sc.kalman.sensors),
                  sc.kalman.resolved_noise_std(), prior=False)  # fmt: skip
    F, _, Q = dense_transition(m)
    H = m.H.copy()
    H[:, [i for i, s in enumerate(m.states) if s.startswith("offset_")]] = 0.0
    w = np.array([0.013, 0.2, 1.1, 2.9])
    core = spc.core_spectrum(m).density(w)
    for k, wk in enumerate(w):
        T = H @ np.linalg.solve(np.exp(1j * wk) * np.eye(m.n) - F, np.eye(m.n))
        S = T @ Q @ np.conj(T.T) + np.diag(m.R)
        assert np.abs(core[k] - S).max() <= 1e-9 * np.abs(S).max()


def test_kappa_is_the_exact_variance_factor_of_the_ordinates() -> None:
    # closed form for white noise y ~ N(0, I): the sum of the used ordinates of every half-overlapping segment is
    # y' B y with B = Re(W^H W) (W stacks the tapered DFT rows), of variance 2 tr(B^2); kappa counts it per
    # ordinate (interior segments: two neighbours each; P segments have 2 (P - 1) neighbour pairs)
    taper = spc.segment_taper(64)
    L, P = taper.L, 40
    n = L // 2 * (P + 1)
    rows = []
    for p in range(P):
        s = p * L // 2
        for k in taper.bins:
            r = np.zeros(n, dtype=complex)
            r[s : s + L] = taper.h * np.exp(-2j * np.pi * k * np.arange(L) / L)
            rows.append(r)
    W = np.array(rows)
    B = np.real(np.conj(W.T) @ W)
    per_ordinate = 2 * np.trace(B @ B) / len(rows)  # (one complex ordinate alone, |d|^2 ~ Exp(1): variance 1)
    assert per_ordinate == pytest.approx(taper.kappa, rel=0.01)  # (the end segments and bins lack a neighbour: < 1 %)
    assert 1.05 < taper.kappa < 1.3


# --- on ridelab's own truth ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fits() -> list:  # type: ignore[type-arg]
    """Three seeds' 60 s logs at 50 Hz of the paper's vehicle, each identified alone from a start 20-100 % off."""
    out = []
    for seed in (3, 4, 5):
        log, _ = simulated_log(_truth(), RATE_HZ, 60.0, seed, offsets=[0.3, -0.2, 0.5, -0.4, 0.01, -0.02])
        out.append((log, idn.identify(_start(), KEYS, [log], validate=False)))
    return out


def test_recovery_and_interval_coverage_on_three_seeds(fits: list) -> None:  # type: ignore[type-arg]
    # the estimate within 3.5 standard errors of the truth for every key and seed (P ~ 0.7 % that one of 15 honest
    # intervals misses so far) and 11 of the 15 true values inside their 95 % interval (binomial: P(<= 10) = 0.06 %)
    true = _true_values()
    inside = 0
    for _, r in fits:
        assert r.converged, r.message
        z = np.log(r.values / true) / r.log_std
        assert np.abs(z).max() < 3.5, dict(zip(KEYS, z, strict=True))
        ci = r.ci95()
        inside += int(np.sum((ci[:, 0] <= true) & (true <= ci[:, 1])))
        assert np.abs(r.values / true - 1)[:4].max() < 0.01  # (springs and dampers within 1 % on 60 s at 50 Hz)
    assert inside >= 11


def _with_gaps(log: Log, seed: int) -> Log:
    """1 % empty cells, 0.5 % lost rows and a 2 s dropout of one sensor (the example logger's faults)."""
    rng = np.random.default_rng(seed)
    lost = rng.random(log.n) < 0.005
    sensors = {s: np.where((rng.random(log.n) < 0.01) | lost, np.nan, v) for s, v in log.sensors.items()}
    sensors["susp_front"][1000:1100] = np.nan
    return Log(file="gappy", t=log.t, period=log.period, sensors=sensors, forces=log.forces, speed=log.speed,
               lost_rows=int(lost.sum()))  # fmt: skip


def test_a_log_with_scattered_gaps_is_identified_as_precisely_as_complete(fits: list) -> None:  # type: ignore[type-arg]
    # the exact likelihood loses about what the gaps hold (here ~2.5 % of the samples): the std on the log with its
    # gaps within 1.2x of the same log's complete (measured 1.006-1.018 on seed 3; the spectral likelihood alone,
    # 5-10x), every key within 3.5 of its standard errors of the truth and within one of the complete log's estimate
    # (the two share 97.5 % of their data: their difference's std is sqrt(s_gaps^2 - s_complete^2) ~ 0.2 s)
    log, complete = fits[0]
    r = idn.identify(_start(), KEYS, [_with_gaps(log, 6)], validate=False)
    assert r.converged, r.message
    ratio = r.log_std / complete.log_std
    assert (ratio >= 0.99).all() and (ratio <= 1.2).all(), ratio  # (fewer samples: less information)
    z = np.log(r.values / _true_values()) / r.log_std
    assert np.abs(z).max() < 3.5, dict(zip(KEYS, z, strict=True))
    assert np.abs(np.log(r.values / complete.values) / r.log_std).max() < 1.0


def test_offsets_are_the_sensors_means_within_their_std(fits: list) -> None:  # type: ignore[type-arg]
    offsets = [0.3, -0.2, 0.5, -0.4, 0.01, -0.02]
    for _, r in fits:
        for (s, (v, sd)), o in zip(r.offsets.items(), offsets, strict=True):
            assert abs(v - o) < 4 * sd, (s, v, o, sd)


def test_likelihood_is_higher_at_the_truth_than_at_a_perturbed_vehicle(fits: list) -> None:  # type: ignore[type-arg]
    log = fits[0][0]
    lik = lkh.Likelihood(_truth(), KEYS, [spc.log_spectra(log, tuple(_truth().kalman.sensors))])
    z = np.log(_true_values())
    for i in range(len(KEYS)):
        for f in (0.95, 1.05):
            zp = z.copy()
            zp[i] += np.log(f)
            assert lik(z) > lik(zp), (KEYS[i], f)


def test_fisher_information_matches_the_finite_difference_hessian(fits: list) -> None:  # type: ignore[type-arg]
    # identity: with the data replaced by their expectation under theta0 (each class's gram = P I_k(theta0)), the
    # log-likelihood's Hessian at theta0 is minus the Fisher information; here the Fisher information from the
    # spectra's first derivatives against the second differences of the log-likelihood (different code paths)
    from dataclasses import replace

    log, r = fits[0]
    data = spc.log_spectra(log, tuple(_truth().kalman.sensors))
    lik0 = lkh.Likelihood(_truth(), KEYS, [data])
    z = np.log(_true_values())
    expected = [replace(cls, gram=cls.n_segments * Ik) for cls, (Ik, _) in zip(data.classes, lik0.model(z), strict=True)]
    lik = lkh.Likelihood(_truth(), KEYS, [replace(data, classes=tuple(expected))])
    _, g, F = lik.derivatives(z)
    H = -lik.hessian(z)
    scale = np.sqrt(np.outer(np.diag(F), np.diag(F)))
    assert np.abs((H - F) / scale).max() < 1e-3
    assert np.abs(np.linalg.solve(F, g)).max() < 1e-7  # (the expected data's maximum is theta0)
    # at the spectral search's maximum on the log itself (identify's start for the exact likelihood): the observed
    # information from the spectra's second derivatives equals the second differences of the log-likelihood; the
    # gradient vanishes there (a Newton step below 1 % of a standard error)
    b = np.log([lkh.bounds_of(k, v) for k, v in zip(KEYS, _true_values(), strict=True)])
    zr = idn._search(lik0, np.log(r.values), b[:, 0], b[:, 1], None)[0]
    H_fd, H_an = -lik0.hessian(zr), lik0.observed_information(zr)
    assert np.abs((H_an - H_fd) / np.sqrt(np.outer(np.diag(H_fd), np.diag(H_fd)))).max() < 2e-3
    _, g, F = lik0.derivatives(zr)
    assert np.abs(np.linalg.solve(F, g) / np.sqrt(np.diag(np.linalg.inv(F)))).max() < 0.01


def test_a_scale_invariant_free_set_is_refused_naming_it(fits: list) -> None:  # type: ignore[type-arg]
    # every mass, inertia, spring, damper and tyre scaled by one factor leaves the accelerations and deflections
    # unchanged: the Fisher information is singular there, refused before any search
    log = fits[0][0]
    keys = [f"vehicle.{k}" for k in _truth().vehicle.params().as_dict() if not k.startswith("cg_to")]
    with pytest.raises(ScenarioError) as e:
        idn.identify(_truth(), keys, [log])
    msg = str(e.value)
    assert "changes nothing the logs measure" in msg and "vehicle.sprung_mass" in msg and "vehicle.tyre_rear" in msg
    assert "\n" not in msg


def _forced_log(seed: int, n: int, period: float = 0.02, amp: float = 2000.0) -> Log:
    """A log drawn from the estimator's own model with white actuator forces of ``amp`` N std logged."""
    sc = _truth()
    sensors = tuple(sc.kalman.sensors)
    m = log_model(sc.car(), sc.road.spec(), sc.road.speed, period, sensors, sc.kalman.resolved_noise_std())
    rng = np.random.default_rng(seed)
    F0, Fq = psd_factor(m.P0), psd_factor(m.Q)
    x = F0 @ rng.standard_normal(F0.shape[1])
    U = amp * rng.standard_normal((n, m.Gu.shape[1]))
    Y = np.empty((n, len(sensors)))
    for k in range(n):
        Y[k] = m.H @ x + np.sqrt(m.R) * rng.standard_normal(len(sensors)) + (m.Du @ U[k - 1] if k else 0.0)
        x = m.predict_mean(x, U[k])
        x[m.core_rows] += Fq @ rng.standard_normal(Fq.shape[1])
    return Log(file=f"forced{seed}", t=np.arange(n) * period, period=period, sensors={s: Y[:, j] for j, s in
               enumerate(sensors)}, forces=U, speed=sc.road.speed, lost_rows=0)  # fmt: skip


def test_logged_forces_recover_the_vehicle_and_make_the_scale_seen() -> None:
    # with the actuator forces logged their response is subtracted (approximately: the segments' edges) and the
    # scale the passive log cannot see is seen: the full mass-spring-damper-tyre set is not refused
    log = _forced_log(1, 3000)
    keys = KEYS[:3]
    true = _true_values()[:3]
    start = lkh.with_values(_truth(), dict(zip(keys, true * START[:3], strict=True)))
    r = idn.identify(start, keys, [log], validate=False)
    assert r.converged, r.message
    assert np.abs(np.log(r.values / true) / r.log_std).max() < 3.5
    every = [f"vehicle.{k}" for k in _truth().vehicle.params().as_dict() if not k.startswith("cg_to")]
    lik = lkh.Likelihood(_truth(), every, [spc.log_spectra(log, tuple(log.sensors), spc.COARSE_SEGMENTS_S[0])])
    _, _, F = lik.derivatives(np.log([lkh.value_of(_truth(), k) for k in every]))
    assert idn.unidentifiable(F, every) is None


def test_a_noise_std_of_a_sensor_the_log_lacks_is_refused(fits: list) -> None:  # type: ignore[type-arg]
    log = fits[0][0]
    lacking = Log(file="no-pitch.csv", t=log.t, period=log.period,
                  sensors={**log.sensors, "pitch_acc": np.full(log.n, np.nan)}, forces=log.forces, speed=log.speed,
                  lost_rows=0)  # fmt: skip
    with pytest.raises(ScenarioError, match=r"kalman.noise_std.pitch_acc changes nothing the logs measure"):
        idn.identify(_truth(), ["vehicle.spring_front", "kalman.noise_std.pitch_acc"], [lacking])


def test_a_log_too_short_to_resolve_the_body_is_refused(fits: list) -> None:  # type: ignore[type-arg]
    log = fits[0][0]
    n = int(6.0 / log.period)  # (6 s: the final segments would be 2.56 s)
    short = Log(file="short.csv", t=log.t[:n], period=log.period, sensors={s: v[:n] for s, v in log.sensors.items()},
                forces=log.forces[:n], speed=log.speed, lost_rows=0)  # fmt: skip
    with pytest.raises(ScenarioError, match=r"short.csv = '6.0 s': a log of at least 8 s"):
        idn.identify(_start(), KEYS, [short])


def test_a_search_that_does_not_converge_says_so(fits: list, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[type-arg]
    from ridelab.recorded import timedomain

    monkeypatch.setattr(idn, "MAX_ITERATIONS", 1)
    monkeypatch.setattr(timedomain, "MAX_STEPS", 1)
    r = idn.identify(_start(), KEYS, [fits[0][0]], validate=False)
    assert not r.converged and "iteration limit (1)" in r.message and "step limit (1)" in r.message
    assert r.document()["converged"] is False


def test_gaps_enter_as_the_segments_sample_pattern(fits: list) -> None:  # type: ignore[type-arg]
    # a 2 s dropout and 1 % empty cells: the segments keep their samples (zero-filled, the pattern carried into the
    # expected periodogram); the likelihood at the truth stays higher than at a perturbed vehicle, and a sensor
    # present in fewer than half the samples of every segment leaves no segment to use
    log = fits[0][0]
    rng = np.random.default_rng(9)
    sensors = {s: np.where(rng.random(log.n) < 0.01, np.nan, v) for s, v in log.sensors.items()}
    sensors["susp_front"][1000:1100] = np.nan
    gappy = Log(file="gappy.csv", t=log.t, period=log.period, sensors=sensors, forces=log.forces, speed=log.speed,
                lost_rows=0)  # fmt: skip
    full = spc.log_spectra(log, tuple(log.sensors))
    part = spc.log_spectra(gappy, tuple(log.sensors))
    assert part.n_segments == full.n_segments and len(part.classes) == part.n_segments
    assert part.n_samples == full.n_samples and (part.counts < full.counts).all()  # (the same time points, fewer samples)
    lik = lkh.Likelihood(_truth(), KEYS, [part])
    z = np.log(_true_values())
    assert all(lik(z) > lik(z + d) for d in 0.05 * np.eye(len(KEYS)))
    sparse = {**sensors, "susp_front": np.where(np.arange(log.n) % 3 == 0, sensors["susp_front"], np.nan)}
    with pytest.raises(ScenarioError, match=r"gappy.csv.*at least one stretch of 20.48 s"):
        spc.log_spectra(Log(file="gappy.csv", t=log.t, period=log.period, sensors=sparse, forces=log.forces,
                            speed=log.speed, lost_rows=0), tuple(log.sensors))  # fmt: skip


# --- the command ------------------------------------------------------------------------------------------------------


def _write_logs(tmp_path: Path, fits: list) -> Path:  # type: ignore[type-arg]
    """Two of the fixture's logs as CSV and a scenario that starts from the fixture's start."""
    files = []
    for i, (log, _) in enumerate(fits[:2]):
        names = list(log.sensors)
        data = np.column_stack([log.t] + [log.sensors[s] for s in names])
        f = tmp_path / f"drive{i}.csv"
        np.savetxt(f, data, delimiter=",", header="time_s," + ",".join(names), comments="", fmt="%.10g")
        files.append(f.name)
    start = dict(zip(KEYS, _true_values() * START, strict=True))
    veh = "\n".join(f"{k.split('.')[1]} = {float(v)!r}" for k, v in start.items() if k.startswith("vehicle."))
    text = (f'name = "identify-test"\n[vehicle]\nmodel = "half"\n{veh}\n[road]\ngq_n0 = {float(start["road.gq_n0"])!r}\n'
            f"speed_kmh = 30.0\n[log]\nfile = {json.dumps(files)}\nspeed_kmh = 30.0\n")  # fmt: skip
    (tmp_path / "start.toml").write_text(text, encoding="utf-8")
    return tmp_path / "start.toml"


def test_identify_command_writes_spec_13(tmp_path: Path, fits: list) -> None:  # type: ignore[type-arg]
    scenario = _write_logs(tmp_path, fits)
    out = tmp_path / "out"
    res = runner.invoke(app, ["identify", str(scenario), "--free", ",".join(KEYS), "--out", str(out), "--no-figures"])
    assert res.exit_code == 0, res.output
    assert res.stdout.lstrip().startswith("CONVERGED"), res.stdout
    doc = json.loads((out / "identified.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-strict {c}"))
    conforms(doc, "identified")
    assert set(doc) >= {"parameters", "correlation", "log_likelihood", "n_samples", "iterations", "converged",
                        "validation"}  # fmt: skip
    for k in KEYS:
        p = doc["parameters"][k]
        assert set(p) >= {"value", "std", "ci95", "start"} and p["ci95"][0] < p["value"] < p["ci95"][1]
        assert doc["correlation"][k][k] == pytest.approx(1.0)
    assert len(doc["validation"]) == 2 and all("nis_cross_validated" in v for v in doc["validation"])
    # the scenario with the identified values, ready for ridelab run (its logs found from anywhere)
    sc = load_scenario(out / "identified.toml")
    assert sc.vehicle.params().as_dict()["spring_front"] == pytest.approx(doc["parameters"]["vehicle.spring_front"]["value"])
    assert sc.road.resolved_gq_n0() == pytest.approx(doc["parameters"]["road.gq_n0"]["value"])
    files = tomllib.loads((out / "identified.toml").read_text())["log"]["file"]
    assert all(Path(f).is_absolute() and Path(f).is_file() for f in files)


def test_a_bare_vehicle_key_is_the_vehicle_key() -> None:
    sc = _truth()
    assert lkh.canonical_key(sc, "spring_front") == "vehicle.spring_front"
    assert lkh.canonical_key(sc, "road.gq_n0") == "road.gq_n0" and lkh.canonical_key(sc, "gq_n0") == "gq_n0"
    assert lkh.value_of(sc, lkh.canonical_key(sc, "damper_rear")) == sc.vehicle.params().as_dict()["damper_rear"]


@pytest.mark.parametrize(("free", "needle"), [
    ("vehicle.wheelbase", "--free = 'vehicle.wheelbase': a key of the half car"),
    ("road.speed_kmh", "(or the bare [vehicle] key), road.gq_n0 or kalman.noise_std.<sensor>"),
    ("vehicle.spring_front,vehicle.spring_front", "each key once"),
    ("spring_front,vehicle.spring_front", "each key once"),  # (a bare [vehicle] key is the same key)
    ("spring_fornt", "(or the bare [vehicle] key)"),
])  # fmt: skip
def test_identify_command_bad_free_key_is_one_line(tmp_path: Path, fits: list, free: str, needle: str) -> None:  # type: ignore[type-arg]
    scenario = _write_logs(tmp_path, fits)
    res = runner.invoke(app, ["identify", str(scenario), "--free", free, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert needle in res.output and res.output.count("\n") == 1, res.output
    assert not (tmp_path / "o").exists()


def test_the_exact_estimate_is_the_exact_likelihoods_maximum_and_its_information_the_scores(fits: list) -> None:  # type: ignore[type-arg]
    # at identify's estimate: the exact likelihood's gradient (each sample's term's forward differences) vanishes —
    # the Newton step under the observed information within 0.15 of a standard error (the search stops when the
    # likelihood left to gain is below 5e-3: a step of at most 0.1 std) — and the scores' outer product (BHHH) is
    # the observed information within its statistical error: 3 000 samples, each diagonal entry a sum of squared
    # scores, relative sd ~ sqrt(8 / 3000) = 5 %: within [0.8, 1.25] is 4 sd
    from ridelab.recorded import timedomain

    log, r = fits[0]
    lik = lkh.Likelihood(_truth(), KEYS, [spc.log_spectra(log, tuple(_truth().kalman.sensors))])
    z = np.log(r.values)
    ll, g, B = timedomain._scores(lik.scenario, [log], z, r.log_std)
    assert ll == pytest.approx(r.log_likelihood, rel=1e-12)
    assert ll == pytest.approx(float(timedomain.log_likelihood_terms(lik.scenario(z), [log]).sum()), rel=1e-12)
    info = np.linalg.inv(np.diag(r.log_std) @ r.correlation @ np.diag(r.log_std))
    assert np.abs(np.linalg.solve(info, g) / r.log_std).max() < 0.15
    ratio = np.diag(B) / np.diag(info)
    assert (ratio > 0.8).all() and (ratio < 1.25).all(), ratio
