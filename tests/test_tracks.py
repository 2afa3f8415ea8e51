"""Two wheel tracks: the coherence model, its road processes, their simulation and the exact statistics over them."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.analysis import exact_rms, integrate_psd, loop_system
from ridelab.config import parse_scenario
from ridelab.controllers import PASSIVE
from ridelab.errors import ScenarioError
from ridelab.pipeline import controller_loop, design, exact_loop_rms, run
from ridelab.road import (
    ISOTROPIC_XC,
    RoadSpec,
    TrackSource,
    isotropic_coherence,
    model_coherence,
    ou_source,
    sample_source,
    track_sources,
)

ROAD = RoadSpec(gq_n0=4096e-6)
SPEED = 30.0 / 3.6
TRACK = 1.9


def _psd(src: TrackSource, f: np.ndarray) -> np.ndarray:
    """One-sided PSD of a road process's height at ``f`` [Hz]: ``2 w |c (j w I - A)^-1 b|^2`` [m^2/Hz]."""
    w = 2 * np.pi * f
    H = np.array([src.c @ np.linalg.solve(1j * wk * np.eye(src.m) - src.A, src.b) for wk in w])
    return 2.0 * src.w * np.abs(H) ** 2


def test_isotropic_coherence_closed_form_and_the_rational_fit() -> None:
    # x K1(x) at x = 1: K1(1) = 0.6019072301972346 (Abramowitz & Stegun, Table 9.8)
    assert isotropic_coherence(np.array([1.0 / (2 * np.pi * TRACK)]), TRACK)[0] == pytest.approx(0.6019072301972346, rel=1e-12)
    n = np.geomspace(1e-4, 5.0, 4000)
    iso, fit = isotropic_coherence(n, TRACK), model_coherence(n, TRACK)
    assert iso[0] == pytest.approx(1.0, abs=1e-4) and iso[-1] < 1e-10  # coherent long waves, independent short ones
    assert np.abs(fit - iso).max() < 0.034  # the fit's largest difference (x_c = 1.183)
    assert ISOTROPIC_XC == pytest.approx(1.183)


def test_track_processes_keep_the_iso_psd_and_give_the_model_coherence() -> None:
    (s_sum, *_), (s_diff, *_) = track_sources(ROAD, SPEED, "isotropic", TRACK)
    f = np.geomspace(0.01, 20.0, 50)
    G = _psd(ou_source(ROAD, SPEED), f)
    Gs, Gd = _psd(s_sum, f), _psd(s_diff, f)
    n = f / SPEED
    np.testing.assert_allclose(Gs + Gd, G, rtol=1e-10)  # each track: G_s + G_d = the ISO road's PSD
    np.testing.assert_allclose((Gs - Gd) / G, model_coherence(n, TRACK), rtol=1e-9, atol=1e-12)  # cross / auto
    # and the stationary variance of a track is the ISO road's
    var = sum(src.c @ src.stationary_covariance() @ src.c for src in (s_sum, s_diff))
    assert var == pytest.approx(ROAD.variance, rel=1e-10)


def test_sampled_tracks_have_the_model_psd_and_coherence() -> None:
    rng = np.random.default_rng(11)
    dt, n = 0.02, 2**17  # 2600 s at 30 km/h
    t = np.arange(n) * dt
    parts = track_sources(ROAD, SPEED, "isotropic", TRACK)
    q = [sample_source(src, t, rng) for src, _, _ in parts]
    left, right = q[0] + q[1], q[0] - q[1]
    nseg = 2**11
    f, Gll = ss.welch(left, fs=1 / dt, nperseg=nseg)
    _, Grr = ss.welch(right, fs=1 / dt, nperseg=nseg)
    _, Glr = ss.csd(left, right, fs=1 / dt, nperseg=nseg)
    K = 2 * n // nseg - 1  # Hann segments, half overlap
    band = (f > 0.1) & (f < 5.0)
    G = ROAD.model_psd(f / SPEED) / SPEED
    # Welch: relative std of a PSD estimate ~ 1/sqrt(K_eff) (K_eff ~ K/1.9 for half-overlapped Hann)
    rel = 4.0 * np.sqrt(1.9 / K)
    for Gx in (Gll, Grr):
        assert np.all(np.abs(Gx[band] / G[band] - 1.0) < rel + 0.05), np.abs(Gx[band] / G[band] - 1.0).max()
    gamma = np.real(Glr[band]) / np.sqrt(Gll[band] * Grr[band])
    expected = model_coherence(f[band] / SPEED, TRACK)
    # the normalised cross-spectrum's std ~ (1 - gamma^2)/sqrt(K_eff)
    bound = 4.0 * (1.0 - expected**2) * np.sqrt(1.9 / K) + 0.02
    assert np.all(np.abs(gamma - expected) < bound), np.abs(gamma - expected).max()


