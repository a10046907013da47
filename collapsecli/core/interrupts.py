"""Steps that an interrupt must not cut in two: the first SIGINT/SIGTERM is deferred to the end of the step.

Starting a local worker process is such a step. The calling process asks the forkserver for a child and waits for
its pid (the first time also for the forkserver's preload, 1-3 s). A KeyboardInterrupt raised inside that wait
leaves a child that the pool never registered. Nothing then stops it, and it dies later, printing a
multiprocessing traceback on the user's terminal. It may also never die: the interpreter's exit then waits for it
(``multiprocessing`` joins its children at exit).

:func:`deferred` marks such a step. The signal handler of the CLI (:mod:`collapsecli.cli.signals`) asks
:func:`defer_interrupt` whether to raise now. Inside a deferred step it records the interrupt as pending, and the
step raises the KeyboardInterrupt when it ends, where the caller's clean-up handles it like any other. Without
that handler (library use), Python's default SIGINT handler raises at once, as before.
"""

from __future__ import annotations

import contextlib

_depth = [0]
_pending = [False]


def defer_interrupt() -> bool:
    """Called by the signal handler: True (and the interrupt noted as pending) if a deferred step is running."""
    if _depth[0]:
        _pending[0] = True
        return True
    return False


@contextlib.contextmanager
def deferred():
    """Run the body whole; an interrupt that arrives meanwhile is raised as KeyboardInterrupt when it ends."""
    _depth[0] += 1
    try:
        yield
    finally:
        _depth[0] -= 1
        due = _pending[0] and not _depth[0]
        if due:  # cleared also when the body raised: that exception goes on, the interrupt is not raised twice
            _pending[0] = False
    if due:
        raise KeyboardInterrupt


def reset() -> None:
    """Forget a pending interrupt (the CLI calls this when it installs its handler for a new command)."""
    _pending[0] = False
