"""Frequency responses of the closed loops and the response PSD on the road (docs/explanation/method.md#truth-plant):
the same discrete loop as the exact statistics (`ridelab.control.analysis.loop_system`), evaluated on the unit
circle; integrating the PSD gives the exact variances again (`integrate_psd`, checked in the tests).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ridelab.control.analysis import DiscreteLoop, RoadSystem, ahead_columns, road_system
from ridelab.models.statespace import Array, modal_form, resolvent_apply
from ridelab.roads.spec import RoadSpec, TrackSource

__all__ = [
    "frequency_response",
    "response_psd",
    "integrate_psd",
]


def frequency_response(loop: DiscreteLoop, f_hz: Array, delay: float) -> Array:
    """Road-to-output frequency response: complex gain per metre of road height.

    For a road `q(t) = e^{j w t}` under the front tyre (the rear `tau`
    later) the sampled loop answers with `H(w) e^{j w t_k}`,
    `H = Hf + Hr e^{-j w tau}`, `Hi = C (zI - A)^-1 (Bq_i + Be Psi(w) b_i) + Dq_i`,
    `z = e^{j w dt}`; `Psi(w) = (j w I - A_v)^-1 (z I - e^{A_v dt})` is the
    exact increment of the vehicle state over one step per unit road phasor
    (zero for the held road, whose `Bq` carries the ZOH columns).

    Parameters
    ----------
    loop : DiscreteLoop
        The closed loop.
    f_hz : array, shape (n_f,)
        Frequencies [Hz], below Nyquist.
    delay : float
        Rear-wheel delay `tau` [s].

    Returns
    -------
    array, shape (n_f, p)
        Complex gain per output [output unit per m].
    """
    w = 2 * np.pi * np.asarray(f_hz, dtype=float)
    z = np.exp(1j * w * loop.dt)
    modal = modal_form(loop.A)
    nv = loop.A_v.shape[0]
    Phi_v = sla.expm(loop.A_v * loop.dt)
    H = np.empty((w.size, len(loop.outputs)), dtype=complex)
    base = resolvent_apply(loop.C, modal, z, loop.Bq) + loop.Dq[None]
    if loop.Be.any():
        eye = np.eye(nv)
        psi = np.linalg.solve(
            1j * w[:, None, None] * eye[None] - loop.A_v[None], (z[:, None, None] * eye[None] - Phi_v[None]) @ loop.B_road
        )
        lam, V, Vi = modal
        R = 1.0 / (z[:, None] - lam[None, :])
        X = np.einsum("nv,fvj->fnj", Vi @ loop.Be, psi)
        base = base + np.einsum("pn,fn,fnj->fpj", loop.C @ V, R, X)
    H[:] = base[:, :, 0] + base[:, :, 1] * np.exp(-1j * w * delay)[:, None]
    if loop.Bq_ahead is not None and loop.Dq_ahead is not None:  # the look-ahead sample: the road ahead_steps earlier
        ahead = resolvent_apply(loop.C, modal, z, loop.Bq_ahead)[:, :, 0] + loop.Dq_ahead[None, :, 0]
        H += ahead * np.exp(1j * w * loop.ahead_steps * loop.dt)[:, None]
    return H


def response_psd(loop: DiscreteLoop, f_hz: Array, road: RoadSpec, speed: float, delay: float) -> Array:
    """One-sided PSD of every output.

    `G(f) = 2 dt S(w)`, `w = 2 pi f dt`, with `S` the two-sided spectrum
    of the sampled outputs. The road part comes from the joint system of the
    module doc, driven by white noise `n` of covariance `Sn`: its outputs
    `y1[k] = Cf s_f[k-d]` and `y2[k] = Cr s_r[k]` have transfers `H1`,
    `H2` from `n`, and `z[k] = y1[k+d] + y2[k]`, so
    `S = (e^{jwd} H1 + H2) Sn (e^{jwd} H1 + H2)^H`; the noise part is
    `Hv Rv Hv^H`.

    Parameters
    ----------
    loop : DiscreteLoop
        The closed loop.
    f_hz : array, shape (n_f,)
        Frequencies [Hz], below Nyquist.
    road : RoadSpec
        The random road.
    speed : float
        Vehicle speed [m/s].
    delay : float
        Rear-wheel delay [s].

    Returns
    -------
    array, shape (n_f, p)
        PSD per output [unit^2/Hz].
    """
    w = 2 * np.pi * np.asarray(f_hz, dtype=float) * loop.dt
    z = np.exp(1j * w)
    modal = modal_form(loop.A)
    C = loop.C
    S = np.zeros((w.size, len(loop.outputs)))
    for fold in loop.road_sources(road, speed):
        S = S + _road_psd(loop, road_system(loop, fold, delay), modal, z, w, fold)
    if loop.Bv.shape[1]:
        Hv = resolvent_apply(C, modal, z, loop.Bv) + loop.Dv[None]
        S = S + np.real(np.sum((Hv @ loop.Rv) * np.conj(Hv), axis=2))
    return np.asarray(2 * loop.dt * S)


def _road_psd(
    loop: DiscreteLoop, rs: RoadSystem, modal: tuple[Array, Array, Array], z: Array, w: Array,
    fold: tuple[TrackSource, Array, Array, Array],
) -> Array:  # fmt: skip
    """Two-sided spectrum of the outputs from one road process (`response_psd`), shape (n_f, p).

    The road state's transfer `(zI - Phi)^-1` is split into the modes `mu_i` of `Phi` (`m` of them), each
    a scalar `g_i = 1/(z - mu_i)` times fixed matrices, so every frequency costs products with the loop's modal
    resolvent only.
    """
    n, nv, m = rs.n, rs.nv, rs.m
    T, Wn = rs.T, rs.W @ rs.Ls  # the noise n = Ls e with e white of unit covariance: S = sum |H Ls|^2
    iF, iR, iY = slice(0, n), slice(n, 2 * n), slice(2 * n, 2 * n + nv)
    ia, ir_ = slice(2 * n + nv, 2 * n + nv + m), slice(2 * n + nv + m, 2 * n + nv + 2 * m)
    mu, U = np.linalg.eig(rs.phi)
    Ui = np.linalg.inv(U)
    a_rows = Ui @ Wn[ia]  # the road noise seen by each mode of the road state (m, nn)
    e1 = Wn[ir_]  # s_r[k+1] = P1 s_a[k] + e1 n[k]
    P1 = T[ir_, ia]
    C = loop.C
    Cf_road, Cr_road = rs.Cf[:, n:], rs.Cr[:, n:]
    nn = Wn.shape[1]
    X_z = T[iR, ir_] @ e1 + T[iR, iY] @ Wn[iY]
    blocks = [Wn[iF], X_z, Wn[iR]]
    vas = []
    for i in range(m):
        va = np.outer(U[:, i], a_rows[i])  # (m, nn): s_a = sum_i va_i g_i n
        vas.append(va)
        blocks += [T[iF, ia] @ va, T[iR, ir_] @ P1 @ va + T[iR, iY] @ (T[iY, ia] @ va), T[iR, ia] @ va]
    parts = resolvent_apply(C, modal, z, np.hstack(blocks).astype(complex))  # (every block in one product)
    P = [parts[:, :, k * nn : (k + 1) * nn] for k in range(len(blocks))]
    zi = (1.0 / z)[:, None, None]
    Y1 = P[0]
    Y2 = P[1] * zi + P[2] + (Cr_road @ e1)[None] * zi
    for i, va in enumerate(vas):
        g = (1.0 / (z - mu[i]))[:, None, None]
        Pf, Pgz, Pg = P[3 + 3 * i], P[4 + 3 * i], P[5 + 3 * i]
        Y1 = Y1 + (Pf + (Cf_road @ va)[None]) * g
        Y2 = Y2 + (Pgz + (Cr_road @ P1 @ va)[None]) * (g * zi) + Pg * g
    H = np.exp(1j * w * rs.d)[:, None, None] * Y1 + Y2
    if loop.Bq_ahead is not None:  # the look-ahead replica, driven by s_a, ahead_steps before the front
        bql, CL = ahead_columns(loop, fold)
        YL = np.zeros_like(Y1)
        for i, va in enumerate(vas):
            g = (1.0 / (z - mu[i]))[:, None, None]
            YL = YL + (resolvent_apply(C, modal, z, (bql @ va).astype(complex)) + (CL[:, n:] @ va)[None]) * g
        H = H + np.exp(1j * w * (rs.d + loop.ahead_steps))[:, None, None] * YL
    return np.asarray(np.sum(H.real**2 + H.imag**2, axis=2))


def _panels(loop: DiscreteLoop, delay: float) -> tuple[Array, Array]:
    """Gauss-Legendre nodes and weights on [0, Nyquist] [Hz].

    Panels: geometric from 1e-7 Hz to 1 Hz (the road's corner and the body
    modes), uniform of width `min(0.25, 1/(8 tau))` Hz up to 60 Hz (the
    delay's ripple, period `1/tau`), geometric to Nyquist.
    """
    f_nyq = 0.5 / loop.dt
    h = min(0.25, 1.0 / (8.0 * max(delay, 1e-9)))
    f_mid = min(60.0, f_nyq)
    edges = np.concatenate(
        [
            [0.0],
            np.geomspace(1e-7, min(1.0, f_mid), 80),
            np.arange(1.0 + h, f_mid, h) if f_mid > 1.0 else [],
            np.geomspace(f_mid, f_nyq, 200)[1:] if f_nyq > f_mid else [],
        ]
    )
    edges = np.unique(edges)
    x, wq = np.polynomial.legendre.leggauss(8)
    a, b = edges[:-1, None], edges[1:, None]
    nodes = 0.5 * (b - a) * x[None, :] + 0.5 * (a + b)
    weights = 0.5 * (b - a) * wq[None, :]
    return nodes.ravel(), weights.ravel()


def integrate_psd(
    loop: DiscreteLoop,
    road: RoadSpec,
    speed: float,
    delay: float,
    weights: dict[str, str] | None = None,
) -> dict[str, float]:
    """Mean square of every output by integrating its (optionally weighted) PSD.

    `ms = int_0^{f_N} |W(f)|^2 G(f) df` by composite Gauss-Legendre
    quadrature (see `_panels`); without weights this reproduces
    `output_covariance` (checked to 1e-6 by the tests).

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
    weights : dict of str to str, optional
        Output name to ISO 2631 weighting name (`"Wk"`, `"We"`).

    Returns
    -------
    dict of str to float
        Mean square per output [unit^2].
    """
    from ridelab.simulation.comfort import weighting

    f, w = _panels(loop, delay)
    G = response_psd(loop, f, road, speed, delay)
    out: dict[str, float] = {}
    for j, name in enumerate(loop.outputs):
        g = G[:, j]
        if weights and name in weights:
            g = g * np.abs(weighting(weights[name], f)) ** 2
        out[name] = float(np.sum(w * g))
    return out
