"""The one place that sets numba's JIT options and cache policy for every kernel.

- ``cache=True``: a second run loads the compiled machine code from ``__pycache__`` and compiles nothing.
- ``fastmath=False``: event-time code relies on ``inf`` ("no event") and on exact IEEE rounding.
- ``error_model="numpy"``: a division by zero gives ``inf``/``nan`` as in numpy instead of raising, so the
  kernels decide what a degenerate event means.
- ``nogil=True``: kernels can run in threads (dask workers) without holding the GIL.

With ``NUMBA_DISABLE_JIT=1`` the decorator returns the plain Python function, which the fast test subset
also runs against.

Compile notice: the first call of a kernel compiles it (seconds to tens of seconds; later processes load the
machine code from the cache). When that happens, one line says so on stderr (see :func:`_notice_wanted`): numba's
``numba:compile`` event fires only on a cache miss, so nothing is printed when everything comes from the cache.

Cache guard: numba keys a cached kernel on its own source file only, so a kernel that inlines a function of
another module (every engine calls ``collision.collision_time``) would keep stale machine code after that module
changes. On first import this module hashes all kernel sources and, when the hash differs from the one stamped
in the cache folder, deletes the package's cached machine code so that everything recompiles once.
"""

import atexit
import contextlib
import hashlib
import os
import sys
import tempfile
from pathlib import Path

import numba
from numba.core import event as numba_event

from collapsecli._files import atomic_write_text

_HERE = Path(__file__).resolve().parent


def _sources_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted(_HERE.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _cache_folder() -> Path:
    """Where numba caches this package's kernels: the folder numba itself picks (``__pycache__`` beside them; a
    user-wide folder when that is not writable, e.g. a system-wide install; or under ``NUMBA_CACHE_DIR``)."""
    source = str(_HERE / "collision.py")
    try:
        from numba.core import caching  # numba's own choice of locator (internal API, hence the fallback)

        impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl")
        for locator_class in impl._locator_classes:
            locator = locator_class.from_function(_cache_folder, source)
            if locator is None:
                continue
            try:
                locator.ensure_cache_path()
            except OSError:
                continue
            return Path(locator.get_cache_path())
    except (ImportError, AttributeError, TypeError):
        pass
    return _HERE / "__pycache__"


def guard_cache() -> None:
    """Drop cached kernels compiled from other sources than the present ones (see the module docstring)."""
    folder = _cache_folder()
    stamp = folder / "collapse-kernels.sha256"
    digest = _sources_digest()
    with contextlib.suppress(OSError):
        if stamp.read_text() == digest:
            return
    with contextlib.suppress(OSError):  # FileWriteError is an OSError: a read-only install keeps its cache as is
        for cached in list(folder.glob("*.nbi")) + list(folder.glob("*.nbc")):
            cached.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write_text(stamp, digest)  # the one atomic write of the project (collapsecli._files)


guard_cache()

#: The line printed when a kernel compiles (once per process group, see :func:`_first_in_group`).
COMPILE_NOTICE = ("collapse: compiling kernels, once per installation (later runs load them from the cache; "
                  "`collapse warmup` compiles them all) ...")
#: ``COLLAPSE_COMPILE_NOTICE``: ``1`` always print the notice, ``0`` never; unset: only when stderr is a terminal
#: (pipelines, test harnesses and ``2>file`` logs get no extra line).
NOTICE_ENV = "COLLAPSE_COMPILE_NOTICE"
def _notice_wanted() -> bool:
    setting = os.environ.get(NOTICE_ENV, "").strip()
    if setting in ("0", "1"):
        return setting == "1"
    try:
        return sys.stderr is not None and sys.stderr.isatty()
    except (OSError, ValueError):  # stderr closed
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. EPERM: it exists
        return True
    return True


def _remove_marker(marker: Path) -> None:
    with contextlib.suppress(OSError, ValueError):
        if int(marker.read_text()) == os.getpid():
            marker.unlink()


def _first_in_group() -> bool:
    """True unless another living process of this process group has already announced a compile.

    A command and its local worker processes share a process group; workers compiling the same kernel at the same
    time would otherwise print one line each. The marker, a file in the temporary folder, holds the pid of the
    process that printed; it counts while that process lives (worker processes end without running atexit)."""
    try:
        group = os.getpgid(0)
    except OSError:
        return True
    marker = Path(tempfile.gettempdir()) / f"collapse-compile-notice-{os.getuid()}-{group}"
    for _ in range(2):
        try:
            fd = os.open(marker, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            try:
                holder = int(marker.read_text())
            except ValueError:  # being written right now by its maker
                return False
            except OSError:  # removed meanwhile: try again
                continue
            if holder != os.getpid() and _alive(holder):
                return False
            with contextlib.suppress(OSError):
                marker.unlink()  # a finished process's leftover
            continue
        except OSError:
            return True
        with contextlib.suppress(OSError):
            os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        atexit.register(_remove_marker, marker)
        return True
    return True


class _CompileNotice(numba_event.Listener):
    """Prints :data:`COMPILE_NOTICE` at the start of the first compile in this process (a cache miss)."""

    def __init__(self):
        self.shown = False

    def on_start(self, event):
        if self.shown:
            return
        self.shown = True
        if _notice_wanted() and _first_in_group():
            with contextlib.suppress(OSError, ValueError, AttributeError):  # a closed stderr is no reason to fail
                sys.stderr.write(COMPILE_NOTICE + "\n")
                sys.stderr.flush()

    def on_end(self, event):
        pass


_notice = _CompileNotice()
numba_event.register("numba:compile", _notice)

#: ``_nrt``: numba's reference counting of arrays (NRT), set explicitly on every kernel. A kernel compiled from a
#: caller inherits the caller's setting unless it sets its own, and a dispatcher keeps the first version compiled for
#: a signature; with ``_nrt`` always given, a kernel is the same whoever compiles it first. Only a hot loop that
#: allocates nothing opts out (:data:`NO_REFCOUNT`).
JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy", "_nrt": True}
#: Overrides for a hot loop that allocates no array and returns none (numba refuses to compile an allocation without
#: NRT): no reference counting in its body. With NRT, every array bound to a new name - each array argument of an
#: ``inline="always"`` body, at every execution of it - costs an increment and a decrement, two calls with an atomic
#: add each, that LLVM's pruning removes only within simple blocks. The many-body main loop did ~20 of them per
#: collision (0.78x the engine of 23a69a6 with them, 1.0x without: ``benchmarks/bench_many_body_ab.py``). The
#: arrays it takes belong to its Python caller for the call's whole duration, so none can be freed meanwhile; the
#: kernels it calls keep their own counting (:data:`JIT_OPTIONS`).
NO_REFCOUNT = {"_nrt": False}


def kernel(function=None, **overrides):
    """Compile ``function`` with the project's JIT options (usable as ``@kernel`` or ``@kernel(inline="always")``)."""
    options = {**JIT_OPTIONS, **overrides}
    if function is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(function)


def jit_disabled() -> bool:
    """True when numba runs kernels as plain Python (``NUMBA_DISABLE_JIT=1``)."""
    return bool(numba.config.DISABLE_JIT)
