"""Compiled linear three-body theory: eigenvalues of the recursion map and the collapse region in r (float64).

The characteristic polynomial (paper eq. 9) is ``lambda^4 + a3 lambda^3 + a2 lambda^2 + a1 lambda + a0`` with
coefficients linear in r at fixed (eta, cos theta, I); its roots are found as the eigenvalues of the companion
matrix by the Francis double-shift QR iteration (the algorithm of LAPACK's dhseqr / EISPACK hqr, written out for
the 4x4 upper Hessenberg companion matrix). Like LAPACK it decides real vs complex from the sign of a 2x2 block's
discriminant, so a root is real exactly when its imaginary part is 0.0.

The collapse criterion (codes as in :mod:`collapsecli.core.linear_recursion`, whose ``classify`` is the twin of
:func:`classify_roots`): dominant eigenvalue real, unique in modulus (relative tie band ``tie_rtol``), in (0, 1),
and ``lambda^3 > r``; at eta = 1 only the two roots ``k+-`` of ``lambda^2 - b lambda + r`` count (eq. 10).

:func:`region_intervals` scans r on a grid for many (eta, cos theta) points in parallel and refines every change of
the verdict "collapse possible" by bisection to a tolerance in r.
"""

import math

import numpy as np

from collapsecli.kernels.jit import kernel

POSSIBLE = 0
COMPLEX = 1
NEGATIVE = 2
TIE = 3
CUBE = 4
NOT_BELOW_ONE = 5
ZERO = 6
# Boundary kinds beyond the verdict codes: the ends of the domain and the double-root variant of COMPLEX.
DOMAIN_LO = 7  # r = 0
DOMAIN_HI = 8  # r = 1
DOUBLE_ROOT = 9  # the dominant real root merges with the next real root into a complex pair
NO_CONVERGENCE = 10  # the QR iteration did not converge (never seen; reported, not hidden)

MAX_QR_ITERATIONS = 60
# Root counts, offsets and flags are passed between kernels as np.int64(k) / np.bool_(b), not bare literals: numba
# compiles a callee once per literal value it is called with (measured: four functions of the region scan compiled
# twice, for 2 and 4 roots, offsets 0 and 2, and have_f False and bool), which lengthens the first run's compile.
#: Below this 1 - eta the float64 roots near +-1 cannot carry the pair's offsets (their round-off, ~1e-16, exceeds
#: eps * offset), so they need not lie within eps of +-1: Newton on the offsets then starts from their eps -> 0 limit
#: ``x0 = q(+-1) / (2 k(+-1))`` (eq. 9 divided by eps at lambda = +-1), within O(eps) relative of the root. Without
#: this the pair was given up and the plain moduli tied (the former xfails of tests/test_stability_linear.py).
UNRESOLVED_EPS = 1e-12
#: ... provided the two extreme real roots are within this of +1 and -1 (the pair is at +-1 - O(eps) there).
PAIR_WINDOW = 1e-8
#: Refine the tangential pair near +-1 by offsets for 0 < 1 - eta <= NEAR_ONE (beyond it the plain roots suffice:
#: float64 moduli resolve eps (nu - mu) when eps is not small).
NEAR_ONE = 0.25


