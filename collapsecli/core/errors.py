"""Domain errors. The CLI turns them into one-line messages: ``ParameterError`` exits 2, ``RunError`` exits 1."""

from __future__ import annotations


class CollapseError(Exception):
    """Base of every error the core raises on purpose."""


class ParameterError(CollapseError, ValueError):
    """A parameter outside its allowed range.

    ``name`` is the physics name, which is also the CLI option (``r`` -> ``--r``); ``allowed`` says the range.
    """

    def __init__(self, name: str, value, allowed: str, detail: str = ""):
        self.name = name
        self.value = value
        self.allowed = allowed
        self.detail = detail
        text = f"{name} = {value!r} is not allowed ({allowed})"
        if detail:
            text += f": {detail}"
        super().__init__(text)


class InputFileError(CollapseError, ValueError):
    """A scene, state or checkpoint file that cannot be used (missing columns, NaN, overlaps, ...)."""

    def __init__(self, path, detail: str):
        self.path = str(path)
        self.detail = detail
        super().__init__(f"{path}: {detail}")


class RunError(CollapseError, RuntimeError):
    """A run that could not be carried out (worker failure, unreachable scheduler, unwritable output, ...)."""
