"""Event-driven many-body engine for rough inelastic disks in a periodic square box (float64, numba).

Conventions (DESIGN.md section 2): unit radius and mass, contact at centre distance 2, scalar spins. The box of
side ``L`` is periodic (minimum image) and divided into ``M x M`` square cells of side ``s = L / M > 2`` (one
diameter), ``M >= 3``; a disk can only touch disks of its own and the 8 surrounding cells.

State layout (arrays owned by :class:`collapsecli.core.many_body.Engine`): the per-disk data the event loop
touches together live in one row, so a disk costs two cache lines instead of a dozen (the Engine allocates
``P``, ``Q`` and ``dkey`` 64-byte aligned, so that a 64-byte row is exactly one line):

- ``P`` float64 ``(N, 8)``, columns :data:`P_XL`, :data:`P_YL` (cell-local position at the disk's own time),
  :data:`P_VX`, :data:`P_VY` (velocity), :data:`P_TP` (the disk's own time), :data:`P_CT` (time of its best
  collision prediction), :data:`P_XT` (time of its next cell crossing), :data:`P_KEY` (its next event time);
- ``Q`` int64 ``(N, 8)``, columns :data:`Q_CX`, :data:`Q_CY` (cell indices), :data:`Q_NCOLL` (collision counter),
  :data:`Q_CP` (predicted partner), :data:`Q_CC` (the partner's counter at prediction), :data:`Q_XD` (crossing
  direction 0 +x, 1 -x, 2 +y, 3 -y), :data:`Q_NXT`, :data:`Q_PRV` (cell list links);
- ``w`` (spins, empty for smooth disks), ``tlast`` (engine time of each disk's last collision, stamped for both
  disks at every collision, elastic or not: the TC model's clock), ``lastp`` (its last
  collision partner, for the contact-overlap check at re-origin), ``head`` (first disk of
  each cell, ``cx + M cy``), the event queue (the tuple of :func:`~collapsecli.kernels.event_queue.queue_arrays`:
  per-disk keys ``dkey`` padded with ``inf`` to a multiple of :data:`QUEUE_GROUP`, ``gdisk`` the disk holding each
  group's key, and the heap's or the calendar's arrays), and the collision ring buffers.

Numerics and algorithm:

- Positions are stored **relative to the disk's cell** (``xl, yl`` in ``[0, s)`` up to round-off) with the integer
  cell indices ``cx, cy``. Relative vectors are ``(xl_j - xl_i) + (cell offset) * s``, so position round-off is
  ``ulp(s) ~ 4e-16`` whatever the box size (a global coordinate of a 10^5-disk box, L ~ 1200, has ulp 2e-13,
  above the separation threshold). This is the "re-origin of positions", done once and for all.
- Delayed updates: disk i's position is its position at its own time ``tp[i]``; velocities ``vx, vy`` and spins
  ``w`` are current (they only change in collisions). A disk is advanced only when it takes part in an event.
- Time is measured from an origin that is moved to "now" (:func:`reorigin`) whenever the clock has run for the
  time a typical disk needs to cross ``REORIGIN_DISTANCE`` (so the clock's round-off times a speed stays at the
  1e-16 scale), and when a flight that enters the positions is too short for the clock to resolve: a new
  collision prediction whose step is below ``RESOLUTION_GUARD`` times the clock, or a colliding pair's own flight
  (time since the later of its two disks' last collisions) below it; the disks concerned are then predicted
  afresh at the new origin, where their steps are exact (derivation at :data:`RESOLUTION_GUARD`).
- Optional velocity rescaling of a cooling system at re-origin: all velocities and spins are multiplied by a
  power of two ``f`` and all pending times divided by ``f`` - exact in binary arithmetic, so the event sequence
  is unchanged bit for bit. ``clock[F_SCALE]`` is the physical time per engine time unit (the product of the
  factors): physical velocity = engine velocity / scale, physical time = origin + scale * engine time.
- Event queue: each disk has one next event ``min(ct, xt)`` (key ``dkey[i]``): its best collision prediction
  (time ``ct``, partner ``cp``, the partner's collision counter ``cc`` at prediction time) and its next cell
  crossing (time ``xt``, direction ``xd``: 0 +x, 1 -x, 2 +y, 3 -y). A collision prediction is invalid (lazily,
  when popped) if the partner has collided since: ``ncoll[cp] != cc``. The keys are grouped: disks
  ``g G ... g G + G - 1`` (:data:`QUEUE_GROUP` ``G = 8``, one 64-byte cache line of ``dkey``) form group g, and one
  queue holds an entry per group keyed by the group's smallest key: a calendar queue (buckets of equal time width
  tuned to the time between pops, :mod:`collapsecli.kernels.calendar_queue`; O(1) per change, the default) or an
  indexed 4-ary heap (N / 8 entries, 1.5 levels shallower than a heap of disks). A key change costs one scan of 8
  contiguous keys and no queue work at all when the group's minimum is unchanged. Both queues yield events in one
  strict total order (time, then the lower disk index, a nan first), so a run is the same bit for bit with either;
  see :mod:`collapsecli.kernels.event_queue`.
- Cell lists: doubly linked lists ``head[cell]`` and the links in ``Q`` (cell index ``cx + M cy``).
- Memory: once N outgrows the core's L2 cache (N ~ 10^4) an event is a chain of dependent cache misses. Their
  addresses are asked for (:func:`prefetch`, a hint that changes no value) as soon as they are known, so that
  the misses overlap: at each pop the rows of the likely next events' disks (the minima of the root's children,
  one of which is next unless the popped group pops again), then the partner's row and queue key, the cells of
  both disks and the cells a crossing enters.

The pair collision time is :func:`collapsecli.kernels.collision.collision_time` (stable root, compensated contact
excess) and the pair rule :func:`collide` / :func:`collide_smooth` - the project's only collision code. Smooth
disks (``rotating = False``) never touch the spin array (pass an empty one).

TC model (Luding & McNamara, Granular Matter 1, 113 (1998); the rule and its sources are in
:mod:`collapsecli.core.many_body.tc`): with a contact duration ``t_c > 0`` (physical time, in ``rule``) a collision
whose disks include one that collided less than ``t_c`` before (``(now - max(tlast_i, tlast_j)) * scale < t_c``)
uses the elastic coefficients of ``rule`` instead of the run's; both disks are stamped as at every collision. The
product by the scale (a power of two) is the physical elapsed time exactly, so rescaling never changes a decision.
``t_c = 0`` runs the plain rule, bit for bit (the coefficients passed are the run's own).

Stops (kernel status codes): RUNNING (chunk done), COLLAPSED (separation criterion: right after a collision the
next collision's pair had a gap below the threshold), PRECISION_LOST (contact gap off by more than
``CONTACT_TOLERANCE``, a pair left in contact drifting into an overlap beyond it, time steps not resolved by the
clock, non-finite numbers), MAX_EVENTS (event cap of a
runaway-guard window of the run's collisions - runaway cell crossings), FLEW_APART (no future event at all).
The entry point and its contract: :func:`run_chunk`. The event queue is :mod:`collapsecli.kernels.event_queue`, the
cells, cell lists and one disk's predictions :mod:`collapsecli.kernels.many_body_cells`, the random placement
:mod:`collapsecli.kernels.placement` (all re-exported here).

The queue kind is chosen at compile time (DESIGN.md section 6): :func:`run_chunk` calls the main loop compiled for
its queue's kind (:data:`RUN_CHUNK`: the same source with the kind's inlined queue bodies bound, :func:`_for_queue`),
so the loop holds one queue's code and no run-time branch on the kind, and it takes the queue's arrays out of its
tuple once (the inlined queue bodies take arrays). A run compiles only its own kind's loop.

The main loop is compiled without reference counting (:data:`~collapsecli.kernels.jit.NO_REFCOUNT`): it allocates
nothing, and every array it touches belongs to its Python caller for the whole call. With numba's counting, each
array argument of an inlined body (the queue's six, the predictions' three, at every event) cost an atomic increment
and decrement: the loop ran at 0.78-0.82x the heap-only engine of 23a69a6 (0.2.0, with the kind read at run time,
at 0.53-0.62x); without them at 1.02-1.05x (N = 1024) and 1.09-1.17x (N = 16384)
(``benchmarks/bench_many_body_ab.py``, CPU seconds, loaded machine).

Compile time (the first run after an install or a kernel change; ``benchmarks/bench_compile.py``): numba inlines an
``inline="always"`` function by copying its IR and re-running its untyped passes (its own inlined callees
included) at every call site, then types the grown caller. So the main loop has one call site for each heavy
inlined body (:func:`predict_events`, ``queue_rekey``, ``queue_front``): every event ends in one shared tail that
predicts and queues its disks, and the resolution guard's re-origin is a second pass of that tail. Plain calls
instead of inlining compile faster still but ran 12-20% slower (the five largest bodies called), 30-45% (all; LLVM
does not inline the large callees and their tuple arguments); a callee called with a bare literal compiles once per
value (hence :data:`NO_DISK`).

The slow, obviously correct twin is :func:`collapsecli.core.many_body.brute_force_run` (O(N^2) event search).
"""

