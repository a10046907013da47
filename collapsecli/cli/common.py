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
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer
from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)
from rich.table import Table

from collapsecli import io
from collapsecli.core.errors import ParameterError

#: Most values one list/range option may expand to (a guard against typos such as 0:1:1e-9).
MAX_VALUES = 1_000_000


class OutputFormat(str, enum.Enum):
    """What goes to stdout: nothing but the stderr summary (``table``), CSV or JSON."""

    table = "table"
    csv = "csv"
    json = "json"


SeedOption = Annotated[int, typer.Option("--seed", min=0, help="Random seed; recorded in metadata.json.")]
OutOption = Annotated[
    Optional[Path],
    typer.Option("--out", help="Output folder for CSV files, figures (PNG) and metadata.json; created if needed."),
]
FormatOption = Annotated[
    OutputFormat,
    typer.Option("--format", case_sensitive=False,
                 help="Data on stdout: 'table' (none; the summary goes to stderr), 'csv' or 'json'."),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No summary or progress on stderr.")]
VerboseOption = Annotated[bool, typer.Option("--verbose", "-v", help="More detail on stderr.")]


def _number(text: str, name: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ParameterError(name, text, "a number, a list a,b,c or a range START:STOP:STEP") from None
    if not math.isfinite(x):
        raise ParameterError(name, text, "finite numbers")
    return x


def inclusive_range(start: float, stop: float, step: float, name: str) -> np.ndarray:
    """``start, start + step, ...`` up to and including ``stop`` (within 1e-9 of a step)."""
    if step == 0 or (stop - start) * step < 0:
        raise ParameterError(name, f"{start:g}:{stop:g}:{step:g}",
                             "a range START:STOP:STEP with STEP != 0 pointing from START towards STOP")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_VALUES:
        raise ParameterError(name, f"{start:g}:{stop:g}:{step:g}", f"at most {MAX_VALUES} values")
    values = start + step * np.arange(count)
    # Snap the last value onto STOP when it is within round-off of it, so 0:0.3:0.1 ends at 0.3 exactly.
    if abs(values[-1] - stop) <= 1e-9 * abs(step):
        values[-1] = stop
    return values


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
            start, stop, step = (_number(f, name) for f in fields)
            parts.append(inclusive_range(start, stop, step, name))
        else:
            raise ParameterError(name, text, "a number, a list a,b,c or a range START:STOP:STEP")
    values = np.concatenate(parts)
    if values.size > MAX_VALUES:
        raise ParameterError(name, text, f"at most {MAX_VALUES} values")
    return values


@dataclass
class Session:
    """Output of one command run: stderr console, stdout data, the ``--out`` folder and its metadata."""

    command: str
    fmt: OutputFormat = OutputFormat.table
    out: Optional[Path] = None
    quiet: bool = False
    verbose: bool = False
    console: Console = field(default_factory=lambda: Console(stderr=True))
    started: float = field(default_factory=time.perf_counter)
    files: list = field(default_factory=list)

    def __post_init__(self):
        if self.out is not None:
            self.out = io.prepare_output_dir(self.out)

    # -- people (stderr) ------------------------------------------------------------------------------
    def info(self, message: str) -> None:
        if not self.quiet:
            self.console.print(message)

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

    # -- data (stdout) ---------------------------------------------------------------------------------
    def emit(self, columns: dict) -> None:
        """Write equal-length columns to stdout as CSV or JSON records, per ``--format``."""
        if self.fmt is OutputFormat.csv:
            sys.stdout.write(io.csv_text(columns))
        elif self.fmt is OutputFormat.json:
            names = list(columns)
            records = [dict(zip(names, row)) for row in zip(*(list(columns[n]) for n in names))]
            sys.stdout.write(io.to_json(records) + "\n")
        sys.stdout.flush()

    def emit_object(self, obj) -> None:
        """Write one object to stdout as JSON (``--format json``) or as two-column CSV (``--format csv``)."""
        if self.fmt is OutputFormat.json:
            sys.stdout.write(io.to_json(obj) + "\n")
        elif self.fmt is OutputFormat.csv:
            flat = obj if isinstance(obj, dict) else io._jsonable(obj)
            sys.stdout.write(io.csv_text({"quantity": list(flat), "value": list(flat.values())}))
        sys.stdout.flush()

    # -- files (--out) ---------------------------------------------------------------------------------
    def path(self, name: str) -> Optional[Path]:
        """Path of an output file in ``--out`` (None when no folder was asked for)."""
        return None if self.out is None else self.out / name

    def write_csv(self, name: str, columns: dict) -> None:
        if self.out is not None:
            self.files.append(io.write_csv(self.out / name, columns).name)

    def save_figure(self, name: str, fig) -> None:
        from collapsecli import plot

        if self.out is not None:
            self.files.append(plot.save_figure(fig, self.out / name).name)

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
        io.write_metadata(self.out, record)
        self.detail(f"wrote {', '.join(record['files'] + ['metadata.json'])} to {self.out}")
