"""First-order actuators in front of a vehicle model (`[plant] actuator_bandwidth_hz`).

Each actuator force follows its command with a first-order lag:

```text
dF/dt = w (u_c - F),   w = 2 pi f_a
```

so the vehicle `dx/dt = A x + Bu F + Br r` becomes, with the state
`[x, F]` and the *commands* as the force inputs:

```text
d/dt [x; F] = [[A, Bu], [0, -w I]] [x; F] + [[0, Br], [w I, 0]] [u_c; r]
```

Every output keeps its name; what depended on the force now depends on the
state `F` (the accelerometers see the force actually applied, the force
outputs are that force). The same wrapper serves the truth (margins and
exact statistics with the actuator in the loop) and the design model of a
controller with `actuator_model = true`.
"""

from __future__ import annotations

import numpy as np

from ridelab.models.statespace import StateSpace

__all__ = ["with_actuator"]


def actuator_states(forces: tuple[str, ...]) -> tuple[str, ...]:
    """Names of the actuator-force states, in the order of the vehicle's `forces`: `F` and the initials of the
    force's name after `force` (half car `force_front, force_rear` -> `Ff, Fr`; quarter car `force` -> `F`;
    full car `force_front_left` -> `Ffl`).
    """
    names = tuple("F" + "".join(part[0] for part in f.split("_")[1:] if part) for f in forces)
    if len(set(names)) != len(names):
        raise ValueError(f"forces {forces} give the same actuator state names {names}")
    return names


def with_actuator(vehicle: StateSpace, bandwidth_hz: float) -> StateSpace:
    """The vehicle driven through first-order actuators of bandwidth `bandwidth_hz` [Hz].

    Parameters
    ----------
    vehicle : StateSpace
        With its `forces` named.
    bandwidth_hz : float
        Actuator bandwidth `f_a` [Hz], > 0.

    Returns
    -------
    StateSpace
        States `vehicle.states + actuator_states(vehicle.forces)`; the same inputs (the force
        inputs are now commands [N]) and outputs.
    """
    if not bandwidth_hz > 0:
        raise ValueError(f"actuator bandwidth must be > 0 Hz, got {bandwidth_hz}")
    w = 2.0 * np.pi * bandwidth_hz
    n, m = len(vehicle.states), len(vehicle.inputs)
    iu = vehicle.input_index(vehicle.forces)
    k = len(iu)
    A = np.zeros((n + k, n + k))
    A[:n, :n] = vehicle.A
    A[:n, n:] = vehicle.B[:, iu]
    A[n:, n:] = -w * np.eye(k)
    B = np.zeros((n + k, m))
    B[:n] = vehicle.B
    B[:n, iu] = 0.0
    B[n:, iu] = w * np.eye(k)
    C = np.hstack([vehicle.C, vehicle.D[:, iu]])
    D = vehicle.D.copy()
    D[:, iu] = 0.0
    return StateSpace(A=A, B=B, C=C, D=D, states=vehicle.states + actuator_states(vehicle.forces), inputs=vehicle.inputs,
                      outputs=vehicle.outputs, forces=vehicle.forces, roads=vehicle.roads)  # fmt: skip
