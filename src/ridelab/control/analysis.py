"""Exact stationary statistics of the closed loops (docs/explanation/method.md#truth-plant).

Each controller closes a linear discrete loop around the exactly sampled
truth plant:

```text
xi[k+1] = A xi[k] + Bq [qf[k], qr[k]] + Be e[k] + Bv v[k]
z[k]    = C xi[k] + Dq [qf[k], qr[k]] + Dv v[k]
```

driven by the road samples `qf[k] = q(k dt)`, `qr[k] = q(k dt - tau)` (`q`
the stationary OU road of `ridelab.roads`; sensors and the ideal LQR see
them), the road's exact increment `e[k]` of the vehicle state over the
step and white sensor noise `v`. With the continuous road (docs/explanation/method.md#truth-plant,
the default) `e[k] = int_0^dt e^{A_v (dt-s)} B_road r(t_k + s) ds`; with the
held road (`[plant] road_input = "held"`) `e = 0` and `Bq` carries the
ZOH road columns instead. This is the very system the simulation kernels
run, so simulation and these values agree to within statistical error.

The variance is computed without simulation or quadrature error. With
`tau = (d + eps) dt` (`d` integer, `0 <= eps < 1`) every road step
`[j dt, (j+1) dt]` splits at the rear's sample point into parts of lengths
`(1 - eps) dt` and `eps dt`; over each, the road's end value and its path
integrals through the vehicle are jointly Gaussian given the start
(`ridelab.roads.continuous.path_integral_law`). The OU road is Markov, so one
Lyapunov equation on the joint state
`G[k] = [xi_f[k-d], xi_r[k], y_r[k], q((k-d) dt), qr[k]]` (`xi_f`, `xi_r`
the responses to the front and the rear input; `y_r` the rear path integral
over the part `[k dt - tau, (k-d) dt]` already driven) gives every
covariance, and the front-rear cross term is `A_f^d E[s_f[k-d] s_r[k]']`
with `s_f = [xi_f; q]` and `A_f` the conditional-mean step of `s_f`:
the road after `(k-d) dt` is independent of everything the rear input has
seen. The sensor-noise part is a second Lyapunov equation. The same numbers
follow from integrating the response PSD of the same joint system
(`response_psd`), which the tests check.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from ridelab.control.controllers import ControllerDesign
from ridelab.control.kalman import DiscreteDesign
from ridelab.models.design import LOOKAHEAD_SENSOR, DesignModel, sensor_rows, state_map
from ridelab.models.statespace import Array, StateSpace, stationary_covariance, zoh
from ridelab.roads.continuous import source_law
from ridelab.roads.inputs import split_delay
from ridelab.roads.spec import RoadSpec, TrackSource, ou_source

__all__ = [
    "DiscreteLoop",
    "loop_system",
    "output_covariance",
    "exact_rms",
]

#: How the truth plant receives the road (docs/explanation/method.md#truth-plant): moving within a step, or held.
ROAD_INPUTS = ("continuous", "held")


@dataclass(frozen=True)
class DiscreteLoop:
    """A closed loop as a discrete LTI system driven by the road and sensor noise.

    Parameters
    ----------
    controller : str
        The controller's feedback kind (`"none"`, `"state"` or `"estimate"`).
    A : array, shape (n, n)
        Loop state transition over one step.
    Bq : array, shape (n, 2)
        From the road samples `[qf, qr]` [per m].
    Be : array, shape (n, n_v)
        From the road's exact increment of the truth vehicle state (zero: held road).
    Bv : array, shape (n, m)
        From the sensor noise.
    C : array, shape (p, n)
        Output rows.
    Dq : array, shape (p, 2)
        Road feedthrough to the outputs.
    Dv : array, shape (p, m)
        Sensor-noise feedthrough to the outputs.
    Rv : array, shape (m, m)
        Sensor noise covariance per sample.
    outputs : tuple of str
        Names of the `p` outputs.
    dt : float
        Sample period [s].
    A_v : array, shape (n_v, n_v)
        Continuous truth vehicle matrix [1/s].
    B_road : array, shape (n_v, 2)
        Its road columns.
    road_input : str
        `"continuous"` or `"held"`.
    sources : tuple
        The independent road processes and the loop's columns for each: `(source, Bq, Dq, B_road)` (each as above:
        how the source's road under the front and the rear axle enters); empty: the ISO road of the statistics'
        `RoadSpec` on every track through `Bq`, `Dq`, `B_road`.
    Bq_ahead : array, shape (n, 1), or None
        From a look-ahead sensor's road sample, the road `ahead_steps` samples before it reaches the front wheels
        (None: no look-ahead).
    Dq_ahead : array, shape (p, 1), or None
        Its feedthrough to the outputs.
    ahead_steps : int
        That lead in samples.
    """

    controller: str
    A: Array
    Bq: Array
    Be: Array
    Bv: Array
    C: Array
    Dq: Array
    Dv: Array
    Rv: Array
    outputs: tuple[str, ...]
    dt: float
    A_v: Array
    B_road: Array
    road_input: str = "continuous"
    sources: tuple[tuple[TrackSource, Array, Array, Array], ...] = ()
    Bq_ahead: Array | None = None
    Dq_ahead: Array | None = None
    ahead_steps: int = 0

    def road_sources(self, road: RoadSpec, speed: float) -> tuple[tuple[TrackSource, Array, Array, Array], ...]:
        """The independent road processes driving the loop (see `sources`)."""
        return self.sources or ((ou_source(road, speed), self.Bq, self.Dq, self.B_road),)

    def output_index(self, names: Sequence[str]) -> list[int]:
        """Indices of the named outputs."""
        return [self.outputs.index(n) for n in names]

    def to_control(self) -> Any:
        """The loop as a discrete python-control `StateSpace` (step `dt`): inputs the road under the front and
        the rear axle (`road_front_axle`, `road_rear_axle`), with the continuous road also the road's exact
        increment of each truth state (`e_<i>`), and each sensor's noise (`v_<j>`); outputs the loop's.
        """
        from ridelab.models.statespace import to_control

        ne, nv = self.Be.shape[1] if self.road_input == "continuous" else 0, self.Bv.shape[1]
        B = np.hstack([self.Bq, self.Be[:, :ne], self.Bv])
        D = np.hstack([self.Dq, np.zeros((len(self.outputs), ne)), self.Dv])
        inputs = ["road_front_axle", "road_rear_axle", *(f"e_{i}" for i in range(ne)), *(f"v_{j}" for j in range(nv))]
        return to_control(self.A, B, self.C, D, [f"x{i}" for i in range(self.A.shape[0])], inputs, self.outputs,
                          self.dt, self.controller)  # fmt: skip


def loop_system(
    vehicle: StateSpace,
    ctrl: ControllerDesign,
    dt: float,
    outputs: Sequence[str],
    road_input: str = "continuous",
    axles: Array | None = None,
    sources: Sequence[tuple[TrackSource, Array]] = (),
) -> DiscreteLoop:
    """The discrete closed loop of a controller around the truth vehicle.

    `"none"`: `u = 0`. `"state"`: `u = -Kx x - Kr r`. `"estimate"`: with
    `x(k|k) = L Cs x + (I - L Cy) x(k|k-1) + L (Ds_u - Dy) u[k-1] + L Ds_r r + L v`
    (`Ds_u` the truth's, `Dy` the filter's force feed-through: equal for the
    design vehicle), `u = -K x(k|k)` and `x(k+1|k) = (Ad - Bd K) x(k|k)`;
    the loop state is `[x, x(k|k-1), u[k-1]]` (`u[k-1]` dropped when the two agree).

    Parameters
    ----------
    vehicle : StateSpace
        Truth vehicle, inputs forces + road heights.
    ctrl : ControllerDesign
        The controller (a linear law).
    dt : float
        Sample period [s].
    outputs : sequence of str
        Vehicle outputs (forces included).
    road_input : str
        `"continuous"` (road moves within a step; default) or `"held"`.
    axles : array, shape (n_roads, 2) or None
        Which axle each road input is at (`Vehicle.axle_map`): the loop is driven by the front and rear axle's
        road; None: the road inputs are `[front, rear]`.
    sources : sequence of (TrackSource, array (n_roads, 2))
        Independent road processes and how each one's road under the front and the rear axle enters the road inputs
        (two coherent wheel tracks, `ridelab.roads.spec.track_sources`); empty: one ISO road through `axles`.

    Returns
    -------
    DiscreteLoop
        The closed loop.
    """
    if road_input not in ROAD_INPUTS:
        raise ValueError(f"road_input must be one of {ROAD_INPUTS}, got {road_input!r}")
    ir = vehicle.input_index(vehicle.roads)
    P = np.eye(2) if axles is None else np.asarray(axles, dtype=float)
    if P.shape != (len(ir), 2):
        raise ValueError(f"axles must have shape ({len(ir)}, 2) for the road inputs {vehicle.roads}, got {P.shape}")
    # the road enters every block linearly on the right: the loop is built once on the road inputs themselves and
    # folded onto the axles (and onto each road process's axles)
    raw = _loop_on_roads(vehicle, ctrl, dt, outputs, road_input)
    folds = tuple((src, raw.Bq @ Ps, raw.Dq @ Ps, raw.B_road @ Ps) for src, Ps in sources)
    return dataclasses.replace(raw, Bq=raw.Bq @ P, Dq=raw.Dq @ P, B_road=raw.B_road @ P, sources=folds)


def _loop_on_roads(
    vehicle: StateSpace, ctrl: ControllerDesign, dt: float, outputs: Sequence[str], road_input: str
) -> DiscreteLoop:
    """`loop_system` with `Bq`, `Dq` and `B_road` on the vehicle's road inputs (one column each)."""
    iu, ir = vehicle.input_index(vehicle.forces), vehicle.input_index(vehicle.roads)
    Phi, G = zoh(vehicle.A, vehicle.B, dt)
    Gu = G[:, iu]
    Gr = G[:, ir] if road_input == "held" else np.zeros((Phi.shape[0], len(ir)))
    iy = vehicle.output_index(outputs)
    Cz, Dzu, Dzr = vehicle.C[iy], vehicle.D[np.ix_(iy, iu)], vehicle.D[np.ix_(iy, ir)]
    ns = Phi.shape[0]
    p = len(iy)
    common: dict[str, Any] = {
        "outputs": tuple(outputs), "dt": dt, "A_v": vehicle.A, "B_road": vehicle.B[:, ir], "road_input": road_input,
    }  # fmt: skip
    Ev = np.eye(ns) if road_input == "continuous" else np.zeros((ns, ns))
    if ctrl.feedback == "none":
        z0 = np.zeros((0, 0))
        return DiscreteLoop(ctrl.name, Phi, Gr, Ev, np.zeros((ns, 0)), Cz, Dzr, np.zeros((p, 0)), z0, **common)
    assert ctrl.K is not None
    K = ctrl.K
    if ctrl.feedback == "state":
        M, N = state_map(ctrl.states, vehicle.states, ctrl.road_states, n_roads=Gr.shape[1])
        Kx, Kr = K @ M, K @ N
        return DiscreteLoop(
            ctrl.name, Phi - Gu @ Kx, Gr - Gu @ Kr, Ev, np.zeros((ns, 0)), Cz - Dzu @ Kx, Dzr - Dzu @ Kr, np.zeros((p, 0)),
            np.zeros((0, 0)), **common,
        )  # fmt: skip
    kf = ctrl.kalman
    assert kf is not None
    Cs, Dsr, Dsu = sensor_rows(vehicle, kf.sensors)
    L = kf.L
    nx = L.shape[0]
    # the truth's force feed-through Dsu u[k-1] against the filter's Dy u[k-1]: they
    # cancel for the design vehicle, not for a perturbed one (loop state u[k-1])
    Mx, Mp, Mu, Mr, Mv = L @ Cs, np.eye(nx) - L @ kf.Cy, L @ (Dsu - kf.Dy), L @ Dsr, L
    F = kf.model.Ad - kf.model.Bd @ K
    GK, DK = Gu @ K, Dzu @ K
    if not Mu.any():  # the design vehicle: no u[k-1] state needed
        A = np.block([[Phi - GK @ Mx, -GK @ Mp], [F @ Mx, F @ Mp]])
        Bq = np.vstack([Gr - GK @ Mr, F @ Mr])
        Bv = np.vstack([-GK @ Mv, F @ Mv])
        C = np.hstack([Cz - DK @ Mx, -DK @ Mp])
        Be = np.vstack([Ev, np.zeros((nx, ns))])
        return DiscreteLoop(ctrl.name, A, Bq, Be, Bv, C, Dzr - DK @ Mr, -DK @ Mv, kf.Rv, **common,
                            **_ahead(ctrl, dt, L, [-GK, F], -DK))  # fmt: skip
    A = np.block([[Phi - GK @ Mx, -GK @ Mp, -GK @ Mu], [F @ Mx, F @ Mp, F @ Mu], [-K @ Mx, -K @ Mp, -K @ Mu]])
    Bq = np.vstack([Gr - GK @ Mr, F @ Mr, -K @ Mr])
    Bv = np.vstack([-GK @ Mv, F @ Mv, -K @ Mv])
    C = np.hstack([Cz - DK @ Mx, -DK @ Mp, -DK @ Mu])
    Be = np.vstack([Ev, np.zeros((nx + K.shape[0], ns))])
    return DiscreteLoop(ctrl.name, A, Bq, Be, Bv, C, Dzr - DK @ Mr, -DK @ Mv, kf.Rv, **common,
                        **_ahead(ctrl, dt, L, [-GK, F, -K], -DK))  # fmt: skip


