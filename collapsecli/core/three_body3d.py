"""Three rough inelastic spheres in 3D (``collapse three-body --dim 3``): scenes, the generic twin engine, the
driver over the precision ladder, and the collapse tail against both blocks of the linear theory.

Conventions (DESIGN.md section 6): unit radius and mass, moment of inertia ``q`` (``params.I``; ``--I sphere`` =
0.4), vector spins, gap = centre distance - 2, pair ``k`` = the two spheres other than ``k``. The rule is
:mod:`collapsecli.core.collision3d` / :mod:`collapsecli.kernels.collision3d`.

Three arithmetic paths, one algorithm (the precision ladder of the 2D :mod:`collapsecli.core.three_body`):

- float64: :func:`collapsecli.kernels.three_body3d.advance3d` (numba);
- double-double: :func:`collapsecli.kernels.three_body3d_dd.advance3d_dd` (numba, ~32 digits);
- mpmath at N digits: :func:`advance3d_twin`, plain Python over the number type (with ``float`` it reproduces the
  float64 kernel bit for bit; the tests check it).

Every path starts from the scene in its own arithmetic: an eigenmode scene is computed by mpmath at the run's
digits (at least 50 for float64 and double-double) and moved to the centre-of-mass frame there, then rounded once;
a file or Monte Carlo scene is the float64 data, shifted to the centre of mass at 50 digits (or the run's digits)
and rounded once. So every run is in the centre-of-mass frame to the last bit of its arithmetic; the result's
``centre_of_mass_drift`` measures how well the engine keeps it (the second 3D trap of DESIGN.md section 6).

The record (one row per collision) has the 2D columns plus ``W_c`` (:data:`SEQUENCE_COLUMNS3`): ``V_c``, ``u_t``
and ``W_c`` are the normal, in-plane tangential and out-of-plane parts of the colliding pair's contact velocity,
the plane being that of the three centres (:func:`collapsecli.kernels.three_body3d.plane_normal`).

Linear theory (the issue's derivation, re-checked by the tests through the rule with frozen normals): the in-plane
block is the paper's 4x4 with ``I := q`` (:func:`collapsecli.core.linear_recursion.analyse`); the out-of-plane
block acts on ``(W^c, W^s)`` as ``W^c' = a W^c + W^s``, ``W^s' = eta W^c`` with
``a = -(1 - eta)(q - cos theta)/(2 (1 + q))`` (:func:`out_of_plane_matrix`). The collapse condition is the in-plane
one; the out-of-plane pair sets how W decays (:class:`TailFit3D`).
"""

from __future__ import annotations

import dataclasses
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable, Optional

import mpmath
import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.core import linear_recursion_3d as l3
from collapsecli.core.collision3d import (collide3d_smooth_twin, collide3d_twin, collision_time3d_twin,
                                          contact_excess3d_twin, cross3, dot3)
from collapsecli.core.errors import ParameterError
from collapsecli.core.linear_recursion import analyse, recursion_matrix_generic
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import DD, arithmetic_name, next_rung, rung_name
from collapsecli.core.run import LoopOutcome, Observer, Progress, Status, run_chunked
from collapsecli.core.three_body import (EIGENMODE_GAP, KERNEL_CHUNK, MAX_POSITION, MAX_SPEED, TWIN_CHUNK,
                                         CENTRE_OF_MASS, RunSettings, ThreeBodyResult, _frozen, unit_roundoff)
from collapsecli.core.three_body_tail import MIN_FIT_POINTS, TailFit, alternating_tail, _ratio
from collapsecli.kernels import status as codes
from collapsecli.kernels import three_body3d as kernel
from collapsecli.kernels import three_body3d_dd as kernel_dd
from collapsecli.kernels.three_body import (COL_DT, COL_NEXT_GAP, COL_SPECTATOR_GAP, COL_THETA, COL_UT, COL_VN,
                                            CONTACT_ULPS, GAP_FLOOR_ULPS)
from collapsecli.kernels.three_body3d import COL_WC, COLUMNS3, NCOL3

#: Names of the record columns in record order (the 2D ones, then W_c).
SEQUENCE_COLUMNS3 = COLUMNS3
#: Order of the columns of ``sequence.csv`` in 3D: W_c beside V_c and u_t.
CSV_ORDER3 = ("time", "dt", "pair", "disk_i", "disk_j", "V_c", "u_t", "W_c", "central", "spectator_gap",
              "theta_deg", "next_gap")
