"""The one place that sets numba's JIT options and cache policy for every kernel.

- ``cache=True``: a second run loads the compiled machine code from ``__pycache__`` and compiles nothing.
- ``fastmath=False``: event-time code relies on ``inf`` ("no event") and on exact IEEE rounding.
- ``error_model="numpy"``: a division by zero gives ``inf``/``nan`` as in numpy instead of raising, so the
  kernels decide what a degenerate event means.
- ``nogil=True``: kernels can run in threads (dask workers) without holding the GIL.

With ``NUMBA_DISABLE_JIT=1`` the decorator returns the plain Python function, which the fast test subset
also runs against.
"""

import numba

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
