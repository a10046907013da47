"""The stable pair collision time (DESIGN.md section 4): hand cases, residuals, no-event cases, near contact."""

import math

import mpmath
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from collapsecli.core.collision import collision_time_twin
from collapsecli.kernels.collision import collision_time, contact_excess

EPS = float(np.finfo(float).eps)
# The time is c / (-b + sqrt(D)): c is compensated (<= 2 ulp), b, D, sqrt, the sum and the quotient add a few ulp
# each, all without cancellation (-b > 0, sqrt(D) >= 0). 16 eps bounds that chain with margin.
TIME_RTOL = 16 * EPS


@pytest.mark.parametrize(
    "dx, dv, expected",
    [
        ((3.0, 0.0), (-1.0, 0.0), 1.0),  # head on, gap 1, unit speed
        ((4.0, 0.0), (-0.5, 0.0), 4.0),  # head on, gap 2, half speed
        ((0.0, -6.0), (0.0, 2.0), 2.0),  # along y
        ((10.0, 1.0), (-1.0, 0.0), 10.0 - math.sqrt(3.0)),  # oblique: (10 - t)^2 + 1 = 4
        ((2.0, 0.0), (-1.0, 0.0), 0.0),  # touching and approaching: collides now
    ],
)
def test_hand_computed_times(dx, dv, expected):
    assert collision_time(dx[0], dx[1], dv[0], dv[1]) == pytest.approx(expected, rel=TIME_RTOL, abs=0.0)
    assert collision_time_twin(dx, dv) == pytest.approx(expected, rel=TIME_RTOL, abs=0.0)


@pytest.mark.parametrize(
    "dx, dv",
    [
        ((3.0, 0.0), (1.0, 0.0)),  # receding
        ((3.0, 0.0), (0.0, 1.0)),  # b = 0: moving sideways
        ((10.0, 2.0), (-1.0, 0.0)),  # exact graze (D = 0)
        ((10.0, 2.0 + 1e-9), (-1.0, 0.0)),  # just missing (D < 0)
        ((3.0, 0.0), (0.0, 0.0)),  # at rest
    ],
)
def test_no_event(dx, dv):
    assert collision_time(dx[0], dx[1], dv[0], dv[1]) == math.inf
    assert collision_time_twin(dx, dv) == math.inf


def test_overlapping_approaching_pair_gives_negative_time():
    assert collision_time(1.9, 0.0, -1.0, 0.0) < 0.0


coordinate = st.floats(min_value=-20, max_value=20, allow_nan=False)


@given(st.floats(2.0001, 30.0), st.floats(0, 2 * math.pi), st.floats(-0.999, 0.999), st.floats(1e-3, 1e3))
def test_residual_at_returned_time(distance, phi, aim, speed):
    # Aim the relative velocity within the cone that hits: offset angle aim * asin(2 / distance) from head-on.
    dx, dy = distance * math.cos(phi), distance * math.sin(phi)
    psi = phi + math.pi + aim * math.asin(2.0 / distance)
    dvx, dvy = speed * math.cos(psi), speed * math.sin(psi)
    t = collision_time(dx, dy, dvx, dvy)
    assert math.isfinite(t) and t >= 0.0
    # Distance at t, evaluated exactly (mpmath) from the float inputs: it must be 2 up to the round-off that the
    # float time carries, |dv| t TIME_RTOL, plus the rounding of the inputs' excess.
    with mpmath.workdps(40):
        px = mpmath.mpf(dx) + mpmath.mpf(dvx) * mpmath.mpf(t)
        py = mpmath.mpf(dy) + mpmath.mpf(dvy) * mpmath.mpf(t)
        residual = abs(mpmath.sqrt(px * px + py * py) - 2)
    assert residual <= (speed * t + distance) * TIME_RTOL


@pytest.mark.parametrize("gap", [1e-12, 1e-13, 1e-14, 1e-15])
def test_near_contact_times_match_mpmath(gap, rng):
    for _ in range(200):
        phi = rng.uniform(0, 2 * math.pi)
        dx, dy = (2.0 + gap) * math.cos(phi), (2.0 + gap) * math.sin(phi)
        # approaching: velocity with a negative component along the separation
        psi = phi + math.pi + rng.uniform(-1.2, 1.2)
        speed = 10.0 ** rng.uniform(-3, 1)
        dvx, dvy = speed * math.cos(psi), speed * math.sin(psi)
        t = collision_time(dx, dy, dvx, dvy)
        with mpmath.workdps(50):
            reference = collision_time_twin((mpmath.mpf(dx), mpmath.mpf(dy)), (mpmath.mpf(dvx), mpmath.mpf(dvy)))
        assert reference > 0
        assert abs(t - reference) <= TIME_RTOL * reference


def test_compensated_excess_is_needed_and_accurate():
    # Near contact the naive |dx|^2 - 4 is wrong by up to ulp(4) ~ 9e-16 in absolute terms; the kernel is not.
    dx, dy = 1.2 + 3e-16, math.sqrt(4.0 - 1.44) + 1e-15
    with mpmath.workdps(50):
        exact = mpmath.mpf(dx) ** 2 + mpmath.mpf(dy) ** 2 - 4
    naive = dx * dx + dy * dy - 4.0
    compensated = contact_excess(dx, dy)
    assert abs(compensated - exact) <= 2 * EPS * abs(exact)
    assert abs(naive - exact) > 1e-3 * abs(exact)  # shows what the compensation buys


@given(coordinate, coordinate)
def test_excess_matches_mpmath_everywhere(dx, dy):
    with mpmath.workdps(50):
        exact = mpmath.mpf(dx) ** 2 + mpmath.mpf(dy) ** 2 - 4
    # the final rounding is half an ulp of the result; the compensation terms add at most a few ulp of eps*|dx|^2
    # relative to it, which is below one ulp of the result except for |result| << eps.
    bound = 2 * EPS * abs(float(exact)) + 4 * EPS * EPS * (dx * dx + dy * dy)
    assert abs(contact_excess(dx, dy) - exact) <= bound


@pytest.mark.parametrize("offset", [-1e-15, -1e-14, -1e-12, -1e-9, 1e-15, 1e-12])
def test_near_graze_hit_or_miss_decided_as_in_exact_arithmetic(offset, rng):
    # A pair passing at impact parameter 2 + offset: the naive D = b^2 - |dv|^2 c cancels to zero or below at
    # |offset| ~ 1e-15; the compensated discriminant decides as 50-digit arithmetic on the same floats does, and
    # the time of a hit is accurate to TIME_RTOL.
    for _ in range(100):
        phi = rng.uniform(0, 2 * math.pi)
        distance = rng.uniform(3.0, 30.0)
        ex, ey = math.cos(phi), math.sin(phi)  # direction of travel
        px, py = -ey, ex  # sideways
        dx = -distance * ex + (2.0 + offset) * px
        dy = -distance * ey + (2.0 + offset) * py
        speed = 10.0 ** rng.uniform(-2, 1)
        dvx, dvy = speed * ex, speed * ey
        t = collision_time(dx, dy, dvx, dvy)
        with mpmath.workdps(50):
            reference = collision_time_twin((mpmath.mpf(dx), mpmath.mpf(dy)), (mpmath.mpf(dvx), mpmath.mpf(dvy)))
        assert math.isinf(t) == mpmath.isinf(reference)
        if not math.isinf(t):
            assert abs(t - reference) <= TIME_RTOL * reference
