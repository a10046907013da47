"""The collapse region (Fig. 3): kernel vs twin, boundaries vs an mpmath bisection, the paper's claims."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from collapsecli.core import linear_recursion as lr
from collapsecli.core import region as rg
from collapsecli.core.errors import ParameterError
from collapsecli.kernels import linear as kl
from collapsecli.kernels.jit import jit_disabled

#: Region boundaries vs the 50-digit bisection: the issue's figure. The float64 boundaries are bisection
#: midpoints (error <= tol/2 = 5e-10) of a verdict that is exact up to ~1e-15/|dm/dr| (module docstring of
#: core.region); with the tangential pair refined by offsets this stays below ~1e-10 down to 1 - eta = 1e-4.
BOUNDARY_ATOL = 1e-8
#: Half-width of the bracket handed to the mpmath bisection around a float64 boundary.
BRACKET = 1e-6
#: Kernel vs twin: the same algorithm on different eigensolvers (companion QR vs LAPACK on the recursion matrix);
#: their verdicts differ only within round-off of a crossing, so ends agree to the bisection tolerance.
TWIN_ATOL = 1e-9
#: Companion QR backward error: the polynomial rebuilt from the computed roots vs the input coefficients,
#: relative to 1 + max|a_k| (a few ulp per operation of a backward-stable solver).
POLY_BACKWARD_RTOL = 64 * np.finfo(float).eps


def test_codes_are_shared():
    for name in ("POSSIBLE", "COMPLEX", "NEGATIVE", "TIE", "CUBE", "NOT_BELOW_ONE", "ZERO"):
        assert getattr(kl, name) == getattr(lr, name)
    assert lr.NEAR_ONE == kl.NEAR_ONE and lr.PAIR_NEWTON_STEPS == kl.PAIR_NEWTON_STEPS


def _poly_from_roots(z):
    return np.real(np.poly(z))


def test_companion_qr_is_backward_stable(rng):
    h, wr, wi = np.empty((4, 4)), np.empty(4), np.empty(4)
    cases = [rng.normal(size=4) * rng.choice([0.1, 1.0, 3.0]) for _ in range(300)]
    cases += [np.poly([0.5, 0.5, -0.3, 0.1])[1:], np.poly([1.0, -1.0, 0.2 + 0.3j, 0.2 - 0.3j]).real[1:],
              np.poly([0.7, 0.7, 0.7, 0.7])[1:], np.zeros(4), np.poly([0.0, 0.0, 0.4, -0.9])[1:]]
    for a in cases:
        assert kl.companion_eigenvalues(*a, h, wr, wi) == 0
        z = wr + 1j * wi
        # conjugate pairs exact, real roots exactly real
        for j in range(4):
            if wi[j] != 0.0:
                assert np.any((wr == wr[j]) & (wi == -wi[j]))
        scale = 1.0 + np.max(np.abs(a))
        np.testing.assert_allclose(_poly_from_roots(z)[1:], a, rtol=0, atol=POLY_BACKWARD_RTOL * scale ** 2)


def test_companion_qr_matches_numpy_for_separated_roots(rng):
    h, wr, wi = np.empty((4, 4)), np.empty(4), np.empty(4)
    for _ in range(200):
        a = rng.normal(size=4)
        ref = np.roots([1.0, *a])
        if min(abs(x - y) for i, x in enumerate(ref) for y in ref[i + 1:]) < 1e-2:
            continue
        kl.companion_eigenvalues(*a, h, wr, wi)
        got = wr + 1j * wi
        assert all(np.min(np.abs(got - x)) < 1e-12 for x in ref)


def test_classification_kernel_matches_core(rng):
    def random_roots():
        kind = rng.integers(5)
        x = rng.uniform(-1.2, 1.2, size=4)
        if kind == 0:
            return x.astype(complex)
        if kind == 1:  # a conjugate pair
            return np.array([x[0], x[1], complex(x[2], x[3]), complex(x[2], -x[3])])
        if kind == 2:  # +x and -x: a modulus tie
            return np.array([x[0], -x[0], x[2], x[3]], dtype=complex)
        if kind == 3:  # a real root and a pair of the same modulus
            m = abs(x[0])
            phi = rng.uniform(0.1, 3.0)
            return np.array([x[0], x[1] * 0.1, m * np.exp(1j * phi), m * np.exp(-1j * phi)])
        return np.array([x[0], x[0], x[2], x[3]], dtype=complex)  # a double root

    for _ in range(2000):
        z = random_roots()
        r = rng.uniform(0, 1)
        code, _ = kl.classify_roots(tuple(z.real), tuple(z.imag), 4, r, lr.TIE_RTOL)
        assert code == lr.classify(list(z), r)


def test_tangential_pair_offsets_are_accurate():
    import mpmath

    for eps in (1e-2, 1e-4, 1e-7):
        r, theta, inertia = 0.6, 50.0, 1.5
        eta = 1 - eps
        roots = np.linalg.eigvals(lr.recursion_matrix(lr.CollisionParams(r, eta, inertia), theta))
        ip, im, mu, nu = lr.tangential_pair(r, eta, inertia, math.cos(math.radians(theta)), roots)
        ref = lr.eigenvalues_reference(lr.CollisionParams(r, eta, inertia), theta, dps=50)
        with mpmath.workdps(50):
            plus = max(ref, key=lambda z: mpmath.re(z))
            minus = min(ref, key=lambda z: mpmath.re(z))
            e = 1 - mpmath.mpf(eta)
            # the offsets to relative round-off (the plain roots only have them to ~1e-16 absolute)
            assert abs(mu - float((1 - plus) / e)) <= 1e-13 * mu
            assert abs(nu - float((1 + minus) / e)) <= 1e-13 * nu
            # and the kernel's refinement gives the same offsets
            _, _, kmu, knu, ok, _ = kl.tangential_pair(eta, math.cos(math.radians(theta)), inertia, r,
                                                       tuple(roots.real), tuple(roots.imag), kl.NEAR_ONE)
            assert ok and abs(kmu - mu) <= 1e-14 * mu and abs(knu - nu) <= 1e-14 * nu


SPECIAL_POINTS = [  # (eta, theta): one of each kind of boundary and the special rules
    (0.05, 84.8),  # Fig. 2
    (-0.19, 88.0),  # double root
    (-0.075, 119.0),  # erratum 4 wedge: r_lo > 0 (negative eigenvalue below)
    (0.99, 40.5), (0.999, 40.5), (0.9999, 40.5),  # modulus ties near eta -> 1 (+-1 pair)
    (0.3, 40.0), (0.6, 100.0), (-0.2, 30.0),  # complex / cube ends
    (1.0, 0.0), (1.0, 30.0),  # nonrotating
    (0.5, 0.0), (-0.05, 180.0),  # theta = 0 rule; exact degeneracy at theta = 180
]


@pytest.mark.parametrize("eta,theta", SPECIAL_POINTS)
def test_kernel_matches_twin(eta, theta):
    a = rg.collapse_intervals(eta, theta, 1.5)
    b = rg.collapse_intervals_twin(eta, theta, 1.5)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert abs(x.r_lo - y.r_lo) <= TWIN_ATOL and abs(x.r_hi - y.r_hi) <= TWIN_ATOL
        assert (x.lo_condition, x.hi_condition) == (y.lo_condition, y.hi_condition)


def test_kernel_matches_twin_random(rng):
    for _ in range(12):
        eta, theta, inertia = rng.uniform(-1, 1), rng.uniform(0, 180), rng.uniform(0.3, 3)
        a = rg.collapse_intervals(eta, theta, inertia, scan=50)
        b = rg.collapse_intervals_twin(eta, theta, inertia, scan=50)
        assert [(x.lo_condition, x.hi_condition) for x in a] == [(y.lo_condition, y.hi_condition) for y in b]
        for x, y in zip(a, b):
            assert abs(x.r_lo - y.r_lo) <= TWIN_ATOL and abs(x.r_hi - y.r_hi) <= TWIN_ATOL


def _check_against_mpmath(eta, theta, inertia=1.5):
    checked = 0
    for iv in rg.collapse_intervals(eta, theta, inertia):
        for value, cond in ((iv.r_lo, iv.lo_condition), (iv.r_hi, iv.hi_condition)):
            if cond in ("r=0", "r=1"):
                where = 0.0 if cond == "r=0" else 1.0
                assert value == where
                assert rg.verdict_reference(where, eta, inertia, theta) == lr.POSSIBLE
                continue
            ref = rg.boundary_reference(eta, theta, inertia, value - BRACKET, value + BRACKET)
            assert abs(value - ref) <= BOUNDARY_ATOL, (eta, theta, cond, value, ref)
            checked += 1
    return checked


@pytest.mark.mpmath_reference  # the kernel side is test_kernel_matches_twin's (same points) in the no-JIT pass
@pytest.mark.parametrize("eta,theta", [p for p in SPECIAL_POINTS if p[1] < 180])
def test_boundaries_match_mpmath_bisection(eta, theta):
    _check_against_mpmath(eta, theta)


@pytest.mark.mpmath_reference
def test_boundaries_match_mpmath_on_fig3_sample(rng):
    checked = 0
    for _ in range(8):
        eta, theta = round(rng.uniform(-0.3, 1.0), 3), round(rng.uniform(0, 120), 2)
        checked += _check_against_mpmath(eta, theta)
    assert checked >= 3


def test_paper_numbers_nonrotating_erratum5():
    (iv,) = rg.collapse_intervals(1.0, 0.0, 1.5)
    assert iv.r_lo == 0.0 and iv.hi_condition == "lambda^3=r"
    assert iv.r_hi == pytest.approx(9 - 4 * math.sqrt(5), abs=1e-9)  # 0.0557, the paper's number
    assert iv.r_hi < 7 - 4 * math.sqrt(3)  # the reality threshold of k+- alone is not the border


def test_fig2_point_is_inside():
    ivs = rg.collapse_intervals(0.05, 84.8, 1.5)
    assert any(iv.r_lo <= 0.1 < iv.r_hi for iv in ivs)


def test_grid_validation():
    with pytest.raises(ParameterError) as info:
        rg.RegionGrid([1.5], [10.0])
    assert info.value.name == "eta"
    with pytest.raises(ParameterError) as info:
        rg.RegionGrid([0.5], [190.0])
    assert info.value.name == "theta"
    with pytest.raises(ParameterError) as info:
        rg.RegionGrid([0.5], [10.0], tol=0.0)
    assert info.value.name == "tol"
    with pytest.raises(ParameterError):
        rg.RegionGrid([0.5], [10.0], I="brick")


def test_chunking_does_not_change_results_and_interrupt_keeps_work():
    eta, theta = np.linspace(-0.2, 1.0, 7), np.array([0.0, 45.0, 90.0, 130.0])
    whole = rg.collapse_region(rg.RegionGrid(eta, theta, scan=40, chunk=1000))
    parts = rg.collapse_region(rg.RegionGrid(eta, theta, scan=40, chunk=3))
    assert np.array_equal(whole.n_intervals, parts.n_intervals)
    assert np.array_equal(whole.r_lo, parts.r_lo) and np.array_equal(whole.r_hi, parts.r_hi)
    assert whole.lo_condition == parts.lo_condition and whole.hi_condition == parts.hi_condition

    def stop_after_first(done, total):
        if done >= 3:
            raise KeyboardInterrupt

    cut = rg.collapse_region(rg.RegionGrid(eta, theta, scan=40, chunk=3), observer=stop_after_first)
    assert cut.status == "interrupted"
    flat = cut.n_intervals.ravel()
    assert np.array_equal(flat[:3], whole.n_intervals.ravel()[:3]) and np.all(flat[3:] == -1)


def test_threads_do_not_change_results(monkeypatch):
    """The scan runs on slices of the points in parallel threads: any number of threads gives the same bits, and
    the slices (views of the chunk's arrays) reuse the one compiled specialization of the kernel."""
    grid = rg.RegionGrid(np.linspace(-0.3, 1.0, 9), np.linspace(0.0, 150.0, 31), scan=20)
    monkeypatch.setattr(rg, "SLICE_POINTS", 16)  # 18 slices taken in turn by the threads
    runs = {}
    for threads in (1, 3):
        monkeypatch.setattr(rg, "compute_threads", lambda threads=threads: threads)
        runs[threads] = rg.collapse_region(grid)
    one, three = runs[1], runs[3]
    assert grid.size // rg.MIN_POINTS_PER_THREAD >= 3  # three slices really ran
    assert np.array_equal(one.n_intervals, three.n_intervals) and np.array_equal(one.r_max, three.r_max)
    assert np.array_equal(one.r_lo, three.r_lo) and np.array_equal(one.r_hi, three.r_hi)
    assert one.lo_condition == three.lo_condition and one.hi_condition == three.hi_condition
    if not jit_disabled():
        assert len(kl.region_intervals.signatures) == 1


def test_factors_apart_is_the_hypot_rule(rng):
    """The Newton path is kept when every cross distance of the two factors' roots is >= FACTOR_MIN_CROSS by
    hypot; the kernel decides on squared distances away from the threshold: the same verdict, also within an ulp
    of the threshold and for NaN."""
    t = kl.FACTOR_MIN_CROSS
    cases = []
    for _ in range(3000):
        wr, wi = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4) * rng.integers(0, 2, 4)
        if rng.random() < 0.5:  # put one cross distance at the threshold, to within a few ulp
            i, j = rng.integers(0, 2), rng.integers(2, 4)
            phi = rng.uniform(0, 2 * math.pi)
            d = t * (1 + rng.integers(-4, 5) * np.finfo(float).eps)
            wr[j], wi[j] = wr[i] + d * math.cos(phi), wi[i] + d * math.sin(phi)
        cases.append((wr, wi))
    cases.append((np.array([np.nan, 0.5, 0.1, 0.2]), np.zeros(4)))
    cases.append((np.array([0.3, 0.5, 0.3, 0.2]), np.zeros(4)))  # a shared root
    for wr, wi in cases:
        distances = [math.hypot(wr[i] - wr[j], wi[i] - wi[j]) for i in range(2) for j in range(2, 4)]
        rule = min((d for d in distances if not math.isnan(d)), default=math.inf) >= t
        assert kl._factors_apart(tuple(wr), tuple(wi)) == rule


