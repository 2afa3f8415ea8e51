"""State estimation on recorded logs (docs/how-to/recorded-data.md): the log reader, the estimator against a dense
textbook reference,
honest std on a log ridelab's truth generates, offsets, road level, the model check, ``ridelab estimate``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from log_reference import as_log as _as_log
from log_reference import model_log as _model_log
from log_reference import reference_estimate
from output_schemas import conforms
from ridelab.cli import app
from ridelab.errors import ScenarioError
from ridelab.recorded.estimation import consistency, estimate, fit_road_level
from ridelab.recorded.logs import Log, read_log
from ridelab.recorded.model import log_model
from ridelab.recorded.synthetic import sensor_values
from ridelab.scenario.files import parse_scenario

runner = CliRunner()
pytestmark = pytest.mark.xdist_group("log-estimation")  # (one process: one drive fixture, one compile of the kernels)
SETTLE_S = 5.0  # ridelab's truth starts at rest on the road: a logger records a vehicle already driving


@pytest.mark.parametrize(("vehicle", "period"), [("quarter", 0.005), ("half", 0.019), ("half", 0.021)])
def test_compiled_estimator_equals_the_dense_textbook_filter_and_rts_smoother(vehicle: str, period: float) -> None:
    # reference: tests/log_reference.py — the dense transition, the Kalman filter in Joseph form and the
    # Rauch-Tung-Striebel smoother with its gain J (every covariance kept), against ridelab's compiled ring buffer and
    # Bryson-Frazier smoother; a whole delay (0.456 s = 24 samples of 19 ms) and a fractional one (21.7 of 21 ms),
    # forces, missing samples and a lost row
    sc = parse_scenario({"vehicle": {"model": vehicle}})
    car = sc.car()
    sensors = tuple(sc.kalman.sensors)
    m = log_model(car, sc.road.spec(), 30 / 3.6, period, sensors, sc.kalman.resolved_noise_std())
    Y, U = _model_log(m, 300, np.random.default_rng(1))
    est = estimate(m, _as_log(Y, U, sensors, period, 30 / 3.6))
    f_mean, f_var, s_mean, s_var, ll = reference_estimate(m, Y, U)
    assert est.log_likelihood == pytest.approx(ll, rel=1e-10)
    assert np.abs(est.filtered - f_mean).max() <= 1e-9 * np.abs(f_mean).max()
    assert np.abs(est.filtered_std**2 - f_var).max() <= 1e-9 * f_var.max()
    assert np.abs(est.smoothed - s_mean).max() <= 1e-9 * np.abs(s_mean).max()
    assert np.abs(est.smoothed_std**2 - s_var).max() <= 1e-8 * s_var.max()
    # invariant: the smoother never reports more uncertainty than the filter (equal at the last sample, and for a
    # constant at every sample there: compared in variance, to the reference's precision)
    excess = est.smoothed_std**2 - est.filtered_std**2
    assert excess.max() <= 1e-8 * s_var.max(), excess.max()


def test_the_smoothed_numbers_do_not_depend_on_the_segment_length(monkeypatch: pytest.MonkeyPatch) -> None:
    # invariant: each segment is filtered again from its checkpoint by the same operations, so 37 samples per segment
    # (17 segments, the last short) and one segment of the whole log give the same smoothed states and std
    from ridelab.recorded import estimation

    picked = estimation.segment_length
    sc = parse_scenario({"vehicle": {"model": "half"}})
    sensors = tuple(sc.kalman.sensors)
    m = log_model(sc.car(), sc.road.spec(), 30 / 3.6, 0.019, sensors, sc.kalman.resolved_noise_std())
    Y, U = _model_log(m, 600, np.random.default_rng(4))
    log = _as_log(Y, U, sensors, 0.019, 30 / 3.6)
    out = []
    for seg in (37, 600):
        monkeypatch.setattr(estimation, "segment_length", lambda n_steps, n, m_, nr, seg=seg: seg)
        out.append(estimate(m, log))
    a, b = out
    assert np.abs(a.smoothed - b.smoothed).max() <= 1e-12 * np.abs(b.smoothed).max()
    assert np.abs(a.smoothed_std - b.smoothed_std).max() <= 1e-12 * b.smoothed_std.max()
    # the length the smoother picks: the memory's minimum, never below SEGMENT
    assert picked(600_000, 471, 6, 17) == 3506
    assert picked(1000, 87, 6, 17) == estimation.SEGMENT


def test_delay_line_layout() -> None:
    # 0.456 s at 2 ms is 228 samples exactly: the rear's sample is D_228 (no split); at 5 ms 91.2 (split, pending
    # moments p). The pieces keep as many moments as leave each sensor < 1e-4 of its noise variance from the rest of
    # their effect: 1 at 2 ms (the rest: 2.6e-6 of the body accelerometer's noise variance at 0.05 m/s^2, measured),
    # 2 at 4 ms (1.0e-4 with one), 5 ms and 8 ms
    car = parse_scenario({}).car()
    spec = parse_scenario({}).road.spec()
    whole = log_model(car, spec, 30 / 3.6, 0.002, ("body_acc",), (0.05,))
    frac = log_model(car, spec, 30 / 3.6, 0.005, ("body_acc",), (0.05,))
    assert whole.ring == (9, 228, 2) and frac.ring == (11, 92, 3)
    assert log_model(car, spec, 30 / 3.6, 0.004, ("body_acc",), (0.05,)).ring == (9, 114, 3)  # (whole, two moments)
    assert log_model(car, spec, 30 / 3.6, 0.008, ("body_acc",), (0.05,)).ring == (9, 57, 3)
    # a sensor that sees less of the piece (the front deflection: 6e-8 of its noise with one moment at 10 ms) keeps one
    assert log_model(car, spec, 30 / 3.6, 0.01, ("susp_front",), (0.001,)).ring[2] == 2
    assert "p0_left" in frac.states and "p1_left" in frac.states and "p0_left" not in whole.states
    assert whole.delay == pytest.approx(0.456)


# --- honest std on ridelab's own truth ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def drive() -> dict:  # type: ignore[type-arg]
    """A passive run of the paper's vehicle (continuous-road truth), 8 ms (the wheelbase delay 57 samples), 240 s after
    settling, its six sensors with the default sensor noise, offsets and 1 % missing samples; estimated with the true road level.
    (240 s: the absolute heights' errors are slow, tens of seconds; over 60 s their RMS ratio spreads 0.5-1.7 from
    seed to seed, over 240 s 0.8-1.25, measured on seeds 20-25.)"""
    from ridelab.pipeline import run

    h = 0.008
    sim = {"dt": h, "duration": 240.0 + SETTLE_S, "discard": 0.0, "controllers": ["passive"]}
    sc = parse_scenario({"road": {"seed": 21}, "validation": {"enabled": False}, "simulation": sim})
    res = run(sc)
    d, tr = res.design, res.trajectories["passive"]
    k0 = round(SETTLE_S / h)
    sensors = tuple(d.kalman.sensors)
    true_y = sensor_values(d.vehicle.system, tr, sensors)[k0:]
    rng = np.random.default_rng(22)
    offsets = np.array([0.3, -0.2, 0.5, -0.4, 0.01, -0.02])
    Y = true_y + offsets + np.asarray(d.kalman.noise_std) * rng.standard_normal(true_y.shape)
    Y[rng.random(Y.shape) < 0.01] = np.nan
    log = _as_log(Y, np.zeros((Y.shape[0], 2)), sensors, h, d.speed)
    m = log_model(d.vehicle, d.road, d.speed, h, sensors, d.kalman.noise_std)
    est = estimate(m, log)
    truth = np.column_stack([tr.x, tr.r])[k0:]
    return {"d": d, "model": m, "log": log, "est": est, "truth": truth, "offsets": offsets, "sensors": sensors,
            "road": tr.r[k0:, 0]}  # fmt: skip


def test_states_and_road_are_within_their_reported_std(drive: dict) -> None:  # type: ignore[type-arg]
    # the bound: RMS error / RMS reported std in [0.7, 1.4] for every design state, filtered and smoothed,
    # both directions (a filter claiming half or twice its std fails); from the second second on (the first samples'
    # std is the prior's, tens of times the steady one: one draw of it would dominate the RMS), and the RMS of the
    # normalised error over every sample
    est, truth = drive["est"], drive["truth"]
    k1 = round(1.0 / drive["log"].period)
    for j, name in enumerate(est.names[: drive["model"].n_design]):
        for mean, std in ((est.smoothed, est.smoothed_std), (est.filtered, est.filtered_std)):
            e = mean[:, j] - truth[:, j]
            ratio = np.sqrt(np.mean(e[k1:] ** 2)) / np.sqrt(np.mean(std[k1:, j] ** 2))
            assert 0.7 <= ratio <= 1.4, (name, ratio)
            assert 0.7 <= np.sqrt(np.mean((e / std[:, j]) ** 2)) <= 1.4, name
    # the smoother (using the rear axle's view of the road) is more accurate than the filter
    j = est.names.index("dzs")
    assert np.mean(est.smoothed_std[:, j]) < 0.5 * np.mean(est.filtered_std[:, j])


def test_offsets_are_estimated_within_three_std(drive: dict) -> None:  # type: ignore[type-arg]
    est = drive["est"]
    for s, true in zip(drive["sensors"], drive["offsets"], strict=True):
        j = est.names.index(f"offset_{s}")
        assert abs(est.smoothed[0, j] - true) <= 3.0 * est.smoothed_std[0, j], s
        assert np.ptp(est.smoothed[:, j]) <= 1e-9 * max(1.0, abs(true))  # a constant: the same at every sample


def test_the_model_check_passes_on_its_own_truth(drive: dict) -> None:  # type: ignore[type-arg]
    c = consistency(drive["est"], drive["sensors"])
    assert c["consistent"], c["reason"]
    assert all(abs(v - 1.0) < 0.05 for v in c["normalised_innovation_var"].values())


def test_smoothed_profile_gives_the_true_iri(drive: dict) -> None:  # type: ignore[type-arg]
    # the vehicle as a profilometer: the smoothed road's IRI within a few per cent of the true road's
    from ridelab.roads.profiles import RoadProfile
    from ridelab.roads.roughness import iri

    d, est = drive["d"], drive["est"]
    s = d.speed * drive["log"].t
    true = iri(RoadProfile(distance=s, height=drive["road"])).iri_m_per_km
    smoothed = iri(RoadProfile(distance=s, height=est.road[:, 0])).iri_m_per_km
    filtered = iri(RoadProfile(distance=s, height=est.filtered[:, est.names.index("qf")])).iri_m_per_km
    assert smoothed == pytest.approx(true, rel=0.03)
    # it is the smoother that gets there: the filtered road (no rear axle's view yet) falls short
    assert filtered < 0.9 * true, (filtered, true)


def test_road_level_is_within_its_interval(drive: dict) -> None:  # type: ignore[type-arg]
    full = drive["log"]
    log = dataclasses.replace(full, t=full.t[:4000], sensors={k: v[:4000] for k, v in full.sensors.items()},
                              forces=full.forces[:4000])  # fmt: skip
    m = drive["model"].at_level(1e-3)  # (the search does not start from the answer)
    lv = fit_road_level(m, log)
    true = drive["d"].road.gq_n0
    assert lv.ci95[0] <= true <= lv.ci95[1]
    assert lv.ci95[1] / lv.ci95[0] < 1.3  # 20 s of six sensors: a few per cent either way
    assert lv.iso_class == "E"


def test_the_whiteness_test_names_the_sensor_and_the_lag() -> None:
    # one sensor's noise made coloured (AR(1), a = 0.5: its innovations correlate at lag 1 by ~0.5 of their noise
    # share): the check names that sensor and lag 1
    sc = parse_scenario({"vehicle": {"model": "quarter"}})
    sensors = tuple(sc.kalman.sensors)
    m = log_model(sc.car(), sc.road.spec(), 30 / 3.6, 0.005, sensors, sc.kalman.resolved_noise_std())
    rng = np.random.default_rng(3)
    Y, U = _model_log(m, 4000, rng, missing=0.0)
    j = len(sensors) - 1
    e = np.sqrt(m.R[j]) * rng.standard_normal(Y.shape[0])
    ar = np.zeros_like(e)
    for k in range(1, e.size):
        ar[k] = 0.5 * ar[k - 1] + e[k]
    Y[:, j] += 3.0 * ar
    c = consistency(estimate(m, _as_log(Y, U, sensors, 0.005, 30 / 3.6)), sensors)
    assert not c["consistent"]
    assert c["whiteness_sensor"] == sensors[j] and c["whiteness_lag"] == 1
    assert f"not white on {sensors[j]} at lag 1" in c["reason"]


def test_the_road_levels_search_finds_a_known_maximum_with_its_curvature() -> None:
    # closed form: f = -1e4 u^2 + 300 u^3 (u = z + 5.5) has its maximum at z = -5.5 with f'' = -2e4 there; from
    # z = -6.9 (the tests' start 1e-3) the search ends within LEVEL_XATOL, its curvature within the cubic's change
    # over it, in a handful of evaluations
    from ridelab.recorded.estimation import LEVEL_XATOL, _maximise

    calls = []

    def f(z: float) -> float:
        calls.append(z)
        u = z + 5.5
        return -1e4 * u**2 + 300.0 * u**3

    z, value, curv = _maximise(f, -6.9, 0.5, np.log(1e-7), 0.0)
    assert abs(z + 5.5) <= LEVEL_XATOL
    assert curv == pytest.approx(-2e4, rel=1800 * LEVEL_XATOL / 2e4 + 1e-9)
    assert value == pytest.approx(f(z), abs=1.0) and len(calls) <= 12
    # not concave where it starts (a bump): uphill steps, then the maximum; a rising function: its bound
    z, _, curv = _maximise(lambda x: float(np.exp(-((x - 2.0) ** 2))), -2.0, 0.5, -10.0, 10.0)
    assert abs(z - 2.0) <= LEVEL_XATOL and curv == pytest.approx(-2.0, rel=0.01)
    z, _, _ = _maximise(lambda x: x, 0.0, 0.5, -3.0, 1.0)
    assert z == pytest.approx(1.0 - 0.05)
    # a start far from the maximum on the narrow stencil (a first tenth unlike the rest): the stencil widens
    calls.clear()
    z, _, _ = _maximise(f, -9.5, 0.05, np.log(1e-7), 0.0)
    assert abs(z + 5.5) <= LEVEL_XATOL and len(calls) <= 30


def test_another_vehicles_model_is_not_consistent(drive: dict) -> None:  # type: ignore[type-arg]
    # the same log estimated with a vehicle 30 % heavier with 30 % softer springs: the model check says NOT
    # consistent and names sensors whose innovations are too large
    d = drive["d"]
    other = parse_scenario({"vehicle": {"sprung_mass": 1.3 * d.params.sprung_mass,
                                        "spring_front": 0.7 * d.params.spring_front,
                                        "spring_rear": 0.7 * d.params.spring_rear}}).car()  # fmt: skip
    log = drive["log"]
    short = dataclasses.replace(log, t=log.t[:4000], sensors={k: v[:4000] for k, v in log.sensors.items()},
                                forces=log.forces[:4000])  # fmt: skip
    m = log_model(other, d.road, d.speed, log.period, drive["sensors"], d.kalman.noise_std)
    c = consistency(estimate(m, short), drive["sensors"])
    assert not c["consistent"]
    assert "innovations too large on" in c["reason"]


# --- the log reader ----------------------------------------------------------------------------------------------


def _csv(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_log_reader_grid_missing_cells_lost_rows_units(tmp_path: Path) -> None:
    rows = ["t,az_g,pot_mm"]
    for k in range(20):
        if k in (5, 6):  # two lost rows
            continue
        az = "" if k == 9 else f"{0.1 * k:.2f}"  # an empty cell
        rows.append(f"{0.01 * k:.2f},{az},{k}")
    f = _csv(tmp_path / "log.csv", "\n".join(rows) + "\n")
    log = read_log(str(f), ("body_acc", "susp_front"), ("force_front", "force_rear"), time="t",
                   columns={"body_acc": "az_g", "susp_front": "pot_mm"}, scale={"body_acc": 9.81, "susp_front": 1e-3},
                   speed_kmh=36.0)  # fmt: skip
    assert log.n == 20 and log.period == pytest.approx(0.01) and log.lost_rows == 2
    assert log.missing() == {"body_acc": 3, "susp_front": 2}
    assert log.sensors["susp_front"][7] == pytest.approx(7e-3)
    assert log.sensors["body_acc"][3] == pytest.approx(0.3 * 9.81)
    assert log.speed == pytest.approx(10.0) and log.speed_range is None  # (given, not logged)
    assert (log.forces == 0).all()  # (no force columns: passive)
    # a GPS speed at its own lower rate (empty cells between fixes): its median the model's, its range reported
    rows = ["t,az_g,v"] + [f"{0.01 * k:.2f},0.1,{'' if k % 5 else 36.0 + 0.1 * (k % 10 == 0)}" for k in range(20)]
    g = read_log(str(_csv(tmp_path / "gps.csv", "\n".join(rows) + "\n")), ("body_acc",), (), time="t",
                 columns={"body_acc": "az_g"}, speed_column="v")  # fmt: skip
    assert g.speed == pytest.approx(36.05 / 3.6) and g.speed_range is not None  # (the fixes 36.1, 36.0, 36.1, 36.0)
    assert g.speed_range[1] * 3.6 == pytest.approx(36.0) and g.speed_range[2] * 3.6 == pytest.approx(36.1)
    assert g.speed_range[0] * 3.6 == pytest.approx(36.05)


def test_a_varying_speed_is_read_and_what_the_delay_line_cannot_hold_is_a_one_line_error() -> None:
    from ridelab.recorded.varying_speed import step_speeds, varying_log_model

    log = read_log_text("time_s,body_acc,v\n0,1,30\n0.01,2,36\n0.02,2,40\n")
    assert log.varying_speed and log.speed_series is not None and log.speed_series[2] == pytest.approx(40 / 3.6)
    assert step_speeds(log) == pytest.approx(np.array([33.0, 38.0]) / 3.6)
    sc = parse_scenario({})
    # the half car's rear axle 3.8 m behind: at 5 Hz and 40 km/h a step covers 2.2 m (two of them beyond the axle)
    with pytest.raises(ScenarioError) as exc:
        varying_log_model(sc.car(), sc.road.spec(), 0.2, np.array([30.0, 40.0]) / 3.6, ("body_acc",), [0.05])
    assert exc.value.key == "log.speed" and "a wheelbase (3.8 m) longer than two samples' travel" in str(exc.value)
    with pytest.raises(ScenarioError) as exc:  # (standing throughout: no road to estimate)
        varying_log_model(sc.car(), sc.road.spec(), 0.01, np.zeros(5), ("body_acc",), [0.05])
    assert exc.value.key == "log.speed" and "a log in which the vehicle moves" in str(exc.value)


def read_log_text(text: str) -> Log:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        f = _csv(Path(tmp) / "log.csv", text)
        return read_log(str(f), ("body_acc",), ("force_front",), speed_column="v")


@pytest.mark.parametrize(
    ("text", "kwargs", "needle"),
    [
        ("", {}, "the file is empty"),
        ("time,body_acc\n0,1\n0.01,2\n", {}, "log.time = 'time_s': the time column"),
        ("time_s,body_acc\n0,1\n0.02,2\n0.01,3\n", {}, "a time that increases"),
        ("time_s,x\n0,1\n0.01,2\n", {}, "log.columns.body_acc = 'body_acc': a column of"),
        ("time_s,body_acc,v\n0,1,30\n0.01,2,30\n0.02,2,\n0.03,2,46\n", {"speed_column": "v", "speed_kmh": None},
         "log.csv:v = 46.0: a speed that changes by at most 50 % from one value to the next (sample 3 at 0.03 s"),
    ],
)  # fmt: skip
def test_log_reader_bad_input_names_the_key(tmp_path: Path, text: str, kwargs: dict, needle: str) -> None:  # type: ignore[type-arg]
    f = _csv(tmp_path / "log.csv", text)
    args = {"speed_kmh": 30.0, **kwargs}
    with pytest.raises(ScenarioError) as exc:
        read_log(str(f), ("body_acc",), ("force_front",), **args)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_scale_that_is_not_a_number_is_refused() -> None:
    with pytest.raises(ScenarioError, match=r"log\.scale\.body_acc = 'g'"):
        parse_scenario({"log": {"scale": {"body_acc": "g"}}})


# --- the command -------------------------------------------------------------------------------------------------


def _write_log(tmp_path: Path, drive: dict, n: int = 3000) -> Path:  # type: ignore[type-arg]
    """The fixture's log as a logger would write it (its own names, g and mm) and a scenario for it."""
    log = drive["log"]
    names = {"body_acc": ("az_cg_g", 9.80665), "pitch_acc": ("pitch_acc", 1.0),
             "wheel_acc_front": ("az_f_g", 9.80665), "wheel_acc_rear": ("az_r_g", 9.80665),
             "susp_front": ("pot_f_mm", 1e-3), "susp_rear": ("pot_r_mm", 1e-3)}  # fmt: skip
    cols = {names[s][0]: log.sensors[s][:n] / names[s][1] for s in drive["sensors"]}
    cols["pot_f_mm"][1000:1250] = np.nan  # a 2 s dropout of the front deflection sensor
    lost = set(range(2000, 2010))  # ten lost rows
    lines = ["t," + ",".join(cols)]
    for k in range(n):
        if k in lost:
            continue
        lines.append(f"{log.t[k]:.4f}," + ",".join("" if not np.isfinite(v[k]) else f"{v[k]:.7g}" for v in cols.values()))
    (tmp_path / "drive.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    columns = ", ".join(f'{s} = "{names[s][0]}"' for s in drive["sensors"])
    scale = ", ".join(f"{s} = {names[s][1]!r}" for s in drive["sensors"])
    toml = (f'[road]\ngq_n0 = "auto"\n[log]\nfile = "drive.csv"\ntime = "t"\ncolumns = {{ {columns} }}\n'
            f"scale = {{ {scale} }}\nspeed_kmh = 30.0\n")  # fmt: skip
    (tmp_path / "drive.toml").write_text(toml, encoding="utf-8")
    return tmp_path / "drive.toml"


def test_estimate_command_writes_spec_11(tmp_path: Path, drive: dict) -> None:  # type: ignore[type-arg]
    scenario = _write_log(tmp_path, drive)
    out = tmp_path / "out"
    res = runner.invoke(app, ["estimate", str(scenario), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0].startswith("CONSISTENT")  # the verdict first
    doc = json.loads((out / "estimate.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))
    conforms(doc, "estimate")
    assert doc["speed"] == {"mean_kmh": pytest.approx(30.0), "min_kmh": pytest.approx(30.0), "max_kmh": pytest.approx(30.0)}
    for key in ("sample_period_s", "n_samples", "missing", "speed_kmh", "road", "offsets", "consistency", "profile",
                "log_likelihood"):  # fmt: skip
        assert key in doc
    assert doc["sample_period_s"] == pytest.approx(0.008) and doc["n_samples"] == 3000 and doc["lost_rows"] == 10
    assert doc["missing"]["susp_front"] >= 260
    assert set(doc["road"]) >= {"gq_n0", "gq_n0_ci95", "iso_class"}
    assert set(doc["consistency"]) >= {"nis_mean", "nis_band95", "whiteness_max", "whiteness_bound",
                                       "normalised_innovation_var", "consistent", "reason"}  # fmt: skip
    assert set(doc["offsets"]["body_acc"]) == {"value", "std"}
    import pyarrow.parquet as pq

    cols = pq.read_table(out / "states.parquet").column_names
    assert cols[0] == "time_s"
    for s in ("zs", "phi", "qf", "qr"):
        assert {s, f"{s}_std", f"{s}_filtered", f"{s}_filtered_std"} <= set(cols)
    assert "ddzs" in cols
    header = (out / "road_profile.csv").read_text().splitlines()[0]
    assert header == "distance_m,height_m,height_std_m"
    for fig in ("fig_log_states.png", "fig_log_innovations.png", "fig_log_road.png"):
        assert (out / fig).stat().st_size > 10_000
    # the estimated profile is a profile ridelab road reads
    res2 = runner.invoke(app, ["road", str(out / "road_profile.csv"), "--out", str(tmp_path / "road"), "--no-figures"])
    assert res2.exit_code == 0, res2.output
    # and ridelab report makes a page of the estimate folder: the verdict, the sensors' table, the figures embedded
    page = tmp_path / "estimate.html"
    res3 = runner.invoke(app, ["report", str(out), "--out", str(page)])
    assert res3.exit_code == 0, res3.output
    html = page.read_text()
    assert 'id="verdict" class="good">CONSISTENT' in html
    assert html.count("data:image/png;base64,") == 4 and "wheel_acc_rear" in html
    assert "<script" not in html and "http" not in html.split("<body>")[1]


def test_estimate_command_bad_log_is_one_line(tmp_path: Path, drive: dict) -> None:  # type: ignore[type-arg]
    scenario = _write_log(tmp_path, drive, n=50)
    text = scenario.read_text().replace('az_cg_g"', 'acc_missing"')
    scenario.write_text(text)
    res = runner.invoke(app, ["estimate", str(scenario), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "log.columns.body_acc = 'acc_missing'" in lines[0] and "found:" in lines[0]
    assert not (tmp_path / "o").exists()


def test_estimate_command_on_several_logs_writes_a_summary(tmp_path: Path, drive: dict) -> None:  # type: ignore[type-arg]
    # --log repeated: a folder per log as one log's command writes it, the summary row of each (a log without the
    # scenario's columns reported with its one-line error, the others carry on) and the estimated profiles' segments
    import csv

    scenario = _write_log(tmp_path, drive, n=1500)
    bad = tmp_path / "other.csv"
    bad.write_text("t,x\n0,1\n0.008,2\n", encoding="utf-8")
    out = tmp_path / "many"
    res = runner.invoke(app, ["estimate", str(scenario), "--log", str(tmp_path / "drive.csv"), "--log", str(bad),
                              "--out", str(out), "--no-figures"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "2 logs (0 NOT consistent, 1 with an error" in res.output
    with (out / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    good, worse = rows
    doc = json.loads((out / "drive.csv" / "estimate.json").read_text())
    assert good["consistent"] == str(doc["consistency"]["consistent"]) and good["error"] == ""
    assert float(good["gq_n0_m3"]) == pytest.approx(doc["road"]["gq_n0"], rel=1e-8)
    assert float(good["gq_n0_ci95_low_m3"]) < float(good["gq_n0_m3"]) < float(good["gq_n0_ci95_high_m3"])
    assert float(good["offset_susp_front"]) == pytest.approx(doc["offsets"]["susp_front"]["value"], rel=1e-8)
    assert worse["file"] == str(bad) and "log.columns.body_acc" in worse["error"] and worse["gq_n0_m3"] == ""
    segs = (out / "segments.csv").read_text().splitlines()
    assert segs[0] == "file,start_m,end_m,iri_m_per_km,iri_right_m_per_km,mri_m_per_km" and len(segs) >= 2


def test_the_model_without_its_prior_has_the_same_transition() -> None:
    # prior=False skips the stationary Lyapunov solve (what needs only the transition and the sensors)
    sc = parse_scenario({})
    args = (sc.car(), sc.road.spec(), 30 / 3.6, 0.019, tuple(sc.kalman.sensors), sc.kalman.resolved_noise_std())
    full, bare = log_model(*args), log_model(*args, prior=False)
    for name in ("Fc", "cols", "core_rows", "src", "Q", "H", "R", "Gu", "Du"):
        assert np.array_equal(getattr(full, name), getattr(bare, name)), name
    nd = full.n_dynamic
    assert not bare.P0[:nd, :nd].any() and np.array_equal(bare.P0[nd:, nd:], full.P0[nd:, nd:])
    assert np.all(np.linalg.eigvalsh(full.P0[:nd, :nd]) > -1e-12 * np.abs(full.P0).max())  # (PSD)
