"""``collapse tradeoff``: the measurements (core), their figures and the command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from collapsecli.cli.app import main
from collapsecli.studies import tradeoff as to
from collapsecli.core.errors import ParameterError
from collapsecli.kernels import three_body as k
from collapsecli.kernels.three_body import GAP_FLOOR_ULPS

EPS = float(np.finfo(float).eps)


def _sequence(n, gap0=1e-3, ratio=0.2):
    rows = np.zeros((n, k.NCOL))
    rows[:, k.COL_PAIR] = np.arange(n) % 2 + 1
    rows[:, k.COL_DT] = 0.5 ** np.arange(n)
    rows[:, k.COL_VN] = -(0.6 ** np.arange(n))
    rows[:, k.COL_SPECTATOR_GAP] = gap0 * ratio ** np.arange(n)
    rows[:, k.COL_NEXT_GAP] = gap0 * ratio ** (np.arange(n) + 1)
    return rows


# --------------------------------------------------------------------------------------------- faithful depth --

def test_faithful_depth_of_an_identical_sequence_is_all_of_it():
    ref = _sequence(10)
    assert to.faithful_depth(ref[:7], ref) == (7, pytest.approx(ref[6, k.COL_NEXT_GAP]))


@pytest.mark.parametrize("column", list(to.COMPARED_COLUMNS))
def test_faithful_depth_stops_at_the_first_departure(column):
    ref = _sequence(10)
    seq = ref.copy()
    seq[4, column] *= 1 + 2 * to.FAITHFUL_RTOL
    n, gap = to.faithful_depth(seq, ref)
    assert n == 4 and gap == pytest.approx(ref[3, k.COL_NEXT_GAP])
    seq[4, column] = ref[4, column] * (1 + 0.5 * to.FAITHFUL_RTOL)  # within the tolerance: agrees
    assert to.faithful_depth(seq, ref)[0] == 10


def test_faithful_depth_needs_the_same_pairs_and_nans():
    ref = _sequence(6)
    seq = ref.copy()
    seq[2, k.COL_PAIR] = 0
    assert to.faithful_depth(seq, ref)[0] == 2
    seq = ref.copy()
    seq[-1, k.COL_NEXT_GAP] = math.nan
    assert to.faithful_depth(seq, ref)[0] == 5
    assert to.faithful_depth(seq[:0], ref) == (0, pytest.approx(math.nan, nan_ok=True))


# -------------------------------------------------------------------------------------------- precision ------

@pytest.fixture(scope="module")
def precision():
    arith = tuple(a for a in to.ARITHMETICS if a.digits in (None, 20))
    # the budget is only a safety stop (test_precision_budget_stops_between_points tests the stop itself): 3 s
    # was overrun on a loaded 2-core machine (status wall_time), so the outcome depended on the machine's load
    return to.measure_precision((to.PRECISION_CASES["fig2"],), arith, budget_s=120.0)


#: A float64 gap carries an absolute error of ~1.5 eps S (S = 2 + |coordinate| ~ 3, kernels.three_body); a
#: sequence cannot be faithful to FAITHFUL_RTOL relative below gaps of 1.5 eps S / FAITHFUL_RTOL ~ 1e-9.
FLOAT64_FAITHFUL_LIMIT = 1.5 * EPS * 3.0 / to.FAITHFUL_RTOL
#: The kernel stops at its resolution floor GAP_FLOOR_ULPS eps S: the smallest gap reached is below the floor
#: of S = 4 (coordinates < 2 in the centre-of-mass frame of the eigenmode scene) and above 1 ulp of S = 2.
FLOAT64_FLOOR = GAP_FLOOR_ULPS * EPS * 4.0


@pytest.mark.mpmath_reference  # the 20- and 100-digit mpmath runs are most of its cost, with or without the JIT
def test_precision_points(precision):
    assert precision.status == to.COMPLETED
    points = {p.arithmetic: p for p in precision.points}
    kern, twin, mp20 = points["float64 kernel"], points["float64 twin"], points["mpmath 20"]
    for p in (kern, twin, mp20):
        assert p.status == "precision_lost"  # the criterion is off: every run goes until its arithmetic gives out
        assert p.seconds_per_collision > 0 and p.repeats >= to.MIN_REPEATS
        assert 0 < p.faithful_collisions <= p.collisions
        assert p.reference_digits == to.REFERENCE_DIGITS
    # the twin is the kernel's algorithm in plain Python: same sequence, same depth
    assert (kern.collisions, kern.faithful_collisions, kern.faithful_gap, kern.final_gap) == \
        (twin.collisions, twin.faithful_collisions, twin.faithful_gap, twin.final_gap)
    assert FLOAT64_FAITHFUL_LIMIT / 100 < kern.faithful_gap < 1e-6
    assert 2 * EPS < kern.final_gap < FLOAT64_FLOOR
    # 20 digits: ~4 more decades of digits, so it follows the collapse deeper than float64 does
    assert mp20.faithful_gap < kern.faithful_gap * 1e-3
    assert mp20.final_gap < kern.final_gap * 1e-3
    assert kern.lambda_error < 1e-5 and mp20.lambda_error < 1e-5


def test_precision_budget_stops_between_points():
    res = to.measure_precision((to.PRECISION_CASES["nonrotating"],), to.ARITHMETICS, budget_s=1e-9)
    assert res.status == to.BUDGET and res.points == ()


def test_reference_of_the_hundred_digit_run_has_more_digits():
    arith = (to.Arithmetic("mpmath 100", "twin", 100),)
    res = to.measure_precision((to.PRECISION_CASES["nonrotating"],), arith, budget_s=2.0)
    (p,) = res.points
    assert p.reference_digits == 100 + to.REFERENCE_EXTRA_DIGITS
    assert p.faithful_gap < 1e-80


# ----------------------------------------------------------------------------------------------- region ------

def test_region_errors_follow_the_tolerance():
    res = to.measure_region(((0.05, 84.8), (-0.08, 118.0)), (1e-3, 1e-12), (10, 200), timing_grid=3)
    assert res.status == to.COMPLETED
    assert len(res.boundaries) == 3  # r_max at the Fig. 2 point, both ends of the wedge interval
    for b in res.boundaries:
        assert abs(b.r_float64 - b.r_reference) < 1e-13
    by = {(s.tol, s.scan): s for s in res.settings}
    for (tol, scan), s in by.items():
        assert s.wall_s > 0 and s.found + s.missed == 3
        if s.found:
            # a boundary is the midpoint of a bracket of width <= tol: within tol/2 of the float64 boundary, which
            # is within 1e-13 of the reference (above)
            assert s.max_error <= tol / 2 + 1e-13
    assert by[(1e-3, 10)].missed == 2  # the wedge (0.0085, 0.0302) lies inside one scan cell of width 0.1
    assert by[(1e-12, 200)].missed == 0


# ------------------------------------------------------------------------------------------ Monte Carlo ------

@pytest.mark.jit
def test_monte_carlo_figure_draws_every_point():
    from collapsecli.plot.tradeoff import monte_carlo_figure

    res = to.measure_monte_carlo(trials=(1_000, 5_000), gaps=(1e-12, 1e-14), verify_trials=5_000, verify_max=2)
    fig = monte_carlo_figure(res)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 1
    assert len(fig.axes[0].lines[0].get_xdata()) == 2


def test_monte_carlo_trials_and_criterion():
    res = to.measure_monte_carlo(trials=(2_000, 20_000), gaps=(1e-12,), verify_trials=5_000, verify_max=3,
                                 budget_s=30.0)
    assert res.status == to.COMPLETED
    small, large = res.trials
    assert small.ci_width > large.ci_width > 0
    assert small.p_low <= small.p <= small.p_high
    (c,) = res.criterion
    assert c.checked == min(c.collapsed, 3) and c.real + c.false_alarms + c.undecided == c.checked
    assert c.verify_s > 0


# -------------------------------------------------------------------------------------------- many-body ------

@pytest.mark.jit
def test_many_body_thresholds_below_the_engine_minimum_use_the_raw_engine():
    from collapsecli.core import many_body as mb

    res = to.measure_many_body(thresholds=(1e-10, 1e-16), n=256, seeds=1, max_cpp=300.0, budget_s=60.0)
    assert res.status == to.COMPLETED
    accepted = {p.gap_threshold: p.accepted for p in res.points}
    assert accepted == {1e-10: True, 1e-16: 1e-16 >= getattr(mb, "MIN_THRESHOLD", 0.0)}
    for r in res.runs:
        assert r.status in ("collapsed", "max_collisions", "precision_lost", "max_events")
        if math.isfinite(r.trigger_gap):
            assert r.trigger_gap < r.gap_threshold
    assert 1e-16 < res.resolution < 1e-14


# ------------------------------------------------------------------------------------- settings and CLI ------

def test_settings_validation():
    assert to.TradeoffSettings(charts=("Region", "precision", "region")).charts == ("region", "precision")
    with pytest.raises(ParameterError):
        to.TradeoffSettings(charts=("speed",))
    with pytest.raises(ParameterError):
        to.TradeoffSettings(budget_s=-1.0)
    assert to.TradeoffSettings(quick=True).budget == to.QUICK_BUDGET_S


def test_command_writes_csv_figures_and_metadata(tmp_path, capsys):
    out = tmp_path / "t"
    with pytest.raises(SystemExit) as exc:
        main(["tradeoff", "--charts", "precision", "--quick", "--budget", "3", "--out", str(out), "-q",
              "--format", "csv"])
    assert exc.value.code == 0
    for name in ("precision.csv", "precision.png", "summary.csv", "validity.csv", "metadata.json"):
        assert (out / name).is_file(), name
    meta = json.loads((out / "metadata.json").read_text())
    assert meta["parameters"]["charts"] == ["precision"]
    assert "machine" in json.dumps(meta)
    stdout = capsys.readouterr().out
    assert stdout.startswith("chart,point,cost_s,cost,quantity,value")
    assert "precision,fig2 float64 kernel" in stdout


def test_command_rejects_an_unknown_chart(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["tradeoff", "--charts", "speed"])
    assert exc.value.code == 2
    assert "--charts" in capsys.readouterr().err


@pytest.mark.slow
def test_full_run_reproduces_the_validity_table():
    """The full measurement (``collapse tradeoff``, ~2-5 min) reproduces the README's validity table."""
    res = to.run_tradeoff(to.TradeoffSettings())
    assert res.status == to.COMPLETED
    prec = {(p.case, p.arithmetic): p for p in res.precision.points}
    for case in to.PRECISION_CASES:
        f64 = prec[(case, "float64 kernel")]
        assert FLOAT64_FAITHFUL_LIMIT / 100 < f64.faithful_gap < 1e-7 and f64.final_gap < FLOAT64_FLOOR
        for digits in (20, 30, 50, 100):
            p = prec[(case, f"mpmath {digits}")]
            # D digits resolve gaps ~10^(2-D); FAITHFUL_RTOL costs 6 of them; allow two more for accumulation
            assert p.faithful_gap < 10.0 ** (2 - digits + 6 + 2), (case, digits, p.faithful_gap)
    finest = min(res.region.settings, key=lambda s: (s.tol, -s.scan))
    assert finest.missed == 0 and finest.max_error < 1e-14
    crit = {c.gap_threshold: c for c in res.monte_carlo.criterion}
    assert all(crit[g].precision_lost == 0 for g in (1e-8, 1e-10, 1e-12, 1e-13))
    assert crit[1e-14].precision_lost > 0
    below = [m for m in res.many_body.points if not m.accepted]
    # below the engine's minimum threshold every raw trigger has a gap float64 does not resolve
    assert below and all(m.unresolved_triggers == m.raw_triggers for m in below)
