"""Monte Carlo collapse probabilities: sampler, trial loop against its twin, statistics, chunks, checkpoints,
verification (collapsecli.core.monte_carlo, collapsecli.kernels.monte_carlo)."""

import json
import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as hs
from scipy.stats import binomtest

from collapsecli.core import monte_carlo as mc
from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.core.three_body import RunSettings, Scene, run_three_body
from collapsecli.kernels import monte_carlo as mk
from collapsecli.kernels import status as codes

#: Statistical checks accept deviations up to this many standard errors: with the handful of such checks in this
#: file, a false failure has probability ~1e-6 per check, while a wrong variance or a biased draw shows at once.
SIGMAS = 5.0

PAPER = CollisionParams(0.1, 0.05, 1.5)
#: The recipe of collapse <= 0.2.0's stream, for tests whose seeds were chosen on it.
V1 = mc.TrialRecipe(stream="disks2d/1")


def _sample_kernel(rng, side, spin_scale, rotating):
    x, v, w = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
    draws = mk.sample_initial_condition(rng, side, spin_scale, rotating, x, v, w)
    return x, v, w, draws


# --- sampler ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rotating", [True, False])
def test_sampler_kernel_and_twin_draw_identical_states(rotating):
    side = mc.TrialRecipe().side
    a, b = mc.chunk_generator(7, 3), mc.chunk_generator(7, 3)
    for _ in range(25):
        x, v, w, draws = _sample_kernel(a, side, 1 / math.sqrt(1.5), rotating)
        twin, twin_draws = mc.sample_initial_condition_twin(b, side, 1 / math.sqrt(1.5), rotating)
        assert draws == twin_draws
        np.testing.assert_array_equal(x, twin.x)
        np.testing.assert_array_equal(v, twin.v)
        np.testing.assert_array_equal(w, twin.w)


def test_sampler_states_are_valid_centre_of_mass_states():
    side = mc.TrialRecipe().side
    rng = mc.chunk_generator(1, 0)
    for rotating in (True, False):
        for _ in range(200):
            x, v, w, _ = _sample_kernel(rng, side, 1 / math.sqrt(1.5), rotating)
            d = x[:, None, :] - x[None, :, :]
            dist = np.sqrt((d ** 2).sum(-1))[np.triu_indices(3, 1)]
            assert dist.min() >= 2.0 * (1 - 1e-15)  # no overlap (up to the centre-of-mass shift's round-off)
            assert np.abs(x.sum(axis=0)).max() < 1e-13 and np.abs(v.sum(axis=0)).max() < 1e-14
            assert np.abs(x).max() < side  # centres came from the square, shifted by its centre of mass
            if not rotating:
                assert not w.any()


@pytest.mark.jit
def test_sampler_moments_match_the_recipe():
    """Variance per component of v_i - v_cm is 1 - 1/3 = 2/3; spin variance 1/I; placement acceptance agrees with
    an independent vectorised count of overlap-free uniform configurations."""
    inertia, n = 1.5, 40_000
    recipe = mc.TrialRecipe()
    rng = mc.chunk_generator(11, 0)
    vs, ws, draws = np.empty((n, 3, 2)), np.empty((n, 3)), 0
    for k in range(n):
        x, v, w, d = _sample_kernel(rng, recipe.side, 1 / math.sqrt(inertia), True)
        vs[k], ws[k] = v, w
        draws += d
    samples = vs.reshape(n, -1)
    # standard error of a sample variance of a normal variable: sigma^2 sqrt(2 / N)
    assert np.all(np.abs(samples.var(axis=0) - 2 / 3) < SIGMAS * (2 / 3) * math.sqrt(2 / n))
    assert np.all(np.abs(ws.var(axis=0) - 1 / inertia) < SIGMAS * (1 / inertia) * math.sqrt(2 / n))
    assert np.all(np.abs(samples.mean(axis=0)) < SIGMAS * math.sqrt(2 / 3 / n))
    # acceptance: fraction of uniform configurations with every centre distance >= 2 (numpy, independent code)
    m = 400_000
    pts = np.random.default_rng(5).random((m, 3, 2)) * recipe.side
    d2 = lambda i, j: ((pts[:, i] - pts[:, j]) ** 2).sum(-1)  # noqa: E731
    q = np.mean((d2(0, 1) >= 4) & (d2(0, 2) >= 4) & (d2(1, 2) >= 4))
    accept = n / draws  # draws ~ geometric: its mean estimates 1/q with relative error sqrt((1 - q) / n)
    assert abs(accept - q) < SIGMAS * q * (math.sqrt((1 - q) / n) + math.sqrt((1 - q) / (q * m)))


def test_trial_initial_condition_reproduces_the_chunk_stream():
    """Trial k of a run is the (k mod chunk)-th draw of chunk k // chunk's stream."""
    chunk_size = 50
    rng = mc.chunk_generator(4, 2)
    side = mc.TrialRecipe().side
    for _ in range(7):
        x, v, w, _ = _sample_kernel(rng, side, 1 / math.sqrt(0.5), True)
    x8, v8, w8, _ = _sample_kernel(rng, side, 1 / math.sqrt(0.5), True)
    start = mc.trial_initial_condition(4, CollisionParams(0.3, 0.2, "disk"), 2 * chunk_size + 7,
                                       chunk_size=chunk_size, stream=mc.STREAM_V1)
    np.testing.assert_array_equal(start.x, x8)
    np.testing.assert_array_equal(start.v, v8)
    np.testing.assert_array_equal(start.w, w8)
    xs, vs, ws = mc.trial_initial_condition(4, CollisionParams(0.3, 1.0), 0)  # unpacks; eta = 1: no spins
    assert not ws.any()


