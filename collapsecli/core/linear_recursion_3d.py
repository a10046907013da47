"""The flat-surface recursion of three rough spheres in 3D (vector spins): an in-plane 4x4 and an out-of-plane 2x2.

Conventions (DESIGN.md section 6): unit radius and mass, moment of inertia ``q m R^2`` (q = 0.4 for a uniform
sphere); for the pair (i, j) ``n`` is the unit normal from i to j, ``u = v_j - v_i - (w_i + w_j) x n``, and the
impulse on j is ``J = -1/2 [(1 + r) u_n n + (1 - eta) q/(1 + q) u_t]`` (``v_j += J``, ``v_i -= J``,
``w_i, w_j += -(n x J)/q``).

Derivation. Sphere 0 sits between the collider c and the spectator s; ``n^c``, ``n^s`` are the unit normals from 0
to them, ``c = cos(theta) = -n^c.n^s``, ``t^k = z x n^k``, and ``z`` is ONE fixed unit normal of the centres' plane
(it is not re-oriented when collider and spectator swap roles; ``z = n^c x n^s / |..|`` would flip sign at every
collision and flip the sign of the out-of-plane eigenvalues). Write ``u^c = V^c n^c + T^c t^c + W^c z`` and
likewise ``u^s``. With the normals frozen, the collision (0, c) gives

    J   = J_n n^c + J_t t^c + J_z z,  J_n = -(1 + r) V^c / 2,  (J_t, J_z) = -(1 - eta) q / (2 (1 + q)) (T^c, W^c),
    u^c' = u^c + 2 J + 2 J_tan / q    -> V^c' = -r V^c,  (T^c', W^c') = eta (T^c, W^c)   (the rule itself),

and, since ``v_s``, ``w_s`` do not change, ``u^s' = u^s + J - dw_0 x n^s`` with
``dw_0 = -(n^c x J)/q = (-J_t z + J_z t^c)/q``. Using ``z x n^s = t^s`` and ``t^c x n^s = c z``:

    u^s' = u^s + J + (J_t / q) t^s - (c J_z / q) z.

The in-plane part (``J_n n^c + J_t t^c + (J_t/q) t^s``) involves only V^c and T^c, and it is the 2D rule with
``I := q`` term by term (the 2D spin change ``-J_t/I`` of disk 0 is the z-component of ``dw_0``): the paper's 4x4 on
``(V^c, U^c, V^s, U^s)`` (:mod:`collapsecli.core.linear_recursion`) with I = q. The z-component involves only W:

    W^s' = W^s + J_z (1 - c/q) = W^s + a W^c,   a = -(1 - eta)(q - cos theta) / (2 (1 + q)).

After the collision the spectator is the next collider (``n^c_{i+1} = n^s_i``), so the out-of-plane block is

    W^c_{i+1} = a W^c + W^s,   W^s_{i+1} = eta W^c,   characteristic polynomial lambda^2 - a lambda - eta = 0,

independent of r. The split is exact because z -> -z (the mirror of the centres' plane) is a symmetry of frozen-normal
collisions: in-plane velocities and the spin component along z are even, v_z and the in-plane spin components odd.
Spin components along the normals drop out: ``w x n`` has no part of w along n, and a collision changes the spins
only by ``-(n x J)/q``, perpendicular to n (a sphere's spin along its own normal is never seen nor changed).
The normal velocities V live in the in-plane block, so the collapse criterion is the in-plane one (the paper's at
I = q); the out-of-plane pair cannot create or forbid a collapse, but where its modulus exceeds every in-plane
modulus it dominates |u| (W/V grows while the collapse goes on). The tests build the 18-dimensional frozen-normal
map of (v, w) of the three spheres through the 3D collision rule and recover these two blocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core import linear_recursion as lr
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams

#: The out-of-plane pair dominates |u| when its modulus exceeds the largest in-plane modulus by more than the tie
#: band of the in-plane criterion (16 ulp, :data:`~collapsecli.core.linear_recursion.TIE_RTOL`); within the band it
#: is reported as not dominating (e.g. at eta = 1, where both blocks have the decoupled tangential modes +-1).
DOMINANCE_RTOL = lr.TIE_RTOL

NOTE_3D = ("3D spheres: the in-plane block is the paper's matrix with I := q; the out-of-plane block acts on "
           "W = u.z; the verdict is the in-plane one")
NOTE_3D_COLLINEAR = ("theta = 0: by the rotational symmetry about the chain the out-of-plane pair equals the in-plane "
                     "tangential pair; it ties and does not dominate")
NOTE_3D_SMOOTH = ("eta = 1: the out-of-plane pair +-1 is the decoupled tangential motion along z (like the "
                  "in-plane +-1 modes)")


def out_of_plane_coefficient(eta, q, cos_theta):
    """``a = -(1 - eta)(q - cos theta) / (2 (1 + q))``, generic in the arithmetic of the inputs (arrays broadcast)."""
    one = q * 0 + 1
    return -(one - eta) * (q - cos_theta) / (2 * (one + q))


def out_of_plane_matrix_generic(eta, q, cos_theta):
    """The 2x2 map of ``(W^c, W^s)`` over one collision as nested lists in the inputs' arithmetic."""
    one = q * 0 + 1
    return [[out_of_plane_coefficient(eta, q, cos_theta), one], [eta * one, one * 0]]


