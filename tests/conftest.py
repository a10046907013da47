"""Shared test settings: hypothesis without deadlines (the first call of a kernel includes numba's compile), and the
``kernels`` marker that picks the tests of the NUMBA_DISABLE_JIT=1 pass."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("collapse", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("collapse")

#: Machine epsilon of float64 (2^-52).
EPS = float(np.finfo(float).eps)

#: Test modules that run the numba kernels in the test process (each kernel against its twin, the engines, the
#: collision rules). Their tests get the ``kernels`` marker; the NUMBA_DISABLE_JIT=1 pass (``make test-nojit``) runs
#: only those, so that it executes the kernels' source as plain Python (what numba accepts and Python does not,
#: or the reverse, and coverage inside the kernels). Every other module runs no kernel of its own in the test
#: process (CLI subprocesses, option parsing, files, layering, docs) or only core code that is the same with and
#: without the JIT (test_stability_linear: numpy twin against mpmath): the compiled pass already runs them, and
#: running them again as Python repeats the same work at ~10-100x the cost.
KERNEL_MODULES = frozenset({
    "test_collision", "test_collision3d", "test_collision_time", "test_double_double", "test_event_queue",
    "test_many_body3d", "test_many_body3d_physics", "test_many_body3d_verify",
    "test_jit_cache", "test_ladder", "test_linear_recursion", "test_many_body", "test_many_body_box",
    "test_many_body_floor", "test_many_body_physics", "test_many_body_verify", "test_monte_carlo", "test_monte_carlo3d",
    "test_random_streams", "test_region",
    "test_stability_engines", "test_tc", "test_tc_structure", "test_three_body", "test_three_body_dd",
    "test_three_body_precision", "test_three_body_td", "test_three_body3d", "test_tradeoff", "test_triple_double",
    "test_verify",
})
TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        if Path(str(item.fspath)).resolve().parent == TESTS and Path(str(item.fspath)).stem in KERNEL_MODULES:
            item.add_marker(pytest.mark.kernels)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)
