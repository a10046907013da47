"""Round three, class 11 (issue 26): every option's help range agrees with its validation.

Generated from the commands' options: each range an option's help states about itself (``A <= name <= B``,
``0 < nu <= 0.6``, ``name >= 1``, ``name in [a, b]``) is probed at each end. A value on an inclusive end must pass
the command's validation; a value just beyond an end must be refused with exit 2 naming the option. Validation
ends where the one core call starts (``run_command``), so the probes stop there and cost nothing.
"""

from __future__ import annotations

import importlib
import re

import pytest
import typer

from collapsecli.cli import app as cli_app
from conftest import COMMANDS, run_main

NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:e[-+]?\d+)?"


class Validated(Exception):
    """Raised where a command would start its run: every option passed the validation."""


#: Powers of two as the help writes them ('2^63 - 1'), as numbers.
POWER = re.compile(r"2\^(\d+)(\s*-\s*1)?")
#: Options an option's help says it needs ("With --seed: ..."), with a value that makes them valid.
COMPANIONS = {"--seed": ["--seed", "0"]}


def _help_of(param) -> str:
    text = " ".join(str(param.help or "").split())
    return POWER.sub(lambda m: str(2 ** int(m.group(1)) - (1 if m.group(2) else 0)), text)


def _companions(param) -> list[str]:
    match = re.match(r"With (--[a-z-]+)", _help_of(param))
    return COMPANIONS.get(match.group(1), []) if match else []


def _num(text: str):
    """A bound as written: an exact int for whole numbers (2^63 - 1 does not survive a float), else a float."""
    text = text.rstrip(".")  # a sentence's full stop after the number
    return int(text) if re.fullmatch(r"[-+]?\d+", text) else float(text)


def _ranges(name: str, text: str) -> list[tuple[str, float, bool]]:
    """``(side, value, inclusive)`` for each bound the help states on ``name`` (side 'lo' or 'hi')."""
    word = re.escape(name)
    found = []
    for lo, op1, op2, hi in re.findall(rf"({NUMBER})\s*(<=|<)\s*{word}\s*(<=|<)\s*({NUMBER})", text, re.I):
        found += [("lo", _num(lo), op1 == "<="), ("hi", _num(hi), op2 == "<=")]
    if not found:
        for op, value in re.findall(rf"(?<![<>=\w-]){word}\s*(>=|>|<=|<)\s*({NUMBER})", text, re.I):
            found.append(("lo" if op.startswith(">") else "hi", _num(value), op.endswith("=")))
        for lo, hi in re.findall(rf"{word}\s+in\s*\[({NUMBER}),\s*({NUMBER})\]", text, re.I):
            found += [("lo", _num(lo), True), ("hi", _num(hi), True)]
    return found


def _options():
    """(command, option, name as in help, side, bound, inclusive, integer?) for every stated bound."""
    group = typer.main.get_command(cli_app.app)
    for command in COMMANDS:
        for param in group.commands[command].params:
            long = [o for o in param.opts if o.startswith("--")]
            if not long:
                continue
            option = long[0]
            text = _help_of(param)
            for name in {option.lstrip("-"), param.name}:
                for side, bound, inclusive in _ranges(name, text):
                    integer = getattr(param.type_descriptor, "annotation", None) is str and bound == int(bound)
                    yield pytest.param(command, option, side, bound, inclusive, integer, _companions(param),
                                       id=f"{command} {option} {side} {bound:g}")


OPTIONS = list(_options())


def test_the_help_states_ranges_to_check():
    probed = {(p.values[0], p.values[1]) for p in OPTIONS}
    assert len(probed) >= 20, sorted(probed)
    assert ("probability", "--verify-digits") in probed


def _outside(bound: float, side: str, integer: bool) -> float:
    if integer:
        return bound - 1 if side == "lo" else bound + 1
    step = abs(bound) * 1e-6 if bound else 1e-300
    return bound - step if side == "lo" else bound + step


def _probe(command, option, value, capsys, monkeypatch, companions=()) -> tuple[int, str]:
    for module in ("collapsecli.cli.common", f"collapsecli.cli.{command.replace('-', '_')}"):
        mod = importlib.import_module(module)
        if hasattr(mod, "run_command"):
            monkeypatch.setattr(mod, "run_command", lambda *a, **k: (_ for _ in ()).throw(Validated()))
    text = str(value) if isinstance(value, int) else (repr(int(value)) if value == int(value) and abs(value) < 1e15
                                                      else repr(value))
    cheap = [a for a in COMMANDS[command]["cheap"]]
    if option in cheap:  # the cheap value of the option itself is replaced
        k = cheap.index(option)
        del cheap[k:k + 2]
    code, _, err = run_main([command, *cheap, *companions, f"{option}={text}", "-q"], capsys)
    return code, err


def _range_refusal(err: str, option: str) -> bool:
    """True if ``err`` refuses ``option`` for its range (a comparison in 'allowed: ...'), not for a reason of the
    physics at this point (e.g. no real eigenmode at theta = 0 for these r, eta)."""
    match = re.search(r"invalid value for " + re.escape(option) + r": .*?\(allowed: ([^)]*)", err)
    return bool(match) and bool(re.search(r"<=|>=|<|>|\bin \[", match.group(1)))


@pytest.mark.parametrize("command, option, side, bound, inclusive, integer, companions", OPTIONS)
def test_a_stated_range_is_the_validated_range(command, option, side, bound, inclusive, integer, companions, capsys,
                                               monkeypatch):
    code, err = _probe(command, option, _outside(bound, side, integer), capsys, monkeypatch, companions)
    assert code == 2 and option in err, f"{option} just beyond {bound:g} ({side}) was not refused: {err!r}"
    if inclusive:
        code, err = _probe(command, option, bound, capsys, monkeypatch, companions)
        assert not (code == 2 and _range_refusal(err, option)), \
            f"{option} = {bound:g}, which the help allows, is refused for its range: {err!r}"
