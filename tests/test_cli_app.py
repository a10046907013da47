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


def test_start_up_imports_only_the_command_that_runs():
    """The root imports no command module (each pulls in numba and kernels); `collapse eigen` imports eigen's only."""
    probe = ("import sys; from collapsecli.cli import app; {run}; "
             "print(sorted(m for m in sys.modules if m.startswith('collapsecli.cli.') and m != 'collapsecli.cli.app'"
             " and m not in ('collapsecli.cli.signals', 'collapsecli.cli.common')))")
    bare = subprocess.run([sys.executable, "-c", probe.format(run="pass")], capture_output=True, text=True,
                          timeout=120)
    assert bare.returncode == 0 and bare.stdout.strip() == "[]", bare.stderr
    run = "import contextlib, io\nwith contextlib.suppress(SystemExit): app.main(['eigen', '--r', '0.1', '-q'])"
    one = subprocess.run([sys.executable, "-c", probe.format(run=f"exec({run!r})")], capture_output=True,
                         text=True, timeout=120)
    assert one.returncode == 0 and one.stdout.strip().splitlines()[-1] == "['collapsecli.cli.eigen']", one


def test_help_lists_every_command():
    from collapsecli.cli.app import COMMANDS

    out = run_cli("--help")
    assert out.returncode == 0
    listed = [line.split()[1] for line in out.stdout.splitlines() if line.startswith("│ ") and len(line.split()) > 2]
    assert [name for name in listed if name in COMMANDS] == list(COMMANDS)