def _ahead(ctrl: ControllerDesign, dt: float, L: Array, blocks: list[Array], DK: Array) -> dict[str, Any]:
    """A look-ahead sensor's columns of the loop (`Bq_ahead`, `Dq_ahead`, `ahead_steps`): its sample enters the
    filter's update through its column of `L`, then every block as the other sensors' road samples do.
    """
    kf = ctrl.kalman
    if kf is None or LOOKAHEAD_SENSOR not in kf.sensors:
        return {}
    la = L[:, [kf.sensors.index(LOOKAHEAD_SENSOR)]]
    steps = round(ctrl.lookahead_s / dt)
    if steps < 1 or abs(steps * dt - ctrl.lookahead_s) > 1e-9 * ctrl.lookahead_s:
        raise ValueError(f"controller {ctrl.name!r}: its look-ahead {ctrl.lookahead_s} s is not a whole number of steps")
    return {"Bq_ahead": np.vstack([b @ la for b in blocks]), "Dq_ahead": DK @ la, "ahead_steps": steps}


@dataclass(frozen=True)
class RoadSystem:
    """The joint front/rear system of the module doc for one road process of `m` states, driven by white noise
    `n` (cov `Sn`).

    `G[k+1] = T G[k] + W n[k]`; `G = [xi_f, xi_r, y_r, s_a, s_r]` (`s_a` the road state at the front's sample,
    `s_r` at the rear's). `Af`, `d`: the conditional-mean step of `[xi_f, s_a]` and the integer delay;
    `phi`: the road state's step `P2 P1` (m, m); `Cf`, `Cr`: the outputs on `[xi, s]` front and rear.
    """

    T: Array
    W: Array
    Sn: Array
    Af: Array
    d: int
    n: int
    nv: int
    m: int
    phi: Array
    Cf: Array
    Cr: Array
    Ls: Array


