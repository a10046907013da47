"""Event-driven dynamics of the whole periodic cube of rough inelastic spheres in double-double (numba): the
whole-box rung of the 3D many-body verification (:mod:`collapsecli.core.many_body3d.whole_box`).

The 3D twin of :mod:`collapsecli.kernels.many_body_dd` (same algorithm, same contract with 3-vectors):

- positions and times are double-doubles; sphere k carries its own time ``tk`` (position ``x_k + v_k (t - tk)``),
  updated when it collides or changes cell;
- the cube ``[-L/2, L/2)^3`` (centred on the cascade) is cut into m^3 cells of side s = L / m >= 2, m >= 4, with
  doubly linked member lists; a pair is predicted only while its spheres sit in neighbouring cells (3 x 3 x 3),
  every displacement is the minimum image;
- each sphere keeps one predicted event (a collision with a partner, valid while the partner's collision count is
  the recorded one, or its next cell crossing); the next event is a plain scan over the n predictions, O(n) per
  event (the honest cost of a simple queue; fine for n <= a few thousand);
- the pair that just collided is not predicted again until one of its spheres has collided with another; the
  collision rule is :func:`collapsecli.kernels.three_body3d_dd.collide3d_dd` (u_n = (v_j - v_i).n in double-double,
  DESIGN.md section 6) with the normal from the lower to the higher index; pair time, contact excess and gap floor
  are those of :mod:`collapsecli.kernels.three_body3d_dd`.

The criterion gap of a collision is the float64 engine's: the pair's gap right after the previous collision of the
box (inf for the first).

Contract: as :func:`collapsecli.kernels.many_body_dd.advance_box`, with x, x_lo, v, v_lo, w, w_lo (n, 3) and
cell (n, 3), head (m^3,); crossing codes axis * 2 + (1 if upwards).
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.double_double import dd_add, dd_add_fp, dd_div, dd_lt, dd_mul, dd_sqrt, dd_sub
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.three_body3d_dd import collide3d_dd, collision_time, contact_excess, contact_tolerance, \
    gap_floor
from collapsecli.kernels.three_body_dd import gap_from_excess

#: Status of a call that found the cascade resolved (the 2D kernel's code).
RESOLVED = 100
#: Kinds of a sphere's prediction.
NONE = np.int64(0)
PAIR = np.int64(1)
CROSS = np.int64(2)


@kernel(inline="always")
def _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl):
    """Coordinate d of sphere k at time t: ``x + v (t - tk)``."""
    dth, dtl = dd_sub(th, tl, tk[k], tk_lo[k])
    sh, sl = dd_mul(v[k, d], v_lo[k, d], dth, dtl)
    return dd_add(x[k, d], x_lo[k, d], sh, sl)


@kernel(inline="always")
def _wrap(ah, al, box):
    """The minimum image of a displacement component (|a| < 3L/2)."""
    if ah > 0.5 * box:
        return dd_add_fp(ah, al, -box)
    if ah < -0.5 * box:
        return dd_add_fp(ah, al, box)
    return ah, al


@kernel(inline="always")
def _component(x, x_lo, tk, tk_lo, v, v_lo, k, l, d, th, tl, box):
    """Minimum-image component d of ``x_l - x_k`` at time t."""
    ah, al = _position(x, x_lo, tk, tk_lo, v, v_lo, l, d, th, tl)
    bh, bl = _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl)
    hh, ll = dd_sub(ah, al, bh, bl)
    return _wrap(hh, ll, box)


@kernel
def displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, l, th, tl):
    """Minimum-image ``x_l - x_k`` at time t: ``(dxh, dxl, dyh, dyl, dzh, dzl)``."""
    box = geometry[0]
    dxh, dxl = _component(x, x_lo, tk, tk_lo, v, v_lo, k, l, 0, th, tl, box)
    dyh, dyl = _component(x, x_lo, tk, tk_lo, v, v_lo, k, l, 1, th, tl, box)
    dzh, dzl = _component(x, x_lo, tk, tk_lo, v, v_lo, k, l, 2, th, tl, box)
    return dxh, dxl, dyh, dyl, dzh, dzl


@kernel
def pair_time(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, l, th, tl):
    """Absolute time ``(hi, lo)`` at which spheres k and l would touch, from the state at time t; inf if never."""
    dxh, dxl, dyh, dyl, dzh, dzl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, l, th, tl)
    vxh, vxl = dd_sub(v[l, 0], v_lo[l, 0], v[k, 0], v_lo[k, 0])
    vyh, vyl = dd_sub(v[l, 1], v_lo[l, 1], v[k, 1], v_lo[k, 1])
    vzh, vzl = dd_sub(v[l, 2], v_lo[l, 2], v[k, 2], v_lo[k, 2])
    dth, dtl = collision_time(dxh, dxl, dyh, dyl, dzh, dzl, vxh, vxl, vyh, vyl, vzh, vzl)
    if dth == math.inf:
        return math.inf, 0.0
    if dth < 0.0:  # an approaching pair already in contact (round-off): now
        return th, tl
    return dd_add(th, tl, dth, dtl)


@kernel
def crossing(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, k):
    """Sphere k's next cell crossing: ``(time hi, time lo, axis * 2 + (1 if upwards else 0))``, inf if at rest."""
    box, s = geometry[0], geometry[1]
    best_h = math.inf
    best_l = 0.0
    code = -1
    for d in range(3):
        vh = v[k, d]
        if vh == 0.0:
            continue
        c = cell[k, d]
        up = vh > 0.0
        edge = -0.5 * box + (c + 1) * s if up else -0.5 * box + c * s
        if up and c == int(geometry[2]) - 1:
            edge = 0.5 * box
        gh, gl = dd_add_fp(-x[k, d], -x_lo[k, d], edge)  # edge - x
        dth, dtl = dd_div(gh, gl, vh, v_lo[k, d])
        if dth < 0.0:
            dth, dtl = 0.0, 0.0
        th, tl = dd_add(tk[k], tk_lo[k], dth, dtl)
        if dd_lt(th, tl, best_h, best_l):
            best_h, best_l = th, tl
            code = 2 * d + (1 if up else 0)
    return best_h, best_l, code


