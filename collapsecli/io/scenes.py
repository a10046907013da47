"""User scene and state files: what a run starts from, read from and written to disk.

- three-body scene files (:func:`load_scene`): JSON or CSV with x, y, vx, vy (and the spin omega, alias w) for three disks;
- many-body state files: ``state.csv`` with the columns ``x, y, vx, vy, omega``, or ``state.npz`` with the same
  arrays (what a run above ``STATE_CSV_MAX_N`` disks writes) (:func:`read_state`, :func:`write_state`), the box
  side from the ``metadata.json`` beside the file.

The parsers live here; the core keeps the objects and their validation (:func:`collapsecli.core.three_body.
scene_problem`, :func:`collapsecli.core.many_body.check_state`), so a scene read from a file is checked exactly like
one built in memory. Files are read with the strict readers of :mod:`collapsecli.io.tables` (a UTF-8 byte-order mark
is accepted; duplicated columns, ragged rows and JSON nested absurdly deep are refused). Every error is an
:class:`~collapsecli.core.errors.InputFileError` naming the file and the problem (one line at the CLI, exit 2).
"""

from __future__ import annotations

import io as _io
import json
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np

from collapsecli.core.errors import InputFileError
from collapsecli.core.many_body import DEFAULT_NU, ManyBodyState, box_side, check_state
from collapsecli.core.params import check_range
# (the three-body cores, and the mpmath they import, are imported by the functions that read their scenes: a
# many-body run reads no scene and does not pay for them at start-up)
from collapsecli.io.tables import read_input_bytes, read_user_csv, read_user_json, write_table

# ---------------------------------------------------------------------------------------------------------------
# three-body scene files
# ---------------------------------------------------------------------------------------------------------------

#: Columns every three-body scene row needs (the spin is optional, default 0).
SCENE_COLUMNS = ("x", "y", "vx", "vy")
#: The spin's name (as in state files, DESIGN.md: the spin omega) and the alias earlier scene files used.
SPIN_NAMES = ("omega", "w")
#: Further columns a scene file may have without meaning physics: the disk number (:meth:`Scene.as_columns`).
IGNORED_SCENE_COLUMNS = ("disk",)


def _spin_name(names, path) -> str | None:
    """The spin column (or key) among ``names``: ``omega`` or its alias ``w``, not both; None if absent."""
    present = [name for name in SPIN_NAMES if name in names]
    if len(present) > 1:
        raise InputFileError(path, "has both 'omega' and 'w': give the spin once (omega; w is its alias)")
    return present[0] if present else None


def _refuse_unknown(names, path, where: str) -> None:
    """A column or key a scene does not know would be dropped silently (a spin misnamed becomes 0): refuse it."""
    known = {*SCENE_COLUMNS, *SPIN_NAMES, *IGNORED_SCENE_COLUMNS}
    unknown = [name for name in names if name not in known]
    if unknown:
        raise InputFileError(path, f"{where}unknown {'column' if where == '' else 'key'}(s) {', '.join(map(repr, unknown))}"
                                   f" (a scene has x, y, vx, vy and the spin omega (alias w); disk is allowed)")


