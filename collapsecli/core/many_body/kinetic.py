"""Kinetic-theory references of a homogeneous gas of rough inelastic disks: Henderson's contact value, the Enskog
collision frequency, the cooling per collision, the homogeneous cooling law (Haff's law and its rough form) and the
cell crossings per collision behind the engine's runaway guard.

Units (DESIGN.md section 2): disks of radius 1 and mass 1, ``T = <v_x^2>`` (k_B = 1; ``T_tr = sum |v|^2 / (2N)``,
``T_rot = I sum w^2 / N``), time in R / v0. Kinetic-theory papers use ``beta = -eta``.
"""

from __future__ import annotations

import math

import numpy as np

from collapsecli.core.params import CollisionParams

#: Runaway guard: a chunk may have at most this many times the cell crossings per collision of a homogeneous gas
#: at the run's density (:func:`expected_crossings_per_collision`). A cluster drifting as a block crosses cells
#: without colliding; a gas - dense or dilute - stays within a few times the expected ratio.
RUNAWAY_FACTOR = 100.0
#: Relative tolerance of the numerical integration of the rough cooling equations (far below the few-percent
#: agreement expected between a simulation and the homogeneous theory).
COOLING_RTOL = 1e-10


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


def _haff(params: CollisionParams, nu: float, t_tr0: float, t_rot0: float, times: np.ndarray) -> tuple:
    """Smooth disks in closed form: ``T(t) = T0 / (1 + t / t_H)^2``, ``t_H = 4 / ((1 - r^2) omega_E(T0))``."""
    if params.r == 1.0:
        return np.full_like(times, t_tr0), np.full_like(times, t_rot0)
    t_haff = 4.0 / ((1.0 - params.r ** 2) * enskog_collision_frequency(nu, t_tr0))
    return t_tr0 / (1.0 + times / t_haff) ** 2, np.full_like(times, t_rot0)


def homogeneous_cooling(params: CollisionParams, nu: float, t_tr0: float, t_rot0: float, times) -> tuple:
    """Temperatures ``(T_tr, T_rot)`` at ``times`` of a homogeneously cooling gas (Haff's law and its rough form).

    ``dT/dt = omega_E(T_tr) dT/dc`` with :func:`enskog_collision_frequency` and :func:`cooling_per_collision`.
    Smooth disks: Haff's law ``T(t) = T0 / (1 + t / t_H)^2`` with ``t_H = 4 / ((1 - r^2) omega_E(T0))``,
    in closed form. Rough disks: the two coupled equations, integrated numerically (scipy, rtol 1e-10).
    """
    times = np.asarray(times, dtype=float)
    if not params.rotating:
        return _haff(params, nu, t_tr0, t_rot0, times)
    from scipy.integrate import solve_ivp

    def rhs(_t, y):
        tt, tr = max(y[0], 0.0), max(y[1], 0.0)
        rate = enskog_collision_frequency(nu, tt)
        d_tr, d_rot = cooling_per_collision(params, tt, tr)
        return [rate * d_tr, rate * d_rot]

    unique, back = np.unique(times, return_inverse=True)  # sorted, no repeats (solve_ivp needs both)
    if unique.size == 0 or unique[-1] <= 0.0:
        return np.full_like(times, t_tr0), np.full_like(times, t_rot0)
    sol = solve_ivp(rhs, (0.0, float(unique[-1])), [t_tr0, t_rot0], t_eval=unique, rtol=COOLING_RTOL,
                    atol=1e-14, method="LSODA")
    return sol.y[0][back].reshape(times.shape), sol.y[1][back].reshape(times.shape)


def cooling_reference(params: CollisionParams, nu: float, energy: dict) -> dict:
    """The homogeneous cooling law along a run's energy series (columns ``time, t_tr, t_rot``), started from its
    first sample: ``{'time', 't_tr', 't_rot'}`` (the time of the series, measured from its start)."""
    times = np.asarray(energy["time"], dtype=float)
    if times.size == 0:
        return {"time": times, "t_tr": times.copy(), "t_rot": times.copy()}
    t_tr, t_rot = homogeneous_cooling(params, nu, float(energy["t_tr"][0]), float(energy["t_rot"][0]),
                                      times - times[0])
    return {"time": times, "t_tr": t_tr, "t_rot": t_rot}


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


def cooling_matrix(params: CollisionParams) -> np.ndarray:
    """The linear map ``d(T_tr, T_rot)/dc = M (T_tr, T_rot)`` of :func:`cooling_per_collision` (2 x 2).

    In the notation of the two-temperature theory (Huthmann & Zippelius, PRE 56, R6275 (1997); Luding, Huthmann,
    McNamara & Zippelius, PRE 58, 3416 (1998), with ``beta = -eta``): ``M = [[-A, B], [2 B, -2 C]]``.
    """
    first = cooling_per_collision(params, 1.0, 0.0)
    second = cooling_per_collision(params, 0.0, 1.0)
    return np.array([[first[0], second[0]], [first[1], second[1]]])


def asymptotic_ratio(params: CollisionParams) -> float:
    """``R* = T_rot / T_tr`` of the homogeneous cooling state, ``X + sqrt(X^2 + 2)`` with ``X = (A - 2C) / (2B)``
    (the ratio at which both temperatures decay at the same rate per collision); nan for smooth disks."""
    if not params.rotating:
        return math.nan
    m = cooling_matrix(params)
    a, b, c = -m[0, 0], m[0, 1], -m[1, 1] / 2.0
    if b == 0.0:
        return math.nan
    x = (a - 2.0 * c) / (2.0 * b)
    return x + math.sqrt(x * x + 2.0)


def cooling_per_collision_series(params: CollisionParams, t_tr0: float, t_rot0: float, cpp) -> tuple:
    """``(T_tr, T_rot)`` after ``cpp`` collisions per disk of a homogeneous gas, ``exp(M c) (T_tr0, T_rot0)``
    (:func:`cooling_matrix`). In collisions rather than time the collision rate (Enskog, Henderson's g(2)) drops
    out, so only the cooling per collision is tested."""
    from scipy.linalg import expm

    cpp = np.asarray(cpp, dtype=float)
    m = cooling_matrix(params)
    start = np.array([t_tr0, t_rot0])
    out = np.array([expm(m * c) @ start for c in cpp.ravel()]).reshape(cpp.shape + (2,))
    return out[..., 0], out[..., 1]


def haff_law(params: CollisionParams, nu: float, t_tr0: float, times) -> np.ndarray:
    """Haff's law ``T_tr(t) = T_tr0 / (1 + t / tau)^2`` of the homogeneous cooling state: ``tau = 2 / (|lambda| omega_E
    (T_tr0))`` with ``lambda`` the slower decay rate per collision (the larger eigenvalue of :func:`cooling_matrix`;
    ``-(1 - r^2)/2`` for smooth disks, which gives the Haff time ``t_H`` of :func:`homogeneous_cooling`)."""
    times = np.asarray(times, dtype=float)
    rate = float(np.max(np.linalg.eigvals(cooling_matrix(params)).real)) if params.rotating else \
        -(1.0 - params.r ** 2) / 2.0
    if rate >= 0.0:
        return np.full_like(times, t_tr0)
    tau = 2.0 / (abs(rate) * enskog_collision_frequency(nu, t_tr0))
    return t_tr0 / (1.0 + times / tau) ** 2
