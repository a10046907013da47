"""Verification of candidate collapses on the precision ladder, classified by the attractor each one falls into.

The separation criterion (float64, gap 1e-12) also fires on "almost collapses" that separate again. Every
candidate (a trial the criterion called a collapse) is re-run from its exact float64 initial condition, first in
compiled double-double down to ``gap_threshold`` (default 1e-25), and classified (DESIGN.md section 4, issue 13):

- ``false_alarm``: the disks fly apart (at any depth).
- ``real``: the run reaches the threshold, its tail has settled onto the linear theory at its frozen final angle
  (the linear map at that angle carries the state over the last SETTLE_DECADES decades of gap within
  SETTLE_RTOL), the theory there says collapse (dominant eigenvalue real, unique in modulus, in (0, 1),
  lambda^3 > r: the paper's criterion where the normals have stopped turning), and the state's own mix of modes,
  continued by that map, keeps the colliding pair approaching for ever (:func:`predicted_separation`).
- ``deep_transient``: the run goes past the threshold, but the attractor test says no: the theory at the frozen
  angle forbids collapse (e.g. a negative dominant eigenvalue in a near-tie of moduli, where the positive mode's
  head start lasts many collisions), or the settled state's mix of modes is predicted to separate after
  ``tie_collisions`` more collisions. Counted in ``p_deep``, never in ``p_verified``.
- ``undecided``: a cap is hit first, or the theory allows collapse but the tail has not settled when the ladder
  runs out. Never counted as real or false.

The ladder: the first rung resolves ``gap_threshold`` (double-double down to DD_GAP_LIMIT = 1e-28, else mpmath);
a run that reaches it with an unsettled tail, or that loses precision, climbs once, to mpmath at ``climb_gap``
(default 1e-60, ``digits`` from :func:`collapsecli.core.precision.digits_for_threshold`), from the same initial
condition. Only as far as the tail needs: most candidates are decided on the compiled rung.

State of the tail (the linear theory's variables, :mod:`collapsecli.core.linear_recursion`): right after a
collision, the next collider is the disk numbered ``last_pair``, the spectator ``next_pair``, the central disk
``3 - last_pair - next_pair``; ``(V^c, U^c, V^s, U^s)`` are the relative contact velocities of the two pairs with
the central disk projected on their own and on the other normal. The colliding pair approaches iff V^c < 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core import three_body as tb
from collapsecli.core.linear_recursion import analyse, recursion_matrix
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import DD, DD_GAP_LIMIT, MAX_DIGITS, digits_for_threshold
from collapsecli.core.run import Status
from collapsecli.core.trials import MAX_MAX_COLLISIONS
from collapsecli.kernels import status as codes
from collapsecli.kernels import three_body_dd as kdd3
from collapsecli.kernels.three_body import COL_CENTRAL, COL_NEXT_GAP, COL_PAIR, NCOL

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
#: Collision cap of one verification run (a real collapse reaches 1e-60 within a few hundred).
VERIFY_MAX_COLLISIONS_RANGE = (1, MAX_MAX_COLLISIONS)
DEFAULT_VERIFY_MAX_COLLISIONS = 20_000
#: The settling test spans the last SETTLE_DECADES decades of gap before a rung's threshold: the run stops
#: there once (state A), goes on to the threshold (state B, k collisions later), and the linear map at the
#: frozen angle must carry A onto B: residual |B - M^k A| / |B| <= SETTLE_RTOL. The map's own prediction from B
#: then decides, and a 'real' verdict also needs its approach margin (see :func:`predicted_separation`) above the
#: residual, so the tolerance only has to make the linearisation meaningful: 10% (second-order terms ~1%). The
#: nonlinear correction of a real collapse decays like (r / lambda^3)^i: measured 5e-7 .. 3e-2 at 1e-25 on the
#: candidates of (r, eta) = (0.1, 0.05), the largest next to the lambda^3 = r border.
SETTLE_DECADES = 4
SETTLE_RTOL = 0.1
#: Fewest collisions between A and B for the test to mean anything (two: one period of the alternation).
MIN_SETTLE_COLLISIONS = 2
#: Collisions the linear prediction follows at most (a near-tie of moduli can need thousands).
MAX_PREDICTED_COLLISIONS = 10**6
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
    """

    gap_threshold: float = DEFAULT_VERIFY_GAP
    climb_gap: float | None = None
    digits: int | None = DEFAULT_VERIFY_DIGITS
    max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS

    @property
    def deep_gap(self) -> float:
        """The climb's threshold: ``climb_gap``, or min(1e-60, gap_threshold * 1e-35)."""
        if self.climb_gap is not None:
            return self.climb_gap
        return min(DEFAULT_CLIMB_GAP, self.gap_threshold * 10.0 ** -CLIMB_DECADES)

    def rungs(self) -> tuple:
        """``((arithmetic, threshold), ...)``: 'dd' or mpmath digits, first rung then the climb."""
        first = DD if self.gap_threshold >= DD_GAP_LIMIT else digits_for_threshold(self.gap_threshold)
        top = self.digits if self.digits is not None else digits_for_threshold(self.deep_gap)
        return ((first, self.gap_threshold), (top, self.deep_gap))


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

