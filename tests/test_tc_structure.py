"""Structure of a cooling gas: clusters (kernel against the all-pairs twin), S(k) against closed forms, the
vorticity of a rigid rotation, and the kinetic-theory ratio R* against its fixed-point definition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from collapsecli.core import many_body as mb
from collapsecli.core.many_body import structure as st
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams


def test_cluster_labels_match_the_all_pairs_twin(rng):
    for n, nu, gap in ((200, 0.22, st.CLUSTER_GAP), (300, 0.4, 0.3), (50, 0.05, 1.0), (12, 0.3, 0.5)):
        state = mb.initial_state(n, nu, seed=int(rng.integers(1000)))
        for threshold in (gap, 0.0, 3.0):
            fast = st.cluster_labels(state.x, state.y, state.box, threshold)
            slow = st.cluster_labels_twin(state.x, state.y, state.box, threshold)
            assert np.array_equal(fast, slow), (n, nu, threshold)
    # a built chain across the periodic edge: 0-1 touch through the boundary, 2 is apart
    box = 20.0
    x, y = np.array([0.5, 19.0, 10.0]), np.array([5.0, 5.0, 5.0])  # gap 0.5 - 19 + 20 - 2 = -0.5: overlap-joined
    assert st.cluster_labels(x, y, box, 0.1).tolist() == [0, 0, 2]
    size, count = st.cluster_size_distribution([0, 0, 2])
    assert size.tolist() == [1, 2] and count.tolist() == [1, 1]


def test_structure_factor_of_a_lattice_has_bragg_peaks():
    """A square lattice of spacing a = L / 16 on grid nodes: S(k) = N at the reciprocal vectors
    k = 2 pi (16 h, 16 l) / L and 0 at every other wave vector of the box, so a ring of M modes holding B Bragg
    vectors averages to N B / M."""
    box, per_side = 64.0, 16
    a = box / per_side
    g = np.arange(per_side) * a
    x, y = (v.ravel() for v in np.meshgrid(g, g))
    n = x.size
    k, s_k, modes = st.structure_factor(x, y, box, spacing=0.5, k_fraction=1.0)
    q = np.rint(k * box / (2 * math.pi)).astype(int)  # ring index (integer |q| of its centre)
    grid = int(box / 0.5)
    axis = np.fft.fftfreq(grid, d=1.0 / grid)
    qa, qb = np.meshgrid(axis, axis, indexing="ij")
    bragg = (qa % per_side == 0) & (qb % per_side == 0)
    ring = np.floor(np.hypot(qa, qb) + 0.5).astype(int)
    expected = np.array([n * np.sum(bragg & (ring == r)) / m for r, m in zip(q, modes)])
    assert np.sum(expected > 0) >= 5  # the first peaks, at |q| = 16, 16 sqrt 2, 32, 16 sqrt 5, ...
    assert np.allclose(s_k, expected, rtol=1e-12, atol=1e-9)


def test_structure_factor_of_random_points_is_one(rng):
    """Independent uniform positions: <S(k)> = 1 at every k != 0 (the grid snapping keeps them independent and
    uniform on the grid). Over M wave vectors the mean of S (each exponential with mean 1) has sigma
    1/sqrt(M); hold it to 4 sigma."""
    box, n = 100.0, 4000
    x, y = rng.uniform(0, box, n), rng.uniform(0, box, n)
    k, s_k, modes = st.structure_factor(x, y, box)
    total = modes.sum()
    # vectors k and -k give the same |rho_k|: only half of the modes are independent
    assert np.sum(s_k * modes) / total == pytest.approx(1.0, abs=4.0 / math.sqrt(total / 2))
    # the first ring holds |q| = 1 and sqrt 2 (4 vectors each): its mean |k| is (1 + sqrt 2)/2 x 2 pi / L
    assert k[0] == pytest.approx((1 + math.sqrt(2)) / 2 * 2 * math.pi / box, rel=1e-12) and modes[0] == 8
    assert np.all(np.diff(k) > 0)


def test_vorticity_of_a_rigid_rotation_is_twice_omega():
    """v = Omega z x (r - r0) on a lattice commensurate with the coarse cells (equal counts, the cells' mean
    positions a fixed offset from their centres): the central differences are exact for a linear field, so
    every cell away from the periodic seam (where the field jumps) has vorticity 2 Omega."""
    box, cells, per_cell = 48.0, 8, 4
    a = box / (cells * per_cell)
    g = (np.arange(cells * per_cell) + 0.5) * a
    x, y = (v.ravel() for v in np.meshgrid(g, g))
    omega, x0, y0 = 0.37, box / 2, box / 2
    vx, vy = -omega * (y - y0), omega * (x - x0)
    field = st.coarse_vorticity(x, y, vx, vy, box, cells)
    side = box / cells
    inner = (field["x"] > side) & (field["x"] < box - side) & (field["y"] > side) & (field["y"] < box - side)
    assert inner.sum() == (cells - 2) ** 2
    assert np.allclose(field["vorticity"][inner], 2 * omega, rtol=0, atol=1e-12)
    assert np.all(field["disks"] == per_cell ** 2)


def test_asymptotic_ratio_is_the_fixed_point_of_the_cooling_equations():
    """R* = X + sqrt(X^2 + 2) makes d ln T_rot / dc = d ln T_tr / dc in cooling_per_collision (the definition of
    the homogeneous cooling state's ratio); values of the research table; equipartition at r = 1, eta = -1."""
    for r, eta, inertia, table in ((0.7, 0.3, 1.5, 6.437), (0.9, -0.5, 0.5, 0.790), (0.8, 0.0, 0.5, 0.680)):
        params = CollisionParams(r, eta, inertia)
        ratio = mb.asymptotic_ratio(params)
        d_tr, d_rot = mb.cooling_per_collision(params, 1.0, ratio)
        assert d_rot / ratio == pytest.approx(d_tr, rel=1e-12)
        assert ratio == pytest.approx(table, abs=5e-4)
    assert mb.asymptotic_ratio(CollisionParams(1.0, -1.0, 1.5)) == pytest.approx(1.0, rel=1e-14)
    assert math.isnan(mb.asymptotic_ratio(CollisionParams(0.8, 1.0)))  # smooth disks: no rotation


def test_ratio_in_collisions_relaxes_to_the_fixed_point():
    params = CollisionParams(0.9, -0.5, 0.5)
    c = np.linspace(0, 40, 81)
    t_tr, t_rot = mb.cooling_per_collision_series(params, 1.0, 1.0, c)
    assert t_rot[-1] / t_tr[-1] == pytest.approx(mb.asymptotic_ratio(params), rel=1e-6)
    assert np.all(np.diff(t_tr + t_rot / 2) < 0)  # energy only decreases


# ------------------------------------------------------------------------------------------ in a run ------
def test_snapshots_sit_at_their_collision_counts_whatever_the_chunks(tmp_path):
    params = CollisionParams(0.7, 0.3, 1.5)
    state = mb.initial_state(128, 0.22, seed=2)
    tables = []
    for chunk in (None, 37):
        res = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=40, snapshots=(5, 12.5, 40),
                                                        chunk_collisions=chunk, tc=1e-3))
        assert [s.collisions for s in res.snapshots] == [320, 800, 2560]
        tables.append(res.tables())
    for name in ("snapshots.csv", "clusters.csv", "structure_factor.csv", "vorticity.csv", "snapshot_states.csv"):
        for col in tables[0][name]:
            assert np.array_equal(tables[0][name][col], tables[1][name][col], equal_nan=True), (name, col)
    snap = res.snapshots[-1]
    assert np.array_equal(snap.state.x, res.state.x)  # the last snapshot is at the end of the run
    assert snap.cluster_size @ snap.cluster_count == 128  # every disk in one cluster
    row = tables[0]["snapshots.csv"]
    assert row["ratio"][0] == pytest.approx(row["t_rot"][0] / row["t_tr"][0])


