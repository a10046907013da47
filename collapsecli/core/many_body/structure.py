"""Structure of a cooling gas at chosen moments (``--snapshots``): clusters, the structure factor S(k) and the
coarse-grained vorticity of the velocity field.

Units (DESIGN.md section 2): disk radius R = 1, periodic square box of side L, velocities in the run's units.

- **Clusters**: disks joined when their surface gap is below ``cluster_gap`` (default :data:`CLUSTER_GAP`),
  found by union-find over a cell grid (:func:`collapsecli.kernels.structure.cluster_labels`; twin
  :func:`cluster_labels_twin`, all pairs). Reported: the size distribution and the largest cluster's share of N.
- **Structure factor** ``S(k) = |sum_j exp(-i k.x_j)|^2 / N`` at the wave vectors ``k = 2 pi (a, b) / L`` of the
  box, with the positions put on the nearest point of a ``G x G`` grid (spacing ``h = L / G`` at most
  :data:`GRID_SPACING`) and one FFT, then averaged over rings of width ``2 pi / L`` in ``|k|``. The grid snapping
  is exact for points on grid nodes (a commensurate lattice: Bragg peaks ``S = N``) and leaves the statistics of
  independent uniform positions exact (``<S> = 1``); for a real configuration it is accurate for
  ``k << pi / h``, so only rings below :data:`K_MAX_FRACTION` of the grid's Nyquist wave number are reported.
- **Vorticity**: the box is cut into ``C x C`` coarse cells of side ``l ~ sqrt(DISKS_PER_CELL pi / nu)``; the
  coarse velocity of a cell is its disks' momentum over the mean number of disks per cell (well defined in
  empty cells; the mean velocity where the density is uniform); ``omega_z = d u_y/dx - d u_x/dy`` by central
  differences on the periodic grid (exact for a linear field: a rigid rotation gives ``2 Omega``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.many_body.scene import ManyBodyState
from collapsecli.kernels import structure as sk

#: Surface gap (units of R) below which two disks belong to one cluster: a twentieth of a diameter. In a gas at
#: nu = 0.22 the enlarged disks (radius 1.05) cover 0.24 of the area, far below continuum percolation (~0.68),
#: so the homogeneous gas shows small clusters only; clusters of a cooling gas (near-touching disks) stand out.
CLUSTER_GAP = 0.1
#: Largest grid spacing of the structure factor (units of R): half a radius resolves k up to ~ pi / h = 6 / R,
#: beyond the first peak of a disk fluid (k ~ 2 pi / 2R ~ 3).
GRID_SPACING = 0.5
#: Largest grid of the structure factor per side (2048^2 complex numbers = 64 MB), so N = 1e5 stays affordable;
#: the spacing then grows above GRID_SPACING (the box side of 1e5 disks at nu = 0.22 is 1195: h = 0.58).
GRID_MAX = 2048
#: Rings are reported up to this fraction of the grid's Nyquist wave number pi / h (nearest-grid-point snapping
#: moves a disk by at most h / sqrt(2); at k = 0.5 pi / h the phase error stays below ~1.1 rad in the worst
#: case and ~0.45 rad rms).
K_MAX_FRACTION = 0.5
#: Disks per coarse cell of the vorticity field: the coarse velocity's noise is ~ v_rms / sqrt(16) = a quarter
#: of the thermal speed, small enough to see vortices spanning several cells.
DISKS_PER_CELL = 16


def cluster_labels_twin(x, y, box: float, threshold: float) -> np.ndarray:
    """The slow, obviously correct twin of :func:`collapsecli.kernels.structure.cluster_labels`: all N^2 pairs
    (minimum image) with numpy, components by repeated relabelling to the smallest neighbour label."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    dx -= box * np.round(dx / box)
    dy -= box * np.round(dy / box)
    joined = np.sqrt(dx * dx + dy * dy) - 2.0 < threshold
    labels = np.arange(x.size)
    while True:
        new = np.min(np.where(joined, labels[None, :], labels[:, None]), axis=1)
        new = np.minimum(new, labels)
        if np.array_equal(new, labels):
            return labels
        labels = new[new]  # also jump along the labels found so far


def cluster_labels(x, y, box: float, threshold: float = CLUSTER_GAP) -> np.ndarray:
    """Cluster label (smallest disk index of the cluster) of each disk: gaps below ``threshold`` join disks."""
    return sk.cluster_labels(np.asarray(x, dtype=float), np.asarray(y, dtype=float), float(box), float(threshold))


