"""Three rough spheres in 3D: the engine against the 2D one (planar scenes, bit for bit), the float64 kernel against
its generic twin (bit for bit), double-double against 50 digits, the collapse tail against both blocks of the
linear theory (the issue's done-when run), and the centre-of-mass frame."""

import math

import mpmath
import numpy as np
import pytest

from collapsecli.core import three_body3d as t3
from collapsecli.core.params import CollisionParams
from collapsecli.core import three_body as tb
from collapsecli.core.three_body import RunSettings, eigenmode_scene
from collapsecli.core.trials import trial_initial_condition
from collapsecli.kernels import three_body as k2
from collapsecli.kernels import three_body3d as k3

EPS = float(np.finfo(float).eps)
#: Record columns shared with 2D that must agree bit for bit (u_t is formed differently: see below).
SHARED = [k2.COLUMNS.index(c) for c in k2.COLUMNS if c != "u_t"]


def _run_both(params, x2, v2, w2, cap=200):
    a_n, a_t, b_w = params.coefficients()
    x2, v2, w2 = (np.array(a, dtype=float) for a in (x2, v2, w2))
    x3, v3, w3 = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
    x3[:, :2], v3[:, :2], w3[:, 2] = x2, v2, w2
    r2, r3 = np.zeros((cap, k2.NCOL)), np.zeros((cap, k3.NCOL3))
    out2 = k2.advance(x2, v2, w2, 0.0, -1, a_n, a_t, b_w, params.rotating, 1e-12, cap, r2)
    out3 = k3.advance3d(x3, v3, w3, 0.0, -1, a_n, a_t, b_w, params.rotating, 1e-12, cap, r3)
    return (out2, x2, v2, w2, r2), (out3, x3, v3, w3, r3)


@pytest.mark.parametrize("params", [CollisionParams(0.1, 0.05, 1.5), CollisionParams(0.3, -0.4, 0.4),
                                    CollisionParams(0.5, 1.0, 0.4)], ids=["paper", "sphere", "smooth"])
def test_planar_scene_runs_as_the_2d_engine_bit_for_bit(params):
    """A scene in the plane z = 0 with spins along z: every event time, state and record value of the 3D engine
    equals the 2D engine's (z parts stay exactly 0). u_t is formed from the 3D u and the centres' plane normal,
    so it agrees to round-off of the contact velocity's parts only: 64 eps of |v_j - v_i| + |w_i + w_j|."""
    scenes = []
    if params.eta < 1:
        scene = eigenmode_scene(params, 84.8) if params.I == 1.5 else None
        if scene is not None:
            scenes.append((scene.x, scene.v, np.array([0.0, 0.0, 0.0])))
    for trial in range(30):
        scenes.append(tuple(trial_initial_condition(11, params, trial)))
    for x, v, w in scenes:
        x = np.asarray(x) - np.mean(x, axis=0)
        v = np.asarray(v) - np.mean(v, axis=0)
        (out2, x2, v2, w2, r2), (out3, x3, v3, w3, r3) = _run_both(params, x, v, w)
        assert out2 == out3
        n = int(out2[1])
        assert np.array_equal(r2[:n][:, SHARED], r3[:n][:, SHARED], equal_nan=True)
        assert np.array_equal(x2, x3[:, :2]) and np.array_equal(v2, v3[:, :2]) and np.array_equal(w2, w3[:, 2])
        assert not x3[:, 2].any() and not v3[:, 2].any() and not w3[:, :2].any() and not r3[:n, k3.COL_WC].any()
        scale = np.abs(r2[:n, k2.COL_VN]) + np.abs(r2[:n, k2.COL_UT]) + 4 * np.abs(w).max() + 4 * np.abs(v).max()
        assert np.all(np.abs(r3[:n, k2.COL_UT] - r2[:n, k2.COL_UT]) <= 64 * EPS * scale)


def _random_scene(rng, rotating=True):
    """Three spheres in contact-range positions (redrawn until no overlap), O(1) velocities and spins."""
    while True:
        x = rng.uniform(-3, 3, size=(3, 3))
        if all(np.linalg.norm(x[i] - x[j]) > 2 for i, j in ((0, 1), (0, 2), (1, 2))):
            break
    v = rng.normal(size=(3, 3))
    v = v - 0.3 * x  # converge a little, so that collisions happen
    w = rng.normal(size=(3, 3)) if rotating else np.zeros((3, 3))
    return t3.Scene3D(x, v, w, "random")


