"""Files that survive a crash: atomic replacement and fsynced appends (the bottom layer: no project imports).

Every file the tool writes goes through here, so one set of rules holds for all of them:

- a file is replaced atomically: written to a hidden temporary file in the same folder, flushed, fsynced, then moved
  into place with :func:`os.replace` (a reader, or an interrupted run, never sees a torn file);
- new files follow the umask, like any Unix tool (created with mode 0o666 & ~umask, never a fixed 0o600);
- an append (a checkpoint ledger line) is flushed and fsynced before it returns;
- a failure raises :class:`FileWriteError`, an :class:`OSError` whose text is one line naming the path;
- a folder may ask for an action just before its first file is created (:func:`before_first_write`): an output
  folder retires an earlier run's ``metadata.json`` there, so a command refused before it writes changes nothing.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import Callable, Iterable

#: Permission bits asked for when a file is created; the process umask then removes what it removes.
CREATE_MODE = 0o666


class FileWriteError(OSError):
    """A file that could not be written: ``str(error)`` is ``"cannot write PATH: REASON"``."""

    def __init__(self, path, reason: str, verb: str = "write"):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"cannot {verb} {path}: {reason}")

    def __str__(self) -> str:  # OSError's own text would be "[Errno None] ..."
        return self.args[0]


#: Folder (absolute path text) -> the action to run once, just before the first file is created in it or below it.
_FIRST_WRITE: dict[str, Callable[[], None]] = {}


def before_first_write(folder, action: Callable[[], None] | None) -> None:
    """Run ``action()`` once, just before this module first creates a file in ``folder`` (or below it); ``None``
    cancels a pending action. The action may create the folder; an exception it raises aborts that write."""
    key = os.path.abspath(folder)
    if action is None:
        _FIRST_WRITE.pop(key, None)
    else:
        _FIRST_WRITE[key] = action


def announce_write(path) -> None:
    """Run (and forget) the pending :func:`before_first_write` action of every folder that holds ``path``: for a
    change that is not a write (removing a file) and must come after that action."""
    _first_write(Path(path))


def _first_write(path: Path) -> None:
    """Run (and forget) the pending action of every folder that holds ``path``."""
    if not _FIRST_WRITE:
        return
    target = os.path.abspath(path)
    for key in [k for k in _FIRST_WRITE if os.path.commonpath([k, target]) == k]:
        action = _FIRST_WRITE.pop(key, None)
        if action is not None:
            action()


def _reason(exc: BaseException) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


def temporary_path(path: Path) -> Path:
    """A hidden, unique temporary name beside ``path`` (same folder, so ``os.replace`` is atomic)."""
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def _fsync_folder(folder: Path) -> None:
    """Make a rename durable: fsync the folder that holds it (best effort; not every file system allows it)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(path, write: Callable, *, binary: bool = False) -> Path:
    """Replace ``path`` atomically by what ``write(handle)`` writes into an open file.

    ``binary`` opens the temporary file in bytes mode (``np.savez``, figures), else text mode (UTF-8, no newline
    translation). On any failure, including KeyboardInterrupt, the temporary file is removed and ``path`` is left
    as it was. Returns ``path``.
    """
    path = Path(path)
    _first_write(path)
    tmp = temporary_path(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, CREATE_MODE)
    except OSError as exc:
        raise FileWriteError(path, _reason(exc)) from None
    try:
        if binary:
            handle = os.fdopen(fd, "wb")
        else:
            handle = os.fdopen(fd, "w", encoding="utf-8", newline="")
        with handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, FileWriteError):
            raise FileWriteError(path, _reason(exc)) from None
        raise
    _fsync_folder(path.parent)
    return path


def atomic_write_via_path(path, produce: Callable[[Path], None]) -> Path:
    """Replace ``path`` atomically by the file that ``produce(tmp)`` writes at the temporary path ``tmp``.

    For writers that want a file name rather than a handle (matplotlib picks the format from the suffix, so the
    temporary name keeps ``path``'s suffix). The temporary file is created first (umask-respecting), then handed
    over; it is fsynced before the rename and removed on any failure.
    """
    path = Path(path)
    _first_write(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, CREATE_MODE))
    except OSError as exc:
        raise FileWriteError(path, _reason(exc)) from None
    try:
        produce(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, FileWriteError):
            raise FileWriteError(path, _reason(exc)) from None
        raise
    _fsync_folder(path.parent)
    return path


def atomic_write_text(path, text: str) -> Path:
    """Replace ``path`` atomically by ``text`` (UTF-8)."""
    return atomic_write(path, lambda handle: handle.write(text))


def atomic_write_bytes(path, data: bytes) -> Path:
    """Replace ``path`` atomically by ``data``."""
    return atomic_write(path, lambda handle: handle.write(data), binary=True)


def atomic_write_lines(path, lines: Iterable[str]) -> Path:
    """Replace ``path`` atomically by ``lines``, each ended by a newline."""
    return atomic_write(path, lambda handle: handle.write("".join(line + "\n" for line in lines)))


class AppendLog:
    """A text file that grows one line at a time; each :meth:`append` is flushed and fsynced before it returns,
    so a killed process loses at most the line it was writing (a torn last line, which readers must drop)."""

    def __init__(self, path):
        self.path = Path(path)
        _first_write(self.path)
        try:
            fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, CREATE_MODE)
            self._handle = os.fdopen(fd, "a", encoding="utf-8", newline="")
        except OSError as exc:
            raise FileWriteError(self.path, _reason(exc), verb="append to") from None

    def append(self, line: str) -> None:
        """Write ``line`` and a newline, then flush and fsync."""
        try:
            self._handle.write(line + "\n")
            self._handle.flush()
            os.fsync(self._handle.fileno())
        except OSError as exc:
            raise FileWriteError(self.path, _reason(exc), verb="append to") from None

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._handle.close()

    def __enter__(self) -> "AppendLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
