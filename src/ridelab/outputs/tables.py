"""Numeric tables as CSV, fast: 9 significant digits, written by pyarrow's CSV writer.

`numpy.savetxt` formats every number in Python (about 1 s for the paper run's
55 000 x 42 table). Here the values are first rounded to `digits` significant
digits in a few vectorised passes, `round(x 10^k) / 10^k` with
`k = digits - 1 - floor(log10 |x|)`: the power is exact for `|k| <= 22` and
IEEE division is correctly rounded, so the result is the double nearest to the
`digits`-digit decimal, whose shortest representation (what pyarrow writes)
is that decimal. The file reads back to the same numbers as `savetxt(...,
fmt="%.{digits}g")` would give (tested).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)

_POW10 = 10.0 ** np.arange(23)


def round_significant(x: Array, digits: int = 9) -> Array:
    """`x` rounded to `digits` significant decimal digits, same shape (0, NaN, infinities and magnitudes whose
    power of ten is not exact, below about 1e-14 or above 1e30, unchanged).

    Parameters
    ----------
    x : array
        Any shape.
    digits : int
        Significant digits, 1..15.
    """
    x = np.asarray(x, dtype=float)
    ax = np.abs(x)
    e = np.zeros_like(x)
    finite = np.isfinite(x) & (ax > 0)
    np.log10(ax, out=e, where=finite)
    np.floor(e, out=e)
    k = (digits - 1 - e).astype(np.int64)
    exact = finite & (np.abs(k) <= 22)  # beyond (|x| < ~1e-14 or > ~1e30): left as it is (written in full)
    p = _POW10[np.clip(np.abs(k), 0, 22)]
    with np.errstate(invalid="ignore", over="ignore"):
        out = np.where(k >= 0, np.round(x * p) / p, np.round(x / p) * p)
    return np.where(exact, out, x)


def write_csv(path: str | os.PathLike[str], header: Sequence[str], data: Array, digits: int = 9) -> None:
    """Write `data` (n_rows, n_columns) under a one-line `header` (no quotes) as CSV with `digits` significant
    digits per number.
    """
    import pyarrow as pa
    import pyarrow.csv as pcsv

    cols = np.asfortranarray(round_significant(data, digits))
    table = pa.table({f"c{j}": cols[:, j] for j in range(cols.shape[1])})
    with open(path, "wb") as f:
        f.write((",".join(header) + "\n").encode("utf-8"))
        pcsv.write_csv(table, f, write_options=pcsv.WriteOptions(include_header=False))
