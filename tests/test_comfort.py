"""ISO 2631-1 weighting, comfort metrics, road holding."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from ridelab.models.halfcar import SPECIAL_VEHICLE, vehicle
from ridelab.simulation.comfort import comfort_class, comfort_from_rms, comfort_from_signals, weighted_signal, weighting
from ridelab.simulation.metrics import road_holding, working_space, worst_dlc

# ISO 2631-1:1997 Table 3, principal weighting Wk (factor x 1000), one-third octave bands
WK_TABLE = {
    0.5: 418, 0.63: 459, 0.8: 477, 1.0: 482, 1.25: 484, 1.6: 494, 2.0: 531, 2.5: 631, 3.15: 804, 4.0: 967,
    5.0: 1039, 6.3: 1054, 8.0: 1036, 10.0: 988, 12.5: 902, 16.0: 768, 20.0: 636, 25.0: 513, 31.5: 405, 40.0: 314,
    50.0: 246, 63.0: 186, 80.0: 132,
}  # fmt: skip


def test_wk_matches_the_standard_table_within_2pct() -> None:
    f = np.array(list(WK_TABLE))
    got = np.abs(weighting("Wk", f))
    assert np.allclose(got, np.array(list(WK_TABLE.values())) / 1000, rtol=0.02)
    # the spot values
    assert abs(weighting("Wk", 1.0)) == pytest.approx(0.482, rel=0.02)
    assert abs(weighting("Wk", 6.3)) == pytest.approx(1.054, rel=0.02)
    assert abs(weighting("Wk", 16.0)) == pytest.approx(0.768, rel=0.02)


def test_we_is_velocity_proportional_above_its_corner() -> None:
    # We: a-v transition at f3 = f4 = 1 Hz: between 5 and 20 Hz |We| ~ (1 Hz)/f
    f = np.array([5.0, 8.0, 12.5, 20.0])
    assert np.allclose(np.abs(weighting("We", f)) * f, 1.0, rtol=0.03)
    # band limits: strong attenuation far outside 0.4-100 Hz
    assert abs(weighting("We", 0.04)) < 0.02 and abs(weighting("Wk", 1000.0)) < 0.02


def test_weighting_rejects_unknown_names_and_handles_dc() -> None:
    with pytest.raises(ValueError, match="unknown weighting"):
        weighting("Wz", 1.0)
    assert weighting("Wk", np.array([0.0]))[0] == 0


def test_weighted_sine_and_vdv_closed_form() -> None:
    dt, T, f0, A = 1e-3, 40.0, 6.3, 2.0
    t = np.arange(int(T / dt)) * dt
    x = A * np.sin(2 * np.pi * f0 * t)
    y = weighted_signal(x, dt, "Wk")
    mid = slice(5000, -5000)  # away from the record ends
    assert np.sqrt(np.mean(y[mid] ** 2)) == pytest.approx(abs(weighting("Wk", f0)) * A / np.sqrt(2), rel=1e-3)
    c = comfort_from_signals(x, dt, pitch=np.zeros_like(x))
    a = abs(weighting("Wk", f0)) * A
    # VDV of a sine: (int a^4 sin^4)^(1/4) = a (3T/8)^(1/4); crest factor sqrt(2)
    assert c.vdv == pytest.approx(a * (3 * T / 8) ** 0.25, rel=5e-3)
    # crest factor of a sine is sqrt(2); the record's ends (filter start-up) add a little
    assert c.crest_factor is not None and np.sqrt(2) - 0.01 < c.crest_factor < np.sqrt(2) + 0.07
    assert c.a_w_pitch == 0 and c.a_v == pytest.approx(c.a_w)


def test_comfort_classes_annex_c() -> None:
    assert comfort_class(0.2) == "not uncomfortable"
    assert comfort_class(0.4) == "a little uncomfortable"
    assert comfort_class(0.55) == "fairly uncomfortable"
    assert comfort_class(0.9) == "uncomfortable"
    assert comfort_class(1.5) == "very uncomfortable"
    assert comfort_class(2.1) == "extremely uncomfortable"
    g = comfort_from_rms(1.0, 0.5, 81.0)
    assert g.vdv == pytest.approx((3 * 81.0) ** 0.25) and g.crest_factor is None
    assert g.a_v == pytest.approx(np.hypot(1.0, 0.4 * 0.5))


def test_road_holding_closed_form() -> None:
    p = SPECIAL_VEHICLE
    car = vehicle(p)
    Ff, Fr = (c.static_load for c in car.corners)
    assert Ff + Fr == pytest.approx((p.sprung_mass + p.unsprung_mass_front + p.unsprung_mass_rear) * 9.80665)
    rh = road_holding(car.corners, {"tyre_front": 0.01, "tyre_rear": 0.02})
    assert rh["dlc_front"] == pytest.approx(p.tyre_front * 0.01 / Ff)
    assert rh["lift_off_probability_rear"] == pytest.approx(norm.cdf(-Fr / (p.tyre_rear * 0.02)))
    assert rh["static_load_front"] == Ff and worst_dlc(car.corners, {"tyre_front": 0.01, "tyre_rear": 0.02}) == max(
        rh["dlc_front"], rh["dlc_rear"]
    )
    ws = working_space(car.corners, {"susp_front": 0.02, "susp_rear": 0.01}, {"susp_front": 0.07, "susp_rear": 0.05})
    assert ws == {"three_sigma_front": 0.06, "three_sigma_rear": 0.03, "peak_front": 0.07, "peak_rear": 0.05}


def test_lift_off_probability_is_the_normal_tail() -> None:
    # reference: scipy.stats.norm.cdf (ridelab uses erfc, sparing the scipy.stats import)
    from scipy.stats import norm

    from ridelab.simulation.metrics import _normal_cdf

    for x in (-6.0, -3.0, -1.2, 0.0, 0.7, 2.5):
        assert _normal_cdf(x) == pytest.approx(float(norm.cdf(x)), rel=1e-13, abs=1e-300)


def test_welch_psd_equals_scipy_signal_welch() -> None:
    # reference: scipy.signal.welch (Hann, nperseg, noverlap = nperseg // 2, density, one-sided, no detrending),
    # even and odd segment lengths, a record shorter than one segment, a signal with a mean
    import scipy.signal as ss

    from ridelab.simulation.metrics import welch_psd

    rng = np.random.default_rng(0)
    for n, dt, seg in ((55000, 1e-3, 8.0), (1001, 0.01, 2.55), (999, 0.01, 20.0)):
        x = rng.standard_normal(n).cumsum() * 0.01 + 1.0
        f, P = welch_psd(x, dt, seg)
        f_ref, P_ref = ss.welch(x, fs=1 / dt, nperseg=min(n, round(seg / dt)), detrend=False)
        assert np.allclose(f, f_ref, rtol=1e-12)
        assert np.allclose(P, P_ref, rtol=1e-10, atol=1e-12 * P_ref.max())
