"""The random trial of three disks: its recipe, its seeded random streams and the replay of one trial.

Recipe (the default random initial condition of ``collapse probability``; later work compares against it)
    Three disks (unit radius and mass, DESIGN.md section 2) with centres uniform in a square of side
    ``L = sqrt(3 pi / nu)`` (area fraction ``nu``, default 0.2, so ``L ~ 6.86``); the whole configuration is
    drawn again if any pair overlaps. Velocities: normal, mean 0, variance 1 per component. Spins omega: normal,
    mean 0, variance ``1/I`` (equipartition ``I <omega^2> = <v_x^2>``); for eta = 1 the spins play no role and
    are not drawn. Then the centre of mass is moved to the origin and its velocity subtracted (the centre-of-mass
    frame; spins unchanged). Free space, no walls. Each trial runs the three-body float64 engine from that state
    until the disks fly apart, collapse by the separation criterion (gap of the next colliding pair below
    ``gap_threshold``, default 1e-12, right after a collision), lose float64 precision, or reach
    ``max_collisions``.

Random streams (:data:`STREAMS`; the default :data:`STREAM`)
    Trials are grouped in chunks of ``chunk_size`` consecutive trials, each chunk with its own stream seeded by
    ``SeedSequence(seed, spawn_key=(c,))``. Tallies therefore depend only on ``(seed, trials, chunk_size)``, the
    stream and the parameters - not on the number of processes, their order or the machine. Every parameter point
    uses the same streams (common random numbers), so the points of a sweep are compared on the same initial
    conditions (except that eta = 1 draws no spins). Two versions draw the same law of the initial condition:

    ``disks2d/1`` (collapse <= 0.2.0): ``Generator(PCG64(...))`` (:func:`chunk_generator`); per trial x0, y0, x1,
    y1, x2, y2 until no pair overlaps, then six velocity normals and three spin normals, and the centre of mass
    subtracted.
    ``disks2d/2`` (the default): numpy's SFC64 inlined in the kernel (:func:`chunk_state`); an attempt at the
    positions stops at the first overlap (disks 0-1 before disk 2 is drawn); the velocities are drawn in the
    centre-of-mass frame (two normals per component, the same Gaussian law); the spins only for a trial with a
    pair on a collision course (the others end flew_apart with 0 collisions whatever their spins). The proofs are
    in :func:`collapsecli.kernels.monte_carlo.sample_start_v2`. Counts for a seed differ from ``disks2d/1``;
    their law does not.

Reproducing one trial (used by ``collapse three-body --seed S`` and by the verification of candidates)
    :func:`trial_initial_condition` returns the state global trial number ``trial`` (0-based) of a run with root
    seed ``seed`` started from. Everything that changes the stream must be the run's: ``seed``, ``chunk_size``,
    ``nu`` (the square's side), ``I`` (the spin variance) and whether spins are drawn (eta < 1).
    :func:`replay_command` writes the ``collapse three-body`` command line that replays one trial.

This module sits below both :mod:`collapsecli.core.monte_carlo` (which runs the trials) and
:mod:`collapsecli.core.three_body` (which replays one), so neither has to import the other for it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import FLOAT64_THRESHOLD
from collapsecli.kernels import monte_carlo as mk

#: The recipe's name and the version of its random stream, ``NAME/VERSION``: what a (seed, chunk, trial) draws.
#: Recorded in metadata.json and in the checkpoint's signature. Any change that makes a seed draw other numbers
#: (order or number of draws, the transform of a draw) must add a new version beside this one and keep this one
#: replayable; a second recipe (e.g. three spheres in 3D) gets a name of its own. Checkpoints written before the
#: stream was recorded (collapse <= 0.2.0) drew this stream.
#: ``disks2d/1``: the stream of collapse <= 0.2.0 (numpy Generator on PCG64); ``disks2d/2``: numpy's SFC64 inlined,
#: fewer draws per trial, the same law (see the module docstring).
STREAM_V1 = "disks2d/1"
STREAM_V2 = "disks2d/2"
STREAMS = (STREAM_V1, STREAM_V2)
STREAM = STREAM_V2
#: Default area fraction of the placement square (paper: the probability is roughly proportional to it).
DEFAULT_NU = 0.2
#: Largest area fraction accepted. The centres are placed uniformly in the square and the whole configuration is
#: redrawn on overlap: about 1 draw in 2 is accepted at nu = 0.2 and 1 in 8 at nu = 0.6 (tests check the sampler
#: against an independent count), and the acceptance falls to zero at nu ~ 2.5, where three disks no longer fit
#: in the square. Beyond 0.6 the placement would dominate the cost and the "free space" picture is lost.
NU_MAX = 0.6
#: Default separation criterion (paper, McNamara & Young): gap below 1e-12 right after a collision.
DEFAULT_GAP = FLOAT64_THRESHOLD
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
#: Default number of trials per chunk (one random stream, one checkpoint line, ~20-100 ms of work).
DEFAULT_CHUNK_SIZE = 100_000

# Allowed ranges of the count options (lo, hi), checked before any work; documented in the CLI help.
#: Trials per parameter point: the tallies are int64 and 1e15 trials are ~10 core-years.
TRIALS_RANGE = (1, 10**15)
#: Trials per chunk: a chunk is one task and one checkpoint line; 1e9 trials are ~4 core-minutes at ~4e6/s.
CHUNK_SIZE_RANGE = (1, 10**9)
#: Collision cap per trial (see MAX_MAX_COLLISIONS).
MAX_COLLISIONS_RANGE = (1, MAX_MAX_COLLISIONS)
#: Root seed: numpy.random.SeedSequence takes any non-negative integer; metadata and --seed keep it in int64.
SEED_RANGE = (0, 2**63 - 1)
#: Global trial numbers (0-based) a run can have: below the largest --trials per point, so a replay of a trial
#: no run can have is refused rather than replaying a stream no run drew.
TRIAL_RANGE = (0, TRIALS_RANGE[1] - 1)


def _bound(n: int) -> str:
    """An integer bound as the user would type it: 1e15 for a power of ten >= 1e6 (1e15 - 1 just below one),
    else 1024 or 12,345 style."""
    n = int(n)
    if n >= 10**6 and 10 ** (len(str(n)) - 1) == n:
        return f"1e{len(str(n)) - 1}"
    if n >= 10**6 and 10 ** len(str(n)) == n + 1:  # 999999999999999 -> 1e15 - 1
        return f"1e{len(str(n))} - 1"
    return f"{n:,}" if n >= 10**4 else str(n)


def _whole_number(text: str):
    """The integer ``text`` denotes exactly ('100000', '1e7', '2.0'), or None if it denotes none."""
    try:
        return int(text)  # exact for any length of digits
    except (TypeError, ValueError):
        pass
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(x) or x != math.floor(x):
        return None
    return int(x)


def parse_count(name: str, value, lo: int = 1, hi: int | None = None) -> int:
    """A whole number from text such as ``1e7`` or ``100000`` (``lo <= n <= hi``), else :class:`ParameterError`
    naming the option ``name`` and its range. (The range's text is formed only for the error: a run asks this of
    every candidate's trial number.)"""
    allowed = lambda: f"{_bound(lo)} <= {name}" + (f" <= {_bound(hi)}" if hi is not None else "")  # noqa: E731
    if isinstance(value, bool):
        raise ParameterError(name, value, f"a whole number {allowed()}")
    n = int(value) if isinstance(value, (int, np.integer)) else _whole_number(str(value).strip())
    if n is None:
        raise ParameterError(name, value, f"a whole number {allowed()}")
    if n < lo or (hi is not None and n > hi):
        raise ParameterError(name, value, allowed())
    return n


@dataclass(frozen=True, init=False)
class TrialRecipe:
    """The random initial condition and the stop rules of one trial.

    nu:             area fraction of the placement square, 0 < nu <= NU_MAX; side ``L = sqrt(3 pi / nu)``.
    gap_threshold:  separation criterion (surface gap, units of R), MIN_GAP <= gap_threshold < 1 (``--gap``;
                    ``gap=`` is accepted as the earlier name).
    max_collisions: collision cap of one trial, 1 <= max_collisions <= MAX_MAX_COLLISIONS (1e9).
    stream:         the random stream's version, one of :data:`STREAMS` (``--stream``; default :data:`STREAM`;
                    kept in the field ``stream_id``, so that a recipe of another dimension can name its own).
    """

    nu: float
    gap_threshold: float
    max_collisions: int
    stream_id: str

    def __init__(self, nu: float = DEFAULT_NU, gap_threshold: float = DEFAULT_GAP,
                 max_collisions: int = DEFAULT_MAX_COLLISIONS, *, gap: float | None = None, stream: str = STREAM):
        if gap is not None:
            gap_threshold = gap
        object.__setattr__(self, "stream_id", check_stream(stream))
        object.__setattr__(self, "nu", check_range("nu", nu, 0.0, NU_MAX, lo_open=True))
        object.__setattr__(self, "gap_threshold", check_range("gap", gap_threshold, MIN_GAP, 1.0, hi_open=True))
        object.__setattr__(self, "max_collisions", parse_count("max-collisions", max_collisions,
                                                               *MAX_COLLISIONS_RANGE))

    @property
    def gap(self) -> float:
        """The earlier name of :attr:`gap_threshold`."""
        return self.gap_threshold

    @property
    def side(self) -> float:
        """Side of the placement square, ``sqrt(3 pi / nu)`` (units of R)."""
        return math.sqrt(3.0 * math.pi / self.nu)


    @property
    def stream(self) -> str:
        """The recipe's name and stream version (one of :data:`STREAMS`)."""
        return self.stream_id


def check_stream(stream) -> str:
    """``stream`` if it is one of :data:`STREAMS`, else :class:`ParameterError` naming ``--stream``."""
    if stream not in STREAMS:
        raise ParameterError("stream", stream, " or ".join(STREAMS))
    return stream


def spin_scale(params: CollisionParams) -> float:
    """Standard deviation of a drawn spin omega, ``1/sqrt(I)`` (equipartition with one velocity component)."""
    return 1.0 / math.sqrt(params.I)


def chunk_generator(seed: int, chunk: int) -> np.random.Generator:
    """The random stream of chunk ``chunk``: ``Generator(PCG64(SeedSequence(seed, spawn_key=(chunk,))))``."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(chunk),))))


def chunk_state(seed: int, chunk: int) -> np.ndarray:
    """The SFC64 state (uint64 (4,): a, b, c, counter) of chunk ``chunk`` in stream ``disks2d/2``: numpy's
    ``SFC64(SeedSequence(seed, spawn_key=(chunk,)))`` after its own seeding and warm-up; the kernel draws on from
    it exactly as ``Generator(SFC64(...))`` would (:mod:`collapsecli.kernels.random_stream`)."""
    bits = np.random.SFC64(np.random.SeedSequence(int(seed), spawn_key=(int(chunk),)))
    return np.array(bits.state["state"]["state"], dtype=np.uint64)


def chunk_generator_v2(seed: int, chunk: int) -> np.random.Generator:
    """Chunk ``chunk``'s stream of ``disks2d/2`` as a numpy Generator (for the slow twin and the tests)."""
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence(int(seed), spawn_key=(int(chunk),))))


