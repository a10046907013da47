"""Verification of candidate collapses on the precision ladder, classified by the attractor each one falls into.

The separation criterion (float64, gap 1e-12) also fires on "almost collapses" that separate again. Every
candidate (a trial the criterion called a collapse) is re-run from its exact float64 initial condition, first in
compiled double-double down to ``gap_threshold`` (default 1e-25), and classified (DESIGN.md section 4, issue 13):

- ``false_alarm``: the disks fly apart (at any depth).
- ``real``: the run reaches the threshold, its tail has settled onto the linear theory at its frozen final angle
  (the linear map at that angle carries the state over the last SETTLE_DECADES decades of gap within
  SETTLE_RTOL), the theory there says collapse (dominant eigenvalue real, unique in modulus, in (0, 1),
  lambda^3 > r: the paper's criterion where the normals have stopped turning), and the state's own mix of modes,
  continued by that map, keeps the colliding pair approaching for ever (:func:`predict_approach`).
- ``deep_transient``: the run goes past the threshold, but the attractor test says no: the theory at the frozen
  angle forbids collapse (e.g. a negative dominant eigenvalue in a near-tie of moduli, where the positive mode's
  head start lasts many collisions), or the settled state's mix of modes is predicted to separate after
  ``tie_collisions`` more collisions. Counted in ``p_deep``, never in ``p_verified``.
- ``undecided``: a cap is hit first, or the theory allows collapse but the tail has not settled when the ladder
  runs out. Never counted as real or false.

The ladder: the first rung resolves ``gap_threshold`` (double-double down to DD_GAP_LIMIT = 1e-28, else mpmath);
a run that reaches it with an unsettled tail, or that loses precision, climbs from the same initial condition,
first to 1e-40 in compiled triple-double (~47 digits, resolves gaps to TD_GAP_LIMIT = 1e-43; mpmath at the same
depth if it loses precision), then, if still open, to ``climb_gap`` (default 1e-60) in mpmath (``digits`` from
:func:`collapsecli.core.precision.digits_for_threshold`). Only as far as the tail needs: most candidates are decided
on the compiled rung (at (0.1, 0.05), 1e7 trials: 17,046 of 17,163).

State of the tail (the linear theory's variables, :mod:`collapsecli.core.linear_recursion`): right after a
collision, the next collider is the disk numbered ``last_pair``, the spectator ``next_pair``, the central disk
``3 - last_pair - next_pair``; ``(V^c, U^c, V^s, U^s)`` are the relative contact velocities of the two pairs with
the central disk projected on their own and on the other normal. The colliding pair approaches iff V^c < 0.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core import three_body as tb
from collapsecli.core.linear_recursion import (POSSIBLE, TIE, TIE_RTOL, climbed_verdict, counted_verdict,
                                               recursion_matrix, sort_by_modulus)
from collapsecli.core.linear_recursion import VERDICTS as LINEAR_VERDICTS
from collapsecli.core.params import CollisionParams
from collapsecli.core import triple_double as ctd
from collapsecli.core.precision import (DD, DD_GAP_LIMIT, MAX_DIGITS, MPMATH_LOCK, TD, TD_GAP_LIMIT,
                                        digits_for_threshold)
from collapsecli.core.run import Status
from collapsecli.core.trials import MAX_MAX_COLLISIONS
from collapsecli.kernels import monte_carlo as mk
from collapsecli.kernels import status as codes
from collapsecli.kernels import verify as kv
from collapsecli.kernels.three_body import COL_CENTRAL, COL_NEXT_GAP, COL_PAIR, NCOL
from collapsecli.kernels.verify import DIRECTION_TOL, HORIZON_REACHED

#: ``--verify-max``: candidates verified per chunk (the first by trial number); None = every one (the default).
VERIFY_MAX_RANGE = (0, 10**9)
DEFAULT_VERIFY_MAX = None
#: Decimal digits of the mpmath rung: 20 .. the three-body engine's MAX_DIGITS (300); None = from the climb gap.
VERIFY_DIGITS_RANGE = (20, MAX_DIGITS)
DEFAULT_VERIFY_DIGITS = None
#: Threshold of the first (double-double) rung: 3 decades above DD_GAP_LIMIT (1e-28), 13 below the float64 trigger.
DEFAULT_VERIFY_GAP = 1e-25
#: Smallest --verify-gap: the climb goes CLIMB_DECADES deeper and needs digits <= MAX_DIGITS.
MIN_VERIFY_GAP = 1e-250
#: Depth of the mpmath rung: 1e-60, or CLIMB_DECADES below --verify-gap if that is deeper (35 decades = 1e-25 ->
#: 1e-60: for a collapse whose gaps shrink by r/lambda ~ 0.2 per collision, ~50 more collisions to settle).
DEFAULT_CLIMB_GAP = 1e-60
CLIMB_DECADES = 35
#: The climb's first step: this many decades below the first rung's threshold (1e-25 -> 1e-40).
CLIMB_STEP_DECADES = 15
#: Collision cap of one verification run (a real collapse reaches 1e-60 within a few hundred).
VERIFY_MAX_COLLISIONS_RANGE = (1, MAX_MAX_COLLISIONS)
DEFAULT_VERIFY_MAX_COLLISIONS = 20_000
#: The settling test spans the last SETTLE_DECADES decades of gap before a rung's threshold: the run stops
#: there once (state A), goes on to the threshold (state B, k collisions later), and the linear map at the
#: frozen angle must carry A onto B: residual |B - M^k A| / |B| <= SETTLE_RTOL. The map's own prediction from B
#: then decides, and a 'real' verdict also needs its approach margin (see :func:`predict_approach`) above the
#: residual, so the tolerance only has to make the linearisation meaningful: 10% (second-order terms ~1%). The
#: nonlinear correction of a real collapse decays like (r / lambda^3)^i: measured 5e-7 .. 3e-2 at 1e-25 on the
#: candidates of (r, eta) = (0.1, 0.05), the largest next to the lambda^3 = r border.
SETTLE_DECADES = 4
SETTLE_RTOL = 0.1
#: Fewest collisions between A and B for the test to mean anything (two: one period of the alternation).
MIN_SETTLE_COLLISIONS = 2
#: Collisions the linear prediction follows at most (a near-tie of moduli can need thousands): by iteration
#: (compiled) up to ITERATED_COLLISIONS, beyond that by the modes' decomposition (:func:`predict_by_modes`).
MAX_PREDICTED_COLLISIONS = 10**6
ITERATED_COLLISIONS = 10_000
#: Verdict names (also the checkpoint's verdict codes, by index) and the statuses counted as a cap.
VERDICTS = ("real", "deep_transient", "false_alarm", "undecided")
CAP_STATUSES = (codes.RUNNING, codes.MAX_COLLISIONS)


@dataclass(frozen=True)
class Candidate:
    """A trial the separation criterion called a collapse: global trial index, theta (deg), collisions."""

    trial: int
    theta_deg: float
    collisions: int


@dataclass(frozen=True)
class VerifyPlan:
    """The ladder of a verification run.

    gap_threshold:  the first rung's threshold (units of R; double-double when >= DD_GAP_LIMIT, else mpmath).
    climb_gap:      the mpmath rung's threshold (deeper than ``gap_threshold``).
    digits:         mpmath digits of the climb (None: :func:`digits_for_threshold` of ``climb_gap``).
    max_collisions: collision cap of each rung's run.
    compiled_climb: climb in compiled triple-double where it resolves the depth (the default; False: every climb
                    in mpmath, as before the triple-double rung, for benchmarks and cross-checks).
    """

    gap_threshold: float = DEFAULT_VERIFY_GAP
    climb_gap: float | None = None
    digits: int | None = DEFAULT_VERIFY_DIGITS
    max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS
    compiled_climb: bool = True

    @property
    def deep_gap(self) -> float:
        """The climb's threshold: ``climb_gap``, or min(1e-60, gap_threshold * 1e-35)."""
        if self.climb_gap is not None:
            return self.climb_gap
        return min(DEFAULT_CLIMB_GAP, self.gap_threshold * 10.0 ** -CLIMB_DECADES)

    def rungs(self) -> tuple:
        """``((arithmetic, threshold), ...)``: 'dd', 'td' or mpmath digits; the first rung, then the climb in two
        steps, halfway (CLIMB_STEP_DECADES below the first threshold, 1e-40 by default) and to ``deep_gap``, each
        taken only by the candidates the previous one left open. A climb whose depth triple-double resolves runs
        compiled (:meth:`climb_arithmetic`: 1e-40 by default, 2.5 ms a candidate against 68 ms in 44-digit
        mpmath), the deeper one in mpmath (0.11-0.16 s to 1e-60 at 64 digits; all measured at (0.1, 0.05) on the
        loaded 2-core machine)."""
        first = DD if self.gap_threshold >= DD_GAP_LIMIT else self.climb_arithmetic(self.gap_threshold)
        middle = self.gap_threshold * 10.0 ** -CLIMB_STEP_DECADES
        climbs = [g for g in (middle, self.deep_gap) if g < self.gap_threshold and g >= self.deep_gap]
        climbs = sorted(set(climbs), reverse=True)
        return ((first, self.gap_threshold), *((self.climb_arithmetic(g), g) for g in climbs))

    def climb_arithmetic(self, gap: float):
        """The arithmetic of a climb to ``gap``: compiled triple-double when it resolves the gap (>= TD_GAP_LIMIT,
        1e-43) and no ``digits`` were asked for, else mpmath at ``digits`` (default :func:`digits_for_threshold`)."""
        if self.compiled_climb and self.digits is None and gap >= TD_GAP_LIMIT:
            return TD
        return self.digits if self.digits is not None else digits_for_threshold(gap)


