"""Many-body engine: kernel against its brute-force twin, the heap, scenes, stops, confirmation, collapse line."""

from __future__ import annotations

import json
import math
from fractions import Fraction

import numpy as np
import pytest

from collapsecli import io
from collapsecli.io.scenes import read_state, write_state
from collapsecli.core import many_body as mb
from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.kernels import many_body as mbk
from collapsecli.kernels import many_body_cells as cells
from collapsecli.kernels import status as codes

# Engine and twin run the same float64 physics along different paths (cell-local vs global coordinates, delayed
# vs synchronous updates), so they differ by round-off, ~1e-16 relative at the start. Hard-disk dynamics is
# chaotic: measured on 12 disks, the difference grows about 1e3-fold per 25 collisions, so after 50 collisions
# it is ~1e-16 * 1e6 = 1e-10. The first 50 collisions must therefore agree pair for pair, with times to 1e-8.
TWIN_COLLISIONS = 50
TWIN_TIME_RTOL = 1e-8
# The first 10 collisions are before chaos matters: round-off only, a few hundred ulp of the time.
TWIN_EARLY = 10
TWIN_EARLY_RTOL = 1e-12


def _agree(params, n, seed):
    state = mb.initial_state(n, 0.22, seed=seed, inertia=params.I, rotating=params.rotating)
    twin = mb.brute_force_run(state, params, TWIN_COLLISIONS)
    engine = mb.engine_run(state, params, TWIN_COLLISIONS)
    assert len(twin) == len(engine) == TWIN_COLLISIONS
    for k, (a, b) in enumerate(zip(twin, engine)):
        assert (a[1], a[2]) == (b[1], b[2]), f"collision {k}: twin pair {a[1:3]}, engine pair {b[1:3]}"
        tol = TWIN_EARLY_RTOL if k < TWIN_EARLY else TWIN_TIME_RTOL
        assert b[0] == pytest.approx(a[0], rel=tol), f"collision {k}"
        if k > 0:  # the separation-criterion gap, relative to the gap itself (it is >= ~1e-4 here)
            assert b[3] == pytest.approx(a[3], rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("r, eta, seed", [(1.0, 1.0, 1), (0.8, 1.0, 2), (0.8, 0.3, 3), (1.0, -1.0, 4),
                                          (0.5, -0.4, 5)])
def test_engine_matches_brute_force_twin(r, eta, seed):
    _agree(CollisionParams(r, eta, 1.5), 12, seed)


@pytest.mark.jit
def test_engine_matches_brute_force_twin_more_disks():
    _agree(CollisionParams(0.9, 0.5, 0.5), 40, 7)


def test_heap_keeps_order_under_updates():
    rng = np.random.default_rng(0)
    n = 57
    key = rng.random(n)
    heap = np.zeros(n, dtype=np.int64)
    hpos = np.zeros(n, dtype=np.int64)
    hkey = np.zeros(n)
    mbk.heap_build(heap, hkey, hpos, key)
    for _ in range(500):
        i = int(rng.integers(n))
        key[i] = rng.random() if rng.random() < 0.9 else math.inf
        mbk.heap_update(heap, hkey, hpos, i, key[i])
        assert np.all(hpos[heap] == np.arange(n))
        assert np.array_equal(hkey, key[heap])
        children = np.arange(1, n)
        assert np.all(hkey[(children - 1) // mbk.HEAP_ARITY] <= hkey[children])
        assert hkey[0] == key.min()


def test_grouped_queue_pops_in_key_order_under_updates():
    """The group queue (heap of groups of QUEUE_GROUP disks) against a plain sort of the per-disk keys."""
    rng = np.random.default_rng(1)
    n = 61  # not a multiple of the group size: the last group is padded with inf
    key = rng.random(n)
    groups = mbk.queue_groups(n)
    heap = np.zeros(groups, dtype=np.int64)
    hpos = np.zeros(groups, dtype=np.int64)
    hkey = np.zeros(groups)
    dkey = np.zeros(groups * mbk.QUEUE_GROUP)
    gdisk = np.zeros(groups, dtype=np.int64)
    mbk.queue_build(heap, hkey, hpos, dkey, gdisk, key)
    assert np.all(dkey[n:] == math.inf)
    for _ in range(500):
        i = int(rng.integers(n))
        key[i] = rng.random() if rng.random() < 0.9 else math.inf
        mbk.queue_set(heap, hkey, hpos, dkey, gdisk, i, key[i])
        assert np.array_equal(dkey[:n], key)
        assert np.all(hpos[heap] == np.arange(groups))
        assert np.array_equal(hkey, [dkey[g * mbk.QUEUE_GROUP:(g + 1) * mbk.QUEUE_GROUP].min() for g in heap])
        children = np.arange(1, groups)
        assert np.all(hkey[(children - 1) // mbk.HEAP_ARITY] <= hkey[children])
        assert np.all(dkey[gdisk] == hkey[hpos])  # each group's minimum is at its recorded disk
        if np.isfinite(key).any():
            first = gdisk[heap[0]]
            assert key[first] == key.min() and first == int(np.argmin(key))  # random keys: no ties
    # a nan key reaches the root, where the main loop stops with PRECISION_LOST
    mbk.queue_set(heap, hkey, hpos, dkey, gdisk, 5, math.nan)
    assert math.isnan(hkey[0])


def test_initial_state_properties():
    s = mb.initial_state(300, 0.3, seed=11, inertia=0.5)
    assert s.n == 300 and s.nu == pytest.approx(0.3, rel=1e-12)
    assert np.all((s.x >= 0) & (s.x < s.box) & (s.y >= 0) & (s.y < s.box))
    assert abs(s.vx.sum()) < 1e-12 and abs(s.vy.sum()) < 1e-12  # zero momentum (round-off of 300 terms)
    assert np.sum(s.vx ** 2 + s.vy ** 2) / (2 * s.n) == pytest.approx(1.0, rel=1e-13)
    assert 0.5 * np.mean(s.omega ** 2) == pytest.approx(1.0, rel=1e-13)  # equipartition I <w^2> = T
    dx = s.x[:, None] - s.x[None, :]
    dy = s.y[:, None] - s.y[None, :]
    dx -= s.box * np.round(dx / s.box)
    dy -= s.box * np.round(dy / s.box)
    d2 = dx ** 2 + dy ** 2 + 10 * np.eye(s.n)
    assert d2.min() >= 4.0
    again = mb.initial_state(300, 0.3, seed=11, inertia=0.5)
    assert np.array_equal(s.x, again.x) and np.array_equal(s.omega, again.omega)
    other = mb.initial_state(300, 0.3, seed=12, inertia=0.5)
    assert not np.array_equal(s.x, other.x)
    smooth = mb.initial_state(50, 0.22, seed=1, rotating=False)
    assert np.all(smooth.omega == 0)


def test_lattice_placement_reaches_dense_states():
    s = mb.initial_state(100, 0.6, seed=3, placement="lattice")
    eng = mb.Engine(s, CollisionParams(1.0, 1.0))
    assert eng.min_gap() >= 0.0
    with pytest.raises(ParameterError, match="nu"):
        mb.initial_state(100, 0.6, seed=3, placement="random")  # beyond what RSA offers
    with pytest.raises(ParameterError, match="lattice"):
        mb.initial_state(101, 0.7, seed=3, placement="lattice")  # 11 x 11 lattice of spacing < 2
    with pytest.raises(ParameterError, match="n"):
        mb.initial_state(2, 0.22)  # box of 5.3 R: fewer than 3 cells per side


def test_state_file_round_trip_and_errors(tmp_path):
    s = mb.initial_state(40, 0.22, seed=2)
    path = tmp_path / "state.csv"
    write_state(path, s)
    back = read_state(path, nu=0.22)
    assert np.array_equal(back.x, s.x) and np.array_equal(back.omega, s.omega) and back.box == s.box
    io.write_json(tmp_path / "metadata.json", {"box_side": s.box})
    assert read_state(path, nu=0.1).box == s.box  # the box side of metadata.json wins
    bad = s.columns()
    bad["x"] = bad["x"].copy()
    bad["x"][1] = bad["x"][0]
    bad["y"] = bad["y"].copy()
    bad["y"][1] = bad["y"][0] + 1.0
    io.write_csv(tmp_path / "overlap.csv", bad)
    with pytest.raises(InputFileError, match="overlap"):
        read_state(tmp_path / "overlap.csv", box=s.box)
    io.write_csv(tmp_path / "missing.csv", {"x": s.x, "y": s.y})
    with pytest.raises(InputFileError, match="vx"):
        read_state(tmp_path / "missing.csv")
    with pytest.raises(InputFileError, match="no such file"):
        read_state(tmp_path / "nothing.csv")


def test_smooth_disks_have_no_spin_array():
    s = mb.initial_state(30, 0.22, seed=1)
    eng = mb.Engine(s, CollisionParams(0.9, 1.0))
    assert eng.w.size == 0  # the kernel gets an empty spin array
    eng.run_chunk(100, 10_000, 1e-12)
    assert np.array_equal(eng.velocities()[2], s.omega)  # constants of motion, passed through


def test_power_of_two_rescaling_leaves_the_event_sequence_unchanged():
    s = mb.initial_state(30, 0.22, seed=5)
    params = CollisionParams(0.3, 1.0)  # fast cooling: several rescalings within 3000 collisions
    runs = []
    for rescale in (False, True):
        eng = mb.Engine(s, params, ring=3000, rescale=rescale)
        code = eng.run_chunk(3000, 10 ** 7, 1e-300)
        runs.append((code, eng.events(), eng))
    (c0, e0, g0), (c1, e1, g1) = runs
    assert g1.counters[mbk.C_RESCALES] >= 2 and g0.counters[mbk.C_RESCALES] == 0
    assert c0 == c1
    assert np.array_equal(e0["i"], e1["i"]) and np.array_equal(e0["j"], e1["j"])
    assert np.array_equal(e0["time"], e1["time"])  # bit for bit: every step scales by an exact power of two
    assert g0.temperatures() == g1.temperatures()


def test_stop_statuses():
    s = mb.initial_state(30, 0.22, seed=1)
    p = CollisionParams(0.9, 0.5)
    res = mb.simulate(p, s, mb.RunSettings(max_collisions=123, chunk_collisions=50))
    assert res.status == "max_collisions" and res.collisions == 123 and res.verdict == "no collapse"
    res = mb.simulate(p, s, mb.RunSettings(max_collisions_per_particle=4.0, chunk_collisions=7))
    assert res.status == "max_collisions" and res.collisions == 60
    res = mb.simulate(p, s, mb.RunSettings(max_events_per_chunk=3, chunk_collisions=50))
    assert res.status == "max_events" and "events in one chunk" in res.message
    still = mb.ManyBodyState(s.x, s.y, 0 * s.vx, 0 * s.vy, 0 * s.omega, s.box)
    assert mb.simulate(p, still).status == "flew_apart"
    # one chunk, which ends at the first planned energy sample: 0.5 collisions per disk = ceil(7.5) = 8 collisions
    res = mb.simulate(p, s, mb.RunSettings(max_wall_time=1e-9, chunk_collisions=10))
    assert res.status == "wall_time" and res.collisions == 8
    res = mb.simulate(p, s, mb.RunSettings(chunk_collisions=10), should_stop=lambda: True)
    assert res.status == "interrupted" and res.collisions == 8
    assert res.state.n == 30 and res.energy["time"].size >= 2


def test_overlap_beyond_round_off_is_precision_lost():
    s = mb.initial_state(30, 0.22, seed=1)
    x, y = s.x.copy(), s.y.copy()
    # put disk 1 at 1.999 R from disk 0 (an overlap of 1e-3), approaching it
    x[1], y[1] = (x[0] + 1.999) % s.box, y[0]
    vx, vy = s.vx.copy(), s.vy.copy()
    vx[0], vx[1], vy[0], vy[1] = 1.0, -1.0, 0.0, 0.0
    bad = mb.ManyBodyState(x, y, vx, vy, s.omega, s.box)
    res = mb.simulate(CollisionParams(1.0, 1.0), bad)
    assert res.status == "precision_lost" and "contact" in res.message


def _events(pairs, own):
    k = len(pairs)
    return {"i": np.array([p[0] for p in pairs]), "j": np.array([p[1] for p in pairs]),
            "own_gap": np.asarray(own, dtype=float), "collision": np.arange(k)}


def test_confirmation_tells_cascade_from_chance_meeting():
    pairs = [(0, 1), (0, 2)] * 10  # a three-disk cascade 1-0-2
    cascade = 1e-7 * 0.7 ** np.arange(20)
    assert mb.confirm_trigger(_events(pairs, cascade), 0, 2).confirmed
    # the same disks, but the gaps do not shrink: not a cascade
    flat = np.full(20, 1e-8)
    assert not mb.confirm_trigger(_events(pairs, flat), 0, 2).confirmed
    # a chance meeting: ordinary own gaps (free flights of order one radius), the trigger's too
    chance = np.concatenate([np.geomspace(1.0, 0.01, 19), [0.5]])
    verdict = mb.confirm_trigger(_events(pairs, chance), 0, 2)
    assert not verdict.confirmed and verdict.largest_gap >= 0.5
    # too little history
    assert not mb.confirm_trigger(_events(pairs[:5], cascade[:5]), 0, 1).confirmed


def test_collapse_line_measures():
    box = 50.0
    n = 10
    x = (48.0 + 2.0 * np.arange(n)) % box  # a straight chain across the periodic edge
    y = np.full(n, 10.0)
    state = mb.ManyBodyState(x, y, np.zeros(n), np.zeros(n), np.zeros(n), box)
    ev = {"i": np.arange(n - 1), "j": np.arange(1, n)}
    line = mb.collapse_line(state, ev, anchor=0)
    assert line.disks.size == n and line.chain.size == n
    assert sorted(line.chain.tolist()) == list(range(n))
    assert line.straightness == pytest.approx(1.0, abs=1e-12)
    assert line.mean_bend_deg == pytest.approx(0.0, abs=1e-6)
    assert line.transverse_rms == pytest.approx(0.0, abs=1e-12)
    # a zigzag of touching disks: bonds of length 2 at +-60 degrees, 120 degrees between successive bonds
    xz = 10 + np.arange(n) * 1.0
    yz = 10 + np.where(np.arange(n) % 2 == 0, 0.0, math.sqrt(3.0))
    zig = mb.ManyBodyState(xz, yz, np.zeros(n), np.zeros(n), np.zeros(n), box)
    line = mb.collapse_line(zig, ev, anchor=0)
    assert line.straightness == pytest.approx(math.sqrt(9 ** 2 + 3) / (9 * 2.0), rel=1e-12)  # end-to-end / contour
    assert line.mean_bend_deg == pytest.approx(120.0, abs=1e-6)
    # a pair colliding elsewhere in the box counts among the disks but not in the cluster or the line
    xs = np.append(xz, [40.0, 42.0])
    ys = np.append(yz, [40.0, 40.0])
    more = mb.ManyBodyState(xs, ys, np.zeros(n + 2), np.zeros(n + 2), np.zeros(n + 2), box)
    ev2 = {"i": np.append(ev["i"], n), "j": np.append(ev["j"], n + 1)}
    line2 = mb.collapse_line(more, ev2, anchor=0)
    assert line2.disks.size == n + 2 and line2.cluster.size == n and line2.chain.size == n
    assert line2.mean_bend_deg == pytest.approx(120.0, abs=1e-6)


def test_wilson_interval():
    low, high = mb.wilson_interval([0, 5, 10], [10, 10, 10])
    assert low[0] == 0.0 and 0.0 < high[0] < 0.35  # 0 of 10: the upper end is about 0.28
    assert high[0] == pytest.approx(0.2775, abs=1e-3)
    assert low[1] == pytest.approx(1 - high[1]) and low[2] == pytest.approx(1 - high[0])


def test_references():
    assert mb.henderson_contact_value(0.0) == 1.0
    assert mb.henderson_contact_value(0.22) == pytest.approx((1 - 7 * 0.22 / 16) / 0.78 ** 2)
    # dilute limit: 2 n sigma sqrt(pi T) with n = nu / pi, sigma = 2
    nu = 1e-6
    assert mb.enskog_collision_frequency(nu, 4.0) == pytest.approx(2 * nu / math.pi * 2 * math.sqrt(4 * math.pi),
                                                                   rel=1e-5)
    smooth = CollisionParams(0.8, 1.0)
    assert mb.cooling_per_collision(smooth, 2.0, 0.0) == (pytest.approx(-(1 - 0.64) * 2.0 / 2, rel=1e-15), 0.0)
    # elastic rough disks in equipartition: no net energy loss and no transfer
    rough = CollisionParams(1.0, -1.0, 0.4)
    d_tr, d_rot = mb.cooling_per_collision(rough, 1.0, 1.0)
    assert d_tr == pytest.approx(0.0, abs=1e-15) and d_rot == pytest.approx(0.0, abs=1e-15)
    # Haff's law: closed form for smooth disks equals the integrated equation
    t = np.array([0.0, 1.0, 10.0])
    closed, _ = mb.homogeneous_cooling(smooth, 0.22, 1.0, 0.0, t)
    omega = mb.enskog_collision_frequency(0.22, 1.0)
    assert closed[0] == 1.0
    assert closed[2] == pytest.approx(1.0 / (1.0 + 10.0 * (1 - 0.64) * omega / 4) ** 2, rel=1e-14)


@pytest.mark.jit  # worker processes run the engine; as plain Python it takes ~60 s
def test_ensemble_is_the_same_on_one_or_two_processes():
    """Each member's scene depends on (seed, member) only: the back-end and its worker count change nothing."""
    settings = mb.RunSettings(max_collisions_per_particle=100)
    kwargs = dict(seeds=2, seed=9, settings=settings)
    serial = mb.ensemble([0.3, 1.0], 1.0, 1.5, 64, workers=1, **kwargs)
    local = mb.ensemble([0.3, 1.0], 1.0, 1.5, 64, workers=2, **kwargs)
    key = lambda m: (m["r"], m["member"])  # noqa: E731
    # wall time is not part of the answer; nan (no verification) is written as the string so that it compares equal
    strip = lambda m: {k: ("nan" if v != v else v) for k, v in m.items() if not k.endswith("wall_time")}  # noqa
    assert [strip(m) for m in sorted(serial.members, key=key)] == [strip(m) for m in sorted(local.members, key=key)]
    assert (serial.runs + serial.undecided).tolist() == [2, 2] and serial.collapsed[1] == 0  # elastic: never
    # elastic runs end at the collision cap: "no collapse within the run length", decided, fraction 0
    assert serial.capped[1] == 2 and serial.runs[1] == 2 and serial.fraction[1] == 0.0


# ============================================================================ reliability fixes (issue 9) ==
def test_too_small_box_names_the_disk_count():
    with pytest.raises(ParameterError) as exc:
        mb.initial_state(2, 0.22)
    assert exc.value.name == "n" and exc.value.value == 2 and "6 radii" in exc.value.allowed


def test_disk_count_is_bounded_by_memory():
    limit = mb.max_disks(0.22)
    # N = 10^6 must fit (issue 6: in 2 GiB), the budget must not: 8 GiB / (bytes per disk) at nu = 0.22.
    assert 10 ** 6 < limit == int(mb.MEMORY_BUDGET // (mb.BYTES_PER_DISK + mb.BYTES_PER_CELL * math.pi / 0.88))
    assert mb.check_disk_count(limit, 0.22) == limit
    with pytest.raises(ParameterError, match=f"2 <= n <= {limit}"):
        mb.check_disk_count(limit + 1, 0.22)
    assert mb.max_disks(0.01) < limit  # a dilute box needs more cells per disk
    with pytest.raises(ParameterError, match="events"):
        mb.RunSettings(keep_events=mb.MAX_KEEP_EVENTS + 1)
    with pytest.raises(ParameterError, match="max_collisions"):
        mb.RunSettings(max_collisions=mb.MAX_COLLISIONS_CAP + 1)


@pytest.mark.parametrize("n", [1, 3, 10, 1000])
def test_wilson_interval_is_exact_at_the_ends(n):
    k = np.arange(n + 1)
    low, high = mb.wilson_interval(k, np.full(n + 1, n))
    assert low[0] == 0.0 and high[-1] == 1.0  # exactly, not 5.55e-17
    p = k / n
    assert np.all(low <= p) and np.all(p <= high)
    # the textbook form (c -+ h) / (1 + z^2/n), away from the ends where it has no cancellation
    z = 1.959963984540054
    c = p + z * z / (2 * n)
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    inner = slice(1, n) if n > 1 else slice(0, 0)
    assert np.allclose(low[inner], ((c - h) / (1 + z * z / n))[inner], rtol=1e-12, atol=0)
    assert np.allclose(high[inner], ((c + h) / (1 + z * z / n))[inner], rtol=1e-12, atol=0)
    assert np.isnan(mb.wilson_interval([0], [0])[0][0])


def test_cut_short_members_are_undecided():
    for status in mb.UNDECIDED_STATUSES:
        assert not mb.member_decided({"status": status})
    assert mb.member_decided({"status": "collapsed"}) and mb.member_decided({"status": "flew_apart"})
    assert mb.member_decided({"status": mb.CAPPED_STATUS})  # reached the run length without collapsing
    # a trigger left undecided by a work cap decides nothing either (the run went on past it)
    assert not mb.member_decided({"status": mb.CAPPED_STATUS, "verdict": "undecided"})


def test_ensemble_is_validated_before_any_work():
    with pytest.raises(ParameterError, match="r"):
        mb.check_ensemble([0.5, 1.5], 0.3, 1.5, 64, 0.22, seeds=2)
    with pytest.raises(ParameterError, match="workers"):
        mb.check_ensemble([0.5], 0.3, 1.5, 64, 0.22, seeds=2, workers=0)
    with pytest.raises(ParameterError, match="seeds"):
        mb.check_ensemble([0.5], 0.3, 1.5, 64, 0.22, seeds=mb.MAX_SEEDS + 1)


def test_read_state_refuses_a_count_that_does_not_fit_its_metadata(tmp_path):
    state = mb.initial_state(16, 0.22, seed=1)
    cols = {k: v[:-1] for k, v in state.columns().items()}
    io.write_csv(tmp_path / "state.csv", cols)
    (tmp_path / "metadata.json").write_text(json.dumps({"parameters": {"n": 16}, "box_side": state.box}))
    with pytest.raises(InputFileError, match="15 disks .* describes 16"):
        read_state(tmp_path / "state.csv")


@pytest.mark.jit
def test_expected_crossings_per_collision_matches_an_elastic_gas():
    """The runaway guard's reference: sqrt(2) / (nu g(2) s) crossings per collision (Enskog rate, Maxwellian
    speeds). Measured on elastic gases over 20000 collisions (relative statistical error ~1%); Henderson's
    g(2) is good to 1% and a finite box adds a few %: 8% covers it (measured: within 4%)."""
    for nu in (0.22, 0.01):
        state = mb.initial_state(256, nu, seed=2, rotating=False)
        res = mb.simulate(CollisionParams(1.0, 1.0), state,
                          mb.RunSettings(max_collisions=20000, max_collisions_per_particle=None))
        expected = mb.expected_crossings_per_collision(state.box, state.n, mb.cell_layout(state.box)[1])
        assert res.counts["crossings"] / res.collisions == pytest.approx(expected, rel=0.08)


@pytest.mark.jit
def test_dilute_few_disk_box_is_no_runaway():
    """At nu = 0.004 a gas has ~170 crossings per collision: the old plain cap (100 per collision) stopped it."""
    state = mb.initial_state(16, 0.004, seed=3, rotating=False)
    res = mb.simulate(CollisionParams(1.0, 1.0), state,
                      mb.RunSettings(max_collisions=3000, max_collisions_per_particle=None))
    assert res.status == "max_collisions", res.message
    assert res.counts["crossings"] / res.collisions > 100


@pytest.mark.jit  # ~190 s without the JIT (every cell crossing of the runaway in Python); the compiled pass runs it
def test_runaway_block_still_stops_max_events():
    """A block of disks drifting together (one velocity) crosses cells and never collides: a runaway."""
    box = 40.0
    x = np.array([10.0, 12.0, 30.0])
    y = np.array([10.0, 10.0, 30.0])
    vx, vy = np.full(3, 0.3), np.full(3, 0.1 * math.sqrt(2.0))
    st = mb.ManyBodyState(x=x, y=y, vx=vx, vy=vy, omega=np.zeros(3), box=box)
    res = mb.simulate(CollisionParams(0.5, 1.0), st, mb.RunSettings(max_collisions=10,
                                                                      max_collisions_per_particle=None))
    assert res.status == "max_events" and res.collisions == 0, res.message
    assert "crossings per collision" in res.message


def test_sticking_pair_never_carries_an_overlap_on():
    """r = 0, eta = -1: after the first collision the pair has zero normal velocity and no predicted event; the
    round-off of re-origins lets it drift. The engine checks each disk against its last partner at every
    re-origin and stops precision_lost instead of carrying an overlap on."""
    a = math.radians(132.5)
    n = np.array([math.cos(a), math.sin(a)])
    pos = np.array([[0.0, 0.0], -2.0 * n, [3.0, 0.0]]) + 10.0
    v = np.array([[0.0, 0.0], 1e-5 * n, [0.1, -0.2]])
    st = mb.ManyBodyState(x=pos[:, 0], y=pos[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(3), box=20.0)
    res = mb.simulate(CollisionParams(0.0, -1.0, 1.5), st,
                      mb.RunSettings(max_collisions=40, max_collisions_per_particle=None, max_wall_time=20.0))
    if res.status == "precision_lost":
        assert "drifted into an overlap" in res.message
    else:
        assert mb.Engine(res.state, CollisionParams(0.0, -1.0, 1.5), rescale=False).min_gap() \
            >= -mbk.CONTACT_TOLERANCE


def test_partner_overlap_sees_an_overlapping_last_partner():
    st = mb.ManyBodyState(x=np.array([5.0, 7.0 - 1e-12, 15.0]), y=np.array([5.0, 5.0, 15.0]),
                          vx=np.zeros(3), vy=np.zeros(3), omega=np.zeros(3), box=20.0)
    eng = mb.Engine(st, CollisionParams(0.5, 1.0), rescale=False)
    assert eng.lastp.tolist() == [-1, -1, -1]
    assert mbk.partner_overlap(0.0, eng.m, eng.s, eng.P, eng.Q, eng.lastp) == math.inf
    eng.lastp[:2] = [1, 0]
    gap = mbk.partner_overlap(0.0, eng.m, eng.s, eng.P, eng.Q, eng.lastp)
    assert gap == pytest.approx(-1e-12, rel=1e-3)


@pytest.mark.jit
def test_resume_continues_bit_for_bit(tmp_path):
    """N collisions, checkpoint, resume to 2N == 2N in one go (every array, incl. rescaling and re-origins)."""
    params = CollisionParams(0.8, 0.3, 1.5)
    state = mb.initial_state(256, 0.22, seed=7)
    one = mb.simulate(params, state, mb.RunSettings(max_collisions=40000))
    path = tmp_path / mb.CHECKPOINT_NAME
    half = mb.simulate(params, state, mb.RunSettings(max_collisions=20000), checkpoint=path)
    assert half.collisions == 20000 and path.is_file()
    two = mb.resume(path, mb.RunSettings(max_collisions=40000))
    assert two.status == one.status and two.collisions == one.collisions
    assert one.counts["reorigins"] > 0
    assert two.counts == one.counts
    for name in ("x", "y", "vx", "vy", "omega"):
        assert np.array_equal(getattr(two.state, name), getattr(one.state, name)), name
    for name in one.events:
        assert np.array_equal(two.events[name], one.events[name]), name
    assert two.time == one.time


@pytest.mark.jit
def test_interrupted_run_resumes_to_the_same_result(tmp_path):
    params = CollisionParams(0.9, 1.0)
    state = mb.initial_state(128, 0.22, seed=5, rotating=False)
    settings = mb.RunSettings(max_collisions=12000, chunk_collisions=500)
    one = mb.simulate(params, state, settings)
    calls = [0]

    def stop():  # interrupt after 6 chunks (the path of Ctrl-C and of should_stop is the same)
        calls[0] += 1
        return calls[0] == 6

    path = tmp_path / mb.CHECKPOINT_NAME
    cut = mb.simulate(params, state, settings, should_stop=stop, checkpoint=path)
    assert cut.status == "interrupted" and 0 < cut.collisions < 12000
    two = mb.resume(path, settings)
    assert two.collisions == one.collisions
    assert np.array_equal(two.state.x, one.state.x) and np.array_equal(two.state.vy, one.state.vy)


def test_broken_checkpoint_is_one_line_input_error(tmp_path):
    path = tmp_path / mb.CHECKPOINT_NAME
    with pytest.raises(InputFileError, match="no checkpoint"):
        mb.load_checkpoint(path)
    path.write_bytes(b"not a zip")
    with pytest.raises(InputFileError, match="not a readable checkpoint"):
        mb.load_checkpoint(path)


def test_serial_ensemble_stops_as_a_whole_on_ctrl_c(monkeypatch):
    """On the serial back-end Ctrl-C lands in a member's simulate(); the ensemble must stop, not go on."""
    calls = [0]
    original = mb.Engine.run_chunk

    def chunk(self, *args):
        calls[0] += 1
        if calls[0] == 3:
            raise KeyboardInterrupt
        return original(self, *args)

    monkeypatch.setattr(mb.Engine, "run_chunk", chunk)
    res = mb.ensemble([0.5], 1.0, 1.5, 16, seeds=3, workers=1,
                      settings=mb.RunSettings(max_collisions=300, chunk_collisions=100))
    assert res.status == "interrupted" and "after 0 of 3" in res.message
    assert res.runs.tolist() == [0] and res.undecided.tolist() == [0]


@pytest.mark.parametrize("chunks", [(7, 1000), (None, 61)])
def test_outputs_do_not_depend_on_the_chunk_size(chunks, tmp_path):
    """The same seed cut into chunks of different sizes (fixed, or sized by wall time): the same final state,
    events and energy series, byte for byte in the files (every chunk ends at the next planned energy sample)."""
    params = CollisionParams(0.8, 0.3, 1.5)
    state = mb.initial_state(128, 0.22, seed=4)
    texts = []
    for k, chunk in enumerate(chunks):
        res = mb.simulate(params, state, mb.RunSettings(max_collisions=6000, chunk_collisions=chunk))
        assert res.collisions == 6000 and res.energy["time"].size > 50
        for name, columns in res.tables().items():
            io.write_csv(tmp_path / f"{k}-{name}", columns)
        texts.append({name: (tmp_path / f"{k}-{name}").read_bytes() for name in res.tables()})
    assert set(texts[0]) == {"state.csv", "events.csv", "energy.csv"}
    for name in texts[0]:
        assert texts[0][name] == texts[1][name], name
    # the samples sit at the planned collision counts: 0.5 per disk apart up to 50 per disk
    energy = res.energy["collisions"]
    assert energy[:5].tolist() == [0, 32, 64, 96, 128]


def test_kernel_status_codes_map_to_the_run_statuses():
    s = mb.initial_state(30, 0.22, seed=1)
    res = mb.simulate(CollisionParams(0.9, 0.5), s, mb.RunSettings(max_collisions=50))
    assert res.status is Status.MAX_COLLISIONS and res.status.exit_code == 0
    assert res.summary()["status"] == "max_collisions" and isinstance(res.summary()["status"], str)


@pytest.mark.jit
def test_runaway_stop_does_not_depend_on_the_chunk_size(monkeypatch, tmp_path):
    """A run that ends at the runaway guard (a drifting cluster; the `--n 256 --seed 3` scene of the CLI) stops at
    the same collision with kernel calls of ~1 ms and of ~0.15 s: the guard counts events per window of N/4
    collisions of the run, whatever the calls."""
    from collapsecli.core.many_body import driver

    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(256, 0.22, seed=3)
    runs = []
    for seconds in (driver.CHUNK_SECONDS, 1e-3):
        monkeypatch.setattr(driver, "CHUNK_SECONDS", seconds)
        runs.append(mb.simulate(params, state, mb.RunSettings()))
    a, b = runs
    assert a.status == b.status == "max_events" and a.collisions == b.collisions, (a.message, b.message)
    assert a.message == b.message
    for name in ("state.csv", "energy.csv"):
        io.write_csv(tmp_path / f"a-{name}", a.tables()[name])
        io.write_csv(tmp_path / f"b-{name}", b.tables()[name])
        assert (tmp_path / f"a-{name}").read_bytes() == (tmp_path / f"b-{name}").read_bytes(), name


# ================================================================ the clock's resolution guard (issue 15) ==
#: Fig. 2's eigenmode triple (lambda = 0.5025: gaps shrink by r / lambda ~ 0.2 per collision) in a gas, as in
#: test_many_body_verify's built scenes.
FIG2 = CollisionParams(0.1, 0.05, 1.5)
CASCADE_BOX = 40.0


def _cascade_scene(delay: float, gas: int = 40) -> mb.ManyBodyState:
    """The eigenmode triple at the box centre, moved back along its velocities by ``delay`` (its collapse then starts
    at clock reading ~``delay``), and ``gas`` slow disks (speeds ~0.03) at least 10 R from it."""
    from collapsecli.core import three_body as tb

    scene = tb.eigenmode_scene(FIG2, 84.8, 1e-3)
    rng = np.random.default_rng(20261212)
    pos = [p + CASCADE_BOX / 2 - v * delay for p, v in zip(scene.x, scene.v)]
    vel = list(scene.v)
    while len(pos) < 3 + gas:
        p = rng.uniform(1.5, CASCADE_BOX - 1.5, 2)
        if all(np.hypot(*(p - q)) > 2.5 for q in pos) and np.min(np.hypot(*(np.array(pos[:3]) - p).T)) > 10.0:
            pos.append(p)
            vel.append(rng.normal(0.0, 0.03, 2))
    pos, vel = np.array(pos), np.array(vel)
    return mb.ManyBodyState(x=pos[:, 0], y=pos[:, 1], vx=vel[:, 0], vy=vel[:, 1], omega=np.zeros(len(pos)),
                            box=CASCADE_BOX, time=0.0)


def _one_by_one(state, threshold, cap=200):
    """Run one collision per kernel call; per collision ``(i, j, clock reading t, own flight f, own gap)`` in
    engine time (no rescaling: engine = physical time), the stop code and the re-origins of the run.

    A call ends right after its collision, so a re-origin that leaves the clock at 0 came after it (the guard at
    that collision: the old origin was in force), any other one before it."""
    eng = mb.Engine(state, FIG2, ring=cap, rescale=False)
    last = np.full(state.n, -math.inf)
    rows, code = [], 0
    while code == 0 and eng.collisions < cap:
        origin, before, done = eng.clock[mbk.F_ORIGIN], eng.counters[mbk.C_REORIGINS], eng.collisions
        code = eng.run_chunk(1, 10 ** 6, threshold)
        if eng.collisions == done:
            break
        k = (eng.collisions - 1) % cap
        i, j, time = int(eng.ev_i[k]), int(eng.ev_j[k]), float(eng.ev_time[k])
        moved = eng.counters[mbk.C_REORIGINS] - before
        if moved and eng.clock[mbk.F_NOW] != 0.0:
            origin = eng.clock[mbk.F_ORIGIN]  # moved before the collision
        if moved <= 1 or eng.clock[mbk.F_NOW] != 0.0:
            rows.append((i, j, time - origin, time - max(last[i], last[j]), float(eng.ev_own[k])))
        last[i] = last[j] = time
    return rows, code, int(eng.counters[mbk.C_REORIGINS]), eng


#: The triple's trigger at the default threshold, recorded before the guard judged own flights (d87dd3e, where it
#: judged the step between consecutive collisions of the box): collision 14, disks 0 and 1, this gap. Neither rule
#: re-origins this cascade above 1e-12, so both follow the same arithmetic, bit for bit. Re-recorded at delay 8
#: (was 7.777648353786208e-13) when the rough rule began to form u_n from v_j - v_i instead of through u (issue 24,
#: DESIGN.md section 6): a 2.3e-16 change of the gap, below the cell-local ulp of the positions (~4e-16).
CASCADE_TRIGGER = {0.0: 7.778150488908695e-13, 8.0: 7.77994404454673e-13}
#: How far a recorded trigger gap may move with the start's last ulps (another CPU's libm or LAPACK, or the
#: eigenmode's own rounding): the scene's positions near the box centre are rounded to ulp(CASCADE_BOX / 2)
#: = 3.6e-15 and the gap of the colliding pair inherits a few of those; 8 of them bound it (at 1e-13 float64 holds
#: only ~2 digits of a gap here, so a recorded float says nothing finer).
TRIGGER_GAP_TOL = 8 * math.ulp(CASCADE_BOX / 2)


@pytest.mark.parametrize("delay", [0.0, 8.0])
def test_a_collapse_cascade_keeps_its_flights_resolved(delay):
    """The triple's cascade to the end of float64 (no criterion), starting at clock reading 0 or ~8 (where its
    flights, ~1e-8 of a unit at the float64 floor, fall far below 2^-30 of the clock): every collision's own flight
    is at least RESOLUTION_GUARD t / (1 + G) (the guard's bound: then it carries ~7 digits of the clock), the clock
    was re-origined inside the cascade, the cascade reaches the float64 floor, and the criterion fires where it
    did before."""
    guard = mbk.RESOLUTION_GUARD
    rows, code, reorigins, eng = _one_by_one(_cascade_scene(delay), -math.inf)
    cascade = [r for r in rows if r[0] < 3 and r[1] < 3]
    assert len(cascade) >= 20
    worst = min(r[3] / r[2] for r in cascade if r[2] > 0)
    assert worst >= guard / (1 + guard), worst
    assert min(r[4] for r in cascade) < 1e-15  # as deep as float64 positions go (cell-local ulp ~4e-16)
    # the re-origins this needs: at delay 8 the flights reach G t after ~15 collisions (measured: 2 re-origins,
    # one where the next step fell below G t, one at the end); at delay 0 the clock stays small (one, at the end)
    assert reorigins >= (2 if delay > 0 else 1)
    rows, code, reorigins, eng = _one_by_one(_cascade_scene(delay), mb.DEFAULT_THRESHOLD)
    assert code == codes.COLLAPSED and eng.collisions - 1 == 14 and reorigins == 0
    assert eng.trigger()["i"] == 0 and eng.trigger()["j"] == 1
    assert abs(eng.trigger_gap - CASCADE_TRIGGER[delay]) <= TRIGGER_GAP_TOL, eng.trigger_gap


@pytest.mark.jit
def test_a_gas_reorigins_only_on_schedule():
    """An elastic gas of 65536 disks: every move of the origin is a scheduled one (the clock ran for
    REORIGIN_DISTANCE / v_rms, ~75,000 collisions here). The guard on the step between any two consecutive
    collisions of the box fired by chance, ~G k^2 / 2 after k collisions since the origin (~1.3 per scheduled
    interval here; measured before this rule: ~26 per 10^6 collisions at N = 131072); on own flights and new
    predictions it fires ~1e-8 per collision."""
    state = mb.initial_state(65536, 0.22, seed=6, rotating=False)
    eng = mb.Engine(state, CollisionParams(1.0, 1.0), rescale=False)
    origins, schedule = [eng.clock[mbk.F_ORIGIN]], [eng.clock[mbk.F_REORIGIN_AT]]
    for _ in range(200):
        before = eng.counters[mbk.C_REORIGINS]
        schedule_now = eng.clock[mbk.F_REORIGIN_AT]
        assert eng.run_chunk(2000, 10 ** 9, 1e-300) == 0
        moved = eng.counters[mbk.C_REORIGINS] - before
        assert moved <= 1  # scheduled ones are ~75,000 collisions apart
        if moved:
            origins.append(eng.clock[mbk.F_ORIGIN])
            schedule.append(schedule_now)
    intervals = np.diff(origins)
    assert len(intervals) >= 4
    # the origin moves to the last event before the scheduled time: one spacing of the box's events earlier (mean
    # ~1e-5 time units here, the largest of ~10^6 spacings ~2e-4), far less than 1e-3 of the 2.83 of an interval
    assert np.all(intervals >= np.array(schedule[1:]) * (1 - 1e-3)), (intervals, schedule)


@pytest.mark.jit
def test_main_loop_alone_is_compiled_without_reference_counting():
    """Only the main loop (each queue kind's copy) opts out of numba's reference counting (NO_REFCOUNT); the kernels
    it calls, which may allocate (the queue's re-origin shift does), set it on explicitly, so they keep it even when
    their first compile happens from inside the loop (a callee inherits its caller's setting unless it sets its
    own). A run through both queues that re-origins, rescales and allocates there gives the same events."""
    from collapsecli.kernels import event_queue, jit

    assert all(loop.targetoptions["_nrt"] is False for loop in mbk.RUN_CHUNK.values())
    for callee in (mbk.reorigin, mbk.partner_overlap, event_queue.calendar_queue_shift, event_queue.heap_queue_shift):
        assert callee.targetoptions["_nrt"] is True, callee
    assert jit.JIT_OPTIONS["_nrt"] is True and jit.NO_REFCOUNT == {"_nrt": False}
    params = CollisionParams(0.8, -0.4)
    runs = {}
    for queue in ("calendar", "heap"):
        eng = mb.Engine(mb.initial_state(64, 0.3, seed=4, rotating=True), params, rescale=True, queue=queue)
        for _ in range(20):
            eng.run_chunk(500, 10 ** 9, -math.inf)
        runs[queue] = eng
    assert runs["calendar"].counters[mbk.C_RESCALES] > 0 and runs["calendar"].counters[mbk.C_REORIGINS] > 0
    assert np.array_equal(runs["calendar"].P, runs["heap"].P) and np.array_equal(runs["calendar"].Q, runs["heap"].Q)


def _exact_discriminant(dx, dv):
    """``b^2 - |dv|^2 (|dx|^2 - 4)`` of the float64 data, in exact rational arithmetic."""
    x, v = [Fraction(a) for a in dx], [Fraction(a) for a in dv]
    b = sum(p * q for p, q in zip(x, v))
    return b * b - sum(q * q for q in v) * (sum(p * p for p in x) - 4)


def test_cheap_miss_test_never_rejects_a_hit(rng):
    """The pair scan's cheap miss test (:func:`cells._surely_missing`) against the exact discriminant of the float
    data: it may reject only pairs whose exact D < 0, including near grazes (impact parameter 2 (1 + delta),
    |delta| down to 1e-16, where the naive D is all round-off); and it catches most ordinary misses (else it would
    be useless)."""
    rejected = misses = 0
    for k in range(4000):
        dv = rng.normal(size=2) * 10.0 ** rng.uniform(-3, 3)
        if k % 2:  # a near graze: start far behind, offset sideways by 2 (1 + delta)
            u = dv / np.linalg.norm(dv)
            side = np.array([-u[1], u[0]])
            delta = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-16, -1)
            dx = -u * rng.uniform(2.5, 6.0) + 2.0 * (1.0 + delta) * side
        else:
            dx = rng.uniform(-6.0, 6.0, size=2)
        b = float(dx[0] * dv[0] + dx[1] * dv[1])  # as the scan forms them
        if b >= 0.0 or dx @ dx <= 4.0:
            continue
        exact = _exact_discriminant(dx, dv)
        if cells._surely_missing(b, float(dx[0] * dx[0] + dx[1] * dx[1]), float(dv[0] * dv[0] + dv[1] * dv[1])):
            assert exact < 0, (dx, dv)
            rejected += 1
        misses += exact < 0
    assert rejected > 0.5 * misses


def test_energy_samples_are_the_engine_temperatures_at_their_collision_counts():
    """The driver evaluates the temperatures once per engine state (shared by the sample and the progress report):
    every energy sample of a cooling rough run (velocity rescalings included) must equal what a second engine,
    advanced to that sample's collision count, gives (the same arrays, the same numpy sums: equal, not close)."""
    params = CollisionParams(0.8, -0.5, 1.5)
    state = mb.initial_state(64, 0.22, seed=3, inertia=1.5)
    reports = []
    res = mb.simulate(params, state, mb.RunSettings(max_collisions=4000, verify=False),
                      observer=lambda p: reports.append((p.done, p.fields["t_tr"], p.fields["t_rot"])))
    twin = mb.Engine(state, params, ring=res.settings.keep_events)

    def advance_to(c: int) -> None:
        while twin.collisions < c:  # a raw trigger of the criterion ends a call early; the run went on past it
            twin.run_chunk(c - twin.collisions, 10 ** 12, res.settings.gap_threshold)

    rows = list(zip(res.energy["collisions"], res.energy["t_tr"], res.energy["t_rot"]))
    assert len(rows) > 10 and reports
    for c, t_tr, t_rot in rows:
        advance_to(int(c))
        assert twin.collisions == c and (t_tr, t_rot) == twin.temperatures()
    advance_to(res.collisions)
    assert reports[-1][1:] == twin.temperatures()  # the last progress report: the final state's, not a stale one
