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

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.three_body import NCOL, _next_event, advance_from, collapse_geometry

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


@kernel
def run_trials(rng, n_trials, side, spin_scale, a_n, a_t, b_w, rotating, gap_threshold, max_collisions,
               counts, collision_hist, theta_hist, candidates):
    """Run ``n_trials`` trials and add their tallies to the output arrays (which the caller zeroes).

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
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    record = np.empty((0, NCOL))
    start = np.zeros(CAND_COLUMNS)
    capacity = candidates.shape[0]
    collapses = 0
    total_collisions = 0
    draws = 0
    for trial in range(n_trials):
        draws += sample_initial_condition(rng, side, spin_scale, rotating, x, v, w)
        p, dt = _next_event(x, v, -1)  # the engine's first search, done here to screen the trial
        if p < 0:  # no pair on a collision course: the engine would return FLEW_APART after 0 collisions
            counts[st.FLEW_APART] += 1
            collision_hist[st.FLEW_APART, 0] += 1
            continue
        for k in range(3):  # the initial condition, kept until we know whether this trial is a candidate
            start[CAND_X + 2 * k] = x[k, 0]
            start[CAND_X + 2 * k + 1] = x[k, 1]
            start[CAND_V + 2 * k] = v[k, 0]
            start[CAND_V + 2 * k + 1] = v[k, 1]
            start[CAND_W + k] = w[k]
        status, n, _, last_pair, next_pair = advance_from(x, v, w, 0.0, -1, p, dt, a_n, a_t, b_w, rotating,
                                                          gap_threshold, max_collisions, record)
        if status == st.RUNNING:
            status = st.MAX_COLLISIONS
        counts[status] += 1
        collision_hist[status, collision_bin(n)] += 1
        total_collisions += n
        if status == st.COLLAPSED:
            _, theta = collapse_geometry(x, last_pair, next_pair)
            theta_hist[theta_bin(theta)] += 1
            if collapses < capacity:
                candidates[collapses, CAND_TRIAL] = trial
                candidates[collapses, CAND_THETA] = theta
                candidates[collapses, CAND_COLLISIONS] = n
                candidates[collapses, CAND_X:] = start[CAND_X:]
            collapses += 1
    return collapses, total_collisions, draws