@dataclass(frozen=True)
class Verification:
    """The ladder's verdict on one candidate (``trial``; global trial number).

    verdict:        'real', 'deep_transient', 'false_alarm' or 'undecided'.
    status:         status of the last rung's run ('collapsed', 'flew_apart', 'max_collisions', ...).
    rungs:          the arithmetic of each rung run, e.g. 'dd' or 'dd+68' (68-digit mpmath climb).
    collisions:     collisions of the last rung's run; ``min_gap`` the smallest next-collision gap it reached.
    theta_deg:      frozen final angle at the central disk (NaN if the run did not get deep).
    lam:            dominant eigenvalue of the linear theory there (NaN if complex or not computed);
    theory:         its verdict name ('collapse_possible', 'dominant_negative', ...); ``modulus_ratio`` the
                    second-largest counted modulus over the largest.
    residual:       settling measure |B - M^k A| / |B| (NaN if not measured).
    tie_collisions: collisions after the threshold until the settled state's mode mix separates (-1: none
                    predicted, or not measured).
    trigger_theory: verdict name of the linear theory at the float64 trigger angle (the region test).
    """

    trial: int
    verdict: str
    status: str
    rungs: str
    collisions: int
    min_gap: float
    theta_deg: float = math.nan
    lam: float = math.nan
    theory: str = ""
    modulus_ratio: float = math.nan
    residual: float = math.nan
    tie_collisions: int = -1
    trigger_theory: str = ""


