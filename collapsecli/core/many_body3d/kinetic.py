"""Kinetic-theory references of a homogeneous gas of rough inelastic spheres (3D): the Carnahan-Starling contact
value, the Enskog collision frequency, the cooling per collision and the homogeneous cooling state.

Units (DESIGN.md section 6, 3D): spheres of radius 1 and mass 1, moment q; temperatures per degree of freedom,
``T_tr = sum |v|^2 / (3N)``, ``T_rot = q sum |w|^2 / (3N)`` (equipartition is R = T_rot / T_tr = 1); time in
R / v0. The two-temperature theory is Huthmann & Zippelius, PRE 56, R6275 (1997) and Luding, Huthmann, McNamara &
Zippelius, PRE 58, 3416 (1998), written here in the paper's eta (kinetic-theory papers use beta = -eta).

Cooling per collision (derived from the rule of ``kernels/collision3d.py`` averaged over flux-weighted Maxwellian
collisions; the tests redo these averages by Monte Carlo through the rule itself):

- ``<u_n^2> = 4 T_tr`` (flux weight |u_n|), tangential relative velocity ``u_t = g_t - s x n`` with
  ``<|g_t|^2> = 4 T_tr``, ``<|s x n|^2> = 4 T_rot / q`` (``s = w_i + w_j``);
- energy lost per collision ``(1 - r^2) T_tr + (1 - eta^2) (q T_tr + T_rot) / (1 + q)``; rotational energy gained
  ``4 b^2 (q T_tr + T_rot) - 4 b T_rot`` with ``b = (1 - eta) / (2 (1 + q))``;
- per collision per sphere (each collision counts for two; E_tr = 3N T_tr / 2, E_rot = 3N T_rot / 2):
  ``d(T_tr, T_rot)/dc = (4/3) [[-A, B], [B, -C]] (T_tr, T_rot)`` with ``h = q b``,
  ``A = (1 - r^2)/4 + h (1 - h)``, ``B = h^2 / q``, ``C = (h / q)(1 - h / q)`` - the Huthmann-Zippelius form.
"""

from __future__ import annotations

import math

import numpy as np

from collapsecli.core.params import CollisionParams

#: Contact diameter (two unit radii).
SIGMA = 2.0
#: Relative tolerance of the numerical integration of the cooling equations.
COOLING_RTOL = 1e-10


def carnahan_starling_contact_value(nu: float) -> float:
    """Pair correlation at contact of hard spheres, Carnahan-Starling: ``g(sigma) = (1 - nu/2) / (1 - nu)^3``."""
    return (1.0 - nu / 2.0) / (1.0 - nu) ** 3


def number_density(nu: float) -> float:
    """Spheres per unit volume at volume fraction ``nu``: ``3 nu / (4 pi)``."""
    return 3.0 * nu / (4.0 * math.pi)


def enskog_collision_frequency3d(nu: float, temperature: float) -> float:
    """Enskog collision frequency per sphere: ``4 n sigma^2 g(sigma) sqrt(pi T)`` (sigma = 2, n = 3 nu / (4 pi)).

    The cross-section ``pi sigma^2`` times the mean relative speed ``sqrt(16 T / pi)`` of two Maxwellian spheres
    (mass 1, ``T`` per component) times the contact density ``n g``. The total collision rate of N spheres is
    ``N * frequency / 2``.
    """
    return 4.0 * number_density(nu) * SIGMA ** 2 * carnahan_starling_contact_value(nu) * math.sqrt(math.pi * temperature)


def hz_coefficients(params: CollisionParams) -> tuple[float, float, float]:
    """``(A, B, C)`` of the Huthmann-Zippelius equations in the paper's eta: ``h = q (1 - eta) / (2 (1 + q))``,
    ``A = (1 - r^2)/4 + h (1 - h)``, ``B = h^2 / q``, ``C = (h / q)(1 - h / q)`` (``params.I`` is q)."""
    r, eta, q = params.r, params.eta, params.I
    h = q * (1.0 - eta) / (2.0 * (1.0 + q))
    return (1.0 - r * r) / 4.0 + h * (1.0 - h), h * h / q, (h / q) * (1.0 - h / q)


