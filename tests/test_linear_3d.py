"""The 3D linear theory of three rough spheres: the 18-dimensional frozen-normal map of (v, w) against the two blocks,
the example values of issue 24 against an independent mpmath computation, and where the out-of-plane pair dominates.

The reference collision rule here is DESIGN.md section 6 written out in the plainest way (vectors as tuples, generic
over float, Fraction and mpmath): u = v_j - v_i - (w_i + w_j) x n, J = -1/2 [(1 + r) u_n n + (1 - eta) q/(1 + q) u_t],
v_j += J, v_i -= J, w_i, w_j += -(n x J)/q. The package's own rule, ``collapsecli.core.collision3d.collide3d_twin``,
is held against the same blocks.
"""

import math
from fractions import Fraction

import mpmath
import numpy as np
import pytest

from collapsecli.core import linear_recursion as lr
from collapsecli.core import linear_recursion_3d as l3
from collapsecli.core.params import CollisionParams

#: The 6x6 map recovered from the 18-dim one vs the two blocks. The recovery multiplies the 18x18 collision map by a
#: pseudo-inverse of the 6x18 projection onto (V^c, U^c, V^s, U^s, W^c, W^s); for theta in [10, 120] degrees the
#: projection's condition number is ~ 1/sin(theta) <= 6 and all entries are O(1), so the result carries a few tens of
#: ulp (~1e-15): 1e-14 is the issue's figure and holds with margin.
MAP_ATOL = 1e-14
#: float64 eigenvalues vs the 50-digit ones: simple, well separated eigenvalues of O(1) matrices from a
#: backward-stable solver (or the closed-form quadratic) are good to ~10 ulp; 1e-13 leaves a margin of ~50.
EIG_ATOL = 1e-13
#: The issue prints the example values with 5 decimals: they agree with the computed ones to half a unit of the last.
PRINTED_ATOL = 5e-6


# -- vectors as tuples, in any arithmetic ------------------------------------------------------------------------

def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a, b, s=1):
    return tuple(x + s * y for x, y in zip(a, b))


def _scale(s, a):
    return tuple(s * x for x in a)


def reference_collide(v_i, v_j, w_i, w_j, n, r, eta, q):
    """DESIGN.md section 6, term by term: ``(v_i', v_j', w_i', w_j')``."""
    one = q * 0 + 1
    u = _add(_add(v_j, v_i, -1), _cross(_add(w_i, w_j), n), -1)
    u_n = _dot(_add(v_j, v_i, -1), n)
    u_t = _add(u, _scale(_dot(u, n), n), -1)
    impulse = _scale(-one / 2, _add(_scale((one + r) * u_n, n), _scale((one - eta) * q / (one + q), u_t)))
    dw = _scale(-one / q, _cross(n, impulse))
    return _add(v_i, impulse, -1), _add(v_j, impulse), _add(w_i, dw), _add(w_j, dw)


def package_collide(v_i, v_j, w_i, w_j, n, r, eta, q):
    """The package's generic 3D rule (the twin of the compiled kernel), its coefficients in the inputs' arithmetic."""
    from collapsecli.core.collision3d import collide3d_twin

    one = q * 0 + 1
    coefficients = ((one + r) / 2, q * (one - eta) / (2 * (q + one)), (one - eta) / (2 * (q + one)))
    return collide3d_twin(v_i, v_j, w_i, w_j, n, None, coefficients)


# -- the three spheres with frozen normals ------------------------------------------------------------------------

def _frame(theta, rotation):
    """``(n1, n2, z)``: unit normals from sphere 0 to spheres 1 and 2 (-n1.n2 = cos theta) and the plane's normal,
    turned by ``rotation`` (3x3 orthogonal, rows as tuples)."""
    e1, e2, e3 = rotation
    n1 = e1
    n2 = _add(_scale(-math.cos(theta), e1), _scale(math.sin(theta), e2))
    return n1, n2, e3


def _split(x):
    """18-vector -> velocities (v0, v1, v2) and spins (w0, w1, w2), 3-tuples each."""
    x = list(x)
    return [tuple(x[3 * k:3 * k + 3]) for k in range(3)], [tuple(x[9 + 3 * k:9 + 3 * k + 3]) for k in range(3)]