def tail_state(dx, dv, w, last_pair: int, next_pair: int) -> tuple[np.ndarray, float]:
    """``((V^c, U^c, V^s, U^s), theta_deg)`` of a three-disk state right after a collision; collider disk
    ``last_pair``, spectator ``next_pair``, central disk ``3 - last_pair - next_pair`` (module docstring).

    ``dx``, ``dv``: float64 (3, 2) positions and velocities relative to the central disk (its own row zero),
    computed by the caller in its arithmetic (near collapse the velocities differ in their last float64 digits);
    ``w``: float64 (3,) spins.
    """
    dx, dv, w = np.asarray(dx, dtype=float), np.asarray(dv, dtype=float), np.asarray(w, dtype=float)
    central = 3 - last_pair - next_pair
    normals, relative = [], []
    for disk in (last_pair, next_pair):
        n = dx[disk] / math.hypot(dx[disk, 0], dx[disk, 1])
        t = np.array([-n[1], n[0]])
        normals.append(n)
        relative.append(dv[disk] - (w[central] + w[disk]) * t)
    (nc, ns), (uc, us) = normals, relative
    state = np.array([uc @ nc, uc @ ns, us @ ns, us @ nc])
    cos_theta = min(1.0, max(-1.0, -float(nc @ ns)))
    return state, math.degrees(math.acos(cos_theta))


def _v_block(params: CollisionParams, matrix: np.ndarray) -> tuple[np.ndarray, tuple]:
    """The part of the map that drives V^c: the whole 4x4 map, or at eta = 1 the (V^c, V^s) block (the tangential
    modes +-1 decouple and never reach V^c; DESIGN.md section 2)."""
    if params.eta == 1.0:
        return matrix[np.ix_((0, 2), (0, 2))], (0, 2)
    return matrix, (0, 1, 2, 3)


def predicted_separation(params: CollisionParams, theta_deg: float, state: np.ndarray,
                         limit: int = MAX_PREDICTED_COLLISIONS) -> tuple[int, float]:
    """``(k, margin)``: the collision k >= 1 after ``state`` at which the linear map at ``theta_deg`` first has the
    colliding pair not approaching (V^c_k >= 0), or -1 if it approaches through the point where the dominant mode
    outweighs all the others (after which its sign is fixed), or through ``limit`` collisions; ``margin`` =
    min_k (-V^c_k) / max_k |V^c_k| over the collisions followed (how far the prediction is from a sign change,
    relative: a model error below it cannot change the verdict; 0 when a separation is predicted).

    V^c_k = sum_m a_m lambda_m^k with a_m the modes' shares of V^c in ``state``; computed as V^c_k / |lambda_1|^k.
    """
    block, rows = _v_block(params, recursion_matrix(params, theta_deg))
    s = np.asarray(state, dtype=float)[list(rows)]
    values, vectors = np.linalg.eig(block)
    try:
        shares = np.linalg.solve(vectors, s.astype(complex)) * vectors[0, :]
    except np.linalg.LinAlgError:  # a defective map (a double eigenvalue): no decomposition, no prediction
        return -1, 0.0
    order = np.argsort(-np.abs(values))
    values, shares = values[order], shares[order]
    scale = abs(values[0])
    if scale == 0.0:
        return -1, 0.0
    rho = values / scale  # |rho_0| = 1
    lead = abs(shares[0])
    rest = np.abs(shares[1:])
    moduli = np.abs(rho[1:])
    if lead > 0 and np.all(moduli < 1.0):
        # each other term below lead/len(rest) from k* on: k* = max ln(len * |a_m| / |a_1|) / ln(1 / |rho_m|)
        with np.errstate(divide="ignore"):
            need = np.log(np.maximum(rest * len(rest) / lead, 1.0)) / -np.log(np.maximum(moduli, 1e-300))
        horizon = min(limit, int(math.ceil(float(need.max()))) + 2 if need.size else 2)
    else:
        horizon = limit
    block_size = 4096
    least, most = math.inf, float(abs(shares.sum().real))
    for first in range(1, horizon + 1, block_size):
        k = np.arange(first, min(first + block_size, horizon + 1), dtype=float)
        v_k = (shares[None, :] * rho[None, :] ** k[:, None]).sum(axis=1).real
        bad = np.flatnonzero(v_k >= 0.0)
        if bad.size:
            return int(k[bad[0]]), 0.0
        least, most = min(least, float((-v_k).min())), max(most, float(np.abs(v_k).max()))
    return -1, (least / most if most > 0 and math.isfinite(least) else 0.0)


