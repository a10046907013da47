"""Speed against accuracy: what each method costs on this machine and how far it can be trusted (``collapse tradeoff``).

Four measurements, each a documented function returning a frozen dataclass with a ``status`` and a ``message``
(``complete``, or ``budget`` when the time budget stopped it early with every finished point kept, or
``interrupted``):

- :func:`measure_precision` - three-body runs from the dominant eigenmode (:func:`~collapsecli.core.three_body.
  eigenmode_scene`) in each arithmetic (numba float64 kernel, the float64 twin, mpmath at 20/30/50/100 digits), all
  with the separation criterion disabled so that every run goes until its arithmetic gives out
  (``precision_lost``). Cost: engine time per collision (median of repeats, no recording). Reach: the smallest gap
  of the collision sequence before it departs from a reference run in more digits by more than
  :data:`FAITHFUL_RTOL` relative (:func:`faithful_depth`), and the error of the fitted ratio lambda of ``|V^c|``
  against the linear theory (:func:`~collapsecli.core.three_body.fit_tail`).
- :func:`measure_region` - the collapse region's r-boundaries (:func:`~collapsecli.core.region.collapse_region`)
  at several bisection tolerances and scan resolutions: wall time on a timing grid against the largest error of the
  boundaries of a few probe points against a 50-digit mpmath bisection (:func:`~collapsecli.core.region.
  boundary_reference`), and the number of boundaries a coarse scan misses.
- :func:`measure_monte_carlo` - trials against wall time and the width of the Wilson 95 % interval, and the
  separation criterion's threshold against the probability verified in extended precision
  (:func:`~collapsecli.core.monte_carlo.estimate_probabilities` with ``verify``).
- :func:`measure_many_body` - the separation threshold (1e-9 .. 1e-14 and below what float64 resolves) against the
  collapse verdicts of a few many-body runs (:func:`~collapsecli.core.many_body.simulate`): confirmed collapses,
  false alarms, the collisions per disk at the stop, and trigger gaps that float64 cannot resolve. Thresholds below
  the engine's ``MIN_THRESHOLD`` (which ``RunSettings`` refuses) are run on the bare engine to show what the raw
  criterion would report there.

:func:`run_tradeoff` runs the chosen measurements (the one core call of the CLI). Everything runs in this
process, one core: timings are of this machine under its current load (recorded in the metadata by the CLI).
"""

from __future__ import annotations

import math
import statistics
import time as _time
from dataclasses import dataclass, field
from typing import Callable, Optional

import mpmath
import numpy as np

from collapsecli.core import three_body as tb
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import status as codes
from collapsecli.kernels import three_body as tbk

COMPLETE = "complete"  #: every point measured
BUDGET = "budget"  #: the time budget ran out; the points measured so far are kept
INTERRUPTED = "interrupted"  #: KeyboardInterrupt; the points measured so far are kept

#: Relative deviation from the reference beyond which a collision sequence no longer counts as faithful (the
#: issue's 1e-6): six correct digits in every compared column (dt, V^c, d_i, next gap) of a collision.
FAITHFUL_RTOL = 1e-6
#: Columns of the three-body record compared against the reference (besides the pair, which must be equal).
#: The clock itself is not compared: it converges to the collapse time, so its relative error says nothing deep.
COMPARED_COLUMNS = (tbk.COL_DT, tbk.COL_VN, tbk.COL_SPECTATOR_GAP, tbk.COL_NEXT_GAP)
#: Digits of the reference run (the issue's 100-digit reference).
REFERENCE_DIGITS = 100
#: An arithmetic with >= REFERENCE_DIGITS digits is compared against a reference with this many more digits: a
#: run compared with itself would agree trivially.
REFERENCE_EXTRA_DIGITS = 20
#: Shortest timing of one measurement: repeats go on until this much time (or MIN_REPEATS) has been spent.
MIN_TIMING_S = 0.05
MIN_REPEATS = 3


class _Budget:
    """Wall-clock budget of one measurement: ``expired()`` once ``seconds`` have passed (None: no budget)."""

    def __init__(self, seconds: Optional[float]):
        if seconds is not None and not (isinstance(seconds, (int, float)) and seconds > 0):
            raise ParameterError("budget", seconds, "a positive number of seconds")
        self.seconds = seconds
        self.started = _time.perf_counter()

    def elapsed(self) -> float:
        return _time.perf_counter() - self.started

    def remaining(self) -> float:
        return math.inf if self.seconds is None else self.seconds - self.elapsed()

    def expired(self) -> bool:
        return self.remaining() <= 0


def _median_time(call: Callable[[], object], min_seconds: float, min_repeats: int = MIN_REPEATS,
                 max_repeats: int = 100_000) -> tuple[float, int]:
    """``(median seconds of one call, repeats)``: repeat ``call`` until ``min_seconds`` and ``min_repeats`` are
    both reached (or ``max_repeats``)."""
    times = []
    started = _time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or _time.perf_counter() - started < min_seconds):
        t0 = _time.perf_counter()
        call()
        times.append(_time.perf_counter() - t0)
    return statistics.median(times), len(times)


# =============================================================================================================
# Three-body precision
# =============================================================================================================

@dataclass(frozen=True)
class Arithmetic:
    """One way to compute a three-body run: ``engine`` 'kernel' (numba, float64) or 'twin' (generic Python), and
    ``digits`` (None: float64; an int: mpmath at that many decimal digits, twin engine)."""

    label: str
    engine: str
    digits: Optional[int]

    def settings(self, max_collisions: int = tb.DEFAULT_MAX_COLLISIONS, record: bool = True) -> tb.RunSettings:
        """Run settings with the separation criterion disabled (the run goes until the arithmetic gives out)."""
        return tb.RunSettings(gap_threshold=0.0, max_collisions=max_collisions, digits=self.digits,
                              engine=self.engine, record=record)