@kernel
def companion_eigenvalues(a3, a2, a1, a0, h, wr, wi):
    """Roots of ``x^4 + a3 x^3 + a2 x^2 + a1 x + a0`` into ``wr``, ``wi`` (shape (4,)); ``h`` is a (4, 4) work array.

    Francis double-shift QR on the companion matrix (upper Hessenberg, first row ``-a3 -a2 -a1 -a0``). Returns 0,
    or 1 if an eigenvalue did not converge in :data:`MAX_QR_ITERATIONS` sweeps. Conjugate pairs come out with
    ``wi`` of opposite signs and exactly equal ``wr``; real roots have ``wi == 0.0``.
    """
    n = 4
    for i in range(n):
        for j in range(n):
            h[i, j] = 0.0
    h[0, 0] = -a3
    h[0, 1] = -a2
    h[0, 2] = -a1
    h[0, 3] = -a0
    h[1, 0] = 1.0
    h[2, 1] = 1.0
    h[3, 2] = 1.0
    norm = 0.0
    for i in range(n):
        for j in range(max(i - 1, 0), n):
            norm += abs(h[i, j])
    nn = n - 1
    shift = 0.0
    x = y = w = p = q = z = 0.0
    while nn >= 0:
        its = 0
        while True:
            # deflation: look for a negligible subdiagonal element
            low = nn
            while low >= 1:
                s = abs(h[low - 1, low - 1]) + abs(h[low, low])
                if s == 0.0:
                    s = norm
                if abs(h[low, low - 1]) + s == s:
                    h[low, low - 1] = 0.0
                    break
                low -= 1
            x = h[nn, nn]
            if low == nn:  # a 1x1 block: one real root
                wr[nn] = x + shift
                wi[nn] = 0.0
                nn -= 1
                break
            y = h[nn - 1, nn - 1]
            w = h[nn, nn - 1] * h[nn - 1, nn]
            if low == nn - 1:  # a 2x2 block: its discriminant decides real pair vs complex pair
                p = 0.5 * (y - x)
                q = p * p + w
                z = math.sqrt(abs(q))
                x += shift
                if q >= 0.0:
                    z = p + math.copysign(z, p)
                    wr[nn - 1] = x + z
                    wr[nn] = x + z
                    if z != 0.0:
                        wr[nn] = x - w / z
                    wi[nn - 1] = 0.0
                    wi[nn] = 0.0
                else:
                    wr[nn - 1] = x + p
                    wr[nn] = x + p
                    wi[nn - 1] = -z
                    wi[nn] = z
                nn -= 2
                break
            if its == MAX_QR_ITERATIONS:
                return 1
            if its == 10 or its == 20:  # exceptional shift against cycling
                shift += x
                for i in range(nn + 1):
                    h[i, i] -= x
                s = abs(h[nn, nn - 1]) + abs(h[nn - 1, nn - 2])
                x = 0.75 * s
                y = x
                w = -0.4375 * s * s
            its += 1
            # the double shift: first column of (H - s1)(H - s2), and where the bulge may start
            m = nn - 2
            while m >= low:
                z = h[m, m]
                rr = x - z
                s = y - z
                p = (rr * s - w) / h[m + 1, m] + h[m, m + 1]
                q = h[m + 1, m + 1] - z - rr - s
                rr = h[m + 2, m + 1]
                s = abs(p) + abs(q) + abs(rr)
                p /= s
                q /= s
                rr /= s
                if m == low:
                    break
                u = abs(h[m, m - 1]) * (abs(q) + abs(rr))
                v = abs(p) * (abs(h[m - 1, m - 1]) + abs(z) + abs(h[m + 1, m + 1]))
                if u + v == v:
                    break
                m -= 1
            for i in range(m + 2, nn + 1):
                h[i, i - 2] = 0.0
                if i != m + 2:
                    h[i, i - 3] = 0.0
            # chase the bulge with 3x3 Householder reflections
            k = m
            while k <= nn - 1:
                if k != m:
                    p = h[k, k - 1]
                    q = h[k + 1, k - 1]
                    rr = 0.0
                    if k != nn - 1:
                        rr = h[k + 2, k - 1]
                    x = abs(p) + abs(q) + abs(rr)
                    if x != 0.0:
                        p /= x
                        q /= x
                        rr /= x
                s = math.copysign(math.sqrt(p * p + q * q + rr * rr), p)
                if s != 0.0:
                    if k == m:
                        if low != m:
                            h[k, k - 1] = -h[k, k - 1]
                    else:
                        h[k, k - 1] = -s * x
                    p += s
                    x = p / s
                    y = q / s
                    z = rr / s
                    q /= p
                    rr /= p
                    for j in range(k, nn + 1):
                        p = h[k, j] + q * h[k + 1, j]
                        if k != nn - 1:
                            p += rr * h[k + 2, j]
                            h[k + 2, j] -= p * z
                        h[k + 1, j] -= p * y
                        h[k, j] -= p * x
                    top = nn if nn < k + 3 else k + 3
                    for i in range(low, top + 1):
                        p = x * h[i, k] + y * h[i, k + 1]
                        if k != nn - 1:
                            p += z * h[i, k + 2]
                            h[i, k + 2] -= p * rr
                        h[i, k + 1] -= p * q
                        h[i, k] -= p
                k += 1
    return 0


# -- roots as values ----------------------------------------------------------------------------------------------
# From here on the four roots travel as two 4-tuples ``(re, im)`` (real parts, imaginary parts; a real root has im
# exactly 0.0) and the quadratic factorization as ``f = (s1, p1, s2, p2)``, returned rather than written into work
# arrays: LLVM then keeps them in registers across the helpers. With arrays each helper was a real call that passed
# seven words per array (the scan ran ~2x slower) and numba typed every array access (a longer first compile).

#: Placeholder of an absent root (quadratic case, n = 2): never read, since every loop stops at n.
_NO_ROOT = 0.0