def test_complex_modulus_is_hypot_within_two_ulp(rng):
    """The scan's modulus of a complex root, sqrt(x^2 + y^2) (rounding of two squares, a sum and a root: <= ~1.25
    ulp), is within 2 ulp of hypot (<= 1 ulp) at any scale: the squares' range guard hands tiny and huge parts to
    hypot. The tie band (16 ulp) is far wider."""
    scale = 10.0 ** rng.integers(-320, 308, 3000)
    x, y = rng.normal(size=3000) * scale, rng.normal(size=3000) * scale
    x = np.concatenate([x, [1e-200, 3e-170, 1e300, 0.6]])
    y = np.concatenate([y, [1e-200, 1e-171, 1e300, 0.8]])
    for a, b in zip(x.tolist(), y.tolist()):  # Python floats, as the kernel's scalars (no numpy warnings)
        if b == 0.0 or not math.isfinite(math.hypot(a, b)):
            continue
        ref = math.hypot(a, b)
        assert abs(kl._modulus(a, b) - ref) <= 2 * math.ulp(ref)


def test_real_modulus_without_hypot_is_exact(rng):
    """classify_roots takes |x| for a real root instead of hypot(x, 0): the same number (C99 Annex F)."""
    x = np.concatenate([rng.normal(size=200) * 10.0 ** rng.integers(-300, 300, 200), [0.0, -0.0, 5e-324, 1e308]])
    assert all(math.hypot(v, 0.0) == abs(v) and math.hypot(v, -0.0) == abs(v) for v in x)


