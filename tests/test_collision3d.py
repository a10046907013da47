"""The 3D collision rule of rough spheres: planar reduction to the 2D rule bit for bit, the rule itself, its
conservation laws, kernel against twin, and the first 3D trap (u_n must not go through the spin term)."""

import math

import mpmath
import numpy as np
import pytest

from collapsecli.core.collision import collide_twin
from collapsecli.core.collision3d import (collide3d_smooth_twin, collide3d_twin, contact_velocity3d, cross3, dot3,
                                          kinetic_energy3d)
from collapsecli.core.params import BODIES, CollisionParams
from collapsecli.kernels.collision import collide, collide_smooth
from collapsecli.kernels.collision3d import collide3d, collide3d_smooth

EPS = float(np.finfo(float).eps)
# One 3D collision is ~60 flops on numbers of the size of the largest velocity or spin ("scale"); a derived
# quantity (a component of u', a momentum sum) combines a few dozen rounded terms of at most that size, each off by
# half an ulp: 128 eps * scale bounds it with margin and stays ~3e-14 relative, far below any physical effect.
ROUNDOFF = 128 * EPS


def _unit(rng):
    n = rng.normal(size=3)
    return tuple(float(a) for a in n / np.linalg.norm(n))


def _random_pair(rng, scale=3.0):
    v_i, v_j, w_i, w_j = (tuple(float(a) for a in rng.normal(scale=scale, size=3)) for _ in range(4))
    return v_i, v_j, w_i, w_j, _unit(rng)


def _random_params(rng):
    return CollisionParams(rng.uniform(0, 1), rng.uniform(-1, 1), float(rng.choice(list(BODIES.values()))))


def _tangential(u, n):
    u_n = dot3(u, n)
    return tuple(u[k] - u_n * n[k] for k in range(3))


def _flat(vix, viy, wi, vjx, vjy, wj, nx, ny):
    """The 3D arguments of a planar collision: z components zero, spins along z."""
    return (vix, viy, 0.0, 0.0, 0.0, wi, vjx, vjy, 0.0, 0.0, 0.0, wj, nx, ny, 0.0)


def test_planar_restriction_is_the_2d_rule_bit_for_bit(rng):
    """In the plane z = 0 with spins along z every number equals the 2D rule's (== also identifies -0.0 and 0.0:
    the two differ only in the sign of exact zeros, which no later operation turns into a different number)."""
    for _ in range(3000):
        params = _random_params(rng)
        a_n, a_t, b_w = params.coefficients()
        scale = 10.0 ** rng.uniform(-12, 3, size=6)  # also tiny normal velocities against large spins
        vix, viy, wi, vjx, vjy, wj = rng.normal(size=6) * scale
        phi = rng.uniform(0, 2 * math.pi)
        nx, ny = math.cos(phi), math.sin(phi)
        flat = collide3d(*_flat(vix, viy, wi, vjx, vjy, wj, nx, ny), a_n, a_t, b_w)
        two_d = collide(vix, viy, wi, vjx, vjy, wj, nx, ny, a_n, a_t, b_w)
        assert (flat[0], flat[1], flat[5], flat[6], flat[7], flat[11]) == two_d
        assert flat[2] == flat[3] == flat[4] == flat[8] == flat[9] == flat[10] == 0.0
        v_i2, v_j2, w_i2, w_j2 = collide3d_twin((vix, viy, 0.0), (vjx, vjy, 0.0), (0.0, 0.0, wi), (0.0, 0.0, wj),
                                                (nx, ny, 0.0), params)
        tv_i, tv_j, tw_i, tw_j = collide_twin((vix, viy), (vjx, vjy), wi, wj, (nx, ny), params)
        assert (v_i2[:2], v_j2[:2], w_i2[2], w_j2[2]) == (tv_i, tv_j, tw_i, tw_j)
        smooth = collide3d_smooth(vix, viy, 0.0, vjx, vjy, 0.0, nx, ny, 0.0, a_n)
        assert (smooth[0], smooth[1], smooth[3], smooth[4]) == collide_smooth(vix, viy, vjx, vjy, nx, ny, a_n)


