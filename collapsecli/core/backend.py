"""The shared execution back-end of chunked runs: embedded local worker processes, or a dask.distributed cluster.

Any long computation that splits into independent chunks (Monte Carlo trials, many-body ensembles) hands its
chunks to a back-end. The back-end knows nothing about the physics: it calls a module-level function on each
chunk spec, somewhere, and hands every result back to the calling process as soon as it is ready.

API (generic; the Monte Carlo module is one client)::

    from collapsecli.core.backend import open_backend

    with open_backend(workers=2) as backend:              # or open_backend(scheduler="tcp://host:8786")
        backend.map(function, specs, on_result)           # on_result(index, spec, result) in this process

- ``function`` is a **module-level** function (picklable by reference, importable on the workers) taking one
  spec and returning a small picklable result. It must be deterministic given its spec (carry the seed in the
  spec), so that a chunk that is re-run after a lost worker gives the same result.
- ``specs`` is an iterable of picklable specs, consumed lazily (a generator of a million chunks costs no
  memory). ``on_result(index, spec, result)`` is called in the calling process, one chunk at a time, in
  completion order (not spec order); ``index`` is the spec's position in ``specs``.
  Use it for progress, aggregation and checkpointing. An exception raised by ``on_result`` stops the map.
- At most ``max_in_flight`` chunks (default ``2 x workers``) are submitted but unfinished at any time, so memory
  does not grow with the number of chunks.
- A failing chunk raises :class:`RunError` naming the chunk and the worker's error. ``KeyboardInterrupt``
  (SIGINT; the CLI maps SIGTERM to it too) cancels outstanding chunks, stops local workers and propagates; every
  result already handed to ``on_result`` stays handed.

Back-ends:

- :class:`SerialBackend` (``workers=1``): runs the chunks in this process, one after the other.
- :class:`ThreadBackend` (``workers=N > 1, threads=True``): N threads of the calling process, for chunk functions
  whose work is in ``nogil`` kernels (``collapse probability``): nothing to start, import, load or pickle.
- :class:`LocalBackend` (``workers=N > 1``, the default with N = number of cores): a pool of worker processes
  started by a ``forkserver`` (safe with the threads of a progress bar), which preloads the modules named in
  ``preload`` once so each worker starts with the compiled kernels loaded. Workers ignore SIGINT (the calling
  process decides) and exit by themselves within a second if the calling process is killed.
- :class:`DaskBackend` (``scheduler="tcp://HOST:PORT"``): the same chunks as dask tasks on an existing
  ``dask.distributed`` cluster (workers need ``collapsecli`` installed). Tasks lost with a dead worker are
  re-run by the scheduler on the remaining workers. Before the client is built, a probe asks the address for
  its identity: an unreachable address, a silent listener, a server of another protocol (HTTP, ...) or a dask
  worker raise one :class:`RunError` within ``connect_timeout`` seconds (+1 s), with nothing on stderr (dask's
  loggers are kept at CRITICAL while the back-end is open, a failed client is closed at once and its
  ``__del__`` cannot print). A malformed address raises :class:`ParameterError` before any connection.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import math
import multiprocessing
import os
import signal
import threading
import time
import uuid
from typing import Callable, Iterable, Sequence

from collapsecli.core import interrupts
from collapsecli.core.errors import ParameterError, RunError

#: Default seconds to wait for a dask scheduler before giving up (connection attempts are retried until then).
DEFAULT_CONNECT_TIMEOUT = 10.0

#: Longest accepted --connect-timeout (an hour; a guard against typos such as 1e9).
MAX_CONNECT_TIMEOUT = 3600.0

#: Most local worker processes one run may ask for (a guard against typos such as --workers 1000000).
MAX_WORKERS = 1024

OnResult = Callable[[int, object, object], None]


def default_workers() -> int:
    """Number of cores this process may use (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _run_chunk_safely(function, spec):
    """Worker-side wrapper: the result, or the error text (so an unpicklable exception cannot hang the pool)."""
    try:
        return True, function(spec)
    except Exception as exc:  # reported to the caller as RunError with the chunk named
        return False, f"{type(exc).__name__}: {exc}"


#: Seconds to wait for a stopped worker to end, after SIGTERM and again after SIGKILL.
ABORT_JOIN_S = 5.0

#: Seconds between a local worker's checks that the process that started it is still alive.
PARENT_POLL_S = 0.5


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (a killed parent not yet reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def _watch_parent(pid: int) -> None:
    while _alive(pid):
        time.sleep(PARENT_POLL_S)
    os._exit(1)  # the caller was killed (e.g. SIGKILL): stop computing chunks nobody will collect


def _init_worker(parent: int) -> None:
    # Ctrl-C goes to the whole foreground process group; only the calling process decides what it means.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Workers are children of the forkserver, not of the caller, so they would outlive a killed caller; a
    # watchdog thread ends them (the kernels release the GIL, so it runs even during a chunk).
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="parent-watchdog").start()


class Backend:
    """Interface of the back-ends: ``map(function, specs, on_result)``, ``close()``, ``name``, ``workers``."""

    name = "backend"
    workers = 1

    def map(self, function, specs: Iterable, on_result: OnResult, *, max_in_flight: int | None = None) -> None:
        """Run ``function(spec)`` for every spec; ``on_result(index, spec, result)`` here as each one finishes."""
        raise NotImplementedError

    def describe(self) -> dict:
        """What to record in metadata: the back-end's name, worker count and address."""
        return {"backend": self.name, "workers": self.workers}

    def close(self) -> None:
        """Release workers / connections (idempotent)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class SerialBackend(Backend):
    """Runs every chunk in the calling process, in spec order."""

    name = "serial"
    workers = 1

    def map(self, function, specs, on_result, *, max_in_flight=None):
        for index, spec in enumerate(specs):
            ok, value = _run_chunk_safely(function, spec)
            if not ok:
                raise RunError(f"chunk {index} failed: {value}")
            on_result(index, spec, value)


class _PoolBackend(Backend):
    """A ``concurrent.futures`` executor of ``workers``: the bounded submit-and-collect loop shared by the local
    processes and the local threads (subclasses set ``self._executor`` and may override :meth:`_submit`,
    :meth:`_collect` and :meth:`_abort`)."""

    _executor = None

    def _submit(self, function, spec):
        return self._executor.submit(_run_chunk_safely, function, spec)

    def _collect(self, future, index):
        return future.result()

    def map(self, function, specs, on_result, *, max_in_flight=None):
        limit = max(1, int(max_in_flight or 2 * self.workers))
        pending: dict = {}
        queue = enumerate(specs)
        exhausted = False
        try:
            while not exhausted or pending:
                while not exhausted and len(pending) < limit:
                    item = next(queue, None)
                    if item is None:
                        exhausted = True
                        break
                    pending[self._submit(function, item[1])] = item
                if not pending:
                    break
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    index, spec = pending.pop(future)
                    ok, value = self._collect(future, index)
                    if not ok:
                        raise RunError(f"chunk {index} failed: {value}")
                    on_result(index, spec, value)
        except BaseException:
            self._abort()
            raise

    def _abort(self) -> None:
        """Cancel the queued chunks (running ones finish unreported)."""
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None

    def close(self):
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None


class ThreadBackend(_PoolBackend):
    """``workers`` threads of the calling process, for chunk functions whose work is in ``nogil`` kernels (the
    Monte Carlo trials and their compiled verification): no worker process to start, no module to import and no
    kernel to load per worker, nothing to pickle. Python parts of a chunk (the verdict rule, a rare mpmath climb)
    take turns on the GIL. On an interrupt the queued chunks are cancelled and map returns at once; a chunk
    already running finishes in its thread, unreported (a thread cannot be stopped from outside)."""

    name = "local"  # local workers, as LocalBackend's (the summary line and metadata say "local"); describe() adds
    # that they are threads

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._executor = cf.ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="collapse-chunk")

    def describe(self) -> dict:
        return {**super().describe(), "threads": True}


class LocalBackend(_PoolBackend):
    """A pool of ``workers`` local processes (forkserver start, SIGINT ignored in the workers)."""

    name = "local"

    def __init__(self, workers: int, preload: Sequence[str] = ()):
        self.workers = int(workers)
        context = multiprocessing.get_context("forkserver")
        # The forkserver imports these once; every worker forked from it starts with them (and their numba
        # kernels, loaded from the cache) already in memory.
        context.set_forkserver_preload(["collapsecli.core.backend", *preload])
        self._executor = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=context,
                                                initializer=_init_worker, initargs=(os.getpid(),))

    def _submit(self, function, spec):
        # A submit may start a worker (the first ones: seconds, with the forkserver's preload): an interrupt then
        # waits for the worker to be registered, so _abort can stop it.
        with interrupts.deferred():
            return super()._submit(function, spec)

    def _collect(self, future, index):
        try:
            return future.result()
        except cf.process.BrokenProcessPool as exc:
            raise RunError(f"a local worker process died while running chunk {index} ({exc})") from None

    def _abort(self) -> None:
        """Cancel queued chunks and stop the workers now (running chunks are lost; they were never reported)."""
        executor = self._executor
        if executor is None:
            return
        processes = list(getattr(executor, "_processes", {}).values())  # no public terminate before 3.14
        executor.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        for process in processes:
            with contextlib.suppress(Exception):
                process.join(timeout=ABORT_JOIN_S)
                if process.is_alive():  # SIGTERM not acted on in time: the interpreter's exit would wait for it
                    process.kill()
                    process.join(timeout=ABORT_JOIN_S)
        self._executor = None


class DaskBackend(Backend):
    """Chunks as tasks on an existing dask.distributed cluster at ``address`` (``tcp://HOST:PORT``)."""

    name = "dask"

    def __init__(self, address: str, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT):
        try:
            import distributed
        except ImportError:
            raise RunError("--scheduler needs dask.distributed: pip install 'collapsecli[distributed]'") from None
        _check_address(address, address)  # so that a ValueError below means a bad reply, not a bad address
        self.address = address
        self._client = None
        timeout = float(connect_timeout)
        # dask's loggers would print warnings and tracebacks to stderr; here every failure reaches the caller as
        # one RunError instead. Their levels are restored by close().
        self._saved_levels = _quiet_distributed_loggers()
        client = None
        try:
            # First make sure a dask scheduler answers there, within the timeout: distributed.Client's own
            # timeout covers the TCP connect only, so a silent listener would hang it, and a non-dask server
            # (e.g. HTTP) makes it read garbage frame lengths (MemoryError) and leave a half-built client behind.
            _probe_scheduler(address, timeout)
            client = _client_class(distributed)(address, timeout=timeout, set_as_default=False)
            client.start(timeout=timeout)
            threads = client.nthreads()
        except BaseException as exc:
            if client is not None:
                client.close_quietly()
            _restore_levels(self._saved_levels)
            if isinstance(exc, Exception) and not isinstance(exc, (RunError, ParameterError)):
                raise RunError(f"cannot connect to the dask scheduler at {address} within {timeout:g} s "
                               f"({_describe(exc)})") from None
            raise
        self._client = client
        self._distributed = distributed
        self.workers = max(1, sum(threads.values()))

    def describe(self) -> dict:
        return {"backend": self.name, "workers": self.workers, "scheduler": self.address}

    def map(self, function, specs, on_result, *, max_in_flight=None):
        distributed = self._distributed
        limit = max(1, int(max_in_flight or 2 * self.workers))
        run = uuid.uuid4().hex[:12]  # unique task keys: chunks of different runs never alias on the scheduler
        items = enumerate(specs)
        submitted: dict = {}
        queue = None

        def submit():
            item = next(items, None)
            if item is None:
                return None
            index, spec = item
            future = self._client.submit(_run_chunk_safely, function, spec, key=f"chunk-{run}-{index}", pure=False)
            submitted[future.key] = item
            return future

        try:
            first = [f for f in (submit() for _ in range(limit)) if f is not None]
            if not first:
                return
            queue = distributed.as_completed(first, loop=self._client.loop)
            for future in queue:
                index, spec = submitted.pop(future.key)
                try:
                    ok, value = future.result()
                except Exception as exc:  # e.g. KilledWorker after too many lost workers
                    raise RunError(f"chunk {index} failed on the dask cluster: {type(exc).__name__}: {exc}") from None
                finally:
                    future.release()
                if not ok:
                    raise RunError(f"chunk {index} failed: {value}")
                on_result(index, spec, value)
                future = submit()
                if future is not None:
                    queue.add(future)
        except BaseException:
            with contextlib.suppress(Exception):
                if queue is not None:
                    self._client.cancel(list(queue.futures))
            raise

    def close(self):
        if self._client is not None:
            self._client.close_quietly()
            self._client = None
            _restore_levels(self._saved_levels)


#: Seconds a failed or finished client may take to shut down before it is abandoned.
CLIENT_CLOSE_TIMEOUT = 5.0


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


#: Loggers of dask.distributed (and of the event loops under it) that print to stderr while a client runs.
_DASK_LOGGERS = ("distributed", "distributed.client", "distributed.comm", "distributed.core", "distributed.utils",
                 "distributed.batched", "tornado", "asyncio")


def _quiet_distributed_loggers() -> dict:
    """Raise dask's loggers to CRITICAL while a client is open (failures reach the caller as RunError instead of
    warnings and tracebacks on stderr); returns their previous levels for :func:`_restore_levels`.

    Only loggers at their default level (NOTSET, INFO or WARNING) are changed; one a user configured is kept.
    """
    import logging

    saved = {}
    for name in _DASK_LOGGERS:
        logger = logging.getLogger(name)
        if logger.level in (logging.NOTSET, logging.INFO, logging.WARNING):
            saved[name] = logger.level
            logger.setLevel(logging.CRITICAL)
    return saved


def _restore_levels(saved: dict) -> None:
    import logging

    for name, level in saved.items():
        logging.getLogger(name).setLevel(level)
    saved.clear()


def _probe_scheduler(address: str, timeout: float) -> None:
    """Raise :class:`RunError` unless a dask scheduler at ``address`` answers an identity request in ``timeout`` s.

    The probe runs in its own thread and event loop, so it is bounded even if a read blocks, and it works when
    the caller already runs an event loop. Connection refused, a silent listener, a server that speaks another
    protocol and a dask worker (not a scheduler) all give one clear RunError.
    """
    import asyncio

    from distributed.comm import connect

    outcome: list = []

    async def probe():
        comm = await connect(address, timeout=timeout)  # includes dask's comm handshake (a read)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def target():
        try:
            outcome.append((True, asyncio.run(asyncio.wait_for(probe(), timeout))))
        except BaseException as exc:  # everything is reported in the calling thread
            outcome.append((False, exc))

    thread = threading.Thread(target=target, daemon=True, name="dask-scheduler-probe")
    thread.start()
    thread.join(timeout + 1.0)  # asyncio.wait_for bounds the probe; the extra second is for loop shutdown
    if not outcome:
        raise RunError(f"no answer from a dask scheduler at {address} within {timeout:g} s "
                       "(something accepts connections there but does not reply)")
    ok, value = outcome[0]
    if not ok:
        if isinstance(value, (asyncio.TimeoutError, TimeoutError)):
            raise RunError(f"no answer from a dask scheduler at {address} within {timeout:g} s "
                           "(cannot reach the dask scheduler, or something there does not speak dask)")
        if isinstance(value, OSError):
            raise RunError(f"cannot reach the dask scheduler at {address} within {timeout:g} s ({_describe(value)})")
        raise RunError(f"the server at {address} is not a dask scheduler (its reply could not be read: "
                       f"{_describe(value)})")
    if not isinstance(value, dict) or value.get("type") != "Scheduler":
        kind = value.get("type") if isinstance(value, dict) else type(value).__name__
        raise RunError(f"the server at {address} is not a dask scheduler (it identifies as {kind!r})")


_CLIENT_CLASS = None


def _client_class(distributed):
    """A ``distributed.Client`` that connects only when :meth:`start` is called by us and closes quietly.

    ``Client.__init__`` connects at once; when that fails the half-built client's ``__del__`` later prints a
    traceback to stderr. Deferring the start gives us the object, so a failure can close it deterministically,
    and ``__del__`` never lets an exception escape.
    """
    global _CLIENT_CLASS
    if _CLIENT_CLASS is None:
        class QuietClient(distributed.Client):
            _defer_start = True

            def start(self, **kwargs):
                if self._defer_start:  # the call at the end of __init__
                    self._defer_start = False
                    return None
                return super().start(**kwargs)

            def close_quietly(self):
                with contextlib.suppress(BaseException):
                    self.close(timeout=CLIENT_CLOSE_TIMEOUT)
                if self.status != "closed":  # the close timed out: stop the client's event-loop thread anyway
                    with contextlib.suppress(BaseException):
                        self._loop_runner.stop()
                self.status = "closed"  # __del__ then has nothing left to do

            def __del__(self):
                with contextlib.suppress(BaseException):
                    super().__del__()

        _CLIENT_CLASS = QuietClient
    return _CLIENT_CLASS


def check_backend_options(workers: int | None = None, scheduler: str | None = None,
                          connect_timeout: float = DEFAULT_CONNECT_TIMEOUT) -> None:
    """Raise :class:`ParameterError` for options :func:`open_backend` would refuse (call it before any output)."""
    # The timeout is checked whether or not a scheduler is given: a bad value is a typo either way.
    try:
        ok = (not isinstance(connect_timeout, bool) and connect_timeout is not None
              and math.isfinite(float(connect_timeout)) and 0 < float(connect_timeout) <= MAX_CONNECT_TIMEOUT)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ParameterError("connect-timeout", connect_timeout,
                             f"a finite connect-timeout > 0 seconds, at most {MAX_CONNECT_TIMEOUT:g}")
    if scheduler is not None:
        text = str(scheduler).strip()
        if "://" not in text or not text.split("://", 1)[1]:
            raise ParameterError("scheduler", scheduler, "an address tcp://HOST:PORT")
        _check_address(scheduler, text)
        if workers is not None:  # the cluster's own workers run the chunks: a local count would be ignored
            raise ParameterError("workers", workers, "no --workers together with --scheduler (the cluster's "
                                 "workers run the chunks)")
        return
    if workers is None:
        return
    if isinstance(workers, bool) or not isinstance(workers, (int, float)) or int(workers) != workers \
            or not 1 <= workers <= MAX_WORKERS:
        raise ParameterError("workers", workers, f"an integer 1 <= workers <= {MAX_WORKERS}")


def _check_address(scheduler, text: str) -> None:
    """The address as dask.distributed parses it: a known scheme and, for network schemes, HOST:PORT."""
    try:
        from distributed.comm import registry
        from distributed.comm.addressing import parse_address, parse_host_port
    except ImportError:  # DaskBackend reports the missing package
        return
    try:
        scheme, location = parse_address(text, strict=True)
        registry.get_backend(scheme)
        _, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise ParameterError("scheduler", scheduler, "an address tcp://HOST:PORT", _describe(exc)) from None
    if not 0 < int(port) < 65536:
        raise ParameterError("scheduler", scheduler, "an address tcp://HOST:PORT", f"port {port} outside 1..65535")


def open_backend(workers: int | None = None, scheduler: str | None = None, *, preload: Sequence[str] = (),
                 connect_timeout: float = DEFAULT_CONNECT_TIMEOUT, threads: bool = False) -> Backend:
    """The back-end for a run: dask at ``scheduler`` if given, else ``workers`` local processes (``threads``:
    threads of this process, :class:`ThreadBackend`, for chunk functions that spend their time in nogil kernels).

    ``workers=None`` uses every core; ``workers=1`` runs in the calling process. ``preload``: modules the local
    worker processes import once at start (e.g. the module holding the chunk function's kernels).
    ``connect_timeout``: seconds to wait for the dask scheduler.
    """
    check_backend_options(workers, scheduler, connect_timeout)
    if scheduler is not None:
        return DaskBackend(str(scheduler).strip(), connect_timeout=float(connect_timeout))
    workers = default_workers() if workers is None else int(workers)
    if workers == 1:
        return SerialBackend()
    return ThreadBackend(workers) if threads else LocalBackend(workers, preload=preload)
