"""Nonlinear plant, events and sensor faults (issue 4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ridelab.control.scenario import Design
from ridelab.models.halfcar import RMS_SIGNALS
from ridelab.models.nonlinear import nonlinear_plant
from ridelab.pipeline import run
from ridelab.roads.inputs import wheel_inputs
from ridelab.roads.profiles import sample_ou_profile
from ridelab.scenario.files import parse_scenario
from ridelab.scenario.schema import PlantSection
from ridelab.simulation.draws import unit_noise, wheel_road
from ridelab.simulation.faults import FaultSpec, draw_faults
from ridelab.simulation.loop import simulate, simulate_plant
from ridelab.simulation.metrics import first_index, rms_table

ALL_SENSORS = ["body_acc", "pitch_acc", "wheel_acc_front", "wheel_acc_rear", "susp_front", "susp_rear"]
SHORT = {
    "simulation": {"duration": 20.0, "discard": 5.0, "controllers": ["passive", "lqr", "lqg"]},
    "validation": {"enabled": False},
}
NL4 = PlantSection(model="nonlinear", substeps=4, tyre_lift_off=False)


def _road(d: Design, n: int, seed: int = 0):  # type: ignore[no-untyped-def]
    from ridelab.roads.inputs import iso_wheel_inputs

    return iso_wheel_inputs(d.road, d.speed, d.params.wheelbase, 1e-3, n, np.random.default_rng(seed))


def test_nonlinear_plant_without_active_limits_is_the_linear_plant(paper_design: Design) -> None:
    d = paper_design
    n = 10_000
    # the continuous road on the plant's substep grid: the linear kernel sums the substep increments
    road = wheel_road(dataclasses.replace(d, scenario=d.scenario.model_copy(update={"plant": NL4})), np.random.default_rng(0), n)
    assert road.drive is not None and road.drive.increments.shape[0] == 4 * n
    noise = unit_noise(np.random.default_rng(1), n, sensors=d.vehicle.sensors)
    ctrls = [d.controllers[c] for c in ("passive", "lqr", "lqg")]
    lin = simulate(d.system, road, 1e-3, ctrls, noise, RMS_SIGNALS)
    # limits far away: never active, so every step is the exact linear one
    plant = nonlinear_plant(d.vehicle, 1e-3, force_limit=1e9, travel_limit=10.0, lift_off=False, substeps=4)
    nl = simulate_plant(plant, road, 1e-3, ctrls, noise, None, RMS_SIGNALS, 0)
    for c in lin:
        assert np.allclose(nl[c][0].x, lin[c].x, rtol=1e-9, atol=1e-12)
        for s in RMS_SIGNALS:
            ref = lin[c].signals[s]
            assert np.allclose(nl[c][0].signals[s], ref, rtol=1e-8, atol=1e-9 + 1e-11 * np.abs(ref).max())
        ev = nl[c][1]
        assert ev.saturation_pct == 0 and ev.bump_stop_contacts == 0 and ev.lift_off_events == 0


def test_lagged_actuator_reaches_the_command(paper_design: Design) -> None:
    # first-order lag: the step average of the free response is exact
    d = paper_design
    plant = nonlinear_plant(d.vehicle, 1e-3, actuator_bandwidth_hz=20.0, lift_off=False)
    w = 2 * np.pi * 20.0
    assert plant.lag_gamma == pytest.approx((1 - np.exp(-w * 1e-3)) / (w * 1e-3))
    assert np.allclose(plant.E[8:, 8:], np.exp(-w * 1e-3 / 4) * np.eye(2))
    assert np.allclose(plant.bump_stiffness, [10 * d.params.spring_front, 10 * d.params.spring_rear])


def test_halving_dt_changes_the_nonlinear_rms_by_less_than_1pct(paper_design: Design) -> None:
    d = paper_design
    profile = sample_ou_profile(d.road, np.arange(-5.0, 100.0, 0.001), np.random.default_rng(4))
    out = {}
    for dt in (1e-3, 5e-4):
        n = round(11.0 / dt)
        road = wheel_inputs(profile, d.speed, d.params.wheelbase, dt, n)
        plant = nonlinear_plant(
            d.vehicle, dt, force_limit=2500.0, actuator_bandwidth_hz=20.0, travel_limit=0.05, lift_off=True
        )
        runs = simulate_plant(
            plant, road, dt, [d.controllers["passive"], d.controllers["lqr"]], None, None, RMS_SIGNALS,
            first_index(dt, 1.0),
        )  # fmt: skip
        rms = {c: rms_table(tr, first_index(dt, 1.0), RMS_SIGNALS) for c, (tr, _) in runs.items()}
        out[dt] = {(c, s): v for c, t in rms.items() for s, v in t.items() if v > 0}
        ev = runs["lqr"][1]
        assert ev.saturation_pct > 1 and ev.bump_stop_contacts > 0 and ev.lift_off_events > 0  # the limits are really hit
    for key, v in out[1e-3].items():
        assert out[5e-4][key] == pytest.approx(v, rel=0.01), key


def test_events_are_counted(paper_design: Design) -> None:
    r = run(parse_scenario({**SHORT, "plant": {"model": "nonlinear", "force_limit": 1500.0, "travel_limit": 0.04}}))
    ev = {c: e["events"] for c, e in r.metrics["controllers"].items()}
    assert ev["lqr"]["saturation_pct"] > 5 and ev["passive"]["saturation_pct"] == 0
    assert ev["passive"]["bump_stop_contacts"] > 0 and ev["passive"]["lift_off_events"] > 0 and ev["passive"]["airborne_s"] > 0
    assert set(ev["lqg"]) >= {"saturation_pct", "bump_stop_contacts", "lift_off_events", "airborne_s"}
    # the linear default reports no events section at all (docs/reference/outputs.md: absent means linear)
    lin = run(parse_scenario(SHORT)).metrics["controllers"]["lqg"]
    assert "events" not in lin


def _faulty(faults: dict[str, dict[str, object]], **kalman: object) -> dict[str, object]:
    sim = {**SHORT["simulation"], "controllers": ["passive", "lqg"]}  # type: ignore[dict-item]
    return run(parse_scenario({**SHORT, "simulation": sim, "faults": faults, "kalman": kalman})).metrics["controllers"]["lqg"]


def test_one_percent_20_sigma_spikes_are_gated() -> None:
    spikes = {s: {"spike_rate": 0.01, "spike_size": 20.0} for s in ALL_SENSORS}
    gated = _faulty(spikes)
    deg = gated["faults"]["degradation_pct"]
    assert abs(deg["body_acc"]) <= 10.0
    est = gated["faults"]["estimation_degradation_pct"]
    assert max(abs(est[s]) for s in ("ddzs", "dzs", "dzuf", "dzur")) < 10.0
    assert 0.3 < gated["estimation"]["rejected_pct"] < 1.5
    # without the gate the same spikes reach the estimate
    ungated = _faulty(spikes, gating=False)
    est_u = ungated["faults"]["estimation_degradation_pct"]
    assert max(est_u[s] for s in ("ddzs", "dzs", "dzuf")) > 20.0
    assert ungated["estimation"]["rejected_pct"] == 0.0


def test_missing_samples_use_partial_updates_and_never_reach_the_state() -> None:
    faults = {"susp_front": {"nan_rate": 0.3}, "body_acc": {"dropouts": [[8.0, 14.0]]}}
    partial = _faulty(faults)
    assert partial["faults"]["degradation_pct"]["body_acc"] < 5.0
    assert partial["events"]["covariance_repairs"] == 0
    assert all(np.isfinite(v) for v in partial["estimation"]["rms_error"].values())
    # 30 % of one sensor and 6 of 15 s of another: (0.3 + 0.4) / 6 of all samples
    assert partial["estimation"]["rejected_pct"] == pytest.approx(100 * (0.3 + 6 / 15) / 6, abs=1.5)
    whole = _faulty(faults, partial_updates=False)
    assert whole["faults"]["degradation_pct"]["body_acc"] > 10.0
    assert whole["faults"]["estimation_degradation_pct"]["dzs"] > 5 * max(
        partial["faults"]["estimation_degradation_pct"]["dzs"], 1.0
    )


def test_stuck_sensor_and_bias_drift_are_reported() -> None:
    m = _faulty({"susp_rear": {"stuck_from": 10.0}, "body_acc": {"bias_rate": 0.01}})
    assert np.isfinite(m["faults"]["degradation_pct"]["body_acc"])
    assert m["estimation"]["rejected_pct"] > 0  # the stuck sensor soon fails the gate


def test_draw_faults_rates_and_windows() -> None:
    seeds = dict(zip(["a", "b"], np.random.SeedSequence(0).spawn(2), strict=True))
    spec = {"a": FaultSpec(spike_rate=0.01, nan_rate=0.02, dropouts=((1.0, 2.0),), stuck_from=5.0, bias_rate=0.1)}
    f = draw_faults(spec, ["a", "b"], [0.5, 1.0], 1e-3, 100_000, seeds)
    # the same sensor meets the same faults in a filter with other sensors (its own stream)
    g = draw_faults(spec, ["b", "a"], [1.0, 0.5], 1e-3, 100_000, seeds)
    assert np.array_equal(f.additive[:, 0], g.additive[:, 1]) and np.array_equal(f.missing[:, 0], g.missing[:, 1])
    n = 100_000
    spikes = np.count_nonzero(np.abs(f.additive[:, 0] - 0.1 * np.arange(n) * 1e-3) > 1e-9)
    assert spikes == pytest.approx(0.01 * n, abs=4 * np.sqrt(0.01 * n))  # binomial, 4 sigma
    assert np.count_nonzero(~np.isfinite(f.corrupt[:, 0])) == pytest.approx(0.02 * n, abs=4 * np.sqrt(0.02 * n))
    assert f.missing[:, 0].sum() == 1000 and f.stuck_at[0] == 5000 and f.stuck_at[1] == n
    assert not f.additive[:, 1].any() and not f.missing[:, 1].any()
    assert dataclasses.replace(spec["a"], nan_rate=0.0).nan_rate == 0.0


def test_full_issue_scenario_completes_and_stays_honest() -> None:
    # actuator limit + lag, bump stops, lift-off and 1 % 20-sigma spikes on every sensor
    plant = {
        "model": "nonlinear",
        "force_limit": 8000.0,
        "actuator_bandwidth_hz": 20.0,
        "travel_limit": 0.10,
        "tyre_lift_off": True,
    }
    faults = {s: {"spike_rate": 0.01, "spike_size": 20.0} for s in ALL_SENSORS}
    sc = parse_scenario({**SHORT, "plant": plant, "faults": faults})
    m = run(sc).metrics["controllers"]
    assert m["lqg"]["events"]["lift_off_events"] > 0
    assert abs(m["lqg"]["faults"]["degradation_pct"]["body_acc"]) <= 10.0
    assert m["lqg"]["change_pct"]["body_acc"] < -15  # still better than passive on the nonlinear plant


def test_one_road_for_every_plant_and_every_substep_count(paper_design: Design) -> None:
    # common random numbers: the nonlinear plant whose limits are never reached reproduces the linear plant on the
    # same scenario and seed (the road is drawn on the control steps and refined to the substeps conditionally)
    from ridelab.simulation.scenario import simulate_scenario

    # (the innovation gate off: the linear healthy plant runs its steady filter without one, the nonlinear plant
    # gates, and a Gaussian innovation beyond the 0.9999 gate, 1 in 10 000 samples, would be kept out)
    base = paper_design.scenario
    sc = base.model_copy(update={"simulation": base.simulation.model_copy(update={"duration": 4.0, "discard": 1.0}),
                                 "kalman": base.kalman.model_copy(update={"gating": False})})  # fmt: skip
    lin = simulate_scenario(dataclasses.replace(paper_design, scenario=sc))
    roads = {}
    for m in (4, 8):
        plant = PlantSection(model="nonlinear", substeps=m, force_limit=1e7, travel_limit=5.0, tyre_lift_off=False)
        d = dataclasses.replace(paper_design, scenario=sc.model_copy(update={"plant": plant}))
        nl = simulate_scenario(d)
        roads[m] = nl.road
        for c, tr in lin.trajectories.items():
            for s, ref in tr.signals.items():
                scale = np.abs(ref).max()
                assert np.allclose(nl.trajectories[c].signals[s], ref, rtol=1e-6, atol=1e-6 * scale), (m, c, s)
            assert nl.events[c].saturation_pct == 0 and nl.events[c].bump_stop_contacts == 0
    for m in (4, 8):
        assert np.array_equal(roads[m].front, lin.road.front) and np.array_equal(roads[m].rear, lin.road.rear)
        assert roads[m].drive is not None and roads[m].drive.increments.shape[0] == m * lin.road.t.size
