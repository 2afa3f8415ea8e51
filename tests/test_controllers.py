"""Named controllers (docs/reference/scenario.md): loop transfer recovery, discrete-time LQR, margins, one code path."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from ridelab.control.controllers import ControllerDesign
from ridelab.control.exact import exact_change_pct
from ridelab.control.kalman import discretise, kalman
from ridelab.control.lq import dare_residual, discrete_lqr_gain, dlqr, lqr, sampled_cost, sampled_lq_cost
from ridelab.control.margins import controller_realisation, disk_margin, margin_grid, margins, mu_two_blocks
from ridelab.control.recovery import LTR_GRID
from ridelab.control.scenario import Design, design
from ridelab.errors import DesignError
from ridelab.models.halfcar import FORCES
from ridelab.models.statespace import zoh
from ridelab.pipeline import analyze
from ridelab.scenario.files import parse_scenario


def _with_level(d: Design, q: float) -> ControllerDesign:
    base = d.controllers["lqg"]
    assert base.kalman is not None
    kf = kalman(d.model, base.kalman.sensors, base.kalman.noise_std, d.dt, "continuous", ltr=q)
    return dataclasses.replace(base, kalman=kf)


def test_recovery_raises_the_margin_monotonically_to_a_full_state_like_loop(paper_design: Design) -> None:
    d = paper_design
    levels = LTR_GRID[::10]  # 0, then 1, 3.2, 10, ... 1e7 N s^0.5
    alpha = np.array([disk_margin(d.system, _with_level(d, float(q)), d.dt) for q in levels])
    assert np.all(np.diff(alpha) >= -2e-4), alpha  # rises (flat to 2e-4 once recovered)
    assert alpha[0] == pytest.approx(0.0075, abs=3e-4)  # the paper's LQG: almost none (independent: 0.0073)
    # an independent figure: q = 1e4 gives about 1.2; the loop then stops changing
    assert disk_margin(d.system, _with_level(d, 1e4), d.dt) == pytest.approx(1.2, abs=0.01)
    assert alpha[-1] == pytest.approx(alpha[-3], abs=1e-3)
    # as robust as state feedback: at least the LQR's own margin (the sensors see no absolute height, so the
    # recovered loop is the filter's best reconstruction of the state, not the LQR loop itself)
    assert alpha[-1] > disk_margin(d.system, d.controllers["lqr"], d.dt)
    # ... and it costs little comfort
    assert exact_change_pct(d, _with_level(d, 1e4))["body_acc"] == pytest.approx(
        exact_change_pct(d, d.controllers["lqg"])["body_acc"], abs=0.5
    )


def test_auto_recovery_is_the_smallest_grid_level_that_meets_the_target(paper_design: Design) -> None:
    d = paper_design
    robust = d.controllers["lqg_robust"]
    ltr = robust.facts["ltr"]
    assert ltr["mode"] == "auto" and ltr["target_disk_margin"] == 0.5
    assert ltr["disk_margin"] >= 0.5 > ltr["previous_disk_margin"]
    i = int(np.flatnonzero(np.isclose(LTR_GRID, ltr["level"]))[0])
    assert ltr["previous_level"] == pytest.approx(LTR_GRID[i - 1])
    # recomputed independently of the search's cache
    assert disk_margin(d.system, _with_level(d, float(LTR_GRID[i - 1])), d.dt) < 0.5
    assert disk_margin(d.system, robust, d.dt) == pytest.approx(ltr["disk_margin"], rel=1e-9)
    # the target: within 0.5 pp of the paper LQG's comfort gain
    change = exact_change_pct(d, robust)["body_acc"]
    assert abs(change - exact_change_pct(d, d.controllers["lqg"])["body_acc"]) < 0.5
    # the documented figures (docs/explanation/results.md): q = 2239 N s^0.5 (the level below, 1995, reaches 0.497),
    # alpha 0.569, 0.17 pp
    assert ltr["level"] == pytest.approx(2238.7, rel=1e-4) and ltr["previous_disk_margin"] == pytest.approx(0.497, abs=0.002)
    assert ltr["disk_margin"] == pytest.approx(0.569, abs=0.002)
    assert change - exact_change_pct(d, d.controllers["lqg"])["body_acc"] == pytest.approx(0.17, abs=0.02)
    assert disk_margin(d.system, d.controllers["lqr"], d.dt) == pytest.approx(0.767, abs=0.002)


def test_unreachable_recovery_target_is_a_design_error() -> None:
    sc = parse_scenario(
        {"simulation": {"controllers": ["passive", "x"]}, "controller": {"x": {"kind": "lqg", "ltr": "auto", "disk_margin": 1.9}}}
    )
    with pytest.raises(DesignError, match=r"controller\.x\.disk_margin = 1\.9: not reached"):
        design(sc)


def _loop_ss(d: Design, ctrl: ControllerDesign) -> control.StateSpace:
    """The loop at the plant input built with python-control's interconnection (independent of ridelab.control.margins)."""
    v = d.system
    Phi, G = zoh(v.A, v.B, d.dt)
    Gu = G[:, v.input_index(FORCES)]
    Ac, Bc, Cc, Dc = controller_realisation(ctrl, d.system.states)
    if ctrl.feedback == "state":
        P = control.ss(Phi, Gu, np.eye(8), np.zeros((8, 2)), d.dt)
    else:
        kf = ctrl.kalman
        assert kf is not None
        isens = v.output_index(kf.sensors)
        Cs, Dsu = v.C[isens], v.D[np.ix_(isens, v.input_index(FORCES))]
        # the accelerometers see the force applied over the last step: a state u[k-1]
        A = np.block([[Phi, np.zeros((8, 2))], [np.zeros((2, 10))]])
        P = control.ss(A, np.vstack([Gu, np.eye(2)]), np.hstack([Cs, Dsu]), np.zeros((len(isens), 2)), d.dt)
    return -control.ss(Ac, Bc, Cc, Dc, d.dt) * P


