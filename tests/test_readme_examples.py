"""The console examples of README.md and docs/*.md show what the tool prints: each command is run and the lines
shown below it must appear in its output, in order.

A console block (```console) in README.md or a page of docs/ holds ``$ collapse ...`` lines, each followed by an excerpt of what
that command prints (``...`` marks left-out lines). Each command with an excerpt is run here at the width the
examples are shown at (``COLUMNS`` = :data:`WIDTH`) and every excerpt line must match a line of its stderr or
its stdout, in order within each stream. Rich table rows are compared cell by cell (column padding follows the
widest cell and may change); only the parts that legitimately vary between runs are masked: wall-clock
durations and rates, and the number of local workers (the machine's cores). Every simulated number (counts,
gaps, eigenvalues, collision numbers) must match: the runs are seeded. Numbers the tool rounds for people (table
cells, ``4.95e-13``) are compared as printed: the tool prints only digits its method resolves. Numbers written in
full (17 significant digits in CSV/JSON, for machines) are compared to :data:`FULL_PRECISION_RTOL`: their last
ulps come from the CPU's and the BLAS build's rounding (DESIGN.md section 6), not from the physics.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: Every page whose console blocks are checked: the front page and the documentation.
PAGES = (README, *sorted((ROOT / "docs").glob("*.md")))
#: Terminal width the README examples are shown at (rich wraps table cells and titles to it).
WIDTH = 120
#: The comment that precedes each checked console block.
MARKER = "<!-- console output checked by tests/test_readme_examples.py -->"

#: What varies between two runs of the same command, and how it is masked (applied to both sides).
VARYING = (
    (re.compile(r"\b\d[\d,]*(?:\.\d+)? s\b"), "<seconds> s"),          # wall-clock durations: "in 3.79 s"
    (re.compile(r"\b\d[\d,]*(?:\.\d+)? (trials|collisions)/s\b"), r"<rate> \1/s"),
    (re.compile(r"\b\d+ worker\(s\)"), "<n> worker(s)"),               # local workers: one per core
)
#: A number shown with at least this many significant digits is a full-precision float64 (CSV/JSON writes 17).
FULL_PRECISION_DIGITS = 15
#: Relative tolerance of such numbers: a LAPACK eigenvalue of the 4x4 map (backward stable: error ~ n eps ||M||
#: times the eigenvalue's condition number, which stays below ~10 on the README's points) and the libm angles it
#: is built from agree between CPUs to a few ulps (0.662919590357497 vs 0.6629195903574963: 5 ulps); 2^-52 x 256
#: = 5.7e-14 bounds n eps ||M|| cond with n = 4, ||M|| <= 4, cond <= 16.
FULL_PRECISION_RTOL = 256 * 2.0 ** -52
_NUMBER = re.compile(r"^[+-]?(\d+\.\d*|\.\d+)([eE][+-]?\d+)?$")
#: Summary-table rows whose value is a wall-clock figure.
VARYING_ROWS = {"time (s)", "collisions / s"}
#: Commands whose kernels make them slow without numba's JIT (deselected in the NUMBA_DISABLE_JIT=1 pass).
NEEDS_JIT = ("collapse region", "collapse three-body", "collapse probability", "collapse many-body")
#: Examples at the paper's scale (1e7 Monte Carlo trials, ~50 s on 2 cores) are long validation runs: `-m slow`.
#: A small probability example (1e5 trials) keeps the command's console output in the default suite.
PAPER_SCALE = re.compile(r"--trials 1e[7-9]\b")


def _significant_digits(token: str) -> int:
    mantissa = re.split(r"[eE]", token.lstrip("+-"))[0].replace(".", "").lstrip("0")
    return len(mantissa)


def _token(token: str):
    """A word as compared: a full-precision float as a :class:`FullFloat`, anything else as its text."""
    bare = token.strip(",;()")
    if _NUMBER.match(bare) and _significant_digits(bare) >= FULL_PRECISION_DIGITS:
        return FullFloat(float(bare))
    return token


class FullFloat(float):
    """A full-precision float64 that equals another within :data:`FULL_PRECISION_RTOL`."""

    def __eq__(self, other):
        return isinstance(other, FullFloat) and abs(self - other) <= FULL_PRECISION_RTOL * max(abs(self), abs(other))

    __hash__ = float.__hash__


def _words(text: str) -> tuple:
    """The words of a line or cell; CSV fields count as words."""
    return tuple(_token(w) for w in re.split(r"[\s,]+", text.strip()) if w)


def _normal(line: str):
    """A line as compared: ('row', cells) for a rich table row, ('text', words) otherwise; masked."""
    line = line.rstrip()
    for pattern, mask in VARYING:
        line = pattern.sub(mask, line)
    if "│" in line or "┃" in line:
        cells = tuple(" ".join(c.split()) for c in re.split(r"[│┃]", line)[1:-1])
        if cells and cells[0] in VARYING_ROWS:
            cells = (cells[0], *("<varies>" for _ in cells[1:]))
        return "row", tuple(_words(c) for c in cells)
    return "text", _words(line)


#: The marker of a console block that another test file checks (e.g. docs/three_d.md's, with its own prose tests).
OTHER_CHECKER = re.compile(r"<!-- console output checked by (tests/test_[a-z0-9_]+\.py) -->")


def examples():
    """(page:line, command, [excerpt lines]) for every console command with an excerpt in :data:`PAGES`."""
    found = []
    for page in PAGES:
        lines = page.read_text().splitlines()
        name = str(page.relative_to(ROOT))
        inside = False
        for number, line in enumerate(lines, 1):
            if line.startswith("```"):
                inside = line.strip() == "```console"
                if inside:
                    marker = lines[number - 2].strip()
                    checker = OTHER_CHECKER.fullmatch(marker)
                    assert marker == MARKER or (checker and (ROOT / checker.group(1)).is_file()), \
                        f"{name}:{number}: console block without {MARKER} (or the marker of a test file that exists)"
                    inside = marker == MARKER  # a block another test file checks is left to it
                continue
            if not inside:
                continue
            if line.startswith("$ "):
                found.append((f"{name}:{number}", line[2:].strip(), []))
            elif line.strip() and line.strip() != "..." and found:
                found[-1][2].append(line)
    return [(where, cmd, shown) for where, cmd, shown in found if shown]


EXAMPLES = examples()


def test_the_readme_has_examples_to_check():
    commands = [cmd for _, cmd, _ in EXAMPLES]
    assert len(commands) >= 8, commands
    front = [cmd for where, cmd, _ in EXAMPLES if where.startswith("README.md:")]
    for name in ("eigen", "region", "three-body", "probability", "many-body"):
        assert any(cmd.startswith(f"collapse {name} ") for cmd in front), name  # one per command on the front page


def test_the_front_page_stays_short():
    """The README is a front page a newcomer reads in five minutes (issue 26): at most ~150 lines."""
    assert len(README.read_text().splitlines()) <= 150


def _params():
    for where, cmd, shown in EXAMPLES:
        marks = [pytest.mark.jit] if cmd.startswith(NEEDS_JIT) else []
        if PAPER_SCALE.search(cmd):
            marks.append(pytest.mark.slow)
        yield pytest.param(cmd, shown, id=where, marks=marks)


def _match(shown: list[str], streams: dict[str, list[str]]) -> list[str]:
    """The excerpt lines not found, in order, in the streams (each line in one stream, after the previous
    match in that stream)."""
    cursor = {name: 0 for name in streams}
    normal = {name: [_normal(x) for x in text] for name, text in streams.items()}
    missing = []
    for line in shown:
        want = _normal(line)
        for name, have in normal.items():
            if want in have[cursor[name]:]:
                cursor[name] = have.index(want, cursor[name]) + 1
                break
        else:
            missing.append(line)
    return missing


@pytest.mark.parametrize("command, shown", list(_params()))
def test_readme_example_matches_the_tool(command, shown, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": str(WIDTH), "COLLAPSE_COMPILE_NOTICE": "0",
           "PY": sys.executable}
    script = f'collapse() {{ "$PY" -m collapsecli "$@"; }}\nset -o pipefail\n{command}\n'
    run = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=900, cwd=tmp_path,
                         env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    missing = _match(shown, {"stderr": run.stderr.splitlines(), "stdout": run.stdout.splitlines()})
    assert not missing, ("example lines the tool no longer prints:\n" + "\n".join(missing)
                         + "\n--- the tool printed (stderr):\n" + run.stderr + "\n--- (stdout):\n" + run.stdout[:3000])


def test_masks_only_what_varies():
    """The matcher is strict where it must be: a changed count or gap fails, a changed duration does not."""
    printed = ["│ raw trigger │ collision 31,824, disks 185 and 531, gap 4.95e-13 │",
               "10,000,000 trials in 3.79 s (2,640,045 trials/s, 2 worker(s), local)",
               "│ collisions / s │ 149,453 │"]
    same = ["│ raw trigger   │ collision 31,824, disks 185 and 531, gap 4.95e-13      │",
            "10,000,000 trials in 27.24 s (367,173 trials/s, 4 worker(s), local)",
            "│ collisions / s      │ 900,000 │"]
    assert _match(same, {"stderr": printed}) == []
    for drifted in ("│ raw trigger │ collision 38,678, disks 185 and 531, gap 4.95e-13 │",
                    "│ raw trigger │ collision 31,824, disks 185 and 531, gap 4.96e-13 │",
                    "9,000,000 trials in 3.79 s (2,640,045 trials/s, 2 worker(s), local)"):
        assert _match([drifted], {"stderr": printed}) == [drifted]
    assert _match(list(reversed(same[:2])), {"stderr": printed}) != []  # order counts


def test_full_precision_floats_compare_to_a_tolerance():
    """A CSV float differing in its last ulps matches (another CPU); one differing beyond the tolerance, or a
    rounded number differing in its last digit, does not."""
    printed = ["120.0,cube_condition,0.662919590357497", "│ d_i │ 0.1990 │ 0.1990 │"]
    assert _match(["120.0,cube_condition,0.6629195903574963"], {"stdout": printed}) == []
    for drifted in ("120.0,cube_condition,0.6629195903584963", "120.0,cube_condition,0.6629195903574963,x",
                    "│ d_i │ 0.1991 │ 0.1990 │"):
        assert _match([drifted], {"stdout": printed}) == [drifted]
