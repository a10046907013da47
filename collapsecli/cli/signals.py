"""SIGINT and SIGTERM, handled once for every command (installed by :func:`collapsecli.cli.app.main`).

- The first signal (SIGINT or SIGTERM alike) raises KeyboardInterrupt in the main thread; every core stops cleanly on it and keeps what it has
  finished (status ``interrupted``); the command then writes its outputs.
- While outputs are written (:func:`holding`), signals are counted, not raised: raised in the middle of writing, or
  of importing a compiled module for a figure, one would cut the outputs short or leave a half-initialised extension.
  The command then finishes writing, records status ``interrupted`` and exits 130.
- Either way the run ends with the same one line, ``collapse: error: interrupted (SIGINT)`` (or SIGTERM), printed
  by :mod:`collapsecli.cli.app` even with ``--quiet``.
- Inside a step of the core that must not be cut in two (starting a worker process,
  :func:`collapsecli.core.interrupts.deferred`) the first signal is raised when the step ends.
- A third signal aborts at once (exit 130; atomic writes still leave no torn file, at most a hidden temporary one).

Signals are counted so that a failure they cause (local workers killed by the terminal's Ctrl-C) is reported as the
interruption it is (exit 130), not as an error of the run.
"""

from __future__ import annotations

import contextlib
import os
import signal

from collapsecli.core import interrupts

NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}

#: Signals received during the current command.
received: list[int] = []
_hold = [0]


def on_signal(signum, frame):
    received.append(signum)
    if len(received) >= 3:
        with contextlib.suppress(OSError):
            os.write(2, b"collapse: error: interrupted three times: aborted\n")
        os._exit(130)
    if len(received) == 1 and not _hold[0] and not interrupts.defer_interrupt():
        raise KeyboardInterrupt


@contextlib.contextmanager
def installed():
    """Install :func:`on_signal` for SIGINT and SIGTERM for the duration of a command (main thread only)."""
    received.clear()
    _hold[0] = 0
    interrupts.reset()
    previous = {}
    for signum in NAMES:
        with contextlib.suppress(ValueError):  # not the main thread (embedded use): leave signals alone
            previous[signum] = signal.signal(signum, on_signal)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def holding():
    """Count signals without raising them (while outputs are written); :func:`interrupted` tells afterwards."""
    _hold[0] += 1
    try:
        yield
    finally:
        _hold[0] -= 1


def interrupted() -> bool:
    """True if a signal arrived during the current command."""
    return bool(received)


def describe() -> str:
    """``'SIGINT'``, ``'SIGTERM, SIGINT'``, ...: the signals received, in order."""
    return ", ".join(NAMES.get(s, str(s)) for s in received)
