"""The isolated cluster continued on the precision ladder: the mpmath twin, the compiled double-double rung, the depth
test, the accumulation point and horizon.

Part of :mod:`collapsecli.core.many_body.verify` (see its docstring for the method).
"""

from __future__ import annotations

import heapq
import math
import mpmath
import numpy as np

from dataclasses import dataclass
from typing import Optional
from collapsecli.core.collision import collide_twin, collision_time_twin, contact_excess_twin, sqrt
from collapsecli.core import double_double as cdd
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import cluster_dd as kcl
from collapsecli.kernels import status as codes
from collapsecli.core.many_body.verify.constants import (RESOLVED_GAP, MAX_TIME_RATIO, SETTLE_DECADES, SETTLE_RTOL,
                                                         SETTLE_SLACK, DEFAULT_VERIFY_MAX_COLLISIONS, CONTACT_ULPS,
                                                         INPUT_CONTACT_TOL, DD_CHUNK)
from collapsecli.core.many_body.verify.snapshots import check_deadline
from collapsecli.core.many_body.verify.cluster import Cluster


@dataclass
class IsolatedRun:
    """Outcome of :func:`run_isolated` (in the run's own units: unit largest relative speed).

    status: 'flew_apart' (no pair approaches), 'settled' (the depth was reached with a settled tail), 'deep'
    (the deepest gap was reached unsettled), 'max_collisions' (the work cap) or 'precision_lost'.
    gaps: the criterion gap of every collision (float); pairs: (k, l) cluster indices; times: the time of every
    collision (float, from the start); time: elapsed run time (in the run's arithmetic);
    x, y, vx, vy, w: the final state in the run's arithmetic; worst_contact: largest |gap| at a contact;
    resolved_time: the time of the first event (or the start) after the deepest deep collision (criterion gap below
    RESOLVED_GAP) after which no deep collision is pending (:func:`deep_pending`; nan if never reached);
    max_speed: the largest |v| of a disk over the run;
    settle_keys: the collisions (indices) of the three passages the settling test compared, when settled.
    """

    status: str
    gaps: list
    pairs: list
    times: list
    time: object
    x: list
    y: list
    vx: list
    vy: list
    w: list
    worst_contact: float
    settled_at: float = math.nan
    per_decade: float = math.nan
    resolved_time: float = math.nan
    max_speed: float = math.nan
    settle_keys: tuple = ()


def settled_rate(passages: dict, decade: int, span: int = SETTLE_DECADES) -> Optional[float]:
    """Collisions per decade over the last ``span`` decades before ``decade`` if the two halves agree (settled),
    else None. ``passages[m]``: the collision at which the criterion gap first fell below 10^-m."""
    half = span // 2
    keys = (decade - 2 * half, decade - half, decade)
    if any(k not in passages for k in keys):
        return None
    older = passages[keys[1]] - passages[keys[0]]
    newer = passages[keys[2]] - passages[keys[1]]
    if older <= 0 or newer <= 0:
        return None
    if abs(newer - older) > SETTLE_RTOL * older + SETTLE_SLACK:
        return None
    return (older + newer) / (2.0 * half)