def road_system(loop: DiscreteLoop, fold: tuple[TrackSource, Array, Array, Array], delay: float) -> RoadSystem:
    source, Bq, Dq, B_road = fold
    A, Be = loop.A, loop.Be
    n, nv, m = A.shape[0], loop.A_v.shape[0], source.m
    c = source.c
    d, eps = split_delay(delay, loop.dt)
    la = source_law(source, loop.A_v, B_road, (1.0 - eps) * loop.dt)
    lb = source_law(source, loop.A_v, B_road, eps * loop.dt)
    G1f, G1r, P1 = la.gamma[:nv], la.gamma[nv : 2 * nv], la.gamma[2 * nv :]
    G2f, G2r, P2 = lb.gamma[:nv], lb.gamma[nv : 2 * nv], lb.gamma[2 * nv :]
    E1, E2 = la.exp_a, lb.exp_a
    bqf, bqr = np.outer(Bq[:, 0], c), np.outer(Bq[:, 1], c)  # (n, m): the sampled heights' columns per road state
    gamma_f = E2 @ G1f + G2f @ P1  # conditional mean of the front increment per unit of s_a
    # indices in G and in the noise n = [n1f, n1r, n1s, n2f, n2r, n2s]
    iF, iR, iY = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + nv)
    ia, ir_ = slice(2 * n + nv, 2 * n + nv + m), slice(2 * n + nv + m, 2 * n + nv + 2 * m)
    nG = 2 * n + nv + 2 * m
    jf1, jr1, jq1 = slice(0, nv), slice(nv, 2 * nv), slice(2 * nv, 2 * nv + m)
    o = 2 * nv + m
    jf2, jr2, jq2 = slice(o, o + nv), slice(o + nv, o + 2 * nv), slice(o + 2 * nv, o + 2 * nv + m)
    nn = 2 * o
    T = np.zeros((nG, nG))
    Wn = np.zeros((nG, nn))
    T[iF, iF] = A
    T[iF, ia] = bqf + Be @ gamma_f
    Wn[iF, jf1] = Be @ E2
    Wn[iF, jq1] = Be @ G2f
    Wn[iF, jf2] = Be
    T[iR, iR] = A
    T[iR, ir_] = bqr
    T[iR, iY] = Be @ E1
    T[iR, ia] = Be @ G1r
    Wn[iR, jr1] = Be
    T[iY, ia] = G2r @ P1
    Wn[iY, jq1] = G2r
    Wn[iY, jr2] = np.eye(nv)
    T[ia, ia] = P2 @ P1
    Wn[ia, jq1] = P2
    Wn[ia, jq2] = np.eye(m)
    T[ir_, ia] = P1
    Wn[ir_, jq1] = np.eye(m)
    Sn = sla.block_diag(la.cov, lb.cov)
    Af = np.zeros((n + m, n + m))
    Af[:n, :n] = A
    Af[:n, n:] = T[iF, ia]
    Af[n:, n:] = P2 @ P1
    Cf = np.hstack([loop.C, np.outer(Dq[:, 0], c)])
    Cr = np.hstack([loop.C, np.outer(Dq[:, 1], c)])
    Ls = sla.block_diag(la.sqrt_cov, lb.sqrt_cov)  # Sn = Ls Ls' (the laws' factors of numerical rank)
    return RoadSystem(T=T, W=Wn, Sn=Sn, Af=Af, d=d, n=n, nv=nv, m=m, phi=P2 @ P1, Cf=Cf, Cr=Cr, Ls=Ls)


