"""Weight tuning by exact statistics (issue 8): the Pareto front, its constraints, its verdict, the CLI."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app
from ridelab.control.exact import exact_change_pct
from ridelab.control.lq import lqr
from ridelab.control.scenario import Design, design
from ridelab.errors import ScenarioError
from ridelab.models.halfcar import PERFORMANCE
from ridelab.scenario.files import load_scenario, parse_scenario
from ridelab.studies.tuning import TuningResult, non_dominated, tune


@pytest.fixture(scope="module")
def wide(paper_design: Design) -> TuningResult:
    """One wide search of the paper's weights, shared by the tests below."""
    return tune(paper_design, "lqg", n_points=300, max_dlc=1.0)


def test_non_dominated_closed_form() -> None:
    F = np.array([[1, 5, 1], [2, 2, 2], [3, 1, 3], [3, 3, 3], [1, 5, 1], [0.5, 6, 2]])
    # row 3 is dominated by row 1; rows 0 and 4 are equal (neither dominates the other)
    assert non_dominated(F).tolist() == [0, 1, 2, 4, 5]


def test_front_of_the_paper_scenario(paper_design: Design, wide: TuningResult) -> None:
    d = paper_design
    res = wide
    # the reference is the scenario's own LQG, evaluated exactly
    assert res.reference.change_pct["body_acc"] == pytest.approx(exact_change_pct(d, d.controllers["lqg"])["body_acc"], abs=1e-9)
    assert res.passive.change_pct["body_acc"] == 0.0 and res.passive.dlc == pytest.approx(0.709, abs=0.002)
    feasible = [p for p in res.points if p.feasible]
    F = np.array([p.objectives() for p in feasible])
    for i in res.front:
        f = np.array(res.points[i].objectives())
        assert not np.any(np.all(F <= f, axis=1) & np.any(F < f, axis=1))  # nothing feasible dominates a front point
    assert [res.points[i].body_acc for i in res.front] == sorted(res.points[i].body_acc for i in res.front)
    assert res.evaluations_per_s > 20  # exact statistics, no simulation
    # with the default DLC limit of 1/3 nothing on this class-E road qualifies, and the verdict says so with numbers
    strict = tune(d, "lqg", n_points=16)
    assert strict.front == [] and "smallest DLC reached is" in strict.verdict() and "passive 0.709" in strict.verdict()


def test_the_weights_move_along_one_trade_off_curve(wide: TuningResult) -> None:
    # the suspension's invariant (Hedrick & Butsuen 1990): however q1..q5 and r are chosen, comfort and tyre load
    # trade along one curve, so even a badly weighted scenario is not beaten at equal travel and tyre load;
    # it sits elsewhere on the curve. Along the front, less body acceleration costs more tyre load.
    res = wide
    f = [res.points[i] for i in res.front]
    assert len(f) > 0.5 * len(res.points)  # nearly every design is non-dominated: the set is a curve
    dlc = np.array([p.dlc for p in f])  # front sorted by comfort (most comfortable first): DLC falls
    assert np.all(np.diff(dlc) <= 1e-3) and dlc[0] > dlc[-1] + 0.1
    bad = design(parse_scenario({"lqr": {"body_acc": 80.0}, "simulation": {"controllers": ["passive", "lqr"]}}))
    assert tune(bad, "lqr", n_points=32, max_dlc=1.0).best is None


def test_beating_picks_the_most_comfortable_dominating_front_design() -> None:
    from ridelab.studies.tuning import TuningPoint, beating

    def pt(b: float, t: float, g: float) -> TuningPoint:
        return TuningPoint(lqr={}, body_acc=b, comfort=b, travel=t, dlc=g, change_pct={}, feasible=True)

    ref = pt(2.0, 0.08, 0.5)
    pts = [pt(1.5, 0.09, 0.4), pt(1.8, 0.08, 0.5), pt(1.9, 0.07, 0.45), pt(2.5, 0.05, 0.3)]
    assert beating(pts, [0, 1, 2, 3], ref) == 1  # 0 has more travel; 1 and 2 qualify, 1 is more comfortable
    assert beating(pts, [0, 3], ref) is None


def test_margin_constraint_is_checked_on_the_front(paper_design: Design) -> None:
    res = tune(paper_design, "lqg_robust", n_points=16, max_dlc=1.0, disk_margin=0.5)
    assert res.front and all((res.points[i].disk_margin or 0) >= 0.5 for i in res.front)
    none = tune(paper_design, "lqg", n_points=16, max_dlc=1.0, disk_margin=0.5)  # the paper's LQG never has one
    assert none.front == []


