"""Issue 16, classes 3, 4 and the path part of 10: what a command does to the --out folder.

3. A command refused with exit 2 changes nothing in --out: a byte-for-byte snapshot of the folder (hidden files
   included, and the metadata.json of an earlier complete run) is the same before and after. Cases: a bad option
   value after a good run (every command), a bad scene/state file, a new run into a folder holding another run's
   checkpoint (probability, many-body), a --resume with mismatching settings or a broken checkpoint.
4. Stale files: after a second run into the same folder nothing of the first run that the second did not write
   remains. Policy tested: every file in the folder is listed in metadata.json's "files", besides metadata.json and
   the checkpoint files (or the second run is refused, exit 2, the folder unchanged).
10. A path the tool must write blocked by something of the wrong kind (a folder where a file goes): exit 1 or 2
   with one line, never an internal error.
"""

from __future__ import annotations

import pytest

from collapsecli import io
from conftest import assert_one_line_error
from round2_helpers import (OUT_COMMANDS, cheap, reference_run, representatives, snapshot, snapshot_diff,
                            unlisted_files, visible_files)

#: A value each command refuses (exit 2) once its options are parsed.
BAD_VALUE = {
    "region": ["--tol", "-1"],
    "three-body": ["--r", "2"],
    "probability": ["--trials", "0"],
    "many-body": ["--eta", "5"],
    "tradeoff": ["--budget", "-1"],
}


def _good_run(cli, argv, out):
    code, _, err = cli([*argv, "-q", "--out", str(out)])
    assert code in (0, 1), err
    assert (out / "metadata.json").exists()
    return snapshot(out)


def _assert_refused_unchanged(cli, argv, out, before, *needles):
    code, _, err = cli([*argv, "-q", "--out", str(out)])
    assert_one_line_error(code, err, 2, *needles)
    changes = snapshot_diff(before, snapshot(out))
    assert not changes, f"a refused command changed --out: {changes}"


# ------------------------------------------------------------------------------------------------ refusals --
@pytest.mark.parametrize("command", representatives(OUT_COMMANDS, ["three-body", "probability"]))
def test_bad_value_after_a_good_run_changes_nothing(command, cli, tmp_path):
    out = tmp_path / "out"
    before = _good_run(cli, cheap(command), out)
    _assert_refused_unchanged(cli, [*cheap(command), *BAD_VALUE[command]], out, before, BAD_VALUE[command][0])


def test_bad_scene_file_after_a_good_run_changes_nothing(cli, tmp_path):
    out = tmp_path / "out"
    before = _good_run(cli, cheap("three-body"), out)
    scene = tmp_path / "s.csv"
    scene.write_text("x,y,vx\n0,0,0\n")
    _assert_refused_unchanged(cli, ["three-body", "--scene", str(scene)], out, before, "s.csv")


def test_bad_state_file_after_a_good_run_changes_nothing(cli, tmp_path):
    out = tmp_path / "out"
    before = _good_run(cli, cheap("many-body"), out)
    state = tmp_path / "state.csv"
    state.write_text("x,y\n0,0\n")
    _assert_refused_unchanged(cli, ["many-body", "--state", str(state), "--max-collisions", "100"], out, before,
                              "state.csv")


def test_probability_new_run_over_another_runs_checkpoint(cli, tmp_path):
    """A fresh run with other settings into a folder holding a complete run's checkpoint: refused with the
    folder untouched (the complete run still looks complete), or run through with nothing stale left."""
    out = tmp_path / "out"
    before = _good_run(cli, cheap("probability"), out)
    code, _, err = cli([*cheap("probability"), "--r", "0.2", "-q", "--out", str(out)])
    if code == 2:
        assert_one_line_error(code, err, 2, "checkpoint")
        assert not snapshot_diff(before, snapshot(out)), snapshot_diff(before, snapshot(out))
    else:
        assert code == 0, err
        assert unlisted_files(out) == []


