"""Event-driven many-body engine for rough inelastic spheres in a periodic cube (float64, numba).

The 3D twin of :mod:`collapsecli.kernels.many_body` (DESIGN.md section 6, 3D): spheres of unit radius and mass,
moment ``q m R^2``, vector spins, contact at centre distance 2. The cube of side ``L`` is periodic (minimum image)
and divided into ``M^3`` cubic cells of side ``s = L / M > 2``, ``M >= 3``; a sphere can only touch spheres of its
own and the 26 surrounding cells.

State layout (arrays owned by :class:`collapsecli.core.many_body3d.Engine3D`):

- ``P`` float64 ``(N, 10)``: :data:`P_XL`, :data:`P_YL`, :data:`P_ZL` (cell-local position at the sphere's own
  time), :data:`P_VX`, :data:`P_VY`, :data:`P_VZ` (velocity), :data:`P_TP` (own time), :data:`P_CT` (time of the
  best collision prediction), :data:`P_XT` (next cell crossing), :data:`P_KEY` (next event time);
- ``Q`` int64 ``(N, 10)``: :data:`Q_CX`, :data:`Q_CY`, :data:`Q_CZ` (cell indices), :data:`Q_NCOLL` (collision
  counter), :data:`Q_CP` (predicted partner), :data:`Q_CC` (the partner's counter at prediction), :data:`Q_XD`
  (crossing direction 0 +x, 1 -x, 2 +y, 3 -y, 4 +z, 5 -z), :data:`Q_NXT`, :data:`Q_PRV` (cell list links, at the
  2D engine's columns);
- ``w`` float64 ``(N, 3)`` spins, or ``(0, 3)`` for smooth spheres (eta = 1): the main loop is compiled without
  any spin code then (:data:`RUN_CHUNK3D`, chosen at compile time);
- ``tlast``, ``lastp``, ``head`` (first sphere of cell ``cx + M cy + M^2 cz``), the calendar event queue of
  :mod:`collapsecli.kernels.event_queue` (the 2D engine's own code, imported: one strict total order of events) and
  the collision ring buffers; ``counters``, ``clock`` as in 2D (indices below, shared with 2D where they mean the
  same) plus :data:`C_COM_FIXES`.

Numerics: those of the 2D engine, each in three components - cell-local positions (round-off ulp(s) whatever the
box), delayed updates, the scheduled re-origin and the resolution guard (:data:`RESOLUTION_GUARD`, derivation in
the 2D module), exact power-of-two rescaling, the contact tolerance, the zero-progress and the partner-overlap
checks, the runaway guard's windows and the TC model. The pair rule is :func:`collide3d` (u_n from the velocities
alone: the first 3D trap of DESIGN.md section 6) and the pair time :func:`collision_time3d`.

Centre-of-mass drift guard (the second 3D trap): momentum is conserved by each collision only to round-off, and in
a long cooling run the rounding residual of the total momentum does not decay with the thermal speed, so after
tens of decades the whole box would drift. At every re-origin (where every sphere is advanced to now anyway) the
mean velocity ``V`` is compared with the rms speed; if ``|V| > COM_GUARD v_rms`` it is subtracted from every
velocity and every prediction is made afresh (crossing times depend on the frame); ``counters[C_COM_FIXES]``
counts the firings. Exact arithmetic keeps ``V = 0``, so the guard never fires there.

Slow, obviously correct twin: :func:`collapsecli.core.many_body3d.twin.brute_force_run3d` (O(N^2) event search).
"""

import math
import types

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import gap_from_excess
from collapsecli.kernels.collision3d import collide3d, collide3d_smooth, collision_time3d, contact_excess3d
from collapsecli.kernels.event_queue import (QUEUE_CALENDAR, calendar_after_front, calendar_front,  # noqa: F401
                                            calendar_parts, calendar_rekey, queue_groups, queue_load, queue_shift,
                                            queue_with)
from collapsecli.kernels.jit import NO_REFCOUNT, kernel
from collapsecli.kernels.many_body_cells import link_disk, prefetch, unlink_disk  # (cell-list links at the 2D columns)
from collapsecli.kernels.many_body import (C_COLLISIONS, C_CROSSINGS, C_EVENTS, C_HAS_PREV, C_INVALID,  # noqa: F401
                                           C_PRECISION_WHY, C_REORIGINS, C_RESCALES, C_TC_ELASTIC, C_TRIGGER_I,
                                           C_TRIGGER_J, C_WINDOW_START, C_ZERO_STEPS, CONTACT_TOLERANCE, F_NOW,
                                           F_ORIGIN, F_PREV, F_REORIGIN_AT, F_SCALE, F_TRIGGER_GAP, F_VREF,
                                           F_WORST_CONTACT, MAX_ZERO_STEPS, N_CLOCK, NO_DISK, REORIGIN_DISTANCE,
                                           RESCALE_BELOW, RESOLUTION_GUARD, WHY_CONTACT, WHY_NONFINITE, WHY_OVERLAP,
                                           WHY_ZERO_PROGRESS, image_offset, unresolved, wrap_cell)

