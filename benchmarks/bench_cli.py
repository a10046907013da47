"""The CLI against its engine: does a whole ``collapse`` process run at the speed of the core it drives?

Run:  .venv/bin/python benchmarks/bench_cli.py            (several minutes)
      .venv/bin/python benchmarks/bench_cli.py --quick    (small sizes, about a minute on an idle machine)

Side by side in one run, round-robin (engine, then CLI, ``--repeats`` times) so both see the same machine load,
medians of the repeats, compile excluded (one untimed warm-up of each first):

1. many-body, elastic smooth gas (r = 1, eta = 1, nu = 0.22) at N = 1024 and N = 16384: the engine's
   collisions/s measured the way ``bench_many_body.py`` does (its own function: chunks of a warmed engine),
   against ``collapse many-body --n N --r 1 --eta 1 --max-collisions M``: the run phase's own rate (reported by
   the CLI) and the whole process (M / wall time of the process, start-up, placement and outputs included).
   Also the same run done by the engine alone in this process (the command's scene and collisions, its
   ``run_chunk`` calls only): engine seconds / whole-process seconds per round, in wall and in CPU seconds (the
   CPU ratio is the fairer one on a shared machine), medians of the rounds.
   Target (issue 15): the whole process within 5% of the engine (ratio >= 0.95). ``--n N`` (repeatable) picks the
   sizes; ``--baseline TREE`` also runs that checkout's whole process in every round (order alternating) and gives
   its ratios against the same engine measure. The package's bytecode is compiled first (``compileall``).
2. probability at the paper's point (r = 0.1, eta = 0.05): trials/s of the trial kernel on one core
   (``bench_probability.py``'s one-core measure) against ``collapse probability ... --workers 1``.
3. region --I 1.5: the core call ``collapse_region`` on the default grid against the whole process.
4. Start-up: ``collapse region --I 1.5`` cold (an empty numba cache, ``NUMBA_CACHE_DIR`` pointed at a fresh folder:
   every kernel it needs compiles) and warm (the same cache again), and ``collapse --help``.
   Targets (issue 15): cold < 8 s, warm < 3 s on a quiet machine.
4b. ``--only region-start-up [--baseline TREE]``: ``collapse region --I 1.5`` cold and warm, with and without
   ``--out``, for this tree and (interleaved) for an older checkout TREE, medians and best of the rounds and the
   ratio after/before side by side (about 4 cold compiles per round and tree: ~10 minutes on a loaded machine).
5. Phases (``--only phases``): where the wall time of a whole ``collapse probability`` (2e6 trials at the paper's
   point, with and without verification) and ``collapse region`` (default and a 4x finer grid) process goes:
   interpreter, imports, kernel load from the cache, compute (the same core call in a warm process), the rest
   (parsing, report, files; and the interpreter's own teardown at exit, ~0.4-1 s with numba and scipy loaded),
   with compute / whole as the median of per-round ratios.
6. ``--large-n N`` (heavy; not in the default run): the phases of a single ``collapse many-body --n N --r 1
   --eta 1 --max-collisions M --out DIR`` timed one by one in this process with the functions the command calls
   (placement, engine build, run, checkpoint, each table file, each figure), then the whole process itself with
   its peak memory. Target: the whole process within 1.5x the run phase at N = 1e6.

The machine may be shared: absolute figures are noisy, the ratios (measured side by side) less so.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_many_body  # noqa: E402  (the engine measure, shared rather than copied)

from collapsecli.core import many_body as mb_core  # noqa: E402
from collapsecli.core import monte_carlo as mc  # noqa: E402
from collapsecli.core import region as rg  # noqa: E402
from collapsecli.core.params import CollisionParams  # noqa: E402

PAPER = CollisionParams(0.1, 0.05, 1.5)
ENGINE_CHUNK = 200_000  # collisions per timed engine chunk (as bench_many_body.py)


def cli(*argv: str, cpu: list | None = None, tree: Path | None = None) -> tuple[float, dict | None]:
    """Wall seconds of one whole ``collapse`` process (``--format json -q``) and its JSON record (or None); its CPU
    seconds (user + system, the process and its children) are appended to ``cpu`` if given. ``tree``: run the
    sources of that checkout instead (``PYTHONPATH``)."""
    env = {**os.environ, "COLLAPSE_COMPILE_NOTICE": "0", **({"PYTHONPATH": str(tree)} if tree is not None else {})}
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # `python -m` puts the working folder first on sys.path: run another tree from inside it
    run = subprocess.run([sys.executable, "-m", "collapsecli", *argv, "-q", "--format", "json"], env=env,
                         capture_output=True, text=True, stdin=subprocess.DEVNULL,
                         cwd=None if tree is None else str(tree))
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if cpu is not None:
        cpu.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
    if run.returncode != 0:
        raise SystemExit(f"collapse {' '.join(argv)} failed (exit {run.returncode}): {run.stderr.strip()}")
    try:
        record = json.loads(run.stdout)
    except ValueError:
        record = None
    return wall, record


#: The CLI's default seed: the same-run engine measure runs the command's own scene.
CLI_SEED = 0


def same_run_engine(n: int, collisions: int) -> tuple[float, float]:
    """Wall and CPU seconds of the engine alone (its ``run_chunk`` calls, kernels already loaded) doing the run of
    ``collapse many-body --n n --r 1 --eta 1 --max-collisions collisions``: the same scene (default seed and nu), the
    same collisions (the events do not depend on how the run is cut into chunks)."""
    params = CollisionParams(1.0, 1.0, 1.5)
    eng = mb_core.Engine(mb_core.initial_state(n, bench_many_body.NU, seed=CLI_SEED, rotating=False), params)
    w0, c0 = time.perf_counter(), time.process_time()
    left = collisions
    while left > 0:
        step = min(left, 1_000_000)
        eng.run_chunk(step, 10 ** 12, 1e-300)
        left -= step
    return time.perf_counter() - w0, time.process_time() - c0


def byte_compile(tree: Path) -> None:
    """Write the bytecode of the package in ``tree`` (``compileall``), as an installed wheel has it: with
    PYTHONDONTWRITEBYTECODE set (or a read-only tree) every process would otherwise compile the ~40 modules of a
    command from source, ~0.1-0.4 s of its start-up that no installed copy pays."""
    import compileall

    compileall.compile_dir(str(tree / "collapsecli"), quiet=1)


def many_body(n: int, collisions: int, repeats: int, baseline: Path | None = None) -> dict:
    """The engine against the whole ``collapse many-body`` process (module doc, part 1); with ``baseline`` (a
    checkout of older code) that tree's whole process too, in every round beside this tree's, and its ratios
    against the same engine measure (fair while the engine's kernels are the same in both trees)."""
    argv = ("many-body", "--n", str(n), "--r", "1", "--eta", "1", "--max-collisions", str(collisions))
    for tree in (None,) if baseline is None else (None, baseline):
        cli(*argv[:-1], str(min(collisions, 20_000)), tree=tree)  # warm-up: compile or load the kernels
    same_run_engine(n, 1000)  # load the engine's kernels in this process
    engine, run_phase, whole, same_wall, same_cpu, cli_wall, cli_cpu = [], [], [], [], [], [], []
    base_wall, base_cpu = [], []
    for k in range(repeats):
        if baseline is not None and k % 2 == 1:  # the order of the trees alternates from round to round
            base_wall.append(cli(*argv, cpu=base_cpu, tree=baseline)[0])
        engine.append(bench_many_body.rates_side_by_side([n], ENGINE_CHUNK, 3)[n][0])
        wall, cpu = same_run_engine(n, collisions)
        same_wall.append(wall)
        same_cpu.append(cpu)
        wall, record = cli(*argv, cpu=cli_cpu)
        cli_wall.append(wall)
        done = int(record.get("collisions", collisions)) if record else collisions
        whole.append(done / wall)
        if record and record.get("collisions_per_second"):
            run_phase.append(float(record["collisions_per_second"]))
        if baseline is not None and k % 2 == 0:
            base_wall.append(cli(*argv, cpu=base_cpu, tree=baseline)[0])
        print(f"  N={n}: engine (same run) {same_wall[-1]:.2f} s wall {same_cpu[-1]:.2f} s CPU; whole process "
              f"{wall:.2f} s wall {cli_cpu[-1]:.2f} s CPU" + (f"; baseline whole process {base_wall[-1]:.2f} s wall "
                                                              f"{base_cpu[-1]:.2f} s CPU" if base_wall else ""),
              flush=True)
    out = {"engine": statistics.median(engine), "run": statistics.median(run_phase) if run_phase else float("nan"),
           "whole": statistics.median(whole), "engine_all": engine, "whole_all": whole,
           "same_run": {"wall": statistics.median(e / c for e, c in zip(same_wall, cli_wall)),
                        "cpu": statistics.median(e / c for e, c in zip(same_cpu, cli_cpu))}}
    if baseline is not None:
        out["baseline_same_run"] = {"wall": statistics.median(e / c for e, c in zip(same_wall, base_wall)),
                                    "cpu": statistics.median(e / c for e, c in zip(same_cpu, base_cpu))}
    return out


def driver_against_engine(n: int, collisions: int, repeats: int) -> dict:
    """collisions/s of the run driver (``mb.simulate``: chunks sized by wall time, energy samples, progress
    reports) against bare ``Engine.run_chunk`` calls, alternating in this process from fresh scenes: the CLI's run
    phase without the process start-up."""
    params = CollisionParams(1.0, 1.0, 1.5)
    engine, driver = [], []
    for k in range(repeats):
        eng = mb_core.Engine(mb_core.initial_state(n, bench_many_body.NU, seed=k, rotating=False), params)
        t0 = time.perf_counter()
        eng.run_chunk(collisions, 10 ** 12, 1e-300)
        engine.append(collisions / (time.perf_counter() - t0))
        result = mb_core.simulate(params, mb_core.initial_state(n, bench_many_body.NU, seed=k, rotating=False),
                                  mb_core.RunSettings(max_collisions=collisions))
        driver.append(result.collisions / result.wall_time)
    return {"engine": statistics.median(engine), "driver": statistics.median(driver)}


def probability(trials: int, repeats: int) -> dict:
    spec = mc.ChunkSpec(params=PAPER, recipe=mc.TrialRecipe(), seed=0, chunk=0, chunk_size=trials,
                        n_trials=trials, capacity=mc.DEFAULT_VERIFY_MAX)
    mc.run_chunk(mc.ChunkSpec(**{**spec.__dict__, "n_trials": 10}))  # warm-up
    argv = ("probability", "--r", str(PAPER.r), "--eta", str(PAPER.eta), "--trials", str(trials), "--workers", "1")
    cli(*argv[:5], "--trials", "1000", "--workers", "1")  # warm-up
    kernel, whole = [], []
    for k in range(repeats):
        t0 = time.perf_counter()
        mc.run_chunk(mc.ChunkSpec(**{**spec.__dict__, "chunk": k}))
        kernel.append(trials / (time.perf_counter() - t0))
        wall, _ = cli(*argv)
        whole.append(trials / wall)
    return {"engine": statistics.median(kernel), "whole": statistics.median(whole), "engine_all": kernel,
            "whole_all": whole}


def region(eta: str, theta: str, repeats: int) -> dict:
    from collapsecli.cli.eigen import grid_values  # the CLI's own parser of ranges, so both grids are the same

    grid = rg.RegionGrid(grid_values(eta, "eta"), grid_values(theta, "theta"), 1.5)
    rg.collapse_region(rg.RegionGrid([0.5], [10.0], 1.5))  # warm-up
    argv = ("region", "--I", "1.5", "--eta", eta, "--theta", theta)
    cli("region", "--I", "1.5", "--eta", "0.5", "--theta", "10")
    core, whole = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rg.collapse_region(grid)
        core.append(time.perf_counter() - t0)
        # the plain command (its summary table on stderr), as a user runs it: --format json would add the
        # formatting of ~7 MB of records to stdout, which is not the command's own cost
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "collapsecli", *argv], stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, check=True,
                       env={**os.environ, "COLLAPSE_COMPILE_NOTICE": "0"})
        whole.append(time.perf_counter() - t0)
    return {"engine": grid.size / statistics.median(core), "whole": grid.size / statistics.median(whole),
            "core_s": statistics.median(core), "whole_s": statistics.median(whole), "points": grid.size}