#: Interval ends of the previous implementation of the scan (commit d87dd3e: Newton steps by a pivoted 4x4
#: elimination, a parallel=True kernel) on 300 seeded random points (eta, theta, I) and 15 special points, at the
#: default scan and tol (written by that code; regenerate only when the algorithm is meant to change).
BEFORE = Path(__file__).parent / "data" / "region_before_scalar_newton.csv"


def _before_rows():
    with open(BEFORE, newline="") as handle:
        rows = list(csv.DictReader(handle))
    points = {}
    for row in rows:
        key = (float(row["eta"]), float(row["theta_deg"]), float(row["I"]))
        points.setdefault(key, [])
        if int(row["interval"]) >= 0:
            points[key].append(rg.Interval(float(row["r_lo"]), float(row["r_hi"]), row["lo_condition"],
                                           row["hi_condition"]))
    return points


@pytest.mark.jit
def test_scan_matches_the_previous_implementation(rng):
    """Same intervals and end conditions as before the scalar Newton step and the threaded kernel, ends within
    tol (the bisection's bracket; measured: bit-identical on the whole default Fig. 3 grid), and a sample of the
    ends against the 50-digit bisection."""
    points = _before_rows()
    checked = []
    for (eta, theta, inertia), before in points.items():
        now = rg.collapse_intervals(eta, theta, inertia)
        assert [(a.lo_condition, a.hi_condition) for a in now] == [(b.lo_condition, b.hi_condition) for b in before]
        for a, b in zip(now, before):
            assert abs(a.r_lo - b.r_lo) <= rg.DEFAULT_TOL and abs(a.r_hi - b.r_hi) <= rg.DEFAULT_TOL
            checked += [(eta, theta, inertia, value) for value, cond in ((a.r_lo, a.lo_condition),
                                                                        (a.r_hi, a.hi_condition))
                        if cond not in ("r=0", "r=1")]
    assert len(points) == 315 and len(checked) > 150
    for k in rng.choice(len(checked), size=8, replace=False):
        eta, theta, inertia, value = checked[k]
        ref = rg.boundary_reference(eta, theta, inertia, value - BRACKET, value + BRACKET)
        assert abs(value - ref) <= BOUNDARY_ATOL


