"""Simulation: the run's random inputs (`draws`), the closed loop on the truth plant (`loop`), sensor faults
(`faults`), every controller of a scenario (`scenario`), the ride metrics (`metrics`) and ISO 2631 comfort
(`comfort`), the estimators' consistency tests (`validation`) and Monte Carlo checks (`checks`); the compiled loop
kernels in `kernels`.
"""
