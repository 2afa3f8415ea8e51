"""The fast exact log filter (ridelab.recorded.lowrank, ridelab.recorded.steady) against the dense textbook
reference, and the model check's level measured with it (its own xdist group: its kernel compiles beside the log
estimator's, not after it)."""

from __future__ import annotations

import numpy as np
import pytest

from log_reference import as_log as _as_log
from log_reference import model_log as _model_log
from log_reference import reference_estimate
from ridelab.models.statespace import psd_factor
from ridelab.recorded.estimation import consistency, estimate, forward
from ridelab.recorded.model import log_model
from ridelab.scenario.files import parse_scenario

pytestmark = pytest.mark.xdist_group("log-fast-filter")  # (one process: one compile of the fast filter's kernel)


@pytest.mark.parametrize(("vehicle", "period", "forces", "dense_start"),
                         [("quarter", 0.005, True, False), ("half", 0.019, True, False), ("half", 0.021, False, False),
                          ("half", 0.019, True, True), ("full", 0.021, True, False)])  # fmt: skip
def test_fast_exact_filter_equals_the_dense_textbook_filter(vehicle: str, period: float, forces: bool,
                                                            dense_start: bool) -> None:  # fmt: skip
    # reference: tests/log_reference.py (the dense Joseph-form filter on the whole state, offsets included) against
    # ridelab.recorded.lowrank (the offsets apart, the steady covariance plus its low-rank deviation, scaled states):
    # the specification asks 1e-9 ("Exact, and fast"); a whole and a fractional delay, missing samples (5 %) and a lost
    # row; the deviation from the first sample, or the covariance dense for 304 samples (DENSE_START + 2 x 24) first;
    # the full car's two tracks on one isotropic surface (their shaping filters' states in the model)
    sc = parse_scenario({"vehicle": {"model": vehicle}})
    sensors = tuple(sc.kalman.sensors)
    m = log_model(sc.car(), sc.road.spec(), 30 / 3.6, period, sensors, sc.kalman.resolved_noise_std())
    Y, U = _model_log(m, 600 if dense_start else 300, np.random.default_rng(1), forces=forces)
    f_mean, f_var, _s_mean, _s_var, ll = reference_estimate(m, Y, U)
    fw = forward(m, _as_log(Y, U, sensors, period, 30 / 3.6), dense_start=dense_start)
    if dense_start:  # (the dense samples report the state's size; then the deviation's rank, below it)
        assert (fw.ranks[:304] == m.n_dynamic).all() and fw.ranks[304:].max() < m.n_dynamic
    assert fw.log_likelihood == pytest.approx(ll, rel=1e-9)
    assert np.abs(fw.filtered - f_mean).max() <= 1e-9 * np.abs(f_mean).max()
    assert np.abs(fw.filtered_var - f_var).max() <= 1e-9 * f_var.max()
    # the same innovations as the dense kernel's (the model check's input)
    est = estimate(m, _as_log(Y, U, sensors, period, 30 / 3.6))
    ok = np.isfinite(est.innovations)
    assert np.array_equal(ok, np.isfinite(fw.innovations)) and np.array_equal(fw.dof, est.dof)
    assert np.abs(fw.innovations[ok] - est.innovations[ok]).max() <= 1e-9 * np.abs(est.innovations[ok]).max()
    assert np.abs(fw.innovation_std[ok] - est.innovation_std[ok]).max() <= 1e-9 * est.innovation_std[ok].max()
    # invariant: the deviation from the steady covariance has at most as many columns as there are dynamic states
    # (after each compression) and none left once it has decayed on a complete stretch
    assert fw.ranks.max() <= m.n_dynamic + 2 * len(sensors)