def test_kernel_equals_twin_bit_for_bit(rng):
    for _ in range(2000):
        params = _random_params(rng)
        a_n, a_t, b_w = params.coefficients()
        v_i, v_j, w_i, w_j, n = _random_pair(rng)
        got = collide3d(*v_i, *w_i, *v_j, *w_j, *n, a_n, a_t, b_w)
        v_i2, v_j2, w_i2, w_j2 = collide3d_twin(v_i, v_j, w_i, w_j, n, params)
        assert got == (*v_i2, *w_i2, *v_j2, *w_j2)
        assert collide3d_smooth(*v_i, *v_j, *n, a_n) == tuple(a for v in collide3d_smooth_twin(v_i, v_j, n, a_n)
                                                              for v in [v] for a in v)


def test_smooth_kernel_equals_general_kernel_at_eta_one(rng):
    params = CollisionParams(0.4, 1.0, 0.4)
    a_n, a_t, b_w = params.coefficients()
    zero = (0.0, 0.0, 0.0)
    for _ in range(500):
        v_i, v_j, _, _, n = _random_pair(rng)
        full = collide3d(*v_i, *zero, *v_j, *zero, *n, a_n, a_t, b_w)
        assert (*full[0:3], *full[6:9]) == collide3d_smooth(*v_i, *v_j, *n, a_n)


def test_rule_normal_and_tangential_restitution_in_float(rng):
    for _ in range(1000):
        params = _random_params(rng)
        v_i, v_j, w_i, w_j, n = _random_pair(rng)
        scale = max(1.0, *(abs(a) for a in (*v_i, *v_j, *w_i, *w_j)))
        u = contact_velocity3d(v_i, v_j, w_i, w_j, n)
        u2 = contact_velocity3d(*collide3d_twin(v_i, v_j, w_i, w_j, n, params), n)
        assert abs(dot3(u2, n) + params.r * dot3(u, n)) <= ROUNDOFF * scale
        for a, b in zip(_tangential(u2, n), _tangential(u, n)):
            assert abs(a - params.eta * b) <= ROUNDOFF * scale


def test_extended_precision_twin_obeys_the_rule_to_its_precision(rng):
    params = CollisionParams(0.3, -0.4, 0.4)
    with mpmath.workdps(50):
        coefficients = params.coefficients(mpmath.mpf)
        for _ in range(20):
            v_i, v_j, w_i, w_j = (tuple(mpmath.mpf(float(a)) for a in rng.normal(size=3)) for _ in range(4))
            m = [mpmath.mpf(float(a)) for a in rng.normal(size=3)]
            norm = mpmath.sqrt(sum(a * a for a in m))
            n = tuple(a / norm for a in m)
            u = contact_velocity3d(v_i, v_j, w_i, w_j, n)
            u2 = contact_velocity3d(*collide3d_twin(v_i, v_j, w_i, w_j, n, None, coefficients), n)
            # 50 digits, O(1) numbers: residuals at the 1e-48 level; 1e-45 leaves three decades of margin.
            assert abs(dot3(u2, n) + mpmath.mpf(params.r) * dot3(u, n)) < mpmath.mpf("1e-45")
            for a, b in zip(_tangential(u2, n), _tangential(u, n)):
                assert abs(a - mpmath.mpf(params.eta) * b) < mpmath.mpf("1e-45")


def test_momentum_and_contact_angular_momenta_conserved(rng):
    """Total momentum, and each sphere's angular momentum about the contact point: the contact point is
    ``x_i + n = x_j - n``, so ``L_i = q w_i - n x v_i`` and ``L_j = q w_j + n x v_j`` (unit mass and radius)."""
    for _ in range(1000):
        params = _random_params(rng)
        q = params.I
        v_i, v_j, w_i, w_j, n = _random_pair(rng)
        scale = max(1.0, *(abs(a) for a in (*v_i, *v_j, *w_i, *w_j)))
        v_i2, v_j2, w_i2, w_j2 = collide3d_twin(v_i, v_j, w_i, w_j, n, params)

        def contact_l(v, w, sign):
            nv = cross3(n, v)
            return tuple(q * w[k] + sign * nv[k] for k in range(3))

        for k in range(3):
            assert abs((v_i2[k] + v_j2[k]) - (v_i[k] + v_j[k])) <= ROUNDOFF * scale
            assert abs(contact_l(v_i2, w_i2, -1)[k] - contact_l(v_i, w_i, -1)[k]) <= ROUNDOFF * scale
            assert abs(contact_l(v_j2, w_j2, 1)[k] - contact_l(v_j, w_j, 1)[k]) <= ROUNDOFF * scale
        # the spin components along the normal do not change
        assert abs(dot3(w_i2, n) - dot3(w_i, n)) <= ROUNDOFF * scale
        assert abs(dot3(w_j2, n) - dot3(w_j, n)) <= ROUNDOFF * scale