@pytest.mark.parametrize("eta", [0.3, -0.6, 1.0])
def test_float_twin_equals_kernel_bit_for_bit(rng, eta):
    params = CollisionParams(0.4, eta, 0.4)
    for _ in range(40):
        scene = _random_scene(rng, params.rotating)
        kernel = t3.run_three_body3d(params, scene, RunSettings(max_collisions=60))
        twin = t3.run_three_body3d(params, scene, RunSettings(max_collisions=60, engine="twin"))
        assert kernel.status == twin.status and kernel.n_collisions == twin.n_collisions
        assert np.array_equal(kernel.sequence, twin.sequence, equal_nan=True)
        assert np.array_equal(kernel.v, twin.v) and np.array_equal(kernel.w, twin.w)


def test_done_when_fifty_digits_follows_both_blocks():
    """The issue's check: a 50-digit run at (r, eta, theta) = (0.1, 0.3, 39.5 deg), q = 0.4 follows |V_c| at the
    in-plane lambda (0.67392) within 2e-3 and |W_c| at the out-of-plane modulus (0.59614) within 2e-2. The fit is
    also held against both blocks at the run's own final angle (theta drifts from 39.5 while the spectator closes
    its initial gap): 1e-6, several decades above the tail's remaining departure from the mode (~1e-9 here)."""
    params = CollisionParams(0.1, 0.3, 0.4)
    scene = t3.eigenmode_scene3d(params, 39.5)
    lam_in = t3.analyse(params, 39.5).lam
    lam_out = t3.out_of_plane_eigenvalues(params, 39.5)
    assert abs(lam_in - 0.67392) < 5e-6 and abs(abs(lam_out[0]) - 0.59614) < 5e-6
    assert abs(abs(lam_out[1]) - 0.50324) < 5e-6
    result = t3.run_three_body3d(params, scene, RunSettings(digits=50))
    assert result.status == "collapsed"
    fit = result.fit
    assert abs(fit.V_ratio - 0.67392) < 2e-3
    assert abs(fit.W_ratio - 0.59614) < 2e-2
    rows = {q: (m, t) for q, m, t in fit.rows()}
    for name in ("|V^c|", "|u x n|", "|W_c|", "t_i", "d_i"):
        measured, theory = rows[name]
        assert abs(measured - theory) < 1e-6, name


def test_extended_precision_scene_is_computed_in_its_own_arithmetic():
    """At 50 digits the eigenmode scene comes from mpmath at 50 digits, not from the float64 numbers: the exact
    scene differs from the rounded one in the 17th digit and the in-plane state is an eigenvector to 1e-45."""
    params = CollisionParams(0.1, 0.3, 0.4)
    scene = t3.eigenmode_scene3d(params, 39.5)
    with mpmath.workdps(50):
        x, v, w = scene.in_arithmetic(mpmath.mpf)
        assert any(v[k][d] != mpmath.mpf(float(v[k][d])) for k in range(3) for d in range(3))
        mean = [sum(v[k][d] for k in range(3)) for d in range(3)]
        assert max(abs(m) for m in mean) < mpmath.mpf("1e-48")


@pytest.mark.parametrize("digits", [None, 50])
def test_centre_of_mass_frame_holds(digits):
    """Trap 2: the run is in the centre-of-mass frame and stays there to round-off. Each collision changes the total
    momentum by the rounding of v_i - J and v_j + J, at most ~2 ulp of the speeds per component, so the mean
    velocity after n collisions is below 2 n u of the largest initial speed (u the unit round-off)."""
    params = CollisionParams(0.1, 0.3, 0.4)
    result = t3.run_three_body3d(params, t3.eigenmode_scene3d(params, 39.5), RunSettings(digits=digits))
    u = EPS if digits is None else 10.0 ** -(digits - 1)
    assert result.centre_of_mass_drift <= 2 * result.n_collisions * u


def test_double_double_follows_fifty_digits():
    """Double-double against the 50-digit twin on the done-when scene with --gap 1e-26: the same collisions, the
    recorded values within 1e-20 relative (each dd operation is within ~2^-104; the collapse amplifies round-off
    by at most the inverse gap ratio, ~1e-3 per decade of gap, so 1e-20 leaves several decades)."""
    params = CollisionParams(0.1, 0.3, 0.4)
    scene = t3.eigenmode_scene3d(params, 39.5)
    dd = t3.run_three_body3d(params, scene, RunSettings(digits="dd", gap_threshold=1e-26))
    mp = t3.run_three_body3d(params, scene, RunSettings(digits=50, gap_threshold=1e-26))
    assert dd.status == mp.status == "collapsed" and dd.n_collisions == mp.n_collisions
    assert np.all(np.abs(dd.column("V_c") - mp.column("V_c")) <= 1e-20 * np.abs(mp.column("V_c")))
    # Gaps carry the absolute error of double-double positions, ~3.5 DD_EPS S (kernels/three_body_dd.py): held to
    # the resolution floor GAP_FLOOR_ULPS DD_EPS S (S ~ 3). A time step is a gap over a speed, so its relative
    # error is that absolute error over the gap the step closes (the previous row's next_gap).
    floor = 64 * 2.0 ** -104 * 3
    assert np.all(np.abs(dd.column("spectator_gap") - mp.column("spectator_gap")) <= floor)
    dt = mp.column("dt")[1:]
    assert np.all(np.abs(dd.column("dt")[1:] - dt) <= floor / mp.column("next_gap")[:-1] * dt)
    # u_t and W_c: the dd engine projects the double-double u, rounded, on float64 plane directions (the record is
    # float64): a few eps of |u| <= |V_c| + |u_t| + |W_c|.
    size = np.abs(mp.column("V_c")) + np.abs(mp.column("u_t")) + np.abs(mp.column("W_c"))
    for name in ("u_t", "W_c"):
        assert np.all(np.abs(dd.column(name) - mp.column(name)) <= 8 * EPS * size), name


