"""Monte Carlo trial loop of three-body collapse (float64, numba): sample, run, count — one chunk per call.

A chunk is ``n_trials`` consecutive trials drawn from one ``numpy.random.Generator`` (the caller seeds it from
``numpy.random.SeedSequence``; numba draws the same numbers from it as numpy does). Each trial

1. samples the default initial condition (:func:`sample_initial_condition`; recipe in
   :mod:`collapsecli.core.trials`),
2. looks for the first collision of the fresh state (the engine's own search; most trials have none and end
   here as FLEW_APART with 0 collisions, exactly what the engine would return), else runs the three-body engine
   :func:`collapsecli.kernels.three_body.advance` once (as :func:`~collapsecli.kernels.three_body.advance_from`,
   from that first event), from clock 0 with no previous collision, until the disks fly apart, collapse (separation criterion), lose precision or use up the
   collision cap (the engine then returns RUNNING, counted here as MAX_COLLISIONS),
3. adds its outcome, its number of collisions and, for a collapse, the angle theta at the central disk to the
   chunk's tallies, and notes the first ``candidates.shape[0]`` collapses (trial index, theta, collisions) so that
   they can be reproduced (:func:`skip_trials`) and re-run in extended precision.

Nothing is allocated per trial and the outputs have fixed shapes, so memory does not depend on ``n_trials``.
The slow twin of this loop is :func:`collapsecli.core.monte_carlo.chunks.run_trials_twin`. The index layout of the
outputs (status codes, histogram bins, candidate columns) stays in the kernel layer and in
:mod:`collapsecli.core.monte_carlo.chunks`, which names it for everything above.
"""

import math

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.jit import NO_REFCOUNT, kernel
from collapsecli.kernels.random_stream import standard_normal, uniform
from collapsecli.kernels.collision import collision_time
from collapsecli.kernels.three_body import (MISS_MARGIN, NCOL, _next_event, advance_from, collapse_geometry,
                                           pair_disks)

#: Collision-count histogram: counts 0 .. EXACT_BINS - 1 get one bin each; above, one bin per power of two
#: [2^k, 2^(k+1)) for k = log2(EXACT_BINS) .. 62. Bin edges: :func:`collision_bin_edges`.
EXACT_BINS = 64
_EXACT_LOG2 = 6  # log2(EXACT_BINS)
COLLISION_BINS = EXACT_BINS + (63 - _EXACT_LOG2)

#: theta histogram of collapses: THETA_BIN_DEG-degree bins over [0, THETA_MAX_DEG]. Two disks touching the
#: central one cannot overlap each other, so theta <= 120 degrees; at a finite gap theta may exceed 120 by a
#: hair, and such values are counted in the last bin.
THETA_BIN_DEG = 10.0
THETA_MAX_DEG = 120.0
THETA_BINS = 12

#: Columns of the ``candidates`` array: the trial's index in the chunk, the collapse's theta (degrees) and
#: collision count, then the trial's exact float64 initial condition as the engine received it (x row by row in
#: columns CAND_X .. CAND_X + 5, v likewise from CAND_V, the three spins from CAND_W), so that a candidate is
#: re-run in extended precision without replaying its chunk (:func:`skip_trials` reproduces it too, slowly).
CAND_TRIAL = 0
CAND_THETA = 1
CAND_COLLISIONS = 2
CAND_X = 3
CAND_V = 9
CAND_W = 15
CAND_COLUMNS = 18

#: Size of the ``counts`` array: one slot per kernel status code (codes 0..7 of kernels/status.py).
N_STATUS = 8


def collision_bin_edges() -> np.ndarray:
    """Lower edges of the collision-count bins (int64, shape (COLLISION_BINS,)); bin b holds edges[b] <= n < edges[b+1]."""
    exact = np.arange(EXACT_BINS, dtype=np.int64)
    powers = np.array([1 << k for k in range(_EXACT_LOG2, 63)], dtype=np.int64)
    return np.concatenate([exact, powers])


@kernel
def collision_bin(n):
    """Bin of a collision count ``n >= 0`` (see :data:`EXACT_BINS`)."""
    if n < EXACT_BINS:
        return n
    k = 0
    m = n
    while m > 1:
        m >>= 1
        k += 1
    return EXACT_BINS + k - _EXACT_LOG2


