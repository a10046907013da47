"""The sweep: collapse probabilities at every parameter point of a :class:`ProbabilityRun`.

:func:`estimate_probabilities` is the one core call of ``collapse probability``: it hands the run's chunks
(:mod:`collapsecli.core.monte_carlo.chunks`) to a :mod:`collapsecli.core.backend`, adds each finished chunk to
its point's tallies and to the checkpoint (:mod:`collapsecli.core.monte_carlo.ledger`), reports progress through
an observer, and, if asked, verifies the candidate collapses (:mod:`collapsecli.core.monte_carlo.verify`).
A parameter point is identified by its frozen :class:`~collapsecli.core.params.CollisionParams` everywhere:
in the run, the chunk specs, the tallies, the checkpoint and the verification specs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Optional

from collapsecli.core.backend import SerialBackend
from collapsecli.core.errors import ParameterError
from collapsecli.core.monte_carlo.chunks import ChunkResult, ChunkSpec, run_chunk
from collapsecli.core.monte_carlo.ledger import Checkpoint
from collapsecli.core.monte_carlo.results import PointTally, ProbabilityResult, point_result
from collapsecli.core.monte_carlo.verify import (DEFAULT_VERIFY_DIGITS, DEFAULT_VERIFY_GAP, DEFAULT_VERIFY_MAX,
                                                 DEFAULT_VERIFY_MAX_COLLISIONS, MIN_VERIFY_GAP, VERIFY_DIGITS_RANGE,
                                                 VERIFY_MAX_COLLISIONS_RANGE, VERIFY_MAX_RANGE, VerifyPlan)
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import digits_for_threshold
from collapsecli.core.run import Observer, Progress, Status
from collapsecli.core.trials import (CHUNK_SIZE_RANGE, DEFAULT_CHUNK_SIZE, SEED_RANGE, TRIALS_RANGE, TrialRecipe,
                                     parse_count, replay_command)

#: How the initial condition is drawn, in words (recorded in metadata.json).
RECIPE_TEXT = ("centres uniform in a square of side sqrt(3 pi/nu), redrawn on overlap; v ~ N(0,1) per component; "
               "spins ~ N(0, 1/I) (none for eta = 1); centre-of-mass frame")


def _points(points) -> tuple:
    """The run's points: CollisionParams, at least one, each once, one value of I."""
    points = tuple(points)
    if not points:
        raise ParameterError("r", "", "at least one (r, eta) point")
    if not all(isinstance(p, CollisionParams) for p in points):
        raise TypeError("points must be CollisionParams")
    if len({p.I for p in points}) != 1:
        raise ParameterError("I", sorted({p.I for p in points}), "one value of I per sweep")
    if len(set(points)) != len(points):
        raise ParameterError("r", [(p.r, p.eta) for p in points], "each (r, eta) point once")
    return points


def default_climb_digits() -> int:
    """The fewest ``--verify-digits`` that can work: what the default climb's depth needs (1e-60; a deeper
    ``--verify-gap`` climbs deeper and needs more), :func:`~collapsecli.core.precision.digits_for_threshold`."""
    from collapsecli.core.monte_carlo.verify import VerifyPlan

    return digits_for_threshold(VerifyPlan().deep_gap)


