"""Chunks of Monte Carlo trials: the unit of work a back-end runs, and the fixed layout of its tallies.

A chunk is ``n_trials`` consecutive trials of one parameter point, drawn from the chunk's own random stream
(:func:`collapsecli.core.trials.chunk_generator`) and run by the compiled trial loop
(:func:`collapsecli.kernels.monte_carlo.run_trials`). Its tallies have fixed shapes (memory does not grow with
the trials) and are named here, so that nothing above ``core`` reads a kernel index:

- ``counts``: trials per outcome, indexed by kernel status code; :data:`OUTCOMES` names the codes a trial can end
  with (``flew_apart``, ``collapsed``, ``max_collisions``, ``precision_lost``);
- ``collision_hist``: per outcome, trials per bin of the collision count; bin ``b`` holds counts
  ``COLLISION_LOW[b] <= n <= COLLISION_HIGH[b]`` (one bin per count below 64, then one per power of two);
- ``theta_hist``: collapses per bin of theta at the central disk, edges :data:`THETA_EDGES_DEG` (10 degrees).

With a :class:`~collapsecli.core.monte_carlo.verify.VerifyPlan`, every candidate of the chunk (or the first
``capacity`` by trial number) is verified on the precision ladder right after the trials, in the same worker, from
the initial condition the kernel kept: the verdicts travel with the chunk into the tallies and the checkpoint, so
a resumed run never verifies a candidate twice.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from collapsecli.core import three_body as tb
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.core.trials import (STREAM_V1, TrialRecipe, chunk_generator, chunk_generator_v2, chunk_state,
                                     sample_initial_condition_twin, sample_positions_velocities_twin, spin_scale)
from collapsecli.core.monte_carlo.verify import Candidate, VerifyPlan, classify_rows
from collapsecli.kernels import monte_carlo as mk
from collapsecli.kernels import status as codes

#: Outcomes a trial can end with, as (name, kernel status code); the kernel counts an exhausted collision cap
#: as max_collisions. The names are the columns of probability.csv and collisions_hist.csv.
OUTCOMES = (("flew_apart", codes.FLEW_APART), ("collapsed", codes.COLLAPSED),
            ("max_collisions", codes.MAX_COLLISIONS), ("precision_lost", codes.PRECISION_LOST))
#: Slots of the ``counts`` array (one per kernel status code).
N_STATUS = mk.N_STATUS
#: Bins of the collision-count histogram and their inclusive bounds (int64).
COLLISION_BINS = mk.COLLISION_BINS
COLLISION_LOW = mk.collision_bin_edges()
COLLISION_HIGH = np.append(COLLISION_LOW[1:] - 1, np.iinfo(np.int64).max - 1)
#: Bins of the theta histogram and their edges in degrees (THETA_BINS + 1 values, 0 .. 120).
THETA_BINS = mk.THETA_BINS
THETA_EDGES_DEG = np.arange(THETA_BINS + 1) * mk.THETA_BIN_DEG
#: Trials per kernel call inside a chunk: the kernel keeps every candidate of a call with its initial condition
#: (CAND_COLUMNS float64 each), so a call's candidate array is bounded (1.2 MB) whatever the chunk size. The
#: calls draw from the chunk's one stream in order, so the tallies do not depend on this number.
TRIALS_PER_CALL = 8192


@dataclass(frozen=True)
class ChunkSpec:
    """One unit of work: trials ``[chunk * chunk_size, chunk * chunk_size + n_trials)`` at the point ``params``.

    params:     the frozen parameter point, which is also the chunk's identity in the sweep and checkpoint.
    recipe:     initial condition and stop rules; seed, chunk: the random stream.
    capacity:   candidate collapses to note (trial number, theta, collisions) and, with ``verify``, to verify:
                the first ones by trial number; None = every one.
    verify:     the ladder of the verification runs, or None (criterion only).
    """

    params: CollisionParams
    recipe: TrialRecipe
    seed: int
    chunk: int
    chunk_size: int
    n_trials: int
    capacity: int | None
    verify: VerifyPlan | None = None

    @property
    def first_trial(self) -> int:
        """Global trial number of the chunk's first trial."""
        return self.chunk * self.chunk_size


@dataclass
class ChunkResult:
    """Tallies of one chunk (plain arrays; small and picklable)."""

    n_trials: int
    counts: np.ndarray  # int64 (N_STATUS,), trials per status code
    collision_hist: np.ndarray  # int64 (N_STATUS, COLLISION_BINS)
    theta_hist: np.ndarray  # int64 (THETA_BINS,)
    total_collisions: int
    position_draws: int  # placements drawn (>= n_trials: overlapping ones are redrawn)
    candidates: tuple  # Candidate, the first `capacity` collapses by trial number
    seconds: float = 0.0
    verifications: tuple = ()  # Verification of each candidate, in the same order (with a VerifyPlan)
    verify_seconds: float = 0.0  # of ``seconds``, the time spent verifying


