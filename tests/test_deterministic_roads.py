"""Road events and measured tracks on the continuous truth (docs/explanation/method.md#truth-plant for deterministic
roads, issue 17): a profile is
a straight line between its samples, and the truth receives that road's exact increments over each step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.pipeline import run
from ridelab.roads.events import _ramp_responses, linear_road_drive
from ridelab.roads.profiles import RoadProfile
from ridelab.scenario.files import parse_scenario

QUIET = {"validation": {"enabled": False}}


def _passive(road: dict, dt: float, duration: float, road_input: str = "continuous"):  # type: ignore[no-untyped-def]
    sc = parse_scenario({"road": road, "plant": {"road_input": road_input}, **QUIET,
                         "simulation": {"dt": dt, "duration": duration, "discard": 0.0, "controllers": ["passive"]}})  # fmt: skip
    res = run(sc)
    return res.design, res.trajectories["passive"]


def _lsim(d, road_at, T, x0):  # type: ignore[no-untyped-def]
    """The truth's states by scipy.signal.lsim with linear interpolation of the inputs between the samples T — exact
    for road inputs that are straight lines between them (an independent derivation)."""
    v = d.truth
    ir = v.input_index(v.roads)
    u, L = d.speed, d.vehicle.length
    U = np.column_stack([road_at(u * T), road_at(u * T - L)])
    sys_ = ss.StateSpace(v.A, v.B[:, ir], np.eye(v.A.shape[0]), np.zeros((v.A.shape[0], 2)))
    return ss.lsim(sys_, U, T, X0=x0, interp=True)[2]


def test_ramp_road_response_is_the_analytic_one() -> None:
    # a ramp (5 cm over 3 m from 5 m on) at 30 km/h: its kinks at 0.6 s and 0.96 s (and at 1.056 s, 1.416 s under
    # the rear axle) lie on the 0.5 ms grid of the reference, so lsim's straight lines are the road exactly
    road = {"kind": "ramp", "height": 0.05, "length": 3.0, "position": 5.0}
    d, tr = _passive(road, 0.002, 4.0)
    T = np.arange(0.0, 4.0 + 1e-9, 0.0005)
    X = _lsim(d, lambda s: 0.05 * np.clip((s - 5.0) / 3.0, 0.0, 1.0), T, tr.x[0])[::4][: tr.x.shape[0]]
    scale = np.abs(X).max(axis=0)
    assert (np.abs(tr.x - X).max(axis=0) <= 1e-9 * scale).all()
    # the held road is the approximation: percent-level off on the velocities
    _, held = _passive(road, 0.002, 4.0, "held")
    assert (np.abs(held.x - X).max(axis=0) > 1e-3 * scale).any()


def test_ramp_responses_closed_form() -> None:
    # R(tau) = int_0^tau e^{A(tau-s)} b s ds: for a scalar a, (e^{a tau} - 1 - a tau) / a^2 (and tau^2/2 at a -> 0)
    for a in (-3.0, -1e-6, 2.0):
        taus = np.array([1e-5, 1e-3, 0.1, 1.0])
        R = _ramp_responses(np.array([[a]]), np.array([1.0]), taus)[:, 0]
        exact = np.where(abs(a) * taus < 1e-8, taus**2 / 2, (np.expm1(a * taus) - a * taus) / a**2)
        assert R == pytest.approx(exact, rel=1e-9)


def _track(tmp_path: Path, x: np.ndarray, y: np.ndarray, name: str = "track.csv") -> Path:
    p = tmp_path / name
    p.write_text("distance_m,height_m\n" + "".join(f"{a:.6f},{b:.15f}\n" for a, b in zip(x, y, strict=True)))
    return p


def test_halving_the_profile_spacing_changes_nothing(tmp_path: Path) -> None:
    # a measured track at 0.1 m and the same straight-line road sampled at 0.05 m (its midpoints interpolated): the
    # same road, so the same run (the interpolation error of a straight line is zero); the default truth (no
    # [plant] road_input): a newcomer's measured profile runs as it is
    rng = np.random.default_rng(3)
    x = np.arange(0.0, 120.0, 0.1)
    y = np.cumsum(rng.standard_normal(x.size)) * 2e-3
    xf = np.arange(0.0, 119.95, 0.05)
    runs = []
    for name, (xs, ys) in {"coarse.csv": (x, y), "fine.csv": (xf, np.interp(xf, x, y))}.items():
        f = _track(tmp_path, xs, ys, name)
        sim = {"dt": 0.001, "duration": 10.0, "discard": 0.0, "controllers": ["passive", "lqr"]}
        sc = parse_scenario({"road": {"kind": "csv", "file": str(f)}, **QUIET, "simulation": sim})
        assert sc.plant.road_input == "continuous"
        runs.append(run(sc).trajectories)
    for c in ("passive", "lqr"):
        a, b = runs[0][c].signals, runs[1][c].signals
        for s in a:
            assert np.abs(a[s] - b[s]).max() <= 1e-9 * max(np.abs(a[s]).max(), 1e-12), (c, s)


@pytest.mark.parametrize("dt", [0.002, 0.005])
def test_dt_does_not_change_the_run_on_a_smooth_profile(tmp_path: Path, dt: float) -> None:
    # the continuous truth is exact at every dt: 1, 2 and 5 ms give the same passive states at the common instants
    x = np.arange(0.0, 200.0, 0.05)
    y = 0.02 * np.sin(2 * np.pi * x / 7.0) + 0.01 * np.sin(2 * np.pi * x / 2.3)
    f = _track(tmp_path, x, y)
    out = {}
    for step in (0.001, dt):
        sim = {"dt": step, "duration": 8.0, "discard": 0.0, "controllers": ["passive"]}
        sc = parse_scenario({"road": {"kind": "csv", "file": str(f)}, **QUIET, "simulation": sim})
        out[step] = run(sc).trajectories["passive"].x
    k = round(dt / 0.001)
    fine, coarse = out[0.001][::k], out[dt]
    n = min(fine.shape[0], coarse.shape[0])
    assert (np.abs(fine[:n] - coarse[:n]).max(axis=0) <= 1e-8 * np.abs(fine).max(axis=0) + 1e-15).all()


def test_drive_sums_to_the_zoh_increment_on_a_flat_grade() -> None:
    # invariant: a constant road (a plateau) gives Gamma_0 b q per step, the held road's exact increment
    A = np.array([[0.0, 1.0], [-40.0, -3.0]])
    B = np.array([[0.0], [40.0]])
    p = RoadProfile(distance=np.array([-10.0, 100.0]), height=np.array([0.07, 0.07]))
    inc = linear_road_drive([p], [0.0], 10.0, 0.0, 0.01, 50, A, B)
    from ridelab.models.statespace import zoh

    _, G = zoh(A, B, 0.01)
    assert inc == pytest.approx(np.tile(G[:, 0] * 0.07, (50, 1)), rel=1e-12)


def test_a_bump_runs_on_the_default_truth_and_exact_statistics_do_not_apply() -> None:
    d, tr = _passive({"kind": "bump", "height": 0.05, "length": 1.0, "position": 5.0}, 0.001, 3.0)
    assert d.road_input == "continuous"
    assert np.abs(tr.x).max() > 0.0
