"""The many-body engine: the numba kernel's arrays (:class:`Engine`), one chunk call, the observables in physical
units, and the checkpoint (the engine's full state on disk, written atomically through :mod:`collapsecli._files`).

The array layout and the kernel contract are in :mod:`collapsecli.kernels.many_body`; the Engine groups the arrays
by role into the tuples :func:`~collapsecli.kernels.many_body.run_chunk` takes, once, so a chunk call copies
nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from collapsecli._files import atomic_write
from collapsecli.core.errors import InputFileError
from collapsecli.core.many_body.scene import ManyBodyState, cell_layout
from collapsecli.core.many_body.tc import TCModel
from collapsecli.core.params import CollisionParams
from collapsecli.kernels import many_body as mbk

#: File name of the checkpoint inside ``--out``.
CHECKPOINT_NAME = "checkpoint.npz"
#: Layout version of the checkpoint (bumped when the engine's arrays change). Version 2 adds the TC model (its
#: parameters, counter and per-collision flags); version 1 checkpoints are read as runs without it.
CHECKPOINT_VERSION = 2
#: Checkpoint versions this version reads.
READABLE_VERSIONS = (1, 2)
#: Wall seconds between checkpoints at chunk boundaries (one more is written at every stop and on interruption).
#: A checkpoint of N disks is ~ 300 N bytes; every 30 s keeps its cost far below 1% of the run.
CHECKPOINT_INTERVAL = 30.0
#: The Engine's arrays that make up its full state (everything the kernels read or write).
ENGINE_ARRAYS = ("P", "Q", "w", "tlast", "lastp", "head", "heap", "hkey", "hpos", "dkey", "gdisk", "ev_coll",
                 "ev_time", "ev_i", "ev_j", "ev_gap", "ev_own", "ev_un", "ev_tc", "counters", "clock", "omega_const")
#: Arrays that get fresh 64-byte aligned storage (one disk's row, one queue group = one cache line).
_ALIGNED = ("P", "Q", "dkey")
#: Arrays of the event queue that a restore rebuilds from ``dkey`` instead of copying (the queue's order is a
#: strict total order of the keys, so a rebuilt queue yields the same events; a checkpoint of either queue then
#: restores into either). The heap's arrays are still saved (empty for a calendar run) for older readers.
_QUEUE_REBUILT = ("heap", "hkey", "hpos", "gdisk")
#: The event queue of a new Engine (``"heap"`` or ``"calendar"``, :mod:`collapsecli.kernels.event_queue`): the
#: calendar queue, 2-14% faster than the grouped heap from N = 1024 to 10^6 (benchmarks/bench_many_body.py
#: --queues, paired chunks of the same event sequence); both give the same events bit for bit.
DEFAULT_QUEUE = "calendar"
#: Columns of the energy series a checkpoint carries (``tc_elastic``: TC-elastic collisions so far).
SERIES = ("time", "collisions", "collisions_per_particle", "t_tr", "t_rot", "tc_elastic")


def _cache_aligned(shape, dtype=np.float64) -> np.ndarray:
    """A zeroed C-contiguous array starting on a 64-byte boundary (numpy's allocations are only 16-byte aligned).

    A disk's 64-byte row of ``P`` or ``Q`` is then exactly one cache line instead of straddling two (one cache
    miss per row touched instead of two), and so is a queue group of ``dkey``.
    """
    dtype = np.dtype(dtype)
    size = int(np.prod(shape))
    raw = np.zeros(size + 64 // dtype.itemsize, dtype=dtype)
    start = (-raw.ctypes.data % 64) // dtype.itemsize
    return raw[start:start + size].reshape(shape)


class Engine:
    """The numba engine's arrays and one chunk call; see :mod:`collapsecli.kernels.many_body` for the layout.

    Mutable by design (it is the running simulation); :func:`~collapsecli.core.many_body.simulate` is the
    functional interface. ``ring`` is the number of recorded collisions kept (events.csv); ``rescale`` lets a
    cooling system's velocities be rescaled by exact powers of two; ``tc`` is the TC model
    (:mod:`collapsecli.core.many_body.tc`; the default is off); ``queue`` the event queue (``"heap"`` or
    ``"calendar"``; both give the same events bit for bit, they differ in speed only; default
    :data:`DEFAULT_QUEUE`).
    """

    def __init__(self, state: ManyBodyState, params: CollisionParams, *, ring: int = 1000, rescale: bool = True,
                 tc: TCModel = TCModel(), queue: str | None = None):
        n = state.n
        self._setup(n, params, state.box, tc, queue)
        self.P = _cache_aligned((n, 8))
        self.Q = _cache_aligned((n, 8), np.int64)
        self.tlast = np.full(n, -np.inf)
        self.lastp = -np.ones(n, dtype=np.int64)
        self.dkey = _cache_aligned(mbk.queue_groups(n) * mbk.QUEUE_GROUP)
        self.dkey[:] = np.inf
        self._queue_arrays()
        self.head = -np.ones(self.m * self.m, dtype=np.int64)
        self.P[:, mbk.P_VX] = state.vx
        self.P[:, mbk.P_VY] = state.vy
        # Smooth disks: the spins are constants of motion; the kernel gets an empty array and never touches it.
        self.omega_const = np.array(state.omega, dtype=float)
        self.w = self.omega_const.copy() if self.rotating else np.zeros(0)
        ring = max(int(ring), 1)
        self.ev_coll = -np.ones(ring, dtype=np.int64)
        self.ev_i, self.ev_j = np.zeros(ring, dtype=np.int64), np.zeros(ring, dtype=np.int64)
        self.ev_time, self.ev_gap, self.ev_own, self.ev_un = (np.zeros(ring) for _ in range(4))
        self.ev_tc = np.zeros(ring, dtype=np.int8)
        self.counters = np.zeros(mbk.N_COUNTERS, dtype=np.int64)
        self.clock = np.zeros(mbk.N_CLOCK)
        self.clock[mbk.F_ORIGIN] = float(state.time)
        self.clock[mbk.F_SCALE] = 1.0
        v_rms = math.sqrt(float(np.mean(self.vx ** 2 + self.vy ** 2))) if n else 0.0
        self.clock[mbk.F_VREF] = v_rms if rescale else 0.0
        self.clock[mbk.F_REORIGIN_AT] = mbk.REORIGIN_DISTANCE / v_rms if v_rms > 0 else math.inf
        self._group()
        mbk.build(np.asarray(state.x, dtype=float), np.asarray(state.y, dtype=float), self.m, self.s, self.P,
                  self.Q, self.head, self._queue)

    def _setup(self, n: int, params: CollisionParams, box: float, tc: TCModel, queue: str | None) -> None:
        queue = DEFAULT_QUEUE if queue is None else queue
        if queue not in mbk.QUEUE_KINDS:
            raise ValueError(f"queue must be one of {', '.join(mbk.QUEUE_KINDS)}, got {queue!r}")
        self.queue = queue
        self.n = int(n)
        self.params = params
        self.tc = tc
        self.rotating = bool(params.rotating)
        self.box = float(box)
        self.m, self.s = cell_layout(self.box, self.n)
        self.a_n, self.a_t, self.b_w = params.coefficients()

    def _group(self) -> None:
        """The kernel's argument tuples (references to the arrays, built once)."""
        self._rule = (self.rotating, float(self.a_n), float(self.a_t), float(self.b_w),
                      *self.tc.kernel_rule(self.params))
        self._grid = (int(self.m), float(self.s), self.head)
        self._disks = (self.P, self.Q, self.w, self.tlast, self.lastp)
        self._ring = (self.ev_coll, self.ev_time, self.ev_i, self.ev_j, self.ev_gap, self.ev_own, self.ev_un,
                      self.ev_tc)

    def _queue_arrays(self) -> None:
        """A fresh queue of the chosen kind around ``self.dkey`` (filled by ``mbk.build`` or a refresh): the kernel's
        queue tuple ``self._queue``, and its arrays by name (the other kind's empty; the heap's are saved)."""
        self._queue = mbk.queue_with(mbk.QUEUE_KINDS[self.queue], self.dkey, mbk.queue_groups(self.n))
        self.gdisk = self._queue[2]
        empty_int, empty = np.zeros(0, dtype=np.int64), np.zeros(0)
        if self.queue == "heap":
            self.heap, self.hkey, self.hpos = self._queue[3:]
            self.crec, self.chead, self.cf, self.ci = np.zeros((0, 4)), empty_int, empty, empty_int
        else:
            self.heap, self.hkey, self.hpos = empty_int, empty, empty_int
            self.crec, self.chead, self.cf, self.ci = self._queue[3:]

    @classmethod
    def restore(cls, checkpoint: "Checkpoint", queue: str | None = None) -> "Engine":
        """The engine exactly as saved in ``checkpoint`` (arrays copied into fresh, cache-aligned storage; the event
        queue, of kind ``queue``, rebuilt from the saved keys: the same events follow bit for bit)."""
        self = cls.__new__(cls)
        a = checkpoint.arrays
        self._setup(a["P"].shape[0], checkpoint.params, checkpoint.box, checkpoint.tc, queue)
        for name in ENGINE_ARRAYS:
            if name in _QUEUE_REBUILT:
                continue
            src = a[name]
            if name in _ALIGNED:
                dst = _cache_aligned(src.shape, src.dtype)
                dst[...] = src
            else:
                dst = np.array(src, copy=True)
            setattr(self, name, dst)
        self._queue_arrays()
        self._group()
        mbk.queue_refresh(self._queue)
        return self

    @property
    def vx(self) -> np.ndarray:
        """Engine-unit x velocities (a view into ``P``)."""
        return self.P[:, mbk.P_VX]

    @property
    def vy(self) -> np.ndarray:
        return self.P[:, mbk.P_VY]

    @property
    def ncoll(self) -> np.ndarray:
        """Collisions of each disk (a view into ``Q``)."""
        return self.Q[:, mbk.Q_NCOLL]

    # ------------------------------------------------------------------------------------------- running --
    def run_chunk(self, collisions: int, max_events: int, threshold: float, window: int = 0) -> int:
        """Advance by ``collisions`` collisions at most, with the separation criterion at ``threshold`` (the gap
        threshold, units of R); returns the kernel status code. Runaway guard: at most ``max_events`` events per
        window of ``window`` collisions of the run (``0``: per call)."""
        limits = (float(threshold), int(collisions), int(max_events), int(window))
        return int(mbk.run_chunk(self.counters, self.clock, self._rule, limits, self._grid, self._disks,
                                 self._queue, self._ring))

    # ---------------------------------------------------------------------------------------- observables --
    @property
    def collisions(self) -> int:
        return int(self.counters[mbk.C_COLLISIONS])

    @property
    def tc_elastic(self) -> int:
        """Collisions made elastic by the TC model so far."""
        return int(self.counters[mbk.C_TC_ELASTIC])

    @property
    def scale(self) -> float:
        return float(self.clock[mbk.F_SCALE])

    @property
    def time(self) -> float:
        """Physical time of the last event."""
        return float(self.clock[mbk.F_ORIGIN] + self.clock[mbk.F_NOW] * self.clock[mbk.F_SCALE])

    @property
    def trigger_gap(self) -> float:
        """The gap (units of R) that fired the separation criterion last."""
        return float(self.clock[mbk.F_TRIGGER_GAP])

    @property
    def worst_contact_gap(self) -> float:
        """Largest |contact gap| met at a collision so far (the round-off monitor, units of R)."""
        return float(self.clock[mbk.F_WORST_CONTACT])

    def trigger(self) -> dict:
        """The collision that fired the separation criterion: ``{collision, i, j, gap, time}``."""
        return {"collision": self.collisions - 1, "i": int(self.counters[mbk.C_TRIGGER_I]),
                "j": int(self.counters[mbk.C_TRIGGER_J]), "gap": self.trigger_gap, "time": self.time}

    def counts(self) -> dict:
        """The engine's counters by name (and the velocity scale): the ``count_*`` entries of the summary."""
        c = self.counters
        return {"events": int(c[mbk.C_EVENTS]), "crossings": int(c[mbk.C_CROSSINGS]),
                "invalid_predictions": int(c[mbk.C_INVALID]), "reorigins": int(c[mbk.C_REORIGINS]),
                "rescalings": int(c[mbk.C_RESCALES]), "velocity_scale": self.scale,
                **({"tc_elastic": self.tc_elastic} if self.tc.active else {})}

    def precision_reason(self) -> str:
        """Why the kernel stopped PRECISION_LOST (empty if it did not say)."""
        return _PRECISION_WHY.get(int(self.counters[mbk.C_PRECISION_WHY]), "")

    def velocities(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Physical ``(vx, vy, omega)`` (copies)."""
        sc = self.scale
        w = self.w / sc if self.rotating else self.omega_const.copy()
        return self.vx / sc, self.vy / sc, w

    def temperatures(self) -> tuple[float, float]:
        """``(T_tr, T_rot)`` in physical units."""
        # Sums of squares by numpy, not np.dot: BLAS ddot took ~20 ms per call at N = 16384 on a busy machine
        # (threads; 500x numpy's sum), which made a CLI run, two calls per chunk, 2.5x slower than its engine.
        sc2 = self.scale ** 2
        vx, vy = self.vx, self.vy
        t_tr = float(np.sum(vx * vx) + np.sum(vy * vy)) / (2.0 * self.n) / sc2
        w = self.w if self.rotating else self.omega_const * self.scale
        t_rot = self.params.I * float(np.sum(w * w)) / self.n / sc2
        return t_tr, t_rot

    def energy(self) -> float:
        """Total kinetic energy ``sum |v|^2/2 + I/2 sum w^2`` (physical units)."""
        t_tr, t_rot = self.temperatures()
        return self.n * t_tr + self.n * t_rot / 2.0

    def momentum(self) -> tuple[float, float]:
        sc = self.scale
        return float(np.sum(self.vx)) / sc, float(np.sum(self.vy)) / sc

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Box coordinates of all disks at the time of the last event, wrapped into ``[0, box)``."""
        x = np.empty(self.n)
        y = np.empty(self.n)
        mbk.global_positions(self.clock[mbk.F_NOW], self.s, self.P, self.Q, x, y)
        x = np.mod(x, self.box)
        y = np.mod(y, self.box)
        # np.mod can return box itself for tiny negative inputs
        x[x >= self.box] = 0.0
        y[y >= self.box] = 0.0
        return x, y

    def state(self) -> ManyBodyState:
        x, y = self.positions()
        vx, vy, w = self.velocities()
        return ManyBodyState(x=x, y=y, vx=vx, vy=vy, omega=w, box=self.box, time=self.time)

    def min_gap(self) -> float:
        """Smallest surface gap between any two disks now (negative: overlap)."""
        return float(mbk.min_gap(self.clock[mbk.F_NOW], self.m, self.s, self.P, self.Q, self.head))

    def events(self) -> dict:
        """The recorded collisions (ring buffer) in order: columns of ``events.csv`` (with the TC model also
        ``tc_elastic``, 1 for a collision it made elastic)."""
        valid = self.ev_coll >= 0
        order = np.argsort(self.ev_coll[valid], kind="stable")
        pick = lambda a: a[valid][order]  # noqa: E731
        return {"collision": pick(self.ev_coll), "time": pick(self.ev_time), "i": pick(self.ev_i),
                "j": pick(self.ev_j), "gap_after_previous": pick(self.ev_gap), "own_gap": pick(self.ev_own),
                "u_n": pick(self.ev_un), **({"tc_elastic": pick(self.ev_tc)} if self.tc.active else {})}


_PRECISION_WHY = {mbk.WHY_CONTACT: "a predicted contact was off by more than the contact tolerance",
                  mbk.WHY_ZERO_PROGRESS: "the clock stopped advancing (many zero time steps)",
                  mbk.WHY_NONFINITE: "non-finite or past event times appeared",
                  mbk.WHY_OVERLAP: "a pair left in contact drifted into an overlap beyond the contact tolerance"}


# ============================================================================================ checkpoints ===
@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A saved run: the engine's full state and the driver's (energy samples, false alarms, next sample).

    Restoring it (:func:`~collapsecli.core.many_body.resume`) continues the event sequence bit for bit: the arrays
    are the kernel's own. ``next_sample`` is the collisions per disk of the next planned energy sample.
    """

    params: CollisionParams
    arrays: dict
    box: float
    series: dict
    next_sample: float
    false_alarms: list
    wall_time: float
    tc: TCModel = TCModel()
    extra: dict = None

    @property
    def n(self) -> int:
        return int(self.arrays["P"].shape[0])


def save_checkpoint(path, engine: Engine, series: dict, next_sample: float, false_alarms: list,
                    wall_time: float, extra: dict | None = None) -> None:
    """Write the checkpoint atomically (``np.savez`` through :func:`collapsecli._files.atomic_write`).

    ``extra``: the driver's further state, ``{"meta": json-able dict, "arrays": {name: array}}`` (snapshot
    tables, would-be collapses), saved under ``extra_meta`` and ``extra_<name>``.
    """
    k = min(len(v) for v in series.values())  # an interrupt between two appends leaves unequal lengths
    meta = {"version": CHECKPOINT_VERSION, "n": engine.n, "box": engine.box, "r": engine.params.r,
            "eta": engine.params.eta, "I": engine.params.I, "next_sample": float(next_sample),
            "false_alarms": false_alarms, "wall_time": float(wall_time), "tc": engine.tc.contact_time,
            "tc_tangential": engine.tc.tangential}
    extra = extra or {"meta": {}, "arrays": {}}
    payload = {name: np.ascontiguousarray(getattr(engine, name)) for name in ENGINE_ARRAYS}
    payload.update({f"series_{name}": np.asarray(series[name][:k], dtype=float) for name in SERIES})
    payload.update({f"extra_{name}": np.asarray(v) for name, v in extra["arrays"].items()})
    payload["extra_meta"] = np.array(json.dumps(extra["meta"]))
    meta["digest"] = checkpoint_digest(payload)  # an edit of any saved result is then refused on resume
    payload["meta"] = np.array(json.dumps(meta))
    atomic_write(Path(path), lambda handle: np.savez(handle, **payload), binary=True)


def checkpoint_digest(payload: dict) -> str:
    """sha256 (first 32 hex digits) of a checkpoint's arrays (name, dtype, shape, bytes), ``meta`` left out."""
    digest = hashlib.sha256()
    for name in sorted(k for k in payload if k != "meta"):
        a = np.ascontiguousarray(payload[name])
        digest.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()[:32]


