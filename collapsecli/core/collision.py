"""The collision model: slow, generic twins of the pair rule and the pair collision time, plus checks.

These functions are plain Python and work in any arithmetic that has + - * / and a square root: ``float``
(then they agree bit for bit with :mod:`collapsecli.kernels.collision`) or ``mpmath.mpf`` at any precision
(then they are the extended-precision path and the reference of the tests).

Vectors are 2-tuples; spins are scalars (2D disks, omega along z). Conventions: DESIGN.md section 2.
"""

from __future__ import annotations

import math

import mpmath

from collapsecli.core.params import CollisionParams


def sqrt(x):
    """Square root in the arithmetic of ``x`` (mpmath for ``mpf``, else :func:`math.sqrt`)."""
    return mpmath.sqrt(x) if isinstance(x, mpmath.mpf) else math.sqrt(x)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def tangent(n):
    """``t = z x n = (-n_y, n_x)``."""
    return (-n[1], n[0])


def contact_velocity(v_i, v_j, w_i, w_j, n):
    """Relative velocity of the contact points, ``u = v_j - v_i - (w_i + w_j) t`` (2-tuple)."""
    t = tangent(n)
    s = w_i + w_j
    return (v_j[0] - v_i[0] - s * t[0], v_j[1] - v_i[1] - s * t[1])


def collide_twin(v_i, v_j, w_i, w_j, n, params: CollisionParams, coefficients=None):
    """State of disks i and j after their collision: ``(v_i', v_j', w_i', w_j')``.

    ``n`` is the unit normal from i to j. The impulse on j is ``P = -a_n u_n n - a_t u_t t`` (i gets ``-P``) and both
    spins change by ``b_w u_t``, with the coefficients of :meth:`CollisionParams.coefficients` (pass them in the
    arithmetic you work in; by default they are float).
    """
    a_n, a_t, b_w = params.coefficients() if coefficients is None else coefficients
    t = tangent(n)
    u_n = _dot((v_j[0] - v_i[0], v_j[1] - v_i[1]), n)  # from the velocities alone, never through u
    u = contact_velocity(v_i, v_j, w_i, w_j, n)
    u_t = _dot(u, t)
    p_n = -a_n * u_n
    p_t = -a_t * u_t
    p = (p_n * n[0] + p_t * t[0], p_n * n[1] + p_t * t[1])
    dw = b_w * u_t
    v_i_new = (v_i[0] - p[0], v_i[1] - p[1])
    v_j_new = (v_j[0] + p[0], v_j[1] + p[1])
    return v_i_new, v_j_new, w_i + dw, w_j + dw


def energy_change_closed_form(u_n, u_t, params: CollisionParams):
    """Energy change of one collision: ``-(1 - r^2)/4 u_n^2 - (1 - eta^2) I / (4 (I + 1)) u_t^2`` (m = R = 1)."""
    r, eta, inertia = params.r, params.eta, params.I
    return -(1 - r * r) / 4 * u_n * u_n - (1 - eta * eta) * inertia / (4 * (inertia + 1)) * u_t * u_t


def kinetic_energy(velocities, spins, inertia):
    """``sum v^2/2 + (I/2) sum w^2`` for sequences of 2-vectors and scalar spins (unit mass)."""
    return sum(_dot(v, v) for v in velocities) / 2 + inertia * sum(w * w for w in spins) / 2


def contact_excess_twin(dx, dy):
    """``dx^2 + dy^2 - 4``: exact-as-possible in the given arithmetic.

    For ``float`` it runs the same compensated algorithm as the kernel (the naive sum would lose everything
    below ~1e-15); for ``mpf`` it is the direct formula at the working precision.
    """
    if isinstance(dx, float) and isinstance(dy, float):
        from collapsecli.kernels.collision import contact_excess

        return contact_excess.py_func(dx, dy) if hasattr(contact_excess, "py_func") else contact_excess(dx, dy)
    return dx * dx + dy * dy - 4


def discriminant_twin(dx, dv, b, c):
    """``D = b^2 - |dv|^2 c`` in the arithmetic of the inputs.

    For ``float`` it follows the kernel exactly (recomputed without cancellation near grazes, see
    :func:`collapsecli.kernels.collision.graze_discriminant`); for ``mpf`` it is the direct formula.
    """
    discriminant = b * b - _dot(dv, dv) * c
    if isinstance(b, float):
        from collapsecli.kernels import collision as kc

        if discriminant < kc.GRAZE_FRACTION * (b * b):
            graze = getattr(kc.graze_discriminant, "py_func", kc.graze_discriminant)
            discriminant = graze(dx[0], dx[1], dv[0], dv[1])
    return discriminant


def collision_time_twin(dx, dv):
    """Time until contact of two disks (relative position ``dx`` and velocity ``dv``, j minus i), or ``inf``.

    No event if ``b = dx.dv >= 0`` or ``D = b^2 - |dv|^2 c <= 0`` (missing or an exact graze) with
    ``c = |dx|^2 - 4``; else ``c / (-b + sqrt(D))``.
    Negative for an approaching overlapping pair. Works in float and in mpmath.
    """
    b = _dot(dx, dv)
    if b >= 0:
        return math.inf
    c = contact_excess_twin(dx[0], dx[1])
    discriminant = discriminant_twin(dx, dv, b, c)
    if discriminant <= 0:
        return math.inf
    return c / (-b + sqrt(discriminant))
