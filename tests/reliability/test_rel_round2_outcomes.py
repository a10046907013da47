"""Issue 16, classes 5-9: honest replays, exit codes and physical verdicts.

5. ``three-body --seed S --trial N`` replays trial N of ``probability --seed S``, also with a non-default
   --chunk-size and --nu (given to the replay under the same names); verification.csv carries the exact replay
   command of each candidate; a replay that cannot match is refused (exit 2).
6. precision_lost exits 1 in every command that reports it.
7. many-body with the defaults works for small N (or refuses a size up front, with the reason): never a
   'runaway' failure.
8. Absurd scenes (velocities 1e300): exit 2 with the limit stated, or status precision_lost; never a physical
   verdict such as flew_apart, and no numpy warning on stderr.
9. Collapse-line statistics (straightness, bend) only for collapses, or labelled as statistics of the last
   collisions.
"""

from __future__ import annotations

import math
import re
import shlex
import subprocess
import warnings

import pytest

from collapsecli import io
from conftest import COLLAPSE, assert_one_line_error, subprocess_env
from round2_helpers import EXIT_OF_STATUS, OUT_COMMANDS, cheap, reference_run, representatives

# ------------------------------------------------------------------------------------------------ replays --
#: probability runs with a known verified candidate (found once, seed 4 on the default stream disks2d/2; the test
#: reads the trial from
#: verification.csv, so only the existence of a candidate is assumed).
DEFAULT_RUN = ["probability", "--r", "0.1", "--eta", "0.05", "--trials", "1000", "--workers", "1", "--seed", "4",
               "--verify", "--verify-max", "1"]
NON_DEFAULT = ["--chunk-size", "50", "--nu", "0.3"]
OTHER_RUN = ["probability", "--r", "0.1", "--eta", "0.05", "--trials", "400", "--workers", "1", "--seed", "3",
             *NON_DEFAULT, "--verify", "--verify-max", "1"]


def _candidates(cli, argv, out):
    code, _, err = cli([*argv, "-q", "--out", str(out)])
    assert code == 0, err
    table = io.read_csv(out / "verification.csv")
    assert len(table["trial"]) >= 1, "no candidate collapse to replay"
    return table


def _replay_status(cli, argv, out):
    code, _, err = cli([*argv, "-q", "--out", str(out)])
    assert code in (0, 1), f"the replay was refused or failed: exit {code}: {err!r}"
    return io.read_json(out / "metadata.json")["status"]


def test_replay_of_a_default_probability_run(cli, tmp_path):
    """With the default chunking and density: trial N of probability --seed 4 collapses, so does its replay."""
    table = _candidates(cli, DEFAULT_RUN, tmp_path / "p")
    trial = int(table["trial"][0])
    status = _replay_status(cli, ["three-body", "--r", "0.1", "--eta", "0.05", "--seed", "4", "--trial", str(trial)],
                            tmp_path / "t")
    assert status == "collapsed"


def test_replay_with_non_default_chunk_size_and_nu(cli, tmp_path):
    """probability --chunk-size 50 --nu 0.3: the replay takes the same options and replays the same trial (a
    candidate collapse, so the replay collapses too)."""
    table = _candidates(cli, OTHER_RUN, tmp_path / "p")
    trial = int(table["trial"][0])
    status = _replay_status(cli, ["three-body", "--r", "0.1", "--eta", "0.05", "--seed", "3", "--trial", str(trial),
                                  *NON_DEFAULT], tmp_path / "t")
    assert status == "collapsed"


def test_verification_csv_carries_the_replay_command(cli, tmp_path):
    """Each candidate row of verification.csv holds the exact command that replays it; running it replays the
    collapse."""
    table = _candidates(cli, OTHER_RUN, tmp_path / "p")
    columns = [name for name in table if re.search("command|replay", name)]
    assert columns, f"no replay command column in verification.csv: {list(table)}"
    command = shlex.split(str(table[columns[0]][0]))
    assert command[:2] == ["collapse", "three-body"], command
    for option, value in (("--seed", "3"), ("--trial", str(int(table["trial"][0]))), ("--chunk-size", "50"),
                          ("--nu", "0.3")):
        assert option in command, f"{option} missing from {command}"
        assert float(command[command.index(option) + 1]) == float(value), (option, command)
    assert _replay_status(cli, command[1:], tmp_path / "t") == "collapsed"


