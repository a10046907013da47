"""The pair collision rule (paper eq. 1) and its conservation laws; kernel against its generic twin."""

import math

import mpmath
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from collapsecli.core.collision import (collide_twin, contact_velocity, energy_change_closed_form, kinetic_energy,
                                        tangent)
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import BODIES, CollisionParams, inertia_coefficient
from collapsecli.kernels.collision import collide, collide_smooth

EPS = float(np.finfo(float).eps)
# One collision is ~20 flops on numbers of the size of the largest velocity or spin ("scale"); each rounds by at
# most half an ulp, and a derived quantity (u_n, a momentum sum) combines a handful of them: 64 eps * scale bounds
# the accumulated round-off with a wide margin while staying ~1e-14 relative, far below any physical effect.
ROUNDOFF = 64 * EPS

finite = st.floats(min_value=-50.0, max_value=50.0, allow_nan=False, allow_infinity=False)
angle = st.floats(min_value=0.0, max_value=2 * math.pi, allow_nan=False)
r_values = st.floats(min_value=0.0, max_value=1.0)
eta_values = st.floats(min_value=-1.0, max_value=1.0)
inertia_values = st.sampled_from(sorted(BODIES.values())) | st.floats(min_value=0.05, max_value=5.0)


def _pair(vix, viy, vjx, vjy, wi, wj, phi):
    n = (math.cos(phi), math.sin(phi))
    return (vix, viy), (vjx, vjy), wi, wj, n


def _scale(*xs):
    return max(1.0, *(abs(x) for x in xs))


@given(finite, finite, finite, finite, finite, finite, angle, r_values, eta_values, inertia_values)
def test_rule_normal_and_tangential_restitution(vix, viy, vjx, vjy, wi, wj, phi, r, eta, inertia):
    params = CollisionParams(r, eta, inertia)
    v_i, v_j, w_i, w_j, n = _pair(vix, viy, vjx, vjy, wi, wj, phi)
    t = tangent(n)
    u = contact_velocity(v_i, v_j, w_i, w_j, n)
    v_i2, v_j2, w_i2, w_j2 = collide_twin(v_i, v_j, w_i, w_j, n, params)
    u2 = contact_velocity(v_i2, v_j2, w_i2, w_j2, n)
    scale = _scale(vix, viy, vjx, vjy, wi, wj)
    u_n, u_t = u[0] * n[0] + u[1] * n[1], u[0] * t[0] + u[1] * t[1]
    u2_n, u2_t = u2[0] * n[0] + u2[1] * n[1], u2[0] * t[0] + u2[1] * t[1]
    assert abs(u2_n + r * u_n) <= ROUNDOFF * scale
    assert abs(u2_t - eta * u_t) <= ROUNDOFF * scale


@given(finite, finite, finite, finite, finite, finite, angle, r_values, eta_values, inertia_values)
def test_momentum_and_contact_angular_momentum_conserved(vix, viy, vjx, vjy, wi, wj, phi, r, eta, inertia):
    params = CollisionParams(r, eta, inertia)
    v_i, v_j, w_i, w_j, n = _pair(vix, viy, vjx, vjy, wi, wj, phi)
    v_i2, v_j2, w_i2, w_j2 = collide_twin(v_i, v_j, w_i, w_j, n, params)
    scale = _scale(vix, viy, vjx, vjy, wi, wj) * max(1.0, inertia)

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    for k in range(2):
        assert abs((v_i2[k] + v_j2[k]) - (v_i[k] + v_j[k])) <= ROUNDOFF * scale
    # Eq. (3): about the contact point, disk j's arm is +n and disk i's arm is -n (R = 1).
    assert abs((inertia * w_j2 + cross(n, v_j2)) - (inertia * w_j + cross(n, v_j))) <= ROUNDOFF * scale
    assert abs((inertia * w_i2 - cross(n, v_i2)) - (inertia * w_i - cross(n, v_i))) <= ROUNDOFF * scale


@given(finite, finite, finite, finite, finite, finite, angle, r_values, eta_values, inertia_values)
def test_energy_change_equals_closed_form(vix, viy, vjx, vjy, wi, wj, phi, r, eta, inertia):
    params = CollisionParams(r, eta, inertia)
    v_i, v_j, w_i, w_j, n = _pair(vix, viy, vjx, vjy, wi, wj, phi)
    t = tangent(n)
    u = contact_velocity(v_i, v_j, w_i, w_j, n)
    u_n, u_t = u[0] * n[0] + u[1] * n[1], u[0] * t[0] + u[1] * t[1]
    v_i2, v_j2, w_i2, w_j2 = collide_twin(v_i, v_j, w_i, w_j, n, params)
    before = kinetic_energy([v_i, v_j], [w_i, w_j], inertia)
    after = kinetic_energy([v_i2, v_j2], [w_i2, w_j2], inertia)
    expected = energy_change_closed_form(u_n, u_t, params)
    # Energies are sums of squares of size scale^2 * max(1, I): round-off is relative to that.
    scale2 = _scale(vix, viy, vjx, vjy, wi, wj) ** 2 * max(1.0, inertia)
    assert abs((after - before) - expected) <= ROUNDOFF * scale2 * 4


