"""Many-body event-driven simulation of rough inelastic disks in a periodic box (paper Sec. V, Fig. 6).

N disks (unit radius and mass, contact at centre distance 2, scalar spins; DESIGN.md section 2) in a periodic
square box of side ``L = sqrt(N pi / nu)`` at area fraction ``nu`` collide by the rule of paper eq. (1) until the
separation criterion (McNamara & Young) declares an inelastic collapse: right after a collision, the next
collision's pair had a surface gap below ``threshold``.

Public API:

- :func:`initial_state`, :func:`read_state`, :class:`ManyBodyState` - scenes (random or file);
- :class:`RunSettings`, :func:`simulate` -> :class:`ManyBodyResult` - the chunked driver with an observer;
- :func:`save_checkpoint`, :func:`load_checkpoint`, :func:`resume` - the engine's full state on disk, and the
  bit-for-bit continuation of an interrupted or capped run (:func:`read_state` instead starts a new run);
- :func:`confirm_trigger` - tells a collapse cascade from an unrelated near-simultaneous collision;
- :func:`collapse_line` - the disks of the last collisions and how straight their line is;
- :func:`henderson_contact_value`, :func:`enskog_collision_frequency`, :func:`homogeneous_cooling` - references;
- :func:`brute_force_run` - the slow, obviously correct O(N^2) twin of the engine;
- :func:`ensemble`, :func:`check_ensemble` - the fraction of runs that collapse against r (over the decided runs;
  runs cut short are counted apart), on the shared back-end.

Units: lengths in disk radii R, masses in m, time in R / v0 where the initial translational temperature is
``T0 = <v_x^2> = 1`` (k_B = 1, so T is the mean square of one velocity component); spins in v0 / R. Temperatures:
``T_tr = sum |v|^2 / (2N)`` and ``T_rot = I sum w^2 / N`` (one rotational degree of freedom per disk).
"""

from __future__ import annotations

import csv
import json
import math
import os
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from collapsecli.core import status as status_names
from collapsecli.core.collision import collide_twin, collision_time_twin, contact_excess_twin, sqrt
from collapsecli.core.errors import InputFileError, ParameterError, RunError
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.kernels import many_body as mbk
from collapsecli.kernels import status as codes

#: Default separation threshold of the criterion (units of R), the paper's 1e-12.
DEFAULT_THRESHOLD = 1e-12
#: Smallest threshold offered: float64 follows a collapse down to gaps of about 1e-14 (DESIGN.md section 4);
#: the cell-local positions of this engine resolve ~4e-16, so below 1e-14 the criterion would test round-off.
MIN_THRESHOLD = 1e-14
#: Default area fraction of the paper's Sec. V runs.
DEFAULT_NU = 0.22
#: Area fraction above which random sequential addition is not offered: its jamming limit in 2D is 0.547
#: (Hinrichsen, Feder & Jossang 1986); near it the number of attempts diverges. Use placement 'lattice' there.
RSA_MAX_NU = 0.45
#: Attempts of random sequential addition per disk before giving up with a clear message.
RSA_ATTEMPTS_PER_DISK = 2000
#: Smallest number of cells per side: the 3 x 3 neighbourhood must not wrap onto itself.
MIN_CELLS = 3
#: Cell side is at least one diameter times (1 + CELL_MARGIN): a disk a round-off outside its cell must still
#: be unable to touch a disk two cells away.
CELL_MARGIN = 1e-9
#: Collisions of the two disks of the triggering pair that the confirmation looks back over (trigger included).
CONFIRM_WINDOW = 16
#: ... all of which must have had own gaps below this (units of R): six decades below the mean free path
#: (about 3.4 R at nu = 0.22), i.e. the disks have stayed in near-contact - a cluster caving in - rather than
#: meeting once by chance right after an unrelated collision elsewhere.
CASCADE_GAP = 1e-6
#: Number of collisions whose disks are drawn filled in Fig. 6 (the paper's 200).
LAST_COLLISIONS = 200
#: Memory one run may plan for (bytes). The machine class of the project has 24 GiB; 8 GiB leaves room for the
#: figures, the output columns and other processes. N and the cell grid are bounded by it up front.
MEMORY_BUDGET = 8 * 2 ** 30
#: Bytes per disk at run time: the P and Q rows (2 x 64), tlast, last partner, queue key (3 x 8), the initial and
#: final state columns (2 x 5 x 8), placement coordinates (2 x 8), the heap per group (< 8) and the output copies
#: of positions (2 x 8): about 290; 512 is a safe upper bound.
BYTES_PER_DISK = 512
#: Bytes per cell: the cell head (8) and the placement cell list (PLACEMENT_CELL_CAPACITY x 8 + 8) = 80.
BYTES_PER_CELL = 80
#: Largest ``--events`` (ring buffer of recorded collisions, 7 x 8 bytes each): 10^7 is 560 MB.
MAX_KEEP_EVENTS = 10 ** 7
#: Largest ``--max-collisions``: far beyond any run that ends in a lifetime (10^15 collisions at 10^6 / s are
#: 30 years) and well inside int64.
MAX_COLLISIONS_CAP = 10 ** 15
#: Largest ``--seeds`` (ensemble members per r value; the member list is kept in memory).
MAX_SEEDS = 10 ** 6


# ============================================================================================ references ====
def henderson_contact_value(nu: float) -> float:
    """Pair correlation at contact of equilibrium hard disks, ``g(2) = (1 - 7 nu / 16) / (1 - nu)^2``.

    D. Henderson, Mol. Phys. 30, 971 (1975); accurate to better than 1% up to nu ~ 0.6.
    """
    return (1.0 - 7.0 * nu / 16.0) / (1.0 - nu) ** 2


def enskog_collision_frequency(nu: float, temperature: float) -> float:
    """Enskog collision frequency per disk of hard disks (diameter sigma = 2, mass 1): ``2 n sigma g(2) sqrt(pi T)``.

    ``n = nu / pi`` is the number density (area pi per disk), ``T = <v_x^2>``. The mean relative speed of two
    Maxwellian disks is ``sqrt(pi T)`` and the collision cross-section in 2D is the diameter times 2 (a length);
    e.g. Chapman & Cowling, and for disks Gass, J. Chem. Phys. 54, 1898 (1971). In equilibrium the formula is exact
    with the exact contact value; Henderson's g(2) makes it an approximation good to its accuracy.
    The total collision rate of N disks is ``N * frequency / 2``.
    """
    density = nu / math.pi
    return 2.0 * density * 2.0 * henderson_contact_value(nu) * math.sqrt(math.pi * temperature)


def cooling_per_collision(params: CollisionParams, t_tr: float, t_rot: float) -> tuple[float, float]:
    """``(dT_tr/dc, dT_rot/dc)`` per collision per disk ``c`` in a homogeneous Maxwellian state.

    Derived from the rule averaged over collisions (flux-weighted normal velocity, ``<u_n^2> = 4 T_tr``;
    ``u_t = g_t - (w_i + w_j)`` with ``<g_t^2> = 2 T_tr`` and ``<(w_i + w_j)^2> = 2 T_rot / I``):
    ``<dE> = -(1 - r^2) T_tr - (1 - eta^2) (I T_tr + T_rot) / (2 (I + 1))``,
    ``<dE_rot> = 2 b_w^2 (I T_tr + T_rot) - 2 b_w T_rot`` with ``b_w = (1 - eta)/(2 (I + 1))``; then
    ``dT_tr/dc = (<dE> - <dE_rot>) / 2`` and ``dT_rot/dc = <dE_rot>`` (E_tr = N T_tr, E_rot = N T_rot / 2, each
    collision counts for two disks). For smooth disks ``dT/dc = -(1 - r^2) T / 2``, i.e. ``T = T0 exp(-(1-r^2) c/2)``.
    """
    r, eta, inertia = params.r, params.eta, params.I
    if not params.rotating:
        return -(1.0 - r * r) * t_tr / 2.0, 0.0
    b_w = (1.0 - eta) / (2.0 * (inertia + 1.0))
    d_e = -(1.0 - r * r) * t_tr - (1.0 - eta * eta) * (inertia * t_tr + t_rot) / (2.0 * (inertia + 1.0))
    d_rot = 2.0 * b_w * b_w * (inertia * t_tr + t_rot) - 2.0 * b_w * t_rot
    return (d_e - d_rot) / 2.0, d_rot


