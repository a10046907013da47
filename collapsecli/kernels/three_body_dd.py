"""Event-driven dynamics of three rough inelastic disks in free space, in double-double arithmetic (numba).

The same algorithm as the float64 kernel :func:`collapsecli.kernels.three_body.advance` and the generic twin
:func:`collapsecli.core.three_body.advance_twin` (whose 50-digit mpmath run is this engine's oracle): the same pair
numbering, event search (the last pair excluded), separation criterion, collision rule (paper eq. 1 with the
coefficients a_n, a_t, b_w, as :func:`collapsecli.kernels.collision.collide` / ``collide_smooth``), the same
cancellation-free root ``t = c / (-b + sqrt(D))`` with the discriminant recomputed by Lagrange's identity near
grazes, the same status codes and record columns. Every quantity is a double-double (:mod:`~collapsecli.kernels.
double_double`: ~106 bits, ~32 digits, each operation within ~2^-104 relative). The contact excess ``|dx|^2 - 4``
and the graze discriminant ``4|dv|^2 - (dx x dv)^2``, which float64 must compensate, are plain double-double
expressions here: their round-off (a few 2^-104 of |dx|^2 ~ 4) is of the order of the round-off that the positions
themselves carry, so compensating them further would not resolve a smaller gap.

Conventions (DESIGN.md section 2): unit radius and mass, contact at centre distance 2, scalar spins, gap = centre
distance - 2; pair ``k`` = the two disks other than ``k`` (:data:`collapsecli.kernels.three_body.PAIR_I` / ``PAIR_J``).

Main entry point (callable from Python or other numba code; no allocation per call)::

    status, n_collisions, time, time_lo, last_pair, next_pair = advance_dd(
        x, x_lo, v, v_lo, w, w_lo, time, time_lo, last_pair, coefficients, rotating, gap_threshold,
        max_collisions, record, full_record=True)

Arguments (double-doubles are stored as two float64 arrays of the same shape, high words and low words;
a float64 input has low word 0; pairs must be normalized, |lo| <= ulp(hi)/2, as every kernel result is)
    x, x_lo : float64 (3, 2)  centre positions (units of R), high and low words; advanced in place to the time of
                         the last event.
    v, v_lo : float64 (3, 2)  velocities; changed in place by the collisions.
    w, w_lo : float64 (3,)    spins; changed in place; untouched when ``rotating`` is False.
    time, time_lo : float     clock at entry (double-double); returned advanced.
    last_pair : int      pair of the previous collision, or -1 at the start of a run (as in ``advance``).
    coefficients : float64 (3, 2)  rows a_n, a_t, b_w of ``CollisionParams.coefficients()``, columns (hi, lo)
                         (:func:`collapsecli.core.double_double.coefficients_dd`).
    rotating : bool      False for eta = 1: smooth collision, spins ignored.
    gap_threshold : float  separation criterion as in ``advance`` (a float64 gap; ``<= 0`` disables it).
    max_collisions : int   collision budget of this call (RUNNING when used up).
    record : float64 (K, NCOL)  as in ``advance`` (same columns ``COL_*`` of :mod:`collapsecli.kernels.three_body`);
                         the double-double values are written rounded to float64.
    full_record : bool   False: only the columns the verification reads (see :func:`advance_dd`).

Returns ``(status, n_collisions, time, time_lo, last_pair, next_pair)``: as ``advance``, with the clock as a pair.

PRECISION_LOST (DESIGN.md section 4), the same four checks as ``advance`` with double-double round-off:
(a) the next pair overlaps by more than the contact allowance ``4 * CONTACT_ULPS * DD_EPS * S``; (b) right after a
collision the next pair's gap is below the resolution floor ``GAP_FLOOR_ULPS * DD_EPS * S`` (~1e-29 for S ~ 3:
~3e-30 relative to the coordinate scale); (c) zero or negative progress; (d) after the move the colliding pair is
not in contact within the allowance. ``S = 2 + max |coordinate|`` of the pair, ``DD_EPS = 2^-104``. Derivation of
the two constants below, step by step as for the float64 ``CONTACT_ULPS`` / ``GAP_FLOOR_ULPS``.
"""

import math

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import GRAZE_FRACTION
from collapsecli.kernels.double_double import (DD_EPS, dd_add, dd_add_fp, dd_div, dd_lt, dd_mul, dd_mul_fp,
                                               dd_sqrt, dd_sub)
