"""The linear three-body theory: matrix vs the collision rule, eq. (9), eigenvalues vs mpmath, the paper's numbers."""

import math
from fractions import Fraction

import numpy as np
import pytest

from collapsecli.core import linear_recursion as lr
from collapsecli.core.collision import collide_twin, contact_velocity, tangent
from collapsecli.core.params import CollisionParams
from collapsecli.kernels.collision import collide

#: Matrix measured through the collision rule vs printed matrix. The measurement solves a 2x2 system for the
#: contact velocities from their projections (condition number ~ 1/sin(theta) <= 6 for theta in [10, 170]) and
#: runs ~30 flops on O(1) numbers: a few hundred ulp at most.
MAP_ATOL = 1e-13
#: Eigenvalues vs a 50-digit reference: backward-stable eigensolver, error ~ eps * ||M|| / separation; the test
#: keeps points whose eigenvalues are separated by > 1e-3, so 1e-12 holds with margin (the issue's figure).
EIG_ATOL = 1e-12


def _unit(angle):
    return (math.cos(angle), math.sin(angle))


def _measured_matrix(params, theta_deg, alpha, side, rng, use_kernel):
    """Columns of the one-collision map of (V^c, U^c, V^s, U^s) measured through the collision rule."""
    theta = math.radians(theta_deg)
    n = _unit(alpha)  # from 0 to the collider
    m = _unit(alpha + math.pi + side * theta)  # from 0 to the spectator: -n.m = cos(theta)
    assert abs(-(n[0] * m[0] + n[1] * m[1]) - math.cos(theta)) < 1e-15

    def from_projections(p_n, p_m):  # the 2-vector u with u.n = p_n, u.m = p_m
        a = np.array([n, m])
        return tuple(np.linalg.solve(a, [p_n, p_m]))

    a_n, a_t, b_w = params.coefficients()
    columns = []
    for k in range(4):
        state = np.zeros(4)
        state[k] = 1.0
        u_c = from_projections(state[0], state[1])
        u_s = from_projections(state[3], state[2])
        # arbitrary frame velocity and spins: the map must not depend on them
        v0 = tuple(rng.normal(size=2))
        w0, wc, ws = rng.normal(size=3)
        tn, tm = tangent(n), tangent(m)
        vc = (u_c[0] + v0[0] + (w0 + wc) * tn[0], u_c[1] + v0[1] + (w0 + wc) * tn[1])
        vs = (u_s[0] + v0[0] + (w0 + ws) * tm[0], u_s[1] + v0[1] + (w0 + ws) * tm[1])
        if use_kernel:
            v0x, v0y, w0n, vcx, vcy, wcn = collide(v0[0], v0[1], w0, vc[0], vc[1], wc, n[0], n[1], a_n, a_t, b_w)
            v0n, vcn = (v0x, v0y), (vcx, vcy)
        else:
            v0n, vcn, w0n, wcn = collide_twin(v0, vc, w0, wc, n, params)
        uc_new = contact_velocity(v0n, vcn, w0n, wcn, n)
        us_new = contact_velocity(v0n, vs, w0n, ws, m)
        dot = lambda a, b: a[0] * b[0] + a[1] * b[1]  # noqa: E731
        # the spectator becomes the collider: new n^c = m, new n^s = n
        columns.append([dot(us_new, m), dot(us_new, n), dot(uc_new, n), dot(uc_new, m)])
    return np.array(columns).T


@pytest.mark.parametrize("use_kernel", [False, True])
def test_matrix_is_the_collision_map_with_frozen_normals(rng, use_kernel):
    for _ in range(40):
        params = CollisionParams(rng.uniform(0, 1), rng.uniform(-1, 1), rng.uniform(0.1, 3))
        theta = rng.uniform(10, 170)
        side = rng.choice([-1, 1])  # the spectator on either side of the collider
        measured = _measured_matrix(params, theta, rng.uniform(0, 2 * math.pi), side, rng, use_kernel)
        np.testing.assert_allclose(lr.recursion_matrix(params, theta), measured, rtol=0, atol=MAP_ATOL)


def _charpoly(matrix):
    """Faddeev-LeVerrier: coefficients [1, c3, c2, c1, c0] of det(lambda - A), exact in the matrix's arithmetic."""
    n = len(matrix)
    ident = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]

    def mul(a, b):
        return [[sum(a[i][k] * b[k][j] for k in range(n)) for j in range(n)] for i in range(n)]

    coeffs = [Fraction(1)]
    m_k = [[Fraction(0)] * n for _ in range(n)]
    for k in range(1, n + 1):
        m_k = [[m_k[i][j] + coeffs[-1] * ident[i][j] for j in range(n)] for i in range(n)]
        am = mul(matrix, m_k)
        coeffs.append(-sum(am[i][i] for i in range(n)) / k)
        m_k = am
    return coeffs


def _eq9_as_printed(r, eta, inertia, c):
    """Eq. (9) transcribed term by term from the paper."""
    k = 2 * (inertia + 1)
    return [
        Fraction(1),
        -((1 + r) / 2 * c + (1 - eta) * (1 - inertia * c) / k),
        r - eta + (1 + r) * (1 - eta) / (4 * (inertia + 1)) * (c - inertia),
        eta * (1 + r) / 2 * c + r * (1 - eta) * (inertia * c - 1) / k,
        -eta * r,
    ]