# --- the engine's screen of certain misses (most pairs of a fresh trial) -------------------------------------------

def _near_grazes(rng, n):
    """Pairs (dx, dy, dvx, dvy) that pass at impact parameter 2 (1 +- 10^-k), k = 4 .. 16, from centre distances
    2 + 1e-14 .. 8, approaching: where a cheap screen would go wrong if it were not exact."""
    out = np.empty((n, 4))
    for m in range(n):
        distance = 2.0 + 10.0 ** rng.uniform(-14, math.log10(6.0))
        impact = min(2.0 * (1.0 + rng.choice([-1, 1]) * 10.0 ** -rng.integers(4, 17)), distance)
        phi, speed = rng.uniform(0, 2 * math.pi), 10.0 ** rng.uniform(-3, 1)
        along = math.sqrt(max(distance * distance - impact * impact, 0.0))
        e = np.array([math.cos(phi), math.sin(phi)])  # direction of the relative velocity
        dx = -along * e + impact * np.array([-e[1], e[0]])  # so that b = dx.dv = -along * speed < 0
        out[m] = dx[0], dx[1], speed * e[0], speed * e[1]
    return out


def test_the_screen_gives_the_collision_time_of_every_pair(rng):
    """The engine's _screened_time equals collision_time bit for bit (inf included) on random pairs and on near-grazes,
    hits and misses by 1e-16 relative, where the screen's margin is tested hardest."""
    from collapsecli.kernels.collision import collision_time
    from collapsecli.kernels.three_body import _screened_time

    pairs = np.concatenate([np.column_stack([rng.uniform(-8, 8, (20_000, 2)), rng.normal(size=(20_000, 2))]),
                            _near_grazes(rng, 20_000)])
    screened = np.array([_screened_time(*p) for p in pairs])
    exact = np.array([collision_time(*p) for p in pairs])
    np.testing.assert_array_equal(screened, exact)
    hits = np.isfinite(exact[20_000:])
    assert 0.2 < hits.mean() < 0.8  # the near-grazes cover both sides of the graze


def test_the_trial_loops_first_search_is_the_engines(rng):
    """The trial loops' branch-free screen (_first_event) gives the engine's first search _next_event(x, v, -1)
    bit for bit: on fresh trials of the sampler and on states whose pair (0, 1) is one of the near-grazes above,
    with disk 2 placed at random (hits, misses, several pairs on a collision course)."""
    from collapsecli.kernels.three_body import _next_event

    side = mc.TrialRecipe(nu=0.6).side
    state = mc.chunk_state(3, 0)
    x, v, w = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
    states = []
    with np.errstate(over="ignore"):
        for _ in range(3000):
            mk.sample_initial_condition_v2(state, side, 1.0, True, x, v, w)
            states.append((x.copy(), v.copy()))
    for dx, dy, dvx, dvy in _near_grazes(rng, 3000):
        x = np.array([[0.0, 0.0], [dx, dy], rng.uniform(-6, 6, 2)])
        v = np.array([[0.0, 0.0], [dvx, dvy], rng.normal(size=2)])
        states.append((x, v))
    found = set()
    for x, v in states:
        p, dt = mk._first_event(x, v)
        q, dq = _next_event(x, v, -1)
        assert p == q and (dt == dq or math.isinf(dt) and math.isinf(dq))
        found.add(p)
    assert found == {-1, 0, 1, 2}


# --- statistics --------------------------------------------------------------------------------------------

@given(n=hs.integers(1, 10**7), fraction=hs.floats(0, 1))
def test_wilson_interval_matches_scipy(n, fraction):
    k = min(n, int(round(fraction * n)))
    low, high = mc.wilson_interval(k, n)
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    # both are the same closed form evaluated in float64; they agree to a few ulps of 1
    assert low == pytest.approx(ref.low, abs=1e-12) and high == pytest.approx(ref.high, abs=1e-12)
    assert 0 <= low <= k / n <= high <= 1


@pytest.mark.parametrize("n", [10, 10**7, 10**12])
def test_wilson_zero_count_gives_the_upper_bound(n):
    """z^2 / (n + z^2) to a few ulps, also where 1 - (something near 1) would have lost most digits (n = 1e12)."""
    low, high = mc.wilson_interval(0, n)
    assert low == 0.0 and high == pytest.approx(mc.Z95 ** 2 / (n + mc.Z95 ** 2), rel=1e-15)


def test_wilson_interval_is_the_one_of_core_stats():
    from collapsecli.core import stats

    assert mc.wilson_interval is stats.wilson_interval


# --- trial loop against its twin ------------------------------------------------------------------------------

@pytest.mark.jit
@pytest.mark.parametrize("stream", ["disks2d/1", "disks2d/2"])
@pytest.mark.parametrize("params", [CollisionParams(0.02, 0.3, 1.5), CollisionParams(0.0, 1.0, 1.5)],
                         ids=["rotating", "smooth"])
