"""`collapse many-body --tc`: files and columns, the summary, and the one-line errors of bad input."""

from __future__ import annotations

import json

import pytest

from collapsecli import io
from collapsecli.cli.app import main


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


def test_tc_run_reports_its_elastic_share(tmp_path, capsys):
    out = tmp_path / "tc"
    code, stdout, err = _run(["many-body", "--n", "64", "--r", "0.4", "--eta", "0.3", "--seed", "0",
                              "--max-collisions", "3000", "--tc", "1e-4", "--tc-tangential", "rough",
                              "--out", str(out), "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["status"] == "max_collisions" and summary["tc"] == 1e-4 and summary["tc_tangential"] == "rough"
    assert summary["tc_elastic_share"] == summary["tc_elastic_collisions"] / 3000
    energy = io.read_csv(out / "energy.csv")
    assert {"tc_elastic", "tc_share"} <= set(energy)
    assert energy["tc_elastic"][-1] == summary["tc_elastic_collisions"]
    assert "tc_elastic" in io.read_csv(out / "events.csv")
    meta = io.read_json(out / "metadata.json")
    assert meta["parameters"]["tc"] == 1e-4 and meta["parameters"]["tc_tangential"] == "rough"
    # resume: the TC model comes from the checkpoint
    code, stdout, err = _run(["many-body", "--resume", "--max-collisions", "4000", "--out", str(out),
                              "--format", "json"], capsys)
    assert code == 0, err
    again = json.loads(stdout)
    assert again["collisions"] == 4000 and again["tc"] == 1e-4 and again["tc_tangential"] == "rough"
    assert again["tc_elastic_collisions"] >= summary["tc_elastic_collisions"]


def test_without_tc_the_files_have_no_tc_columns(tmp_path, capsys):
    out = tmp_path / "plain"
    code, _, err = _run(["many-body", "--n", "64", "--max-collisions", "300", "--out", str(out), "-q"], capsys)
    assert code == 0, err
    assert "tc_share" not in io.read_csv(out / "energy.csv")
    assert "tc_elastic" not in io.read_csv(out / "events.csv")


@pytest.mark.parametrize("argv, option", [
    (["many-body", "--tc", "-1"], "--tc"),
    (["many-body", "--tc", "nan"], "--tc"),
    (["many-body", "--tc", "inf"], "--tc"),
    (["many-body", "--tc", "1e-3", "--tc-tangential", "sticky"], "--tc-tangential"),
    (["many-body", "--tc", "1e-3", "--r", "0.5,0.6"], "--tc"),  # an ensemble counts collapses
    (["many-body", "--tc", "1e-3", "--seeds", "3"], "--tc"),
    (["many-body", "--tc", "1e-3", "--stop-on-false-alarm"], "--stop-on-false-alarm"),
    (["three-body", "--tc", "1e-3"], "--tc"),
    (["probability", "--tc", "1e-3"], "--tc"),
])
def test_bad_tc_input_is_one_line_exit_2(argv, option, capsys):
    code, _, err = _run(argv, capsys)
    assert code == 2, err
    assert err.count("\n") == 1 and option in err and "Traceback" not in err


def test_snapshots_write_their_files_and_figures(tmp_path, capsys):
    out = tmp_path / "snap"
    code, _, err = _run(["many-body", "--n", "64", "--r", "0.7", "--max-cpp", "20", "--snapshots", "5,20",
                         "--tc", "1e-3", "--out", str(out), "-q"], capsys)
    assert code == 0, err
    for name in ("snapshots.csv", "clusters.csv", "structure_factor.csv", "vorticity.csv", "snapshot_states.csv",
                 "cooling_log.png", "ratio.png", "snapshots.png", "structure_factor.png"):
        assert (out / name).is_file(), name
    rows = io.read_csv(out / "snapshots.csv")
    assert rows["collisions_per_particle"].tolist() == [5.0, 20.0]
    assert set(io.read_csv(out / "clusters.csv")) >= {"snapshot", "size", "count"}


@pytest.mark.parametrize("argv", [["--max-cpp", "10", "--snapshots", "20"], ["--snapshots", "0"],
                                  ["--snapshots", "-5"], ["--snapshots", "5", "--seeds", "2"],
                                  ["--cluster-gap", "0"]])
def test_bad_snapshots_are_one_line_exit_2(argv, capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = _run(["many-body", "--n", "64", *argv, "--out", str(out)], capsys)
    assert code == 2, err
    assert err.count("\n") == 1 and ("--snapshots" in err or "--cluster-gap" in err) and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())  # a refused command writes nothing