@dataclass(frozen=True)
class InitialCondition:
    """Positions ``x`` (3, 2), velocities ``v`` (3, 2) and spins ``w`` (omega, (3,)) of three disks (float64)."""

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


#: e1, e2 of the centre-of-mass velocities of ``disks2d/2`` (:func:`collapsecli.kernels.monte_carlo.sample_start_v2`).
_E1, _E2 = 1.0 / math.sqrt(2.0), 1.0 / math.sqrt(6.0)


def sample_positions_velocities_twin(rng: np.random.Generator, side: float):
    """Plain-Python twin of :func:`collapsecli.kernels.monte_carlo.sample_start_v2` on a numpy Generator of
    stream ``disks2d/2``: ``(x, v, draws)``, bit-identical to the kernel for the same generator state."""
    draws = 0
    while True:
        draws += 1
        pos = [[side * rng.random(), side * rng.random()] for _ in range(2)]
        if (pos[1][0] - pos[0][0]) ** 2 + (pos[1][1] - pos[0][1]) ** 2 < 4.0:
            continue
        pos.append([side * rng.random(), side * rng.random()])
        if all((pos[2][0] - pos[k][0]) ** 2 + (pos[2][1] - pos[k][1]) ** 2 >= 4.0 for k in range(2)):
            break
    x = np.array(pos)
    v = np.empty((3, 2))
    for d in range(2):
        g1, g2 = rng.standard_normal(), rng.standard_normal()
        v[:, d] = (g1 * _E1 + g2 * _E2, g2 * _E2 - g1 * _E1, -2.0 * (g2 * _E2))
        x[:, d] -= (x[0, d] + x[1, d] + x[2, d]) / 3.0
    return x, v, draws


