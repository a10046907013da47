"""A calendar queue over the event queue's groups (numba): buckets of equal time width instead of a heap.

The alternative to the grouped 4-ary heap of :mod:`collapsecli.kernels.event_queue`, behind the same interface
(``queue_top`` / ``queue_set`` / ``queue_build`` / ``queue_reorigin`` there). It holds one entry per group of
:data:`~collapsecli.kernels.event_queue.QUEUE_GROUP` disks, keyed by the group's smallest key, and yields them
in the queue's strict total order (:func:`entry_before`: nan first, then by key, then by group index), so it
gives the heap's event sequence exactly.

Layout (Brown, Comm. ACM 31, 1220 (1988); the two-level form of Paul, J. Comput. Phys. 221, 615 (2007)):

- a **window** of ``nb`` buckets (a power of two) of width ``w`` starting at time ``t0``: bucket ``b`` holds the
  entries with ``floor((key - t0) / w) == b``, as a doubly linked list sorted in the total order. The current
  bucket ``cur`` is the first that may be non-empty; the front of the queue is the head of the first non-empty
  bucket from ``cur`` on. A key below the current bucket (a past time, ``-inf``) goes into the current bucket, so it
  surfaces at once (the engine then stops with PRECISION_LOST);
- **far** (slot ``nb``): finite keys beyond the window, unsorted. When the window runs empty the far entries are
  spread over a new window that starts at their smallest key (a "year" change);
- **never** (slot ``nb + 1``): ``+inf`` keys (no event), unsorted; **nans** (slot ``nb + 2``), sorted by group.
  A nan comes out before everything else, so the engine's main loop sees it at the next pop.

Why it is exact: the bucket index ``x(key) = (key - t0) * (1 / w)`` is computed in IEEE arithmetic, where both the
subtraction and the product by a positive number are monotone, so ``x(a) < x(b)`` implies ``a < b``: every entry of
a lower bucket comes before every entry of a higher one (and before far, never), and within a bucket the list is
sorted. Equal keys always share a bucket. The width only decides speed, never order.

Resize rule: at every build and window start the width is set from the entries the window will hold, ``w =``
:data:`POPS_PER_BUCKET` ``x (mean lead time) / (entries)`` - by Little's law (mean lead) / (entries) is the mean
time between pops, so about ``POPS_PER_BUCKET`` entries come out of each bucket, and the window of ``nb >=``
:data:`BUCKETS_PER_GROUP` ``x G`` buckets spans about ``POPS_PER_BUCKET x BUCKETS_PER_GROUP`` mean lead times (a
few per cent of the entries go far). Windows start every ~``nb x POPS_PER_BUCKET`` pops, so the width follows a
cooling gas. A re-origin of the engine shifts every key; :func:`calendar_shifted` moves the window with them
(O(G), no sorting) and the few entries that rounding put into another bucket.

Arrays (owned by the Engine; ``G`` groups):

- ``crec`` float64 (G, 4): per group its key, the next and previous group in its list (-1: none) and its slot,
  the three integers stored exactly as floats so that an entry is one 32-byte record (half a cache line);
- ``chead`` int64 (nb + 3,): first group of each bucket, of far, never and nans (-1: empty);
- ``cf`` float64 (CAL_NF,): ``t0``, ``1 / w``, ``w``; ``ci`` int64 (CAL_NI,): ``cur``, ``nb``, and counters of
  rebuilds, window starts, in-place shifts and entries those moved (for tests and the benchmark).

Times are engine times (those of ``dkey``).
"""

import math

from collapsecli.kernels.jit import kernel

# -- columns of crec ------------------------------------------------------------------------------------------------
R_KEY, R_NEXT, R_PREV, R_SLOT = 0, 1, 2, 3
# -- cf (float64) and ci (int64) -----------------------------------------------------------------------------------
CF_T0, CF_INV_W, CF_W = 0, 1, 2
CAL_NF = 3
CI_CUR, CI_NB, CI_BUILDS, CI_YEARS, CI_SHIFTS, CI_MOVED = 0, 1, 2, 3, 4, 5
CAL_NI = 6

#: Buckets per group (the window has the next power of two >= this many times G buckets): with the width below
#: the window spans ~ POPS_PER_BUCKET x BUCKETS_PER_GROUP = 4 mean lead times, so only ~ e^-4 of the entries of a
#: memoryless queue lie beyond it, and the bucket heads (8 bytes each, 2 bytes per disk) stay small.
BUCKETS_PER_GROUP = 2
#: Entries popped per bucket on average: 2 keeps a bucket's sorted list one or two entries long (the sorted
#: insertion walks it) while empty buckets, skipped by a sequential scan of ``chead``, stay a minority.
POPS_PER_BUCKET = 2.0
#: Smallest number of buckets (tiny systems).
MIN_BUCKETS = 16