@pytest.mark.parametrize("eta", [1.0, -1.0])
def test_elastic_collisions_conserve_energy(rng, eta):
    params = CollisionParams(1.0, eta, 0.4)
    for _ in range(500):
        v_i, v_j, w_i, w_j, n = _random_pair(rng)
        before = kinetic_energy3d((v_i, v_j), (w_i, w_j), params.I)
        v_i2, v_j2, w_i2, w_j2 = collide3d_twin(v_i, v_j, w_i, w_j, n, params)
        after = kinetic_energy3d((v_i2, v_j2), (w_i2, w_j2), params.I)
        assert abs(after - before) <= ROUNDOFF * max(before, 1.0)


def test_energy_loss_closed_form(rng):
    """Energy change ``-(1 - r^2)/4 u_n^2 - (1 - eta^2) q/(4 (1 + q)) |u_t|^2`` (the 2D closed form, u_t a vector)."""
    for _ in range(500):
        params = _random_params(rng)
        q = params.I
        v_i, v_j, w_i, w_j, n = _random_pair(rng)
        u = contact_velocity3d(v_i, v_j, w_i, w_j, n)
        ut = _tangential(u, n)
        expected = (-(1 - params.r ** 2) / 4 * dot3(u, n) ** 2
                    - (1 - params.eta ** 2) * q / (4 * (1 + q)) * dot3(ut, ut))
        before = kinetic_energy3d((v_i, v_j), (w_i, w_j), q)
        after = kinetic_energy3d(collide3d_twin(v_i, v_j, w_i, w_j, n, params)[:2],
                                 collide3d_twin(v_i, v_j, w_i, w_j, n, params)[2:], q)
        assert abs((after - before) - expected) <= ROUNDOFF * max(before, 1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_normal_velocity_free_of_spin_roundoff(rng, dim):
    """Trap 1 (DESIGN.md section 6): spins of order 1 against a normal relative velocity of 1e-12 (a smooth
    sphere's spin energy kept while T_tr falls). u_n' = -r u_n must hold to round-off of the *velocities*
    (eps * 1e-12), not of the spins (eps * 1 = 2e-16, i.e. 2e-4 of u_n): the rule forms u_n from v_j - v_i alone."""
    params = CollisionParams(0.5, 1.0, 0.4)  # smooth: the spins must not change u_n at all
    a_n, a_t, b_w = params.coefficients()
    for _ in range(300):
        n = _unit(rng) if dim == 3 else (lambda p: (math.cos(p), math.sin(p), 0.0))(rng.uniform(0, 2 * math.pi))
        speed = 1e-12
        v_i = tuple(float(a) for a in rng.normal(scale=speed, size=3))
        v_j = tuple(v_i[k] - speed * n[k] for k in range(3))  # approaching at 1e-12
        w = tuple(float(a) for a in rng.normal(size=3))
        u_n = dot3(tuple(v_j[k] - v_i[k] for k in range(3)), n)
        if dim == 3:
            out = collide3d(*v_i, *w, *v_j, *w, *n, a_n, a_t, b_w)
            v_i2, v_j2 = out[0:3], out[6:9]
        else:
            out = collide(v_i[0], v_i[1], w[2], v_j[0], v_j[1], w[2], n[0], n[1], a_n, a_t, b_w)
            v_i2, v_j2 = (out[0], out[1], 0.0), (out[3], out[4], 0.0)
            u_n = dot3((v_j[0] - v_i[0], v_j[1] - v_i[1], 0.0), n)
        u_n2 = dot3(tuple(v_j2[k] - v_i2[k] for k in range(3)), n)
        assert abs(u_n2 + params.r * u_n) <= ROUNDOFF * speed
