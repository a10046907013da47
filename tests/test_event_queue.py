"""The many-body engine's event queues (grouped 4-ary heap and calendar queue) against a slow, obviously correct
twin: a sort of the per-disk keys in the queues' documented strict total order (nan first, then the key, then the
disk index). And whole runs: the two queues give the same events and states bit for bit."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

from collapsecli.core import many_body as mb
from collapsecli.core.many_body.engine import SERIES
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import calendar_queue as cq
from collapsecli.kernels import event_queue as eq
from collapsecli.kernels.jit import kernel

KINDS = {"heap": eq.QUEUE_HEAP, "calendar": eq.QUEUE_CALENDAR}


def twin_front(keys):
    """(key, disk) first in the queues' order: the lowest-index nan if any, else the smallest key, lowest index."""
    order = sorted(range(len(keys)), key=lambda i: (0, 0.0, i) if math.isnan(keys[i]) else (1, keys[i], i))
    return keys[order[0]], order[0]


def assert_front(queue, keys):
    t, i = eq.queue_top(queue)
    k, d = twin_front(keys)
    assert int(i) == d
    assert (math.isnan(t) and math.isnan(k)) or t == k


#: Keys from a small pool (ties, across groups and within one) and any float, with inf, -inf and nan.
pool = [0.0, 0.5, 1.0, 1.0 + 2 ** -52, 3.0, 1e-300, 7.25]
key_strategy = hs.one_of(hs.sampled_from(pool), hs.floats(min_value=-10.0, max_value=1e6),
                         hs.sampled_from([math.inf, -math.inf, math.nan]), hs.floats(allow_nan=True))


@pytest.mark.parametrize("kind", KINDS)
@given(n=hs.integers(1, 70), data=hs.data())
def test_queue_front_matches_the_sorted_twin_under_any_updates(kind, n, data):
    keys = data.draw(hs.lists(key_strategy, min_size=n, max_size=n))
    queue = eq.queue_arrays(KINDS[kind], n)
    eq.queue_load(queue, np.array(keys))
    assert np.all(queue[1][n:] == math.inf)  # padding
    assert_front(queue, keys)
    for i, k in data.draw(hs.lists(hs.tuples(hs.integers(0, n - 1), key_strategy), max_size=60)):
        keys[i] = k
        eq.queue_update(queue, i, k)
        assert_front(queue, keys)


def _event_loop(kind, seed, n, ties):
    """The engine's use: take the front, give it a later time (and a random other disk too), again and again;
    the times popped must be the twin's. Returns the queue."""
    rng = np.random.default_rng(seed)
    draw = (lambda size: np.round(rng.exponential(1.0, size), 1)) if ties else (lambda size: rng.exponential(1.0, size))
    keys = list(draw(n))
    queue = eq.queue_arrays(KINDS[kind], n)
    eq.queue_load(queue, np.array(keys))
    now = 0.0
    for step in range(30 * n):
        t, i = eq.queue_top(queue)
        k, d = twin_front(keys)
        assert (t, int(i)) == (k, d) and t >= now
        now = t
        keys[d] = now + float(draw(1)[0]) if rng.random() < 0.95 else math.inf
        eq.queue_update(queue, d, keys[d])
        other = int(rng.integers(n))
        keys[other] = now + float(draw(1)[0])
        eq.queue_update(queue, other, keys[other])
        if step % (7 * n + 3) == 0:  # a re-origin: shift all times (and halve them), as the engine does
            f = 2.0 if rng.random() < 0.5 else 1.0
            eq.queue_shift(queue, now, f)
            keys = [(k - now) / f for k in keys]
            now = 0.0
    return queue


#: Each drawn loop pops up to 30 n = 6000 times against an O(n) twin (~0.3 s compiled, ~1 s as Python): 25 draws
#: per queue kind vary n, seed and ties; the long deterministic loop below covers the calendar's window changes.
EVENT_LOOP_EXAMPLES = 25


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=EVENT_LOOP_EXAMPLES, deadline=None)
@given(seed=hs.integers(0, 2 ** 32 - 1), n=hs.integers(1, 200), ties=hs.booleans())
def test_queue_pops_in_order_like_an_event_loop(kind, seed, n, ties):
    _event_loop(kind, seed, n, ties)


def test_calendar_changes_windows_between_rebuilds():
    """Long enough for the calendar to run through windows (year changes, re-tuned widths) between re-origins."""
    ci = _event_loop("calendar", 7, 400, False)[-1]  # (the calendar tuple ends with ci)
    assert ci[cq.CI_YEARS] > 2 * ci[cq.CI_BUILDS]


