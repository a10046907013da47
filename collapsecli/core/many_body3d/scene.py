"""Scenes of the 3D gas: the periodic cube and its cells, :class:`SphereState`, random initial states and the check
of a state.

Units (DESIGN.md section 6, 3D): lengths in sphere radii R, masses in m, velocities in v0 with the initial
translational temperature ``T_tr = sum |v|^2 / (3N) = 1``, spins in v0 / R. ``N`` spheres of volume ``4 pi / 3``
fill a periodic cube of side ``L = (4 pi N / (3 nu))^(1/3)`` at volume fraction ``nu``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.params import check_range
from collapsecli.kernels import many_body3d as k3

#: Default volume fraction of the 3D gas.
DEFAULT_NU = 0.2
#: Random sequential addition is offered up to this volume fraction: its jamming limit in 3D is 0.385 (Talbot,
#: Tarjus, Van Tassel & Viot, Colloids Surf. A 165, 287 (2000)) and the attempts diverge near it.
RSA_MAX_NU = 0.3
#: Attempts of random sequential addition per sphere before giving up with a clear message.
RSA_ATTEMPTS_PER_SPHERE = 2000
#: Densest start of the lattice placement: the simple cubic lattice of spacing 2 holds nu = pi / 6.
LATTICE_MAX_NU = math.pi / 6
#: Smallest number of cells per side (the 3 x 3 x 3 neighbourhood must not wrap onto itself).
MIN_CELLS = 3
#: Cell side at least one diameter times (1 + CELL_MARGIN) (as in 2D).
CELL_MARGIN = 1e-9
#: Memory one run may plan for (bytes), as in 2D.
MEMORY_BUDGET = 8 * 2 ** 30
#: Bytes per sphere at run time: P and Q rows (2 x 80), spins (24), tlast, last partner, queue key (3 x 8), the
#: calendar record per group (< 8), the initial and final state columns (2 x 9 x 8) and output copies (~ 50):
#: about 410; 640 is a safe upper bound.
BYTES_PER_SPHERE = 640
#: Bytes per cell: the cell head (8) and the placement cell list (PLACEMENT_CELL_CAPACITY x 8 + 8).
BYTES_PER_CELL = 8 + 8 * (k3.PLACEMENT_CELL_CAPACITY + 1)
#: Initial positions offered by :func:`initial_state3d`.
PLACEMENTS = ("random", "lattice")


def box_side3d(n: int, nu: float) -> float:
    """Side of the periodic cube holding ``n`` unit spheres at volume fraction ``nu``: ``(4 pi n / (3 nu))^(1/3)``."""
    return (4.0 * math.pi * n / (3.0 * nu)) ** (1.0 / 3.0)


def cell_layout3d(box: float, n=None) -> tuple[int, float]:
    """``(M, s)``: cells per side and cell side ``s = box / M > 2 (1 + CELL_MARGIN)``; raises if ``M < 3``."""
    m = int(math.floor(box / (2.0 * (1.0 + CELL_MARGIN))))
    if m < MIN_CELLS:
        raise ParameterError("n", n, f"a box at least {2 * MIN_CELLS} radii wide",
                             f"the cube side {box:.4g} gives {m} cells per side; use more spheres or a lower --nu")
    return m, box / m


def max_spheres(nu: float) -> int:
    """Largest N whose engine fits in :data:`MEMORY_BUDGET` at volume fraction ``nu``: a cube of N spheres has
    ``L^3 / 8 = pi N / (6 nu)`` cells of side ~2."""
    return int(MEMORY_BUDGET // (BYTES_PER_SPHERE + BYTES_PER_CELL * math.pi / (6.0 * nu)))


def check_volume_fraction(nu: float, placement: str = "random") -> float:
    """``nu`` in ``(0, RSA_MAX_NU]`` for 'random', ``(0, pi/6)`` for 'lattice'; else :class:`ParameterError`."""
    if placement not in PLACEMENTS:
        raise ParameterError("placement", placement, " or ".join(PLACEMENTS))
    if placement == "random":
        return check_range("nu", nu, 0.0, RSA_MAX_NU, lo_open=True)
    return check_range("nu", nu, 0.0, LATTICE_MAX_NU, lo_open=True, hi_open=True)


def check_sphere_count(n, nu: float) -> int:
    """``n`` as an int in ``2 <= n <= max_spheres(nu)``, else :class:`ParameterError` naming ``--n``."""
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer, float, np.floating)) or \
            not math.isfinite(n) or n != int(n):
        raise ParameterError("n", n, "a whole number of spheres n >= 2")
    limit = max_spheres(nu)
    if not 2 <= int(n) <= limit:
        raise ParameterError("n", n, f"2 <= n <= {limit} at nu = {nu:g}")
    return int(n)


@dataclass(frozen=True, eq=False)
class SphereState:
    """Positions ``pos`` (N, 3) in ``[0, box)``, velocities ``vel`` (N, 3) and spins ``spin`` (N, 3) of N spheres;
    ``time`` the physical time of the state."""

    pos: np.ndarray
    vel: np.ndarray
    spin: np.ndarray
    box: float
    time: float = 0.0

    @property
    def n(self) -> int:
        return int(self.pos.shape[0])

    @property
    def nu(self) -> float:
        return self.n * 4.0 * math.pi / 3.0 / self.box ** 3

    def columns(self) -> dict:
        """``{x, y, z, vx, vy, vz, wx, wy, wz, box}`` for ``state.csv`` (the box side on every row)."""
        cols = {}
        for k, name in enumerate("xyz"):
            cols[name] = self.pos[:, k]
        for k, name in enumerate(("vx", "vy", "vz")):
            cols[name] = self.vel[:, k]
        for k, name in enumerate(("wx", "wy", "wz")):
            cols[name] = self.spin[:, k]
        cols["box"] = np.full(self.n, float(self.box))
        return cols


STATE_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz")


def state_from_columns(cols: dict, box: float, source="state") -> SphereState:
    """A :class:`SphereState` from columns x, y, z, vx, vy, vz and optionally wx, wy, wz (zero if absent)."""
    missing = [c for c in STATE_COLUMNS[:6] if c not in cols]
    if missing:
        raise InputFileError(source, f"missing column {missing[0]} (a 3D state has x, y, z, vx, vy, vz and "
                                     "optionally wx, wy, wz)")
    n = len(cols["x"])
    get = lambda c: np.asarray(cols[c], dtype=float) if c in cols else np.zeros(n)  # noqa: E731
    state = SphereState(np.column_stack([get(c) for c in "xyz"]), np.column_stack([get(c) for c in
                                                                                   ("vx", "vy", "vz")]),
                        np.column_stack([get(c) for c in ("wx", "wy", "wz")]), float(box))
    check_state3d(state, source)
    return state


def check_state3d(state: SphereState, source="state") -> None:
    """Raise :class:`InputFileError` for non-finite values, positions outside the box or overlapping spheres."""
    if state.n < 2:
        raise InputFileError(source, "needs at least 2 spheres")
    for name, col in state.columns().items():
        if not np.all(np.isfinite(col)):
            raise InputFileError(source, f"column {name} has non-finite values")
    if not (state.box > 0) or np.any(state.pos < 0) or np.any(state.pos >= state.box):
        raise InputFileError(source, f"positions must lie in [0, {state.box!r}) (the cube side)")
    m, s = cell_layout3d(state.box, state.n)
    p = np.ascontiguousarray(state.pos)
    gap = float(k3.resting_min_gap(p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy(), m, s))
    if gap < -k3.CONTACT_TOLERANCE:
        raise InputFileError(source, f"spheres overlap (smallest surface gap {gap:.3g})")


def _place_random(n: int, box: float, rng: np.random.Generator) -> np.ndarray:
    m, s = cell_layout3d(box, n)
    pos = np.zeros((n, 3))
    cells = -np.ones(m ** 3 * k3.PLACEMENT_CELL_CAPACITY, dtype=np.int64)
    fill = np.zeros(m ** 3, dtype=np.int64)
    placed, attempts, limit = 0, 0, RSA_ATTEMPTS_PER_SPHERE * n
    while placed < n and attempts < limit:
        batch = min(limit - attempts, max(1024, 4 * (n - placed)))
        placed = int(k3.place_random(pos, placed, cells, fill, box, m, s, rng.random(3 * batch)))
        attempts += batch
    if placed < n:
        raise ParameterError("nu", n * 4 * math.pi / 3 / box ** 3, f"nu <= {RSA_MAX_NU} for placement 'random'",
                             f"random sequential addition placed only {placed} of {n} spheres; use --placement "
                             "lattice")
    return pos


def _place_lattice(n: int, box: float, rng: np.random.Generator) -> np.ndarray:
    """Random sites of a simple cubic lattice of spacing ``a >= 2``, each sphere jiggled by up to ``(a - 2)/2``
    per axis; the run itself melts the lattice (no melt is run here: the first collisions per sphere do it)."""
    k = int(math.ceil(n ** (1.0 / 3.0) - 1e-9))
    a = box / k
    if a < 2.0:
        raise ParameterError("nu", n * 4 * math.pi / 3 / box ** 3, "nu below the simple-cubic limit for this n",
                             f"{n} spheres need a {k}^3 lattice of spacing {a:.4g} < 2")
    sites = rng.choice(k ** 3, size=n, replace=False)
    idx = np.column_stack([sites % k, (sites // k) % k, sites // (k * k)])
    jiggle = (a - 2.0) / 2.0
    pos = (idx + 0.5) * a + rng.uniform(-jiggle, jiggle, (n, 3))
    pos = np.mod(pos, box)
    pos[pos >= box] = 0.0
    return pos


def _spread3(k: np.ndarray) -> np.ndarray:
    """Two zero bits between the low 10 bits of ``k`` (3D Morton codes)."""
    k = k.astype(np.uint64) & np.uint64(0x3FF)
    k = (k | (k << np.uint64(16))) & np.uint64(0x030000FF)
    k = (k | (k << np.uint64(8))) & np.uint64(0x0300F00F)
    k = (k | (k << np.uint64(4))) & np.uint64(0x030C30C3)
    k = (k | (k << np.uint64(2))) & np.uint64(0x09249249)
    return k


def spatial_order3d(pos: np.ndarray, box: float) -> np.ndarray:
    """Permutation along a Morton curve of the cells (neighbours near in memory, as in 2D)."""
    m, s = cell_layout3d(box)
    g = np.minimum((pos / s).astype(np.int64), m - 1)
    code = _spread3(g[:, 0]) | (_spread3(g[:, 1]) << np.uint64(1)) | (_spread3(g[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable")


def initial_state3d(n: int, nu: float = DEFAULT_NU, *, seed: int = 0, q: float = 0.4, rotating: bool = True,
                    placement: str = "random") -> SphereState:
    """A random scene: non-overlapping spheres, Gaussian velocities, equipartition spins.

    - ``placement='random'``: random sequential addition, ``nu <= RSA_MAX_NU`` (0.3); ``'lattice'``: random sites
      of a simple cubic lattice, jiggled, ``nu < pi/6`` (melted by the run's first collisions).
    - Velocities: N(0, 1) per component, the mean removed (zero momentum), scaled so that ``T_tr = 1`` exactly.
    - Spins (``rotating``): N(0, 1/q) per component, scaled so that ``T_rot = q sum |w|^2 / (3N) = 1``; smooth
      spheres get zero spins.
    - Streams: positions, velocities, spins from ``SeedSequence(seed).spawn(3)``.
    """
    nu = check_volume_fraction(nu, placement)
    n = check_sphere_count(n, nu)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 63:
        raise ParameterError("seed", seed, "a whole number 0 <= seed <= 2^63 - 1")
    q = check_range("I", q, 0.0, None, lo_open=True)
    box = box_side3d(n, nu)
    cell_layout3d(box, n)
    s_pos, s_vel, s_spin = np.random.SeedSequence(int(seed)).spawn(3)
    pos = (_place_random if placement == "random" else _place_lattice)(n, box, np.random.default_rng(s_pos))
    pos = pos[spatial_order3d(pos, box)]
    v = np.random.default_rng(s_vel).standard_normal((n, 3))
    v -= v.mean(axis=0)
    v *= math.sqrt(3.0 * n / float(np.sum(v * v)))
    if rotating:
        w = np.random.default_rng(s_spin).standard_normal((n, 3))
        w *= math.sqrt(3.0 * n / (q * float(np.sum(w * w))))
    else:
        w = np.zeros((n, 3))
    return SphereState(np.ascontiguousarray(pos), v, w, box)
