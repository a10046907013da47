"""Event-driven dynamics of three rough inelastic disks in free space (float64, numba).

Conventions (DESIGN.md section 2): unit radius and mass, contact at centre distance 2, scalar spins, "gap" =
centre distance - 2. The collision rule is :func:`collapsecli.kernels.collision.collide` (or
:func:`~collapsecli.kernels.collision.collide_smooth` when ``rotating`` is False: eta = 1, no spin arithmetic) and
the pair time is :func:`~collapsecli.kernels.collision.collision_time`; this module only schedules events.
The slow twin (same algorithm, float or mpmath) is :func:`collapsecli.core.three_body.advance_twin`.

Pairs are numbered by their spectator: pair ``k`` is the pair of the two disks other than ``k``, with the lower
index first (:data:`PAIR_I`, :data:`PAIR_J`): pair 0 = (1, 2), pair 1 = (0, 2), pair 2 = (0, 1). The disk
shared by two different pairs ``k1 != k2`` is ``3 - k1 - k2``.

Main entry point (callable from other numba code; no Python objects, no allocation per call)::

    status, n_collisions, time, last_pair, next_pair = advance(
        x, v, w, time, last_pair, a_n, a_t, b_w, rotating, gap_threshold, max_collisions, record)

Arguments
    x : float64 (3, 2)   centre positions (units of R); advanced in place to the time of the last event.
    v : float64 (3, 2)   velocities; changed in place by the collisions.
    w : float64 (3,)     spins (angular velocities about z); changed in place; untouched when ``rotating`` is False.
    time : float         clock at entry (units R / velocity unit); returned advanced by the elapsed time.
    last_pair : int      pair of the previous collision, or -1 at the start of a run. That pair is excluded from
                         the next search (two free disks that just collided recede and cannot meet again before
                         one of them hits the third disk), and ``last_pair >= 0`` means "immediately after a
                         collision" for the separation criterion. Pass back the returned value to continue.
    a_n, a_t, b_w : float  coefficients of the rule, from ``CollisionParams.coefficients()``.
    rotating : bool      False for eta = 1 (smooth disks): :func:`collide_smooth`, spins ignored.
    gap_threshold : float  separation criterion (McNamara & Young): right after a collision, if the gap of the pair
                         that collides next is below this value the run stops COLLAPSED. ``<= 0`` disables it.
    max_collisions : int   collision budget of this call; when it is used up the call returns RUNNING (the MC
                         caller, which calls once, reads RUNNING as "collision cap reached").
    record : float64 (K, NCOL)  row ``m`` receives collision ``m`` of this call while ``m < K``; pass an array of
                         shape (0, NCOL) to record nothing (fastest). Columns below.

Returns ``(status, n_collisions, time, last_pair, next_pair)``
    status : int         codes of :mod:`collapsecli.kernels.status`: RUNNING (budget used up), FLEW_APART (no pair
                         is on a collision course, so in free space no collision can ever happen again: exact for
                         three disks), COLLAPSED, PRECISION_LOST.
    n_collisions : int   collisions performed by this call.
    time : float         clock at the last collision (or at entry if none).
    last_pair : int      pair of the last collision (unchanged if none).
    next_pair : int      pair that would collide next (the one the separation criterion looked at), -1 if none.
                         On COLLAPSED the central disk is ``3 - last_pair - next_pair``; see
                         :func:`collapse_geometry` for it and the angle theta there.

PRECISION_LOST (DESIGN.md section 4): float64 resolves gaps down to ~2e-14 in centre-of-mass coordinates of
order 1 (a gap carries an absolute error ~1.5 eps S); below that the event sequence is garbage. The call stops with PRECISION_LOST, never a silent wrong sequence,
when (a) the pair that collides next overlaps by more than round-off, (b) right after a collision the gap of the
pair that collides next is below the resolution floor ``GAP_FLOOR_ULPS * eps * S`` (~2e-14; checked after the
separation criterion, so a threshold above the floor stops COLLAPSED first), (c) right after a collision the next
collision time is <= 0 (no progress), or (d) after moving the disks to the computed contact the colliding pair is
not in contact within round-off (the positions no longer represent the gap). "Round-off" for the contact excess
``|dx|^2 - 4`` is ``4 * CONTACT_ULPS * eps * S``; ``S = 2 + max |coordinate|`` of the two disks, eps = 2^-52.
On PRECISION_LOST, ``x, v, w`` hold the state at which the loss was found. Rows are written only for collisions
that passed the checks; their gaps carry the absolute error ~eps S (relative ~eps S / gap, up to ~5% at the floor).

Record columns (``COL_*``; one row per collision, values just *before* the collision unless noted)
    COL_TIME      clock at the collision
    COL_DT        time since the previous event (the previous collision, or the call's entry for row 0 of a run)
    COL_PAIR      pair index k (= the spectator disk)
    COL_I, COL_J  the colliding disks (i < j)
    COL_VN        V^c = u . n, normal relative contact velocity (< 0: approaching), n from i to j
    COL_UT        u . t, tangential relative contact velocity, t = z x n; |u x n| = |COL_UT| (independent of the
                  order of i and j)
    COL_CENTRAL   central disk c: the one of i, j nearer to the spectator k
    COL_SPECTATOR_GAP  d_i: gap between the spectator k and the central disk c at the collision
    COL_THETA     theta at the central disk (degrees): angle between -n(c->a) and n(c->b), a, b the other disks
    COL_NEXT_GAP  gap of the pair that collides next, measured right after this collision (the separation
                  criterion's number; also filled when the budget ends the call, since the search comes first);
                  NaN when no next collision was found (flew apart) or it overlapped (precision lost)

Units: lengths in R, velocities in any unit U, times in R/U, spins in U/R (the dynamics is scale-free in U).
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import (collide, collide_smooth, collision_time, contact_excess,
                                          gap_from_excess)
from collapsecli.kernels.jit import NO_REFCOUNT, kernel

#: Pair k = disks (PAIR_I[k], PAIR_J[k]): the two disks other than k, lower index first.
PAIR_I = (1, 0, 0)
PAIR_J = (2, 2, 1)

COL_TIME = 0
COL_DT = 1
COL_PAIR = 2
COL_I = 3
COL_J = 4
COL_VN = 5
COL_UT = 6
COL_CENTRAL = 7
COL_SPECTATOR_GAP = 8
COL_THETA = 9
COL_NEXT_GAP = 10
NCOL = 11
COLUMNS = ("time", "dt", "pair", "disk_i", "disk_j", "V_c", "u_t", "central", "spectator_gap", "theta_deg", "next_gap")

#: float64 unit round-off (2^-52).
EPS = 2.220446049250313e-16
#: Round-off allowance of the contact excess in ulps of the coordinate scale. Moving a disk by v*dt rounds each
#: coordinate to ~eps*S/2, the relative vector to ~eps*S, its length (the gap) to ~1.5 eps*S; the excess is ~4x the
#: gap. 8 ulps leaves a factor ~5 above that estimate, so ordinary runs never trip it (tests check this), while a
#: gap that positions cannot represent (~1e-15 and below) does.
CONTACT_ULPS = 8.0
#: Resolution floor of a gap in ulps of the coordinate scale: a computed gap carries an absolute error of ~1.5 eps*S,
#: so below 32 eps*S (~2e-14 for S ~ 1) its relative error exceeds ~5% and the collision sequence that follows is
#: no longer the physical one (the Fig. 2 ratios visibly drift there). This is DESIGN.md's "float64 follows a
#: collapse until gaps of about 1e-14".
GAP_FLOOR_ULPS = 32.0


@kernel
def pair_disks(k):
    """Disks ``(i, j)`` of pair ``k`` (the two disks other than k, i < j)."""
    if k == 0:
        return 1, 2
    if k == 1:
        return 0, 2
    return 0, 1


@kernel
def _scale(x, i, j):
    """Largest coordinate magnitude of disks i and j (sets the absolute round-off of their gap)."""
    return max(max(abs(x[i, 0]), abs(x[i, 1])), max(abs(x[j, 0]), abs(x[j, 1])))


@kernel
def contact_tolerance(x, i, j):
    """Round-off allowance of the contact excess ``|x_j - x_i|^2 - 4`` (see the module docstring)."""
    return 4.0 * CONTACT_ULPS * EPS * (2.0 + _scale(x, i, j))


@kernel
def gap_floor(x, i, j):
    """Smallest gap of disks i and j that float64 positions resolve to ~5% (see :data:`GAP_FLOOR_ULPS`)."""
    return GAP_FLOOR_ULPS * EPS * (2.0 + _scale(x, i, j))


@kernel
def pair_gap(x, i, j):
    """Surface gap between disks i and j (negative for an overlap)."""
    return gap_from_excess(contact_excess(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]))


@kernel
def angle_at(x, c):
    """theta at disk ``c`` in degrees: the angle between -n(c->a) and n(c->b) for the two other disks a, b.

    0 is the collinear chain a-c-b; cos(theta) = -n_a . n_b.
    """
    a = (c + 1) % 3
    b = (c + 2) % 3
    ax = x[a, 0] - x[c, 0]
    ay = x[a, 1] - x[c, 1]
    bx = x[b, 0] - x[c, 0]
    by = x[b, 1] - x[c, 1]
    cos_theta = -(ax * bx + ay * by) / (math.sqrt(ax * ax + ay * ay) * math.sqrt(bx * bx + by * by))
    cos_theta = min(1.0, max(-1.0, cos_theta))
    return math.degrees(math.acos(cos_theta))


@kernel
def collapse_geometry(x, last_pair, next_pair):
    """``(central, theta_deg)`` of a collapse: the disk shared by the last and the next colliding pair, and the
    angle theta there (:func:`angle_at`). ``(-1, nan)`` unless both pairs are valid and different.
    """
    if last_pair < 0 or next_pair < 0 or last_pair == next_pair:
        return -1, math.nan
    central = 3 - last_pair - next_pair
    return central, angle_at(x, central)


#: A pair whose discriminant, formed naively, is below ``-MISS_MARGIN * |dv|^2 (|c| + 8)`` certainly misses
#: (see :func:`_screened_time`). The naive form's absolute error is a few ulps of that scale (|b| <= |dx| |dv| and
#: |dx|^2 = c + 4), so 1e-12 leaves ~4500 ulps of room: no pair the engine would see hitting is ever filtered.
MISS_MARGIN = 1e-12


@kernel(inline="always")
def _screened_time(dx, dy, dvx, dvy):
    """The collision time of :func:`collapsecli.kernels.collision.collision_time`, or ``inf`` decided cheaply.

    A receding pair (b >= 0) and a pair that misses by far more than round-off (the naive discriminant
    b^2 - |dv|^2 (|dx|^2 - 4) below -MISS_MARGIN times its scale) get ``inf`` without the compensated forms;
    every other pair gets exactly ``collision_time``, so the result equals ``collision_time`` in every case
    (a screened-out pair has an exact discriminant < 0, which both of its computed forms resolve). About 60% of
    the approaching pairs of a fresh Monte Carlo trial miss, most of them by far."""
    b = dx * dvx + dy * dvy
    if b >= 0.0:
        return math.inf
    speed2 = dvx * dvx + dvy * dvy
    c = dx * dx + dy * dy - 4.0
    if b * b - speed2 * c < -MISS_MARGIN * speed2 * (abs(c) + 8.0):
        return math.inf
    return collision_time(dx, dy, dvx, dvy)


@kernel(**NO_REFCOUNT)
def _next_event(x, v, last_pair):
    """Earliest pair collision ``(pair, dt)`` excluding ``last_pair``; ``(-1, inf)`` if no pair is approaching."""
    best = math.inf
    best_pair = -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = pair_disks(k)
        t = _screened_time(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], v[j, 0] - v[i, 0], v[j, 1] - v[i, 1])
        if t < best:
            best = t
            best_pair = k
    return best_pair, best


@kernel(inline="always")
def _collide_pair(v, w, i, j, nx, ny, a_n, a_t, b_w, rotating):
    """Collide disks i and j in contact along the unit normal (nx, ny) from i to j: velocities (and spins when
    ``rotating``) changed in place. Returns ``(u_n, u_t)``, the relative contact velocity before the collision."""
    dvx = v[j, 0] - v[i, 0]
    dvy = v[j, 1] - v[i, 1]
    u_n = dvx * nx + dvy * ny
    u_t = -dvx * ny + dvy * nx
    if rotating:
        u_t -= w[i] + w[j]
        vix, viy, wi, vjx, vjy, wj = collide(v[i, 0], v[i, 1], w[i], v[j, 0], v[j, 1], w[j], nx, ny, a_n, a_t, b_w)
        w[i] = wi
        w[j] = wj
    else:
        vix, viy, vjx, vjy = collide_smooth(v[i, 0], v[i, 1], v[j, 0], v[j, 1], nx, ny, a_n)
    v[i, 0] = vix
    v[i, 1] = viy
    v[j, 0] = vjx
    v[j, 1] = vjy
    return u_n, u_t


@kernel(inline="always")
def _record_row(record, n, x, p, i, j, time, dt, u_n, u_t):
    """Write row ``n`` of the record for collision ``p`` (disks i, j) just done (columns in the module docstring;
    COL_NEXT_GAP stays NaN until the next search fills it)."""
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


@kernel
def advance(x, v, w, time, last_pair, a_n, a_t, b_w, rotating, gap_threshold, max_collisions, record):
    """Advance three disks event by event; see the module docstring for arguments, returns and record columns."""
    p, dt = _next_event(x, v, last_pair)
    return advance_from(x, v, w, time, last_pair, p, dt, a_n, a_t, b_w, rotating, gap_threshold, max_collisions,
                        record)


@kernel(**NO_REFCOUNT)
def advance_from(x, v, w, time, last_pair, p, dt, a_n, a_t, b_w, rotating, gap_threshold, max_collisions, record):
    """:func:`advance` with its first search already done by the caller: ``(p, dt)`` must be what
    ``_next_event(x, v, last_pair)`` returns for the state passed (the Monte Carlo loop finds it while screening
    a fresh trial and does not search twice)."""
    n_rec = record.shape[0]
    n = 0
    while True:
        if p < 0:
            return st.FLEW_APART, n, time, last_pair, -1
        i, j = pair_disks(p)
        c = contact_excess(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1])
        if c < 0.0 and c < -contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # overlap beyond round-off
        gap = gap_from_excess(c)
        if 0 < n <= n_rec:
            record[n - 1, COL_NEXT_GAP] = gap
        # gap_threshold <= 0 switches the criterion off, also for a round-off overlap (gap < 0): that case then
        # meets the resolution floor below (PRECISION_LOST), not a collapse nobody asked to detect.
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
        time += dt
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        c = contact_excess(dx, dy)
        if abs(c) > 4.0 * CONTACT_ULPS * EPS * 2.0 and abs(c) > contact_tolerance(x, i, j):
            return st.PRECISION_LOST, n, time, last_pair, p  # positions no longer represent the contact
        distance = math.sqrt(4.0 + c)
        u_n, u_t = _collide_pair(v, w, i, j, dx / distance, dy / distance, a_n, a_t, b_w, rotating)
        if n < n_rec:
            _record_row(record, n, x, p, i, j, time, dt, u_n, u_t)
        last_pair = p
        n += 1
        p, dt = _next_event(x, v, last_pair)


def empty_record():
    """A record array of shape (0, NCOL): record nothing (Python-side convenience)."""
    return np.zeros((0, NCOL))
