"""A trigger verified: the exact float64 replay to the extraction, then the whole box in double-double (the default) or
the isolated cluster, and the splice state.

Part of :mod:`collapsecli.core.many_body.verify` (see its docstring for the method).
"""

from __future__ import annotations

import math
import time as _time
import numpy as np

from typing import Optional
from collapsecli.core.many_body import whole_box
from collapsecli.core.many_body.engine import Checkpoint, Engine
from collapsecli.core.many_body.whole_box import DEFAULT_BOX_MAX_COLLISIONS
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import FLOAT64_THRESHOLD
from collapsecli.kernels import status as codes
from collapsecli.core.many_body.verify.constants import (DEFAULT_VERIFY_GAP, EXTRACT_GAP, RESOLVED_GAP, LOOKBACK,
                                                         DEFAULT_VERIFY_MAX_COLLISIONS, DEFAULT_VERIFY_MAX_WORK,
                                                         REPLAY_CHUNK, SETTLE_DECADES, _NO_EVENT_CAP)
from collapsecli.core.many_body.verify.snapshots import engine_copy, check_deadline
from collapsecli.core.many_body.verify.cluster import cascade_disks, approaching_gap
from collapsecli.core.many_body.verify.isolated import DepthWatch
from collapsecli.core.many_body.verify.verdict import ClusterVerification, verify_state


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