P_XL, P_YL, P_ZL, P_VX, P_VY, P_VZ, P_TP, P_CT, P_XT, P_KEY = range(10)
P_COLUMNS = 10
#: Q's columns are the 2D engine's (cell-list links at the same places, so its ``link_disk``/``unlink_disk`` serve both)
#: plus the z cell index; :data:`Q_CELL` lists the three cell-index columns by axis.
Q_CX, Q_CY, Q_NCOLL, Q_CP, Q_CC, Q_XD, Q_NXT, Q_PRV, Q_CZ = range(9)
Q_COLUMNS = 10
Q_CELL = (Q_CX, Q_CY, Q_CZ)

#: Centre-of-mass drift guard fires at ``|V| > COM_GUARD v_rms``. Each collision conserves momentum to about one
#: ulp of the speeds (1.1e-16 v), and the residual of a run adds up like a random walk, so a drift of 1e-10 v_rms
#: is ~10^6 roundings of the current thermal speed: reached only after the gas has cooled by many decades below
#: the speeds at which the residual was made. It is still 10 decades below any effect on the dynamics (a box
#: drift of 1e-10 v_rms moves no collision), so the guard changes nothing while it is quiet.
COM_GUARD = 1e-10
#: Counter of centre-of-mass drift removals (the 2D counters occupy 0 .. 12).
C_COM_FIXES = 13
N_COUNTERS = 14
#: 3D placement: capacity of a placement cell (side >= 2: at most a few non-overlapping centres; 16 is safe).
PLACEMENT_CELL_CAPACITY = 16


# ------------------------------------------------------------------------------------------------- cell lists --
@kernel(inline="always")
def _cell(m, cx, cy, cz):
    return cx + m * (cy + m * cz)


@kernel(inline="always")
def _advance(P, i, now):
    """Move sphere i along its straight flight to engine time ``now``."""
    dt = now - P[i, P_TP]
    P[i, P_XL] += P[i, P_VX] * dt
    P[i, P_YL] += P[i, P_VY] * dt
    P[i, P_ZL] += P[i, P_VZ] * dt
    P[i, P_TP] = now


@kernel(inline="always")
def prefetch_cells(head, m, cx, cy, cz):
    """Ask for the cell heads of the 3 x 3 x 3 block around cell (cx, cy, cz): 9 rows of 3 neighbouring cells, the
    two ends of each (a hint that changes no value: the misses of a large box then overlap)."""
    left = cx - 1 if cx > 0 else m - 1
    right = cx + 1 if cx + 1 < m else 0
    for c in range(-1, 2):
        gz = wrap_cell(cz + c, m)
        for b in range(-1, 2):
            gy = wrap_cell(cy + b, m)
            prefetch(head, _cell(m, left, gy, gz))
            prefetch(head, _cell(m, right, gy, gz))


# ---------------------------------------------------------------------------------------------------- predict --
#: Cells per side from which :func:`prefetch_block` runs: 32^3 cell heads are 256 KiB (a quarter of a 1 MiB L2),
#: below that the spheres' rows stay cached (N = 4096 at nu = 0.2 has 22^3 cells) and the hints only cost time.
PREFETCH_MIN_SIDE = 32


@kernel(inline="always")
def prefetch_block(m, cx, cy, cz, P, Q, head):
    """Ask for the rows of the first sphere of each of the 27 cells around (cx, cy, cz) (its P row, both cache
    lines, and its cell-list link) before the scan walks them: the scan's misses then overlap instead of following
    one another. A hint only: no value changes."""
    for c in range(-1, 2):
        gz = wrap_cell(cz + c, m)
        for b in range(-1, 2):
            gy = wrap_cell(cy + b, m)
            for a in range(-1, 2):
                k = head[_cell(m, wrap_cell(cx + a, m), gy, gz)]
                if k >= 0:
                    prefetch(P, P_COLUMNS * k)
                    prefetch(P, P_COLUMNS * k + P_TP)
                    prefetch(Q, Q_COLUMNS * k + Q_NXT)


@kernel(inline="always")
def _axis_crossing(xl, v, s):
    """Time to leave ``[0, s)`` along one axis (``inf`` at rest) and whether the exit is downwards (1) or up (0)."""
    if v > 0.0:
        return max((s - xl) / v, 0.0), 0  # a sphere a round-off outside its cell crosses at once
    if v < 0.0:
        return max(-xl / v, 0.0), 1
    return math.inf, 0