# ---------------------------------------------------------------------------------------------------------
# one rung: a run to A (SETTLE_DECADES above the threshold), then on to the threshold B
# ---------------------------------------------------------------------------------------------------------

@dataclass
class _RungRun:
    code: int
    collisions: int
    min_gap: float
    a: tuple | None = None  # (state, theta) at A
    b: tuple | None = None  # (state, theta) at B
    k: int = 0  # collisions from A to B
    alternating: bool = False  # every collision from A to B alternates around one central disk


def _alternates(rows: np.ndarray) -> bool:
    if rows.shape[0] == 0:
        return False
    pairs, central = rows[:, COL_PAIR].astype(int), rows[:, COL_CENTRAL].astype(int)
    return bool(np.all(central == central[0]) and np.all(pairs[1:] != pairs[:-1]) and np.all(pairs != central[0]))


class _DDRun:
    """Double-double state of one candidate (low words start at 0: the float64 initial condition is exact)."""

    def __init__(self, params, x, v, w, buffer):
        self.x, self.v, self.w = np.array(x, dtype=float), np.array(v, dtype=float), np.array(w, dtype=float)
        self.x_lo, self.v_lo, self.w_lo = np.zeros_like(self.x), np.zeros_like(self.v), np.zeros_like(self.w)
        self.coefficients, self.rotating = cdd.coefficients_dd(params), params.rotating
        self.clock, self.clock_lo, self.last_pair, self.next_pair = 0.0, 0.0, -1, -1
        self.buffer = buffer

    def advance(self, gap, budget):
        rows = self.buffer[:budget]
        code, m, self.clock, self.clock_lo, self.last_pair, self.next_pair = kdd3.advance_dd(
            self.x, self.x_lo, self.v, self.v_lo, self.w, self.w_lo, self.clock, self.clock_lo, self.last_pair,
            self.coefficients, self.rotating, gap, budget, rows)
        return int(code), int(m), rows[:int(m)]

    def relative(self):
        """``(dx, dv, w)`` relative to the central disk, differences taken word by word (hi - hi) + (lo - lo)."""
        c = 3 - self.last_pair - self.next_pair
        dx = (self.x - self.x[c]) + (self.x_lo - self.x_lo[c])
        dv = (self.v - self.v[c]) + (self.v_lo - self.v_lo[c])
        return dx, dv, self.w + self.w_lo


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

    def relative(self):
        """``(dx, dv, w)`` relative to the central disk, differences taken at the run's digits."""
        c = 3 - self.last_pair - self.next_pair
        with self.mp.workdps(self.digits):
            dx = np.array([[float(self.x[k][d] - self.x[c][d]) for d in range(2)] for k in range(3)])
            dv = np.array([[float(self.v[k][d] - self.v[c][d]) for d in range(2)] for k in range(3)])
        return dx, dv, np.array([float(a) for a in self.w])


