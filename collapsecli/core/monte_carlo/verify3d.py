"""Verification of 3D candidate collapses (``probability --dim 3``) on the precision ladder, judged by the in-plane
block.

The rule is the 2D one (:mod:`collapsecli.core.monte_carlo.verify`, whose decision :func:`~collapsecli.core.
monte_carlo.verify._decide` is used unchanged): re-run the candidate from its exact float64 initial condition in
compiled double-double (:func:`collapsecli.kernels.three_body3d_dd.advance3d_dd`) to ``SETTLE_DECADES`` above the
threshold (state A), on to the threshold (state B), then measure the settling of the tail onto the linear map at
the frozen final angle and the map's prediction from B. The state is the in-plane ``(V^c, U^c, V^s, U^s)`` in
the plane of the three centres (:func:`tail_state3d`), and the map is the paper's 4x4 with I := q: normal
velocities live in the in-plane block alone, so the collapse condition is the in-plane one (the out-of-plane block
can neither make nor forbid a collapse, issue 24). The climbs go to mpmath (3D has no triple-double engine): the
rungs of :meth:`VerifyPlan.rungs` with triple-double replaced by mpmath at the digits the depth needs.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core import three_body3d as t3
from collapsecli.core.collision3d import cross3, dot3
from collapsecli.core.monte_carlo.verify import (ITERATED_COLLISIONS, MIN_SETTLE_COLLISIONS, SETTLE_DECADES,
                                                 Verification, VerifyPlan, _alternates, _decide, _modes_input,
                                                 _theory, _verdict_name, recursion_block)
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import MPMATH_LOCK, TD, digits_for_threshold
from collapsecli.kernels import monte_carlo3d as mk3
from collapsecli.kernels import status as codes
from collapsecli.kernels import verify as kv
from collapsecli.kernels.three_body import COL_NEXT_GAP


def tail_state3d(x, v, w, last_pair: int, next_pair: int, sqrt=math.sqrt) -> tuple[list, object]:
    """``([V^c, U^c, V^s, U^s], cos_theta)`` of a three-sphere state right after a collision, in the arithmetic of
    the inputs (three 3-lists each): collider ``last_pair``, spectator ``next_pair``, central ``3 - both``. With
    ``u = v_k - v_c - (w_c + w_k) x n`` the normal parts come from the velocities alone, ``V = (v_k - v_c).n``
    (DESIGN.md section 6, trap 1), the cross parts ``U`` from u."""
    central = 3 - last_pair - next_pair
    normals, dvs, us = [], [], []
    for k in (last_pair, next_pair):
        d = tuple(x[k][a] - x[central][a] for a in range(3))
        norm = sqrt(dot3(d, d))
        n = tuple(a / norm for a in d)
        dv = tuple(v[k][a] - v[central][a] for a in range(3))
        s = tuple(w[central][a] + w[k][a] for a in range(3))
        sxn = cross3(s, n)
        normals.append(n)
        dvs.append(dv)
        us.append(tuple(dv[a] - sxn[a] for a in range(3)))
    (nc, ns), (dvc, dvs_), (uc, us_) = normals, dvs, us
    return [dot3(dvc, nc), dot3(uc, ns), dot3(dvs_, ns), dot3(us_, nc)], -dot3(nc, ns)


class _Rung:
    """One verification run of a 3D candidate from its exact float64 initial condition (the state the float64
    engine received; no shift), in compiled double-double or in the mpmath twin at ``digits``."""

    #: Collisions per engine call (the record array of a call is this long; a run is a few hundred).
    CHUNK = 1024

    def __init__(self, params: CollisionParams, x, v, w, arithmetic, coefficients_dd=None):
        self.digits = arithmetic if isinstance(arithmetic, int) else None
        self.rotating = params.rotating
        self.last_pair, self.next_pair = -1, -1
        if self.digits is None:
            self.state = [np.array(a, dtype=float) for a in (x, v, w)]
            self.low = [np.zeros((3, 3)) for _ in range(3)]
            self.coefficients = cdd.coefficients_dd(params) if coefficients_dd is None else coefficients_dd
            self.clock = (0.0, 0.0)
        else:
            with mpmath.workdps(self.digits):
                self.state = [[[mpmath.mpf(float(a)) for a in row] for row in np.asarray(q, dtype=float)]
                              for q in (x, v, w)]
                self.coefficients = params.coefficients(mpmath.mpf)
                self.clock = mpmath.mpf(0)

    def advance(self, gap: float, budget: int):
        """Run until the criterion at ``gap`` (or another stop, or ``budget`` collisions): (code, collisions,
        record rows)."""
        pieces, done, code = [], 0, codes.RUNNING
        while code == codes.RUNNING and done < budget:
            n = min(self.CHUNK, budget - done)
            if self.digits is None:
                (x, v, w), (xl, vl, wl) = self.state, self.low
                record = np.zeros((n, t3.NCOL3))
                code, m, hi, lo, self.last_pair, self.next_pair = t3.kernel_dd.advance3d_dd(
                    x, xl, v, vl, w, wl, self.clock[0], self.clock[1], self.last_pair, self.coefficients,
                    self.rotating, gap, n, record)
                self.clock = (hi, lo)
                pieces.append(record[:int(m)])
            else:
                rows = []
                with mpmath.workdps(self.digits):
                    code, m, self.clock, self.last_pair, self.next_pair = t3.advance3d_twin(
                        *self.state, self.clock, self.last_pair, self.coefficients, self.rotating, mpmath.mpf(gap),
                        n, rows, mpmath.mpf)
                pieces.append(np.array([[float(a) for a in row] for row in rows]).reshape(-1, t3.NCOL3))
            code, done = int(code), done + int(m)
        return code, done, np.concatenate(pieces)

    def tail(self) -> tuple[np.ndarray, float]:
        """``((V^c, U^c, V^s, U^s), theta_deg)`` formed in the run's arithmetic, rounded to float64."""
        if self.digits is None:
            (x, v, w), (xl, vl, wl) = self.state, self.low
            out = t3.kernel_dd.tail_state_dd(x, xl, v, vl, w, wl, self.last_pair, self.next_pair)
            state, cos_theta = out[:4].copy(), float(out[4])
        else:
            with mpmath.workdps(self.digits):
                values, cos = tail_state3d(*self.state, self.last_pair, self.next_pair, mpmath.sqrt)
                state, cos_theta = np.array([float(q) for q in values]), float(cos)
        return state, math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


