"""The root of the CLI: --help, --version, and one-line errors with exit code 2 for bad usage."""

import importlib.machinery
import os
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


def test_many_body_command_imports_no_other_engine():
    """The many-body command's module leaves out what a many-body run does not use: the three-body cores (read
    only for scene files), the Monte Carlo trials and kernels, and the figures (imported when they are drawn)."""
    probe = ("import sys, collapsecli.cli.app, collapsecli.cli.many_body; print(sorted(m for m in sys.modules if m in "
             "('collapsecli.core.three_body', 'collapsecli.core.three_body3d', 'collapsecli.core.trials', "
             "'collapsecli.kernels.monte_carlo', 'collapsecli.plot', 'matplotlib')))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", (out.stdout, out.stderr)


def test_warmup_writes_the_bytecode_of_the_package(tmp_path):
    """`collapse warmup` compiles the package's modules to bytecode (start-up without PYTHONDONTWRITEBYTECODE's
    recompilation): a removed .pyc is written again, and it is what Python then loads for its source."""
    import importlib.util

    from collapsecli.cli import warmup

    source = warmup.__file__
    cached = importlib.util.cache_from_source(source)
    try:
        os.remove(cached)
    except FileNotFoundError:
        pass
    assert warmup.write_bytecode()
    assert os.path.exists(cached)
    loader = importlib.machinery.SourceFileLoader("collapsecli.cli.warmup", source)
    assert loader.path_stats(source)["mtime"] <= os.stat(cached).st_mtime


def test_help_lists_every_command():
    from collapsecli.cli.app import COMMANDS

    out = run_cli("--help")
    assert out.returncode == 0
    listed = [line.split()[1] for line in out.stdout.splitlines() if line.startswith("│ ") and len(line.split()) > 2]
    assert [name for name in listed if name in COMMANDS] == list(COMMANDS)


def test_exit_is_bounded_when_a_thread_would_keep_the_process_alive():
    """As the console script, a command that has ended exits within EXIT_GRACE_S with its own code, even if
    something (here a thread that never ends; in the field a worker pool's clean-up) would hold the interpreter's
    exit. Without the guard this process would never end."""
    script = ("import sys, threading\nfrom collapsecli.cli import app\napp.EXIT_GRACE_S = 0.5\n"
              "threading.Thread(target=threading.Event().wait).start()\n"
              "sys.argv = ['collapse', 'eigen', '--r', '0.1', '--eta', '0.05', '--theta', '84.8', '-q', '--format', 'csv']\napp.main()")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip(), out.stderr
    failed = subprocess.run([sys.executable, "-c", script.replace("'--r', '0.1'", "'--r', '-1'")],
                            capture_output=True, text=True, timeout=120)
    assert failed.returncode == 2 and failed.stderr.startswith("collapse: error:"), failed.stderr


def test_an_interrupt_inside_a_deferred_step_is_raised_when_the_step_ends():
    """The CLI's handler defers the first signal inside core.interrupts.deferred (starting a worker process): the
    step finishes, then KeyboardInterrupt; outside a step the signal raises at once."""
    import signal

    from collapsecli.cli import signals
    from collapsecli.core import interrupts

    finished = []
    with signals.installed():
        with pytest.raises(KeyboardInterrupt):
            with interrupts.deferred():
                signal.raise_signal(signal.SIGINT)
                finished.append("step")
            finished.append("after")  # not reached: the deferred interrupt is raised at the step's end
        assert finished == ["step"] and signals.received == [signal.SIGINT]
    with signals.installed():  # a new command: nothing pending from the last one
        with interrupts.deferred():
            finished.append("clean")
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGTERM)
    assert finished == ["step", "clean"]
