"""Flat-surface linear recursion of three-body collapse (paper Sec. III) and its collapse criterion.

State before collision i: ``(V^c, U^c, V^s, U^s)`` with ``V^c = u^c . n^c``, ``U^c = u^c . n^s``,
``V^s = u^s . n^s``, ``U^s = u^s . n^c`` (u: relative contact velocity of a pair with the central disk 0,
n^c / n^s: unit normals from disk 0 to the collider / spectator; each ``U`` is the projection onto the OTHER
normal). With the normals frozen (flat-surface approximation: ``n^c_{i+1} = n^s_i``, ``n^s_{i+1} = n^c_i``), one
collision maps the state linearly by the paper's 4x4 matrix. Derivation (a_n, a_t, b_w of
:meth:`CollisionParams.coefficients`, c = cos(theta) = -n^c.n^s, T = u^c.t^c the collider's tangential part, so
that ``T (t^c . n^s) = U^c + c V^c``): the collider's pair keeps ``u^c' = -r V^c n^c + eta T t^c``; disk 0 takes
``dv_0 = a_n V^c n^c + a_t T t^c`` and ``dw_0 = b_w T``, so ``u^s' = u^s - dv_0 - dw_0 t^s``. Projecting,

    V^c_{i+1} = u^s'.n^s = (a_n - a_t) c V^c - a_t U^c + V^s
    U^c_{i+1} = u^s'.n^c = (-a_n + b_w c) V^c + b_w U^c + U^s
    V^s_{i+1} = u^c'.n^c = -r V^c
    U^s_{i+1} = u^c'.n^s = (r + eta) c V^c + eta U^c

which is the printed matrix (DESIGN.md section 2; the tests measure it through the collision rule). Its
characteristic polynomial is the paper's eq. (9), ``lambda^4 + a3 lambda^3 + a2 lambda^2 + a1 lambda + a0``.

Collapse criterion (the paper's, DESIGN.md section 2): the eigenvalue of largest modulus is real, unique in modulus,
in (0, 1), and ``lambda^3 > r``; then ``|V|, |U| ~ lambda^i``, ``t_i ~ (r/lambda^2)^i``, ``d_i ~ (r/lambda)^i``.
Special cases: at ``eta = 1`` the two decoupled tangential modes (eigenvalues +-1) are dropped and only ``k+-`` of
eq. (10) count; at ``theta = 0`` (eta < 1) the tangential block decouples too, and the criterion is applied to all
four eigenvalues (the theta -> 0+ limit). Near ``eta -> 1`` the eigenvalues close to +-1 are given to first order
in ``1 - eta`` by :func:`perturbative_eigenvalues`; the positive one dominates iff ``theta`` exceeds
:func:`critical_angle` (eq. 11 with the inequality corrected, DESIGN.md erratum 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams, check_range

#: Largest angle theta (degrees) the geometry allows: beyond it disks 1 and 2 would overlap.
THETA_GEOMETRIC_MAX = 120.0
#: Largest angle accepted at all (Fig. 3 extends the linear theory beyond 120 degrees, as a formal continuation).
THETA_MAX = 180.0

#: Relative modulus difference below which two eigenvalues count as tied ("not unique in modulus").
#: Eigenvalues of the 4x4 map come out of a backward-stable solver with absolute errors of a few ulp of the
#: largest modulus (entries and roots are O(1)); 16 ulp covers that noise and nothing more, so a tie band is
#: only as wide as the arithmetic forces it to be (a wider band would move region boundaries by band/slope).
TIE_RTOL = 16.0 * np.finfo(float).eps

# Verdict codes (shared with the region scan and the numba kernel in collapsecli.kernels.linear).
POSSIBLE = 0  #: collapse possible
COMPLEX = 1  #: the dominant eigenvalue is one of a complex pair
NEGATIVE = 2  #: the dominant eigenvalue is real and negative
TIE = 3  #: two distinct eigenvalues share the largest modulus
CUBE = 4  #: lambda^3 <= r: the flat-surface approximation fails (t_i shrinks slower than the velocities)
NOT_BELOW_ONE = 5  #: the dominant eigenvalue is >= 1: no decay
ZERO = 6  #: all eigenvalues vanish

VERDICTS = {
    POSSIBLE: "collapse_possible",
    COMPLEX: "dominant_complex",
    NEGATIVE: "dominant_negative",
    TIE: "dominant_not_unique",
    CUBE: "cube_condition",
    NOT_BELOW_ONE: "dominant_not_below_one",
    ZERO: "dominant_zero",
}
REASONS = {
    POSSIBLE: "collapse possible",
    COMPLEX: "dominant eigenvalue is complex",
    NEGATIVE: "dominant eigenvalue is negative",
    TIE: "dominant not unique in modulus",
    CUBE: "lambda^3 <= r",
    NOT_BELOW_ONE: "dominant eigenvalue >= 1",
    ZERO: "all eigenvalues vanish",
}

NOTE_NONROTATING = ("eta = 1 (nonrotating): the decoupled tangential modes +-1 are dropped; the criterion uses "
                    "k+- of eq. (10)")
NOTE_COLLINEAR = ("theta = 0: the tangential block decouples; the criterion is applied to all four eigenvalues "
                  "(the theta -> 0+ limit)")
NOTE_PAIR = ("eta near 1: the eigenvalues near +1 and -1 are refined by their offsets 1 - |lambda|, and their "
             "dominance decided on them")
NOTE_CLIMBED = ("the leading moduli tie in float64 (within 16 ulp): the verdict was decided at 50 digits "
                "(mpmath)")
NOTE_PROHIBITED = "theta > 120 degrees: geometrically prohibited (disks 1 and 2 overlap); formal continuation only"


def check_theta(theta_deg) -> float:
    """``theta_deg`` as a float in [0, 180] degrees, or :class:`ParameterError` naming ``theta``."""
    return check_range("theta", theta_deg, 0.0, THETA_MAX)


def recursion_matrix_generic(r, eta, inertia, cos_theta):
    """The recursion matrix as nested lists in the arithmetic of the inputs (float, mpmath, Fraction).

    Rows as derived in the module docstring; the slow generic twin of :func:`recursion_matrix` (exact
    characteristic-polynomial checks run it in rational arithmetic).
    """
    one = inertia * 0 + 1
    a_n = (one + r) / 2
    a_t = inertia * (one - eta) / (2 * (inertia + one))
    b_w = (one - eta) / (2 * (inertia + one))
    zero = one * 0
    return [
        [(a_n - a_t) * cos_theta, -a_t, one, zero],
        [-a_n + b_w * cos_theta, b_w, zero, one],
        [-r, zero, zero, zero],
        [(r + eta) * cos_theta, eta, zero, zero],
    ]


def recursion_matrix(params: CollisionParams, theta_deg: float) -> np.ndarray:
    """The paper's 4x4 map of ``(V^c, U^c, V^s, U^s)`` over one collision, as a float64 array of shape (4, 4).

    ``theta_deg``: angle at the central disk between -n1 and n2 in degrees (0 = collinear chain).
    """
    c = math.cos(math.radians(theta_deg))
    return np.array(recursion_matrix_generic(params.r, params.eta, params.I, c), dtype=float) + 0.0  # no -0.0


def characteristic_coefficients(r, eta, inertia, cos_theta):
    """``(a3, a2, a1, a0)`` of eq. (9): ``det(lambda - M) = lambda^4 + a3 lambda^3 + a2 lambda^2 + a1 lambda + a0``.

    Generic: works for floats, mpmath numbers, ``fractions.Fraction`` and numpy arrays (broadcast), so the same
    formula serves the scalar analysis, the vectorised region scan and the exact/extended-precision references.
    """
    one = inertia * 0 + 1  # a 1 in the arithmetic of the inputs
    k = 2 * (inertia + one)
    a3 = -((one + r) / 2 * cos_theta + (one - eta) * (one - inertia * cos_theta) / k)
    a2 = r - eta + (one + r) * (one - eta) * (cos_theta - inertia) / (2 * k)
    a1 = eta * (one + r) / 2 * cos_theta + r * (one - eta) * (inertia * cos_theta - one) / k
    a0 = -eta * r
    return a3, a2, a1, a0


def nonrotating_eigenvalues(r: float, theta_deg: float) -> tuple[complex, complex]:
    """``(k+, k-)`` of eq. (10) for smooth disks (eta = 1): ``k+- = b/2 +- sqrt(b^2/4 - r)``,
    ``b = (1+r) cos(theta)/2``.

    The roots of ``lambda^2 - b lambda + r``; the one of smaller modulus is formed as ``r / k`` to avoid
    cancellation. Complex (conjugate) when ``b^2 < 4 r``.
    """
    b = (1.0 + r) * math.cos(math.radians(theta_deg)) / 2.0
    disc = b * b / 4.0 - r
    if disc >= 0.0:
        big = b / 2.0 + math.copysign(math.sqrt(disc), b)
        small = r / big if big != 0.0 else 0.0
        return (complex(big), complex(small)) if b >= 0 else (complex(small), complex(big))
    root = math.sqrt(-disc)
    return complex(b / 2.0, root), complex(b / 2.0, -root)


def perturbative_eigenvalues(params: CollisionParams, theta_deg: float) -> tuple[float, float]:
    """First-order (in ``1 - eta``) eigenvalues near +1 and -1, independent of r (paper, after eq. 10).

    ``lambda+ = 1 - (1-eta) (1/2 + 3I/4 - c/4) / ((2 - c)(I + 1))`` and
    ``lambda- = -1 + (1-eta) (3/2 + 3I/4 + 3c/4) / ((2 + c)(I + 1))``, c = cos(theta), from
    ``p(lambda) = (lambda^2 - 1)(lambda^2 - b lambda + r) + (1 - eta) q(lambda)`` and ``d lambda = -(1-eta) q/p'``.
    """
    eps, inertia = 1.0 - params.eta, params.I
    c = math.cos(math.radians(theta_deg))
    plus = 1.0 - eps * (0.5 + 0.75 * inertia - 0.25 * c) / ((2.0 - c) * (inertia + 1.0))
    minus = -1.0 + eps * (1.5 + 0.75 * inertia + 0.75 * c) / ((2.0 + c) * (inertia + 1.0))
    return plus, minus


def critical_cosine(inertia: float) -> float:
    """``(-3I + sqrt(9I^2 + 16))/2``: for eta -> 1 the positive eigenvalue dominates iff cos(theta) is below it.

    (Corrected eq. 11, DESIGN.md erratum 1: from ``lambda+ > -lambda-`` at first order, i.e. ``c^2 + 3Ic - 4 < 0``.)
    Written as ``8 / (3I + sqrt(9I^2 + 16))`` to avoid cancellation at large I. ``inertia`` > 0, else
    :class:`ParameterError` (``I``).
    """
    inertia = check_range("I", inertia, 0.0, None, lo_open=True)
    return 8.0 / (3.0 * inertia + math.sqrt(9.0 * inertia * inertia + 16.0))


def critical_angle(inertia: float) -> float | None:
    """Critical angle (degrees) of corrected eq. (11): for eta -> 1 collapse needs theta above it.

    40.5 degrees for the paper's I = 1.5; ``None`` for I <= 1, where the positive eigenvalue always dominates.
    """
    c = critical_cosine(inertia)
    if c >= 1.0:
        return None
    return math.degrees(math.acos(c))


def classify(roots, r, tie_rtol=TIE_RTOL) -> int:
    """Verdict code of the collapse criterion for the eigenvalues that count (sequence, any order).

    Order of the checks: complex dominant, tie in modulus (relative band ``tie_rtol``), negative, >= 1,
    lambda^3 <= r. A root counts as real when its imaginary part is exactly 0, as the eigenvalue solvers return it
    (they decide real vs complex from the sign of a 2x2 block's discriminant, which is accurate in r to
    round-off). Generic: works for Python/numpy complex and for mpmath numbers (pass a tiny ``tie_rtol`` then).
    Twin of :func:`collapsecli.kernels.linear.classify_roots`.
    """
    mods = [abs(z) for z in roots]
    top = max(mods)
    if top == 0:
        return ZERO
    k = max(range(len(mods)), key=lambda j: mods[j])

    def imag(z):
        return getattr(z, "imag", 0)

    if imag(roots[k]) != 0:
        return COMPLEX
    for j, m in enumerate(mods):
        if j != k and m >= top * (1 - tie_rtol):
            return COMPLEX if imag(roots[j]) != 0 else TIE
    lam = getattr(roots[k], "real", roots[k])
    if lam < 0:
        return NEGATIVE
    if lam >= 1:
        return NOT_BELOW_ONE
    if lam * lam * lam <= r:
        return CUBE
    return POSSIBLE


#: The tangential pair near +-1 is refined by its offsets for 0 < 1 - eta <= NEAR_ONE (see :func:`tangential_pair`).
NEAR_ONE = 0.25
#: Newton steps allowed for an offset (it starts within round-off of the root and converges quadratically).
PAIR_NEWTON_STEPS = 8
#: Below this 1 - eta the float64 roots near +-1 cannot carry the offsets (their round-off ~1e-16 exceeds eps * mu):
#: Newton then starts from the offsets' eps -> 0 limit q(+-1) / (2 k(+-1)) (twin of the kernel's constants).
UNRESOLVED_EPS = 1e-12
#: ... provided the extreme real roots lie within this of +1 and -1.
PAIR_WINDOW = 1e-8


def _pair_offset(sign, eps, b, r, q, start):
    q3, q2, q1, q0 = q
    x, step = start, math.inf
    for _ in range(PAIR_NEWTON_STEPS):
        lam = sign * (1.0 - eps * x)
        k, dk = lam * lam - b * lam + r, 2.0 * lam - b
        qv = ((q3 * lam + q2) * lam + q1) * lam + q0
        dq = (3.0 * q3 * lam + 2.0 * q2) * lam + q1
        f = qv - x * (2.0 - eps * x) * k
        df = -sign * eps * dq - (2.0 - 2.0 * eps * x) * k + x * (2.0 - eps * x) * sign * eps * dk
        if df == 0.0:
            return x, False
        step = f / df
        x -= step
        if abs(step) <= 4e-16 * abs(x):
            return x, True
    return x, abs(step) <= 1e-12 * abs(x)


def tangential_pair(r, eta, inertia, cos_theta, roots):
    """The two real eigenvalues near +1 and -1 for eta close to 1, by their offsets (twin of the kernel's).

    With ``eps = 1 - eta``, eq. (9) is exactly ``p = (lambda^2 - 1)(lambda^2 - b lambda + r) + eps q(lambda)``
    (b = (1+r) cos(theta)/2, q the cubic of the eps terms). Writing ``lambda = +-(1 - eps x)`` and dividing eps out
    analytically gives an equation for the offset x that Newton solves to relative round-off from the plain roots.
    The moduli of the pair are ``1 - eps mu`` and ``1 - eps nu``: which one dominates is decided on mu vs nu,
    which float64 moduli near 1 cannot resolve when eps is small (their r-derivative is only ~ eps^2).

    Returns ``(ip, im, mu, nu)`` (indices into ``roots``, whose entries are replaced by the refined values) or
    ``None`` when not applicable (eps outside (0, NEAR_ONE], or no real roots within eps of +1 and -1; for
    eps < UNRESOLVED_EPS, where round-off exceeds eps, within PAIR_WINDOW, Newton then starting from the offsets'
    eps -> 0 limit).
    """
    eps = 1.0 - eta
    if not (0.0 < eps <= NEAR_ONE):
        return None
    real = [j for j in range(len(roots)) if roots[j].imag == 0.0]
    if len(real) < 2:
        return None
    ip = max(real, key=lambda j: roots[j].real)
    im = min(real, key=lambda j: roots[j].real)
    kk = 2.0 * (inertia + 1.0)
    b = 0.5 * (1.0 + r) * cos_theta
    q = (-(1.0 - inertia * cos_theta) / kk, 1.0 + (1.0 + r) * (cos_theta - inertia) / (2.0 * kk),
         -b + r * (inertia * cos_theta - 1.0) / kk, r)
    if roots[ip].real > 1.0 - eps and roots[im].real < -1.0 + eps:
        start_p, start_m = (1.0 - roots[ip].real) / eps, (1.0 + roots[im].real) / eps
    elif (eps < UNRESOLVED_EPS and abs(roots[ip].real - 1.0) <= PAIR_WINDOW
          and abs(roots[im].real + 1.0) <= PAIR_WINDOW):
        # the roots' round-off exceeds eps * offset: start from the offsets' eps -> 0 limit q(+-1) / (2 k(+-1))
        q3, q2, q1, q0 = q
        start_p = (q3 + q2 + q1 + q0) / (2.0 * (1.0 - b + r))
        start_m = (-q3 + q2 - q1 + q0) / (2.0 * (1.0 + b + r))
    else:
        return None
    mu, ok_p = _pair_offset(1.0, eps, b, r, q, start_p)
    nu, ok_m = _pair_offset(-1.0, eps, b, r, q, start_m)
    if not (ok_p and ok_m) or mu <= 0.0 or nu <= 0.0:
        return None
    roots[ip] = complex(1.0 - eps * mu)
    roots[im] = complex(-(1.0 - eps * nu))
    return ip, im, mu, nu


def classify_pair(roots, r, pair, eps, tie_rtol=TIE_RTOL) -> int:
    """:func:`classify` with the dominance inside the tangential pair decided on the offsets (mu vs nu)."""
    ip, im, mu, nu = pair
    others = [j for j in range(len(roots)) if j not in (ip, im)]
    j_other = max(others, key=lambda j: abs(roots[j]))
    top_other = abs(roots[j_other])
    winner = ip if mu < nu else im
    pair_mod = 1.0 - eps * min(mu, nu)
    if top_other > pair_mod * (1.0 + tie_rtol):
        return classify(roots, r, tie_rtol)
    if top_other >= pair_mod * (1.0 - tie_rtol):
        return COMPLEX if roots[j_other].imag != 0.0 else TIE
    if abs(nu - mu) <= tie_rtol * max(mu, nu):
        return TIE
    lam = roots[winner].real
    if lam < 0.0:
        return NEGATIVE
    if lam * lam * lam <= r:
        return CUBE
    return POSSIBLE


#: Digits of the automatic climb when float64 moduli tie (:func:`climbed_verdict`): a tie within TIE_RTOL (16 ulp)
#: is a modulus difference below ~4e-15 relative; the hardest case, 1 - eta one ulp below 1 (1.1e-16), splits the
#: pair near +-1 by (1 - eta)(nu - mu) ~ 1e-17 relative, so 50 digits resolve it with ~30 digits to spare.
CLIMB_DPS = 50
#: Tie band of the climbed verdict: far below float64 round-off, far above 50 digits' (as the 50-digit reference
#: of the tests, ``collapsecli.core.region.REFERENCE_TIE_RTOL``). A tie that survives it is a true tie.
CLIMB_TIE_RTOL = 1e-30


def climbed_verdict(r, eta, inertia, theta_deg, dps: int = CLIMB_DPS) -> int:
    """Verdict code at one point from the roots of eq. (9) in mpmath at ``dps`` digits (k+- of eq. 10 at eta = 1),
    classified with :data:`CLIMB_TIE_RTOL`: the next rung of the precision ladder for a float64 modulus tie.

    The inputs are the float64 parameters, converted exactly. Double-double would resolve these ties too (~1e-32
    against splits of ~1e-17), but there is no double-double eigenvalue solver, and a climb happens only inside a
    16-ulp tie band (a few points of a scan), where the ~2 ms of an mpmath polyroots cost nothing measurable.
    """
    return reference_verdict(r, eta, inertia, theta_deg, dps, CLIMB_TIE_RTOL)


def reference_verdict(r, eta, inertia, theta_deg, dps: int, tie_rtol) -> int:
    """Verdict code at one point in mpmath at ``dps`` digits, with moduli tied within ``tie_rtol``.

    Roots of eq. (9) by :func:`mpmath.polyroots` (or k+- of eq. 10 at eta = 1); the inputs (floats or mpmath
    numbers) are converted exactly. Shared by the climb (:func:`climbed_verdict`) and the accuracy tests' reference
    (:func:`collapsecli.core.region.verdict_reference`).
    """
    import mpmath

    with mpmath.workdps(dps):
        r, eta, inertia = mpmath.mpf(r), mpmath.mpf(eta), mpmath.mpf(inertia)
        c = mpmath.cos(mpmath.radians(mpmath.mpf(theta_deg)))
        if eta == 1:
            b = (1 + r) * c / 2
            disc = b * b / 4 - r
            if disc >= 0:
                roots = [b / 2 + mpmath.sqrt(disc), b / 2 - mpmath.sqrt(disc)]
            else:
                roots = [mpmath.mpc(b / 2, mpmath.sqrt(-disc)), mpmath.mpc(b / 2, -mpmath.sqrt(-disc))]
        else:
            a3, a2, a1, a0 = characteristic_coefficients(r, eta, inertia, c)
            try:  # mpmath >= 1.4 wants ascending order; 1.3 has no ``asc`` and takes descending order
                roots = mpmath.polyroots([a0, a1, a2, a3, 1], maxsteps=400, extraprec=3 * dps, asc=True)
            except TypeError:
                roots = mpmath.polyroots([1, a3, a2, a1, a0], maxsteps=400, extraprec=3 * dps)
        return classify(roots, r, tie_rtol=tie_rtol)


def counted_verdict(r, eta, inertia, theta_deg, eigenvalues=None, climb: bool = True):
    """``(code, counted)``: the verdict and the eigenvalues the criterion uses at one point (numpy eigensolver).

    eta = 1: k+- of eq. (10); otherwise all four eigenvalues, the tangential pair refined near eta = 1
    (:func:`tangential_pair`). ``eigenvalues`` may pass precomputed eigenvalues of the recursion matrix.
    Fast path in float64; only when the moduli tie within TIE_RTOL (verdict TIE) and ``climb`` is set, the verdict
    is decided one rung up, by :func:`climbed_verdict` (the counted eigenvalues stay the float64 ones).
    """
    if eta == 1.0:
        counted = np.array(nonrotating_eigenvalues(r, theta_deg))
        code = classify(counted, r)
    else:
        c = math.cos(math.radians(theta_deg))
        if eigenvalues is None:
            eigenvalues = np.linalg.eigvals(np.array(recursion_matrix_generic(r, eta, inertia, c), dtype=float))
        counted = np.array(eigenvalues, dtype=complex)
        pair = tangential_pair(r, eta, inertia, c, counted)
        code = classify(counted, r) if pair is None else classify_pair(counted, r, pair, 1.0 - eta)
    if code == TIE and climb:
        code = climbed_verdict(r, eta, inertia, theta_deg)
    return code, counted


def sort_by_modulus(values) -> np.ndarray:
    """Complex array sorted by modulus, largest first; ties broken by larger real part, then larger imag part."""
    values = np.asarray(values, dtype=complex)
    order = sorted(range(values.size), key=lambda i: (-abs(values[i]), -values[i].real, -values[i].imag))
    return values[order]


def _dominant(counted: np.ndarray, code: int) -> complex:
    """The dominant counted eigenvalue: the first by modulus, except that within a resolved tie band the
    verdict decides (a NEGATIVE verdict means the negative one dominates)."""
    first = complex(counted[0])
    if len(counted) > 1 and abs(abs(counted[1]) - abs(first)) <= 1e-12 * abs(first):
        second = complex(counted[1])
        if code == NEGATIVE and second.imag == 0.0 and second.real < 0.0 <= first.real:
            return second
        if code in (POSSIBLE, CUBE) and second.imag == 0.0 and second.real > 0.0 > first.real:
            return second
    return first


def _null_vector(matrix: np.ndarray, lam: complex) -> np.ndarray:
    """Unit right eigenvector of ``matrix`` for eigenvalue ``lam`` (smallest right singular vector of M - lam)."""
    shifted = matrix.astype(complex) - lam * np.eye(matrix.shape[0])
    _, _, vh = np.linalg.svd(shifted)
    v = vh[-1].conj()
    k = int(np.argmax(np.abs(v)))
    v = v * (abs(v[k]) / v[k])  # phase: largest component real and positive
    return v / np.linalg.norm(v)


@dataclass(frozen=True)
class LinearAnalysis:
    """The linear three-body theory at one point ``(r, eta, I, theta)``.

    matrix:          (4, 4) float64, the map of ``(V^c, U^c, V^s, U^s)`` over one collision.
    eigenvalues:     (4,) complex128, all eigenvalues sorted by modulus, largest first.
    counted:         complex128 array of the eigenvalues the criterion uses: all four, or (k+, k-) at eta = 1.
    dominant:        complex, the counted eigenvalue of largest modulus.
    eigenvector:     (4,) unit eigenvector of ``dominant``: float64 when ``dominant`` is real (largest component
                     positive), complex128 otherwise.
    collapse_possible, code, verdict, reason: the criterion's outcome (``verdict`` a short name from
                     :data:`VERDICTS`, ``reason`` a phrase from :data:`REASONS`).
    velocity_ratio:  lambda, the per-collision ratio of V and U; ``time_ratio`` r/lambda^2 (t_i);
                     ``distance_ratio`` r/lambda (d_i). NaN unless the dominant eigenvalue is real and positive.
    notes:           special rules applied (eta = 1, theta = 0, theta > 120).
    status/message:  ``status`` equals ``verdict``; ``message`` is the reason plus the notes.
    """

    r: float
    eta: float
    I: float  # noqa: E741 - the paper's symbol
    theta_deg: float
    matrix: np.ndarray
    eigenvalues: np.ndarray
    counted: np.ndarray
    dominant: complex
    eigenvector: np.ndarray
    collapse_possible: bool
    code: int
    verdict: str
    reason: str
    velocity_ratio: float
    time_ratio: float
    distance_ratio: float
    notes: tuple[str, ...]

    @property
    def lam(self) -> float:
        """The dominant eigenvalue as a real number (NaN if it is complex)."""
        return self.dominant.real if self.dominant.imag == 0.0 else math.nan

    @property
    def status(self) -> str:
        return self.verdict

    @property
    def message(self) -> str:
        return "; ".join((self.reason,) + self.notes)

    @property
    def geometrically_allowed(self) -> bool:
        return self.theta_deg <= THETA_GEOMETRIC_MAX


def analyse(params: CollisionParams, theta_deg: float) -> LinearAnalysis:
    """Linear (flat-surface) analysis of three-body collapse at ``params`` and angle ``theta_deg`` (degrees).

    Builds the recursion matrix, its eigenvalues and eigenvector and applies the collapse criterion, with the
    eta = 1 rule (only k+- of eq. 10 count) and the theta = 0 rule (all four eigenvalues, theta -> 0+ limit).
    ``theta_deg`` may go up to 180 (formal continuation beyond the geometric limit 120, noted in ``notes``).
    """
    if not isinstance(params, CollisionParams):
        raise ParameterError("params", params, "a CollisionParams")
    theta_deg = check_theta(theta_deg)
    matrix = recursion_matrix(params, theta_deg)
    code, counted = counted_verdict(params.r, params.eta, params.I, theta_deg, np.linalg.eigvals(matrix), climb=False)
    counted = sort_by_modulus(counted)
    notes = []
    if code == TIE:  # float64 cannot split the moduli: climb one rung (the fast path pays nothing for this)
        code = climbed_verdict(params.r, params.eta, params.I, theta_deg)
        notes.append(NOTE_CLIMBED)
    if params.eta == 1.0:
        eigenvalues = sort_by_modulus(np.linalg.eigvals(matrix))
        notes.append(NOTE_NONROTATING)
    else:
        eigenvalues = counted
        if theta_deg == 0.0:
            notes.append(NOTE_COLLINEAR)
        if 0.0 < 1.0 - params.eta <= NEAR_ONE:
            notes.append(NOTE_PAIR)
    if theta_deg > THETA_GEOMETRIC_MAX:
        notes.append(NOTE_PROHIBITED)
    dominant = _dominant(counted, code)
    vector = _null_vector(matrix, dominant)
    nan = math.nan
    if dominant.imag == 0.0:
        vector = vector.real.copy()
        lam = dominant.real
        ratios = (lam, params.r / lam**2, params.r / lam) if lam > 0 else (nan, nan, nan)
    else:
        ratios = (nan, nan, nan)
    return LinearAnalysis(
        r=params.r, eta=params.eta, I=params.I, theta_deg=theta_deg, matrix=matrix, eigenvalues=eigenvalues,
        counted=counted, dominant=dominant, eigenvector=vector, collapse_possible=code == POSSIBLE, code=code,
        verdict=VERDICTS[code], reason=REASONS[code], velocity_ratio=ratios[0], time_ratio=ratios[1],
        distance_ratio=ratios[2], notes=tuple(notes),
    )


def eigenvalues_reference(params: CollisionParams, theta_deg, dps: int = 50):
    """All four eigenvalues in mpmath at ``dps`` digits (roots of eq. 9), sorted by modulus, largest first.

    ``theta_deg`` may be an mpmath number; the reference of the accuracy tests.
    """
    import mpmath

    with mpmath.workdps(dps):
        c = mpmath.cos(mpmath.radians(mpmath.mpf(theta_deg)))
        a3, a2, a1, a0 = characteristic_coefficients(mpmath.mpf(params.r), mpmath.mpf(params.eta),
                                                     mpmath.mpf(params.I), c)
        try:  # mpmath >= 1.4 wants ascending order; 1.3 has no ``asc`` and takes descending order
            roots = mpmath.polyroots([a0, a1, a2, a3, 1], maxsteps=200, extraprec=2 * dps, asc=True)
        except TypeError:
            roots = mpmath.polyroots([1, a3, a2, a1, a0], maxsteps=200, extraprec=2 * dps)
        return sorted(roots, key=lambda z: (-abs(z), -mpmath.re(z)))


#: "Near eta = 1" for showing the perturbative eigenvalues: first-order terms of size (1 - eta) with O((1-eta)^2)
#: corrections, so they are informative (a few % error or better) only for 1 - eta <= 0.1.
PERTURBATIVE_RANGE = 0.1


def analyse_points(rs, etas, inertias, thetas) -> list[LinearAnalysis]:
    """:func:`analyse` for every combination of the given values (r outermost, theta innermost), duplicates kept
    once, in order."""
    out, seen = [], set()
    for r in rs:
        for eta in etas:
            for inertia in inertias:
                for theta in thetas:
                    key = (float(r), float(eta), float(inertia), float(theta))
                    if key in seen:
                        continue
                    seen.add(key)
                    out.append(analyse(CollisionParams(key[0], key[1], key[2]), key[3]))
    return out


def analysis_record(a: LinearAnalysis, flat: bool = False) -> dict:
    """A plain dict of an analysis for CSV/JSON. ``flat``: one level (matrix m11..m44, eigenvalue k as
    lambda{k}_re/_im/_abs, eigenvector v1..v4) for a CSV row; otherwise nested lists and objects.

    Adds the perturbative eigenvalues near +-1 when ``0 < 1 - eta <= PERTURBATIVE_RANGE`` and the critical angle
    of corrected eq. (11) (NaN/None when I <= 1).
    """
    params = CollisionParams(a.r, a.eta, a.I)
    near_one = 0.0 < 1.0 - a.eta <= PERTURBATIVE_RANGE
    pert = perturbative_eigenvalues(params, a.theta_deg) if near_one else (math.nan, math.nan)
    crit = critical_angle(a.I)
    dom = a.dominant
    rec = {"r": a.r, "eta": a.eta, "I": a.I, "theta_deg": a.theta_deg, "verdict": a.verdict,
           "collapse_possible": a.collapse_possible, "reason": a.reason,
           "dominant_re": dom.real, "dominant_im": dom.imag, "dominant_abs": abs(dom),
           "lambda": a.velocity_ratio, "t_ratio": a.time_ratio, "d_ratio": a.distance_ratio}
    if flat:
        for k, z in enumerate(a.eigenvalues, 1):
            rec[f"lambda{k}_re"], rec[f"lambda{k}_im"] = float(z.real), float(z.imag)
            rec[f"lambda{k}_abs"] = float(abs(z))
        vec = a.eigenvector
        for k in range(4):
            rec[f"v{k + 1}_re"] = float(np.real(vec[k]))
            rec[f"v{k + 1}_im"] = float(np.imag(vec[k]))
        for i in range(4):
            for j in range(4):
                rec[f"m{i + 1}{j + 1}"] = float(a.matrix[i, j])
    else:
        rec["matrix"] = a.matrix.tolist()
        counted = list(a.counted)
        dropped = set()
        if a.eta == 1.0:  # the decoupled tangential modes: the eigenvalues at +1 and -1
            dropped = {int(np.argmin(np.abs(a.eigenvalues - 1.0))), int(np.argmin(np.abs(a.eigenvalues + 1.0)))}
        rec["eigenvalues"] = [{"re": float(z.real), "im": float(z.imag), "abs": float(abs(z)),
                               "real": bool(z.imag == 0.0), "counted": k not in dropped}
                              for k, z in enumerate(a.eigenvalues)]
        if a.eta == 1.0:  # the +-1 modes are not counted; k+- of eq. (10) are
            rec["k_plus_minus"] = [{"re": float(z.real), "im": float(z.imag), "abs": float(abs(z))} for z in counted]
        vec = a.eigenvector
        rec["eigenvector"] = (vec.tolist() if vec.dtype == float
                              else [{"re": float(z.real), "im": float(z.imag)} for z in vec])
    rec["perturbative_lambda_plus"], rec["perturbative_lambda_minus"] = pert
    rec["critical_angle_deg"] = math.nan if crit is None else crit
    rec["notes"] = "; ".join(a.notes)
    return rec
