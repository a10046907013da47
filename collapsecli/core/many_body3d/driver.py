"""One 3D many-body run: :class:`RunSettings3D` -> :func:`simulate3d` -> :class:`ManyBodyResult3D`.

The run goes in chunks (:func:`collapsecli.core.run.run_chunked`, about ``CHUNK_SECONDS`` of kernel time each);
every chunk ends at the next planned energy sample or snapshot, and the kernel's decisions read only its
persistent arrays, so the event sequence does not depend on how the run is cut: a run resumed from its checkpoint
continues bit for bit. Energy samples fall at fixed collision counts (every 0.5 collisions per sphere, then 1%
apart, as in 2D).

Collapse: the separation criterion (float64, the kernel's): right after a collision the next colliding pair's gap
right after the previous collision is below ``gap_threshold``. **Its verdict is the criterion's and it is not
verified**: the 3D double-double continuation of the whole box (the 2D verification) is not built, so a 3D
collapse is reported as "criterion collapse (float64 separation test, unverified)", never "confirmed" or
"verified". With the TC model a trigger is recorded and the run goes on to its caps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from collapsecli.core.errors import ParameterError
from collapsecli.core.many_body.tc import DEFAULT_TC_TANGENTIAL, TCModel
from collapsecli.core.many_body3d.analysis import CollapseLine3D, collapse_line3d
from collapsecli.core.many_body3d.engine import (PRECISION_WHY, Engine3D, load_checkpoint3d,
                                                 save_checkpoint3d)
from collapsecli.core.many_body3d.kinetic import (asymptotic_ratio3d, enskog_collision_frequency3d,
                                                  expected_crossings_per_collision3d, homogeneous_cooling3d)
from collapsecli.core.many_body3d.scene import SphereState
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.run import Progress, Status, run_chunked
from collapsecli.kernels import many_body3d as k3

#: Wall seconds of kernel work per chunk (progress and interruption stay responsive; Python's share is small).
CHUNK_SECONDS = 0.15
#: Energy samples: every SAMPLE_STEP collisions per sphere early on, then SAMPLE_GROWTH apart.
SAMPLE_STEP = 0.5
SAMPLE_GROWTH = 1.01
#: Wall seconds between checkpoints (one more at every stop).
CHECKPOINT_INTERVAL = 30.0
#: Runaway guard: at most this many times the crossings per collision of a homogeneous gas, per window.
RUNAWAY_FACTOR = 100.0
#: Smallest runaway-guard window (collisions); the window is N/4 collisions otherwise (as in 2D).
MIN_WINDOW = 256
#: Default and smallest separation threshold (units of R): float64 follows a collapse to gaps of ~1e-14.
DEFAULT_THRESHOLD = 1e-12
MIN_THRESHOLD = 1e-14
#: The verdict words of a 3D run (no verification exists in 3D yet).
CRITERION_COLLAPSE = "criterion collapse (float64 separation test, unverified)"
NO_COLLAPSE = "no collapse"
#: Columns of energy.csv.
SERIES = ("time", "collisions", "collisions_per_particle", "t_tr", "t_rot", "ratio", "tc_elastic")
#: Columns of snapshot_states.csv (beside ``cpp`` and ``time``).
STATE_COLUMNS = ("x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz")


@dataclass(frozen=True)
class RunSettings3D:
    """How long and how a 3D run goes: caps (collisions, collisions per sphere, wall seconds), the separation
    threshold, the recorded collisions, rescaling, the TC model, the snapshots (collisions per sphere)."""

    gap_threshold: float = DEFAULT_THRESHOLD
    max_collisions: Optional[int] = None
    max_collisions_per_particle: Optional[float] = 1e5
    max_wall_time: Optional[float] = None
    keep_events: int = 1000
    rescale: bool = True
    tc: float = 0.0
    tc_tangential: str = DEFAULT_TC_TANGENTIAL
    snapshots: tuple = ()
    chunk_collisions: Optional[int] = None

    def __post_init__(self):
        check_range("gap_threshold", self.gap_threshold, MIN_THRESHOLD, 1.0)
        if self.max_collisions is not None:
            check_range("max_collisions", self.max_collisions, 1, 10 ** 15)
        if self.max_collisions_per_particle is not None:
            check_range("max_cpp", self.max_collisions_per_particle, 0.0, None, lo_open=True)
        if self.max_wall_time is not None:
            check_range("max_wall", self.max_wall_time, 0.0, None, lo_open=True)
        check_range("events", self.keep_events, 1, 10 ** 7)
        for c in self.snapshots:
            check_range("snapshots", c, 0.0, self.max_collisions_per_particle, lo_open=True)
        TCModel(self.tc, self.tc_tangential)

    @property
    def tc_model(self) -> TCModel:
        return TCModel(self.tc, self.tc_tangential)


@dataclass(frozen=True, eq=False)
class ManyBodyResult3D:
    """A finished (or stopped) 3D run: status and message, the energy series, final state, recorded collisions,
    the trigger (None without one), the collapse line, counters and the snapshots ``[(cpp, SphereState)]``."""

    params: CollisionParams
    settings: RunSettings3D
    status: str
    message: str
    verdict: str
    collisions: int
    time: float
    energy: dict
    state: SphereState
    events: dict
    trigger: Optional[dict]
    passed_triggers: list
    line: CollapseLine3D
    counts: dict
    wall_time: float
    snapshots: list
    worst_contact_gap: float

    @property
    def n(self) -> int:
        return self.state.n

    @property
    def box(self) -> float:
        return self.state.box

    @property
    def nu(self) -> float:
        return self.state.nu

    @property
    def collisions_per_particle(self) -> float:
        return 2.0 * self.collisions / self.n

    @property
    def collisions_per_second(self) -> float:
        return self.collisions / self.wall_time if self.wall_time > 0 else math.nan

    @property
    def cooling_reference(self) -> dict:
        """The homogeneous cooling law (Enskog-CS rate, Huthmann-Zippelius) from the first sample on."""
        e = self.energy
        t = np.asarray(e["time"], dtype=float)
        if t.size == 0:
            return {"time": t, "t_tr": t, "t_rot": t}
        tt, tr = homogeneous_cooling3d(self.params, self.nu, float(e["t_tr"][0]), float(e["t_rot"][0]), t - t[0])
        return {"time": t, "t_tr": tt, "t_rot": tr}

    def tables(self) -> dict:
        ref = self.cooling_reference
        energy = {**self.energy, "t_tr_homogeneous": ref["t_tr"], "t_rot_homogeneous": ref["t_rot"]}
        out = {"energy.csv": energy, "events.csv": self.events, "state.csv": self.state.columns()}
        if self.snapshots:
            rows = {"cpp": [], "time": [], **{c: [] for c in STATE_COLUMNS}}
            for cpp, s in self.snapshots:
                cols = s.columns()
                rows["cpp"].extend([cpp] * s.n)
                rows["time"].extend([s.time] * s.n)
                for c in STATE_COLUMNS:
                    rows[c].extend(cols[c].tolist())
            out["snapshot_states.csv"] = {k: np.asarray(v) for k, v in rows.items()}
        return out

    def summary(self) -> dict:
        t_tr, t_rot = (float(self.energy["t_tr"][-1]), float(self.energy["t_rot"][-1])) if len(
            self.energy["t_tr"]) else (math.nan, math.nan)
        out = {"dim": 3, "status": self.status, "verdict": self.verdict,
               "verified": False, "verification": "not built in 3D: the verdict is the float64 criterion's",
               "n": self.n, "box_side": self.box, "nu": self.nu, "r": self.params.r, "eta": self.params.eta,
               "I": self.params.I, "collisions": self.collisions,
               "collisions_per_particle": self.collisions_per_particle, "time": self.time, "t_tr": t_tr,
               "t_rot": t_rot, "ratio": t_rot / t_tr if t_tr > 0 else math.nan,
               "ratio_hcs_theory": asymptotic_ratio3d(self.params),
               "enskog_frequency_now": enskog_collision_frequency3d(self.nu, t_tr) if t_tr > 0 else math.nan,
               "worst_contact_gap": self.worst_contact_gap, "wall_time_s": self.wall_time,
               "collisions_per_second": self.collisions_per_second,
               "passed_triggers": len(self.passed_triggers), "tc": self.settings.tc,
               **{f"count_{k}": v for k, v in self.counts.items()}, **self.line.summary()}
        if self.trigger is not None:
            out.update({f"trigger_{k}": v for k, v in self.trigger.items()})
        return out


def _next_sample(cpp: float) -> float:
    return max(cpp + SAMPLE_STEP, cpp * SAMPLE_GROWTH)


class _Run:
    """The driver's state between chunks (what the checkpoint saves beside the engine)."""

    def __init__(self, engine: Engine3D, settings: RunSettings3D, checkpoint, driver: Optional[dict],
                 series: Optional[dict]):
        self.engine = engine
        self.settings = settings
        self.checkpoint = checkpoint
        self.n = engine.n
        self.series = series or {name: [] for name in SERIES}
        d = driver or {}
        self.next_sample = float(d.get("next_sample", 0.0))
        self.snap_done = [float(c) for c in d.get("snapshots_done", [])]
        self.passed = list(d.get("passed_triggers", []))
        self.wall_before = float(d.get("wall_time", 0.0))
        self.snap_states: list = []
        self.trigger = None
        self.window = settings.chunk_collisions or max(MIN_WINDOW, self.n // 4)
        expected = expected_crossings_per_collision3d(engine.box ** -3 * self.n * 4 * math.pi / 3, engine.s)
        self.max_events = int(self.window * (2.0 + RUNAWAY_FACTOR * expected) + 10 * self.n)
        self.last_save = time.perf_counter()
        self.started = time.perf_counter()
        if not self.series["time"]:
            self._sample()

    def _sample(self) -> None:
        e = self.engine
        t_tr, t_rot = e.temperatures()
        c = e.collisions
        for name, v in zip(SERIES, (e.time, c, 2.0 * c / self.n, t_tr, t_rot, t_rot / t_tr if t_tr > 0 else math.nan,
                                    int(e.counters[k3.C_TC_ELASTIC]))):
            self.series[name].append(float(v))
        self.next_sample = _next_sample(2.0 * c / self.n)

    def _stops(self) -> list:
        """Collision counts where the current chunk must end: the next sample and the next snapshot."""
        stops = [int(math.ceil(self.next_sample * self.n / 2.0))]
        pending = [c for c in self.settings.snapshots if c not in self.snap_done]
        if pending:
            stops.append(int(math.ceil(min(pending) * self.n / 2.0)))
        return stops

    def step(self, budget: int) -> tuple:
        e = self.engine
        start = e.collisions
        todo = max(1, min([budget] + [s - start for s in self._stops() if s > start]))
        code = e.run_chunk(todo, self.max_events, self.settings.gap_threshold, self.window)
        status = Status.from_code(code)
        if e.collisions >= int(math.ceil(self.next_sample * self.n / 2.0)):
            self._sample()
        for c in self.settings.snapshots:
            if c not in self.snap_done and e.collisions >= math.ceil(c * self.n / 2.0):
                self.snap_done.append(c)
                self.snap_states.append((c, e.state()))
        if status is Status.COLLAPSED:
            trig = {"collision": e.collisions - 1, "i": int(e.counters[k3.C_TRIGGER_I]),
                    "j": int(e.counters[k3.C_TRIGGER_J]), "gap": float(e.clock[k3.F_TRIGGER_GAP]),
                    "time": e.time}
            if self.settings.tc > 0:
                self.passed.append(trig)  # TC: the run goes on through collapse
                code = 0
            else:
                self.trigger = trig
                self._sample()
        if self.checkpoint is not None and time.perf_counter() - self.last_save > CHECKPOINT_INTERVAL:
            self.save()
        return code, e.collisions - start

    def driver_state(self) -> dict:
        return {"next_sample": self.next_sample, "snapshots_done": self.snap_done, "passed_triggers": self.passed,
                "wall_time": self.wall_before + time.perf_counter() - self.started}

    def save(self) -> None:
        save_checkpoint3d(self.checkpoint, self.engine, self.driver_state(), self.series)
        self.last_save = time.perf_counter()


def simulate3d(params: Optional[CollisionParams], scene: Optional[SphereState], settings: RunSettings3D, *,
               observer=None, checkpoint=None, resume_from=None) -> ManyBodyResult3D:
    """Run N rough inelastic spheres from ``scene`` (or continue the checkpoint ``resume_from``, bit for bit) until
    a cap, the separation criterion (without TC), a precision loss, a runaway or an interruption.

    ``resume_from``: a checkpoint's path, or what :func:`load_checkpoint3d` read from it.
    ``checkpoint``: a path written every :data:`CHECKPOINT_INTERVAL` seconds and at the end. Caps count from the
    run's start (a resumed run continues to the same totals). Snapshots taken before a resume are not carried:
    only those after it are in the result.
    """
    if resume_from is not None:
        engine, driver, series = resume_from if isinstance(resume_from, tuple) else load_checkpoint3d(resume_from)
        params = engine.params
        if settings.tc != engine.tc.contact_time and settings.tc != 0.0:
            raise ParameterError("tc", settings.tc, "the checkpoint's value", "a resumed run keeps its TC model")
        settings = replace(settings, tc=engine.tc.contact_time, tc_tangential=engine.tc.tangential)
    else:
        if scene is None or params is None:
            raise ValueError("simulate3d needs params and a scene, or resume_from")
        engine = Engine3D(scene, params, ring=settings.keep_events, rescale=settings.rescale, tc=settings.tc_model)
        driver, series = None, None
    run = _Run(engine, settings, checkpoint, driver, series)
    n = engine.n
    caps = [10 ** 15]
    if settings.max_collisions is not None:
        caps.append(int(settings.max_collisions))
    if settings.max_collisions_per_particle is not None:
        caps.append(int(math.ceil(settings.max_collisions_per_particle * n / 2.0)))
    remaining = max(0, min(caps) - engine.collisions)

    def report(done, elapsed):
        t_tr, t_rot = engine.temperatures()
        return Progress("collisions", engine.collisions, min(caps), "coll", elapsed,
                        {"collisions_per_particle": 2.0 * engine.collisions / n, "t_tr": t_tr, "t_rot": t_rot})

    outcome = run_chunked(run.step, cap=remaining, chunk=run.window, max_wall=settings.max_wall_time,
                          observer=observer, report=report if observer else None,
                          target_seconds=None if settings.chunk_collisions else CHUNK_SECONDS)
    status = outcome.status if remaining > 0 else Status.MAX_COLLISIONS
    if run.series["collisions"][-1] != engine.collisions:
        run._sample()
    if checkpoint is not None:
        run.save()
    wall = run.wall_before + time.perf_counter() - run.started
    verdict = CRITERION_COLLAPSE if run.trigger is not None else NO_COLLAPSE
    message = _message(status, engine, run, settings)
    events = engine.events()
    state = engine.state()
    line = collapse_line3d(state, events)
    return ManyBodyResult3D(params, settings, status.value, message, verdict, engine.collisions, engine.time,
                            {k: np.asarray(v) for k, v in run.series.items()}, state, events, run.trigger,
                            run.passed, line, engine.counts(), wall, run.snap_states,
                            float(engine.clock[k3.F_WORST_CONTACT]))


def _message(status: Status, engine: Engine3D, run: _Run, settings: RunSettings3D) -> str:
    cpp = 2.0 * engine.collisions / engine.n
    if status is Status.COLLAPSED:
        t = run.trigger
        return (f"the separation criterion fired at collision {t['collision']:,} (spheres {t['i']} and {t['j']}, gap "
                f"{t['gap']:.3g} < {settings.gap_threshold:g}): a criterion collapse, not verified (3D has no "
                "extended-precision verification yet)")
    if status is Status.PRECISION_LOST:
        return f"precision lost after {engine.collisions:,} collisions: " + \
            PRECISION_WHY.get(int(engine.counters[k3.C_PRECISION_WHY]), "")
    if status is Status.MAX_EVENTS:
        return (f"runaway guard: {run.max_events:,} events within one window of {run.window:,} collisions "
                f"(a cluster drifting through cells without colliding) after {engine.collisions:,} collisions")
    return f"{status.message} after {engine.collisions:,} collisions ({cpp:.6g} per sphere)"
