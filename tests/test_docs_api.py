"""The Python snippets of docs/api.md run as written, in order, in one namespace (so the docs cannot rot).

Each fenced ```python block is compiled with its line number in docs/api.md, so a failure points at the snippet.
The snippets call compiled kernels and run small simulations: ``jit`` (too slow with NUMBA_DISABLE_JIT=1).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parent.parent / "docs" / "api.md"
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """``(first line number, code)`` of every fenced python block in ``text``."""
    return [(text.count("\n", 0, m.start(1)) + 1, m.group(1)) for m in FENCE.finditer(text)]


def test_blocks_are_found():
    blocks = python_blocks(DOC.read_text())
    assert len(blocks) >= 8
    covered = "\n".join(code for _, code in blocks)
    for name in ("CollisionParams", "collide(", "collision_time(", "lr.analyse(", "collapse_region(",
                 "run_three_body(", "eigenmode_scene(", "estimate_probabilities(", "mb.simulate(", "mb.ensemble("):
        assert name in covered, f"docs/api.md has no snippet using {name}"


@pytest.mark.jit
def test_snippets_run(capsys):
    namespace: dict = {"__name__": "docs_api"}
    for line, code in python_blocks(DOC.read_text()):
        # pad with blank lines so tracebacks report the line in docs/api.md
        exec(compile("\n" * (line - 1) + code, str(DOC), "exec"), namespace)
    capsys.readouterr()
