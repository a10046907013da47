"""Many-body physics: conservation laws, the Enskog collision rate, no overlaps, homogeneous cooling (Haff)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli.core import many_body as mb
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import many_body as mbk

pytestmark = pytest.mark.jit  # 10^5 - 10^7 collisions: compiled kernels only

#: Energy of an elastic run (r = 1, eta = +-1) is conserved to this relative accuracy over >= 10^6 collisions
#: (the issue's requirement). Each collision changes E by round-off of a few ulp (random signs), so the drift
#: after 10^6 collisions is ~ sqrt(10^6) * 1e-16 ~ 1e-13; 1e-10 is the required bound, not a fitted one.
ENERGY_RTOL = 1e-10
#: Total momentum (zero at the start) stays at round-off: |P| / (N v_rms) below this; a collision conserves
#: momentum up to one ulp of the velocities, and these errors add up like a random walk.
MOMENTUM_TOL = 1e-12
#: Collision frequency against Enskog with Henderson's g(2) (the issue's 2%). Henderson's contact value is
#: good to ~0.3% at nu = 0.22 and the statistical error of 10^6 collisions is ~0.1%.
ENSKOG_RTOL = 0.02
#: Smooth inelastic gas, first collisions: ln T falls by (1 - r^2)/2 per collision per disk in a homogeneous
#: Maxwellian gas. At r = 0.9 the homogeneous cooling state's velocity distribution deviates from a Maxwellian
#: by a Sonine coefficient a2 ~ 0.01 (van Noije & Ernst 1998), which changes the cooling rate by ~ a2; velocity
#: correlations build up over tens of collisions per disk. 3% covers both for the first 20 collisions per disk.
COOLING_RTOL = 0.03
#: Haff's law T(t) = T0 / (1 + t / t_H)^2 over the first ~2 t_H: errors of the rate (Henderson, ~0.3%) and of the
#: cooling per collision (~ a2 ~ 1%) enter t_H; 3% of T covers them.
HAFF_RTOL = 0.03

#: Time-averaged T_rot / T_tr of the elastic perfectly rough gas. A snapshot of I sum w^2 / N fluctuates by
#: sqrt(2/N) = 4.4% at N = 1024 (chi-square with N degrees of freedom, exchanged with translation); the 45
#: snapshots 2 x 10^4 collisions (40 per disk) apart are nearly independent, so the mean has sigma ~ 0.7%;
#: 3% is four sigma.
EQUIPARTITION_TOL = 0.03
#: Rough inelastic disks against the homogeneous-cooling equations (molecular chaos, Maxwellian, spins
#: uncorrelated with velocities). These approximations are known to fail slowly: translation-rotation
#: correlations (Brilliantov et al., PRL 98, 128001 (2007)) and, at nu = 0.22, ring collisions; at nu = 0.05
#: the first 8 collisions per disk agree to ~2% (measured with N = 4096), so 4% is the bound for N = 2048.
ROUGH_RTOL = 0.04

N = 1024
ELASTIC_COLLISIONS = 1_000_000


def _elastic_run(eta, collisions, seed=1, chunks=50):
    params = CollisionParams(1.0, eta, 1.5)
    state = mb.initial_state(N, 0.22, seed=seed, inertia=1.5, rotating=params.rotating)
    eng = mb.Engine(state, params, rescale=False)
    e0 = eng.energy()
    v_rms = math.sqrt(2.0)
    worst_gap = math.inf
    worst_energy = 0.0
    worst_p = 0.0
    per_chunk = collisions // chunks
    times, counts, temps, ratios = [], [], [], []
    for _ in range(chunks):
        code = eng.run_chunk(per_chunk, 100 * per_chunk + 10 * N, 1e-300)
        assert code == 0
        worst_gap = min(worst_gap, eng.min_gap())
        worst_energy = max(worst_energy, abs(eng.energy() / e0 - 1.0))
        px, py = eng.momentum()
        worst_p = max(worst_p, math.hypot(px, py) / (N * v_rms))
        times.append(eng.time)
        counts.append(eng.collisions)
        t_tr, t_rot = eng.temperatures()
        temps.append(t_tr)
        ratios.append(t_rot / t_tr)
    return (eng, worst_energy, worst_p, worst_gap, np.array(times), np.array(counts), np.array(temps),
            np.array(ratios))


@pytest.mark.parametrize("eta", [1.0, -1.0], ids=["smooth", "perfectly-rough"])
def test_elastic_conservation_and_enskog_rate(eta):
    eng, d_energy, d_p, min_gap, times, counts, temps, ratios = _elastic_run(eta, ELASTIC_COLLISIONS)
    assert eng.collisions >= ELASTIC_COLLISIONS
    assert d_energy < ENERGY_RTOL
    assert d_p < MOMENTUM_TOL
    # no overlaps ever: at every chunk end nothing overlaps beyond round-off, and every contact was exact
    assert min_gap > -mbk.CONTACT_TOLERANCE
    assert eng.clock[mbk.F_WORST_CONTACT] < mbk.CONTACT_TOLERANCE
    # collision rate after the first tenth (equilibration of the RSA start) against Enskog
    start = len(times) // 10
    freq = 2.0 * (counts[-1] - counts[start]) / N / (times[-1] - times[start])
    t_tr = float(np.mean(temps[start:]))
    assert freq == pytest.approx(mb.enskog_collision_frequency(0.22, t_tr), rel=ENSKOG_RTOL)
    if eta == -1.0:  # equipartition between translation and rotation, on time average
        assert float(np.mean(ratios[start:])) == pytest.approx(1.0, abs=EQUIPARTITION_TOL)


@pytest.mark.slow
@pytest.mark.parametrize("eta", [1.0, -1.0], ids=["smooth", "perfectly-rough"])
def test_elastic_conservation_long(eta):
    eng, d_energy, d_p, min_gap, *_ = _elastic_run(eta, 10 * ELASTIC_COLLISIONS, seed=2, chunks=100)
    assert d_energy < ENERGY_RTOL and d_p < MOMENTUM_TOL and min_gap > -mbk.CONTACT_TOLERANCE


def test_inelastic_smooth_cooling_per_collision_and_haff():
    r = 0.9
    params = CollisionParams(r, 1.0)
    state = mb.initial_state(N, 0.22, seed=3, rotating=False)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=20.0, chunk_collisions=128))
    assert res.status == "max_collisions"
    e = res.energy
    cpp, t_tr, t = e["collisions_per_particle"], e["t_tr"], e["time"]
    # cooling per collision: ln T = -(1 - r^2)/2 c
    slope = np.polyfit(cpp, np.log(t_tr), 1)[0]
    assert slope == pytest.approx(-(1 - r * r) / 2, rel=COOLING_RTOL)
    # Haff's law in time
    ref, _ = mb.homogeneous_cooling(params, 0.22, 1.0, 0.0, t)
    assert np.max(np.abs(t_tr / ref - 1.0)) < HAFF_RTOL
    # energy only decreases
    assert np.all(np.diff(t_tr) <= 0)


@pytest.mark.parametrize("eta", [0.5, -0.5])
def test_rough_inelastic_early_cooling_follows_homogeneous_theory(eta):
    params = CollisionParams(0.9, eta, 1.5)
    state = mb.initial_state(2048, 0.05, seed=4, inertia=1.5)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=8.0, chunk_collisions=256))
    e = res.energy
    ref_tr, ref_rot = mb.homogeneous_cooling(params, 0.05, 1.0, 1.0, e["time"])
    # Snapshots of T_rot (and T_tr) fluctuate by sqrt(2/N) ~ 3% as energy is exchanged between translation and
    # rotation; the total energy does not, so it is held point by point and the partition on average.
    energy = e["t_tr"] + e["t_rot"] / 2
    assert np.max(np.abs(energy / (ref_tr + ref_rot / 2) - 1.0)) < ROUGH_RTOL
    assert np.mean(e["t_rot"] / e["t_tr"]) == pytest.approx(np.mean(ref_rot / ref_tr), rel=ROUGH_RTOL)
    assert energy[-1] < 0.5 * energy[0]  # and it does cool substantially: the check is not trivially met


def test_collapse_of_the_paper_run_is_confirmed():
    """Fig. 6's parameters: N = 1024, r = 0.7, eta = 0.3, I = 1.5, nu = 0.22 collapse (confirmed by the float64
    criterion; the verification is tested in test_many_body_verify.py)."""
    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(N, 0.22, seed=0, inertia=1.5)
    res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=5000, verify=False))
    assert res.status == "collapsed" and res.verdict == "confirmed collapse"
    assert res.trigger["gap"] < mb.DEFAULT_THRESHOLD
    assert res.worst_contact_gap < mbk.CONTACT_TOLERANCE
    assert 2 <= res.line.disks.size <= 400 and 2 <= res.line.chain.size <= res.line.cluster.size
    assert res.state.n == N
    mb.check_state(res.state)  # the final state, a collapsing cluster of near-touching disks, has no overlap


def test_elastic_gas_raises_only_false_alarms():
    """r = 1 never collapses; with a coarse threshold the raw criterion fires, the verification rejects it.

    The threshold is 1e-5, not coarser: every trigger is verified, at most MAX_VERIFICATIONS per run, and an elastic
    gas meets a gap below g at a rate ~ g (1e-3 fires about once per 4 collisions here: ~12,500 triggers in 100
    collisions per disk, past the cap, so the run would end undecided by that cap)."""
    params = CollisionParams(1.0, 1.0)
    state = mb.initial_state(N, 0.22, seed=5, rotating=False)
    res = mb.simulate(params, state, mb.RunSettings(threshold=1e-5, max_collisions_per_particle=100))
    assert res.status == "max_collisions" and res.verdict == "no collapse"
    assert len(res.false_alarms) > 0
