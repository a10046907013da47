"""The collapse line in 3D: the spheres of the last collisions, the longest chain of colliding pairs through the
trigger, and its shape - straightness, mean bend angle, and how far it leaves a line and a plane.

The graph is the 2D one (:mod:`collapsecli.core.many_body.analysis`: spheres are nodes, recorded collisions edges,
the chain is the graph diameter through the anchor's component); the shape is measured on the unwrapped centres
(minimum image around the anchor sphere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from collapsecli.core.many_body.analysis import LAST_COLLISIONS, _longest_chain
from collapsecli.core.many_body3d.scene import SphereState


@dataclass(frozen=True, eq=False)
class CollapseLine3D:
    """Spheres of the last ``collisions`` recorded collisions and the chain through the anchor.

    ``pos`` (K, 3): unwrapped centres of ``spheres``; ``chain``: sphere indices in chain order; ``straightness``:
    end-to-end distance / contour length; ``mean_bend_deg``: mean angle between consecutive bonds;
    ``line_rms`` / ``plane_rms``: rms distance of the chain's centres from their best-fit line / plane (principal
    axes), in diameters.
    """

    collisions: int
    spheres: np.ndarray
    pos: np.ndarray
    cluster: np.ndarray
    chain: np.ndarray
    straightness: float
    mean_bend_deg: float
    line_rms: float
    plane_rms: float

    def summary(self) -> dict:
        return {"line_spheres": int(self.chain.size), "line_cluster": int(self.cluster.size),
                "line_straightness": self.straightness, "line_mean_bend_deg": self.mean_bend_deg,
                "line_transverse_rms_diameters": self.line_rms, "line_plane_rms_diameters": self.plane_rms}


def chain_shape3d(pts: np.ndarray) -> tuple[float, float, float, float]:
    """``(straightness, mean bend angle in degrees, rms off the best-fit line, rms off the best-fit plane)`` of a
    chain of >= 2 centres (N, 3); distances in diameters (units of 2 R).

    The best-fit line and plane are the principal axes of the centred points: with eigenvalues
    ``l1 <= l2 <= l3`` of the scatter matrix, the mean square distance from the line is ``(l1 + l2) / K`` and from
    the plane ``l1 / K``.
    """
    bonds = np.diff(pts, axis=0)
    lengths = np.linalg.norm(bonds, axis=1)
    contour = float(lengths.sum())
    straight = float(np.linalg.norm(pts[-1] - pts[0])) / contour if contour > 0 else 1.0
    unit = bonds / np.maximum(lengths, 1e-300)[:, None]
    cosines = np.clip(np.sum(unit[1:] * unit[:-1], axis=1), -1.0, 1.0)
    bend = float(np.degrees(np.mean(np.arccos(cosines)))) if cosines.size else 0.0
    centred = pts - pts.mean(axis=0)
    evals = np.clip(np.linalg.eigvalsh(centred.T @ centred), 0.0, None)
    k = pts.shape[0]
    return straight, bend, math.sqrt((evals[0] + evals[1]) / k) / 2.0, math.sqrt(evals[0] / k) / 2.0


def collapse_line3d(state: SphereState, events: dict, last: int = LAST_COLLISIONS, anchor=None) -> CollapseLine3D:
    """The collapse line of the last ``last`` recorded collisions through ``anchor`` (default: a sphere of the last
    recorded collision, the trigger's after a collapse)."""
    ev_i = np.asarray(events["i"], dtype=np.int64)[-last:]
    ev_j = np.asarray(events["j"], dtype=np.int64)[-last:]
    spheres = np.unique(np.concatenate([ev_i, ev_j]))
    empty = np.zeros(0, dtype=np.int64)
    if spheres.size == 0:
        return CollapseLine3D(0, spheres, np.zeros((0, 3)), empty, empty, math.nan, math.nan, math.nan, math.nan)
    anchor = int(ev_j[-1]) if anchor is None else int(anchor)
    d = state.pos[spheres] - state.pos[anchor]
    d -= state.box * np.round(d / state.box)
    pos = state.pos[anchor] + d
    adjacency = {int(s): set() for s in spheres}
    for a, b in zip(ev_i, ev_j):
        adjacency[int(a)].add(int(b))
        adjacency[int(b)].add(int(a))
    cluster, chain = _longest_chain(adjacency, anchor)
    if chain.size < 2:
        return CollapseLine3D(int(ev_i.size), spheres, pos, cluster, chain, 1.0, 0.0, 0.0, 0.0)
    where = {int(s): k for k, s in enumerate(spheres)}
    shape = chain_shape3d(pos[[where[int(s)] for s in chain]])
    return CollapseLine3D(int(ev_i.size), spheres, pos, cluster, chain, *shape)
