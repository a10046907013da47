"""Collapse probabilities of three rough inelastic disks by Monte Carlo (paper Sec. IV, Figs. 4 and 5).

Trial recipe (the default random initial condition; later work compares against it)
    Three disks (unit radius and mass, DESIGN.md section 2) with centres uniform in a square of side
    ``L = sqrt(3 pi / nu)`` (area fraction ``nu``, default 0.2, so ``L ~ 6.86``); the whole configuration is
    drawn again if any pair overlaps. Velocities: normal, mean 0, variance 1 per component. Spins: normal, mean 0,
    variance ``1/I`` (equipartition ``I <w^2> = <v_x^2>``); for eta = 1 the spins play no role and are not drawn.
    Then the centre of mass is moved to the origin and its velocity subtracted (the centre-of-mass frame; spins
    unchanged). Free space, no walls. Each trial runs the three-body float64 engine
    (:func:`collapsecli.kernels.three_body.advance`) from that state until the disks fly apart, collapse by the
    separation criterion (gap of the next colliding pair below ``gap``, default 1e-12, right after a collision),
    lose float64 precision, or reach ``max_collisions``.

Random streams
    Trials are grouped in chunks of ``chunk_size`` consecutive trials; chunk ``c`` draws from
    ``numpy.random.Generator(PCG64(SeedSequence(seed, spawn_key=(c,))))`` (:func:`chunk_generator`). Tallies
    therefore depend only on ``(seed, trials, chunk_size)`` and the parameters — not on the number of processes,
    their order or the machine. Every parameter point uses the same streams (common random numbers), so the
    points of a sweep are compared on the same initial conditions (except that eta = 1 draws no spins).

Reproducing one trial (used by ``collapse three-body --seed S``)
    :func:`trial_initial_condition` ``(seed, params=None, trial=0, *, nu=0.2, chunk_size=100000)`` returns the
    :class:`InitialCondition` (positions ``x`` (3, 2), velocities ``v`` (3, 2), spins ``w`` (3,), float64; it also
    unpacks as ``x, v, w``) of global trial number ``trial`` (0-based) of a run with root seed ``seed`` — exactly
    the state ``collapse probability --seed S`` started that trial from (``verification.csv`` and the candidate
    list give trial numbers of collapses). ``params`` (a ``CollisionParams``) supplies I and whether spins are
    drawn (not for eta = 1, so from the second trial on the stream differs); default I = 1.5, rotating.

Statistics
    ``p = collapses / trials`` with the Wilson score interval (:func:`wilson_interval`, 95 %); for zero collapses
    the interval is ``[0, z^2 / (n + z^2)]``, the upper bound.

Verification
    The separation criterion also fires on "almost collapses" that separate again. :func:`verify_candidates`
    re-runs the first ``verify_max`` candidate collapses of a point from their initial conditions in mpmath
    (default 50 digits) with a deeper threshold (default 1e-30) through the three-body engine's twin
    (:func:`collapsecli.core.three_body.advance_twin`) and classifies each as ``real`` (collapses again at the
    deeper threshold), ``false_alarm`` (flies apart) or ``undecided`` (collision cap or precision lost).

The one entry point is :func:`estimate_probabilities` (a sweep over parameter points, chunked over a
:mod:`collapsecli.core.backend`, checkpointed, resumable, observed through a callback).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from collapsecli.core.errors import InputFileError, ParameterError, RunError
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.kernels import monte_carlo as mk
from collapsecli.kernels import status as codes

# ---------------------------------------------------------------------------------------------------------
# recipe and streams
# ---------------------------------------------------------------------------------------------------------

#: Default area fraction of the placement square (paper: the probability is roughly proportional to it).
DEFAULT_NU = 0.2
#: Largest area fraction accepted. The centres are placed uniformly in the square and the whole configuration is
#: redrawn on overlap: about 1 draw in 2 is accepted at nu = 0.2 and 1 in 8 at nu = 0.6 (tests check the sampler
#: against an independent count), and the acceptance falls to zero at nu ~ 2.5, where three disks no longer fit
#: in the square. Beyond 0.6 the placement would dominate the cost and the "free space" picture is lost.
NU_MAX = 0.6
#: Default separation criterion (paper, McNamara & Young): gap below 1e-12 right after a collision.
DEFAULT_GAP = 1e-12
#: Smallest gap threshold float64 can honour in centre-of-mass coordinates of order L: the engine resolves
#: gaps down to ~1e-15 (DESIGN.md section 4); below 1e-14 the criterion would only see round-off.
MIN_GAP = 1e-14
#: Default collision cap of one trial. Collapses reach the 1e-12 threshold within ~1e2-1e3 collisions
#: (d_i ~ (r/lambda)^i); the cap only stops pathological trials.
DEFAULT_MAX_COLLISIONS = 100_000
#: Largest collision cap accepted. The kernel counts collisions in int64, so the cap must fit one; 1e9
#: collisions are already ~1e2 s of one core for a single trial (~1e-7 s per collision), far beyond any
#: collapse (<= 1e3 collisions), so a larger cap can only be a typo.
MAX_MAX_COLLISIONS = 10**9

# Allowed ranges of the count options (lo, hi), checked before any work; documented in the CLI help.
#: Trials per parameter point: the tallies are int64 and 1e15 trials are ~10 core-years.
TRIALS_RANGE = (1, 10**15)
#: Trials per chunk: a chunk is one task and one checkpoint line; 1e9 trials are ~4 core-minutes at ~4e6/s.
CHUNK_SIZE_RANGE = (1, 10**9)
#: Collision cap per trial (see MAX_MAX_COLLISIONS).
MAX_COLLISIONS_RANGE = (1, MAX_MAX_COLLISIONS)
#: Candidates kept per point (each is a checkpoint entry and, with --verify, an mpmath run of seconds).
VERIFY_MAX_RANGE = (0, 10**6)
#: Decimal digits of the verification runs (20: the least that resolves gaps well below float64's 1e-15).
VERIFY_DIGITS_RANGE = (20, 10**4)
#: Collision cap of one verification run.
VERIFY_MAX_COLLISIONS_RANGE = (1, MAX_MAX_COLLISIONS)
#: Root seed: numpy.random.SeedSequence takes any non-negative integer; metadata and --seed keep it in int64.
SEED_RANGE = (0, 2**63 - 1)
#: Default number of trials per chunk (one random stream, one checkpoint line, ~20-100 ms of work).
DEFAULT_CHUNK_SIZE = 100_000
#: Default number of candidate collapses per parameter point kept for verification.
DEFAULT_VERIFY_MAX = 50
#: Default precision (decimal digits) and threshold of the verification runs.
DEFAULT_VERIFY_DIGITS = 50
DEFAULT_VERIFY_GAP = 1e-30
#: Collision cap of one verification run.
DEFAULT_VERIFY_MAX_COLLISIONS = 20_000
#: Two-sided 95 % normal quantile for the Wilson interval.
Z95 = 1.959963984540054

COMPLETED = "completed"  # status of a run whose every chunk finished
INTERRUPTED = "interrupted"  # SIGINT/SIGTERM: the finished chunks are kept (and checkpointed)



@dataclass(frozen=True)
class TrialRecipe:
    """The random initial condition and the stop rules of one trial.

    nu:             area fraction of the placement square, 0 < nu <= NU_MAX; side ``L = sqrt(3 pi / nu)``.
    gap:            separation criterion (surface gap, units of R), MIN_GAP <= gap < 1.
    max_collisions: collision cap of one trial, 1 <= max_collisions <= MAX_MAX_COLLISIONS (1e9).
    """

    nu: float = DEFAULT_NU
    gap: float = DEFAULT_GAP
    max_collisions: int = DEFAULT_MAX_COLLISIONS

    def __post_init__(self):
        object.__setattr__(self, "nu", check_range("nu", self.nu, 0.0, NU_MAX, lo_open=True))
        object.__setattr__(self, "gap", check_range("gap", self.gap, MIN_GAP, 1.0, hi_open=True))
        object.__setattr__(self, "max_collisions", _positive_int("max-collisions", self.max_collisions,
                                                                 *MAX_COLLISIONS_RANGE))

    @property
    def side(self) -> float:
        """Side of the placement square, ``sqrt(3 pi / nu)`` (units of R)."""
        return math.sqrt(3.0 * math.pi / self.nu)


def _bound(n: int) -> str:
    """An integer bound as the user would type it: 1e15 for a power of ten >= 1e6, else 1,000 style."""
    n = int(n)
    if n >= 10**6 and 10 ** (len(str(n)) - 1) == n:
        return f"1e{len(str(n)) - 1}"
    return f"{n:,}"


def _positive_int(name: str, value, lo: int = 1, hi: int | None = None) -> int:
    allowed = f"{_bound(lo)} <= {name}" + (f" <= {_bound(hi)}" if hi is not None else "")
    if isinstance(value, bool):
        raise ParameterError(name, value, f"a whole number {allowed}")
    if isinstance(value, (int, np.integer)):
        n = int(value)
    else:
        text = str(value).strip()
        try:
            n = int(text)  # exact for any length of digits
        except (TypeError, ValueError):
            try:
                x = float(text)
            except (TypeError, ValueError):
                raise ParameterError(name, value, f"a whole number {allowed}") from None
            if not math.isfinite(x) or x != math.floor(x):
                raise ParameterError(name, value, f"a whole number {allowed}")
            n = int(x)
    if n < lo or (hi is not None and n > hi):
        raise ParameterError(name, value, allowed)
    return n


def parse_count(name: str, value, lo: int = 1, hi: int | None = None) -> int:
    """A whole number from text such as ``1e7`` or ``100000`` (``lo <= n <= hi``), else :class:`ParameterError`."""
    return _positive_int(name, value, lo, hi)


def chunk_generator(seed: int, chunk: int) -> np.random.Generator:
    """The random stream of chunk ``chunk``: ``Generator(PCG64(SeedSequence(seed, spawn_key=(chunk,))))``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(chunk),))))


