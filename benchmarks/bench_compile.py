"""Cold compile time of each ``collapse warmup`` step, for one or more source trees, interleaved step by step.

Run:  .venv/bin/python benchmarks/bench_compile.py TREE [TREE ...] [--steps many-body]

Each tree (a folder holding a ``collapsecli`` package) gets a fresh, private numba cache folder, so every step
compiles what it needs that the earlier steps did not (the same order and the same commands as ``collapse
warmup``: :data:`collapsecli.cli.warmup.STEPS`). The trees run step k one after the other before step k + 1, so
they see about the same machine load. ``--steps`` keeps the steps whose label contains that text. Printed: the wall
seconds of every step (compile plus a tiny run; a cached step takes ~2 s) per tree.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from collapsecli.cli.warmup import STEPS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("trees", nargs="+")
    ap.add_argument("--steps", default="", help="keep only the steps whose label contains this text")
    args = ap.parse_args()
    steps = [(label, argv) for label, argv in STEPS if args.steps in label]
    caches = [tempfile.mkdtemp(prefix="bench_compile_") for _ in args.trees]
    seconds = {tree: [] for tree in args.trees}
    for label, argv in steps:
        for tree, cache in zip(args.trees, caches):
            env = {**os.environ, "PYTHONPATH": os.path.abspath(tree), "NUMBA_CACHE_DIR": cache}
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "collapsecli", *argv, "--quiet"], env=env, check=True,
                           stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, cwd=tempfile.gettempdir())
            seconds[tree].append(time.perf_counter() - t0)
            print(f"{label:42s} {tree:30s} {seconds[tree][-1]:7.1f} s", flush=True)
    for tree in args.trees:
        print(f"{'all steps':42s} {tree:30s} {sum(seconds[tree]):7.1f} s")


if __name__ == "__main__":
    main()