import math
import types

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.collision import collide, collide_smooth, contact_excess, gap_from_excess
from collapsecli.kernels.event_queue import (HEAP_ARITY, QUEUE_CALENDAR, QUEUE_GROUP, QUEUE_HEAP,  # noqa: F401
                                            QUEUE_HOT_PATH, QUEUE_KINDS, QUEUE_SHIFT, group_argmin, heap_build,
                                            heap_sift_down, heap_sift_up, heap_update, queue_after_top, queue_arrays,
                                            queue_build, queue_groups, queue_load, queue_refresh, queue_set,
                                            queue_shift, queue_top, queue_update, queue_with)
from collapsecli.kernels.jit import NO_REFCOUNT, kernel
# the geometry half (cells, cell lists, one disk's predictions), inlined by the main loop; re-exported
from collapsecli.kernels.many_body_cells import (NO_DISK, P_CT, P_KEY, P_TP, P_VX, P_VY, P_XL, P_XT,  # noqa: F401
                                                P_YL, Q_CC, Q_CP, Q_CX, Q_CY, Q_NCOLL, Q_NXT, Q_PRV, Q_XD,
                                                image_offset, link_disk, predict_events, predict_full, prefetch,
                                                prefetch_cells, unlink_disk, wrap_cell)
from collapsecli.kernels.placement import PLACEMENT_CELL_CAPACITY, place_random  # noqa: F401


