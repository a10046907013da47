"""Cost of verifying every candidate collapse (issue 13): ``collapse probability`` with and without verification.

Run: ``.venv/bin/python benchmarks/bench_verify.py [--trials 1e7] [--repeats 3] [--point 0.1,0.05] [--skip-cli]``

Measured side by side, interleaved (criterion run, verified run, criterion run, ...), medians over ``--repeats``:

1. kernel: one chunk of ``--chunk`` trials in this process (``run_chunk``, compile excluded): the trial time, the
   verification time and the candidates, so the cost per candidate;
2. whole process, as a user runs it: ``collapse probability --r R --eta ETA --trials T --seed 0`` with
   ``--no-verify`` and with the default (every candidate verified), all cores; wall time and the ratio.

The issue's target: at (0.1, 0.05) and 1e7 trials, the verified run within 1.5x the criterion run's wall time.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from collapsecli.core import monte_carlo as mc
from collapsecli.core.params import CollisionParams
from collapsecli.core.trials import parse_count

BIN = Path(sys.executable).parent


def _chunk(params: CollisionParams, n: int, verify: bool, chunk: int):
    spec = mc.ChunkSpec(params=params, recipe=mc.TrialRecipe(), seed=0, chunk=chunk, chunk_size=n, n_trials=n,
                        capacity=None, verify=mc.VerifyPlan() if verify else None)
    return mc.run_chunk(spec)


def kernel(params: CollisionParams, n: int, repeats: int) -> dict:
    _chunk(params, 2_000, True, 99)  # compile / load both kernels
    plain, verified, verify_only, candidates, verdicts = [], [], [], 0, Counter()
    for k in range(repeats):
        plain.append(_chunk(params, n, False, k).seconds)
        result = _chunk(params, n, True, k)
        verified.append(result.seconds)
        verify_only.append(result.verify_seconds)
        candidates = len(result.verifications)
        verdicts = Counter(v.verdict for v in result.verifications)
    return {"criterion_s": statistics.median(plain), "verified_s": statistics.median(verified),
            "verify_s": statistics.median(verify_only), "candidates": candidates, "verdicts": dict(verdicts)}


def whole_process(params: CollisionParams, trials: str, repeats: int) -> dict:
    command = [str(BIN / "collapse"), "probability", "--r", f"{params.r:g}", "--eta", f"{params.eta:g}",
               "--trials", trials, "--seed", "0", "--quiet", "--format", "csv"]
    times = {"criterion": [], "verified": []}
    for _ in range(repeats):
        for name, extra in (("criterion", ["--no-verify"]), ("verified", [])):
            started = time.perf_counter()
            subprocess.run(command + extra, check=True, capture_output=True, text=True)
            times[name].append(time.perf_counter() - started)
    return {name: statistics.median(values) for name, values in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", default="1e6", help="trials of the whole-process runs (the target: 1e7)")
    parser.add_argument("--chunk", default="1e5", help="trials of the in-process chunk")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--point", default="0.1,0.05", help="r,eta")
    parser.add_argument("--skip-cli", action="store_true")
    args = parser.parse_args()
    r, eta = (float(x) for x in args.point.split(","))
    params = CollisionParams(r, eta, 1.5)
    k = kernel(params, parse_count("chunk", args.chunk), args.repeats)
    trial_s = k["criterion_s"]
    print(f"point (r, eta) = ({r:g}, {eta:g}), I = 1.5; medians of {args.repeats}, interleaved")
    print(f"kernel, one chunk of {args.chunk} trials in this process:")
    print(f"  criterion only      {trial_s:8.3f} s")
    print(f"  verified            {k['verified_s']:8.3f} s   (verification {k['verify_s']:.3f} s, "
          f"{k['candidates']} candidates, {1e3 * k['verify_s'] / max(k['candidates'], 1):.3f} ms each)")
    print(f"  ratio verified / criterion  {k['verified_s'] / trial_s:.3f}   verdicts {k['verdicts']}")
    if not args.skip_cli:
        w = whole_process(params, args.trials, args.repeats)
        print(f"whole process, collapse probability --trials {args.trials} (all cores):")
        print(f"  --no-verify         {w['criterion']:8.2f} s")
        print(f"  default (verified)  {w['verified']:8.2f} s")
        print(f"  ratio verified / criterion  {w['verified'] / w['criterion']:.3f}   (target <= 1.5)")


if __name__ == "__main__":
    main()