def trial_initial_condition(seed: int, params: CollisionParams | None = None, trial: int = 0, *,
                            nu: float = DEFAULT_NU, chunk_size: int = DEFAULT_CHUNK_SIZE,
                            stream: str = STREAM) -> InitialCondition:
    """Initial condition of global trial number ``trial`` (0-based) of a Monte Carlo run with root seed ``seed``.

    ``params`` supplies ``I`` (spin variance 1/I) and whether spins are drawn (not for eta = 1, so from the
    second trial of a chunk on the stream differs); r does not matter. Default: the paper's I = 1.5, rotating.
    ``nu``, ``chunk_size`` and ``stream`` must be those of the run. Returns an :class:`InitialCondition`, which
    also unpacks as ``x, v, w = ...``. Cost: replaying up to ``chunk_size`` draws of the trial's chunk (milliseconds).
    """
    seed = parse_count("seed", seed, *SEED_RANGE)
    trial = parse_count("trial", trial, *TRIAL_RANGE)
    chunk_size = parse_count("chunk-size", chunk_size, *CHUNK_SIZE_RANGE)
    params = CollisionParams(0.0, 0.0) if params is None else params
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    side = TrialRecipe(nu=nu, stream=stream).side
    chunk, offset = divmod(trial, chunk_size)
    x, v, w = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
    if stream == STREAM_V1:
        rng = chunk_generator(seed, chunk)
        mk.skip_trials(rng, offset, side, spin_scale(params), params.rotating)
        mk.sample_initial_condition(rng, side, spin_scale(params), params.rotating, x, v, w)
    else:
        state = chunk_state(seed, chunk)
        with np.errstate(over="ignore"):  # uint64 arithmetic wraps (warns only without the JIT)
            mk.skip_trials_v2(state, offset, side, spin_scale(params), params.rotating)
            mk.sample_initial_condition_v2(state, side, spin_scale(params), params.rotating, x, v, w)
    return InitialCondition(x=x, v=v, w=w)


