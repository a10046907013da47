"""Event-driven dynamics of three rough inelastic disks in triple-double arithmetic (numba; ~47 digits).

The algorithm of the double-double engine :func:`collapsecli.kernels.three_body_dd.advance_dd` (and of the float64
kernel and the generic twin :func:`collapsecli.core.three_body.advance_twin`, whose mpmath run is this engine's
oracle), operation for operation, with every quantity a triple-double (:mod:`~collapsecli.kernels.triple_double`,
numbers as 3-tuples of float64): the same pair numbering, event search (the last pair excluded), separation
criterion, collision rule, cancellation-free root with the graze discriminant by Lagrange's identity, the same
status codes and record columns. It is the rung of the verification climb to gap 1e-40.

State arrays carry the words in a last axis of length 3: ``x`` (3, 2, 3), ``v`` (3, 2, 3), ``w`` (3, 3); the clock
is a 3-tuple. ``coefficients``: (3, 3) float64, rows a_n, a_t, b_w, columns the words
(:func:`collapsecli.core.triple_double.coefficients_td`).

    status, n_collisions, time, last_pair, next_pair = advance_td(
        x, v, w, time, last_pair, coefficients, rotating, gap_threshold, max_collisions, record)

PRECISION_LOST as in the double-double engine, with TD_EPS = 2^-156 in place of DD_EPS: contact allowance
``4 * CONTACT_ULPS * TD_EPS * S``, gap floor ``GAP_FLOOR_ULPS * TD_EPS * S`` (S = 2 + max |coordinate|).
"""

import math

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import GRAZE_FRACTION
from collapsecli.kernels.jit import NO_REFCOUNT, kernel
from collapsecli.kernels.three_body import (COL_CENTRAL, COL_DT, COL_I, COL_J, COL_NEXT_GAP, COL_PAIR,
                                            COL_SPECTATOR_GAP, COL_THETA, COL_TIME, COL_UT, COL_VN, pair_disks)
from collapsecli.kernels.triple_double import (TD_EPS, td_add, td_add_fp, td_div, td_lt, td_mul, td_mul_fp, td_neg,
                                               td_sqrt, td_sub, td_to_float)

#: Round-off allowance of the contact excess in units of TD_EPS * S. The double-double engine's derivation
#: (CONTACT_ULPS = 16 for per-operation bounds of ~1 DD_EPS) scaled by the triple-double bounds, which are ~4x
#: looser in units of TD_EPS (ADD_RTOL = 4, MUL_RTOL = 24 TD_EPS against 0.75 and 1.25 DD_EPS): 64.
CONTACT_ULPS = 64.0
#: Resolution floor of a gap in units of TD_EPS * S, scaled from the double-double engine's 64 likewise: 256. For
#: S ~ 3 the floor is 256 * 2^-156 * 3 = 8.4e-45; the climb's threshold 1e-40 is more than three decades above it.
GAP_FLOOR_ULPS = 256.0


@kernel(inline="always")
def _get(a, k, d):
    return a[k, d, 0], a[k, d, 1], a[k, d, 2]


@kernel(inline="always")
def _put(a, k, d, value):
    a[k, d, 0] = value[0]
    a[k, d, 1] = value[1]
    a[k, d, 2] = value[2]


@kernel(inline="always")
def _spin(w, k):
    return w[k, 0], w[k, 1], w[k, 2]


@kernel(inline="always")
def _put_spin(w, k, value):
    w[k, 0] = value[0]
    w[k, 1] = value[1]
    w[k, 2] = value[2]


@kernel(inline="always")
def _scale(x, i, j):
    """Largest coordinate magnitude of disks i and j (first words suffice for an allowance)."""
    return max(max(abs(x[i, 0, 0]), abs(x[i, 1, 0])), max(abs(x[j, 0, 0]), abs(x[j, 1, 0])))


@kernel
def contact_tolerance(x, i, j):
    """Round-off allowance of the contact excess of disks i and j (see :data:`CONTACT_ULPS`)."""
    return 4.0 * CONTACT_ULPS * TD_EPS * (2.0 + _scale(x, i, j))


@kernel
def gap_floor(x, i, j):
    """Smallest gap of disks i and j that triple-double positions resolve (see :data:`GAP_FLOOR_ULPS`)."""
    return GAP_FLOOR_ULPS * TD_EPS * (2.0 + _scale(x, i, j))


@kernel(inline="always")
def _relative(a, i, j):
    """``a_j - a_i`` for the 2-vectors of rows i and j: ``(dx, dy)``."""
    return td_sub(_get(a, j, 0), _get(a, i, 0)), td_sub(_get(a, j, 1), _get(a, i, 1))


