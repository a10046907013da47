"""User scene and state files: what a run starts from, read from and written to disk.

- three-body scene files (:func:`load_scene`): JSON or CSV with x, y, vx, vy (and w) for three disks;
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

import json
import zipfile
from pathlib import Path
from typing import Optional

import numpy as np

from collapsecli.core.errors import InputFileError
from collapsecli.core.many_body import DEFAULT_NU, ManyBodyState, box_side, check_state
from collapsecli.core.params import check_range
from collapsecli.core.three_body import Scene, magnitude_problem, scene_problem
from collapsecli.core.three_body3d import Scene3D, scene3d_problem
from collapsecli.io.tables import read_user_csv, read_user_json, write_table

# ---------------------------------------------------------------------------------------------------------------
# three-body scene files
# ---------------------------------------------------------------------------------------------------------------

#: Columns every three-body scene row needs (the spin ``w`` is optional, default 0).
SCENE_COLUMNS = ("x", "y", "vx", "vy")


def _disk_rows(disks, path) -> np.ndarray:
    """(n, 5) rows x, y, vx, vy, w of a JSON list of disk objects."""
    rows = []
    for k, disk in enumerate(disks):
        if not isinstance(disk, dict):
            raise InputFileError(path, f"disk {k} must be an object with x, y, vx, vy (and optionally w)")
        try:
            rows.append([float(disk[c]) for c in SCENE_COLUMNS] + [float(disk.get("w", 0.0))])
        except KeyError as exc:
            raise InputFileError(path, f"disk {k} has no {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise InputFileError(path, f"disk {k}: x, y, vx, vy, w must be numbers") from None
    return np.array(rows, dtype=float).reshape(-1, 5)


def _scene_from_mapping(data, path) -> tuple:
    """``(x, v, w)`` of parsed JSON: ``{x, v, w}``, ``{disks: [...]}`` or a list of disks."""
    if isinstance(data, dict) and "disks" in data:
        data = data["disks"]
    if isinstance(data, dict):
        try:
            x, v = np.array(data["x"], dtype=float), np.array(data["v"], dtype=float)
            w = np.array(data.get("w", [0.0, 0.0, 0.0]), dtype=float)
        except KeyError as exc:
            raise InputFileError(path, f"missing key {exc.args[0]!r} (need 'x', 'v' and optionally 'w', or "
                                       "'disks': [{x, y, vx, vy, w}, ...])") from None
        except (TypeError, ValueError):
            raise InputFileError(path, "'x', 'v', 'w' must be lists of numbers ([[x, y], ...] and [w, ...])") from None
        return x, v, w
    if isinstance(data, list):
        table = _disk_rows(data, path)
        return table[:, 0:2], table[:, 2:4], table[:, 4]
    raise InputFileError(path, "expected an object {x, v, w} or {disks: [...]} or a list of disks")


def _scene_from_csv(path: Path) -> tuple:
    """``(x, v, w)`` of a CSV with a header naming x, y, vx, vy (and optionally w); other columns ignored."""
    header, body = read_user_csv(path)
    names = [h.lower() for h in header]
    missing = [c for c in SCENE_COLUMNS if c not in names]
    if missing:
        raise InputFileError(path, f"CSV needs the columns x, y, vx, vy (and optionally w); missing {missing}")
    index = {name: k for k, name in enumerate(names)}
    rows = []
    for line, raw in enumerate(body, start=2):
        try:
            rows.append([float(raw[index[c]]) for c in SCENE_COLUMNS]
                        + [float(raw[index["w"]] or 0.0) if "w" in index else 0.0])
        except (TypeError, ValueError):
            raise InputFileError(path, f"line {line}: x, y, vx, vy, w must be numbers") from None
    table = np.array(rows, dtype=float).reshape(-1, 5)
    return table[:, 0:2], table[:, 2:4], table[:, 4]


def _starts_like_json(path: Path) -> bool:
    """True if the file's first non-blank character opens a JSON object or list (a JSON scene without .json)."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(4096).decode("utf-8-sig", errors="replace").lstrip()
    except OSError:
        return False  # read_user_csv reports the problem with the file
    return head.startswith(("{", "["))


def load_scene(path) -> Scene:
    """Read a three-body scene from JSON or CSV; raises :class:`InputFileError` naming the file and the problem.

    JSON: ``{"x": [[x, y] x3], "v": [[vx, vy] x3], "w": [w x3]}`` or ``{"disks": [{"x":, "y":, "vx":, "vy":, "w":}
    x3]}`` (or that list alone). CSV: a header with ``x, y, vx, vy`` and optionally ``w`` (other columns ignored),
    three rows. ``w`` defaults to 0. Units R = m = 1 (the CSV format of :meth:`Scene.as_columns`).
    """
    path = Path(path)
    if path.suffix.lower() == ".json" or _starts_like_json(path):
        x, v, w = _scene_from_mapping(read_user_json(path), path)
    else:
        x, v, w = _scene_from_csv(path)
    if x.ndim != 2 or x.shape[0] != 3 or v.shape != x.shape or np.shape(w) != (3,):
        raise InputFileError(path, f"need exactly 3 disks with x, y, vx, vy (and optionally w); got {len(x)}")
    problem = scene_problem(x, v, np.asarray(w))
    if problem:
        raise InputFileError(path, problem)
    return Scene(x, v, w, "file", {"path": str(path)})


