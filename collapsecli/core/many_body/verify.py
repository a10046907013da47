"""Verification of a many-body trigger in extended precision: the cascade's cluster, continued in isolation.

The separation criterion fires in float64 at a gap of 1e-12, where float64 resolves the cascade's gaps to only a
few digits; the confirmation window (:func:`~collapsecli.core.many_body.analysis.confirm_trigger`) is a heuristic.
The verification decides what the cascade does next (issue 13 item 5, DESIGN.md section 4):

1. **Where to start.** The driver keeps copies of the engine taken at chunk starts (:class:`SnapshotKeeper`;
   taken at fixed collision counts, :func:`snapshot_interval`). At a trigger the older of the two kept copies - at
   least a whole snapshot interval before the trigger's chunk, so before the cascade's few dozen collisions from
   1e-8 to 1e-12 - is replayed in the same float64 engine, bit for bit the same collisions (the run's own
   criterion and stops; how the calls are cut does not matter), to LOOKBACK collisions before the trigger. A
   scratch copy goes on from there with the criterion at EXTRACT_GAP = 1e-8, so that it stops at every collision
   of the cascade's disks below 1e-8, up to the trigger (a kernel stop and its continuation are not bit for bit
   the uninterrupted run, so this copy only chooses where; the exact replay then goes there). The state is taken
   at the latest of these stops at which every approaching pair of cascade disks
   is still at least RESOLVED_GAP = 1e-9 apart (:func:`approaching_gap`; float64 positions carry an error of
   ~ the ulp of the box side, ~1e-14, so such gaps have about five correct digits), or at the first stop if
   there is none. A cascade that lingers near contact for many collisions is so taken as late as it can be
   (outside disks have the least time to matter), and a single unrelated collision is taken right after itself.
2. **What to take.** The cascade's disks (:func:`cascade_disks`: the trigger pair and the disks joined to it by
   the recorded collisions of the last LAST_COLLISIONS with own gaps below CASCADE_GAP) and every disk whose
   surface gap to one of them is below NEIGHBOUR_GAP (two diameters), unwrapped from the periodic box around
   the trigger's disk, moved to the cluster's centre-of-mass frame and scaled to unit speed (the isolated
   dynamics is invariant under a common velocity boost and a velocity scale); then grown by every outside disk
   that could arrive within the verdict's horizon (*Growth*, below).
3. **How to continue.** On the precision ladder, from one initial condition (:func:`cluster_start`: the
   cluster's centre-of-mass frame, velocities scaled to unit largest speed, rounded once to double-double pairs,
   which mpmath holds exactly): first the compiled double-double kernel (:func:`run_isolated_dd`,
   :mod:`collapsecli.kernels.cluster_dd`; gaps to DD_GAP_LIMIT = 1e-28), then, only if the tail has not settled
   where double-double gives out or precision was lost, mpmath (:func:`run_isolated`, the kernel's generic twin
   over ``float`` or ``mpmath.mpf``) at :func:`verify_digits`. Both are event-driven engines of isolated disks (no
   box, no other disks) with the project's collision rule (:func:`collapsecli.core.collision.collide_twin` and
   its double-double twin) and stable pair collision time: every disk advanced at every event and the 2 (n - 1)
   pair predictions of the two colliders renewed, O(n) per collision. The criterion gap of each collision is the
   many-body kernel's: the pair's gap right after the previous collision.
4. **The verdict.** ``real`` ("verified collapse"): the criterion gap reaches ``verify_gap`` (default 1e-25, as in
   ``probability``) and the cascade goes on geometrically - its collisions per decade of gap, counted over the
   last SETTLE_DECADES decades, agree between the two halves within SETTLE_RTOL (plus SETTLE_SLACK collisions
   for the discreteness of a collision pattern); if not settled at ``verify_gap`` the run goes on, at most
   EXTRA_DECADES deeper, and settles or ends ``undecided``. ``false_alarm``: the cluster separates - no pair
   of it approaches any more, which for isolated ballistic disks is final (given at the depth reached,
   ``min_gap``). ``undecided``: a work cap (collisions, disk-collisions, the digits' depth) is hit or precision is lost
   first; never counted as either.

Why isolation is sound, and for how long it must hold. A collapsing cascade's collision times shrink
geometrically, t_k ~ t_0 q^k with q = r / lambda^2 < 1 in the linear theory (DESIGN.md section 2), while an outside
disk needs an ordinary time of the gas to arrive. The isolated continuation equals the embedded one as long as no
outside disk touches a cluster disk; the verdict needs that only up to a **horizon** T_horizon (physical time from
the extraction), which depends on the verdict:

- *real*: up to the accumulation point of the cascade, where its collisions pile up (the collapse has then
  happened). It is estimated from the settled geometric tail (:func:`accumulation_time`: the three passages of
  the settling test, W1 and W2 the times of the two blocks of decades, rho = W2 / W1, end at
  t_c + W2 rho / (1 - rho)).
- *false alarm*: up to the moment float64 resolves the cascade again - not until no pair approaches any more (a
  dense cluster goes on colliding long after the cascade has opened up, but those collisions are ordinary,
  resolved ones, which the float64 run follows itself). A collision is *deep* when its criterion gap is below
  RESOLVED_GAP = 1e-9, the replay's floor (float64 positions, error ~1e-14, resolve such gaps to ~5 digits). The
  cascade is resolved at the first event (or the start) after the deepest collision of the isolated run after
  which no deep collision is pending - no pair closer than RESOLVED_GAP is on a colliding course
  (:func:`deep_pending`; :attr:`IsolatedRun.resolved_time`). From then on the cluster's own dynamics makes no
  collision float64 cannot resolve. What happens later - an outside disk turning a receding pair at a tiny gap
  back, or, in a dense cluster, new deep collisions long after (measured: at t ~ 35 after a cascade resolved at
  0.03) - is new dynamics, which the float64 run follows as it follows every dense cluster of the gas, and
  which is a new trigger if it goes below the criterion.
- *undecided*: the time the isolated run lasted (a lower bound; it never counts).

**The speed bound.** T_reach = min over outside disks of g_o / (V_out + V_in): g_o the disk's smallest surface gap
to a cluster disk at the extraction, V_in the largest speed of a cluster disk during its isolated run (exact:
speeds change only at collisions, which the run records; plus the cluster's mean velocity), and V_out =
RELAY_FACTOR * max_o sqrt(|v_o|^2 + I omega_o^2) (spins only for eta < 1), where sqrt(|v|^2 + I omega^2) is the
speed a disk would have with all its kinetic energy translational. A collision never increases the pair's
energy, so after one collision with a disk of at most that energy a disk has at most twice it: V_out bounds the
speed of every outside disk that makes at most RELAY_COLLISIONS = 1 collision with other outside disks before
the horizon. That is the assumption (a chain of k relays would need sqrt(k + 1)); the rigorous bound
sqrt(2 E_total) would hold always but is ~sqrt(N) times larger. Free flight at a speed below V_out moves a disk
by less than V_out t, and the cluster disk it must touch by less than V_in t, so no contact comes before
g_o / (V_out + V_in). :attr:`ClusterVerification.isolation_margin` = T_reach / T_horizon; >= 1 means that, under
the bound, the isolated continuation is the embedded one up to the horizon.

**Growth** (:func:`verify_state`). The first cluster is the cascade and its neighbours within NEIGHBOUR_GAP (at
most FIRST_CLUSTER disks). After its isolated run every outside disk that could arrive within ADMIT_FACTOR
horizons is admitted and the isolated run repeated, until the margin is >= 1, MAX_CLUSTER disks or MAX_ROUNDS
runs. A verdict whose margin is still below 1 is 'undecided' with status 'not_isolated' (the isolated run's word
is kept in ``isolated_verdict``): it counts neither as a verified collapse nor as a verified false alarm.

Units: the many-body engine works in scaled units internally (velocities times a power-of-two scale, a moving
time origin; :mod:`collapsecli.core.many_body.engine`); :meth:`Engine.state` returns physical ones (R = 1, time in
R / v0), which is what is taken here. Inside the isolated run velocities are divided by the cluster's largest
relative speed; times are converted back when reported.
"""

