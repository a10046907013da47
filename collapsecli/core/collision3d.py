"""The 3D collision rule of rough inelastic spheres: slow, generic twins of :mod:`collapsecli.kernels.collision3d`.

Plain Python over the number type: with ``float`` they agree bit for bit with the kernels, with ``mpmath.mpf`` they
are the extended-precision path and the reference of the tests. Vectors and spins are 3-tuples.

Conventions (DESIGN.md section 6): unit radius and mass, moment of inertia ``q m R^2`` (``q`` plays the part of
the 2D ``I``; the coefficients come from :meth:`collapsecli.core.params.CollisionParams.coefficients`), ``n`` the
unit normal from i to j, ``u = v_j - v_i - (w_i + w_j) x n``; ``u_n' = -r u_n``, ``u_t' = eta u_t``; impulse on j
``J = -1/2 [(1 + r) u_n n + (1 - eta) q/(1 + q) u_t]``, ``v_j += J``, ``v_i -= J``, ``w_i, w_j += -(n x J)/q``.
The normal velocity is ``(v_j - v_i).n``, never ``u.n`` (the spin term's round-off must not enter it).
"""

from __future__ import annotations

from collapsecli.core.params import CollisionParams


def dot3(a, b):
    """``a.b`` for 3-tuples, summed left to right (the kernels' order)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross3(a, b):
    """``a x b`` for 3-tuples."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def contact_velocity3d(v_i, v_j, w_i, w_j, n):
    """Relative velocity of the contact points, ``u = v_j - v_i - (w_i + w_j) x n`` (3-tuple)."""
    s = (w_i[0] + w_j[0], w_i[1] + w_j[1], w_i[2] + w_j[2])
    sxn = cross3(s, n)
    return (v_j[0] - v_i[0] - sxn[0], v_j[1] - v_i[1] - sxn[1], v_j[2] - v_i[2] - sxn[2])


def normal_velocity3d(v_i, v_j, n):
    """``u_n = (v_j - v_i).n`` from the velocities alone (the spin term has no normal component)."""
    return dot3((v_j[0] - v_i[0], v_j[1] - v_i[1], v_j[2] - v_i[2]), n)


def collide3d_twin(v_i, v_j, w_i, w_j, n, params: CollisionParams | None, coefficients=None):
    """State of spheres i and j after their collision: ``(v_i', v_j', w_i', w_j')``, 3-tuples each.

    ``n`` is the unit normal from i to j; ``coefficients = (a_n, a_t, b_w)`` in the working arithmetic (default:
    ``params.coefficients()`` in float, with ``params.I`` the sphere's q). The operation order is the kernel's:
    ``c = n x u``, tangential impulse ``(-a_t c) x n``, spin change ``b_w c``.
    """
    a_n, a_t, b_w = params.coefficients() if coefficients is None else coefficients
    dv = (v_j[0] - v_i[0], v_j[1] - v_i[1], v_j[2] - v_i[2])
    u_n = dot3(dv, n)
    s = (w_i[0] + w_j[0], w_i[1] + w_j[1], w_i[2] + w_j[2])
    sxn = cross3(s, n)
    u = (dv[0] - sxn[0], dv[1] - sxn[1], dv[2] - sxn[2])
    c = cross3(n, u)
    p_n = -a_n * u_n
    k = (-a_t * c[0], -a_t * c[1], -a_t * c[2])
    kxn = cross3(k, n)
    J = (p_n * n[0] + kxn[0], p_n * n[1] + kxn[1], p_n * n[2] + kxn[2])
    dw = (b_w * c[0], b_w * c[1], b_w * c[2])
    v_i_new = (v_i[0] - J[0], v_i[1] - J[1], v_i[2] - J[2])
    v_j_new = (v_j[0] + J[0], v_j[1] + J[1], v_j[2] + J[2])
    w_i_new = (w_i[0] + dw[0], w_i[1] + dw[1], w_i[2] + dw[2])
    w_j_new = (w_j[0] + dw[0], w_j[1] + dw[1], w_j[2] + dw[2])
    return v_i_new, v_j_new, w_i_new, w_j_new


def collide3d_smooth_twin(v_i, v_j, n, a_n):
    """Smooth spheres (eta = 1): ``(v_i', v_j')`` with only the normal relative velocity changed; no spins."""
    p_n = -a_n * normal_velocity3d(v_i, v_j, n)
    J = (p_n * n[0], p_n * n[1], p_n * n[2])
    return (v_i[0] - J[0], v_i[1] - J[1], v_i[2] - J[2]), (v_j[0] + J[0], v_j[1] + J[1], v_j[2] + J[2])


def kinetic_energy3d(velocities, spins, q):
    """``sum |v|^2/2 + (q/2) sum |w|^2`` for sequences of 3-vectors (unit mass and radius)."""
    return sum(dot3(v, v) for v in velocities) / 2 + q * sum(dot3(w, w) for w in spins) / 2


def _py(kernel_function):
    """The plain-Python body of a kernel (the kernel itself when numba is disabled)."""
    return getattr(kernel_function, "py_func", kernel_function)


def collision_time3d_twin(dx, dv):
    """Time until contact of two spheres (relative position ``dx`` and velocity ``dv``, 3-tuples, j minus i), or
    ``inf``; negative for an approaching overlapping pair.

    For ``float`` it runs the kernel's algorithm (:func:`collapsecli.kernels.collision3d.collision_time3d`,
    compensated contact excess and graze discriminant) and agrees with it bit for bit; for ``mpf`` it is the
    direct formula ``c / (-b + sqrt(b^2 - |dv|^2 c))`` at the working precision.
    """
    import math

    import mpmath

    if all(isinstance(a, float) for a in (*dx, *dv)):
        from collapsecli.kernels.collision3d import collision_time3d

        return _py(collision_time3d)(*dx, *dv)
    b = dot3(dx, dv)
    if b >= 0:
        return math.inf
    c = dot3(dx, dx) - 4
    discriminant = b * b - dot3(dv, dv) * c
    if discriminant <= 0:
        return math.inf
    return c / (-b + mpmath.sqrt(discriminant))


def contact_excess3d_twin(d):
    """``|d|^2 - 4`` for a centre-to-centre 3-tuple: the kernel's compensated sum for floats, direct for mpf."""
    if all(isinstance(a, float) for a in d):
        from collapsecli.kernels.collision3d import contact_excess3d

        return _py(contact_excess3d)(*d)
    return dot3(d, d) - 4