@kernel
def quadratic_roots(b, c):
    """Roots of ``x^2 - b x + c`` (the nonrotating k+- of eq. 10 for c = r) as ``(re, im)`` 4-tuples, the first
    two entries counted."""
    disc = 0.25 * b * b - c
    if disc >= 0.0:
        big = 0.5 * b + math.copysign(math.sqrt(disc), b)
        small = c / big if big != 0.0 else 0.0
        return (big, small, _NO_ROOT, _NO_ROOT), (0.0, 0.0, _NO_ROOT, _NO_ROOT)
    root = math.sqrt(-disc)
    return (0.5 * b, 0.5 * b, _NO_ROOT, _NO_ROOT), (root, -root, _NO_ROOT, _NO_ROOT)


#: Range of x^2 + y^2 in which sqrt(x^2 + y^2) is within 2 ulp of hypot(x, y) (no underflow or overflow of the
#: squares); outside it (never met by the roots of eq. 9, which are O(1) or exactly 0) hypot is taken.
_SQUARES_MIN = 2.0 ** -960
_SQUARES_MAX = 2.0 ** 960


@kernel
def _modulus(x, y):
    """|x + i y|: ``abs(x)`` for a real root; for a complex one ``sqrt(x^2 + y^2)``, within 2 ulp of hypot (the
    libm call was a seventh of the region scan's time), far inside the tie band TIE_RTOL (16 ulp) that decides
    every comparison of moduli; hypot when the squares would underflow or overflow."""
    if y == 0.0:
        return abs(x)
    squares = x * x + y * y
    if _SQUARES_MIN < squares < _SQUARES_MAX:
        return math.sqrt(squares)
    return math.hypot(x, y)


@kernel
def _moduli(re, im, n):
    """|root| of the first ``n`` roots (-1.0 for absent ones); a conjugate of the root before it reuses its modulus
    (hypot ignores signs, so it is the same number), which halves the hypot calls of complex roots."""
    m0 = _modulus(re[0], im[0])
    m1 = m0 if (re[1] == re[0] and im[1] == -im[0] and im[0] != 0.0) else _modulus(re[1], im[1])
    if n == 2:
        return (m0, m1, -1.0, -1.0)
    m2 = _modulus(re[2], im[2])
    m3 = m2 if (re[3] == re[2] and im[3] == -im[2] and im[2] != 0.0) else _modulus(re[3], im[3])
    return (m0, m1, m2, m3)


@kernel
def classify_roots(re, im, n, r, tie_rtol):
    """Verdict code of the collapse criterion for the first ``n`` roots ``re + i im`` (4-tuples); twin: core
    ``classify``. Returns ``(code, k)`` with ``k`` the index of the dominant root (the first of equal moduli)."""
    mods = _moduli(re, im, n)
    top = -1.0
    k = 0
    for j in range(n):
        if mods[j] > top:
            top = mods[j]
            k = j
    if top == 0.0:
        return ZERO, k
    if im[k] != 0.0:
        return COMPLEX, k
    for j in range(n):
        if j != k and mods[j] >= top * (1.0 - tie_rtol):
            if im[j] != 0.0:
                return COMPLEX, k
            return TIE, k
    lam = re[k]
    if lam < 0.0:
        return NEGATIVE, k
    if lam >= 1.0:
        return NOT_BELOW_ONE, k
    if lam * lam * lam <= r:
        return CUBE, k
    return POSSIBLE, k


#: Newton steps allowed when refining the tangential pair near +-1 (it starts within round-off of the root).
PAIR_NEWTON_STEPS = 8


@kernel
def _pair_offset(sign, eps, b, r, q3, q2, q1, q0, start):
    """Offset ``x`` of the root ``lambda = sign (1 - eps x)`` of eq. (9) near ``sign * 1``, by Newton on
    ``p(lambda) / eps = q(lambda) - x (2 - eps x) k(lambda)`` (``p = (lambda^2 - 1) k + eps q``, exact; the factor
    eps is divided out analytically, so x is found to relative round-off however small eps is).
    Returns ``(x, ok)``."""
    x = start
    step = 0.0
    for _ in range(PAIR_NEWTON_STEPS):
        lam = sign * (1.0 - eps * x)
        k = lam * lam - b * lam + r
        dk = 2.0 * lam - b
        q = ((q3 * lam + q2) * lam + q1) * lam + q0
        dq = (3.0 * q3 * lam + 2.0 * q2) * lam + q1
        f = q - x * (2.0 - eps * x) * k
        # d lambda / d x = -sign * eps
        df = -sign * eps * dq - (2.0 - 2.0 * eps * x) * k + x * (2.0 - eps * x) * sign * eps * dk
        if df == 0.0:
            return x, False
        step = f / df
        x -= step
        if abs(step) <= 4e-16 * abs(x):
            return x, True
    return x, abs(step) <= 1e-12 * abs(x)


