"""Tune the LQR weights by exact statistics: a Sobol sample of the weights around the paper's, the Pareto front of
comfort, suspension travel and tyre load, and the design that beats the scenario's own.

Run: python examples/tune_weights.py
"""

from ridelab.control.scenario import design
from ridelab.scenario.files import builtin
from ridelab.studies.tuning import tune

d = design(builtin())
# class E at 30 km/h: even passive has a dynamic load coefficient of 0.71, so the road-holding limit is set at 0.8
res = tune(d, "lqg", n_points=64, seed=1, max_dlc=0.8)
print(res.verdict())
best = res.points[res.best] if res.best is not None else None
if best is not None:
    print("its weights:", {k: f"{v:.4g}" for k, v in best.lqr.items()})
