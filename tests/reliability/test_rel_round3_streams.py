"""Round three, class 10 (issue 26): every file option works on a pipe (``/dev/stdin``, ``<(...)``) and on ``-``.

A file is read once into memory and its format told from those bytes: sniffing that opens the file a second time
consumes a stream, and a valid file then reads as invalid. The options are found from the commands themselves
(every option of type path but ``--out``), so a new file option without a case here fails the first test.
"""

from __future__ import annotations

import json
import shlex
import subprocess

import pytest
import typer

from collapsecli.cli import app as cli_app
from conftest import COLLAPSE, COMMANDS, subprocess_env
from round2_helpers import reference_run

#: A three-body scene (the README's format), as CSV and as JSON.
SCENE_CSV = "x,y,vx,vy,omega\n0,0,0,0,0.1\n3,0,-1,0,0\n-3,0,1,0,-0.2\n"
SCENE_JSON = json.dumps({"x": [[0, 0], [3, 0], [-3, 0]], "v": [[0, 0], [-1, 0], [1, 0]], "omega": [0.1, 0, -0.2]})


def _file_options() -> list[tuple[str, str]]:
    """(command, option) for every option that names an input file."""
    from pathlib import Path

    found = []
    for name in COMMANDS:
        command = typer.main.get_command(cli_app.app).commands[name]
        for param in command.params:
            long = [o for o in param.opts if o.startswith("--")]
            annotation = getattr(getattr(param, "type_descriptor", None), "annotation", None)
            if annotation is Path and long and long[0] != "--out":
                found.append((name, long[0]))
    return found


def _state_csv(tmp_path_factory) -> bytes:
    code, folder = reference_run(tmp_path_factory, ["many-body", "--n", "16", "--max-collisions", "50", "--no-verify"])
    assert code == 0
    return (folder / "state.csv").read_bytes()


def _cases(tmp_path_factory) -> dict:
    """(command, option) -> list of (label, file content, the rest of the command line)."""
    return {
        ("three-body", "--scene"): [("csv", SCENE_CSV.encode(), ["--max-collisions", "20"]),
                                    ("json", SCENE_JSON.encode(), ["--max-collisions", "20"])],
        ("many-body", "--state"): [("csv", _state_csv(tmp_path_factory), ["--max-collisions", "20", "--no-verify"])],
    }


def test_every_file_option_has_a_case(tmp_path_factory):
    assert set(_file_options()) == set(_cases(tmp_path_factory)), _file_options()


def _run(shell_command: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", shell_command], input=stdin, capture_output=True,
                          env=subprocess_env(COLLAPSE_COMPILE_NOTICE="0"), timeout=300)


#: Each source for each option; the many-body ones (a kernel load each, seconds) beyond '-' under ``-m slow``.
SOURCES = [pytest.param(command, option, how, marks=[pytest.mark.slow] if command == "many-body" and how not in
                        ("-", "process substitution") else [])
           for command, option in (("three-body", "--scene"), ("many-body", "--state"))
           for how in ("file", "-", "/dev/stdin", "process substitution")]


@pytest.mark.parametrize("command, option, how", SOURCES)
def test_a_file_option_reads_pipes_like_files(command, option, how, tmp_path, tmp_path_factory):
    for label, content, rest in _cases(tmp_path_factory)[(command, option)]:
        source = tmp_path / f"input.{label}"
        source.write_bytes(content)
        base = [str(COLLAPSE), command, *rest, "--format", "json", option]
        if how == "file":
            run = _run(shlex.join([*base, str(source)]))
        elif how == "process substitution":
            run = _run(shlex.join(base) + f" <(cat {shlex.quote(str(source))})")
        else:
            run = _run(shlex.join([*base, how]), stdin=content)
        assert run.returncode == 0, (label, how, run.stderr.decode())
        record = json.loads(run.stdout)
        if how == "file":
            reference = record
        else:  # the same run as from the file, whatever the source
            reference = json.loads(_run(shlex.join([*base, str(source)])).stdout)
        assert _physics(record) == _physics(reference), (label, how)


#: Keys that differ between two identical runs from different sources: wall-clock figures and the file's name.
VARYING = ("elapsed_s", "time_s", "collisions_per_second", "wall_time", "path")


def _physics(record):
    """A run's JSON record without its wall-clock figures and its source's name, at any depth."""
    if isinstance(record, dict):
        return {k: _physics(v) for k, v in record.items() if k not in VARYING}
    if isinstance(record, list):
        return [_physics(v) for v in record]
    return record