@kernel(inline="always")
def _crossing(i, now, P, Q, s):
    """Next cell crossing of sphere i (advanced to ``now``) into ``P[i, P_XT]`` and ``Q[i, Q_XD]``."""
    best, d = _axis_crossing(P[i, P_XL], P[i, P_VX], s)
    ty, dy = _axis_crossing(P[i, P_YL], P[i, P_VY], s)
    if ty < best:
        best = ty
        d = 2 + dy
    tz, dz = _axis_crossing(P[i, P_ZL], P[i, P_VZ], s)
    if tz < best:
        best = tz
        d = 4 + dz
    P[i, P_XT] = now + best
    Q[i, Q_XD] = d


#: Cheap miss test of :func:`_surely_missing`: relative margin on the naive discriminant (2^-44 = 256 eps).
MISS_MARGIN = 2.0 ** -44


@kernel(inline="always")
def _surely_missing(b, r2, v2):
    """True if an approaching pair (``b = dx.dv < 0``, ``r2 = |dx|^2``, ``v2 = |dv|^2``, all naive float64) surely
    misses: the naive discriminant ``D = b^2 - v2 (r2 - 4)`` is below ``-MISS_MARGIN v2 (r2 + 4)``.

    Most approaching pairs of the 27 cells miss, and :func:`collision_time3d` judges every miss with its compensated
    discriminant (a miss is below ``GRAZE_FRACTION b^2``). Rounding of ``b`` (3 terms, |b| <= sqrt(r2 v2)), ``r2``,
    ``v2`` and the products leaves the naive D within ~16 eps v2 (r2 + 4) of the exact one, so a naive D below
    -256 eps v2 (r2 + 4) means an exact D < 0, whose compensated value is negative too: :func:`collision_time3d`
    would return inf. Skipping those pairs changes no prediction (the O(N^2) twin, which has no such test, checks
    it). A non-finite D compares False: such pairs go to :func:`collision_time3d` as before.
    """
    return b * b - v2 * (r2 - 4.0) < -MISS_MARGIN * (v2 * (r2 + 4.0))


@kernel(inline="always")
def _scan_cell(i, c, ox, oy, oz, now, xi, yi, zi, vxi, vyi, vzi, P, head, Q, best, partner):
    """Earliest collision of sphere i (at ``xi, yi, zi`` at ``now``) with the spheres of cell ``c`` (offset o)."""
    k = head[c]
    while k >= 0:
        if k != i:
            dtk = now - P[k, P_TP]
            dx = (P[k, P_XL] + P[k, P_VX] * dtk - xi) + ox
            dy = (P[k, P_YL] + P[k, P_VY] * dtk - yi) + oy
            dz = (P[k, P_ZL] + P[k, P_VZ] * dtk - zi) + oz
            dvx = P[k, P_VX] - vxi
            dvy = P[k, P_VY] - vyi
            dvz = P[k, P_VZ] - vzi
            b = dx * dvx + dy * dvy + dz * dvz
            if b < 0.0 and not _surely_missing(b, dx * dx + dy * dy + dz * dz, dvx * dvx + dvy * dvy + dvz * dvz):
                t = collision_time3d(dx, dy, dz, dvx, dvy, dvz)
                if t < best:
                    best = t
                    partner = k
        k = Q[k, Q_NXT]
    return best, partner


@kernel(inline="always")
def predict_events(i, full, direction, now, m, s, P, Q, head):
    """Next events of sphere i (advanced to ``now``): best collision prediction and next crossing; sets P_KEY.

    ``full``: over its 27 cells. Otherwise i has just crossed into a new cell in ``direction``: only the 9 newly
    adjacent cells (the face of the new 3 x 3 x 3 block ahead) are scanned, the kept prediction being the earliest
    over the old block (if it was invalidated meanwhile it pops early and is recomputed in full), as in 2D.
    """
    xi = P[i, P_XL]
    yi = P[i, P_YL]
    zi = P[i, P_ZL]
    vxi = P[i, P_VX]
    vyi = P[i, P_VY]
    vzi = P[i, P_VZ]
    cx = Q[i, Q_CX]
    cy = Q[i, Q_CY]
    cz = Q[i, Q_CZ]
    partner = NO_DISK
    if full:
        best = math.inf
        for c in range(-1, 2):
            gz = wrap_cell(cz + c, m)
            for b in range(-1, 2):
                gy = wrap_cell(cy + b, m)
                for a in range(-1, 2):
                    gx = wrap_cell(cx + a, m)
                    best, partner = _scan_cell(i, _cell(m, gx, gy, gz), a * s, b * s, c * s, now, xi, yi, zi, vxi,
                                               vyi, vzi, P, head, Q, best, partner)
    else:
        best = P[i, P_CT] - now
        axis = direction >> 1
        ahead = 1 if (direction & 1) == 0 else -1
        for p in range(-1, 2):
            for q in range(-1, 2):
                if axis == 0:
                    a, b, c = ahead, p, q
                elif axis == 1:
                    a, b, c = p, ahead, q
                else:
                    a, b, c = p, q, ahead
                gx = wrap_cell(cx + a, m)
                gy = wrap_cell(cy + b, m)
                gz = wrap_cell(cz + c, m)
                best, partner = _scan_cell(i, _cell(m, gx, gy, gz), a * s, b * s, c * s, now, xi, yi, zi, vxi, vyi,
                                           vzi, P, head, Q, best, partner)
    if partner >= 0:
        if best < 0.0:
            best = 0.0  # approaching and overlapping by round-off: collide now (the contact check judges it)
        P[i, P_CT] = now + best
        Q[i, Q_CP] = partner
        Q[i, Q_CC] = Q[partner, Q_NCOLL]
    elif full:
        P[i, P_CT] = math.inf
        Q[i, Q_CP] = -1
    _crossing(i, now, P, Q, s)
    P[i, P_KEY] = min(P[i, P_CT], P[i, P_XT])


