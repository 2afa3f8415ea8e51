"""Every script of examples/ runs (so that none of them rots) and says what it should."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))


def test_there_is_an_example_per_task() -> None:
    assert set(SCRIPTS) >= {"reproduce_paper.py", "compare_controllers.py", "deployable_lqg.py", "tune_weights.py",
                            "measured_road.py"}  # fmt: skip


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_runs(script: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [script, str(tmp_path / "out")])
    runpy.run_path(str(EXAMPLES / script), run_name="__main__")
    out = capsys.readouterr().out
    expected = {
        "reproduce_paper.py": "-35.36",  # the calibrated LQG body acceleration change, exact
        "compare_controllers.py": "preview",
        "deployable_lqg.py": "ridelab_lqg_robust.c",
        "tune_weights.py": "scenario's weights",
        "measured_road.py": "not applicable",
        "recorded_log.py": "drive.toml",
        "road_survey.py": "f_two_paths.csv        class E, Gd(n0) 0.003748 m^3, IRI 33.141 m/km, MRI",
    }[script]
    assert expected in out, out
    if script == "deployable_lqg.py" and "largest difference" in out:  # (with a C compiler) it does what it says
        worst = float(out.rsplit("forces ", 1)[1].split(" N")[0])
        assert worst < 1e-6, out