from collapsecli.kernels.jit import NO_REFCOUNT, kernel
from collapsecli.kernels.three_body import (COL_CENTRAL, COL_DT, COL_I, COL_J, COL_NEXT_GAP, COL_PAIR,
                                            COL_SPECTATOR_GAP, COL_THETA, COL_TIME, COL_UT, COL_VN, pair_disks)

#: Round-off allowance of the contact excess ``|dx|^2 - 4`` in units of DD_EPS * S (S = 2 + max |coordinate|).
#: Estimate: moving a disk by v dt rounds each coordinate to <= ADD_RTOL |x| + MUL_RTOL |v dt| ~ 0.75 DD_EPS S;
#: the relative vector adds <= 0.75 DD_EPS |dx|, so |dx| carries ~1.5 DD_EPS S and the excess (~4x the gap) ~6
#: DD_EPS S; the two double-double squares and the sum add <= 2 * 1.25 * 4 + 0.75 * 4 = 13 DD_EPS (|dx|^2 ~ 4,
#: S >= 2), together ~4 * 3.5 DD_EPS S. 16 leaves a factor ~4.5 above that (float64's 8 leaves ~5 above its
#: smaller estimate, its squares being exact), so ordinary runs never trip it (tests/test_three_body_dd.py holds
#: random scenes and Fig. 2 to the 50-digit run's statuses).
CONTACT_ULPS = 16.0
#: Resolution floor of a gap in units of DD_EPS * S: a computed gap carries an absolute error of ~3.5 DD_EPS S
#: (the excess error above divided by 4), so below 64 DD_EPS S its relative error exceeds ~5%, the criterion of
#: float64's GAP_FLOOR_ULPS. For S ~ 3 the floor is 64 * 2^-104 * 3 = 9.5e-30: a gap threshold of 1e-28 (DESIGN.md:
#: "double-double, gaps to ~1e-28") is one decade above it.
GAP_FLOOR_ULPS = 64.0


@kernel(inline="always")
def _scale(x, i, j):
    """Largest coordinate magnitude of disks i and j (high words suffice for an allowance)."""
    return max(max(abs(x[i, 0]), abs(x[i, 1])), max(abs(x[j, 0]), abs(x[j, 1])))


@kernel
def contact_tolerance(x, i, j):
    """Round-off allowance of the contact excess of disks i and j (see :data:`CONTACT_ULPS`)."""
    return 4.0 * CONTACT_ULPS * DD_EPS * (2.0 + _scale(x, i, j))


@kernel
def gap_floor(x, i, j):
    """Smallest gap of disks i and j that double-double positions resolve to ~5% (see :data:`GAP_FLOOR_ULPS`)."""
    return GAP_FLOOR_ULPS * DD_EPS * (2.0 + _scale(x, i, j))


@kernel(inline="always")
def _relative(a, a_lo, i, j):
    """``a_j - a_i`` for the 2-vectors of rows i and j: ``(dxh, dxl, dyh, dyl)``."""
    dxh, dxl = dd_sub(a[j, 0], a_lo[j, 0], a[i, 0], a_lo[i, 0])
    dyh, dyl = dd_sub(a[j, 1], a_lo[j, 1], a[i, 1], a_lo[i, 1])
    return dxh, dxl, dyh, dyl


@kernel(inline="always")
def _dot(ah, al, bh, bl, ch, cl, dh, dl):
    """``a c + b d`` for double-doubles a, b, c, d."""
    ph, pl = dd_mul(ah, al, ch, cl)
    qh, ql = dd_mul(bh, bl, dh, dl)
    return dd_add(ph, pl, qh, ql)


@kernel
def contact_excess(dxh, dxl, dyh, dyl):
    """``dx^2 + dy^2 - 4`` in double-double (see the module docstring for why no further compensation)."""
    sh, sl = _dot(dxh, dxl, dyh, dyl, dxh, dxl, dyh, dyl)
    return dd_add_fp(sh, sl, -4.0)


@kernel
def gap_from_excess(ch, cl):
    """Surface gap ``sqrt(4 + c) - 2 = c / (sqrt(4 + c) + 2)`` without cancellation."""
    th, tl = dd_add_fp(ch, cl, 4.0)
    rh, rl = dd_sqrt(th, tl)
    dh, dl = dd_add_fp(rh, rl, 2.0)
    return dd_div(ch, cl, dh, dl)


