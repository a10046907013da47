"""Cells, cell lists and the event predictions of one disk: the geometry half of the many-body engine (numba).

The state layout (columns of ``P`` and ``Q``), the conventions and the algorithm are described in
:mod:`collapsecli.kernels.many_body`, whose main loop inlines these bodies (and re-exports the public names). A disk's
next events are its earliest collision over the 3 x 3 cells around it (or, after a cell crossing, over the 3 cells
newly adjacent) and its next cell crossing; the pair collision time is
:func:`collapsecli.kernels.collision.collision_time`. Cells are ``cx + M cy`` in an ``M x M`` periodic grid of
side ``s > 2``; positions are cell-local.
"""

import math

import numpy as np

from collapsecli.kernels.collision import collision_time
from collapsecli.kernels.jit import jit_disabled, kernel

# -- columns of P (float64) and Q (int64): the layout of :mod:`collapsecli.kernels.many_body` ---------------------
P_XL, P_YL, P_VX, P_VY, P_TP, P_CT, P_XT, P_KEY = 0, 1, 2, 3, 4, 5, 6, 7
Q_CX, Q_CY, Q_NCOLL, Q_CP, Q_CC, Q_XD, Q_NXT, Q_PRV = 0, 1, 2, 3, 4, 5, 6, 7
#: "No disk" (a disk index of -1), an int64 so that a kernel called with it compiles once for int64 (numba
#: compiles a callee once per literal value it is called with: a bare -1 would be a second specialization).
NO_DISK = np.int64(-1)


# ---------------------------------------------------------------------------------------------- prefetching --
# Beyond N ~ 10^4 the disks' rows and the cell heads no longer fit in the core's L2 cache, and an event is a chain
# of dependent cache misses (disk -> partner -> cells -> neighbours). Where the code knows an address well before
# it needs the data - the partner's cells while the first disk is being handled, the cells entered by a crossing
# while the cell lists are being relinked - it asks for the cache line early, so that the misses overlap.
# A prefetch is only a hint: it changes no value and no result.
if jit_disabled():
    def prefetch(array, index):
        """(Without numba: nothing to do.)"""
else:
    from llvmlite import ir as _ir
    from numba import types as _types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic as _intrinsic

    @_intrinsic
    def prefetch(typingctx, array, index):
        """Hint the CPU to load the cache line of element ``index`` (flat, C order) of ``array`` (llvm.prefetch)."""
        if not (isinstance(array, _types.Array) and array.layout == "C" and isinstance(index, _types.Integer)):
            return None

        def codegen(context, builder, signature, args):
            ary = context.make_array(signature.args[0])(context, builder, args[0])
            i8p = _ir.IntType(8).as_pointer()
            i32 = _ir.IntType(32)
            fn = _cgutils.get_or_insert_function(
                builder.module, _ir.FunctionType(_ir.VoidType(), [i8p, i32, i32, i32]), "llvm.prefetch.p0i8")
            address = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
            builder.call(fn, [address, i32(0), i32(3), i32(1)])  # read, keep in all cache levels, data cache
            return context.get_dummy_value()

        return _types.void(array, index), codegen


@kernel(inline="always")
def wrap_cell(g, m):
    """Periodic cell index: ``g`` in -1..m (a neighbour of a cell 0..m-1) mapped into 0..m-1."""
    if g < 0:
        return g + m
    if g >= m:
        return g - m
    return g


@kernel(inline="always")
def image_offset(d, m):
    """Minimum-image cell offset: a difference ``d`` of cell indices of neighbours mapped into -1..1 (m cells)."""
    if d > 1:
        return d - m
    if d < -1:
        return d + m
    return d


@kernel(inline="always")
def prefetch_cells(head, m, cx, cy):
    """Prefetch the cell heads of the 3 x 3 block around cell ``(cx, cy)`` (3 rows of 3 neighbouring cells)."""
    left = cx - 1 if cx > 0 else m - 1
    right = cx + 1 if cx + 1 < m else 0
    for b in range(-1, 2):
        gy = wrap_cell(cy + b, m)
        prefetch(head, left + m * gy)
        prefetch(head, right + m * gy)


# ------------------------------------------------------------------------------------------------- cell lists --
@kernel(inline="always")
def link_disk(head, Q, c, i):
    first = head[c]
    Q[i, Q_NXT] = first
    Q[i, Q_PRV] = -1
    if first >= 0:
        Q[first, Q_PRV] = i
    head[c] = i


@kernel(inline="always")
def unlink_disk(head, Q, c, i):
    a = Q[i, Q_PRV]
    b = Q[i, Q_NXT]
    if a >= 0:
        Q[a, Q_NXT] = b
    else:
        head[c] = b
    if b >= 0:
        Q[b, Q_PRV] = a


# ---------------------------------------------------------------------------------------------------- predict --
@kernel(inline="always")
def _crossing(i, now, P, Q, s):
    """Next cell crossing of disk i (already advanced to ``now``): time into ``P[i, P_XT]``, direction into ``Q[i, Q_XD]``."""
    tx = math.inf
    dirx = 0
    if P[i, P_VX] > 0.0:
        tx = (s - P[i, P_XL]) / P[i, P_VX]
    elif P[i, P_VX] < 0.0:
        tx = -P[i, P_XL] / P[i, P_VX]
        dirx = 1
    ty = math.inf
    diry = 2
    if P[i, P_VY] > 0.0:
        ty = (s - P[i, P_YL]) / P[i, P_VY]
    elif P[i, P_VY] < 0.0:
        ty = -P[i, P_YL] / P[i, P_VY]
        diry = 3
    # A disk a round-off outside its cell would get a negative time: cross at once.
    if tx < 0.0:
        tx = 0.0
    if ty < 0.0:
        ty = 0.0
    if tx <= ty:
        P[i, P_XT] = now + tx
        Q[i, Q_XD] = dirx
    else:
        P[i, P_XT] = now + ty
        Q[i, Q_XD] = diry


