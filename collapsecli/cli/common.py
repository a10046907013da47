"""What every subcommand shares: option types, value lists/ranges, and the output session.

Data go to stdout (``--format csv|json``), people's output (rich tables, progress bars) to stderr, files to
``--out DIR`` (CSV, figures, ``metadata.json``).
"""

from __future__ import annotations

import contextlib
import enum
import math
import shlex
import sys
import time
from dataclasses import dataclass, field
from decimal import ROUND_FLOOR, Decimal, Overflow, localcontext
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)
from rich.table import Table

from collapsecli import io
from collapsecli.cli import signals
from collapsecli.core.errors import ParameterError, RunError
from collapsecli.core.run import Progress as RunProgress
from collapsecli.core.run import Status

#: Most values one list/range option may expand to (a guard against typos such as 0:1:1e-9).
MAX_VALUES = 1_000_000


class OutputFormat(str, enum.Enum):
    """What goes to stdout: nothing but the stderr summary (``table``), CSV or JSON."""

    table = "table"
    csv = "csv"
    json = "json"


SeedOption = Annotated[str, typer.Option("--seed", metavar="INTEGER", help="Random seed, 0 <= seed <= 2^63 - 1; "
                                         "recorded in metadata.json.")]
OutOption = Annotated[
    Optional[Path],
    typer.Option("--out", help="Output folder for CSV files, figures (PNG) and metadata.json; created if needed."),
]
FormatOption = Annotated[
    OutputFormat,
    typer.Option("--format", case_sensitive=False, metavar="FORMAT",  # a short metavar keeps option names whole
                 help="Data on stdout: 'table' (none; the summary goes to stderr), 'csv' or 'json'."),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No summary or progress on stderr.")]
VerboseOption = Annotated[bool, typer.Option("--verbose", "-v", help="More detail on stderr.")]


def count_value(value, name: str, lo: int = 1, hi: int | None = None) -> int | None:
    """The one parser of whole-number options (counts, seeds, trial numbers) in every command: ``100000``,
    ``1e5`` and ``1.0e5`` are the same count; a value outside ``lo..hi`` (or no whole number) is exit 2 naming the
    option (``name`` as typed without the dashes, e.g. 'max-collisions') and its range. None stays None."""
    from collapsecli.core.trials import parse_count  # (here: core.trials loads the Monte Carlo kernels' module)

    return None if value is None else parse_count(name, value, lo, hi)


def seed_value(value, name: str = "seed") -> int:
    """A root seed, 0 <= seed <= 2^63 - 1 in every command (numpy's SeedSequence takes any, metadata keeps int64)."""
    from collapsecli.core.trials import SEED_RANGE

    return count_value(value, name, *SEED_RANGE)


def typed_options(names) -> set[str]:
    """Which of the command's parameters ``names`` the user typed (command line or environment), as opposed to
    left at their defaults; empty when the command function is called from Python (no click context)."""
    import importlib

    ctx = None
    for module in ("typer._click.globals", "click.globals"):  # typer's vendored click, or the click package
        try:
            ctx = importlib.import_module(module).get_current_context(silent=True)
        except ImportError:
            continue
        if ctx is not None:
            break
    if ctx is None:
        return set()
    typed = set()
    for name in names:
        source = ctx.get_parameter_source(name)
        if source is not None and source.name in ("COMMANDLINE", "ENVIRONMENT", "PROMPT"):
            typed.add(name)
    return typed


def refuse_typed(options: dict, allowed: str, detail: str = "") -> None:
    """Refuse (exit 2) the first of ``options`` ({parameter name: (option name as in messages, value)}) that the
    user typed: for an option that cannot take effect in this mode (it would be silently ignored otherwise)."""
    typed = typed_options(options)
    for name, (option, value) in options.items():
        if name in typed:
            raise ParameterError(option, value, allowed, detail)


class OptionConflict(typer.BadParameter):
    """A flag that cannot be used in this mode (``--resume`` with an ensemble): one line naming the flag, without
    showing a value such as 'True' (a usage error, exit 2)."""

    def __init__(self, option: str, message: str):
        super().__init__(message, param_hint=option)


def _number(text: str, name: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ParameterError(name, text, "a number, a list a,b,c or a range START:STOP:STEP") from None
    if not math.isfinite(x):
        raise ParameterError(name, text, "finite numbers")
    return x


def _decimal(x) -> Decimal:
    """The decimal number the user wrote: the text itself, or the shortest text of a float (0.05, not 0.05000...03)."""
    return Decimal(x.strip()) if isinstance(x, str) else Decimal(repr(float(x)))


def inclusive_range(start, stop, step, name: str) -> np.ndarray:
    """``start, start + step, ...`` up to and including ``stop``, computed in exact decimal arithmetic.

    ``start``, ``stop`` and ``step`` are the texts of the option (or floats, taken at their shortest decimal).
    Each value is the float nearest to the exact decimal ``start + k step``: 0:0.3:0.1 gives 0.3 (not
    0.30000000000000004) and ends exactly on ``stop`` whenever ``stop`` is on the grid; 0:0.25:0.1 stops at 0.2.
    """
    a, b, h = (_decimal(x) for x in (start, stop, step))
    if h == 0 or (b - a) * h < 0:
        raise ParameterError(name, f"{start}:{stop}:{step}",
                             "a range START:STOP:STEP with STEP != 0 pointing from START towards STOP")
    with localcontext() as ctx:
        ctx.prec = 60
        ctx.traps[Overflow] = False  # a step such as 1e-99999999 gives steps = Infinity: refused just below
        steps = ((b - a) / h).to_integral_value(rounding=ROUND_FLOOR)
        if not steps.is_finite() or steps + 1 > MAX_VALUES:
            raise ParameterError(name, f"{start}:{stop}:{step}", f"at most {MAX_VALUES} values")
        count = int(steps) + 1
        decimals = max(0, -min(a.as_tuple().exponent, h.as_tuple().exponent))
        if decimals <= 22:  # 10^decimals is an exact float
            scale = Decimal(10) ** decimals
            first, stride = int(a * scale), int(h * scale)  # exact integers: a = first / 10^decimals
            if max(abs(first), abs(first + stride * (count - 1))) < 2**53:
                # integers below 2^53 and 10^decimals are exact floats, so one IEEE division rounds correctly
                return (first + stride * np.arange(count, dtype=np.int64)).astype(float) / float(scale)
        return np.array([float(a + k * h) for k in range(count)], dtype=float)


def parse_values(text: str, name: str) -> np.ndarray:
    """Values of a list/range option: ``0.1``, ``0.1,0.2,0.5``, ``0:120:5`` (inclusive) or a mix ``0:1:0.5,2``."""
    if text is None or not str(text).strip():
        raise ParameterError(name, text, "a number, a list a,b,c or a range START:STOP:STEP")
    parts = []
    for item in str(text).split(","):
        item = item.strip()
        fields = item.split(":")
        if len(fields) == 1:
            parts.append(np.array([_number(item, name)]))
        elif len(fields) == 3:
            for f in fields:
                _number(f, name)  # a finite number each
            parts.append(inclusive_range(*fields, name))
        else:
            raise ParameterError(name, text, "a number, a list a,b,c or a range START:STOP:STEP")
    values = np.concatenate(parts)
    if values.size > MAX_VALUES:
        raise ParameterError(name, text, f"at most {MAX_VALUES} values")
    return values


class HumanStream:
    """stderr for people, which may vanish (``2>&1 | head -1``): once a write fails the stream is dropped, silently,
    so that the run, its files and its exit code never depend on stderr being open."""

    def __init__(self, stream=None):
        self._stream = stream if stream is not None else sys.stderr
        self.gone = False

    def write(self, text: str) -> int:
        if not self.gone:
            try:
                self._stream.write(text)
            except (OSError, ValueError):  # BrokenPipeError, or a closed file object
                self.gone = True
        return len(text)

    def flush(self) -> None:
        if not self.gone:
            try:
                self._stream.flush()
            except (OSError, ValueError):
                self.gone = True

    def isatty(self) -> bool:
        try:
            return not self.gone and self._stream.isatty()
        except (OSError, ValueError):
            return False

    def fileno(self) -> int:
        return self._stream.fileno()

    @property
    def encoding(self) -> str:
        return getattr(self._stream, "encoding", "utf-8") or "utf-8"


def write_stdout(text: str) -> bool:
    """Write data to stdout; False if its reader has gone (``| head -1``, ``| true``).

    A closed pipe is not an error of the run (README, guarantees): what the reader did not take is dropped, stdout
    is pointed at /dev/null so that no later flush (at exit) fails again, and the command goes on to exit as its
    run deserves, with no error line."""
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
        return True
    except BrokenPipeError:
        import os

        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return False


def _human_console() -> Console:
    return Console(file=HumanStream(), stderr=True)


@dataclass
class Session:
    """Output of one command run: stderr console, stdout data, the ``--out`` folder and its metadata.

    ``writes``: the names of every file the command can write into ``--out`` (its own files: those of an earlier
    run that this run does not write again are removed before ``metadata.json``, see :func:`run_command`).
    """

    command: str
    fmt: OutputFormat = OutputFormat.table
    out: Optional[Path] = None
    quiet: bool = False
    verbose: bool = False
    console: Console = field(default_factory=_human_console)
    started: float = field(default_factory=time.perf_counter)
    files: list = field(default_factory=list)
    writes: tuple = ()
    _created: bool = field(default=False, init=False, repr=False)
    _earlier: list = field(default_factory=list, init=False, repr=False)
    #: stdout text held back while the outputs are written (:func:`run_command`): files first, then stdout.
    _held_stdout: Optional[list] = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if self.out is not None:  # checked now (exit 2 before any work), created on the first write
            self.out = io.check_output_dir(self.out, self.writes)
            self._earlier = io.listed_files(self.out)  # the files of the run whose metadata.json is there
            io.release_output_dir(self.out)  # nothing pending from an earlier command of this process

    def folder(self) -> Path:
        """The ``--out`` folder, claimed on first use (:func:`collapsecli.io.claim_output_dir`).

        Output policy: nothing is created or removed before the first file is actually written (by this session
        or by the core, e.g. a checkpoint), so a run refused for bad input or a mismatching checkpoint leaves the
        folder as it was. Just before that first write the folder is created and an earlier run's
        ``metadata.json`` removed: every command writes ``metadata.json`` last, so the folder holds a
        metadata.json only when it belongs to the files next to it (a folder without one holds an unfinished or
        failed run).
        """
        if not self._created:
            io.claim_output_dir(self.out)
            self._created = True
        return self.out

    def release(self) -> None:
        """Forget a pending claim on ``--out`` (the command ends; nothing more is written)."""
        if self.out is not None:
            io.release_output_dir(self.out)

    def remove_stale_files(self) -> list[str]:
        """Remove the files of an earlier run (this command's own names, and those the earlier metadata.json
        listed) that this run did not write; checkpoints are kept. Returns the names removed."""
        if self.out is None or not self.out.is_dir():
            return []
        removed = io.remove_stale_files(self.out, {*self.writes, *self._earlier}, self.files)
        if removed:
            self.detail(f"removed files of an earlier run that this run did not write: {', '.join(removed)}")
        return removed

    # -- people (stderr) ------------------------------------------------------------------------------
    def info(self, message: str) -> None:
        if not self.quiet:
            self.console.print(message)

    def warn(self, message: str) -> None:
        """One line ``warning: MESSAGE`` on stderr, never wrapped, shown with --quiet too (it is not the summary)."""
        self.console.print(f"warning: {message}", style="yellow", soft_wrap=True, markup=False, highlight=False)

    def detail(self, message: str) -> None:
        if self.verbose and not self.quiet:
            self.console.print(message)

    def table(self, title: str, rows: list[tuple], header: tuple = ("quantity", "value")) -> None:
        """A rich table on stderr (skipped with ``--quiet``)."""
        if self.quiet:
            return
        table = Table(title=title, title_justify="left")
        for name in header:
            table.add_column(str(name))
        for row in rows:
            table.add_row(*(str(x) for x in row))
        self.console.print(table)

    @contextlib.contextmanager
    def progress(self, description: str, total: float | None, unit: str = ""):
        """A rich progress bar on stderr; yields ``advance(n, **fields)``. Silent with ``--quiet``."""
        columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("eta"),
                   TimeRemainingColumn()]
        with Progress(*columns, console=self.console, disable=self.quiet, transient=False) as bar:
            task = bar.add_task(description, total=total, rate="")
            t0 = time.perf_counter()
            done = [0.0]

            def advance(n: float = 1, **fields):
                done[0] += n
                elapsed = max(time.perf_counter() - t0, 1e-9)
                bar.update(task, advance=n, rate=f"{done[0] / elapsed:,.0f} {unit}/s".strip(), **fields)

            yield advance

    @contextlib.contextmanager
    def observer(self, description: str, total: float | None, unit: str = "",
                 fields: Optional[callable] = None):
        """A progress bar fed by :class:`collapsecli.core.run.Progress` records; yields the observer callable.

        The bar shows ``progress.done`` of ``progress.total`` and the rate in ``unit``/s; ``fields(progress)``, if
        given, returns a short text of the run's own quantities shown beside it (e.g. the last gap).
        """
        columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[rate]}"), TextColumn("{task.fields[extra]}"), TimeElapsedColumn()]
        if total is not None:
            columns += [TextColumn("eta"), TimeRemainingColumn()]
        with Progress(*columns, console=self.console, disable=self.quiet, transient=False) as bar:
            task = bar.add_task(description, total=total, rate="", extra="")

            def observe(progress: RunProgress) -> None:
                elapsed = max(progress.elapsed, 1e-9)
                extra = fields(progress) if fields is not None else ""
                bar.update(task, completed=progress.done, total=progress.total,
                           rate=f"{progress.done / elapsed:,.0f} {unit}/s".strip(), extra=extra)

            yield observe

    # -- data (stdout) ---------------------------------------------------------------------------------
    def emit(self, columns: dict) -> None:
        """Write equal-length columns to stdout as CSV or JSON records, per ``--format``."""
        if self.fmt is OutputFormat.csv:
            self._stdout(io.csv_text(columns))
        elif self.fmt is OutputFormat.json:
            names = list(columns)
            records = [dict(zip(names, row)) for row in zip(*(list(columns[n]) for n in names))]
            self._stdout(io.to_json(records) + "\n")

    def emit_object(self, obj) -> None:
        """Write one object to stdout as JSON (``--format json``) or as two-column CSV (``--format csv``)."""
        if self.fmt is OutputFormat.json:
            self._stdout(io.to_json(obj) + "\n")
        elif self.fmt is OutputFormat.csv:
            flat = obj if isinstance(obj, dict) else io._jsonable(obj)
            self._stdout(io.csv_text({"quantity": list(flat), "value": list(flat.values())}))

    def _stdout(self, text: str) -> None:
        if self._held_stdout is not None:
            self._held_stdout.append(text)
        else:
            write_stdout(text)

    def hold_stdout(self) -> None:
        """Hold stdout text back until :meth:`release_stdout` (the files are written first)."""
        self._held_stdout = []

    def release_stdout(self) -> None:
        """Write the held stdout text (a reader that has gone is no error: :func:`write_stdout`)."""
        held, self._held_stdout = self._held_stdout or [], None
        if held:
            write_stdout("".join(held))

    # -- files (--out) ---------------------------------------------------------------------------------
    def path(self, name: str) -> Optional[Path]:
        """Path of an output file in ``--out`` (None when no folder was asked for)."""
        return None if self.out is None else self.folder() / name

    def write_csv(self, name: str, columns: dict) -> None:
        """Write a table into --out: CSV, or binary ``.npz`` when the name says so (a large many-body state)."""
        if self.out is not None:
            self.files.append(io.write_table(self.folder() / name, columns).name)

    def save_figure(self, name: str, fig) -> None:
        from collapsecli import plot

        if self.out is not None:
            self.files.append(plot.save_figure(fig, self.folder() / name).name)

    def write_metadata(self, parameters: dict, *, seed=None, status=None, message=None,
                       timings: dict | None = None, extra: dict | None = None) -> None:
        """Write ``metadata.json`` (command line, parameters, seed, status, timings, files) into ``--out``."""
        if self.out is None:
            return
        timings = dict(timings or {})
        timings.setdefault("total", time.perf_counter() - self.started)
        record = io.metadata(self.command, parameters, seed=seed, status=status, message=message,
                             timings=timings, extra={"command_line": shlex.join(sys.argv), **(extra or {})})
        record["files"] = sorted(set(self.files))
        io.write_metadata(self.folder(), record)
        self.detail(f"wrote {', '.join(record['files'] + ['metadata.json'])} to {self.out}")


