"""Benchmark of the many-body engine: collisions per second, cost per collision against N, memory at N = 10^6,
and the wall time of the paper's Fig. 6 run to a confirmed collapse.

Run:  .venv/bin/python benchmarks/bench_many_body.py            (about 2-4 minutes)
      .venv/bin/python benchmarks/bench_many_body.py --quick    (smaller N list, no 10^6 memory run)

Everything is measured in this one run, side by side, as medians of repeats, with the compile time excluded
(a warm-up chunk first; the kernels are cached on disk anyway). Targets (issue 6): >= 8e5 collisions/s at
N = 1024, nu = 0.22 elastic; >= 4e5 at N = 16384; cost per collision growing no faster than log N from 1024 to
1e5; N = 10^6 in < 2 GiB. On a shared machine the absolute rates are noisy - read the ratios.
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import subprocess
import sys
import time

import numpy as np

from collapsecli.core import many_body as mb
from collapsecli.core.params import CollisionParams

NU = 0.22


def rates_side_by_side(sizes, collisions: int, repeats: int, seed: int = 1) -> dict:
    """Collisions/s of elastic smooth gases of each size, timed round-robin (size after size, ``repeats`` rounds)
    so that all sizes see the same machine load; returns ``{n: (median, rates, per-collision counts)}``."""
    params = CollisionParams(1.0, 1.0)
    engines = {}
    for n in sizes:
        eng = mb.Engine(mb.initial_state(n, NU, seed=seed, rotating=False), params, rescale=False)
        eng.run_chunk(max(1000, 2 * n), 10 ** 12, 1e-300)  # warm-up: compile/load, relax the RSA start
        engines[n] = (eng, eng.counters.copy())
    rates = {n: [] for n in sizes}
    for _ in range(repeats):
        for n in sizes:
            eng = engines[n][0]
            t0 = time.perf_counter()
            eng.run_chunk(collisions, 10 ** 12, 1e-300)
            rates[n].append(collisions / (time.perf_counter() - t0))
    out = {}
    for n in sizes:
        eng, c0 = engines[n]
        d = eng.counters - c0
        per = {"events_per_collision": d[1] / d[0], "crossings_per_collision": d[2] / d[0]}
        out[n] = (float(np.median(rates[n])), rates[n], per)
    return out


def memory_child(n: int) -> None:
    """(Child process) build an N-disk scene and engine, run 10^6 collisions, print peak RSS in MiB."""
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    state = mb.initial_state(n, NU, seed=3, rotating=False)
    eng = mb.Engine(state, CollisionParams(1.0, 1.0), rescale=False)
    t0 = time.perf_counter()
    eng.run_chunk(1_000_000, 10 ** 12, 1e-300)
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    arrays = sum(a.nbytes for a in (eng.P, eng.Q, eng.tlast, eng.lastp, eng.heap, eng.hkey, eng.hpos, eng.dkey,
                                   eng.gdisk, eng.head)) / 2 ** 20
    print(f"{peak:.1f} {base:.1f} {arrays:.1f} {1e6 / dt:.0f}")


def paper_run(seed: int) -> tuple[float, object]:
    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(1024, NU, seed=seed, inertia=1.5)
    t0 = time.perf_counter()
    res = mb.simulate(params, state, mb.RunSettings())
    return time.perf_counter() - t0, res


def checkpoint_cost(n: int, repeats: int = 5) -> tuple[float, float]:
    """Median seconds and MiB of one checkpoint (:func:`save_checkpoint`, atomic) of an N-disk rough engine."""
    import tempfile

    eng = mb.Engine(mb.initial_state(n, NU, seed=2), CollisionParams(0.9, 0.3, 1.5))
    eng.run_chunk(2 * n, 10 ** 12, 1e-12)
    series = {k: [0.0] for k in ("time", "collisions", "collisions_per_particle", "t_tr", "t_rot")}
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, mb.CHECKPOINT_NAME)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            mb.save_checkpoint(path, eng, series, 0.0, [], 0.0)
            times.append(time.perf_counter() - t0)
        return float(np.median(times)), os.path.getsize(path) / 2 ** 20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--memory-child", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_child:
        memory_child(args.memory_child)
        return
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} (shared: absolute rates are noisy)")
    sizes = [1024, 4096, 16384, 65536] if args.quick else [1024, 4096, 16384, 65536, 100000, 131072]
    repeats = 15
    chunk = 200_000
    print(f"\n1. elastic smooth gas, nu = 0.22: collisions per second on one core, {repeats} chunks of {chunk:,}")
    print("   per size, timed round-robin (size after size) so that all sizes share the machine's load;")
    print("   median = typical under the current load, best = least disturbed chunk (closest to an idle core)")
    print(f"{'N':>8} {'median/s':>10} {'best/s':>10} {'ns/coll':>8} {'cost ratio':>10} {'(best)':>7} "
          f"{'log N ratio':>11} {'events/coll':>11} {'crossings':>9}")
    measured = rates_side_by_side(sizes, chunk, repeats)
    results = {}
    best = {}
    for n in sizes:
        med, rates, per = measured[n]
        results[n] = med
        best[n] = max(rates)
        log_ratio = math.log(n) / math.log(sizes[0])
        print(f"{n:>8} {med:>10.3g} {best[n]:>10.3g} {1e9 / med:>8.0f} {results[sizes[0]] / med:>10.2f} "
              f"{best[sizes[0]] / best[n]:>7.2f} {log_ratio:>11.2f} {per['events_per_collision']:>11.2f} "
              f"{per['crossings_per_collision']:>9.2f}")
    print(f"   targets: N=1024 >= 8e5 -> {results[1024]:.3g}; N=16384 >= 4e5 -> {results[16384]:.3g}; "
          f"cost ratio <= log N ratio up to 1e5")
    over = [f"{n} ({results[sizes[0]] / results[n]:.2f} > {math.log(n) / math.log(sizes[0]):.2f})" for n in sizes
            if results[sizes[0]] / results[n] > math.log(n) / math.log(sizes[0])]
    print("   median cost ratio above the log N ratio at N = " + ", ".join(over) if over else
          "   median cost ratio within the log N ratio at every N")
    print("\n2. the paper's Fig. 6 run: N = 1024, r = 0.7, eta = 0.3, I = 1.5 to a confirmed collapse")
    for seed in range(3):
        wall, res = paper_run(seed)
        print(f"   seed {seed}: {res.status}, {res.verdict}, {res.collisions:,} collisions "
              f"({res.collisions_per_particle:.1f} per disk), wall {wall:.2f} s, "
              f"{res.line.disks.size} disks in the last 200 collisions")
    print(f"\n2b. checkpoint (every {mb.CHECKPOINT_INTERVAL:g} s of wall time, at stops and on Ctrl-C): "
          "median write time, size, share of the interval")
    for n in (1024, 65536):
        sec, mib = checkpoint_cost(n)
        print(f"   N = {n:>6}: {sec * 1e3:7.1f} ms, {mib:6.1f} MiB, {100 * sec / mb.CHECKPOINT_INTERVAL:.3f}% of the interval")
    if not args.quick:
        print("\n3. memory: N = 10^6 disks (scene + engine + 10^6 collisions), peak RSS of a fresh process")
        out = subprocess.run([sys.executable, __file__, "--memory-child", "1000000"], capture_output=True,
                             text=True, check=True).stdout.split()
        peak, base, arrays, r = (float(v) for v in out)
        print(f"   peak RSS {peak:.0f} MiB (after imports {base:.0f} MiB; engine arrays {arrays:.0f} MiB); "
              f"target < 2048 MiB; rate at N = 10^6: {r:.3g} collisions/s")


if __name__ == "__main__":
    main()
