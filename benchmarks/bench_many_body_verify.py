"""Cost of the many-body verification (issue 13 item 5): per trigger, and the snapshots' cost in runs without one.

Run: ``.venv/bin/python benchmarks/bench_many_body_verify.py [--n 1024] [--seeds 1,2,3] [--repeats 3]
[--sizes 16,32,64,128,256]``

1. per trigger: runs of ``--n`` disks at (r, eta) = (0.5, 1) and (0.7, 0.3) until their first confirmed trigger;
   for each, the verification's wall time (float64 re-run from the engine copy plus the isolated run in
   double-double, climbing to mpmath only when needed) beside the run's, with the cluster size, the collisions
   re-run and isolated, and the verdict; and one isolated run in double-double and in mpmath alone
   (``engine='mpmath'``) from the same extraction, for the ratio;
2. no trigger: the same run with ``verify`` on and off, interleaved, medians over ``--repeats`` (elastic disks,
   r = 1, never trigger): the snapshots' overhead (copies every SNAPSHOT_PER_DISK collisions per disk, < 1%);
3. cluster size: the double-double kernel's wall time per collision for isolated clusters of ``--sizes`` disks
   (a jittered square lattice at area fraction ~0.5 converging on its centre, r = 0.7, eta = 0.3), the basis of
   MAX_CLUSTER. Per trigger (1.) also reports the growth: rounds, admitted disks, margin, isolated.

Timings on a shared machine: only the interleaved ratios mean much.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from collapsecli.core import many_body as mb
from collapsecli.core.many_body import verify as mv
from collapsecli.core.params import CollisionParams


def per_trigger(n: int, seeds: list) -> list:
    rows = []
    for r, eta in ((0.5, 1.0), (0.7, 0.3)):
        params = CollisionParams(r, eta, 1.5)
        for seed in seeds:
            state = mb.initial_state(n, 0.22, seed=seed, inertia=1.5, rotating=params.rotating)
            res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=2000))
            v = res.verification
            if v is None:
                rows.append({"r": r, "eta": eta, "seed": seed, "status": str(res.status)})
                continue
            rows.append({"r": r, "eta": eta, "seed": seed, "verdict": v.verdict, "disks": v.disks,
                         "rounds": v.rounds, "admitted": v.admitted, "margin": round(v.isolation_margin, 3),
                         "isolated": v.isolated, "isolated_verdict": v.isolated_verdict,
                         "isolated_collisions": v.collisions, "rungs": v.rungs,
                         "rerun_collisions": v.rerun_collisions, "verify_s": v.seconds,
                         "run_s": res.wall_time, "collisions": res.collisions})
    return rows


def isolated_ratio(n: int, seed: int) -> dict:
    """The isolated run of one trigger in double-double and in mpmath alone."""
    params = CollisionParams(0.5, 1.0, 1.5)
    state = mb.initial_state(n, 0.22, seed=seed, inertia=1.5, rotating=False)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=2000, verify=False))
    if res.trigger is None:
        return {}
    engine = mb.Engine(state, params, ring=res.settings.keep_events)
    source = mv.engine_copy(engine)
    cascade = mv.cascade_disks(res.events, res.trigger["i"], res.trigger["j"])
    # the extraction as verify_trigger does it, once
    verdict = mv.verify_trigger(source, res.events, res.trigger, params)
    replay = mb.Engine.restore(source)
    replay.run_chunk(verdict.start_collision + 1 - replay.collisions, 2 ** 62, 1e-300, 0)  # no criterion
    cluster = mv.take_cluster(replay.state(), cascade, res.trigger["j"], verdict.start_collision, params=params)
    out = {}
    for engine_name in ("dd", "mpmath"):
        started = time.perf_counter()
        v = mv.verify_cluster(cluster, params, engine=engine_name, start_gap=verdict.start_gap)
        out[engine_name] = {"seconds": time.perf_counter() - started, "collisions": v.collisions,
                            "verdict": v.verdict, "disks": v.disks}
    return out


def lattice_cluster(n: int, rng) -> mv.Cluster:
    """``n`` disks on a jittered square lattice of spacing 2.5 R, converging on the centre (unit speeds)."""
    side = int(math.ceil(math.sqrt(n)))
    k = np.arange(n)
    x = np.stack([2.5 * (k % side), 2.5 * (k // side)], axis=1) + rng.uniform(-0.2, 0.2, (n, 2))
    x -= x.mean(axis=0)
    v = rng.normal(0.0, 0.3, (n, 2)) - x / np.max(np.abs(x))
    return mv.Cluster(k, n, x[:, 0], x[:, 1], v[:, 0], v[:, 1], rng.normal(0.0, 0.3, n), 0, 0.0, math.inf, 1.0)


def size_cost(sizes: list, collisions: int = 3000) -> list:
    """Wall time per collision of the compiled isolated run against the cluster size (best of 3)."""
    params = CollisionParams(0.7, 0.3, 1.5)
    rng = np.random.default_rng(7)
    rows = []
    for n in sizes:
        start, _ = mv.cluster_start(lattice_cluster(n, rng), 41)
        best, done = math.inf, 0
        for _ in range(3):
            arrays = [a.copy() for a in start]
            started = time.perf_counter()
            run = mv.run_isolated_dd(*arrays, params, verify_gap=1e-300, deep_gap=1e-300, max_collisions=collisions)
            done = len(run.gaps)
            best = min(best, (time.perf_counter() - started) / max(done, 1))
        rows.append({"disks": n, "collisions": done, "us_per_collision": round(1e6 * best, 1),
                     "us_per_collision_per_disk": round(1e6 * best / n, 3)})
    return rows


def no_trigger_overhead(n: int, repeats: int) -> dict:
    params = CollisionParams(1.0, 1.0, 1.5)
    state = mb.initial_state(n, 0.22, seed=0, inertia=1.5, rotating=False)
    times = {True: [], False: []}
    for _ in range(repeats):
        for verify in (False, True):
            started = time.perf_counter()
            mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=400, verify=verify))
            times[verify].append(time.perf_counter() - started)
    off, on = statistics.median(times[False]), statistics.median(times[True])
    return {"verify_off_s": off, "verify_on_s": on, "ratio": on / off}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1024)
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", default="16,32,64,128,256")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    mb.simulate(CollisionParams(0.5, 1.0, 1.5), mb.initial_state(64, 0.22, seed=0, rotating=False),
                mb.RunSettings(max_collisions=2000))  # compile / load the kernels
    for row in per_trigger(args.n, seeds):
        print("per trigger:", row)
    print("isolated run, dd vs mpmath:", isolated_ratio(args.n, seeds[0]))
    print("no trigger, verify on / off:", no_trigger_overhead(args.n, args.repeats))
    for row in size_cost([int(k) for k in args.sizes.split(",")]):
        print("cluster size:", row)


if __name__ == "__main__":
    main()
