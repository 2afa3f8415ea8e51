"""Command line and scenario file (docs/reference/outputs.md): outputs, layout, and every bad input."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app
from ridelab.scenario.files import builtin, builtin_text, parse_scenario
from ridelab.scenario.schema import Scenario

runner = CliRunner()

SHORT = """
name = "short"
[simulation]
duration = 4.0
discard = 1.0
[validation]
runs = 4
duration = 1.0
"""

DESIGN_STATES = ["zuf", "zur", "zs", "phi", "dzuf", "dzur", "dzs", "dphi", "qf", "qr"]
RMS_KEYS = {"body_acc", "pitch_acc", "susp_front", "susp_rear", "tyre_front", "tyre_rear", "force_front", "force_rear"}


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_run_writes_the_contracted_outputs(tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(_write(tmp_path, SHORT)), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "-35.36" in res.stdout and "body_acc" in res.stdout  # the paper's change beside ridelab's
    m = json.loads((out / "metrics.json").read_text())
    conforms(m, "metrics")
    assert set(m) >= {"version", "scenario", "controllers", "design"}
    assert m["scenario"]["name"] == "short" and m["scenario"]["vehicle"]["sprung_mass"] == 3000.0
    assert set(m["scenario"]) == {
        "name", "vehicle", "road", "lqr", "kalman", "simulation", "validation", "plant", "faults", "controller",
    }  # fmt: skip
    assert m["design"]["states"] == DESIGN_STATES
    assert len(m["design"]["K"]) == 2 and all(len(row) == 10 for row in m["design"]["K"])
    ctrl = m["controllers"]
    assert list(ctrl) == ["passive", "lqr", "lqg", "lqg_robust"]
    for c in ctrl:
        assert set(ctrl[c]["rms"]) == RMS_KEYS
    assert "change_pct" not in ctrl["passive"]
    assert set(ctrl["lqg"]["change_pct"]) == RMS_KEYS - {"force_front", "force_rear"}
    for c in ctrl:
        assert set(ctrl[c]["rms_exact"]) == RMS_KEYS
        assert set(ctrl[c]["comfort"]) >= {"a_w", "vdv", "crest_factor", "class"}
        assert set(ctrl[c]["road_holding"]) >= {"dlc_front", "dlc_rear", "lift_off_probability_front"}
        assert set(ctrl[c]["travel"]) >= {"peak_front", "three_sigma_front"}
    est = ctrl["lqg"]["estimation"]
    assert set(est) >= {"rms_error", "predicted_std", "consistency"}
    cons = est["consistency"]
    assert set(cons) >= {"nees_mean", "nees_band", "nis_mean", "nis_band", "whiteness_max", "whiteness_bound"}
    assert len(cons["nees_band"]) == 2 and cons["nees_band"][0] < cons["nees_band"][1]
    assert list(est["rms_error"]) == [*DESIGN_STATES, "ddzuf", "ddzur", "ddzs", "ddphi"]
    assert list(est["predicted_std"]) == list(est["rms_error"])
    with (out / "timeseries.csv").open() as f:
        rows = list(csv.reader(f))
    header = rows[0]
    assert header[:3] == ["t", "road_front", "road_rear"]
    assert header[3:] == [f"{c}.{s}" for c in ["passive", "lqr", "lqg", "lqg_robust"] for s in m["controllers"]["lqr"]["rms"]]
    # the named controller has every block the built-in ones have, and its design facts
    assert set(ctrl["lqg_robust"]) >= set(ctrl["lqg"])
    assert ctrl["lqg_robust"]["design"]["ltr"]["disk_margin"] >= 0.5
    assert "lqg_robust: disk margin at the plant input" in res.stdout
    assert len(rows) - 1 == 3000  # steps after discard
    assert float(rows[1][0]) == pytest.approx(1.0)
    assert (out / "fig_performance.png").stat().st_size > 10_000
    assert (out / "fig_estimation.png").stat().st_size > 10_000
    for fig in ("fig_frequency_response.png", "fig_psd.png", "fig_consistency.png"):
        assert (out / fig).stat().st_size > 10_000
    # no temporary folder left beside the output
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ridelab-")]


def test_the_verdict_names_a_fragile_controller_first(tmp_path: Path) -> None:
    # the paper's LQG has a multiloop disk margin of 0.0075 (SPEC 10's mu figure), below the 0.3 floor: the verdict
    # line (terminal, metrics.json, the report's summary) names it first; its recovered twin (0.57) and the state
    # feedback (0.77) are not flagged
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(_write(tmp_path, SHORT)), "--out", str(out), "--no-figures"])
    assert res.exit_code == 0, res.output
    v = json.loads((out / "metrics.json").read_text())["verdict"]
    assert v["signal"] == "body_acc" and v["margin_floor"] == 0.3 and v["fragile"] == ["lqg"]
    assert v["controllers"]["lqg"]["disk_margin"] == pytest.approx(0.0075, abs=5e-4)
    assert not v["controllers"]["lqg_robust"]["fragile"] and v["controllers"]["lqg_robust"]["disk_margin"] >= 0.5
    assert v["text"].startswith("FRAGILE: lqg — body_acc against passive: lqr ")
    line = next(x for x in res.stdout.splitlines() if x.startswith("verdict — "))
    assert line.startswith("verdict — FRAGILE: lqg")
    # the first lines the terminal prints after the RMS table: the verdict before the change table
    assert res.stdout.index("verdict — ") < res.stdout.index("Δ% = change vs passive")
    from ridelab.outputs.page import _summary

    assert _summary({}, [], "body_acc", v).startswith("FRAGILE: lqg")


def test_scenario_show_is_the_builtin_and_parses() -> None:
    res = runner.invoke(app, ["scenario", "show"])
    assert res.exit_code == 0
    assert res.stdout == builtin_text()
    sc = parse_scenario(tomllib.loads(res.stdout))
    assert sc == builtin()
    # the schema defaults are the built-in scenario: an empty file runs the paper case
    assert Scenario().resolved() == builtin().resolved()


BAD = [
    ("unknown top-level key", "colour = 1\n", "colour", "unknown key"),
    ("unknown key in section", "[vehicle]\nsprung_mas = 1.0\n", "vehicle.sprung_mas", "allowed keys"),
    ("zero mass", "[vehicle]\nsprung_mass = 0.0\n", "vehicle.sprung_mass", "greater than 0"),
    ("negative mass", "[vehicle]\nunsprung_mass_rear = -400.0\n", "vehicle.unsprung_mass_rear", "greater than 0"),
    ("negative stiffness", "[vehicle]\nspring_front = -1e5\n", "vehicle.spring_front", "greater than 0"),
    ("zero tyre", "[vehicle]\ntyre_rear = 0\n", "vehicle.tyre_rear", "greater than 0"),
    ("negative damping", "[vehicle]\ndamper_rear = -10.0\n", "vehicle.damper_rear", "greater than or equal to 0"),
    ("zero speed", "[road]\nspeed_kmh = 0.0\n", "road.speed_kmh", "greater than 0"),
    ("negative speed", "[road]\nspeed_kmh = -30\n", "road.speed_kmh", "greater than 0"),
    ("unknown class", '[road]\niso_class = "Z"\n', "road.iso_class", "'A', 'B'"),
    ("lower-case class", '[road]\niso_class = "e"\n', "road.iso_class", "'H'"),
    ("unknown preset", '[vehicle]\npreset = "tank"\n', "vehicle.preset", "special-vehicle"),
    ("unknown sensor", '[kalman]\nsensors = ["body_acc", "gps"]\n', "kalman.sensors[1]", "pitch_acc"),
    ("noise length", "[kalman]\nnoise_std = [0.05, 0.05]\n", "kalman.noise_std", "2 values for 6 sensors"),
    ("negative noise", '[kalman]\nsensors = ["body_acc"]\nnoise_std = [-0.05]\n', "kalman.noise_std[0]", "greater than 0"),
    ("duplicate sensor", '[kalman]\nsensors = ["body_acc", "body_acc"]\n', "kalman.sensors", "at most once"),
    (
        "discard >= duration",
        "[simulation]\nduration = 5.0\ndiscard = 5.0\n",
        "simulation.discard",
        "must be < simulation.duration",
    ),
    ("dt too coarse", "[simulation]\ndt = 0.05\n", "simulation.dt", "Hz"),
    ("unknown controller", '[simulation]\ncontrollers = ["mpc"]\n', "simulation.controllers[0]", "'passive'"),
    ("zero force weight", "[lqr]\nforce = 0.0\n", "lqr.force", "greater than 0"),
    ("string for number", '[vehicle]\nsprung_mass = "3000"\n', "vehicle.sprung_mass", "valid number"),
    ("both class and gq", '[road]\niso_class = "C"\ngq_n0 = 4096e-6\n', "road.gq_n0", "either iso_class or gq_n0"),
    ("wrong section type", "vehicle = 3\n", "vehicle", "must be a TOML table"),
    ("limit on linear plant", "[plant]\nforce_limit = 8000.0\n", "plant.force_limit", 'needs plant.model = "nonlinear"'),
    ("negative force limit", '[plant]\nmodel = "nonlinear"\nforce_limit = -1.0\n', "plant.force_limit", "greater than 0"),
    ("unknown plant model", '[plant]\nmodel = "tank"\n', "plant.model", "'linear' or 'nonlinear'"),
    (
        "bump stop without travel",
        '[plant]\nmodel = "nonlinear"\nbump_stop_stiffness = 1e6\n',
        "plant.bump_stop_stiffness",
        "travel_limit",
    ),
    ("fault on unknown sensor", "[faults.gps]\nnan_rate = 0.1\n", "faults.gps", "'body_acc'"),
    ("fault on unused sensor", "[faults.body_acc_front]\nnan_rate = 0.1\n", "faults", "kalman.sensors"),
    (
        "unknown controller kind",
        '[controller.x]\nkind = "h_infinity"\n',
        "controller.x.kind",
        "'lqr', 'lqg', 'dlqr', 'dlqg', 'preview_lqg', 'mpc', 'skyhook', 'groundhook' or 'hybrid'",
    ),
    ("controller without kind", "[controller.x]\nforce = 1e-3\n", "controller.x.kind", "Field required"),
    (
        "key not of the kind",
        '[simulation]\ncontrollers = ["passive", "x"]\n[controller.x]\nkind = "lqr"\nsensors = ["body_acc"]\n',
        "controller.x.sensors",
        "does not belong to kind 'lqr'",
    ),
    ("negative ltr", '[controller.x]\nkind = "lqg"\nltr = -1.0\n', "controller.x.ltr", "greater than or equal to 0"),
    ("ltr word", '[controller.x]\nkind = "lqg"\nltr = "max"\n', "controller.x.ltr", '"auto"'),
    (
        "disk margin 2",
        '[controller.x]\nkind = "lqg"\nltr = "auto"\ndisk_margin = 2.0\n',
        "controller.x.disk_margin",
        "less than 2",
    ),
    (
        "disk margin 0",
        '[controller.x]\nkind = "lqg"\nltr = "auto"\ndisk_margin = 0.0\n',
        "controller.x.disk_margin",
        "greater than 0",
    ),
    ("disk margin without auto", '[controller.x]\nkind = "lqg"\ndisk_margin = 0.5\n', "controller.x.disk_margin", 'ltr = "auto"'),
    ("table for a built-in", '[controller.lqg]\nkind = "lqg"\n', "controller.lqg", "needs no table"),
    ("unknown controller key", '[controller.x]\nkind = "lqg"\nq = 1.0\n', "controller.x.q", "allowed keys"),
    (
        "controller noise length",
        '[controller.x]\nkind = "lqg"\nsensors = ["body_acc"]\nnoise_std = [0.1, 0.2]\n',
        "controller.x.noise_std",
        "2 values for 1 sensors",
    ),
    ("reversed dropout", "[faults.body_acc]\ndropouts = [[10.0, 9.0]]\n", "faults.body_acc.dropouts[0]", "start < end"),
    ("spike rate 1", "[faults.body_acc]\nspike_rate = 1.0\n", "faults.body_acc.spike_rate", "less than 1"),
    ("too long", "[simulation]\nduration = 1e5\n", "simulation.duration", "at most"),
    ("huge Monte Carlo", "[validation]\nruns = 1000\nduration = 100.0\n", "validation.runs", "fewer runs"),
    ("unknown fault key", "[faults.body_acc]\nspikes = 0.1\n", "faults.body_acc.spikes", "spike_rate"),
]


@pytest.mark.parametrize(("case", "text", "key", "allowed"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_exits_2_with_one_line(tmp_path: Path, case: str, text: str, key: str, allowed: str) -> None:
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(_write(tmp_path, text)), "--out", str(out)])
    assert res.exit_code == 2, (case, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith(f"ridelab: error: {key} = "), lines[0]
    assert allowed in lines[0], lines[0]
    assert "Traceback" not in res.output
    assert not out.exists()


def test_missing_file_and_invalid_toml(tmp_path: Path) -> None:
    res = runner.invoke(app, ["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "file not found" in res.stderr and "nope.toml" in res.stderr
    res = runner.invoke(app, ["run", str(_write(tmp_path, "[vehicle\nx=")), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "not valid TOML" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_dt_error_names_the_mode_frequency(tmp_path: Path) -> None:
    res = runner.invoke(app, ["run", str(_write(tmp_path, "[simulation]\ndt = 0.02\n"))])
    assert res.exit_code == 2
    assert "wheel hop" in res.stderr and "Hz" in res.stderr and "<= 0.0" in res.stderr


def test_bad_input_leaves_existing_outputs_untouched(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("old")
    res = runner.invoke(app, ["run", str(_write(tmp_path, "[road]\nspeed_kmh = -1\n")), "--out", str(out)])
    assert res.exit_code == 2
    assert (out / "metrics.json").read_text() == "old"


def test_undetectable_design_exits_2(tmp_path: Path) -> None:
    text = """
