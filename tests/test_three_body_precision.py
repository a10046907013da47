"""Precision: float64 stops with precision_lost where it gives out; mpmath follows the collapse far deeper."""

import math

import mpmath
import numpy as np
import pytest

from collapsecli.core import precision
from collapsecli.core import three_body as tb
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import three_body as kb

EPS = float(np.finfo(float).eps)
FIG2 = CollisionParams(0.1, 0.05, 1.5)
FIG2_THETA = 84.8
NONROT = CollisionParams(0.05, 1.0, 1.5)
NONROT_THETA = 10.0
#: Fig. 2 accuracy at 50 digits (issue 4): the fit runs over ~30 collisions deep in the flat regime, where the
#: remaining deviations come from the subdominant modes (|lambda_2/lambda_1| ~ 0.5 per collision) and from gap
#: round-off at the 1e-46 threshold (~1e-4 relative, as in float64 at 1e-12): both far below 1e-6.
DIGITS50_RATIO_TOL = 1e-6


@pytest.fixture(scope="module")
def fig2_runs():
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA)
    past = tb.RunSettings(gap_threshold=0.0, max_collisions=10_000)  # no separation stop
    return {
        "float64": tb.run_three_body(FIG2, scene, past),
        "mp50": tb.run_three_body(FIG2, scene, tb.RunSettings(digits=50, gap_threshold=0.0, max_collisions=10_000)),
        "mp50_default": tb.run_three_body(FIG2, scene, tb.RunSettings(digits=50)),
    }


def test_float64_driven_past_its_limit_stops_precision_lost(fig2_runs):
    result = fig2_runs["float64"]
    assert result.status == "precision_lost"
    assert "use more --digits" in result.message
    # it stopped where float64 gives out (gaps ~1e-14), not earlier and not by a spurious fly-apart
    gaps = result.column("spectator_gap")
    assert 1e-16 < gaps[-1] < 1e-12


def test_fifty_digits_continue_past_that_point(fig2_runs):
    f64, mp = fig2_runs["float64"], fig2_runs["mp50"]
    assert mp.n_collisions > f64.n_collisions + 30
    assert mp.column("spectator_gap")[f64.n_collisions + 30] < 1e-35
    # 50 digits too ends by precision loss, ~35 decades deeper (no threshold), never by a fly-apart
    assert mp.status == "precision_lost"
    assert mp.column("spectator_gap")[-1] < 1e-45


def test_float64_rows_before_the_stop_are_right(fig2_runs):
    """Every row float64 did record agrees with the 50-digit run to round-off of its coordinates."""
    f64, mp = fig2_runs["float64"], fig2_runs["mp50"]
    n = f64.n_collisions
    assert np.array_equal(f64.column("pair"), mp.column("pair")[:n])
    scale = 2.0 + np.abs(f64.x).max()
    # gaps: absolute error of the positions, which grows by ~eps*S per move; 8 ulps of headroom per collision
    gap_error = np.abs(f64.column("spectator_gap") - mp.column("spectator_gap")[:n])
    assert np.all(gap_error <= 8 * EPS * scale * (np.arange(n) + 1))
    # velocities: a gap error dg shifts the collision time by dg/|V| and turns the normal by v_t dg / (2|V|) (v_t ~ 0.3,
    # the disks' tangential speed, does not decay): |dV| ~ v_t^2 dg / |V| reaches ~1e-12 absolute, 4e-7 relative, at
    # the floor (dg ~ 1e-16, V ~ 6e-6). 1e-6 relative bounds that; the early rows agree to round-off.
    np.testing.assert_allclose(f64.column("V_c"), mp.column("V_c")[:n], rtol=1e-6)
    np.testing.assert_allclose(f64.column("V_c")[:6], mp.column("V_c")[:6], rtol=1e-13)


def test_fig2_ratios_at_fifty_digits(fig2_runs):
    result = fig2_runs["mp50_default"]
    assert result.settings.gap_threshold == pytest.approx(1e-46)
    assert result.status == "collapsed"
    fit = result.fit
    assert fit.n_points >= 25
    for name, measured, theory in fit.rows():
        assert measured == pytest.approx(theory, abs=DIGITS50_RATIO_TOL), name


def test_nonrotating_ratios_at_fifty_digits_against_eq10():
    result = tb.run_three_body(NONROT, tb.eigenmode_scene(NONROT, NONROT_THETA), tb.RunSettings(digits=50))
    assert result.status == "collapsed"
    fit = result.fit
    c = math.cos(math.radians(fit.theta_deg))
    k_plus = (1 + NONROT.r) / 4 * c + math.sqrt(((1 + NONROT.r) / 4 * c) ** 2 - NONROT.r)  # eq. (10)
    assert fit.V_ratio == pytest.approx(k_plus, abs=DIGITS50_RATIO_TOL)
    assert fit.dt_ratio == pytest.approx(NONROT.r / k_plus ** 2, abs=DIGITS50_RATIO_TOL)
    assert fit.gap_ratio == pytest.approx(NONROT.r / k_plus, abs=DIGITS50_RATIO_TOL)


