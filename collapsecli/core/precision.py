"""Choosing the arithmetic of an event-driven run from the depth it must reach (DESIGN.md section 4).

float64 positions of order 1 resolve gaps down to ~2e-14 (the kernels' resolution floor, ``GAP_FLOOR_ULPS``
ulps of the coordinate scale); the default separation threshold 1e-12 sits ~2 decades above it. With ``D``
significant decimal digits the same floor lies near ``10^(2 - D)``, so a threshold ``g`` needs
``D >= -log10(g) + HEADROOM_DIGITS`` digits to keep the same margin. Conversely, at ``D`` digits the threshold
that keeps the float64 margin is ``10^-(D - FLOAT64_DIGITS + 12)``, i.e. it scales down by one decade per digit.

``digits = None`` everywhere means float64 (the numba kernel); ``'dd'`` double-double (the compiled kernel
:mod:`collapsecli.kernels.three_body_dd`); an integer means mpmath at that many decimal digits.

The precision ladder (issue 13, DESIGN.md section 1): float64 -> double-double -> mpmath. Each compiled rung has
a resolution floor, ``GAP_FLOOR_ULPS * eps * S`` for coordinates of scale S ~ TYPICAL_SCALE = 3 (the kernels stop
``precision_lost`` below it): float64 32 * 2^-52 * 3 = 2.1e-14, double-double 64 * 2^-104 * 3 = 9.5e-30. A rung
*resolves* a threshold g when g >= RUNG_MARGIN * floor (at the floor a gap carries ~5% error, RUNG_MARGIN = 4
above it ~1%), rounded up to a power of ten: float64 down to FLOAT64_GAP_LIMIT = 1e-13, double-double down to
DD_GAP_LIMIT = 1e-28, mpmath below (digits from :func:`digits_for_threshold`). The verification climb has one more
compiled rung, triple-double (floor 256 * 2^-156 * 3 = 8.4e-45, TD_GAP_LIMIT = 1e-43).
"""

from __future__ import annotations

import math
import threading

from collapsecli.core.errors import ParameterError
from collapsecli.kernels.double_double import DD_EPS
from collapsecli.kernels.three_body import GAP_FLOOR_ULPS
from collapsecli.kernels.three_body_dd import GAP_FLOOR_ULPS as DD_GAP_FLOOR_ULPS
from collapsecli.kernels.three_body_td import GAP_FLOOR_ULPS as TD_GAP_FLOOR_ULPS
from collapsecli.kernels.triple_double import TD_EPS

#: mpmath's working precision (``mpmath.mp.dps``, set by ``workdps``) is one global of the process: code that may
#: run in several threads at once (the verification of Monte Carlo chunks on local worker threads) holds this lock
#: around every use of mpmath, so that no thread changes the digits under another.
MPMATH_LOCK = threading.RLock()

#: Decimal digits equivalent to float64 (53 bits): 53 log10(2) = 15.95.
FLOAT64_DIGITS = 53 * math.log10(2.0)
#: Default separation threshold of a float64 run (McNamara & Young's criterion; DESIGN.md section 2).
FLOAT64_THRESHOLD = 1e-12
#: Digits of headroom between a threshold and the arithmetic's round-off: float64 has 15.95 digits and its
#: default threshold is 1e-12, i.e. ~4 digits (2 for the resolution floor ~100 ulp, 2 more of margin above it).
HEADROOM_DIGITS = FLOAT64_DIGITS - 12.0
#: Range of ``--digits`` (mpmath). Below 16 digits float64 is both faster and as deep; above 300 the recorded
#: sequence (stored in float64) would underflow at the threshold (~1e-296).
MIN_DIGITS = 16
MAX_DIGITS = 300
#: ``--digits`` / ``RunSettings.digits`` value of the double-double rung.
DD = "dd"
#: Name of the triple-double rung (compiled, ~47 digits; used by the verification climb, not by ``--digits``).
TD = "td"
#: Coordinate scale assumed for the floor estimate: S = 2 + |x| ~ 3 in the centre-of-mass frame of three disks.
TYPICAL_SCALE = 3.0
#: Factor between a rung's resolution floor and the smallest threshold it is trusted with (~1% gap error there).
RUNG_MARGIN = 4.0
#: Resolution floors of the compiled rungs at TYPICAL_SCALE (the kernels' GAP_FLOOR_ULPS ulps of S).
FLOAT64_FLOOR = GAP_FLOOR_ULPS * 2.0 ** -52 * TYPICAL_SCALE
DD_FLOOR = DD_GAP_FLOOR_ULPS * DD_EPS * TYPICAL_SCALE
TD_FLOOR = TD_GAP_FLOOR_ULPS * TD_EPS * TYPICAL_SCALE


