"""Identification's exact stage (docs/how-to/identification.md): the free keys by the exact time-domain likelihood of
the logs as they are, gaps included, from the frequency-domain fit's estimate.

The likelihood is the prediction-error decomposition of the fast exact filter (`ridelab.recorded.estimation.forward`,
the offsets integrated out with their prior):

```text
l(z) = sum_logs sum_k l_k(z),   l_k = log p(y_k | y_0..k-1) = -1/2 (nu_k' S_k^-1 nu_k + log det 2 pi S_k)
```

in `z = log theta`. The terms are the log-densities of independent innovations, so their scores
`s_k = d l_k / d z` are a martingale difference sequence and their outer product `B = sum_k s_k s_k'` estimates the
Fisher information (E. K. Berndt, B. H. Hall, R. E. Hall, J. A. Hausman, "Estimation and inference in nonlinear
structural models", Ann. Econ. Soc. Meas. 3(4), 1974). The search takes BHHH steps `z <- z + B^-1 g` (`g = sum_k
s_k`; each term's score by a forward difference of `SCORE_STEP` standard errors in each key: `n_keys + 1` passes per
log) until
the likelihood left to gain, `g' B^-1 g / 2`, is below `DECREMENT_TOL`; a step that lowers the likelihood is halved.
At the estimate the standard errors come from the observed information `-d^2 l / dz dz'` (forward second
differences of `HESSIAN_STEP` standard errors on the points `z`, `z + d e_i`, `z + 2 d e_i`, `z + d (e_i + e_j)`).

Why after the frequency-domain fit and not instead of it: a pass of the filter costs what the whole spectral search
costs (`benchmarks/bench_identify.py`), and from the spectral estimate two or three steps reach the maximum. Why at
all, on a complete log too: the debiased Whittle likelihood uses the even bins of tapered segments and drops the
offsets' frequency; measured on the paper's half car (60 s at 50 Hz) its std is 1.2-1.9x the exact likelihood's
(docs/how-to/identification.md), and with scattered gaps 5-10x.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ridelab.models.statespace import Array
from ridelab.recorded.logs import Log
from ridelab.recorded.model import log_model
from ridelab.scenario.schema import Scenario

__all__ = [
    "ExactFit",
    "exact_fit",
    "log_likelihood_terms",
]

#: The forward difference of each term's score, in standard errors of its key (the latest estimate of them): its bias
#: moves a step by half of it, the likelihood's rounding (~1e-4 absolute, from the stationary prior's at the log's
#: start; measured) by `1e-4 / SCORE_STEP` of a standard error.
SCORE_STEP = 0.01
#: The second differences of the observed information, in standard errors of each key.
HESSIAN_STEP = 0.3
#: The differences' steps stay within these [log theta].
STEP_BOUNDS = (1e-7, 1e-2)
#: Convergence: `g' B^-1 g` (twice the likelihood still to gain) below this.
DECREMENT_TOL = 1e-2
#: BHHH steps at most; halvings of a step that lowers the likelihood at most.
MAX_STEPS = 6
MAX_HALVINGS = 4
#: The largest change of any `log theta` in one step.
MAX_LOG_STEP = 0.2


@dataclass(frozen=True)
class ExactFit:
    """The exact stage's estimate (module docstring).

    Parameters
    ----------
    z : array, shape (n_keys,)
        The estimate, `log theta` [log SI].
    information : array, shape (n_keys, n_keys)
        The observed information `-d^2 l / dz dz'` there.
    log_likelihood : float
        There.
    steps : int
        BHHH steps taken.
    converged : bool
        Whether the search met `DECREMENT_TOL`.
    message : str
        The search's closing message.
    n_samples : int
        The logs' samples.
    """

    z: Array
    information: Array
    log_likelihood: float
    steps: int
    converged: bool
    message: str
    n_samples: int


ScenarioOf = Callable[[Array], Scenario]


def log_likelihood_terms(sc: Scenario, logs: Sequence[Log]) -> Array:
    """Each sample's log-likelihood term `l_k` of every log under `sc`, the logs one after the other.

    Parameters
    ----------
    sc : Scenario
        The vehicle, road and sensors.
    logs : sequence of Log
        The logs (the sensors `[kalman] sensors`).

    Returns
    -------
    array, shape (sum of the logs' samples,)
        `log p(y_k | y_0..k-1)` (0 on a lost row).
    """
    from ridelab.recorded.estimation import forward

    car = sc.car()
    sensors = tuple(sc.kalman.sensors)
    noise = sc.kalman.resolved_noise_std()
    out = []
    for lg in logs:
        m = log_model(car, sc.road.spec(), lg.speed, lg.period, sensors, noise, coherence=sc.road.coherence)
        out.append(forward(m, lg, keep=False).terms)
    return np.concatenate(out)


def _terms_at(scenario_of: ScenarioOf, logs: Sequence[Log], points: Sequence[Array]) -> list[Array]:
    """`log_likelihood_terms` at each point (side by side, `ridelab.parallel.in_pool`)."""
    from ridelab.parallel import in_pool

    return in_pool([lambda z=z: log_likelihood_terms(scenario_of(z), logs) for z in points])


def _steps(se: Array, share: float) -> Array:
    """`share` of the standard errors `se` within `STEP_BOUNDS` [log theta]."""
    return np.clip(share * se, *STEP_BOUNDS)


def _scores(scenario_of: ScenarioOf, logs: Sequence[Log], z: Array, se: Array) -> tuple[float, Array, Array]:
    """The log-likelihood, its gradient `g` and the scores' outer product `B` at `z` (module docstring), each key's
    difference `SCORE_STEP` of its standard error `se`."""
    h = _steps(se, SCORE_STEP)
    runs = _terms_at(scenario_of, logs, [z, *(z + np.diag(h))])
    base = runs[0]
    s = np.column_stack([(r - base) / hi for r, hi in zip(runs[1:], h, strict=True)])  # (n_samples, n_keys)
    return float(base.sum()), s.sum(axis=0), s.T @ s


def _se(B: Array) -> Array:
    """The standard errors of the information `B`."""
    return np.sqrt(np.abs(np.diag(np.linalg.inv(B))))


def _observed(scenario_of: ScenarioOf, logs: Sequence[Log], z: Array, l0: float, se: Array) -> Array:
    """The observed information at `z` (where the log-likelihood is `l0`) by the second differences of the module
    docstring (`2 n + n (n - 1) / 2` passes), each key's step `HESSIAN_STEP` of its standard error `se`."""
    n, d = z.size, _steps(se, HESSIAN_STEP)
    e = np.diag(d)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    points = [*(z + e[i] for i in range(n)), *(z + 2 * e[i] for i in range(n)), *(z + e[i] + e[j] for i, j in pairs)]
    ll = np.array([float(r.sum()) for r in _terms_at(scenario_of, logs, points)])
    l1, l2 = ll[:n], ll[n : 2 * n]
    H = np.diag((l2 - 2 * l1 + l0) / d**2)
    for (i, j), lij in zip(pairs, ll[2 * n :], strict=True):
        H[i, j] = H[j, i] = (lij - l1[i] - l1[j] + l0) / (d[i] * d[j])
    return -H


def exact_fit(scenario_of: ScenarioOf, logs: Sequence[Log], z0: Array, se0: Array, lo: Array, hi: Array,
              progress: Callable[[int, float], None] | None = None, done: int = 0) -> ExactFit:  # fmt: skip
    """The maximum of the exact likelihood of `logs` from `z0` within `[lo, hi]` (the module docstring's search).

    Parameters
    ----------
    scenario_of : callable
        The scenario at `z` (`log theta` of the free keys).
    logs : sequence of Log
        The logs as they are (NaN where missing).
    z0 : array, shape (n_keys,)
        The start (the frequency-domain estimate).
    se0 : array, shape (n_keys,)
        Standard errors of `z` to scale the first differences by (the frequency-domain ones; then the scores').
    lo : array, shape (n_keys,)
        The lower bounds of `z`.
    hi : array, shape (n_keys,)
        The upper bounds of `z`.
    progress : callable or None
        Called with `(iteration, log-likelihood)` after every step, the iterations counted from `done`.
    done : int
        The iterations before (the frequency-domain search's).

    Returns
    -------
    ExactFit
        The estimate and its observed information.
    """
    z = np.clip(np.asarray(z0, dtype=float), lo, hi)
    ll, g, B = _scores(scenario_of, logs, z, se0)
    steps, converged, message = 0, False, f"the step limit ({MAX_STEPS}) reached"
    while steps < MAX_STEPS:
        step = np.linalg.solve(B, g)
        if float(g @ step) < DECREMENT_TOL:
            converged, message = True, f"converged (the likelihood left to gain below {DECREMENT_TOL / 2:g})"
            break
        big = np.abs(step).max()
        if big > MAX_LOG_STEP:
            step *= MAX_LOG_STEP / big
        for _ in range(MAX_HALVINGS + 1):
            z_new = np.clip(z + step, lo, hi)
            ll_new, g_new, B_new = _scores(scenario_of, logs, z_new, _se(B))
            if ll_new > ll:
                break
            step = step / 2
        else:
            message = "no step raised the likelihood (a rough or flat likelihood near the estimate)"
            break
        z, ll, g, B = z_new, ll_new, g_new, B_new
        steps += 1
        if progress is not None:
            progress(done + steps, ll)
    info = _observed(scenario_of, logs, z, ll, _se(B))
    try:
        np.linalg.cholesky(info)
    except np.linalg.LinAlgError:
        converged, info = False, B
        message += "; the observed information is not positive definite there (not a maximum): the scores' outer product used"
    return ExactFit(z=z, information=info, log_likelihood=ll, steps=steps, converged=converged, message=message,
                    n_samples=sum(lg.n for lg in logs))  # fmt: skip
