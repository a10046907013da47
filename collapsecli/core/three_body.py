"""Three rough inelastic disks in free space, event by event: scenes, the generic twin engine, the driver, Fig. 2.

Conventions (DESIGN.md section 2): unit radius and mass, contact at centre distance 2, scalar spins, gap =
centre distance - 2; pair ``k`` is the pair of the two disks other than ``k`` (:mod:`collapsecli.kernels.three_body`).

Two arithmetic paths, one algorithm:

- float64: the numba kernel :func:`collapsecli.kernels.three_body.advance` (fast; the Monte Carlo uses it too);
- generic: :func:`advance_twin`, the same algorithm in plain Python over ``float`` (then it reproduces the kernel's
  sequence bit for bit; the tests check it) or ``mpmath.mpf`` at any number of digits (the extended-precision path;
  run inside ``mpmath.workdps``). Both use the collision rule of :mod:`collapsecli.core.collision` /
  :mod:`collapsecli.kernels.collision` and nothing else.

:func:`run_three_body` drives either path through the one chunked loop of :mod:`collapsecli.core.run`
(:func:`~collapsecli.core.run.run_chunked`), in the centre-of-mass frame (:data:`FRAME_RTOL`), reports a
:class:`~collapsecli.core.run.Progress` to an observer callback after every chunk, and returns a
:class:`ThreeBodyResult` with a :class:`~collapsecli.core.run.Status` (``collapsed``, ``flew_apart``,
``max_collisions``, ``precision_lost``, ``interrupted``), the per-collision sequence (named columns
:data:`SEQUENCE_COLUMNS`; :meth:`ThreeBodyResult.column`) and the Fig. 2 tail fit (:func:`fit_tail`) next to the
linear theory (:func:`collapsecli.core.linear_recursion.analyse`). The result owns its output files
(:meth:`ThreeBodyResult.tables`, :meth:`ThreeBodyResult.summary`).

Scenes (initial conditions, :class:`Scene`): :func:`eigenmode_scene` (the dominant eigenmode of the linear recursion
at angle theta, so that the collapse of Fig. 2 appears at once), :func:`seeded_scene` (one Monte Carlo trial's
initial condition), or a user's file read by :func:`collapsecli.io.scenes.load_scene` (JSON or CSV; the core keeps
only the validation, :func:`scene_problem`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable, Optional

import mpmath
import numpy as np

from collapsecli.core.collision import collide_twin, collision_time_twin, contact_excess_twin, sqrt
from collapsecli.core.eigenmode import FLOAT64_DPS, GUARD_DIGITS, eigenmode_state
from collapsecli.core.errors import ParameterError
from collapsecli.core.linear_recursion import analyse
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import (DD, FLOAT64_THRESHOLD, arithmetic_name, check_digits, next_rung, rung_name,
                                       scaled_threshold)
from collapsecli.core.run import LoopOutcome, Observer, Progress, Status, run_chunked
# The collapse tail (Fig. 2) lives in its own module; its names stay importable from here.
from collapsecli.core.three_body_tail import (MIN_FIT_POINTS, TailFit, alternating_tail, fig2_series,  # noqa: F401
                                              fit_tail)
from collapsecli.core.three_body_dd_path import DDPath
from collapsecli.kernels import status as codes
from collapsecli.kernels import three_body as kernel
# The record layout of the kernel (COL_* re-exported for the Monte Carlo verification, which reads next_gap).
from collapsecli.kernels.three_body import (COL_CENTRAL, COL_DT, COL_NEXT_GAP, COL_PAIR,  # noqa: F401
                                            COL_SPECTATOR_GAP, COL_THETA, COL_UT, COL_VN, COLUMNS, CONTACT_ULPS,
                                            GAP_FLOOR_ULPS, NCOL)

#: Names of the per-collision sequence columns (those of ``sequence.csv`` after its index ``i``), in record order.
SEQUENCE_COLUMNS = COLUMNS

#: Default separation threshold (gap, units of R) of a float64 run (DESIGN.md section 2).
DEFAULT_GAP_THRESHOLD = FLOAT64_THRESHOLD
#: Default collision cap of a run.
DEFAULT_MAX_COLLISIONS = 100_000
#: Collision caps accepted (``--max-collisions``): the kernel counts in int64, and 1e15 collisions are years of one
#: core (~1e7 collisions/s in float64), so a larger cap can only be a typo.
MAX_COLLISIONS_RANGE = (1, 10**15)
#: Collisions per chunk: the kernel does ~5e6 collisions/s, so 20 000 keep a chunk at a few ms; the mpmath twin
#: does ~1e4/s, so 200 keep progress reports a few times a second.
KERNEL_CHUNK = 20_000
TWIN_CHUNK = 200
#: Default spectator gap of the eigenmode scene: deep enough that the normals barely turn during the approach
#: (theta drifts by ~0.1 degree), shallow enough that float64 sees ~13 collisions before the 1e-12 threshold.
EIGENMODE_GAP = 1e-3
#: Geometric limit of theta (degrees): beyond 120 disks 1 and 2 would overlap.
THETA_MAX = 120.0

_FLOAT_EPS = float(np.finfo(float).eps)
#: The driver moves the velocities to the centre-of-mass frame only if that changes no pair's relative velocity by
#: more than this (relative). Subtracting the mean velocity V rounds each velocity to ~eps |v - V|, so a pair whose
#: relative speed is below ~eps |V| / FRAME_RTOL would lose it (below eps |V| it vanishes: a pair that must collide
#: would fly apart). 1e-12 keeps the shift's error six decades below the 1e-6 faithfulness measure of
#: ``collapse tradeoff`` and lets every ordinary scene (relative speeds within ~1e4 of the speeds) use the
#: centre-of-mass frame. Otherwise the velocities stay in the frame the scene was given in (positions are still
#: centred; their shift changes a gap by round-off ~eps S only, which the engines' checks allow for).
FRAME_RTOL = 1e-12
CENTRE_OF_MASS = "centre of mass"
GIVEN_FRAME = "given (velocities not shifted: the centre-of-mass shift would lose a pair's relative velocity)"


# ---------------------------------------------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------------------------------------------

#: Largest speed (and spin) of a scene, units of R per time unit. The collision time squares products of relative
#: position and velocity (b = dx.dv, b^2, |dv|^2 |dx|^2): with |v|, |omega| <= MAX_SPEED and |x| <= MAX_POSITION
#: they stay below 1e302, clear of float64 overflow (1.8e308). The dynamics is scale-free in velocity, so a
#: smaller speed is the same run in another time unit; beyond the bound float64 can only give a wrong verdict.
MAX_SPEED = 1e100
#: Largest coordinate of a scene, units of R (see MAX_SPEED).
MAX_POSITION = 1e50


def magnitude_problem(x: np.ndarray, v: np.ndarray, w: np.ndarray) -> str | None:
    """Why positions ``x``, velocities ``v`` and spins ``w`` are too large for float64 event times, or ``None``."""
    for name, a, limit in (("position", x, MAX_POSITION), ("velocity", v, MAX_SPEED), ("spin", w, MAX_SPEED)):
        finite = np.abs(a[np.isfinite(a)])  # non-finite numbers have their own message
        largest = float(finite.max()) if finite.size else 0.0
        if largest > limit:
            return (f"a {name} of magnitude {largest:.3g} is beyond {limit:.0e}, the largest float64 can square in "
                    "the collision times (the dynamics is scale-free: divide all velocities and spins by one "
                    "factor)" if name != "position" else f"a position of magnitude {largest:.3g} is beyond "
                    f"{limit:.0e} (units of R), the largest float64 can square in the collision times")
    return None


def scene_problem(x: np.ndarray, v: np.ndarray, w: np.ndarray) -> str | None:
    """Why ``(x, v, w)`` is not a valid three-disk scene, or ``None``.

    Needs shapes (3, 2), (3, 2), (3,), finite numbers and no overlap beyond round-off (contact is allowed: a gap
    down to ``-CONTACT_ULPS eps S``, the kernel's own allowance).
    """
    if x.shape != (3, 2) or v.shape != (3, 2) or w.shape != (3,):
        return f"need exactly 3 disks with x, y, vx, vy (and optionally omega); got positions of shape {x.shape}"
    for name, a in (("position", x), ("velocity", v), ("spin", w)):
        if not np.all(np.isfinite(a)):
            return f"a {name} is not a finite number"
    too_large = magnitude_problem(x, v, w)
    if too_large:
        return too_large
    scale = 2.0 + float(np.abs(x).max())
    for k in range(3):
        i, j = kernel.pair_disks(k)
        gap = float(np.hypot(*(x[j] - x[i]))) - 2.0
        if gap < -CONTACT_ULPS * _FLOAT_EPS * scale:
            return f"disks {i} and {j} overlap (gap {gap:.3g}; centres must be at least 2 radii apart)"
    return None


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Scene:
    """Initial condition of three disks: positions ``x`` (3, 2), velocities ``v`` (3, 2), spins ``w`` (3,), float64.

    Units: R = m = 1; time unit arbitrary (the dynamics is scale-free in velocity). ``kind`` names the source
    (``eigenmode``, ``file``, ``seed``); ``info`` holds the source's parameters (recorded in the metadata).
    Validated at construction (:func:`scene_problem`); raises :class:`ParameterError` (``scene``).
    """

    x: np.ndarray
    v: np.ndarray
    w: np.ndarray
    kind: str = "custom"
    info: dict = field(default_factory=dict)
    #: ``exact(dps) -> (x, v, w)`` in mpmath at ``dps`` digits, for a scene defined beyond float64 (the eigenmode):
    #: an extended-precision run starts from it instead of the float64 rounding (DESIGN.md section 6).
    exact: Optional[Callable] = field(default=None, repr=False)

    def __post_init__(self):
        x, v = np.asarray(self.x, dtype=float), np.asarray(self.v, dtype=float)
        w = np.zeros(3) if self.w is None else np.asarray(self.w, dtype=float)
        problem = scene_problem(x, v, w)
        if problem:
            raise ParameterError("scene", self.kind, "three finite, non-overlapping disks", problem)
        object.__setattr__(self, "x", _frozen(x))
        object.__setattr__(self, "v", _frozen(v))
        object.__setattr__(self, "w", _frozen(w))

    def centre_of_mass(self) -> "Scene":
        """The same scene in the centre-of-mass frame (unit masses: mean position and velocity zero)."""
        return Scene(self.x - self.x.mean(axis=0), self.v - self.v.mean(axis=0), self.w, self.kind, dict(self.info))

    def in_arithmetic(self, number) -> tuple:
        """``(x, v, w)`` as nested lists of ``number`` (float or mpmath.mpf at the working precision): from
        :attr:`exact` when the scene has it and the arithmetic is mpmath, else the float64 arrays converted exactly."""
        if self.exact is not None and number is not float:
            x, v, w = self.exact(mpmath.mp.dps)
            return [list(row) for row in x], [list(row) for row in v], list(w)
        return ([[number(float(a)) for a in row] for row in self.x], [[number(float(a)) for a in row] for row in self.v],
                [number(float(a)) for a in self.w])

    def as_columns(self) -> dict:
        """``{disk, x, y, vx, vy, omega}`` columns (3 rows): the CSV scene format of
        :func:`collapsecli.io.scenes.load_scene` (the spin named as in state files)."""
        return {"disk": [0, 1, 2], "x": self.x[:, 0], "y": self.x[:, 1], "vx": self.v[:, 0], "vy": self.v[:, 1],
                "omega": self.w}


def eigenmode_scene(params: CollisionParams, theta_deg: float, gap: float = EIGENMODE_GAP,
                    off_mode: float = 0.0) -> Scene:
    """Disks 1 and 2 next to disk 0 at angle ``theta_deg``, velocities on the linear recursion's dominant eigenmode.

    Geometry (just before collision 0): disk 0 at the origin, the collider 1 in contact at ``n^c = (-1, 0)``, the
    spectator 2 at gap ``gap`` along ``n^s = (cos theta, sin theta)`` (so cos theta = -n^c.n^s). The state
    ``(V^c, U^c, V^s, U^s)`` is the dominant eigenvector of :func:`analyse` (unit norm, sign with ``V^c < 0``:
    approaching), plus ``off_mode`` times a fixed unit vector orthogonal to it (to watch the approach to the mode).
    The relative contact velocities follow from their projections on the two normals (``U`` = projection on the
    OTHER normal): ``u^c.n^c = V^c``, ``u^c.n^s = U^c``, ``u^s.n^s = V^s``, ``u^s.n^c = U^s``; they are carried by
    ``v_1 = u^c``, ``v_2 = u^s`` with ``v_0 = 0`` and all spins zero (a common velocity drops out; the driver moves
    to the centre-of-mass frame). Computed in mpmath (:mod:`collapsecli.core.eigenmode`): the float64 scene is the
    correctly rounded start on every CPU, and an mpmath run recomputes it at its own digits (``Scene.exact``).
    """
    theta_deg = check_range("theta", theta_deg, 0.0, THETA_MAX, hi_open=True)
    gap = check_range("spectator_gap", gap, 0.0, 1.0, lo_open=True)
    off_mode = check_range("off_mode", off_mode, 0.0, 10.0)
    theory = analyse(params, theta_deg)
    if theory.dominant.imag != 0.0:
        raise ParameterError("theta", theta_deg, "an angle where the dominant eigenvalue is real",
                             f"at these parameters it is complex ({theory.dominant:.4g}); there is no real "
                             "eigenmode to start on (use --scene or --seed)")
    lam = theory.dominant.real

    def exact(dps: int):
        x, v, _, _ = eigenmode_state(params, theta_deg, gap, off_mode, dps + GUARD_DIGITS, lam)
        with mpmath.workdps(dps):  # rounded to the run's precision
            return [[+a for a in row] for row in x], [[+a for a in row] for row in v], [mpmath.mpf(0)] * 3

    xm, vm, e, residual = eigenmode_state(params, theta_deg, gap, off_mode, FLOAT64_DPS, lam)
    if residual > 1e-9 * (1 + off_mode):
        raise ParameterError("theta", theta_deg, "an angle > 0 for this mode",
                             "at theta = 0 the normals are parallel and this eigenmode (U != -V) has tangential "
                             "parts the projections cannot carry; use a small angle such as 0.01")
    x = np.array([[float(a) for a in row] for row in xm])
    v = np.array([[float(a) for a in row] for row in vm])
    info = {"theta_deg": theta_deg, "spectator_gap": gap, "off_mode": off_mode, "lambda": theory.lam,
            "eigenvector": [float(a) for a in e]}
    return Scene(x, v, np.zeros(3), "eigenmode", info, exact=exact)


def seeded_scene(seed: int, params: CollisionParams, trial: int = 0, *, nu: float | None = None,
                 chunk_size: int | None = None, stream: str | None = None) -> Scene:
    """The initial condition of trial ``trial`` of a Monte Carlo run with root seed ``seed``, drawn exactly as
    ``collapse probability --seed S`` draws it (:func:`collapsecli.core.trials.trial_initial_condition`). ``nu``,
    ``chunk_size`` and ``stream`` must be the run's (None: the probability defaults); ``params`` gives I and
    whether spins are drawn (eta < 1), so they must be the run's too.
    """
    from collapsecli.core import trials

    nu = trials.DEFAULT_NU if nu is None else nu
    chunk_size = trials.DEFAULT_CHUNK_SIZE if chunk_size is None else chunk_size
    stream = trials.STREAM if stream is None else trials.check_stream(stream)
    x, v, w = trials.trial_initial_condition(seed, params, trial, nu=nu, chunk_size=chunk_size, stream=stream)
    return Scene(x, v, w, "seed", {"seed": int(seed), "trial": int(trial), "nu": float(nu), "stream": stream,
                                   "chunk_size": int(trials.parse_count("chunk-size", chunk_size,
                                                                        *trials.CHUNK_SIZE_RANGE))})


# ---------------------------------------------------------------------------------------------------------------
# The generic twin engine (float or mpmath.mpf)
# ---------------------------------------------------------------------------------------------------------------

def unit_roundoff(number) -> object:
    """2^-52 for float; ``2^(1 - prec)`` for mpmath at the working precision (the same 'eps' the kernel uses)."""
    if number is float:
        return _FLOAT_EPS
    return mpmath.mpf(2) ** (1 - mpmath.mp.prec)


def _pair(k):
    """Disks of pair k (the two other than k, lower index first), as in the kernel."""
    return ((1, 2), (0, 2), (0, 1))[k]


def _excess(x, i, j):
    return contact_excess_twin(x[j][0] - x[i][0], x[j][1] - x[i][1])


def _gap(c):
    return c / (sqrt(4 + c) + 2)


def _scale(x, i, j):
    return max(max(abs(x[i][0]), abs(x[i][1])), max(abs(x[j][0]), abs(x[j][1])))


def _angle_at(x, c):
    a, b = (c + 1) % 3, (c + 2) % 3
    ax, ay = x[a][0] - x[c][0], x[a][1] - x[c][1]
    bx, by = x[b][0] - x[c][0], x[b][1] - x[c][1]
    cos_theta = -(ax * bx + ay * by) / (sqrt(ax * ax + ay * ay) * sqrt(bx * bx + by * by))
    cos_theta = min(1, max(-1, cos_theta))
    if isinstance(cos_theta, mpmath.mpf):
        return mpmath.degrees(mpmath.acos(cos_theta))
    return math.degrees(math.acos(cos_theta))


def _next_event_twin(x, v, last_pair):
    """Earliest pair collision ``(pair, dt)`` excluding ``last_pair``; ``(-1, inf)`` if no pair is approaching."""
    best, p = math.inf, -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = _pair(k)
        t = collision_time_twin((x[j][0] - x[i][0], x[j][1] - x[i][1]), (v[j][0] - v[i][0], v[j][1] - v[i][1]))
        if t < best:
            best, p = t, k
    return p, best


def _screen_next(x, p, dt, last_pair, gap_threshold, tolerances, rows, n, number):
    """The checks before collision ``p`` happens, as in the kernel: ``(stop code or None, dt)``.

    Overlap beyond round-off, then (right after a collision) the separation criterion, the resolution floor and a
    non-positive time are stops; the gap is written into the previous row's next_gap column first.
    """
    contact_tol, floor_ulps = tolerances
    i, j = _pair(p)
    c = _excess(x, i, j)
    if c < 0 and c < -contact_tol * (2 + _scale(x, i, j)):
        return codes.PRECISION_LOST, dt
    gap = _gap(c)
    if n > 0 and rows is not None:
        rows[-1][COL_NEXT_GAP] = gap
    if last_pair >= 0 and gap_threshold > 0 and gap < gap_threshold:  # <= 0: criterion off (as the kernel)
        return codes.COLLAPSED, dt
    if last_pair >= 0 and gap < floor_ulps * (2 + _scale(x, i, j)):
        return codes.PRECISION_LOST, dt
    if not dt > 0:
        if last_pair >= 0:
            return codes.PRECISION_LOST, dt
        dt = number(0)  # a run may start with an approaching pair in contact (within round-off)
    return None, dt


def _collide_at_contact(x, v, w, p, coefficients, rotating, contact_tol, number):
    """Collide pair ``p`` (moved to contact): new velocities and spins in place. Returns the record values
    ``(u_n, u_t)`` before the collision, or None if the positions no longer represent the contact."""
    i, j = _pair(p)
    dx, dy = x[j][0] - x[i][0], x[j][1] - x[i][1]
    c = contact_excess_twin(dx, dy)
    if abs(c) > contact_tol * 2 and abs(c) > contact_tol * (2 + _scale(x, i, j)):
        return None
    distance = sqrt(4 + c)
    nx, ny = dx / distance, dy / distance
    dvx, dvy = v[j][0] - v[i][0], v[j][1] - v[i][1]
    u_n = dvx * nx + dvy * ny
    u_t = -dvx * ny + dvy * nx
    if rotating:
        u_t -= w[i] + w[j]
        vi, vj, wi, wj = collide_twin(v[i], v[j], w[i], w[j], (nx, ny), None, coefficients)
        w[i], w[j] = wi, wj
    else:
        zero = number(0)
        vi, vj, _, _ = collide_twin(v[i], v[j], zero, zero, (nx, ny), None, (coefficients[0], zero, zero))
    v[i][0], v[i][1] = vi
    v[j][0], v[j][1] = vj
    return u_n, u_t


def _record_row(x, p, time, dt, u_n, u_t) -> list:
    """One record row (kernel columns) of collision ``p`` just done; next_gap NaN until the next search."""
    i, j = _pair(p)
    central = i if _gap(_excess(x, p, i)) <= _gap(_excess(x, p, j)) else j
    return [time, dt, p, i, j, u_n, u_t, central, _gap(_excess(x, p, central)), _angle_at(x, central), math.nan]


def advance_twin(x, v, w, time, last_pair, coefficients, rotating, gap_threshold, max_collisions, rows=None,
                 number=float):
    """Twin of :func:`collapsecli.kernels.three_body.advance`: the same algorithm, generic over ``number``.

    ``x``, ``v``: lists of three ``[x, y]`` lists, ``w``: list of three spins, all of type ``number`` (``float`` or
    ``mpmath.mpf``; for mpf call inside ``mpmath.workdps``), changed in place. ``coefficients`` = ``(a_n, a_t, b_w)``
    in that arithmetic. ``rows``: a list that receives one list of NCOL numbers per collision (same columns as the
    kernel's record), or None. Returns ``(status, n_collisions, time, last_pair, next_pair)``. Round-off allowances
    use :func:`unit_roundoff` of ``number``, so the precision checks scale with the digits.
    """
    eps = unit_roundoff(number)
    tolerances = (4 * CONTACT_ULPS * eps, GAP_FLOOR_ULPS * eps)
    n = 0
    while True:
        p, dt = _next_event_twin(x, v, last_pair)
        if p < 0:
            return codes.FLEW_APART, n, time, last_pair, -1
        stop, dt = _screen_next(x, p, dt, last_pair, gap_threshold, tolerances, rows, n, number)
        if stop is not None:
            return stop, n, time, last_pair, p
        if n >= max_collisions:
            return codes.RUNNING, n, time, last_pair, p
        for k in range(3):
            x[k][0] += v[k][0] * dt
            x[k][1] += v[k][1] * dt
        time += dt
        relative = _collide_at_contact(x, v, w, p, coefficients, rotating, tolerances[0], number)
        if relative is None:
            return codes.PRECISION_LOST, n, time, last_pair, p
        if rows is not None:
            rows.append(_record_row(x, p, time, dt, *relative))
        last_pair = p
        n += 1


# ---------------------------------------------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunSettings:
    """How to run: separation threshold, collision cap, arithmetic.

    gap_threshold:  separation criterion (gap, units of R); None = the default of the arithmetic
                    (:func:`collapsecli.core.precision.scaled_threshold`: 1e-12 for float64, ~1e-46 at 50 digits);
                    0 disables it (the run then goes until the arithmetic gives out, PRECISION_LOST, or the cap).
    max_collisions: collision cap (status ``max_collisions``).
    digits:         None = float64; ``'dd'`` = double-double (compiled kernel); an int = mpmath at that many
                    decimal digits (twin engine).
    engine:         ``'kernel'`` (numba: float64 or dd) or ``'twin'`` (generic Python; forced for mpmath digits).
    climb:          the precision ladder (``--digits auto``): a run that ends ``precision_lost`` re-runs from its
                    initial condition one rung up (:func:`collapsecli.core.precision.next_rung`), same threshold.
    chunk:          collisions per chunk between observer reports (0 = the engine's default).
    record:         keep the per-collision sequence (False: only counts and the final state).
    """

    gap_threshold: Optional[float] = None
    max_collisions: int = DEFAULT_MAX_COLLISIONS
    digits: Optional[int] = None
    engine: str = "kernel"
    chunk: int = 0
    record: bool = True
    climb: bool = False

    def __post_init__(self):
        object.__setattr__(self, "digits", check_digits(self.digits))
        gap_threshold = scaled_threshold(self.digits) if self.gap_threshold is None else self.gap_threshold
        object.__setattr__(self, "gap_threshold", check_range("gap", gap_threshold, 0.0, 1.0))
        cap = self.max_collisions
        if isinstance(cap, bool) or not isinstance(cap, (int, np.integer)) or cap < 1:
            raise ParameterError("max_collisions", cap, "an integer >= 1")
        if self.engine not in ("kernel", "twin"):
            raise ParameterError("engine", self.engine, "'kernel' or 'twin'")
        if self.digits is not None:
            object.__setattr__(self, "engine", "kernel" if self.digits == DD and self.engine == "kernel" else "twin")
        if isinstance(self.chunk, bool) or not isinstance(self.chunk, (int, np.integer)) or self.chunk < 0:
            raise ParameterError("chunk", self.chunk, "an integer >= 0")

    @property
    def arithmetic(self) -> str:
        name = arithmetic_name(self.digits)
        return name + (" (numba kernel)" if self.engine == "kernel" else " (generic twin)")


def run_parameters(params: CollisionParams, scene: Scene, settings: RunSettings) -> dict:
    """The parameters of a run as recorded in ``metadata.json``: r, eta, I, the scene, digits, threshold, cap.

    The scene is recorded with its initial condition itself (float64, written to round-trip), not only its source
    (a scene file's path says nothing once the file changes): ``scene.initial_condition`` as a scene file's JSON."""
    initial = {"x": scene.x.tolist(), "v": scene.v.tolist(), "omega": scene.w.tolist()}
    return {"r": params.r, "eta": params.eta, "I": params.I,
            "scene": {"kind": scene.kind, **scene.info, "initial_condition": initial},
            "digits": settings.digits, "gap_threshold": settings.gap_threshold,
            "max_collisions": settings.max_collisions, "climb": settings.climb}



#: Columns of ``sequence.csv`` that hold integers (disk and pair indices).
_INTEGER_COLUMNS = ("pair", "disk_i", "disk_j", "central")


@dataclass(frozen=True, eq=False)
class ThreeBodyResult:
    """A three-body run.

    status, message:   outcome (:class:`~collapsecli.core.run.Status`, compares equal to its name) and one sentence.
    n_collisions:      collisions performed; ``time``: clock at the last one (units R / velocity unit).
    sequence:          (n_collisions, NCOL) float64, one row per collision, columns :data:`SEQUENCE_COLUMNS`
                       (read them by name with :meth:`column`; empty if not recorded). For mpmath runs the values
                       are rounded to float64.
    last_pair, next_pair: the final colliding pair and the one the engine would have taken next (-1: none).
    central, theta_deg: for a collapse, the disk shared by the last two pairs and theta there (degrees);
                       otherwise the values of the last collision (-1/NaN if none).
    x, v, w:           final state, float64, in the frame ``frame`` (the centre-of-mass frame, unless shifting the
                       velocities would have lost a pair's relative velocity: see FRAME_RTOL).
    energy_initial, energy_final: sum v^2/2 + I/2 sum w^2 (spins omitted when eta = 1).
    rungs:             the precision-ladder rungs the run used, in order (e.g. ``('float64', 'dd')``; the last one
                       made this result).
    fit:               :class:`TailFit` of the collapse tail, or None (too few alternating collisions).
    """

    status: Status
    message: str
    params: CollisionParams
    scene: Scene
    settings: RunSettings
    n_collisions: int
    time: float
    sequence: np.ndarray
    last_pair: int
    next_pair: int
    central: int
    theta_deg: float
    x: np.ndarray
    v: np.ndarray
    w: np.ndarray
    energy_initial: float
    energy_final: float
    elapsed_s: float
    fit: Optional[TailFit]
    frame: str = CENTRE_OF_MASS
    rungs: tuple = ()

    @property
    def arithmetic(self) -> str:
        return self.settings.arithmetic

    @property
    def last_next_gap(self) -> float:
        """The separation criterion's last number: the next pair's gap after the last collision (NaN if none)."""
        return float(self.sequence[-1, COL_NEXT_GAP]) if self.sequence.shape[0] else math.nan

    def parameters(self) -> dict:
        """The run's parameters as recorded in ``metadata.json`` (:func:`run_parameters`)."""
        return run_parameters(self.params, self.scene, self.settings)

    def summary(self) -> dict:
        """The run in a few numbers (``summary.json``, ``--format json``, the metadata's ``summary``)."""
        out = {
            "status": Status.parse(self.status).value, "message": self.message, "collisions": self.n_collisions,
            "time": self.time, "arithmetic": self.arithmetic, "digits": self.settings.digits,
            "gap_threshold": self.settings.gap_threshold, "max_collisions": self.settings.max_collisions,
            "r": self.params.r, "eta": self.params.eta, "I": self.params.I,
            "scene": {"kind": self.scene.kind, **self.scene.info},
            "central_disk": self.central, "final_theta_deg": self.theta_deg, "last_next_gap": self.last_next_gap,
            "energy_initial": self.energy_initial, "energy_final": self.energy_final, "elapsed_s": self.elapsed_s,
            "frame": self.frame, "fit": None if self.fit is None else self.fit.summary(),
            "rungs": list(self.rungs) or [rung_name(self.settings.digits)],
        }
        return out

    def column(self, name: str) -> np.ndarray:
        """One column of :attr:`sequence` by name (see :data:`SEQUENCE_COLUMNS`)."""
        return self.sequence[:, SEQUENCE_COLUMNS.index(name)]

    def fig2_series(self) -> dict:
        """|V^c|, |u x n|, t_i and d_i per collision, by name (the quantities of Fig. 2; :func:`fig2_series`)."""
        return fig2_series(self.sequence)

    def columns(self) -> dict:
        """The sequence as ``{name: array}`` with a leading collision index ``i`` (``sequence.csv``)."""
        out = {"i": np.arange(self.sequence.shape[0])}
        for k, name in enumerate(SEQUENCE_COLUMNS):
            col = self.sequence[:, k]
            out[name] = col.astype(int) if name in _INTEGER_COLUMNS else col
        out["abs_V_c"] = np.abs(self.sequence[:, COL_VN])
        out["abs_u_x_n"] = np.abs(self.sequence[:, COL_UT])
        return out

    def tables(self) -> dict:
        """The CSV files of the run: ``sequence.csv`` (one row per collision) and, with a fitted tail,
        ``ratios.csv`` (measured and theory ratio per Fig. 2 quantity)."""
        out = {"sequence.csv": self.columns()}
        if self.fit is not None:
            rows = self.fit.rows()
            out["ratios.csv"] = {"quantity": [q for q, _, _ in rows], "measured": [m for _, m, _ in rows],
                                 "theory": [t for _, _, t in rows]}
        return out


def _shift_keeps_relative_velocities(v_old, v_new) -> bool:
    """True if every pair's relative velocity in ``v_new`` equals that in ``v_old`` to FRAME_RTOL (relative);
    ``v_old``, ``v_new``: three [vx, vy] (lists or arrays) in one arithmetic."""
    for i, j in ((1, 2), (0, 2), (0, 1)):
        ox, oy = v_old[j][0] - v_old[i][0], v_old[j][1] - v_old[i][1]
        nx, ny = v_new[j][0] - v_new[i][0], v_new[j][1] - v_new[i][1]
        if abs(nx - ox) + abs(ny - oy) > FRAME_RTOL * (abs(ox) + abs(oy)):
            return False
    return True


def _energy(v, w, inertia, rotating):
    kinetic = sum(vk[0] * vk[0] + vk[1] * vk[1] for vk in v) / 2
    return kinetic + (inertia * sum(wk * wk for wk in w) / 2 if rotating else 0)


class _KernelPath:
    """The float64 numba kernel: state in arrays, one :func:`collapsecli.kernels.three_body.advance` per chunk."""

    default_chunk = KERNEL_CHUNK

    def __init__(self, params: CollisionParams, scene: Scene, settings: RunSettings):
        self.x = np.array(scene.x, dtype=float)
        self.v = np.array(scene.v, dtype=float)
        self.w = np.array(scene.w, dtype=float)
        self.x -= self.x.mean(axis=0)
        shifted = self.v - self.v.mean(axis=0)
        self.frame = CENTRE_OF_MASS if _shift_keeps_relative_velocities(self.v, shifted) else GIVEN_FRAME
        if self.frame == CENTRE_OF_MASS:
            self.v = shifted
        self.coefficients = params.coefficients()
        self.inertia, self.rotating = params.I, params.rotating
        self.gap_threshold, self.record = settings.gap_threshold, settings.record
        self.clock, self.last_pair, self.next_pair = 0.0, -1, -1
        self.pieces: list[np.ndarray] = []

    def step(self, budget: int) -> tuple[int, int]:
        """Advance up to ``budget`` collisions: ``(kernel status code, collisions done)``."""
        record = np.zeros((budget if self.record else 0, NCOL))
        a_n, a_t, b_w = self.coefficients
        code, m, self.clock, self.last_pair, self.next_pair = kernel.advance(
            self.x, self.v, self.w, self.clock, self.last_pair, a_n, a_t, b_w, self.rotating, self.gap_threshold,
            budget, record)
        if self.record:
            self.pieces.append(record[:int(m)].copy())
        return int(code), int(m)

    def energy(self) -> float:
        return float(_energy(self.v, self.w, self.inertia, self.rotating))

    def final_state(self) -> tuple:
        """``(x, v, w)`` as float64 arrays."""
        return self.x, self.v, self.w


class _TwinPath(_KernelPath):
    """The generic twin :func:`advance_twin` in ``float`` or ``mpmath.mpf`` (build and run inside the arithmetic's
    ``mpmath.workdps``): the float64 scene is converted exactly, then shifted to the centre of mass."""

    default_chunk = TWIN_CHUNK

    def __init__(self, params: CollisionParams, scene: Scene, settings: RunSettings):
        self.number = number = float if settings.digits is None else mpmath.mpf
        self.x, self.v, self.w = scene.in_arithmetic(number)
        given_v = [list(row) for row in self.v]
        for q in (self.x, self.v):
            mean = [sum(q[k][d] for k in range(3)) / 3 for d in range(2)]
            for k in range(3):
                q[k][0] -= mean[0]
                q[k][1] -= mean[1]
        self.frame = CENTRE_OF_MASS if _shift_keeps_relative_velocities(given_v, self.v) else GIVEN_FRAME
        if self.frame != CENTRE_OF_MASS:
            self.v = given_v
        self.coefficients = params.coefficients(number)
        self.inertia, self.rotating = number(params.I), params.rotating
        self.gap_threshold, self.record = number(settings.gap_threshold), settings.record
        self.clock, self.last_pair, self.next_pair = number(0), -1, -1
        self.pieces = []

    def step(self, budget: int) -> tuple[int, int]:
        rows = [] if self.record else None
        code, m, self.clock, self.last_pair, self.next_pair = advance_twin(
            self.x, self.v, self.w, self.clock, self.last_pair, self.coefficients, self.rotating, self.gap_threshold,
            budget, rows, self.number)
        if rows:
            self.pieces.append(np.array([[float(a) for a in row] for row in rows], dtype=float))
        return code, m

    def final_state(self) -> tuple:
        return (np.array([[float(a) for a in row] for row in self.x]),
                np.array([[float(a) for a in row] for row in self.v]), np.array([float(a) for a in self.w]))


def unit_of(digits) -> float:
    """Unit round-off of a run's arithmetic: float64 2^-53, double-double 2^-104, mpmath at N digits 10^-N."""
    if digits is None:
        return 2.0 ** -53
    return 2.0 ** -104 if digits == DD else 10.0 ** -int(digits)


def _last_next_gap(pieces) -> float:
    for piece in reversed(pieces):
        if piece.shape[0]:
            return float(piece[-1, COL_NEXT_GAP])
    return math.nan


def _arithmetic(settings: RunSettings):
    """The working precision of the run: ``mpmath.workdps(digits)``, or nothing for float64 and double-double."""
    return mpmath.workdps(settings.digits) if isinstance(settings.digits, int) else contextlib.nullcontext()


def _path(params: CollisionParams, scene: Scene, settings: RunSettings):
    if settings.digits == DD and settings.engine == "kernel":
        return DDPath(params, scene, settings, _shift_keeps_relative_velocities, (CENTRE_OF_MASS, GIVEN_FRAME))
    return (_KernelPath if settings.engine == "kernel" else _TwinPath)(params, scene, settings)


def run_three_body(params: CollisionParams, scene: Scene, settings: RunSettings = RunSettings(),
                   observer: Optional[Observer] = None) -> ThreeBodyResult:
    """Run three disks from ``scene`` until they collapse, fly apart, hit the cap or exhaust the arithmetic.

    The scene is moved to the centre-of-mass frame first (in the run's arithmetic: for mpmath and double-double the
    float64 scene is shifted exactly, then rounded), unless the velocity shift would change a pair's relative
    velocity by more than FRAME_RTOL (a pair approaching far slower than the common motion): then the velocities
    stay as given (``result.frame`` says which; the positions are centred either way). Work goes in chunks of
    ``settings.chunk`` collisions (:func:`~collapsecli.core.run.run_chunked`); after each chunk
    ``observer(Progress)`` is called (``done`` collisions of ``total`` = the cap; fields ``time`` and ``next_gap``).
    The observer may raise KeyboardInterrupt: the run then ends ``interrupted`` with everything computed so far.
    With ``settings.climb`` a run that ends ``precision_lost`` is re-run from the same scene one rung up the
    precision ladder (float64 -> dd -> mpmath), same threshold; ``result.rungs`` names the rungs used, in order.
    Returns a :class:`ThreeBodyResult` (of the last rung).
    """
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    rungs = []
    while True:
        result = _run_rung(params, scene, settings, observer)
        rungs.append(rung_name(settings.digits))
        up = next_rung(settings.digits, settings.gap_threshold) if settings.climb else False
        if result.status is not Status.PRECISION_LOST or up is False:
            return dataclasses.replace(result, rungs=tuple(rungs))
        settings = dataclasses.replace(settings, digits=up, engine="kernel")


def _run_rung(params: CollisionParams, scene: Scene, settings: RunSettings, observer) -> ThreeBodyResult:
    """One run of :func:`run_three_body` in the arithmetic of ``settings`` (no climbing)."""
    started = _time.perf_counter()
    with _arithmetic(settings):
        path = _path(params, scene, settings)
        energy_initial = path.energy()

        def report(done: int, elapsed: float) -> Progress:
            return Progress("collisions", done, settings.max_collisions, "collisions", elapsed,
                            {"time": float(path.clock), "next_gap": _last_next_gap(path.pieces)})

        outcome = run_chunked(path.step, cap=int(settings.max_collisions), chunk=settings.chunk or path.default_chunk,
                              observer=observer, report=report)
        energy_final = path.energy()
    return _result(params, scene, settings, path, outcome, (energy_initial, energy_final),
                   _time.perf_counter() - started)


def _physics_message(params: CollisionParams, scene: Scene, status: Status, final_theta: float) -> str:
    """The status's message, with what it does not show: a trigger at r = 1 is no inelastic collapse; an eigenmode
    start that flies apart where the linear theory says collapse left the flat-surface regime (its normals
    turned)."""
    if status is Status.COLLAPSED and params.r == 1.0:
        return ("the separation criterion fired (the gap of the next colliding pair fell below the threshold), "
                "but at r = 1 no energy is lost in the normal direction and the linear theory forbids collapse "
                "(lambda^3 > r cannot hold): a near-contact of three disks, not an inelastic collapse")
    return status.message + _flat_surface_note(params, scene, status, final_theta)


def _flat_surface_note(params: CollisionParams, scene: Scene, status: Status, final_theta: float) -> str:
    if status is Status.FLEW_APART and scene.kind == "eigenmode":
        start = float(scene.info.get("theta_deg", math.nan))
        if analyse(params, start).collapse_possible:
            return (f"; the linear theory says collapse at theta = {start:g} deg, but the start left the "
                    f"flat-surface regime: the normals turned (theta {start:g} -> {final_theta:.4g} deg) before the "
                    "cascade settled on the mode; a smaller "
                    "--spectator-gap (e.g. 1e-5) keeps the geometry flat for longer")
    return ""


def _result(params, scene, settings, path, outcome: LoopOutcome, energies, elapsed) -> ThreeBodyResult:
    """The :class:`ThreeBodyResult` of a finished loop: sequence, final geometry, fit, message."""
    status = outcome.status
    sequence = np.concatenate(path.pieces) if path.pieces else np.zeros((0, NCOL))
    xf, vf, wf = path.final_state()
    if status is Status.COLLAPSED:
        central, theta = kernel.collapse_geometry(xf, path.last_pair, path.next_pair)
        central, theta = int(central), float(theta)
    elif sequence.shape[0]:
        central, theta = int(sequence[-1, COL_CENTRAL]), float(sequence[-1, COL_THETA])
    else:
        central, theta = -1, math.nan
    message = _physics_message(params, scene, status, theta)
    if status is Status.PRECISION_LOST:
        message += f" ({arithmetic_name(settings.digits)}; use more --digits to follow the collapse deeper)"
    if path.frame != CENTRE_OF_MASS:
        message += f"; frame: {path.frame}"
    return ThreeBodyResult(
        status=status, message=message, params=params, scene=scene, settings=settings,
        n_collisions=outcome.done, time=float(path.clock), sequence=sequence, last_pair=int(path.last_pair),
        next_pair=int(path.next_pair), central=central, theta_deg=theta, x=_frozen(xf), v=_frozen(vf),
        w=_frozen(wf), energy_initial=energies[0], energy_final=energies[1], elapsed_s=elapsed,
        fit=fit_tail(params, sequence, unit=unit_of(settings.digits), position_scale=float(np.abs(scene.x).max()) + 2),
        frame=path.frame,
    )