@pytest.mark.parametrize("name", ["lqr", "lqg", "lqg_robust"])
def test_disk_margin_agrees_with_python_control(paper_design: Design, name: str) -> None:
    # python-control's disk_margins (MIMO: slycot's AB13MD mu upper bound) on the same loop. ridelab refines
    # the worst frequency beyond the grid, so python-control on the grid can only be larger; at ridelab's
    # worst frequency the two agree (AB13MD's bound is within 0.1 % of the exact two-block value)
    pytest.importorskip("slycot")
    d = paper_design
    m = margins(d.system, d.controllers[name], d.dt)
    L = _loop_ss(d, d.controllers[name])
    on_grid = control.disk_margins(L, 2 * np.pi * margin_grid(d.dt))[0]
    at_worst = control.disk_margins(L, np.array([2 * np.pi * m["disk_margin"]["f_hz"]]))[0]
    alpha = m["disk_margin"]["alpha"]
    assert on_grid >= alpha * (1 - 2e-3)
    assert at_worst == pytest.approx(alpha, rel=2e-3)


def test_two_block_mu_is_the_d_scaled_bound() -> None:
    # closed form against a brute-force minimisation over D = diag(d, 1)
    rng = np.random.default_rng(5)
    M = rng.standard_normal((20, 2, 2)) + 1j * rng.standard_normal((20, 2, 2))
    mu = mu_two_blocks(M)
    ds = np.geomspace(1e-4, 1e4, 40001)
    for k in range(M.shape[0]):
        Ms = np.stack([[M[k, 0, 0] * np.ones_like(ds), M[k, 0, 1] * ds], [M[k, 1, 0] / ds, M[k, 1, 1] * np.ones_like(ds)]])
        sig = np.linalg.svd(np.moveaxis(Ms, 2, 0), compute_uv=False)[:, 0]
        assert mu[k] == pytest.approx(sig.min(), rel=1e-6)
        assert mu[k] <= np.linalg.svd(M[k], compute_uv=False)[0] + 1e-12  # never above sigma_max