class DepthWatch:
    """The depth test of an isolated run, fed the criterion gap of every collision in order: :meth:`feed` says
    'settled' at the first collision at or below ``verify_gap`` where :func:`settled_rate` holds (the rate is
    then :attr:`rate`), 'deep' once ``deep_gap`` is passed unsettled, else None."""

    def __init__(self, verify_gap: float, deep_gap: float):
        self.passages: dict = {}
        self.reached = -1  # the deepest decade passed so far
        self.target = -math.log10(verify_gap)
        self.deep = -math.log10(deep_gap)
        self.rate = math.nan
        self.keys: tuple = ()

    def feed(self, gap: float, index: int) -> Optional[str]:
        if not 0.0 < gap < 1.0:
            return None
        decade = math.floor(-math.log10(gap))
        for m in range(self.reached + 1, decade + 1):  # the decades first passed now
            self.passages[m] = index
        self.reached = max(self.reached, decade)
        if decade < self.target:
            return None
        rate = settled_rate(self.passages, decade)
        if rate is not None:
            self.rate = rate
            half = SETTLE_DECADES // 2
            self.keys = tuple(self.passages[m] for m in (decade - 2 * half, decade - half, decade))
            return "settled"
        return "deep" if decade >= self.deep else None

    def floor_rate(self) -> Optional[float]:
        """At an arithmetic's floor: the collisions per decade of the last SETTLE_DECADES decades reached if the
        cascade is **not stalling** - the newer half took at most as many collisions as the older one allows
        (SETTLE_RTOL, SETTLE_SLACK: the settling test made one-sided) -, else None. A cascade that turns round
        must stall first: its gap stops falling, so its collisions per decade grow without bound before it opens;
        a steady or accelerating descent (fewer collisions per decade, as in a cascade that draws more disks in
        and converges faster) is the collapse going on. Also sets :attr:`keys` and :attr:`rate`."""
        if not self.passages:
            return None
        decade = max(self.passages)
        half = SETTLE_DECADES // 2
        keys = (decade - 2 * half, decade - half, decade)
        if any(k not in self.passages for k in keys):
            return None
        older = self.passages[keys[1]] - self.passages[keys[0]]
        newer = self.passages[keys[2]] - self.passages[keys[1]]
        if older <= 0 or newer <= 0 or newer > (1.0 + SETTLE_RTOL) * older + SETTLE_SLACK:
            return None
        self.rate = (older + newer) / (2.0 * half)
        self.keys = tuple(self.passages[k] for k in keys)
        return self.rate


def deep_pending(x, y, vx, vy, resolve_gap: float = RESOLVED_GAP) -> bool:
    """The twin of :func:`collapsecli.kernels.cluster_dd.deep_pending` in float64 numpy, from sequences of
    numbers: is a pair closer than ``resolve_gap`` approaching on a colliding course?"""
    x, y, vx, vy = (np.array([float(a) for a in seq]) for seq in (x, y, vx, vy))
    k, l = np.triu_indices(len(x), 1)
    dx, dy, dvx, dvy = x[l] - x[k], y[l] - y[k], vx[l] - vx[k], vy[l] - vy[k]
    d2 = dx * dx + dy * dy
    b = dx * dvx + dy * dvy
    close = (d2 < (2.0 + resolve_gap) ** 2) & (b < 0.0)
    return bool(np.any(close & (b * b - (dvx * dvx + dvy * dvy) * (d2 - 4.0) > 0.0)))


