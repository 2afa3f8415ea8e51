"""Controllers as named instances (docs/reference/scenario.md): what each one feeds back and with which gains.

Every controller of a run, built-in (`passive`, `lqr`, `lqg`) or named in
a `[controller.<name>]` table, is a `ControllerDesign`: a feedback
structure and the designs behind it. The simulation kernels, the exact
statistics, the margins, the report and the plots take these objects and
never look at a controller's name.

Feedback structures:

* `"none"`: `u = 0` (passive suspension).
* `"state"`: `u[k] = -K xa[k]`, the true design state sampled at `t_k`
  (ideal full-state LQR).
* `"estimate"`: `u[k] = -K x(k|k)` with the Kalman filter (docs/explanation/method.md#kalman-filter) (LQG).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from ridelab.control.kalman import GainSchedule, KalmanDesign
from ridelab.models.design import DesignModel
from ridelab.models.statespace import Array
from ridelab.mpc.problem import MpcProblem

__all__ = ["ControllerDesign"]

Feedback = Literal["none", "state", "estimate"]


@dataclass(frozen=True)
class ControllerDesign:
    """One designed controller.

    Parameters
    ----------
    name : str
        Its column name (`[simulation] controllers`).
    kind : str
        The scenario kind (`passive`, `lqr`, `lqg`, `dlqr`, `dlqg`).
    feedback : {"none", "state", "estimate"}
        What it feeds back (module doc).
    K : array, shape (n_forces, n_design_states) or None
        State-feedback gain [N per state unit].
    kalman : KalmanDesign or None
        The filter (`feedback == "estimate"`).
    states : tuple of str
        Names of the design states `K` acts on.
    schedule : GainSchedule or None
        The time-varying filter (`[kalman] gain = "time-varying"`) from the stationary prior, computed once at
        design time.
    P_filt : array, shape (n, n) or None
        The filter's `P(k|k)` to report (end of the schedule, else steady).
    model : DesignModel or None
        The design model behind `K` and the filter (`None`: the scenario's).
    plain_kalman : KalmanDesign or None
        The same filter without loop transfer recovery (what recovery costs).
    facts : dict
        Design facts for `metrics.json` (`controllers.<name>.design`).
    damper_range : (float, float) or None
        Semi-active: each actuator is a damper of coefficient in `[c_min, c_max]` [N s/m], its force clipped to
        `[-c_max v, -c_min v]` (`v` its station's relative velocity, `relative_velocity`): it can only
        dissipate; None: active.
    relative_velocity : array, shape (n_forces, n_design_states) or None
        Each actuator's `v = v_body - v_wheel` [m/s] from the design state (semi-active).
    mpc : MpcProblem or None
        A predictive law (`ridelab.mpc`): each sample's moves minimise its QP on the fed back state; `K` is
        its unconstrained law (the first move of the QP's unconstrained minimiser, the dLQR gain), what the exact
        statistics and margins evaluate.
    """

    name: str
    kind: str
    feedback: Feedback
    K: Array | None = None
    kalman: KalmanDesign | None = None
    states: tuple[str, ...] = ()
    schedule: GainSchedule | None = None
    P_filt: Array | None = None
    model: DesignModel | None = None
    plain_kalman: KalmanDesign | None = None
    facts: dict[str, Any] = field(default_factory=dict)
    damper_range: tuple[float, float] | None = None
    relative_velocity: Array | None = None
    mpc: MpcProblem | None = None

    def __post_init__(self) -> None:
        if self.damper_range is not None and (self.relative_velocity is None or self.feedback != "state"):
            raise ValueError(f"controller {self.name!r}: a semi-active law feeds back the state and names its velocities")
        if self.feedback != "none" and self.K is None:
            raise ValueError(f"controller {self.name!r} ({self.feedback} feedback) needs a gain K")
        if self.feedback == "estimate" and self.kalman is None:
            raise ValueError(f"controller {self.name!r} needs a Kalman filter")

    @property
    def road_states(self) -> tuple[str, ...]:
        """The design states that are road heights (its design model's), in road-input order."""
        if self.model is not None:
            return self.model.road_states
        return self.kalman.model.road_states if self.kalman is not None else ()

    @property
    def preview_states(self) -> tuple[str, ...]:
        """Design states without a truth counterpart (a preview model's delay states; only an estimate knows them)."""
        return self.model.preview_states if self.model is not None else ()

    @property
    def lookahead_s(self) -> float:
        """A look-ahead preview's lead [s] (its design model's; 0: none): its sensor `road_ahead` reads the road
        this long before the front wheels reach it.
        """
        return self.model.lookahead_s if self.model is not None else 0.0

    @property
    def linear(self) -> bool:
        """Whether the law is linear (exact statistics and margins apply): not semi-active."""
        return self.damper_range is None

    @property
    def constrained(self) -> bool:
        """Whether the law is a predictive one with a constraint (its loop is nonlinear where one is active; its
        exact statistics are those of its unconstrained law `-K x`).
        """
        return self.mpc is not None and self.mpc.constrained

    @property
    def estimates(self) -> bool:
        """Whether the controller runs a state estimator (estimation errors and consistency apply)."""
        return self.feedback == "estimate"


PASSIVE = ControllerDesign(name="passive", kind="passive", feedback="none")
