"""Pair collision rule and pair collision time for 2D rough inelastic disks (float64, numba).

Conventions (DESIGN.md section 2): unit radius and mass, contact at centre distance 2; ``n`` is the unit vector
from disk i to disk j, ``t = z x n = (-n_y, n_x)``; the relative contact-point velocity is
``u = v_j - v_i - (w_i + w_j) t``. The rule (paper eq. 1) is ``u_n' = -r u_n``, ``u_t' = eta u_t``; the normal
part is formed as ``u_n = (v_j - v_i).n``, never through ``u``.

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
    dvx = vjx - vix
    dvy = vjy - viy
    # u_n from the velocities alone: the spin term has no normal component, but through u its round-off would
    # enter u_n (DESIGN.md section 6); this order also makes the 3D rule reduce to this one bit for bit.
    u_n = dvx * nx + dvy * ny
    ux = dvx - spin_sum * tx
    uy = dvy - spin_sum * ty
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
def _two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``s + e = a + b`` exactly (Knuth)."""
    s = a + b
    z = s - a
    return s, (a - (s - z)) + (b - z)


@kernel
def _two_product(a, b):
    """``(p, e)`` with ``p = fl(a*b)`` and ``p + e = a*b`` exactly (Dekker, no FMA needed)."""
    ca = _SPLITTER * a
    a_hi = ca - (ca - a)
    a_lo = a - a_hi
    cb = _SPLITTER * b
    b_hi = cb - (cb - b)
    b_lo = b - b_hi
    p = a * b
    return p, ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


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
def gap_from_excess(c):
    """Surface gap ``sqrt(4 + c) - 2`` from the contact excess ``c = |dx|^2 - 4``, without cancellation."""
    return c / (math.sqrt(4.0 + c) + 2.0)


#: Below this fraction of b^2 the discriminant b^2 - |dv|^2 c is recomputed without cancellation: the naive form
#: carries an absolute error of a few eps b^2, which the root amplifies by |b| / (2 sqrt(D)) in relative terms.
#: At D = b^2 / 16 that factor is 2; below it (near grazes, distant pairs) the compensated form is used.
GRAZE_FRACTION = 1.0 / 16.0


@kernel
def graze_discriminant(dx, dy, dvx, dvy):
    """``D = b^2 - |dv|^2 (|dx|^2 - 4)`` without cancellation, as ``4 |dv|^2 - (dx x dv)^2`` (Lagrange's identity).

    Both terms are formed as exact double-float sums (Dekker products, two-sum); near a graze they agree to many
    digits and their difference is exact (Sterbenz), so a pair that passes at an impact parameter 2 - 1e-15 is
    still told apart from a miss.
    """
    p1, e1 = _two_square(dvx)
    p2, e2 = _two_square(dvy)
    speed2, e_speed2 = _two_sum(p1, p2)
    speed2_lo = e_speed2 + e1 + e2
    q1, f1 = _two_product(dx, dvy)
    q2, f2 = _two_product(dy, dvx)
    cross, e_cross = _two_sum(q1, -q2)
    cross_lo = e_cross + f1 - f2
    cross2, e_cross2 = _two_square(cross)
    return (4.0 * speed2 - cross2) + ((4.0 * speed2_lo - e_cross2) - 2.0 * cross * cross_lo)


@kernel
def collision_time(dx, dy, dvx, dvy):
    """Time until two disks with relative position ``(dx, dy)`` and relative velocity ``(dvx, dvy)`` touch.

    Relative vectors are j minus i. With ``b = dx.dv``, ``c = |dx|^2 - 4`` and ``D = b^2 - |dv|^2 c``: no event
    (``inf``) if ``b >= 0`` (receding or grazing) or ``D < 0`` (missing); otherwise the cancellation-free root
    ``t = c / (-b + sqrt(D))``. An exact graze (``D = 0``: the disks would touch with zero normal velocity, no
    normal impulse) is no event either. ``D`` is recomputed by :func:`graze_discriminant` when it is small against
    ``b^2`` (near grazes), so hits and misses are decided on the float64 data as exact arithmetic would. For an
    overlapping, approaching pair (``c < 0``) the result is negative: the caller decides whether that is
    round-off (collide now) or lost precision.
    """
    b = dx * dvx + dy * dvy
    if b >= 0.0:
        return math.inf
    c = contact_excess(dx, dy)
    discriminant = b * b - (dvx * dvx + dvy * dvy) * c
    if discriminant < GRAZE_FRACTION * (b * b):
        discriminant = graze_discriminant(dx, dy, dvx, dvy)
    if discriminant <= 0.0:
        return math.inf
    return c / (-b + math.sqrt(discriminant))
