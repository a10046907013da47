"""Event-driven dynamics of an isolated cluster of n rough inelastic disks (no box), in double-double (numba).

The compiled rung of the many-body verification (:mod:`collapsecli.core.many_body.verify`), the same algorithm as
its generic twin :func:`collapsecli.core.many_body.verify.run_isolated` (whose mpmath run is this kernel's oracle):
at each event the earliest pair prediction, every disk moved to it, the collision rule of
:func:`collapsecli.kernels.three_body_dd.collide` / ``collide_smooth`` (paper eq. 1) with the normal from k to l,
and the 2 (n - 1) predictions of the two colliders renewed; the pair that just collided is not predicted again
until one of its disks has collided with another (as in the twin). Pair times are absolute (the clock is a
double-double), kept in an n x n matrix, with each disk's earliest partner, so an event costs O(n) (a row rescan
only for a disk whose earliest partner was one of the colliders). Pair collision time, contact excess and gap:
:mod:`collapsecli.kernels.three_body_dd` (the same stable root and graze discriminant).

Contract (double-doubles are pairs of float64 arrays, high and low words)::

    status, done, worst = advance_cluster(x, x_lo, v, v_lo, w, w_lo, clock, T, T_lo, best, best_lo, partner,
                                          touching, coefficients, rotating, input_tol, stop_gap, max_collisions,
                                          rec_gap, rec_i, rec_j, rec_time, resolve_gap, watch)

    x, x_lo, v, v_lo : (n, 2)   positions and velocities (changed in place); w, w_lo (n,) spins (untouched when
                                ``rotating`` is False);
    clock : (2,)                the time of the last event (hi, lo), advanced;
    T, T_lo : (n, n)            absolute pair collision times (inf: none), from :func:`predict_all`;
    best, best_lo, partner : (n,)  each disk's earliest predicted time and its partner (-1: none);
    touching : int8 (n, n)      1 for pairs in contact within ``input_tol`` in the input state (float64-rounded):
                                their first contact is allowed that far off;
    coefficients : (3, 2)       a_n, a_t, b_w as double-doubles; rotating: False for eta = 1;
    stop_gap : float            stop (COLLAPSED, after recording the collision) at the first collision whose
                                criterion gap - the pair's gap right after the previous collision - is below it;
    max_collisions : int        budget of this call (RUNNING when used up); the record arrays hold at least that
                                many rows: criterion gap (float), the pair (k < l), and the time (float);
    resolve_gap : float         the depth float64 resolves (units of R): a collision whose criterion gap is below
                                it is *deep*;
    watch : (3,)                in/out, carried across calls: watch[0] the largest |v|^2 of a disk so far (set it
                                from the input state), watch[2] the smallest positive criterion gap below
                                ``resolve_gap`` so far (set inf), watch[1] the *resolution time*: nan while
                                unresolved (set nan at the start), reset to nan by every deep collision that is
                                the deepest so far, and set to the clock (float) at the first event or start after
                                which no deep collision is pending (:func:`deep_pending`), checked before every
                                event while unresolved.

Returns ``(status, collisions done, largest |contact excess| met)``: FLEW_APART when no pair approaches,
PRECISION_LOST when a contact is off by more than :func:`~collapsecli.kernels.three_body_dd.contact_tolerance`
or a criterion gap falls below :func:`~collapsecli.kernels.three_body_dd.gap_floor` (what double-double
positions resolve, ~1e-29 at coordinates ~3).
"""

import math

from collapsecli.kernels import status as st
from collapsecli.kernels.double_double import dd_add, dd_div, dd_lt, dd_mul, dd_sqrt, dd_sub, dd_add_fp
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.three_body_dd import (_relative, collide, collide_smooth, collision_time,
                                               contact_excess, contact_tolerance, gap_floor, gap_from_excess)


@kernel
def predict_pair(x, x_lo, v, v_lo, k, l, now_h, now_l):
    """Absolute time ``(hi, lo)`` at which disks k and l would touch, ``(inf, 0)`` if they do not approach."""
    dxh, dxl, dyh, dyl = _relative(x, x_lo, k, l)
    dvxh, dvxl, dvyh, dvyl = _relative(v, v_lo, k, l)
    th, tl = collision_time(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl)
    if th == math.inf:
        return math.inf, 0.0
    return dd_add(now_h, now_l, th, tl)