@kernel
def tangential_pair(eta, cos_theta, inertia, r, re, im, near_one):
    """Refine the two real roots near +1 and -1 for ``0 < 1 - eta <= near_one``.

    Returns ``(ip, jm, mu, nu, ok, re)``: indices of the roots ``1 - eps mu`` and ``-1 + eps nu``, their offsets, and
    the real parts with those two roots refined; ``ok`` False (and ``re`` unchanged) when not applicable.
    """
    eps = 1.0 - eta
    if not (0.0 < eps <= near_one):
        return -1, -1, 0.0, 0.0, False, re
    ip = -1
    jm = -1
    for j in range(4):
        if im[j] == 0.0:
            if ip < 0 or re[j] > re[ip]:
                ip = j
            if jm < 0 or re[j] < re[jm]:
                jm = j
    if ip < 0 or ip == jm:
        return -1, -1, 0.0, 0.0, False, re
    kk = 2.0 * (inertia + 1.0)
    b = 0.5 * (1.0 + r) * cos_theta
    q3 = -(1.0 - inertia * cos_theta) / kk
    q2 = 1.0 + (1.0 + r) * (cos_theta - inertia) / (2.0 * kk)
    q1 = -b + r * (inertia * cos_theta - 1.0) / kk
    q0 = r
    if re[ip] > 1.0 - eps and re[jm] < -1.0 + eps:
        start_p = (1.0 - re[ip]) / eps
        start_m = (1.0 + re[jm]) / eps
    elif eps < UNRESOLVED_EPS and abs(re[ip] - 1.0) <= PAIR_WINDOW and abs(re[jm] + 1.0) <= PAIR_WINDOW:
        # the roots' round-off exceeds eps * offset: start from the offsets' eps -> 0 limit q(+-1) / (2 k(+-1))
        start_p = (q3 + q2 + q1 + q0) / (2.0 * (1.0 - b + r))
        start_m = (-q3 + q2 - q1 + q0) / (2.0 * (1.0 + b + r))
    else:
        return -1, -1, 0.0, 0.0, False, re
    mu, ok_p = _pair_offset(1.0, eps, b, r, q3, q2, q1, q0, start_p)
    nu, ok_m = _pair_offset(-1.0, eps, b, r, q3, q2, q1, q0, start_m)
    if not (ok_p and ok_m) or mu <= 0.0 or nu <= 0.0:
        return -1, -1, 0.0, 0.0, False, re
    plus = 1.0 - eps * mu
    minus = -(1.0 - eps * nu)
    refined = (plus if ip == 0 else (minus if jm == 0 else re[0]), plus if ip == 1 else (minus if jm == 1 else re[1]),
               plus if ip == 2 else (minus if jm == 2 else re[2]), plus if ip == 3 else (minus if jm == 3 else re[3]))
    return ip, jm, mu, nu, True, refined


@kernel
def classify_with_pair(re, im, n, r, tie_rtol, ip, jm, mu, nu, eps):
    """Verdict when the roots ``ip`` (``1 - eps mu``) and ``jm`` (``-1 + eps nu``) are known by their offsets:
    which of the two dominates, or whether they tie, is decided on ``mu`` vs ``nu`` (their moduli differ by
    ``eps (nu - mu)``, which float64 moduli near 1 cannot resolve for small eps). Twin: core ``classify_pair``.
    Returns ``(code, k)``."""
    top_other = -1.0
    j_other = -1
    for j in range(n):
        if j != ip and j != jm:
            mod = _modulus(re[j], im[j])
            if mod > top_other:
                top_other = mod
                j_other = j
    small = mu if mu < nu else nu
    winner = ip if mu < nu else jm
    pair_mod = 1.0 - eps * small
    if top_other > pair_mod * (1.0 + tie_rtol):
        return classify_roots(re, im, n, r, tie_rtol)  # the pair is not dominant: nothing to refine
    if top_other >= pair_mod * (1.0 - tie_rtol):
        return (COMPLEX if im[j_other] != 0.0 else TIE), winner
    if abs(nu - mu) <= tie_rtol * (mu if mu > nu else nu):
        return TIE, winner
    lam = re[winner]
    if lam < 0.0:
        return NEGATIVE, winner
    if lam * lam * lam <= r:
        return CUBE, winner
    return POSSIBLE, winner


@kernel
def quartic_coefficients(r, eta, cos_theta, inertia):
    """``(a3, a2, a1, a0)`` of eq. (9): the characteristic polynomial of the recursion map, linear in r."""
    kk = 2.0 * (inertia + 1.0)
    a3 = -((1.0 + r) / 2.0 * cos_theta + (1.0 - eta) * (1.0 - inertia * cos_theta) / kk)
    a2 = r - eta + (1.0 + r) * (1.0 - eta) * (cos_theta - inertia) / (2.0 * kk)
    a1 = eta * (1.0 + r) / 2.0 * cos_theta + r * (1.0 - eta) * (inertia * cos_theta - 1.0) / kk
    a0 = -eta * r
    return a3, a2, a1, a0


