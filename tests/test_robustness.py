"""Robustness: margins against closed forms and eigenvalues, sweep, perturbed-truth loops."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.signal as ss

from ridelab.control.analysis import loop_system
from ridelab.control.exact import exact_change_pct
from ridelab.control.margins import disk, margins, siso_margins
from ridelab.control.scenario import Design, design
from ridelab.models import halfcar
from ridelab.models.halfcar import RMS_SIGNALS, half_car
from ridelab.models.nonlinear import nonlinear_plant
from ridelab.models.statespace import StateSpace
from ridelab.roads.inputs import iso_wheel_inputs
from ridelab.simulation.arrays import static_state
from ridelab.simulation.loop import simulate_plant
from ridelab.studies.robustness import sweep


def test_siso_margins_closed_form() -> None:
    # L(jw) = 2/(jw + 1)^3: phase crossover at w = sqrt(3), |L| = 1/4 -> GM = 12.04 dB;
    # gain crossover at w^2 = 2^(2/3) - 1 -> PM = 180 - 3 atan(w) = 67.5 deg
    w = np.geomspace(1e-3, 1e3, 200_000)
    gm, pm = siso_margins(2.0 / (1j * w + 1.0) ** 3)
    assert gm == pytest.approx(20 * np.log10(4.0), abs=1e-3)
    wc = np.sqrt(2 ** (2 / 3) - 1)
    assert pm == pytest.approx(180 - 3 * np.degrees(np.arctan(wc)), abs=1e-3)


def test_disk_margin_formulas() -> None:
    d = disk(1.0)
    assert d["gain_range"] == pytest.approx([1 / 3, 3.0]) and d["phase_deg"] == pytest.approx(np.degrees(2 * np.arctan(0.5)))


def _gain_perturbed(v: StateSpace, g: float) -> StateSpace:
    B, D = v.B.copy(), v.D.copy()
    B[:, :2] *= g
    D[:, :2] *= g
    return StateSpace(A=v.A, B=B, C=v.C, D=D, states=v.states, inputs=v.inputs, outputs=v.outputs, forces=v.forces,
                      roads=v.roads)  # fmt: skip


def _rho(v: StateSpace, d: Design, c: str) -> float:
    return float(np.abs(np.linalg.eigvals(loop_system(v, d.controllers[c], 1e-3, RMS_SIGNALS).A)).max())


@pytest.mark.parametrize("controller", ["lqr", "lqg"])
def test_disk_margin_agrees_with_closed_loop_eigenvalues(paper_design: Design, controller: str) -> None:
    d = paper_design
    m = margins(d.system, d.controllers[controller], d.dt)
    lo, hi = m["disk_margin"]["gain_range"]
    # the disk margin guarantees stability for a common actuator gain inside the range
    for g in (lo + 0.02 * (1 - lo), 1.0, min(hi - 0.02 * (hi - 1), 10.0)):
        assert _rho(_gain_perturbed(d.system, g), d, controller) < 1.0, g
    # the structured value never exceeds the unstructured bound's 1/sigma_max
    assert m["disk_margin"]["alpha"] >= m["disk_margin"]["alpha_unstructured"]
    if controller == "lqr":
        assert m["disk_margin"]["alpha"] > 0.5  # the sampled LQR keeps a healthy margin
        assert m["disk_margin"]["alpha_unstructured"] == pytest.approx(0.754, abs=2e-3)
    else:
        # LQG on weakly observable heights has almost none (Doyle 1978): 1 % more gain destabilises it;
        # the figures: multiloop 0.0072-0.0075, front-loop phase margin 0.86 deg
        assert m["disk_margin"]["alpha"] < 0.05
        assert m["disk_margin"]["alpha"] == pytest.approx(0.0074, abs=3e-4)
        assert m["disk_margin"]["alpha_unstructured"] == pytest.approx(0.0072, abs=1e-4)
        assert m["loop_at_a_time"]["force_front"]["phase_margin_deg"] == pytest.approx(0.86, abs=0.03)
        assert _rho(_gain_perturbed(d.system, 1.01), d, "lqg") > 1.0


def test_sweep_points_and_nominal(paper_design: Design) -> None:
    pts = sweep(paper_design, n_points=3, controllers=[paper_design.controllers[c] for c in ("lqr", "lqg")])
    assert {p.parameter for p in pts} == {"sprung_mass", "pitch_inertia", "spring", "damper", "tyre"}
    nominal = [p for p in pts if p.factor == pytest.approx(1.0)]
    for p in nominal:
        exact = exact_change_pct(paper_design, paper_design.controllers["lqg"])["body_acc"]
        assert p.change_pct["lqg"]["body_acc"] == pytest.approx(exact, abs=1e-9)
        assert p.stable
    for p in pts:
        assert p.stable == all(r < 1 for r in p.spectral_radius.values())
        assert p.spectral_radius["lqr"] < 1  # LQR is stable over the whole sweep
        if p.spectral_radius["lqg"] >= 1:
            assert p.change_pct["lqg"]["body_acc"] is None
    # the documented claim (docs/explanation/results.md): the paper's LQG loses stability on the softer springs
    soft = [p for p in pts if p.parameter == "spring" and p.factor < 1]
    assert soft and all(not p.stable for p in soft)


def test_perturbed_truth_loop_matches_the_simulated_loop(paper_design: Design) -> None:
    # heavier body: the truth's accelerometer force feed-through differs from the filter's (held road: the
    # loop is then driven by the road samples alone, which dlsim can replay)
    d = paper_design
    p = dataclasses.replace(d.params, sprung_mass=1.2 * d.params.sprung_mass)
    car = halfcar.vehicle(p)
    v = car.system
    n = 3000
    road = iso_wheel_inputs(d.road, d.speed, p.wheelbase, 1e-3, n, np.random.default_rng(2))
    plant = nonlinear_plant(car, 1e-3, lift_off=False, substeps=1)
    lqg = d.controllers["lqg"]
    sim = simulate_plant(plant, road, 1e-3, [lqg], None, None, RMS_SIGNALS, 0)["lqg"][0]
    loop = loop_system(v, lqg, 1e-3, RMS_SIGNALS, "held")
    x0 = np.zeros(loop.A.shape[0])
    x0[:8] = static_state(v, road.r[0])
    sysd = ss.dlti(loop.A, loop.Bq, loop.C, loop.Dq, dt=1e-3)
    _, y, _ = ss.dlsim(sysd, road.r, x0=x0)
    for j, s in enumerate(RMS_SIGNALS):
        assert np.allclose(sim.signals[s], y[:, j], rtol=1e-7, atol=1e-9 * max(1.0, np.abs(y[:, j]).max())), s


def test_robustness_cli(tmp_path: Path) -> None:
    import json

    from typer.testing import CliRunner

    from ridelab.cli import app

    res = CliRunner().invoke(app, ["robustness", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert "disk" in res.stdout
    # one verdict line per controller; the paper's LQG is not stable over the sweep, its recovered version is
    assert "lqg: UNSTABLE at spring x0.80, spring x0.90" in res.stdout
    assert "lqg_robust: stable over the whole sweep" in res.stdout
    assert "lqr: stable over the whole sweep" in res.stdout
    text = (tmp_path / "r" / "robustness.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    doc = json.loads(text)
    assert set(doc) >= {"sweep", "margins", "all_stable", "worst_case"} and len(doc["sweep"]) == 25
    assert set(doc["margins"]) == {"lqr", "lqg", "lqg_robust"}
    assert doc["worst_case"]["lqg_robust"]["stable_everywhere"] and not doc["worst_case"]["lqg"]["stable_everywhere"]
    # LQR has no gain crossover on one loop: an infinite margin is null with a flag, never Infinity
    lat = doc["margins"]["lqr"]["loop_at_a_time"]
    assert any(m["phase_margin_deg"] is None and m["phase_margin_deg_infinite"] for m in lat.values())
    assert (tmp_path / "r" / "fig_robustness.png").stat().st_size > 10_000


@pytest.mark.parametrize("factor", [0.7, 0.75, 1.3])
def test_springs_beyond_the_sweep(paper_design: Design, factor: float) -> None:
    # the independent derivation: the paper's LQG is unstable for springs 0.7-0.9x, the
    # recovered one stable over 0.7-1.3x (the sweep itself spans 0.8-1.2x)
    d = paper_design
    p = dataclasses.replace(d.params, spring_front=d.params.spring_front * factor, spring_rear=d.params.spring_rear * factor)
    v = half_car(p)
    assert _rho(v, d, "lqg_robust") < 1.0
    assert (_rho(v, d, "lqg") > 1.0) == (factor < 1.0)


def test_the_full_cars_preview_mpc_is_robust_by_default() -> None:
    # issue 30, measured on the full car: the wheelbase-preview MPC, recovered by default, has a multiloop disk margin
    # of at least 0.5 and is stable over the whole parameter sweep, within 2 pp of the plain design's body
    # acceleration at nominal; the plain one (ltr = 0) is fragile (0.0088) and unstable at springs x0.8 and x0.9
    from ridelab.control.margins import disk_margin
    from ridelab.scenario.files import parse_scenario
    from ridelab.studies.robustness import report

    sc = parse_scenario({"vehicle": {"model": "full"}, "simulation": {"controllers": ["passive", "wb", "wb_plain"]},
                         "controller": {"wb": {"kind": "mpc", "preview": "wheelbase"},
                                        "wb_plain": {"kind": "mpc", "preview": "wheelbase", "ltr": 0}}})  # fmt: skip
    d = design(sc)
    wb, plain = d.controllers["wb"], d.controllers["wb_plain"]
    assert disk_margin(d.truth, wb, d.dt) >= 0.5 and disk_margin(d.truth, plain, d.dt) < 0.3
    worst = report(d).document["worst_case"]
    assert worst["wb"]["stable_everywhere"] and not worst["wb_plain"]["stable_everywhere"]
    assert "spring x0.80" in worst["wb_plain"]["unstable_at"]
    ch, ch0 = exact_change_pct(d, wb)["body_acc"], exact_change_pct(d, plain)["body_acc"]
    assert ch < 0 and abs(ch - ch0) <= 2.0, (ch, ch0)


def test_the_recommended_look_ahead_mpc_is_robust_on_the_paper_scenario() -> None:
    # the README's recommended predictive controller: a 0.3 s horizon (20 free moves), a look-ahead sensor 5 m ahead,
    # recovered by default - measured: exact body acceleration -48.13 % (the plain design -48.12 %), multiloop disk
    # margin 0.518 against 0.079, stable over the whole sweep where the plain one is unstable at springs x0.8, x0.9, x1.2
    from ridelab.control.exact import exact_change_pct
    from ridelab.control.margins import disk_margin
    from ridelab.scenario.files import parse_scenario
    from ridelab.studies.robustness import report

    la = {"kind": "mpc", "horizon_s": 0.3, "preview": "lookahead", "preview_distance": 5.0}
    d = design(parse_scenario({"simulation": {"controllers": ["passive", "la", "la_plain"]},
                               "controller": {"la": la, "la_plain": {**la, "ltr": 0}}}))  # fmt: skip
    rec, plain = d.controllers["la"], d.controllers["la_plain"]
    assert rec.mpc is not None and rec.mpc.blocked and len(rec.mpc.knots) == 20
    assert disk_margin(d.truth, rec, d.dt) >= 0.5 and disk_margin(d.truth, plain, d.dt) < 0.1
    worst = report(d).document["worst_case"]
    assert worst["la"]["stable_everywhere"] and not worst["la_plain"]["stable_everywhere"]
    ch, ch0 = exact_change_pct(d, rec)["body_acc"], exact_change_pct(d, plain)["body_acc"]
    assert ch == pytest.approx(-48.1, abs=0.1) and abs(ch - ch0) <= 2.0
