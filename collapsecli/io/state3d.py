"""3D many-body state files: ``state.csv`` with the columns x, y, z, vx, vy, vz (and optionally wx, wy, wz, box)
or ``state.npz`` with the same arrays; the cube side from the file's ``box`` column, else from the
``metadata.json`` beside it, else from ``--nu``. Validation is the core's
(:func:`collapsecli.core.many_body3d.scene.state_from_columns`)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from collapsecli.core.errors import InputFileError
from collapsecli.core.many_body3d.scene import STATE_COLUMNS, SphereState, box_side3d, state_from_columns
from collapsecli.io.scenes import (BOX_FROM_FILE, BOX_FROM_METADATA, BOX_FROM_NU, ZIP_MAGIC, _box_from_metadata,
                                   _read_columns, _read_npz_columns, _recorded_box)
from collapsecli.io.tables import read_input_bytes, write_table


def read_state3d(path, nu: float) -> tuple[SphereState, str]:
    """``(state, where the cube side came from)`` of a 3D state file ('-' reads standard input)."""
    path = Path(path)
    raw = read_input_bytes(path)
    cols = _read_npz_columns(path, raw) if raw[:4] == ZIP_MAGIC else _read_columns(path, raw)
    known = {*STATE_COLUMNS, "box"}
    unknown = [c for c in cols if c not in known]
    if unknown:
        raise InputFileError(path, f"unknown column(s) {', '.join(map(repr, unknown))} (a 3D state has x, y, z, "
                                   "vx, vy, vz, optionally wx, wy, wz and box)")
    for name, values in cols.items():
        if isinstance(values, list):
            raise InputFileError(path, f"column {name} must hold numbers")
    n = len(cols.get("x", []))
    box, source = _recorded_box(cols, path), BOX_FROM_FILE
    if box is None:
        box, source = _box_from_metadata(path, n) if str(path) != "-" else None, BOX_FROM_METADATA
    if box is None:
        box, source = box_side3d(max(n, 1), nu), BOX_FROM_NU
    return state_from_columns(cols, box, path), source


def write_state3d(path, state: SphereState) -> Path:
    """Write ``state.csv`` (or ``.npz`` by the suffix) with the columns of :meth:`SphereState.columns`."""
    return write_table(path, state.columns())
