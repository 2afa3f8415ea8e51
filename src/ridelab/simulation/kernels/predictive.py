"""The predictive law's step inside the compiled loop (numba): each realisation's QP at its fed back state, warm from
its previous sample, and the solver's statistics.

`ridelab.simulation.kernels.loop` takes this step as a first-class function (a function pointer of the
signature `signature`), not as a callee compiled into it: the solver (`ridelab.mpc.solver`) is compiled on its own,
once, and only by a run with a predictive law (`kernel_step`); every other run passes `no_moves`, which is never
called. (A callee would be compiled and optimised again inside the loop: about 13 of the loop's 38 s cold.)
"""

from __future__ import annotations

from typing import Any

from numba import njit, typeof, types

from ridelab.compiled import stand_in
from ridelab.models.statespace import Array
from ridelab.mpc.solver import kkt_compiled, solve_compiled, solver_work
from ridelab.simulation.kernels.records import MpcArrays

__all__: list[str] = []  # internal: no public names (see the API reference)


@njit(cache=True)
def predictive_moves(
    qp: MpcArrays, X: Array, Zq: Array, Wq: Array, xq: Array, gq: Array, work: Any, u_cmd: Array,
    u_prev: Array, up: Array, warm: bool, stats: Array, o: int, w_count: float, rec: bool, solve: Any,
) -> None:  # pragma: no cover - compiled
    """The predictive law's first moves `u_cmd` (n_f, R) at the fed back states `X` (nx, R), the forces `u_prev`
    (n_f, R) applied over the previous step: each realisation's QP (`solve`: `ridelab.mpc.solver.solve_compiled` by
    pointer, warm from its previous sample; `up` (n_f,) a buffer), its statistics into `stats` (QP_ROWS).
    """
    n_f = u_cmd.shape[0]
    for b in range(u_cmd.shape[1]):
        for i in range(xq.shape[0]):
            xq[i] = X[i, b]
        for i in range(n_f):
            up[i] = u_prev[i, b]
        z = Zq[b]
        inner, outer, ok, act = solve(qp.Hw, qp.Mw, qp.Gw, qp.H, qp.F, qp.lo, qp.hi, qp.rate_step, qp.d_plus, qp.d_minus, qp.d_hi,
                                      qp.A_s, qp.B_s, qp.c_lo, qp.c_hi, qp.shift_index, qp.shift_weight, xq, up, z,
                                      Wq[b], n_f, qp.rows_per_step, warm, work)  # fmt: skip
        for i in range(n_f):
            u_cmd[i, b] = z[i]
        if rec and outer > 0:  # (the QP ran: not the unconstrained shortcut)
            res = kkt_compiled(qp.Hw, qp.Fw, work[8], work[9], qp.d_plus, qp.d_minus, qp.d_hi, xq, z, Wq[b], work[12], gq)
            stats[0, b + o] += w_count if act else 0.0
            stats[1, b + o] += w_count
            stats[2, b + o] += w_count * inner
            stats[3, b + o] += w_count * outer
            stats[4, b + o] += w_count if not ok else 0.0
            stats[5, b + o] = max(stats[5, b + o], res)



@njit(cache=True)
def no_moves(
    qp: MpcArrays, X: Array, Zq: Array, Wq: Array, xq: Array, gq: Array, work: Any, u_cmd: Array,
    u_prev: Array, up: Array, warm: bool, stats: Array, o: int, w_count: float, rec: bool, solve: Any,
) -> None:  # pragma: no cover - compiled
    """The step of a loop without a predictive law (never called: the loop calls its step only when `qp.on`)."""


def _work_type() -> Any:
    """The numba type of the solver's work tuple (`ridelab.mpc.solver.solver_work`, as numpy makes it)."""
    return typeof(solver_work.py_func(1, 1, 1))


def signature(qp: MpcArrays, stats: Array) -> Any:
    """The numba signature of the step for the loop's arrays: the QP `qp`, the statistics record `stats` and the
    loop's own buffers (C-contiguous float64 and int8 matrices and vectors, the solver's work tuple)."""
    f2, f1, i2 = types.float64[:, ::1], types.float64[::1], types.int8[:, ::1]
    work = _work_type()
    return types.void(typeof(qp), f2, f2, i2, f1, f1, work, f2, f2, f1, types.boolean, typeof(stats), types.int64,
                      types.float64, types.boolean, types.FunctionType(solver_signature(qp)))


def solver_signature(qp: MpcArrays) -> Any:
    """The numba signature of the solver (`ridelab.mpc.solver.solve_compiled`) as the step calls it: the QP's arrays,
    the state, the moves and the working sets (C-contiguous rows of the loop's buffers), the solver's work tuple."""
    f1, i1 = types.float64[::1], types.int8[::1]
    mats = [typeof(a) for a in (qp.Hw, qp.Mw, qp.Gw, qp.H, qp.F, qp.lo, qp.hi, qp.rate_step, qp.d_plus, qp.d_minus,
                                qp.d_hi, qp.A_s, qp.B_s, qp.c_lo, qp.c_hi, qp.shift_index, qp.shift_weight)]
    work = _work_type()
    out = types.Tuple((types.int64, types.int64, types.boolean, types.boolean))
    return out(*mats, f1, f1, f1, i1, types.int64, typeof(qp.rows_per_step), types.boolean, work)


@njit(cache=True)
def no_solve(
    Hw: Array, Mw: Array, Gw: Array, H: Array, F: Array, lo: Array, hi: Array, rate_step: float, dp: Array, dm: Array,
    d_hi: Array, A_s: Array, B_s: Array, c_lo: Array, c_hi: Array, shift_index: Array, shift_weight: Array, x: Array,
    u_prev: Array, w: Array, W: Array, n_u: int, rows_per_step: int, warm: bool, work: Any,
) -> tuple[int, int, bool, bool]:  # pragma: no cover - compiled
    """The solver of a loop without a predictive law (never called)."""
    return 0, 0, True, False


def kernel_solver(qp: MpcArrays) -> tuple[Any, Any]:
    """The solver to pass to the loop (which hands it to the step) and its signature: `solve_compiled` for a
    predictive law (`qp.on`), else its stand-in (`ridelab.compiled.stand_in`: `solve_compiled` if ready, else
    `no_solve`)."""
    sig = solver_signature(qp)
    return (solve_compiled if qp.on else stand_in(solve_compiled, no_solve, sig)), sig


def kernel_step(qp: MpcArrays, stats: Array) -> tuple[Any, Any]:
    """The step to pass to the loop and its signature: `predictive_moves` for a predictive law (`qp.on`), else
    its stand-in (`ridelab.compiled.stand_in`: `predictive_moves` if ready, else `no_moves`; neither compiled here:
    `ridelab.compiled.run_compiled` compiles or loads it with the loop)."""
    sig = signature(qp, stats)
    return (predictive_moves if qp.on else stand_in(predictive_moves, no_moves, sig)), sig