#: The arithmetics compared (the issue's list).
ARITHMETICS = (
    Arithmetic("float64 kernel", "kernel", None),
    Arithmetic("float64 twin", "twin", None),
    Arithmetic("mpmath 20", "twin", 20),
    Arithmetic("mpmath 30", "twin", 30),
    Arithmetic("mpmath 50", "twin", 50),
    Arithmetic("mpmath 100", "twin", 100),
)


@dataclass(frozen=True)
class PrecisionCase:
    """A collapsing three-body initial condition: the eigenmode scene of ``params`` at ``theta_deg``."""

    name: str
    params: CollisionParams
    theta_deg: float
    spectator_gap: float = tb.EIGENMODE_GAP

    def scene(self) -> tb.Scene:
        return tb.eigenmode_scene(self.params, self.theta_deg, gap=self.spectator_gap)


#: The Fig. 2 case (r = 0.1, eta = 0.05, theta = 84.8 degrees, I = 1.5) and a nonrotating one (eta = 1: smooth
#: disks; r = 0.04 at theta = 20 degrees is inside the nonrotating collapse region, lambda = 0.385).
PRECISION_CASES = {
    "fig2": PrecisionCase("fig2", CollisionParams(0.1, 0.05, 1.5), 84.8),
    "nonrotating": PrecisionCase("nonrotating", CollisionParams(0.04, 1.0, 1.5), 20.0),
}


def _rows_agree(a: np.ndarray, b: np.ndarray, rtol: float) -> bool:
    if int(a[tbk.COL_PAIR]) != int(b[tbk.COL_PAIR]):
        return False
    for c in COMPARED_COLUMNS:
        x, y = float(a[c]), float(b[c])
        if math.isnan(x) or math.isnan(y):
            if math.isnan(x) != math.isnan(y):
                return False
            continue
        if not abs(x - y) <= rtol * abs(y):
            return False
    return True


def faithful_depth(sequence: np.ndarray, reference: np.ndarray, rtol: float = FAITHFUL_RTOL) -> tuple[int, float]:
    """How far ``sequence`` follows ``reference`` (both (n, NCOL) three-body records from the same scene).

    Returns ``(n_faithful, smallest_gap)``: the number of leading collisions that agree with the reference (same
    pair; dt, V^c, d_i and the next gap each within ``rtol`` relative) and the smallest reference gap of the next
    colliding pair over those collisions (NaN if none agrees). A run that agrees on all its collisions and then
    stops (precision lost) has followed the collapse faithfully as deep as it went.
    """
    n = min(sequence.shape[0], reference.shape[0])
    k = 0
    while k < n and _rows_agree(sequence[k], reference[k], rtol):
        k += 1
    gaps = reference[:k, tbk.COL_NEXT_GAP]
    gaps = gaps[np.isfinite(gaps)]
    return k, float(gaps.min()) if gaps.size else math.nan


def _engine_call(params: CollisionParams, scene: tb.Scene, arithmetic: Arithmetic, max_collisions: int):
    """A zero-argument callable that runs the bare engine of ``arithmetic`` once from ``scene`` (centre-of-mass
    frame, criterion off, nothing recorded) and returns the number of collisions: what the timing measures."""
    x0 = scene.x - scene.x.mean(axis=0)
    v0 = scene.v - scene.v.mean(axis=0)
    w0 = np.array(scene.w, dtype=float)
    rotating = params.rotating
    if arithmetic.engine == "kernel":
        a_n, a_t, b_w = params.coefficients()
        empty = tbk.empty_record()

        def run():
            x, v, w = x0.copy(), v0.copy(), w0.copy()
            return int(tbk.advance(x, v, w, 0.0, -1, a_n, a_t, b_w, rotating, 0.0, max_collisions, empty)[1])
        return run
    number = float if arithmetic.digits is None else mpmath.mpf

    def run():
        with mpmath.workdps(arithmetic.digits or 15):
            # the same conversion as run_three_body: float64 scene -> the arithmetic, then the centre-of-mass shift
            x = [[number(float(a)) for a in row] for row in scene.x]
            v = [[number(float(a)) for a in row] for row in scene.v]
            w = [number(float(a)) for a in scene.w]
            for q in (x, v):
                mean = [sum(q[k][d] for k in range(3)) / 3 for d in range(2)]
                for k in range(3):
                    q[k][0] -= mean[0]
                    q[k][1] -= mean[1]
            out = tb.advance_twin(x, v, w, number(0), -1, params.coefficients(number), rotating, number(0),
                                  max_collisions, None, number)
        return int(out[1])
    return run


@dataclass(frozen=True)
class PrecisionPoint:
    """One (case, arithmetic) of the three-body precision chart.

    status:               the run's status (``precision_lost`` when the arithmetic gave out, as expected).
    collisions:           collisions of the run; ``seconds_per_collision`` the engine's median time per collision
                          (``repeats`` timed runs, nothing recorded); ``run_seconds`` one full run.
    faithful_collisions:  leading collisions within FAITHFUL_RTOL of the reference (:func:`faithful_depth`);
    faithful_gap:         the smallest next-pair gap over them (units of R): how deep the collapse is followed
                          faithfully; ``final_gap``: the smallest gap the run reached before it stopped.
    reference_digits:     digits of the reference it was compared with.
    lambda_fit, lambda_theory, lambda_error: fitted per-collision ratio of |V^c| (:func:`fit_tail`), the linear
                          theory's lambda at the fitted angle, and ``|fit - theory|`` (NaN without a fit). The fit
                          approaches the theory as the run goes deeper (the normals freeze), so this error measures
                          reach too.
    """

    case: str
    arithmetic: str
    engine: str
    digits: Optional[int]
    status: str
    collisions: int
    seconds_per_collision: float
    repeats: int
    run_seconds: float
    faithful_collisions: int
    faithful_gap: float
    final_gap: float
    reference_digits: int
    lambda_fit: float
    lambda_theory: float
    lambda_error: float


