"""The random streams of the three-disk trial (issue 23): disks2d/2's inlined SFC64 against numpy's own generator,
its sampler against its twin, its law against disks2d/1's, and disks2d/1 kept as collapse 0.2.0 drew it."""

import math

import numpy as np
import pytest
from scipy.stats import ks_2samp

from collapsecli.core import monte_carlo as mc
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.core.trials import chunk_generator_v2, sample_positions_velocities_twin
from collapsecli.kernels import monte_carlo as mk
from collapsecli.kernels import random_stream as rs
from collapsecli.kernels.jit import jit_disabled, kernel
from collapsecli.kernels.three_body import _next_event

PAPER = CollisionParams(0.1, 0.05, 1.5)
#: Two-sample tests of the two streams' laws reject at this p-value: with the handful of such tests here a false
#: failure has probability ~1e-6 each, while a law that differs (a wrong covariance, a biased placement) shows at
#: once at these sample sizes.
P_REJECT = 1e-6
#: Sample sizes: smaller without the JIT, where the samplers run as plain Python.
DRAWS = 5_000 if jit_disabled() else 100_000
STATES = 2_000 if jit_disabled() else 30_000


@kernel
def _draw(state, kind, out):
    """Fill ``out`` with uniforms (kind 0) or normals (kind 1) from the SFC64 ``state`` (advanced in place)."""
    a, b, c, counter = state[0], state[1], state[2], state[3]
    for i in range(out.shape[0]):
        if kind == 0:
            z, a, b, c, counter = rs.uniform(a, b, c, counter)
        else:
            z, a, b, c, counter = rs.standard_normal(a, b, c, counter)
        out[i] = z
    state[0], state[1], state[2], state[3] = a, b, c, counter


def test_the_inlined_sfc64_draws_numpys_numbers_bit_for_bit():
    """Uniforms and normals, interleaved, equal numpy's Generator(SFC64) on the same seed sequence bit for bit; the
    normals reach beyond the ziggurat's r = 3.654 (its tail) and use the wedge test (~1.2% of draws)."""
    state = mc.chunk_state(7, 3)
    numpy_generator = chunk_generator_v2(7, 3)
    out = np.empty(DRAWS)
    with np.errstate(over="ignore"):
        for kind in (1, 0, 1):
            _draw(state, kind, out)
            expected = numpy_generator.standard_normal(DRAWS) if kind else numpy_generator.random(DRAWS)
            np.testing.assert_array_equal(out, expected)
    assert np.abs(out).max() > rs._R or jit_disabled()  # the tail was drawn (1 normal in ~3900 lies beyond r)


@pytest.mark.parametrize("rotating", [True, False])
def test_the_v2_sampler_kernel_and_twin_draw_identical_states(rotating):
    """The kernel's disks2d/2 trial equals the twin's on numpy's Generator(SFC64): positions, velocities and
    placements; spins drawn (and only then) when a pair is on a collision course."""
    side, scale = mc.TrialRecipe().side, 1 / math.sqrt(1.5)
    state, twin_rng = mc.chunk_state(4, 1), chunk_generator_v2(4, 1)
    x, v, w = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
    drawn = 0
    with np.errstate(over="ignore"):
        for _ in range(60):
            draws = mk.sample_initial_condition_v2(state, side, scale, rotating, x, v, w)
            tx, tv, twin_draws = sample_positions_velocities_twin(twin_rng, side)
            assert draws == twin_draws
            np.testing.assert_array_equal(x, tx)
            np.testing.assert_array_equal(v, tv)
            approaching = _next_event(x, v, -1)[0] >= 0
            spins = [scale * twin_rng.standard_normal() if approaching and rotating else 0.0 for _ in range(3)]
            np.testing.assert_array_equal(w, spins)
            drawn += approaching
    assert 0 < drawn < 60  # both kinds of trial were met


def _states(stream: str, n: int, seed: int):
    """``n`` initial conditions (x, v, w stacked) and the placements drawn, from chunk 0 of ``stream``."""
    side, scale = mc.TrialRecipe().side, 1 / math.sqrt(1.5)
    xs, vs, ws, draws = np.empty((n, 3, 2)), np.empty((n, 3, 2)), np.empty((n, 3)), 0
    x, v, w = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
    source = mc.chunk_generator(seed, 0) if stream == mc.STREAM_V1 else mc.chunk_state(seed, 0)
    with np.errstate(over="ignore"):
        for k in range(n):
            if stream == mc.STREAM_V1:
                draws += mk.sample_initial_condition(source, side, scale, True, x, v, w)
            else:
                draws += mk.sample_initial_condition_v2(source, side, scale, True, x, v, w)
            xs[k], vs[k], ws[k] = x, v, w
    return xs, vs, ws, draws


