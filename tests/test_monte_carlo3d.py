"""`collapse probability --dim 3`: the three-sphere recipe (sampler kernel against its twin, the placement's
acceptance against an independent count), the 3D trial loop against its slow twin, the replay of one trial, the
verification of candidates (judged by the in-plane block) and the checkpoint's identity."""

import math

import numpy as np
import pytest

from collapsecli.core import monte_carlo as mc
from collapsecli.core import three_body3d as t3
from collapsecli.core.errors import InputFileError
from collapsecli.core.monte_carlo.chunks import ChunkSpec, run_chunk
from collapsecli.core.monte_carlo.chunks3d import run_trials3d_twin
from collapsecli.core.monte_carlo.verify import VerifyPlan
from collapsecli.core.monte_carlo.verify3d import classify_candidate3d, tail_state3d
from collapsecli.core.params import CollisionParams
from collapsecli.core.trials import chunk_generator, spin_scale
from collapsecli.core.trials3d import (RECIPE3D_NAME, TrialRecipe3D, sample_initial_condition3d_twin,
                                       trial_initial_condition3d)
from collapsecli.kernels import monte_carlo3d as mk3

SPHERES = CollisionParams(0.1, 0.05, 0.4)


def test_cube_side_fills_nu():
    """Three unit spheres (volume 4 pi) fill the fraction nu of the cube: L^3 nu = 4 pi."""
    for nu in (0.05, 0.2, 0.6):
        assert math.isclose(TrialRecipe3D(nu=nu).side ** 3 * nu, 4 * math.pi, rel_tol=1e-14)


@pytest.mark.parametrize("rotating", [True, False])
def test_sampler_kernel_equals_twin(rotating):
    side = TrialRecipe3D().side
    params = SPHERES if rotating else CollisionParams(0.1, 1.0, 0.4)
    rng_k, rng_t = chunk_generator(9, 4), chunk_generator(9, 4)
    x, v, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for _ in range(300):
        draws = mk3.sample_initial_condition3d(rng_k, side, spin_scale(params), params.rotating, x, v, w)
        twin, twin_draws = sample_initial_condition3d_twin(rng_t, side, spin_scale(params), params.rotating)
        assert draws == twin_draws
        assert np.array_equal(x, twin.x) and np.array_equal(v, twin.v) and np.array_equal(w, twin.w)
        assert not rotating or w.any()
        assert np.allclose(x.sum(axis=0), 0, atol=1e-13) and np.allclose(v.sum(axis=0), 0, atol=1e-13)
        assert min(np.linalg.norm(x[i] - x[j]) for i, j in ((0, 1), (0, 2), (1, 2))) >= 2


def test_placement_acceptance_matches_an_independent_count():
    """Draws per accepted placement of the kernel against the acceptance of vectorised numpy placements (other
    random numbers): both estimate P(all three centre distances >= 2), to within 5 standard errors."""
    side = TrialRecipe3D().side
    rng = chunk_generator(1, 0)
    x, v, w = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    trials, draws = 20000, 0
    for _ in range(trials):
        draws += mk3.sample_initial_condition3d(rng, side, 1.0, False, x, v, w)
    p_kernel = trials / draws
    pts = np.random.default_rng(123).uniform(0, side, size=(400000, 3, 3))
    d = lambda i, j: np.linalg.norm(pts[:, i] - pts[:, j], axis=1)  # noqa: E731
    p_numpy = float(np.mean((d(0, 1) >= 2) & (d(0, 2) >= 2) & (d(1, 2) >= 2)))
    error = math.sqrt(p_kernel * (1 - p_kernel) / draws + p_numpy * (1 - p_numpy) / pts.shape[0])
    assert abs(p_kernel - p_numpy) < 5 * error


@pytest.mark.parametrize("params", [SPHERES, CollisionParams(0.05, -0.3, 0.4), CollisionParams(0.2, 1.0, 0.4)],
                         ids=["rough", "negative-eta", "smooth"])
