"""Recorded data: test-drive logs (`logs`), the estimator of a log — filter, smoother, road level (`estimation`,
compiled in `kernels`), `ridelab estimate` as a library call (`pipeline`), the identification of a vehicle from its
logs (`identification`) and logs drawn from ridelab's own truth (`synthetic`).
"""