def recursion_matrix_3d_generic(r, eta, q, cos_theta):
    """The 6x6 map of ``(V^c, U^c, V^s, U^s, W^c, W^s)`` (nested lists): in-plane 4x4 at I = q, out-of-plane 2x2."""
    zero = q * 0
    inner = lr.recursion_matrix_generic(r, eta, q, cos_theta)
    outer = out_of_plane_matrix_generic(eta, q, cos_theta)
    return ([row + [zero, zero] for row in inner]
            + [[zero] * 4 + row for row in outer])


def out_of_plane_eigenvalues(eta: float, q: float, cos_theta: float) -> tuple[complex, complex]:
    """Roots of ``lambda^2 - a lambda - eta`` as ``(dominant, other)``: larger modulus first.

    Real roots: the larger one is ``a/2 + sign(a) sqrt(a^2/4 + eta)`` and the other ``-eta / it`` (no cancellation);
    a tie in modulus (a = 0, eta > 0) puts the positive root first. A complex pair has modulus ``sqrt(-eta)``; the one
    with positive imaginary part is called dominant.
    """
    a = out_of_plane_coefficient(eta, q, cos_theta)
    disc = 0.25 * a * a + eta
    if disc >= 0.0:
        big = 0.5 * a + (math.sqrt(disc) if a >= 0.0 else -math.sqrt(disc))  # a = -0.0 (eta = 1) counts as 0
        small = -eta / big if big != 0.0 else 0.0
        return complex(big) + 0.0, complex(small) + 0.0
    root = math.sqrt(-disc)
    return complex(0.5 * a, root), complex(0.5 * a, -root)


@dataclass(frozen=True)
class LinearAnalysis3D:
    """The 3D linear theory at one point ``(r, eta, q, theta)``.

    in_plane:                 :class:`~collapsecli.core.linear_recursion.LinearAnalysis` of the paper's 4x4 at I = q
                              (it carries the verdict, the dominant in-plane eigenvalue and the ratios).
    q:                        moment of inertia / (m R^2) of the spheres.
    out_of_plane_a:           the coefficient a of the out-of-plane block.
    out_of_plane_matrix:      (2, 2) float64, the map of ``(W^c, W^s)``.
    out_of_plane_eigenvalues: (2,) complex128, larger modulus first.
    lambda_out_of_plane:      the dominant out-of-plane eigenvalue (complex where the pair is complex).
    out_of_plane_dominant:    True iff ``|lambda_out_of_plane|`` exceeds every in-plane modulus (beyond
                              :data:`DOMINANCE_RTOL`): then W, not V or U, sets the decay of |u|.
    notes:                    the in-plane notes and the 3D ones.
    """

    in_plane: lr.LinearAnalysis
    q: float
    out_of_plane_a: float
    out_of_plane_matrix: np.ndarray
    out_of_plane_eigenvalues: np.ndarray
    lambda_out_of_plane: complex
    out_of_plane_dominant: bool
    notes: tuple[str, ...]

    @property
    def r(self) -> float:
        return self.in_plane.r

    @property
    def eta(self) -> float:
        return self.in_plane.eta

    @property
    def theta_deg(self) -> float:
        return self.in_plane.theta_deg

    @property
    def collapse_possible(self) -> bool:
        return self.in_plane.collapse_possible

    @property
    def in_plane_max_modulus(self) -> float:
        """Largest modulus of all four in-plane eigenvalues (at eta = 1 the decoupled +-1 modes included)."""
        return float(abs(self.in_plane.eigenvalues[0]))

    @property
    def status(self) -> str:
        return self.in_plane.verdict

    @property
    def message(self) -> str:
        return "; ".join((self.in_plane.reason,) + self.notes)


def dominates(out_modulus, in_max_modulus, cos_theta):
    """Whether the out-of-plane pair dominates |u| (broadcasts over arrays): its modulus above the largest in-plane
    one beyond :data:`DOMINANCE_RTOL`, and theta > 0. At theta = 0 the out-of-plane pair is exactly the in-plane
    tangential pair (rotational symmetry about the chain), a tie that float64 eigenvalues would split at random."""
    result = (np.asarray(out_modulus) > np.asarray(in_max_modulus) * (1.0 + DOMINANCE_RTOL)) & (np.asarray(cos_theta)
                                                                                             != 1.0)
    return bool(result) if result.ndim == 0 else result