@dataclass(frozen=True)
class InitialCondition:
    """Positions ``x`` (3, 2), velocities ``v`` (3, 2) and spins ``w`` (3,) of three disks (float64 arrays)."""

    x: np.ndarray
    v: np.ndarray
    w: np.ndarray

    def __iter__(self):  # ``x, v, w = initial_condition``
        return iter((self.x, self.v, self.w))


def sample_initial_condition_twin(rng: np.random.Generator, side: float, spin_scale: float, rotating: bool):
    """Plain-Python twin of :func:`collapsecli.kernels.monte_carlo.sample_initial_condition`.

    Draws from ``rng`` in the same order (x0, y0, x1, y1, x2, y2 until no overlap; vx0, vy0, ...; spins) and
    returns ``(InitialCondition, draws)``; bit-identical to the kernel for the same generator state.
    """
    draws = 0
    while True:
        draws += 1
        pos = [[side * rng.random(), side * rng.random()] for _ in range(3)]
        if all((pos[j][0] - pos[i][0]) ** 2 + (pos[j][1] - pos[i][1]) ** 2 >= 4.0
               for i in range(3) for j in range(i + 1, 3)):
            break
    vel = [[rng.standard_normal(), rng.standard_normal()] for _ in range(3)]
    spins = [spin_scale * rng.standard_normal() if rotating else 0.0 for _ in range(3)]
    x = np.array(pos)
    v = np.array(vel)
    for d in range(2):
        x[:, d] -= (x[0, d] + x[1, d] + x[2, d]) / 3.0
        v[:, d] -= (v[0, d] + v[1, d] + v[2, d]) / 3.0
    return InitialCondition(x=x, v=v, w=np.array(spins)), draws


