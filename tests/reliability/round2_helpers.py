"""Helpers of the round-two reliability tests (issue 16): folder snapshots, the file policy of --out, a signal
delivered at a chosen write, reference runs and one-line checks.

Everything here works through the CLI (``collapsecli.cli.app.main``) and the OS (``os.replace``: the one call that
puts every atomically written file in place), never through the internals being restructured.
"""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

from collapsecli import io
from collapsecli.cli import app as cli_app
from conftest import COMMANDS, ERROR_PREFIX, assert_one_line_error

#: Commands that take --out.
OUT_COMMANDS = [name for name, spec in COMMANDS.items() if spec["out"]]

#: Files a run may keep beside metadata.json without listing them in metadata.json's "files" (resume state).
CHECKPOINTS = {"checkpoint.jsonl", "checkpoint.npz"}

#: The exit code of every status (collapsecli.core.run.Status.exit_code, as the README and DESIGN state it).
EXIT_OF_STATUS = {"completed": 0, "complete": 0, "collapsed": 0, "flew_apart": 0, "max_collisions": 0,
                  "wall_time": 0, "budget": 0, "precision_lost": 1, "max_events": 1, "failed": 1,
                  "interrupted": 130}


def cheap(command: str) -> list[str]:
    """``[command, *cheap options]`` of the reliability table."""
    return [command, *COMMANDS[command]["cheap"]]


def call_main(argv: list[str]) -> int:
    """Run ``collapse ARGV`` in this process without capturing; return the exit code."""
    saved = sys.argv
    sys.argv = ["collapse", *argv]
    try:
        cli_app.main(list(argv))
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = saved
    return 0  # pragma: no cover - main always exits


def snapshot(folder: Path) -> dict[str, bytes | str]:
    """Every entry below ``folder``: relative path -> bytes (files) or 'dir' (folders). Hidden files included."""
    folder = Path(folder)
    if not folder.exists():
        return {}
    result: dict[str, bytes | str] = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        result[rel] = "dir" if path.is_dir() else path.read_bytes()
    return result


def snapshot_diff(before: dict, after: dict) -> list[str]:
    """What changed between two snapshots, as short texts (empty: nothing)."""
    changes = [f"removed {k}" for k in before if k not in after]
    changes += [f"added {k}" for k in after if k not in before]
    changes += [f"changed {k}" for k in before if k in after and before[k] != after[k]]
    return sorted(changes)


def visible_files(folder: Path) -> set[str]:
    """Names of the regular, non-hidden files directly in ``folder``."""
    return {p.name for p in Path(folder).iterdir() if p.is_file() and not p.name.startswith(".")}


def unlisted_files(folder: Path) -> list[str]:
    """Files in ``folder`` that its metadata.json does not list (besides metadata.json and checkpoints): the
    stale-file policy says there are none."""
    meta = io.read_json(Path(folder) / "metadata.json")
    listed = set(meta.get("files") or [])
    return sorted(name for name in visible_files(folder) if name not in listed | CHECKPOINTS | {"metadata.json"})


def signal_at_writes(monkeypatch, out: Path, signals: list[int]):
    """Deliver ``signals[k]`` to this process (through the handler cli.app.main installed) just before the k-th
    file of the outputs is moved into ``out`` (os.replace of an atomic write; checkpoints, which are written during
    the computation too, are not counted). Returns the list of file names replaced, in order, for inspection."""
    real_replace = os.replace
    out = Path(out).resolve()
    seen: list[str] = []

    def replace(src, dst, *args, **kwargs):
        target = Path(os.fsdecode(dst))
        try:
            inside = target.resolve().parent == out
        except OSError:
            inside = False
        if inside and target.name not in CHECKPOINTS and not target.name.startswith("."):
            k = len(seen)
            seen.append(target.name)
            if k < len(signals):
                os.kill(os.getpid(), signals[k])
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", replace)
    return seen


#: Reference runs (command -> folder) shared by the tests of one session.
_REFERENCES: dict[tuple, Path] = {}


def reference_run(tmp_path_factory, argv: list[str]) -> tuple[int, Path]:
    """Run ``collapse ARGV --out DIR`` once per session (cached by ARGV); return (exit code, DIR)."""
    key = tuple(argv)
    if key not in _REFERENCES:
        folder = tmp_path_factory.mktemp("ref") / "out"
        code = call_main([*argv, "-q", "--out", str(folder)])
        _REFERENCES[key] = (code, folder)
    return _REFERENCES[key]


def one_line_or_warning(code: int, err: str, option: str) -> str:
    """The 'refuse or warn' contract of an option that cannot take effect: either exit 2 with one error line
    naming ``option``, or a finished run (exit 0) whose stderr has exactly one line naming ``option``, and that
    line is a warning. Returns that line."""
    assert "Traceback" not in err and "internal error" not in err, err
    # the option is named as typed ('--resume'), or, for a long name, as the word ('resume')
    spelled = [option] + ([option.lstrip("-")] if len(option.lstrip("-")) >= 4 else [])
    pattern = "|".join(rf"(?<![a-z-]){re.escape(s)}(?![a-z-])" for s in spelled)
    if code == 2:
        line = assert_one_line_error(code, err, 2)
        assert re.search(pattern, line), f"the refusal does not name {option}: {line}"
        return line
    assert code == 0, f"exit {code}; stderr: {err!r}"
    lines = [line for line in err.splitlines() if re.search(pattern, line)]
    assert len(lines) == 1, f"expected exactly one line naming {option}, got {lines!r} in {err!r}"
    assert re.search(r"warn|ignor", lines[0], re.I), f"not a warning: {lines[0]!r}"
    return lines[0]


def error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith(ERROR_PREFIX)]


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b\][^\x07]*\x07")


def screen_segments(text: str) -> list[str]:
    """What a terminal shows of ``text``, piece by piece: ANSI codes dropped, split at carriage returns and
    newlines (each redraw of a live progress bar is one piece)."""
    return [s for s in re.split(r"[\r\n]", ANSI.sub("", text)) if s.strip()]


def significant_digits(number: str) -> int:
    """Significant digits as printed: '0.0500' -> 3, '2.54e-05' -> 3, '12' -> 2."""
    mantissa = re.split(r"[eE]", number.strip().lstrip("+-<> "))[0]
    digits = mantissa.replace(".", "").lstrip("0")
    return len(digits) if digits else 1


def decimals(number: str) -> int:
    """Digits after the point as printed ('0.050' -> 3); sci notation counts its mantissa's decimals plus the
    exponent shift, i.e. the decimal place of the last digit."""
    text = number.strip().lstrip("+-<> ")
    mantissa, _, exponent = text.partition("e") if "e" in text else text.partition("E")
    places = len(mantissa.partition(".")[2])
    return places - int(exponent or 0)


def kill_signal_name(how: int) -> str:
    return {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}[how]


def representatives(values, keep):
    """``values`` as pytest params, those not in ``keep`` marked slow: a mechanism implemented once (e.g. in
    run_command) is tested on a few representatives by default and on every case under ``-m slow``."""
    import pytest

    keep = list(keep)
    slow = pytest.mark.slow
    return [value if value in keep else (pytest.param(*value, marks=slow) if isinstance(value, tuple)
                                         else pytest.param(value, marks=slow)) for value in values]


#: Round-2 tests that still fail (issue 16), marked xfail(strict=True) by conftest.py so that the gap stays
#: visible and the suite green: "file::test[id]" -> "issue 16 class N: what is missing".
KNOWN_GAPS: dict[str, str] = {}
