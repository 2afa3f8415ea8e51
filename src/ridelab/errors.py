"""Errors ridelab raises for bad input.

Every user-facing failure is a `ScenarioError` that names the offending
key, the value it had and what is allowed, so that the command line can print
it as one line and exit with status 2.
"""

from __future__ import annotations

__all__ = ["ScenarioError", "DesignError"]


class ScenarioError(ValueError):
    """Bad input: a scenario key whose value is not allowed.

    Parameters
    ----------
    key : str
        Dotted scenario key, e.g. `"vehicle.sprung_mass"` (or a file path
        for file-level errors).
    value : object
        The value that was given.
    allowed : str
        What would have been accepted, in words.
    """

    def __init__(self, key: str, value: object, allowed: str) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


class DesignError(ScenarioError):
    """A controller or estimator that cannot be designed for the scenario.

    Raised for a plant that cannot be stabilised by the actuators, a sensor
    set that cannot detect an unstable mode, or weights that make the Riccati
    equation ill-posed. The message names the failing mode.

    Parameters
    ----------
    key : str
        Dotted scenario key of the design that failed (e.g. `"kalman.sensors"`).
    value : object
        The value that was given.
    allowed : str
        What failed and what would work, in words.
    """