def test_replay_that_cannot_match_is_refused(cli):
    """No probability run has a trial number at or beyond its trial cap (1e15): such a replay is refused."""
    code, _, err = cli(["three-body", "--seed", "3", "--trial", str(10**15)])
    assert_one_line_error(code, err, 2, "--trial")


# -------------------------------------------------------------------------------------------- exit codes --
@pytest.mark.parametrize("argv", [
    ["three-body", "--digits", "float64", "--gap", "1e-16", "--max-collisions", "100000"],
    ["three-body", "--digits", "30", "--gap", "0", "--max-collisions", "100000"],
], ids=["float64-gap-1e-16", "mpmath30-no-criterion"])
def test_three_body_precision_lost_exits_1(argv, cli, tmp_path):
    code, _, err = cli([*argv, "-q", "--out", str(tmp_path / "o")])
    meta = io.read_json(tmp_path / "o" / "metadata.json")
    assert meta["status"] == "precision_lost", meta["status"]
    assert code == 1, f"precision_lost must exit 1, got {code}"
    assert "Traceback" not in err


@pytest.mark.parametrize("command", OUT_COMMANDS)
def test_exit_code_follows_the_status(command, tmp_path_factory):
    """The one exit-code policy: the status in metadata.json decides the exit code, in every command."""
    code, out = reference_run(tmp_path_factory, cheap(command))
    status = io.read_json(out / "metadata.json")["status"]
    assert status in EXIT_OF_STATUS, f"unknown status {status!r}"
    assert code == EXIT_OF_STATUS[status], f"status {status} exited {code}"
    assert status != "complete", "status 'complete' is now 'completed' everywhere"


@pytest.mark.jit
def test_many_body_precision_lost_exits_1(cli, tmp_path):
    """A gap criterion float64 cannot resolve in a many-body run: refused up front (exit 2), or a run whose exit
    code follows its status (1 for precision_lost)."""
    code, _, err = cli(["many-body", "--n", "16", "--gap", "1e-17", "--max-collisions", "20000", "-q",
                        "--out", str(tmp_path / "o")])
    if code == 2:
        assert_one_line_error(code, err, 2, "--gap")
        return
    status = io.read_json(tmp_path / "o" / "metadata.json")["status"]
    assert code == EXIT_OF_STATUS[status], f"{status} exited {code}: {err!r}"


# --------------------------------------------------------------------------------------- small many-body --
@pytest.mark.jit
@pytest.mark.parametrize("n", representatives([2, 3, 8, 16, 64, 128], [2, 16]))
def test_many_body_small_gas_with_the_defaults(n, cli, tmp_path):
    """Default settings, a small cap: the run works, or the size is refused up front (exit 2, one line saying
    why); never a 'runaway' failure.

    "Works" means the run reaches an outcome of its own physics with the exit code of that status. (The first
    version of this test asked for exit 0. That was wrong: at the defaults (r = 0.7, eta = 0.3) every gas of
    3..64 disks measured freezes within ~250 collisions per disk, its energy falling by ~1e31, and float64 then
    loses the contacts, so the honest status is precision_lost, exit 1. Whether it happens depends on r, eta
    and the seed, so it cannot be refused up front.)"""
    code, _, err = cli(["many-body", "--n", str(n), "--max-collisions", "20000", "-q", "--out", str(tmp_path / "o")])
    assert "runaway" not in err, err
    if code == 2:
        line = assert_one_line_error(code, err, 2, "--n")
        assert len(line) > len("collapse: error: invalid value for --n: 2") + 10, f"no reason given: {line}"
        assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
        return
    meta = io.read_json(tmp_path / "o" / "metadata.json")
    assert "runaway" not in meta["message"] and meta["status"] != "max_events", meta["message"]
    assert meta["status"] in ("collapsed", "max_collisions", "precision_lost"), meta["status"]
    assert code == EXIT_OF_STATUS[meta["status"]], f"{meta['status']} exited {code}: {err!r}"