[vehicle]
damper_front = 0.0
damper_rear = 0.0
pitch_inertia = 10560.0
[kalman]
sensors = ["wheel_acc_front", "susp_front"]
"""
    res = runner.invoke(app, ["run", str(_write(tmp_path, text))])
    assert res.exit_code == 2
    assert res.stderr.startswith("ridelab: error: kalman.sensors = ") and "not detectable" in res.stderr


def test_console_script_end_to_end(tmp_path: Path) -> None:
    # the real entry point in a subprocess: exit codes and streams as a user sees them
    exe = Path(sys.executable).with_name("ridelab")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "ridelab"]
    ok = subprocess.run(
        [*cmd, "run", str(_write(tmp_path, SHORT)), "--out", str(tmp_path / "o"), "--no-figures"], capture_output=True, text=True
    )
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "o" / "metrics.json").exists() and not (tmp_path / "o" / "fig_performance.png").exists()
    bad = subprocess.run([*cmd, "run", str(tmp_path / "missing.toml")], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


def test_out_that_is_a_file_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "taken"
    f.write_text("keep")
    res = runner.invoke(app, ["run", str(_write(tmp_path, SHORT)), "--out", str(f)])
    assert res.exit_code == 2 and res.stderr.startswith("ridelab: error: --out = ") and "is a file" in res.stderr
    assert f.read_text() == "keep"


def test_scenario_check(tmp_path: Path) -> None:
    ok = runner.invoke(app, ["scenario", "check", str(_write(tmp_path, SHORT))])
    assert ok.exit_code == 0 and "ok" in ok.stdout
    bad = runner.invoke(app, ["scenario", "check", str(_write(tmp_path, "[lqr]\nforce = -1.0\n", "b.toml"))])
    assert bad.exit_code == 2 and "lqr.force = -1.0" in bad.stderr


def test_analyze_writes_exact_metrics_only(tmp_path: Path) -> None:
    out = tmp_path / "a"
    res = runner.invoke(app, ["analyze", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "-35.36" in res.stdout and "exact" in res.stdout
    m = json.loads((out / "metrics.json").read_text())
    conforms(m, "metrics")
    for e in m["controllers"].values():
        assert "rms" not in e and set(e["rms_exact"]) == RMS_KEYS
        assert set(e["comfort"]) >= {"a_w", "vdv", "class"}
    assert m["controllers"]["lqg"]["change_pct_exact"]["body_acc"] == pytest.approx(-35.36, abs=0.005)
    assert set(m["controllers"]["lqg"]["estimation"]["predicted_std"]) >= set(DESIGN_STATES)
    assert (out / "fig_frequency_response.png").stat().st_size > 10_000
    assert not (out / "timeseries.csv").exists()


def test_calibrate_cli(tmp_path: Path) -> None:
    res = runner.invoke(app, ["calibrate", "--target", "body_acc=-35.36"])
    assert res.exit_code == 0, res.output
    assert "force = 0.00077323" in res.stdout and "+27.92" in res.stdout
    bad = runner.invoke(app, ["calibrate", "--target", "body_acc"])
    assert bad.exit_code == 2 and bad.stderr.startswith("ridelab: error: --target = 'body_acc'")
    bad = runner.invoke(app, ["calibrate", "--controller", "mpc"])
    assert bad.exit_code == 2 and "--controller" in bad.stderr


@pytest.mark.parametrize("command", ["analyze", "calibrate", "run"])
def test_every_command_reports_bad_input_alike(tmp_path: Path, command: str) -> None:
    res = runner.invoke(app, [command, str(_write(tmp_path, "[road]\nspeed_kmh = -5.0\n"))])
    assert res.exit_code == 2
    assert res.stderr.strip() == "ridelab: error: road.speed_kmh = -5.0: must be greater than 0 (km/h)"


def test_table_defined_but_not_listed_warns_and_runs(tmp_path: Path) -> None:
    text = '[simulation]\ncontrollers = ["passive", "lqr"]\nduration = 3.0\ndiscard = 1.0\n[controller.spare]\nkind = "dlqr"\n'
    res = runner.invoke(app, ["analyze", str(_write(tmp_path, text)), "--out", str(tmp_path / "w"), "--no-figures"])
    assert res.exit_code == 0, res.output
    assert "ridelab: warning: controller.spare: defined but not listed" in res.stderr
    m = json.loads((tmp_path / "w" / "metrics.json").read_text())
    conforms(m, "metrics")
    assert list(m["controllers"]) == ["passive", "lqr"]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no worker processes without os.fork")
def test_bad_worker_count_exits_2_with_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RIDELAB_WORKERS", "many")
    res = runner.invoke(app, ["run", str(_write(tmp_path, SHORT)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.stderr.strip().startswith("ridelab: error: RIDELAB_WORKERS = 'many': expected a whole number")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("options", "series"), [((), "timeseries.csv"),
                                                 (("--timeseries", "parquet", "--timeseries-every", "3", "--no-figures"),
                                                  "timeseries.parquet")])  # fmt: skip
def test_worker_processes_give_the_outputs_of_one_process(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, options: tuple[str, ...], series: str
) -> None:
    # ridelab.parallel: the Monte Carlo checks beside the simulation, the time series and the frequency response
    # written beside the checks, the figures beside the CSV; same files either way
    outs = {}
    for n in ("1", "2"):
        monkeypatch.setenv("RIDELAB_WORKERS", n)
        out = tmp_path / f"o{n}"
        res = runner.invoke(app, ["run", str(_write(tmp_path, SHORT)), "--out", str(out), *options])
        assert res.exit_code == 0, res.output
        outs[n] = out
    assert json.loads((outs["1"] / "metrics.json").read_text()) == json.loads((outs["2"] / "metrics.json").read_text())
    assert (outs["1"] / series).read_bytes() == (outs["2"] / series).read_bytes()
    assert sorted(p.name for p in outs["1"].iterdir()) == sorted(p.name for p in outs["2"].iterdir())


BUMP = """
[road]
kind = "bump"
height = 0.08
length = 2.0
position = 15.0
[plant]
road_input = "held"
[simulation]
controllers = ["passive", "lqr"]
duration = 6.0
discard = 0.0
[validation]
enabled = false
"""


def test_a_road_event_is_simulated_and_its_exact_columns_are_not_applicable(tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", str(_write(tmp_path, BUMP)), "--out", str(out), "--no-figures"])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    conforms(m, "metrics")
    assert m["exact_statistics"].startswith("not applicable")
    p, lqr = m["controllers"]["passive"], m["controllers"]["lqr"]
    assert p["rms_exact"] is None and lqr["change_pct_exact"] is None and p["road_holding"]["exact"] is None
    assert p["comfort"]["mtvv"] > p["comfort"]["a_w"] > 0  # a transient: its peak 1 s window above the record's RMS
    assert lqr["change_pct"]["body_acc"] < -20.0  # the LQR also rides a bump better
    assert "n/a" in res.output
    # analyze and robustness: the design facts, margins and stability, the exact columns n/a; tune (which optimises
    # exact statistics of the random road) refuses in one line
    for command in ("analyze", "robustness"):
        ok = runner.invoke(app, [command, str(_write(tmp_path, BUMP)), "--out", str(tmp_path / command), "--no-figures"])
        assert ok.exit_code == 0, (command, ok.output)
    a = json.loads((tmp_path / "analyze" / "metrics.json").read_text())
    conforms(a, "metrics")
    assert a["exact_statistics"].startswith("not applicable") and a["controllers"]["lqr"]["rms_exact"] is None
    assert a["controllers"]["lqr"]["design"]["margins"]["disk_margin"]["alpha"] > 0
    r = json.loads((tmp_path / "robustness" / "robustness.json").read_text())
    conforms(r, "robustness")
    assert r["all_stable"] and all(p["change_pct"]["lqr"]["body_acc"] is None for p in r["sweep"])
    bad = runner.invoke(app, ["tune", str(_write(tmp_path, BUMP)), "--controller", "lqr", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "ridelab: error: road.kind = 'bump'" in bad.stderr, bad.stderr


def test_a_measured_track_is_simulated_and_must_be_long_enough(tmp_path: Path) -> None:
    x = np.arange(0.0, 120.0, 0.05)
    (tmp_path / "track.csv").write_text(
        "distance_m,height_m\n" + "\n".join(f"{a:.2f},{0.02 * np.sin(2 * np.pi * a / 9.0):.6g}" for a in x), encoding="utf-8"
    )
    text = '[road]\nkind = "csv"\nfile = "track.csv"\n[plant]\nroad_input = "held"\n[simulation]\ncontrollers = ["passive"]\n'
    short = text + "duration = 10.0\ndiscard = 1.0\n[validation]\nenabled = false\n"
    ok = runner.invoke(app, ["run", str(_write(tmp_path, short)), "--out", str(tmp_path / "o"), "--no-figures"])
    assert ok.exit_code == 0, ok.output
    # 30 km/h for 60 s is 500 m of road: a 120 m track is too short, and the error says how long it must be
    bad = runner.invoke(app, ["run", str(_write(tmp_path, text)), "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "road.file" in bad.stderr and "it covers 119.95 m" in bad.stderr, bad.stderr


@pytest.mark.parametrize(
    ("text", "key", "allowed"),
    [
        ('[road]\nkind = "bump"\nheight = 0.1\n[plant]\nroad_input = "held"\n', "road.length", "needs height, length"),
        ("[road]\nposition = 3.0\n", "road.position", "does not belong to road kind 'iso'"),
        ('[road]\nkind = "step"\nheight = 0.05\ngenerator = "fft"\n', "road.generator", "belongs to the random road"),
        ('[road]\nkind = "csv"\n[plant]\nroad_input = "held"\n', "road.file", "needs file"),
    ],
)
def test_road_kind_tables_are_checked(tmp_path: Path, text: str, key: str, allowed: str) -> None:
    res = runner.invoke(app, ["run", str(_write(tmp_path, text)), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and res.stderr.startswith(f"ridelab: error: {key} =") and allowed in res.stderr, res.stderr


def test_an_opencrg_track_is_simulated(tmp_path: Path) -> None:
    pycrg = pytest.importorskip("pycrg")
    u = np.arange(0.0, 200.0, 0.05)
    pycrg.write(str(tmp_path / "t.crg"), 0.02 * np.sin(2 * np.pi * u / 9.0)[:, None] * np.ones(3), 0.05, [-1.0, 0.0, 1.0])
    text = (
        '[road]\nkind = "crg"\nfile = "t.crg"\nlateral = 0.5\n[plant]\nroad_input = "held"\n[simulation]\n'
        'controllers = ["passive", "lqr"]\nduration = 10.0\ndiscard = 1.0\n[validation]\nenabled = false\n'
    )
    res = runner.invoke(app, ["run", str(_write(tmp_path, text)), "--out", str(tmp_path / "o"), "--no-figures"])
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    conforms(m, "metrics")
    assert m["controllers"]["lqr"]["rms_exact"] is None and m["controllers"]["passive"]["rms"]["body_acc"] > 0


def test_the_command_line_and_the_schema_load_neither_scipy_nor_the_simulator() -> None:
    # issue 16: `ridelab --help` and reading a scenario need no scipy, numba or simulator (they load where used)
    import subprocess
    import sys

    code = (
        "import sys, ridelab.cli, ridelab.scenario.files; "
        "print(sorted(m for m in ('scipy', 'numba', 'matplotlib', 'ridelab.simulation.loop', "
        "'ridelab.simulation.kernels.loop') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


@pytest.mark.parametrize("plant", [{}, {"model": "nonlinear", "force_limit": 2000.0}])
def test_kernel_warmups_run_and_leave_the_run_kernels_loadable(plant: dict) -> None:
    # what the command line runs side by side on a cold cache: every part completes (here, in this process), and the
    # kernels of the run are then in numba's cache; the general loop only where the run needs it
    from ridelab import compiled, pipeline

    d = pipeline.design(parse_scenario({"plant": plant, "simulation": {"duration": 2.0, "discard": 0.5}}))
    names = pipeline.kernels_for(d)
    assert ("plant_loop" in names) == ("limit_substeps" in names) == bool(plant)
    for part in pipeline.kernel_warmups(d):
        part()
    assert not compiled.load_cached(names)  # (none missing)


def test_every_unit_in_an_options_help_is_shown() -> None:
    # the help's markup once swallowed every unit written "[m]" ("IRI segment length ."): each option or argument
    # whose help names a unit in brackets shows it in the rendered --help
    import re

    import typer

    root = typer.main.get_command(app)
    runner = CliRunner()
    checked = 0

    def walk(cmd: Any, path: list[str]) -> None:
        nonlocal checked
        if hasattr(cmd, "commands"):  # (a group)
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
            return
        shown = " ".join(runner.invoke(app, [*path, "--help"], env={"COLUMNS": "200"}).output.split())
        for p in cmd.params:
            for unit in re.findall(r"\[[^\]\s]{1,12}\]", getattr(p, "help", None) or ""):
                assert unit in shown, (path, p.name, unit)
                checked += 1

    walk(root, [])
    assert checked >= 5  # (7 today: road --segment, --lateral, tune --max-travel, ...)