U = 2.0 ** -51  # the spacing of floats in [2, 4)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("now, f, keys", [
    # fl(k - now) ties for both keys (2 + 1.5U and 2 + 2.5U round to the even 2 + 2U): they become equal, so the
    # lower disk must now come first
    (U / 2, 1.0, {8: 2 + 2 * U, 0: 2 + 3 * U}),
    (U / 2, 16.0, {8: 2 + 2 * U, 0: 2 + 3 * U}),
    (3.0, 1.0, {8: 1.0, 0: 1.0 + 2 ** -40}),  # keys below the new origin (corrupt; they must still come first)
    (1.0, 2.0 ** 1023, {8: 1.0 + 3 * 2 ** -52, 0: 1.0 + 4 * 2 ** -52}),  # merged below the normal range
])
def test_shift_that_merges_keys_rebuilds_into_the_tie_order(kind, now, f, keys):
    n = 30
    base = list(np.linspace(10.0, 20.0, n))
    for i, k in keys.items():
        base[i] = k
    queue = eq.queue_arrays(KINDS[kind], n)
    eq.queue_load(queue, np.array(base))
    assert_front(queue, base)
    eq.queue_shift(queue, now, f)
    shifted = [(k - now) / f for k in base]
    assert_front(queue, shifted)
    for i in range(n):  # and in order after it: pop each front by moving it far out
        t, d = eq.queue_top(queue)
        assert (t, int(d)) == twin_front(shifted)
        shifted[int(d)] = 1e9 + i
        eq.queue_update(queue, int(d), shifted[int(d)])


def test_calendar_shift_in_place_moves_few_entries():
    """A plain re-origin shifts the calendar in place (no rebuild); the order is checked by the event loop test."""
    n = 5000
    rng = np.random.default_rng(3)
    keys = rng.exponential(1.0, n) + 0.3
    queue = eq.queue_arrays(eq.QUEUE_CALENDAR, n)
    eq.queue_load(queue, keys)
    ci = queue[-1]
    builds = ci[cq.CI_BUILDS]
    eq.queue_shift(queue, 0.1 + 1e-9, 1.0)
    eq.queue_shift(queue, 0.1, 16.0)
    assert ci[cq.CI_BUILDS] == builds and ci[cq.CI_SHIFTS] == 2
    assert ci[cq.CI_MOVED] < n // 100
    assert_front(queue, list(((keys - (0.1 + 1e-9)) - 0.1) / 16.0))


@pytest.mark.parametrize("kind", KINDS)
def test_a_nan_key_comes_out_first(kind):
    """A nan surfaces at the next pop (the engine then stops with PRECISION_LOST), even when other keys of its
    group and other groups change afterwards, and until it is overwritten."""
    n = 40
    keys = list(np.linspace(1.0, 2.0, n))
    queue = eq.queue_arrays(KINDS[kind], n)
    eq.queue_load(queue, np.array(keys))
    for i, k in ((13, math.nan), (12, 0.5), (14, -1.0), (30, 0.1), (30, math.nan), (13, 5.0)):
        keys[i] = k
        eq.queue_update(queue, i, k)
        t, d = eq.queue_top(queue)
        assert math.isnan(t) and int(d) == twin_front(keys)[1]
    keys[30] = 3.0
    eq.queue_update(queue, 30, 3.0)
    assert_front(queue, keys)  # no nan left: -1.0 at disk 14


@pytest.mark.parametrize("kind", KINDS)
def test_only_infinite_keys_mean_no_event(kind):
    n = 19
    queue = eq.queue_arrays(KINDS[kind], n)
    eq.queue_load(queue, np.full(n, math.inf))
    assert eq.queue_top(queue)[0] == math.inf
    eq.queue_update(queue, 17, 4.0)
    assert tuple(map(float, eq.queue_top(queue))) == (4.0, 17.0)
    eq.queue_update(queue, 17, math.inf)
    assert eq.queue_top(queue)[0] == math.inf


def test_calendar_window_size():
    assert cq.calendar_buckets(1) == cq.MIN_BUCKETS
    assert cq.calendar_buckets(1000) == 2048 and cq.calendar_buckets(1024) == 2048 and cq.calendar_buckets(1025) == 4096


