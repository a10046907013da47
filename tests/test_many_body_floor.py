"""The floor rule of the whole-box verification (collapsecli.core.many_body.whole_box, issue 22): deep transients in a
gas are false alarms, a cascade that goes on to the double-double floor is real, one that turns round deeper than
--verify-gap is decided by the climb to mpmath when asked (--verify-gap below the floor); round-off overlaps of the input;
every trigger verified, a trigger past the verification cap makes the run undecided.

References: the three-body mpmath twin (80 digits) of the same triple alone in space: at theta = 55 degrees it
separates at a deepest gap of 9.8e-20, at 58 at 2.1e-25 (just above --verify-gap 1e-25), at 60 at 3.4e-33 (below
the double-double floor 1e-28); at 64 degrees and above it collapses (measured: tb.run_three_body at 80 digits,
theta = 52..70).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli.core import many_body as mb
from collapsecli.core import three_body as tb
from collapsecli.core.many_body import verify as mv
from collapsecli.core.many_body import whole_box
from collapsecli.core.params import CollisionParams
from collapsecli.core.precision import DD_GAP_LIMIT
from test_many_body_verify import _embed as embed_in_gas

FIG2 = CollisionParams(0.1, 0.05, 1.5)
BOX = 40.0  # the side of the two-lane box below


def _embed(theta: float, gas: int, seed: int = 5) -> mb.ManyBodyState:
    """Fig. 2's eigenmode triple at ``theta`` (from a gap of 1e-3) in a gas of ``gas`` disks at least 10 R away
    (test_many_body_verify's scene builder)."""
    scene = tb.eigenmode_scene(FIG2, theta, 1e-3)
    return embed_in_gas(scene.x, scene.v, gas, np.random.default_rng(seed))


def _first(res) -> mv.ClusterVerification:
    return res.verifications[0][1] if res.verifications else res.verification


# ------------------------------------------------------------------------------------------ the depth test --
def test_floor_rate_is_the_settling_test_made_one_sided():
    """Steady (equal halves) and accelerating (fewer collisions per decade) descents are not stalling; a
    descent that needs more and more collisions per decade is."""
    def watch(passages):
        w = mv.DepthWatch(1e-25, 1e-28)
        w.passages = dict(passages)
        return w
    steady = {m: 5 * m for m in range(29)}
    accelerating = {m: (8 * m if m <= 25 else 200 + 3 * (m - 25)) for m in range(29)}
    stalling = {m: (5 * m if m <= 25 else 125 + 20 * (m - 25)) for m in range(29)}
    assert watch(steady).floor_rate() == pytest.approx(5.0)
    assert watch(accelerating).floor_rate() is not None
    assert watch(stalling).floor_rate() is None
    assert mv.DepthWatch(1e-25, 1e-28).floor_rate() is None  # nothing fed


# --------------------------------------------------------------------------------------------- built scenes --
@pytest.mark.parametrize("theta, deepest", [(55.0, 9.79e-20), (58.0, 2.08e-25)], ids=["1e-19", "2e-25"])
def test_a_deep_transient_in_a_gas_is_a_false_alarm(theta, deepest):
    """A triple in a gas of 40 disks that follows the cascade far below the float64 trigger (to 1e-19, and to
    2e-25, just above --verify-gap) and then separates: the whole box calls it a false alarm at the deepest gap
    the 80-digit three-body twin finds (the same disks from a float64 state at ~1e-9: the position error ~1e-14
    of a box of side 40, relative 1e-5 of that gap, amplified by the ~20-30 collisions in between), splices,
    and the run goes on past it (at r = 0.1 the gas later collapses elsewhere: a later trigger stops it)."""
    res = mb.simulate(FIG2, _embed(theta, 40), mb.RunSettings(max_collisions=3000))
    v = _first(res)
    first = res.false_alarms[0]
    assert {first["i"], first["j"]} <= {0, 1, 2} and first["verification"] == "false_alarm"
    assert v.verdict == "false_alarm" and v.rungs == "box-dd", v.reason
    assert res.splices >= 1 and (res.trigger is None or res.trigger["collision"] > first["collision"])
    assert v.min_gap == pytest.approx(deepest, rel=1e-2)


def test_a_cascade_that_goes_on_to_the_floor_is_real(monkeypatch):
    """Fig. 2's eigenmode collapse (theta = 84.8) in a gas, with the settling test switched off (as for a cascade
    whose rate never settles, e.g. one that draws in more disks): the whole box follows it to DD_GAP_LIMIT,
    where its descent is steady (collisions per decade not growing): real by the floor rule, status 'floor'."""
    class NeverSettles(mv.DepthWatch):
        def feed(self, gap, index):
            verdict = super().feed(gap, index)
            return None if verdict == "settled" else verdict

    from collapsecli.core.many_body.verify import trigger
    monkeypatch.setattr(trigger, "DepthWatch", NeverSettles)
    res = mb.simulate(FIG2, _embed(84.8, 40), mb.RunSettings(max_collisions=3000))
    v = res.verification
    assert res.verdict == "verified collapse" and v.status == "floor" and v.rungs == "box-dd", v.reason
    assert v.min_gap < DD_GAP_LIMIT and "without stalling" in v.reason


def test_a_transient_deeper_than_the_verify_gap_is_real_unless_asked_deeper():
    """theta = 60, near the edge of collapse: alone and exact the triple turns round at 3.4e-33; taken from the
    float64 run at ~1e-9 (relative position error ~1e-5 of that gap, which this close to the edge moves the
    turning point by decades) the whole box follows it to 1.4e-26 before it opens (measured). With the default
    --verify-gap (1e-25) the box sees a settled geometric tail at 1e-25 first: real - a verdict is relative to
    the depth asked for, and a transient deeper than it is a collapse to every depth the run checks. Asked for
    --verify-gap 1e-40 the same trajectory is followed on: a false alarm below 1e-25."""
    state = _embed(60.0, 40)
    res = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=3000))
    assert res.verification is not None and res.verification.verdict == "real", _first(res).reason
    assert res.verification.status == "settled" and res.verification.rungs == "box-dd"
    deep = mb.simulate(FIG2, state, mb.RunSettings(max_collisions=3000, verify_gap=1e-40))
    v = _first(deep)
    assert v.verdict == "false_alarm" and v.rungs == "box-dd", v.reason
    assert v.min_gap < mv.DEFAULT_VERIFY_GAP and deep.false_alarms[0]["collision"] == res.trigger["collision"]


