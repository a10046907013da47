"""Shared helpers of the reliability suite: run the CLI in this process (fast) or as a subprocess (signals).

In-process runs call :func:`collapsecli.cli.app.main` with ``sys.argv`` set, catch its ``SystemExit`` and return
``(exit code, stdout, stderr)``; an exception escaping ``main`` fails the test (``main`` must map everything).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from collapsecli.cli import app as cli_app

#: The console script of this environment (subprocess tests use the installed entry point, as a user would).
COLLAPSE = Path(sys.executable).with_name("collapse")

#: Every subcommand the suite audits, with the options that keep an accepted run small (so that a bad value the
#: command fails to reject costs seconds, not hours) and whether it takes ``--out``.
COMMANDS = {
    "eigen": {"cheap": [], "out": False},
    "region": {"cheap": ["--eta", "0.5", "--theta", "60"], "out": True},
    "three-body": {"cheap": ["--max-collisions", "2000"], "out": True},
    "probability": {"cheap": ["--trials", "20", "--workers", "1"], "out": True},
    "many-body": {"cheap": ["--n", "16", "--max-collisions", "100"], "out": True},
    "tradeoff": {"cheap": ["--quick", "--charts", "region", "--budget", "1"], "out": True},
    "warmup": {"cheap": [], "out": False, "format": False},  # no data: it only fills the kernel cache
}

#: Commands audited in a file of their own (they read the outputs of other runs, so the generic cheap run above does
#: not apply): command -> that file. `critical-r`'s one-line errors and files: tests/test_critical_r.py.
AUDITED_ELSEWHERE = {"critical-r": "tests/test_critical_r.py"}

#: The start of every error line.
ERROR_PREFIX = "collapse: error: "


def run_main(argv: list[str], capsys) -> tuple[int, str, str]:
    """Run ``collapse ARGV`` in this process; return (exit code, stdout, stderr)."""
    capsys.readouterr()  # drop anything printed before
    saved = sys.argv
    sys.argv = ["collapse", *argv]
    try:
        cli_app.main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    else:  # pragma: no cover - main always exits
        code = 0
    finally:
        sys.argv = saved
    out, err = capsys.readouterr()
    return code, out, err


def subprocess_env(**extra) -> dict:
    env = dict(os.environ)
    env.pop("COLLAPSE_DEBUG", None)
    env.update({"COLUMNS": "120", **extra})
    return env


def run_sub(argv: list[str], timeout: float = 300, **kwargs) -> subprocess.CompletedProcess:
    """Run ``collapse ARGV`` as a subprocess with captured text output."""
    return subprocess.run([str(COLLAPSE), *argv], capture_output=True, text=True, timeout=timeout,
                          env=kwargs.pop("env", subprocess_env()), **kwargs)


def assert_one_line_error(code: int, err: str, expected_code: int = 2, *needles: str) -> str:
    """The failure contract: the exit code, exactly one stderr line ``collapse: error: ...``, no traceback, no
    'internal error' (an unmapped exception), and the given texts in the line. Returns the line."""
    assert code == expected_code, f"exit {code}, expected {expected_code}; stderr: {err!r}"
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}: {err!r}"
    assert lines[0].startswith(ERROR_PREFIX), lines[0]
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    """Hidden files (every temporary file of an atomic write starts with a dot) left in ``folder``."""
    return sorted(p.name for p in Path(folder).rglob("*") if p.name.startswith("."))


@pytest.fixture
def cli(capsys):
    """``cli(argv) -> (code, stdout, stderr)``, in process."""
    return lambda argv: run_main(list(argv), capsys)


def pytest_collection_modifyitems(config, items):
    """Mark the round-2 tests listed in round2_helpers.KNOWN_GAPS xfail(strict=True): still failing, visible."""
    from round2_helpers import KNOWN_GAPS

    for item in items:
        key = f"{Path(str(item.fspath)).name}::{item.name}"
        if key in KNOWN_GAPS:
            item.add_marker(pytest.mark.xfail(strict=True, reason=KNOWN_GAPS[key]))
