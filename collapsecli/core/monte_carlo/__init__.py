"""Collapse probabilities of three rough inelastic disks by Monte Carlo (paper Sec. IV, Figs. 4 and 5).

The one entry point is :func:`estimate_probabilities` (a sweep over parameter points, chunked over a
:mod:`collapsecli.core.backend`, checkpointed, resumable, observed through a callback)::

    from collapsecli.core import monte_carlo as mc
    run = mc.ProbabilityRun(points=(CollisionParams(0.1, 0.05),), trials=10**5, seed=0)
    result = mc.estimate_probabilities(run)        # result.points[0].p, .p_low, .p_high; result.tables()

The package, from the bottom up:

- :mod:`collapsecli.core.trials` (below this package, shared with the three-body engine): the trial recipe
  (:class:`TrialRecipe`), the seeded chunk streams and the replay of one trial (:func:`trial_initial_condition`);
- :mod:`.verify`: candidates and their verification on the precision ladder, classified by attractor
  (:class:`VerifyPlan`, :func:`classify_candidate`, :class:`Verification`);
- :mod:`.chunks`: the unit of work (:class:`ChunkSpec` -> :func:`run_chunk` -> :class:`ChunkResult`), its kernel
  and twin, and the named layout of its tallies (outcomes, collision-count bins, theta bins);
- :mod:`.ledger`: the checkpoint (:class:`Checkpoint`, JSON lines, fsynced appends, checked on resume);
- :mod:`.results`: tallies per point, :class:`PointResult`, :class:`ProbabilityResult` with ``tables()`` and
  ``summary()``;
- :mod:`.sweep`: :class:`ProbabilityRun` and :func:`estimate_probabilities`.

Statistics: ``p = collapses / trials`` with the Wilson score interval (:func:`wilson_interval`, 95 %).
"""

from collapsecli.core.monte_carlo.chunks import (COLLISION_BINS, COLLISION_HIGH, COLLISION_LOW, OUTCOMES,
                                                 THETA_BINS, THETA_EDGES_DEG, ChunkResult, ChunkSpec, run_chunk,
                                                 run_trials_twin)
from collapsecli.core.monte_carlo.ledger import CHECKPOINT_NAME, Checkpoint
from collapsecli.core.monte_carlo.results import (PointResult, PointTally, ProbabilityResult, collision_columns,
                                                  point_result, probability_columns, theta_columns,
                                                  verification_columns)
from collapsecli.core.monte_carlo.sweep import ProbabilityRun, default_climb_digits, estimate_probabilities
from collapsecli.core.monte_carlo.verify import (DEFAULT_CLIMB_GAP, DEFAULT_VERIFY_DIGITS, DEFAULT_VERIFY_GAP,
                                                 DEFAULT_VERIFY_MAX, DEFAULT_VERIFY_MAX_COLLISIONS, MIN_VERIFY_GAP,
                                                 VERDICTS, VERIFY_DIGITS_RANGE, VERIFY_MAX_COLLISIONS_RANGE,
                                                 VERIFY_MAX_RANGE, Candidate, Verification, VerifyPlan,
                                                 classify_candidate, classify_rows, predict_approach, tail_state,
                                                 tail_state_generic)
from collapsecli.core.run import Observer, Progress, Status
from collapsecli.core.stats import Z95, wilson_interval
from collapsecli.core.trials import (CHUNK_SIZE_RANGE, DEFAULT_CHUNK_SIZE, DEFAULT_GAP, DEFAULT_MAX_COLLISIONS,
                                     DEFAULT_NU, MAX_COLLISIONS_RANGE, MAX_MAX_COLLISIONS, MIN_GAP, NU_MAX,
                                     SEED_RANGE, STREAM, STREAM_V1, STREAM_V2, STREAMS, TRIALS_RANGE,
                                     InitialCondition, TrialRecipe, chunk_generator, chunk_state, parse_count,
                                     sample_initial_condition_twin, trial_initial_condition)

#: Status of a run whose every chunk finished, and of one stopped by SIGINT/SIGTERM (finished chunks kept).
COMPLETED = Status.COMPLETED
INTERRUPTED = Status.INTERRUPTED

__all__ = [
    "default_climb_digits",
    "CHECKPOINT_NAME", "CHUNK_SIZE_RANGE", "COLLISION_BINS", "COLLISION_HIGH", "COLLISION_LOW", "COMPLETED",
    "DEFAULT_CHUNK_SIZE", "DEFAULT_GAP", "DEFAULT_MAX_COLLISIONS", "DEFAULT_NU", "DEFAULT_VERIFY_DIGITS",
    "DEFAULT_VERIFY_GAP", "DEFAULT_VERIFY_MAX", "DEFAULT_VERIFY_MAX_COLLISIONS", "INTERRUPTED",
    "MAX_COLLISIONS_RANGE", "MAX_MAX_COLLISIONS", "MIN_GAP", "NU_MAX", "OUTCOMES", "SEED_RANGE", "THETA_BINS",
    "THETA_EDGES_DEG", "TRIALS_RANGE", "VERIFY_DIGITS_RANGE", "VERIFY_MAX_COLLISIONS_RANGE", "VERIFY_MAX_RANGE",
    "Z95", "Candidate", "Checkpoint", "ChunkResult", "ChunkSpec", "InitialCondition", "Observer", "PointResult",
    "PointTally", "ProbabilityResult", "ProbabilityRun", "Progress", "TrialRecipe", "Verification", "VerifyPlan",
    "DEFAULT_CLIMB_GAP", "MIN_VERIFY_GAP", "VERDICTS", "classify_candidate", "classify_rows", "predict_approach", "tail_state", "tail_state_generic",
    "STREAM", "STREAM_V1", "STREAM_V2", "STREAMS", "chunk_state",
    "chunk_generator", "collision_columns", "estimate_probabilities", "parse_count", "point_result",
    "probability_columns", "run_chunk", "run_trials_twin", "sample_initial_condition_twin", "theta_columns",
    "trial_initial_condition", "verification_columns", "wilson_interval",
]