def _contact(v, w, j, n):
    """Relative contact velocity of the pair (0, j) along the normal n from 0 to j."""
    return _add(_add(v[j], v[0], -1), _cross(_add(w[0], w[j]), n), -1)


def project(x, normals, z, collider):
    """``(V^c, U^c, V^s, U^s, W^c, W^s)`` of the 18-state ``x`` when sphere ``collider`` (1 or 2) collides next."""
    v, w = _split(x)
    spectator = 3 - collider
    n_c, n_s = normals[collider - 1], normals[spectator - 1]
    u_c, u_s = _contact(v, w, collider, n_c), _contact(v, w, spectator, n_s)
    return [_dot(u_c, n_c), _dot(u_c, n_s), _dot(u_s, n_s), _dot(u_s, n_c), _dot(u_c, z), _dot(u_s, z)]


def collide_state(x, normals, collider, rule, r, eta, q):
    """The 18-state after sphere 0 and ``collider`` collide along their frozen normal."""
    v, w = _split(x)
    v0, vc, w0, wc = rule(v[0], v[collider], w[0], w[collider], normals[collider - 1], r, eta, q)
    v, w = list(v), list(w)
    v[0], v[collider], w[0], w[collider] = v0, vc, w0, wc
    return [c for vec in v + w for c in vec]


def map_18(normals, collider, rule, r, eta, q):
    """The 18x18 matrix of one collision (the rule is linear in the velocities for a fixed normal)."""
    columns = [collide_state(np.eye(18)[k], normals, collider, rule, r, eta, q) for k in range(18)]
    return np.array(columns, dtype=float).T


def measured_6x6(theta_deg, r, eta, q, rotation, collider, rule):
    """The 6x6 map of (V^c, U^c, V^s, U^s, W^c, W^s), recovered from the 18-dim map: ``B = P' M P^+``, with ``P``
    and ``P'`` the projections before and after (the spectator collides next); also the closure residual
    ``|P' M (1 - P^+ P)|`` (the 6 contact components must determine their own future)."""
    normals_z = _frame(math.radians(theta_deg), rotation)
    normals, z = normals_z[:2], normals_z[2]
    m18 = map_18(normals, collider, rule, r, eta, q)
    p_before = np.array([project(np.eye(18)[k], normals, z, collider) for k in range(18)]).T
    p_after = np.array([project(np.eye(18)[k], normals, z, 3 - collider) for k in range(18)]).T
    pinv = np.linalg.pinv(p_before)
    closure = p_after @ m18 @ (np.eye(18) - pinv @ p_before)
    return p_after @ m18 @ pinv, float(np.max(np.abs(closure)))


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return [tuple(row) for row in q]


def _blocks(r, eta, q, theta_deg):
    return np.array(l3.recursion_matrix_3d_generic(r, eta, q, math.cos(math.radians(theta_deg))), dtype=float)


RULES = [pytest.param(reference_collide, id="reference"), pytest.param(package_collide, id="package")]


@pytest.mark.parametrize("rule", RULES)
def test_18_dim_map_is_the_two_blocks(rule, rng):
    """At random (r, eta, q, theta), orientations of the plane and choice of collider, the frozen-normal map of the
    18 velocity components, seen through the 6 contact components, is exactly the in-plane 4x4 (I = q) and the
    out-of-plane 2x2 (to 1e-14), and it closes on them (the other 12 directions do not feed back)."""
    for _ in range(40):
        r, eta = rng.uniform(0.0, 1.0), rng.uniform(-1.0, 1.0)
        q, theta = rng.uniform(0.1, 2.0), rng.uniform(10.0, 120.0)
        measured, closure = measured_6x6(theta, r, eta, q, _rotation(rng), int(rng.integers(1, 3)), rule)
        expected = _blocks(r, eta, q, theta)
        assert closure < MAP_ATOL
        assert np.max(np.abs(measured - expected)) < MAP_ATOL, (r, eta, q, theta)


