"""The generic execution back-end (collapsecli.core.backend): serial, local worker processes and local threads.

Chunk functions here are stdlib functions (math.factorial, time.sleep): they pickle by reference and exist in
every worker without importing the test module. The dask back-end is tested in test_dask.py.
"""

import contextlib
import gc
import logging
import math
import socket
import threading
import time

import pytest

from collapsecli.core import backend as be
from collapsecli.core.errors import ParameterError, RunError


@pytest.fixture(scope="module", params=["processes", "threads"])
def local(request):
    with be.open_backend(workers=2, threads=request.param == "threads") as backend:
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
    with be.open_backend(workers=2, threads=True) as backend:
        assert isinstance(backend, be.ThreadBackend) and backend.describe() == {"backend": "local", "workers": 2,
                                                                       "threads": True}
    assert isinstance(be.open_backend(workers=1, threads=True), be.SerialBackend)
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


@pytest.mark.parametrize("address", ["tcp://host:notaport", "xyz://host:1", "tcp://host:70000", "tcp://host",
                                     "tcp://[::1"])
def test_addresses_dask_cannot_parse_are_refused_before_any_connection(address):
    pytest.importorskip("distributed")
    started = time.monotonic()
    with pytest.raises(ParameterError) as info:
        be.check_backend_options(scheduler=address)
    assert info.value.name == "scheduler" and time.monotonic() - started < 5.0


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


@pytest.mark.parametrize("make", [be.SerialBackend, lambda: be.open_backend(workers=2),
                                  lambda: be.open_backend(workers=2, threads=True)], ids=["serial", "local", "threads"])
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


def test_interrupt_returns_from_local_threads_without_waiting_for_running_chunks():
    """With threads the running chunks cannot be stopped, but the map still returns at once (queued chunks are
    cancelled, running ones finish unreported)."""
    backend = be.open_backend(workers=2, threads=True)
    started = time.perf_counter()

    def on_result(index, spec, result):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        backend.map(time.sleep, [0.0, 3.0, 3.0, 30.0], on_result)
    assert time.perf_counter() - started < 2.5  # not after the 3-second chunks, nor the queued 30-second one
    backend.close()


@pytest.mark.parametrize("timeout", [-1, 0, float("nan"), float("inf"), "abc", None, be.MAX_CONNECT_TIMEOUT * 2])
def test_bad_connect_timeouts_are_refused_with_or_without_a_scheduler(timeout):
    for scheduler in (None, "tcp://127.0.0.1:1"):
        with pytest.raises(ParameterError) as info:
            be.check_backend_options(workers=1, scheduler=scheduler, connect_timeout=timeout)
        assert info.value.name == "connect-timeout" and "> 0" in info.value.allowed


#: --connect-timeout of the fake-server tests (s) and the bound on the whole failure: the probe is bounded by the
#: timeout, plus one second for its event loop to shut down, plus slack for a loaded machine.
FAKE_TIMEOUT = 1.0
FAKE_BOUND = FAKE_TIMEOUT + 1.0 + 3.0


@contextlib.contextmanager
def _fake_server(reply):
    """A port that accepts TCP connections and then stays silent (``reply=None``) or sends ``reply`` bytes."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.1)
    stop, accepted = threading.Event(), []

    def serve():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            accepted.append(conn)
            if reply is not None:
                conn.sendall(reply)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(5)
        for conn in accepted:
            conn.close()
        server.close()


@pytest.mark.parametrize("reply, needle", [
    (None, "no answer from a dask scheduler"),
    (b"HTTP/1.0 200 OK\r\nContent-Length: 6\r\n\r\nhello\n", "is not a dask scheduler"),
    (b"\xff" * 64, "is not a dask scheduler"),
], ids=["silent listener", "http server", "binary garbage"])
def test_a_server_that_is_not_a_dask_scheduler_fails_quietly_in_bounded_time(reply, needle, capfd):
    """Reachable but not dask: one RunError within the timeout, and nothing on stderr (no logger output, no
    traceback from a half-built distributed.Client's __del__, even after garbage collection)."""
    pytest.importorskip("distributed")
    level_before = logging.getLogger("distributed").level
    with _fake_server(reply) as address:
        started = time.monotonic()
        with pytest.raises(RunError, match=needle) as info:
            be.open_backend(scheduler=address, connect_timeout=FAKE_TIMEOUT)
        elapsed = time.monotonic() - started
    assert address in str(info.value) and "\n" not in str(info.value)
    assert elapsed < FAKE_BOUND, f"took {elapsed:.1f} s"
    del info
    gc.collect()
    assert capfd.readouterr().err == ""
    assert logging.getLogger("distributed").level == level_before  # the loggers are handed back as they were


def test_workers_and_scheduler_together_are_refused():
    from collapsecli.core.backend import check_backend_options
    from collapsecli.core.errors import ParameterError

    with pytest.raises(ParameterError) as info:
        check_backend_options(workers=2, scheduler="tcp://127.0.0.1:8786")
    assert info.value.name == "workers"
