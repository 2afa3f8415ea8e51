"""A road survey as it comes: one road written the ways profilers write it, analysed all at once.

The example's true profile (`examples/data/profile.csv`, 500 m of class E) is written as ridelab's CSV, as headerless
text with a 3 % grade and an altitude of 412 m, as a Windows export (semicolons, decimal commas, a line of units:
millimetres), as ProVAL's ERD text in feet and inches, unevenly spaced (20-50 mm), and as two wheel paths; plus one
file that is not a profile. `ridelab road FOLDER` analyses them all (worker processes) and writes `summary.csv`: every
readable file gives the same class and the same IRI (the uneven one: the straight lines between its samples, a
little smoother); the broken one is a row with its error.

Run: ``python examples/road_survey.py [OUT]``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from ridelab.cli import app

HERE = Path(__file__).resolve().parent


def write_survey(folder: Path) -> None:
    """The one road in every format (and a file that is not a profile)."""
    folder.mkdir(parents=True, exist_ok=True)
    x, z = np.loadtxt(HERE / "data" / "profile.csv", delimiter=",", skiprows=1, unpack=True)
    rows = zip(x, z, strict=True)
    (folder / "a_ridelab.csv").write_text("distance_m,height_m\n" + "".join(f"{a:.4f},{b:.6f}\n" for a, b in rows))
    (folder / "b_headerless_grade.txt").write_text("".join(f"{a:.4f} {412.0 + 0.03 * a + b:.6f}\n"
                                                           for a, b in zip(x, z, strict=True)))  # fmt: skip
    win = "Strecke;Höhe\nm;mm\n" + "".join(f"{a:.4f};{1000 * b:.3f}\n".replace(".", ",") for a, b in zip(x, z, strict=True))
    (folder / "c_windows.csv").write_bytes(win.encode("latin-1"))
    erd = ["ERDFILEV2.00", f"      1,{x.size:7d},     -1,      1,      5,{(x[1] - x[0]) / 0.3048:13.8f},     -1,",
           "TITLE   example road", "SHORTNAMLeft    ", "UNITSNAMin      ", "XUNITS  ft", "END"]
    (folder / "d_proval.erd").write_text("\n".join(erd + [f"{b / 0.0254:.5f}" for b in z]) + "\n")
    xu = np.cumsum(np.random.default_rng(0).uniform(0.02, 0.05, x.size))
    xu = xu[xu < x[-1]]  # (a profiler sampling by time at a varying speed: 20-50 mm apart)
    (folder / "e_uneven.txt").write_text("".join(f"{a:.4f},{b:.6f}\n" for a, b in zip(xu, np.interp(xu, x, z), strict=True)))
    (folder / "f_two_paths.csv").write_text("distance_m,height_m,height_right_m\n" + "".join(
        f"{a:.4f},{b:.6f},{0.9 * b:.6f}\n" for a, b in zip(x, z, strict=True)))  # fmt: skip
    (folder / "g_notes.txt").write_text("surveyed on a dry day; the profiler's export follows next week\n")


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("ridelab-survey")
    write_survey(out / "survey")
    res = CliRunner().invoke(app, ["road", str(out / "survey"), "--out", str(out / "analysis"), "--no-figures"])
    print(res.output.strip())
    with (out / "analysis" / "summary.csv").open() as fh:
        for row in csv.DictReader(fh):
            name = Path(row["file"]).name
            if row["error"]:
                print(f"{name:22s} error: {row['error'].split(': ', 1)[1]}")
            else:
                mri = f", MRI {float(row['mri_m_per_km']):.3f}" if row["mri_m_per_km"] else ""
                print(f"{name:22s} class {row['iso_class']}, Gd(n0) {float(row['gd_n0_m3']):.4g} m^3, "
                      f"IRI {float(row['iri_m_per_km']):.3f} m/km{mri}")  # fmt: skip


if __name__ == "__main__":
    main()
