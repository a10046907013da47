"""Event-driven dynamics of the whole periodic box of rough inelastic disks in double-double (numba): the
whole-box rung of the many-body verification (:mod:`collapsecli.core.many_body.whole_box`).

Every disk is continued, so a cascade is never cut out of its gas. The algorithm is the textbook one, kept plain
(correctness first; it need not be fast):

- positions and times are double-doubles; each disk k carries its own time ``tk`` (its position is ``x_k + v_k
  (t - tk)``), updated only when it collides or changes cell, so an event costs O(1) predictions plus a scan;
- the box ``[-L/2, L/2)^2`` (centred on the cascade, so that its coordinates are small and their double-double
  round-off is that of an isolated cluster) is cut into m x m cells of side s = L / m >= 2 (one diameter), m >= 4,
  with doubly linked member lists; a pair is predicted only while its disks sit in neighbouring cells (3 x 3), and
  every displacement is the minimum image (unambiguous for neighbouring cells when m >= 4);
- each disk keeps one predicted event: a collision with a partner (valid while the partner's collision count is
  the one recorded with it; stale predictions are found when they come up and the disk is re-predicted - the
  disk's own prediction is always current, since any change of its velocity re-predicts it) or its next cell
  crossing; a re-prediction of disk k also offers the pair (k, m) to every neighbour m whose own event is later;
- the next event is found by a plain scan over the n per-disk predictions: O(n) per event, ~1 ns per disk;
- the pair that just collided is not predicted again until one of its disks has collided with another (as in the
  float64 engine and :mod:`collapsecli.kernels.cluster_dd`), the collision rule is
  :func:`collapsecli.kernels.three_body_dd.collide` / ``collide_smooth`` (paper eq. 1) with the normal from the
  lower to the higher index, and the pair time, contact excess and gap are those of
  :mod:`collapsecli.kernels.three_body_dd` (stable root, graze discriminant).

The criterion gap of a collision is the float64 engine's (and :func:`collapsecli.core.many_body.twin.
brute_force_run`'s): the pair's gap right after the previous collision of the box (inf for the first).

Contract (double-doubles are pairs of float64 arrays, high and low words)::

    status, done, worst = advance_box(geometry, x, x_lo, tk, tk_lo, v, v_lo, w, w_lo, cell, head, nxt, prv,
                                      ev_t, ev_lo, ev_kind, ev_other, ev_count, ncoll, lastp, clock, coefficients,
                                      rotating, stop_gap, max_collisions, max_events, rec_gap, rec_i, rec_j,
                                      rec_time, counts)

    geometry : (3,)  L, s, m (as float);  x, x_lo, v, v_lo (n, 2); w, w_lo (n,) (untouched unless rotating);
    tk, tk_lo (n,)   each disk's own time;  cell (n, 2) int64, head (m*m,), nxt, prv (n,) int64: the cell lists;
    ev_* (n,)        each disk's prediction (time hi/lo, kind NONE/PAIR/CROSS, partner or crossing axis*2+dir,
                     the partner's collision count);  ncoll, lastp (n,) int64;
    clock (4,)       now (hi, lo) and the time of the last collision (hi, lo);
    counts (3,) int64  in/out: events, crossings, stale predictions;
    stop_gap         stop (COLLAPSED, after recording) at the first collision whose criterion gap is below it;
    max_collisions   budget of this call (RUNNING when used up); the record arrays hold that many rows;
    max_events       events (collisions, crossings, stale predictions) of this call at most (RUNNING when used
                     up: a gas that only crosses cells returns too);
    watched (n,) int64, resolve_after, resolve_gap: before every event at or after the time ``resolve_after``
                     (hi word), return RESOLVED if no pair of a watched disk and a neighbour closer than
                     ``resolve_gap`` is on a colliding course (:func:`deep_pending`); a collision whose criterion
                     gap is below ``resolve_gap`` marks its disks watched (``resolve_gap = 0``: no check).

Returns ``(status, collisions done, largest |contact excess| met)``: FLEW_APART when no disk has an event,
PRECISION_LOST when a contact is off by more than :func:`~collapsecli.kernels.three_body_dd.contact_tolerance` or a
criterion gap falls below :func:`~collapsecli.kernels.three_body_dd.gap_floor`.
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.cluster_dd import collide_at_contact
from collapsecli.kernels.double_double import dd_add, dd_add_fp, dd_div, dd_lt, dd_mul, dd_sub
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.three_body_dd import (collision_time, contact_excess, contact_tolerance, gap_floor,
                                               gap_from_excess)

#: Status of a call that found the cascade resolved (beyond the shared codes of :mod:`collapsecli.kernels.status`).
RESOLVED = 100
#: Kinds of a disk's prediction.
NONE = np.int64(0)
PAIR = np.int64(1)
CROSS = np.int64(2)


@kernel(inline="always")
def _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl):
    """Coordinate d of disk k at time t: ``x + v (t - tk)``."""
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


@kernel
def displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, l, th, tl):
    """Minimum-image ``x_l - x_k`` at time t: ``(dxh, dxl, dyh, dyl)``."""
    box = geometry[0]
    xlh, xll = _position(x, x_lo, tk, tk_lo, v, v_lo, l, 0, th, tl)
    xkh, xkl = _position(x, x_lo, tk, tk_lo, v, v_lo, k, 0, th, tl)
    ylh, yll = _position(x, x_lo, tk, tk_lo, v, v_lo, l, 1, th, tl)
    ykh, ykl = _position(x, x_lo, tk, tk_lo, v, v_lo, k, 1, th, tl)
    dxh, dxl = dd_sub(xlh, xll, xkh, xkl)
    dyh, dyl = dd_sub(ylh, yll, ykh, ykl)
    dxh, dxl = _wrap(dxh, dxl, box)
    dyh, dyl = _wrap(dyh, dyl, box)
    return dxh, dxl, dyh, dyl


@kernel
def pair_time(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, l, th, tl):
    """Absolute time ``(hi, lo)`` at which disks k and l would touch, from the state at time t; inf if never."""
    dxh, dxl, dyh, dyl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, l, th, tl)
    dvxh, dvxl = dd_sub(v[l, 0], v_lo[l, 0], v[k, 0], v_lo[k, 0])
    dvyh, dvyl = dd_sub(v[l, 1], v_lo[l, 1], v[k, 1], v_lo[k, 1])
    dth, dtl = collision_time(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl)
    if dth == math.inf:
        return math.inf, 0.0
    if dth < 0.0:  # an approaching pair already in contact (round-off): now
        return th, tl
    return dd_add(th, tl, dth, dtl)


@kernel
def crossing(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, k):
    """Disk k's next cell crossing: ``(time hi, time lo, axis * 2 + (1 if upwards else 0))``, inf if it rests."""
    box, s = geometry[0], geometry[1]
    best_h = math.inf
    best_l = 0.0
    code = -1
    for d in range(2):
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


