"""The cascade and the disks taken with it: cascade disks, the isolated cluster, the outside speed bound.

Part of :mod:`collapsecli.core.many_body.verify` (see its docstring for the method).
"""

from __future__ import annotations

import math
import numpy as np

from dataclasses import dataclass
from typing import Optional
from collapsecli.core.many_body.analysis import CASCADE_GAP, LAST_COLLISIONS
from collapsecli.core.params import CollisionParams
from collapsecli.core.many_body.verify.constants import NEIGHBOUR_GAP, FIRST_CLUSTER, RELAY_FACTOR


def cascade_disks(events: dict, i: int, j: int, *, last: int = LAST_COLLISIONS,
                  cascade_gap: float = CASCADE_GAP) -> list:
    """The disks of the cascade ending in the trigger (i, j): i, j and every disk joined to them by a chain of
    the last ``last`` recorded collisions whose own gaps were below ``cascade_gap`` (sorted)."""
    ev_i = np.asarray(events["i"], dtype=np.int64)[-last:]
    ev_j = np.asarray(events["j"], dtype=np.int64)[-last:]
    own = np.asarray(events["own_gap"], dtype=float)[-last:]
    members = {int(i), int(j)}
    close = [(int(a), int(b)) for a, b, g in zip(ev_i, ev_j, own) if g < cascade_gap]
    grown = True
    while grown:
        grown = False
        for a, b in close:
            if (a in members) != (b in members):
                members |= {a, b}
                grown = True
    return sorted(members)


def approaching_gap(state, disks: list) -> float:
    """The smallest surface gap (units of R) between two of ``disks`` that approach each other (dx . dv < 0) in
    the :class:`ManyBodyState` ``state`` (minimum image); inf if no pair approaches."""
    k = np.asarray(disks, dtype=np.int64)
    box = state.box
    dx = np.subtract.outer(state.x[k], state.x[k])
    dy = np.subtract.outer(state.y[k], state.y[k])
    dx -= box * np.round(dx / box)
    dy -= box * np.round(dy / box)
    dvx = np.subtract.outer(state.vx[k], state.vx[k])
    dvy = np.subtract.outer(state.vy[k], state.vy[k])
    gap = np.hypot(dx, dy) - 2.0
    closing = (dx * dvx + dy * dvy) < 0.0
    np.fill_diagonal(closing, False)
    return float(np.min(gap[closing])) if closing.any() else math.inf


@dataclass(frozen=True)
class Cluster:
    """Disks taken out of the box: indices ``disks`` (cascade first), their unwrapped positions, physical
    velocities and spins (float64 arrays), ``cascade`` (how many of ``disks`` are the cascade's), the box
    ``collision`` count and physical ``time`` of the state, the smallest surface gap ``outside_gap`` between a
    cluster disk and any other disk (units of R), the largest speed ``v_max`` (|v| + |omega|) of all disks,
    ``outside_time``, the old free-flight estimate min_o gap_o / (s_o + s_cluster) (kept for comparison), and
    ``outside_speed``, the speed bound of every outside disk through the horizon (:func:`speed_bound`)."""

    disks: np.ndarray
    cascade: int
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    collision: int
    time: float
    outside_gap: float
    v_max: float
    outside_time: float = math.inf
    outside_speed: float = 0.0


def energy_speed(vx, vy, omega, inertia: float, rotating: bool) -> np.ndarray:
    """sqrt(|v|^2 + I omega^2): the speed a disk would have with all its kinetic energy translational (spins
    count only for rough disks, eta < 1: smooth ones never exchange spin energy)."""
    e2 = np.asarray(vx, dtype=float) ** 2 + np.asarray(vy, dtype=float) ** 2
    if rotating:
        e2 = e2 + inertia * np.asarray(omega, dtype=float) ** 2
    return np.sqrt(e2)


def speed_bound(energy_speeds) -> float:
    """The bound on the speed of an outside disk through the horizon: RELAY_FACTOR times the largest
    :func:`energy_speed` of the outside disks (module doc, *The speed bound*); 0 if there are none."""
    s = np.asarray(energy_speeds, dtype=float)
    return RELAY_FACTOR * float(np.max(s)) if s.size else 0.0


