"""Kalman filter for the road-augmented design model (paper section 3, docs/explanation/method.md#kalman-filter).

Discrete design model (zero-order hold on `u`, Van Loan for the road's
white noise):

```text
xa[k+1] = Ad xa[k] + Bd u[k] + w[k],   E[w w'] = Qd
y[k]    = Cy xa[k] + Dy u[k-1] + v[k], E[v v'] = Rv
```

Filter, corrected from the paper (docs/explanation/method.md#kalman-filter):

```text
predict:  x(k|k-1) = Ad x(k-1|k-1) + Bd u(k-1)
          P(k|k-1) = Ad P(k-1|k-1) Ad' + Qd
update:   S = Cy P(k|k-1) Cy' + Rv,   L = P(k|k-1) Cy' S^-1
          x(k|k)  = x(k|k-1) + L [y(k) - Cy x(k|k-1) - Dy u(k-1)]
          P(k|k)  = (I - L Cy) P(k|k-1) (I - L Cy)' + L Rv L'   (Joseph)
```

Timing in one period: sample `y(k)` (the force `u(k-1)` still acts),
update, compute `u(k) = -K x(k|k)`, hold it over `[t_k, t_k + dt)`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ridelab.control.lq import dare_residual as dare_residual_control
from ridelab.control.lq import describe_mode
from ridelab.errors import DesignError
from ridelab.models.design import DesignModel
from ridelab.models.statespace import Array, van_loan, zoh

__all__ = [
    "DiscreteDesign", "discretise", "KalmanDesign", "kalman", "joseph", "steady_state_filter", "GainSchedule",
    "gain_schedule", "check_detectable", "dare_residual",
]


@dataclass(frozen=True)
class DiscreteDesign:
    """Exact discretisation of a `DesignModel`.

    Parameters
    ----------
    Ad : array, shape (n, n)
        State transition over one step.
    Bd : array, shape (n, n_forces)
        Zero-order hold on the forces.
    Qd : array, shape (n, n)
        Process noise covariance per step (Van Loan).
    dt : float
        Sample period [s].
    states : tuple of str
        Names of the design states.
    inputs : tuple of str
        Names of the forces.
    road_model : str
        `"continuous"` or `"held"` (see `discretise`).
    road_states : tuple of str
        The design states that are road heights, in road-input order.
    preview_states : tuple of str
        The road model's states without a truth counterpart (a preview model's).
    """

    Ad: Array
    Bd: Array
    Qd: Array
    dt: float
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    road_model: str = "continuous"
    road_states: tuple[str, ...] = ()
    preview_states: tuple[str, ...] = ()


#: Road models of the discrete design model.
ROAD_MODELS = ("continuous", "held")


def discretise(model: DesignModel, dt: float, road_model: str = "continuous") -> DiscreteDesign:
    """Discretise the design model exactly with step `dt`.

    `"continuous"` (docs/explanation/method.md#kalman-filter): zero-order hold on the forces, Van Loan for the
    road's white noise on the whole augmented model, so the road moves
    continuously within a step. `"held"`: the road heights are held over the
    step like the forces — the vehicle block is `[Phi, Gr]` of the ZOH
    vehicle and only the road states carry noise (their exact AR(1)
    transition); this is the truth plant of docs/explanation/method.md#truth-plant exactly.

    Parameters
    ----------
    model : DesignModel
        The road-augmented design model.
    dt : float
        Sample period [s].
    road_model : str
        `"continuous"` or `"held"`.

    Returns
    -------
    DiscreteDesign
        `Ad`, `Bd`, `Qd` and the names.
    """
    sys = model.sys
    iu = sys.input_index(sys.forces)
    if road_model == "continuous":
        Ad, Bd = zoh(sys.A, sys.B[:, iu], dt)
        _, Qd = van_loan(sys.A, model.process_noise, dt)
    elif road_model == "held":
        ir = sys.state_index(model.road_model_states)
        iv = [i for i in range(len(sys.states)) if i not in ir]
        Av = sys.A[np.ix_(iv, iv)]
        Bvr = np.hstack([sys.B[np.ix_(iv, iu)], sys.A[np.ix_(iv, ir)]])
        Phi, G = zoh(Av, Bvr, dt)
        Phi_r, Qd_r = van_loan(sys.A[np.ix_(ir, ir)], model.process_noise[np.ix_(ir, ir)], dt)
        n = len(sys.states)
        Ad = np.zeros((n, n))
        Ad[np.ix_(iv, iv)] = Phi
        Ad[np.ix_(iv, ir)] = G[:, len(iu) :]
        Ad[np.ix_(ir, ir)] = Phi_r
        Bd = np.zeros((n, len(iu)))
        Bd[iv] = G[:, : len(iu)]
        Qd = np.zeros((n, n))
        Qd[np.ix_(ir, ir)] = Qd_r
    else:
        raise ValueError(f"road_model must be one of {ROAD_MODELS}, got {road_model!r}")
    return DiscreteDesign(Ad=Ad, Bd=Bd, Qd=Qd, dt=dt, states=sys.states, inputs=sys.forces, road_model=road_model,
                          road_states=model.road_states, preview_states=model.preview_states)  # fmt: skip


@dataclass(frozen=True)
class KalmanDesign:
    """Steady-state Kalman filter and the model it was designed for.

    Parameters
    ----------
    model : DiscreteDesign
        The discrete design model.
    Cy : array, shape (n_sensors, n)
        Sensor rows on the design state.
    Dy : array, shape (n_sensors, n_forces)
        Force feed-through (accelerometers).
    Rv : array, shape (n_sensors, n_sensors)
        Sensor noise covariance.
    L : array, shape (n, n_sensors)
        Filter (update) gain.
    P_pred : array, shape (n, n)
        Steady `P(k|k-1)` (DARE).
    P_filt : array, shape (n, n)
        Steady `P(k|k)` (Joseph form).
    sensors : tuple of str
        The sensor names, in measurement order.
    noise_std : tuple of float
        Sensor noise standard deviations [sensor units].
    """

    model: DiscreteDesign
    Cy: Array
    Dy: Array
    Rv: Array
    L: Array
    P_pred: Array
    P_filt: Array
    sensors: tuple[str, ...]
    noise_std: tuple[float, ...]

    @property
    def predicted_std(self) -> Array:
        """Square root of the diagonal of `P(k|k)`, shape (n,)."""
        return np.sqrt(np.maximum(np.diag(self.P_filt), 0.0))  # (exactly known states: 0, not -1e-30)


def check_detectable(Ad: Array, Cy: Array, states: tuple[str, ...], sensors: Sequence[str], tol: float = 1e-9) -> None:
    """PBH test: every mode with `|lambda| >= 1` must be seen by a sensor.

    Parameters
    ----------
    Ad : array, shape (n, n)
        State transition over one step.
    Cy : array, shape (m, n)
        Sensor rows.
    states : tuple of str
        State names (for the message).
    sensors : sequence of str
        Sensor names (for the message).
    tol : float
        Relative tolerance of the rank test.

    Raises
    ------
    DesignError
        Naming the first undetectable mode.
    """
    lam, V = np.linalg.eig(Ad)
    n = Ad.shape[0]
    for j, mu in enumerate(lam):
        if abs(mu) < 1.0 - tol:
            continue
        M = np.vstack([Ad - mu * np.eye(n), Cy])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] < 1e-10 * s[0]:
            raise DesignError(
                "kalman.sensors",
                list(sensors),
                f"mode {describe_mode(V[:, j], states)} (|z| = {abs(mu):.6g}) is not detectable: add a sensor that sees it",
            )


def joseph(P_pred: Array, L: Array, Cy: Array, Rv: Array) -> Array:
    """Joseph-form update `(I - L C) P (I - L C)' + L R L'`, symmetrised.

    Parameters
    ----------
    P_pred : array, shape (n, n)
        Prior covariance `P(k|k-1)`.
    L : array, shape (n, m)
        Update gain.
    Cy : array, shape (m, n)
        Sensor rows.
    Rv : array, shape (m, m)
        Sensor noise covariance.

    Returns
    -------
    array, shape (n, n)
        Posterior covariance `P(k|k)` (positive semi-definite for any gain).
    """
    IKC = np.eye(P_pred.shape[0]) - L @ Cy
    P = IKC @ P_pred @ IKC.T + L @ Rv @ L.T
    return 0.5 * (P + P.T)


def gain(P_pred: Array, Cy: Array, Rv: Array) -> Array:
    """Update gain `L = P Cy' (Cy P Cy' + Rv)^-1`, shape (n, n_sensors)."""
    S = Cy @ P_pred @ Cy.T + Rv
    return np.linalg.solve(S.T, (P_pred @ Cy.T).T).T


def _filter_residual(Ad: Array, Cy: Array, Qd: Array, Rv: Array, P: Array) -> float:
    """Relative residual of the filter DARE `P = Ad (P - P Cy' (Cy P Cy' + Rv)^-1 Cy P) Ad' + Qd`: the control
    DARE's (`ridelab.control.lq.dare_residual`) on the dual pair `(Ad', Cy')`.
    """
    return dare_residual_control(Ad.T, Cy.T, Qd, Rv, np.zeros((Ad.shape[0], Cy.shape[0])), P)


def _doubling(Ad: Array, Cy: Array, Qd: Array, Rv: Array, tol: float = 1e-14, max_iter: int = 64) -> Array:
    """Structure-preserving doubling for the filter DARE (Chu, Fan, Lin 2005).

    On the dual (control-form) data `A0 = Ad'`, `G0 = Cy' Rv^-1 Cy`,
    `H0 = Qd`:

    ```text
    W = I + G H
    A <- A W^-1 A,   G <- G + A W^-1 G A',   H <- H + A' H W^-1 A
    ```

    `H` converges quadratically to `P(k|k-1)`, also when slow modes put the
    estimator poles next to the unit circle (where the Schur method loses its
    reordering).

    Reference: E. K.-W. Chu, H.-Y. Fan, W.-W. Lin, "A structure-preserving
    doubling algorithm for continuous-time algebraic Riccati equations",
    Linear Algebra Appl. 396 (2005); the discrete form in Chu et al., Linear
    Algebra Appl. 386 (2004).
    """
    n = Ad.shape[0]
    A, G, H = Ad.T.copy(), Cy.T @ np.linalg.solve(Rv, Cy), Qd.copy()
    eye = np.eye(n)
    for _ in range(max_iter):
        W = eye + G @ H
        WA = np.linalg.solve(W, A)
        WG = np.linalg.solve(W, G)
        H_new = H + A.T @ H @ WA
        G = G + A @ WG @ A.T
        A = A @ WA
        H_new = 0.5 * (H_new + H_new.T)
        G = 0.5 * (G + G.T)
        done = np.abs(H_new - H).max() <= tol * np.abs(H_new).max()
        H = H_new
        if done:
            break
    return H


def _newton(Ad: Array, Cy: Array, Qd: Array, Rv: Array, P: Array, steps: int = 2) -> Array:
    """Newton (Kleinman-Hewer) refinement of a DARE solution.

    With `Lp = Ad L` from the current `P`, the next iterate solves the
    Stein equation `P = (Ad - Lp Cy) P (Ad - Lp Cy)' + Lp Rv Lp' + Qd`.
    """
    for _ in range(steps):
        Lp = Ad @ gain(P, Cy, Rv)
        F = Ad - Lp @ Cy
        P = sla.solve_discrete_lyapunov(F, Lp @ Rv @ Lp.T + Qd)
        P = 0.5 * (P + P.T)
    return P


#: Largest relative DARE residual accepted from a solver.
DARE_TOL = 1e-10


def steady_state_filter(Ad: Array, Cy: Array, Qd: Array, Rv: Array) -> tuple[Array, Array, Array]:
    """Steady-state filter gain and covariances.

    `P(k|k-1)` is the stabilising solution of the filter DARE

    `P = Ad (P - P Cy' (Cy P Cy' + Rv)^-1 Cy P) Ad' + Qd`

    from scipy's `solve_discrete_are` on the dual pair `(Ad', Cy')`; where
    that fails or leaves a residual above `DARE_TOL` (estimator poles
    within ~1e-4 of the unit circle: slow road, weakly observable heights),
    from the structure-preserving doubling algorithm refined by Newton steps.

    Parameters
    ----------
    Ad : array, shape (n, n)
        State transition over one step.
    Cy : array, shape (m, n)
        Sensor rows.
    Qd : array, shape (n, n)
        Process noise covariance per step.
    Rv : array, shape (m, m)
        Sensor noise covariance.

    Returns
    -------
    L : array, shape (n, m)
        Update gain `P Cy' S^-1`.
    P_pred : array, shape (n, n)
        `P(k|k-1)`.
    P_filt : array, shape (n, n)
        `P(k|k)` (Joseph form).

    Raises
    ------
    numpy.linalg.LinAlgError
        If no solver reaches a stabilising solution with a small residual.
    """
    P: Array | None = None
    try:
        P = sla.solve_discrete_are(Ad.T, Cy.T, Qd, Rv)
        P = 0.5 * (P + P.T)
    except (np.linalg.LinAlgError, ValueError):
        P = None
    if P is None or not _filter_residual(Ad, Cy, Qd, Rv, P) <= DARE_TOL:
        # doubling, and its Newton refinement: whichever leaves the smaller residual (near the unit circle the
        # Lyapunov solves inside Newton can lose what doubling had)
        P_dbl = _doubling(Ad, Cy, Qd, Rv)
        P = min((P_dbl, _newton(Ad, Cy, Qd, Rv, P_dbl)), key=lambda X: _filter_residual(Ad, Cy, Qd, Rv, X))
    L = gain(P, Cy, Rv)
    rho = float(np.abs(np.linalg.eigvals((np.eye(Ad.shape[0]) - L @ Cy) @ Ad)).max())
    # P is positive semi-definite: states the model knows exactly (an actuator force driven by its command)
    # have no uncertainty at all
    psd = np.linalg.eigvalsh(P).min() >= -1e-12 * np.abs(P).max()
    if not (_filter_residual(Ad, Cy, Qd, Rv, P) <= DARE_TOL and rho < 1.0 and psd):
        raise np.linalg.LinAlgError(f"no stabilising solution found (estimator spectral radius {rho:.8f})")
    return L, P, joseph(P, L, Cy, Rv)


def kalman(
    model: DesignModel,
    sensors: Sequence[str],
    noise_std: Sequence[float],
    dt: float,
    road_model: str = "continuous",
    ltr: float = 0.0,
) -> KalmanDesign:
    """Steady-state Kalman filter for the named sensors.

    With loop transfer recovery at the plant input (Doyle & Stein 1979,
    docs/reference/scenario.md) the filter is designed for fictitious white force noise of
    intensity `ltr^2` [N^2 s] at each actuator on top of the road's:
    `Qc = G W G' + ltr^2 Bu Bu'`, discretised by Van Loan like the rest.
    As `ltr` grows the loop at the plant input approaches the full-state
    loop; the filter then no longer models the true noise (its `P` is
    pessimistic).

    Parameters
    ----------
    model : DesignModel
        The road-augmented design model (`ridelab.models.design.road_augmented` or a preview model).
    sensors : sequence of str
        Output names of `model.sys` that are measured.
    noise_std : sequence of float
        White noise std of each sensor [its unit], > 0.
    dt : float
        Sample period [s].
    road_model : str
        `"continuous"` (docs/explanation/method.md#kalman-filter, default) or `"held"`, see `discretise`.
    ltr : float
        Recovery level `q` [N s^0.5], >= 0 (0: the plain filter).

    Returns
    -------
    KalmanDesign
        The discrete model, the steady gain `L`, `P(k|k-1)`, `P(k|k)` and the sensors with their noise.

    Raises
    ------
    DesignError
        If a mode on or outside the unit circle is not detectable or the DARE
        has no stabilising solution.
    """
    sys = model.sys
    iy = sys.output_index(sensors)
    iu = sys.input_index(sys.forces)
    Cy = sys.C[iy]
    Dy = sys.D[np.ix_(iy, iu)]
    if np.any(sys.D[np.ix_(iy, sys.input_index(model.road_noises))] != 0):
        raise ValueError("sensors must not feed white noise through")
    std = np.asarray(noise_std, dtype=float)
    Rv = np.diag(std**2)
    disc = discretise(model, dt, road_model)
    if ltr > 0:
        Bu = sys.B[:, iu]
        _, Q_ltr = van_loan(sys.A, ltr**2 * (Bu @ Bu.T), dt)
        disc = dataclasses.replace(disc, Qd=disc.Qd + Q_ltr)
    check_detectable(disc.Ad, Cy, disc.states, sensors)
    try:
        L, P_pred, P_filt = steady_state_filter(disc.Ad, Cy, disc.Qd, Rv)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(
            "kalman.sensors", list(sensors), f"the filter Riccati equation has no stabilising solution ({exc})"
        ) from None
    return KalmanDesign(
        model=disc,
        Cy=Cy,
        Dy=Dy,
        Rv=Rv,
        L=L,
        P_pred=P_pred,
        P_filt=P_filt,
        sensors=tuple(sensors),
        noise_std=tuple(float(s) for s in std),
    )


@dataclass(frozen=True)
class GainSchedule:
    """The time-varying filter from a prior: data independent, computed once (`gain_schedule`).

    Parameters
    ----------
    L : array, shape (n_s, nx, ny)
        `L[k]` is the update gain at step `k`.
    P_pred : array, shape (n_s + 1, nx, nx)
        `P(k|k-1)`, the last one the prior after the schedule.
    P_filt : array, shape (n_s, nx, nx)
        `P(k|k)` (Joseph form).
    """

    L: Array
    P_pred: Array
    P_filt: Array


def gain_schedule(kf: KalmanDesign, P0: Array, n_steps: int, rtol: float | None = 1e-8) -> GainSchedule:
    """The time-varying filter of `kf` from the prior `P(0|-1) = P0`.

    The one implementation of the recursion is the compiled `ridelab.simulation.kernels.schedule.gain_schedule`,
    which the loop kernel continues where the schedule ends: `S = Cy P Cy' + Rv`, `L = P Cy' S^-1`,
    `P(k|k) = (I - L Cy) P (I - L Cy)' + L Rv L'` (Joseph), `P(k+1|k) = Ad P(k|k) Ad' + Qd`.

    Parameters
    ----------
    kf : KalmanDesign
        The filter (its steady gain is the schedule's limit).
    P0 : array, shape (n, n)
        Prior covariance of the initial estimate.
    n_steps : int
        At most this many gains.
    rtol : float or None
        Stop once `max|L_k - L_ss| <= rtol max|L_ss|` (None: run all `n_steps`).

    Returns
    -------
    GainSchedule
        The gains and covariances until convergence.
    """
    from ridelab.compiled import run_compiled
    from ridelab.simulation.kernels.schedule import gain_schedule as compiled  # (numba imported on first use)

    c = np.ascontiguousarray
    tol = -1.0 if rtol is None else float(rtol * np.abs(kf.L).max())
    args = [c(a, dtype=float) for a in (kf.model.Ad, kf.Cy, kf.model.Qd, kf.Rv, P0)]
    L, Pp, Pf = run_compiled(compiled, [*args, int(n_steps), c(kf.L, dtype=float), tol])
    return GainSchedule(L=L, P_pred=Pp, P_filt=Pf)


def dare_residual(kf: KalmanDesign) -> float:
    """Relative residual of the filter DARE for `P(k|k-1)` (0 for an exact solution).

    Parameters
    ----------
    kf : KalmanDesign
        The filter.

    Returns
    -------
    float
        `max|X| / max|P|` of the DARE written for `P = kf.P_pred`.
    """
    return _filter_residual(kf.model.Ad, kf.Cy, kf.model.Qd, kf.Rv, kf.P_pred)


def start_schedule(kf: KalmanDesign, P0: Array, n_steps: int, rtol: float) -> GainSchedule:
    """The time-varying filter of `kf` from the prior `P0` until its gain is within `rtol` of the steady one, then
    handed over to the steady gain (the schedule's last prior is the steady `P(k|k-1)`: the loop kernel goes on with
    the steady gain there).

    A filter that starts from the stationary prior (a look-ahead road sensor trusted to a millimetre would otherwise
    see its first samples gated out against a prior that claims to know the road) at the cost of `gain_schedule`'s
    first steps only.

    Parameters
    ----------
    kf : KalmanDesign
        The filter.
    P0 : array, shape (n, n)
        Prior covariance of the initial estimate (e.g. the model's stationary covariance).
    n_steps : int
        At most this many gains.
    rtol : float
        Hand over once `max|L_k - L_ss| <= rtol max|L_ss|`.

    Returns
    -------
    GainSchedule
        The gains and covariances, the last prior the steady one.
    """
    sched = gain_schedule(kf, P0, n_steps, rtol=rtol)
    P_pred = sched.P_pred.copy()
    P_pred[-1] = kf.P_pred
    return GainSchedule(L=sched.L, P_pred=P_pred, P_filt=sched.P_filt)

