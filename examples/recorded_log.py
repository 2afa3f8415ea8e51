"""Write the example test-drive log and road profile of ``examples/data`` (seeded, so they are the same every time).

A passive run of the paper's vehicle on an ISO class E road at 30 km/h (ridelab's continuous-road truth), its six
sensors as a data logger writes them: its own column names and units (accelerations in g and deg/s^2, deflections
in mm), a constant offset on every sensor, white noise of the default sensors' std, 1 % of the cells empty, 0.5 % of the rows
lost and a 2 s dropout of the front deflection sensor; ``drive.toml`` maps it back (``[log]``). ``profile.csv`` is
the true road under the front axle (for ``ridelab road`` and to compare the estimate with), ``truth.csv`` the true
states.

Run: python examples/recorded_log.py   (then: ridelab estimate examples/data/drive.toml; ridelab road ...)
"""

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ridelab.pipeline import run
from ridelab.recorded.synthetic import sensor_values
from ridelab.scenario.files import parse_scenario

SEED = 7
RATE_HZ = 250.0  # (the wheelbase delay 0.456 s is a whole number of samples: 114)
DURATION_S = 60.0
SETTLE_S = 5.0  # (ridelab's truth starts at rest on the road; a logger records a vehicle already driving)
HERE = Path(__file__).parent / "data"  # (or the folder given as the first argument)

#: ridelab sensor -> (logged name, SI value per logged unit, offset in logged units)
LOGGER = {
    "body_acc": ("acc_z_cg_g", 9.80665, 0.031),
    "pitch_acc": ("gyro_pitch_acc_dps2", np.pi / 180.0, -11.0),
    "wheel_acc_front": ("acc_z_wheel_f_g", 9.80665, 0.052),
    "wheel_acc_rear": ("acc_z_wheel_r_g", 9.80665, -0.044),
    "susp_front": ("pot_f_mm", 1e-3, 12.5),
    "susp_rear": ("pot_r_mm", 1e-3, -8.0),
}


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else HERE
    sc = parse_scenario({
        "road": {"iso_class": "E", "speed_kmh": 30.0, "seed": SEED},
        "simulation": {"dt": 1.0 / RATE_HZ, "duration": DURATION_S + SETTLE_S, "discard": 0.0, "controllers": ["passive"]},
        "validation": {"enabled": False},
    })  # fmt: skip
    res = run(sc)
    d, tr0 = res.design, res.trajectories["passive"]
    k0 = round(SETTLE_S * RATE_HZ)
    tr = replace(tr0, t=tr0.t[k0:] - tr0.t[k0], x=tr0.x[k0:], u=tr0.u[k0:], r=tr0.r[k0:], signals={}, x_est=None)
    sensors = list(d.kalman.sensors)
    std = dict(zip(sensors, d.kalman.noise_std, strict=True))
    sys_ = d.vehicle.system
    true = sensor_values(sys_, tr, sensors)  # (n, 6) [SI]
    rng = np.random.default_rng(SEED)
    n = tr.t.size
    cols = {}
    for j, s in enumerate(sensors):
        name, scale, offset = LOGGER[s]
        v = (true[:, j] + std[s] * rng.standard_normal(n)) / scale + offset
        v[rng.random(n) < 0.01] = np.nan
        cols[name] = v
    cols["pot_f_mm"][(tr.t >= 30.0) & (tr.t < 32.0)] = np.nan  # a dropout
    keep = rng.random(n) >= 0.005  # lost rows
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "drive.csv", "w", encoding="utf-8") as f:
        f.write("t," + ",".join(cols) + "\n")
        for k in np.flatnonzero(keep):
            cells = ["" if not np.isfinite(cols[c][k]) else f"{cols[c][k]:.6g}" for c in cols]
            f.write(f"{tr.t[k]:.4f}," + ",".join(cells) + "\n")
    mapping = ", ".join(f"{s} = \"{LOGGER[s][0]}\"" for s in sensors)
    scales = ", ".join(f"{s} = {LOGGER[s][1]!r}" for s in sensors)
    (out / "drive.toml").write_text(
        f"""# the example log (examples/recorded_log.py, seed {SEED}): ridelab estimate examples/data/drive.toml
name = "example-drive"
[vehicle]
model = "half"
[road]
gq_n0 = "auto"                 # fit the road level to the log (maximum likelihood)
speed_kmh = 30.0
[kalman]
sensors = {sensors}
[log]
file = "drive.csv"
time = "t"
columns = {{ {mapping} }}
scale = {{ {scales} }}
speed_kmh = 30.0
""".replace("'", '"'),
        encoding="utf-8",
    )
    s = d.speed * tr.t
    with open(out / "profile.csv", "w", encoding="utf-8") as f:  # the true road under the front axle
        f.write("distance_m,height_m\n")
        f.writelines(f"{a:.4f},{h:.6f}\n" for a, h in zip(s, tr.r[:, 0], strict=True))
    with open(out / "truth.csv", "w", encoding="utf-8") as f:
        f.write("time_s," + ",".join(tr.states) + ",road_front,road_rear\n")
        f.writelines(f"{tr.t[k]:.4f}," + ",".join(f"{v:.6g}" for v in (*tr.x[k], *tr.r[k])) + "\n" for k in range(n))
    print(f"wrote {out}/drive.csv ({int(keep.sum())} rows), drive.toml, profile.csv, truth.csv")


if __name__ == "__main__":
    main()
