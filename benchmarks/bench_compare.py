"""Speed of this tree against a git revision, interleaved in one run: the habit that catches regressions (issue 23).

Run:  .venv/bin/python benchmarks/bench_compare.py [--base REV] [--quick] [--rounds 7] [--n16k] [--queues both]
                                                    [--only many-body,mc,probability,region] [--keep]

Run it against the last release tag before each merge that touches ``collapsecli/kernels/`` and quote its table.

``--base`` (default: the last release tag, ``v0.2.0``; in a clone without the tag, the commit named in the latest
release section of CHANGELOG.md) is checked out as a temporary git worktree (detached, removed at the end unless
``--keep``, which reuses it on the next run so that its numba cache stays warm). Both trees run in processes of their
own with this venv's interpreter, ``PYTHONPATH`` pointing at the tree and a numba cache folder per tree
(:mod:`abtrees`, the machinery of ``bench_many_body_ab.py``), compile excluded (a warm-up first). Round after round,
every measure runs on the base, then on this tree, so both see the same machine load:

- ``many-body``: the engine (``Engine.run_chunk``, chunks of a warmed elastic gas, nu = 0.22, calendar queue) for
  smooth (eta = 1) and rough (eta = -1) disks at N = 1024 (and 16384 with ``--n16k``); collisions/s;
- ``mc``: the Monte Carlo trial kernel (``core.monte_carlo.run_chunk`` of one chunk without candidates kept, at the
  paper's point r = 0.1, eta = 0.05, I = 1.5), trials/s;
- ``probability``: the whole process ``collapse probability --r 0.1 --eta 0.05 --trials T --workers 1`` (default
  verification), trials per wall second;
- ``region``: the scan ``core.region.collapse_region`` of the default grid (201 eta x 181 theta, I = 1.5), and the
  whole process ``collapse region --I 1.5``, grid points per second; one thread each (``NUMBA_NUM_THREADS=1``).

Printed per measure: each tree's median rate, the ratio of medians (this tree / base) and the median of the
per-round ratios (robust to slow drifts of a shared machine's load), per CPU second (the fair figure on a shared
machine) and per wall second (what a user sees; on a quiet machine the two agree). The default run takes ~5-10 minutes on a
loaded 2-core machine (cold caches add the compiles); ``--quick`` (3 rounds, smaller pieces) ~2-3 minutes.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import abtrees  # noqa: E402
import bench_many_body_ab  # noqa: E402

HERE = Path(__file__).resolve().parent.parent
#: The default base: the last release tag, and the commit CHANGELOG names for it when a clone lacks the tag.
DEFAULT_BASE = "v0.2.0"
ONE_THREAD = {"NUMBA_NUM_THREADS": "1"}

#: The Monte Carlo kernel worker: argv trials per timed chunk. One scene; each answer is trials/s of a new chunk.
MC_WORKER = r"""
import json, sys
from collapsecli.core import monte_carlo as mc
from collapsecli.core.params import CollisionParams
trials = int(sys.argv[1])
spec = dict(params=CollisionParams(0.1, 0.05, 1.5), recipe=mc.TrialRecipe(), seed=0, chunk=0, chunk_size=trials,
            n_trials=trials, capacity=0)
mc.run_chunk(mc.ChunkSpec(**{**spec, "n_trials": 1000}))  # compile or load
print(json.dumps(["mc kernel"]), flush=True)
def piece(chunk):
    mc.run_chunk(mc.ChunkSpec(**{**spec, "chunk": chunk}))
    return trials
for chunk, line in enumerate(sys.stdin, start=1):
    with_times(lambda: piece(chunk))
"""

#: The region scan worker: the default grid of ``collapse region --I 1.5``; grid points/s.
REGION_WORKER = r"""
import json, sys
import numpy as np
from collapsecli.core import region as rg
grid = rg.RegionGrid(np.round(np.arange(-1.0, 1.0 + 1e-9, 0.01), 12), np.arange(0.0, 181.0, 1.0), 1.5)
rg.collapse_region(rg.RegionGrid([0.5], [10.0], 1.5))  # compile or load
print(json.dumps(["region kernel"]), flush=True)
def piece():
    rg.collapse_region(grid)
    return grid.size
for line in sys.stdin:
    with_times(piece)
