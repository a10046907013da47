"""Shared test settings: hypothesis without deadlines (the first call of a kernel includes numba's compile)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("collapse", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("collapse")

#: Machine epsilon of float64 (2^-52).
EPS = float(np.finfo(float).eps)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)
