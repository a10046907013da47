"""The collapse tail of a three-body run against the linear theory (paper Fig. 2): the per-collision ratios of
|V^c|, |u x n|, t_i and d_i on the final alternating run, fitted and set beside lambda, lambda, r/lambda^2, r/lambda.

Split out of :mod:`collapsecli.core.three_body` (which re-exports every name here); input is the engines' (n, NCOL)
float64 record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.linear_recursion import LinearAnalysis, analyse
from collapsecli.core.params import CollisionParams
from collapsecli.kernels.three_body import COL_CENTRAL, COL_DT, COL_PAIR, COL_SPECTATOR_GAP, COL_THETA, COL_UT, COL_VN

#: Fewest collisions the ratio fit accepts (two periods of the alternation).
MIN_FIT_POINTS = 4
#: Unit round-off of float64 (2^-53), the default arithmetic of :func:`fit_tail`.
FLOAT64_UNIT = 2.0 ** -53


def fig2_series(sequence: np.ndarray) -> dict:
    """The four Fig. 2 quantities of a (n, NCOL) record, by name: ``|V^c|``, ``|u x n|``, ``t_i``, ``d_i``."""
    return {"|V^c|": np.abs(sequence[:, COL_VN]), "|u x n|": np.abs(sequence[:, COL_UT]), "t_i": sequence[:, COL_DT],
            "d_i": sequence[:, COL_SPECTATOR_GAP]}


@dataclass(frozen=True)
class TailFit:
    """Measured per-collision ratios on the collapse tail next to the linear theory (Fig. 2).

    Ratios are ``exp(slope)`` of least-squares lines through ``log|q_i|`` against ``i`` over ``first..last``
    (the second half of the final run of collisions alternating around one central disk), for ``q`` = |V^c|,
    |u x n| (``|u_t|``), t_i (``dt``) and d_i (spectator gap). ``theory`` is the linear analysis at the collapse's
    angle ``theta_deg`` (the central disk's angle averaged over the fitted collisions); its ratios are lambda,
    lambda (|u x n| decays like V; no theory value at eta = 1, see :attr:`tangential_theory`), r/lambda^2 and
    r/lambda.
    """

    first: int
    last: int
    central: int
    theta_deg: float
    V_ratio: float
    ut_ratio: float
    dt_ratio: float
    gap_ratio: float
    theory: LinearAnalysis
    #: Bound on each ratio's relative error from the arithmetic (:func:`ratio_resolution`), by quantity name.
    resolution: dict = None

    @staticmethod
    def series(sequence: np.ndarray) -> dict:
        """The named quantities of a record the fit compares (:func:`fig2_series`; the 3D fit adds |W_c|)."""
        return fig2_series(sequence)

    @property
    def n_points(self) -> int:
        return self.last - self.first + 1

    def rows(self) -> list[tuple[str, float, float]]:
        """``(quantity, measured, theory)`` for the four Fig. 2 quantities."""
        th = self.theory
        return [("|V^c|", self.V_ratio, th.velocity_ratio), ("|u x n|", self.ut_ratio, self.tangential_theory),
                ("t_i", self.dt_ratio, th.time_ratio), ("d_i", self.gap_ratio, th.distance_ratio)]

    @property
    def tangential_theory(self) -> float:
        """Theory of the |u x n| ratio: lambda; NaN at eta = 1, where the tangential relative velocity of smooth disks
        lives in the decoupled modes +-1 (excited by any departure from the flat mode, it stops decaying)."""
        return math.nan if self.theory.eta == 1.0 else self.theory.velocity_ratio

    def theory_lines(self, sequence: np.ndarray) -> dict:
        """Theory slopes placed through the fitted tail: ``{quantity: (ratio, amplitude)}`` such that the theory
        line is ``amplitude * ratio**i`` (``amplitude`` = geometric-mean fit with the slope fixed to the theory's).
        Quantities as in :meth:`rows`; absent where the theory has no value.
        """
        index = np.arange(self.first, self.last + 1, dtype=float)
        data = self.series(sequence[self.first:self.last + 1])
        lines = {}
        for name, _, ratio in self.rows():
            q = data[name]
            good = np.isfinite(q) & (q > 0)
            if not (math.isfinite(ratio) and ratio > 0 and good.any()):
                continue
            log_amplitude = float(np.mean(np.log(q[good]) - index[good] * math.log(ratio)))
            lines[name] = (ratio, math.exp(log_amplitude))
        return lines

    def summary(self) -> dict:
        """The fit in a few numbers (the ``fit`` entry of the run's summary)."""
        return {"first_collision": self.first, "last_collision": self.last, "central_disk": self.central,
                "theta_deg": self.theta_deg, "theory_verdict": self.theory.verdict, "lambda": self.theory.lam,
                "ratios": [{"quantity": q, "measured": m, "theory": t,
                            "deviation": (m - t) if math.isfinite(t) else math.nan,
                            "resolution": self.resolved(q)} for q, m, t in self.rows()]}

    def resolved(self, name: str) -> float:
        """Absolute resolution of the fitted ratio ``name`` (NaN if unknown)."""
        ratio = dict((q, m) for q, m, _ in self.rows())[name]
        return ratio * (self.resolution or {}).get(name, math.nan)

    def max_deviation(self) -> float:
        """Largest |measured - theory| of the ratios that have a theory value."""
        return max(abs(m - t) for _, m, t in self.rows() if math.isfinite(t))



def alternating_tail(sequence: np.ndarray) -> tuple[int, int, int]:
    """``(start, stop, central)``: the final run of collisions that alternate between the two pairs sharing one
    central disk (rows ``start..stop-1``); ``(n, n, -1)`` if the sequence is empty.
    """
    n = sequence.shape[0]
    if n == 0:
        return 0, 0, -1
    pair = sequence[:, COL_PAIR].astype(int)
    central = int(sequence[-1, COL_CENTRAL])
    start = n - 1
    while start > 0:
        a, b = pair[start - 1], pair[start]
        if a == b or a == central or int(sequence[start - 1, COL_CENTRAL]) != central:
            break
        start -= 1
    if pair[-1] == central:
        return n, n, -1
    return start, n, central


def _ratio(values: np.ndarray) -> float:
    index = np.arange(values.size, dtype=float)
    good = np.isfinite(values) & (values > 0)
    if good.sum() < 2:
        return math.nan
    slope = np.polyfit(index[good], np.log(values[good]), 1)[0]
    return float(math.exp(slope))


def ratio_resolution(relative_errors: np.ndarray) -> float:
    """First-order bound on the relative error of a fitted ratio ``exp(slope)`` when ``log q_i`` carry errors of at
    most ``relative_errors[i]``: the least-squares slope is ``sum w_i log q_i`` with
    ``w_i = (i - mean) / sum (i - mean)^2``, so its error is at most ``sum |w_i| * relative_errors[i]``."""
    index = np.arange(relative_errors.size, dtype=float)
    centred = index - index.mean()
    weights = centred / float(np.sum(centred * centred))
    return float(np.sum(np.abs(weights) * relative_errors))


def fit_tail(params: CollisionParams, sequence: np.ndarray, min_points: int = MIN_FIT_POINTS, *,
             unit: float = FLOAT64_UNIT, position_scale: float = 4.0) -> TailFit | None:
    """Fit the per-collision ratios of |V^c|, |u x n|, t_i, d_i on the collapse tail (see :class:`TailFit`).

    Uses the second half of the final alternating run (the first half lets the state settle on the eigenmode);
    None if that half has fewer than ``min_points`` collisions. ``unit`` is the run's unit round-off and
    ``position_scale`` the largest coordinate of the run: a gap (and the flight time it sets) is known to
    ``unit * position_scale`` absolutely; the resolution of each ratio (:attr:`TailFit.resolution`) follows by
    :func:`ratio_resolution`.
    """
    start, stop, central = alternating_tail(sequence)
    length = stop - start
    first = start + length // 2
    if central < 0 or stop - first < min_points:
        return None
    tail = sequence[first:stop]
    theta = float(np.mean(tail[:, COL_THETA]))
    theory = analyse(params, min(theta, 180.0))
    # Positions are known to unit * position_scale absolutely, so the gap d_i that sets a flight (and so t_i, d_i
    # and the collision's geometry) to that over d_i relatively; this error grows along the tail as d_i shrinks and
    # drives the velocities' errors too (measured against a 50-digit run, they stay below it by >= 1e3). One bound
    # for all four, conservative for |V^c| and |u x n|.
    gap_error = unit * position_scale / np.abs(tail[:, COL_SPECTATOR_GAP])
    resolution = {name: ratio_resolution(gap_error) for name in ("|V^c|", "|u x n|", "t_i", "d_i")}
    return TailFit(resolution=resolution, first=first, last=stop - 1, central=central, theta_deg=theta,
                   V_ratio=_ratio(np.abs(tail[:, COL_VN])), ut_ratio=_ratio(np.abs(tail[:, COL_UT])),
                   dt_ratio=_ratio(tail[:, COL_DT]), gap_ratio=_ratio(tail[:, COL_SPECTATOR_GAP]), theory=theory)