def calendar_buckets(groups):
    """Window size ``nb`` for ``groups`` entries: the power of two >= BUCKETS_PER_GROUP x groups (>= MIN_BUCKETS)."""
    nb = MIN_BUCKETS
    while nb < BUCKETS_PER_GROUP * groups:
        nb *= 2
    return nb


@kernel(inline="always")
def entry_before(ka, ga, kb, gb):
    """The queue's strict total order: does entry (key ``ka``, group ``ga``) come before (``kb``, ``gb``)?

    nan first (the lower group first among nans), then the smaller key, then the lower group on equal keys.
    """
    if ka < kb:
        return True
    if ka > kb:  # (the common case: one comparison more only for an equal key or a nan)
        return False
    if ka == kb:
        return ga < gb
    if ka != ka:
        return kb == kb or ga < gb
    return False


@kernel(inline="always")
def _slot(cf, ci, k):
    """Slot of key ``k``: a window bucket, far (nb), never (nb + 1) or nans (nb + 2)."""
    nb = ci[CI_NB]
    if k != k:
        return nb + 2
    cur = ci[CI_CUR]
    x = (k - cf[CF_T0]) * cf[CF_INV_W]
    if x < cur:  # -inf, or a time before the current bucket (corrupt): the current bucket, so it surfaces now
        return cur  # (cur == nb after the window ran empty: far, which is then the next window)
    if x < nb:
        return int(x)
    if k == math.inf:
        return nb + 1
    return nb


@kernel(inline="always")
def _unlink(crec, chead, g):
    p = int(crec[g, R_PREV])
    q = int(crec[g, R_NEXT])
    if p >= 0:
        crec[p, R_NEXT] = q
    else:
        chead[int(crec[g, R_SLOT])] = q
    if q >= 0:
        crec[q, R_PREV] = p


@kernel(inline="always")
def _push_front(crec, chead, g, slot):
    """Link group g at the front of an unsorted list (far, never)."""
    first = chead[slot]
    crec[g, R_SLOT] = slot
    crec[g, R_PREV] = -1
    crec[g, R_NEXT] = first
    if first >= 0:
        crec[first, R_PREV] = g
    chead[slot] = g


@kernel(inline="always")
def _insert_sorted(crec, chead, g, k, slot):
    """Link group g (key ``k``, already in ``crec``) into the sorted list of ``slot`` (a bucket or nans)."""
    prev = -1
    e = chead[slot]
    while e >= 0 and entry_before(crec[e, R_KEY], e, k, g):
        prev = e
        e = int(crec[e, R_NEXT])
    crec[g, R_SLOT] = slot
    crec[g, R_PREV] = prev
    crec[g, R_NEXT] = e
    if prev >= 0:
        crec[prev, R_NEXT] = g
    else:
        chead[slot] = g
    if e >= 0:
        crec[e, R_PREV] = g


@kernel(inline="always")
def _place(crec, chead, cf, ci, g, k):
    """Put group g with key ``k`` into its slot (g is in no list)."""
    crec[g, R_KEY] = k
    slot = _slot(cf, ci, k)
    if slot == ci[CI_NB] or slot == ci[CI_NB] + 1:
        _push_front(crec, chead, g, slot)
    else:
        _insert_sorted(crec, chead, g, k, slot)


@kernel(inline="always")
def calendar_update(crec, chead, cf, ci, g, k):
    """Give group g the key ``k`` (its place in the order may change)."""
    old = int(crec[g, R_SLOT])
    slot = _slot(cf, ci, k)
    if slot == old:
        nb = ci[CI_NB]
        if slot == nb or slot == nb + 1:  # unsorted lists: the key alone changes
            crec[g, R_KEY] = k
            return
        p = int(crec[g, R_PREV])
        q = int(crec[g, R_NEXT])
        if (p < 0 or entry_before(crec[p, R_KEY], p, k, g)) and (q < 0 or entry_before(k, g, crec[q, R_KEY], q)):
            crec[g, R_KEY] = k  # still between its neighbours
            return
    _unlink(crec, chead, g)
    _place(crec, chead, cf, ci, g, k)


@kernel(inline="always")
def _start_window(cf, ci, t_min, lead, count):
    """Open a window at ``t_min`` for ``count`` entries above -inf with summed lead ``lead`` (resize rule)."""
    width = POPS_PER_BUCKET * (lead / count) / count if count > 0 else 1.0
    if not (width > 0.0 and width < math.inf):  # all keys equal, or a spread beyond the float range
        width = 1.0
    inv = 1.0 / width
    if not (inv < math.inf):  # a subnormal width: any finite width keeps the order
        width = 1.0
        inv = 1.0
    # The smallest key lands in bucket 0 ((t_min - t_min) * inv = 0, -inf in the current bucket), so a year
    # change always moves an entry into the window.
    cf[CF_T0] = t_min
    cf[CF_W] = width
    cf[CF_INV_W] = inv
    ci[CI_CUR] = 0
    ci[CI_YEARS] += 1


