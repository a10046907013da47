"""`collapse many-body`: files written, summary, restart from a state, ensemble, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from collapsecli import io
from collapsecli.cli.app import main


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


def test_single_run_writes_everything(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = _run(["many-body", "--n", "64", "--r", "0.6", "--eta", "0.3", "--max-cpp", "30",
                              "--seed", "3", "--out", str(out), "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["n"] == 64 and summary["r"] == 0.6 and summary["status"] in ("collapsed", "max_collisions")
    for name in ("fig6.png", "cooling.png", "state.csv", "events.csv", "energy.csv", "summary.json",
                 "metadata.json"):
        assert (out / name).is_file(), name
    state = io.read_csv(out / "state.csv")
    assert list(state) == ["x", "y", "vx", "vy", "omega", "box"] and state["x"].size == 64
    assert np.all(state["box"] == state["box"][0]) and state["box"][0] > 0  # the box side, recorded in the file
    energy = io.read_csv(out / "energy.csv")
    assert {"time", "collisions_per_particle", "t_tr", "t_rot", "t_tr_homogeneous"} <= set(energy)
    events = io.read_csv(out / "events.csv")
    assert events["collision"].size == min(summary["collisions"], 1000)
    meta = io.read_json(out / "metadata.json")
    assert meta["seed"] == 3 and meta["box_side"] == pytest.approx(summary["box_side"])
    # restart from the saved state: the box side comes from metadata.json beside it
    out2 = tmp_path / "again"
    code, stdout, err = _run(["many-body", "--state", str(out / "state.csv"), "--r", "1", "--eta", "1",
                              "--max-collisions", "500", "--out", str(out2), "--format", "csv", "-q"], capsys)
    assert code == 0, err
    again = io.read_csv(out2 / "state.csv")
    assert again["x"].size == 64
    assert np.array_equal(again["omega"], state["omega"])  # smooth disks: spins are passed through


def test_ensemble_on_the_serial_backend(tmp_path, capsys):
    out = tmp_path / "ens"
    code, stdout, err = _run(["many-body", "--n", "64", "--r", "0.3,1", "--eta", "1", "--seeds", "2",
                              "--max-cpp", "200", "--workers", "1", "--out", str(out), "--format", "csv"], capsys)
    assert code == 0, err
    lines = stdout.strip().splitlines()
    assert lines[0] == ("r,outcome,runs,collapsed,capped,undecided,fraction,stderr,ci95_low,ci95_high,"
                        "criterion_collapsed,criterion_fraction,criterion_ci95_low,criterion_ci95_high,"
                        "passed_false_alarms,passed_undecided")
    rows = [dict(zip(lines[0].split(","), line.split(","))) for line in lines[1:]]
    assert all(r["outcome"] == "verified" for r in rows)  # the verified outcome first, the criterion beside
    assert all(int(r["collapsed"]) <= int(r["runs"]) and int(r["criterion_collapsed"]) <= int(r["runs"])
               for r in rows)
    assert [float(r["r"]) for r in rows] == [0.3, 1.0] and all(int(r["runs"]) + int(r["undecided"]) == 2
                                                               for r in rows)
    assert int(rows[1]["collapsed"]) == 0 and int(rows[1]["criterion_collapsed"]) == 0  # elastic: never
    assert int(rows[1]["capped"]) == 2 and float(rows[1]["fraction"]) == 0.0  # the --max-cpp cap: "no collapse"
    assert (out / "ensemble.csv").is_file() and (out / "ensemble.png").is_file()
    assert io.read_csv(out / "ensemble_runs.csv")["member"].size == 4


@pytest.mark.parametrize("argv, option", [
    (["--r", "1.5"], "--r"),
    (["--eta", "-2"], "--eta"),
    (["--nu", "0.6"], "--nu"),
    (["--n", "2"], "--n"),
    (["--threshold", "0"], "--gap"),  # --threshold is an alias: the message names --gap
    (["--threshold", "1e-15"], "--gap"),  # below what float64 resolves
    (["--events", "10"], "--events"),
    (["--I", "brick"], "--I"),
    (["--seeds", "0"], "--seeds"),
])
def test_bad_input_is_one_line_exit_2(argv, option, capsys):
    code, _, err = _run(["many-body", *argv], capsys)
    assert code == 2
    assert err.count("\n") == 1 and option in err and "Traceback" not in err


def test_bad_state_file_is_exit_2(tmp_path, capsys):
    code, _, err = _run(["many-body", "--state", str(tmp_path / "none.csv")], capsys)
    assert code == 2 and "no such file" in err.lower()  # the OS text: "No such file or directory"
    io.write_csv(tmp_path / "bad.csv", {"x": [1.0, 2.0]})
    code, _, err = _run(["many-body", "--state", str(tmp_path / "bad.csv")], capsys)
    assert code == 2 and "missing" in err


@pytest.mark.jit
def test_the_issue_command_ends_in_a_confirmed_collapse(tmp_path, capsys):
    """`collapse many-body --n 1024 --r 0.7 --eta 0.3 --no-verify --out DIR` (issue 6, 'done when': the
    criterion's collapse; the verified run is tested in test_many_body_verify.py)."""
    out = tmp_path / "fig6"
    code, stdout, err = _run(["many-body", "--n", "1024", "--r", "0.7", "--eta", "0.3", "--out", str(out),
                              "--no-verify", "--format", "json", "-q"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["status"] == "collapsed" and summary["verdict"] == "confirmed collapse"
    assert summary["trigger_gap"] < 1e-12 and summary["distinct_disks_last_200"] >= 2
    assert (out / "fig6.png").stat().st_size > 10_000


# ============================================================================ reliability fixes (issue 9) ==
def _one_error_line(err):
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("argv, needles", [
    (["--n", "2"], ["--n: 2 ", "6 radii"]),
    (["--n", "100000000000"], ["--n", "2 <= n <= "]),
    (["--events", "1000000000000"], ["--events", "<= 1e7"]),  # the shared count parser states 1e7
    (["--max-collisions", "10000000000000000"], ["--max-collisions", "<= 1e15"]),
    (["--max-cpp", "-1"], ["--max-cpp", "0 for no cap"]),
    (["--workers", "0", "--seeds", "2"], ["--workers", "1 <= workers"]),
    (["--r", "0.5,1.5"], ["--r", "0 <= r <= 1"]),
    (["--seeds", "10000000"], ["--seeds"]),
    (["--resume"], ["--resume", "--out"]),
])
def test_bad_counts_are_one_line_exit_2_before_any_output(argv, needles, capsys):
    code, stdout, err = _run(["many-body", *argv], capsys)  # not quiet: no progress bar may come first
    line = _one_error_line(err)
    assert code == 2 and stdout == ""
    for needle in needles:
        assert needle in line, line


def test_resume_without_a_checkpoint_is_an_input_error(tmp_path, capsys):
    code, _, err = _run(["many-body", "--resume", "--out", str(tmp_path / "none"), "-q"], capsys)
    assert code == 2 and "no checkpoint" in _one_error_line(err)


def test_failed_run_says_why_even_when_quiet(monkeypatch, capsys):
    """A run ending max_events (here: an event cap of 50 per chunk) exits 1 with its reason on one line."""
    from collapsecli.cli import many_body as cli_mb
    from dataclasses import replace

    original = cli_mb._settings
    monkeypatch.setattr(cli_mb, "_settings", lambda *a: replace(original(*a), max_events_per_chunk=50))
    code, _, err = _run(["many-body", "--n", "64", "--max-collisions", "2000", "-q"], capsys)
    line = _one_error_line(err)
    assert code == 1 and line.startswith("collapse: error: ") and "event" in line, line


@pytest.mark.jit
def test_resume_continues_the_same_run(tmp_path, capsys):
    base = ["many-body", "--n", "128", "--r", "0.9", "--seed", "4", "-q"]
    assert _run([*base, "--max-collisions", "3000", "--out", str(tmp_path / "a")], capsys)[0] == 0
    assert (tmp_path / "a" / "checkpoint.npz").is_file()
    assert _run([*base, "--max-collisions", "6000", "--out", str(tmp_path / "c")], capsys)[0] == 0
    # --r is taken from the checkpoint: typing one under --resume is refused (issue 16 class 13: it would be
    # silently ignored), and the folder is left as it was
    before = (tmp_path / "a" / "metadata.json").read_bytes()
    code, _, err = _run(["many-body", "--resume", "--r", "0.1", "--max-collisions", "6000", "-q",
                         "--out", str(tmp_path / "a")], capsys)
    assert code == 2 and "--r" in err and "--resume" in err, err
    assert (tmp_path / "a" / "metadata.json").read_bytes() == before
    code, _, err = _run(["many-body", "--resume", "--max-collisions", "6000", "-q", "--out", str(tmp_path / "a")],
                        capsys)
    assert code == 0, err
    for name in ("state.csv", "events.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "c" / name).read_bytes(), name
    meta = io.read_json(tmp_path / "a" / "metadata.json")
    assert meta["parameters"]["resume"] is True and meta["parameters"]["r"] == [0.9]
    assert "checkpoint.npz" in meta["files"]


def test_ensemble_without_collapses_writes_its_figure(tmp_path, capsys):
    out = tmp_path / "ens"
    code, stdout, err = _run(["many-body", "--n", "16", "--r", "0.5", "--seeds", "2", "--max-collisions", "100",
                              "--workers", "1", "-q", "--out", str(out), "--format", "csv"], capsys)
    assert code == 0, err
    table = io.read_csv(out / "ensemble.csv")
    assert int(table["capped"][0]) == 2 and int(table["runs"][0]) == 2  # capped: no collapse within the cap
    assert table["fraction"][0] == 0.0 and table["ci95_low"][0] == 0.0
    assert (out / "ensemble.png").is_file() and io.read_json(out / "metadata.json")["status"] == "completed"
    assert "collision cap" in io.read_json(out / "metadata.json")["message"]


def test_help_tells_state_from_resume(capsys):
    code, stdout, _ = _run(["many-body", "--help"], capsys)
    text = " ".join(stdout.replace("│", " ").split())  # rich draws the options in a panel
    assert code == 0 and "NEW run from a configuration" in text and "bit for bit" in text


def test_ctrl_c_while_writing_still_leaves_complete_outputs(tmp_path, capsys, monkeypatch):
    """A signal that lands in the figure code (the runs had ended): all files, metadata status 'interrupted'."""
    import signal

    from collapsecli.plot import many_body as plot_mb

    original = plot_mb.ensemble_figure

    def figure(*args, **kwargs):
        signal.raise_signal(signal.SIGINT)  # through the CLI's handler, which holds it off while outputs are written
        return original(*args, **kwargs)

    monkeypatch.setattr(plot_mb, "ensemble_figure", figure)
    out = tmp_path / "ens"
    code, _, err = _run(["many-body", "--n", "16", "--r", "0.5", "--seeds", "2", "--max-collisions", "100",
                         "--workers", "1", "-q", "--out", str(out)], capsys)
    assert code == 130, err
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted" and "while the outputs were written" in meta["message"]
    assert {"ensemble.csv", "ensemble_runs.csv", "ensemble.png"} <= set(meta["files"])
