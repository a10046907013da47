"""The three-body precision ladder (issue 13 item 3): ``--digits float64 | dd | N | auto``, the rung limits, the
double-double path through the driver against 50-digit mpmath (the oracle), climbing on precision loss, refusals.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import test_three_body_dd as tdd
from collapsecli import io
from collapsecli.core import double_double as cdd
from collapsecli.core import precision
from collapsecli.core import three_body as tb
from collapsecli.core.errors import ParameterError
from collapsecli.kernels import status as st
from collapsecli.kernels import three_body as kb
from collapsecli.kernels import three_body_dd as kdd3
from collapsecli.kernels.double_double import DD_EPS

FIG2, FIG2_THETA = tdd.FIG2, tdd.FIG2_THETA


def test_rung_limits_follow_from_the_kernel_floors():
    """Each limit is RUNG_MARGIN times the kernel's floor at S = 3, rounded up to a decade: 1e-13 and 1e-28."""
    assert precision.FLOAT64_FLOOR == kb.GAP_FLOOR_ULPS * 2.0 ** -52 * 3.0
    assert precision.DD_FLOOR == kdd3.GAP_FLOOR_ULPS * DD_EPS * 3.0
    for floor, limit in ((precision.FLOAT64_FLOOR, precision.FLOAT64_GAP_LIMIT),
                         (precision.DD_FLOOR, precision.DD_GAP_LIMIT)):
        assert precision.RUNG_MARGIN * floor <= limit < 10 * precision.RUNG_MARGIN * floor
        assert math.log10(limit) == round(math.log10(limit))
    assert precision.FLOAT64_GAP_LIMIT == pytest.approx(1e-13, rel=1e-12)
    assert precision.DD_GAP_LIMIT == pytest.approx(1e-28, rel=1e-12)


@pytest.mark.parametrize("gap, rung", [(1e-12, None), (1e-20, "dd"), (1e-40, 44)])
def test_auto_picks_the_cheapest_rung(gap, rung):
    assert precision.resolve_ladder("auto", gap) == (rung, gap, True)
    assert precision.resolve_ladder("AUTO", gap)[0] == rung


def test_fixed_digits_never_climb_and_dd_is_case_insensitive():
    assert precision.resolve_ladder("Dd", None) == ("dd", precision.DD_THRESHOLD, False)
    assert precision.resolve_ladder("float64", 1e-20) == (None, 1e-20, False)  # warned, not refused (as before)
    assert precision.resolve_ladder("50", None)[2] is False
    assert precision.resolve_ladder("dd", 0.0) == ("dd", 0.0, False)  # 0: criterion off, run to the floor


@pytest.mark.parametrize("digits, gap, option", [("dd", 1e-30, "gap"), ("auto", 0.0, "gap"), ("auto", -1.0, "gap"),
                                                 ("double-double", None, "digits"), ("auto", 1e-320, "gap")])
def test_impossible_combinations_are_refused(digits, gap, option):
    with pytest.raises(ParameterError, match=option):
        precision.resolve_ladder(digits, gap)


def test_next_rung():
    assert precision.next_rung(None, 1e-12) == "dd"
    assert precision.next_rung("dd", 1e-25) > 32  # more digits than double-double holds
    assert precision.next_rung("dd", 0.0) is False and precision.next_rung(50, 1e-40) is False


def test_settings_accept_dd():
    settings = tb.RunSettings(digits="DD")
    assert settings.digits == "dd" and settings.engine == "kernel"
    assert settings.gap_threshold == precision.DD_THRESHOLD and settings.arithmetic.startswith("double-double")