def homogeneous_cooling(params: CollisionParams, nu: float, t_tr0: float, t_rot0: float, times) -> tuple:
    """Temperatures ``(T_tr, T_rot)`` at ``times`` of a homogeneously cooling gas (Haff's law and its rough form).

    ``dT/dt = omega_E(T_tr) dT/dc`` with :func:`enskog_collision_frequency` and :func:`cooling_per_collision`.
    Smooth disks: Haff's law ``T(t) = T0 / (1 + t / t_H)^2`` with ``t_H = 4 / ((1 - r^2) omega_E(T0))``,
    in closed form. Rough disks: the two coupled equations, integrated numerically (scipy, rtol 1e-10).
    """
    times = np.asarray(times, dtype=float)
    if not params.rotating:
        omega0 = enskog_collision_frequency(nu, t_tr0)
        if params.r == 1.0:
            return np.full_like(times, t_tr0), np.full_like(times, t_rot0)
        t_haff = 4.0 / ((1.0 - params.r ** 2) * omega0)
        return t_tr0 / (1.0 + times / t_haff) ** 2, np.full_like(times, t_rot0)
    from scipy.integrate import solve_ivp

    def rhs(_t, y):
        tt, tr = max(y[0], 0.0), max(y[1], 0.0)
        rate = enskog_collision_frequency(nu, tt)
        d_tr, d_rot = cooling_per_collision(params, tt, tr)
        return [rate * d_tr, rate * d_rot]

    unique, back = np.unique(times, return_inverse=True)  # sorted, no repeats (solve_ivp needs both)
    if unique.size == 0 or unique[-1] <= 0.0:
        return np.full_like(times, t_tr0), np.full_like(times, t_rot0)
    sol = solve_ivp(rhs, (0.0, float(unique[-1])), [t_tr0, t_rot0], t_eval=unique, rtol=1e-10, atol=1e-14,
                    method="LSODA")
    t_tr = sol.y[0][back].reshape(times.shape)
    t_rot = sol.y[1][back].reshape(times.shape)
    return t_tr, t_rot


# ================================================================================================ scenes ====
def box_side(n: int, nu: float) -> float:
    """Side of the square box holding ``n`` disks of area ``pi`` at area fraction ``nu``: ``sqrt(n pi / nu)``."""
    return math.sqrt(n * math.pi / nu)


def cell_layout(box: float, n: Optional[int] = None) -> tuple[int, float]:
    """``(M, s)``: cells per side and cell side ``s = box / M > 2 (1 + CELL_MARGIN)``; raises if ``M < 3``.

    ``n`` (the number of disks, if known) is only named in the error message.
    """
    m = int(math.floor(box / (2.0 * (1.0 + CELL_MARGIN))))
    if m < MIN_CELLS:
        raise ParameterError("n", n, f"a box at least {2 * MIN_CELLS} radii wide",
                             f"the box side {box:.4g} gives {m} cells per side; use more disks or a lower --nu")
    return m, box / m


