"""Compare controllers on one road: LQG, LQG with loop transfer recovery, wheelbase-preview LQG and skyhook,
by exact statistics, with each one's disk margin at the plant input.

Run: python examples/compare_controllers.py
"""

from ridelab.control.exact import exact_change_pct
from ridelab.control.margins import disk_margin
from ridelab.control.scenario import design
from ridelab.scenario.files import parse_scenario

scenario = parse_scenario({
    "simulation": {"controllers": ["passive", "lqg", "lqg_robust", "preview", "sky"]},
    "controller": {
        "preview": {"kind": "preview_lqg", "ltr": "auto"},
        "sky": {"kind": "skyhook", "c_sky": 8000.0},
    },
})  # fmt: skip
d = design(scenario)
print(f"{'controller':12} {'body_acc %':>10} {'susp_rear %':>11} {'tyre_rear %':>11} {'disk margin':>11}")
for name in ("lqg", "lqg_robust", "preview", "sky"):
    ctrl = d.controllers[name]
    ch = exact_change_pct(d, ctrl)
    alpha = disk_margin(d.truth, ctrl, d.dt)
    print(f"{name:12} {ch['body_acc']:+10.2f} {ch['susp_rear']:+11.2f} {ch['tyre_rear']:+11.2f} {alpha:11.3f}")
