"""Named linear state-space models and their exact discretisation.

A `StateSpace` is immutable and carries the names of its states, inputs
and outputs, so that no code needs magic indices: rows and columns are picked
by name with `select`.

References
----------
C. F. Van Loan, "Computing integrals involving the matrix exponential",
IEEE Trans. Automatic Control 23(3), 1978, 395-404.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["StateSpace", "to_control", "select", "zoh", "van_loan", "stationary_covariance"]

Array = NDArray[Any]


def _frozen(a: object, shape: tuple[int, int], name: str) -> Array:
    arr = np.array(a, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} has shape {arr.shape}, expected {shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class StateSpace:
    """Continuous-time LTI model `dx/dt = A x + B u`, `y = C x + D u`.

    Parameters
    ----------
    A : array, shape (n_states, n_states)
        State matrix [1/s].
    B : array, shape (n_states, n_inputs)
        Input matrix.
    C : array, shape (n_outputs, n_states)
        Output matrix.
    D : array, shape (n_outputs, n_inputs)
        Feedthrough matrix.
    states : tuple of str
        State names, in the order of the rows of `A`.
    inputs : tuple of str
        Input names, in the order of the columns of `B`.
    outputs : tuple of str
        Output names, in the order of the rows of `C`.
    forces : tuple of str
        The inputs that are actuator forces [N] (or their commands), in actuator order
        (what a controller drives); empty for none.
    roads : tuple of str
        The inputs that are road heights under the tyres [m], in road order; empty for none.
        With `forces` they let every module outside `ridelab.models` pick a
        vehicle's inputs without knowing how many actuators or wheels it has.
    """

    A: Array
    B: Array
    C: Array
    D: Array
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    forces: tuple[str, ...] = ()
    roads: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n, m, p = len(self.states), len(self.inputs), len(self.outputs)
        for names, kind in ((self.states, "state"), (self.inputs, "input"), (self.outputs, "output")):
            if len(set(names)) != len(names):
                raise ValueError(f"duplicate {kind} names: {names}")
        for role, names in (("forces", self.forces), ("roads", self.roads)):
            unknown = [s for s in names if s not in self.inputs]
            if unknown or len(set(names)) != len(names):
                raise ValueError(f"{role} {names} must be distinct inputs of {self.inputs}")
        if set(self.forces) & set(self.roads):
            raise ValueError(f"an input cannot be both a force and a road: {set(self.forces) & set(self.roads)}")
        object.__setattr__(self, "A", _frozen(self.A, (n, n), "A"))
        object.__setattr__(self, "B", _frozen(self.B, (n, m), "B"))
        object.__setattr__(self, "C", _frozen(self.C, (p, n), "C"))
        object.__setattr__(self, "D", _frozen(self.D, (p, m), "D"))

    def state_index(self, names: Sequence[str]) -> list[int]:
        """Indices of the named states."""
        return [_index(self.states, s, "state") for s in names]

    def input_index(self, names: Sequence[str]) -> list[int]:
        """Indices of the named inputs."""
        return [_index(self.inputs, s, "input") for s in names]

    def output_index(self, names: Sequence[str]) -> list[int]:
        """Indices of the named outputs."""
        return [_index(self.outputs, s, "output") for s in names]

    def to_control(self, name: str | None = None) -> Any:
        """The same model as a python-control `StateSpace` (continuous), with the state, input and output names
        (`pip install control`).
        """
        return to_control(self.A, self.B, self.C, self.D, self.states, self.inputs, self.outputs, None, name)


def to_control(
    A: Array, B: Array, C: Array, D: Array, states: Sequence[str], inputs: Sequence[str], outputs: Sequence[str],
    dt: float | None, name: str | None = None,
) -> Any:
    """A python-control `StateSpace` with signal names.

    Parameters
    ----------
    A : array, shape (n, n)
        State matrix.
    B : array, shape (n, m)
        Input matrix.
    C : array, shape (p, n)
        Output matrix.
    D : array, shape (p, m)
        Feedthrough matrix.
    states : sequence of str
        Names of the n states.
    inputs : sequence of str
        Names of the m inputs.
    outputs : sequence of str
        Names of the p outputs.
    dt : float or None
        Sample period [s] of a discrete model; None: continuous.
    name : str or None
        The system's name.

    Returns
    -------
    control.StateSpace
        The same model as python-control sees it.

    Raises
    ------
    ImportError
        python-control is not installed (`pip install control`).
    """
    try:
        import control
    except ImportError:
        raise ImportError("to_control needs python-control: pip install control") from None
    kw: dict[str, Any] = {"states": list(states), "inputs": list(inputs), "outputs": list(outputs)}
    if name is not None:
        kw["name"] = name
    return control.ss(np.asarray(A), np.asarray(B), np.asarray(C), np.asarray(D), *([] if dt is None else [dt]), **kw)


def _index(names: tuple[str, ...], name: str, kind: str) -> int:
    try:
        return names.index(name)
    except ValueError:
        raise KeyError(f"unknown {kind} {name!r}; the model has {list(names)}") from None


def select(
    sys: StateSpace,
    *,
    inputs: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
) -> StateSpace:
    """Sub-model with the named inputs and outputs (all states kept).

    Parameters
    ----------
    sys : StateSpace
        The model.
    inputs : sequence of str, optional
        Inputs to keep, in the order wanted; `None` keeps all.
    outputs : sequence of str, optional
        Outputs to keep, in the order wanted; `None` keeps all.

    Returns
    -------
    StateSpace
        The sub-model (its `forces` and `roads` those of the kept inputs).
    """
    iu = sys.input_index(inputs) if inputs is not None else list(range(len(sys.inputs)))
    iy = sys.output_index(outputs) if outputs is not None else list(range(len(sys.outputs)))
    kept = {sys.inputs[i] for i in iu}
    return StateSpace(
        A=sys.A,
        B=sys.B[:, iu],
        C=sys.C[iy, :],
        D=sys.D[np.ix_(iy, iu)],
        states=sys.states,
        inputs=tuple(sys.inputs[i] for i in iu),
        outputs=tuple(sys.outputs[i] for i in iy),
        forces=tuple(s for s in sys.forces if s in kept),
        roads=tuple(s for s in sys.roads if s in kept),
    )


def zoh(A: Array, B: Array, dt: float) -> tuple[Array, Array]:
    """Exact zero-order-hold discretisation.

    `Ad = e^{A dt}`, `Bd = int_0^dt e^{A s} ds B`, both read off one
    matrix exponential `expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]`.

    Parameters
    ----------
    A : array, shape (n, n)
        Continuous state matrix [1/s].
    B : array, shape (n, m)
        Continuous input matrix.
    dt : float
        Sample period [s].

    Returns
    -------
    Ad : array, shape (n, n)
        Discrete state matrix.
    Bd : array, shape (n, m)
        Discrete input matrix of an input held over the step.
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    import scipy.linalg as sla  # (imported where used: the scenario schema imports the models, not scipy)

    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def van_loan(A: Array, Qc: Array, dt: float) -> tuple[Array, Array]:
    """Exact discretisation of continuous white process noise (Van Loan 1978).

    For `dx = A x dt + G dW` with `E[dW dW'] = W dt` and `Qc = G W G'`,
    the discrete noise covariance is

    `Qd = int_0^dt e^{A s} Qc e^{A' s} ds`.

    With `F = expm([[-A, Qc], [0, A']] dt) = [[., F12], [0, F22]]`:
    `Ad = F22'` and `Qd = Ad F12`.

    Parameters
    ----------
    A : array, shape (n, n)
        Continuous state matrix [1/s].
    Qc : array, shape (n, n)
        Continuous noise intensity (two-sided).
    dt : float
        Sample period [s].

    Returns
    -------
    Ad : array, shape (n, n)
        Discrete state matrix `e^{A dt}`.
    Qd : array, shape (n, n)
        Discrete process-noise covariance per step, symmetric positive semi-definite.
    """
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = Qc
    M[n:, n:] = A.T
    import scipy.linalg as sla

    F = sla.expm(M * dt)
    Ad = F[n:, n:].T
    Qd = Ad @ F[:n, n:]
    return Ad, 0.5 * (Qd + Qd.T)


