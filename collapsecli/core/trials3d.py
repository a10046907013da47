"""The random trial of three spheres in 3D (``collapse probability --dim 3``): its named recipe, its streams and
the replay of one trial.

Recipe ``three-spheres-cube`` (:data:`RECIPE3D_NAME`, text :data:`RECIPE3D_TEXT`)
    Three unit spheres (radius 1, mass 1, moment q; DESIGN.md section 6) with centres uniform in a cube of side
    ``L = (4 pi / nu)^(1/3)`` (the three fill a volume fraction ``nu`` of it; default 0.2, L ~ 3.98), the whole
    configuration redrawn on any overlap. Velocities N(0, 1) per component; spins N(0, 1/q) per component
    (equipartition ``q <w_x^2> = <v_x^2>``; none drawn for eta = 1). Then the centre-of-mass frame; free space;
    the 3D float64 engine until the spheres fly apart, collapse by the separation criterion (as in 2D), lose
    precision, or reach the cap.

Random streams: those of 2D (:func:`collapsecli.core.trials.chunk_generator`: chunk ``c`` of root seed ``s`` draws
from ``SeedSequence(s, spawn_key=(c,))``), so tallies depend only on (seed, trials, chunk size) and the
parameters, never on processes or machines. Draw order: positions x0, y0, z0, x1, ... (until no overlap), then
velocities, then spins (:func:`collapsecli.kernels.monte_carlo3d.sample_initial_condition3d`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.core.trials import (CHUNK_SIZE_RANGE, DEFAULT_CHUNK_SIZE, DEFAULT_NU, NU_MAX, SEED_RANGE,
                                     TRIAL_RANGE, TrialRecipe, chunk_generator, parse_count, spin_scale)
from collapsecli.kernels import monte_carlo3d as mk3

#: The recipe's name (``--help``, ``metadata.json``) and its description.
RECIPE3D_NAME = "three-spheres-cube"
#: Its random stream, ``NAME/VERSION`` as the 2D :data:`~collapsecli.core.trials.STREAM` (metadata, checkpoints).
STREAM3D = "three-spheres-cube/1"
RECIPE3D_TEXT = ("three unit spheres, centres uniform in a cube of side (4 pi/nu)^(1/3), redrawn on any overlap; "
                 "v ~ N(0,1) per component; spins ~ N(0, 1/q) per component (none for eta = 1); centre-of-mass "
                 "frame; free space")
#: Largest volume fraction, as in 2D. The placement is accepted about once in 2.7 draws at nu = 0.2 (measured:
#: 270,633 draws for 100,000 trials; tests hold the acceptance against an independent count).
NU3D_MAX = NU_MAX


@dataclass(frozen=True, init=False)
class TrialRecipe3D(TrialRecipe):
    """The 3D trial recipe: the 2D :class:`~collapsecli.core.trials.TrialRecipe` fields (``nu`` now a volume
    fraction, ``gap_threshold``, ``max_collisions``) with the cube's side. ``dim`` = 3 marks it for the chunk
    runner and the checkpoint."""

    dim = 3
    name = RECIPE3D_NAME
    text = RECIPE3D_TEXT

    @property
    def side(self) -> float:
        """Side of the placement cube, ``(4 pi / nu)^(1/3)`` (units of R)."""
        return (4.0 * math.pi / self.nu) ** (1.0 / 3.0)

    @property
    def stream(self) -> str:
        """The 3D recipe's name and stream version (:data:`STREAM3D`)."""
        return STREAM3D


@dataclass(frozen=True)
class InitialCondition3D:
    """Positions, velocities and spin vectors of three spheres, each (3, 3) float64; unpacks as ``x, v, w``."""

    x: np.ndarray
    v: np.ndarray
    w: np.ndarray

    def __iter__(self):
        return iter((self.x, self.v, self.w))


def trial_initial_condition3d(seed: int, params: CollisionParams, trial: int = 0, *, nu: float = DEFAULT_NU,
                              chunk_size: int = DEFAULT_CHUNK_SIZE) -> InitialCondition3D:
    """The initial condition of global trial ``trial`` of a ``probability --dim 3`` run with root seed ``seed``
    (``params`` gives q and whether spins are drawn; ``nu`` and ``chunk_size`` must be the run's)."""
    seed = parse_count("seed", seed, *SEED_RANGE)
    trial = parse_count("trial", trial, *TRIAL_RANGE)
    chunk_size = parse_count("chunk-size", chunk_size, *CHUNK_SIZE_RANGE)
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    side = TrialRecipe3D(nu=nu).side
    chunk, offset = divmod(trial, chunk_size)
    rng = chunk_generator(seed, chunk)
    mk3.skip_trials3d(rng, offset, side, spin_scale(params), params.rotating)
    x, v, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    mk3.sample_initial_condition3d(rng, side, spin_scale(params), params.rotating, x, v, w)
    return InitialCondition3D(x, v, w)


def seeded_scene3d(seed: int, params: CollisionParams, trial: int = 0, *, nu: float | None = None,
                   chunk_size: int | None = None):
    """The :class:`~collapsecli.core.three_body3d.Scene3D` of one trial of ``probability --dim 3`` (as the 2D
    :func:`collapsecli.core.three_body.seeded_scene`)."""
    from collapsecli.core.three_body3d import Scene3D

    nu = DEFAULT_NU if nu is None else nu
    chunk_size = DEFAULT_CHUNK_SIZE if chunk_size is None else chunk_size
    x, v, w = trial_initial_condition3d(seed, params, trial, nu=nu, chunk_size=chunk_size)
    return Scene3D(x, v, w, "seed", {"seed": int(seed), "trial": int(trial), "nu": float(nu),
                                     "chunk_size": int(parse_count("chunk-size", chunk_size, *CHUNK_SIZE_RANGE)),
                                     "recipe": RECIPE3D_NAME})


def sample_initial_condition3d_twin(rng: np.random.Generator, side: float, spin_scale_: float, rotating: bool):
    """Plain-Python twin of :func:`collapsecli.kernels.monte_carlo3d.sample_initial_condition3d`: the same draws in
    the same order; returns ``(InitialCondition3D, draws)``."""
    draws = 0
    while True:
        draws += 1
        pos = [[side * rng.random() for _ in range(3)] for _ in range(3)]
        if all(sum((pos[j][d] - pos[i][d]) ** 2 for d in range(3)) >= 4.0 for i in range(3) for j in range(i + 1, 3)):
            break
    vel = [[rng.standard_normal() for _ in range(3)] for _ in range(3)]
    spins = [[spin_scale_ * rng.standard_normal() if rotating else 0.0 for _ in range(3)] for _ in range(3)]
    x, v = np.array(pos), np.array(vel)
    for d in range(3):
        x[:, d] -= (x[0, d] + x[1, d] + x[2, d]) / 3.0
        v[:, d] -= (v[0, d] + v[1, d] + v[2, d]) / 3.0
    return InitialCondition3D(x, v, np.array(spins)), draws
