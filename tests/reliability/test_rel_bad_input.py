"""Bad input, option by option, for every command: exit code 2, one stderr line naming the option and what is
allowed, no traceback, nothing on stdout, and nothing created in ``--out``.

Each case is ``(command, arguments, texts the error line must contain)``. The command's "cheap" options (see
conftest.COMMANDS) are put first, so a bad value that a command fails to reject gives a short run (and a failing
test) rather than an hour of computing. Cases that fail because of a bug in a file this suite's author does not
own are marked ``xfail(strict=True)`` with the exact defect; they turn into failures once fixed, so the mark can
be removed.
"""

from __future__ import annotations

import pytest

from conftest import AUDITED_ELSEWHERE, COMMANDS, assert_one_line_error

NAN, INF = "nan", "inf"


def _cases():
    c = []

    def add(cmd, args, *needles, xfail=None):
        c.append(pytest.param(cmd, list(args), needles, id=f"{cmd} {' '.join(args)}",
                              marks=[pytest.mark.xfail(strict=True, reason=xfail)] if xfail else []))

    # ---- shared physics parameters: r, eta, I on every command that takes them -------------------------------
    for cmd in ("eigen", "three-body", "probability", "many-body"):
        for v in ("-0.1", "1.5", NAN, INF, "-inf"):
            add(cmd, ["--r", v], "--r", "0 <= r <= 1" if v[0] != "n" and "inf" not in v else "finite")
        for v in ("-1.5", "2", NAN, INF):
            add(cmd, ["--eta", v], "--eta", "-1 <= eta <= 1" if v not in (NAN, INF) else "finite")
        for v in ("0", "-1", NAN, INF, "wood"):
            add(cmd, ["--I", v], "--I", {"0": "0 < I", "-1": "0 < I", "wood": "disk (0.5)"}.get(v, "finite"))
    for v in ("0", "-1", NAN, INF, "wood"):
        add("region", ["--I", v], "--I", {"0": "0 < I", "-1": "0 < I", "wood": "disk (0.5)"}.get(v, "finite"))
    for v in ("-2:1:0.1", "-1.5", NAN):
        add("region", ["--eta", v], "--eta", "-1 <= eta <= 1" if v != NAN else "finite")

    # ---- value lists and ranges (shared parser, collapsecli.cli.common.parse_values) --------------------------
    for cmd in ("eigen", "probability", "many-body"):
        for v in ("0:1:0", "1:0:0.1", "0:1:-0.1", "", "abc", "0:1", "0:1:1e-9", "0.1,,0.2", "0.1:nan:0.1"):
            add(cmd, ["--r", v], "--r")
    for v in ("0:1:0", "0:180:0", "10:0:1", "", "0:181:1", "-5:10:1", "0:180:1e-5"):
        add("region", ["--theta", v], "--theta")
    add("region", ["--eta", "-1:1:0.0001", "--theta", "0:180:0.1"], "--theta", "at most 1,000,000 grid points")
    add("eigen", ["--r", "0:1:0.001", "--theta", "0:180:1"], "--r", "at most 100,000 combinations")

    # ---- theta ----------------------------------------------------------------------------------------------
    for v in ("-1", "181", NAN, INF):
        add("eigen", ["--theta", v], "--theta", "0 <= theta <= 180" if v not in (NAN, INF) else "finite")
    for v in ("-1", "120", "180", NAN):
        add("three-body", ["--theta", v], "--theta", "0 <= theta < 120" if v != NAN else "finite")

    # ---- region's numerics ------------------------------------------------------------------------------------
    for v in ("0", "-1", "2", NAN, INF, "1e-300"):
        add("region", ["--tol", v], "--tol", "1e-15 <= tol <= 0.1" if v not in (NAN, INF) else "finite")
    for v in ("0", "-5", "1", "99999999999"):
        add("region", ["--scan", v], "--scan", "2 <= scan")
    for v in ("0", "-1"):
        add("region", ["--chunk", v], "--chunk", "1 <= chunk")

    # ---- three-body ---------------------------------------------------------------------------------------------
    for v in ("0", "-1", "2", NAN):
        add("three-body", ["--spectator-gap", v], "--spectator-gap", "0 < spectator_gap <= 1" if v != NAN else "finite")
    for v in ("-1", "11", NAN):
        add("three-body", ["--off-mode", v], "--off-mode", "0 <= off_mode <= 10" if v != NAN else "finite")
    for v in ("-1", NAN, INF, "5"):
        add("three-body", ["--gap", v], "--gap", "gap")
    for v in ("5", "10000", "abc", "15.5"):
        add("three-body", ["--digits", v], "--digits", "16..300")
    add("three-body", ["--digits", "auto", "--gap", "0"], "--gap", "positive")
    for v in ("0", "-1"):
        add("three-body", ["--max-collisions", v], "--max-collisions", "1 <= max-collisions")
    add("three-body", ["--seed", "-1"], "--seed", "0 <= seed <=")  # the one seed parser
    add("three-body", ["--seed", str(2**70)], "--seed", "seed <=")
    add("three-body", ["--seed", "1", "--trial", "-1"], "--trial", "0 <= trial")
    add("three-body", ["--seed", "1", "--theta", "30"], "one scene")

    # ---- probability ------------------------------------------------------------------------------------------
    for v in ("0", "-5", NAN, INF, "1e99", "1.5", "abc", ""):
        add("probability", ["--trials", v], "--trials")
    for v in ("0", "-1", "0.9", "0.999", NAN, INF):
        add("probability", ["--nu", v], "--nu", "0 < nu <= 0.6" if v not in (NAN, INF) else "finite")
    for v in ("-1", "0", "1", NAN, "1e-20"):
        add("probability", ["--gap", v], "--gap", "<= gap < 1" if v != NAN else "finite")
    for v in ("0", "-3", "1e400"):
        add("probability", ["--max-collisions", v], "--max-collisions")
    add("probability", ["--max-collisions", "1e30"], "--max-collisions")
    for v in ("-1", str(2**70)):
        add("probability", ["--seed", v], "--seed", "0 <= seed")
    for v in ("0", "-1", "1.5"):
        add("probability", ["--chunk-size", v], "--chunk-size")
    for v in ("0", "-1", "100000"):
        add("probability", ["--workers", v], "--workers", "1 <= workers <= 1024")
    for v in ("foo", "tcp://", "localhost:8786"):
        add("probability", ["--scheduler", v], "--scheduler", "tcp://HOST:PORT")
    for v in ("0", "-1", NAN):
        add("probability", ["--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", v], "--connect-timeout", "> 0")
    for v in ("-1", NAN):
        add("probability", ["--connect-timeout", v], "--connect-timeout", "> 0")
    add("probability", ["--resume"], "--resume", "--out")
    add("probability", ["--verify-max", "-1"], "--verify-max")
    add("probability", ["--verify-digits", "5"], "--verify-digits", "64 <= verify-digits")
    for v in ("-1", "1", NAN):
        add("probability", ["--verify-gap", v], "--verify-gap")

    # ---- many-body --------------------------------------------------------------------------------------------
    for v in ("1", "0", "-5"):
        add("many-body", ["--n", v], "--n", "2 <= n")  # the shared count parser
    add("many-body", ["--n", "2"], "--n: 2 ", "6 radii")
    add("many-body", ["--n", "100000000000"], "--n")
    for v in ("0", "-0.1", "0.9", NAN, INF):
        add("many-body", ["--nu", v], "--nu", "0 < nu < 0.785398" if v not in (NAN, INF) else "finite")
    add("many-body", ["--nu", "0.46"], "--nu", "nu <= 0.45 for placement 'random'")
    add("many-body", ["--nu", "0.95", "--placement", "lattice"], "--nu", "0 < nu < 0.785398")
    for v in ("-1", "5", NAN, INF, "0"):
        # --threshold is an alias of --gap: the message names the option, --gap (issue 16 class 12)
        add("many-body", ["--threshold", v], "--gap", "gap <= 1" if v not in (NAN, INF) else "finite")
    for v in ("0", "-1"):
        add("many-body", ["--max-collisions", v], "--max-collisions", "1 <= max-collisions")  # named as typed
    add("many-body", ["--max-cpp", NAN], "--max-cpp", "finite")
    add("many-body", ["--max-cpp", "-1"], "--max-cpp")
    for v in ("0", "-1", NAN, INF):
        add("many-body", ["--max-wall", v], "--max-wall", "0 < max_wall" if v not in (NAN, INF) else "finite")
    for v in ("0", "-1", "199"):
        add("many-body", ["--events", v], "--events", "200 <= events")
    add("many-body", ["--events", "1000000000000"], "--events")
    add("many-body", ["--seed", "-1"], "--seed", "0 <= seed <=")
    for v in ("0", "-1"):
        add("many-body", ["--seeds", v], "--seeds", "1 <= seeds")
    add("many-body", ["--placement", "hexagonal"], "--placement", "random or lattice")
    for v in ("0", "-1"):
        add("many-body", ["--workers", v, "--seeds", "2", "-q"], "--workers", "1 <= workers")
        add("many-body", ["--workers", v, "--seeds", "2"], "--workers", "1 <= workers")
    add("many-body", ["--scheduler", "foo", "--seeds", "2", "-q"], "--scheduler", "tcp://HOST:PORT")
    add("many-body", ["--r", "0.5,1.5", "-q"], "--r", "1.5 (allowed: 0 <= r <= 1)")
    add("many-body", ["--r", "0.5,1.5"], "--r", "0 <= r <= 1")

    # ---- tradeoff ---------------------------------------------------------------------------------------------
    for v in ("foo", "", ",", "region,bogus"):
        add("tradeoff", ["--charts", v], "--charts", "precision,region,monte-carlo,many-body")
    for v in ("0", "-1", NAN, INF):
        add("tradeoff", ["--budget", v], "--budget", "positive number of seconds")
    add("tradeoff", ["--seed", "-1"], "--seed", "0 <= seed <=")

    # ---- the root and usage errors ------------------------------------------------------------------------
    for cmd in COMMANDS:
        add(cmd, ["--no-such-option"], "No such option", f"collapse {cmd} --help")
        if COMMANDS[cmd].get("format", True):
            add(cmd, ["--format", "xml"], "--format", "'table', 'csv', 'json'")
    for cmd in ("three-body", "probability", "many-body", "tradeoff"):
        add(cmd, ["--seed", "abc"], "--seed", "abc")  # click's int or the shared count parser: both show the value
    return c


@pytest.mark.parametrize("command, args, needles", _cases())
def test_bad_value_is_one_line_exit_2_and_writes_nothing(command, args, needles, cli, tmp_path):
    out = tmp_path / "out"
    argv = [command, *COMMANDS[command]["cheap"], *args]
    if COMMANDS[command]["out"] and "--resume" not in args:  # --resume is wrong precisely without --out
        argv += ["--out", str(out)]
    code, stdout, stderr = cli(argv)
    assert_one_line_error(code, stderr, 2, *needles)
    assert stdout == ""
    assert not out.exists(), f"--out folder created by a rejected run: {sorted(p.name for p in out.iterdir())}"


def test_every_command_is_audited():
    """The suite must grow with the CLI: every registered subcommand is in conftest.COMMANDS."""
    import typer

    from collapsecli.cli.app import app

    names = set(typer.main.get_command(app).commands)
    audited = set(COMMANDS) | set(AUDITED_ELSEWHERE)
    assert names == audited, f"commands without a reliability audit: {names - audited}"
