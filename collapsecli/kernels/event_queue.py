"""The event queue of the many-body engine (numba): per-disk keys in groups, and one queue over the groups - an
indexed 4-ary min-heap or a calendar queue (:mod:`collapsecli.kernels.calendar_queue`) - behind one interface.

Each disk has one next-event time ``dkey[i]``; disks ``g G ... g G + G - 1`` (:data:`QUEUE_GROUP` ``G = 8``, one
64-byte cache line of ``dkey``) form group g, and the queue holds one entry per group keyed by the group's first
key (``gdisk[g]`` is the disk holding it). A key change costs one scan of 8 contiguous keys, and no queue work at
all when the group's key is unchanged.

Order: both queues yield the entries in one strict total order - a nan key first, then by time, then by group
index (:func:`~collapsecli.kernels.calendar_queue.entry_before`); within a group the lowest disk index holding the
group's key. Globally: events come out in time order, exactly equal times by the lower disk index, a nan before
everything (the engine's main loop stops on it with PRECISION_LOST). The order is a function of the keys alone, so
the two queues, and a queue rebuilt from the keys (at a restore), give the same event sequence bit for bit.

Interface (the queue tuple of :func:`queue_arrays`, ``kind`` first): :func:`queue_top` (time and disk of the next
event), :func:`queue_update` (a disk's new key), :func:`queue_load` (all keys), :func:`queue_shift` (the engine's
re-origin and rescaling of every time), :func:`queue_after_top` (disks to prefetch), :func:`queue_refresh`. The
kind is chosen when a caller is compiled, never by a run-time branch (DESIGN.md section 6): the two kinds' tuples
have different types (:data:`HEAP_FIELDS`, :data:`CALENDAR_FIELDS`), so a kernel taking a queue is compiled once
per kind, and each interface function is a numba ``overload`` that hands the caller the ``heap_queue_*`` or
``calendar_queue_*`` version of its queue's type (inlined for the three hot-path calls). Called from Python (or
with ``NUMBA_DISABLE_JIT=1``) the same functions dispatch on ``queue[0]``. The heap's own functions
(:func:`heap_build`, :func:`heap_update`, :func:`queue_build`, :func:`queue_set` on ``heap, hkey, hpos, dkey,
gdisk``) keep their signatures. Times in engine units.
"""

import functools
import math

import numpy as np

from collapsecli.kernels import calendar_queue as cq
from collapsecli.kernels.jit import JIT_OPTIONS, jit_disabled, kernel

# ------------------------------------------------------------------------------------------------ binary heap --
# A 4-ary min-heap: half the depth of a binary heap, and the 4 children of a slot sit side by side in memory
# (32 bytes of ``hkey``), so a sift-down level costs about one cache line. The heap keeps its keys in heap
# order (``hkey[p]`` is the key of the disk ``heap[p]``) so that sifting walks contiguous memory; ``hpos[i]`` is
# disk i's slot. Parent of slot p: (p - 1) // 4; children: 4p + 1 ... 4p + 4.
HEAP_ARITY = 4


@kernel(inline="always")
def heap_sift_up(heap, hkey, hpos, p):
    """Move the entry at slot ``p`` up while it comes before its parent (hole-based, no swaps).

    The order is the queue's strict total order (:func:`~collapsecli.kernels.calendar_queue.entry_before`: nan
    first, then key, then group index), written out so that the parent's group is read only on a tie or a nan.
    """
    item = heap[p]
    k = hkey[p]
    while p > 0:
        parent = (p - 1) >> 2
        kp = hkey[parent]
        if kp < k or (not (kp > k) and cq.entry_before(kp, heap[parent], k, item)):
            break  # the parent comes first
        heap[p] = heap[parent]
        hkey[p] = kp
        hpos[heap[p]] = p
        p = parent
    heap[p] = item
    hkey[p] = k
    hpos[item] = p
    return p


