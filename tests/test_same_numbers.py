"""The same seed gives the same numbers after the package's reorganisation (issue 27).

Reference values: `tests/data/*_before_move.json` are the `metrics.json` that `ridelab run` wrote for the built-in
paper scenario and for `tests/data/limits_faults_mpc.toml` (nonlinear plant, bump stops, actuator lag, a faulty
sensor, constrained MPC beside clipped dLQG) at commit 4695ffc, before any module moved, run again on 2026-12-24
with numpy 2.4.6, scipy 1.17.1 and numba 0.68.1 (the scenario echo as it has grown since). The files that commit
wrote with the libraries of its day differ from these from the 7th digit in the paper scenario and by 10 % in
lift-off counts of the nonlinear one (the libraries' rounding, amplified by the plant's thresholds); 4695ffc's code
and today's give the same numbers on the same libraries. Every number must agree to 1e-12 relative (exact zeros
exactly); every string, key and list length exactly (the version string aside; keys added since, as the contract allows,
aside too).

Since issue 30 the MPC's QP is solved by another method (one QP with the soft rows' values as variables, in the range
space; the numbers it gives agree to rounding): the solver's own statistics and rounding measures (`SOLVER_KEYS`) are
its own, and the fault blocks' degradations, differences of two runs in percent, agree to `DEGRADATION_ATOL`
percentage points (measured: 4e-12); its MPC sets `actuator_model = false` (the design of before issue 30).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from ridelab.cli import app

DATA = Path(__file__).parent / "data"
RTOL = 1e-12
#: The QP solver's own iteration counts and rounding measures (not compared: issue 30 replaced the solver).
SOLVER_KEYS = ("qp_iterations_mean", "qp_kkt_worst", "unconstrained_gain_rel_error")
#: The absolute tolerance of a fault block's degradation [percentage points] (a difference of two runs' numbers).
DEGRADATION_ATOL = 1e-9


def _differences(a: Any, b: Any, where: str, out: list[str]) -> None:
    """Append to `out` every place where `a` (now) and `b` (before) differ."""
    if isinstance(b, dict):
        # (keys added since, as the output contract allows, are not differences; a key lost or reordered is)
        if not isinstance(a, dict) or [k for k in a if k in b] != list(b):
            out.append(f"{where}: keys {list(a) if isinstance(a, dict) else type(a)} != {list(b)}")
            return
        for k in b:
            if (where == "" and k == "version") or k in SOLVER_KEYS:
                continue
            _differences(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(b, list):
        if not isinstance(a, list) or len(a) != len(b):
            out.append(f"{where}: {type(a).__name__} of another length")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _differences(x, y, f"{where}[{i}]", out)
    elif isinstance(b, float) or (isinstance(b, int) and not isinstance(b, bool)):
        ok = isinstance(a, (int, float)) and not isinstance(a, bool)
        atol = DEGRADATION_ATOL if "degradation_pct." in where else 0.0
        if ok and not (a == b or math.isclose(a, b, rel_tol=RTOL, abs_tol=atol)):
            ok = False
        if not ok:
            out.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def test_the_comparison_sees_a_change_in_the_thirteenth_digit() -> None:
    out: list[str] = []
    _differences({"x": [1.0, {"y": 2.0}]}, {"x": [1.0, {"y": 2.0 * (1 + 3e-12)}]}, "", out)
    assert out == [".x[1].y: 2.0 != 2.000000000006"]
    out.clear()
    _differences({"x": 0.0, "s": "a"}, {"x": 1e-300, "s": "b"}, "", out)
    assert len(out) == 2
    out.clear()  # (a key added is not a difference; a key lost is)
    _differences({"x": 1.0, "added": 2.0}, {"x": 1.0}, "", out)
    assert out == []
    _differences({"added": 2.0}, {"x": 1.0}, "", out)
    assert out == [": keys ['added'] != ['x']"]


@pytest.mark.parametrize(
    ("scenario", "reference"),
    [(None, "paper_metrics_before_move.json"), ("limits_faults_mpc.toml", "limits_faults_mpc_metrics_before_move.json")],
)
def test_metrics_equal_those_written_before_the_move(tmp_path: Path, scenario: str | None, reference: str) -> None:
    args = ["run", "--out", str(tmp_path), "--no-figures"]
    if scenario is not None:
        args.insert(1, str(DATA / scenario))
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    now = json.loads((tmp_path / "metrics.json").read_text(encoding="utf-8"))
    before = json.loads((DATA / reference).read_text(encoding="utf-8"))
    out: list[str] = []
    _differences(now, before, "", out)
    assert not out, f"{len(out)} differences, first: " + "; ".join(out[:5])
