"""The compiled loop kernels (numba): the records they take (`records`), small building blocks (`ops`), the loop of a
linear, limit-free plant (`linear`) and the general loop with limits, faults, gating and MPC (`loop`).
"""
