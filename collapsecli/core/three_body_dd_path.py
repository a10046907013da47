"""The double-double rung of the three-body driver: state as (hi, lo) float64 arrays, one
:func:`collapsecli.kernels.three_body_dd.advance_dd` per chunk (same contract as the float64 kernel).

Used by :func:`collapsecli.core.three_body.run_three_body` when ``RunSettings.digits == 'dd'``. The float64 scene is
moved to the centre-of-mass frame at 50 digits and rounded once to double-double
(:func:`collapsecli.core.double_double.centre_of_mass_dd`), as the 50-digit twin does it.
"""

from __future__ import annotations

import numpy as np

from collapsecli.core import double_double as cdd
from collapsecli.kernels import three_body_dd as kdd3
from collapsecli.kernels.three_body import NCOL

#: Collisions per kernel call (a chunk is a few ms in double-double).
DD_CHUNK = cdd.DD_CHUNK


class DDPath:
    """Double-double engine state for the driver's chunked loop (attributes as the float64 path's:
    ``clock``, ``last_pair``, ``next_pair``, ``pieces``, ``frame``, ``default_chunk``).

    ``keeps_frame(v_old, v_new)``: the driver's frame rule (True if the centre-of-mass shift keeps every pair's
    relative velocity); ``frames``: ``(centre-of-mass name, given-frame name)``.
    """

    default_chunk = DD_CHUNK

    def __init__(self, params, scene, settings, keeps_frame, frames):
        self.x, self.x_lo, self.v, self.v_lo = cdd.centre_of_mass_dd(scene.x, scene.v)
        self.frame = frames[0]
        if not keeps_frame(np.asarray(scene.v, dtype=float), self.v + self.v_lo):
            self.v, self.v_lo = cdd.from_float_array(scene.v)
            self.frame = frames[1]
        self.w, self.w_lo = cdd.from_float_array(scene.w)
        self.coefficients = cdd.coefficients_dd(params)
        self.inertia, self.rotating = params.I, params.rotating
        self.gap_threshold, self.record = float(settings.gap_threshold), settings.record
        self.clock, self.clock_lo, self.last_pair, self.next_pair = 0.0, 0.0, -1, -1
        self.pieces: list[np.ndarray] = []

    def step(self, budget: int) -> tuple[int, int]:
        """Advance up to ``budget`` collisions: ``(kernel status code, collisions done)``."""
        record = np.zeros((budget if self.record else 0, NCOL))
        code, m, self.clock, self.clock_lo, self.last_pair, self.next_pair = kdd3.advance_dd(
            self.x, self.x_lo, self.v, self.v_lo, self.w, self.w_lo, self.clock, self.clock_lo, self.last_pair,
            self.coefficients, self.rotating, self.gap_threshold, budget, record)
        if self.record:
            self.pieces.append(record[:int(m)].copy())
        return int(code), int(m)

    def energy(self) -> float:
        """sum v^2/2 (+ I/2 sum w^2 when rotating), float64 of the double-double state."""
        v, w = self.v + self.v_lo, self.w + self.w_lo
        kinetic = float((v * v).sum()) / 2
        return kinetic + (self.inertia * float((w * w).sum()) / 2 if self.rotating else 0.0)

    def final_state(self) -> tuple:
        """``(x, v, w)`` as float64 arrays (hi + lo rounded)."""
        return self.x + self.x_lo, self.v + self.v_lo, self.w + self.w_lo
