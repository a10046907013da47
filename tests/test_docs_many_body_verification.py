"""The console example of docs/many_body_verification.md shows what the tool prints (the README checker's rules:
each excerpt line must appear in the command's output, in order; rich rows compared cell by cell)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import test_readme_examples as readme

DOC = Path(__file__).resolve().parents[1] / "docs" / "many_body_verification.md"


def _examples():
    lines = DOC.read_text().splitlines()
    found, inside = [], False
    for number, line in enumerate(lines, 1):
        if line.startswith("```"):
            inside = line.strip() == "```console"
            continue
        if inside and line.startswith("$ "):
            found.append((number, line[2:].strip(), []))
        elif inside and line.strip() and found:
            found[-1][2].append(line)
    return found


def test_the_doc_has_an_example():
    assert any(cmd.startswith("collapse many-body ") for _, cmd, _ in _examples())


@pytest.mark.jit
@pytest.mark.parametrize("command, shown", [pytest.param(c, s, id=f"line {n}") for n, c, s in _examples()])
def test_doc_example_matches_the_tool(command, shown, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(readme.ROOT), "COLUMNS": str(readme.WIDTH),
           "COLLAPSE_COMPILE_NOTICE": "0", "PY": sys.executable}
    script = f'collapse() {{ "$PY" -m collapsecli "$@"; }}\nset -o pipefail\n{command}\n'
    run = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=900, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    missing = readme._match(shown, {"stderr": run.stderr.splitlines(), "stdout": run.stdout.splitlines()})
    assert not missing, "doc lines the tool no longer prints:\n" + "\n".join(missing) + "\n" + run.stderr
