"""Round three, classes 9 and 12 (issue 26): damaged checkpoints are bad input; checkpoints are results.

Class 9: an empty, truncated or garbled ``checkpoint.npz`` / ``checkpoint.jsonl`` is bad input (exit 2, one line
naming the file), never an interruption (exit 130) or an internal error; an EOFError anywhere never reads as
Ctrl-C.
"""

from __future__ import annotations

import pytest

from conftest import assert_one_line_error, run_main
from round2_helpers import reference_run

MANY_BODY = ["many-body", "--n", "16", "--max-collisions", "100", "--no-verify"]
#: The resume of MANY_BODY: its physics comes from the checkpoint (typing --n again is refused).
RESUME_MANY_BODY = ["many-body", "--max-collisions", "200", "--no-verify", "--resume"]
PROBABILITY = ["probability", "--r", "0.1", "--eta", "0.05", "--trials", "200", "--chunk-size", "100",
               "--workers", "1", "--no-verify"]


def _damages(good: bytes) -> dict[str, bytes]:
    """Ways a checkpoint gets damaged: emptied, cut short (a copy that stopped), garbled in the middle (every bit
    of 64 bytes flipped, so the bytes surely change)."""
    middle = len(good) // 2
    flipped = bytes(b ^ 0xFF for b in good[middle:middle + 64])
    return {"empty": b"", "truncated": good[:middle], "one byte": good[:1],
            "garbled": good[:middle] + flipped + good[middle + 64:]}


def _damaged_copy(tmp_path, source, name: str, damage: bytes):
    folder = tmp_path / "damaged"
    folder.mkdir()
    for item in source.iterdir():
        if item.is_file():
            (folder / item.name).write_bytes(item.read_bytes())
    (folder / name).write_bytes(damage)
    return folder


@pytest.mark.parametrize("how", ["empty", "truncated", "one byte", "garbled"])
def test_a_damaged_many_body_checkpoint_is_bad_input(how, tmp_path, tmp_path_factory, capsys):
    code, ref = reference_run(tmp_path_factory, MANY_BODY)
    assert code == 0 and (ref / "checkpoint.npz").is_file()
    folder = _damaged_copy(tmp_path, ref, "checkpoint.npz", _damages((ref / "checkpoint.npz").read_bytes())[how])
    code, _, err = run_main([*RESUME_MANY_BODY, "--out", str(folder)], capsys)
    assert_one_line_error(code, err, 2, "checkpoint.npz")


@pytest.mark.parametrize("how", ["empty", "one byte", "garbled"])
def test_a_damaged_probability_checkpoint_is_bad_input(how, tmp_path, tmp_path_factory, capsys):
    code, ref = reference_run(tmp_path_factory, PROBABILITY)
    assert code == 0 and (ref / "checkpoint.jsonl").is_file()
    good = (ref / "checkpoint.jsonl").read_bytes()
    folder = _damaged_copy(tmp_path, ref, "checkpoint.jsonl", _damages(good)[how])
    code, _, err = run_main([*PROBABILITY, "--resume", "--out", str(folder)], capsys)
    assert_one_line_error(code, err, 2, "checkpoint.jsonl")


def test_an_eof_error_is_never_an_interruption(monkeypatch, capsys):
    """Whatever raises an EOFError (a library reading a short stream), the command does not exit 130 or say
    'interrupted': typer turns EOFError into click's Abort, which the app must tell apart from Ctrl-C."""
    from collapsecli.core import linear_recursion

    def short_read(*args, **kwargs):
        raise EOFError("No data left in file")

    monkeypatch.setattr(linear_recursion, "analyse_points", short_read)
    code, _, err = run_main(["eigen"], capsys)
    assert code == 1 and "interrupted" not in err, (code, err)
    assert err.startswith("collapse: error: internal error: EOFError") and len(err.splitlines()) == 1, err


# -- class 12: a checkpoint holds results: edits are refused, resumes never ignore a physics option ----------------
VERIFIED = ["probability", "--r", "0.1", "--eta", "0.05", "--trials", "3000", "--chunk-size", "1000",
            "--workers", "1", "--seed", "2"]


def _edited_probability_checkpoint(tmp_path, tmp_path_factory, edit) -> "Path":
    import json

    code, ref = reference_run(tmp_path_factory, VERIFIED)
    assert code == 0
    lines = (ref / "checkpoint.jsonl").read_text().splitlines()
    for k, line in enumerate(lines[1:], start=1):
        record = json.loads(line)
        if record["verifications"]:
            edit(record)
            lines[k] = json.dumps(record, separators=(",", ":"))
            break
    else:
        raise AssertionError("no verified candidate in the reference run")
    return _damaged_copy(tmp_path, ref, "checkpoint.jsonl", ("\n".join(lines) + "\n").encode())


