"""The many-body verification (collapsecli.core.many_body.verify): the isolated-cluster engines against independent
references, their conservation laws, and the verdicts on built scenes embedded in a gas.

References: the three-body generic twin (collapsecli.core.three_body, mpmath) on the same initial condition; the
compiled double-double cluster kernel against the mpmath twin; momentum and angular momentum (exact in the rule);
the energy of elastic disks. Scenes: (a) a three-disk eigenmode collapse in a gas -> 'real'; (b) two unrelated
collisions 3e-13 time units apart, which trip the raw trigger -> 'false_alarm'; (c) a triple that shrinks past the
float64 trigger and separates two decades deeper -> 'false_alarm' at the depth the three-body twin finds.
"""

from __future__ import annotations

import dataclasses
import json
import math

import mpmath
import numpy as np
import pytest

from collapsecli.cli.app import main
from collapsecli.core import many_body as mb
from collapsecli.core import three_body as tb
from collapsecli.core.many_body import verify as mv
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import DD_GAP_LIMIT

#: Fig. 2's case: lambda = 0.5025, gaps shrink by r / lambda ~ 0.2 per collision.
FIG2 = CollisionParams(0.1, 0.05, 1.5)
FIG2_THETA = 84.8
#: At theta = 50 degrees the same disks shrink to 2e-14 (below the float64 trigger 1e-12) and then separate
#: (measured with the 50-digit three-body twin: 20 collisions, deepest next gap 2.0e-14).
SHALLOW_THETA = 50.0
#: Digits of the mpmath runs compared here, and the error allowance of a gap: every run moves all disks at every
#: event, so a position carries ~1 rounding per collision of its arithmetic's unit round-off eps times the
#: coordinate scale S (~3); over the ~40 collisions compared, and two runs, at most GAP_ERR_ULPS = 200 of them.
DIGITS = 41
GAP_ERR_ULPS = 200.0
COORDINATE_SCALE = 3.0


def _gap_allowance(eps: float) -> float:
    return GAP_ERR_ULPS * eps * COORDINATE_SCALE


def _mp_lists(x, v, w):
    f = mpmath.mpf
    return ([f(float(a)) for a in x[:, 0]], [f(float(a)) for a in x[:, 1]], [f(float(a)) for a in v[:, 0]],
            [f(float(a)) for a in v[:, 1]], [f(float(a)) for a in w])


def _cluster_of(x, v, w) -> mv.Cluster:
    n = len(w)
    return mv.Cluster(np.arange(n), n, x[:, 0], x[:, 1], v[:, 0], v[:, 1], np.asarray(w, dtype=float), 0, 0.0,
                      math.inf, 1.0)


# ------------------------------------------------------------------------------------ the isolated engines --
def test_isolated_twin_repeats_the_three_body_twin():
    """3 disks, Fig. 2's eigenmode: the generic cluster engine in mpmath gives the three-body twin's collisions
    (pairs, times) and, shifted by one, its next-collision gaps (ours: the pair's gap right after the previous
    collision), within the round-off allowance, down to 1e-28."""
    # the float64 start, centred in mpmath as the three-body twin centres it (a float64 centring rounds the
    # contact distance 2 of the colliding pair, which the 41-digit twin then sees as an overlap)
    scene = dataclasses.replace(tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3), exact=None)
    ref = tb.run_three_body(FIG2, scene, tb.RunSettings(gap_threshold=1e-300, digits=DIGITS, max_collisions=38))
    with mpmath.workdps(DIGITS):
        x, y, vx, vy, w = _mp_lists(scene.x, scene.v, scene.w)
        for q in (x, y, vx, vy):
            mean = sum(q) / 3
            q[:] = [a - mean for a in q]
        run = mv.run_isolated(x, y, vx, vy, w, FIG2, verify_gap=1e-300, deep_gap=1e-300, max_collisions=38,
                              number=mpmath.mpf)
    seq = ref.sequence
    assert run.status == "max_collisions" and len(run.pairs) == seq.shape[0] == 38
    assert [tuple(p) for p in run.pairs] == [(int(a), int(b)) for a, b in seq[:, 3:5]]
    ours, theirs = np.array(run.gaps[1:]), seq[:-1, tb.SEQUENCE_COLUMNS.index("next_gap")]
    assert theirs.min() < DD_GAP_LIMIT
    assert np.all(np.abs(ours - theirs) <= _gap_allowance(10.0 ** -DIGITS))
    times = seq[:, tb.SEQUENCE_COLUMNS.index("time")]
    assert np.allclose(run.times, times, rtol=1e-12, atol=0.0)


