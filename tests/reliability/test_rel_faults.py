"""Faults: signals during long runs, dask workers that die, schedulers that cannot be reached.

- probability: SIGINT (twice, as an impatient user does) and SIGTERM mid-run: exit 130, the finished chunks are
  in the checkpoint, metadata.json says 'interrupted', every file present is complete, and ``--resume`` (also a
  second interruption and a second resume) ends with exactly the counts of an uninterrupted run.
- region: Ctrl-C mid-sweep keeps exactly the computed points.
- many-body: SIGINT/SIGTERM mid-run: exit 130, state.csv, checkpoint.npz and metadata.json ('interrupted') on
  disk, and ``--resume`` continues bit for bit (state.csv and events.csv equal those of an uninterrupted run).
  SIGTERM works through collapsecli.cli.app.main, which turns it into the same KeyboardInterrupt as Ctrl-C for
  every command.
- dask (slow): a worker killed mid-sweep, the sweep still completes with the same counts.
- Slow set (``-m slow``): the cases that wait on purpose (many-body's fixed 10 s scheduler timeout, a 6 s
  sleep before an outside SIGTERM), the triple Ctrl-C, the ensemble interrupt and the dask cluster.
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
    """Ctrl-C twice in a row (the second while the first is being handled): the second is held off, so the
    outputs are written in full; exit 130 with one line saying so (also with --quiet), no traceback, and
    --resume gives the uninterrupted counts. (Without the hold-off, the second KeyboardInterrupt could cut the
    import of a compiled module: 'internal error: ImportError: initialization failed' and an interpreter abort
    at exit, seen in 3 of 12 tries.)"""
    code, err, at_signal = _interrupt(tmp_path, [(signal.SIGINT, True, 0), (signal.SIGINT, True, 0.05)], workers=1)
    assert at_signal < 200, "the run finished before the signal; make LONG longer"
    assert_one_line_error(code, err, 130, "interrupted (SIGINT")
    _assert_complete_files(tmp_path)
    meta = tmp_path / "metadata.json"
    assert io.read_json(meta)["status"] == "interrupted"
    again = run_sub([*LONG, "--workers", "1", "--out", str(tmp_path), "--resume"], timeout=RUN_TIMEOUT, env=_env())
    assert again.returncode == 0, again.stderr
    assert _counts(tmp_path) == reference and io.read_json(meta)["status"] == "completed"


@pytest.mark.slow
def test_probability_triple_ctrl_c_aborts_at_once_and_resumes(reference, tmp_path):
    """A third Ctrl-C aborts without finishing the outputs: exit 130, no torn file (a hidden temporary file may
    remain), and --resume still ends with the uninterrupted counts."""
    code, err, _ = _interrupt(tmp_path, [(signal.SIGINT, True, 0)] + [(signal.SIGINT, True, 0.01)] * 2, workers=1)
    assert code == 130 and "Traceback" not in err, err
    for path in tmp_path.glob("*.csv"):
        text = path.read_text()
        assert text.endswith("\n") and len({len(r) for r in csv.reader(text.splitlines())}) == 1, path.name
    again = run_sub([*LONG, "--workers", "1", "--out", str(tmp_path), "--resume"], timeout=RUN_TIMEOUT, env=_env())
    assert again.returncode == 0, again.stderr
    assert _counts(tmp_path) == reference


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


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads the process's threads from /proc")
def test_probability_sigterm_while_the_workers_start(tmp_path):
    """SIGTERM as the local workers start (they are threads of the process since 0.3: SIGTERM comes the moment the
    process has its worker threads, before or during their first chunks): one line, exit 130, the files complete.
    (When the workers were processes, the worker being started by the forkserver was once left unregistered and
    printed a multiprocessing traceback; core.interrupts.deferred still guards that path of LocalBackend.)"""
    def threads(process) -> int:
        try:
            return len(list(Path(f"/proc/{process.pid}/task").iterdir()))
        except OSError:
            return 0

    with _started([*LONG, "--workers", "2", "--out", str(tmp_path)]) as process:
        _wait_for(lambda: threads(process) >= 3, process, poll=0.002)  # the main thread and two workers
        assert process.poll() is None, "the run ended before its workers started"
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert_one_line_error(process.returncode, err, 130, "interrupted (SIGTERM)")
    assert io.read_json(tmp_path / "metadata.json")["status"] == "interrupted"
    _assert_complete_files(tmp_path)


def test_region_interrupt_keeps_the_computed_points(cli, tmp_path, monkeypatch):
    """A real SIGINT in a `region` sweep once 3 chunks are done (raised from the progress observer, so the
    moment does not depend on the machine's load): exit 130, region.csv holds exactly the points computed, as
    the metadata says, and the run is marked interrupted."""
    from collapsecli.core import region as rg

    original = rg.collapse_region

    def interrupted_after_three_chunks(grid, observer=None, **kwargs):
        calls = []

        def watch(done, total):
            observer(done, total)
            calls.append(done)
            if len(calls) == 3:
                signal.raise_signal(signal.SIGINT)

        return original(grid, observer=watch, **kwargs)

    monkeypatch.setattr(rg, "collapse_region", interrupted_after_three_chunks)
    out = tmp_path / "out"
    code, _, err = cli(["region", "--eta", "-1:1:0.05", "--theta", "0:180:5", "--chunk", "64", "-q",
                        "--out", str(out)])
    assert_one_line_error(code, err, 130, "interrupted (SIGINT)")
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted"
    computed = meta["summary"]["computed"]
    table = io.read_csv(out / "region.csv")
    assert 3 * 64 <= computed < meta["summary"]["points"] == 41 * 37
    assert len(set(zip(table["eta"].tolist(), table["theta_deg"].tolist()))) == computed
    _assert_complete_files(out)


# ------------------------------------------------------------------------------------------------ many-body --
#: A single many-body run that does not end by itself within seconds (r close to 1 cools slowly).
MB_LONG = ["many-body", "--n", "1024", "--r", "0.9", "--eta", "0.3", "--seed", "2", "--max-collisions", "100000000",
           "--quiet"]


@pytest.mark.slow  # the in-process SIGTERM case below covers the same handler in the default run
def test_many_body_sigterm_from_outside_keeps_the_state(tmp_path):
    """SIGTERM (a batch system's stop) delivered to the process: exit 130, one line, state.csv, checkpoint and
    metadata.json ('interrupted') on disk, nothing torn."""
    out = tmp_path / "out"
    with _started([*MB_LONG, "--out", str(out)]) as process:
        time.sleep(6.0)  # start-up + numba cache load + placement, then collisions
        assert process.poll() is None, "the run ended before the signal; make MB_LONG longer"
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert_one_line_error(process.returncode, err, 130, "interrupted (SIGTERM)")
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted"
    assert len(io.read_csv(out / "state.csv")["x"]) == 1024
    _assert_complete_files(out)


def _signal_after(monkeypatch, how, chunks):
    """Make many-body's run raise the real signal ``how`` (through collapsecli.cli.app's handler, as from
    outside) once its observer has seen ``chunks`` chunks: the moment does not depend on the machine's load."""
    from collapsecli.core import many_body as mb

    original = mb.simulate

    def simulate(*args, observer=None, **kwargs):
        seen = []

        def watch(progress):
            if observer is not None:
                observer(progress)
            seen.append(1)
            if len(seen) == chunks:
                signal.raise_signal(how)

        return original(*args, observer=watch, **kwargs)

    monkeypatch.setattr(mb, "simulate", simulate)


MB_CAPPED = ["many-body", "--n", "256", "--r", "0.9", "--eta", "0.3", "--seed", "6", "--max-collisions", "40000",
             "-q"]


@pytest.fixture(scope="module")
def many_body_reference(tmp_path_factory):
    """The uninterrupted capped run."""
    from collapsecli.cli.app import main

    out = tmp_path_factory.mktemp("mbref")
    with pytest.raises(SystemExit) as exc:
        main([*MB_CAPPED, "--out", str(out)])
    assert exc.value.code == 0
    return out


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_many_body_interrupt_then_resume_is_bit_for_bit(how, many_body_reference, cli, tmp_path, monkeypatch):
    """Interrupted part-way, then `--resume`: state.csv and events.csv equal, byte for byte, those of the run
    that was never interrupted."""
    out = tmp_path / "out"
    with monkeypatch.context() as patch:
        _signal_after(patch, how, chunks=20)
        code, _, err = cli([*MB_CAPPED, "--out", str(out)])
    assert_one_line_error(code, err, 130, "interrupted")
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted" and 0 < meta["summary"]["collisions"] < 40000
    _assert_complete_files(out)
    code, _, err = cli(["many-body", "--resume", "--max-collisions", "40000", "-q", "--out", str(out)])
    assert code == 0, err
    for name in ("state.csv", "events.csv"):
        assert (out / name).read_bytes() == (many_body_reference / name).read_bytes(), name
    assert io.read_json(out / "metadata.json")["summary"]["collisions"] == 40000


def test_many_body_capped_run_resumed_equals_one_run(many_body_reference, cli, tmp_path):
    """N collisions, then --resume to 2N: the same as 2N in one go (issue 9: restarting gives the same result)."""
    out = tmp_path / "out"
    code, _, err = cli([*MB_CAPPED[:-3], "--max-collisions", "20000", "-q", "--out", str(out)])
    assert code == 0, err
    code, _, err = cli(["many-body", "--resume", "--max-collisions", "40000", "-q", "--out", str(out)])
    assert code == 0, err
    assert (out / "state.csv").read_bytes() == (many_body_reference / "state.csv").read_bytes()


def test_many_body_resume_refuses_what_it_cannot_continue(cli, tmp_path):
    code, _, err = cli(["many-body", "--resume", "-q", "--out", str(tmp_path / "empty")])
    assert_one_line_error(code, err, 2, "checkpoint")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.npz").write_bytes(b"not a checkpoint")
    code, _, err = cli(["many-body", "--resume", "-q", "--out", str(tmp_path / "bad")])
    assert_one_line_error(code, err, 2, "checkpoint.npz")


@pytest.mark.slow
def test_many_body_ensemble_interrupt_then_rerun_gives_the_same_counts(tmp_path):
    """Six runs on two local workers; Ctrl-C part-way: exit 130, the finished members in ensemble_runs.csv agree
    with the reference run, and running the command again gives the same counts."""
    args = ["many-body", "--n", "1024", "--r", "0.6,0.7,0.8", "--seeds", "2", "--seed", "1", "--workers", "2", "-q"]
    started = time.monotonic()
    ref = run_sub([*args, "--out", str(tmp_path / "ref")], timeout=600, env=_env())
    assert ref.returncode == 0, ref.stderr
    with _started([*args, "--out", str(tmp_path / "cut")]) as process:
        time.sleep(min(0.4 * (time.monotonic() - started), 30))
        assert process.poll() is None, "the ensemble ended before the signal"
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert process.returncode == 130, err
    assert io.read_json(tmp_path / "cut" / "metadata.json")["status"] == "interrupted"
    if (tmp_path / "cut" / "ensemble_runs.csv").exists():
        done = io.read_csv(tmp_path / "cut" / "ensemble_runs.csv")
        full = io.read_csv(tmp_path / "ref" / "ensemble_runs.csv")
        ref_rows = {(r, m): s for r, m, s in zip(full["r"].tolist(), full["member"].tolist(), full["status"])}
        for r, m, s in zip(done["r"].tolist(), done["member"].tolist(), done["status"]):
            assert ref_rows[(r, m)] == s
    again = run_sub([*args, "--out", str(tmp_path / "cut")], timeout=600, env=_env())
    assert again.returncode == 0, again.stderr
    a, b = io.read_csv(tmp_path / "ref" / "ensemble.csv"), io.read_csv(tmp_path / "cut" / "ensemble.csv")
    assert a["collapsed"].tolist() == b["collapsed"].tolist() and a["runs"].tolist() == b["runs"].tolist()


#: Wall-time cap (s) of each member of the interrupted ensemble.
MEMBER_WALL = 3.0


def test_many_body_serial_ensemble_stops_on_ctrl_c(tmp_path):
    """An ensemble on one worker (in this process), Ctrl-C while the second member runs: the ensemble stops
    (it does not go on with the next member), exit 130, metadata 'interrupted', the finished first member kept
    in ensemble_runs.csv and not counted with the interrupted one."""
    out = tmp_path / "out"
    # The signal must land inside member 1, i.e. between start-up + 1 and start-up + 2 member wall caps. Start-up
    # (interpreter, kernels from the cache, the first engine) is measured here, under the same load, on a run of
    # one collision: a fixed sleep failed whenever the machine was slow enough to still be in member 0.
    started = time.monotonic()
    probe = run_sub(["many-body", "--n", "1024", "--r", "0.95", "--max-collisions", "1", "-q"], timeout=RUN_TIMEOUT,
                    env=_env())
    start_up = time.monotonic() - started
    assert probe.returncode == 0, probe.stderr
    with _started(["many-body", "--n", "1024", "--r", "0.95", "--seeds", "3", "--workers", "1", "--max-wall",
                   str(MEMBER_WALL), "-q", "--out", str(out)]) as process:
        time.sleep(start_up + 1.5 * MEMBER_WALL)  # the middle of member 1
        assert process.poll() is None, "the ensemble ended before the signal"
        os.killpg(process.pid, signal.SIGINT)
        _, err = process.communicate(timeout=SIGNAL_TIMEOUT)
    assert_one_line_error(process.returncode, err, 130, "interrupted (SIGINT)")
    meta = io.read_json(out / "metadata.json")
    assert meta["status"] == "interrupted"
    members = io.read_csv(out / "ensemble_runs.csv")
    assert 1 <= len(members["member"]) < 3 and "interrupted" not in list(members["status"])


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


@pytest.mark.parametrize("command", ["probability", pytest.param("many-body", marks=pytest.mark.slow)])
def test_closed_port_fails_clearly_in_bounded_time(command):
    _unreachable(command, _closed_port())


# A scheduler address that accepts the TCP connection but never speaks dask (a silent listener): the dask
# handshake must be bounded too, not only the TCP connect. (many-body has no --connect-timeout; its default
# bound is 10 s, so that case is in the slow set.)
@pytest.mark.parametrize("command", ["probability", pytest.param("many-body", marks=pytest.mark.slow)])
def test_silent_listener_fails_clearly_in_bounded_time(command):
    with _fake_server(None) as port:
        _unreachable(command, port)


def test_non_dask_server_fails_clearly_in_bounded_time():
    with _fake_server(b"HTTP/1.0 200 OK\r\nContent-Length: 6\r\n\r\nhello\n") as port:
        _unreachable("probability", port)