#: Default relative size of the out-of-plane part of the eigenmode scene (``--out-of-plane``).
DEFAULT_OUT_OF_PLANE = 0.1
#: Largest ``--out-of-plane``: the scene stays a perturbation of the in-plane mode up to a size comparable to it.
OUT_OF_PLANE_MAX = 10.0
#: Digits at which float64 and double-double scenes are computed before rounding (as the 2D dd path's frame shift).
SCENE_DIGITS = cdd.DIGITS
#: Geometric limit of theta: beyond 120 degrees spheres 1 and 2 would overlap.
THETA_MAX = 120.0
_INTEGER_COLUMNS = ("pair", "disk_i", "disk_j", "central")
_FLOAT_EPS = float(np.finfo(float).eps)


# ---------------------------------------------------------------------------------------------------------------
# The out-of-plane block of the linear theory
# ---------------------------------------------------------------------------------------------------------------

def out_of_plane_coefficient(r, eta, q, cos_theta):
    """``a`` of the out-of-plane block in the arithmetic of the inputs (r does not enter);
    :func:`collapsecli.core.linear_recursion_3d.out_of_plane_coefficient`."""
    return l3.out_of_plane_coefficient(eta, q, cos_theta)


def out_of_plane_matrix(r, eta, q, cos_theta):
    """The 2x2 map of ``(W^c, W^s)`` over one collision, nested lists in the arithmetic of the inputs."""
    return l3.out_of_plane_matrix_generic(eta, q, cos_theta)


def out_of_plane_eigenvalues(params: CollisionParams, theta_deg: float) -> tuple[complex, complex]:
    """Roots of ``lambda^2 - a lambda - eta = 0``, largest modulus first (complex where the pair is);
    :func:`collapsecli.core.linear_recursion_3d.out_of_plane_eigenvalues` at ``params`` (``I`` is q)."""
    return l3.out_of_plane_eigenvalues(params.eta, params.I, math.cos(math.radians(theta_deg)))


# ---------------------------------------------------------------------------------------------------------------
# Scenes
# ---------------------------------------------------------------------------------------------------------------

def scene3d_problem(x: np.ndarray, v: np.ndarray, w: np.ndarray) -> str | None:
    """Why ``(x, v, w)`` (each (3, 3)) is not a valid three-sphere scene, or None (finite numbers within the
    float64 bounds of the 2D scenes, no overlap beyond the kernel's round-off allowance)."""
    if x.shape != (3, 3) or v.shape != (3, 3) or w.shape != (3, 3):
        return f"need exactly 3 spheres with x, y, z, vx, vy, vz (and optionally wx, wy, wz); got {x.shape}"
    for name, a, limit in (("position", x, MAX_POSITION), ("velocity", v, MAX_SPEED), ("spin", w, MAX_SPEED)):
        if not np.all(np.isfinite(a)):
            return f"a {name} is not a finite number"
        if float(np.abs(a).max()) > limit:
            return f"a {name} of magnitude {float(np.abs(a).max()):.3g} is beyond {limit:.0e} (float64 bounds)"
    scale = 2.0 + float(np.abs(x).max())
    for k in range(3):
        i, j = kernel.pair_disks(k)
        gap = float(np.linalg.norm(x[j] - x[i])) - 2.0
        if gap < -CONTACT_ULPS * _FLOAT_EPS * scale:
            return f"spheres {i} and {j} overlap (gap {gap:.3g}; centres must be at least 2 radii apart)"
    return None


@dataclass(frozen=True, eq=False)
class Scene3D:
    """Initial condition of three spheres: positions ``x``, velocities ``v``, spin vectors ``w``, each (3, 3)
    float64 (R = m = 1). ``exact``: optional ``exact(number) -> (x, v, w)`` that computes the scene in the working
    arithmetic (nested lists; for mpmath call it inside ``mpmath.workdps``): eigenmode scenes have one, so an
    extended-precision run starts from its own eigenvector; otherwise the float64 data are the scene.
    Validated at construction (:func:`scene3d_problem`; :class:`ParameterError` ``scene``)."""

    x: np.ndarray
    v: np.ndarray
    w: np.ndarray
    kind: str = "custom"
    info: dict = field(default_factory=dict)
    exact: Optional[Callable] = None

    def __post_init__(self):
        x, v = np.asarray(self.x, dtype=float), np.asarray(self.v, dtype=float)
        w = np.zeros((3, 3)) if self.w is None else np.asarray(self.w, dtype=float)
        problem = scene3d_problem(x, v, w)
        if problem:
            raise ParameterError("scene", self.kind, "three finite, non-overlapping spheres", problem)
        object.__setattr__(self, "x", _frozen(x))
        object.__setattr__(self, "v", _frozen(v))
        object.__setattr__(self, "w", _frozen(w))

    def in_arithmetic(self, number) -> tuple[list, list, list]:
        """``(x, v, w)`` as nested lists of ``number`` (float or mpf at the working precision)."""
        if self.exact is not None and number is not float:
            return self.exact(number)
        return tuple([[number(float(a)) for a in row] for row in q] for q in (self.x, self.v, self.w))

    def as_columns(self) -> dict:
        """``{sphere, x, y, z, vx, vy, vz, wx, wy, wz}`` columns: the CSV format of ``--scene`` in 3D."""
        out = {"sphere": [0, 1, 2]}
        for name, q in (("", self.x), ("v", self.v), ("w", self.w)):
            for d, axis in enumerate("xyz"):
                out[name + axis] = q[:, d]
        return out