def _random_cluster(rng, n: int, spread: float = 2.5):
    """``n`` disks without overlaps, in a square of side ``spread`` * sqrt(n), random velocities and spins."""
    x = []
    while len(x) < n:
        p = rng.uniform(0.0, spread * math.sqrt(n), 2)
        if all(np.hypot(*(p - q)) > 2.2 for q in x):
            x.append(p)
    x = np.array(x)
    x -= x.mean(axis=0)
    v = rng.normal(0.0, 1.0, (n, 2))
    v -= v.mean(axis=0)
    v /= np.max(np.hypot(v[:, 0], v[:, 1]))
    # converging: every disk also moves towards the centre, so that the cluster collides before it disperses
    v -= x / np.max(np.abs(x))
    return x, v, rng.normal(0.0, 0.3, n)


@pytest.mark.parametrize("params", [CollisionParams(0.6, 0.3, 1.5), CollisionParams(0.5, 1.0, 1.5)],
                         ids=["rotating", "smooth"])
def test_dd_kernel_matches_the_mpmath_twin(rng, params):
    """A random 16-disk cluster: the compiled double-double kernel and the mpmath twin from the same initial
    condition make the same collisions, end the same way, with gaps within the double-double allowance."""
    x, v, w = _random_cluster(rng, 16)
    cluster = _cluster_of(x, v, w)
    start, _ = mv.cluster_start(cluster, DIGITS)
    dd = mv.run_isolated_dd(*[a.copy() for a in start], params, verify_gap=1e-300, deep_gap=1e-300,
                            max_collisions=400)
    with mpmath.workdps(DIGITS):
        mp = mv.run_isolated(*mv._mpf_start(start), params, verify_gap=1e-300, deep_gap=1e-300,
                             max_collisions=400, number=mpmath.mpf)
    assert len(dd.pairs) > 15  # the cluster did collide
    assert dd.status == mp.status and dd.pairs == [tuple(p) for p in mp.pairs]
    assert dd.max_speed == pytest.approx(mp.max_speed, rel=1e-12)
    assert dd.resolved_time == pytest.approx(mp.resolved_time, rel=1e-12, nan_ok=True)
    allowance = _gap_allowance(2.0 ** -104) * len(dd.pairs)
    assert np.all(np.abs(np.array(dd.gaps) - np.array(mp.gaps)) <= allowance)


def _momenta(x, y, vx, vy, w, inertia):
    """Linear momentum and angular momentum about the origin (orbital + I * spin), unit masses and radii."""
    px = sum(vx)
    py = sum(vy)
    lz = sum(a * d - b * c for a, b, c, d in zip(x, y, vx, vy)) + inertia * sum(w)
    return px, py, lz


def test_isolated_run_conserves_momentum_and_angular_momentum(rng):
    """The rule conserves momentum and, rough disks included, the angular momentum of the pair about any point:
    an inelastic rotating cluster keeps both to the working precision (41 digits)."""
    params = CollisionParams(0.5, -0.4, 0.5)
    x, v, w = _random_cluster(rng, 16)
    with mpmath.workdps(DIGITS):
        state = _mp_lists(x, v, w)
        before = _momenta(*state, mpmath.mpf(params.I))
        run = mv.run_isolated(*state, params, verify_gap=1e-300, deep_gap=1e-300, max_collisions=300,
                              number=mpmath.mpf)
        after = _momenta(run.x, run.y, run.vx, run.vy, run.w, mpmath.mpf(params.I))
        assert len(run.pairs) > 15
        for a, b in zip(before, after):
            assert abs(a - b) <= mpmath.mpf(10) ** (6 - DIGITS)


@pytest.mark.parametrize("eta", [1.0, -1.0])
def test_elastic_cluster_keeps_its_energy(rng, eta):
    """r = 1 with eta = +-1 conserves energy exactly (DESIGN.md section 2): the double-double kernel keeps it to
    its round-off over the run."""
    params = CollisionParams(1.0, eta, 1.5)
    x, v, w = _random_cluster(rng, 16)
    start, _ = mv.cluster_start(_cluster_of(x, v, w), DIGITS)
    energy = lambda s: float(np.sum((s[2] + s[3]) ** 2) / 2.0 + params.I * np.sum((s[4] + s[5]) ** 2) / 2.0)  # noqa
    arrays = [a.copy() for a in start]
    e0 = energy(arrays)
    run = mv.run_isolated_dd(*arrays, params, verify_gap=1e-300, deep_gap=1e-300, max_collisions=300)
    assert len(run.pairs) > 15
    assert abs(energy(arrays) - e0) <= 1e-14 * e0  # the float64 rounding of the sum, not of the run


@pytest.mark.parametrize("gap, sign, pending", [(5e-10, -1.0, True), (5e-10, 1.0, False), (2e-9, -1.0, False)])
def test_deep_pending_kernel_and_twin(gap, sign, pending):
    """A pair closer than RESOLVED_GAP on a colliding course is a pending deep collision; receding, or farther
    than the floor, it is not: the kernel and its numpy twin agree."""
    from collapsecli.kernels import cluster_dd as kcl
    x = np.array([[0.0, 0.0], [2.0 + gap, 0.0], [10.0, 0.0]])
    v = np.array([[0.0, 0.0], [sign * 0.1, 0.01], [0.0, 0.0]])
    zero = np.zeros_like(x)
    assert kcl.deep_pending(x, zero, v, zero, mv.RESOLVED_GAP) is pending
    assert mv.deep_pending(x[:, 0], x[:, 1], v[:, 0], v[:, 1]) is pending


