"""Monte Carlo trial loop of three-sphere collapse in 3D (float64, numba): sample, run, count - one chunk per call.

The 3D twin of :mod:`collapsecli.kernels.monte_carlo` (same tallies, bins and status slots, imported from there),
with its own compiled loop so the 2D loop carries no dimension test. Each trial samples the three-sphere recipe
(:func:`sample_initial_condition3d`; recipe in :mod:`collapsecli.core.trials3d`), runs
:func:`collapsecli.kernels.three_body3d.advance3d` once from clock 0 (no record: the engine then forms no contact
velocities), and adds its outcome, collisions and, for a collapse, theta at the central sphere to the tallies;
the first ``candidates.shape[0]`` collapses keep their exact initial condition (columns ``CAND3_*``) for the
verification. The slow twin is :func:`collapsecli.core.trials3d.run_trials3d_twin`.
"""

import numpy as np

from collapsecli.kernels import status as st
from collapsecli.kernels.jit import kernel
from collapsecli.kernels.monte_carlo import collision_bin, theta_bin
from collapsecli.kernels.three_body3d import NCOL3, advance3d, collapse_geometry

#: Columns of the 3D ``candidates`` array: trial index in the chunk, theta, collisions, then x (row by row, 9
#: numbers), v (9) and the spin vectors w (9) as the engine received them.
CAND3_TRIAL = 0
CAND3_THETA = 1
CAND3_COLLISIONS = 2
CAND3_X = 3
CAND3_V = 12
CAND3_W = 21
CAND3_COLUMNS = 30


@kernel
def sample_initial_condition3d(rng, side, spin_scale, rotating, x, v, w):
    """Draw one three-sphere initial condition into ``x``, ``v``, ``w`` (each (3, 3)); return the placements drawn.

    Centres uniform in the cube [0, side)^3, drawn x0, y0, z0, x1, ...; the whole configuration is drawn again
    while any pair overlaps (centre distance < 2). Velocities: a standard normal per component (vx0, vy0, vz0,
    vx1, ...); spins only if ``rotating``: ``spin_scale`` times a standard normal per component (wx0, wy0, ...),
    else zero and not drawn. Then the centre of mass is moved to the origin and its velocity subtracted.
    """
    draws = 0
    while True:
        draws += 1
        for k in range(3):
            x[k, 0] = side * rng.random()
            x[k, 1] = side * rng.random()
            x[k, 2] = side * rng.random()
        clear = True
        for i in range(3):
            for j in range(i + 1, 3):
                dx = x[j, 0] - x[i, 0]
                dy = x[j, 1] - x[i, 1]
                dz = x[j, 2] - x[i, 2]
                if dx * dx + dy * dy + dz * dz < 4.0:
                    clear = False
        if clear:
            break
    for k in range(3):
        for d in range(3):
            v[k, d] = rng.standard_normal()
    for k in range(3):
        for d in range(3):
            w[k, d] = spin_scale * rng.standard_normal() if rotating else 0.0
    for d in range(3):
        mean_x = (x[0, d] + x[1, d] + x[2, d]) / 3.0
        mean_v = (v[0, d] + v[1, d] + v[2, d]) / 3.0
        for k in range(3):
            x[k, d] -= mean_x
            v[k, d] -= mean_v
    return draws


@kernel
def skip_trials3d(rng, n_skip, side, spin_scale, rotating):
    """Advance ``rng`` past ``n_skip`` initial conditions (to reproduce a later trial of the same chunk)."""
    x = np.empty((3, 3))
    v = np.empty((3, 3))
    w = np.empty((3, 3))
    for _ in range(n_skip):
        sample_initial_condition3d(rng, side, spin_scale, rotating, x, v, w)


@kernel
def run_trials3d(rng, n_trials, side, spin_scale, a_n, a_t, b_w, rotating, gap_threshold, max_collisions,
                 counts, collision_hist, theta_hist, candidates):
    """Run ``n_trials`` three-sphere trials and add their tallies to the output arrays (the 2D
    :func:`collapsecli.kernels.monte_carlo.run_trials` contract; ``candidates`` has CAND3_COLUMNS columns).
    Returns ``(collapses, total_collisions, position_draws)``."""
    x = np.empty((3, 3))
    v = np.empty((3, 3))
    w = np.empty((3, 3))
    record = np.empty((0, NCOL3))
    start = np.zeros(CAND3_COLUMNS)
    capacity = candidates.shape[0]
    collapses = 0
    total_collisions = 0
    draws = 0
    for trial in range(n_trials):
        draws += sample_initial_condition3d(rng, side, spin_scale, rotating, x, v, w)
        for k in range(3):
            for d in range(3):
                start[CAND3_X + 3 * k + d] = x[k, d]
                start[CAND3_V + 3 * k + d] = v[k, d]
                start[CAND3_W + 3 * k + d] = w[k, d]
        status, n, _, last_pair, next_pair = advance3d(x, v, w, 0.0, -1, a_n, a_t, b_w, rotating, gap_threshold,
                                                       max_collisions, record)
        if status == st.RUNNING:
            status = st.MAX_COLLISIONS
        counts[status] += 1
        collision_hist[status, collision_bin(n)] += 1
        total_collisions += n
        if status == st.COLLAPSED:
            _, theta = collapse_geometry(x, last_pair, next_pair)
            theta_hist[theta_bin(theta)] += 1
            if collapses < capacity:
                candidates[collapses, CAND3_TRIAL] = trial
                candidates[collapses, CAND3_THETA] = theta
                candidates[collapses, CAND3_COLLISIONS] = n
                candidates[collapses, CAND3_X:] = start[CAND3_X:]
            collapses += 1
    return collapses, total_collisions, draws
