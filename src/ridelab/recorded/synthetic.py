"""A test-drive log drawn from ridelab's own truth (the continuous road (docs/explanation/method.md#truth-plant), sampled
exactly), for checking the
estimator (docs/how-to/recorded-data.md) and the identification (docs/how-to/identification.md) against known parameters, and
for planning a test drive:
how long, how fast a logger, which sensors (`simulated_log`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ridelab.models.statespace import Array
from ridelab.recorded.logs import Log
from ridelab.scenario.files import parse_scenario
from ridelab.scenario.schema import Scenario

__all__ = ["simulated_log", "sensor_values"]

#: The simulation's longest step [s]: a slower logger's samples are every k-th of a run at `period / k`.
MAX_STEP_S = 0.005
#: ridelab's truth starts at rest on the road; a logger records a vehicle already driving: this much is dropped [s].
SETTLE_S = 5.0


def sensor_values(system: Any, trajectory: Any, sensors: Sequence[str]) -> Array:
    """The sensors' true values `C x + D [u, r]` along a run.

    Parameters
    ----------
    system : StateSpace
        The vehicle's state-space model.
    trajectory : Trajectory
        A run (`ridelab.simulation.loop.Trajectory`).
    sensors : sequence of str
        The sensors, in column order.

    Returns
    -------
    array, shape (n_steps, n_sensors)
        The true values [SI].
    """
    rows = system.output_index(tuple(sensors))
    return np.asarray(trajectory.x @ system.C[rows].T + np.hstack([trajectory.u, trajectory.r]) @ system.D[rows].T)


def simulated_log(sc: Scenario, rate_hz: float, duration_s: float, seed: int,
                  offsets: Sequence[float] | None = None) -> tuple[Log, Scenario]:  # fmt: skip
    """The passive drive of `sc`'s vehicle over its road as a log of its `[kalman] sensors`.

    Parameters
    ----------
    sc : Scenario
        The vehicle, the road (its level, speed) and the sensors with their noise std.
    rate_hz : float
        The logger's rate [Hz] (the run's step `1 / (k rate_hz)` at most `MAX_STEP_S`, every k-th step
        logged: exact samples of the continuous truth).
    duration_s : float
        The log's length [s] (after `SETTLE_S`).
    seed : int
        The road's draw (`road.seed`) and the sensors' noise (`numpy.random.default_rng([seed, 1])`).
    offsets : sequence of float or None
        A constant added to each sensor [SI] (default none).

    Returns
    -------
    log : Log
        The sensors [SI] on the grid `t = k / rate_hz`, no forces, nothing missing.
    scenario : Scenario
        The scenario that drew it (its road seed set).
    """
    from ridelab.pipeline import run

    data = sc.model_dump(exclude_none=True)
    data["road"] = {**data["road"], "seed": int(seed)}
    every = int(np.ceil(1.0 / (rate_hz * MAX_STEP_S) - 1e-9))
    data["simulation"] = {**data.get("simulation", {}), "dt": 1.0 / (rate_hz * every), "duration": duration_s + SETTLE_S,
                          "discard": 0.0, "controllers": ["passive"]}  # fmt: skip
    data["validation"] = {**data.get("validation", {}), "enabled": False}
    data.pop("log", None)
    drawn = parse_scenario(data)
    res = run(drawn)
    d, tr = res.design, res.trajectories["passive"]
    k0 = round(SETTLE_S * rate_hz) * every
    sensors = tuple(d.kalman.sensors)
    sys_ = d.vehicle.system
    y = sensor_values(sys_, tr, sensors)[k0::every]
    rng = np.random.default_rng([int(seed), 1])
    y = y + np.asarray(d.kalman.noise_std) * rng.standard_normal(y.shape)
    if offsets is not None:
        y = y + np.asarray(offsets, dtype=float)
    n = y.shape[0]
    speed, speed_range, series = d.speed, None, None
    if drawn.road.varying_speed:  # (the speed column a logger writes: the truth's speed at each sample)
        from ridelab.roads.varying import speed_profile_of

        series = speed_profile_of(drawn.road.speed_profile or []).speed(SETTLE_S + np.arange(n) / rate_hz)
        speed, speed_range = float(np.median(series)), (float(series.mean()), float(series.min()), float(series.max()))
    log = Log(file=f"simulated(seed={seed})", t=np.arange(n) / rate_hz, period=1.0 / rate_hz,
              sensors={s: y[:, j] for j, s in enumerate(sensors)}, forces=np.zeros((n, len(sys_.forces))),
              speed=speed, lost_rows=0, speed_range=speed_range, speed_series=series)  # fmt: skip
    return log, drawn