def _find_extraction(engine: Engine, end: int, cascade: list, deadline: Optional[float] = None,
                     earliest_resolved: bool = False) -> Optional[int]:
    """On a scratch copy: the collision (number) at which to take the cascade, or None if no stop involves it.

    The copy runs with the criterion at EXTRACT_GAP and stops at every collision of a cascade disk below it; the
    latest stop whose approaching cascade pairs are all RESOLVED_GAP apart is taken (the isolated cluster: its
    outside disks then have the least time to matter), or with ``earliest_resolved`` the first such stop (the
    whole box, which cuts nothing out, needs only a resolved start, and the search ends there), else the first
    stop. A kernel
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
                    if earliest_resolved:
                        break
        elif code != codes.RUNNING:
            break
    return latest if latest is not None else earliest


def verify_trigger(source: Checkpoint, events: dict, trigger: dict, params: CollisionParams, *,
                   gap_threshold: float = FLOAT64_THRESHOLD, verify_gap: float = DEFAULT_VERIFY_GAP,
                   max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS, max_work: int = DEFAULT_VERIFY_MAX_WORK,
                   max_box_collisions: int = DEFAULT_BOX_MAX_COLLISIONS, deadline: Optional[float] = None,
                   lookback: int = LOOKBACK, engine: str = "box", **growth) -> ClusterVerification:
    """Verify the trigger ``trigger`` (``{collision, i, j, ...}``) of a run with separation criterion
    ``gap_threshold`` whose recorded collisions at the trigger are ``events``, from the engine copy ``source``
    taken before it (see the module doc); :func:`verify_trigger_spliced` also returns the splice state."""
    return verify_trigger_spliced(source, events, trigger, params, gap_threshold=gap_threshold,
                                  verify_gap=verify_gap, max_collisions=max_collisions, max_work=max_work,
                                  max_box_collisions=max_box_collisions, deadline=deadline, lookback=lookback,
                                  engine=engine, **growth)[0]


def verify_trigger_spliced(source: Checkpoint, events: dict, trigger: dict, params: CollisionParams, *,
                           gap_threshold: float = FLOAT64_THRESHOLD, verify_gap: float = DEFAULT_VERIFY_GAP,
                           max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS,
                           max_work: int = DEFAULT_VERIFY_MAX_WORK,
                           max_box_collisions: int = DEFAULT_BOX_MAX_COLLISIONS, deadline: Optional[float] = None,
                           lookback: int = LOOKBACK, engine: str = "box", **growth) -> tuple:
    """The verdict on ``trigger`` and, for a false alarm of the whole box, the state to continue from.

    The float64 re-run: an exact replay (:func:`_replay`) from ``source`` to ``lookback`` collisions before the
    trigger; a scratch copy from there chooses the extraction collision (:func:`_find_extraction`); the exact
    replay goes on to it. Then (``engine='box'``, the default) the whole box is continued in double-double
    (:mod:`collapsecli.core.many_body.whole_box`; cap ``max_box_collisions``): its verdict is final unless it reaches
    the double-double floor unsettled ('deep') or the box is too small for it, where the isolated cluster
    (:func:`verify_state`, climbing to mpmath) decides - counted only if isolated (margin >= 1). ``engine='cluster'``:
    the isolated cluster only (the earlier method; ``growth``: ``max_disks``, ``max_rounds``, ``neighbour_gap``).
    ``params`` is the collision rule of the continuation (the plain rule; with the TC model the run's own rule
    applies only to the float64 re-run). Work caps only; the run's wall-time ``deadline`` raises
    :class:`VerificationStopped`. Returns ``(verification, splice)``: ``splice`` is the whole box's resolved
    double-double state rounded to float64 (a :class:`ManyBodyState`, physical units) after a false alarm of the
    whole box, else None.
    """
    started = _time.perf_counter()
    cascade = cascade_disks(events, trigger["i"], trigger["j"])
    replayed = Engine.restore(source)
    first = replayed.collisions
    end = int(trigger["collision"]) + 1  # collisions done once the trigger has been carried out
    _replay(replayed, max(first, end - int(lookback)), gap_threshold, deadline)
    chosen = _find_extraction(Engine.restore(engine_copy(replayed)), end, cascade, deadline,
                              earliest_resolved=engine == "box")
    stop = end if chosen is None else int(chosen) + 1
    _replay(replayed, max(stop, replayed.collisions), gap_threshold, deadline)
    recorded = replayed.events()
    start_gap = float(recorded["gap_after_previous"][-1]) if chosen is not None else math.nan
    state = replayed.state()
    common = dict(start_gap=start_gap, rerun_collisions=replayed.collisions - first, recorded=events)
    splice = None
    result = None
    if engine == "box":
        try:
            run = whole_box.run_box(state, int(trigger["j"]), params, cascade=cascade, verify_gap=verify_gap,
                                    trigger_time=float(trigger["time"]) - float(state.time),
                                    watch_factory=DepthWatch, resolve_gap=RESOLVED_GAP,
                                    max_collisions=max_box_collisions, deadline=deadline,
                                    check_deadline=check_deadline)
        except whole_box.BoxTooSmall as exc:
            run, why = None, str(exc)
        if run is not None and run.status != "deep":
            result = _box_verification(run, cascade, replayed.collisions - 1, max_box_collisions, **common)
            splice = whole_box.without_overlaps(run.state) if result.verdict == "false_alarm" else None
        else:
            why = why if run is None else (f"the whole box reached the double-double floor without a settled rate "
                                           f"({len(run.gaps)} collisions)")
    if result is None:
        result = verify_state(state, cascade, int(trigger["j"]), replayed.collisions - 1, params,
                              verify_gap=verify_gap, max_collisions=max_collisions, max_work=max_work,
                              deadline=deadline, **common, **growth)
        if engine == "box":
            result = ClusterVerification(**{**result.as_dict(), "reason": f"{result.reason}; isolated cluster, "
                                            f"since {why}"})
    return ClusterVerification(**{**result.as_dict(), "seconds": _time.perf_counter() - started}), splice


def _box_verification(run, cascade: list, collision: int, cap: int, *, start_gap: float, rerun_collisions: int,
                      recorded: Optional[dict]) -> ClusterVerification:
    """The :class:`ClusterVerification` of a whole-box run (:func:`whole_box.run_box`): nothing is outside the box,
    so the isolation margin is infinite; ``work`` counts collisions x disks as for the isolated runs."""
    n, k = run.state.n, len(run.gaps)
    min_gap = min([g for g in [run.min_gap, start_gap] if 0.0 < g < math.inf], default=math.inf)
    where = f"(the whole box of {n} disks in double-double, {run.watched} disks watched, {len(cascade)} of the cascade)"
    if run.status == "settled":
        verdict, reason = "real", (f"the cascade reached {run.settled_at:.3g} after {k} collisions of the box, "
                                   f"settled at {run.per_decade:.3g} collisions per decade of gap {where}")
    elif run.status == "floor":
        start, end = run.normal_speeds
        fell = f" ({math.log10(start / end):.3g} decades)" if start > 0.0 and end > 0.0 else ""
        if run.below_floor:
            how = (f"unresolved until double-double no longer resolved its gaps (at its normal relative speed it "
                   f"needed {run.opening_time:.3g} to open to {RESOLVED_GAP:g}; the gas's mean free time is "
                   f"{run.free_time:.3g})")
        elif run.steady:
            how = (f"without stalling ({run.per_decade:.3g} collisions per decade over its last {SETTLE_DECADES} "
                   f"decades, not growing)")
        else:
            how = (f"with its relative motion stopped: at its normal relative speed the cascade needs "
                   f"{run.opening_time:.3g} to open to {RESOLVED_GAP:g}, longer than the gas's mean free time "
                   f"{run.free_time:.3g}")
        verdict, reason = "real", (f"the cascade went on to the double-double floor (deepest {run.settled_at:.3g}) after "
                                   f"{k} collisions of the box {how}; its normal relative speeds fell from "
                                   f"{start:.3g} to {end:.3g}{fell} {where}")
    elif run.status == "resolved":
        verdict, reason = "false_alarm", (f"the cascade was resolved again after {k} collisions of the box, at a "
                                          f"deepest gap of {min_gap:.3g}; the run goes on from that state {where}")
    else:
        words = {"max_collisions": f"hit the work cap of {cap:,} collisions of the box",
                 "max_events": f"hit the work cap of {whole_box.EVENTS_PER_COLLISION} events per allowed collision",
                 "precision_lost": f"lost precision (contact off by {run.worst_contact:.3g})",
                 "flew_apart": "froze: no disk has an event"}
        verdict = "undecided"
        reason = f"the whole box {words.get(run.status, run.status)}; deepest gap {min_gap:.3g} {where}"
    after = np.asarray(recorded["collision"]) > collision if recorded is not None else np.zeros(0, dtype=bool)
    mine = list(zip(np.asarray(recorded["i"])[after], np.asarray(recorded["j"])[after])) if recorded else []
    reproduced = 0
    for (a, b), pair in zip(mine, run.pairs):
        if tuple(sorted((int(a), int(b)))) != pair:
            break
        reproduced += 1
    return ClusterVerification(verdict, reason, run.status, n, len(cascade), k, float(min_gap), float(start_gap),
                               int(collision), int(rerun_collisions), float(run.per_decade), 0, math.inf, 0.0,
                               len(mine), reproduced, "box-dd", math.nan, math.inf, math.nan, 1, 0, True, verdict,
                               int(k) * n)
