"""Malformed input files: three-body scenes, many-body states and probability checkpoints.

Every bad file gives exit code 2 and one line naming the file and the problem; nothing is written to ``--out``.
A checkpoint that is merely torn (the last line cut by a kill) is not an error: resuming drops the torn line and
recomputes that chunk, and the counts equal those of an uninterrupted run.
"""

from __future__ import annotations

import json

import pytest

from collapsecli import io
from conftest import assert_one_line_error

GOOD_CSV = "x,y,vx,vy\n0,0,0,0\n3,0,-1,0\n-3,0,1,0\n"

SCENES = {  # name -> (file name, text, texts the error line must contain)
    "missing column": ("s.csv", "x,y,vx\n0,0,0\n3,0,-1\n-3,0,1\n", ["missing ['vy']"]),
    "two disks": ("s.csv", "x,y,vx,vy\n0,0,0,0\n3,0,-1,0\n", ["exactly 3 disks", "got 2"]),
    "four disks": ("s.csv", GOOD_CSV + "9,0,0,0\n", ["exactly 3 disks", "got 4"]),
    "overlap": ("s.csv", "x,y,vx,vy\n0,0,0,0\n1,0,-1,0\n-3,0,1,0\n", ["overlap"]),
    "touching inside round-off": ("s.csv", "x,y,vx,vy\n0,0,0,0\n1.9999999999,0,-1,0\n-3,0,1,0\n", ["overlap"]),
    "nan position": ("s.csv", "x,y,vx,vy\n0,0,0,0\nnan,0,-1,0\n-3,0,1,0\n", ["not a finite number"]),
    "inf velocity": ("s.csv", "x,y,vx,vy\n0,0,0,0\n3,0,-1,0\n-3,0,1,inf\n", ["not a finite number"]),
    "nan spin": ("s.csv", "x,y,vx,vy,w\n0,0,0,0,0\n3,0,-1,0,nan\n-3,0,1,0,0\n", ["finite"]),
    "text in a cell": ("s.csv", "x,y,vx,vy\n0,0,0,0\n3,0,-1,0\n-3,0,abc,0\n", ["line 4", "must be numbers"]),
    "empty file": ("s.csv", "", ["missing"]),
    "header only": ("s.csv", "x,y,vx,vy\n", ["exactly 3 disks", "got 0"]),
    "short row": ("s.csv", "x,y,vx,vy\n0,0,0,0\n3,0,-1\n-3,0,1,0\n", ["line 3"]),
    "json missing key": ("s.json", '{"x": [[0, 0], [3, 0], [-3, 0]]}', ["missing key 'v'"]),
    "json garbage": ("s.json", "not json{", ["invalid JSON"]),
    "json wrong count": ("s.json", '{"x": [[0, 0], [3, 0]], "v": [[0, 0], [1, 0]]}', ["exactly 3 disks"]),
    "json strings": ("s.json", '{"x": "abc", "v": [[0, 0], [1, 0], [2, 0]]}', ["s.json"]),
    "json null": ("s.json", '{"x": [[0, null], [3, 0], [-3, 0]], "v": [[0, 0], [1, 0], [2, 0]]}', ["s.json"]),
    "json number": ("s.json", "5", ["s.json"]),
    "json ragged": ("s.json", '{"x": [[0, 0, 0], [3, 0], [-3, 0]], "v": [[0, 0], [1, 0], [2, 0]]}', ["s.json"]),
    "binary": ("s.csv", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", ["s.csv"]),
}


@pytest.mark.parametrize("case", list(SCENES))
def test_bad_scene_file(case, cli, tmp_path):
    name, text, needles = SCENES[case]
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "out"
    code, stdout, err = cli(["three-body", "--scene", str(path), "--out", str(out)])
    assert_one_line_error(code, err, 2, str(path), *needles)
    assert stdout == "" and not out.exists()


def test_scene_that_is_a_folder_or_missing(cli, tmp_path):
    for path, needle in ((tmp_path, "Is a directory"), (tmp_path / "nope.csv", "No such file")):
        code, _, err = cli(["three-body", "--scene", str(path)])
        assert_one_line_error(code, err, 2, str(path), needle)


def test_good_scene_file_runs(cli, tmp_path):
    (tmp_path / "s.csv").write_text(GOOD_CSV)
    code, _, err = cli(["three-body", "--scene", str(tmp_path / "s.csv"), "-q", "--out", str(tmp_path / "o")])
    assert code == 0, err
    assert io.read_json(tmp_path / "o" / "metadata.json")["parameters"]["scene"]["kind"] == "file"


# ---------------------------------------------------------------------------------------------- many-body --
@pytest.fixture(scope="module")
def saved_state(tmp_path_factory):
    """A state.csv (+ metadata.json with box_side) written by a short many-body run."""
    from collapsecli.cli.app import main

    folder = tmp_path_factory.mktemp("state")
    try:
        main(["many-body", "--n", "16", "--max-collisions", "50", "--seed", "3", "-q", "--out", str(folder)])
    except SystemExit as exc:
        assert exc.code in (0, 1), exc.code  # a capped run may end 'max_collisions'
    return folder


def _state_rows(folder):
    lines = (folder / "state.csv").read_text().splitlines()
    return lines[0], lines[1:]


def _bad_states(folder):
    header, rows = _state_rows(folder)
    names = header.split(",")
    spin = names.index("omega")
    no_omega = "\n".join(",".join(v for k, v in enumerate(line.split(",")) if k != spin) for line in [header, *rows])
    # the columns after x, y, vx, vy, omega (the recorded box side) as the run wrote them
    tail = "".join("," + v for v in rows[0].split(",")[5:])
    return {  # name -> (text, beside the run's metadata.json?, needles)
        "missing omega": (no_omega, False, ["missing", "omega"]),
        "one disk": ("\n".join([header, rows[0]]), False, ["at least 2 disks"]),
        "header only": (header, False, ["at least 2 disks"]),
        "empty": ("", False, ["empty"]),
        "overlap": ("\n".join([header, rows[0], rows[0]] + rows[2:]), True, ["overlap"]),
        "nan": ("\n".join([header, "nan,1,0,0,0" + tail] + rows[1:]), True, ["non-finite"]),
        "inf velocity": ("\n".join([header, rows[0].split(",", 2)[0] + "," + rows[0].split(",", 2)[1]
                                    + ",inf,0,0" + tail] + rows[1:]), True, ["non-finite"]),
        "outside the box": ("\n".join([header, "1e9,1,0,0,0" + tail] + rows[1:]), True, ["box"]),
        "text": ("\n".join([header, "a,b,c,d,e" + tail] + rows[1:]), True, ["non-numeric"]),
    }


@pytest.mark.parametrize("case", ["missing omega", "one disk", "header only", "empty", "overlap", "nan",
                                  "inf velocity", "outside the box", "text"])
def test_bad_state_file(case, saved_state, cli, tmp_path):
    text, beside, needles = _bad_states(saved_state)[case]
    folder = tmp_path / "in"
    folder.mkdir()
    if beside:
        (folder / "metadata.json").write_text((saved_state / "metadata.json").read_text())
    (folder / "state.csv").write_text(text + "\n" if text else "")
    out = tmp_path / "out"
    code, stdout, err = cli(["many-body", "--state", str(folder / "state.csv"), "--max-collisions", "50",
                             "--out", str(out)])
    assert_one_line_error(code, err, 2, "state.csv", *needles)
    assert stdout == "" and not out.exists()


def test_state_with_wrong_count_for_its_metadata(saved_state, cli, tmp_path):
    header, rows = _state_rows(saved_state)
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "metadata.json").write_text((saved_state / "metadata.json").read_text())
    (folder / "state.csv").write_text("\n".join([header] + rows[:-1]) + "\n")
    code, _, err = cli(["many-body", "--state", str(folder / "state.csv"), "--max-collisions", "50", "-q"])
    assert_one_line_error(code, err, 2, "state.csv", "16")


