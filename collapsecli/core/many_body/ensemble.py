"""Many-body ensembles (paper Sec. V): the fraction of runs that collapse within the run length against r, with
its binomial standard error and Wilson interval, on the shared back-end (:mod:`collapsecli.core.backend`).

A run that reaches its collision cap without collapsing has answered "no" and is counted (``capped``); runs stopped
for other reasons (runaway events, lost precision, interruption, wall time) decided nothing and are counted apart
(``undecided``; DESIGN.md section 4).

The outcome is the verified one first (with ``settings.verify``, the default): every run goes on past its verified
false alarms and undecided triggers and stops at a verified collapse or at its caps
(:func:`~collapsecli.core.many_body.driver.simulate`), so ``collapsed`` counts the runs with a verified collapse
within the cap and ``fraction`` is their share of the decided runs - no bracket. A run whose verdict is
'undecided' (a passed trigger left undecided by a work cap, or the wall-time cap during a verification) decided
nothing and is counted in ``undecided`` with the runs cut short. The criterion's figures stay beside, labelled as
such: ``criterion_collapsed`` counts the decided runs in which the float64 criterion confirmed a trigger (what a
``--no-verify`` run stops at), ``criterion_fraction`` with its Wilson interval. ``passed_false_alarms`` and
``passed_undecided`` count the verified false alarms and undecided triggers the runs went on past. Without the
verification ``collapsed`` is the criterion's (``outcome`` = 'criterion').
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from collapsecli.core.many_body.driver import RunSettings, simulate
from collapsecli.core.many_body.scene import (DEFAULT_NU, box_side, cell_layout, check_area_fraction,
                                              check_disk_count, initial_state)
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.run import Status
from collapsecli.core.stats import wilson_interval

#: Largest ``--seeds`` (ensemble members per r value; the member list is kept in memory).
MAX_SEEDS = 10 ** 6
#: Member statuses that decide nothing about collapse within the run length: the run was stopped by something
#: else than its collision cap (runaway event count, lost precision, interruption, wall time).
UNDECIDED_STATUSES = (Status.MAX_EVENTS.value, Status.PRECISION_LOST.value, Status.INTERRUPTED.value,
                      Status.WALL_TIME.value)
#: The status of a run that reached its collision cap: "no collapse within the run length", a decided outcome.
CAPPED_STATUS = Status.MAX_COLLISIONS.value


@dataclass(frozen=True)
class EnsembleSpec:
    """One ensemble member: r, eta, I, n, nu, the initial-state seed key and the run settings (picklable)."""

    r: float
    eta: float
    inertia: float
    n: int
    nu: float
    seed: int
    member: int
    settings: RunSettings
    placement: str = "random"


def member_seed(seed: int, member: int) -> int:
    """The initial-state seed of member ``member``: a stream of ``SeedSequence(seed)`` keyed by the member."""
    seq = np.random.SeedSequence(seed, spawn_key=(member,))
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def replay_command(spec: EnsembleSpec) -> str:
    """The ``collapse many-body`` command line that repeats member ``spec`` alone (a single run whose ``--seed`` is
    the member's own initial-state seed, :func:`member_seed`, with the ensemble's physics and caps)."""
    import shlex

    s = spec.settings
    argv = ["collapse", "many-body", "--n", str(spec.n), "--r", repr(spec.r), "--eta", repr(spec.eta),
            "--I", repr(spec.inertia), "--nu", repr(spec.nu), "--seed", str(member_seed(spec.seed, spec.member)),
            "--placement", spec.placement, "--gap", repr(s.gap_threshold)]
    if s.max_collisions is not None:
        argv += ["--max-collisions", str(s.max_collisions)]
    if s.max_collisions_per_particle is not None:
        argv += ["--max-cpp", repr(s.max_collisions_per_particle)]
    if not s.rescale:
        argv += ["--no-rescale"]
    if s.tc:
        argv += ["--tc", repr(s.tc), "--tc-tangential", s.tc_tangential]
    argv += ["--verify-gap", repr(s.verify_gap)] if s.verify else ["--no-verify"]
    return shlex.join(argv)


def run_member(spec: EnsembleSpec) -> dict:
    """Run one ensemble member (module-level, for the back-end's workers); returns a small summary dict.

    The initial state depends on ``(seed, member)`` only, not on r: every r value sees the same K initial
    states (common random numbers), so differences between r values are not sampling noise of the scenes.
    A member interrupted by Ctrl-C re-raises KeyboardInterrupt, so the ensemble stops as a whole.
    """
    params = CollisionParams(spec.r, spec.eta, spec.inertia)
    state = initial_state(spec.n, spec.nu, seed=member_seed(spec.seed, spec.member), inertia=spec.inertia,
                          rotating=params.rotating, placement=spec.placement)
    res = simulate(params, state, spec.settings)
    status = Status.parse(res.status)
    if status is Status.INTERRUPTED:
        # Ctrl-C in this process (serial back-end): stop the whole ensemble, not just this member.
        raise KeyboardInterrupt
    v = res.verification
    counts = res.passed_counts or {}
    confirmed = (res.confirmation is not None and res.confirmation.confirmed) or any(
        f.get("confirmed") for f in res.false_alarms)
    return {"r": spec.r, "member": spec.member, "seed": member_seed(spec.seed, spec.member),
            "replay": replay_command(spec), "status": status.value, "verdict": res.verdict,
            "criterion_verdict": "confirmed collapse" if confirmed else "no confirmed trigger",
            "verification": "off" if not spec.settings.verify else ("" if v is None else v.verdict),
            "collisions_per_particle": res.collisions_per_particle, "time": res.time,
            "distinct_disks": int(res.line.disks.size), "straightness": res.line.straightness,
            "passed_over_triggers": res.passed_count, "passed_false_alarms": int(counts.get("false_alarm", 0)),
            "passed_undecided": int(counts.get("undecided", 0)), "wall_time": res.wall_time,
            "verify_wall_time": res.verify_seconds,  # all verifications of the run (seconds; reported only)
            "verify_min_gap": math.nan if v is None else v.min_gap,
            "verify_disks": 0 if v is None else v.disks,
            "verify_collisions": 0 if v is None else v.collisions,
            "verify_isolation_margin": math.nan if v is None else v.isolation_margin,
            "verify_reproduced": 0 if v is None else v.reproduced,
            "verify_to_trigger": 0 if v is None else v.to_trigger,
            "verify_isolated": "" if v is None else bool(v.isolated),
            "verify_rounds": 0 if v is None else v.rounds,
            "verify_work": 0 if v is None else v.work}


@dataclass(frozen=True, eq=False)
class EnsembleResult:
    """Fraction of runs that collapse within the cap, per r (arrays over ``r``; verified collapses with the
    verification, ``outcome`` 'verified', else the criterion's), the criterion's figures beside, and every member's
    summary.

    The question an ensemble answers is Sec. V's: does a run collapse within its length (the collision caps
    ``--max-collisions`` / ``--max-cpp``)? A run that reaches the cap without collapsing has answered "no" and is
    counted (``capped``, part of ``runs``); runs stopped for other reasons (:data:`UNDECIDED_STATUSES`: runaway
    events, lost precision, interruption, wall time) decided nothing and are counted apart (``undecided``).
    runs: decided runs per r (the denominator, capped ones included). stderr: binomial standard error
    ``sqrt(p (1 - p) / runs)``; ci_low, ci_high: the 95% Wilson score interval (meaningful also at p = 0 or 1, where
    the standard error vanishes; nan where no run was decided).
    """

    status: Status
    message: str
    r: np.ndarray
    runs: np.ndarray
    collapsed: np.ndarray
    fraction: np.ndarray
    stderr: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    members: list
    undecided: np.ndarray = None
    capped: np.ndarray = None
    outcome: str = "criterion"
    criterion_collapsed: np.ndarray = None
    criterion_fraction: np.ndarray = None
    criterion_ci_low: np.ndarray = None
    criterion_ci_high: np.ndarray = None
    passed_false_alarms: np.ndarray = None
    passed_undecided: np.ndarray = None

    def columns(self) -> dict:
        """The columns of ``ensemble.csv``, one row per r: the outcome (verified with the verification) first,
        the criterion's figures after it, labelled ``criterion_*``."""
        undecided = np.zeros_like(self.runs) if self.undecided is None else self.undecided
        capped = np.zeros_like(self.runs) if self.capped is None else self.capped
        nan = np.full(self.runs.shape, np.nan)
        zero = np.zeros_like(self.runs)
        pick = lambda a, empty: empty if a is None else a  # noqa: E731
        return {"r": self.r, "outcome": np.full(self.runs.shape, self.outcome), "runs": self.runs,
                "collapsed": self.collapsed, "capped": capped, "undecided": undecided, "fraction": self.fraction,
                "stderr": self.stderr, "ci95_low": self.ci_low, "ci95_high": self.ci_high,
                "criterion_collapsed": pick(self.criterion_collapsed, zero),
                "criterion_fraction": pick(self.criterion_fraction, nan),
                "criterion_ci95_low": pick(self.criterion_ci_low, nan),
                "criterion_ci95_high": pick(self.criterion_ci_high, nan),
                "passed_false_alarms": pick(self.passed_false_alarms, zero),
                "passed_undecided": pick(self.passed_undecided, zero)}

    def tables(self) -> dict:
        """``ensemble.csv`` and, once a member has finished, ``ensemble_runs.csv`` (one row per member)."""
        out = {"ensemble.csv": self.columns()}
        if self.members:
            out["ensemble_runs.csv"] = {name: [m[name] for m in self.members] for name in self.members[0]}
        return out

    def summary(self) -> dict:
        """Flat summary: status, message, the r values and the counts per r."""
        cols = self.columns()
        return {"status": str(self.status), "message": self.message, "members": len(self.members),
                **{k: np.asarray(v).tolist() for k, v in cols.items()}}


def member_decided(member: dict) -> bool:
    """True if an ensemble member's run decided the question: it collapsed (verified, or by the criterion without
    the verification), or reached its collision cap without; not a run cut short or left 'undecided'."""
    return member["status"] not in UNDECIDED_STATUSES and member.get("verdict") != "undecided"


def check_ensemble(r_values, eta: float, inertia: float, n: int, nu: float, *, seeds: int, workers=None,
                   scheduler=None) -> list:
    """Validate everything an ensemble needs before any work or output; returns the r values as floats.

    Raises :class:`ParameterError` for any r outside [0, 1], eta, I, seeds outside 1..MAX_SEEDS, n, nu, the
    cell layout and the back-end options (--workers, --scheduler).
    """
    from collapsecli.core.backend import check_backend_options

    r_list = [check_range("r", r, 0.0, 1.0) for r in np.atleast_1d(np.asarray(r_values, dtype=float))]
    CollisionParams(r_list[0], eta, inertia)  # validates eta and I
    check_range("seeds", seeds, 1, MAX_SEEDS)
    nu = check_area_fraction(nu)
    n = check_disk_count(n, nu)
    cell_layout(box_side(n, nu), n)
    check_backend_options(workers, scheduler)
    return r_list


#: Member verdicts that count as a collapse: verified, or the criterion's when the verification is off.
COLLAPSE_VERDICTS = ("verified collapse", "confirmed collapse")


def _tally(results: list, seeds: int, count: int) -> dict:
    """Counts per r from the members' summaries (None: not finished): runs (decided), collapsed, undecided,
    capped, criterion (decided runs whose criterion confirmed a trigger), passed false alarms and undecided."""
    names = ("runs", "collapsed", "undecided", "capped", "criterion", "passed_false", "passed_undecided")
    t = {k: np.zeros(count, dtype=np.int64) for k in names}
    for idx, res in enumerate(results):
        if res is None:
            continue
        ir = idx // seeds
        if not member_decided(res):
            t["undecided"][ir] += 1
            continue
        t["runs"][ir] += 1
        t["collapsed"][ir] += res["verdict"] in COLLAPSE_VERDICTS
        t["capped"][ir] += res["status"] == CAPPED_STATUS
        t["criterion"][ir] += res.get("criterion_verdict") == "confirmed collapse"
        t["passed_false"][ir] += res.get("passed_false_alarms", 0)
        t["passed_undecided"][ir] += res.get("passed_undecided", 0)
    return t


def summarize_ensemble(status: Status, message: str, r_values, results: list, seeds: int,
                       verify: bool = False) -> EnsembleResult:
    """The :class:`EnsembleResult` of member summaries ``results`` (spec order: r major, ``seeds`` per r; None for a
    member not finished). Dimension-free: the 3D ensemble (:mod:`collapsecli.core.many_body3d.ensemble`) uses it
    too."""
    t = _tally(results, seeds, len(r_values))
    runs, coll, undecided, capped = t["runs"], t["collapsed"], t["undecided"], t["capped"]
    frac = np.where(runs > 0, coll / np.maximum(runs, 1), np.nan)
    err = np.where(runs > 0, np.sqrt(frac * (1 - frac) / np.maximum(runs, 1)), np.nan)
    low, high = wilson_interval(coll, runs)
    what = "verified collapses (extended precision)" if verify else "confirmed collapses (float64 criterion)"
    message += f"; the fraction counts {what} within the collision cap"
    if undecided.sum():
        message += (f"; {int(undecided.sum())} run(s) undecided (cut short: {', '.join(UNDECIDED_STATUSES)}, or a "
                    "trigger left undecided by a work cap) are counted apart; the fractions and intervals are over "
                    "the decided runs only")
    if capped.sum():
        message += (f"; {int(capped.sum())} run(s) reached the collision cap without collapsing and count as "
                    "'no collapse within the run length'")
    extra = {}
    if verify:
        crit = t["criterion"]
        extra = {"outcome": "verified", "criterion_collapsed": crit,
                 "criterion_fraction": np.where(runs > 0, crit / np.maximum(runs, 1), np.nan),
                 "passed_false_alarms": t["passed_false"], "passed_undecided": t["passed_undecided"]}
        extra["criterion_ci_low"], extra["criterion_ci_high"] = wilson_interval(crit, runs)
        message += (f"; the criterion (float64) confirmed a trigger in {int(crit.sum())} decided run(s) "
                    f"(criterion_fraction); the runs went on past {int(t['passed_false'].sum())} verified false "
                    f"alarm(s) and {int(t['passed_undecided'].sum())} undecided trigger(s)")
    return EnsembleResult(status, message, np.asarray(r_values), runs, coll, frac, err, low, high,
                          [m for m in results if m is not None], undecided, capped, **extra)


def ensemble(r_values, eta: float, inertia: float, n: int, nu: float = DEFAULT_NU, *, seeds: int = 8, seed: int = 0,
             settings: RunSettings = RunSettings(), placement: str = "random", workers: Optional[int] = None,
             scheduler: Optional[str] = None, observer: Optional[Callable[[int, int, dict], None]] = None
             ) -> EnsembleResult:
    """``seeds`` independent runs at each r on the shared back-end (:mod:`collapsecli.core.backend`).

    Returns the fraction of collapses per r (verified ones with ``settings.verify``, else the criterion's) with its
    binomial standard error and Wilson interval.
    ``observer(done, total, member_summary)`` is called in this process as runs finish.
    """
    # fail early on bad input rather than in every worker
    r_values = check_ensemble(r_values, eta, inertia, n, nu, seeds=seeds, workers=workers, scheduler=scheduler)
    seeds = int(seeds)
    specs = [EnsembleSpec(float(r), float(eta), float(inertia), int(n), float(nu), int(seed), k, settings, placement)
             for r in r_values for k in range(seeds)]
    status, message, results = run_members(run_member, specs, workers=workers, scheduler=scheduler,
                                           preload=["collapsecli.core.many_body"], observer=observer)
    return summarize_ensemble(status, message, r_values, results, seeds, verify=settings.verify)


def run_members(member_fn, specs: list, *, workers=None, scheduler=None, preload=(), observer=None):
    """Run ``member_fn`` (module-level) on every spec on the shared back-end; returns ``(status, message,
    results)`` with ``results`` in spec order (None for a member not finished when interrupted).
    ``observer(done, total, member_summary)`` is called in this process as runs finish."""
    from collapsecli.core.backend import open_backend

    results: list = [None] * len(specs)
    done = [0]

    def on_result(index, spec, result):
        results[index] = result
        done[0] += 1
        if observer is not None:
            observer(done[0], len(specs), result)

    status, message = Status.COMPLETED, f"{len(specs)} runs"
    try:
        with open_backend(workers=workers, scheduler=scheduler, preload=list(preload)) as backend:
            backend.map(member_fn, specs, on_result)
    except KeyboardInterrupt:
        status, message = Status.INTERRUPTED, f"interrupted after {done[0]} of {len(specs)} runs"
    return status, message, results