def analyse_3d(params: CollisionParams, theta_deg: float) -> LinearAnalysis3D:
    """Linear analysis of three-sphere collapse; ``params.I`` is the spheres' q (0.4 for uniform spheres)."""
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    return with_out_of_plane(lr.analyse(params, theta_deg))


def with_out_of_plane(inner: lr.LinearAnalysis) -> LinearAnalysis3D:
    """The 3D analysis from the in-plane one (the paper's 4x4 analysed at I = q): adds the out-of-plane block."""
    c = math.cos(math.radians(inner.theta_deg))
    q, eta = inner.I, inner.eta
    dominant, other = out_of_plane_eigenvalues(eta, q, c)
    in_max = float(abs(inner.eigenvalues[0]))
    notes = (inner.notes + (NOTE_3D,) + ((NOTE_3D_SMOOTH,) if eta == 1.0 else ())
             + ((NOTE_3D_COLLINEAR,) if c == 1.0 else ()))
    return LinearAnalysis3D(
        in_plane=inner, q=q, out_of_plane_a=out_of_plane_coefficient(eta, q, c) + 0.0,  # no -0.0
        out_of_plane_matrix=np.array(out_of_plane_matrix_generic(eta, q, c), dtype=float) + 0.0,
        out_of_plane_eigenvalues=np.array([dominant, other]), lambda_out_of_plane=dominant,
        out_of_plane_dominant=dominates(abs(dominant), in_max, c), notes=notes,
    )


def analyse_points_3d(rs, etas, qs, thetas) -> list[LinearAnalysis3D]:
    """:func:`analyse_3d` for every combination (order and duplicates as
    :func:`~collapsecli.core.linear_recursion.analyse_points`)."""
    return [with_out_of_plane(a) for a in lr.analyse_points(rs, etas, qs, thetas)]


def _complex_record(z: complex) -> dict:
    return {"re": float(z.real), "im": float(z.imag), "abs": float(abs(z)), "real": bool(z.imag == 0.0)}


def analysis_record_3d(a: LinearAnalysis3D, flat: bool = False) -> dict:
    """The in-plane record of :func:`~collapsecli.core.linear_recursion.analysis_record` (its column ``I`` is q)
    followed by the 3D quantities: ``dim``, ``out_of_plane_a``, ``lambda_out_of_plane`` and
    ``out_of_plane_dominant``.

    ``flat`` (a CSV row): ``lambda_out_of_plane`` is written as ``lambda_out_of_plane_re``, ``_im`` and ``_abs``
    (``_im`` is 0 exactly for a real eigenvalue and positive for a complex pair), as the in-plane eigenvalues are;
    otherwise it is an object ``{re, im, abs, real}`` and both out-of-plane eigenvalues and the 2x2 matrix are added.
    """
    rec = lr.analysis_record(a.in_plane, flat=flat)
    rec["notes"] = "; ".join(a.notes)
    rec["dim"] = 3
    rec["out_of_plane_a"] = float(a.out_of_plane_a)
    lam = a.lambda_out_of_plane
    if flat:
        rec["lambda_out_of_plane_re"], rec["lambda_out_of_plane_im"] = float(lam.real), float(lam.imag)
        rec["lambda_out_of_plane_abs"] = float(abs(lam))
    else:
        rec["lambda_out_of_plane"] = _complex_record(lam)
        rec["out_of_plane_eigenvalues"] = [_complex_record(complex(z)) for z in a.out_of_plane_eigenvalues]
        rec["out_of_plane_matrix"] = a.out_of_plane_matrix.tolist()
    rec["out_of_plane_dominant"] = a.out_of_plane_dominant
    return rec


# -- where the out-of-plane pair dominates |u| along an interval of r (for `region --dim 3`) ------------------------

#: Cells per collapse interval on which dominance is sampled before each change is bisected: a dominated stretch
#: that starts and ends inside one cell can be missed (like the region scan's own caveat). Over the default region
#: grid (eta step 0.01, theta 0..180 step 1 degree) 4, 8, 16 and 64 cells give the same total dominated length to
#: 1e-12 relative at q = 0.4 and 1.5 (64 cells find one more stretch at q = 1.5, of length 4e-10): where the
#: stretch exists it is one end of the interval. The cost is the numpy eigenvalues at the cells + 1 points.
DOMINANCE_CELLS = 8


def in_plane_max_modulus(r, eta, q: float, cos_theta) -> np.ndarray:
    """Largest modulus of the in-plane 4x4 (I = q) eigenvalues, vectorised over broadcast arrays (numpy eigvals)."""
    r, eta, cos_theta = np.broadcast_arrays(np.asarray(r, float), np.asarray(eta, float), np.asarray(cos_theta, float))
    rows = lr.recursion_matrix_generic(r, eta, q, cos_theta)
    mats = np.empty(r.shape + (4, 4))
    for i in range(4):
        for j in range(4):
            mats[..., i, j] = rows[i][j]
    if mats.size == 0:
        return np.zeros(r.shape)
    return np.abs(np.linalg.eigvals(mats)).max(axis=-1)


