"""`collapse probability --scheduler tcp://HOST:PORT` on a real dask.distributed cluster on 127.0.0.1.

A scheduler and two workers run as subprocesses (`dask scheduler` / `dask worker`, ephemeral ports, no
dashboard, killed at the end whatever happens). The counts must equal the local run's, also when a worker is
killed mid-sweep; an unreachable scheduler must give a clear error within a bounded time.
"""

import contextlib
import json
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

distributed = pytest.importorskip("distributed")

BIN = Path(sys.executable).parent
DASK = BIN / "dask"
COLLAPSE = BIN / "collapse"
#: Bounded waits (s): cluster start-up, one CLI run, an unreachable scheduler's error.
START_TIMEOUT = 60
RUN_TIMEOUT = 120
UNREACHABLE_TIMEOUT = 30

#: The sweep run on both engines: 2 points x 20 chunks (each chunk ~0.1-0.3 s on one worker thread, so a worker
#: killed after the first chunks still has most of the sweep to lose).
SWEEP = ["--r", "0.1", "--eta", "0.05,1", "--trials", "1e6", "--chunk-size", "5e4", "--seed", "5", "--quiet"]
COUNTS = ("r", "eta", "trials", "collapses", "flew_apart", "max_collisions", "precision_lost", "mean_collisions")

pytestmark = pytest.mark.jit  # the sweep needs compiled kernels on the workers


def _env():
    env = dict(os.environ)
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


def _stop(process):
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dask")
    file = folder / "scheduler.json"
    processes = []
    log = open(folder / "cluster.log", "w")
    try:
        processes.append(subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(file)], stdout=log, stderr=subprocess.STDOUT, env=_env()))
        deadline = time.monotonic() + START_TIMEOUT
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert file.exists(), "the dask scheduler did not start"
        time.sleep(0.2)  # the file is written in one go, but be safe against a partial read
        address = json.loads(file.read_text())["address"]
        workers = [subprocess.Popen(
            [str(DASK), "worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--name", f"w{k}",
             "--host", "127.0.0.1"], stdout=log, stderr=subprocess.STDOUT, env=_env()) for k in range(2)]
        processes.extend(workers)
        with distributed.Client(address, timeout=START_TIMEOUT) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT)
        yield {"address": address, "workers": workers, "log": folder / "cluster.log"}
    finally:
        for process in reversed(processes):
            _stop(process)
        log.close()