def test_mpmath_run_restores_the_working_precision():
    before = mpmath.mp.dps
    tb.run_three_body(FIG2, tb.eigenmode_scene(FIG2, FIG2_THETA), tb.RunSettings(digits=30))
    assert mpmath.mp.dps == before


def test_unit_roundoff_scales_with_digits():
    assert tb.unit_roundoff(float) == EPS
    with mpmath.workdps(50):
        assert float(tb.unit_roundoff(mpmath.mpf)) == pytest.approx(2.0 ** (1 - mpmath.mp.prec))
        assert float(tb.unit_roundoff(mpmath.mpf)) < 1e-49


def test_the_floor_check_never_fires_on_resolved_gaps(rng):
    """Inelastic random scenes with the default threshold: float64 runs end collapsed/flew apart, not lost."""
    params = CollisionParams(0.3, 0.0, 1.5)
    statuses = set()
    for _ in range(300):
        x = rng.uniform(-3, 3, size=(3, 2))
        d = x[:, None] - x[None]
        if (np.sqrt((d ** 2).sum(-1)) + 10 * np.eye(3)).min() < 2.0:
            continue
        v = -x + 0.3 * rng.normal(size=(3, 2))
        result = tb.run_three_body(params, tb.Scene(x, v, rng.normal(size=3)))
        statuses.add(result.status)
    assert statuses <= {"flew_apart", "collapsed"}


# ---------------------------------------------------------------------------------------------------------------
# Choosing the digits
# ---------------------------------------------------------------------------------------------------------------

def test_scaled_threshold():
    assert precision.scaled_threshold(None) == 1e-12
    assert precision.scaled_threshold(16) == 1e-12
    assert precision.scaled_threshold(50) == pytest.approx(1e-46)
    assert precision.scaled_threshold(100) == pytest.approx(1e-96)


def test_digits_for_threshold_round_trips():
    assert precision.digits_for_threshold(1e-12) is None
    assert precision.digits_for_threshold(1e-3) is None
    for digits in (20, 50, 100, 300):
        assert precision.digits_for_threshold(precision.scaled_threshold(digits)) == digits
    assert precision.digits_for_threshold(1e-13) == 17
    with pytest.raises(ParameterError):
        precision.digits_for_threshold(1e-320)
    with pytest.raises(ParameterError):
        precision.digits_for_threshold(0.0)


def test_resolve_precision():
    assert precision.resolve_precision(None, None) == (None, 1e-12)
    assert precision.resolve_precision("float64", 1e-10) == (None, 1e-10)
    assert precision.resolve_precision("auto", None) == (None, 1e-12)
    assert precision.resolve_precision("auto", 1e-30) == (34, 1e-30)
    digits, threshold = precision.resolve_precision("50", None)
    assert digits == 50 and threshold == pytest.approx(1e-46)
    assert precision.resolve_precision("50", 0.0) == (50, 0.0)
    for bad in ("fifty", "5", "301", "2.5"):
        with pytest.raises(ParameterError, match="digits"):
            precision.resolve_precision(bad, None)
    with pytest.raises(ParameterError, match="gap"):
        precision.resolve_precision("float64", -1.0)


def test_kernel_constants_match_the_documented_floor():
    """The float64 floor ~32 eps S is below the default threshold by about two decades (DESIGN.md section 4)."""
    floor = kb.GAP_FLOOR_ULPS * EPS * (2.0 + 1.0)
    assert 1e-14 < floor < 1e-13
    assert precision.FLOAT64_THRESHOLD / floor > 30


#: 100 digits: the same two error sources as at 50 digits, both pushed ~50 decades further down; what is left is
#: the gap round-off at the 1e-96 threshold (~1e-4 relative at the last points), averaged by a ~65-point fit.
DIGITS100_RATIO_TOL = 1e-8


def test_fig2_ratios_at_hundred_digits():
    result = tb.run_three_body(FIG2, tb.eigenmode_scene(FIG2, FIG2_THETA), tb.RunSettings(digits=100))
    assert result.status == "collapsed" and result.column("spectator_gap")[-1] < 1e-90
    for name, measured, theory in result.fit.rows():
        assert measured == pytest.approx(theory, abs=DIGITS100_RATIO_TOL), name
