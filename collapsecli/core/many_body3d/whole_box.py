"""The whole cube continued in double-double from the last collision float64 resolves: the verification of a 3D
criterion trigger (:mod:`collapsecli.kernels.many_body3d_dd`), and the splice back to float64.

The 3D form of the 2D whole-box verification (:mod:`collapsecli.core.many_body.whole_box`, issue 22), with the same
verdict words and the same rule ("the floor rule"), so that both dimensions decide alike:

- **start**: the float64 state right before the first collision of the trigger's descent whose criterion gap is
  below RESOLVED_GAP (every gap float64 met until then it resolved); **every sphere** is continued, in the
  periodic cube, so no cascade is cut out of its gas. Coordinates are the double-doubles of ``x - x_anchor`` (exact
  two-sums; the anchor is a trigger sphere), wrapped once; velocities and spins divided by a power of two (exact).
- ``real`` when the criterion gap of the cascade's collisions (those below CASCADE_GAP) reaches ``verify_gap`` with
  a settled tail (:class:`~collapsecli.core.many_body.verify.isolated.DepthWatch`), or - the floor rule - when the
  cascade reaches DD_GAP_LIMIT (1e-28, 19 decades below RESOLVED_GAP) and either does not stall (its collisions per
  decade over the last SETTLE_DECADES decades do not grow, :meth:`DepthWatch.floor_rate`) or its relative motion has
  stopped (opening to RESOLVED_GAP at the largest normal relative speed of its pairs of the last FLOOR_DECADES
  decades takes longer than the gas's mean free time); a stalling, moving cascade is followed on past DD_GAP_LIMIT
  while double-double resolves its gaps, and is real if it goes on until it no longer does.
- ``false_alarm`` once the cascade is resolved again: past the float64 trigger's time, no pair of a watched sphere
  (every sphere of a collision with criterion gap below RESOLVED_GAP) and a neighbour is closer than RESOLVED_GAP on
  a colliding course. The run then goes on from this state rounded once to float64 (the splice, :attr:`BoxRun3D.
  state`).
- ``undecided`` only from a work cap (collisions of the whole box, or events per allowed collision), or precision
  lost before the floor. Never from wall seconds.
- Cost (stated, not asserted): per event an O(n) scan of the per-sphere predictions plus ~2 x 27 x (spheres per
  cell) double-double pair predictions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import mpmath
import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core.many_body.analysis import CASCADE_GAP
from collapsecli.core.many_body.verify.constants import RESOLVED_GAP, VERDICT_WORDS
from collapsecli.core.many_body.verify.isolated import DepthWatch
from collapsecli.core.many_body3d.kinetic import enskog_collision_frequency3d
from collapsecli.core.many_body3d.scene import SphereState
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import DD_GAP_LIMIT
from collapsecli.kernels import many_body3d_dd as kbox
from collapsecli.kernels import status as codes

#: Collisions per kernel call between the depth checks; a call also ends after EVENTS_PER_CHUNK events, a run after
#: EVENTS_PER_COLLISION events per allowed collision (the work cap on events: 'max_events').
BOX_CHUNK = 64
EVENTS_PER_CHUNK = 4096
EVENTS_PER_COLLISION = 1000
#: Default work cap: collisions of the whole box per trigger, per sphere (the cap is this times N; a work cap, so
#: the verdict never depends on the machine or its load).
DEFAULT_BOX_COLLISIONS_PER_SPHERE = 200
#: The floor's relative-motion test looks at the cascade's pairs of the last this many decades (half of
#: SETTLE_DECADES, as in 2D).
FLOOR_DECADES = 3
#: Overlaps of the float64 input up to this (units of R; above float64 round-off of the coordinates, far below
#: any gap the run resolves) are round-off: moved apart at the start, in at most INPUT_PASSES passes.
INPUT_OVERLAP = 1e-11
INPUT_PASSES = 32
START_DIGITS = 40
#: The smallest number of cells per side (minimum images of neighbouring cells are then unambiguous).
MIN_BOX_CELLS = 4
#: The default depth a real collapse is verified to (the 2D default, above DD_GAP_LIMIT).
DEFAULT_VERIFY_GAP = 1e-25


class BoxTooSmall(ValueError):
    """The cube has fewer than MIN_BOX_CELLS cells of side >= 2 per side: the whole-box engine does not apply."""


@dataclass
class BoxRun3D:
    """Outcome of :func:`run_box3d`: status 'settled' or 'floor' (real), 'resolved' (false alarm),
    'max_collisions', 'max_events', 'precision_lost', 'flew_apart' (undecided); every collision's criterion gap,
    pair (i < j) and physical time since the start; the cascade's smallest gap; the final state (float64-rounded,
    physical units: the splice); the largest |contact excess|; the floor rule's measurements."""

    status: str
    gaps: list
    pairs: list
    times: list
    state: SphereState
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

    @property
    def verdict(self) -> str:
        """real / false_alarm / undecided (the 2D words)."""
        if self.status in ("settled", "floor"):
            return "real"
        return "false_alarm" if self.status == "resolved" else "undecided"

    @property
    def words(self) -> str:
        return VERDICT_WORDS[self.verdict]


