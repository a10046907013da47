"""Interleaved A/B timing of source trees: the shared machinery of ``bench_many_body_ab.py`` and ``bench_compare.py``.

A *tree* is a folder holding a ``collapsecli`` package (a checkout or a git worktree). Each tree runs in processes of
its own (``PYTHONPATH`` = the tree, the interpreter of this venv) with its own numba cache folder, so trees never
share machine code. Two kinds of measurement:

- :class:`Worker`: one long-lived process per tree that builds its scenes and warms them up (compiling if its cache
  is cold: excluded from the timing), prints the JSON list of its scene names, then answers each scene name read
  on stdin with the JSON pair ``[work, seconds]`` of one timed piece of work (:data:`TIMER`);
- :func:`whole_process`: one whole ``python -m collapsecli ...`` process of a tree.

Every measure gives two rates: per wall second and per CPU second (user + system time of the process doing the
work: the worker, or the whole process and its children). On a quiet machine they agree; on a machine shared with
other jobs the CPU-second rate is the fairer one (a time-shared process is not charged for the others' slices),
the wall rate the one a user sees.

:func:`interleave` runs round after round, each round every scene on every tree in turn (A, B, A, B, ...), so all
trees see the same machine load; :func:`report` prints per scene and tree the median rate, the ratio of medians to
the base tree and the median of the per-round ratios (robust to slow drifts of a shared machine's load).
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

#: Worker-side timing, for the worker scripts: ``with_times(f)`` runs ``f()`` (which returns the work done) and
#: prints ``[work / wall seconds, work / CPU seconds]``.
TIMER = r"""
import json as _json, time as _time
def with_times(work):
    w0, c0 = _time.perf_counter(), _time.process_time()
    done = work()
    w1, c1 = _time.perf_counter(), _time.process_time()
    print(_json.dumps([done / (w1 - w0), done / max(c1 - c0, 1e-9)]), flush=True)
"""
CLOCKS = ("cpu", "wall")


def cache_folder(tree: str) -> str:
    """The numba cache folder of ``tree`` (kept between runs in the temporary folder: a second run compiles nothing)."""
    return os.path.join(tempfile.gettempdir(), "bench_ab_cache_" + os.path.abspath(tree).strip("/").replace("/", "_"))


def tree_env(tree: str, **extra: str) -> dict:
    """Environment of a process of ``tree``: its package first on the path, its own numba cache, no compile notice."""
    env = {**os.environ, "PYTHONPATH": os.path.abspath(tree), "NUMBA_CACHE_DIR": cache_folder(tree),
           "COLLAPSE_COMPILE_NOTICE": "0", **extra}
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


class Worker:
    """A long-lived process of ``tree`` running ``script`` (Python source, the protocol of the module docstring)."""

    def __init__(self, tree: str, script: str, *args: str, env: dict | None = None):
        self.tree = tree
        self.process = subprocess.Popen([sys.executable, "-c", TIMER + script, *map(str, args)],
                                        env={**tree_env(tree), **(env or {})}, stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, text=True, cwd=tempfile.gettempdir())
        line = self.process.stdout.readline()
        if not line:
            raise SystemExit(f"the worker of {tree} failed to start (see its error above)")
        self.scenes = json.loads(line)

    def time(self, scene: str) -> dict:
        """``{"wall": rate, "cpu": rate}`` of one timed piece of ``scene``."""
        self.process.stdin.write(scene + "\n")
        self.process.stdin.flush()
        line = self.process.stdout.readline()
        if not line:
            raise SystemExit(f"the worker of {self.tree} stopped at scene {scene!r} (see its error above)")
        wall, cpu = json.loads(line)
        return {"wall": float(wall), "cpu": float(cpu)}

    def close(self) -> None:
        self.process.stdin.close()
        self.process.wait()


def whole_process(tree: str, argv: list[str], work: float, env: dict | None = None) -> dict:
    """``work`` per wall and per CPU second of one ``collapse ARGV`` process of ``tree`` (its exit must be 0)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "collapsecli", *argv], env=tree_env(tree, **(env or {})),
                         capture_output=True,
                         text=True, stdin=subprocess.DEVNULL, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f"{tree}: collapse {' '.join(argv)} failed (exit {run.returncode}): {run.stderr.strip()}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall": work / wall, "cpu": work / max(cpu, 1e-9)}


def interleave(measures: dict, trees: list[str], rounds: int) -> dict:
    """``{(name, tree): [rates per round]}``: each round runs ``measures[name](tree)`` for every name, tree by tree."""
    rates = {(name, tree): [] for name in measures for tree in trees}
    for _ in range(rounds):
        for name, measure in measures.items():
            for tree in trees:
                rates[name, tree].append(measure(tree))
    return rates


def report(rates: dict, names: list[str], trees: list[str], labels: dict | None = None, unit: str = "/s",
           clock: str = "cpu") -> None:
    """Per name and tree: median rate, ratio of medians and median round ratio against ``trees[0]``, by ``clock``
    ("cpu" or "wall")."""
    labels = labels or {}
    width = max(len(labels.get(t, t)) for t in trees)
    for name in names:
        base = [x[clock] for x in rates[name, trees[0]]]
        for tree in trees:
            r = [x[clock] for x in rates[name, tree]]
            rounds = [a / b for a, b in zip(r, base)]
            print(f"  {name:36s} {labels.get(tree, tree):{width}s}  median {statistics.median(r):10.4g} {unit}   "
                  f"ratio of medians {statistics.median(r) / statistics.median(base):.3f}   "
                  f"median round ratio {statistics.median(rounds):.3f}", flush=True)