def test_long_table_lists_every_computed_point():
    res = rg.collapse_region(rg.RegionGrid([0.05, 0.9], [20.0, 84.8, 150.0], scan=40))
    table = res.long_table()
    assert len(table["eta"]) == res.n_intervals.sum() + np.sum(res.n_intervals == 0)
    assert set(table["lo_condition"]) <= set(rg.CONDITIONS.values()) | {"none"}
    assert [a for t, a in zip(table["theta_deg"], table["allowed"])] == [t <= 120 for t in table["theta_deg"]]


# -- the paper's claims on a computed region (compiled; too slow as plain Python) ---------------------------

@pytest.fixture(scope="module")
def fig3():
    eta = np.round(np.concatenate([np.arange(-1.0, 0.96, 0.05), [0.99, 0.999, 0.9999, 1.0]]), 12)
    theta = np.arange(0.0, 181.0, 5.0)
    return rg.collapse_region(rg.RegionGrid(eta, theta, 1.5, scan=100))


def _row(res, eta):
    return int(np.argmin(np.abs(res.grid.eta - eta)))


def _col(res, theta):
    return int(np.argmin(np.abs(res.grid.theta_deg - theta)))


@pytest.mark.jit
def test_claim_i_r_arbitrarily_close_to_one(fig3):
    j = _col(fig3, 90)
    gaps = [1 - fig3.r_max[_row(fig3, e), j] for e in (0.9, 0.99, 0.999, 0.9999)]
    assert all(g2 < g1 / 5 for g1, g2 in zip(gaps, gaps[1:])) and gaps[-1] < 1e-3
    assert np.nanmax(fig3.r_max[fig3.grid.eta < 1]) > 0.999
    assert fig3.nonrotating_r_max.max() < 9 - 4 * math.sqrt(5) + 1e-9  # without rotation r < 0.056


