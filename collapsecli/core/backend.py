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
- :class:`LocalBackend` (``workers=N > 1``, the default with N = number of cores): a pool of worker processes
  started by a ``forkserver`` (safe with the threads of a progress bar), which preloads the modules named in
  ``preload`` once so each worker starts with the compiled kernels loaded. Workers ignore SIGINT (the calling
  process decides) and exit by themselves within a second if the calling process is killed.
- :class:`DaskBackend` (``scheduler="tcp://HOST:PORT"``): the same chunks as dask tasks on an existing
  ``dask.distributed`` cluster (workers need ``collapsecli`` installed). Tasks lost with a dead worker are
  re-run by the scheduler on the remaining workers. An unreachable scheduler raises :class:`RunError` within
  ``connect_timeout`` seconds.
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

from collapsecli.core.errors import ParameterError, RunError

#: Default seconds to wait for a dask scheduler before giving up (connection attempts are retried until then).
DEFAULT_CONNECT_TIMEOUT = 10.0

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


class LocalBackend(Backend):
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
                    future = self._executor.submit(_run_chunk_safely, function, item[1])
                    pending[future] = item
                if not pending:
                    break
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    index, spec = pending.pop(future)
                    try:
                        ok, value = future.result()
                    except cf.process.BrokenProcessPool as exc:
                        raise RunError(f"a local worker process died while running chunk {index} ({exc})") from None
                    if not ok:
                        raise RunError(f"chunk {index} failed: {value}")
                    on_result(index, spec, value)
        except BaseException:
            self._abort()
            raise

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
                process.join(timeout=5)
        self._executor = None

    def close(self):
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None


class DaskBackend(Backend):
    """Chunks as tasks on an existing dask.distributed cluster at ``address`` (``tcp://HOST:PORT``)."""

    name = "dask"

    def __init__(self, address: str, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT):
        try:
            import distributed
        except ImportError:
            raise RunError("--scheduler needs dask.distributed: pip install 'collapsecli[distributed]'") from None
        self.address = address
        try:
            self._client = distributed.Client(address, timeout=connect_timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise RunError(f"cannot reach the dask scheduler at {address} within {connect_timeout:g} s "
                           f"({type(exc).__name__}: {exc})") from None
        except ValueError as exc:  # malformed address
            raise ParameterError("scheduler", address, "an address tcp://HOST:PORT", str(exc)) from None
        self._distributed = distributed
        threads = self._client.nthreads()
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
            with contextlib.suppress(Exception):
                self._client.close(timeout=5)
            self._client = None


def check_backend_options(workers: int | None = None, scheduler: str | None = None,
                          connect_timeout: float = DEFAULT_CONNECT_TIMEOUT) -> None:
    """Raise :class:`ParameterError` for options :func:`open_backend` would refuse (call it before any output)."""
    if scheduler is not None:
        text = str(scheduler).strip()
        if "://" not in text or not text.split("://", 1)[1]:
            raise ParameterError("scheduler", scheduler, "an address tcp://HOST:PORT")
        try:
            ok = connect_timeout is not None and math.isfinite(float(connect_timeout)) and float(connect_timeout) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ParameterError("connect-timeout", connect_timeout, "a finite connect-timeout > 0 seconds")
        return
    if workers is None:
        return
    if isinstance(workers, bool) or not isinstance(workers, (int, float)) or int(workers) != workers \
            or not 1 <= workers <= MAX_WORKERS:
        raise ParameterError("workers", workers, f"an integer 1 <= workers <= {MAX_WORKERS}")


def open_backend(workers: int | None = None, scheduler: str | None = None, *, preload: Sequence[str] = (),
                 connect_timeout: float = DEFAULT_CONNECT_TIMEOUT) -> Backend:
    """The back-end for a run: dask at ``scheduler`` if given, else ``workers`` local processes.

    ``workers=None`` uses every core; ``workers=1`` runs in the calling process. ``preload``: modules the local
    worker processes import once at start (e.g. the module holding the chunk function's kernels).
    ``connect_timeout``: seconds to wait for the dask scheduler.
    """
    check_backend_options(workers, scheduler, connect_timeout)
    if scheduler is not None:
        return DaskBackend(str(scheduler).strip(), connect_timeout=float(connect_timeout))
    workers = default_workers() if workers is None else int(workers)
    return SerialBackend() if workers == 1 else LocalBackend(workers, preload=preload)