def run_command(session: Session, run, *, parameters: dict, report=None, figures=None, stdout: str | None = None,
                seed=None, extra_metadata=None, timings: tuple = ()) -> object:
    """The one way a command runs: compute, then write every output under held signals, then exit by status.

    ``run()`` makes the one core call and returns a result with ``status`` (a :class:`Status` or its name),
    ``message``, ``tables()`` (``{file name: columns}``, written to ``--out``) and ``summary()`` (a dict, the
    summary record). ``report(session, result)`` prints the people's summary on stderr; ``figures(result)`` yields
    ``(file name, figure)`` pairs for ``--out`` (drawn only when there is a folder); ``stdout`` names the table that
    ``--format csv|json`` puts on stdout (``'summary'`` for the summary record). ``extra_metadata(result)`` adds
    keys to ``metadata.json``. ``timings`` names keys of the summary record that are wall-clock measurements: they
    stay in ``metadata.json`` but are left out of the stdout record, so the same run gives the same stdout.

    A signal that arrives while the outputs are written is held off: every file is still written, and
    ``metadata.json`` (always last) records status ``interrupted``; the command then exits 130. Otherwise the exit
    code is the status's (:attr:`Status.exit_code`). Just before ``metadata.json`` the files of an earlier run in
    ``--out`` that this run did not write are removed (:meth:`Session.remove_stale_files`), so every file beside
    it is listed in it. Returns the result (for callers that embed the command).
    """
    try:
        return _run_and_write(session, run, parameters=parameters, report=report, figures=figures, stdout=stdout,
                              seed=seed, extra_metadata=extra_metadata, timings=timings)
    finally:
        session.release()


