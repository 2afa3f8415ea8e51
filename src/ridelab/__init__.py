"""ridelab: design and judge active vehicle suspensions.

Layout mirrors the control loop: `ridelab.road` -> `ridelab.models`
-> design (`ridelab.control`, `ridelab.estimation`) ->
`ridelab.simulation` -> `ridelab.metrics` -> `ridelab.plots` /
`ridelab.report`, with `ridelab.config` (the scenario schema) and a
thin `ridelab.cli`.
"""

__version__ = "0.1.0"
