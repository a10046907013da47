"""``collapse many-body --dim 3``: outputs, --state out and in, --resume bit for bit, TC, snapshots, refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from collapsecli import io
from collapsecli.cli.app import main

pytestmark = pytest.mark.jit  # runs the compiled 3D engine in the test process


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


BASE = ["many-body", "--dim", "3", "--n", "200", "--r", "0.8", "--eta", "0.2", "--seed", "5"]


def test_single_run_writes_everything_and_restarts_from_its_state(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = _run(BASE + ["--max-cpp", "10", "--out", str(out), "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["dim"] == 3 and summary["n"] == 200 and summary["I"] == 0.4 and summary["verified"] is False
    assert summary["nu"] == pytest.approx(0.2) and summary["status"] == "max_collisions"
    for name in ("fig6.png", "cooling.png", "state.csv", "events.csv", "energy.csv", "summary.json",
                 "checkpoint.npz", "metadata.json"):
        assert (out / name).is_file(), name
    state = io.read_csv(out / "state.csv")
    assert list(state) == ["x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz", "box"]
    energy = io.read_csv(out / "energy.csv")
    assert {"t_tr", "t_rot", "ratio", "t_tr_homogeneous", "t_rot_homogeneous"} <= set(energy)
    assert energy["t_tr"][-1] == pytest.approx(summary["t_tr"])
    # a new run from the saved state: its box side is read from the file, its temperatures are the saved ones
    code, stdout, err = _run(["many-body", "--dim", "3", "--state", str(out / "state.csv"), "--r", "0.8", "--eta",
                              "0.2", "--max-cpp", "1", "--format", "json"], capsys)
    assert code == 0, err
    again = json.loads(stdout)
    assert again["box_side"] == pytest.approx(summary["box_side"], rel=1e-15)


def test_resume_continues_bit_for_bit(tmp_path, capsys):
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert _run(BASE + ["--max-collisions", "4000", "--max-cpp", "0", "--out", str(whole)], capsys)[0] == 0
    assert _run(BASE + ["--max-collisions", "1500", "--max-cpp", "0", "--out", str(part)], capsys)[0] == 0
    code, _, err = _run(["many-body", "--dim", "3", "--resume", "--max-collisions", "4000", "--max-cpp", "0",
                         "--out", str(part)], capsys)
    assert code == 0, err
    for name in ("state.csv", "events.csv"):
        a, b = io.read_csv(whole / name), io.read_csv(part / name)
        for col in a:
            assert np.array_equal(a[col], b[col]), (name, col)
    ea, eb = io.read_csv(whole / "energy.csv"), io.read_csv(part / "energy.csv")
    assert np.array_equal(ea["collisions"], eb["collisions"]) and np.array_equal(ea["t_tr"], eb["t_tr"])


TC = ["many-body", "--dim", "3", "--n", "300", "--r", "0.3", "--eta", "1", "--tc", "1e-3"]


def test_tc_snapshots_and_a_resumed_tc_run(tmp_path, capsys):
    out, part = tmp_path / "tc", tmp_path / "part"
    code, stdout, err = _run(TC + ["--max-cpp", "100", "--snapshots", "10,50", "--out", str(out), "--format",
                                   "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["status"] == "max_collisions" and summary["count_tc_elastic"] > 0
    snaps = io.read_csv(out / "snapshot_states.csv")
    assert sorted(set(snaps["cpp"].tolist())) == [10.0, 50.0] and snaps["x"].size == 600
    # the TC model comes back with the checkpoint: the resumed run is the same run
    assert _run(TC + ["--max-cpp", "40", "--out", str(part)], capsys)[0] == 0
    code, stdout, err = _run(["many-body", "--dim", "3", "--resume", "--max-cpp", "100", "--out", str(part),
                              "--format", "json"], capsys)
    assert code == 0, err
    resumed = json.loads(stdout)
    assert resumed["count_tc_elastic"] == summary["count_tc_elastic"] and resumed["tc"] == 1e-3
    assert np.array_equal(io.read_csv(out / "state.csv")["x"], io.read_csv(part / "state.csv")["x"])


@pytest.mark.parametrize("extra, needle", [
    (["--r", "0.5,1.5"], "--r"), (["--seeds", "0"], "--seeds"), (["--verify-gap", "1e-30"], "--verify-gap"),
    (["--no-verify", "--verify-gap", "1e-20"], "--verify"), (["--nu", "0.35"], "--nu"),
    (["--placement", "lattice", "--nu", "0.6"], "--nu"), (["--dim", "4"], "--dim"),
])
def test_unsupported_or_bad_options_are_one_line_errors(tmp_path, capsys, extra, needle):
    out = tmp_path / "bad"
    code, _, err = _run(["many-body", "--dim", "3", "--n", "100"] + extra + ["--out", str(out)], capsys)
    assert code == 2
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("collapse: error:") and needle in lines[0], err
    assert not out.exists()  # a refused command changes nothing in --out


def test_resume_refuses_a_2d_checkpoint_and_leaves_the_folder(tmp_path, capsys):
    out = tmp_path / "two_d"
    assert _run(["many-body", "--n", "64", "--max-collisions", "100", "--out", str(out)], capsys)[0] == 0
    before = sorted(p.name for p in out.iterdir())
    code, _, err = _run(["many-body", "--dim", "3", "--resume", "--out", str(out)], capsys)
    assert code == 2 and "not a 3D checkpoint" in err
    assert sorted(p.name for p in out.iterdir()) == before


def test_a_criterion_collapse_is_reported_unverified(tmp_path, capsys):
    code, stdout, err = _run(["many-body", "--dim", "3", "--n", "1000", "--r", "0.3", "--eta", "1", "--max-cpp",
                              "2000", "--no-verify", "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["status"] == "collapsed" and "unverified" in summary["verdict"]
    assert "confirmed" not in summary["verdict"] and summary["verified"] is False
    assert summary["trigger_gap"] < 1e-12 and summary["line_spheres"] >= 3