@pytest.mark.jit
def test_dd_path_through_the_driver_matches_fifty_digits():
    """The driver's dd path on Fig. 2 to 1e-28: the 50-digit run's collisions, columns within the bound of
    tests/test_three_body_dd.py (1e-12 relative plus the propagated round-off)."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA)
    ref = tdd.fifty_digit_run(FIG2, scene, tdd.DD_GAP)
    result = tb.run_three_body(FIG2, scene, tb.RunSettings(gap_threshold=tdd.DD_GAP, digits="dd",
                                                           max_collisions=10_000))
    assert result.status == ref.status == "collapsed" and result.rungs == ("dd",)
    assert result.summary()["arithmetic"] == "double-double (numba kernel)"
    as_run = cdd.DDRun(st.COLLAPSED, result.n_collisions, result.time, result.last_pair, result.next_pair,
                       result.sequence, (result.x, np.zeros_like(result.x)), (result.v,), (result.w,))
    tdd.compare(as_run, ref, scene, FIG2.I)
    assert result.last_pair == ref.last_pair and result.next_pair == ref.next_pair
    np.testing.assert_allclose(result.x, ref.x, rtol=0, atol=1e-15)


@pytest.mark.jit
def test_float64_run_that_loses_precision_climbs_to_dd():
    """Fixed float64 to 1e-20 ends precision_lost (exit 1 policy); the same settings with climbing re-run from the
    initial condition in double-double, collapse, and equal a dd run from scratch."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA)
    fixed = tb.run_three_body(FIG2, scene, tb.RunSettings(gap_threshold=1e-20))
    assert fixed.status == "precision_lost" and fixed.rungs == ("float64",)
    climbed = tb.run_three_body(FIG2, scene, tb.RunSettings(gap_threshold=1e-20, climb=True))
    assert climbed.status == "collapsed" and climbed.rungs == ("float64", "dd")
    assert climbed.summary()["rungs"] == ["float64", "dd"] and climbed.settings.digits == "dd"
    direct = tb.run_three_body(FIG2, scene, tb.RunSettings(gap_threshold=1e-20, digits="dd"))
    np.testing.assert_array_equal(climbed.sequence, direct.sequence)
    assert climbed.sequence[-1, kb.COL_NEXT_GAP] < 1e-20


def _cli(out_dir, *args):
    return subprocess.run([sys.executable, "-m", "collapsecli", "three-body", "--r", "0.1", "--eta", "0.05",
                           "--theta", "84.8", "--I", "1.5", "--out", str(out_dir), *args],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.jit
def test_cli_dd_writes_the_same_files_as_float64(tmp_path):
    f64, dd = tmp_path / "f64", tmp_path / "dd"
    for folder, args in ((f64, ()), (dd, ("--digits", "dd", "--gap", "1e-25"))):
        proc = _cli(folder, *args)
        assert proc.returncode == 0, proc.stderr
    assert {p.name for p in dd.iterdir()} == {p.name for p in f64.iterdir()} >= {
        "sequence.csv", "ratios.csv", "summary.json", "metadata.json"}
    a, b = io.read_csv(f64 / "sequence.csv"), io.read_csv(dd / "sequence.csv")
    assert list(a) == list(b) and len(b["i"]) > len(a["i"])
    summary = json.loads((dd / "summary.json").read_text())
    meta = json.loads((dd / "metadata.json").read_text())
    assert summary["status"] == "collapsed" and summary["rungs"] == ["dd"] and summary["last_next_gap"] < 1e-25
    assert meta["parameters"]["digits"] == "dd" and "double-double" in json.dumps(meta)


@pytest.mark.jit
def test_cli_auto_records_its_rung(tmp_path):
    proc = _cli(tmp_path / "auto", "--digits", "auto", "--gap", "1e-20")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "auto" / "summary.json").read_text())
    assert summary["rungs"] == ["dd"] and summary["arithmetic"].startswith("double-double")


@pytest.mark.parametrize("args", [("--digits", "dd", "--gap", "1e-30"), ("--digits", "auto", "--gap", "0"),
                                  ("--digits", "quad")])
def test_cli_refuses_with_one_line(tmp_path, args):
    proc = _cli(tmp_path / "bad", *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and ("--gap" in lines[0] or "--digits" in lines[0]) and "allowed" in lines[0]
    assert not (tmp_path / "bad").exists()


@pytest.mark.jit
def test_tradeoff_chart_has_dd_points_deeper_than_float64():
    """The precision chart's dd point: faithful (1e-6 against 100 digits) far below float64's depth, to ~1e-26."""
    from collapsecli.studies import tradeoff as to

    arithmetics = tuple(a for a in to.ARITHMETICS if a.label in ("float64 kernel", "double-double kernel"))
    assert len(arithmetics) == 2
    res = to.measure_precision((to.PRECISION_CASES["nonrotating"],), arithmetics, budget_s=120.0)
    assert res.status == to.COMPLETED
    depth = {p.arithmetic: p.faithful_gap for p in res.points}
    assert depth["double-double kernel"] < 1e-25 < 1e-12 < depth["float64 kernel"]