@kernel
def rescan(T, T_lo, best, best_lo, partner, k):
    """Disk k's earliest prediction from its row of T (the first of equal times)."""
    bh = math.inf
    bl = 0.0
    p = -1
    for m in range(T.shape[0]):
        if m != k and dd_lt(T[k, m], T_lo[k, m], bh, bl):
            bh = T[k, m]
            bl = T_lo[k, m]
            p = m
    best[k] = bh
    best_lo[k] = bl
    partner[k] = p


@kernel
def predict_all(x, x_lo, v, v_lo, clock, T, T_lo, best, best_lo, partner):
    """Fill T with every pair's prediction from the state at ``clock`` and each disk's earliest partner."""
    n = x.shape[0]
    for k in range(n):
        T[k, k] = math.inf
        T_lo[k, k] = 0.0
        for l in range(k + 1, n):
            th, tl = predict_pair(x, x_lo, v, v_lo, k, l, clock[0], clock[1])
            T[k, l] = th
            T_lo[k, l] = tl
            T[l, k] = th
            T_lo[l, k] = tl
    for k in range(n):
        rescan(T, T_lo, best, best_lo, partner, k)


@kernel
def _renew(x, x_lo, v, v_lo, clock, T, T_lo, best, best_lo, partner, k, l):
    """Predictions after the collision of k and l: their rows anew, the pair itself none, the others updated."""
    n = x.shape[0]
    T[k, l] = math.inf
    T_lo[k, l] = 0.0
    T[l, k] = math.inf
    T_lo[l, k] = 0.0
    for m in range(n):
        if m == k or m == l:
            continue
        for a in (k, l):
            th, tl = predict_pair(x, x_lo, v, v_lo, a, m, clock[0], clock[1])
            T[a, m] = th
            T_lo[a, m] = tl
            T[m, a] = th
            T_lo[m, a] = tl
    rescan(T, T_lo, best, best_lo, partner, k)
    rescan(T, T_lo, best, best_lo, partner, l)
    for m in range(n):
        if m == k or m == l:
            continue
        if partner[m] == k or partner[m] == l:
            rescan(T, T_lo, best, best_lo, partner, m)
            continue
        for a in (k, l):
            if dd_lt(T[m, a], T_lo[m, a], best[m], best_lo[m]):
                best[m] = T[m, a]
                best_lo[m] = T_lo[m, a]
                partner[m] = a


@kernel
def deep_pending(x, x_lo, v, v_lo, resolve_gap):
    """True if a pair closer than ``resolve_gap`` is headed for a collision (approaching, dx . dv < 0, with a
    positive discriminant |dx.dv|^2 - |dv|^2 (|dx|^2 - 4)): its next collision, if it comes next, is deep. float64
    from the double-double words is enough: it sorts gaps of ~1e-9 against the floor (position error ~1e-14)."""
    n = x.shape[0]
    c0 = (2.0 + resolve_gap) ** 2
    for k in range(n):
        for l in range(k + 1, n):
            dx = (x[l, 0] - x[k, 0]) + (x_lo[l, 0] - x_lo[k, 0])
            dy = (x[l, 1] - x[k, 1]) + (x_lo[l, 1] - x_lo[k, 1])
            d2 = dx * dx + dy * dy
            if d2 >= c0:
                continue
            dvx = (v[l, 0] - v[k, 0]) + (v_lo[l, 0] - v_lo[k, 0])
            dvy = (v[l, 1] - v[k, 1]) + (v_lo[l, 1] - v_lo[k, 1])
            b = dx * dvx + dy * dvy
            if b < 0.0 and b * b - (dvx * dvx + dvy * dvy) * (d2 - 4.0) > 0.0:
                return True
    return False


