"""Pair collision rule of rough inelastic spheres in 3D (float64, numba).

Conventions (DESIGN.md section 6, 3D): spheres of unit radius and mass, moment of inertia ``q m R^2``; ``n`` is
the unit vector from sphere i to sphere j; spins are vectors. The relative contact-point velocity is
``u = v_j - v_i - (w_i + w_j) x n``; the rule (paper eq. 1 with a tangential vector) is ``u_n' = -r u_n``,
``u_t' = eta u_t``. The impulse on j is ``J = -a_n u_n n - a_t u_t`` (i receives ``-J``) and both spins change by
``-(n x J)/q = b_w (n x u)``, with the coefficients of :meth:`collapsecli.core.params.CollisionParams.coefficients`
at ``I = q``: ``a_n = (1 + r)/2``, ``a_t = q (1 - eta)/(2 (1 + q))``, ``b_w = a_t / q``.

The operation order is chosen so that, restricted to the plane z = 0 with spins along z, every result equals
:func:`collapsecli.kernels.collision.collide` bit for bit (up to the sign of zeros):

- ``u_n = (v_j - v_i).n`` is formed from the velocities alone, never through ``u``: the spin term has no normal
  component, but its round-off would enter ``u_n`` through ``u`` (DESIGN section 6, first 3D trap).
- ``c = n x u`` carries the tangential contact velocity turned by 90 degrees about n (``|c| = |u_t|``; in the
  plane ``c = (0, 0, u_t)``). The tangential impulse is ``(-a_t c) x n``, which is ``-a_t u_t`` because
  ``(n x u) x n = u - (u.n) n``; the spin change is ``b_w c``, because ``-(n x J)/q = (a_t / q) n x u_t``.

Twins: :func:`collapsecli.core.collision3d.collide3d_twin` (and ``collide3d_smooth_twin``,
``collision_time3d_twin``). The pair collision time :func:`collision_time3d` is the 2D algorithm in three
components (DESIGN.md section 4).
"""

import math

from collapsecli.kernels.collision import GRAZE_FRACTION, _two_product, _two_square, _two_sum
from collapsecli.kernels.jit import kernel


@kernel
def collide3d(vix, viy, viz, wix, wiy, wiz, vjx, vjy, vjz, wjx, wjy, wjz, nx, ny, nz, a_n, a_t, b_w):
    """Velocities and spins of spheres i and j after their collision (scalars in, a 12-tuple out).

    Returns ``(vix', viy', viz', wix', wiy', wiz', vjx', vjy', vjz', wjx', wjy', wjz')``; ``(nx, ny, nz)`` is the
    unit normal from i to j.
    """
    dvx = vjx - vix
    dvy = vjy - viy
    dvz = vjz - viz
    u_n = dvx * nx + dvy * ny + dvz * nz  # from the velocities alone (trap 1)
    sx = wix + wjx
    sy = wiy + wjy
    sz = wiz + wjz
    # u = dv - s x n
    ux = dvx - (sy * nz - sz * ny)
    uy = dvy - (sz * nx - sx * nz)
    uz = dvz - (sx * ny - sy * nx)
    # c = n x u: the tangential contact velocity turned by 90 degrees about n
    cx = ny * uz - nz * uy
    cy = nz * ux - nx * uz
    cz = nx * uy - ny * ux
    p_n = -a_n * u_n
    kx = -a_t * cx
    ky = -a_t * cy
    kz = -a_t * cz
    # J = p_n n + k x n
    jx = p_n * nx + (ky * nz - kz * ny)
    jy = p_n * ny + (kz * nx - kx * nz)
    jz = p_n * nz + (kx * ny - ky * nx)
    dwx = b_w * cx
    dwy = b_w * cy
    dwz = b_w * cz
    return (vix - jx, viy - jy, viz - jz, wix + dwx, wiy + dwy, wiz + dwz,
            vjx + jx, vjy + jy, vjz + jz, wjx + dwx, wjy + dwy, wjz + dwz)


@kernel
def collide3d_smooth(vix, viy, viz, vjx, vjy, vjz, nx, ny, nz, a_n):
    """Collision of smooth spheres (eta = 1): only the normal relative velocity changes; no spin arithmetic.

    Returns ``(vix', viy', viz', vjx', vjy', vjz')``; equal bit for bit to :func:`collide3d` with zero spins and
    ``a_t = b_w = 0`` (up to the sign of zeros).
    """
    u_n = (vjx - vix) * nx + (vjy - viy) * ny + (vjz - viz) * nz
    p_n = -a_n * u_n
    jx = p_n * nx
    jy = p_n * ny
    jz = p_n * nz
    return vix - jx, viy - jy, viz - jz, vjx + jx, vjy + jy, vjz + jz


