"""Design and analysis: the LQ regulator (`lq`), the Kalman filter (`kalman`), the named controllers
(`controllers`), loop transfer recovery (`recovery`), the semi-active damping laws (`damping`), the scenario's design
(`scenario`), the closed loop's exact statistics and frequency responses (`analysis`, `exact`), stability margins
(`margins`) and the force-weight calibration (`calibration`).
"""
