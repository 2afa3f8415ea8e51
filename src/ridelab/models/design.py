"""Road-augmented design model (SPEC 4-5).

The vehicle is augmented with one first-order road process per axle (the
rear independent of the front: the delay is known only to the truth)::

    xa = [x, qf, qr],   d/dt [qf, qr] = -a [qf, qr] + b [w_front, w_rear]

with ``a = 2 pi nq u``, ``b = 2 pi n0 sqrt(Gq(n0) u)`` and ``w`` of two-sided
intensity 1/2 (ISO-matching, see :mod:`ridelab.road`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array, StateSpace
from ridelab.road import RoadSpec

ROAD_STATES = ("qf", "qr")
ROAD_NOISES = ("w_front", "w_rear")


@dataclass(frozen=True)
class DesignModel:
    """Augmented plant used by the LQR and Kalman designs.

    Parameters
    ----------
    sys : StateSpace
        States ``vehicle states + (qf, qr)``; inputs ``force_front,
        force_rear, w_front, w_rear``; outputs those of the vehicle model
        (road feed-through folded into ``C``).
    noise_intensity : array, shape (2, 2)
        Two-sided intensity ``W`` of ``[w_front, w_rear]``, ``E[w(t)w(s)'] = W delta(t-s)``.
    """

    sys: StateSpace
    noise_intensity: Array

    @property
    def forces(self) -> StateSpace:
        """The model with only the force inputs."""
        from ridelab.models.statespace import select

        return select(self.sys, inputs=self.sys.forces)

    @property
    def process_noise(self) -> Array:
        """Continuous process-noise intensity ``Qc = G W G'``, shape (n, n)."""
        G = self.sys.B[:, self.sys.input_index(ROAD_NOISES)]
        return G @ self.noise_intensity @ G.T


def road_augmented(vehicle: StateSpace, road: RoadSpec, speed: float) -> DesignModel:
    """Augment a vehicle model (inputs forces + road heights) with the road model.

    Parameters
    ----------
    vehicle : StateSpace
        With its ``forces`` and ``roads`` inputs named.
    road : RoadSpec
    speed : float — vehicle speed [m/s]
    """
    n = len(vehicle.states)
    iu = vehicle.input_index(vehicle.forces)
    ir = vehicle.input_index(vehicle.roads)
    a, b = road.rate(speed), road.noise_gain(speed)
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = vehicle.A
    A[:n, n:] = vehicle.B[:, ir]
    A[n:, n:] = -a * np.eye(2)
    B = np.zeros((n + 2, 4))
    B[:n, :2] = vehicle.B[:, iu]
    B[n:, 2:] = b * np.eye(2)
    C = np.hstack([vehicle.C, vehicle.D[:, ir]])
    D = np.hstack([vehicle.D[:, iu], np.zeros((len(vehicle.outputs), 2))])
    sys = StateSpace(
        A=A,
        B=B,
        C=C,
        D=D,
        states=vehicle.states + ROAD_STATES,
        inputs=vehicle.forces + ROAD_NOISES,
        outputs=vehicle.outputs,
        forces=vehicle.forces,
    )
    return DesignModel(sys=sys, noise_intensity=road.noise_intensity() * np.eye(2))


def state_map(design_states: tuple[str, ...], truth_states: tuple[str, ...]) -> tuple[Array, Array]:
    """The design state as seen in the truth: ``xa = M s + N [qf, qr]``, by name.

    Each design state is a truth state of the same name or one of the road
    heights :data:`ROAD_STATES` (sampled under the tyres).

    Returns
    -------
    M : array, shape (n_design, n_truth); N : array, shape (n_design, 2)

    Raises
    ------
    ValueError
        If a design state is neither.
    """
    M = np.zeros((len(design_states), len(truth_states)))
    N = np.zeros((len(design_states), 2))
    for i, name in enumerate(design_states):
        if name in truth_states:
            M[i, truth_states.index(name)] = 1.0
        elif name in ROAD_STATES:
            N[i, ROAD_STATES.index(name)] = 1.0
        else:
            raise ValueError(f"design state {name!r} is neither a truth state {truth_states} nor a road height {ROAD_STATES}")
    return M, N
