"""The verdict on an isolated cluster, and its growth until isolated (the fast path of the whole box).

Part of :mod:`collapsecli.core.many_body.verify` (see its docstring for the method).
"""

from __future__ import annotations

import math
import time as _time
import mpmath
import numpy as np

from dataclasses import asdict, dataclass
from typing import Optional
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import DD, DD_GAP_LIMIT
from collapsecli.core.many_body.verify.constants import (VERDICT_WORDS, DEFAULT_VERIFY_GAP, NEIGHBOUR_GAP,
                                                         FIRST_CLUSTER, MAX_CLUSTER, ADMIT_FACTOR, MAX_ROUNDS,
                                                         EXTRA_DECADES, DEFAULT_VERIFY_MAX_COLLISIONS,
                                                         DEFAULT_VERIFY_MAX_WORK, verify_digits)
from collapsecli.core.many_body.verify.cluster import cascade_disks, Cluster, _Box, _first_disks
from collapsecli.core.many_body.verify.isolated import (IsolatedRun, run_isolated, cluster_start, _mpf_start,
                                                        run_isolated_dd, horizon_time)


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
