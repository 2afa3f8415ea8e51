"""Weight tuning by exact statistics: the Pareto front of comfort, working space and tyre load.

The paper tuned its weights "through repeated debugging". `tune` samples
the five performance weights `q1..q5` and the force weight `r` around the
scenario's values by a scrambled Sobol sequence (`scipy.stats.qmc`,
log-uniform within `x [1/span, span]` of each), designs the LQR for each
point, keeps the scenario's Kalman filter (it does not depend on the weights),
and evaluates the exact stationary statistics of the sampled loop on the
delayed-road truth (`ridelab.control.analysis`) — no simulation noise, about a
millisecond per design.

Objectives (all minimised): comfort — the body acceleration RMS [m/s^2], or
with `comfort="a_w"` the ISO 2631-1 Wk-weighted RMS `a_w` [m/s^2] from the
exact PSD (`ridelab.control.frequency.integrate_psd`, ~30x the cost of the RMS) —, suspension working
space `3 sigma` of the larger deflection [m], dynamic tyre load coefficient
of the worse axle (`kt sigma_tyre / F_static`). Constraints: DLC <=
`max_dlc` (default 1/3), working space <= `max_travel` (default `[plant]
travel_limit` when set), and for an estimating controller a multiloop disk
margin >= `disk_margin` when given (checked on the front, where it matters,
and the front recomputed without the points that fail). The front is the
non-dominated set of the feasible points (Deb et al.'s dominance on three
objectives; a plain pairwise filter is exact at these sizes).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.controllers import PASSIVE, ControllerDesign
from ridelab.control.exact import controller_loop, exact_loop_rms, require_random_road
from ridelab.control.frequency import integrate_psd
from ridelab.control.lq import lqr
from ridelab.control.margins import disk_margin as disk_margin_of
from ridelab.control.scenario import Design
from ridelab.errors import DesignError, ScenarioError
from ridelab.parallel import map_parallel
from ridelab.simulation.metrics import change_pct, worst_dlc

__all__ = ["TuningPoint", "TuningResult", "tune", "non_dominated", "SensorSetResult", "rank_sensors"]

#: Comfort objectives of `tune`.
COMFORT = ("body_acc", "a_w")
#: Most candidate sensors of `tune --sensors` (every subset gets its own filter).
MAX_POOL = 12

#: The tuned keys of `[lqr]`: the five performance weights, then the force weight `r`.


@dataclass(frozen=True)
class TuningPoint:
    """One evaluated design.

    Parameters
    ----------
    lqr : dict
        The `[lqr]` keys of the design (weights and `force`).
    body_acc : float
        Exact RMS body acceleration [m/s^2].
    comfort : float
        The comfort objective: `body_acc`, or `a_w` [m/s^2].
    travel : float
        Working space, 3 sigma of the larger suspension deflection [m].
    dlc : float
        Dynamic tyre load coefficient of the worse axle [-].
    change_pct : dict
        Exact change of every signal against passive [%].
    feasible : bool
        Meets the DLC, travel and (where checked) margin constraints.
    disk_margin : float or None
        Multiloop disk margin, where computed.
    """

    lqr: dict[str, float]
    body_acc: float
    comfort: float
    travel: float
    dlc: float
    change_pct: dict[str, float]
    feasible: bool
    disk_margin: float | None = None

    def objectives(self) -> tuple[float, float, float]:
        """`(comfort, travel, dlc)`."""
        return self.comfort, self.travel, self.dlc

    def as_dict(self) -> dict[str, Any]:
        """JSON form (units: m/s^2, m, -, %)."""
        return {
            "lqr": self.lqr, "body_acc_rms": self.body_acc, "comfort_m_s2": self.comfort, "travel_3sigma_m": self.travel,
            "dlc": self.dlc,
            "change_pct": self.change_pct, "feasible": self.feasible, "disk_margin": self.disk_margin,
        }  # fmt: skip


@dataclass(frozen=True)
class TuningResult:
    """Result of `tune`.

    Parameters
    ----------
    points : list of TuningPoint
        Every stable design evaluated.
    front : list of int
        Indices into `points` of the feasible non-dominated designs, by comfort.
    reference : TuningPoint
        The scenario's own weights, evaluated alike.
    passive : TuningPoint
        The passive suspension.
    best : int or None
        The front design that beats `reference` on comfort at no more travel and tyre load (the most comfortable
        such), if any.
    constraints : dict
        `max_dlc`, `max_travel_m`, `disk_margin`.
    evaluations_per_s : float
        Designs designed and evaluated per second.
    unstable : int
        Sampled designs whose sampled loop was unstable or could not be designed.
    vertical : str
        The vehicle's vertical comfort signal (the body acceleration) whose change the verdict quotes.
    comfort : str
        The comfort objective, `"body_acc"` (RMS) or `"a_w"` (ISO 2631-1 Wk).
    """

    points: list[TuningPoint]
    front: list[int]
    reference: TuningPoint
    passive: TuningPoint
    best: int | None
    constraints: dict[str, float | None]
    evaluations_per_s: float
    unstable: int
    vertical: str
    comfort: str = "body_acc"

    def verdict(self) -> str:
        """One line: whether the front beats the scenario's weights, with numbers either way."""
        ref = self.reference
        if self.best is not None:
            b = self.points[self.best]
            return (
                f"beats the scenario's weights: {self.comfort} {b.comfort:.4g} vs {ref.comfort:.4g} m/s^2 "
                f"({self.vertical} {b.change_pct[self.vertical]:+.2f} vs {ref.change_pct[self.vertical]:+.2f} % vs passive) "
                f"at travel "
                f"{1e3 * b.travel:.1f} <= {1e3 * ref.travel:.1f} mm and DLC {b.dlc:.3f} <= {ref.dlc:.3f}"
            )
        if not self.front:
            least = min(self.points, key=lambda p: p.dlc) if self.points else None
            dlc = f"; the smallest DLC reached is {least.dlc:.3f} (passive {self.passive.dlc:.3f})" if least else ""
            return f"no sampled design meets the constraints {self.constraints}{dlc}"
        return (
            f"no front design beats the scenario's weights ({self.comfort} {ref.comfort:.4g} m/s^2, travel "
            f"{1e3 * ref.travel:.1f} mm, DLC {ref.dlc:.3f}) on comfort at no more travel and tyre load"
        )

    def as_dict(self) -> dict[str, Any]:
        """`tune.json`."""
        return {
            "constraints": self.constraints,
            "comfort": self.comfort,
            "reference": self.reference.as_dict(),
            "passive": self.passive.as_dict(),
            "front": [self.points[i].as_dict() for i in self.front],
            "best": None if self.best is None else self.points[self.best].as_dict(),
            "verdict": self.verdict(),
            "n_points": len(self.points),
            "unstable": self.unstable,
            "evaluations_per_s": self.evaluations_per_s,
        }