@dataclass(frozen=True)
class PrecisionTradeoff:
    """The three-body precision chart: one :class:`PrecisionPoint` per (case, arithmetic) measured."""

    status: str
    message: str
    points: tuple
    cases: tuple
    rtol: float
    elapsed_s: float

    def columns(self) -> dict:
        return _columns(self.points)


def _columns(points) -> dict:
    """Equal-length columns of a tuple of dataclasses (for CSV)."""
    if not points:
        return {}
    names = list(points[0].__dataclass_fields__)
    return {n: [getattr(p, n) for p in points] for n in names}


def _smallest_gap(sequence: np.ndarray) -> float:
    gaps = sequence[:, tbk.COL_NEXT_GAP] if sequence.shape[0] else np.zeros(0)
    gaps = gaps[np.isfinite(gaps)]
    return float(gaps.min()) if gaps.size else math.nan


def measure_precision(cases=tuple(PRECISION_CASES.values()), arithmetics=ARITHMETICS, *,
                      rtol: float = FAITHFUL_RTOL, budget_s: Optional[float] = None,
                      observer: Optional[Callable[[str], None]] = None) -> PrecisionTradeoff:
    """Three-body precision chart (see the module docstring): every arithmetic on every case, against a reference.

    The reference of an arithmetic with fewer than REFERENCE_DIGITS digits is the REFERENCE_DIGITS-digit run;
    for one with more, a run with REFERENCE_EXTRA_DIGITS more. The timing of each point gets an equal share of
    ``budget_s`` (at least MIN_REPEATS runs); when the budget is used up the remaining points are skipped (status
    ``budget``). ``observer(label)`` is told which point is being measured.
    """
    budget = _Budget(budget_s)
    cases, arithmetics = tuple(cases), tuple(arithmetics)
    share = MIN_TIMING_S if budget_s is None else max(0.01, 0.5 * budget_s / max(1, len(cases) * len(arithmetics)))
    points, status, message = [], COMPLETE, "every case and arithmetic measured"
    references: dict = {}

    def reference(case: PrecisionCase, scene, digits: int) -> np.ndarray:
        key = (case.name, digits)
        if key not in references:
            run = tb.run_three_body(case.params, scene, Arithmetic(f"mpmath {digits}", "twin", digits).settings())
            references[key] = run.sequence
        return references[key]

    try:
        for case in cases:
            scene = case.scene()
            for arithmetic in arithmetics:
                if budget.expired():
                    raise _OutOfBudget
                if observer is not None:
                    observer(f"{case.name}: {arithmetic.label}")
                t0 = _time.perf_counter()
                result = tb.run_three_body(case.params, scene, arithmetic.settings())
                run_seconds = _time.perf_counter() - t0
                ref_digits = REFERENCE_DIGITS
                if arithmetic.digits is not None and arithmetic.digits >= REFERENCE_DIGITS:
                    ref_digits = arithmetic.digits + REFERENCE_EXTRA_DIGITS
                n_faithful, depth = faithful_depth(result.sequence, reference(case, scene, ref_digits), rtol)
                call = _engine_call(case.params, scene, arithmetic, tb.DEFAULT_MAX_COLLISIONS)
                call()  # warm-up (numba cache load; mpmath caches)
                per_run, repeats = _median_time(call, min(share, max(budget.remaining(), 0.0)))
                fit = result.fit
                lam_fit = fit.V_ratio if fit is not None else math.nan
                lam_theory = fit.theory.lam if fit is not None else math.nan
                points.append(PrecisionPoint(
                    case=case.name, arithmetic=arithmetic.label, engine=arithmetic.engine, digits=arithmetic.digits,
                    status=result.status, collisions=result.n_collisions,
                    seconds_per_collision=per_run / max(result.n_collisions, 1), repeats=repeats,
                    run_seconds=run_seconds, faithful_collisions=n_faithful, faithful_gap=depth,
                    final_gap=_smallest_gap(result.sequence), reference_digits=ref_digits, lambda_fit=lam_fit,
                    lambda_theory=lam_theory, lambda_error=abs(lam_fit - lam_theory)))
    except _OutOfBudget:
        status, message = BUDGET, f"time budget of {budget_s:g} s used up after {len(points)} points"
    except KeyboardInterrupt:
        status, message = INTERRUPTED, f"interrupted after {len(points)} points"
    return PrecisionTradeoff(status, message, tuple(points), tuple(c.name for c in cases), rtol, budget.elapsed())


class _OutOfBudget(Exception):
    """Raised between points when a measurement's time budget is used up."""


# =============================================================================================================
# Region
# =============================================================================================================

