"""Issue 16, classes 1, 2 and 14: the writing of outputs survives signals and a closed stderr, and follows the umask.

1. A signal (SIGINT or SIGTERM) after the computation, while the outputs are written: every file is written,
   metadata.json last with status 'interrupted', no hidden temporary file, exit 130 with one line naming the
   signal, the same one-line notice for SIGTERM as for SIGINT, and a second signal held off. Made deterministic
   in-process: ``os.replace`` (the call that puts every atomically written file in place) sends the signal to this
   process just before the first (and second) output file is moved into --out; the handler installed by
   ``collapsecli.cli.app.main`` then runs as it would for a signal from outside.
2. stderr a pipe whose reader is gone (closed before the run, or ``2>&1 | head -1``): the run finishes, writes all
   its files and exits as the run deserves (subprocesses).
14. Files (checkpoints included) and the --out folder follow the umask: 022 -> 0644 / 0755, 077 -> 0600 / 0700.
"""

from __future__ import annotations

import os
import signal
import subprocess

import pytest

from collapsecli import io
from conftest import COLLAPSE, COMMANDS, assert_one_line_error, leftovers, run_main, subprocess_env
from round2_helpers import (CHECKPOINTS, OUT_COMMANDS, cheap, kill_signal_name, reference_run, representatives,
                            signal_at_writes, visible_files)

#: Signals while writing are handled once (run_command + cli.signals): two commands by default, all under -m slow.
SIGNAL_COMMANDS = representatives(OUT_COMMANDS, ["three-body", "probability"])

SIGNALS = {"sigint": [signal.SIGINT], "sigterm": [signal.SIGTERM], "sigint-twice": [signal.SIGINT, signal.SIGINT],
           "sigterm-twice": [signal.SIGTERM, signal.SIGTERM]}


def _notices(err: str) -> list[str]:
    return [line for line in err.splitlines() if "received" in line and not line.startswith("collapse: error:")]


@pytest.mark.parametrize("pattern", representatives(list(SIGNALS), ["sigint", "sigterm-twice"]))
@pytest.mark.parametrize("command", SIGNAL_COMMANDS)
def test_signal_while_writing_keeps_every_output(command, pattern, capfd, tmp_path, tmp_path_factory, monkeypatch):
    """The signal arrives as the first output file is put in place (the second signal, if any, as the second
    file is): the outputs are all written, metadata.json last and 'interrupted', nothing hidden left, exit 130."""
    ref_code, ref = reference_run(tmp_path_factory, cheap(command))
    assert ref_code in (0, 1), f"reference run of {command} exited {ref_code}"
    out = tmp_path / "out"
    how = SIGNALS[pattern]
    with monkeypatch.context() as patch:
        replaced = signal_at_writes(patch, out, how)
        code, _, err = run_main([*cheap(command), "-q", "--out", str(out)], capfd)
    assert replaced, "no output file was written at all"
    lines = err.splitlines()
    name = kill_signal_name(how[0])
    errors = [line for line in lines if line.startswith("collapse: error:")]
    assert len(errors) == 1, f"expected one error line, got {err!r}"
    assert_one_line_error(code, errors[0], 130, "interrupted", name)
    # the notice is one line naming the signal: either a separate 'received' line or the error line itself
    notices = _notices(err) or errors
    assert len(notices) == 1 and name in notices[0], f"one notice naming {name} expected: {err!r}"
    assert len(lines) == len(set(notices + errors)), f"only the notice and the error line expected: {err!r}"
    assert leftovers(out) == [], f"hidden temporary files left: {leftovers(out)}"
    missing = visible_files(ref) - visible_files(out)
    assert not missing, f"outputs not written after the signal: {sorted(missing)}"
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted"
    stamp = (out / "metadata.json").stat().st_mtime_ns
    later = [p.name for p in out.iterdir() if p.is_file() and p.name not in CHECKPOINTS | {"metadata.json"}
             and p.stat().st_mtime_ns > stamp]
    assert not later, f"written after metadata.json: {later}"


@pytest.mark.parametrize("command", SIGNAL_COMMANDS)
def test_sigterm_notice_is_the_sigint_notice(command, capfd, tmp_path, monkeypatch):
    """SIGTERM prints the same one-line notice as SIGINT (the signal's name aside)."""
    seen = {}
    for how in (signal.SIGINT, signal.SIGTERM):
        out = tmp_path / kill_signal_name(how)
        with monkeypatch.context() as patch:
            signal_at_writes(patch, out, [how])
            _, _, err = run_main([*cheap(command), "-q", "--out", str(out)], capfd)
        seen[how] = _notices(err) or [line for line in err.splitlines() if line.startswith("collapse: error:")]
    assert len(seen[signal.SIGINT]) == 1 and len(seen[signal.SIGTERM]) == 1, f"one notice each expected: {seen}"
    assert seen[signal.SIGTERM][0].replace("SIGTERM", "SIGINT") == seen[signal.SIGINT][0], seen