@kernel
def pair_gap(x, x_lo, i, j):
    """Surface gap between disks i and j (double-double; negative for an overlap)."""
    dxh, dxl, dyh, dyl = _relative(x, x_lo, i, j)
    ch, cl = contact_excess(dxh, dxl, dyh, dyl)
    return gap_from_excess(ch, cl)


@kernel
def angle_at(x, x_lo, c):
    """theta at disk ``c`` in degrees (as :func:`collapsecli.kernels.three_body.angle_at`): the cosine in
    double-double, the arc cosine of its float64 rounding (well conditioned away from 0 and 180 degrees)."""
    a = (c + 1) % 3
    b = (c + 2) % 3
    axh, axl, ayh, ayl = _relative(x, x_lo, c, a)
    bxh, bxl, byh, byl = _relative(x, x_lo, c, b)
    dh, dl = _dot(axh, axl, ayh, ayl, bxh, bxl, byh, byl)
    nah, nal = _dot(axh, axl, ayh, ayl, axh, axl, ayh, ayl)
    nbh, nbl = _dot(bxh, bxl, byh, byl, bxh, bxl, byh, byl)
    sah, sal = dd_sqrt(nah, nal)
    sbh, sbl = dd_sqrt(nbh, nbl)
    ph, pl = dd_mul(sah, sal, sbh, sbl)
    qh, ql = dd_div(dh, dl, ph, pl)
    cos_theta = -(qh + ql)
    cos_theta = min(1.0, max(-1.0, cos_theta))
    return math.degrees(math.acos(cos_theta))


@kernel
def graze_discriminant(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl):
    """``D = 4 |dv|^2 - (dx x dv)^2`` (Lagrange's identity), the discriminant without the cancellation of
    ``b^2 - |dv|^2 c`` near grazes and for distant pairs."""
    sh, sl = _dot(dvxh, dvxl, dvyh, dvyl, dvxh, dvxl, dvyh, dvyl)
    ph, pl = dd_mul(dxh, dxl, dvyh, dvyl)
    qh, ql = dd_mul(dyh, dyl, dvxh, dvxl)
    kh, kl = dd_sub(ph, pl, qh, ql)
    k2h, k2l = dd_mul(kh, kl, kh, kl)
    fh, fl = dd_mul_fp(sh, sl, 4.0)
    return dd_sub(fh, fl, k2h, k2l)


@kernel
def collision_time(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl):
    """Time until two disks touch (relative position and velocity j minus i), as a pair; ``(inf, 0)`` for no event.

    As :func:`collapsecli.kernels.collision.collision_time`: no event if ``b = dx.dv >= 0`` or ``D <= 0``; else
    ``c / (-b + sqrt(D))`` with ``D = b^2 - |dv|^2 c``, recomputed by :func:`graze_discriminant` when
    ``D < GRAZE_FRACTION b^2``. Negative for an approaching overlapping pair.
    """
    bh, bl = _dot(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl)
    if bh >= 0.0:  # the sign of a normalized pair is the sign of its high word
        return math.inf, 0.0
    ch, cl = contact_excess(dxh, dxl, dyh, dyl)
    b2h, b2l = dd_mul(bh, bl, bh, bl)
    sh, sl = _dot(dvxh, dvxl, dvyh, dvyl, dvxh, dvxl, dvyh, dvyl)
    sch, scl = dd_mul(sh, sl, ch, cl)
    Dh, Dl = dd_sub(b2h, b2l, sch, scl)
    if dd_lt(Dh, Dl, GRAZE_FRACTION * b2h, GRAZE_FRACTION * b2l):  # scaling by 1/16 is exact
        Dh, Dl = graze_discriminant(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl)
    if Dh <= 0.0:
        return math.inf, 0.0
    rh, rl = dd_sqrt(Dh, Dl)
    eh, el = dd_sub(rh, rl, bh, bl)
    return dd_div(ch, cl, eh, el)


@kernel(**NO_REFCOUNT)
def _next_event(x, x_lo, v, v_lo, last_pair):
    """Earliest pair collision ``(pair, dt_hi, dt_lo)`` excluding ``last_pair``; ``(-1, inf, 0)`` if none."""
    best_h = math.inf
    best_l = 0.0
    best_pair = -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = pair_disks(k)
        dxh, dxl, dyh, dyl = _relative(x, x_lo, i, j)
        dvxh, dvxl, dvyh, dvyl = _relative(v, v_lo, i, j)
        th, tl = collision_time(dxh, dxl, dyh, dyl, dvxh, dvxl, dvyh, dvyl)
        if dd_lt(th, tl, best_h, best_l):
            best_h = th
            best_l = tl
            best_pair = k
    return best_pair, best_h, best_l