@kernel
def theta_bin(theta_deg):
    """Bin of an angle in degrees (:data:`THETA_BIN_DEG` wide; values >= 120 go to the last bin)."""
    b = int(theta_deg // THETA_BIN_DEG)
    if b < 0:
        return 0
    if b >= THETA_BINS:
        return THETA_BINS - 1
    return b


@kernel
def sample_initial_condition(rng, side, spin_scale, rotating, x, v, w):
    """Draw one default initial condition into ``x`` (3, 2), ``v`` (3, 2), ``w`` (3,); return the number of draws.

    Positions: centres uniform in the square [0, side)^2, drawn in the order x0, y0, x1, y1, x2, y2; the whole
    configuration is drawn again while any pair overlaps (centre distance < 2). Velocities: standard normal per
    component, order vx0, vy0, vx1, ...; spins (only if ``rotating``): ``spin_scale`` times a standard normal
    (spin_scale = 1/sqrt(I): variance 1/I, equipartition). Then the centre of mass is moved to the origin and
    its velocity subtracted (spins are left as drawn). Without ``rotating`` no spin is drawn and ``w`` is zero.
    """
    draws = 0
    while True:
        draws += 1
        for k in range(3):
            x[k, 0] = side * rng.random()
            x[k, 1] = side * rng.random()
        clear = True
        for i in range(3):
            for j in range(i + 1, 3):
                dx = x[j, 0] - x[i, 0]
                dy = x[j, 1] - x[i, 1]
                if dx * dx + dy * dy < 4.0:
                    clear = False
        if clear:
            break
    for k in range(3):
        v[k, 0] = rng.standard_normal()
        v[k, 1] = rng.standard_normal()
    for k in range(3):
        w[k] = spin_scale * rng.standard_normal() if rotating else 0.0
    for d in range(2):
        mean_x = (x[0, d] + x[1, d] + x[2, d]) / 3.0
        mean_v = (v[0, d] + v[1, d] + v[2, d]) / 3.0
        for k in range(3):
            x[k, d] -= mean_x
            v[k, d] -= mean_v
    return draws


@kernel
def skip_trials(rng, n_skip, side, spin_scale, rotating):
    """Advance ``rng`` past ``n_skip`` initial conditions (to reproduce a later trial of the same chunk)."""
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    for _ in range(n_skip):
        sample_initial_condition(rng, side, spin_scale, rotating, x, v, w)


@kernel(inline="always")
def _may_hit(dx, dy, dvx, dvy):
    """1 unless the engine's screen (:func:`collapsecli.kernels.three_body._screened_time`) certainly rules the pair
    out (receding, b >= 0, or missing by far more than round-off), else 0: both tests formed without a branch."""
    b = dx * dvx + dy * dvy
    speed2 = dvx * dvx + dvy * dvy
    c = dx * dx + dy * dy - 4.0
    return np.int64((b < 0.0) & (b * b - speed2 * c >= -MISS_MARGIN * speed2 * (abs(c) + 8.0)))


@kernel(inline="always")
def _first_event(x, v):
    """``_next_event(x, v, -1)`` of a fresh trial, bit for bit: the earliest pair collision ``(pair, dt)`` or
    ``(-1, inf)``. The engine's search takes two data-dependent branches per pair (receding? missing by far?), each
    as likely one way as the other on a fresh trial and so mispredicted about half of the time; here the three
    pairs' screens are formed without branches into one mask, and only the pairs it leaves (none, in the 54% of
    trials that fly apart at once) get the exact :func:`collision_time`, as in the engine's search."""
    mask = 0
    for k in range(3):
        i, j = pair_disks(k)
        mask |= _may_hit(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], v[j, 0] - v[i, 0], v[j, 1] - v[i, 1]) << k
    best = math.inf
    best_pair = -1
    if mask == 0:
        return best_pair, best
    for k in range(3):
        if (mask >> k) & 1:
            i, j = pair_disks(k)
            t = collision_time(x[j, 0] - x[i, 0], x[j, 1] - x[i, 1], v[j, 0] - v[i, 0], v[j, 1] - v[i, 1])
            if t < best:
                best = t
                best_pair = k
    return best_pair, best