# ---------------------------------------------------------------------------------------------------------
# the linear theory's state of a run, and its future
# ---------------------------------------------------------------------------------------------------------

def tail_state_generic(x, v, w, last_pair: int, next_pair: int, sqrt=math.sqrt) -> tuple[list, object]:
    """``([V^c, U^c, V^s, U^s], cos_theta)`` of a three-disk state right after a collision, in the arithmetic of
    the inputs (lists of three [x, y] / three spins: float or mpmath numbers; call mpmath inside ``workdps``);
    collider disk ``last_pair``, spectator ``next_pair``, central disk ``3 - last_pair - next_pair``.

    u = (v_k - v_c) - (w_c + w_k) t with t = (-n_y, n_x): near a collapse a small difference of terms of order the
    rolling speed, so it is formed in the run's own arithmetic and only the result is rounded.
    """
    central = 3 - last_pair - next_pair
    normals, relative = [], []
    for disk in (last_pair, next_pair):
        dx, dy = x[disk][0] - x[central][0], x[disk][1] - x[central][1]
        norm = sqrt(dx * dx + dy * dy)
        nx, ny = dx / norm, dy / norm
        spin = w[central] + w[disk]
        normals.append((nx, ny))
        relative.append((v[disk][0] - v[central][0] + spin * ny, v[disk][1] - v[central][1] - spin * nx))
    (nc, ns), (uc, us) = normals, relative
    dot = lambda a, b: a[0] * b[0] + a[1] * b[1]  # noqa: E731
    return [dot(uc, nc), dot(uc, ns), dot(us, ns), dot(us, nc)], -dot(nc, ns)


def tail_state(x, v, w, last_pair: int, next_pair: int) -> tuple[np.ndarray, float]:
    """``((V^c, U^c, V^s, U^s), theta_deg)`` as float64 from a float64 state (x (3, 2), v (3, 2), w (3,)); see
    :func:`tail_state_generic`."""
    state, cos_theta = tail_state_generic(np.asarray(x, dtype=float).tolist(), np.asarray(v, dtype=float).tolist(),
                                          np.asarray(w, dtype=float).tolist(), last_pair, next_pair)
    return np.array(state, dtype=float), math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