def test_discrete_riccati_gain_equals_python_control(paper_design: Design) -> None:
    d = paper_design
    Ad, Bd, Qd, Nd, Rd = sampled_cost(d.model.forces, d.scenario.lqr.weights(), d.scenario.lqr.force, d.dt)
    # without cross term
    K0, P0 = discrete_lqr_gain(Ad, Bd, Qd, Rd, np.zeros_like(Nd))
    Kc, _, _ = control.dlqr(Ad, Bd, Qd, Rd)
    # (python-control leaves a DARE residual of ~6e-10 here, ridelab ~1e-15: the gains agree to ~1e-7)
    assert np.allclose(K0, Kc, rtol=1e-6, atol=1e-7 * np.abs(Kc).max())
    assert dare_residual(Ad, Bd, Qd, Rd, np.zeros_like(Nd), P0) < 1e-9
    # and with it (python-control's dlqr takes N too)
    K1, P1 = discrete_lqr_gain(Ad, Bd, Qd, Rd, Nd)
    Kn, _, _ = control.dlqr(Ad, Bd, Qd, Rd, Nd)
    assert np.allclose(K1, Kn, rtol=1e-6, atol=1e-7 * np.abs(Kn).max())
    assert dare_residual(Ad, Bd, Qd, Rd, Nd, P1) < 1e-9


def test_sampled_cost_of_a_scalar_integrator_closed_form() -> None:
    # dx/dt = u, z = x (weight q), force weight r, ZOH over h: int_0^h q (x + u s)^2 + r u^2 ds
    from ridelab.models.statespace import StateSpace

    q, r, h = 3.0, 0.5, 0.1
    sys = StateSpace(A=[[0.0]], B=[[1.0]], C=[[1.0]], D=[[0.0]], states=("x",), inputs=("u",), outputs=("z",))
    _, _, Qd, Nd, Rd = sampled_cost(sys, {"z": q}, r, h)
    assert Qd[0, 0] == pytest.approx(q * h, rel=1e-12)
    assert Nd[0, 0] == pytest.approx(q * h**2 / 2, rel=1e-12)
    assert Rd[0, 0] == pytest.approx(q * h**3 / 3 + r * h, rel=1e-12)


def _sampled_costs(d: Design, dt: float) -> tuple[float, float, np.ndarray, np.ndarray]:
    sys = d.model.forces
    w, r = d.scenario.lqr.weights(), d.scenario.lqr.force
    Ad, Bd, Qd, Nd, Rd = sampled_cost(sys, w, r, dt)
    W = discretise(d.model, dt).Qd  # the road's process noise per step
    Kd = dlqr(sys, w, r, dt).K
    Kc = lqr(sys, w, r).K
    return sampled_lq_cost(Ad, Bd, Qd, Nd, Rd, W, Kd), sampled_lq_cost(Ad, Bd, Qd, Nd, Rd, W, Kc), Kd, Kc


def test_dlqr_minimises_the_sampled_cost(paper_design: Design) -> None:
    d = paper_design
    Ad, Bd, Qd, Nd, Rd = sampled_cost(d.model.forces, d.scenario.lqr.weights(), d.scenario.lqr.force, d.dt)
    W = discretise(d.model, d.dt).Qd
    K = dlqr(d.model.forces, d.scenario.lqr.weights(), d.scenario.lqr.force, d.dt).K
    J = sampled_lq_cost(Ad, Bd, Qd, Nd, Rd, W, K)
    rng = np.random.default_rng(0)
    for _ in range(10):
        dK = rng.standard_normal(K.shape) * 1e-3 * np.abs(K)
        assert sampled_lq_cost(Ad, Bd, Qd, Nd, Rd, W, K + dK) > J
        assert sampled_lq_cost(Ad, Bd, Qd, Nd, Rd, W, K - dK) > J


def test_dlqr_nearly_equals_lqr_at_1ms_and_beats_it_at_10ms(paper_design: Design) -> None:
    d = paper_design
    Jd, Jc, Kd, Kc = _sampled_costs(d, 1e-3)
    # the continuous gain costs 0.05 % more on the sampled cost at 1 ms, 4 % at 10 ms (it grows like dt^2)
    assert 0 < Jc / Jd - 1 < 1e-3 and np.linalg.norm(Kd - Kc) / np.linalg.norm(Kc) < 0.05
    Jd10, Jc10, _, _ = _sampled_costs(d, 1e-2)
    assert Jc10 / Jd10 - 1 > 0.02 and Jc10 / Jd10 - 1 > 20 * (Jc / Jd - 1)


