"""Reading and writing results: atomic CSV/JSON files and the ``metadata.json`` sidecar.

Every write goes to a temporary file in the target folder and is moved into place with :func:`os.replace`, so a
reader (or an interrupted run) never sees a half-written file. Floats are written with 17 significant digits so
they read back bit for bit; mpmath numbers are written with all their digits.
"""

from __future__ import annotations

import contextlib
import csv
import io as _io
import json
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from collapsecli import __version__
from collapsecli.core.errors import ParameterError, RunError


def format_number(x) -> str:
    """Round-trip text for a number: 17 significant digits for floats, all digits for mpmath, ints as they are."""
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)  # shortest text that reads back to the same float
    if type(x).__module__.startswith("mpmath"):
        import mpmath

        return mpmath.nstr(x, mpmath.mp.dps, min_fixed=-3, max_fixed=4)
    return str(x)


def _jsonable(obj):
    if is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else format_number(x)  # JSON has no inf/nan
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (str, int, bool)) or obj is None:
        return obj
    return format_number(obj)


def to_json(obj, indent: int | None = 2) -> str:
    """JSON text of dataclasses, dicts, arrays and numbers (non-finite floats become the strings 'inf', 'nan')."""
    return json.dumps(_jsonable(obj), indent=indent)


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then ``os.replace``)."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise RunError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise RunError(f"cannot write {path}: {exc.strerror or exc}") from exc
        raise
    return path


def csv_text(columns: dict) -> str:
    """CSV text (header + rows) of equal-length columns ``{name: sequence}``."""
    names = list(columns)
    values = [list(columns[name]) for name in names]
    lengths = {len(v) for v in values}
    if len(lengths) > 1:
        raise ValueError(f"columns of unequal length: { {n: len(v) for n, v in zip(names, values)} }")
    buffer = _io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    for row in zip(*values):
        writer.writerow([format_number(x) for x in row])
    return buffer.getvalue()


def rows_to_columns(rows: list[dict]) -> dict:
    """``[{name: value}, ...]`` -> ``{name: [values]}`` (keys of the first row, in order)."""
    if not rows:
        return {}
    return {name: [row[name] for row in rows] for name in rows[0]}


def write_csv(path, columns: dict) -> Path:
    """Write equal-length columns ``{name: sequence}`` as CSV, atomically."""
    return atomic_write_text(path, csv_text(columns))


def read_csv(path) -> dict[str, np.ndarray]:
    """Read a CSV written by :func:`write_csv`: numeric columns as float64 arrays, others as lists of str."""
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle)
        header = next(reader)
        rows = list(reader)
    out = {}
    for k, name in enumerate(header):
        col = [row[k] for row in rows]
        try:
            out[name] = np.array([float(x) for x in col], dtype=float)
        except ValueError:
            out[name] = col
    return out


def write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return atomic_write_text(path, to_json(obj) + "\n")


class OutputFolderError(ParameterError, RunError):
    """An ``--out`` folder that cannot be used. A usage error (exit 2, it names ``--out``), and a
    :class:`RunError` for callers of the io layer that catch those."""

    def __init__(self, path, detail: str):
        super().__init__("out", str(path), "a folder that exists or can be created, and is writable", detail)


def _probe_writable(folder: Path) -> str | None:
    """None if a file can be created in ``folder`` (tried for real: root ignores permission bits, a read-only
    mount does not), else the reason."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".collapse-probe.", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    return None


def check_output_dir(path) -> Path:
    """Check, without creating anything, that ``path`` can serve as an output folder.

    Policy: an existing folder is fine (its files are replaced atomically, one by one); a missing folder is
    fine if it can be created (the nearest existing ancestor is a writable folder). A file in the way, or no
    write permission, raises :class:`OutputFolderError` (exit 2). Nothing is created here, so a command that
    then rejects another option leaves nothing behind; :func:`prepare_output_dir` creates the folder.
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise OutputFolderError(path, "a file of that name exists")
        reason = _probe_writable(path)
        if reason is not None:
            raise OutputFolderError(path, f"not writable ({reason})")
        return path
    ancestor = path.absolute().parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputFolderError(path, f"{ancestor} is a file, not a folder")
    reason = _probe_writable(ancestor)
    if reason is not None:
        raise OutputFolderError(path, f"cannot create it in {ancestor} ({reason})")
    return path


def prepare_output_dir(path) -> Path:
    """Check the output folder (see :func:`check_output_dir`) and create it (and its parents) if needed."""
    path = check_output_dir(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputFolderError(path, "a file of that name exists") from None
    except OSError as exc:
        raise OutputFolderError(path, f"cannot create it ({exc.strerror or exc})") from None
    return path


def metadata(command: str, parameters: dict, *, seed=None, status: str | None = None,
             message: str | None = None, timings: dict | None = None, extra: dict | None = None) -> dict:
    """The ``metadata.json`` record: version, command line, parameters, seed, status, timings, machine."""
    record = {
        "tool": "collapse",
        "version": __version__,
        "command": command,
        "argv": list(sys.argv),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "parameters": parameters,
        "seed": seed,
        "status": status,
        "message": message,
        "timings_s": timings or {},
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
    if extra:
        record.update(extra)
    return record


def write_metadata(out_dir, record: dict) -> Path:
    """Write ``metadata.json`` into ``out_dir`` atomically."""
    return write_json(Path(out_dir) / "metadata.json", record)


def read_json(path):
    """Read a JSON file."""
    with open(path, encoding="utf-8") as handle:
        return json.load(handle)