def run_isolated(x, y, vx, vy, w, params: CollisionParams, *, verify_gap: float, deep_gap: float,
                 max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS, deadline: Optional[float] = None,
                 number=float) -> IsolatedRun:
    """Follow isolated disks (no box) event by event in the arithmetic ``number`` (``float``, or ``mpmath.mpf``
    inside ``mpmath.workdps``); the inputs are lists of ``number`` (changed in place, returned in the result).

    Each event: the earliest valid pair prediction (a heap; an entry is stale once either disk collided again),
    every disk moved to it, :func:`collide_twin` with the normal from k to l, the 2 (n - 1) predictions of k and
    l renewed. The run stops when no pair approaches ('flew_apart'), when the criterion gap reached ``verify_gap``
    with a settled tail (:func:`settled_rate`; 'settled'), or at ``deep_gap`` unsettled ('deep'), or at the
    collision cap; the run's wall-time ``deadline`` raises :class:`VerificationStopped`.
    Like the kernel it keeps the largest speed and the resolution time (:class:`IsolatedRun`), checked before
    every event while unresolved (:func:`deep_pending`).
    """
    n = len(x)
    eps = mpmath.mpf(2) ** (1 - mpmath.mp.prec) if number is not float else 2.0 ** -52
    extent = max(1.0, max(abs(float(v)) for v in list(x) + list(y)))
    contact_tol = CONTACT_ULPS * float(eps) * extent
    coeffs = params.coefficients(number)
    rotating = params.rotating
    zero = number(0)
    now = zero
    count = [0] * n
    heap: list = []
    touching = set()

    def gap_of(k, l):
        e = contact_excess_twin(x[l] - x[k], y[l] - y[k])
        return e / (sqrt(e + 4) + 2)

    def predict(k, l):
        if k > l:
            k, l = l, k
        dt = collision_time_twin((x[l] - x[k], y[l] - y[k]), (vx[l] - vx[k], vy[l] - vy[k]))
        if dt != math.inf:
            heapq.heappush(heap, (now + dt, k, l, count[k], count[l]))

    for k in range(n):
        for l in range(k + 1, n):
            if abs(float(gap_of(k, l))) <= INPUT_CONTACT_TOL:
                touching.add((k, l))
            predict(k, l)
    gaps, pairs, times = [], [], []
    watch = DepthWatch(verify_gap, deep_gap)
    worst = 0.0
    resolved, deepest = math.nan, math.inf
    speed2 = max(float(vx[m] * vx[m] + vy[m] * vy[m]) for m in range(n))
    status = "max_collisions"

    def ended(status):
        return IsolatedRun(status, gaps, pairs, times, now, x, y, vx, vy, w, worst, resolved_time=resolved,
                           max_speed=math.sqrt(speed2))

    while len(gaps) < max_collisions:
        while heap and (heap[0][3] != count[heap[0][1]] or heap[0][4] != count[heap[0][2]]):
            heapq.heappop(heap)
        if resolved != resolved and not deep_pending(x, y, vx, vy):
            resolved = float(now)
        if not heap:
            status = "flew_apart"
            break
        t_next, k, l, _, _ = heapq.heappop(heap)
        criterion_gap = gap_of(k, l)  # the pair's gap right after the previous collision (now)
        dt = t_next - now
        if dt < 0:
            dt = zero
        for m in range(n):
            x[m] = x[m] + vx[m] * dt
            y[m] = y[m] + vy[m] * dt
        now = now + dt
        contact = abs(float(gap_of(k, l)))
        allowed = INPUT_CONTACT_TOL if (k, l) in touching else contact_tol
        touching.discard((k, l))
        worst = max(worst, contact)
        if contact > allowed:
            status = "precision_lost"
            break
        dx, dy = x[l] - x[k], y[l] - y[k]
        dist = sqrt(dx * dx + dy * dy)
        vk, vl, wk, wl = collide_twin((vx[k], vy[k]), (vx[l], vy[l]), w[k], w[l], (dx / dist, dy / dist), params,
                                      coeffs)
        (vx[k], vy[k]), (vx[l], vy[l]) = vk, vl
        if rotating:
            w[k], w[l] = wk, wl
        count[k] += 1
        count[l] += 1
        speed2 = max(speed2, *(float(vx[a] * vx[a] + vy[a] * vy[a]) for a in (k, l)))
        g = float(criterion_gap)
        if 0.0 < g < RESOLVED_GAP and g <= deepest:
            deepest, resolved = g, math.nan  # the deepest collision so far: unresolved again
        gaps.append(g)
        pairs.append((k, l))
        times.append(float(now))
        for m in range(n):
            if m != k and m != l:
                predict(k, m)
                predict(l, m)
        if len(heap) > 8 * n * n + 64:  # drop stale entries now and then
            heap = [e for e in heap if e[3] == count[e[1]] and e[4] == count[e[2]]]
            heapq.heapify(heap)
        depth = watch.feed(g, len(gaps) - 1)
        if depth == "settled":
            run = ended("settled")
            run.settled_at, run.per_decade, run.settle_keys = g, watch.rate, watch.keys
            return run
        if depth == "deep":
            status = "deep"
            break
        check_deadline(deadline)
    return ended(status)


