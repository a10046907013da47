"""Round three, class 1 (issue 26): a stdout reader that exits early (``| true``, ``| head -1``) loses nothing.

Every command writes its files first (``metadata.json`` last), then stdout. A reader that has gone is no error: the
run finishes, its folder is complete, it exits as its run deserves (0 here) and prints no error line. Each command
runs as a subprocess in a real shell pipeline, since the broken pipe is the OS's, not a mock's.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from conftest import COLLAPSE, COMMANDS, ERROR_PREFIX, subprocess_env
from round2_helpers import representatives, unlisted_files

#: Commands with data on stdout, and the format each is asked for.
STDOUT_COMMANDS = [(name, fmt) for name, spec in COMMANDS.items() if spec.get("format", True)
                   for fmt in ("csv", "json")]
#: Readers that leave early: one that reads nothing, one that reads one line.
READERS = ("true", "head -c 1 >/dev/null")


def _pipeline(argv: list[str], reader: str, tmp_path) -> tuple[int, str]:
    """Run ``collapse ARGV | READER`` in bash; the exit code of collapse and its stderr."""
    command = " ".join([str(COLLAPSE), *argv]) + f" 2>{tmp_path}/err | {reader}; exit ${{PIPESTATUS[0]}}"
    run = subprocess.run(["bash", "-c", command], env=subprocess_env(COLLAPSE_COMPILE_NOTICE="0"), timeout=600)
    return run.returncode, (tmp_path / "err").read_text()


#: Every command with every format and reader under ``-m slow``; by default each command once (the mechanism lives
#: in one place, ``run_command``; each command's own stdout code path is still run once).
CASES = representatives([(c, f, r) for c, f in STDOUT_COMMANDS for r in READERS],
                        keep=[(c, f, r) for k, (c, f) in enumerate(STDOUT_COMMANDS) if f == "csv"
                              for r in [READERS[k // 2 % 2]]] + [("three-body", "json", "true")])


@pytest.mark.parametrize("command, fmt, reader", CASES)
def test_a_reader_that_leaves_early_loses_no_file(command, fmt, reader, tmp_path):
    out = tmp_path / "out"
    argv = [command, *COMMANDS[command]["cheap"], "--format", fmt]
    if COMMANDS[command]["out"]:
        argv += ["--out", str(out)]
    code, err = _pipeline(argv, reader, tmp_path)
    assert code == 0, (code, err)
    assert ERROR_PREFIX not in err and "Traceback" not in err and "Broken pipe" not in err, err
    if COMMANDS[command]["out"]:
        meta = json.loads((out / "metadata.json").read_text())
        assert meta["status"] not in ("interrupted", "failed"), meta["status"]
        assert meta["files"], meta
        assert all((out / name).is_file() for name in meta["files"])
        assert unlisted_files(out) == []


def test_the_whole_stdout_still_arrives_when_it_is_read(tmp_path):
    """The held-back stdout is written in full once the files are in place (the order changed, not the data)."""
    out = tmp_path / "out"
    argv = ["region", *COMMANDS["region"]["cheap"], "--format", "csv", "--out", str(out)]
    run = subprocess.run([str(COLLAPSE), *argv], capture_output=True, text=True, env=subprocess_env(), timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout == (out / "region.csv").read_text()