def test_two_differently_tuned_lqg_instances_report_what_each_gives_alone() -> None:
    base = {"validation": {"enabled": False}, "simulation": {"duration": 6.0, "discard": 1.0}}
    soft = {"kind": "lqg", "force": 2e-3}
    hard = {"kind": "dlqg", "body_acc": 2e4, "sensors": ["body_acc", "pitch_acc", "susp_front", "susp_rear"]}
    both = parse_scenario({**base, "simulation": {**base["simulation"], "controllers": ["passive", "soft", "hard"]},
                           "controller": {"soft": soft, "hard": hard}})  # fmt: skip
    m = analyze(both).metrics["controllers"]
    for name, table in (("soft", soft), ("hard", hard)):
        alone = parse_scenario({**base, "simulation": {**base["simulation"], "controllers": ["passive", name]},
                                "controller": {name: table}})  # fmt: skip
        a = analyze(alone).metrics["controllers"][name]
        assert a["rms_exact"] == m[name]["rms_exact"] and a["change_pct_exact"] == m[name]["change_pct_exact"]
        assert a["design"]["K"] == m[name]["design"]["K"]
    assert m["soft"]["rms_exact"] != m["hard"]["rms_exact"]
    assert m["hard"]["design"]["sensors"] == hard["sensors"] and m["hard"]["design"]["gain_design"].startswith("discrete")
    # the named lqg with the scenario's own keys is the built-in lqg, number for number
    same = parse_scenario({**base, "simulation": {**base["simulation"], "controllers": ["passive", "lqg", "twin"]},
                           "controller": {"twin": {"kind": "lqg"}}})  # fmt: skip
    s = analyze(same).metrics["controllers"]
    assert s["twin"]["rms_exact"] == s["lqg"]["rms_exact"]


def test_spec_10_independent_figures_on_the_held_road_truth() -> None:
    # docs/reference/scenario.md (an independent derivation, r = 7.8e-4, the road held over a step as the truth then did):
    # q = 1e4 raises the disk margin from 0.0073 to about 1.2 (LQR alone 0.757), keeps the loop stable
    # over the sweep, and moves the LQG body-acceleration change from -35.27 % to -35.24 %
    from ridelab.studies.robustness import sweep, worst_case

    d = design(parse_scenario({"lqr": {"force": 7.8e-4}, "plant": {"road_input": "held"},
                               "simulation": {"controllers": ["passive", "lqr", "lqg"]}}))  # fmt: skip
    ltr = dataclasses.replace(_with_level(d, 1e4), name="ltr")
    assert exact_change_pct(d, d.controllers["lqg"])["body_acc"] == pytest.approx(-35.27, abs=0.005)
    assert exact_change_pct(d, ltr)["body_acc"] == pytest.approx(-35.24, abs=0.005)
    m = {c.name: margins(d.system, c, d.dt)["disk_margin"] for c in (d.controllers["lqr"], d.controllers["lqg"], ltr)}
    assert m["lqr"]["alpha_unstructured"] == pytest.approx(0.757, abs=1e-3)
    assert m["lqg"]["alpha_unstructured"] == pytest.approx(0.0073, abs=1e-4)
    assert m["ltr"]["alpha"] == pytest.approx(1.2, abs=0.005)
    w = worst_case(sweep(d, n_points=5, controllers=[d.controllers["lqg"], ltr]), d.vehicle.comfort["vertical"])
    assert w["ltr"]["stable_everywhere"] and w["lqg"]["unstable_at"] == ["spring x0.80", "spring x0.90"]


