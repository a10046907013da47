"""docs/three_d.md shows what the tool prints: its console example is run and matched as the README's are
(tests/test_readme_examples.py: rich rows cell by cell, in order), and its table of dominated fractions is
re-measured (slow)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_readme_examples import MARKER as README_MARKER
from test_readme_examples import WIDTH, _match

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "three_d.md"
MARKER = README_MARKER.replace("tests/test_readme_examples.py", "tests/test_docs_three_d.py")


def examples():
    """(line number, command, [excerpt lines]) of the doc's checked console blocks."""
    lines = DOC.read_text().splitlines()
    found, inside = [], False
    for number, line in enumerate(lines, 1):
        if line.startswith("```"):
            inside = line.strip() == "```console"
            if inside:
                assert lines[number - 2].strip() == MARKER, f"three_d.md:{number}: console block without {MARKER}"
            continue
        if inside and line.startswith("$ "):
            found.append((number, line[2:].strip(), []))
        elif inside and line.strip() and line.strip() != "..." and found:
            found[-1][2].append(line)
    return found


def test_the_doc_has_its_example():
    commands = [cmd for _, cmd, shown in examples() if shown]
    assert any(cmd.startswith("collapse eigen --dim 3") for cmd in commands), commands


def _run(command: str, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": str(WIDTH), "COLLAPSE_COMPILE_NOTICE": "0",
           "PY": sys.executable}
    script = f'collapse() {{ "$PY" -m collapsecli "$@"; }}\nset -o pipefail\n{command}\n'
    return subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=900, cwd=cwd, env=env)


@pytest.mark.parametrize("number, command, shown", examples())
def test_doc_example_matches_the_tool(number, command, shown, tmp_path):
    run = _run(command, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    missing = _match(shown, {"stderr": run.stderr.splitlines(), "stdout": run.stdout.splitlines()})
    assert not missing, f"three_d.md:{number}: lines the tool no longer prints:\n" + "\n".join(missing)


@pytest.mark.slow
@pytest.mark.parametrize("inertia", ["0.4", "1.5"])
def test_the_dominated_fractions_of_the_doc(inertia, tmp_path):
    """The table's percentages (default grid, theta <= 120) are what `region --dim 3` measures, to the digits shown."""
    row = next(line for line in DOC.read_text().splitlines() if re.match(rf"\| {re.escape(inertia)} \(", line))
    shown = float(re.search(r"\| ([\d.]+)% \(", row).group(1))
    run = _run(f"collapse region --dim 3 --I {inertia} --theta 0:120:1 --out out -q", tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    fraction = json.loads((tmp_path / "out" / "metadata.json").read_text())["summary"]["out_of_plane_dominant_fraction"]
    digits = len(str(shown).split(".")[1])
    assert round(100 * fraction, digits) == shown