#: Cheap miss test of :func:`_surely_missing`: relative margin on the naive discriminant (2^-44 = 256 eps).
MISS_MARGIN = 2.0 ** -44


@kernel(inline="always")
def _surely_missing(b, r2, v2):
    """True if an approaching pair (``b = dx.dv < 0``, ``r2 = |dx|^2``, ``v2 = |dv|^2``, all naive float64) surely
    misses: the naive discriminant ``D = b^2 - v2 (r2 - 4)`` is below ``-MISS_MARGIN v2 (r2 + 4)``.

    Most approaching pairs of the 9 cells miss, and :func:`collision_time` judges every miss with its compensated
    :func:`~collapsecli.kernels.collision.graze_discriminant`. Round-off of the naive D, with u = 2^-53 and
    ``|b| <= sqrt(r2 v2)`` (Cauchy-Schwarz): ``b`` (2 products, 1 sum) is off by <= 2u sqrt(r2 v2), so ``b^2`` by
    <= 5u r2 v2; ``r2 - 4`` by <= 3u (r2 + 4); ``v2`` by <= 2u v2, so ``v2 (r2 - 4)`` by <= 6u v2 (r2 + 4); the
    final difference adds <= 2u v2 (r2 + 4). In all <= 13u = 6.5 eps times ``v2 (r2 + 4)``, far below the margin
    256 eps: a naive D below it means an exact D < 0 for the float data, whose compensated value is negative too,
    so :func:`collision_time` would return inf. Skipping those pairs changes no prediction (the bounds assume no
    underflow, |dv| > ~1e-150, as the Dekker products of the compensated forms do). A non-finite D compares False:
    such pairs go to :func:`collision_time` as before.
    """
    return b * b - v2 * (r2 - 4.0) < -MISS_MARGIN * (v2 * (r2 + 4.0))


@kernel(inline="always")
def _scan_cell(i, c, ox, oy, now, xi, yi, vxi, vyi, P, head, Q, best, partner):
    """Earliest collision of disk i (at ``xi, yi`` at time ``now``) with the disks of cell ``c`` (offset ox, oy)."""
    k = head[c]
    while k >= 0:
        if k != i:
            dtk = now - P[k, P_TP]
            dx = (P[k, P_XL] + P[k, P_VX] * dtk - xi) + ox
            dy = (P[k, P_YL] + P[k, P_VY] * dtk - yi) + oy
            dvx = P[k, P_VX] - vxi
            dvy = P[k, P_VY] - vyi
            b = dx * dvx + dy * dvy
            # receding (b >= 0) or surely missing: no collision; collision_time would return inf for both
            if b < 0.0 and not _surely_missing(b, dx * dx + dy * dy, dvx * dvx + dvy * dvy):
                tc = collision_time(dx, dy, dvx, dvy)
                if tc < best:
                    best = tc
                    partner = k
        k = Q[k, Q_NXT]
    return best, partner


@kernel(inline="always")
def predict_events(i, full, direction, now, m, s, P, Q, head):
    """Next events of disk i (advanced to ``now``): its best collision prediction and its next crossing; sets
    ``P[i, P_KEY]``.

    ``full``: over its 3 x 3 cells. Otherwise disk i has just entered a new cell moving in ``direction``: only the
    3 newly adjacent cells are scanned. The kept prediction ``ct`` was the earliest over the old 3 x 3 block, which
    contains the overlap of old and new blocks; if it has been invalidated meanwhile it pops early and is then
    recomputed in full. (One function for both, so that the main loop inlines one body: a shorter compile. The
    loops keep constant bounds: with bounds set per case the scan was 14% slower.)
    """
    xi = P[i, P_XL]
    yi = P[i, P_YL]
    vxi = P[i, P_VX]
    vyi = P[i, P_VY]
    partner = NO_DISK
    if full:
        best = math.inf
        for a in range(-1, 2):
            gx = wrap_cell(Q[i, Q_CX] + a, m)
            for b in range(-1, 2):
                gy = wrap_cell(Q[i, Q_CY] + b, m)
                best, partner = _scan_cell(i, gx + m * gy, a * s, b * s, now, xi, yi, vxi, vyi, P, head, Q, best,
                                           partner)
    else:
        best = P[i, P_CT] - now
        for q in range(-1, 2):
            if direction < 2:
                a = 1 if direction == 0 else -1
                b = q
            else:
                a = q
                b = 1 if direction == 2 else -1
            gx = wrap_cell(Q[i, Q_CX] + a, m)
            gy = wrap_cell(Q[i, Q_CY] + b, m)
            best, partner = _scan_cell(i, gx + m * gy, a * s, b * s, now, xi, yi, vxi, vyi, P, head, Q, best,
                                       partner)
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


@kernel(inline="always")
def predict_full(i, now, m, s, P, Q, head):
    """All next events of disk i (advanced to ``now``) over its 3 x 3 cells, and its next crossing; sets ``P[i, P_KEY]``."""
    predict_events(i, True, 0, now, m, s, P, Q, head)