# ------------------------------------------------------------------------------------------- closed stderr --
def _sub_env():
    env = subprocess_env()
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


@pytest.mark.jit
@pytest.mark.parametrize("command", representatives(list(COMMANDS), ["eigen", "probability"]))
def test_stderr_closed_before_the_run(command, cli, tmp_path, tmp_path_factory):
    """stderr is a pipe whose reader has gone before the run starts: every write to it fails (EPIPE). The run
    still finishes, writes every file (for eigen: its complete stdout data) and exits as the run deserves."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    out = tmp_path / "out"
    # (warmup has no --format: passing it made this case a usage error, which the first version did by mistake)
    fmt = ["--format", "csv"] if COMMANDS[command].get("format", True) else []
    argv = [*cheap(command), *fmt] + (["--out", str(out)] if COMMANDS[command]["out"] else [])
    try:
        run = subprocess.run([str(COLLAPSE), *argv], stdout=subprocess.PIPE, stderr=write_end, text=True,
                             timeout=300, env=_sub_env())
    finally:
        os.close(write_end)
    if COMMANDS[command]["out"]:
        ref_code, ref = reference_run(tmp_path_factory, cheap(command))
        assert run.returncode == ref_code, f"exit {run.returncode}, the same run with stderr open exits {ref_code}"
        missing = visible_files(ref) - (visible_files(out) if out.exists() else set())
        assert not missing, f"not written with stderr closed: {sorted(missing)}"
        assert io.read_json(out / "metadata.json")["status"] == io.read_json(ref / "metadata.json")["status"]
        assert leftovers(out) == []
    else:
        code, expected, _ = cli([*cheap(command), *fmt])
        assert run.returncode == code == 0
        assert run.stdout == expected


@pytest.mark.jit
@pytest.mark.parametrize("command", representatives(["three-body", "probability", "region"], ["probability"]))
def test_stderr_into_head_one(command, tmp_path, tmp_path_factory):
    """`collapse ... 2>&1 | head -1`: the reader takes one line and goes; the run still writes all its files and
    exits as it deserves (not 1 with no message)."""
    out = tmp_path / "out"
    process = subprocess.Popen([str(COLLAPSE), *cheap(command), "--out", str(out)], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, env=_sub_env(), start_new_session=True)
    try:
        process.stdout.readline()
        process.stdout.close()
        process.wait(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=30)
    ref_code, ref = reference_run(tmp_path_factory, cheap(command))
    assert process.returncode == ref_code, f"exit {process.returncode}, expected {ref_code}"
    missing = visible_files(ref) - (visible_files(out) if out.exists() else set())
    assert not missing, f"not written: {sorted(missing)}"
    assert leftovers(out) == []


# ------------------------------------------------------------------------------------------------- umask --
@pytest.mark.parametrize("mask", [0o022, 0o077], ids=["022", "077"])
@pytest.mark.parametrize("command", representatives(OUT_COMMANDS, ["three-body"]))
def test_outputs_follow_the_umask(command, mask, cli, tmp_path):
    out = tmp_path / "out"
    previous = os.umask(mask)
    try:
        code, _, err = cli([*cheap(command), "-q", "--out", str(out)])
    finally:
        os.umask(previous)
    assert code in (0, 1), err
    modes = {p.name: oct(p.stat().st_mode & 0o777) for p in out.iterdir() if p.is_file()}
    wrong = {name: m for name, m in modes.items() if m != oct(0o666 & ~mask)}
    assert not wrong, f"expected {oct(0o666 & ~mask)} under umask {oct(mask)}: {wrong}"
    assert out.stat().st_mode & 0o777 == 0o777 & ~mask, oct(out.stat().st_mode & 0o777)


@pytest.mark.jit
@pytest.mark.parametrize("mask", [pytest.param(0o022, id="022", marks=pytest.mark.slow), pytest.param(0o077, id="077")])
def test_probability_checkpoint_follows_the_umask_in_a_subprocess(mask, tmp_path):
    """The same through the console script, as a user's shell runs it (checkpoint.jsonl included)."""
    out = tmp_path / "out"
    run = subprocess.run([str(COLLAPSE), *cheap("probability"), "-q", "--out", str(out)], capture_output=True,
                         text=True, timeout=300, env=_sub_env(), preexec_fn=lambda: os.umask(mask))
    assert run.returncode == 0, run.stderr
    modes = {p.name: oct(p.stat().st_mode & 0o777) for p in out.iterdir() if p.is_file()}
    assert "checkpoint.jsonl" in modes
    assert set(modes.values()) == {oct(0o666 & ~mask)}, modes
