"""The generic execution back-end (collapsecli.core.backend): serial and local worker processes.

Chunk functions here are stdlib functions (math.factorial, time.sleep): they pickle by reference and exist in
every worker without importing the test module. The dask back-end is tested in test_dask.py.
"""

import math
import time

import pytest

from collapsecli.core import backend as be
from collapsecli.core.errors import ParameterError, RunError


@pytest.fixture(scope="module")
def local():
    with be.open_backend(workers=2) as backend:
        yield backend


def _collect(backend, function, specs, **kw):
    seen = {}

    def on_result(index, spec, result):
        assert index not in seen
        seen[index] = (spec, result)

    backend.map(function, specs, on_result, **kw)
    return seen


def test_open_backend_picks_the_engine():
    assert isinstance(be.open_backend(workers=1), be.SerialBackend)
    with be.open_backend(workers=2) as backend:
        assert isinstance(backend, be.LocalBackend) and backend.describe() == {"backend": "local", "workers": 2}
    assert be.default_workers() >= 1


@pytest.mark.parametrize("workers", [0, -1, 1.5, be.MAX_WORKERS + 1, True])
def test_bad_worker_counts_name_the_option(workers):
    with pytest.raises(ParameterError) as info:
        be.open_backend(workers=workers)
    assert info.value.name == "workers"


@pytest.mark.parametrize("address", ["127.0.0.1:8786", "tcp://", ""])
def test_malformed_scheduler_addresses_name_the_option(address):
    with pytest.raises(ParameterError) as info:
        be.open_backend(scheduler=address)
    assert info.value.name == "scheduler"


def test_serial_and_local_give_every_result_once_with_its_spec(local):
    specs = list(range(25))
    serial = _collect(be.SerialBackend(), math.factorial, specs)
    parallel = _collect(local, math.factorial, iter(specs))  # any iterable, consumed lazily
    expected = {k: (k, math.factorial(k)) for k in specs}
    assert serial == expected and parallel == expected


def test_specs_are_consumed_lazily_with_bounded_work_in_flight(local):
    pulled = []

    def specs():
        for k in range(40):
            pulled.append(k)
            yield k

    def on_result(index, spec, result):
        # at most max_in_flight specs are pulled but not yet reported
        assert len(pulled) - on_result.count <= 3
        on_result.count += 1

    on_result.count = 0
    local.map(math.factorial, specs(), on_result, max_in_flight=3)
    assert on_result.count == 40


@pytest.mark.parametrize("make", [be.SerialBackend, lambda: be.open_backend(workers=2)], ids=["serial", "local"])
def test_a_failing_chunk_raises_run_error_naming_it(make):
    with make() as backend:
        with pytest.raises(RunError, match=r"chunk 2 failed: ValueError"):
            backend.map(math.factorial, [1, 2, -3, 4], lambda *a: None)


def test_interrupt_stops_local_workers_without_waiting_for_running_chunks():
    """KeyboardInterrupt (raised by the caller's callback here, by SIGINT in real use) cancels queued chunks and
    terminates workers busy with 30-second chunks: the map returns at once, not after 30 s."""
    backend = be.open_backend(workers=2)
    started = time.perf_counter()

    def on_result(index, spec, result):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        backend.map(time.sleep, [0.0, 30.0, 30.0, 30.0], on_result)
    assert time.perf_counter() - started < 10.0
    backend.close()  # idempotent after an abort
