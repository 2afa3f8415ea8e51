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

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.control.scenario import Design, design
from ridelab.outputs.document import add_consistency, add_plant_metrics, metrics_document
from ridelab.roads.inputs import WheelInputs
from ridelab.scenario.schema import Scenario
from ridelab.simulation.checks import estimator_checks
from ridelab.simulation.loop import Trajectory
from ridelab.simulation.metrics import first_index
from ridelab.simulation.scenario import Simulated, simulate_scenario, truth_plant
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


#: The parts the general loop calls by pointer, as the controllers call them: per part, its kernels, the empty
#: stand-ins a controller that does not call it passes, and which controllers call it.
_POINTER_PARTS: tuple[tuple[tuple[str, ...], tuple[str, ...], Callable[[ControllerDesign], bool]], ...] = (
    (("predictive_moves", "solve_compiled"), ("no_moves", "no_solve"), lambda c: c.constrained),
    (("estimate_update", "own_update", "own_predict"), ("no_estimate", "no_own_filter"),
     lambda c: c.feedback == "estimate"),
)  # fmt: skip


def _calls_the_general_loop(d: Design) -> bool:
    """Whether a run of `d` calls the general loop: a nonlinear plant, sensor faults, a constrained MPC, a semi-active
    law or a time-varying filter."""
    sc = d.scenario
    return sc.plant.model == "nonlinear" or bool(sc.faults) or any(
        c.constrained or c.damper_range is not None or c.schedule is not None for c in d.listed()
    )


def _kernel_callers(d: Design) -> dict[str, list[ControllerDesign]]:
    """Each kernel the general loop calls by pointer in a run of `d`, with the controllers (the first of them) whose
    loop calls it: the parts and stand-ins of `_POINTER_PARTS`, and the limits' substeps (or their stand-in) that
    every loop on the plant calls."""
    ctrls = d.listed()
    out: dict[str, list[ControllerDesign]] = {}
    for kernels, stand_ins, calls in _POINTER_PARTS:
        callers = [c for c in ctrls if calls(c)]
        # (a loop that does not call a part passes the part itself when the run compiles it: ridelab.compiled.stand_in)
        out.update(dict.fromkeys(kernels if callers else stand_ins, callers[:1] or ctrls[:1]))
    plant = truth_plant(d)
    out["limit_substeps" if np.isfinite(plant.travel_limit) or plant.lift_off else "no_substeps"] = ctrls[:1]
    return out


def kernels_for(d: Design) -> list[str]:
    """The compiled kernels (`ridelab.compiled.KERNELS`) a run of `d` calls: the road's, the fixed loop and
    the filter schedule (the Monte Carlo check's design-model filter) always; for a nonlinear plant, sensor faults,
    a semi-active law, a time-varying filter or a constrained MPC, the general loop and what it calls by pointer —
    the QP's step and its solver, the filters' step and own recursions, the limits' substeps, or their empty
    stand-ins (a guess on the safe side costs a load, not a result).
    """
    sc = d.scenario
    road = ["ar1"] if d.road_input == "held" else ["road_pieces", "road_assemble"]  # (the held ISO road's samples)
    if sc.road.varying_speed:
        road = ["piece_steps"]  # (the road in distance at the speed profile, ridelab.roads.varying)
    names = [*(road if sc.road.random else []), "linear_steps", "gain_schedule"]
    if not _calls_the_general_loop(d):
        return names
    return [*names, "plant_loop", *_kernel_callers(d)]


def kernel_warmups(d: Design, names: Sequence[str] | None = None) -> list[Callable[[], Any]]:
    """Tiny calls that compile the kernels `names` (default `kernels_for`; each compile writes numba's on-disk
    cache), one kernel each, longest first, for a caller whose cache misses them to run side by side in worker
    processes (`ridelab.parallel.in_pool`): the
    road's (a 3-step road), the fixed loop (3 steps on a held road), the filter schedule (2 steps), and the general
    loop and each function it calls by pointer (3 steps of the scenario's truth plant with a controller that calls
    it, `ridelab.compiled.warm_up`: each part compiles its own kernel and none of the others'). Best effort: a
    kernel they miss compiles on its first real call.
    """
    from ridelab.compiled import warm_up
    from ridelab.control.kalman import gain_schedule
    from ridelab.simulation.draws import wheel_road, wheel_roads
    from ridelab.simulation.loop import simulate, simulate_plant

    todo = list(dict.fromkeys(kernels_for(d) if names is None else names))
    n = 3
    zero = np.zeros(n)
    held = WheelInputs(t=np.arange(n) * d.dt, front=zero, rear=zero, delay=d.delay, axles=d.vehicle.track_map)
    ctrls = [c for c in d.controllers.values() if c.linear]  # (passive among them)
    filters = [c.kalman for c in d.listed() if c.kalman is not None]
    sc = d.scenario

    def on_plant(controllers: list[ControllerDesign]) -> Callable[[], Any]:
        return lambda: simulate_plant(truth_plant(d), held, d.dt, controllers, None, None, d.signals, 0,
                                      gate=sc.kalman.gate(), partial=sc.kalman.partial_updates)  # fmt: skip

    calls: dict[str, Callable[[], Any]] = {
        "road_pieces": lambda: wheel_roads(d, np.random.default_rng(0), n, 1),
        "linear_steps": lambda: simulate(d.truth, held, d.dt, ctrls, None, d.signals),
        "plant_loop": on_plant(d.listed()[:1]),
        **{name: on_plant(callers) for name, callers in _kernel_callers(d).items()},
    }
    calls["road_assemble"] = calls["ar1"] = calls["road_pieces"]
    calls["piece_steps"] = lambda: wheel_road(d, np.random.default_rng(0), n)
    if filters:
        kf = filters[0]
        calls["gain_schedule"] = lambda: gain_schedule(kf, kf.P_pred, 2, rtol=None)
    road_names = ("road_pieces", "road_assemble", "ar1", "piece_steps")
    road = [k for k in todo if k in road_names]
    parts = [(road, calls[road[0]])] if road else []
    parts += [([k], calls[k]) for k in todo if k not in road_names and k in calls]
    parts.sort(key=lambda part: -sum(_COLD_COMPILE_S.get(k, 1.0) for k in part[0]))  # (longest first: stable)
    return [functools.partial(warm_up, ks, call) for ks, call in parts]


#: Each kernel's cold compile alone [s], roughly (``benchmarks/bench_first_run.py`` on the 2-core machine): only the
#: order of the warm-ups (`kernel_warmups`: longest first, for `ridelab.parallel.in_pool`); one not named counts 1 s.
_COLD_COMPILE_S = {"plant_loop": 10.0, "solve_compiled": 9.5, "own_update": 7.0, "estimate_update": 6.5, "own_predict": 4.0,
                   "linear_steps": 3.5, "gain_schedule": 3.0, "limit_substeps": 2.9,
                   "no_estimate": 2.4, "predictive_moves": 2.3, "road_pieces": 1.5, "road_assemble": 1.3}  # fmt: skip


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
