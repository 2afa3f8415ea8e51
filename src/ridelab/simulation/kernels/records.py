"""The records the compiled loop kernels take (numba accepts named tuples of arrays and scalars as arguments):
what a reader of `ridelab.simulation.kernels.loop` and `ridelab.simulation.kernels.linear.linear_steps`
sees go in and out, by name. Shapes: `n` steps, `n_p` plant states, `nx` filter states, `ny` sensors, `n_f` forces, `n_c`
corners, `m` substeps, `R` realisations (the batch axis, last).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ridelab.models.statespace import Array

__all__: list[str] = []  # internal: no public names (see the API reference)


class PlantArrays(NamedTuple):
    """The truth plant (`ridelab.models.nonlinear`; the linear truth is it with every limit off and one substep).

    Parameters
    ----------
    E, G1u, G1n, G2n : array
        The substep's transition and its force and nonlinear-force columns (ETD2).
    E_full, G1u_full : array
        The same over a whole control step (every limit inactive).
    substeps : int
        Integration steps per control step.
    force_limit : float
        Actuator force limit [N] (inf: none).
    lag : bool
        The actuator forces are plant states (first-order lag); lag_gamma : float — its step average.
    Mnl : array, shape (2 n_c, n_p)
        Suspension deflections and wheel heights from the plant state.
    travel_limit : float
        Suspension travel to the bump stop [m] (inf: none); bump_k : array, shape (n_c,) [N/m].
    kt : array, shape (n_c,)
        Tyre stiffness [N/m]; static_load : array, shape (n_c,) — static tyre load [N].
    lift_off : bool
        Tyres can lose contact.
    """

    E: Array
    G1u: Array
    G1n: Array
    G2n: Array
    E_full: Array
    G1u_full: Array
    substeps: int
    force_limit: float
    lag: bool
    lag_gamma: float
    Mnl: Array
    travel_limit: float
    bump_k: Array
    kt: Array
    static_load: Array
    lift_off: bool


class PlantInputs(NamedTuple):
    """A batch's road and start (batch axis last).

    Parameters
    ----------
    p0 : array, shape (n_p, R)
        Plant state at t_0.
    r : array, shape (n, n_roads, R)
        Road under the tyres at the control steps [m].
    r0s, r1s : array, shape (n, m, n_roads, R)
        Road at each substep's start and end [m].
    inc_sub : array, shape (n, m, n_p, R)
        The road's exact increment of the plant state per substep.
    inc_full : array, shape (n, n_p, R)
        The same over each control step.
    """

    p0: Array
    r: Array
    r0s: Array
    r1s: Array
    inc_sub: Array
    inc_full: Array


class MpcArrays(NamedTuple):
    """A predictive law's QP (`ridelab.mpc.problem.MpcProblem`) as the kernel takes it (`ridelab.mpc.solver`: the
    variables `w = [z; s]`, `nz` moves and `ns` soft rows' values, `nd` rate rows, `nx` design states); `on` False:
    no QP (the law is `-K x`; the arrays are empty).

    Parameters
    ----------
    on : bool; Hw, Mw : (nw, nw) — the Hessian and its inverse; Fw, Gw : (nw, nx); H : (nz, nz), F : (nz, nx) — the
    moves' own (the soft rows aside); lo, hi : (nz,) [N]
    rate_step : float [N]; d_plus, d_minus : (nd,) int64; d_hi : (nd,) [N] — the rate rows
    A_s : (ns, nz); B_s : (ns, nx); c_lo, c_hi : (ns,) [m] — the soft rows
    shift_index : (n_b,) int64; shift_weight : (n_b,) — the warm start (`ridelab.mpc.blocking.shift_map`)
    rows_per_step : int
        Soft rows per knot.
    """

    on: bool
    Hw: Array
    Mw: Array
    Fw: Array
    Gw: Array
    H: Array
    F: Array
    lo: Array
    hi: Array
    rate_step: float
    d_plus: Array
    d_minus: Array
    d_hi: Array
    A_s: Array
    B_s: Array
    c_lo: Array
    c_hi: Array
    shift_index: Array
    shift_weight: Array
    rows_per_step: int


class ControllerArrays(NamedTuple):
    """A controller and its sensors' samples as `ridelab.simulation.kernels.loop` takes them.

    Shared by a batch: the matrices, the filter and the flags. Per realisation (batch axis last): `d` (n, ny, R)
    additive sensor part [sensor units], `missing` (n, ny, R), `stuck_at` (ny, R) [step], `xp0` (nx, R).
    """

    K: Array
    Mp: Array
    Mr: Array
    Cs: Array
    Ds_u: Array
    Ds_nl: Array
    d: Array
    missing: Array
    stuck_at: Array
    Ad: Array
    Bd: Array
    Cy: Array
    Dy: Array
    Qd: Array
    Rv: Array
    P0: Array
    P_ss: Array
    L_ss: Array
    Pf_ss: Array
    S_ss_diag: Array
    steady0: bool
    L_sched: Array
    Pp_sched: Array
    xp0: Array
    gate: float
    partial: bool
    commanded: bool
    count_from: int
    healthy: bool
    Vrel: Array
    c_lo: float
    c_hi: float
    semi: bool
    mpc: MpcArrays


class PlantRecords(NamedTuple):
    """What `ridelab.simulation.kernels.loop` writes (a record of no steps, length 0 on its first axis, is skipped).

    Parameters
    ----------
    Pst : array, shape (n, n_p, R)
        Plant state; F_rec : array, shape (n, n_f, R) — force applied from t_k [N].
    XF : array, shape (n, nx, R)
        `x(k|k)`; used : array of bool, shape (n, ny, R) — rows used.
    counts : array, shape (2 + 3 n_c, R)
        Events (`ridelab.simulation.arrays.n_counts`).
    NU : array, shape (n, ny, R)
        Innovations.
    qp : array, shape (QP_STATS, R) or (0, 0)
        A predictive law's solves (`QP_ROWS`), counted from `count_from` (the worst KKT residual over every
        solve).
    """

    Pst: Array
    F_rec: Array
    XF: Array
    used: Array
    counts: Array
    NU: Array
    qp: Array = np.zeros((0, 0))


#: The rows of `PlantRecords.qp`: samples with a constraint active, QPs solved (not the unconstrained shortcut),
#: active-set iterations, penalty-set iterations, solves that reached an iteration cap, the worst relative KKT residual.
QP_ROWS = ("active_samples", "qp_solves", "inner_iterations", "outer_iterations", "not_converged", "kkt_worst")
QP_STATS = len(QP_ROWS)