# -- indices into the persistent counter (int64) and clock (float64) arrays ------------------------------------
C_COLLISIONS = 0  # collisions since the start of the run (all chunks)
C_EVENTS = 1  # events popped from the queue (collisions + crossings + invalid predictions)
C_CROSSINGS = 2  # cell crossings
C_INVALID = 3  # invalidated collision predictions
C_REORIGINS = 4  # moves of the time origin
C_TRIGGER_I = 5  # disks of the collision that fired the separation criterion
C_TRIGGER_J = 6
C_ZERO_STEPS = 7  # consecutive collisions with exactly zero time step
C_HAS_PREV = 8  # 1 once a collision has happened (the criterion needs a previous collision)
C_RESCALES = 9  # velocity rescalings
C_PRECISION_WHY = 10  # reason of PRECISION_LOST: 1 contact gap, 2 zero progress, 3 non-finite, 4 overlap
C_WINDOW_START = 11  # events counter at the start of the current runaway-guard window
C_TC_ELASTIC = 12  # collisions made elastic by the TC model (0 without it)
N_COUNTERS = 13

F_NOW = 0  # engine time of the last event, since the origin
F_PREV = 1  # engine time of the previous collision
F_ORIGIN = 2  # physical time of the origin
F_SCALE = 3  # physical time per engine time unit (a power of two)
F_REORIGIN_AT = 4  # engine time of the next scheduled re-origin
F_VREF = 5  # reference rms speed (engine units) below which a rescaling is due (0: never rescale)
F_TRIGGER_GAP = 6  # gap (physical length) that fired the separation criterion
F_WORST_CONTACT = 7  # largest |contact gap| met at a collision (round-off monitor)
N_CLOCK = 8

# -- numerical policy ----------------------------------------------------------------------------------------------
#: A disk typically moves this far (units of R) between re-origins; the clock's relative round-off 1.1e-16
#: then amounts to < 1e-15 in position, an order below the position round-off floor of a collapse (~1e-14).
REORIGIN_DISTANCE = 4.0
#: Resolution guard G (2^-30 ~ 1e-9): the clock must resolve every flight that enters the positions to ~7 digits.
#:
#: Derivation. The clock reads t (engine time since the origin; a float64, ulp(t) <= 2^-52 t). A collision
#: prediction made at time t_p with computed step h is stored as ct = t_p + h, rounded by up to ulp(ct) / 2, and
#: the collision's disks are moved by flights t - tp[i] taken from such readings. What the collision's geometry,
#: its own gap and the TC rule's elapsed time are made of is the pair's own flight f = t - max(tlast_i, tlast_j):
#: an error ~ulp(t) of the reading moves the pair by u_n ulp(t), i.e. the gap u_n f by a relative ulp(t) / f. So the
#: guard is on f, not on the step between unrelated collisions elsewhere in the box:
#:   (a) every new collision prediction (at a collision, an invalid prediction's pop, a cell crossing) must have
#:       h >= G t_p; otherwise the origin is moved to t_p (the clock reads 0, t_p + h = h exactly) and the disk is
#:       predicted afresh;
#:   (b) a valid prediction of the pair (k, l) made at t_p has max(tlast_k, tlast_l) <= t_p (a later collision of
#:       either disk would have invalidated it), so at t = t_p + h its own flight is f >= h >= G t_p, hence
#:       f >= G t / (1 + G): the relative error of f is below 2^-52 (1 + G) / G ~ 2^-22 ~ 2.4e-7 at every collision;
#:   (c) the own flight itself is checked at the collision too (f < G t: re-origin; it covers predictions made by
#:       older versions and restored from a checkpoint).
#: A collapse cascade, whose flights shrink geometrically, is thus re-origined whenever its next step falls below
#: G t. The rule before (re-origin when the step between any two consecutive collisions of the whole box fell
#: below G t) fired by chance in a big gas: with exponential spacings, after k collisions since the origin the
#: chance that one step was below G t is ~ G k^2 / 2, one re-origin per ~46,000 collisions at any N (each O(N)).
#: Under (a)-(c) a gas re-origins by chance only when a disk's next collision is within G t of now, ~ G t x
#: (collision rate per disk) ~ 1e-8 per prediction: the re-origins are the scheduled ones (REORIGIN_DISTANCE).
RESOLUTION_GUARD = 2.0 ** -30
#: Rescale velocities when the rms speed has dropped below 1/RESCALE_BELOW of the reference (a factor 16 is
#: 4 decades of cooling in temperature before times grow by 16).
RESCALE_BELOW = 16.0
#: |gap| at the moment of a predicted contact must be below this (units of R). Round-off of cell-local
#: positions is a few ulp(4) ~ 1e-15; 1e-13 leaves two decades for it and sits a decade below the default
#: separation threshold 1e-12. A larger contact gap means the predictions no longer describe the motion.
CONTACT_TOLERANCE = 1e-13
#: So many consecutive collisions with an exactly zero time step mean the clock no longer advances.
MAX_ZERO_STEPS = 64