def _flip_verdict(record):
    v = record["verifications"][0]
    v[1] = "false_alarm" if v[1] != "false_alarm" else "real"


def _turn_angle(record):
    record["verifications"][0][6] = record["verifications"][0][6] + 1.0


def _move_candidate(record):
    record["candidates"][0][1] = record["candidates"][0][1] + 0.5


@pytest.mark.parametrize("edit", [_flip_verdict, _turn_angle, _move_candidate], ids=lambda f: f.__name__)
def test_an_edited_probability_checkpoint_is_refused(edit, tmp_path, tmp_path_factory, capsys):
    folder = _edited_probability_checkpoint(tmp_path, tmp_path_factory, edit)
    code, _, err = run_main([*VERIFIED, "--resume", "--out", str(folder)], capsys)
    assert_one_line_error(code, err, 2, "checkpoint.jsonl")


def test_an_edited_many_body_checkpoint_is_refused(tmp_path, tmp_path_factory, capsys):
    import numpy as np

    code, ref = reference_run(tmp_path_factory, MANY_BODY)
    folder = _damaged_copy(tmp_path, ref, "checkpoint.npz", (ref / "checkpoint.npz").read_bytes())
    with np.load(folder / "checkpoint.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["series_t_tr"] = arrays["series_t_tr"] * 1.01  # a recorded result, re-saved as a valid archive
    np.savez(folder / "checkpoint.npz", **arrays)
    code, _, err = run_main([*RESUME_MANY_BODY, "--out", str(folder)], capsys)
    assert_one_line_error(code, err, 2, "checkpoint.npz", "edited")


@pytest.mark.parametrize("option", [["--tc", "1e-4"], ["--tc-tangential", "rough"], ["--r", "0.5"]])
def test_a_resume_refuses_a_physics_option(option, tmp_path, tmp_path_factory, capsys):
    code, ref = reference_run(tmp_path_factory, MANY_BODY)
    folder = _damaged_copy(tmp_path, ref, "checkpoint.npz", (ref / "checkpoint.npz").read_bytes())
    code, _, err = run_main([*RESUME_MANY_BODY, *option, "--out", str(folder)], capsys)
    assert_one_line_error(code, err, 2, option[0].lstrip("-"))


def test_a_mismatch_message_names_only_options_that_exist(tmp_path, tmp_path_factory, capsys):
    import re

    import typer

    from collapsecli.cli import app as cli_app

    code, ref = reference_run(tmp_path_factory, PROBABILITY)
    folder = _damaged_copy(tmp_path, ref, "checkpoint.jsonl", (ref / "checkpoint.jsonl").read_bytes())
    code, _, err = run_main([*PROBABILITY, "--seed", "9", "--resume", "--out", str(folder)], capsys)
    line = assert_one_line_error(code, err, 2, "checkpoint.jsonl")
    command = typer.main.get_command(cli_app.app).commands["probability"]
    options = {o for p in command.params for o in (*p.opts, *p.secondary_opts)}
    named = set(re.findall(r"--[a-z][a-z-]*", line)) - {"--out"}
    assert named and named <= options, named - options
    assert not re.search(r"\b(delete|remove)\b", line), line  # the checkpoint is good: it is another run's


def test_a_checkpoint_of_version_2_still_resumes(tmp_path, tmp_path_factory, capsys):
    """Lines without a digest (version 2, before 0.3) are read and get one when the ledger is rewritten."""
    import json

    code, ref = reference_run(tmp_path_factory, PROBABILITY)
    lines = (ref / "checkpoint.jsonl").read_text().splitlines()
    header = json.loads(lines[0])
    header["version"] = 2
    old = [json.dumps({k: v for k, v in json.loads(x).items() if k != "digest"}, separators=(",", ":"))
           for x in lines[1:]]
    folder = _damaged_copy(tmp_path, ref, "checkpoint.jsonl", ("\n".join([json.dumps(header), *old]) + "\n").encode())
    code, _, err = run_main([*PROBABILITY, "--resume", "-q", "--out", str(folder)], capsys)
    assert code == 0, err
    assert all("digest" in json.loads(x) for x in (folder / "checkpoint.jsonl").read_text().splitlines()[1:])
