"""Many-body scenes: the periodic box and its cells, :class:`ManyBodyState`, random initial states and the check
of a state (validation only; state files are read and written by :mod:`collapsecli.io.scenes`).

Units (DESIGN.md section 2): lengths in disk radii R, masses in m, velocities in v0 with the initial translational
temperature ``T0 = <v_x^2> = 1``, spins in v0 / R. ``N`` disks of area ``pi`` fill a square periodic box of side
``L = sqrt(N pi / nu)`` at area fraction ``nu``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from collapsecli.core.errors import InputFileError, ParameterError
from collapsecli.core.params import check_range
from collapsecli.kernels import many_body as mbk
from collapsecli.kernels import placement as rsa_kernel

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
#: Memory one run may plan for (bytes). The machine class of the project has 24 GiB; 8 GiB leaves room for the
#: figures, the output columns and other processes. N and the cell grid are bounded by it up front.
MEMORY_BUDGET = 8 * 2 ** 30
#: Bytes per disk at run time: the P and Q rows (2 x 64), tlast, last partner, queue key (3 x 8), the initial and
#: final state columns (2 x 5 x 8), placement coordinates (2 x 8), the heap per group (< 8) and the output copies
#: of positions (2 x 8): about 290; 512 is a safe upper bound.
BYTES_PER_DISK = 512
#: Bytes per cell: the cell head (8) and the placement cell list (PLACEMENT_CELL_CAPACITY x 8 + 8) = 80.
BYTES_PER_CELL = 80
#: Initial positions offered by :func:`initial_state`.
PLACEMENTS = ("random", "lattice")


# ======================================================================================== box and cells ====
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


def check_area_fraction(nu: float) -> float:
    """``nu`` in ``(0, pi/4)`` (below the square-lattice packing), else :class:`ParameterError` naming ``--nu``."""
    return check_range("nu", nu, 0.0, math.pi / 4, lo_open=True, hi_open=True)


# ================================================================================================ state ====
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
        """``{x, y, vx, vy, omega, box}`` for ``state.csv``: the box side on every row, so that the file read out of
        its folder still runs in its own box (:func:`collapsecli.io.scenes.read_state`)."""
        return {"x": self.x, "y": self.y, "vx": self.vx, "vy": self.vy, "omega": self.omega,
                "box": np.full(self.x.shape, float(self.box))}


def check_state(state: ManyBodyState, source="state") -> None:
    """Raise :class:`InputFileError` (naming ``source``) for non-finite values, positions outside the box or
    overlapping disks (a surface gap below ``-CONTACT_TOLERANCE`` in the engine's own arithmetic)."""
    for name, col in state.columns().items():
        if not np.all(np.isfinite(col)):
            raise InputFileError(source, f"column {name} has non-finite values")
    if np.any(state.x < 0) or np.any(state.x >= state.box) or np.any(state.y < 0) or np.any(state.y >= state.box):
        raise InputFileError(source, f"positions must lie in [0, {state.box!r}) (the box side)")
    m, s = cell_layout(state.box, state.n)
    gap = float(mbk.resting_min_gap(np.asarray(state.x, dtype=float), np.asarray(state.y, dtype=float), m, s))
    if gap < -mbk.CONTACT_TOLERANCE:
        raise InputFileError(source, f"disks overlap (smallest surface gap {gap:.3g})")


# ============================================================================================ placement ====
def _place_random(n: int, box: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random sequential addition: uniform candidates, each kept if it overlaps no disk placed so far."""
    m, s = cell_layout(box)
    x = np.zeros(n)
    y = np.zeros(n)
    cells = -np.ones(m * m * rsa_kernel.PLACEMENT_CELL_CAPACITY, dtype=np.int64)
    fill = np.zeros(m * m, dtype=np.int64)
    placed = 0
    attempts = 0
    limit = RSA_ATTEMPTS_PER_DISK * n
    while placed < n and attempts < limit:
        batch = min(limit - attempts, max(1024, 4 * (n - placed)))
        placed = int(rsa_kernel.place_random(x, y, placed, cells, fill, box, m, s, rng.random(2 * batch)))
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


def _check_scene_options(n, nu, placement, temperature) -> tuple[int, float, float]:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer, float, np.floating)) or \
            not math.isfinite(n) or n != int(n):  # 64.5 disks, True or "64" would be truncated or fail later
        raise ParameterError("n", n, "a whole number of disks n >= 2")
    if int(n) < 2:
        raise ParameterError("n", n, "n >= 2")
    nu = check_area_fraction(nu)
    n = check_disk_count(n, nu)
    if placement not in PLACEMENTS:
        raise ParameterError("placement", placement, " or ".join(PLACEMENTS))
    if placement == "random" and nu > RSA_MAX_NU:
        raise ParameterError("nu", nu, f"nu <= {RSA_MAX_NU} for placement 'random' (jamming limit 0.547)",
                             "use --placement lattice")
    temperature = check_range("temperature", temperature, 0.0, None, lo_open=True)
    return n, nu, temperature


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
    n, nu, temperature = _check_scene_options(n, nu, placement, temperature)
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**63:
        raise ParameterError("seed", seed, "a whole number 0 <= seed <= 2^63 - 1")
    inertia = check_range("I", inertia, 0.0, None, lo_open=True)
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
