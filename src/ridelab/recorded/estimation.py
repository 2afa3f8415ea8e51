"""State estimation on a recorded log (docs/how-to/recorded-data.md): the vehicle's states, the road under its wheels and
every sensor's offset, filtered and smoothed, with their std, the log's likelihood and the model check.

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

The filter starts from the stationary prior of `[x_v, q, d]` (the road's level
scales it: every noise of the model is the road's) and the offsets' prior;
at each sample it updates with the sensors present (a missing sample or a lost
row: no update of that sensor) in Joseph form. The smoother is the
Bryson-Frazier (adjoint) form of the Rauch-Tung-Striebel smoother (G. J.
Bierman, "Fixed interval smoothing with discrete measurements", Int. J. Control
18(1), 1973):

```text
lam_k = H' S^-1 nu + (I - K H)' F' lam_{k+1},        lam_N = 0
Lam_k = H' S^-1 H + (I - K H)' F' Lam_{k+1} F (I - K H),   Lam_N = 0
x_s(k) = x(k|k-1) + P(k|k-1) lam_k,    P_s(k) = P(k|k-1) - P(k|k-1) Lam_k P(k|k-1)
```

(no covariance inverse; only the reported rows of `P(k|k-1)` are kept).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array, stationary_covariance
from ridelab.models.vehicle import Vehicle, signal_unit
from ridelab.recorded.logs import Log
from ridelab.roads.spec import RoadSpec

__all__ = [
    "LogModel", "log_model", "Estimate", "estimate", "log_likelihood", "RoadLevel", "fit_road_level",
    "consistency",
]

#: The rear axle's road over a step is a stored piece of the front's, summarised by its ends and its first moments:
#: as many (1 or 2) as leave less than this share of the piece's effect on the vehicle (the trace of its covariance)
#: unexplained, kept as process noise.
MOMENT_RTOL = 1e-4

#: Prior std of a sensor's constant offset by its unit (docs/how-to/recorded-data.md).
DEFAULT_OFFSET_STD = {"m/s^2": 1.0, "rad/s^2": 1.0, "m": 0.05, "m/s": 0.1, "N": 100.0}


@dataclass(frozen=True)
class LogModel:
    """The estimator's model of a log (module docstring), for a road level of 1 m^3 (scaled by `at_level`).

    Parameters
    ----------
    states : tuple of str
        The estimator's states (vehicle, `q_<track>`, `q_<track>_<j>`, `offset_<sensor>`).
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
    """

    states: tuple[str, ...]
    core_rows: Array
    cols: Array
    Fc: Array
    src: Array
    Gu: Array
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

    def at_level(self, gq_n0: float) -> LogModel:
        """The same model at road level `gq_n0` [m^3]: the process noise and the dynamic prior scale with it."""
        k = gq_n0 / self.gq_n0
        P0 = self.P0.copy()
        nd = self.n_dynamic
        P0[:nd, :nd] *= k
        return replace(self, Q=self.Q * k, P0=P0, gq_n0=gq_n0)

    def predict_mean(self, x: Array, u: Array) -> Array:
        """`F x + Gu u` (x: (n,), u: (n_forces,)): the shift by indexing, the core rows by their product."""
        out = x[self.src]
        out[self.core_rows] = self.Fc @ x[self.cols] + self.Gu @ u
        return out


def _track_of(lateral: float) -> str:
    return "right" if lateral < 0 else "left"


def log_model(
    vehicle: Vehicle,
    road: RoadSpec,
    speed: float,
    period: float,
    sensors: Sequence[str],
    noise_std: Sequence[float],
    offset_std: dict[str, float] | None = None,
    prior: bool = True,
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

    Returns
    -------
    LogModel
        The model at the road level `road.gq_n0`.

    Raises
    ------
    ScenarioError
        The period longer than the wheelbase delay (the rear road would be the future), an offset prior of a unit
        without a default.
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
    # of its effect on the vehicle is kept as process noise, with as many moments (1 or 2) as it takes to leave less
    # than MOMENT_RTOL of the piece's effect to it.
    N = (n_d + (1 if f > 0 else 0)) if any(rear) else 0
    nv_q = nv + T
    a, b = road.rate(speed), road.noise_gain(speed)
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
        """`[x_v, q, y_0 .. y_K-1]` (blocks of T): the vehicle driven by the OU road `q` (two-sided intensity 1/2)
        through `Bin_road`, `dy_0/dt = q`, `dy_i/dt = y_i-1` (from 0: `y_i(h) = int (h - s)^i / i! q`);
        the forces' input; the noise intensity.
        """
        k = nv + (1 + K) * T
        Ax = np.zeros((k, k))
        Ax[:nv, :nv] = A
        Ax[:nv, nv : nv + T] = Bin_road
        Ax[nv : nv + T, nv : nv + T] = -a * np.eye(T)
        for i in range(K):
            r0 = nv + (1 + i) * T
            Ax[r0 : r0 + T, r0 - T : r0] = np.eye(T)
        Bx = np.vstack([Bu, np.zeros(((1 + K) * T, nf))])
        Gx = np.zeros((k, T))
        Gx[nv : nv + T] = b * np.eye(T)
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
            ends = list(range(nv, nv + (1 + K) * T))  # (q(h), y_0(h), ..)
            C = Qr[:nv, ends]
            Greg = np.linalg.solve(Qr[np.ix_(ends, ends)], C.T).T
            rest = Qr[:nv, :nv] - Greg @ C.T
            rear_law = (Phr[:nv, nv : nv + T] - Greg @ Phr[ends][:, nv : nv + T], Greg, rest)
            if np.trace(rest) <= MOMENT_RTOL * np.trace(Qr[:nv, :nv]):
                break
    n_p = K * T if (N and f > 0) else 0  # the pending moments p_i,t
    base = nv_q + n_p
    R = (1 + K) * T if N else 0  # rings: D of each track, then M_0 of each track, ...
    n_dyn = base + R * N
    m = len(sensors)
    if N:
        names = [*sys.states, *(f"q_{t}" for t in tracks), *(f"p{i}_{t}" for i in range(K) for t in tracks)][: base]
        names += [f"q_{t}_{j}" for t in tracks for j in range(1, N + 1)]
        names += [f"moment{i}_q_{t}_{j}" for i in range(K) for t in tracks for j in range(1, N + 1)]
    else:
        names = [*sys.states, *(f"q_{t}" for t in tracks)]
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
    iy = [slice(nv + (1 + i) * T, nv + (2 + i) * T) for i in range(K)]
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
        P0[:n_dyn, :n_dyn] = stationary_covariance(Fdyn, Qdyn)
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


@dataclass(frozen=True)
class Estimate:
    """Filtered and smoothed estimates of a log.

    Parameters
    ----------
    names : tuple of str
        The reported quantities (`LogModel.report_names`).
    filtered : array, shape (n, n_report)
        The filtered estimates `x(k|k)` [SI].
    filtered_std : array, shape (n, n_report)
        Their std [SI].
    smoothed : array, shape (n, n_report)
        The smoothed estimates (Rauch–Tung–Striebel) [SI].
    smoothed_std : array, shape (n, n_report)
        Their std [SI].
    road : array, shape (n, n_tracks)
        Smoothed road under each track's front axle [m].
    road_std : array, shape (n, n_tracks)
        Its std [m].
    innovations : array, shape (n, n_sensors)
        `y - y(k|k-1)` (NaN where missing).
    innovation_std : array, shape (n, n_sensors)
        `sqrt(S_ii)` (NaN where missing).
    nis : array, shape (n,)
        `nu' S^-1 nu` of the sensors present.
    dof : array of int, shape (n,)
        The number of sensors present at each sample.
    log_likelihood : float
        Of the log under the model.
    """

    names: tuple[str, ...]
    filtered: Array
    filtered_std: Array
    smoothed: Array
    smoothed_std: Array
    road: Array
    road_std: Array
    innovations: Array
    innovation_std: Array
    nis: Array
    dof: Array
    log_likelihood: float


def _measurements(model: LogModel, log: Log) -> Array:
    """The log's sensors in the model's order, shape (n, n_sensors), NaN where missing."""
    return np.column_stack([log.sensors[s] for s in model.sensors])


def log_likelihood(model: LogModel, log: Log) -> float:
    """The Gaussian log-likelihood of the log's innovations under `model` (the filter only).

    Parameters
    ----------
    model : LogModel
        The estimator's model.
    log : Log
        The recorded samples.

    Returns
    -------
    float
        `-1/2 sum_k (nu' S^-1 nu + log det(2 pi S))` over the samples.
    """
    return float(_run(model, log, keep=False).log_likelihood)


def estimate(model: LogModel, log: Log) -> Estimate:
    """Filter and smoother over the whole log (module docstring).

    Parameters
    ----------
    model : LogModel
        The estimator's model.
    log : Log
        The recorded samples.

    Returns
    -------
    Estimate
        Filtered and smoothed states with their std, the road, the innovations and the likelihood.
    """
    return _run(model, log, keep=True)


#: Samples per smoothing segment (each is filtered again from its checkpoint: memory O(SEGMENT n m)).
SEGMENT = 512


def _csr(M: Array) -> tuple[Array, Array, Array]:
    """A dense (rows, n) matrix as CSR `(ptr, idx, val)` of its nonzeros."""
    ptr, idx, val = [0], [], []
    for row in M:
        nz = np.flatnonzero(row)
        idx.extend(nz.tolist())
        val.extend(row[nz].tolist())
        ptr.append(len(idx))
    return np.asarray(ptr, dtype=np.int64), np.asarray(idx, dtype=np.int64), np.asarray(val, dtype=float)


def _run(model: LogModel, log: Log, keep: bool) -> Estimate:
    """The compiled filter (and, with `keep`, the smoother) of `ridelab.recorded.kernels` over the log."""
    from ridelab.compiled import run_compiled
    from ridelab.recorded.kernels import log_forward, log_smooth_segment

    c = np.ascontiguousarray
    Y = c(_measurements(model, log), dtype=float)
    U = c(log.forces, dtype=float)
    n_steps, m = Y.shape
    n = model.n
    Hp, Hi, Hv = _csr(model.H)
    Ep, Ei, Ev = _csr(model.report)
    nr = model.report.shape[0]
    base, N, T = model.ring  # (the transition's new rows are the core rows: the ring heads among them)
    structure = [c(model.Fc), c(model.cols, dtype=np.int64), c(model.core_rows, dtype=np.int64), c(model.Gu),
                 c(model.Q), int(base), int(N), int(T)]  # fmt: skip
    nis, dof = np.zeros(n_steps), np.zeros(n_steps, dtype=np.int64)
    innov, istd = np.empty((n_steps, m)), np.empty((n_steps, m))
    n_seg = -(-n_steps // SEGMENT)
    f_mean, f_var = (np.empty((n_steps, nr)), np.empty((n_steps, nr))) if keep else (np.empty((0, nr)), np.empty((0, nr)))
    ck_P, ck_x = (np.empty((n_seg, n, n)), np.empty((n_seg, n))) if keep else (np.empty((0, n, n)), np.empty((0, n)))
    ck_h = np.zeros(n_seg if keep else 0, dtype=np.int64)
    ll = run_compiled(log_forward, [*structure, c(model.P0), Hp, Hi, Hv, c(model.Du), c(model.R), Y, U, Ep, Ei, Ev,
                                    c(model.report_du), bool(keep), SEGMENT, nis, dof, innov, istd, f_mean, f_var,
                                    ck_P, ck_x, ck_h])  # fmt: skip
    if not keep:
        e = np.zeros((0, nr))
        return Estimate(names=model.report_names, filtered=e, filtered_std=e, smoothed=e, smoothed_std=e,
                        road=np.zeros((0, 0)), road_std=np.zeros((0, 0)), innovations=innov, innovation_std=istd,
                        nis=nis, dof=dof, log_likelihood=float(ll))  # fmt: skip
    every = np.array([not name.startswith("offset_") for name in model.report_names])
    s_mean, s_var = np.empty((n_steps, nr)), np.empty((n_steps, nr))
    lam, Lam = np.zeros(n), np.zeros((n, n))
    for j in range(n_seg - 1, -1, -1):
        a0, b0 = j * SEGMENT, min(n_steps, (j + 1) * SEGMENT)
        run_compiled(log_smooth_segment, [*structure, Hp, Hi, Hv, c(model.Du), c(model.R), Y, U, Ep, Ei, Ev,
                                          c(model.report_du), every, a0, b0, c(ck_P[j]), c(ck_x[j]), int(ck_h[j]), lam,
                                          Lam, s_mean, s_var])  # fmt: skip
    s_var[:, ~every] = s_var[0, ~every]  # (a constant: the same variance at every sample)
    roads = list(model.road_report)
    return Estimate(
        names=model.report_names, filtered=f_mean, filtered_std=np.sqrt(np.maximum(f_var, 0.0)), smoothed=s_mean,
        smoothed_std=np.sqrt(np.maximum(s_var, 0.0)), road=s_mean[:, roads],
        road_std=np.sqrt(np.maximum(s_var[:, roads], 0.0)), innovations=innov, innovation_std=istd, nis=nis, dof=dof,
        log_likelihood=float(ll),
    )  # fmt: skip


@dataclass(frozen=True)
class RoadLevel:
    """The road level by maximum likelihood, its 95 % interval and ISO class.

    Parameters
    ----------
    gq_n0 : float
        The estimate of `Gq(n0)` [m^3].
    ci95 : tuple of float
        Its 95 % interval [m^3] (likelihood ratio, 2 dlogL = 3.84).
    iso_class : str
        The ISO 8608 class of the estimate.
    log_likelihood : float
        The log-likelihood at the estimate.
    """

    gq_n0: float
    ci95: tuple[float, float]
    iso_class: str
    log_likelihood: float


def fit_road_level(model: LogModel, log: Log, bounds: tuple[float, float] = (1e-7, 1.0)) -> RoadLevel:
    """`Gq(n0)` maximising the log's likelihood, with its 95 % interval.

    A one-parameter search in `z = log Gq(n0)` (Brent's method on `bounds`, to 0.5 % in `Gq(n0)`), each
    evaluation one pass of the filter; the 95 % interval from the log-likelihood's curvature at the optimum
    (`z0 +- 1.96 / sqrt(-l''(z0))`, a central difference of 0.05 in `z`; for a log of thousands of samples the
    likelihood-ratio interval is the same).

    Parameters
    ----------
    model : LogModel
        The estimator's model (at any road level).
    log : Log
        The recorded samples.
    bounds : tuple of float
        The search interval of `Gq(n0)` [m^3].

    Returns
    -------
    RoadLevel
        The estimate, its interval and class.
    """
    from scipy.optimize import minimize_scalar

    from ridelab.roads.roughness import iso_class_of

    lo, hi = np.log(bounds[0]), np.log(bounds[1])

    def ll(z: float) -> float:
        return log_likelihood(model.at_level(float(np.exp(z))), log)

    best = minimize_scalar(lambda z: -ll(z), bounds=(lo, hi), method="bounded", options={"xatol": 5e-3})
    z0, l0 = float(best.x), -float(best.fun)
    dz = 0.05
    curv = (ll(z0 + dz) + ll(z0 - dz) - 2.0 * l0) / dz**2
    half = 1.96 / np.sqrt(-curv) if curv < 0 else np.inf
    g = float(np.exp(z0))
    ci = (float(np.exp(max(z0 - half, lo))), float(np.exp(min(z0 + half, hi))))
    return RoadLevel(gq_n0=g, ci95=ci, iso_class=iso_class_of(g), log_likelihood=l0)


def consistency(est: Estimate, sensors: Sequence[str], lags: int = 20) -> dict[str, Any]:
    """The model check (docs/how-to/recorded-data.md) of a log's innovations.

    The mean NIS against its 95 % band (chi-square of the log's degrees of freedom over its samples), each
    sensor's normalised innovation variance `mean(nu^2 / S_ii)` against its band (Bonferroni over the sensors),
    the innovations' whiteness (each sensor's normalised innovations, lags 1..`lags`, against `1.96 / sqrt(n)`
    and the family's bound, Bonferroni over sensors and lags); the verdict names the sensors whose innovations are
    too large (or too small).

    Parameters
    ----------
    est : Estimate
        The filter's output on the log.
    sensors : sequence of str
        The sensor names, in column order.
    lags : int
        Largest lag of the whiteness test.

    Returns
    -------
    dict
        The `consistency` block of `estimate.json` (docs/reference/outputs.md).
    """
    from scipy.special import chdtri, ndtri

    have = est.dof > 0
    n_s = int(have.sum())
    total = int(est.dof.sum())
    nis_mean = float(est.nis[have].mean()) if n_s else float("nan")
    band = (float(chdtri(total, 0.975) / n_s), float(chdtri(total, 0.025) / n_s))
    m = len(sensors)
    z = est.innovations / est.innovation_std  # (NaN where missing)
    level = 0.05 / max(m, 1)
    nvar: dict[str, float] = {}
    too_large, too_small = [], []
    rho_max, n_min = 0.0, None
    for i, s in enumerate(sensors):
        zi = z[:, i]
        ok = np.isfinite(zi)
        ni = int(ok.sum())
        v = float(np.mean(zi[ok] ** 2)) if ni else float("nan")
        nvar[s] = v
        lo_i, hi_i = chdtri(ni, 1.0 - level / 2) / ni, chdtri(ni, level / 2) / ni
        if v > hi_i:
            too_large.append(f"{s} ({v:.3g} > {hi_i:.3g})")
        elif v < lo_i:
            too_small.append(f"{s} ({v:.3g} < {lo_i:.3g})")
        zz = np.where(ok, zi, 0.0)
        for lag in range(1, lags + 1):
            pairs = ok[lag:] & ok[:-lag]
            npairs = int(pairs.sum())
            if npairs < 2:
                continue
            r = float(np.dot(zz[lag:], zz[:-lag]) / np.sqrt(np.dot(zz[lag:] ** 2, pairs) * np.dot(zz[:-lag] ** 2, pairs)))
            rho_max = max(rho_max, abs(r))
            n_min = npairs if n_min is None else min(n_min, npairs)
    nn = max(n_min or 1, 1)
    bound = float(1.96 / np.sqrt(nn))
    family = float(ndtri(1.0 - 0.025 / (lags * max(m, 1))) / np.sqrt(nn))
    reasons = []
    if too_large:
        reasons.append("innovations too large on " + ", ".join(too_large))
    if too_small:
        reasons.append("innovations too small on " + ", ".join(too_small))
    if not band[0] <= nis_mean <= band[1]:
        reasons.append(f"NIS mean {nis_mean:.4g} outside its 95 % band [{band[0]:.4g}, {band[1]:.4g}]")
    if rho_max > family:
        reasons.append(f"innovations not white (max |rho| {rho_max:.3g} > {family:.3g})")
    return {
        "nis_mean": nis_mean,
        "nis_band95": [band[0], band[1]],
        "whiteness_max": rho_max,
        "whiteness_bound": bound,
        "whiteness_bound_family": family,
        "normalised_innovation_var": nvar,
        "consistent": not reasons,
        "reason": "; ".join(reasons) if reasons else "the model explains the log",
    }
