"""Half-car model (docs/explanation/vehicles.md): closed-form frequencies, statics, names, discretisation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.models.halfcar import (
    INPUTS,
    OUTPUTS,
    PAPER_OUTPUTS,
    SPECIAL_VEHICLE,
    STATES,
    HalfCarParams,
    half_car,
    modal_frequencies,
)
from ridelab.models.statespace import StateSpace, select, van_loan, zoh


def _quarter_car_hz(ms: float, mu: float, ks: float, kt: float) -> tuple[float, float]:
    # undamped 2-DOF quarter car: ms mu w^4 - (ms (ks + kt) + mu ks) w^2 + ks kt = 0
    a, b, c = ms * mu, -(ms * (ks + kt) + mu * ks), ks * kt
    w2 = np.sort(np.roots([a, b, c]).real)
    return tuple(float(np.sqrt(x) / (2 * np.pi)) for x in w2)  # type: ignore[return-value]


def _decoupled(damping: float = 0.0) -> HalfCarParams:
    # J = ms lf lr: the body's dynamic index is 1, front and rear decouple into
    # two quarter cars with sprung masses ms lr/L and ms lf/L.
    p = SPECIAL_VEHICLE
    return dataclasses.replace(
        p,
        pitch_inertia=p.sprung_mass * p.cg_to_front * p.cg_to_rear,
        damper_front=damping,
        damper_rear=damping,
    )


def test_natural_frequencies_equal_quarter_car_closed_form() -> None:
    p = _decoupled()
    L = p.wheelbase
    f_front = _quarter_car_hz(p.sprung_mass * p.cg_to_rear / L, p.unsprung_mass_front, p.spring_front, p.tyre_front)
    f_rear = _quarter_car_hz(p.sprung_mass * p.cg_to_front / L, p.unsprung_mass_rear, p.spring_rear, p.tyre_rear)
    expected = np.sort([*f_front, *f_rear])
    # undamped A: eigenvalues +-j w
    lam = np.linalg.eigvals(half_car(p).A)
    assert np.allclose(np.abs(lam.real), 0, atol=1e-9)
    got = np.sort(np.abs(lam.imag) / (2 * np.pi))[::2]
    assert np.allclose(got, expected, rtol=1e-10)
    assert np.allclose(np.sort(list(modal_frequencies(p).values())), expected, rtol=1e-10)


def test_damped_eigenvalues_equal_quarter_car_characteristic_polynomial() -> None:
    p = _decoupled(damping=6e3)
    ms, mu, ks, kt, cs = p.sprung_mass * p.cg_to_rear / p.wheelbase, p.unsprung_mass_front, p.spring_front, p.tyre_front, 6e3
    # det of [[ms s^2 + cs s + ks, -(cs s + ks)], [-(cs s + ks), mu s^2 + cs s + ks + kt]]
    poly = np.polysub(np.polymul([ms, cs, ks], [mu, cs, ks + kt]), np.polymul([cs, ks], [cs, ks]))
    front = np.roots(poly)
    lam = np.linalg.eigvals(half_car(p).A)
    for r in front:
        assert np.min(np.abs(lam - r)) < 1e-8 * abs(r)


def test_special_vehicle_frequencies_as_spec() -> None:
    f = modal_frequencies(SPECIAL_VEHICLE)
    assert f["bounce"] == pytest.approx(1.3, abs=0.05)
    assert f["pitch"] == pytest.approx(1.8, abs=0.05)
    assert 7.5 < f["wheel_hop_rear"] < 9.5 and 7.5 < f["wheel_hop_front"] < 9.5


def test_passive_stable() -> None:
    assert np.linalg.eigvals(half_car(SPECIAL_VEHICLE).A).real.max() < 0


def test_statics_sign_conventions() -> None:
    p = SPECIAL_VEHICLE
    sys = half_car(p)
    # constant road height h under both wheels: everything rises by h, no pitch
    h = 0.05
    x = -np.linalg.solve(sys.A, sys.B @ np.array([0, 0, h, h]))
    assert np.allclose(x[:4], [h, h, h, 0.0], atol=1e-12)
    # constant front force F (pushes body up, wheel down): hand-derived statics
    F = 1000.0
    x = -np.linalg.solve(sys.A, sys.B @ np.array([F, 0, 0, 0]))
    L = p.wheelbase
    assert x[0] == pytest.approx(0.0, abs=1e-12)  # tyre carries no extra load
    assert x[2] == pytest.approx(p.cg_to_rear * F / (p.spring_front * L))
    assert x[3] == pytest.approx(-F / (p.spring_front * L))  # nose up = negative phi
    y = sys.C @ x + sys.D @ np.array([F, 0, 0, 0])
    assert y[OUTPUTS.index("susp_front")] == pytest.approx(F / p.spring_front)  # zsf - zuf > 0


def test_output_rows_consistent() -> None:
    p = SPECIAL_VEHICLE
    sys = half_car(p)
    rng = np.random.default_rng(0)
    x, u = rng.standard_normal(8), rng.standard_normal(4)
    y = dict(zip(sys.outputs, sys.C @ x + sys.D @ u, strict=True))
    dx = sys.A @ x + sys.B @ u
    assert y["body_acc"] == pytest.approx(dx[6]) and y["pitch_acc"] == pytest.approx(dx[7])
    assert y["wheel_acc_front"] == pytest.approx(dx[4]) and y["wheel_acc_rear"] == pytest.approx(dx[5])
    assert y["body_acc_front"] == pytest.approx(dx[6] - p.cg_to_front * dx[7])
    assert y["body_acc_rear"] == pytest.approx(dx[6] + p.cg_to_rear * dx[7])
    assert y["susp_front"] == pytest.approx(x[2] - p.cg_to_front * x[3] - x[0])
    assert y["tyre_rear"] == pytest.approx(x[1] - u[3])
    assert y["force_rear"] == pytest.approx(u[1])
    paper = select(sys, inputs=INPUTS[2:], outputs=PAPER_OUTPUTS)
    assert paper.outputs == PAPER_OUTPUTS and paper.states == STATES and paper.C.shape == (8, 8)


def test_statespace_is_immutable_and_named() -> None:
    sys = half_car(SPECIAL_VEHICLE)
    with pytest.raises(ValueError):
        sys.A[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        sys.states = ()  # type: ignore[misc]
    with pytest.raises(KeyError, match="unknown output"):
        sys.output_index(["nope"])
    with pytest.raises(ValueError, match="duplicate"):
        StateSpace(
            A=np.eye(2), B=np.ones((2, 1)), C=np.eye(2), D=np.zeros((2, 1)), states=("a", "a"), inputs=("u",), outputs=("y", "z")
        )
    with pytest.raises(ValueError, match="must be finite and > 0"):
        dataclasses.replace(SPECIAL_VEHICLE, sprung_mass=-1.0)


def test_zoh_and_van_loan_scalar_closed_form() -> None:
    a, b, q, dt = 3.0, 2.0, 0.7, 0.01
    Ad, Bd = zoh(np.array([[-a]]), np.array([[b]]), dt)
    assert Ad[0, 0] == pytest.approx(np.exp(-a * dt), rel=1e-14)
    assert Bd[0, 0] == pytest.approx(b * (1 - np.exp(-a * dt)) / a, rel=1e-12)
    Ad2, Qd = van_loan(np.array([[-a]]), np.array([[q]]), dt)
    assert Ad2[0, 0] == pytest.approx(np.exp(-a * dt), rel=1e-12)
    assert Qd[0, 0] == pytest.approx(q * (1 - np.exp(-2 * a * dt)) / (2 * a), rel=1e-10)


def test_zoh_matches_scipy_cont2discrete() -> None:
    sys = half_car(SPECIAL_VEHICLE)
    Ad, Bd = zoh(sys.A, sys.B, 1e-3)
    ref = ss.cont2discrete((sys.A, sys.B, sys.C, sys.D), 1e-3, method="zoh")
    assert np.allclose(Ad, ref[0], rtol=1e-12, atol=1e-14)
    assert np.allclose(Bd, ref[1], rtol=1e-10, atol=1e-16)


def test_input_roles_are_checked_and_kept_by_select() -> None:
    # a model names which inputs are actuator forces and which road heights (issue 9: the rest of ridelab picks them
    # by role, not by the half car's names)
    v = half_car(SPECIAL_VEHICLE)
    assert v.forces == ("force_front", "force_rear") and v.roads == ("road_front", "road_rear")
    s = select(v, inputs=["road_rear", "force_front"])
    assert s.forces == ("force_front",) and s.roads == ("road_rear",)
    base = {"A": v.A, "B": v.B, "C": v.C, "D": v.D, "states": v.states, "inputs": v.inputs, "outputs": v.outputs}
    with pytest.raises(ValueError, match="must be distinct inputs"):
        StateSpace(**base, forces=("force_front", "nope"))
    with pytest.raises(ValueError, match="both a force and a road"):
        StateSpace(**base, forces=("force_front",), roads=("force_front",))


def test_no_module_outside_models_names_the_half_cars_inputs() -> None:
    # the source itself: every module outside ridelab.models picks a vehicle's inputs by role and takes its
    # performance outputs, sensors, reported signals, accelerations, static loads and modes from its Vehicle (and
    # the scenario defaults of a model from ridelab.models.registry): none names a half-car signal, state or module
    import re
    from pathlib import Path

    import ridelab

    half_car_names = (
        r"\b(FORCES|ROADS|PERFORMANCE|SENSORS|ACCELERATIONS|RMS_SIGNALS|CHANGE_SIGNALS|PAPER_CHANGE_PCT|HalfCarParams"
        r"|half_car|halfcar|susp_front|susp_rear|tyre_front|tyre_rear|force_front|force_rear|wheel_acc_front|qf|qr|zuf"
        r"|zur|dzuf|dzur)\b"
    )
    # nor does any look a vehicle's signal up by its name (the Vehicle says which is its comfort axis, its corners'
    # signals, its performance outputs), nor name a vehicle's parameter (the registry holds the sweep groups and which
    # parameters may be zero); a signal name may stand as a command-line choice (tune --comfort body_acc)
    lookup = (r"""(\[\s*|\.get\(\s*)["'](body_acc|pitch_acc|roll_acc|body_acc_\w+|wheel_acc(_\w+)?"""
              r"""|susp(_(front|rear)\w*)?|tyre(_(front|rear)\w*)?)["']""")
    parameters = (r"\b(pitch_inertia|roll_inertia|anti_roll\w*|sprung_mass|unsprung_mass\w*|cg_to_\w+"
                  r"|(spring|damper)_(front|rear)\w*)\b")
    for path in Path(ridelab.__file__).parent.glob("*.py"):
        text = _code_only(path.read_text(encoding="utf-8"))  # (the docs may speak of the half car's front and rear)
        assert not re.search(half_car_names, text), (path.name, re.search(half_car_names, text))
        assert "modal_frequencies(" not in text and "static_tyre_loads(" not in text, path.name
        assert not re.search(lookup, text), (path.name, re.search(lookup, text))
        assert not re.search(parameters, text), (path.name, re.search(parameters, text))


def _code_only(source: str) -> str:
    """A module's code without its comments and docstrings."""
    import ast

    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            body.pop(0)
    return ast.unparse(tree)


def _tf(sys: StateSpace, outputs: list[str], inp: str, w: np.ndarray) -> np.ndarray:
    """Transfer from one input to the named outputs at s = j w, shape (n_w, n_outputs)."""
    iy, iu = sys.output_index(outputs), sys.input_index([inp])[0]
    n = sys.A.shape[0]
    rhs = np.broadcast_to(sys.B[:, iu, None], (w.size, n, 1))
    X = np.linalg.solve(1j * w[:, None, None] * np.eye(n)[None] - sys.A[None], rhs)[:, :, 0]
    return X @ sys.C[iy].T + sys.D[iy, iu][None]


def test_quarter_car_modes_closed_form() -> None:
    # the closed form of modal_frequencies against the undamped system's eigenvalues (+- j w)
    from ridelab.models.quartercar import PRESETS, modal_frequencies, quarter_car

    for p in PRESETS.values():
        undamped = quarter_car(dataclasses.replace(p, damper=0.0))
        w = np.sort(np.abs(np.linalg.eigvals(undamped.A).imag))[::2] / (2 * np.pi)
        f = modal_frequencies(p)
        assert [f["bounce"], f["wheel_hop"]] == pytest.approx(list(w), rel=1e-10)
        # the classic estimates: bounce ~ sqrt(k_ride/ms)/2pi with k_ride = ks kt/(ks + kt), hop ~ sqrt((ks+kt)/mu)/2pi
        k_ride = p.spring * p.tyre / (p.spring + p.tyre)
        assert f["bounce"] == pytest.approx(np.sqrt(k_ride / p.sprung_mass) / (2 * np.pi), rel=0.05)
        assert f["wheel_hop"] == pytest.approx(np.sqrt((p.spring + p.tyre) / p.unsprung_mass) / (2 * np.pi), rel=0.05)


def test_decoupled_half_car_is_two_quarter_cars() -> None:
    # with J = ms lf lr the body points over the axles are independent: each half of the half car is a quarter car
    # carrying its static share of the body (issue 9 invariant), for the road and the actuator inputs alike
    from ridelab.models.quartercar import front_corner, quarter_car, rear_corner

    p = SPECIAL_VEHICLE
    half = half_car(dataclasses.replace(p, pitch_inertia=p.sprung_mass * p.cg_to_front * p.cg_to_rear))
    w = 2 * np.pi * np.geomspace(0.1, 50.0, 40)
    q_out = ["body_acc", "wheel_acc", "susp", "tyre"]
    for side, qp, other in (("front", front_corner(p), "rear"), ("rear", rear_corner(p), "front")):
        h_out = [f"body_acc_{side}", f"wheel_acc_{side}", f"susp_{side}", f"tyre_{side}"]
        q = quarter_car(qp)
        for h_in, q_in in ((f"road_{side}", "road"), (f"force_{side}", "force")):
            H, Q = _tf(half, h_out, h_in, w), _tf(q, q_out, q_in, w)
            assert np.allclose(H, Q, rtol=1e-9, atol=1e-12 * np.abs(Q).max())
            cross = _tf(half, [f"body_acc_{other}", f"susp_{other}", f"tyre_{other}"], h_in, w)
            assert np.abs(cross).max() <= 1e-9 * np.abs(H).max()


def test_quarter_car_vehicle() -> None:
    from ridelab.models.quartercar import PRESETS, vehicle

    car = vehicle(PRESETS["special-vehicle"])
    (corner,) = car.corners
    p = PRESETS["special-vehicle"]
    assert corner.static_load == pytest.approx((p.sprung_mass + p.unsprung_mass) * 9.80665)
    assert car.system.forces == ("force",) and car.system.roads == ("road",) and car.length == 0.0
    # the half car's front station: the same bounce and wheel-hop estimate as its decoupled half car
    assert set(car.modes_hz) == {"bounce", "wheel_hop"}
