"""Small compiled building blocks of the loop kernels (numba), shared by `ridelab.simulation.kernels.loop` and
`ridelab.simulation.kernels.linear`: matrix-vector products along a batch axis and record writes, written as loops
(numba's slice assignments, array expressions and BLAS-backed products compile for seconds per call site).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)


#: Floating-point licences of the covariance recursions: reassociation (vectorised dot products) and fused multiply-add;
#: NaN and infinity keep their meaning.
_FAST = {"reassoc", "contract"}


@njit(cache=True)
def _closed(Ad: Array, Bd: Array, K: Array) -> Array:  # pragma: no cover - compiled
    """`Ad - Bd K` in loops (a matrix product here would compile numba's BLAS wrapper: seconds)."""
    n, m = Bd.shape
    out = Ad.copy()
    for i in range(n):
        for j in range(K.shape[1]):
            acc = 0.0
            for k in range(m):
                acc += Bd[i, k] * K[k, j]
            out[i, j] -= acc
    return out




@njit(cache=True)
def _put(dst: Array, k: int, o: int, src: Array) -> None:  # pragma: no cover - compiled
    """`dst[k, :, o : o + R] = src` for `src` (n, R), in loops (a slice assignment compiles numba's general
    broadcasting setitem: seconds of compile per call site).
    """
    for i in range(src.shape[0]):
        for b in range(src.shape[1]):
            dst[k, i, o + b] = src[i, b]


@njit(cache=True)
def _put_value(dst: Array, k: int, o: int, R: int, value: float) -> None:  # pragma: no cover - compiled
    """`dst[k, :, o : o + R] = value`."""
    for i in range(dst.shape[1]):
        for b in range(R):
            dst[k, i, o + b] = value


@njit(cache=True)
def _copy(dst: Array, src: Array) -> None:  # pragma: no cover - compiled
    """`dst[:, :] = src` (2-D)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True)
def _fill(dst: Array, value: float) -> None:  # pragma: no cover - compiled
    """`dst[:, :] = value` (2-D)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = value


#: `_gemv`'s one signature, given: C-contiguous float64 matrices and a plain bool (numba would otherwise compile it
#: once per literal `add`, `True` and `False`, at every caller).
_GEMV_SIGNATURE = "void(float64[:, ::1], float64[:, ::1], float64[:, ::1], boolean)"


@njit(_GEMV_SIGNATURE, cache=True)
def _gemv(A: Array, X: Array, out: Array, add: bool) -> None:  # pragma: no cover - compiled
    """`out = A X` (`add`: `out += A X`) for a batch `X` (n, R), the batch axis innermost (vectorised), no
    allocation; one realisation (`R = 1`): dot products along the rows of `A`.
    """
    n_out, n_in = A.shape
    R = X.shape[1]
    if R == 1:
        for i in range(n_out):
            acc = out[i, 0] if add else 0.0
            for j in range(n_in):
                acc += A[i, j] * X[j, 0]
            out[i, 0] = acc
        return
    if not add:
        for i in range(n_out):
            for b in range(R):
                out[i, b] = 0.0
    for i in range(n_out):
        for j in range(n_in):
            c = A[i, j]
            if c != 0.0:
                for b in range(R):
                    out[i, b] += c * X[j, b]


@njit(cache=True)
def _combined(A: Array, a: float, B: Array, b: float) -> Array:  # pragma: no cover - compiled
    """`a A + b B` (same shapes) in loops (an array expression would compile numba's ufunc machinery: seconds)."""
    out = np.empty(A.shape)
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i, j] = a * A[i, j] + b * B[i, j]
    return out


@njit(cache=True)
def _col(X: Array, b: int, out: Array) -> Array:  # pragma: no cover - compiled
    """Column `b` of `X` (n, R) into the vector `out`."""
    for i in range(X.shape[0]):
        out[i] = X[i, b]
    return out
