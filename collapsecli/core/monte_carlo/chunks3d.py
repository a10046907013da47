"""Chunks of 3D Monte Carlo trials (``probability --dim 3``): :func:`tally_chunk3d` is the work of the 3D
:func:`collapsecli.core.monte_carlo.chunks.run_chunk` (which hands a chunk here when its recipe is a
:class:`~collapsecli.core.trials3d.TrialRecipe3D` and wraps the tallies in its ``ChunkResult``; the tallies and
their layout are those of 2D), with the 3D trial kernel :func:`collapsecli.kernels.monte_carlo3d.run_trials3d` and
the 3D verification (:func:`collapsecli.core.monte_carlo.verify3d.classify_rows3d`). Below ``chunks`` (no import of
it), as ``verify`` is.
"""

from __future__ import annotations

import time

import numpy as np

from collapsecli.core import three_body3d as t3
from collapsecli.core.monte_carlo.verify import Candidate
from collapsecli.core.monte_carlo.verify3d import classify_rows3d
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.core.trials import chunk_generator, spin_scale
from collapsecli.core.trials3d import TrialRecipe3D, sample_initial_condition3d_twin
from collapsecli.kernels import monte_carlo as mk
from collapsecli.kernels import monte_carlo3d as mk3
from collapsecli.kernels import status as codes


#: Trials per kernel call inside a chunk (as the 2D TRIALS_PER_CALL: a call's candidate array stays bounded, 2 MB).
TRIALS_PER_CALL3D = 8192


def tally_chunk3d(spec) -> dict:
    """Run one chunk (a ``ChunkSpec``) of three-sphere trials, then verify its candidates if the spec says so:
    the fields of its ``ChunkResult`` as a dict."""
    started = time.perf_counter()
    params, recipe = spec.params, spec.recipe
    a_n, a_t, b_w = params.coefficients()
    counts = np.zeros(mk.N_STATUS, dtype=np.int64)
    collision_hist = np.zeros((mk.N_STATUS, mk.COLLISION_BINS), dtype=np.int64)
    theta_hist = np.zeros(mk.THETA_BINS, dtype=np.int64)
    rng = chunk_generator(spec.seed, spec.chunk)
    room = spec.n_trials if spec.capacity is None else spec.capacity
    found = np.zeros((min(TRIALS_PER_CALL3D, spec.n_trials, room), mk3.CAND3_COLUMNS))
    kept, total_collisions, draws, done = [], 0, 0, 0
    while done < spec.n_trials:
        n = min(TRIALS_PER_CALL3D, spec.n_trials - done)
        rows = found[:min(n, room)]
        collapses, collisions, new_draws = mk3.run_trials3d(
            rng, n, recipe.side, spin_scale(params), a_n, a_t, b_w, params.rotating, recipe.gap_threshold,
            recipe.max_collisions, counts, collision_hist, theta_hist, rows)
        taken = rows[:min(int(collapses), rows.shape[0])].copy()
        taken[:, mk3.CAND3_TRIAL] += done
        kept.append(taken)
        room -= taken.shape[0]
        total_collisions += int(collisions)
        draws += int(new_draws)
        done += n
    rows = np.concatenate(kept) if kept else np.zeros((0, mk3.CAND3_COLUMNS))
    candidates = tuple(Candidate(spec.first_trial + int(row[mk3.CAND3_TRIAL]), float(row[mk3.CAND3_THETA]),
                                 int(row[mk3.CAND3_COLLISIONS])) for row in rows)
    verified_at = time.perf_counter()
    verifications = ()
    if spec.verify is not None and rows.shape[0]:
        verifications = tuple(classify_rows3d(params, rows, spec.verify, first_trial=spec.first_trial))
    finished = time.perf_counter()
    return dict(n_trials=spec.n_trials, counts=counts, collision_hist=collision_hist, theta_hist=theta_hist,
                total_collisions=total_collisions, position_draws=draws, candidates=candidates,
                seconds=finished - started, verifications=verifications,
                verify_seconds=finished - verified_at if spec.verify is not None else 0.0)


def run_trials3d_twin(params: CollisionParams, recipe: TrialRecipe3D, seed: int, chunk: int, n_trials: int):
    """Slow twin of one 3D chunk (sampler twin + the 3D generic twin engine in float), trial by trial: returns
    ``(counts by outcome name, collisions per trial, theta per collapse)`` to hold :func:`tally_chunk3d` against."""
    rng = chunk_generator(seed, chunk)
    coefficients = params.coefficients()
    counts: dict[str, int] = {}
    collisions, thetas = [], []
    for _ in range(n_trials):
        start, _draws = sample_initial_condition3d_twin(rng, recipe.side, spin_scale(params), params.rotating)
        x, v, w = start.x.tolist(), start.v.tolist(), start.w.tolist()
        code, n, _, last_pair, next_pair = t3.advance3d_twin(x, v, w, 0.0, -1, coefficients, params.rotating,
                                                             recipe.gap_threshold, recipe.max_collisions, None, float)
        status = Status.MAX_COLLISIONS if code == codes.RUNNING else Status.from_code(code)
        counts[status.value] = counts.get(status.value, 0) + 1
        collisions.append(int(n))
        if status is Status.COLLAPSED:
            thetas.append(float(t3.kernel.collapse_geometry(np.array(x), last_pair, next_pair)[1]))
    return counts, collisions, thetas