def test_probability_resume_with_other_settings_changes_nothing(cli, tmp_path):
    out = tmp_path / "out"
    before = _good_run(cli, cheap("probability"), out)
    # --nu is part of the checkpoint's signature (a new --r is a new point, which a resume may add)
    _assert_refused_unchanged(cli, [*cheap("probability"), "--nu", "0.3", "--resume"], out, before, "nu")


def test_probability_resume_of_a_broken_checkpoint_changes_nothing(cli, tmp_path):
    out = tmp_path / "out"
    _good_run(cli, cheap("probability"), out)
    (out / "checkpoint.jsonl").write_text("this is not a checkpoint\n")
    before = snapshot(out)
    _assert_refused_unchanged(cli, [*cheap("probability"), "--resume"], out, before, "checkpoint")


def test_many_body_new_run_over_another_runs_checkpoint(cli, tmp_path):
    out = tmp_path / "out"
    before = _good_run(cli, cheap("many-body"), out)
    code, _, err = cli([*cheap("many-body"), "--r", "0.5", "-q", "--out", str(out)])
    if code == 2:
        assert_one_line_error(code, err, 2, "checkpoint")
        assert not snapshot_diff(before, snapshot(out)), snapshot_diff(before, snapshot(out))
    else:
        assert code in (0, 1), err
        assert unlisted_files(out) == []


def test_many_body_resume_of_a_broken_checkpoint_changes_nothing(cli, tmp_path):
    out = tmp_path / "out"
    _good_run(cli, cheap("many-body"), out)
    (out / "checkpoint.npz").write_bytes(b"not a checkpoint")
    before = snapshot(out)
    _assert_refused_unchanged(cli, ["many-body", "--resume", "--max-collisions", "200"], out, before,
                              "checkpoint.npz")


def test_many_body_ensemble_resume_changes_nothing(cli, tmp_path):
    out = tmp_path / "out"
    argv = ["many-body", "--n", "16", "--r", "0.6,0.7", "--max-collisions", "100", "--workers", "1"]
    before = _good_run(cli, argv, out)
    _assert_refused_unchanged(cli, [*argv, "--resume"], out, before, "--resume")


# ------------------------------------------------------------------------------------------- stale files --
@pytest.mark.parametrize("command", OUT_COMMANDS)
def test_one_run_lists_every_file_it_leaves(command, tmp_path_factory):
    code, out = reference_run(tmp_path_factory, cheap(command))
    assert code in (0, 1)
    assert unlisted_files(out) == []
    listed = set(io.read_json(out / "metadata.json")["files"])
    assert listed <= visible_files(out), f"listed but absent: {sorted(listed - visible_files(out))}"


def _second_run_leaves_nothing_stale(cli, out, first, second):
    code, _, err = cli([*first, "-q", "--out", str(out)])
    assert code in (0, 1), err
    before = snapshot(out)
    code, _, err = cli([*second, "-q", "--out", str(out)])
    if code == 2:  # refusing is the other allowed answer, and then nothing changes
        assert_one_line_error(code, err, 2)
        assert not snapshot_diff(before, snapshot(out))
        return None
    assert code in (0, 1), err
    stale = unlisted_files(out)
    assert stale == [], f"files of the first run left beside the second's metadata.json: {stale}"
    return io.read_json(out / "metadata.json")


def test_three_body_flew_apart_after_collapse_leaves_no_ratios(cli, tmp_path):
    """A collapse writes ratios.csv; a later run that flies apart (seed 3, trial 216: no collision) must not
    leave it."""
    meta = _second_run_leaves_nothing_stale(cli, tmp_path / "out", cheap("three-body"),
                                            ["three-body", "--seed", "3", "--trial", "216"])
    if meta is not None:
        assert meta["status"] == "flew_apart"
        assert not (tmp_path / "out" / "ratios.csv").exists()


