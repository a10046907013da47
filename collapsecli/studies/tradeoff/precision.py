"""The three-body precision chart: what each arithmetic costs per collision and how deep it follows a collapse.

Three-body runs from the dominant eigenmode (:func:`~collapsecli.core.three_body.eigenmode_scene`) in each
arithmetic (numba float64 kernel, the float64 twin, mpmath at 20/30/50/100 digits), all with the separation
criterion disabled so that every run goes until its arithmetic gives out (``precision_lost``). Cost: engine time
per collision (median of repeats, no recording). Reach: the smallest gap of the collision sequence before it departs
from a reference run in more digits by more than :data:`FAITHFUL_RTOL` relative (:func:`faithful_depth`), and the
error of the fitted ratio lambda of ``|V^c|`` against the linear theory (:func:`~collapsecli.core.three_body.
fit_tail`).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass
from typing import Callable, Optional

import mpmath
import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core import three_body as tb
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.kernels import three_body as tbk
from collapsecli.kernels import three_body_dd as kdd3
from collapsecli.studies.tradeoff.timing import (COMPLETED, INTERRUPTED, MIN_TIMING_S, Budget, OutOfBudget, columns,
                                                 median_time, stopped)

#: Relative deviation from the reference beyond which a collision sequence no longer counts as faithful (the
#: issue's 1e-6): six correct digits in every compared column (dt, V^c, d_i, next gap) of a collision.
FAITHFUL_RTOL = 1e-6
#: Record columns (indices into a three-body sequence, by name) compared against the reference, besides the pair,
#: which must be equal. The clock itself is not compared: it converges to the collapse time, so its relative error
#: says nothing deep.
COMPARED_COLUMNS = tuple(tb.SEQUENCE_COLUMNS.index(name) for name in ("dt", "V_c", "spectator_gap", "next_gap"))
_PAIR = tb.SEQUENCE_COLUMNS.index("pair")
_NEXT_GAP = tb.SEQUENCE_COLUMNS.index("next_gap")
#: Digits of the reference run (the issue's 100-digit reference).
REFERENCE_DIGITS = 100
#: An arithmetic with >= REFERENCE_DIGITS digits is compared against a reference with this many more digits: a
#: run compared with itself would agree trivially.
REFERENCE_EXTRA_DIGITS = 20


@dataclass(frozen=True)
class Arithmetic:
    """One way to compute a three-body run: ``engine`` 'kernel' (numba, float64) or 'twin' (generic Python), and
    ``digits`` (None: float64; ``'dd'``: double-double, compiled kernel; an int: mpmath at that many decimal
    digits, twin engine)."""

    label: str
    engine: str
    digits: Optional[int | str]

    def settings(self, max_collisions: int = tb.DEFAULT_MAX_COLLISIONS, record: bool = True) -> tb.RunSettings:
        """Run settings with the separation criterion disabled (the run goes until the arithmetic gives out)."""
        return tb.RunSettings(gap_threshold=0.0, max_collisions=max_collisions, digits=self.digits,
                              engine=self.engine, record=record)


#: The arithmetics compared (the issue's list).
ARITHMETICS = (
    Arithmetic("float64 kernel", "kernel", None),
    Arithmetic("float64 twin", "twin", None),
    Arithmetic("double-double kernel", "kernel", "dd"),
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
    if int(a[_PAIR]) != int(b[_PAIR]):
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
    gaps = reference[:k, _NEXT_GAP]
    gaps = gaps[np.isfinite(gaps)]
    return k, float(gaps.min()) if gaps.size else math.nan


def _engine_call(params: CollisionParams, scene: tb.Scene, arithmetic: Arithmetic, max_collisions: int):
    """A zero-argument callable that runs the bare engine of ``arithmetic`` once from ``scene`` (centre-of-mass
    frame, criterion off, nothing recorded) and returns the number of collisions: what the timing measures (the
    kernel itself, without the driver's few microseconds of Python per run, which would swamp ~15 collisions)."""
    x0 = scene.x - scene.x.mean(axis=0)
    v0 = scene.v - scene.v.mean(axis=0)
    w0 = np.array(scene.w, dtype=float)
    rotating = params.rotating
    if arithmetic.digits == "dd":
        xh0, xl0, vh0, vl0 = cdd.centre_of_mass_dd(scene.x, scene.v)
        coefficients, empty = cdd.coefficients_dd(params), tbk.empty_record()

        def run():
            x, xl, v, vl = xh0.copy(), xl0.copy(), vh0.copy(), vl0.copy()
            w, wl = cdd.from_float_array(w0)
            return int(kdd3.advance_dd(x, xl, v, vl, w, wl, 0.0, 0.0, -1, coefficients, rotating, 0.0,
                                       max_collisions, empty)[1])
        return run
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
    digits: Optional[int | str]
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

    status: Status
    message: str
    points: tuple
    cases: tuple
    rtol: float
    elapsed_s: float

    def columns(self) -> dict:
        return columns(self.points)

    def tables(self) -> dict:
        """``precision.csv`` (one row per point), when any point was measured."""
        return {"precision.csv": self.columns()} if self.points else {}

    def summary_rows(self) -> list[tuple]:
        """Rows ``(chart, point, cost_s, cost, quantity, value)`` of the study's summary table."""
        return [("precision", f"{p.case} {p.arithmetic}", p.seconds_per_collision, "s_per_collision", q, v)
                for p in self.points
                for q, v in (("faithful_gap", p.faithful_gap), ("final_gap", p.final_gap),
                             ("lambda_error", p.lambda_error))]

    def validity_rows(self) -> list[tuple]:
        """Rows ``(method, valid, evidence)``: per case and arithmetic, the gap down to which the sequence is
        faithful (FAITHFUL_RTOL) and the gap where the run stopped precision_lost."""
        return [(f"three-body {p.arithmetic} ({p.case})",
                 f"faithful (rel. {self.rtol:g}) down to gaps {p.faithful_gap:.1e}; "
                 f"followed to {p.final_gap:.1e}, then precision_lost",
                 f"{p.faithful_collisions} of {p.collisions} collisions agree with {p.reference_digits} "
                 f"digits; {p.seconds_per_collision:.2g} s/collision; |lambda err| {p.lambda_error:.1e}")
                for p in self.points]


def _smallest_gap(sequence: np.ndarray) -> float:
    gaps = sequence[:, _NEXT_GAP] if sequence.shape[0] else np.zeros(0)
    gaps = gaps[np.isfinite(gaps)]
    return float(gaps.min()) if gaps.size else math.nan


class _References:
    """The reference sequences, one run per (case, digits), computed on first use."""

    def __init__(self):
        self._runs: dict = {}

    def sequence(self, case: PrecisionCase, scene: tb.Scene, digits: int) -> np.ndarray:
        key = (case.name, digits)
        if key not in self._runs:
            settings = Arithmetic(f"mpmath {digits}", "twin", digits).settings()
            self._runs[key] = tb.run_three_body(case.params, scene, settings).sequence
        return self._runs[key]


def _reference_digits(arithmetic: Arithmetic) -> int:
    if isinstance(arithmetic.digits, int) and arithmetic.digits >= REFERENCE_DIGITS:
        return arithmetic.digits + REFERENCE_EXTRA_DIGITS
    return REFERENCE_DIGITS


def _measure_point(case: PrecisionCase, scene: tb.Scene, arithmetic: Arithmetic, references: _References,
                   rtol: float, share: float, budget: Budget) -> PrecisionPoint:
    """One run for the sequence and its reach, then the bare engine timed for ``share`` seconds (at most what is
    left of ``budget``)."""
    t0 = _time.perf_counter()
    result = tb.run_three_body(case.params, scene, arithmetic.settings())
    run_seconds = _time.perf_counter() - t0
    ref_digits = _reference_digits(arithmetic)
    n_faithful, depth = faithful_depth(result.sequence, references.sequence(case, scene, ref_digits), rtol)
    call = _engine_call(case.params, scene, arithmetic, tb.DEFAULT_MAX_COLLISIONS)
    call()  # warm-up (numba cache load; mpmath caches)
    per_run, repeats = median_time(call, min(share, max(budget.remaining(), 0.0)))
    fit = result.fit
    lam_fit = fit.V_ratio if fit is not None else math.nan
    lam_theory = fit.theory.lam if fit is not None else math.nan
    return PrecisionPoint(
        case=case.name, arithmetic=arithmetic.label, engine=arithmetic.engine, digits=arithmetic.digits,
        status=Status.parse(result.status).value, collisions=result.n_collisions,
        seconds_per_collision=per_run / max(result.n_collisions, 1), repeats=repeats, run_seconds=run_seconds,
        faithful_collisions=n_faithful, faithful_gap=depth, final_gap=_smallest_gap(result.sequence),
        reference_digits=ref_digits, lambda_fit=lam_fit, lambda_theory=lam_theory,
        lambda_error=abs(lam_fit - lam_theory))


def measure_precision(cases=tuple(PRECISION_CASES.values()), arithmetics=ARITHMETICS, *,
                      rtol: float = FAITHFUL_RTOL, budget_s: Optional[float] = None,
                      observer: Optional[Callable[[str], None]] = None) -> PrecisionTradeoff:
    """Three-body precision chart (see the module docstring): every arithmetic on every case, against a reference.

    The reference of an arithmetic with fewer than REFERENCE_DIGITS digits is the REFERENCE_DIGITS-digit run;
    for one with more, a run with REFERENCE_EXTRA_DIGITS more. The timing of each point gets an equal share of
    ``budget_s`` (at least MIN_REPEATS runs); when the budget is used up the remaining points are skipped (status
    ``wall_time``). ``observer(label)`` is told which point is being measured.
    """
    budget = Budget(budget_s)
    cases, arithmetics = tuple(cases), tuple(arithmetics)
    share = MIN_TIMING_S if budget_s is None else max(0.01, 0.5 * budget_s / max(1, len(cases) * len(arithmetics)))
    points, status, message = [], COMPLETED, "every case and arithmetic measured"
    references = _References()
    try:
        for case in cases:
            scene = case.scene()
            for arithmetic in arithmetics:
                if budget.expired():
                    raise OutOfBudget
                if observer is not None:
                    observer(f"{case.name}: {arithmetic.label}")
                points.append(_measure_point(case, scene, arithmetic, references, rtol, share, budget))
    except OutOfBudget:
        status, message = stopped(budget_s, f"{len(points)} points")
    except KeyboardInterrupt:
        status, message = INTERRUPTED, f"interrupted after {len(points)} points"
    return PrecisionTradeoff(status, message, tuple(points), tuple(c.name for c in cases), rtol, budget.elapsed())