def out_of_plane_modulus(eta, q: float, cos_theta) -> np.ndarray:
    """``|lambda|`` of the dominant out-of-plane eigenvalue, vectorised: the larger root modulus of
    ``lambda^2 - a lambda - eta`` (``sqrt(-eta)`` for a complex pair)."""
    eta, cos_theta = np.broadcast_arrays(np.asarray(eta, float), np.asarray(cos_theta, float))
    a = out_of_plane_coefficient(eta, q, cos_theta)
    disc = 0.25 * a * a + eta
    with np.errstate(invalid="ignore"):
        real = 0.5 * np.abs(a) + np.sqrt(np.where(disc >= 0.0, disc, 0.0))
        return np.where(disc >= 0.0, real, np.sqrt(np.abs(eta)))


def dominated_length(r_lo, r_hi, eta, q: float, cos_theta, tol: float, cells: int = DOMINANCE_CELLS) -> np.ndarray:
    """Length of the part of each r interval ``(r_lo, r_hi)`` where the out-of-plane pair dominates |u|.

    All arguments but q, tol and cells are arrays of one shape (one entry per interval). Whether the pair
    dominates (:func:`dominates`) is sampled at ``cells + 1`` equally spaced r; each change is
    bisected to ``tol``; the dominated length is the sum over cells (whole cells dominated at both ends; at a
    change, the dominated side). Within a collapse interval the dominant in-plane eigenvalue is above
    ``r^(1/3)`` (lambda^3 > r), so an interval with ``|lambda_out| <= r_lo^(1/3)`` has no dominated part and is not
    sampled.
    """
    shape = np.broadcast(r_lo, r_hi, eta, cos_theta).shape
    r_lo, r_hi, eta, cos_theta = (np.broadcast_to(np.asarray(x, float), shape).ravel()
                                  for x in (r_lo, r_hi, eta, cos_theta))
    out = np.zeros(r_lo.size)
    m = out_of_plane_modulus(eta, q, cos_theta)
    todo = np.nonzero(m > np.cbrt(r_lo))[0]
    if todo.size == 0:
        return out.reshape(shape)
    lo, hi, et, co, mm = (x[todo] for x in (r_lo, r_hi, eta, cos_theta, m))
    frac = np.linspace(0.0, 1.0, cells + 1)
    rs = lo[:, None] + (hi - lo)[:, None] * frac[None, :]
    # dominant: beyond the tie band DOMINANCE_RTOL, as in analyse_3d
    pos = dominates(mm[:, None], in_plane_max_modulus(rs, et[:, None], q, co[:, None]), co[:, None])
    width = (hi - lo) / cells
    length = np.sum(pos[:, :-1] & pos[:, 1:], axis=1) * width
    k_int, k_cell = np.nonzero(pos[:, :-1] != pos[:, 1:])
    if k_int.size:
        a, b = rs[k_int, k_cell], rs[k_int, k_cell + 1]
        a_pos = pos[k_int, k_cell]
        steps = int(math.ceil(math.log2(max(float(np.max(b - a)), tol) / tol))) + 1
        for _ in range(steps):
            mid = 0.5 * (a + b)
            mid_pos = dominates(mm[k_int], in_plane_max_modulus(mid, et[k_int], q, co[k_int]), co[k_int])
            same = mid_pos == a_pos
            a, b = np.where(same, mid, a), np.where(same, b, mid)
        edge = 0.5 * (a + b)
        part = np.where(a_pos, edge - rs[k_int, k_cell], rs[k_int, k_cell + 1] - edge)
        np.add.at(length, k_int, part)
    out[todo] = length
    return out.reshape(shape)


# -- the extended-precision reference ---------------------------------------------------------------------------

def out_of_plane_eigenvalues_reference(eta, q, theta_deg, dps: int = 50):
    """Both out-of-plane eigenvalues in mpmath at ``dps`` digits (roots of ``lambda^2 - a lambda - eta``), larger
    modulus first; inputs converted exactly."""
    import mpmath

    with mpmath.workdps(dps):
        eta, q = mpmath.mpf(eta), mpmath.mpf(q)
        c = mpmath.cos(mpmath.radians(mpmath.mpf(theta_deg)))
        a = out_of_plane_coefficient(eta, q, c)
        root = mpmath.sqrt(mpmath.mpc(a * a / 4 + eta))
        roots = [a / 2 + root, a / 2 - root]
        return sorted(roots, key=lambda z: (-abs(z), -mpmath.re(z), -mpmath.im(z)))