def _run_rung(engine, gap: float, max_collisions: int) -> _RungRun:
    """Run ``engine`` to the gap SETTLE_DECADES above ``gap`` (A), then on to ``gap`` (B)."""
    gap_a = gap * 10.0 ** SETTLE_DECADES
    code, n_a, rows_a = engine.advance(gap_a, max_collisions)
    min_gap = float(np.nanmin(rows_a[:, COL_NEXT_GAP])) if rows_a.shape[0] else math.inf
    if code != codes.COLLAPSED:
        return _RungRun(code, n_a, min_gap)
    a = tail_state(*engine.relative(), engine.last_pair, engine.next_pair)
    code, k, rows_b = engine.advance(gap, max_collisions - n_a)
    if rows_b.shape[0]:
        min_gap = min(min_gap, float(np.nanmin(rows_b[:, COL_NEXT_GAP])))
    run = _RungRun(code, n_a + k, min_gap, a=a, k=k, alternating=_alternates(rows_b))
    if code == codes.COLLAPSED:
        run.b = tail_state(*engine.relative(), engine.last_pair, engine.next_pair)
    return run


def _residual(params: CollisionParams, run: _RungRun) -> float:
    """|B - M^k A| / |B| with M the linear map at B's frozen angle; NaN if the test cannot apply."""
    if run.a is None or run.b is None or run.k < MIN_SETTLE_COLLISIONS or not run.alternating:
        return math.nan
    (s_a, _), (s_b, theta) = run.a, run.b
    block, rows = _v_block(params, recursion_matrix(params, theta))
    predicted = np.linalg.matrix_power(block, run.k) @ s_a[list(rows)]
    target = s_b[list(rows)]
    norm = float(np.linalg.norm(target))
    return float(np.linalg.norm(target - predicted)) / norm if norm > 0 else math.nan


def _status_name(code: int) -> str:
    return (Status.MAX_COLLISIONS if code in CAP_STATUSES else Status.from_code(code)).value


def classify_candidate(params: CollisionParams, x, v, w, plan: VerifyPlan = VerifyPlan(), *, trial: int = -1,
                       trigger_theta: float = math.nan, buffer: np.ndarray | None = None) -> Verification:
    """The ladder's verdict on the three-disk initial condition ``(x, v, w)`` (float64 (3, 2), (3, 2), (3,), as
    the float64 engine received it) at ``params`` (see the module docstring for the rule).

    ``trigger_theta``: theta of the float64 trigger, for the region test's verdict ``trigger_theory``;
    ``buffer``: a reusable float64 (>= plan.max_collisions, NCOL) record array for the double-double rung.
    """
    trigger = analyse(params, min(trigger_theta, 180.0)).verdict if math.isfinite(trigger_theta) else ""
    used = []
    rungs = plan.rungs()
    last = None
    for index, (arithmetic, gap) in enumerate(rungs):
        top = index == len(rungs) - 1
        if arithmetic == DD:
            if buffer is None or buffer.shape[0] < plan.max_collisions:
                buffer = np.empty((plan.max_collisions, NCOL))
            engine = _DDRun(params, x, v, w, buffer)
        else:
            engine = _MPRun(params, x, v, w, int(arithmetic))
        used.append(str(arithmetic))
        run = _run_rung(engine, gap, plan.max_collisions)
        base = dict(trial=trial, status=_status_name(run.code), rungs="+".join(used), collisions=run.collisions,
                    min_gap=run.min_gap, trigger_theory=trigger)
        if run.code == codes.FLEW_APART:
            return Verification(verdict="false_alarm", **base)
        if run.code in CAP_STATUSES:
            return Verification(verdict="undecided", **base)
        if run.code != codes.COLLAPSED:  # precision lost: the next rung, if any
            last = Verification(verdict="undecided", **base)
            if top:
                return last
            continue
        theta = run.b[1]
        theory = analyse(params, min(theta, 180.0))
        moduli = np.sort(np.abs(np.asarray(theory.counted)))[::-1]
        detail = dict(theta_deg=theta, lam=theory.lam, theory=theory.verdict,
                      modulus_ratio=float(moduli[1] / moduli[0]) if moduli.size > 1 and moduli[0] > 0 else math.nan,
                      residual=_residual(params, run))
        settled = detail["residual"] <= SETTLE_RTOL
        separation, margin = predicted_separation(params, theta, run.b[0]) if settled else (-1, 0.0)
        if not theory.collapse_possible:
            return Verification(verdict="deep_transient", tie_collisions=separation, **base, **detail)
        if settled and separation >= 0:
            return Verification(verdict="deep_transient", tie_collisions=separation, **base, **detail)
        if settled and margin > detail["residual"]:
            return Verification(verdict="real", **base, **detail)
        last = Verification(verdict="undecided", **base, **detail)
        if top:
            return last
    return last