REMAINDER_RTOL = 0.05


def test_accumulation_time_of_a_geometric_tail():
    """Collision times t_k = t_1 (1 - q^k) / (1 - q) of a cascade with gaps shrinking by a constant factor per
    collision accumulate at t_1 / (1 - q) (closed form). The estimate of what is left after the last passage c,
    t_1 q^(c+1) / (1 - q), is exact when the two halves hold equal numbers of collisions; here they differ by one
    (0.7 decades per collision), which costs O(q^4) ~ 3% of that remainder: REMAINDER_RTOL = 5%."""
    q, t1, ratio = 0.4, 1e-3, 0.2  # time and gap ratios per collision
    gaps = [1e-8 * ratio ** k for k in range(40)]
    times = [t1 * (1.0 - q ** (k + 1)) / (1.0 - q) for k in range(40)]
    watch = mv.DepthWatch(1e-20, 1e-30)
    for k, g in enumerate(gaps):
        if watch.feed(g, k) == "settled":
            break
    run = mv.IsolatedRun("settled", gaps[:k + 1], [], times[:k + 1], times[k], [], [], [], [], [], 0.0,
                         settle_keys=watch.keys)
    c = watch.keys[2]
    remainder = t1 * q ** (c + 1) / (1.0 - q)
    assert watch.keys[1] - watch.keys[0] != c - watch.keys[1]  # the unequal case
    assert mv.accumulation_time(run) - times[c] == pytest.approx(remainder, rel=REMAINDER_RTOL)
    assert mv.horizon_time(run, "real") == mv.accumulation_time(run)