@kernel(inline="always")
def _run_and_tally(trial, x, v, w, start, p, dt, a_n, a_t, b_w, rotating, gap_threshold, max_collisions, record,
                   counts, collision_hist, theta_hist, candidates, collapses):
    """Run the engine from the screened first event ``(p, dt)`` of a trial whose initial condition is in ``start``
    (CAND_* columns), add the outcome to the tallies; returns ``(collapses, collisions)``."""
    status, n, _, last_pair, next_pair = advance_from(x, v, w, 0.0, -1, p, dt, a_n, a_t, b_w, rotating,
                                                      gap_threshold, max_collisions, record)
    if status == st.RUNNING:
        status = st.MAX_COLLISIONS
    counts[status] += 1
    collision_hist[status, collision_bin(n)] += 1
    if status == st.COLLAPSED:
        _, theta = collapse_geometry(x, last_pair, next_pair)
        theta_hist[theta_bin(theta)] += 1
        if collapses < candidates.shape[0]:
            candidates[collapses, CAND_TRIAL] = trial
            candidates[collapses, CAND_THETA] = theta
            candidates[collapses, CAND_COLLISIONS] = n
            for col in range(CAND_X, CAND_COLUMNS):  # element by element: a slice would need reference counting
                candidates[collapses, col] = start[col]
        collapses += 1
    return collapses, n


@kernel(inline="always")
def _work_arrays():
    """The trial loops' work arrays: x, v (3, 2), w (3,), an empty record (0, NCOL), start (CAND_COLUMNS,)."""
    return np.empty((3, 2)), np.empty((3, 2)), np.zeros(3), np.empty((0, NCOL)), np.zeros(CAND_COLUMNS)


@kernel(inline="always")
def _count_flew_apart(counts, collision_hist):
    """Tally a trial with no pair on a collision course: the engine would return FLEW_APART after 0 collisions."""
    counts[st.FLEW_APART] += 1
    collision_hist[st.FLEW_APART, 0] += 1


@kernel(inline="always")
def _keep_start(x, v, w, start):
    """Copy the initial condition into ``start`` (CAND_X, CAND_V, CAND_W columns), kept until we know whether
    the trial is a candidate."""
    for k in range(3):
        start[CAND_X + 2 * k] = x[k, 0]
        start[CAND_X + 2 * k + 1] = x[k, 1]
        start[CAND_V + 2 * k] = v[k, 0]
        start[CAND_V + 2 * k + 1] = v[k, 1]
        start[CAND_W + k] = w[k]


@kernel
def run_trials(rng, n_trials, side, spin_scale, a_n, a_t, b_w, rotating, gap_threshold, max_collisions,
               counts, collision_hist, theta_hist, candidates):
    """Run ``n_trials`` trials of stream ``disks2d/1`` and add their tallies to the output arrays (which the
    caller zeroes).

    Inputs: ``rng`` the chunk's numpy Generator (advanced in place); ``side`` of the placement square (units of
    R); ``spin_scale`` = 1/sqrt(I), the spins' standard deviation; ``(a_n, a_t, b_w)`` the collision rule's
    coefficients (:meth:`collapsecli.core.params.CollisionParams.coefficients`); ``rotating`` False for eta = 1
    (no spins drawn or used); ``gap_threshold`` the separation criterion (units of R); ``max_collisions`` the cap
    of one trial (>= 1). Outputs, float64/int64 arrays written in place:

    counts : int64 (N_STATUS,)                       trials per outcome, indexed by status code
    collision_hist : int64 (N_STATUS, COLLISION_BINS) collisions per trial, one histogram per outcome
    theta_hist : int64 (THETA_BINS,)                 collapses per 10-degree bin of theta at the central disk
    candidates : float64 (K, CAND_COLUMNS)           the first K collapses: trial index in the chunk, theta,
                                                     collisions, initial x, v, w (columns CAND_*)

    Returns ``(collapses, total_collisions, position_draws)``.
    """
    x, v, w, record, start = _work_arrays()
    collapses = 0
    total_collisions = 0
    draws = 0
    for trial in range(n_trials):
        draws += sample_initial_condition(rng, side, spin_scale, rotating, x, v, w)
        p, dt = _first_event(x, v)  # the engine's first search, done here to screen the trial
        if p < 0:  # no pair on a collision course: the engine would return FLEW_APART after 0 collisions
            _count_flew_apart(counts, collision_hist)
            continue
        _keep_start(x, v, w, start)
        collapses, n = _run_and_tally(trial, x, v, w, start, p, dt, a_n, a_t, b_w, rotating, gap_threshold,
                                      max_collisions, record, counts, collision_hist, theta_hist, candidates,
                                      collapses)
        total_collisions += n
    return collapses, total_collisions, draws