#: Child process of the phase table: the command module's imports, then the first (small) core call, which loads
#: the command's kernels from the numba cache; prints both durations as JSON.
_PHASE_CHILD = """
import json, sys, time
t0 = time.perf_counter()
import collapsecli.cli.app
import collapsecli.cli.{module}
from collapsecli.core import monte_carlo as mc, region as rg
from collapsecli.core.params import CollisionParams
t1 = time.perf_counter()
{load}
t2 = time.perf_counter()
print(json.dumps({{"imports": t1 - t0, "kernel load": t2 - t1}}))
"""
_LOAD = {
    "probability": "mc.estimate_probabilities(mc.ProbabilityRun((CollisionParams(0.1, 0.05, 1.5),), trials=3000, "
                   "verify={verify}))",
    "region": "rg.collapse_region(rg.RegionGrid([0.5], [10.0], 1.5))",
}


def _wall(argv, env=None) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, check=True,
                   env={**os.environ, "COLLAPSE_COMPILE_NOTICE": "0", **(env or {})})
    return time.perf_counter() - t0


def phases(command: str, argv: tuple, core, repeats: int, load_args: dict | None = None) -> dict:
    """Where the wall time of one whole ``collapse`` process goes, medians of ``repeats`` interleaved rounds:
    interpreter start (``python -c pass``), imports of the app and the command's module, kernel load from the
    numba cache (the first small core call in a fresh process, its own compute negligible), compute (the same core
    call as the command's, in this warm process: ``core()``), and the rest (option parsing, the report, files,
    figures: whole - the others). Also returns ``core/whole``, the command's ratio against its core."""
    child = _PHASE_CHILD.format(module=command.replace("-", "_"),
                                load=_LOAD[command].format(**(load_args or {})))
    core()  # warm
    _wall([sys.executable, "-m", "collapsecli", *argv])
    rows: dict = {k: [] for k in ("interpreter", "imports", "kernel load", "compute", "whole")}
    for _ in range(repeats):
        rows["interpreter"].append(_wall([sys.executable, "-c", "pass"]))
        out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, check=True,
                             env={**os.environ, "COLLAPSE_COMPILE_NOTICE": "0"})
        child_t = json.loads(out.stdout.strip().splitlines()[-1])
        rows["imports"].append(child_t["imports"])
        rows["kernel load"].append(child_t["kernel load"])
        t0 = time.perf_counter()
        core()
        rows["compute"].append(time.perf_counter() - t0)
        rows["whole"].append(_wall([sys.executable, "-m", "collapsecli", *argv]))
    med = {k: statistics.median(v) for k, v in rows.items()}
    med["rest (parse, report, files)"] = med["whole"] - med["interpreter"] - med["imports"] - med["kernel load"] \
        - med["compute"]
    med["compute / whole"] = statistics.median(np.array(rows["compute"]) / np.array(rows["whole"]))
    return med


