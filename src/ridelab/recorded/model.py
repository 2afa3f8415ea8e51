"""The estimator's model of a recorded log (docs/how-to/recorded-data.md): the vehicle, the road under its wheels and
every sensor's offset, discretised exactly at the log's sample period.

The estimator's model at the log's sample period `h` (its state, in order):

```text
x = [ x_v (vehicle states), q_t (the front road of each wheel track t),
      d_t,j = q_t(k - j), j = 1..N (each track's delay line), o_i (each sensor's offset) ]
```

* the core `z = [x_v, q]` is discretised exactly over `h` (docs/explanation/method.md#kalman-filter, Van Loan):
  the OU road `dq/dt = -a q + b w` (docs/explanation/method.md#road; `w` of two-sided intensity 1/2)
  drives the front corners, the forces `u[k]` are held, the rear corners see
  the same road `tau = L/u` later — the delay line's value at
  `k - tau/h = k - n - f` (`(1 - f) q(k - n) + f q(k - n - 1)`), linear in
  time between the samples (first-order hold: the ramp's exact response);
* the delay line shifts (`d_1 <- q`, `d_j <- d_{j-1}`); the offsets are constant, with a prior std;
* sensor `i`: `y_i[k] = C_i x_v + D_i r[k] + Du_i u[k-1] + o_i + v_i` (docs/explanation/method.md#kalman-filter timing),
`v_i ~ N(0, s_i^2)`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Self

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array, stationary_covariance
from ridelab.models.vehicle import Vehicle, signal_unit
from ridelab.roads.spec import RoadSpec

__all__ = [
    "LogModel",
    "log_model",
    "road_block",
]

#: The rear axle's road over a step is a stored piece of the front's, summarised by its ends and its first moments:
#: as many (1 or 2) as leave each sensor less than this share of its noise variance from the rest of the piece's
#: effect (kept as process noise: it overstates the innovations' variance by about that share times the samples a
#: wheel's motion lasts; docs/how-to/recorded-data.md, "model check").
MOMENT_RTOL = 1e-4

#: Prior std of a sensor's constant offset by its unit (docs/how-to/recorded-data.md).
DEFAULT_OFFSET_STD = {"m/s^2": 1.0, "rad/s^2": 1.0, "m": 0.05, "m/s": 0.1, "N": 100.0}


def balanced_stationary_covariance(F: Array, Q: Array) -> Array:
    """The stationary covariance `X = F X F' + Q` (n, n) solved again in states scaled by a first solution's std, then
    refined once (one more solve for the residual's correction).

    The log model's states span twelve decades (road heights, their moments over a sample period): solved as it
    stands, the small states' entries carry the rounding of the large ones (measured: the first samples'
    log-likelihood terms moved by 1e-4 for a 1e-9 change of a spring, whose derivative is ~1e-6; balanced, by its
    derivative).
    """
    X = stationary_covariance(F, Q)
    d = np.diag(X)
    scale = np.sqrt(np.where(d > 0, d, max(float(d.max()), 1.0)))
    Fs = F * scale[None, :] / scale[:, None]
    Qs = Q / np.outer(scale, scale)
    Xs = stationary_covariance(Fs, Qs)
    Xs = Xs + stationary_covariance(Fs, Fs @ Xs @ Fs.T + Qs - Xs)
    return 0.5 * (Xs + Xs.T) * np.outer(scale, scale)


@dataclass(frozen=True)
class _Observed:
    """What every log model of the estimator has beside its transitions (`LogModel`, and one per step for a varying
    speed: `ridelab.recorded.varying_speed.StepModels`): its states, the new rows' noise, the prior, the sensors, the
    reported rows and the road's layout (the subclasses' Parameters document each field)."""

    states: tuple[str, ...]
    Q: Array
    P0: Array
    H: Array
    Du: Array
    R: Array
    sensors: tuple[str, ...]
    report: Array
    report_du: Array
    report_names: tuple[str, ...]
    road_report: tuple[int, ...]
    tracks: tuple[str, ...]
    gq_n0: float
    period: float
    speed: float
    delay: float
    n_design: int
    n_acc: int
    n_dynamic: int
    ring: tuple[int, int, int]

    @property
    def n(self) -> int:
        return len(self.states)

    def at_level(self, gq_n0: float) -> Self:
        """The same model at road level `gq_n0` [m^3]: the process noise and the dynamic prior scale with it."""
        k = gq_n0 / self.gq_n0
        P0 = self.P0.copy()
        nd = self.n_dynamic
        P0[:nd, :nd] *= k
        return replace(self, Q=self.Q * k, P0=P0, gq_n0=gq_n0)


@dataclass(frozen=True)
class LogModel(_Observed):
    """The estimator's model of a log (module docstring), for a road level of 1 m^3 (scaled by `at_level`).

    Parameters
    ----------
    states : tuple of str
        The estimator's states (vehicle, `q_<track>`, `q_<track>_<j>`, `offset_<sensor>`).
    Q : array, shape (n_core, n_core)
        Process noise of the core rows per step.
    P0 : array, shape (n, n)
        Prior covariance (stationary for the dynamics, the offsets' prior).
    H : array, shape (n_sensors, n)
        Sensor rows.
    Du : array, shape (n_sensors, n_forces)
        Sensor rows on the force `u[k-1]`.
    R : array, shape (n_sensors,)
        Sensor noise variances.
    sensors : tuple of str
        The sensor names, in column order.
    report : array, shape (n_report, n)
        The rows reported: design states, then accelerations, then offsets.
    report_du : array, shape (n_report, n_forces)
        The force feed-through of the reported rows (accelerations).
    report_names : tuple of str
        Names of the reported rows.
    road_report : tuple of int
        Per track, the reported row of its road under the front axle.
    tracks : tuple of str
        The wheel tracks' names.
    gq_n0 : float
        The road level the model is at [m^3].
    period : float
        The log's sample period [s].
    speed : float
        The vehicle's speed [m/s].
    delay : float
        The wheelbase delay [s].
    n_design : int
        The number of design states among `report`.
    n_acc : int
        The number of accelerations among `report`.
    n_dynamic : int
        The states with dynamics (all but the offsets, which come last).
    ring : tuple of int
        The delay lines' layout `(base, N, n_rings)`: entry `j` (1..N) of ring `r` is state `base + r N + j - 1`
        (the rings: each track's road `D`, then each track's road integral `M`).
    core_rows : array of int
        The rows with dynamics and noise: vehicle states, tracks' front road, and (fractional delay) the newest delay
        entries.
    cols : array of int
        The columns the core rows depend on.
    Fc : array, shape (n_core, len(cols))
        The core rows of `F` on `cols`.
    src : array of int, shape (n,)
        For every other row `i`, `x[i] <- x[src[i]]` (the delay's shift, constants).
    Gu : array, shape (n_core, n_forces)
        The held force's effect on the core rows over `h`.
    """

    core_rows: Array
    cols: Array
    Fc: Array
    src: Array
    Gu: Array

    def dense_transition(self) -> tuple[Array, Array, Array]:
        """The whole state's transition `F` (n, n), force input `G` (n, n_forces) and process noise `Q` (n, n): the
        ring's shift with the core rows in place (what the compiled filters apply by structure)."""
        n = self.n
        F = np.zeros((n, n))
        F[np.arange(n), self.src] = 1.0
        F[self.core_rows] = 0.0
        F[np.ix_(self.core_rows, self.cols)] = self.Fc
        G = np.zeros((n, self.Gu.shape[1]))
        G[self.core_rows] = self.Gu
        Q = np.zeros((n, n))
        Q[np.ix_(self.core_rows, self.core_rows)] = self.Q
        return F, G, Q

    def kernel_steps(self, n_steps: int) -> list[Any]:
        """The transition as the compiled filter takes it (`ridelab.recorded.kernels`): one model, its new rows the
        core rows (the ring's heads among them), shifting the ring every step, for each of `n_steps` samples."""
        c = np.ascontiguousarray
        base, N, T = self.ring
        return [c(self.Fc[None]), c(self.cols[None], dtype=np.int64), c(self.core_rows, dtype=np.int64),
                c(self.Gu[None]), c(self.Q[None]), np.ones(1, dtype=np.int64), np.zeros(n_steps, dtype=np.int64),
                int(base), int(N), int(T)]  # fmt: skip

    def predict_mean(self, x: Array, u: Array) -> Array:
        """`F x + Gu u` (x: (n,), u: (n_forces,)): the shift by indexing, the core rows by their product."""
        out = x[self.src]
        out[self.core_rows] = self.Fc @ x[self.cols] + self.Gu @ u
        return out


def _track_of(lateral: float) -> str:
    return "right" if lateral < 0 else "left"


def road_block(road: RoadSpec, speed: float, n_tracks: int, coherence: str | None,
               sides: dict[str, float]) -> tuple[Array, Array, Array, Array]:  # fmt: skip
    """The road under the front axle as a linear process in time whose first states are each track's height.

    One track: the OU road `dq/dt = -a q + b w`. Two: the independent processes of
    `ridelab.roads.spec.track_sources` (the isotropic surface's sum and difference tracks, each the OU through a
    shaping filter, as the truth draws them; or two independent OU roads), in the states `[q_left, q_right, w]`:
    `z` the sources' states, `[q; w] = M z` with `q = C z` and `w` the orthonormal complement of `C`'s rows.

    Parameters
    ----------
    road : RoadSpec
        The road level and cut-off.
    speed : float
        Vehicle speed [m/s].
    n_tracks : int
        1 or 2.
    coherence : str or None
        Two tracks: `"isotropic"` (None) or `"independent"`.
    sides : dict of str to float
        The tracks' lateral positions [m] (their distance is the coherence's track width).

    Returns
    -------
    A : array, shape (D, D)
        The road's state matrix [1/s] (`D = n_tracks` + the filters' states).
    G : array, shape (D, n_noises)
        Its white-noise input (two-sided intensity 1/2) [m s^-1/2].
    K_wq : array, shape (D - n_tracks, n_tracks)
        The filters' stationary regression on the heights, `E[w | q] = K_wq q`.
    P_wq : array, shape (D - n_tracks, D - n_tracks)
        Their stationary covariance given the heights [m^2].

    Raises
    ------
    ScenarioError
        `"identical"` (one road on both tracks: the estimator's model would be singular).
    """
    from ridelab.roads.spec import ou_source, track_sources

    if n_tracks == 1:
        sources = [(ou_source(road, speed), 1.0, 0.0)]
    else:
        coh = coherence or "isotropic"
        if coh == "identical":
            raise ScenarioError("road.coherence", coh, '"isotropic" or "independent" for a log\'s estimator (one road '
                                "on both tracks makes its model singular)")  # fmt: skip
        sources = track_sources(road, speed, coh, abs(sides["left"] - sides["right"]))
    dims = [s.A.shape[0] for s, _, _ in sources]
    nz = sum(dims)
    Az, Gz, C = np.zeros((nz, nz)), np.zeros((nz, len(sources))), np.zeros((n_tracks, nz))
    o = 0
    for j, (src, to_left, to_right) in enumerate(sources):
        sl = slice(o, o + dims[j])
        Az[sl, sl], Gz[sl, j] = src.A, src.b
        C[0, sl] = to_left * src.c
        if n_tracks == 2:
            C[1, sl] = to_right * src.c
        o += dims[j]
    _, _, Vt = np.linalg.svd(C)
    M = np.vstack([C, Vt[n_tracks:]])  # [q; w] = M z
    Minv = np.linalg.inv(M)
    A_r, G_r = M @ Az @ Minv, M @ Gz
    from scipy.linalg import solve_continuous_lyapunov

    T = n_tracks
    X = solve_continuous_lyapunov(A_r, -0.5 * G_r @ G_r.T) if nz > T else np.zeros((nz, nz))
    if nz > T:
        K_wq = np.linalg.solve(X[:T, :T], X[:T, T:]).T
        P_wq = X[T:, T:] - K_wq @ X[:T, T:]
    else:
        K_wq, P_wq = np.zeros((0, T)), np.zeros((0, 0))
    return A_r, G_r, K_wq, 0.5 * (P_wq + P_wq.T)


def log_model(
    vehicle: Vehicle,
    road: RoadSpec,
    speed: float,
    period: float,
    sensors: Sequence[str],
    noise_std: Sequence[float],
    offset_std: dict[str, float] | None = None,
    prior: bool = True,
    coherence: str | None = None,
) -> LogModel:
    """Build the estimator's model of a log (module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle that drove the log.
    road : RoadSpec
        The road level `gq_n0` [m^3] and its cut-off (waviness 2: the OU road).
    speed : float
        Vehicle speed [m/s].
    period : float
        The log's sample period [s].
    sensors : sequence of str
        The sensors the filter uses.
    noise_std : sequence of float
        Their white-noise std [SI].
    offset_std : dict
        Prior std of each sensor's offset [SI] (default by unit: `DEFAULT_OFFSET_STD`).
    prior : bool
        Solve the dynamics' stationary prior (a discrete Lyapunov equation of the whole state); False: a zero prior
        (for what needs only the transition and the sensors: the spectra of `ridelab.recorded.identification`).
    coherence : str or None
        Two wheel tracks: `"isotropic"` (one surface: the tracks' rational coherence of
        `ridelab.roads.spec.track_sources`, as the truth draws them) or `"independent"`; None: `"isotropic"`.

    Returns
    -------
    LogModel
        The model at the road level `road.gq_n0`.

    Raises
    ------
    ScenarioError
        The period longer than the wheelbase delay (the rear road would be the future), an offset prior of a unit
        without a default, the coherence `"identical"` (one road on both tracks: a singular model).
    """
    from scipy.linalg import expm

    sys = vehicle.system
    nv = len(sys.states)
    iu, ir = sys.input_index(sys.forces), sys.input_index(sys.roads)
    A, Bu, Br = sys.A, sys.B[:, iu], sys.B[:, ir]
    isens = sys.output_index(tuple(sensors))
    Cs, Dus, Drs = sys.C[isens], sys.D[np.ix_(isens, iu)], sys.D[np.ix_(isens, ir)]
    tracks = tuple(dict.fromkeys(_track_of(c.lateral) for c in vehicle.corners))
    T = len(tracks)
    L = vehicle.length
    tau = L / speed if L > 0 else 0.0
    rear = [c.road_offset > 0 for c in vehicle.corners]
    n_d, f = 0, 0.0
    if any(rear):
        n_d = int(np.floor(tau / period + 1e-9))
        f = max(tau / period - n_d, 0.0)
        f = 0.0 if f < 1e-9 else f
        if n_d < 1:
            raise ScenarioError("log.file", f"{period:g} s", f"a sample period shorter than the wheelbase delay {tau:g} s")
    # rings per track, N entries each: the road D_j, and the moments M_i,j of the road over the piece before D_j
    # (about its end: M_0 the integral, M_1 the first moment, ...):
    #   whole delay:      D_j = q(k - j),          the piece [k - j, k - j + 1]
    #   fractional delay: D_j = q(k + 1 - f - j),  the piece [k - f - j, k + 1 - f - j] (each step stores the front
    #                     road where the rear axle will be at a sample, and the pending moments p since then)
    # so the rear's road over a step is a stored piece of the front's: its ends and its moments; given those, the rest
    # of its effect on the vehicle is kept as process noise, with as many moments (1 or 2) as it takes to leave each
    # sensor less than MOMENT_RTOL of its noise variance from it.
    N = (n_d + (1 if f > 0 else 0)) if any(rear) else 0
    Ar_road, Gr_road, Wq, Pw = road_block(road, speed, T, coherence, vehicle.sides)
    D = Ar_road.shape[0]  # the road's states: q of each track, then the shaping filters' (none for the OU road)
    nv_q = nv + D
    nf = Bu.shape[1]

    def step(Ac: Array, Bin: Array, Qc: Array, h: float) -> tuple[Array, Array, Array]:
        """Exact step of `dz/dt = Ac z + Bin u + noise` over `h` with `u` held: `Phi`, `Gamma`, `Qd`."""
        k = Ac.shape[0]
        Mx = np.zeros((k + Bin.shape[1], k + Bin.shape[1]))
        Mx[:k, :k], Mx[:k, k:] = Ac, Bin
        Ex = expm(Mx * h)
        V = expm(np.block([[-Ac, Qc], [np.zeros((k, k)), Ac.T]]) * h)
        Qd = Ex[:k, :k] @ V[:k, k:]
        return Ex[:k, :k], Ex[:k, k:], 0.5 * (Qd + Qd.T)

    def road_system(Bin_road: Array, K: int) -> tuple[Array, Array, Array]:
        """`[x_v, q, w, y_0 .. y_K-1]` (q and each y a block of T): the vehicle driven by the road `q` (its states
        `[q, w]` of `road_block`, white noise of two-sided intensity 1/2) through `Bin_road`, `dy_0/dt = q`,
        `dy_i/dt = y_i-1` (from 0: `y_i(h) = int (h - s)^i / i! q`); the forces' input; the noise intensity.
        """
        k = nv + D + K * T
        Ax = np.zeros((k, k))
        Ax[:nv, :nv] = A
        Ax[:nv, nv : nv + T] = Bin_road
        Ax[nv : nv + D, nv : nv + D] = Ar_road
        for i in range(K):
            r0 = nv + D + i * T
            src = slice(nv, nv + T) if i == 0 else slice(r0 - T, r0)
            Ax[r0 : r0 + T, src] = np.eye(T)
        Bx = np.vstack([Bu, np.zeros((D + K * T, nf))])
        Gx = np.zeros((k, Gr_road.shape[1]))
        Gx[nv : nv + D] = Gr_road
        return Ax, Bx, 0.5 * Gx @ Gx.T

    Mf, Mr = np.zeros((len(sys.roads), T)), np.zeros((len(sys.roads), T))
    for i, c in enumerate(vehicle.corners):
        (Mr if rear[i] else Mf)[i, tracks.index(_track_of(c.lateral))] = 1.0
    K = 0
    rear_law: tuple[Array, Array, Array] | None = None
    if N:
        # the rear corners over the step see a stored piece of the front road: its ends rho_k, rho_k+1 and its K
        # moments mu; its effect on the vehicle is the conditional mean given those (from the joint law of [the
        # vehicle's response to the piece, the road, its moments] over one step) and the rest, as noise
        for K in (1, 2):
            Ar, _, Qr_c = road_system(Br @ Mr, K)
            Phr, _, Qr = step(Ar, np.zeros((Ar.shape[0], 0)), Qr_c, period)
            if D > T:  # the piece's shaping-filter states at its start are not stored: their law given q there
                Pw_r = Phr[:, nv + T : nv + D]
                Phr = Phr.copy()
                Phr[:, nv : nv + T] += Pw_r @ Wq
                Qr = Qr + Pw_r @ Pw @ Pw_r.T
            ends = [*range(nv, nv + T), *range(nv + D, nv + D + K * T)]  # (q(h), y_0(h), ..)
            C = Qr[:nv, ends]
            Greg = np.linalg.solve(Qr[np.ix_(ends, ends)], C.T).T
            rest = Qr[:nv, :nv] - Greg @ C.T
            rear_law = (Phr[:nv, nv : nv + T] - Greg @ Phr[ends][:, nv : nv + T], Greg, rest)
            if np.all(np.einsum("ij,jk,ik->i", Cs, rest, Cs) <= MOMENT_RTOL * np.square(noise_std)):
                break
    n_p = K * T if (N and f > 0) else 0  # the pending moments p_i,t
    base = nv_q + n_p
    R = (1 + K) * T if N else 0  # rings: D of each track, then M_0 of each track, ...
    n_dyn = base + R * N
    m = len(sensors)
    road_w = [f"road_filter{i}" for i in range(D - T)]  # (the coherent tracks' shaping filters)
    if N:
        names = [*sys.states, *(f"q_{t}" for t in tracks), *road_w,
                 *(f"p{i}_{t}" for i in range(K) for t in tracks)][: base]  # fmt: skip
        names += [f"q_{t}_{j}" for t in tracks for j in range(1, N + 1)]
        names += [f"moment{i}_q_{t}_{j}" for i in range(K) for t in tracks for j in range(1, N + 1)]
    else:
        names = [*sys.states, *(f"q_{t}" for t in tracks), *road_w]
    names += [f"offset_{s}" for s in sensors]
    n = len(names)

    def d_at(t: int, j: int) -> Array:
        """The row of the delay entry `D_j` of track `t` (`D_0`: the front road `q_t`, whole delays)."""
        row = np.zeros(n)
        row[nv + t if j == 0 else base + t * N + (j - 1)] = 1.0
        return row

    def m_at(i: int, t: int, j: int) -> Array:
        """The row of the moment entry `M_i,j` of track `t`."""
        row = np.zeros(n)
        row[base + ((1 + i) * T + t) * N + (j - 1)] = 1.0
        return row

    # the rear road at the sample (rho_k) and at the next one (rho_k+1), and its moments between, as rows
    R0, R1 = np.zeros((T, n)), np.zeros((T, n))
    RM = np.zeros((K * T, n))
    if N:
        lag = n_d + 1 if f > 0 else n_d
        for t in range(T):
            R0[t], R1[t] = d_at(t, lag), d_at(t, lag - 1)
            for i in range(K):
                RM[i * T + t] = m_at(i, t, n_d)
    # the new rows of a step, in order: vehicle, q, (p), D_1, M_i,1 — as [rows over the old state] + noise
    Ax, Bx, Qx = road_system(Br @ Mf, K)
    nx = Ax.shape[0]
    iq = slice(nv, nv + T)
    iy = [slice(nv + D + i * T, nv + D + (1 + i) * T) for i in range(K)]
    I_x = np.eye(nx)
    n_new = nv_q + n_p + ((1 + K) * T if N else 0)
    Fnew = np.zeros((n_new, n))
    Gnew = np.zeros((n_new, nf))
    o_d = nv_q + n_p  # the new rows' offset of D_1, then M_i,1
    if N and f > 0:  # two stages, (1 - f) h then f h; D_1 = q at the split, M_1 from p and stage 1, p' = stage 2
        L1, L2 = (1.0 - f) * period, f * period
        P1, G1u, Q1 = step(Ax, Bx, Qx, L1)
        P2, G2u, Q2 = step(Ax, Bx, Qx, L2)
        S1, S2 = P1[:, :nv_q], P2[:, :nv_q]  # (each stage from [x_v, q, y = 0])
        S21 = S2 @ S1[:nv_q]
        G21 = S2 @ G1u[:nv_q] + G2u
        N21 = S2 @ I_x[:nv_q]  # stage 1's noise through stage 2
        rows_1, rows_2 = [N21[:nv_q]], [I_x[:nv_q]]
        Fnew[:nv_q, :nv_q], Gnew[:nv_q] = S21[:nv_q], G21[:nv_q]
        for i in range(K):  # p_i' = y_i of stage 2
            r = nv_q + i * T
            Fnew[r : r + T, :nv_q], Gnew[r : r + T] = S21[iy[i]], G21[iy[i]]
            rows_1.append(N21[iy[i]])
            rows_2.append(I_x[iy[i]])
        Fnew[o_d : o_d + T, :nv_q], Gnew[o_d : o_d + T] = S1[iq], G1u[iq]
        rows_1.append(I_x[iq])
        rows_2.append(np.zeros((T, nx)))
        for i in range(K):  # M_i,1 = y_i(stage 1) + sum_j L1^(i-j)/(i-j)! p_j
            r = o_d + (1 + i) * T
            Fnew[r : r + T, :nv_q], Gnew[r : r + T] = S1[iy[i]], G1u[iy[i]]
            for j in range(i + 1):
                Fnew[r : r + T, nv_q + j * T : nv_q + (j + 1) * T] += L1 ** (i - j) / math.factorial(i - j) * np.eye(T)
            rows_1.append(I_x[iy[i]])
            rows_2.append(np.zeros((T, nx)))
        Lw1, Lw2 = np.vstack(rows_1), np.vstack(rows_2)
        Qd = Lw1 @ Q1 @ Lw1.T + Lw2 @ Q2 @ Lw2.T
    else:  # one stage: the core, and (a delay line) D_1 = the old q, M_i,1 = the moments over the step
        P1, G1u, Q1 = step(Ax, Bx, Qx, period)
        S1 = P1[:, :nv_q]
        Fnew[:nv_q, :nv_q], Gnew[:nv_q] = S1[:nv_q], G1u[:nv_q]
        rows_1 = [I_x[:nv_q]]
        if N:
            Fnew[o_d : o_d + T, nv : nv + T] = np.eye(T)
            rows_1.append(np.zeros((T, nx)))
            for i in range(K):
                r = o_d + (1 + i) * T
                Fnew[r : r + T, :nv_q], Gnew[r : r + T] = S1[iy[i]], G1u[iy[i]]
                rows_1.append(I_x[iy[i]])
        Lw1 = np.vstack(rows_1)
        Qd = Lw1 @ Q1 @ Lw1.T
    if rear_law is not None:
        G0, Greg, rest = rear_law
        Fnew[:nv] += G0 @ R0 + Greg[:, :T] @ R1 + Greg[:, T:] @ RM
        Qd[:nv, :nv] += rest
    Qd = 0.5 * (Qd + Qd.T)
    new_index = np.array([*range(nv_q + n_p), *(base + r * N for r in range(R))], dtype=np.int64)
    src = np.arange(n)
    for r in range(R):
        for j in range(2, N + 1):
            src[base + r * N + (j - 1)] = base + r * N + (j - 2)
    core_rows = new_index
    cols = np.flatnonzero(np.abs(Fnew).sum(axis=0) > 0)
    Fcore, Gu = Fnew, Gnew
    # the stationary prior of the dynamics (stable: the road decays, the line shifts)
    Fdyn = np.zeros((n_dyn, n_dyn))
    for i in range(n_dyn):
        Fdyn[i, src[i]] = 1.0
    Fdyn[core_rows] = Fcore[:, :n_dyn]
    Qdyn = np.zeros((n_dyn, n_dyn))
    Qdyn[np.ix_(core_rows, core_rows)] = Qd
    P0 = np.zeros((n, n))
    if prior:
        P0[:n_dyn, :n_dyn] = balanced_stationary_covariance(Fdyn, Qdyn)
    offset_std = dict(offset_std or {})
    for i, s in enumerate(sensors):
        if s not in offset_std:
            unit = signal_unit(s)
            if unit not in DEFAULT_OFFSET_STD:
                raise ScenarioError(f"log.offset_std.{s}", None, f"a prior std of the offset of {s} [{unit or '-'}]")
            offset_std[s] = DEFAULT_OFFSET_STD[unit]
        P0[n_dyn + i, n_dyn + i] = offset_std[s] ** 2
    # sensors: vehicle rows, the road under each corner (front: q_t, rear: the delay line), the offset
    Hs = np.zeros((m, n))
    Hs[:, :nv] = Cs
    for i, c in enumerate(vehicle.corners):
        t = tracks.index(_track_of(c.lateral))
        row = R0[t] if rear[i] else d_at(t, 0)
        Hs += np.outer(Drs[:, i], row)
    Hs[np.arange(m), n_dyn + np.arange(m)] = 1.0
    # reported rows: design states (vehicle, each corner's road), accelerations, offsets
    rows, rnames, rdu = [], [], []
    for j, s in enumerate(sys.states):
        rows.append(np.eye(n)[j])
        rnames.append(s)
        rdu.append(np.zeros(nf))
    road_report: dict[int, int] = {}
    for i, c in enumerate(vehicle.corners):
        t = tracks.index(_track_of(c.lateral))
        if not rear[i]:
            road_report.setdefault(t, len(rows))
        rows.append(R0[t] if rear[i] else d_at(t, 0))
        rnames.append(c.road_state)
        rdu.append(np.zeros(nf))
    n_design = len(rows)
    for acc, out in vehicle.accelerations.items():
        o = sys.output_index((out,))[0]
        row = np.zeros(n)
        row[:nv] = sys.C[o]
        for i, c in enumerate(vehicle.corners):
            t = tracks.index(_track_of(c.lateral))
            row += sys.D[o, ir[i]] * (R0[t] if rear[i] else d_at(t, 0))
        rows.append(row)
        rnames.append(acc)
        rdu.append(sys.D[o, iu])
    n_acc = len(rows) - n_design
    for i, s in enumerate(sensors):
        rows.append(np.eye(n)[n_dyn + i])
        rnames.append(f"offset_{s}")
        rdu.append(np.zeros(nf))
    return LogModel(
        states=tuple(names), core_rows=core_rows, cols=cols, Fc=np.ascontiguousarray(Fcore[:, cols]), src=src, Gu=Gu, Q=Qd, P0=P0,
        H=Hs, Du=Dus, R=np.asarray(noise_std, dtype=float) ** 2, sensors=tuple(sensors), report=np.array(rows),
        report_du=np.array(rdu), report_names=tuple(rnames), road_report=tuple(road_report[t] for t in range(T)),
        tracks=tracks, gq_n0=road.gq_n0, period=period, speed=speed, delay=tau, n_design=n_design, n_acc=n_acc,
        n_dynamic=n_dyn, ring=(base, N, R),
    )  # fmt: skip
