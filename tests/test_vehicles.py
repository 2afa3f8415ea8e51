"""Every vehicle model through the one code path: scenario, design, exact statistics, simulation, outputs.

Invariants: a half car whose pitch inertia decouples its axles (``J = ms lf lr``) is two quarter cars, so the
front quarter car (body share ``ms lr / L``) on the same road has the half car's front exact statistics, in the
whole pipeline (design, closed loops, exact statistics) as in the models.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app
from ridelab.control.analysis import exact_rms
from ridelab.control.controllers import PASSIVE
from ridelab.control.exact import controller_loop, exact_change_pct, exact_loop_rms
from ridelab.control.scenario import design
from ridelab.errors import ScenarioError
from ridelab.models import fullcar, halfcar, quartercar
from ridelab.models.halfcar import HalfCarParams
from ridelab.models.quartercar import RMS_SIGNALS as QUARTER_SIGNALS
from ridelab.models.quartercar import QuarterCarParams
from ridelab.models.statespace import StateSpace
from ridelab.pipeline import analyze, run
from ridelab.scenario.files import parse_scenario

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
    assert d.vehicle.kind == "quarter" and d.signals == QUARTER_SIGNALS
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
    assert ev["per_corner"] == ev["per_axle"]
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
    conforms(rob, "robustness")
    assert {p["parameter"] for p in rob["sweep"]} == {"sprung_mass", "spring", "damper", "tyre"}
    assert analyze(parse_scenario(_quarter())).metrics["controllers"]["lqg"]["rms_exact"]["susp"] > 0


def test_mu_of_scalar_blocks_for_one_and_many_actuators() -> None:
    from ridelab.control.margins import mu_scalar_blocks, mu_two_blocks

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


# ---------------------------------------------------------------------------------------------------------------- full car


def _half_of(p: fullcar.FullCarParams) -> HalfCarParams:
    """The half car carrying half the body of a full car on each side."""
    return HalfCarParams(
        sprung_mass=p.sprung_mass / 2, pitch_inertia=p.pitch_inertia / 2, unsprung_mass_front=p.unsprung_mass_front,
        unsprung_mass_rear=p.unsprung_mass_rear, spring_front=p.spring_front, spring_rear=p.spring_rear,
        damper_front=p.damper_front, damper_rear=p.damper_rear, tyre_front=p.tyre_front, tyre_rear=p.tyre_rear,
        cg_to_front=p.cg_to_front, cg_to_rear=p.cg_to_rear,
    )  # fmt: skip


def _response(sys: StateSpace, outputs: list[str], inputs: list[str], w: np.ndarray) -> np.ndarray:
    """Transfer from the sum of ``inputs`` (driven together) to ``outputs`` at s = j w, shape (n_w, n_out)."""
    b = sys.B[:, sys.input_index(inputs)].sum(axis=1)
    d = sys.D[:, sys.input_index(inputs)].sum(axis=1)
    n = sys.A.shape[0]
    X = np.linalg.solve(1j * w[:, None, None] * np.eye(n)[None] - sys.A[None], np.broadcast_to(b[:, None], (w.size, n, 1)))
    iy = sys.output_index(outputs)
    return np.asarray((sys.C[iy] @ X)[:, :, 0] + d[iy][None])


@pytest.mark.parametrize("preset", ["special-vehicle", "passenger-car"])
def test_full_car_on_identical_tracks_is_the_half_car_with_no_roll(preset: str) -> None:
    p = dataclasses.replace(fullcar.PRESETS[preset], anti_roll_front=2e4, anti_roll_rear=1e4)  # (bars: no effect)
    full, half = fullcar.full_car(p), halfcar.half_car(_half_of(p))
    w = 2 * np.pi * np.geomspace(0.1, 30.0, 40)
    pairs = [("body_acc", "body_acc"), ("pitch_acc", "pitch_acc"), ("susp_front_left", "susp_front"),
             ("susp_rear_right", "susp_rear"), ("tyre_front_right", "tyre_front"), ("wheel_acc_rear_left", "wheel_acc_rear")]
    for drive_full, drive_half in ((["road_front_left", "road_front_right"], ["road_front"]),
                                   (["road_rear_left", "road_rear_right"], ["road_rear"]),
                                   (["force_front_left", "force_front_right"], ["force_front"]),
                                   (["force_rear_left", "force_rear_right"], ["force_rear"])):  # fmt: skip
        Hf = _response(full, [a for a, _ in pairs] + ["roll_acc"], drive_full, w)
        Hh = _response(half, [b for _, b in pairs], drive_half, w)
        scale = np.abs(Hh).max(axis=0)
        np.testing.assert_allclose(Hf[:, :-1] / scale, Hh / scale, atol=1e-9, err_msg=str(drive_full))
        assert np.abs(Hf[:, -1]).max() < 1e-9 * np.abs(Hf[:, 0]).max()  # no roll


def test_full_car_modes_decoupled_are_the_quarter_cars_closed_form() -> None:
    # J = ms lf lr: heave and pitch split into a front and a rear quarter car per wheel (body share ms lr / (2 L))
    p0 = fullcar.PRESETS["special-vehicle"]
    p = dataclasses.replace(p0, pitch_inertia=p0.sprung_mass * p0.cg_to_front * p0.cg_to_rear)
    L = p.wheelbase
    expected = []
    for share, mu, ks, kt in ((p.cg_to_rear / L, p.unsprung_mass_front, p.spring_front, p.tyre_front),
                              (p.cg_to_front / L, p.unsprung_mass_rear, p.spring_rear, p.tyre_rear)):  # fmt: skip
        q = QuarterCarParams(sprung_mass=p.sprung_mass * share / 2, unsprung_mass=mu, spring=ks, damper=0.0, tyre=kt)
        expected += list(quartercar.modal_frequencies(q).values())
    got = sorted(fullcar.modal_frequencies(p).values())
    for f in expected:
        assert min(abs(g - f) for g in got) < 1e-9 * f, (f, got)
    # an anti-roll bar stiffens roll alone: the in-phase modes stay
    stiff = fullcar.modal_frequencies(dataclasses.replace(p, anti_roll_front=5e4, anti_roll_rear=5e4))
    soft = fullcar.modal_frequencies(p)
    assert stiff["roll"] > soft["roll"] and stiff["bounce"] == pytest.approx(soft["bounce"], rel=1e-12)


def test_full_car_lqr_on_identical_tracks_is_the_half_cars_on_each_side() -> None:
    # the full car's default weights are the half car's with twice the body weight (the cost is twice the half car's
    # on each side): the full car's LQR is the half car's, and so are the exact changes through the whole pipeline
    sc = {"simulation": {"duration": 4.0, "discard": 1.0, "controllers": ["passive", "lqr"]}, "validation": {"runs": 4,
          "duration": 1.0}}  # fmt: skip
    full = design(parse_scenario({**sc, "vehicle": {"model": "full"}, "road": {"coherence": "identical"}}))
    half = design(parse_scenario({**sc, "vehicle": _half_of(full.params).as_dict()}))
    cf, ch = exact_change_pct(full, full.controllers["lqr"]), exact_change_pct(half, half.controllers["lqr"])
    for a, b in (("body_acc", "body_acc"), ("pitch_acc", "pitch_acc"), ("susp_front_left", "susp_front"),
                 ("tyre_rear_right", "tyre_rear")):  # fmt: skip
        assert cf[a] == pytest.approx(ch[b], abs=1e-6), (a, cf[a], ch[b])
    rms = exact_loop_rms(full, full.controllers["lqr"])
    # no roll, to rounding: the exact RMS is the square root of a variance that cancels to ~1e-14 of the body's
    assert rms["roll_acc"] < 1e-6 * rms["body_acc"]


def test_full_car_one_wheel_lifting_off_counts_that_wheels_events_only() -> None:
    # a bump on the left track, run until just before the rear axle reaches it: only the front-left wheel is thrown
    sc = {
        "vehicle": {"model": "full"}, "plant": {"model": "nonlinear", "road_input": "held"},
        "road": {"kind": "bump", "height": 0.12, "length": 0.4, "position": 10.0, "side": "left"},
        "simulation": {"duration": 1.55, "discard": 0.2, "controllers": ["passive"]}, "validation": {"enabled": False},
    }  # fmt: skip
    ev = run(parse_scenario(sc)).metrics["controllers"]["passive"]["events"]
    per = ev["per_axle"]
    assert per["lift_off_events_front_left"] >= 1 and per["airborne_s_front_left"] > 0
    others = [c for c, _ in fullcar.CORNERS if c != "front_left"]
    assert all(per[f"lift_off_events_{c}"] == 0 and per[f"airborne_s_{c}"] == 0 for c in others), per
    assert ev["lift_off_events"] == per["lift_off_events_front_left"]


def test_an_event_on_one_side_needs_two_wheel_tracks() -> None:
    sc = {"plant": {"road_input": "held"}, "road": {"kind": "bump", "height": 0.05, "length": 0.5, "side": "left"}}
    with pytest.raises(ScenarioError) as exc:
        design_and_road = design(parse_scenario(sc))
        from ridelab.simulation.draws import wheel_road

        wheel_road(design_and_road, np.random.default_rng(0))
    assert exc.value.key == "road.side"
    with pytest.raises(ScenarioError) as exc:
        parse_scenario({"road": {"side": "left"}})
    assert exc.value.key == "road.side"


def test_full_car_cli_run_analyze_and_robustness_with_every_controller_kind(tmp_path: Path) -> None:
    p = tmp_path / "full.toml"
    p.write_text(
        '[vehicle]\nmodel = "full"\nanti_roll_front = 20000.0\n[road]\ncoherence = "isotropic"\n'
        '[simulation]\nduration = 3.0\ndiscard = 1.0\ncontrollers = ["passive", "prev", "semi"]\n'
        '[validation]\nruns = 4\nduration = 1.0\n[controller.prev]\nkind = "preview_lqg"\npreview_order = 6\n'
        '[controller.semi]\nkind = "skyhook"\nc_sky = 8000.0\nsemi_active = true\ndamper_range = [500.0, 20000.0]\n',
        encoding="utf-8",
    )
    light = tmp_path / "light.toml"  # (the exact commands on the preview design alone: a sweep is 30 designs' worth)
    light.write_text(p.read_text(encoding="utf-8").replace('"passive", "prev", "semi"', '"passive", "prev"'),
                     encoding="utf-8")  # fmt: skip
    for args in (["run", str(p), "--out", str(tmp_path / "r"), "--no-figures"],
                 ["analyze", str(light), "--out", str(tmp_path / "a"), "--no-figures"],
                 ["robustness", str(light), "--out", str(tmp_path / "b"), "--no-figures"]):  # fmt: skip
        out = runner.invoke(app, args)
        assert out.exit_code == 0, (args, out.output)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text(encoding="utf-8"))
    conforms(m, "metrics")
    assert m["controllers"]["prev"]["rms_exact"]["roll_acc"] > 0 and m["controllers"]["semi"]["rms_exact"] is None
    assert "a_w_roll" in m["controllers"]["prev"]["comfort"]
    header = (tmp_path / "r" / "timeseries.csv").read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header[:5] == ["t", "road_front_left", "road_front_right", "road_rear_left", "road_rear_right"]
    rob = json.loads((tmp_path / "b" / "robustness.json").read_text(encoding="utf-8"))
    conforms(rob, "robustness")
    assert "roll_inertia" in {q["parameter"] for q in rob["sweep"]} and "prev" in rob["margins"]


def test_sensor_ranking_of_the_full_car_needs_a_pool() -> None:
    from ridelab.studies.tuning import MAX_POOL, rank_sensors

    d = design(parse_scenario({"vehicle": {"model": "full"}, "validation": {"enabled": False}}))
    assert len(d.vehicle.sensors) > MAX_POOL
    with pytest.raises(ScenarioError) as exc:
        rank_sensors(d, "lqg")
    assert exc.value.key == "--pool"
    ranked, best = rank_sensors(d, "lqg", candidates=("body_acc", "roll_acc", "susp_front_left"))
    assert len(ranked) == 7 and best is not None