class _Box:
    """A :class:`ManyBodyState` seen from disk ``anchor``: positions unwrapped around it (minimum image), and the
    energy speeds of all disks."""

    def __init__(self, state, anchor: int, params: CollisionParams):
        box = state.box
        self.state = state
        self.anchor = int(anchor)
        dx = np.asarray(state.x, dtype=float) - state.x[anchor]
        dy = np.asarray(state.y, dtype=float) - state.y[anchor]
        self.dx = dx - box * np.round(dx / box)
        self.dy = dy - box * np.round(dy / box)
        self.speed = energy_speed(state.vx, state.vy, state.omega, params.I, params.rotating)

    def nearest_gaps(self, members, others=None) -> np.ndarray:
        """Smallest surface gap (units of R) of every disk of ``others`` (default: all) to the disks ``members``."""
        idx = np.arange(self.state.n) if others is None else np.asarray(others, dtype=np.int64)
        best = np.full(idx.size, np.inf)
        for k in members:
            best = np.minimum(best, np.hypot(self.dx[idx] - self.dx[k], self.dy[idx] - self.dy[k]) - 2.0)
        return best

    def candidates(self, members, reach: float) -> np.ndarray:
        """Outside disks that may be within surface gap ``reach`` of a member: those within the members' bounding
        circle (about their mean) widened by 2 + reach (O(N), so that an N = 10^6 box is not scanned per member)."""
        m = np.asarray(members, dtype=np.int64)
        cx, cy = float(np.mean(self.dx[m])), float(np.mean(self.dy[m]))
        radius = float(np.max(np.hypot(self.dx[m] - cx, self.dy[m] - cy)))
        near = np.hypot(self.dx - cx, self.dy - cy) <= radius + 2.0 + reach
        near[m] = False
        return np.flatnonzero(near)

    def cluster(self, disks: list, cascade: int, collision: int) -> Cluster:
        """The :class:`Cluster` of ``disks`` (cascade first; its first ``cascade`` are the cascade's)."""
        state = self.state
        pick = np.array(disks, dtype=np.int64)
        inside = np.zeros(state.n, dtype=bool)
        inside[pick] = True
        spin_speed = np.hypot(state.vx, state.vy) + np.abs(state.omega)
        outside_gap = outside_time = math.inf
        if not inside.all():
            others = np.flatnonzero(~inside)
            gaps = self.nearest_gaps(pick, others)
            outside_gap = float(np.min(gaps))
            closing = spin_speed[others] + float(np.max(spin_speed[pick]))
            with np.errstate(divide="ignore"):
                outside_time = float(np.min(np.where(closing > 0, np.maximum(gaps, 0.0) / closing, np.inf)))
        return Cluster(pick, int(cascade), self.dx[pick] + state.x[self.anchor], self.dy[pick] + state.y[self.anchor],
                       np.asarray(state.vx, dtype=float)[pick], np.asarray(state.vy, dtype=float)[pick],
                       np.asarray(state.omega, dtype=float)[pick], int(collision), float(state.time), outside_gap,
                       float(np.max(spin_speed)) if spin_speed.size else 0.0, outside_time,
                       speed_bound(self.speed[~inside]))


def _first_disks(box: _Box, cascade: list, neighbour_gap: float, max_disks: int) -> list:
    """The cascade and its neighbours within ``neighbour_gap`` (surface gap), nearest first, at most
    ``max_disks`` (the cascade always)."""
    cascade = [int(k) for k in cascade]
    others = box.candidates(cascade, neighbour_gap)
    gaps = box.nearest_gaps(cascade, others)
    close = gaps < neighbour_gap
    near = [int(k) for k in others[close][np.argsort(gaps[close], kind="stable")]]
    return cascade + [k for k in near if k not in cascade][:max(max_disks - len(cascade), 0)]


def take_cluster(state, cascade: list, anchor: int, collision: int, *, neighbour_gap: float = NEIGHBOUR_GAP,
                 max_disks: int = FIRST_CLUSTER, params: Optional[CollisionParams] = None) -> Cluster:
    """The cascade's disks and their neighbours within ``neighbour_gap`` (surface gap, units of R) from a
    :class:`ManyBodyState` (physical units), unwrapped around disk ``anchor`` (minimum image); at most
    ``max_disks`` (the cascade first, then the nearest neighbours). ``params`` (the collision rule; default
    rough, I = 1.5) decides whether spins count in the outside speed bound."""
    box = _Box(state, anchor, params or CollisionParams(0.5, 0.0, 1.5))
    return box.cluster(_first_disks(box, cascade, neighbour_gap, max_disks), len(cascade), collision)