def test_in_plane_block_is_the_2d_matrix_with_I_q():
    """The 6x6's in-plane block is the paper's 4x4 at I = q and the off-diagonal blocks vanish identically."""
    for r, eta, q, c in ((Fraction(1, 10), Fraction(3, 10), Fraction(2, 5), Fraction(3, 5)),
                         (Fraction(1, 2), Fraction(-7, 8), Fraction(3, 2), Fraction(-1, 3))):
        m = l3.recursion_matrix_3d_generic(r, eta, q, c)
        assert [row[:4] for row in m[:4]] == lr.recursion_matrix_generic(r, eta, q, c)
        assert all(m[i][j] == 0 for i in range(4) for j in (4, 5))
        assert all(m[i][j] == 0 for i in (4, 5) for j in range(4))


# exact arithmetic: a rational frame with cos(theta) = 3/5, sin(theta) = 4/5
_N1, _N2, _Z = (Fraction(1), Fraction(0), Fraction(0)), (Fraction(-3, 5), Fraction(4, 5), Fraction(0)), \
    (Fraction(0), Fraction(0), Fraction(1))
_EXACT = (Fraction(1, 10), Fraction(-3, 10), Fraction(2, 5))  # r, eta, q


def _random_rational_state(rng):
    return [Fraction(int(k), 7) for k in rng.integers(-20, 21, size=18)]


def _odd(x):
    """Only the components that change sign under the mirror z -> -z: v_z and the in-plane spin components."""
    v, w = _split(x)
    zero = Fraction(0)
    return [c for vec in [(zero, zero, a[2]) for a in v] + [(a[0], a[1], zero) for a in w] for c in vec]


@pytest.mark.parametrize("rule", RULES)
def test_normal_velocities_do_not_see_the_out_of_plane_block(rule, rng):
    """Exactly (rational arithmetic): over 12 alternating collisions, adding an out-of-plane part (v_z, in-plane
    spins) to the state changes no normal velocity (v_j - v_0).n_j and no in-plane contact component, while W
    changes."""
    r, eta, q = _EXACT
    x = _random_rational_state(rng)
    y = [a + b for a, b in zip(x, _odd(_random_rational_state(rng)))]
    w_differs = False
    for step in range(12):
        collider = 1 + step % 2
        px, py = project(x, (_N1, _N2), _Z, collider), project(y, (_N1, _N2), _Z, collider)
        assert px[:4] == py[:4]
        w_differs |= px[4:] != py[4:]
        for j, n in ((1, _N1), (2, _N2)):
            vx, _ = _split(x)
            vy, _ = _split(y)
            assert _dot(_add(vx[j], vx[0], -1), n) == _dot(_add(vy[j], vy[0], -1), n)
        x = collide_state(x, (_N1, _N2), collider, rule, r, eta, q)
        y = collide_state(y, (_N1, _N2), collider, rule, r, eta, q)
    assert w_differs


@pytest.mark.parametrize("rule", RULES)
def test_spins_along_the_normals_drop_out(rule, rng):
    """Exactly: an outer sphere's spin along its own normal is invisible to every contact component and is never
    changed; the spin changes of a collision are perpendicular to its normal."""
    r, eta, q = _EXACT
    x = _random_rational_state(rng)
    for j, n in ((1, _N1), (2, _N2)):
        delta = [Fraction(0)] * 18
        delta[9 + 3 * j:9 + 3 * j + 3] = _scale(Fraction(5, 3), n)
        for collider in (1, 2):
            assert project(delta, (_N1, _N2), _Z, collider) == [0] * 6
            assert collide_state(delta, (_N1, _N2), collider, rule, r, eta, q) == delta
    for collider, n in ((1, _N1), (2, _N2)):
        _, w_before = _split(x)
        _, w_after = _split(collide_state(x, (_N1, _N2), collider, rule, r, eta, q))
        assert _dot(_add(w_after[0], w_before[0], -1), n) == 0
        assert _dot(_add(w_after[collider], w_before[collider], -1), n) == 0


