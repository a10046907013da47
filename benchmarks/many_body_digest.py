"""Digest of the many-body engine's complete state after fixed runs: a change that must keep the engine bit for bit
(e.g. a compile-time refactoring of ``collapsecli/kernels/many_body.py``) must print the same lines before and after.

Run:  PYTHONPATH=. .venv/bin/python benchmarks/many_body_digest.py

Each scenario runs an :class:`~collapsecli.core.many_body.Engine` in chunks and hashes (SHA-256) every array of its
state (rows, spins, clocks, counters, queue keys, ring buffers) and the status of every chunk. The scenarios cover
both queues, smooth and rotating disks, the TC model, velocity rescaling, re-origins forced by the resolution guard
(strongly inelastic cascades with the separation criterion off) and a stop by the criterion.
"""

from __future__ import annotations

import hashlib

import numpy as np

from collapsecli.core import many_body as mb
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.params import CollisionParams

#: (name, n, r, eta, queue, TC contact time, threshold, chunks x collisions per chunk)
SCENARIOS = (
    ("rotating calendar", 256, 0.7, 0.3, "calendar", 0.0, 1e-12, (8, 2500)),
    ("rotating heap", 256, 0.7, 0.3, "heap", 0.0, 1e-12, (8, 2500)),
    ("smooth calendar", 256, 0.8, 1.0, "calendar", 0.0, 1e-12, (8, 2500)),
    ("smooth heap", 200, 0.8, 1.0, "heap", 0.0, 1e-12, (8, 2500)),
    ("rotating TC", 256, 0.5, -0.5, "calendar", 1e-3, 1e-12, (8, 2500)),
    ("collapse r=0.2", 64, 0.2, 0.3, "calendar", 0.0, 1e-12, (10, 1000)),
    ("cascade r=0.1, criterion off", 64, 0.1, 0.3, "heap", 0.0, -np.inf, (10, 2000)),
    ("cascade smooth r=0.1, criterion off", 64, 0.1, 1.0, "calendar", 0.0, -np.inf, (10, 2000)),
)
STATE = ("P", "Q", "w", "tlast", "lastp", "dkey", "head", "counters", "clock", "ev_coll", "ev_time", "ev_i", "ev_j",
         "ev_gap", "ev_own", "ev_un", "ev_tc")


def digest(name, n, r, eta, queue, tc, threshold, chunks) -> str:
    params = CollisionParams(r, eta)
    state = mb.initial_state(n, 0.3, seed=7, rotating=params.rotating)
    eng = mb.Engine(state, params, ring=500, tc=TCModel(tc), queue=queue)
    h = hashlib.sha256()
    statuses = []
    count, size = chunks
    for _ in range(count):
        status = eng.run_chunk(size, 100 * size + 10 * n, threshold)
        statuses.append(status)
        if status not in (0,):
            break
    for field in STATE:
        h.update(np.ascontiguousarray(getattr(eng, field)).tobytes())
    h.update(repr(statuses).encode())
    return f"{name:38s} collisions {int(eng.counters[0]):7d} reorigins {int(eng.counters[4]):5d} " \
           f"statuses {statuses} {h.hexdigest()[:16]}"


if __name__ == "__main__":
    for scenario in SCENARIOS:
        print(digest(*scenario), flush=True)
