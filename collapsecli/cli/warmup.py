"""``collapse warmup``: compile every command's numba kernels into the cache, so that no real run pays for it.

numba compiles a kernel on its first call and caches the machine code (``cache=True``); later processes load it
in well under a second. Without a warm-up the first run of each command after an install (or after a change of
the kernel sources) is the slow one. Each step below is a tiny real run of one command in its own process, so
the kernels, their argument types and the cache are exactly those the command uses later.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Annotated

import typer

from collapsecli.cli.common import HumanStream
from collapsecli.core.errors import RunError

#: One tiny run per command that compiles kernels (eigen uses numpy only; tradeoff drives the same engines).
#: Each takes well under a second once compiled.
STEPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("region (linear theory)", ("region", "--eta", "0:1:0.5", "--theta", "0:120:60", "--scan", "20")),
    ("three-body", ("three-body", "--r", "0.1", "--eta", "0.05", "--theta", "84.8")),
    ("three-body, double-double", ("three-body", "--r", "0.1", "--eta", "0.05", "--theta", "84.8", "--digits", "dd",
                                   "--gap", "1e-25")),
    # r = 0.02, eta = 0 collapses in ~2% of trials: candidates, so the verification kernel compiles too
    ("probability (Monte Carlo, verification)", ("probability", "--r", "0.02", "--eta", "0", "--trials", "1000",
                                                 "--workers", "1")),
    # --verify-gap 1e-30 puts the first rung on triple-double, the climb's compiled arithmetic (few runs climb)
    ("probability, triple-double climb", ("probability", "--r", "0.02", "--eta", "0", "--trials", "1000",
                                          "--workers", "1", "--verify-gap", "1e-30")),
    ("many-body, rotating", ("many-body", "--n", "64", "--r", "0.7", "--eta", "0.3", "--max-collisions", "500")),
    ("many-body, smooth", ("many-body", "--n", "64", "--r", "0.7", "--eta", "1", "--max-collisions", "500")),
    # r = 0.2 collapses after ~70 collisions: its trigger is verified, so the isolated-cluster kernel compiles too
    ("many-body, verification", ("many-body", "--n", "64", "--r", "0.2", "--eta", "0.3", "--max-collisions",
                                 "3000")),
    # the 3D gas: one main loop with spins, one without (and the 3D placement, cells and queue kernels)
    ("many-body --dim 3, rotating", ("many-body", "--dim", "3", "--n", "64", "--r", "0.7", "--eta", "0.3",
                                     "--max-collisions", "500")),
    ("many-body --dim 3, smooth", ("many-body", "--dim", "3", "--n", "64", "--r", "0.7", "--eta", "1",
                                   "--max-collisions", "500")),
)
#: The start of the line the kernels print when they compile (collapsecli.kernels.jit.COMPILE_NOTICE).
NOTICE_PREFIX = "collapse: compiling kernels"
#: Seconds one step may take before it counts as hung (a cold compile on a loaded machine takes ~1 min).
STEP_TIMEOUT_S = 900

def write_bytecode() -> bool:
    """Compile the package's own modules to bytecode (``__pycache__/*.pyc``) once, as ``pip install`` does for a
    regular install. An editable install (``make install``) run with ``PYTHONDONTWRITEBYTECODE`` set (or from a
    read-only checkout) otherwise compiles ~70 modules from source in every ``collapse`` process: ~0.15 s of a
    many-body command's start-up (``benchmarks/bench_cli.py --only start-up``). Python checks each ``.pyc``
    against its source, so an edited module is recompiled as usual. False if some file could not be written (a
    read-only install: nothing is lost, the modules compile from source as before)."""
    import compileall
    import contextlib
    import io
    from pathlib import Path

    package = Path(__file__).resolve().parent.parent
    with contextlib.redirect_stdout(io.StringIO()):  # compileall reports failures on stdout
        try:
            return bool(compileall.compile_dir(str(package), quiet=2, workers=1))
        except OSError:
            return False


def _say(text: str, nl: bool = True) -> None:
    """A line for people on stderr, dropped if stderr is gone (the warmup goes on: issue 16 class 2)."""
    stream = HumanStream()
    stream.write(text + ("\n" if nl else ""))
    stream.flush()


def warmup_command(
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Only the total time on stderr.")] = False,
):
    """Compile the numba kernels of every command into the cache, with a progress line per command, and report
    the time. Run it once after installing (or updating) collapse: the first real run of a command is then as
    fast as any later one. Safe to repeat: cached kernels load in about a second per command."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        _say("collapse warmup: NUMBA_DISABLE_JIT is set: kernels run as Python, nothing to compile")
        return
    env = {**os.environ, "COLLAPSE_COMPILE_NOTICE": "1"}  # the step tells whether it compiled
    started = time.perf_counter()
    write_bytecode()
    compiled = 0
    for k, (label, argv) in enumerate(STEPS, 1):
        if not quiet:
            _say(f"collapse warmup: [{k}/{len(STEPS)}] {label} ...", nl=False)
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "collapsecli", *argv, "--quiet"], env=env,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True, timeout=STEP_TIMEOUT_S)
        if run.returncode != 0:
            if not quiet:
                _say(" failed")
            last = (run.stderr.strip().splitlines() or [f"exit code {run.returncode}"])[-1]
            raise RunError(f"warmup step '{' '.join(argv)}' failed: {last}")
        did_compile = NOTICE_PREFIX in run.stderr
        compiled += did_compile
        if not quiet:
            _say(f" {'compiled' if did_compile else 'cached'} in {time.perf_counter() - t0:.1f} s")
    total = time.perf_counter() - started
    what = f"compiled the kernels of {compiled} of {len(STEPS)} steps" if compiled else "every kernel was cached"
    _say(f"collapse warmup: {what}; {total:.1f} s in all")
