"""Constants of the many-body verification: verdict words, depths, caps (work, never wall seconds), growth and snapshot
schedules; the --verify-gap check and the mpmath digits.

Part of :mod:`collapsecli.core.many_body.verify` (see its docstring for the method).
"""

from __future__ import annotations

import math

from collapsecli.core.params import check_range
from collapsecli.core.precision import MAX_DIGITS, digits_for_threshold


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