def recursion_block(params: CollisionParams, theta_deg: float) -> tuple[np.ndarray, tuple]:
    """``(block, rows)``: the part of the linear map at ``theta_deg`` that drives V^c and the state components it
    acts on: the whole 4x4 map, or at eta = 1 the (V^c, V^s) block (the tangential modes +-1 decouple and never
    reach V^c; DESIGN.md section 2). Twin of :func:`collapsecli.kernels.verify.v_block`."""
    matrix = recursion_matrix(params, theta_deg)
    if params.eta == 1.0:
        return matrix[np.ix_((0, 2), (0, 2))], (0, 2)
    return matrix, (0, 1, 2, 3)


def settling_residual(block: np.ndarray, k: int, s_a: np.ndarray, s_b: np.ndarray) -> float:
    """|s_b - block^k s_a| / |s_b| (twin of :func:`collapsecli.kernels.verify.settling_residual`)."""
    p = np.asarray(s_a, dtype=float).copy()
    for _ in range(k):
        p = block @ p
    norm = float(np.linalg.norm(s_b))
    return float(np.linalg.norm(np.asarray(s_b) - p)) / norm if norm > 0 else math.nan


def predict_approach(block: np.ndarray, s0: np.ndarray, rho: float, limit: int = MAX_PREDICTED_COLLISIONS):
    """``(k, margin)``: the linear map ``block`` followed from the state ``s0`` (twin of :func:`collapsecli.kernels.
    verify.predict_approach`: k >= 1 the first collision with V^c_k >= 0, -1 the direction settled while
    approaching, -2 neither within ``limit``; margin = min_k -V^c_k / |s_k|)."""
    s = np.asarray(s0, dtype=float)
    norm = float(np.linalg.norm(s))
    if norm == 0.0:
        return HORIZON_REACHED, 0.0
    s = s / norm
    if s[0] >= 0.0:
        return 0, 0.0
    margin = -s[0]
    tail = rho / (1.0 - rho) if rho < 1.0 else math.inf
    for k in range(1, limit + 1):
        t = block @ s
        norm = float(np.linalg.norm(t))
        if norm == 0.0:
            return HORIZON_REACHED, 0.0
        t = t / norm
        change = float(np.linalg.norm(t - s))
        s = t
        if s[0] >= 0.0:
            return k, 0.0
        margin = min(margin, -s[0])
        if change < DIRECTION_TOL and DIRECTION_TOL * tail < 0.5 * margin:
            return -1, margin
    return HORIZON_REACHED, margin


def predict_by_modes(block: np.ndarray, s0: np.ndarray, limit: int = MAX_PREDICTED_COLLISIONS) -> tuple[int, float]:
    """``(k, margin)`` as :func:`predict_approach`, from the eigen-decomposition of ``block`` instead of iteration:
    V^c_k = sum_m a_m lambda_m^k, evaluated (as V^c_k / |lambda_1|^k) up to the collision k* after which the
    dominant term outweighs the sum of all others, so that its sign is final. For near-ties of the moduli, where
    the iterated direction settles too slowly (k* ~ ln(share ratio) / ln(1/rho) can still be small). -2 if the map
    is defective, the dominant is not unique in modulus, or k* > ``limit``."""
    values, vectors = np.linalg.eig(block)
    try:
        shares = np.linalg.solve(vectors, np.asarray(s0, dtype=complex)) * vectors[0, :]
    except np.linalg.LinAlgError:
        return HORIZON_REACHED, 0.0
    order = np.argsort(-np.abs(values))
    values, shares = values[order], shares[order]
    scale = abs(values[0])
    rho = values / scale if scale > 0 else values
    moduli, rest, lead = np.abs(rho[1:]), np.abs(shares[1:]), abs(shares[0])
    if scale == 0.0 or lead == 0.0 or not np.all(moduli < 1.0):
        return HORIZON_REACHED, 0.0
    with np.errstate(divide="ignore"):
        need = np.log(np.maximum(rest * rest.size / lead, 1.0)) / -np.log(np.maximum(moduli, 1e-300))
    horizon = int(math.ceil(float(need.max()))) + 2
    if horizon > limit:
        return HORIZON_REACHED, 0.0
    k = np.arange(0, horizon + 1, dtype=float)
    v_k = np.empty(k.size)
    for first in range(0, k.size, 4096):  # blocks keep the (k, m) power table small
        part = k[first:first + 4096]
        v_k[first:first + 4096] = (shares[None, :] * rho[None, :] ** part[:, None]).sum(axis=1).real
    bad = np.flatnonzero(v_k >= 0.0)
    if bad.size:
        return int(k[bad[0]]), 0.0
    return -1, float((-v_k).min() / np.abs(v_k).max())


