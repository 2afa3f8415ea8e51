"""Deployable controllers (``ridelab export``): JSON, MATLAB and C99, and the C controller against the kernel."""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from typer.testing import CliRunner

from ridelab.cli import app
from ridelab.control.scenario import Design, design
from ridelab.errors import ScenarioError
from ridelab.outputs.c_export import c_source
from ridelab.outputs.export import controller_export, recorded_run, write_export
from ridelab.scenario.files import parse_scenario
from ridelab.simulation.faults import FaultSpec, draw_faults

runner = CliRunner()


def _compile(tmp: Path, name: str, e: object) -> ctypes.CDLL:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    header, source = c_source(e)  # type: ignore[arg-type]
    (tmp / f"ridelab_{name}.h").write_text(header, encoding="utf-8")
    (tmp / f"ridelab_{name}.c").write_text(source, encoding="utf-8")
    lib = tmp / f"lib{name}.so"
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", "-O2", "-shared", "-fPIC", "-o", str(lib),
                    str(tmp / f"ridelab_{name}.c"), "-lm"], check=True, capture_output=True)  # fmt: skip
    return ctypes.CDLL(str(lib))


def _recorded(d: Design, name: str, faulty: bool) -> tuple[np.ndarray, np.ndarray, object]:
    """A recorded run of the kernel: the sensor samples the controller saw (NaN where missing) and its forces."""
    n = 4000
    c = d.controllers[name]
    faults = None
    if faulty:
        assert c.kalman is not None
        specs = {s: FaultSpec(nan_rate=0.01, spike_rate=0.002, dropouts=((1.0, 1.2),)) for s in c.kalman.sensors[:3]}
        seeds = dict(zip(c.kalman.sensors, np.random.SeedSequence(5).spawn(len(c.kalman.sensors)), strict=True))
        faults = draw_faults(specs, c.kalman.sensors, c.kalman.noise_std, d.dt, n, seeds)
    rec = recorded_run(d, name, n, 3, faults)
    if faulty:
        assert np.isnan(rec.y).any()
    return rec.y, rec.u, controller_export(d, name)


@pytest.mark.parametrize("faulty", [False, True])
def test_exported_c_controller_reproduces_the_kernels_forces(tmp_path: Path, paper_design: Design, faulty: bool) -> None:
    # the C99 controller, compiled with -std=c99 -Wall -Werror, fed the sensor samples of a recorded run (with NaN
    # samples, spikes and a dropout: its own covariance recursion and the gate), gives the kernel's forces to 1e-9
    name = "lqg_robust"
    y, F, e = _recorded(paper_design, name, faulty)
    lib = _compile(tmp_path, name, e)
    init, step = getattr(lib, f"{name}_init"), getattr(lib, f"{name}_step")
    step.restype = ctypes.c_int
    p, m = y.shape[1], F.shape[1]
    yb, ub = (ctypes.c_double * p)(), (ctypes.c_double * m)()
    init()
    U = np.empty_like(F)
    rows = []
    for k in range(y.shape[0]):
        yb[:] = [float(v) for v in y[k]]
        rows.append(step(yb, ub))
        U[k] = ub[:]
    scale = np.abs(F).max()
    assert np.abs(U - F).max() <= 1e-9 * scale, np.abs(U - F).max() / scale
    if faulty:
        assert min(rows) < p  # rows were missing or gated: the covariance recursion ran


