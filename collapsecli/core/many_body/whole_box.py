"""The whole box continued in double-double from the last collision float64 resolves (issue 22 items 1, 2): the
verification's default engine (:mod:`collapsecli.kernels.many_body_dd`), and the splice back to float64.

A trigger's cascade is taken where :func:`~collapsecli.core.many_body.verify.verify_trigger` takes it (an exact
float64 replay to the extraction, where the cascade's approaching pairs are still RESOLVED_GAP apart), and then
**every disk** is continued in double-double: positions and times in double-double, cells and per-disk event
predictions, the periodic box (minimum image), the collision rule of the run. No disk is ever cut out of its gas,
so no verdict rests on an isolation assumption.

- Coordinates: the box ``[-L/2, L/2)^2`` centred on the trigger's disk (its disks' coordinates are then small and
  their round-off that of an isolated cluster), each coordinate the double-double of ``x - x_anchor`` (exact
  two-sums), wrapped once; velocities and spins divided by a power of two ``scale`` (exact: the rescaling,
  so that a cold gas has unit speeds; times are multiplied by it), and converted back at the end.
- The verdict: ``real`` when the criterion gap of the cascade's collisions (those with a criterion gap below
  CASCADE_GAP: the ordinary collisions of the gas elsewhere are not the cascade's) reaches ``verify_gap`` with a
  settled tail (:class:`~collapsecli.core.many_body.verify.DepthWatch`, as the isolated runs), or when the cascade
  goes on, unresolved, to the floor of double-double (*the floor rule*, for ``verify_gap >= DD_GAP_LIMIT``).
  ``false_alarm`` once the cascade is **resolved again**: past the float64 trigger's time, no pair of a *watched*
  disk (the cascade and every disk that made a deep collision, criterion gap below RESOLVED_GAP) and a neighbour is
  closer than RESOLVED_GAP on a colliding course (checked by the kernel before every event). ``undecided`` only
  from an explicit cap: the collisions of the whole box (``max_collisions``), its events, or lost precision
  before the floor. A ``verify_gap`` below DD_GAP_LIMIT ends the box 'deep' there; the isolated cluster then
  climbs to mpmath (counted only if isolated, margin >= 1).
- The floor rule. DESIGN.md section 4 calls a trigger real when "the collapse goes on" and a false alarm when the
  disks separate, i.e. when float64 resolves them again (RESOLVED_GAP = 1e-9). At DD_GAP_LIMIT = 1e-28 a cascade is
  19 decades below that and 16 below the float64 trigger; to be a false alarm it must still climb back all of
  them. It is called real there when (a) its descent is not stalling - its collisions per decade over the last
  SETTLE_DECADES decades do not grow (:meth:`DepthWatch.floor_rate`, the settling test made one-sided): a cascade
  that will open must first stall, its gap ceasing to fall - or (b) its relative motion has stopped: at the
  largest normal relative speed u of its pairs of the last FLOOR_DECADES decades, opening to RESOLVED_GAP takes
  RESOLVED_GAP / u, longer than the gas's mean free time (:func:`mean_free_time`), so the cascade cannot open by
  itself before the gas reaches it. Otherwise (stalling and still moving) the box goes on past DD_GAP_LIMIT as
  long as the kernel resolves the gaps (its gap floor, 64 ulps of the coordinates, ~3e-29 near the anchor): a
  cascade that opens there is a false alarm (spliced); one that goes on until double-double no longer resolves
  it has gone on through every decade the arithmetic can follow, and is real. No number here is tuned: the
  depths are the arithmetics' own (RESOLVED_GAP, DD_GAP_LIMIT, the gap floor), the rate test is the settling
  test's, the time scale the gas's.
- The splice: after a false alarm the run continues from this resolved double-double state rounded once to
  float64 (:attr:`BoxRun.state`), not from the float64 trajectory that could not resolve the cascade.
- Cost (stated, not asserted): per collision a scan of the n per-disk predictions (O(n), ~1 ns per disk) and
  ~2 x 9 x (disks per cell) double-double pair predictions; measured in ``benchmarks/bench_many_body_verify.py``.

TC runs are not continued here (their would-be collapses are verified under the plain rule on the isolated
cluster, :mod:`collapsecli.core.many_body.verify`); the driver says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import mpmath
import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core.many_body.analysis import CASCADE_GAP
from collapsecli.core.many_body.kinetic import enskog_collision_frequency
from collapsecli.core.many_body.scene import ManyBodyState
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import DD_GAP_LIMIT
from collapsecli.kernels import many_body_dd as kbox
from collapsecli.kernels import status as codes

#: Collisions per kernel call between the depth, resolution and deadline checks; a call also ends after
#: EVENTS_PER_CHUNK events (crossings of a dilute gas), and a run after EVENTS_PER_COLLISION events per allowed
#: collision (the work cap on the events: status 'max_events').
BOX_CHUNK = 64
EVENTS_PER_CHUNK = 4096
EVENTS_PER_COLLISION = 1000
#: Default cap on the whole box's collisions per trigger (a work cap; the verdict never depends on the clock).
DEFAULT_BOX_MAX_COLLISIONS = 200_000
#: At the floor: the pairs of the cascade's collisions of the last this many decades reached are the ones whose
#: normal relative speed decides whether the cascade could open on its own (half of SETTLE_DECADES: the newer half
#: of the settling test).
FLOOR_DECADES = 3
#: Overlaps of the float64 input up to this (units of R; far above float64 round-off of the coordinates, ~1e-14,
#: far below any gap the run resolves) are round-off, moved apart at the start (:meth:`_Box._separate_overlaps`),
#: in at most INPUT_PASSES passes.
INPUT_OVERLAP = 1e-11
INPUT_PASSES = 32
#: The splice's float64 state: a pair that overlaps after the rounding is moved apart to at least this many ulps of
#: the box side (a gap float64 keeps, ~1e-14; float64 positions carry errors of that size anyway).
SPLICE_CLEARANCE = 4.0
#: Digits of the overlap moves at the start (:meth:`_Box._separate_overlaps`).
START_DIGITS = 40
#: The smallest number of cells per side of the whole-box engine (minimum images of neighbouring cells are then
#: unambiguous); smaller boxes are refused (``BoxTooSmall``).
MIN_BOX_CELLS = 4


class BoxTooSmall(ValueError):
    """The box has fewer than MIN_BOX_CELLS cells of side >= 2 per side: the whole-box engine does not apply."""


@dataclass
class BoxRun:
    """Outcome of :func:`run_box`.

    status: 'settled' (real), 'floor' (real: the double-double floor reached, module doc), 'resolved' (false
    alarm), 'deep' (a --verify-gap below the floor: the isolated cluster climbs),
    'max_collisions', 'max_events' (the work caps), 'precision_lost' or 'flew_apart' (no disk has an event: a
    frozen box);
    gaps, pairs, times: every collision's criterion gap, pair (i < j, box indices) and physical time since the
    start; cascade_gaps: the criterion gaps fed to the depth test (below CASCADE_GAP); min_gap: their smallest;
    state: the final state (physical units, float64-rounded: the splice); worst_contact: largest |contact excess|;
    counts: events, crossings, stale predictions; watched: how many disks were watched;
    normal_speeds: for 'floor', the largest |(v_j - v_i).n| (physical units) over the pairs of the last tested
    decades, at the start and at the floor (the decay of the cascade's relative motion); opening_time: the time
    those pairs need to open to RESOLVED_GAP at that speed; free_time: the gas's mean free time at the floor
    (:func:`mean_free_time`); steady: the descent did not stall (:meth:`DepthWatch.floor_rate`); below_floor: a
    stalling cascade followed on past DD_GAP_LIMIT to where double-double no longer resolves it.
    """

    status: str
    gaps: list
    pairs: list
    times: list
    state: ManyBodyState
    min_gap: float
    worst_contact: float
    settled_at: float = math.nan
    per_decade: float = math.nan
    counts: dict = field(default_factory=dict)
    watched: int = 0
    normal_speeds: tuple = ()
    opening_time: float = math.nan
    free_time: float = math.nan
    steady: bool = False
    below_floor: bool = False


def _power_of_two(value: float) -> float:
    """The power of two nearest above ``value`` (1 for 0)."""
    return 2.0 ** math.ceil(math.log2(value)) if value > 0.0 else 1.0


class _Box:
    """The double-double arrays of the whole box and the kernel calls on them."""

    def __init__(self, state: ManyBodyState, anchor: int, params: CollisionParams):
        n = state.n
        box = float(state.box)
        m = int(box // 2.0)
        if m < MIN_BOX_CELLS:
            raise BoxTooSmall(f"a box of side {box:g} has {m} cells of side >= 2 per side, fewer than "
                              f"{MIN_BOX_CELLS}")
        self.n, self.box, self.m, self.params = n, box, m, params
        self.geometry = np.array([box, box / m, float(m)])
        self.centre = (float(state.x[anchor]), float(state.y[anchor]))
        speeds = np.hypot(state.vx, state.vy) + np.abs(state.omega)
        self.scale = _power_of_two(float(np.max(speeds)) if n else 1.0)
        self.x, self.x_lo, self.v, self.v_lo = (np.zeros((n, 2)) for _ in range(4))
        self.w, self.w_lo = np.zeros(n), np.zeros(n)
        for d, (coord, c) in enumerate(((state.x, self.centre[0]), (state.y, self.centre[1]))):
            # x - c exactly as a double-double (two-sum), then wrapped into [-L/2, L/2) by k L with k in {-1, 0, 1}
            # (coordinates and centre lie in [0, L)), whose product is exact: no rounding but the last one
            hi, lo = cdd.two_sum(np.asarray(coord, dtype=float), -c)
            wrap = np.floor((hi + 0.5 * box) / box) * box
            hi, lo2 = cdd.two_sum(hi, -wrap)
            self.x[:, d], self.x_lo[:, d] = cdd.fast_two_sum(hi, lo2 + lo)
        # division by a power of two is exact: the double-double velocities are the float64 ones
        self.v[:, 0], self.v[:, 1] = np.asarray(state.vx) / self.scale, np.asarray(state.vy) / self.scale
        self.w[:] = np.asarray(state.omega) / self.scale
        self.time0 = float(state.time)
        self.tk, self.tk_lo = np.zeros(n), np.zeros(n)
        self.head = -np.ones(m * m, dtype=np.int64)
        self.nxt, self.prv = -np.ones(n, dtype=np.int64), -np.ones(n, dtype=np.int64)
        self.ev_t, self.ev_lo = np.full(n, np.inf), np.zeros(n)
        self.ev_kind, self.ev_other, self.ev_count = (np.zeros(n, dtype=np.int64) for _ in range(3))
        self.ncoll, self.lastp = np.zeros(n, dtype=np.int64), -np.ones(n, dtype=np.int64)
        self.clock = np.array([0.0, 0.0, math.nan, 0.0])  # now (hi, lo), last collision (hi, lo; nan: none)
        self.coefficients = cdd.coefficients_dd(params)
        self.counts = np.zeros(3, dtype=np.int64)
        self.separated = self._separate_overlaps()  # may move disks: the cells are formed after it
        self.cell = self._cells()
        kbox.start_box(self.geometry, self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.cell,
                       self.head, self.nxt, self.prv, self.ev_t, self.ev_lo, self.ev_kind, self.ev_other,
                       self.ev_count, self.ncoll, self.lastp, self.clock[0], self.clock[1])

    def _cells(self) -> np.ndarray:
        s = self.box / self.m
        return np.clip(np.floor((self.x + self.x_lo + 0.5 * self.box) / s).astype(np.int64), 0, self.m - 1)

    def _separate_overlaps(self) -> int:
        """Pairs of the float64 input that overlap by round-off (at most INPUT_OVERLAP: a collapsed cluster, or a
        state spliced back to float64 while disks elsewhere touch) are moved apart along their normal to a gap
        equal to the overlap, each disk by the overlap (in mpmath, then rounded to double-double): a state within the
        input's own rounding, which the double-double engine can follow (it allows a contact off by its own
        round-off only). Repeated while a move makes a new overlap (at most INPUT_PASSES passes). Returns how many
        moves were made; a larger overlap is left alone (the engine then reports lost precision). The pairs are
        found in the cell lists (:func:`collapsecli.kernels.many_body_dd.close_pairs`), which are then emptied."""
        moved = 0
        out = np.empty((max(64, self.n), 2), dtype=np.int64)
        for _ in range(INPUT_PASSES):
            cell = self._cells()
            kbox.link_all(self.head, self.nxt, self.prv, cell, self.m)  # rebuilt by start_box afterwards
            found = kbox.close_pairs(self.geometry, self.x, self.x_lo, cell, self.head, self.nxt, INPUT_OVERLAP, out)
            before = moved
            with mpmath.workdps(START_DIGITS):
                f, box = mpmath.mpf, mpmath.mpf(self.box)
                for i, j in out[:min(found, out.shape[0])]:
                    d = [f(float(self.x[j, k])) + f(float(self.x_lo[j, k])) - f(float(self.x[i, k]))
                         - f(float(self.x_lo[i, k])) for k in range(2)]
                    d = [c - box * mpmath.nint(c / box) for c in d]
                    dist = mpmath.sqrt(d[0] ** 2 + d[1] ** 2)
                    overlap = 2 - dist
                    if not 0 < overlap <= INPUT_OVERLAP:
                        continue
                    for k in range(2):
                        shift = d[k] / dist * overlap  # to a gap equal to the overlap
                        for disk, sign in ((j, 1), (i, -1)):
                            u = f(float(self.x[disk, k])) + f(float(self.x_lo[disk, k])) + sign * shift
                            self.x[disk, k], self.x_lo[disk, k] = cdd.from_mpf(u)
                    moved += 1
            if moved == before:
                break
        return moved

    def advance(self, stop_gap: float, budget: int, rec: tuple, max_events: int = EVENTS_PER_CHUNK,
                watched: Optional[np.ndarray] = None, resolve_after: float = math.inf,
                resolve_gap: float = 0.0) -> tuple:
        """One kernel call; with ``resolve_gap`` > 0 it returns RESOLVED once the watched disks' cascade is
        resolved at or after the engine time ``resolve_after``."""
        watched = np.zeros(self.n, dtype=np.int64) if watched is None else watched
        return kbox.advance_box(self.geometry, self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.w,
                                self.w_lo, self.cell, self.head, self.nxt, self.prv, self.ev_t, self.ev_lo,
                                self.ev_kind, self.ev_other, self.ev_count, self.ncoll, self.lastp, self.clock,
                                self.coefficients, bool(self.params.rotating), stop_gap, budget, max_events, *rec,
                                self.counts, watched, resolve_after, resolve_gap)

    def deep_pending(self, watched: np.ndarray, resolve_gap: float) -> bool:
        return bool(kbox.deep_pending(self.geometry, self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo,
                                      self.cell, self.head, self.nxt, watched, self.clock[0], self.clock[1],
                                      resolve_gap))

    def largest_normal_speed(self, pairs: list) -> float:
        """The largest normal relative speed |(v_j - v_i).n| (physical units) over ``pairs`` (box indices) at the
        clock; velocity differences formed from both words (the cascade's speeds fall far below the disks')."""
        xy = np.empty((self.n, 2))
        lo = np.empty((self.n, 2))
        kbox.positions_at(self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.clock[0], self.clock[1],
                          xy, lo)
        best = 0.0
        for i, j in pairs:
            d = (xy[j] - xy[i]) + (lo[j] - lo[i])
            d -= self.box * np.round(d / self.box)
            dv = (self.v[j] - self.v[i]) + (self.v_lo[j] - self.v_lo[i])
            best = max(best, abs(float(np.dot(dv, d))) / float(np.hypot(*d)))
        return best * self.scale  # the double-double velocities are the physical ones divided by scale

    def physical_time(self) -> float:
        """Physical time since the start of the run (the clock times the scale's inverse)."""
        return (self.clock[0] + self.clock[1]) / self.scale

    def state(self) -> ManyBodyState:
        """Every disk at the clock, rounded once to float64, in the box's own frame (``[0, L)``, physical units)."""
        out, out_lo = np.empty((self.n, 2)), np.empty((self.n, 2))
        kbox.positions_at(self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.clock[0], self.clock[1],
                          out, out_lo)
        xy = []
        for d in range(2):
            coord = np.mod(out[:, d] + out_lo[:, d] + self.centre[d], self.box)
            coord[coord >= self.box] = 0.0
            xy.append(coord)
        sc = self.scale
        return ManyBodyState(x=xy[0], y=xy[1], vx=(self.v[:, 0] + self.v_lo[:, 0]) * sc,
                             vy=(self.v[:, 1] + self.v_lo[:, 1]) * sc, omega=(self.w + self.w_lo) * sc,
                             box=self.box, time=self.time0 + self.physical_time())


def without_overlaps(state: ManyBodyState) -> ManyBodyState:
    """``state`` (float64) with every overlapping pair (surface gap below 0, at most INPUT_OVERLAP deep: the
    rounding of a double-double state in which disks touch) moved apart along its normal to a gap of at least
    SPLICE_CLEARANCE ulps of the box side, each disk half-way (positions wrapped into [0, L)). The splice hands
    this to float64, which would otherwise collide such a pair at once, a trigger at a negative gap, and verify
    it again from the same state. At most INPUT_PASSES passes (a move can make a new overlap)."""
    n, box = state.n, float(state.box)
    m = int(box // 2.0)
    geometry = np.array([box, box / m, float(m)])
    x = np.stack([np.asarray(state.x, dtype=float), np.asarray(state.y, dtype=float)], axis=1)
    zero = np.zeros((n, 2))
    head, nxt, prv = -np.ones(m * m, dtype=np.int64), -np.ones(n, dtype=np.int64), -np.ones(n, dtype=np.int64)
    out = np.empty((max(64, n), 2), dtype=np.int64)
    clearance = SPLICE_CLEARANCE * np.spacing(box)
    for _ in range(INPUT_PASSES):
        centred = x - 0.5 * box  # the kernel's frame [-L/2, L/2)
        cell = np.clip(np.floor(x / (box / m)).astype(np.int64), 0, m - 1)
        kbox.link_all(head, nxt, prv, cell, m)
        found = kbox.close_pairs(geometry, centred, zero, cell, head, nxt, 0.0, out)
        moved = False
        for i, j in out[:min(found, out.shape[0])]:
            d = x[j] - x[i]
            d -= box * np.round(d / box)
            dist = float(np.hypot(*d))
            overlap = 2.0 - dist
            if not 0.0 < overlap <= INPUT_OVERLAP or dist == 0.0:
                continue
            shift = d / dist * (0.5 * overlap + clearance)
            x[j] = np.mod(x[j] + shift, box)
            x[i] = np.mod(x[i] - shift, box)
            moved = True
        if not moved:
            break
    x[x >= box] = 0.0
    return ManyBodyState(x=x[:, 0], y=x[:, 1], vx=state.vx, vy=state.vy, omega=state.omega, box=state.box,
                         time=state.time)


def mean_free_time(state: ManyBodyState) -> float:
    """The mean free time of the gas ``state`` (physical units): the inverse Enskog collision frequency at its area
    fraction and translational temperature ``sum |v|^2 / (2 N)``."""
    temperature = float(np.mean(np.asarray(state.vx) ** 2 + np.asarray(state.vy) ** 2)) / 2.0
    frequency = enskog_collision_frequency(state.nu, temperature)
    return 1.0 / frequency if frequency > 0.0 else math.inf


def _largest_normal_speed(state: ManyBodyState, pairs: list) -> float:
    """:meth:`_Box.largest_normal_speed` of a float64 state (minimum images)."""
    best = 0.0
    for i, j in pairs:
        d = np.array([state.x[j] - state.x[i], state.y[j] - state.y[i]])
        d -= state.box * np.round(d / state.box)
        dv = np.array([state.vx[j] - state.vx[i], state.vy[j] - state.vy[i]])
        best = max(best, abs(float(np.dot(dv, d))) / float(np.hypot(*d)))
    return best


def run_box(state: ManyBodyState, anchor: int, params: CollisionParams, *, cascade: list, verify_gap: float,
            trigger_time: float, watch_factory, resolve_gap: float, max_collisions: int = DEFAULT_BOX_MAX_COLLISIONS,
            deadline: Optional[float] = None, check_deadline=None) -> BoxRun:
    """Continue the whole box ``state`` (physical units) in double-double and judge the cascade ``cascade``
    (module doc). ``trigger_time``: physical time from the start to the float64 trigger (a false alarm is
    called only past it); ``watch_factory(verify_gap, deep_gap)``: the depth test
    (:class:`~collapsecli.core.many_body.verify.DepthWatch`); ``resolve_gap``: the depth float64 resolves
    (RESOLVED_GAP); caps: ``max_collisions``; ``check_deadline(deadline)`` raises at the run's wall-time deadline.
    """
    box = _Box(state, anchor, params)
    watched = np.zeros(state.n, dtype=np.int64)
    watched[np.asarray(cascade, dtype=np.int64)] = 1
    deep_gap = max(verify_gap * 1e-10, DD_GAP_LIMIT)
    watch = watch_factory(verify_gap, deep_gap)
    rec = (np.empty(BOX_CHUNK), np.empty(BOX_CHUNK, dtype=np.int64), np.empty(BOX_CHUNK, dtype=np.int64),
           np.empty(BOX_CHUNK))
    gaps, pairs, times, fed = [], [], [], []
    worst = 0.0
    status = "max_collisions"

    def ended(status, **kw):
        finite = [g for g in fed if 0.0 < g < math.inf]
        c = box.counts
        return BoxRun(status, gaps, pairs, times, box.state(), min(finite) if finite else math.inf, worst,
                      counts={"events": int(c[0]), "crossings": int(c[1]), "stale": int(c[2])},
                      watched=int(watched.sum()), **kw)

    def measured() -> dict:
        # the decay of the cascade's relative motion: its pairs of the last FLOOR_DECADES decades reached
        last_decade = max(watch.passages)
        since = fed_at[watch.passages.get(last_decade - FLOOR_DECADES, 0)]
        last = sorted(set(pairs[since:]))
        speeds = (_largest_normal_speed(state, last), box.largest_normal_speed(last))
        return dict(normal_speeds=speeds, opening_time=resolve_gap / speeds[1] if speeds[1] > 0.0 else math.inf,
                    free_time=mean_free_time(box.state()), steady=watch.floor_rate() is not None)

    def at_floor():
        # DD_GAP_LIMIT reached unsettled (verify_gap at or above it): 'floor' (real) if the cascade is not stalling
        # or its relative motion has stopped, else None (the run goes on past the limit)
        found = measured()
        if found["steady"] or found["opening_time"] > found["free_time"]:
            return ended("floor", settled_at=min(fed), per_decade=watch.rate, **found)
        return None

    fed_at = []
    stop_gap = deep_gap
    stalled = False  # DD_GAP_LIMIT reached stalling: the run goes on past it while the kernel resolves the gaps
    while len(gaps) < max_collisions:
        if box.counts[0] >= EVENTS_PER_COLLISION * max_collisions:
            return ended("max_events")
        if check_deadline is not None:
            check_deadline(deadline)
        budget = min(BOX_CHUNK, max_collisions - len(gaps))
        code, done, off = box.advance(stop_gap, budget, rec, watched=watched,
                                      resolve_after=trigger_time * box.scale, resolve_gap=resolve_gap)
        worst = max(worst, off)
        floor = False
        for k in range(int(done)):
            g, i, j = float(rec[0][k]), int(rec[1][k]), int(rec[2][k])
            gaps.append(g)
            pairs.append((i, j))
            times.append(float(rec[3][k]) / box.scale)
            if g < CASCADE_GAP:
                fed.append(g)
                fed_at.append(len(gaps) - 1)
                depth = watch.feed(g, len(fed) - 1)
                if depth == "settled":
                    return ended("settled", settled_at=g, per_decade=watch.rate)
                floor = floor or (depth == "deep" and not stalled)
        if verify_gap < DD_GAP_LIMIT and (floor or code == codes.COLLAPSED):
            return ended("deep")  # deeper than double-double resolves was asked for: the isolated cluster climbs
        if floor or (code == codes.COLLAPSED and not stalled):
            # DD_GAP_LIMIT reached unsettled and stalling: go on while the kernel resolves the gaps (its gap floor
            # lies below DD_GAP_LIMIT for coordinates of a few R); a cascade that then opens is a false alarm
            # (spliced), one that goes on until double-double no longer resolves it is real ('floor')
            decision = at_floor()
            if decision is not None:
                return decision
            stalled, stop_gap = True, 0.0
            if code == codes.COLLAPSED:
                continue
        if code == codes.PRECISION_LOST:
            if stalled or (fed and min(fed) < verify_gap and verify_gap >= DD_GAP_LIMIT):
                # unresolved past verify_gap until double-double no longer resolves the cascade: the floor rule
                return ended("floor", settled_at=min(fed), below_floor=True, **measured())
            return ended("precision_lost")
        if code == codes.FLEW_APART:
            return ended("flew_apart")
        if code == kbox.RESOLVED:
            return ended("resolved")
    return ended(status)


def box_collisions(state: ManyBodyState, params: CollisionParams, collisions: int, anchor: int = 0) -> list:
    """The first ``collisions`` collisions of the whole-box double-double engine from ``state``, in the form of
    :func:`~collapsecli.core.many_body.twin.brute_force_run`: ``[(time, i, j, gap_after_previous), ...]`` (the
    mpmath twin is its oracle in the tests)."""
    box = _Box(state, anchor, params)
    rec = (np.empty(collisions), np.empty(collisions, dtype=np.int64), np.empty(collisions, dtype=np.int64),
           np.empty(collisions))
    code, done, _ = box.advance(0.0, collisions, rec, EVENTS_PER_COLLISION * collisions)
    if code not in (codes.RUNNING, codes.FLEW_APART):
        raise RuntimeError(f"the whole-box engine stopped with code {code}")
    return [(float(rec[3][k]) / box.scale, int(rec[1][k]), int(rec[2][k]), float(rec[0][k])) for k in range(done)]