@kernel
def _new_window(crec, chead, cf, ci):
    """Spread the far entries over a new window starting at their smallest key, its width by the resize rule."""
    nb = ci[CI_NB]
    far = nb
    count = 0  # entries above -inf
    minus_inf = False
    t_min = math.inf
    e = chead[far]
    while e >= 0:
        k = crec[e, R_KEY]
        if k > -math.inf:
            count += 1
            if k < t_min:
                t_min = k
        else:
            minus_inf = True
        e = int(crec[e, R_NEXT])
    if count == 0 and not minus_inf:
        return
    if count == 0:
        t_min = 0.0
    lead = 0.0
    e = chead[far]
    while e >= 0:
        k = crec[e, R_KEY]
        if k > -math.inf:
            lead += k - t_min
        e = int(crec[e, R_NEXT])
    _start_window(cf, ci, t_min, lead, count)
    e = chead[far]
    while e >= 0:
        nxt = int(crec[e, R_NEXT])
        k = crec[e, R_KEY]
        slot = _slot(cf, ci, k)
        if slot != far:
            _unlink(crec, chead, e)
            _insert_sorted(crec, chead, e, k, slot)
        e = nxt


@kernel(inline="always")
def calendar_top(crec, chead, cf, ci):
    """The group at the front of the queue (advancing the current bucket; a year change when the window is
    empty); -1 if the queue has no entries. Among +inf keys only (no event at all) the lowest group."""
    nb = ci[CI_NB]
    if chead[nb + 2] >= 0:
        return chead[nb + 2]
    cur = ci[CI_CUR]
    while True:
        while cur < nb and chead[cur] < 0:
            cur += 1
        ci[CI_CUR] = cur
        if cur < nb:
            return chead[cur]
        if chead[nb] < 0:
            break
        _new_window(crec, chead, cf, ci)
        cur = ci[CI_CUR]
    best = chead[nb + 1]
    e = best
    while e >= 0:
        if e < best:
            best = e
        e = int(crec[e, R_NEXT])
    return best


@kernel
def calendar_build(crec, chead, cf, ci, gkey):
    """(Re)build the calendar from the group keys ``gkey`` (G,): a window over all entries above -inf, then every
    entry into its slot (two passes over the groups in order, one placement each)."""
    nb = ci[CI_NB]
    for c in range(chead.shape[0]):
        chead[c] = -1
    ci[CI_BUILDS] += 1
    count = 0
    minus_inf = False
    t_min = math.inf
    ref = math.nan  # the first finite key: lead sums relative to it lose no digits to a large time origin
    shifted = 0.0
    for g in range(gkey.shape[0]):
        k = gkey[g]
        if -math.inf < k < math.inf:
            if count == 0:
                ref = k
            count += 1
            shifted += k - ref
            if k < t_min:
                t_min = k
        elif k == -math.inf:
            minus_inf = True
    if count > 0 or minus_inf:
        if count == 0:
            t_min = 0.0
        _start_window(cf, ci, t_min, shifted - count * (t_min - ref) if count > 0 else 0.0, count)
    else:
        ci[CI_CUR] = nb  # no finite key: the window stays empty
    for g in range(gkey.shape[0] - 1, -1, -1):  # descending: equal keys and the unsorted lists end up ascending
        k = gkey[g]
        crec[g, R_KEY] = k
        _place(crec, chead, cf, ci, g, k)


@kernel
def calendar_shifted(crec, chead, cf, ci, now, f):
    """After every key was shifted to ``(key - now) / f`` in place (a monotone map): move the window the same way
    and put the few entries whose bucket changed by rounding where the new window says.

    The lists stay sorted except where two keys became equal (the caller checks those), so only the bucket formula
    has to hold again for every entry; that is what makes the queue exact (module docstring).
    """
    cf[CF_T0] = (cf[CF_T0] - now) / f
    cf[CF_INV_W] *= f
    cf[CF_W] /= f
    ci[CI_SHIFTS] += 1
    for g in range(crec.shape[0]):
        k = crec[g, R_KEY]
        if _slot(cf, ci, k) != int(crec[g, R_SLOT]):
            ci[CI_MOVED] += 1
            _unlink(crec, chead, g)
            _place(crec, chead, cf, ci, g, k)
