"""The guarantees the README states, each held by a test: determinism given a seed (independent of worker
count and chunking of the work), exit codes with a reason, and results that say what they are.

Cases that fail because of defects in files this suite's author does not own are ``xfail(strict=True)`` with the
exact defect.
"""

from __future__ import annotations

import pytest

from collapsecli import io
from conftest import assert_one_line_error, run_sub


def _run(cli, argv):
    code, out, err = cli(argv)
    assert code == 0, err
    return out


def _text(folder, name):
    return (folder / name).read_text()


def test_region_does_not_depend_on_chunking(cli, tmp_path):
    """The region is a pure function of (eta, theta, I, tol, scan): the compiled-call chunk size changes nothing."""
    grid = ["region", "--eta", "-0.5:1:0.5", "--theta", "0:180:30", "--scan", "40", "-q"]
    _run(cli, [*grid, "--chunk", "1", "--out", str(tmp_path / "a")])
    _run(cli, [*grid, "--chunk", "4096", "--out", str(tmp_path / "b")])
    assert _text(tmp_path / "a", "region.csv") == _text(tmp_path / "b", "region.csv")


def test_eigen_is_deterministic(cli):
    args = ["eigen", "--r", "0:1:0.25", "--eta", "-1:1:0.5", "--theta", "0:120:40", "--format", "csv", "-q"]
    assert _run(cli, args) == _run(cli, args)


@pytest.mark.jit
def test_three_body_same_seed_same_sequence(cli, tmp_path):
    for name in ("a", "b"):
        _run(cli, ["three-body", "--seed", "17", "--trial", "5", "-q", "--out", str(tmp_path / name)])
    assert _text(tmp_path / "a", "sequence.csv") == _text(tmp_path / "b", "sequence.csv")


@pytest.mark.jit
def test_probability_counts_do_not_depend_on_workers(cli, tmp_path):
    """Same --seed, --trials, --chunk-size: identical probability.csv counts on 1 worker (in this process) and on
    2 worker processes; a different seed gives different tallies (the seed is really used)."""
    args = ["probability", "--r", "0.1", "--eta", "0.05,1", "--trials", "2e5", "--chunk-size", "1e4", "-q"]
    _run(cli, [*args, "--seed", "3", "--workers", "1", "--out", str(tmp_path / "w1")])
    two = run_sub([*args, "--seed", "3", "--workers", "2", "--out", str(tmp_path / "w2")])
    assert two.returncode == 0, two.stderr
    _run(cli, [*args, "--seed", "4", "--workers", "1", "--out", str(tmp_path / "s4")])
    counts = ("r", "eta", "trials", "collapses", "flew_apart", "max_collisions", "precision_lost", "mean_collisions")
    a, b, c = (io.read_csv(tmp_path / n / "probability.csv") for n in ("w1", "w2", "s4"))
    assert all(a[k].tolist() == b[k].tolist() for k in counts)
    assert a["mean_collisions"].tolist() != c["mean_collisions"].tolist()
    assert io.read_json(tmp_path / "w1" / "metadata.json")["seed"] == 3


@pytest.mark.jit
def test_many_body_same_seed_same_run(cli, tmp_path):
    for name in ("a", "b"):
        code, _, err = cli(["many-body", "--n", "64", "--seed", "5", "--max-collisions", "3000", "-q",
                            "--out", str(tmp_path / name)])
        assert code in (0, 1), err
    for name in ("state.csv", "events.csv"):
        assert _text(tmp_path / "a", name) == _text(tmp_path / "b", name)


# ------------------------------------------------------------------------------- results that say what they are --
def test_many_body_ensemble_without_collapses_still_writes_its_outputs(cli, tmp_path):
    code, _, err = cli(["many-body", "--n", "16", "--r", "0.5", "--seeds", "3", "--max-collisions", "100",
                        "--workers", "1", "-q", "--out", str(tmp_path)])
    assert code == 0, err
    assert io.read_json(tmp_path / "metadata.json")["status"]


def test_many_body_ensemble_counts_capped_and_undecided_runs_apart(cli, tmp_path):
    # A run that reaches its collision cap has answered Sec. V's question ("no collapse within the run length"):
    # it is decided and shown in its own column; runs stopped otherwise decide nothing and are left out.
    code, _, err = cli(["many-body", "--n", "16", "--r", "0.5", "--seeds", "2", "--max-collisions", "100",
                        "--workers", "1", "-q", "--out", str(tmp_path)])
    assert code in (0, 1), err
    members = io.read_csv(tmp_path / "ensemble_runs.csv")
    undecided = sum(s in ("max_events", "precision_lost", "interrupted", "wall_time") for s in members["status"])
    capped = sum(s == "max_collisions" for s in members["status"])
    table = io.read_csv(tmp_path / "ensemble.csv")
    assert int(table["undecided"][0]) == undecided
    assert int(table["capped"][0]) == capped
    assert int(table["runs"][0]) == len(members["status"]) - undecided


@pytest.mark.parametrize("status", ["precision_lost", "max_events"])
def test_many_body_failed_run_says_why_even_when_quiet(status, cli, monkeypatch):
    """A single run the engine gives up on (forced here: the real run's result with its status replaced, since
    the engine rarely gets there) exits 1 with one line saying why, also with --quiet."""
    import dataclasses

    from collapsecli.core import many_body as mb

    original = mb.simulate

    def failing(*args, **kwargs):
        return dataclasses.replace(original(*args, **kwargs), status=status, message=f"engine gave up: {status}")

    monkeypatch.setattr(mb, "simulate", failing)
    code, _, err = cli(["many-body", "--n", "16", "--max-collisions", "100", "-q"])
    assert_one_line_error(code, err, 1, f"engine gave up: {status}")
