"""Event-driven dynamics of three rough inelastic spheres in 3D, in double-double arithmetic (numba).

The 3D float64 engine :func:`collapsecli.kernels.three_body3d.advance3d` in double-double, as
:func:`collapsecli.kernels.three_body_dd.advance_dd` is the 2D float64 engine in double-double: the same algorithm,
status codes, precision checks and round-off constants (:data:`~collapsecli.kernels.three_body_dd.CONTACT_ULPS`,
:data:`~collapsecli.kernels.three_body_dd.GAP_FLOOR_ULPS`) and the record columns of the 3D engine (``NCOL3``;
values rounded to float64). The collision rule is :func:`collide3d_dd`, the expression tree of
:func:`collapsecli.kernels.collision3d.collide3d` (u_n from the velocities alone). Its oracle is the 50-digit run of
the generic twin :func:`collapsecli.core.three_body3d.advance3d_twin`.

Entry point::

    status, n_collisions, time, time_lo, last_pair, next_pair = advance3d_dd(
        x, x_lo, v, v_lo, w, w_lo, time, time_lo, last_pair, coefficients, rotating, gap_threshold,
        max_collisions, record)

with (3, 3) float64 arrays of high and low words for positions, velocities and spins; the rest as ``advance_dd``.
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import GRAZE_FRACTION
from collapsecli.kernels.double_double import (DD_EPS, dd_add, dd_add_fp, dd_div, dd_lt, dd_mul, dd_mul_fp,
                                               dd_sqrt, dd_sub)
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.three_body import pair_disks
from collapsecli.kernels.three_body3d import (COL_CENTRAL, COL_DT, COL_I, COL_J, COL_NEXT_GAP, COL_PAIR,
                                              COL_SPECTATOR_GAP, COL_THETA, COL_TIME, COL_UT, COL_VN, COL_WC)
from collapsecli.kernels.three_body_dd import CONTACT_ULPS, GAP_FLOOR_ULPS, gap_from_excess


@kernel(inline="always")
def _scale(x, i, j):
    """Largest coordinate magnitude of spheres i and j (high words suffice for an allowance)."""
    return max(max(abs(x[i, 0]), abs(x[i, 1]), abs(x[i, 2])), max(abs(x[j, 0]), abs(x[j, 1]), abs(x[j, 2])))


@kernel
def contact_tolerance(x, i, j):
    """Round-off allowance of the contact excess of spheres i and j (the 2D double-double one)."""
    return 4.0 * CONTACT_ULPS * DD_EPS * (2.0 + _scale(x, i, j))


@kernel
def gap_floor(x, i, j):
    """Smallest gap of spheres i and j that double-double positions resolve to ~5% (the 2D double-double one)."""
    return GAP_FLOOR_ULPS * DD_EPS * (2.0 + _scale(x, i, j))


@kernel(inline="always")
def _relative(a, a_lo, i, j):
    """``a_j - a_i`` for the 3-vectors of rows i and j: six floats (x hi, lo, y hi, lo, z hi, lo)."""
    xh, xl = dd_sub(a[j, 0], a_lo[j, 0], a[i, 0], a_lo[i, 0])
    yh, yl = dd_sub(a[j, 1], a_lo[j, 1], a[i, 1], a_lo[i, 1])
    zh, zl = dd_sub(a[j, 2], a_lo[j, 2], a[i, 2], a_lo[i, 2])
    return xh, xl, yh, yl, zh, zl


@kernel(inline="always")
def _dot(ah, al, bh, bl, ch, cl, dh, dl, eh, el, fh, fl):
    """``a d + b e + c f`` for double-doubles (summed left to right)."""
    ph, pl = dd_mul(ah, al, dh, dl)
    qh, ql = dd_mul(bh, bl, eh, el)
    rh, rl = dd_mul(ch, cl, fh, fl)
    sh, sl = dd_add(ph, pl, qh, ql)
    return dd_add(sh, sl, rh, rl)


@kernel(inline="always")
def _minor(ah, al, bh, bl, ch, cl, dh, dl):
    """``a b - c d`` for double-doubles (one component of a cross product)."""
    ph, pl = dd_mul(ah, al, bh, bl)
    qh, ql = dd_mul(ch, cl, dh, dl)
    return dd_sub(ph, pl, qh, ql)


@kernel
def contact_excess(dxh, dxl, dyh, dyl, dzh, dzl):
    """``|dx|^2 - 4`` in double-double."""
    sh, sl = _dot(dxh, dxl, dyh, dyl, dzh, dzl, dxh, dxl, dyh, dyl, dzh, dzl)
    return dd_add_fp(sh, sl, -4.0)


@kernel
def pair_gap(x, x_lo, i, j):
    """Surface gap between spheres i and j (double-double; negative for an overlap)."""
    dxh, dxl, dyh, dyl, dzh, dzl = _relative(x, x_lo, i, j)
    ch, cl = contact_excess(dxh, dxl, dyh, dyl, dzh, dzl)
    return gap_from_excess(ch, cl)


@kernel
def angle_at(x, x_lo, c):
    """theta at sphere ``c`` in degrees: the cosine in double-double, the arc cosine of its float64 rounding."""
    a = (c + 1) % 3
    b = (c + 2) % 3
    axh, axl, ayh, ayl, azh, azl = _relative(x, x_lo, c, a)
    bxh, bxl, byh, byl, bzh, bzl = _relative(x, x_lo, c, b)
    dh, dl = _dot(axh, axl, ayh, ayl, azh, azl, bxh, bxl, byh, byl, bzh, bzl)
    nah, nal = _dot(axh, axl, ayh, ayl, azh, azl, axh, axl, ayh, ayl, azh, azl)
    nbh, nbl = _dot(bxh, bxl, byh, byl, bzh, bzl, bxh, bxl, byh, byl, bzh, bzl)
    sah, sal = dd_sqrt(nah, nal)
    sbh, sbl = dd_sqrt(nbh, nbl)
    ph, pl = dd_mul(sah, sal, sbh, sbl)
    qh, ql = dd_div(dh, dl, ph, pl)
    cos_theta = -(qh + ql)
    cos_theta = min(1.0, max(-1.0, cos_theta))
    return math.degrees(math.acos(cos_theta))


@kernel
def graze_discriminant(dxh, dxl, dyh, dyl, dzh, dzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl):
    """``D = 4 |dv|^2 - |dx x dv|^2`` (Lagrange's identity) in double-double."""
    sh, sl = _dot(dvxh, dvxl, dvyh, dvyl, dvzh, dvzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl)
    cxh, cxl = _minor(dyh, dyl, dvzh, dvzl, dzh, dzl, dvyh, dvyl)
    cyh, cyl = _minor(dzh, dzl, dvxh, dvxl, dxh, dxl, dvzh, dvzl)
    czh, czl = _minor(dxh, dxl, dvyh, dvyl, dyh, dyl, dvxh, dvxl)
    kh, kl = _dot(cxh, cxl, cyh, cyl, czh, czl, cxh, cxl, cyh, cyl, czh, czl)
    fh, fl = dd_mul_fp(sh, sl, 4.0)
    return dd_sub(fh, fl, kh, kl)


@kernel
def collision_time(dxh, dxl, dyh, dyl, dzh, dzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl):
    """Time until two spheres touch, as a pair; ``(inf, 0)`` for no event (the algorithm of
    :func:`collapsecli.kernels.collision3d.collision_time3d`)."""
    bh, bl = _dot(dxh, dxl, dyh, dyl, dzh, dzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl)
    if bh >= 0.0:
        return math.inf, 0.0
    ch, cl = contact_excess(dxh, dxl, dyh, dyl, dzh, dzl)
    b2h, b2l = dd_mul(bh, bl, bh, bl)
    sh, sl = _dot(dvxh, dvxl, dvyh, dvyl, dvzh, dvzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl)
    sch, scl = dd_mul(sh, sl, ch, cl)
    Dh, Dl = dd_sub(b2h, b2l, sch, scl)
    if dd_lt(Dh, Dl, GRAZE_FRACTION * b2h, GRAZE_FRACTION * b2l):  # scaling by 1/16 is exact
        Dh, Dl = graze_discriminant(dxh, dxl, dyh, dyl, dzh, dzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl)
    if Dh <= 0.0:
        return math.inf, 0.0
    rh, rl = dd_sqrt(Dh, Dl)
    eh, el = dd_sub(rh, rl, bh, bl)
    return dd_div(ch, cl, eh, el)


@kernel
def _next_event(x, x_lo, v, v_lo, last_pair):
    """Earliest pair collision ``(pair, dt_hi, dt_lo)`` excluding ``last_pair``; ``(-1, inf, 0)`` if none."""
    best_h = math.inf
    best_l = 0.0
    best_pair = -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = pair_disks(k)
        dxh, dxl, dyh, dyl, dzh, dzl = _relative(x, x_lo, i, j)
        dvxh, dvxl, dvyh, dvyl, dvzh, dvzl = _relative(v, v_lo, i, j)
        th, tl = collision_time(dxh, dxl, dyh, dyl, dzh, dzl, dvxh, dvxl, dvyh, dvyl, dvzh, dvzl)
        if dd_lt(th, tl, best_h, best_l):
            best_h = th
            best_l = tl
            best_pair = k
    return best_pair, best_h, best_l


@kernel(inline="always")
def _contact_velocity(v, v_lo, w, w_lo, i, j, nxh, nxl, nyh, nyl, nzh, nzl, rotating):
    """``u = v_j - v_i - (w_i + w_j) x n`` in double-double (six floats); ``dv`` alone when not rotating."""
    dxh, dxl, dyh, dyl, dzh, dzl = _relative(v, v_lo, i, j)
    if not rotating:
        return dxh, dxl, dyh, dyl, dzh, dzl
    sxh, sxl = dd_add(w[i, 0], w_lo[i, 0], w[j, 0], w_lo[j, 0])
    syh, syl = dd_add(w[i, 1], w_lo[i, 1], w[j, 1], w_lo[j, 1])
    szh, szl = dd_add(w[i, 2], w_lo[i, 2], w[j, 2], w_lo[j, 2])
    ah, al = _minor(syh, syl, nzh, nzl, szh, szl, nyh, nyl)
    bh, bl = _minor(szh, szl, nxh, nxl, sxh, sxl, nzh, nzl)
    ch, cl = _minor(sxh, sxl, nyh, nyl, syh, syl, nxh, nxl)
    uxh, uxl = dd_sub(dxh, dxl, ah, al)
    uyh, uyl = dd_sub(dyh, dyl, bh, bl)
    uzh, uzl = dd_sub(dzh, dzl, ch, cl)
    return uxh, uxl, uyh, uyl, uzh, uzl


@kernel
def collide3d_dd(v, v_lo, w, w_lo, i, j, nxh, nxl, nyh, nyl, nzh, nzl, coefficients, rotating):
    """:func:`collapsecli.kernels.collision3d.collide3d` (``collide3d_smooth`` when not rotating) in double-double
    on spheres i and j, in place; the same expression tree (u_n = (v_j - v_i).n, c = n x u, tangential impulse
    (-a_t c) x n, spin change b_w c)."""
    dxh, dxl, dyh, dyl, dzh, dzl = _relative(v, v_lo, i, j)
    unh, unl = _dot(dxh, dxl, dyh, dyl, dzh, dzl, nxh, nxl, nyh, nyl, nzh, nzl)
    pnh, pnl = dd_mul(coefficients[0, 0], coefficients[0, 1], unh, unl)
    pnh, pnl = -pnh, -pnl
    jxh, jxl = dd_mul(pnh, pnl, nxh, nxl)
    jyh, jyl = dd_mul(pnh, pnl, nyh, nyl)
    jzh, jzl = dd_mul(pnh, pnl, nzh, nzl)
    if rotating:
        uxh, uxl, uyh, uyl, uzh, uzl = _contact_velocity(v, v_lo, w, w_lo, i, j, nxh, nxl, nyh, nyl, nzh, nzl,
                                                         rotating)
        cxh, cxl = _minor(nyh, nyl, uzh, uzl, nzh, nzl, uyh, uyl)
        cyh, cyl = _minor(nzh, nzl, uxh, uxl, nxh, nxl, uzh, uzl)
        czh, czl = _minor(nxh, nxl, uyh, uyl, nyh, nyl, uxh, uxl)
        ath, atl = -coefficients[1, 0], -coefficients[1, 1]
        kxh, kxl = dd_mul(ath, atl, cxh, cxl)
        kyh, kyl = dd_mul(ath, atl, cyh, cyl)
        kzh, kzl = dd_mul(ath, atl, czh, czl)
        th, tl = _minor(kyh, kyl, nzh, nzl, kzh, kzl, nyh, nyl)
        jxh, jxl = dd_add(jxh, jxl, th, tl)
        th, tl = _minor(kzh, kzl, nxh, nxl, kxh, kxl, nzh, nzl)
        jyh, jyl = dd_add(jyh, jyl, th, tl)
        th, tl = _minor(kxh, kxl, nyh, nyl, kyh, kyl, nxh, nxl)
        jzh, jzl = dd_add(jzh, jzl, th, tl)
        bwh, bwl = coefficients[2, 0], coefficients[2, 1]
        dwxh, dwxl = dd_mul(bwh, bwl, cxh, cxl)
        dwyh, dwyl = dd_mul(bwh, bwl, cyh, cyl)
        dwzh, dwzl = dd_mul(bwh, bwl, czh, czl)
        w[i, 0], w_lo[i, 0] = dd_add(w[i, 0], w_lo[i, 0], dwxh, dwxl)
        w[i, 1], w_lo[i, 1] = dd_add(w[i, 1], w_lo[i, 1], dwyh, dwyl)
        w[i, 2], w_lo[i, 2] = dd_add(w[i, 2], w_lo[i, 2], dwzh, dwzl)
        w[j, 0], w_lo[j, 0] = dd_add(w[j, 0], w_lo[j, 0], dwxh, dwxl)
        w[j, 1], w_lo[j, 1] = dd_add(w[j, 1], w_lo[j, 1], dwyh, dwyl)
        w[j, 2], w_lo[j, 2] = dd_add(w[j, 2], w_lo[j, 2], dwzh, dwzl)
    v[i, 0], v_lo[i, 0] = dd_sub(v[i, 0], v_lo[i, 0], jxh, jxl)
    v[i, 1], v_lo[i, 1] = dd_sub(v[i, 1], v_lo[i, 1], jyh, jyl)
    v[i, 2], v_lo[i, 2] = dd_sub(v[i, 2], v_lo[i, 2], jzh, jzl)
    v[j, 0], v_lo[j, 0] = dd_add(v[j, 0], v_lo[j, 0], jxh, jxl)
    v[j, 1], v_lo[j, 1] = dd_add(v[j, 1], v_lo[j, 1], jyh, jyl)
    v[j, 2], v_lo[j, 2] = dd_add(v[j, 2], v_lo[j, 2], jzh, jzl)


@kernel
def _plane_normal(x, x_lo):
    """Unit normal of the centres' plane in float64 (from the rounded positions; as
    :func:`collapsecli.kernels.three_body3d.plane_normal`). Enough for the record's projections."""
    ax = (x[1, 0] - x[0, 0]) + (x_lo[1, 0] - x_lo[0, 0])
    ay = (x[1, 1] - x[0, 1]) + (x_lo[1, 1] - x_lo[0, 1])
    az = (x[1, 2] - x[0, 2]) + (x_lo[1, 2] - x_lo[0, 2])
    bx = (x[2, 0] - x[0, 0]) + (x_lo[2, 0] - x_lo[0, 0])
    by = (x[2, 1] - x[0, 1]) + (x_lo[2, 1] - x_lo[0, 1])
    bz = (x[2, 2] - x[0, 2]) + (x_lo[2, 2] - x_lo[0, 2])
    mx = ay * bz - az * by
    my = az * bx - ax * bz
    mz = ax * by - ay * bx
    norm = math.sqrt(mx * mx + my * my + mz * mz)
    if not norm > 0.0:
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
def advance3d_dd(x, x_lo, v, v_lo, w, w_lo, time, time_lo, last_pair, coefficients, rotating, gap_threshold,
                 max_collisions, record):
    """Advance three spheres event by event in double-double; see the module docstring for the contract."""
    n_rec = record.shape[0]
    n = 0
    while True:
        p, dth, dtl = _next_event(x, x_lo, v, v_lo, last_pair)
        if p < 0:
            return st.FLEW_APART, n, time, time_lo, last_pair, -1
        i, j = pair_disks(p)
        dxh, dxl, dyh, dyl, dzh, dzl = _relative(x, x_lo, i, j)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl, dzh, dzl)
        if ch < 0.0 and ch < -contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, time_lo, last_pair, p  # overlap beyond round-off
        gh, gl = gap_from_excess(ch, cl)
        if 0 < n <= n_rec:
            record[n - 1, COL_NEXT_GAP] = gh + gl
        if last_pair >= 0 and gap_threshold > 0.0 and dd_lt(gh, gl, gap_threshold, 0.0):
            return st.COLLAPSED, n, time, time_lo, last_pair, p
        if last_pair >= 0 and gh < gap_floor(x, i, j):
            return st.PRECISION_LOST, n, time, time_lo, last_pair, p  # below what positions resolve
        if not dth > 0.0:
            if last_pair >= 0:
                return st.PRECISION_LOST, n, time, time_lo, last_pair, p  # no progress
            dth = 0.0
            dtl = 0.0
        if n >= max_collisions:
            return st.RUNNING, n, time, time_lo, last_pair, p
        for k in range(3):
            for d in range(3):
                sh, sl = dd_mul(v[k, d], v_lo[k, d], dth, dtl)
                x[k, d], x_lo[k, d] = dd_add(x[k, d], x_lo[k, d], sh, sl)
        time, time_lo = dd_add(time, time_lo, dth, dtl)
        dxh, dxl, dyh, dyl, dzh, dzl = _relative(x, x_lo, i, j)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl, dzh, dzl)
        if abs(ch) > 4.0 * CONTACT_ULPS * DD_EPS * 2.0 and abs(ch) > contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, time_lo, last_pair, p  # positions no longer represent the contact
        qh, ql = dd_add_fp(ch, cl, 4.0)
        rh, rl = dd_sqrt(qh, ql)
        nxh, nxl = dd_div(dxh, dxl, rh, rl)
        nyh, nyl = dd_div(dyh, dyl, rh, rl)
        nzh, nzl = dd_div(dzh, dzl, rh, rl)
        u_n = u_t = w_c = 0.0
        if n < n_rec:  # contact velocities before the collision, for the record
            dvxh, dvxl, dvyh, dvyl, dvzh, dvzl = _relative(v, v_lo, i, j)
            unh, unl = _dot(dvxh, dvxl, dvyh, dvyl, dvzh, dvzl, nxh, nxl, nyh, nyl, nzh, nzl)
            u_n = unh + unl
            uxh, uxl, uyh, uyl, uzh, uzl = _contact_velocity(v, v_lo, w, w_lo, i, j, nxh, nxl, nyh, nyl, nzh, nzl,
                                                             rotating)
            ux, uy, uz = uxh + uxl, uyh + uyl, uzh + uzl
            zx, zy, zz = _plane_normal(x, x_lo)
            nx, ny, nz = nxh + nxl, nyh + nyl, nzh + nzl
            u_t = ux * (zy * nz - zz * ny) + uy * (zz * nx - zx * nz) + uz * (zx * ny - zy * nx)
            w_c = ux * zx + uy * zy + uz * zz
        collide3d_dd(v, v_lo, w, w_lo, i, j, nxh, nxl, nyh, nyl, nzh, nzl, coefficients, rotating)
        if n < n_rec:
            g1h, g1l = pair_gap(x, x_lo, p, i)
            g2h, g2l = pair_gap(x, x_lo, p, j)
            central = i if not dd_lt(g2h, g2l, g1h, g1l) else j
            sgh, sgl = pair_gap(x, x_lo, p, central)
            record[n, COL_TIME] = time + time_lo
            record[n, COL_DT] = dth + dtl
            record[n, COL_PAIR] = p
            record[n, COL_I] = i
            record[n, COL_J] = j
            record[n, COL_VN] = u_n
            record[n, COL_UT] = u_t
            record[n, COL_CENTRAL] = central
            record[n, COL_SPECTATOR_GAP] = sgh + sgl
            record[n, COL_THETA] = angle_at(x, x_lo, central)
            record[n, COL_NEXT_GAP] = math.nan
            record[n, COL_WC] = w_c
        last_pair = p
        n += 1


