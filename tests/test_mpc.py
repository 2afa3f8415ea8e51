"""Constrained MPC (kind ``mpc``, docs/reference/scenario.md): the condensed QP (closed forms: the Riccati step, the
dLQR law, the optimal cost), the compiled solver (KKT to rounding, against scipy's L-BFGS-B, warm = cold), the law in
the loop (equal to dLQG/dLQR where no constraint is active, never above its force limit) and the table's checks."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.optimize as so
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app
from ridelab.control.exact import exact_loop_rms
from ridelab.control.lq import discrete_lqr_gain
from ridelab.control.scenario import design
from ridelab.errors import ScenarioError
from ridelab.mpc.problem import MpcProblem, SoftRow, condense, kernel_arrays, kkt_residual, mpc_problem, prediction, solve
from ridelab.mpc.solver import kkt_compiled, solve_compiled, solver_work
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.scenario import simulate_scenario

pytestmark = pytest.mark.xdist_group("mpc")
runner = CliRunner()


def _random_plant(rng: np.random.Generator, n: int = 4, m: int = 2) -> tuple[np.ndarray, ...]:
    Ad = rng.normal(size=(n, n))
    Ad *= 1.05 / np.abs(np.linalg.eigvals(Ad)).max()  # mildly unstable (a long horizon's powers stay well scaled)
    Bd = rng.normal(size=(n, m))
    M = rng.normal(size=(n + m, n + m))
    Md = M @ M.T + 0.1 * np.eye(n + m)  # a positive definite stage weight with a cross term
    Qd, Nd, Rd = Md[:n, :n], Md[:n, n:], Md[n:, n:]
    K, P = discrete_lqr_gain(Ad, Bd, Qd, Rd, Nd)
    return Ad, Bd, Qd, Nd, Rd, K, P


def _problem(rng: np.random.Generator, horizon: int, limit: float, soft: bool = True) -> tuple[MpcProblem, np.ndarray]:
    prob, K, _, _ = _problem_plant(rng, horizon, limit, soft)
    return prob, K


def _problem_plant(
    rng: np.random.Generator, horizon: int, limit: float, soft: bool = True
) -> tuple[MpcProblem, np.ndarray, np.ndarray, np.ndarray]:
    Ad, Bd, Qd, Nd, Rd, K, P = _random_plant(rng)
    C = rng.normal(size=(2, Ad.shape[0]))
    rows = (SoftRow("y0", -0.5, 0.5, 20.0, "y0"), SoftRow("y1", -np.inf, 0.3, 5.0, "y1+"))
    prob = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, horizon, limit, C, rows if soft else (), ("y0", "y1"), tuple("abcd"))
    return prob, K, Ad, Bd


def test_horizon_one_is_the_riccati_step_in_closed_form() -> None:
    # scalar x+ = a x + b u, cost q x^2 + r u^2, terminal p (the DARE root): H = r + b^2 p, F = a b p, so the first
    # move is -a b p / (r + b^2 p) x: the dLQR gain
    a, b, q, r = 1.2, 0.5, 2.0, 0.3
    p = ((a * a - 1) * r / (b * b) + q + np.sqrt(((a * a - 1) * r / (b * b) + q) ** 2 + 4 * q * r / (b * b))) / 2
    H, F = condense(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.zeros((1, 1)), np.array([[r]]),
                    np.array([[p]]), 1)  # fmt: skip
    assert H[0, 0] == pytest.approx(r + b * b * p, rel=1e-14)
    assert F[0, 0] == pytest.approx(a * b * p, rel=1e-14)
    K, P = discrete_lqr_gain(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]), np.zeros((1, 1)))
    assert P[0, 0] == pytest.approx(p, rel=1e-12)
    assert F[0, 0] / H[0, 0] == pytest.approx(K[0, 0], rel=1e-12)


@pytest.mark.parametrize("horizon", [1, 2, 5, 12, 30])
def test_unconstrained_first_move_is_the_dlqr_law_and_the_cost_is_x_p_x(horizon: int) -> None:
    rng = np.random.default_rng(horizon)
    Ad, Bd, Qd, Nd, Rd, K, P = _random_plant(rng)
    prob = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, horizon, np.inf, np.zeros((0, 4)), (), (), tuple("abcd"))
    assert not prob.constrained
    np.testing.assert_allclose(prob.gain, K, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    # the optimal cost: x' Sx' Qb Sx x - (F x)' H^-1 (F x) = x' P x (the DARE terminal cost makes the horizon infinite)
    Sx, _ = prediction(Ad, Bd, horizon)
    n = Ad.shape[0]
    Qb = np.kron(np.eye(horizon + 1), Qd)
    Qb[horizon * n :, horizon * n :] = P
    x = rng.normal(size=n)
    U = prob.G @ x
    J = x @ Sx.T @ Qb @ Sx @ x + 2 * prob.cost(U, x)
    assert J == pytest.approx(x @ P @ x, rel=1e-9)


def test_horizon_zero_is_refused() -> None:
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        condense(np.eye(2), np.ones((2, 1)), np.eye(2), np.zeros((2, 1)), np.eye(1), np.eye(2), 0)


def _lbfgs(prob: MpcProblem, x: np.ndarray, z0: np.ndarray) -> np.ndarray:
    def f(z: np.ndarray) -> tuple[float, np.ndarray]:
        v = prob.excess(z, x)
        return prob.cost(z, x), prob.H @ z + prob.F @ x + prob.A_soft.T @ (prob.rho * v)

    bounds = list(zip(prob.lo, prob.hi, strict=True))
    res = so.minimize(f, z0, jac=True, method="L-BFGS-B", bounds=bounds, options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 5000})
    return np.asarray(res.x)


def test_solver_meets_kkt_to_rounding_and_no_other_minimiser_is_lower() -> None:
    rng = np.random.default_rng(7)
    worst, n_active = 0.0, 0
    for trial in range(40):
        prob, _ = _problem(rng, horizon=int(rng.integers(1, 15)), limit=float(rng.uniform(0.2, 2.0)))
        x = 3.0 * rng.normal(size=4)
        s = solve(prob, x)
        assert s.converged
        assert np.all(s.z >= prob.lo) and np.all(s.z <= prob.hi)  # the bounds hold exactly
        worst = max(worst, kkt_residual(prob, x, s.z))
        n_active += s.active
        ref = _lbfgs(prob, x, np.zeros_like(s.z))
        # an independent minimiser (scipy's L-BFGS-B on the same smooth objective) finds nothing lower
        assert prob.cost(s.z, x) <= prob.cost(ref, x) + 1e-9 * abs(prob.cost(ref, x)), trial
        # the kernel's residual (with the solver's multipliers) is as small
        assert _kkt_kernel(prob, x, np.zeros(2)) < 1e-12
    assert worst < 1e-12  # measured: ~1e-15
    assert n_active >= 30  # the trials exercise the constraints


def _kkt_kernel(prob: MpcProblem, x: np.ndarray, u_prev: np.ndarray) -> float:
    """The kernel's KKT residual (`kkt_compiled`, with the solver's multipliers) of a cold solve."""
    q = kernel_arrays(prob, x.size)
    nz, ns = q.lo.size, q.c_lo.size
    nw, nh = nz + ns, nz + ns + q.d_hi.size
    w, W, work = np.zeros(nw), np.zeros(nh, dtype=np.int8), solver_work(nw, ns, nh)
    _, _, ok, _ = solve_compiled(q.Hw, q.Mw, q.Gw, q.H, q.F, q.lo, q.hi, q.rate_step, q.d_plus, q.d_minus, q.d_hi, q.A_s, q.B_s,
                                 q.c_lo, q.c_hi, q.shift_index, q.shift_weight, x, u_prev, w, W, prob.n_u, q.rows_per_step,
                                 False, work)  # fmt: skip
    assert ok
    return float(kkt_compiled(q.Hw, q.Fw, work[8], work[9], q.d_plus, q.d_minus, q.d_hi, x, w, W, work[12], np.zeros(2 * nw)))


def test_kkt_residual_sees_a_non_minimiser() -> None:
    rng = np.random.default_rng(3)
    prob, _ = _problem(rng, horizon=6, limit=1.0)
    x = 3.0 * rng.normal(size=4)
    s = solve(prob, x)
    z = s.z.copy()
    z[1] = 0.5 * (z[1] + (prob.hi[1] if z[1] < prob.hi[1] else prob.lo[1]))
    assert kkt_residual(prob, x, z) > 1e-3


def test_warm_start_changes_iterations_not_results() -> None:
    rng = np.random.default_rng(12)
    prob, _, Ad, Bd = _problem_plant(rng, horizon=10, limit=0.8)
    # the closed loop's states (as in the kernel: the previous sample's plan, shifted, is a good guess)
    prev = None
    it_warm = it_cold = n_active = 0
    x = np.zeros(4)
    for _ in range(300):
        x = Ad @ x + Bd @ (prev.z[:2] if prev is not None else np.zeros(2)) + rng.normal(size=4)
        warm = solve(prob, x, prev)
        cold = solve(prob, x)
        np.testing.assert_allclose(warm.z, cold.z, rtol=1e-9, atol=1e-12)
        it_warm += warm.inner
        it_cold += cold.inner
        prev = warm
        n_active += warm.active
    assert n_active > 250  # the constraints shape nearly every sample here
    assert it_warm < 0.8 * it_cold  # measured 3944 against 7313


def test_no_active_constraint_is_the_unconstrained_solution_at_no_cost() -> None:
    rng = np.random.default_rng(5)
    prob, K = _problem(rng, horizon=8, limit=1e9, soft=False)
    x = rng.normal(size=4)
    s = solve(prob, x)
    assert (s.inner, s.outer, s.active) == (0, 0, False)
    np.testing.assert_allclose(s.z[:2], -K @ x, rtol=1e-9)


# ----------------------------------------------------------------------------------------------------------------------
# the law in the loop

_RUN = {"simulation": {"duration": 3.0, "discard": 0.5}, "validation": {"enabled": False}}


def _sc(controllers: dict[str, dict[str, object]], plant: dict[str, object] | None = None, **sim: object) -> object:
    return parse_scenario({**_RUN, "simulation": {**_RUN["simulation"], **sim, "controllers": ["passive", *controllers]},
                           "controller": controllers, **({"plant": plant} if plant else {})})  # fmt: skip


def test_mpc_without_an_active_constraint_is_dlqg_and_on_the_state_dlqr() -> None:
    # a force limit no move reaches: the QP runs every sample (the law is the constrained one) and is never active
    sc = _sc({"dlqg": {"kind": "dlqg"}, "dlqr": {"kind": "dlqr"}, "m": {"kind": "mpc", "force_limit": 1e9},
              "ms": {"kind": "mpc", "force_limit": 1e9, "feedback": "state"}})  # fmt: skip
    d = design(sc)
    m, ms = d.controllers["m"], d.controllers["ms"]
    assert m.constrained and m.feedback == "estimate" and ms.feedback == "state"
    assert m.facts["mpc"]["unconstrained_gain_rel_error"] < 1e-9
    np.testing.assert_array_equal(m.K, d.controllers["dlqg"].K)
    sim = simulate_scenario(d)
    for a, b in (("m", "dlqg"), ("ms", "dlqr")):
        ua, ub = sim.trajectories[a].u, sim.trajectories[b].u
        np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-9 * np.abs(ub).max())
        for s in d.signals:
            za, zb = sim.trajectories[a].signals[s], sim.trajectories[b].signals[s]
            np.testing.assert_allclose(za, zb, rtol=0, atol=1e-9 * np.abs(zb).max())
        ev = sim.events[a].qp
        assert ev is not None and ev["constraint_active_pct"] == 0.0 and ev["qp_solves_pct"] == 0.0
    # the exact statistics: those of the same law (the unconstrained one)
    ra, rb = exact_loop_rms(d, m), exact_loop_rms(d, d.controllers["dlqg"])
    for s in d.signals:
        assert ra[s] == pytest.approx(rb[s], rel=1e-12)


def test_mpc_never_exceeds_its_force_limit_and_solves_every_qp() -> None:
    sc = _sc({"m": {"kind": "mpc", "force_limit": 1500.0, "horizon": 15}, "dlqg": {"kind": "dlqg"}},
             plant={"model": "nonlinear", "force_limit": 2000.0, "travel_limit": 0.03})  # fmt: skip
    d = design(sc)
    sim = simulate_scenario(d)
    u = sim.trajectories["m"].u
    assert np.abs(u).max() <= 1500.0  # exactly: the bound is a hard constraint of the QP
    ev = sim.events["m"]
    assert ev.qp is not None
    assert ev.qp["qp_not_converged"] == 0
    assert ev.qp["qp_kkt_worst"] < 1e-10  # measured ~1e-14
    assert ev.qp["constraint_active_pct"] > 30.0  # the road drives it into its limits
    assert ev.saturation_pct > 20.0  # the first move at the bound counts as saturation
    assert sim.events["dlqg"].qp is None


def test_wheelbase_preview_mpc_is_the_preview_model_dlqr_law() -> None:
    sc = _sc({"prev": {"kind": "preview_lqg"}, "mp": {"kind": "mpc", "preview": "wheelbase", "force_limit": 1e9},
              "m": {"kind": "mpc"}})  # fmt: skip
    d = design(sc)
    mp, m = d.controllers["mp"], d.controllers["m"]
    assert mp.preview_states == d.controllers["prev"].preview_states and mp.preview_states
    assert mp.facts["mpc"]["unconstrained_gain_rel_error"] < 1e-9
    assert not m.constrained  # no limit anywhere: the law is -K x exactly (no QP to run)
    # the preview law's exact statistics: the rear axle gains from knowing its road
    r_mp, r_m = exact_loop_rms(d, mp), exact_loop_rms(d, m)
    assert r_mp["susp_rear"] < 0.95 * r_m["susp_rear"]
    # and the loop with the QP on (never active) is that linear law run as the kernel's fixed recursion
    plain = dataclasses.replace(mp, mpc=None)
    d2 = dataclasses.replace(d, controllers={**d.controllers, "mp": plain})
    a, b = simulate_scenario(d).trajectories["mp"].u, simulate_scenario(d2).trajectories["mp"].u
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * np.abs(b).max())


def test_a_preview_mpc_is_recovered_by_default_and_ltr_0_keeps_the_plain_design() -> None:
    # robust by default (issue 30): a wheelbase or look-ahead MPC on the estimate is recovered to a multiloop disk
    # margin of 0.5 unless its table says otherwise; ltr = 0 is the plain design (0.010 here: fragile), a given
    # disk_margin the default recovery's target; an MPC without preview keeps no recovery
    from ridelab.control.margins import disk_margin

    d = design(_sc({"wb": {"kind": "mpc", "preview": "wheelbase"}, "wb0": {"kind": "mpc", "preview": "wheelbase", "ltr": 0},
                    "la": {**_AHEAD, "disk_margin": 0.6}, "m": {"kind": "mpc"}}))  # fmt: skip
    wb, wb0, la, m = (d.controllers[n] for n in ("wb", "wb0", "la", "m"))
    assert wb.facts["ltr"]["mode"] == "auto" and wb.facts["ltr"]["by_default"] is True
    assert wb.facts["ltr"]["target_disk_margin"] == 0.5 and disk_margin(d.truth, wb, d.dt) >= 0.5
    assert wb0.facts["ltr"] == {"mode": "level", "level": 0.0, "unit": "N s^0.5"}
    assert disk_margin(d.truth, wb0, d.dt) < 0.3 and wb.facts["ltr"]["disk_margin_without"] == pytest.approx(
        disk_margin(d.truth, wb0, d.dt), rel=1e-9)  # fmt: skip
    assert la.facts["ltr"]["target_disk_margin"] == 0.6 and disk_margin(d.truth, la, d.dt) >= 0.6
    assert "ltr" not in m.facts
    # the README's figures: the look-ahead MPC 5 m ahead, 0.518 recovered by default against 0.079 plain, at the same
    # body acceleration (exact: -48.1 % both)
    from ridelab.control.exact import exact_change_pct

    ahead = {**_AHEAD, "preview_distance": 5.0}
    d = design(_sc({"la": ahead, "la0": {**ahead, "ltr": 0}}))
    la, la0 = d.controllers["la"], d.controllers["la0"]
    assert disk_margin(d.truth, la, d.dt) == pytest.approx(0.518, abs=0.005)
    assert disk_margin(d.truth, la0, d.dt) == pytest.approx(0.079, abs=0.005)
    ch, ch0 = exact_change_pct(d, la)["body_acc"], exact_change_pct(d, la0)["body_acc"]
    assert ch == pytest.approx(-48.1, abs=0.1) and abs(ch - ch0) < 0.1


def test_solver_work_has_the_stated_shapes() -> None:
    w = solver_work(6, 4, 9)
    assert [a.shape for a in w] == [(6, 6), (6,), (6,), (6,), (6,), (6, 6), (6,), (6,), (6,), (6,), (6,), (9,), (9,), (6,),
                                    (4,), (6,), (6,)]  # fmt: skip


@pytest.mark.parametrize(
    ("table", "key", "allowed"),
    [
        ({"kind": "mpc", "horizon": 0}, "horizon", "greater than or equal to 1"),
        ({"kind": "mpc", "force_limit": -5.0}, "force_limit", "greater than 0"),
        ({"kind": "mpc", "travel_limit": 0.0}, "travel_limit", "greater than 0"),
        ({"kind": "mpc", "preview": "lookahead"}, "preview_distance", "needs preview_distance"),
        ({"kind": "mpc", "preview": "lookahead", "preview_distance": 1e-4}, "preview_distance", "at least one step"),
        ({"kind": "mpc", "preview": "lookahead", "preview_distance": 2.0, "feedback": "state"}, "feedback",
         "needs the estimate"),
        ({"kind": "mpc", "horizon": 5, "horizon_s": 0.1}, "horizon_s", "not both"),
        ({"kind": "mpc", "horizon_s": 1e-5}, "horizon_s", "at least one step"),
        ({"kind": "mpc", "preview_distance": 2.0}, "preview_distance", 'belongs to preview = "lookahead"'),
        ({"kind": "mpc", "feedback": "state", "preview": "wheelbase"}, "feedback", "needs the estimate"),
        ({"kind": "mpc", "feedback": "state", "sensors": ["body_acc"]}, "sensors", "no filter"),
        ({"kind": "lqg", "horizon": 5}, "horizon", "belongs to kind mpc"),
        ({"kind": "skyhook", "c_sky": 1.0, "horizon": 5}, "horizon", "does not belong to kind 'skyhook'"),
        ({"kind": "mpc", "preview": "ahead"}, "preview", "'none', 'wheelbase' or 'lookahead'"),
    ],
)
def test_mpc_tables_are_checked(table: dict[str, object], key: str, allowed: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario({"simulation": {"controllers": ["passive", "x"]}, "controller": {"x": table}})
    assert exc.value.key == f"controller.x.{key}" and allowed in str(exc.value)


def test_run_and_analyze_report_the_constrained_law(tmp_path: Path) -> None:
    sc = tmp_path / "mpc.toml"
    sc.write_text(
        '[simulation]\nduration = 3.0\ndiscard = 0.5\ncontrollers = ["passive", "dlqg", "m"]\n[validation]\nenabled = false\n'
        '[plant]\nmodel = "nonlinear"\nforce_limit = 1500.0\ntravel_limit = 0.05\n'
        '[controller.dlqg]\nkind = "dlqg"\n[controller.m]\nkind = "mpc"\nhorizon = 10\n',
        encoding="utf-8",
    )
    res = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / "run"), "--no-figures"])
    assert res.exit_code == 0, res.output
    assert "m: MPC, horizon 10 steps" in res.output and "worst KKT residual" in res.output
    doc = json.loads((tmp_path / "run" / "metrics.json").read_text(encoding="utf-8"))
    conforms(doc, "metrics")
    m, dl = doc["controllers"]["m"], doc["controllers"]["dlqg"]
    assert m["rms_exact_law"].startswith("unconstrained") and "rms_exact_law" not in dl
    assert m["rms_exact"] == pytest.approx(dl["rms_exact"], rel=1e-9)  # the unconstrained law is dLQG's
    assert m["events"]["qp_kkt_worst"] < 1e-10 and m["events"]["constraint_active_pct"] > 0
    assert m["design"]["mpc"]["horizon_steps"] == 10 and m["design"]["mpc"]["force_limit_n"] == 1500.0
    assert m["lq_cost_run_per_s"] > 0 and doc["constrained_controllers"] == ["m"]
    res = runner.invoke(app, ["analyze", str(sc), "--out", str(tmp_path / "an"), "--no-figures"])
    assert res.exit_code == 0 and "exact statistics: of its law without constraints" in res.output
    sc.write_text('[simulation]\ncontrollers = ["passive", "m"]\n[controller.m]\nkind = "mpc"\nhorizon = 0\n', encoding="utf-8")
    bad = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "controller.m.horizon" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad" / "metrics.json").exists()


# ----------------------------------------------------------------------------------------------------------------------
# the look-ahead preview

_AHEAD = {"kind": "mpc", "preview": "lookahead", "preview_distance": 2.0}


def test_look_ahead_model_reads_the_road_ahead() -> None:
    from ridelab.models.design import LOOKAHEAD_SENSOR

    d = design(_sc({"ml": _AHEAD}))
    ml = d.controllers["ml"]
    model = d.model_of(ml)
    assert ml.lookahead_s == pytest.approx(round(2.0 / (d.speed * d.dt)) * d.dt, rel=1e-12)  # whole steps
    assert ml.kalman is not None and ml.kalman.sensors[-1] == LOOKAHEAD_SENSOR
    assert ml.kalman.noise_std[-1] == 1e-3
    sys = model.sys
    j = sys.output_index([LOOKAHEAD_SENSOR])[0]
    np.testing.assert_array_equal(sys.C[j], np.eye(len(sys.states))[sys.states.index("qf_ahead")])
    assert "qf_ahead" in ml.preview_states and "qf" not in sys.states  # no wheel road is a state: all are delayed
    assert ml.facts["preview"]["kind"] == "lookahead" and ml.facts["preview"]["lead_s"] == ml.lookahead_s


def test_look_ahead_mpc_unconstrained_is_its_linear_law_and_its_exact_statistics_hold() -> None:
    # no limit anywhere: the look-ahead MPC is -K x(k|k) on its model; the exact statistics of that loop against
    # M independent runs (the road ahead and its sensor noise drawn as the run draws them): within 4 standard errors
    M = 4
    ms: list[list[float]] = []
    for seed in range(M):
        sc = parse_scenario({"road": {"seed": 40 + seed}, "simulation": {"duration": 40.0, "discard": 5.0,
                             "controllers": ["passive", "ml"]}, "validation": {"enabled": False},
                             "controller": {"ml": _AHEAD}})  # fmt: skip
        d = design(sc)
        assert not d.controllers["ml"].constrained
        tr = simulate_scenario(d).trajectories["ml"]
        ms.append([float(np.mean(tr.signals[s][5000:] ** 2)) for s in d.signals])
    ex = exact_loop_rms(d, d.controllers["ml"])
    x = np.array(ms)
    for j, s in enumerate(d.signals):
        se = x[:, j].std(ddof=1) / np.sqrt(M)
        assert abs(x[:, j].mean() - ex[s] ** 2) < 4 * se, (s, x[:, j].mean(), ex[s] ** 2, se)


def test_look_ahead_beats_the_wheelbase_preview_on_the_front_axle() -> None:
    d = design(_sc({"mp": {"kind": "mpc", "preview": "wheelbase"}, "ml": _AHEAD}))
    mp, ml = exact_loop_rms(d, d.controllers["mp"]), exact_loop_rms(d, d.controllers["ml"])
    # measured (exact, paper scenario, 2 m ahead, 1 mm sensor noise): front suspension 0.0270 -> 0.0244 m, front
    # tyre 0.0137 -> 0.0121 m, body 1.66 -> 1.47 m/s^2
    assert ml["susp_front"] < 0.93 * mp["susp_front"] and ml["tyre_front"] < 0.93 * mp["tyre_front"]
    assert ml["body_acc"] < 0.92 * mp["body_acc"]


def test_constrained_look_ahead_mpc_never_active_is_its_linear_law() -> None:
    # the QP run every sample beside the same law without it, in one run (both on the plant path, gated alike)
    d = design(_sc({"ml": {**_AHEAD, "force_limit": 1e9}, "lin": _AHEAD}))
    assert d.controllers["ml"].constrained and not d.controllers["lin"].constrained
    sim = simulate_scenario(d)
    a, b = sim.trajectories["ml"].u, sim.trajectories["lin"].u
    # the two laws agree to the precision of their gains: the QP's unconstrained minimiser G x (the condensed problem
    # with the DARE's terminal cost) against -K x (the DARE's gain), 1.2e-9 apart relative here; the closed loop then
    # amplifies a gain difference by its sensitivity (measured <= 10 on this road): the bound is 30x the gain gap
    ml = d.controllers["ml"]
    assert ml.mpc is not None and ml.K is not None
    gap = np.abs(-ml.mpc.G[: ml.K.shape[0]] - ml.K).max() / np.abs(ml.K).max()
    assert gap < 1e-8
    np.testing.assert_allclose(a, b, rtol=0, atol=max(1e-9, 30 * gap) * np.abs(b).max())


@pytest.mark.parametrize(
    ("extra", "key", "allowed"),
    [
        ({"vehicle": {"model": "full"}}, "preview", "one wheel track"),
        ({"road": {"kind": "bump", "height": 0.05, "length": 1.0}}, "preview", "the random OU road"),
    ],
)
def test_look_ahead_needs_one_track_and_the_ou_road(extra: dict[str, object], key: str, allowed: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario({**extra, "simulation": {"controllers": ["passive", "x"]}, "controller": {"x": _AHEAD}})
    assert exc.value.key == f"controller.x.{key}" and allowed in str(exc.value)


# ----------------------------------------------------------------------------------------------------------------------
# move blocking and the force rate limit


def test_blocked_problem_is_the_full_problem_on_the_interpolated_moves() -> None:
    from ridelab.mpc.blocking import interpolation, knots

    rng = np.random.default_rng(21)
    Ad, Bd, Qd, Nd, Rd, _, P = _random_plant(rng)
    N = 30
    full = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, N, 1.0, np.zeros((0, 4)), (), (), tuple("abcd"))
    same = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, N, 1.0, np.zeros((0, 4)), (), (), tuple("abcd"), moves=N)
    np.testing.assert_array_equal(same.H, full.H)  # every move free: the unblocked problem itself
    tau = knots(N, 7)
    Tm = np.kron(interpolation(tau, N), np.eye(2))  # U = (T kron I) z
    blocked = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, N, 1.0, np.zeros((0, 4)), (), (), tuple("abcd"), moves=7)
    assert blocked.knots == tau and blocked.blocked and not full.blocked
    # the condensed cost of the blocked moves is the full one's on U = T z (closed form)
    np.testing.assert_allclose(blocked.H, Tm.T @ full.H @ Tm, rtol=1e-10, atol=1e-12 * np.abs(full.H).max())
    np.testing.assert_allclose(blocked.F, Tm.T @ full.F, rtol=1e-10, atol=1e-12 * np.abs(full.F).max())


def test_the_shift_map_unblocked_is_the_shift_by_one_move() -> None:
    from ridelab.mpc.blocking import knots, shift_map

    index, weight = shift_map(knots(6, 6))
    assert index.tolist() == [1, 2, 3, 4, 5, 5] and weight.tolist() == [0.0] * 6
    index, weight = shift_map((0, 1, 4, 9))  # the knot at 1 is step 2 of the previous plan: a third of the way to 4
    assert index.tolist() == [1, 1, 2, 3] and weight == pytest.approx([0.0, 1 / 3, 0.2, 0.0])


def test_blocked_and_rate_limited_qps_meet_kkt_to_rounding() -> None:
    rng = np.random.default_rng(11)
    worst = worst_kernel = 0.0
    n_rate_held = 0
    for trial in range(60):
        Ad, Bd, Qd, Nd, Rd, _, P = _random_plant(rng)
        C = rng.normal(size=(2, 4))
        rows = (SoftRow("y0", -0.5, 0.5, 20.0, "y0"), SoftRow("y1", -np.inf, 0.3, 5.0, "y1+"))
        N = int(rng.integers(2, 40))
        moves = int(rng.integers(1, N + 1))
        lim, rate = float(rng.uniform(0.2, 2.0)), float(rng.uniform(0.05, 0.5))
        prob = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, N, lim, C, rows, ("y0", "y1"), tuple("abcd"), moves=moves, rate_step=rate)
        x, up = 3.0 * rng.normal(size=4), rng.uniform(-lim, lim, size=2)
        s = solve(prob, x, None, up)
        assert s.converged, trial
        lo, hi = prob.bounds(up)
        assert np.all(s.z >= lo) and np.all(s.z <= hi)  # the bounds and the first move's rate hold exactly
        assert np.all(np.abs(s.z[prob.d_plus] - s.z[prob.d_minus]) - prob.d_hi <= 1e-12 * lim)  # (to rounding)
        # the certificate independent of the solver's multipliers (scipy's NNLS on the rows held): a convex QP's
        # point meeting it is its minimiser; and the kernel's residual with the solver's multipliers
        worst = max(worst, kkt_residual(prob, x, s.z, up))
        worst_kernel = max(worst_kernel, _kkt_kernel(prob, x, up))
        n_rate_held += bool((s.W[s.z.size + s.s.size :] != 0).any())
        # no feasible point nearby is lower (feasible: projected as the solver projects its start)
        for _ in range(5):
            z = np.clip(s.z + 0.01 * rng.normal(size=s.z.size), lo, hi)
            for dp, dm, d in zip(prob.d_plus, prob.d_minus, prob.d_hi, strict=True):
                z[dp] = np.clip(z[dp], max(lo[dp], z[dm] - d), min(hi[dp], z[dm] + d))
            assert prob.cost(z, x) >= prob.cost(s.z, x) - 1e-9 * abs(prob.cost(s.z, x)), trial
    assert worst < 1e-9  # measured 2e-11 (NNLS's own rounding)
    assert worst_kernel < 1e-10  # measured 1e-11
    assert n_rate_held >= 20  # the trials exercise the rate rows


def test_moves_beyond_the_horizon_are_refused() -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario({"simulation": {"controllers": ["passive", "m"]}, "controller": {"m": {"kind": "mpc", "horizon": 10,
                                                                                             "moves": 12}}})  # fmt: skip
    assert exc.value.key == "controller.m.moves" and "at most the horizon's 10 steps" in str(exc.value)


def test_a_look_ahead_filter_starts_from_the_stationary_prior() -> None:
    # its road sensor, trusted to 1 mm, against a prior that claimed to know the road: the first samples were gated out
    # and the estimate took ~6 s to settle (measured: body height error 85 mm in the first 0.5 s, 20 mm at 2-3 s, in the
    # steady start). From the stationary prior (the time-varying gain handed over to the steady one within 1 %): the
    # error within 3 of its predicted std from 1 s on, and the plant check's NEES and NIS in their bands from 2 s on
    from ridelab.simulation.checks import run_validation

    table = {"kind": "mpc", "preview": "lookahead", "preview_distance": 5.0, "ltr": 0}
    d = design(parse_scenario({
        "simulation": {"duration": 4.0, "discard": 2.0, "controllers": ["passive", "la", "la_steady"]},
        "validation": {"runs": 8, "duration": 4.0},
        "controller": {"la": table, "la_steady": {**table, "gain": "steady-state"}},
    }))  # fmt: skip
    la, steady = d.controllers["la"], d.controllers["la_steady"]
    assert la.facts["start"]["prior"] == "stationary" and 0.5 < la.facts["start"]["time_varying_s"] < 4.0
    assert "start" not in steady.facts
    sim = simulate_scenario(d)
    assert la.kalman is not None
    st = la.kalman.model.states
    i = st.index("zs")
    sd = float(np.sqrt(la.kalman.P_filt[i, i]))
    for name, bounded in (("la", True), ("la_steady", False)):
        tr = sim.trajectories[name]
        assert tr.x_est is not None
        err = tr.x_est[1000:, i] - tr.design_state(("zs",), d.vehicle.road_states)[1000:, 0]
        assert bool(np.sqrt(np.mean(err**2)) < 3.0 * sd) is bounded, name  # (measured: 0.48 and 7.6 std)
    # the plant check from 2 s: no start-up excess (measured NEES 5.46 over 2-6 s, band [5.47, 11.0]; 46.9 over 2-12 s
    # before); the steady filter's NEES sits at the band's lower edge on the plant (5.56 over 8-18 s, band [6.34, 9.85]:
    # the Pade delay's error model over-states its uncertainty) and its innovations are coloured (0.023 against
    # 0.0026) - the look-ahead model's mismatch with the exact delay, not its start (not asserted)
    check = run_validation(d, la, np.random.default_rng(4))["plant"]
    assert check.nees_mean <= check.nees_band[1] and check.nees_mean >= 0.9 * check.nees_band[0]
    assert check.nis_band[0] <= check.nis_mean <= check.nis_band[1]


def test_the_free_block_and_the_range_space_give_the_same_minimiser() -> None:
    # free_block_qp (most moves held, no soft row held, no rate row) hands over to active_set_qp where a soft row's
    # value reaches its limit: from a start with the bounds of a nearby state's minimiser held, the two paths end
    # where a cold start in the range space does (to rounding), and both ways through occur
    from ridelab.mpc.solver import MAX_INNER, active_set_qp, free_block_qp

    rng = np.random.default_rng(17)
    statuses: list[int] = []
    for _ in range(60):
        Ad, Bd, Qd, Nd, Rd, _, P = _random_plant(rng)
        room = float(rng.uniform(2.0, 40.0))  # (soft limits from often to seldom reached)
        rows = (SoftRow("y0", -room, room, 20.0, "y0"), SoftRow("y1", -np.inf, 0.6 * room, 5.0, "y1+"))
        prob = mpc_problem(Ad, Bd, Qd, Nd, Rd, P, int(rng.integers(4, 15)), float(rng.uniform(0.1, 0.6)),
                           rng.normal(size=(2, 4)), rows, ("y0", "y1"), tuple("abcd"))  # fmt: skip
        q = kernel_arrays(prob, 4)
        nz, ns = q.lo.size, q.c_lo.size
        nw = nz + ns
        x = 3.0 * rng.normal(size=4)
        near = solve(prob, x + 0.05 * rng.normal(size=4))
        W = near.W.copy()
        W[nz:] = 0  # (no soft row held: the free block's condition)
        if 2 * np.count_nonzero(W[:nz]) <= nz:
            continue
        work = solver_work(nw, ns, nw)
        C, rhs, zt, act, wu, MA, mu, dinv, lo_k, hi_k, _, _, lam, dv, sb, held, _ = work
        lo_k[:nz], hi_k[:nz], lo_k[nz:], hi_k[nz:] = q.lo, q.hi, q.c_lo, q.c_hi
        wu[:] = q.Gw @ x
        sb[:] = q.B_s @ x
        w = np.concatenate([near.z, near.s])
        _, status = free_block_qp(q.H, q.F @ x, wu, q.A_s, sb, lo_k, hi_k, w, W, 2, q.rows_per_step, MAX_INNER, C, dinv, act,
                                  held, rhs, zt, dv, lam)  # fmt: skip
        assert status in (1, 2)
        if status == 2:
            _, ok = active_set_qp(q.Mw, wu, q.Hw, lo_k, hi_k, q.d_plus, q.d_minus, q.d_hi, w, W, MAX_INNER, C, dinv, act, MA,
                                  rhs, mu, zt, dv, lam)  # fmt: skip
            assert ok
        statuses.append(status)
        ref = solve(prob, x)
        np.testing.assert_allclose(w[:nz], ref.z, rtol=1e-9, atol=1e-9 * np.abs(ref.z).max())
    assert statuses.count(1) >= 5 and statuses.count(2) >= 5, statuses  # (measured: 22 and 12 of 34)
