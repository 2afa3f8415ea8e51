"""`ridelab road` over many profiles: each file's ISO 8608 fit and IRI (and MRI) in its folder and one summary row
(`ridelab.studies.batch`; docs/reference/outputs.md, "Several files")."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ridelab.studies.batch import FileJob, segment_rows

__all__ = [
    "road_job",
]

#: The summary's columns after `file` (left or only path; the right path's and the MRI empty for one path).
ROAD_COLUMNS = (
    ("length_m", "float64"), ("spacing_m", "float64"), ("iso_class", "string"), ("gd_n0_m3", "float64"),
    ("waviness", "float64"), ("iri_m_per_km", "float64"), ("iso_class_right", "string"), ("gd_n0_right_m3", "float64"),
    ("waviness_right", "float64"), ("iri_right_m_per_km", "float64"), ("mri_m_per_km", "float64"),
)  # fmt: skip
#: The segments table's columns after `file`.
SEGMENT_COLUMNS = ("start_m", "end_m", "iri_m_per_km", "iri_right_m_per_km", "mri_m_per_km")


def road_file(
    file: Path,
    folder: Path,
    segment_m: float,
    lateral: float,
    columns: Sequence[str] | None,
    units: Sequence[str] | None,
    figures: bool,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One profile's analysis written to `folder` (`road.json`, figures) and its summary and segment rows.

    Parameters
    ----------
    file : Path
        The profile.
    folder : Path
        Its output folder.
    segment_m : float
        IRI segment length [m].
    lateral : float
        An OpenCRG file's lateral position [m] (positive left).
    columns : sequence of str or None
        A text table's distance and elevation columns.
    units : sequence of str or None
        A text table's units.
    figures : bool
        Draw the figures.

    Returns
    -------
    row : dict
        The summary columns (`ROAD_COLUMNS`).
    segments : list of dict
        Per IRI segment (`SEGMENT_COLUMNS`).
    """
    from ridelab.outputs import files as report
    from ridelab.roads import roughness

    doc, tracks = roughness.analyse_profile(str(file), segment_m, lateral, columns, units)
    report.write_road(doc, tracks, folder, figures)
    right = doc.get("right")
    iso = doc["iso8608"]
    row: dict[str, Any] = {
        "length_m": doc["length_m"], "spacing_m": doc["spacing_m"], "iso_class": iso["iso_class"],
        "gd_n0_m3": iso["gd_n0_m3"], "waviness": iso["waviness"], "iri_m_per_km": doc["iri_m_per_km"],
    }  # fmt: skip
    if right is not None:
        row.update(iso_class_right=right["iso8608"]["iso_class"], gd_n0_right_m3=right["iso8608"]["gd_n0_m3"],
                   waviness_right=right["iso8608"]["waviness"], iri_right_m_per_km=right["iri_m_per_km"],
                   mri_m_per_km=doc["mri_m_per_km"])  # fmt: skip
    return row, segment_rows(doc)


def road_job(
    segment_m: float = 100.0,
    lateral: float = 0.0,
    columns: Sequence[str] | None = None,
    units: Sequence[str] | None = None,
    figures: bool = True,
) -> FileJob:
    """`ridelab road`'s job for `ridelab.studies.batch.run_files`.

    Parameters
    ----------
    segment_m : float
        IRI segment length [m].
    lateral : float
        An OpenCRG file's lateral position [m] (positive left).
    columns : sequence of str or None
        A text table's distance and elevation columns, by name or 1-based number.
    units : sequence of str or None
        A text table's units (`m`, `mm`, `ft`, `in`).
    figures : bool
        Draw each file's figures.

    Returns
    -------
    FileJob
        The job.
    """
    run = functools.partial(road_file, segment_m=segment_m, lateral=lateral, columns=columns, units=units,
                            figures=figures)  # fmt: skip
    return FileJob(run=run, columns=ROAD_COLUMNS, segment_columns=SEGMENT_COLUMNS)