def measure3d(params: CollisionParams, x, v, w, arithmetic, gap: float, max_collisions: int,
              trigger_theta: float = math.nan, coefficients_dd=None) -> np.ndarray:
    """One rung (``'dd'`` or mpmath digits) on a 3D candidate: the measurements of the 2D
    :func:`collapsecli.core.monte_carlo.verify.measure_mp` as one row of :mod:`collapsecli.kernels.verify`'s
    ``OUT_*`` columns, with the in-plane state and block. ``coefficients_dd``: the rule's (3, 2) double-double
    coefficients if already computed (:func:`collapsecli.core.double_double.coefficients_dd`)."""
    out = np.full(kv.OUT_COLUMNS, math.nan)
    if math.isfinite(trigger_theta):
        out[kv.OUT_TRIGGER_CODE] = _theory(params, trigger_theta)[0]
    path = _Rung(params, x, v, w, arithmetic, coefficients_dd)
    code, n_a, rows_a = path.advance(gap * 10.0 ** SETTLE_DECADES, max_collisions)
    gaps = rows_a[:, COL_NEXT_GAP]
    least = float(np.nanmin(gaps)) if np.isfinite(gaps).any() else math.inf
    out[[kv.OUT_STATUS, kv.OUT_COLLISIONS, kv.OUT_MIN_GAP]] = code, n_a, least
    if code != codes.COLLAPSED:
        return out
    s_a, _ = path.tail()
    code, k, rows_b = path.advance(gap, max_collisions - n_a)
    if np.isfinite(rows_b[:, COL_NEXT_GAP]).any():
        least = min(least, float(np.nanmin(rows_b[:, COL_NEXT_GAP])))
    out[[kv.OUT_STATUS, kv.OUT_COLLISIONS, kv.OUT_MIN_GAP, kv.OUT_K]] = code, n_a + k, least, k
    out[kv.OUT_ALTERNATING] = float(_alternates(rows_b))
    if code != codes.COLLAPSED:
        return out
    s_b, theta = path.tail()
    out[kv.OUT_STATE:kv.OUT_STATE + 4] = s_b
    theory, lam, ratio = _theory(params, theta)
    out[[kv.OUT_THETA, kv.OUT_CODE, kv.OUT_LAM_RE, kv.OUT_LAM_IM, kv.OUT_MODULUS_RATIO]] = (
        theta, theory, lam.real, lam.imag, ratio)
    block, picked = recursion_block(params, theta)
    block = np.ascontiguousarray(block)
    p_a, p_b = np.ascontiguousarray(s_a[list(picked)]), np.ascontiguousarray(s_b[list(picked)])
    if k >= MIN_SETTLE_COLLISIONS and out[kv.OUT_ALTERNATING] == 1.0:
        out[kv.OUT_RESIDUAL] = kv.settling_residual(block, block.shape[0], k, p_a, p_b)
    out[[kv.OUT_SEPARATION, kv.OUT_MARGIN]] = kv.predict_approach(block, block.shape[0], p_b, ratio,
                                                                  ITERATED_COLLISIONS)
    return out