@kernel
def _classify_counted(re, im, r, eta, cos_theta, inertia, tie_rtol):
    """Verdict of the four roots of eq. (9), the tangential pair refined near +-1: ``(code, k, re)``, ``re`` with
    the refined pair."""
    ip, jm, mu, nu, ok, re = tangential_pair(eta, cos_theta, inertia, r, re, im, NEAR_ONE)
    if ok:
        code, k = classify_with_pair(re, im, np.int64(4), r, tie_rtol, ip, jm, mu, nu, 1.0 - eta)
    else:
        code, k = classify_roots(re, im, np.int64(4), r, tie_rtol)
    return code, k, re


@kernel
def counted_roots(r, eta, cos_theta, inertia, tie_rtol):
    """Verdict at one point by the companion QR with the roots that count: ``(code, n, k, re, im)``, ``n`` = 2 at
    eta = 1 (k+- of eq. 10) or 4 (eq. 9, the tangential pair refined), ``k`` the dominant root's index; code
    NO_CONVERGENCE (roots meaningless) if the QR failed."""
    if eta == 1.0:
        re, im = quadratic_roots(0.5 * (1.0 + r) * cos_theta, r)
        code, k = classify_roots(re, im, np.int64(2), r, tie_rtol)
        return code, 2, k, re, im
    a3, a2, a1, a0 = quartic_coefficients(r, eta, cos_theta, inertia)
    status, re, im = quartic_roots_qr(a3, a2, a1, a0)
    if status != 0:
        return NO_CONVERGENCE, 4, 0, re, im
    code, k, re = _classify_counted(re, im, r, eta, cos_theta, inertia, tie_rtol)
    return code, 4, k, re, im


@kernel
def point_code(r, eta, cos_theta, inertia, tie_rtol, wr, wi):
    """:func:`counted_roots` into arrays: fills ``wr``, ``wi`` (shape (4,)) with the counted roots (untouched if
    the QR failed) and returns ``(code, n_roots, k)``."""
    code, n, k, re, im = counted_roots(r, eta, cos_theta, inertia, tie_rtol)
    if code == NO_CONVERGENCE:
        return code, n, k
    for j in range(n):
        wr[j] = re[j]
        wi[j] = im[j]
    return code, n, k


#: Newton steps allowed for the quadratic factorization (it starts from the neighbouring r: 2-3 steps suffice).
FACTOR_NEWTON_STEPS = 6
#: Accept a factorization when its residual (coefficients rebuilt minus eq. 9's) is below this many ulp of
#: 1 + max|a_k|: then the roots are exact roots of a polynomial within round-off of eq. (9), as from the QR.
FACTOR_RESIDUAL_ULP = 4.0
#: Fall back to the QR when a root of one factor comes closer than this to a root of the other: the
#: factorization's Jacobian (the resultant of the factors) degenerates there and the pairing must change.
FACTOR_MIN_CROSS = 1e-3
_EPS = 2.220446049250313e-16


@kernel
def _factor_step(s1, p1, s2, p2, r1, r2, r3, r4):
    """The Newton step ``d`` of :func:`factor_newton`: ``J d = (r1, r2, r3, r4)`` with J the Jacobian of the
    residuals with respect to ``(s1, p1, s2, p2)``::

        [ -1    0   -1    0 ]
        [ s2    1   s1    1 ]
        [-p2  -s2  -p1  -s1 ]
        [  0   p2    0   p1 ]

    solved by hand: row 1 gives ``d_s1 = -r1 - d_s2``, row 2 then ``d_p1``, leaving 2x2 for ``(d_p2, d_s2)`` whose
    determinant is minus the resultant of the two factors (zero exactly when they share a root). Straight-line
    scalar code: a fifth of the time of a pivoted 4x4 elimination on work arrays, and far less to compile.
    Returns ``(d_s1, d_p1, d_s2, d_p2, ok)``; ``ok`` False for a zero determinant.
    """
    u = s1 - s2
    v = p2 - p1
    g2 = r2 + s2 * r1  # row 2 with d_s1 eliminated: d_p1 + d_p2 + u d_s2 = g2
    g3 = r3 - p2 * r1  # row 3 likewise: -s2 d_p1 - s1 d_p2 + v d_s2 = g3
    # d_p1 = g2 - d_p2 - u d_s2 into rows 4 and 3: [[-v, -p2 u], [-u, s2 u + v]] (d_p2, d_s2) = (b1, b2)
    b1 = r4 - p2 * g2
    b2 = g3 + s2 * g2
    c22 = s2 * u + v
    det = -v * c22 - p2 * u * u
    if det == 0.0:
        return 0.0, 0.0, 0.0, 0.0, False
    d_p2 = (b1 * c22 + p2 * u * b2) / det
    d_s2 = (-v * b2 + u * b1) / det
    return -r1 - d_s2, g2 - d_p2 - u * d_s2, d_s2, d_p2, True