def _evaluate(
    d: Design, ctrl: ControllerDesign, lq: dict[str, float], passive: dict[str, float], comfort: str = "body_acc"
) -> TuningPoint | None:
    loop = controller_loop(d, ctrl)
    if np.abs(np.linalg.eigvals(loop.A)).max() >= 1.0:
        return None
    rms = exact_loop_rms(d, ctrl)
    return _point(d, ctrl, rms, lq, change_pct(rms, passive, d.change_signals), comfort)


def _point(
    d: Design, ctrl: ControllerDesign, rms: dict[str, float], lq: dict[str, float], change: dict[str, float], comfort: str
) -> TuningPoint:
    dlc = worst_dlc(d.vehicle.corners, rms)
    travel = 3.0 * max(rms[c.suspension] for c in d.vehicle.corners)
    vertical = d.vehicle.comfort["vertical"]  # (the body acceleration)
    value = rms[vertical] if comfort == "body_acc" else iso_a_w(d, ctrl)
    return TuningPoint(lqr=lq, body_acc=rms[vertical], comfort=value, travel=travel, dlc=dlc, change_pct=change,
                       feasible=True)  # fmt: skip


def iso_a_w(d: Design, ctrl: ControllerDesign) -> float:
    """Exact ISO 2631-1 frequency-weighted (Wk) RMS of the body acceleration [m/s^2], as `metrics.json`'s `a_w`."""
    vertical = d.vehicle.comfort["vertical"]
    loop = controller_loop(d, ctrl, (vertical,))
    return float(np.sqrt(integrate_psd(loop, d.road, d.speed, d.delay, {vertical: "Wk"})[vertical]))


