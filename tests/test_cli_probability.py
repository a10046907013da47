"""`collapse probability`: options, outputs, bad input, real signals and --resume (through the console script)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from collapsecli import io
from collapsecli.cli.app import main

COLLAPSE = Path(sys.executable).parent / "collapse"
RUN_TIMEOUT = 120

#: A sweep that runs ~1 s on one core in 200 chunks: long enough to be interrupted mid-way.
#: The interrupted sweep: 2 points x 100 chunks of LONG_CHUNK trials (~20-50 ms each on a worker), long enough that
#: a signal after the first chunks always lands mid-run, short enough to run five times.
LONG_TRIALS, LONG_CHUNK = 500_000, 5_000
LONG = ["--r", "0.1", "--eta", "0.05,0.5", "--trials", str(LONG_TRIALS), "--chunk-size", str(LONG_CHUNK), "--seed",
        "3", "--quiet"]
COUNTS = ("r", "eta", "trials", "collapses", "flew_apart", "max_collisions", "precision_lost", "mean_collisions")


def _env():
    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)  # the subprocess runs need compiled kernels
    return env


def _cli(args, capsys):
    with pytest.raises(SystemExit) as info:
        main(["probability", *args])
    out, err = capsys.readouterr()
    return info.value.code, out, err


def test_help_documents_the_recipe_and_options(capsys):
    code, out, _ = _cli(["--help"], capsys)
    assert code == 0
    text = " ".join(out.split())
    for needle in ("sqrt(3 pi / nu)", "variance 1/I", "centre-of-mass", "--trials", "--scheduler", "--resume",
                   "--verify", "START:STOP:STEP", "Wilson"):
        assert needle in text, needle


@pytest.mark.parametrize("args, option", [
    (["--r", "1.5"], "--r"), (["--r", "0:1:0"], "--r"), (["--r", "abc"], "--r"), (["--eta", "-2"], "--eta"),
    (["--eta", "nan"], "--eta"), (["--I", "0"], "--I"), (["--I", "brick"], "--I"), (["--trials", "0"], "--trials"),
    (["--trials", "1.5"], "--trials"), (["--trials", "inf"], "--trials"), (["--nu", "0.9"], "--nu"),
    (["--nu", "0"], "--nu"), (["--gap", "-1"], "--gap"), (["--gap", "1e-20"], "--gap"),
    (["--chunk-size", "0"], "--chunk-size"), (["--max-collisions", "0"], "--max-collisions"),
    (["--workers", "0"], "--workers"), (["--scheduler", "localhost"], "--scheduler"),
    (["--verify-max", "-1"], "--verify-max"), (["--verify", "--verify-gap", "1e-3"], "--verify-gap"),
    (["--resume"], "--resume"), (["--seed", "-1"], "--seed"), (["--verify-digits", "10"], "--verify-digits"),
    (["--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "0"], "--connect-timeout"),
    (["--connect-timeout", "-1"], "--connect-timeout"), (["--connect-timeout", "nan"], "--connect-timeout"),
    (["--max-collisions", "1e30"], "--max-collisions"), (["--max-collisions", "1000000001"], "--max-collisions"),
    (["--trials", "1e16"], "--trials"), (["--chunk-size", "2e9"], "--chunk-size"),
    (["--verify-max", "2e9"], "--verify-max"), (["--verify-max", "some"], "--verify-max"), (["--seed", str(2**63)], "--seed"),
])
def test_bad_input_is_one_line_exit_2(args, option, capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = _cli([*args, "--out", str(out)] if "--resume" not in args else args, capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert option in err
    assert not out.exists()  # nothing half-written left behind


def test_small_run_writes_consistent_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = _cli(["--r", "0.02,0.1", "--eta", "0.3,1", "--trials", "3000", "--chunk-size", "1000",
                              "--nu", "0.6", "--workers", "1", "--seed", "4", "--out", str(out), "--format", "csv",
                              "--verify-max", "1"], capsys)
    assert code == 0, err
    for name in ("probability.csv", "theta_hist.csv", "collisions_hist.csv", "fig4_probability.png",
                 "fig4_probability_verified.png", "fig5_theta.png", "metadata.json", "checkpoint.jsonl",
                 "verification.csv"):
        assert (out / name).exists(), name
    table = io.read_csv(out / "probability.csv")
    assert stdout == (out / "probability.csv").read_text()  # --format csv: the same table on stdout
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "completed" and meta["seed"] == 4 and meta["parameters"]["trials"] == 3000
    assert sorted(set(table["r"])) == meta["parameters"]["r"] and len(table["r"]) == 4
    assert np.all(table["trials"] == 3000)
    parts = table["collapses"] + table["flew_apart"] + table["max_collisions"] + table["precision_lost"]
    np.testing.assert_array_equal(parts, table["trials"])
    assert table["collapses"].sum() > 0
    assert np.all(table["p_low"] <= table["p"]) and np.all(table["p"] <= table["p_high"])
    theta = io.read_csv(out / "theta_hist.csv")
    hist = io.read_csv(out / "collisions_hist.csv")
    for r, eta, collapses, trials in zip(table["r"], table["eta"], table["collapses"], table["trials"]):
        here = (theta["r"] == r) & (theta["eta"] == eta)
        assert theta["collapses"][here].sum() == collapses and here.sum() == 12
        here = (hist["r"] == r) & (hist["eta"] == eta)
        assert hist["all"][here].sum() == trials and hist["collapsed"][here].sum() == collapses
    # one candidate verified per chunk (--verify-max 1): rows of verification.csv = checked, verdicts add up
    verdicts = io.read_csv(out / "verification.csv")
    assert len(verdicts["trial"]) == table["checked"].sum() <= 3 * 4
    np.testing.assert_array_equal(table["real"] + table["deep_transients"] + table["false_alarms"]
                                  + table["undecided"], table["checked"])
    assert all(str(cmd).startswith("collapse three-body ") and f"--trial {int(t)} " in str(cmd)
               for cmd, t in zip(verdicts["replay"], verdicts["trial"]))


def test_json_output_and_existing_checkpoint(tmp_path, capsys):
    args = ["--trials", "500", "--chunk-size", "250", "--workers", "1", "--out", str(tmp_path), "--verify-max", "1"]
    code, stdout, err = _cli([*args, "--format", "json"], capsys)
    assert code == 0, err
    records = json.loads(stdout)
    assert records[0]["trials"] == 500 and records[0]["r"] == 0.1
    code, _, err = _cli(args, capsys)  # the same folder again without --resume
    assert code == 2 and "--resume" in err and len(err.strip().splitlines()) == 1
    code, _, err = _cli([*args, "--resume"], capsys)
    assert code == 0, err


def test_a_tampered_checkpoint_is_refused_on_resume_and_left_as_it_was(tmp_path, capsys):
    args = ["--trials", "500", "--chunk-size", "250", "--workers", "1", "--quiet", "--out", str(tmp_path)]
    code, _, err = _cli(args, capsys)
    assert code == 0, err
    path = tmp_path / "checkpoint.jsonl"
    lines = path.read_text().splitlines()
    record = json.loads(lines[2])
    record["counts"][1] -= 300  # flew_apart negative: the published counts would no longer add up
    tampered = "\n".join([*lines[:2], json.dumps(record)]) + "\n"
    path.write_text(tampered)
    code, out, err = _cli([*args, "--resume"], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(path) in err and "line 3:" in err
    assert path.read_text() == tampered  # refused before anything was rewritten


def test_a_sweep_without_collapses_still_draws_its_figures(tmp_path, capsys):
    code, _, err = _cli(["--r", "0.9,1", "--eta", "0.9,1", "--trials", "200", "--workers", "1", "--out",
                         str(tmp_path)], capsys)
    assert code == 0, err
    assert io.read_csv(tmp_path / "probability.csv")["collapses"].sum() == 0
    assert (tmp_path / "fig4_probability.png").stat().st_size > 0 and (tmp_path / "fig5_theta.png").exists()


@pytest.mark.jit
def test_verify_writes_verdicts(tmp_path, capsys):
    # seed 1's first 2,000 trials of collapse 0.2.0's stream hold both verdicts (--stream disks2d/1 replays it)
    code, _, err = _cli(["--r", "0.1", "--eta", "0.05", "--trials", "2000", "--chunk-size", "50000", "--seed", "1",
                         "--stream", "disks2d/1", "--workers", "1", "--verify", "--verify-max", "6", "--out",
                         str(tmp_path)], capsys)
    assert code == 0, err
    assert json.loads((tmp_path / "metadata.json").read_text())["parameters"]["stream"] == "disks2d/1"
    table = io.read_csv(tmp_path / "probability.csv")
    verdicts = io.read_csv(tmp_path / "verification.csv")
    assert all(" --stream disks2d/1 " in line for line in verdicts["replay"])
    assert table["checked"][0] == len(verdicts["trial"]) >= 4
    assert table["real"][0] == verdicts["verdict"].count("real") >= 1
    assert table["false_alarms"][0] == verdicts["verdict"].count("false_alarm") >= 1
    assert table["p_verified"][0] < table["p"][0]
    assert (tmp_path / "fig4_probability_verified.png").exists()


def test_a_bad_stream_is_one_line_and_exit_2(capsys):
    code, _, err = _cli(["--trials", "10", "--stream", "disks2d/9"], capsys)
    assert code == 2 and err.strip().startswith("collapse: error:") and "--stream" in err
    assert len(err.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    run = subprocess.run([str(COLLAPSE), "probability", *LONG, "--workers", "1", "--out", str(out)],
                         capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())
    assert run.returncode == 0, run.stderr
    return _counts(out)


def _counts(out):
    table = io.read_csv(Path(out) / "probability.csv")
    return {name: table[name].tolist() for name in COUNTS}


def _descendants(pid):
    """Pids of every process below ``pid`` (Linux /proc)."""
    children = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _interrupt(out, how, workers):
    """Start a run, deliver ``how`` once a few chunks are on disk; return (exit code, chunk lines at the signal,
    stderr, pids of the run's helper processes at the signal)."""
    checkpoint = out / "checkpoint.jsonl"
    process = subprocess.Popen([str(COLLAPSE), "probability", *LONG, "--workers", str(workers), "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(),
                               start_new_session=True)
    try:
        deadline = time.monotonic() + RUN_TIMEOUT
        while process.poll() is None and time.monotonic() < deadline:
            if checkpoint.exists() and len(checkpoint.read_text().splitlines()) >= 4:
                break
            time.sleep(0.005)
        lines = len(checkpoint.read_text().splitlines()) - 1
        helpers = _descendants(process.pid)
        # Ctrl-C in a terminal reaches the whole process group (workers included); SIGTERM/SIGKILL the main process
        if how == signal.SIGINT:
            os.killpg(process.pid, how)
        else:
            process.send_signal(how)
        _, err = process.communicate(timeout=RUN_TIMEOUT)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode, lines, err, helpers


@pytest.mark.jit  # subprocess runs with compiled kernels; no point repeating them in the no-JIT pass
@pytest.mark.parametrize("how, workers", [(signal.SIGINT, 1), (signal.SIGINT, 2), (signal.SIGTERM, 2),
                                          (signal.SIGKILL, 2)], ids=["sigint-1", "sigint-2", "sigterm-2", "sigkill-2"])
def test_interrupted_run_resumes_to_the_same_counts(how, workers, reference, tmp_path):
    code, lines, err, helpers = _interrupt(tmp_path, how, workers)
    assert lines < 2 * LONG_TRIALS // LONG_CHUNK, "the run finished before the signal; make it longer"
    assert helpers == []  # local workers are threads of the run's process: no helper process to orphan ...
    deadline = time.monotonic() + 10  # ... (had there been any, they must be gone soon after)
    while any(Path(f"/proc/{pid}").exists() for pid in helpers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [pid for pid in helpers if Path(f"/proc/{pid}").exists()]
    if how == signal.SIGKILL:
        assert code == -signal.SIGKILL  # nothing could be written but the checkpoint
    else:
        assert code == 130, err
        meta = io.read_json(tmp_path / "metadata.json")
        assert meta["status"] == "interrupted" and "--resume" in meta["message"]
        partial = io.read_csv(tmp_path / "probability.csv")
        assert partial["trials"].sum() < 2 * LONG_TRIALS and not all(v == "true" for v in partial["complete"])
    finished = len((tmp_path / "checkpoint.jsonl").read_text().splitlines()) - 1
    assert finished >= lines
    again = subprocess.run([str(COLLAPSE), "probability", *LONG, "--workers", str(workers), "--out", str(tmp_path),
                            "--resume"], capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())
    assert again.returncode == 0, again.stderr
    assert _counts(tmp_path) == reference
    meta = io.read_json(tmp_path / "metadata.json")
    assert meta["status"] == "completed" and meta["trials_resumed"] == finished * LONG_CHUNK


@pytest.mark.slow
def test_paper_scale_run_is_the_same_on_one_and_two_workers(tmp_path):
    """`collapse probability --r 0.1 --eta 0.05 --trials 1e7`: identical counts on 1 and 2 workers, with a CI."""
    counts = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        run = subprocess.run([str(COLLAPSE), "probability", "--r", "0.1", "--eta", "0.05", "--trials", "1e7",
                              "--workers", str(workers), "--quiet", "--out", str(out)], capture_output=True,
                             text=True, timeout=600, env=_env())
        assert run.returncode == 0, run.stderr
        counts.append(_counts(out))
        table = io.read_csv(out / "probability.csv")
        assert table["trials"][0] == 10**7 and table["p_low"][0] < table["p"][0] < table["p_high"][0]
    assert counts[0] == counts[1]


def test_fig4_title_names_the_inertia():
    """The Fig. 4 titles carry the sweep's I (a 3D sweep's q), so a sphere figure is told from a disk figure."""
    from types import SimpleNamespace

    from collapsecli.plot.probability import _inertia_label

    assert _inertia_label([SimpleNamespace(I=0.4), SimpleNamespace(I=0.4)]) == "I = 0.4"
    assert _inertia_label([SimpleNamespace(I=1.5), SimpleNamespace(I=0.5)]) == "I = 0.5, 1.5"
    assert _inertia_label([]) == ""