@kernel
def factor_newton(a3, a2, a1, a0, f):
    """Refine ``f = (s1, p1, s2, p2)`` so that ``(x^2 - s1 x + p1)(x^2 - s2 x + p2)`` is the quartic, by Newton.

    A real quartic always factors into two real quadratics; from the factorization at a neighbouring r, Newton
    converges quadratically unless the factors share a root. Returns ``(converged, f)``, converged when the
    residual is at round-off (:data:`FACTOR_RESIDUAL_ULP`): whatever the rounding of the steps, the accepted
    factors then multiply out to eq. (9) within a few ulp (backward stable).
    """
    scale = 1.0 + max(max(abs(a3), abs(a2)), max(abs(a1), abs(a0)))
    s1, p1, s2, p2 = f
    for _ in range(FACTOR_NEWTON_STEPS + 1):
        r1 = -(s1 + s2) - a3
        r2 = p1 + p2 + s1 * s2 - a2
        r3 = -(s1 * p2 + s2 * p1) - a1
        r4 = p1 * p2 - a0
        res = max(max(abs(r1), abs(r2)), max(abs(r3), abs(r4)))
        if res <= FACTOR_RESIDUAL_ULP * _EPS * scale:
            return True, (s1, p1, s2, p2)
        d_s1, d_p1, d_s2, d_p2, ok = _factor_step(s1, p1, s2, p2, r1, r2, r3, r4)
        if not ok:
            break
        s1 -= d_s1
        p1 -= d_p1
        s2 -= d_s2
        p2 -= d_p2
    return False, (s1, p1, s2, p2)


@kernel
def _sorted_down(x0, x1, x2, x3):
    """Four numbers in decreasing order (a sorting network of five compare-exchanges)."""
    if x1 > x0:
        x0, x1 = x1, x0
    if x3 > x2:
        x2, x3 = x3, x2
    if x2 > x0:
        x0, x2 = x2, x0
    if x3 > x1:
        x1, x3 = x3, x1
    if x2 > x1:
        x1, x2 = x2, x1
    return x0, x1, x2, x3


@kernel
def _factors_from_roots(re, im):
    """Pair the roots into two real quadratic factors ``(s1, p1, s2, p2)``: conjugates together; real roots so
    that the two factors' roots are as far apart as possible (the factorization is then best conditioned)."""
    n_complex = 0
    for j in range(4):
        if im[j] != 0.0:
            n_complex += 1
    if n_complex == 4:
        # two conjugate pairs: root 0 with its partner, the other two together
        b = 1
        for j in range(1, 4):
            if re[j] == re[0] and im[j] == -im[0]:
                b = j
        c = 2 if b == 1 else 1
        d = 6 - b - c  # the remaining index of 1, 2, 3
        a = 0
    elif n_complex == 2:
        a = -1
        b = -1
        c = -1
        d = -1
        for j in range(4):
            if im[j] != 0.0:
                if a < 0:
                    a = j
                else:
                    b = j
            else:
                if c < 0:
                    c = j
                else:
                    d = j
    else:
        # four real roots x0 >= x1 >= x2 >= x3: adjacent {x0, x1}, {x2, x3} or nested {x0, x3}, {x1, x2}
        x0, x1, x2, x3 = _sorted_down(re[0], re[1], re[2], re[3])
        if x1 - x2 >= min(x0 - x1, x2 - x3):
            return x0 + x1, x0 * x1, x2 + x3, x2 * x3
        return x0 + x3, x0 * x3, x1 + x2, x1 * x2
    return (re[a] + re[b], re[a] * re[b] - im[a] * im[b], re[c] + re[d], re[c] * re[d] - im[c] * im[d])


@kernel
def _factor_roots(s, p):
    """Roots of ``x^2 - s x + p``: ``(re1, im1, re2, im2)``, real iff the discriminant is >= 0."""
    disc = 0.25 * s * s - p
    if disc >= 0.0:
        big = 0.5 * s + math.copysign(math.sqrt(disc), s)
        return big, 0.0, (p / big if big != 0.0 else 0.0), 0.0
    root = math.sqrt(-disc)
    return 0.5 * s, root, 0.5 * s, -root


#: Relative margin around FACTOR_MIN_CROSS**2 within which the squared distance (a few ulp off the true one)
#: cannot decide the comparison and the distance is taken with hypot, as the QR-fallback rule is stated.
_CROSS_MARGIN = 1e-12


