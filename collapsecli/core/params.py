"""The collision model's parameters: restitution r, tangential restitution eta and the inertia coefficient I.

``I`` is the coefficient of the paper's eq. (3): the moment of inertia about the centre in units of m R^2.
The paper calls 1.5 the value "for a uniform disk", but its equations need the centre moment, which is 0.5 for a
uniform disk; its numbers (40.5 degrees, Fig. 3) come from 1.5 put into the centre-moment formulas. So the
default is the paper's 1.5 and the physical bodies are offered by name (DESIGN.md erratum 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.errors import ParameterError

#: Named values of the inertia coefficient I (moment about the centre / m R^2).
BODIES: dict[str, float] = {
    "paper": 1.5,  # the value the paper's figures use
    "disk": 0.5,  # uniform disk
    "sphere": 0.4,  # uniform sphere
    "ring": 1.0,  # thin ring (all mass on the rim)
}


def _check_finite(name: str, value) -> float:
    if isinstance(value, (bool, np.bool_)):  # True would pass as 1.0: a flag given where a number belongs
        raise ParameterError(name, value, "a real number (not True or False)")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "a real number") from None
    if not math.isfinite(x):
        raise ParameterError(name, value, "a finite real number")
    return x


def check_range(name: str, value, lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` as a finite float inside the interval, or raise :class:`ParameterError` naming it."""
    x = _check_finite(name, value)
    left = "" if lo is None else (f"{lo:g} < " if lo_open else f"{lo:g} <= ")
    right = "" if hi is None else (f" < {hi:g}" if hi_open else f" <= {hi:g}")
    allowed = f"{left}{name}{right}"
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ParameterError(name, value, allowed)
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise ParameterError(name, value, allowed)
    return x


def inertia_coefficient(value) -> float:
    """``I`` from a number (> 0) or a body name in :data:`BODIES` (``'disk'`` -> 0.5)."""
    if isinstance(value, str) and value.strip().lower() in BODIES:
        return BODIES[value.strip().lower()]
    try:
        x = float(value)
    except (TypeError, ValueError):
        names = ", ".join(f"{k} ({v:g})" for k, v in BODIES.items())
        raise ParameterError("I", value, f"a number > 0 or one of {names}") from None
    return check_range("I", x, 0.0, None, lo_open=True)


@dataclass(frozen=True)
class CollisionParams:
    """Parameters of the rough inelastic collision rule (paper eq. 1).

    r:   normal restitution, 0 <= r <= 1 (u_n' = -r u_n).
    eta: tangential restitution, -1 <= eta <= 1 (u_t' = eta u_t); 1 smooth, -1 perfectly rough. beta = -eta.
    I:   moment of inertia about the centre in units of m R^2 (> 0); default the paper's 1.5.
    """

    r: float
    eta: float
    I: float = 1.5  # noqa: E741 - the paper's symbol

    def __post_init__(self):
        object.__setattr__(self, "r", check_range("r", self.r, 0.0, 1.0))
        object.__setattr__(self, "eta", check_range("eta", self.eta, -1.0, 1.0))
        object.__setattr__(self, "I", inertia_coefficient(self.I))

    @property
    def rotating(self) -> bool:
        """False for smooth disks (eta = 1): spins decouple and no spin arithmetic is needed."""
        return self.eta != 1.0

    @property
    def conserves_energy(self) -> bool:
        """True for r = 1 with eta = +-1, the only elastic cases."""
        return self.r == 1.0 and abs(self.eta) == 1.0

    def coefficients(self, number=float):
        """``(a_n, a_t, b_w)`` of the rule in the arithmetic ``number`` (``float`` or ``mpmath.mpf``).

        a_n = (1 + r)/2, a_t = I (1 - eta) / (2 (I + 1)), b_w = (1 - eta) / (2 (I + 1)):
        the impulse on j is ``-a_n u_n n - a_t u_t t`` and both spins change by ``b_w u_t``.
        """
        r, eta, inertia = number(self.r), number(self.eta), number(self.I)
        one = number(1)
        a_n = (one + r) / 2
        a_t = inertia * (one - eta) / (2 * (inertia + one))
        b_w = (one - eta) / (2 * (inertia + one))
        return a_n, a_t, b_w