def test_a_multi_state_road_process_gives_the_one_state_roads_exact_statistics(paper_design) -> None:  # type: ignore[no-untyped-def]
    # the OU with an unobserved second state (c = [1, 0]) is the same road: the m-state path of the exact statistics
    # reproduces the one-state path to rounding
    d = paper_design
    ou = ou_source(d.road, d.speed)
    twin = TrackSource(A=np.array([[ou.A[0, 0], 0.0], [1.0, -3.0]]), b=np.array([ou.b[0], 0.0]), c=np.array([1.0, 0.0]),
                       w=ou.w)  # fmt: skip
    for c in ("passive", "lqg"):
        one = exact_rms(controller_loop(d, d.controllers[c]), d.road, d.speed, d.delay)
        loop = loop_system(d.truth, d.controllers[c], d.dt, d.signals, d.road_input, None, [(twin, np.eye(2))])
        two = exact_rms(loop, d.road, d.speed, d.delay)
        for s in d.signals:
            assert two[s] == pytest.approx(one[s], rel=1e-9, abs=1e-12), (c, s)


FULL = {"vehicle": {"model": "full"}, "validation": {"runs": 4, "duration": 1.0}}


def test_full_car_exact_psd_integrates_to_its_exact_covariance() -> None:
    d = design(parse_scenario({**FULL, "simulation": {"duration": 4.0, "discard": 1.0, "controllers": ["passive", "lqg"]}}))
    for c in ("passive", "lqg"):
        loop = controller_loop(d, d.controllers[c], ["body_acc", "roll_acc", "susp_front_left", "tyre_rear_right"])
        ex = exact_rms(loop, d.road, d.speed, d.delay)
        ms = integrate_psd(loop, d.road, d.speed, d.delay)
        for s, v in ex.items():
            assert ms[s] == pytest.approx(v**2, rel=2e-5), (c, s)


def test_full_car_roll_grows_as_the_tracks_lose_coherence() -> None:
    sc = {**FULL, "simulation": {"duration": 4.0, "discard": 1.0, "controllers": ["passive"]}}
    roll = {}
    for coh in ("identical", "isotropic", "independent"):
        d = design(parse_scenario({**sc, "road": {"coherence": coh}}))
        roll[coh] = exact_loop_rms(d, PASSIVE)["roll_acc"]
    assert roll["identical"] < 1e-9 < roll["isotropic"] < roll["independent"]


def test_full_car_simulation_on_coherent_tracks_agrees_with_its_exact_statistics() -> None:
    res = run(parse_scenario({**FULL, "simulation": {"duration": 62.0, "discard": 2.0, "controllers": ["passive", "lqg"]},
                              "validation": {"enabled": False}}))  # fmt: skip
    for c in ("passive", "lqg"):
        ex = res.metrics["controllers"][c]["rms_exact"]
        for s in ("body_acc", "pitch_acc", "roll_acc", "susp_front_left", "tyre_rear_right"):
            x = res.trajectories[c].signals[s][res.start :]
            blocks = (x[: x.size // 12 * 12] ** 2).reshape(12, -1).mean(axis=1)
            se = blocks.std(ddof=1) / np.sqrt(blocks.size)  # batch means of 5 s (road correlation ~ 2 s)
            assert abs(blocks.mean() - ex[s] ** 2) < 4 * se, (c, s, blocks.mean(), ex[s] ** 2, se)


def test_coherence_keys_are_checked() -> None:
    for bad, key in (({"road": {"coherence": "isotropic"}}, "road.coherence"),
                     ({**FULL, "road": {"generator": "fft"}, "plant": {"road_input": "held"}}, "road.generator")):  # fmt: skip
        with pytest.raises(ScenarioError) as exc:
            parse_scenario(bad)
        assert exc.value.key == key
    parse_scenario({**FULL, "road": {"generator": "fft", "coherence": "independent"}, "plant": {"road_input": "held"}})