def cluster_size_distribution(labels) -> tuple[np.ndarray, np.ndarray]:
    """``(size, count)``: how many clusters there are of each size present (sizes ascending)."""
    sizes = np.bincount(np.unique(np.asarray(labels), return_inverse=True)[1])
    size, count = np.unique(sizes, return_counts=True)
    return size, count


def structure_factor(x, y, box: float, *, spacing: float = GRID_SPACING, grid_max: int = GRID_MAX,
                     k_fraction: float = K_MAX_FRACTION) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(k, S(k), modes)``: the ring-averaged structure factor (module doc); ``k`` the rings' mean ``|k|``
    (units of 1/R), ``modes`` the number of wave vectors in each ring (k = 0 left out)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = x.size
    g = min(int(grid_max), max(8, int(math.ceil(box / spacing))))
    h = box / g
    ix = np.floor(x / h + 0.5).astype(np.int64) % g  # nearest grid node
    iy = np.floor(y / h + 0.5).astype(np.int64) % g
    density = np.zeros((g, g))
    np.add.at(density, (ix, iy), 1.0)
    power = np.abs(np.fft.fft2(density)) ** 2 / n
    q = np.fft.fftfreq(g, d=1.0 / g)  # integer wave numbers a, b: k = 2 pi (a, b) / box
    qa, qb = np.meshgrid(q, q, indexing="ij")
    qk = np.sqrt(qa * qa + qb * qb)
    ring = np.floor(qk + 0.5).astype(np.int64)  # rings of width 2 pi / box around integer |q|
    top = int(k_fraction * g / 2)
    keep = (ring >= 1) & (ring <= top)
    rings = ring[keep]
    modes = np.bincount(rings, minlength=top + 1)[1:]
    s_sum = np.bincount(rings, weights=power[keep], minlength=top + 1)[1:]
    k_sum = np.bincount(rings, weights=qk[keep], minlength=top + 1)[1:]
    have = modes > 0
    scale = 2.0 * math.pi / box
    return scale * k_sum[have] / modes[have], s_sum[have] / modes[have], modes[have]