@dataclass(frozen=True)
class ProbabilityRun:
    """A sweep: every (r, eta) of ``points`` at ``trials`` trials each, with one recipe and seed.

    points:      parameter points (one ``CollisionParams`` each, each once, one I).
    trials:      trials per point, 1 <= trials <= 1e15 (text such as '1e7' accepted).
    seed:        root seed of the chunk streams (>= 0).
    chunk_size:  trials per chunk (>= 1); tallies depend on (seed, trials, chunk_size).
    recipe:      the random initial condition and stop rules.
    verify:      verify every candidate collapse on the precision ladder (the default; False: criterion only).
    verify_max:  candidates per chunk kept (and, with ``verify``, verified), the first ones by trial number;
                 None (the default) = every one.
    verify_gap:  threshold of the first rung (double-double for >= 1e-28), below ``recipe.gap_threshold``;
    verify_digits: mpmath digits of the climb (None: from its depth); verify_max_collisions: cap of each run.
    """

    points: tuple
    trials: int
    seed: int = 0
    chunk_size: int = DEFAULT_CHUNK_SIZE
    recipe: TrialRecipe = TrialRecipe()
    verify: bool = True
    verify_max: int | None = DEFAULT_VERIFY_MAX
    verify_digits: int | None = DEFAULT_VERIFY_DIGITS
    verify_gap: float = DEFAULT_VERIFY_GAP
    verify_max_collisions: int = DEFAULT_VERIFY_MAX_COLLISIONS

    def __post_init__(self):
        fix = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 - frozen
        fix("points", _points(self.points))
        fix("trials", parse_count("trials", self.trials, *TRIALS_RANGE))
        fix("seed", parse_count("seed", self.seed, *SEED_RANGE))
        fix("chunk_size", parse_count("chunk-size", self.chunk_size, *CHUNK_SIZE_RANGE))
        if self.verify_max is not None and not (isinstance(self.verify_max, str) and self.verify_max.strip() == "all"):
            fix("verify_max", parse_count("verify-max", self.verify_max, *VERIFY_MAX_RANGE))
        else:
            fix("verify_max", None)
        if self.verify_digits is not None and not (isinstance(self.verify_digits, str)
                                                   and self.verify_digits.strip() == "auto"):
            # the climb always reaches 1e-60 or deeper (VerifyPlan.deep_gap): fewer digits than that needs never work
            fix("verify_digits", parse_count("verify-digits", self.verify_digits, default_climb_digits(),
                                             VERIFY_DIGITS_RANGE[1]))
        else:
            fix("verify_digits", None)
        gap = check_range("verify-gap", self.verify_gap, MIN_VERIFY_GAP, self.recipe.gap_threshold, hi_open=True)
        fix("verify_gap", gap)
        fix("verify_max_collisions", parse_count("verify-max-collisions", self.verify_max_collisions,
                                                 *VERIFY_MAX_COLLISIONS_RANGE))
        deep = self.plan().deep_gap
        needed = digits_for_threshold(deep)  # the ladder's one rule, also stated in --help
        if self.verify and self.verify_digits is not None and self.verify_digits < needed:
            raise ParameterError("verify-digits", self.verify_digits, f"{needed} <= verify-digits <= "
                                 f"{VERIFY_DIGITS_RANGE[1]} (the climb goes to gap {deep:g}; the arithmetic must "
                                 "resolve it)")

    @classmethod
    def grid(cls, r_values: Iterable[float], eta_values: Iterable[float], I=1.5,  # noqa: E741
             **settings) -> "ProbabilityRun":
        """Every (r, eta) pair of the two value lists (r outer, eta inner; repeated pairs once) at one ``I``; the
        other settings are those of the constructor."""
        etas = [float(eta) for eta in eta_values]
        points = dict.fromkeys(CollisionParams(float(r), eta, I) for r in r_values for eta in etas)
        return cls(points=tuple(points), **settings)

    @property
    def I(self) -> float:  # noqa: E743 - the paper's symbol
        """The moment-of-inertia coefficient shared by every point."""
        return self.points[0].I

    @property
    def n_chunks(self) -> int:
        """Chunks per point."""
        return -(-self.trials // self.chunk_size)

    def chunk_specs(self):
        """Every chunk of the sweep (a generator: no list of chunks is held), point by point, chunk by chunk."""
        for params in self.points:
            for c in range(self.n_chunks):
                n_trials = min(self.chunk_size, self.trials - c * self.chunk_size)
                yield ChunkSpec(params=params, recipe=self.recipe, seed=self.seed, chunk=c,
                                chunk_size=self.chunk_size, n_trials=n_trials, capacity=self.verify_max,
                                verify=self.plan() if self.verify else None)

    def plan(self) -> VerifyPlan:
        """The ladder of the verification runs."""
        return VerifyPlan(gap_threshold=self.verify_gap, digits=self.verify_digits,
                          max_collisions=self.verify_max_collisions)

    def replay_command(self, point, trial: int) -> str:
        """The ``collapse three-body`` command that replays trial ``trial`` of ``point`` (a PointResult or
        CollisionParams) with the float64 engine, as this run drew it (:func:`collapsecli.core.trials.
        replay_command`)."""
        command = replay_command(self.seed, trial, getattr(point, "params", point), nu=self.recipe.nu,
                                 chunk_size=self.chunk_size, gap_threshold=self.recipe.gap_threshold,
                                 max_collisions=self.recipe.max_collisions,
                                 **({"stream": self.recipe.stream} if getattr(self.recipe, "dim", 2) == 2 else {}))
        if getattr(self.recipe, "dim", 2) == 3:  # 3D: the same options, replayed by three-body --dim 3
            command = command.replace("three-body", "three-body --dim 3", 1)
        return command

    def signature(self) -> dict:
        """What a checkpoint must agree on to be reused: everything that changes a chunk's record."""
        plan = self.plan()
        return {"stream": self.recipe.stream, "seed": self.seed, "chunk_size": self.chunk_size, "I": self.I,
                "nu": self.recipe.nu,
                "gap_threshold": self.recipe.gap_threshold, "max_collisions": self.recipe.max_collisions,
                "candidates_per_chunk": "all" if self.verify_max is None else self.verify_max,
                "verify": ({"gap_threshold": plan.gap_threshold, "rungs": [[str(a), g] for a, g in plan.rungs()],
                            "max_collisions": plan.max_collisions} if self.verify else None),
                **({"dim": 3, "recipe": self.recipe.name} if getattr(self.recipe, "dim", 2) == 3 else {})}

    def parameters(self) -> dict:
        """The run's parameters as recorded in metadata.json."""
        return {
            "r": sorted({p.r for p in self.points}), "eta": sorted({p.eta for p in self.points}), "I": self.I,
            "trials": self.trials, "nu": self.recipe.nu, "side_L": self.recipe.side,
            "gap_threshold": self.recipe.gap_threshold,
            "max_collisions": self.recipe.max_collisions, "chunk_size": self.chunk_size, "verify": self.verify,
            "verify_max": "all" if self.verify_max is None else self.verify_max, "verify_gap": self.verify_gap,
            "verify_rungs": [str(a) for a, _ in self.plan().rungs()] if self.verify else [],
            "verify_climb_gap": self.plan().deep_gap, "verify_max_collisions": self.verify_max_collisions,
            "recipe": RECIPE_TEXT, "stream": self.recipe.stream,
            **(self._parameters3d() if getattr(self.recipe, "dim", 2) == 3 else {}),
        }


    def _parameters3d(self) -> dict:
        """The metadata keys a 3D run changes: dimension, named recipe, the cube's side, the 3D ladder."""
        from collapsecli.core.monte_carlo.verify3d import rungs3d

        return {"dim": 3, "recipe": self.recipe.text, "recipe_name": self.recipe.name, "side_L": self.recipe.side,
                "verify_rungs": [str(a) for a, _ in rungs3d(self.plan())] if self.verify else []}


class _Sweep:
    """The state of one call of :func:`estimate_probabilities`: tallies per point, progress, the ledger."""

    def __init__(self, run: ProbabilityRun, store: Optional[Checkpoint], observer: Optional[Observer]):
        self.run, self.store, self.observer = run, store, observer
        self.tallies = {params: PointTally(params=params) for params in run.points}
        self.total = run.trials * len(run.points)
        self.n_chunks = run.n_chunks * len(run.points)
        self.done = self.chunks = self.resumed = self.verified = 0
        self.verify_seconds = 0.0
        self.started = time.perf_counter()

    def report(self) -> None:
        if self.observer is not None:
            self.observer(Progress(phase="trials", done=self.done, total=self.total, unit="trials",
                                   elapsed=time.perf_counter() - self.started,
                                   fields={"chunks_done": self.chunks, "chunks_total": self.n_chunks,
                                           "resumed": self.resumed, "verified": self.verified}))

    def add(self, spec: ChunkSpec, result: ChunkResult, resumed: bool = False) -> None:
        self.tallies[spec.params].add(result)
        self.done += spec.n_trials
        self.chunks += 1
        self.resumed += spec.n_trials if resumed else 0
        self.verified += len(result.verifications)
        self.verify_seconds += 0.0 if resumed else result.verify_seconds

    def load_checkpoint(self) -> None:
        """Add the chunks the checkpoint holds, so that progress starts at what is already done."""
        for spec in self.run.chunk_specs():
            found = self.store.lookup(spec)
            if found is not None:
                self.add(spec, found, resumed=True)

    def on_result(self, _index, spec: ChunkSpec, result: ChunkResult) -> None:
        if self.store is not None:
            self.store.append(spec, result)
        self.add(spec, result)
        self.report()

    def todo(self):
        return (spec for spec in self.run.chunk_specs() if self.store is None or not self.store.has(spec))


def _run_trials(sweep: _Sweep, backend) -> tuple[Status, str]:
    """Every chunk not yet in the checkpoint, on ``backend``; interrupted by KeyboardInterrupt."""
    try:
        if sweep.store is not None:
            sweep.load_checkpoint()
        sweep.report()
        try:
            backend.map(run_chunk, sweep.todo(), sweep.on_result)
        except KeyboardInterrupt:
            resume = " in the checkpoint: run again with --resume" if sweep.store is not None else ""
            return Status.INTERRUPTED, (f"interrupted after {sweep.chunks} of {sweep.n_chunks} chunks; the finished "
                                        f"chunks are kept{resume}")
    finally:
        if sweep.store is not None:
            sweep.store.close()
    return Status.COMPLETED, "every trial finished"


def estimate_probabilities(run: ProbabilityRun, backend=None, *, checkpoint: Path | None = None,
                           resume: bool = False, observer: Observer | None = None) -> ProbabilityResult:
    """Collapse probability at every point of ``run`` (the one core call of ``collapse probability``).

    backend:    a :mod:`collapsecli.core.backend` back-end (default: serial, in this process).
    checkpoint: path of the checkpoint file (JSON lines); every finished chunk is appended to it.
    resume:     reuse the finished chunks of an existing checkpoint (else an existing one is an error).
    observer:   called with a :class:`collapsecli.core.run.Progress` after every chunk (phase 'trials', unit
                trials, ``fields``: chunks_done, chunks_total, resumed, verified). Each chunk verifies its own
                candidates (``run.verify``), so verification is checkpointed with the chunk.

    SIGINT (KeyboardInterrupt) stops the run: the result then has status 'interrupted' and holds the finished
    chunks, which are also in the checkpoint; resuming gives the same tallies as an uninterrupted run.
    """
    backend = backend if backend is not None else SerialBackend()
    store = Checkpoint(checkpoint, run, resume) if checkpoint is not None else None
    sweep = _Sweep(run, store, observer)
    status, message = _run_trials(sweep, backend)
    seconds = time.perf_counter() - sweep.started
    points = tuple(point_result(sweep.tallies[params], run, sweep.tallies[params].verifications)
                   for params in run.points)
    return ProbabilityResult(points=points, status=status, message=message, run=run, backend=backend.describe(),
                             trials_computed=sweep.done - sweep.resumed, trials_resumed=sweep.resumed,
                             seconds=seconds, verify_seconds=sweep.verify_seconds)