@kernel(inline="always")
def _dot(a, b, c, d):
    """``a c + b d``."""
    return td_add(td_mul(a, c), td_mul(b, d))


@kernel
def contact_excess(dx, dy):
    """``dx^2 + dy^2 - 4``."""
    return td_add_fp(_dot(dx, dy, dx, dy), -4.0)


@kernel
def gap_from_excess(c):
    """Surface gap ``c / (sqrt(4 + c) + 2)`` without cancellation."""
    return td_div(c, td_add_fp(td_sqrt(td_add_fp(c, 4.0)), 2.0))


@kernel
def pair_gap(x, i, j):
    """Surface gap between disks i and j (negative for an overlap)."""
    dx, dy = _relative(x, i, j)
    return gap_from_excess(contact_excess(dx, dy))


@kernel
def angle_at(x, c):
    """theta at disk ``c`` in degrees: the cosine in triple-double, the arc cosine of its float64 rounding."""
    a = (c + 1) % 3
    b = (c + 2) % 3
    ax, ay = _relative(x, c, a)
    bx, by = _relative(x, c, b)
    d = _dot(ax, ay, bx, by)
    p = td_mul(td_sqrt(_dot(ax, ay, ax, ay)), td_sqrt(_dot(bx, by, bx, by)))
    cos_theta = -td_to_float(td_div(d, p))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


@kernel
def graze_discriminant(dx, dy, dvx, dvy):
    """``D = 4 |dv|^2 - (dx x dv)^2`` (Lagrange's identity)."""
    k = td_sub(td_mul(dx, dvy), td_mul(dy, dvx))
    return td_sub(td_mul_fp(_dot(dvx, dvy, dvx, dvy), 4.0), td_mul(k, k))


@kernel
def collision_time(dx, dy, dvx, dvy):
    """Time until two disks touch (relative position and velocity j minus i); ``(inf, 0, 0)`` for no event (as
    :func:`collapsecli.kernels.three_body_dd.collision_time`)."""
    b = _dot(dx, dy, dvx, dvy)
    if b[0] >= 0.0:
        return math.inf, 0.0, 0.0
    c = contact_excess(dx, dy)
    b2 = td_mul(b, b)
    D = td_sub(b2, td_mul(_dot(dvx, dvy, dvx, dvy), c))
    if td_lt(D, (GRAZE_FRACTION * b2[0], GRAZE_FRACTION * b2[1], GRAZE_FRACTION * b2[2])):  # exact scaling
        D = graze_discriminant(dx, dy, dvx, dvy)
    if D[0] <= 0.0:
        return math.inf, 0.0, 0.0
    return td_div(c, td_sub(td_sqrt(D), b))


@kernel(**NO_REFCOUNT)
def _next_event(x, v, last_pair):
    """Earliest pair collision ``(pair, dt)`` excluding ``last_pair``; ``(-1, inf)`` if none."""
    best = (math.inf, 0.0, 0.0)
    best_pair = -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = pair_disks(k)
        dx, dy = _relative(x, i, j)
        dvx, dvy = _relative(v, i, j)
        t = collision_time(dx, dy, dvx, dvy)
        if td_lt(t, best):
            best = t
            best_pair = k
    return best_pair, best


@kernel(**NO_REFCOUNT)
def collide(v, w, i, j, nx, ny, coefficients):
    """The rough collision rule of :func:`collapsecli.kernels.collision.collide` on disks i and j, in place."""
    a_n = (coefficients[0, 0], coefficients[0, 1], coefficients[0, 2])
    a_t = (coefficients[1, 0], coefficients[1, 1], coefficients[1, 2])
    b_w = (coefficients[2, 0], coefficients[2, 1], coefficients[2, 2])
    tx = td_neg(ny)
    ty = nx
    spin = td_add(_spin(w, i), _spin(w, j))
    # u = v_j - v_i - (w_i + w_j) t
    dvx = td_sub(_get(v, j, 0), _get(v, i, 0))
    dvy = td_sub(_get(v, j, 1), _get(v, i, 1))
    ux = td_sub(dvx, td_mul(spin, tx))
    uy = td_sub(dvy, td_mul(spin, ty))
    un = _dot(dvx, dvy, nx, ny)  # u_n from the velocities alone, never through u
    ut = _dot(ux, uy, tx, ty)
    pn = td_neg(td_mul(a_n, un))
    pt = td_neg(td_mul(a_t, ut))
    px = _dot(pn, pt, nx, tx)
    py = _dot(pn, pt, ny, ty)
    dw = td_mul(b_w, ut)
    vix = td_sub(_get(v, i, 0), px)
    viy = td_sub(_get(v, i, 1), py)
    wi = td_add(_spin(w, i), dw)
    vjx = td_add(_get(v, j, 0), px)
    vjy = td_add(_get(v, j, 1), py)
    wj = td_add(_spin(w, j), dw)
    _put(v, i, 0, vix)
    _put(v, i, 1, viy)
    _put_spin(w, i, wi)
    _put(v, j, 0, vjx)
    _put(v, j, 1, vjy)
    _put_spin(w, j, wj)


