"""Issue 16, classes 10 (numbers and recursion), 11, 12, 13 and 16: the parsing of options and input files.

10. Extreme inputs (range steps and starts of 1e-99999999, huge counts, a 100000-deep JSON scene) give exit 2
    with one line (or a correct run), never 'internal error'.
11. One parser per kind of value: 1e5 notation for every count option, case ignored for every choice option,
    duplicates in list options collapsed in eigen, probability and region alike, the same seed bounds everywhere.
12. Messages name the option the user typed, never show 'PosixPath(', say when a file is a folder.
13. Options that cannot take effect are refused (exit 2) or warned about in exactly one line.
16. CSV input: a UTF-8 BOM accepted, a duplicated column and extra values on a row refused with one line naming
    the column or the line.
"""

from __future__ import annotations

import re

import pytest

from collapsecli import io
from conftest import assert_one_line_error
from round2_helpers import cheap, one_line_or_warning, reference_run, representatives, snapshot, snapshot_diff

# ------------------------------------------------------------------------------------- extreme numbers (10) --
#: List/range options of each command (a cheap context for the others).
RANGE_OPTIONS = [
    ("eigen", [], "--theta"), ("eigen", [], "--r"), ("eigen", [], "--eta"), ("eigen", [], "--I"),
    ("region", ["--eta", "0.5"], "--theta"), ("region", ["--theta", "60"], "--eta"),
    ("probability", ["--trials", "10", "--workers", "1"], "--r"),
    ("probability", ["--trials", "10", "--workers", "1"], "--eta"),
    ("many-body", ["--n", "16", "--max-collisions", "50", "--workers", "1"], "--r"),
]
EXTREME_RANGES = {"tiny-step": "0:1:1e-99999999", "tiny-start": "1e-99999999:1:0.5", "huge-stop": "0:1e99999999:1",
                  "huge-exponent-value": "1e99999999", "negative-tiny-step": "0:1:-1e-99999999"}


@pytest.mark.parametrize("kind", representatives(list(EXTREME_RANGES), ["tiny-step", "huge-exponent-value"]))
@pytest.mark.parametrize("command,context,option", RANGE_OPTIONS, ids=lambda x: x if isinstance(x, str) else None)
def test_extreme_range_is_exit_2_or_a_run(command, context, option, kind, cli, tmp_path):
    """A range at the limits of number parsing: exit 2 naming the option, or (a start that underflows to 0) a
    correct run; never 'internal error'."""
    value = EXTREME_RANGES[kind]
    code, _, err = cli([command, *context, option, value, "-q"])
    assert "internal error" not in err and "Traceback" not in err, err
    if code != 0:
        assert_one_line_error(code, err, 2, option)


def test_issue_theta_step_example(cli):
    code, _, err = cli(["region", "--eta", "0.5", "--theta", "0:120:1e-99999999", "-q"])
    assert_one_line_error(code, err, 2, "--theta")


HUGE = "1e99999"
COUNT_OPTIONS = [  # (command, cheap context, count option)
    ("three-body", [], "--max-collisions"),
    ("three-body", ["--seed", "1"], "--trial"),
    ("probability", ["--workers", "1"], "--trials"),
    ("probability", ["--trials", "20", "--workers", "1"], "--chunk-size"),
    ("probability", ["--trials", "20", "--workers", "1"], "--max-collisions"),
    ("probability", ["--trials", "20", "--workers", "1"], "--verify-max"),
    ("probability", ["--trials", "20"], "--workers"),
    ("many-body", ["--max-collisions", "50"], "--n"),
    ("many-body", ["--n", "16"], "--max-collisions"),
    ("many-body", ["--n", "16", "--max-collisions", "50"], "--events"),
    ("many-body", ["--n", "16", "--max-collisions", "50", "--r", "0.6,0.7"], "--seeds"),
    ("many-body", ["--n", "16", "--max-collisions", "50", "--r", "0.6,0.7"], "--workers"),
    ("region", ["--eta", "0.5", "--theta", "60"], "--scan"),
    ("region", ["--eta", "0.5", "--theta", "60"], "--chunk"),
]


