"""docs/three_d.md, sections "Three spheres" and "Probability in 3D": each console example is run and the lines
shown must appear in its output, as the README's are checked (tests/test_readme_examples.py: same matcher, same
masks of what varies between runs); and the numbers quoted in the prose are recomputed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from test_readme_examples import MARKER, WIDTH, _match  # noqa: E402 - the README checker's matcher

from collapsecli.core import three_body3d as t3
from collapsecli.core.params import CollisionParams
from collapsecli.core.three_body import RunSettings

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "three_d.md"
#: This engineer's sections of the shared document (the linear theory's section has its own checks).
SECTIONS = ("## Three spheres", "## Probability in 3D")
MARKER_HERE = MARKER.replace("test_readme_examples", "test_docs_three_d")


def examples():
    """(line, command, excerpt) of every console block in SECTIONS."""
    lines = DOC.read_text().splitlines()
    found, inside, section = [], False, None
    for number, line in enumerate(lines, 1):
        if line.startswith("## "):
            section = line.strip()
        if line.startswith("```"):
            inside = line.strip() == "```console" and section in SECTIONS
            if inside:
                assert lines[number - 2].strip() == MARKER_HERE, f"three_d.md:{number}: block without its marker"
            continue
        if inside and line.startswith("$ "):
            found.append((number, line[2:].strip(), []))
        elif inside and line.strip() and line.strip() != "..." and found:
            found[-1][2].append(line)
    return found


EXAMPLES = examples()


def test_the_sections_have_examples():
    commands = [cmd for _, cmd, _ in EXAMPLES]
    assert any(c.startswith("collapse three-body --dim 3") for c in commands)
    assert any(c.startswith("collapse probability --dim 3") for c in commands)


@pytest.mark.jit
@pytest.mark.parametrize("command, shown", [pytest.param(c, s, id=f"three_d.md:{n}") for n, c, s in EXAMPLES])
def test_doc_example_matches_the_tool(command, shown, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": str(WIDTH), "COLLAPSE_COMPILE_NOTICE": "0",
           "PY": sys.executable}
    script = f'collapse() {{ "$PY" -m collapsecli "$@"; }}\nset -o pipefail\n{command}\n'
    run = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=900, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    missing = _match(shown, {"stderr": run.stderr.splitlines(), "stdout": run.stdout.splitlines()})
    assert not missing, "lines the tool no longer prints:\n" + "\n".join(missing) + "\n" + run.stderr


def test_prose_numbers_of_the_dominating_out_of_plane_example():
    """(0.02, -0.15, 50.39 deg), q = 0.4, 50 digits: in-plane 0.37836, out-of-plane a complex pair of modulus
    0.38730; collapse after 35 collisions, |V_c| at lambda to 1e-6; |W_c|'s straight-line fit within 1e-2 of the
    modulus (a beating pair: the fit depends on the beat's phase over the window; the document quotes the value);
    W/V 0.40 at collision 1 and 0.88 at collision 34 (to the 2 digits quoted)."""
    params = CollisionParams(0.02, -0.15, 0.4)
    assert abs(t3.analyse(params, 50.39).lam - 0.37836) < 5e-6
    big, _ = t3.out_of_plane_eigenvalues(params, 50.39)
    assert big.imag != 0 and abs(abs(big) - 0.38730) < 5e-6
    result = t3.run_three_body3d(params, t3.eigenmode_scene3d(params, 50.39), RunSettings(digits=50))
    assert result.status == "collapsed" and result.n_collisions == 35
    assert abs(result.fit.V_ratio - result.fit.theory.lam) < 1e-6
    assert abs(result.fit.W_ratio - abs(result.fit.out_of_plane)) < 1e-2
    assert round(result.fit.W_ratio, 4) == 0.3946
    ratio = abs(result.column("W_c") / result.column("V_c"))
    assert round(ratio[1], 2) == 0.40 and round(ratio[34], 2) == 0.88

def test_prose_numbers_of_the_fig2_example():
    """(0.1, 0.3, 39.5 deg): both blocks at 39.5 and at the final angle 39.918178 deg, and "W/V falls by 0.883
    per collision" (their ratio at the final angle), to the digits quoted."""
    params = CollisionParams(0.1, 0.3, 0.4)
    inside, outside = t3.analyse(params, 39.5).lam, t3.out_of_plane_eigenvalues(params, 39.5)
    assert (round(inside, 5), round(abs(outside[0]), 5), round(abs(outside[1]), 5)) == (0.67392, 0.59614, 0.50324)
    final_in, final_out = t3.analyse(params, 39.918178).lam, abs(t3.out_of_plane_eigenvalues(params, 39.918178)[0])
    assert (round(final_in, 5), round(final_out, 5)) == (0.67454, 0.59551)
    assert round(final_out / final_in, 3) == 0.883
