"""Stability of the linear theory where it is hardest: near modulus ties, double roots, theta = 0 and 120 degrees,
eta -> 1, r -> 0 and r -> 1. The float64 classification (:func:`collapsecli.core.linear_recursion.analyse`) must
agree with a 50-digit recomputation (:func:`collapsecli.core.region.verdict_reference`).

Near a boundary of the collapse set, "agree" means: at points farther from the 50-digit boundary than the float64
resolution band, the verdicts are equal; inside the band the float64 verdict must be one of the two verdicts on
either side of the boundary (it is then the exact verdict of a problem within round-off of the given one) or
'dominant_not_unique' (a modulus tie within the float64 tie band, the criterion's named answer there).
"""

from __future__ import annotations

import math

import mpmath
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from collapsecli.core import linear_recursion as lr
from collapsecli.core import region as rg
from collapsecli.core.params import CollisionParams

#: Digits of the reference.
DPS = 50
#: Resolution band of a float64 boundary in r: the measured float64 boundaries of the cases below lie within
#: ~1e-15 of the 50-digit ones (eigenvalues backward stable to a few ulp, divided by |d(modulus gap)/dr| ~ 0.1-1),
#: except the tie of the tangential pair near +-1 (the refined offsets mu, nu: their difference moves by
#: ~(1 - eta) per unit r; measured 3.8e-13 at eta = 0.9, theta = 40). 1e-11 covers both with margin and still
#: tests every offset >= 1e-10 exactly.
BAND = 1e-11
#: Offsets from a boundary (relative to the boundary's location scale, here units of r or degrees) at which
#: float64 must agree exactly; and the offset inside the band where either side's verdict is accepted.
OFFSETS = (1e-2, 1e-4, 1e-7, 1e-10)
INSIDE = 1e-14


def verdict(r, eta, inertia, theta):
    return lr.analyse(CollisionParams(float(r), float(eta), float(inertia)), float(theta)).code


def reference(r, eta, inertia, theta):
    return rg.verdict_reference(r, eta, inertia, theta, dps=DPS)


#: Width to which the 50-digit boundary is bisected: a hundredth of BAND, so s* +- BAND lie on the two sides and the
#: exact checks at offsets >= 1e-10 sit at least 1e-10 - 1e-13 from the true boundary. (Was 1e-16: 10 more mpmath
#: steps per boundary that no check needs; the tests that compare the boundary itself to a closed form ask for
#: their own tolerance.)
BISECT_TOL = 1e-13
#: Half-width of the bracket around the float64 boundary handed to the 50-digit bisection (its ends are checked in
#: 50 digits first; a float64 boundary farther off than this falls back to the whole bracket). Starting there
#: instead of from the 1e-4 brackets below halves the mpmath evaluations.
SEED_HALF_WIDTH = 1e-8


def _float64_boundary(point, a, b, width=SEED_HALF_WIDTH / 4):
    """Where the float64 verdict 'collapse possible' changes between a and b (bisection to ``width``), or None."""
    def inside(s):
        return verdict(*point(s)) == lr.POSSIBLE

    ia = inside(a)
    if ia == inside(b):
        return None
    while b - a > width:
        m = 0.5 * (a + b)
        if inside(m) == ia:
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def _bisect(point, a, b, tol=BISECT_TOL):
    """Boundary of the 50-digit 'collapse possible' verdict in the parameter s of ``point(s) -> (r, eta, I, theta)``
    between a and b (verdicts must differ at the ends), to ``tol``. The bisection starts from a bracket of
    +-SEED_HALF_WIDTH around the float64 boundary when both its ends check out in 50 digits."""
    def inside(s):
        return reference(*point(s)) == lr.POSSIBLE

    with mpmath.workdps(DPS):
        seed = _float64_boundary(point, float(a), float(b))
        if seed is not None and b - a > 4 * SEED_HALF_WIDTH:
            lo, hi = mpmath.mpf(seed) - SEED_HALF_WIDTH, mpmath.mpf(seed) + SEED_HALF_WIDTH
            if a < lo and hi < b and inside(lo) != inside(hi):
                a, b = lo, hi
        a, b = mpmath.mpf(a), mpmath.mpf(b)
        ia, ib = inside(a), inside(b)
        assert ia != ib, f"no change of the reference verdict between {a} and {b}"
        while b - a > tol:
            m = (a + b) / 2
            if inside(m) == ia:
                a = m
            else:
                b = m
        return float((a + b) / 2)


