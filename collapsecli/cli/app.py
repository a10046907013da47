"""The ``collapse`` typer app: the root command, the registered subcommands and the one place that turns errors
into a one-line message and an exit code (2: bad input, 1: a run that failed, 130: interrupted).
"""

from __future__ import annotations

import atexit
import contextlib
import importlib
import os
import sys
import threading
import time
from collections.abc import MutableMapping
from typing import Annotated, Optional

import typer
import typer.main
import typer.models
from typer.core import TyperGroup

# typer >= 0.2x vendors its own click (typer._click) and parses with it; older typer uses the click package. Catch
# the exceptions of whichever is present; the click package itself is not a dependency (a plain install has none).
_CLICKS = []
try:
    from typer._click import exceptions as _vendored

    _CLICKS.append(_vendored)
except ImportError:  # pragma: no cover - older typer
    pass
try:
    from click import exceptions as _package

    _CLICKS.append(_package)
except ImportError:  # pragma: no cover - typer with a vendored click and no click package installed
    pass


def _all(name: str) -> tuple:
    return tuple(getattr(m, name) for m in _CLICKS if hasattr(m, name))


_EXIT = (*_all("Exit"), typer.Exit)
_NO_ARGS = _all("NoArgsIsHelpError")
_USAGE = _all("UsageError")
_CLICK = _all("ClickException")
_ABORT = (*_all("Abort"), typer.Abort, KeyboardInterrupt)

from collapsecli import __version__
from collapsecli._files import FileWriteError
from collapsecli.cli import signals
from collapsecli.core.errors import CollapseError, InputFileError, ParameterError

#: The subcommands, in the order ``collapse --help`` lists them: name -> (module, function). A command's module is
#: imported only when that command runs (or when the root --help lists them all): importing every module at start-up
#: cost ~0.7 s per process (each pulls in numba and its kernels' modules), paid by every command.
COMMANDS: dict[str, tuple[str, str]] = {
    "probability": ("collapsecli.cli.probability", "probability_command"),
    "eigen": ("collapsecli.cli.eigen", "eigen_command"),
    "region": ("collapsecli.cli.region", "region_command"),
    "three-body": ("collapsecli.cli.three_body", "three_body_command"),
    "many-body": ("collapsecli.cli.many_body", "many_body_command"),
    "critical-r": ("collapsecli.cli.many_body", "critical_r_command"),
    "tradeoff": ("collapsecli.cli.tradeoff", "tradeoff_command"),
    "warmup": ("collapsecli.cli.warmup", "warmup_command"),
}


class _LazyCommands(MutableMapping):
    """The group's name -> click command table, building a command (and importing its module) on first lookup.
    Iterating, ``in`` and ``len`` only see the names, so parsing ``collapse region ...`` imports one module."""

    def __init__(self, build):
        self._build = build
        self._built: dict = {}

    def __getitem__(self, name):
        if name not in self._built:
            if name not in COMMANDS:
                raise KeyError(name)
            self._built[name] = self._build(name)
        return self._built[name]

    def __setitem__(self, name, command):
        self._built[name] = command

    def __delitem__(self, name):
        raise TypeError("the collapse commands are fixed")

    def __iter__(self):
        return iter(COMMANDS)

    def __len__(self):
        return len(COMMANDS)

    def __contains__(self, name):
        return name in COMMANDS


class UnexpectedEOF(RuntimeError):
    """An EOFError raised inside a command: a bug (input files are read whole and checked), not an interruption."""


def _no_bare_eof(callback):
    """``callback`` with any EOFError re-raised as :class:`UnexpectedEOF`: typer turns an EOFError into click's
    Abort (and prints a blank line), which would read as Ctrl-C, exit 130."""
    import functools

    @functools.wraps(callback)
    def command(*args, **kwargs):
        try:
            return callback(*args, **kwargs)
        except EOFError as exc:
            raise UnexpectedEOF(f"EOFError: {exc}") from exc

    return command


class _LazyGroup(TyperGroup):
    """typer's group with :data:`COMMANDS` loaded on demand (see :class:`_LazyCommands`)."""

    def __init__(self, **attrs):
        super().__init__(**attrs)
        self.commands = _LazyCommands(self._build)

    def _build(self, name: str):
        module, function = COMMANDS[name]
        callback = _no_bare_eof(getattr(importlib.import_module(module), function))
        return typer.main.get_command_from_info(typer.models.CommandInfo(name=name, callback=callback),
                                                pretty_exceptions_short=False, rich_markup_mode=self.rich_markup_mode)

    def list_commands(self, ctx) -> list[str]:
        return list(COMMANDS)


app = typer.Typer(
    name="collapse",
    cls=_LazyGroup,
    help="Inelastic collapse of rough inelastic disks (Schorghofer & Zhou, Phys. Rev. E 1996): linear theory, "
    "event-driven three-body and many-body simulations, Monte Carlo collapse probabilities.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",  # reflow docstring paragraphs in --help
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool):
    if value:
        typer.echo(f"collapse {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[Optional[bool], typer.Option("--version", callback=_version, is_eager=True,
                                                    help="Print the version and exit.")] = None,
):
    """Inelastic collapse of rough inelastic disks."""


def _fail(message: str, code: int) -> None:
    message = " ".join(str(message).split())  # always exactly one line
    sys.stderr.write(f"collapse: error: {message}\n")
    sys.stderr.flush()
    sys.exit(code)


def _option_name(name: str) -> str:
    return "--" + name.replace("_", "-")


