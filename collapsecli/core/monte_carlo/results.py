"""Results of a Monte Carlo sweep: running tallies per point, the published point results, and the tables.

Statistics: ``p = collapses / trials`` with the Wilson score interval (:func:`collapsecli.core.stats.
wilson_interval`, 95 %); for zero collapses the interval is ``[0, z^2 / (n + z^2)]``, the upper bound. Trials the
float64 engine could not decide (``precision_lost``, and ``max_collisions``: capped) are no evidence either way:
the interval spans counting them as non-collapses (``p_low``) and as collapses (``p_high``); ``undecided_trials``
counts them (:func:`spanning_interval`). The same holds for ``p_verified``, whose upper end also counts the
undecided candidates.
With verification (the default), every candidate is re-run on the precision ladder and classified
(:mod:`collapsecli.core.monte_carlo.verify`): ``p_verified`` counts the real collapses, ``p_deep`` the deep
transients (past the verification threshold, but not on a collapsing attractor), each with its Wilson interval;
false alarms and undecided candidates are counted and count in neither (see :class:`PointResult`).

:class:`ProbabilityResult` owns its output: :meth:`~ProbabilityResult.tables` gives ``probability.csv``,
``theta_hist.csv``, ``collisions_hist.csv`` (and ``verification.csv``) as named columns, and
:meth:`~ProbabilityResult.summary` the run in a few numbers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from collapsecli.core.monte_carlo.chunks import (COLLISION_BINS, COLLISION_HIGH, COLLISION_LOW, N_STATUS,
                                                 OUTCOMES, THETA_BINS, THETA_EDGES_DEG, ChunkResult)
from collapsecli.core.monte_carlo.verify import Verification
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.core.stats import wilson_interval

_CODE = dict(OUTCOMES)  # outcome name -> kernel status code (slot of the counts array)


@dataclass
class PointTally:
    """Running tallies of one parameter point (fixed size: memory does not grow with the trials)."""

    params: CollisionParams
    trials: int = 0
    counts: np.ndarray = field(default_factory=lambda: np.zeros(N_STATUS, dtype=np.int64))
    collision_hist: np.ndarray = field(default_factory=lambda: np.zeros((N_STATUS, COLLISION_BINS), dtype=np.int64))
    theta_hist: np.ndarray = field(default_factory=lambda: np.zeros(THETA_BINS, dtype=np.int64))
    total_collisions: int = 0
    position_draws: int = 0
    candidates: list = field(default_factory=list)  # the first `capacity` candidates by trial number
    verifications: list = field(default_factory=list)  # the candidates' verdicts (with verification)
    chunks_done: int = 0
    seconds: float = 0.0
    verify_seconds: float = 0.0

    def add(self, chunk: ChunkResult, capacity: int | None = None) -> None:
        """Add one finished chunk; keep the first ``capacity`` candidates by trial number (None: all); every
        verification the chunk carries is kept."""
        self.trials += chunk.n_trials
        self.counts += chunk.counts
        self.collision_hist += chunk.collision_hist
        self.theta_hist += chunk.theta_hist
        self.total_collisions += chunk.total_collisions
        self.position_draws += chunk.position_draws
        self.chunks_done += 1
        self.seconds += chunk.seconds
        self.verify_seconds += chunk.verify_seconds
        self.candidates.extend(chunk.candidates)
        if capacity is not None:  # bounded: sort now (else once, when read: a sort per chunk of every candidate
            self.sort_candidates()  # so far costs ~0.5 s per 2e7 trials at the paper's point)
            del self.candidates[capacity:]
        self.verifications.extend(chunk.verifications)

    def sort_candidates(self) -> list:
        """The kept candidates, sorted by trial number in place (chunks finish in any order); returns them."""
        self.candidates.sort(key=lambda c: c.trial)
        return self.candidates

    def outcome(self, name: str) -> int:
        """Trials that ended with outcome ``name`` (one of :data:`~collapsecli.core.monte_carlo.chunks.OUTCOMES`)."""
        return int(self.counts[_CODE[name]])


@dataclass(frozen=True)
class PointResult:
    """Collapse probability at one parameter point ``params`` (``r``, ``eta``, ``I`` read through).

    ``p`` = collapses / trials by the separation criterion, ``p_low``/``p_high`` its Wilson 95 % interval, spanning
    the ``undecided_trials`` (``precision_lost`` + ``max_collisions``) counted as non-collapses and as collapses.
    With verification: ``checked`` candidates were re-run on the precision ladder, ``real`` / ``deep_transients`` /
    ``false_alarms`` / ``undecided`` of them; ``verified_collapses`` = real count (exact when every candidate was
    checked, else the collapses scaled by real/checked) and ``p_verified`` with its interval (scaled likewise when
    sampled); ``p_deep`` likewise for the deep transients. ``theta_hist_real`` / ``theta_hist_false``: real
    collapses and false alarms per theta bin (of the checked candidates, at the float64 trigger angle).
    ``region_agreement``: of the decided candidates (real, deep or false), the share whose region test at the
    trigger angle (linear theory: collapse possible or not) agrees with the verdict (real or not).
    ``theta_hist``: collapses per theta bin (edges :attr:`theta_edges_deg`); ``collision_hist``: see
    :meth:`collisions_by_outcome`.
    """

    params: CollisionParams
    trials: int
    flew_apart: int
    collapsed: int
    max_collisions: int
    precision_lost: int
    p: float
    p_low: float
    p_high: float
    mean_collisions: float
    theta_hist: np.ndarray  # int64 (THETA_BINS,)
    collision_hist: np.ndarray  # int64 (N_STATUS, COLLISION_BINS), rows by kernel status code
    candidates: tuple = ()
    verifications: tuple = ()
    checked: int = 0
    real: int = 0
    deep_transients: int = 0
    false_alarms: int = 0
    undecided: int = 0
    verified_collapses: float = math.nan
    p_verified: float = math.nan
    p_verified_low: float = math.nan
    p_verified_high: float = math.nan
    p_deep: float = math.nan
    p_deep_low: float = math.nan
    p_deep_high: float = math.nan
    region_agreement: float = math.nan
    theta_hist_real: np.ndarray | None = None
    theta_hist_false: np.ndarray | None = None
    complete: bool = True  # every chunk of this point finished
    undecided_trials: int = 0  # precision_lost + max_collisions: neither collapse nor not (p_high counts them)

    @property
    def r(self) -> float:
        return self.params.r

    @property
    def eta(self) -> float:
        return self.params.eta

    @property
    def I(self) -> float:  # noqa: E743 - the paper's symbol
        return self.params.I

    @property
    def theta_edges_deg(self) -> np.ndarray:
        """Edges of the theta bins in degrees (THETA_BINS + 1 values)."""
        return THETA_EDGES_DEG

    def collisions_by_outcome(self) -> dict[str, np.ndarray]:
        """Per outcome name, trials per collision-count bin (bounds ``COLLISION_LOW``/``COLLISION_HIGH``)."""
        return {name: self.collision_hist[code] for name, code in OUTCOMES}


def spanning_interval(k: int, undecided: int, n: int) -> tuple:
    """``(low, high)``: the Wilson 95 % interval of ``k`` events in ``n`` trials when ``undecided`` further trials
    could be either: low end with them counted as non-events, high end with them counted as events."""
    low, high = wilson_interval(k, n)
    if undecided:
        high = wilson_interval(k + undecided, n)[1]
    return low, high


def _scaled(count: int, checked: int, k: int, n: int, low: float, high: float) -> tuple:
    """``(events, p, p_low, p_high)`` of ``count`` verdicts among ``checked`` of the ``k`` collapses in ``n`` trials:
    exact (Wilson) when every candidate was checked, else scaled by count/checked (both intervals combined)."""
    if checked == k:
        v_low, v_high = wilson_interval(count, n)
        return float(count), count / n, v_low, v_high
    f_low, f_high = wilson_interval(count, checked)
    return k * count / checked, (k / n) * count / checked, low * f_low, high * f_high


def _theta_by_verdict(candidates, verifications, verdict: str) -> np.ndarray:
    """Candidates with ``verdict`` per theta bin (their float64 trigger angle)."""
    theta = {c.trial: c.theta_deg for c in candidates}
    angles = [theta[v.trial] for v in verifications if v.verdict == verdict and v.trial in theta]
    counts, _ = np.histogram(np.minimum(angles, THETA_EDGES_DEG[-1] - 1e-9), bins=THETA_EDGES_DEG)
    return counts.astype(np.int64)


def _verified_fields(k: int, n: int, low: float, high: float, candidates, verifications: Sequence[Verification],
                     undecided_trials: int = 0) -> dict:
    """The verification fields of a point with ``k`` of ``n`` trials collapsed (interval ``low..high``); the upper
    end of ``p_verified`` also counts the undecided candidates and the ``undecided_trials`` as collapses."""
    checked = len(verifications)
    tally = {name: sum(v.verdict == name for v in verifications)
             for name in ("real", "deep_transient", "false_alarm", "undecided")}
    out = dict(verifications=tuple(verifications), checked=checked, real=tally["real"],
               deep_transients=tally["deep_transient"], false_alarms=tally["false_alarm"],
               undecided=tally["undecided"], theta_hist_real=_theta_by_verdict(candidates, verifications, "real"),
               theta_hist_false=_theta_by_verdict(candidates, verifications, "false_alarm"))
    decided = [v for v in verifications if v.verdict != "undecided" and v.trigger_theory]
    if decided:
        agree = sum((v.trigger_theory == "collapse_possible") == (v.verdict == "real") for v in decided)
        out["region_agreement"] = agree / len(decided)
    if checked:
        (out["verified_collapses"], out["p_verified"], out["p_verified_low"],
         out["p_verified_high"]) = _scaled(tally["real"], checked, k, n, low, high)
        open_ = tally["undecided"] + undecided_trials
        if open_ and checked == k:  # every candidate checked: the exact spanning interval
            out["p_verified_high"] = spanning_interval(tally["real"], open_, n)[1]
        elif open_:  # sampled: the scaled upper end, plus that of the undecided (a sum of upper ends, conservative)
            extra = _scaled(tally["undecided"], checked, k, n, low, high)[3] if tally["undecided"] else 0.0
            trials_high = wilson_interval(undecided_trials, n)[1] if undecided_trials else 0.0
            out["p_verified_high"] = min(1.0, out["p_verified_high"] + extra + trials_high)
        _, out["p_deep"], out["p_deep_low"], out["p_deep_high"] = _scaled(tally["deep_transient"], checked, k, n,
                                                                          low, high)
    return out


def point_result(tally: PointTally, run, verifications: Sequence[Verification] = ()) -> PointResult:
    """Turn the running tallies of a point of ``run`` (and verification verdicts) into a :class:`PointResult`."""
    n = tally.trials
    k = tally.outcome("collapsed")
    undecided = tally.outcome("precision_lost") + tally.outcome("max_collisions")
    low, high = spanning_interval(k, undecided, n) if n else (math.nan, math.nan)
    fields = dict(undecided_trials=undecided,
        params=tally.params, trials=n, **{name: tally.outcome(name) for name, _ in OUTCOMES},
        p=k / n if n else math.nan, p_low=low, p_high=high,
        mean_collisions=tally.total_collisions / n if n else math.nan,
        theta_hist=tally.theta_hist.copy(), collision_hist=tally.collision_hist.copy(),
        candidates=tuple(tally.sort_candidates()), complete=tally.chunks_done == run.n_chunks,
    )
    if verifications:
        fields.update(_verified_fields(k, n, low, high, tally.candidates, verifications, undecided))
    elif run.verify and k == 0 and n:
        zeros = np.zeros(THETA_BINS, dtype=np.int64)
        fields.update(verified_collapses=0.0, p_verified=0.0, p_verified_low=0.0, p_verified_high=high, p_deep=0.0,
                      p_deep_low=0.0, p_deep_high=high, theta_hist_real=zeros, theta_hist_false=zeros)
    return PointResult(**fields)


# ---------------------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------------------

#: Columns of probability.csv, one row per (r, eta) point, with the PointResult field each one shows.
PROBABILITY_COLUMNS = (
    ("r", "r"), ("eta", "eta"), ("I", "I"), ("trials", "trials"), ("collapses", "collapsed"), ("p", "p"),
    ("p_low", "p_low"), ("p_high", "p_high"), ("flew_apart", "flew_apart"), ("max_collisions", "max_collisions"),
    ("precision_lost", "precision_lost"), ("undecided_trials", "undecided_trials"),
    ("mean_collisions", "mean_collisions"), ("checked", "checked"),
    ("real", "real"), ("deep_transients", "deep_transients"), ("false_alarms", "false_alarms"),
    ("undecided", "undecided"), ("verified_collapses", "verified_collapses"), ("p_verified", "p_verified"),
    ("p_verified_low", "p_verified_low"), ("p_verified_high", "p_verified_high"), ("p_deep", "p_deep"),
    ("p_deep_low", "p_deep_low"), ("p_deep_high", "p_deep_high"), ("region_agreement", "region_agreement"),
    ("complete", "complete"))


def _columns(names: Sequence[str], rows) -> dict:
    """Named columns from an iterable of rows (tuples in the order of ``names``)."""
    cols = {name: [] for name in names}
    for row in rows:
        for name, value in zip(names, row):
            cols[name].append(value)
    return cols


def probability_columns(points: Sequence[PointResult]) -> dict:
    """Columns of probability.csv (one row per (r, eta) point)."""
    names = [name for name, _ in PROBABILITY_COLUMNS]
    return _columns(names, (tuple(getattr(p, attr) for _, attr in PROBABILITY_COLUMNS) for p in points))


def theta_columns(points: Sequence[PointResult]) -> dict:
    """Columns of theta_hist.csv: collapses per 10-degree bin of theta, per point."""
    names = ("r", "eta", "theta_lo_deg", "theta_hi_deg", "collapses", "trials", "p")
    edges = [float(e) for e in THETA_EDGES_DEG]
    return _columns(names, ((p.r, p.eta, edges[b], edges[b + 1], int(p.theta_hist[b]), p.trials,
                             int(p.theta_hist[b]) / p.trials if p.trials else math.nan)
                            for p in points for b in range(THETA_BINS)))


def collision_columns(points: Sequence[PointResult]) -> dict:
    """Columns of collisions_hist.csv: trials per bin of the collision count, by outcome (non-empty bins)."""
    outcomes = [name for name, _ in OUTCOMES]
    names = ("r", "eta", "collisions_lo", "collisions_hi", *outcomes, "all")

    def rows(p: PointResult):
        by_outcome = p.collisions_by_outcome()
        total = np.asarray(p.collision_hist).sum(axis=0)
        for b in np.flatnonzero(total):
            yield (p.r, p.eta, int(COLLISION_LOW[b]), int(COLLISION_HIGH[b]),
                   *(int(by_outcome[name][b]) for name in outcomes), int(total[b]))

    return _columns(names, (row for p in points for row in rows(p)))


#: Columns of verification.csv after (r, eta): the Verification field each one shows.
VERIFICATION_FIELDS = ("trial", "verdict", "status", "rungs", "collisions", "min_gap", "theta_deg", "lam", "theory",
                       "modulus_ratio", "residual", "tie_collisions", "trigger_theory")


def verification_columns(points: Sequence[PointResult], replay=None) -> dict:
    """Columns of verification.csv, sorted by (point, trial): one row per verified candidate: its trigger (``trigger_theta_deg``,
    ``trigger_collisions`` of the float64 run), the Verification fields and, if ``replay(point, trial)`` is given,
    the command that replays the trial (``replay`` column)."""
    names = ("r", "eta", "trigger_theta_deg", "trigger_collisions", *VERIFICATION_FIELDS) + (
        ("replay",) if replay is not None else ())

    def rows(p: PointResult):
        trigger = {c.trial: c for c in p.candidates}
        # by trial: the verdicts arrive in chunk-completion order, which depends on the workers' timing; sorted,
        # two identical runs write identical bytes (points keep the run's order)
        for v in sorted(p.verifications, key=lambda v: v.trial):
            c = trigger.get(v.trial)
            yield (p.r, p.eta, c.theta_deg if c else math.nan, c.collisions if c else -1,
                   *(getattr(v, name) for name in VERIFICATION_FIELDS)) + (
                ((replay(p, v.trial),) if replay is not None else ()))

    return _columns(names, (row for p in points for row in rows(p)))


class LazyTables(Mapping):
    """``{file name: columns}`` whose tables are formed when first read: a run that prints only probability.csv
    on stdout does not form verification.csv (one row and one replay command per candidate, ~3e4 per 2e7
    trials at the paper's point). Iteration and ``items()`` form them all, as a dict would hold them."""

    def __init__(self, makers: dict[str, Callable[[], dict]]):
        self._makers, self._made = makers, {}

    def __getitem__(self, name: str) -> dict:
        if name not in self._made:
            self._made[name] = self._makers[name]()  # KeyError for a name that is not a table
        return self._made[name]

    def __iter__(self):
        return iter(self._makers)

    def __len__(self) -> int:
        return len(self._makers)


@dataclass(frozen=True)
class ProbabilityResult:
    """Outcome of a sweep: one :class:`PointResult` per point of ``run``, a status (completed or interrupted).

    backend:         description of the back-end that ran the chunks.
    trials_computed: trials run by this call (not loaded from a checkpoint); ``trials_resumed``: loaded.
    seconds:         wall time of the run; ``verify_seconds``: worker time spent verifying, summed over the
                     chunks this call computed (it overlaps ``seconds`` on parallel workers).
    """

    points: tuple
    status: Status
    message: str
    run: object  # the ProbabilityRun
    backend: dict
    trials_computed: int
    trials_resumed: int
    seconds: float
    verify_seconds: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "status", Status.parse(self.status))

    @property
    def trials_per_second(self) -> float:
        return self.trials_computed / self.seconds if self.seconds > 0 else math.nan

    @property
    def verified(self) -> bool:
        """True if the candidates were verified (each finished chunk verified its own)."""
        return bool(self.run.verify)

    def point(self, params: CollisionParams) -> PointResult:
        """The result at the point ``params``."""
        return next(p for p in self.points if p.params == params)

    def tables(self) -> LazyTables:
        """``{file name: columns}``: probability.csv, theta_hist.csv, collisions_hist.csv (verification.csv), each
        formed when first read (:class:`LazyTables`)."""
        makers = {"probability.csv": lambda: probability_columns(self.points),
                  "theta_hist.csv": lambda: theta_columns(self.points),
                  "collisions_hist.csv": lambda: collision_columns(self.points)}
        if self.verified:
            makers["verification.csv"] = lambda: verification_columns(self.points, self.run.replay_command)
        return LazyTables(makers)

    def summary(self) -> dict:
        """The run in a few numbers (JSON-ready)."""
        return {"status": self.status.value, "message": self.message, "points": len(self.points),
                "trials_per_point": self.run.trials, "collapses": sum(p.collapsed for p in self.points),
                "trials_computed": self.trials_computed, "trials_resumed": self.trials_resumed,
                "trials_per_second": self.trials_per_second, "seconds": self.seconds,
                "verify_seconds": self.verify_seconds, "verified": self.verified,
                "verdicts": ({name: sum(getattr(p, attr) for p in self.points) for name, attr in
                              (("real", "real"), ("deep_transient", "deep_transients"),
                               ("false_alarm", "false_alarms"), ("undecided", "undecided"))}
                             if self.verified else None),
                "verify_rungs": self.rung_counts() if self.verified else None,
                "backend": self.backend}

    def rung_counts(self) -> dict:
        """Verified candidates by the rungs each one used, e.g. ``{'dd': 17046, 'dd+td': 111, 'dd+td+64': 6}``
        ('td': the compiled triple-double climb; a number: mpmath digits)."""
        counts: dict = {}
        for p in self.points:
            for v in p.verifications:
                counts[v.rungs] = counts.get(v.rungs, 0) + 1
        return dict(sorted(counts.items(), key=lambda item: (len(item[0]), item[0])))