def _dominant_real_vector(matrix, target: complex, sign_index: int, want_negative: bool):
    """Unit eigenvector (mpmath list) of the eigenvalue of ``matrix`` (mpmath, real entries) nearest to ``target``
    (the float64 theory's dominant one: at eta = 1 the decoupled tangential modes +-1 are not it), its real part
    if that eigenvalue is complex; sign fixed by component ``sign_index``. Returns (lambda, vector)."""
    values, vectors = mpmath.eig(mpmath.matrix(matrix))
    k = min(range(len(values)), key=lambda m: abs(complex(values[m]) - target))
    vec = [mpmath.re(vectors[m, k]) for m in range(len(values))]
    if all(c == 0 for c in vec):
        vec = [mpmath.im(vectors[m, k]) for m in range(len(values))]
    norm = mpmath.sqrt(sum(c * c for c in vec))
    vec = [c / norm for c in vec]
    if (vec[sign_index] > 0) == want_negative:
        vec = [-c for c in vec]
    return values[k], vec


def _out_of_plane_vector(a, eta) -> list:
    """Unit ``(W^c, W^s)`` of the out-of-plane block's dominant mode (mpmath, current precision): the eigenvector
    of ``lambda`` is ``(lambda, eta)`` (``W^s' = eta W^c = lambda W^s``); for a complex pair its real part
    ``(a/2, eta)``, the same for both members of the pair, so the scene does not depend on an eigenvector's phase.
    Sign: ``W^c >= 0``."""
    disc = a * a + 4 * eta
    if disc >= 0:
        root = mpmath.sqrt(disc)
        lam = (a + root) / 2 if abs(a + root) >= abs(a - root) else (a - root) / 2
    else:
        lam = a / 2
    vec = [lam, eta + 0 * a]
    norm = mpmath.sqrt(vec[0] ** 2 + vec[1] ** 2)
    if norm == 0:  # a = eta = 0: the block is nilpotent; any W^c decays in one step
        return [mpmath.mpf(1), mpmath.mpf(0)]
    sign = -1 if vec[0] < 0 or (vec[0] == 0 and vec[1] < 0) else 1
    return [sign * x / norm for x in vec]


def _eigenmode_state(params: CollisionParams, theta_deg: float, gap: float, out_of_plane: float):
    """The eigenmode scene at the current mpmath precision: nested mpf lists ``(x, v, w)`` in the centre-of-mass
    frame. In-plane: the dominant eigenvector of the 4x4 (``V^c < 0``, approaching); out-of-plane: that of the 2x2
    (:func:`_out_of_plane_vector`), scaled to ``out_of_plane`` times the in-plane norm."""
    mpf = mpmath.mpf
    r, eta, q = mpf(params.r), mpf(params.eta), mpf(params.I)
    th = mpmath.radians(mpf(theta_deg))
    c, s = mpmath.cos(th), mpmath.sin(th)
    _, e = _dominant_real_vector(recursion_matrix_generic(r, eta, q, c), analyse(params, theta_deg).dominant, 0, True)
    f = _out_of_plane_vector(out_of_plane_coefficient(r, eta, q, c), eta)
    f = [mpf(out_of_plane) * a for a in f]
    n_c, n_s = (mpf(-1), mpf(0)), (c, s)

    def solve(a, b, p, q_):
        """The in-plane u with u.a = p and u.b = q_ (Cramer; a x b = +-sin theta != 0 for 0 < theta < 120)."""
        d = a[0] * b[1] - a[1] * b[0]
        return ((p * b[1] - a[1] * q_) / d, (a[0] * q_ - p * b[0]) / d)

    # the 2D scene's projections: u^c.n^c = V^c, u^c.n^s = U^c; u^s.n^s = V^s, u^s.n^c = U^s
    u_c = solve(n_c, n_s, e[0], e[1])
    u_s = solve(n_s, n_c, e[2], e[3])
    x = [[mpf(0)] * 3, [2 * n_c[0], 2 * n_c[1], mpf(0)], [(2 + mpf(gap)) * n_s[0], (2 + mpf(gap)) * n_s[1], mpf(0)]]
    v = [[mpf(0)] * 3, [u_c[0], u_c[1], f[0]], [u_s[0], u_s[1], f[1]]]
    w = [[mpf(0)] * 3 for _ in range(3)]
    return _centre_of_mass(x, v) + (w,)