def modal_form(A: Array) -> tuple[Array, Array, Array]:
    """Eigenvalues `lam` (n,), eigenvectors `V` (n, n) and `V^-1` of `A`, for `resolvent_apply`."""
    lam, V = np.linalg.eig(A)
    return lam, V, np.linalg.inv(V)


def resolvent_apply(C: Array, modal: tuple[Array, Array, Array], z: Array, X: Array) -> Array:
    """`C (z I - A)^-1 X` at every `z` (n_f,), shape (n_f, p, m), from `modal_form(A)`.

    `(z I - A)^-1 = V diag(1 / (z - lam)) V^-1`: one decomposition for the whole
    frequency grid instead of a linear solve per frequency.
    """
    lam, V, Vi = modal
    R = 1.0 / (z[:, None] - lam[None, :])
    return np.asarray(((C @ V)[None, :, :] * R[:, None, :]) @ (Vi @ X))


def stationary_covariance(A: Array, Q: Array) -> Array:
    """Stationary covariance of a stable discrete system driven by white noise.

    Solves `X = A X A' + Q` with scipy's discrete Lyapunov solver and symmetrises the result.

    Parameters
    ----------
    A : array, shape (n, n)
        Discrete state matrix (all eigenvalues inside the unit circle).
    Q : array, shape (n, n)
        Noise covariance per step.

    Returns
    -------
    array, shape (n, n)
        The stationary state covariance `X`.
    """
    import scipy.linalg as sla

    X = sla.solve_discrete_lyapunov(A, Q)
    return 0.5 * (X + X.T)


#: Eigenvalues below this fraction of the largest are dropped from a covariance's factor (`psd_factor`).
PSD_RTOL = 1e-15


def psd_factor(Q: Array) -> Array:
    """A factor `F` with `F F' = Q` of a symmetric positive semi-definite `Q` (n, n): its eigen-factor without
    the components below `PSD_RTOL` of the largest eigenvalue (below double precision), shape (n, r) — `r`
    normal numbers draw `N(0, Q)` (a rank-deficient covariance needs fewer; a zero one none).
    """
    w, V = np.linalg.eigh(Q)
    keep = w > PSD_RTOL * max(float(w.max()), 0.0) if w.size else np.zeros(0, dtype=bool)
    return np.ascontiguousarray(V[:, keep] * np.sqrt(w[keep]))