def trial_initial_condition(seed: int, params: CollisionParams | None = None, trial: int = 0, *,
                            nu: float = DEFAULT_NU, chunk_size: int = DEFAULT_CHUNK_SIZE) -> InitialCondition:
    """Initial condition of global trial number ``trial`` (0-based) of a Monte Carlo run with root seed ``seed``.

    ``params`` supplies ``I`` (spin variance 1/I) and whether spins are drawn (not for eta = 1); r does not
    matter. Default: the paper's I = 1.5, rotating. ``nu`` and ``chunk_size`` must be those of the run.
    Returns an :class:`InitialCondition`, which also unpacks as ``x, v, w = ...``. Cost: replaying up to
    ``chunk_size`` draws of the trial's chunk (milliseconds with numba).
    """
    seed = parse_count("seed", seed, *SEED_RANGE)
    trial = parse_count("trial", trial, lo=0)
    chunk_size = parse_count("chunk-size", chunk_size, *CHUNK_SIZE_RANGE)
    params = CollisionParams(0.0, 0.0) if params is None else params
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    recipe = TrialRecipe(nu=nu)
    chunk, offset = divmod(trial, chunk_size)
    rng = chunk_generator(seed, chunk)
    spin_scale = 1.0 / math.sqrt(params.I)
    mk.skip_trials(rng, offset, recipe.side, spin_scale, params.rotating)
    x = np.empty((3, 2))
    v = np.empty((3, 2))
    w = np.empty(3)
    mk.sample_initial_condition(rng, recipe.side, spin_scale, params.rotating, x, v, w)
    return InitialCondition(x=x, v=v, w=w)


# ---------------------------------------------------------------------------------------------------------
# statistics
# ---------------------------------------------------------------------------------------------------------

