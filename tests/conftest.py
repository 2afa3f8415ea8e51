"""Shared fixtures: the paper's design, built once per session."""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from ridelab.control.scenario import Design, design
from ridelab.scenario.files import builtin, parse_scenario
from ridelab.scenario.schema import Scenario

# the library as the command line runs it: one BLAS thread per process (ridelab.single_blas_thread), so in-process,
# forked and Dask runs compare like with like (multi-threaded OpenBLAS rounds differently from one thread)
_ONE_BLAS_THREAD = threadpool_limits(limits=1)


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return builtin()


@pytest.fixture(scope="session")
def paper_design(paper: Scenario) -> Design:
    return design(paper)


@pytest.fixture(scope="session")
def car_design() -> Design:
    return design(parse_scenario({"vehicle": {"preset": "passenger-car"}, "road": {"iso_class": "C", "speed_kmh": 72.0}}))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)