def test_both_streams_draw_the_same_law():
    """disks2d/2 draws the law of disks2d/1: the velocities' covariance is 1 - J/3 per component (2/3 on the
    diagonal, -1/3 between disks), the placements' acceptance is the same, and the distributions of the pair
    distances, of a disk's distance from the centre of mass and of the velocity components agree (two-sample
    Kolmogorov-Smirnov) with those of disks2d/1. The spins are drawn only where a pair approaches, so they are
    compared there: N(0, 1/I) in both."""
    one = _states(mc.STREAM_V1, STATES, 11)
    two = _states(mc.STREAM_V2, STATES, 12)
    sigmas = 5.0  # deviations of the moments accepted, in standard errors (~1e-6 false failures per check)
    for xs, vs, ws, draws in (one, two):
        samples = vs.transpose(0, 2, 1).reshape(-1, 3)  # (trial, component) rows of the three disks' values
        cov = samples.T @ samples / samples.shape[0]
        expected = np.eye(3) - 1 / 3
        # the standard error of a sample (co)variance of unit-scale normals is <= sqrt(2 / N)
        assert np.abs(cov - expected).max() < sigmas * math.sqrt(2 / samples.shape[0])
    approach = lambda x, v: _next_event(x, v, -1)[0] >= 0  # noqa: E731
    for name, f in (("pair distance", lambda s: np.linalg.norm(s[0][:, 0] - s[0][:, 1], axis=1)),
                    ("distance from the centre of mass", lambda s: np.linalg.norm(s[0][:, 2], axis=1)),
                    ("v_x of disk 1", lambda s: s[1][:, 1, 0]),
                    ("spin of a trial with an approaching pair",
                     lambda s: s[2][[approach(x, v) for x, v in zip(s[0], s[1])], 0])):
        assert ks_2samp(f(one), f(two)).pvalue > P_REJECT, name
    q1, q2 = STATES / one[3], STATES / two[3]  # acceptance of a placement; draws ~ geometric
    assert abs(q1 - q2) < sigmas * math.sqrt(2 * (1 - q1) / STATES) * q1


@pytest.mark.jit
@pytest.mark.parametrize("params", [PAPER, CollisionParams(0.05, 1.0, 1.5)], ids=["rotating", "smooth"])
def test_the_first_stream_draws_what_collapse_0_2_0_drew(params):
    """disks2d/1 keeps its counts: chunk 2 of seed 5 (4,000 trials, nu = 0.6) gives the tallies collapse 0.2.0
    gave (recorded from the v0.2.0 tree: ``run_chunk(ChunkSpec(params, TrialRecipe(nu=0.6), seed=5, chunk=2,
    chunk_size=4000, n_trials=4000, capacity=None))``), trial numbers of the candidates included."""
    recorded = {PAPER: ([3975, 25], 3600, 33897, [8199, 8355, 8365, 8408, 8577, 8586]),
                CollisionParams(0.05, 1.0, 1.5): ([3996, 4], 3198, 33308, [8945, 10095, 10225, 10594])}
    spec = mc.ChunkSpec(params=params, recipe=mc.TrialRecipe(nu=0.6, stream=mc.STREAM_V1), seed=5, chunk=2,
                        chunk_size=4000, n_trials=4000, capacity=None)
    result = mc.run_chunk(spec)
    counts, collisions, draws, trials = recorded[params]
    assert result.counts.tolist() == [0, *counts, 0, 0, 0, 0, 0]
    assert (result.total_collisions, result.position_draws) == (collisions, draws)
    assert [c.trial for c in result.candidates][:6] == trials


def test_a_stream_is_named_or_refused():
    with pytest.raises(ParameterError, match="stream"):
        mc.TrialRecipe(stream="disks2d/3")
    assert mc.TrialRecipe().stream == mc.STREAM == mc.STREAM_V2
    assert mc.ProbabilityRun(points=(PAPER,), trials=10).parameters()["stream"] == mc.STREAM_V2
    run = mc.ProbabilityRun(points=(PAPER,), trials=10, recipe=mc.TrialRecipe(stream=mc.STREAM_V1))
    assert run.signature()["stream"] == mc.STREAM_V1
    assert "--stream disks2d/1" in run.replay_command(PAPER, 3)