def test_sampled_cost_rate_closed_forms(paper_design: Design) -> None:
    import scipy.linalg as sla

    from ridelab.control.analysis import sampled_lq_cost_rate
    from ridelab.control.controllers import PASSIVE

    d = paper_design
    w, r = d.scenario.lqr.weights(), d.scenario.lqr.force
    sys = d.model.forces
    Cz = sys.C[sys.output_index(list(w))]
    Q = Cz.T @ np.diag(list(w.values())) @ Cz
    # passive: the continuous car's cost, whatever the sampling: tr(Q X), A X + X A' + Qc = 0
    Xc = sla.solve_continuous_lyapunov(sys.A, -d.model.process_noise)
    for dt in (1e-3, 1e-2):
        assert sampled_lq_cost_rate(d.model, PASSIVE, w, r, dt) == pytest.approx(np.trace(Q @ Xc), rel=1e-9)
    # LQR: tends to the continuous optimum tr(P Qc) as the step shrinks
    opt = np.trace(d.lqr.P @ d.model.process_noise)
    gaps = [sampled_lq_cost_rate(d.model, d.controllers["lqr"], w, r, dt) / opt - 1 for dt in (1e-3, 1e-4)]
    assert 0 < gaps[1] < gaps[0] / 5 and gaps[0] < 2e-3


def test_discrete_design_shown_beside_the_continuous_one_wins_at_10ms() -> None:
    sc = {"simulation": {"dt": 0.01, "controllers": ["passive", "lqr", "dlqr_", "lqg", "dlqg_"]},
          "controller": {"dlqr_": {"kind": "dlqr"}, "dlqg_": {"kind": "dlqg"}}}  # fmt: skip
    m = analyze(parse_scenario(sc)).metrics["controllers"]
    cost = {c: m[c]["design"]["sampled_lq_cost_per_s"] for c in m}
    assert cost["dlqr_"] < cost["lqr"] * (1 - 0.02) and cost["dlqg_"] < cost["lqg"] * (1 - 0.02)
    assert m["dlqr_"]["design"]["gain_design"].startswith("discrete") and m["lqr"]["design"]["gain_design"] == "continuous"


def test_a_named_controller_simulates_alike_alone_and_in_company() -> None:
    from ridelab.pipeline import run

    base = {"validation": {"runs": 2, "duration": 1.0}}
    tables = {
        "soft": {"kind": "lqg", "force": 2e-3},
        "hard": {"kind": "dlqg", "sensors": ["body_acc", "susp_front", "susp_rear"]},
    }
    sim = {"duration": 4.0, "discard": 1.0}
    both = run(parse_scenario({**base, "simulation": {**sim, "controllers": ["passive", "soft", "hard"]}, "controller": tables}))
    alone = run(parse_scenario({**base, "simulation": {**sim, "controllers": ["passive", "hard"]}, "controller": tables}))
    a, b = alone.metrics["controllers"]["hard"], both.metrics["controllers"]["hard"]
    assert a["rms"] == b["rms"] and a["change_pct"] == b["change_pct"]
    assert a["estimation"]["consistency"] == b["estimation"]["consistency"]


_DAMPING = {
    "simulation": {"controllers": ["passive", "sky", "ground", "mix", "sky0", "mix1"], "duration": 6.0, "discard": 1.0},
    "validation": {"enabled": False},
    "controller": {
        "sky": {"kind": "skyhook", "c_sky": 8000.0},
        "ground": {"kind": "groundhook", "c_ground": 8000.0},
        "mix": {"kind": "hybrid", "c_sky": 8000.0, "c_ground": 8000.0, "blend": 0.5},
        "sky0": {"kind": "skyhook", "c_sky": 0.0},
        "mix1": {"kind": "hybrid", "c_sky": 8000.0, "c_ground": 3000.0, "blend": 1.0},
    },
}


def test_damping_laws_are_the_velocity_feedbacks_they_name(paper_design: Design) -> None:
    # closed form: skyhook u_f = -c (dzs - lf dphi), u_r = -c (dzs + lr dphi); groundhook u = +c dzu; hybrid the blend
    from ridelab.control.damping import damping_gain

    car, p = paper_design.vehicle, paper_design.params
    st = car.system.states
    K = damping_gain(car, 8000.0, 0.0, 1.0)
    assert K[0, st.index("dzs")] == 8000.0 and K[0, st.index("dphi")] == pytest.approx(-8000.0 * p.cg_to_front)
    assert K[1, st.index("dphi")] == pytest.approx(8000.0 * p.cg_to_rear) and np.count_nonzero(K) == 4
    G = damping_gain(car, 0.0, 5000.0, 0.0)
    assert G[0, st.index("dzuf")] == -5000.0 and G[1, st.index("dzur")] == -5000.0 and np.count_nonzero(G) == 2
    H = damping_gain(car, 8000.0, 5000.0, 0.25)
    assert np.allclose(H, 0.25 * damping_gain(car, 8000.0, 0.0, 1.0) + 0.75 * damping_gain(car, 0.0, 5000.0, 0.0))
    with pytest.raises(ValueError, match="blend"):
        damping_gain(car, 1.0, 1.0, 1.5)