def non_dominated(objectives: np.ndarray) -> np.ndarray:
    """Find the rows no other row dominates (all objectives minimised).

    Parameters
    ----------
    objectives : array, shape (n, n_objectives)
        One row per design.

    Returns
    -------
    array of int, shape (k,)
        The indices of the non-dominated rows.
    """
    F = np.asarray(objectives, dtype=float)
    keep = np.ones(F.shape[0], dtype=bool)
    for i in range(F.shape[0]):
        if not keep[i]:
            continue
        dominated_by = np.all(F <= F[i], axis=1) & np.any(F < F[i], axis=1)
        if dominated_by.any():
            keep[i] = False
    return np.flatnonzero(keep)


def tune(
    d: Design,
    controller: str = "lqg",
    n_points: int = 1000,
    seed: int = 0,
    span: float = 100.0,
    force_span: float = 10.0,
    max_dlc: float = 1.0 / 3.0,
    max_travel: float | None = None,
    disk_margin: float | None = None,
    comfort: str = "body_acc",
) -> TuningResult:
    """Sobol search of the weights with exact statistics; the Pareto front (see the module doc).

    Parameters
    ----------
    d : Design
        The scenario's design (its filter and truth are kept).
    controller : str
        A listed controller of kind `lqr` or `lqg` (its `[lqr]` keys are the centre).
    n_points : int
        Designs sampled.
    seed : int
        Scrambling seed of the Sobol sequence.
    span : float
        Each performance weight ranges over `x [1/span, span]`.
    force_span : float
        The force weight `r` ranges over `x [1/force_span, force_span]`.
    max_dlc : float
        DLC limit [-].
    max_travel : float or None
        Working-space limit [m] (default `[plant] travel_limit`).
    disk_margin : float or None
        Least multiloop disk margin (estimating controllers).
    comfort : str
        `"body_acc"` (RMS body acceleration) or `"a_w"` (ISO 2631-1 Wk-weighted RMS).

    Returns
    -------
    TuningResult
        Every design, the feasible Pareto front and the recommendation.

    Raises
    ------
    ScenarioError
        For a controller that is not listed or not an `lqr`/`lqg` kind, or bad ranges.
    """
    if controller not in d.controllers or d.controllers[controller].kind not in ("lqr", "lqg"):
        kinds = [c.name for c in d.listed() if c.kind in ("lqr", "lqg")]
        raise ScenarioError("--controller", controller, f"a listed controller of kind lqr or lqg: {kinds}")
    if n_points < 2 or span < 1 or force_span < 1:
        raise ScenarioError("--points", n_points, "at least 2 points, spans >= 1")
    if comfort not in COMFORT:
        raise ScenarioError("--comfort", comfort, f"one of {list(COMFORT)}")
    require_random_road(d, "ridelab tune")
    base = d.controllers[controller]
    travel_limit = max_travel if max_travel is not None else d.scenario.plant.travel_limit
    lq0 = d.scenario.lqr_for(controller)
    centre = {**d.weights(lq0), "force": lq0.force}
    passive_rms = exact_loop_rms(d, PASSIVE)
    passive = _point(d, PASSIVE, passive_rms, {}, dict.fromkeys(d.change_signals, 0.0), comfort)
    reference = _evaluate(d, base, centre, passive_rms, comfort)
    if reference is None:
        raise DesignError(f"controller.{controller}", controller, "the scenario's own design is unstable")
    from scipy.stats import qmc

    m = int(np.ceil(np.log2(max(n_points, 2))))
    tuned = (*d.vehicle.performance, "force")  # the weights of the performance outputs, then r
    u = qmc.Sobol(d=len(tuned), scramble=True, seed=seed).random_base2(m)[:n_points]
    spans = np.array([span] * len(d.vehicle.performance) + [force_span])
    log_centre = np.log10([max(centre[k], 1e-30) for k in tuned])
    samples = 10.0 ** (log_centre + (2.0 * u - 1.0) * np.log10(spans))
    points: list[TuningPoint] = []
    unstable = 0
    t0 = time.perf_counter()

    def one(row: np.ndarray) -> TuningPoint | None:
        lq = {k: float(v) for k, v in zip(tuned, row, strict=True)}
        try:
            K = lqr(d.model.forces, {k: lq[k] for k in d.vehicle.performance}, lq["force"]).K
        except DesignError:
            return None
        return _evaluate(d, dataclasses.replace(base, K=K), lq, passive_rms, comfort)

    for p in map_parallel(one, samples):  # (a process per core)
        if p is None:
            unstable += 1
            continue
        ok = p.dlc <= max_dlc and (travel_limit is None or p.travel <= travel_limit)
        points.append(dataclasses.replace(p, feasible=ok))
    rate = len(samples) / max(time.perf_counter() - t0, 1e-9)
    front = _front(d, base, points, disk_margin)
    best = beating(points, front, reference)
    return TuningResult(
        points=points, front=front, reference=reference, passive=passive, best=best,
        constraints={"max_dlc": max_dlc, "max_travel_m": travel_limit, "disk_margin": disk_margin},
        evaluations_per_s=rate, unstable=unstable, vertical=d.vehicle.comfort["vertical"], comfort=comfort,
    )  # fmt: skip


