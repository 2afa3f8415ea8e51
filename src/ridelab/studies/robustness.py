"""Robustness of the nominal designs: parameter sweeps and stability margins.

* Sweep: every controller and filter designed for the nominal vehicle drives
  a perturbed truth (one parameter group of the vehicle model at a time:
  sprung mass 0.7-1.3x, pitch and roll inertia 0.8-1.2x, springs +-20 %,
  dampers +-30 %, tyres +-10 %, anti-roll bars +-30 %). At every point:
  closed-loop stability (spectral radius of the discrete loop) and the exact
  RMS changes against the passive suspension *of the same perturbed vehicle*
  (`ridelab.control.analysis`).
* Margins at the plant input: `ridelab.control.margins`.
* Worst case per controller over the sweep: the worst body-acceleration
  change, the largest spectral radius (the smallest stability margin
  `1 - |z|max`) and whether it is stable over the whole sweep.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ridelab.control.analysis import exact_rms, loop_system
from ridelab.control.controllers import PASSIVE, ControllerDesign
from ridelab.control.scenario import Design
from ridelab.models.actuator import with_actuator
from ridelab.models.registry import MODELS, SWEEP_FACTORS
from ridelab.outputs.document import margins_document
from ridelab.simulation.metrics import change_pct, strict_json

__all__ = ["SweepPoint", "sweep", "worst_case", "Robustness"]


@dataclass(frozen=True)
class SweepPoint:
    """One perturbed vehicle.

    Parameters
    ----------
    parameter : str
        The perturbed vehicle key.
    factor : float
        Multiplier of the nominal value.
    spectral_radius : dict
        Per controller, of the discrete closed loop (< 1: stable).
    change_pct : dict
        Per controller, exact change of every signal vs passive of the same vehicle [%] (`None` where the loop is
        unstable).
    """

    parameter: str
    factor: float
    spectral_radius: dict[str, float]
    change_pct: dict[str, dict[str, float | None]]

    @property
    def stable(self) -> bool:
        """All controllers stable."""
        return all(r < 1.0 for r in self.spectral_radius.values())


def sweep(d: Design, n_points: int = 5, controllers: Sequence[ControllerDesign] | None = None) -> list[SweepPoint]:
    """One-at-a-time parameter sweep with the nominal controllers.

    On a road event or a measured track the changes are exact statistics of no random road: `None`; the stability
    (spectral radius) and the margins do not depend on the road.

    Parameters
    ----------
    d : Design
        The scenario's design.
    n_points : int
        Factors per parameter (over `SWEEP_FACTORS`).
    controllers : sequence of ControllerDesign or None
        The controllers kept fixed (default: every listed one but passive).

    Returns
    -------
    list of SweepPoint
        One per parameter and factor.
    """
    random = d.scenario.road.exact
    ctrls = [c for c in d.listed() if c.feedback != "none" and c.linear] if controllers is None else list(controllers)
    out = []
    model = MODELS[d.vehicle.kind]
    P = d.vehicle.axle_map
    for name, fields in model.sweeps.items():
        lo, hi = SWEEP_FACTORS[name]
        for f in np.linspace(lo, hi, n_points):
            p = dataclasses.replace(d.params, **{k: getattr(d.params, k) * f for k in fields})
            v = model.build(p).system
            bw = d.scenario.plant.actuator_bandwidth_hz
            if bw is not None:
                v = with_actuator(v, bw)
            loop0 = loop_system(v, PASSIVE, d.dt, d.signals, d.road_input, P, d.sources)
            passive = exact_rms(loop0, d.road, d.speed, d.delay) if random else {}
            rho: dict[str, float] = {}
            ch: dict[str, dict[str, float | None]] = {}
            for c in ctrls:
                loop = loop_system(v, c, d.dt, d.signals, d.road_input, P, d.sources)
                rho[c.name] = float(np.abs(np.linalg.eigvals(loop.A)).max())
                if rho[c.name] < 1 and random:
                    ch[c.name] = dict(change_pct(exact_rms(loop, d.road, d.speed, d.delay), passive, d.change_signals))
                else:
                    ch[c.name] = dict.fromkeys(d.change_signals)
            out.append(SweepPoint(parameter=name, factor=float(f), spectral_radius=rho, change_pct=ch))
    return out


def worst_case(points: list[SweepPoint], signal: str) -> dict[str, dict[str, Any]]:
    """Per controller over the sweep: stable everywhere, largest spectral radius, worst change of `signal`.

    Parameters
    ----------
    points : list of SweepPoint
        The sweep.
    signal : str
        The vehicle's vertical comfort signal (`Vehicle.comfort["vertical"]`: the body acceleration).

    Returns
    -------
    dict
        Per controller: `stable_everywhere`, `unstable_at`, `max_spectral_radius` (and where), `stability_margin`
        and the worst change of `signal` with where it occurs (the `robustness.json` keys).
    """
    names = list(points[0].spectral_radius) if points else []
    out: dict[str, dict[str, Any]] = {}
    for c in names:
        rho = [(p.spectral_radius[c], p) for p in points]
        r_max, p_max = max(rho, key=lambda t: t[0])
        stable = [p for p in points if p.spectral_radius[c] < 1]
        ch = [(float(v), p) for p in stable if (v := p.change_pct[c][signal]) is not None]
        worst = max(ch, key=lambda t: t[0]) if ch else None
        out[c] = {
            "stable_everywhere": all(p.spectral_radius[c] < 1 for p in points),
            "unstable_at": [f"{p.parameter} x{p.factor:.2f}" for p in points if p.spectral_radius[c] >= 1],
            "max_spectral_radius": r_max,
            "max_spectral_radius_at": f"{p_max.parameter} x{p_max.factor:.2f}",
            "stability_margin": 1.0 - r_max,
            "worst_body_acc_change_pct": None if worst is None else worst[0],
            "worst_body_acc_change_at": None if worst is None else f"{worst[1].parameter} x{worst[1].factor:.2f}",
        }
    return out


def robustness_document(points: list[SweepPoint], marg: dict[str, dict[str, Any]], signal: str) -> dict[str, Any]:
    """`robustness.json`: the sweep, the worst case per controller (of `signal`'s change, `worst_case`) and
    the margins (strict JSON).

    Unstable sweep points have `null` changes; an infinite margin is `null` with
    `"<key>_infinite": true` beside it.
    """
    return strict_json(
        {
            "sweep": [
                {
                    "parameter": p.parameter,
                    "factor": p.factor,
                    "stable": p.stable,
                    "spectral_radius": p.spectral_radius,
                    "change_pct": p.change_pct,
                }
                for p in points
            ],
            "worst_case": worst_case(points, signal),
            "margins": {c: margins_document(m) for c, m in marg.items()},
            "all_stable": all(p.stable for p in points),
        }
    )


@dataclass(frozen=True)
class Robustness:
    """The robustness report of a design: every linear feedback controller's sweep and margins.

    Parameters
    ----------
    controllers : list of ControllerDesign
        The listed linear feedback controllers.
    points : list of SweepPoint
        The sweep.
    margins : dict
        Per controller, `ridelab.control.margins.margins`.
    document : dict
        `robustness.json` (`robustness_document`).
    signal : str
        The signal whose change is judged (the vehicle's vertical comfort signal).
    """

    controllers: list[ControllerDesign]
    points: list[SweepPoint]
    margins: dict[str, dict[str, Any]]
    document: dict[str, Any]
    signal: str

    def write(self, folder: Any, figure: bool = True) -> None:
        """`robustness.json` (strict) and, with `figure`, `fig_robustness.png` into `folder`."""
        import json
        from pathlib import Path

        out = Path(folder)
        (out / "robustness.json").write_text(json.dumps(self.document, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        if figure:
            from ridelab.outputs import plots

            plots.fig_robustness(self.points, self.margins, out / "fig_robustness.png", self.signal)


def report(d: Design) -> Robustness:
    """Sweep and margins of the design's linear feedback controllers (the loops that have both)."""
    from ridelab.control.margins import margins

    ctrls = [c for c in d.listed() if c.feedback != "none" and c.linear]
    points = sweep(d, controllers=ctrls)
    marg = {c.name: margins(d.truth, c, d.dt) for c in ctrls}
    signal = d.vehicle.comfort["vertical"]
    return Robustness(controllers=ctrls, points=points, margins=marg, document=robustness_document(points, marg, signal),
                      signal=signal)  # fmt: skip