#: Probe points (eta, theta in degrees) whose r-boundaries are checked against mpmath: the Fig. 2 angle, a small
#: angle, a large-eta point, the erratum-4 wedge (an interval with r_lo > 0, ends 'negative_takes_over' and
#: 'lambda^3=r', only ~0.02 wide) and a point near eta = 1 (tangential pair refined by its offsets).
REGION_PROBES = ((0.05, 84.8), (0.0, 30.0), (0.5, 60.0), (-0.08, 118.0), (0.999, 60.0))
#: Bisection tolerances (in r) and scan resolutions (cells over [0, 1]) compared.
REGION_TOLS = (1e-3, 1e-6, 1e-9, 1e-12, 1e-14)
REGION_SCANS = (10, 50, 200, 1000)
#: Timing grid: n x n points over eta in [-1, 1], theta in [0, 120] (the Fig. 3 domain) at I = 1.5. 30 x 30 takes
#: ~0.1-0.6 s per setting here, well above the ~20 ms fixed cost of a call.
REGION_TIMING_GRID = 30
#: The mpmath reference: digits and the bisection tolerance in r (far below float64's own ~1e-16 resolution in r).
REGION_REFERENCE_DPS = 50
REGION_REFERENCE_TOL = 1e-15
#: Half-width of the first bracket around a float64 boundary for the mpmath bisection (widened x100 up to
#: REGION_BRACKET_MAX if the verdict does not change inside it).
REGION_BRACKET = 1e-8
REGION_BRACKET_MAX = 1e-3
#: Settings of the float64 run that locates the boundaries to bracket (finest tolerance, fine scan).
REGION_LOCATE_TOL = 1e-14
REGION_LOCATE_SCAN = 2000


@dataclass(frozen=True)
class RegionBoundary:
    """One r-boundary of a probe point: float64 location (finest settings) and the 50-digit reference."""

    eta: float
    theta_deg: float
    side: str  # 'lo' or 'hi' end of its interval
    condition: str
    r_float64: float
    r_reference: float


@dataclass(frozen=True)
class RegionSetting:
    """One (tol, scan) setting: median wall time on the timing grid, and the boundary errors at the probes.

    found/missed: reference boundaries with / without a boundary of the same side at their probe point;
    max_error, median_error: ``|r - r_reference|`` over the found ones (NaN if none).
    """

    tol: float
    scan: int
    wall_s: float
    grid_points: int
    seconds_per_point: float
    repeats: int
    found: int
    missed: int
    max_error: float
    median_error: float


@dataclass(frozen=True)
class RegionTradeoff:
    status: str
    message: str
    boundaries: tuple
    settings: tuple
    I: float  # noqa: E741
    elapsed_s: float

    def columns(self) -> dict:
        return _columns(self.settings)

    def boundary_columns(self) -> dict:
        return _columns(self.boundaries)


def _boundaries(result, k_eta: int, k_theta: int) -> list[tuple[str, str, float]]:
    """``(side, condition, r)`` of the interior boundaries (not r = 0 or r = 1) at one grid point."""
    out = []
    for iv in result.intervals_at(k_eta, k_theta):
        if iv.lo_condition != "r=0":
            out.append(("lo", iv.lo_condition, iv.r_lo))
        if iv.hi_condition != "r=1":
            out.append(("hi", iv.hi_condition, iv.r_hi))
    return out


def region_reference(probes=REGION_PROBES, inertia: float = 1.5) -> tuple:
    """The interior r-boundaries of each probe point, located in float64 and then by a 50-digit bisection.

    Raises RuntimeError if the verdict does not change in the widest bracket (float64 and mpmath disagree about
    the boundary's existence: that would be a bug of the region code).
    """
    from collapsecli.core import region as rg

    out = []
    for eta, theta in probes:
        located = rg.collapse_region(rg.RegionGrid([eta], [theta], inertia, REGION_LOCATE_TOL, REGION_LOCATE_SCAN))
        for side, condition, r in _boundaries(located, 0, 0):
            half = REGION_BRACKET
            while True:
                try:
                    ref = rg.boundary_reference(eta, theta, inertia, max(0.0, r - half), min(1.0, r + half),
                                                tol=REGION_REFERENCE_TOL, dps=REGION_REFERENCE_DPS)
                    break
                except ValueError:
                    half *= 100
                    if half > REGION_BRACKET_MAX:
                        raise RuntimeError(f"no mpmath boundary within {REGION_BRACKET_MAX} of the float64 "
                                           f"boundary r = {r!r} at eta = {eta}, theta = {theta}") from None
            out.append(RegionBoundary(float(eta), float(theta), side, condition, float(r), float(ref)))
    return tuple(out)


def measure_region(probes=REGION_PROBES, tols=REGION_TOLS, scans=REGION_SCANS, *, inertia: float = 1.5,
                   timing_grid: int = REGION_TIMING_GRID, budget_s: Optional[float] = None,
                   observer: Optional[Callable[[str], None]] = None) -> RegionTradeoff:
    """Region chart: for every (tol, scan), wall time on a timing_grid^2 grid and boundary errors at the probes."""
    from collapsecli.core import region as rg

    budget = _Budget(budget_s)
    settings, status, message = [], COMPLETE, "every setting measured"
    boundaries: tuple = ()
    eta_grid = np.linspace(-1.0, 1.0, timing_grid)
    theta_grid = np.linspace(0.0, 120.0, timing_grid)
    combos = [(t, s) for t in tols for s in scans]
    try:
        if observer is not None:
            observer("region: 50-digit reference boundaries")
        boundaries = region_reference(probes, inertia)
        # Errors first (one probe run per setting), timings afterwards in round-robin rounds over the settings,
        # so that a drifting machine load affects all settings alike (medians per setting).
        grids, errors_of = [], []
        for tol, scan in combos:
            if budget.expired():
                raise _OutOfBudget
            if observer is not None:
                observer(f"region: tol {tol:g}, scan {scan}")
            grids.append(rg.RegionGrid(eta_grid, theta_grid, inertia, tol, scan))
            probe = rg.collapse_region(rg.RegionGrid([p[0] for p in probes], [p[1] for p in probes], inertia, tol,
                                                     scan))
            errors, missed = [], 0
            for b in boundaries:
                k = next(i for i, p in enumerate(probes) if float(p[0]) == b.eta and float(p[1]) == b.theta_deg)
                found = [r for side, _, r in _boundaries(probe, k, k) if side == b.side]
                if found:
                    errors.append(min(abs(r - b.r_reference) for r in found))
                else:
                    missed += 1
            errors_of.append((errors, missed))
        if observer is not None:
            observer("region: timing rounds")
        timing_budget = 0.5 * budget.remaining() if budget_s is not None else 0.0
        times = [[] for _ in combos]
        started = _time.perf_counter()
        while True:
            for k, grid in enumerate(grids):
                t0 = _time.perf_counter()
                rg.collapse_region(grid)
                times[k].append(_time.perf_counter() - t0)
            spent = _time.perf_counter() - started
            if len(times[0]) >= MIN_REPEATS and (spent >= timing_budget or budget.expired()):
                break
            if len(times[0]) >= 1 and budget.expired():
                break
        for (tol, scan), grid, (errors, missed), ts in zip(combos, grids, errors_of, times):
            wall = statistics.median(ts)
            settings.append(RegionSetting(
                tol=float(tol), scan=int(scan), wall_s=wall, grid_points=grid.size,
                seconds_per_point=wall / grid.size, repeats=len(ts), found=len(errors), missed=missed,
                max_error=max(errors) if errors else math.nan,
                median_error=float(np.median(errors)) if errors else math.nan))
    except _OutOfBudget:
        status, message = BUDGET, f"time budget of {budget_s:g} s used up after {len(settings)} settings"
    except KeyboardInterrupt:
        status, message = INTERRUPTED, f"interrupted after {len(settings)} settings"
    return RegionTradeoff(status, message, boundaries, tuple(settings), float(inertia), budget.elapsed())