@pytest.mark.jit
def test_claim_ii_collapse_beyond_90_degrees(fig3):
    cols = (fig3.grid.theta_deg > 90) & (fig3.grid.theta_deg <= 120)
    assert np.nanmax(fig3.r_max[:, cols]) > 0.9
    assert np.all(fig3.nonrotating_r_max[fig3.grid.theta_deg > 90] == 0)  # nonrotating: none beyond 90


@pytest.mark.jit
def test_claim_iii_no_continuity_to_nonrotating(fig3):
    near, one = _row(fig3, 0.9999), _row(fig3, 1.0)
    j60, j20 = _col(fig3, 60), _col(fig3, 20)
    assert fig3.r_max[near, j60] > 0.99 and fig3.r_max[one, j60] < 0.06  # much more collapse with friction
    assert fig3.r_max[near, j20] == 0 and fig3.r_max[one, j20] > 0  # and less at small angles
    assert np.array_equal(fig3.r_max[one], fig3.nonrotating_r_max)


@pytest.mark.jit
def test_claim_iv_prohibited_small_angles_large_eta(fig3):
    # slight friction (eta just below 1) prohibits collapse at small theta and allows it at large theta
    rows = (fig3.grid.eta >= 0.7) & (fig3.grid.eta < 1)
    small = fig3.grid.theta_deg <= 35
    large = (fig3.grid.theta_deg >= 45) & (fig3.grid.theta_deg <= 120)
    assert np.all(fig3.n_intervals[np.ix_(rows, small)] == 0)
    assert np.all(fig3.n_intervals[np.ix_(rows, large)] > 0)
    # the prohibited region is one of large eta: at theta = 20 collapse is possible for eta near 0
    j20 = _col(fig3, 20)
    assert fig3.n_intervals[_row(fig3, 0.0), j20] > 0 and fig3.n_intervals[_row(fig3, 0.6), j20] == 0