@kernel(inline="always")
def heap_sift_down(heap, hkey, hpos, p):
    """Move the entry at slot ``p`` down until it comes before all its children (the order of
    :func:`heap_sift_up`)."""
    n = heap.shape[0]
    item = heap[p]
    k = hkey[p]
    while True:
        first = 4 * p + 1
        if first >= n:
            break
        child = first
        ck = hkey[first]
        last = min(first + 4, n)
        # the plain minimum of the children's keys by selects (comparisons of random keys mispredict as branches);
        # only when two keys are equal or one is a nan (rare) does the order's tie rule pick the child, in a second
        # pass (a key equal to the running minimum flags every tie with the final minimum)
        rare = ck != ck
        for c in range(first + 1, last):
            kc = hkey[c]
            smaller = kc < ck
            rare |= (kc == ck) | (kc != kc)
            ck = kc if smaller else ck
            child = c if smaller else child
        if rare:
            child = first
            ck = hkey[first]
            for c in range(first + 1, last):
                if cq.entry_before(hkey[c], heap[c], ck, heap[child]):
                    ck = hkey[c]
                    child = c
        if k < ck or (not (k > ck) and cq.entry_before(k, item, ck, heap[child])):
            break  # the entry comes before its first child
        heap[p] = heap[child]
        hkey[p] = ck
        hpos[heap[p]] = p
        p = child
    heap[p] = item
    hkey[p] = k
    hpos[item] = p
    return p


@kernel(inline="always")
def heap_update(heap, hkey, hpos, i, k):
    """Give entry ``i`` the new key ``k`` and restore the heap (either direction)."""
    p = hpos[i]
    hkey[p] = k
    q = heap_sift_up(heap, hkey, hpos, p)
    if q == p:
        heap_sift_down(heap, hkey, hpos, p)