def load_checkpoint(path) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`; :class:`InputFileError` if it is missing or broken."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "no checkpoint to resume from (run once with --out first)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            version = meta.get("version")
            if "digest" in meta and meta["digest"] != checkpoint_digest({k: data[k] for k in data.files}):
                raise InputFileError(path, "its saved results do not match the checkpoint's digest (edited); "
                                           "resume only an unedited checkpoint")
            if version not in READABLE_VERSIONS:
                raise InputFileError(path, f"checkpoint version {version!r}, this version reads "
                                           f"{', '.join(map(str, READABLE_VERSIONS))}")
            arrays = {name: np.array(data[name]) for name in ENGINE_ARRAYS if name in data.files}
            series = {name: list(np.array(data[f"series_{name}"]).tolist()) for name in SERIES
                      if f"series_{name}" in data.files}
            extra_arrays = {name[len("extra_"):]: np.array(data[name]) for name in data.files
                            if name.startswith("extra_") and name != "extra_meta"}
            extra_meta = json.loads(str(data["extra_meta"])) if "extra_meta" in data.files else {}
            if version == 1:  # before the TC model: no TC counter, flags or series (a run without TC)
                arrays["ev_tc"] = np.zeros(arrays["ev_coll"].shape, dtype=np.int8)
                series["tc_elastic"] = [0.0] * len(series["time"])
            missing = [name for name in ENGINE_ARRAYS if name not in arrays] + \
                      [name for name in SERIES if name not in series]
            if missing:
                raise KeyError(missing[0])
    except InputFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, AttributeError, EOFError, zipfile.BadZipFile) as exc:
        # an empty file is an EOFError, a truncated one a BadZipFile: bad input (exit 2), never an interruption
        raise InputFileError(path, f"not a readable checkpoint ({type(exc).__name__}: empty, truncated or not "
                                   "written by collapse)") from None
    try:
        return _checkpoint_from(path, meta, version, arrays, series, extra_meta, extra_arrays)
    except (KeyError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise InputFileError(path, f"not a readable checkpoint ({type(exc).__name__} in its records)") from None


def _checkpoint_from(path, meta, version, arrays, series, extra_meta, extra_arrays) -> Checkpoint:
    """The :class:`Checkpoint` of the arrays and records read by :func:`load_checkpoint`, checked to fit."""
    if arrays["counters"].shape == (mbk.N_COUNTERS - 2,):  # saved before the runaway window was persistent:
        arrays["counters"] = np.append(arrays["counters"], arrays["counters"][mbk.C_EVENTS])  # a fresh window
    if version == 1 and arrays["counters"].shape == (mbk.N_COUNTERS - 1,):
        arrays["counters"] = np.append(arrays["counters"], 0)  # no TC-elastic collisions
    n = int(meta["n"])
    if arrays["P"].shape != (n, 8) or arrays["Q"].shape != (n, 8) or arrays["counters"].shape != (mbk.N_COUNTERS,) \
            or arrays["clock"].shape != (mbk.N_CLOCK,) or arrays["lastp"].shape != (n,):
        raise InputFileError(path, "checkpoint arrays do not fit together (truncated or from another version)")
    series["collisions"] = [int(v) for v in series["collisions"]]
    tc = TCModel(float(meta.get("tc", 0.0)), str(meta.get("tc_tangential", "smooth")))
    return Checkpoint(CollisionParams(float(meta["r"]), float(meta["eta"]), float(meta["I"])), arrays,
                      float(meta["box"]), series, float(meta["next_sample"]), list(meta["false_alarms"]),
                      float(meta["wall_time"]), tc, {"meta": extra_meta, "arrays": extra_arrays})