@kernel
def predict_all(now, m, s, P, Q, head, queue):
    """Predict every sphere's events afresh over its 27 cells (advanced to ``now``) and reload the queue."""
    for i in range(P.shape[0]):
        predict_events(i, True, 0, now, m, s, P, Q, head)
    queue_load(queue, P[:, P_KEY])


# ------------------------------------------------------------------------------------------------- set-up ------
@kernel
def place_in_cells(x, y, z, m, s, P, Q, head):
    """Cell indices, cell-local positions (own time 0) and cell lists of spheres at global positions."""
    for c in range(head.shape[0]):
        head[c] = -1
    for i in range(x.shape[0]):
        gx = min(max(int(math.floor(x[i] / s)), 0), m - 1)
        gy = min(max(int(math.floor(y[i] / s)), 0), m - 1)
        gz = min(max(int(math.floor(z[i] / s)), 0), m - 1)
        Q[i, Q_CX] = gx
        Q[i, Q_CY] = gy
        Q[i, Q_CZ] = gz
        P[i, P_XL] = x[i] - gx * s
        P[i, P_YL] = y[i] - gy * s
        P[i, P_ZL] = z[i] - gz * s
        P[i, P_TP] = 0.0
        link_disk(head, Q, _cell(m, gx, gy, gz), i)


@kernel
def build(x, y, z, m, s, P, Q, head, queue):
    """Put spheres at global positions into cells, predict every event, fill the queue."""
    place_in_cells(x, y, z, m, s, P, Q, head)
    predict_all(0.0, m, s, P, Q, head, queue)


@kernel
def global_positions(now, s, P, Q, out):
    """Box coordinates of all spheres at engine time ``now`` into ``out`` (N, 3) (not wrapped)."""
    for i in range(P.shape[0]):
        dt = now - P[i, P_TP]
        out[i, 0] = Q[i, Q_CX] * s + (P[i, P_XL] + P[i, P_VX] * dt)
        out[i, 1] = Q[i, Q_CY] * s + (P[i, P_YL] + P[i, P_VY] * dt)
        out[i, 2] = Q[i, Q_CZ] * s + (P[i, P_ZL] + P[i, P_VZ] * dt)


@kernel
def min_gap(now, m, s, P, Q, head):
    """Smallest surface gap between any two spheres at engine time ``now`` (negative: overlap); O(N) via cells."""
    best = math.inf
    for i in range(P.shape[0]):
        dti = now - P[i, P_TP]
        xi = P[i, P_XL] + P[i, P_VX] * dti
        yi = P[i, P_YL] + P[i, P_VY] * dti
        zi = P[i, P_ZL] + P[i, P_VZ] * dti
        for c in range(-1, 2):
            gz = wrap_cell(Q[i, Q_CZ] + c, m)
            for b in range(-1, 2):
                gy = wrap_cell(Q[i, Q_CY] + b, m)
                for a in range(-1, 2):
                    gx = wrap_cell(Q[i, Q_CX] + a, m)
                    k = head[_cell(m, gx, gy, gz)]
                    while k >= 0:
                        if k > i:
                            dtk = now - P[k, P_TP]
                            dx = (P[k, P_XL] + P[k, P_VX] * dtk - xi) + a * s
                            dy = (P[k, P_YL] + P[k, P_VY] * dtk - yi) + b * s
                            dz = (P[k, P_ZL] + P[k, P_VZ] * dtk - zi) + c * s
                            g = gap_from_excess(contact_excess3d(dx, dy, dz))
                            if g < best:
                                best = g
                        k = Q[k, Q_NXT]
    return best


@kernel
def resting_min_gap(x, y, z, m, s):
    """Smallest surface gap of spheres at global positions, in the engine's own cell-local arithmetic."""
    n = x.shape[0]
    P = np.zeros((n, P_COLUMNS))
    Q = np.zeros((n, Q_COLUMNS), dtype=np.int64)
    head = np.empty(m * m * m, dtype=np.int64)
    place_in_cells(x, y, z, m, s, P, Q, head)
    return min_gap(0.0, m, s, P, Q, head)