def print_phases(title: str, med: dict) -> None:
    print(f"\n{title}")
    for name in ("interpreter", "imports", "kernel load", "compute", "rest (parse, report, files)", "whole"):
        print(f"  {name:<30} {med[name]:>8.2f} s  {100 * med[name] / med['whole']:>5.1f}%")
    print(f"  {'compute / whole':<30} {med['compute / whole']:>8.3f}   (median of the per-round ratios)")


def phase_tables(repeats: int, quick: bool) -> None:
    """The user's view of ``probability`` and ``region``: phase tables of whole processes at useful sizes."""
    from collapsecli.core.backend import SerialBackend

    trials = 200_000 if quick else 2_000_000
    for verify in (True, False):
        run = mc.ProbabilityRun((PAPER,), trials=trials, verify=verify)
        argv = ("probability", "--r", str(PAPER.r), "--eta", str(PAPER.eta), "--trials", str(trials), "--workers",
                "1", "-q") + (() if verify else ("--no-verify",))
        med = phases("probability", argv, lambda: mc.estimate_probabilities(run, SerialBackend()), repeats,
                     {"verify": verify})
        print_phases(f"collapse {' '.join(argv)}  ({trials / med['whole']:.4g} trials/s whole process)", med)
    from collapsecli.cli.eigen import grid_values

    grids = [("-1:1:0.01", "0:180:1", "default grid")] + ([] if quick else [("-1:1:0.005", "0:180:0.5", "fine grid")])
    for eta, theta, label in grids:
        grid = rg.RegionGrid(grid_values(eta, "eta"), grid_values(theta, "theta"), 1.5)
        argv = ("region", "--I", "1.5", "--eta", eta, "--theta", theta, "-q")
        med = phases("region", argv, lambda: rg.collapse_region(grid), repeats)
        print_phases(f"collapse {' '.join(argv)}  ({label}, {grid.size} points)", med)
        with_out = []
        import tempfile
        for _ in range(max(1, repeats // 2)):
            with tempfile.TemporaryDirectory() as folder:
                with_out.append(_wall([sys.executable, "-m", "collapsecli", *argv, "--out", folder]))
        print(f"  with --out DIR (region.csv, fig3_region.png, metadata.json): {statistics.median(with_out):.2f} s")


def start_up(repeats: int) -> dict:
    """Cold and warm wall seconds of ``collapse region --I 1.5`` (default grid) and of ``collapse --help``."""
    import shutil
    import tempfile

    argv = [sys.executable, "-m", "collapsecli", "region", "--I", "1.5", "-q", "--format", "json"]
    cold, warm, helps = [], [], []
    for _ in range(repeats):
        cache = tempfile.mkdtemp(prefix="collapse-bench-cache-")
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "COLLAPSE_COMPILE_NOTICE": "0"}
        try:
            for into in (cold, warm):
                t0 = time.perf_counter()
                subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
                into.append(time.perf_counter() - t0)
        finally:
            shutil.rmtree(cache, ignore_errors=True)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "collapsecli", "--help"], stdout=subprocess.DEVNULL, check=True)
        helps.append(time.perf_counter() - t0)
    return {"cold": statistics.median(cold), "warm": statistics.median(warm), "help": statistics.median(helps),
            "cold_all": cold, "warm_all": warm}


