"""LQR with cross term (docs/explanation/method.md#lqr): closed form, python-control, residuals, checks."""

from __future__ import annotations

import control
import numpy as np
import pytest

from ridelab.control.lq import care_residual, check_stabilisable, lqr
from ridelab.control.scenario import Design
from ridelab.errors import DesignError
from ridelab.models.statespace import StateSpace


def _scalar(a: float, b: float, c: float, d: float) -> StateSpace:
    return StateSpace(A=[[a]], B=[[b]], C=[[c]], D=[[d]], states=("x",), inputs=("u",), outputs=("z",))


def test_scalar_lqr_closed_form() -> None:
    # dx = a x + b u, J = E[q x^2 + r u^2]: P = r (a + sqrt(a^2 + b^2 q / r)) / b^2, K = b P / r
    a, b, q, r = 0.5, 2.0, 3.0, 0.1
    d = lqr(_scalar(a, b, 1.0, 0.0), {"z": q}, r)
    P = r * (a + np.sqrt(a**2 + b**2 * q / r)) / b**2
    assert d.P[0, 0] == pytest.approx(P, rel=1e-12)
    assert d.K[0, 0] == pytest.approx(b * P / r, rel=1e-12)
    assert d.poles[0].real == pytest.approx(-np.sqrt(a**2 + b**2 * q / r), rel=1e-12)


def test_scalar_lqr_with_cross_term_closed_form() -> None:
    # z = c x + e u: Q = q c^2, N = q c e, R = q e^2 + r; CARE 2aP - (bP + N)^2/R + Q = 0
    a, b, c, e, q, r = -1.0, 1.5, 2.0, 0.3, 4.0, 0.5
    d = lqr(_scalar(a, b, c, e), {"z": q}, r)
    Q, N, R = q * c * c, q * c * e, q * e * e + r
    # b^2 P^2 + (2 b N - 2 a R) P + N^2 - Q R = 0, positive root
    P = np.max(np.roots([b * b, 2 * b * N - 2 * a * R, N * N - Q * R]).real)
    assert d.P[0, 0] == pytest.approx(P, rel=1e-12)
    assert d.K[0, 0] == pytest.approx((b * P + N) / R, rel=1e-12)


@pytest.mark.parametrize("which", ["paper_design", "car_design"])
def test_gain_equals_python_control(which: str, request: pytest.FixtureRequest) -> None:
    dz: Design = request.getfixturevalue(which)
    sys = dz.model.forces
    # reference: python-control 0.10 control.lqr(A, B, Q, R, N) (cost x'Qx + u'Ru + 2x'Nu)
    K_ref, P_ref, _ = control.lqr(sys.A, sys.B, dz.lqr.Q, dz.lqr.R, dz.lqr.N)
    assert np.allclose(dz.lqr.K, K_ref, rtol=1e-8, atol=1e-8 * np.abs(K_ref).max())
    assert np.allclose(dz.lqr.P, P_ref, rtol=1e-8, atol=1e-8 * np.abs(P_ref).max())


def test_weights_are_the_paper_cost(paper_design: Design) -> None:
    # Q, N, R from J = E[z' Wq z + r u'u] on the five outputs of paper eq. 14
    sys = paper_design.model.forces
    idx = sys.output_index(["body_acc", "susp_front", "susp_rear", "tyre_front", "tyre_rear"])
    Cz, Dz = sys.C[idx], sys.D[idx]
    Wq = np.diag([8000.0, 100, 100, 10, 10])
    rng = np.random.default_rng(1)
    x, u = rng.standard_normal(10), rng.standard_normal(2)
    z = Cz @ x + Dz @ u
    d = paper_design.lqr
    assert x @ d.Q @ x + 2 * x @ d.N @ u + u @ d.R @ u == pytest.approx(z @ Wq @ z + 7.8e-4 * u @ u, rel=1e-12)


def test_riccati_residual_and_stability(paper_design: Design, car_design: Design) -> None:
    for dz in (paper_design, car_design):
        assert care_residual(dz.model.forces, dz.lqr) < 1e-10
        assert np.max(dz.lqr.poles.real) < 0
        assert np.allclose(dz.lqr.P, dz.lqr.P.T) and np.linalg.eigvalsh(dz.lqr.P).min() > -1e-9 * np.abs(dz.lqr.P).max()


def test_zero_force_weight_is_rejected(paper_design: Design) -> None:
    with pytest.raises(DesignError, match="positive definite"):
        lqr(paper_design.model.forces, {"body_acc": 8000.0}, 0.0)


def test_unstabilisable_mode_is_named() -> None:
    A = np.diag([-1.0, 0.5])
    B = np.array([[1.0], [0.0]])
    with pytest.raises(DesignError, match=r"mode slow at 0\.5"):
        check_stabilisable(A, B, ("fast", "slow"))
    sys = StateSpace(A=A, B=B, C=np.eye(2), D=np.zeros((2, 1)), states=("fast", "slow"), inputs=("u",), outputs=("a", "b"))
    with pytest.raises(DesignError, match="not stabilisable"):
        lqr(sys, {"a": 1.0, "b": 1.0}, 1.0)


def test_stabilisability_check_is_not_fooled_by_a_badly_scaled_block() -> None:
    # a damped controllable mode beside a stable, uncontrollable block with huge entries (like a companion-form
    # Pade delay): the stable modes need no actuator, whatever the scale of the rest of A
    from ridelab.control.lq import check_stabilisable
    from ridelab.errors import DesignError

    A = np.zeros((4, 4))
    A[:2, :2] = [[-13.85, 55.7], [-55.7, -13.85]]
    A[2:, 2:] = [[-2e11, 1e11], [0.0, -2e11]]
    B = np.array([[1.0], [0.3], [0.0], [0.0]])
    check_stabilisable(A, B, ("a", "b", "c", "d"))
    A[3, 3] = 1e-3  # an unstable mode the actuator cannot reach is still refused
    with pytest.raises(DesignError, match="not stabilisable"):
        check_stabilisable(A, B, ("a", "b", "c", "d"))