def test_chunk_kernel_equals_twin(params, stream):
    """Counts, collision counts and collapse angles of the compiled chunk equal the plain-Python twin's (each
    stream's twin draws from numpy's own Generator)."""
    recipe = mc.TrialRecipe(nu=0.6, stream=stream)  # dense placement: many collisions and collapses per trial
    n = 1500
    spec = mc.ChunkSpec(params=params, recipe=recipe, seed=3, chunk=1, chunk_size=n, n_trials=n, capacity=n)
    result = mc.run_chunk(spec)
    counts, collisions, thetas = mc.run_trials_twin(params, recipe, seed=3, chunk=1, n_trials=n)
    assert {name: int(result.counts[code]) for name, code in mc.OUTCOMES if result.counts[code]} == counts
    assert result.counts.sum() == n  # nothing counted outside the named outcomes
    assert counts.get("collapsed", 0) >= 10  # the comparison covers collapses
    twin_hist = np.zeros(mk.COLLISION_BINS, dtype=np.int64)
    for c in collisions:
        twin_hist[mk.collision_bin(c)] += 1
    np.testing.assert_array_equal(result.collision_hist.sum(axis=0), twin_hist)
    assert result.total_collisions == sum(collisions)
    np.testing.assert_array_equal([c.theta_deg for c in result.candidates], np.array(thetas))
    trials = [c.trial for c in result.candidates]  # global trial numbers of chunk 1, in order
    assert trials == sorted(trials) and n <= trials[0] and trials[-1] < 2 * n


def test_collision_bins_cover_every_count():
    edges = mk.collision_bin_edges()
    for n in [0, 1, 63, 64, 65, 127, 128, 10**5, 2**40 + 3]:
        b = mk.collision_bin(n)
        assert edges[b] <= n and (b + 1 == edges.size or n < edges[b + 1])


@pytest.mark.jit
@pytest.mark.parametrize("stream", ["disks2d/1", "disks2d/2"])
def test_a_candidate_reproduces_from_its_trial_number(stream):
    """The replayed initial condition, run by the float64 kernel as the trial loop runs it, gives the candidate's
    collisions and theta bit for bit; the driver (which moves the scene to its centre of mass at 50 digits, a
    change of ~1e-17) agrees on the outcome and the collision count."""
    from collapsecli.kernels.three_body import advance, collapse_geometry, empty_record

    run = mc.ProbabilityRun(points=(PAPER,), trials=20_000, seed=1, chunk_size=5_000, verify_max=3, verify=False,
                            recipe=mc.TrialRecipe(stream=stream))
    point = mc.estimate_probabilities(run).points[0]
    assert point.candidates
    a_n, a_t, b_w = PAPER.coefficients()
    for cand in point.candidates:
        start = mc.trial_initial_condition(1, PAPER, cand.trial, chunk_size=5_000, stream=stream)
        x, v, w = start.x.copy(), start.v.copy(), start.w.copy()
        code, n, _, last, nxt = advance(x, v, w, 0.0, -1, a_n, a_t, b_w, True, run.recipe.gap, 10**5, empty_record())
        assert n == cand.collisions and collapse_geometry(x, last, nxt)[1] == cand.theta_deg
        again = run_three_body(PAPER, Scene(start.x, start.v, start.w, "seed", {}),
                               RunSettings(gap_threshold=run.recipe.gap, record=False))
        assert again.status == "collapsed" and again.n_collisions == cand.collisions


# --- chunks, determinism, memory ------------------------------------------------------------------------------

def _small_run(**kw):
    base = dict(points=(CollisionParams(0.02, 0.3), CollisionParams(0.05, 1.0)), trials=230, seed=9,
                chunk_size=50, recipe=mc.TrialRecipe(nu=0.6), verify_max=5, verify=False)
    base.update(kw)
    return mc.ProbabilityRun(**base)


@pytest.mark.jit
def test_resume_keeps_the_verdicts_without_verifying_again(tmp_path):
    """Each chunk verifies its own candidates and its checkpoint line carries the verdicts: a resumed run reads
    them back (no verification time of its own) and publishes the same verdicts as an uninterrupted run."""
    path = tmp_path / mc.CHECKPOINT_NAME
    run = _small_run(points=(CollisionParams(0.05, 0.05),), trials=2_000, chunk_size=500, verify=True, verify_max=2)
    first = mc.estimate_probabilities(run, checkpoint=path)
    again = mc.estimate_probabilities(run, checkpoint=path, resume=True)
    from collapsecli.core.monte_carlo.ledger import _verification_to_json

    def verdicts(result):  # NaN-safe: compare the checkpoint's own encoding
        return [[_verification_to_json(v) for v in p.verifications] for p in result.points]

    assert again.trials_computed == 0 and again.verify_seconds == 0.0
    assert verdicts(again) == verdicts(first)
    assert sum(p.checked for p in first.points) == 8  # 2 per chunk
    assert verdicts(mc.estimate_probabilities(run)) == verdicts(first)


def _tallies(result):
    return [(p.trials, p.flew_apart, p.collapsed, p.max_collisions, p.precision_lost, p.theta_hist.tolist(),
             p.collision_hist.tolist(), [c.trial for c in p.candidates]) for p in result.points]


def test_tallies_depend_only_on_the_chunks_not_their_order():
    run = _small_run()
    whole = mc.estimate_probabilities(run)
    # the same chunks run one by one in reverse order and added up
    tallies = {p: mc.PointTally(params=p) for p in run.points}
    for spec in reversed(list(run.chunk_specs())):
        tallies[spec.params].add(mc.run_chunk(spec), run.verify_max)
    again = [mc.point_result(tallies[p], run) for p in run.points]
    assert _tallies(whole) == _tallies(type(whole)(points=tuple(again), status="completed", message="", run=run,
                                                    backend={}, trials_computed=0, trials_resumed=0, seconds=0))
    assert sum(p.trials for p in whole.points) == 2 * 230 and whole.status == mc.COMPLETED
    assert whole.points[0].collapsed > 0