def test_round_off_overlaps_of_the_input_are_moved_apart():
    """Two disks touching with an overlap of 3e-15 (float64 round-off of a collapsed cluster, or of a state
    spliced while disks elsewhere touch): the whole box moves them apart to a gap equal to the overlap and
    follows them (their contact within double-double round-off), instead of stopping with lost precision."""
    x = np.array([[10.0, 10.0], [12.0 - 3e-15, 10.0], [25.0, 25.0]])
    v = np.array([[0.1, 0.0], [-0.1, 0.0], [0.0, 0.2]])
    state = mb.ManyBodyState(x=x[:, 0], y=x[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(3), box=BOX, time=0.0)
    box = whole_box._Box(state, 0, FIG2)
    assert box.separated == 1
    d = (box.x[1, 0] - box.x[0, 0]) + (box.x_lo[1, 0] - box.x_lo[0, 0])
    assert d - 2.0 == pytest.approx(3e-15, rel=0.1)
    events = whole_box.box_collisions(state, FIG2, 1)
    assert events and {events[0][1], events[0][2]} == {0, 1} and events[0][0] < 1e-12


# ------------------------------------------------------------------------------------ the verification cap --
def test_a_trigger_past_the_verification_cap_leaves_the_run_undecided(monkeypatch):
    """Elastic lanes trip the criterion again and again; with a cap of 2 verifications per run the later triggers
    are 'unverified', and since an unverified trigger may have been a collapse the run's verdict is 'undecided'
    (not 'no collapse')."""
    from collapsecli.core.many_body import driver
    monkeypatch.setattr(driver, "MAX_VERIFICATIONS", 2)
    xy = np.array([[10.0, 10.0], [13.0, 10.0], [10.0, 30.0], [13.0 + 3e-13, 30.0], [30.0, 20.0]])
    v = np.array([[0.5, 0.0], [-0.5, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.0, 0.0]])
    state = mb.ManyBodyState(x=xy[:, 0], y=xy[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(5), box=BOX, time=0.0)
    res = mb.simulate(CollisionParams(1.0, 1.0, 1.5), state, mb.RunSettings(max_collisions=20))
    assert res.passed_counts.get("false_alarm") == 2 and res.passed_counts.get("unverified", 0) >= 1
    assert res.verdict == "undecided" and res.status == "max_collisions"


# ---------------------------------------------------------------------------------------- the mean free time --
def test_mean_free_time_is_the_inverse_enskog_frequency():
    """At nu and T_tr = sum |v|^2 / (2N): 1 / (2 n sigma g(2) sqrt(pi T)), n = N / L^2, sigma = 2."""
    state = mb.initial_state(256, 0.22, seed=3)
    t = float(np.mean(state.vx ** 2 + state.vy ** 2)) / 2.0
    g2 = (1.0 - 7.0 * 0.22 / 16.0) / (1.0 - 0.22) ** 2
    expected = 1.0 / (2.0 * (256 / state.box ** 2) * 2.0 * g2 * math.sqrt(math.pi * t))
    assert whole_box.mean_free_time(state) == pytest.approx(expected, rel=1e-9)


def test_the_splice_hands_float64_no_overlap():
    """A double-double state rounded to float64 can make touching disks overlap by round-off; float64 would collide
    them at once (a trigger at a negative gap) and verify the same state again. The splice state moves such a pair
    apart to a gap of a few ulps of the box side, and leaves every other disk as it was."""
    x = np.array([[10.0, 10.0], [12.0 - 3e-15, 10.0], [25.0, 25.0]])
    v = np.array([[0.1, 0.0], [-0.1, 0.0], [0.0, 0.2]])
    state = mb.ManyBodyState(x=x[:, 0], y=x[:, 1], vx=v[:, 0], vy=v[:, 1], omega=np.zeros(3), box=BOX, time=0.0)
    fixed = whole_box.without_overlaps(state)
    gap = math.hypot(fixed.x[1] - fixed.x[0], fixed.y[1] - fixed.y[0]) - 2.0
    assert 0.0 <= gap <= 4 * whole_box.SPLICE_CLEARANCE * np.spacing(BOX) + 3e-15
    assert (fixed.x[2], fixed.y[2]) == (25.0, 25.0) and np.array_equal(fixed.vx, state.vx)
    mb.check_state(fixed)