# ---------------------------------------------------------------------------------------- absurd scenes --
#: Seconds a 100-collision run of an absurd scene may take, start-up included (a loaded machine: ~20 s).
ABSURD_BOUND = 120

def _no_numpy_warning(err):
    assert "RuntimeWarning" not in err and "overflow" not in err.lower(), err


def _absurd_outcome(code, err, out):
    """exit 2 with one line stating the limit, or a run ending precision_lost (exit 1); never a verdict."""
    _no_numpy_warning(err)
    if code == 2:
        line = assert_one_line_error(code, err, 2)
        assert re.search(r"\d", line.split(":", 2)[-1]), f"no limit stated: {line}"
        return
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "precision_lost", f"a physical verdict for an absurd scene: {meta['status']}"
    assert code == 1


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_three_body_scene_with_velocities_1e300(fmt, cli, tmp_path):
    """Disks 0 and 1, 2 heading at each other at 1e300: not 'flew_apart'."""
    path = tmp_path / f"s.{fmt}"
    if fmt == "csv":
        path.write_text("x,y,vx,vy\n0,0,0,0\n3,0,-1e300,0\n-3,0,1e300,0\n")
    else:
        path.write_text('{"x": [[0, 0], [3, 0], [-3, 0]], "v": [[0, 0], [-1e300, 0], [1e300, 0]]}')
    out = tmp_path / "out"
    with warnings.catch_warnings(record=True) as caught:  # in-process, a numpy warning is not on stderr
        warnings.simplefilter("always")
        code, _, err = cli(["three-body", "--scene", str(path), "-q", "--out", str(out)])
    numpy_warnings = [f"{w.category.__name__}: {w.message}" for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not numpy_warnings, numpy_warnings
    _absurd_outcome(code, err, out)


@pytest.fixture(scope="module")
def saved_state(tmp_path_factory):
    code, folder = reference_run(tmp_path_factory, cheap("many-body"))
    assert code == 0
    return folder


def _state_copy(saved_state, folder, edit=None, text=None):
    folder.mkdir()
    (folder / "metadata.json").write_bytes((saved_state / "metadata.json").read_bytes())
    if text is None:
        text = (saved_state / "state.csv").read_text()
        if edit is not None:
            text = edit(text)
    path = folder / "state.csv"
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


def _fast_pair(text):
    """Two disks of the state heading at each other at 1e300 (the first two rows' vx set to +-1e300)."""
    lines = text.splitlines()
    header = lines[0].split(",")
    col = header.index("vx")
    for k, value in ((1, "1e300"), (2, "-1e300")):
        cells = lines[k].split(",")
        cells[col] = value
        lines[k] = ",".join(cells)
    return "\n".join(lines) + "\n"


@pytest.mark.slow  # hangs today: the 120 s bound is the whole cost
@pytest.mark.jit
def test_many_body_state_with_velocities_1e300(saved_state, tmp_path):
    """In a subprocess with a time bound: today this run does not end (it was seen stuck for 20 minutes with
    --max-collisions 100), which an in-process test could not survive."""
    path = _state_copy(saved_state, tmp_path / "in", _fast_pair)
    out = tmp_path / "out"
    env = subprocess_env()
    env.pop("NUMBA_DISABLE_JIT", None)
    try:
        run = subprocess.run([str(COLLAPSE), "many-body", "--state", str(path), "--max-collisions", "100", "-q",
                              "--out", str(out)], capture_output=True, text=True, timeout=ABSURD_BOUND, env=env)
    except subprocess.TimeoutExpired:
        pytest.fail(f"many-body with 1e300 velocities did not end within {ABSURD_BOUND} s (100 collisions)")
    _absurd_outcome(run.returncode, run.stderr, out)


# ---------------------------------------------------------------------------------- collapse-line stats --
def _line_keys(mapping):
    return {k: v for k, v in mapping.items() if re.search("straight|bend", k)}


def _unreported(value):
    return value is None or (isinstance(value, float) and math.isnan(value)) or value == "nan"


@pytest.mark.jit
def test_no_collapse_line_statistics_without_a_collapse(cli, tmp_path):
    """r = 1, eta = 1 (elastic, smooth) never collapses: summary.json and metadata.json report no straightness or
    bend of a 'collapse line', unless labelled as statistics of the last collisions; the same on stderr."""
    out = tmp_path / "out"
    code, _, err = cli(["many-body", "--n", "16", "--r", "1", "--eta", "1", "--max-collisions", "500",
                        "--out", str(out)])
    assert code == 0, err
    summary = io.read_json(out / "summary.json")
    assert summary["status"] != "collapsed"
    meta = io.read_json(out / "metadata.json")
    for where, mapping in (("summary.json", summary), ("metadata.json summary", meta.get("summary") or {})):
        for key, value in _line_keys(mapping).items():
            assert "last" in key or _unreported(value), f"{where}: {key} = {value} for a run that did not collapse"
    for line in err.splitlines():
        if re.search("straight|bend", line):
            assert "last" in line.lower(), f"stderr reports a collapse line: {line.strip()}"


def test_replay_command_of_core_trials_replays_the_candidate(cli, tmp_path):
    """collapsecli.core.trials.replay_command (what verification.csv is to carry): for a candidate of a run with
    non-default --chunk-size and --nu, the line names every stream option and replays the collapse."""
    from collapsecli.core import trials
    from collapsecli.core.params import CollisionParams

    table = _candidates(cli, OTHER_RUN, tmp_path / "p")
    trial = int(table["trial"][0])
    line = trials.replay_command(3, trial, CollisionParams(0.1, 0.05, 1.5), nu=0.3, chunk_size=50)
    command = shlex.split(line)
    assert command[:2] == ["collapse", "three-body"], command
    for option, value in (("--seed", 3), ("--trial", trial), ("--chunk-size", 50), ("--nu", 0.3), ("--r", 0.1),
                          ("--eta", 0.05), ("--I", 1.5)):
        assert float(command[command.index(option) + 1]) == float(value), (option, command)
    assert _replay_status(cli, command[1:], tmp_path / "t") == "collapsed"
    # the same trial replayed with the default chunking draws another initial condition: the options matter
    other = ["three-body", "--r", "0.1", "--eta", "0.05", "--seed", "3", "--trial", str(trial)]
    code, _, err = cli([*other, "-q", "--out", str(tmp_path / "d")])
    assert code in (0, 1), err
    assert io.read_json(tmp_path / "d" / "metadata.json")["parameters"]["scene"] != \
        io.read_json(tmp_path / "t" / "metadata.json")["parameters"]["scene"]


@pytest.mark.parametrize("argv,option", [
    (["three-body", "--chunk-size", "50"], "--chunk-size"),
    (["three-body", "--nu", "0.3"], "--nu"),
    (["three-body", "--theta", "60", "--nu", "0.3"], "--nu"),
    (["three-body", "--seed", "1", "--trial", "-1"], "--trial"),
    (["three-body", "--seed", "1", "--chunk-size", "0"], "--chunk-size"),
    (["three-body", "--seed", "1", "--nu", "0.7"], "--nu"),
], ids=lambda a: " ".join(a) if isinstance(a, list) else a)
def test_replay_options_outside_a_replay_or_their_range_are_refused(argv, option, cli):
    code, _, err = cli([*argv, "-q"])
    assert_one_line_error(code, err, 2, option)
