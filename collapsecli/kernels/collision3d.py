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

Twin: :func:`collapsecli.core.collision3d.collide3d_twin` (and ``collide3d_smooth_twin``).
"""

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