# ------------------------------------------------------------------------------------------ whole runs ---
def _run(n, params, queue, collisions, seed, **kw):
    state = mb.initial_state(n, 0.22, seed=seed, inertia=params.I, rotating=params.rotating)
    engine = mb.Engine(state, params, queue=queue, ring=200, **kw)
    status = [engine.run_chunk(collisions // 4, 10 ** 9, 1e-12, window=max(n // 4, 1)) for _ in range(4)]
    return status, engine


def _same(a, b):
    for name in ("P", "Q", "w", "tlast", "lastp", "head", "dkey", "counters", "clock"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    ea, eb = a.events(), b.events()
    assert ea.keys() == eb.keys()
    for name in ea:
        assert np.array_equal(ea[name], eb[name], equal_nan=True), name


@pytest.mark.parametrize("n, params, tc, seed", [
    (60, CollisionParams(1.0, 1.0), TCModel(), 1),  # elastic smooth
    (120, CollisionParams(0.8, 0.3, 1.5), TCModel(), 2),  # inelastic rough, cooling: rescalings
    pytest.param(300, CollisionParams(0.6, -0.4, 0.5), TCModel(1e-3, "rough"), 3,  # with the TC model
                 marks=pytest.mark.jit),
    pytest.param(2000, CollisionParams(0.9, 1.0), TCModel(), 4, marks=pytest.mark.jit),  # inelastic smooth, 250 groups
])
def test_calendar_and_heap_runs_are_identical(n, params, tc, seed):
    runs = [_run(n, params, queue, 40 * n, seed, tc=tc) for queue in ("heap", "calendar")]
    assert runs[0][0] == runs[1][0]
    _same(runs[0][1], runs[1][1])
    assert runs[0][1].counters[1] > 40 * n  # the runs did happen
    # every re-origin shifted the calendar, in place or (on a rounding tie) by a rebuild, after the first build
    calendar, reorigins = runs[1][1], runs[1][1].counts()["reorigins"]
    assert reorigins > 10 and calendar.ci[cq.CI_SHIFTS] + calendar.ci[cq.CI_BUILDS] - 1 == reorigins
    assert calendar.ci[cq.CI_YEARS] > calendar.ci[cq.CI_BUILDS]  # and windows changed in between


@pytest.mark.slow
def test_calendar_and_heap_agree_through_a_collapse():
    """The paper's Fig. 6 gas (N = 1024, r = 0.7, eta = 0.3) to its collapse: the same stop, trigger and events."""
    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(1024, 0.22, seed=0, inertia=1.5)
    engines = [mb.Engine(state, params, queue=queue) for queue in ("heap", "calendar")]
    statuses = []
    for engine in engines:
        status = 0
        while status == 0 and engine.collisions < 2_000_000:
            status = engine.run_chunk(50_000, 10 ** 9, 1e-12, window=256)
        statuses.append(status)
    assert statuses[0] == statuses[1] != 0
    _same(*engines)


@pytest.mark.jit
def test_a_checkpoint_restores_into_either_queue(tmp_path):
    """A heap run saved and restored as a calendar run (and back) goes on bit for bit."""
    params = CollisionParams(0.85, 0.2, 1.5)
    state = mb.initial_state(200, 0.22, seed=5)
    reference = mb.Engine(state, params, queue="heap")
    reference.run_chunk(3000, 10 ** 9, 1e-12)
    path = tmp_path / mb.CHECKPOINT_NAME
    mb.save_checkpoint(path, reference, {k: [0.0] for k in SERIES}, 0.0, [], 0.0)
    reference.run_chunk(3000, 10 ** 9, 1e-12)
    for queue in ("calendar", "heap"):
        engine = mb.Engine.restore(mb.load_checkpoint(path), queue=queue)
        assert engine.queue == queue
        engine.run_chunk(3000, 10 ** 9, 1e-12)
        _same(reference, engine)


def test_unknown_queue_is_refused():
    with pytest.raises(ValueError, match="queue must be one of heap, calendar"):
        mb.Engine(mb.initial_state(10, 0.2, seed=1), CollisionParams(1.0, 1.0), queue="fifo")


@kernel
def _compiled_pops(queue, updates):
    """(time, disk) after each update ``(disk, key)``, through the interface called from compiled code (each kind's
    version chosen by the queue tuple's type)."""
    out = np.empty((updates.shape[0], 2))
    for s in range(updates.shape[0]):
        eq.queue_update(queue, int(updates[s, 0]), updates[s, 1])
        t, d = eq.queue_top(queue)
        out[s, 0] = t
        out[s, 1] = d
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_compiled_callers_get_their_kinds_queue(kind):
    """Compiled code calling the interface pops what the Python-side calls pop (numba 0.68 inlining the per-kind
    versions as typed overloads mixed up the variables of two inlined queue bodies in one loop: wrong fronts)."""
    n = 50
    rng = np.random.default_rng(1)
    keys = rng.random(n)
    updates = np.column_stack([rng.integers(0, n, 300), rng.random(300)])
    compiled = eq.queue_arrays(KINDS[kind], n)
    eq.queue_load(compiled, keys)
    got = _compiled_pops(compiled, updates)
    keys = list(keys)
    for s, (d, k) in enumerate(updates):
        keys[int(d)] = k
        assert (got[s, 0], int(got[s, 1])) == twin_front(keys)
