"""The --dim 3 options of `collapse three-body` and `collapse probability` through the console script: files,
columns, scene files, refusals (one line, exit 2), and the Monte Carlo on 1 and 2 workers and resumed."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from collapsecli import io

COLLAPSE = Path(sys.executable).parent / "collapse"
TIMEOUT = 600
pytestmark = pytest.mark.jit  # subprocesses with compiled kernels


def _run(*args, cwd=None):
    env = dict(os.environ, COLLAPSE_COMPILE_NOTICE="0")
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.run([str(COLLAPSE), *args], capture_output=True, text=True, timeout=TIMEOUT, env=env, cwd=cwd)


def test_three_body_3d_writes_w_c_beside_v_c(tmp_path):
    run = _run("three-body", "--dim", "3", "--r", "0.1", "--eta", "0.3", "--theta", "39.5", "--out", str(tmp_path),
               "--quiet")
    assert run.returncode == 0, run.stderr
    header = (tmp_path / "sequence.csv").read_text().splitlines()[0].split(",")
    assert header.index("W_c") == header.index("u_t") + 1 == header.index("V_c") + 2
    ratios = io.read_csv(tmp_path / "ratios.csv")
    assert "|W_c|" in list(ratios["quantity"])
    meta = json.loads((tmp_path / "metadata.json").read_text())
    assert meta["parameters"]["dim"] == 3 and meta["parameters"]["I"] == 0.4
    assert (tmp_path / "fig2.png").stat().st_size > 0


def test_scene_file_in_3d(tmp_path):
    """A CSV scene with z components and spin vectors (two spheres approaching the third off the plane)."""
    scene = tmp_path / "scene.csv"
    scene.write_text("x,y,z,vx,vy,vz,wx,wy,wz\n0,0,0,0,0,0,0,0,0\n3,0.2,0.1,-1,0,0,0.1,0,0.3\n"
                     "-0.5,3,-0.2,0,-1,0.05,0,0.2,0\n")
    run = _run("three-body", "--dim", "3", "--scene", str(scene), "--r", "0.5", "--eta", "-0.2", "--format", "json",
               "--quiet")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["dim"] == 3 and summary["scene"]["kind"] == "file" and summary["collisions"] >= 1
    assert summary["centre_of_mass_drift"] < 1e-14


@pytest.mark.parametrize("args, option", [
    (("three-body", "--dim", "4"), "--dim"),
    (("three-body", "--dim", "2", "--out-of-plane", "0.2"), "--out-of-plane"),
    (("three-body", "--dim", "3", "--off-mode", "0.2"), "--off-mode"),
    (("three-body", "--dim", "3", "--theta", "39.5", "--out-of-plane", "-1"), "out_of_plane"),
    (("probability", "--dim", "1"), "--dim"),
])
def test_bad_3d_options_are_one_line_errors(args, option):
    run = _run(*args)
    assert run.returncode == 2
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("collapse: error:") and option.strip("-") in lines[0]


def _counts(out):
    table = io.read_csv(Path(out) / "probability.csv")
    return {c: table[c].tolist() for c in ("trials", "collapses", "flew_apart", "real", "false_alarms",
                                           "deep_transients", "undecided")}


def test_probability_3d_is_the_same_on_one_and_two_workers_and_resumed(tmp_path):
    args = ("probability", "--dim", "3", "--r", "0.1", "--eta", "0.05", "--trials", "3e5", "--chunk-size", "5e4",
            "--seed", "2", "--quiet")
    one, two = tmp_path / "one", tmp_path / "two"
    for out, workers in ((one, "1"), (two, "2")):
        run = _run(*args, "--workers", workers, "--out", str(out))
        assert run.returncode == 0, run.stderr
    assert _counts(one) == _counts(two)
    assert _counts(one)["collapses"][0] > 0
    again = _run(*args, "--workers", "2", "--out", str(two), "--resume")
    assert again.returncode == 0, again.stderr
    meta = json.loads((two / "metadata.json").read_text())
    assert meta["trials_resumed"] == 300000 and _counts(two) == _counts(one)
    assert meta["parameters"]["recipe_name"] == "three-spheres-cube" and "cube" in meta["parameters"]["recipe"]
    help_text = _run("probability", "--help").stdout
    assert "three-spheres-cube" in help_text


def test_verification_replay_line_reproduces_the_trigger(tmp_path):
    """verification.csv's replay line of a 3D candidate (`collapse three-body --dim 3 ... --seed S --trial N`) runs
    that trial again: it collapses after the trigger's number of collisions, at the trigger's angle."""
    run = _run("probability", "--dim", "3", "--r", "0.1", "--eta", "0.05", "--trials", "5e4", "--seed", "4",
               "--quiet", "--out", str(tmp_path))
    assert run.returncode == 0, run.stderr
    table = io.read_csv(tmp_path / "verification.csv")
    assert len(table["replay"]) > 0, "no candidate in 50,000 trials at p ~ 6e-4"
    words = str(table["replay"][0]).split()
    assert words[:4] == ["collapse", "three-body", "--dim", "3"]
    again = _run(*words[1:], "--format", "json", "--quiet")
    assert again.returncode == 0, again.stderr
    summary = json.loads(again.stdout)
    assert summary["status"] == "collapsed" and summary["collisions"] == int(table["trigger_collisions"][0])
    assert abs(summary["final_theta_deg"] - float(table["trigger_theta_deg"][0])) < 1e-9