from __future__ import annotations

import heapq
import math
import time as _time
from dataclasses import asdict, dataclass
from typing import Optional

import mpmath
import numpy as np

from collapsecli.core.collision import collide_twin, collision_time_twin, contact_excess_twin, sqrt
from collapsecli.core.many_body.analysis import CASCADE_GAP, LAST_COLLISIONS
from collapsecli.core.many_body.engine import ENGINE_ARRAYS, Checkpoint, Engine
from collapsecli.core import double_double as cdd
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import DD, DD_GAP_LIMIT, FLOAT64_THRESHOLD, MAX_DIGITS, digits_for_threshold
from collapsecli.kernels import cluster_dd as kcl
from collapsecli.kernels import status as codes

#: Verdict names (the words of the probability verification) and how a many-body report says them.
VERDICTS = ("real", "false_alarm", "undecided")
VERDICT_WORDS = {"real": "verified collapse", "false_alarm": "false alarm", "undecided": "undecided"}
#: ``--verify-gap``: the depth a cascade must reach (units of R); the default of ``probability``.
DEFAULT_VERIFY_GAP = 1e-25
#: Shallowest allowed --verify-gap is just below --gap (a verification must go deeper than the trigger); the
#: deepest keeps the digits (of verify_gap * 10^-EXTRA_DECADES, plus COORDINATE_DIGITS) within MAX_DIGITS.
MIN_VERIFY_GAP = 1e-250
#: The cascade state is taken where its criterion gap first falls below this (units of R): four decades above
#: the float64 trigger, where float64 (position error ~1e-14) still resolves the gaps to ~6 digits.
EXTRACT_GAP = 1e-8
#: ... at a stop whose approaching cascade pairs are all at least this far apart (units of R; module doc),
#: searched for among the last LOOKBACK collisions before the trigger (a cascade takes tens to a few hundred
#: collisions from 1e-8 to the trigger).
RESOLVED_GAP = 1e-9
LOOKBACK = 4000
#: Neighbours: every disk within this surface gap of a cascade disk (units of R): two diameters.
NEIGHBOUR_GAP = 4.0
#: The first cluster: the cascade and its nearest neighbours up to this many disks.
FIRST_CLUSTER = 64
#: Largest cluster after growth (module doc, *Growth*), chosen from the double-double kernel's wall time per
#: collision against the cluster size (benchmarks/bench_many_body_verify.py, size_cost, loaded 2-core machine):
#: 19 us at 16-32 disks, 0.28 ms at 64, 0.56 ms at 128, 1.3 ms at 256, 3.8 ms at 512. At 256 disks the
#: 20,000-collision cap costs ~26 s (5e6 disk-collisions, the work cap DEFAULT_VERIFY_MAX_WORK).
MAX_CLUSTER = 256
#: Growth: admit every outside disk that could arrive within this many horizons (the horizon of the grown
#: cluster's re-run is not known in advance and may lengthen); at most MAX_ROUNDS isolated runs per trigger.
ADMIT_FACTOR = 2.0
MAX_ROUNDS = 8
#: The speed bound of outside disks (module doc): the largest energy speed among them, times
#: sqrt(RELAY_COLLISIONS + 1) - what a disk can have after RELAY_COLLISIONS collisions, each with a disk of at
#: most that energy (a collision never increases a pair's kinetic energy, so one disk gets at most all of it).
RELAY_COLLISIONS = 1
RELAY_FACTOR = math.sqrt(RELAY_COLLISIONS + 1.0)
#: A settled cascade's time per block of decades must shrink at least by this factor for its accumulation point
#: to be estimated (:func:`accumulation_time`); otherwise its horizon is infinite.
MAX_TIME_RATIO = 0.9
#: The settling test: collisions per decade of criterion gap over the last SETTLE_DECADES decades, compared between
#: the two halves; settled if they differ by at most SETTLE_RTOL of the earlier half plus SETTLE_SLACK collisions
#: (a 3-disk collapse at r/lambda ~ 0.2 has ~1.4 collisions per decade, so one collision more or less in a half is
#: discreteness, not a trend). A stalling cascade (an almost-collapse slowing towards separation) needs more and
#: more collisions per decade and fails it.
SETTLE_DECADES = 6
SETTLE_RTOL = 0.3
SETTLE_SLACK = 2
#: How far below --verify-gap an unsettled cascade is followed before it is called undecided (decades).
EXTRA_DECADES = 10
#: Digits beyond :func:`digits_for_threshold` (which assumes coordinates ~3 R): coordinates of a cluster reach
#: ~100 R from its centre.
COORDINATE_DIGITS = 2
#: Work caps of one trigger's verification (never wall seconds: the same seed gives the same verdict on any machine
#: and under any load, issue 22 item 3). DEFAULT_VERIFY_MAX_COLLISIONS caps the collisions of one isolated run (a
#: cascade from 1e-8 to 1e-35 takes tens to a few thousand collisions); DEFAULT_VERIFY_MAX_WORK caps the
#: disk-collisions (collisions x cluster disks, the cost unit of the O(n)-per-collision engines) summed over every
#: run of one trigger - growth rounds and the climb. 5e6 disk-collisions are the old 20,000-collision cap at 256
#: disks (~26 s of the double-double kernel at the measured 5 us per disk-collision, loaded 2-core machine).
DEFAULT_VERIFY_MAX_COLLISIONS = 20_000
DEFAULT_VERIFY_MAX_WORK = 5_000_000
#: Collisions per call of the float64 re-run between checks of the run's wall-time deadline (the cut does not
#: change the replayed collisions).
REPLAY_CHUNK = 50_000
#: Contact tolerance of the isolated run in units of the arithmetic's round-off times the cluster's extent: a
#: predicted contact further off than this means lost precision (a gap of the input state, float64-rounded, is
#: allowed INPUT_CONTACT_TOL at a pair's first contact).
CONTACT_ULPS = 1e4
INPUT_CONTACT_TOL = 1e-11
#: Snapshots: the engine is copied at fixed collision counts, every SNAPSHOT_PER_DISK collisions per disk (at
#: least MIN_SNAPSHOT_INTERVAL collisions apart), so that where a verification starts - and so its verdict - does
#: not depend on the wall time. A copy costs ~190 bytes per disk against ~8 N collisions between copies (<1% of
#: the run); the replay from the older copy is at most two intervals of float64 collisions.
SNAPSHOT_PER_DISK = 16.0
MIN_SNAPSHOT_INTERVAL = 4096
#: Above this many disks only the newest engine copy is kept (memory: BYTES_PER_DISK = 512 of the budget is the
#: engine's, a copy ~190 bytes per disk); a trigger's cascade then has to start after the last chunk start.
TWO_COPIES_MAX_N = 2_000_000
#: With the TC model, the first this many would-be collapses are verified (under the plain rule; later ones are
#: only counted); unconfirmed triggers passed over are verified up to PASSED_VERIFY_MAX.
TC_VERIFY_MAX = 3
PASSED_VERIFY_MAX = 5
#: Collisions per call of the compiled rung between its depth and wall-time checks.
DD_CHUNK = 256
#: Event cap of the float64 re-run (no runaway guard: it repeats collisions the run already made).
_NO_EVENT_CAP = 2 ** 62