WHY_CONTACT = 1
WHY_ZERO_PROGRESS = 2
WHY_NONFINITE = 3
WHY_OVERLAP = 4


# ------------------------------------------------------------------------------------------------- set-up ------
@kernel
def build(x, y, m, s, P, Q, head, queue):
    """Put disks at global positions ``x, y`` (in ``[0, L)``) into cells, predict every event, fill the queue."""
    place_in_cells(x, y, m, s, P, Q, head)
    for i in range(x.shape[0]):
        predict_full(i, 0.0, m, s, P, Q, head)
    queue_load(queue, P[:, P_KEY])


@kernel
def resting_min_gap(x, y, m, s):
    """Smallest surface gap of disks at global positions ``x, y`` (negative: overlap), in the engine's own
    cell-local arithmetic (the number :meth:`Engine.min_gap` gives for this scene at time 0)."""
    n = x.shape[0]
    P = np.zeros((n, 8))
    Q = np.zeros((n, 8), dtype=np.int64)
    head = np.empty(m * m, dtype=np.int64)
    place_in_cells(x, y, m, s, P, Q, head)
    return min_gap(0.0, m, s, P, Q, head)


@kernel
def place_in_cells(x, y, m, s, P, Q, head):
    """Cell indices, cell-local positions (own time 0) and cell lists of disks at global positions ``x, y``."""
    n = x.shape[0]
    for c in range(head.shape[0]):
        head[c] = -1
    for i in range(n):
        gx = int(math.floor(x[i] / s))
        gy = int(math.floor(y[i] / s))
        gx = min(max(gx, 0), m - 1)
        gy = min(max(gy, 0), m - 1)
        Q[i, Q_CX] = gx
        Q[i, Q_CY] = gy
        P[i, P_XL] = x[i] - gx * s
        P[i, P_YL] = y[i] - gy * s
        P[i, P_TP] = 0.0
        link_disk(head, Q, gx + m * gy, i)


@kernel
def global_positions(now, s, P, Q, x, y):
    """Positions of all disks at engine time ``now`` in box coordinates (written to ``x, y``)."""
    for i in range(P.shape[0]):
        dt = now - P[i, P_TP]
        x[i] = Q[i, Q_CX] * s + (P[i, P_XL] + P[i, P_VX] * dt)
        y[i] = Q[i, Q_CY] * s + (P[i, P_YL] + P[i, P_VY] * dt)


@kernel
def reorigin(clock, counters, rotating, P, w, tlast, queue):
    """Move the time origin to now (advance every disk, shift every pending time) and maybe rescale speeds.

    Subtracting one number from all keys is monotone in IEEE arithmetic, and so is the division by a power of
    two; the queue is rebuilt from the shifted keys (:func:`~collapsecli.kernels.event_queue.queue_shift`: keys
    that became equal are then in the queue's tie order, and the calendar re-tunes its bucket width).
    """
    now = clock[F_NOW]
    n = P.shape[0]
    v2 = 0.0
    for i in range(n):
        dt = now - P[i, P_TP]
        P[i, P_XL] += P[i, P_VX] * dt
        P[i, P_YL] += P[i, P_VY] * dt
        P[i, P_TP] = 0.0
        P[i, P_CT] -= now
        P[i, P_XT] -= now
        P[i, P_KEY] -= now
        tlast[i] -= now
        v2 += P[i, P_VX] * P[i, P_VX] + P[i, P_VY] * P[i, P_VY]
    clock[F_PREV] -= now
    clock[F_ORIGIN] += now * clock[F_SCALE]
    clock[F_NOW] = 0.0
    counters[C_REORIGINS] += 1
    v_rms = math.sqrt(v2 / max(n, 1))
    vref = clock[F_VREF]
    f = 1.0
    if vref > 0.0 and v_rms > 0.0 and v_rms * RESCALE_BELOW < vref:
        k = int(math.floor(math.log2(vref / v_rms)))
        f = 2.0 ** k  # exact
        for i in range(n):
            P[i, P_VX] *= f
            P[i, P_VY] *= f
            P[i, P_CT] /= f
            P[i, P_XT] /= f
            P[i, P_KEY] /= f
            tlast[i] /= f
        if rotating:
            for i in range(n):
                w[i] *= f
        clock[F_PREV] /= f
        clock[F_SCALE] *= f
        counters[C_RESCALES] += 1
        v_rms *= f
    queue_shift(queue, now, f)
    if v_rms > 0.0:
        clock[F_REORIGIN_AT] = REORIGIN_DISTANCE / v_rms
    else:
        clock[F_REORIGIN_AT] = math.inf


