"""The eigenmode start of a three-body run, computed in mpmath so that it does not depend on the CPU.

:func:`collapsecli.core.three_body.eigenmode_scene` starts disks 1 and 2 on the dominant eigenvector of the
flat-surface map. A float64 LAPACK eigenvector differs between CPUs and BLAS builds in its last ulps, and a
50-digit run from it starts from a CPU-dependent state (DESIGN.md section 6: an extended-precision run computes
its initial condition in its own arithmetic). Here the matrix, its dominant eigenvalue and eigenvector, the
angle's cosine and sine and the velocities are all computed in mpmath at a stated number of digits:

- :func:`eigenmode_state` at ``dps`` digits gives the run's start in that arithmetic (an mpmath run at N digits
  uses N + :data:`GUARD_DIGITS`);
- rounded to float64 from :data:`FLOAT64_DPS` digits, it is the correctly rounded float64 start, the same on
  every machine.

Geometry and state as in :func:`~collapsecli.core.three_body.eigenmode_scene` (disk 0 at the origin, the collider
1 in contact along ``n^c = (-1, 0)``, the spectator 2 at surface gap ``gap`` along ``n^s = (cos theta, sin theta)``;
state ``(V^c, U^c, V^s, U^s)``, unit norm, ``V^c < 0``).
"""

from __future__ import annotations

import mpmath

from collapsecli.core.linear_recursion import recursion_matrix_generic

#: Digits of the computation that is rounded to the float64 start: 40 digits hold every float64 value's 17
#: digits with 23 to spare, so the rounding is correct unless a value lies within 1e-40 of a rounding midpoint.
FLOAT64_DPS = 40
#: Extra digits over the run's own, so the start is exact to the run's last digit.
GUARD_DIGITS = 10


def _projections_to_velocity(along_own, along_other, n_own, n_other):
    """The 2-vector ``u`` with ``u.n_own = along_own`` and ``u.n_other = along_other`` (least squares, i.e. no part
    normal to both, when the normals are parallel; then the residual tells whether it is exact)."""
    a, b = n_own
    c, d = n_other
    det = a * d - b * c
    if det != 0:
        return [(along_own * d - b * along_other) / det, (a * along_other - c * along_own) / det]
    # Parallel unit normals (theta = 0): u along n_own, the mean of the two projections (n_other = +-n_own).
    sign = a * c + b * d
    size = (along_own + sign * along_other) / 2
    return [size * a, size * b]


def eigenmode_state(params, theta_deg, gap, off_mode, dps: int, lam_hint: float):
    """``(x, v, e, residual)`` of the eigenmode start in mpmath at ``dps`` digits.

    ``x`` and ``v`` are 3 x 2 nested lists of ``mpf`` (positions and velocities of disks 0, 1, 2; spins are zero),
    ``e`` the unit dominant eigenvector ``(V^c, U^c, V^s, U^s)`` with ``V^c <= 0`` (before the off-mode part),
    ``residual`` the largest misfit of the projections (nonzero only at theta = 0 for a mode with tangential parts).
    ``lam_hint``: the float64 dominant eigenvalue; the mpmath eigenvalue nearest to it is taken (the float64 and
    mpmath verdicts agree on which one dominates; only its last digits differ).
    """
    with mpmath.workdps(dps):
        th = mpmath.radians(mpmath.mpf(theta_deg))
        cos_t, sin_t = mpmath.cos(th), mpmath.sin(th)
        matrix = mpmath.matrix(recursion_matrix_generic(mpmath.mpf(params.r), mpmath.mpf(params.eta),
                                                        mpmath.mpf(params.I), cos_t))
        values, vectors = mpmath.eig(matrix)
        k = min(range(4), key=lambda i: abs(values[i] - lam_hint))
        column = [vectors[i, k] for i in range(4)]
        big = max(range(4), key=lambda i: abs(column[i]))
        phase = column[big] / abs(column[big])  # largest component real and positive (a real vector then)
        e = [mpmath.re(a / phase) for a in column]
        norm = mpmath.sqrt(sum(a * a for a in e))
        e = [a / norm for a in e]
        if e[0] > 0:
            e = [-a for a in e]
        state = list(e)
        if off_mode:
            least = min(range(4), key=lambda i: abs(e[i]))
            q = [(1 if i == least else 0) - e[least] * e[i] for i in range(4)]
            q_norm = mpmath.sqrt(sum(a * a for a in q))
            state = [s + mpmath.mpf(off_mode) * a / q_norm for s, a in zip(state, q)]
        n_c = (mpmath.mpf(-1), mpmath.mpf(0))
        n_s = (cos_t, sin_t)
        u_c = _projections_to_velocity(state[0], state[1], n_c, n_s)
        u_s = _projections_to_velocity(state[2], state[3], n_s, n_c)

        def dot(u, n):
            return u[0] * n[0] + u[1] * n[1]

        residual = max(abs(dot(u_c, n_c) - state[0]), abs(dot(u_c, n_s) - state[1]),
                       abs(dot(u_s, n_s) - state[2]), abs(dot(u_s, n_c) - state[3]))
        zero = mpmath.mpf(0)
        spectator = 2 + mpmath.mpf(gap)
        x = [[zero, zero], [2 * n_c[0], 2 * n_c[1]], [spectator * cos_t, spectator * sin_t]]
        v = [[zero, zero], u_c, u_s]
        return x, v, e, residual