def test_out_of_plane_characteristic_polynomial(rng):
    """det(lambda - B_out) = lambda^2 - a lambda - eta exactly (trace a, determinant -eta, no r), and the float roots
    satisfy it to round-off."""
    for _ in range(20):
        eta, q, c = (Fraction(int(k), 97) for k in (rng.integers(-97, 98), rng.integers(1, 200),
                                                    rng.integers(-97, 98)))
        b = l3.out_of_plane_matrix_generic(eta, q, c)
        a = -(1 - eta) * (q - c) / (2 * (1 + q))
        assert b[0][0] + b[1][1] == a
        assert b[0][0] * b[1][1] - b[0][1] * b[1][0] == -eta
        for root in l3.out_of_plane_eigenvalues(float(eta), float(q), float(c)):
            assert abs(root * root - float(a) * root - float(eta)) < 8 * np.finfo(float).eps
    # independent of r: the 6x6's out-of-plane block is the same at any r
    c = math.cos(math.radians(47.0))
    assert [row[4:] for row in l3.recursion_matrix_3d_generic(0.0, 0.2, 0.4, c)[4:]] == \
        [row[4:] for row in l3.recursion_matrix_3d_generic(0.9, 0.2, 0.4, c)[4:]]


# -- the example values of issue 24, against mpmath ------------------------------------------------------------

def _mp_6x6(r, eta, q, theta_deg, dps=50):
    """The 6x6 map in mpmath, recovered from the 18-dim map of :func:`reference_collide` in a fixed frame:
    ``B = P' M P^T (P P^T)^-1`` (no float64 anywhere)."""
    with mpmath.workdps(dps):
        r, eta, q = mpmath.mpf(r), mpmath.mpf(eta), mpmath.mpf(q)
        theta = mpmath.radians(mpmath.mpf(theta_deg))
        one, zero = mpmath.mpf(1), mpmath.mpf(0)
        n1, n2, z = (one, zero, zero), (-mpmath.cos(theta), mpmath.sin(theta), zero), (zero, zero, one)
        basis = [[one if i == k else zero for i in range(18)] for k in range(18)]
        m = mpmath.matrix([collide_state(e, (n1, n2), 1, reference_collide, r, eta, q) for e in basis]).T
        p = mpmath.matrix([project(e, (n1, n2), z, 1) for e in basis]).T
        p2 = mpmath.matrix([project(e, (n1, n2), z, 2) for e in basis]).T
        return p2 * m * p.T * mpmath.inverse(p * p.T)


EXAMPLES = [  # (r, eta, theta), q = 0.4: printed in-plane lambda, printed out-of-plane moduli, complex pair?
    ((0.1, 0.3, 39.5), 0.67392, (0.59614, 0.50324), False),
    ((0.02, -0.15, 50.39), 0.37836, (0.38730, 0.38730), True),
]


@pytest.mark.parametrize("point, lam_in, mods_out, is_complex", EXAMPLES)
def test_examples_against_mpmath(point, lam_in, mods_out, is_complex):
    """Issue 24's examples: the package's float64 eigenvalues against the 50-digit eigenvalues of the 6x6 built in
    mpmath from the reference rule (blocks told apart by their eigenvectors' support), and the printed digits."""
    r, eta, theta = point
    with mpmath.workdps(50):
        b6 = _mp_6x6(r, eta, 0.4, theta)
        assert mpmath.mnorm(b6[4:, :4], 1) < mpmath.mpf(10) ** -40  # the blocks decouple in exact arithmetic too
        # by modulus rounded to float (a complex pair's moduli agree to ~1e-50), then imaginary part
        inner = sorted(mpmath.eig(b6[:4, :4], left=False, right=False), key=lambda z: -float(abs(z)))
        outer = sorted(mpmath.eig(b6[4:, 4:], left=False, right=False),
                       key=lambda z: (-float(abs(z)), -float(mpmath.im(z))))
    a = l3.analyse_3d(CollisionParams(r, eta, 0.4), theta)
    assert a.collapse_possible
    assert abs(complex(inner[0]) - a.in_plane.dominant) < EIG_ATOL
    assert abs(float(abs(inner[0])) - lam_in) < PRINTED_ATOL
    for k in range(2):
        assert abs(complex(outer[k]) - complex(a.out_of_plane_eigenvalues[k])) < EIG_ATOL
        assert abs(float(abs(outer[k])) - mods_out[k]) < PRINTED_ATOL
    assert (a.lambda_out_of_plane.imag != 0.0) == is_complex
    # the second example: the complex pair's modulus sqrt(0.15) exceeds the in-plane lambda, so W/V grows
    assert a.out_of_plane_dominant == (float(abs(outer[0])) > float(abs(inner[0])))
    assert a.out_of_plane_dominant == is_complex
    ref = l3.out_of_plane_eigenvalues_reference(eta, 0.4, theta)
    assert abs(complex(ref[0]) - a.lambda_out_of_plane) < EIG_ATOL