def _centre_of_mass(x, v):
    """``(x, v)`` (nested lists, one arithmetic) with the mean position and velocity subtracted."""
    out = []
    for a in (x, v):
        mean = [sum(a[k][d] for k in range(3)) / 3 for d in range(3)]
        out.append([[a[k][d] - mean[d] for d in range(3)] for k in range(3)])
    return out[0], out[1]


def eigenmode_scene3d(params: CollisionParams, theta_deg: float, gap: float = EIGENMODE_GAP,
                      out_of_plane: float = DEFAULT_OUT_OF_PLANE) -> Scene3D:
    """Spheres 1 and 2 next to sphere 0 at angle ``theta_deg`` in the plane z = 0, velocities on the in-plane
    dominant eigenmode (as the 2D :func:`collapsecli.core.three_body.eigenmode_scene`) plus the out-of-plane
    dominant mode, ``(v_1z, v_2z) = (W^c, W^s)`` of norm ``out_of_plane`` (relative to the in-plane unit vector).
    Spins zero. The eigenvectors come from mpmath at the run's digits (:attr:`Scene3D.exact`)."""
    theta_deg = check_range("theta", theta_deg, 0.0, THETA_MAX, lo_open=True, hi_open=True)
    gap = check_range("spectator_gap", gap, 0.0, 1.0, lo_open=True)
    out_of_plane = check_range("out_of_plane", out_of_plane, 0.0, OUT_OF_PLANE_MAX)
    theory = analyse(params, theta_deg)
    if theory.dominant.imag != 0.0:
        raise ParameterError("theta", theta_deg, "an angle where the in-plane dominant eigenvalue is real",
                             f"at these parameters it is complex ({theory.dominant:.4g}); there is no real "
                             "eigenmode to start on (use --scene or --seed)")

    def exact(number):
        return _eigenmode_state(params, theta_deg, gap, out_of_plane)

    with mpmath.workdps(SCENE_DIGITS):
        x, v, w = (np.array([[float(a) for a in row] for row in q]) for q in exact(mpmath.mpf))
    lam_out = out_of_plane_eigenvalues(params, theta_deg)[0]
    info = {"theta_deg": theta_deg, "gap": gap, "out_of_plane": out_of_plane, "lambda": theory.lam,
            "lambda_out_of_plane_modulus": abs(lam_out)}
    return Scene3D(x, v, w, "eigenmode", info, exact)


def planar_scene3d(x2, v2, w2, kind: str = "planar", info: dict | None = None) -> Scene3D:
    """A 2D scene (x, v (3, 2), spins (3,)) embedded in the plane z = 0 with spins along z."""
    x, v, w = np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3))
    x[:, :2], v[:, :2], w[:, 2] = x2, v2, w2
    return Scene3D(x, v, w, kind, dict(info or {}))


# ---------------------------------------------------------------------------------------------------------------
# The generic twin engine (float or mpmath.mpf)
# ---------------------------------------------------------------------------------------------------------------

def _pair(k):
    return ((1, 2), (0, 2), (0, 1))[k]


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _sqrt(x):
    return mpmath.sqrt(x) if isinstance(x, mpmath.mpf) else math.sqrt(x)


def _gap(c):
    return c / (_sqrt(4 + c) + 2)


def _excess(x, i, j):
    return contact_excess3d_twin(_sub(x[j], x[i]))


def _scale(x, i, j):
    return max(max(abs(x[i][0]), abs(x[i][1]), abs(x[i][2])), max(abs(x[j][0]), abs(x[j][1]), abs(x[j][2])))


def _angle_at(x, c):
    a, b = _sub(x[(c + 1) % 3], x[c]), _sub(x[(c + 2) % 3], x[c])
    cos_theta = -dot3(a, b) / (_sqrt(dot3(a, a)) * _sqrt(dot3(b, b)))
    cos_theta = min(1, max(-1, cos_theta))
    if isinstance(cos_theta, mpmath.mpf):
        return mpmath.degrees(mpmath.acos(cos_theta))
    return math.degrees(math.acos(cos_theta))


def plane_normal_twin(x):
    """Twin of :func:`collapsecli.kernels.three_body3d.plane_normal` (same orientation rule)."""
    a, b = _sub(x[1], x[0]), _sub(x[2], x[0])
    m = cross3(a, b)
    norm = _sqrt(dot3(m, m))
    zero = a[0] * 0
    if not norm > 0:
        if abs(a[0]) <= abs(a[1]) and abs(a[0]) <= abs(a[2]):
            m = (zero, -a[2], a[1])
        elif abs(a[1]) <= abs(a[2]):
            m = (a[2], zero, -a[0])
        else:
            m = (-a[1], a[0], zero)
        norm = _sqrt(dot3(m, m))
    if m[2] < 0 or (m[2] == 0 and (m[1] < 0 or (m[1] == 0 and m[0] < 0))):
        norm = -norm
    return (m[0] / norm, m[1] / norm, m[2] / norm)


