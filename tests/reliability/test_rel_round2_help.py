"""Issue 16, class 15: help and output details.

- At 80 columns every option name appears in full in ``--help`` (no '--stop-on-false-a…').
- The help of --tol, --scan, --chunk (region), --chunk-size (probability), many-body --nu/--gap/--max-wall/--workers
  and three-body --max-collisions/--trial states the allowed range.
- The three-body progress bar shows no dangling 'eta' (rich draws it only on a terminal: forced with
  FORCE_COLOR/TTY_COMPATIBLE in a subprocess).
- Confidence intervals in probability's summary have both ends printed with the same precision.
- ``eigen --format json`` is a list, for one point too.
- many-body ``--format csv`` with the same seed gives identical stdout (no wall time in the data).
"""

from __future__ import annotations

import json
import re
import subprocess

import pytest
import typer

from collapsecli.cli import app as cli_app
from conftest import COLLAPSE, COMMANDS, subprocess_env
from round2_helpers import decimals, screen_segments, significant_digits


def _click_command(name):
    return typer.main.get_command(cli_app.app).commands[name]


def _option_names(name):
    names = []
    for param in _click_command(name).params:
        names += [o for o in (*param.opts, *param.secondary_opts) if o.startswith("--")]
    return names


@pytest.mark.parametrize("command", list(COMMANDS))
def test_help_at_80_columns_shows_every_option_name(command, cli, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    monkeypatch.delenv("FORCE_COLOR", raising=False)
    code, out, err = cli([command, "--help"])
    assert code == 0, err
    text = out + err
    missing = [o for o in _option_names(command) if not re.search(re.escape(o) + r"(?![a-z-])", text)]
    assert not missing, f"option names cut or missing at 80 columns: {missing}"
    assert "…" not in "".join(line for line in text.splitlines() if line.lstrip("│ ").startswith("-"))


RANGED = [("region", "--tol"), ("region", "--scan"), ("region", "--chunk"), ("probability", "--chunk-size"),
          ("many-body", "--nu"), ("many-body", "--gap"), ("many-body", "--max-wall"), ("many-body", "--workers"),
          ("three-body", "--max-collisions"), ("three-body", "--trial")]
#: A stated range names the option's value in a comparison, as the other options do: '1 <= chunk-size <= 1e9',
#: '0 < nu <= 0.6', 'workers >= 1', 'tol in [1e-15, 0.1]'.
def _states_range(name: str, text: str) -> bool:
    word = re.escape(name)
    return bool(re.search(rf"(<=|<|>=|>)\s*{word}(?![a-z-])|(?<![a-z-]){word}\s*(<=|<|>=|>|\bin\s*[\[(])", text))


@pytest.mark.parametrize("command,option", RANGED, ids=lambda x: x)
def test_help_states_the_range(command, option):
    param = next(p for p in _click_command(command).params if option in p.opts)
    assert _states_range(option[2:], param.help or ""), f"{command} {option}: no range in its help: {param.help!r}"


@pytest.mark.jit
def test_three_body_progress_bar_has_no_dangling_eta(tmp_path):
    """An mpmath run (which draws a progress bar) with the console forced to a terminal: no redraw of the bar
    ends in 'eta' with nothing after it."""
    env = subprocess_env(FORCE_COLOR="1", TTY_COMPATIBLE="1", COLUMNS="120")
    env.pop("NUMBA_DISABLE_JIT", None)
    run = subprocess.run([str(COLLAPSE), "three-body", "--digits", "30", "--gap", "0", "--max-collisions", "3000"],
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode in (0, 1), run.stderr
    bars = [s for s in screen_segments(run.stderr) if "collisions" in s and "/" in s and "━" in s]
    if not bars:
        pytest.skip("rich drew no progress bar even when forced to a terminal")
    dangling = [s.strip() for s in bars if re.search(r"\beta\s*$", s)]
    assert not dangling, f"progress bar ends in a bare 'eta': {dangling[:2]}"


NUMBER = r"[0-9][0-9.]*(?:[eE][+-]?[0-9]+)?"


def test_confidence_intervals_have_even_precision(cli):
    """Both ends of every printed 95% interval carry the same precision (significant digits or decimals)."""
    code, _, err = cli(["probability", "--r", "0,0.01", "--eta", "0.05,-1,1", "--trials", "300", "--workers", "1",
                        "--seed", "2"])  # ends such as 0.00183..0.024 and 0.0052..0.0338 today
    assert code == 0, err
    intervals = re.findall(rf"({NUMBER})\s*\.\.\s*({NUMBER})", err)
    assert intervals, f"no interval in the summary: {err!r}"
    uneven = [(lo, hi) for lo, hi in intervals
              if significant_digits(lo) != significant_digits(hi) and decimals(lo) != decimals(hi)]
    assert not uneven, f"intervals with ends of different precision: {uneven}"


@pytest.mark.parametrize("argv", [["--r", "0.1"], ["--r", "0.1,0.2"], []], ids=["one", "two", "default"])
def test_eigen_json_is_always_a_list(argv, cli):
    code, out, err = cli(["eigen", *argv, "--format", "json"])
    assert code == 0, err
    data = json.loads(out)
    assert isinstance(data, list), f"eigen --format json gave a {type(data).__name__}"
    assert len(data) == (2 if "0.1,0.2" in argv else 1)


@pytest.mark.parametrize("argv", [
    ["many-body", "--n", "16", "--max-collisions", "100", "--seed", "5"],
    ["many-body", "--n", "16", "--r", "0.6,0.7", "--max-collisions", "100", "--seed", "5", "--workers", "1"],
], ids=["single", "ensemble"])
def test_many_body_csv_stdout_is_the_same_for_the_same_seed(argv, cli):
    first = cli([*argv, "--format", "csv", "-q"])
    second = cli([*argv, "--format", "csv", "-q"])
    assert first[0] == second[0] == 0, first[2] + second[2]
    assert first[1] == second[1], "same seed, different stdout (timings in the data?)"