def _rung_limit(floor: float) -> float:
    """Smallest threshold a rung resolves: RUNG_MARGIN * floor rounded up to a power of ten."""
    return 10.0 ** math.ceil(math.log10(RUNG_MARGIN * floor))


#: Smallest --gap float64 resolves (1e-13) and double-double resolves (1e-28); ``auto`` picks by these.
FLOAT64_GAP_LIMIT = _rung_limit(FLOAT64_FLOOR)
DD_GAP_LIMIT = _rung_limit(DD_FLOOR)
#: Smallest gap triple-double resolves (1e-43): the verification climbs to thresholds >= this run compiled.
TD_GAP_LIMIT = _rung_limit(TD_FLOOR)
#: Default separation threshold of a double-double run: the deepest it resolves.
DD_THRESHOLD = DD_GAP_LIMIT
_DIGITS_CHOICES = f"'float64', 'dd', 'auto' or an integer {MIN_DIGITS}..{MAX_DIGITS}"


def check_digits(digits) -> int | None:
    """``None`` (float64), ``'dd'`` or an int in [MIN_DIGITS, MAX_DIGITS]; raises :class:`ParameterError`
    ``--digits``."""
    if digits is None:
        return None
    if isinstance(digits, str) and digits.strip().lower() == DD:
        return DD
    try:
        value = int(digits)
    except (TypeError, ValueError):
        raise ParameterError("digits", digits, _DIGITS_CHOICES) from None
    if value != digits and not isinstance(digits, str):
        raise ParameterError("digits", digits, f"an integer {MIN_DIGITS}..{MAX_DIGITS}")
    if not MIN_DIGITS <= value <= MAX_DIGITS:
        raise ParameterError("digits", digits, _DIGITS_CHOICES)
    return value


def scaled_threshold(digits: int | None) -> float:
    """Separation threshold that keeps float64's margin above round-off at ``digits`` (1e-12 for float64).

    ``10^-(D - HEADROOM_DIGITS)`` for D digits: 50 digits -> ~1e-46, 100 digits -> ~1e-96.
    """
    if digits is None:
        return FLOAT64_THRESHOLD
    if check_digits(digits) == DD:
        return DD_THRESHOLD
    return 10.0 ** -(math.floor(check_digits(digits) - HEADROOM_DIGITS))


def digits_for_threshold(gap_threshold: float) -> int | None:
    """The cheapest arithmetic whose round-off stays HEADROOM_DIGITS below the threshold ``gap_threshold``.

    float64 (``None``) for thresholds >= 1e-12; otherwise ``ceil(-log10(gap_threshold) + HEADROOM_DIGITS)`` digits,
    at least MIN_DIGITS. Raises :class:`ParameterError` (``--gap``) beyond MAX_DIGITS or for a threshold <= 0.
    """
    if not (isinstance(gap_threshold, (int, float)) and math.isfinite(gap_threshold) and gap_threshold > 0):
        raise ParameterError("gap", gap_threshold, "a positive number (a gap in units of the disk radius)")
    if gap_threshold >= FLOAT64_THRESHOLD:
        return None
    digits = max(MIN_DIGITS, math.ceil(-math.log10(gap_threshold) + HEADROOM_DIGITS))
    if digits > MAX_DIGITS:
        raise ParameterError("gap", gap_threshold,
                             f">= {10.0 ** -(MAX_DIGITS - HEADROOM_DIGITS):.0e} (at most {MAX_DIGITS} digits)")
    return digits


def resolve_precision(digits: str | int | None, gap_threshold: float | None) -> tuple[int | None, float]:
    """``(digits, gap_threshold)`` from the user's ``--digits`` and ``--gap`` (alias ``--threshold``) choices.

    ``digits``: ``None``/``'float64'`` (float64), ``'auto'`` (from the threshold; float64 if none is given) or an
    integer. ``gap_threshold``: ``None`` means the default for the chosen arithmetic (:func:`scaled_threshold`).
    """
    text = str(digits).strip().lower() if digits is not None else "float64"
    if text in ("float64", "double", "none"):
        chosen = None
    elif text == DD:
        chosen = DD
    elif text == "auto":
        chosen = None if gap_threshold is None else digits_for_threshold(gap_threshold)
    else:
        chosen = check_digits(text)
    if gap_threshold is None:
        gap_threshold = scaled_threshold(chosen)
    elif not (math.isfinite(gap_threshold) and gap_threshold >= 0):
        raise ParameterError("gap", gap_threshold, "a gap >= 0 (0 disables the separation criterion)")
    return chosen, float(gap_threshold)


