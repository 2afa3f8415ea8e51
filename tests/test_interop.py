"""Interop: ridelab's models and closed loops as python-control systems, with their signal names."""

from __future__ import annotations

import control
import numpy as np

from ridelab.control.analysis import loop_system
from ridelab.control.scenario import Design
from ridelab.roads.inputs import iso_wheel_inputs
from ridelab.simulation.draws import unit_noise
from ridelab.simulation.loop import simulate


def test_vehicle_to_control_is_the_same_model_with_its_names(paper_design: Design) -> None:
    v = paper_design.system
    sys = v.to_control("half car")
    assert list(sys.input_labels) == list(v.inputs) and list(sys.output_labels) == list(v.outputs)
    assert list(sys.state_labels) == list(v.states) and sys.isctime()
    for w in (0.5, 8.0, 60.0):
        H = v.C @ np.linalg.solve(1j * w * np.eye(len(v.states)) - v.A, v.B) + v.D
        np.testing.assert_allclose(sys(1j * w), H, rtol=1e-12, atol=1e-12)


def test_closed_loop_to_control_simulates_as_ridelab(paper_design: Design) -> None:
    # the held-road LQG loop as a discrete python-control system, driven by the road samples and the sensor noise:
    # control.forced_response gives ridelab's simulated outputs (the same loop, two implementations)
    d = paper_design
    lqg = d.controllers["lqg"]
    n = 3000
    road = iso_wheel_inputs(d.road, d.speed, d.vehicle.length, d.dt, n, np.random.default_rng(6))
    noise = unit_noise(np.random.default_rng(7), n, sensors=d.vehicle.sensors)
    sim = simulate(d.system, road, d.dt, [lqg], noise, d.signals)["lqg"]
    loop = loop_system(d.system, lqg, d.dt, d.signals, "held")
    sys = loop.to_control()
    assert sys.isdtime() and sys.dt == d.dt and list(sys.output_labels) == list(d.signals)
    assert lqg.kalman is not None
    v = np.column_stack([noise[s][:n] * sd for s, sd in zip(lqg.kalman.sensors, lqg.kalman.noise_std, strict=True)])
    u = np.column_stack([road.r, v]).T
    x0 = np.zeros(loop.A.shape[0])  # the truth at rest on the first road sample, the filter at zero
    x0[: len(d.system.states)] = -np.linalg.solve(d.system.A, d.system.B[:, d.system.input_index(d.system.roads)]
                                                   @ road.r[0])  # fmt: skip
    y = control.forced_response(sys, T=np.arange(n) * d.dt, U=u, X0=x0).outputs
    for j, s in enumerate(d.signals):
        scale = np.abs(sim.signals[s]).max()
        assert np.abs(y[j] - sim.signals[s]).max() <= 1e-9 * scale, s
    np.testing.assert_allclose(np.sort_complex(sys.poles()), np.sort_complex(np.linalg.eigvals(loop.A)), rtol=1e-9)


def test_every_json_file_ridelab_writes_is_strict(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # run, analyze, robustness, tune and export on a short scenario (with infinite margins and a null change about):
    # every JSON file parses with a parser that refuses NaN and Infinity
    import json

    from typer.testing import CliRunner

    from ridelab.cli import app

    sc = tmp_path / "s.toml"
    sc.write_text('[simulation]\nduration = 3.0\ndiscard = 1.0\ncontrollers = ["passive", "lqr", "lqg"]\n'
                  "[validation]\nruns = 4\nduration = 1.0\n", encoding="utf-8")  # fmt: skip
    runner = CliRunner()
    for args in (["run", str(sc), "--no-figures"], ["analyze", str(sc), "--no-figures"], ["robustness", str(sc),
                 "--no-figures"], ["tune", str(sc), "--points", "16", "--no-figures"], ["export", str(sc),
                 "--controller", "lqg", "--format", "json"], ["tune", str(sc), "--sensors", "--controller", "lqg",
                 "--pool", "body_acc,susp_front,susp_rear", "--no-figures"]):  # fmt: skip
        out = tmp_path / "-".join(a.lstrip("-") for a in args[:1] + args[2:3])
        res = runner.invoke(app, [*args, "--out", str(out)])
        assert res.exit_code == 0, (args, res.output)
    files = sorted(tmp_path.rglob("*.json"))
    assert {f.name for f in files} >= {"metrics.json", "robustness.json", "tune.json", "sensors.json", "ridelab_lqg.json"}

    def refuse(c: str) -> None:
        raise ValueError(f"non-strict JSON constant {c}")

    for f in files:
        json.loads(f.read_text(encoding="utf-8"), parse_constant=refuse)
