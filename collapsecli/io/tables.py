"""Tables in and out: round-trip number text, CSV of named columns, JSON of results.

Floats are written with 17 significant digits (``repr``) so they read back bit for bit; mpmath numbers with all their
digits. Every file is written atomically (:mod:`collapsecli._files`).
"""

from __future__ import annotations

import csv
import io as _io
import json
import math
import sys
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from collapsecli._files import atomic_write, atomic_write_text
from collapsecli.core.errors import InputFileError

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


def write_npz(path, columns: dict) -> Path:
    """Write equal-length numeric columns ``{name: array}`` as one uncompressed ``.npz`` (``numpy.load`` reads it,
    float64 bit for bit), atomically: the binary twin of :func:`write_csv` for tables too large for text."""
    arrays = {name: np.ascontiguousarray(values) for name, values in columns.items()}
    return atomic_write(Path(path), lambda handle: np.savez(handle, **arrays), binary=True)


def write_table(path, columns: dict) -> Path:
    """:func:`write_npz` for a ``.npz`` path, else :func:`write_csv`."""
    return (write_npz if Path(path).suffix == ".npz" else write_csv)(path, columns)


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



def read_json(path):
    """Read a JSON file."""
    with open(path, encoding="utf-8") as handle:
        return json.load(handle)


# ---------------------------------------------------------------------------------------------------------------
# Files that users write: strict readers with one-line errors naming the file and the line
# ---------------------------------------------------------------------------------------------------------------

#: Deepest nesting a user's JSON file may have: scene and state files need 4 levels; far below the interpreter's
#: recursion limit, so a hostile file is refused with a message instead of a RecursionError.
MAX_JSON_DEPTH = 32


#: The file name that means standard input.
STDIN = "-"


def read_input_bytes(path) -> bytes:
    """The whole content of an input file, read once: ``-`` is standard input; a pipe (``/dev/stdin``,
    ``<(...)``) works like a file, since nothing is read twice (a format is sniffed from these bytes, never by
    reopening the stream). :class:`InputFileError` if it cannot be read."""
    path = Path(path)
    try:
        if str(path) == STDIN:
            return sys.stdin.buffer.read()
        return path.read_bytes()
    except IsADirectoryError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror} (a folder, not a file)") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None


def _text_of(path: Path, raw: bytes | None = None) -> str:
    raw = read_input_bytes(path) if raw is None else raw
    try:
        return raw.decode("utf-8-sig")  # a leading byte-order mark (as spreadsheets write it) is dropped
    except UnicodeDecodeError:
        raise InputFileError(path, "not a UTF-8 text file") from None


def read_user_csv(path, raw: bytes | None = None) -> tuple[list[str], list[list[str]]]:
    """Header and rows (as text) of a CSV file a user wrote; :class:`InputFileError` for what cannot be meant.

    A UTF-8 byte-order mark is accepted; header names are stripped (case is kept). Refused, naming the line: an
    empty file, an empty or duplicated column name (which copy would count?), a row with more or fewer values than
    the header (values would be dropped or invented). Blank lines are skipped. ``raw``: the file's bytes, if they
    were read already (:func:`read_input_bytes`).
    """
    path = Path(path)
    text = _text_of(path, raw)
    rows = [(number, row) for number, row in enumerate(csv.reader(_io.StringIO(text)), start=1) if row]
    if not rows:
        raise InputFileError(path, "empty file: the header row is missing")
    header = [name.strip() for name in rows[0][1]]
    seen = set()
    for name in header:
        if not name:
            raise InputFileError(path, "line 1: an empty column name in the header")
        if name.lower() in seen:
            raise InputFileError(path, f"line 1: column {name!r} appears twice")
        seen.add(name.lower())
    body = []
    for number, row in rows[1:]:
        if len(row) != len(header):
            raise InputFileError(path, f"line {number}: {len(row)} values for {len(header)} columns")
        body.append(row)
    return header, body


def _depth(obj, limit: int) -> int:
    """Nesting depth of parsed JSON, iteratively (stops counting past ``limit``)."""
    deepest, stack = 0, [(obj, 1)]
    while stack:
        node, level = stack.pop()
        if isinstance(node, (dict, list)):
            deepest = max(deepest, level)
            if deepest > limit:
                return deepest
            stack.extend((child, level + 1) for child in (node.values() if isinstance(node, dict) else node))
    return deepest


def read_user_json(path, max_depth: int = MAX_JSON_DEPTH, raw: bytes | None = None):
    """A JSON file a user wrote; :class:`InputFileError` for invalid JSON or nesting deeper than ``max_depth``.
    ``raw``: the file's bytes, if they were read already (:func:`read_input_bytes`)."""
    path = Path(path)
    text = _text_of(path, raw)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"invalid JSON: {exc.msg} (line {exc.lineno})") from None
    except RecursionError:
        raise InputFileError(path, f"JSON nested deeper than {max_depth} levels") from None
    if _depth(data, max_depth) > max_depth:
        raise InputFileError(path, f"JSON nested deeper than {max_depth} levels")
    return data
