"""The 3D many-body engine: the numba kernel's arrays (:class:`Engine3D`), one chunk call, observables in physical
units and the checkpoint (every engine array, written atomically).

Layout and kernel contract: :mod:`collapsecli.kernels.many_body3d`. The event queue is the 2D engine's calendar
queue (:mod:`collapsecli.kernels.event_queue`), rebuilt from the saved keys at a restore (its order is a strict
total order of the keys, so the same events follow bit for bit).
"""

from __future__ import annotations

import json
import math
import zipfile
from pathlib import Path

import numpy as np

from collapsecli._files import atomic_write
from collapsecli.core.errors import InputFileError
from collapsecli.core.many_body.engine import checkpoint_digest
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.many_body3d.scene import SphereState, cell_layout3d
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import many_body3d as k3

#: Layout version of the 3D checkpoint.
CHECKPOINT_VERSION = 1
#: The Engine3D's arrays that make up its full state.
ENGINE_ARRAYS = ("P", "Q", "w", "tlast", "lastp", "head", "dkey", "ev_coll", "ev_time", "ev_i", "ev_j", "ev_gap",
                 "ev_own", "ev_un", "ev_tc", "counters", "clock", "spin_const")


class Engine3D:
    """The 3D kernel's arrays and one chunk call (mutable: it is the running simulation).

    ``ring``: recorded collisions kept; ``rescale``: power-of-two rescaling of a cooling gas; ``tc``: the TC model.
    Smooth spheres (eta = 1) keep their spins as constants (``spin_const``) and the kernel gets a (0, 3) array.
    """

    def __init__(self, state: SphereState, params: CollisionParams, *, ring: int = 1000, rescale: bool = True,
                 tc: TCModel = TCModel()):
        n = state.n
        self._setup(n, params, state.box, tc)
        self.P = np.zeros((n, k3.P_COLUMNS))
        self.Q = np.zeros((n, k3.Q_COLUMNS), dtype=np.int64)
        self.tlast = np.full(n, -np.inf)
        self.lastp = -np.ones(n, dtype=np.int64)
        self.dkey = np.full(k3.queue_groups(n) * 8, np.inf)
        self.head = -np.ones(self.m ** 3, dtype=np.int64)
        vel = np.asarray(state.vel, dtype=float)
        self.P[:, k3.P_VX:k3.P_VZ + 1] = vel
        self.spin_const = np.array(state.spin, dtype=float).reshape(n, 3)
        self.w = self.spin_const.copy() if self.rotating else np.zeros((0, 3))
        ring = max(int(ring), 1)
        self.ev_coll = -np.ones(ring, dtype=np.int64)
        self.ev_i, self.ev_j = np.zeros(ring, dtype=np.int64), np.zeros(ring, dtype=np.int64)
        self.ev_time, self.ev_gap, self.ev_own, self.ev_un = (np.zeros(ring) for _ in range(4))
        self.ev_tc = np.zeros(ring, dtype=np.int8)
        self.counters = np.zeros(k3.N_COUNTERS, dtype=np.int64)
        self.clock = np.zeros(k3.N_CLOCK)
        self.clock[k3.F_ORIGIN] = float(state.time)
        self.clock[k3.F_SCALE] = 1.0
        v_rms = math.sqrt(float(np.sum(vel * vel)) / n) if n else 0.0
        self.clock[k3.F_VREF] = v_rms if rescale else 0.0
        self.clock[k3.F_REORIGIN_AT] = k3.REORIGIN_DISTANCE / v_rms if v_rms > 0 else math.inf
        self._queue = k3.queue_with(k3.QUEUE_CALENDAR, self.dkey, k3.queue_groups(n))
        self._group()
        pos = np.asarray(state.pos, dtype=float)
        k3.build(pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), self.m, self.s, self.P, self.Q, self.head,
                 self._queue)

    def _setup(self, n, params, box, tc) -> None:
        self.n = int(n)
        self.params = params
        self.tc = tc
        self.rotating = bool(params.rotating)
        self.box = float(box)
        self.m, self.s = cell_layout3d(self.box, self.n)
        self.a_n, self.a_t, self.b_w = params.coefficients()

    def _group(self) -> None:
        self._rule = (float(self.a_n), float(self.a_t), float(self.b_w), *self.tc.kernel_rule(self.params))
        self._grid = (int(self.m), float(self.s), self.head)
        self._spheres = (self.P, self.Q, self.w, self.tlast, self.lastp)
        self._ring = (self.ev_coll, self.ev_time, self.ev_i, self.ev_j, self.ev_gap, self.ev_own, self.ev_un,
                      self.ev_tc)

    @classmethod
    def restore(cls, arrays: dict, params: CollisionParams, box: float, tc: TCModel) -> "Engine3D":
        """The engine exactly as saved (arrays copied; the calendar queue rebuilt from the saved keys)."""
        self = cls.__new__(cls)
        self._setup(arrays["P"].shape[0], params, box, tc)
        for name in ENGINE_ARRAYS:
            setattr(self, name, np.array(arrays[name], copy=True))
        self._queue = k3.queue_with(k3.QUEUE_CALENDAR, self.dkey, k3.queue_groups(self.n))
        k3.queue_load(self._queue, self.dkey[:self.n].copy())
        self._group()
        return self

    def run_chunk(self, collisions: int, max_events: int, threshold: float, window: int = 0) -> int:
        """Advance by ``collisions`` collisions at most; returns the kernel status code (see ``run_chunk3d``)."""
        limits = (float(threshold), int(collisions), int(max_events), int(window))
        return int(k3.run_chunk3d(self.counters, self.clock, self._rule, limits, self._grid, self._spheres,
                                  self._queue, self._ring))

    # ------------------------------------------------------------------------------------- observables --
    @property
    def collisions(self) -> int:
        return int(self.counters[k3.C_COLLISIONS])

    @property
    def scale(self) -> float:
        return float(self.clock[k3.F_SCALE])

    @property
    def time(self) -> float:
        """Physical time of the last event."""
        return float(self.clock[k3.F_ORIGIN] + self.clock[k3.F_NOW] * self.clock[k3.F_SCALE])

    def counts(self) -> dict:
        c = self.counters
        return {"events": int(c[k3.C_EVENTS]), "crossings": int(c[k3.C_CROSSINGS]),
                "invalid_predictions": int(c[k3.C_INVALID]), "reorigins": int(c[k3.C_REORIGINS]),
                "rescalings": int(c[k3.C_RESCALES]), "com_drift_removals": int(c[k3.C_COM_FIXES]),
                "tc_elastic": int(c[k3.C_TC_ELASTIC]), "velocity_scale": self.scale}

    def velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Physical ``(vel, spin)``, (N, 3) copies."""
        sc = self.scale
        vel = self.P[:, k3.P_VX:k3.P_VZ + 1] / sc
        spin = self.w / sc if self.rotating else self.spin_const.copy()
        return vel, spin

    def temperatures(self) -> tuple[float, float]:
        """``(T_tr, T_rot)`` per degree of freedom, physical units: ``sum |v|^2 / (3N)``, ``q sum |w|^2 / (3N)``."""
        vel, spin = self.velocities()
        t_tr = float(np.sum(vel * vel)) / (3.0 * self.n)
        t_rot = self.params.I * float(np.sum(spin * spin)) / (3.0 * self.n)
        return t_tr, t_rot

    def energy(self) -> float:
        """Total kinetic energy ``sum |v|^2/2 + q/2 sum |w|^2`` (physical units) = 3N (T_tr + T_rot) / 2."""
        t_tr, t_rot = self.temperatures()
        return 1.5 * self.n * (t_tr + t_rot)

    def momentum(self) -> np.ndarray:
        return np.sum(self.P[:, k3.P_VX:k3.P_VZ + 1], axis=0) / self.scale

    def positions(self) -> np.ndarray:
        """Box coordinates (N, 3) at the time of the last event, wrapped into ``[0, box)``."""
        out = np.empty((self.n, 3))
        k3.global_positions(self.clock[k3.F_NOW], self.s, self.P, self.Q, out)
        out = np.mod(out, self.box)
        out[out >= self.box] = 0.0
        return out

    def state(self) -> SphereState:
        vel, spin = self.velocities()
        return SphereState(self.positions(), vel, spin, self.box, self.time)

    def min_gap(self) -> float:
        return float(k3.min_gap(self.clock[k3.F_NOW], self.m, self.s, self.P, self.Q, self.head))

    def events(self) -> dict:
        """The recorded collisions (ring buffer) in order: the columns of ``events.csv``."""
        valid = self.ev_coll >= 0
        order = np.argsort(self.ev_coll[valid], kind="stable")
        pick = lambda a: a[valid][order]  # noqa: E731
        out = {"collision": pick(self.ev_coll), "time": pick(self.ev_time), "i": pick(self.ev_i),
               "j": pick(self.ev_j), "gap_after_previous": pick(self.ev_gap), "own_gap": pick(self.ev_own),
               "u_n": pick(self.ev_un)}
        if self.tc.active:
            out["tc_elastic"] = pick(self.ev_tc)
        return out


PRECISION_WHY = {k3.WHY_CONTACT: "a predicted contact was off by more than the contact tolerance",
                 k3.WHY_ZERO_PROGRESS: "the clock stopped advancing (many zero time steps)",
                 k3.WHY_NONFINITE: "non-finite or past event times appeared",
                 k3.WHY_OVERLAP: "a pair left in contact drifted into an overlap beyond the contact tolerance"}


# ============================================================================================ checkpoints ===
def save_checkpoint3d(path, engine: Engine3D, driver: dict, series: dict) -> None:
    """Write the 3D checkpoint atomically: every engine array, the driver's state (json-able) and the energy series
    (equal-length float columns)."""
    k = min((len(v) for v in series.values()), default=0)
    payload = {name: np.ascontiguousarray(getattr(engine, name)) for name in ENGINE_ARRAYS}
    payload.update({f"series_{name}": np.asarray(v[:k], dtype=float) for name, v in series.items()})
    meta = {"version": CHECKPOINT_VERSION, "dim": 3, "n": engine.n, "box": engine.box, "r": engine.params.r,
            "eta": engine.params.eta, "I": engine.params.I, "tc": engine.tc.contact_time,
            "tc_tangential": engine.tc.tangential, "driver": driver, "series": list(series)}
    meta["digest"] = checkpoint_digest(payload)
    payload["meta"] = np.array(json.dumps(meta))
    atomic_write(Path(path), lambda handle: np.savez(handle, **payload), binary=True)


def load_checkpoint3d(path) -> tuple[Engine3D, dict, dict]:
    """``(engine, driver state, series)`` of a checkpoint of :func:`save_checkpoint3d`; :class:`InputFileError`
    if it is missing, broken, edited or not a 3D checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no checkpoint to resume from (run once with --out first)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("dim") != 3:
                raise InputFileError(path, "not a 3D checkpoint (a 2D run resumes without --dim 3)")
            if meta.get("version") != CHECKPOINT_VERSION:
                raise InputFileError(path, f"3D checkpoint version {meta.get('version')!r}, this version reads "
                                           f"{CHECKPOINT_VERSION}")
            if meta["digest"] != checkpoint_digest({k: data[k] for k in data.files}):
                raise InputFileError(path, "its saved results do not match the checkpoint's digest (edited)")
            arrays = {name: np.array(data[name]) for name in ENGINE_ARRAYS}
            series = {name: np.array(data[f"series_{name}"]).tolist() for name in meta["series"]}
    except InputFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as exc:
        raise InputFileError(path, f"not a readable checkpoint ({type(exc).__name__})") from None
    params = CollisionParams(float(meta["r"]), float(meta["eta"]), float(meta["I"]))
    tc = TCModel(float(meta["tc"]), str(meta["tc_tangential"]))
    return Engine3D.restore(arrays, params, float(meta["box"]), tc), meta["driver"], series
