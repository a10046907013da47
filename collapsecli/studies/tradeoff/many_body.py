"""The many-body chart: the separation threshold against the collapse verdicts of a few many-body runs.

Thresholds 1e-9 .. 1e-14 and below what float64 resolves, on the same initial states
(:func:`~collapsecli.core.many_body.simulate`): confirmed collapses, false alarms, the collisions per disk at the
stop, and trigger gaps that float64 cannot resolve. Thresholds below the engine's ``MIN_THRESHOLD`` (which
``RunSettings`` refuses) are run on the bare engine to show what the raw criterion would report there.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from collapsecli.core import many_body as mb
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status, run_chunked
# The engine's clock slots of the trigger gap and the worst contact: core.many_body has no public name for them yet.
from collapsecli.kernels import many_body as mbk
from collapsecli.studies.tradeoff.timing import COMPLETED, INTERRUPTED, Budget, OutOfBudget, columns, stopped

#: Fig. 6's parameters (N = 1024, r = 0.7, eta = 0.3, I = 1.5, nu = 0.22): they collapse within ~100 collisions
#: per disk. Thresholds 1e-9 .. 1e-14 (the issue's) and 1e-15, 1e-16, below what float64 resolves.
MB_PARAMS = CollisionParams(0.7, 0.3, 1.5)
MB_N = 1024
MB_NU = 0.22
MB_THRESHOLDS = (1e-9, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14, 1e-15, 1e-16)
MB_SEEDS = 4
#: Collisions-per-disk cap of a run (the paper's runs collapse well before).
MB_MAX_CPP = 5000.0
#: The many-body engine keeps positions relative to cells of side s (~2.2 R), so a relative vector carries
#: round-off ~ulp(s) from each end: a gap below MB_RESOLUTION_ULPS * ulp(s) (~9e-16) is noise, not a measured gap.
MB_RESOLUTION_ULPS = 2.0
#: Raw-engine chunks: at least RAW_MIN_CHUNK collisions (a quarter of the disks for large N), with an event cap of
#: RAW_EVENTS_PER_COLLISION events per collision plus RAW_EVENTS_PER_DISK per disk (cell crossings of a chunk; a
#: chunk beyond it is a runaway, status max_events).
RAW_MIN_CHUNK = 256
RAW_EVENTS_PER_COLLISION = 100
RAW_EVENTS_PER_DISK = 10


def _raw_trigger_run(params, state, threshold: float, max_cpp: float) -> dict:
    """Drive the many-body engine directly with a threshold below the one :class:`~collapsecli.core.many_body.
    RunSettings` accepts (``MIN_THRESHOLD``), to show what the raw separation criterion would do there.

    Runs chunks (:func:`~collapsecli.core.run.run_chunked`) until the engine stops (COLLAPSED = the raw criterion
    fired; no confirmation) or the cap. A KeyboardInterrupt ends the whole measurement (raised again).
    """
    t0 = _time.perf_counter()
    engine = mb.Engine(state, params)
    cap = int(math.ceil(max_cpp * state.n / 2.0))
    chunk = max(RAW_MIN_CHUNK, state.n // 4)
    max_events = RAW_EVENTS_PER_COLLISION * chunk + RAW_EVENTS_PER_DISK * state.n

    def step(budget: int) -> tuple[int, int]:
        before = engine.collisions
        code = engine.run_chunk(budget, max_events, threshold)
        return code, engine.collisions - before

    status = run_chunked(step, cap=cap, chunk=chunk).status
    if status is Status.INTERRUPTED:
        raise KeyboardInterrupt
    gap = float(engine.clock[mbk.F_TRIGGER_GAP]) if status is Status.COLLAPSED else math.nan
    return {"status": status.value, "cpp": 2.0 * engine.collisions / state.n, "gap": gap,
            "verdict": "raw trigger (unconfirmed)" if status is Status.COLLAPSED else "no collapse",
            "worst": float(engine.clock[mbk.F_WORST_CONTACT]), "wall": _time.perf_counter() - t0}


@dataclass(frozen=True)
class ManyBodyRun:
    """One many-body run at one threshold and seed: how it ended and the trigger that stopped it."""

    gap_threshold: float
    seed: int
    status: str
    verdict: str
    collisions_per_particle: float
    false_alarms: int
    trigger_gap: float
    unresolved_trigger: bool  # the trigger gap is below the float64 resolution of positions in the box
    worst_contact_gap: float
    wall_s: float
    accepted: bool  # the engine's RunSettings accepts this threshold (else: raw engine, no confirmation)


@dataclass(frozen=True)
class ThresholdPoint:
    """All seeds at one threshold: counts of confirmed collapses, false alarms, unresolved triggers, statuses."""

    gap_threshold: float
    runs: int
    accepted: bool  # False: below many_body.MIN_THRESHOLD, measured on the raw engine (no confirmation)
    confirmed: int
    raw_triggers: int  # runs stopped by the raw criterion without confirmation (only when not accepted)
    false_alarms: int
    unresolved_triggers: int  # triggers whose gap is below the float64 resolution (see ManyBodyTradeoff)
    other_status: int  # runs that ended neither 'collapsed' nor 'max_collisions' (precision_lost, max_events, ...)
    median_cpp: float
    median_wall_s: float
    statuses: str


@dataclass(frozen=True)
class ManyBodyTradeoff:
    """The many-body chart: every run, and one :class:`ThresholdPoint` per threshold measured."""

    status: Status
    message: str
    params: CollisionParams
    n: int
    nu: float
    resolution: float  # MB_RESOLUTION_ULPS * eps * L: smallest gap float64 positions in the box resolve
    runs: tuple
    points: tuple
    elapsed_s: float

    def columns(self) -> dict:
        return columns(self.points)

    def run_columns(self) -> dict:
        return columns(self.runs)

    def tables(self) -> dict:
        """``many_body.csv`` (one row per threshold) and ``many_body_runs.csv``, when any threshold was measured."""
        return {"many_body.csv": self.columns(), "many_body_runs.csv": self.run_columns()} if self.points else {}

    def summary_rows(self) -> list[tuple]:
        """Rows ``(chart, point, cost_s, cost, quantity, value)`` of the study's summary table."""
        return [("many-body", f"threshold {m.gap_threshold:g}", m.median_wall_s, "median_s_per_run", q, v)
                for m in self.points
                for q, v in (("confirmed", m.confirmed), ("false_alarms", m.false_alarms),
                             ("unresolved_triggers", m.unresolved_triggers), ("median_cpp", m.median_cpp))]

    def validity_rows(self) -> list[tuple]:
        """Per threshold: whether float64 resolves its trigger gaps."""
        rows = []
        for m in self.points:
            ok = m.unresolved_triggers == 0
            rows.append((f"many-body threshold {m.gap_threshold:g}" + ("" if m.accepted else " (refused; raw engine)"),
                         "trigger gaps resolved" if ok else
                         f"{m.unresolved_triggers} of {m.runs} trigger gaps below the float64 resolution "
                         f"{self.resolution:.0e}",
                         f"{m.confirmed} confirmed, {m.raw_triggers} raw triggers, {m.false_alarms} false alarms "
                         f"in {m.runs} runs (N={self.n})"))
        return rows