def check_around(point, s_star, scale=1.0, band=BAND):
    """float64 against 50 digits at s* +- offsets (exact) and s* +- INSIDE (either side's verdict)."""
    lo = [reference(*point(s_star - band * scale)), reference(*point(s_star + band * scale))]
    for d in OFFSETS:
        if d <= band:
            continue
        for s in (s_star - d * scale, s_star + d * scale):
            p = point(s)
            if not (0.0 <= p[0] <= 1.0 and 0.0 <= p[3] <= 180.0):
                continue  # outside the domain
            assert verdict(*p) == reference(*p), f"float64 {lr.VERDICTS[verdict(*p)]} vs 50 digits " \
                                                f"{lr.VERDICTS[reference(*p)]} at (r, eta, I, theta) = {p}"
    for s in (s_star - INSIDE * scale, s_star, s_star + INSIDE * scale):
        p = point(s)
        allowed = set(lo) | {lr.TIE, reference(*p)}  # a tie within the tie band is the honest verdict there
        assert verdict(*p) in allowed, f"float64 {lr.VERDICTS[verdict(*p)]} inside the band at {p}; sides: {lo}"


# (eta, theta, I, bracket in r, condition) - brackets from the float64 region; the boundaries are recomputed in
# mpmath by the test. The conditions name the kind of degeneracy at the boundary.
R_BOUNDARIES = [
    (0.15, 0.0, 1.5, (0.0374, 0.0375), "modulus tie +x/-x (negative takes over) at theta = 0"),
    (-0.08, 118.0, 1.5, (0.0084, 0.0085), "modulus tie, lower end of the erratum-4 wedge"),
    (-0.08, 120.0, 1.5, (0.0192, 0.0193), "modulus tie at theta = 120"),
    (-0.08, 120.0, 1.5, (0.0290, 0.0291), "lambda^3 = r at theta = 120"),
    (0.9, 40.0, 1.5, (0.2356, 0.2357), "tie of the tangential pair near +-1"),
    (-0.2, 0.0, 1.5, (0.0304, 0.0305), "complex pair takes over at theta = 0"),
    (-0.15, 30.0, 1.5, (0.0507, 0.0508), "complex pair takes over"),
    (-0.15, 90.0, 1.5, (0.0085, 0.0086), "double root (two real eigenvalues merge)"),
    (-0.1, 95.0, 0.5, (0.0126, 0.0127), "complex takes over, I = 0.5"),
    (1.0, 0.0, 1.5, (0.0557, 0.0558), "nonrotating collinear: 9 - 4 sqrt(5)"),
    (0.999, 60.0, 1.5, (0.9987, 0.9989), "lambda^3 = r at eta -> 1 and r -> 1"),
    (1 - 1e-8, 45.0, 1.5, (0.99999998, 0.99999999), "lambda^3 = r at 1 - eta = 1e-8, r -> 1"),
]


@pytest.mark.parametrize("eta, theta, inertia, bracket, what", R_BOUNDARIES, ids=[c[-1] for c in R_BOUNDARIES])
def test_classification_near_r_boundaries(eta, theta, inertia, bracket, what):
    def point(r):
        return (r, eta, inertia, theta)

    r_star = _bisect(point, *bracket)
    check_around(point, r_star)


