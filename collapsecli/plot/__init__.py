"""Figures (matplotlib, non-interactive Agg backend). Plot modules draw results; they compute no physics.

Shared helpers live here; each subcommand's figures live in a module of this package named after it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402

from collapsecli.core.errors import RunError  # noqa: E402

DPI = 120


def new_figure(width: float = 6.4, height: float = 4.8, **subplots):
    """A new ``(figure, axes)`` pair in the project's style."""
    fig, ax = plt.subplots(figsize=(width, height), constrained_layout=True, **subplots)
    return fig, ax


def save_figure(fig, path, dpi: int = DPI) -> Path:
    """Save ``fig`` atomically (format from the suffix, PNG by default) and close it."""
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix(".png")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    except OSError as exc:
        plt.close(fig)
        raise RunError(f"cannot write figure {path}: {exc.strerror or exc}") from exc
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise RunError(f"cannot write figure {path}: {exc.strerror or exc}") from exc
    finally:
        plt.close(fig)
    return path