def test_settled_rate_needs_both_halves_to_agree():
    """Collisions per decade: 3 and 3 in the two halves is settled, 3 then 9 (a stall) is not."""
    steady = {m: 3 * m // 2 for m in range(40)}
    assert mv.settled_rate(steady, 30) == pytest.approx(1.5)
    stalling = {m: (3 * m if m <= 27 else 81 + 9 * (m - 27)) for m in range(40)}
    assert mv.settled_rate(stalling, 30) is None


# ------------------------------------------------------------------------------------------ built scenes --
BOX = 40.0


def _embed(x3, v3, gas: int, rng, clear: float = 10.0) -> mb.ManyBodyState:
    """The three disks ``x3, v3`` at the box centre (shifted by an exact float) and ``gas`` disks at least
    ``clear`` R from all of them (random positions, speeds ~0.3)."""
    centre = np.array([BOX / 2, BOX / 2])
    pos = [p + centre for p in x3]
    vel = list(v3)
    while len(pos) < 3 + gas:
        p = rng.uniform(1.5, BOX - 1.5, 2)
        if all(np.hypot(*(p - q)) > 2.5 for q in pos) and np.min(np.hypot(*(np.array(pos[:3]) - p).T)) > clear:
            pos.append(p)
            vel.append(rng.normal(0.0, 0.3, 2))
    pos, vel = np.array(pos), np.array(vel)
    return mb.ManyBodyState(x=pos[:, 0], y=pos[:, 1], vx=vel[:, 0], vy=vel[:, 1], omega=np.zeros(len(pos)),
                            box=BOX, time=0.0)


def _settings(**kw) -> mb.RunSettings:
    return mb.RunSettings(max_collisions=20_000, **kw)


def _first_verified(res) -> mv.ClusterVerification:
    """The verification of the run's first verified trigger: the stopping one (a verified collapse) or the first
    the run went on past."""
    return res.verifications[0][1] if res.verifications else res.verification


def test_eigenmode_collapse_in_a_gas_is_verified(rng):
    """(a) Fig. 2's eigenmode triple in a gas of 40 disks: the raw trigger is verified 'real' (the heuristic window,
    16 collisions below 1e-6, is too long for this fast cascade and calls it a false alarm); the isolated run
    repeated every recorded collision of the cluster up to the trigger."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3)
    res = mb.simulate(FIG2, _embed(scene.x, scene.v, 40, rng), _settings())
    v = res.verification
    assert res.status == "collapsed" and res.trigger["i"] < 3 and res.trigger["j"] < 3
    assert v.verdict == "real" and res.verified_verdict == "verified collapse", v.reason
    assert res.verdict == "verified collapse" and res.criterion_verdict == "false alarm"  # the headline: verified
    assert v.cascade_disks == 3 and v.disks == 43 and v.rungs == "box-dd"  # the whole box in double-double
    assert v.min_gap <= mv.DEFAULT_VERIFY_GAP and v.to_trigger > 0 and v.reproduced == v.to_trigger
    assert v.isolation_margin > 1.0
    assert v.per_decade == pytest.approx(-1.0 / math.log10(FIG2.r / 0.50253604), rel=0.1)  # r / lambda per coll.
    summary = res.summary()
    assert summary["verification"] == "real" and summary["verify_reproduced"] == v.reproduced


def test_unrelated_near_simultaneous_collisions_are_a_false_alarm():
    """(b) Two head-on pairs 20 R apart meet 3e-13 apart in time: the second one's gap right after the first
    collision is ~3e-13, below the criterion's 1e-12. Its two disks then separate: a false alarm at that depth."""
    delay = 3e-13
    x = np.array([[10.0, 10.0], [13.0, 10.0], [10.0, 30.0], [13.0 + delay, 30.0], [30.0, 20.0]])
    v = np.array([[0.5, 0.0], [-0.5, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.0, 0.0]])
    state = mb.ManyBodyState(x=x[:, 0], y=x[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(5), box=BOX, time=0.0)
    res = mb.simulate(CollisionParams(0.5, 1.0, 1.5), state, mb.RunSettings(max_collisions=40))
    v = _first_verified(res)
    first = res.false_alarms[0]
    assert res.status != "collapsed" and res.verdict == "no collapse" and not first["confirmed"]  # it went on
    assert {first["i"], first["j"]} == {2, 3} and first["gap"] < 1e-12 and first["verification"] == "false_alarm"
    assert v.verdict == "false_alarm" and v.cascade_disks == 2 and v.rungs == "box-dd", v.reason
    assert v.isolated and v.isolation_margin >= 1.0
    assert v.start_gap == pytest.approx(delay, rel=1e-2)  # 13 + 3e-13 is a float64 of ulp 1.8e-15
    # the lanes meet again through the periodic box (as near-simultaneously): deep collisions the whole box
    # follows before it calls the cascade resolved
    assert v.min_gap <= v.start_gap and v.collisions >= 0


def test_shallow_collapse_is_a_false_alarm_at_its_depth(rng):
    """(c) The triple at theta = 50 degrees shrinks past the float64 trigger and separates at ~2e-14: verified a
    false alarm, at the deepest gap the three-body twin finds on the same disks (50 digits, alone in space)."""
    scene = tb.eigenmode_scene(FIG2, SHALLOW_THETA, 1e-3)
    ref = tb.run_three_body(FIG2, scene, tb.RunSettings(gap_threshold=1e-40, digits=50, max_collisions=3000))
    gaps = ref.column("next_gap")
    deepest = float(np.nanmin(gaps))
    assert ref.status == "flew_apart" and 1e-16 < deepest < 1e-13
    res = mb.simulate(FIG2, _embed(scene.x, scene.v, 40, rng), _settings())
    v = _first_verified(res)
    assert res.verifications and v.verdict == "false_alarm", v.reason
    assert v.reproduced == v.to_trigger > 0 and v.isolated and v.isolation_margin >= 1.0
    # the same disks from a float64 state at ~1e-9 (position error ~1e-14 of a box of side 40 at the start, so
    # the deepest gap agrees to ~1e-14 / 1e-9 relative, amplified by the ~10 collisions in between)
    assert v.min_gap == pytest.approx(deepest, rel=1e-3)


#: The intruder scene (d): Fig. 2's disks at theta = 50 degrees from a gap of 1.2e-8 (just above EXTRACT_GAP) with
#: velocities scaled by 1e-5, so that they collapse in isolation (to 3e-26, measured) and reach the float64 trigger
#: at t = 0.01259, accumulating at t = 0.01271; the extraction is at t = 0.00880. An intruder moving at
#: INTRUDER_SPEED straight at disk 0 touches it at INTRUDER_ARRIVAL, after the trigger (the float64 run never sees
#: it) and before the accumulation point; at the extraction it is INTRUDER_SPEED * 0.00385 ~ 6 R away, outside
#: the first cluster's shell of NEIGHBOUR_GAP = 4 R. The box is large enough that it does not wrap.
INTRUDER_GAP0, INTRUDER_SCALE, INTRUDER_ARRIVAL, INTRUDER_SPEED = 1.2e-8, 1e-5, 0.01265, 1560.0
INTRUDER_BOX = 80.0


def _intruder_scene() -> mb.ManyBodyState:
    scene = tb.eigenmode_scene(FIG2, SHALLOW_THETA, INTRUDER_GAP0)
    centre = np.array([INTRUDER_BOX / 2, INTRUDER_BOX / 2])
    x = [p + centre for p in scene.x]
    v = [u * INTRUDER_SCALE for u in scene.v]
    x.append(centre - [0.0, 2.0 + INTRUDER_SPEED * INTRUDER_ARRIVAL])  # below disk 0, clear of disks 1 and 2
    v.append(np.array([0.0, INTRUDER_SPEED]))
    x.append(centre + [-25.0, 25.0])  # a far disk at rest, so that the oracle's box is not empty of others
    v.append(np.zeros(2))
    x, v = np.array(x), np.array(v)
    return mb.ManyBodyState(x=x[:, 0], y=x[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(len(x)), box=INTRUDER_BOX,
                            time=0.0)


def test_intruder_inside_the_horizon_is_admitted():
    """(d) An outside disk arrives after the trigger but before the accumulation point: the first cluster (the
    triple and its 2-diameter shell, one run: what the verification took before growth) says 'real' with a margin
    below 1, so it is not counted; the grown cluster admits the intruder, is isolated (margin >= 1) and gives the
    verdict of the whole 5-disk system continued in double-double (the oracle). The intruder does take part: it
    traps disk 0 against disk 2 in a new collapse (measured), so the deepest gap differs from the triple's."""
    state = _intruder_scene()
    res = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=20_000, verify=False, stop_on_false_alarm=True))
    assert res.status == "collapsed" and res.trigger["time"] < INTRUDER_ARRIVAL
    assert {res.trigger["i"], res.trigger["j"]} <= {0, 1, 2}
    source = mv.engine_copy(mb.Engine(state, FIG2, ring=res.settings.keep_events))
    first = mv.verify_trigger(source, res.events, res.trigger, FIG2, engine="cluster", max_rounds=1)
    oracle = mv.verify_trigger(source, res.events, res.trigger, FIG2, engine="cluster", neighbour_gap=math.inf)
    v = mv.verify_trigger(source, res.events, res.trigger, FIG2, engine="cluster")
    assert first.disks == 3 and first.isolated_verdict == "real" and not first.isolated
    assert first.isolation_margin < 1.0 and first.verdict == "undecided" and first.status == "not_isolated"
    assert oracle.disks == 5 and oracle.isolated and oracle.isolation_margin == math.inf
    assert v.isolated and v.isolation_margin >= 1.0 and v.admitted >= 1 and v.rounds >= 2, v.reason
    assert v.verdict == oracle.verdict == v.isolated_verdict, (v.reason, oracle.reason)
    assert v.collisions == oracle.collisions and v.min_gap == pytest.approx(oracle.min_gap, rel=1e-6, abs=0.0)
    assert abs(v.min_gap - first.min_gap) > 0.1 * first.min_gap
    # the whole box (the default) needs no isolation: it decides 'real' with the intruder in it, as the oracle
    box = mv.verify_trigger(source, res.events, res.trigger, FIG2)
    assert box.rungs == "box-dd" and box.verdict == oracle.verdict == "real", box.reason
    assert box.min_gap == pytest.approx(oracle.min_gap, rel=1e-3)


def test_a_collapse_isolation_cannot_decide_is_real_in_the_whole_box():
    """(d') The same collapse when the cluster may not grow past the cascade (max_disks = 3, as a dense cluster
    at the MAX_CLUSTER cap): the isolated cluster cannot be isolated ('undecided', 'not_isolated'); the whole box,
    which cuts nothing out, verifies it 'real' and the run stops there."""
    state = _intruder_scene()
    plain = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=20_000, verify=False, stop_on_false_alarm=True))
    source = mv.engine_copy(mb.Engine(state, FIG2, ring=plain.settings.keep_events))
    capped = mv.verify_trigger(source, plain.events, plain.trigger, FIG2, engine="cluster", max_disks=3)
    assert capped.verdict == "undecided" and capped.status == "not_isolated", capped.reason
    res = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=20_000))
    assert res.status == "collapsed" and res.verdict == "verified collapse"
    assert res.verification.rungs == "box-dd" and res.verification.isolation_margin == math.inf