# ---------------------------------------------------------------------------------------------------------
# one rung: a run to A (SETTLE_DECADES above the threshold), then on to the threshold B, measured
# ---------------------------------------------------------------------------------------------------------

def _alternates(rows: np.ndarray) -> bool:
    if rows.shape[0] == 0:
        return False
    pairs, central = rows[:, COL_PAIR].astype(int), rows[:, COL_CENTRAL].astype(int)
    return bool(np.all(central == central[0]) and np.all(pairs[1:] != pairs[:-1]) and np.all(pairs != central[0]))


class _MPRun:
    """mpmath state of one candidate at ``digits`` (the three-body engine's generic twin)."""

    def __init__(self, params, x, v, w, digits):
        import mpmath

        self.mp, self.digits, self.rotating = mpmath, digits, params.rotating
        with mpmath.workdps(digits):
            mpf = mpmath.mpf
            self.x = [[mpf(float(a)), mpf(float(b))] for a, b in np.asarray(x, dtype=float)]
            self.v = [[mpf(float(a)), mpf(float(b))] for a, b in np.asarray(v, dtype=float)]
            self.w = [mpf(float(a)) for a in np.asarray(w, dtype=float)]
            self.coefficients = params.coefficients(mpf)
            self.clock = mpf(0)
        self.last_pair, self.next_pair = -1, -1

    def advance(self, gap, budget):
        rows: list = []
        with self.mp.workdps(self.digits):
            code, m, self.clock, self.last_pair, self.next_pair = tb.advance_twin(
                self.x, self.v, self.w, self.clock, self.last_pair, self.coefficients, self.rotating,
                self.mp.mpf(gap), budget, rows, self.mp.mpf)
        table = np.array([[float(c) for c in row] for row in rows]) if rows else np.zeros((0, NCOL))
        return int(code), int(m), table

    def tail(self) -> tuple[np.ndarray, float]:
        """``((V^c, U^c, V^s, U^s), theta_deg)`` formed at the run's digits, rounded to float64."""
        with self.mp.workdps(self.digits):
            state, cos_theta = tail_state_generic(self.x, self.v, self.w, self.last_pair, self.next_pair,
                                                  self.mp.sqrt)
            return (np.array([float(q) for q in state]),
                    math.degrees(math.acos(min(1.0, max(-1.0, float(cos_theta))))))


def _theory(params: CollisionParams, theta_deg: float) -> tuple[int, complex, float]:
    """``(code, dominant root, second modulus / first)`` of the linear theory at ``theta_deg`` (float64 roots)."""
    code, counted = counted_verdict(params.r, params.eta, params.I, min(theta_deg, 180.0), climb=False)
    counted = sort_by_modulus(counted)
    top = abs(counted[0])
    return code, complex(counted[0]), float(abs(counted[1]) / top) if counted.size > 1 and top > 0 else math.nan


def measure_mp(params: CollisionParams, x, v, w, digits: int, gap: float, max_collisions: int,
               trigger_theta: float = math.nan) -> np.ndarray:
    """One rung in mpmath at ``digits``: the same measurements as the compiled rung
    (:func:`collapsecli.kernels.verify.verify_rows`), as one row of its ``out`` columns (the trigger's linear
    verdict only if ``trigger_theta`` is given)."""
    out = np.full(kv.OUT_COLUMNS, math.nan)
    if math.isfinite(trigger_theta):
        out[kv.OUT_TRIGGER_CODE] = _theory(params, trigger_theta)[0]
    engine = _MPRun(params, x, v, w, digits)
    code, n_a, rows_a = engine.advance(gap * 10.0 ** SETTLE_DECADES, max_collisions)
    least = float(np.nanmin(rows_a[:, COL_NEXT_GAP])) if np.isfinite(rows_a[:, COL_NEXT_GAP]).any() else math.inf
    out[[kv.OUT_STATUS, kv.OUT_COLLISIONS, kv.OUT_MIN_GAP]] = code, n_a, least
    if code != codes.COLLAPSED:
        return out
    s_a, _ = engine.tail()
    code, k, rows_b = engine.advance(gap, max_collisions - n_a)
    if np.isfinite(rows_b[:, COL_NEXT_GAP]).any():
        least = min(least, float(np.nanmin(rows_b[:, COL_NEXT_GAP])))
    out[[kv.OUT_STATUS, kv.OUT_COLLISIONS, kv.OUT_MIN_GAP, kv.OUT_K]] = code, n_a + k, least, k
    out[kv.OUT_ALTERNATING] = float(_alternates(rows_b))
    if code != codes.COLLAPSED:
        return out
    s_b, theta = engine.tail()
    out[kv.OUT_STATE:kv.OUT_STATE + 4] = s_b
    theory, lam, ratio = _theory(params, theta)
    out[[kv.OUT_THETA, kv.OUT_CODE, kv.OUT_LAM_RE, kv.OUT_LAM_IM, kv.OUT_MODULUS_RATIO]] = (
        theta, theory, lam.real, lam.imag, ratio)
    block, picked = recursion_block(params, theta)
    p_a, p_b = s_a[list(picked)], s_b[list(picked)]
    # the linear algebra in float64 through the compiled functions (their twins above are tested against them)
    block, p_a, p_b = np.ascontiguousarray(block), np.ascontiguousarray(p_a), np.ascontiguousarray(p_b)
    if k >= MIN_SETTLE_COLLISIONS and out[kv.OUT_ALTERNATING] == 1.0:
        out[kv.OUT_RESIDUAL] = kv.settling_residual(block, block.shape[0], k, p_a, p_b)
    out[[kv.OUT_SEPARATION, kv.OUT_MARGIN]] = kv.predict_approach(block, block.shape[0], p_b, ratio,
                                                                  ITERATED_COLLISIONS)
    return out


