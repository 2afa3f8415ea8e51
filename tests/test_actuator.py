"""The actuator in the loop and in the design (``[plant] actuator_bandwidth_hz``, ``actuator_model = true``)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.control.analysis import loop_system
from ridelab.control.exact import exact_change_pct
from ridelab.control.margins import margins
from ridelab.control.scenario import Design, design
from ridelab.models.actuator import actuator_states, with_actuator
from ridelab.models.halfcar import FORCES, RMS_SIGNALS
from ridelab.models.nonlinear import nonlinear_plant
from ridelab.models.statespace import StateSpace
from ridelab.pipeline import analyze
from ridelab.roads.inputs import iso_wheel_inputs
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.arrays import static_state
from ridelab.simulation.draws import unit_noise
from ridelab.simulation.loop import simulate, simulate_plant

ACTUATOR_STATES = actuator_states(("force_front", "force_rear"))

ACT = {
    "plant": {"actuator_bandwidth_hz": 20.0},
    "simulation": {"controllers": ["passive", "lqr", "lqr_act", "lqg", "lqg_act"], "duration": 6.0, "discard": 1.0},
    "controller": {"lqr_act": {"kind": "lqr", "actuator_model": True}, "lqg_act": {"kind": "lqg", "actuator_model": True}},
    "validation": {"enabled": False},
}


@pytest.fixture(scope="module")
def act() -> Design:
    return design(parse_scenario(ACT))


def test_actuator_wrapper_is_a_first_order_lag(paper_design: Design) -> None:
    v = with_actuator(paper_design.system, 20.0)
    assert v.states[-2:] == ACTUATOR_STATES and v.inputs == paper_design.system.inputs
    w = 2 * np.pi * 20.0
    # a force step: F(t) = 1 - e^{-w t}; static gain 1 (the lagged car settles where the bare one does)
    iu = v.input_index(FORCES)
    G0 = v.C @ np.linalg.solve(-v.A, v.B[:, iu]) + v.D[:, iu]
    b = paper_design.system
    Gb = b.C @ np.linalg.solve(-b.A, b.B[:, iu]) + b.D[:, iu]
    assert np.allclose(G0, Gb, rtol=1e-9, atol=1e-12)
    assert np.allclose(np.sort(np.linalg.eigvals(v.A).real)[:2], -w)
    # the force outputs are the actuator state, the accelerometers see it: no command feed-through left
    assert not v.D[:, iu].any()


def test_modelling_the_actuator_recovers_comfort_and_margin(act: Design) -> None:
    ch = {c: exact_change_pct(act, act.controllers[c])["body_acc"] for c in ("lqr", "lqr_act", "lqg", "lqg_act")}
    ideal = exact_change_pct(act, act.controllers["lqr"])  # on the lagged truth
    assert ideal["body_acc"] == ch["lqr"]
    # ignoring a 20 Hz actuator costs the LQR about 7 pp of its -35.4 %; modelling it wins most of that back
    assert ch["lqr"] > -30.0 and ch["lqr_act"] < ch["lqr"] - 3.0
    assert ch["lqg_act"] < ch["lqg"]
    a = {c: margins(act.truth, act.controllers[c], act.dt)["disk_margin"]["alpha"] for c in ("lqr", "lqr_act")}
    assert a["lqr_act"] > 1.5 > a["lqr"]  # the full-state loop with the actuator state: the LQR's own guarantees
    # the documented figures (docs/explanation/results.md)
    assert ch["lqr"] == pytest.approx(-28.3, abs=0.1) and ch["lqr_act"] == pytest.approx(-32.7, abs=0.1)
    assert ch["lqg"] == pytest.approx(-32.2, abs=0.1) and ch["lqg_act"] == pytest.approx(-32.6, abs=0.1)
    assert a["lqr"] == pytest.approx(0.78, abs=0.01) and a["lqr_act"] == pytest.approx(1.82, abs=0.01)


def test_recovery_costs_less_with_the_actuator_modelled() -> None:
    sc = {**ACT, "simulation": {**ACT["simulation"], "controllers": ["passive", "rob", "rob_act"]}}  # type: ignore[dict-item]
    sc["controller"] = {
        "rob": {"kind": "lqg", "ltr": "auto", "disk_margin": 0.5},
        "rob_act": {"kind": "lqg", "ltr": "auto", "disk_margin": 0.5, "actuator_model": True},
    }
    m = analyze(parse_scenario(sc)).metrics["controllers"]
    cost = {c: m[c]["design"]["ltr"]["cost_pp"]["body_acc"] for c in ("rob", "rob_act")}
    assert m["rob"]["design"]["ltr"]["disk_margin"] >= 0.5 and m["rob_act"]["design"]["ltr"]["disk_margin"] >= 0.5
    assert cost["rob"] == pytest.approx(1.27, abs=0.05) and cost["rob_act"] == pytest.approx(0.02, abs=0.02)


def _gain_at_actuators(v: StateSpace, g: float) -> StateSpace:
    B = v.B.copy()
    iu = v.input_index(FORCES)
    B[:, iu] *= g  # command gain error ahead of the lag
    return StateSpace(A=v.A, B=B, C=v.C, D=v.D, states=v.states, inputs=v.inputs, outputs=v.outputs, forces=v.forces,
                      roads=v.roads)  # fmt: skip


@pytest.mark.parametrize("name", ["lqr", "lqr_act", "lqg_act"])
def test_margins_with_the_actuator_in_the_loop_agree_with_eigenvalues(act: Design, name: str) -> None:
    c = act.controllers[name]
    lo, hi = margins(act.truth, c, act.dt)["disk_margin"]["gain_range"]
    for g in (lo + 0.02 * (1 - lo), min(hi - 0.02 * (hi - 1), 5.0)):
        loop = loop_system(_gain_at_actuators(act.truth, g), c, act.dt, RMS_SIGNALS)
        assert np.abs(np.linalg.eigvals(loop.A)).max() < 1.0, g


def test_lagged_truth_simulation_is_the_exact_loop(act: Design) -> None:
    # held road: the loop is driven by the road samples alone, so dlsim can replay it
    c = act.controllers["lqg_act"]
    n = 3000
    road = iso_wheel_inputs(act.road, act.speed, act.params.wheelbase, act.dt, n, np.random.default_rng(2))
    sim = simulate(act.truth, road, act.dt, [c], None, RMS_SIGNALS)["lqg_act"]
    loop = loop_system(act.truth, c, act.dt, RMS_SIGNALS, "held")
    x0 = np.zeros(loop.A.shape[0])
    x0[:10] = static_state(act.truth, road.r[0])
    _, y, _ = ss.dlsim(ss.dlti(loop.A, loop.Bq, loop.C, loop.Dq, dt=act.dt), road.r, x0=x0)
    for j, s in enumerate(RMS_SIGNALS):
        assert np.allclose(sim.signals[s], y[:, j], rtol=1e-7, atol=1e-9 * max(1.0, np.abs(y[:, j]).max())), s


def test_nonlinear_plant_without_limits_is_the_lagged_linear_truth(act: Design) -> None:
    n = 4000
    road = iso_wheel_inputs(act.road, act.speed, act.params.wheelbase, act.dt, n, np.random.default_rng(4))
    noise = unit_noise(np.random.default_rng(5), n, sensors=act.vehicle.sensors)
    ctrls = [act.controllers[c] for c in ("passive", "lqr", "lqr_act", "lqg_act")]
    lin = simulate(act.truth, road, act.dt, ctrls, noise, RMS_SIGNALS)
    plant = nonlinear_plant(act.vehicle, act.dt, actuator_bandwidth_hz=20.0, lift_off=False, substeps=1)
    nl = simulate_plant(plant, road, act.dt, ctrls, noise, None, RMS_SIGNALS, 0)
    for c in lin:
        assert np.allclose(nl[c][0].x, lin[c].x, rtol=1e-8, atol=1e-11), c
        assert nl[c][0].states == lin[c].states


def test_actuator_model_needs_an_actuator() -> None:
    from ridelab.errors import ScenarioError

    with pytest.raises(ScenarioError, match=r"controller\.x\.actuator_model = True: needs an actuator"):
        parse_scenario({"controller": {"x": {"kind": "lqg", "actuator_model": True}}})


def test_analyze_reports_the_actuator_comparison() -> None:
    m = analyze(parse_scenario(ACT)).metrics["controllers"]
    assert m["lqr_act"]["design"]["actuator_model"] is True and m["lqr"]["design"]["actuator_model"] is False
    assert len(m["lqg_act"]["design"]["states"]) == 12 and m["lqg_act"]["design"]["states"][8:10] == list(ACTUATOR_STATES)
    assert set(m["lqg_act"]["estimation"]["predicted_std"]) >= set(ACTUATOR_STATES)


def test_a_predictive_law_models_the_plants_actuator_by_default() -> None:
    # its prediction follows the force the actuator will deliver (SPEC 10: actuator_model absent = true for mpc on a
    # plant with an actuator); exact statistics of the linear laws on the lagged linear plant (5 Hz), measured: the
    # wheelbase-preview MPC -25.88 % against -22.37 % without, the look-ahead one -31.94 % against -27.85 %
    from ridelab.control.exact import exact_change_pct

    ctrls = {"mp": {"kind": "mpc", "preview": "wheelbase"},
             "mp0": {"kind": "mpc", "preview": "wheelbase", "actuator_model": False},
             "la": {"kind": "mpc", "preview": "lookahead", "preview_distance": 5.0},
             "la0": {"kind": "mpc", "preview": "lookahead", "preview_distance": 5.0, "actuator_model": False}}  # fmt: skip
    d = design(parse_scenario({"simulation": {"duration": 6.0, "controllers": ["passive", *ctrls]},
                               "validation": {"enabled": False}, "plant": {"actuator_bandwidth_hz": 5.0},
                               "controller": ctrls}))  # fmt: skip
    for with_model, without in (("mp", "mp0"), ("la", "la0")):
        a, b = d.controllers[with_model], d.controllers[without]
        assert a.facts["actuator_model"] and not b.facts["actuator_model"]
        assert {"Ff", "Fr"} <= set(a.states) and not {"Ff", "Fr"} & set(b.states)
        assert exact_change_pct(d, a)["body_acc"] < exact_change_pct(d, b)["body_acc"] - 2.0
    plain = design(parse_scenario({"simulation": {"duration": 6.0, "controllers": ["passive", "m"]},
                                   "validation": {"enabled": False}, "controller": {"m": {"kind": "mpc"}}}))  # fmt: skip
    assert not plain.controllers["m"].facts["actuator_model"]  # (no actuator on the plant: nothing to model)
