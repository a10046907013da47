"""The critical r of Sec. V (collapsecli.core.many_body.critical and `collapse critical-r`): the classes of a run,
the fractions and Wilson intervals per point, the crossing of 1/2 and its interval, the command's files and its
one-line errors. The member rows are built by hand (the columns of ensemble_runs.csv), so every figure has a
closed form: the Wilson interval of k of n (collapsecli.core.stats) and a linear crossing."""

from __future__ import annotations

import csv
import json

import pytest

from collapsecli.cli.app import main
from collapsecli.core import many_body as mb
from collapsecli.core.many_body import critical
from collapsecli.core.stats import wilson_interval


def _row(r, status, verdict="no collapse", passed=3, wall=2.0, verify=0.5):
    return {"r": r, "status": status, "verdict": verdict, "passed_over_triggers": passed, "wall_time": wall,
            "verify_wall_time": verify}


def _point(series, n, r, collapsed, capped, extra=()):
    rows = [_row(r, "collapsed", "verified collapse") for _ in range(collapsed)]
    rows += [_row(r, "max_collisions") for _ in range(capped)]
    return [{**row, "series": series, "n": n} for row in [*rows, *extra]]


@pytest.mark.parametrize("row, kind", [
    (_row(0.6, "collapsed", "verified collapse"), critical.COLLAPSE),
    (_row(0.6, "max_collisions"), critical.NO_COLLAPSE),
    (_row(0.6, "max_collisions", "undecided"), critical.UNDECIDED),  # a trigger left undecided on the way
    (_row(0.6, "precision_lost", passed=0), critical.FROZEN),  # froze into one cluster before any trigger
    (_row(0.6, "max_events", passed=0), critical.FROZEN),
    (_row(0.6, "precision_lost", passed=4), critical.UNDECIDED),  # after triggers: not the frozen box
    (_row(0.6, "wall_time"), critical.UNDECIDED),
])
def test_classes_of_a_run(row, kind):
    assert critical.classify(row) == kind


def test_fractions_intervals_and_the_crossing():
    """rotating: 16/16, 12/16, 4/16, 0/16 at r = 0.6, 0.65, 0.7, 0.75: the fraction crosses 1/2 between 0.65
    (0.75) and 0.7 (0.25), linearly at 0.675; the interval is where the Wilson bounds cross 1/2 the same way.
    A frozen and an undecided run are counted apart, not in the fraction."""
    rows = (_point("rotating", 1024, 0.6, 16, 0) + _point("rotating", 1024, 0.65, 12, 4)
            + _point("rotating", 1024, 0.7, 4, 12, [_row(0.7, "precision_lost", passed=0),
                                                   _row(0.7, "max_collisions", "undecided")])
            + _point("rotating", 1024, 0.75, 0, 16))
    res = mb.critical_r(rows)
    assert list(res.runs) == [16, 16, 16, 16] and list(res.collapsed) == [16, 12, 4, 0]
    assert list(res.frozen) == [0, 0, 1, 0] and list(res.undecided) == [0, 0, 1, 0]
    low, high = wilson_interval(res.collapsed, res.runs)
    assert res.ci_low == pytest.approx(low) and res.ci_high == pytest.approx(high)
    (c,) = res.crossings
    assert c.r_c == pytest.approx(0.675)
    # Wilson (95%): 12/16 has [0.505, 0.898], 4/16 has [0.102, 0.495]: both bounds cross 1/2 between 0.65 and 0.7
    assert low[1] >= 0.5 > low[2] and high[1] >= 0.5 > high[2]
    lo_cross = 0.65 + (low[1] - 0.5) / (low[1] - low[2]) * 0.05
    hi_cross = 0.65 + (high[1] - 0.5) / (high[1] - high[2]) * 0.05
    assert c.low == pytest.approx(lo_cross) and c.high == pytest.approx(hi_cross)
    assert c.low <= c.r_c <= c.high
    assert res.wall_time.sum() == pytest.approx(2.0 * 66) and res.verify_time.sum() == pytest.approx(0.5 * 66)


def test_no_crossing_says_on_which_side():
    rows = _point("nonrotating", 1024, 0.5, 16, 0) + _point("nonrotating", 1024, 0.6, 10, 6)
    (c,) = mb.critical_r(rows).crossings
    assert c.r_c is None and "above" in c.note


def _write_point(root, series, n, r, rows):
    folder = root / series / f"n{n}_r{r}"
    folder.mkdir(parents=True)
    with open(folder / "ensemble_runs.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


def test_command_writes_the_table_and_the_figure(tmp_path, capsys):
    """The script's folder layout (SERIES/nN_rR/ensemble_runs.csv); the size series borrows the rotating series'
    N = 1024 point at its r."""
    strip = lambda rows: [{k: v for k, v in row.items() if k not in ("series", "n")} for row in rows]  # noqa: E731
    for r, k in ((0.6, 16), (0.7, 4)):
        _write_point(tmp_path, "rotating", 1024, f"{r:.3f}", strip(_point("rotating", 1024, r, k, 16 - k)))
    _write_point(tmp_path, "size", 256, "0.700", strip(_point("size", 256, 0.7, 2, 14)))
    code, stdout, err = _run(["critical-r", str(tmp_path), "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["r_c_rotating_n1024"] == pytest.approx(0.6 + 0.5 / 0.75 * 0.1)
    assert (tmp_path / "critical_r.png").is_file() and (tmp_path / "metadata.json").is_file()
    with open(tmp_path / "critical_r.csv", newline="") as handle:
        table = list(csv.DictReader(handle))
    size = [row for row in table if row["series"] == "size"]
    assert {(row["n"], row["collapsed"]) for row in size} == {("256", "2"), ("1024", "4")}


@pytest.mark.parametrize("make", ["missing", "empty"])
def test_command_refuses_a_folder_without_ensembles(tmp_path, capsys, make):
    folder = tmp_path / "nothing"
    if make == "empty":
        folder.mkdir()
    code, _, err = _run(["critical-r", str(folder)], capsys)
    lines = [line for line in err.strip().splitlines() if line]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("collapse: error:"), err
