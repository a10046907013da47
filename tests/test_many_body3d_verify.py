"""The 3D whole-cube verification (collapsecli.kernels.many_body3d_dd, collapsecli.core.many_body3d.whole_box):
the double-double engine against an mpmath twin of a small cube, collision for collision; the verdicts of built
scenes (a planar collapse and a deep transient in a gas); the splice; the driver and CLI.

References: the mpmath twin below (brute force over the 27 periodic images at 40 digits, the generic pair time and
rule of collapsecli.core.collision3d); the 2D three-body mpmath runs (a planar triple with spins along z follows the
2D rule bit for bit, DESIGN.md section 6); energy conservation at r = 1.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from collapsecli.core.collision3d import collide3d_smooth_twin, collide3d_twin, collision_time3d_twin
from collapsecli.core.many_body3d import whole_box as wb
from collapsecli.core.many_body3d.scene import SphereState, initial_state3d
from collapsecli.core.params import CollisionParams

TWIN_DIGITS = 40
#: The recorded times are the double-double times rounded to float64 (half an ulp) against the exact time rounded
#: (half an ulp): they agree to one ulp; two allow for the conversion by the power-of-two scale (exact) and slack.
TIME_ULPS = 2.0


def mpmath_box_run3d(state: SphereState, params: CollisionParams, collisions: int) -> list:
    """The first ``collisions`` collisions of the periodic cube ``state`` at TWIN_DIGITS digits, found by brute
    force (every pair, each of the 27 images, :func:`collision_time3d_twin` in mpmath): ``[(time, i, j, gap)]``,
    the gap the pair's gap right after the previous collision (inf for the first); the pair that just collided is
    skipped until one of its spheres collides with another (as in the engines)."""
    with mpmath.workdps(TWIN_DIGITS):
        f = mpmath.mpf
        L = f(float(state.box))
        pos = [[f(float(c)) for c in p] for p in state.pos]
        vel = [[f(float(c)) for c in v] for v in state.vel]
        spin = [[f(float(c)) for c in w] for w in state.spin]
        coeffs = params.coefficients(mpmath.mpf)
        images = [(a * L, b * L, c * L) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
        last = [-1] * state.n
        now, out, prev = f(0), [], None
        for _ in range(collisions):
            best, pair = mpmath.inf, None
            for i in range(state.n):
                for j in range(i + 1, state.n):
                    if last[i] == j and last[j] == i:
                        continue
                    dv = tuple(vel[j][k] - vel[i][k] for k in range(3))
                    for o in images:
                        dt = collision_time3d_twin(tuple(pos[j][k] - pos[i][k] + o[k] for k in range(3)), dv)
                        if dt < best:
                            best, pair = dt, (i, j, o)
            if pair is None:
                break
            i, j, o = pair
            gap = math.inf
            if prev is not None:  # at the previous collision: positions then were pos - v (best)
                d = [pos[j][k] - pos[i][k] + o[k] for k in range(3)]
                gap = float(mpmath.sqrt(sum(c * c for c in d)) - 2)
            for p, v in zip(pos, vel):
                for k in range(3):
                    p[k] += v[k] * best
            now += best
            d = [pos[j][k] - pos[i][k] + o[k] for k in range(3)]
            dist = mpmath.sqrt(sum(c * c for c in d))
            n = tuple(c / dist for c in d)
            if params.rotating:
                vi, vj, wi, wj = collide3d_twin(vel[i], vel[j], spin[i], spin[j], n, params, coeffs)
                spin[i], spin[j] = list(wi), list(wj)
            else:
                vi, vj = collide3d_smooth_twin(vel[i], vel[j], n, coeffs[0])
            vel[i], vel[j] = list(vi), list(vj)
            last[i], last[j] = j, i
            prev = now
            out.append((now, i, j, gap))
        return out


def _compare_with_twin(params, collisions):
    """32 spheres, nu = 0.2 (side 8.75: 4 cells per side, the engine's smallest): the same pairs in the same order,
    times within TIME_ULPS ulps, gaps within 1e-25 absolute (double-double positions of a few R, ~1e-31, amplified
    by the collisions in between) plus 2 ulps of float64."""
    state = initial_state3d(32, 0.2, seed=3, q=0.4, rotating=params.rotating)
    twin = mpmath_box_run3d(state, params, collisions)
    box = wb.box_collisions3d(state, params, collisions, anchor=5)
    assert len(twin) == len(box) == collisions
    for (t0, i0, j0, g0), (t1, i1, j1, g1) in zip(twin, box):
        assert (i0, j0) == (i1, j1)
        assert abs(float(t0) - t1) <= TIME_ULPS * np.spacing(float(t0))
        if math.isinf(g0):
            assert math.isinf(g1)
        else:
            assert abs(g0 - g1) <= 1e-25 + 2.0 * np.spacing(g0)


def test_whole_cube_equals_the_mpmath_twin_first_collisions():
    """The first 6 collisions of a rough cube (the fast check; the long one below is slow)."""
    _compare_with_twin(CollisionParams(0.6, 0.3, 0.4), 6)


@pytest.mark.slow
@pytest.mark.parametrize("params", [CollisionParams(0.6, 0.3, 0.4), CollisionParams(0.5, 1.0, 0.4)],
                         ids=["rough", "smooth"])
def test_whole_cube_equals_the_mpmath_twin_collision_for_collision(params):
    """30 collisions (~20 s each in mpmath)."""
    _compare_with_twin(params, 30)
