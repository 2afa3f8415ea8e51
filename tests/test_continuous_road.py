"""The continuous-road truth (docs/explanation/method.md#truth-plant, revised): the continuous world sampled without error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import trapezoid

from ridelab.control.analysis import exact_rms, loop_system
from ridelab.control.controllers import PASSIVE
from ridelab.control.scenario import Design
from ridelab.models.halfcar import RMS_SIGNALS, ROADS
from ridelab.roads.continuous import continuous_wheel_inputs, path_integral_law
from ridelab.roads.spec import RoadSpec

CHANGE_SIGNALS = RMS_SIGNALS[:6]

ROAD = RoadSpec(gq_n0=4096e-6)


def _passive_exact(d: Design, dt: float, road_input: str) -> dict[str, float]:
    return exact_rms(loop_system(d.system, PASSIVE, dt, RMS_SIGNALS, road_input), d.road, d.speed, d.delay)


def test_passive_exact_rms_does_not_depend_on_dt(paper_design: Design) -> None:
    # the same continuous process sampled at 1, 2 and 5 ms (the 5 ms delay is 91.2 steps: fractional)
    ref = _passive_exact(paper_design, 1e-3, "continuous")
    for dt in (2e-3, 5e-3):
        other = _passive_exact(paper_design, dt, "continuous")
        for s in CHANGE_SIGNALS:
            assert other[s] == pytest.approx(ref[s], rel=1e-3), (dt, s)  # SPEC: within 0.1 %
            assert other[s] == pytest.approx(ref[s], rel=1e-8), (dt, s)  # in fact to rounding


def test_held_road_drifts_with_dt_and_converges_to_the_continuous_one(paper_design: Design) -> None:
    cont = _passive_exact(paper_design, 1e-3, "continuous")
    held = {dt: _passive_exact(paper_design, dt, "held") for dt in (1e-4, 1e-3, 5e-3)}
    # tyre deflection: +1.1 % at 1 ms, +5.5 % at 5 ms (the SPEC's independent figures), 1-5 % apart
    assert 100 * (held[1e-3]["tyre_front"] / cont["tyre_front"] - 1) == pytest.approx(1.1, abs=0.1)
    assert 100 * (held[5e-3]["tyre_front"] / cont["tyre_front"] - 1) == pytest.approx(5.5, abs=0.2)
    assert 0.01 < held[5e-3]["tyre_front"] / held[1e-3]["tyre_front"] - 1 < 0.05
    # the error halves with dt, so at 0.1 ms the two truths agree to about 0.1 %
    for s in CHANGE_SIGNALS:
        assert held[1e-4][s] == pytest.approx(cont[s], rel=2e-3), s


def test_passive_exact_equals_the_continuous_time_psd_integral(paper_design: Design) -> None:
    # independent derivation: the continuous car's transfer function with the exact delay
    # e^{-s tau}, integrated against the road's continuous temporal PSD (no sampling at all)
    d = paper_design
    v = d.system
    ir = v.input_index(ROADS)
    u = d.speed
    signals = list(CHANGE_SIGNALS)
    iy = v.output_index(signals)
    ex = _passive_exact(d, 2e-3, "continuous")
    f = np.concatenate(
        [np.geomspace(1e-6, 1e-2, 400, endpoint=False), np.arange(1e-2, 200.0, 2e-3), np.geomspace(200.0, 2e5, 3000)]
    )
    s = 2j * np.pi * f
    G = np.linalg.solve(s[:, None, None] * np.eye(8)[None] - v.A[None], np.broadcast_to(v.B[:, ir], (f.size, 8, 2)))
    H = v.C[iy][None] @ G + v.D[np.ix_(iy, ir)][None]
    Ht = H[:, :, 0] + H[:, :, 1] * np.exp(-s * d.delay)[:, None]
    # one-sided temporal PSD of the road: Gq(n) / u at n = f / u (the OU model's, docs/explanation/method.md#road)
    Gt = d.road.model_psd(f / u) / u
    for j, name in enumerate(signals):
        D = v.D[iy[j], ir[0]] + v.D[iy[j], ir[1]] * np.exp(-s * d.delay)
        # the direct road feed-through of the tyre outputs decays only like the road: integrate |H|^2 - |D|^2
        # numerically and |D|^2 Gt in closed form (|D|^2 = 1 for the tyre outputs: int Gt = variance)
        ms = trapezoid((np.abs(Ht[:, j]) ** 2 - np.abs(D) ** 2) * Gt, f)
        if np.any(D):
            ms += float(np.mean(np.abs(D) ** 2)) * d.road.variance
        assert np.sqrt(ms) == pytest.approx(ex[name], rel=2e-3), name


def test_path_integral_law_closed_form_for_an_integrator() -> None:
    # plant dx/dt = q (A = 0): the increment over h is int_0^h q dt, whose variance for the OU road is
    # 2 var (a h - 1 + e^{-a h}) / a^2, mean given q0: q0 (1 - e^{-a h}) / a
    speed, h = 10.0, 0.05
    a = ROAD.rate(speed)
    law = path_integral_law(ROAD, speed, np.zeros((1, 1)), np.array([[1.0, 0.0]]), h)
    var = ROAD.variance
    cond_var_q = var * (1 - np.exp(-2 * a * h))
    assert law.gamma[2] == pytest.approx(np.exp(-a * h), rel=1e-12)
    assert law.gamma[0] == pytest.approx((1 - np.exp(-a * h)) / a, rel=1e-10)
    assert law.cov[2, 2] == pytest.approx(cond_var_q, rel=1e-10)
    total = law.gamma[0] ** 2 * var + law.cov[0, 0]  # stationary variance of the increment
    assert total == pytest.approx(2 * var * (a * h - 1 + np.exp(-a * h)) / a**2, rel=1e-9)
    assert law.cov[1, 1] == 0.0
    assert np.allclose(law.sqrt_cov @ law.sqrt_cov.T, law.cov, rtol=1e-9, atol=1e-14 * np.abs(law.cov).max())


@pytest.mark.parametrize(("dt", "speed"), [(1e-3, 10.0), (7e-4, 12.0)])
def test_generated_increments_have_the_law_of_the_exact_analysis(dt: float, speed: float) -> None:
    # the road samples are the OU road (front and rear one profile, rear delayed) and the front increment of
    # an integrator plant is the road's integral over the step: check its variance and its covariance with
    # the step's start value against the closed form, within 5 standard errors of the long record
    L = 3.8  # 10 m/s, 1 ms: a delay of 380 steps; 12 m/s, 0.7 ms: 452.38 steps (fractional)
    a = ROAD.rate(speed)
    n = 400_000
    A = np.zeros((2, 2))
    B = np.eye(2)  # x1 integrates the front road, x2 the rear
    w = continuous_wheel_inputs(ROAD, speed, L, dt, n, A, B, np.random.default_rng(7))
    assert w.drive is not None
    var = ROAD.variance
    inc = w.drive.increments
    v_th = 2 * var * (a * dt - 1 + np.exp(-a * dt)) / a**2
    c_th = var * (1 - np.exp(-a * dt)) / a
    # effective sample size: the road decorrelates over ~1/a seconds
    m = n * dt * a / 2
    for j, q in ((0, w.front), (1, w.rear)):
        assert np.mean(inc[:, j] ** 2) == pytest.approx(v_th, rel=5 * np.sqrt(2 / m))
        assert np.mean(inc[:, j] * q) == pytest.approx(c_th, rel=5 * np.sqrt(2 / m))
    # the rear wheel meets the front road tau later: its integral over a step is the front one's, shifted
    tau_steps = L / speed / dt
    if abs(tau_steps - round(tau_steps)) < 1e-9:
        d = round(tau_steps)
        # (pathwise equal; drawn from a singular joint law, so equal to rounding of its factor)
        assert np.allclose(inc[d:, 1], inc[:-d, 0], rtol=1e-6, atol=1e-9 * np.abs(inc).max())
        assert np.array_equal(w.rear[d:], w.front[:-d])


def test_compiled_drive_equals_its_numpy_formulas() -> None:
    # the compiled road drive against the same formulas written with numpy (the previous implementation), on a
    # fractional rear delay (both parts of every step drawn) and three runs
    from ridelab.roads.kernels import road_assemble, road_pieces

    rng = np.random.default_rng(4)
    n, R, N, d = 3, 3, 50, 7
    A = np.array([[-1.0, 0.5, 0.0], [-0.5, -2.0, 0.3], [0.0, 0.2, -3.0]])
    B = np.array([[0.0, 1.0], [2.0, 0.0], [0.5, 0.5]])
    la, lb = (path_integral_law(ROAD, 8.0, A, B, ell) for ell in (0.6e-3, 0.4e-3))
    J = N + d + 1
    Za, Zb = rng.standard_normal((R, J, la.sqrt_cov.shape[1])), rng.standard_normal((R, J, lb.sqrt_cov.shape[1]))
    q0 = rng.standard_normal(R) * 0.01
    c = np.ascontiguousarray  # (the layouts the library passes: one compiled signature)
    W = road_pieces(Za, Zb, c(la.sqrt_cov), c(lb.sqrt_cov), c(la.gamma[:, None]), c(lb.gamma[:, None]), c(q0[:, None]))
    front, rear, inc = road_assemble(W, c(q0[:, None]), np.ones(1), c(la.exp_a), c(lb.exp_a), d)  # (the OU: one state)
    za, zb = Za @ la.sqrt_cov.T, Zb @ lb.sqrt_cov.T
    pa, pb = la.gamma[2 * n], lb.gamma[2 * n]
    q = np.empty((R, J + 1))
    q[:, 0] = q0
    for j in range(J):
        q[:, j + 1] = pb * (pa * q[:, j] + za[:, j, 2 * n]) + zb[:, j, 2 * n]
    q_mid = pa * q[:, :-1] + za[..., 2 * n]
    ya = q[:, :-1, None] * la.gamma[None, None, : 2 * n] + za[..., : 2 * n]
    yb = q_mid[..., None] * lb.gamma[None, None, : 2 * n] + zb[..., : 2 * n]
    off, i, i1 = d + 1, np.arange(N), np.arange(N + 1)
    inc_ref = ya[:, off:, :n] @ lb.exp_a.T + yb[:, off:, :n] + yb[:, i, n:] @ la.exp_a.T + ya[:, i + 1, n:]
    scale = np.abs(q).max()
    assert np.allclose(front, q[:, i1 + off], rtol=1e-12, atol=1e-14 * scale)
    assert np.allclose(rear, q_mid[:, i1], rtol=1e-12, atol=1e-14 * scale)
    assert np.allclose(inc, inc_ref, rtol=1e-12, atol=1e-14 * np.abs(inc_ref).max())


def _front_increment_cov(la, lb, var_s: float, n: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Stationary covariance of the front wheel's increment over one step (parts A then B), in closed form."""
    f, sl = slice(0, n), slice(2 * n, 2 * n + 1)
    map_s = lb.exp_a @ la.gamma[f] + lb.gamma[f] @ la.gamma[sl]
    map_a = lb.exp_a @ la.sqrt_cov[f] + lb.gamma[f] @ la.sqrt_cov[sl]
    map_b = lb.sqrt_cov[f]
    return var_s * map_s @ map_s.T + map_a @ map_a.T + map_b @ map_b.T


