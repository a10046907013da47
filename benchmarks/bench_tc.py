"""Benchmark of the TC model (issue 14): its cost in the homogeneous phase, and the cost per collision of a long
cooling run in its homogeneous and clustered phases.

Run:  .venv/bin/python benchmarks/bench_tc.py            (about 5 minutes on a quiet core)
      .venv/bin/python benchmarks/bench_tc.py --quick    (N = 1024 and 4096, 200 collisions per disk)

1. Overhead: two engines on the same scene, one with ``t_c = 1e-4`` and one without, advanced in alternating
   chunks (so both see the same machine load), CPU time (``time.process_time``) summed per engine; the
   homogeneous phase (r = 0.95, eta = 0.5: 100 collisions per disk at N = 1024, 20 at larger N). Target: at
   most 5% more time per collision with TC, at N = 1024 and 16384.
2. A long run: N = 16384, r = 0.8, eta = 0.3, t_c = 1e-4 to 1000 collisions per disk, CPU time per collision in
   windows of collisions per disk: the homogeneous start against the clustered late phase (target: the whole run
   within about 20 minutes on one core).
On a shared machine read the ratios; the CPU times exclude the time the process waits for a core.
"""

from __future__ import annotations

import argparse
import time

from collapsecli.core import many_body as mb
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import status as codes

NU = 0.22
#: Collisions per disk of the overhead comparison: ~5e4 collisions at N = 1024 (timer and cache noise well below
#: 1%), 20 per disk at larger N; both still in the homogeneous phase at r = 0.95.
OVERHEAD_CPP = {1024: 100.0}


def overhead(n: int, cpp: float = 10.0, rounds: int = 20, seed: int = 1) -> dict:
    """CPU seconds per collision with and without TC, alternating chunks of ``cpp / rounds`` collisions per disk."""
    params = CollisionParams(0.95, 0.5, 1.5)
    state = mb.initial_state(n, NU, seed=seed)
    engines = {tc: mb.Engine(state, params, tc=mb.TCModel(tc)) for tc in (0.0, 1e-4)}
    for eng in engines.values():
        eng.run_chunk(1000, 10 ** 12, 1e-300)  # compile / load from the cache
    chunk = max(1, int(cpp * n / 2 / rounds))
    cpu = {tc: 0.0 for tc in engines}
    done = {tc: 0 for tc in engines}
    for _ in range(rounds):
        for tc, eng in engines.items():
            t0 = time.process_time()
            before = eng.collisions
            eng.run_chunk(chunk, 10 ** 12, 1e-300)
            cpu[tc] += time.process_time() - t0
            done[tc] += eng.collisions - before
    per = {tc: cpu[tc] / done[tc] for tc in engines}
    return {"n": n, "us_per_collision": {tc: 1e6 * v for tc, v in per.items()}, "ratio": per[1e-4] / per[0.0],
            "tc_elastic": engines[1e-4].tc_elastic, "collisions": done[1e-4]}


def long_run(n: int, cpp: float, windows=(0, 10, 100, 300, 1000)) -> list:
    """CPU microseconds per collision of one cooling run with TC, between the given collisions per disk."""
    params = CollisionParams(0.8, 0.3, 1.5)
    state = mb.initial_state(n, NU, seed=1)
    eng = mb.Engine(state, params, tc=mb.TCModel(1e-4))
    rows = []
    edges = [w for w in windows if w <= cpp]
    wall0 = time.perf_counter()
    for lo, hi in zip(edges[:-1], edges[1:]):
        target = int(hi * n / 2)
        t0 = time.process_time()
        before, tc_before = eng.collisions, eng.tc_elastic
        while eng.collisions < target:
            code = eng.run_chunk(min(target - eng.collisions, 200_000), 10 ** 12, 1e-12, n // 4)
            if code not in (codes.RUNNING, codes.COLLAPSED):  # a trigger under TC: a would-be collapse, go on
                rows.append({"stop": code})
                return rows
        done = eng.collisions - before
        rows.append({"from_cpp": lo, "to_cpp": hi, "us_per_collision": 1e6 * (time.process_time() - t0) / done,
                     "tc_share": (eng.tc_elastic - tc_before) / done, "t_tr": eng.temperatures()[0],
                     "wall_s_so_far": time.perf_counter() - wall0})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    sizes = (1024, 4096) if args.quick else (1024, 16384)
    for n in sizes:
        o = overhead(n, cpp=OVERHEAD_CPP.get(n, 20.0))
        us = o["us_per_collision"]
        print(f"N = {n:6d}: {us[0.0]:.3f} us/collision without TC, {us[1e-4]:.3f} with t_c = 1e-4: ratio "
              f"{o['ratio']:.3f} (target <= 1.05); {o['tc_elastic']} TC-elastic of {o['collisions']}")
    n, cpp = (4096, 200) if args.quick else (16384, 1000)
    print(f"long run N = {n}, r = 0.8, eta = 0.3, t_c = 1e-4 to {cpp} collisions per disk:")
    for row in long_run(n, cpp):
        print("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))


if __name__ == "__main__":
    main()
