"""Verification of candidate collapses on the precision ladder (issue 13, item 4).

References: the compiled functions against their plain twins (same operations, float64); the double-double rung
against an mpmath rung of the same rule (mpmath is the oracle of every dd verdict); the linear map's prediction
against states built from its own eigenvectors (closed form); and the facts the issue measured at
(r, eta) = (0.05, 0.5), seed 21: deep transients at angles where the dominant eigenvalue is negative and nearly ties
the positive one in modulus.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli.core import monte_carlo as mc
from collapsecli.core.linear_recursion import analyse, recursion_matrix, recursion_matrix_generic
from collapsecli.core.monte_carlo import verify as cv
from collapsecli.core.params import CollisionParams
from collapsecli.core.trials import TrialRecipe
from collapsecli.kernels import verify as kv

PAPER = CollisionParams(0.1, 0.05, 1.5)
# The trials and seeds below were picked on the stream of collapse <= 0.2.0 (disks2d/1), which stays replayable.


def _chunk(params, seed, n_trials, verify=cv.VerifyPlan(), capacity=None):
    spec = mc.ChunkSpec(params=params, recipe=TrialRecipe(stream=mc.STREAM_V1), seed=seed, chunk=0, chunk_size=n_trials,
                        n_trials=n_trials, capacity=capacity, verify=verify)
    return mc.run_chunk(spec)


# --- the compiled pieces against their twins ----------------------------------------------------------------------

@pytest.mark.parametrize("params, theta", [(PAPER, 84.8), (CollisionParams(0.05, 1.0), 30.0),
                                           (CollisionParams(0.7, -0.5, 0.4), 5.0)])
def test_the_compiled_recursion_matrix_is_the_papers(params, theta):
    m = np.empty((4, 4))
    kv.recursion_matrix(params.r, params.eta, params.I, math.cos(math.radians(theta)), m)
    assert np.array_equal(m, recursion_matrix(params, theta))
    c = math.cos(math.radians(theta))
    assert np.array_equal(m, np.array(recursion_matrix_generic(params.r, params.eta, params.I, c), dtype=float))


def test_tail_state_reads_the_relative_contact_velocities():
    """A built state: central disk 2 at the origin, collider 0 along +x, spectator 1 at 60 degrees; the velocities
    give (V^c, U^c, V^s, U^s) by hand: u = v_k - v_c - (w_c + w_k) t_k projected on the normals."""
    dx = np.array([[2.0, 0.0], [2.0 * math.cos(math.radians(60)), 2.0 * math.sin(math.radians(60))], [0.0, 0.0]])
    dv = np.array([[-1.0, 0.5], [0.25, -0.75], [0.0, 0.0]])
    w = np.array([0.1, 0.2, 0.3])
    s, theta = cv.tail_state(dx, dv, w, last_pair=0, next_pair=1)
    nc, ns = np.array([1.0, 0.0]), dx[1] / 2.0
    uc = dv[0] - (0.3 + 0.1) * np.array([-nc[1], nc[0]])
    us = dv[1] - (0.3 + 0.2) * np.array([-ns[1], ns[0]])
    assert s == pytest.approx([uc @ nc, uc @ ns, us @ ns, us @ nc], abs=1e-15)
    assert theta == pytest.approx(120.0, abs=1e-12)  # -nc . ns = -cos 60: theta between -n^c and n^s
    # the compiled version with zero low words, absolute positions shifted by the central disk's
    x = dx + np.array([0.3, -0.2])
    v = dv + np.array([0.05, 0.01])
    out = np.empty(4)
    got = kv.tail_state_dd(x, np.zeros((3, 2)), v, np.zeros((3, 2)), w, np.zeros(3), 0, 1, out)
    assert out == pytest.approx(s, abs=1e-15) and got == pytest.approx(theta, abs=1e-12)


def test_residual_and_prediction_match_their_twins():
    rng = np.random.default_rng(3)
    for params, theta in [(PAPER, 84.8), (CollisionParams(0.05, 0.5), 32.5), (CollisionParams(0.05, 1.0), 40.0)]:
        block, picked = cv.recursion_block(params, theta)
        size = block.shape[0]
        s_a = rng.normal(size=size)
        s_a[0] = -abs(s_a[0])
        s_b = np.linalg.matrix_power(block, 5) @ s_a * (1 + 1e-3 * rng.normal(size=size))
        assert kv.settling_residual(block, size, 5, s_a, s_b) == pytest.approx(cv.settling_residual(block, 5, s_a,
                                                                                                    s_b), rel=1e-12)
        rho = float(sorted(np.abs(np.linalg.eigvals(block)))[-2] / max(np.abs(np.linalg.eigvals(block))))
        assert kv.predict_approach(block, size, s_b, rho, 5000) == pytest.approx(
            cv.predict_approach(block, s_b, rho, 5000), rel=1e-9)


# --- the linear prediction on built states --------------------------------------------------------------------------

def test_the_collapsing_eigenmode_approaches_for_ever_and_a_mix_dominated_by_a_negative_mode_separates():
    params, theta = PAPER, 84.8
    theory = analyse(params, theta)
    assert theory.collapse_possible
    block, _ = cv.recursion_block(params, theta)
    mode = theory.eigenvector * (-1 if theory.eigenvector[0] > 0 else 1)  # V^c < 0: approaching
    k, margin = cv.predict_approach(block, mode, 0.5)
    assert k == -1 and margin == pytest.approx(abs(mode[0]) / np.linalg.norm(mode), rel=1e-9)
    assert cv.predict_by_modes(block, mode)[0] == -1
    # add the negative eigenvalue's mode (lambda = -0.2) with ten times the weight: V^c changes sign at once
    values, vectors = np.linalg.eig(block)
    negative = vectors[:, np.argmin(np.where(np.isreal(values), values.real, np.inf))].real
    mixed = mode + 10 * negative * np.sign(negative[0])
    assert cv.predict_approach(block, mixed, 0.5)[0] >= 0 and cv.predict_by_modes(block, mixed)[0] >= 0


# --- the rule on real candidates ----------------------------------------------------------------------------------

@pytest.mark.jit
def test_mpmath_rung_gives_the_double_double_verdicts():
    """The oracle: the same candidates measured in mpmath at 40 digits to the same depth give the same verdict, the
    same frozen angle (1e-9 degrees: the float64 initial condition is the same, the arithmetic differs below 1e-30)
    and the same linear verdict there."""
    result = _chunk(PAPER, 1, 3_000)
    rows = np.array([[v.trial, c.theta_deg] for c, v in zip(result.candidates, result.verifications)])
    assert len(rows) >= 4
    for candidate, verdict in list(zip(result.candidates, result.verifications))[:6]:
        start = mc.trial_initial_condition(1, PAPER, candidate.trial, chunk_size=3_000, stream=mc.STREAM_V1)
        measured = cv.measure_mp(PAPER, start.x, start.v, start.w, 40, cv.DEFAULT_VERIFY_GAP, 20_000)
        again = cv._decide(PAPER, measured, verdict.trial, "40", True, verdict.trigger_theory)
        assert again.verdict == verdict.verdict and again.theory == verdict.theory
        if math.isfinite(verdict.theta_deg):
            assert again.theta_deg == pytest.approx(verdict.theta_deg, abs=1e-9)
            # the settling residual is a difference of states: the two arithmetics' round-off (1e-32, 1e-40) grows by
            # the collapse's sensitivity (~x5 per collision over ~35) to ~1e-7 of the state, so 1e-5 absolute
            assert again.residual == pytest.approx(verdict.residual, abs=1e-5)


@pytest.mark.jit
def test_near_ties_at_small_r_are_deep_transients_not_collapses():
    """(r, eta) = (0.05, 0.5), seed 21 (the issue's measurement): candidates past 1e-25 at angles where the dominant
    eigenvalue is negative (lambda ~ -0.730) are deep transients, with the modulus ratio near 1 and a predicted
    separation; none of them counts as real."""
    params = CollisionParams(0.05, 0.5)
    result = _chunk(params, 21, 20_000)
    deep = [v for v in result.verifications if v.verdict == "deep_transient"]
    assert deep, "the issue's near-tie transients"
    for v in deep:
        assert v.min_gap < cv.DEFAULT_VERIFY_GAP and v.theory == "dominant_negative"
    tie = [v for v in deep if 20.9 <= v.theta_deg <= 34.2]
    assert tie and all(v.lam == pytest.approx(-0.730, abs=0.004) and v.modulus_ratio > 0.95 for v in tie)
    assert any(v.tie_collisions > 100 for v in tie)  # the positive mode's head start lasts hundreds of collisions
    real = [v for v in result.verifications if v.verdict == "real"]
    assert real and all(v.theory == "collapse_possible" and v.residual <= cv.SETTLE_RTOL for v in real)


@pytest.mark.jit
def test_a_cap_hit_first_is_undecided_never_real_or_false():
    result = _chunk(PAPER, 1, 3_000, verify=cv.VerifyPlan(max_collisions=5))
    assert result.verifications
    assert {v.verdict for v in result.verifications} == {"undecided"}
    assert {v.status for v in result.verifications} == {"max_collisions"}


@pytest.mark.jit
def test_a_capped_verification_scales_by_the_real_share():
    """--verify-max 2 per chunk: p_verified = p * real / checked, its interval the product of both intervals."""
    run = mc.ProbabilityRun(points=(PAPER,), trials=6_000, seed=1, chunk_size=2_000, verify_max=2,
                            recipe=TrialRecipe(stream=mc.STREAM_V1))
    point = mc.estimate_probabilities(run).points[0]
    assert point.checked == 6 < point.collapsed
    assert point.p_verified == pytest.approx(point.p * point.real / point.checked)


def test_verify_gap_and_digits_are_checked_before_anything_runs():
    from collapsecli.core.errors import ParameterError

    with pytest.raises(ParameterError) as info:
        mc.ProbabilityRun(points=(PAPER,), trials=10, verify_gap=1e-12)
    assert "verify-gap" in str(info.value)
    plan = mc.ProbabilityRun(points=(PAPER,), trials=10, verify_gap=1e-30).plan()
    assert plan.rungs()[0][0] != "dd" and plan.deep_gap == pytest.approx(1e-65)
    rungs = mc.ProbabilityRun(points=(PAPER,), trials=10).plan().rungs()
    assert [g for _, g in rungs] == [1e-25, pytest.approx(1e-40), 1e-60] and rungs[0][0] == "dd"
    assert rungs[1][0] == "td" and rungs[2][0] == 64  # the 1e-40 step compiled, the deeper one in mpmath
    forced = mc.ProbabilityRun(points=(PAPER,), trials=10, verify_digits=70).plan().rungs()
    assert [a for a, _ in forced] == ["dd", 70, 70]  # asked-for digits: mpmath climbs, as asked


#: Candidates of (0.1, 0.05), seed 0, chunks of 1e5 that the double-double rung leaves open (unsettled at 1e-25):
#: real at 1e-40 (440624, 735143), false alarms after 1e-34 and just before 1e-40 (482729, 1367755), and one that
#: separates before 1e-28 (311258).
OPEN_AT_DD = (311258, 440624, 482729, 735143, 1367755)


@pytest.mark.jit
@pytest.mark.parametrize("trial", OPEN_AT_DD)
def test_the_triple_double_climb_gives_the_mpmath_verdicts(trial):
    """The oracle of the compiled climb: the same candidate measured to 1e-40 in 44-digit mpmath (the rung it
    replaces) gives the same verdict, status, collisions, frozen angle (1e-9 degrees) and settling residual (1e-5, as
    for the double-double rung)."""
    start = mc.trial_initial_condition(0, PAPER, trial, chunk_size=100_000, stream=mc.STREAM_V1)
    row = cv.candidate_row(start.x, start.v, start.w, 90.0, trial)
    dd = cv.classify_rows(PAPER, row, cv.VerifyPlan(climb_gap=cv.DEFAULT_VERIFY_GAP * 1e-15))[0]
    assert dd.rungs == "dd+td"  # the double-double rung left it open
    td = cv.measure_td(PAPER, row, 1e-40, 20_000)
    mp = cv.measure_mp(PAPER, start.x, start.v, start.w, 44, 1e-40, 20_000)
    assert td[kv.OUT_STATUS] == mp[kv.OUT_STATUS] and td[kv.OUT_COLLISIONS] == mp[kv.OUT_COLLISIONS]
    a = cv._decide(PAPER, td, trial, "td", True, "", cv._modes_input(PAPER, td))
    b = cv._decide(PAPER, mp, trial, "44", True, "", cv._modes_input(PAPER, mp))
    assert a.verdict == b.verdict == dd.verdict
    assert a.min_gap == pytest.approx(b.min_gap, rel=1e-3)
    if math.isfinite(b.theta_deg):
        assert a.theta_deg == pytest.approx(b.theta_deg, abs=1e-9)
        assert a.residual == pytest.approx(b.residual, abs=1e-5)


@pytest.mark.jit
def test_the_double_double_tail_state_is_exact_to_double_double_at_depth():
    """At gap 1e-25 the contact velocity is ~1e-11 while the disks roll at ~0.1: float64 would keep ~6 digits of
    it. The compiled state (all in double-double) equals the state formed in 60-digit mpmath from the same
    double-double positions, velocities and spins to 1e-20 of its size (double-double round-off, ~1e-32 of the
    rolling speed, over the 1e-11 signal)."""
    import mpmath

    from collapsecli.core import double_double as cdd
    from collapsecli.kernels import three_body_dd as kdd3
    from collapsecli.kernels.three_body import NCOL

    start = mc.trial_initial_condition(0, PAPER, 72, chunk_size=100_000, stream=mc.STREAM_V1)
    x, v, w = start.x.copy(), start.v.copy(), start.w.copy()
    lo = [np.zeros_like(x), np.zeros_like(v), np.zeros_like(w)]
    code, _, _, _, last, nxt = kdd3.advance_dd(x, lo[0], v, lo[1], w, lo[2], 0.0, 0.0, -1, cdd.coefficients_dd(PAPER),
                                               True, 1e-25, 20_000, np.zeros((0, NCOL)))
    assert code == 2
    state = np.empty(4)
    theta = kv.tail_state_dd(x, lo[0], v, lo[1], w, lo[2], last, nxt, state)
    with mpmath.workdps(60):
        exact = lambda hi, low: [[mpmath.mpf(a) + mpmath.mpf(b) for a, b in zip(r, s)] for r, s in zip(hi, low)]  # noqa: E731
        spins = [mpmath.mpf(a) + mpmath.mpf(b) for a, b in zip(w, lo[2])]
        reference, cos_theta = cv.tail_state_generic(exact(x, lo[0]), exact(v, lo[1]), spins, last, nxt, mpmath.sqrt)
        reference = np.array([float(q) for q in reference])
    assert np.max(np.abs(state - reference)) <= 1e-20 * np.max(np.abs(reference))
    assert theta == pytest.approx(math.degrees(math.acos(float(cos_theta))), abs=1e-12)
    assert np.max(np.abs(reference)) < 1e-8  # the signal is small: the test is at depth


def test_the_fast_verification_constructor_equals_the_dataclass():
    """The rule's shortcut constructor gives the instance the frozen dataclass's constructor gives, and falls back
    to it (so to its error) for a missing or unknown field."""
    from collapsecli.core.monte_carlo.verify import Verification, _verification

    fields = dict(trial=3, verdict="real", status="collapsed", rungs="dd", collisions=34, min_gap=2e-26,
                  theta_deg=112.1, lam=0.53, theory="collapse_possible", residual=5e-7, trigger_theory="x")
    assert _verification(**fields) == Verification(**fields) and _verification(**fields).tie_collisions == -1
    assert hash(_verification(**fields)) == hash(Verification(**fields))
    assert list(vars(_verification(**fields))) == list(vars(Verification(**fields)))  # the same field order
    with pytest.raises(TypeError):
        _verification(trial=3, verdict="real")
    with pytest.raises(TypeError):
        _verification(**fields, colour="red")


@pytest.mark.jit
def test_a_candidate_gets_the_same_verdict_alone_or_in_a_batch():
    """classify_rows climbs the open candidates of a chunk together (one triple-double call for all of them): each
    one's verdict, rungs and measurements equal those it gets verified alone, settled-at-dd ones beside them."""
    rows = []
    for trial in (*OPEN_AT_DD, 72):  # trial 72: decided on the double-double rung
        start = mc.trial_initial_condition(0, PAPER, trial, chunk_size=100_000, stream=mc.STREAM_V1)
        rows.append(cv.candidate_row(start.x, start.v, start.w, 90.0, trial))
    together = cv.classify_rows(PAPER, np.array(rows))
    alone = [cv.classify_rows(PAPER, row)[0] for row in rows]
    assert [repr(v) for v in together] == [repr(v) for v in alone]  # repr: NaN fields compare equal
    assert {v.rungs for v in together} >= {"dd", "dd+td"}
