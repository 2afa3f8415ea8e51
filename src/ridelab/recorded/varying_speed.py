"""A log at a varying speed (docs/how-to/recorded-data.md): the estimator's model per step at the step's speed, with
the rear axle's road delayed by distance, for the compiled filter and smoother of `ridelab.recorded.kernels`.

The road is a process in distance, `dz/dsigma = A_s z + G_s w` (`ridelab.recorded.model.road_block` at 1 m/s; its
first states each track's height). Over step `k` the front axle covers `ds_k = h u_k`, `u_k = (v_k + v_k+1) / 2` (the
speed column straight between its samples); below `STOP_MPS` at both ends of a step the vehicle stands (`u_k = 0`:
the road input frozen).
The state (in order):

```text
x = [ x_v (vehicle), z_f (the road under the front axle), p (the integral of its heights since the last point),
      rho (the road under the rear axle), y (the integral of its heights since the point it passed),
      d_t,j, M_i,t,j (the points stored behind the front axle, j = 1 newest .. N: each track's height there, the
      moments of its heights from the point before), o_i (each sensor's offset) ]
```

* the points are the rear axle's positions at its samples (`ridelab.recorded.delay_points`): the front stores its
  heights and `p` where it crosses one, within its step, and `p` restarts (a coherent road's shaping-filter states
  stay the axles' own: stored, their bridge gains of 5e4 took the compiled filter's covariance off positive); so
  the rear's road over its step is the piece the front crossed, given by its ends and its moments (as
  `ridelab.recorded.model.log_model`'s delay line at a constant speed), the rest of the piece the Markov road's
  bridge;
* a step is composed part by part between its events, each part exact (Van Loan: the vehicle driven by both roads,
  each the road process at the step's speed, the forces held): where the front stores a point (its heights and `p`
  copied to the point, `p <- 0`), where the rear passes one (its heights and `y` equal to the point's `[d, M]`, then
  `y <- 0`), and at the step's end the bridge towards the next point ahead of the rear, `l` beyond it (`[d; M]_b =
  E(l) [rho; y] + eta`, `eta ~ N(0, V(l))`): each event a Gaussian regression of the step's quantities on it (in
  Joseph form),

  ```text
  q = C inputs + e, e ~ N(0, S)   ->   given  t = E q_r + eta:  K = S_.r E' (E S_rr E' + V)^+,
  C <- C + K (t - E C_r),  S <- (I - K H) S (I - K H)' + K V K'   (H = E on the rows r).
  ```

* sensors as `ridelab.recorded.model.log_model`'s: front corners on `z_f`, rear corners on `rho`.

Where the delay line's points are thinned (`ridelab.recorded.delay_points`: a deceleration within the wheelbase's
delay, a crawl) a rear step spans a point or none and sees the road between them as the bridge; what the front's
measurements saw of the road inside a piece beyond its integral is not kept. The prior is the stationary law of the
model driven at the first moving speed (the state after one period of its points: one Lyapunov solve), the rear's
shaping-filter states from their law given its heights (given both ends' heights they keep their value over a step). A vehicle
without a rear axle at a constant speed is `ridelab.recorded.model.log_model`'s model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ridelab.errors import ScenarioError
from ridelab.models.statespace import Array
from ridelab.models.vehicle import Vehicle, signal_unit
from ridelab.recorded.delay_points import MAX_PER_STEP, STOP_MPS, point_plan
from ridelab.recorded.logs import Log
from ridelab.recorded.model import (
    DEFAULT_OFFSET_STD,
    MOMENT_RTOL,
    _Observed,
    _track_of,
    balanced_stationary_covariance,
    road_block,
)
from ridelab.roads.spec import RoadSpec

__all__ = [
    "STOP_MPS",
    "StepModels",
    "step_speeds",
    "varying_log_model",
]

#: Steps whose exponentials are computed at a time (memory: `(2 n_w)^2` numbers each).
CHUNK = 4096


def step_speeds(log: Log) -> Array:
    """Each step's speed `u_k = (v_k + v_k+1) / 2`, 0 where the vehicle stands at both of its samples.

    Standing is a speed below `STOP_MPS` (a GPS speed's jitter at a standstill); a step from a moving sample to a
    standing one moves at its mean speed (the distance of a stop within a sample kept: the delay line registers the
    rear axle's road to it).

    Parameters
    ----------
    log : Log
        The samples (its `speed_series`, else its constant speed).

    Returns
    -------
    array, shape (n_samples - 1,)
        The speeds [m/s].
    """
    if log.speed_series is None:
        return np.full(log.n - 1, log.speed)
    v = np.asarray(log.speed_series, dtype=float)
    u = 0.5 * (v[1:] + v[:-1])
    return np.where((v[1:] < STOP_MPS) & (v[:-1] < STOP_MPS), 0.0, u)


@dataclass(frozen=True)
class StepModels(_Observed):
    """The estimator's model of a log at a varying speed (module docstring): one transition per step.

    The model is for a road level of `gq_n0` (scaled by `at_level`).

    Parameters
    ----------
    states : tuple of str
        The estimator's states (logical order: vehicle, `q_<track>` and its moments `p<i>_<track>`, the same under
        the rear axle (`_rear`), the points `q_<track>_<j>` and `moment<i>_q_<track>_<j>`, offsets).
    Q : array, shape (n_steps, n_new, n_new)
        The new rows' process noise.
    P0 : array, shape (n, n)
        Prior covariance (logical).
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
        The force feed-through of the reported rows.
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
        The mean speed of the steps that move [m/s].
    delay : float
        The wheelbase delay at that speed [s].
    n_design : int
        The number of design states among `report`.
    n_acc : int
        The number of accelerations among `report`.
    n_dynamic : int
        The states with dynamics (all but the offsets, which come last).
    ring : tuple of int
        `(base, N, n_rings)`: entry `j` (1..N) of ring `r` (the road state `r`) is state `base + r N + j - 1`.
    Fn : array, shape (n_steps, n_new, n_cols)
        Each step's new rows on its columns `cols`.
    cols : array of int, shape (n_steps, n_cols)
        Each step's columns (logical, before the step).
    new : array of int, shape (n_new,)
        The new rows (logical, after the step): vehicle, front and rear road with their moments, each ring's newest
        `MAX_PER_STEP` entries.
    Gu : array, shape (n_steps, n_new, n_forces)
        The held forces' effect on the new rows.
    shift : array of int, shape (n_steps,)
        The points the step stores (the entries the ring shifts by: 0 to `MAX_PER_STEP`).
    spacing : float
        The closest spacing of stored points [m] (`ridelab.recorded.delay_points`).
    """

    Fn: Array
    cols: Array
    new: Array
    Gu: Array
    shift: Array
    spacing: float

    def kernel_steps(self, n_steps: int) -> list[Any]:
        """The transitions as the compiled filter takes them (`ridelab.recorded.kernels`): step `k`'s model `k`, for
        the first `n_steps` samples."""
        c = np.ascontiguousarray
        base, N, T = self.ring
        index = np.zeros(n_steps, dtype=np.int64)
        index[: n_steps - 1] = np.arange(n_steps - 1)
        return [c(self.Fn), c(self.cols, dtype=np.int64), c(self.new, dtype=np.int64), c(self.Gu), c(self.Q),
                c(self.shift, dtype=np.int64), index, int(base), int(N), int(T)]  # fmt: skip

    def dense_transition(self, k: int) -> tuple[Array, Array, Array]:
        """Step `k`'s transition `F` (n, n), force input `G` (n, n_forces) and noise `Q` (n, n), logical (the ring's
        shift where it stores a point)."""
        return _dense(self.Fn[k], self.cols[k], self.new, self.Gu[k], self.Q[k], int(self.shift[k]), self.n, self.ring)


def _dense(Fn: Array, cols: Array, new: Array, Gu: Array, Qn: Array, shift: int, n: int,
           ring: tuple[int, int, int]) -> tuple[Array, Array, Array]:  # fmt: skip
    F = np.eye(n)
    base, N, R = ring
    if shift and N:
        for r in range(R):
            o = base + r * N
            F[o + shift : o + N] = np.eye(n)[o : o + N - shift]
    F[new] = 0.0
    np.add.at(F, (new[:, None], cols[None, :]), Fn)
    G = np.zeros((n, Gu.shape[1]))
    G[new] = Gu
    Q = np.zeros((n, n))
    Q[np.ix_(new, new)] = Qn
    return F, G, Q


def _expm(M: Array) -> Array:
    from scipy.linalg import expm

    out = np.empty_like(M)
    for a in range(0, M.shape[0], CHUNK):
        out[a : a + CHUNK] = expm(M[a : a + CHUNK])
    return out


def _van_loan(A: Array, Qc: Array, t: Array) -> tuple[Array, Array]:
    """`Phi = e^{A t}` and `Q = int_0^t e^{A s} Qc e^{A' s} ds` for stacks `A`, `Qc` (k, n, n), `t` (k,)."""
    k, n, _ = A.shape
    M = np.zeros((k, 2 * n, 2 * n))
    M[:, :n, :n], M[:, :n, n:], M[:, n:, n:] = -A, Qc, np.swapaxes(A, 1, 2)
    E = _expm(M * t[:, None, None])
    Phi = np.swapaxes(E[:, n:, n:], 1, 2)
    Q = Phi @ E[:, :n, n:]
    return Phi, 0.5 * (Q + np.swapaxes(Q, 1, 2))


@dataclass(frozen=True)
class _Joint:
    """The vehicle driven by the front and the rear roads, the forces held: `w = [x_v, z_f, rho, f]` in time at a
    speed `u`: `dw/dt = Aw(u) w + noise of intensity Qw(u)`."""

    A0: Array  # (n_w, n_w): the speed-independent part
    A1: Array  # (n_w, n_w): the road blocks at 1 m/s (times u)
    Q1: Array  # (n_w, n_w): the noise intensity at 1 m/s (times u)
    nx: int  # the rows kept: [x_v, z_f, rho]
    rho: slice

    def steps(self, u: Array, t: Array) -> tuple[Array, Array]:
        """`Phi` (k, nx, n_w) and `Q` (k, nx, nx) over times `t` (k,) at speeds `u` (k,)."""
        A = self.A0[None] + u[:, None, None] * self.A1[None]
        Phi, Q = _van_loan(A, u[:, None, None] * self.Q1[None], t)
        return Phi[:, : self.nx], Q[:, : self.nx, : self.nx]


def _road_law(A_s: Array, Q_s: Array, ell: Array, pick: Array) -> tuple[Array, Array]:
    """The road (with its moments) in distance over `ell` (k,) [m], the rows `pick` observed: `E = (e^{A_s l})_pick`
    (k, n_pick, n) and its noise `V` (k, n_pick, n_pick)."""
    k = ell.size
    Phi, Q = _van_loan(np.broadcast_to(A_s, (k, *A_s.shape)), np.broadcast_to(Q_s, (k, *Q_s.shape)), ell)
    return Phi[:, pick], Q[:, pick][:, :, pick]


#: The pseudo-inverse's cut-off on the correlation matrix of what a step is conditioned on (a point's road state and
#: moments, of different units): directions below it carry no information a sample can resolve.
PINV_RCOND = 1e-12


def _pinv(S: Array) -> Array:
    """The pseudo-inverse of symmetric positive semi-definite `S` (k, m, m) through its correlation matrix (cut at
    `PINV_RCOND`): without the scaling the cut is by units, and near-singular directions of the full car's coherent
    road and its moments gave gains of 5e4 whose rounding the filter could not carry."""
    S = 0.5 * (S + np.swapaxes(S, 1, 2))
    d = np.sqrt(np.maximum(np.diagonal(S, axis1=1, axis2=2), 0.0))
    d = np.where(d > 0, d, 1.0)
    dd = d[:, :, None] * d[:, None, :]
    return np.linalg.pinv(S / dd, rcond=PINV_RCOND, hermitian=True) / dd


@dataclass(frozen=True)
class _Layout:
    """The step's quantities: the dynamic rows `[x_v, z, p, rho, y]` (`nx`), then the points the front stores in
    the step (`no` each: the tracks' heights and the moments since the last point — not the coherent road's shaping
    filter states); the inputs: the start's dynamic rows, the held forces (`nf`), the point the rear passes and the
    next one ahead of it (`no` each). `n_tracks`: the heights among the road's states (its first)."""

    nx: int
    nf: int
    no: int
    z: slice
    p: slice
    rho: slice
    y: slice
    n_tracks: int

    @property
    def stored(self) -> Array:
        """The front's rows a point stores: its heights and moments."""
        return np.r_[self.z.start : self.z.start + self.n_tracks, self.p]

    @property
    def observed(self) -> Array:
        """The rear's rows a point is: its heights and moments."""
        return np.r_[self.rho.start : self.rho.start + self.n_tracks, self.y]

    @property
    def ry(self) -> slice:
        return slice(self.rho.start, self.y.stop)

    def inputs(self, part: str) -> slice:
        start = {"c": self.nx + self.nf, "b": self.nx + self.nf + self.no}[part]
        return slice(start, start + self.no)