def _number_text(x: float) -> str:
    """The shortest text that reads back as the float ``x`` (0.1, 1e-12, 1.5)."""
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


def replay_command(seed: int, trial: int, params: CollisionParams, nu: float = DEFAULT_NU,
                   chunk_size: int = DEFAULT_CHUNK_SIZE, gap_threshold: float = DEFAULT_GAP,
                   max_collisions: int = DEFAULT_MAX_COLLISIONS, stream: str | None = None) -> str:
    """The ``collapse three-body`` command that replays global trial ``trial`` of a probability run with root
    seed ``seed`` at ``params`` (r, eta, I), placement density ``nu``, ``chunk_size`` trials per stream, the random
    ``stream`` (written as ``--stream`` when given; three-body's default is :data:`STREAM`), and the same stop
    rules (``gap_threshold``, ``max_collisions``): the same initial condition, run by the same float64 engine.
    Every option is written out, defaults included, so the line stays right if a default changes."""
    trial = parse_count("trial", trial, *TRIAL_RANGE)
    if not isinstance(params, CollisionParams):  # before the cache: an unhashable argument gets this error too
        raise ParameterError("params", params, "a CollisionParams")
    head, tail = _replay_words(seed, params, nu, chunk_size, gap_threshold, max_collisions, stream)
    return f"{head} --trial {trial} {tail}"


@functools.lru_cache(maxsize=64)
def _replay_words(seed, params, nu, chunk_size, gap_threshold, max_collisions, stream) -> tuple[str, str]:
    """The words of :func:`replay_command` before and after ``--trial N``, checked once per run and point (a run
    with 1e4 candidates asks for them 1e4 times)."""
    seed = parse_count("seed", seed, *SEED_RANGE)
    chunk_size = parse_count("chunk-size", chunk_size, *CHUNK_SIZE_RANGE)
    recipe = TrialRecipe(nu=nu, gap_threshold=gap_threshold, max_collisions=max_collisions,
                         stream=STREAM if stream is None else stream)
    head = ["collapse", "three-body", "--r", _number_text(params.r), "--eta", _number_text(params.eta),
            "--I", _number_text(params.I), "--seed", str(seed)]
    tail = ["--chunk-size", str(chunk_size), *(("--stream", stream) if stream is not None else ()),
            "--nu", _number_text(recipe.nu),
            "--gap", _number_text(recipe.gap_threshold), "--max-collisions", str(recipe.max_collisions)]
    return " ".join(head), " ".join(tail)