# =============================================================================================================
# Monte Carlo
# =============================================================================================================

#: The Monte Carlo point (the Fig. 2 parameters; collapse probability ~0.2 % at the default recipe).
MC_PARAMS = CollisionParams(0.1, 0.05, 1.5)
MC_TRIALS = (1_000, 10_000, 100_000, 1_000_000)
#: Thresholds of the separation criterion compared with the verified probability (1e-14 is below the float64
#: resolution floor ~2e-14 of the three-body engine: trials stop precision_lost there instead).
MC_GAPS = (1e-8, 1e-10, 1e-12, 1e-13, 1e-14)
MC_VERIFY_TRIALS = 100_000
MC_VERIFY_MAX = 100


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

    gap: float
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
    status: str
    message: str
    params: CollisionParams
    seed: int
    trials: tuple
    criterion: tuple
    verify_digits: int
    verify_gap: float
    elapsed_s: float

    def trials_columns(self) -> dict:
        return _columns(self.trials)

    def criterion_columns(self) -> dict:
        return _columns(self.criterion)


def measure_monte_carlo(params: CollisionParams = MC_PARAMS, trials=MC_TRIALS, gaps=MC_GAPS, *, seed: int = 0,
                        verify_trials: int = MC_VERIFY_TRIALS, verify_max: int = MC_VERIFY_MAX,
                        budget_s: Optional[float] = None,
                        observer: Optional[Callable[[str], None]] = None) -> MonteCarloTradeoff:
    """Monte Carlo chart: trials -> (wall time, CI width); criterion gap -> (p, verified p), one process.

    The trial counts run in increasing order and stop when the next one is predicted (from the rate so far) to
    overrun the budget. Verification re-runs up to ``verify_max`` candidates per gap at the module default digits
    and gap of :mod:`collapsecli.core.monte_carlo` (50 digits, 1e-30), all candidates when there are fewer.
    """
    from collapsecli.core import monte_carlo as mc
    from collapsecli.core.backend import SerialBackend

    budget = _Budget(budget_s)
    trial_points, criterion_points = [], []
    status, message = COMPLETE, "every point measured"
    rate = math.nan
    try:
        # compile / cache-load the trial kernel outside the timings
        mc.estimate_probabilities(mc.ProbabilityRun(points=(params,), trials=10, seed=seed), SerialBackend())
        for n in sorted(int(t) for t in trials):
            if budget.expired() or (math.isfinite(rate) and n / rate > budget.remaining() * 0.5):
                raise _OutOfBudget
            if observer is not None:
                observer(f"monte carlo: {n} trials")
            run = mc.ProbabilityRun(points=(params,), trials=n, seed=seed, chunk_size=min(n, mc.DEFAULT_CHUNK_SIZE))
            t0 = _time.perf_counter()
            res = mc.estimate_probabilities(run, SerialBackend())
            wall = _time.perf_counter() - t0
            rate = n / wall
            pt = res.points[0]
            trial_points.append(TrialsPoint(n, wall, rate, pt.collapsed, pt.p, pt.p_low, pt.p_high,
                                            pt.p_high - pt.p_low))
        for gap in gaps:
            if budget.expired():
                raise _OutOfBudget
            if observer is not None:
                observer(f"monte carlo: criterion {gap:g} with verification")
            run = mc.ProbabilityRun(points=(params,), trials=int(verify_trials), seed=seed,
                                    chunk_size=min(int(verify_trials), mc.DEFAULT_CHUNK_SIZE),
                                    recipe=mc.TrialRecipe(gap=gap), verify=True, verify_max=int(verify_max))
            t0 = _time.perf_counter()
            res = mc.estimate_probabilities(run, SerialBackend())
            wall = _time.perf_counter() - t0
            pt = res.points[0]
            criterion_points.append(CriterionPoint(
                gap=float(gap), trials=pt.trials, collapsed=pt.collapsed, precision_lost=pt.precision_lost, p=pt.p,
                p_low=pt.p_low, p_high=pt.p_high, checked=pt.checked, real=pt.real, false_alarms=pt.false_alarms,
                undecided=pt.undecided, p_verified=pt.p_verified, p_verified_low=pt.p_verified_low,
                p_verified_high=pt.p_verified_high, wall_s=res.seconds, verify_s=res.verify_seconds))
    except _OutOfBudget:
        status, message = BUDGET, (f"time budget of {budget_s:g} s used up after {len(trial_points)} trial counts "
                                   f"and {len(criterion_points)} criteria")
    except KeyboardInterrupt:
        status, message = INTERRUPTED, "interrupted; the points measured so far are kept"
    return MonteCarloTradeoff(status, message, params, int(seed), tuple(trial_points), tuple(criterion_points),
                              mc.DEFAULT_VERIFY_DIGITS, mc.DEFAULT_VERIFY_GAP, budget.elapsed())


