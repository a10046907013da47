"""The one place that sets numba's JIT options and cache policy for every kernel.

- ``cache=True``: a second run loads the compiled machine code from ``__pycache__`` and compiles nothing.
- ``fastmath=False``: event-time code relies on ``inf`` ("no event") and on exact IEEE rounding.
- ``error_model="numpy"``: a division by zero gives ``inf``/``nan`` as in numpy instead of raising, so the
  kernels decide what a degenerate event means.
- ``nogil=True``: kernels can run in threads (dask workers) without holding the GIL.

With ``NUMBA_DISABLE_JIT=1`` the decorator returns the plain Python function, which the fast test subset
also runs against.

Cache guard: numba keys a cached kernel on its own source file only, so a kernel that inlines a function of
another module (every engine calls ``collision.collision_time``) would keep stale machine code after that module
changes. On first import this module hashes all kernel sources and, when the hash differs from the one stamped
in the cache folder, deletes the package's cached machine code so that everything recompiles once.
"""

import contextlib
import hashlib
import os
from pathlib import Path

import numba

_HERE = Path(__file__).resolve().parent


def _sources_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted(_HERE.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _cache_folder() -> Path:
    """Where numba caches this package's kernels (``__pycache__`` beside them, or under ``NUMBA_CACHE_DIR``)."""
    if numba.config.CACHE_DIR:
        return Path(numba.config.CACHE_DIR) / str(_HERE).lstrip(os.sep)
    return _HERE / "__pycache__"


def guard_cache() -> None:
    """Drop cached kernels compiled from other sources than the present ones (see the module docstring)."""
    folder = _cache_folder()
    stamp = folder / "collapse-kernels.sha256"
    digest = _sources_digest()
    with contextlib.suppress(OSError):
        if stamp.read_text() == digest:
            return
    with contextlib.suppress(OSError):
        for cached in list(folder.glob("*.nbi")) + list(folder.glob("*.nbc")):
            cached.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        tmp = stamp.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(digest)
        os.replace(tmp, stamp)


guard_cache()

JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def kernel(function=None, **overrides):
    """Compile ``function`` with the project's JIT options (usable as ``@kernel`` or ``@kernel(inline="always")``)."""
    options = {**JIT_OPTIONS, **overrides}
    if function is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(function)


def jit_disabled() -> bool:
    """True when numba runs kernels as plain Python (``NUMBA_DISABLE_JIT=1``)."""
    return bool(numba.config.DISABLE_JIT)
