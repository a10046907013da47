"""The 3D gas against its references (issue 25, "Done when"): conservation and the Enskog-Carnahan-Starling
collision rate of elastic smooth spheres, equipartition of elastic perfectly rough spheres, and homogeneous cooling
of rough inelastic spheres against the Huthmann-Zippelius theory (R* and T_tr(t))."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli.core.many_body3d import kinetic as kin
from collapsecli.core.many_body3d.driver import RunSettings3D, simulate3d
from collapsecli.core.many_body3d.engine import Engine3D
from collapsecli.core.many_body3d.scene import initial_state3d
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import many_body3d as k3

pytestmark = pytest.mark.jit  # 10^6 collisions and more: compiled kernels only

N = 4096
NU = 0.2
#: The issue's bound on the relative change of the conserved energy over 2e6 collisions. Each collision changes it
#: by a few ulp with random signs: ~sqrt(2e6) * 1e-16 ~ 1e-13 expected.
ENERGY_RTOL = 1e-9
#: The issue's 3% on 2C/(N t) against Enskog-CS. Carnahan-Starling is good to ~0.1% at nu = 0.2 (Enskog is then
#: exact in equilibrium up to velocity correlations, ~1% at this density); the statistical error of 1.8e6
#: collisions is 0.1%.
ENSKOG_RTOL = 0.03
#: R = T_rot / T_tr of the elastic perfectly rough gas, time-averaged, within the issue's 3% of 1. A snapshot of
#: T_rot fluctuates by sqrt(2/(3N)) = 1.3% at N = 4096; the mean over 40 snapshots 1e5 collisions apart is ~0.3%.
EQUIPARTITION_TOL = 0.03
#: R of the homogeneous cooling state against R* within the issue's 8% (the theory neglects translation-rotation
#: correlations, known to move R by a few per cent: Brilliantov et al., PRL 98, 128001 (2007)).
HCS_RATIO_RTOL = 0.08
ELASTIC_COLLISIONS = 2_000_000
CHUNKS = 40


def _elastic(eta, seed):
    params = CollisionParams(1.0, eta, 0.4)
    eng = Engine3D(initial_state3d(N, NU, seed=seed, q=0.4, rotating=params.rotating), params, rescale=False)
    e0 = eng.energy()
    rows = []
    for _ in range(CHUNKS):
        assert eng.run_chunk(ELASTIC_COLLISIONS // CHUNKS, 10 ** 9, 1e-300) == 0
        t_tr, t_rot = eng.temperatures()
        rows.append((eng.time, eng.collisions, t_tr, t_rot, abs(eng.energy() / e0 - 1.0), eng.min_gap()))
    return eng, np.array(rows)


def test_elastic_smooth_spheres_conserve_energy_and_collide_at_the_enskog_rate():
    eng, rows = _elastic(1.0, 1)
    assert eng.collisions == ELASTIC_COLLISIONS
    drift = rows[:, 4].max()
    assert drift < ENERGY_RTOL
    assert rows[:, 5].min() > -k3.CONTACT_TOLERANCE and eng.clock[k3.F_WORST_CONTACT] < k3.CONTACT_TOLERANCE
    start = CHUNKS // 10  # after the random-sequential-addition start has equilibrated
    freq = 2.0 * (rows[-1, 1] - rows[start, 1]) / N / (rows[-1, 0] - rows[start, 0])
    want = kin.enskog_collision_frequency3d(NU, float(rows[start:, 2].mean()))
    print(f"\nsmooth elastic N={N}: max |dT_tr/T_tr| = {drift:.3g}; 2C/(Nt) = {freq:.6g}, Enskog-CS {want:.6g}, "
          f"ratio {freq / want:.7f}")
    assert freq == pytest.approx(want, rel=ENSKOG_RTOL)


def test_elastic_rough_spheres_conserve_energy_and_equipartition():
    eng, rows = _elastic(-1.0, 2)
    drift = rows[:, 4].max()
    assert drift < ENERGY_RTOL
    start = CHUNKS // 10
    ratios = rows[start:, 3] / rows[start:, 2]
    ratio = float(np.mean(ratios))
    print(f"\nrough elastic N={N}: max |d(T_tr + T_rot)| rel = {drift:.3g}; <R> = {ratio:.7f}, snapshots "
          f"{ratios.min():.4f}..{ratios.max():.4f}")
    assert ratio == pytest.approx(1.0, abs=EQUIPARTITION_TOL)


#: Homogeneous cooling, r = 0.9, eta = 0, nu = 0.1, N = 4096 (the issue's run), against the theory (Enskog-CS
#: collision rate, Huthmann-Zippelius cooling, both temperatures from the run's first sample). At this dissipation
#: the homogeneous state is unstable (clustering and shear modes): measured, T_tr leaves the theory by 5% at
#: ~13 and by 10% at ~23 collisions per sphere, and R then falls away from R* (0.47 at 40, 0.15 at 100).
#: The window where R is judged: from the theory's own relaxation (its R(t) within RELAXED of R*) to the onset of
#: clustering (the last sample with T_tr within CLUSTER_ONSET of the theory). Both bounds are read off the run and
#: the theory, none is fitted to the measured R.
HCS_CPP = 40.0
RELAXED = 0.03
CLUSTER_ONSET = 0.10
#: T_tr follows the theory to this accuracy over the first HOMOGENEOUS_CPP collisions per sphere (measured 1.3% at
#: 5 and 4% at 10: the Maxwellian closure neglects the Sonine correction and the translation-rotation
#: correlations, each worth a few per cent in the cooling rate).
HOMOGENEOUS_CPP = 10.0
HOMOGENEOUS_T_RTOL = 0.05


def test_homogeneous_cooling_ratio_and_temperature():
    params = CollisionParams(0.9, 0.0, 0.4)
    res = simulate3d(params, initial_state3d(N, 0.1, seed=3, q=0.4),
                     RunSettings3D(max_collisions_per_particle=HCS_CPP))
    assert res.status == "max_collisions"
    e = res.energy
    cpp, ratio = e["collisions_per_particle"], e["ratio"]
    ref = res.cooling_reference
    r_star = kin.asymptotic_ratio3d(params)
    t_dev = np.abs(e["t_tr"] / ref["t_tr"] - 1.0)
    start = int(np.argmax(np.abs(ref["t_rot"] / ref["t_tr"] / r_star - 1.0) < RELAXED))
    end = int(np.nonzero(t_dev < CLUSTER_ONSET)[0].max())
    assert end > start + 5  # a window of samples exists
    measured = float(np.mean(ratio[start:end + 1]))
    early = cpp <= HOMOGENEOUS_CPP
    print(f"\nHCS N={N}, nu=0.1, r=0.9, eta=0: <R> over cpp {cpp[start]:.1f}..{cpp[end]:.1f} = {measured:.4f}, "
          f"R* = {r_star:.4f} ({measured / r_star - 1:+.2%}); max |T_tr/theory - 1| to cpp {HOMOGENEOUS_CPP:g} = "
          f"{t_dev[early].max():.3g}; T_tr fell {math.log10(e['t_tr'][0] / e['t_tr'][-1]):.2f} decades; "
          f"R at cpp {cpp[-1]:.0f} = {ratio[-1]:.4f}")
    assert measured == pytest.approx(r_star, rel=HCS_RATIO_RTOL)
    assert t_dev[early].max() < HOMOGENEOUS_T_RTOL


#: A smaller cube stays homogeneous longer (the clustering and shear modes need room: the box of N = 512 at
#: nu = 0.1 is 27.8 radii, half the side of N = 4096): there R settles at R* and stays. Averaged over 4 seeds and
#: 20-50 collisions per sphere (after the theory's relaxation, before any trend), within the issue's 8%.
SMALL_N = 512
SMALL_SEEDS = 4


def test_homogeneous_cooling_ratio_settles_at_r_star_in_a_small_cube():
    params = CollisionParams(0.9, 0.0, 0.4)
    means = []
    for seed in range(SMALL_SEEDS):
        res = simulate3d(params, initial_state3d(SMALL_N, 0.1, seed=seed, q=0.4),
                         RunSettings3D(max_collisions_per_particle=50.0))
        e = res.energy
        window = (e["collisions_per_particle"] >= 20.0) & (e["collisions_per_particle"] <= 50.0)
        means.append(float(np.mean(e["ratio"][window])))
    measured = float(np.mean(means))
    r_star = kin.asymptotic_ratio3d(params)
    print(f"\nHCS N={SMALL_N}, nu=0.1: <R> over cpp 20..50, {SMALL_SEEDS} seeds = {measured:.4f} "
          f"(seeds {', '.join(f'{m:.4f}' for m in means)}), R* = {r_star:.4f} ({measured / r_star - 1:+.2%})")
    assert measured == pytest.approx(r_star, rel=HCS_RATIO_RTOL)


#: A long cooling run (DESIGN.md section 6, second 3D trap): r = 0.5, eta = 0.5 with the TC model (t_c = 1e-4)
#: so that it goes on through collapse, 2000 collisions per sphere: T_tr falls by more than LONG_DECADES decades.
#: The rounding residual of the total momentum then outgrows COM_GUARD v_rms (measured: the first removal near
#: 1e-14 of the initial temperature, two by 1e-38); each removal leaves round-off, so at the end the drift is
#: below the guard but for the few collisions since the last re-origin (a factor 2 covers them).
LONG_DECADES = 30.0


def test_long_cooling_run_keeps_its_centre_of_mass_at_rest():
    params = CollisionParams(0.5, 0.5, 0.4)
    res = simulate3d(params, initial_state3d(1000, 0.2, seed=0, q=0.4),
                     RunSettings3D(max_collisions_per_particle=2000.0, tc=1e-4))
    assert res.status == "max_collisions"
    e = res.energy
    decades = math.log10(e["t_tr"][0] / e["t_tr"][-1])
    vel = res.state.vel
    drift = float(np.linalg.norm(vel.mean(axis=0)) / math.sqrt(np.mean(np.sum(vel * vel, axis=1))))
    print(f"\nlong cooling: {decades:.1f} decades of T_tr, {res.counts['com_drift_removals']} centre-of-mass "
          f"removals, final |V|/v_rms = {drift:.3g}, {len(res.passed_triggers)} criterion triggers passed (TC)")
    assert decades > LONG_DECADES
    assert res.counts["com_drift_removals"] >= 1
    assert drift < 2.0 * k3.COM_GUARD