def check_verify_gap(verify_gap: float, gap_threshold: float) -> float:
    """``verify_gap`` as a float in [MIN_VERIFY_GAP, gap_threshold), else :class:`ParameterError` (``verify-gap``)."""
    return check_range("verify-gap", verify_gap, MIN_VERIFY_GAP, gap_threshold, hi_open=True)


def verify_digits(verify_gap: float) -> int:
    """mpmath digits of an isolated run to ``verify_gap``: those that resolve ``verify_gap * 10^-EXTRA_DECADES``
    (:func:`digits_for_threshold`) plus COORDINATE_DIGITS."""
    deep = verify_gap * 10.0 ** -EXTRA_DECADES
    digits = digits_for_threshold(max(deep, 10.0 ** -(MAX_DIGITS - 10)))
    return min(MAX_DIGITS, max(digits or 16, 16) + COORDINATE_DIGITS)


# ================================================================================================ snapshots ===
def engine_copy(engine: Engine) -> Checkpoint:
    """The engine's full state as an in-memory :class:`Checkpoint` (arrays copied): :meth:`Engine.restore` of it
    continues the same collisions bit for bit."""
    arrays = {name: np.array(getattr(engine, name), copy=True) for name in ENGINE_ARRAYS}
    return Checkpoint(engine.params, arrays, engine.box, {}, 0.0, [], 0.0, engine.tc, None)


def snapshot_interval(n: int) -> int:
    """Collisions between two engine copies of an ``n``-disk run: SNAPSHOT_PER_DISK collisions per disk, at least
    MIN_SNAPSHOT_INTERVAL."""
    return max(MIN_SNAPSHOT_INTERVAL, int(math.ceil(SNAPSHOT_PER_DISK * n / 2.0)))