@pytest.mark.jit
def test_threads_verify_as_one_process_does_mpmath_included():
    """Local worker threads give the verdicts of a serial run, field by field, also when every candidate is
    verified in mpmath: mpmath's working precision is global, and a thread switching it under another (to set up
    the compiled rungs' coefficients, say) changed about one run in three before MPMATH_LOCK."""
    from collapsecli.core.backend import SerialBackend, ThreadBackend

    run = mc.ProbabilityRun(points=(PAPER,), trials=6_000, seed=3, chunk_size=500, verify_gap=1e-30,
                            verify_digits=70)  # first rung: mpmath at 70 digits (and its climbs)
    fields = lambda result: {v.trial: repr(v) for v in result.points[0].verifications}  # noqa: E731 (repr: nan == nan)
    serial = mc.estimate_probabilities(run, SerialBackend())
    assert len(serial.points[0].verifications) >= 5 and {v.rungs[:2] for v in serial.points[0].verifications} == {"70"}
    for _ in range(2):
        with ThreadBackend(2) as threads:
            assert fields(mc.estimate_probabilities(run, threads)) == fields(serial)


def test_seed_and_chunk_size_change_the_streams():
    a = _tallies(mc.estimate_probabilities(_small_run()))
    assert a != _tallies(mc.estimate_probabilities(_small_run(seed=10)))
    assert a != _tallies(mc.estimate_probabilities(_small_run(chunk_size=60)))


#: A point where no trial collapses (so no candidate is kept).
NO_CANDIDATES = CollisionParams(0.9, 0.05, 1.5)


@pytest.mark.jit
def test_memory_does_not_grow_with_trials():
    """Peak traced memory of a run with 4x the chunks stays put (tallies have fixed size, chunks are generated
    lazily). The first few hundred kernel calls fill bounded caches of numba/ctypes (~0.2 MB), so both runs
    are measured after a warm-up run and the larger one is allowed that cache's order of noise, not 4x."""
    def peak(trials):
        # r = 0.9: no trial collapses, so nothing is kept per candidate (candidates and their verdicts are results,
        # they grow with the trials); what is measured is the machinery of trials and chunks alone.
        run = mc.ProbabilityRun(points=(NO_CANDIDATES,), trials=trials, seed=2, chunk_size=500)
        mc.estimate_probabilities(run)  # warm-up (compilation, caches)
        tracemalloc.start()
        mc.estimate_probabilities(run)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    small, large = peak(200_000), peak(800_000)  # 400 vs 1600 chunks
    assert mc.estimate_probabilities(mc.ProbabilityRun(points=(NO_CANDIDATES,), trials=200_000, seed=2,
                                                       chunk_size=500)).points[0].collapsed == 0
    assert large < 1.25 * small + 64_000, (small, large)


# --- checkpoint and resume --------------------------------------------------------------------------------------

class _StopAfter:
    def __init__(self, chunks):
        self.chunks = chunks

    def __call__(self, progress):
        if progress.chunks_done >= self.chunks:
            raise KeyboardInterrupt


def test_interrupted_run_resumes_to_the_uninterrupted_counts(tmp_path):
    run = _small_run()
    reference = _tallies(mc.estimate_probabilities(run))
    path = tmp_path / mc.CHECKPOINT_NAME
    first = mc.estimate_probabilities(run, checkpoint=path, observer=_StopAfter(3))
    assert first.status == mc.INTERRUPTED and "--resume" in first.message
    lines = path.read_text().splitlines()
    assert len(lines) == 1 + 3  # header + the three finished chunks
    with path.open("a") as handle:  # a line torn by a kill
        handle.write('{"r": 0.02, "eta": 0.3, "chu')
    second = mc.estimate_probabilities(run, checkpoint=path, resume=True)
    assert second.status == mc.COMPLETED and second.trials_resumed == 3 * 50
    assert _tallies(second) == reference
    third = mc.estimate_probabilities(run, checkpoint=path, resume=True)  # everything from the checkpoint
    assert third.trials_computed == 0 and _tallies(third) == reference


def test_checkpoint_refuses_other_settings_and_accidental_reuse(tmp_path):
    path = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(_small_run(), checkpoint=path)
    with pytest.raises(InputFileError, match="--resume"):
        mc.estimate_probabilities(_small_run(), checkpoint=path)
    with pytest.raises(InputFileError, match="seed"):
        mc.estimate_probabilities(_small_run(seed=1), checkpoint=path, resume=True)
    path.write_text("not json\n")
    with pytest.raises(InputFileError, match="checkpoint"):
        mc.estimate_probabilities(_small_run(), checkpoint=path, resume=True)