#: The source tree this benchmark belongs to (``after`` in the start-up comparison).
ROOT = Path(__file__).resolve().parents[1]
#: The four start-up cases of ``collapse region --I 1.5`` (default grid): cache state and whether --out is given.
REGION_START_UP_CASES = (("cold", False), ("warm", False), ("cold --out", True), ("warm --out", True))


def _region_process(tree: Path, cache: str, out: bool) -> float:
    """Wall seconds of one whole ``collapse region --I 1.5`` process run from the sources in ``tree`` with the numba
    cache in ``cache`` (optionally writing ``--out`` into a temporary folder)."""
    import tempfile

    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": cache, "COLLAPSE_COMPILE_NOTICE": "0"}
    argv = [sys.executable, "-m", "collapsecli", "region", "--I", "1.5", "-q"]
    with tempfile.TemporaryDirectory(prefix="collapse-bench-out-") as folder:
        t0 = time.perf_counter()
        subprocess.run(argv + (["--out", folder] if out else []), env=env, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, check=True, cwd=folder)
        return time.perf_counter() - t0


def region_start_up(repeats: int, baseline: Path | None) -> dict:
    """Cold (an empty numba cache) and warm whole-process seconds of ``collapse region --I 1.5``, without and with
    ``--out``, for this tree (``after``) and, given ``baseline`` (a checkout of the code before), for that tree
    (``before``): ``repeats`` rounds, each running every variant and case once, the order of the variants
    alternating from round to round so both see the same load. A cold run gets a fresh ``NUMBA_CACHE_DIR``; the warm
    run after it reuses that cache. Returns ``{variant: {case: [seconds per round]}}`` and the load averages."""
    import shutil
    import tempfile

    variants = [("after", ROOT)] + ([("before", baseline)] if baseline is not None else [])
    times = {name: {case: [] for case, _ in REGION_START_UP_CASES} for name, _ in variants}
    loads = [os.getloadavg()[0]]
    for k in range(repeats):
        for name, tree in (variants if k % 2 == 0 else variants[::-1]):
            for out in (False, True):
                cache = tempfile.mkdtemp(prefix="collapse-bench-cache-")
                try:
                    for state in ("cold", "warm"):
                        times[name][state + (" --out" if out else "")].append(_region_process(tree, cache, out))
                finally:
                    shutil.rmtree(cache, ignore_errors=True)
        loads.append(os.getloadavg()[0])
        # one line per round as it ends, so that a run cut short still shows what it measured
        print(f"  round {k + 1}: " + "; ".join(f"{name} " + ", ".join(f"{case} {times[name][case][-1]:.2f}"
                                                                      for case, _ in REGION_START_UP_CASES)
                                             for name, _ in variants) + f" s; load {loads[-1]:.1f}", flush=True)
    return {"times": times, "loads": loads}