@kernel
def partner_overlap(now, m, s, P, Q, lastp):
    """Smallest surface gap of each disk with its last collision partner ``lastp[i]`` at engine time ``now``.

    Pairs that stay in contact (r = 0 sticking, zero normal velocity) have no predicted event, so round-off in
    their positions (each re-origin rounds every position) could let them drift into an overlap that no
    prediction ever looks at. Checked at every re-origin (O(N), one pair per disk): an overlap beyond
    ``CONTACT_TOLERANCE`` stops the run with PRECISION_LOST. Partners more than one cell apart are not in contact.
    """
    best = math.inf
    for i in range(P.shape[0]):
        j = lastp[i]
        if j < 0:
            continue
        ox = image_offset(Q[j, Q_CX] - Q[i, Q_CX], m)
        oy = image_offset(Q[j, Q_CY] - Q[i, Q_CY], m)
        if abs(ox) > 1 or abs(oy) > 1:
            continue
        dti = now - P[i, P_TP]
        dtj = now - P[j, P_TP]
        dx = (P[j, P_XL] + P[j, P_VX] * dtj) - (P[i, P_XL] + P[i, P_VX] * dti) + ox * s
        dy = (P[j, P_YL] + P[j, P_VY] * dtj) - (P[i, P_YL] + P[i, P_VY] * dti) + oy * s
        e = contact_excess(dx, dy)
        g = gap_from_excess(e)
        if g < best:
            best = g
    return best


@kernel(inline="always")
def unresolved(step, now):
    """Is a step or flight ``step`` (engine time) too short for the clock reading ``now`` (:data:`RESOLUTION_GUARD`)?
    ``inf`` (no prediction) and nan are never too short (a nan stops the run at its pop)."""
    return now > 0.0 and step < RESOLUTION_GUARD * now


# ------------------------------------------------------------------------------------------------- main loop ---
def run_chunk(counters, clock, rule, limits, grid, disks, queue, ring):
    """Process events until ``max_collisions`` collisions (or ``max_events`` events) have happened in this chunk.

    The main entry point of the engine (no Python objects, no allocation per call). Arrays are grouped by role
    into tuples, built once by :class:`collapsecli.core.many_body.Engine` and passed whole (no copies)::

        status = run_chunk(counters, clock, rule, limits, grid, disks, queue, ring)

    Arguments (all arrays are changed in place; the run's state lives in them between calls)
        counters : int64 (N_COUNTERS,)  persistent counters ``C_*`` (collisions of the whole run, events,
                       crossings, invalid predictions, re-origins, rescalings, trigger disks, precision reason).
        clock : float64 (N_CLOCK,)  persistent clock ``F_*``: engine time of the last event and of the previous
                       collision (since the origin), physical time of the origin, velocity scale (a power of two:
                       physical time per engine time unit), next re-origin, reference rms speed, trigger gap,
                       worst contact gap.
        rule = (rotating, a_n, a_t, b_w, tc, tc_a_n, tc_a_t, tc_b_w)   the collision rule: ``rotating`` False
                       for eta = 1 (smooth disks: :func:`collide_smooth`, the spin array is empty and never
                       touched); ``a_n, a_t, b_w`` from ``CollisionParams.coefficients()``; the TC model's contact
                       duration ``tc`` (physical time; 0: off) and the coefficients of a TC-elastic collision.
        limits = (gap_threshold, max_collisions, max_events, window)   the separation criterion (units of R;
                       right after a collision, the pair's gap right after the previous collision below it stops
                       COLLAPSED; ``<= 0`` disables it), the collision budget of this call, and the runaway guard:
                       at most ``max_events`` events per window of ``window`` collisions of the run (windows end
                       where the run's collision count is a multiple of ``window``; the window's first event count
                       is kept in ``counters[C_WINDOW_START]``); ``window = 0``: one window from the call's start.
        grid = (m, s, head)   cells per side ``M >= 3``, cell side ``s = L / M > 2`` (units of R), and
                       ``head`` int64 (M*M,): first disk of each cell ``cx + M cy`` (-1: empty).
        disks = (P, Q, w, tlast, lastp)   per-disk rows ``P`` float64 (N, 8) and ``Q`` int64 (N, 8) (columns
                       ``P_*``, ``Q_*`` of the module doc), spins ``w`` float64 (N,) (or (0,) for smooth disks),
                       engine time of each disk's last collision ``tlast`` float64 (N,) (-inf: none), last
                       collision partner ``lastp`` int64 (N,) (-1: none).
        queue = (QUEUE_HEAP, dkey, gdisk, heap, hkey, hpos) or (QUEUE_CALENDAR, dkey, gdisk, crec, chead, cf, ci)
                       the grouped event queue (:func:`~collapsecli.kernels.event_queue.queue_arrays`): per-disk
                       next event times ``dkey`` float64 (8 G,) (padded with inf), the disk holding each group's key
                       ``gdisk`` int64 (G,), and the 4-ary heap of groups (``heap``, its keys in heap order
                       ``hkey``, each group's slot ``hpos``) or the calendar
                       (:mod:`collapsecli.kernels.calendar_queue`); ``G = queue_groups(N)``. The call goes to
                       :data:`RUN_CHUNK` ``[queue[0]]``, the main loop compiled for that queue kind alone.
        ring = (ev_coll, ev_time, ev_i, ev_j, ev_gap, ev_own, ev_un, ev_tc)   ring buffers of length K: collision ``c``
                       goes to slot ``c % K``: its number (int64; -1 marks an empty slot), physical time, disks
                       i < j (int64), the pair's gap right after the previous collision of the whole system
                       (``ev_gap``, what the separation criterion tests; ``inf`` for the first one), the pair's gap
                       right after the more recent of its own two disks' previous collisions (``ev_own``, the
                       cascade measure), the normal relative velocity before the collision (``ev_un``, physical
                       units) and whether the TC model made it elastic (``ev_tc`` int8, 1: yes). Gaps in units of R.

    Returns a status code of :mod:`collapsecli.kernels.status`
        RUNNING         the budget of ``max_collisions`` collisions is used up (the run goes on);
        COLLAPSED       the separation criterion fired; the triggering collision has been carried out and recorded,
                        its disks are ``counters[C_TRIGGER_I], counters[C_TRIGGER_J]``, its gap
                        ``clock[F_TRIGGER_GAP]``;
        FLEW_APART      no future event at all;
        MAX_EVENTS      ``max_events`` events in one window (runaway cell crossings);
        PRECISION_LOST  the predictions no longer describe the motion; the reason is ``counters[C_PRECISION_WHY]``
                        (``WHY_*``): a contact gap off by more than ``CONTACT_TOLERANCE``, a pair left in contact
                        drifting into an overlap beyond it (checked with :func:`partner_overlap` at every
                        re-origin), more than ``MAX_ZERO_STEPS`` consecutive zero time steps, non-finite or past
                        event times.

    Invariants: events are processed in time order; the outcome does not depend on how a run is cut into calls
    (every decision reads the persistent arrays only, the runaway windows included), so a run of
    chunks of any sizes gives the same event sequence bit for bit. Units: lengths in R, engine time and velocities
    in engine units (physical = engine / ``clock[F_SCALE]`` for velocities, origin + scale x engine for times).
    """
    return RUN_CHUNK[queue[0]](counters, clock, rule, limits, grid, disks, queue, ring)


