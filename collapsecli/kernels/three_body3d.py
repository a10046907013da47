"""Event-driven dynamics of three rough inelastic spheres in free space, in 3D (float64, numba).

The 2D engine :func:`collapsecli.kernels.three_body.advance` with three components per vector and vector spins: the
same pair numbering (pair ``k`` = the two spheres other than ``k``), event search (the last pair excluded),
separation criterion, precision checks (:data:`~collapsecli.kernels.three_body.CONTACT_ULPS`,
:data:`~collapsecli.kernels.three_body.GAP_FLOOR_ULPS`: a gap's error is the error of the relative position along
the normal, ~1.5 eps S in any dimension), status codes and record columns, plus one column. A separate compiled
kernel, so the 2D hot loops carry no dimension test (DESIGN.md section 6: "2D code paths do not pay for 3D").
The collision rule is :func:`collapsecli.kernels.collision3d.collide3d` (``collide3d_smooth`` when ``rotating``
is False: no spin arithmetic), the pair time :func:`~collapsecli.kernels.collision3d.collision_time3d`. A scene
in the plane z = 0 with spins along z runs as the 2D engine does, bit for bit (tests/test_three_body3d.py).

Entry point::

    status, n_collisions, time, last_pair, next_pair = advance3d(
        x, v, w, time, last_pair, a_n, a_t, b_w, rotating, gap_threshold, max_collisions, record)

with ``x``, ``v``, ``w`` float64 (3, 3) (positions, velocities, spin vectors) and ``record`` float64 (K, NCOL3);
everything else as in the 2D ``advance``. The slow twin is :func:`collapsecli.core.three_body3d.advance3d_twin`.

Record columns: the 2D columns ``COL_*`` of :mod:`collapsecli.kernels.three_body` at the same indices, plus
``COL_WC``. In 3D the plane of the three centres (unit normal ``z_hat``, see :func:`plane_normal`) takes the part
of the 2D z axis: ``COL_VN`` = ``u_n = (v_j - v_i).n``; ``COL_UT`` = ``u.t`` with ``t = z_hat x n`` (the in-plane
tangential contact velocity); ``COL_WC`` = ``u.z_hat`` (the out-of-plane contact velocity, W of the linear theory),
``u = v_j - v_i - (w_i + w_j) x n`` before the collision.
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import gap_from_excess
from collapsecli.kernels.collision3d import collide3d, collide3d_smooth, collision_time3d, contact_excess3d
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.three_body import (COL_CENTRAL, COL_DT, COL_I, COL_J, COL_NEXT_GAP, COL_PAIR,
                                            COL_SPECTATOR_GAP, COL_THETA, COL_TIME, COL_UT, COL_VN, COLUMNS,
                                            CONTACT_ULPS, EPS, GAP_FLOOR_ULPS, NCOL, pair_disks)

#: The out-of-plane contact velocity u.z_hat of the colliding pair (after the 2D columns).
COL_WC = NCOL
NCOL3 = NCOL + 1
COLUMNS3 = COLUMNS + ("W_c",)


@kernel
def _scale(x, i, j):
    """Largest coordinate magnitude of spheres i and j (sets the absolute round-off of their gap)."""
    return max(max(abs(x[i, 0]), abs(x[i, 1]), abs(x[i, 2])), max(abs(x[j, 0]), abs(x[j, 1]), abs(x[j, 2])))


@kernel
def contact_tolerance(x, i, j):
    """Round-off allowance of the contact excess ``|x_j - x_i|^2 - 4`` (as in 2D)."""
    return 4.0 * CONTACT_ULPS * EPS * (2.0 + _scale(x, i, j))


@kernel
def gap_floor(x, i, j):
    """Smallest gap of spheres i and j that float64 positions resolve to ~5% (as in 2D)."""
    return GAP_FLOOR_ULPS * EPS * (2.0 + _scale(x, i, j))


@kernel
def pair_gap(x, i, j):
    """Surface gap between spheres i and j (negative for an overlap)."""
    return gap_from_excess(contact_excess3d(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], x[j, 2] - x[i, 2]))


@kernel
def angle_at(x, c):
    """theta at sphere ``c`` in degrees: the angle between -n(c->a) and n(c->b) for the two other spheres."""
    a = (c + 1) % 3
    b = (c + 2) % 3
    ax = x[a, 0] - x[c, 0]
    ay = x[a, 1] - x[c, 1]
    az = x[a, 2] - x[c, 2]
    bx = x[b, 0] - x[c, 0]
    by = x[b, 1] - x[c, 1]
    bz = x[b, 2] - x[c, 2]
    cos_theta = -(ax * bx + ay * by + az * bz) / (math.sqrt(ax * ax + ay * ay + az * az)
                                                  * math.sqrt(bx * bx + by * by + bz * bz))
    cos_theta = min(1.0, max(-1.0, cos_theta))
    return math.degrees(math.acos(cos_theta))


@kernel
def collapse_geometry(x, last_pair, next_pair):
    """``(central, theta_deg)`` of a collapse (as the 2D :func:`collapsecli.kernels.three_body.collapse_geometry`)."""
    if last_pair < 0 or next_pair < 0 or last_pair == next_pair:
        return -1, math.nan
    central = 3 - last_pair - next_pair
    return central, angle_at(x, central)


@kernel
def plane_normal(x):
    """Unit normal ``z_hat`` of the three centres' plane, ``(x_1 - x_0) x (x_2 - x_0)`` normalised and oriented so
    that its last non-zero component is positive (the 2D z axis for a scene in the plane z = 0). For collinear
    centres (no plane) any unit vector perpendicular to the line is returned."""
    ax = x[1, 0] - x[0, 0]
    ay = x[1, 1] - x[0, 1]
    az = x[1, 2] - x[0, 2]
    bx = x[2, 0] - x[0, 0]
    by = x[2, 1] - x[0, 1]
    bz = x[2, 2] - x[0, 2]
    mx = ay * bz - az * by
    my = az * bx - ax * bz
    mz = ax * by - ay * bx
    norm = math.sqrt(mx * mx + my * my + mz * mz)
    if not norm > 0.0:  # collinear: a perpendicular of the line a (a has length >= 2)
        if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
            mx, my, mz = 0.0, -az, ay
        elif abs(ay) <= abs(az):
            mx, my, mz = az, 0.0, -ax
        else:
            mx, my, mz = -ay, ax, 0.0
        norm = math.sqrt(mx * mx + my * my + mz * mz)
    if mz < 0.0 or (mz == 0.0 and (my < 0.0 or (my == 0.0 and mx < 0.0))):
        norm = -norm
    return mx / norm, my / norm, mz / norm


@kernel
def contact_components(x, v, w, i, j, nx, ny, nz, rotating):
    """``(u_n, u_t, W_c)`` of spheres i, j in contact along n (the record's COL_VN, COL_UT, COL_WC; see the module
    docstring): normal from the velocities alone, in-plane tangential and out-of-plane parts of u."""
    dvx = v[j, 0] - v[i, 0]
    dvy = v[j, 1] - v[i, 1]
    dvz = v[j, 2] - v[i, 2]
    u_n = dvx * nx + dvy * ny + dvz * nz
    ux, uy, uz = dvx, dvy, dvz
    if rotating:
        sx = w[i, 0] + w[j, 0]
        sy = w[i, 1] + w[j, 1]
        sz = w[i, 2] + w[j, 2]
        ux = dvx - (sy * nz - sz * ny)
        uy = dvy - (sz * nx - sx * nz)
        uz = dvz - (sx * ny - sy * nx)
    zx, zy, zz = plane_normal(x)
    tx = zy * nz - zz * ny
    ty = zz * nx - zx * nz
    tz = zx * ny - zy * nx
    return u_n, ux * tx + uy * ty + uz * tz, ux * zx + uy * zy + uz * zz


@kernel
def _next_event(x, v, last_pair):
    """Earliest pair collision ``(pair, dt)`` excluding ``last_pair``; ``(-1, inf)`` if no pair is approaching."""
    best = math.inf
    best_pair = -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = pair_disks(k)
        t = collision_time3d(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], x[j, 2] - x[i, 2],
                             v[j, 0] - v[i, 0], v[j, 1] - v[i, 1], v[j, 2] - v[i, 2])
        if t < best:
            best = t
            best_pair = k
    return best_pair, best


@kernel(inline="always")
def _collide_pair(v, w, i, j, nx, ny, nz, a_n, a_t, b_w, rotating):
    """Collide spheres i and j in contact along the unit normal n from i to j, in place (spins only when
    ``rotating``)."""
    if rotating:
        (v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2],
         v[j, 0], v[j, 1], v[j, 2], w[j, 0], w[j, 1], w[j, 2]) = collide3d(
            v[i, 0], v[i, 1], v[i, 2], w[i, 0], w[i, 1], w[i, 2],
            v[j, 0], v[j, 1], v[j, 2], w[j, 0], w[j, 1], w[j, 2], nx, ny, nz, a_n, a_t, b_w)
    else:
        (v[i, 0], v[i, 1], v[i, 2], v[j, 0], v[j, 1], v[j, 2]) = collide3d_smooth(
            v[i, 0], v[i, 1], v[i, 2], v[j, 0], v[j, 1], v[j, 2], nx, ny, nz, a_n)


@kernel(inline="always")
def _record_row(record, n, x, p, i, j, time, dt, u_n, u_t, w_c):
    """Write row ``n`` of the record for collision ``p`` (spheres i, j) just done; COL_NEXT_GAP NaN for now."""
    central = i if pair_gap(x, p, i) <= pair_gap(x, p, j) else j
    record[n, COL_TIME] = time
    record[n, COL_DT] = dt
    record[n, COL_PAIR] = p
    record[n, COL_I] = i
    record[n, COL_J] = j
    record[n, COL_VN] = u_n
    record[n, COL_UT] = u_t
    record[n, COL_CENTRAL] = central
    record[n, COL_SPECTATOR_GAP] = pair_gap(x, p, central)
    record[n, COL_THETA] = angle_at(x, central)
    record[n, COL_NEXT_GAP] = math.nan
    record[n, COL_WC] = w_c


@kernel
def advance3d(x, v, w, time, last_pair, a_n, a_t, b_w, rotating, gap_threshold, max_collisions, record):
    """Advance three spheres event by event; the contract of the 2D ``advance`` (module docstring)."""
    n_rec = record.shape[0]
    n = 0
    while True:
        p, dt = _next_event(x, v, last_pair)
        if p < 0:
            return st.FLEW_APART, n, time, last_pair, -1
        i, j = pair_disks(p)
        c = contact_excess3d(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], x[j, 2] - x[i, 2])
        if c < 0.0 and c < -contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # overlap beyond round-off
        gap = gap_from_excess(c)
        if 0 < n <= n_rec:
            record[n - 1, COL_NEXT_GAP] = gap
        if last_pair >= 0 and gap_threshold > 0.0 and gap < gap_threshold:
            return st.COLLAPSED, n, time, last_pair, p
        if last_pair >= 0 and gap < gap_floor(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # the next gap is below what positions resolve
        if not dt > 0.0:
            if last_pair >= 0:
                return st.PRECISION_LOST, n, time, last_pair, p  # no progress: gap at round-off level
            dt = 0.0  # a run may start with an approaching pair in contact (within round-off)
        if n >= max_collisions:
            return st.RUNNING, n, time, last_pair, p
        for k in range(3):
            x[k, 0] += v[k, 0] * dt
            x[k, 1] += v[k, 1] * dt
            x[k, 2] += v[k, 2] * dt
        time += dt
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        c = contact_excess3d(dx, dy, dz)
        if abs(c) > 4.0 * CONTACT_ULPS * EPS * 2.0 and abs(c) > contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # positions no longer represent the contact
        distance = math.sqrt(4.0 + c)
        nx = dx / distance
        ny = dy / distance
        nz = dz / distance
        u_n = u_t = w_c = 0.0
        if n < n_rec:  # the record's contact velocities, before the collision (the Monte Carlo records nothing)
            u_n, u_t, w_c = contact_components(x, v, w, i, j, nx, ny, nz, rotating)
        _collide_pair(v, w, i, j, nx, ny, nz, a_n, a_t, b_w, rotating)
        if n < n_rec:
            _record_row(record, n, x, p, i, j, time, dt, u_n, u_t, w_c)
        last_pair = p
        n += 1


def empty_record3d():
    """A record array of shape (0, NCOL3): record nothing."""
    return np.zeros((0, NCOL3))