# ---------------------------------------------------------------------------------------------------------
# the rule
# ---------------------------------------------------------------------------------------------------------

def _status_name(code: int) -> str:
    return (Status.MAX_COLLISIONS if code in CAP_STATUSES else Status.from_code(code)).value


#: The fields of a Verification that have defaults, with them (see :func:`_verification`).
_VERIFICATION_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Verification)
                          if f.default is not dataclasses.MISSING}
_FIELD_NAMES = tuple(f.name for f in dataclasses.fields(Verification))
_REQUIRED = frozenset(_FIELD_NAMES) - set(_VERIFICATION_DEFAULTS)


def _verification(**fields) -> Verification:
    """``Verification(**fields)`` without the frozen dataclass's one ``object.__setattr__`` per field (~6 us for
    its 13 fields, paid once per candidate, ~2e3 per 1e6 trials): the defaults, then ``fields``, put straight into
    the new instance's dict. Equal to the constructor's result (tests check it)."""
    if not _REQUIRED <= fields.keys() or not fields.keys() <= _REQUIRED | _VERIFICATION_DEFAULTS.keys():
        return Verification(**fields)  # let the constructor name what is missing or unknown
    made = object.__new__(Verification)
    made.__dict__.update((name, fields[name] if name in fields else _VERIFICATION_DEFAULTS[name])
                         for name in _FIELD_NAMES)  # in the fields' order, as the constructor sets them
    return made


def _verdict_name(params: CollisionParams, code: int, theta_deg: float) -> tuple[int, str]:
    """Code and name of a linear verdict; a float64 modulus tie is decided at 50 digits (the ladder's next rung)."""
    if code == TIE and math.isfinite(theta_deg):
        with MPMATH_LOCK:  # 50-digit mpmath (re-entrant: a caller may hold it already)
            code = climbed_verdict(params.r, params.eta, params.I, min(theta_deg, 180.0))
    return code, LINEAR_VERDICTS.get(code, f"code_{code}")


def _decide(params: CollisionParams, row, trial: int, rungs: str, top: bool,
            trigger: str, state=None) -> Verification | None:
    """The verdict of one rung's measurements ``row`` (``out`` columns; an array row or a list), or None: climb to the next rung.
    ``state``: ``(block, picked state at B)`` for the mode decomposition when the iteration reached its horizon."""
    status = int(row[kv.OUT_STATUS])
    base = dict(trial=trial, status=_status_name(status), rungs=rungs, collisions=int(row[kv.OUT_COLLISIONS]),
                min_gap=float(row[kv.OUT_MIN_GAP]), trigger_theory=trigger)
    if status == codes.FLEW_APART:
        return _verification(verdict="false_alarm", **base)
    if status in CAP_STATUSES:
        return _verification(verdict="undecided", **base)
    if status != codes.COLLAPSED:  # precision lost: climb
        return None if not top else _verification(verdict="undecided", **base)
    theta = float(row[kv.OUT_THETA])
    code, name = _verdict_name(params, int(row[kv.OUT_CODE]), theta)
    lam = float(row[kv.OUT_LAM_RE]) if row[kv.OUT_LAM_IM] == 0.0 else math.nan
    residual, separation = float(row[kv.OUT_RESIDUAL]), int(row[kv.OUT_SEPARATION])
    margin = float(row[kv.OUT_MARGIN])
    if separation == HORIZON_REACHED and state is not None:  # a near-tie: decide from the modes
        separation, margin = predict_by_modes(*state)
    detail = dict(theta_deg=theta, lam=lam, theory=name, modulus_ratio=float(row[kv.OUT_MODULUS_RATIO]),
                  residual=residual, tie_collisions=separation if separation >= 0 else -1)
    settled = residual <= SETTLE_RTOL
    if code != POSSIBLE:  # the theory at the frozen angle forbids collapse
        return _verification(verdict="deep_transient", **base, **detail)
    if settled and separation >= 0:  # the mode mix is predicted to separate
        return _verification(verdict="deep_transient", **base, **detail)
    if settled and separation == -1 and margin > residual:
        return _verification(verdict="real", **base, **detail)
    return None if not top else _verification(verdict="undecided", **base, **detail)


