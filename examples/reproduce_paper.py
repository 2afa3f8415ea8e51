"""Reproduce the paper: the LQG's exact changes against passive on the paper scenario, beside the published ones.

Run: python examples/reproduce_paper.py
"""

from ridelab.models.registry import MODELS
from ridelab.pipeline import analyze
from ridelab.scenario.files import builtin

result = analyze(builtin())  # exact statistics: no simulation error, about a second
lqg = result.metrics["controllers"]["lqg"]["change_pct_exact"]
paper = MODELS["half"].published_change_pct
print(f"{'signal':12} {'ridelab exact':>14} {'paper':>8}")
for signal, change in lqg.items():
    published = f"{paper[signal]:+8.2f}" if signal in paper else ""
    print(f"{signal:12} {change:+14.2f} {published}")