def _run_and_write(session: Session, run, *, parameters, report, figures, stdout, seed, extra_metadata, timings):
    result = run()
    with signals.holding():
        session.hold_stdout()  # files first, metadata.json last among them, then stdout
        status = Status.parse(result.status)
        # the tables only when a file or stdout takes them (region.csv's long table, verification.csv's replay
        # commands: 0.1-0.3 s that a plain run would spend for nothing)
        wanted = session.out is not None or (stdout not in (None, "summary") and session.fmt is not OutputFormat.table)
        tables = result.tables() if wanted else {}
        if session.out is not None:
            for name, columns in tables.items():
                session.write_csv(name, columns)
            if figures is not None:
                for name, fig in figures(result):
                    session.save_figure(name, fig)
        if report is not None:
            report(session, result)
        if stdout == "summary":
            session.emit_object({k: v for k, v in result.summary().items() if k not in timings})
        elif stdout is not None and wanted:
            session.emit(tables[stdout])
        if signals.interrupted() and status is not Status.INTERRUPTED:
            status = Status.INTERRUPTED
            message = f"{result.message}; interrupted ({signals.describe()}) while the outputs were written"
        else:
            message = result.message
        session.remove_stale_files()
        session.write_metadata(parameters, seed=seed, status=status.value, message=message,
                               extra={"summary": result.summary(),
                                      **(extra_metadata(result) if extra_metadata else {})})
        session.release_stdout()
    if status.exit_code == 1:  # a run that could not do its job: its message is the one error line (exit 1)
        raise RunError(message)
    if status.exit_code:
        raise typer.Exit(status.exit_code)
    return result


