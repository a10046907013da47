"""The slow, obviously correct twin of the many-body engine (O(N^2) event search, global coordinates, every disk
advanced together, generic over the number type) and the engine's run in the twin's form, for the bit-level tests.
"""

from __future__ import annotations

import math

from collapsecli.core.collision import collide_twin, collision_time_twin, contact_excess_twin, sqrt
from collapsecli.core.errors import RunError
from collapsecli.core.many_body.engine import Engine
from collapsecli.core.many_body.scene import ManyBodyState
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.params import CollisionParams
from collapsecli.core.run import Status
from collapsecli.kernels import status as codes

#: A separation threshold no gap of a test run falls below: the twin has no criterion, so the engine must not stop.
_NO_CRITERION = 1e-300


def _earliest_pair(x, y, vx, vy, images):
    """``(dt, (i, j, ox, oy))`` of the earliest collision over all pairs and the 9 periodic images of j."""
    best = math.inf
    pair = None
    n = len(x)
    for i in range(n):
        for j in range(i + 1, n):
            dvx, dvy = vx[j] - vx[i], vy[j] - vy[i]
            for ox, oy in images:
                dt = collision_time_twin((x[j] - x[i] + ox, y[j] - y[i] + oy), (dvx, dvy))
                if dt < best:
                    best, pair = dt, (i, j, ox, oy)
    return best, pair


def _advance(x, y, vx, vy, dt, box) -> None:
    """Move every disk by ``v dt`` and wrap it back into the box."""
    for k in range(len(x)):
        x[k] = x[k] + vx[k] * dt
        y[k] = y[k] + vy[k] * dt
        x[k] -= box * int(math.floor(float(x[k] / box)))
        y[k] -= box * int(math.floor(float(y[k] / box)))


def brute_force_run(state: ManyBodyState, params: CollisionParams, collisions: int, number=float,
                    tc: TCModel = TCModel()) -> list:
    """The slow, obviously correct twin: O(N^2) event search, all disks advanced together, global coordinates.

    Each step: for every pair and each of the 9 periodic images of j (offsets -L, 0, L in x and y), the pair
    collision time :func:`collision_time_twin`; the earliest is carried out with :func:`collide_twin`.
    Assumes that no pair travels more than one box relative to each other between two collisions (true for
    any dense enough gas). Generic over the number type (``float`` or ``mpmath.mpf``).
    The TC model ``tc`` (:mod:`collapsecli.core.many_body.tc`), written out plainly: each disk's last collision
    time ``last``; a collision is elastic (``tc.elastic_params``) if ``now - last[i] < t_c`` or
    ``now - last[j] < t_c``; both are stamped ``now`` after every collision.
    Returns ``[(time, i, j, gap_after_previous, elastic), ...]`` with i < j; the gap is the pair's gap right after
    the previous collision (``inf`` for the first), the quantity of the separation criterion; ``elastic`` is True
    for a collision the TC model made elastic.
    """
    n = state.n
    box = number(state.box)
    x, y, vx, vy = ([number(float(v)) for v in col] for col in (state.x, state.y, state.vx, state.vy))
    w = [number(float(v)) for v in state.omega] if params.rotating else [number(0)] * n
    coeffs = params.coefficients(number)
    elastic_params = tc.elastic_params(params)
    elastic_coeffs = elastic_params.coefficients(number)
    t_c = number(tc.contact_time)
    last = [number(-math.inf)] * n
    now = number(0)
    out = []
    images = [(a * box, b * box) for a in (-1, 0, 1) for b in (-1, 0, 1)]
    for _ in range(collisions):
        best, pair = _earliest_pair(x, y, vx, vy, images)
        if pair is None:
            break
        best = max(best, number(0))
        i, j, ox, oy = pair
        gap = math.inf
        if out:
            e = contact_excess_twin(x[j] - x[i] + ox, y[j] - y[i] + oy)
            gap = e / (sqrt(e + 4) + 2)
        _advance(x, y, vx, vy, best, box)
        now = now + best
        dx, dy = x[j] - x[i], y[j] - y[i]
        dx -= box * round(float(dx / box))
        dy -= box * round(float(dy / box))
        dist = sqrt(dx * dx + dy * dy)
        elastic = tc.active and (now - last[i] < t_c or now - last[j] < t_c)
        rule, c = (elastic_params, elastic_coeffs) if elastic else (params, coeffs)
        vi, vj, wi, wj = collide_twin((vx[i], vy[i]), (vx[j], vy[j]), w[i], w[j], (dx / dist, dy / dist), rule, c)
        (vx[i], vy[i]), (vx[j], vy[j]), w[i], w[j] = vi, vj, wi, wj
        last[i] = last[j] = now
        out.append((now, i, j, gap, bool(elastic)))
    return out


def engine_run(state: ManyBodyState, params: CollisionParams, collisions: int, tc: TCModel = TCModel(),
               rescale: bool = False) -> list:
    """The engine's first ``collisions`` collisions as ``[(time, i, j, gap_after_previous, elastic), ...]`` (the
    twin's form)."""
    engine = Engine(state, params, ring=max(collisions, 1), rescale=rescale, tc=tc)
    code = engine.run_chunk(collisions, 1000 * collisions + 10 * state.n, 0.0 + _NO_CRITERION)
    if code not in (codes.RUNNING, codes.FLEW_APART):
        raise RunError(f"engine stopped with status {Status.from_code(code).value}")
    ev = engine.events()
    flags = ev["tc_elastic"] if tc.active else [0] * len(ev["time"])
    return [(float(t), int(i), int(j), float(g), bool(k)) for t, i, j, g, k in
            zip(ev["time"], ev["i"], ev["j"], ev["gap_after_previous"], flags)]