def classify_rows(params: CollisionParams, rows: np.ndarray, plan: VerifyPlan = VerifyPlan(), *,
                  first_trial: int = 0, record: np.ndarray | None = None) -> list[Verification]:
    """Verdicts of the Monte Carlo kernel's candidate rows (K, CAND_COLUMNS) at ``params``: the compiled rung for
    all of them in one call, then each climb for those the rule left open, a compiled climb again in one call for
    all of them, an mpmath one candidate by candidate. Trial numbers are ``first_trial`` plus the rows' in-chunk
    index. ``record``: a reusable (>= plan.max_collisions, NCOL) work array.

    Chunks verify in threads: the compiled rungs run without the GIL and outside MPMATH_LOCK (mpmath's digits are
    one setting of the process); only what touches mpmath holds the lock (the rule's 50-digit tie-break, an mpmath
    rung, the conversion of the coefficients). The verdict of a candidate does not depend on which others share
    its calls: each row is measured on its own."""
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
    rungs = plan.rungs()
    (first, gap), climbs = rungs[0], rungs[1:]
    if record is None or record.shape[0] < plan.max_collisions:
        record = np.empty((plan.max_collisions, NCOL))
    if first in (DD, TD):
        with MPMATH_LOCK:
            coefficients = cdd.coefficients_dd(params) if first == DD else ctd.coefficients_td(params)
        out = np.empty((rows.shape[0], kv.OUT_COLUMNS))
        rung = kv.verify_rows if first == DD else kv.verify_rows_td
        rung(rows, coefficients, params.rotating, params.r, params.eta, params.I, TIE_RTOL,
             gap * 10.0 ** SETTLE_DECADES, gap, plan.max_collisions, ITERATED_COLLISIONS, record, out)
    else:
        with MPMATH_LOCK:
            out = np.array([measure_mp(params, *_start(row), int(first), gap, plan.max_collisions,
                                       float(row[mk.CAND_THETA])) for row in rows])
    trials = [first_trial + int(t) for t in rows[:, mk.CAND_TRIAL]]
    triggers = [_verdict_name(params, int(code), float(theta))[1]
                for code, theta in zip(out[:, kv.OUT_TRIGGER_CODE], rows[:, mk.CAND_THETA])]
    used = [[str(first)] for _ in trials]
    # the rule reads each measurement as a Python float: element access of a list is ~10x that of an array row, at
    # ~2e3 candidates per 1e6 trials (the arrays stay for the rare mode decomposition)
    verdicts = [_decide(params, values, trial, str(first), not climbs, trigger, _modes_input(params, measured))
                for trial, trigger, measured, values in zip(trials, triggers, out, out.tolist())]
    for step, (digits, deeper) in enumerate(climbs):
        open_rows = [i for i, verdict in enumerate(verdicts) if verdict is None]
        if not open_rows:
            break
        climbed = _climb(params, plan, rows[open_rows], digits, deeper, record)
        top = step == len(climbs) - 1
        for i, (measured, rung) in zip(open_rows, climbed):
            used[i].extend(rung)
            verdicts[i] = _decide(params, measured, trials[i], "+".join(used[i]), top, triggers[i],
                                  _modes_input(params, measured))
    return verdicts