@pytest.mark.jit
def test_snapshots_survive_resume(tmp_path):
    params = CollisionParams(0.8, 0.3, 1.5)
    state = mb.initial_state(128, 0.22, seed=3)
    settings = dict(snapshots=(10, 30, 60), tc=1e-2)
    one = mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=60, **settings))
    path = tmp_path / mb.CHECKPOINT_NAME
    first = dict(settings, snapshots=(10,))  # the first part's snapshots lie within its own cap
    mb.simulate(params, state, mb.RunSettings(max_collisions_per_particle=20, **first), checkpoint=path)
    two = mb.resume(path, mb.RunSettings(max_collisions_per_particle=60, **settings))
    assert [s.collisions for s in two.snapshots] == [s.collisions for s in one.snapshots] == [640, 1920, 3840]
    a, b = one.tables(), two.tables()
    for name in ("snapshots.csv", "clusters.csv", "structure_factor.csv", "vorticity.csv", "snapshot_states.csv"):
        for col in a[name]:
            assert np.array_equal(a[name][col], b[name][col], equal_nan=True), (name, col)


def test_snapshots_out_of_range_are_refused():
    state = mb.initial_state(30, 0.22, seed=1)
    with pytest.raises(ParameterError) as exc:
        mb.simulate(CollisionParams(0.8, 0.3), state, mb.RunSettings(max_collisions_per_particle=10, snapshots=(20,)))
    assert exc.value.name == "snapshots"
    for bad in ((0,), (-1,), (math.nan,)):
        with pytest.raises(ParameterError):
            mb.RunSettings(snapshots=bad)