def _two_pairs_state(delay: float = 3e-13) -> mb.ManyBodyState:
    x = np.array([[10.0, 10.0], [13.0, 10.0], [10.0, 30.0], [13.0 + delay, 30.0], [30.0, 20.0]])
    v = np.array([[0.5, 0.0], [-0.5, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.0, 0.0]])
    return mb.ManyBodyState(x=x[:, 0], y=x[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(5), box=BOX, time=0.0)


def test_a_verified_false_alarm_does_not_stop_the_run():
    """Scene (b)'s trigger, verified a false alarm, is recorded with the passed-over triggers and the run goes on
    past it (to its cap here); the criterion alone (--no-verify --stop-on-false-alarm) stops there. Elastic
    disks (r = 1), so that the gas does not cool to nothing; the two lanes then repeat the trigger every other
    collision, each one verified (every trigger is, up to MAX_VERIFICATIONS) and passed; the list keeps them all
    (fewer than PASSED_KEEP) and the counts agree."""
    params = CollisionParams(1.0, 1.0, 1.5)
    stopped = mb.simulate(params, _two_pairs_state(), mb.RunSettings(max_collisions=20, stop_on_false_alarm=True,
                                                                    verify=False))
    went_on = mb.simulate(params, _two_pairs_state(), mb.RunSettings(max_collisions=20))
    assert stopped.status == "collapsed" and stopped.verdict == "false alarm"
    first = went_on.false_alarms[0]
    assert first["collision"] == stopped.trigger["collision"] and first["verification"] == "false_alarm"
    assert went_on.status == "max_collisions" and went_on.collisions == 20 and went_on.trigger is None
    assert went_on.verdict == "no collapse"
    total = len(went_on.false_alarms)
    assert total > mv.PASSED_VERIFY_MAX  # more unconfirmed triggers than the TC runs verify: all verified here
    assert went_on.passed_counts == {"false_alarm": total}
    assert "spliced" in went_on.message and went_on.splices == total  # each went on from the whole box's state
    with pytest.raises(ParameterError):
        mb.RunSettings(stop_on_false_alarm=True)  # criterion only: needs verify=False


def test_passed_list_is_bounded(monkeypatch):
    """Past PASSED_KEEP the triggers are only counted: the list stops growing, the counts go on."""
    from collapsecli.core.many_body import driver
    monkeypatch.setattr(driver, "PASSED_KEEP", 2)
    res = mb.simulate(CollisionParams(1.0, 1.0, 1.5), _two_pairs_state(), mb.RunSettings(max_collisions=20))
    assert len(res.false_alarms) == 2 and res.passed_count > 2
    assert res.summary()["passed_over_triggers"] == res.passed_count


def test_no_verify_takes_no_snapshots_and_reports_off(rng):
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3)
    res = mb.simulate(FIG2, _embed(scene.x, scene.v, 10, rng), _settings(verify=False, stop_on_false_alarm=True))
    assert res.status == "collapsed" and res.verification is None
    assert res.summary()["verification"] == "off" and res.verified_verdict == "not verified"