@kernel
def _factors_apart(re, im):
    """True when every root of factor 1 (entries 0, 1) is at least :data:`FACTOR_MIN_CROSS` from every root of
    factor 2 (entries 2, 3): ``hypot(dx, dy) >= FACTOR_MIN_CROSS``, decided on ``dx^2 + dy^2`` unless that is
    within :data:`_CROSS_MARGIN` of the threshold (hypot then); the same verdict at a third of the cost."""
    near = FACTOR_MIN_CROSS * FACTOR_MIN_CROSS
    for i in range(2):
        for j in range(2, 4):
            dx = re[i] - re[j]
            dy = im[i] - im[j]
            d2 = dx * dx + dy * dy
            if d2 >= near * (1.0 + _CROSS_MARGIN):
                continue
            if d2 < near * (1.0 - _CROSS_MARGIN) or math.hypot(dx, dy) < FACTOR_MIN_CROSS:
                return False
    return True


@kernel
def quartic_roots_qr(a3, a2, a1, a0):
    """:func:`companion_eigenvalues` with work arrays of its own: ``(status, re, im)``. The arrays are made here,
    on the rare QR path, so that the scan's hot helpers take and return only numbers: every array passed to a
    compiled call costs two atomic reference-count updates, which took a fifth of the scan's time."""
    h = np.empty((4, 4))
    wr = np.empty(4)
    wi = np.empty(4)
    status = companion_eigenvalues(a3, a2, a1, a0, h, wr, wi)
    return status, (wr[0], wr[1], wr[2], wr[3]), (wi[0], wi[1], wi[2], wi[3])


@kernel
def quartic_roots_warm(a3, a2, a1, a0, f, have_f):
    """Roots of the quartic, warm-started from the factorization ``f = (s1, p1, s2, p2)`` of a neighbouring quartic.

    Newton on the factorization (:func:`factor_newton`) when ``have_f`` and the factors stay apart; otherwise
    the companion QR (:func:`quartic_roots_qr`), whose roots then seed ``f``. Returns
    ``(status, re, im, f, have_f, newton)``: status 0, or 1 if the QR failed (the roots are then meaningless);
    ``newton`` True when the roots came from Newton (``f`` then continues the pairing of the start).
    """
    if have_f:
        converged, g = factor_newton(a3, a2, a1, a0, f)
        if converged:
            x1, y1, x2, y2 = _factor_roots(g[0], g[1])
            x3, y3, x4, y4 = _factor_roots(g[2], g[3])
            re = (x1, x2, x3, x4)
            im = (y1, y2, y3, y4)
            if _factors_apart(re, im):
                return 0, re, im, g, True, True
    status, re, im = quartic_roots_qr(a3, a2, a1, a0)
    if status != 0:
        return 1, re, im, f, False, False
    return 0, re, im, _factors_from_roots(re, im), True, False


@kernel
def point_code_warm(r, eta, cos_theta, inertia, tie_rtol, f, have_f):
    """:func:`point_code`'s verdict with the quartic solved by :func:`quartic_roots_warm`; returns
    ``(code, f, have_f, newton)``: ``f`` the factorization to warm-start the next r from (valid if ``have_f``),
    ``newton`` as in :func:`quartic_roots_warm` (False at eta = 1, where no quartic is solved)."""
    if eta == 1.0:
        re, im = quadratic_roots(0.5 * (1.0 + r) * cos_theta, r)
        code, _ = classify_roots(re, im, np.int64(2), r, tie_rtol)
        return code, f, have_f, False
    a3, a2, a1, a0 = quartic_coefficients(r, eta, cos_theta, inertia)
    status, re, im, f, have_f, newton = quartic_roots_warm(a3, a2, a1, a0, f, have_f)
    if status != 0:
        return NO_CONVERGENCE, f, False, False
    code, _, _ = _classify_counted(re, im, r, eta, cos_theta, inertia, tie_rtol)
    return code, f, have_f, newton


@kernel
def _boundary_kind(r_possible, eta, cos_theta, inertia, tie_rtol, outside_code):
    """What ends the collapse set at a refined boundary: the verdict just outside, with COMPLEX split into a
    complex pair overtaking (the runner-up root inside is complex) and a double root (it is real), from the roots
    at ``r_possible`` by the companion QR (:func:`counted_roots`)."""
    if outside_code != COMPLEX:
        return outside_code
    code, n, k, re, im = counted_roots(r_possible, eta, cos_theta, inertia, tie_rtol)
    if code == NO_CONVERGENCE:
        return NO_CONVERGENCE
    second = -1.0
    j2 = -1
    for j in range(n):
        if j != k:
            mod = _modulus(re[j], im[j])
            if mod > second:
                second = mod
                j2 = j
    if j2 >= 0 and im[j2] == 0.0:
        return DOUBLE_ROOT
    return COMPLEX


