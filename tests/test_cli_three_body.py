"""``collapse three-body``: files, stdout formats, scenes and one-line errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from collapsecli import io
from collapsecli.cli.app import main


def run(capsys, *args):
    with pytest.raises(SystemExit) as exc:
        main(list(args))
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_fig2_command_writes_sequence_summary_figure(tmp_path):
    """The issue's 'done when' command, as a user runs it (fresh process)."""
    out_dir = tmp_path / "fig2"
    proc = subprocess.run([sys.executable, "-m", "collapsecli", "three-body", "--r", "0.1", "--eta", "0.05",
                           "--theta", "84.8", "--I", "1.5", "--out", str(out_dir)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "collapsed" in proc.stderr and "tail ratios" in proc.stderr
    assert {p.name for p in out_dir.iterdir()} >= {"sequence.csv", "summary.json", "ratios.csv", "fig2.png",
                                                   "metadata.json"}
    seq = io.read_csv(out_dir / "sequence.csv")
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["status"] == "collapsed" and summary["collisions"] == len(seq["i"])
    assert np.all(seq["spectator_gap"][1:] < seq["spectator_gap"][:-1])  # the gaps close collision by collision
    meta = json.loads((out_dir / "metadata.json").read_text())
    assert meta["status"] == "collapsed" and meta["parameters"]["r"] == 0.1
    assert (out_dir / "fig2.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fifty_digits_go_deeper(capsys, tmp_path):
    code, out, _ = run(capsys, "three-body", "--digits", "50", "--format", "json", "-q")
    assert code == 0
    deep = json.loads(out)
    code, out, _ = run(capsys, "three-body", "--format", "json", "-q")
    shallow = json.loads(out)
    assert deep["status"] == shallow["status"] == "collapsed"
    assert deep["collisions"] > shallow["collisions"] + 30
    assert deep["gap_threshold"] < 1e-40 and deep["digits"] == 50
    assert deep["sequence"][-1]["next_gap"] < 1e-45


def test_csv_on_stdout(capsys):
    code, out, err = run(capsys, "three-body", "--format", "csv", "-q")
    assert code == 0 and err == ""
    header = out.splitlines()[0].split(",")
    assert header[:4] == ["i", "time", "dt", "pair"] and "theta_deg" in header


def test_scene_file(capsys, tmp_path):
    scene = tmp_path / "scene.csv"
    scene.write_text("x,y,vx,vy,w\n0,0,0,0,0\n-3,0,1,0,0.1\n3,0.5,-1,0,0\n")
    code, out, _ = run(capsys, "three-body", "--scene", str(scene), "--format", "json", "-q")
    assert code == 0
    assert json.loads(out)["scene"]["kind"] == "file"


def test_seed_scene(capsys):
    code, out, _ = run(capsys, "three-body", "--seed", "5", "--trial", "2", "--r", "0.5", "--eta", "0",
                       "--format", "json", "-q")
    assert code == 0
    summary = json.loads(out)
    # the scene records every option of the probability run's random stream, so the replay can be checked
    assert summary["scene"] == {"kind": "seed", "seed": 5, "trial": 2, "nu": 0.2, "chunk_size": 100000,
                                "stream": "disks2d/2"}
    code, out, _ = run(capsys, "three-body", "--seed", "5", "--trial", "2", "--r", "0.5", "--eta", "0",
                       "--stream", "disks2d/1", "--format", "json", "-q")
    assert code == 0 and json.loads(out)["scene"]["stream"] == "disks2d/1"  # collapse 0.2.0's trials replay
    code, _, err = run(capsys, "three-body", "--stream", "disks2d/1", "-q")
    assert code == 2 and "--stream" in err  # a stream without --seed would be ignored


def test_threshold_below_float64_floor_warns_and_stops_precision_lost(capsys):
    code, out, err = run(capsys, "three-body", "--threshold", "1e-16", "--format", "json")
    assert code == 1  # precision_lost: the run could not do its job (Status.exit_code)
    assert "below what float64" in err and "--digits auto" in err
    assert json.loads(out)["status"] == "precision_lost"


def test_digits_auto_follows_the_threshold(capsys):
    code, out, _ = run(capsys, "three-body", "--gap", "1e-30", "--digits", "auto", "--format", "json", "-q")
    assert code == 0
    summary = json.loads(out)
    assert summary["digits"] == 34 and summary["status"] == "collapsed"


@pytest.mark.parametrize("args, option", [
    (("--r", "1.5"), "--r"),
    (("--eta", "-2"), "--eta"),
    (("--theta", "125"), "--theta"),
    (("--digits", "ten"), "--digits"),
    (("--gap", "-1"), "--gap"),
    (("--spectator-gap", "0"), "--spectator-gap"),
    (("--theta", "30", "--seed", "1"), "--seed"),
    (("--I", "brick"), "--I"),
])
def test_bad_options_are_one_line_exit_2(capsys, args, option):
    code, out, err = run(capsys, "three-body", *args)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("collapse: error:") and option in err


def test_bad_scene_file_is_one_line_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"x": [[0, 0], [1, 0], [0, 5]], "v": [[0, 0], [0, 0], [0, 0]]}')
    code, out, err = run(capsys, "three-body", "--scene", str(bad))
    assert code == 2 and "overlap" in err and err.count("\n") == 1