def _contact_components(x, v, w, i, j, n, rotating):
    """``(u_n, u_t, W_c)`` as the kernel's :func:`~collapsecli.kernels.three_body3d.contact_components`."""
    dv = _sub(v[j], v[i])
    u_n = dot3(dv, n)
    u = dv
    if rotating:
        s = (w[i][0] + w[j][0], w[i][1] + w[j][1], w[i][2] + w[j][2])
        sxn = cross3(s, n)
        u = _sub(dv, sxn)
    z = plane_normal_twin(x)
    t = cross3(z, n)
    return u_n, dot3(u, t), dot3(u, z)


def _next_event_twin(x, v, last_pair):
    best, p = math.inf, -1
    for k in range(3):
        if k == last_pair:
            continue
        i, j = _pair(k)
        t = collision_time3d_twin(_sub(x[j], x[i]), _sub(v[j], v[i]))
        if t < best:
            best, p = t, k
    return p, best


def _record_row(x, p, i, j, time, dt, u_n, u_t, w_c) -> list:
    central = i if _gap(_excess(x, p, i)) <= _gap(_excess(x, p, j)) else j
    return [time, dt, p, i, j, u_n, u_t, central, _gap(_excess(x, p, central)), _angle_at(x, central), math.nan, w_c]


def advance3d_twin(x, v, w, time, last_pair, coefficients, rotating, gap_threshold, max_collisions, rows=None,
                   number=float):
    """Twin of :func:`collapsecli.kernels.three_body3d.advance3d`: the same algorithm over ``number``.

    ``x``, ``v``, ``w``: lists of three 3-lists of ``number`` (changed in place; for mpf call inside
    ``mpmath.workdps``); ``coefficients`` ``(a_n, a_t, b_w)`` in that arithmetic; ``rows`` receives one list of
    NCOL3 numbers per collision, or None. Returns ``(status, n_collisions, time, last_pair, next_pair)``.
    """
    eps = unit_roundoff(number)
    contact_tol, floor_ulps = 4 * CONTACT_ULPS * eps, GAP_FLOOR_ULPS * eps
    n = 0
    while True:
        p, dt = _next_event_twin(x, v, last_pair)
        if p < 0:
            return codes.FLEW_APART, n, time, last_pair, -1
        i, j = _pair(p)
        c = _excess(x, i, j)
        if c < 0 and c < -contact_tol * (2 + _scale(x, i, j)):
            return codes.PRECISION_LOST, n, time, last_pair, p
        gap = _gap(c)
        if 0 < n and rows is not None:
            rows[-1][COL_NEXT_GAP] = gap
        if last_pair >= 0 and gap_threshold > 0 and gap < gap_threshold:
            return codes.COLLAPSED, n, time, last_pair, p
        if last_pair >= 0 and gap < floor_ulps * (2 + _scale(x, i, j)):
            return codes.PRECISION_LOST, n, time, last_pair, p
        if not dt > 0:
            if last_pair >= 0:
                return codes.PRECISION_LOST, n, time, last_pair, p
            dt = number(0)
        if n >= max_collisions:
            return codes.RUNNING, n, time, last_pair, p
        for k in range(3):
            for d in range(3):
                x[k][d] += v[k][d] * dt
        time += dt
        d = _sub(x[j], x[i])
        c = contact_excess3d_twin(d)
        if abs(c) > contact_tol * 2 and abs(c) > contact_tol * (2 + _scale(x, i, j)):
            return codes.PRECISION_LOST, n, time, last_pair, p
        distance = _sqrt(4 + c)
        normal = (d[0] / distance, d[1] / distance, d[2] / distance)
        record = _contact_components(x, v, w, i, j, normal, rotating) if rows is not None else None
        if rotating:
            v[i], v[j], w[i], w[j] = (list(a) for a in collide3d_twin(v[i], v[j], w[i], w[j], normal, None,
                                                                       coefficients))
        else:
            v[i], v[j] = (list(a) for a in collide3d_smooth_twin(v[i], v[j], normal, coefficients[0]))
        if rows is not None:
            rows.append(_record_row(x, p, i, j, time, dt, *record))
        last_pair = p
        n += 1


# ---------------------------------------------------------------------------------------------------------------
# The tail against both blocks
# ---------------------------------------------------------------------------------------------------------------

def fig2_series3d(sequence: np.ndarray) -> dict:
    """The Fig. 2 quantities of a 3D record by name: |V^c|, |u x n| (in-plane), |W_c|, t_i, d_i."""
    return {"|V^c|": np.abs(sequence[:, COL_VN]), "|u x n|": np.abs(sequence[:, COL_UT]),
            "|W_c|": np.abs(sequence[:, COL_WC]), "t_i": sequence[:, COL_DT],
            "d_i": sequence[:, COL_SPECTATOR_GAP]}