def ahead_columns(loop: DiscreteLoop, fold: tuple[TrackSource, Array, Array, Array]) -> tuple[Array, Array]:
    """A look-ahead sensor's loop columns on the road process's state: `bql` (n, m) into the loop state and `CL`
    (p, n + m), the outputs on `[x_L, s]`.
    """
    assert loop.Bq_ahead is not None and loop.Dq_ahead is not None
    c = fold[0].c
    return np.outer(loop.Bq_ahead[:, 0], c), np.hstack([loop.C, np.outer(loop.Dq_ahead[:, 0], c)])


def output_covariance(loop: DiscreteLoop, road: RoadSpec, speed: float, delay: float) -> Array:
    """Exact stationary covariance of the loop outputs.

    The sum over the independent road processes (`DiscreteLoop.sources`; one ISO road by default) and the sensor
    noise.

    Parameters
    ----------
    loop : DiscreteLoop
        The closed loop.
    road : RoadSpec
        The random road.
    speed : float
        Vehicle speed [m/s].
    delay : float
        Rear-wheel delay `(lf + lr)/u` [s].

    Returns
    -------
    array, shape (p, p)
        The covariance [output units squared].
    """
    cov = np.zeros((len(loop.outputs), len(loop.outputs)))
    folds = loop.road_sources(road, speed)
    if loop.Bq_ahead is not None and len(folds) != 1:
        raise ValueError("a look-ahead sensor needs one road process (a vehicle with one wheel track)")
    for fold in folds:
        rs = road_system(loop, fold, delay)
        n, nv, m = rs.n, rs.nv, rs.m
        T, Q = rs.T, rs.W @ rs.Sn @ rs.W.T
        if loop.Bq_ahead is not None:  # the look-ahead replica, driven by the front's road state (aligned in time)
            bql, CL = ahead_columns(loop, fold)
            nG = T.shape[0]
            T = np.block([[T, np.zeros((nG, n))], [np.zeros((n, nG)), loop.A]])
            T[nG:, 2 * n + nv : 2 * n + nv + m] = bql
            Q = sla.block_diag(Q, np.zeros((n, n)))
        X = stationary_covariance(T, Q)
        fi = [*range(n), *range(2 * n + nv, 2 * n + nv + m)]
        ri = [*range(n, 2 * n), *range(2 * n + nv + m, 2 * n + nv + 2 * m)]
        Xfr = np.linalg.matrix_power(rs.Af, rs.d) @ X[np.ix_(fi, ri)]
        cross = rs.Cf @ Xfr @ rs.Cr.T
        cov += rs.Cf @ X[np.ix_(fi, fi)] @ rs.Cf.T + rs.Cr @ X[np.ix_(ri, ri)] @ rs.Cr.T + cross + cross.T
        if loop.Bq_ahead is not None:
            # the true look-ahead replica at t_k is the aligned one ahead_steps later: E[yL(k) yF(k)'] =
            # CL AfL^m X[L, F] Cf', E[yL(k) yR(k)'] = CL AfL^(m + d) X[L, R] Cr' (AfL its conditional-mean step)
            nG = rs.T.shape[0]
            li = [*range(nG, nG + n), *range(2 * n + nv, 2 * n + nv + m)]
            AfL = np.zeros((n + m, n + m))
            AfL[:n, :n], AfL[:n, n:], AfL[n:, n:] = loop.A, bql, rs.phi
            Pm = np.linalg.matrix_power(AfL, loop.ahead_steps)
            c_lf = CL @ Pm @ X[np.ix_(li, fi)] @ rs.Cf.T
            c_lr = CL @ Pm @ np.linalg.matrix_power(AfL, rs.d) @ X[np.ix_(li, ri)] @ rs.Cr.T
            cov += CL @ X[np.ix_(li, li)] @ CL.T + c_lf + c_lf.T + c_lr + c_lr.T
    if loop.Bv.shape[1]:
        C = loop.C
        Xv = stationary_covariance(loop.A, loop.Bv @ loop.Rv @ loop.Bv.T)
        cov = cov + C @ Xv @ C.T + loop.Dv @ loop.Rv @ loop.Dv.T
    return 0.5 * (cov + cov.T)


