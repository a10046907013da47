"""The TC model of the many-body engine: the rule on built scenes, energy conservation, --tc 0 bit for bit,
rescaling, the kernel against its twin, resume, and the homogeneous phase with and without it."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pytest

from collapsecli import io
from collapsecli.core import many_body as mb
from collapsecli.core.collision import energy_change_closed_form
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import collision as kc
from collapsecli.kernels import many_body as mbk

from test_many_body import TWIN_COLLISIONS, TWIN_EARLY, TWIN_EARLY_RTOL, TWIN_TIME_RTOL

#: sha256 (first 16 hex digits) of the CSV files of same-seed runs, recorded with the engine as it was before
#: the TC model existed (main at ebe504b; energy.csv re-recorded on branch rel15 at f5aa5c8, still without TC,
#: after its temperatures became plain numpy sums instead of BLAS dot products: the same samples, last bits
#: changed). ``--tc 0`` must reproduce them byte for byte.
#: (r, eta, I), N, seed, settings -> {file: digest}
BEFORE_TC = [
    # a confirmed collapse at collision 848 by the criterion alone (verified, it is a false alarm the run passes over)
    ((0.4, 0.3, 1.5), 64, 0, {"max_collisions": 20000, "verify": False},
     {"state.csv": "1f0b4e05b0b5c04a", "events.csv": "3b97ea63ab658e85", "energy.csv": "8672eb6edd9cab30"}),
    ((0.3, 1.0, 1.5), 64, 5, {"max_collisions": 5000},  # smooth, several velocity rescalings
     {"state.csv": "ec8a4145dee73eec", "events.csv": "694a70161e19bedd", "energy.csv": "ba341e61a23c9d88"}),
    ((0.8, 0.3, 1.5), 128, 4, {"max_collisions": 6000},
     {"state.csv": "63a74cc8c0232926", "events.csv": "8cff972c428be382", "energy.csv": "c9daf14d77696ea3"}),
]
#: The two rough digests were re-recorded when the rough rule began to form u_n from v_j - v_i instead of through
#: u (issue 24, DESIGN.md section 6; the smooth rule did so already, its digest is unchanged): the last bits of each
#: rough collision moved, and the chaotic 64-disk gas then took another path (the collapse came at collision 848
#: instead of 857). Before: collapse 3371e57c043dfc22 / d580fe428bd4ccde / b302400d9234b3b9, rough
#: dea61a0b346efda6 / 674f8f0e313862a2 / fae3ff2a57a9ccb5.
#: Energy of one TC-elastic collision is conserved up to round-off: the velocities and spins (|v| ~ 1) are each
#: rounded once or twice (a few ulp), so |dE| / E stays below ~10 ulp; 1e-14 (45 ulp) is the bound.
ELASTIC_ENERGY_RTOL = 1e-14
#: Decisions of the rule are robust if no elapsed time lies within this of t_c (relative): far above the
#: twin-engine time differences (TWIN_TIME_RTOL = 1e-8), so both sides of every comparison are the same.
DECISION_MARGIN = 1e-6


def _digests(result, tmp_path) -> dict:
    """The digests of the run's CSV files as recorded; state.csv without the box column it gained later (0.3:
    the box side on every row, a constant of the run, not of the dynamics)."""
    out = {}
    for name, columns in result.tables().items():
        if name == "state.csv":
            columns = {k: v for k, v in columns.items() if k != "box"}
        io.write_csv(tmp_path / name, columns)
        out[name] = hashlib.sha256((tmp_path / name).read_bytes()).hexdigest()[:16]
    return out


# ---------------------------------------------------------------------------------------------- --tc 0 ------
@pytest.mark.parametrize("case", [pytest.param(BEFORE_TC[0], id="collapse"),
                                  pytest.param(BEFORE_TC[1], id="smooth-rescaled", marks=pytest.mark.jit),
                                  pytest.param(BEFORE_TC[2], id="rough", marks=pytest.mark.jit)])
def test_tc_zero_reproduces_the_outputs_from_before_the_tc_model(case, tmp_path):
    (r, eta, inertia), n, seed, settings, digests = case
    params = CollisionParams(r, eta, inertia)
    state = mb.initial_state(n, 0.22, seed=seed, inertia=inertia, rotating=params.rotating)
    result = mb.simulate(params, state, mb.RunSettings(**settings, tc=0.0))
    assert _digests(result, tmp_path) == digests
    assert result.tc_elastic == 0 and "tc_elastic" not in result.summary()


def test_tc_model_validation():
    for bad in (-1e-3, math.nan, math.inf, -math.inf):
        with pytest.raises(ParameterError) as exc:
            mb.TCModel(bad)
        assert exc.value.name == "tc"
    with pytest.raises(ParameterError) as exc:
        mb.TCModel(1e-3, "sticky")
    assert exc.value.name == "tc_tangential"
    with pytest.raises(ParameterError) as exc:
        mb.RunSettings(tc=1e-3, stop_on_false_alarm=True)
    assert exc.value.name == "stop_on_false_alarm"
    assert not mb.TCModel().active and mb.TCModel(1e-9).active
    # elastic rules: r = 1 and eta = +1 (smooth) or -1 (rough); smooth disks stay smooth
    rough = CollisionParams(0.7, 0.3, 1.5)
    assert mb.TCModel(1e-3).elastic_params(rough) == CollisionParams(1.0, 1.0, 1.5)
    assert mb.TCModel(1e-3, "rough").elastic_params(rough) == CollisionParams(1.0, -1.0, 1.5)
    assert mb.TCModel(1e-3, "rough").elastic_params(CollisionParams(0.7, 1.0)).eta == 1.0


# ---------------------------------------------------------------------------------------- the collision ------
@pytest.mark.parametrize("tangential", ["smooth", "rough"])
def test_tc_elastic_collision_conserves_energy(tangential, rng):
    """Closed form: dE = -(1 - r^2)/4 u_n^2 - (1 - eta^2) I/(4(I+1)) u_t^2 = 0 at r = 1, eta = +-1; the kernel's
    collision with the TC coefficients keeps E to round-off and does what the rule says to u_n and u_t."""
    params = CollisionParams(0.7, 0.3, 1.5)
    model = mb.TCModel(1e-3, tangential)
    elastic = model.elastic_params(params)
    tc, a_n, a_t, b_w = model.kernel_rule(params)
    assert tc == 1e-3 and (a_n, a_t, b_w) == elastic.coefficients()
    inertia = params.I
    for _ in range(200):
        vix, viy, wi, vjx, vjy, wj = rng.normal(size=6)
        phi = rng.uniform(0, 2 * math.pi)
        nx, ny = math.cos(phi), math.sin(phi)
        out = kc.collide(vix, viy, wi, vjx, vjy, wj, nx, ny, a_n, a_t, b_w)
        energy = lambda a, b, c, d, e, f: (a * a + b * b + d * d + e * e) / 2 + inertia * (c * c + f * f) / 2  # noqa
        e0, e1 = energy(vix, viy, wi, vjx, vjy, wj), energy(*out)
        ux, uy = vjx - vix + (wi + wj) * ny, vjy - viy - (wi + wj) * nx  # u = v_j - v_i - (w_i + w_j) t
        u_n, u_t = ux * nx + uy * ny, -ux * ny + uy * nx
        assert energy_change_closed_form(u_n, u_t, elastic) == 0.0
        assert abs(e1 - e0) <= ELASTIC_ENERGY_RTOL * e0
        vix2, viy2, wi2, vjx2, vjy2, wj2 = out
        ux2, uy2 = vjx2 - vix2 + (wi2 + wj2) * ny, vjy2 - viy2 - (wi2 + wj2) * nx
        assert ux2 * nx + uy2 * ny == pytest.approx(-u_n, abs=1e-14)  # r = 1
        assert -ux2 * ny + uy2 * nx == pytest.approx(elastic.eta * u_t, abs=1e-14)  # eta = +-1
        if tangential == "smooth":
            assert (wi2, wj2) == (wi, wj)  # no tangential impulse: the spins are untouched


def _pair(r, box=10.0, eta=1.0):
    """Two disks on the line y = box/2 moving head-on (speeds +-1), gap 1. After their first collision they
    separate at relative speed 2r and meet again through the periodic image after (box - 4) / (2 r). No spins:
    a head-on contact then has no tangential velocity, so the pair stays on its line for rough disks too."""
    x = np.array([2.0, 5.0])
    state = mb.ManyBodyState(x=x, y=np.full(2, box / 2), vx=np.array([1.0, -1.0]), vy=np.zeros(2),
                             omega=np.zeros(2), box=box)
    return state, CollisionParams(r, eta, 1.5), (box - 4.0) / (2.0 * r)


@pytest.mark.parametrize("eta", [1.0, 0.3])
def test_a_fast_recollision_is_elastic_and_a_slow_one_is_not(eta):
    """The built pair collides at t = 0.5 (inelastic: neither disk had collided) and again after
    delta = (L - 4)/(2r): elastic iff delta < t_c. After an elastic second collision the relative speed stays 2r
    and the energy is that after the first collision; after an inelastic one it is 2 r^2."""
    r = 0.5
    state, params, delta = _pair(r, eta=eta)
    for tc, elastic in ((1.01 * delta, True), (0.99 * delta, False)):
        eng = mb.Engine(state, params, rescale=False, tc=mb.TCModel(tc))
        assert eng.run_chunk(1, 100, 1e-300) == 0
        assert eng.time == pytest.approx(0.5, rel=1e-15) and eng.tc_elastic == 0
        e1 = eng.energy()
        assert eng.run_chunk(1, 100, 1e-300) == 0
        assert eng.time == pytest.approx(0.5 + delta, rel=1e-14)
        vx, _, _ = eng.velocities()
        ev = eng.events()
        assert ev["tc_elastic"].tolist() == [0, int(elastic)] and eng.tc_elastic == int(elastic)
        if elastic:
            assert abs(vx[1] - vx[0]) == pytest.approx(2 * r, rel=1e-14)
            assert eng.energy() == pytest.approx(e1, rel=ELASTIC_ENERGY_RTOL)
        else:
            assert abs(vx[1] - vx[0]) == pytest.approx(2 * r * r, rel=1e-14)
            assert eng.energy() < e1


@pytest.mark.parametrize("tangential", ["smooth", "rough"])
def test_tc_decisions_do_not_depend_on_velocity_rescaling(tangential):
    """A fast-cooling gas (r = 0.3): the engine rescales its velocities several times; t_c is a physical time,
    so the run with rescaling and the run without it make the same TC decisions and the same events, bit for
    bit, TC-elastic collisions after the rescalings included."""
    state = mb.initial_state(30, 0.22, seed=5)
    params = CollisionParams(0.3, 0.3, 1.5)
    runs = []
    tc_after_rescaling = 0
    for rescale in (False, True):
        eng = mb.Engine(state, params, ring=3000, rescale=rescale, tc=mb.TCModel(0.05, tangential))
        for _ in range(60):  # chunks of 50 collisions (chunking changes nothing), to see when TC acts
            before = eng.tc_elastic
            code = eng.run_chunk(50, 10 ** 7, 1e-300)
            if eng.counters[mbk.C_RESCALES] > 0:
                tc_after_rescaling += eng.tc_elastic - before
        runs.append((code, eng.events(), eng))
    (c0, e0, g0), (c1, e1, g1) = runs
    assert g1.counters[mbk.C_RESCALES] >= 2 and g0.counters[mbk.C_RESCALES] == 0
    assert c0 == c1
    for name in e0:
        assert np.array_equal(e0[name], e1[name]), name
    assert g0.tc_elastic == g1.tc_elastic
    # TC acted after the first rescaling too (so the rescaling could have mattered)
    assert tc_after_rescaling > 0
    assert g0.temperatures() == g1.temperatures()


# --------------------------------------------------------------------------------------------- the twin ------
@pytest.mark.parametrize("tangential", ["smooth", "rough"])
def test_engine_matches_twin_with_tc(tangential):
    """12 disks, t_c = 0.5 (about a third of the mean free time: many TC-elastic collisions): the kernel and the
    plain twin make the same TC decision at every one of the first 50 collisions, on the same pairs."""
    params = CollisionParams(0.8, 0.3, 1.5)
    model = mb.TCModel(0.5, tangential)
    state = mb.initial_state(12, 0.22, seed=3, inertia=1.5)
    twin = mb.brute_force_run(state, params, TWIN_COLLISIONS, tc=model)
    engine = mb.engine_run(state, params, TWIN_COLLISIONS, tc=model)
    assert len(twin) == len(engine) == TWIN_COLLISIONS
    last = {}
    for k, (a, b) in enumerate(zip(twin, engine)):
        assert (a[1], a[2], a[4]) == (b[1], b[2], b[4]), f"collision {k}: twin {a}, engine {b}"
        tol = TWIN_EARLY_RTOL if k < TWIN_EARLY else TWIN_TIME_RTOL
        assert b[0] == pytest.approx(a[0], rel=tol), f"collision {k}"
        elapsed = a[0] - max(last.get(a[1], -math.inf), last.get(a[2], -math.inf))
        assert abs(elapsed - model.contact_time) > DECISION_MARGIN * model.contact_time  # not knife-edge
        last[a[1]] = last[a[2]] = a[0]
    flags = [e[4] for e in twin]
    assert 0 < sum(flags) < len(flags)  # both kinds of collision are tested


# --------------------------------------------------------------------------------------------- the runs ------
@pytest.mark.jit  # 20,000 + 3000 collisions of 64 disks: ~160 s as plain Python
def test_a_collapse_with_tc_is_no_stop():
    """A 64-disk collapse scene (seed 2: a confirmed, verified collapse at collision 1169, nothing passed over
    before it): with t_c = 1e-8 - short enough that TC first acts inside the cascade, after the trigger - the run
    is the same up to its first TC-elastic collision, records the confirmed trigger as a would-be collapse at the
    same collision and goes on to its cap."""
    params = CollisionParams(0.4, 0.3, 1.5)
    state = mb.initial_state(64, 0.22, seed=2, inertia=1.5)
    plain = mb.simulate(params, state, mb.RunSettings(max_collisions=20000, keep_events=3000))
    assert plain.verdict == "verified collapse" and plain.criterion_verdict == "confirmed collapse"
    res = mb.simulate(params, state, mb.RunSettings(max_collisions=3000, tc=1e-8, keep_events=3000))
    assert res.status == "max_collisions" and res.collisions == 3000 and res.verdict == "no collapse"
    assert res.would_be_count >= 1 and res.would_be[0]["collision"] == plain.trigger["collision"]
    first_tc = int(np.flatnonzero(res.events["tc_elastic"])[0])
    assert first_tc > plain.trigger["collision"]
    k = plain.trigger["collision"] + 1
    for name in ("time", "i", "j", "gap_after_previous", "own_gap", "u_n"):
        assert np.array_equal(res.events[name][:k], plain.events[name][:k]), name
    summary = res.summary()
    assert summary["tc"] == 1e-8 and summary["tc_would_be_collapses"] == res.would_be_count
    assert summary["tc_elastic_share"] == res.tc_elastic / 3000
    assert "would-be collapse" in res.message and "elastic" in res.message


@pytest.mark.jit
def test_resume_with_tc_is_bit_for_bit(tmp_path):
    """N collisions with t_c, checkpoint, resume to 2N == 2N in one go: the last-collision times, the TC counter,
    the flags and the would-be collapses travel in the checkpoint."""
    params = CollisionParams(0.95, 0.8, 1.5)  # slow cooling, so that a fixed t_c still acts in the second half
    state = mb.initial_state(128, 0.22, seed=7)
    settings = dict(tc=0.2, tc_tangential="rough")
    one = mb.simulate(params, state, mb.RunSettings(max_collisions=12000, **settings))
    path = tmp_path / mb.CHECKPOINT_NAME
    half = mb.simulate(params, state, mb.RunSettings(max_collisions=6000, **settings), checkpoint=path)
    two = mb.resume(path, mb.RunSettings(max_collisions=12000))  # the TC model comes from the checkpoint
    assert two.tc == one.tc == mb.TCModel(0.2, "rough")
    assert one.tc_elastic > half.tc_elastic > 0  # TC acts in both halves
    assert half.counts["reorigins"] > 0
    assert two.counts == one.counts and two.tc_elastic == one.tc_elastic
    assert two.would_be_count == one.would_be_count and two.would_be == one.would_be
    for name in ("x", "y", "vx", "vy", "omega"):
        assert np.array_equal(getattr(two.state, name), getattr(one.state, name)), name
    for name in one.events:
        assert np.array_equal(two.events[name], one.events[name]), name
    # the energy series: the resumed run has one extra sample, where the first part stopped; the rest is the same
    keep = np.isin(two.energy["collisions"], one.energy["collisions"])
    assert keep.sum() == one.energy["collisions"].size and (~keep).sum() <= 1
    for name in one.energy:
        assert np.array_equal(two.energy[name][keep], one.energy[name]), name


def test_version_1_checkpoint_resumes_as_a_run_without_tc(tmp_path):
    """A checkpoint written before the TC model (version 1: 12 counters, no flags, no tc_elastic series)."""
    params = CollisionParams(0.8, 0.3, 1.5)
    state = mb.initial_state(30, 0.22, seed=1)
    path = tmp_path / mb.CHECKPOINT_NAME
    mb.simulate(params, state, mb.RunSettings(max_collisions=200, chunk_collisions=50), checkpoint=path)
    with np.load(path) as data:
        payload = {k: np.array(data[k]) for k in data.files if k not in ("ev_tc", "series_tc_elastic",
                                                                         "extra_meta")}
    meta = json.loads(str(payload["meta"]))
    meta["version"] = 1
    del meta["tc"], meta["tc_tangential"], meta["digest"]  # none of these existed in version 1
    payload["meta"] = np.array(json.dumps(meta))
    payload["counters"] = payload["counters"][:mbk.N_COUNTERS - 1]
    old = tmp_path / "old.npz"
    with open(old, "wb") as handle:
        np.savez(handle, **payload)
    saved = mb.load_checkpoint(old)
    assert saved.tc == mb.TCModel() and saved.arrays["counters"].shape == (mbk.N_COUNTERS,)
    again = mb.resume(old, mb.RunSettings(max_collisions=400, chunk_collisions=50))
    one = mb.simulate(params, state, mb.RunSettings(max_collisions=400, chunk_collisions=50))
    assert np.array_equal(again.state.x, one.state.x) and again.collisions == 400


@pytest.mark.jit
def test_homogeneous_phase_with_and_without_tc():
    """The HCS check. A dilute rough gas (nu = 0.05, the regime of test_many_body_physics' rough check) over its
    first 8 collisions per disk: with t_c = 1e-2 the run is bit for bit the plain one up to its first TC-elastic
    collision; the TC share stays at the homogeneous estimate ~ 2 omega_E t_c, and both runs follow the
    homogeneous cooling theory (kinetic.py) within the tolerance of the plain run's check."""
    from test_many_body_physics import ROUGH_RTOL

    nu, n = 0.05, 2048
    params = CollisionParams(0.9, 0.5, 1.5)
    state = mb.initial_state(n, nu, seed=4, inertia=1.5)
    settings = dict(max_collisions_per_particle=8.0, chunk_collisions=256, keep_events=10 ** 4)
    plain = mb.simulate(params, state, mb.RunSettings(**settings))
    tc = 1e-2  # ~ 0.2% of the collisions at the start (below): a few TC-elastic ones, late enough to compare
    with_tc = mb.simulate(params, state, mb.RunSettings(**settings, tc=tc))
    assert plain.collisions == with_tc.collisions == 8192
    flags = with_tc.events["tc_elastic"]
    assert flags.size == with_tc.collisions  # every collision is recorded
    assert with_tc.tc_elastic >= 1
    first = int(np.flatnonzero(flags)[0])
    for name in ("time", "i", "j", "u_n"):
        assert np.array_equal(plain.events[name][:first], with_tc.events[name][:first]), name
    before = plain.energy["collisions"] <= first
    assert before.sum() >= 2
    for name in ("time", "t_tr", "t_rot"):
        assert np.array_equal(plain.energy[name][before], with_tc.energy[name][before]), name
    # TC share: each disk collides at about the Enskog rate, so a collision is TC-elastic with probability
    # ~ 1 - exp(-2 omega_E t_c) (either partner); omega_E falls as sqrt(T) while the gas cools, so the initial
    # rate is an upper bound. Allow Poisson noise of 3 sigma on the expected count.
    expected = (1.0 - math.exp(-2.0 * mb.enskog_collision_frequency(nu, 1.0) * tc)) * with_tc.collisions
    assert with_tc.tc_elastic <= expected + 3.0 * math.sqrt(expected) + 1
    for res in (plain, with_tc):
        e = res.energy
        ref_tr, ref_rot = mb.homogeneous_cooling(params, nu, 1.0, 1.0, e["time"])
        energy = e["t_tr"] + e["t_rot"] / 2
        assert np.max(np.abs(energy / (ref_tr + ref_rot / 2) - 1.0)) < ROUGH_RTOL
        assert np.mean(e["t_rot"] / e["t_tr"]) == pytest.approx(np.mean(ref_rot / ref_tr), rel=ROUGH_RTOL)


def test_tc_share_series():
    share = mb.tc_share_series([0, 10, 30, 30], [0, 1, 1, 1])
    assert share[0] != share[0] and share[1] == 0.1 and share[2] == 0.0 and share[3] != share[3]


@pytest.mark.slow
def test_fig6_gas_runs_through_its_collapse_with_tc():
    """The paper's Fig. 6 gas at N = 4096 (r = 0.7, eta = 0.3, I = 1.5, nu = 0.22) with t_c = 1e-4 to 300
    collisions per disk. Checks of what is known: the run passes its would-be collapses and reaches its cap; R
    follows the kinetic theory in collisions per disk over the first 2 (a T_rot snapshot fluctuates by
    sqrt(2/N) = 2.2%: 3 sigma = 7%); the TC share is ~0 while the gas is homogeneous (below 10 x the estimate
    2 omega_E t_c = 1.5e-4 over the first 5 per disk) and grows in clusters; the largest cluster grows; and
    Haff's t^-2 fails: the local exponent d ln T_tr / d ln t late in the run is far from -2 (clustered
    gases cool as ~t^-1)."""
    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(4096, 0.22, seed=0, inertia=1.5)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=300, tc=1e-4,
                                                    snapshots=(1, 300)))
    assert res.status == "max_collisions" and res.would_be_count >= 1
    curves = res.cooling_curves
    early = curves["cpp"] <= 2
    assert np.all(np.abs(curves["ratio"][early] / curves["theory_ratio"][early] - 1) < 0.07)
    homogeneous = curves["cpp"] <= 5
    share_h = res.energy["tc_elastic"][homogeneous][-1] / res.energy["collisions"][homogeneous][-1]
    assert share_h < 10 * 1.5e-4
    late = curves["cpp"] >= 100
    assert np.nanmean(curves["tc_share"][late]) > 10 * max(share_h, 1e-5)
    first, last = res.snapshots
    assert last.largest_cluster_share > 10 * first.largest_cluster_share
    t, temp = curves["time"][late], curves["t_tr"][late]
    exponent = np.polyfit(np.log(t), np.log(temp), 1)[0]
    assert -1.6 < exponent < -0.6, exponent