def test_characteristic_polynomial_is_eq9_exactly(rng):
    for _ in range(25):
        r, eta, inertia, c = (Fraction(int(x), 997) for x in rng.integers(-997, 998, size=4))
        r, inertia = abs(r), abs(inertia) + Fraction(1, 10)
        matrix = lr.recursion_matrix_generic(r, eta, inertia, c)
        assert _charpoly(matrix) == _eq9_as_printed(r, eta, inertia, c)
        assert [Fraction(1), *lr.characteristic_coefficients(r, eta, inertia, c)] == _eq9_as_printed(r, eta, inertia, c)


def test_eigenvalues_match_50_digit_reference(rng):
    checked = 0
    while checked < 40:
        params = CollisionParams(rng.uniform(0, 1), rng.uniform(-1, 1), rng.uniform(0.1, 3))
        theta = float(rng.uniform(0, 180))
        ref = lr.eigenvalues_reference(params, theta, dps=50)
        ref_c = np.array([complex(z) for z in ref])
        gaps = [abs(a - b) for i, a in enumerate(ref_c) for b in ref_c[i + 1:]]
        if min(gaps) < 1e-3:
            continue  # near-multiple roots: covered by the region's classification tests
        got = lr.analyse(params, theta).eigenvalues
        for z in ref_c:
            assert np.min(np.abs(got - z)) < EIG_ATOL
        checked += 1


def test_paper_fig2_point_collapses():
    a = lr.analyse(CollisionParams(0.1, 0.05, 1.5), 84.8)
    assert a.collapse_possible and a.reason == "collapse possible"
    lam = a.velocity_ratio
    assert 0 < lam < 1 and lam**3 > 0.1
    assert a.time_ratio == pytest.approx(0.1 / lam**2) and a.distance_ratio == pytest.approx(0.1 / lam)
    # the eigenvector is real, unit, and an eigenvector
    v = a.eigenvector
    assert v.dtype == float and np.linalg.norm(v) == pytest.approx(1.0)
    np.testing.assert_allclose(a.matrix @ v, lam * v, atol=1e-14)


def test_critical_angle_is_40_5_degrees_for_paper_inertia():
    assert lr.critical_angle(1.5) == pytest.approx(40.5, abs=0.05)
    assert lr.critical_angle(1.0) is None and lr.critical_angle(0.5) is None


def test_perturbative_eigenvalues_are_first_order(rng):
    for _ in range(10):
        inertia, theta, r = rng.uniform(0.2, 3), rng.uniform(0, 120), rng.uniform(0.05, 0.95)
        errors = []
        for eps in (1e-3, 1e-4):
            params = CollisionParams(r, 1 - eps, inertia)
            plus, minus = lr.perturbative_eigenvalues(params, theta)
            ev = lr.analyse(params, theta).eigenvalues
            e = max(np.min(np.abs(ev - plus)), np.min(np.abs(ev - minus)))
            errors.append(e)
        # the error is O(eps^2): 10x smaller eps, ~100x smaller error
        assert errors[1] < errors[0] / 50 and errors[1] < 1e-6


def test_nonrotating_thresholds_erratum5():
    # k+- real alone: r <= 7 - 4 sqrt(3); with lambda^3 > r: r < 9 - 4 sqrt(5) (the paper's number)
    reality, cube = 7 - 4 * math.sqrt(3), 9 - 4 * math.sqrt(5)
    assert lr.analyse(CollisionParams(reality * (1 - 1e-9), 1.0), 0.0).reason == "lambda^3 <= r"
    assert lr.analyse(CollisionParams(reality * (1 + 1e-9), 1.0), 0.0).reason == "dominant eigenvalue is complex"
    assert lr.analyse(CollisionParams(cube * (1 - 1e-9), 1.0), 0.0).collapse_possible
    assert lr.analyse(CollisionParams(cube * (1 + 1e-9), 1.0), 0.0).reason == "lambda^3 <= r"
    a = lr.analyse(CollisionParams(0.05, 1.0), 0.0)
    assert len(a.counted) == 2 and any("eta = 1" in n for n in a.notes)
    k_plus, k_minus = lr.nonrotating_eigenvalues(0.05, 0.0)
    assert a.dominant == pytest.approx(k_plus)


def test_collinear_rule_uses_all_four_and_says_so():
    a = lr.analyse(CollisionParams(0.5, 0.5), 0.0)
    assert len(a.counted) == 4 and any("theta = 0" in n for n in a.notes)
    # continuity: theta -> 0+ gives the same verdict
    assert lr.analyse(CollisionParams(0.5, 0.5), 1e-6).code == a.code


def test_eta_near_one_dominance_switches_at_critical_angle():
    theta_c = lr.critical_angle(1.5)
    below = lr.analyse(CollisionParams(0.5, 1 - 1e-4), theta_c - 0.5)
    above = lr.analyse(CollisionParams(0.5, 1 - 1e-4), theta_c + 0.5)
    assert below.reason == "dominant eigenvalue is negative"
    assert above.collapse_possible


def test_bad_theta_is_a_parameter_error():
    from collapsecli.core.errors import ParameterError

    with pytest.raises(ParameterError) as info:
        lr.analyse(CollisionParams(0.5, 0.5), 200.0)
    assert info.value.name == "theta"