def test_nonrotating_collinear_boundary_is_9_minus_4_sqrt5():
    """The reference itself: the nonrotating collinear threshold is 9 - 4 sqrt(5) (DESIGN.md erratum 5)."""
    r_star = _bisect(lambda r: (r, 1.0, 1.5, 0.0), 0.0557, 0.0558, tol=1e-16)
    assert r_star == pytest.approx(9 - 4 * math.sqrt(5), abs=1e-15)


#: eta -> 1: the tie of the eigenvalues near +1 and -1 moves to the critical angle of corrected eq. (11),
#: 40.5 degrees for I = 1.5 (DESIGN.md erratum 1); the boundary is located in theta.
ETA_TO_ONE = [1 - 1e-2, 1 - 1e-4, 1 - 1e-6, 1 - 1e-8]


@pytest.mark.parametrize("eta", ETA_TO_ONE)
def test_classification_near_the_critical_angle_as_eta_goes_to_one(eta):
    def point(theta):
        return (0.5, eta, 1.5, theta)

    theta_star = _bisect(point, 39.0, 42.0)
    assert theta_star == pytest.approx(lr.critical_angle(1.5), abs=2.0)
    check_around(point, theta_star)


def test_critical_angle_is_the_eta_to_one_limit():
    """At 1 - eta = 1e-8 the 50-digit tie sits at the corrected eq. (11) angle to first order in 1 - eta."""
    theta_star = _bisect(lambda th: (0.5, 1 - 1e-8, 1.5, th), 39.0, 42.0, tol=1e-12)
    assert theta_star == pytest.approx(lr.critical_angle(1.5), abs=1e-5)


# Exact special values: theta = 0 and 120, eta = 1 and -1, r -> 0 and r = 0, r -> 1 and r = 1. Away from the
# boundaries (both neighbours at +-BAND have the same reference verdict) float64 must agree exactly.
SPECIAL_R = [0.0, 1e-300, 1e-100, 1e-16, 1e-8, 1e-3, 0.05, 0.3, 0.7, 1 - 1e-3, 1 - 1e-8, 1 - 1e-15, 1.0]
SPECIAL_ETA = [-1.0, -0.5, -0.1, 0.0, 0.05, 0.5, 0.9, 1 - 1e-6, 1 - 1e-12, 1.0]
SPECIAL_THETA = [0.0, 1e-9, 40.5, 84.8, 120.0 - 1e-9, 120.0]


def _agrees_or_is_at_a_boundary(r, eta, inertia, theta):
    f, ref = verdict(r, eta, inertia, theta), reference(r, eta, inertia, theta)
    if f == ref:
        return True
    sides = {reference(min(1.0, max(0.0, r + s * BAND)), eta, inertia, theta) for s in (-1, 1)}
    return len(sides | {ref}) > 1 and f in sides | {ref, lr.TIE}


@pytest.mark.parametrize("theta", SPECIAL_THETA)
def test_special_values_agree_with_fifty_digits(theta):
    bad = [(r, eta, theta) for r in SPECIAL_R for eta in SPECIAL_ETA
           if not _agrees_or_is_at_a_boundary(r, eta, 1.5, theta)]
    assert not bad, f"float64 verdict differs from 50 digits at (r, eta, theta) = {bad[:5]}"


@pytest.mark.parametrize("inertia", [0.4, 0.5, 1.0, 1.5, 10.0])
def test_theta_zero_and_120_for_several_bodies(inertia):
    bad = [(r, eta, th) for th in (0.0, 120.0) for r in (0.0, 0.01, 0.04, 0.1, 0.5, 1.0)
           for eta in (-1.0, -0.2, 0.0, 0.3, 0.99, 1.0) if not _agrees_or_is_at_a_boundary(r, eta, inertia, th)]
    assert not bad, f"float64 verdict differs from 50 digits at (r, eta, theta) = {bad[:5]}"