@kernel
def collide_at_contact(v, v_lo, w, w_lo, k, l, dxh, dxl, dyh, dyl, ch, cl, coefficients, rotating):
    """The collision of disks k and l in contact (relative position l - k and its contact excess as
    double-doubles): the unit normal from k to l, then :func:`collide` (or ``collide_smooth`` when not
    ``rotating``) on their velocities and spins, in place. Shared by this kernel and
    :mod:`collapsecli.kernels.many_body_dd`."""
    qh, ql = dd_add_fp(ch, cl, 4.0)
    rh, rl = dd_sqrt(qh, ql)
    nxh, nxl = dd_div(dxh, dxl, rh, rl)
    nyh, nyl = dd_div(dyh, dyl, rh, rl)
    if rotating:
        (v[k, 0], v_lo[k, 0], v[k, 1], v_lo[k, 1], w[k], w_lo[k],
         v[l, 0], v_lo[l, 0], v[l, 1], v_lo[l, 1], w[l], w_lo[l]) = collide(
            v[k, 0], v_lo[k, 0], v[k, 1], v_lo[k, 1], w[k], w_lo[k],
            v[l, 0], v_lo[l, 0], v[l, 1], v_lo[l, 1], w[l], w_lo[l], nxh, nxl, nyh, nyl, coefficients)
    else:
        (v[k, 0], v_lo[k, 0], v[k, 1], v_lo[k, 1], v[l, 0], v_lo[l, 0], v[l, 1], v_lo[l, 1]) = collide_smooth(
            v[k, 0], v_lo[k, 0], v[k, 1], v_lo[k, 1], v[l, 0], v_lo[l, 0], v[l, 1], v_lo[l, 1],
            nxh, nxl, nyh, nyl, coefficients[0, 0], coefficients[0, 1])


@kernel
def advance_cluster(x, x_lo, v, v_lo, w, w_lo, clock, T, T_lo, best, best_lo, partner, touching, coefficients,
                    rotating, input_tol, stop_gap, max_collisions, rec_gap, rec_i, rec_j, rec_time, resolve_gap,
                    watch):
    """Advance the isolated cluster event by event; see the module docstring for the contract."""
    n = x.shape[0]
    done = 0
    worst = 0.0
    while done < max_collisions:
        first = -1
        bh = math.inf
        bl = 0.0
        for m in range(n):
            if dd_lt(best[m], best_lo[m], bh, bl):
                bh = best[m]
                bl = best_lo[m]
                first = m
        if watch[1] != watch[1] and not deep_pending(x, x_lo, v, v_lo, resolve_gap):
            watch[1] = clock[0] + clock[1]  # resolved: no deep collision pending
        if first < 0:
            return st.FLEW_APART, done, worst
        k = min(first, partner[first])
        l = max(first, partner[first])
        # criterion gap: the pair's gap now, right after the previous collision
        dxh, dxl, dyh, dyl = _relative(x, x_lo, k, l)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl)
        gh, gl = gap_from_excess(ch, cl)
        criterion = gh + gl
        if criterion > 0.0 and criterion < gap_floor(x, k, l):
            return st.PRECISION_LOST, done, worst  # below what double-double positions resolve
        dth, dtl = dd_sub(bh, bl, clock[0], clock[1])
        if dth < 0.0:
            dth = 0.0
            dtl = 0.0
        for m in range(n):
            for d in range(2):
                sh, sl = dd_mul(v[m, d], v_lo[m, d], dth, dtl)
                x[m, d], x_lo[m, d] = dd_add(x[m, d], x_lo[m, d], sh, sl)
        clock[0], clock[1] = dd_add(clock[0], clock[1], dth, dtl)
        dxh, dxl, dyh, dyl = _relative(x, x_lo, k, l)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl)
        off = abs(ch + cl)
        worst = max(worst, off)
        allowed = input_tol if touching[k, l] else contact_tolerance(x, k, l)
        touching[k, l] = 0
        if off > allowed:
            return st.PRECISION_LOST, done, worst  # the positions no longer represent the contact
        collide_at_contact(v, v_lo, w, w_lo, k, l, dxh, dxl, dyh, dyl, ch, cl, coefficients, rotating)
        rec_gap[done] = criterion
        rec_i[done] = k
        rec_j[done] = l
        rec_time[done] = clock[0] + clock[1]
        done += 1
        for a in (k, l):
            s2 = (v[a, 0] + v_lo[a, 0]) ** 2 + (v[a, 1] + v_lo[a, 1]) ** 2
            if s2 > watch[0]:
                watch[0] = s2
        if 0.0 < criterion < resolve_gap and criterion <= watch[2]:
            watch[2] = criterion  # the deepest collision so far: the cascade is unresolved again
            watch[1] = math.nan
        _renew(x, x_lo, v, v_lo, clock, T, T_lo, best, best_lo, partner, k, l)
        if criterion > 0.0 and criterion < stop_gap:
            return st.COLLAPSED, done, worst
    return st.RUNNING, done, worst