def test_tune_cli_writes_a_ready_scenario(tmp_path: Path) -> None:
    out = tmp_path / "t"
    res = CliRunner().invoke(app, ["tune", "--points", "32", "--max-dlc", "1.0", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "Pareto front" in res.stdout and "designs/s" in res.stdout
    doc = json.loads((out / "tune.json").read_text())
    conforms(doc, "tune")
    assert set(doc) >= {"constraints", "reference", "passive", "front", "best", "verdict"}
    tuned = load_scenario(out / "tuned.toml")  # a ready scenario file, with the chosen design's weights
    chosen = doc["best"] or doc["front"][0]
    assert {**tuned.lqr.weights(), "force": tuned.lqr.force} == pytest.approx(chosen["lqr"], rel=1e-12)
    assert tomllib.loads((out / "tuned.toml").read_text())["road"]["iso_class"] == "E"  # the rest of the scenario kept
    assert (out / "fig_tuning.png").stat().st_size > 10_000
    bad = CliRunner().invoke(app, ["tune", "--controller", "passive"])
    assert bad.exit_code == 2 and "--controller" in bad.stderr


def test_a_wide_run_on_the_paper_scenario(wide: TuningResult) -> None:
    # the documented figures (docs/explanation/results.md): none beats the paper's weights; the front goes beyond -60 %
    # at ~110 mm, DLC near 1
    res = wide
    assert res.best is None and "no front design beats" in res.verdict()
    top = res.points[res.front[0]]
    assert top.change_pct["body_acc"] < -60 and 0.09 < top.travel < 0.12 and 0.9 < top.dlc <= 1.0


def test_sensor_sets_ranked(paper_design: Design) -> None:
    from ridelab.studies.tuning import rank_sensors

    pool = ("body_acc", "pitch_acc", "susp_front", "susp_rear")
    ranked, rec = rank_sensors(paper_design, "lqg", candidates=pool)
    assert len(ranked) == 15  # every non-empty subset
    ch = [r.body_acc_change_pct for r in ranked if r.body_acc_change_pct is not None]
    assert ch == sorted(ch)
    # the paper's own four-of-six subset evaluates like the scenario's filter would with these sensors
    assert rec is not None and len(rec.sensors) <= len(ranked[0].sensors)
    assert rec.body_acc_change_pct is not None and rec.body_acc_change_pct <= ch[0] + 1.0
    # body acceleration alone already gives most of the comfort, with a usable margin (no deflection sensor)
    alone = next(r for r in ranked if r.sensors == ("body_acc",))
    assert alone.body_acc_change_pct is not None and alone.body_acc_change_pct < -35.0
    assert alone.disk_margin is not None and alone.disk_margin > 0.4
    # with a margin demand the recommendation honours it
    _, strict = rank_sensors(paper_design, "lqg", candidates=pool, min_margin=0.45)
    assert strict is not None and (strict.disk_margin or 0) >= 0.45


def test_tune_sensors_cli(tmp_path: Path) -> None:
    out = tmp_path / "s"
    sc = tmp_path / "s.toml"
    sc.write_text('[kalman]\nsensors = ["body_acc", "susp_front"]\n[simulation]\ncontrollers = ["passive", "lqg"]\n')
    res = CliRunner().invoke(
        app, ["tune", str(sc), "--sensors", "--pool", "body_acc,susp_front,wheel_acc_front", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "fewest sensors within 1 pp of the best" in res.stdout
    doc = json.loads((out / "sensors.json").read_text())
    assert len(doc["ranked"]) == 7 and doc["recommended"]["sensors"]
    bad = CliRunner().invoke(app, ["tune", "--sensors", "--pool", "gps"])
    assert bad.exit_code == 2 and bad.stderr.startswith("ridelab: error: --pool = 'gps'")


def test_tune_on_iso_a_w(paper_design: Design) -> None:
    # the ISO 2631-1 comfort objective: each point's a_w is the exact Wk-weighted RMS metrics.json reports, the front
    # is non-dominated in (a_w, travel, DLC) and sorted by a_w, and it is not the body-acceleration ranking
    from ridelab.control.exact import exact_statistics
    from ridelab.studies.tuning import iso_a_w

    d = paper_design
    res = tune(d, "lqg", n_points=24, max_dlc=1.0, comfort="a_w")
    assert res.comfort == "a_w" and res.as_dict()["comfort"] == "a_w"
    assert res.reference.comfort == pytest.approx(exact_statistics(d, d.controllers["lqg"])["a_w"], rel=1e-12)
    assert res.passive.comfort == pytest.approx(exact_statistics(d, d.controllers["passive"])["a_w"], rel=1e-12)
    assert res.reference.comfort < res.reference.body_acc  # Wk weighs the 4-8 Hz band, the RMS every frequency
    front = [res.points[i] for i in res.front]
    assert [p.comfort for p in front] == sorted(p.comfort for p in front)
    F = np.array([p.objectives() for p in front])
    assert len(non_dominated(F)) == len(front)
    p0 = res.points[0]
    K = lqr(d.model.forces, {k: p0.lqr[k] for k in PERFORMANCE}, p0.lqr["force"]).K
    assert p0.comfort == pytest.approx(iso_a_w(d, dataclasses.replace(d.controllers["lqg"], K=K)), rel=1e-12)
    with pytest.raises(ScenarioError, match="--comfort"):
        tune(d, "lqg", n_points=4, comfort="vdv")