def collision_energy_changes(params: CollisionParams, t_tr: float, t_rot: float) -> tuple[float, float]:
    """Mean change per collision of the total energy and of the rotational energy (Maxwellian, molecular chaos),
    from the rule directly (see the module doc): ``(<dE>, <dE_rot>)``."""
    r, eta, q = params.r, params.eta, params.I
    d_e = -(1.0 - r * r) * t_tr
    if not params.rotating:
        return d_e, 0.0
    b = (1.0 - eta) / (2.0 * (1.0 + q))
    d_e -= (1.0 - eta * eta) * (q * t_tr + t_rot) / (1.0 + q)
    d_rot = 4.0 * b * b * (q * t_tr + t_rot) - 4.0 * b * t_rot
    return d_e, d_rot


def cooling_per_collision3d(params: CollisionParams, t_tr: float, t_rot: float) -> tuple[float, float]:
    """``(dT_tr/dc, dT_rot/dc)`` per collision per sphere from :func:`collision_energy_changes`:
    ``dT_tr/dc = (<dE> - <dE_rot>) / 3``, ``dT_rot/dc = <dE_rot> / 3``."""
    d_e, d_rot = collision_energy_changes(params, t_tr, t_rot)
    return (d_e - d_rot) / 3.0, d_rot / 3.0


def cooling_matrix3d(params: CollisionParams) -> np.ndarray:
    """``(4/3) [[-A, B], [B, -C]]`` (:func:`hz_coefficients`): ``d(T_tr, T_rot)/dc = M (T_tr, T_rot)``; smooth
    spheres keep their spins (``B = C = 0`` for the rotational row)."""
    a, b, c = hz_coefficients(params)
    return 4.0 / 3.0 * np.array([[-a, b], [b, -c]])


def asymptotic_ratio3d(params: CollisionParams) -> float:
    """``R* = T_rot / T_tr`` of the homogeneous cooling state: ``[A - C + sqrt((A - C)^2 + 4 B^2)] / (2 B)``, the
    ratio at which both temperatures decay at the same rate per collision; nan for smooth spheres (B = 0)."""
    a, b, c = hz_coefficients(params)
    if b == 0.0:
        return math.nan
    return (a - c + math.sqrt((a - c) ** 2 + 4.0 * b * b)) / (2.0 * b)


def homogeneous_cooling3d(params: CollisionParams, nu: float, t_tr0: float, t_rot0: float, times) -> tuple:
    """Temperatures ``(T_tr, T_rot)`` at ``times`` of a homogeneously cooling gas: ``dT/dt = omega_E(T_tr) dT/dc``
    (:func:`enskog_collision_frequency3d`, :func:`cooling_matrix3d`). Smooth spheres: Haff's law
    ``T_tr = T0 / (1 + t / t_H)^2``, ``t_H = 6 / ((1 - r^2) omega_E(T0))``, in closed form; rough spheres integrated
    numerically (scipy LSODA, rtol 1e-10)."""
    times = np.asarray(times, dtype=float)
    if not params.rotating:
        if params.r == 1.0:
            return np.full_like(times, t_tr0), np.full_like(times, t_rot0)
        t_haff = 6.0 / ((1.0 - params.r ** 2) * enskog_collision_frequency3d(nu, t_tr0))
        return t_tr0 / (1.0 + times / t_haff) ** 2, np.full_like(times, t_rot0)
    from scipy.integrate import solve_ivp

    m = cooling_matrix3d(params)

    def rhs(_t, y):
        tt = max(y[0], 0.0)
        return list(enskog_collision_frequency3d(nu, tt) * (m @ np.array([tt, max(y[1], 0.0)])))

    unique, back = np.unique(times, return_inverse=True)
    if unique.size == 0 or unique[-1] <= 0.0:
        return np.full_like(times, t_tr0), np.full_like(times, t_rot0)
    sol = solve_ivp(rhs, (0.0, float(unique[-1])), [t_tr0, t_rot0], t_eval=unique, rtol=COOLING_RTOL,
                    atol=1e-14 * max(t_tr0, t_rot0, 1e-300), method="LSODA")
    return sol.y[0][back].reshape(times.shape), sol.y[1][back].reshape(times.shape)


def expected_crossings_per_collision3d(nu: float, cell: float) -> float:
    """Cell crossings per collision of a homogeneous Maxwellian gas (T cancels): crossing rate per sphere
    ``<|v_x| + |v_y| + |v_z|> / s = 3 sqrt(2 T / pi) / s``, two spheres per collision."""
    return 2.0 * 3.0 * math.sqrt(2.0 / math.pi) / cell / enskog_collision_frequency3d(nu, 1.0)