class SnapshotKeeper:
    """The two newest engine copies, taken at the collision counts ``k * interval`` (one copy above
    TWO_COPIES_MAX_N disks: a copy is ~190 bytes per disk, over a third of the engine's memory budget per disk).

    The driver ends its chunks at :attr:`next_due` and calls :meth:`offer` before each chunk: a copy is taken when
    the engine's collision count has reached :attr:`next_due` (the first offer is always taken). Copies therefore
    sit at the same collisions whatever the machine's speed or load. :meth:`source` is the older copy (the newer
    one only while there is no older): at least one whole interval before the chunk in which a trigger fires, so
    before its cascade went below EXTRACT_GAP.
    """

    def __init__(self, n: int = 0, interval: Optional[int] = None):
        self.keep = 2 if n <= TWO_COPIES_MAX_N else 1
        self.interval = int(snapshot_interval(n) if interval is None else interval)
        self.copies: list = []
        self.next_due = 0

    def offer(self, engine: Engine) -> None:
        c = engine.collisions
        if self.copies and c < self.next_due:
            return
        self.copies = (self.copies + [engine_copy(engine)])[-self.keep:]
        self.next_due = (c // self.interval + 1) * self.interval

    def source(self) -> Optional[Checkpoint]:
        return self.copies[0] if self.copies else None


class VerificationStopped(Exception):
    """The run's wall-time deadline passed during a verification: the trigger stays undecided and the run stops
    at its wall-time cap (never a verdict of its own)."""


def check_deadline(deadline: Optional[float]) -> None:
    """:class:`VerificationStopped` if the wall-clock ``deadline`` (``time.perf_counter()`` seconds) has passed."""
    if deadline is not None and _time.perf_counter() > deadline:
        raise VerificationStopped("the run's --max-wall passed during a verification")


# ================================================================================================== cluster ===
def cascade_disks(events: dict, i: int, j: int, *, last: int = LAST_COLLISIONS,
                  cascade_gap: float = CASCADE_GAP) -> list:
    """The disks of the cascade ending in the trigger (i, j): i, j and every disk joined to them by a chain of
    the last ``last`` recorded collisions whose own gaps were below ``cascade_gap`` (sorted)."""
    ev_i = np.asarray(events["i"], dtype=np.int64)[-last:]
    ev_j = np.asarray(events["j"], dtype=np.int64)[-last:]
    own = np.asarray(events["own_gap"], dtype=float)[-last:]
    members = {int(i), int(j)}
    close = [(int(a), int(b)) for a, b, g in zip(ev_i, ev_j, own) if g < cascade_gap]
    grown = True
    while grown:
        grown = False
        for a, b in close:
            if (a in members) != (b in members):
                members |= {a, b}
                grown = True
    return sorted(members)


def approaching_gap(state, disks: list) -> float:
    """The smallest surface gap (units of R) between two of ``disks`` that approach each other (dx . dv < 0) in
    the :class:`ManyBodyState` ``state`` (minimum image); inf if no pair approaches."""
    k = np.asarray(disks, dtype=np.int64)
    box = state.box
    dx = np.subtract.outer(state.x[k], state.x[k])
    dy = np.subtract.outer(state.y[k], state.y[k])
    dx -= box * np.round(dx / box)
    dy -= box * np.round(dy / box)
    dvx = np.subtract.outer(state.vx[k], state.vx[k])
    dvy = np.subtract.outer(state.vy[k], state.vy[k])
    gap = np.hypot(dx, dy) - 2.0
    closing = (dx * dvx + dy * dvy) < 0.0
    np.fill_diagonal(closing, False)
    return float(np.min(gap[closing])) if closing.any() else math.inf


@dataclass(frozen=True)
class Cluster:
    """Disks taken out of the box: indices ``disks`` (cascade first), their unwrapped positions, physical
    velocities and spins (float64 arrays), ``cascade`` (how many of ``disks`` are the cascade's), the box
    ``collision`` count and physical ``time`` of the state, the smallest surface gap ``outside_gap`` between a
    cluster disk and any other disk (units of R), the largest speed ``v_max`` (|v| + |omega|) of all disks,
    ``outside_time``, the old free-flight estimate min_o gap_o / (s_o + s_cluster) (kept for comparison), and
    ``outside_speed``, the speed bound of every outside disk through the horizon (:func:`speed_bound`)."""

    disks: np.ndarray
    cascade: int
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    collision: int
    time: float
    outside_gap: float
    v_max: float
    outside_time: float = math.inf
    outside_speed: float = 0.0


def energy_speed(vx, vy, omega, inertia: float, rotating: bool) -> np.ndarray:
    """sqrt(|v|^2 + I omega^2): the speed a disk would have with all its kinetic energy translational (spins
    count only for rough disks, eta < 1: smooth ones never exchange spin energy)."""
    e2 = np.asarray(vx, dtype=float) ** 2 + np.asarray(vy, dtype=float) ** 2
    if rotating:
        e2 = e2 + inertia * np.asarray(omega, dtype=float) ** 2
    return np.sqrt(e2)


def speed_bound(energy_speeds) -> float:
    """The bound on the speed of an outside disk through the horizon: RELAY_FACTOR times the largest
    :func:`energy_speed` of the outside disks (module doc, *The speed bound*); 0 if there are none."""
    s = np.asarray(energy_speeds, dtype=float)
    return RELAY_FACTOR * float(np.max(s)) if s.size else 0.0


class _Box:
    """A :class:`ManyBodyState` seen from disk ``anchor``: positions unwrapped around it (minimum image), and the
    energy speeds of all disks."""

    def __init__(self, state, anchor: int, params: CollisionParams):
        box = state.box
        self.state = state
        self.anchor = int(anchor)
        dx = np.asarray(state.x, dtype=float) - state.x[anchor]
        dy = np.asarray(state.y, dtype=float) - state.y[anchor]
        self.dx = dx - box * np.round(dx / box)
        self.dy = dy - box * np.round(dy / box)
        self.speed = energy_speed(state.vx, state.vy, state.omega, params.I, params.rotating)

    def nearest_gaps(self, members, others=None) -> np.ndarray:
        """Smallest surface gap (units of R) of every disk of ``others`` (default: all) to the disks ``members``."""
        idx = np.arange(self.state.n) if others is None else np.asarray(others, dtype=np.int64)
        best = np.full(idx.size, np.inf)
        for k in members:
            best = np.minimum(best, np.hypot(self.dx[idx] - self.dx[k], self.dy[idx] - self.dy[k]) - 2.0)
        return best

    def candidates(self, members, reach: float) -> np.ndarray:
        """Outside disks that may be within surface gap ``reach`` of a member: those within the members' bounding
        circle (about their mean) widened by 2 + reach (O(N), so that an N = 10^6 box is not scanned per member)."""
        m = np.asarray(members, dtype=np.int64)
        cx, cy = float(np.mean(self.dx[m])), float(np.mean(self.dy[m]))
        radius = float(np.max(np.hypot(self.dx[m] - cx, self.dy[m] - cy)))
        near = np.hypot(self.dx - cx, self.dy - cy) <= radius + 2.0 + reach
        near[m] = False
        return np.flatnonzero(near)

    def cluster(self, disks: list, cascade: int, collision: int) -> Cluster:
        """The :class:`Cluster` of ``disks`` (cascade first; its first ``cascade`` are the cascade's)."""
        state = self.state
        pick = np.array(disks, dtype=np.int64)
        inside = np.zeros(state.n, dtype=bool)
        inside[pick] = True
        spin_speed = np.hypot(state.vx, state.vy) + np.abs(state.omega)
        outside_gap = outside_time = math.inf
        if not inside.all():
            others = np.flatnonzero(~inside)
            gaps = self.nearest_gaps(pick, others)
            outside_gap = float(np.min(gaps))
            closing = spin_speed[others] + float(np.max(spin_speed[pick]))
            with np.errstate(divide="ignore"):
                outside_time = float(np.min(np.where(closing > 0, np.maximum(gaps, 0.0) / closing, np.inf)))
        return Cluster(pick, int(cascade), self.dx[pick] + state.x[self.anchor], self.dy[pick] + state.y[self.anchor],
                       np.asarray(state.vx, dtype=float)[pick], np.asarray(state.vy, dtype=float)[pick],
                       np.asarray(state.omega, dtype=float)[pick], int(collision), float(state.time), outside_gap,
                       float(np.max(spin_speed)) if spin_speed.size else 0.0, outside_time,
                       speed_bound(self.speed[~inside]))


def _first_disks(box: _Box, cascade: list, neighbour_gap: float, max_disks: int) -> list:
    """The cascade and its neighbours within ``neighbour_gap`` (surface gap), nearest first, at most
    ``max_disks`` (the cascade always)."""
    cascade = [int(k) for k in cascade]
    others = box.candidates(cascade, neighbour_gap)
    gaps = box.nearest_gaps(cascade, others)
    close = gaps < neighbour_gap
    near = [int(k) for k in others[close][np.argsort(gaps[close], kind="stable")]]
    return cascade + [k for k in near if k not in cascade][:max(max_disks - len(cascade), 0)]


def take_cluster(state, cascade: list, anchor: int, collision: int, *, neighbour_gap: float = NEIGHBOUR_GAP,
                 max_disks: int = FIRST_CLUSTER, params: Optional[CollisionParams] = None) -> Cluster:
    """The cascade's disks and their neighbours within ``neighbour_gap`` (surface gap, units of R) from a
    :class:`ManyBodyState` (physical units), unwrapped around disk ``anchor`` (minimum image); at most
    ``max_disks`` (the cascade first, then the nearest neighbours). ``params`` (the collision rule; default
    rough, I = 1.5) decides whether spins count in the outside speed bound."""
    box = _Box(state, anchor, params or CollisionParams(0.5, 0.0, 1.5))
    return box.cluster(_first_disks(box, cascade, neighbour_gap, max_disks), len(cascade), collision)


# =========================================================================================== isolated engine ===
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
        self.target = -math.log10(verify_gap)
        self.deep = -math.log10(deep_gap)
        self.rate = math.nan
        self.keys: tuple = ()

    def feed(self, gap: float, index: int) -> Optional[str]:
        if not 0.0 < gap < 1.0:
            return None
        decade = math.floor(-math.log10(gap))
        for m in range(decade + 1):
            self.passages.setdefault(m, index)
        if decade < self.target:
            return None
        rate = settled_rate(self.passages, decade)
        if rate is not None:
            self.rate = rate
            half = SETTLE_DECADES // 2
            self.keys = tuple(self.passages[m] for m in (decade - 2 * half, decade - half, decade))
            return "settled"
        return "deep" if decade >= self.deep else None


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
@dataclass(frozen=True)
class ClusterVerification:
    """The verdict on one trigger (see the module doc).

    verdict: 'real', 'false_alarm' or 'undecided' (:data:`VERDICT_WORDS` for the report); reason: one sentence;
    status: how the isolated run ended; disks / cascade_disks: cluster size and the cascade's part;
    collisions: of the isolated run; min_gap: the smallest criterion gap it reached; start_gap: the criterion gap
    of the collision where the state was taken (units of R); start_collision: that collision's number in the
    run; rerun_collisions: float64 collisions re-run from the snapshot; per_decade: settled collisions per decade
    (nan unless real); digits: mpmath digits; isolation_margin: T_reach / T_horizon (module doc, >= 1 for every
    verdict that counts); seconds: wall time of the whole verification (re-run included); to_trigger: the run's
    recorded collisions among cluster disks from the extraction to the trigger, reproduced: how many of them, in
    order, the isolated run repeated (the check that extraction and isolation are faithful: equal, unless an
    outside disk took part); rungs: the arithmetic of each rung run ('dd', or 'dd+41' after a climb to 41-digit
    mpmath, or '41').
    horizon: T_horizon, how long (physical time from the extraction) the cluster had to be alone for the
    verdict (module doc); reach_time: T_reach, the earliest time an outside disk can touch it under the speed
    bound; closing_speed: that bound plus the cluster's largest speed (units of v0); rounds: isolated runs made
    (1 + the growths + a climb); admitted: disks added to the first cluster by the growths; isolated: T_reach >=
    T_horizon; isolated_verdict: what the isolated run said - equal to ``verdict`` when isolated, else the
    verdict is 'undecided' with status 'not_isolated' (the cluster reached MAX_CLUSTER disks or MAX_ROUNDS runs
    with an outside disk still able to arrive within the horizon); work: disk-collisions done (collisions x
    cluster disks, summed over the runs; capped by ``max_work``). ``seconds`` is reported, never used.
    """

    verdict: str
    reason: str
    status: str
    disks: int
    cascade_disks: int
    collisions: int
    min_gap: float
    start_gap: float
    start_collision: int
    rerun_collisions: int
    per_decade: float
    digits: int
    isolation_margin: float
    seconds: float
    to_trigger: int = 0
    reproduced: int = 0
    rungs: str = ""
    horizon: float = math.nan
    reach_time: float = math.nan
    closing_speed: float = math.nan
    rounds: int = 1
    admitted: int = 0
    isolated: bool = True
    isolated_verdict: str = ""
    work: int = 0

    @property
    def word(self) -> str:
        return VERDICT_WORDS[self.verdict]

    def as_dict(self) -> dict:
        return asdict(self)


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


def _ladder(cluster: Cluster, params: CollisionParams, *, verify_gap: float, max_collisions: int,
            deadline: Optional[float], digits: int, engine: str, climb: bool) -> tuple:
    """The isolated run of ``cluster``: double-double (to at most DD_GAP_LIMIT: a ``verify_gap`` below it ends the
    compiled rung 'deep' there), then (if ``climb`` and needed) mpmath at ``digits`` from the same initial
    condition. Returns ``(run, rungs, scale, climb_needed)``; ``run`` is never None."""
    deep_gap = verify_gap * 10.0 ** -EXTRA_DECADES
    start, scale = cluster_start(cluster, digits)
    rungs = []
    run = None
    if engine == "dd":
        arrays = [a.copy() for a in start]
        run = run_isolated_dd(*arrays, params, verify_gap=verify_gap, deep_gap=max(deep_gap, DD_GAP_LIMIT),
                              max_collisions=max_collisions, deadline=deadline)
        rungs.append(DD)
    needed = run is None or run.status == "precision_lost" or (run.status == "deep" and deep_gap < DD_GAP_LIMIT)
    if needed and (climb or run is None):
        # the climb: mpmath from the same initial condition (the double-double pairs, exact in mpf)
        with mpmath.workdps(digits):
            x, y, vx, vy, w = _mpf_start(start)
            run = run_isolated(x, y, vx, vy, w, params, verify_gap=verify_gap, deep_gap=deep_gap,
                               max_collisions=max_collisions, deadline=deadline, number=mpmath.mpf)
        rungs.append(str(digits))
        needed = False
    return run, rungs, scale, needed


def verify_cluster(cluster: Cluster, params: CollisionParams, *, verify_gap: float = DEFAULT_VERIFY_GAP,
                   max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS, deadline: Optional[float] = None,
                   digits: Optional[int] = None, start_gap: float = math.nan, rerun_collisions: int = 0,
                   recorded: Optional[dict] = None, engine: str = "dd", climb: bool = True) -> ClusterVerification:
    """Continue ``cluster`` isolated on the ladder and judge it, without growing it: compiled double-double first
    (:func:`run_isolated_dd`, to at most DD_GAP_LIMIT), climbing to mpmath at ``digits`` (default
    :func:`verify_digits`; :func:`run_isolated`) from the same initial condition only if the tail has not settled
    where double-double gives out, or precision was lost (``climb=False``: no climb; the verdict is then
    'undecided'); ``engine='mpmath'`` skips the compiled rung. ``max_collisions`` caps the isolated run (a work
    cap: the verdict never depends on the machine's speed); ``deadline`` (the run's --max-wall) raises
    :class:`VerificationStopped`. The horizon, reach time and margin are measured against the cluster's outside
    disks (:attr:`Cluster.outside_gap`, :attr:`Cluster.outside_speed`); a margin below 1 is reported (``isolated``
    False), not acted on - :func:`verify_state` grows the cluster. ``recorded``: the run's recorded collisions up
    to the trigger (columns of :meth:`Engine.events`), to count how many the isolated run reproduced."""
    started = _time.perf_counter()
    digits = verify_digits(verify_gap) if digits is None else int(digits)
    deep_gap = verify_gap * 10.0 ** -EXTRA_DECADES
    run, rungs, scale, _ = _ladder(cluster, params, verify_gap=verify_gap, max_collisions=max_collisions,
                                   deadline=deadline, digits=digits, engine=engine, climb=climb)
    # the deepest criterion gap from the extraction on (its own collision's included; a pair touching at the start
    # has gap ~0 and is left out)
    finite = [g for g in run.gaps + [start_gap] if 0.0 < g < math.inf]
    min_gap = min(finite) if finite else math.inf
    k = len(run.gaps)
    if run.status == "settled":
        verdict = "real"
        reason = (f"the cascade reached {run.settled_at:.3g} after {k} collisions in isolation, settled at "
                  f"{run.per_decade:.3g} collisions per decade of gap")
    elif run.status == "flew_apart":
        verdict = "false_alarm"
        reason = f"the cluster separated after {k} collisions in isolation, at a deepest gap of {min_gap:.3g}"
    else:
        verdict = "undecided"
        why = {"deep": f"reached {max(deep_gap, DD_GAP_LIMIT) if rungs == [DD] else deep_gap:.0e} without a "
                       f"settled rate",
               "max_collisions": f"hit the work cap of {max_collisions} collisions",
               "precision_lost": f"lost precision ({'+'.join(rungs)}; contact off by {run.worst_contact:.3g})"}
        reason = f"the isolated cluster {why.get(run.status, run.status)}; deepest gap {min_gap:.3g}"
    arithmetic = " then ".join("double-double" if r == DD else f"{r} digits" for r in rungs)
    reason += f" ({len(cluster.disks)} disks, {cluster.cascade} of the cascade, {arithmetic})"
    # isolation: the horizon against the earliest arrival of an outside disk (physical time)
    horizon = horizon_time(run, verdict) / scale
    cluster_speed = math.hypot(float(np.mean(cluster.vx)), float(np.mean(cluster.vy))) + scale * run.max_speed
    closing = cluster.outside_speed + cluster_speed
    reach = cluster.outside_gap / closing if closing > 0.0 else math.inf
    margin = reach / horizon if horizon > 0.0 else math.inf
    to_trigger, reproduced = _reproduced(cluster, run, recorded)
    return ClusterVerification(verdict, reason, run.status, int(len(cluster.disks)), int(cluster.cascade), k,
                               float(min_gap), float(start_gap), cluster.collision, int(rerun_collisions),
                               float(run.per_decade), digits, float(margin), _time.perf_counter() - started,
                               to_trigger, reproduced, "+".join(rungs), float(horizon), float(reach),
                               float(closing), 1, 0, bool(margin >= 1.0), verdict, int(k * len(cluster.disks)))


def verify_state(state, cascade: list, anchor: int, collision: int, params: CollisionParams, *,
                 verify_gap: float = DEFAULT_VERIFY_GAP, max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS,
                 max_work: int = DEFAULT_VERIFY_MAX_WORK, deadline: Optional[float] = None,
                 start_gap: float = math.nan, rerun_collisions: int = 0, recorded: Optional[dict] = None,
                 max_disks: int = MAX_CLUSTER, max_rounds: int = MAX_ROUNDS,
                 neighbour_gap: float = NEIGHBOUR_GAP) -> ClusterVerification:
    """Verify the cascade ``cascade`` of the :class:`ManyBodyState` ``state`` (taken at ``collision``) with a
    cluster grown until it is isolated through its horizon (module doc, *Growth*).

    Round 1 is the cascade and its neighbours within ``neighbour_gap`` (at most FIRST_CLUSTER disks; with
    ``neighbour_gap=inf`` and a box of at most that many disks the whole system: the oracle of the tests). After each
    isolated run (double-double only, no climb) every outside disk that could arrive within ADMIT_FACTOR times
    the horizon (surface gap below ADMIT_FACTOR * closing speed * horizon) is admitted, nearest first, up to
    ``max_disks``, then those that could so reach an admitted one, and so on (the closure, with the same speeds
    and horizon), and the run is repeated; it stops once no outside disk can arrive within the horizon, at
    ``max_disks``, after ``max_rounds`` runs or once the runs have done ``max_work`` disk-collisions (one work
    budget for all of them; each run also at most ``max_collisions``). The last cluster then climbs the ladder if
    its tail needs it (in what is left of the budget). A verdict still not isolated is 'undecided' (status
    'not_isolated'; the isolated verdict is kept in ``isolated_verdict``). No wall time enters: ``deadline`` only
    aborts (:class:`VerificationStopped`)."""
    box = _Box(state, anchor, params)
    disks = _first_disks(box, cascade, neighbour_gap, min(FIRST_CLUSTER, max_disks))
    first = len(disks)
    rounds = 0
    work = 0
    seconds = 0.0
    common = dict(verify_gap=verify_gap, deadline=deadline, start_gap=start_gap, rerun_collisions=rerun_collisions,
                  recorded=recorded)

    def budget(n_disks: int) -> int:
        return max(0, min(int(max_collisions), (int(max_work) - work) // max(n_disks, 1)))

    while True:
        cluster = box.cluster(disks, len(cascade), collision)
        v = verify_cluster(cluster, params, climb=False, max_collisions=budget(len(disks)), **common)
        rounds += 1
        work += v.work
        seconds += v.seconds
        if v.isolated or len(disks) >= max_disks or rounds >= max_rounds or budget(len(disks)) == 0:
            break
        reach = ADMIT_FACTOR * v.closing_speed * v.horizon
        before = len(disks)
        while len(disks) < max_disks:  # the closure: disks that could reach the admitted ones too
            others = box.candidates(disks, reach)
            gaps = box.nearest_gaps(disks, others)
            arriving = others[gaps < reach][np.argsort(gaps[gaps < reach], kind="stable")]
            if arriving.size == 0:
                break
            disks = disks + [int(k) for k in arriving[:max_disks - len(disks)]]
        if len(disks) == before:
            break
    if v.rungs == DD and v.status in ("precision_lost", "deep") and budget(len(disks)) > 0:
        again = verify_cluster(cluster, params, climb=True, max_collisions=budget(len(disks)), **common)
        if again.rungs != v.rungs:  # it did climb
            v = again
            rounds += 1
            work += v.work
            seconds += v.seconds
    fields = {**v.as_dict(), "rounds": rounds, "admitted": len(disks) - first, "seconds": seconds, "work": work}
    if v.status == "max_collisions" and budget(len(disks)) == 0:
        fields["reason"] = (f"{v.reason}; the verification's work cap of {int(max_work):,} disk-collisions is "
                            f"used up ({work:,})")
    if not v.isolated:
        where = (f"the cluster is at the cap of {max_disks} disks" if len(disks) >= max_disks
                 else f"after {rounds} runs")
        fields.update(verdict="undecided", status="not_isolated", reason=(
            f"not isolated: an outside disk can reach the cluster {v.reach_time:.3g} after the extraction, "
            f"within the verdict's horizon {v.horizon:.3g} (margin {v.isolation_margin:.3g}; {where}); "
            f"the isolated run said {VERDICT_WORDS[v.verdict]}: {v.reason}"))
    elif rounds > 1:
        fields["reason"] = f"{v.reason}; isolated after {rounds} runs, margin {v.isolation_margin:.3g}"
    return ClusterVerification(**fields)


def _reproduced(cluster: Cluster, run: IsolatedRun, recorded: Optional[dict]) -> tuple[int, int]:
    """``(to_trigger, reproduced)`` (:class:`ClusterVerification`): the run's recorded collisions after the
    extraction that involve a cluster disk, and how many of them the isolated run repeated in order (a collision
    with an outside disk ends the comparison)."""
    if recorded is None:
        return 0, 0
    where = {int(d): k for k, d in enumerate(cluster.disks)}
    after = np.asarray(recorded["collision"]) > cluster.collision
    ev_i, ev_j = np.asarray(recorded["i"])[after], np.asarray(recorded["j"])[after]
    mine = [(int(a), int(b)) for a, b in zip(ev_i, ev_j) if int(a) in where or int(b) in where]
    reproduced = 0
    for (a, b), pair in zip(mine, run.pairs):
        if a not in where or b not in where or tuple(sorted((where[a], where[b]))) != tuple(sorted(pair)):
            break
        reproduced += 1
    return len(mine), reproduced


def _replay(engine: Engine, end: int, gap_threshold: float, deadline: Optional[float] = None) -> int:
    """Advance ``engine`` to ``end`` collisions exactly as the run did: its own criterion ``gap_threshold`` (the
    kernel's stops at it, which the run made too, are continued from) and budget cuts of REPLAY_CHUNK collisions
    (between them the ``deadline`` is checked), which the kernel's event sequence does not depend on. Returns the
    last kernel code."""
    code = codes.RUNNING
    while engine.collisions < end:
        check_deadline(deadline)
        code = engine.run_chunk(min(end - engine.collisions, REPLAY_CHUNK), _NO_EVENT_CAP, gap_threshold, 0)
        if code not in (codes.RUNNING, codes.COLLAPSED):
            break
    return code


def _find_extraction(engine: Engine, end: int, cascade: list, deadline: Optional[float] = None) -> Optional[int]:
    """On a scratch copy: the collision (number) at which to take the cascade, or None if no stop involves it.

    The copy runs with the criterion at EXTRACT_GAP and stops at every collision of a cascade disk below it; the
    latest stop whose approaching cascade pairs are all RESOLVED_GAP apart is taken, else the first stop. A kernel
    stop followed by a continuation is not bit for bit the run's uninterrupted sequence (the stops come at other
    collisions than the run's), so the copy only chooses the collision; the state is then taken from an exact
    replay (:func:`_replay`)."""
    members = set(cascade)
    earliest = latest = None
    while engine.collisions < end:
        check_deadline(deadline)
        code = engine.run_chunk(min(end - engine.collisions, REPLAY_CHUNK), _NO_EVENT_CAP, EXTRACT_GAP, 0)
        if code == codes.COLLAPSED:
            stop = engine.trigger()
            if stop["i"] in members or stop["j"] in members:
                earliest = stop["collision"] if earliest is None else earliest
                if approaching_gap(engine.state(), cascade) >= RESOLVED_GAP:
                    latest = stop["collision"]
        elif code != codes.RUNNING:
            break
    return latest if latest is not None else earliest


def verify_trigger(source: Checkpoint, events: dict, trigger: dict, params: CollisionParams, *,
                   gap_threshold: float = FLOAT64_THRESHOLD, verify_gap: float = DEFAULT_VERIFY_GAP,
                   max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS, max_work: int = DEFAULT_VERIFY_MAX_WORK,
                   deadline: Optional[float] = None, lookback: int = LOOKBACK, **growth) -> ClusterVerification:
    """Verify the trigger ``trigger`` (``{collision, i, j, ...}``) of a run with separation criterion
    ``gap_threshold`` whose recorded collisions at the trigger are ``events``, from the engine copy ``source``
    taken before it (see the module doc).

    The float64 re-run: an exact replay (:func:`_replay`) from ``source`` to ``lookback`` collisions before the
    trigger; a scratch copy from there chooses the extraction collision (:func:`_find_extraction`); the exact
    replay goes on to it, and the cluster is taken from its state. ``params`` is the collision rule of the
    isolated run (the plain rule; with the TC model the run's own rule applies only to the float64 re-run, which
    repeats the run's collisions). Work caps ``max_collisions``, ``max_work`` (:func:`verify_state`); the
    run's wall-time ``deadline`` raises :class:`VerificationStopped`. ``growth``: ``max_disks``, ``max_rounds``,
    ``neighbour_gap`` of :func:`verify_state`.
    """
    started = _time.perf_counter()
    cascade = cascade_disks(events, trigger["i"], trigger["j"])
    engine = Engine.restore(source)
    first = engine.collisions
    end = int(trigger["collision"]) + 1  # collisions done once the trigger has been carried out
    _replay(engine, max(first, end - int(lookback)), gap_threshold, deadline)
    chosen = _find_extraction(Engine.restore(engine_copy(engine)), end, cascade, deadline)
    stop = end if chosen is None else int(chosen) + 1
    _replay(engine, max(stop, engine.collisions), gap_threshold, deadline)
    recorded = engine.events()
    start_gap = float(recorded["gap_after_previous"][-1]) if chosen is not None else math.nan
    result = verify_state(engine.state(), cascade, int(trigger["j"]), engine.collisions - 1, params,
                          verify_gap=verify_gap, max_collisions=max_collisions, max_work=max_work,
                          deadline=deadline, start_gap=start_gap, rerun_collisions=engine.collisions - first,
                          recorded=events, **growth)
    return ClusterVerification(**{**result.as_dict(), "seconds": _time.perf_counter() - started})
