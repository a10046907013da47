"""Property: random command lines never crash the CLI, and a run that succeeds writes outputs that agree with
its metadata.

Hypothesis draws a command and a list of options from a table per command mixing valid values, boundary
values and junk (NaN, inf, negative, empty, malformed ranges, random text), runs it in this process through
``collapsecli.cli.app.main`` and checks:

- the exit code is 0, 1 or 2; no traceback and no 'internal error' (an exception that main did not map);
- exit 1 or 2: one stderr line ``collapse: error: ...`` (with --quiet nothing else is printed);
- exit 2 (bad input): the ``--out`` folder was not created;
- exit 0 with --out: metadata.json parses, names the command, lists files that all exist, no temporary files
  are left, every CSV parses with equal-length columns, and the data agree with the recorded parameters.

Sizes are capped by the strategies (grid points, trials, disks, collisions) so a run costs well under a second.
The default run draws PROPERTY_EXAMPLES command lines; the slow variant draws SLOW_EXAMPLES.
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from collapsecli import io
from conftest import ERROR_PREFIX, leftovers, run_main

#: Command lines per default test run (in-process, ~0.2 s each) and in the slow variant.
PROPERTY_EXAMPLES = 60
SLOW_EXAMPLES = 400

JUNK = ["nan", "inf", "-inf", "-1", "0", "", "abc", "1e999", "0:1:0", "1:0:0.1", "0:1", "1,,2", "--", "-q"]


def _values(valid, *extra):
    """Mostly valid values (so that many drawn command lines run), else boundary values, junk or random text."""
    good = st.sampled_from(list(valid))
    return st.one_of(good, good, good, good, st.sampled_from(list(valid) + list(extra) + JUNK),
                     st.text(alphabet="0123456789.,:-eainf", min_size=1, max_size=8))


REAL = st.floats(allow_nan=False, allow_infinity=False, min_value=-2, max_value=2).map(lambda x: f"{x:.3g}")
UNIT = st.floats(0, 1).map(lambda x: f"{x:.3g}")

OPTIONS = {  # command -> {option: strategy of its text}; sizes bounded so each accepted run is short
    "eigen": {
        "--r": st.one_of(UNIT, _values(["0", "1", "0:1:0.25", "0.1,0.5"])),
        "--eta": st.one_of(REAL, _values(["-1", "1", "-1:1:0.5"])),
        "--theta": _values(["0", "60", "119.9", "120", "180", "0:180:45"], "181", "-0.5"),
        "--I": _values(["disk", "sphere", "ring", "paper", "1.5", "0.1", "disk,2"], "0", "wood"),
        "--format": st.sampled_from(["table", "csv", "json", "xml"]),
    },
    "region": {
        "--eta": _values(["-1", "0.5", "1", "0.2,0.9", "-1:1:1"], "-1.5"),
        "--theta": _values(["0", "60", "130", "0:180:90", "84.8"], "181"),
        "--I": _values(["disk", "1.5", "0.3"], "0"),
        "--tol": _values(["1e-9", "1e-3", "1e-15", "0.1"], "1e-16", "0.2"),
        "--scan": _values(["2", "10", "50"], "1", "1e3"),
        "--chunk": _values(["1", "3", "4096"]),
        "--format": st.sampled_from(["table", "csv", "json"]),
    },
    "three-body": {
        "--r": st.one_of(UNIT, _values(["0", "1"])),
        "--eta": st.one_of(REAL, _values(["-1", "1"])),
        "--I": _values(["disk", "paper", "0.4"], "0"),
        "--theta": _values(["0", "30", "84.8", "119"], "120"),
        "--spectator-gap": _values(["1e-3", "1", "1e-9"], "0", "2"),
        "--off-mode": _values(["0", "0.5", "10"], "11"),
        "--gap": _values(["1e-12", "1e-6", "0"], "5"),
        "--digits": _values(["float64", "20", "auto"], "15", "301"),
        "--max-collisions": _values(["1", "50", "2000"], "0"),
        "--seed": _values(["0", "7", "123456789"]),
        "--trial": _values(["0", "3"]),
    },
    "probability": {
        "--r": _values(["0.1", "0.9", "0.1,0.5", "0:1:0.5"]),
        "--eta": _values(["0.05", "1", "-1", "-1:1:1"]),
        "--I": _values(["paper", "disk"]),
        "--trials": _values(["1", "20", "1e2", "200"], "1e99", "2.5"),
        "--nu": _values(["0.2", "0.6", "0.01"], "0.61"),
        "--gap": _values(["1e-12", "1e-6", "1e-14"], "1"),
        "--max-collisions": _values(["1", "100", "1e4"]),
        "--seed": _values(["0", "5"]),
        "--chunk-size": _values(["1", "7", "100"]),
        "--verify-max": _values(["0", "3"]),
        "--format": st.sampled_from(["table", "csv", "json"]),
    },
    "many-body": {
        "--n": _values(["16", "20", "32"], "2", "1"),
        "--r": _values(["0.7", "0.1", "1", "0.5,0.9"]),
        "--eta": _values(["0.3", "1", "-1"]),
        "--I": _values(["paper", "disk"]),
        "--nu": _values(["0.1", "0.22", "0.45"], "0.5", "0.8"),
        "--seed": _values(["0", "9"]),
        "--threshold": _values(["1e-12", "1e-6"], "2"),
        "--max-collisions": _values(["10", "100", "300"]),
        "--events": _values(["200", "500"], "199"),
        "--placement": st.sampled_from(["random", "lattice", "hex"]),
        "--seeds": _values(["1", "2"]),
        "--format": st.sampled_from(["table", "csv", "json"]),
    },
}

#: Options always given, so that every accepted run stays small; drawn options come after and override them.
BASE = {
    "eigen": [],
    "region": ["--eta", "0.5", "--theta", "60", "--scan", "20"],
    "three-body": ["--max-collisions", "2000"],
    "probability": ["--trials", "50", "--workers", "1"],
    "many-body": ["--n", "16", "--max-collisions", "200", "--workers", "1"],
}
#: Accepted sizes: a drawn option may not blow these up (the strategies only offer small values, but ranges
#: combine): grid points of eigen/region, (r, eta) points x trials, runs of a many-body ensemble.
LIMITS = {"points": 12, "trials": 2000, "runs": 4}


def _too_big(command: str, opts: dict) -> bool:
    from collapsecli.cli.common import parse_values

    def count(name, default="1"):
        try:
            return len(parse_values(opts.get(name, default), name))
        except Exception:
            return 1  # rejected anyway

    if command in ("eigen", "region"):
        return count("--r") * count("--eta") * count("--theta") * len(str(opts.get("--I", "1")).split(",")) \
            > LIMITS["points"]
    if command == "probability":
        try:
            trials = float(opts.get("--trials", "50"))
        except ValueError:
            trials = 1
        return count("--r") * count("--eta") * (trials if math.isfinite(trials) else 1) > LIMITS["trials"]
    if command == "many-body":
        try:
            seeds = int(opts.get("--seeds", "1"))
        except ValueError:
            seeds = 1
        return count("--r") * max(seeds, 1) > LIMITS["runs"]
    return False


@st.composite
def command_lines(draw):
    command = draw(st.sampled_from(sorted(OPTIONS)))
    table = OPTIONS[command]
    names = draw(st.lists(st.sampled_from(sorted(table)), unique=True, max_size=5))
    opts = {name: draw(table[name]) for name in names}
    if draw(st.booleans()) and draw(st.integers(0, 9)) == 0:  # now and then an option no command has
        opts["--" + draw(st.text(alphabet="abcxyz-", min_size=1, max_size=6))] = "1"
    return command, opts, draw(st.booleans())


def _check_outputs(command: str, out: Path, opts: dict, stdout: str) -> None:
    meta = io.read_json(out / "metadata.json")
    assert meta["command"] == command and meta["tool"] == "collapse"
    listed = set(meta["files"])
    assert listed <= {p.name for p in out.iterdir()}, f"metadata lists missing files: {listed}"
    assert leftovers(out) == []
    tables = {}
    for name in listed:
        if name.endswith(".csv"):
            table = io.read_csv(out / name)
            assert len({len(v) for v in table.values()}) <= 1, f"{name}: columns of unequal length"
            tables[name] = table
        elif name.endswith(".json"):
            io.read_json(out / name)
        elif name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{name} is not a PNG"
    p = meta["parameters"]
    if command == "region":
        t = tables["region.csv"]
        assert len(set(t["eta"].tolist())) == p["n_eta"] and len(set(t["theta_deg"].tolist())) == p["n_theta"]
    elif command == "three-body":
        s = meta["summary"]
        assert len(tables["sequence.csv"]["i"]) == s["collisions"] and s["status"] == meta["status"]
    elif command == "probability":
        t = tables["probability.csv"]
        assert len(t["r"]) == len(p["r"]) * len(p["eta"]) or len(t["r"]) == len(set(zip(t["r"], t["eta"])))
        assert set(t["r"].tolist()) == set(p["r"]) and set(t["eta"].tolist()) == set(p["eta"])
        assert np.all(t["trials"] == p["trials"])
        total = t["collapses"] + t["flew_apart"] + t["max_collisions"] + t["precision_lost"]
        np.testing.assert_array_equal(total, t["trials"])
    elif command == "many-body":
        if "state.csv" in tables:
            assert len(tables["state.csv"]["x"]) == p["n"]
            assert meta["status"] == meta["summary"]["status"]
        if "ensemble.csv" in tables:
            assert set(tables["ensemble.csv"]["r"].tolist()) == set(p["r"])


def _check(command, opts, with_out, tmp):
    out = Path(tmp) / "out"
    argv = [command, *BASE[command]]
    for name, value in opts.items():
        argv += [name, value]
    argv.append("-q")
    if with_out and command != "eigen":
        argv += ["--out", str(out)]

    code, stdout, stderr = _run(argv)
    event(f"{command}: exit {code}{' with --out' if with_out and command != 'eigen' else ''}")
    assert code in (0, 1, 2), (argv, code, stderr)
    assert "Traceback" not in stderr and "internal error" not in stderr, (argv, stderr)
    if code in (1, 2):
        lines = stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith(ERROR_PREFIX), (argv, stderr)
    if code == 2:
        assert not out.exists(), (argv, "rejected run created --out")
    if code == 0 and with_out and command != "eigen":
        _check_outputs(command, out, opts, stdout)
    if code == 0 and command == "eigen" and opts.get("--format") == "json":
        json.loads(stdout)


class _Capture:
    """A minimal capsys stand-in (hypothesis examples cannot take function-scoped fixtures)."""

    def __init__(self):
        import io as _io
        import sys

        self._sys, self._io = sys, _io

    def readouterr(self):
        out, err = self._sys.stdout.getvalue(), self._sys.stderr.getvalue()
        self._sys.stdout.seek(0), self._sys.stdout.truncate()
        self._sys.stderr.seek(0), self._sys.stderr.truncate()
        return out, err


def _run(argv):
    import contextlib
    import io as _io

    with contextlib.redirect_stdout(_io.StringIO()), contextlib.redirect_stderr(_io.StringIO()):
        return run_main(argv, _Capture())


def _property(command_line):
    command, opts, with_out = command_line
    if _too_big(command, opts):
        return
    with tempfile.TemporaryDirectory() as tmp:
        _check(command, opts, with_out, tmp)


@settings(max_examples=PROPERTY_EXAMPLES, derandomize=True)
@given(command_lines())
def test_random_command_lines(command_line):
    _property(command_line)


@pytest.mark.slow
@settings(max_examples=SLOW_EXAMPLES)
@given(command_lines())
def test_random_command_lines_many(command_line):
    _property(command_line)
