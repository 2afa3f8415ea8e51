"""Stability margins at the plant input (loop broken at the actuators).

For any `ridelab.control.controllers.ControllerDesign` the loop transfer at
the plant input, in negative feedback, is `L(z) = -C(z) P(z)` with `P`
the sampled truth vehicle from force to what the controller measures and
`C` the controller from measurement to force. Reported:

* loop-at-a-time gain and phase margins (the other loop closed) and disk
  margins;
* the multiloop disk margin `alpha = 1 / max_w mu(S - I/2)`,
  `S = (I + L)^-1` (balanced disk, skew 0; Seiler, Packard, Gahinet, "An
  introduction to disk margins", IEEE Control Systems Magazine 40(5), 2020),
  with `mu` for the two independent complex perturbations of the two
  actuators. For two scalar blocks the D-scaled upper bound is exact (Doyle
  1982) and has a closed form: with `M = S - I/2`,
  `inf_D ||D M D^-1||_F^2 = |m11|^2 + |m22|^2 + 2 |m12| |m21|`
  and, `det M` being invariant under `D`,
  `mu^2 = (F + sqrt(F^2 - 4 |det M|^2)) / 2` with that `F`.

A disk margin `alpha` guarantees gains in `[(1 - alpha/2)/(1 + alpha/2),
(1 + alpha/2)/(1 - alpha/2)]` and phases within `+-2 atan(alpha/2)` at
both actuators at once. The frequency grid is refined around the worst
frequency (golden-section search on `log f`), so sharp peaks are not missed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ridelab.control.controllers import ControllerDesign
from ridelab.models.design import sensor_rows, state_map
from ridelab.models.statespace import Array, StateSpace, modal_form, resolvent_apply, zoh

__all__ = [
    "margins", "disk_margin", "disk", "siso_margins", "loop_at_input", "loop_function",
    "controller_realisation",
]

#: Frequencies of the margin grid per decade.
POINTS_PER_DECADE = 400


def _frd(A: Array, B: Array, C: Array, D: Array) -> Callable[[Array], Array]:
    """The frequency response `z -> C (zI - A)^-1 B + D`, shape (n_f, p, m), with `A` decomposed once."""
    if A.shape[0] == 0:
        return lambda z: np.broadcast_to(D, (z.size, *D.shape)).astype(complex)
    modal = modal_form(A)
    return lambda z: resolvent_apply(C, modal, z, B) + D[None]


def controller_realisation(ctrl: ControllerDesign, truth_states: tuple[str, ...]) -> tuple[Array, Array, Array, Array]:
    """The controller as a discrete LTI system from its measurement to the force.

    `"state"`: the measurement is the truth state (the road does not move
    with the force), `u = -Kx x` with `Kx` the gain on the design states that
    are truth states (by name). `"estimate"`: the measurement is `y[k]`;
    the state `[x(k|k-1), u[k-1]]` (docs/explanation/method.md#kalman-filter timing):

    ```
    x(k|k) = M x(k|k-1) - L Dy u[k-1] + L y,   M = I - L Cy
    u[k]   = -K x(k|k),   x(k+1|k) = (Ad - Bd K) x(k|k)
    ```

    Parameters
    ----------
    ctrl : ControllerDesign
        A linear law on the state or the estimate.
    truth_states : tuple of str
        The truth vehicle's state names.

    Returns
    -------
    Ac : array, shape (n_c, n_c)
        Controller state transition: `xc[k+1] = Ac xc + Bc m`.
    Bc : array, shape (n_c, n_m)
        From the measurement `m`.
    Cc : array, shape (n_forces, n_c)
        To the force: `u = Cc xc + Dc m`.
    Dc : array, shape (n_forces, n_m)
        Measurement feedthrough.
    """
    K = ctrl.K
    assert K is not None
    if ctrl.feedback == "state":
        nu = K.shape[0]
        M, _ = state_map(ctrl.states, truth_states, ctrl.road_states)
        return np.zeros((0, 0)), np.zeros((0, len(truth_states))), np.zeros((nu, 0)), -K @ M
    kf = ctrl.kalman
    assert kf is not None
    L, Cy, Ad, Bd, Dy = kf.L, kf.Cy, kf.model.Ad, kf.model.Bd, kf.Dy
    nx = Ad.shape[0]
    F = Ad - Bd @ K
    M = np.eye(nx) - L @ Cy
    Ac = np.block([[F @ M, -F @ L @ Dy], [-K @ M, K @ L @ Dy]])
    Bc = np.vstack([F @ L, -K @ L])
    Cc = np.hstack([-K @ M, K @ L @ Dy])
    Dc = -K @ L
    return Ac, Bc, Cc, Dc


def loop_at_input(vehicle: StateSpace, ctrl: ControllerDesign, dt: float, f_hz: Array) -> Array:
    """Loop transfer `L(e^{jw dt})` at the plant input for m actuators, negative feedback.

    Parameters
    ----------
    vehicle : StateSpace
        The truth vehicle (inputs forces + road heights).
    ctrl : ControllerDesign
        Not `"none"`.
    dt : float
        Sample period [s].
    f_hz : array, shape (n_f,)
        Frequencies [Hz], below Nyquist.

    Returns
    -------
    array, shape (n_f, m, m)
        The loop broken at the actuators (complex).
    """
    return loop_function(vehicle, ctrl, dt)(f_hz)


def loop_function(vehicle: StateSpace, ctrl: ControllerDesign, dt: float) -> Callable[[Array], Array]:
    """`loop_at_input` as a function of the frequencies, the plant's step and the controller built once.

    Parameters
    ----------
    vehicle : StateSpace
        The truth vehicle (inputs forces + road heights).
    ctrl : ControllerDesign
        Not `"none"`.
    dt : float
        Sample period [s].

    Returns
    -------
    callable
        `f_hz (n_f,) [Hz] -> L (n_f, m, m)`.
    """
    iu = vehicle.input_index(vehicle.forces)
    Phi, G = zoh(vehicle.A, vehicle.B, dt)
    Gu = G[:, iu]
    ns = Phi.shape[0]
    Ac, Bc, Cc, Dc = controller_realisation(ctrl, vehicle.states)
    if ctrl.feedback == "state":
        Cs, Dsu = np.eye(ns), np.zeros((ns, len(iu)))
    else:
        kf = ctrl.kalman
        assert kf is not None
        Cs, _, Dsu = sensor_rows(vehicle, kf.sensors)  # (a look-ahead sensor sees no plant state: zero rows)

    plant = _frd(Phi, Gu, Cs, np.zeros_like(Dsu))
    controller = _frd(Ac, Bc, Cc, Dc)

    def at(f_hz: Array) -> Array:
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * dt)
        # y[k] = Cs x[k] + Dsu u_p[k-1]: the force sampled with y is the one applied over the last step
        P = plant(z) + Dsu[None] / z[:, None, None]
        return np.asarray(-(controller(z) @ P))

    return at


def mu_two_blocks(M: Array) -> Array:
    """Structured singular value of 2x2 matrices for two scalar complex blocks, shape (n_f,).

    Closed form of the module doc (exact: the D-scaled upper bound is tight for two blocks).
    """
    a = np.abs(M)
    F = a[:, 0, 0] ** 2 + a[:, 1, 1] ** 2 + 2.0 * a[:, 0, 1] * a[:, 1, 0]
    det = np.abs(M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])
    return np.asarray(np.sqrt(0.5 * (F + np.sqrt(np.maximum(F * F - 4.0 * det * det, 0.0)))))


def mu_scalar_blocks(M: Array) -> Array:
    """Structured singular value (or its upper bound) for one scalar complex block per actuator, shape (n_f,).

    One actuator: `|M|`; two: the exact closed form (`mu_two_blocks`); more: the D-scaled upper bound
    `sigma_max(D M D^-1)` with `D` from Osborne's balancing of `|M|` (an upper bound of mu: the disk margin
    from it is conservative, never optimistic). Reference: J. Doyle, "Analysis of feedback systems with structured
    uncertainties", IEE Proc. D 129(6), 1982; E. E. Osborne, J. ACM 7(4), 1960.
    """
    m = M.shape[1]
    if m == 1:
        return np.asarray(np.abs(M[:, 0, 0]))
    if m == 2:
        return mu_two_blocks(M)
    a = np.abs(M) + 1e-300
    d = np.ones((M.shape[0], m))
    for _ in range(50):  # Osborne: d_i^2 = (sum_j |m_ji| d_j) / (sum_j |m_ij| / d_j) equalises row and column norms
        row = np.einsum("fij,fj->fi", a, 1.0 / d) * d
        col = np.einsum("fji,fj->fi", a, d) / d
        d = d * np.sqrt(col / row)
        d = d / d[:, :1]
    Ms = d[:, :, None] * M / d[:, None, :]
    return np.asarray(np.linalg.svd(Ms, compute_uv=False)[:, 0])


def _balanced_s(L: Array) -> Array:
    eye = np.eye(L.shape[1])
    return np.asarray(np.linalg.inv(eye[None] + L) - 0.5 * eye[None])


def _worst(fun: Any, f: Array, values: Array) -> tuple[float, float]:
    """Refine the maximum of `fun(f)` around the grid maximum: golden-section search on `log f` between the grid
    neighbours, to 1e-7 in `log f` (written out: the search is 10 lines, importing scipy.optimize for it ~0.3 s).
    """
    j = int(np.argmax(values))
    lo, hi = float(np.log(f[max(j - 1, 0)])), float(np.log(f[min(j + 1, f.size - 1)]))
    if hi <= lo:
        return float(f[j]), float(values[j])

    def g(x: float) -> float:
        return float(fun(np.array([np.exp(x)]))[0])

    r = 0.5 * (np.sqrt(5.0) - 1.0)
    a, b = lo + (1.0 - r) * (hi - lo), lo + r * (hi - lo)
    ga, gb = g(a), g(b)
    while hi - lo > 1e-7:
        if ga >= gb:  # the maximum is in [lo, b]
            hi, b, gb = b, a, ga
            a = lo + (1.0 - r) * (hi - lo)
            ga = g(a)
        else:  # in [a, hi]
            lo, a, ga = a, b, gb
            b = lo + r * (hi - lo)
            gb = g(b)
    x, v = (a, ga) if ga >= gb else (b, gb)
    if v > values[j]:
        return float(np.exp(x)), v
    return float(f[j]), float(values[j])


def margin_grid(dt: float) -> Array:
    """Frequencies of the margin computation: 1e-3 Hz to just below Nyquist [Hz]."""
    f_hi = 0.5 / dt * 0.9999
    n = round(POINTS_PER_DECADE * np.log10(f_hi / 1e-3))
    return np.geomspace(1e-3, f_hi, n)


def disk_margin(vehicle: StateSpace, ctrl: ControllerDesign, dt: float) -> float:
    """Multiloop disk margin `alpha` at the plant input (0 if the nominal loop is unstable).

    Parameters
    ----------
    vehicle : StateSpace
        The truth vehicle, e.g. `Design.truth`.
    ctrl : ControllerDesign
        A linear controller.
    dt : float
        The sample period [s].

    Returns
    -------
    float
        `alpha` of `margins`' `disk_margin`.
    """
    return float(margins(vehicle, ctrl, dt, loops=False)["disk_margin"]["alpha"])


def margins(vehicle: StateSpace, ctrl: ControllerDesign, dt: float, loops: bool = True) -> dict[str, Any]:
    """Stability margins at the plant input.

    Parameters
    ----------
    vehicle : StateSpace
        The truth vehicle (forces and road inputs named), e.g. `Design.truth`.
    ctrl : ControllerDesign
        A linear controller.
    dt : float
        The sample period [s].
    loops : bool
        Also the unstructured bound and the loop-at-a-time margins.

    Returns
    -------
    dict
        `disk_margin`: multiloop `alpha` with its `gain_range`, `gain_margin_db`,
        `phase_deg` and the worst frequency `f_hz`; with `loops` also its unstructured
        (sigma_max) bound `alpha_unstructured` and
        `loop_at_a_time`: per input `{gain_margin_db, phase_margin_deg, disk_margin}`
        and the arrays `frequency_hz`, `sigma_max_S` (for the figure).
    """
    f = margin_grid(dt)
    loop = loop_function(vehicle, ctrl, dt)
    L = loop(f)

    def mu_at(fq: Array) -> Array:
        return mu_scalar_blocks(_balanced_s(loop(fq)))

    f_worst, peak = _worst(mu_at, f, mu_scalar_blocks(_balanced_s(L)))
    out: dict[str, Any] = {"disk_margin": {**disk(1.0 / peak), "f_hz": f_worst}}
    if not loops:
        return out

    def sigma_at(fq: Array) -> Array:
        return np.asarray(np.linalg.svd(_balanced_s(loop(fq)), compute_uv=False)[:, 0])

    # the unstructured bound 1/max sigma_max(S - I/2): one complex perturbation coupling both actuators
    # (conservative; what ridelab reported before and what an unstructured check finds)
    _, sig_peak = _worst(sigma_at, f, np.linalg.svd(_balanced_s(L), compute_uv=False)[:, 0])
    out["disk_margin"]["alpha_unstructured"] = 1.0 / sig_peak
    out["loop_at_a_time"] = {}
    m = L.shape[1]
    for i, name in enumerate(vehicle.forces):
        # loop i with the others closed: L_ii - L_io (I + L_oo)^-1 L_oi
        o = [j for j in range(m) if j != i]
        closed = np.linalg.solve(np.eye(m - 1)[None] + L[:, o][:, :, o], L[:, o, i : i + 1])
        Li = L[:, i, i] - (L[:, i : i + 1, o] @ closed)[:, 0, 0]
        gm, pm = siso_margins(Li)
        a_i = float(1.0 / np.abs(1.0 / (1.0 + Li) - 0.5).max())
        out["loop_at_a_time"][name] = {"gain_margin_db": gm, "phase_margin_deg": pm, "disk_margin": disk(a_i)}
    out["frequency_hz"] = f
    out["sigma_max_S"] = np.linalg.svd(np.linalg.inv(np.eye(m)[None] + L), compute_uv=False)[:, 0]
    return out


def siso_margins(Li: Array) -> tuple[float, float]:
    """Gain margin and phase margin of a SISO loop sampled on a frequency grid.

    Gain margin: at every crossing of the negative real axis, `|20 log10(1/|L|)|`
    (the smallest); phase margin: at every unit-magnitude crossing,
    `180 - |arg L|` (the smallest). `inf` where there is no crossing.

    Parameters
    ----------
    Li : array, shape (n_f,)
        The loop transfer on an increasing frequency grid (complex).

    Returns
    -------
    gain_margin_db : float
        [dB].
    phase_margin_deg : float
        [deg].
    """
    gm = np.inf
    re, im = Li.real, Li.imag
    for i in np.nonzero(np.signbit(im[:-1]) != np.signbit(im[1:]))[0]:
        t = im[i] / (im[i] - im[i + 1])
        x = re[i] + t * (re[i + 1] - re[i])
        if x < 0:
            gm = min(gm, abs(20.0 * np.log10(1.0 / abs(x))))
    pm = np.inf
    mag = np.abs(Li)
    for i in np.nonzero(np.signbit(mag[:-1] - 1.0) != np.signbit(mag[1:] - 1.0))[0]:
        t = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
        zc = Li[i] + t * (Li[i + 1] - Li[i])
        pm = min(pm, 180.0 - abs(float(np.degrees(np.angle(zc)))))
    return float(gm), float(pm)


def disk(alpha: float) -> dict[str, Any]:
    """Gain range, gain margin and phase margin guaranteed by a disk margin `alpha`.

    `alpha >= 2` guarantees every gain above `(1 - alpha/2)/(1 + alpha/2)`: the upper end is
    infinite (`inf` here; strict JSON writers turn it into `null`).

    Parameters
    ----------
    alpha : float
        The (symmetric) disk margin [-].

    Returns
    -------
    dict
        `alpha`, `gain_range` [-], `gain_margin_db` [dB] and `phase_deg` [deg].
    """
    lo = (1 - alpha / 2) / (1 + alpha / 2) if alpha < 2 else 0.0
    hi = (1 + alpha / 2) / (1 - alpha / 2) if alpha < 2 else float("inf")
    gm = float(20 * np.log10(hi)) if np.isfinite(hi) else float("inf")
    return {
        "alpha": alpha,
        "gain_range": [lo, hi],
        "gain_margin_db": gm,
        "phase_deg": float(np.degrees(2 * np.arctan(alpha / 2))),
    }