def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion: ``(low, high)``; ``(0, z^2/(n+z^2))`` for 0 successes.

    centre = (p + z^2/2n) / (1 + z^2/n), half width = z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n), p = k/n.
    """
    k, n = int(successes), int(trials)
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= k <= n:
        raise ValueError(f"successes {k} outside 0..{n}")
    p = k / n
    z2 = z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denominator
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    if k == 0:
        high = z2 / (n + z2)  # the same number, free of the subtraction's round-off
    return (low, high)


# ---------------------------------------------------------------------------------------------------------
# chunks
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ChunkSpec:
    """One unit of work: trials ``[chunk * chunk_size, chunk * chunk_size + n_trials)`` at one parameter point."""

    point: int  # index of the parameter point in the sweep
    r: float
    eta: float
    I: float  # noqa: E741
    recipe: TrialRecipe
    seed: int
    chunk: int
    chunk_size: int
    n_trials: int
    capacity: int  # candidate collapses to note (trial index, theta, collisions)


@dataclass
class ChunkResult:
    """Tallies of one chunk (plain arrays; small and picklable)."""

    point: int
    chunk: int
    n_trials: int
    counts: np.ndarray  # int64 (N_STATUS,), trials per status code
    collision_hist: np.ndarray  # int64 (N_STATUS, COLLISION_BINS)
    theta_hist: np.ndarray  # int64 (THETA_BINS,)
    total_collisions: int
    position_draws: int
    candidates: np.ndarray  # float64 (k, 3): global trial index, theta (deg), collisions
    seconds: float = 0.0


def run_chunk(spec: ChunkSpec) -> ChunkResult:
    """Run one chunk of trials (the function the back-end calls on the workers)."""
    started = time.perf_counter()
    params = CollisionParams(spec.r, spec.eta, spec.I)
    a_n, a_t, b_w = params.coefficients()
    counts = np.zeros(mk.N_STATUS, dtype=np.int64)
    collision_hist = np.zeros((mk.N_STATUS, mk.COLLISION_BINS), dtype=np.int64)
    theta_hist = np.zeros(mk.THETA_BINS, dtype=np.int64)
    candidates = np.zeros((spec.capacity, mk.CAND_COLUMNS))
    rng = chunk_generator(spec.seed, spec.chunk)
    collapses, total_collisions, draws = mk.run_trials(
        rng, spec.n_trials, spec.recipe.side, 1.0 / math.sqrt(params.I), a_n, a_t, b_w, params.rotating,
        spec.recipe.gap, spec.recipe.max_collisions, counts, collision_hist, theta_hist, candidates)
    kept = candidates[: min(collapses, spec.capacity)].copy()
    kept[:, mk.CAND_TRIAL] += spec.chunk * spec.chunk_size
    return ChunkResult(point=spec.point, chunk=spec.chunk, n_trials=spec.n_trials, counts=counts,
                       collision_hist=collision_hist, theta_hist=theta_hist, total_collisions=int(total_collisions),
                       position_draws=int(draws), candidates=kept, seconds=time.perf_counter() - started)


def _collapse_theta_twin(x, last_pair: int, next_pair: int) -> float:
    """theta (degrees) at the disk shared by the last and the next colliding pair (pair k = disks other than k)."""
    c = 3 - last_pair - next_pair
    a, b = (c + 1) % 3, (c + 2) % 3
    ax, ay = x[a][0] - x[c][0], x[a][1] - x[c][1]
    bx, by = x[b][0] - x[c][0], x[b][1] - x[c][1]
    cos_theta = -(ax * bx + ay * by) / (math.sqrt(ax * ax + ay * ay) * math.sqrt(bx * bx + by * by))
    return math.degrees(math.acos(min(1.0, max(-1.0, cos_theta))))


def run_trials_twin(params: CollisionParams, recipe: TrialRecipe, seed: int, chunk: int, n_trials: int):
    """Slow twin of one chunk: the sampler twin and the three-body twin engine in float, trial by trial.

    Returns ``(counts, collisions, thetas)``: trials per status code (dict), the collision count of every trial
    (list) and theta (degrees) of every collapse (list), to hold :func:`run_chunk` against.
    """
    from collapsecli.core.three_body import advance_twin

    rng = chunk_generator(seed, chunk)
    spin_scale = 1.0 / math.sqrt(params.I)
    coefficients = params.coefficients()
    counts: dict[int, int] = {}
    collisions, thetas = [], []
    for _ in range(n_trials):
        start, _draws = sample_initial_condition_twin(rng, recipe.side, spin_scale, params.rotating)
        x, v, w = start.x.tolist(), start.v.tolist(), start.w.tolist()
        code, n, _, last_pair, next_pair = advance_twin(x, v, w, 0.0, -1, coefficients, params.rotating,
                                                        recipe.gap, recipe.max_collisions, None, float)
        code = codes.MAX_COLLISIONS if code == codes.RUNNING else int(code)
        counts[code] = counts.get(code, 0) + 1
        collisions.append(int(n))
        if code == codes.COLLAPSED:
            thetas.append(_collapse_theta_twin(x, last_pair, next_pair))
    return counts, collisions, thetas


# ---------------------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Candidate:
    """A trial the separation criterion called a collapse: global trial index, theta (deg), collisions."""

    trial: int
    theta_deg: float
    collisions: int


@dataclass(frozen=True)
class Verification:
    """Extended-precision re-run of one candidate: ``verdict`` is 'real', 'false_alarm' or 'undecided'."""

    trial: int
    verdict: str
    status: str  # status of the extended-precision run
    collisions: int
    min_gap: float  # smallest next-collision gap reached (units of R)


@dataclass
class PointTally:
    """Running tallies of one parameter point (fixed size: memory does not grow with the trials)."""

    params: CollisionParams
    trials: int = 0
    counts: np.ndarray = field(default_factory=lambda: np.zeros(mk.N_STATUS, dtype=np.int64))
    collision_hist: np.ndarray = field(
        default_factory=lambda: np.zeros((mk.N_STATUS, mk.COLLISION_BINS), dtype=np.int64))
    theta_hist: np.ndarray = field(default_factory=lambda: np.zeros(mk.THETA_BINS, dtype=np.int64))
    total_collisions: int = 0
    position_draws: int = 0
    candidates: list = field(default_factory=list)  # the first `capacity` candidates by trial index
    chunks_done: int = 0
    seconds: float = 0.0

    def add(self, chunk: ChunkResult, capacity: int) -> None:
        self.trials += chunk.n_trials
        self.counts += chunk.counts
        self.collision_hist += chunk.collision_hist
        self.theta_hist += chunk.theta_hist
        self.total_collisions += chunk.total_collisions
        self.position_draws += chunk.position_draws
        self.chunks_done += 1
        self.seconds += chunk.seconds
        for trial, theta, n in chunk.candidates:
            self.candidates.append(Candidate(int(trial), float(theta), int(n)))
        self.candidates.sort(key=lambda c: c.trial)
        del self.candidates[capacity:]


@dataclass(frozen=True)
class PointResult:
    """Collapse probability at one parameter point.

    ``p`` = collapses / trials by the separation criterion, ``p_low``/``p_high`` its Wilson 95 % interval.
    With verification: ``checked`` candidates were re-run in extended precision, ``real`` / ``false_alarms`` /
    ``undecided`` of them; ``verified_collapses`` = real count (exact when every candidate was checked, else the
    collapses scaled by real/checked) and ``p_verified`` with its interval (scaled likewise when sampled).
    """

    r: float
    eta: float
    I: float  # noqa: E741
    trials: int
    flew_apart: int
    collapsed: int
    max_collisions: int
    precision_lost: int
    p: float
    p_low: float
    p_high: float
    mean_collisions: float
    theta_hist: np.ndarray  # int64 (THETA_BINS,)
    collision_hist: np.ndarray  # int64 (N_STATUS, COLLISION_BINS)
    candidates: tuple = ()
    verifications: tuple = ()
    checked: int = 0
    real: int = 0
    false_alarms: int = 0
    undecided: int = 0
    verified_collapses: float = math.nan
    p_verified: float = math.nan
    p_verified_low: float = math.nan
    p_verified_high: float = math.nan
    complete: bool = True  # every chunk of this point finished


@dataclass(frozen=True)
class ProbabilityRun:
    """A sweep: every (r, eta) of ``points`` at ``trials`` trials each, with one recipe and seed.

    points:      parameter points (one ``CollisionParams`` each).
    trials:      trials per point (>= 1).
    seed:        root seed of the chunk streams (>= 0).
    chunk_size:  trials per chunk (>= 1); tallies depend on (seed, trials, chunk_size).
    recipe:      the random initial condition and stop rules.
    verify:      re-run candidate collapses in extended precision.
    verify_max:  candidates per point kept (and, with ``verify``, checked) — the first ones by trial index.
    verify_digits, verify_gap, verify_max_collisions: the extended-precision runs.
    """

    points: tuple
    trials: int
    seed: int = 0
    chunk_size: int = DEFAULT_CHUNK_SIZE
    recipe: TrialRecipe = TrialRecipe()
    verify: bool = False
    verify_max: int = DEFAULT_VERIFY_MAX
    verify_digits: int = DEFAULT_VERIFY_DIGITS
    verify_gap: float = DEFAULT_VERIFY_GAP
    verify_max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS

    def __post_init__(self):
        points = tuple(self.points)
        if not points:
            raise ParameterError("r", "", "at least one (r, eta) point")
        for p in points:
            if not isinstance(p, CollisionParams):
                raise TypeError("points must be CollisionParams")
        if len({p.I for p in points}) != 1:
            raise ParameterError("I", sorted({p.I for p in points}), "one value of I per sweep")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "trials", parse_count("trials", self.trials, *TRIALS_RANGE))
        object.__setattr__(self, "seed", parse_count("seed", self.seed, *SEED_RANGE))
        object.__setattr__(self, "chunk_size", parse_count("chunk-size", self.chunk_size, *CHUNK_SIZE_RANGE))
        object.__setattr__(self, "verify_max", parse_count("verify-max", self.verify_max, *VERIFY_MAX_RANGE))
        object.__setattr__(self, "verify_digits", parse_count("verify-digits", self.verify_digits,
                                                                  *VERIFY_DIGITS_RANGE))
        gap = check_range("verify-gap", self.verify_gap, 0.0, self.recipe.gap, lo_open=True, hi_open=True)
        object.__setattr__(self, "verify_gap", gap)
        object.__setattr__(self, "verify_max_collisions",
                           parse_count("verify-max-collisions", self.verify_max_collisions,
                                       *VERIFY_MAX_COLLISIONS_RANGE))
        if self.verify and 10.0 ** (-self.verify_digits) * 1e5 > gap:
            raise ParameterError("verify-gap", gap, f"verify-gap >= 1e{5 - self.verify_digits} at "
                                 f"{self.verify_digits} digits (the arithmetic must resolve the gap)")

    @property
    def n_chunks(self) -> int:
        """Chunks per point."""
        return -(-self.trials // self.chunk_size)

    def chunk_specs(self):
        """Every chunk of the sweep (a generator: no list of chunks is held), point by point, chunk by chunk."""
        for k, p in enumerate(self.points):
            for c in range(self.n_chunks):
                n = min(self.chunk_size, self.trials - c * self.chunk_size)
                yield ChunkSpec(point=k, r=p.r, eta=p.eta, I=p.I, recipe=self.recipe, seed=self.seed, chunk=c,
                                chunk_size=self.chunk_size, n_trials=n, capacity=self.verify_max)

    def signature(self) -> dict:
        """What a checkpoint must agree on to be reused: everything that changes a chunk's tallies."""
        return {"seed": self.seed, "chunk_size": self.chunk_size, "I": self.points[0].I, "nu": self.recipe.nu,
                "gap": self.recipe.gap, "max_collisions": self.recipe.max_collisions,
                "candidates_per_chunk": self.verify_max}