def test_skyhook_with_zero_gain_is_passive_and_the_laws_act_as_they_should() -> None:
    d = design(parse_scenario(_DAMPING))
    m = analyze(d.scenario).metrics["controllers"]
    passive = m["passive"]["rms_exact"]
    assert m["sky0"]["rms_exact"] == pytest.approx(passive, rel=1e-12)
    assert m["mix1"]["rms_exact"] == pytest.approx(m["sky"]["rms_exact"], rel=1e-12)  # blend 1 is skyhook
    # skyhook damps the body (bounce and pitch), groundhook the wheels (at the price of comfort)
    assert m["sky"]["change_pct_exact"]["body_acc"] < -3.0 and m["sky"]["change_pct_exact"]["pitch_acc"] < -5.0
    assert m["ground"]["change_pct_exact"]["tyre_front"] < 0.0 < m["ground"]["change_pct_exact"]["body_acc"]
    for c in ("sky", "ground", "mix"):
        assert m[c]["design"]["margins"]["disk_margin"]["alpha"] > 1.0  # a damper: large margins


def test_skyhook_with_zero_gain_simulates_as_passive() -> None:
    from ridelab.pipeline import run

    r = run(parse_scenario(_DAMPING))
    for s in ("body_acc", "susp_front", "tyre_rear"):
        assert np.array_equal(r.trajectories["sky0"].signals[s], r.trajectories["passive"].signals[s])


def test_a_law_on_the_vehicle_states_alone_is_the_same_law(paper_design: Design) -> None:
    # a hand-built ControllerDesign whose gain names only vehicle states (no design model, no road state: the
    # extension how-to's worked example) is the scenario's skyhook law: the same exact statistics and margin, and
    # the same simulated records on the same road and noise
    import numpy as np

    from ridelab.control.damping import damping_gain
    from ridelab.simulation.draws import unit_noise, wheel_road
    from ridelab.simulation.loop import simulate

    d = design(parse_scenario(_DAMPING))
    sky = d.controllers["sky"]
    K = damping_gain(d.vehicle, 8000.0, 0.0, 1.0)
    mine = ControllerDesign(name="mine", kind="mine", feedback="state", K=K, states=d.vehicle.system.states)
    assert mine.road_states == () and sky.road_states  # (the kind's own law is on the road-augmented states)
    assert exact_change_pct(d, mine) == pytest.approx(exact_change_pct(d, sky), rel=1e-12, abs=1e-12)
    assert disk_margin(d.truth, mine, d.dt) == pytest.approx(disk_margin(d.truth, sky, d.dt), rel=1e-9)
    road = wheel_road(d, np.random.default_rng(3), 2000)
    noise = unit_noise(np.random.default_rng(4), 2000, sensors=d.vehicle.sensors)
    out = simulate(d.truth, road, d.dt, [sky, mine], noise, ["body_acc", "tyre_rear"])
    for s in ("body_acc", "tyre_rear"):
        assert np.allclose(out["mine"].signals[s], out["sky"].signals[s], rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    ("table", "key", "allowed"),
    [
        ({"kind": "skyhook"}, "c_sky", "kind 'skyhook' needs c_sky"),
        ({"kind": "hybrid", "c_sky": 1.0, "c_ground": 1.0}, "blend", "kind 'hybrid' needs c_sky, c_ground, blend"),
        ({"kind": "skyhook", "c_sky": 1.0, "c_ground": 2.0}, "c_ground", "does not belong to kind 'skyhook'"),
        ({"kind": "groundhook", "c_ground": 1.0, "body_acc": 2.0}, "body_acc", "does not belong to kind 'groundhook'"),
        ({"kind": "lqg", "c_sky": 1.0}, "c_sky", "belongs to kinds skyhook, groundhook and hybrid"),
    ],
)
def test_damping_tables_are_checked(table: dict[str, object], key: str, allowed: str) -> None:
    from ridelab.errors import ScenarioError

    with pytest.raises(ScenarioError) as exc:
        parse_scenario({"simulation": {"controllers": ["passive", "x"]}, "controller": {"x": table}})
    assert exc.value.key == f"controller.x.{key}" and allowed in str(exc.value)