@dataclass(frozen=True)
class TailFit3D(TailFit):
    """:class:`~collapsecli.core.three_body_tail.TailFit` plus the out-of-plane contact velocity: ``W_ratio``
    (fitted per-collision ratio of |W_c|) next to the modulus of the out-of-plane dominant eigenvalue at the same
    angle (``out_of_plane``: that eigenvalue, complex where the pair is)."""

    W_ratio: float = math.nan
    out_of_plane: complex = complex(math.nan)

    @staticmethod
    def series(sequence: np.ndarray) -> dict:
        return fig2_series3d(sequence)

    def rows(self) -> list[tuple[str, float, float]]:
        rows = super().rows()
        return rows[:2] + [("|W_c|", self.W_ratio, abs(self.out_of_plane))] + rows[2:]

    def summary(self) -> dict:
        out = super().summary()
        z = self.out_of_plane
        out["lambda_out_of_plane"] = z.real if z.imag == 0 else {"re": z.real, "im": z.imag}
        return out


def fit_tail3d(params: CollisionParams, sequence: np.ndarray, min_points: int = MIN_FIT_POINTS) -> TailFit3D | None:
    """The 2D tail fit (:func:`collapsecli.core.three_body_tail.fit_tail`: second half of the final alternating
    run) with |W_c| added; theory: the in-plane analysis and the out-of-plane block at the mean final angle."""
    start, stop, central = alternating_tail(sequence)
    first = start + (stop - start) // 2
    if central < 0 or stop - first < min_points:
        return None
    tail = sequence[first:stop]
    theta = float(np.mean(tail[:, COL_THETA]))
    theory = analyse(params, min(theta, 180.0))
    return TailFit3D(first=first, last=stop - 1, central=central, theta_deg=theta,
                     V_ratio=_ratio(np.abs(tail[:, COL_VN])), ut_ratio=_ratio(np.abs(tail[:, COL_UT])),
                     dt_ratio=_ratio(tail[:, COL_DT]), gap_ratio=_ratio(tail[:, COL_SPECTATOR_GAP]), theory=theory,
                     W_ratio=_ratio(np.abs(tail[:, COL_WC])),
                     out_of_plane=complex(out_of_plane_eigenvalues(params, min(theta, 180.0))[0]))


# ---------------------------------------------------------------------------------------------------------------
# Driver
# ---------------------------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ThreeBodyResult3D(ThreeBodyResult):
    """A three-sphere run: the fields of :class:`~collapsecli.core.three_body.ThreeBodyResult` with (3, 3) final
    ``x, v, w``, a (n, NCOL3) ``sequence`` (:data:`SEQUENCE_COLUMNS3`), a :class:`TailFit3D`, and
    ``centre_of_mass_drift``: |mean final velocity| / largest initial speed (0 in exact arithmetic; the engine's
    momentum round-off otherwise)."""

    centre_of_mass_drift: float = 0.0

    def summary(self) -> dict:
        out = super().summary()
        out["dim"] = 3
        out["centre_of_mass_drift"] = self.centre_of_mass_drift
        return out

    def column(self, name: str) -> np.ndarray:
        return self.sequence[:, SEQUENCE_COLUMNS3.index(name)]

    def fig2_series(self) -> dict:
        return fig2_series3d(self.sequence)

    def columns(self) -> dict:
        out = {"i": np.arange(self.sequence.shape[0])}
        for name in CSV_ORDER3:
            col = self.column(name)
            out[name] = col.astype(int) if name in _INTEGER_COLUMNS else col
        out["abs_V_c"] = np.abs(self.column("V_c"))
        out["abs_u_x_n"] = np.abs(self.column("u_t"))
        out["abs_W_c"] = np.abs(self.column("W_c"))
        return out


def run_parameters3d(params: CollisionParams, scene: Scene3D, settings: RunSettings) -> dict:
    """The run's parameters for ``metadata.json`` (the 2D ones plus ``dim``)."""
    return {"dim": 3, "r": params.r, "eta": params.eta, "I": params.I, "scene": {"kind": scene.kind, **scene.info},
            "digits": settings.digits, "gap_threshold": settings.gap_threshold,
            "max_collisions": settings.max_collisions, "climb": settings.climb}


def _scene_mp(scene: Scene3D):
    """The scene in the centre-of-mass frame at the current mpmath precision (nested mpf lists)."""
    x, v, w = scene.in_arithmetic(mpmath.mpf)
    if scene.exact is None:
        x, v = _centre_of_mass(x, v)
    return x, v, w