@kernel
def tail_state_dd(x, x_lo, v, v_lo, w, w_lo, last_pair, next_pair):
    """``(V^c, U^c, V^s, U^s, cos_theta)`` of the in-plane linear theory right after a collision, formed in
    double-double and rounded (collider ``last_pair``, spectator ``next_pair``, central ``3 - both``): with
    ``u = v_k - v_c - (w_c + w_k) x n``, ``V = (v_k - v_c).n`` (from the velocities alone) and the cross parts
    ``U`` from u. Twin: :func:`collapsecli.core.monte_carlo.verify3d.tail_state3d`."""
    c = 3 - last_pair - next_pair
    normal = np.empty((2, 6))  # unit normals c -> collider, c -> spectator: (x hi, lo, y hi, lo, z hi, lo)
    for slot in range(2):
        k = last_pair if slot == 0 else next_pair
        dxh, dxl, dyh, dyl, dzh, dzl = _relative(x, x_lo, c, k)
        sh, sl = _dot(dxh, dxl, dyh, dyl, dzh, dzl, dxh, dxl, dyh, dyl, dzh, dzl)
        rh, rl = dd_sqrt(sh, sl)
        normal[slot, 0], normal[slot, 1] = dd_div(dxh, dxl, rh, rl)
        normal[slot, 2], normal[slot, 3] = dd_div(dyh, dyl, rh, rl)
        normal[slot, 4], normal[slot, 5] = dd_div(dzh, dzl, rh, rl)
    result = np.empty(5)
    for slot in range(2):
        k = last_pair if slot == 0 else next_pair
        a = normal[slot]
        b = normal[1 - slot]
        dvxh, dvxl, dvyh, dvyl, dvzh, dvzl = _relative(v, v_lo, c, k)
        vh, vl = _dot(dvxh, dvxl, dvyh, dvyl, dvzh, dvzl, a[0], a[1], a[2], a[3], a[4], a[5])
        uxh, uxl, uyh, uyl, uzh, uzl = _contact_velocity(v, v_lo, w, w_lo, c, k, a[0], a[1], a[2], a[3], a[4], a[5],
                                                         True)
        uh, ul = _dot(uxh, uxl, uyh, uyl, uzh, uzl, b[0], b[1], b[2], b[3], b[4], b[5])
        result[2 * slot] = vh + vl
        result[2 * slot + 1] = uh + ul
    a = normal[0]
    b = normal[1]
    ch, cl = _dot(a[0], a[1], a[2], a[3], a[4], a[5], b[0], b[1], b[2], b[3], b[4], b[5])
    result[4] = -(ch + cl)
    return result
