"""`ridelab estimate` as a library call (docs/how-to/recorded-data.md): read the scenario's log, fit the road level if
asked, filter and smooth, check the model, analyse the reconstructed profile (docs/how-to/recorded-data.md) and
assemble `estimate.json`
(`estimate_log`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.recorded.estimation import Estimate, RoadLevel, consistency, estimate, fit_road_level
from ridelab.recorded.logs import Log, log_from_section
from ridelab.recorded.model import LogModel, log_model
from ridelab.recorded.varying_speed import StepModels, step_speeds, varying_log_model
from ridelab.roads.profiles import RoadProfile
from ridelab.scenario.schema import Scenario

__all__ = ["LogResult", "estimate_log"]


@dataclass(frozen=True)
class LogResult:
    """An estimated log.

    Parameters
    ----------
    scenario : Scenario
        The scenario (with the fitted road level where it was `"auto"`).
    log : Log
        The recorded samples.
    model : LogModel or StepModels
        At the road level used (a varying speed: one transition per step).
    estimate : Estimate
        The filter's and the smoother's output.
    level : RoadLevel or None
        The fit (`[road] gq_n0 = "auto"`), else None.
    check : dict
        `ridelab.recorded.estimation.consistency`.
    profiles : dict of str to RoadProfile
        The smoothed road under each track's front axle along the distance.
    analysis : dict of str to TrackAnalysis or None
        Each profile's analysis (docs/how-to/recorded-data.md); None: too short (`analysis_note`).
    document : dict
        `estimate.json`.
    profile_rows : array of int, shape (n_profile,)
        The samples the profiles have (a vehicle standing still adds none).
    """

    scenario: Scenario
    log: Log
    model: LogModel | StepModels
    estimate: Estimate
    level: RoadLevel | None
    check: dict[str, Any]
    profiles: dict[str, RoadProfile]
    analysis: dict[str, Any] | None
    document: dict[str, Any]
    profile_rows: Array


def estimate_log(sc: Scenario, file: str | None = None) -> LogResult:
    """Estimate the scenario's log (`[log]`; `file` instead of `[log] file` if given).

    Parameters
    ----------
    sc : Scenario
        The scenario with its `[log]` table.
    file : str or None
        The log to read instead of `[log] file`.

    Returns
    -------
    LogResult
        The estimate, its check, the road profiles and `estimate.json`.

    Raises
    ------
    ScenarioError
        A bad log or `[log]` table (one line naming the file, the column or the key).
    """
    from ridelab.roads.roughness import analyse_track

    car = sc.car()
    sensors = tuple(sc.kalman.sensors)
    log = log_from_section(sc.log, sensors, car.system.forces, sc.road.speed_kmh, file)
    spec = sc.road.spec()
    model: LogModel | StepModels
    if log.varying_speed:  # (ridelab.recorded.varying_speed: a model per step at the step's speed)
        u = step_speeds(log)
        model = varying_log_model(car, spec, log.period, u, sensors, sc.kalman.resolved_noise_std(), sc.log.offset_std,
                                  coherence=sc.road.coherence)  # fmt: skip
        distance = np.concatenate([[0.0], np.cumsum(u * log.period)])
        moving = np.concatenate([[True], u > 0])  # (standing: no profile samples)
    else:
        model = log_model(car, spec, log.speed, log.period, sensors, sc.kalman.resolved_noise_std(), sc.log.offset_std,
                          coherence=sc.road.coherence)  # fmt: skip
        distance = log.speed * (log.t - log.t[0])
        moving = np.ones(log.n, dtype=bool)
    level = fit_road_level(model, log) if sc.road.auto else None
    if level is not None:
        model = model.at_level(level.gq_n0)
    est = estimate(model, log)
    check = consistency(est, sensors)
    profiles = {t: RoadProfile(distance=distance[moving], height=est.road[moving, i]) for i, t in enumerate(model.tracks)}
    analysis: dict[str, Any] | None
    note = ""
    try:
        analysis = {t: analyse_track(p, 100.0, f"{log.file} (estimated profile)") for t, p in profiles.items()}
    except ScenarioError as exc:
        analysis, note = None, str(exc)
    doc = document(sc, log, model, est, level, check, analysis, note)
    return LogResult(scenario=sc, log=log, model=model, estimate=est, level=level, check=check, profiles=profiles,
                     analysis=analysis, document=doc, profile_rows=np.flatnonzero(moving))  # fmt: skip


def document(
    sc: Scenario, log: Log, model: LogModel | StepModels, est: Estimate, level: RoadLevel | None, check: dict[str, Any],
    analysis: dict[str, Any] | None, note: str,
) -> dict[str, Any]:  # fmt: skip
    """`estimate.json` (docs/how-to/recorded-data.md), strict JSON (`ridelab.simulation.metrics.strict_json`: a non-finite
    number is null).
    """
    from ridelab.roads.roughness import iso_class_of, mri_document
    from ridelab.simulation.metrics import strict_json

    offsets = {}
    for s in model.sensors:
        j = est.names.index(f"offset_{s}")
        offsets[s] = {"value": float(est.smoothed[0, j]), "std": float(est.smoothed_std[0, j])}
    road = {
        "gq_n0": level.gq_n0 if level else model.gq_n0,
        "gq_n0_ci95": [level.ci95[0], level.ci95[1]] if level else None,
        "iso_class": level.iso_class if level else iso_class_of(model.gq_n0),
        "fitted": level is not None,
    }
    profile: dict[str, Any] | None
    if analysis is None:
        profile = {"note": note}
    else:
        first = next(iter(analysis))
        profile = {**analysis[first].document(), "track": first}
        if len(analysis) > 1:
            profile["right"] = analysis["right"].document()
            profile.update(mri_document(analysis[first].iri, analysis["right"].iri))
    return strict_json({
        "log": log.file,
        "sample_period_s": log.period,
        "n_samples": log.n,
        "lost_rows": log.lost_rows,
        "missing": log.missing(),
        "speed_kmh": log.speed * 3.6,
        "speed": dict(zip(("mean_kmh", "min_kmh", "max_kmh"), [3.6 * v for v in log.speed_range or (log.speed,) * 3],
                          strict=True)),
        "wheelbase_delay_s": model.delay,
        "sensors": list(model.sensors),
        "noise_std": [float(np.sqrt(r)) for r in model.R],
        "road": road,
        "offsets": offsets,
        "consistency": check,
        "profile": profile,
        "log_likelihood": est.log_likelihood,
        "vehicle": sc.vehicle.model,
    })  # fmt: skip