def test_the_stream_is_recorded_and_a_checkpoint_of_another_stream_is_refused(tmp_path):
    """The run's random stream (recipe name and version) is in its parameters and its checkpoint's signature. A
    checkpoint of collapse <= 0.2.0 (no stream in its signature) drew the first stream and resumes to the same
    counts under --stream disks2d/1; one of another stream (the default disks2d/2 included) is refused, naming the
    streams."""
    from collapsecli.core.trials import STREAM

    path = tmp_path / mc.CHECKPOINT_NAME
    assert _small_run().parameters()["stream"] == _small_run().signature()["stream"] == STREAM == "disks2d/2"
    run = _small_run(recipe=mc.TrialRecipe(nu=0.6, stream="disks2d/1"))
    assert run.parameters()["stream"] == run.signature()["stream"] == "disks2d/1"
    whole = mc.estimate_probabilities(run, checkpoint=path)
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    del header["signature"]["stream"]  # as version 0.2.0 wrote it
    path.write_text("\n".join([json.dumps(header), *lines[1:3]]) + "\n")
    resumed = mc.estimate_probabilities(run, checkpoint=path, resume=True)
    assert resumed.trials_resumed > 0 and [p.collapsed for p in resumed.points] == [p.collapsed for p in whole.points]
    with pytest.raises(InputFileError, match="stream: checkpoint 'disks2d/1' vs now 'disks2d/2'"):
        mc.estimate_probabilities(_small_run(), checkpoint=path, resume=True)
    header["signature"]["stream"] = "disks2d/99"
    path.write_text("\n".join([json.dumps(header), *lines[1:3]]) + "\n")
    with pytest.raises(InputFileError, match="stream: checkpoint 'disks2d/99' vs now 'disks2d/1'"):
        mc.estimate_probabilities(run, checkpoint=path, resume=True)


def _edit_record(line_number, change):
    """An edit of one chunk record (1-based line ``line_number`` of the checkpoint) by ``change(record)``."""
    def edit(lines):
        record = json.loads(lines[line_number - 1])
        change(record)
        lines[line_number - 1] = json.dumps(record)
        return lines
    return edit


def _negate_largest(record):
    record["counts"] = [-c if c == max(record["counts"]) else c for c in record["counts"]]


def _move_one_outcome(record):  # still summing to n_trials, but no longer matching the collision histogram
    counts = record["counts"]
    k = max(range(len(counts)), key=counts.__getitem__)
    counts[k] -= 1
    counts[codes.PRECISION_LOST if k != codes.PRECISION_LOST else codes.FLEW_APART] += 1


@pytest.mark.parametrize("edit, needle", [
    (_edit_record(3, _negate_largest), "counts"),
    (_edit_record(3, lambda r: r["counts"].__setitem__(codes.FLEW_APART, r["counts"][codes.FLEW_APART] + 1)),
     "sum to"),
    (_edit_record(3, _move_one_outcome), "collision_hist"),
    (_edit_record(2, lambda r: r.update(chunk=99)), "chunk index 99"),
    (_edit_record(2, lambda r: r.update(chunk=-1)), "chunk index -1"),
    (_edit_record(2, lambda r: r.update(n_trials=51, counts=[c + (k == 1) for k, c in enumerate(r["counts"])])),
     "n_trials 51"),
    (_edit_record(2, lambda r: r.pop("theta_hist")), "missing field"),
    (_edit_record(2, lambda r: r.update(extra=1)), "unknown field"),
    (_edit_record(2, lambda r: r.update(r="0.02")), "finite numbers"),
    (_edit_record(2, lambda r: r.update(total_collisions=-5)), "total_collisions"),
    (_edit_record(2, lambda r: r.update(position_draws=1)), "position_draws"),
    (_edit_record(2, lambda r: r.update(theta_hist=[0] * (mk.THETA_BINS - 1) + [10**6])), "theta_hist"),
    (_edit_record(2, lambda r: r["counts"].__setitem__(0, 0.5)), "counts"),
    (lambda lines: [lines[0], "garbage", *lines[1:]], "not a JSON chunk record"),
    (lambda lines: [lines[0], "[1, 2]", *lines[1:]], "not a JSON object"),
], ids=["negative count", "sum off by one", "counts vs histogram", "chunk beyond the run", "negative chunk",
        "n_trials beyond the chunk", "missing key", "unknown key", "r as text", "negative collisions",
        "too few draws", "theta histogram", "fractional count", "garbage line", "not an object"])
def test_a_bad_checkpoint_record_is_refused_naming_file_and_line(edit, needle, tmp_path):
    """Every reused chunk goes straight into the published counts: a record that fails any consistency check
    stops the resume with one InputFileError naming the file and the line, before anything is computed."""
    path = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(_small_run(), checkpoint=path)
    lines = edit(path.read_text().splitlines())
    bad_line = next(k for k, (a, b) in enumerate(zip(lines, path.read_text().splitlines()), start=1) if a != b)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError) as info:
        mc.estimate_probabilities(_small_run(), checkpoint=path, resume=True)
    text = str(info.value)
    assert str(path) in text and f"line {bad_line}:" in text and needle in text, text
    assert "\n" not in text


def test_a_record_outside_the_parameter_range_is_refused(tmp_path):
    path = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(_small_run(), checkpoint=path)
    lines = _edit_record(2, lambda r: r.update(r=5.0))(path.read_text().splitlines())
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match=r"line 2: not a parameter point \(r = 5.0 is not allowed"):
        mc.estimate_probabilities(_small_run(), checkpoint=path, resume=True)


def test_a_checkpoint_of_another_version_is_refused_in_one_line(tmp_path):
    path = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(_small_run(), checkpoint=path)
    lines = path.read_text().splitlines()
    # version 1 (before the verdicts travelled with the chunks) and a future version 4 (3 adds line digests;
    # 2, without them, is still read)
    for version in (1, 4):
        path.write_text("\n".join([lines[0].replace('"version":3', f'"version":{version}'), *lines[1:]]) + "\n")
        with pytest.raises(InputFileError) as info:
            mc.estimate_probabilities(_small_run(), checkpoint=path, resume=True)
        assert f"line 1: checkpoint version {version}, this program reads versions 2, 3" in str(info.value)
    assert "\n" not in str(info.value)