# ============================================================================================== the verdict ===
def cluster_start(cluster: Cluster, digits: int) -> tuple[list, float]:
    """The isolated run's initial condition as double-double arrays ``[x, x_lo, v, v_lo, w, w_lo]`` ((n, 2),
    (n, 2), (n,)) and the velocity ``scale``: positions from the cluster's mean, velocities from its mean and divided
    by its largest relative speed (|v - <v>| + |omega|), formed in mpmath at ``digits`` and rounded to the nearest
    double-double pairs, which are exact in mpmath too (both rungs start from the same numbers)."""
    cx, cy = float(np.mean(cluster.x)), float(np.mean(cluster.y))
    ux, uy = float(np.mean(cluster.vx)), float(np.mean(cluster.vy))
    rel = np.hypot(cluster.vx - ux, cluster.vy - uy) + np.abs(cluster.omega)
    scale = float(np.max(rel)) if rel.size and np.max(rel) > 0 else 1.0
    n = len(cluster.disks)
    x, x_lo, v, v_lo = (np.zeros((n, 2)) for _ in range(4))
    w, w_lo = np.zeros(n), np.zeros(n)
    with mpmath.workdps(digits):
        f = mpmath.mpf
        for k in range(n):
            x[k, 0], x_lo[k, 0] = cdd.from_mpf(f(float(cluster.x[k])) - f(cx))
            x[k, 1], x_lo[k, 1] = cdd.from_mpf(f(float(cluster.y[k])) - f(cy))
            v[k, 0], v_lo[k, 0] = cdd.from_mpf((f(float(cluster.vx[k])) - f(ux)) / f(scale))
            v[k, 1], v_lo[k, 1] = cdd.from_mpf((f(float(cluster.vy[k])) - f(uy)) / f(scale))
            w[k], w_lo[k] = cdd.from_mpf(f(float(cluster.omega[k])) / f(scale))
    return [x, x_lo, v, v_lo, w, w_lo], scale


def _mpf_start(start: list) -> tuple:
    """``(x, y, vx, vy, w)`` lists of mpf (call inside ``mpmath.workdps``) from double-double arrays."""
    x, x_lo, v, v_lo, w, w_lo = start
    f = mpmath.mpf
    pair = lambda hi, lo: f(float(hi)) + f(float(lo))  # noqa: E731 - exact at >= 33 digits
    return ([pair(x[k, 0], x_lo[k, 0]) for k in range(len(w))], [pair(x[k, 1], x_lo[k, 1]) for k in range(len(w))],
            [pair(v[k, 0], v_lo[k, 0]) for k in range(len(w))], [pair(v[k, 1], v_lo[k, 1]) for k in range(len(w))],
            [pair(w[k], w_lo[k]) for k in range(len(w))])