def test_r_zero_is_degenerate_but_consistent():
    """r = 0: the normal velocity dies in one collision; both arithmetics see the same degenerate spectrum."""
    for theta in (0.0, 45.0, 90.0, 120.0):
        for eta in (-1.0, 0.0, 0.5, 1.0):
            assert verdict(0.0, eta, 1.5, theta) == reference(0.0, eta, 1.5, theta), (eta, theta)


#: Within a few ulp of eta = 1 the float64 roots near +-1 are off by more than 1 - eta itself; the pair is then
#: refined from the offsets' eps -> 0 limit (linear_recursion.UNRESOLVED_EPS), and any modulus tie float64 still
#: cannot split climbs to 50 digits (climbed_verdict). The property tests below stay outside that band; the tests
#: right here cover it.
ETA_ULP_BAND = 1e-14
ULP_ETAS = [1 - 1e-15, 1 - 5e-16, 1 - 2.2e-16, 0.9999999999999999]


@pytest.mark.parametrize("r, eta, inertia, theta", [(0.005, 1 - 1e-15, 1.5, 0.0), (0.185, 1 - 1e-15, 0.5, 30.0),
                                                    (0.005, 0.9999999999999999, 0.5, 100.0)])
def test_eta_within_a_few_ulp_of_one(r, eta, inertia, theta):
    """Formerly strict xfails ('dominant_not_unique' where 50 digits give a definite verdict)."""
    a = lr.analyse(CollisionParams(float(r), float(eta), float(inertia)), float(theta))
    assert a.code == reference(r, eta, inertia, theta) != lr.TIE
    assert lr.climbed_verdict(r, eta, inertia, theta) == a.code  # the climb agrees where it is not needed


@pytest.mark.parametrize("theta", [0.0, 30.0, 40.0, 60.0, 100.0])
@pytest.mark.parametrize("inertia", [0.5, 1.5])
def test_ulp_band_of_eta_one_on_a_grid(theta, inertia):
    """The band of the former xfail (measured then: 10-39 ties of 46 points per angle at 1 - eta = 1e-15 ..
    1.1e-16; 108 of these 240 points tied): every point now agrees with 50 digits."""
    bad = [(r, eta) for eta in ULP_ETAS for r in (0.005, 0.05, 0.185, 0.3, 0.6, 0.9)
           if verdict(r, eta, inertia, theta) != reference(r, eta, inertia, theta)]
    assert not bad, f"float64 differs from 50 digits at (r, eta) = {bad[:5]}"


@pytest.mark.parametrize("eta", [1 - 1e-15, 0.9999999999999999])
def test_region_kernel_agrees_with_twin_in_the_ulp_band(eta):
    """The compiled region scan uses the same pair refinement: at 1 - eta of a few ulp it finds the twin's intervals
    (before: up to 8 spurious intervals ending in 'modulus_tie')."""
    for theta in (30.0, 100.0):
        fast = rg.collapse_intervals(eta, theta, 0.5, tol=1e-12, scan=200)
        slow = rg.collapse_intervals_twin(eta, theta, 0.5, tol=1e-12, scan=200)
        assert [(i.lo_condition, i.hi_condition) for i in fast] == [(i.lo_condition, i.hi_condition) for i in slow]
        for f, t in zip(fast, slow):
            assert f.r_lo == pytest.approx(t.r_lo, abs=1e-12) and f.r_hi == pytest.approx(t.r_hi, abs=1e-12)


@pytest.mark.parametrize("eta, theta, inertia, bracket", [(0.15, 0.0, 1.5, (0.0374, 0.0375)),
                                                          (-0.08, 120.0, 1.5, (0.0192, 0.0193))])
