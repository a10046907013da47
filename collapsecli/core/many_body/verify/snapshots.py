"""Engine copies at fixed collision counts (the float64 re-run starts from them) and the wall-time deadline of the run
(--max-wall), which aborts a verification, never decides it.

Part of :mod:`collapsecli.core.many_body.verify` (see its docstring for the method).
"""

from __future__ import annotations

import math
import time as _time
import numpy as np

from typing import Optional
from collapsecli.core.many_body.engine import ENGINE_ARRAYS, Checkpoint, Engine
from collapsecli.core.many_body.verify.constants import SNAPSHOT_PER_DISK, MIN_SNAPSHOT_INTERVAL, TWO_COPIES_MAX_N


def engine_copy(engine: Engine) -> Checkpoint:
    """The engine's full state as an in-memory :class:`Checkpoint` (arrays copied): :meth:`Engine.restore` of it
    continues the same collisions bit for bit."""
    arrays = {name: np.array(getattr(engine, name), copy=True) for name in ENGINE_ARRAYS}
    return Checkpoint(engine.params, arrays, engine.box, {}, 0.0, [], 0.0, engine.tc, None)


def snapshot_interval(n: int) -> int:
    """Collisions between two engine copies of an ``n``-disk run: SNAPSHOT_PER_DISK collisions per disk, at least
    MIN_SNAPSHOT_INTERVAL."""
    return max(MIN_SNAPSHOT_INTERVAL, int(math.ceil(SNAPSHOT_PER_DISK * n / 2.0)))


class SnapshotKeeper:
    """The two newest engine copies, taken at the collision counts ``k * interval`` (one copy above
    TWO_COPIES_MAX_N disks: a copy is ~190 bytes per disk, over a third of the engine's memory budget per disk).

    The driver ends its chunks at :attr:`next_due` and calls :meth:`offer` before each chunk: a copy is taken when
    the engine's collision count has reached :attr:`next_due` (the first offer is always taken). Copies therefore
    sit at the same collisions whatever the machine's speed or load. :meth:`source` is the older copy (the newer
    one only while there is no older): at least one whole interval before the chunk in which a trigger fires, so
    before its cascade went below EXTRACT_GAP.
    """

    def __init__(self, n: int = 0, interval: Optional[int] = None):
        self.keep = 2 if n <= TWO_COPIES_MAX_N else 1
        self.interval = int(snapshot_interval(n) if interval is None else interval)
        self.copies: list = []
        self.next_due = 0

    def offer(self, engine: Engine) -> None:
        c = engine.collisions
        if self.copies and c < self.next_due:
            return
        self.copies = (self.copies + [engine_copy(engine)])[-self.keep:]
        self.next_due = (c // self.interval + 1) * self.interval

    def source(self) -> Optional[Checkpoint]:
        return self.copies[0] if self.copies else None


class VerificationStopped(Exception):
    """The run's wall-time deadline passed during a verification: the trigger stays undecided and the run stops
    at its wall-time cap (never a verdict of its own)."""


def check_deadline(deadline: Optional[float]) -> None:
    """:class:`VerificationStopped` if the wall-clock ``deadline`` (``time.perf_counter()`` seconds) has passed."""
    if deadline is not None and _time.perf_counter() > deadline:
        raise VerificationStopped("the run's --max-wall passed during a verification")