@kernel
def predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other, ev_count,
            ncoll, lastp, k, th, tl):
    """Disk k's next event from the state at time t (its crossing, and every pair with a disk of the 3 x 3 cells
    around it); each such pair also becomes the partner's event if earlier than the partner's own."""
    m = int(geometry[2])
    bh, bl, code = crossing(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, k)
    kind = CROSS if code >= 0 else NONE
    other = code
    count = 0
    for ox in range(-1, 2):
        for oy in range(-1, 2):
            c = ((cell[k, 0] + ox) % m) * m + (cell[k, 1] + oy) % m
            j = head[c]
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
    """Put disk k at the head of its cell's list."""
    c = cell[k, 0] * m + cell[k, 1]
    prv[k] = -1
    nxt[k] = head[c]
    if head[c] >= 0:
        prv[head[c]] = k
    head[c] = k


@kernel
def link_all(head, nxt, prv, cell, m):
    """Empty the cell lists, then :func:`link` every disk in index order."""
    head[:] = -1
    for k in range(cell.shape[0]):
        link(head, nxt, prv, cell, m, k)


@kernel
def start_box(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, prv, ev_t, ev_lo, ev_kind, ev_other,
              ev_count, ncoll, lastp, th, tl):
    """Link every disk into its cell's list, in index order, then predict every disk's event in index order
    (what a loop of :func:`link` and :func:`predict` over k = 0 .. n - 1 does, in one call)."""
    link_all(head, nxt, prv, cell, int(geometry[2]))
    for k in range(x.shape[0]):
        predict(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, ev_t, ev_lo, ev_kind, ev_other, ev_count,
                ncoll, lastp, k, th, tl)


@kernel
def close_pairs(geometry, x, x_lo, cell, head, nxt, reach, out):
    """Pairs (k < l) of neighbouring cells whose centre distance (minimum image, both words) is below ``2 +
    reach``: written into ``out`` (rows (k, l)) up to its length; returns how many there are (may exceed it)."""
    m = int(geometry[2])
    box = geometry[0]
    n = x.shape[0]
    found = 0
    for k in range(n):
        for ox in range(-1, 2):
            for oy in range(-1, 2):
                c = ((cell[k, 0] + ox) % m) * m + (cell[k, 1] + oy) % m
                j = head[c]
                while j >= 0:
                    if j > k:
                        dx = (x[j, 0] - x[k, 0]) + (x_lo[j, 0] - x_lo[k, 0])
                        dy = (x[j, 1] - x[k, 1]) + (x_lo[j, 1] - x_lo[k, 1])
                        dx -= box * np.round(dx / box)
                        dy -= box * np.round(dy / box)
                        if dx * dx + dy * dy < (2.0 + reach) * (2.0 + reach):
                            if found < out.shape[0]:
                                out[found, 0] = k
                                out[found, 1] = j
                            found += 1
                    j = nxt[j]
    return found