#: Columns every 3D scene row needs (the spin components ``wx, wy, wz`` are optional, default 0).
SCENE3D_COLUMNS = ("x", "y", "z", "vx", "vy", "vz")
SCENE3D_SPINS = ("wx", "wy", "wz")


def _sphere_rows(rows, path) -> np.ndarray:
    """(3, 9) float rows x, y, z, vx, vy, vz, wx, wy, wz of a list of mappings (JSON objects or CSV rows)."""
    out = []
    for k, row in enumerate(rows):
        if not isinstance(row, dict):
            raise InputFileError(path, f"sphere {k} must be an object with x, y, z, vx, vy, vz (and wx, wy, wz)")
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
    ``wx, wy, wz`` (the format of :meth:`Scene3D.as_columns`), three rows. Spins default to 0; R = m = 1."""
    path = Path(path)
    if path.suffix.lower() == ".json" or _starts_like_json(path):
        data = read_user_json(path)
        if isinstance(data, dict) and "spheres" in data:
            data = data["spheres"]
        if not isinstance(data, list):
            raise InputFileError(path, "expected {\"spheres\": [...]} or a list of three spheres")
        table = _sphere_rows(data, path)
    else:
        header, body = read_user_csv(path)
        names = [h.lower() for h in header]
        missing = [c for c in SCENE3D_COLUMNS if c not in names]
        if missing:
            raise InputFileError(path, f"CSV needs the columns x, y, z, vx, vy, vz (and optionally wx, wy, wz); "
                                       f"missing {missing}")
        table = _sphere_rows([dict(zip(names, raw)) for raw in body], path)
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


def _read_columns(path: Path) -> dict:
    """Columns of a CSV file with a header row: numeric ones as float arrays, others as lists of text."""
    header, body = read_user_csv(path)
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


def _read_npz_columns(path: Path) -> dict:
    """The arrays of a state ``.npz`` (no pickled objects): 1-D numeric ones as float64, others as lists (refused
    by the column check, like text columns of a CSV)."""
    try:
        data = np.load(path, allow_pickle=False)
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


def read_state(path, nu: Optional[float] = None, box: Optional[float] = None) -> ManyBodyState:
    """Read a state file written by a previous run: ``state.csv`` (columns x, y, vx, vy, omega) or ``state.npz``
    (arrays of those names; a file ending in ``.npz``).

    The box side comes from ``box``, else from ``metadata.json`` next to the file (key ``box_side``; its disk count
    must match the file's rows), else from ``nu`` (``sqrt(N pi / nu)``). The state is checked (finite, inside the
    box, no overlaps). This starts a *new* run from a configuration; to continue an interrupted run bit for bit
    use :func:`collapsecli.core.many_body.resume` with the run's checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        raise InputFileError(path, "is a folder, not a state file")
    if not path.exists():
        raise InputFileError(path, "no such file")
    cols = _read_npz_columns(path) if path.suffix.lower() == ".npz" else _read_columns(path)
    missing = [c for c in STATE_COLUMNS if c not in cols or isinstance(cols[c], list)]
    if missing:
        raise InputFileError(path, f"missing or non-numeric columns: {', '.join(missing)}")
    n = cols["x"].shape[0]
    if any(cols[c].shape[0] != n for c in STATE_COLUMNS):
        raise InputFileError(path, "the arrays x, y, vx, vy, omega differ in length")
    if n < 2:
        raise InputFileError(path, "needs at least 2 disks")
    too_large = magnitude_problem(np.zeros(0), np.concatenate([cols["vx"], cols["vy"]]), cols["omega"])
    if too_large:  # the same float64 bound as three-body scenes (the positions are bounded by the box)
        raise InputFileError(path, too_large)
    if box is None:
        box = _box_from_metadata(path, n)
    if box is None:
        box = box_side(n, DEFAULT_NU if nu is None else check_range("nu", nu, 0.0, 1.0, lo_open=True))
    state = ManyBodyState(**{c: cols[c] for c in STATE_COLUMNS}, box=float(box))
    check_state(state, path)
    return state


def write_state(path, state: ManyBodyState) -> Path:
    """Write ``state`` atomically: ``.npz`` (binary arrays x, y, vx, vy, omega) if ``path`` ends so, else CSV
    (those columns, round-trip number text). Either reads back bit for bit with :func:`read_state`."""
    return write_table(path, state.columns())