@pytest.mark.parametrize("eta", [1.0, -1.0])
@given(vix=finite, viy=finite, vjx=finite, vjy=finite, wi=finite, wj=finite, phi=angle, inertia=inertia_values)
def test_elastic_collisions_conserve_energy(eta, vix, viy, vjx, vjy, wi, wj, phi, inertia):
    params = CollisionParams(1.0, eta, inertia)
    v_i, v_j, w_i, w_j, n = _pair(vix, viy, vjx, vjy, wi, wj, phi)
    v_i2, v_j2, w_i2, w_j2 = collide_twin(v_i, v_j, w_i, w_j, n, params)
    before = kinetic_energy([v_i, v_j], [w_i, w_j], inertia)
    after = kinetic_energy([v_i2, v_j2], [w_i2, w_j2], inertia)
    assert abs(after - before) <= ROUNDOFF * max(before, 1.0)


def test_extended_precision_twin_obeys_the_rule_to_its_precision(rng):
    params = CollisionParams(0.3, -0.4, 0.5)
    with mpmath.workdps(50):
        coefficients = params.coefficients(mpmath.mpf)
        for _ in range(20):
            x = [mpmath.mpf(float(a)) for a in rng.normal(size=6)]
            phi = mpmath.mpf(float(rng.uniform(0, 2 * math.pi)))
            n = (mpmath.cos(phi), mpmath.sin(phi))
            v_i, v_j, w_i, w_j = (x[0], x[1]), (x[2], x[3]), x[4], x[5]
            t = tangent(n)
            u = contact_velocity(v_i, v_j, w_i, w_j, n)
            v_i2, v_j2, w_i2, w_j2 = collide_twin(v_i, v_j, w_i, w_j, n, params, coefficients)
            u2 = contact_velocity(v_i2, v_j2, w_i2, w_j2, n)
            u_n, u_t = u[0] * n[0] + u[1] * n[1], u[0] * t[0] + u[1] * t[1]
            u2_n, u2_t = u2[0] * n[0] + u2[1] * n[1], u2[0] * t[0] + u2[1] * t[1]
            # 50 digits, O(1) numbers: residuals at the 1e-48 level; 1e-45 leaves three decades of margin.
            assert abs(u2_n + mpmath.mpf(params.r) * u_n) < mpmath.mpf("1e-45")
            assert abs(u2_t - mpmath.mpf(params.eta) * u_t) < mpmath.mpf("1e-45")


def test_kernel_equals_twin_bit_for_bit(rng):
    for _ in range(2000):
        r, eta = rng.uniform(0, 1), rng.uniform(-1, 1)
        params = CollisionParams(r, eta, rng.choice(list(BODIES.values())))
        a_n, a_t, b_w = params.coefficients()
        vix, viy, vjx, vjy, wi, wj = rng.normal(scale=3.0, size=6)
        phi = rng.uniform(0, 2 * math.pi)
        nx, ny = math.cos(phi), math.sin(phi)
        got = collide(vix, viy, wi, vjx, vjy, wj, nx, ny, a_n, a_t, b_w)
        v_i2, v_j2, w_i2, w_j2 = collide_twin((vix, viy), (vjx, vjy), wi, wj, (nx, ny), params)
        assert got == (v_i2[0], v_i2[1], w_i2, v_j2[0], v_j2[1], w_j2)


def test_smooth_kernel_equals_general_kernel_at_eta_one(rng):
    params = CollisionParams(0.7, 1.0)
    a_n, a_t, b_w = params.coefficients()
    assert a_t == 0.0 and b_w == 0.0
    for _ in range(500):
        vix, viy, vjx, vjy = rng.normal(size=4)
        phi = rng.uniform(0, 2 * math.pi)
        nx, ny = math.cos(phi), math.sin(phi)
        full = collide(vix, viy, 0.0, vjx, vjy, 0.0, nx, ny, a_n, a_t, b_w)
        smooth = collide_smooth(vix, viy, vjx, vjy, nx, ny, a_n)
        assert smooth == (full[0], full[1], full[3], full[4])


@pytest.mark.parametrize("r, eta, inertia", [(1.5, 0.0, 1.5), (-0.1, 0.0, 1.5), (0.5, 2.0, 1.5), (0.5, -1.01, 1.5),
                                             (0.5, 0.0, -1.0), (0.5, 0.0, 0.0), (math.nan, 0.0, 1.5),
                                             (0.5, math.inf, 1.5), ("abc", 0.0, 1.5)])
def test_params_reject_out_of_range(r, eta, inertia):
    with pytest.raises(ParameterError) as info:
        CollisionParams(r, eta, inertia)
    assert info.value.name in {"r", "eta", "I"}
    assert "\n" not in str(info.value)


def test_named_bodies():
    assert inertia_coefficient("disk") == 0.5
    assert inertia_coefficient("sphere") == 0.4
    assert inertia_coefficient("ring") == 1.0
    assert inertia_coefficient("paper") == 1.5
    assert inertia_coefficient("2.5") == 2.5
    assert CollisionParams(0.5, 0.1, "disk").I == 0.5
    with pytest.raises(ParameterError):
        inertia_coefficient("cube")


def test_coefficients_closed_form():
    params = CollisionParams(0.2, 0.3, 1.5)
    a_n, a_t, b_w = params.coefficients()
    assert a_n == pytest.approx(0.6, rel=1e-15)
    assert a_t == pytest.approx(1.5 * 0.7 / 5.0, rel=1e-15)
    assert b_w == pytest.approx(0.7 / 5.0, rel=1e-15)
    assert not CollisionParams(0.2, 1.0).rotating and CollisionParams(0.2, 0.99).rotating
