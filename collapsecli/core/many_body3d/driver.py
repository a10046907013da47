"""One 3D many-body run: :class:`RunSettings3D` -> :func:`simulate3d` -> :class:`ManyBodyResult3D`.

The run goes in chunks (:func:`collapsecli.core.run.run_chunked`, about ``CHUNK_SECONDS`` of kernel time each);
every chunk ends at the next planned energy sample or snapshot, and the kernel's decisions read only its
persistent arrays, so the event sequence does not depend on how the run is cut: a run resumed from its checkpoint
continues bit for bit. Energy samples fall at fixed collision counts (every 0.5 collisions per sphere, then 1%
apart, as in 2D).

Collapse: the separation criterion (float64, the kernel's) fires when right after a collision the next colliding
pair's gap right after the previous collision is below ``gap_threshold``. With ``verify`` (the default) every
trigger is verified by continuing **the whole cube** in double-double (:func:`~collapsecli.core.many_body3d.
whole_box.run_box3d`, the 2D floor rule) from the float64 state right before the first collision of its descent
below RESOLVED_GAP (an exact replay from the engine copy kept at the start of the chunk before the trigger's):
``real`` stops the run ("verified collapse"); ``false_alarm`` splices - the run goes on from the double-double
state rounded once to float64 (a new engine; the collision count continues along the verified trajectory); an
``undecided`` trigger (a work cap) is recorded and the run goes on from the double-double state too, unless
double-double lost precision (then the run stops, undecided). Without ``verify`` the verdict is the criterion's,
"criterion collapse (float64 separation test, unverified)". With the TC model a trigger is recorded and the run
goes on to its caps (not verified).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Optional

import numpy as np

from collapsecli.core.errors import ParameterError
from collapsecli.core.many_body.tc import DEFAULT_TC_TANGENTIAL, TCModel
from collapsecli.core.many_body.verify.constants import RESOLVED_GAP, VERDICT_WORDS
from collapsecli.core.many_body3d import whole_box as wb
from collapsecli.core.many_body3d.analysis import CollapseLine3D, collapse_line3d
from collapsecli.core.many_body3d.engine import (ENGINE_ARRAYS, PRECISION_WHY, Engine3D, load_checkpoint3d,
                                                 save_checkpoint3d)
from collapsecli.core.many_body3d.kinetic import (asymptotic_ratio3d, enskog_collision_frequency3d,
                                                  expected_crossings_per_collision3d, homogeneous_cooling3d)
from collapsecli.core.many_body3d.scene import SphereState
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import DD_GAP_LIMIT
from collapsecli.core.run import Progress, Status, run_chunked
from collapsecli.kernels import many_body3d as k3
from collapsecli.kernels import status as codes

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
#: The verdict words of a 3D run: the verified ones (the 2D words), and the criterion's alone (--no-verify, TC).
CRITERION_COLLAPSE = "criterion collapse (float64 separation test, unverified)"
NO_COLLAPSE = "no collapse"
VERIFIED_COLLAPSE = VERDICT_WORDS["real"]
UNDECIDED = VERDICT_WORDS["undecided"]
#: Verified triggers kept in full in the result (later ones are counted only).
KEEP_TRIGGERS = 20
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
    verify: bool = True
    verify_gap: float = wb.DEFAULT_VERIFY_GAP
    verify_collisions_per_sphere: float = wb.DEFAULT_BOX_COLLISIONS_PER_SPHERE

    def __post_init__(self):
        check_range("gap_threshold", self.gap_threshold, MIN_THRESHOLD, 1.0)
        check_range("verify_gap", self.verify_gap, DD_GAP_LIMIT, self.gap_threshold, hi_open=True)
        check_range("verify_collisions_per_sphere", self.verify_collisions_per_sphere, 0.0, None, lo_open=True)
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
    verification: Optional[dict] = None
    verified_triggers: tuple = ()
    verdict_counts: dict = None

    @property
    def verified(self) -> bool:
        return self.verification is not None and self.verification["verdict"] == "real"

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
        v = self.verification
        counts = self.verdict_counts or {}
        out = {"dim": 3, "status": self.status, "verdict": self.verdict, "verified": self.verified,
               "verification": ("off: the verdict is the float64 criterion's" if not self.settings.verify
                                else "off with --tc: triggers are recorded, not verified" if self.settings.tc > 0
                                else "none: no trigger" if v is None else VERDICT_WORDS[v["verdict"]]),
               "verified_verdict": None if v is None else v["verdict"],
               "criterion_verdict": CRITERION_COLLAPSE if (self.trigger is not None or counts.get("false_alarm")
                                                            or counts.get("undecided")) else NO_COLLAPSE,
               "false_alarms": counts.get("false_alarm", 0), "undecided_triggers": counts.get("undecided", 0),
               "splices": counts.get("splices", 0),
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
        if v is not None:
            out.update({f"verify_{k}": x for k, x in v.items() if k != "verdict"})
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
        self.verifying = settings.verify and settings.tc == 0
        self.copies: list = []  # engine copies at the starts of the last two chunks: (collisions, arrays)
        self.verified = list(d.get("verified_triggers", []))  # the verified triggers (the first KEEP_TRIGGERS)
        self.verdicts = {"real": 0, "false_alarm": 0, "undecided": 0, "splices": 0, **d.get("verdicts", {})}
        self.verification = None  # the last trigger's verification
        self.stop = None  # 'verified' or 'undecided' (precision lost in double-double): the run ends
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

    def _keep_copy(self) -> None:
        e = self.engine
        if self.copies and self.copies[-1][0] == e.collisions:
            return
        self.copies = self.copies[-1:] + [(e.collisions, {k: np.array(getattr(e, k), copy=True)
                                                          for k in ENGINE_ARRAYS})]

    def _restored(self, copy) -> Engine3D:
        e = self.engine
        return Engine3D.restore(copy[1], e.params, e.box, e.tc)

    def step(self, budget: int) -> tuple:
        if self.verifying:
            self._keep_copy()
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
            elif self.verifying:
                code = self._verify(trig)
                e = self.engine
            else:
                self.trigger = trig
                self._sample()
        if self.checkpoint is not None and time.perf_counter() - self.last_save > CHECKPOINT_INTERVAL:
            self.save()
        return code, e.collisions - start

    def _verify(self, trig: dict) -> int:
        """Verify the trigger ``trig`` in the whole cube (module doc); returns the status code for the run (0: it
        goes on from the spliced engine)."""
        e = self.engine
        copy = self.copies[0]
        first = copy[0]
        # the first collision of the descent below RESOLVED_GAP since the copy (a scratch run stops right after it)
        scratch = self._restored(copy)
        scratch.run_chunk(trig["collision"] + 1 - first, 10 ** 15, RESOLVED_GAP, self.window)
        start = min(scratch.collisions - 1, trig["collision"])
        _check_replay(e.events(), scratch.events(), start)
        replay = self._restored(copy)
        if start > first:
            code = replay.run_chunk(start - first, 10 ** 15, 0.0, self.window)
            if replay.collisions != start:
                raise RuntimeError(f"the replay stopped at collision {replay.collisions} (code {code}), not {start}")
        state = replay.state()
        ring = e.events()
        deep = (ring["collision"] >= start) & (ring["gap_after_previous"] < RESOLVED_GAP)
        cascade = sorted({trig["i"], trig["j"], *ring["i"][deep].tolist(), *ring["j"][deep].tolist()})
        cap = max(1, int(self.settings.verify_collisions_per_sphere * self.n))
        began = time.perf_counter()  # reported only: no decision reads the clock
        run = wb.run_box3d(state, trig["i"], e.params, cascade=cascade, verify_gap=self.settings.verify_gap,
                           trigger_time=trig["time"] - state.time, max_collisions=cap,
                           lastp=replay.lastp.copy())
        record = {"verdict": run.verdict, "status": run.status, "collision": trig["collision"],
                  "i": trig["i"], "j": trig["j"], "criterion_gap": trig["gap"], "start_collision": start,
                  "box_collisions": len(run.gaps), "cap_collisions": cap, "min_gap": run.min_gap,
                  "watched": run.watched, "input_moves": run.counts.get("input_moves", 0),
                  "reason": _reason(run, cap), "seconds": time.perf_counter() - began}
        self.verification = record
        self.verdicts[run.verdict] += 1
        if len(self.verified) < KEEP_TRIGGERS:
            self.verified.append(record)
        if run.verdict == "real":
            self.trigger, self.stop = trig, "verified"
            self._sample()
            return int(codes.COLLAPSED)
        if run.status == "precision_lost":
            self.trigger, self.stop = trig, "undecided"
            self._sample()
            return int(codes.COLLAPSED)
        self._splice(run.state, start + len(run.gaps), replay)
        return 0

    def _splice(self, state: SphereState, collisions: int, replay: Engine3D) -> None:
        """Continue from ``state`` (the double-double state rounded once): a new engine, its collision count set to
        the verified trajectory's, its counters carried over; energy samples past that count are dropped."""
        old = self.engine
        new = Engine3D(state, old.params, ring=old.ev_coll.size, rescale=self.settings.rescale, tc=old.tc)
        new.counters[:] = old.counters
        new.counters[k3.C_COLLISIONS] = collisions
        self.engine = new
        self.verdicts["splices"] += 1
        keep = [k for k, c in enumerate(self.series["collisions"]) if c <= collisions]
        for name in SERIES:
            self.series[name] = [self.series[name][k] for k in keep]
        self.copies = []
        self._sample()

    def driver_state(self) -> dict:
        return {"next_sample": self.next_sample, "snapshots_done": self.snap_done, "passed_triggers": self.passed,
                "verified_triggers": self.verified, "verdicts": self.verdicts,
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
        t_tr, t_rot = run.engine.temperatures()
        return Progress("collisions", run.engine.collisions, min(caps), "coll", elapsed,
                        {"collisions_per_particle": 2.0 * run.engine.collisions / n, "t_tr": t_tr, "t_rot": t_rot})

    outcome = run_chunked(run.step, cap=remaining, chunk=run.window, max_wall=settings.max_wall_time,
                          observer=observer, report=report if observer else None,
                          target_seconds=None if settings.chunk_collisions else CHUNK_SECONDS)
    status = outcome.status if remaining > 0 else Status.MAX_COLLISIONS
    engine = run.engine  # a splice replaces the engine
    if run.series["collisions"][-1] != engine.collisions:
        run._sample()
    if checkpoint is not None:
        run.save()
    wall = run.wall_before + time.perf_counter() - run.started
    if not run.verifying:
        verdict = CRITERION_COLLAPSE if run.trigger is not None else NO_COLLAPSE
    else:
        # a run that passed undecided triggers (work caps) and found no verified collapse is undecided, not "no
        # collapse": one of them may have been a collapse
        verdict = {"verified": VERIFIED_COLLAPSE, "undecided": UNDECIDED}.get(
            run.stop, UNDECIDED if run.verdicts["undecided"] else NO_COLLAPSE)
    message = _message(status, engine, run, settings)
    events = engine.events()
    state = engine.state()
    line = collapse_line3d(state, events)
    return ManyBodyResult3D(params, settings, status.value, message, verdict, engine.collisions, engine.time,
                            {k: np.asarray(v) for k, v in run.series.items()}, state, events, run.trigger,
                            run.passed, line, engine.counts(), wall, run.snap_states,
                            float(engine.clock[k3.F_WORST_CONTACT]), run.verification, tuple(run.verified),
                            dict(run.verdicts) if run.verifying else None)


def _message(status: Status, engine: Engine3D, run: _Run, settings: RunSettings3D) -> str:
    cpp = 2.0 * engine.collisions / engine.n
    if status is Status.COLLAPSED and run.verifying:
        t, v = run.trigger, run.verification
        head = "a verified collapse" if run.stop == "verified" else "undecided"
        return (f"{head}: the criterion fired at collision {t['collision']:,} (spheres {t['i']} and {t['j']}, gap "
                f"{t['gap']:.3g}); {v['reason']}; false alarms passed before it: {run.verdicts['false_alarm']}")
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
    passed = ""
    if run.verifying and (run.verdicts["false_alarm"] or run.verdicts["undecided"]):
        passed = (f"; verified false alarms passed: {run.verdicts['false_alarm']}, undecided triggers: "
                  f"{run.verdicts['undecided']}")
    return f"{status.message} after {engine.collisions:,} collisions ({cpp:.6g} per sphere){passed}"


def _check_replay(run_ring: dict, replay_ring: dict, collision: int) -> None:
    """The replay must be the run's own sequence bit for bit: collision ``collision`` (if both rings hold it) has
    the same pair and time in both, else RuntimeError (a replay that is not exact would verify another
    trajectory)."""
    def row(ring):
        k = np.flatnonzero(ring["collision"] == collision)
        return None if k.size == 0 else (int(ring["i"][k[0]]), int(ring["j"][k[0]]), float(ring["time"][k[0]]))

    a, b = row(run_ring), row(replay_ring)
    if a is not None and b is not None and a != b:
        raise RuntimeError(f"the replay differs from the run at collision {collision}: {b} against {a}")


def _reason(run: wb.BoxRun3D, cap: int) -> str:
    """One sentence on the whole cube's verdict (the 2D wording)."""
    k = len(run.gaps)
    if run.status == "settled":
        return (f"the cascade reached {run.settled_at:.3g} after {k:,} collisions of the whole cube in "
                f"double-double, settled at {run.per_decade:.3g} collisions per decade of gap")
    if run.status == "floor":
        how = ("until double-double no longer resolved its gaps" if run.below_floor else
               f"without stalling ({run.per_decade:.3g} collisions per decade)" if run.steady else
               f"with its relative motion stopped (opening to {RESOLVED_GAP:g} takes {run.opening_time:.3g}, longer "
               f"than the mean free time {run.free_time:.3g})")
        return (f"the cascade went on to the double-double floor (deepest {run.settled_at:.3g}) after {k:,} "
                f"collisions of the whole cube {how}")
    if run.status == "resolved":
        return (f"the cascade was resolved again after {k:,} collisions of the whole cube, at a deepest gap of "
                f"{run.min_gap:.3g}; the run goes on from that state")
    what = {"max_collisions": f"the work cap of {cap:,} collisions of the whole cube",
            "max_events": "the cap on events per allowed collision", "precision_lost": "double-double lost "
            "precision before the floor", "flew_apart": "no sphere has an event"}[run.status]
    return f"undecided: {what} (deepest gap {run.min_gap:.3g})"
