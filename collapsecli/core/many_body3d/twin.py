"""The slow, obviously correct twin of the 3D many-body engine: O(N^2) event search over the 27 periodic images,
global coordinates, every sphere advanced together; and the engine's run in the twin's form (for the tests).
"""

from __future__ import annotations

import math

from collapsecli.core.collision3d import (collide3d_smooth_twin, collide3d_twin, collision_time3d_twin,
                                          contact_excess3d_twin)
from collapsecli.core.errors import RunError
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.many_body3d.engine import Engine3D
from collapsecli.core.many_body3d.scene import SphereState
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.kernels import status as codes

_NO_CRITERION = 1e-300


def _earliest_pair(pos, vel, images):
    best, pair = math.inf, None
    n = len(pos)
    for i in range(n):
        for j in range(i + 1, n):
            dv = tuple(vel[j][k] - vel[i][k] for k in range(3))
            for o in images:
                d = tuple(pos[j][k] - pos[i][k] + o[k] for k in range(3))
                dt = collision_time3d_twin(d, dv)
                if dt < best:
                    best, pair = dt, (i, j, o)
    return best, pair


def brute_force_run3d(state: SphereState, params: CollisionParams, collisions: int,
                      tc: TCModel = TCModel()) -> list:
    """The first ``collisions`` collisions, found by brute force: ``[(time, i, j, gap_after_previous, elastic)]``.

    Each step: for every pair and each of the 27 periodic images of j (offsets -L, 0, L per axis), the pair time
    :func:`collision_time3d_twin`; the earliest is carried out with :func:`collide3d_twin` (smooth spheres:
    :func:`collide3d_smooth_twin`, no spins). The gap is the pair's gap right after the previous collision (the
    separation criterion's quantity). TC as in 2D: elastic if either sphere collided less than t_c before.
    """
    box = float(state.box)
    pos = [list(map(float, p)) for p in state.pos]
    vel = [list(map(float, v)) for v in state.vel]
    spin = [list(map(float, w)) for w in state.spin]
    coeffs = params.coefficients()
    elastic_params = tc.elastic_params(params)
    elastic_coeffs = elastic_params.coefficients()
    last = [-math.inf] * state.n
    images = [(a * box, b * box, c * box) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)]
    now = 0.0
    out = []
    for _ in range(collisions):
        best, pair = _earliest_pair(pos, vel, images)
        if pair is None:
            break
        best = max(best, 0.0)
        i, j, o = pair
        gap = math.inf
        if out:
            e = contact_excess3d_twin(tuple(pos[j][k] - pos[i][k] + o[k] for k in range(3)))
            gap = e / (math.sqrt(e + 4.0) + 2.0)
        for p, v in zip(pos, vel):
            for k in range(3):
                p[k] = p[k] + v[k] * best
                p[k] -= box * math.floor(p[k] / box)
        now += best
        d = [pos[j][k] - pos[i][k] for k in range(3)]
        d = [c - box * round(c / box) for c in d]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        n = tuple(c / dist for c in d)
        elastic = tc.active and (now - last[i] < tc.contact_time or now - last[j] < tc.contact_time)
        rule, c = (elastic_params, elastic_coeffs) if elastic else (params, coeffs)
        if params.rotating:
            vi, vj, wi, wj = collide3d_twin(vel[i], vel[j], spin[i], spin[j], n, rule, c)
            spin[i], spin[j] = list(wi), list(wj)
        else:
            vi, vj = collide3d_smooth_twin(vel[i], vel[j], n, c[0])
        vel[i], vel[j] = list(vi), list(vj)
        last[i] = last[j] = now
        out.append((now, i, j, gap, bool(elastic)))
    return out


def engine_run3d(state: SphereState, params: CollisionParams, collisions: int, tc: TCModel = TCModel(),
                 rescale: bool = False) -> list:
    """The engine's first ``collisions`` collisions in the twin's form."""
    engine = Engine3D(state, params, ring=max(collisions, 1), rescale=rescale, tc=tc)
    code = engine.run_chunk(collisions, 1000 * collisions + 10 * state.n, _NO_CRITERION)
    if code not in (codes.RUNNING, codes.FLEW_APART):
        raise RunError(f"engine stopped with status {Status.from_code(code).value}")
    ev = engine.events()
    flags = ev["tc_elastic"] if tc.active else [0] * len(ev["time"])
    return [(float(t), int(i), int(j), float(g), bool(k)) for t, i, j, g, k in
            zip(ev["time"], ev["i"], ev["j"], ev["gap_after_previous"], flags)]