@pytest.mark.jit
def test_critical_angle_is_where_collapse_starts_as_eta_to_1():
    theta = np.round(np.arange(39.5, 41.5, 0.01), 6)
    res = rg.collapse_region(rg.RegionGrid([1 - 1e-4], theta, 1.5, scan=50))
    first = theta[np.argmax(res.n_intervals[0] > 0)]
    assert abs(first - lr.critical_angle(1.5)) < 0.02  # first order in 1 - eta
    assert res.critical_angle_deg == pytest.approx(40.5, abs=0.05)


@pytest.mark.jit
def test_erratum4_wedge_exists_and_is_real(fig3):
    wedge = np.nonzero(fig3.r_lo > 0)[0]
    assert wedge.size > 0
    k = wedge[0]
    eta, theta, r_lo = fig3.eta[k], fig3.theta_deg[k], fig3.r_lo[k]
    assert rg.verdict_reference(r_lo * 0.5, eta, 1.5, theta) != lr.POSSIBLE
    assert rg.verdict_reference(r_lo + 1e-6, eta, 1.5, theta) == lr.POSSIBLE


def _sweep_codes(eta, theta, rs, warm):
    wr, wi = np.empty(4), np.empty(4)
    f, have_f = (0.0, 0.0, 0.0, 0.0), False
    c = math.cos(math.radians(theta))
    codes = []
    for r in rs:
        if warm:
            code, f, have_f, _ = kl.point_code_warm(r, eta, c, 1.5, lr.TIE_RTOL, f, have_f)
        else:
            code, _, _ = kl.point_code(r, eta, c, 1.5, lr.TIE_RTOL, wr, wi)
        codes.append(code)
    return np.array(codes)


@pytest.mark.parametrize("eta,theta", [(-0.19, 88.0), (0.05, 84.8), (-0.075, 119.0), (0.3, 40.0),
                                       (0.999, 40.5), (-0.9, 150.0), (0.6, 100.0)])