@pytest.mark.parametrize("value", representatives([HUGE, "99999999999999999999999999999999", "1e300", "-1e300", "inf",
                                                    "nan"], [HUGE, "nan"]))
@pytest.mark.parametrize("command,context,option", COUNT_OPTIONS, ids=lambda x: x if isinstance(x, str) else None)
def test_huge_count_is_exit_2(command, context, option, value, cli):
    code, _, err = cli([command, *context, option, value, "-q"])
    assert_one_line_error(code, err, 2, option)


@pytest.mark.parametrize("command", ["three-body", "probability", "many-body", "tradeoff"])
@pytest.mark.parametrize("value", [HUGE, "99999999999999999999999999999999", "-1", "1.5", "nan"])
def test_bad_seed_is_exit_2(command, value, cli):
    code, _, err = cli([*cheap(command), "--seed", value, "-q"])
    assert_one_line_error(code, err, 2, "--seed")


@pytest.mark.parametrize("suffix", ["json", "csv-like-json"])
def test_deeply_nested_json_scene(suffix, cli, tmp_path):
    path = tmp_path / ("deep.json" if suffix == "json" else "deep.scene.json")
    path.write_text("[" * 100000 + "]" * 100000)
    code, _, err = cli(["three-body", "--scene", str(path), "-q"])
    assert_one_line_error(code, err, 2, str(path))


def test_deeply_nested_json_dict_scene(cli, tmp_path):
    path = tmp_path / "deep.json"
    path.write_text('{"x": ' * 50000 + "0" + "}" * 50000)
    code, _, err = cli(["three-body", "--scene", str(path), "-q"])
    assert_one_line_error(code, err, 2, str(path))


def test_deeply_nested_probability_checkpoint(cli, tmp_path):
    """A checkpoint whose header is a 100000-deep JSON list: --resume is refused in one line."""
    out = tmp_path / "out"
    code, _, err = cli([*cheap("probability"), "-q", "--out", str(out)])
    assert code == 0, err
    lines = (out / "checkpoint.jsonl").read_text().splitlines()
    (out / "checkpoint.jsonl").write_text("\n".join(["[" * 100000 + "]" * 100000, *lines[1:]]) + "\n")
    code, _, err = cli([*cheap("probability"), "--resume", "-q", "--out", str(out)])
    assert_one_line_error(code, err, 2, "checkpoint")


# ----------------------------------------------------------------------------------- parsing consistency (11) --
SCIENTIFIC_COUNTS = [  # (argv with a count in 1e notation, the same with the plain integer)
    (["three-body", "--max-collisions", "2e3"], ["three-body", "--max-collisions", "2000"]),
    (["three-body", "--seed", "2", "--trial", "1.59e2"], ["three-body", "--seed", "2", "--trial", "159"]),
    (["probability", "--trials", "2e1", "--workers", "1"], ["probability", "--trials", "20", "--workers", "1"]),
    (["probability", "--trials", "20", "--chunk-size", "1e1", "--workers", "1"],
     ["probability", "--trials", "20", "--chunk-size", "10", "--workers", "1"]),
    (["probability", "--trials", "20", "--max-collisions", "1e3", "--workers", "1"],
     ["probability", "--trials", "20", "--max-collisions", "1000", "--workers", "1"]),
    (["probability", "--trials", "20", "--verify-max", "1e1", "--workers", "1"],
     ["probability", "--trials", "20", "--verify-max", "10", "--workers", "1"]),
    (["probability", "--trials", "20", "--workers", "1e0"], ["probability", "--trials", "20", "--workers", "1"]),
    (["many-body", "--n", "1.6e1", "--max-collisions", "100"], ["many-body", "--n", "16", "--max-collisions", "100"]),
    (["many-body", "--n", "16", "--max-collisions", "1e2"], ["many-body", "--n", "16", "--max-collisions", "100"]),
    (["many-body", "--n", "16", "--max-collisions", "100", "--events", "2e2"],
     ["many-body", "--n", "16", "--max-collisions", "100", "--events", "200"]),
    (["many-body", "--n", "16", "--max-collisions", "100", "--seeds", "1e0"],
     ["many-body", "--n", "16", "--max-collisions", "100", "--seeds", "1"]),
    (["many-body", "--n", "16", "--max-collisions", "100", "--r", "0.6,0.7", "--workers", "1e0"],
     ["many-body", "--n", "16", "--max-collisions", "100", "--r", "0.6,0.7", "--workers", "1"]),
    (["region", "--eta", "0.5", "--theta", "60", "--scan", "2e2"],
     ["region", "--eta", "0.5", "--theta", "60", "--scan", "200"]),
    (["region", "--eta", "0.5", "--theta", "60", "--chunk", "6.4e1"],
     ["region", "--eta", "0.5", "--theta", "60", "--chunk", "64"]),
]


