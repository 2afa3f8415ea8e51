"""Road-augmented design model (SPEC 4-5).

The vehicle is augmented with one first-order road process per road input
(each independent of the others: the delay from the front to the rear axle
and the relation between the tracks are known only to the truth); for the
half car::

    xa = [x, qf, qr],   d/dt [qf, qr] = -a [qf, qr] + b [w_front, w_rear]

with ``a = 2 pi nq u``, ``b = 2 pi n0 sqrt(Gq(n0) u)`` and ``w`` of two-sided
intensity 1/2 (ISO-matching, see :mod:`ridelab.road`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array, StateSpace
from ridelab.road import RoadSpec


@dataclass(frozen=True)
class DesignModel:
    """Augmented plant used by the LQR and Kalman designs.

    Parameters
    ----------
    sys : StateSpace
        States ``vehicle states + road_states``; inputs ``forces + road_noises``
        (half car: ``force_front, force_rear, w_front, w_rear``); outputs those of
        the vehicle model (road feed-through folded into ``C``).
    noise_intensity : array, shape (n_roads, n_roads)
        Two-sided intensity ``W`` of the road noises, ``E[w(t)w(s)'] = W delta(t-s)``.
    road_states : tuple of str — the road heights under the tyres (half car ``qf, qr``), in road-input order
    road_noises : tuple of str — their white-noise inputs (half car ``w_front, w_rear``)
    """

    sys: StateSpace
    noise_intensity: Array
    road_states: tuple[str, ...]
    road_noises: tuple[str, ...]

    @property
    def forces(self) -> StateSpace:
        """The model with only the force inputs."""
        from ridelab.models.statespace import select

        return select(self.sys, inputs=self.sys.forces)

    @property
    def process_noise(self) -> Array:
        """Continuous process-noise intensity ``Qc = G W G'``, shape (n, n)."""
        G = self.sys.B[:, self.sys.input_index(self.road_noises)]
        return G @ self.noise_intensity @ G.T


def road_augmented(
    vehicle: StateSpace, road: RoadSpec, speed: float, road_states: tuple[str, ...], road_noises: tuple[str, ...]
) -> DesignModel:
    """Augment a vehicle model (inputs forces + road heights) with one road process per road input.

    Parameters
    ----------
    vehicle : StateSpace
        With its ``forces`` and ``roads`` inputs named.
    road : RoadSpec
    speed : float — vehicle speed [m/s]
    road_states, road_noises : tuple of str — names of the road heights and their noises, one per road input
        (``Vehicle.road_states``, ``Vehicle.road_noises``)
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


def state_map(design_states: tuple[str, ...], truth_states: tuple[str, ...], road_states: tuple[str, ...]) -> tuple[Array, Array]:
    """The design state as seen in the truth: ``xa = M s + N r``, by name (``r`` the road inputs).

    Each design state is a truth state of the same name or one of the road
    heights ``road_states`` (sampled under the tyres, in road-input order).

    Returns
    -------
    M : array, shape (n_design, n_truth); N : array, shape (n_design, n_roads)

    Raises
    ------
    ValueError
        If a design state is neither.
    """
    M = np.zeros((len(design_states), len(truth_states)))
    N = np.zeros((len(design_states), len(road_states)))
    for i, name in enumerate(design_states):
        if name in truth_states:
            M[i, truth_states.index(name)] = 1.0
        elif name in road_states:
            N[i, road_states.index(name)] = 1.0
        else:
            raise ValueError(f"design state {name!r} is neither a truth state {truth_states} nor a road height {road_states}")
    return M, N