@dataclass(frozen=True)
class Progress:
    """What the observer sees after each finished chunk (or verified candidate, ``phase='verify'``)."""

    phase: str  # 'trials' or 'verify'
    done: int  # trials (or candidates) finished, including those loaded from the checkpoint
    total: int
    chunks_done: int
    chunks_total: int
    resumed: int  # trials (or candidates) loaded from the checkpoint instead of computed
    elapsed: float  # seconds since the start of this phase


@dataclass(frozen=True)
class ProbabilityResult:
    """Outcome of a sweep: one :class:`PointResult` per point, a status ('completed' or 'interrupted')."""

    points: tuple
    status: str
    message: str
    run: ProbabilityRun
    backend: dict
    trials_computed: int  # trials run by this call (not loaded from a checkpoint)
    trials_resumed: int
    seconds: float  # wall time of the trial phase
    verify_seconds: float = 0.0

    @property
    def trials_per_second(self) -> float:
        return self.trials_computed / self.seconds if self.seconds > 0 else math.nan


def point_result(tally: PointTally, run: ProbabilityRun, verifications: Sequence[Verification] = ()) -> PointResult:
    """Turn running tallies (and verification verdicts) into a :class:`PointResult`."""
    n = tally.trials
    k = int(tally.counts[codes.COLLAPSED])
    low, high = wilson_interval(k, n) if n else (math.nan, math.nan)
    fields = dict(
        r=tally.params.r, eta=tally.params.eta, I=tally.params.I, trials=n,
        flew_apart=int(tally.counts[codes.FLEW_APART]), collapsed=k,
        max_collisions=int(tally.counts[codes.MAX_COLLISIONS]), precision_lost=int(tally.counts[codes.PRECISION_LOST]),
        p=k / n if n else math.nan, p_low=low, p_high=high,
        mean_collisions=tally.total_collisions / n if n else math.nan,
        theta_hist=tally.theta_hist.copy(), collision_hist=tally.collision_hist.copy(),
        candidates=tuple(tally.candidates), complete=tally.chunks_done == run.n_chunks,
    )
    if verifications:
        checked = len(verifications)
        real = sum(v.verdict == "real" for v in verifications)
        false = sum(v.verdict == "false_alarm" for v in verifications)
        fields.update(verifications=tuple(verifications), checked=checked, real=real, false_alarms=false,
                      undecided=checked - real - false)
        if checked == k:  # every candidate checked: an exact count
            v_low, v_high = wilson_interval(real, n)
            fields.update(verified_collapses=float(real), p_verified=real / n, p_verified_low=v_low,
                          p_verified_high=v_high)
        else:  # a sample of the candidates: scale by the real fraction (both intervals combined, conservative)
            f_low, f_high = wilson_interval(real, checked)
            fields.update(verified_collapses=k * real / checked, p_verified=(k / n) * real / checked,
                          p_verified_low=low * f_low, p_verified_high=high * f_high)
    elif run.verify and k == 0:
        fields.update(verified_collapses=0.0, p_verified=0.0, p_verified_low=0.0, p_verified_high=high)
    return PointResult(**fields)


# ---------------------------------------------------------------------------------------------------------
# checkpoint
# ---------------------------------------------------------------------------------------------------------

CHECKPOINT_NAME = "checkpoint.jsonl"
_CHECKPOINT_KIND = "collapse-probability-checkpoint"
_CHECKPOINT_VERSION = 1


def _point_key(r: float, eta: float) -> str:
    return f"{r!r},{eta!r}"


def _chunk_to_json(spec: ChunkSpec, result: ChunkResult) -> str:
    hist = {str(code): {str(b): int(c) for b, c in enumerate(row) if c}
            for code, row in enumerate(result.collision_hist) if row.any()}
    record = {"r": spec.r, "eta": spec.eta, "chunk": spec.chunk, "n_trials": spec.n_trials,
              "counts": [int(c) for c in result.counts], "collision_hist": hist,
              "theta_hist": [int(c) for c in result.theta_hist], "total_collisions": result.total_collisions,
              "position_draws": result.position_draws,
              "candidates": [[int(t), float(th), int(n)] for t, th, n in result.candidates],
              "seconds": result.seconds}
    return json.dumps(record, separators=(",", ":"))