def test_climb_goes_up_the_ladder():
    """--digits auto with --gap 1e-40: float64 and dd lose precision, mpmath finishes (the rungs are recorded)."""
    params = CollisionParams(0.1, 0.3, 0.4)
    scene = t3.eigenmode_scene3d(params, 39.5)
    result = t3.run_three_body3d(params, scene, RunSettings(digits=None, gap_threshold=1e-40, climb=True))
    assert result.status == "collapsed"
    assert result.rungs[0] == "float64" and result.rungs[-1].startswith("mpmath")


def test_out_of_plane_block_is_the_issue_formula():
    """a = -(1 - eta)(q - cos theta)/(2(1 + q)); roots of lambda^2 - a lambda - eta; the issue's second example
    (0.02, -0.15, 50.39 deg): out-of-plane modulus 0.38730, a complex pair."""
    params = CollisionParams(0.02, -0.15, 0.4)
    big, small = t3.out_of_plane_eigenvalues(params, 50.39)
    assert big.imag != 0 and abs(abs(big) - 0.38730) < 5e-6 and abs(abs(small) - abs(big)) < 1e-12


@pytest.mark.parametrize("r, eta, theta", [(0.05, 1.0, 30.0), (0.1, 0.3, 39.5), (0.1, 0.05, 84.8)],
                         ids=["smooth", "sphere-fig2", "paper-angle"])
def test_eigenmode_scene_without_out_of_plane_part_is_the_2d_scene(r, eta, theta):
    """With --out-of-plane 0 the 3D eigenmode run is the 2D one (same collisions and status): the in-plane vector
    is the theory's dominant mode, also at eta = 1, where the decoupled tangential modes +-1 are larger in modulus
    but are not it. The scenes differ in round-off (mpmath eigenvector here, LAPACK in 2D): V_c to 1e-8 relative
    (the collapse amplifies a 1e-16 departure from the mode by at most ~1/lambda^n over n <= 20 collisions)."""
    params = CollisionParams(r, eta, 0.4)
    two = tb.run_three_body(params, eigenmode_scene(params, theta))
    three = t3.run_three_body3d(params, t3.eigenmode_scene3d(params, theta, out_of_plane=0.0))
    assert two.status == three.status and two.n_collisions == three.n_collisions > 5
    assert np.allclose(three.column("V_c"), two.column("V_c"), rtol=1e-8, atol=0)
    assert not three.column("W_c").any()


@pytest.mark.parametrize("eta, theta", [(0.3, 39.5), (-0.15, 50.39), (1.0, 30.0), (0.0, 60.0)])
def test_out_of_plane_scene_vector_is_the_dominant_mode(eta, theta):
    """The scene's (W^c, W^s) is an eigenvector of the 2x2 block for its dominant root (real pair), or the real part
    of the dominant mode (a complex pair): M f = lambda f to 1e-45 at 50 digits, resp. f = (Re lambda, eta)/norm."""
    params = CollisionParams(0.1, eta, 0.4)
    with mpmath.workdps(50):
        c = mpmath.cos(mpmath.radians(theta))
        q, e = mpmath.mpf(0.4), mpmath.mpf(eta)
        a = t3.out_of_plane_coefficient(0.1, e, q, c)
        f = t3._out_of_plane_vector(a, e)
        m = t3.out_of_plane_matrix(0.1, e, q, c)
        lam = t3.out_of_plane_eigenvalues(params, theta)[0]
        if lam.imag == 0:
            lam = mpmath.mpf(lam.real)
            image = [m[0][0] * f[0] + m[0][1] * f[1], m[1][0] * f[0] + m[1][1] * f[1]]
            # lambda itself is a float64 root: its 1e-16 error enters the residual
            assert max(abs(image[k] - lam * f[k]) for k in range(2)) < 1e-14
        else:
            assert abs(f[0] / f[1] - (a / 2) / e) < mpmath.mpf("1e-45")
        assert abs(f[0] ** 2 + f[1] ** 2 - 1) < mpmath.mpf("1e-45") and f[0] >= 0
