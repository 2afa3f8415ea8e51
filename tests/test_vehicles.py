"""Every vehicle model through the one code path: scenario, design, exact statistics, simulation, outputs.

Invariants: a half car whose pitch inertia decouples its axles (``J = ms lf lr``) is two quarter cars, so the
front quarter car (body share ``ms lr / L``) on the same road has the half car's front exact statistics, in the
whole pipeline (design, closed loops, exact statistics) as in the models.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ridelab.analysis import exact_rms
from ridelab.cli import app
from ridelab.config import parse_scenario
from ridelab.controllers import PASSIVE
from ridelab.errors import ScenarioError
from ridelab.models.quartercar import RMS_SIGNALS as QUARTER_SIGNALS
from ridelab.pipeline import analyze, controller_loop, design, exact_loop_rms, run

runner = CliRunner()

SHORT = {
    "simulation": {"duration": 12.0, "discard": 2.0, "controllers": ["passive", "lqr", "lqg"]},
    "validation": {"runs": 4, "duration": 1.0},
}

#: A half car with J = ms lf lr (decoupled axles) and the quarter car of its front corner.
HALF = {"sprung_mass": 3000.0, "pitch_inertia": 3000.0 * 1.6 * 2.2, "cg_to_front": 1.6, "cg_to_rear": 2.2}
FRONT = {"sprung_mass": 3000.0 * 2.2 / 3.8, "unsprung_mass": 300.0, "spring": 120e3, "damper": 8e3, "tyre": 900e3}


def _quarter(**extra: object) -> dict[str, object]:
    return {**SHORT, "vehicle": {"model": "quarter", **FRONT}, **extra}


def test_quarter_car_scenario_is_designed_with_its_own_defaults() -> None:
    d = design(parse_scenario(_quarter()))
    assert d.car.kind == "quarter" and d.signals == QUARTER_SIGNALS
    assert d.model.sys.states == ("zu", "zs", "dzu", "dzs", "q")
    assert d.kalman.sensors == ("body_acc", "wheel_acc", "susp")  # the quarter car's default sensors
    assert set(d.weights(d.scenario.lqr)) == {"body_acc", "susp", "tyre"} and d.delay == 0.0
    assert np.all(np.linalg.eigvals(d.model.forces.A - d.model.forces.B @ d.lqr.K).real < 0)


def test_decoupled_half_car_front_is_the_front_quarter_car_exactly() -> None:
    half = design(parse_scenario({**SHORT, "vehicle": HALF}))
    quarter = design(parse_scenario(_quarter()))
    h, q = exact_loop_rms(half, PASSIVE), exact_loop_rms(quarter, PASSIVE)
    # (the exact statistics of the sampled loops: the same road law under the front tyre, 0.01 % agreement)
    assert q["susp"] == pytest.approx(h["susp_front"], rel=1e-4)
    assert q["tyre"] == pytest.approx(h["tyre_front"], rel=1e-4)
    body_front = exact_rms(controller_loop(half, PASSIVE, ["body_acc_front"]), half.road, half.speed, half.delay)
    assert q["body_acc"] == pytest.approx(body_front["body_acc_front"], rel=1e-4)


def test_quarter_car_run_simulation_agrees_with_its_exact_statistics() -> None:
    res = run(parse_scenario(_quarter(simulation={**SHORT["simulation"], "duration": 62.0})))
    m = res.metrics
    assert set(m["controllers"]["lqg"]["rms"]) == set(QUARTER_SIGNALS)
    assert m["controllers"]["lqg"]["comfort"]["a_w_pitch"] is None  # no pitch: none reported
    assert set(m["controllers"]["passive"]["road_holding"]) >= {"dlc_wheel", "lift_off_probability_wheel"}
    for c in ("passive", "lqr", "lqg"):
        ex = m["controllers"][c]["rms_exact"]
        for s in ("body_acc", "susp", "tyre"):
            # batch means: 12 blocks of 5 s (several road correlation times, 1/(2 pi nq u) ~ 2 s, each), the mean
            # square within 4 standard errors of the exact one
            x = res.trajectories[c].signals[s][res.start :]
            blocks = (x[: x.size // 12 * 12] ** 2).reshape(12, -1).mean(axis=1)
            se = blocks.std(ddof=1) / np.sqrt(blocks.size)
            assert abs(blocks.mean() - ex[s] ** 2) < 4 * se, (c, s, blocks.mean(), ex[s] ** 2, se)
    assert m["controllers"]["lqg"]["change_pct_exact"]["body_acc"] < 0  # the LQG makes the ride better
    assert json.dumps(m, allow_nan=False)


def test_quarter_car_nonlinear_plant_counts_its_one_wheel() -> None:
    plant = {"model": "nonlinear", "force_limit": 3000.0, "travel_limit": 0.03}
    res = run(parse_scenario(_quarter(plant=plant, road={"iso_class": "F"}, validation={"enabled": False})))
    ev = res.metrics["controllers"]["passive"]["events"]
    assert set(ev["per_axle"]) == {"bump_stop_contacts_wheel", "lift_off_events_wheel", "airborne_s_wheel"}
    assert ev["bump_stop_contacts"] == ev["per_axle"]["bump_stop_contacts_wheel"] > 0


def test_a_half_car_key_on_the_quarter_car_is_refused_naming_the_key() -> None:
    for bad, key in (
        ({"vehicle": {"model": "quarter", "spring_front": 1e5}}, "vehicle.spring_front"),
        ({"vehicle": {"model": "quarter"}, "lqr": {"susp_front": 1.0}}, "lqr.susp_front"),
        ({"vehicle": {"model": "quarter"}, "kalman": {"sensors": ["pitch_acc"]}}, "kalman.sensors"),
        ({"vehicle": {"model": "truck"}}, "vehicle.model"),
    ):
        with pytest.raises(ScenarioError) as exc:
            parse_scenario(bad)
        assert exc.value.key == key, exc.value


def test_quarter_car_cli_run_analyze_and_robustness(tmp_path: Path) -> None:
    p = tmp_path / "q.toml"
    p.write_text(
        '[vehicle]\nmodel = "quarter"\n[simulation]\nduration = 4.0\ndiscard = 1.0\ncontrollers = ["passive", "lqg"]\n'
        "[validation]\nruns = 4\nduration = 1.0\n",
        encoding="utf-8",
    )
    for args in (["run", str(p), "--out", str(tmp_path / "r")], ["analyze", str(p), "--out", str(tmp_path / "a")],
                 ["robustness", str(p), "--out", str(tmp_path / "b")]):  # fmt: skip
        out = runner.invoke(app, args)
        assert out.exit_code == 0, (args, out.output)
    header = (tmp_path / "r" / "timeseries.csv").read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header[:2] == ["t", "road"] and "lqg.susp" in header
    rob = json.loads((tmp_path / "b" / "robustness.json").read_text(encoding="utf-8"))
    assert {p["parameter"] for p in rob["sweep"]} == {"sprung_mass", "spring", "damper", "tyre"}
    assert analyze(parse_scenario(_quarter())).metrics["controllers"]["lqg"]["rms_exact"]["susp"] > 0


def test_mu_of_scalar_blocks_for_one_and_many_actuators() -> None:
    from ridelab.margins import mu_scalar_blocks, mu_two_blocks

    rng = np.random.default_rng(3)
    one = rng.standard_normal((5, 1, 1)) + 1j * rng.standard_normal((5, 1, 1))
    np.testing.assert_allclose(mu_scalar_blocks(one), np.abs(one[:, 0, 0]))
    diag = np.zeros((4, 3, 3), dtype=complex)
    for i in range(3):
        diag[:, i, i] = rng.standard_normal(4) + 1j * rng.standard_normal(4)
    np.testing.assert_allclose(mu_scalar_blocks(diag), np.abs(diag).max(axis=(1, 2)), rtol=1e-9)  # mu of diag: max
    # four blocks: the D-scaled bound lies between mu (here the exact two-block value of an embedded 2x2) and the
    # unstructured sigma_max
    M2 = rng.standard_normal((20, 2, 2)) + 1j * rng.standard_normal((20, 2, 2))
    M4 = np.zeros((20, 4, 4), dtype=complex)
    M4[:, :2, :2] = M2
    bound = mu_scalar_blocks(M4)
    assert np.all(bound >= mu_two_blocks(M2) * (1 - 1e-9))
    assert np.all(bound <= np.linalg.svd(M4, compute_uv=False)[:, 0] * (1 + 1e-9))