@pytest.mark.parametrize("scientific,plain", SCIENTIFIC_COUNTS,
                         ids=[" ".join(s[0:1] + [a for a in s if a.startswith("--")][-1:]) + f"#{k}"
                              for k, (s, _) in enumerate(SCIENTIFIC_COUNTS)])
def test_1e_notation_for_every_count(scientific, plain, cli):
    """A count in 1e notation is the same count: same exit code and the same data on stdout."""
    code_s, out_s, err_s = cli([*scientific, "--format", "csv", "-q"])
    code_p, out_p, err_p = cli([*plain, "--format", "csv", "-q"])
    assert code_p == 0, err_p
    assert code_s == 0, f"{' '.join(scientific)}: exit {code_s}: {err_s!r}"
    if scientific[0] != "many-body":  # many-body's csv may still carry wall times (class 15, tested apart)
        assert out_s == out_p


CHOICES = [  # (argv with a choice in odd case) -> must run like the lower-case spelling
    ["eigen", "--I", "Disk"], ["eigen", "--format", "CSV"], ["eigen", "--I", "PAPER"],
    ["region", "--eta", "0.5", "--theta", "60", "--I", "Sphere"], ["region", "--eta", "0.5", "--theta", "60",
                                                                   "--format", "Json"],
    ["three-body", "--I", "Ring"], ["three-body", "--format", "CSV"], ["three-body", "--digits", "FLOAT64"],
    ["three-body", "--digits", "Auto", "--gap", "1e-13"],
    ["probability", "--trials", "10", "--workers", "1", "--I", "Disk"],
    ["probability", "--trials", "10", "--workers", "1", "--format", "CSV"],
    ["many-body", "--n", "16", "--max-collisions", "50", "--placement", "LATTICE"],
    ["many-body", "--n", "16", "--max-collisions", "50", "--placement", "Random"],
    ["many-body", "--n", "16", "--max-collisions", "50", "--I", "Disk"],
    ["many-body", "--n", "16", "--max-collisions", "50", "--format", "CSV"],
    ["tradeoff", "--quick", "--charts", "REGION", "--budget", "1"],
    ["tradeoff", "--quick", "--charts", "region", "--budget", "1", "--format", "CSV"],
]


@pytest.mark.parametrize("argv", CHOICES, ids=lambda a: " ".join(a[:1] + a[-2:]))
def test_case_is_ignored_in_every_choice(argv, cli):
    code, _, err = cli([*argv, "-q"])
    assert code == 0, f"exit {code}: {err!r}"


