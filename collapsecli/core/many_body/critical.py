"""The paper's critical r (Sec. V), verified: the fraction of runs with a verified collapse within the run length
per (series, N, r), with Wilson intervals, and the r at which it crosses 1/2 (:func:`critical_r`).

Input: the member rows of ``ensemble_runs.csv`` (one dict per run, the columns of
:func:`~collapsecli.core.many_body.ensemble.run_member`), each with its series name. Each run is one of

- ``collapse``: a verified collapse (or a confirmed one without the verification) within the cap;
- ``no collapse``: it reached its collision cap without one (a decided "no");
- ``frozen``: a small box that froze into one cluster before any trigger - the run ended by lost precision or the
  runaway guard (a whole box moving as one block) with no trigger met, so collapse was never tested; counted apart
  and named, not in the fraction;
- ``undecided``: anything else that decided nothing (lost precision or runaway events after triggers, a trigger
  left undecided by a work cap, interruption, wall time); counted apart, not in the fraction.

The crossing (for each series at a single N; a series over several N answers how the fraction depends on N):
in a series ordered by r, the first pair of neighbouring r values whose fractions go from >= 1/2 to
< 1/2; r_c interpolates linearly between them. Its interval is where the Wilson band crosses 1/2 the same way
(the upper bound's crossing at or after r_c, the lower bound's at or before): the r values at which the data
cannot tell the fraction from 1/2. No crossing in the range: r_c is None and the message says on which side.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from collapsecli.core.stats import wilson_interval

COLLAPSE, NO_COLLAPSE, FROZEN, UNDECIDED = "collapse", "no collapse", "frozen", "undecided"
#: Statuses of a run that stopped for another reason than its cap or a collapse, with no trigger met: frozen.
FROZEN_STATUSES = ("precision_lost", "max_events")
COLLAPSE_VERDICTS = ("verified collapse", "confirmed collapse")


def classify(row: dict) -> str:
    """:data:`COLLAPSE`, :data:`NO_COLLAPSE`, :data:`FROZEN` or :data:`UNDECIDED` for one member row."""
    status, verdict = str(row["status"]), str(row["verdict"])
    if verdict in COLLAPSE_VERDICTS and status == "collapsed":
        return COLLAPSE
    if verdict == "undecided":
        return UNDECIDED
    if status == "max_collisions":
        return NO_COLLAPSE
    if status in FROZEN_STATUSES and int(float(row.get("passed_over_triggers", 0))) == 0:
        return FROZEN
    return UNDECIDED


@dataclass(frozen=True)
class Crossing:
    """Where a series' fraction crosses 1/2: ``r_c`` with its interval ``(low, high)`` (None where not found),
    and ``note``: one sentence (how it was read, or why there is none)."""

    series: str
    n: int
    r_c: Optional[float]
    low: Optional[float]
    high: Optional[float]
    note: str


def _first_crossing(r: np.ndarray, f: np.ndarray) -> Optional[float]:
    """Linear r at which ``f`` first goes from >= 1/2 to < 1/2 between neighbours; None if never."""
    for k in range(len(r) - 1):
        if f[k] >= 0.5 > f[k + 1]:
            return float(r[k] + (f[k] - 0.5) / (f[k] - f[k + 1]) * (r[k + 1] - r[k]))
    return None


@dataclass(frozen=True)
class CriticalResult:
    """Per point (arrays over the rows, ordered by series, N, r): counts, fractions, Wilson bounds; and the
    crossings of the series with more than one r."""

    status: str
    message: str
    series: list
    n: np.ndarray
    r: np.ndarray
    runs: np.ndarray
    collapsed: np.ndarray
    fraction: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    frozen: np.ndarray
    undecided: np.ndarray
    wall_time: np.ndarray
    verify_time: np.ndarray
    crossings: tuple
    dim: int = 2  # 2: disks, 3: spheres (the figure's words; the numbers are read the same way)

    def columns(self) -> dict:
        return {"series": self.series, "n": self.n, "r": self.r, "runs": self.runs, "collapsed": self.collapsed,
                "fraction": self.fraction, "ci95_low": self.ci_low, "ci95_high": self.ci_high,
                "frozen": self.frozen, "undecided": self.undecided, "wall_time_s": self.wall_time,
                "verify_time_s": self.verify_time}

    def tables(self) -> dict:
        return {"critical_r.csv": self.columns()}

    def summary(self) -> dict:
        return {"status": self.status, "message": self.message, "dim": self.dim, "points": len(self.series),
                "runs": int(self.runs.sum()), "frozen": int(self.frozen.sum()),
                "undecided": int(self.undecided.sum()), "wall_time_s": float(self.wall_time.sum()),
                "verify_time_s": float(self.verify_time.sum()),
                **{f"r_c_{c.series}_n{c.n}": c.r_c for c in self.crossings},
                **{f"r_c_{c.series}_n{c.n}_ci95": [c.low, c.high] for c in self.crossings}}


def critical_r(rows: list, dim: int = 2) -> CriticalResult:
    """Aggregate member rows (dicts with ``series``, ``n`` and the ``ensemble_runs.csv`` columns ``r, status,
    verdict, passed_over_triggers, wall_time, verify_wall_time``) into points and crossings (module doc); ``dim``: 2 for
    disks, 3 for spheres (carried to the figure)."""
    points: dict = {}
    for row in rows:
        key = (str(row["series"]), int(row["n"]), round(float(row["r"]), 10))
        points.setdefault(key, []).append(row)
    keys = sorted(points)
    count = len(keys)
    runs, coll, frozen, undecided = (np.zeros(count, dtype=np.int64) for _ in range(4))
    wall, verify = np.zeros(count), np.zeros(count)
    for idx, key in enumerate(keys):
        for row in points[key]:
            kind = classify(row)
            runs[idx] += kind in (COLLAPSE, NO_COLLAPSE)
            coll[idx] += kind == COLLAPSE
            frozen[idx] += kind == FROZEN
            undecided[idx] += kind == UNDECIDED
            wall[idx] += float(row.get("wall_time", 0.0) or 0.0)
            verify[idx] += float(row.get("verify_wall_time", 0.0) or 0.0)
    fraction = np.where(runs > 0, coll / np.maximum(runs, 1), np.nan)
    low, high = wilson_interval(coll, runs)
    series = [k[0] for k in keys]
    n = np.array([k[1] for k in keys], dtype=np.int64)
    r = np.array([k[2] for k in keys])
    crossings = []
    several_n = {name for name in set(series) if len({m for s_, m in zip(series, n) if s_ == name}) > 1}
    for name, size in sorted({(k[0], k[1]) for k in keys}):
        if name in several_n:  # a series over N (the size series): its question is the N dependence
            continue
        pick = np.array([s == name and m == size for s, m in zip(series, n)]) & (runs > 0)
        if pick.sum() < 2:
            continue
        rr, ff, lo, hi = r[pick], fraction[pick], low[pick], high[pick]
        r_c = _first_crossing(rr, ff)
        if r_c is None:
            side = "above" if ff[-1] >= 0.5 else "below"
            note = f"the fraction does not cross 1/2 from r = {rr[0]:g} to {rr[-1]:g}: r_c lies {side} this range"
            crossings.append(Crossing(name, int(size), None, None, None, note))
            continue
        a, b = _first_crossing(rr, lo), _first_crossing(rr, hi)
        clipped = [a is None or a > r_c, b is None or b < r_c]
        a = float(rr[0]) if clipped[0] else a  # the band's lower bound below 1/2 already at the first r
        b = float(rr[-1]) if clipped[1] else b
        note = (f"r_c = {r_c:.3f}, 95% interval [{a:.3f}, {b:.3f}] (linear between neighbouring r; the interval "
                f"where the Wilson band crosses 1/2" + ("; clipped to the measured range" if any(clipped) else "")
                + ")")
        crossings.append(Crossing(name, int(size), r_c, float(a), float(b), note))
    message = (f"{count} points, {int(runs.sum())} decided runs ({int(frozen.sum())} frozen and "
               f"{int(undecided.sum())} undecided counted apart); " + "; ".join(
                   f"{c.series} N={c.n}: {c.note}" for c in crossings))
    return CriticalResult("completed", message, series, n, r, runs, coll, fraction, np.asarray(low, dtype=float),
                          np.asarray(high, dtype=float), frozen, undecided, wall, verify, tuple(crossings),
                          int(dim))