def _chunk_from_json(record: dict, point: int) -> ChunkResult:
    hist = np.zeros((mk.N_STATUS, mk.COLLISION_BINS), dtype=np.int64)
    for code, row in record["collision_hist"].items():
        for b, c in row.items():
            hist[int(code), int(b)] = int(c)
    candidates = np.array(record["candidates"], dtype=float).reshape(-1, mk.CAND_COLUMNS)
    return ChunkResult(point=point, chunk=int(record["chunk"]), n_trials=int(record["n_trials"]),
                       counts=np.array(record["counts"], dtype=np.int64), collision_hist=hist,
                       theta_hist=np.array(record["theta_hist"], dtype=np.int64),
                       total_collisions=int(record["total_collisions"]),
                       position_draws=int(record["position_draws"]), candidates=candidates,
                       seconds=float(record.get("seconds", 0.0)))


#: Keys of a chunk record: all required except ``seconds`` (timing only, not a tally).
_RECORD_KEYS = frozenset({"r", "eta", "chunk", "n_trials", "counts", "collision_hist", "theta_hist",
                          "total_collisions", "position_draws", "candidates"})
_OPTIONAL_RECORD_KEYS = frozenset({"seconds"})
#: Status codes a Monte Carlo trial can end with (the kernel counts an exhausted cap as MAX_COLLISIONS).
_TRIAL_OUTCOMES = (codes.FLEW_APART, codes.COLLAPSED, codes.MAX_COLLISIONS, codes.PRECISION_LOST)


def _is_int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) and math.isfinite(x)


def _without_timing(record: dict) -> dict:
    return {k: v for k, v in record.items() if k != "seconds"}


def _checkpoint_record_problem(record, run: ProbabilityRun) -> str:
    """What is wrong with one checkpoint chunk record of ``run`` ('' if nothing).

    Checks keys and types; the chunk index within the run (``0 <= chunk < run.n_chunks``) and ``1 <= n_trials <=``
    the trials of that chunk; outcome counts non-negative, only at trial outcomes, summing to ``n_trials``; the
    collision histogram's rows summing to the outcome counts and bracketing ``total_collisions``; the theta
    histogram summing to the collapses; ``n_trials <= position_draws``; and the candidates (exactly
    ``min(collapses, candidates per chunk)``, trial numbers inside the chunk, ``0 <= theta <= 180``,
    ``1 <= collisions <= max_collisions``).
    """
    if not isinstance(record, dict):
        return "not a JSON object"
    missing = sorted(_RECORD_KEYS - record.keys())
    if missing:
        return f"missing field(s) {', '.join(missing)}"
    extra = sorted(record.keys() - _RECORD_KEYS - _OPTIONAL_RECORD_KEYS)
    if extra:
        return f"unknown field(s) {', '.join(extra)}"
    r, eta, chunk, n = record["r"], record["eta"], record["chunk"], record["n_trials"]
    if not (_is_real(r) and _is_real(eta)):
        return "r and eta must be finite numbers"
    if not _is_int(chunk) or not 0 <= chunk < run.n_chunks:
        return (f"chunk index {chunk!r} outside 0..{run.n_chunks - 1} (--trials {run.trials} at --chunk-size "
                f"{run.chunk_size}; resume with the same --trials or more)")
    most = min(run.chunk_size, run.trials - chunk * run.chunk_size)
    if not _is_int(n) or not 1 <= n <= most:
        return f"n_trials {n!r} of chunk {chunk} outside 1..{most}"
    counts = record["counts"]
    if not (isinstance(counts, list) and len(counts) == mk.N_STATUS and all(_is_int(c) and c >= 0 for c in counts)):
        return f"counts must be {mk.N_STATUS} non-negative whole numbers"
    if any(c for code, c in enumerate(counts) if code not in _TRIAL_OUTCOMES):
        return "counts at a status no trial can end with"
    if sum(counts) != n:
        return f"the outcome counts sum to {sum(counts)}, not to the chunk's n_trials {n}"
    hist = record["collision_hist"]
    if not isinstance(hist, dict):
        return "collision_hist must be an object"
    edges = mk.collision_bin_edges()
    low = high = 0
    for code_text, row in hist.items():
        if not (code_text.isdigit() and int(code_text) < mk.N_STATUS and isinstance(row, dict)):
            return f"collision_hist has a bad status key {code_text!r}"
        code = int(code_text)
        total = 0
        for bin_text, c in row.items():
            if not (bin_text.isdigit() and int(bin_text) < mk.COLLISION_BINS and _is_int(c) and c > 0):
                return f"collision_hist[{code_text}] has a bad entry {bin_text!r}: {c!r}"
            b = int(bin_text)
            total += c
            low += int(edges[b]) * c
            high += (int(edges[b + 1]) - 1 if b + 1 < mk.COLLISION_BINS else 2**63 - 1) * c
        if total != counts[code]:
            return f"collision_hist[{code_text}] sums to {total}, not to counts[{code}] = {counts[code]}"
    for code, c in enumerate(counts):
        if c and str(code) not in hist:
            return f"collision_hist has no row for the {c} trials of status {code}"
    total_collisions = record["total_collisions"]
    if not _is_int(total_collisions) or not low <= total_collisions <= min(high, n * run.recipe.max_collisions):
        return f"total_collisions {total_collisions!r} disagrees with collision_hist"
    theta = record["theta_hist"]
    if not (isinstance(theta, list) and len(theta) == mk.THETA_BINS and all(_is_int(c) and c >= 0 for c in theta)):
        return f"theta_hist must be {mk.THETA_BINS} non-negative whole numbers"
    if sum(theta) != counts[codes.COLLAPSED]:
        return f"theta_hist sums to {sum(theta)}, not to the {counts[codes.COLLAPSED]} collapses"
    draws = record["position_draws"]
    if not _is_int(draws) or draws < n:
        return f"position_draws {draws!r} below n_trials {n}"
    candidates = record["candidates"]
    expected = min(counts[codes.COLLAPSED], run.verify_max)
    if not isinstance(candidates, list):
        return "candidates must be a list"
    if len(candidates) != expected:
        return f"expected {expected} candidate collapse(s), found {len(candidates)}"
    first = chunk * run.chunk_size
    for item in candidates:
        if not (isinstance(item, list) and len(item) == mk.CAND_COLUMNS and _is_int(item[0]) and _is_real(item[1])
                and _is_int(item[2])):
            return f"bad candidate {item!r}"
        trial, angle, collisions = item
        if not (first <= trial < first + n and 0.0 <= angle <= 180.0 and 1 <= collisions <= run.recipe.max_collisions):
            return f"candidate {item!r} outside chunk {chunk} (trials {first}..{first + n - 1}) or out of range"
    seconds = record.get("seconds", 0.0)
    if not _is_real(seconds) or seconds < 0:
        return f"seconds {seconds!r} is not a finite duration >= 0"
    return ""