def _compose(joint: _Joint, lay: _Layout, u: Array, events: tuple[str, ...], times: Array, h: float, bridge: Any,
             ) -> tuple[Array, Array]:  # fmt: skip
    """One group of steps with the same events (`"F"` the front stores a point, `"R"` the rear passes one) at
    `times` (k, n_events) [s], at speeds `u` (k,) [m/s]: the step's quantities (`_Layout`) as `C @ inputs + e`,
    `e ~ N(0, S)`, composed part by part (module docstring); `bridge`: the next point's law `(E, V)` (k, no, no) from
    the rear's end, or None (no rear). Returns `C` (k, n_q, n_in) and `S` (k, n_q, n_q)."""
    k, nx, nf, no = u.size, lay.nx, lay.nf, lay.no
    n_q = nx + no * events.count("F")
    n_in = nx + nf + 2 * no
    C, S = np.zeros((k, n_q, n_in)), np.zeros((k, n_q, n_q))
    C[:, :nx, :nx] = np.eye(nx)
    sel = np.eye(n_in)
    t0, slot = np.zeros(k), 0

    def condition(rows: slice | Array, target: Array, E: Array, V: Array) -> None:
        # given `target (inputs) = E q[rows] + eta`, eta ~ N(0, V): regress every quantity on the innovation; the
        # covariance in Joseph form, `(I - K H) S (I - K H)' + K V K'` with `H = E` on `rows` (positive semi-definite
        # by construction: the plain `S - K H S` loses it to rounding where `H S H' + V` is ill-conditioned)
        nonlocal C, S
        Et = np.swapaxes(E, 1, 2)
        K = S[:, :, rows] @ Et @ _pinv(E @ S[:, rows][:, :, rows] @ Et + V)
        C = C + K @ (target[None] - E @ C[:, rows])
        IKH = np.broadcast_to(np.eye(n_q), (k, n_q, n_q)).copy()
        IKH[:, :, rows] -= K @ E
        S = IKH @ S @ np.swapaxes(IKH, 1, 2) + K @ V @ np.swapaxes(K, 1, 2)

    for ev, t in [*zip(events, times.T, strict=True), ("end", np.full(k, h))]:
        Phi, Q = joint.steps(u, np.maximum(t - t0, 0.0))
        Px = Phi[:, :, :nx]
        C[:, :nx] = Px @ C[:, :nx]
        C[:, :nx, nx : nx + nf] += Phi[:, :, nx:]
        S[:, :nx] = Px @ S[:, :nx]
        S[:, :, :nx] = S[:, :, :nx] @ np.swapaxes(Px, 1, 2)
        S[:, :nx, :nx] += Q
        t0 = t
        if ev == "F":  # the front stores its heights and moments as a point; its moments restart
            src, dst = lay.stored, slice(nx + slot * no, nx + (slot + 1) * no)
            C[:, dst] = C[:, src]
            S[:, dst] = S[:, src]
            S[:, :, dst] = S[:, :, src]
            C[:, lay.p], S[:, lay.p], S[:, :, lay.p] = 0.0, 0.0, 0.0
            slot += 1
        elif ev == "R":  # the rear is at the point passed: its heights and moments the point's; then they restart
            eye = np.broadcast_to(np.eye(no), (k, no, no))
            obs = lay.observed
            condition(obs, sel[lay.inputs("c")], eye, np.zeros((k, no, no)))
            q = obs[: lay.n_tracks]
            C[:, q], S[:, q], S[:, :, q] = sel[lay.inputs("c")][: lay.n_tracks], 0.0, 0.0
            C[:, lay.y], S[:, lay.y], S[:, :, lay.y] = 0.0, 0.0, 0.0
        elif bridge is not None:  # the step's end: the next point ahead of the rear, `l` beyond it
            condition(lay.ry, sel[lay.inputs("b")], *bridge)
    return C, 0.5 * (S + np.swapaxes(S, 1, 2))


