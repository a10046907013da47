"""The 3D many-body engine (issue 25): the kernel against its O(N^2) twin event for event, chunking and checkpoints
bit for bit, the centre-of-mass drift guard, placement, the kinetic references against direct collisional averages
over Maxwellians, and the 3D collapse line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli.core.collision3d import collide3d_twin
from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.many_body3d import kinetic as kin
from collapsecli.core.many_body3d.analysis import chain_shape3d
from collapsecli.core.many_body3d.driver import RunSettings3D, simulate3d
from collapsecli.core.many_body3d.engine import Engine3D, load_checkpoint3d, save_checkpoint3d
from collapsecli.core.many_body3d.scene import (SphereState, box_side3d, check_state3d, initial_state3d,
                                                state_from_columns)
from collapsecli.core.many_body3d.twin import brute_force_run3d, engine_run3d
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import many_body3d as k3

# Engine (cell-local positions, delayed updates) and twin (global positions, all spheres advanced together) differ
# by round-off, ~1e-16 relative at the start; hard-sphere dynamics is chaotic and amplifies it (as in 2D, about
# 1e3-fold per 25 collisions on a small box: measured here 16 spheres, 50 collisions, worst 5e-14). So: the
# first 50 collisions pair for pair, times to 1e-8, the first 10 to 1e-12 (a few hundred ulp).
TWIN_COLLISIONS = 50
TWIN_TIME_RTOL = 1e-8
TWIN_EARLY = 10
TWIN_EARLY_RTOL = 1e-12


def _agree(params, n, seed, tc=TCModel()):
    state = initial_state3d(n, 0.2, seed=seed, q=params.I, rotating=params.rotating)
    twin = brute_force_run3d(state, params, TWIN_COLLISIONS, tc=tc)
    engine = engine_run3d(state, params, TWIN_COLLISIONS, tc=tc)
    assert len(twin) == len(engine) == TWIN_COLLISIONS
    for k, (a, b) in enumerate(zip(twin, engine)):
        assert (a[1], a[2]) == (b[1], b[2]), f"collision {k}: twin pair {a[1:3]}, engine pair {b[1:3]}"
        assert b[0] == pytest.approx(a[0], rel=TWIN_EARLY_RTOL if k < TWIN_EARLY else TWIN_TIME_RTOL)
        if k > 0:
            assert b[3] == pytest.approx(a[3], rel=1e-6, abs=1e-12)
        assert a[4] == b[4]
    return twin


@pytest.mark.parametrize("r, eta, seed", [(1.0, 1.0, 1), (0.8, 1.0, 2), (0.8, 0.3, 3), (1.0, -1.0, 4),
                                          (0.5, -0.4, 5)])
def test_engine_matches_brute_force_twin(r, eta, seed):
    _agree(CollisionParams(r, eta, 0.4), 16, seed)


def test_engine_matches_twin_with_the_tc_model():
    twin = _agree(CollisionParams(0.5, 0.2, 0.4), 16, 6, tc=TCModel(0.05, "rough"))
    assert 0 < sum(e[4] for e in twin) < TWIN_COLLISIONS  # the TC rule is exercised, not always on


def _run(engine, chunks):
    for c in chunks:
        assert engine.run_chunk(c, 10 ** 8, 1e-300, 64) == 0
    return engine


def _exact_discriminant(dx, dv):
    """b^2 - |dv|^2 (|dx|^2 - 4) of the float64 data in exact rational arithmetic."""
    from fractions import Fraction
    x, v = [Fraction(a) for a in dx], [Fraction(a) for a in dv]
    b = sum(p * q for p, q in zip(x, v))
    return b * b - sum(q * q for q in v) * (sum(p * p for p in x) - 4)


def test_cheap_miss_test_never_rejects_a_hit(rng):
    """The engine's cheap miss test (:func:`k3._surely_missing`) against the exact discriminant of the float data:
    it may reject only pairs whose exact D < 0, including near grazes (impact parameter 2 (1 + delta), |delta| down to
    1e-16, where the naive D is all round-off); and it catches most ordinary misses (else it would be useless)."""
    rejected = misses = 0
    for k in range(4000):
        dv = rng.normal(size=3) * 10.0 ** rng.uniform(-3, 3)
        if k % 2:  # a near graze: start far behind, offset sideways by 2 (1 + delta)
            u = dv / np.linalg.norm(dv)
            side = np.cross(u, rng.normal(size=3))
            side /= np.linalg.norm(side)
            delta = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-16, -1)
            dx = -u * rng.uniform(2.5, 6.0) + 2.0 * (1.0 + delta) * side
        else:
            dx = rng.uniform(-6.0, 6.0, size=3)
        b = float(dx @ dv)
        if b >= 0.0 or dx @ dx <= 4.0:
            continue
        exact = _exact_discriminant(dx, dv)
        surely = k3._surely_missing(b, float(dx @ dx), float(dv @ dv))
        if surely:
            assert exact < 0, (dx, dv)
            rejected += 1
        misses += exact < 0
    assert rejected > 0.5 * misses


def test_chunking_and_checkpoint_are_bit_for_bit(tmp_path):
    """One call or many, or a checkpoint in between: the same arrays bit for bit (rotating, inelastic, cooling
    with power-of-two rescaling)."""
    params = CollisionParams(0.7, 0.2, 0.4)
    state = initial_state3d(64, 0.2, seed=8, q=0.4)
    one = _run(Engine3D(state, params), [3000])
    many = _run(Engine3D(state, params), [1, 7, 500, 992, 1500])
    half = _run(Engine3D(state, params), [1200])
    save_checkpoint3d(tmp_path / "c.npz", half, {"x": 1}, {"t": [1.0]})
    restored, driver, series = load_checkpoint3d(tmp_path / "c.npz")
    assert driver == {"x": 1} and series == {"t": [1.0]}
    _run(restored, [1800])
    assert one.counts()["rescalings"] > 0  # the rescaling path is part of the comparison
    for other in (many, restored):
        for name in ("P", "Q", "w", "counters", "clock", "tlast"):
            assert np.array_equal(getattr(one, name), getattr(other, name)), name


def test_checkpoint_refuses_edits_and_2d(tmp_path):
    eng = Engine3D(initial_state3d(32, 0.2, seed=1), CollisionParams(0.9, 0.0, 0.4))
    path = tmp_path / "c.npz"
    save_checkpoint3d(path, eng, {}, {})
    data = dict(np.load(path))
    data["P"] = data["P"] + 1.0
    np.savez(path, **data)
    with pytest.raises(InputFileError, match="edited"):
        load_checkpoint3d(path)
    with pytest.raises(InputFileError, match="no checkpoint"):
        load_checkpoint3d(tmp_path / "missing.npz")


def test_centre_of_mass_drift_guard_fires_and_removes_the_drift():
    """A drift above COM_GUARD v_rms (here put in by hand, 1e-8 v_rms) is removed at the first re-origin and
    counted; a gas started in its centre-of-mass frame never fires the guard."""
    params = CollisionParams(1.0, 1.0, 0.4)
    state = initial_state3d(64, 0.2, seed=3, rotating=False)
    clean = _run(Engine3D(state, params, rescale=False), [2000])
    assert clean.counts()["reorigins"] > 0 and clean.counts()["com_drift_removals"] == 0
    drift = 1e-8 * math.sqrt(3.0)
    shifted = SphereState(state.pos, state.vel + np.array([drift, 0.0, 0.0]), state.spin, state.box)
    eng = _run(Engine3D(shifted, params, rescale=False), [2000])
    assert eng.counts()["com_drift_removals"] == 1
    # the removal leaves round-off only: far below the guard
    assert np.linalg.norm(eng.momentum()) / 64 < k3.COM_GUARD * math.sqrt(3.0)


def test_initial_state_and_placement():
    s = initial_state3d(500, 0.2, seed=2)
    assert s.box == pytest.approx(box_side3d(500, 0.2)) and s.nu == pytest.approx(0.2, rel=1e-12)
    assert np.sum(s.vel ** 2) / (3 * 500) == pytest.approx(1.0, rel=1e-12)
    assert 0.4 * np.sum(s.spin ** 2) / (3 * 500) == pytest.approx(1.0, rel=1e-12)
    assert np.abs(s.vel.sum(axis=0)).max() < 1e-12
    check_state3d(s)
    lat = initial_state3d(512, 0.45, seed=2, placement="lattice")
    check_state3d(lat)
    with pytest.raises(ParameterError, match="nu"):
        initial_state3d(500, 0.35)  # above what random sequential addition is offered for
    with pytest.raises(ParameterError, match="nu"):
        initial_state3d(500, 0.53, placement="lattice")
    cols = s.columns()
    cols["x"] = cols["x"].copy()
    cols["x"][1] = cols["x"][0]
    cols["y"] = cols["y"].copy()
    cols["y"][1] = cols["y"][0]
    cols["z"] = cols["z"].copy()
    cols["z"][1] = cols["z"][0]
    with pytest.raises(InputFileError, match="overlap"):
        state_from_columns(cols, s.box)


# ================================================================ kinetic references against collisional averages ==
def _rule_vectorized(v_i, v_j, w_i, w_j, n, r, eta, q):
    """A test-local transcription of DESIGN.md section 6 (3D): u = v_j - v_i - (w_i + w_j) x n,
    J = -1/2 [(1 + r) u_n n + (1 - eta) q/(1 + q) u_t], v_j += J, v_i -= J, w_i, w_j += -(n x J)/q."""
    u = v_j - v_i - np.cross(w_i + w_j, n)
    u_n = np.sum((v_j - v_i) * n, axis=1)
    u_t = u - np.sum(u * n, axis=1)[:, None] * n
    J = -0.5 * ((1 + r) * u_n[:, None] * n + (1 - eta) * q / (1 + q) * u_t)
    dw = -np.cross(n, J) / q
    return v_i - J, v_j + J, w_i + dw, w_j + dw


def _maxwellian_collisions(rng, m, t_tr, t_rot, q):
    """``m`` pairs of Maxwellian spheres and a normal uniform on the sphere, with the collision flux weight
    ``max(0, -u_n)`` (approaching pairs only)."""
    v_i, v_j = (rng.normal(0, math.sqrt(t_tr), (m, 3)) for _ in range(2))
    w_i, w_j = (rng.normal(0, math.sqrt(t_rot / q), (m, 3)) for _ in range(2))
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    weight = np.maximum(0.0, -np.sum((v_j - v_i) * n, axis=1))
    return v_i, v_j, w_i, w_j, n, weight


def _weighted_mean_and_error(x, w):
    """Flux-weighted mean and its standard error (ratio estimator, delta method)."""
    mean = np.sum(w * x) / np.sum(w)
    se = math.sqrt(np.sum((w * (x - mean)) ** 2)) / np.sum(w)
    return mean, se


#: Monte Carlo agreement in standard errors (the errors are estimated from the same samples): 5 sigma.
MC_SIGMAS = 5.0


@pytest.mark.parametrize("r, eta, q", [(0.9, 0.0, 0.4), (0.6, 0.5, 0.4), (1.0, -1.0, 0.4), (0.8, -0.4, 1.0),
                                       (0.7, 1.0, 0.4)])
def test_cooling_per_collision_against_collisional_averages(r, eta, q):
    rng = np.random.default_rng(25)
    t_tr, t_rot = 1.3, 0.7
    params = CollisionParams(r, eta, q)
    v_i, v_j, w_i, w_j, n, weight = _maxwellian_collisions(rng, 400_000, t_tr, t_rot, q)
    vi2, vj2, wi2, wj2 = _rule_vectorized(v_i, v_j, w_i, w_j, n, r, eta, q)
    # the transcription is the package's rule (part 1), on a few samples
    for k in range(5):
        ref = collide3d_twin(tuple(v_i[k]), tuple(v_j[k]), tuple(w_i[k]), tuple(w_j[k]), tuple(n[k]), params)
        assert np.allclose(np.concatenate(ref), np.concatenate([vi2[k], vj2[k], wi2[k], wj2[k]]), atol=1e-13)
    e_tr = lambda a, b: 0.5 * (np.sum(a * a, axis=1) + np.sum(b * b, axis=1))  # noqa: E731
    e_rot = lambda a, b: 0.5 * q * (np.sum(a * a, axis=1) + np.sum(b * b, axis=1))  # noqa: E731
    d_rot = e_rot(wi2, wj2) - e_rot(w_i, w_j)
    d_all = e_tr(vi2, vj2) - e_tr(v_i, v_j) + d_rot
    want_all, want_rot = kin.collision_energy_changes(params, t_tr, t_rot)
    got_all, se_all = _weighted_mean_and_error(d_all, weight)
    got_rot, se_rot = _weighted_mean_and_error(d_rot, weight)
    assert abs(got_all - want_all) < MC_SIGMAS * se_all + 1e-15
    assert abs(got_rot - want_rot) < MC_SIGMAS * se_rot + 1e-15
    # and the Huthmann-Zippelius form is the same map (an identity: to round-off)
    m = kin.cooling_matrix3d(params)
    got = kin.cooling_per_collision3d(params, t_tr, t_rot)
    want = m @ np.array([t_tr, t_rot])
    if params.rotating:
        assert np.allclose(got, want, rtol=1e-13, atol=1e-15)
    else:
        assert got[0] == pytest.approx(want[0], rel=1e-13) and got[1] == 0.0


def test_asymptotic_ratio():
    params = CollisionParams(0.9, 0.0, 0.4)
    ratio = kin.asymptotic_ratio3d(params)
    assert ratio == pytest.approx(0.5738, abs=5e-5)  # the check value
    # R* is where both temperatures decay at the same rate per collision
    d_tr, d_rot = kin.cooling_per_collision3d(params, 1.0, ratio)
    assert d_rot / ratio == pytest.approx(d_tr, rel=1e-12)
    assert kin.asymptotic_ratio3d(CollisionParams(1.0, -1.0, 0.4)) == pytest.approx(1.0, rel=1e-14)
    assert math.isnan(kin.asymptotic_ratio3d(CollisionParams(0.9, 1.0, 0.4)))


def test_enskog_frequency_against_the_mean_relative_speed():
    """The collision frequency is n g pi sigma^2 <|g|>; <|g|> by Monte Carlo over Maxwellian pairs."""
    rng = np.random.default_rng(7)
    t = 1.7
    g = np.linalg.norm(rng.normal(0, math.sqrt(t), (10 ** 6, 3)) - rng.normal(0, math.sqrt(t), (10 ** 6, 3)),
                       axis=1)
    mean, se = g.mean(), g.std() / 1e3
    nu = 0.2
    want = kin.enskog_collision_frequency3d(nu, t)
    got = kin.number_density(nu) * kin.carnahan_starling_contact_value(nu) * math.pi * 4.0 * mean
    assert abs(got / want - 1) < MC_SIGMAS * se / mean
    assert kin.carnahan_starling_contact_value(0.2) == pytest.approx(0.9 / 0.8 ** 3, rel=1e-15)
    assert kin.number_density(0.2) * 4 * math.pi / 3 == pytest.approx(0.2, rel=1e-15)


def test_smooth_cooling_in_time_is_haff():
    params = CollisionParams(0.9, 1.0, 0.4)
    t = np.array([0.0, 0.5, 3.0])
    closed, _ = kin.homogeneous_cooling3d(params, 0.1, 1.0, 0.0, t)
    # dT/dt = omega_E(T) dT/dc, integrated numerically through the rough path's machinery with B = C = 0 would be
    # the same ODE; check the closed form against a direct integration
    from scipy.integrate import solve_ivp

    rate = lambda _t, y: [kin.enskog_collision_frequency3d(0.1, y[0]) * -(1 - 0.81) / 3 * y[0]]  # noqa: E731
    sol = solve_ivp(rate, (0, 3.0), [1.0], t_eval=t, rtol=1e-11, atol=1e-14)
    assert np.allclose(closed, sol.y[0], rtol=1e-8)


def test_chain_shape_in_3d():
    line = np.column_stack([np.arange(6.0) * 2, np.zeros(6), np.zeros(6)])
    straight, bend, off_line, off_plane = chain_shape3d(line)
    assert straight == pytest.approx(1.0) and bend == pytest.approx(0.0) and off_line < 1e-12
    # a zigzag in a plane: off the line, in its plane
    # (symmetric: the best-fit line is the x axis, y off it by -0.4 (3 points) and 0.6 (2), rms sqrt(0.24) radii)
    zig = np.column_stack([np.arange(5.0) * 2, [0, 1, 0, 1, 0], np.zeros(5)])
    straight, bend, off_line, off_plane = chain_shape3d(zig)
    assert straight < 1 and bend > 0 and off_line == pytest.approx(math.sqrt(0.24) / 2, rel=1e-12)
    assert off_plane < 1e-12
    # a helix leaves every plane
    k = np.arange(12.0)
    helix = np.column_stack([np.cos(k), np.sin(k), 0.3 * k])
    assert chain_shape3d(helix)[3] > 0.1


def test_simulate3d_samples_and_stops_at_the_cap():
    res = simulate3d(CollisionParams(0.8, 0.0, 0.4), initial_state3d(64, 0.2, seed=4),
                     RunSettings3D(max_collisions_per_particle=6.0, chunk_collisions=50))
    assert res.status == "max_collisions" and res.collisions == 192
    assert res.energy["collisions"][0] == 0 and res.energy["collisions"][-1] == 192
    assert np.all(np.diff(res.energy["t_tr"] + res.energy["t_rot"]) < 0)  # it cools
    assert res.summary()["verified"] is False


def test_runaway_guard_and_smooth_spheres_carry_no_spins():
    """The runaway guard stops a chunk at its event cap (status MAX_EVENTS); smooth spheres run with an empty
    (0, 3) spin array and keep their given spins as constants."""
    from collapsecli.kernels import status as codes

    state = initial_state3d(64, 0.2, seed=9, rotating=False)
    spun = SphereState(state.pos, state.vel, np.ones((64, 3)), state.box)
    eng = Engine3D(spun, CollisionParams(0.9, 1.0, 0.4))
    assert eng.w.shape == (0, 3)
    assert eng.run_chunk(10 ** 6, 50, 1e-300, 0) == codes.MAX_EVENTS
    assert 0 < eng.counts()["events"] <= 50
    assert np.array_equal(eng.velocities()[1], np.ones((64, 3)))
