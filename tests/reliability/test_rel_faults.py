"""Faults: signals during long runs, dask workers that die, schedulers that cannot be reached.

- probability: SIGINT (twice, as an impatient user does) and SIGTERM mid-run: exit 130, the finished chunks are
  in the checkpoint, metadata.json says 'interrupted', every file present is complete, and ``--resume`` (also a
  second interruption and a second resume) ends with exactly the counts of an uninterrupted run.
- many-body: SIGINT/SIGTERM mid-run: exit 130, state.csv and metadata.json ('interrupted') on disk, and the run
  restarts from the saved state. Exact continuation from state.csv is required by issue 9 and does not hold yet
  (xfail below).
- dask (slow): a worker killed mid-sweep, the sweep still completes with the same counts.
- Unreachable schedulers: a closed port, a port that accepts and stays silent, a port that answers something
  else than dask: one clear line, exit 1, within a bounded time.

Subprocesses run in their own session; every process a test starts is killed by pid at the end.
"""

from __future__ import annotations

import contextlib
import csv
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from collapsecli import io
from conftest import COLLAPSE, assert_one_line_error, leftovers, run_sub, subprocess_env

#: Bounded waits (s): one CLI run, a run's reaction to a signal, an unreachable scheduler's error.
RUN_TIMEOUT = 180
SIGNAL_TIMEOUT = 60
#: --connect-timeout given in the scheduler tests, and the bound on the whole command (start-up ~2 s + the
#: timeout + closing the client).
CONNECT_TIMEOUT = 3
UNREACHABLE_BOUND = 20

#: A probability sweep of 2 points x 100 chunks: ~2-5 s on one worker, long enough to be interrupted mid-way.
LONG = ["probability", "--r", "0.1,0.2", "--eta", "0.05", "--trials", "2e6", "--chunk-size", "2e4", "--seed", "11",
        "--quiet"]
COUNTS = ("r", "eta", "trials", "collapses", "flew_apart", "max_collisions", "precision_lost", "mean_collisions")

pytestmark = pytest.mark.jit  # subprocess runs with compiled kernels


def _env():
    env = subprocess_env()
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


def _counts(out):
    table = io.read_csv(Path(out) / "probability.csv")
    return {name: table[name].tolist() for name in COUNTS}


def _chunks(out) -> int:
    path = Path(out) / "checkpoint.jsonl"
    return len(path.read_text().splitlines()) - 1 if path.exists() else 0


@contextlib.contextmanager
def _started(argv):
    process = subprocess.Popen([str(COLLAPSE), *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=_env(), start_new_session=True)
    try:
        yield process
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)


def _wait_for(condition, process, timeout=RUN_TIMEOUT, poll=0.005):
    deadline = time.monotonic() + timeout
    while process.poll() is None and time.monotonic() < deadline and not condition():
        time.sleep(poll)


def _assert_complete_files(out):
    """No temporary files; every CSV complete (newline-terminated, same field count on every row)."""
    assert leftovers(out) == []
    for path in Path(out).glob("*.csv"):
        text = path.read_text()
        rows = list(csv.reader(text.splitlines()))
        assert text.endswith("\n") and all(len(r) == len(rows[0]) for r in rows), f"{path.name} is torn"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference")
    run = run_sub([*LONG, "--workers", "1", "--out", str(out)], timeout=RUN_TIMEOUT, env=_env())
    assert run.returncode == 0, run.stderr
    return _counts(out)


def _interrupt(out, signals, workers, after_chunks=3):
    """Start LONG, deliver each signal of ``signals`` (a list of (signal, to_group, delay)) once ``after_chunks``
    chunks are on disk; return (exit code, stderr, chunks at the first signal)."""
    with _started([*LONG, "--workers", str(workers), "--out", str(out)]) as process:
        _wait_for(lambda: _chunks(out) >= after_chunks, process)
        at_signal = _chunks(out)
        for how, group, delay in signals:
            time.sleep(delay)
            if process.poll() is None:
                (os.killpg if group else os.kill)(process.pid, how)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    return process.returncode, err, at_signal