# ---------------------------------------------------------------------------------------------------------------
# Pair collision time of two spheres (the 2D algorithm of kernels/collision.py with a third component)
# ---------------------------------------------------------------------------------------------------------------

@kernel
def contact_excess3d(dx, dy, dz):
    """``dx^2 + dy^2 + dz^2 - 4`` accurate to a few ulp of the result (exact squares, compensated sum).

    Summation order: the 2D :func:`collapsecli.kernels.collision.contact_excess` on (dx, dy), then dz, so that
    ``dz = 0`` gives the 2D number bit for bit.
    """
    px, ex = _two_square(dx)
    py, ey = _two_square(dy)
    pz, ez = _two_square(dz)
    s, e1 = _two_sum(px, py)
    s, e2 = _two_sum(s, pz)
    return (s - 4.0) + ((e1 + ex + ey) + (e2 + ez))  # s - 4 is exact for s in [2, 8] (Sterbenz)


@kernel
def _cross_component(a, b, c, d):
    """``a b - c d`` as an unevaluated double-float ``(hi, lo)`` (Dekker products, two-sum)."""
    q1, f1 = _two_product(a, b)
    q2, f2 = _two_product(c, d)
    s, e = _two_sum(q1, -q2)
    return s, e + f1 - f2


@kernel
def graze_discriminant3d(dx, dy, dz, dvx, dvy, dvz):
    """``D = 4 |dv|^2 - |dx x dv|^2`` (Lagrange's identity) in compensated arithmetic, as the 2D
    :func:`collapsecli.kernels.collision.graze_discriminant`; the z component of the cross product (the 2D one)
    comes first and the in-plane ones are subtracted last, so a planar pair gives the 2D number bit for bit."""
    p1, e1 = _two_square(dvx)
    p2, e2 = _two_square(dvy)
    p3, e3 = _two_square(dvz)
    speed2, e_speed2 = _two_sum(p1, p2)
    speed2, e_speed3 = _two_sum(speed2, p3)
    speed2_lo = (e_speed2 + e1 + e2) + (e_speed3 + e3)
    cz, cz_lo = _cross_component(dx, dvy, dy, dvx)
    cz2, e_cz2 = _two_square(cz)
    cx, cx_lo = _cross_component(dy, dvz, dz, dvy)
    cy, cy_lo = _cross_component(dz, dvx, dx, dvz)
    cx2, e_cx2 = _two_square(cx)
    cy2, e_cy2 = _two_square(cy)
    cross2, e_a = _two_sum(cz2, cx2)
    cross2, e_b = _two_sum(cross2, cy2)
    in_plane_lo = (e_a + e_b) + (e_cx2 + 2.0 * cx * cx_lo) + (e_cy2 + 2.0 * cy * cy_lo)
    return (4.0 * speed2 - cross2) + ((4.0 * speed2_lo - e_cz2) - 2.0 * cz * cz_lo) - in_plane_lo


@kernel
def collision_time3d(dx, dy, dz, dvx, dvy, dvz):
    """Time until two spheres with relative position ``dx`` and velocity ``dv`` (j minus i) touch, or ``inf``.

    The 2D algorithm (:func:`collapsecli.kernels.collision.collision_time`) in three components: no event if
    ``b = dx.dv >= 0`` or ``D = b^2 - |dv|^2 c <= 0``, ``c = |dx|^2 - 4``; ``D`` recomputed by
    :func:`graze_discriminant3d` below ``GRAZE_FRACTION b^2``; else ``t = c / (-b + sqrt(D))`` (negative for an
    approaching overlapping pair). With ``dz = dvz = 0`` it is the 2D time bit for bit.
    """
    b = dx * dvx + dy * dvy + dz * dvz
    if b >= 0.0:
        return math.inf
    c = contact_excess3d(dx, dy, dz)
    discriminant = b * b - (dvx * dvx + dvy * dvy + dvz * dvz) * c
    if discriminant < GRAZE_FRACTION * (b * b):
        discriminant = graze_discriminant3d(dx, dy, dz, dvx, dvy, dvz)
    if discriminant <= 0.0:
        return math.inf
    return c / (-b + math.sqrt(discriminant))
