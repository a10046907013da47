"""Interleaved A/B benchmark of the many-body engine between source trees (e.g. before and after a kernel change).

Run:  .venv/bin/python benchmarks/bench_many_body_ab.py TREE_A TREE_B [...] [--rounds 15] [--n 1024]

Each tree (a folder holding a ``collapsecli`` package) gets one long-lived worker process with its own numba cache
folder (so trees never share machine code); the workers build the same scenes, warm up (compiling if their cache
is cold: excluded from the timing), then run one timed chunk each in turn, round after round, so that all trees see
the same machine load. Both scenes conserve energy (r = 1, eta = +1 and -1: smooth and rough disks), so their
rate is stationary and every round compares the trees on the same kind of state. Printed: per tree and scene the median collisions/s and the ratio of medians to the first
tree; the round-by-round ratios' median too (robust to slow drifts of a shared machine's load).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

WORKER = r"""
import json, sys, time
from collapsecli.core import many_body as mb
from collapsecli.core.params import CollisionParams
n, collisions = int(sys.argv[1]), int(sys.argv[2])
scenes = {}
for name, r, eta in (("smooth elastic", 1.0, 1.0), ("rough elastic eta=-1", 1.0, -1.0)):
    params = CollisionParams(r, eta)
    eng = mb.Engine(mb.initial_state(n, 0.22, seed=1, rotating=params.rotating), params, rescale=True)
    eng.run_chunk(max(1000, 2 * n), 10 ** 12, 1e-300)  # compile or load; relax the random start
    scenes[name] = eng
print(json.dumps(sorted(scenes)), flush=True)
for line in sys.stdin:
    name = line.strip()
    eng = scenes[name]
    t0 = time.perf_counter()
    eng.run_chunk(collisions, 10 ** 12, 1e-300)
    print(json.dumps(collisions / (time.perf_counter() - t0)), flush=True)
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("trees", nargs="+")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--n", type=int, default=1024)
    ap.add_argument("--collisions", type=int, default=400_000)
    args = ap.parse_args()
    workers = []
    for tree in args.trees:
        env = {**os.environ, "PYTHONPATH": os.path.abspath(tree),
               "NUMBA_CACHE_DIR": os.path.join(tempfile.gettempdir(), "bench_ab_cache_" +
                                               os.path.abspath(tree).strip("/").replace("/", "_"))}
        workers.append(subprocess.Popen([sys.executable, "-c", WORKER, str(args.n), str(args.collisions)], env=env,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True))
    scenes = [json.loads(w.stdout.readline()) for w in workers][0]
    rates = {(t, s): [] for t in range(len(workers)) for s in scenes}
    for _ in range(args.rounds):
        for s in scenes:
            for t, w in enumerate(workers):
                w.stdin.write(s + "\n")
                w.stdin.flush()
                rates[t, s].append(json.loads(w.stdout.readline()))
    for w in workers:
        w.stdin.close()
        w.wait()
    print(f"N = {args.n}, {args.collisions} collisions per timed chunk, {args.rounds} interleaved rounds")
    for s in scenes:
        base = np.array(rates[0, s])
        for t, tree in enumerate(args.trees):
            r = np.array(rates[t, s])
            print(f"  {s:26s} {tree:28s} median {np.median(r):10.4g} coll/s   ratio of medians "
                  f"{np.median(r) / np.median(base):.3f}   median round ratio {np.median(r / base):.3f}")


if __name__ == "__main__":
    main()