def test_probability_double_ctrl_c_then_resume(reference, tmp_path):
    """Ctrl-C twice in a row (the second while the first is being handled): still exit 130 without a traceback,
    nothing torn, and --resume gives the uninterrupted counts."""
    code, err, at_signal = _interrupt(tmp_path, [(signal.SIGINT, True, 0), (signal.SIGINT, True, 0.05)], workers=1)
    assert at_signal < 200, "the run finished before the signal; make LONG longer"
    assert code == 130, err
    assert "Traceback" not in err and "internal error" not in err, err
    _assert_complete_files(tmp_path)
    meta = tmp_path / "metadata.json"
    if meta.exists():  # the second Ctrl-C may stop the writing of the outputs; then there is no metadata at all
        assert io.read_json(meta)["status"] == "interrupted"
    again = run_sub([*LONG, "--workers", "1", "--out", str(tmp_path), "--resume"], timeout=RUN_TIMEOUT, env=_env())
    assert again.returncode == 0, again.stderr
    assert _counts(tmp_path) == reference and io.read_json(meta)["status"] == "completed"


def test_probability_sigterm_twice_and_two_resumes(reference, tmp_path):
    """SIGTERM (as a batch system sends) on 2 workers, resume, SIGTERM again, resume again: same counts."""
    code, err, _ = _interrupt(tmp_path, [(signal.SIGTERM, False, 0)], workers=2)
    assert code == 130, err
    meta = io.read_json(tmp_path / "metadata.json")
    assert meta["status"] == "interrupted" and "--resume" in meta["message"]
    partial = io.read_csv(tmp_path / "probability.csv")
    assert partial["trials"].sum() < 4_000_000
    first = _chunks(tmp_path)
    with _started([*LONG, "--workers", "2", "--out", str(tmp_path), "--resume"]) as process:
        _wait_for(lambda: _chunks(tmp_path) >= first + 3, process)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert process.returncode in (0, 130), err
    again = run_sub([*LONG, "--workers", "2", "--out", str(tmp_path), "--resume"], timeout=RUN_TIMEOUT, env=_env())
    assert again.returncode == 0, again.stderr
    assert _counts(tmp_path) == reference
    _assert_complete_files(tmp_path)


# ------------------------------------------------------------------------------------------------ many-body --
#: A single many-body run that does not end by itself within seconds (r close to 1 cools slowly).
MB_LONG = ["many-body", "--n", "1024", "--r", "0.9", "--eta", "0.3", "--seed", "2", "--max-collisions", "100000000",
           "--quiet"]


@pytest.mark.parametrize("how", [
    signal.SIGINT,
    pytest.param(signal.SIGTERM, marks=pytest.mark.xfail(strict=True, reason=(
        "many-body installs no SIGTERM handler (probability and three-body turn SIGTERM into an interrupt): "
        "the process dies with -15 and leaves neither state.csv nor metadata.json"))),
], ids=["sigint", "sigterm"])
def test_many_body_interrupt_keeps_the_state(how, tmp_path):
    out = tmp_path / "out"
    with _started([*MB_LONG, "--out", str(out)]) as process:
        time.sleep(4.0)  # start-up + numba cache load + placement, then some collisions
        assert process.poll() is None, "the run ended before the signal; make MB_LONG longer"
        (os.killpg if how == signal.SIGINT else os.kill)(process.pid, how)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted"
    state = io.read_csv(out / "state.csv")
    assert len(state["x"]) == 1024 and meta["summary"]["collisions"] > 0
    _assert_complete_files(out)
    restart = run_sub(["many-body", "--state", str(out / "state.csv"), "--r", "0.9", "--eta", "0.3",
                       "--max-collisions", "1000", "-q", "--out", str(tmp_path / "again")], env=_env())
    assert restart.returncode in (0, 1) and "Traceback" not in restart.stderr, restart.stderr
    assert io.read_json(tmp_path / "again" / "metadata.json")["parameters"]["n"] == 1024


@pytest.mark.xfail(strict=True, reason="many-body: restarting from a saved state.csv does not continue the same "
                   "run: 20000 collisions + 20000 from the saved state end in a different state than 40000 "
                   "collisions in one go (positions differ by tens of radii); issue 9 asks that the restart "
                   "continue to the same result (the engine's full state, incl. the velocity scale and time "
                   "origin, would have to be saved)")