def max_disks(nu: float) -> int:
    """Largest N whose engine fits in :data:`MEMORY_BUDGET` at area fraction ``nu`` (disks and cells).

    A box of N disks has ``L^2 / 4 = N pi / (4 nu)`` cells of side ~2, so the memory is about
    ``N (BYTES_PER_DISK + BYTES_PER_CELL pi / (4 nu))`` bytes.
    """
    per_disk = BYTES_PER_DISK + BYTES_PER_CELL * math.pi / (4.0 * nu)
    return int(MEMORY_BUDGET // per_disk)


def check_disk_count(n: int, nu: float) -> int:
    """``n`` as an int in ``2 <= n <= max_disks(nu)``, else :class:`ParameterError` naming ``--n`` and the range."""
    limit = max_disks(nu)
    try:
        k = int(n)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError("n", n, f"2 <= n <= {limit}") from None
    if k < 2:
        raise ParameterError("n", n, "n >= 2")
    if k > limit:
        raise ParameterError("n", n, f"2 <= n <= {limit} at nu = {nu:g}",
                             f"about {BYTES_PER_DISK + BYTES_PER_CELL * math.pi / (4.0 * nu):.0f} bytes per disk "
                             f"within a memory budget of {MEMORY_BUDGET / 2 ** 30:g} GiB")
    return k


@dataclass(frozen=True, eq=False)
class ManyBodyState:
    """Positions ``x, y`` in ``[0, box)``, velocities ``vx, vy`` and spins ``omega`` of N disks (arrays ``(N,)``).

    ``time`` is the physical time of the state (0 for a fresh scene).
    """

    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    box: float
    time: float = 0.0

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    @property
    def nu(self) -> float:
        return self.n * math.pi / self.box ** 2

    def columns(self) -> dict:
        """``{x, y, vx, vy, omega}`` for ``state.csv``."""
        return {"x": self.x, "y": self.y, "vx": self.vx, "vy": self.vy, "omega": self.omega}


def _place_random(n: int, box: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    m, s = cell_layout(box)
    x = np.zeros(n)
    y = np.zeros(n)
    cells = -np.ones(m * m * mbk.PLACEMENT_CELL_CAPACITY, dtype=np.int64)
    fill = np.zeros(m * m, dtype=np.int64)
    placed = 0
    attempts = 0
    limit = RSA_ATTEMPTS_PER_DISK * n
    while placed < n and attempts < limit:
        batch = min(limit - attempts, max(1024, 4 * (n - placed)))
        placed = int(mbk.place_random(x, y, placed, cells, fill, box, m, s, rng.random(2 * batch)))
        attempts += batch
    if placed < n:
        raise ParameterError("nu", n * math.pi / box ** 2, f"nu <= {RSA_MAX_NU} for placement 'random'",
                             f"random sequential addition placed only {placed} of {n} disks in {limit} attempts; "
                             "use --placement lattice")
    return x, y


def _place_lattice(n: int, box: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random sites of a square lattice with spacing ``a >= 2``, each disk jiggled by up to ``(a - 2)/2``."""
    k = int(math.ceil(math.sqrt(n)))
    a = box / k
    if a < 2.0:
        nu = n * math.pi / box ** 2
        raise ParameterError("nu", nu, "nu below the square-lattice limit for this n",
                             f"{n} disks need a {k} x {k} lattice of spacing {a:.4g} < 2")
    sites = rng.choice(k * k, size=n, replace=False)
    jiggle = (a - 2.0) / 2.0
    x = (sites % k + 0.5) * a + rng.uniform(-jiggle, jiggle, n)
    y = (sites // k + 0.5) * a + rng.uniform(-jiggle, jiggle, n)
    return np.mod(x, box), np.mod(y, box)


PLACEMENTS = ("random", "lattice")


def _spread_bits(k: np.ndarray) -> np.ndarray:
    """Interleave zeros between the low 16 bits of ``k`` (for Morton codes)."""
    k = k.astype(np.uint64) & np.uint64(0xFFFF)
    k = (k | (k << np.uint64(8))) & np.uint64(0x00FF00FF)
    k = (k | (k << np.uint64(4))) & np.uint64(0x0F0F0F0F)
    k = (k | (k << np.uint64(2))) & np.uint64(0x33333333)
    k = (k | (k << np.uint64(1))) & np.uint64(0x55555555)
    return k


def spatial_order(x: np.ndarray, y: np.ndarray, box: float) -> np.ndarray:
    """Permutation that sorts disks along a Morton (Z-order) curve of the cells, so neighbours are near in memory.

    Disks are indistinguishable; numbering them in space makes the engine's cell scans cache-friendly, which is
    what keeps the cost per collision near the heap's log N at large N (a random numbering costs cache misses).
    """
    m, s = cell_layout(box)
    gx = np.minimum((x / s).astype(np.int64), m - 1)
    gy = np.minimum((y / s).astype(np.int64), m - 1)
    code = _spread_bits(gx) | (_spread_bits(gy) << np.uint64(1))
    return np.argsort(code, kind="stable")


def initial_state(n: int, nu: float = DEFAULT_NU, *, seed: int = 0, inertia: float = 1.5, rotating: bool = True,
                  temperature: float = 1.0, placement: str = "random") -> ManyBodyState:
    """A random scene: non-overlapping disks at area fraction ``nu``, Gaussian velocities, equipartition spins.

    - ``placement='random'``: random sequential addition (uniform, rejecting overlaps), for ``nu <= 0.45``.
      ``'lattice'``: random sites of a square lattice, jiggled (up to ``nu < pi/4`` for square n).
    - Velocities: independent normal components, the mean removed (zero total momentum) and scaled so that
      ``T_tr = sum |v|^2 / (2N)`` equals ``temperature`` exactly.
    - Spins (``rotating``): normal with ``I <w^2> = temperature`` (equipartition), scaled exactly; smooth disks
      (``rotating=False``) get zero spins - their spins are constants that never enter.
    - Randomness: three independent streams (positions, velocities, spins) from ``SeedSequence(seed)``.
    """
    if int(n) < 2:
        raise ParameterError("n", n, "n >= 2")
    nu = check_range("nu", nu, 0.0, math.pi / 4, lo_open=True, hi_open=True)
    n = check_disk_count(n, nu)
    if placement not in PLACEMENTS:
        raise ParameterError("placement", placement, " or ".join(PLACEMENTS))
    if placement == "random" and nu > RSA_MAX_NU:
        raise ParameterError("nu", nu, f"nu <= {RSA_MAX_NU} for placement 'random' (jamming limit 0.547)",
                             "use --placement lattice")
    temperature = check_range("temperature", temperature, 0.0, None, lo_open=True)
    box = box_side(n, nu)
    cell_layout(box, n)
    s_pos, s_vel, s_spin = np.random.SeedSequence(int(seed)).spawn(3)
    rng = np.random.default_rng(s_pos)
    x, y = (_place_random if placement == "random" else _place_lattice)(n, box, rng)
    order = spatial_order(x, y, box)
    x, y = x[order], y[order]
    v = np.random.default_rng(s_vel).standard_normal((2, n))
    v -= v.mean(axis=1, keepdims=True)
    v *= math.sqrt(temperature * 2.0 * n / float(np.sum(v * v)))
    if rotating:
        w = np.random.default_rng(s_spin).standard_normal(n)
        w *= math.sqrt(temperature * n / (inertia * float(np.sum(w * w))))
    else:
        w = np.zeros(n)
    return ManyBodyState(x=x, y=y, vx=v[0].copy(), vy=v[1].copy(), omega=w, box=box)


def check_state(state: ManyBodyState, source="state") -> None:
    """Raise :class:`InputFileError` for non-finite values, positions outside the box or overlapping disks."""
    for name, col in state.columns().items():
        if not np.all(np.isfinite(col)):
            raise InputFileError(source, f"column {name} has non-finite values")
    if np.any(state.x < 0) or np.any(state.x >= state.box) or np.any(state.y < 0) or np.any(state.y >= state.box):
        raise InputFileError(source, f"positions must lie in [0, {state.box!r}) (the box side)")
    m, s = cell_layout(state.box, state.n)
    eng = Engine(state, CollisionParams(1.0, 1.0), rescale=False)
    gap = eng.min_gap()
    if gap < -mbk.CONTACT_TOLERANCE:
        raise InputFileError(source, f"disks overlap (smallest surface gap {gap:.3g})")


def _read_columns(path: Path) -> dict:
    """Numeric columns of a CSV file with a header row (non-numeric columns come back as lists of text)."""
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read: {exc}") from None
    if not rows:
        raise InputFileError(path, "empty file")
    header, body = rows[0], rows[1:]
    if any(len(row) != len(header) for row in body):
        raise InputFileError(path, "rows of unequal length")
    cols: dict = {}
    for k, name in enumerate(header):
        text = [row[k] for row in body]
        try:
            cols[name.strip()] = np.array([float(v) for v in text], dtype=float)
        except ValueError:
            cols[name.strip()] = text
    return cols


def _metadata_disk_count(record) -> Optional[int]:
    """Disk count recorded in a run's ``metadata.json`` (``parameters.n`` or ``summary.n``), or None."""
    for where in (record.get("parameters"), record.get("summary"), record):
        if isinstance(where, dict) and isinstance(where.get("n"), (int, float)) and not isinstance(where.get("n"), bool):
            return int(where["n"])
    return None


def read_state(path, nu: Optional[float] = None, box: Optional[float] = None) -> ManyBodyState:
    """Read ``state.csv`` (columns x, y, vx, vy, omega) written by a previous run.

    The box side comes from ``box``, else from ``metadata.json`` next to the file (key ``box_side``; its disk count
    must match the file's rows), else from ``nu`` (``sqrt(N pi / nu)``). The state is checked (finite, inside the
    box, no overlaps). This starts a *new* run from a configuration; to continue an interrupted run bit for bit
    use :func:`resume` with the run's checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no such file")
    cols = _read_columns(path)
    missing = [c for c in ("x", "y", "vx", "vy", "omega") if c not in cols or isinstance(cols[c], list)]
    if missing:
        raise InputFileError(path, f"missing or non-numeric columns: {', '.join(missing)}")
    n = cols["x"].shape[0]
    if n < 2:
        raise InputFileError(path, "needs at least 2 disks")
    if box is None:
        meta = path.parent / "metadata.json"
        if meta.is_file():
            try:
                record = json.loads(meta.read_text(encoding="utf-8"))
                box = float(record["box_side"])
            except (KeyError, TypeError, ValueError, OSError, AttributeError):
                box, record = None, None
            saved_n = _metadata_disk_count(record) if box is not None else None
            if saved_n is not None and saved_n != n:
                raise InputFileError(path, f"has {n} disks but the metadata.json beside it (box side {box:.6g}) "
                                           f"describes {saved_n}; the box side would not fit")
    if box is None:
        box = box_side(n, DEFAULT_NU if nu is None else check_range("nu", nu, 0.0, 1.0, lo_open=True))
    state = ManyBodyState(x=cols["x"], y=cols["y"], vx=cols["vx"], vy=cols["vy"], omega=cols["omega"],
                          box=float(box))
    check_state(state, path)
    return state


# ================================================================================================ engine ====
def _cache_aligned(shape, dtype=np.float64) -> np.ndarray:
    """A zeroed C-contiguous array starting on a 64-byte boundary (numpy's allocations are only 16-byte aligned).

    A disk's 64-byte row of ``P`` or ``Q`` is then exactly one cache line instead of straddling two (one cache
    miss per row touched instead of two), and so is a queue group of ``dkey``.
    """
    dtype = np.dtype(dtype)
    size = int(np.prod(shape))
    raw = np.zeros(size + 64 // dtype.itemsize, dtype=dtype)
    start = (-raw.ctypes.data % 64) // dtype.itemsize
    return raw[start:start + size].reshape(shape)


class Engine:
    """The numba engine's arrays and one chunk call; see :mod:`collapsecli.kernels.many_body` for the layout.

    Mutable by design (it is the running simulation); :func:`simulate` is the functional interface.
    """

    def __init__(self, state: ManyBodyState, params: CollisionParams, *, ring: int = 1000, rescale: bool = True):
        n = state.n
        self.n = n
        self.params = params
        self.rotating = bool(params.rotating)
        self.box = float(state.box)
        self.m, self.s = cell_layout(self.box)
        self.a_n, self.a_t, self.b_w = params.coefficients()
        self.P = _cache_aligned((n, 8))
        self.Q = _cache_aligned((n, 8), np.int64)
        self.tlast = np.full(n, -np.inf)
        self.lastp = -np.ones(n, dtype=np.int64)
        groups = mbk.queue_groups(n)
        self.heap = np.zeros(groups, dtype=np.int64)
        self.hpos = np.zeros(groups, dtype=np.int64)
        self.hkey = np.zeros(groups)
        self.dkey = _cache_aligned(groups * mbk.QUEUE_GROUP)
        self.dkey[:] = np.inf
        self.gdisk = np.zeros(groups, dtype=np.int64)
        self.head = -np.ones(self.m * self.m, dtype=np.int64)
        self.P[:, mbk.P_VX] = state.vx
        self.P[:, mbk.P_VY] = state.vy
        # Smooth disks: the spins are constants of motion; the kernel gets an empty array and never touches it.
        self.omega_const = np.array(state.omega, dtype=float)
        self.w = self.omega_const.copy() if self.rotating else np.zeros(0)
        ring = max(int(ring), 1)
        self.ev_coll = -np.ones(ring, dtype=np.int64)
        self.ev_i, self.ev_j = np.zeros(ring, dtype=np.int64), np.zeros(ring, dtype=np.int64)
        self.ev_time, self.ev_gap, self.ev_own, self.ev_un = (np.zeros(ring) for _ in range(4))
        self.counters = np.zeros(mbk.N_COUNTERS, dtype=np.int64)
        self.clock = np.zeros(mbk.N_CLOCK)
        self.clock[mbk.F_ORIGIN] = float(state.time)
        self.clock[mbk.F_SCALE] = 1.0
        v_rms = math.sqrt(float(np.mean(self.vx ** 2 + self.vy ** 2))) if n else 0.0
        self.clock[mbk.F_VREF] = v_rms if rescale else 0.0
        self.clock[mbk.F_REORIGIN_AT] = mbk.REORIGIN_DISTANCE / v_rms if v_rms > 0 else math.inf
        mbk.build(np.asarray(state.x, dtype=float), np.asarray(state.y, dtype=float), self.m, self.s, self.P,
                  self.Q, self.head, self.heap, self.hkey, self.hpos, self.dkey, self.gdisk)

    @classmethod
    def restore(cls, checkpoint: "Checkpoint") -> "Engine":
        """The engine exactly as saved in ``checkpoint`` (arrays copied into fresh, cache-aligned storage)."""
        self = cls.__new__(cls)
        a = checkpoint.arrays
        self.n = int(a["P"].shape[0])
        self.params = checkpoint.params
        self.rotating = bool(self.params.rotating)
        self.box = float(checkpoint.box)
        self.m, self.s = cell_layout(self.box, self.n)
        self.a_n, self.a_t, self.b_w = self.params.coefficients()
        for name in ENGINE_ARRAYS:
            src = a[name]
            if name in ("P", "Q", "dkey"):
                dst = _cache_aligned(src.shape, src.dtype)
                dst[...] = src
            else:
                dst = np.array(src, copy=True)
            setattr(self, name, dst)
        return self

    @property
    def vx(self) -> np.ndarray:
        """Engine-unit x velocities (a view into ``P``)."""
        return self.P[:, mbk.P_VX]

    @property
    def vy(self) -> np.ndarray:
        return self.P[:, mbk.P_VY]

    @property
    def ncoll(self) -> np.ndarray:
        """Collisions of each disk (a view into ``Q``)."""
        return self.Q[:, mbk.Q_NCOLL]

    # ------------------------------------------------------------------------------------------- running --
    def run_chunk(self, collisions: int, max_events: int, threshold: float) -> int:
        """Advance by ``collisions`` collisions at most; returns the kernel status code."""
        return int(mbk.run_chunk(
            self.clock, self.counters, self.rotating, self.a_n, self.a_t, self.b_w, float(threshold),
            int(collisions), int(max_events), self.m, self.s, self.P, self.Q, self.w, self.tlast, self.head,
            self.heap, self.hkey, self.hpos, self.dkey, self.gdisk, self.ev_coll, self.ev_time, self.ev_i, self.ev_j,
            self.ev_gap, self.ev_own, self.ev_un, self.lastp))

    # ---------------------------------------------------------------------------------------- observables --
    @property
    def collisions(self) -> int:
        return int(self.counters[mbk.C_COLLISIONS])

    @property
    def scale(self) -> float:
        return float(self.clock[mbk.F_SCALE])

    @property
    def time(self) -> float:
        """Physical time of the last event."""
        return float(self.clock[mbk.F_ORIGIN] + self.clock[mbk.F_NOW] * self.clock[mbk.F_SCALE])

    def velocities(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Physical ``(vx, vy, omega)`` (copies)."""
        sc = self.scale
        w = self.w / sc if self.rotating else self.omega_const.copy()
        return self.vx / sc, self.vy / sc, w

    def temperatures(self) -> tuple[float, float]:
        """``(T_tr, T_rot)`` in physical units."""
        sc2 = self.scale ** 2
        t_tr = float(np.dot(self.vx, self.vx) + np.dot(self.vy, self.vy)) / (2.0 * self.n) / sc2
        w = self.w if self.rotating else self.omega_const * self.scale
        t_rot = self.params.I * float(np.dot(w, w)) / self.n / sc2
        return t_tr, t_rot

    def energy(self) -> float:
        """Total kinetic energy ``sum |v|^2/2 + I/2 sum w^2`` (physical units)."""
        t_tr, t_rot = self.temperatures()
        return self.n * t_tr + self.n * t_rot / 2.0

    def momentum(self) -> tuple[float, float]:
        sc = self.scale
        return float(np.sum(self.vx)) / sc, float(np.sum(self.vy)) / sc

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Box coordinates of all disks at the time of the last event, wrapped into ``[0, box)``."""
        x = np.empty(self.n)
        y = np.empty(self.n)
        mbk.global_positions(self.clock[mbk.F_NOW], self.s, self.P, self.Q, x, y)
        x = np.mod(x, self.box)
        y = np.mod(y, self.box)
        # np.mod can return box itself for tiny negative inputs
        x[x >= self.box] = 0.0
        y[y >= self.box] = 0.0
        return x, y

    def state(self) -> ManyBodyState:
        x, y = self.positions()
        vx, vy, w = self.velocities()
        return ManyBodyState(x=x, y=y, vx=vx, vy=vy, omega=w, box=self.box, time=self.time)

    def min_gap(self) -> float:
        """Smallest surface gap between any two disks now (negative: overlap)."""
        return float(mbk.min_gap(self.clock[mbk.F_NOW], self.m, self.s, self.P, self.Q, self.head))

    def events(self) -> dict:
        """The recorded collisions (ring buffer) in order: columns of ``events.csv``."""
        valid = self.ev_coll >= 0
        order = np.argsort(self.ev_coll[valid], kind="stable")
        pick = lambda a: a[valid][order]  # noqa: E731
        return {"collision": pick(self.ev_coll), "time": pick(self.ev_time), "i": pick(self.ev_i),
                "j": pick(self.ev_j), "gap_after_previous": pick(self.ev_gap), "own_gap": pick(self.ev_own),
                "u_n": pick(self.ev_un)}


# ============================================================================================ confirmation ==
@dataclass(frozen=True)
class Confirmation:
    """Verdict on a raw separation-criterion trigger.

    confirmed: True if the two disks of the triggering pair show a shrinking cascade of their own gaps;
    window:    number of their recent collisions examined; largest_gap: the largest own gap in the window;
    shrink:    geometric mean of the own gaps in the window's first half / in its second half (> 1: shrinking);
    reason:    one sentence.
    """

    confirmed: bool
    window: int
    largest_gap: float
    shrink: float
    reason: str


def confirm_trigger(events: dict, i: int, j: int, *, window: int = CONFIRM_WINDOW,
                    cascade_gap: float = CASCADE_GAP) -> Confirmation:
    """Tell a collapse from an unrelated near-simultaneous collision (the criterion's false alarm).

    The own gap of a collision (``events['own_gap']``) is the pair's gap right after the more recent of its two
    disks' previous collisions: the distance they closed on their own. In a collapse the two disks of the
    triggering pair are in a cascade: their last ``window`` collisions (the trigger included) all had own gaps
    below ``cascade_gap``, shrinking on the whole (geometric mean over the later half of the window below that
    of the earlier half). A false alarm - a pair whose gap was small only because an unrelated collision happened
    elsewhere just before - has ordinary own gaps. ``events`` are the columns of :meth:`Engine.events`, ending
    with the trigger.
    """
    ev_i = np.asarray(events["i"])
    ev_j = np.asarray(events["j"])
    own = np.asarray(events["own_gap"], dtype=float)
    mine = np.flatnonzero((ev_i == i) | (ev_j == i) | (ev_i == j) | (ev_j == j))
    if mine.size < window:
        return Confirmation(False, int(mine.size), math.nan, math.nan,
                            f"only {mine.size} recorded collisions of disks {i} and {j} (a cascade needs {window})")
    g = own[mine[-window:]]
    largest = float(np.max(g))
    if not np.all(np.isfinite(g)):
        return Confirmation(False, window, largest, math.nan, "non-finite own gaps in the window")
    g = np.maximum(g, 1e-300)
    half = window // 2
    shrink = float(np.exp(np.mean(np.log(g[:half])) - np.mean(np.log(g[half:]))))
    ok = largest < cascade_gap and shrink > 1.0
    reason = (f"the last {window} collisions of disks {i}, {j} had own gaps <= {largest:.3g}, "
              f"shrinking by a factor {shrink:.3g} from the first to the second half")
    if not ok:
        reason += f"; a cascade needs all own gaps < {cascade_gap:g} and a factor > 1"
    return Confirmation(ok, window, largest, shrink, reason)


# ============================================================================================ collapse line ==
@dataclass(frozen=True)
class CollapseLine:
    """The disks of the last collisions (Fig. 6's filled disks) and the shape of the collapse line.

    disks:   indices of the distinct disks in the last ``collisions`` collisions;
    x, y:    their centres, unwrapped (minimum image) around the anchor disk (the trigger's) - may leave the box;
    cluster: the disks connected to the anchor by those collisions (pairs elsewhere in the box are left out);
    chain:   the collapse line: the longest path of successive colliding pairs in the cluster (graph diameter
             by a double breadth-first sweep), as disk indices in order;
    straightness:   end-to-end distance / contour length of the chain (1 = straight; smaller = wiggled, folded);
    transverse_rms: rms distance of the chain's centres from their principal axis, in disk diameters;
    mean_bend_deg:  mean angle between successive bonds of the chain (0 = straight), degrees.
    """

    collisions: int
    disks: np.ndarray
    x: np.ndarray
    y: np.ndarray
    cluster: np.ndarray
    chain: np.ndarray
    straightness: float
    transverse_rms: float
    mean_bend_deg: float


def _farthest(adjacency: dict, start: int) -> tuple[int, dict]:
    """Breadth-first search: the last node reached from ``start`` and the parent links."""
    parent = {start: -1}
    frontier = [start]
    last = start
    while frontier:
        nxt = []
        for u in frontier:
            for v in sorted(adjacency[u]):
                if v not in parent:
                    parent[v] = u
                    nxt.append(v)
        if nxt:
            last = nxt[-1]
        frontier = nxt
    return last, parent


def collapse_line(state: ManyBodyState, events: dict, last: int = LAST_COLLISIONS,
                  anchor: Optional[int] = None) -> CollapseLine:
    """Distinct disks of the last ``last`` recorded collisions, the collapse line through ``anchor`` and its shape.

    ``anchor`` defaults to a disk of the last recorded collision (the trigger's, after a collapse).
    """
    ev_i = np.asarray(events["i"], dtype=np.int64)[-last:]
    ev_j = np.asarray(events["j"], dtype=np.int64)[-last:]
    disks = np.unique(np.concatenate([ev_i, ev_j]))
    empty = np.zeros(0, dtype=np.int64)
    if disks.size == 0:
        return CollapseLine(0, disks, np.zeros(0), np.zeros(0), empty, empty, math.nan, math.nan, math.nan)
    if anchor is None:
        anchor = int(ev_j[-1])
    box = state.box
    dx = state.x[disks] - state.x[anchor]
    dy = state.y[disks] - state.y[anchor]
    dx -= box * np.round(dx / box)
    dy -= box * np.round(dy / box)
    x = state.x[anchor] + dx
    y = state.y[anchor] + dy
    adjacency: dict = {int(d): set() for d in disks}
    for a, b in zip(ev_i, ev_j):
        if a != b:
            adjacency[int(a)].add(int(b))
            adjacency[int(b)].add(int(a))
    _, reach = _farthest(adjacency, int(anchor))
    cluster = np.array(sorted(reach), dtype=np.int64)
    u, _ = _farthest(adjacency, int(anchor))
    v, parent = _farthest(adjacency, u)
    chain = [v]
    while parent[chain[-1]] != -1:
        chain.append(parent[chain[-1]])
    chain = np.array(chain, dtype=np.int64)
    where = {int(d): k for k, d in enumerate(disks)}
    pts = np.column_stack([x[[where[int(d)] for d in chain]], y[[where[int(d)] for d in chain]]])
    if chain.size < 2:
        return CollapseLine(int(ev_i.size), disks, x, y, cluster, chain, 1.0, 0.0, 0.0)
    bonds = np.diff(pts, axis=0)
    lengths = np.hypot(bonds[:, 0], bonds[:, 1])
    contour = float(lengths.sum())
    straight = float(np.hypot(*(pts[-1] - pts[0]))) / contour if contour > 0 else 1.0
    unit = bonds / np.maximum(lengths, 1e-300)[:, None]
    cosines = np.clip(np.sum(unit[1:] * unit[:-1], axis=1), -1.0, 1.0)
    bend = float(np.degrees(np.mean(np.arccos(cosines)))) if cosines.size else 0.0
    centred = pts - pts.mean(axis=0)
    _, evecs = np.linalg.eigh(centred.T @ centred)
    axis = evecs[:, -1]
    across = centred @ np.array([-axis[1], axis[0]])
    return CollapseLine(int(ev_i.size), disks, x, y, cluster, chain, straight,
                        float(np.sqrt(np.mean(across ** 2)) / 2.0), bend)


# ================================================================================================ driver ====
@dataclass(frozen=True)
class RunSettings:
    """How a many-body run is carried out and when it stops.

    threshold:          separation criterion (units of R), default 1e-12, at least MIN_THRESHOLD = 1e-14;
    max_collisions:     cap on collisions, 1 <= max_collisions <= 10^15 (None: no cap);
    max_collisions_per_particle: cap on 2 C / N, > 0 (None: no cap);
    max_wall_time:      cap in seconds of wall time (None: none);
    chunk_collisions:   collisions per kernel call (None: N/4, i.e. 0.5 collisions per disk, at least 256);
    max_events_per_chunk: event cap of one chunk (None: :func:`runaway_event_cap`: RUNAWAY_FACTOR times the cell
                        crossings per collision a homogeneous gas at this density has), the guard against runaway
                        crossings (a cluster drifting as a block);
    keep_events:        collisions kept in the ring buffer (events.csv), 200 <= keep_events <= 10^7;
    rescale:            rescale velocities of a cooling system by powers of two (exact; recorded);
    stop_on_false_alarm: stop at an unconfirmed trigger too (default: record it and go on).

    Error messages name the CLI options: max_cpp, max_wall, events.
    """

    threshold: float = DEFAULT_THRESHOLD
    max_collisions: Optional[int] = None
    max_collisions_per_particle: Optional[float] = 1e5
    max_wall_time: Optional[float] = None
    chunk_collisions: Optional[int] = None
    max_events_per_chunk: Optional[int] = None
    keep_events: int = 1000
    rescale: bool = True
    stop_on_false_alarm: bool = False

    def __post_init__(self):
        check_range("threshold", self.threshold, MIN_THRESHOLD, 1.0)
        if self.max_collisions is not None:
            object.__setattr__(self, "max_collisions", int(check_range("max_collisions", self.max_collisions, 1,
                                                                       MAX_COLLISIONS_CAP)))
        if self.max_collisions_per_particle is not None:
            check_range("max_cpp", self.max_collisions_per_particle, 0.0, lo_open=True)
        if self.max_wall_time is not None:
            check_range("max_wall", self.max_wall_time, 0.0, lo_open=True)
        if self.chunk_collisions is not None:
            check_range("chunk_collisions", self.chunk_collisions, 1)
        if self.max_events_per_chunk is not None:
            check_range("max_events_per_chunk", self.max_events_per_chunk, 1)
        object.__setattr__(self, "keep_events", int(check_range("events", self.keep_events, LAST_COLLISIONS,
                                                                MAX_KEEP_EVENTS)))


#: Runaway guard: a chunk may have at most this many times the cell crossings per collision of a homogeneous gas
#: at the run's density (:func:`expected_crossings_per_collision`). A cluster drifting as a block crosses cells
#: without colliding; a gas - dense or dilute - stays within a few times the expected ratio.
RUNAWAY_FACTOR = 100.0


def expected_crossings_per_collision(box: float, n: int, cell: float) -> float:
    """Cell crossings per collision of a homogeneous Maxwellian gas: ``sqrt(2) / (nu g(2) s)``, any temperature.

    Crossing rate per disk ``<|v_x| + |v_y|> / s = 2 sqrt(2 T / pi) / s``; collision rate per disk
    :func:`enskog_collision_frequency` ``= 4 (nu / pi) g(2) sqrt(pi T)``; each collision involves two disks, so
    crossings per collision = 2 x ratio = ``sqrt(2) / (nu g(2) s)`` (T cancels). ``s`` is the cell side.
    """
    nu = n * math.pi / box ** 2
    return math.sqrt(2.0) / (nu * henderson_contact_value(nu) * cell)


def runaway_event_cap(collisions: int, n: int, expected: float) -> int:
    """Event cap of a chunk of ``collisions`` collisions: each collision, its invalidated prediction and
    ``RUNAWAY_FACTOR x expected`` crossings, plus ``10 n`` for the first crossings of every disk."""
    return int(collisions * (2.0 + RUNAWAY_FACTOR * expected) + 10 * n)


@dataclass(frozen=True)
class Progress:
    """What the observer receives after each chunk (physical units)."""

    collisions: int
    collisions_per_particle: float
    time: float
    t_tr: float
    t_rot: float
    wall: float
    collisions_per_second: float
    false_alarms: int


@dataclass(frozen=True, eq=False)
class ManyBodyResult:
    """Outcome of :func:`simulate`.

    status/message: final status name (core.status) and sentence. ``collapsed`` means a confirmed collapse;
    an unconfirmed trigger that stopped the run (``stop_on_false_alarm``) has status ``collapsed`` too but
    ``verdict = 'false alarm'`` - read ``verdict``.
    verdict:   'confirmed collapse', 'false alarm' (raw trigger, not confirmed) or 'no collapse'.
    trigger:   raw trigger of the final stop (dict: collision, i, j, gap, time) or None; confirmation: its verdict.
    false_alarms: unconfirmed raw triggers passed over (list of dicts).
    state:     final state; events: recorded collisions (columns); energy: time series columns;
    line:      the last 200 collisions' disks and line measures; counts: engine counters; timings in s.
    """

    status: str
    message: str
    verdict: str
    params: CollisionParams
    settings: RunSettings
    n: int
    nu: float
    box: float
    collisions: int
    collisions_per_particle: float
    time: float
    trigger: Optional[dict]
    confirmation: Optional[Confirmation]
    false_alarms: list
    state: ManyBodyState
    events: dict
    energy: dict
    line: CollapseLine
    counts: dict
    worst_contact_gap: float
    wall_time: float
    collisions_per_second: float

    def summary(self) -> dict:
        """Flat summary (for the table, JSON and metadata)."""
        out = {
            "status": self.status, "verdict": self.verdict, "message": self.message, "n": self.n, "nu": self.nu,
            "box_side": self.box, "r": self.params.r, "eta": self.params.eta, "I": self.params.I,
            "collisions": self.collisions, "collisions_per_particle": self.collisions_per_particle,
            "time": self.time, "distinct_disks_last_200": int(self.line.disks.size),
            "cluster_disks": int(self.line.cluster.size), "line_disks": int(self.line.chain.size),
            "line_straightness": self.line.straightness, "line_transverse_rms_diameters": self.line.transverse_rms,
            "line_mean_bend_deg": self.line.mean_bend_deg, "false_alarms": len(self.false_alarms),
            "wall_time_s": self.wall_time, "collisions_per_second": self.collisions_per_second,
            "worst_contact_gap": self.worst_contact_gap, **{f"count_{k}": v for k, v in self.counts.items()},
        }
        if self.trigger is not None:
            out.update({f"trigger_{k}": v for k, v in self.trigger.items()})
        if self.confirmation is not None:
            out["confirmation"] = self.confirmation.reason
        return out



# ============================================================================================ checkpoints ===
#: File name of the checkpoint inside ``--out``.
CHECKPOINT_NAME = "checkpoint.npz"
#: Layout version of the checkpoint (bumped when the engine's arrays change).
CHECKPOINT_VERSION = 1
#: Wall seconds between checkpoints at chunk boundaries (one more is written at every stop and on interruption).
#: A checkpoint of N disks is ~ 300 N bytes; every 30 s keeps its cost far below 1% of the run.
CHECKPOINT_INTERVAL = 30.0
#: The Engine's arrays that make up its full state (everything the kernels read or write).
ENGINE_ARRAYS = ("P", "Q", "w", "tlast", "lastp", "head", "heap", "hkey", "hpos", "dkey", "gdisk", "ev_coll",
                 "ev_time", "ev_i", "ev_j", "ev_gap", "ev_own", "ev_un", "counters", "clock", "omega_const")
_SERIES = ("time", "collisions", "collisions_per_particle", "t_tr", "t_rot")


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A saved run: the engine's full state and the driver's (energy samples, false alarms, next sample).

    Restoring it (:func:`resume`) continues the event sequence bit for bit: the arrays are the kernel's own.
    """

    params: CollisionParams
    arrays: dict
    box: float
    series: dict
    next_sample: float
    false_alarms: list
    wall_time: float


def save_checkpoint(path, engine: "Engine", series: dict, next_sample: float, false_alarms: list,
                    wall_time: float) -> None:
    """Write the checkpoint atomically: ``np.savez`` into a temporary file beside ``path``, then ``os.replace``."""
    path = Path(path)
    k = min(len(v) for v in series.values())  # an interrupt between two appends leaves unequal lengths
    meta = {"version": CHECKPOINT_VERSION, "n": engine.n, "box": engine.box, "r": engine.params.r,
            "eta": engine.params.eta, "I": engine.params.I, "next_sample": float(next_sample),
            "false_alarms": false_alarms, "wall_time": float(wall_time)}
    payload = {name: np.ascontiguousarray(getattr(engine, name)) for name in ENGINE_ARRAYS}
    payload.update({f"series_{name}": np.asarray(series[name][:k], dtype=float) for name in _SERIES})
    payload["meta"] = np.array(json.dumps(meta))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as handle:
            np.savez(handle, **payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def load_checkpoint(path) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`; :class:`InputFileError` if it is missing or broken."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no checkpoint to resume from (run once with --out first)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: np.array(data[name]) for name in ENGINE_ARRAYS}
            series = {name: list(np.array(data[f"series_{name}"]).tolist()) for name in _SERIES}
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise InputFileError(path, f"not a readable checkpoint ({type(exc).__name__})") from None
    if meta.get("version") != CHECKPOINT_VERSION:
        raise InputFileError(path, f"checkpoint version {meta.get('version')!r}, this version reads "
                                   f"{CHECKPOINT_VERSION}")
    n = int(meta["n"])
    if arrays["P"].shape != (n, 8) or arrays["Q"].shape != (n, 8) or arrays["counters"].shape != (mbk.N_COUNTERS,) \
            or arrays["clock"].shape != (mbk.N_CLOCK,) or arrays["lastp"].shape != (n,):
        raise InputFileError(path, "checkpoint arrays do not fit together (truncated or from another version)")
    series["collisions"] = [int(v) for v in series["collisions"]]
    return Checkpoint(CollisionParams(float(meta["r"]), float(meta["eta"]), float(meta["I"])), arrays,
                      float(meta["box"]), series, float(meta["next_sample"]), list(meta["false_alarms"]),
                      float(meta["wall_time"]))


_PRECISION_WHY = {mbk.WHY_CONTACT: "a predicted contact was off by more than the contact tolerance",
                  mbk.WHY_ZERO_PROGRESS: "the clock stopped advancing (many zero time steps)",
                  mbk.WHY_NONFINITE: "non-finite or past event times appeared",
                  mbk.WHY_OVERLAP: "a pair left in contact drifted into an overlap beyond the contact tolerance"}


def simulate(params: CollisionParams, state: Optional[ManyBodyState], settings: RunSettings = RunSettings(), *,
             observer: Optional[Callable[[Progress], None]] = None,
             should_stop: Optional[Callable[[], bool]] = None, checkpoint=None,
             restored: Optional[Checkpoint] = None) -> ManyBodyResult:
    """Run the event-driven simulation of ``state`` under ``params`` until a stop condition; see the module doc.

    Chunks of ``settings.chunk_collisions`` collisions; after each the observer gets a :class:`Progress` and the
    energy time series gets a sample (dense early, then about 1% apart in collisions per disk). A raw trigger of
    the separation criterion is checked by :func:`confirm_trigger`: confirmed -> stop 'collapsed'; not confirmed
    -> recorded as a false alarm and the run goes on (or stops, with ``stop_on_false_alarm``). KeyboardInterrupt
    or ``should_stop()`` end the run with status 'interrupted', keeping everything computed.

    ``checkpoint`` (a file path): the engine's full state is saved there (:func:`save_checkpoint`, atomic) every
    :data:`CHECKPOINT_INTERVAL` wall seconds at a chunk boundary, at every stop and on interruption.
    ``restored`` (a :class:`Checkpoint`; ``params`` and ``state`` are then taken from it) continues a saved run bit
    for bit - :func:`resume`. The collision caps count from the start of the original run.
    """
    wall0 = _time.perf_counter()
    if restored is not None:
        engine = Engine.restore(restored)
        params = engine.params
        wall_before = restored.wall_time
    else:
        engine = Engine(state, params, ring=settings.keep_events, rescale=settings.rescale)
        wall_before = 0.0
    n = engine.n
    chunk = settings.chunk_collisions or max(256, n // 4)
    expected = expected_crossings_per_collision(engine.box, n, engine.s)
    cap = settings.max_collisions
    if settings.max_collisions_per_particle is not None:
        by_cpp = int(math.ceil(settings.max_collisions_per_particle * n / 2.0))
        cap = by_cpp if cap is None else min(cap, by_cpp)
    series = {"time": [], "collisions": [], "collisions_per_particle": [], "t_tr": [], "t_rot": []}
    next_sample = [0.0]
    if restored is not None:
        series = {k: list(v) for k, v in restored.series.items()}
        next_sample = [restored.next_sample]
    last_saved = [_time.perf_counter()]

    def save():
        if checkpoint is not None:
            save_checkpoint(checkpoint, engine, series, next_sample[0], false_alarms,
                            wall_before + _time.perf_counter() - wall0)
            last_saved[0] = _time.perf_counter()

    def sample(force=False):
        cpp = 2.0 * engine.collisions / n
        if series["collisions"] and series["collisions"][-1] == engine.collisions:
            return
        if force or cpp >= next_sample[0]:
            t_tr, t_rot = engine.temperatures()
            for k, v in zip(series, (engine.time, engine.collisions, cpp, t_tr, t_rot)):
                series[k].append(v)
            next_sample[0] = max(cpp + 0.5, cpp * 1.01)

    sample(force=True)
    trigger = None
    confirmation = None
    false_alarms = [] if restored is None else list(restored.false_alarms)
    code = codes.RUNNING
    detail = ""
    try:
        while True:
            todo = chunk if cap is None else min(chunk, cap - engine.collisions)
            if todo <= 0:
                code = codes.MAX_COLLISIONS
                detail = f" ({engine.collisions} collisions, {2.0 * engine.collisions / n:.6g} per disk)"
                break
            max_events = settings.max_events_per_chunk or runaway_event_cap(todo, n, expected)
            code = engine.run_chunk(todo, max_events, settings.threshold)
            sample()
            if observer is not None:
                wall = _time.perf_counter() - wall0
                t_tr, t_rot = engine.temperatures()
                observer(Progress(engine.collisions, 2.0 * engine.collisions / n, engine.time, t_tr, t_rot, wall,
                                  engine.collisions / max(wall, 1e-9), len(false_alarms)))
            if code == codes.COLLAPSED:
                i = int(engine.counters[mbk.C_TRIGGER_I])
                j = int(engine.counters[mbk.C_TRIGGER_J])
                trigger = {"collision": engine.collisions - 1, "i": i, "j": j,
                           "gap": float(engine.clock[mbk.F_TRIGGER_GAP]), "time": engine.time}
                confirmation = confirm_trigger(engine.events(), i, j)
                if confirmation.confirmed or settings.stop_on_false_alarm:
                    break
                false_alarms.append({**trigger, "reason": confirmation.reason})
                trigger = None
                confirmation = None
                code = codes.RUNNING
                continue
            if code != codes.RUNNING:
                if code == codes.PRECISION_LOST:
                    why = _PRECISION_WHY.get(int(engine.counters[mbk.C_PRECISION_WHY]), "")
                    detail = f" ({why}; worst contact gap {engine.clock[mbk.F_WORST_CONTACT]:.3g})" if why else ""
                elif code == codes.MAX_EVENTS:
                    detail = (f" ({max_events} events in one chunk of at most {todo} collisions, more than "
                              f"{RUNAWAY_FACTOR:g} x the {expected:.3g} cell crossings per collision of a "
                              f"homogeneous gas at this density; {int(engine.counters[mbk.C_CROSSINGS])} crossings "
                              "so far)")
                break
            if settings.max_wall_time is not None and _time.perf_counter() - wall0 > settings.max_wall_time:
                code = codes.WALL_TIME
                break
            if should_stop is not None and should_stop():
                code = codes.INTERRUPTED
                break
            if checkpoint is not None and _time.perf_counter() - last_saved[0] > CHECKPOINT_INTERVAL:
                save()
    except KeyboardInterrupt:
        code = codes.INTERRUPTED
    sample(force=True)
    try:
        save()
    except KeyboardInterrupt:  # a second Ctrl-C while saving: the previous checkpoint stays (atomic replace)
        code = codes.INTERRUPTED
    wall = _time.perf_counter() - wall0
    final = engine.state()
    events = engine.events()
    line = collapse_line(final, events, anchor=None if trigger is None else trigger["j"])
    if code == codes.COLLAPSED:
        verdict = "confirmed collapse" if confirmation.confirmed else "false alarm"
    else:
        verdict = "no collapse"
    message = status_names.status_message(code) + detail
    if code == codes.COLLAPSED:
        message += f"; {confirmation.reason}"
    if false_alarms:
        message += f"; {len(false_alarms)} unconfirmed trigger(s) passed over"
    counts = {"events": int(engine.counters[mbk.C_EVENTS]), "crossings": int(engine.counters[mbk.C_CROSSINGS]),
              "invalid_predictions": int(engine.counters[mbk.C_INVALID]),
              "reorigins": int(engine.counters[mbk.C_REORIGINS]),
              "rescalings": int(engine.counters[mbk.C_RESCALES]), "velocity_scale": engine.scale}
    return ManyBodyResult(
        status=status_names.status_name(code), message=message, verdict=verdict, params=params, settings=settings,
        n=n, nu=final.nu, box=engine.box, collisions=engine.collisions,
        collisions_per_particle=2.0 * engine.collisions / n, time=engine.time, trigger=trigger,
        confirmation=confirmation, false_alarms=false_alarms, state=final, events=events,
        energy={k: np.asarray(v) for k, v in series.items()}, line=line, counts=counts,
        worst_contact_gap=float(engine.clock[mbk.F_WORST_CONTACT]), wall_time=wall,
        collisions_per_second=engine.collisions / max(wall, 1e-9))


def resume(path, settings: RunSettings = RunSettings(), *, observer: Optional[Callable[[Progress], None]] = None,
           should_stop: Optional[Callable[[], bool]] = None) -> ManyBodyResult:
    """Continue the run saved in the checkpoint file ``path`` bit for bit, saving new checkpoints to it.

    The physics (r, eta, I, all engine arrays, clock, velocity scale, time origin, counters, event queue) comes
    from the checkpoint; the stop conditions from ``settings`` (caps count from the start of the original run, so
    a run cut at N collisions and resumed with ``max_collisions = 2N`` ends exactly as one run of 2N collisions).
    The ring buffer keeps its saved length (``settings.keep_events`` is not applied).
    Unlike :func:`read_state` + :func:`simulate` (a *new* run from a configuration: fresh predictions, clock,
    time origin and velocity scale), this is the same run.
    """
    saved = load_checkpoint(path)
    return simulate(saved.params, None, settings, observer=observer, should_stop=should_stop, checkpoint=path,
                    restored=saved)


# ============================================================================================ brute force ===
def brute_force_run(state: ManyBodyState, params: CollisionParams, collisions: int, number=float) -> list:
    """The slow, obviously correct twin: O(N^2) event search, all disks advanced together, global coordinates.

    Each step: for every pair and each of the 9 periodic images of j (offsets -L, 0, L in x and y), the pair
    collision time :func:`collision_time_twin`; the earliest is carried out with :func:`collide_twin`.
    Assumes that no pair travels more than one box relative to each other between two collisions (true for
    any dense enough gas). Generic over the number type (``float`` or ``mpmath.mpf``).
    Returns ``[(time, i, j, gap_after_previous), ...]`` with i < j; the gap is the pair's gap right after the
    previous collision (``inf`` for the first), the quantity of the separation criterion.
    """
    n = state.n
    box = number(state.box)
    x = [number(float(v)) for v in state.x]
    y = [number(float(v)) for v in state.y]
    vx = [number(float(v)) for v in state.vx]
    vy = [number(float(v)) for v in state.vy]
    w = [number(float(v)) for v in state.omega] if params.rotating else [number(0)] * n
    coeffs = params.coefficients(number)
    now = number(0)
    out = []
    images = [(a * box, b * box) for a in (-1, 0, 1) for b in (-1, 0, 1)]
    for _ in range(collisions):
        best = math.inf
        pair = None
        for i in range(n):
            for j in range(i + 1, n):
                dvx, dvy = vx[j] - vx[i], vy[j] - vy[i]
                for ox, oy in images:
                    dt = collision_time_twin((x[j] - x[i] + ox, y[j] - y[i] + oy), (dvx, dvy))
                    if dt < best:
                        best, pair = dt, (i, j, ox, oy)
        if pair is None:
            break
        if best < 0:
            best = number(0)
        i, j, ox, oy = pair
        dx_prev, dy_prev = x[j] - x[i] + ox, y[j] - y[i] + oy
        gap = math.inf
        if out:
            e = contact_excess_twin(dx_prev, dy_prev)
            gap = e / (sqrt(e + 4) + 2)
        for k in range(n):
            x[k] = x[k] + vx[k] * best
            y[k] = y[k] + vy[k] * best
            x[k] -= box * int(math.floor(float(x[k] / box)))
            y[k] -= box * int(math.floor(float(y[k] / box)))
        now = now + best
        dx, dy = x[j] - x[i], y[j] - y[i]
        dx -= box * round(float(dx / box))
        dy -= box * round(float(dy / box))
        dist = sqrt(dx * dx + dy * dy)
        normal = (dx / dist, dy / dist)
        vi, vj, wi, wj = collide_twin((vx[i], vy[i]), (vx[j], vy[j]), w[i], w[j], normal, params, coeffs)
        vx[i], vy[i] = vi
        vx[j], vy[j] = vj
        w[i], w[j] = wi, wj
        out.append((now, i, j, gap))
    return out


def engine_run(state: ManyBodyState, params: CollisionParams, collisions: int) -> list:
    """The engine's first ``collisions`` collisions as ``[(time, i, j, gap_after_previous), ...]`` (the twin's form)."""
    engine = Engine(state, params, ring=max(collisions, 1), rescale=False)
    code = engine.run_chunk(collisions, 1000 * collisions + 10 * state.n, 0.0 + 1e-300)
    if code not in (codes.RUNNING, codes.FLEW_APART):
        raise RunError(f"engine stopped with status {status_names.status_name(code)}")
    ev = engine.events()
    return [(float(t), int(i), int(j), float(g)) for t, i, j, g in
            zip(ev["time"], ev["i"], ev["j"], ev["gap_after_previous"])]


# ================================================================================================ ensemble ==
@dataclass(frozen=True)
class EnsembleSpec:
    """One ensemble member: r, eta, I, n, nu, the initial-state seed key and the run settings (picklable)."""

    r: float
    eta: float
    inertia: float
    n: int
    nu: float
    seed: int
    member: int
    settings: RunSettings
    placement: str = "random"


def run_member(spec: EnsembleSpec) -> dict:
    """Run one ensemble member (module-level, for the back-end's workers); returns a small summary dict.

    The initial state depends on ``(seed, member)`` only, not on r: every r value sees the same K initial
    states (common random numbers), so differences between r values are not sampling noise of the scenes.
    A member interrupted by Ctrl-C re-raises KeyboardInterrupt, so the ensemble stops as a whole.
    """
    params = CollisionParams(spec.r, spec.eta, spec.inertia)
    seq = np.random.SeedSequence(spec.seed, spawn_key=(spec.member,))
    state_seed = int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
    state = initial_state(spec.n, spec.nu, seed=state_seed, inertia=spec.inertia, rotating=params.rotating,
                          placement=spec.placement)
    res = simulate(params, state, spec.settings)
    if res.status == status_names.status_name(codes.INTERRUPTED):
        # Ctrl-C in this process (serial back-end): stop the whole ensemble, not just this member.
        raise KeyboardInterrupt
    return {"r": spec.r, "member": spec.member, "status": res.status, "verdict": res.verdict,
            "collisions_per_particle": res.collisions_per_particle, "time": res.time,
            "distinct_disks": int(res.line.disks.size), "straightness": res.line.straightness,
            "false_alarms": len(res.false_alarms), "wall_time": res.wall_time}


@dataclass(frozen=True, eq=False)
class EnsembleResult:
    """Fraction of runs that end in a confirmed collapse, per r (arrays over ``r``), and every member's summary.

    The question an ensemble answers is Sec. V's: does a run collapse within its length (the collision caps
    ``--max-collisions`` / ``--max-cpp``)? A run that reaches the cap without collapsing has answered "no" and is
    counted (``capped``, part of ``runs``); runs stopped for other reasons (:data:`UNDECIDED_STATUSES`: runaway
    events, lost precision, interruption, wall time) decided nothing and are counted apart (``undecided``).
    runs: decided runs per r (the denominator, capped ones included). stderr: binomial standard error ``sqrt(p (1 - p) / runs)``; ci_low,
    ci_high: the 95% Wilson score interval (meaningful also at p = 0 or 1, where the standard error vanishes;
    nan where no run was decided).
    """

    status: str
    message: str
    r: np.ndarray
    runs: np.ndarray
    collapsed: np.ndarray
    fraction: np.ndarray
    stderr: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    members: list
    undecided: np.ndarray = None
    capped: np.ndarray = None

    def columns(self) -> dict:
        undecided = np.zeros_like(self.runs) if self.undecided is None else self.undecided
        capped = np.zeros_like(self.runs) if self.capped is None else self.capped
        return {"r": self.r, "runs": self.runs, "collapsed": self.collapsed, "capped": capped,
                "undecided": undecided, "fraction": self.fraction, "stderr": self.stderr, "ci95_low": self.ci_low, "ci95_high": self.ci_high}


def wilson_interval(successes, trials, z: float = 1.959963984540054) -> tuple[np.ndarray, np.ndarray]:
    """95% Wilson score interval of a binomial proportion (arrays; nan where ``trials == 0``).

    With ``p = k / n``, ``c = p + z^2 / (2n)`` and ``h = z sqrt(p (1 - p) / n + z^2 / (4 n^2))`` the bounds are
    ``(c -+ h) / (1 + z^2 / n)``. Since ``c^2 - h^2 = p^2 (1 + z^2 / n)``, the lower bound equals ``p^2 / (c + h)``
    and (by the symmetry p -> 1 - p) the upper bound ``1 - (1 - p)^2 / (c' + h)`` with ``c' = 1 - p + z^2 / (2n)``:
    no cancellation, exactly 0 at k = 0 and exactly 1 at k = n, and ``low <= p <= high`` always.
    """
    k = np.asarray(successes, dtype=float)
    n = np.asarray(trials, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        q = (n - k) / n
        zz = z * z / (2.0 * n)
        h = z * np.sqrt(p * q / n + z * z / (4.0 * n * n))
        low = p * p / (p + zz + h)
        high = 1.0 - q * q / (q + zz + h)
    ok = n > 0
    return (np.where(ok, np.clip(low, 0.0, np.where(ok, p, 0.0)), np.nan),
            np.where(ok, np.clip(high, np.where(ok, p, 1.0), 1.0), np.nan))


#: Member statuses that decide nothing about collapse within the run length: the run was stopped by something
#: else than its collision cap (runaway event count, lost precision, interruption, wall time).
UNDECIDED_STATUSES = ("max_events", "precision_lost", "interrupted", "wall_time")

#: The status of a run that reached its collision cap: "no collapse within the run length", a decided outcome.
CAPPED_STATUS = "max_collisions"


def member_decided(member: dict) -> bool:
    """True if an ensemble member's run decided the question: it collapsed, or reached its collision cap without."""
    return member["status"] not in UNDECIDED_STATUSES


def check_ensemble(r_values, eta: float, inertia: float, n: int, nu: float, *, seeds: int, workers=None,
                   scheduler=None) -> list:
    """Validate everything an ensemble needs before any work or output; returns the r values as floats.

    Raises :class:`ParameterError` for any r outside [0, 1], eta, I, seeds outside 1..MAX_SEEDS, n, nu, the
    cell layout and the back-end options (--workers, --scheduler).
    """
    from collapsecli.core.backend import check_backend_options

    r_list = [check_range("r", r, 0.0, 1.0) for r in np.atleast_1d(np.asarray(r_values, dtype=float))]
    CollisionParams(r_list[0], eta, inertia)  # validates eta and I
    check_range("seeds", seeds, 1, MAX_SEEDS)
    nu = check_range("nu", nu, 0.0, math.pi / 4, lo_open=True, hi_open=True)
    n = check_disk_count(n, nu)
    cell_layout(box_side(n, nu), n)
    check_backend_options(workers, scheduler)
    return r_list


def ensemble(r_values, eta: float, inertia: float, n: int, nu: float = DEFAULT_NU, *, seeds: int = 8, seed: int = 0,
             settings: RunSettings = RunSettings(), placement: str = "random", workers: Optional[int] = None,
             scheduler: Optional[str] = None, observer: Optional[Callable[[int, int, dict], None]] = None
             ) -> EnsembleResult:
    """``seeds`` independent runs at each r on the shared back-end (:mod:`collapsecli.core.backend`).

    Returns the fraction of confirmed collapses per r with its binomial standard error and Wilson interval.
    ``observer(done, total, member_summary)`` is called in this process as runs finish.
    """
    from collapsecli.core.backend import open_backend

    # fail early on bad input rather than in every worker
    r_values = check_ensemble(r_values, eta, inertia, n, nu, seeds=seeds, workers=workers, scheduler=scheduler)
    seeds = int(seeds)
    specs = [EnsembleSpec(float(r), float(eta), float(inertia), int(n), float(nu), int(seed), k, settings, placement)
             for r in r_values for k in range(seeds)]
    results: list = [None] * len(specs)
    done = [0]

    def on_result(index, spec, result):
        results[index] = result
        done[0] += 1
        if observer is not None:
            observer(done[0], len(specs), result)

    status = "completed"
    message = f"{len(specs)} runs"
    try:
        with open_backend(workers=workers, scheduler=scheduler, preload=["collapsecli.core.many_body"]) as backend:
            backend.map(run_member, specs, on_result)
    except KeyboardInterrupt:
        status = status_names.status_name(codes.INTERRUPTED)
        message = f"interrupted after {done[0]} of {len(specs)} runs"
    r_arr = np.asarray(r_values)
    runs = np.zeros(len(r_values), dtype=np.int64)
    coll = np.zeros(len(r_values), dtype=np.int64)
    undecided = np.zeros(len(r_values), dtype=np.int64)
    capped = np.zeros(len(r_values), dtype=np.int64)
    for idx, res in enumerate(results):
        if res is None:
            continue
        ir = idx // seeds
        if not member_decided(res):
            undecided[ir] += 1
            continue
        runs[ir] += 1
        coll[ir] += res["verdict"] == "confirmed collapse"
        capped[ir] += res["status"] == CAPPED_STATUS
    frac = np.where(runs > 0, coll / np.maximum(runs, 1), np.nan)
    err = np.where(runs > 0, np.sqrt(frac * (1 - frac) / np.maximum(runs, 1)), np.nan)
    low, high = wilson_interval(coll, runs)
    if undecided.sum():
        message += (f"; {int(undecided.sum())} run(s) undecided (cut short: {', '.join(UNDECIDED_STATUSES)}) are "
                    "counted apart; the fractions and intervals are over the decided runs only")
    if capped.sum():
        message += (f"; {int(capped.sum())} run(s) reached the collision cap without collapsing and count as "
                    "'no collapse within the run length'")
    return EnsembleResult(status, message, r_arr, runs, coll, frac, err, low, high,
                          [m for m in results if m is not None], undecided, capped)