@kernel(inline="always")
def _cell_index(cell, k, ox, oy, oz, m):
    return (((cell[k, 0] + ox) % m) * m + (cell[k, 1] + oy) % m) * m + (cell[k, 2] + oz) % m


@kernel
def predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other, ev_count,
            ncoll, lastp, k, th, tl):
    """Sphere k's next event from the state at time t (its crossing, and every pair with a sphere of the 27 cells
    around it); each such pair also becomes the partner's event if earlier than the partner's own."""
    m = int(geometry[2])
    bh, bl, code = crossing(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, k)
    kind = CROSS if code >= 0 else NONE
    other = code
    count = 0
    for ox in range(-1, 2):
        for oy in range(-1, 2):
            for oz in range(-1, 2):
                j = head[_cell_index(cell, k, ox, oy, oz, m)]
                while j >= 0:
                    if j != k and not (lastp[k] == j and lastp[j] == k):
                        ph, pl = pair_time(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, j, th, tl)
                        if ph != math.inf:
                            if dd_lt(ph, pl, bh, bl):
                                bh, bl, kind, other, count = ph, pl, PAIR, j, ncoll[j]
                            if dd_lt(ph, pl, ev_t[j], ev_lo[j]):
                                ev_t[j], ev_lo[j], ev_kind[j], ev_other[j], ev_count[j] = ph, pl, PAIR, k, ncoll[k]
                    j = nxt[j]
    ev_t[k], ev_lo[k], ev_kind[k], ev_other[k], ev_count[k] = bh, bl, kind, other, count


@kernel
def link(head, nxt, prv, cell, m, k):
    """Put sphere k at the head of its cell's list."""
    c = (cell[k, 0] * m + cell[k, 1]) * m + cell[k, 2]
    prv[k] = -1
    nxt[k] = head[c]
    if head[c] >= 0:
        prv[head[c]] = k
    head[c] = k


@kernel
def unlink(head, nxt, prv, cell, m, k):
    """Take sphere k out of its cell's list."""
    c = (cell[k, 0] * m + cell[k, 1]) * m + cell[k, 2]
    if prv[k] >= 0:
        nxt[prv[k]] = nxt[k]
    else:
        head[c] = nxt[k]
    if nxt[k] >= 0:
        prv[nxt[k]] = prv[k]
    nxt[k] = -1
    prv[k] = -1