def run_isolated_dd(x, x_lo, v, v_lo, w, w_lo, params: CollisionParams, *, verify_gap: float, deep_gap: float,
                    max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS,
                    deadline: Optional[float] = None) -> IsolatedRun:
    """:func:`run_isolated` compiled, in double-double (:func:`collapsecli.kernels.cluster_dd.advance_cluster`):
    the same events, the same depth test (:class:`DepthWatch`) on the recorded criterion gaps, checked after each
    call of DD_CHUNK collisions (a settled tail truncates the record where it settled), and the wall-time
    ``deadline`` (:class:`VerificationStopped`). Arrays (n, 2), (n, 2),
    (n,) of high and low words, changed in place; the result's state is ``x, y = x, x_lo`` etc. as arrays."""
    n = x.shape[0]
    coefficients = cdd.coefficients_dd(params)
    clock = np.zeros(2)
    T, T_lo = np.empty((n, n)), np.empty((n, n))
    best, best_lo, partner = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
    kcl.predict_all(x, x_lo, v, v_lo, clock, T, T_lo, best, best_lo, partner)
    gap = np.hypot(np.subtract.outer(x[:, 0], x[:, 0]), np.subtract.outer(x[:, 1], x[:, 1])) - 2.0
    touching = (np.abs(gap) <= INPUT_CONTACT_TOL).astype(np.int8)
    rec_gap, rec_time = np.empty(DD_CHUNK), np.empty(DD_CHUNK)
    rec_i, rec_j = np.empty(DD_CHUNK, dtype=np.int64), np.empty(DD_CHUNK, dtype=np.int64)
    watch = DepthWatch(verify_gap, deep_gap)
    gaps, pairs, times = [], [], []
    worst = 0.0
    tracked = np.array([float(np.max(np.sum((v + v_lo) ** 2, axis=1))) if n else 0.0, math.nan, math.inf])
    status = "max_collisions"

    def ended(status):
        return IsolatedRun(status, gaps, pairs, times, clock[0] + clock[1], x, x_lo, v, v_lo, w, worst,
                           resolved_time=float(tracked[1]), max_speed=math.sqrt(tracked[0]))

    while len(gaps) < max_collisions:
        budget = min(DD_CHUNK, max_collisions - len(gaps))
        code, done, off = kcl.advance_cluster(x, x_lo, v, v_lo, w, w_lo, clock, T, T_lo, best, best_lo, partner,
                                              touching, coefficients, bool(params.rotating),
                                              4.0 * INPUT_CONTACT_TOL, deep_gap, budget, rec_gap, rec_i, rec_j,
                                              rec_time, RESOLVED_GAP, tracked)
        worst = max(worst, off / 4.0)
        for m in range(int(done)):
            g = float(rec_gap[m])
            gaps.append(g)
            pairs.append((int(rec_i[m]), int(rec_j[m])))
            times.append(float(rec_time[m]))
            depth = watch.feed(g, len(gaps) - 1)
            if depth == "settled":
                run = ended("settled")
                run.settled_at, run.per_decade, run.settle_keys = g, watch.rate, watch.keys
                return run
            if depth == "deep":
                return ended("deep")
        if code == codes.FLEW_APART:
            status = "flew_apart"
            break
        if code == codes.PRECISION_LOST:
            status = "precision_lost"
            break
        if code == codes.COLLAPSED:  # past deep_gap without the test calling it (a gap on the decade's edge)
            status = "deep"
            break
        check_deadline(deadline)
    return ended(status)


def accumulation_time(run: IsolatedRun) -> float:
    """The accumulation point of a settled cascade (the isolated run's time units), from its geometric tail: the
    settling test's three passages a < b < c (equal numbers of decades, equal numbers of collisions within
    SETTLE_RTOL) take times W1 = t_b - t_a and W2 = t_c - t_b; each further block of c - b collisions takes rho
    = (W2 / W1)^((c - b) / (b - a)) times the one before, so the cascade ends at t_c + W2 rho / (1 - rho) (exact
    for a geometric tail when the halves have equal collision counts, else off by O(q^(b - a)) of the remainder);
    t_c if W1 = W2 = 0 (the recorded float64 times no longer resolve the tail: its remaining time is far below
    t_c's ulp). inf if unsettled or if rho is not below MAX_TIME_RATIO (the times do not shrink clearly)."""
    if len(run.settle_keys) != 3:
        return math.inf
    t_a, t_b, t_c = (run.times[k] for k in run.settle_keys)
    older, newer = t_b - t_a, t_c - t_b
    if older == newer == 0.0:
        return t_c  # the tail's times are below the float64 resolution of the clock: it accumulates at t_c
    if older <= 0.0 or newer < 0.0 or newer >= MAX_TIME_RATIO * older:
        return math.inf
    a, b, c = run.settle_keys
    rho = (newer / older) ** ((c - b) / max(b - a, 1))  # per block of the newer half's c - b collisions
    return t_c + newer * rho / (1.0 - rho)


def horizon_time(run: IsolatedRun, verdict: str) -> float:
    """How long (the isolated run's time units, from its start) the cluster must be alone for ``verdict``
    (module doc, *The horizon*): a collapse's accumulation point (:func:`accumulation_time`); for a false alarm the
    time float64 resolves the cluster again (:attr:`IsolatedRun.resolved_time`: every pair RESOLVED_GAP apart after
    the last deep collision; inf if never); for an undecided run the time it ran (a lower bound)."""
    if verdict == "real":
        return accumulation_time(run)
    if verdict == "false_alarm":
        t = run.resolved_time
        return math.inf if t != t else float(t)
    return float(run.times[-1]) if run.times else 0.0
