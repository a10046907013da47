"""Every example in examples/ runs in smoke mode and leaves the files it promises, in formats that parse.

Each example is a POSIX shell script run as a subprocess with ``COLLAPSE_SMOKE=1`` and ``COLLAPSE`` set to this
environment's ``collapse`` entry point, writing into a temporary folder. The checks read the CSV/JSON/PNG files
back and test a few numbers that have a closed form (critical angle, nonrotating threshold, Fig. 2 ratios).
The examples run compiled kernels through the CLI, hence ``jit`` (far too slow with NUMBA_DISABLE_JIT=1).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from collapsecli.io import read_csv

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

#: Wall-time cap of one smoke example (seconds). Smoke runs take 2-10 s on a loaded 2-core machine; the cap only
#: turns a hang into a failure.
SMOKE_TIMEOUT_S = 240

#: region's default bisection tolerance in r (``--tol`` 1e-9): the threshold 9 - 4 sqrt(5) must be within it.
REGION_TOL = 1e-9

#: paper_numbers.sh scans theta in steps of 0.1 deg in smoke mode for the first collapsing theta at eta = 0.9999.
#: At finite 1 - eta the boundary sits below the eta -> 1 critical angle by O(1 - eta) (0.07 deg at 1 - eta = 1e-2,
#: so about 1e-3 deg at 1e-4); 0.01 deg bounds that shift. The grid point found lies within one step of the angle.
THETA_STEP_SMOKE = 0.1
ETA_SHIFT_DEG = 0.01

#: paper_numbers.sh scans r in steps of 1e-5 in smoke mode: the largest r with a real k+- is within one step below
#: 7 - 4 sqrt(3).
R_STEP_SMOKE = 1e-5

#: Fig. 2 ratios (paper_numbers.sh, mpmath to gaps of 1e-40): the theory is taken at the run's final angle
#: (84.94 deg; the angle drifts from the initial 84.8 deg). Evaluated at 84.8 deg instead, lambda would differ by
#: 4.4e-4 relative, and the next eigenvalue is 0.25 away, so 1e-5 tells the right eigenvalue at the right angle
#: from both mistakes; the fits agree to about 5e-7 (the transient off the mode in the fit window).
FIG2_RATIO_RTOL = 1e-5


def _collapse_command() -> str:
    candidate = Path(sys.executable).with_name("collapse")
    if candidate.exists():
        return str(candidate)
    found = shutil.which("collapse")
    if found is None:
        pytest.skip("no collapse entry point installed")
    return found


def _run(script: str, out: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)
    env.update({"COLLAPSE_SMOKE": "1", "COLLAPSE": _collapse_command(), "COLUMNS": "120"})
    for knob in ("TRIALS", "SEEDS", "MAX_CPP", "SEED", "WORKERS", "SERIES", "SIZE_SEEDS", "SMOOTH_R", "ROTATING_R",
                 "SIZE_R_SMOOTH", "SIZE_R_ROTATING", "SIZE_N"):  # the examples' own knobs: smoke sizes only
        env.pop(knob, None)
    proc = subprocess.run(["sh", str(EXAMPLES / script), str(out)], env=env, capture_output=True, text=True,
                          timeout=SMOKE_TIMEOUT_S)
    assert proc.returncode == 0, f"{script} failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    return proc


def _png(path: Path) -> None:
    assert path.is_file(), path
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path} is not a PNG"
    assert len(data) > 1000, f"{path} is suspiciously small"


def _csv(path: Path, *columns: str) -> dict:
    assert path.is_file(), path
    table = read_csv(path)
    for c in columns:
        assert c in table, f"{path} lacks column {c}"
    assert len(next(iter(table.values()))) > 0, f"{path} has no rows"
    return table


def _json(path: Path) -> dict:
    assert path.is_file(), path
    return json.loads(path.read_text())


def test_every_script_is_covered():
    """A new example must get a test here (and a line in run_all.sh)."""
    scripts = {p.name for p in EXAMPLES.glob("*.sh")}
    tested = {name for name in CHECKS} | {"run_all.sh"}
    assert scripts == tested
    run_all = (EXAMPLES / "run_all.sh").read_text()
    for name in CHECKS:
        assert name.removesuffix(".sh") in run_all, f"{name} is not in run_all.sh"


def check_fig2(out: Path, stdout: str):
    for folder in (out, out / "float64"):
        _png(folder / "fig2.png")
        _csv(folder / "sequence.csv", "i", "dt", "spectator_gap")
        assert _json(folder / "summary.json")["status"] == "collapsed"
        _json(folder / "metadata.json")
    ratios = _csv(out / "ratios.csv", "quantity", "measured", "theory")
    assert list(ratios["quantity"]) == ["|V^c|", "|u x n|", "t_i", "d_i"]
    assert "Fig. 2 ratios" in stdout


def check_region(folder: Path, inertia: float):
    _png(folder / "fig3_region.png")
    table = _csv(folder / "region.csv", "eta", "theta_deg", "interval", "r_lo", "r_hi", "hi_condition")
    meta = _json(folder / "metadata.json")
    assert meta["parameters"]["I"] == inertia
    assert np.any(table["interval"] >= 0), "no collapse anywhere on the grid"


def check_fig3(out: Path, stdout: str):
    check_region(out, 1.5)


def check_region_disk(out: Path, stdout: str):
    check_region(out / "I0.5", 0.5)
    check_region(out / "I1.5", 1.5)


def check_probability(out: Path, figure: str):
    _png(out / figure)
    table = _csv(out / "probability.csv", "r", "eta", "trials", "collapses", "p", "p_low", "p_high")
    assert np.all((table["p_low"] <= table["p"]) & (table["p"] <= table["p_high"]))
    _csv(out / "theta_hist.csv", "r", "eta", "theta_lo_deg", "theta_hi_deg", "collapses")
    assert _json(out / "metadata.json")["status"] == "completed"


def check_fig4(out: Path, stdout: str):
    check_probability(out, "fig4_probability.png")


def check_fig5(out: Path, stdout: str):
    check_probability(out, "fig5_theta.png")
    assert "most probable theta bin" in stdout


def check_fig6(out: Path, stdout: str):
    for run in ("rotating", "nonrotating"):
        _png(out / run / "fig6.png")
        _png(out / run / "cooling.png")
        _csv(out / run / "state.csv", "x", "y", "vx", "vy", "omega")
        _csv(out / run / "events.csv")
        summary = _json(out / run / "summary.json")
        assert summary["eta"] == (0.3 if run == "rotating" else 1.0)
        assert f"{run}: verdict=" in stdout
    assert _json(out / "rotating" / "summary.json")["r"] == 0.7
    assert _json(out / "nonrotating" / "summary.json")["r"] == 0.6


def check_critical_r(out: Path, stdout: str):
    # smoke: N = 64 rotating r = 0.5, 0.8 and nonrotating 0.5, 0.6; size N = 128 at 0.6, 0.7; 2 runs per point
    points = {"rotating": ("64", ("0.500", "0.800")), "nonrotating": ("64", ("0.500", "0.600")),
              "size": ("128", ("0.600", "0.700"))}
    for series, (n, r_values) in points.items():
        for r in r_values:
            folder = out / series / f"n{n}_r{r}"
            runs = _csv(folder / "ensemble_runs.csv", "r", "member", "verdict", "wall_time", "verify_wall_time")
            assert len(runs["r"]) == 2 and set(runs["verdict"]) <= {"verified collapse", "no collapse", "undecided"}
            _png(folder / "ensemble.png")
    table = _csv(out / "critical_r.csv", "series", "n", "r", "runs", "collapsed", "fraction", "ci95_low",
                 "ci95_high", "frozen", "undecided")
    assert len(table["r"]) == 6  # six points; the size series borrows none (its r are not the rotating smoke's)
    _png(out / "critical_r.png")
    assert (out / "times.txt").is_file()


def check_critical_r_3d(out: Path, stdout: str):
    # smoke: N = 64 smooth r = 0.3, 0.5 and rotating 0.3; size_smooth and size_rotating at N = 128, r = 0.3
    # (each borrows its base series' N = 64 point at 0.3); 2 runs per point
    points = {("smooth", "64"): ("0.300", "0.500"), ("rotating", "64"): ("0.300",),
              ("size_smooth", "128"): ("0.300",), ("size_rotating", "128"): ("0.300",)}
    for (series, n), r_values in points.items():
        for r in r_values:
            folder = out / series / f"n{n}_r{r}"
            runs = _csv(folder / "ensemble_runs.csv", "dim", "r", "member", "verdict", "wall_time",
                        "verify_wall_time")
            assert len(runs["r"]) == 2 and set(runs["verdict"]) <= {"verified collapse", "no collapse", "undecided"}
            assert set(runs["dim"]) == {3}
            _png(folder / "ensemble.png")
    table = _csv(out / "critical_r.csv", "series", "n", "r", "runs", "collapsed", "fraction", "ci95_low",
                 "ci95_high", "frozen", "undecided")
    assert len(table["r"]) == 7  # five points and the two borrowed N = 64 points of the size series
    _png(out / "critical_r.png")
    assert (out / "times.txt").is_file()


def check_numbers(out: Path, stdout: str):
    table = _csv(out / "numbers.csv", "quantity", "paper", "tool", "command")
    tool = dict(zip(table["quantity"], table["tool"]))

    def value(prefix: str) -> float:
        (key,) = [k for k in tool if k.startswith(prefix)]
        return float(tool[key])

    inertia = 1.5
    critical = math.degrees(math.acos((-3 * inertia + math.sqrt(9 * inertia**2 + 16)) / 2))
    assert value("critical angle (deg): closed form") == pytest.approx(critical, abs=1e-9)
    assert abs(value("critical angle (deg): first collapsing") - critical) <= THETA_STEP_SMOKE + ETA_SHIFT_DEG
    assert math.isnan(value("critical angle for a uniform disk"))
    assert value("nonrotating collapse threshold") == pytest.approx(9 - 4 * math.sqrt(5), abs=REGION_TOL)
    assert 0.0 <= (7 - 4 * math.sqrt(3)) - value("nonrotating: largest r with real") <= R_STEP_SMOKE
    ratios = _csv(out / "fig2" / "ratios.csv", "quantity", "measured", "theory")
    np.testing.assert_allclose(ratios["measured"], ratios["theory"], rtol=FIG2_RATIO_RTOL)


def check_past_collapse(out: Path, stdout: str):
    assert _json(out / "plain" / "summary.json")["eta"] == 0.3
    summary = _json(out / "tc" / "summary.json")
    assert summary["tc"] == 1e-4 and summary["status"] == "max_collisions" and summary["snapshots"] == 2
    _csv(out / "tc" / "energy.csv", "tc_elastic", "tc_share")
    rows = _csv(out / "tc" / "snapshots.csv", "collisions_per_particle", "ratio", "largest_cluster_share")
    assert list(rows["collisions_per_particle"]) == [5.0, 30.0]
    for name in ("clusters.csv", "structure_factor.csv", "vorticity.csv"):
        _csv(out / "tc" / name, "snapshot")
    for name in ("cooling_log.png", "ratio.png", "snapshots.png", "structure_factor.png"):
        _png(out / "tc" / name)
    assert "snapshot tau=30" in stdout


def check_three_d(out: Path, stdout: str):
    runs = {"3d_q0.4": "p3d", "2d_I1.5": "p2d", "2d_I0.5": "p2d_disk"}
    side = _csv(out / "spheres_vs_disks.csv", "r", "eta")
    # smoke: r = 0.02, 0.1 x eta = 0, 0.5; each column of the joined table is the value of its own run's row
    assert list(zip(side["r"], side["eta"])) == [(0.02, 0.0), (0.02, 0.5), (0.1, 0.0), (0.1, 0.5)]
    for tag, folder in runs.items():
        check_probability(out / folder, "fig4_probability_verified.png")
        own = read_csv(out / folder / "probability.csv")
        assert _json(out / folder / "metadata.json")["parameters"]["I"] == (0.4 if tag == "3d_q0.4" else
                                                                           float(tag.removeprefix("2d_I")))
        for column in ("trials", "p", "p_low", "p_high", "p_verified", "p_verified_low", "p_verified_high"):
            np.testing.assert_array_equal(side[f"{column}_{tag}"], own[column])
    for folder in ("theta3d", "theta2d"):
        check_probability(out / folder, "fig5_theta.png")
    ratios = _csv(out / "fig2" / "ratios.csv", "quantity", "measured", "theory")
    assert "|W_c|" in list(ratios["quantity"])
    _png(out / "fig2" / "fig2.png")
    _csv(out / "fig2" / "sequence.csv", "W_c", "V_c")
    _png(out / "region" / "fig3_region.png")
    _csv(out / "region" / "region.csv", "out_of_plane_dominant", "out_of_plane_abs")
    assert "p_verified (Wilson 95%): spheres q = 0.4 | disks I = 1.5 | disks I = 0.5" in stdout
    assert "theta3d r = 0.1: real theta" in stdout


def check_many_body_3d(out: Path, stdout: str):
    for run in ("elastic", "rough", "cooling", "collapse"):
        for name in ("fig6.png", "cooling.png"):
            _png(out / run / name)
        _csv(out / run / "state.csv", "x", "y", "z", "wx", "wy", "wz")
        _csv(out / run / "energy.csv", "t_tr", "t_rot", "ratio", "t_tr_homogeneous")
        summary = _json(out / run / "summary.json")
        assert summary["dim"] == 3 and summary["verified"] is (summary["verdict"] == "verified collapse")
        assert run == "collapse" or summary["verified"] is False
    elastic = _json(out / "elastic" / "summary.json")
    assert elastic["collisions"] == 2000 and elastic["t_tr"] == pytest.approx(1.0, rel=1e-12)  # energy conserved
    assert _json(out / "cooling" / "summary.json")["ratio_hcs_theory"] == pytest.approx(0.57379, abs=1e-5)
    assert "cooling: status=max_collisions" in stdout


CHECKS = {
    "fig2_three_body.sh": check_fig2,
    "fig3_region.sh": check_fig3,
    "region_uniform_disk.sh": check_region_disk,
    "fig4_probability.sh": check_fig4,
    "fig5_theta.sh": check_fig5,
    "fig6_many_body.sh": check_fig6,
    "critical_r_ensemble.sh": check_critical_r,
    "critical_r_3d.sh": check_critical_r_3d,
    "paper_numbers.sh": check_numbers,
    "past_collapse_tc.sh": check_past_collapse,
    "three_d_figures.sh": check_three_d,
    "many_body_3d.sh": check_many_body_3d,
}


@pytest.mark.jit
@pytest.mark.parametrize("script", sorted(CHECKS))
def test_example_smoke(script, tmp_path):
    out = tmp_path / "out"
    proc = _run(script, out)
    CHECKS[script](out, proc.stdout)


@pytest.mark.jit
def test_smoke_default_folder_is_separate(tmp_path):
    """Without an OUT argument a smoke run writes under out/smoke/, never into the full run's out/<name>."""
    env = dict(os.environ, COLLAPSE_SMOKE="1", COLLAPSE=_collapse_command())
    proc = subprocess.run(["sh", str(EXAMPLES / "fig3_region.sh")], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=SMOKE_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "out" / "smoke" / "fig3" / "region.csv").is_file()
    assert not (tmp_path / "out" / "fig3").exists()