DUPLICATES = [  # (with a duplicated value, without)
    (["eigen", "--r", "0.1,0.1", "--format", "csv"], ["eigen", "--r", "0.1", "--format", "csv"]),
    (["eigen", "--theta", "30,60,30", "--format", "csv"], ["eigen", "--theta", "30,60", "--format", "csv"]),
    (["probability", "--r", "0.1,0.1", "--trials", "10", "--workers", "1", "--format", "csv"],
     ["probability", "--r", "0.1", "--trials", "10", "--workers", "1", "--format", "csv"]),
    (["region", "--eta", "0.5,0.5", "--theta", "60", "--format", "csv"],
     ["region", "--eta", "0.5", "--theta", "60", "--format", "csv"]),
    (["region", "--eta", "0.5", "--theta", "60,60", "--format", "csv"],
     ["region", "--eta", "0.5", "--theta", "60", "--format", "csv"]),
    (["region", "--eta", "0.5", "--theta", "0:60:30,60", "--format", "csv"],
     ["region", "--eta", "0.5", "--theta", "0:60:30", "--format", "csv"]),
]


@pytest.mark.parametrize("duplicated,single", DUPLICATES, ids=lambda a: " ".join(a[:3]))
def test_duplicates_collapse_in_every_list_option(duplicated, single, cli):
    """One rule for eigen, probability and region: a value given twice is computed and reported once."""
    code_d, out_d, err_d = cli([*duplicated, "-q"])
    code_s, out_s, err_s = cli([*single, "-q"])
    assert code_s == 0, err_s
    if code_d != 0:
        pytest.fail(f"duplicates refused ({err_d.strip()}); eigen and probability collapse them")
    assert out_d == out_s, "a duplicated value is reported twice"


SEED_MAX = 2**63 - 1


@pytest.mark.parametrize("command", ["three-body", "probability", "many-body", "tradeoff"])
def test_the_same_seed_bounds_everywhere(command, cli):
    """0 <= seed <= 2^63 - 1 in every command: the largest is accepted, one more refused naming --seed."""
    extra = ["--trial", "0"] if command == "three-body" else []
    code, _, err = cli([*cheap(command), *extra, "--seed", str(SEED_MAX), "-q"])
    assert code in (0, 1), f"--seed 2^63-1 refused: {err!r}"
    code, _, err = cli([*cheap(command), *extra, "--seed", str(SEED_MAX + 1), "-q"])
    assert_one_line_error(code, err, 2, "--seed")
    code, _, err = cli([*cheap(command), *extra, "--seed", "-1", "-q"])
    assert_one_line_error(code, err, 2, "--seed")


# ------------------------------------------------------------------------------------------- messages (12) --
@pytest.mark.parametrize("argv", [
    ["probability", "--trials", "10", "--gap", "0"],
    ["probability", "--trials", "10", "--gap", "-1"],
    ["three-body", "--gap", "-1"],
    ["many-body", "--n", "16", "--gap", "0"],
    ["many-body", "--n", "16", "--gap", "-1"],
], ids=lambda a: " ".join(a))
def test_gap_errors_name_gap(argv, cli):
    code, _, err = cli([*argv, "-q"])
    line = assert_one_line_error(code, err, 2, "--gap")
    assert "--threshold" not in line, line


@pytest.mark.parametrize("value", ["1e-9", "0", "-0.1", "0.99"])
def test_many_body_nu_errors_name_nu(value, cli):
    code, _, err = cli(["many-body", "--n", "16", "--nu", value, "-q"])
    line = assert_one_line_error(code, err, 2, "--nu")
    assert not re.search(r"--n(?![a-z-])", line), f"names --n: {line}"


