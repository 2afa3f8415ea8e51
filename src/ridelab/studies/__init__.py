"""Studies over many designs: weight tuning by exact statistics (`tuning`), parameter sweeps (`sweep`) and the
robustness sweep with stability margins (`robustness`).
"""