def run_chunk(spec: ChunkSpec) -> ChunkResult:
    """Run one chunk of trials, then verify its candidates if the spec says so (the function the back-end calls on
    the workers). The trials go in calls of TRIALS_PER_CALL from the chunk's one stream."""
    if getattr(spec.recipe, "dim", 2) == 3:  # three spheres (probability --dim 3): their own compiled loop
        from collapsecli.core.monte_carlo.chunks3d import tally_chunk3d

        return ChunkResult(**tally_chunk3d(spec))
    started = time.perf_counter()
    params, recipe = spec.params, spec.recipe
    a_n, a_t, b_w = params.coefficients()
    counts = np.zeros(N_STATUS, dtype=np.int64)
    collision_hist = np.zeros((N_STATUS, COLLISION_BINS), dtype=np.int64)
    theta_hist = np.zeros(THETA_BINS, dtype=np.int64)
    # stream disks2d/1: numpy's Generator on PCG64; disks2d/2: the SFC64 state the kernel advances in place
    v1 = recipe.stream == STREAM_V1
    source = chunk_generator(spec.seed, spec.chunk) if v1 else chunk_state(spec.seed, spec.chunk)
    trial_loop = mk.run_trials if v1 else mk.run_trials_v2
    room = spec.n_trials if spec.capacity is None else spec.capacity  # candidates still to keep
    found = np.zeros((min(TRIALS_PER_CALL, spec.n_trials, room), mk.CAND_COLUMNS))
    kept, total_collisions, draws, done = [], 0, 0, 0
    while done < spec.n_trials:
        n = min(TRIALS_PER_CALL, spec.n_trials - done)
        rows = found[:min(n, room)]
        with np.errstate(over="ignore"):  # SFC64's uint64 arithmetic wraps (warns only without the JIT)
            collapses, collisions, new_draws = trial_loop(
                source, n, recipe.side, spin_scale(params), a_n, a_t, b_w, params.rotating, recipe.gap_threshold,
                recipe.max_collisions, counts, collision_hist, theta_hist, rows)
        taken = rows[:min(int(collapses), rows.shape[0])].copy()
        taken[:, mk.CAND_TRIAL] += done
        kept.append(taken)
        room -= taken.shape[0]
        total_collisions += int(collisions)
        draws += int(new_draws)
        done += n
    rows = np.concatenate(kept) if kept else np.zeros((0, mk.CAND_COLUMNS))
    candidates = tuple(Candidate(spec.first_trial + int(row[mk.CAND_TRIAL]), float(row[mk.CAND_THETA]),
                                 int(row[mk.CAND_COLLISIONS])) for row in rows)
    verified_at = time.perf_counter()
    verifications = ()
    if spec.verify is not None and rows.shape[0]:
        verifications = tuple(classify_rows(params, rows, spec.verify, first_trial=spec.first_trial))
    finished = time.perf_counter()
    return ChunkResult(n_trials=spec.n_trials, counts=counts, collision_hist=collision_hist, theta_hist=theta_hist,
                       total_collisions=total_collisions, position_draws=draws, candidates=candidates,
                       seconds=finished - started, verifications=verifications,
                       verify_seconds=finished - verified_at if spec.verify is not None else 0.0)


def _collapse_theta_twin(x, last_pair: int, next_pair: int) -> float:
    """theta (degrees) at the disk shared by the last and the next colliding pair (pair k = disks other than k)."""
    c = 3 - last_pair - next_pair
    a, b = (c + 1) % 3, (c + 2) % 3
    ax, ay = x[a][0] - x[c][0], x[a][1] - x[c][1]
    bx, by = x[b][0] - x[c][0], x[b][1] - x[c][1]
    cos_theta = -(ax * bx + ay * by) / (math.sqrt(ax * ax + ay * ay) * math.sqrt(bx * bx + by * by))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


def run_trials_twin(params: CollisionParams, recipe: TrialRecipe, seed: int, chunk: int, n_trials: int):
    """Slow twin of one chunk: the sampler twin of the recipe's stream (numpy's own Generator) and the three-body
    twin engine in float, trial by trial.

    Returns ``(counts, collisions, thetas)``: trials per outcome name (dict), the collision count of every trial
    (list) and theta (degrees) of every collapse (list), to hold :func:`run_chunk` against.
    """
    v1 = recipe.stream == STREAM_V1
    rng = chunk_generator(seed, chunk) if v1 else chunk_generator_v2(seed, chunk)
    coefficients = params.coefficients()
    counts: dict[str, int] = {}
    collisions, thetas = [], []
    for _ in range(n_trials):
        if v1:
            start, _draws = sample_initial_condition_twin(rng, recipe.side, spin_scale(params), params.rotating)
            x, v, w = start.x.tolist(), start.v.tolist(), start.w.tolist()
        else:  # disks2d/2: spins drawn only when a pair is on a collision course
            x, v, _draws = sample_positions_velocities_twin(rng, recipe.side)
            x, v = x.tolist(), v.tolist()
            drawn = params.rotating and tb._next_event_twin(x, v, -1)[0] >= 0
            w = [spin_scale(params) * rng.standard_normal() if drawn else 0.0 for _ in range(3)]
        code, n, _, last_pair, next_pair = tb.advance_twin(x, v, w, 0.0, -1, coefficients, params.rotating,
                                                           recipe.gap_threshold, recipe.max_collisions, None, float)
        status = Status.MAX_COLLISIONS if code == codes.RUNNING else Status.from_code(code)
        counts[status.value] = counts.get(status.value, 0) + 1
        collisions.append(int(n))
        if status is Status.COLLAPSED:
            thetas.append(_collapse_theta_twin(x, last_pair, next_pair))
    return counts, collisions, thetas