#: The hot path of the event queue: bound per queue kind in each compiled copy of the main loop (:func:`_for_queue`,
#: :data:`~collapsecli.kernels.event_queue.QUEUE_HOT_PATH`); the module itself never calls these names.
queue_parts = queue_front = queue_after_front = queue_rekey = None


def _run_chunk_loop(counters, clock, rule, limits, grid, disks, queue, ring):
    """The main loop of :func:`run_chunk`, compiled once per queue kind (:func:`_for_queue`)."""
    rotating, a_n, a_t, b_w, tc, tc_a_n, tc_a_t, tc_b_w = rule
    threshold, max_collisions, max_events, window = limits
    m, s, head = grid
    P, Q, w, tlast, lastp = disks
    # the queue's arrays, taken out of its tuple once (the bodies below take arrays: no reference counting per event)
    dkey, gdisk, qa, qb, qc, qd = queue_parts(queue)
    ev_coll, ev_time, ev_i, ev_j, ev_gap, ev_own, ev_un, ev_tc = ring
    n_ring = ev_coll.shape[0]
    done = 0
    if window <= 0:
        counters[C_WINDOW_START] = counters[C_EVENTS]
    # The ring slot (collision number mod n_ring) and the end of the runaway-guard window (the next multiple of
    # window) are counted on, not divided out at every collision (a 64-bit division costs tens of cycles).
    slot = counters[C_COLLISIONS] % n_ring
    window_end = (counters[C_COLLISIONS] // window + 1) * window if window > 0 else NO_DISK
    while done < max_collisions:
        if counters[C_EVENTS] - counters[C_WINDOW_START] >= max_events:
            return st.MAX_EVENTS
        t, i = queue_front(dkey, gdisk, qa, qb, qc, qd)
        if t == math.inf:
            return st.FLEW_APART
        if not (t >= clock[F_NOW]):  # nan, or a time in the past: the predictions are corrupt
            counters[C_PRECISION_WHY] = WHY_NONFINITE
            return st.PRECISION_LOST
        if t > clock[F_REORIGIN_AT]:
            reorigin(clock, counters, rotating, P, w, tlast, queue)
            if not (partner_overlap(0.0, m, s, P, Q, lastp) >= -CONTACT_TOLERANCE):
                counters[C_PRECISION_WHY] = WHY_OVERLAP
                return st.PRECISION_LOST
            continue
        # The next event is the new minimum of this group or one of the next entries of the queue (the heap root's
        # children, the calendar front's successor): fetch their disks meanwhile (and i's queue keys, re-scanned
        # once i has its next event).
        prefetch(dkey, i)
        for c in range(HEAP_ARITY):
            d = queue_after_front(dkey, gdisk, qa, qb, qc, qd, c)
            if d < 0:
                break
            prefetch(P, 8 * d)
            prefetch(Q, 8 * d)
        counters[C_EVENTS] += 1
        now = t
        clock[F_NOW] = now
        # Every branch below ends in one shared tail: the new events of disk i (and after a collision of j) are
        # predicted and queued, then the resolution guard. One call site per inlined function keeps the compile
        # short (numba copies and re-types an inlined body at every site); j = NO_DISK when only i has new events.
        collided = False
        full = True  # a prediction over all 9 cells (False: after a crossing, the 3 cells entered)
        direction = Q[i, Q_XD]
        kept = math.nan  # a crossing's kept prediction (the guard judges only a new one)
        t_own = -math.inf
        raw_gap = math.inf
        has_prev = False
        if P[i, P_CT] <= P[i, P_XT]:
            j = Q[i, Q_CP]
            prefetch(P, j * 8)
            prefetch(dkey, j)
            prefetch(tlast, i)
            prefetch(tlast, j)
            prefetch_cells(head, m, Q[i, Q_CX], Q[i, Q_CY])
            dt = now - P[i, P_TP]
            P[i, P_XL] += P[i, P_VX] * dt
            P[i, P_YL] += P[i, P_VY] * dt
            P[i, P_TP] = now
            if Q[j, Q_NCOLL] != Q[i, Q_CC]:
                # the partner has collided since this prediction: predict afresh
                counters[C_INVALID] += 1
                j = NO_DISK
            else:
                # ---- a collision of i and j at time now
                collided = True
                prefetch_cells(head, m, Q[j, Q_CX], Q[j, Q_CY])
                dt = now - P[j, P_TP]
                P[j, P_XL] += P[j, P_VX] * dt
                P[j, P_YL] += P[j, P_VY] * dt
                P[j, P_TP] = now
                ox = image_offset(Q[j, Q_CX] - Q[i, Q_CX], m)
                oy = image_offset(Q[j, Q_CY] - Q[i, Q_CY], m)
                dx = (P[j, P_XL] - P[i, P_XL]) + ox * s
                dy = (P[j, P_YL] - P[i, P_YL]) + oy * s
                excess = contact_excess(dx, dy)
                contact_gap = gap_from_excess(excess)
                if not (abs(contact_gap) <= CONTACT_TOLERANCE):
                    counters[C_PRECISION_WHY] = WHY_CONTACT if math.isfinite(contact_gap) else WHY_NONFINITE
                    clock[F_WORST_CONTACT] = max(clock[F_WORST_CONTACT], abs(contact_gap))
                    return st.PRECISION_LOST
                if abs(contact_gap) > clock[F_WORST_CONTACT]:
                    clock[F_WORST_CONTACT] = abs(contact_gap)
                dvx = P[j, P_VX] - P[i, P_VX]
                dvy = P[j, P_VY] - P[i, P_VY]
                # gaps on the pair's current straight relative path at earlier times: back from contact
                has_prev = counters[C_HAS_PREV] == 1
                if has_prev:
                    back = now - clock[F_PREV]
                    e = contact_excess(dx - dvx * back, dy - dvy * back)
                    raw_gap = gap_from_excess(e)
                t_own = max(tlast[i], tlast[j])
                own_gap = math.inf
                if t_own > -math.inf:
                    back = now - t_own
                    e = contact_excess(dx - dvx * back, dy - dvy * back)
                    own_gap = gap_from_excess(e)
                # TC model: elastic if either disk collided less than t_c ago (physical time; t_own = -inf: never)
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
                u_n = dvx * nx + dvy * ny
                if rotating:
                    vix, viy, wi, vjx, vjy, wj = collide(P[i, P_VX], P[i, P_VY], w[i], P[j, P_VX], P[j, P_VY], w[j],
                                                         nx, ny, c_n, c_t, c_w)
                    w[i] = wi
                    w[j] = wj
                else:
                    vix, viy, vjx, vjy = collide_smooth(P[i, P_VX], P[i, P_VY], P[j, P_VX], P[j, P_VY], nx, ny, c_n)
                P[i, P_VX] = vix
                P[i, P_VY] = viy
                P[j, P_VX] = vjx
                P[j, P_VY] = vjy
                Q[i, Q_NCOLL] += 1
                Q[j, Q_NCOLL] += 1
                tlast[i] = now
                tlast[j] = now
                lastp[i] = j
                lastp[j] = i
                number = counters[C_COLLISIONS]
                ev_coll[slot] = number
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
                    counters[C_WINDOW_START] = counters[C_EVENTS]  # a new runaway-guard window begins
                    window_end += window
                clock[F_PREV] = now
                done += 1
        else:
            # ---- disk i leaves its cell
            j = NO_DISK
            counters[C_CROSSINGS] += 1
            dt = now - P[i, P_TP]
            P[i, P_XL] += P[i, P_VX] * dt
            P[i, P_YL] += P[i, P_VY] * dt
            P[i, P_TP] = now
            c_old = Q[i, Q_CX] + m * Q[i, Q_CY]
            # the cells entered: the 3 x 3 block two cells ahead covers them (and the new cell's head)
            ahead_x = Q[i, Q_CX]
            ahead_y = Q[i, Q_CY]
            if direction == 0:
                ahead_x = Q[i, Q_CX] + 2 if Q[i, Q_CX] + 2 < m else Q[i, Q_CX] + 2 - m
            elif direction == 1:
                ahead_x = Q[i, Q_CX] - 2 if Q[i, Q_CX] >= 2 else Q[i, Q_CX] - 2 + m
            elif direction == 2:
                ahead_y = Q[i, Q_CY] + 2 if Q[i, Q_CY] + 2 < m else Q[i, Q_CY] + 2 - m
            else:
                ahead_y = Q[i, Q_CY] - 2 if Q[i, Q_CY] >= 2 else Q[i, Q_CY] - 2 + m
            prefetch_cells(head, m, ahead_x, ahead_y)
            if direction == 0:
                Q[i, Q_CX] = Q[i, Q_CX] + 1 if Q[i, Q_CX] + 1 < m else 0
                P[i, P_XL] -= s
            elif direction == 1:
                Q[i, Q_CX] = Q[i, Q_CX] - 1 if Q[i, Q_CX] > 0 else m - 1
                P[i, P_XL] += s
            elif direction == 2:
                Q[i, Q_CY] = Q[i, Q_CY] + 1 if Q[i, Q_CY] + 1 < m else 0
                P[i, P_YL] -= s
            else:
                Q[i, Q_CY] = Q[i, Q_CY] - 1 if Q[i, Q_CY] > 0 else m - 1
                P[i, P_YL] += s
            unlink_disk(head, Q, c_old, i)
            link_disk(head, Q, Q[i, Q_CX] + m * Q[i, Q_CY], i)
            full = False
            kept = P[i, P_CT]
        # ---- the shared tail: predict and queue the new events, then the resolution guard (RESOLUTION_GUARD): the
        # pair's own flight after a collision and the new predictions' steps. When it fails, the origin moves to
        # now and the same disks are predicted afresh in full at the new origin (their steps are then exact; both
        # were just advanced to now, so the re-origin leaves their positions unchanged), then every disk is checked
        # against its last partner (partner_overlap). Rare: its second pass reuses the same inlined bodies.
        for attempt in range(2):
            # predictions read positions, velocities and counters, never the queue: predicting both disks before
            # queueing both gives the events of predict-queue-predict-queue
            for q in range(2):
                d = i if q == 0 else j
                if d < 0:
                    break
                predict_events(d, full, direction, now, m, s, P, Q, head)
            for q in range(2):
                d = i if q == 0 else j
                if d < 0:
                    break
                queue_rekey(dkey, gdisk, qa, qb, qc, qd, d, P[d, P_KEY])
            if attempt == 1:
                if not (partner_overlap(0.0, m, s, P, Q, lastp) >= -CONTACT_TOLERANCE):
                    counters[C_PRECISION_WHY] = WHY_OVERLAP
                    return st.PRECISION_LOST
                break
            # a crossing's kept prediction was judged when it was made; only a new one (another time) is judged
            judged = full or P[i, P_CT] != kept
            if not ((collided and unresolved(now - t_own, now)) or (judged and unresolved(P[i, P_CT] - now, now))
                    or (j >= 0 and unresolved(P[j, P_CT] - now, now))):
                break
            reorigin(clock, counters, rotating, P, w, tlast, queue)
            now = 0.0
            full = True
        if collided and has_prev and raw_gap < threshold:
            counters[C_TRIGGER_I] = min(i, j)
            counters[C_TRIGGER_J] = max(i, j)
            clock[F_TRIGGER_GAP] = raw_gap
            return st.COLLAPSED
    return st.RUNNING


def _for_queue(function, kind):
    """``function`` compiled for the event queue ``kind``: the same code with its hot-path queue calls
    (``queue_parts``, ``queue_front``, ``queue_after_front``, ``queue_rekey``) bound to that kind's inlined versions
    (:data:`~collapsecli.kernels.event_queue.QUEUE_HOT_PATH`), so the compiled loop holds one queue's code and no
    run-time branch on the kind (DESIGN.md section 6). It is a copy of the function object with those globals
    replaced (taken when this module has been loaded); numba caches it under its own name, keyed by its code and
    signature (the kinds' queue tuples are of different types).
    """
    name = f"{function.__name__}_{'heap' if kind == QUEUE_HEAP else 'calendar'}"
    bound = types.FunctionType(function.__code__, {**function.__globals__, **QUEUE_HOT_PATH[kind]}, name)
    bound.__qualname__ = name
    bound.__doc__ = function.__doc__
    return kernel(bound, **NO_REFCOUNT)


@kernel
def min_gap(now, m, s, P, Q, head):
    """Smallest surface gap between any two disks at engine time ``now`` (negative: overlap); O(N) via cells."""
    best = math.inf
    n = P.shape[0]
    for i in range(n):
        dti = now - P[i, P_TP]
        xi = P[i, P_XL] + P[i, P_VX] * dti
        yi = P[i, P_YL] + P[i, P_VY] * dti
        for a in range(-1, 2):
            gx = wrap_cell(Q[i, Q_CX] + a, m)
            for b in range(-1, 2):
                gy = wrap_cell(Q[i, Q_CY] + b, m)
                k = head[gx + m * gy]
                while k >= 0:
                    if k > i:
                        dtk = now - P[k, P_TP]
                        dx = (P[k, P_XL] + P[k, P_VX] * dtk - xi) + a * s
                        dy = (P[k, P_YL] + P[k, P_VY] * dtk - yi) + b * s
                        e = contact_excess(dx, dy)
                        g = gap_from_excess(e)
                        if g < best:
                            best = g
                    k = Q[k, Q_NXT]
    return best


#: :func:`run_chunk` per queue kind (``queue[0]``).
RUN_CHUNK = {kind: _for_queue(_run_chunk_loop, kind) for kind in (QUEUE_HEAP, QUEUE_CALENDAR)}