def vorticity_cells(box: float, n: int) -> int:
    """Coarse cells per side of the vorticity field: side ~ sqrt(DISKS_PER_CELL pi / nu), at least 3."""
    nu = n * math.pi / box ** 2
    side = math.sqrt(DISKS_PER_CELL * math.pi / nu)
    return max(3, int(box // side))


def coarse_vorticity(x, y, vx, vy, box: float, cells: int) -> dict:
    """The coarse-grained velocity and its vorticity on ``cells x cells`` periodic cells (module doc).

    Returns columns ``{x, y, u_x, u_y, vorticity, disks}`` (cell centres, coarse velocity, ``d u_y/dx - d u_x/dy``,
    disks per cell), flattened with x running fastest.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    side = box / cells
    cx = np.minimum((x / side).astype(np.int64), cells - 1)
    cy = np.minimum((y / side).astype(np.int64), cells - 1)
    flat = cx + cells * cy
    count = np.bincount(flat, minlength=cells * cells).astype(float)
    mean_count = x.size / cells ** 2
    ux = (np.bincount(flat, weights=vx, minlength=cells * cells) / mean_count).reshape(cells, cells)  # [cy, cx]
    uy = (np.bincount(flat, weights=vy, minlength=cells * cells) / mean_count).reshape(cells, cells)
    duy_dx = (np.roll(uy, -1, axis=1) - np.roll(uy, 1, axis=1)) / (2.0 * side)
    dux_dy = (np.roll(ux, -1, axis=0) - np.roll(ux, 1, axis=0)) / (2.0 * side)
    centres = (np.arange(cells) + 0.5) * side
    gx, gy = np.meshgrid(centres, centres)  # [cy, cx]
    return {"x": gx.ravel(), "y": gy.ravel(), "u_x": ux.ravel(), "u_y": uy.ravel(),
            "vorticity": (duy_dx - dux_dy).ravel(), "disks": count}


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The structure of one moment of a run: ``index`` (0, 1, ...), ``collisions`` and ``collisions_per_particle``,
    ``time``, the temperatures, the state, and the measures of the module doc."""

    index: int
    collisions: int
    collisions_per_particle: float
    time: float
    t_tr: float
    t_rot: float
    tc_elastic: int
    state: ManyBodyState
    cluster_size: np.ndarray
    cluster_count: np.ndarray
    k: np.ndarray
    s_k: np.ndarray
    modes: np.ndarray
    vorticity: dict

    @property
    def largest_cluster_share(self) -> float:
        return float(self.cluster_size.max()) / self.state.n if self.cluster_size.size else 0.0

    def scalars(self) -> dict:
        """The row of ``snapshots.csv``."""
        n_clusters = int(self.cluster_count.sum())
        w = self.vorticity["vorticity"]
        return {"snapshot": self.index, "collisions": self.collisions,
                "collisions_per_particle": self.collisions_per_particle, "time": self.time, "t_tr": self.t_tr,
                "t_rot": self.t_rot, "ratio": self.t_rot / self.t_tr if self.t_tr > 0 else math.nan,
                "tc_elastic": self.tc_elastic, "clusters": n_clusters,
                "largest_cluster_share": self.largest_cluster_share,
                "mean_cluster_size": self.state.n / n_clusters if n_clusters else math.nan,
                "vorticity_rms": float(np.sqrt(np.mean(w * w))),
                "vorticity_rms_thermal": float(np.sqrt(np.mean(w * w)) / math.sqrt(self.t_tr))
                if self.t_tr > 0 else math.nan}


def measure(index: int, collisions: int, n: int, time: float, temperatures: tuple, tc_elastic: int,
            state: ManyBodyState, cluster_gap: float = CLUSTER_GAP) -> Snapshot:
    """All measures of the module doc on ``state`` (the run's configuration after ``collisions`` collisions)."""
    labels = cluster_labels(state.x, state.y, state.box, cluster_gap)
    size, count = cluster_size_distribution(labels)
    k, s_k, modes = structure_factor(state.x, state.y, state.box)
    field = coarse_vorticity(state.x, state.y, state.vx, state.vy, state.box, vorticity_cells(state.box, n))
    return Snapshot(index, int(collisions), 2.0 * collisions / n, float(time), float(temperatures[0]),
                    float(temperatures[1]), int(tc_elastic), state, size, count, k, s_k, modes, field)


def snapshot_tables(snapshots) -> dict:
    """The CSV files of the snapshots: ``snapshots.csv`` (one row each), ``clusters.csv`` (size distribution),
    ``structure_factor.csv``, ``vorticity.csv`` (coarse field) and ``snapshot_states.csv`` (x, y, vx, vy,
    omega of every disk), each with a ``snapshot`` column."""
    if not snapshots:
        return {}

    def stack(rows):
        return {name: np.concatenate([np.asarray(r[name]) for r in rows]) for name in rows[0]}

    def tagged(s, columns):
        size = len(next(iter(columns.values())))
        return {"snapshot": np.full(size, s.index), "collisions_per_particle": np.full(size,
                                                                                       s.collisions_per_particle),
                **columns}

    scalars = [s.scalars() for s in snapshots]
    return {
        "snapshots.csv": {name: np.array([row[name] for row in scalars]) for name in scalars[0]},
        "clusters.csv": stack([tagged(s, {"size": s.cluster_size, "count": s.cluster_count}) for s in snapshots]),
        "structure_factor.csv": stack([tagged(s, {"k": s.k, "s_k": s.s_k, "modes": s.modes}) for s in snapshots]),
        "vorticity.csv": stack([tagged(s, s.vorticity) for s in snapshots]),
        "snapshot_states.csv": stack([tagged(s, s.state.columns()) for s in snapshots]),
    }


def snapshots_from_tables(tables: dict, box: float) -> list:
    """The :class:`Snapshot` objects back from their :func:`snapshot_tables` (a resumed run's earlier snapshots)."""
    if not tables:
        return []
    rows = tables["snapshots.csv"]
    out = []
    for k, index in enumerate(np.asarray(rows["snapshot"]).astype(int)):
        def part(name, columns):
            table = tables[name]
            pick = np.asarray(table["snapshot"]).astype(int) == index
            return {c: np.asarray(table[c])[pick] for c in columns}

        cl = part("clusters.csv", ("size", "count"))
        sf = part("structure_factor.csv", ("k", "s_k", "modes"))
        field = part("vorticity.csv", ("x", "y", "u_x", "u_y", "vorticity", "disks"))
        cols = part("snapshot_states.csv", ("x", "y", "vx", "vy", "omega"))
        state = ManyBodyState(box=float(box), time=float(rows["time"][k]), **cols)
        out.append(Snapshot(int(index), int(rows["collisions"][k]), float(rows["collisions_per_particle"][k]),
                            float(rows["time"][k]), float(rows["t_tr"][k]), float(rows["t_rot"][k]),
                            int(rows["tc_elastic"][k]), state, cl["size"].astype(np.int64),
                            cl["count"].astype(np.int64), sf["k"], sf["s_k"], sf["modes"].astype(np.int64), field))
    return out