@kernel
def collide(vix, vixl, viy, viyl, wi, wil, vjx, vjxl, vjy, vjyl, wj, wjl, nx, nxl, ny, nyl, coefficients):
    """:func:`collapsecli.kernels.collision.collide` in double-double, the same expression tree: returns
    ``(vix', viy', wi', vjx', vjy', wj')`` as six pairs (12 floats, high word first)."""
    a_nh, a_nl = coefficients[0, 0], coefficients[0, 1]
    a_th, a_tl = coefficients[1, 0], coefficients[1, 1]
    b_wh, b_wl = coefficients[2, 0], coefficients[2, 1]
    txh, txl = -ny, -nyl
    tyh, tyl = nx, nxl
    ssh, ssl = dd_add(wi, wil, wj, wjl)
    # u = v_j - v_i - (w_i + w_j) t
    ax, axl = dd_sub(vjx, vjxl, vix, vixl)
    bx, bxl = dd_mul(ssh, ssl, txh, txl)
    uxh, uxl = dd_sub(ax, axl, bx, bxl)
    ay, ayl = dd_sub(vjy, vjyl, viy, viyl)
    by, byl = dd_mul(ssh, ssl, tyh, tyl)
    uyh, uyl = dd_sub(ay, ayl, by, byl)
    unh, unl = _dot(ax, axl, ay, ayl, nx, nxl, ny, nyl)  # u_n from the velocities alone, never through u
    uth, utl = _dot(uxh, uxl, uyh, uyl, txh, txl, tyh, tyl)
    pnh, pnl = dd_mul(a_nh, a_nl, unh, unl)
    pnh, pnl = -pnh, -pnl
    pth, ptl = dd_mul(a_th, a_tl, uth, utl)
    pth, ptl = -pth, -ptl
    pxh, pxl = _dot(pnh, pnl, pth, ptl, nx, nxl, txh, txl)
    pyh, pyl = _dot(pnh, pnl, pth, ptl, ny, nyl, tyh, tyl)
    dwh, dwl = dd_mul(b_wh, b_wl, uth, utl)
    r0, r1 = dd_sub(vix, vixl, pxh, pxl)
    r2, r3 = dd_sub(viy, viyl, pyh, pyl)
    r4, r5 = dd_add(wi, wil, dwh, dwl)
    r6, r7 = dd_add(vjx, vjxl, pxh, pxl)
    r8, r9 = dd_add(vjy, vjyl, pyh, pyl)
    r10, r11 = dd_add(wj, wjl, dwh, dwl)
    return r0, r1, r2, r3, r4, r5, r6, r7, r8, r9, r10, r11


@kernel
def collide_smooth(vix, vixl, viy, viyl, vjx, vjxl, vjy, vjyl, nx, nxl, ny, nyl, a_nh, a_nl):
    """:func:`collapsecli.kernels.collision.collide_smooth` in double-double: ``(vix', viy', vjx', vjy')`` as
    four pairs."""
    ax, axl = dd_sub(vjx, vjxl, vix, vixl)
    ay, ayl = dd_sub(vjy, vjyl, viy, viyl)
    unh, unl = _dot(ax, axl, ay, ayl, nx, nxl, ny, nyl)
    pnh, pnl = dd_mul(a_nh, a_nl, unh, unl)
    pnh, pnl = -pnh, -pnl
    pxh, pxl = dd_mul(pnh, pnl, nx, nxl)
    pyh, pyl = dd_mul(pnh, pnl, ny, nyl)
    r0, r1 = dd_sub(vix, vixl, pxh, pxl)
    r2, r3 = dd_sub(viy, viyl, pyh, pyl)
    r4, r5 = dd_add(vjx, vjxl, pxh, pxl)
    r6, r7 = dd_add(vjy, vjyl, pyh, pyl)
    return r0, r1, r2, r3, r4, r5, r6, r7