def test_many_body_restart_from_state_continues_the_same_run(tmp_path):
    base = ["many-body", "--n", "256", "--r", "0.9", "--seed", "4", "-q"]
    for name, extra in (("a", ["--max-collisions", "20000"]), ("c", ["--max-collisions", "40000"])):
        run = run_sub([*base, *extra, "--out", str(tmp_path / name)], env=_env())
        assert run.returncode == 0, run.stderr
    run = run_sub(["many-body", "--state", str(tmp_path / "a" / "state.csv"), "--r", "0.9", "-q",
                   "--max-collisions", "20000", "--out", str(tmp_path / "b")], env=_env())
    assert run.returncode == 0, run.stderr
    b, c = io.read_csv(tmp_path / "b" / "state.csv"), io.read_csv(tmp_path / "c" / "state.csv")
    for name in ("x", "y", "vx", "vy", "omega"):
        assert b[name].tolist() == pytest.approx(c[name].tolist(), rel=1e-9, abs=1e-9)


@pytest.mark.slow
def test_many_body_ensemble_interrupt_then_rerun_gives_the_same_counts(tmp_path):
    args = ["many-body", "--n", "1024", "--r", "0.6,0.7", "--seeds", "2", "--seed", "1", "--workers", "2", "-q"]
    ref = run_sub([*args, "--out", str(tmp_path / "ref")], timeout=600, env=_env())
    assert ref.returncode == 0, ref.stderr
    with _started([*args, "--out", str(tmp_path / "cut")]) as process:
        time.sleep(5.0)
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert process.returncode == 130, err
    assert io.read_json(tmp_path / "cut" / "metadata.json")["status"] == "interrupted"
    again = run_sub([*args, "--out", str(tmp_path / "cut")], timeout=600, env=_env())
    assert again.returncode == 0, again.stderr
    a, b = io.read_csv(tmp_path / "ref" / "ensemble.csv"), io.read_csv(tmp_path / "cut" / "ensemble.csv")
    assert a["collapsed"].tolist() == b["collapsed"].tolist() and a["runs"].tolist() == b["runs"].tolist()