@pytest.mark.parametrize("substeps", [2, 4])
def test_refined_road_has_the_fine_grids_law_and_the_coarse_road(substeps: int) -> None:
    # the Gaussian bridge (road.refine_pieces): the road drawn on dt, then filled in on dt/m given it. Each fine step's
    # front increment has the stationary law of the fine grid (closed form), within 5 standard errors of 20 000
    # independent runs; the fine steps of one control step compose to the coarse increment, and the road at the
    # control steps is the coarse one, exactly
    from ridelab.roads.continuous import source_law, source_wheel_inputs_runs
    from ridelab.roads.inputs import split_delay
    from ridelab.roads.spec import ou_source

    speed, dt, L = 8.0, 1e-3, 0.0123  # fractional delay on both grids (1.54 steps; 3.1 / 6.2 substeps)
    A = np.array([[-1.0, 0.5, 0.0], [-0.5, -2.0, 0.3], [0.0, 0.2, -3.0]]) * 100.0
    B = np.array([[0.0, 0.0], [2.0, 0.0], [0.5, 0.0]])  # the front road only
    n, R = 3, 20_000
    src = ou_source(ROAD, speed)
    coarse = source_wheel_inputs_runs(src, speed, L, dt, 2, A, B, np.random.default_rng(11), R, 1)
    fine = source_wheel_inputs_runs(src, speed, L, dt, 2, A, B, np.random.default_rng(11), R, substeps)
    h = dt / substeps
    _, eps_h = split_delay(L / speed, h)
    assert 0 < eps_h < 1
    la, lb = source_law(src, A, B, (1 - eps_h) * h), source_law(src, A, B, eps_h * h)
    ref = _front_increment_cov(la, lb, ROAD.variance, n)
    inc = np.stack([w.drive.increments for w in fine])  # (R, 2 m, n)
    for i in range(inc.shape[1]):
        var = np.mean(inc[:, i, :] ** 2, axis=0)
        assert np.allclose(var, np.diag(ref), rtol=5 * np.sqrt(2 / R)), (i, var / np.diag(ref))
    # the heights between the control steps: the OU's fine-step law, var(q(t + h) - q(t)) = 2 var (1 - e^{-a h})
    q = np.stack([w.drive.front for w in fine])  # (R, 2 m + 1)
    dq_var = np.mean(np.diff(q, axis=1) ** 2, axis=0)
    assert np.allclose(dq_var, 2 * ROAD.variance * (1 - np.exp(-ROAD.rate(speed) * h)), rtol=5 * np.sqrt(2 / R))
    E = la.exp_a if eps_h == 0 else lb.exp_a @ la.exp_a
    for w_c, w_f in zip(coarse[:50], fine[:50], strict=True):
        assert np.array_equal(w_f.front, w_c.front) and np.array_equal(w_f.rear, w_c.rear)
        assert np.array_equal(w_f.drive.front[::substeps], w_c.drive.front)
        total = w_f.drive.increments[:substeps]
        acc = total[0]
        for k in range(1, substeps):
            acc = E @ acc + total[k]
        assert np.allclose(acc, w_c.drive.increments[0], rtol=1e-12, atol=1e-13 * np.abs(w_c.drive.increments).max())
