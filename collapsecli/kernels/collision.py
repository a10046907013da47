"""Pair collision rule and pair collision time for 2D rough inelastic disks (float64, numba).

Conventions (DESIGN.md section 2): unit radius and mass, contact at centre distance 2; ``n`` is the unit vector
from disk i to disk j, ``t = z x n = (-n_y, n_x)``; the relative contact-point velocity is
``u = v_j - v_i - (w_i + w_j) t``. The rule (paper eq. 1) is ``u_n' = -r u_n``, ``u_t' = eta u_t``.

The coefficients come precomputed from :meth:`collapsecli.core.params.CollisionParams.coefficients`:
``a_n = (1 + r)/2``, ``a_t = I (1 - eta) / (2 (I + 1))``, ``b_w = (1 - eta) / (2 (I + 1))``. The impulse on j is
``P = -a_n u_n n - a_t u_t t`` (i receives ``-P``) and both spins change by ``b_w u_t``.

Twins: :func:`collapsecli.core.collision.collide_twin` and :func:`collapsecli.core.collision.collision_time_twin`.
"""

import math

from collapsecli.kernels.jit import kernel

# Dekker's splitter 2**27 + 1: splits a float64 into two halves whose products are exact.
_SPLITTER = 134217729.0


@kernel
def collide(vix, viy, wi, vjx, vjy, wj, nx, ny, a_n, a_t, b_w):
    """Velocities and spins of disks i and j after their collision.

    Scalars in, a tuple ``(vix', viy', wi', vjx', vjy', wj')`` out; ``(nx, ny)`` is the unit normal from i to j.
    """
    tx = -ny
    ty = nx
    spin_sum = wi + wj
    ux = vjx - vix - spin_sum * tx
    uy = vjy - viy - spin_sum * ty
    u_n = ux * nx + uy * ny
    u_t = ux * tx + uy * ty
    p_n = -a_n * u_n
    p_t = -a_t * u_t
    px = p_n * nx + p_t * tx
    py = p_n * ny + p_t * ty
    dw = b_w * u_t
    return vix - px, viy - py, wi + dw, vjx + px, vjy + py, wj + dw


@kernel
def collide_smooth(vix, viy, vjx, vjy, nx, ny, a_n):
    """Collision of smooth disks (eta = 1): only the normal relative velocity changes; no spin arithmetic.

    Returns ``(vix', viy', vjx', vjy')``; equal bit for bit to :func:`collide` with ``a_t = b_w = 0`` and zero spins.
    """
    u_n = (vjx - vix) * nx + (vjy - viy) * ny
    p_n = -a_n * u_n
    px = p_n * nx
    py = p_n * ny
    return vix - px, viy - py, vjx + px, vjy + py


@kernel
def _two_square(a):
    """``(p, e)`` with ``p = fl(a*a)`` and ``p + e = a*a`` exactly (Dekker, no FMA needed)."""
    c = _SPLITTER * a
    hi = c - (c - a)
    lo = a - hi
    p = a * a
    e = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo
    return p, e


@kernel
def contact_excess(dx, dy):
    """``dx**2 + dy**2 - 4`` for a centre-to-centre vector ``(dx, dy)``, accurate to a few ulp of the result.

    Near contact the naive sum loses everything below ``ulp(4) ~ 9e-16`` in absolute terms (a 10% error at a gap of
    1e-15); the squares are formed exactly (Dekker) and the sum compensated (Knuth's two-sum), so the excess, and
    the collision time proportional to it, stays accurate to relative round-off at any gap.
    """
    px, ex = _two_square(dx)
    py, ey = _two_square(dy)
    s = px + py
    z = s - px
    err = (px - (s - z)) + (py - z)  # two-sum: s + err = px + py exactly
    return (s - 4.0) + (err + ex + ey)  # s - 4 is exact for s in [2, 8] (Sterbenz)


@kernel
def collision_time(dx, dy, dvx, dvy):
    """Time until two disks with relative position ``(dx, dy)`` and relative velocity ``(dvx, dvy)`` touch.

    Relative vectors are j minus i. With ``b = dx.dv``, ``c = |dx|^2 - 4`` and ``D = b^2 - |dv|^2 c``: no event
    (``inf``) if ``b >= 0`` (receding or grazing) or ``D < 0`` (missing); otherwise the cancellation-free root
    ``t = c / (-b + sqrt(D))``. An exact graze (``D = 0``: the disks would touch with zero normal velocity, no
    normal impulse) is no event either. For an overlapping, approaching pair (``c < 0``) the result is
    negative: the caller decides whether that is round-off (collide now) or lost precision.
    """
    b = dx * dvx + dy * dvy
    if b >= 0.0:
        return math.inf
    c = contact_excess(dx, dy)
    discriminant = b * b - (dvx * dvx + dvy * dvy) * c
    if discriminant <= 0.0:
        return math.inf
    return c / (-b + math.sqrt(discriminant))
