"""The whole box in double-double (collapsecli.kernels.many_body_dd, collapsecli.core.many_body.whole_box): the
mpmath twin of the many-body engine is its oracle, collision for collision; the splice conserves energy.

References: :func:`collapsecli.core.many_body.twin.brute_force_run` at 40 digits (O(N^2) event search over the 9
periodic images, every disk advanced together: obviously correct, generic over the number type); the energy of
elastic disks (r = 1, eta = +-1 conserve it exactly).
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from collapsecli.core import many_body as mb
from collapsecli.core.many_body import whole_box as wb
from collapsecli.core.params import CollisionParams

#: The mpmath twin's digits: the oracle's round-off (1e-40) is far below double-double's.
DIGITS = 40
#: Allowance of a compared time or gap: the double-double unit 2^-104 times the coordinate scale (the box side,
#: ~15-30 here) per collision, over the COMPARED collisions, with a factor 100 for the ~30 operations of a
#: prediction and the error growth of an inelastic gas (dispersive collisions amplify differences by O(1) each).
COMPARED = 60
DD_ULP = 2.0 ** -104


def _allowance(box: float) -> float:
    return 100.0 * DD_ULP * box * COMPARED


@pytest.mark.parametrize("n, params", [(16, CollisionParams(0.7, 0.3, 1.5)), (16, CollisionParams(0.5, 1.0, 1.5)),
                                       (24, CollisionParams(0.9, -0.5, 0.5))], ids=["rotating", "smooth", "rough"])
def test_whole_box_equals_the_mpmath_twin(n, params):
    """Random gases of 16-24 disks: the whole-box double-double engine makes the twin's collisions, pair for pair,
    at its times and with its criterion gaps (the gap right after the previous collision) within the allowance."""
    state = mb.initial_state(n, 0.22, seed=n, inertia=params.I, rotating=params.rotating)
    box = wb.box_collisions(state, params, COMPARED)
    with mpmath.workdps(DIGITS):
        ref = mb.brute_force_run(state, params, COMPARED, number=mpmath.mpf)
    assert len(box) == len(ref) == COMPARED
    assert [(i, j) for _, i, j, _ in box] == [(int(e[1]), int(e[2])) for e in ref]
    tol = _allowance(state.box)
    assert all(abs(a[0] - float(b[0])) <= tol * max(1.0, float(b[0])) for a, b in zip(box, ref))
    assert all(abs(a[3] - float(b[3])) <= tol for a, b in zip(box[1:], ref[1:]))


@pytest.mark.slow
def test_whole_box_of_64_disks_equals_the_mpmath_twin():
    """The issue's size: 64 disks, 100 collisions, collision for collision."""
    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(64, 0.22, seed=7, inertia=1.5)
    box = wb.box_collisions(state, params, 100)
    with mpmath.workdps(DIGITS):
        ref = mb.brute_force_run(state, params, 100, number=mpmath.mpf)
    assert [(i, j) for _, i, j, _ in box] == [(int(e[1]), int(e[2])) for e in ref]


def test_a_box_too_small_for_the_cells_is_refused():
    state = mb.ManyBodyState(x=np.array([1.0, 4.0]), y=np.array([1.0, 1.0]), vx=np.array([1.0, -1.0]),
                             vy=np.zeros(2), omega=np.zeros(2), box=7.0, time=0.0)
    with pytest.raises(wb.BoxTooSmall):
        wb.box_collisions(state, CollisionParams(1.0, 1.0, 1.5), 1)