def _energy(v, w, q, rotating):
    kinetic = sum(dot3(a, a) for a in v) / 2
    return kinetic + (q * sum(dot3(a, a) for a in w) / 2 if rotating else 0)


class _KernelPath3D:
    """The float64 kernel: the scene shifted to the centre of mass at SCENE_DIGITS and rounded once."""

    default_chunk = KERNEL_CHUNK

    def __init__(self, params: CollisionParams, scene: Scene3D, settings: RunSettings):
        with mpmath.workdps(SCENE_DIGITS):
            self.x, self.v, self.w = (np.array([[float(a) for a in row] for row in q]) for q in _scene_mp(scene))
        self.coefficients = params.coefficients()
        self.inertia, self.rotating = params.I, params.rotating
        self.gap_threshold, self.record = settings.gap_threshold, settings.record
        self.clock, self.last_pair, self.next_pair = 0.0, -1, -1
        self.pieces: list[np.ndarray] = []
        self.frame = CENTRE_OF_MASS

    def step(self, budget: int) -> tuple[int, int]:
        record = np.zeros((budget if self.record else 0, NCOL3))
        a_n, a_t, b_w = self.coefficients
        code, m, self.clock, self.last_pair, self.next_pair = kernel.advance3d(
            self.x, self.v, self.w, self.clock, self.last_pair, a_n, a_t, b_w, self.rotating, self.gap_threshold,
            budget, record)
        if self.record:
            self.pieces.append(record[:int(m)].copy())
        return int(code), int(m)

    def state(self) -> tuple:
        """``(x, v, w)`` as float64 arrays."""
        return self.x, self.v, self.w

    def momentum_drift(self) -> float:
        """|mean velocity| of the current state, summed exactly (math.fsum over every word of the state)."""
        words = (self.v,) + ((self.v_lo,) if hasattr(self, "v_lo") else ())
        mean = [math.fsum(float(a[k, d]) for a in words for k in range(3)) / 3 for d in range(3)]
        return math.sqrt(sum(m * m for m in mean))

    def energy(self) -> float:
        _, v, w = self.state()
        return float(_energy(v, w, self.inertia, self.rotating))


class _DDPath3D(_KernelPath3D):
    """The double-double kernel: the scene at SCENE_DIGITS in the centre-of-mass frame, rounded once to pairs."""

    default_chunk = cdd.DD_CHUNK

    def __init__(self, params: CollisionParams, scene: Scene3D, settings: RunSettings):
        with mpmath.workdps(SCENE_DIGITS):
            pairs = [np.array([[cdd.from_mpf(a) for a in row] for row in q]) for q in _scene_mp(scene)]
        (self.x, self.x_lo), (self.v, self.v_lo), (self.w, self.w_lo) = (
            (p[..., 0].copy(), p[..., 1].copy()) for p in pairs)
        self.coefficients = cdd.coefficients_dd(params)
        self.inertia, self.rotating = params.I, params.rotating
        self.gap_threshold, self.record = float(settings.gap_threshold), settings.record
        self.clock, self.clock_lo, self.last_pair, self.next_pair = 0.0, 0.0, -1, -1
        self.pieces = []
        self.frame = CENTRE_OF_MASS

    def step(self, budget: int) -> tuple[int, int]:
        record = np.zeros((budget if self.record else 0, NCOL3))
        code, m, self.clock, self.clock_lo, self.last_pair, self.next_pair = kernel_dd.advance3d_dd(
            self.x, self.x_lo, self.v, self.v_lo, self.w, self.w_lo, self.clock, self.clock_lo, self.last_pair,
            self.coefficients, self.rotating, self.gap_threshold, budget, record)
        if self.record:
            self.pieces.append(record[:int(m)].copy())
        return int(code), int(m)

    def state(self) -> tuple:
        return self.x + self.x_lo, self.v + self.v_lo, self.w + self.w_lo


class _TwinPath3D(_KernelPath3D):
    """The generic twin in float or mpmath (built and run inside the run's ``mpmath.workdps``)."""

    default_chunk = TWIN_CHUNK

    def __init__(self, params: CollisionParams, scene: Scene3D, settings: RunSettings):
        self.number = float if settings.digits is None else mpmath.mpf
        if self.number is float:
            with mpmath.workdps(SCENE_DIGITS):
                self.x, self.v, self.w = ([[float(a) for a in row] for row in q] for q in _scene_mp(scene))
        else:
            self.x, self.v, self.w = _scene_mp(scene)
        self.coefficients = params.coefficients(self.number)
        self.inertia, self.rotating = self.number(params.I), params.rotating
        self.gap_threshold, self.record = self.number(settings.gap_threshold), settings.record
        self.clock, self.last_pair, self.next_pair = self.number(0), -1, -1
        self.pieces = []
        self.frame = CENTRE_OF_MASS

    def step(self, budget: int) -> tuple[int, int]:
        rows = [] if self.record else None
        code, m, self.clock, self.last_pair, self.next_pair = advance3d_twin(
            self.x, self.v, self.w, self.clock, self.last_pair, self.coefficients, self.rotating, self.gap_threshold,
            budget, rows, self.number)
        if rows:
            self.pieces.append(np.array([[float(a) for a in row] for row in rows], dtype=float))
        return code, m

    def state(self) -> tuple:
        return tuple(np.array([[float(a) for a in row] for row in q]) for q in (self.x, self.v, self.w))

    def energy(self) -> float:
        return float(_energy(self.v, self.w, self.inertia, self.rotating))

    def momentum_drift(self) -> float:
        mean = [sum(self.v[k][d] for k in range(3)) / 3 for d in range(3)]
        return float(_sqrt(sum(m * m for m in mean)))