def test_a_chunk_recorded_twice_must_agree_with_itself(tmp_path):
    from collapsecli.core.monte_carlo.ledger import record_digest

    run = _small_run()
    reference = _tallies(mc.estimate_probabilities(run))
    path = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(run, checkpoint=path)
    lines = path.read_text().splitlines()
    again = json.loads(lines[1])
    again["seconds"] = 123.0  # a re-run of the same chunk differs only in its timing: accepted
    again["digest"] = record_digest(again)  # as the re-run writes it (an edit would not match its digest)
    path.write_text("\n".join([*lines, json.dumps(again)]) + "\n")
    assert _tallies(mc.estimate_probabilities(run, checkpoint=path, resume=True)) == reference
    lines = path.read_text().splitlines()
    again["position_draws"] += 1  # a consistent record on its own, but not the same chunk's tallies
    again["digest"] = record_digest(again)
    path.write_text("\n".join([*lines, json.dumps(again)]) + "\n")
    with pytest.raises(InputFileError, match=r"line \d+: chunk 0 .* recorded twice with different tallies"):
        mc.estimate_probabilities(run, checkpoint=path, resume=True)


def test_a_smaller_last_chunk_of_a_shorter_earlier_run_is_not_refused(tmp_path):
    """--resume with more --trials: the old partial last chunk is valid but not reused (its n_trials differ)."""
    path = tmp_path / mc.CHECKPOINT_NAME
    mc.estimate_probabilities(_small_run(trials=230), checkpoint=path)
    longer = mc.estimate_probabilities(_small_run(trials=260), checkpoint=path, resume=True)
    assert _tallies(longer) == _tallies(mc.estimate_probabilities(_small_run(trials=260)))
    assert longer.trials_resumed == 2 * 4 * 50  # chunks 0-3 of both points; the 30-trial chunk 4 is re-run


# --- validation ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, name", [
    (dict(trials=0), "trials"), (dict(trials=1.5), "trials"), (dict(trials=float("nan")), "trials"),
    (dict(seed=-1), "seed"), (dict(chunk_size=0), "chunk-size"), (dict(verify_gap=1e-3), "verify-gap"),
    (dict(verify=True, verify_digits=20), "verify-digits"), (dict(verify_gap=1e-300), "verify-gap"),
    (dict(verify_max=-1), "verify-max"), (dict(points=()), "r"),
])
def test_bad_run_settings_name_the_option(kwargs, name):
    base = dict(points=(PAPER,), trials=10)
    base.update(kwargs)
    with pytest.raises(ParameterError) as info:
        mc.ProbabilityRun(**base)
    assert info.value.name == name


@pytest.mark.parametrize("kwargs, name", [(dict(nu=0), "nu"), (dict(nu=0.7), "nu"), (dict(gap=1e-16), "gap"),
                                          (dict(gap=-1), "gap"), (dict(max_collisions=0), "max-collisions"),
                                          (dict(max_collisions=10**30), "max-collisions")])
def test_bad_recipe_names_the_option(kwargs, name):
    with pytest.raises(ParameterError) as info:
        mc.TrialRecipe(**kwargs)
    assert info.value.name == name


def test_parse_count_accepts_scientific_notation():
    assert mc.parse_count("trials", "1e7") == 10**7
    assert mc.parse_count("seed", str(2**63 - 1), *mc.SEED_RANGE) == 2**63 - 1  # exact, not through a float
    for bad in ("1.5", "abc", "inf", "0", "", True):
        with pytest.raises(ParameterError):
            mc.parse_count("trials", bad)


@pytest.mark.parametrize("name, value, limits, allowed", [
    ("max-collisions", "1e30", mc.MAX_COLLISIONS_RANGE, "1 <= max-collisions <= 1e9"),
    ("max-collisions", str(mc.MAX_MAX_COLLISIONS + 1), mc.MAX_COLLISIONS_RANGE, "1 <= max-collisions <= 1e9"),
    ("trials", "1e16", mc.TRIALS_RANGE, "1 <= trials <= 1e15"),
    ("chunk-size", "2e9", mc.CHUNK_SIZE_RANGE, "1 <= chunk-size <= 1e9"),
    ("verify-max", "-1", mc.VERIFY_MAX_RANGE, "0 <= verify-max <= 1e9"),
    ("seed", str(2**64), mc.SEED_RANGE, "0 <= seed <= 9,223,372,036,854,775,807"),
])
def test_every_count_has_a_documented_upper_bound(name, value, limits, allowed):
    """Counts beyond their range (here: a collision cap that would overflow the kernel's int64) are refused
    with the range in the message, before any kernel sees them."""
    with pytest.raises(ParameterError) as info:
        mc.parse_count(name, value, *limits)
    assert info.value.name == name and info.value.allowed.endswith(allowed)
    assert mc.parse_count(name, limits[1], *limits) == limits[1]  # the bound itself is allowed


def test_verify_digits_beyond_the_engine_are_refused_before_any_trial():
    """The extended-precision engine takes at most MAX_DIGITS digits; more used to fail after the trial phase."""
    from collapsecli.core.precision import MAX_DIGITS

    with pytest.raises(ParameterError) as info:
        mc.ProbabilityRun(points=(PAPER,), trials=10, verify=True, verify_digits=MAX_DIGITS + 1, verify_gap=1e-200)
    assert info.value.name == "verify-digits"
    assert mc.ProbabilityRun(points=(PAPER,), trials=10, verify_digits=MAX_DIGITS).verify_digits == MAX_DIGITS