def _atomic_write_lines(path: Path, lines: Sequence[str]) -> None:
    """Replace ``path`` by ``lines`` atomically (temporary file in the same folder, fsync, ``os.replace``)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write("".join(line + "\n" for line in lines))
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise RunError(f"cannot write {path}: {exc.strerror or exc}") from None


class Checkpoint:
    """Append-only record of finished chunks (JSON lines: one header, then one line per chunk).

    Each line is written, flushed and fsynced as its chunk finishes, so a killed run loses at most the chunks
    that were running. On resume a torn (unterminated, unparsable) last line is dropped; every other line must
    be a valid chunk record (:func:`_checkpoint_record_problem`), else :class:`InputFileError` names the file
    and line: a reused chunk goes straight into the published counts. Chunks are matched by (r, eta, chunk,
    n_trials) under the same :meth:`ProbabilityRun.signature`.
    """

    def __init__(self, path: Path, run: ProbabilityRun, resume: bool):
        self.path = Path(path)
        self.run = run
        self.signature = run.signature()
        self.finished: dict[tuple, dict] = {}
        lines = []
        if self.path.exists():
            if not resume:
                raise InputFileError(self.path, "holds the checkpoint of an earlier run: pass --resume to continue "
                                     "it, or choose another --out folder")
            lines = self._load()
        header = json.dumps({"kind": _CHECKPOINT_KIND, "version": _CHECKPOINT_VERSION,
                             "signature": self.signature}, separators=(",", ":"))
        # Rewrite the file cleanly (header + every intact line) so a torn tail cannot glue onto the next append.
        _atomic_write_lines(self.path, [header, *lines])
        try:
            self._handle = open(self.path, "a", encoding="utf-8")
        except OSError as exc:
            raise RunError(f"cannot append to {self.path}: {exc.strerror or exc}") from None

    def _load(self) -> list[str]:
        try:
            text = self.path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputFileError(self.path, f"cannot read the checkpoint ({exc})") from None
        raw = text.split("\n")
        try:
            header = json.loads(raw[0])
        except (json.JSONDecodeError, IndexError):
            raise InputFileError(self.path, "not a collapse probability checkpoint (bad header line)") from None
        if not isinstance(header, dict) or header.get("kind") != _CHECKPOINT_KIND:
            raise InputFileError(self.path, "not a collapse probability checkpoint")
        if header.get("version") != _CHECKPOINT_VERSION:
            raise InputFileError(self.path, f"line 1: checkpoint version {header.get('version')!r}, this program "
                                 f"reads version {_CHECKPOINT_VERSION}")
        if header.get("signature") != self.signature:
            theirs = header.get("signature") or {}
            if not isinstance(theirs, dict):
                theirs = {}
            diff = ", ".join(f"{k}: checkpoint {theirs.get(k)!r} vs now {v!r}" for k, v in self.signature.items()
                             if theirs.get(k) != v)
            raise InputFileError(self.path, f"was written with different settings ({diff}); resume with the "
                                 "same --seed, --chunk-size, --I, --nu, --gap, --max-collisions and --verify-max")
        kept = []
        last = len(raw) - 1  # raw[last] is '' when the file ends with a newline, else an unterminated line
        for number, line in enumerate(raw[1:], start=2):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                if number - 1 == last:  # the unterminated last line, torn by a kill: that chunk is run again
                    continue
                raise InputFileError(self.path, f"line {number}: not a JSON chunk record; the checkpoint is "
                                     "damaged (remove it to start afresh)") from None
            problem = _checkpoint_record_problem(record, self.run)
            if problem:
                raise InputFileError(self.path, f"line {number}: {problem}; the checkpoint is damaged or was "
                                     "edited (remove it to start afresh)")
            key = (_point_key(float(record["r"]), float(record["eta"])), int(record["chunk"]),
                   int(record["n_trials"]))
            if key in self.finished:  # the same chunk twice: harmless if identical (chunks are deterministic)
                if _without_timing(self.finished[key]) != _without_timing(record):
                    raise InputFileError(self.path, f"line {number}: chunk {key[1]} at r = {record['r']!r}, eta = "
                                         f"{record['eta']!r} is recorded twice with different tallies")
                continue
            self.finished[key] = record
            kept.append(line)
        return kept

    def has(self, spec: ChunkSpec) -> bool:
        return (_point_key(spec.r, spec.eta), spec.chunk, spec.n_trials) in self.finished

    def lookup(self, spec: ChunkSpec) -> ChunkResult | None:
        record = self.finished.get((_point_key(spec.r, spec.eta), spec.chunk, spec.n_trials))
        return None if record is None else _chunk_from_json(record, spec.point)

    def append(self, spec: ChunkSpec, result: ChunkResult) -> None:
        try:
            self._handle.write(_chunk_to_json(spec, result) + "\n")
            self._handle.flush()
            os.fsync(self._handle.fileno())
        except OSError as exc:
            raise RunError(f"cannot append to {self.path}: {exc.strerror or exc}") from None

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._handle.close()


# ---------------------------------------------------------------------------------------------------------
# verification
# ---------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class VerifySpec:
    """One candidate to re-run in extended precision (picklable, for the back-end)."""

    point: int
    r: float
    eta: float
    I: float  # noqa: E741
    nu: float
    seed: int
    chunk_size: int
    trial: int
    digits: int
    gap: float
    max_collisions: int


def verify_candidate(spec: VerifySpec) -> Verification:
    """Re-run one candidate from its initial condition in mpmath at ``digits`` digits down to gap ``spec.gap``.

    'real': it collapses again at the deeper threshold; 'false_alarm': it flies apart; 'undecided': collision
    cap or precision lost in extended precision. Uses the three-body driver's generic twin engine.
    """
    from collapsecli.core import three_body as tb

    params = CollisionParams(spec.r, spec.eta, spec.I)
    start = trial_initial_condition(spec.seed, params, spec.trial, nu=spec.nu, chunk_size=spec.chunk_size)
    scene = tb.Scene(start.x, start.v, start.w, "seed", {"seed": spec.seed, "trial": spec.trial})
    settings = tb.RunSettings(gap_threshold=spec.gap, max_collisions=spec.max_collisions, digits=spec.digits,
                              record=True)
    result = tb.run_three_body(params, scene, settings)
    verdict = {"collapsed": "real", "flew_apart": "false_alarm"}.get(result.status, "undecided")
    gaps = result.sequence[:, tb.COL_NEXT_GAP] if result.sequence.shape[0] else np.array([math.nan])
    gaps = gaps[np.isfinite(gaps)]
    return Verification(trial=spec.trial, verdict=verdict, status=result.status, collisions=int(result.n_collisions),
                        min_gap=float(gaps.min()) if gaps.size else math.nan)


# ---------------------------------------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------------------------------------

Observer = Callable[[Progress], None]


def estimate_probabilities(run: ProbabilityRun, backend=None, *, checkpoint: Path | None = None,
                           resume: bool = False, observer: Observer | None = None) -> ProbabilityResult:
    """Collapse probability at every point of ``run`` (the one core call of ``collapse probability``).

    backend:    a :mod:`collapsecli.core.backend` back-end (default: serial, in this process).
    checkpoint: path of the checkpoint file (JSON lines); every finished chunk is appended to it.
    resume:     reuse the finished chunks of an existing checkpoint (else an existing one is an error).
    observer:   called with a :class:`Progress` after every chunk (and verified candidate).

    SIGINT (KeyboardInterrupt) stops the run: the result then has status 'interrupted' and holds the finished
    chunks, which are also in the checkpoint; resuming gives the same tallies as an uninterrupted run.
    """
    from collapsecli.core.backend import SerialBackend

    backend = backend if backend is not None else SerialBackend()
    tallies = [PointTally(params=p) for p in run.points]
    total = run.trials * len(run.points)
    n_specs = run.n_chunks * len(run.points)
    store = Checkpoint(checkpoint, run, resume) if checkpoint is not None else None
    started = time.perf_counter()
    state = {"done": 0, "chunks": 0, "resumed": 0}
    status, message = COMPLETED, "every trial finished"

    def report(phase="trials", done=None, tot=None):
        if observer is not None:
            observer(Progress(phase=phase, done=state["done"] if done is None else done,
                              total=total if tot is None else tot, chunks_done=state["chunks"],
                              chunks_total=n_specs, resumed=state["resumed"],
                              elapsed=time.perf_counter() - started))

    try:
        if store is not None:  # load the finished chunks first, so progress starts at what is already done
            for spec in run.chunk_specs():
                found = store.lookup(spec)
                if found is not None:
                    tallies[spec.point].add(found, run.verify_max)
                    state["done"] += spec.n_trials
                    state["resumed"] += spec.n_trials
                    state["chunks"] += 1
        report()
        todo = (spec for spec in run.chunk_specs() if store is None or not store.has(spec))

        def on_result(_index, spec: ChunkSpec, result: ChunkResult):
            if store is not None:
                store.append(spec, result)
            tallies[spec.point].add(result, run.verify_max)
            state["done"] += spec.n_trials
            state["chunks"] += 1
            report()

        try:
            backend.map(run_chunk, todo, on_result)
        except KeyboardInterrupt:
            status = INTERRUPTED
            message = (f"interrupted after {state['chunks']} of {n_specs} chunks; the finished chunks are kept"
                       + (" in the checkpoint: run again with --resume" if store is not None else ""))
    finally:
        if store is not None:
            store.close()
    seconds = time.perf_counter() - started
    computed = state["done"] - state["resumed"]

    verify_seconds = 0.0
    verdicts: list[list[Verification]] = [[] for _ in run.points]
    if run.verify and status == COMPLETED:
        verify_started = time.perf_counter()
        vspecs = [VerifySpec(point=k, r=t.params.r, eta=t.params.eta, I=t.params.I, nu=run.recipe.nu,
                             seed=run.seed, chunk_size=run.chunk_size, trial=c.trial, digits=run.verify_digits,
                             gap=run.verify_gap, max_collisions=run.verify_max_collisions)
                  for k, t in enumerate(tallies) for c in t.candidates]
        checked = [0]

        def on_verified(_index, spec: VerifySpec, verdict: Verification):
            verdicts[spec.point].append(verdict)
            checked[0] += 1
            if observer is not None:
                observer(Progress(phase="verify", done=checked[0], total=len(vspecs), chunks_done=checked[0],
                                  chunks_total=len(vspecs), resumed=0,
                                  elapsed=time.perf_counter() - verify_started))

        try:
            backend.map(verify_candidate, vspecs, on_verified)
        except KeyboardInterrupt:
            status = INTERRUPTED
            message = "interrupted during verification; the trial tallies are complete (in the checkpoint)"
            verdicts = [[] for _ in run.points]
        for v in verdicts:
            v.sort(key=lambda item: item.trial)
        verify_seconds = time.perf_counter() - verify_started

    points = tuple(point_result(t, run, verdicts[k]) for k, t in enumerate(tallies))
    return ProbabilityResult(points=points, status=status, message=message, run=run, backend=backend.describe(),
                             trials_computed=computed, trials_resumed=state["resumed"], seconds=seconds,
                             verify_seconds=verify_seconds)