def _path(params: CollisionParams, scene: Scene3D, settings: RunSettings):
    if settings.digits == DD and settings.engine == "kernel":
        return _DDPath3D(params, scene, settings)
    return (_KernelPath3D if settings.engine == "kernel" else _TwinPath3D)(params, scene, settings)


def run_three_body3d(params: CollisionParams, scene: Scene3D, settings: RunSettings = RunSettings(),
                     observer: Optional[Observer] = None) -> ThreeBodyResult3D:
    """Run three spheres from ``scene`` until they collapse, fly apart, hit the cap or exhaust the arithmetic;
    the 3D :func:`collapsecli.core.three_body.run_three_body` (same settings, chunks, observer, precision ladder:
    with ``settings.climb`` a ``precision_lost`` run is re-run from the scene one rung up)."""
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    if not isinstance(scene, Scene3D):
        raise ParameterError("scene", type(scene).__name__, "a Scene3D (three spheres)")
    rungs = []
    while True:
        result = _run_rung(params, scene, settings, observer)
        rungs.append(rung_name(settings.digits))
        up = next_rung(settings.digits, settings.gap_threshold) if settings.climb else False
        if result.status is not Status.PRECISION_LOST or up is False:
            return dataclasses.replace(result, rungs=tuple(rungs))
        settings = dataclasses.replace(settings, digits=up, engine="kernel")


def _last_next_gap(pieces) -> float:
    for piece in reversed(pieces):
        if piece.shape[0]:
            return float(piece[-1, COL_NEXT_GAP])
    return math.nan


def _run_rung(params, scene, settings, observer) -> ThreeBodyResult3D:
    started = _time.perf_counter()
    context = mpmath.workdps(settings.digits) if isinstance(settings.digits, int) else mpmath.workdps(mpmath.mp.dps)
    with context:
        path = _path(params, scene, settings)
        energy_initial = path.energy()
        speed0 = float(np.abs(path.state()[1]).max())

        def report(done: int, elapsed: float) -> Progress:
            return Progress("collisions", done, settings.max_collisions, "collisions", elapsed,
                            {"time": float(path.clock), "next_gap": _last_next_gap(path.pieces)})

        outcome = run_chunked(path.step, cap=int(settings.max_collisions), chunk=settings.chunk or path.default_chunk,
                              observer=observer, report=report)
        energy_final = path.energy()
        drift = path.momentum_drift()
    return _result(params, scene, settings, path, outcome, (energy_initial, energy_final),
                   _time.perf_counter() - started, drift / speed0 if speed0 > 0 else 0.0)


def _result(params, scene, settings, path, outcome: LoopOutcome, energies, elapsed, drift) -> ThreeBodyResult3D:
    status = outcome.status
    sequence = np.concatenate(path.pieces) if path.pieces else np.zeros((0, NCOL3))
    xf, vf, wf = path.state()
    if status is Status.COLLAPSED:
        central, theta = kernel.collapse_geometry(np.ascontiguousarray(xf), path.last_pair, path.next_pair)
        central, theta = int(central), float(theta)
    elif sequence.shape[0]:
        central, theta = int(sequence[-1, kernel.COL_CENTRAL]), float(sequence[-1, COL_THETA])
    else:
        central, theta = -1, math.nan
    message = status.message
    if status is Status.PRECISION_LOST:
        message += f" ({arithmetic_name(settings.digits)}; use more --digits to follow the collapse deeper)"
    return ThreeBodyResult3D(
        status=status, message=message, params=params, scene=scene, settings=settings,
        n_collisions=outcome.done, time=float(path.clock), sequence=sequence, last_pair=int(path.last_pair),
        next_pair=int(path.next_pair), central=central, theta_deg=theta, x=_frozen(xf), v=_frozen(vf),
        w=_frozen(wf), energy_initial=energies[0], energy_final=energies[1], elapsed_s=elapsed,
        fit=fit_tail3d(params, sequence), frame=path.frame, centre_of_mass_drift=drift)