def test_recipe_takes_the_earlier_name_of_the_gap_threshold():
    assert mc.TrialRecipe(gap=1e-10) == mc.TrialRecipe(gap_threshold=1e-10)
    assert mc.TrialRecipe(gap=1e-10).gap == mc.TrialRecipe(gap=1e-10).gap_threshold == 1e-10


# --- one identity per point --------------------------------------------------------------------------------------

def test_a_point_is_its_collision_params_everywhere():
    """The run's CollisionParams object itself travels in the chunk specs and verification specs, and keys the
    results; a grid lists each (r, eta) once (0.0 and -0.0 are one point), and a run refuses a repeated point."""
    run = mc.ProbabilityRun.grid([0.1, 0.2, 0.1], [0.05, -0.0, 0.0], "disk", trials=120, chunk_size=50)
    assert [(p.r, p.eta, p.I) for p in run.points] == [(0.1, 0.05, 0.5), (0.1, -0.0, 0.5), (0.2, 0.05, 0.5),
                                                       (0.2, -0.0, 0.5)]
    specs = list(run.chunk_specs())
    assert len(specs) == 4 * 3 and all(any(s.params is p for p in run.points) for s in specs)
    assert [s.n_trials for s in specs[:3]] == [50, 50, 20]
    assert all(s.verify == run.plan() for s in specs)
    with pytest.raises(ParameterError) as info:
        mc.ProbabilityRun(points=(PAPER, CollisionParams(0.1, 0.05)), trials=10)
    assert info.value.name == "r"
    result = mc.estimate_probabilities(run)
    assert [p.params for p in result.points] == list(run.points)
    assert result.point(run.points[3]) is result.points[3]


# --- results own their tables -------------------------------------------------------------------------------------

def test_the_result_builds_every_table():
    run = _small_run()
    result = mc.estimate_probabilities(run)
    tables = result.tables()
    assert set(tables) == {"probability.csv", "theta_hist.csv", "collisions_hist.csv"}  # no verification asked
    prob = tables["probability.csv"]
    assert list(prob) == ["r", "eta", "I", "trials", "collapses", "p", "p_low", "p_high", "flew_apart",
                          "max_collisions", "precision_lost", "undecided_trials", "mean_collisions", "checked", "real",
                          "deep_transients",
                          "false_alarms", "undecided", "verified_collapses", "p_verified", "p_verified_low",
                          "p_verified_high", "p_deep", "p_deep_low", "p_deep_high", "region_agreement", "complete"]
    assert prob["collapses"] == [p.collapsed for p in result.points] and prob["r"] == [0.02, 0.05]
    theta = tables["theta_hist.csv"]
    assert theta["theta_lo_deg"][:2] == [0.0, 10.0] and theta["theta_hi_deg"][mc.THETA_BINS - 1] == 120.0
    assert sum(theta["collapses"][:mc.THETA_BINS]) == result.points[0].collapsed
    hist = tables["collisions_hist.csv"]
    first = [k for k, r in enumerate(hist["r"]) if r == 0.02]
    assert sum(hist["all"][k] for k in first) == run.trials
    assert sum(hist["collapsed"][k] for k in first) == result.points[0].collapsed
    for lo, hi in zip(hist["collisions_lo"], hist["collisions_hi"]):
        assert lo <= hi and (lo < 64) == (lo == hi)  # one bin per count below 64, then powers of two
    summary = result.summary()
    assert summary["status"] == "completed" and summary["trials_computed"] == 2 * run.trials
    assert result.status is mc.Status.COMPLETED and json.dumps(summary)


def test_the_theta_bins_are_named_in_core():
    assert np.array_equal(mc.THETA_EDGES_DEG, np.arange(0, 121, 10)) and mc.THETA_BINS == 12
    assert np.array_equal(mc.THETA_EDGES_DEG, mk.THETA_BIN_DEG * np.arange(mk.THETA_BINS + 1))
    assert mc.COLLISION_LOW[0] == 0 and np.all(mc.COLLISION_HIGH[:-1] + 1 == mc.COLLISION_LOW[1:])


def test_the_largest_collision_cap_fits_the_kernel():
    """A run at the largest accepted cap goes through the compiled kernel (int64), unlike 1e30 did."""
    run = mc.ProbabilityRun(points=(PAPER,), trials=20, chunk_size=20,
                            recipe=mc.TrialRecipe(max_collisions=mc.MAX_MAX_COLLISIONS))
    assert run.recipe.max_collisions == 10**9 and mc.estimate_probabilities(run).points[0].trials == 20


# --- verification --------------------------------------------------------------------------------------------------

@pytest.mark.jit
def test_verification_tells_false_alarms_from_real_collapses():
    """At (r, eta) = (0.1, 0.05), seed 1, the candidates of the first 2,000 trials hold both kinds: float64 said
    'gap below 1e-12'; double-double followed each one to 1e-25 and found its tail on the linear theory's
    collapsing mode (real) or saw it separate after coming closer than 1e-12 (false alarm, the paper's "almost
    collapse"). Every candidate is verified (no --verify-max)."""
    run = mc.ProbabilityRun(points=(PAPER,), trials=2_000, seed=1, chunk_size=50_000, recipe=V1)
    point = mc.estimate_probabilities(run).points[0]
    assert point.checked == point.collapsed >= 4
    verdicts = {v.verdict for v in point.verifications}
    assert {"real", "false_alarm"} <= verdicts
    for v in point.verifications:
        assert v.rungs == "dd"
        if v.verdict == "real":
            assert v.status == "collapsed" and v.min_gap < run.verify_gap and v.theory == "collapse_possible"
            assert v.residual <= mc.verify.SETTLE_RTOL
        elif v.verdict == "false_alarm":
            assert v.status == "flew_apart" and v.min_gap < run.recipe.gap
    assert point.real + point.deep_transients + point.false_alarms + point.undecided == point.checked
    assert point.p_verified == point.real / point.trials


