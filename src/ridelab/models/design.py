"""Road-augmented design model (docs/explanation/method.md).

The vehicle is augmented with one first-order road process per road input
(each independent of the others: the delay from the front to the rear axle
and the relation between the tracks are known only to the truth); for the
half car:

```text
xa = [x, qf, qr],   d/dt [qf, qr] = -a [qf, qr] + b [w_front, w_rear]
```

with `a = 2 pi nq u`, `b = 2 pi n0 sqrt(Gq(n0) u)` and `w` of two-sided
intensity 1/2 (ISO-matching, see `ridelab.roads`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array, StateSpace
from ridelab.roads.spec import RoadSpec

__all__ = ["DesignModel", "road_augmented", "preview_augmented", "pade_delay", "sensor_rows"]


@dataclass(frozen=True)
class DesignModel:
    """Augmented plant used by the LQR and Kalman designs.

    Parameters
    ----------
    sys : StateSpace
        States `vehicle states + road_states`; inputs `forces + road_noises`
        (half car: `force_front, force_rear, w_front, w_rear`); outputs those of
        the vehicle model (road feed-through folded into `C`).
    noise_intensity : array, shape (n_roads, n_roads)
        Two-sided intensity `W` of the road noises, `E[w(t)w(s)'] = W delta(t-s)`.
    road_states : tuple of str
        The names of the road heights under the tyres, one per road input, in road-input order (half car `qf, qr`);
        the design states among them are heights (a preview model has only the foremost axle's: the others are
        outputs of its delay model).
    road_noises : tuple of str
        Their white-noise inputs (half car `w_front, w_rear`).
    preview_states : tuple of str
        States of the road model with no counterpart in the truth (the Pade delay's of `preview_augmented` and
        its error model's); empty for `road_augmented`.
    preview_order : int
        The Pade order of each delay (0: no preview).
    lookahead_s : float
        A look-ahead preview's lead [s]: its output `road_ahead` is the road this long before it reaches the front
        wheels (0: none).
    """

    sys: StateSpace
    noise_intensity: Array
    road_states: tuple[str, ...]
    road_noises: tuple[str, ...]
    preview_states: tuple[str, ...] = ()
    preview_order: int = 0
    lookahead_s: float = 0.0

    @property
    def road_model_states(self) -> tuple[str, ...]:
        """Every state of the road model (heights and preview), in state order."""
        return tuple(s for s in self.sys.states if s in self.road_states or s in self.preview_states)

    @property
    def forces(self) -> StateSpace:
        """The model with only the force inputs."""
        from ridelab.models.statespace import select

        return select(self.sys, inputs=self.sys.forces)

    @property
    def process_noise(self) -> Array:
        """Continuous process-noise intensity `Qc = G W G'`, shape (n, n)."""
        G = self.sys.B[:, self.sys.input_index(self.road_noises)]
        return G @ self.noise_intensity @ G.T


def road_augmented(
    vehicle: StateSpace, road: RoadSpec, speed: float, road_states: tuple[str, ...], road_noises: tuple[str, ...]
) -> DesignModel:
    """Augment a vehicle model (inputs forces + road heights) with one road process per road input.

    Parameters
    ----------
    vehicle : StateSpace
        With its `forces` and `roads` inputs named.
    road : RoadSpec
        The random road (its OU model drives each road state).
    speed : float
        Vehicle speed [m/s].
    road_states : tuple of str
        Names of the road heights, one per road input (`Vehicle.road_states`).
    road_noises : tuple of str
        Names of their noises, one per road input (`Vehicle.road_noises`).

    Returns
    -------
    DesignModel
        The augmented model: states the vehicle's then the roads', inputs the forces, noise the road noises.
    """
    n = len(vehicle.states)
    iu = vehicle.input_index(vehicle.forces)
    ir = vehicle.input_index(vehicle.roads)
    nr, nu = len(ir), len(iu)
    if len(road_states) != nr or len(road_noises) != nr:
        raise ValueError(f"one road state and noise per road input {vehicle.roads}: {road_states}, {road_noises}")
    a, b = road.rate(speed), road.noise_gain(speed)
    A = np.zeros((n + nr, n + nr))
    A[:n, :n] = vehicle.A
    A[:n, n:] = vehicle.B[:, ir]
    A[n:, n:] = -a * np.eye(nr)
    B = np.zeros((n + nr, nu + nr))
    B[:n, :nu] = vehicle.B[:, iu]
    B[n:, nu:] = b * np.eye(nr)
    C = np.hstack([vehicle.C, vehicle.D[:, ir]])
    D = np.hstack([vehicle.D[:, iu], np.zeros((len(vehicle.outputs), nr))])
    sys = StateSpace(
        A=A,
        B=B,
        C=C,
        D=D,
        states=vehicle.states + tuple(road_states),
        inputs=vehicle.forces + tuple(road_noises),
        outputs=vehicle.outputs,
        forces=vehicle.forces,
    )
    return DesignModel(sys=sys, noise_intensity=road.noise_intensity() * np.eye(nr), road_states=tuple(road_states),
                       road_noises=tuple(road_noises))  # fmt: skip


def state_map(
    design_states: tuple[str, ...],
    truth_states: tuple[str, ...],
    road_states: tuple[str, ...],
    unmapped: tuple[str, ...] = (),
    n_roads: int | None = None,
) -> tuple[Array, Array]:
    """The design state as seen in the truth: `xa = M s + N r`, by name (`r` the road inputs).

    Each design state is a truth state of the same name or one of the road
    heights `road_states` (sampled under the tyres, in road-input order); the
    `unmapped` ones (a preview model's delay states) have no counterpart: zero rows.
    A law on the vehicle's states alone (no road state, e.g. a damping law) has `N = 0` over the `n_roads` inputs.

    Returns
    -------
    M : array, shape (n_design, n_truth); N : array, shape (n_design, n_roads)

    Raises
    ------
    ValueError
        If a design state is neither.
    """
    M = np.zeros((len(design_states), len(truth_states)))
    N = np.zeros((len(design_states), len(road_states) or (n_roads or 0)))
    for i, name in enumerate(design_states):
        if name in truth_states:
            M[i, truth_states.index(name)] = 1.0
        elif name in road_states:
            N[i, road_states.index(name)] = 1.0
        elif name in unmapped:
            continue
        else:
            raise ValueError(f"design state {name!r} is neither a truth state {truth_states} nor a road height {road_states}")
    return M, N


def sensor_rows(vehicle: StateSpace, sensors: Sequence[str]) -> tuple[Array, Array, Array]:
    """The truth's rows of the sensors: `y = Cs x + Dsr r + Dsu u`.

    A look-ahead sensor (`ridelab.models.design.LOOKAHEAD_SENSOR`) reads the road ahead, no vehicle state: zero
    rows (its road sample enters as the loop's `Bq_ahead`).

    Parameters
    ----------
    vehicle : StateSpace
        The truth vehicle (inputs forces + road heights).
    sensors : sequence of str
        The sensor names, in measurement order.

    Returns
    -------
    Cs : array, shape (m, n)
        State rows.
    Dsr : array, shape (m, n_roads)
        Road feedthrough.
    Dsu : array, shape (m, n_forces)
        Force feedthrough.
    """
    iu, ir = vehicle.input_index(vehicle.forces), vehicle.input_index(vehicle.roads)
    m = len(sensors)
    Cs, Dsr, Dsu = np.zeros((m, vehicle.C.shape[1])), np.zeros((m, len(ir))), np.zeros((m, len(iu)))
    real = [j for j, s in enumerate(sensors) if s != LOOKAHEAD_SENSOR]
    isens = vehicle.output_index([sensors[j] for j in real])
    Cs[real], Dsr[real], Dsu[real] = vehicle.C[isens], vehicle.D[np.ix_(isens, ir)], vehicle.D[np.ix_(isens, iu)]
    return Cs, Dsr, Dsu


def pade_delay(delay: float, order: int) -> tuple[Array, Array, Array, Array]:
    """A state-space realisation `(A, B, C, D)` of the `(order, order)` Pade approximant of `e^{-s delay}`.

    `e^{-x} ~ den(-x) / den(x)`, `den(x) = sum_k c_k x^k`, `c_k = (2N - k)! N! / ((2N)! k! (N - k)!)` (G. A.
    Baker, P. Graves-Morris, *Pade Approximants*, 2nd ed., 1996): an all-pass `(-1)^N prod_i (x + r_i)/(x - r_i)`
    over the roots `r_i` of `den` (found on `x = N y`, where they are of order one), realised as a cascade of
    first- and second-order all-pass sections (each well conditioned: a companion form of the whole is not beyond
    order 5), in seconds (`x = s delay`). Accurate (to 1e-2) up to `omega delay = 1.7 N - 3` (N >= 2; tested).

    Parameters
    ----------
    delay : float
        The delay [s], > 0.
    order : int
        `N` >= 1.

    Returns
    -------
    A : array, shape (N, N)
        State matrix [1/s].
    B : array, shape (N, 1)
        Input column.
    C : array, shape (1, N)
        Output row.
    D : array, shape (1, 1)
        Feedthrough (`(-1)^N`).
    """
    import math

    N = int(order)
    ck = [math.factorial(2 * N - k) * math.factorial(N) / (math.factorial(2 * N) * math.factorial(k) * math.factorial(N - k))
          for k in range(N + 1)]  # fmt: skip
    roots = np.roots([ck[k] * float(N) ** k for k in range(N, -1, -1)]) * N
    sections: list[tuple[Array, Array, Array, float]] = []
    for r in sorted(roots, key=lambda z: (abs(z.imag), z.real)):
        if r.imag < -1e-9 * abs(r):
            continue  # (its conjugate makes the pair)
        a = float(r.real)
        if abs(r.imag) <= 1e-9 * abs(r):  # (x + r)/(x - r) = 1 + 2 r / (x - r)
            sections.append((np.array([[a]]), np.array([[1.0]]), np.array([[2.0 * a]]), 1.0))
        else:  # (x^2 + 2 a x + |r|^2)/(x^2 - 2 a x + |r|^2) = 1 + 4 a x / ((x - a)^2 + b^2), rotation form
            b = float(r.imag)
            beta = 2.0 * np.sqrt(-a)
            A2 = np.array([[a, b], [-b, a]])
            sections.append((A2, np.array([[beta], [0.0]]), np.array([[4.0 * a / beta, -4.0 * a * a / (b * beta)]]), 1.0))
    # cascade: u -> section 1 -> section 2 -> ... (y_i = C_i z_i + u_i, u_{i+1} = y_i)
    n = sum(S[0].shape[0] for S in sections)
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C_prev = np.zeros((1, n))  # the running output's dependence on the states so far
    D_prev = 1.0
    o = 0
    for As, Bs, Cs, Ds in sections:
        k = As.shape[0]
        A[o : o + k, o : o + k] = As
        A[o : o + k, :o] = Bs @ C_prev[:, :o]
        B[o : o + k] = Bs * D_prev
        C_new = Ds * C_prev
        C_new[:, o : o + k] += Cs
        C_prev, D_prev = C_new, Ds * D_prev
        o += k
    sign = (-1.0) ** N
    return A / delay, B / delay, sign * C_prev, np.array([[sign * D_prev]])


#: The output of a look-ahead preview model: the road height `preview_distance` ahead of the front wheels [m].
LOOKAHEAD_SENSOR = "road_ahead"
#: Highest frequency the default preview delay model follows [Hz] (above the wheel-hop modes).
PREVIEW_BANDWIDTH_HZ = 12.0


def preview_order_for(delay: float, bandwidth_hz: float = PREVIEW_BANDWIDTH_HZ) -> int:
    """The Pade order that follows `e^{-s delay}` to 1e-2 up to `bandwidth_hz`: `ceil((2 pi f delay + 3)/1.7)`
    (`pade_delay`).
    """
    return max(2, int(np.ceil((2.0 * np.pi * bandwidth_hz * delay + 3.0) / 1.7)))


def preview_augmented(
    vehicle: StateSpace,
    road: RoadSpec,
    speed: float,
    road_states: tuple[str, ...],
    road_noises: tuple[str, ...],
    offsets: tuple[float, ...],
    sides: tuple[float, ...],
    order: int,
    lead: float = 0.0,
    orders: tuple[int, ...] | None = None,
) -> DesignModel:
    """The road-augmented model of a preview design: the roads behind the front driven through Pade delays.

    A road process sits at each corner of the foremost axle, and each corner behind it is driven by its track's
    front road through a Pade delay of `offset / speed`; or, with a look-ahead `lead` [m] > 0, a road process at
    the point `lead` ahead of each front corner (states `<front road state>_ahead`, output `road_ahead`, the
    height a look-ahead sensor measures; a vehicle with one wheel track) and every corner driven by it through a
    Pade delay of `(offset + lead) / speed`.

    `order = 0` (or a vehicle with one axle and no look-ahead): no preview — `road_augmented`.

    Parameters
    ----------
    vehicle : StateSpace
        With its `forces` and `roads` named.
    road : RoadSpec
        The random road.
    speed : float
        Vehicle speed [m/s].
    road_states : tuple of str
        Names of the road heights, one per road input (`Vehicle.road_states`).
    road_noises : tuple of str
        Names of their noises, one per road input (`Vehicle.road_noises`).
    offsets : tuple of float
        Each corner's distance behind the foremost axle [m].
    sides : tuple of float
        Each corner's lateral position [m] (a rear corner follows the front corner on its side: the same sign).
    order : int
        Pade order of each delay (0: none).
    lead : float
        The look-ahead point's distance ahead of the foremost axle [m] (0: none).
    orders : tuple of int or None
        With `lead`: the Pade order of each corner's delay (None: `order` for all).

    Returns
    -------
    DesignModel
        The augmented model (delay states named `<road state>_pade<k>`).
    """
    if order <= 0 or (lead <= 0 and all(o == 0 for o in offsets)):
        return road_augmented(vehicle, road, speed, road_states, road_noises)
    n = len(vehicle.states)
    iu, ir = vehicle.input_index(vehicle.forces), vehicle.input_index(vehicle.roads)
    nu = len(iu)
    front = [i for i, o in enumerate(offsets) if o == 0]
    if lead > 0 and len(front) != 1:
        raise ValueError(f"a look-ahead preview needs a vehicle with one wheel track: {len(front)} front corners")
    rear = [i for i, o in enumerate(offsets) if o > 0] if lead <= 0 else list(range(len(offsets)))
    delays = [(offsets[i] + lead) / speed for i in rear]
    Ns = [int(order)] * len(rear) if orders is None else [int(k) for k in orders]
    a, b = road.rate(speed), road.noise_gain(speed)
    nf = len(front)
    nres = len(rear)
    n_pade = sum(Ns)
    ns = n + nf + n_pade + 2 * nres
    A = np.zeros((ns, ns))
    B = np.zeros((ns, nu + nf + nres))
    A[:n, :n] = vehicle.A
    B[:n, :nu] = vehicle.B[:, iu]
    H = np.zeros((len(ir), ns))  # the road height under each corner on the design state
    for j, i in enumerate(front):
        A[n + j, n + j] = -a
        B[n + j, nu + j] = b
        if lead <= 0:
            H[i, n + j] = 1.0
    names: list[str] = []
    o = n + nf
    for k, i in enumerate(rear):
        same = [j for j, f in enumerate(front) if np.sign(sides[f]) == np.sign(sides[i])] or [0]
        j = same[0]
        N = Ns[k]
        Ap, Bp, Cp, Dp = pade_delay(delays[k], N)
        A[o : o + N, o : o + N] = Ap
        A[o : o + N, n + j] = Bp[:, 0]
        H[i, o : o + N] = Cp[0]
        H[i, n + j] += float(Dp[0, 0])
        names += [f"{road_states[i]}_pade{m + 1}" for m in range(N)]
        o += N
    for k, i in enumerate(rear):
        # the delay model's error above its bandwidth w_b = (1.7 N - 3) / delay: an independent ISO road through
        # sqrt(2) s/(s + w_b) (PSD ~ 2 G above w_b, where the Pade phase is lost; ~0 below)
        wb = max(1.7 * Ns[k] - 3.0, 0.5) / delays[k]
        o = n + nf + n_pade + 2 * k
        A[o, o] = -a
        B[o, nu + nf + k] = b
        A[o + 1, o] = 1.0
        A[o + 1, o + 1] = -wb
        H[i, o] += np.sqrt(2.0)
        H[i, o + 1] += -np.sqrt(2.0) * wb
        names += [f"{road_states[i]}_err", f"{road_states[i]}_err_hp"]
    A[:n] += vehicle.B[:, ir] @ H
    C = np.hstack([vehicle.C, np.zeros((len(vehicle.outputs), ns - n))]) + vehicle.D[:, ir] @ H
    if lead > 0:  # the error models' own noises beside the look-ahead point's (the front corners' names)
        noises = tuple(road_noises[i] for i in front) + tuple(f"{road_noises[i]}_err" for i in rear)
        heads = tuple(f"{road_states[i]}_ahead" for i in front)
    else:
        noises = tuple(road_noises[i] for i in front) + tuple(road_noises[i] for i in rear)
        heads = tuple(road_states[i] for i in front)
    outputs = vehicle.outputs
    if lead > 0:  # the height the look-ahead sensor measures
        C = np.vstack([C, np.eye(ns)[n : n + 1]])
        outputs = (*outputs, LOOKAHEAD_SENSOR)
    D = np.hstack([vehicle.D[:, iu], np.zeros((len(vehicle.outputs), len(noises)))])
    if lead > 0:
        D = np.vstack([D, np.zeros((1, D.shape[1]))])
    states = vehicle.states + heads + tuple(names)
    sys = StateSpace(A=A, B=B, C=C, D=D, states=states, inputs=vehicle.forces + noises, outputs=outputs,
                     forces=vehicle.forces)  # fmt: skip
    return DesignModel(sys=sys, noise_intensity=road.noise_intensity() * np.eye(len(noises)),
                       road_states=tuple(road_states), road_noises=noises,
                       preview_states=(heads if lead > 0 else ()) + tuple(names), preview_order=max(Ns),
                       lookahead_s=max(lead, 0.0) / speed)  # fmt: skip
