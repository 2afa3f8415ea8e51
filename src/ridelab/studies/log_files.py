"""`ridelab estimate` over many logs: each log's estimate in its folder and one summary row — the model check, the
road level with its interval, the offsets and the estimated profile's ISO 8608 fit, IRI and MRI
(`ridelab.studies.batch`; docs/reference/outputs.md, "Several files")."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from ridelab.scenario.schema import Scenario
from ridelab.studies.batch import FileJob, segment_rows

__all__ = [
    "estimate_job",
]

#: The segments table's columns after `file` (the estimated profile's IRI segments).
SEGMENT_COLUMNS = ("start_m", "end_m", "iri_m_per_km", "iri_right_m_per_km", "mri_m_per_km")


def _columns(sensors: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """The summary's columns after `file`."""
    head = (
        ("n_samples", "float64"), ("length_m", "float64"), ("speed_kmh", "float64"), ("consistent", "bool"),
        ("reason", "string"), ("gq_n0_m3", "float64"), ("gq_n0_ci95_low_m3", "float64"),
        ("gq_n0_ci95_high_m3", "float64"), ("road_iso_class", "string"),
    )  # fmt: skip
    offsets = tuple(c for s in sensors for c in ((f"offset_{s}", "float64"), (f"offset_{s}_std", "float64")))
    profile = (
        ("iso_class", "string"), ("gd_n0_m3", "float64"), ("waviness", "float64"), ("iri_m_per_km", "float64"),
        ("iri_right_m_per_km", "float64"), ("mri_m_per_km", "float64"),
    )  # fmt: skip
    return head + offsets + profile


def estimate_file(file: Path, folder: Path, sc: Scenario, figures: bool) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One log's estimate written to `folder` (as `ridelab estimate`) and its summary and segment rows.

    Parameters
    ----------
    file : Path
        The log (CSV or Parquet).
    folder : Path
        Its output folder.
    sc : Scenario
        The scenario (its `[log]` table read for every log).
    figures : bool
        Draw the figures.

    Returns
    -------
    row : dict
        The summary columns.
    segments : list of dict
        Per IRI segment of the estimated profile (`SEGMENT_COLUMNS`).
    """
    from ridelab.outputs import files as report
    from ridelab.recorded import pipeline as log_pipeline

    result = log_pipeline.estimate_log(sc, str(file))
    report.write_estimate(result, folder, figures)
    doc = result.document
    road, check, prof = doc["road"], doc["consistency"], doc["profile"]
    ci = road["gq_n0_ci95"] or [None, None]
    row: dict[str, Any] = {
        "n_samples": float(doc["n_samples"]), "length_m": float(result.log.speed * (result.log.t[-1] - result.log.t[0])),
        "speed_kmh": doc["speed_kmh"], "consistent": bool(check["consistent"]), "reason": check["reason"],
        "gq_n0_m3": road["gq_n0"], "gq_n0_ci95_low_m3": ci[0], "gq_n0_ci95_high_m3": ci[1],
        "road_iso_class": road["iso_class"],
    }  # fmt: skip
    for s, o in doc["offsets"].items():
        row[f"offset_{s}"], row[f"offset_{s}_std"] = o["value"], o["std"]
    segments: list[dict[str, Any]] = []
    if "iso8608" in prof:
        right = prof.get("right")
        row.update(iso_class=prof["iso8608"]["iso_class"], gd_n0_m3=prof["iso8608"]["gd_n0_m3"],
                   waviness=prof["iso8608"]["waviness"], iri_m_per_km=prof["iri_m_per_km"])  # fmt: skip
        if right is not None:
            row.update(iri_right_m_per_km=right["iri_m_per_km"], mri_m_per_km=prof["mri_m_per_km"])
        segments = segment_rows(prof)
    return row, segments


def estimate_job(sc: Scenario, figures: bool = True) -> FileJob:
    """`ridelab estimate`'s job for `ridelab.studies.batch.run_files`.

    Parameters
    ----------
    sc : Scenario
        The scenario: the vehicle, the sensors, the road (its level or `"auto"`) and the `[log]` table that reads
        every log.
    figures : bool
        Draw each log's figures.

    Returns
    -------
    FileJob
        The job.
    """
    return FileJob(run=functools.partial(estimate_file, sc=sc, figures=figures),
                   columns=_columns(tuple(sc.kalman.sensors)), segment_columns=SEGMENT_COLUMNS)  # fmt: skip
