"""Benchmark of the 3D many-body engine (issue 25): elastic N = 4096 spheres against the 2D engine's disks,
collisions per CPU second side by side, and the cost per collision against N with the peak memory.

Run:  nice -n 10 .venv/bin/python benchmarks/bench_many_body3d.py                 (N up to 10^6; ~3-5 min)
      nice -n 10 .venv/bin/python benchmarks/bench_many_body3d.py --max-n 262144  (smaller)

Section 1 interleaves the two engines chunk by chunk (2D, 3D, 2D, 3D, ...; CPU seconds of this process, so a
loaded machine slows both alike) and reports the medians and their ratio (target >= 0.5x). Both are elastic and
smooth (eta = 1), 2D at its default area fraction 0.22, 3D at its default volume fraction 0.2; the compile is
excluded (a warm-up chunk first). Section 2 gives the CPU microseconds per collision at growing N (each run in a
fresh subprocess; its peak resident memory is its own ``VmHWM``) against the log N ratio of the calendar
queue's ideal O(1) cost plus cell misses; one process at a time (the machine's 2 cores are shared).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time

import numpy as np

from collapsecli.core import many_body as mb
from collapsecli.core.many_body3d.engine import Engine3D
from collapsecli.core.many_body3d.scene import initial_state3d
from collapsecli.core.params import CollisionParams


def side_by_side(n: int, chunk: int, repeats: int) -> dict:
    smooth2, smooth3 = CollisionParams(1.0, 1.0), CollisionParams(1.0, 1.0, 0.4)
    e2 = mb.Engine(mb.initial_state(n, 0.22, seed=1, rotating=False), smooth2, rescale=False)
    e3 = Engine3D(initial_state3d(n, 0.2, seed=1, rotating=False), smooth3, rescale=False)
    for eng in (e2, e3):
        eng.run_chunk(4 * n, 10 ** 12, 1e-300)  # warm-up: compile or load, relax the random start
    rates = {"2d": [], "3d": []}
    for _ in range(repeats):
        for name, eng in (("2d", e2), ("3d", e3)):
            c0, t0 = eng.collisions, time.process_time()
            assert eng.run_chunk(chunk, 10 ** 12, 1e-300) == 0
            rates[name].append((eng.collisions - c0) / (time.process_time() - t0))
    m2, m3 = float(np.median(rates["2d"])), float(np.median(rates["3d"]))
    ratios = [b / a for a, b in zip(rates["2d"], rates["3d"])]
    return {"n": n, "2d_median": m2, "3d_median": m3, "ratio_of_medians": m3 / m2,
            "pair_ratio_min": min(ratios), "pair_ratio_max": max(ratios)}


def one_size(n: int, collisions_per_sphere: float) -> dict:
    """Child process: build N elastic smooth spheres, run, report CPU us per collision and peak RSS."""
    t0 = time.process_time()
    eng = Engine3D(initial_state3d(n, 0.2, seed=2, rotating=False), CollisionParams(1.0, 1.0, 0.4), rescale=False)
    eng.run_chunk(max(2000, n // 2), 10 ** 13, 1e-300)  # warm-up (compile load, first predictions)
    build = time.process_time() - t0
    todo = int(collisions_per_sphere * n / 2)
    c0, t1 = eng.collisions, time.process_time()
    assert eng.run_chunk(todo, 10 ** 13, 1e-300) == 0
    cpu = time.process_time() - t1
    return {"n": n, "collisions": eng.collisions - c0, "us_per_collision": 1e6 * cpu / (eng.collisions - c0),
            "setup_cpu_s": build, "peak_rss_mib": peak_rss_mib()}


def peak_rss_mib() -> float:
    """This process's peak resident memory (MiB): ``VmHWM`` of ``/proc/self/status`` (Linux; it starts afresh at
    exec), else ``ru_maxrss``, which Linux carries over from the forking parent (so a child of this benchmark would
    report the parent's larger peak of section 1)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-n", type=int, default=10 ** 6)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--child", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--cps", type=float, default=2.0, help="collisions per sphere timed in section 2")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(one_size(args.child, args.cps)))
        return
    s = side_by_side(4096, 200_000, args.repeats)
    print(f"1. elastic smooth, N = 4096: 2D {s['2d_median']:,.0f} coll/CPU-s, 3D {s['3d_median']:,.0f} "
          f"coll/CPU-s; 3D / 2D = {s['ratio_of_medians']:.3f} (pairs {s['pair_ratio_min']:.3f}.."
          f"{s['pair_ratio_max']:.3f}, {args.repeats} interleaved pairs)")
    print("2. cost per collision against N (3D elastic smooth, nu = 0.2; each N a fresh process)")
    print(f"{'N':>9} {'us/coll':>8} {'vs N=4096':>9} {'log N ratio':>11} {'peak RSS MiB':>12} {'setup s':>8}")
    base = None
    n = 4096
    while n <= args.max_n:
        out = subprocess.run([sys.executable, __file__, "--child", str(n), "--cps", str(args.cps)],
                             capture_output=True, text=True, check=True)
        row = json.loads(out.stdout.strip().splitlines()[-1])
        base = base or row
        print(f"{n:>9} {row['us_per_collision']:>8.3f} {row['us_per_collision'] / base['us_per_collision']:>9.2f} "
              f"{math.log(n) / math.log(4096):>11.2f} {row['peak_rss_mib']:>12.0f} {row['setup_cpu_s']:>8.1f}",
              flush=True)
        n = 10 ** 6 if n * 8 > 10 ** 6 and n < 10 ** 6 <= args.max_n else n * 8
        if n > args.max_n:
            break


if __name__ == "__main__":
    main()
