"""From a scenario to its results: the library form of `ridelab run` and `ridelab analyze`.

The loop's rooms, in the order a run visits them:
`ridelab.control.scenario` (models and controllers, checked before anything runs),
`ridelab.simulation.draws` (the seed's streams, roads and sensor noise),
`ridelab.simulation.scenario` (every controller on the truth plant),
`ridelab.control.exact` (exact statistics), `ridelab.simulation.checks` (the
estimators' Monte Carlo checks) and `ridelab.outputs.document` (`metrics.json`).
`run` visits them one after the other in this process; a caller with
cores to spare (the command line) runs `simulated` and
`ridelab.simulation.checks.estimator_checks` side by side and joins them with
`joined`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ridelab.control.scenario import Design, design
from ridelab.outputs.document import add_consistency, add_plant_metrics, metrics_document
from ridelab.roads.inputs import WheelInputs
from ridelab.scenario.schema import Scenario
from ridelab.simulation.checks import estimator_checks
from ridelab.simulation.loop import Trajectory
from ridelab.simulation.metrics import first_index
from ridelab.simulation.scenario import Simulated, simulate_scenario
from ridelab.simulation.validation import Consistency

__all__ = ["RunResult", "run", "AnalysisResult", "analyze"]


@dataclass(frozen=True)
class RunResult:
    """A simulated scenario.

    Parameters
    ----------
    design : Design
        Everything designed for the scenario.
    road : WheelInputs
        The road the truth plant received.
    trajectories : dict of str to Trajectory
        Per controller.
    metrics : dict
        The `metrics.json` document.
    checks : dict of str to dict of str to Consistency
        Per estimating controller, the estimator checks (`"plant"`, `"design-model"`).
    """

    design: Design
    road: WheelInputs
    trajectories: dict[str, Trajectory]
    metrics: dict[str, Any]
    checks: dict[str, dict[str, Consistency]] | None = None

    @property
    def start(self) -> int:
        """First sample index of the statistics (after `discard`)."""
        s = self.design.scenario.simulation
        return first_index(s.dt, s.discard)


def kernels_for(d: Design) -> list[str]:
    """The compiled kernels (`ridelab.compiled.KERNELS`) a run of `d` calls: the road's, the fixed loop and
    the filter schedule (the Monte Carlo check's design-model filter) always; the general loop for a nonlinear plant,
    sensor faults, a semi-active law or a time-varying filter (a guess on the safe side costs a load, not a result).
    """
    sc = d.scenario
    road = ["ar1"] if d.road_input == "held" else ["road_pieces", "road_assemble"]  # (the held ISO road's samples)
    names = [*(road if sc.road.random else []), "linear_steps", "gain_schedule"]
    predictive = any(c.constrained for c in d.listed())
    general = sc.plant.model == "nonlinear" or bool(sc.faults) or predictive or any(
        c.damper_range is not None or c.schedule is not None for c in d.listed()
    )
    # (the general loop calls the QP's step through a pointer: the solver's, or the empty step of a run without one)
    return [*names, "plant_loop", "predictive_moves" if predictive else "no_moves"] if general else names


def kernel_warmups(d: Design, names: Sequence[str] | None = None) -> list[Callable[[], Any]]:
    """Tiny calls that compile the kernels `names` (default `kernels_for`; each compile writes numba's on-disk
    cache), for a caller whose cache misses them to run side by side in worker processes: the road's (a 3-step road),
    the fixed loop (3 steps on a held road), the filter schedule (2 steps), the general loop (3 steps of the
    scenario's truth plant). Best effort: a kernel they miss compiles on its first real call.
    """
    import numpy as np

    from ridelab.control.kalman import gain_schedule
    from ridelab.simulation.draws import wheel_roads
    from ridelab.simulation.loop import simulate, simulate_plant
    from ridelab.simulation.scenario import truth_plant

    todo = set(kernels_for(d) if names is None else names)
    n = 3
    zero = np.zeros(n)
    held = WheelInputs(t=np.arange(n) * d.dt, front=zero, rear=zero, delay=d.delay, axles=d.vehicle.track_map)
    ctrls = [c for c in d.controllers.values() if c.linear]  # (passive among them)
    filters = [c.kalman for c in d.listed() if c.kalman is not None]
    sc = d.scenario
    unconstrained = [c for c in d.listed() if not c.constrained]
    parts: list[tuple[set[str], Callable[[], Any]]] = [
        ({"road_pieces", "road_assemble", "ar1"}, lambda: wheel_roads(d, np.random.default_rng(0), n, 1)),
        ({"linear_steps"}, lambda: simulate(d.truth, held, d.dt, ctrls, None, d.signals)),
        # (the loop without the QP's step, which compiles beside it: the loop's signature is the same with either)
        ({"plant_loop", "no_moves"}, lambda: simulate_plant(truth_plant(d), held, d.dt, unconstrained, None, None,
                                                            d.signals, 0, gate=sc.kalman.gate(),
                                                            partial=sc.kalman.partial_updates)),
        ({"predictive_moves"}, lambda: _compile_predictive(d)),
    ]  # fmt: skip
    if filters:
        kf = filters[0]
        parts.append(({"gain_schedule"}, lambda: gain_schedule(kf, kf.P_pred, 2, rtol=None)))
    return [part for compiles, part in parts if compiles & todo]


def _compile_predictive(d: Design) -> None:
    """Compile (or load) the QP's step of the loop (`ridelab.simulation.kernels.predictive`) for the first
    constrained predictive law of `d`."""
    import numpy as np

    from ridelab.mpc.problem import kernel_arrays
    from ridelab.simulation.kernels.predictive import kernel_step
    from ridelab.simulation.kernels.records import QP_STATS

    problem = next(c.mpc for c in d.listed() if c.constrained and c.mpc is not None)
    step, sig = kernel_step(kernel_arrays(problem, problem.F.shape[1]), np.zeros((QP_STATS, 1)))
    step.compile(sig)


def simulated(d: Design) -> tuple[Simulated, dict[str, Any]]:
    """Every controller simulated (`ridelab.simulation.scenario.simulate_scenario`) and its `metrics.json`
    document without the estimator checks.
    """
    sim = simulate_scenario(d)
    metrics = metrics_document(d, sim.trajectories, None)
    add_plant_metrics(metrics, d, sim.trajectories, sim.events, sim.fault_free)
    return sim, metrics


def joined(d: Design, sim: tuple[Simulated, dict[str, Any]], checks: dict[str, dict[str, Consistency]] | None) -> RunResult:
    """The `RunResult` of a simulation (`simulated`) and its estimator checks (or None)."""
    simulation, metrics = sim
    if checks is not None:
        add_consistency(metrics, checks)
    return RunResult(design=d, road=simulation.road, trajectories=simulation.trajectories, metrics=metrics, checks=checks)


def run(sc: Scenario) -> RunResult:
    """Design, simulate every controller of the scenario and compute the metrics.

    The road and the sensor noise come from two independent streams of `numpy.random.SeedSequence(road.seed)` (a third
    feeds the estimators' Monte Carlo checks: the plant check's roads and noise, shared by every filter, and one child
    per controller name; a fourth the sensor faults, one child per sensor), so changing the sensors does not change the
    road, and a controller's numbers do not depend on which others run. Passive is always simulated as the reference
    for `change_pct`. `ridelab run` is this call and the files it writes.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (`ridelab.scenario.files.parse_scenario`, `load_scenario` or `builtin`).

    Returns
    -------
    RunResult
        The design, the road, every controller's trajectory, the estimators' checks and `metrics`, the
        `metrics.json` document (docs/reference/outputs.md).

    Examples
    --------
    >>> from ridelab.scenario.files import parse_scenario
    >>> result = run(parse_scenario({"simulation": {"duration": 3.0, "discard": 1.0}, "validation": {"enabled": False}}))
    >>> round(result.metrics["controllers"]["lqg"]["change_pct_exact"]["body_acc"], 1)
    -35.4
    """
    d = design(sc)
    return joined(d, simulated(d), estimator_checks(d))


@dataclass(frozen=True)
class AnalysisResult:
    """An analysed scenario: the design and its exact-only `metrics.json` document.

    Parameters
    ----------
    design : Design
        Everything designed for the scenario.
    metrics : dict
        The exact-only `metrics.json` document.
    """

    design: Design
    metrics: dict[str, Any]


def analyze(sc: Scenario) -> AnalysisResult:
    """Exact statistics, comfort and predicted estimation quality without simulating.

    The document has the layout of `run`, with `rms_exact` and
    without the simulated `rms`.

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    AnalysisResult
        The design and the document.
    """
    d = design(sc)
    return AnalysisResult(design=d, metrics=metrics_document(d, None, None))