def test_trial_loop_equals_its_twin(params):
    recipe = TrialRecipe3D()
    result = run_chunk(ChunkSpec(params, recipe, 17, 2, 1000, 400, None))
    counts, collisions, thetas = run_trials3d_twin(params, recipe, 17, 2, 400)
    names = dict(mc.OUTCOMES)
    for name, count in counts.items():
        assert result.counts[names[name]] == count
    assert result.total_collisions == sum(collisions)
    assert int(result.theta_hist.sum()) == len(thetas) == counts.get("collapsed", 0)


@pytest.mark.jit  # 20,000 trials and their verification: compiled kernels only
def test_candidate_replays_from_its_seed():
    """A collapse the loop keeps (its exact initial condition) is the trial trial_initial_condition3d replays, and
    the replayed scene collapses after the same number of collisions."""
    result = run_chunk(ChunkSpec(SPHERES, TrialRecipe3D(), 0, 0, 100000, 20000, None))
    assert result.candidates, "no collapse in 20,000 trials at p ~ 6e-4; the point should have ~12"
    first = result.candidates[0]
    x, v, w = trial_initial_condition3d(0, SPHERES, first.trial)
    scene = t3.Scene3D(x, v, w, "seed")
    rerun = t3.run_three_body3d(SPHERES, scene, t3.RunSettings())
    assert rerun.status == "collapsed" and rerun.n_collisions == first.collisions
    assert math.isclose(rerun.theta_deg, first.theta_deg, rel_tol=1e-12)


@pytest.mark.jit  # 20,000 trials and their verification: compiled kernels only
def test_candidates_are_verified_by_the_in_plane_block():
    """The candidates of 20,000 trials at (0.1, 0.05), q = 0.4: each gets a verdict; a real one is decided on the
    double-double rung with its settled tail (residual <= SETTLE_RTOL) on the in-plane theory at its frozen angle
    (lambda there, collapse possible); the double-double rung's measurements agree with a 50-digit run of the same
    rung (same status and collisions; theta to 1e-9 degrees: both resolve the gap 1e-25 to ~1e-5 of itself,
    which moves the frozen angle by far less)."""
    from collapsecli.core.monte_carlo.verify import SETTLE_RTOL
    from collapsecli.core.monte_carlo.verify3d import measure3d
    from collapsecli.kernels import verify as kv

    result = run_chunk(ChunkSpec(SPHERES, TrialRecipe3D(), 0, 0, 100000, 20000, None, VerifyPlan()))
    assert len(result.verifications) == len(result.candidates) > 0
    real = [v for v in result.verifications if v.verdict == "real"]
    assert real
    for v in real:
        assert v.status == "collapsed" and v.rungs == "dd" and v.residual <= SETTLE_RTOL
        assert v.theory == "collapse_possible"
        assert abs(v.lam - t3.analyse(SPHERES, v.theta_deg).lam) < 1e-9
    x, v, w = trial_initial_condition3d(0, SPHERES, real[0].trial)
    dd = measure3d(SPHERES, x, v, w, "dd", 1e-25, 20000)
    deep = measure3d(SPHERES, x, v, w, 50, 1e-25, 20000)
    for column in (kv.OUT_STATUS, kv.OUT_COLLISIONS, kv.OUT_CODE):
        assert dd[column] == deep[column]
    assert abs(dd[kv.OUT_THETA] - deep[kv.OUT_THETA]) < 1e-9


def test_a_flying_apart_scene_is_a_false_alarm():
    """Two spheres receding from a third at rest: no collision ever; the ladder says false_alarm."""
    x = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [0.0, 1.0, -0.1]])
    verdict = classify_candidate3d(SPHERES, x, v, np.zeros((3, 3)))
    assert verdict.verdict == "false_alarm" and verdict.status == "flew_apart"