def rungs3d(plan: VerifyPlan) -> tuple:
    """The plan's rungs with triple-double (no 3D engine) replaced by mpmath at the depth's digits."""
    return tuple((digits_for_threshold(g) if a == TD else a, g) for a, g in plan.rungs())


def start3d(row: np.ndarray) -> tuple:
    """``(x, v, w)`` (each (3, 3)) of a 3D candidate row (CAND3_* columns)."""
    return (row[mk3.CAND3_X:mk3.CAND3_X + 9].reshape(3, 3), row[mk3.CAND3_V:mk3.CAND3_V + 9].reshape(3, 3),
            row[mk3.CAND3_W:mk3.CAND3_W + 9].reshape(3, 3))



def classify_rows3d(params: CollisionParams, rows: np.ndarray, plan: VerifyPlan = VerifyPlan(), *,
                    first_trial: int = 0) -> list[Verification]:
    """Verdicts ('real', 'deep_transient', 'false_alarm', 'undecided') of the 3D Monte Carlo kernel's candidate
    rows (K, CAND3_COLUMNS): each climbs the ladder only as far as its tail needs."""
    rows = np.atleast_2d(np.asarray(rows, dtype=float))
    rungs = rungs3d(plan)
    # mpmath's digits are one setting of the process and chunks verify in threads (local workers): everything that
    # may touch mpmath holds MPMATH_LOCK, as in 2D. A 3D rung is driven from Python and reads the linear theory
    # (whose modulus ties are decided at 50 digits), so the whole measurement holds it, the double-double one too.
    with MPMATH_LOCK:
        coefficients = cdd.coefficients_dd(params)
    verdicts = []
    for row in rows:
        trial = first_trial + int(row[mk3.CAND3_TRIAL])
        trigger_theta = float(row[mk3.CAND3_THETA])
        used, verdict, trigger = [], None, ""
        for step, (arithmetic, gap) in enumerate(rungs):
            used.append(str(arithmetic))
            with MPMATH_LOCK:
                measured = measure3d(params, *start3d(row), arithmetic, gap, plan.max_collisions,
                                     trigger_theta if step == 0 else math.nan, coefficients)
            with MPMATH_LOCK:
                if step == 0:
                    trigger = _verdict_name(params, int(measured[kv.OUT_TRIGGER_CODE]), trigger_theta)[1]
                verdict = _decide(params, measured, trial, "+".join(used), step == len(rungs) - 1, trigger,
                                  _modes_input(params, measured))
            if verdict is not None:
                break
        verdicts.append(verdict)
    return verdicts


def classify_candidate3d(params: CollisionParams, x, v, w, plan: VerifyPlan = VerifyPlan(), *, trial: int = 0,
                         trigger_theta: float = 90.0) -> Verification:
    """The ladder's verdict on one three-sphere initial condition (each (3, 3) float64)."""
    row = np.zeros(mk3.CAND3_COLUMNS)
    row[mk3.CAND3_TRIAL], row[mk3.CAND3_THETA] = trial, trigger_theta
    row[mk3.CAND3_X:mk3.CAND3_X + 9] = np.asarray(x, dtype=float).ravel()
    row[mk3.CAND3_V:mk3.CAND3_V + 9] = np.asarray(v, dtype=float).ravel()
    row[mk3.CAND3_W:mk3.CAND3_W + 9] = np.asarray(w, dtype=float).ravel()
    return classify_rows3d(params, row, plan)[0]