def test_smooth_spheres_out_of_plane_pair_is_plus_minus_one():
    """eta = 1: a = 0 and the pair is +-1 (tangential z-velocities only swap), tied with the in-plane +-1 modes:
    not dominating."""
    for theta in (60.0, 30.0):  # q - cos(theta) < 0 and > 0 (a = +0.0 and -0.0)
        a = l3.analyse_3d(CollisionParams(0.05, 1.0, 0.4), theta)
        assert a.out_of_plane_a == 0.0 and math.copysign(1.0, a.out_of_plane_a) == 1.0
        assert list(a.out_of_plane_eigenvalues) == [1.0, -1.0]
        assert not a.out_of_plane_dominant
        assert l3.NOTE_3D_SMOOTH in a.notes


# -- the dominated stretch of an r interval --------------------------------------------------------------------

def _dominated_length_slow(r_lo, r_hi, eta, q, theta_deg, samples=4001):
    """Midpoint rule of the indicator |lambda_out| > max|lambda_in(r)| on a fine grid (numpy eigvals per point)."""
    c = math.cos(math.radians(theta_deg))
    m = abs(l3.out_of_plane_eigenvalues(eta, q, c)[0])
    rs = r_lo + (r_hi - r_lo) * (np.arange(samples) + 0.5) / samples
    mods = [np.max(np.abs(np.linalg.eigvals(np.array(lr.recursion_matrix_generic(x, eta, q, c))))) for x in rs]
    return (r_hi - r_lo) * float(np.mean(m > np.array(mods)))


@pytest.mark.parametrize("eta, theta, r_hi", [(-0.15, 50.39, 0.06), (-0.2, 45.0, 0.3), (-0.1, 70.0, 0.3),
                                             (-0.5, 60.0, 0.3), (0.3, 39.5, 0.06)])
def test_dominated_length_against_a_fine_sampling(eta, theta, r_hi):
    """The bisected dominated length of r in (0, r_hi) against a midpoint rule on 4001 points (error <= one
    sample width per crossing, r_hi/4001 each); the first three cross inside the interval."""
    got = float(l3.dominated_length(np.array([0.0]), np.array([r_hi]), np.array([eta]), 0.4,
                                    np.array([math.cos(math.radians(theta))]), tol=1e-12)[0])
    slow = _dominated_length_slow(0.0, r_hi, eta, 0.4, theta)
    assert abs(got - slow) <= 2 * r_hi / 4001
    if theta != 60.0 and eta < 0:
        assert 0.0 < got < r_hi  # a crossing inside: the bisection is exercised


def test_collinear_out_of_plane_pair_is_the_in_plane_tangential_pair(rng):
    """theta = 0: rotating the plane about the chain turns W into the in-plane tangential motion, so the out-of-plane
    roots are two of the in-plane ones (to the eigensolver's round-off) and the tie is reported as not dominating."""
    for _ in range(10):
        r, eta, q = rng.uniform(0.0, 0.5), rng.uniform(-0.9, 0.9), rng.uniform(0.2, 2.0)
        a = l3.analyse_3d(CollisionParams(r, eta, q), 0.0)
        for z in a.out_of_plane_eigenvalues:
            assert np.min(np.abs(a.in_plane.eigenvalues - z)) < 1e-12  # eigvals of a 4x4 with O(1) entries
        assert not a.out_of_plane_dominant and l3.NOTE_3D_COLLINEAR in a.notes