@kernel
def start_box(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, prv, ev_t, ev_lo, ev_kind, ev_other,
              ev_count, ncoll, lastp, th, tl):
    """Link every sphere into its cell's list, then predict every sphere's event, both in index order."""
    m = int(geometry[2])
    head[:] = -1
    for k in range(x.shape[0]):
        link(head, nxt, prv, cell, m, k)
    for k in range(x.shape[0]):
        predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other, ev_count,
                ncoll, lastp, k, th, tl)


@kernel
def _move_to(x, x_lo, tk, tk_lo, v, v_lo, k, th, tl):
    """Bring sphere k's stored position to time t."""
    for d in range(3):
        x[k, d], x_lo[k, d] = _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl)
    tk[k] = th
    tk_lo[k] = tl


@kernel
def _collide_at_contact(v, v_lo, w, w_lo, a, b, dxh, dxl, dyh, dyl, dzh, dzl, ch, cl, coefficients, rotating):
    """The collision of spheres a and b in contact: the unit normal from a to b (relative position over
    sqrt(4 + contact excess)), then :func:`collide3d_dd` in place."""
    qh, ql = dd_add_fp(ch, cl, 4.0)
    rh, rl = dd_sqrt(qh, ql)
    nxh, nxl = dd_div(dxh, dxl, rh, rl)
    nyh, nyl = dd_div(dyh, dyl, rh, rl)
    nzh, nzl = dd_div(dzh, dzl, rh, rl)
    collide3d_dd(v, v_lo, w, w_lo, a, b, nxh, nxl, nyh, nyl, nzh, nzl, coefficients, rotating)


@kernel
def advance_box3d(geometry, x, x_lo, tk, tk_lo, v, v_lo, w, w_lo, cell, head, nxt, prv, ev_t, ev_lo, ev_kind,
                  ev_other, ev_count, ncoll, lastp, clock, coefficients, rotating, stop_gap, max_collisions,
                  max_events, rec_gap, rec_i, rec_j, rec_time, counts, watched, resolve_after, resolve_gap):
    """Advance the whole cube event by event; the contract of :func:`collapsecli.kernels.many_body_dd.advance_box`
    in 3D (returns ``(status, collisions done, largest |contact excess|)``)."""
    n = x.shape[0]
    box = geometry[0]
    m = int(geometry[2])
    done = 0
    worst = 0.0
    events = 0
    while done < max_collisions and events < max_events:
        events += 1
        if resolve_gap > 0.0 and not dd_lt(clock[0], clock[1], resolve_after, 0.0) and not deep_pending3d(
                geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, watched, clock[0], clock[1], resolve_gap):
            return RESOLVED, done, worst
        first = -1
        bh = math.inf
        bl = 0.0
        for a in range(n):
            if dd_lt(ev_t[a], ev_lo[a], bh, bl):
                bh = ev_t[a]
                bl = ev_lo[a]
                first = a
        if first < 0:
            return st.FLEW_APART, done, worst
        counts[0] += 1
        k = first
        if ev_kind[k] == PAIR and ncoll[ev_other[k]] != ev_count[k]:
            counts[2] += 1  # stale: the partner collided since
            predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other,
                    ev_count, ncoll, lastp, k, clock[0], clock[1])
            continue
        if dd_lt(bh, bl, clock[0], clock[1]):
            bh, bl = clock[0], clock[1]
        clock[0], clock[1] = bh, bl
        if ev_kind[k] == CROSS:
            counts[1] += 1
            _move_to(x, x_lo, tk, tk_lo, v, v_lo, k, bh, bl)
            d = ev_other[k] // 2
            unlink(head, nxt, prv, cell, m, k)
            if ev_other[k] % 2 == 1:
                cell[k, d] += 1
                if cell[k, d] == m:  # through the cube's face: the periodic image
                    cell[k, d] = 0
                    x[k, d], x_lo[k, d] = dd_add_fp(x[k, d], x_lo[k, d], -box)
            else:
                cell[k, d] -= 1
                if cell[k, d] < 0:
                    cell[k, d] = m - 1
                    x[k, d], x_lo[k, d] = dd_add_fp(x[k, d], x_lo[k, d], box)
            link(head, nxt, prv, cell, m, k)
            predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other,
                    ev_count, ncoll, lastp, k, bh, bl)
            continue
        a = min(k, ev_other[k])
        b = max(k, ev_other[k])
        criterion = math.inf  # the pair's gap right after the previous collision of the box
        if clock[2] == clock[2]:
            dxh, dxl, dyh, dyl, dzh, dzl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, a, b, clock[2],
                                                        clock[3])
            ch, cl = contact_excess(dxh, dxl, dyh, dyl, dzh, dzl)
            gh, gl = gap_from_excess(ch, cl)
            criterion = gh + gl
        _move_to(x, x_lo, tk, tk_lo, v, v_lo, a, bh, bl)
        _move_to(x, x_lo, tk, tk_lo, v, v_lo, b, bh, bl)
        if criterion > 0.0 and criterion < gap_floor(x, a, b):
            return st.PRECISION_LOST, done, worst  # below what double-double positions resolve
        dxh, dxl, dyh, dyl, dzh, dzl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, a, b, bh, bl)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl, dzh, dzl)
        off = abs(ch + cl)
        worst = max(worst, off)
        if off > contact_tolerance(x, a, b):
            return st.PRECISION_LOST, done, worst  # the positions no longer represent the contact
        _collide_at_contact(v, v_lo, w, w_lo, a, b, dxh, dxl, dyh, dyl, dzh, dzl, ch, cl, coefficients, rotating)
        ncoll[a] += 1
        ncoll[b] += 1
        if criterion < resolve_gap:  # a deep collision: its spheres are watched from now on
            watched[a] = 1
            watched[b] = 1
        lastp[a] = b
        lastp[b] = a
        clock[2], clock[3] = bh, bl
        rec_gap[done] = criterion
        rec_i[done] = a
        rec_j[done] = b
        rec_time[done] = bh + bl
        done += 1
        predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other, ev_count,
                ncoll, lastp, a, bh, bl)
        predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other, ev_count,
                ncoll, lastp, b, bh, bl)
        if criterion > 0.0 and criterion < stop_gap:
            return st.COLLAPSED, done, worst
    return st.RUNNING, done, worst


