"""The continuous road under the wheels, sampled without error: each step's path integrals drawn from their
joint Gaussian law, and the bridges that refine them (docs/explanation/method.md#truth-plant).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import PSD_RTOL, Array, psd_factor
from ridelab.roads.inputs import RoadDrive, WheelInputs, split_delay
from ridelab.roads.spec import RoadSpec, TrackSource, ou_source

__all__ = [
    "continuous_wheel_inputs",
]


@dataclass(frozen=True)
class PathIntegralLaw:
    """Joint Gaussian law of the road over one interval of length `ell` and its path integrals.

    Over `[t, t + ell]` with `q(t) = q0` given, the vector
    `w = [y_f, y_r, q(t + ell)]` with `y_j = int_0^ell e^{A (ell - s)} b_j q(t + s) ds`
    (`b_j` the plant's road column `j`) is Gaussian with mean `gamma q0` and
    covariance `cov`. Both follow from one exponential of the augmented system
    `d/dt [y_f; y_r; q] = [[A, 0, b_f], [0, A, b_r], [0, 0, -a]] [y_f; y_r; q] + [0; 0; b] w(t)`
    by Van Loan's method.

    Parameters
    ----------
    ell : float
        Interval length [s].
    gamma : array, shape (2 n + 1,)
        Conditional mean per metre of `q0` (a road of `m` states, `source_law`: shape (2 n + m, m), per
        unit of its start state).
    cov : array, shape (2 n + 1, 2 n + 1)
        Conditional covariance [state units^2, m^2] (`2 n + m` for `m` states).
    sqrt_cov : array, shape (2 n + 1, r)
        `S` with `S S' = cov`: the eigen-factor of numerical rank `r` (components below 1e-15 of the largest
        are dropped: they are below double precision, and the path integrals over a short interval have few that are
        not; `ell = 0`: `r = 0`).
    exp_a : array, shape (n, n)
        `e^{A ell}`.
    """

    ell: float
    gamma: Array
    cov: Array
    sqrt_cov: Array
    exp_a: Array


def path_integral_law(spec: RoadSpec, speed: float, A: Array, B_road: Array, ell: float) -> PathIntegralLaw:
    """The `PathIntegralLaw` of the ISO (OU) road over an interval of length `ell` [s] (`ell = 0` allowed):
    `source_law` of `ou_source`, with `gamma` a vector (the road has one state).

    Parameters
    ----------
    spec : RoadSpec; speed : float [m/s]
    A : array, shape (n, n)
        Plant matrix [1/s].
    B_road : array, shape (n, 2)
        Plant columns of the front and rear road heights.
    ell : float
        [s].
    """
    law = source_law(ou_source(spec, speed), A, B_road, ell)
    return PathIntegralLaw(ell=law.ell, gamma=law.gamma[:, 0].copy(), cov=law.cov, sqrt_cov=law.sqrt_cov, exp_a=law.exp_a)


def source_law(source: TrackSource, A: Array, B_road: Array, ell: float) -> PathIntegralLaw:
    """The joint law over `[t, t + ell]` of a road process's path integrals and end state, given its start state.

    With the road state `s` (`m` states, height `q = c.s`), `w = [y_f, y_r, s(t + ell)]`,
    `y_j = int_0^ell e^{A (ell - u)} b_j q(t + u) du`, is Gaussian with mean `gamma s(t)` (`gamma` of shape
    (2 n + m, m)) and covariance `cov`: one exponential of
    `d/dt [y_f; y_r; s] = [[A, 0, b_f c'], [0, A, b_r c'], [0, 0, A_s]] [y_f; y_r; s] + [0; 0; b_s] w` (Van Loan).

    Reference: C. F. Van Loan, IEEE Trans. Automatic Control 23(3), 1978.
    """
    from ridelab.models.statespace import van_loan

    n, m = A.shape[0], source.m
    N = 2 * n + m
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[n : 2 * n, n : 2 * n] = A
    M[:n, 2 * n :] = np.outer(B_road[:, 0], source.c)
    M[n : 2 * n, 2 * n :] = np.outer(B_road[:, 1], source.c)
    M[2 * n :, 2 * n :] = source.A
    Qc = np.zeros_like(M)
    Qc[2 * n :, 2 * n :] = source.noise
    if ell > 0:
        Phi, cov = van_loan(M, Qc, ell)
    else:
        Phi, cov = np.eye(N), np.zeros_like(M)
    return PathIntegralLaw(
        ell=float(ell), gamma=Phi[:, 2 * n :].copy(), cov=cov, sqrt_cov=psd_factor(cov), exp_a=Phi[:n, :n].copy()
    )


def continuous_wheel_inputs(
    spec: RoadSpec,
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    A: Array,
    B_road: Array,
    rng: np.random.Generator,
    substeps: int = 1,
) -> WheelInputs:
    """Exact ISO-road wheel inputs with the continuous road's path integrals (docs/explanation/method.md#truth-plant).

    The road is one stationary OU profile; with the integration step
    `h = dt / substeps` and the rear delay `tau = (d + eps) h` (`d`
    integer, `0 <= eps < 1`), every front step `[j h, (j + 1) h]` of road
    time is split at the rear's sample point `(j + 1 - eps) h` into
    `A_j` (length `(1 - eps) h`) and `B_j` (`eps h`). Over each part the
    road's end value and the path integrals through the plant's front and
    rear road columns are drawn from their joint law
    (`path_integral_law`). The front wheel receives
    `e^{A eps h} y_f(A_j) + y_f(B_j)` over step `j`, the rear wheel, `tau`
    later, `e^{A (1 - eps) h} y_r(B_{i-d-1}) + y_r(A_{i-d})` over step `i`.
    Nothing is held and nothing interpolated: the plant sampled every `h`
    is the continuous plant on the continuous road.

    Parameters
    ----------
    spec : RoadSpec
        The random road (OU generator).
    speed : float
        Vehicle speed [m/s].
    wheelbase : float
        Axle distance `L` [m].
    dt : float
        Control step [s].
    n_steps : int
        Number of control steps.
    A : array, shape (n, n)
        The truth plant's state matrix [1/s].
    B_road : array, shape (n, 2)
        The truth plant's front and rear road columns.
    rng : numpy.random.Generator
        The road's random stream.
    substeps : int
        Integration steps per control step (the nonlinear plant's substeps).

    Returns
    -------
    WheelInputs
        Control-step samples `front`, `rear` and the `RoadDrive` on the
        integration grid (`n_steps * substeps` steps).
    """
    return source_wheel_inputs_runs(ou_source(spec, speed), speed, wheelbase, dt, n_steps, A, B_road, rng, 1, substeps)[0]


def source_wheel_inputs_runs(
    source: TrackSource,
    speed: float,
    wheelbase: float,
    dt: float,
    n_steps: int,
    A: Array,
    B_road: Array,
    rng: np.random.Generator,
    n_runs: int,
    substeps: int = 1,
) -> list[WheelInputs]:
    """`n_runs` independent realisations of `continuous_wheel_inputs`, drawn in one vectorised pass, for any
    road process (`TrackSource`, `m` states; the ISO road: `ou_source`): the road under the front and
    the rear axle and its exact path integrals through the plant's columns `B_road` (n, 2), started from the
    process's stationary law. One run draws the same numbers as `continuous_wheel_inputs`.

    **One road for every plant** (common random numbers): the road is always drawn on the control steps `dt`
    from `rng` — the same numbers whatever `substeps` is; with `substeps > 1` the integration grid
    `dt / substeps` is then filled in conditionally on those pieces (`refine_pieces`, the Gaussian
    bridge), from a stream of its own (`rng.spawn`), so that the road at the control steps and its path
    integrals over every control step are the same for any number of substeps.
    """
    from ridelab.compiled import run_compiled
    from ridelab.roads.kernels import road_assemble, road_pieces  # (numba is imported only by what runs compiled code)

    m = int(substeps)
    R = int(n_runs)
    d_steps, eps = split_delay(wheelbase / speed, dt)
    law_a = source_law(source, A, B_road, (1.0 - eps) * dt)
    law_b = source_law(source, A, B_road, eps * dt)
    J = n_steps + d_steps + 1  # front steps j = -(d+1) .. n_steps-1
    Za = rng.standard_normal((R, J, law_a.sqrt_cov.shape[1]))
    Zb = rng.standard_normal((R, J, law_b.sqrt_cov.shape[1]))
    P0 = source.stationary_covariance()
    w, V = np.linalg.eigh(P0)
    s0 = rng.standard_normal((R, source.m)) @ (V * np.sqrt(np.maximum(w, 0.0))).T
    c = np.ascontiguousarray
    W = run_compiled(road_pieces, [Za, Zb, c(law_a.sqrt_cov), c(law_b.sqrt_cov), c(law_a.gamma), c(law_b.gamma), c(s0)])
    Ea, Eb, d_grid = law_a.exp_a, law_b.exp_a, d_steps
    if m > 1:
        W, s0, Ea, Eb, d_grid = refine_pieces(W, s0, source, A, B_road, dt, m, wheelbase / speed, rng.spawn(1)[0])
    front_sub, rear_sub, inc = run_compiled(road_assemble, [c(W), c(s0), c(source.c, dtype=float), c(Ea), c(Eb),
                                                            int(d_grid)])  # fmt: skip
    k = np.arange(n_steps)
    h = dt / m

    def run(r: int) -> WheelInputs:
        drive = RoadDrive(h=h, increments=inc[r], front=front_sub[r], rear=rear_sub[r])
        return WheelInputs(t=k * dt, front=front_sub[r, k * m], rear=rear_sub[r, k * m], delay=wheelbase / speed, drive=drive)

    return [run(r) for r in range(R)]


#: Relative singular value of the coarse piece's factor below which the bridge does not condition on a direction:
#: the coarse piece is drawn from its covariance's eigen-factor without the eigenvalues below 1e-15 of the largest
#: (`source_law`), so it determines only the directions above sqrt(1e-15); the others are left to the fine noise
#: (conditioning on them would amplify what the coarse factor did not resolve into the fine road's heights).
BRIDGE_RCOND = float(np.sqrt(PSD_RTOL))


@dataclass(frozen=True)
class BridgeLaw:
    """The law of the fine pieces inside one coarse piece of the road, given the coarse piece (the Gaussian bridge).

    A coarse piece of length `ell` (start state `s0`, vector `C = [Y_f, Y_r, s_end]`) is the composition of
    `p` fine pieces `w_i = [y_f,i, y_r,i, s_i]` (their path integrals over the fine interval and the state at its
    end): `Y = sum_i e^{A (ell - t_i)} y_i` (`t_i` the end of piece `i`), `s_end = s_p`. Stacked, the fine
    vector is `F = G s0 + L z` (`z` standard normal: the chain of the fine laws) and `C = T F`; given `C` and
    `s0`, `F = K0 s0 + K1 C + Q z*` with `K1 = L M^+`, `M = T L`, `K0 = G - K1 T G`, `Q` a factor of
    `L (I - M^+ M) L'` and `z*` standard normal (Matheron's update in the noise coordinates: exact conditioning,
    to `BRIDGE_RCOND`); the last piece is then set to what the coarse piece leaves,
    `y_p = Y - sum_{i<p} E_i y_i`, `s_p = s_end`, so that the fine pieces compose to the coarse one to rounding.

    Parameters
    ----------
    K0 : array, shape (p (2 n + m), m); K1 : array, shape (p (2 n + m), 2 n + m); Q : array, shape (p (2 n + m), r)
    after : array, shape (p, n, n)
        `E_i = e^{A (ell - t_i)}`, the transition from the end of piece `i` to the end of the coarse piece.
    p : int
        Fine pieces.
    """

    K0: Array
    K1: Array
    Q: Array
    after: Array
    p: int


def bridge_law(laws: Sequence[PathIntegralLaw], m: int) -> BridgeLaw:
    """`BridgeLaw` of the fine pieces with the laws `laws` (in order; `m` road states) that make up one
    coarse piece.
    """
    p = len(laws)
    n = laws[0].exp_a.shape[0]
    nw = 2 * n + m
    r = [lw.sqrt_cov.shape[1] for lw in laws]
    cols = np.concatenate([[0], np.cumsum(r)]).astype(int)
    G = np.zeros((p * nw, m))
    L = np.zeros((p * nw, int(cols[-1])))
    s_mean = np.eye(m)  # the state at the current piece's start: s_mean s0 + s_noise z
    s_noise = np.zeros((m, int(cols[-1])))
    for i, lw in enumerate(laws):
        rows = slice(i * nw, (i + 1) * nw)
        G[rows] = lw.gamma @ s_mean
        L[rows] = lw.gamma @ s_noise
        L[rows, cols[i] : cols[i + 1]] += lw.sqrt_cov
        s_mean, s_noise = G[rows][2 * n :], L[rows][2 * n :]
    T = np.zeros((nw, p * nw))
    afters = np.empty((p, n, n))
    after = np.eye(n)  # e^{A (ell - t_i)}: the transitions of the pieces after piece i
    for i in range(p - 1, -1, -1):
        o = i * nw
        afters[i] = after
        T[:n, o : o + n] = after
        T[n : 2 * n, o + n : o + 2 * n] = after
        after = after @ laws[i].exp_a
    T[2 * n :, (p - 1) * nw + 2 * n :] = np.eye(m)
    M = T @ L
    U, sv, Vt = np.linalg.svd(M, full_matrices=True)
    k = int((sv > BRIDGE_RCOND * sv.max()).sum()) if sv.size and sv.max() > 0 else 0
    M_pinv = Vt[:k].T @ (U[:, :k] / sv[:k]).T
    K1 = L @ M_pinv
    K0 = G - K1 @ T @ G
    null = Vt[k:].T  # the noise directions that leave C unchanged
    Qfull = L @ null
    return BridgeLaw(K0=K0, K1=K1, Q=psd_factor(Qfull @ Qfull.T), after=afters, p=p)


def refine_pieces(
    W: Array, s0: Array, source: TrackSource, A: Array, B_road: Array, dt: float, m: int, delay: float,
    rng: np.random.Generator,
) -> tuple[Array, Array, Array, Array, int]:  # fmt: skip
    """The road's pieces on the grid `h = dt / m` given its pieces on the grid `dt` (`BridgeLaw`).

    The fine front and rear sample points include the coarse ones, so every coarse piece is a run of fine pieces:
    with `tau / dt = d + eps` and `tau / h = d_h + eps_h`, `q = d_h - m d`, the coarse part `A_j` holds the
    fine parts `A, B, A, ..., A` of the fine steps `j m .. (j + 1) m - q - 1` (`m - q` of them, `m - q - 1`
    B's between) and `B_j` the rest of the step, `B, A, ..., B`. Each run is drawn from its law given the coarse
    piece; its last state is set to the coarse piece's end state (the same road at the coarse points, exactly).

    Parameters
    ----------
    W : (R, 2 J, 2 n + ms)
        Coarse pieces (`ridelab.roads.kernels.road_pieces`); s0 : (R, ms) — start state.
    source : TrackSource; A : (n, n); B_road : (n, 2); dt : float [s]; m : int — substeps; delay : float [s]
    rng : numpy.random.Generator
        The bridge's own stream.

    Returns
    -------
    W_fine : (R, 2 J_h, 2 n + ms); s0_fine : (R, ms); Ea, Eb : (n, n) — the fine parts' transitions;
    d_h : int
        Whole fine steps of the delay.
    """
    d, _ = split_delay(delay, dt)
    h = dt / m
    d_h, eps_h = split_delay(delay, h)
    q = d_h - m * d
    if not 0 <= q < m:
        raise ValueError(f"the rear delay {delay} s splits inconsistently on dt = {dt} s and dt / {m}")
    fa = source_law(source, A, B_road, (1.0 - eps_h) * h)
    fb = source_law(source, A, B_road, eps_h * h)
    in_a = [fa if i % 2 == 0 else fb for i in range(2 * (m - q) - 1)]
    in_b = [fb if i % 2 == 0 else fa for i in range(2 * q + 1)]
    ms = source.m
    R, J2, nw = W.shape
    J = J2 // 2
    Wc = W.reshape(R, J, 2, nw)
    starts_a = np.concatenate([s0[:, None, :], Wc[:, :-1, 1, nw - ms :]], axis=1)
    starts_b = Wc[:, :, 0, nw - ms :]
    n = A.shape[0]
    parts = []
    for part, pieces, starts in ((0, in_a, starts_a), (1, in_b, starts_b)):
        law = bridge_law(pieces, ms)
        C = Wc[:, :, part, :]
        F = starts @ law.K0.T + C @ law.K1.T
        if law.Q.shape[1]:
            F += rng.standard_normal((R, J, law.Q.shape[1])) @ law.Q.T
        F = F.reshape(R, J, law.p, nw)
        # the last fine piece: what the coarse piece leaves (the pieces compose to it to rounding), its end state
        rest = C[:, :, : 2 * n].copy()
        for i in range(law.p - 1):
            rest[..., :n] -= F[:, :, i, :n] @ law.after[i].T
            rest[..., n : 2 * n] -= F[:, :, i, n : 2 * n] @ law.after[i].T
        F[:, :, -1, : 2 * n] = rest
        F[:, :, -1, nw - ms :] = C[:, :, nw - ms :]
        parts.append(F)
    fine = np.concatenate(parts, axis=2).reshape(R, J * 2 * m, nw)
    drop = (d + 1) * m - (d_h + 1)  # fine front steps before the first one the assembly needs
    s0_fine = s0 if drop == 0 else fine[:, 2 * drop - 1, nw - ms :]
    return np.ascontiguousarray(fine[:, 2 * drop :]), np.ascontiguousarray(s0_fine), fa.exp_a, fb.exp_a, d_h
