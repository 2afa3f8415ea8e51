"""Exact statistics (docs/explanation/method.md#truth-plant): delay method vs brute force and PSD, vs long simulation."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from ridelab.control.analysis import DiscreteLoop, design_model_rms, exact_rms, loop_system, output_covariance
from ridelab.control.controllers import PASSIVE
from ridelab.control.exact import exact_change_pct
from ridelab.control.frequency import frequency_response, integrate_psd
from ridelab.control.kalman import discretise
from ridelab.control.scenario import Design, design
from ridelab.models.halfcar import RMS_SIGNALS
from ridelab.roads.spec import RoadSpec
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.draws import unit_noise, wheel_road
from ridelab.simulation.loop import simulate
from ridelab.simulation.metrics import first_index, rms

ROAD = RoadSpec(gq_n0=4096e-6)


def _toy_loop(rng: np.random.Generator, dt: float = 0.01) -> DiscreteLoop:
    n, p, m = 3, 2, 1
    A = rng.standard_normal((n, n))
    A = 0.9 * A / np.abs(np.linalg.eigvals(A)).max()
    # a held-road loop (Be = 0): driven by the road samples only
    return DiscreteLoop(
        controller="toy", A=A, Bq=rng.standard_normal((n, 2)), Be=np.zeros((n, 1)), Bv=rng.standard_normal((n, m)),
        C=rng.standard_normal((p, n)), Dq=rng.standard_normal((p, 2)), Dv=rng.standard_normal((p, m)), Rv=np.array([[0.3]]),
        outputs=("a", "b"), dt=dt, A_v=np.array([[-1.0]]), B_road=np.array([[1.0, 1.0]]), road_input="held",
    )  # fmt: skip


def _brute_force_integer_delay(loop: DiscreteLoop, phi: float, var: float, d: int) -> np.ndarray:
    # independent derivation: the road AR(1) state plus a shift register of d past
    # road samples, driving the loop; one Lyapunov equation on the whole state
    n = loop.A.shape[0]
    N = n + 1 + d
    A = np.zeros((N, N))
    Bw = np.zeros((N, 1))
    A[:n, :n] = loop.A
    A[:n, n] = loop.Bq[:, 0]  # front input q(k)
    rear = n + d if d > 0 else n  # q(k-d)
    A[:n, rear] += loop.Bq[:, 1]
    A[n, n] = phi
    Bw[n, 0] = 1.0
    for i in range(d):
        A[n + 1 + i, n + i] = 1.0  # shift: slot i+1 holds q(k-1-i)
    X = sla.solve_discrete_lyapunov(A, Bw @ Bw.T * var * (1 - phi**2))
    C = np.zeros((loop.C.shape[0], N))
    C[:, :n] = loop.C
    C[:, n] += loop.Dq[:, 0]
    C[:, rear] += loop.Dq[:, 1]
    Xv = sla.solve_discrete_lyapunov(loop.A, loop.Bv @ loop.Rv @ loop.Bv.T)
    return C @ X @ C.T + loop.C @ Xv @ loop.C.T + loop.Dv @ loop.Rv @ loop.Dv.T


@pytest.mark.parametrize("d", [0, 1, 7, 40])
def test_delay_method_equals_brute_force_shift_register(d: int) -> None:
    loop = _toy_loop(np.random.default_rng(d))
    speed = 10.0
    phi = float(np.exp(-ROAD.rate(speed) * loop.dt))
    cov = output_covariance(loop, ROAD, speed, d * loop.dt)
    ref = _brute_force_integer_delay(loop, phi, ROAD.variance, d)
    assert np.allclose(cov, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("eps", [0.0, 0.37, 0.93])
def test_delay_method_equals_psd_integral_fractional(eps: float) -> None:
    # the PSD route uses the closed-form cross-spectrum of the sampled road: an independent derivation
    loop = _toy_loop(np.random.default_rng(99), dt=0.002)
    delay = (25 + eps) * loop.dt
    cov = output_covariance(loop, ROAD, 12.0, delay)
    ms = integrate_psd(loop, ROAD, 12.0, delay)
    for j, name in enumerate(loop.outputs):
        assert ms[name] == pytest.approx(cov[j, j], rel=1e-6)


@pytest.mark.parametrize("road_input", ["continuous", "held"])
def test_psd_integral_equals_exact_on_the_paper_loops(paper_design: Design, road_input: str) -> None:
    d = paper_design
    for c in ("passive", "lqr", "lqg", "lqg_robust"):
        loop = loop_system(d.system, d.controllers[c], 1e-3, RMS_SIGNALS, road_input)
        ex = exact_rms(loop, d.road, d.speed, d.delay)
        ms = integrate_psd(loop, d.road, d.speed, d.delay)
        for s in RMS_SIGNALS:
            assert np.sqrt(ms[s]) == pytest.approx(ex[s], rel=1e-6, abs=1e-12)


def test_long_simulation_agrees_with_exact_within_statistical_error(paper_design: Design) -> None:
    """M independent 40 s runs: mean of the sample mean squares within 4 standard errors of exact."""
    d = paper_design
    M, n = 6, 40_000
    start = first_index(1e-3, 5.0)
    ctrls = [d.controllers[c] for c in ("passive", "lqr", "lqg", "lqg_robust")]
    ms: dict[str, list[list[float]]] = {c.name: [] for c in ctrls}
    for seed in range(M):
        rng = np.random.default_rng(1000 + seed)
        road = wheel_road(d, rng, n)
        trs = simulate(d.system, road, 1e-3, ctrls, unit_noise(rng, n, sensors=d.vehicle.sensors), RMS_SIGNALS)
        for c, tr in trs.items():
            ms[c].append([rms(tr.signals[s], start) ** 2 for s in RMS_SIGNALS])
    for c, rows in ms.items():
        x = np.array(rows)
        ex = exact_rms(loop_system(d.system, d.controllers[c], 1e-3, RMS_SIGNALS), d.road, d.speed, d.delay)
        for j, s in enumerate(RMS_SIGNALS):
            if ex[s] == 0:
                assert np.all(x[:, j] == 0)
                continue
            se = x[:, j].std(ddof=1) / np.sqrt(M)
            assert abs(x[:, j].mean() - ex[s] ** 2) < 4 * se, (c, s, x[:, j].mean(), ex[s] ** 2, se)


def test_frequency_response_matches_continuous_transfer_function(paper_design: Design) -> None:
    # below ~2 Hz the ZOH-sampled loop equals the continuous vehicle to O(w dt)
    d = paper_design
    v = d.system
    loop = loop_system(v, PASSIVE, 1e-3, ["body_acc", "susp_front"], "held")
    f = np.array([0.5, 1.0, 2.0])
    H = frequency_response(loop, f, d.params.wheelbase / d.speed)
    # the continuous road: the sampled passive car answers a road sinusoid exactly like the continuous car
    Hc_road = frequency_response(
        loop_system(v, PASSIVE, 1e-3, ["body_acc", "susp_front"]), np.array([0.5, 2.0, 9.0, 40.0]), d.delay
    )
    iy = v.output_index(["body_acc", "susp_front"])
    ir = v.input_index(["road_front", "road_rear"])
    tau = d.params.wheelbase / d.speed
    for k, fk in enumerate(f):
        s = 2j * np.pi * fk
        G = v.C[iy] @ np.linalg.solve(s * np.eye(8) - v.A, v.B[:, ir]) + v.D[np.ix_(iy, ir)]
        Hc = G[:, 0] + G[:, 1] * np.exp(-s * tau)
        assert np.allclose(H[k], Hc, rtol=0.01 * fk / 0.5, atol=0)
    for k, fk in enumerate([0.5, 2.0, 9.0, 40.0]):
        s = 2j * np.pi * fk
        G = v.C[iy] @ np.linalg.solve(s * np.eye(8) - v.A, v.B[:, ir]) + v.D[np.ix_(iy, ir)]
        assert np.allclose(Hc_road[k], G[:, 0] + G[:, 1] * np.exp(-s * tau), rtol=1e-9)


def test_design_model_lqg_error_covariance_is_the_filters(paper_design: Design) -> None:
    # with the design model as truth, LQG and LQR differ only by the estimation error;
    # the LQG force variance exceeds LQR's by K P(k|k) K' minus the correlation terms -> at least positive
    d = paper_design
    truth = discretise(d.model, d.dt)
    a = design_model_rms(d.model.sys, truth, d.controllers["lqr"], ["body_acc", "force_front"])
    b = design_model_rms(d.model.sys, truth, d.controllers["lqg"], ["body_acc", "force_front"])
    assert b["body_acc"] >= a["body_acc"] * 0.999
    assert b["body_acc"] == pytest.approx(a["body_acc"], rel=0.02)


def test_builtin_force_weight_is_the_calibrated_one(paper_design: Design) -> None:
    # docs/explanation/results.md: the built-in r gives the paper's -35.36 % body acceleration for LQG, exactly
    assert exact_change_pct(paper_design, paper_design.controllers["lqg"])["body_acc"] == pytest.approx(-35.36, abs=0.005)


def test_calibrate_recovers_the_builtin_weight(paper_design: Design) -> None:
    from ridelab.control.calibration import calibrate_force_weight

    cal = calibrate_force_weight(paper_design, "body_acc", -35.36)
    assert cal.force == pytest.approx(paper_design.scenario.lqr.force, rel=2e-4)
    assert cal.change_pct["body_acc"] == pytest.approx(-35.36, abs=1e-6)
    lqr_cal = calibrate_force_weight(paper_design, "body_acc", -35.36, controller="lqr")
    assert lqr_cal.change_pct["body_acc"] == pytest.approx(-35.36, abs=1e-6)
    # another scenario, another target: the search converges there too
    other = design(parse_scenario({"vehicle": {"preset": "passenger-car"}, "road": {"iso_class": "C", "speed_kmh": 60.0}}))
    cal2 = calibrate_force_weight(other, "body_acc", -20.0)
    d2 = design(parse_scenario({
        "vehicle": {"preset": "passenger-car"}, "road": {"iso_class": "C", "speed_kmh": 60.0}, "lqr": {"force": cal2.force},
        "simulation": {"controllers": ["passive", "lqg"]},
    }))  # fmt: skip
    assert exact_change_pct(d2, d2.controllers["lqg"])["body_acc"] == pytest.approx(-20.0, abs=1e-4)


def test_unreachable_target_is_a_clear_error(paper_design: Design) -> None:
    from ridelab.control.calibration import calibrate_force_weight
    from ridelab.errors import ScenarioError

    with pytest.raises(ScenarioError, match="reachable"):
        calibrate_force_weight(paper_design, "body_acc", +50.0)
    with pytest.raises(ScenarioError, match="signal must be one of"):
        calibrate_force_weight(paper_design, "force_front", -10.0)


def _with_ahead(loop: DiscreteLoop, rng: np.random.Generator, m: int) -> DiscreteLoop:
    import dataclasses

    n, p = loop.A.shape[0], loop.C.shape[0]
    return dataclasses.replace(loop, Bq_ahead=rng.standard_normal((n, 1)), Dq_ahead=rng.standard_normal((p, 1)),
                               ahead_steps=m)  # fmt: skip


def _brute_force_ahead(loop: DiscreteLoop, phi: float, var: float, m: int, d: int) -> np.ndarray:
    # independent derivation: the road AR(1) state at the look-ahead point, q(k+m), and a shift register of the m + d
    # samples behind it: the front wheels' road q(k) in slot m, the rear's q(k-d) in slot m + d
    assert loop.Bq_ahead is not None and loop.Dq_ahead is not None
    n = loop.A.shape[0]
    N = n + 1 + m + d
    A = np.zeros((N, N))
    Bw = np.zeros((N, 1))
    A[:n, :n] = loop.A
    slot = [n + j for j in range(m + d + 1)]  # slot j: q(k + m - j)
    A[:n, slot[0]] += loop.Bq_ahead[:, 0]
    A[:n, slot[m]] += loop.Bq[:, 0]
    A[:n, slot[m + d]] += loop.Bq[:, 1]
    A[n, n] = phi
    Bw[n, 0] = 1.0
    for j in range(m + d):
        A[slot[j + 1], slot[j]] = 1.0
    X = sla.solve_discrete_lyapunov(A, Bw @ Bw.T * var * (1 - phi**2))
    C = np.zeros((loop.C.shape[0], N))
    C[:, :n] = loop.C
    C[:, slot[0]] += loop.Dq_ahead[:, 0]
    C[:, slot[m]] += loop.Dq[:, 0]
    C[:, slot[m + d]] += loop.Dq[:, 1]
    Xv = sla.solve_discrete_lyapunov(loop.A, loop.Bv @ loop.Rv @ loop.Bv.T)
    return C @ X @ C.T + loop.C @ Xv @ loop.C.T + loop.Dv @ loop.Rv @ loop.Dv.T


@pytest.mark.parametrize(("m", "d"), [(1, 0), (3, 7), (12, 40)])
def test_look_ahead_delay_method_equals_brute_force_shift_register(m: int, d: int) -> None:
    # a look-ahead sensor's sample, m steps before the front wheels reach it, enters the loop beside the axles'
    rng = np.random.default_rng(10 * m + d)
    loop = _with_ahead(_toy_loop(rng), rng, m)
    speed = 10.0
    phi = float(np.exp(-ROAD.rate(speed) * loop.dt))
    cov = output_covariance(loop, ROAD, speed, d * loop.dt)
    ref = _brute_force_ahead(loop, phi, ROAD.variance, m, d)
    assert np.allclose(cov, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("eps", [0.0, 0.41])
def test_look_ahead_psd_integral_equals_delay_method(eps: float) -> None:
    rng = np.random.default_rng(5)
    loop = _with_ahead(_toy_loop(rng, dt=0.002), rng, 30)
    delay = (25 + eps) * loop.dt
    cov = output_covariance(loop, ROAD, 12.0, delay)
    ms = integrate_psd(loop, ROAD, 12.0, delay)
    for j, name in enumerate(loop.outputs):
        assert ms[name] == pytest.approx(cov[j, j], rel=1e-6)


def test_look_ahead_frequency_response_is_the_sensor_sample_advanced() -> None:
    rng = np.random.default_rng(8)
    base = _toy_loop(rng)
    loop = _with_ahead(base, rng, 6)
    assert loop.Bq_ahead is not None and loop.Dq_ahead is not None
    f = np.array([0.3, 2.0, 11.0])
    w = 2 * np.pi * f
    z = np.exp(1j * w * loop.dt)
    H0, H = frequency_response(base, f, 0.07), frequency_response(loop, f, 0.07)
    for k in range(f.size):  # the road phasor's value m steps later: z^m
        HL = loop.C @ np.linalg.solve(z[k] * np.eye(3) - loop.A, loop.Bq_ahead[:, 0]) + loop.Dq_ahead[:, 0]
        np.testing.assert_allclose(H[k], H0[k] + HL * z[k] ** 6, rtol=1e-10)
