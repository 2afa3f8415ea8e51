"""Imported by the command line before numpy: one BLAS thread per process unless the user set otherwise.

ridelab's matrices are small (tens of states): BLAS worker threads cost more
than they bring and compete with ridelab's own worker processes
(`ridelab.parallel`) and kernel threads (measured on the 2-core machine:
`run()` 1.6-1.8 s with OpenBLAS's threads, 1.2-1.3 s without). Only takes
effect if numpy is not loaded yet; a setting of the user's own wins.
"""

import os

__all__: list[str] = []  # internal: no public names (see the API reference)

for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