def exact_rms(loop: DiscreteLoop, road: RoadSpec, speed: float, delay: float) -> dict[str, float]:
    """Exact stationary RMS of every loop output.

    Parameters
    ----------
    loop : DiscreteLoop
        The closed loop.
    road : RoadSpec
        The random road.
    speed : float
        Vehicle speed [m/s].
    delay : float
        Rear-wheel delay [s].

    Returns
    -------
    dict of str to float
        RMS per output [output units].
    """
    cov = output_covariance(loop, road, speed, delay)
    return {name: float(np.sqrt(max(cov[j, j], 0.0))) for j, name in enumerate(loop.outputs)}


def design_model_rms(
    model_sys: StateSpace, truth: DiscreteDesign, ctrl: ControllerDesign, outputs: Sequence[str]
) -> dict[str, float]:
    """Exact RMS with the design model as truth (independent rear road, Van Loan road noise).

    A Lyapunov solution alone is exact here (docs/explanation/method.md#truth-plant). For an estimating
    controller the loop state is `[xa, x(k|k-1)]`; its filter may model more
    noise than the truth has (loop transfer recovery), the truth keeps `truth.Qd`.

    Parameters
    ----------
    model_sys : StateSpace
        The design model (outputs with road folded into `C`).
    truth : DiscreteDesign
        Its exact discretisation (`Ad`, `Bd`, `Qd`).
    ctrl : ControllerDesign
    outputs : sequence of str
    """
    Ad, Bd, Qd = truth.Ad, truth.Bd, truth.Qd
    iy = model_sys.output_index(outputs)
    iu = model_sys.input_index(model_sys.forces)
    Ca, Da = model_sys.C[iy], model_sys.D[np.ix_(iy, iu)]
    n = Ad.shape[0]
    if ctrl.feedback == "none":
        cov = Ca @ stationary_covariance(Ad, Qd) @ Ca.T
    elif ctrl.feedback == "state":
        K = ctrl.K
        assert K is not None
        cov = (Ca - Da @ K) @ stationary_covariance(Ad - Bd @ K, Qd) @ (Ca - Da @ K).T
    else:
        kf = ctrl.kalman
        K = ctrl.K
        assert kf is not None and K is not None
        L, Cy = kf.L, kf.Cy
        F = kf.model.Ad - kf.model.Bd @ K
        A = np.block([[Ad - Bd @ K @ L @ Cy, -Bd @ K @ (np.eye(n) - L @ Cy)], [F @ L @ Cy, F @ (np.eye(n) - L @ Cy)]])
        Bw = np.vstack([np.eye(n), np.zeros((n, n))])
        Bv = np.vstack([-Bd @ K @ L, F @ L])
        X = stationary_covariance(A, Bw @ Qd @ Bw.T + Bv @ kf.Rv @ Bv.T)
        C = np.hstack([Ca - Da @ K @ L @ Cy, -Da @ K @ (np.eye(n) - L @ Cy)])
        Dv = -Da @ K @ L
        cov = C @ X @ C.T + Dv @ kf.Rv @ Dv.T
    return {name: float(np.sqrt(max(cov[j, j], 0.0))) for j, name in enumerate(outputs)}


