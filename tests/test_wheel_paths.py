"""Both wheel paths of a full car's log: one surface with the isotropic coherence, estimated jointly (ridelab.recorded
.model.road_block; docs/how-to/recorded-data.md)."""

from __future__ import annotations

import numpy as np
import pytest

from log_reference import as_log as _as_log
from ridelab.errors import ScenarioError
from ridelab.recorded.estimation import estimate
from ridelab.recorded.model import log_model, road_block
from ridelab.recorded.synthetic import SETTLE_S, sensor_values
from ridelab.roads.spec import model_coherence
from ridelab.scenario.files import parse_scenario


def test_the_road_block_is_the_truths_two_tracks() -> None:
    # closed form: each track keeps the OU road's PSD, and the cross-spectrum over it is the rational coherence
    # 1 / (1 + (2 pi n B / x_c)^2) (ridelab.roads.spec.track_sources) in the states [q_left, q_right, w]
    sc = parse_scenario({"vehicle": {"model": "full"}})
    spec, u = sc.road.spec(), 30 / 3.6
    sides = sc.car().sides
    A, G, _, _ = road_block(spec, u, 2, "isotropic", sides)
    n = np.array([0.02, 0.1, 0.5, 2.0])  # [cycles/m]
    w = 2 * np.pi * n * u
    S = []
    for wk in w:
        H = np.linalg.solve(1j * wk * np.eye(A.shape[0]) - A, G)[:2]
        S.append(H @ (0.5 * H.conj().T))  # (two-sided intensity 1/2)
    S = np.array(S)
    a, b = spec.rate(u), spec.noise_gain(u)
    ou = 0.5 * b**2 / (w**2 + a**2)
    assert np.allclose(S[:, 0, 0].real, ou, rtol=1e-10) and np.allclose(S[:, 1, 1].real, ou, rtol=1e-10)
    assert np.allclose(S[:, 0, 1].real / ou, model_coherence(n, abs(sides["left"] - sides["right"])), atol=1e-10)
    assert np.allclose(S[:, 0, 1].imag, 0.0, atol=1e-12 * ou.max())
    with pytest.raises(ScenarioError, match=r"road\.coherence"):
        road_block(spec, u, 2, "identical", sides)


@pytest.fixture(scope="module")
def full_drive() -> dict:  # type: ignore[type-arg]
    """A passive run of the paper's vehicle as a full car on one isotropic surface (its two tracks coherent), 20 ms,
    240 s after settling, its eleven sensors with their noise; estimated with the tracks coherent and independent."""
    from ridelab.pipeline import run

    h, every = 0.02, 4  # (the truth at 5 ms, logged every fourth step)
    sim = {"dt": h / every, "duration": 240.0 + SETTLE_S, "discard": 0.0, "controllers": ["passive"]}
    sc = parse_scenario({"vehicle": {"model": "full"}, "road": {"seed": 4}, "validation": {"enabled": False},
                         "simulation": sim})  # fmt: skip
    res = run(sc)
    d, tr = res.design, res.trajectories["passive"]
    k0 = round(SETTLE_S / h) * every
    sensors = tuple(d.kalman.sensors)
    rng = np.random.default_rng(5)
    Y = sensor_values(d.vehicle.system, tr, sensors)[k0::every]
    Y = Y + np.asarray(d.kalman.noise_std) * rng.standard_normal(Y.shape)
    log = _as_log(Y, np.zeros((Y.shape[0], len(d.vehicle.system.forces))), sensors, h, d.speed)
    front = {("right" if c.lateral < 0 else "left"): i for i, c in enumerate(d.vehicle.corners) if c.road_offset == 0}
    out = {"log": log, "truth": {t: tr.r[k0::every, i] for t, i in front.items()}}
    for coherence in ("isotropic", "independent"):
        m = log_model(d.vehicle, d.road, d.speed, h, sensors, d.kalman.noise_std, coherence=coherence)
        out[coherence] = (m, estimate(m, log))
    return out


def test_both_profiles_are_within_their_reported_std(full_drive: dict) -> None:  # type: ignore[type-arg]
    # RMS error / RMS reported std in [0.7, 1.4] for each wheel path, from the second second on (the bound)
    m, est = full_drive["isotropic"]
    k1 = round(1.0 / full_drive["log"].period)
    for i, t in enumerate(m.tracks):
        e = est.road[:, i] - full_drive["truth"][t]
        ratio = np.sqrt(np.mean(e[k1:] ** 2)) / np.sqrt(np.mean(est.road_std[k1:, i] ** 2))
        assert 0.7 <= ratio <= 1.4, (t, ratio)


def test_the_coherent_surface_knows_the_cross_level_far_better_than_independent_tracks(full_drive: dict) -> None:  # type: ignore[type-arg]
    # the left path's sensors tell about the right path's road (the coherence): the two paths' difference (the
    # cross-level the roll sees) is far better known than with the tracks taken as independent (measured: 1.3 mm
    # against 3.0 mm RMS). Each path's own error is not: its short wavelengths are seen by its own wheels either way
    # (within 0.2 % below 20 m, measured) and its absolute level is the road's slow drift, 0.037-0.038 m RMS either
    # way — where independent tracks claim 0.032 m (error / std 1.19) and one surface 0.040 m (0.94)
    (m, est), (mi, ind) = full_drive["isotropic"], full_drive["independent"]
    truth = full_drive["truth"]
    k1 = round(1.0 / full_drive["log"].period)

    def cross_error(mm: object, ee: object) -> float:
        lr = ee.road[:, mm.tracks.index("left")] - ee.road[:, mm.tracks.index("right")]  # type: ignore[attr-defined]
        return float(np.sqrt(np.mean((lr - truth["left"] + truth["right"])[k1:] ** 2)))

    assert cross_error(m, est) < 0.6 * cross_error(mi, ind)