"""
REGION_POINTS = 201 * 181


def git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(HERE), *args], check=True, capture_output=True, text=True).stdout.strip()


def release_commit(text: str) -> str | None:
    """The commit named in the latest release section of a CHANGELOG text ("(commit abc1234)"), the fallback base;
    None if that section names none."""
    for section in re.split(r"^## \[", text, flags=re.M)[1:]:
        if section.startswith("Unreleased"):
            continue
        found = re.search(r"\(commit ([0-9a-f]{7,40})\)", section)
        return found.group(1) if found else None
    return None


def resolve_base(rev: str | None) -> str:
    """The full commit hash of ``rev`` (default: the release tag, else CHANGELOG's release commit)."""
    candidates = [rev] if rev else [DEFAULT_BASE, release_commit((HERE / "CHANGELOG.md").read_text())]
    for candidate in filter(None, candidates):
        try:
            return git("rev-parse", "--verify", "--quiet", f"{candidate}^{{commit}}")
        except subprocess.CalledProcessError:
            if rev:
                raise SystemExit(f"bench_compare: --base {rev!r} is not a revision of this repository") from None
    raise SystemExit("bench_compare: neither v0.2.0 nor CHANGELOG's release commit is in this clone")


def base_worktree(commit: str) -> Path:
    """A detached worktree of ``commit`` in the temporary folder (an existing one of that commit is reused)."""
    path = Path(tempfile.gettempdir()) / f"collapse-bench-base-{commit[:12]}"
    if (path / "collapsecli").is_dir():
        return path
    git("worktree", "add", "--detach", str(path), commit)
    return path


def measures(trees: list[str], args) -> tuple[dict, list, dict]:
    """``{name: measure(tree)}`` for :func:`abtrees.interleave`, the workers to close, and each measure's unit."""
    table, workers, units = {}, [], {}
    if "many-body" in args.only:
        for n in [1024] + ([16384] if args.n16k else []):
            m, w = bench_many_body_ab.engine_measures(trees, n, args.collisions, args.queues)
            table.update(m)
            workers += w
            units.update({name: "coll/s" for name in m})
    if "mc" in args.only:
        mc = {tree: abtrees.Worker(tree, MC_WORKER, args.trials) for tree in trees}
        table["mc kernel (r=0.1, eta=0.05)"] = lambda tree: mc[tree].time("mc kernel")
        workers += mc.values()
        units["mc kernel (r=0.1, eta=0.05)"] = "trials/s"
    if "probability" in args.only:
        argv = ["probability", "--r", "0.1", "--eta", "0.05", "--trials", str(args.process_trials), "--workers", "1",
                "-q"]
        name = f"collapse probability {args.process_trials:g} trials"
        table[name] = lambda tree: abtrees.whole_process(tree, argv, args.process_trials)
        units[name] = "trials/s"
    if "region" in args.only:
        region = {tree: abtrees.Worker(tree, REGION_WORKER, env=ONE_THREAD) for tree in trees}
        table["region kernel (1 thread)"] = lambda tree: region[tree].time("region kernel")
        workers += region.values()
        table["collapse region --I 1.5 (1 thread)"] = lambda tree: abtrees.whole_process(
            tree, ["region", "--I", "1.5", "-q"], REGION_POINTS, env=ONE_THREAD)
        units.update({"region kernel (1 thread)": "points/s", "collapse region --I 1.5 (1 thread)": "points/s"})
    return table, workers, units


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default=None, help="git revision to compare with (default: tag v0.2.0)")
    ap.add_argument("--quick", action="store_true", help="3 rounds of smaller pieces (~2-3 minutes)")
    ap.add_argument("--rounds", type=int, default=None, help="interleaved rounds (default 7, --quick 3)")
    ap.add_argument("--n16k", action="store_true", help="also the many-body engine at N = 16384")
    ap.add_argument("--queues", choices=("calendar", "heap", "both"), default="calendar")
    ap.add_argument("--only", default="many-body,mc,probability,region",
                    help="comma-separated subset of many-body, mc, probability, region")
    ap.add_argument("--keep", action="store_true", help="keep the base worktree (a rerun reuses its numba cache)")
    args = ap.parse_args()
    args.only = set(args.only.split(","))
    unknown = args.only - {"many-body", "mc", "probability", "region"}
    if unknown:
        ap.error(f"--only: unknown part(s) {', '.join(sorted(unknown))}")
    args.queues = ["calendar", "heap"] if args.queues == "both" else [args.queues]
    args.rounds = args.rounds or (3 if args.quick else 7)
    args.collisions = 150_000 if args.quick else 400_000
    args.trials = 100_000 if args.quick else 300_000
    args.process_trials = 500_000 if args.quick else 2_000_000
    commit = resolve_base(args.base)
    base = base_worktree(commit)
    trees = [str(base), str(HERE)]
    labels = {str(base): f"base {args.base or DEFAULT_BASE} ({commit[:7]})", str(HERE): "this tree"}
    print(f"bench_compare: this tree {HERE} against {labels[str(base)]}, {args.rounds} interleaved rounds "
          f"(warm-up and compiles first, excluded)", flush=True)
    try:
        table, workers, units = measures(trees, args)
        rates = abtrees.interleave(table, trees, args.rounds)
        for w in workers:
            w.close()
        for clock in abtrees.CLOCKS:
            print(f"per {clock} second (this tree / base):")
            for name in table:
                abtrees.report(rates, [name], trees, labels, unit=units[name], clock=clock)
    finally:
        if not args.keep:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(base)], check=False,
                           capture_output=True)


if __name__ == "__main__":
    main()