@kernel
def heap_build(heap, hkey, hpos, key):
    """Heapify all disks by ``key`` (O(N))."""
    n = heap.shape[0]
    for i in range(n):
        heap[i] = i
        hkey[i] = key[i]
        hpos[i] = i
    for p in range((n - 2) // 4, -1, -1):
        heap_sift_down(heap, hkey, hpos, p)


# ------------------------------------------------------------------------------------------------ event queue --
#: Disks per heap entry (a power of two): 8 float64 keys are one 64-byte cache line of ``dkey``.
QUEUE_GROUP = 8
QUEUE_SHIFT = 3  # log2(QUEUE_GROUP)


def queue_groups(n):
    """Number of heap entries (groups) for ``n`` disks."""
    return (n + QUEUE_GROUP - 1) // QUEUE_GROUP


@kernel(inline="always")
def group_argmin(dkey, g):
    """The first disk of group ``g`` in the queue's order: a nan key if there is one, else the smallest key (the
    lowest index on a tie, and among nans)."""
    base = g << QUEUE_SHIFT
    m = dkey[base]
    arg = base
    nan = False
    # the plain minimum (a nan never compares smaller) without branches on the data: comparisons of random keys
    # mispredict, a select does not; a nan (corrupt predictions, rare) is then looked for apart
    for c in range(base + 1, base + QUEUE_GROUP):
        kc = dkey[c]
        smaller = kc < m
        m = kc if smaller else m
        arg = c if smaller else arg
        nan |= kc != kc
    if nan and m == m:
        for c in range(base + 1, base + QUEUE_GROUP):
            if dkey[c] != dkey[c]:
                return c
    return arg


@kernel(inline="always")
def queue_set(heap, hkey, hpos, dkey, gdisk, i, k):
    """(Heap) Give disk ``i`` the event time ``k``; re-key its group in the heap if the group's key changed.

    ``gdisk[g]`` is the disk holding group g's key (:func:`group_argmin`), so a pop needs no scan. A nan key
    becomes its group's key and comes out first (the engine's main loop stops on it).
    """
    dkey[i] = k
    g = i >> QUEUE_SHIFT
    arg = group_argmin(dkey, g)
    m = dkey[arg]
    gdisk[g] = arg
    if m != hkey[hpos[g]]:  # (always true for a nan)
        heap_update(heap, hkey, hpos, g, m)


@kernel
def queue_rebuild(heap, hkey, hpos, dkey, gdisk):
    """(Heap) Recompute every group's key from ``dkey`` and heapify (O(N))."""
    groups = heap.shape[0]
    gkey = np.empty(groups)
    for g in range(groups):
        gdisk[g] = group_argmin(dkey, g)
        gkey[g] = dkey[gdisk[g]]
    heap_build(heap, hkey, hpos, gkey)


@kernel
def queue_build(heap, hkey, hpos, dkey, gdisk, key):
    """(Heap) Fill the queue from the per-disk keys ``key`` (length N; ``dkey`` is padded with ``inf``)."""
    n = key.shape[0]
    for c in range(dkey.shape[0]):
        dkey[c] = key[c] if c < n else math.inf
    queue_rebuild(heap, hkey, hpos, dkey, gdisk)


# ----------------------------------------------------------------------------------- one interface, two queues --
#: ``queue[0]``: which queue holds the groups.
QUEUE_HEAP = 0
QUEUE_CALENDAR = 1
#: Names of the queues (``Engine(queue=...)``).
QUEUE_KINDS = {"heap": QUEUE_HEAP, "calendar": QUEUE_CALENDAR}
#: Length of each kind's queue tuple. The kinds are tuples of different types, so a kernel that takes a queue is
#: compiled once per kind, and the interface below picks each kind's code when it is compiled (no run-time branch).
HEAP_FIELDS = 6  # (kind, dkey, gdisk, heap, hkey, hpos)
CALENDAR_FIELDS = 7  # (kind, dkey, gdisk, crec, chead, cf, ci)


def queue_arrays(kind, n):
    """A fresh queue tuple for ``n`` disks (all keys inf until :func:`queue_load`)::

        heap:      queue = (QUEUE_HEAP, dkey, gdisk, heap, hkey, hpos)
        calendar:  queue = (QUEUE_CALENDAR, dkey, gdisk, crec, chead, cf, ci)

    ``dkey`` float64 (8 G,) per-disk keys (padded with inf), ``gdisk`` int64 (G,) the disk holding each group's key;
    the heap's ``heap, hkey, hpos`` (G,), the calendar's ``crec`` (G, 4), ``chead`` (nb + 3,), ``cf``, ``ci``
    (:mod:`collapsecli.kernels.calendar_queue`). The Engine allocates ``dkey`` 64-byte aligned (one group, one cache
    line) and passes its own; this helper is for tests.
    """
    groups = queue_groups(n)
    dkey = np.full(groups * QUEUE_GROUP, math.inf)
    return queue_with(kind, dkey, groups)


def queue_with(kind, dkey, groups):
    """The queue tuple of :func:`queue_arrays` around a given ``dkey`` (8 G,)."""
    gdisk = np.zeros(groups, dtype=np.int64)
    if kind == QUEUE_HEAP:
        return (QUEUE_HEAP, dkey, gdisk, np.zeros(groups, dtype=np.int64), np.zeros(groups),
                np.zeros(groups, dtype=np.int64))
    if kind != QUEUE_CALENDAR:
        raise ValueError(f"unknown queue kind {kind!r}")
    nb = cq.calendar_buckets(groups)
    ci = np.zeros(cq.CAL_NI, dtype=np.int64)
    ci[cq.CI_NB] = nb
    return (QUEUE_CALENDAR, dkey, gdisk, np.zeros((groups, 4)), -np.ones(nb + 3, dtype=np.int64), np.zeros(cq.CAL_NF),
            ci)


@kernel
def _fill(dkey, key):
    """``dkey <- key`` (length N <= 8 G), the padding set to inf."""
    n = key.shape[0]
    for c in range(dkey.shape[0]):
        dkey[c] = key[c] if c < n else math.inf


# -- each kind's hot path on arrays: the main loop unpacks its queue tuple once and passes the queue's six arrays
# (``queue_parts``) to these inlined bodies. Unpacking the tuple inside each inlined body instead costs a reference
# count update of every array taken out of it at every event (0.2.0 ran at ~0.6x the engine of 23a69a6 with that).
@kernel(inline="always")
def heap_parts(queue):
    """The six arrays the heap's hot path takes: ``dkey, gdisk, heap, hkey, hpos`` and ``hpos`` again (a spare: the
    heap has three arrays of its own, the calendar four)."""
    return queue[1], queue[2], queue[3], queue[4], queue[5], queue[5]


@kernel(inline="always")
def heap_front(dkey, gdisk, heap, hkey, hpos, spare):
    return hkey[0], gdisk[heap[0]]


@kernel(inline="always")
def heap_after_front(dkey, gdisk, heap, hkey, hpos, spare, c):
    if c + 1 < heap.shape[0]:
        return gdisk[heap[c + 1]]
    return -1


@kernel(inline="always")
def heap_rekey(dkey, gdisk, heap, hkey, hpos, spare, i, k):
    queue_set(heap, hkey, hpos, dkey, gdisk, i, k)


@kernel(inline="always")
def calendar_parts(queue):
    """The six arrays the calendar's hot path takes: ``dkey, gdisk, crec, chead, cf, ci``."""
    return queue[1], queue[2], queue[3], queue[4], queue[5], queue[6]


@kernel(inline="always")
def calendar_front(dkey, gdisk, crec, chead, cf, ci):
    g = cq.calendar_top(crec, chead, cf, ci)
    return crec[g, cq.R_KEY], gdisk[g]


@kernel(inline="always")
def calendar_after_front(dkey, gdisk, crec, chead, cf, ci, c):
    if c > 0:
        return -1
    g = chead[ci[cq.CI_CUR]] if ci[cq.CI_CUR] < ci[cq.CI_NB] else -1
    if g < 0:
        return -1
    nxt = int(crec[g, cq.R_NEXT])
    return gdisk[nxt] if nxt >= 0 else -1


@kernel(inline="always")
def calendar_rekey(dkey, gdisk, crec, chead, cf, ci, i, k):
    dkey[i] = k
    g = i >> QUEUE_SHIFT
    arg = group_argmin(dkey, g)
    m = dkey[arg]
    gdisk[g] = arg
    if m != crec[g, cq.R_KEY]:  # (always true for a nan)
        cq.calendar_update(crec, chead, cf, ci, g, m)


#: The hot path of each kind by the names the engine's main loop calls (``queue_parts(queue)`` once, then
#: ``queue_front(q...)``, ``queue_after_front(q..., c)``, ``queue_rekey(q..., i, k)`` on those six arrays ``q...``):
#: the loop is compiled
#: once per kind with these names bound to its kind's inlined bodies (:func:`collapsecli.kernels.many_body.run_chunk`).
QUEUE_HOT_PATH = {
    QUEUE_HEAP: {"queue_parts": heap_parts, "queue_front": heap_front, "queue_after_front": heap_after_front,
                 "queue_rekey": heap_rekey},
    QUEUE_CALENDAR: {"queue_parts": calendar_parts, "queue_front": calendar_front,
                     "queue_after_front": calendar_after_front, "queue_rekey": calendar_rekey},
}


# -- each kind on its queue tuple (Python callers, the overloads below) --
@kernel
def heap_queue_top(queue):
    _, dkey, gdisk, heap, hkey, hpos = queue
    return heap_front(dkey, gdisk, heap, hkey, hpos, hpos)


@kernel
def heap_queue_after_top(queue, c):
    _, dkey, gdisk, heap, hkey, hpos = queue
    return heap_after_front(dkey, gdisk, heap, hkey, hpos, hpos, c)


@kernel
def heap_queue_update(queue, i, k):
    _, dkey, gdisk, heap, hkey, hpos = queue
    heap_rekey(dkey, gdisk, heap, hkey, hpos, hpos, i, k)


@kernel
def heap_queue_refresh(queue):
    _, dkey, gdisk, heap, hkey, hpos = queue
    queue_rebuild(heap, hkey, hpos, dkey, gdisk)


@kernel
def heap_queue_load(queue, key):
    _fill(queue[1], key)
    heap_queue_refresh(queue)


@kernel
def calendar_queue_top(queue):
    _, dkey, gdisk, crec, chead, cf, ci = queue
    return calendar_front(dkey, gdisk, crec, chead, cf, ci)


@kernel
def calendar_queue_after_top(queue, c):
    _, dkey, gdisk, crec, chead, cf, ci = queue
    return calendar_after_front(dkey, gdisk, crec, chead, cf, ci, c)


@kernel
def calendar_queue_update(queue, i, k):
    _, dkey, gdisk, crec, chead, cf, ci = queue
    calendar_rekey(dkey, gdisk, crec, chead, cf, ci, i, k)


@kernel
def calendar_queue_refresh(queue):
    _, dkey, gdisk, crec, chead, cf, ci = queue
    groups = gdisk.shape[0]
    gkey = np.empty(groups)
    for g in range(groups):
        gdisk[g] = group_argmin(dkey, g)
        gkey[g] = dkey[gdisk[g]]
    cq.calendar_build(crec, chead, cf, ci, gkey)


@kernel
def calendar_queue_load(queue, key):
    _fill(queue[1], key)
    calendar_queue_refresh(queue)


# -- the interface: called from Python it dispatches on ``queue[0]``; compiled, on the tuple's type --
def queue_top(queue):
    """The next event: ``(time, disk)`` of the front entry in the queue's order (nan first; ``(inf, any)`` when no
    disk has an event)."""
    return (heap_queue_top if queue[0] == QUEUE_HEAP else calendar_queue_top)(queue)


def queue_after_top(queue, c):
    """A disk likely to have one of the next events after the front one (``c = 0 .. HEAP_ARITY - 1``; -1: none),
    for prefetching: the heap's root children, or the calendar front's successor in its bucket."""
    return (heap_queue_after_top if queue[0] == QUEUE_HEAP else calendar_queue_after_top)(queue, c)


def queue_update(queue, i, k):
    """Give disk ``i`` the event time ``k`` (re-keying its group when the group's key changes)."""
    (heap_queue_update if queue[0] == QUEUE_HEAP else calendar_queue_update)(queue, i, k)


def queue_refresh(queue):
    """Rebuild the queue from its own ``dkey`` (after the keys were shifted or scaled all together)."""
    (heap_queue_refresh if queue[0] == QUEUE_HEAP else calendar_queue_refresh)(queue)


def queue_load(queue, key):
    """Fill the queue from the per-disk keys ``key`` (length N <= 8 G; the rest of ``dkey`` is set to inf)."""
    (heap_queue_load if queue[0] == QUEUE_HEAP else calendar_queue_load)(queue, key)


def queue_shift(queue, now, f):
    """Move the time origin to ``now`` and divide every time by ``f`` (see :func:`heap_queue_shift`)."""
    (heap_queue_shift if queue[0] == QUEUE_HEAP else calendar_queue_shift)(queue, now, f)



#: The smallest normal float64: a key divided by the rescaling factor below it may have been rounded.
_TINY = 2.2250738585072014e-308


@kernel(inline="always")
def shift_keeps_order(k, now, r):
    """Whether ``r = fl(k - now)`` keeps ``k`` strictly apart from every other key >= ``now`` (``now >= 0``).

    For keys ``a < b`` with ``b > a >= now >= 0``, ``fl(a - now) == fl(b - now)`` needs both roundings to be exact
    ties (the exact difference half-way between two floats), and ``b`` the float right after ``a``. So a key whose
    rounding was no tie (checked with the exact error of the subtraction, two-sum: a tie's error is half the spacing
    of the floats at ``r``) cannot have merged with another. False for a finite key below ``now`` (the argument does
    not cover it). Keys inf, -inf and nan keep their places.
    """
    if not (-math.inf < k < math.inf):
        return True
    if not (k >= now):
        return False
    back = r - k
    err = (k - (r - back)) + (-now - back)
    if err == 0.0:
        return True
    mant, _ = math.frexp(err)
    if mant != 0.5 and mant != -0.5:
        return True
    toward = np.nextafter(r, math.inf) if err > 0.0 else np.nextafter(r, -math.inf)
    return abs(toward - r) != 2.0 * abs(err)


@kernel(inline="always")
def _shifted(k, now, f):
    """``((k - now) / f, tie, tiny)``: the shifted key, whether its rounding may have merged it with another key
    (:func:`shift_keeps_order`), whether the division by ``f`` went below the normal range (may have rounded)."""
    r = k - now
    tie = not shift_keeps_order(k, now, r)
    tiny = False
    if f != 1.0:
        r /= f
        tiny = r != 0.0 and abs(r) < _TINY
    return r, tie, tiny


@kernel(inline="always")
def _shift_keys(dkey, now, f):
    """``dkey <- (dkey - now) / f``; False if a result went below the normal range (the queue must be rebuilt)."""
    ok = now >= 0.0
    for c in range(dkey.shape[0]):
        r, tie, tiny = _shifted(dkey[c], now, f)
        dkey[c] = r
        if tiny:
            ok = False
    return ok


@kernel
def heap_queue_shift(queue, now, f):
    """Move the time origin to ``now`` and divide every time by ``f`` (a power of two >= 1; 1: no rescaling):
    ``key <- (key - now) / f`` for every disk (the same two roundings as the engine's ``P_KEY``).

    Both steps are monotone, so the queue is shifted in place (the heap's keys; the calendar's keys and window,
    moving the few entries whose bucket changed by rounding: :func:`calendar_queue_shift`), O(G) without sorting.
    Two keys can become equal only by rounding ties (:func:`shift_keeps_order`); for each key whose rounding was a
    tie the queue checks its neighbours in the queue's order (heap parent, next in its bucket; the group's other
    disks) and, if equal keys are now out of the tie order, rebuilds (:func:`queue_refresh`), as for ``now < 0`` or a
    result below the normal range. Either way the queue is then exactly a queue of the shifted keys.
    """
    _, dkey, gdisk, heap, hkey, hpos = queue
    ok = _shift_keys(dkey, now, f)
    if ok:
        for p in range(hkey.shape[0]):  # parents before children: a parent's key is already shifted
            r, tie, tiny = _shifted(hkey[p], now, f)
            hkey[p] = r
            if tie:
                g = heap[p]
                gdisk[g] = group_argmin(dkey, g)
                if p > 0:
                    parent = (p - 1) >> 2
                    if hkey[parent] == r and heap[parent] > g:
                        ok = False
    if not ok:
        heap_queue_refresh(queue)


@kernel
def calendar_queue_shift(queue, now, f):
    """The calendar's :func:`heap_queue_shift` (its keys and its window shifted in place)."""
    _, dkey, gdisk, crec, chead, cf, ci = queue
    ok = _shift_keys(dkey, now, f)
    if not (cf[cq.CF_INV_W] * f < math.inf):
        ok = False
    if ok:
        tied = np.zeros(crec.shape[0], dtype=np.bool_)
        for g in range(crec.shape[0]):
            r, tie, tiny = _shifted(crec[g, cq.R_KEY], now, f)
            crec[g, cq.R_KEY] = r
            if tie:
                tied[g] = True
                gdisk[g] = group_argmin(dkey, g)
        cq.calendar_shifted(crec, chead, cf, ci, now, f)
        for g in range(crec.shape[0]):
            if tied[g]:
                q = int(crec[g, cq.R_NEXT])
                if q >= 0 and q < g and crec[q, cq.R_KEY] == crec[g, cq.R_KEY]:
                    ok = False
    if not ok:
        calendar_queue_refresh(queue)


# ------------------------------------------------------------------------ the interface, chosen when compiled --
def _compile_by_kind(generic, heap_version, calendar_version):
    """Let compiled code calling ``generic(queue, ...)`` get the queue's own version, chosen by the queue tuple's
    type when the caller is compiled (numba ``overload``): no run-time branch on the kind, and only that kind's
    code in the caller. Not inlined (for kernels other than the main loop: build, re-origin, tests): numba 0.68's
    typed inlining of an overload mixed up the variables of two inlined queue bodies in one loop (wrong events), so
    the main loop's hot path is bound by name instead (:data:`QUEUE_HOT_PATH`)."""
    @functools.wraps(generic)  # numba checks that the versions' arguments are the generic's
    def typer(queue, *args):
        version = heap_version if len(queue) == HEAP_FIELDS else calendar_version
        return version.py_func

    options = {key: value for key, value in JIT_OPTIONS.items() if key != "cache"}  # (the caller is cached)
    overload(generic, jit_options=options)(typer)


if not jit_disabled():
    from numba.extending import overload

    for _generic, _heap, _calendar in ((queue_top, heap_queue_top, calendar_queue_top),
                                       (queue_after_top, heap_queue_after_top, calendar_queue_after_top),
                                       (queue_update, heap_queue_update, calendar_queue_update),
                                       (queue_refresh, heap_queue_refresh, calendar_queue_refresh),
                                       (queue_load, heap_queue_load, calendar_queue_load),
                                       (queue_shift, heap_queue_shift, calendar_queue_shift)):
        _compile_by_kind(_generic, _heap, _calendar)