@pytest.mark.parametrize("value", [0.0, 1e-12, 1e-3, -1e-20, 1e-300])
def test_verify_gap_out_of_range_is_refused(value):
    with pytest.raises(ParameterError) as exc:
        mb.RunSettings(verify_gap=value)
    assert "verify-gap" in str(exc.value)


def _cli(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    captured = capsys.readouterr()
    return exc.value.code, captured.out, captured.err


@pytest.mark.parametrize("argv, needle", [
    (["--verify-gap", "1e-12"], "--verify-gap"),
    (["--verify-gap", "0"], "--verify-gap"),
    (["--verify-gap", "nan"], "--verify-gap"),
    (["--no-verify", "--verify-gap", "1e-20"], "--verify-gap"),
])
def test_cli_refuses_bad_verification_options(tmp_path, capsys, argv, needle):
    out = tmp_path / "o"
    code, _, err = _cli(["many-body", "--n", "64", "--max-cpp", "5", "--out", str(out), *argv], capsys)
    lines = [line for line in err.strip().splitlines() if line]
    assert code == 2 and len(lines) == 1 and needle in lines[0], err
    assert not out.exists()


def test_cli_summary_has_the_verification(tmp_path, capsys):
    code, stdout, err = _cli(["many-body", "--n", "64", "--r", "0.6", "--eta", "0.3", "--max-cpp", "20",
                              "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["verification"] in ("none", "real", "false_alarm", "undecided")
    assert summary["verify_gap"] == mv.DEFAULT_VERIFY_GAP
    code, stdout, err = _cli(["many-body", "--n", "64", "--r", "0.6", "--eta", "0.3", "--max-cpp", "20",
                              "--no-verify", "--format", "json"], capsys)
    assert code == 0 and json.loads(stdout)["verification"] == "off", err


def test_unconfirmed_trigger_verified_real_stops_the_run(rng):
    """The heuristic does not confirm (a)'s trigger; the verification does verify it (one of the first
    PASSED_VERIFY_MAX unconfirmed ones), finds the collapse the heuristic missed, and the run stops there; without
    the verification the run passes it over."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3)
    state = _embed(scene.x, scene.v, 40, rng)
    res = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=20_000))
    assert res.status == "collapsed" and not res.confirmation.confirmed and res.verification.verdict == "real"
    plain = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=2_000, verify=False))
    assert plain.false_alarms and plain.false_alarms[0]["collision"] == res.trigger["collision"]


#: A 64-disk scene at (r, eta) = (0.4, 0.3) whose first trigger is a confirmed, verified collapse (collision 1169,
#: no trigger passed over before it), found by running seeds 0-9; seed 0 passes over a false alarm at 847 first.
COLLAPSE_SEED = 2


@pytest.mark.jit  # 23,000 many-body collisions: minutes without the JIT
def test_tc_would_be_collapse_is_verified_under_the_plain_rule():
    """test_tc's collapse scene with t_c = 1e-8 (TC acts only after the trigger): the would-be collapse is verified
    from the TC run's own float64 re-run, under the plain rule - the same verdict as the plain run's trigger."""
    params = CollisionParams(0.4, 0.3, 1.5)
    state = mb.initial_state(64, 0.22, seed=COLLAPSE_SEED, inertia=1.5)
    plain = mb.simulate(params, state, mb.RunSettings(max_collisions=20000))
    res = mb.simulate(params, state, mb.RunSettings(max_collisions=3000, tc=1e-8, keep_events=3000))
    # The plain run may pass over (and splice) false alarms before it stops; up to its first trigger both runs are
    # the same trajectory, so the first would-be collapse is that trigger, with the same verdict.
    first = plain.false_alarms[0] if plain.false_alarms else {**plain.trigger,
                                                              "verification": plain.verification.verdict}
    assert res.would_be and res.would_be[0]["collision"] == first["collision"]
    assert res.would_be[0]["verification"] == first["verification"]
    assert sum("verification" in w for w in res.would_be) == min(len(res.would_be), mv.TC_VERIFY_MAX)
    summary = res.summary()
    assert summary["tc_would_be_verified"] == min(len(res.would_be), mv.TC_VERIFY_MAX)


def test_verdict_does_not_depend_on_the_snapshot():
    """The float64 re-run replays the run exactly (its own criterion; budget cuts do not matter), so the verdict
    and every number of it are the same from the run's kept engine copy and from the initial state."""
    params = CollisionParams(0.4, 0.3, 1.5)
    state = mb.initial_state(64, 0.22, seed=COLLAPSE_SEED, inertia=1.5)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions=20000, chunk_collisions=333))
    again = mv.verify_trigger(mv.engine_copy(mb.Engine(state, params, ring=res.settings.keep_events)),
                              res.events, res.trigger, params)
    timing = ("seconds", "rerun_collisions")
    assert {k: v for k, v in again.as_dict().items() if k not in timing} == \
        {k: v for k, v in res.verification.as_dict().items() if k not in timing}
    assert again.verdict == "real" and again.reproduced == again.to_trigger > 0
    assert again.isolated and again.isolation_margin >= 1.0 and again.isolated_verdict == again.verdict


def test_snapshot_keeper_keeps_the_older_copy_and_one_above_the_memory_bound():
    """Copies are taken at multiples of the interval in collisions (not wall time), the older one is the source,
    and above the memory bound only one is kept."""
    state = mb.initial_state(64, 0.22, seed=0, rotating=False)
    engine = mb.Engine(state, CollisionParams(0.5, 1.0, 1.5))
    keeper = mv.SnapshotKeeper(64, interval=10)
    keeper.offer(engine)
    first = keeper.source()
    assert keeper.next_due == 10
    engine.run_chunk(7, 10 ** 6, 1e-12)
    keeper.offer(engine)  # 7 < 10: not due
    assert len(keeper.copies) == 1
    engine.run_chunk(3, 10 ** 6, 1e-12)
    keeper.offer(engine)
    assert len(keeper.copies) == 2 and keeper.source() is first and keeper.next_due == 20
    assert int(first.arrays["counters"][0]) == 0 and keeper.copies[1].arrays["counters"].sum() > 0
    assert mv.snapshot_interval(64) == mv.MIN_SNAPSHOT_INTERVAL
    assert mv.snapshot_interval(10 ** 6) == int(mv.SNAPSHOT_PER_DISK * 10 ** 6 / 2)
    big = mv.SnapshotKeeper(mv.TWO_COPIES_MAX_N + 1, interval=1)
    big.offer(engine)
    engine.run_chunk(1, 10 ** 6, 1e-12)
    big.offer(engine)
    assert len(big.copies) == 1


# ------------------------------------------------------------------------- budgets of work, not of time --
def _hog():
    """A busy-loop process beside the test (one core of load)."""
    import subprocess
    import sys
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def test_verdict_does_not_depend_on_the_load(rng):
    """The same run, once alone and once beside a CPU hog: the same verdict, collisions and depth (the caps count
    work and the engine copies sit at fixed collision counts, so nothing depends on the wall time)."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3)
    state = _embed(scene.x, scene.v, 40, rng)
    settings = mb.RunSettings(max_collisions=20_000, chunk_collisions=97)
    alone = mb.simulate(FIG2, state, settings)
    hog = _hog()
    try:
        loaded = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=20_000))  # chunks sized by wall time
    finally:
        hog.kill()
        hog.wait()
    assert alone.verification is not None and alone.verification.verdict == "real"
    timing = ("seconds",)
    a, b = alone.verification.as_dict(), loaded.verification.as_dict()
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
    assert (alone.verdict, alone.collisions) == (loaded.verdict, loaded.collisions)


def test_work_cap_decides_undecided_never_the_clock(rng):
    """A work cap too small for the cascade leaves it undecided and says which cap; the same cap gives the same
    record twice."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3)
    state = _embed(scene.x, scene.v, 40, rng)
    res = mb.simulate(FIG2, state, _settings())
    source = mv.engine_copy(mb.Engine(state, FIG2, ring=res.settings.keep_events))
    small = [mv.verify_trigger(source, res.events, res.trigger, FIG2, engine="cluster", max_work=30)
             for _ in range(2)]
    assert small[0].verdict == "undecided" and small[0].status == "max_collisions"
    assert "work cap" in small[0].reason and small[0].work <= 30
    assert {k: v for k, v in small[0].as_dict().items() if k != "seconds"} == \
        {k: v for k, v in small[1].as_dict().items() if k != "seconds"}
    box = mv.verify_trigger(source, res.events, res.trigger, FIG2, max_box_collisions=5)
    assert box.verdict == "undecided" and box.status == "max_collisions" and box.collisions == 5
    assert "work cap of 5 collisions of the box" in box.reason


def test_a_passed_deadline_stops_the_verification_not_the_verdict():
    """--max-wall bounds the verification too: a run whose wall-time cap passes while a trigger is verified ends
    'wall_time' with that trigger undecided (not verified either way), and verify_trigger past its deadline raises
    VerificationStopped."""
    params = CollisionParams(0.5, 1.0, 1.5)
    res = mb.simulate(params, _two_pairs_state(), mb.RunSettings(max_collisions=20, max_wall_time=1e-9))
    assert res.status == "wall_time" and res.verification is None and "while verifying" in res.message
    assert res.verdict == "undecided"
    ref = mb.simulate(params, _two_pairs_state(), mb.RunSettings(max_collisions=20, stop_on_false_alarm=True,
                                                                 verify=False))
    source = mv.engine_copy(mb.Engine(_two_pairs_state(), params, ring=ref.settings.keep_events))
    with pytest.raises(mv.VerificationStopped):
        mv.verify_trigger(source, ref.events, ref.trigger, params, deadline=0.0)


# ------------------------------------------------------------------- every allowed --verify-gap works (26/2) --
def test_verify_gap_below_the_double_double_floor_climbs_to_mpmath(tmp_path, capsys):
    """--verify-gap 1e-30 (below DD_GAP_LIMIT = 1e-28) crashed with an AttributeError: the growth rounds ran no
    engine. Now double-double goes to its floor and the climb to mpmath decides: the seed-0 collapse at r = 0.4
    (test_tc) is verified real at 1e-30, in double-double then mpmath at verify_digits(1e-30)."""
    code, stdout, err = _cli(["many-body", "--n", "64", "--r", "0.4", "--eta", "0.3", "--seed", "0",
                              "--max-collisions", "20000", "--verify-gap", "1e-30", "--format", "json"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["verdict"] == "verified collapse" and summary["verification"] == "real", summary["message"]
    assert summary["verify_rungs"] == f"dd+{mv.verify_digits(1e-30)}" and summary["verify_min_gap"] <= 1e-30


def test_deepest_allowed_verify_gap_works():
    """MIN_VERIFY_GAP = 1e-250, the deepest the help allows, on Fig. 2's triple alone (the cheapest collapse):
    verified real in mpmath at verify_digits(1e-250) digits."""
    scene = tb.eigenmode_scene(FIG2, FIG2_THETA, 1e-3).centre_of_mass()
    cluster = _cluster_of(scene.x, scene.v, scene.w)
    v = mv.verify_cluster(cluster, FIG2, verify_gap=mv.MIN_VERIFY_GAP)
    assert v.verdict == "real" and v.min_gap <= mv.MIN_VERIFY_GAP, v.reason
    assert v.rungs == f"dd+{mv.verify_digits(mv.MIN_VERIFY_GAP)}"


# ------------------------------------------------------------------------------------------------ the splice --
@pytest.mark.parametrize("eta", [1.0, -1.0], ids=["smooth", "perfectly-rough"])
def test_the_spliced_continuation_conserves_energy_at_r_1(eta):
    """Elastic disks (r = 1, eta = +-1 conserve energy exactly): scene (b)'s lanes trip the criterion again and
    again; each trigger verified a false alarm by the whole box is spliced (the run goes on from the double-double
    state rounded to float64), and the energy at the end equals the start's to round-off: ~1 float64 rounding
    (2^-53) of each velocity per collision and per splice, over all of them, times a factor 10 for the sums."""
    params = CollisionParams(1.0, eta, 1.5)
    state = _two_pairs_state()
    if eta < 1.0:
        state = mb.ManyBodyState(x=state.x, y=state.y, vx=state.vx, vy=state.vy, omega=np.array([0.3, -0.1, 0.2,
                                 0.05, 0.0]), box=state.box, time=0.0)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions=30))
    assert res.splices >= 2 and "spliced" in res.message
    energy = lambda s: 0.5 * float(np.sum(s.vx ** 2 + s.vy ** 2) + params.I * np.sum(s.omega ** 2))  # noqa: E731
    steps = res.collisions + res.splices
    assert abs(energy(res.state) - energy(state)) <= 10.0 * steps * 2.0 ** -53 * energy(state)
    mb.check_state(res.state)  # no overlap after the splices