def _shown(value) -> str:
    """The offending value as the user would write it: numpy scalars as plain numbers, text quoted."""
    if hasattr(value, "item") and getattr(value, "shape", None) == ():  # numpy scalar or 0-d array
        value = value.item()
    if isinstance(value, float):  # 2.0 -> 2, 1e-300 -> 1e-300; repr only where %g would round
        text = f"{value:g}"
        return text if value != value or float(text) == value else repr(value)
    return repr(value)


def _interrupted() -> None:
    _fail("interrupted" + (f" ({signals.describe()})" if signals.received else ""), 130)


#: Seconds the interpreter's own exit may take once a command has ended (it joins the bookkeeping threads and the
#: processes of a worker pool; normally well under a second). Past it the process ends with the command's code.
EXIT_GRACE_S = 10.0


def _exit_guard(code: int) -> None:
    def stop():
        time.sleep(EXIT_GRACE_S)
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)

    threading.Thread(target=stop, daemon=True, name="exit-guard").start()


def main(argv: list[str] | None = None) -> None:
    """Entry point of the console script: run the app and map every failure to one line and an exit code.

    As the console script (``argv`` None) the exit is bounded: every output is written before the exit starts, and
    a clean-up that hangs (an atexit handler joining a worker process, say) cannot keep the process alive past
    :data:`EXIT_GRACE_S`. Called with ``argv`` (embedded, tests) nothing is armed and SystemExit propagates."""
    try:
        with signals.installed():
            _main(argv)
    except SystemExit as exc:
        if argv is None:
            code = exc.code
            code = code if isinstance(code, int) else (0 if code is None else 1)
            _exit_guard(code)
            _exit_now(code)
        raise


def _exit_now(code: int) -> None:
    """End the console script at once: flush, run the atexit handlers, skip the interpreter's teardown.

    Every output is written and closed by now. The teardown that is skipped (freeing numba's, llvmlite's and
    scipy's modules object by object) took 0.4-1.0 s of every command's wall time (benchmarks/bench_cli.py)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except BrokenPipeError:  # the reader of a pipeline has gone: what it did not take is not an error
            with contextlib.suppress(OSError):
                os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())
        except (OSError, ValueError, AttributeError):  # closed or absent stream: nothing left to flush
            pass
    atexit._run_exitfuncs()  # e.g. multiprocessing's clean-up of its semaphores; bounded by the exit guard
    os._exit(code)


def _end_of_file(exc: BaseException):
    """The EOFError behind a click Abort (typer raises Abort from it), or None for a real Abort or Ctrl-C."""
    seen = exc
    while seen is not None:
        if isinstance(seen, EOFError):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def _main(argv):
    command = typer.main.get_command(app)
    try:
        result = command.main(args=argv, prog_name="collapse", standalone_mode=False)
    except _EXIT as exc:
        if exc.exit_code == 130 and signals.received:
            _interrupted()
        sys.exit(exc.exit_code)
    except _NO_ARGS as exc:  # bare `collapse` or `collapse SUBCOMMAND` that needs arguments: show the help
        sys.stdout.write(exc.format_message() + "\n")
        sys.exit(0)
    except _USAGE as exc:
        where = f" (see 'collapse {exc.ctx.info_name} --help')" if exc.ctx is not None and exc.ctx.parent else ""
        _fail(exc.format_message().replace("\n", " ") + where, 2)
    except _CLICK as exc:
        _fail(exc.format_message().replace("\n", " "), exc.exit_code or 1)
    except _ABORT as exc:
        end_of_file = _end_of_file(exc)
        if end_of_file is not None and not signals.received:
            # typer turns any EOFError into click's Abort, which reads as Ctrl-C: an EOFError is no interruption.
            # Input files are read in full and checked (a short one is bad input, exit 2), so one here is a bug.
            if os.environ.get("COLLAPSE_DEBUG"):
                raise end_of_file from None
            _fail(f"internal error: EOFError: {end_of_file} (set COLLAPSE_DEBUG=1 for the traceback)", 1)
        _interrupted()
    except ParameterError as exc:
        text = f"invalid value for {_option_name(exc.name)}: {_shown(exc.value)} (allowed: {exc.allowed})"
        _fail(text + (f": {exc.detail}" if exc.detail else ""), 2)
    except InputFileError as exc:
        _fail(str(exc), 2)
    except FileWriteError as exc:
        _fail(str(exc), 1)
    except CollapseError as exc:
        if signals.received:  # e.g. a local worker killed by the same Ctrl-C
            _interrupted()
        _fail(str(exc), 1)
    except UnexpectedEOF as exc:
        if os.environ.get("COLLAPSE_DEBUG"):
            raise
        if signals.received:
            _interrupted()
        _fail(f"internal error: {exc} (set COLLAPSE_DEBUG=1 for the traceback)", 1)
    except BrokenPipeError:
        # stdout closed by the reader of a pipeline (e.g. `| head`): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(0)
    except Exception as exc:  # a bug: still one line, with the traceback only on request
        if os.environ.get("COLLAPSE_DEBUG"):
            raise
        if signals.received:  # e.g. an import cut by a second Ctrl-C ("ImportError: initialization failed")
            _interrupted()
        _fail(f"internal error: {type(exc).__name__}: {exc} (set COLLAPSE_DEBUG=1 for the traceback)", 1)
    code = result if isinstance(result, int) else 0  # typer.Exit(n) inside a command comes back as n
    if code == 130 and signals.received:  # an interrupted run: say so even with --quiet
        _interrupted()
    sys.exit(code)
