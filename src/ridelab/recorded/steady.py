"""The log filter's steady solution (docs/how-to/recorded-data.md: exact, and fast): what the fast exact
filter of `ridelab.recorded.lowrank` needs of a `LogModel` before its first sample.

The filter is the textbook one on `[x_d, o]` (the dynamic states, the sensors' constant offsets) in three exact
pieces:

* **the offsets apart** (two-stage filter: B. Friedland, "Treatment of bias in recursive filtering", IEEE Trans.
  Autom. Control 14(4), 1969; exact for a constant with an independent Gaussian prior). A filter of `x_d` alone, as if
  every offset were 0 (the *bias-free* filter: prior mean `a`, covariance `P`), with the sensitivity `A = d a / d o`;
  its innovation is `nu~ = T o + e` with `T = H A + I` and `e ~ N(0, S~)`, so the offsets' posterior is an
  information sum, `J = P_o0^-1 + sum T' S~^-1 T`, `h = sum T' S~^-1 nu~`, `o^ = J^-1 h`, and the full filter's
  estimate is `a + A o^` with covariance `P + A J^-1 A'`;
* **the steady covariance**: without its constants the bias-free filter reaches a steady prior `P_bar`, the discrete
  algebraic Riccati equation's solution (`P_bar = F P_f F' + Q`, `P_f = P_bar - P_bar H' S_bar^-1 H P_bar`);
* **its low-rank deviation**: `P = P_bar + L L'` (`L` (n_d, r)). From the stationary prior (`L L' = P_0 - P_bar`, which
  shifts out of the delay line), and after each missing sample (its rows' information not taken: a column per
  missing row), the deviation decays; `r` stays small on a log with scattered gaps and is 0 on a steady stretch.

Everything runs on the dynamic states scaled by their stationary std (`scale`): the model's states span twelve
decades (road heights, their moments over a sample period), and the Riccati solution is accurate to its rounding only
in units where every state is of one size (measured: unscaled, the steady prior's 1e-10 relative residual grew to 7e-5
in the reported variances).

The Riccati equation is solved by the structure-preserving doubling algorithm (E. K.-W. Chu, H.-Y. Fan, W.-W. Lin,
"A structure-preserving doubling algorithm for continuous-time algebraic Riccati equations", Linear Algebra Appl.
396, 2005; its discrete form, W.-W. Lin and S.-F. Xu, SIAM J. Matrix Anal. Appl. 28(1), 2006), a few dense products
per doubling, then one Newton step (a Stein equation of the closed loop, `scipy.linalg.solve_discrete_lyapunov`) to
the fixed point's rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array
from ridelab.recorded.model import LogModel

__all__ = [
    "SteadyFilter",
    "steady_filter",
    "riccati_doubling",
]

#: The doubling stops when the solution changes by less than this (relative, max norm), or after `DOUBLING_STEPS`.
DOUBLING_RTOL = 1e-15
DOUBLING_STEPS = 80


@dataclass(frozen=True)
class SteadyFilter:
    """The steady solution of a log model's bias-free filter, in scaled dynamic states (module docstring).

    Parameters
    ----------
    scale : array, shape (n_d,)
        The dynamic states' stationary std [SI]: scaled state `z = x / scale`.
    P_bar : array, shape (n_d, n_d)
        The steady prior covariance (scaled).
    PHt : array, shape (n_d, m)
        `P_bar H'` (scaled `H`).
    S_bar : array, shape (m, m)
        `H P_bar H' + R` [sensor units^2].
    L0 : array, shape (n_d, r0)
        The stationary prior's deviation: `L0 L0' = P_0 - P_bar` (scaled).
    Pf_report : array, shape (n_report,)
        `diag(E P_f E')` of the reported rows on the dynamic states at the steady posterior [SI^2].
    iterations : int
        Doublings taken.
    residual : float
        The Riccati residual after the Newton step, relative to `max |P_bar|`.
    """

    scale: Array
    P_bar: Array
    PHt: Array
    S_bar: Array
    L0: Array
    Pf_report: Array
    iterations: int
    residual: float


def riccati_doubling(A: Array, G: Array, H: Array) -> tuple[Array, int]:
    """The stabilising solution `X` of `X = A' X A - A' X B (R + B' X B)^-1 B' X A + Q` by doubling.

    With `A_0 = A`, `G_0 = B R^-1 B'`, `H_0 = Q`:

    ```text
    W = I + G_k H_k
    A_k+1 = A_k W^-1 A_k,   G_k+1 = G_k + A_k W^-1 G_k A_k',   H_k+1 = H_k + A_k' H_k W^-1 A_k
    ```

    `H_k -> X` quadratically (Lin and Xu 2006, module docstring).

    Parameters
    ----------
    A : array, shape (n, n)
        The transition (for a filter's prior: `F'`).
    G : array, shape (n, n)
        `B R^-1 B'` (for a filter: `H' R^-1 H`).
    H : array, shape (n, n)
        `Q`.

    Returns
    -------
    X : array, shape (n, n)
        The solution (symmetric).
    iterations : int
        Doublings taken.
    """
    n = A.shape[0]
    eye = np.eye(n)
    for it in range(1, DOUBLING_STEPS + 1):
        W = eye + G @ H
        WA = np.linalg.solve(W, A)
        WG = np.linalg.solve(W, G)
        A, G, H_new = A @ WA, G + A @ WG @ A.T, H + A.T @ H @ WA
        G = 0.5 * (G + G.T)
        H_new = 0.5 * (H_new + H_new.T)
        change = float(np.abs(H_new - H).max()) / max(float(np.abs(H_new).max()), 1e-300)
        H = H_new
        if change <= DOUBLING_RTOL:
            return H, it
    return H, DOUBLING_STEPS


def _dense_dynamics(model: LogModel, scale: Array) -> tuple[Array, Array]:
    """The scaled dynamic transition `F` and process noise `Q` (n_d, n_d) of `model`."""
    nd = model.n_dynamic
    F_all, _, Q_all = model.dense_transition()  # (the core rows never read an offset)
    F, Q = F_all[:nd, :nd], Q_all[:nd, :nd]
    return F * scale[None, :] / scale[:, None], Q / np.outer(scale, scale)


def steady_filter(model: LogModel) -> SteadyFilter:
    """The steady solution of `model`'s bias-free filter (module docstring).

    Parameters
    ----------
    model : LogModel
        The estimator's model (with its stationary prior: `log_model(..., prior=True)`).

    Returns
    -------
    SteadyFilter
        In scaled dynamic states.

    Raises
    ------
    ValueError
        A model whose dynamic prior is not positive on its diagonal (built without its prior).
    """
    import scipy.linalg as sla

    nd = model.n_dynamic
    var0 = np.diag(model.P0)[:nd]
    if not np.all(var0 > 0):
        raise ValueError("the log model has no stationary prior (log_model(..., prior=True))")
    scale = np.sqrt(var0)
    F, Q = _dense_dynamics(model, scale)
    H = model.H[:, :nd] * scale[None, :]
    R = model.R
    P, iterations = riccati_doubling(F.T, H.T @ (H / R[:, None]), Q)
    # one Newton step: the fixed point's error D solves D = F_cl D F_cl' + (Ric(P) - P)
    S = H @ P @ H.T + np.diag(R)
    K = np.linalg.solve(S, H @ P).T
    ric = F @ (P - K @ S @ K.T) @ F.T + Q
    F_cl = F - F @ K @ H
    D = sla.solve_discrete_lyapunov(F_cl, ric - P)
    P = P + 0.5 * (D + D.T)
    S = H @ P @ H.T + np.diag(R)
    K = np.linalg.solve(S, H @ P).T
    Pf = P - K @ S @ K.T
    residual = float(np.abs(F @ Pf @ F.T + Q - P).max() / np.abs(P).max())
    w, V = np.linalg.eigh(model.P0[:nd, :nd] / np.outer(scale, scale) - P)
    keep = w > 0.0  # (P_0 >= P_bar: what is below 0 is rounding)
    E = model.report[:, :nd] * scale[None, :]
    return SteadyFilter(
        scale=scale, P_bar=P, PHt=P @ H.T, S_bar=0.5 * (S + S.T), L0=np.ascontiguousarray(V[:, keep] * np.sqrt(w[keep])),
        Pf_report=np.einsum("ij,jk,ik->i", E, Pf, E), iterations=iterations, residual=residual,
    )  # fmt: skip