def varying_log_model(
    vehicle: Vehicle,
    road: RoadSpec,
    period: float,
    speeds: Array,
    sensors: Sequence[str],
    noise_std: Sequence[float],
    offset_std: dict[str, float] | None = None,
    coherence: str | None = None,
) -> StepModels:
    """Build the estimator's model of a log at a varying speed (module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle that drove the log.
    road : RoadSpec
        The road level `gq_n0` [m^3] and its cut-off.
    period : float
        The log's sample period [s].
    speeds : array, shape (n_samples - 1,)
        Each step's speed [m/s] (`step_speeds`: 0 where the vehicle stands).
    sensors : sequence of str
        The sensors the filter uses.
    noise_std : sequence of float
        Their white-noise std [SI].
    offset_std : dict or None
        Prior std of each sensor's offset [SI] (default by unit).
    coherence : str or None
        Two wheel tracks: `"isotropic"` (None) or `"independent"` (`ridelab.recorded.model.road_block`).

    Returns
    -------
    StepModels
        The model at the road level `road.gq_n0`.

    Raises
    ------
    ScenarioError
        A log in which the vehicle never moves, a wheelbase shorter than two samples' travel, a vehicle with two wheel
        tracks (not yet), an offset prior of a unit without a default, the coherence `"identical"`.
    """
    sys = vehicle.system
    nv, h = len(sys.states), float(period)
    iu, ir = sys.input_index(sys.forces), sys.input_index(sys.roads)
    A, Bu, Br = sys.A, sys.B[:, iu], sys.B[:, ir]
    isens = sys.output_index(tuple(sensors))
    Cs, Dus, Drs = sys.C[isens], sys.D[np.ix_(isens, iu)], sys.D[np.ix_(isens, ir)]
    tracks = tuple(dict.fromkeys(_track_of(c.lateral) for c in vehicle.corners))
    T = len(tracks)
    rear = [c.road_offset > 0 for c in vehicle.corners]
    L = vehicle.length if any(rear) else 0.0
    A_s, G_s, W_q, P_w = road_block(road, 1.0, T, coherence, vehicle.sides)  # (in distance: the road at 1 m/s)
    Q_s = 0.5 * G_s @ G_s.T
    D = A_s.shape[0]
    Dr = D if L > 0 else 0
    nf = Bu.shape[1]
    u = np.asarray(speeds, dtype=float)
    plan = point_plan(u, h, L)
    N = plan.N
    # the joint system w = [x_v, z_f, p, rho, y, f]
    Cq = np.eye(T, D)
    Mf, Mr = np.zeros((len(sys.roads), T)), np.zeros((len(sys.roads), T))
    for i, c in enumerate(vehicle.corners):
        (Mr if rear[i] else Mf)[i, tracks.index(_track_of(c.lateral))] = 1.0

    def system(K: int) -> tuple[_Layout, _Joint, Array, Array]:
        """The layout, the joint system in time and the road with its `K` moments in distance (`A_m`, `Q_m`: a
        point's `[d; M_0 .. M_K-1]` ahead of the rear's `[rho; y]`; `dM_0/ds = q`, `dM_i/ds = M_i-1`)."""
        Tr = K * T if L > 0 else 0  # (the moments: the front's since its last point, the rear's since its last)
        iz = slice(nv, nv + D)
        ip = slice(iz.stop, iz.stop + Tr)
        irho = slice(ip.stop, ip.stop + Dr)
        iy = slice(irho.stop, irho.stop + Tr)
        nx = iy.stop
        lay = _Layout(nx, nf, T + Tr if Dr else 0, iz, ip, irho, iy, T)
        nw = nx + nf
        A0, A1, Q1 = np.zeros((nw, nw)), np.zeros((nw, nw)), np.zeros((nw, nw))
        A0[:nv, :nv], A0[:nv, iz], A0[:nv, nx:] = A, Br @ Mf @ Cq, Bu
        A1[iz, iz], Q1[iz, iz] = A_s, Q_s
        A_m, Q_m = np.zeros((D + Tr, D + Tr)), np.zeros((D + Tr, D + Tr))
        if Dr:
            A0[:nv, irho] = Br @ Mr @ Cq
            A1[irho, irho], Q1[irho, irho] = A_s, Q_s
            A_m[:D, :D], Q_m[:D, :D] = A_s, Q_s
            for i in range(K):  # (d/dt of a distance moment: u times its source; M_0 of the height, M_i of M_i-1)
                m_f, m_r, m_m = (slice(x.start + i * T, x.start + (i + 1) * T) for x in (ip, iy, slice(D, D)))
                src = Cq if i == 0 else np.eye(T)
                A1[m_f, iz if i == 0 else slice(m_f.start - T, m_f.start)] = src
                A1[m_r, irho if i == 0 else slice(m_r.start - T, m_r.start)] = src
                A_m[m_m, slice(0, D) if i == 0 else slice(m_m.start - T, m_m.start)] = src
        return lay, _Joint(A0, A1, Q1, nx, lay.ry), A_m, Q_m

    def rest(K: int, speed: float) -> float:
        """The largest share of a sensor's noise variance that the rear's road over a step leaves in the vehicle's
        state beyond the piece's ends and its `K` moments (the rear on the points at both ends)."""
        lay, joint, _, _ = system(K)
        Q1 = joint.Q1.copy()
        Q1[lay.z, lay.z] = 0.0  # (the rear's road only: the front's a known input here)
        E = np.eye(lay.ry.stop - lay.ry.start)[lay.observed - lay.ry.start][None]
        V = np.zeros((1, lay.no, lay.no))
        _, S = _compose(replace(joint, Q1=Q1), lay, np.array([speed]), ("R",), np.zeros((1, 1)), h, (E, V))
        Sx = S[0, :nv, :nv]
        return float(np.max(np.einsum("ij,jk,ik->i", Cs, Sx, Cs) / np.square(np.asarray(noise_std, dtype=float))))

    K = 1
    if L > 0:  # (as many moments, 1 or 2, as leave every sensor within MOMENT_RTOL of its noise at every speed)
        fast, slow = float(u.max()), float(u[u > 0].min())
        K = 1 if max(rest(1, fast), rest(1, slow)) <= MOMENT_RTOL else 2
    lay, joint, A_m, Q_m = system(K)
    nx, no = lay.nx, lay.no
    irho = lay.rho
    nw = nx + nf
    n_all = plan.speeds.size
    # the kernel's rows and columns: new rows [x, z, p, rho, y, each ring's newest MAX_PER_STEP entries]; columns
    # [x, z, p, rho, y, the point passed, the next point, each ring's newest MAX_PER_STEP entries]; the rings: the
    # points' road states, then their intervals' integrals
    base, P = nx, MAX_PER_STEP
    nr = no if N else 0
    n_dyn = base + nr * N
    nn, nb = nx + nr * P, nx + nr * (2 + P)
    new = np.array([*range(nx), *(base + r * N + j for r in range(nr) for j in range(P))], dtype=np.int64)
    cols = np.zeros((n_all, nb), dtype=np.int64)
    cols[:, :nx] = np.arange(nx)
    Fn = np.zeros((n_all, nn, nb))
    Gu = np.zeros((n_all, nn, nf))
    Qn = np.zeros((n_all, nn, nn))
    if nr:
        ring = base + np.arange(nr) * N
        cols[:, nx : nx + nr] = ring[None] + plan.jc[:, None] - 1
        cols[:, nx + nr : nx + 2 * nr] = ring[None] + plan.jb[:, None] - 1
        cols[:, nx + 2 * nr :] = (ring[:, None] + np.arange(P)[None]).reshape(-1)[None]
    # the steps in groups with the same events in the same order (the front's stores, the rear's pass)
    rank = (plan.tau <= plan.t1[:, None]) & (np.arange(P)[None] < plan.push[:, None])
    key = plan.push * 4 * (P + 1) + plan.cross * (P + 1) + rank.sum(axis=1)
    for g in np.unique(key):
        idx = np.flatnonzero(key == g)
        n_f, has_r, r_at = int(plan.push[idx[0]]), bool(plan.cross[idx[0]]), int(rank[idx[0]].sum())
        events = ("F",) * n_f if not has_r else (*("F",) * r_at, "R", *("F",) * (n_f - r_at))
        tf = plan.tau[idx, :n_f]
        times = tf if not has_r else np.column_stack([tf[:, :r_at], plan.t1[idx], tf[:, r_at:]])
        for a in range(0, idx.size, CHUNK):
            ix = idx[a : a + CHUNK]
            bridge = _road_law(A_m, Q_m, plan.ell[ix], lay.observed - lay.ry.start) if Dr else None
            C, Sg = _compose(joint, lay, plan.speeds[ix], events, times[a : a + CHUNK], h, bridge)
            # the step's quantities as new rows: the dynamic ones, the points stored (entry j = n_f - slot), the
            # older entries shifted by n_f (copies)
            q_rows, q_dst = list(range(nx)), list(range(nx))
            for slot in range(n_f):
                for r in range(nr):
                    q_rows.append(nx + slot * no + r)
                    q_dst.append(nx + r * P + (n_f - slot - 1))
            qr, qd = np.asarray(q_rows), np.asarray(q_dst)
            inputs = np.r_[0:nx, nw : nw + 2 * nr]
            Fn[ix[:, None], qd[None], : nx + 2 * nr] = C[:, qr][:, :, inputs]
            Gu[ix[:, None], qd[None]] = C[:, qr, nx:nw]
            Qn[ix[:, None, None], qd[None, :, None], qd[None, None, :]] = Sg[:, qr][:, :, qr]
            for r in range(nr):
                for j in range(n_f, P):
                    Fn[ix, nx + r * P + j, nx + 2 * nr + r * P + j - n_f] = 1.0
    n = n_dyn + len(sensors)
    ring_t = (base, N, nr)
    # the prior: the stationary law after one period of the points at the first moving speed
    m = plan.m
    Ap, Qp = np.eye(n_dyn), np.zeros((n_dyn, n_dyn))
    for k in range(m):
        Fk, _, Qk = _dense(Fn[k], cols[k], new, Gu[k], Qn[k], int(plan.push[k]), n_dyn, ring_t)
        Ap, Qp = Fk @ Ap, Fk @ Qp @ Fk.T + Qk
    P0 = np.zeros((n, n))
    if Dr > T:  # (the rear's shaping-filter states from their law given its heights at the period's end: given the
        # heights at both ends of every step they keep their value, an eigenvalue of 1 no Lyapunov solve takes)
        qr = np.arange(irho.start, irho.start + T)
        wr = np.arange(irho.start + T, irho.stop)
        Ap[wr] = W_q @ Ap[qr]
        Qp[wr] = W_q @ Qp[qr]
        Qp[:, wr] = Qp[:, qr] @ W_q.T
        Qp[np.ix_(wr, wr)] += P_w
    P0[:n_dyn, :n_dyn] = balanced_stationary_covariance(Ap, 0.5 * (Qp + Qp.T))
    offset_std = dict(offset_std or {})
    for i, s in enumerate(sensors):
        if s not in offset_std:
            unit = signal_unit(s)
            if unit not in DEFAULT_OFFSET_STD:
                raise ScenarioError(f"log.offset_std.{s}", None, f"a prior std of the offset of {s} [{unit or '-'}]")
            offset_std[s] = DEFAULT_OFFSET_STD[unit]
        P0[n_dyn + i, n_dyn + i] = offset_std[s] ** 2
    # names, sensors and reported rows
    comp = [*(f"q_{t}" for t in tracks), *(f"road_filter{i}" for i in range(D - T))]
    nk = (no - T) if Dr else 0
    ints = [f"p{i}_{t}" for i in range(K) for t in tracks][:nk]
    names = [*sys.states, *comp, *ints, *[f"{c}_rear" for c in [*comp, *ints]][: Dr + nk]]
    moments = [f"moment{i}_q_{t}" for i in range(K) for t in tracks][:nk]
    names += [f"{c}_{j}" for c in [*comp[:T], *moments][:nr] for j in range(1, N + 1)]
    names += [f"offset_{s}" for s in sensors]

    def road_row(i: int) -> Array:
        row = np.zeros(n)
        t = tracks.index(_track_of(vehicle.corners[i].lateral))
        row[(irho.start + t) if rear[i] else (nv + t)] = 1.0
        return row

    m_s = len(sensors)
    Hs = np.zeros((m_s, n))
    Hs[:, :nv] = Cs
    for i in range(len(vehicle.corners)):
        Hs += np.outer(Drs[:, i], road_row(i))
    Hs[np.arange(m_s), n_dyn + np.arange(m_s)] = 1.0
    rows, rnames, rdu = [np.eye(n)[j] for j in range(nv)], list(sys.states), [np.zeros(nf)] * nv
    road_report: dict[int, int] = {}
    for i, c in enumerate(vehicle.corners):
        if not rear[i]:
            road_report.setdefault(tracks.index(_track_of(c.lateral)), len(rows))
        rows.append(road_row(i))
        rnames.append(c.road_state)
        rdu.append(np.zeros(nf))
    n_design = len(rows)
    for acc, out in vehicle.accelerations.items():
        o = sys.output_index((out,))[0]
        row = np.zeros(n)
        row[:nv] = sys.C[o]
        for i in range(len(vehicle.corners)):
            row += sys.D[o, ir[i]] * road_row(i)
        rows.append(row)
        rnames.append(acc)
        rdu.append(sys.D[o, iu])
    n_acc = len(rows) - n_design
    for i, s in enumerate(sensors):
        rows.append(np.eye(n)[n_dyn + i])
        rnames.append(f"offset_{s}")
        rdu.append(np.zeros(nf))
    lg = slice(m, n_all)  # (the log's steps, after the run-in period)
    mean_u = float(moving.mean()) if (moving := u[u > 0]).size else 0.0
    return StepModels(
        states=tuple(names), Fn=np.ascontiguousarray(Fn[lg]), cols=np.ascontiguousarray(cols[lg]), new=new,
        Gu=np.ascontiguousarray(Gu[lg]), Q=np.ascontiguousarray(Qn[lg]), shift=plan.push[lg].astype(np.int64), P0=P0,
        H=Hs, Du=Dus, R=np.asarray(noise_std, dtype=float) ** 2, sensors=tuple(sensors), report=np.array(rows),
        report_du=np.array(rdu), report_names=tuple(rnames), road_report=tuple(road_report[t] for t in range(T)),
        tracks=tracks, gq_n0=road.gq_n0, period=h, speed=mean_u, delay=L / mean_u if L > 0 else 0.0,
        spacing=plan.spacing, n_design=n_design, n_acc=n_acc, n_dynamic=n_dyn, ring=ring_t,
    )  # fmt: skip
