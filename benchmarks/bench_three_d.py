"""3D against 2D (issue 24): do the 2D paths keep their speed, and how fast is `probability --dim 3`?

Run:  .venv/bin/python benchmarks/bench_three_d.py --baseline /path/to/v0.2.0-tree   (a `git archive v0.2.0` tree)
      .venv/bin/python benchmarks/bench_three_d.py --only probability

1. 2D A/B (with --baseline): one fresh process per measurement, alternating baseline / this tree (``PYTHONPATH``
   selects the tree; the baseline's numba cache lives in its own folder), ``--repeats`` pairs after one untimed
   warm-up each: a 400,000-trial Monte Carlo chunk at (0.1, 0.05), I = 1.5, without verification, and 300 float64
   eigenmode runs of ``three-body`` at 84.8 degrees. Printed: the median of the per-pair time ratios new / old.
2. Whole-process rate of ``collapse probability --trials 2e6 --workers 1`` (verification included), ``--dim 2``
   and ``--dim 3`` alternately, ``--repeats`` pairs: the median of the per-pair ratios of rates 3D / 2D
   (issue 24 asks for >= 0.5).
Never more than one process at a time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COLLAPSE = Path(sys.executable).parent / "collapse"
WORKLOAD = """
import time
from collapsecli.core.params import CollisionParams
from collapsecli.core import monte_carlo as mc
from collapsecli.core.monte_carlo.chunks import ChunkSpec, run_chunk
from collapsecli.core.three_body import eigenmode_scene, run_three_body
p = CollisionParams(0.1, 0.05, 1.5)
spec = lambda n, chunk: ChunkSpec(p, mc.TrialRecipe(), 3, chunk, 1000000, n, 0)
run_chunk(spec(2000, 99)); s = eigenmode_scene(p, 84.8); run_three_body(p, s)
t0 = time.perf_counter(); r = run_chunk(spec(400000, 0)); t_mc = time.perf_counter() - t0
t0 = time.perf_counter()
for _ in range(300): run_three_body(p, s)
print(t_mc, time.perf_counter() - t0, int(r.total_collisions))
"""


def _workload(tree: Path) -> tuple[float, float, int]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", WORKLOAD], capture_output=True, text=True, env=env, cwd="/",
                         check=True).stdout.split()
    return float(out[0]), float(out[1]), int(out[2])


def ab_2d(baseline: Path, repeats: int) -> None:
    _workload(baseline), _workload(ROOT)  # warm both caches
    mc_ratio, tb_ratio = [], []
    for _ in range(repeats):
        old, new = _workload(baseline), _workload(ROOT)
        assert old[2] == new[2], "the Monte Carlo tallies differ between the trees"
        mc_ratio.append(new[0] / old[0])
        tb_ratio.append(new[1] / old[1])
    print(f"2D Monte Carlo chunk: new/old time, median of {repeats} pairs = {statistics.median(mc_ratio):.3f} "
          f"({', '.join(f'{x:.2f}' for x in mc_ratio)})")
    print(f"2D three-body float64: new/old time, median of {repeats} pairs = {statistics.median(tb_ratio):.3f} "
          f"({', '.join(f'{x:.2f}' for x in tb_ratio)})")


def _probability(dim: int, trials: str) -> float:
    started = time.perf_counter()
    subprocess.run([str(COLLAPSE), "probability", "--dim", str(dim), "--trials", trials, "--workers", "1",
                    "--quiet", "--format", "csv"], capture_output=True, check=True)
    return time.perf_counter() - started


def probability_3d(repeats: int, trials: str) -> None:
    _probability(2, "1e4"), _probability(3, "1e4")  # warm
    ratios = []
    for _ in range(repeats):
        t2, t3 = _probability(2, trials), _probability(3, trials)
        ratios.append(t2 / t3)
        print(f"  2D {t2:.2f} s, 3D {t3:.2f} s")
    print(f"probability --trials {trials} --workers 1: rate 3D / 2D, median of {repeats} pairs = "
          f"{statistics.median(ratios):.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="a source tree of the baseline (e.g. git archive v0.2.0)")
    parser.add_argument("--only", choices=("ab", "probability"))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--trials", default="2e6")
    args = parser.parse_args()
    if args.only in (None, "ab") and args.baseline is not None:
        ab_2d(args.baseline, args.repeats)
    if args.only in (None, "probability"):
        probability_3d(args.repeats, args.trials)


if __name__ == "__main__":
    main()
