"""The 3D whole-cube verification (collapsecli.kernels.many_body3d_dd, collapsecli.core.many_body3d.whole_box):
the double-double engine against an mpmath twin of a small cube, collision for collision; the verdicts of built
scenes (a planar collapse and a deep transient in a gas); the splice; the driver and CLI.

References: the mpmath twin below (brute force over the 27 periodic images at 40 digits, the generic pair time and
rule of collapsecli.core.collision3d); the 2D three-body mpmath runs (a planar triple with spins along z follows the
2D rule bit for bit, DESIGN.md section 6); energy conservation at r = 1.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest

from collapsecli.core.collision3d import collide3d_smooth_twin, collide3d_twin, collision_time3d_twin
from collapsecli.core.many_body3d import whole_box as wb
from collapsecli.core.many_body3d.scene import SphereState, initial_state3d
from collapsecli.core.params import CollisionParams

TWIN_DIGITS = 40
#: The recorded times are the double-double times rounded to float64 (half an ulp) against the exact time rounded
#: (half an ulp): they agree to one ulp; two allow for the conversion by the power-of-two scale (exact) and slack.
TIME_ULPS = 2.0


def mpmath_box_run3d(state: SphereState, params: CollisionParams, collisions: int) -> list:
    """The first ``collisions`` collisions of the periodic cube ``state`` at TWIN_DIGITS digits, found by brute
    force (every pair, each of the 27 images, :func:`collision_time3d_twin` in mpmath): ``[(time, i, j, gap)]``,
    the gap the pair's gap right after the previous collision (inf for the first); the pair that just collided is
    skipped until one of its spheres collides with another (as in the engines)."""
    with mpmath.workdps(TWIN_DIGITS):
        f = mpmath.mpf
        L = f(float(state.box))
        pos = [[f(float(c)) for c in p] for p in state.pos]
        vel = [[f(float(c)) for c in v] for v in state.vel]
        spin = [[f(float(c)) for c in w] for w in state.spin]
        coeffs = params.coefficients(mpmath.mpf)
        images = [(a * L, b * L, c * L) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
        last = [-1] * state.n
        now, out, prev = f(0), [], None
        for _ in range(collisions):
            best, pair = mpmath.inf, None
            for i in range(state.n):
                for j in range(i + 1, state.n):
                    if last[i] == j and last[j] == i:
                        continue
                    dv = tuple(vel[j][k] - vel[i][k] for k in range(3))
                    for o in images:
                        dt = collision_time3d_twin(tuple(pos[j][k] - pos[i][k] + o[k] for k in range(3)), dv)
                        if dt < best:
                            best, pair = dt, (i, j, o)
            if pair is None:
                break
            i, j, o = pair
            gap = math.inf
            if prev is not None:  # at the previous collision: positions then were pos - v (best)
                d = [pos[j][k] - pos[i][k] + o[k] for k in range(3)]
                gap = float(mpmath.sqrt(sum(c * c for c in d)) - 2)
            for p, v in zip(pos, vel):
                for k in range(3):
                    p[k] += v[k] * best
            now += best
            d = [pos[j][k] - pos[i][k] + o[k] for k in range(3)]
            dist = mpmath.sqrt(sum(c * c for c in d))
            n = tuple(c / dist for c in d)
            if params.rotating:
                vi, vj, wi, wj = collide3d_twin(vel[i], vel[j], spin[i], spin[j], n, params, coeffs)
                spin[i], spin[j] = list(wi), list(wj)
            else:
                vi, vj = collide3d_smooth_twin(vel[i], vel[j], n, coeffs[0])
            vel[i], vel[j] = list(vi), list(vj)
            last[i], last[j] = j, i
            prev = now
            out.append((now, i, j, gap))
        return out


def _compare_with_twin(params, collisions):
    """32 spheres, nu = 0.2 (side 8.75: 4 cells per side, the engine's smallest): the same pairs in the same order,
    times within TIME_ULPS ulps, gaps within 1e-25 absolute (double-double positions of a few R, ~1e-31, amplified
    by the collisions in between) plus 2 ulps of float64."""
    state = initial_state3d(32, 0.2, seed=3, q=0.4, rotating=params.rotating)
    twin = mpmath_box_run3d(state, params, collisions)
    box = wb.box_collisions3d(state, params, collisions, anchor=5)
    assert len(twin) == len(box) == collisions
    for (t0, i0, j0, g0), (t1, i1, j1, g1) in zip(twin, box):
        assert (i0, j0) == (i1, j1)
        assert abs(float(t0) - t1) <= TIME_ULPS * np.spacing(float(t0))
        if math.isinf(g0):
            assert math.isinf(g1)
        else:
            assert abs(g0 - g1) <= 1e-25 + 2.0 * np.spacing(g0)


def test_whole_cube_equals_the_mpmath_twin_first_collisions():
    """The first 6 collisions of a rough cube (the fast check; the long one below is slow)."""
    _compare_with_twin(CollisionParams(0.6, 0.3, 0.4), 6)


@pytest.mark.slow
@pytest.mark.parametrize("params", [CollisionParams(0.6, 0.3, 0.4), CollisionParams(0.5, 1.0, 0.4)],
                         ids=["rough", "smooth"])
def test_whole_cube_equals_the_mpmath_twin_collision_for_collision(params):
    """30 collisions (~20 s each in mpmath)."""
    _compare_with_twin(params, 30)


# ------------------------------------------------------------------------------------------- built scenes --
FIG2 = CollisionParams(0.1, 0.05, 1.5)  # the paper's Fig. 2 parameters (q = 1.5 here)
SIDE = 40.0


def planar_triple_in_gas(theta: float, gas: int = 40, seed: int = 5, clear: float = 10.0) -> SphereState:
    """Fig. 2's eigenmode triple at ``theta`` (2D scene from a spectator gap of 1e-3) in the plane z = SIDE/2 of a
    cube of side SIDE, with ``gas`` spheres at least ``clear`` R from all three (random positions, speeds ~0.3 per
    component, spins N(0, 0.3)). The triple's velocities lie in its plane and its spins are zero, so alone it
    follows the 2D three-body dynamics exactly (DESIGN.md section 6)."""
    from collapsecli.core import three_body as tb

    rng = np.random.default_rng(seed)
    scene = tb.eigenmode_scene(FIG2, theta, 1e-3)
    centre = np.full(3, SIDE / 2)
    pos = [np.array([p[0], p[1], 0.0]) + centre for p in scene.x]
    vel = [np.array([u[0], u[1], 0.0]) for u in scene.v]
    while len(pos) < 3 + gas:
        p = rng.uniform(1.5, SIDE - 1.5, 3)
        if all(np.linalg.norm(p - q) > 2.5 for q in pos) and min(np.linalg.norm(p - q) for q in pos[:3]) > clear:
            pos.append(p)
            vel.append(rng.normal(0.0, 0.3, 3))
    spin = np.zeros((len(pos), 3))
    spin[3:] = rng.normal(0.0, 0.3, (gas, 3))
    return SphereState(np.array(pos), np.array(vel), spin, SIDE, 0.0)


def _run(state, params=FIG2, **kw):
    from collapsecli.core.many_body3d import driver as drv

    return drv.simulate3d(params, state, drv.RunSettings3D(max_collisions=3000, chunk_collisions=256, **kw))


def test_a_planar_collapse_in_a_gas_is_verified_real():
    """theta = 84.8 (a collapsing eigenmode of Fig. 2's linear theory) in a gas of 40 spheres: the whole cube in
    double-double follows it below 1e-25 with a settled tail (or to the floor): 'verified collapse', the verdict
    first, and the float64 criterion beside it."""
    res = _run(planar_triple_in_gas(84.8))
    v = res.verification
    assert v is not None and v["verdict"] == "real", v
    assert res.verdict == "verified collapse" and res.verified and res.status == "collapsed"
    assert {v["i"], v["j"]} <= {0, 1, 2} and v["min_gap"] < 1e-25
    s = res.summary()
    assert s["verified"] is True and s["verification"] == "verified collapse"
    assert s["criterion_verdict"].startswith("criterion collapse")


def test_a_deep_transient_in_a_gas_is_a_false_alarm_and_the_run_goes_on():
    """theta = 55: alone and exact the triple follows the cascade to 9.79e-20 and separates (the 80-digit 2D
    three-body run, test_many_body_floor's reference; the planar triple is the 2D one). In the gas: the float64
    criterion fires (its gaps fall below 1e-12), the whole cube calls it a false alarm at about that deepest gap
    (the float64 start at ~1e-9 carries a relative error ~1e-5 of the gap, amplified by the ~20-30 collisions of
    the cascade: 1%), splices, and the run goes on past it."""
    res = _run(planar_triple_in_gas(55.0))
    first = res.verified_triggers[0]
    assert first["verdict"] == "false_alarm", first
    assert {first["i"], first["j"]} <= {0, 1, 2}
    assert first["min_gap"] == pytest.approx(9.79e-20, rel=1e-2)
    assert res.verdict_counts["splices"] >= 1
    assert res.trigger is None or res.trigger["collision"] > first["collision"]
    s = res.summary()
    assert s["false_alarms"] >= 1 and s["criterion_verdict"].startswith("criterion collapse")
    if res.trigger is None:
        assert s["verdict"] == "no collapse" and s["verified"] is False


def test_a_gas_without_trigger_says_no_collapse_by_both():
    """An elastic gas (r = 1): no trigger, verdict and criterion both 'no collapse', nothing verified."""
    res = _run(initial_state3d(64, 0.2, seed=1), CollisionParams(1.0, 0.3, 0.4))
    s = res.summary()
    assert s["verdict"] == s["criterion_verdict"] == "no collapse" and s["verification"] == "none: no trigger"
    assert s["false_alarms"] == 0 and s["splices"] == 0


def test_the_spliced_continuation_conserves_energy_at_r_1():
    """Perfectly rough elastic spheres (r = 1, eta = -1: translational plus rotational energy conserved): 400
    collisions of the whole cube in double-double, its state rounded once to float64 (the splice) and continued
    by the float64 engine for 2000 collisions. The energy after the splice equals the start's to the rounding of
    the state (a few ulps: ENERGY_ULPS per sphere's term, relative), and the float64 continuation keeps it to
    float64 round-off (at most ENERGY_ULPS ulps per collision, a linear bound)."""
    from collapsecli.core.many_body3d.engine import Engine3D

    ENERGY_ULPS = 8.0
    eps = np.finfo(float).eps
    params = CollisionParams(1.0, -1.0, 0.4)
    state = initial_state3d(64, 0.2, seed=2, q=0.4)

    def energy(s):
        return 0.5 * float(np.sum(s.vel ** 2)) + 0.5 * params.I * float(np.sum(s.spin ** 2))

    e0 = energy(state)
    box = wb.Box3D(state, 0, params)
    rec = (np.empty(400), np.empty(400, dtype=np.int64), np.empty(400, dtype=np.int64), np.empty(400))
    code, done, _ = box.advance(0.0, 400, rec, 10 ** 6)
    assert done == 400
    spliced = box.state()
    assert abs(energy(spliced) - e0) <= ENERGY_ULPS * eps * e0
    engine = Engine3D(spliced, params, rescale=False)
    engine.run_chunk(2000, 10 ** 7, 0.0)
    assert engine.collisions == 2000
    assert abs(engine.energy() - e0) <= ENERGY_ULPS * eps * e0 * (1 + 2000)


def test_cli_reports_the_verified_verdict_first_and_refuses_a_verify_gap_below_the_floor(tmp_path, capsys):
    """The built planar collapse as a --state file: `collapse many-body --dim 3` prints 'verified collapse' as its
    verdict (JSON and the table's first row); --verify-gap 1e-30 (below double-double's floor) is one line, exit 2;
    --no-verify gives the criterion's verdict."""
    import json

    from collapsecli.cli.app import main

    state = planar_triple_in_gas(84.8)
    path = tmp_path / "scene.csv"
    cols = state.columns()
    names = list(cols)
    rows = np.column_stack([cols[k] for k in names])
    np.savetxt(path, rows, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    base = ["many-body", "--dim", "3", "--state", str(path), "--r", "0.1", "--eta", "0.05", "--I", "1.5",
            "--max-collisions", "3000"]

    def run(args):
        capsys.readouterr()
        try:
            code = main(args)
        except SystemExit as exc:
            code = exc.code
        out, err = capsys.readouterr()
        return code, out, err

    code, out, err = run(base + ["--format", "json"])
    assert code == 0, err
    summary = json.loads(out)
    assert summary["verdict"] == "verified collapse" and summary["verified"] is True
    assert summary["verified_verdict"] == "real" and summary["verify_min_gap"] < 1e-25
    code, out, err = run(base + ["--verify-gap", "1e-30"])
    assert code == 2 and err.strip().startswith("collapse: error:") and "--verify-gap" in err
    code, out, err = run(base + ["--no-verify", "--format", "json"])
    assert code == 0, err
    summary = json.loads(out)
    assert "unverified" in summary["verdict"] and summary["verified"] is False


@pytest.mark.jit
def test_the_documented_3d_collapse_is_verified(capsys):
    """docs/many_body_3d.md: N = 1000, r = 0.3, smooth, seed 0 - the criterion fires at collision 129,249 and the
    whole cube follows the cascade to the double-double floor: a verified collapse (~1 s compiled; 129,250
    float64 collisions, too many without the JIT)."""
    import json

    from collapsecli.cli.app import main

    with pytest.raises(SystemExit) as exc:
        main(["many-body", "--dim", "3", "--n", "1000", "--r", "0.3", "--eta", "1", "--max-cpp", "2000", "--format",
              "json"])
    out, err = capsys.readouterr()
    assert exc.value.code == 0, err
    s = json.loads(out)
    assert s["verdict"] == "verified collapse" and s["verify_status"] == "floor", s["verify_reason"]
    assert s["trigger_collision"] == 129249 and s["verify_min_gap"] < 1e-28
    assert s["false_alarms"] == 0 and s["line_spheres"] >= 3


def test_a_trigger_past_the_work_cap_is_undecided_and_recorded():
    """The planar collapse with a work cap of 0.1 collisions per sphere (4 collisions of the cube, fewer than its
    cascade needs): the trigger is undecided by the cap (said so), recorded, and the run is not called a collapse
    nor 'no collapse'; the same cap gives the same record on a second run (a work cap, not a clock)."""
    first, again = (_run(planar_triple_in_gas(84.8), verify_collisions_per_sphere=0.1) for _ in range(2))
    v = first.verified_triggers[0]
    assert v["verdict"] == "undecided" and v["status"] == "max_collisions" and v["box_collisions"] == 4
    assert "work cap of 4 collisions" in v["reason"]
    assert first.verdict == "undecided" and not first.verified
    assert [(t["collision"], t["status"], t["min_gap"]) for t in first.verified_triggers] == \
        [(t["collision"], t["status"], t["min_gap"]) for t in again.verified_triggers]