@kernel
def unlink(head, nxt, prv, cell, m, k):
    """Take disk k out of its cell's list."""
    c = cell[k, 0] * m + cell[k, 1]
    if prv[k] >= 0:
        nxt[prv[k]] = nxt[k]
    else:
        head[c] = nxt[k]
    if nxt[k] >= 0:
        prv[nxt[k]] = prv[k]
    nxt[k] = -1
    prv[k] = -1


@kernel
def _move_to(x, x_lo, tk, tk_lo, v, v_lo, k, th, tl):
    """Bring disk k's stored position to time t."""
    for d in range(2):
        x[k, d], x_lo[k, d] = _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl)
    tk[k] = th
    tk_lo[k] = tl


@kernel
def advance_box(geometry, x, x_lo, tk, tk_lo, v, v_lo, w, w_lo, cell, head, nxt, prv, ev_t, ev_lo, ev_kind,
                ev_other, ev_count, ncoll, lastp, clock, coefficients, rotating, stop_gap, max_collisions, max_events,
                rec_gap, rec_i, rec_j, rec_time, counts, watched, resolve_after, resolve_gap):
    """Advance the whole box event by event; see the module docstring for the contract."""
    n = x.shape[0]
    box = geometry[0]
    m = int(geometry[2])
    done = 0
    worst = 0.0
    events = 0
    while done < max_collisions and events < max_events:
        events += 1
        if resolve_gap > 0.0 and not dd_lt(clock[0], clock[1], resolve_after, 0.0) and not deep_pending(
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
            up = ev_other[k] % 2 == 1
            unlink(head, nxt, prv, cell, m, k)
            if up:
                cell[k, d] += 1
                if cell[k, d] == m:  # through the box's edge: the periodic image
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
        # criterion gap: the pair's gap right after the previous collision of the box
        criterion = math.inf
        if clock[2] == clock[2]:
            dxh, dxl, dyh, dyl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, a, b, clock[2], clock[3])
            ch, cl = contact_excess(dxh, dxl, dyh, dyl)
            gh, gl = gap_from_excess(ch, cl)
            criterion = gh + gl
        _move_to(x, x_lo, tk, tk_lo, v, v_lo, a, bh, bl)
        _move_to(x, x_lo, tk, tk_lo, v, v_lo, b, bh, bl)
        if criterion > 0.0 and criterion < gap_floor(x, a, b):
            return st.PRECISION_LOST, done, worst  # below what double-double positions resolve
        dxh, dxl, dyh, dyl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, a, b, bh, bl)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl)
        off = abs(ch + cl)
        worst = max(worst, off)
        if off > contact_tolerance(x, a, b):
            return st.PRECISION_LOST, done, worst  # the positions no longer represent the contact
        collide_at_contact(v, v_lo, w, w_lo, a, b, dxh, dxl, dyh, dyl, ch, cl, coefficients, rotating)
        ncoll[a] += 1
        ncoll[b] += 1
        if criterion < resolve_gap:  # a deep collision: its disks are watched from now on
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
def deep_pending(geometry, x, x_lo, tk, tk_lo, v, v_lo, cell, head, nxt, watched, th, tl, resolve_gap):
    """True if a pair of a watched disk (``watched[k]`` nonzero) and a disk of its 3 x 3 cells, closer than
    ``resolve_gap`` at time t, is headed for a collision (approaching with a positive discriminant; float64 from
    the double-double words suffices to sort such gaps against the floor)."""
    m = int(geometry[2])
    c0 = (2.0 + resolve_gap) ** 2
    for k in range(x.shape[0]):
        if watched[k] == 0:
            continue
        for ox in range(-1, 2):
            for oy in range(-1, 2):
                c = ((cell[k, 0] + ox) % m) * m + (cell[k, 1] + oy) % m
                j = head[c]
                while j >= 0:
                    if j != k:
                        dxh, dxl, dyh, dyl = displacement(geometry, x, x_lo, tk, tk_lo, v, v_lo, k, j, th, tl)
                        dx = dxh + dxl
                        dy = dyh + dyl
                        d2 = dx * dx + dy * dy
                        if d2 < c0:
                            dvx = (v[j, 0] - v[k, 0]) + (v_lo[j, 0] - v_lo[k, 0])
                            dvy = (v[j, 1] - v[k, 1]) + (v_lo[j, 1] - v_lo[k, 1])
                            b = dx * dvx + dy * dvy
                            if b < 0.0 and b * b - (dvx * dvx + dvy * dvy) * (d2 - 4.0) > 0.0:
                                return True
                    j = nxt[j]
    return False


@kernel
def positions_at(x, x_lo, tk, tk_lo, v, v_lo, th, tl, out, out_lo):
    """Every disk's position at time t into ``out, out_lo`` (n, 2)."""
    for k in range(x.shape[0]):
        for d in range(2):
            out[k, d], out_lo[k, d] = _position(x, x_lo, tk, tk_lo, v, v_lo, k, d, th, tl)