def test_probability_without_verify_after_verify_leaves_no_verification(cli, tmp_path):
    first = ["probability", "--r", "0.1", "--eta", "0.05", "--trials", "400", "--workers", "1", "--seed", "3",
             "--chunk-size", "50", "--nu", "0.3", "--verify", "--verify-max", "1"]
    out = tmp_path / "out"
    code, _, err = cli([*first, "-q", "--out", str(out)])
    assert code == 0, err
    assert (out / "verification.csv").exists(), "the first run should have verified its candidate"
    second = [*cheap("probability"), "--seed", "4"]
    before = snapshot(out)
    code, _, err = cli([*second, "-q", "--out", str(out)])
    if code == 2:
        assert not snapshot_diff(before, snapshot(out))
        return
    assert code == 0, err
    assert unlisted_files(out) == []
    assert not (out / "verification.csv").exists()
    assert not (out / "fig4_probability_verified.png").exists()


def test_many_body_ensemble_after_single_run_leaves_no_fig6(cli, tmp_path):
    _second_run_leaves_nothing_stale(cli, tmp_path / "out", cheap("many-body"),
                                     ["many-body", "--n", "16", "--r", "0.6,0.7", "--max-collisions", "100",
                                      "--workers", "1"])
    for name in ("fig6.png", "state.csv", "events.csv", "summary.json"):
        if (tmp_path / "out" / "ensemble.csv").exists():
            assert not (tmp_path / "out" / name).exists(), name


def test_many_body_single_run_after_ensemble_leaves_no_ensemble(cli, tmp_path):
    _second_run_leaves_nothing_stale(cli, tmp_path / "out",
                                     ["many-body", "--n", "16", "--r", "0.6,0.7", "--max-collisions", "100",
                                      "--workers", "1"], cheap("many-body"))


def test_tradeoff_other_chart_leaves_nothing_stale(cli, tmp_path):
    _second_run_leaves_nothing_stale(cli, tmp_path / "out", cheap("tradeoff"),
                                     ["tradeoff", "--quick", "--charts", "precision", "--budget", "1"])


# ------------------------------------------------------------------------------------- blocked paths (10) --
def _blocked_cases():
    cases = []
    for command in OUT_COMMANDS:
        cases.append((command, "metadata.json"))
    cases += [("region", "region.csv"), ("region", "fig3_region.png"), ("three-body", "sequence.csv"),
              ("three-body", "summary.json"), ("three-body", "fig2.png"), ("probability", "probability.csv"),
              ("probability", "checkpoint.jsonl"), ("probability", "fig4_probability.png"),
              ("many-body", "state.csv"), ("many-body", "checkpoint.npz"), ("many-body", "fig6.png"),
              ("tradeoff", "summary.csv")]
    return cases


@pytest.mark.parametrize("command,blocked", representatives(_blocked_cases(), [("three-body", "metadata.json"),
                         ("probability", "checkpoint.jsonl"), ("region", "fig3_region.png")]), ids=lambda x: x)
def test_a_folder_where_a_file_must_go(command, blocked, cli, tmp_path):
    """out/BLOCKED is a folder (with a file in it, so that it cannot be replaced by a rename): exit 1 or 2 with
    one line naming the path, never an internal error; the folder in the way is left alone."""
    out = tmp_path / "out"
    (out / blocked).mkdir(parents=True)
    (out / blocked / "keep").write_text("mine\n")
    code, _, err = cli([*cheap(command), "-q", "--out", str(out)])
    assert code in (1, 2), f"exit {code}: {err!r}"
    assert_one_line_error(code, err, code, blocked)
    assert (out / blocked / "keep").read_text() == "mine\n"
    assert "PosixPath(" not in err


@pytest.mark.parametrize("command", OUT_COMMANDS)
def test_every_file_written_is_declared(command, tmp_path_factory):
    """The stale-file rule removes a command's own files by name (its OUTPUT_FILES), so every file a run lists
    must be declared there (a new output file that is not would survive as stale after a run without it)."""
    import importlib

    declared = set(importlib.import_module(f"collapsecli.cli.{command.replace('-', '_')}").OUTPUT_FILES)
    code, out = reference_run(tmp_path_factory, cheap(command))
    listed = set(io.read_json(out / "metadata.json")["files"])
    assert listed <= declared, f"written but not in OUTPUT_FILES: {sorted(listed - declared)}"
