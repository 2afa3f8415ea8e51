"""Two wheel tracks: the coherence model, its road processes, their simulation and the exact statistics over them."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.control.analysis import exact_rms, loop_system
from ridelab.control.controllers import PASSIVE
from ridelab.control.exact import controller_loop, exact_loop_rms
from ridelab.control.frequency import integrate_psd
from ridelab.control.scenario import design
from ridelab.errors import ScenarioError
from ridelab.pipeline import run
from ridelab.roads.inputs import sample_source
from ridelab.roads.spec import ISOTROPIC_XC, RoadSpec, TrackSource, isotropic_coherence, model_coherence, ou_source, track_sources
from ridelab.scenario.files import parse_scenario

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


def test_full_car_measured_roads_give_each_track_its_own_road(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from ridelab.simulation.draws import wheel_road

    s = np.arange(0.0, 80.0, 0.05)
    left, right = 0.01 * np.sin(2 * np.pi * s / 7.0), 0.01 * np.cos(2 * np.pi * s / 5.0)
    csv = tmp_path / "two.csv"
    csv.write_text("distance_m,height_m,height_right_m\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(s, left, right,
                   strict=True)), encoding="utf-8")  # fmt: skip
    base = {"vehicle": {"model": "full"}, "plant": {"road_input": "held"}, "validation": {"enabled": False},
            "simulation": {"duration": 2.0, "discard": 0.5, "controllers": ["passive"]}}  # fmt: skip
    d = design(parse_scenario({**base, "road": {"kind": "csv", "file": str(csv)}}))
    w = wheel_road(d, np.random.default_rng(0))
    r, L = w.r, d.vehicle.length
    pos = L + d.speed * w.t  # the front axle (the rear one on the track's first sample at t = 0)
    np.testing.assert_allclose(r[:, 0], np.interp(pos, s, left), atol=1e-12)  # front left
    np.testing.assert_allclose(r[:, 1], np.interp(pos, s, right), atol=1e-12)  # front right
    np.testing.assert_allclose(r[:, 3], np.interp(pos - L, s, right), atol=1e-12)  # rear right
    pycrg = pytest.importorskip("pycrg")
    v = np.array([-1.0, 0.0, 1.0])
    crg = tmp_path / "t.crg"
    pycrg.write(str(crg), 0.02 * np.sin(2 * np.pi * s / 9.0)[:, None] + 0.01 * v[None, :], 0.05, v, fmt="KDBI")
    d = design(parse_scenario({**base, "road": {"kind": "crg", "file": str(crg)}}))
    r = wheel_road(d, np.random.default_rng(0)).r
    half = d.vehicle.sides["left"]  # the left track at +t/2, the right at -t/2: the cross slope 0.01 m/m between them
    np.testing.assert_allclose(r[:, 0] - r[:, 1], 0.01 * 2 * half, atol=1e-8)