def test_state_that_is_a_folder(saved_state, cli):
    code, _, err = cli(["many-body", "--state", str(saved_state), "--max-collisions", "50"])
    assert_one_line_error(code, err, 2, str(saved_state))


def test_saved_state_restarts(saved_state, cli, tmp_path):
    code, _, err = cli(["many-body", "--state", str(saved_state / "state.csv"), "--max-collisions", "50", "-q",
                        "--out", str(tmp_path / "o")])
    assert code in (0, 1) and "error" not in err.lower().replace("no error", ""), err
    meta = io.read_json(tmp_path / "o" / "metadata.json")
    assert meta["parameters"]["n"] == 16
    assert meta["box_side"] == pytest.approx(io.read_json(saved_state / "metadata.json")["box_side"], rel=0, abs=0)


# ------------------------------------------------------------------------------------ probability checkpoint --
PROB = ["probability", "--trials", "400", "--chunk-size", "100", "--workers", "1", "-q"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 400-trial run (4 chunks) and its probability.csv."""
    from collapsecli.cli.app import main

    folder = tmp_path_factory.mktemp("prob")
    with pytest.raises(SystemExit) as exc:
        main([*PROB, "--out", str(folder)])
    assert exc.value.code == 0
    return folder


def _copy(src, dst, edit=None):
    dst.mkdir()
    for name in ("checkpoint.jsonl",):
        lines = (src / name).read_text().splitlines(keepends=True)
        (dst / name).write_text("".join(edit(lines) if edit else lines))
    return dst


def _counts(folder):
    table = io.read_csv(folder / "probability.csv")
    return {k: table[k].tolist() for k in ("trials", "collapses", "flew_apart", "max_collisions", "precision_lost")}


def test_existing_checkpoint_without_resume_is_refused(finished, cli, tmp_path):
    folder = _copy(finished, tmp_path / "o")
    code, _, err = cli([*PROB, "--out", str(folder)])
    assert_one_line_error(code, err, 2, "checkpoint.jsonl", "--resume")


@pytest.mark.parametrize("edit, needles", [
    (lambda lines: ["garbage\n"] + lines[1:], ["not a collapse probability checkpoint"]),
    (lambda lines: [], ["checkpoint"]),
    (lambda lines: [lines[0].replace('"chunk_size":100', '"chunk_size":50')] + lines[1:], ["different settings"]),
], ids=["bad header", "empty", "other settings"])
def test_bad_checkpoint_on_resume(edit, needles, finished, cli, tmp_path):
    folder = _copy(finished, tmp_path / "o", edit)
    code, _, err = cli([*PROB, "--out", str(folder), "--resume"])
    assert_one_line_error(code, err, 2, "checkpoint.jsonl", *needles)
    assert sorted(p.name for p in folder.iterdir()) == ["checkpoint.jsonl"]


@pytest.mark.parametrize("edit", [
    lambda lines: lines[:-1] + [lines[-1][: len(lines[-1]) // 2]],  # last line torn by a kill
    lambda lines: lines + [lines[1]],  # a chunk recorded twice
    lambda lines: lines[:2],  # only the first chunk done
], ids=["torn last line", "duplicate chunk", "one chunk"])
def test_resume_from_a_damaged_or_partial_checkpoint_gives_the_same_counts(edit, finished, cli, tmp_path):
    folder = _copy(finished, tmp_path / "o", edit)
    code, _, err = cli([*PROB, "--out", str(folder), "--resume"])
    assert code == 0, err
    assert _counts(folder) == _counts(finished)
    assert io.read_json(folder / "metadata.json")["status"] == "completed"


def test_tampered_checkpoint_counts_are_refused(finished, cli, tmp_path):
    def edit(lines):
        lines = list(lines)
        record = json.loads(lines[2])
        record["counts"] = [-c if c > 50 else c for c in record["counts"]]
        lines[2] = json.dumps(record) + "\n"
        return lines

    folder = _copy(finished, tmp_path / "o", edit)
    code, _, err = cli([*PROB, "--out", str(folder), "--resume"])
    assert_one_line_error(code, err, 2, "checkpoint.jsonl")