def test_warm_started_factorization_gives_the_qr_verdicts(eta, theta):
    """The scan's fast path (Newton on a quadratic factorization from the previous r) must classify like the
    companion QR everywhere except within round-off of a verdict change."""
    rs = np.linspace(0.0, 1.0, 401)
    warm, cold = _sweep_codes(eta, theta, rs, True), _sweep_codes(eta, theta, rs, False)
    assert np.array_equal(warm, cold)


def test_warm_roots_are_backward_stable(rng):
    a = rng.normal(size=4)
    f, have_f = (0.0, 0.0, 0.0, 0.0), False
    for _ in range(200):
        a = a + 0.01 * rng.normal(size=4)  # a slowly moving quartic, as along the r scan
        status, re, im, f, have_f, _ = kl.quartic_roots_warm(*a, f, have_f)
        assert status == 0
        scale = 1.0 + np.max(np.abs(a))
        np.testing.assert_allclose(_poly_from_roots(np.array(re) + 1j * np.array(im))[1:], a, rtol=0,
                                   atol=POLY_BACKWARD_RTOL * scale ** 2)


def test_kernel_eigenvalues_match_50_digit_reference(rng):
    h, wr, wi = np.empty((4, 4)), np.empty(4), np.empty(4)
    checked = 0
    while checked < 30:
        r, eta, inertia, theta = rng.uniform(0, 1), rng.uniform(-1, 1), rng.uniform(0.2, 3), rng.uniform(0, 180)
        ref = np.array([complex(z) for z in lr.eigenvalues_reference(lr.CollisionParams(r, eta, inertia), theta)])
        if min(abs(a - b) for i, a in enumerate(ref) for b in ref[i + 1:]) < 1e-3:
            continue
        a = lr.characteristic_coefficients(r, eta, inertia, math.cos(math.radians(theta)))
        kl.companion_eigenvalues(*a, h, wr, wi)
        got = wr + 1j * wi
        assert all(np.min(np.abs(got - z)) < 1e-12 for z in ref)
        checked += 1


@pytest.mark.slow
def test_full_fig3_grid_against_twin_and_mpmath(rng):
    """The default Fig. 3 grid: 300 random points against the numpy twin, 40 boundaries against mpmath."""
    eta = np.round(np.arange(-1.0, 1.0 + 1e-9, 0.01), 12)
    theta = np.arange(0.0, 181.0, 1.0)
    res = rg.collapse_region(rg.RegionGrid(eta, theta, 1.5))
    assert res.status == "completed" and res.problem == ""
    picks = rng.choice(res.grid.size, size=300, replace=False)
    for k in picks:
        i, j = divmod(int(k), theta.size)
        mine = res.intervals_at(i, j)
        twin = rg.collapse_intervals_twin(eta[i], theta[j], 1.5)
        assert [(a.lo_condition, a.hi_condition) for a in mine] == [(b.lo_condition, b.hi_condition) for b in twin]
        for a, b in zip(mine, twin):
            assert abs(a.r_lo - b.r_lo) <= TWIN_ATOL and abs(a.r_hi - b.r_hi) <= TWIN_ATOL
    inner = [k for k in range(res.r_hi.size) if res.hi_condition[k] != "r=1"]
    for k in rng.choice(inner, size=40, replace=False):
        value = res.r_hi[k]
        ref = rg.boundary_reference(res.eta[k], res.theta_deg[k], 1.5, value - BRACKET, value + BRACKET)
        assert abs(value - ref) <= BOUNDARY_ATOL
    lower = [k for k in range(res.r_lo.size) if res.lo_condition[k] != "r=0"]
    for k in lower[:: max(1, len(lower) // 20)]:
        value = res.r_lo[k]
        ref = rg.boundary_reference(res.eta[k], res.theta_deg[k], 1.5, value - BRACKET, value + BRACKET)
        assert abs(value - ref) <= BOUNDARY_ATOL
