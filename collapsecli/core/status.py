"""Run statuses (in the style of ``scipy.integrate.solve_ivp``): a name for each kernel code and a message."""

from __future__ import annotations

from collapsecli.kernels import status as codes

NAMES = {
    codes.RUNNING: "running",
    codes.FLEW_APART: "flew_apart",
    codes.COLLAPSED: "collapsed",
    codes.MAX_COLLISIONS: "max_collisions",
    codes.PRECISION_LOST: "precision_lost",
    codes.MAX_EVENTS: "max_events",
    codes.WALL_TIME: "wall_time",
    codes.INTERRUPTED: "interrupted",
}

MESSAGES = {
    codes.RUNNING: "the run has not finished",
    codes.FLEW_APART: "the disks fly apart: no future collision is possible",
    codes.COLLAPSED: "inelastic collapse by the separation criterion: the gap of the next colliding pair fell below the threshold",
    codes.MAX_COLLISIONS: "stopped at the collision cap",
    codes.PRECISION_LOST: "stopped: the arithmetic no longer resolves the gaps (overlap beyond round-off, negative or zero-progress time)",
    codes.MAX_EVENTS: "stopped at the event cap of a chunk (runaway cell crossings)",
    codes.WALL_TIME: "stopped at the wall-time cap",
    codes.INTERRUPTED: "interrupted by a signal; the work done so far is saved",
}

CODES = {name: code for code, name in NAMES.items()}


def status_name(code: int) -> str:
    """Name of a kernel status code, e.g. ``2 -> 'collapsed'``."""
    return NAMES[int(code)]


def status_message(code: int) -> str:
    """One-sentence explanation of a kernel status code."""
    return MESSAGES[int(code)]
