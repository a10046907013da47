"""Many-body engine: kernel against its brute-force twin, the heap, scenes, stops, confirmation, collapse line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli import io
from collapsecli.core import many_body as mb
from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import many_body as mbk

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
    mbk.queue_build(heap, hkey, hpos, dkey, key)
    assert np.all(dkey[n:] == math.inf)
    for _ in range(500):
        i = int(rng.integers(n))
        key[i] = rng.random() if rng.random() < 0.9 else math.inf
        mbk.queue_set(heap, hkey, hpos, dkey, i, key[i])
        assert np.array_equal(dkey[:n], key)
        assert np.all(hpos[heap] == np.arange(groups))
        assert np.array_equal(hkey, [dkey[g * mbk.QUEUE_GROUP:(g + 1) * mbk.QUEUE_GROUP].min() for g in heap])
        children = np.arange(1, groups)
        assert np.all(hkey[(children - 1) // mbk.HEAP_ARITY] <= hkey[children])
        if np.isfinite(key).any():
            first = mbk.queue_disk(dkey, heap[0], hkey[0])
            assert key[first] == key.min() and first == int(np.argmin(key))  # random keys: no ties
    # a nan key reaches the root, where the main loop stops with PRECISION_LOST
    mbk.queue_set(heap, hkey, hpos, dkey, 5, math.nan)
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
    io.write_csv(path, s.columns())
    back = mb.read_state(path, nu=0.22)
    assert np.array_equal(back.x, s.x) and np.array_equal(back.omega, s.omega) and back.box == s.box
    io.write_json(tmp_path / "metadata.json", {"box_side": s.box})
    assert mb.read_state(path, nu=0.1).box == s.box  # the box side of metadata.json wins
    bad = s.columns()
    bad["x"] = bad["x"].copy()
    bad["x"][1] = bad["x"][0]
    bad["y"] = bad["y"].copy()
    bad["y"][1] = bad["y"][0] + 1.0
    io.write_csv(tmp_path / "overlap.csv", bad)
    with pytest.raises(InputFileError, match="overlap"):
        mb.read_state(tmp_path / "overlap.csv", box=s.box)
    io.write_csv(tmp_path / "missing.csv", {"x": s.x, "y": s.y})
    with pytest.raises(InputFileError, match="vx"):
        mb.read_state(tmp_path / "missing.csv")
    with pytest.raises(InputFileError, match="no such file"):
        mb.read_state(tmp_path / "nothing.csv")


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
    res = mb.simulate(p, s, mb.RunSettings(max_wall_time=1e-9, chunk_collisions=10))
    assert res.status == "wall_time" and res.collisions == 10
    res = mb.simulate(p, s, mb.RunSettings(chunk_collisions=10), should_stop=lambda: True)
    assert res.status == "interrupted" and res.collisions == 10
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


def test_ensemble_is_the_same_on_one_or_two_processes():
    """Each member's scene depends on (seed, member) only: the back-end and its worker count change nothing."""
    settings = mb.RunSettings(max_collisions_per_particle=100)
    kwargs = dict(seeds=2, seed=9, settings=settings)
    serial = mb.ensemble([0.3, 1.0], 1.0, 1.5, 64, workers=1, **kwargs)
    local = mb.ensemble([0.3, 1.0], 1.0, 1.5, 64, workers=2, **kwargs)
    key = lambda m: (m["r"], m["member"])  # noqa: E731
    strip = lambda m: {k: v for k, v in m.items() if k != "wall_time"}  # noqa: E731
    assert [strip(m) for m in sorted(serial.members, key=key)] == [strip(m) for m in sorted(local.members, key=key)]
    assert serial.runs.tolist() == [2, 2] and serial.collapsed[1] == 0  # elastic disks never collapse