@kernel
def deep_pending3d(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, watched, th, tl, resolve_gap):
    """True if a pair of a watched sphere and a sphere of its 27 cells, closer than ``resolve_gap`` at time t, is
    headed for a collision (approaching, positive discriminant; float64 from both words sorts such gaps)."""
    m = int(geometry[2])
    c0 = (2.0 + resolve_gap) ** 2
    for k in range(x.shape[0]):
        if watched[k] == 0:
            continue
        for ox in range(-1, 2):
            for oy in range(-1, 2):
                for oz in range(-1, 2):
                    j = head[_cell_index(cell, k, ox, oy, oz, m)]
                    while j >= 0:
                        if j != k:
                            dxh, dxl, dyh, dyl, dzh, dzl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, k,
                                                                        j, th, tl)
                            dx, dy, dz = dxh + dxl, dyh + dyl, dzh + dzl
                            d2 = dx * dx + dy * dy + dz * dz
                            if d2 < c0:
                                ux = (v[j, 0] - v[k, 0]) + (v_lo[j, 0] - v_lo[k, 0])
                                uy = (v[j, 1] - v[k, 1]) + (v_lo[j, 1] - v_lo[k, 1])
                                uz = (v[j, 2] - v[k, 2]) + (v_lo[j, 2] - v_lo[k, 2])
                                bb = dx * ux + dy * uy + dz * uz
                                if bb < 0.0 and bb * bb - (ux * ux + uy * uy + uz * uz) * (d2 - 4.0) > 0.0:
                                    return True
                        j = nxt[j]
    return False


@kernel
def positions_at(x, x_lo, tk, tk_lo, v, v_lo, th, tl, out, out_lo):
    """Every sphere's position at time t into ``out, out_lo`` (n, 3)."""
    for k in range(x.shape[0]):
        for d in range(3):
            out[k, d], out_lo[k, d] = _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl)