# --------------------------------------------------------------------------------------------------- dask --
@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A dask scheduler and two single-threaded workers on 127.0.0.1 (subprocesses, killed by pid at the end)."""
    distributed = pytest.importorskip("distributed")
    import json

    dask = Path(sys.executable).with_name("dask")
    folder = tmp_path_factory.mktemp("dask")
    file = folder / "scheduler.json"
    processes = []
    log = open(folder / "cluster.log", "w")
    try:
        processes.append(subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                           "--no-dashboard", "--scheduler-file", str(file)], stdout=log,
                                          stderr=subprocess.STDOUT, env=_env()))
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        workers = [subprocess.Popen([str(dask), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                     "--host", "127.0.0.1", "--name", f"rel{k}"], stdout=log,
                                    stderr=subprocess.STDOUT, env=_env()) for k in range(2)]
        processes.extend(workers)
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        yield {"address": address, "workers": workers}
    finally:
        for process in reversed(processes):
            if process.poll() is None:
                process.kill()
            process.wait(timeout=30)
        log.close()


@pytest.mark.slow
def test_dask_worker_killed_mid_probability_sweep(cluster, reference, tmp_path):
    with _started([*LONG, "--scheduler", cluster["address"], "--out", str(tmp_path)]) as process:
        _wait_for(lambda: _chunks(tmp_path) >= 3, process)
        at_kill = _chunks(tmp_path)
        cluster["workers"][1].kill()
        _, err = process.communicate(timeout=RUN_TIMEOUT)
    assert at_kill < 200, "the sweep finished before the kill; make LONG longer"
    assert process.returncode == 0, err
    assert _counts(tmp_path) == reference


@pytest.mark.slow
def test_dask_worker_killed_mid_many_body_ensemble(cluster, tmp_path):
    """An ensemble on the cluster (plus one extra worker, since the probability test may have killed one);
    the extra worker is killed mid-ensemble and the counts equal those of a local run."""
    args = ["many-body", "--n", "1024", "--r", "0.6,0.7", "--seeds", "2", "--seed", "1", "-q"]
    ref = run_sub([*args, "--workers", "1", "--out", str(tmp_path / "ref")], timeout=600, env=_env())
    assert ref.returncode == 0, ref.stderr
    dask = Path(sys.executable).with_name("dask")
    extra = subprocess.Popen([str(dask), "worker", cluster["address"], "--nthreads", "1", "--no-nanny",
                              "--no-dashboard", "--host", "127.0.0.1"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=_env())
    try:
        time.sleep(5)
        with _started([*args, "--scheduler", cluster["address"], "--out", str(tmp_path / "dask")]) as process:
            time.sleep(4)
            extra.kill()
            _, err = process.communicate(timeout=600)
        assert process.returncode == 0, err
    finally:
        if extra.poll() is None:
            extra.kill()
        extra.wait(timeout=30)
    a, b = io.read_csv(tmp_path / "ref" / "ensemble.csv"), io.read_csv(tmp_path / "dask" / "ensemble.csv")
    assert a["collapsed"].tolist() == b["collapsed"].tolist() and a["runs"].tolist() == b["runs"].tolist()


# ------------------------------------------------------------------------------------ unreachable schedulers --
def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _fake_server(reply: bytes | None):
    """A TCP port that accepts connections and either stays silent (``reply=None``) or sends ``reply``: a
    scheduler address that is reachable but is not a dask scheduler."""
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.2)
    stop = threading.Event()
    accepted = []

    def serve():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            accepted.append(conn)
            if reply is not None:
                with contextlib.suppress(OSError):
                    conn.sendall(reply)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        stop.set()
        thread.join(timeout=5)
        for conn in accepted:
            conn.close()
        server.close()


SCHEDULER_COMMANDS = {
    "probability": ["probability", "--trials", "100", "--connect-timeout", str(CONNECT_TIMEOUT)],
    "many-body": ["many-body", "--n", "16", "--seeds", "2", "--max-collisions", "100", "-q"],
}


def _unreachable(command, port):
    started = time.monotonic()
    try:
        run = run_sub([*SCHEDULER_COMMANDS[command], "--scheduler", f"tcp://127.0.0.1:{port}"],
                      timeout=UNREACHABLE_BOUND * 2, env=_env())
    except subprocess.TimeoutExpired:
        pytest.fail(f"no answer after {UNREACHABLE_BOUND * 2} s")
    elapsed = time.monotonic() - started
    assert_one_line_error(run.returncode, run.stderr, 1, "scheduler")
    assert elapsed < UNREACHABLE_BOUND, f"took {elapsed:.1f} s"


@pytest.mark.parametrize("command", list(SCHEDULER_COMMANDS))
def test_closed_port_fails_clearly_in_bounded_time(command):
    _unreachable(command, _closed_port())


_SILENT = ("backend: a scheduler address that accepts the TCP connection but never speaks dask (a silent "
           "listener) makes the command hang: no error after 40 s, although --connect-timeout is 3 s "
           "(the timeout covers only the TCP connect, not the dask handshake)")


@pytest.mark.slow  # each case waits out the 2 x UNREACHABLE_BOUND subprocess timeout while the bug stands
@pytest.mark.parametrize("command", [
    pytest.param("probability", marks=pytest.mark.xfail(strict=True, reason=_SILENT)),
    pytest.param("many-body", marks=pytest.mark.xfail(strict=True, reason=_SILENT)),
])
def test_silent_listener_fails_clearly_in_bounded_time(command):
    with _fake_server(None) as port:
        _unreachable(command, port)


@pytest.mark.xfail(strict=True, reason="backend: a scheduler address answered by something else than dask (here "
                   "an HTTP reply) gives 'internal error: MemoryError: Unable to allocate 3.01 EiB' plus a "
                   "'Traceback' from distributed.Client.__del__ on stderr, instead of one clear line")
def test_non_dask_server_fails_clearly_in_bounded_time():
    with _fake_server(b"HTTP/1.0 200 OK\r\nContent-Length: 6\r\n\r\nhello\n") as port:
        _unreachable("probability", port)
