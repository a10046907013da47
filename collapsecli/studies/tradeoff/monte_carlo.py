"""The Monte Carlo chart: trials against wall time and the width of the Wilson 95 % interval, and the separation
criterion's threshold against the probability verified in extended precision
(:func:`~collapsecli.core.monte_carlo.estimate_probabilities` with ``verify``). One process (serial back-end).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Callable, Optional

from collapsecli.core import monte_carlo as mc
from collapsecli.core.backend import SerialBackend
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.studies.tradeoff.timing import COMPLETED, INTERRUPTED, Budget, OutOfBudget, columns, stopped

#: The Monte Carlo point (the Fig. 2 parameters; collapse probability ~0.2 % at the default recipe).
MC_PARAMS = CollisionParams(0.1, 0.05, 1.5)
MC_TRIALS = (1_000, 10_000, 100_000, 1_000_000)
#: Thresholds of the separation criterion compared with the verified probability (1e-14 is below the float64
#: resolution floor ~2e-14 of the three-body engine: trials stop precision_lost there instead).
MC_GAPS = (1e-8, 1e-10, 1e-12, 1e-13, 1e-14)
MC_VERIFY_TRIALS = 100_000
MC_VERIFY_MAX = 100
#: Fraction of the remaining budget the next trial count may be predicted to take (the rest is left for the
#: criterion points).
TRIALS_BUDGET_FRACTION = 0.5


@dataclass(frozen=True)
class TrialsPoint:
    """Monte Carlo cost against precision: ``trials`` -> wall time and the Wilson 95 % interval width."""

    trials: int
    wall_s: float
    trials_per_second: float
    collapsed: int
    p: float
    p_low: float
    p_high: float
    ci_width: float


@dataclass(frozen=True)
class CriterionPoint:
    """Criterion threshold ``gap`` -> probability by the criterion and verified in extended precision.

    checked/real/false_alarms/undecided: candidates re-run at ``verify_digits`` digits down to ``verify_gap``;
    precision_lost: trials that stopped because float64 no longer resolved the gaps.
    """

    gap_threshold: float
    trials: int
    collapsed: int
    precision_lost: int
    p: float
    p_low: float
    p_high: float
    checked: int
    real: int
    false_alarms: int
    undecided: int
    p_verified: float
    p_verified_low: float
    p_verified_high: float
    wall_s: float
    verify_s: float


@dataclass(frozen=True)
class MonteCarloTradeoff:
    """The Monte Carlo chart: :class:`TrialsPoint` per trial count, :class:`CriterionPoint` per threshold."""

    status: Status
    message: str
    params: CollisionParams
    seed: int
    trials: tuple
    criterion: tuple
    verify_digits: int
    verify_gap: float
    elapsed_s: float

    def trials_columns(self) -> dict:
        return columns(self.trials)

    def criterion_columns(self) -> dict:
        return columns(self.criterion)

    def tables(self) -> dict:
        """``monte_carlo.csv`` (trial counts) and ``monte_carlo_criterion.csv``, each when measured."""
        out = {}
        if self.trials:
            out["monte_carlo.csv"] = self.trials_columns()
        if self.criterion:
            out["monte_carlo_criterion.csv"] = self.criterion_columns()
        return out

    def summary_rows(self) -> list[tuple]:
        """Rows ``(chart, point, cost_s, cost, quantity, value)`` of the study's summary table."""
        rows = [("monte-carlo", f"{t.trials} trials", t.wall_s, "s", "ci_width", t.ci_width) for t in self.trials]
        for c in self.criterion:
            name = f"gap {c.gap_threshold:g}"
            rows.append(("monte-carlo", name, c.wall_s, "s", "p_criterion", c.p))
            rows.append(("monte-carlo", name, c.wall_s + c.verify_s, "s_with_verification", "p_verified",
                         c.p_verified))
        return rows

    def validity_rows(self) -> list[tuple]:
        """Per criterion: the false-alarm fraction of the verified candidates and the trials lost to precision."""
        rows = []
        for c in self.criterion:
            frac = c.false_alarms / c.checked if c.checked else math.nan
            rows.append((f"Monte Carlo criterion gap {c.gap_threshold:g}",
                         "resolved" if c.precision_lost == 0 else
                         f"below the float64 floor: {c.precision_lost} of {c.trials} trials precision_lost",
                         f"{c.false_alarms}/{c.checked} verified candidates were false alarms ({frac:.0%}); "
                         f"p {c.p:.2e} vs verified {c.p_verified:.2e}"))
        return rows