def beating(points: list[TuningPoint], front: list[int], reference: TuningPoint) -> int | None:
    """The most comfortable front design, better than `reference` on comfort at no more travel and DLC.

    (If any sampled design beats the reference so, a front design does too: the front dominates every feasible point.)
    """
    better = [
        i for i in front
        if points[i].comfort < reference.comfort and points[i].travel <= reference.travel and points[i].dlc <= reference.dlc
    ]  # fmt: skip
    return min(better, key=lambda i: points[i].comfort) if better else None


def _front(d: Design, base: ControllerDesign, points: list[TuningPoint], target: float | None) -> list[int]:
    """Feasible non-dominated points by comfort; with a margin target, checked on the front until all pass."""
    alive = [i for i, p in enumerate(points) if p.feasible]
    while alive:
        idx = [alive[j] for j in non_dominated(np.array([points[i].objectives() for i in alive]))]
        if target is None or not base.estimates:
            return sorted(idx, key=lambda i: points[i].comfort)
        failed = []
        for i in idx:
            if points[i].disk_margin is None:
                p = points[i]
                K = lqr(d.model.forces, {k: p.lqr[k] for k in d.vehicle.performance}, p.lqr["force"]).K
                points[i] = dataclasses.replace(p, disk_margin=disk_margin_of(d.truth, dataclasses.replace(base, K=K), d.dt))
            margin = points[i].disk_margin
            if margin is not None and margin < target:
                points[i] = dataclasses.replace(points[i], feasible=False)
                failed.append(i)
        if not failed:
            return sorted(idx, key=lambda i: points[i].comfort)
        alive = [i for i in alive if i not in failed]
    return []


