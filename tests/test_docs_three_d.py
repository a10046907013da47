"""docs/three_d.md shows what the tool prints: each console example (linear theory, three spheres, probability in
3D) is run and matched as the README's are (tests/test_readme_examples.py: rich rows cell by cell, in order); the
numbers quoted in the prose are recomputed, and its table of dominated fractions is re-measured (slow)."""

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

from collapsecli.core import three_body3d as t3
from collapsecli.core.params import CollisionParams
from collapsecli.core.three_body import RunSettings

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


def test_the_doc_has_its_examples():
    commands = [cmd for _, cmd, shown in examples() if shown]
    for command in ("collapse eigen --dim 3", "collapse three-body --dim 3", "collapse probability --dim 3"):
        assert any(cmd.startswith(command) for cmd in commands), (command, commands)


def _run(command: str, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": str(WIDTH), "COLLAPSE_COMPILE_NOTICE": "0",
           "PY": sys.executable}
    script = f'collapse() {{ "$PY" -m collapsecli "$@"; }}\nset -o pipefail\n{command}\n'
    return subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=900, cwd=cwd, env=env)


@pytest.mark.jit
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


def _section(title: str) -> str:
    text = DOC.read_text()
    return text[text.index(f"## {title}"):]


def _probability_row(folder) -> dict:
    from collapsecli.io import read_csv
    table = read_csv(folder / "probability.csv")
    return {k: v[0] for k, v in table.items()}


@pytest.mark.jit
def test_spheres_against_disks_grid_point(tmp_path):
    """One row of the section's table, (r, eta) = (0.1, 0.5): spheres and I = 1.5 disks re-run with the quoted
    recipe (1e6 trials, seed 0, chunks of 1e5) give the p, p_verified and Wilson bounds shown, to the 3 digits
    shown (counts are exact for a given seed and chunk size)."""
    row = next(line for line in _section("Spheres against disks").splitlines() if line.startswith("| 0.1 | 0.5 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # the disks' columns were drawn on collapse 0.2.0's stream (the section says so)
    for dim_args, p_cell, verified_cell in (("--dim 3", cells[2], cells[3]),
                                            ("--I 1.5 --stream disks2d/1", cells[4], cells[5])):
        run = _run(f"collapse probability {dim_args} --r 0.1 --eta 0.5 --trials 1e6 --chunk-size 1e5 --seed 0 "
                   "--out out -q", tmp_path)
        assert run.returncode == 0, run.stderr[-2000:]
        got = _probability_row(tmp_path / "out")
        shown = f"{got['p_verified']:.3g} ({got['p_verified_low']:.3g}..{got['p_verified_high']:.3g})"
        assert (f"{got['p']:.3g}", shown) == (p_cell, verified_cell), dim_args
        (tmp_path / "out" / "checkpoint.jsonl").unlink()


@pytest.mark.jit
def test_spheres_in_the_dominated_strip(tmp_path):
    """The section's Monte Carlo point inside the strip where the out-of-plane pair dominates |u|: counts of the
    quoted command, and how many real collapses end where |lambda_out| (closed form at the final angle) exceeds
    the in-plane lambda of verification.csv. The closest of the 1536 real ones is 7e-5 from a tie, far above the
    round-off of lambda and of the final angle, so the count does not depend on the CPU."""
    import math

    from collapsecli.core.linear_recursion_3d import out_of_plane_eigenvalues
    from collapsecli.io import read_csv

    prose = " ".join(_section("Spheres against disks").split())
    quoted = re.search(r"gives (\d+) criterion collapses, (\d+) real \(p_verified [^)]*\), (\d+) deep transients "
                       r"and (\d+) false alarms; of the \d+ real ones, (\d+) end", prose)
    criterion, real, deep, false, dominated = map(int, quoted.groups())
    run = _run("collapse probability --dim 3 --r 0.02 --eta -0.15 --trials 1e6 --chunk-size 1e5 --seed 0 "
               "--out out -q", tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    got = _probability_row(tmp_path / "out")
    assert (got["collapses"], got["real"], got["deep_transients"], got["false_alarms"]) == (criterion, real, deep,
                                                                                           false)
    rows = read_csv(tmp_path / "out" / "verification.csv")
    count = 0
    for verdict, theta, lam in zip(rows["verdict"], rows["theta_deg"], rows["lam"]):
        if verdict == "real":
            out_of_plane = max(abs(e) for e in out_of_plane_eigenvalues(-0.15, 0.4, math.cos(math.radians(theta))))
            count += out_of_plane > lam
    assert count == dominated