@kernel
def region_intervals(eta, cos_theta, inertia, r_scan, tol, tie_rtol, lo, hi, lo_kind, hi_kind, count):
    """Every interval of r in [r_scan[0], r_scan[-1]] where collapse is possible, for each point p.

    eta, cos_theta: (P,) float64; r_scan: (K,) increasing scan grid (first 0, last 1 for the full domain).
    Outputs (filled in place): lo, hi (P, M) interval ends refined by bisection to ``tol`` (midpoint of the final
    bracket, so the error is <= tol/2); lo_kind, hi_kind (P, M) int64 boundary kinds (verdict code outside, or
    DOMAIN_LO/DOMAIN_HI, DOUBLE_ROOT); count (P,) number of intervals (may exceed M: only M are stored).
    Intervals narrower than the scan step can be missed where both ends of a scan cell fail the criterion.

    Serial and without the GIL (``nogil``): the caller runs disjoint slices of the points in parallel threads
    (:func:`collapsecli.core.region.collapse_region`). A ``parallel=True`` loop did the same but its compile took
    as long as that of all the other kernels of the scan together, paid by the first run of ``collapse region``.
    """
    n_points = eta.shape[0]
    n_scan = r_scan.shape[0]
    n_max = lo.shape[1]
    for p in range(n_points):
        f = (0.0, 0.0, 0.0, 0.0)
        have_f = np.bool_(False)
        e = eta[p]
        c = cos_theta[p]
        n_found = 0
        prev_code, f, have_f, newton = point_code_warm(r_scan[0], e, c, inertia, tie_rtol, f, have_f)
        f_back = f
        back_ok = False
        inside = prev_code == POSSIBLE
        start = r_scan[0]
        start_kind = DOMAIN_LO
        for j in range(1, n_scan):
            # Newton's start: the factorization at the previous scan value, extrapolated linearly through the one
            # before when both are on the same pairing (the later one refined by Newton from the earlier): its error
            # is then O(dr^2) instead of O(dr), which saves one Newton step of three
            start_f = f
            if back_ok and newton:
                w = (r_scan[j] - r_scan[j - 1]) / (r_scan[j - 1] - r_scan[j - 2])
                start_f = (f[0] + w * (f[0] - f_back[0]), f[1] + w * (f[1] - f_back[1]),
                           f[2] + w * (f[2] - f_back[2]), f[3] + w * (f[3] - f_back[3]))
            f_back = f
            back_ok = have_f
            code, f, have_f, newton = point_code_warm(r_scan[j], e, c, inertia, tie_rtol, start_f, have_f)
            now_inside = code == POSSIBLE
            if now_inside != inside:
                # bisection on the verdict "collapse possible" inside [r_scan[j-1], r_scan[j]]
                a = r_scan[j - 1]
                b = r_scan[j]
                code_a = prev_code
                code_b = code
                f_b = f  # the bisection's own warm start; the scan goes on from its own values
                have_b = have_f
                while b - a > tol:
                    mid = 0.5 * (a + b)
                    if mid <= a or mid >= b:
                        break
                    mc, f_b, have_b, _ = point_code_warm(mid, e, c, inertia, tie_rtol, f_b, have_b)
                    if (mc == POSSIBLE) == inside:
                        a = mid
                        code_a = mc
                    else:
                        b = mid
                        code_b = mc
                outside_code = code_b if inside else code_a
                if outside_code == TIE:
                    # at a modulus tie the bisection ends inside the round-off band of the crossing; the scan
                    # point outside tells which root takes over (TIE only if the tie persists, e.g. theta = 180)
                    outside_code = code if inside else prev_code
                edge = 0.5 * (a + b)
                if now_inside:  # an interval starts; the possible side is b
                    start = edge
                    start_kind = _boundary_kind(b, e, c, inertia, tie_rtol, outside_code)
                else:  # an interval ends; the possible side is a
                    if n_found < n_max:
                        lo[p, n_found] = start
                        hi[p, n_found] = edge
                        lo_kind[p, n_found] = start_kind
                        hi_kind[p, n_found] = _boundary_kind(a, e, c, inertia, tie_rtol, outside_code)
                    n_found += 1
                inside = now_inside
            prev_code = code
        if inside:
            if n_found < n_max:
                lo[p, n_found] = start
                hi[p, n_found] = r_scan[n_scan - 1]
                lo_kind[p, n_found] = start_kind
                hi_kind[p, n_found] = DOMAIN_HI
            n_found += 1
        count[p] = n_found