@kernel
def place_random(pos, placed, cells, fill, box, m, s, rand):
    """Random sequential addition of spheres into a periodic cube of side ``box`` (cells of side ``s >= 2``).

    Tries the candidate centres ``rand[3k:3k+3] * box`` in turn and keeps those that overlap no sphere placed so
    far (centre distance >= 2, minimum image); ``cells``/``fill`` are the placement cell lists (capacity
    :data:`PLACEMENT_CELL_CAPACITY`) carried between calls. Returns the new number of placed spheres.
    """
    n = pos.shape[0]
    cap = PLACEMENT_CELL_CAPACITY
    for attempt in range(rand.shape[0] // 3):
        if placed >= n:
            break
        px = rand[3 * attempt] * box
        py = rand[3 * attempt + 1] * box
        pz = rand[3 * attempt + 2] * box
        gx = min(int(px / s), m - 1)
        gy = min(int(py / s), m - 1)
        gz = min(int(pz / s), m - 1)
        ok = True
        for c in range(-1, 2):
            for b in range(-1, 2):
                for a in range(-1, 2):
                    cell = _cell(m, (gx + a) % m, (gy + b) % m, (gz + c) % m)
                    for q in range(fill[cell]):
                        k = cells[cell * cap + q]
                        dx = pos[k, 0] - px
                        dy = pos[k, 1] - py
                        dz = pos[k, 2] - pz
                        dx -= box * math.floor(dx / box + 0.5)
                        dy -= box * math.floor(dy / box + 0.5)
                        dz -= box * math.floor(dz / box + 0.5)
                        if dx * dx + dy * dy + dz * dz < 4.0:
                            ok = False
        cell = _cell(m, gx, gy, gz)
        if ok and fill[cell] < cap:
            pos[placed, 0] = px
            pos[placed, 1] = py
            pos[placed, 2] = pz
            cells[cell * cap + fill[cell]] = placed
            fill[cell] += 1
            placed += 1
    return placed


# --------------------------------------------------------------------------------------------- re-origin ------
@kernel
def partner_overlap(now, m, s, P, Q, lastp):
    """Smallest surface gap of each sphere with its last partner at engine time ``now`` (the 2D check)."""
    best = math.inf
    for i in range(P.shape[0]):
        j = lastp[i]
        if j < 0:
            continue
        ox = image_offset(Q[j, Q_CX] - Q[i, Q_CX], m)
        oy = image_offset(Q[j, Q_CY] - Q[i, Q_CY], m)
        oz = image_offset(Q[j, Q_CZ] - Q[i, Q_CZ], m)
        if abs(ox) > 1 or abs(oy) > 1 or abs(oz) > 1:
            continue
        dti = now - P[i, P_TP]
        dtj = now - P[j, P_TP]
        dx = (P[j, P_XL] + P[j, P_VX] * dtj) - (P[i, P_XL] + P[i, P_VX] * dti) + ox * s
        dy = (P[j, P_YL] + P[j, P_VY] * dtj) - (P[i, P_YL] + P[i, P_VY] * dti) + oy * s
        dz = (P[j, P_ZL] + P[j, P_VZ] * dtj) - (P[i, P_ZL] + P[i, P_VZ] * dti) + oz * s
        g = gap_from_excess(contact_excess3d(dx, dy, dz))
        if g < best:
            best = g
    return best


@kernel
def reorigin(clock, counters, m, s, P, Q, head, w, tlast, queue):
    """Move the time origin to now (advance every sphere, shift every pending time), maybe rescale the speeds by a
    power of two, and apply the centre-of-mass drift guard (:data:`COM_GUARD`)."""
    now = clock[F_NOW]
    n = P.shape[0]
    v2 = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for i in range(n):
        _advance(P, i, now)
        P[i, P_TP] = 0.0
        P[i, P_CT] -= now
        P[i, P_XT] -= now
        P[i, P_KEY] -= now
        tlast[i] -= now
        v2 += P[i, P_VX] * P[i, P_VX] + P[i, P_VY] * P[i, P_VY] + P[i, P_VZ] * P[i, P_VZ]
        sx += P[i, P_VX]
        sy += P[i, P_VY]
        sz += P[i, P_VZ]
    clock[F_PREV] -= now
    clock[F_ORIGIN] += now * clock[F_SCALE]
    clock[F_NOW] = 0.0
    counters[C_REORIGINS] += 1
    v_rms = math.sqrt(v2 / max(n, 1))
    vref = clock[F_VREF]
    f = 1.0
    if vref > 0.0 and v_rms > 0.0 and v_rms * RESCALE_BELOW < vref:
        f = 2.0 ** int(math.floor(math.log2(vref / v_rms)))  # exact
        for i in range(n):
            P[i, P_VX] *= f
            P[i, P_VY] *= f
            P[i, P_VZ] *= f
            P[i, P_CT] /= f
            P[i, P_XT] /= f
            P[i, P_KEY] /= f
            tlast[i] /= f
        for i in range(w.shape[0]):
            w[i, 0] *= f
            w[i, 1] *= f
            w[i, 2] *= f
        clock[F_PREV] /= f
        clock[F_SCALE] *= f
        counters[C_RESCALES] += 1
        v_rms *= f
        sx *= f
        sy *= f
        sz *= f
    queue_shift(queue, now, f)
    drift = math.sqrt(sx * sx + sy * sy + sz * sz) / max(n, 1)
    if v_rms > 0.0 and drift > COM_GUARD * v_rms:
        # remove the centre-of-mass velocity; crossing times depend on the frame: predict everything afresh
        vx = sx / n
        vy = sy / n
        vz = sz / n
        for i in range(n):
            P[i, P_VX] -= vx
            P[i, P_VY] -= vy
            P[i, P_VZ] -= vz
        counters[C_COM_FIXES] += 1
        predict_all(0.0, m, s, P, Q, head, queue)
    if v_rms > 0.0:
        clock[F_REORIGIN_AT] = REORIGIN_DISTANCE / v_rms
    else:
        clock[F_REORIGIN_AT] = math.inf


# ------------------------------------------------------------------------------------------------- main loop ---
def run_chunk3d(counters, clock, rule, limits, grid, spheres, queue, ring):
    """Process events until ``max_collisions`` collisions (or the runaway guard's ``max_events``) in this call.

    The contract of :func:`collapsecli.kernels.many_body.run_chunk` in 3D:

        rule = (a_n, a_t, b_w, tc, tc_a_n, tc_a_t, tc_b_w)  (coefficients at I = q; TC contact time, physical)
        limits = (gap_threshold, max_collisions, max_events, window)
        grid = (m, s, head)     head int64 (M^3,)
        spheres = (P, Q, w, tlast, lastp)   w (N, 3), or (0, 3) for smooth spheres
        queue = the calendar tuple of :func:`~collapsecli.kernels.event_queue.queue_with`
        ring = (ev_coll, ev_time, ev_i, ev_j, ev_gap, ev_own, ev_un, ev_tc)

    Returns a status code (RUNNING, COLLAPSED, FLEW_APART, MAX_EVENTS, PRECISION_LOST) with the 2D meanings. The
    loop is compiled once for rotating and once for smooth spheres (:data:`RUN_CHUNK3D`, keyed by ``w.shape[0] >
    0``): the smooth copy holds no spin code. A run cut into calls of any sizes gives the same events bit for bit.
    """
    return RUN_CHUNK3D[spheres[2].shape[0] > 0](counters, clock, rule, limits, grid, spheres, queue, ring)


#: Bound per compiled copy of the main loop (:func:`_compiled`): rotating spheres or smooth ones.
ROTATING = None


def _run_chunk3d_loop(counters, clock, rule, limits, grid, spheres, queue, ring):
    """The main loop of :func:`run_chunk3d`, compiled once per value of ``ROTATING`` (:func:`_compiled`)."""
    a_n, a_t, b_w, tc, tc_a_n, tc_a_t, tc_b_w = rule
    threshold, max_collisions, max_events, window = limits
    m, s, head = grid
    P, Q, w, tlast, lastp = spheres
    dkey, gdisk, qa, qb, qc, qd = calendar_parts(queue)
    ev_coll, ev_time, ev_i, ev_j, ev_gap, ev_own, ev_un, ev_tc = ring
    n_ring = ev_coll.shape[0]
    done = 0
    if window <= 0:
        counters[C_WINDOW_START] = counters[C_EVENTS]
    slot = counters[C_COLLISIONS] % n_ring
    window_end = (counters[C_COLLISIONS] // window + 1) * window if window > 0 else NO_DISK
    while done < max_collisions:
        if counters[C_EVENTS] - counters[C_WINDOW_START] >= max_events:
            return st.MAX_EVENTS
        t, i = calendar_front(dkey, gdisk, qa, qb, qc, qd)
        if t == math.inf:
            return st.FLEW_APART
        if not (t >= clock[F_NOW]):
            counters[C_PRECISION_WHY] = WHY_NONFINITE
            return st.PRECISION_LOST
        if t > clock[F_REORIGIN_AT]:
            reorigin(clock, counters, m, s, P, Q, head, w, tlast, queue)
            if not (partner_overlap(0.0, m, s, P, Q, lastp) >= -CONTACT_TOLERANCE):
                counters[C_PRECISION_WHY] = WHY_OVERLAP
                return st.PRECISION_LOST
            continue
        # fetch the likely next event's sphere meanwhile (the calendar front's successor)
        nxt = calendar_after_front(dkey, gdisk, qa, qb, qc, qd, 0)
        if nxt >= 0:
            prefetch(P, P_COLUMNS * nxt)
            prefetch(Q, Q_COLUMNS * nxt)
        counters[C_EVENTS] += 1
        now = t
        clock[F_NOW] = now
        collided = False
        full = True
        direction = Q[i, Q_XD]
        kept = math.nan
        t_own = -math.inf
        raw_gap = math.inf
        has_prev = False
        if P[i, P_CT] <= P[i, P_XT]:
            j = Q[i, Q_CP]
            prefetch(P, P_COLUMNS * j)
            prefetch_cells(head, m, Q[i, Q_CX], Q[i, Q_CY], Q[i, Q_CZ])
            _advance(P, i, now)
            if Q[j, Q_NCOLL] != Q[i, Q_CC]:
                counters[C_INVALID] += 1  # the partner has collided since: predict afresh
                j = NO_DISK
            else:
                # ---- a collision of i and j at time now
                collided = True
                prefetch_cells(head, m, Q[j, Q_CX], Q[j, Q_CY], Q[j, Q_CZ])
                _advance(P, j, now)
                dx = (P[j, P_XL] - P[i, P_XL]) + image_offset(Q[j, Q_CX] - Q[i, Q_CX], m) * s
                dy = (P[j, P_YL] - P[i, P_YL]) + image_offset(Q[j, Q_CY] - Q[i, Q_CY], m) * s
                dz = (P[j, P_ZL] - P[i, P_ZL]) + image_offset(Q[j, Q_CZ] - Q[i, Q_CZ], m) * s
                excess = contact_excess3d(dx, dy, dz)
                contact_gap = gap_from_excess(excess)
                if not (abs(contact_gap) <= CONTACT_TOLERANCE):
                    counters[C_PRECISION_WHY] = WHY_CONTACT if math.isfinite(contact_gap) else WHY_NONFINITE
                    clock[F_WORST_CONTACT] = max(clock[F_WORST_CONTACT], abs(contact_gap))
                    return st.PRECISION_LOST
                if abs(contact_gap) > clock[F_WORST_CONTACT]:
                    clock[F_WORST_CONTACT] = abs(contact_gap)
                dvx = P[j, P_VX] - P[i, P_VX]
                dvy = P[j, P_VY] - P[i, P_VY]
                dvz = P[j, P_VZ] - P[i, P_VZ]
                has_prev = counters[C_HAS_PREV] == 1
                if has_prev:  # the pair's gap right after the previous collision (the separation criterion)
                    back = now - clock[F_PREV]
                    raw_gap = gap_from_excess(contact_excess3d(dx - dvx * back, dy - dvy * back, dz - dvz * back))
                t_own = max(tlast[i], tlast[j])
                own_gap = math.inf
                if t_own > -math.inf:
                    back = now - t_own
                    own_gap = gap_from_excess(contact_excess3d(dx - dvx * back, dy - dvy * back, dz - dvz * back))
                c_n, c_t, c_w = a_n, a_t, b_w
                elastic = False
                if tc > 0.0 and (now - t_own) * clock[F_SCALE] < tc:
                    elastic = True
                    c_n, c_t, c_w = tc_a_n, tc_a_t, tc_b_w
                    counters[C_TC_ELASTIC] += 1
                step = now - clock[F_PREV]
                if has_prev and step == 0.0:
                    counters[C_ZERO_STEPS] += 1
                    if counters[C_ZERO_STEPS] > MAX_ZERO_STEPS:
                        counters[C_PRECISION_WHY] = WHY_ZERO_PROGRESS
                        return st.PRECISION_LOST
                else:
                    counters[C_ZERO_STEPS] = 0
                dist = math.sqrt(excess + 4.0)
                nx = dx / dist
                ny = dy / dist
                nz = dz / dist
                u_n = dvx * nx + dvy * ny + dvz * nz
                if ROTATING:
                    (vix, viy, viz, wix, wiy, wiz, vjx, vjy, vjz, wjx, wjy, wjz) = collide3d(
                        P[i, P_VX], P[i, P_VY], P[i, P_VZ], w[i, 0], w[i, 1], w[i, 2],
                        P[j, P_VX], P[j, P_VY], P[j, P_VZ], w[j, 0], w[j, 1], w[j, 2], nx, ny, nz, c_n, c_t, c_w)
                    w[i, 0] = wix
                    w[i, 1] = wiy
                    w[i, 2] = wiz
                    w[j, 0] = wjx
                    w[j, 1] = wjy
                    w[j, 2] = wjz
                else:
                    vix, viy, viz, vjx, vjy, vjz = collide3d_smooth(P[i, P_VX], P[i, P_VY], P[i, P_VZ],
                                                                    P[j, P_VX], P[j, P_VY], P[j, P_VZ],
                                                                    nx, ny, nz, c_n)
                P[i, P_VX] = vix
                P[i, P_VY] = viy
                P[i, P_VZ] = viz
                P[j, P_VX] = vjx
                P[j, P_VY] = vjy
                P[j, P_VZ] = vjz
                Q[i, Q_NCOLL] += 1
                Q[j, Q_NCOLL] += 1
                tlast[i] = now
                tlast[j] = now
                lastp[i] = j
                lastp[j] = i
                ev_coll[slot] = counters[C_COLLISIONS]
                ev_time[slot] = clock[F_ORIGIN] + now * clock[F_SCALE]
                ev_i[slot] = min(i, j)
                ev_j[slot] = max(i, j)
                ev_gap[slot] = raw_gap
                ev_own[slot] = own_gap
                ev_un[slot] = u_n / clock[F_SCALE]
                ev_tc[slot] = 1 if elastic else 0
                slot += 1
                if slot == n_ring:
                    slot = 0
                counters[C_COLLISIONS] += 1
                counters[C_HAS_PREV] = 1
                if counters[C_COLLISIONS] == window_end:
                    counters[C_WINDOW_START] = counters[C_EVENTS]
                    window_end += window
                clock[F_PREV] = now
                done += 1
        else:
            # ---- sphere i leaves its cell
            j = NO_DISK
            counters[C_CROSSINGS] += 1
            _advance(P, i, now)
            c_old = _cell(m, Q[i, Q_CX], Q[i, Q_CY], Q[i, Q_CZ])
            axis = direction >> 1
            up = (direction & 1) == 0
            col = Q_CELL[axis]
            pcol = P_XL + axis
            if up:
                Q[i, col] = Q[i, col] + 1 if Q[i, col] + 1 < m else 0
                P[i, pcol] -= s
            else:
                Q[i, col] = Q[i, col] - 1 if Q[i, col] > 0 else m - 1
                P[i, pcol] += s
            prefetch_cells(head, m, Q[i, Q_CX], Q[i, Q_CY], Q[i, Q_CZ])
            unlink_disk(head, Q, c_old, i)
            link_disk(head, Q, _cell(m, Q[i, Q_CX], Q[i, Q_CY], Q[i, Q_CZ]), i)
            full = False
            kept = P[i, P_CT]
        # ---- the shared tail (one call site per inlined body): predict and queue, then the resolution guard
        for attempt in range(2):
            if full and m >= PREFETCH_MIN_SIDE and attempt == 0:
                for q in range(2):
                    d = i if q == 0 else j
                    if d < 0:
                        break
                    prefetch_block(m, Q[d, Q_CX], Q[d, Q_CY], Q[d, Q_CZ], P, Q, head)
            for q in range(2):
                d = i if q == 0 else j
                if d < 0:
                    break
                predict_events(d, full, direction, now, m, s, P, Q, head)
            for q in range(2):
                d = i if q == 0 else j
                if d < 0:
                    break
                calendar_rekey(dkey, gdisk, qa, qb, qc, qd, d, P[d, P_KEY])
            if attempt == 1:
                if not (partner_overlap(0.0, m, s, P, Q, lastp) >= -CONTACT_TOLERANCE):
                    counters[C_PRECISION_WHY] = WHY_OVERLAP
                    return st.PRECISION_LOST
                break
            judged = full or P[i, P_CT] != kept
            if not ((collided and unresolved(now - t_own, now)) or (judged and unresolved(P[i, P_CT] - now, now))
                    or (j >= 0 and unresolved(P[j, P_CT] - now, now))):
                break
            reorigin(clock, counters, m, s, P, Q, head, w, tlast, queue)
            now = 0.0
            full = True
        if collided and has_prev and raw_gap < threshold:
            counters[C_TRIGGER_I] = min(i, j)
            counters[C_TRIGGER_J] = max(i, j)
            clock[F_TRIGGER_GAP] = raw_gap
            return st.COLLAPSED
    return st.RUNNING


def _compiled(rotating):
    """The main loop compiled with ``ROTATING`` bound to a constant (numba prunes the other branch: the smooth copy
    has no spin arithmetic); cached under its own name, as the 2D engine's per-queue copies."""
    name = f"_run_chunk3d_{'rough' if rotating else 'smooth'}"
    bound = types.FunctionType(_run_chunk3d_loop.__code__, {**_run_chunk3d_loop.__globals__, "ROTATING": rotating},
                               name)
    bound.__qualname__ = name
    bound.__doc__ = _run_chunk3d_loop.__doc__
    return kernel(bound, **NO_REFCOUNT)  # it allocates nothing: no reference counting (kernels/jit.py)


#: :func:`run_chunk3d` per kind of sphere (``True``: rotating, spins (N, 3); ``False``: smooth, no spin code).
RUN_CHUNK3D = {True: _compiled(True), False: _compiled(False)}