def test_export_formats_carry_the_design(tmp_path: Path, paper_design: Design) -> None:
    e = controller_export(paper_design, "lqg_robust")
    (js,) = write_export(e, "json", tmp_path)
    doc = json.loads(js.read_text(encoding="utf-8"), parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    assert doc["states"] == list(paper_design.controllers["lqg_robust"].states) and doc["dt_s"] == paper_design.dt
    np.testing.assert_array_equal(np.array(doc["K"]), paper_design.controllers["lqg_robust"].K)
    assert doc["force_limit_N"] is None and doc["force_limit_N_infinite"] is True and "timing" in doc
    (mat,) = write_export(e, "mat", tmp_path)
    m = scipy.io.loadmat(str(mat))
    np.testing.assert_array_equal(m["L"], e.L)
    assert [str(np.ravel(s)[0]) for s in np.ravel(m["sensors"])] == list(e.sensors)  # (a cell array of strings)


def test_export_refuses_what_it_cannot_deploy(tmp_path: Path) -> None:
    d = design(parse_scenario({"simulation": {"controllers": ["passive", "lqr", "lqg"]}, "validation": {"enabled": False}}))
    for bad in ("lqr", "nope"):
        with pytest.raises(ScenarioError) as exc:
            controller_export(d, bad)
        assert exc.value.key == "--controller"
    res = runner.invoke(app, ["export", "--controller", "lqg", "--format", "xls", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--format" in res.stderr
    ok = runner.invoke(app, ["export", "--controller", "lqg", "--format", "c", "--out", str(tmp_path / "c")])
    assert ok.exit_code == 0, ok.output
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["ridelab_lqg.c", "ridelab_lqg.h"]


def test_timeseries_as_parquet_and_decimated(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    sc = tmp_path / "s.toml"
    sc.write_text('[simulation]\nduration = 3.0\ndiscard = 1.0\ncontrollers = ["passive", "lqg"]\n[validation]\n'
                  "enabled = false\n", encoding="utf-8")  # fmt: skip
    a = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / "csv"), "--no-figures"])
    b = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / "pq"), "--no-figures", "--timeseries", "parquet",
                            "--timeseries-every", "10"])  # fmt: skip
    assert a.exit_code == 0 and b.exit_code == 0, (a.output, b.output)
    text = (tmp_path / "csv" / "timeseries.csv").read_text(encoding="utf-8").splitlines()
    header, csv = text[0].split(","), np.loadtxt(text[1:], delimiter=",")
    table = pq.read_table(tmp_path / "pq" / "timeseries.parquet")
    assert table.column_names == header and table.num_rows == (csv.shape[0] + 9) // 10
    j = header.index("lqg.body_acc")
    np.testing.assert_allclose(table.column("lqg.body_acc").to_numpy(), csv[::10, j], rtol=1e-8)
    full = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / "pq1"), "--no-figures", "--timeseries", "parquet"])
    assert full.exit_code == 0
    lossless = pq.read_table(tmp_path / "pq1" / "timeseries.parquet").column("lqg.body_acc").to_numpy()
    np.testing.assert_allclose(lossless, csv[:, j], rtol=1e-8)  # (the CSV keeps 9 digits)
    size = (tmp_path / "pq1" / "timeseries.parquet").stat().st_size / (tmp_path / "csv" / "timeseries.csv").stat().st_size
    assert size < 0.6, size  # (the docs: about half the CSV)
    bad = runner.invoke(app, ["run", str(sc), "--out", str(tmp_path / "x"), "--timeseries", "hdf5"])
    assert bad.exit_code == 2 and "--timeseries" in bad.stderr


@pytest.mark.parametrize(
    "table",
    [{"kind": "mpc", "horizon": 12, "force_limit": 1500.0, "travel_limit": 0.02, "tyre_load": True},
     # a blocked horizon (0.15 s, 8 free moves) with the force rate limited (50 N per 1 ms step) and the soft rows
     {"kind": "mpc", "horizon_s": 0.15, "moves": 8, "force_limit": 1500.0, "travel_limit": 0.02, "tyre_load": True,
      "force_rate_limit": 5.0e4},
     # no soft row at all (the C arrays of one zero entry, never read) and the rate rows alone
     {"kind": "mpc", "horizon": 12, "force_limit": 1500.0, "force_rate_limit": 5.0e4}],
)  # fmt: skip
def test_exported_c_mpc_reproduces_the_kernels_constrained_forces(tmp_path: Path, table: dict[str, object]) -> None:
    # the predictive law in C99 (the QP solver with fixed sizes and iteration caps) fed a recorded run's sensor
    # samples gives the kernel's forces to 1e-9 with the force limit, a soft travel limit and (the second) the
    # blocking and the rate rows active
    d = design(parse_scenario({
        "simulation": {"controllers": ["passive", "m"], "duration": 4.0, "discard": 1.0}, "validation": {"enabled": False},
        "controller": {"m": table},
    }))  # fmt: skip
    y, F, e = _recorded(d, "m", False)
    assert e.mpc is not None
    assert (np.abs(F) >= 1500.0 - 1e-9).mean() > 0.1  # the limit shapes the run
    if "force_rate_limit" in table:
        dF = np.abs(np.diff(F, axis=0, prepend=0.0))
        assert dF.max() <= 50.0 * (1 + 1e-12)  # the rate limit holds at every step, exactly
        assert (dF >= 50.0 * (1 - 1e-9)).mean() > 0.1  # and shapes the run
        assert e.mpc.blocked == ("moves" in table) and len(e.mpc.knots) == table.get("moves", 12)
    lib = _compile(tmp_path, "m", e)
    init, step = lib.m_init, lib.m_step
    step.restype = ctypes.c_int
    p, m = y.shape[1], F.shape[1]
    yb, ub = (ctypes.c_double * p)(), (ctypes.c_double * m)()
    init()
    U = np.empty_like(F)
    for k in range(y.shape[0]):
        yb[:] = [float(v) for v in y[k]]
        step(yb, ub)
        U[k] = ub[:]
    scale = np.abs(F).max()
    assert np.abs(U - F).max() <= 1e-9 * scale, np.abs(U - F).max() / scale
    doc = e.as_dict()
    assert doc["mpc"]["horizon_steps"] == e.mpc.horizon and len(doc["mpc"]["H"]) == 2 * len(e.mpc.knots)