def _disk_rows(disks, path) -> np.ndarray:
    """(n, 5) rows x, y, vx, vy, omega of a JSON list of disk objects."""
    rows = []
    for k, disk in enumerate(disks):
        if not isinstance(disk, dict):
            raise InputFileError(path, f"disk {k} must be an object with x, y, vx, vy (and optionally omega)")
        _refuse_unknown(list(disk), path, f"disk {k}: ")
        spin = _spin_name(disk, path)
        try:
            rows.append([float(disk[c]) for c in SCENE_COLUMNS] + [float(disk[spin]) if spin else 0.0])
        except KeyError as exc:
            raise InputFileError(path, f"disk {k} has no {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise InputFileError(path, f"disk {k}: x, y, vx, vy, omega must be numbers") from None
    return np.array(rows, dtype=float).reshape(-1, 5)


def _scene_from_mapping(data, path) -> tuple:
    """``(x, v, omega)`` of parsed JSON: ``{x, v, omega}``, ``{disks: [...]}`` or a list of disks."""
    if isinstance(data, dict) and "disks" in data:
        data = data["disks"]
    if isinstance(data, dict):
        unknown = [key for key in data if key not in ("x", "v", *SPIN_NAMES)]
        if unknown:
            raise InputFileError(path, f"unknown key(s) {', '.join(map(repr, unknown))} (need 'x', 'v' and "
                                       "optionally the spins 'omega' (alias 'w'))")
        spin = _spin_name(data, path)
        try:
            x, v = np.array(data["x"], dtype=float), np.array(data["v"], dtype=float)
            w = np.array(data[spin] if spin else [0.0, 0.0, 0.0], dtype=float)
        except KeyError as exc:
            raise InputFileError(path, f"missing key {exc.args[0]!r} (need 'x', 'v' and optionally 'omega', or "
                                       "'disks': [{x, y, vx, vy, omega}, ...])") from None
        except (TypeError, ValueError):
            raise InputFileError(path, "'x', 'v', 'omega' must be lists of numbers ([[x, y], ...] and "
                                       "[omega, ...])") from None
        return x, v, w
    if isinstance(data, list):
        table = _disk_rows(data, path)
        return table[:, 0:2], table[:, 2:4], table[:, 4]
    raise InputFileError(path, "expected an object {x, v, omega} or {disks: [...]} or a list of disks")


def _scene_from_csv(path: Path, raw: bytes) -> tuple:
    """``(x, v, omega)`` of a CSV with a header naming x, y, vx, vy (and optionally omega, alias w; and disk)."""
    header, body = read_user_csv(path, raw)
    names = [h.lower() for h in header]
    missing = [c for c in SCENE_COLUMNS if c not in names]
    if missing:
        raise InputFileError(path, f"CSV needs the columns x, y, vx, vy (and optionally omega); missing {missing}")
    _refuse_unknown(names, path, "")
    spin = _spin_name(names, path)
    index = {name: k for k, name in enumerate(names)}
    rows = []
    for line, row in enumerate(body, start=2):
        try:
            rows.append([float(row[index[c]]) for c in SCENE_COLUMNS]
                        + [float(row[index[spin]] or 0.0) if spin else 0.0])
        except (TypeError, ValueError):
            raise InputFileError(path, f"line {line}: x, y, vx, vy, omega must be numbers") from None
    table = np.array(rows, dtype=float).reshape(-1, 5)
    return table[:, 0:2], table[:, 2:4], table[:, 4]


def _starts_like_json(raw: bytes) -> bool:
    """True if the first non-blank character opens a JSON object or list (a JSON scene without .json)."""
    return raw[:4096].decode("utf-8-sig", errors="replace").lstrip().startswith(("{", "["))


def load_scene(path) -> Scene:
    """Read a three-body scene from JSON or CSV; raises :class:`InputFileError` naming the file and the problem.

    JSON: ``{"x": [[x, y] x3], "v": [[vx, vy] x3], "omega": [omega x3]}`` or ``{"disks": [{"x":, "y":, "vx":,
    "vy":, "omega":} x3]}`` (or that list alone). CSV: a header with ``x, y, vx, vy`` and optionally ``omega`` (and
    ``disk``), three rows. The spin ``omega`` (alias ``w``) defaults to 0; any other column or key is refused (it
    would be dropped silently). Units R = m = 1 (the CSV format of :meth:`Scene.as_columns`). ``path`` may be
    ``-`` (standard input) or a pipe: the file is read once, and its format told from its first characters.
    The scene records the file's content (``info['initial_condition']``), so a run's metadata holds what it ran.
    """
    from collapsecli.core.three_body import Scene, scene_problem

    path = Path(path)
    raw = read_input_bytes(path)
    if path.suffix.lower() == ".json" or _starts_like_json(raw):
        x, v, w = _scene_from_mapping(read_user_json(path, raw=raw), path)
    else:
        x, v, w = _scene_from_csv(path, raw)
    if x.ndim != 2 or x.shape[0] != 3 or v.shape != x.shape or np.shape(w) != (3,):
        raise InputFileError(path, f"need exactly 3 disks with x, y, vx, vy (and optionally omega); got {len(x)}")
    problem = scene_problem(x, v, np.asarray(w))
    if problem:
        raise InputFileError(path, problem)
    return Scene(x, v, w, "file", {"path": str(path)})


#: Columns every 3D scene row needs (the spin components ``wx, wy, wz`` are optional, default 0).
SCENE3D_COLUMNS = ("x", "y", "z", "vx", "vy", "vz")
SCENE3D_SPINS = ("wx", "wy", "wz")


def _sphere_rows(rows, path) -> np.ndarray:
    """(3, 9) float rows x, y, z, vx, vy, vz, wx, wy, wz of a list of mappings (JSON objects or CSV rows); a key
    that is none of these is refused (it would be dropped silently)."""
    known = set(SCENE3D_COLUMNS) | set(SCENE3D_SPINS) | {"sphere"}
    out = []
    for k, row in enumerate(rows):
        if not isinstance(row, dict):
            raise InputFileError(path, f"sphere {k} must be an object with x, y, z, vx, vy, vz (and wx, wy, wz)")
        unknown = sorted(set(row) - known)
        if unknown:
            raise InputFileError(path, f"sphere {k}: unknown key(s) {unknown} (known: x, y, z, vx, vy, vz, wx, wy, "
                                       f"wz, sphere)")
        try:
            out.append([float(row[c]) for c in SCENE3D_COLUMNS] + [float(row.get(c) or 0.0) for c in SCENE3D_SPINS])
        except KeyError as exc:
            raise InputFileError(path, f"sphere {k} has no {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise InputFileError(path, f"sphere {k}: x, y, z, vx, vy, vz, wx, wy, wz must be numbers") from None
    return np.array(out, dtype=float).reshape(-1, 9)


def load_scene3d(path) -> Scene3D:
    """Read a three-sphere scene (``collapse three-body --dim 3 --scene``): JSON ``{"spheres": [{x, y, z, vx, vy,
    vz, wx, wy, wz} x3]}`` (or that list alone), or CSV with a header naming ``x, y, z, vx, vy, vz`` and optionally
    ``wx, wy, wz`` (the format of :meth:`Scene3D.as_columns`), three rows. Spins default to 0; R = m = 1. ``path``
    may be ``-`` or a pipe: the file is read once and its format told from its first characters (as
    :func:`load_scene`)."""
    from collapsecli.core.three_body3d import Scene3D, scene3d_problem

    path = Path(path)
    raw = read_input_bytes(path)
    if path.suffix.lower() == ".json" or _starts_like_json(raw):
        data = read_user_json(path, raw=raw)
        if isinstance(data, dict) and "spheres" in data:
            data = data["spheres"]
        if not isinstance(data, list):
            raise InputFileError(path, "expected {\"spheres\": [...]} or a list of three spheres")
        table = _sphere_rows(data, path)
    else:
        header, body = read_user_csv(path, raw)
        names = [h.lower() for h in header]
        missing = [c for c in SCENE3D_COLUMNS if c not in names]
        if missing:
            raise InputFileError(path, f"CSV needs the columns x, y, z, vx, vy, vz (and optionally wx, wy, wz); "
                                       f"missing {missing}")
        table = _sphere_rows([dict(zip(names, raw_row)) for raw_row in body], path)
    if table.shape[0] != 3:
        raise InputFileError(path, f"need exactly 3 spheres; got {table.shape[0]}")
    x, v, w = table[:, 0:3], table[:, 3:6], table[:, 6:9]
    problem = scene3d_problem(x, v, w)
    if problem:
        raise InputFileError(path, problem)
    return Scene3D(x, v, w, "file", {"path": str(path)})


# ====================================================================================== many-body state files ==
#: Columns of a many-body state file, in order.
STATE_COLUMNS = ("x", "y", "vx", "vy", "omega")


def _read_columns(path: Path, raw: bytes) -> dict:
    """Columns of a CSV file with a header row: numeric ones as float arrays, others as lists of text."""
    header, body = read_user_csv(path, raw)
    cols: dict = {}
    for k, name in enumerate(header):
        text = [row[k] for row in body]
        try:
            cols[name] = np.array([float(v) for v in text], dtype=float)
        except ValueError:
            cols[name] = text
    return cols


def _metadata_disk_count(record) -> Optional[int]:
    """Disk count recorded in a run's ``metadata.json`` (``parameters.n`` or ``summary.n``), or None."""
    for where in (record.get("parameters"), record.get("summary"), record):
        if isinstance(where, dict) and isinstance(where.get("n"), (int, float)) and not isinstance(where.get("n"),
                                                                                                   bool):
            return int(where["n"])
    return None


def _box_from_metadata(path: Path, n: int) -> Optional[float]:
    """The box side recorded in ``metadata.json`` beside ``path`` (None if absent or unreadable); its disk count
    must be ``n``."""
    meta = path.parent / "metadata.json"
    if not meta.is_file():
        return None
    try:
        record = json.loads(meta.read_text(encoding="utf-8"))
        box = float(record["box_side"])
    except (KeyError, TypeError, ValueError, OSError, AttributeError, RecursionError):  # unusable: no box side
        return None
    saved_n = _metadata_disk_count(record)
    if saved_n is not None and saved_n != n:
        raise InputFileError(path, f"has {n} disks but the metadata.json beside it (box side {box:.6g}) "
                                   f"describes {saved_n}; the box side would not fit")
    return box


def _read_npz_columns(path: Path, raw: bytes) -> dict:
    """The arrays of a state ``.npz`` (no pickled objects): 1-D numeric ones as float64, others as lists (refused
    by the column check, like text columns of a CSV)."""
    try:
        data = np.load(_io.BytesIO(raw), allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputFileError(path, f"not a readable .npz state file ({type(exc).__name__})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise InputFileError(path, "holds one array, not the named arrays x, y, vx, vy, omega")
    try:
        cols = {}
        for name in data.files:
            values = data[name]
            numeric = np.issubdtype(values.dtype, np.floating) or np.issubdtype(values.dtype, np.integer)
            cols[name] = values.astype(np.float64) if values.ndim == 1 and numeric else [None]
        return cols
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:  # a truncated or corrupt member
        raise InputFileError(path, f"not a readable .npz state file ({type(exc).__name__})") from None
    finally:
        data.close()


#: Where the box side of a state file came from (:func:`read_state_and_box_source`).
BOX_FROM_FILE, BOX_FROM_ARGUMENT, BOX_FROM_METADATA, BOX_FROM_NU = "file", "argument", "metadata.json", "nu"
#: The column of a state file that records its box side (the same value on every row).
BOX_COLUMN = "box"
#: A zip archive (``.npz``) starts so; a state file's format is told from its content, since a pipe has no suffix.
ZIP_MAGIC = b"PK\x03\x04"


def _recorded_box(cols: dict, path: Path) -> Optional[float]:
    """The box side a state file records in its own ``box`` column (one value), or None."""
    if BOX_COLUMN not in cols:
        return None
    values = cols[BOX_COLUMN]
    if isinstance(values, list) or values.size == 0 or not np.all(values == values[0]) or \
            not (np.isfinite(values[0]) and values[0] > 0):
        raise InputFileError(path, f"column {BOX_COLUMN!r} must hold the box side, one positive number on every row")
    return float(values[0])


def read_state(path, nu: Optional[float] = None, box: Optional[float] = None) -> ManyBodyState:
    """:func:`read_state_and_box_source` without the source."""
    return read_state_and_box_source(path, nu, box)[0]


def read_state_and_box_source(path, nu: Optional[float] = None, box: Optional[float] = None) -> tuple:
    """Read a state file written by a previous run: ``state.csv`` (columns x, y, vx, vy, omega) or ``state.npz``
    (arrays of those names; a file ending in ``.npz``).

    The box side comes from the file itself (its ``box`` column, written by :func:`write_state`), else from
    ``box``, else from ``metadata.json`` next to the file (key ``box_side``; its disk count must match the file's
    rows), else from ``nu`` (``sqrt(N pi / nu)``); a file read out of its folder then runs in the box ``nu`` gives,
    so the source is returned too: ``(state, source)`` with source one of ``BOX_FROM_*``. A box given beside a file
    that records another is refused. ``path`` may be ``-`` (standard input) or a pipe (read once). The state is checked (finite, inside the
    box, no overlaps). This starts a *new* run from a configuration; to continue an interrupted run bit for bit
    use :func:`collapsecli.core.many_body.resume` with the run's checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        raise InputFileError(path, "is a folder, not a state file")
    if str(path) != "-" and not path.exists():
        raise InputFileError(path, "no such file")
    raw = read_input_bytes(path)
    npz = path.suffix.lower() == ".npz" or raw.startswith(ZIP_MAGIC)
    cols = _read_npz_columns(path, raw) if npz else _read_columns(path, raw)
    if "omega" not in cols and "w" in cols:  # the three-body scene files' alias of the spin
        cols["omega"] = cols.pop("w")
    unknown = [name for name in cols if name not in (*STATE_COLUMNS, BOX_COLUMN)]
    if unknown:  # dropped silently, a misnamed column would change the physics
        raise InputFileError(path, f"unknown column(s) {', '.join(map(repr, unknown))} (a state file has x, y, vx, "
                                   f"vy, omega and the box side {BOX_COLUMN!r})")
    missing = [c for c in STATE_COLUMNS if c not in cols or isinstance(cols[c], list)]
    if missing:
        raise InputFileError(path, f"missing or non-numeric columns: {', '.join(missing)}")
    n = cols["x"].shape[0]
    if any(cols[c].shape[0] != n for c in STATE_COLUMNS):
        raise InputFileError(path, "the arrays x, y, vx, vy, omega differ in length")
    if n < 2:
        raise InputFileError(path, "needs at least 2 disks")
    from collapsecli.core.three_body import magnitude_problem

    too_large = magnitude_problem(np.zeros(0), np.concatenate([cols["vx"], cols["vy"]]), cols["omega"])
    if too_large:  # the same float64 bound as three-body scenes (the positions are bounded by the box)
        raise InputFileError(path, too_large)
    recorded = _recorded_box(cols, path)
    if recorded is not None and box is not None and float(box) != recorded:
        raise InputFileError(path, f"records box side {recorded!r}, not the {float(box)!r} given")
    source = BOX_FROM_FILE if recorded is not None else BOX_FROM_ARGUMENT
    box = recorded if recorded is not None else box
    beside = _box_from_metadata(path, n) if str(path) != "-" else None  # checks its disk count against the file's
    if recorded is not None and beside is not None and beside != recorded:
        raise InputFileError(path, f"records box side {recorded!r} but the metadata.json beside it says {beside!r}")
    if box is None:
        box, source = beside, BOX_FROM_METADATA
    if box is None:
        box = box_side(n, DEFAULT_NU if nu is None else check_range("nu", nu, 0.0, 1.0, lo_open=True))
        source = BOX_FROM_NU
    state = ManyBodyState(**{c: cols[c] for c in STATE_COLUMNS}, box=float(box))
    check_state(state, path)
    return state, source


def write_state(path, state: ManyBodyState) -> Path:
    """Write ``state`` atomically: ``.npz`` (binary arrays x, y, vx, vy, omega, box) if ``path`` ends so, else CSV
    (those columns, round-trip number text). Either reads back bit for bit with :func:`read_state`, box included."""
    return write_table(path, state.columns())