def sampled_lq_cost_rate(
    model: DesignModel, ctrl: ControllerDesign, weights: Mapping[str, float], force_weight: float, dt: float
) -> float:
    """Exact stationary LQ cost per unit time of the sampled loop, design model as truth [cost units / s].

    `J = lim (1/T) E int_0^T (z' Wq z + r u' u) dt` with the force held over
    each step and the road noise of the design model (Van Loan):
    `J = (E[[xa; u]' Md [xa; u]] + int_0^dt tr(Q Qd(s)) ds) / dt`
    (`ridelab.control.lq.sampled_cost`; `Q = Cz' Wq Cz`, `Qd(s)` the noise
    accumulated within the step — the same for every controller). `u = -K xa`
    (state feedback), `u = -K x(k|k)` (estimate; the joint covariance of
    `[xa, x(k|k-1)]` from one Lyapunov equation) or `u = 0`. What
    `ridelab.control.lq.dlqr` minimises for state feedback.

    Parameters
    ----------
    model : DesignModel
        The controller's design model.
    ctrl : ControllerDesign
    weights : mapping of output name to weight; force_weight : float [1/N^2]
    dt : float
        [s].
    """
    from ridelab.control.kalman import discretise
    from ridelab.control.lq import sampled_cost
    from ridelab.models.statespace import van_loan

    sys = model.forces
    _, _, Qd_c, Nd, Rd = sampled_cost(sys, weights, force_weight, dt)
    Md = np.block([[Qd_c, Nd], [Nd.T, Rd]])
    truth = discretise(model, dt)
    Ad, Bd, W = truth.Ad, truth.Bd, truth.Qd
    n, m = Bd.shape
    if ctrl.feedback == "none":
        T, Tv, Rv = np.vstack([np.eye(n), np.zeros((m, n))]), np.zeros((n + m, 0)), np.zeros((0, 0))
        X = stationary_covariance(Ad, W)
    elif ctrl.feedback == "state":
        K = ctrl.K
        assert K is not None
        T, Tv, X, Rv = np.vstack([np.eye(n), -K]), np.zeros((n + m, 0)), stationary_covariance(Ad - Bd @ K, W), np.zeros((0, 0))
    else:
        kf, K = ctrl.kalman, ctrl.K
        assert kf is not None and K is not None
        L, Cy = kf.L, kf.Cy
        F = kf.model.Ad - kf.model.Bd @ K
        M = np.eye(n) - L @ Cy
        A = np.block([[Ad - Bd @ K @ L @ Cy, -Bd @ K @ M], [F @ L @ Cy, F @ M]])
        Bw = np.vstack([np.eye(n), np.zeros((n, n))])
        Bv = np.vstack([-Bd @ K @ L, F @ L])
        X = stationary_covariance(A, Bw @ W @ Bw.T + Bv @ kf.Rv @ Bv.T)
        T = np.block([[np.eye(n), np.zeros((n, n))], [-K @ L @ Cy, -K @ M]])
        Tv, Rv = np.vstack([np.zeros((n, Cy.shape[0])), -K @ L]), kf.Rv
    E = T @ X @ T.T + Tv @ Rv @ Tv.T
    idx = sys.output_index(list(weights))
    Cz = sys.C[idx]
    Q = Cz.T @ np.diag([float(weights[k]) for k in weights]) @ Cz
    # within-step noise: int_0^dt tr(Q Qd(s)) ds by 8-point Gauss-Legendre (Qd(s) is smooth in s)
    xg, wg = np.polynomial.legendre.leggauss(8)
    intra = sum(
        0.5 * dt * wk * float(np.trace(Q @ van_loan(sys.A, model.process_noise, 0.5 * dt * (xk + 1))[1]))
        for xk, wk in zip(xg, wg, strict=True)
    )
    return float((np.trace(Md @ E) + intra) / dt)
