"""``ridelab report``: the self-contained HTML page, rendered by headless Chromium."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from output_schemas import conforms
from ridelab.cli import app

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

#: Injected by the test only (the page has no script): record every console error and uncaught error, and whether
#: every image decoded, into the DOM that --dump-dom prints.
PROBE = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push("error: " + (e.message || e.target.src)); }, true);
var _err = console.error; console.error = function () { window.__errors.push("console: " + Array.from(arguments).join(" "));
  _err.apply(console, arguments); };
window.addEventListener("load", function () {
  var imgs = Array.from(document.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).length;
  var p = document.createElement("pre"); p.id = "probe";
  p.textContent = "images=" + imgs.length + " undecoded=" + bad + " errors=" + window.__errors.length + " "
    + window.__errors.join("|");
  document.body.appendChild(p);
});
</script>"""


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("no Chromium (.ci/run installs Debian's chromium)")
    return exe


def _browser(exe: str, page: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--virtual-time-budget=10000",
         "--window-size=1280,6000", *args, page.as_uri()],
        capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip


def test_report_of_a_run_folder_renders_in_chromium(tmp_path: Path) -> None:
    exe = _chromium()
    sc = tmp_path / "s.toml"
    sc.write_text(SHORT, encoding="utf-8")
    run_dir = tmp_path / "run"
    assert runner.invoke(app, ["run", str(sc), "--out", str(run_dir)]).exit_code == 0
    html_path = tmp_path / "report.html"
    res = runner.invoke(app, ["report", str(run_dir), "--out", str(html_path)])
    assert res.exit_code == 0, res.output
    html = html_path.read_text(encoding="utf-8")
    assert "<script" not in html.lower() and "http://" not in html and "https://" not in html  # self-contained
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    conforms(metrics, "metrics")
    # the comparison table holds the run's numbers
    lqg = metrics["controllers"]["lqg"]["change_pct_exact"]["body_acc"]
    assert f"{lqg:+.2f}" in html
    probe_page = tmp_path / "probe.html"
    probe_page.write_text(html.replace("</head>", PROBE + "</head>"), encoding="utf-8")
    dom = _browser(exe, probe_page, "--dump-dom").stdout
    m = re.search(r"images=(\d+) undecoded=(\d+) errors=(\d+)", dom)
    assert m is not None, dom[-2000:]
    n_images, undecoded, errors = map(int, m.groups())
    assert n_images >= 4 and undecoded == 0 and errors == 0, m.group(0)
    table = re.search(r'<table id="comparison-table">(.*?)</table>', dom, re.S)
    assert table is not None and f"{lqg:+.2f}" in table.group(1) and "+27.92" in table.group(1)  # ours beside the paper's
    # a screenshot: the page rendered (not blank)
    shot = tmp_path / "shot.png"
    _browser(exe, html_path, f"--screenshot={shot}")
    import matplotlib.image as mpimg

    img = mpimg.imread(str(shot))
    dark = float((img[..., :3].mean(axis=2) < 0.5).mean())
    assert img.shape[1] == 1280 and 0.005 < dark < 0.6 and float(np.std(img)) > 0.05, (dark, float(np.std(img)))


def test_report_refuses_a_folder_without_a_run(tmp_path: Path) -> None:
    res = runner.invoke(app, ["report", str(tmp_path), "--out", str(tmp_path / "r.html")])
    assert res.exit_code == 2 and "metrics.json" in res.stderr
    res = runner.invoke(app, ["report", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--out" in res.stderr
