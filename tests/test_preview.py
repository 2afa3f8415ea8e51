"""Wheelbase-preview LQG (docs/reference/scenario.md kind ``preview_lqg``): the delay model, the design, its measured
gain on the rear
axle, its margins and robustness report."""

from __future__ import annotations

import numpy as np
import pytest

from ridelab.control.exact import exact_change_pct, exact_loop_rms
from ridelab.control.scenario import design
from ridelab.errors import ScenarioError
from ridelab.models.design import pade_delay, preview_order_for
from ridelab.pipeline import run
from ridelab.scenario.files import parse_scenario
from ridelab.studies.robustness import robustness_document, sweep

BASE = {"simulation": {"duration": 4.0, "discard": 1.0}, "validation": {"runs": 4, "duration": 1.0}}


def _freq(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.array([(C @ np.linalg.solve(1j * wk * np.eye(A.shape[0]) - A, B))[0, 0] + D[0, 0] for wk in w])


def test_pade_delay_closed_form_all_pass_and_accuracy() -> None:
    tau = 0.456
    w = 2 * np.pi * np.geomspace(0.05, 40.0, 60)
    # (1, 1): (1 - s tau/2)/(1 + s tau/2), closed form
    np.testing.assert_allclose(_freq(*pade_delay(tau, 1), w), (1 - 1j * w * tau / 2) / (1 + 1j * w * tau / 2), rtol=1e-12)
    for N in (2, 5, 12, 22, 40):
        H = _freq(*pade_delay(tau, N), w)
        np.testing.assert_allclose(np.abs(H), 1.0, rtol=1e-8)  # all-pass: the road's PSD is kept
        ok = w * tau <= 1.7 * N - 3
        assert np.abs(H[ok] - np.exp(-1j * w[ok] * tau)).max() < 1e-2, N
    assert preview_order_for(tau) == 22  # follows the paper's wheelbase delay to 12 Hz


def _scenario(**prev: object) -> dict[str, object]:
    return {**BASE, "simulation": {**BASE["simulation"], "controllers": ["passive", "lqg", "prev"]},
            "controller": {"prev": {"kind": "preview_lqg", **prev}}}  # fmt: skip


def test_preview_of_order_zero_is_plain_lqg() -> None:
    d = design(parse_scenario(_scenario(preview_order=0)))
    lqg, prev = d.controllers["lqg"], d.controllers["prev"]
    assert prev.states == lqg.states
    np.testing.assert_allclose(prev.K, lqg.K, rtol=1e-12)
    assert prev.kalman is not None and lqg.kalman is not None
    np.testing.assert_allclose(prev.kalman.L, lqg.kalman.L, rtol=1e-9, atol=1e-12)
    a, b = exact_loop_rms(d, prev), exact_loop_rms(d, lqg)
    for s in d.signals:
        assert a[s] == pytest.approx(b[s], rel=1e-9)


def test_preview_lqg_beats_lqg_on_the_rear_axle_of_the_paper_scenario() -> None:
    d = design(parse_scenario(_scenario()))
    lqg, prev = exact_change_pct(d, d.controllers["lqg"]), exact_change_pct(d, d.controllers["prev"])
    # measured (exact statistics of both sampled loops on the delayed-road truth): the rear axle's suspension
    # deflection and tyre load go from worse than passive to better, the body no worse
    assert prev["susp_rear"] < lqg["susp_rear"] - 8.0 and prev["susp_rear"] < 0
    assert prev["tyre_rear"] < lqg["tyre_rear"] - 8.0
    assert prev["body_acc"] < lqg["body_acc"]
    w, r = d.weights(d.scenario.lqr), d.scenario.lqr.force

    def cost(c: str) -> float:  # the LQ cost on the truth (both designs minimise it on their own models)
        x = exact_loop_rms(d, d.controllers[c])
        return sum(w[k] * x[k] ** 2 for k in w) + r * sum(x[f] ** 2 for f in ("force_front", "force_rear"))

    assert cost("prev") < 0.9 * cost("lqg")
    facts = d.controllers["prev"].facts["preview"]
    assert facts["pade_order"] == 22 and facts["delay_s"] == pytest.approx(d.delay)


def test_preview_gain_is_confirmed_by_simulation_on_the_same_road() -> None:
    sc = parse_scenario({**_scenario(), "simulation": {"duration": 32.0, "discard": 2.0, "controllers": ["passive", "lqg",
                         "prev"]}, "validation": {"enabled": False}})  # fmt: skip
    res = run(sc)
    m = res.metrics["controllers"]
    for s in ("susp_rear", "tyre_rear"):
        sim = m["prev"]["rms"][s] / m["lqg"]["rms"][s]
        ex = m["prev"]["rms_exact"][s] / m["lqg"]["rms_exact"][s]
        # the same road and noise under both: their ratio's sampling error is far below the ~10 % gain
        assert sim < 0.95 and abs(sim - ex) < 0.03, (s, sim, ex)
    est = m["prev"]["estimation"]["rms_error"]
    assert "qf" in est and not any("pade" in k for k in est)  # no truth for the delay states: not compared


def test_preview_with_recovery_keeps_the_rear_gain_and_gets_a_margin() -> None:
    sc = parse_scenario({**_scenario(ltr="auto", disk_margin=0.5)})
    d = design(sc)
    ctrl = d.controllers["prev"]
    assert ctrl.facts["ltr"]["disk_margin"] >= 0.5
    ch = exact_change_pct(d, ctrl)
    assert ch["susp_rear"] < 0 and ch["tyre_rear"] < exact_change_pct(d, d.controllers["lqg"])["tyre_rear"] - 8.0
    doc = robustness_document(sweep(d, n_points=3, controllers=[ctrl]), {}, d.vehicle.comfort["vertical"])
    assert doc["worst_case"]["prev"]["stable_everywhere"]


def test_preview_on_the_full_car_follows_each_side_and_the_quarter_car_has_none() -> None:
    full = design(parse_scenario({**_scenario(), "vehicle": {"model": "full"}}))
    prev = full.controllers["prev"]
    assert prev.model is not None and {"qfl", "qfr"} <= set(prev.model.sys.states)
    assert any(s.startswith("qrl_pade") for s in prev.states) and any(s.startswith("qrr_pade") for s in prev.states)
    fc, lc = exact_change_pct(full, prev), exact_change_pct(full, full.controllers["lqg"])
    assert fc["susp_rear_left"] < lc["susp_rear_left"] and fc["tyre_rear_right"] < lc["tyre_rear_right"]
    quarter = design(parse_scenario({**_scenario(), "vehicle": {"model": "quarter"}}))
    np.testing.assert_allclose(quarter.controllers["prev"].K, quarter.controllers["lqg"].K, rtol=1e-12)


def test_preview_keys_are_checked() -> None:
    for table, key in (({"kind": "lqg", "preview_order": 3}, "controller.x.preview_order"),
                       ({"kind": "preview_lqg", "preview_order": -1}, "controller.x.preview_order")):  # fmt: skip
        with pytest.raises(ScenarioError) as exc:
            parse_scenario({"simulation": {"controllers": ["passive", "x"]}, "controller": {"x": table}})
        assert exc.value.key == key
