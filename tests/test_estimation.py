"""Kalman filter (docs/explanation/method.md#kalman-filter): closed form, python-control, Van Loan, consistency."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg as sla

from ridelab.control.kalman import (
    DiscreteDesign,
    KalmanDesign,
    _filter_residual,
    check_detectable,
    dare_residual,
    gain_schedule,
    steady_state_filter,
)
from ridelab.control.scenario import Design, design
from ridelab.errors import DesignError
from ridelab.models.statespace import stationary_covariance
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.loop import linear_batch


def test_scalar_kalman_closed_form() -> None:
    # x[k+1] = f x[k] + w (Q), y = x + v (R): P^2 + (R(1 - f^2) - Q) P - Q R = 0
    f, Q, R = 0.9, 0.2, 0.5
    L, P_pred, P_filt = steady_state_filter(np.array([[f]]), np.array([[1.0]]), np.array([[Q]]), np.array([[R]]))
    b = R * (1 - f * f) - Q
    P = (-b + np.sqrt(b * b + 4 * Q * R)) / 2
    assert P_pred[0, 0] == pytest.approx(P, rel=1e-12)
    assert L[0, 0] == pytest.approx(P / (P + R), rel=1e-12)
    assert P_filt[0, 0] == pytest.approx(P * R / (P + R), rel=1e-12)


@pytest.mark.parametrize("which", ["paper_design", "car_design"])
def test_gain_equals_python_control_dlqe(which: str, request: pytest.FixtureRequest) -> None:
    dz: Design = request.getfixturevalue(which)
    kf = dz.kalman
    n = kf.model.Ad.shape[0]
    # python-control 0.10 control.dlqe returns the predictor-form gain Ad L (docs/explanation/method.md#kalman-filter)
    # (method="scipy": with slycot installed python-control would pick SB02OD, which fails on this
    # ill-conditioned DARE — "roundoff changed values of some complex eigenvalues")
    L_pred, P_ref, _ = control.dlqe(kf.model.Ad, np.eye(n), kf.Cy, kf.model.Qd, kf.Rv, method="scipy")
    P_ref = np.asarray(P_ref)
    # the reference is itself a numerical solution: ridelab's is at least as accurate (DARE residual), and the two
    # agree to what the reference's residual allows (scipy 1.17 with OpenBLAS 0.3.31 leaves ~1e-10 on the paper's
    # DARE, whose solution then moves by ~5e-7 of its largest entry; with a residual near 1e-15 they agree to 1e-8)
    res_ref = _filter_residual(kf.model.Ad, kf.Cy, kf.model.Qd, kf.Rv, P_ref)
    assert dare_residual(kf) <= max(res_ref, 1e-12)
    tol = max(1e-8, 1e4 * res_ref)
    assert np.allclose(kf.model.Ad @ kf.L, L_pred, rtol=tol, atol=tol * np.abs(L_pred).max())
    assert np.allclose(kf.P_pred, P_ref, rtol=tol, atol=tol * np.abs(P_ref).max())


def test_dare_residual_and_covariances(paper_design: Design, car_design: Design) -> None:
    for dz in (paper_design, car_design):
        kf = dz.kalman
        assert dare_residual(kf) < 1e-9
        for P in (kf.P_pred, kf.P_filt):
            assert np.array_equal(P, P.T)
            assert np.linalg.eigvalsh(P).min() > 0
        # the update shrinks the covariance: P(k|k) <= P(k|k-1)
        assert np.linalg.eigvalsh(kf.P_pred - kf.P_filt).min() > -1e-12 * np.abs(kf.P_pred).max()
        # estimator stable
        F = (np.eye(kf.L.shape[0]) - kf.L @ kf.Cy) @ kf.model.Ad
        assert np.abs(np.linalg.eigvals(F)).max() < 1


def test_van_loan_road_block_has_iso_variance(paper_design: Design) -> None:
    kf, road = paper_design.kalman, paper_design.road
    iq = list(kf.model.states).index("qf")
    a, dt = road.rate(paper_design.speed), kf.model.dt
    assert kf.model.Qd[iq, iq] == pytest.approx(road.variance * (1 - np.exp(-2 * a * dt)), rel=1e-9)
    X = stationary_covariance(kf.model.Ad, kf.model.Qd)
    assert X[iq, iq] == pytest.approx(road.variance, rel=1e-8)
    assert X[iq + 1, iq + 1] == pytest.approx(road.variance, rel=1e-8)
    assert X[iq, iq + 1] == pytest.approx(0.0, abs=1e-12)  # design model: independent rear


def test_time_varying_filter_converges_to_steady_state(paper_design: Design) -> None:
    kf = paper_design.kalman
    P0 = stationary_covariance(kf.model.Ad, kf.model.Qd)
    # the slowest estimator mode (absolute height) decays with |z| = 0.9999 per ms
    sched = gain_schedule(kf, P0, 150_000, rtol=1e-6)
    L, P = sched.L, sched.P_filt
    assert L.shape[0] < 150_000 and sched.P_pred.shape[0] == L.shape[0] + 1  # it settled
    assert np.abs(L[-1] - kf.L).max() <= 1e-6 * np.abs(kf.L).max()
    assert np.abs(P[-1] - kf.P_filt).max() <= 1e-4 * np.abs(kf.P_filt).max()
    # the first gain is larger (prior more uncertain than the settled estimate)
    assert np.trace(P[0]) > np.trace(P[-1])
    for Pk in P[:: max(1, len(P) // 50)]:
        assert np.array_equal(Pk, Pk.T) and np.linalg.eigvalsh(Pk).min() > 0


def _msq_sigma(F: np.ndarray, P: np.ndarray, n: int, lags: int) -> np.ndarray:
    # Gaussian stationary error with autocovariance R_j = F^j P: the sample mean of
    # e_i^2 over n samples has variance (2/n) (P_ii^2 + 2 sum_{j>=1} (R_j)_ii^2)
    acc = np.diag(P) ** 2
    M = P.copy()
    for _ in range(lags):
        M = F @ M
        acc = acc + 2 * np.diag(M) ** 2
    return np.sqrt(2 * acc / n)


def test_lqg_estimation_errors_consistent_on_design_model_truth(paper_design: Design) -> None:
    """Truth = the design model: the error RMS must match the predicted std.

    Bound: 4 sigma of the sample mean square, derived from the error's own
    autocovariance ``F^j P(k|k)`` with ``F = (I - L Cy) Ad``.
    """
    kf, K = paper_design.kalman, paper_design.lqr.K
    Ad, Bd, Qd = kf.model.Ad, kf.model.Bd, kf.model.Qd
    n_steps, start = 60_000, 5_000
    rng = np.random.default_rng(55)
    w, V = np.linalg.eigh(Qd)
    Qh = V * np.sqrt(np.clip(w, 0, None))
    e = rng.standard_normal((n_steps, Qd.shape[0])) @ Qh.T
    X = stationary_covariance(Ad, Qd)
    s0 = sla.cholesky(X + 1e-18 * np.eye(10), lower=True) @ rng.standard_normal(10)
    noise = rng.standard_normal((n_steps, kf.Rv.shape[0])) * np.sqrt(np.diag(kf.Rv))
    nx = Ad.shape[0]
    # the filter runs its time-varying gains from the prior X (the compiled kernel's recursion)
    sched = gain_schedule(kf, X, n_steps, rtol=None)
    S3, XF3, _ = linear_batch(
        Ad, Bd, s0[:, None], e[..., None], K, kf.Cy, kf.Dy, noise[..., None], kf, np.zeros((nx, 1)), schedule=sched,
    )  # fmt: skip
    S, XF = S3[..., 0], XF3[..., 0]
    err = (XF - S)[start:]
    msq = np.mean(err**2, axis=0)
    P = kf.P_filt
    F = (np.eye(nx) - kf.L @ kf.Cy) @ Ad
    sigma = _msq_sigma(F, P, err.shape[0], lags=50_000)
    z = (msq - np.diag(P)) / sigma
    assert np.all(np.abs(z) < 4), dict(zip(kf.model.states, np.round(z, 2), strict=True))
    # and the normalised error is not trivially small either (the check can fail)
    assert np.all(msq > 0.5 * np.diag(P))


def test_undetectable_mode_is_named() -> None:
    Ad = np.diag([0.5, 1.0])
    with pytest.raises(DesignError, match=r"mode b \(\|z\| = 1\) is not detectable"):
        check_detectable(Ad, np.array([[1.0, 0.0]]), ("a", "b"), ["s"])


def test_blind_sensor_set_fails_with_the_mode() -> None:
    # undamped, decoupled vehicle (J = ms lf lr): front sensors cannot see the rear axle
    sc = parse_scenario(
        {
            "vehicle": {"damper_front": 0.0, "damper_rear": 0.0, "pitch_inertia": 3000.0 * 1.6 * 2.2},
            "kalman": {"sensors": ["wheel_acc_front", "susp_front"]},
        }
    )
    with pytest.raises(DesignError, match=r"kalman\.sensors .* not detectable") as exc:
        design(sc)
    assert "zur" in str(exc.value) or "zs" in str(exc.value)


def test_doubling_fallback_agrees_with_scipy(paper_design: Design) -> None:
    from ridelab.control.kalman import _doubling, _newton

    kf = paper_design.kalman
    Ad, Cy, Qd, Rv = kf.model.Ad, kf.Cy, kf.model.Qd, kf.Rv
    P = _newton(Ad, Cy, Qd, Rv, _doubling(Ad, Cy, Qd, Rv))
    # the gain is well conditioned; P's weakly observable height block is not
    # (estimator poles at |z| = 0.9999), so the two solvers agree there to ~1e-7
    L = P @ Cy.T @ np.linalg.inv(Cy @ P @ Cy.T + Rv)
    assert np.abs(L - kf.L).max() <= 1e-8 * np.abs(kf.L).max()
    assert np.abs(P - kf.P_pred).max() <= 1e-6 * np.abs(P).max()


def test_slow_road_near_unit_circle_still_designs() -> None:
    # 5 km/h on class H: road pole |z| = 0.99991 per ms; scipy's Schur reordering fails here
    d = design(parse_scenario({"road": {"speed_kmh": 5.0, "iso_class": "H"}}))
    kf = d.kalman
    assert dare_residual(kf) < 1e-10
    F = (np.eye(10) - kf.L @ kf.Cy) @ kf.model.Ad
    assert np.abs(np.linalg.eigvals(F)).max() < 1
    assert np.linalg.eigvalsh(kf.P_filt).min() > 0


def test_compiled_gain_schedule_equals_the_numpy_recursion() -> None:
    # the kernel's time-varying filter (loops, Cholesky) against the same Joseph recursion written with numpy
    from ridelab.control.kalman import steady_state_filter

    rng = np.random.default_rng(0)
    n, ny = 10, 6
    A = 0.9 * np.eye(n) + 0.01 * rng.standard_normal((n, n))
    C, Q, R = rng.standard_normal((ny, n)), np.eye(n), np.diag(rng.random(ny) + 0.1)
    L_ss, P_ss, Pf_ss = steady_state_filter(A, C, Q, R)
    model = DiscreteDesign(Ad=A, Bd=np.zeros((n, 1)), Qd=Q, dt=1e-3, states=tuple(f"x{i}" for i in range(n)),
                           inputs=("u",))  # fmt: skip
    kf = KalmanDesign(model=model, Cy=C, Dy=np.zeros((ny, 1)), Rv=R, L=L_ss, P_pred=P_ss, P_filt=Pf_ss,
                      sensors=tuple(f"y{j}" for j in range(ny)), noise_std=tuple(np.sqrt(np.diag(R))))  # fmt: skip
    sched = gain_schedule(kf, np.eye(n), 40, rtol=None)
    L, Pp, Pf = sched.L, sched.P_pred, sched.P_filt
    P = np.eye(n)
    for k in range(40):
        np.testing.assert_allclose(Pp[k], P, rtol=1e-10, atol=1e-12)
        Lk = np.linalg.solve(C @ P @ C.T + R, C @ P).T
        IKC = np.eye(n) - Lk @ C
        Pk = IKC @ P @ IKC.T + Lk @ R @ Lk.T
        np.testing.assert_allclose(L[k], Lk, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(Pf[k], 0.5 * (Pk + Pk.T), rtol=1e-10, atol=1e-12)
        P = A @ (0.5 * (Pk + Pk.T)) @ A.T + Q
        P = 0.5 * (P + P.T)