def _path_errors(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x\n")
    folder = tmp_path / "folder"
    folder.mkdir()
    return {
        "scene missing": ["three-body", "--scene", str(tmp_path / "nope.csv")],
        "scene folder": ["three-body", "--scene", str(folder)],
        "state missing": ["many-body", "--state", str(tmp_path / "nope.csv")],
        "state folder": ["many-body", "--state", str(folder)],
        "out under a file (region)": [*cheap("region"), "--out", str(a_file / "out")],
        "out under a file (three-body)": [*cheap("three-body"), "--out", str(a_file / "out")],
        "out under a file (probability)": [*cheap("probability"), "--out", str(a_file / "out")],
        "out under a file (many-body)": [*cheap("many-body"), "--out", str(a_file / "out")],
        "out under a file (tradeoff)": [*cheap("tradeoff"), "--out", str(a_file / "out")],
        "out is a file (probability)": [*cheap("probability"), "--out", str(a_file)],
        "resume nothing (many-body)": ["many-body", "--resume", "--out", str(tmp_path / "empty")],
    }


PATH_CASES = ["scene missing", "scene folder", "state missing", "state folder", "out under a file (region)",
              "out under a file (three-body)", "out under a file (probability)", "out under a file (many-body)",
              "out under a file (tradeoff)", "out is a file (probability)", "resume nothing (many-body)"]


@pytest.mark.parametrize("case", PATH_CASES)
def test_path_messages_show_the_path_not_its_repr(case, cli, tmp_path):
    argv = _path_errors(tmp_path)[case]
    code, _, err = cli([*argv, "-q"])
    assert code in (1, 2), err
    line = assert_one_line_error(code, err, code)
    assert "PosixPath(" not in line and "WindowsPath(" not in line, line


def test_state_folder_is_reported_as_a_folder(cli, tmp_path):
    code, _, err = cli(["many-body", "--state", str(tmp_path), "-q"])
    line = assert_one_line_error(code, err, 2, str(tmp_path))
    assert re.search("director|folder", line, re.I), line
    assert "no such file" not in line.lower(), line


def test_ensemble_resume_message(cli, tmp_path):
    """--resume with an ensemble (several --r): one sensible line, not 'invalid value for --resume: True'."""
    code, _, err = cli(["many-body", "--n", "16", "--r", "0.6,0.7", "--max-collisions", "50", "--resume", "-q",
                        "--out", str(tmp_path / "o")])
    line = assert_one_line_error(code, err, 2, "--resume")
    assert "True" not in line, line
    assert re.search("ensemble|single", line), line


# ---------------------------------------------------------------------------------- ignored options (13) --
def test_probability_resume_without_a_checkpoint(cli, tmp_path):
    code, _, err = cli([*cheap("probability"), "--resume", "--out", str(tmp_path / "empty")])
    one_line_or_warning(code, err, "--resume")


def test_many_body_resume_without_a_checkpoint(cli, tmp_path):
    code, _, err = cli([*cheap("many-body"), "--resume", "--out", str(tmp_path / "empty")])
    one_line_or_warning(code, err, "--resume")


@pytest.mark.parametrize("option,value,key", representatives([("--r", "0.5", "r"), ("--eta", "0.9", "eta"), ("--n", "32", "n"),
                                              ("--nu", "0.3", "nu"), ("--I", "disk", "I")], [("--r", "0.5", "r")]))
def test_many_body_run_options_under_resume(option, value, key, cli, tmp_path):
    """--r/--eta/--n/... come from the checkpoint under --resume: a different value is refused (folder unchanged),
    or warned about in one line and not recorded in metadata.json as if it had been used."""
    out = tmp_path / "out"
    code, _, err = cli([*cheap("many-body"), "-q", "--out", str(out)])
    assert code == 0, err
    before = snapshot(out)
    original = io.read_json(out / "metadata.json")["parameters"].get(key)
    code, _, err = cli(["many-body", "--resume", "--max-collisions", "200", option, value, "--out", str(out)])
    one_line_or_warning(code, err, option)
    if code == 2:
        assert not snapshot_diff(before, snapshot(out))
    else:
        recorded = io.read_json(out / "metadata.json")["parameters"].get(key)
        assert recorded == original, f"{key} recorded as {recorded!r}, the run used {original!r}"


@pytest.mark.parametrize("argv,option", [
    (["three-body", "--trial", "5"], "--trial"),
    (["three-body", "--theta", "60", "--trial", "5"], "--trial"),
    (["three-body", "--scene", "SCENE", "--off-mode", "0.5"], "--off-mode"),
    (["three-body", "--scene", "SCENE", "--spectator-gap", "0.5"], "--spectator-gap"),
    (["three-body", "--seed", "1", "--off-mode", "0.5"], "--off-mode"),
    (["three-body", "--seed", "1", "--spectator-gap", "0.5"], "--spectator-gap"),
    # verification is the default: its options have no effect with --no-verify
    (["probability", "--trials", "10", "--workers", "1", "--no-verify", "--verify-digits", "70"], "--verify-digits"),
    (["probability", "--trials", "10", "--workers", "1", "--no-verify", "--verify-gap", "1e-20"], "--verify-gap"),
], ids=lambda a: " ".join(a) if isinstance(a, list) else a)
def test_option_without_effect_is_refused_or_warned(argv, option, cli, tmp_path):
    scene = tmp_path / "s.csv"
    scene.write_text("x,y,vx,vy\n0,0,0,0\n3,0,-1,0\n-3,0,1,0\n")
    argv = [str(scene) if a == "SCENE" else a for a in argv]
    code, _, err = cli([*argv, "--out", str(tmp_path / "o")])
    one_line_or_warning(code, err, option)


# ------------------------------------------------------------------------------------------ CSV input (16) --
SCENE = "x,y,vx,vy\n0,0,0,0\n3,0,-1,0\n-3,0,1,0\n"


def test_three_body_scene_with_a_bom(cli, tmp_path):
    path = tmp_path / "s.csv"
    path.write_bytes(b"\xef\xbb\xbf" + SCENE.encode())
    code, _, err = cli(["three-body", "--scene", str(path), "-q", "--out", str(tmp_path / "o")])
    assert code == 0, err


def test_three_body_scene_with_a_duplicated_column(cli, tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("x,y,vx,vy,vx\n0,0,0,0,0\n3,0,-1,0,5\n-3,0,1,0,5\n")
    code, _, err = cli(["three-body", "--scene", str(path), "-q"])
    line = assert_one_line_error(code, err, 2, str(path), "vx")
    assert re.search("duplicat|twice|more than once", line, re.I), line


def test_three_body_scene_with_extra_values_on_a_row(cli, tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("x,y,vx,vy\n0,0,0,0\n3,0,-1,0,7\n-3,0,1,0\n")
    code, _, err = cli(["three-body", "--scene", str(path), "-q"])
    assert_one_line_error(code, err, 2, str(path), "line 3")


@pytest.fixture(scope="module")
def saved_state(tmp_path_factory):
    code, folder = reference_run(tmp_path_factory, cheap("many-body"))
    assert code == 0
    return folder


def _state(saved_state, folder, text):
    folder.mkdir()
    (folder / "metadata.json").write_bytes((saved_state / "metadata.json").read_bytes())
    path = folder / "state.csv"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def test_many_body_state_with_a_bom(saved_state, cli, tmp_path):
    path = _state(saved_state, tmp_path / "in", b"\xef\xbb\xbf" + (saved_state / "state.csv").read_bytes())
    code, _, err = cli(["many-body", "--state", str(path), "--max-collisions", "100", "-q",
                        "--out", str(tmp_path / "o")])
    assert code == 0, err


def test_many_body_state_with_a_duplicated_column(saved_state, cli, tmp_path):
    lines = (saved_state / "state.csv").read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("vx")
    text = "\n".join([",".join([*cells, cells[col]]) for cells in (line.split(",") for line in lines)]) + "\n"
    path = _state(saved_state, tmp_path / "in", text)
    code, _, err = cli(["many-body", "--state", str(path), "--max-collisions", "100", "-q"])
    line = assert_one_line_error(code, err, 2, "vx")
    assert re.search("duplicat|twice|more than once", line, re.I), line


def test_many_body_state_with_extra_values_on_a_row(saved_state, cli, tmp_path):
    lines = (saved_state / "state.csv").read_text().splitlines()
    lines[2] = lines[2] + ",7"
    path = _state(saved_state, tmp_path / "in", "\n".join(lines) + "\n")
    code, _, err = cli(["many-body", "--state", str(path), "--max-collisions", "100", "-q"])
    assert_one_line_error(code, err, 2, "line 3")
