"""Interleaved A/B benchmark of the many-body engine between source trees (e.g. before and after a kernel change).

Run:  .venv/bin/python benchmarks/bench_many_body_ab.py TREE_A TREE_B [...] [--rounds 15] [--n 1024]
                                                          [--queue calendar|heap|both]

Each tree (a folder holding a ``collapsecli`` package) gets one long-lived worker process with its own numba cache
folder (so trees never share machine code; :mod:`abtrees`); the workers build the same scenes, warm up (compiling if
their cache is cold: excluded from the timing), then run one timed chunk each in turn, round after round, so that
all trees see the same machine load. Both scenes conserve energy (r = 1, eta = +1 and -1: smooth and rough disks),
so their rate is stationary and every round compares the trees on the same kind of state. ``--queue`` picks the
event queue (a tree older than the queue choice runs its only queue, the heap, under every label). Printed: per tree
and scene the median collisions per CPU second and per wall second (:mod:`abtrees`), the ratio of medians to the first
tree and the round-by-round ratios' median (robust to slow drifts of a shared machine's load); with ``--queue
both`` also heap / calendar per tree and scene (median of the per-round ratios).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import abtrees  # noqa: E402

#: The worker: argv n, collisions per timed chunk, queues (comma-separated). Scene names "smooth|rough <queue>".
WORKER = r"""
import inspect, json, sys
from collapsecli.core import many_body as mb
from collapsecli.core.params import CollisionParams
n, collisions, queues = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3].split(",")
has_queue = "queue" in inspect.signature(mb.Engine).parameters
scenes = {}
for queue in queues:
    for name, r, eta in (("smooth", 1.0, 1.0), ("rough", 1.0, -1.0)):
        params = CollisionParams(r, eta)
        kw = {"queue": queue} if has_queue else {}
        eng = mb.Engine(mb.initial_state(n, 0.22, seed=1, rotating=params.rotating), params, rescale=True, **kw)
        eng.run_chunk(max(1000, 2 * n), 10 ** 12, 1e-300)  # compile or load; relax the random start
        scenes[f"{name} {queue}"] = eng
print(json.dumps(list(scenes)), flush=True)
def piece(eng):
    eng.run_chunk(collisions, 10 ** 12, 1e-300)
    return collisions
for line in sys.stdin:
    with_times(lambda: piece(scenes[line.strip()]))
"""


def engine_measures(trees: list[str], n: int, collisions: int, queues: list[str]) -> tuple[dict, list]:
    """Workers of every tree and ``{scene: measure(tree)}`` for :func:`abtrees.interleave`; also the workers (to
    close)."""
    workers = {tree: abtrees.Worker(tree, WORKER, n, collisions, ",".join(queues)) for tree in trees}
    scenes = workers[trees[0]].scenes
    measures = {f"N={n} {scene}": (lambda tree, scene=scene: workers[tree].time(scene)) for scene in scenes}
    return measures, list(workers.values())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("trees", nargs="+")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--collisions", type=int, default=400_000)
    ap.add_argument("--queue", choices=("calendar", "heap", "both"), default="calendar")
    args = ap.parse_args()
    queues = ["calendar", "heap"] if args.queue == "both" else [args.queue]
    measures, workers = engine_measures(args.trees, args.n, args.collisions, queues)
    rates = abtrees.interleave(measures, args.trees, args.rounds)
    for w in workers:
        w.close()
    for clock in abtrees.CLOCKS:
        print(f"N = {args.n}, {args.collisions} collisions per timed chunk, {args.rounds} interleaved rounds "
              f"(collisions per {clock} second)")
        abtrees.report(rates, list(measures), args.trees, unit="coll/s", clock=clock)
        if len(queues) == 2:
            print_queue_ratios(rates, args.n, args.trees, clock)


def print_queue_ratios(rates: dict, n: int, trees: list[str], clock: str) -> None:
    """Per tree and scene: heap / calendar, the median of the per-round ratios (both ran in the same round, one
    after the other in the same worker, so they saw the same load)."""
    for tree in trees:
        for scene in ("smooth", "rough"):
            heap = [x[clock] for x in rates[f"N={n} {scene} heap", tree]]
            calendar = [x[clock] for x in rates[f"N={n} {scene} calendar", tree]]
            ratios = [h / c for h, c in zip(heap, calendar)]
            print(f"  N={n} {scene:6s} heap / calendar  {tree}  median round ratio {statistics.median(ratios):.3f} "
                  f"(rounds {min(ratios):.3f} .. {max(ratios):.3f})", flush=True)


if __name__ == "__main__":
    main()