def test_tail_state_of_a_planar_state_is_the_2d_one(rng):
    """In the plane with spins along z the 3D in-plane state is the 2D tail state (the 2D function forms V through
    u, the 3D one from the velocities, so they agree to round-off of the spin term, 16 eps of its size)."""
    from collapsecli.core.monte_carlo.verify import tail_state_generic

    for _ in range(200):
        x2 = rng.normal(scale=2, size=(3, 2))
        v2, w2 = rng.normal(size=(3, 2)), rng.normal(size=3)
        x3 = [[*row, 0.0] for row in x2.tolist()]
        v3 = [[*row, 0.0] for row in v2.tolist()]
        w3 = [[0.0, 0.0, s] for s in w2.tolist()]
        s3, c3 = tail_state3d(x3, v3, w3, 1, 2)
        s2, c2 = tail_state_generic(x2.tolist(), v2.tolist(), w2.tolist(), 1, 2)
        scale = 4 * (np.abs(v2).max() + np.abs(w2).max())
        assert np.allclose(s3, s2, rtol=0, atol=16 * np.finfo(float).eps * scale) and math.isclose(c3, c2,
                                                                                                   abs_tol=1e-15)


def test_run_records_the_named_recipe_and_refuses_a_2d_checkpoint(tmp_path):
    """metadata names the recipe; a 3D run does not resume from a 2D run's checkpoint (the signature differs)."""
    run3 = mc.ProbabilityRun(points=(SPHERES,), trials=2000, chunk_size=1000, recipe=TrialRecipe3D(), verify=False)
    parameters = run3.parameters()
    assert parameters["dim"] == 3 and parameters["recipe_name"] == RECIPE3D_NAME
    assert math.isclose(parameters["side_L"], TrialRecipe3D().side)
    run2 = mc.ProbabilityRun(points=(SPHERES,), trials=2000, chunk_size=1000, verify=False)
    checkpoint = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(run2, checkpoint=checkpoint)
    with pytest.raises(InputFileError, match="different settings"):
        mc.estimate_probabilities(run3, checkpoint=checkpoint, resume=True)
    # and a 3D checkpoint resumes a 3D run to the same counts
    checkpoint3 = tmp_path / "three.jsonl"
    first = mc.estimate_probabilities(run3, checkpoint=checkpoint3)
    again = mc.estimate_probabilities(run3, checkpoint=checkpoint3, resume=True)
    assert again.trials_resumed == 2000
    fields = ("trials", "flew_apart", "collapsed", "max_collisions", "precision_lost")
    assert [getattr(first.points[0], f) for f in fields] == [getattr(again.points[0], f) for f in fields]


def test_double_double_tail_state_equals_its_mpmath_twin(rng):
    """The compiled double-double tail state (kernels/three_body3d_dd.tail_state_dd) against tail_state3d at 50
    digits on the same (hi, lo) state: both round a ~32-digit value, so they agree to 2 ulp of the float64 result
    plus the double-double error of the cancellation (2^-100 of the spin and velocity sizes)."""
    import mpmath

    from collapsecli.core.double_double import to_mpf
    from collapsecli.kernels.three_body3d_dd import tail_state_dd

    for _ in range(100):
        hi = [rng.normal(scale=3, size=(3, 3)) for _ in range(3)]
        lo = [h * rng.uniform(-1, 1, size=(3, 3)) * 2.0 ** -54 for h in hi]
        hi = [h + l for h, l in zip(hi, lo)]  # normalise: hi = fl(hi + lo)
        lo = [np.zeros((3, 3)) for _ in hi]
        got = tail_state_dd(hi[0], lo[0], hi[1], lo[1], hi[2], lo[2], 1, 2)
        with mpmath.workdps(50):
            mp = [[[to_mpf(float(h[k, d]), float(l[k, d])) for d in range(3)] for k in range(3)]
                  for h, l in zip(hi, lo)]
            state, cos = tail_state3d(*mp, 1, 2, mpmath.sqrt)
            want = [float(a) for a in state] + [float(cos)]
        size = 4 * (np.abs(hi[1]).max() + np.abs(hi[2]).max())
        assert np.all(np.abs(got - np.array(want)) <= 2 * np.spacing(np.abs(want)) + 2.0 ** -100 * size)