@pytest.fixture(scope="module")
def local_counts(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    run = subprocess.run([str(COLLAPSE), "probability", *SWEEP, "--workers", "2", "--out", str(out)],
                         capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())
    assert run.returncode == 0, run.stderr
    return _counts(out)


def _counts(out):
    table = io.read_csv(Path(out) / "probability.csv")
    return {name: table[name].tolist() for name in COUNTS}


def test_sweep_on_dask_equals_the_local_run(cluster, local_counts, tmp_path):
    run = subprocess.run([str(COLLAPSE), "probability", *SWEEP, "--scheduler", cluster["address"],
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())
    assert run.returncode == 0, run.stderr
    assert _counts(tmp_path) == local_counts
    meta = io.read_json(tmp_path / "metadata.json")
    assert meta["status"] == "completed" and meta["backend"]["backend"] == "dask"
    assert meta["backend"]["scheduler"] == cluster["address"] and meta["backend"]["workers"] == 2


#: The 3D sweep (probability --dim 3, recipe three-spheres-cube): 1 point x 8 chunks, verified.
SWEEP3D = ["--dim", "3", "--r", "0.1", "--eta", "0.05", "--trials", "4e5", "--chunk-size", "5e4", "--seed", "5",
           "--quiet"]


def test_3d_sweep_on_dask_equals_the_local_run(cluster, tmp_path):
    """probability --dim 3: the dask back-end gives the counts and verdicts of two local workers."""
    local, remote = tmp_path / "local", tmp_path / "dask"
    for out, where in ((local, ["--workers", "2"]), (remote, ["--scheduler", cluster["address"]])):
        run = subprocess.run([str(COLLAPSE), "probability", *SWEEP3D, *where, "--out", str(out)],
                             capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())
        assert run.returncode == 0, run.stderr
    assert _counts(remote) == _counts(local)
    verdicts = [[io.read_csv(out / "probability.csv")[c].tolist() for c in ("real", "deep_transients",
                                                                             "false_alarms", "undecided")]
                for out in (local, remote)]
    assert verdicts[0] == verdicts[1]
    assert io.read_json(remote / "metadata.json")["parameters"]["recipe_name"] == "three-spheres-cube"


def test_killed_worker_mid_sweep_still_gives_the_same_counts(cluster, local_counts, tmp_path):
    """SIGKILL one of the two workers once chunks are coming in; the scheduler re-runs its lost chunks on the
    other worker, and the sweep ends with the counts of the local run."""
    victim = cluster["workers"][1]
    checkpoint = tmp_path / "checkpoint.jsonl"
    process = subprocess.Popen([str(COLLAPSE), "probability", *SWEEP, "--scheduler", cluster["address"],
                                "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=_env())
    try:
        deadline = time.monotonic() + RUN_TIMEOUT
        while time.monotonic() < deadline and process.poll() is None:
            if checkpoint.exists() and len(checkpoint.read_text().splitlines()) >= 3:  # header + 2 chunks
                break
            time.sleep(0.01)
        lines_at_kill = len(checkpoint.read_text().splitlines())
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        _, stderr = process.communicate(timeout=RUN_TIMEOUT)
    finally:
        _stop(process)
    assert lines_at_kill < 1 + 40, "the sweep had finished before the kill; make it longer"
    assert process.returncode == 0, stderr
    assert _counts(tmp_path) == local_counts


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_fails_clearly_in_bounded_time(tmp_path):
    started = time.monotonic()
    run = subprocess.run([str(COLLAPSE), "probability", "--trials", "100", "--scheduler",
                          f"tcp://127.0.0.1:{_closed_port()}", "--connect-timeout", "2"],
                         capture_output=True, text=True, timeout=UNREACHABLE_TIMEOUT, env=_env())
    elapsed = time.monotonic() - started
    assert run.returncode == 1
    assert "cannot reach the dask scheduler" in run.stderr and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    assert elapsed < 15


def _one_clear_line(run):
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr and "internal error" not in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr


def test_an_http_server_at_the_scheduler_address_fails_clearly_in_bounded_time():
    """Something that answers, but not as dask: one line, exit 1, within --connect-timeout (+ start-up)."""
    server = socket.create_server(("127.0.0.1", 0))

    def serve():
        with contextlib.suppress(OSError):
            while True:
                conn, _ = server.accept()
                conn.sendall(b"HTTP/1.0 200 OK\r\nContent-Length: 6\r\n\r\nhello\n")

    threading.Thread(target=serve, daemon=True).start()
    try:
        started = time.monotonic()
        run = subprocess.run([str(COLLAPSE), "probability", "--trials", "100", "--scheduler",
                              f"tcp://127.0.0.1:{server.getsockname()[1]}", "--connect-timeout", "2"],
                             capture_output=True, text=True, timeout=UNREACHABLE_TIMEOUT, env=_env())
        elapsed = time.monotonic() - started
    finally:
        server.close()
    _one_clear_line(run)
    assert "is not a dask scheduler" in run.stderr
    assert elapsed < 15


def test_a_worker_address_is_not_taken_for_a_scheduler(cluster):
    """A dask worker speaks the protocol but is not a scheduler: refused by the identity check, one line."""
    with distributed.Client(cluster["address"], timeout=START_TIMEOUT) as client:
        worker = sorted(client.scheduler_info()["workers"])[0]
    run = subprocess.run([str(COLLAPSE), "probability", "--trials", "100", "--scheduler", worker,
                          "--connect-timeout", "5"], capture_output=True, text=True, timeout=RUN_TIMEOUT, env=_env())
    _one_clear_line(run)
    assert "not a dask scheduler" in run.stderr and "'Worker'" in run.stderr
