"""Compiled verification of candidate collapses: the double-double rung of the ladder for a whole chunk at once.

For each candidate (a row of the Monte Carlo kernel's ``candidates`` array: trial, theta, collisions, exact float64
initial condition) :func:`verify_rows` runs the double-double three-body engine
(:func:`collapsecli.kernels.three_body_dd.advance_dd`) to the gap ``gap_a`` (state A), then on to ``gap_b``
(state B), and measures what the classification of :mod:`collapsecli.core.monte_carlo.verify` needs: the linear
theory's state ``(V^c, U^c, V^s, U^s)`` at A and B (:func:`tail_state_dd`), the frozen angle at B, the verdict code
and counted roots of the linear theory there and at the float64 trigger angle (:func:`collapsecli.kernels.linear.
point_code`), the settling residual ``|B - M^k A| / |B|`` (:func:`settling_residual`) and the linear map's
prediction from B (:func:`predict_approach`). The verdict rule itself stays in Python (core); the slow twins of
every function here are in that module and the tests hold them together.

The triple-double rung (the climb to ~1e-40) is :func:`verify_rows_td`: the same two-stage measurement with
:func:`collapsecli.kernels.three_body_td.advance_td` and :func:`tail_state_td`; both rungs share
:func:`_measure_tail` for everything after state B.

Output columns of ``out`` (float64, one row per candidate): see the ``OUT_*`` names.
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.linear import point_code
from collapsecli.kernels.monte_carlo import CAND_THETA, CAND_V, CAND_W, CAND_X
from collapsecli.kernels.three_body import COL_CENTRAL, COL_NEXT_GAP, COL_PAIR
from collapsecli.kernels.double_double import dd_add, dd_div, dd_mul, dd_sqrt, dd_sub
from collapsecli.kernels.three_body_dd import advance_dd
from collapsecli.kernels.three_body_td import advance_td
from collapsecli.kernels.triple_double import td_add, td_div, td_mul, td_sqrt, td_sub, td_to_float

#: Columns of ``out``: kernel status of the last stage, collisions, smallest next-collision gap, collisions from A
#: to B, 1.0 if they alternate around one central disk, frozen angle at B (degrees), linear verdict codes at B and
#: at the trigger angle, dominant root at B (real part, imaginary part), second-largest counted modulus over the
#: largest, settling residual, predicted separation (collisions; -1 none, -2 horizon reached), approach margin, and
#: the state (V^c, U^c, V^s, U^s) at B in OUT_STATE .. OUT_STATE + 3.
OUT_STATUS = 0
OUT_COLLISIONS = 1
OUT_MIN_GAP = 2
OUT_K = 3
OUT_ALTERNATING = 4
OUT_THETA = 5
OUT_CODE = 6
OUT_TRIGGER_CODE = 7
OUT_LAM_RE = 8
OUT_LAM_IM = 9
OUT_MODULUS_RATIO = 10
OUT_RESIDUAL = 11
OUT_SEPARATION = 12
OUT_MARGIN = 13
OUT_STATE = 14
OUT_COLUMNS = 18

#: predict_approach: the state's direction has stopped changing when one step moves it by less than this
#: (unit vectors; the remaining change is bounded by DIRECTION_TOL * rho / (1 - rho), rho = |lambda_2 / lambda_1|).
DIRECTION_TOL = 1e-13
#: predict_approach returns this when neither a separation nor a fixed direction was reached within its horizon.
HORIZON_REACHED = -2


@kernel
def recursion_matrix(r, eta, inertia, cos_theta, m):
    """Fill ``m`` (4, 4) with the paper's map of (V^c, U^c, V^s, U^s) over one collision (twin:
    :func:`collapsecli.core.linear_recursion.recursion_matrix_generic`, same operations)."""
    a_n = (1.0 + r) / 2
    a_t = inertia * (1.0 - eta) / (2 * (inertia + 1.0))
    b_w = (1.0 - eta) / (2 * (inertia + 1.0))
    m[:, :] = 0.0
    m[0, 0] = (a_n - a_t) * cos_theta
    m[0, 1] = -a_t
    m[0, 2] = 1.0
    m[1, 0] = -a_n + b_w * cos_theta
    m[1, 1] = b_w
    m[1, 3] = 1.0
    m[2, 0] = -r
    m[3, 0] = (r + eta) * cos_theta
    m[3, 1] = eta


@kernel
def v_block(m, smooth, block):
    """The part of the map that drives V^c into ``block`` (4, 4); returns its size: 4, or 2 at eta = 1 (``smooth``:
    the (V^c, V^s) rows and columns; the tangential modes +-1 decouple and never reach V^c)."""
    if not smooth:
        block[:, :] = m
        return 4
    block[0, 0] = m[0, 0]
    block[0, 1] = m[0, 2]
    block[1, 0] = m[2, 0]
    block[1, 1] = m[2, 2]
    return 2


@kernel
def _pick(s, smooth, out):
    """The components of the state ``s`` (4,) that ``v_block`` keeps, into ``out``."""
    if smooth:
        out[0] = s[0]
        out[1] = s[2]
    else:
        out[:4] = s


@kernel
def tail_state_dd(x, x_lo, v, v_lo, w, w_lo, last_pair, next_pair, s):
    """Fill ``s`` (4,) with (V^c, U^c, V^s, U^s) right after a collision and return theta (degrees); collider disk
    ``last_pair``, spectator ``next_pair``. Everything in double-double, rounded to float64 at the end: near a
    collapse the contact velocity u = (v_k - v_c) - (w_c + w_k) t is the small difference of two terms of
    order the disks' rolling speed, which float64 would resolve only to ~1e-17 (twin: the generic
    ``core.monte_carlo.verify.tail_state_generic`` in mpmath)."""
    c = 3 - last_pair - next_pair
    n = np.empty((2, 2, 2))  # side, component, (hi, lo)
    u = np.empty((2, 2, 2))
    for side in range(2):
        disk = last_pair if side == 0 else next_pair
        dxh, dxl = dd_sub(x[disk, 0], x_lo[disk, 0], x[c, 0], x_lo[c, 0])
        dyh, dyl = dd_sub(x[disk, 1], x_lo[disk, 1], x[c, 1], x_lo[c, 1])
        xxh, xxl = dd_mul(dxh, dxl, dxh, dxl)
        yyh, yyl = dd_mul(dyh, dyl, dyh, dyl)
        sqh, sql = dd_add(xxh, xxl, yyh, yyl)
        normh, norml = dd_sqrt(sqh, sql)
        nxh, nxl = dd_div(dxh, dxl, normh, norml)
        nyh, nyl = dd_div(dyh, dyl, normh, norml)
        spinh, spinl = dd_add(w[c], w_lo[c], w[disk], w_lo[disk])
        dvxh, dvxl = dd_sub(v[disk, 0], v_lo[disk, 0], v[c, 0], v_lo[c, 0])
        dvyh, dvyl = dd_sub(v[disk, 1], v_lo[disk, 1], v[c, 1], v_lo[c, 1])
        # t = (-n_y, n_x): u_x = dv_x + spin n_y, u_y = dv_y - spin n_x
        rxh, rxl = dd_mul(spinh, spinl, nyh, nyl)
        ryh, ryl = dd_mul(spinh, spinl, nxh, nxl)
        uxh, uxl = dd_add(dvxh, dvxl, rxh, rxl)
        uyh, uyl = dd_sub(dvyh, dvyl, ryh, ryl)
        n[side, 0, 0], n[side, 0, 1], n[side, 1, 0], n[side, 1, 1] = nxh, nxl, nyh, nyl
        u[side, 0, 0], u[side, 0, 1], u[side, 1, 0], u[side, 1, 1] = uxh, uxl, uyh, uyl
    for index in range(4):  # (u side, n side): V^c = u^c.n^c, U^c = u^c.n^s, V^s = u^s.n^s, U^s = u^s.n^c
        a = 0 if index < 2 else 1
        b = 0 if index == 0 or index == 3 else 1
        qxh, qxl = dd_mul(u[a, 0, 0], u[a, 0, 1], n[b, 0, 0], n[b, 0, 1])
        qyh, qyl = dd_mul(u[a, 1, 0], u[a, 1, 1], n[b, 1, 0], n[b, 1, 1])
        ph, pl = dd_add(qxh, qxl, qyh, qyl)
        s[index] = ph + pl
    cos_theta = -((n[0, 0, 0] * n[1, 0, 0]) + (n[0, 1, 0] * n[1, 1, 0]))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


@kernel
def settling_residual(block, size, k, s_a, s_b):
    """|s_b - block^k s_a| / |s_b| over the first ``size`` components (vectors already picked by ``_pick``)."""
    p = s_a[:size].copy()
    q = np.empty(size)
    for _ in range(k):
        for i in range(size):
            acc = 0.0
            for j in range(size):
                acc += block[i, j] * p[j]
            q[i] = acc
        p[:] = q
    diff = 0.0
    norm = 0.0
    for i in range(size):
        diff += (s_b[i] - p[i]) ** 2
        norm += s_b[i] ** 2
    if norm == 0.0:
        return math.nan
    return math.sqrt(diff / norm)


@kernel
def predict_approach(block, size, s0, rho, limit):
    """Follow the linear map ``block`` from the state ``s0`` (picked): ``(k, margin)``.

    ``k`` >= 1: the first collision with V^c_k >= 0 (the pair does not approach: separation; margin 0). -1: the
    state's direction settled (one step moves the unit vector by < DIRECTION_TOL, and the change still to come,
    bounded by DIRECTION_TOL rho / (1 - rho) with ``rho`` = |lambda_2 / lambda_1|, is below half the margin)
    while approaching: it approaches for ever. HORIZON_REACHED: neither within ``limit`` collisions.
    ``margin`` = min_k (-V^c_k / |s_k|): a relative error of the state below it cannot change the sign of V^c.
    """
    s = s0[:size].copy()
    t = np.empty(size)
    norm = 0.0
    for i in range(size):
        norm += s[i] * s[i]
    norm = math.sqrt(norm)
    if norm == 0.0:
        return HORIZON_REACHED, 0.0
    s /= norm
    if s[0] >= 0.0:
        return 0, 0.0
    margin = -s[0]
    tail = rho / (1.0 - rho) if rho < 1.0 else math.inf
    for k in range(1, limit + 1):
        norm = 0.0
        for i in range(size):
            acc = 0.0
            for j in range(size):
                acc += block[i, j] * s[j]
            t[i] = acc
            norm += acc * acc
        norm = math.sqrt(norm)
        if norm == 0.0:
            return HORIZON_REACHED, 0.0
        change = 0.0
        for i in range(size):
            t[i] /= norm
            change += (t[i] - s[i]) ** 2
        s[:] = t
        if s[0] >= 0.0:
            return k, 0.0
        margin = min(margin, -s[0])
        if math.sqrt(change) < DIRECTION_TOL and DIRECTION_TOL * tail < 0.5 * margin:
            return -1, margin
    return HORIZON_REACHED, margin


@kernel
def _alternating(record, first, stop):
    """1.0 if rows first..stop-1 of ``record`` alternate between two pairs around one central disk, else 0.0."""
    if stop <= first:
        return 0.0
    central = record[first, COL_CENTRAL]
    for i in range(first, stop):
        if record[i, COL_CENTRAL] != central or record[i, COL_PAIR] == central:
            return 0.0
        if i > first and record[i, COL_PAIR] == record[i - 1, COL_PAIR]:
            return 0.0
    return 1.0


@kernel
def verify_rows(rows, coefficients, rotating, r, eta, inertia, tie_rtol, gap_a, gap_b, max_collisions, limit,
                record, out):
    """The double-double rung for every row of ``rows`` (K, CAND_COLUMNS); results into ``out`` (K, OUT_COLUMNS).

    ``coefficients``: (3, 2) double-double rule (``core.double_double.coefficients_dd``); ``record``: a work array
    (>= max_collisions, NCOL); ``limit``: collisions :func:`predict_approach` follows at most.
    """
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    x_lo = np.empty((3, 2))
    v_lo = np.empty((3, 2))
    w_lo = np.empty(3)
    s_a = np.empty(4)
    s_b = np.empty(4)
    p_a = np.empty(4)
    p_b = np.empty(4)
    m = np.empty((4, 4))
    block = np.empty((4, 4))
    wr = np.empty(4)
    wi = np.empty(4)
    smooth = not rotating
    for c in range(rows.shape[0]):
        for k in range(3):
            x[k, 0] = rows[c, CAND_X + 2 * k]
            x[k, 1] = rows[c, CAND_X + 2 * k + 1]
            v[k, 0] = rows[c, CAND_V + 2 * k]
            v[k, 1] = rows[c, CAND_V + 2 * k + 1]
            w[k] = rows[c, CAND_W + k]
        x_lo[:, :] = 0.0
        v_lo[:, :] = 0.0
        w_lo[:] = 0.0
        out[c, :] = math.nan
        trigger_code, _, _ = point_code(r, eta, math.cos(math.radians(min(rows[c, CAND_THETA], 180.0))), inertia,
                                        tie_rtol, wr, wi)
        out[c, OUT_TRIGGER_CODE] = trigger_code
        status, n_a, clock, clock_lo, last, nxt = advance_dd(x, x_lo, v, v_lo, w, w_lo, 0.0, 0.0, -1, coefficients,
                                                             rotating, gap_a, max_collisions, record, False)
        least = math.inf
        for i in range(n_a):
            least = min(least, record[i, COL_NEXT_GAP])
        out[c, OUT_STATUS] = status
        out[c, OUT_COLLISIONS] = n_a
        out[c, OUT_MIN_GAP] = least
        if status != st.COLLAPSED:
            continue
        tail_state_dd(x, x_lo, v, v_lo, w, w_lo, last, nxt, s_a)
        status, k_ab, clock, clock_lo, last, nxt = advance_dd(x, x_lo, v, v_lo, w, w_lo, clock, clock_lo, last,
                                                              coefficients, rotating, gap_b, max_collisions - n_a,
                                                              record, False)
        for i in range(k_ab):
            least = min(least, record[i, COL_NEXT_GAP])
        out[c, OUT_STATUS] = status
        out[c, OUT_COLLISIONS] = n_a + k_ab
        out[c, OUT_MIN_GAP] = least
        out[c, OUT_K] = k_ab
        out[c, OUT_ALTERNATING] = _alternating(record, 0, k_ab)
        if status != st.COLLAPSED:
            continue
        theta = tail_state_dd(x, x_lo, v, v_lo, w, w_lo, last, nxt, s_b)
        _measure_tail(out[c], r, eta, inertia, tie_rtol, smooth, theta, k_ab, s_a, s_b, limit, m, block, wr, wi,
                      p_a, p_b)


@kernel
def _measure_tail(row, r, eta, inertia, tie_rtol, smooth, theta, k_ab, s_a, s_b, limit, m, block, wr, wi, p_a,
                  p_b):
    """The measurements at state B of one candidate into its ``out`` row (frozen angle ``theta`` in degrees,
    states ``s_a``, ``s_b`` (4,) at A and B, ``k_ab`` collisions between them); the rest are work arrays."""
    row[OUT_STATE:OUT_STATE + 4] = s_b
    cos_theta = math.cos(math.radians(theta))
    row[OUT_THETA] = theta
    code, n_roots, top = point_code(r, eta, cos_theta, inertia, tie_rtol, wr, wi)
    row[OUT_CODE] = code
    row[OUT_LAM_RE] = wr[top]
    row[OUT_LAM_IM] = wi[top]
    largest = math.hypot(wr[top], wi[top])
    second = 0.0
    for j in range(n_roots):
        if j != top:
            second = max(second, math.hypot(wr[j], wi[j]))
    ratio = second / largest if largest > 0.0 else math.nan
    row[OUT_MODULUS_RATIO] = ratio
    recursion_matrix(r, eta, inertia, cos_theta, m)
    size = v_block(m, smooth, block)
    _pick(s_a, smooth, p_a)
    _pick(s_b, smooth, p_b)
    if k_ab >= 2 and row[OUT_ALTERNATING] == 1.0:
        row[OUT_RESIDUAL] = settling_residual(block, size, k_ab, p_a, p_b)
    separation, margin = predict_approach(block, size, p_b, ratio, limit)
    row[OUT_SEPARATION] = separation
    row[OUT_MARGIN] = margin


@kernel
def tail_state_td(x, v, w, last_pair, next_pair, s):
    """:func:`tail_state_dd` in triple-double (state arrays with the words in a last axis of 3, as
    :func:`collapsecli.kernels.three_body_td.advance_td` keeps them): fills ``s`` (4,), returns theta (degrees)."""
    c = 3 - last_pair - next_pair
    n = np.empty((2, 2, 3))  # side, component, word
    u = np.empty((2, 2, 3))
    for side in range(2):
        disk = last_pair if side == 0 else next_pair
        dx = td_sub(_td(x, disk, 0), _td(x, c, 0))
        dy = td_sub(_td(x, disk, 1), _td(x, c, 1))
        norm = td_sqrt(td_add(td_mul(dx, dx), td_mul(dy, dy)))
        nx = td_div(dx, norm)
        ny = td_div(dy, norm)
        spin = td_add((w[c, 0], w[c, 1], w[c, 2]), (w[disk, 0], w[disk, 1], w[disk, 2]))
        # t = (-n_y, n_x): u_x = dv_x + spin n_y, u_y = dv_y - spin n_x
        ux = td_add(td_sub(_td(v, disk, 0), _td(v, c, 0)), td_mul(spin, ny))
        uy = td_sub(td_sub(_td(v, disk, 1), _td(v, c, 1)), td_mul(spin, nx))
        for k in range(3):
            n[side, 0, k] = nx[k]
            n[side, 1, k] = ny[k]
            u[side, 0, k] = ux[k]
            u[side, 1, k] = uy[k]
    for index in range(4):  # (u side, n side) as in tail_state_dd
        a = 0 if index < 2 else 1
        b = 0 if index == 0 or index == 3 else 1
        q = td_add(td_mul((u[a, 0, 0], u[a, 0, 1], u[a, 0, 2]), (n[b, 0, 0], n[b, 0, 1], n[b, 0, 2])),
                   td_mul((u[a, 1, 0], u[a, 1, 1], u[a, 1, 2]), (n[b, 1, 0], n[b, 1, 1], n[b, 1, 2])))
        s[index] = td_to_float(q)
    cos_theta = -((n[0, 0, 0] * n[1, 0, 0]) + (n[0, 1, 0] * n[1, 1, 0]))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


@kernel(inline="always")
def _td(a, k, d):
    return a[k, d, 0], a[k, d, 1], a[k, d, 2]


@kernel
def verify_rows_td(rows, coefficients, rotating, r, eta, inertia, tie_rtol, gap_a, gap_b, max_collisions, limit,
                   record, out):
    """The triple-double rung (the climb to ~1e-40) for every row of ``rows``: as :func:`verify_rows`, with
    :func:`collapsecli.kernels.three_body_td.advance_td` and ``coefficients`` (3, 3) (rows a_n, a_t, b_w; words)."""
    x = np.empty((3, 2, 3))
    v = np.empty((3, 2, 3))
    w = np.empty((3, 3))
    s_a = np.empty(4)
    s_b = np.empty(4)
    p_a = np.empty(4)
    p_b = np.empty(4)
    m = np.empty((4, 4))
    block = np.empty((4, 4))
    wr = np.empty(4)
    wi = np.empty(4)
    smooth = not rotating
    for c in range(rows.shape[0]):
        x[:, :, :] = 0.0
        v[:, :, :] = 0.0
        w[:, :] = 0.0
        for k in range(3):
            x[k, 0, 0] = rows[c, CAND_X + 2 * k]
            x[k, 1, 0] = rows[c, CAND_X + 2 * k + 1]
            v[k, 0, 0] = rows[c, CAND_V + 2 * k]
            v[k, 1, 0] = rows[c, CAND_V + 2 * k + 1]
            w[k, 0] = rows[c, CAND_W + k]
        out[c, :] = math.nan
        trigger_code, _, _ = point_code(r, eta, math.cos(math.radians(min(rows[c, CAND_THETA], 180.0))), inertia,
                                        tie_rtol, wr, wi)
        out[c, OUT_TRIGGER_CODE] = trigger_code
        status, n_a, clock, last, nxt = advance_td(x, v, w, (0.0, 0.0, 0.0), -1, coefficients, rotating, gap_a,
                                                   max_collisions, record)
        least = math.inf
        for i in range(n_a):
            least = min(least, record[i, COL_NEXT_GAP])
        out[c, OUT_STATUS] = status
        out[c, OUT_COLLISIONS] = n_a
        out[c, OUT_MIN_GAP] = least
        if status != st.COLLAPSED:
            continue
        tail_state_td(x, v, w, last, nxt, s_a)
        status, k_ab, clock, last, nxt = advance_td(x, v, w, clock, last, coefficients, rotating, gap_b,
                                                    max_collisions - n_a, record)
        for i in range(k_ab):
            least = min(least, record[i, COL_NEXT_GAP])
        out[c, OUT_STATUS] = status
        out[c, OUT_COLLISIONS] = n_a + k_ab
        out[c, OUT_MIN_GAP] = least
        out[c, OUT_K] = k_ab
        out[c, OUT_ALTERNATING] = _alternating(record, 0, k_ab)
        if status != st.COLLAPSED:
            continue
        theta = tail_state_td(x, v, w, last, nxt, s_b)
        _measure_tail(out[c], r, eta, inertia, tie_rtol, smooth, theta, k_ab, s_a, s_b, limit, m, block, wr, wi,
                      p_a, p_b)
