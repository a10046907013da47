"""Verification of a many-body trigger in extended precision: the whole box continued in double-double (the
default, :mod:`collapsecli.core.many_body.whole_box`), or the cascade's cluster continued in isolation (the fast
path and the climb below double-double).

Since issue 22 the default engine continues **every disk** in double-double from the extraction described in step
1 below (:func:`verify_trigger_spliced`): no cluster is cut out of its gas, so no verdict rests on an isolation
margin; ``undecided`` comes only from an explicit work cap, stated in the reason. After a false alarm the run
continues from the whole box's resolved double-double state rounded to float64 (the splice). The isolated cluster
(steps 2-4 below) is used when the whole box reaches the double-double floor unsettled (the cascade then climbs to
mpmath) or the box has fewer than four cells of side two per row; its verdict then counts only if isolated
(margin >= 1), as before. Caps count work - collisions, collisions x disks, digits -, never wall seconds; the
run's --max-wall only aborts a verification (the trigger stays undecided, the run stops at its wall-time cap).
The package's modules: :mod:`.constants`, :mod:`.snapshots` (engine copies at fixed collision counts),
:mod:`.cluster`, :mod:`.isolated`, :mod:`.verdict`, :mod:`.trigger`.

The isolated cluster (the earlier method, kept as the fast path):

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

# the names of the package, re-exported (private ones too: the tests and benchmarks use them)
from collapsecli.core.many_body.verify.constants import (  # noqa: F401
    VERDICTS, VERDICT_WORDS, DEFAULT_VERIFY_GAP, MIN_VERIFY_GAP, EXTRACT_GAP, RESOLVED_GAP, LOOKBACK, NEIGHBOUR_GAP,
    FIRST_CLUSTER, MAX_CLUSTER, ADMIT_FACTOR, MAX_ROUNDS, RELAY_COLLISIONS, RELAY_FACTOR, MAX_TIME_RATIO,
    SETTLE_DECADES, SETTLE_RTOL, SETTLE_SLACK, EXTRA_DECADES, COORDINATE_DIGITS, DEFAULT_VERIFY_MAX_COLLISIONS,
    DEFAULT_VERIFY_MAX_WORK, REPLAY_CHUNK, CONTACT_ULPS, INPUT_CONTACT_TOL, SNAPSHOT_PER_DISK, MIN_SNAPSHOT_INTERVAL,
    TWO_COPIES_MAX_N, TC_VERIFY_MAX, PASSED_VERIFY_MAX, DD_CHUNK, _NO_EVENT_CAP, check_verify_gap, verify_digits
)
from collapsecli.core.many_body.verify.snapshots import (  # noqa: F401
    engine_copy, snapshot_interval, SnapshotKeeper, VerificationStopped, check_deadline
)
from collapsecli.core.many_body.verify.cluster import (  # noqa: F401
    cascade_disks, approaching_gap, Cluster, energy_speed, speed_bound, _Box, _first_disks, take_cluster
)
from collapsecli.core.many_body.verify.isolated import (  # noqa: F401
    IsolatedRun, settled_rate, DepthWatch, deep_pending, run_isolated, cluster_start, _mpf_start, run_isolated_dd,
    accumulation_time, horizon_time
)
from collapsecli.core.many_body.verify.verdict import (  # noqa: F401
    ClusterVerification, _ladder, verify_cluster, verify_state, _reproduced
)
from collapsecli.core.many_body.verify.trigger import (  # noqa: F401
    _replay, _find_extraction, verify_trigger, verify_trigger_spliced, _box_verification
)