@kernel(**NO_REFCOUNT)
def collide_smooth(v, i, j, nx, ny, coefficients):
    """The smooth rule of :func:`collapsecli.kernels.collision.collide_smooth` on disks i and j, in place."""
    a_n = (coefficients[0, 0], coefficients[0, 1], coefficients[0, 2])
    ax = td_sub(_get(v, j, 0), _get(v, i, 0))
    ay = td_sub(_get(v, j, 1), _get(v, i, 1))
    pn = td_neg(td_mul(a_n, _dot(ax, ay, nx, ny)))
    px = td_mul(pn, nx)
    py = td_mul(pn, ny)
    vix = td_sub(_get(v, i, 0), px)
    viy = td_sub(_get(v, i, 1), py)
    vjx = td_add(_get(v, j, 0), px)
    vjy = td_add(_get(v, j, 1), py)
    _put(v, i, 0, vix)
    _put(v, i, 1, viy)
    _put(v, j, 0, vjx)
    _put(v, j, 1, vjy)


@kernel(**NO_REFCOUNT)
def advance_td(x, v, w, time, last_pair, coefficients, rotating, gap_threshold, max_collisions, record):
    """Advance three disks event by event in triple-double; see the module docstring for the contract."""
    n_rec = record.shape[0]
    n = 0
    while True:
        p, dt = _next_event(x, v, last_pair)
        if p < 0:
            return st.FLEW_APART, n, time, last_pair, -1
        i, j = pair_disks(p)
        dx, dy = _relative(x, i, j)
        c = contact_excess(dx, dy)
        if c[0] < 0.0 and c[0] < -contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # overlap beyond round-off
        g = gap_from_excess(c)
        if 0 < n <= n_rec:
            record[n - 1, COL_NEXT_GAP] = td_to_float(g)
        if last_pair >= 0 and gap_threshold > 0.0 and td_lt(g, (gap_threshold, 0.0, 0.0)):
            return st.COLLAPSED, n, time, last_pair, p
        if last_pair >= 0 and g[0] < gap_floor(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # below what positions resolve
        if not dt[0] > 0.0:
            if last_pair >= 0:
                return st.PRECISION_LOST, n, time, last_pair, p  # no progress
            dt = (0.0, 0.0, 0.0)  # a run may start with an approaching pair in contact (within round-off)
        if n >= max_collisions:
            return st.RUNNING, n, time, last_pair, p
        for k in range(3):
            for d in range(2):
                _put(x, k, d, td_add(_get(x, k, d), td_mul(_get(v, k, d), dt)))
        time = td_add(time, dt)
        dx, dy = _relative(x, i, j)
        c = contact_excess(dx, dy)
        if abs(c[0]) > 4.0 * CONTACT_ULPS * TD_EPS * 2.0 and abs(c[0]) > contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # positions no longer represent the contact
        norm = td_sqrt(td_add_fp(c, 4.0))
        nx = td_div(dx, norm)
        ny = td_div(dy, norm)
        dvx, dvy = _relative(v, i, j)
        un = _dot(dvx, dvy, nx, ny)
        ut = _dot(td_neg(dvx), dvy, ny, nx)
        if rotating:
            ut = td_sub(ut, td_add(_spin(w, i), _spin(w, j)))
            collide(v, w, i, j, nx, ny, coefficients)
        else:
            collide_smooth(v, i, j, nx, ny, coefficients)
        if n < n_rec:
            g1 = pair_gap(x, p, i)
            g2 = pair_gap(x, p, j)
            central = i if not td_lt(g2, g1) else j
            record[n, COL_TIME] = td_to_float(time)
            record[n, COL_DT] = td_to_float(dt)
            record[n, COL_PAIR] = p
            record[n, COL_I] = i
            record[n, COL_J] = j
            record[n, COL_VN] = td_to_float(un)
            record[n, COL_UT] = td_to_float(ut)
            record[n, COL_CENTRAL] = central
            record[n, COL_SPECTATOR_GAP] = td_to_float(pair_gap(x, p, central))
            record[n, COL_THETA] = angle_at(x, central)
            record[n, COL_NEXT_GAP] = math.nan
        last_pair = p
        n += 1
