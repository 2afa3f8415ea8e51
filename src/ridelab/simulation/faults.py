"""Sensor faults (`[faults.<sensor>]`): dropouts, NaN/Inf samples, spikes, stuck sensors, bias drift.

Faults are drawn once per run from their own random stream, so every
controller of a run meets the same faulty samples. They act on the sampled
measurement `y[k]`:

* bias drift: `+ bias_rate * t_k` [sensor units];
* spikes: a share `spike_rate` of the samples carries `+-spike_size` noise
  standard deviations (random sign);
* stuck: from `stuck_from` on the sensor repeats its value at that time;
* NaN: a share `nan_rate` of the samples is NaN (half of them +-Inf);
* dropouts: no sample inside each `[start, end)` window.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array

__all__ = ["FaultSpec", "FaultSamples", "draw_faults"]


@dataclass(frozen=True)
class FaultSpec:
    """Faults of one sensor (SI, sensor units).

    Parameters
    ----------
    dropouts : tuple of (float, float)
        Windows without samples [s].
    nan_rate : float
        Share of NaN/Inf samples.
    spike_rate : float
        Share of samples with a spike.
    spike_size : float
        Spike amplitude in noise standard deviations.
    stuck_from : float or None
        Time from which the value repeats [s].
    bias_rate : float
        Bias drift [sensor units / s].
    """

    dropouts: tuple[tuple[float, float], ...] = ()
    nan_rate: float = 0.0
    spike_rate: float = 0.0
    spike_size: float = 20.0
    stuck_from: float | None = None
    bias_rate: float = 0.0


@dataclass(frozen=True)
class FaultSamples:
    """Faults laid onto a run's sensor samples.

    Parameters
    ----------
    additive : array, shape (n_steps, n_sensors)
        Bias + spikes, added to `y`.
    missing : array of bool, shape (n_steps, n_sensors)
        Dropouts.
    corrupt : array, shape (n_steps, n_sensors)
        NaN/+-Inf where set, else 0 (added to `y`).
    stuck_at : array of int, shape (n_sensors,)
        First stuck step (`n_steps` = never).
    """

    additive: Array
    missing: Array
    corrupt: Array
    stuck_at: Array

    @property
    def any(self) -> bool:
        """Whether any fault is present."""
        return bool(
            np.any(self.additive) or self.missing.any() or np.any(self.corrupt) or np.any(self.stuck_at < self.missing.shape[0])
        )


def draw_faults(
    faults: Mapping[str, FaultSpec],
    sensors: Sequence[str],
    noise_std: Sequence[float],
    dt: float,
    n_steps: int,
    seeds: Mapping[str, np.random.SeedSequence],
) -> FaultSamples:
    """Lay the configured faults onto `n_steps` samples of the sensors.

    Parameters
    ----------
    faults : mapping of str to FaultSpec
        Per sensor name, its fault.
    sensors : sequence of str
        The filter's sensors, in order.
    noise_std : sequence of float
        Their noise std (spike unit).
    dt : float
        Sample period [s].
    n_steps : int
        Number of samples.
    seeds : mapping of sensor name to numpy.random.SeedSequence
        One stream per sensor, so that every filter measuring a sensor meets the same faulty samples whatever its
        other sensors.

    Returns
    -------
    FaultSamples
        The faulty samples' masks and values.
    """
    ny = len(sensors)
    t = np.arange(n_steps) * dt
    additive = np.zeros((n_steps, ny))
    corrupt = np.zeros((n_steps, ny))
    missing = np.zeros((n_steps, ny), dtype=bool)
    stuck_at = np.full(ny, n_steps, dtype=np.int64)
    for j, name in enumerate(sensors):
        f = faults.get(name)
        if f is None:
            continue
        rng = np.random.default_rng(seeds[name])
        additive[:, j] += f.bias_rate * t
        if f.spike_rate > 0:
            hit = rng.random(n_steps) < f.spike_rate
            sign = np.where(rng.random(n_steps) < 0.5, -1.0, 1.0)
            additive[:, j] += np.where(hit, sign * f.spike_size * noise_std[j], 0.0)
        if f.nan_rate > 0:
            bad = rng.random(n_steps) < f.nan_rate
            kind = rng.random(n_steps)
            corrupt[:, j] = np.where(bad, np.where(kind < 0.5, np.nan, np.where(kind < 0.75, np.inf, -np.inf)), 0.0)
        for a, b in f.dropouts:
            missing[:, j] |= (t >= a) & (t < b)
        if f.stuck_from is not None:
            stuck_at[j] = min(n_steps, int(np.ceil(f.stuck_from / dt - 1e-9)))
    return FaultSamples(additive=additive, missing=missing, corrupt=corrupt, stuck_at=stuck_at)