def _power_of_two(value: float) -> float:
    return 2.0 ** math.ceil(math.log2(value)) if value > 0.0 else 1.0


def mean_free_time3d(state: SphereState) -> float:
    """Inverse Enskog-CS collision frequency per sphere at the state's volume fraction and T_tr = sum|v|^2/(3N)."""
    temperature = float(np.sum(np.asarray(state.vel) ** 2)) / (3.0 * state.n)
    frequency = enskog_collision_frequency3d(state.nu, temperature) if temperature > 0.0 else 0.0
    return 1.0 / frequency if frequency > 0.0 else math.inf


class Box3D:
    """The double-double arrays of the whole cube and the kernel calls on them. ``lastp``: each sphere's last
    partner in the float64 run (-1: none), so that a pair that has just collided is not predicted again."""

    def __init__(self, state: SphereState, anchor: int, params: CollisionParams, lastp=None):
        n = state.n
        box = float(state.box)
        m = int(box // 2.0)
        if m < MIN_BOX_CELLS:
            raise BoxTooSmall(f"a cube of side {box:g} has {m} cells of side >= 2 per side, fewer than "
                              f"{MIN_BOX_CELLS}")
        self.n, self.box, self.m, self.params = n, box, m, params
        self.geometry = np.array([box, box / m, float(m)])
        pos = np.asarray(state.pos, dtype=float)
        self.centre = pos[anchor].copy()
        vel = np.asarray(state.vel, dtype=float)
        spin = np.asarray(state.spin, dtype=float)
        speeds = np.sqrt(np.sum(vel * vel, axis=1)) + (np.sqrt(np.sum(spin * spin, axis=1)) if params.rotating
                                                        else 0.0)
        self.scale = _power_of_two(float(np.max(speeds)) if n else 1.0)
        self.x, self.x_lo, self.v, self.v_lo, self.w, self.w_lo = (np.zeros((n, 3)) for _ in range(6))
        for d in range(3):
            # x - c exactly (two-sum), then wrapped into [-L/2, L/2) by k L, k in {-1, 0, 1}: one rounding at most
            hi, lo = cdd.two_sum(pos[:, d], -self.centre[d])
            wrap = np.floor((hi + 0.5 * box) / box) * box
            hi, lo2 = cdd.two_sum(hi, -wrap)
            self.x[:, d], self.x_lo[:, d] = cdd.fast_two_sum(hi, lo2 + lo)
        self.v[:] = vel / self.scale  # a power of two: exact
        if params.rotating:
            self.w[:] = spin / self.scale
        self.spin_const = spin.copy()  # smooth spheres keep their spins
        self.time0 = float(state.time)
        self.tk, self.tk_lo = np.zeros(n), np.zeros(n)
        self.head = -np.ones(m ** 3, dtype=np.int64)
        self.nxt, self.prv = -np.ones(n, dtype=np.int64), -np.ones(n, dtype=np.int64)
        self.ev_t, self.ev_lo = np.full(n, np.inf), np.zeros(n)
        self.ev_kind, self.ev_other, self.ev_count = (np.zeros(n, dtype=np.int64) for _ in range(3))
        self.ncoll = np.zeros(n, dtype=np.int64)
        self.lastp = -np.ones(n, dtype=np.int64) if lastp is None else np.array(lastp, dtype=np.int64)
        self.clock = np.array([0.0, 0.0, math.nan, 0.0])  # now (hi, lo), last collision (hi, lo; nan: none)
        self.coefficients = cdd.coefficients_dd(params)
        self.counts = np.zeros(3, dtype=np.int64)
        self.separated = self._separate_overlaps()
        self.cell = np.clip(np.floor((self.x + self.x_lo + 0.5 * box) / (box / m)).astype(np.int64), 0, m - 1)
        kbox.start_box(self.geometry, self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.cell,
                       self.head, self.nxt, self.prv, self.ev_t, self.ev_lo, self.ev_kind, self.ev_other,
                       self.ev_count, self.ncoll, self.lastp, 0.0, 0.0)

    def _close_pairs(self) -> list:
        """Pairs (i < j) whose centre distance (minimum image, float64 of both words) is below 2 + INPUT_OVERLAP;
        rows of the distance matrix in blocks (O(n^2) float64 work, once per start)."""
        p = self.x + self.x_lo
        out = []
        reach = (2.0 + INPUT_OVERLAP) ** 2
        for start in range(0, self.n, 256):
            d = p[None, :, :] - p[start:start + 256, None, :]
            d -= self.box * np.round(d / self.box)
            d2 = np.sum(d * d, axis=2)
            for a, j in zip(*np.nonzero(d2 < reach)):
                i = start + int(a)
                if int(j) > i:
                    out.append((i, int(j)))
        return out

    def _separate_overlaps(self) -> int:
        """Pairs of the float64 input overlapping by round-off (at most INPUT_OVERLAP) are moved apart along their
        normal to a gap equal to the overlap (in mpmath, rounded to double-double): a state within the input's own
        rounding that double-double can follow. Repeated while a move makes a new overlap. Returns the moves."""
        moved = 0
        for _ in range(INPUT_PASSES):
            before = moved
            with mpmath.workdps(START_DIGITS):
                f, box = mpmath.mpf, mpmath.mpf(self.box)
                for i, j in self._close_pairs():
                    d = [f(float(self.x[j, k])) + f(float(self.x_lo[j, k])) - f(float(self.x[i, k]))
                         - f(float(self.x_lo[i, k])) for k in range(3)]
                    d = [c - box * mpmath.nint(c / box) for c in d]
                    dist = mpmath.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
                    overlap = 2 - dist
                    if not 0 < overlap <= INPUT_OVERLAP:
                        continue
                    for k in range(3):
                        shift = d[k] / dist * overlap
                        for sphere, sign in ((j, 1), (i, -1)):
                            u = f(float(self.x[sphere, k])) + f(float(self.x_lo[sphere, k])) + sign * shift
                            self.x[sphere, k], self.x_lo[sphere, k] = cdd.from_mpf(u)
                    moved += 1
            if moved == before:
                break
        return moved

    def advance(self, stop_gap: float, budget: int, rec: tuple, max_events: int = EVENTS_PER_CHUNK,
                watched: Optional[np.ndarray] = None, resolve_after: float = math.inf,
                resolve_gap: float = 0.0) -> tuple:
        """One kernel call (:func:`collapsecli.kernels.many_body3d_dd.advance_box3d`)."""
        watched = np.zeros(self.n, dtype=np.int64) if watched is None else watched
        return kbox.advance_box3d(self.geometry, self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.w,
                                  self.w_lo, self.cell, self.head, self.nxt, self.prv, self.ev_t, self.ev_lo,
                                  self.ev_kind, self.ev_other, self.ev_count, self.ncoll, self.lastp, self.clock,
                                  self.coefficients, bool(self.params.rotating), stop_gap, budget, max_events, *rec,
                                  self.counts, watched, resolve_after, resolve_gap)

    def _positions(self) -> tuple:
        out, out_lo = np.empty((self.n, 3)), np.empty((self.n, 3))
        kbox.positions_at(self.x, self.x_lo, self.tk, self.tk_lo, self.v, self.v_lo, self.clock[0], self.clock[1],
                          out, out_lo)
        return out, out_lo

    def largest_normal_speed(self, pairs: list) -> float:
        """The largest |(v_j - v_i).n| (physical units) over ``pairs`` at the clock, from both words."""
        p, lo = self._positions()
        best = 0.0
        for i, j in pairs:
            d = (p[j] - p[i]) + (lo[j] - lo[i])
            d -= self.box * np.round(d / self.box)
            dv = (self.v[j] - self.v[i]) + (self.v_lo[j] - self.v_lo[i])
            best = max(best, abs(float(np.dot(dv, d))) / float(np.linalg.norm(d)))
        return best * self.scale

    def physical_time(self) -> float:
        return (self.clock[0] + self.clock[1]) / self.scale

    def state(self) -> SphereState:
        """Every sphere at the clock, rounded once to float64, in the cube's frame ``[0, L)`` (physical units)."""
        p, lo = self._positions()
        pos = np.mod(p + lo + self.centre[None, :], self.box)
        pos[pos >= self.box] = 0.0
        sc = self.scale
        spin = (self.w + self.w_lo) * sc if self.params.rotating else self.spin_const.copy()
        return SphereState(pos, (self.v + self.v_lo) * sc, spin, self.box, self.time0 + self.physical_time())


def _largest_normal_speed(state: SphereState, pairs: list) -> float:
    best = 0.0
    for i, j in pairs:
        d = np.asarray(state.pos[j], dtype=float) - np.asarray(state.pos[i], dtype=float)
        d -= state.box * np.round(d / state.box)
        dv = np.asarray(state.vel[j], dtype=float) - np.asarray(state.vel[i], dtype=float)
        best = max(best, abs(float(np.dot(dv, d))) / float(np.linalg.norm(d)))
    return best


def run_box3d(state: SphereState, anchor: int, params: CollisionParams, *, cascade: list,
              verify_gap: float = DEFAULT_VERIFY_GAP, trigger_time: float, max_collisions: int,
              lastp=None, resolve_gap: float = RESOLVED_GAP) -> BoxRun3D:
    """Continue the whole cube ``state`` in double-double and judge the cascade (module doc). ``cascade``: the
    spheres watched from the start; ``trigger_time``: physical time from ``state`` to the float64 trigger (a false
    alarm is called only past it); ``max_collisions``: the work cap (collisions of the whole box)."""
    if verify_gap < DD_GAP_LIMIT:
        raise ValueError(f"verify_gap {verify_gap:g} is below what double-double resolves ({DD_GAP_LIMIT:g})")
    box = Box3D(state, anchor, params, lastp)
    watched = np.zeros(state.n, dtype=np.int64)
    watched[np.asarray(cascade, dtype=np.int64)] = 1
    watch = DepthWatch(verify_gap, DD_GAP_LIMIT)
    rec = (np.empty(BOX_CHUNK), np.empty(BOX_CHUNK, dtype=np.int64), np.empty(BOX_CHUNK, dtype=np.int64),
           np.empty(BOX_CHUNK))
    gaps, pairs, times, fed, fed_at = [], [], [], [], []
    worst = 0.0

    def ended(status, **kw):
        finite = [g for g in fed if 0.0 < g < math.inf]
        c = box.counts
        return BoxRun3D(status, gaps, pairs, times, box.state(), min(finite) if finite else math.inf, worst,
                        counts={"events": int(c[0]), "crossings": int(c[1]), "stale": int(c[2]),
                                "input_moves": int(box.separated)}, watched=int(watched.sum()), **kw)

    def measured() -> dict:
        last_decade = max(watch.passages)
        since = fed_at[watch.passages.get(last_decade - FLOOR_DECADES, 0)]
        last = sorted(set(pairs[since:]))
        speeds = (_largest_normal_speed(state, last), box.largest_normal_speed(last))
        return dict(normal_speeds=speeds, opening_time=resolve_gap / speeds[1] if speeds[1] > 0.0 else math.inf,
                    free_time=mean_free_time3d(box.state()), steady=watch.floor_rate() is not None)

    stop_gap = DD_GAP_LIMIT
    stalled = False  # DD_GAP_LIMIT reached stalling: followed on while double-double resolves the gaps
    while len(gaps) < max_collisions:
        if box.counts[0] >= EVENTS_PER_COLLISION * max_collisions:
            return ended("max_events")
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
        if floor or (code == codes.COLLAPSED and not stalled):
            found = measured()
            if found["steady"] or found["opening_time"] > found["free_time"]:
                return ended("floor", settled_at=min(fed), per_decade=watch.rate, **found)
            stalled, stop_gap = True, 0.0
            if code == codes.COLLAPSED:
                continue
        if code == codes.PRECISION_LOST:
            if stalled or (fed and min(fed) < verify_gap):
                return ended("floor", settled_at=min(fed), below_floor=True, **measured())
            return ended("precision_lost")
        if code == codes.FLEW_APART:
            return ended("flew_apart")
        if code == kbox.RESOLVED:
            return ended("resolved")
    return ended("max_collisions")


def box_collisions3d(state: SphereState, params: CollisionParams, collisions: int, anchor: int = 0) -> list:
    """The first ``collisions`` collisions of the whole-cube double-double engine from ``state``:
    ``[(time, i, j, gap_after_previous), ...]`` (the mpmath twin is its oracle in the tests)."""
    box = Box3D(state, anchor, params)
    rec = (np.empty(collisions), np.empty(collisions, dtype=np.int64), np.empty(collisions, dtype=np.int64),
           np.empty(collisions))
    code, done, _ = box.advance(0.0, collisions, rec, EVENTS_PER_COLLISION * collisions)
    if code not in (codes.RUNNING, codes.FLEW_APART):
        raise RuntimeError(f"the whole-cube engine stopped with code {code}")
    return [(float(rec[3][k]) / box.scale, int(rec[1][k]), int(rec[2][k]), float(rec[0][k])) for k in range(done)]
