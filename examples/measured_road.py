"""A measured road: a track from a CSV file (distance_m, height_m), simulated under passive and LQR at 30 km/h,
with the ISO 2631 transient figures (VDV, MTVV). Exact statistics do not apply: the run says so.

Run: python examples/measured_road.py
"""

import tempfile
from pathlib import Path

import numpy as np

from ridelab.pipeline import run
from ridelab.scenario.files import parse_scenario

folder = Path(tempfile.mkdtemp(prefix="ridelab-track-"))
s = np.arange(0.0, 150.0, 0.05)
height = 0.02 * np.sin(2 * np.pi * s / 9.0) + 0.06 * np.exp(-(((s - 60.0) / 0.8) ** 2))  # waves and a bump
track = folder / "track.csv"
track.write_text("distance_m,height_m\n" + "".join(f"{a:.2f},{h:.6f}\n" for a, h in zip(s, height, strict=True)),
                 encoding="utf-8")  # fmt: skip
scenario = parse_scenario({
    "road": {"kind": "csv", "file": str(track)}, "plant": {"road_input": "held"},
    "simulation": {"duration": 12.0, "discard": 1.0, "controllers": ["passive", "lqr"]}, "validation": {"enabled": False},
})  # fmt: skip
m = run(scenario).metrics
print("exact statistics:", m["exact_statistics"])
for c in ("passive", "lqr"):
    cf = m["controllers"][c]["comfort"]
    print(f"{c:8} body_acc RMS {m['controllers'][c]['rms']['body_acc']:.3f} m/s^2, a_w {cf['a_w']:.3f}, "
          f"VDV {cf['vdv']:.3f} m/s^1.75, MTVV {cf['mtvv']:.3f} m/s^2")