@dataclass(frozen=True)
class SensorSetResult:
    """One sensor set of `rank_sensors`.

    Parameters
    ----------
    sensors : tuple of str
        The sensors of the set.
    body_acc_change_pct : float or None
        Exact LQG body-acceleration change vs passive [%] (None: no filter).
    disk_margin : float or None
        Multiloop disk margin at the plant input of that LQG.
    note : str
        Why there is no design ("" when there is one).
    """

    sensors: tuple[str, ...]
    body_acc_change_pct: float | None
    disk_margin: float | None
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON form (units: %, -)."""
        return {
            "sensors": list(self.sensors), "body_acc_change_pct": self.body_acc_change_pct,
            "disk_margin": self.disk_margin, "note": self.note,
        }  # fmt: skip


def rank_sensors(
    d: Design,
    controller: str = "lqg",
    candidates: tuple[str, ...] | None = None,
    tolerance_pp: float = 1.0,
    min_margin: float | None = None,
) -> tuple[list[SensorSetResult], SensorSetResult | None]:
    """Every non-empty subset of the sensors, ranked by the comfort its LQG reaches, then by margin.

    Each subset gets its Kalman filter (the default noise of each sensor, the controller's road model and
    recovery level) with the controller's LQR gain; sets the filter cannot be designed on (a mode no
    sensor sees) are listed with the reason. Exact statistics and exact margins, no simulation.

    Parameters
    ----------
    d : Design
        The scenario's design.
    controller : str
        An estimating controller of the scenario (its gain and filter options).
    candidates : tuple of str or None
        The sensors to choose from (default: all eight).
    tolerance_pp : float
        The recommendation: the smallest set within this many percentage points of the best.
    min_margin : float or None
        And, if given, with at least this disk margin.

    Returns
    -------
    ranked : list of SensorSetResult
        Best comfort first, then the sets without a filter.
    recommended : SensorSetResult or None
        The fewest sensors within `tolerance_pp` of the best.
    """
    from itertools import combinations

    from ridelab.control.kalman import kalman
    from ridelab.scenario.schema import DEFAULT_NOISE_STD

    require_random_road(d, "ridelab tune --sensors")
    base = d.controllers.get(controller)
    if base is None or not base.estimates:
        raise ScenarioError("--controller", controller, f"an estimating controller: {[c.name for c in d.estimating()]}")
    kal = d.scenario.kalman_for(controller)
    q = base.facts.get("ltr", {}).get("level", 0.0)
    model = base.model if base.model is not None else d.model
    pool = d.vehicle.sensors if candidates is None else candidates
    if not pool or not set(pool) <= set(d.vehicle.sensors):
        raise ScenarioError("--pool", ",".join(pool), f"comma-separated sensors from {', '.join(d.vehicle.sensors)}")
    if len(pool) > MAX_POOL:  # (2^n - 1 filters: the full car's 15 sensors would be 32767 designs)
        raise ScenarioError("--pool", ",".join(pool), f"at most {MAX_POOL} candidate sensors ({2**MAX_POOL - 1} subsets): "
                            "give --pool")  # fmt: skip
    passive = exact_loop_rms(d, PASSIVE)

    def one(subset: tuple[str, ...]) -> SensorSetResult:
        try:
            kf = kalman(model, subset, [DEFAULT_NOISE_STD[s] for s in subset], d.dt, kal.road_model, ltr=q)
        except DesignError as exc:
            return SensorSetResult(subset, None, None, str(exc).split(": ", 2)[-1])
        ctrl = dataclasses.replace(base, kalman=kf, schedule=None)
        if np.abs(np.linalg.eigvals(controller_loop(d, ctrl).A)).max() >= 1.0:
            return SensorSetResult(subset, None, None, "the sampled LQG loop is unstable")
        vertical = d.vehicle.comfort["vertical"]
        ch = change_pct(exact_loop_rms(d, ctrl), passive, (vertical,))[vertical]
        return SensorSetResult(subset, ch, disk_margin_of(d.truth, ctrl, d.dt))

    subsets = [subset for k in range(1, len(pool) + 1) for subset in combinations(pool, k)]
    out: list[SensorSetResult] = map_parallel(one, subsets)  # (a process per core)
    designed = sorted(
        (r for r in out if r.body_acc_change_pct is not None), key=lambda r: (r.body_acc_change_pct, -(r.disk_margin or 0))
    )
    failed = [r for r in out if r.body_acc_change_pct is None]
    recommended = None
    if designed:
        best = designed[0].body_acc_change_pct
        assert best is not None
        near = [
            r for r in designed
            if r.body_acc_change_pct is not None and r.body_acc_change_pct <= best + tolerance_pp
            and (min_margin is None or (r.disk_margin or 0.0) >= min_margin)
        ]  # fmt: skip
        recommended = min(near, key=lambda r: (len(r.sensors), r.body_acc_change_pct)) if near else None
    return designed + failed, recommended