def test_float64_ties_at_a_boundary_are_climbed(eta, theta, inertia, bracket):
    """Within ~1e-15 of a modulus-tie boundary float64 ties (verdict TIE without the climb); analyse() climbs there
    and gives the 50-digit verdict at every such point."""
    r_star = rg.boundary_reference(eta, theta, inertia, *bracket, tol=1e-17)
    points = [r_star + k * 2e-17 for k in range(-40, 41)]
    tied = [r for r in points if lr.counted_verdict(r, eta, inertia, theta, climb=False)[0] == lr.TIE]
    assert len(tied) >= 10  # measured: 67 and 68 of the 81 points
    for r in tied[::4]:
        a = lr.analyse(CollisionParams(r, eta, inertia), theta)
        assert a.code == reference(r, eta, inertia, theta) and lr.NOTE_CLIMBED in a.notes


def test_climb_only_on_ties(monkeypatch):
    """The fast path pays nothing: away from ties the climb is never called (it would raise here)."""
    def refuse(*args, **kwargs):
        raise AssertionError("climbed without a tie")

    monkeypatch.setattr(lr, "climbed_verdict", refuse)
    for r in (0.01, 0.1, 0.5):
        for theta in (10.0, 40.5, 84.8, 119.0):
            for eta in (-0.5, 0.05, 0.9, 1 - 1e-8, 1.0):
                code = lr.analyse(CollisionParams(r, eta, 1.5), theta).code
                assert code != lr.TIE
                assert lr.NOTE_CLIMBED not in lr.analyse(CollisionParams(r, eta, 1.5), theta).notes


def test_true_tie_survives_the_climb():
    """An exact tie stays a tie one rung up: r = 0, eta = 0 at theta = 180 (formal continuation) has two roots of
    equal modulus in exact arithmetic (the 50-digit reference says so too)."""
    assert lr.counted_verdict(0.0, 0.0, 1.5, 180.0, climb=False)[0] == lr.TIE
    assert lr.climbed_verdict(0.0, 0.0, 1.5, 180.0) == lr.TIE == reference(0.0, 0.0, 1.5, 180.0)
    assert lr.analyse(CollisionParams(0.0, 0.0, 1.5), 180.0).code == lr.TIE


# Property test: random points near a float64 boundary; the verdict at a random offset (log-uniform 1e-3 .. 1e-9)
# must equal the 50-digit verdict there.
@settings(max_examples=25)
@given(eta=st.one_of(st.floats(-1.0, 1.0 - ETA_ULP_BAND), st.just(1.0)), theta=st.floats(0.0, 120.0),
       inertia=st.sampled_from([0.5, 1.5]),
       log_offset=st.floats(-9.0, -3.0), side=st.sampled_from([-1.0, 1.0]), which=st.integers(0, 7))
def test_property_random_points_near_boundaries(eta, theta, inertia, log_offset, side, which):
    intervals = rg.collapse_intervals(eta, theta, inertia, tol=1e-13, scan=200)
    ends = [r for iv in intervals for r, c in ((iv.r_lo, iv.lo_condition), (iv.r_hi, iv.hi_condition))
            if c not in ("r=0", "r=1")]
    if not ends:
        ends = [0.5]  # no interior boundary: test an ordinary point
    r = ends[which % len(ends)] + side * 10.0 ** log_offset
    if not 0.0 <= r <= 1.0:
        return
    assert _agrees_or_is_at_a_boundary(r, eta, inertia, theta), (r, eta, inertia, theta)


@settings(max_examples=25)
@given(r=st.one_of(st.floats(0.0, 1.0), st.floats(0.0, 1e-10), st.floats(1 - 1e-10, 1.0)),
       eta=st.one_of(st.floats(-1.0, 1.0 - ETA_ULP_BAND), st.floats(1 - 1e-9, 1.0 - ETA_ULP_BAND), st.just(1.0),
                     st.just(-1.0)),
       theta=st.one_of(st.floats(0.0, 120.0), st.just(0.0), st.just(120.0), st.floats(0.0, 1e-9)))
def test_property_random_extreme_points(r, eta, theta):
    assert _agrees_or_is_at_a_boundary(r, eta, 1.5, theta), (r, eta, theta)
