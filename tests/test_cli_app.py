"""The root of the CLI: --help, --version, and one-line errors with exit code 2 for bad usage."""

import subprocess
import sys

import pytest

from collapsecli import __version__


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "collapsecli", *args], capture_output=True, text=True, timeout=120)


def test_version():
    out = run_cli("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"collapse {__version__}"


def test_help_lists_usage():
    out = run_cli("--help")
    assert out.returncode == 0 and "Usage" in out.stdout


@pytest.mark.parametrize("args", [("no-such-command",), ("--no-such-option",)])
def test_usage_errors_are_one_line_exit_2(args):
    out = run_cli(*args)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and out.stderr.startswith("collapse: error:")
    assert "Traceback" not in out.stderr