def arithmetic_name(digits: int | str | None) -> str:
    """Human name of the arithmetic: ``'float64'``, ``'double-double'`` or ``'mpmath 50 digits'``."""
    if digits is None:
        return "float64"
    if digits == TD:
        return "triple-double"
    return "double-double" if digits == DD else f"mpmath {digits} digits"


def rung_name(digits: int | str | None) -> str:
    """Short name of a ladder rung (summary key ``rungs``): ``'float64'``, ``'dd'`` or ``'mpmath50'``."""
    if digits is None:
        return "float64"
    return digits if digits in (DD, TD) else f"mpmath{digits}"


def rung_for_threshold(gap_threshold: float) -> int | str | None:
    """The cheapest rung that resolves ``gap_threshold`` (``--digits auto``): float64 (None) down to
    FLOAT64_GAP_LIMIT, ``'dd'`` down to DD_GAP_LIMIT, else mpmath digits (:func:`digits_for_threshold`)."""
    if not (isinstance(gap_threshold, (int, float)) and math.isfinite(gap_threshold) and gap_threshold > 0):
        raise ParameterError("gap", gap_threshold, "a positive number with --digits auto (a gap in units of R)")
    if gap_threshold >= FLOAT64_GAP_LIMIT:
        return None
    if gap_threshold >= DD_GAP_LIMIT:
        return DD
    return max(MIN_DIGITS, digits_for_threshold(gap_threshold))


def next_rung(digits: int | str | None, gap_threshold: float) -> int | str | None | bool:
    """The rung one up from ``digits`` for a run to ``gap_threshold``, or False at the top (mpmath, or a
    threshold of 0 past double-double: no finite depth to size the digits by)."""
    if digits is None:
        return DD
    if digits == DD and gap_threshold > 0:
        return max(MIN_DIGITS, digits_for_threshold(min(gap_threshold, DD_GAP_LIMIT / 10)))
    return False


def resolve_ladder(digits: str | int | None, gap_threshold: float | None) -> tuple[int | str | None, float, bool]:
    """``(digits, gap_threshold, climb)`` for ``collapse three-body``'s ``--digits`` and ``--gap``.

    ``digits``: ``'float64'``, ``'dd'``, ``'auto'`` (case-insensitive) or an integer N (mpmath). ``auto`` picks
    :func:`rung_for_threshold` (float64 when no --gap is given) and sets ``climb``: the run re-runs one rung up if
    it loses precision. ``'dd'`` with a --gap in (0, DD_GAP_LIMIT) is refused (:class:`ParameterError` ``--gap``).
    """
    text = str(digits).strip().lower() if digits is not None else "float64"
    if text != "auto":
        chosen, threshold = resolve_precision(digits, gap_threshold)
        if chosen == DD and 0 < threshold < DD_GAP_LIMIT:
            raise ParameterError("gap", gap_threshold, f">= {DD_GAP_LIMIT:g} or 0 with --digits dd (double-double "
                                 f"resolves gaps down to ~{DD_GAP_LIMIT:g}; use --digits auto or N)")
        return chosen, threshold, False
    if gap_threshold is None:
        return None, FLOAT64_THRESHOLD, True
    return rung_for_threshold(gap_threshold), float(gap_threshold), True


def resolution_floor(digits: int | None) -> float:
    """Smallest gap the arithmetic resolves (~5% relative error) for coordinates of order 1: ~2e-14 in float64.

    ``GAP_FLOOR_ULPS * eps * TYPICAL_SCALE`` with eps = 2^-52 (float64) or 2^(1 - prec) at ``digits`` digits.
    The engines check the actual floor with the actual coordinates; this is the estimate for warnings.
    """
    if digits is None:
        bits = 53
    elif check_digits(digits) == DD:
        return DD_FLOOR
    else:
        from mpmath.libmp import dps_to_prec  # here, not at the top: every command imports this module

        bits = dps_to_prec(check_digits(digits))
    return GAP_FLOOR_ULPS * 2.0 ** (1 - bits) * TYPICAL_SCALE