def _trials_point(params: CollisionParams, n: int, seed: int) -> TrialsPoint:
    run = mc.ProbabilityRun(points=(params,), trials=n, seed=seed, chunk_size=min(n, mc.DEFAULT_CHUNK_SIZE))
    t0 = _time.perf_counter()
    res = mc.estimate_probabilities(run, SerialBackend())
    wall = _time.perf_counter() - t0
    pt = res.points[0]
    return TrialsPoint(n, wall, n / wall, pt.collapsed, pt.p, pt.p_low, pt.p_high, pt.p_high - pt.p_low)


def _criterion_point(params: CollisionParams, gap: float, seed: int, verify_trials: int,
                     verify_max: int) -> CriterionPoint:
    run = mc.ProbabilityRun(points=(params,), trials=int(verify_trials), seed=seed,
                            chunk_size=min(int(verify_trials), mc.DEFAULT_CHUNK_SIZE),
                            recipe=mc.TrialRecipe(gap=gap), verify=True, verify_max=int(verify_max))
    res = mc.estimate_probabilities(run, SerialBackend())
    pt = res.points[0]
    return CriterionPoint(
        gap_threshold=float(gap), trials=pt.trials, collapsed=pt.collapsed, precision_lost=pt.precision_lost, p=pt.p,
        p_low=pt.p_low, p_high=pt.p_high, checked=pt.checked, real=pt.real, false_alarms=pt.false_alarms,
        undecided=pt.undecided, p_verified=pt.p_verified, p_verified_low=pt.p_verified_low,
        p_verified_high=pt.p_verified_high, wall_s=res.seconds, verify_s=res.verify_seconds)


def measure_monte_carlo(params: CollisionParams = MC_PARAMS, trials=MC_TRIALS, gaps=MC_GAPS, *, seed: int = 0,
                        verify_trials: int = MC_VERIFY_TRIALS, verify_max: int = MC_VERIFY_MAX,
                        budget_s: Optional[float] = None,
                        observer: Optional[Callable[[str], None]] = None) -> MonteCarloTradeoff:
    """Monte Carlo chart: trials -> (wall time, CI width); criterion gap -> (p, verified p), one process.

    The trial counts run in increasing order and stop when the next one is predicted (from the rate so far) to
    overrun the budget. Verification re-runs up to ``verify_max`` candidates per gap at the module default digits
    and gap of :mod:`collapsecli.core.monte_carlo` (50 digits, 1e-30), all candidates when there are fewer.
    """
    budget = Budget(budget_s)
    trial_points, criterion_points = [], []
    status, message = COMPLETED, "every point measured"
    rate = math.nan
    try:
        # compile / cache-load the trial kernel outside the timings
        mc.estimate_probabilities(mc.ProbabilityRun(points=(params,), trials=10, seed=seed), SerialBackend())
        for n in sorted(int(t) for t in trials):
            if budget.expired() or (math.isfinite(rate) and n / rate > budget.remaining() * TRIALS_BUDGET_FRACTION):
                raise OutOfBudget
            if observer is not None:
                observer(f"monte carlo: {n} trials")
            trial_points.append(_trials_point(params, n, seed))
            rate = trial_points[-1].trials_per_second
        for gap in gaps:
            if budget.expired():
                raise OutOfBudget
            if observer is not None:
                observer(f"monte carlo: criterion {gap:g} with verification")
            criterion_points.append(_criterion_point(params, gap, seed, verify_trials, verify_max))
    except OutOfBudget:
        status, message = stopped(budget_s, f"{len(trial_points)} trial counts and {len(criterion_points)} criteria")
    except KeyboardInterrupt:
        status, message = INTERRUPTED, "interrupted; the points measured so far are kept"
    return MonteCarloTradeoff(status, message, params, int(seed), tuple(trial_points), tuple(criterion_points),
                              mc.DEFAULT_VERIFY_DIGITS, mc.DEFAULT_VERIFY_GAP, budget.elapsed())