def test_steady_prior_is_the_riccati_fixed_point() -> None:
    # closed form: P_bar = F (P_bar - P_bar H' S^-1 H P_bar) F' + Q, and the stationary prior lies above it
    from ridelab.recorded.steady import _dense_dynamics, steady_filter

    sc = parse_scenario({"vehicle": {"model": "half"}})
    sensors = tuple(sc.kalman.sensors)
    m = log_model(sc.car(), sc.road.spec(), 30 / 3.6, 0.01, sensors, sc.kalman.resolved_noise_std())
    st = steady_filter(m)
    F, Q = _dense_dynamics(m, st.scale)
    H = m.H[:, : m.n_dynamic] * st.scale[None, :]
    P = st.P_bar
    S = H @ P @ H.T + np.diag(m.R)
    P_next = F @ (P - P @ H.T @ np.linalg.solve(S, H @ P)) @ F.T + Q
    assert np.abs(P_next - P).max() <= 1e-12 * np.abs(P).max()
    assert st.residual <= 1e-12
    assert np.allclose(st.L0 @ st.L0.T, m.P0[: m.n_dynamic, : m.n_dynamic] / np.outer(st.scale, st.scale) - P, atol=1e-12)
    assert np.allclose(st.S_bar, S)


def test_the_model_check_says_not_consistent_at_its_level_on_logs_the_model_explains() -> None:
    # the verdict's false-alarm rate over 400 logs drawn from the estimator's own model (quarter car, 1 500 samples,
    # complete, no forces; drawn side by side): CHECK_LEVEL = 5 %, shared by three tests. Binomial(400, 0.05): mean 20, sd 4.4;
    # [8, 34] (2-8.5 %) holds a check at its level with probability 0.995; measured 20. The three tests at 5 % each,
    # as before, gave 54 on these logs (13.5 %: outside)
    from ridelab.recorded.estimation import CHECK_LEVEL

    sc = parse_scenario({"vehicle": {"model": "quarter"}})
    sensors = tuple(sc.kalman.sensors)
    m = log_model(sc.car(), sc.road.spec(), 30 / 3.6, 0.005, sensors, sc.kalman.resolved_noise_std())
    n_logs, n_steps = 400, 1500
    rng = np.random.default_rng(5000)
    F0, Fq = psd_factor(m.P0), psd_factor(m.Q)
    x = F0 @ rng.standard_normal((F0.shape[1], n_logs))  # (every log at once: a column each)
    Ys = np.empty((n_steps, len(sensors), n_logs))
    for k in range(n_steps):
        Ys[k] = m.H @ x + np.sqrt(m.R)[:, None] * rng.standard_normal((len(sensors), n_logs))
        x_next = x[m.src]
        x_next[m.core_rows] = m.Fc @ x[m.cols] + Fq @ rng.standard_normal((Fq.shape[1], n_logs))
        x = x_next
    U = np.zeros((n_steps, m.Gu.shape[1]))
    alarms = 0
    for i in range(n_logs):
        c = consistency(forward(m, _as_log(Ys[:, :, i], U, sensors, 0.005, 30 / 3.6), keep=False), sensors)
        assert c["levels"]["verdict"] == CHECK_LEVEL and c["levels"]["whiteness"] == pytest.approx(CHECK_LEVEL / 3)
        alarms += not c["consistent"]
    assert 8 <= alarms <= 34, alarms


def test_stationary_prior_solves_its_lyapunov_equation_in_every_states_own_units() -> None:
    # closed form: a scalar AR(1), x' = a x + w, var q / (1 - a^2); invariant: the log model's prior satisfies
    # X = F X F' + Q to rounding relative to each pair of states' own std (the residual / sqrt(X_ii X_jj)); solved as
    # it stands it left 1.9e-7 there at 10 ms (the states span 11 decades of variance), which moved the first
    # samples' log-likelihood terms by 1e-4 for a 1e-9 change of a spring (measured)
    from ridelab.recorded.model import balanced_stationary_covariance
    from ridelab.recorded.steady import _dense_dynamics

    a, q = 0.9, 2.0
    assert balanced_stationary_covariance(np.array([[a]]), np.array([[q]]))[0, 0] == pytest.approx(q / (1 - a * a), rel=1e-14)
    sc = parse_scenario({"vehicle": {"model": "half"}})
    m = log_model(sc.car(), sc.road.spec(), 30 / 3.6, 0.01, tuple(sc.kalman.sensors), sc.kalman.resolved_noise_std())
    nd = m.n_dynamic
    F, Q = _dense_dynamics(m, np.ones(nd))
    X = m.P0[:nd, :nd]
    d = np.sqrt(np.diag(X))
    assert np.abs((F @ X @ F.T + Q - X) / np.outer(d, d)).max() <= 1e-13
    assert np.diag(X).max() / np.diag(X).min() > 1e10  # (the decades the balancing is for)