def _run_at(params, state, threshold: float, seed: int, max_cpp: float, resolution: float) -> ManyBodyRun:
    """One run at ``threshold``: the driver with confirmation, or the raw engine below its MIN_THRESHOLD."""
    if threshold < getattr(mb, "MIN_THRESHOLD", 0.0):  # refused by RunSettings: show what the raw criterion does
        try:
            raw = _raw_trigger_run(params, state, threshold, max_cpp)
        except (AttributeError, TypeError, IndexError) as exc:  # the engine's internals changed
            raw = {"status": "unavailable", "verdict": f"raw engine unavailable ({exc})",
                   "cpp": math.nan, "gap": math.nan, "worst": math.nan, "wall": 0.0}
        return ManyBodyRun(threshold, seed, raw["status"], raw["verdict"], raw["cpp"], 0, raw["gap"],
                           bool(raw["gap"] < resolution), raw["worst"], raw["wall"], False)
    res = mb.simulate(params, state, mb.RunSettings(gap_threshold=threshold, max_collisions_per_particle=max_cpp))
    gap = float(res.trigger["gap"]) if res.trigger is not None else math.nan
    return ManyBodyRun(threshold, seed, str(res.status), res.verdict, res.collisions_per_particle,
                       len(res.false_alarms), gap, bool(gap < resolution), res.worst_contact_gap, res.wall_time,
                       True)


def _threshold_point(threshold: float, mine: list) -> ThresholdPoint:
    names = sorted({r.status for r in mine})
    return ThresholdPoint(
        gap_threshold=threshold, runs=len(mine), accepted=all(r.accepted for r in mine),
        confirmed=sum(r.verdict == "confirmed collapse" for r in mine),
        raw_triggers=sum(r.verdict.startswith("raw trigger") for r in mine),
        false_alarms=sum(r.false_alarms for r in mine),
        unresolved_triggers=sum(r.unresolved_trigger for r in mine),
        other_status=sum(r.status not in ("collapsed", "max_collisions") for r in mine),
        median_cpp=float(np.median([r.collisions_per_particle for r in mine])),
        median_wall_s=float(np.median([r.wall_s for r in mine])),
        statuses=";".join(f"{s}:{sum(r.status == s for r in mine)}" for s in names))


def measure_many_body(params: CollisionParams = MB_PARAMS, thresholds=MB_THRESHOLDS, *, n: int = MB_N,
                      nu: float = MB_NU, seeds: int = MB_SEEDS, seed: int = 0, max_cpp: float = MB_MAX_CPP,
                      budget_s: Optional[float] = None,
                      observer: Optional[Callable[[str], None]] = None) -> ManyBodyTradeoff:
    """Many-body chart: every threshold on the same ``seeds`` initial states (seeds ``seed .. seed + seeds - 1``).

    Seeds go in the outer loop, so an early budget stop leaves every threshold measured on the same states.
    """
    budget = Budget(budget_s)
    runs, status, message = [], COMPLETED, "every threshold and seed measured"
    thresholds = tuple(float(t) for t in thresholds)
    resolution = MB_RESOLUTION_ULPS * float(np.spacing(mb.cell_layout(mb.box_side(int(n), nu))[1]))
    try:
        for k in range(int(seeds)):
            state = mb.initial_state(int(n), nu, seed=seed + k, inertia=params.I, rotating=params.rotating)
            for th in thresholds:
                if budget.expired():
                    raise OutOfBudget
                if observer is not None:
                    observer(f"many-body: seed {seed + k}, threshold {th:g}")
                runs.append(_run_at(params, state, th, seed + k, max_cpp, resolution))
    except OutOfBudget:
        status, message = stopped(budget_s, f"{len(runs)} runs")
    except KeyboardInterrupt:
        status, message = INTERRUPTED, f"interrupted after {len(runs)} runs"
    points = [_threshold_point(th, [r for r in runs if r.gap_threshold == th]) for th in thresholds
              if any(r.gap_threshold == th for r in runs)]
    return ManyBodyTradeoff(status, message, params, int(n), float(nu), resolution, tuple(runs), tuple(points),
                            budget.elapsed())