#: The velocities of stream ``disks2d/2`` in the centre-of-mass frame: per component, ``v = g1 e1 + g2 e2`` with
#: g1, g2 standard normals and e1 = (1, -1, 0)/sqrt(2), e2 = (1, 1, -2)/sqrt(6) an orthonormal basis of the
#: plane sum(v) = 0. The covariance is e1 e1^T + e2 e2^T = 1 - J/3 (J the all-ones matrix), that of three
#: standard normals minus their mean: the same Gaussian law with two draws instead of three.
_E1 = 1.0 / math.sqrt(2.0)
_E2 = 1.0 / math.sqrt(6.0)


@kernel(inline="always")
def sample_start_v2(a, b, c, counter, side, x, v):
    """Positions and centre-of-mass velocities of one trial of stream ``disks2d/2`` (no spins: see
    :func:`draw_spins_v2`) into ``x``, ``v`` (3, 2); returns ``(position_draws, a, b, c, counter)``, the SFC64
    state advanced (:mod:`collapsecli.kernels.random_stream`).

    Positions: uniform in [0, side)^2 in the order x0, y0, x1, y1, then x2, y2; an attempt stops as soon as a pair
    overlaps (centre distance < 2): disks 0 and 1 before disk 2 is drawn, then disk 2 against both. Every attempt
    uses fresh draws and the accepted one has all three pairs clear, so the accepted configuration is uniform on
    the clear set, as the redraw of the whole configuration in ``disks2d/1``; only unused draws are saved.
    Velocities: per component (x, then y) two normals g1, g2, ``v = g1 e1 + g2 e2`` (see :data:`_E1`). Then the
    centre of mass of the positions is moved to the origin.
    """
    draws = 0
    while True:
        draws += 1
        for k in range(4):  # x0, y0, x1, y1
            u, a, b, c, counter = uniform(a, b, c, counter)
            x[k // 2, k % 2] = side * u
        dx = x[1, 0] - x[0, 0]
        dy = x[1, 1] - x[0, 1]
        if dx * dx + dy * dy < 4.0:
            continue
        for d in range(2):  # x2, y2
            u, a, b, c, counter = uniform(a, b, c, counter)
            x[2, d] = side * u
        dx = x[2, 0] - x[0, 0]
        dy = x[2, 1] - x[0, 1]
        ex = x[2, 0] - x[1, 0]
        ey = x[2, 1] - x[1, 1]
        if dx * dx + dy * dy >= 4.0 and ex * ex + ey * ey >= 4.0:
            break
    for d in range(2):
        g1, a, b, c, counter = standard_normal(a, b, c, counter)
        g2, a, b, c, counter = standard_normal(a, b, c, counter)
        v[0, d] = g1 * _E1 + g2 * _E2
        v[1, d] = g2 * _E2 - g1 * _E1
        v[2, d] = -2.0 * (g2 * _E2)
        mean_x = (x[0, d] + x[1, d] + x[2, d]) / 3.0
        for k in range(3):
            x[k, d] -= mean_x
    return draws, a, b, c, counter


@kernel(inline="always")
def draw_spins_v2(a, b, c, counter, spin_scale, rotating, w):
    """The spins of a trial of stream ``disks2d/2`` into ``w`` (3,): ``spin_scale`` times three normals, or zero
    without ``rotating`` (no draw). Drawn only for a trial with a pair on a collision course: the first search
    reads positions and velocities alone, and a trial without one ends flew_apart with 0 collisions whatever its
    spins. Returns the SFC64 state."""
    for k in range(3):
        if rotating:
            g, a, b, c, counter = standard_normal(a, b, c, counter)
            w[k] = spin_scale * g
        else:
            w[k] = 0.0
    return a, b, c, counter


@kernel
def skip_trials_v2(state, n_skip, side, spin_scale, rotating):
    """Advance the SFC64 ``state`` (uint64 (4,), in place) past ``n_skip`` trials of stream ``disks2d/2`` (the
    spins of a trial are drawn only when a pair is on a collision course, so the first search is made too)."""
    a, b, c, counter = state[0], state[1], state[2], state[3]
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    for _ in range(n_skip):
        _, a, b, c, counter = sample_start_v2(a, b, c, counter, side, x, v)
        p, _ = _next_event(x, v, -1)
        if p >= 0:
            a, b, c, counter = draw_spins_v2(a, b, c, counter, spin_scale, rotating, w)
    state[0], state[1], state[2], state[3] = a, b, c, counter


@kernel
def sample_initial_condition_v2(state, side, spin_scale, rotating, x, v, w):
    """One trial's initial condition of stream ``disks2d/2`` into ``x``, ``v`` (3, 2) and ``w`` (3,), the SFC64
    ``state`` advanced in place; ``w`` is zero when no pair is on a collision course (the spins were not drawn).
    Returns the number of placements drawn."""
    a, b, c, counter = state[0], state[1], state[2], state[3]
    draws, a, b, c, counter = sample_start_v2(a, b, c, counter, side, x, v)
    w[:] = 0.0
    p, _ = _next_event(x, v, -1)
    if p >= 0:
        a, b, c, counter = draw_spins_v2(a, b, c, counter, spin_scale, rotating, w)
    state[0], state[1], state[2], state[3] = a, b, c, counter
    return draws


@kernel(**NO_REFCOUNT)
def _trial_loop_v2(a, b, c, counter, n_trials, side, spin_scale, a_n, a_t, b_w, rotating, gap_threshold,
                   max_collisions, x, v, w, record, start, counts, collision_hist, theta_hist, candidates):
    """The trial loop of :func:`run_trials_v2` from SFC64 state ``(a, b, c, counter)`` with the work arrays given:
    it allocates nothing, so it is compiled without reference counting (:data:`~collapsecli.kernels.jit.NO_REFCOUNT`;
    the inlined helpers' array arguments would otherwise cost an atomic increment and decrement each, per trial).
    Returns ``(collapses, total_collisions, position_draws, a, b, c, counter)``."""
    collapses = 0
    total_collisions = 0
    draws = 0
    for trial in range(n_trials):
        new_draws, a, b, c, counter = sample_start_v2(a, b, c, counter, side, x, v)
        draws += new_draws
        p, dt = _first_event(x, v)
        if p < 0:
            _count_flew_apart(counts, collision_hist)
            continue
        a, b, c, counter = draw_spins_v2(a, b, c, counter, spin_scale, rotating, w)
        _keep_start(x, v, w, start)
        collapses, n = _run_and_tally(trial, x, v, w, start, p, dt, a_n, a_t, b_w, rotating, gap_threshold,
                                      max_collisions, record, counts, collision_hist, theta_hist, candidates,
                                      collapses)
        total_collisions += n
    return collapses, total_collisions, draws, a, b, c, counter


@kernel
def run_trials_v2(state, n_trials, side, spin_scale, a_n, a_t, b_w, rotating, gap_threshold, max_collisions,
                  counts, collision_hist, theta_hist, candidates):
    """:func:`run_trials` for stream ``disks2d/2``: the chunk's SFC64 ``state`` (uint64 (4,), advanced in place;
    :func:`collapsecli.core.trials.chunk_state`) instead of a Generator, the trials drawn by
    :func:`sample_start_v2` and :func:`draw_spins_v2` (loop: :func:`_trial_loop_v2`). Same outputs and returns."""
    x, v, w, record, start = _work_arrays()
    collapses, total_collisions, draws, a, b, c, counter = _trial_loop_v2(
        state[0], state[1], state[2], state[3], n_trials, side, spin_scale, a_n, a_t, b_w, rotating, gap_threshold,
        max_collisions, x, v, w, record, start, counts, collision_hist, theta_hist, candidates)
    state[0], state[1], state[2], state[3] = a, b, c, counter
    return collapses, total_collisions, draws
