"""The ``--out`` folder: checked before any work (exit 2), created on the first write, closed by ``metadata.json``.

The policy, in the order a run meets it:

1. :func:`check_output_dir` (before any work): the folder exists or can be created and is writable, and no file
   the command writes is blocked by a folder of that name; otherwise exit 2. Nothing is changed.
2. :func:`claim_output_dir`: just before the first file of the run lands in the folder (whoever writes it: the
   CLI, or the core appending a checkpoint), the folder is created and an earlier ``metadata.json`` removed, so a
   folder without ``metadata.json`` holds an unfinished run. A command refused before that point (bad option,
   mismatching checkpoint) leaves the folder exactly as it was.
3. :func:`remove_stale_files` (just before ``metadata.json``): files of an earlier run that this run did not write
   are removed, so that every file beside ``metadata.json`` is listed in it. Checkpoints are resume state and
   are kept.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from pathlib import Path

from collapsecli import __version__
from collapsecli._files import CREATE_MODE, announce_write, before_first_write, temporary_path
from collapsecli.core.errors import ParameterError, RunError
from collapsecli.io.tables import read_json, write_json

#: The name of the record that closes a finished run's folder.
METADATA_NAME = "metadata.json"

#: Resume state, which a later run never removes as stale (it refuses or replaces it instead).
CHECKPOINT_NAMES = frozenset({"checkpoint.jsonl", "checkpoint.npz"})

class OutputFolderError(ParameterError, RunError):
    """An ``--out`` folder that cannot be used. A usage error (exit 2, it names ``--out``), and a
    :class:`RunError` for callers of the io layer that catch those."""

    def __init__(self, path, detail: str):
        super().__init__("out", str(path), "a folder that exists or can be created, and is writable", detail)


def _probe_writable(folder: Path) -> str | None:
    """None if a file can be created in ``folder`` (tried for real: root ignores permission bits, a read-only
    mount does not), else the reason."""
    tmp = temporary_path(Path(folder) / "collapse-probe")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, CREATE_MODE)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    return None


def check_output_dir(path, writes=()) -> Path:
    """Check, without creating anything, that ``path`` can serve as an output folder.

    ``writes``: names of the files the command may write there; one that exists as something other than a
    regular file (a folder of that name) is refused now rather than half-way through the outputs.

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
        for name in (METADATA_NAME, *writes):
            target = path / name
            if (target.exists() or target.is_symlink()) and not target.is_file():
                raise OutputFolderError(path, f"{name} in it is not a regular file (a folder?); the run must "
                                        "write that file")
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


def claim_output_dir(path) -> None:
    """Arrange that just before the first file is written in ``path`` (by anyone, through
    :mod:`collapsecli._files`) the folder is created and an earlier run's ``metadata.json`` is removed."""
    path = Path(path)

    def retire() -> None:
        prepare_output_dir(path)
        try:
            (path / METADATA_NAME).unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise OutputFolderError(path, f"cannot remove the earlier {METADATA_NAME} ({exc.strerror or exc})") \
                from None

    before_first_write(path, retire)


def release_output_dir(path) -> None:
    """Cancel a pending :func:`claim_output_dir` (the command ended without writing anything)."""
    before_first_write(path, None)


def listed_files(path) -> list[str]:
    """The files that the ``metadata.json`` in ``path`` lists (none if there is no readable one)."""
    try:
        files = read_json(Path(path) / METADATA_NAME).get("files")
    except Exception:  # absent, a folder, damaged, not an object: an earlier run we know nothing of
        return []
    return [name for name in files if isinstance(name, str) and name and Path(name).name == name] \
        if isinstance(files, list) else []


def remove_stale_files(path, candidates, written) -> list[str]:
    """Remove the regular files named in ``candidates`` (the files this command can write, and those the earlier
    ``metadata.json`` listed) that are not in ``written`` (this run's files); checkpoints and ``metadata.json``
    are kept. Returns the names removed."""
    announce_write(Path(path) / METADATA_NAME)  # the earlier metadata.json goes first: it lists these files
    removed = []
    for name in sorted(set(candidates) - set(written) - CHECKPOINT_NAMES - {METADATA_NAME}):
        target = Path(path) / name
        if target.is_file() and not target.is_symlink():
            try:
                target.unlink()
            except FileNotFoundError:
                continue
            except OSError as exc:
                raise RunError(f"cannot remove the stale file {target} of an earlier run: "
                               f"{exc.strerror or exc}") from None
            removed.append(name)
    return removed


def metadata(command: str, parameters: dict, *, seed=None, status: str | None = None,
             message: str | None = None, timings: dict | None = None, extra: dict | None = None) -> dict:
    """The ``metadata.json`` record: version, command line, parameters, seed, status, timings, machine.

    ``mpmath_backend`` says which integer arithmetic mpmath ran on: ``"gmpy"`` with the ``fast`` extra (gmpy2,
    GMP) installed, ``"python"`` without; the extended-precision digits agree, only the speed differs.
    """
    from mpmath.libmp import BACKEND as mpmath_backend  # imported here: only writing metadata needs it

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
        "mpmath_backend": mpmath_backend,
    }
    if extra:
        record.update(extra)
    return record


def write_metadata(out_dir, record: dict) -> Path:
    """Write ``metadata.json`` into ``out_dir`` atomically."""
    return write_json(Path(out_dir) / METADATA_NAME, record)

