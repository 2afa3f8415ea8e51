"""ridelab: design and judge active vehicle suspensions.

The folders are the loop (docs/explanation/kernel.md#layout): `ridelab.models` (the vehicles) and `ridelab.roads`
(the road under them) -> `ridelab.control` (LQ, Kalman, the named controllers, exact statistics, margins) and
`ridelab.mpc` (predictive control) -> `ridelab.simulation` (the closed loop on the truth plant, its compiled kernels,
metrics and comfort) -> `ridelab.outputs` (metrics.json, files, figures, the HTML page, the export);
`ridelab.recorded` reads test-drive logs and identifies vehicles, `ridelab.studies` tunes, sweeps and tests
robustness. At the top: the scenario schema (`ridelab.scenario`), the pipeline (`ridelab.pipeline`), the errors and
the command line (`ridelab.cli`).

The first calls are here, imported when first used (so `import ridelab` stays cheap):

>>> import ridelab
>>> result = ridelab.analyze(ridelab.parse_scenario({}))  # the built-in paper scenario  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

from ridelab.version import __version__

__all__ = ["__version__", "load_scenario", "parse_scenario", "run", "analyze", "design", "estimate", "identify"]

#: The first calls: name at the top -> (module, name there).
_FIRST_CALLS = {
    "load_scenario": ("ridelab.scenario.files", "load_scenario"),
    "parse_scenario": ("ridelab.scenario.files", "parse_scenario"),
    "run": ("ridelab.pipeline", "run"),
    "analyze": ("ridelab.pipeline", "analyze"),
    "design": ("ridelab.control.scenario", "design"),
    "estimate": ("ridelab.recorded.pipeline", "estimate_log"),
    "identify": ("ridelab.recorded.identification", "identify_scenario"),
}


def __getattr__(name: str) -> Any:
    """A first call, imported on first use (PEP 562)."""
    if name in _FIRST_CALLS:
        module, attr = _FIRST_CALLS[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ridelab' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_FIRST_CALLS])