@pytest.mark.jit
def test_mpmath_is_the_oracle_of_the_double_double_verdicts():
    """The same candidates on an mpmath-only ladder (first rung at 1e-30, beyond double-double, 40 digits) get the
    same verdicts and, where both measured it, the same frozen angle to 1e-9 degrees."""
    run = mc.ProbabilityRun(points=(PAPER,), trials=2_000, seed=1, chunk_size=50_000, recipe=V1)
    point = mc.estimate_probabilities(run).points[0]
    plan = mc.VerifyPlan(gap_threshold=1e-30, compiled_climb=False)  # (True: triple-double, compiled)
    assert isinstance(plan.rungs()[0][0], int)
    for v in point.verifications[:5]:
        start = mc.trial_initial_condition(1, PAPER, v.trial, chunk_size=50_000, stream=mc.STREAM_V1)
        again = mc.classify_candidate(PAPER, start.x, start.v, start.w, plan, trial=v.trial)
        assert again.verdict == v.verdict and again.rungs.split("+")[0] == str(plan.rungs()[0][0])
        if math.isfinite(v.theta_deg):
            assert again.theta_deg == pytest.approx(v.theta_deg, abs=1e-9)


@pytest.mark.jit
def test_verification_sees_the_smooth_disk_threshold():
    """Smooth disks (eta = 1) can collapse only for r < 9 - 4 sqrt(5) ~ 0.0557 (linear theory, DESIGN.md erratum
    5). On either side of it the separation criterion fires; verification finds real collapses at r = 0.05 and
    rejects every candidate at r = 0.06."""
    inside, outside = CollisionParams(0.05, 1.0), CollisionParams(0.06, 1.0)
    run = mc.ProbabilityRun(points=(inside, outside), trials=40_000, seed=0, chunk_size=50_000, verify=True,
                            verify_max=3)
    below, above = mc.estimate_probabilities(run).points
    assert below.real >= 1
    assert above.collapsed >= 1 and above.checked >= 1
    assert above.real == 0 and above.p_verified == 0.0 and above.false_alarms + above.deep_transients >= 1


@pytest.mark.jit
def test_hot_loops_alone_are_compiled_without_reference_counting():
    """The trial loop of stream disks2d/2 and the engines it and the verification call per trial or candidate
    (float64, double-double, triple-double) opt out of numba's reference counting (jit.NO_REFCOUNT: they allocate
    nothing); the kernels around them, which allocate their work arrays, keep it. The candidates' initial
    conditions, copied column by column inside the loop, are the trials' own (reproduced by skipping the stream)."""
    from collapsecli.kernels import jit, three_body as tb, three_body_dd as dd, three_body_td as td, verify as kv

    for loop in (mk._trial_loop_v2, tb.advance_from, tb._next_event, dd.advance_dd, dd._next_event, td.advance_td,
                 td._next_event, td.collide, td.collide_smooth):
        assert loop.targetoptions["_nrt"] is False, loop
    for caller in (mk.run_trials_v2, kv.verify_rows, kv.verify_rows_td, tb.collapse_geometry):
        assert caller.targetoptions["_nrt"] is True, caller
    assert jit.NO_REFCOUNT == {"_nrt": False}
    params = CollisionParams(0.02, 0.3, 1.5)
    recipe = mc.TrialRecipe(nu=0.6, stream="disks2d/2")
    a_n, a_t, b_w = params.coefficients()
    spin = 1.0 / math.sqrt(params.I)  # spins' standard deviation (equipartition), as core.trials.spin_scale
    state = mc.chunk_state(5, 0)
    start_state = state.copy()
    counts = np.zeros(mk.N_STATUS, dtype=np.int64)
    hist = np.zeros((mk.N_STATUS, mk.COLLISION_BINS), dtype=np.int64)
    theta_hist = np.zeros(mk.THETA_BINS, dtype=np.int64)
    candidates = np.zeros((20, mk.CAND_COLUMNS))
    collapses, _, _ = mk.run_trials_v2(state, 800, recipe.side, spin, a_n, a_t, b_w, True,
                                       mc.DEFAULT_GAP,
                                       10 ** 6, counts, hist, theta_hist, candidates)
    assert collapses >= 5
    x, v, w = np.empty((3, 2)), np.empty((3, 2)), np.empty(3)
    for row in candidates[:min(collapses, candidates.shape[0])]:
        replay = start_state.copy()
        mk.skip_trials_v2(replay, int(row[mk.CAND_TRIAL]), recipe.side, spin, True)
        mk.sample_initial_condition_v2(replay, recipe.side, spin, True, x, v, w)
        assert np.array_equal(row[mk.CAND_X:mk.CAND_V], x.ravel()) and np.array_equal(row[mk.CAND_V:mk.CAND_W],
                                                                                       v.ravel())
        assert np.array_equal(row[mk.CAND_W:], w)
