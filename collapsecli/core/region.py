"""The collapse region of the linear three-body theory (paper Fig. 3): every interval of r where collapse is possible.

For each point of a grid of (eta, theta) at fixed I, the set of r in [0, 1] where the criterion of
:mod:`collapsecli.core.linear_recursion` holds is found as a union of intervals (not only a supremum: DESIGN.md
erratum 4, in a thin wedge of large theta and slightly negative eta the set is (r_lo, r_hi) with r_lo > 0), together
with the condition that fails at each end:

- ``lambda^3=r``          the flat-surface condition lambda^3 > r fails (t_i stops shrinking faster than |V|);
- ``negative_takes_over`` a negative real eigenvalue becomes the dominant one (modulus tie of +x and -x);
- ``complex_takes_over``  a complex pair's modulus overtakes the dominant real eigenvalue;
- ``double_root``         the dominant real eigenvalue merges with the next real one into a complex pair;
- ``modulus_tie``, ``lambda=1``: rarer ends; ``r=0``, ``r=1``: the ends of the domain.

Method: a scan over r on ``scan + 1`` equally spaced values, then bisection of every change of the verdict to
``tol`` in r (compiled, :func:`collapsecli.kernels.linear.region_intervals`, on slices of the points in parallel
threads), in chunks of grid points so that memory stays bounded and an observer can report progress. The slow twin
:func:`collapse_intervals_twin` does the same per point with numpy's eigensolver and plain Python.

Accuracy: a boundary is the midpoint of a final bracket of width <= tol, so it is within tol/2 of where the float64
verdict changes. That verdict is exact up to round-off of the eigenvalues (backward-stable solvers, errors of a few
ulp of |lambda|) and the tie band :data:`~collapsecli.core.linear_recursion.TIE_RTOL` (16 ulp); a boundary defined by
a modulus difference ``m(r)`` therefore moves by about ``1e-15 / |dm/dr|``, negligible except at the modulus tie of
the two eigenvalues near +-1 as eta -> 1: their moduli differ by ``(1 - eta)(nu - mu)`` with ``dm/dr ~ 0.03 (1 -
eta)^2``, so plain float64 moduli would put that boundary off by ~1e-14/(1 - eta)^2 (2e-7 measured at 1 - eta =
1e-3). The pair is therefore refined by its offsets mu, nu (Newton on eq. 9 with the factor 1 - eta divided out,
:func:`~collapsecli.core.linear_recursion.tangential_pair`) and the tie decided on mu vs nu; the remaining error is
~1e-15/(1 - eta), about 1e-10 at 1 - eta = 1e-4 (tests: vs a 50-digit bisection). At double roots the verdict
changes with the sign of a 2x2 discriminant, which is smooth in r, so those boundaries are as accurate as any other.

Speed: along the scan (and the bisection) the quartic is solved by Newton on its factorization into two real
quadratics, warm-started from the neighbouring r (along the scan extrapolated linearly through the two previous
values: 2 steps instead of 3), accepted at a residual of a few ulp, i.e. backward stable like the QR; each step is
the structured 4x4 Jacobian solved by hand in scalars. Roots and factorizations pass between the kernel's helpers as
values, never as work arrays (each array argument of a compiled call costs two atomic reference-count updates).
The companion QR is the fallback whenever Newton does not converge or a root of one factor comes near a root of the
other (the factorization degenerates there, e.g. at double roots), and seeds the first r of each point (~0.6% of
the evaluations in all). The scan is ~94% of the evaluations (~213 per point at scan 200: 201 scan values, ~12
bisection steps on average); threads take slices of :data:`SLICE_POINTS` points in turn.

Intervals narrower than the scan step (1/scan) can be missed when both ends of a scan cell fail the criterion;
refine ``scan`` to find them.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numba
import numpy as np

from collapsecli.core import linear_recursion as lr
from collapsecli.core import linear_recursion_3d as l3
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import check_range, inertia_coefficient
from collapsecli.core.run import Status
from collapsecli.kernels import linear as kl

#: Names of the boundary conditions (CSV column values), by kernel code.
CONDITIONS = {
    kl.CUBE: "lambda^3=r",
    kl.NEGATIVE: "negative_takes_over",
    kl.COMPLEX: "complex_takes_over",
    kl.DOUBLE_ROOT: "double_root",
    kl.TIE: "modulus_tie",
    kl.NOT_BELOW_ONE: "lambda=1",
    kl.ZERO: "all_eigenvalues_zero",
    kl.DOMAIN_LO: "r=0",
    kl.DOMAIN_HI: "r=1",
    kl.NO_CONVERGENCE: "no_convergence",
}
#: Default tolerance of the boundaries in r.
DEFAULT_TOL = 1e-9
#: Default number of scan cells over r in [0, 1].
DEFAULT_SCAN = 200
#: Most intervals stored per grid point (the paper's region never has more than one; erratum 4 needs r_lo > 0).
MAX_INTERVALS = 8
#: Grid points per compiled call: bounds memory (~ chunk * MAX_INTERVALS * 32 bytes) and sets the progress step.
DEFAULT_CHUNK = 4096
#: Smallest tolerance accepted: below ~4 ulp of 1 bisection cannot shrink a bracket any further.
MIN_TOL = 1e-15
#: Most grid points (eta values x theta values). The result keeps MAX_INTERVALS intervals per point plus a long
#: table of Python rows (~1 kB per point in all), so 1e6 points is ~1 GB: beyond that a typo (a step of 1e-6)
#: would exhaust the memory instead of failing with a message.
MAX_POINTS = 1_000_000


def _first_occurrences(values: np.ndarray) -> np.ndarray:
    """``values`` without repeats, each kept at its first position (a copy)."""
    if values.size == 0:
        return values.copy()
    _, first = np.unique(values, return_index=True)
    return values[np.sort(first)].copy()


@dataclass(frozen=True)
class RegionGrid:
    """A grid of (eta, theta) at fixed I and the settings of the region computation.

    eta:       (n_eta,) values of eta in [-1, 1]; theta_deg: (n_theta,) angles in [0, 180] degrees (beyond 120
               the geometry is prohibited; the linear theory is continued formally as in the paper's Fig. 3).
    I:         inertia coefficient (number or body name, see :func:`inertia_coefficient`).
    tol:       tolerance of the boundaries in r; scan: number of scan cells over [0, 1]; chunk: points per call.
    """

    eta: np.ndarray
    theta_deg: np.ndarray
    I: float = 1.5  # noqa: E741 - the paper's symbol
    tol: float = DEFAULT_TOL
    scan: int = DEFAULT_SCAN
    chunk: int = DEFAULT_CHUNK

    def __post_init__(self):
        # a value given twice is one grid line (as in eigen and probability): first occurrences, in order
        eta = _first_occurrences(np.atleast_1d(np.asarray(self.eta, dtype=float)))
        theta = _first_occurrences(np.atleast_1d(np.asarray(self.theta_deg, dtype=float)))
        if eta.size == 0 or not np.all(np.isfinite(eta)) or eta.min() < -1 or eta.max() > 1:
            raise ParameterError("eta", _show(eta), "values in -1 <= eta <= 1")
        if theta.size == 0 or not np.all(np.isfinite(theta)) or theta.min() < 0 or theta.max() > lr.THETA_MAX:
            raise ParameterError("theta", _show(theta), "angles in 0 <= theta <= 180 degrees")
        if eta.size * theta.size > MAX_POINTS:
            raise ParameterError("theta", f"{_show(theta)} with {eta.size} eta values",
                                 f"at most {MAX_POINTS:,} grid points (eta values x theta values)",
                                 f"{eta.size * theta.size:,} asked; use a coarser --eta or --theta step")
        eta.setflags(write=False)
        theta.setflags(write=False)
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "theta_deg", theta)
        object.__setattr__(self, "I", inertia_coefficient(self.I))
        object.__setattr__(self, "tol", check_range("tol", self.tol, MIN_TOL, 0.1))
        scan = check_range("scan", self.scan, 2, 1_000_000)
        if scan != int(scan):
            raise ParameterError("scan", self.scan, "an integer >= 2")
        object.__setattr__(self, "scan", int(scan))
        chunk = check_range("chunk", self.chunk, 1, 10_000_000)
        object.__setattr__(self, "chunk", int(chunk))

    @property
    def shape(self) -> tuple[int, int]:
        return self.eta.size, self.theta_deg.size

    @property
    def size(self) -> int:
        return self.eta.size * self.theta_deg.size

    def r_scan(self) -> np.ndarray:
        return np.linspace(0.0, 1.0, self.scan + 1)

    def as_dict(self) -> dict:
        return {"eta": _show(self.eta), "theta_deg": _show(self.theta_deg), "I": self.I, "tol": self.tol,
                "scan": self.scan, "chunk": self.chunk, "n_eta": self.eta.size, "n_theta": self.theta_deg.size}


def _show(values: np.ndarray) -> str:
    values = np.asarray(values, dtype=float)
    if values.size <= 4:
        return ",".join(f"{v:g}" for v in values)
    return f"{values.min():g}..{values.max():g} ({values.size} values)"


@dataclass(frozen=True)
class Interval:
    """One interval ``(r_lo, r_hi)`` of r where collapse is possible, with the failing condition at each end."""

    r_lo: float
    r_hi: float
    lo_condition: str
    hi_condition: str


@dataclass(frozen=True)
class OutOfPlaneRegion:
    """Where the out-of-plane pair of the 3D linear theory dominates |u| inside the collapse region (``--dim 3``).

    q:              the spheres' moment of inertia / (m R^2); the region itself is the in-plane one at I = q.
    modulus:        (n_eta, n_theta) |lambda_out| of the dominant out-of-plane eigenvalue (independent of r).
    complex_pair:   (n_eta, n_theta) bool, the out-of-plane pair is complex.
    row_length:     per row of the long table (interval), the length of r inside the interval where
                    |lambda_out| > max|lambda_in(r)| (:func:`~collapsecli.core.linear_recursion_3d.dominated_length`).
    row_modulus:    per row, |lambda_out| at its (eta, theta).
    point_length:   (n_eta, n_theta) the dominated length summed over the point's intervals (NaN: not computed).
    fraction:       dominated length / collapse length summed over the grid points with theta <= 120 and eta < 1:
                    on a uniform grid, the fraction of the collapse region's volume in (eta, theta, r) (NaN if that
                    region is empty).
    """

    q: float
    modulus: np.ndarray
    complex_pair: np.ndarray
    row_length: np.ndarray
    row_modulus: np.ndarray
    point_length: np.ndarray
    fraction: float

    @property
    def dominated_points(self) -> int:
        return int(np.sum(self.point_length > 0))


@dataclass(frozen=True)
class RegionResult:
    """The collapse region on a grid.

    grid:         the :class:`RegionGrid`.
    n_intervals:  (n_eta, n_theta) int, number of intervals at each point (-1: not computed, run interrupted).
    r_max:        (n_eta, n_theta) float, supremum of the collapse set (0 where it is empty, NaN if not computed).
    r_min:        (n_eta, n_theta) float, infimum of the collapse set (NaN where empty or not computed).
    eta, theta_deg, interval, r_lo, r_hi, lo_condition, hi_condition: the long table, one row per interval
                  (points without any interval are not in it); condition names from :data:`CONDITIONS`.
    status:       :class:`~collapsecli.core.run.Status` ``completed`` (every point computed) or ``interrupted``
                  (the computed points kept); ``message`` says more.
    problem:      '' or what went wrong in a completed run: 'truncated' (a point had more than MAX_INTERVALS
                  intervals; extra ones dropped) or 'no_convergence' (an eigenvalue iteration failed somewhere;
                  those ends are marked no_convergence).
    nonrotating_r_max: (n_theta,) supremum of the collapse set at eta = 1 (nonrotating, k+- of eq. 10), for
                  comparison (the paper's dotted line), computed whether or not eta = 1 is on the grid.
    critical_angle_deg: corrected eq. (11) for this I (NaN when I <= 1: no critical angle).
    elapsed_s:    wall time of the computation.
    out_of_plane: ``None`` (2D disks) or, for 3D spheres (the in-plane region at I = q), the
                  :class:`OutOfPlaneRegion`: where the out-of-plane pair dominates |u|.
    """

    grid: RegionGrid
    n_intervals: np.ndarray
    r_max: np.ndarray
    r_min: np.ndarray
    eta: np.ndarray
    theta_deg: np.ndarray
    interval: np.ndarray
    r_lo: np.ndarray
    r_hi: np.ndarray
    lo_condition: list
    hi_condition: list
    status: Status
    message: str
    problem: str = ""
    nonrotating_r_max: np.ndarray = field(default_factory=lambda: np.zeros(0))
    critical_angle_deg: float = math.nan
    elapsed_s: float = 0.0
    out_of_plane: Optional[OutOfPlaneRegion] = None

    def intervals_at(self, i_eta: int, i_theta: int) -> list[Interval]:
        """The intervals at grid point (eta[i_eta], theta[i_theta])."""
        eta, theta = self.grid.eta[i_eta], self.grid.theta_deg[i_theta]
        rows = np.nonzero((self.eta == eta) & (self.theta_deg == theta))[0]
        return [Interval(float(self.r_lo[k]), float(self.r_hi[k]), self.lo_condition[k], self.hi_condition[k])
                for k in rows]

    def long_table(self, include_empty: bool = True) -> dict:
        """Columns of ``region.csv``: one row per interval; with ``include_empty`` also one row (r_lo = r_hi =
        NaN, conditions 'none') per computed point with an empty collapse set, so every computed point appears."""
        cols = {"eta": list(self.eta), "theta_deg": list(self.theta_deg), "interval": list(self.interval),
                "r_lo": list(self.r_lo), "r_hi": list(self.r_hi), "lo_condition": list(self.lo_condition),
                "hi_condition": list(self.hi_condition)}
        oop = self.out_of_plane
        if oop is not None:  # 3D: |lambda_out| and the dominated length of each interval
            cols["out_of_plane_abs"] = list(oop.row_modulus)
            cols["out_of_plane_dominant"] = [bool(x > 0) for x in oop.row_length]
            cols["out_of_plane_dominant_length"] = list(oop.row_length)
        if include_empty:
            empty = np.argwhere(self.n_intervals == 0)
            for i, j in empty:
                cols["eta"].append(self.grid.eta[i])
                cols["theta_deg"].append(self.grid.theta_deg[j])
                cols["interval"].append(-1)
                cols["r_lo"].append(math.nan)
                cols["r_hi"].append(math.nan)
                cols["lo_condition"].append("none")
                cols["hi_condition"].append("none")
                if oop is not None:
                    cols["out_of_plane_abs"].append(float(oop.modulus[i, j]))
                    cols["out_of_plane_dominant"].append(False)
                    cols["out_of_plane_dominant_length"].append(math.nan)
            order = np.lexsort((np.array(cols["interval"]), np.array(cols["theta_deg"]), np.array(cols["eta"])))
            cols = {k: [v[i] for i in order] for k, v in cols.items()}
        cols["allowed"] = [bool(t <= lr.THETA_GEOMETRIC_MAX) for t in cols["theta_deg"]]
        return cols

    def summary(self) -> dict:
        """The region in a few numbers (the metadata's ``summary``)."""
        computed = self.n_intervals >= 0
        nonempty = self.n_intervals > 0
        allowed = self.grid.theta_deg <= lr.THETA_GEOMETRIC_MAX
        r_allowed = self.r_max[:, allowed] if allowed.any() else np.zeros((1, 1))
        counts = {}
        for name in list(self.lo_condition) + list(self.hi_condition):
            counts[name] = counts.get(name, 0) + 1
        out = {
            "points": int(self.grid.size), "computed": int(computed.sum()), "with_collapse": int(nonempty.sum()),
            "intervals": int(len(self.r_lo)), "intervals_with_r_lo_above_0": int(np.sum(np.asarray(self.r_lo) > 0)),
            "max_r_max": float(np.nanmax(self.r_max)) if computed.any() else math.nan,
            "max_r_max_theta_le_120": float(np.nanmax(r_allowed)) if computed.any() else math.nan,
            "condition_counts": counts, "status": Status.parse(self.status).value, "problem": self.problem,
            "elapsed_s": self.elapsed_s,
        }
        if self.out_of_plane is not None:
            out.update({"dim": 3, "model": MODEL_3D.format(q=self.grid.I),
                        "out_of_plane_dominant_fraction": self.out_of_plane.fraction,
                        "out_of_plane_dominant_fraction_measure": FRACTION_MEASURE,
                        "out_of_plane_dominant_points": self.out_of_plane.dominated_points,
                        "out_of_plane_dominant_intervals": int(np.sum(self.out_of_plane.row_length > 0))})
        return out

    def tables(self) -> dict:
        """The CSV file of the run: ``region.csv``, the long table (:meth:`long_table`) with one row per interval
        and one per computed point without collapse."""
        return {"region.csv": self.long_table(include_empty=True)}


#: Fewest points per thread: below this a slice's compute is shorter than starting a thread (~0.1 ms).
MIN_POINTS_PER_THREAD = 64
#: Points per slice that a thread takes at a time. The cost of a point varies along the grid (the tangential pair is
#: refined only near eta = 1), so equal halves of a chunk end up to ~10% apart; slices of this size, taken in turn
#: from a shared counter, keep the threads busy to the end at ~20 us of call overhead each (~1% of a slice).
SLICE_POINTS = 256


def compute_threads() -> int:
    """Threads for the region scan: the cores this process may use (``NUMBA_NUM_THREADS`` caps them, as it capped
    the former ``parallel=True`` kernel)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, numba.config.NUMBA_NUM_THREADS))


def _in_threads(run: Callable[[int, int], None], n: int) -> None:
    """``run(a, b)`` on disjoint slices covering ``range(n)``, in parallel threads (the kernel releases the GIL).

    The slices (:data:`SLICE_POINTS` each) are handed out in turn: whichever thread is free takes the next. This
    thread computes slices too, so a signal arrives as it did with one compiled call: when a slice returns (Python
    handlers run between bytecodes), after which no thread takes another slice.
    """
    threads = max(1, min(compute_threads(), n // MIN_POINTS_PER_THREAD))
    if threads == 1:
        run(0, n)
        return
    edges = list(range(0, n, SLICE_POINTS)) + [n]
    slices = iter(zip(edges[:-1], edges[1:]))  # next() on it is atomic under the GIL
    stop = threading.Event()

    def work() -> None:
        for a, b in slices:
            if stop.is_set():
                return
            run(a, b)

    with concurrent.futures.ThreadPoolExecutor(threads - 1, thread_name_prefix="collapse-region") as pool:
        others = [pool.submit(work) for _ in range(threads - 1)]
        try:
            work()
        except BaseException:
            stop.set()
            raise
        finally:
            for future in others:  # a failed or interrupted slice: the others still end before the arrays go
                if future.exception() is not None:
                    stop.set()
        for future in others:
            future.result()


def _point_intervals(eta: np.ndarray, cos_theta: np.ndarray, grid: RegionGrid, r_scan: np.ndarray) -> tuple:
    """The compiled scan and bisection of points (``eta``, ``cos_theta``): ``(lo, hi, lo_kind, hi_kind, count,
    stored mask)``, the first four of shape (points, MAX_INTERVALS), ``count`` the intervals found per point."""
    p = eta.size
    lo, hi = np.zeros((p, MAX_INTERVALS)), np.zeros((p, MAX_INTERVALS))
    lo_kind = np.zeros((p, MAX_INTERVALS), dtype=np.int64)
    hi_kind = np.zeros((p, MAX_INTERVALS), dtype=np.int64)
    count = np.zeros(p, dtype=np.int64)
    eta, cos_theta = np.ascontiguousarray(eta), np.ascontiguousarray(cos_theta)

    def run(a: int, b: int) -> None:
        kl.region_intervals(eta[a:b], cos_theta[a:b], grid.I, r_scan, grid.tol, lr.TIE_RTOL, lo[a:b], hi[a:b],
                            lo_kind[a:b], hi_kind[a:b], count[a:b])

    _in_threads(run, p)
    stored = np.minimum(count, MAX_INTERVALS)
    mask = np.arange(MAX_INTERVALS)[None, :] < stored[:, None]
    return lo, hi, lo_kind, hi_kind, count, mask


def _supremum(hi: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Supremum of each point's collapse set (0 where it is empty)."""
    return np.where(mask.any(axis=1), np.where(mask, hi, -np.inf).max(axis=1), 0.0)


class _Sweep:
    """The grid as flat points and what has been computed of it (per-point arrays and the long table's rows)."""

    def __init__(self, grid: RegionGrid):
        n_eta, n_theta = grid.shape
        self.grid, self.total, self.r_scan = grid, grid.size, grid.r_scan()
        self.eta = np.repeat(grid.eta, n_theta)
        self.theta = np.tile(grid.theta_deg, n_eta)
        self.cos = np.cos(np.radians(self.theta))
        self.count = np.full(self.total, -1, dtype=np.int64)
        self.r_max = np.full(self.total, math.nan)
        self.r_min = np.full(self.total, math.nan)
        self.rows = {name: [] for name in ("eta", "theta", "k", "lo", "hi", "lo_kind", "hi_kind")}
        self.done = 0

    def next_chunk(self) -> None:
        """Compute the next ``grid.chunk`` points."""
        start, stop = self.done, min(self.done + self.grid.chunk, self.total)
        lo, hi, lo_kind, hi_kind, count, mask = _point_intervals(self.eta[start:stop], self.cos[start:stop],
                                                                 self.grid, self.r_scan)
        idx, k = np.nonzero(mask)
        for name, values in (("eta", self.eta[start:stop][idx]), ("theta", self.theta[start:stop][idx]),
                             ("k", k), ("lo", lo[idx, k]), ("hi", hi[idx, k]), ("lo_kind", lo_kind[idx, k]),
                             ("hi_kind", hi_kind[idx, k])):
            self.rows[name].append(values)
        self.count[start:stop] = count
        with np.errstate(invalid="ignore"):
            self.r_max[start:stop] = _supremum(hi, mask)
            self.r_min[start:stop] = np.where(mask.any(axis=1), np.where(mask, lo, np.inf).min(axis=1), math.nan)
        self.done = stop

    def column(self, name: str, dtype) -> np.ndarray:
        parts = self.rows[name]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)


def _problem(sweep: _Sweep, lo_kind: np.ndarray, hi_kind: np.ndarray) -> tuple[str, str]:
    """``(problem, message)`` of a completed sweep: '' or 'truncated' / 'no_convergence'."""
    if np.any(sweep.count > MAX_INTERVALS):
        return "truncated", (f"{int(np.sum(sweep.count > MAX_INTERVALS))} points had more than {MAX_INTERVALS} "
                             "intervals; extra ones dropped")
    if np.any(lo_kind == kl.NO_CONVERGENCE) or np.any(hi_kind == kl.NO_CONVERGENCE):
        return "no_convergence", ("the eigenvalue iteration did not converge at some r; those boundaries are marked "
                                  "no_convergence")
    return "", "every grid point computed"


def collapse_region(grid: RegionGrid, observer: Optional[Callable[[int, int], None]] = None) -> RegionResult:
    """Compute the collapse region on ``grid`` (see the module docstring); ``observer(done, total)`` after each chunk.

    A ``KeyboardInterrupt`` (from the observer or a signal) between chunks ends the run with status
    ``interrupted`` and keeps every computed chunk; otherwise the status is ``completed`` (with ``problem`` set if
    a point had too many intervals or an eigenvalue iteration failed).
    """
    t0 = time.perf_counter()
    sweep = _Sweep(grid)
    status = Status.COMPLETED
    try:
        while sweep.done < sweep.total:
            sweep.next_chunk()
            if observer is not None:
                observer(sweep.done, sweep.total)
    except KeyboardInterrupt:
        status = Status.INTERRUPTED
    lo_kind, hi_kind = sweep.column("lo_kind", np.int64), sweep.column("hi_kind", np.int64)
    if status is Status.COMPLETED:
        problem, message = _problem(sweep, lo_kind, hi_kind)
    else:
        problem, message = "", f"interrupted after {sweep.done} of {sweep.total} grid points; computed points kept"
    *_, mask = nonrotating = _point_intervals(np.ones(grid.theta_deg.size), np.cos(np.radians(grid.theta_deg)), grid,
                                              sweep.r_scan)
    crit = lr.critical_angle(grid.I)
    shape = grid.shape
    return RegionResult(
        nonrotating_r_max=_supremum(nonrotating[1], mask), critical_angle_deg=math.nan if crit is None else crit,
        grid=grid, n_intervals=sweep.count.reshape(shape), r_max=sweep.r_max.reshape(shape),
        r_min=sweep.r_min.reshape(shape), eta=sweep.column("eta", float), theta_deg=sweep.column("theta", float),
        interval=sweep.column("k", np.int64), r_lo=sweep.column("lo", float), r_hi=sweep.column("hi", float),
        lo_condition=[CONDITIONS[int(c)] for c in lo_kind], hi_condition=[CONDITIONS[int(c)] for c in hi_kind],
        status=status, message=message, problem=problem, elapsed_s=time.perf_counter() - t0,
    )


MODEL_3D = ("3D spheres: the in-plane collapse region of the paper's matrix at I = q = {q:g} (the out-of-plane "
            "block on W = u.z cannot create or forbid a collapse)")
FRACTION_MEASURE = ("dominated r-length / collapse r-length, summed over the grid points with theta <= 120 and "
                    "eta < 1 (on a uniform grid: the volume fraction in (eta, theta, r))")


def collapse_region_3d(grid: RegionGrid, observer: Optional[Callable[[int, int], None]] = None) -> RegionResult:
    """The 3D (three-sphere) collapse region: :func:`collapse_region` of the in-plane block at I = q = ``grid.I``
    (the same compiled scan; no new kernel), plus where the out-of-plane pair dominates |u| inside each interval
    (:class:`OutOfPlaneRegion`, bisected to ``grid.tol`` in r)."""
    t0 = time.perf_counter()
    result = collapse_region(grid, observer)
    q, shape = grid.I, grid.shape
    cos_grid = np.cos(np.radians(grid.theta_deg))[None, :]
    eta_grid = grid.eta[:, None]
    modulus = l3.out_of_plane_modulus(eta_grid, q, cos_grid)
    a = l3.out_of_plane_coefficient(eta_grid, q, cos_grid)
    complex_pair = 0.25 * a * a + eta_grid < 0.0
    row_cos = np.cos(np.radians(result.theta_deg))
    row_modulus = l3.out_of_plane_modulus(result.eta, q, row_cos)
    replace = {}
    try:
        row_length = l3.dominated_length(result.r_lo, result.r_hi, result.eta, q, row_cos, grid.tol)
    except KeyboardInterrupt:  # the region is kept; the dominance is unknown (NaN), as for uncomputed points
        row_length = np.full(result.r_lo.size, math.nan)
        replace = {"status": Status.INTERRUPTED,
                   "message": "interrupted while locating where the out-of-plane pair dominates; region kept"}
    # grid indices of each row (the grid's values are unique: first occurrences)
    index_eta = {float(v): k for k, v in enumerate(grid.eta)}
    index_theta = {float(v): k for k, v in enumerate(grid.theta_deg)}
    i_eta = np.array([index_eta[float(v)] for v in result.eta], dtype=np.int64)
    i_theta = np.array([index_theta[float(v)] for v in result.theta_deg], dtype=np.int64)
    point_length = np.where(result.n_intervals >= 0, 0.0, math.nan)
    np.add.at(point_length, (i_eta, i_theta), row_length)
    counted = (result.theta_deg <= lr.THETA_GEOMETRIC_MAX) & (result.eta < 1.0)
    total = float(np.sum((result.r_hi - result.r_lo)[counted]))
    fraction = float(np.sum(row_length[counted])) / total if total > 0 else math.nan  # NaN if interrupted
    oop = OutOfPlaneRegion(q=q, modulus=modulus.reshape(shape), complex_pair=complex_pair.reshape(shape),
                           row_length=row_length, row_modulus=row_modulus, point_length=point_length,
                           fraction=fraction)
    return dataclasses.replace(result, out_of_plane=oop, elapsed_s=time.perf_counter() - t0, **replace)


def collapse_intervals(eta: float, theta_deg: float, I=1.5, tol: float = DEFAULT_TOL,  # noqa: E741
                       scan: int = DEFAULT_SCAN) -> list[Interval]:
    """The intervals of r in [0, 1] where collapse is possible at one (eta, theta, I) (compiled path)."""
    result = collapse_region(RegionGrid([eta], [theta_deg], I, tol, scan))
    return result.intervals_at(0, 0)


# -- the slow twin --------------------------------------------------------------------------------------------

def verdict_code(r: float, eta: float, inertia: float, theta_deg: float):
    """Verdict code and the counted eigenvalues at one point, via numpy's eigensolver on the recursion matrix
    (:func:`collapsecli.core.linear_recursion.counted_verdict`)."""
    return lr.counted_verdict(r, eta, inertia, theta_deg)


def _kind_twin(r_possible, eta, inertia, theta_deg, outside):
    if outside != kl.COMPLEX:
        return outside
    _, roots = verdict_code(r_possible, eta, inertia, theta_deg)
    ordered = lr.sort_by_modulus(roots)
    return kl.DOUBLE_ROOT if ordered[1].imag == 0.0 else kl.COMPLEX


def collapse_intervals_twin(eta: float, theta_deg: float, I=1.5, tol: float = DEFAULT_TOL,  # noqa: E741
                            scan: int = DEFAULT_SCAN) -> list[Interval]:
    """Plain-Python twin of the compiled region scan at one point: numpy eigvals + scalar bisection."""
    inertia = inertia_coefficient(I)
    rs = np.linspace(0.0, 1.0, scan + 1)
    out = []
    prev, _ = verdict_code(rs[0], eta, inertia, theta_deg)
    inside = prev == kl.POSSIBLE
    start, start_kind = rs[0], kl.DOMAIN_LO
    for j in range(1, rs.size):
        code, _ = verdict_code(rs[j], eta, inertia, theta_deg)
        if (code == kl.POSSIBLE) != inside:
            a, b, code_a, code_b = rs[j - 1], rs[j], prev, code
            while b - a > tol:
                mid = 0.5 * (a + b)
                if mid <= a or mid >= b:
                    break
                mc, _ = verdict_code(mid, eta, inertia, theta_deg)
                if (mc == kl.POSSIBLE) == inside:
                    a, code_a = mid, mc
                else:
                    b, code_b = mid, mc
            edge = 0.5 * (a + b)
            if code_a == kl.TIE and not inside:
                code_a = prev
            if code_b == kl.TIE and inside:
                code_b = code
            if not inside:
                start, start_kind = edge, _kind_twin(b, eta, inertia, theta_deg, code_a)
            else:
                end_kind = _kind_twin(a, eta, inertia, theta_deg, code_b)
                out.append(Interval(float(start), float(edge), CONDITIONS[start_kind], CONDITIONS[end_kind]))
            inside = not inside
        prev = code
    if inside:
        out.append(Interval(float(start), float(rs[-1]), CONDITIONS[start_kind], CONDITIONS[kl.DOMAIN_HI]))
    return out


# -- the extended-precision reference -------------------------------------------------------------------------

#: Tie band of the mpmath reference verdict: far below float64 round-off, far above the working precision's.
REFERENCE_TIE_RTOL = 1e-30


def verdict_reference(r, eta, inertia, theta_deg, dps: int = 50) -> int:
    """Verdict code at one point in mpmath at ``dps`` digits (r, eta, I, theta may be mpmath numbers or floats).

    Roots of eq. (9) by :func:`mpmath.polyroots` (or k+- of eq. 10 at eta = 1), classified with
    :data:`REFERENCE_TIE_RTOL`. The reference of the accuracy tests.
    """
    return lr.reference_verdict(r, eta, inertia, theta_deg, dps, REFERENCE_TIE_RTOL)


def boundary_reference(eta, theta_deg, inertia, r_a, r_b, tol: float = 1e-14, dps: int = 50) -> float:
    """A boundary of the collapse set located by bisection in mpmath between ``r_a`` and ``r_b``.

    The verdict "collapse possible" must differ at the two ends (checked; :class:`ValueError` otherwise).
    Returns the midpoint of the final bracket (width <= tol).
    """
    import mpmath

    with mpmath.workdps(dps):
        a, b = mpmath.mpf(r_a), mpmath.mpf(r_b)
        inside_a = verdict_reference(a, eta, inertia, theta_deg, dps) == lr.POSSIBLE
        inside_b = verdict_reference(b, eta, inertia, theta_deg, dps) == lr.POSSIBLE
        if inside_a == inside_b:
            raise ValueError(f"no change of the verdict between r = {r_a} and {r_b}")
        while b - a > tol:
            mid = (a + b) / 2
            if (verdict_reference(mid, eta, inertia, theta_deg, dps) == lr.POSSIBLE) == inside_a:
                a = mid
            else:
                b = mid
        return float((a + b) / 2)