_SEMI = {
    "simulation": {"controllers": ["passive", "semi", "wide"], "duration": 6.0, "discard": 1.0},
    "validation": {"enabled": False},
    "controller": {
        "semi": {"kind": "hybrid", "c_sky": 8000.0, "c_ground": 4000.0, "blend": 0.7, "semi_active": True,
                 "damper_range": [500.0, 6000.0]},
        "wide": {"kind": "skyhook", "c_sky": 8000.0, "semi_active": True, "damper_range": [0.0, 1e12]},
    },
}  # fmt: skip


def test_semi_active_dampers_never_inject_power() -> None:
    # Karnopp's clip, every step: F v_rel <= 0 and c_min |v| <= |F| <= c_max |v| (F the force held from t_k, v the
    # station's relative velocity at t_k); with an unbounded range the force is the active command where that
    # dissipates and zero where it would not
    from ridelab.control.damping import damping_gain, relative_velocities
    from ridelab.pipeline import run

    r = run(parse_scenario(_SEMI))
    car = r.design.vehicle
    V = relative_velocities(car)
    for name, (c_lo, c_hi) in (("semi", (500.0, 6000.0)), ("wide", (0.0, 1e12))):
        tr = r.trajectories[name]
        v = tr.x[:, : len(car.system.states)] @ V.T
        F = tr.u
        assert np.all(F * v <= 1e-12 * np.abs(F).max() * np.abs(v).max())
        assert np.all(np.abs(F) <= c_hi * np.abs(v) * (1 + 1e-12) + 1e-9)
        assert np.all(np.abs(F) >= c_lo * np.abs(v) * (1 - 1e-12) - 1e-9)
    tr = r.trajectories["wide"]
    x = tr.x[:, : len(car.system.states)]
    command = -x @ damping_gain(car, 8000.0, 0.0, 1.0).T
    v = x @ V.T
    dissipating = command * v <= 0
    assert np.allclose(tr.u[dissipating], command[dissipating], rtol=1e-9, atol=1e-9)
    assert np.all(tr.u[~dissipating] == 0.0) and (~dissipating).mean() > 0.2  # the clip did act
    m = r.metrics
    assert m["controllers"]["semi"]["rms_exact"] is None and m["controllers"]["semi"]["design"]["margins"] is None
    assert "semi" not in m["frequency_response"] and m["nonlinear_controllers"] == ["semi", "wide"]


@pytest.mark.parametrize(
    ("table", "key", "allowed"),
    [
        ({"kind": "skyhook", "c_sky": 1.0, "semi_active": True}, "damper_range", "needs damper_range"),
        ({"kind": "skyhook", "c_sky": 1.0, "damper_range": [0.0, 1.0]}, "damper_range", "belongs to semi_active = true"),
        ({"kind": "skyhook", "c_sky": 1.0, "semi_active": True, "damper_range": [2.0, 1.0]}, "damper_range", "c_min <= c_max"),
        ({"kind": "lqr", "semi_active": True}, "semi_active", "belongs to kinds skyhook, groundhook and hybrid"),
    ],
)
def test_semi_active_tables_are_checked(table: dict[str, object], key: str, allowed: str) -> None:
    from ridelab.errors import ScenarioError

    with pytest.raises(ScenarioError) as exc:
        parse_scenario({"simulation": {"controllers": ["passive", "x"]}, "controller": {"x": table}})
    assert exc.value.key == f"controller.x.{key}" and allowed in str(exc.value)