@kernel(**NO_REFCOUNT)
def advance_dd(x, x_lo, v, v_lo, w, w_lo, time, time_lo, last_pair, coefficients, rotating, gap_threshold,
               max_collisions, record, full_record=True):
    """Advance three disks event by event in double-double; see the module docstring for the contract.

    ``full_record`` False fills only the record columns the verification reads (COL_PAIR, COL_I, COL_J,
    COL_CENTRAL, COL_NEXT_GAP; the others stay as they were): the angle and the spectator gap in double-double cost
    about a third of a collision."""
    n_rec = record.shape[0]
    n = 0
    while True:
        p, dth, dtl = _next_event(x, x_lo, v, v_lo, last_pair)
        if p < 0:
            return st.FLEW_APART, n, time, time_lo, last_pair, -1
        i, j = pair_disks(p)
        dxh, dxl, dyh, dyl = _relative(x, x_lo, i, j)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl)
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
            dth = 0.0  # a run may start with an approaching pair in contact (within round-off)
            dtl = 0.0
        if n >= max_collisions:
            return st.RUNNING, n, time, time_lo, last_pair, p
        for k in range(3):
            for d in range(2):
                sh, sl = dd_mul(v[k, d], v_lo[k, d], dth, dtl)
                xh, xl = dd_add(x[k, d], x_lo[k, d], sh, sl)
                x[k, d] = xh
                x_lo[k, d] = xl
        time, time_lo = dd_add(time, time_lo, dth, dtl)
        dxh, dxl, dyh, dyl = _relative(x, x_lo, i, j)
        ch, cl = contact_excess(dxh, dxl, dyh, dyl)
        if abs(ch) > 4.0 * CONTACT_ULPS * DD_EPS * 2.0 and abs(ch) > contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, time_lo, last_pair, p  # positions no longer represent the contact
        qh, ql = dd_add_fp(ch, cl, 4.0)
        rh, rl = dd_sqrt(qh, ql)
        nxh, nxl = dd_div(dxh, dxl, rh, rl)
        nyh, nyl = dd_div(dyh, dyl, rh, rl)
        dvxh, dvxl, dvyh, dvyl = _relative(v, v_lo, i, j)
        unh, unl = _dot(dvxh, dvxl, dvyh, dvyl, nxh, nxl, nyh, nyl)
        uth, utl = _dot(-dvxh, -dvxl, dvyh, dvyl, nyh, nyl, nxh, nxl)
        if rotating:
            ssh, ssl = dd_add(w[i], w_lo[i], w[j], w_lo[j])
            uth, utl = dd_sub(uth, utl, ssh, ssl)
            (v[i, 0], v_lo[i, 0], v[i, 1], v_lo[i, 1], w[i], w_lo[i],
             v[j, 0], v_lo[j, 0], v[j, 1], v_lo[j, 1], w[j], w_lo[j]) = collide(
                v[i, 0], v_lo[i, 0], v[i, 1], v_lo[i, 1], w[i], w_lo[i],
                v[j, 0], v_lo[j, 0], v[j, 1], v_lo[j, 1], w[j], w_lo[j], nxh, nxl, nyh, nyl, coefficients)
        else:
            (v[i, 0], v_lo[i, 0], v[i, 1], v_lo[i, 1], v[j, 0], v_lo[j, 0], v[j, 1], v_lo[j, 1]) = collide_smooth(
                v[i, 0], v_lo[i, 0], v[i, 1], v_lo[i, 1], v[j, 0], v_lo[j, 0], v[j, 1], v_lo[j, 1],
                nxh, nxl, nyh, nyl, coefficients[0, 0], coefficients[0, 1])
        if n < n_rec:
            g1h, g1l = pair_gap(x, x_lo, p, i)
            g2h, g2l = pair_gap(x, x_lo, p, j)
            central = i if not dd_lt(g2h, g2l, g1h, g1l) else j
            record[n, COL_PAIR] = p
            record[n, COL_I] = i
            record[n, COL_J] = j
            record[n, COL_CENTRAL] = central
            record[n, COL_NEXT_GAP] = math.nan
            if full_record:
                record[n, COL_TIME] = time + time_lo
                record[n, COL_DT] = dth + dtl
                record[n, COL_VN] = unh + unl
                record[n, COL_UT] = uth + utl
                record[n, COL_SPECTATOR_GAP] = (g1h + g1l) if central == i else (g2h + g2l)  # the central's gap
                record[n, COL_THETA] = angle_at(x, x_lo, central)
        last_pair = p
        n += 1