# =============================================================================================================
# Many-body
# =============================================================================================================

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


def _raw_trigger_run(params, state, threshold: float, max_cpp: float) -> dict:
    """Drive the many-body engine directly with a threshold below the one :class:`~collapsecli.core.many_body.
    RunSettings` accepts (``MIN_THRESHOLD``), to show what the raw separation criterion would do there.

    Runs chunks until the engine stops (COLLAPSED = the raw criterion fired; no confirmation) or the cap.
    """
    from collapsecli.core import many_body as mb
    from collapsecli.core import status as names
    from collapsecli.kernels import many_body as mbk

    t0 = _time.perf_counter()
    engine = mb.Engine(state, params)
    cap = int(math.ceil(max_cpp * state.n / 2.0))
    chunk = max(256, state.n // 4)
    code = codes.RUNNING
    while code == codes.RUNNING and engine.collisions < cap:
        code = engine.run_chunk(min(chunk, cap - engine.collisions), 100 * chunk + 10 * state.n, threshold)
    if code == codes.RUNNING:
        code = codes.MAX_COLLISIONS
    gap = float(engine.clock[mbk.F_TRIGGER_GAP]) if code == codes.COLLAPSED else math.nan
    return {"status": names.status_name(code), "cpp": 2.0 * engine.collisions / state.n, "gap": gap,
            "verdict": "raw trigger (unconfirmed)" if code == codes.COLLAPSED else "no collapse",
            "worst": float(engine.clock[mbk.F_WORST_CONTACT]), "wall": _time.perf_counter() - t0}


@dataclass(frozen=True)
class ManyBodyRun:
    """One many-body run at one threshold and seed: how it ended and the trigger that stopped it."""

    threshold: float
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

    threshold: float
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
    status: str
    message: str
    params: CollisionParams
    n: int
    nu: float
    resolution: float  # MB_RESOLUTION_ULPS * eps * L: smallest gap float64 positions in the box resolve
    runs: tuple
    points: tuple
    elapsed_s: float

    def columns(self) -> dict:
        return _columns(self.points)

    def run_columns(self) -> dict:
        return _columns(self.runs)


def measure_many_body(params: CollisionParams = MB_PARAMS, thresholds=MB_THRESHOLDS, *, n: int = MB_N,
                      nu: float = MB_NU, seeds: int = MB_SEEDS, seed: int = 0, max_cpp: float = MB_MAX_CPP,
                      budget_s: Optional[float] = None,
                      observer: Optional[Callable[[str], None]] = None) -> ManyBodyTradeoff:
    """Many-body chart: every threshold on the same ``seeds`` initial states (seeds ``seed .. seed + seeds - 1``).

    Seeds go in the outer loop, so an early budget stop leaves every threshold measured on the same states.
    """
    from collapsecli.core import many_body as mb

    budget = _Budget(budget_s)
    runs, status, message = [], COMPLETE, "every threshold and seed measured"
    thresholds = tuple(float(t) for t in thresholds)
    resolution = MB_RESOLUTION_ULPS * float(np.spacing(mb.cell_layout(mb.box_side(int(n), nu))[1]))
    floor = getattr(mb, "MIN_THRESHOLD", 0.0)
    try:
        for k in range(int(seeds)):
            state = mb.initial_state(int(n), nu, seed=seed + k, inertia=params.I, rotating=params.rotating)
            for th in thresholds:
                if budget.expired():
                    raise _OutOfBudget
                if observer is not None:
                    observer(f"many-body: seed {seed + k}, threshold {th:g}")
                if th < floor:  # refused by RunSettings: show what the raw criterion would do
                    try:
                        raw = _raw_trigger_run(params, state, th, max_cpp)
                    except (AttributeError, TypeError, IndexError) as exc:  # the engine's internals changed
                        raw = {"status": "unavailable", "verdict": f"raw engine unavailable ({exc})",
                               "cpp": math.nan, "gap": math.nan, "worst": math.nan, "wall": 0.0}
                    runs.append(ManyBodyRun(th, seed + k, raw["status"], raw["verdict"], raw["cpp"], 0, raw["gap"],
                                            bool(raw["gap"] < resolution), raw["worst"], raw["wall"], False))
                    continue
                res = mb.simulate(params, state, mb.RunSettings(threshold=th, max_collisions_per_particle=max_cpp))
                gap = float(res.trigger["gap"]) if res.trigger is not None else math.nan
                runs.append(ManyBodyRun(th, seed + k, res.status, res.verdict, res.collisions_per_particle,
                                        len(res.false_alarms), gap, bool(gap < resolution), res.worst_contact_gap,
                                        res.wall_time, True))
    except _OutOfBudget:
        status, message = BUDGET, f"time budget of {budget_s:g} s used up after {len(runs)} runs"
    except KeyboardInterrupt:
        status, message = INTERRUPTED, f"interrupted after {len(runs)} runs"
    points = []
    for th in thresholds:
        mine = [r for r in runs if r.threshold == th]
        if not mine:
            continue
        names = sorted({r.status for r in mine})
        points.append(ThresholdPoint(
            threshold=th, runs=len(mine), accepted=all(r.accepted for r in mine),
            confirmed=sum(r.verdict == "confirmed collapse" for r in mine),
            raw_triggers=sum(r.verdict.startswith("raw trigger") for r in mine),
            false_alarms=sum(r.false_alarms for r in mine),
            unresolved_triggers=sum(r.unresolved_trigger for r in mine),
            other_status=sum(r.status not in ("collapsed", "max_collisions") for r in mine),
            median_cpp=float(np.median([r.collisions_per_particle for r in mine])),
            median_wall_s=float(np.median([r.wall_s for r in mine])),
            statuses=";".join(f"{s}:{sum(r.status == s for r in mine)}" for s in names)))
    return ManyBodyTradeoff(status, message, params, int(n), float(nu), resolution, tuple(runs), tuple(points),
                            budget.elapsed())


# =============================================================================================================
# All of it
# =============================================================================================================

CHARTS = ("precision", "region", "monte-carlo", "many-body")


@dataclass(frozen=True)
class TradeoffSettings:
    """What ``collapse tradeoff`` measures.

    charts:    subset of :data:`CHARTS`; quick: small versions that finish in well under a minute together;
    budget_s:  time budget per chart in seconds (None: the mode's default, QUICK_BUDGET_S or FULL_BUDGET_S);
    seed:      seed of the Monte Carlo and many-body initial conditions.
    """

    charts: tuple = CHARTS
    quick: bool = False
    budget_s: Optional[float] = None
    seed: int = 0

    def __post_init__(self):
        charts = tuple(dict.fromkeys(str(c).strip().lower() for c in self.charts))
        bad = [c for c in charts if c not in CHARTS]
        if bad or not charts:
            raise ParameterError("charts", ",".join(bad) or "", "a comma-separated subset of " + ",".join(CHARTS))
        object.__setattr__(self, "charts", charts)
        if self.budget_s is not None and not (isinstance(self.budget_s, (int, float)) and
                                              math.isfinite(self.budget_s) and self.budget_s > 0):
            raise ParameterError("budget", self.budget_s, "a positive number of seconds")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError("seed", self.seed, "an integer >= 0")

    @property
    def budget(self) -> float:
        return self.budget_s if self.budget_s is not None else (QUICK_BUDGET_S if self.quick else FULL_BUDGET_S)


#: Default time budget per chart: quick mode keeps the four charts together under a minute.
QUICK_BUDGET_S = 8.0
#: Quick mode's collisions-per-disk cap of a many-body run (a run that does not collapse costs ~0.6 s at N = 512).
QUICK_MB_MAX_CPP = 1000.0
FULL_BUDGET_S = 120.0


@dataclass(frozen=True)
class TradeoffResult:
    """The measured charts (None where not asked for) and the overall status (the worst of theirs)."""

    status: str
    message: str
    settings: TradeoffSettings
    precision: Optional[PrecisionTradeoff] = None
    region: Optional[RegionTradeoff] = None
    monte_carlo: Optional[MonteCarloTradeoff] = None
    many_body: Optional[ManyBodyTradeoff] = None
    timings: dict = field(default_factory=dict)

    def validity_rows(self) -> dict:
        """Where each method is valid, read off the measurements: columns ``method, valid, evidence``.

        Three-body: per case and arithmetic, the gap down to which the sequence is faithful (FAITHFUL_RTOL) and the
        gap where the run stopped precision_lost. Region: the boundary error at the finest tolerance, and the
        scans that missed boundaries. Monte Carlo: per criterion, the false-alarm fraction of the verified
        candidates and the trials lost to precision. Many-body: thresholds whose trigger gaps float64 resolves.
        """
        rows = []
        if self.precision is not None:
            for p in self.precision.points:
                rows.append((f"three-body {p.arithmetic} ({p.case})",
                             f"faithful (rel. {self.precision.rtol:g}) down to gaps {p.faithful_gap:.1e}; "
                             f"followed to {p.final_gap:.1e}, then precision_lost",
                             f"{p.faithful_collisions} of {p.collisions} collisions agree with {p.reference_digits} "
                             f"digits; {p.seconds_per_collision:.2g} s/collision; |lambda err| {p.lambda_error:.1e}"))
        if self.region is not None and self.region.settings:
            finest = min(self.region.settings, key=lambda s: (s.tol, -s.scan))
            missing = sorted({s.scan for s in self.region.settings if s.missed})
            rows.append(("region (float64 verdicts + bisection)",
                         f"boundaries within ~tol/2 down to tol {finest.tol:g}: max error {finest.max_error:.1e}",
                         f"{finest.found} boundaries vs 50-digit mpmath; scans {missing or 'none'} missed narrow "
                         "intervals (width < 1/scan)"))
        if self.monte_carlo is not None:
            for c in self.monte_carlo.criterion:
                frac = c.false_alarms / c.checked if c.checked else math.nan
                rows.append((f"Monte Carlo criterion gap {c.gap:g}",
                             "resolved" if c.precision_lost == 0 else
                             f"below the float64 floor: {c.precision_lost} of {c.trials} trials precision_lost",
                             f"{c.false_alarms}/{c.checked} verified candidates were false alarms ({frac:.0%}); "
                             f"p {c.p:.2e} vs verified {c.p_verified:.2e}"))
        if self.many_body is not None:
            mb = self.many_body
            for m in mb.points:
                ok = m.unresolved_triggers == 0
                rows.append((f"many-body threshold {m.threshold:g}" + ("" if m.accepted else " (refused; raw engine)"),
                             "trigger gaps resolved" if ok else
                             f"{m.unresolved_triggers} of {m.runs} trigger gaps below the float64 resolution "
                             f"{mb.resolution:.0e}",
                             f"{m.confirmed} confirmed, {m.raw_triggers} raw triggers, {m.false_alarms} false alarms "
                             f"in {m.runs} runs (N={mb.n})"))
        return {"method": [r[0] for r in rows], "valid": [r[1] for r in rows], "evidence": [r[2] for r in rows]}

    def summary_rows(self) -> dict:
        """One long table of every point: columns ``chart, point, cost_s, cost, quantity, value``.

        ``cost_s`` is the measured cost (time per collision, grid wall time, run wall time) and ``cost`` names it;
        ``quantity``/``value`` the accuracy or reach measured at that cost.
        """
        rows = []
        if self.precision is not None:
            for p in self.precision.points:
                name = f"{p.case} {p.arithmetic}"
                for q, v in (("faithful_gap", p.faithful_gap), ("final_gap", p.final_gap),
                             ("lambda_error", p.lambda_error)):
                    rows.append(("precision", name, p.seconds_per_collision, "s_per_collision", q, v))
        if self.region is not None:
            for s in self.region.settings:
                name = f"tol {s.tol:g} scan {s.scan}"
                rows.append(("region", name, s.wall_s, f"s_per_{s.grid_points}_points", "max_error", s.max_error))
                rows.append(("region", name, s.wall_s, f"s_per_{s.grid_points}_points", "missed", s.missed))
        if self.monte_carlo is not None:
            for t in self.monte_carlo.trials:
                rows.append(("monte-carlo", f"{t.trials} trials", t.wall_s, "s", "ci_width", t.ci_width))
            for c in self.monte_carlo.criterion:
                name = f"gap {c.gap:g}"
                rows.append(("monte-carlo", name, c.wall_s, "s", "p_criterion", c.p))
                rows.append(("monte-carlo", name, c.wall_s + c.verify_s, "s_with_verification", "p_verified",
                             c.p_verified))
        if self.many_body is not None:
            for m in self.many_body.points:
                name = f"threshold {m.threshold:g}"
                for q, v in (("confirmed", m.confirmed), ("false_alarms", m.false_alarms),
                             ("unresolved_triggers", m.unresolved_triggers), ("median_cpp", m.median_cpp)):
                    rows.append(("many-body", name, m.median_wall_s, "median_s_per_run", q, v))
        names = ("chart", "point", "cost_s", "cost", "quantity", "value")
        return {n: [r[k] for r in rows] for k, n in enumerate(names)}


def run_tradeoff(settings: TradeoffSettings = TradeoffSettings(),
                 observer: Optional[Callable[[str], None]] = None) -> TradeoffResult:
    """Measure the charts of ``settings`` (the one core call of ``collapse tradeoff``).

    Quick mode: precision on the Fig. 2 case only with float64 kernel, twin and mpmath 30/50 against the
    100-digit reference; the region on 3 probes, 3 tolerances x 2 scans, a 15 x 15 timing grid; Monte Carlo 1e3 ..
    1e5 trials and 3 criteria on 2e4 trials (up to 20 candidates verified each); many-body N = 512 at thresholds
    1e-10, 1e-12, 1e-14, 1e-16 on 2 seeds, capped at QUICK_MB_MAX_CPP collisions per disk.
    """
    budget = settings.budget
    out, timings, statuses = {}, {}, []
    quick = settings.quick
    for chart in settings.charts:
        t0 = _time.perf_counter()
        if chart == "precision":
            if quick:
                arith = tuple(a for a in ARITHMETICS if a.digits in (None, 30, 50))
                out["precision"] = measure_precision((PRECISION_CASES["fig2"],), arith, budget_s=budget,
                                                     observer=observer)
            else:
                out["precision"] = measure_precision(budget_s=budget, observer=observer)
        elif chart == "region":
            if quick:
                out["region"] = measure_region(REGION_PROBES[:1] + REGION_PROBES[3:], (1e-3, 1e-9, 1e-14),
                                               (10, 200), timing_grid=15, budget_s=budget, observer=observer)
            else:
                out["region"] = measure_region(budget_s=budget, observer=observer)
        elif chart == "monte-carlo":
            if quick:
                out["monte_carlo"] = measure_monte_carlo(trials=(1_000, 10_000, 100_000), gaps=(1e-10, 1e-12, 1e-14),
                                                         verify_trials=20_000, verify_max=20, seed=settings.seed,
                                                         budget_s=budget, observer=observer)
            else:
                out["monte_carlo"] = measure_monte_carlo(seed=settings.seed, budget_s=budget, observer=observer)
        elif chart == "many-body":
            if quick:
                out["many_body"] = measure_many_body(thresholds=(1e-10, 1e-12, 1e-14, 1e-16), n=512, seeds=2,
                                                     seed=settings.seed, max_cpp=QUICK_MB_MAX_CPP, budget_s=budget,
                                                     observer=observer)
            else:
                out["many_body"] = measure_many_body(seed=settings.seed, budget_s=budget, observer=observer)
        timings[chart] = _time.perf_counter() - t0
        statuses.append(list(out.values())[-1].status)
        if statuses[-1] == INTERRUPTED:
            break  # the user asked to stop: no further charts
    if INTERRUPTED in statuses:
        status = INTERRUPTED
    elif BUDGET in statuses:
        status = BUDGET
    else:
        status = COMPLETE
    message = "; ".join(f"{name}: {res.message}" for name, res in out.items())
    return TradeoffResult(status=status, message=message, settings=settings, timings=timings, **out)
