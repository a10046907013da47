"""Whole-process ``collapse probability`` of this tree against another checkout, interleaved (issue 23, item 2).

Run:  .venv/bin/python benchmarks/bench_probability_ab.py --baseline /path/to/other/tree [--trials 2e7]
      [--rounds 3] [--workers 1,2] [--modes verified,no-verify]
      .venv/bin/python benchmarks/bench_probability_ab.py --baseline TREE --phases [--trials 4e6]

Both trees run in this venv's Python; ``PYTHONPATH`` picks the tree and each tree gets its own ``NUMBA_CACHE_DIR``
(under the system's temporary folder, kept between runs: a first untimed run of each tree fills it). Each round
runs every (tree, workers, mode) once, in the same order, so both trees see the same machine load; the figures
are medians over rounds of

- wall: seconds of the whole process (interpreter start, imports, kernel load, trials, verification, outputs);
- trials/s: trials / wall;
- cpu: user + system seconds of the process (its threads and children), which other users of a loaded machine
  distort less than the wall time;

and the ratios this tree / baseline (of trials/s, median of per-round ratios), plus, for each tree, two workers
against one. The command each run uses is printed once; on a quiet machine re-run this script as it is.

``--phases``: where one serial verified run's wall time goes, each tree in a fresh process (interleaved, medians):
the interpreter's start, the imports of the command, the kernels' load from the cache (a first small chunk with
candidates), the trial loop's kernel, the chunks' Python (candidate rows, merge), the verification's compiled
double-double rung, its triple-double and mpmath climbs, the verdict rule's Python, the tables, and what is left
(interpreter exit); the phases add up to the wall time. Also the CPU seconds and the candidates.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
POINT = ("--r", "0.1", "--eta", "0.05")
#: Trials of the untimed run that fills a tree's kernel cache: enough for candidates that climb to triple-double
#: (~1 in 1e5 trials) and mpmath, so that no kernel compiles inside a timed run.
WARM_UP_TRIALS = "3e5"


def command(trials: str, workers: int, mode: str, extra: tuple = ()) -> list[str]:
    extra = (["--no-verify"] if mode == "no-verify" else []) + list(extra)
    return [sys.executable, "-m", "collapsecli", "probability", *POINT, "--trials", trials, "--workers",
            str(workers), "-q", "--format", "csv", *extra]


def environment(tree: Path) -> dict:
    tag = hashlib.sha256(str(tree.resolve()).encode()).hexdigest()[:12]  # stable across runs (hash() is salted)
    cache = Path(tempfile.gettempdir()) / f"collapse-ab-numba-{tag}"
    return {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache), "COLLAPSE_COMPILE_NOTICE": "0"}


def timed(argv: list[str], env: dict) -> tuple[float, float, str]:
    """(wall s, cpu s, stdout) of one whole process. It runs in the temporary folder: ``python -m`` puts the
    working folder first on ``sys.path``, ahead of ``PYTHONPATH``, so run from inside a tree every process would
    import that tree whatever ``PYTHONPATH`` says."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    run = subprocess.run(argv, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                         cwd=tempfile.gettempdir())
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed (exit {run.returncode}): {run.stderr.strip()[-400:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, run.stdout


_PHASES = r"""
import json, sys, time
t0 = time.perf_counter()
import collapsecli.cli.probability  # the command's own imports (typer, rich, io) and the core's
from collapsecli.core import monte_carlo as mc
from collapsecli.core.monte_carlo import chunks, verify as cv
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import monte_carlo as mk, verify as kv
t1 = time.perf_counter()
point = CollisionParams(0.1, 0.05, 1.5)
first = mc.run_chunk(mc.ChunkSpec(params=point, recipe=mc.TrialRecipe(), seed=0, chunk=0, chunk_size=3000,
                                  n_trials=3000, capacity=None, verify=mc.VerifyPlan()))  # ~5 candidates: dd rung
start = mc.trial_initial_condition(0, point, first.candidates[0].trial, chunk_size=3000)
cv.measure_td(point, cv.candidate_row(start.x, start.v, start.w), 1e-40, 20_000)  # the triple-double climb's kernel
t2 = time.perf_counter()
spent = {}
def timed(module, name, phase):  # wall seconds of every call of module.name, added to spent[phase]
    function = getattr(module, name, None)
    if function is None:
        return
    def wrapper(*args, **kwargs):
        started = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            spent[phase] = spent.get(phase, 0.0) + time.perf_counter() - started
    setattr(module, name, wrapper)
for name in ("run_trials", "run_trials_v2"):
    timed(mk, name, "trial loop (kernel)")
timed(kv, "verify_rows", "dd rung (kernel)")
timed(cv, "measure_td", "td climbs")
timed(cv, "measure_mp", "mpmath climbs")
result = mc.estimate_probabilities(mc.ProbabilityRun(points=(point,), trials=int(float(sys.argv[1])), seed=0))
t3 = time.perf_counter()
tables = result.tables()
{name: tables[name] for name in tables}  # every table formed (as --out writes them)
t4 = time.perf_counter()
loop, verification = spent.get("trial loop (kernel)", 0.0), result.verify_seconds
climbs = sum(spent.get(k, 0.0) for k in ("dd rung (kernel)", "td climbs", "mpmath climbs"))
print(json.dumps({"imports": t1 - t0, "kernel load": t2 - t1, **spent,
                  "chunks, merge (Python)": (t3 - t2) - loop - verification,
                  "verdict rule (Python)": verification - climbs, "tables": t4 - t3,
                  "candidates": sum(len(p.verifications) for p in result.points), "cpu": time.process_time(),
                  "measured": t4 - t0}))
"""
#: The phases in the order of the report (the climbs are part of the verification).
PHASE_KEYS = ("interpreter", "imports", "kernel load", "trial loop (kernel)", "chunks, merge (Python)",
              "dd rung (kernel)", "td climbs", "mpmath climbs", "verdict rule (Python)", "tables", "exit, other",
              "wall")


def phases(trees: dict, trials: str, rounds: int) -> None:
    """The ``--phases`` report (see the module docstring): wall seconds per phase, adding up to the process's."""
    import json

    found: dict = {}
    for _ in range(rounds):
        for name, tree in trees.items():
            env = environment(tree)
            start = timed([sys.executable, "-c", "pass"], env)[0]
            wall, _, out = timed([sys.executable, "-c", _PHASES, trials], env)
            values = {"interpreter": start, **json.loads(out), "wall": wall}
            values["exit, other"] = wall - start - values.pop("measured")
            for key, value in values.items():
                found.setdefault((name, key), []).append(value)
    print(f"# phases of one serial verified run of {trials} trials at (0.1, 0.05), wall seconds, medians of "
          f"{rounds} (load {os.getloadavg()[0]:.2f})")
    print(f"{'phase':24s}" + "".join(f"{name:>10s}" for name in trees) + "".join(f"{name + ' ns/trial':>18s}"
                                                                               for name in trees))
    for key in (*PHASE_KEYS, "cpu", "candidates"):
        values = [statistics.median(found.get((name, key), [0.0])) for name in trees]
        per_trial = "".join(f"{1e9 * v / float(trials):18.0f}" for v in values) if key != "candidates" else ""
        print(f"{key:24s}" + "".join(f"{v:10.3f}" if key != "candidates" else f"{v:10.0f}" for v in values)
              + per_trial)


def _same_columns(ours: set, theirs: set) -> bool:
    """Whether two sets of probability.csv texts are one table each and agree on every column both have (a later
    tree may add columns, e.g. undecided_trials after 0.2.0)."""
    if len(ours) != 1 or len(theirs) != 1:
        return False
    tables = []
    for text in (*ours, *theirs):
        header, *rows = [line.split(",") for line in text.strip().splitlines()]
        tables.append([dict(zip(header, row)) for row in rows])
    (a, b), common = tables, set(tables[0][0]) & set(tables[1][0]) if tables[0] and tables[1] else set()
    return len(a) == len(b) and bool(common) and all(x[k] == y[k] for x, y in zip(a, b) for k in common)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, type=Path, help="the other checkout (e.g. a v0.2.0 worktree)")
    parser.add_argument("--trials", default="2e7")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--modes", default="verified,no-verify")
    parser.add_argument("--phases", action="store_true", help="the phases of one serial run instead")
    parser.add_argument("--stream", default="disks2d/1", help="the baseline's random stream, replayed by this tree "
                        "(with --stream) when the counts of the default streams differ ('' to skip)")
    args = parser.parse_args()
    trees = {"this": HERE, "baseline": args.baseline.resolve()}
    if args.phases:
        for tree in trees.values():  # fill each tree's kernel cache, untimed (3e5 trials: the climbs' kernels too)
            timed(command(WARM_UP_TRIALS, 1, "verified"), environment(tree))
        phases(trees, args.trials, args.rounds)
        return
    workers = [int(w) for w in args.workers.split(",")]
    modes = args.modes.split(",")
    trials = float(args.trials)
    print(f"# collapse probability {' '.join(POINT)} --trials {args.trials}, whole process; trees: "
          f"this = {HERE}, baseline = {trees['baseline']}; cores {os.cpu_count()}, load {os.getloadavg()[0]:.2f}")
    for w in workers:
        for mode in modes:
            print(f"#   PYTHONPATH=TREE NUMBA_CACHE_DIR=... {' '.join(command(args.trials, w, mode)[1:])}")
    for name, tree in trees.items():  # fill each tree's kernel cache, untimed (the climbs' kernels too)
        timed(command(WARM_UP_TRIALS, 1, "verified"), environment(tree))
    runs: dict = {}
    outputs: dict = {}
    for _ in range(args.rounds):
        for w in workers:
            for mode in modes:
                for name, tree in trees.items():
                    wall, cpu, out = timed(command(args.trials, w, mode), environment(tree))
                    runs.setdefault((name, w, mode), []).append((wall, cpu))
                    outputs.setdefault((name, mode), set()).add(out)
    med = statistics.median
    print(f"{'tree':9s} {'workers':>7s} {'mode':10s} {'wall s':>8s} {'trials/s':>10s} {'cpu s':>7s} "
          f"{'this/baseline':>13s}")
    for w in workers:
        for mode in modes:
            for name in trees:
                rows = runs[(name, w, mode)]
                ratio = ""
                if name == "this":
                    ratio = f"{med([b[0] / a[0] for a, b in zip(rows, runs[('baseline', w, mode)])]):.2f}x"
                print(f"{name:9s} {w:7d} {mode:10s} {med(r[0] for r in rows):8.2f} "
                      f"{trials / med(r[0] for r in rows):10.3g} {med(r[1] for r in rows):7.2f} {ratio:>13s}")
    if len(workers) > 1:
        for name in trees:
            for mode in modes:
                one, two = runs[(name, workers[0], mode)], runs[(name, workers[1], mode)]
                print(f"{name:9s} {mode:10s} {workers[1]} workers / {workers[0]}: "
                      f"{med([a[0] / b[0] for a, b in zip(one, two)]):.2f}x (wall)")
    for mode in modes:  # the counts must not depend on the workers or the round
        for name in trees:
            print(f"# {mode}: {name}'s probability.csv identical across workers and rounds: "
                  f"{len(outputs[(name, mode)]) == 1}")
        base = outputs[("baseline", mode)]
        same = _same_columns(outputs[("this", mode)], base)
        if not same and args.stream:  # this tree's default stream differs: replay the baseline's, once
            _, _, out = timed(command(args.trials, workers[0], mode, ("--stream", args.stream)), environment(HERE))
            same = _same_columns({out}, base)
            print(f"# {mode}: this tree with --stream {args.stream} gives the baseline's probability.csv (the "
                  f"columns both have): {same}")
        else:
            print(f"# {mode}: probability.csv identical across trees (the columns both have): {same}")


if __name__ == "__main__":
    main()
