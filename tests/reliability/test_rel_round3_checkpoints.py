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