def print_region_start_up(st: dict) -> None:
    times, loads = st["times"], st["loads"]
    names = list(times)
    print(f"\nstart-up of collapse region --I 1.5 (default grid), {len(times[names[0]]['cold'])} interleaved rounds; "
          f"load average {min(loads):.1f}..{max(loads):.1f} (2 cores: read the ratios); targets cold < 8 s, warm < 3 s "
          "on a quiet machine")
    head = "".join(f"{n + ' median':>14}{n + ' best':>13}" for n in names)
    print(f"  {'case':<12}{head}" + (f"{'after/before':>14}{'(best)':>8}" if "before" in times else ""))
    for case, _ in REGION_START_UP_CASES:
        row = "".join(f"{statistics.median(times[n][case]):>14.2f}{min(times[n][case]):>13.2f}" for n in names)
        if "before" in times:
            ratios = np.array(times["after"][case]) / np.array(times["before"][case])
            row += f"{statistics.median(ratios):>14.3f}{min(times['after'][case]) / min(times['before'][case]):>8.3f}"
        print(f"  {case:<12}{row}")


def large_n_phases(n: int, collisions: int, folder: Path) -> dict:
    """Seconds of each phase of one elastic ``many-body --n N --out DIR`` run, timed apart in this process with the
    functions the command calls, in the command's order; the files go to ``folder``."""
    from collapsecli import io
    from collapsecli import plot
    from collapsecli.core import many_body as mb
    from collapsecli.plot import many_body as plot_mb

    folder.mkdir(parents=True, exist_ok=True)
    params = CollisionParams(1.0, 1.0, 1.5)
    settings = mb.RunSettings(max_collisions=collisions)
    t: dict = {}
    t0 = time.perf_counter()
    scene = mb.initial_state(n, mb.DEFAULT_NU, seed=0, inertia=1.5, rotating=params.rotating)
    t["placement"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    engine = mb.Engine(scene, params, ring=settings.keep_events, rescale=settings.rescale)
    t["engine build"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    mb.save_checkpoint(folder / mb.CHECKPOINT_NAME, engine, {k: [] for k in mb.engine.SERIES}, 0.0, [], 0.0)
    t["checkpoint (one save)"] = time.perf_counter() - t0
    del engine
    t0 = time.perf_counter()
    result = mb.simulate(params, scene, settings)  # builds its own engine again (~ the build timed above)
    total = time.perf_counter() - t0
    t["run"] = result.wall_time  # the driver's own measure: the chunks
    t["simulate: engine + result"] = total - result.wall_time  # its own engine build, the final state and line
    for name, columns in result.tables().items():
        t0 = time.perf_counter()
        if name.endswith(".npz"):
            io.write_table(folder / name, columns)
        else:
            io.write_csv(folder / name, columns)
        t[name] = time.perf_counter() - t0
    title = f"N = {n}"
    for name, make in (("fig6.png", lambda: plot_mb.configuration_figure(result.state, result.line, result.events,
                                                                         title=title)),
                       ("cooling.png", lambda: plot_mb.energy_figure(result.energy, result.cooling_reference,
                                                                     title=title))):
        t0 = time.perf_counter()
        plot.save_figure(make(), folder / name)
        t[name] = time.perf_counter() - t0
    t["collisions/s (run)"] = result.collisions / t["run"]
    return t


def large_n_process(n: int, collisions: int, folder: Path) -> dict:
    """Wall seconds, peak memory (MiB, of the child) and the metadata timings of the whole command."""
    import resource

    argv = [sys.executable, "-m", "collapsecli", "many-body", "--n", str(n), "--r", "1", "--eta", "1",
            "--max-collisions", str(collisions), "-q", "--out", str(folder)]
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, check=True, env={**os.environ, "COLLAPSE_COMPILE_NOTICE": "0"})
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    meta = json.loads((folder / "metadata.json").read_text())
    sizes = {p.name: p.stat().st_size / 2 ** 20 for p in sorted(folder.iterdir()) if p.is_file()}
    return {"wall": wall, "peak_mib": peak, "timings": meta.get("timings_s", {}), "sizes_mib": sizes}


def large_n(n: int, collisions: int) -> None:
    import shutil
    import tempfile

    root = Path(tempfile.mkdtemp(prefix="collapse-bench-large-"))
    try:
        cli("many-body", "--n", "1024", "--r", "1", "--eta", "1", "--max-collisions", "2000")  # warm-up
        phases = large_n_phases(n, collisions, root / "phases")
        whole = large_n_process(n, collisions, root / "process")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"\nlarge N: many-body --n {n} --r 1 --eta 1 --max-collisions {collisions}, phases in this process (s):")
    for name, value in phases.items():
        print(f"  {name:<28} {value:>10.4g}")
    tm = whole["timings"]
    print(f"whole process: {whole['wall']:.2f} s wall, peak RSS {whole['peak_mib']:.0f} MiB; its metadata: run "
          f"{tm.get('run', float('nan')):.2f} s, total {tm.get('total', float('nan')):.2f} s; whole / run = "
          f"{whole['wall'] / tm.get('run', float('nan')):.2f} (target <= 1.5)")
    print("  files (MiB): " + ", ".join(f"{k} {v:.1f}" for k, v in whole["sizes_mib"].items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run; ratios less meaningful)")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--large-n", type=int, default=None, metavar="N",
                    help="only the large-N phase table at N disks (heavy: 1000000 needs ~1 GB and minutes)")
    ap.add_argument("--large-collisions", type=int, default=2_000_000)
    ap.add_argument("--only", choices=("many-body", "probability", "region", "start-up", "phases", "region-start-up"),
                    action="append",
                    help="run only these parts (repeatable; 'phases' is the phase table of probability and region; "
                    "'region-start-up' the cold/warm table of collapse region, with --baseline against older code)")
    ap.add_argument("--baseline", type=Path, default=None, metavar="TREE",
                    help="with --only region-start-up or many-body: a checkout of the code to compare with (e.g. `git "
                    "worktree add /tmp/main main`), timed interleaved with this tree")
    ap.add_argument("--n", type=int, action="append", default=None, dest="sizes",
                    help="many-body: only these N (repeatable; default 1024 and 16384)")
    args = ap.parse_args()
    if args.large_n:
        large_n(args.large_n, args.large_collisions)
        return
    if args.only == ["region-start-up"]:
        print_region_start_up(region_start_up(args.repeats or 5, args.baseline))
        return
    parts = set(args.only or ("many-body", "probability", "region", "phases", "start-up"))
    repeats = args.repeats or (2 if args.quick else 5)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} (shared: read the ratios); "
          f"{repeats} repeats, medians")
    rows = []
    if "many-body" in parts:
        sizes = ((1024, 200_000), (16384, 200_000)) if args.quick else ((1024, 10_000_000), (16384, 10_000_000))
        sizes = [(n, c) for n, c in sizes if args.sizes is None or n in args.sizes] + \
            [(n, sizes[0][1]) for n in (args.sizes or ()) if n not in dict(sizes)]
        for tree in (ROOT,) if args.baseline is None else (ROOT, args.baseline):
            byte_compile(tree)
        print("bytecode of the package compiled first (compileall), as an installed copy has it")
        for n, collisions in sizes:
            m = many_body(n, collisions, repeats, args.baseline)
            rows.append((f"many-body N={n}, {collisions:.0e} collisions", "collisions/s", m))
            d = driver_against_engine(n, min(collisions, 1_000_000), max(repeats, 2))
            print(f"in one process, N={n}: driver (simulate) {d['driver']:.4g} collisions/s, engine "
                  f"{d['engine']:.4g}: driver/engine {d['driver'] / d['engine']:.3f}")
    if "probability" in parts:
        trials = 50_000 if args.quick else 2_000_000
        rows.append((f"probability {trials:.0e} trials, 1 worker", "trials/s", probability(trials, repeats)))
    rg_row = None
    if "region" in parts:
        eta, theta = ("-1:1:0.05", "0:180:5") if args.quick else ("-1:1:0.01", "0:180:1")
        rg_row = region(eta, theta, repeats)
        rows.append((f"region --I 1.5, {rg_row['points']} points", "points/s", rg_row))
    if rows:
        print(f"\n{'case':<40} {'unit':<13} {'engine':>10} {'CLI run':>10} {'CLI whole':>10} {'whole/engine':>12}")
        for case, unit, m in rows:
            run = m.get("run", float("nan"))
            print(f"{case:<40} {unit:<13} {m['engine']:>10.4g} {run:>10.4g} {m['whole']:>10.4g} "
                  f"{m['whole'] / m['engine']:>12.3f}")
        for case, _unit, m in rows:
            if "engine_all" in m:
                print(f"  {case}: engine {_rates(m['engine_all'])}; whole {_rates(m['whole_all'])}")
            if "same_run" in m:
                print(f"  {case}: engine time of the same run / whole-process time, median of the rounds: "
                      f"{m['same_run']['wall']:.3f} (wall), {m['same_run']['cpu']:.3f} (CPU seconds)")
            if "baseline_same_run" in m:
                print(f"  {case}: the same for the baseline tree {args.baseline}: "
                      f"{m['baseline_same_run']['wall']:.3f} (wall), {m['baseline_same_run']['cpu']:.3f} (CPU seconds)")
    if rg_row is not None:
        print(f"\nregion: core call {rg_row['core_s']:.2f} s, whole process {rg_row['whole_s']:.2f} s")
    if "many-body" in parts:
        print("CLI run = the rate the command reports for its run phase; CLI whole = work / wall time of the whole "
              "process (start-up, placement, outputs included). Target: many-body whole/engine >= 0.95.")
    if "phases" in parts:
        phase_tables(repeats, args.quick)
    if "start-up" in parts:
        st = start_up(max(1, min(repeats, 3)))
        print(f"\nstart-up: collapse region --I 1.5 cold (empty numba cache) {st['cold']:.2f} s, warm "
              f"{st['warm']:.2f} s (targets 8 s / 3 s on a quiet machine); collapse --help {st['help']:.2f} s")
        print(f"  cold {_rates(st['cold_all'])} s; warm {_rates(st['warm_all'])} s")


def _rates(values) -> str:
    return ", ".join(f"{v:.4g}" for v in values)

if __name__ == "__main__":
    main()
