"""The fast CSV writer reads back to exactly what ``numpy.savetxt(fmt="%.9g")`` writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ridelab.outputs.tables import round_significant, write_csv


def test_rounding_is_the_nine_digit_decimal() -> None:
    rng = np.random.default_rng(7)
    x = rng.standard_normal(20000) * np.logspace(-30, 30, 20000)
    x[::97] = 0.0
    x[5], x[6], x[7] = np.nan, np.inf, -np.inf
    r = round_significant(x, 9)
    ref = np.array([float(f"{v:.9g}") for v in x])
    same = np.isnan(ref) == np.isnan(r)
    assert same.all()
    ok = ~np.isnan(ref)
    # |k| <= 22 covers 1e-14 <= |x| < 1e31: the 9-digit decimal exactly; beyond, the value is kept whole
    inside = ok & (np.abs(x) >= 1e-14) & (np.abs(x) < 1e31) | (x == 0) | np.isinf(x)
    assert inside.sum() > 8000
    assert np.array_equal(r[inside], ref[inside])
    assert np.array_equal(r[ok & ~inside], x[ok & ~inside])


def test_file_reads_back_as_savetxt_gives(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    data = rng.standard_normal((500, 6)) * np.array([1e-5, 1e-3, 1.0, 10.0, 1e3, 1e5])
    data[3, 2] = 0.0
    header = ["t", "road_front", "lqg.body_acc", "a", "b", "c"]
    write_csv(tmp_path / "fast.csv", header, data)
    np.savetxt(tmp_path / "ref.csv", data, delimiter=",", header=",".join(header), comments="", fmt="%.9g")
    fast = (tmp_path / "fast.csv").read_text().splitlines()
    assert fast[0] == ",".join(header)
    a = np.loadtxt(fast[1:], delimiter=",")
    b = np.loadtxt(tmp_path / "ref.csv", delimiter=",", skiprows=1)
    assert a.shape == data.shape and np.array_equal(a, b)