def _climb(params: CollisionParams, plan: VerifyPlan, rows: np.ndarray, digits, gap: float,
           record: np.ndarray) -> list:
    """One climb of the candidate ``rows`` to ``gap``: ``[(measurements, rungs used), ...]`` per row. In compiled
    triple-double for all rows in one call (each row that loses precision there goes on in mpmath at the same
    depth, its last resort), else in mpmath at ``digits``."""
    if digits != TD:
        with MPMATH_LOCK:
            return [(measure_mp(params, *_start(row), int(digits), gap, plan.max_collisions), [str(digits)])
                    for row in rows]
    climbed = measure_td(params, rows, gap, plan.max_collisions, record)
    found = []
    for row, measured in zip(rows, climbed):
        rung = [str(TD)]
        if int(measured[kv.OUT_STATUS]) == codes.PRECISION_LOST:
            with MPMATH_LOCK:
                measured = measure_mp(params, *_start(row), digits_for_threshold(gap), gap, plan.max_collisions)
            rung.append(str(digits_for_threshold(gap)))
        found.append((measured, rung))
    return found


def measure_td(params: CollisionParams, rows: np.ndarray, gap: float, max_collisions: int,
               record: np.ndarray | None = None) -> np.ndarray:
    """One rung in compiled triple-double (:func:`collapsecli.kernels.verify.verify_rows_td`) for the candidate
    rows (K, CAND_COLUMNS; one row (CAND_COLUMNS,) gives one result row) to ``gap``: ``out`` columns per row, as
    :func:`measure_mp` gives them. The kernel runs outside MPMATH_LOCK."""
    if record is None or record.shape[0] < max_collisions:
        record = np.empty((max_collisions, NCOL))
    single = np.ndim(rows) == 1
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
    with MPMATH_LOCK:
        coefficients = ctd.coefficients_td(params)
    out = np.empty((rows.shape[0], kv.OUT_COLUMNS))
    kv.verify_rows_td(rows, coefficients, params.rotating, params.r, params.eta, params.I, TIE_RTOL,
                      gap * 10.0 ** SETTLE_DECADES, gap, max_collisions, ITERATED_COLLISIONS, record, out)
    return out[0] if single else out


def _modes_input(params: CollisionParams, measured: np.ndarray):
    """``(block, picked state at B)`` for :func:`predict_by_modes`, when the iteration reached its horizon."""
    if measured[kv.OUT_SEPARATION] != HORIZON_REACHED:  # NaN (not measured) is not the horizon either
        return None
    block, picked = recursion_block(params, float(measured[kv.OUT_THETA]))
    return block, measured[kv.OUT_STATE:kv.OUT_STATE + 4][list(picked)]


def _start(row: np.ndarray) -> tuple:
    """``(x, v, w)`` of a candidate row."""
    return (row[mk.CAND_X:mk.CAND_X + 6].reshape(3, 2), row[mk.CAND_V:mk.CAND_V + 6].reshape(3, 2),
            row[mk.CAND_W:mk.CAND_W + 3])


def candidate_row(x, v, w, theta_deg: float = math.nan, trial: int = 0) -> np.ndarray:
    """A one-candidate row in the Monte Carlo kernel's layout (for :func:`classify_rows`)."""
    row = np.zeros(mk.CAND_COLUMNS)
    row[mk.CAND_TRIAL], row[mk.CAND_THETA] = trial, theta_deg
    row[mk.CAND_X:mk.CAND_X + 6] = np.asarray(x, dtype=float).ravel()
    row[mk.CAND_V:mk.CAND_V + 6] = np.asarray(v, dtype=float).ravel()
    row[mk.CAND_W:mk.CAND_W + 3] = np.asarray(w, dtype=float).ravel()
    return row


def classify_candidate(params: CollisionParams, x, v, w, plan: VerifyPlan = VerifyPlan(), *, trial: int = 0,
                       trigger_theta: float = math.nan) -> Verification:
    """The ladder's verdict on the three-disk initial condition ``(x, v, w)`` (float64 (3, 2), (3, 2), (3,), as
    the float64 engine received it) at ``params`` (see the module docstring for the rule). ``trigger_theta``:
    theta of the float64 trigger, for the region test's verdict ``trigger_theory`` (90 degrees if not given).
    Validated like a scene (:class:`~collapsecli.core.three_body.Scene`: finite, three disks, no overlap): raises
    :class:`~collapsecli.core.errors.ParameterError`."""
    if not isinstance(params, CollisionParams):
        raise tb.ParameterError("params", params, "a CollisionParams")
    scene = tb.Scene(x, v, w, "candidate")  # the one check of a three-disk initial condition
    x, v, w = scene.x, scene.v, scene.w
    theta = trigger_theta if math.isfinite(trigger_theta) else 90.0
    verdict = classify_rows(params, candidate_row(x, v, w, theta, trial), plan)[0]
    return verdict if math.isfinite(trigger_theta) else dataclasses.replace(verdict, trigger_theory="")
