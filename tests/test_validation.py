"""Estimator validation: NEES/NIS bands, whiteness, and that the check can fail."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from ridelab.control.scenario import Design
from ridelab.simulation.validation import chi2_band, design_model_consistency, evaluate, scaled_filter


def test_chi2_band_closed_form() -> None:
    lo, hi = chi2_band(10, 20)
    assert lo == pytest.approx(chi2.ppf(0.025, 200) / 20) and hi == pytest.approx(chi2.ppf(0.975, 200) / 20)
    assert lo < 10 < hi


def test_evaluate_on_synthetic_white_gaussian_errors() -> None:
    # errors drawn from N(0, P) and white unit innovations: everything must pass
    rng = np.random.default_rng(0)
    P = np.array([[2.0, 0.3], [0.3, 0.5]])
    S = np.eye(3)
    e = rng.multivariate_normal(np.zeros(2), P, size=(4000, 30)).transpose(0, 2, 1)  # (steps, states, runs)
    nu = rng.standard_normal((4000, 3, 30))
    c = evaluate(e, nu, P, S, "synthetic")
    assert c.nees_ok and c.nis_ok and c.white and c.consistent
    assert c.nees_mean == pytest.approx(2.0, abs=0.05) and c.nis_mean == pytest.approx(3.0, abs=0.05)
    assert 85 < c.nees_inside_pct <= 100
    # a coloured innovation sequence fails whiteness
    coloured = nu + 0.5 * np.roll(nu, 1, axis=0)
    assert not evaluate(e, coloured, P, S * 1.25, "coloured").white


def test_nominal_filter_is_consistent_on_its_design_model(paper_design: Design) -> None:
    kf = paper_design.kalman
    c = design_model_consistency(kf, kf, paper_design.lqr.K, 20, 8000, np.random.default_rng(11))
    assert c.nees_ok and c.nis_ok and c.white, c.as_dict()
    # per-state RMS vs predicted std with a derived bound: test_estimation.py (long run)


@pytest.mark.parametrize("q_scale", [10.0, 0.1])
def test_mistuned_filter_leaves_the_nees_band(paper_design: Design, q_scale: float) -> None:
    kf = paper_design.kalman
    bad = scaled_filter(kf, q_scale=q_scale)
    c = design_model_consistency(kf, bad, paper_design.lqr.K, 20, 8000, np.random.default_rng(12))
    assert not c.nees_ok
    assert (c.nees_mean < c.nees_band[0]) if q_scale > 1 else (c.nees_mean > c.nees_band[1])
    assert not c.consistent


def test_held_road_model_is_the_zoh_truth(paper_design: Design) -> None:
    from ridelab.control.kalman import discretise
    from ridelab.models.statespace import zoh

    d = paper_design
    disc = discretise(d.model, 1e-3, "held")
    Phi, G = zoh(d.system.A, d.system.B, 1e-3)
    assert np.allclose(disc.Ad[:8, :8], Phi) and np.allclose(disc.Ad[:8, 8:], G[:, 2:]) and np.allclose(disc.Bd[:8], G[:, :2])
    phi = np.exp(-d.road.rate(d.speed) * 1e-3)
    assert np.allclose(disc.Ad[8:, 8:], phi * np.eye(2))
    assert np.allclose(disc.Qd[:8], 0) and disc.Qd[8, 8] == pytest.approx(d.road.variance * (1 - phi**2), rel=1e-9)


def test_plant_check_passes_on_the_continuous_truth_and_detects_the_held_one() -> None:
    """docs/explanation/method.md#truth-plant (revised): on the continuous-road truth the default (Van Loan) filter is consistent;
    on a truth that holds the road its innovations are coloured (the check fails), and a filter built
    for the held road passes there: the check tells the two worlds apart, it is not tuned.

    NEES and NIS must lie in their bands. Whiteness: the design model's independent rear road (the
    plant's is the front one delayed) leaves a small slow mismatch, so on the plant the family-wise
    95% whiteness bound is exceeded more often than 5% of seeds (measured at this size, 20 runs x 10 s,
    seeds 0-9: at most 1.07x the bound; at 10 runs x 8 s, 12 seeds: up to 1.46x). The matched filters
    must stay within 1.5x, the mismatched one is coloured far beyond (> 5x).
    """
    from ridelab.control.scenario import design
    from ridelab.scenario.files import parse_scenario
    from ridelab.simulation.checks import run_validation

    results = {}
    for truth, model in (("continuous", "continuous"), ("held", "continuous"), ("held", "held")):
        d = design(parse_scenario({
            "kalman": {"road_model": model}, "plant": {"road_input": truth}, "validation": {"runs": 20, "duration": 10.0},
            "simulation": {"controllers": ["passive", "lqg"]},
        }))  # fmt: skip
        results[truth, model] = run_validation(d, d.controllers["lqg"], np.random.default_rng(3))["plant"]
    for matched in (("continuous", "continuous"), ("held", "held")):
        c = results[matched]
        assert c.nees_ok and c.nis_ok and c.whiteness_max < 1.5 * c.whiteness_bound_family, c.as_dict()
    mismatch = results["held", "continuous"]
    assert not mismatch.white
    assert mismatch.whiteness_max > 5 * mismatch.whiteness_bound_family