# -- shared option parsing of the linear-theory commands (eigen, region) ------------------------------------------

def grid_values(text: str, name: str) -> np.ndarray:
    """Values of a list/range option (:func:`parse_values`: ranges in exact decimal steps, so 0:0.3:0.1 gives
    0.3 exactly and a value such as 1e-13 is kept as written)."""
    return parse_values(text, name)


def inertia_values(text: str) -> list[float]:
    """Values of ``--I``: body names and numbers, comma separated; numbers may be ranges START:STOP:STEP."""
    from collapsecli.core.params import inertia_coefficient

    out = []
    for item in str(text).split(","):
        item = item.strip()
        try:
            float(item.split(":")[0])
        except ValueError:  # a name: a body or an error naming the bodies
            out.append(inertia_coefficient(item))
        else:
            out.extend(inertia_coefficient(x) for x in parse_values(item, "I"))
    return out


# -- --dim: 2 (disks, the paper) or 3 (spheres with vector spins), shared by the commands that offer it ----------

DimOption = Annotated[str, typer.Option("--dim", metavar="2|3", help="Dimension: 2 (disks in a plane, the paper's "
                                        "model) or 3 (spheres with vector spins; docs/three_d.md).")]
#: --I when not given: the paper's 1.5 for disks, the uniform sphere's 0.4 in 3D.
DEFAULT_INERTIA = {2: "1.5", 3: "sphere"}


def dim_value(text) -> int:
    """``--dim`` as the integer 2 or 3 (``2d``/``3D`` accepted), or :class:`ParameterError` naming ``dim``. It
    lives here, not in a command's module, so that a command parses it without importing another's (~0.2 s)."""
    value = str(text).strip().lower().removesuffix("d")
    if value not in ("2", "3"):
        raise ParameterError("dim", text, "2 or 3")
    return int(value)


def write_json_file(session: Session, name: str, obj) -> None:
    """Write ``obj`` as ``NAME`` (JSON) into ``--out`` and list it in the metadata (nothing without a folder)."""
    if session.out is not None:
        session.files.append(io.write_json(session.folder() / name, obj).name)
