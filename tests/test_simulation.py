"""Closed-loop simulation (docs/explanation/method.md#truth-plant): invariants against independent computations."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.control.controllers import PASSIVE
from ridelab.control.scenario import Design
from ridelab.models.halfcar import FORCES, RMS_SIGNALS, ROADS
from ridelab.pipeline import run
from ridelab.roads.inputs import iso_wheel_inputs, wheel_inputs
from ridelab.roads.profiles import sample_ou_profile
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.arrays import static_state, step_increments
from ridelab.simulation.draws import unit_noise as pipeline_noise
from ridelab.simulation.draws import wheel_road
from ridelab.simulation.loop import simulate
from ridelab.simulation.metrics import first_index, rms

SIGNALS = list(RMS_SIGNALS)


def _road(d: Design, n: int, seed: int = 0):  # type: ignore[no-untyped-def]
    return iso_wheel_inputs(d.road, d.speed, d.params.wheelbase, 1e-3, n, np.random.default_rng(seed))


def test_passive_equals_open_loop_dlsim(paper_design: Design) -> None:
    d = paper_design
    road = _road(d, 8000)
    tr = simulate(d.system, road, 1e-3, [PASSIVE], None, SIGNALS)["passive"]
    v = d.system
    ir = v.input_index(ROADS)
    sysd = ss.cont2discrete((v.A, v.B[:, ir], v.C, v.D[:, ir]), 1e-3, method="zoh")
    x0 = static_state(v, road.r[0])
    _, y, x = ss.dlsim(ss.dlti(*sysd[:4], dt=1e-3), road.r, x0=x0)
    assert np.allclose(tr.x, x, rtol=1e-9, atol=1e-12)
    iy = v.output_index(["body_acc"])[0]
    assert np.allclose(tr.signals["body_acc"], y[:, iy], rtol=1e-9, atol=1e-9)
    assert np.all(tr.u == 0)


def test_lqr_equals_discrete_closed_loop(paper_design: Design) -> None:
    d = paper_design
    road = _road(d, 8000, seed=1)
    tr = simulate(d.system, road, 1e-3, [d.controllers["lqr"]], None, SIGNALS)["lqr"]
    v = d.system
    Phi, G = ss.cont2discrete((v.A, v.B, v.C, v.D), 1e-3, method="zoh")[:2]
    Gu, Gr = G[:, v.input_index(FORCES)], G[:, v.input_index(ROADS)]
    Kx, Kr = d.lqr.K[:, :8], d.lqr.K[:, 8:]
    # u = -Kx x - Kr r  =>  x+ = (Phi - Gu Kx) x + (Gr - Gu Kr) r
    x = static_state(v, road.r[0])
    for k in range(road.t.size):
        assert np.allclose(tr.x[k], x, rtol=1e-8, atol=1e-11)
        assert np.allclose(tr.u[k], -Kx @ x - Kr @ road.r[k], rtol=1e-8, atol=1e-6)
        x = (Phi - Gu @ Kx) @ x + (Gr - Gu @ Kr) @ road.r[k]
    assert np.allclose(tr.signals["force_front"], tr.u[:, 0])


def test_continuous_road_lqr_is_the_sampled_loop_driven_by_the_path_integrals(paper_design: Design) -> None:
    # continuous road: the state advances by the road's exact increment, the LQR sees the road samples
    d = paper_design
    road = wheel_road(d, np.random.default_rng(3), 3000)
    assert road.drive is not None
    tr = simulate(d.system, road, 1e-3, [d.controllers["lqr"]], None, SIGNALS)["lqr"]
    v = d.system
    Phi, G = ss.cont2discrete((v.A, v.B, v.C, v.D), 1e-3, method="zoh")[:2]
    Gu = G[:, v.input_index(FORCES)]
    K = d.controllers["lqr"].K
    assert K is not None
    e = step_increments(v, road, 1e-3)
    x = static_state(v, road.r[0])
    for k in range(road.t.size):
        assert np.allclose(tr.x[k], x, rtol=1e-8, atol=1e-11)
        u = -K @ np.concatenate([x, road.r[k]])
        x = Phi @ x + Gu @ u + e[k]


def test_step_increments_sum_substeps_exactly(paper_design: Design) -> None:
    # a drive on a 4x finer grid, summed over each control step, is the exact increment of the control step:
    # both give the same state sequence when stepped with their own transition matrices
    from ridelab.roads.continuous import continuous_wheel_inputs

    d = paper_design
    v = d.system
    ir = v.input_index(ROADS)
    w = continuous_wheel_inputs(d.road, d.speed, d.params.wheelbase, 1e-3, 500, v.A, v.B[:, ir], np.random.default_rng(0), 4)
    assert w.drive is not None and w.drive.increments.shape == (2000, 8)
    e = step_increments(v, w, 1e-3)
    Ph = ss.cont2discrete((v.A, v.B, v.C, v.D), 2.5e-4, method="zoh")[0]
    x_fine = np.zeros(8)
    x = np.zeros(8)
    Phi = np.linalg.matrix_power(Ph, 4)
    for k in range(500):
        for i in range(4):
            x_fine = Ph @ x_fine + w.drive.increments[4 * k + i]
        x = Phi @ x + e[k]
        assert np.allclose(x, x_fine, rtol=1e-9, atol=1e-15)
    assert np.array_equal(w.front, w.drive.front[::4][:500])


def test_start_at_rest_on_the_road(paper_design: Design) -> None:
    d = paper_design
    tr = simulate(d.system, _road(d, 10), 1e-3, [PASSIVE], None, SIGNALS)["passive"]
    for s in ("tyre_front", "tyre_rear", "susp_front", "susp_rear", "body_acc"):
        assert tr.signals[s][0] == pytest.approx(0.0, abs=1e-12)


def test_halving_dt_changes_little(paper_design: Design) -> None:
    d = paper_design
    u = d.speed
    profile = sample_ou_profile(d.road, np.arange(-5.0, 130.0, 0.001), np.random.default_rng(4))
    out = {}
    for dt in (1e-3, 5e-4):
        n = round(14.0 / dt)
        road = wheel_inputs(profile, u, d.params.wheelbase, dt, n)
        trs = simulate(d.system, road, dt, [PASSIVE, d.controllers["lqr"]], None, SIGNALS)
        k0 = first_index(dt, 2.0)
        out[dt] = {(c, s): rms(tr.signals[s], k0) for c, tr in trs.items() for s in SIGNALS if tr.signals[s].any()}
    for key, v in out[1e-3].items():
        assert out[5e-4][key] == pytest.approx(v, rel=0.01), key


def _short(seed: int = 1, **sim: object) -> dict[str, object]:
    simulation = {"duration": 8.0, "discard": 2.0, "controllers": ["passive", "lqr", "lqg"], **sim}
    return {"road": {"seed": seed}, "simulation": simulation, "validation": {"enabled": False}}


def test_same_road_and_noise_for_every_controller_and_seeded() -> None:
    a = run(parse_scenario(_short()))
    b = run(parse_scenario(_short()))
    c = run(parse_scenario(_short(seed=2)))
    trs = a.trajectories
    assert all(np.array_equal(trs["passive"].r, t.r) for t in trs.values())
    assert a.metrics == b.metrics
    assert a.metrics["controllers"]["lqg"]["rms"] != c.metrics["controllers"]["lqg"]["rms"]
    assert a.metrics["seed"] == 1 and c.metrics["scenario"]["road"]["seed"] == 2


def test_changing_sensors_keeps_the_road() -> None:
    a = run(parse_scenario(_short()))
    b = run(parse_scenario({**_short(), "kalman": {"sensors": ["body_acc", "susp_front", "susp_rear"]}}))
    assert np.array_equal(a.road.front, b.road.front)
    assert a.metrics["controllers"]["passive"] == b.metrics["controllers"]["passive"]


def test_passive_is_always_the_reference() -> None:
    r = run(parse_scenario(_short(controllers=["lqg"])))
    assert list(r.metrics["controllers"]) == ["lqg"]
    ch = r.metrics["controllers"]["lqg"]["change_pct"]
    ref = run(parse_scenario(_short(controllers=["passive", "lqg"]))).metrics["controllers"]
    assert ch == ref["lqg"]["change_pct"]
    for s, v in ch.items():
        assert v == pytest.approx(100 * (ref["lqg"]["rms"][s] / ref["passive"]["rms"][s] - 1), rel=1e-12)


def test_time_varying_filter_runs_and_matches_steady_once_settled() -> None:
    tv = run(parse_scenario({**_short(), "kalman": {"gain": "time-varying"}}))
    st = run(parse_scenario(_short()))
    a, b = tv.trajectories["lqg"], st.trajectories["lqg"]
    assert a.x_est is not None and b.x_est is not None
    # different at the start (larger prior gain), close once the filter has settled
    assert not np.allclose(a.x_est[:100], b.x_est[:100])
    ra, rb = tv.metrics["controllers"]["lqg"]["rms"]["body_acc"], st.metrics["controllers"]["lqg"]["rms"]["body_acc"]
    assert ra == pytest.approx(rb, rel=0.05)


def test_batched_kernel_equals_the_general_kernel(paper_design: Design) -> None:
    # the kernel's batched mode (batch innermost, a chunk per thread) against single realisations, one by one
    from ridelab.control.kalman import gain_schedule
    from ridelab.simulation.arrays import linear_kernel_plant
    from ridelab.simulation.loop import linear_batch, run_controller

    d = paper_design
    ctrl = d.controllers["lqg"]
    kf = ctrl.kalman
    assert kf is not None and ctrl.K is not None
    n, R = 1500, 3
    roads = [wheel_road(d, np.random.default_rng(40 + i), n) for i in range(R)]
    noise = [pipeline_noise(np.random.default_rng(50 + i), n, sensors=d.vehicle.sensors) for i in range(R)]
    v = d.truth
    iu, ir = v.input_index(FORCES), v.input_index(ROADS)
    isens = v.output_index(kf.sensors)
    Phi, G = ss.cont2discrete((v.A, v.B, v.C, v.D), 1e-3, method="zoh")[:2]
    inc = np.stack([step_increments(v, w, 1e-3) for w in roads])
    d_add = np.stack([w.r @ v.D[np.ix_(isens, ir)].T for w in roads]) + np.stack(
        [np.column_stack([nz[s] * sd for s, sd in zip(kf.sensors, kf.noise_std, strict=True)]) for nz in noise]
    )
    p0 = np.stack([static_state(v, w.r[0]) for w in roads], axis=1)  # batch axis last
    inc, d_add = inc.transpose(1, 2, 0), d_add.transpose(1, 2, 0)
    S, XF, NU = linear_batch(Phi, G[:, iu], p0, inc, ctrl.K, v.C[isens], v.D[np.ix_(isens, iu)], d_add, kf, np.zeros((10, R)))
    for i in range(R):
        ref = run_controller(linear_kernel_plant(v, roads[i], 1e-3), ctrl, noise[i], None, 0)
        for mine, theirs in ((S[..., i], ref[0]), (-XF[..., i] @ ctrl.K.T, ref[1]), (XF[..., i], ref[2])):
            assert np.allclose(mine, theirs, rtol=1e-9, atol=1e-12 * np.abs(theirs).max())
        assert np.all(np.isfinite(NU[..., i]))
    # a gain schedule from the steady prior is the steady filter; from a wider prior it differs
    args = (Phi, G[:, iu], p0, inc, ctrl.K, v.C[isens], v.D[np.ix_(isens, iu)], d_add, kf, np.zeros((10, R)))
    for scale, same in ((1.0, True), (10.0, False)):
        XF2 = linear_batch(*args, schedule=gain_schedule(kf, scale * kf.P_pred, n, rtol=None))[1]
        assert np.allclose(XF2, XF, rtol=1e-6, atol=1e-9 * np.abs(XF).max()) == same  # (DARE residual ~1e-10)
    # into the caller's arrays (reused between batches): the same numbers; arrays of other shapes are refused
    out = (np.full_like(S, np.nan), np.full_like(XF, np.nan), np.full_like(NU, np.nan))
    got = linear_batch(*args, out=out)
    assert all(g is o for g, o in zip(got, out, strict=True))
    assert np.array_equal(out[0], S) and np.array_equal(out[1], XF) and np.array_equal(out[2], NU)
    with pytest.raises(ValueError, match="out must be"):
        linear_batch(*args, out=(S[:-1].copy(), XF, NU))


def test_batched_faulty_nonlinear_realisations_equal_single_runs(paper_design: Design) -> None:
    # the kernel's batch mode off the steady state: every realisation of a batch (two threads) has its own faults, its
    # own filter mode and covariance recursion, limits and lift-off; each must equal its run alone
    from ridelab.models.nonlinear import nonlinear_plant
    from ridelab.roads.continuous import continuous_wheel_inputs
    from ridelab.simulation.arrays import ESTIMATED, controller_arrays, nonlinear_kernel_plant, stack_realisations
    from ridelab.simulation.faults import FaultSpec, draw_faults
    from ridelab.simulation.loop import run_arrays, run_controller

    d = paper_design
    ctrl = d.controllers["lqg"]
    kf = ctrl.kalman
    assert kf is not None
    n, R, dt = 800, 17, d.dt
    v = d.system
    road = continuous_wheel_inputs(d.road, d.speed, d.params.wheelbase, dt, n, v.A, v.B[:, v.input_index(ROADS)],
                                   np.random.default_rng(7), 4)  # fmt: skip
    plant = nonlinear_plant(d.vehicle, dt, force_limit=1500.0, actuator_bandwidth_hz=20.0, travel_limit=0.02)
    kp = nonlinear_kernel_plant(plant, road, dt)
    specs = {s: FaultSpec(spike_rate=0.01, dropouts=((0.2, 0.25),), nan_rate=0.002) for s in kf.sensors}
    parts, singles = [], []
    for i in range(R):
        noise = pipeline_noise(np.random.default_rng(100 + i), n, sensors=d.vehicle.sensors)
        seeds = dict(zip(kf.sensors, np.random.SeedSequence(200 + i).spawn(len(kf.sensors)), strict=True))
        faults = None if i == 3 else draw_faults(specs, kf.sensors, kf.noise_std, dt, n, seeds)
        parts.append((kp.inputs, controller_arrays(kp, ctrl, noise, faults, 100, gate=15.1)))
        singles.append(run_controller(kp, ctrl, noise, faults, 100, gate=15.1))
    inputs, arrays = stack_realisations(parts)
    Pst, F, XF, used, counts, *_ = run_arrays(ESTIMATED, kp.arrays, inputs, arrays)
    for i, (p1, F1, XF1, used1, counts1) in enumerate(singles):
        assert np.array_equal(used[..., i], used1)
        assert np.array_equal(counts[:, i], counts1)
        # (one lane runs its covariance recursion rows innermost, a batch lanes innermost: the sums differ in order,
        # so the results agree to rounding, 1e-11 of the largest value measured)
        for mine, theirs in ((Pst[..., i], p1), (F[..., i], F1), (XF[..., i], XF1)):
            assert np.allclose(mine, theirs, rtol=1e-10, atol=1e-10 * np.abs(theirs).max())
    assert counts[0].sum() > 0 and counts[1:3].sum() > 0 and not used.all()  # saturation, bump stops, rejections happened


def test_sequential_joseph_update_equals_the_batch_product_form(paper_design: Design) -> None:
    # the fault-tolerant filter's update (scalar rows one after the other, Joseph form expanded, realisations side by
    # side) against the batch update (I - L Cu) P (I - L Cu)' + L Ru L' with L = P Cu' S^-1 on the rows used; one
    # batch of four lanes with their own priors and row sets (one lane uses no row: nothing changes)
    from ridelab.simulation.kernels.covariance import _cross_lanes, _definite_lanes, _predict_lanes, _update_lanes

    kf = paper_design.kalman
    Ad, Qd, Cy, Rv = (np.ascontiguousarray(a) for a in (kf.model.Ad, kf.model.Qd, kf.Cy, kf.Rv))
    rv = np.ascontiguousarray(np.diag(Rv))
    nx, ny, R = Ad.shape[0], Cy.shape[0], 4
    spread = [np.linspace(0.5, 2.0, nx), np.linspace(2.0, 0.7, nx), np.ones(nx), np.ones(nx)]
    P = np.ascontiguousarray(np.stack([kf.P_pred * s[:, None] * s[None, :] for s in spread], axis=-1))
    use = np.ones((ny, R), dtype=np.bool_)
    use[[1, 4], 0] = False
    use[0, 1] = False
    use[:, 2] = False
    nu = np.ascontiguousarray(
        np.stack([np.linspace(-1.0, 1.0, ny), np.linspace(2.0, -1.0, ny), np.ones(ny), -np.ones(ny)], axis=-1)
    )
    HT, S = np.zeros((ny, nx, R)), np.zeros((ny, R))
    _cross_lanes(P, Cy, rv, HT, S)
    Pf, dx = np.zeros((nx, nx, R)), np.zeros((nx, R))
    w = (*(np.zeros((nx, R)) for _ in range(3)), *(np.zeros(R) for _ in range(3)))
    _update_lanes(P, HT, Cy, rv, use, nu, Pf, dx, w)
    Pp, T, U, dev = np.zeros((nx, nx, R)), np.zeros((nx, nx, R)), np.zeros((nx, nx, R)), np.zeros(R)
    _predict_lanes(Ad, Pf, Qd, T, U, Pp, kf.P_pred, dev)
    ok = np.zeros(R, dtype=np.bool_)
    _definite_lanes(Pf, np.zeros((nx, nx, R)), np.zeros(R), np.zeros(R), ok)
    assert ok.all()
    for b in range(R):
        Pb = P[..., b]
        assert np.allclose(HT[..., b], Cy @ Pb, rtol=1e-13)
        assert np.allclose(S[:, b], np.diag(Cy @ Pb @ Cy.T + Rv), rtol=1e-13)
        u = np.flatnonzero(use[:, b])
        Cu, Ru = Cy[u], Rv[np.ix_(u, u)]
        L = np.linalg.solve(Cu @ Pb @ Cu.T + Ru, Cu @ Pb).T
        IKC = np.eye(nx) - L @ Cu
        P_ref = IKC @ Pb @ IKC.T + L @ Ru @ L.T
        assert np.allclose(Pf[..., b], P_ref, rtol=1e-9, atol=1e-12 * np.abs(P_ref).max())
        assert np.array_equal(Pf[..., b], Pf[..., b].T)
        step = L @ nu[u, b]
        assert np.allclose(dx[:, b], step, rtol=1e-8, atol=1e-12 * max(np.abs(step).max(), 1e-300))
        pp_ref = Ad @ Pf[..., b] @ Ad.T + 0.5 * (Qd + Qd.T)
        assert np.allclose(Pp[..., b], pp_ref, rtol=1e-12, atol=1e-14 * np.abs(pp_ref).max())
        assert dev[b] == pytest.approx(np.abs(Pp[..., b] - kf.P_pred).max(), rel=1e-12)
    assert np.array_equal(Pf[..., 2], P[..., 2]) and not dx[:, 2].any()
    # an indefinite lane is caught, and only that one
    bad = Pf.copy()
    bad[0, 0, 1] = -abs(bad[0, 0, 1])
    _definite_lanes(bad, np.zeros((nx, nx, R)), np.zeros(R), np.zeros(R), ok)
    assert ok.tolist() == [True, False, True, True]


@pytest.mark.parametrize("name", ["passive", "lqr", "lqg", "lqg_tv"])
def test_fixed_recursion_kernel_equals_the_general_kernel(paper_design: Design, name: str) -> None:
    # ridelab.simulation.kernels.linear.linear_steps (what run_batch picks for a fixed loop) against the general plant_loop on the
    # same arrays: one realisation and a batch of three; open loop, state feedback, the steady and a scheduled filter
    import dataclasses

    from ridelab.compiled import run_compiled
    from ridelab.control.kalman import gain_schedule
    from ridelab.models.statespace import stationary_covariance
    from ridelab.simulation.arrays import _KINDS, controller_arrays, linear_kernel_plant, stack_realisations
    from ridelab.simulation.kernels.loop import plant_loop
    from ridelab.simulation.kernels.records import PlantRecords
    from ridelab.simulation.loop import _fixed_recursion, loop_callees, run_batch, solver_buffers

    d = paper_design
    n = 1200
    ctrl = d.controllers["lqg" if name == "lqg_tv" else name]
    if name == "lqg_tv":
        kf = ctrl.kalman
        assert kf is not None
        sched = gain_schedule(kf, 30.0 * stationary_covariance(kf.model.Ad, kf.model.Qd), n, rtol=None)
        ctrl = dataclasses.replace(ctrl, schedule=sched)
    parts = []
    for i in range(3):
        kp = linear_kernel_plant(d.truth, wheel_road(d, np.random.default_rng(60 + i), n), d.dt)
        parts.append((kp.inputs, controller_arrays(kp, ctrl, pipeline_noise(np.random.default_rng(70 + i), n,
                                                                             sensors=d.vehicle.sensors), None, 0)))  # fmt: skip
    feedback = _KINDS[ctrl.feedback]
    for batch in (parts[:1], parts):
        inputs, c = stack_realisations(batch)
        assert _fixed_recursion(feedback, kp.arrays, inputs, c)
        R = inputs[0].shape[-1]
        ny, nx, nu, n_p = c.Cy.shape[0], c.Ad.shape[0], c.K.shape[0], inputs[0].shape[0]
        fast, general = (
            (np.full((n, n_p, R), np.nan), np.full((n, nu, R), np.nan), np.zeros((n, nx, R)),
             np.zeros((n, ny, R), dtype=bool), np.ones((8, R)), np.zeros((n, ny, R)))
            for _ in range(2)
        )  # fmt: skip
        run_batch(feedback, kp.arrays, inputs, c, PlantRecords(*fast))
        # the general step at every step: told the samples may be unhealthy, plant_loop never hands over to the fixed
        # recursion (it runs its NaN and gate checks each step; the samples are clean, so it must give the same)
        rec = PlantRecords(*general)
        unhealthy = c._replace(healthy=False)
        k, *_ = run_compiled(plant_loop, [feedback, kp.arrays, inputs, unhealthy, 0, R, rec,
                                          solver_buffers(unhealthy),
                                          *loop_callees(feedback, kp.arrays, inputs, unhealthy, rec)])  # fmt: skip
        assert k == n
        for a, b in zip(fast, general, strict=True):
            scale = float(np.abs(b).max()) if b.size else 1.0
            assert np.allclose(a, b, rtol=1e-10, atol=1e-12 * scale), name


def test_general_kernel_hands_its_steady_tail_to_the_fixed_recursion() -> None:
    # plant_loop runs a 5-step schedule, then the filter's own recursion until it is back at the steady state, then
    # returns and run_batch runs the rest in linear_steps: the whole record equals the time-varying Kalman filter
    # written with numpy (a toy loop whose filter settles within ~60 steps of 300)
    from ridelab.control.kalman import DiscreteDesign, KalmanDesign, gain_schedule, steady_state_filter
    from ridelab.simulation.loop import linear_batch

    rng = np.random.default_rng(3)
    n, m, R, N = 2, 2, 3, 300
    Ad = np.array([[0.6, 0.2], [-0.1, 0.5]])
    Bd = np.array([[0.1], [0.2]])
    Cy, Qd, Rv = np.array([[1.0, 0.0], [0.3, 1.0]]), 0.04 * np.eye(n), np.diag([0.01, 0.02])
    L_ss, P_ss, Pf_ss = steady_state_filter(Ad, Cy, Qd, Rv)
    model = DiscreteDesign(Ad=Ad, Bd=Bd, Qd=Qd, dt=1e-3, states=("a", "b"), inputs=("u",))
    kf = KalmanDesign(model=model, Cy=Cy, Dy=np.zeros((m, 1)), Rv=Rv, L=L_ss, P_pred=P_ss, P_filt=Pf_ss,
                      sensors=("y1", "y2"), noise_std=tuple(np.sqrt(np.diag(Rv))))  # fmt: skip
    K = np.array([[0.5, 0.3]])
    P0 = 20.0 * P_ss
    sched = gain_schedule(kf, P0, 5, rtol=None)
    e = rng.standard_normal((N, n, R)) * 0.2
    v = rng.standard_normal((N, m, R)) * np.sqrt(np.diag(Rv))[:, None]
    s0 = rng.standard_normal((n, R))
    S, XF, _ = linear_batch(Ad, Bd, s0, e, K, Cy, np.zeros((m, 1)), v, kf, np.zeros((n, R)), schedule=sched)
    # the numpy reference: truth s, filter from x(0|-1) = 0 with P(0|-1) = P0, u = -K x(k|k), the time-varying gain
    for b in range(R):
        s, xp, P = s0[:, b].copy(), np.zeros(n), P0.copy()
        for k in range(N):
            y = Cy @ s + v[k, :, b]
            L = np.linalg.solve(Cy @ P @ Cy.T + Rv, Cy @ P).T
            xf = xp + L @ (y - Cy @ xp)
            IKC = np.eye(n) - L @ Cy
            Pf = IKC @ P @ IKC.T + L @ Rv @ L.T
            u = -K @ xf
            assert np.allclose(XF[k, :, b], xf, rtol=1e-7, atol=1e-9), (b, k)
            assert np.allclose(S[k, :, b], s, rtol=1e-7, atol=1e-9), (b, k)
            s = Ad @ s + Bd @ u + e[k, :, b]
            xp = Ad @ xf + Bd @ u
            P = Ad @ Pf @ Ad.T + Qd
