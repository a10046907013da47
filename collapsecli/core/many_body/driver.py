"""The many-body run: :class:`RunSettings`, the chunked driver :func:`simulate` (with an observer, the energy
series, the confirmation of triggers and the checkpoint) and :func:`resume`, and :class:`ManyBodyResult`, which owns
its output tables and summary.

Chunks: the kernel is called for a budget of collisions and returns to Python, which samples the energy series,
reports progress, judges a raw trigger and checkpoints. The budget is sized by wall time (about
:data:`CHUNK_SECONDS` per call; :func:`collapsecli.core.run.run_chunked`) and every chunk ends at the next planned
energy sample, so the samples sit at fixed collision counts: the event sequence, the final state and the energy
series do not depend on how the run is cut into chunks.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import InitVar, dataclass
from functools import cached_property
from typing import Callable, Optional

import numpy as np

from collapsecli.core.many_body.analysis import (LAST_COLLISIONS, CollapseLine, Confirmation, collapse_line,
                                                 confirm_trigger)
from collapsecli.core.many_body.engine import (CHECKPOINT_INTERVAL, SERIES, Checkpoint, Engine, load_checkpoint,
                                               save_checkpoint)
from collapsecli.core.many_body.kinetic import (RUNAWAY_FACTOR, asymptotic_ratio, cooling_per_collision_series,
                                                cooling_reference, expected_crossings_per_collision, haff_law,
                                                runaway_event_cap)
from collapsecli.core.many_body.scene import ManyBodyState
from collapsecli.core.many_body.structure import CLUSTER_GAP, measure, snapshot_tables, snapshots_from_tables
from collapsecli.core.many_body.tc import DEFAULT_TC_TANGENTIAL, TCModel
from collapsecli.core.many_body.verify import (DEFAULT_VERIFY_GAP, PASSED_VERIFY_MAX, TC_VERIFY_MAX,
                                               LOOKBACK, ClusterVerification, SnapshotKeeper,
                                               VerificationStopped, cascade_disks, check_verify_gap,
                                               verify_trigger_spliced)
from collapsecli.kernels import many_body as mbk
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams, check_range
from collapsecli.core.precision import FLOAT64_THRESHOLD
from collapsecli.core.run import Progress, Status, run_chunked

#: Default separation threshold of the criterion (units of R), the paper's 1e-12.
DEFAULT_THRESHOLD = FLOAT64_THRESHOLD
#: Smallest threshold offered: float64 follows a collapse down to gaps of about 1e-14 (DESIGN.md section 4);
#: the cell-local positions of this engine resolve ~4e-16, so below 1e-14 the criterion would test round-off.
MIN_THRESHOLD = 1e-14
#: Largest ``--events`` (ring buffer of recorded collisions, 7 x 8 + 1 bytes each): 10^7 is 570 MB.
MAX_KEEP_EVENTS = 10 ** 7
#: Largest ``--max-collisions``: far beyond any run that ends in a lifetime (10^15 collisions at 10^6 / s are
#: 30 years) and well inside int64.
MAX_COLLISIONS_CAP = 10 ** 15
#: Wall seconds one kernel call aims at when the chunk size is not set: long enough that the Python work per
#: chunk (samples, progress, checks) costs well below 1% of the run, short enough for a live progress bar and a
#: prompt stop on Ctrl-C (a kernel call is not interruptible).
CHUNK_SECONDS = 0.15
#: First chunk and runaway-guard window (the fixed chunk of earlier versions): half a collision per disk, at least
#: this many.
MIN_FIRST_CHUNK = 256
#: Runaway guard of a small box (at most SMALL_BOX_CELLS cells per side: N <~ 128 at nu = 0.22): the homogeneous
#: crossings per collision hold only while the gas is homogeneous, and a small inelastic gas soon moves in lanes
#: with ~50 box traversals per disk per collision (measured for N = 3..64 at the defaults: every run then ends in
#: lost precision as it freezes, ~250 collisions per disk). Such a box costs little per event, so its guard allows
#: SMALL_BOX_TRAVERSALS traversals of the box by every disk per collision (issue 16 class 7).
SMALL_BOX_CELLS = 24
SMALL_BOX_TRAVERSALS = 200
#: Energy samples: every SAMPLE_STEP collisions per disk early on, then SAMPLE_GROWTH apart (about 1%).
SAMPLE_STEP = 0.5
SAMPLE_GROWTH = 1.01
#: Would-be collapses of a run with the TC model (confirmed triggers, passed over) kept in full (trigger and
#: confirmation) in the result and the checkpoint; later ones are only counted (a run through clusters can have
#: very many).
WOULD_BE_KEEP = 100
#: Triggers a run goes on past (criterion false alarms, verified false alarms, undecided ones): the first
#: PASSED_KEEP are kept in full (trigger, criterion, verdict), later ones only counted by verdict.
PASSED_KEEP = 100
#: Verifications of one run at most; later triggers are recorded 'unverified' and counted, and make the run's
#: verdict 'undecided' (a trigger nobody verified may have been a collapse). A work cap, like the others. Every
#: trigger is verified (the whole box takes ~0.1 s per trigger at N = 1024; the criterion's confirmation misses
#: real collapses, so an unconfirmed trigger left unverified could hide one); only with the TC model (the
#: isolated cluster, slower) are unconfirmed triggers verified just up to PASSED_VERIFY_MAX. A Sec. V run (1024
#: disks, 2000 collisions per disk, r = 0.7) meets a few hundred triggers at most.
MAX_VERIFICATIONS = 1000
#: Run verdicts (``ManyBodyResult.verdict``): with the verification the verified outcome, without it the
#: criterion's.
VERIFIED_COLLAPSE, NO_COLLAPSE, UNDECIDED = "verified collapse", "no collapse", "undecided"
CONFIRMED_COLLAPSE, CRITERION_FALSE_ALARM = "confirmed collapse", "false alarm"


#: Above this many disks the final state is written as ``state.npz`` (float64 arrays x, y, vx, vy, omega, read by
#: ``numpy.load`` and by ``--state``) instead of ``state.csv``: 10^6 disks make ~90 MB of CSV text, seconds to
#: format and write, against ~40 MB and a fraction of a second in binary.
STATE_CSV_MAX_N = 100_000


@dataclass(frozen=True)
class RunSettings:
    """How a many-body run is carried out and when it stops.

    gap_threshold:      separation criterion (units of R), default 1e-12, at least MIN_THRESHOLD = 1e-14
                        (``threshold=`` is accepted as its earlier name);
    max_collisions:     cap on collisions, 1 <= max_collisions <= 10^15 (None: no cap);
    max_collisions_per_particle: cap on 2 C / N, > 0 (None: no cap);
    max_wall_time:      cap in seconds of wall time (None: none);
    chunk_collisions:   collisions per kernel call and per runaway-guard window (None: calls sized by wall time,
                        about CHUNK_SECONDS each, and windows of N/4 collisions, at least 256); results do not
                        depend on how the calls are cut;
    max_events_per_chunk: event cap of one window (None: :func:`runaway_event_cap`: RUNAWAY_FACTOR times the cell
                        crossings per collision a homogeneous gas at this density has), the guard against runaway
                        crossings (a cluster drifting as a block);
    keep_events:        collisions kept in the ring buffer (events.csv), 200 <= keep_events <= 10^7;
    rescale:            rescale velocities of a cooling system by powers of two (exact; recorded);
    stop_on_false_alarm: criterion only (``verify`` off): stop at an unconfirmed trigger too (default: record it
                        and go on);
    tc:                 the TC model's contact duration t_c >= 0 (physical time in run units; 0: the plain model,
                        bit for bit), :mod:`collapsecli.core.many_body.tc`. With it no trigger stops the run: a
                        confirmed one is a would-be collapse, recorded, and the run goes on to its caps (the TC
                        model cuts the cascade off once its collisions come within t_c); not together with
                        stop_on_false_alarm;
    tc_tangential:      'smooth' (default; eta = +1) or 'rough' (eta = -1) for a TC-elastic collision;
    snapshots:          collisions per disk at which the structure is measured (clusters, S(k), vorticity:
                        :mod:`collapsecli.core.many_body.structure`), each > 0 and within the run's cap
                        (:func:`check_snapshots`); chunks end there, so they sit at exact collision counts;
    cluster_gap:        surface gap below which two disks belong to one cluster (units of R), > 0;
    verify:             verify raw triggers in extended precision (:mod:`collapsecli.core.many_body.verify`):
                        every confirmed trigger and the first PASSED_VERIFY_MAX unconfirmed ones (at most
                        MAX_VERIFICATIONS per run) and, with the TC model, the first TC_VERIFY_MAX would-be
                        collapses (under the plain rule). The run stops at a verified collapse ('real'); a
                        verified false alarm or an undecided trigger is recorded and the run goes on. The engine
                        is copied at fixed collision counts for it (:func:`~collapsecli.core.many_body.verify.
                        snapshot_interval`, < 1% of the run). Off: the criterion alone stops the run (confirmed
                        triggers), as before;
    verify_gap:         the depth a verified collapse must reach (units of R), MIN_VERIFY_GAP <= verify_gap < gap.

    Error messages name the CLI options: threshold, max_collisions, max_cpp, max_wall, events.
    """

    gap_threshold: float = DEFAULT_THRESHOLD
    max_collisions: Optional[int] = None
    max_collisions_per_particle: Optional[float] = 1e5
    max_wall_time: Optional[float] = None
    chunk_collisions: Optional[int] = None
    max_events_per_chunk: Optional[int] = None
    keep_events: int = 1000
    rescale: bool = True
    stop_on_false_alarm: bool = False
    tc: float = 0.0
    tc_tangential: str = DEFAULT_TC_TANGENTIAL
    snapshots: tuple = ()
    cluster_gap: float = CLUSTER_GAP
    verify: bool = True
    verify_gap: float = DEFAULT_VERIFY_GAP
    threshold: InitVar[Optional[float]] = None

    def __post_init__(self, threshold):
        if threshold is not None:
            object.__setattr__(self, "gap_threshold", threshold)
        check_range("gap", self.gap_threshold, MIN_THRESHOLD, 1.0)  # named as the option, --gap
        if self.max_collisions is not None:
            object.__setattr__(self, "max_collisions", int(check_range("max_collisions", self.max_collisions, 1,
                                                                       MAX_COLLISIONS_CAP)))
        if self.max_collisions_per_particle is not None:
            check_range("max_cpp", self.max_collisions_per_particle, 0.0, lo_open=True)
        if self.max_wall_time is not None:
            check_range("max_wall", self.max_wall_time, 0.0, lo_open=True)
        if self.chunk_collisions is not None:
            check_range("chunk_collisions", self.chunk_collisions, 1)
        if self.max_events_per_chunk is not None:
            check_range("max_events_per_chunk", self.max_events_per_chunk, 1)
        object.__setattr__(self, "keep_events", int(check_range("events", self.keep_events, LAST_COLLISIONS,
                                                                MAX_KEEP_EVENTS)))
        object.__setattr__(self, "tc", self.tc_model.contact_time)
        values = sorted({check_range("snapshots", v, 0.0, lo_open=True) for v in self.snapshots})
        object.__setattr__(self, "snapshots", tuple(values))
        check_range("cluster_gap", self.cluster_gap, 0.0, lo_open=True)
        object.__setattr__(self, "verify", bool(self.verify))
        if self.stop_on_false_alarm and self.verify:
            raise ParameterError("stop_on_false_alarm", True, "a criterion-only option: add --no-verify (with the "
                                 "verification a run stops only at a verified collapse)")
        object.__setattr__(self, "verify_gap", float(check_verify_gap(self.verify_gap, self.gap_threshold)))
        if self.tc_model.active and self.stop_on_false_alarm:
            raise ParameterError("stop_on_false_alarm", True, "not together with --tc (with the TC model no "
                                 "trigger stops the run)")

    @property
    def tc_model(self) -> TCModel:
        """The TC model of these settings (validated)."""
        return TCModel(self.tc, self.tc_tangential)

    def snapshot_collisions(self, n: int) -> list:
        """The collision counts of the snapshots for ``n`` disks: ``ceil(cpp N / 2)``."""
        return [int(math.ceil(v * n / 2.0)) for v in self.snapshots]

    def collision_cap(self, n: int) -> Optional[int]:
        """The run's collision cap for ``n`` disks: the smaller of ``max_collisions`` and ``max_cpp N / 2``."""
        cap = self.max_collisions
        if self.max_collisions_per_particle is not None:
            by_cpp = int(math.ceil(self.max_collisions_per_particle * n / 2.0))
            cap = by_cpp if cap is None else min(cap, by_cpp)
        return cap


def check_snapshots(settings: RunSettings, n: int) -> None:
    """:class:`ParameterError` (``snapshots``) if a snapshot lies beyond the run's collision cap for ``n`` disks."""
    cap = settings.collision_cap(n)
    if cap is None:
        return
    for value, due in zip(settings.snapshots, settings.snapshot_collisions(n)):
        if due > cap:
            raise ParameterError("snapshots", value, f"0 < snapshots <= {2.0 * cap / n:g} (the run's cap in "
                                                     f"collisions per disk)")


@dataclass(frozen=True, eq=False)
class ManyBodyResult:
    """Outcome of :func:`simulate`.

    status/message: final :class:`~collapsecli.core.run.Status` and sentence. With the verification (default)
    ``collapsed`` means a verified collapse; without it (``verify`` off) a confirmed trigger of the criterion (an
    unconfirmed one that stopped the run, ``stop_on_false_alarm``, has ``verdict = 'false alarm'``).
    verdict:   the outcome, verified first: 'verified collapse', 'no collapse' (the run reached a cap with no
               trigger left undecided) or 'undecided' (a passed trigger was left undecided by a work cap, or the
               wall-time cap stopped a verification); with ``verify`` off the criterion's 'confirmed collapse',
               'false alarm' or 'no collapse'. ``criterion_verdict``: the criterion's word on the stopping trigger.
    trigger:   raw trigger of the final stop (dict: collision, i, j, gap, time) or None; confirmation: the
               criterion's judgement of it;
    verification: the extended-precision verdict on that trigger (:class:`ClusterVerification`; None without a
               trigger or with ``verify`` off), ``verified_verdict`` its word.
    false_alarms: the triggers passed over (list of dicts, the first PASSED_KEEP in full: the trigger, the
               criterion's ``reason`` and ``confirmed``, and when verified ``verification`` (the verdict),
               ``verification_reason`` and ``verify_*`` figures); ``passed_counts``: how many of all passed
               triggers ended how ('false_alarm', 'undecided', 'unverified', 'criterion': unconfirmed and not
               verified); ``verifications``: the :class:`ClusterVerification` of the first PASSED_KEEP verified
               passed triggers, ``(collision, verification)``; ``splices``: verified false alarms after which the
               run went on from the whole box's resolved double-double state.
    state:     final state; events: recorded collisions (columns); energy: time series columns;
    line:      the last 200 collisions' disks and line measures; counts: engine counters; timings in s
               (``collisions_per_second`` leaves out ``verify_seconds``, the time spent verifying triggers).
    tc:        the TC model; tc_elastic: collisions it made elastic; would_be: the would-be collapses passed
               over (confirmed triggers, the first WOULD_BE_KEEP in full), would_be_count: how many in all.
    """

    status: Status
    message: str
    verdict: str
    params: CollisionParams
    settings: RunSettings
    n: int
    nu: float
    box: float
    collisions: int
    collisions_per_particle: float
    time: float
    trigger: Optional[dict]
    confirmation: Optional[Confirmation]
    false_alarms: list
    state: ManyBodyState
    events: dict
    energy: dict
    line: CollapseLine
    counts: dict
    worst_contact_gap: float
    wall_time: float
    collisions_per_second: float
    tc: TCModel = TCModel()
    tc_elastic: int = 0
    would_be: tuple = ()
    would_be_count: int = 0
    snapshots: tuple = ()
    verification: Optional[ClusterVerification] = None
    verify_seconds: float = 0.0
    passed_counts: dict = None
    verifications: tuple = ()
    splices: int = 0

    @property
    def passed_count(self) -> int:
        """All triggers the run went on past (kept in full or only counted)."""
        return int(sum((self.passed_counts or {}).values())) or len(self.false_alarms)

    @property
    def criterion_verdict(self) -> str:
        """The criterion's word on the trigger that stopped the run: 'confirmed collapse', 'false alarm' or 'no
        collapse' (no trigger stopped it)."""
        if self.confirmation is None:
            return NO_COLLAPSE
        return CONFIRMED_COLLAPSE if self.confirmation.confirmed else CRITERION_FALSE_ALARM
    #: Snapshots asked for (collision counts) that the run ended before reaching.
    snapshots_missed: tuple = ()

    @property
    def verified_verdict(self) -> str:
        """The verification's word for the trigger that stopped the run: 'verified collapse', 'false alarm',
        'undecided', 'not verified' (--no-verify) or 'no trigger'."""
        if self.verification is not None:
            return self.verification.word
        return "not verified" if self.trigger is not None else "no trigger"

    @property
    def tc_share(self) -> float:
        """Share of all collisions that the TC model made elastic (nan before the first collision)."""
        return self.tc_elastic / self.collisions if self.collisions else math.nan

    @cached_property
    def cooling_reference(self) -> dict:
        """The homogeneous cooling law from the first energy sample: ``{time, t_tr, t_rot}`` (kinetic theory)."""
        return cooling_reference(self.params, self.nu, self.energy)

    @cached_property
    def cooling_curves(self) -> dict:
        """Everything the cooling figures draw (plot/cooling.py computes nothing): the series ``time, cpp, t_tr,
        t_rot, ratio`` (R = T_rot / T_tr), the kinetic theory from the first sample in time (``theory_t_tr,
        theory_t_rot``) and in collisions per disk (``theory_cpp_t_tr, theory_cpp_t_rot, theory_ratio``), Haff's
        law of the homogeneous cooling state (``haff_t_tr``), the asymptotic ratio ``r_star`` (nan for smooth
        disks) and the TC share per sample (``tc_share``, or None without TC)."""
        e = self.energy
        cpp = np.asarray(e["collisions_per_particle"], dtype=float)
        t_tr, t_rot = np.asarray(e["t_tr"], dtype=float), np.asarray(e["t_rot"], dtype=float)
        ref = self.cooling_reference
        start = (float(t_tr[0]), float(t_rot[0])) if t_tr.size else (1.0, 0.0)
        th_tr, th_rot = cooling_per_collision_series(self.params, *start, cpp - (cpp[0] if cpp.size else 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(t_tr > 0, t_rot / np.where(t_tr > 0, t_tr, 1.0), np.nan)
            theory_ratio = np.where(th_tr > 0, th_rot / np.where(th_tr > 0, th_tr, 1.0), np.nan)
        time = np.asarray(e["time"], dtype=float)
        return {"time": time, "cpp": cpp, "t_tr": t_tr, "t_rot": t_rot, "ratio": ratio,
                "theory_t_tr": ref["t_tr"], "theory_t_rot": ref["t_rot"], "theory_cpp_t_tr": th_tr,
                "theory_cpp_t_rot": th_rot, "theory_ratio": theory_ratio,
                "haff_t_tr": haff_law(self.params, self.nu, start[0], time - (time[0] if time.size else 0.0)),
                "r_star": asymptotic_ratio(self.params), "rotating": self.params.rotating,
                "tc_share": tc_share_series(e["collisions"], e["tc_elastic"]) if self.tc.active else None}

    def tables(self) -> dict:
        """The run's tables: ``state.csv`` (``state.npz`` above :data:`STATE_CSV_MAX_N` disks), ``events.csv`` and
        ``energy.csv`` (with the homogeneous law)."""
        ref = self.cooling_reference
        energy = {**self.energy, "t_tr_homogeneous": ref["t_tr"], "t_rot_homogeneous": ref["t_rot"]}
        if self.tc.active:
            energy["tc_share"] = tc_share_series(self.energy["collisions"], self.energy["tc_elastic"])
        state_file = "state.csv" if self.n <= STATE_CSV_MAX_N else "state.npz"
        return {state_file: self.state.columns(), "events.csv": self.events, "energy.csv": energy,
                **snapshot_tables(self.snapshots)}

    def summary(self) -> dict:
        """Flat summary (for the table, JSON and metadata)."""
        line = self.line
        out = {
            "status": str(self.status), "verdict": self.verdict, "message": self.message, "n": self.n,
            "nu": self.nu, "box_side": self.box, "r": self.params.r, "eta": self.params.eta, "I": self.params.I,
            "collisions": self.collisions, "collisions_per_particle": self.collisions_per_particle,
            "time": self.time, "distinct_disks_last_200": int(line.disks.size),
            "cluster_disks": int(line.cluster.size), "line_disks": int(line.chain.size),
            "line_straightness": line.straightness, "line_transverse_rms_diameters": line.transverse_rms,
            "line_mean_bend_deg": line.mean_bend_deg, "criterion_verdict": self.criterion_verdict,
            "passed_over_triggers": self.passed_count, "splices": self.splices,
            **{f"passed_{k}": v for k, v in sorted((self.passed_counts or {}).items())},
            "wall_time_s": self.wall_time, "collisions_per_second": self.collisions_per_second,
            "worst_contact_gap": self.worst_contact_gap, **{f"count_{k}": v for k, v in self.counts.items()},
        }
        if self.trigger is not None:
            out.update({f"trigger_{k}": v for k, v in self.trigger.items()})
        if self.confirmation is not None:
            out["confirmation"] = self.confirmation.reason
        out["verification"] = ("off" if not self.settings.verify else "none" if self.verification is None
                               else self.verification.verdict)
        out["verified_verdict"] = self.verified_verdict
        if self.verification is not None:
            out.update({f"verify_{k}": v for k, v in self.verification.as_dict().items() if k != "verdict"})
        if self.settings.verify:
            out["verify_gap"] = self.settings.verify_gap
            out["verify_seconds_total"] = self.verify_seconds
        if self.tc.active:
            out.update({"tc": self.tc.contact_time, "tc_tangential": self.tc.tangential,
                        "tc_elastic_collisions": self.tc_elastic, "tc_elastic_share": self.tc_share,
                        "tc_would_be_collapses": self.would_be_count,
                        "tc_first_would_be_collision": self.would_be[0]["collision"] if self.would_be else None})
            if self.settings.verify:
                verdicts = [w.get("verification") for w in self.would_be if w.get("verification")]
                out.update({"tc_would_be_verified": len(verdicts),
                            **{f"tc_would_be_{v}": verdicts.count(v) for v in ("real", "false_alarm", "undecided")}})
        if self.snapshots:
            last = self.snapshots[-1].scalars()
            out.update({"snapshots": len(self.snapshots), "last_snapshot_cpp": last["collisions_per_particle"],
                        "last_snapshot_largest_cluster_share": last["largest_cluster_share"],
                        "last_snapshot_ratio": last["ratio"]})
        return out


def tc_share_series(collisions, tc_elastic) -> np.ndarray:
    """Share of the collisions since the previous energy sample that the TC model made elastic (the first
    sample: of all collisions before it; nan where no collision happened in between)."""
    c = np.diff(np.asarray(collisions, dtype=float), prepend=0.0)
    k = np.diff(np.asarray(tc_elastic, dtype=float), prepend=0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(c > 0, k / np.where(c > 0, c, 1.0), math.nan)


def _next_sample(cpp: float) -> float:
    """Collisions per disk of the energy sample after one at ``cpp``: dense early, then about 1% apart."""
    return max(cpp + SAMPLE_STEP, cpp * SAMPLE_GROWTH)


class _Run:
    """One run in progress: the engine, the energy series and its sample plan, false alarms, checkpoints.

    :meth:`step` is the chunk function of :func:`~collapsecli.core.run.run_chunked`; :meth:`result` builds the
    :class:`ManyBodyResult` once the loop has ended.
    """

    def __init__(self, engine: Engine, settings: RunSettings, *, should_stop, checkpoint, restored):
        self.engine, self.settings = engine, settings
        self.should_stop, self.checkpoint = should_stop, checkpoint
        self.n = engine.n
        self.expected = expected_crossings_per_collision(engine.box, self.n, engine.s)
        self.series = {k: [] for k in SERIES} if restored is None else {k: list(v) for k, v in
                                                                          restored.series.items()}
        self.next_sample = 0.0 if restored is None else restored.next_sample
        self.false_alarms = [] if restored is None else list(restored.false_alarms)
        saved = {} if restored is None or restored.extra is None else restored.extra.get("meta", {})
        self.would_be = list(saved.get("would_be", []))
        self.would_be_count = int(saved.get("would_be_count", 0))
        self.passed_counts = {k: int(v) for k, v in saved.get("passed_counts", {}).items()}
        self.verifications: list = []
        self.snapshots = [] if restored is None else _restored_snapshots(restored)
        taken = {s.collisions for s in self.snapshots}
        self.snapshot_plan = [due for due in settings.snapshot_collisions(self.n)
                              if due > engine.collisions or (due == engine.collisions and due not in taken)]
        self.wall_before = 0.0 if restored is None else restored.wall_time
        self.collisions_before = engine.collisions  # a resumed run's rates count this segment's collisions only
        self.started = self.last_saved = _time.perf_counter()
        self.trigger, self.confirmation, self.verification = None, None, None
        # Verification: engine copies at chunk starts (SnapshotKeeper), and counts of the optional verifications.
        self.keeper = SnapshotKeeper(engine.n) if settings.verify else None
        self.verify_seconds = 0.0
        # --max-wall bounds the whole run, verification included: a verification past it is abandoned (the trigger
        # stays undecided, the run ends at its wall-time cap).
        self.deadline = None if settings.max_wall_time is None else self.started + settings.max_wall_time
        self.stopped_verifying = None
        self.splices = 0
        self.unspliced = None
        self.passed_verified = sum(1 for f in self.false_alarms if "verification" in f and not f.get("confirmed"))
        self.verified_count = sum(1 for f in self.false_alarms if f.get("verification") not in (None, "unverified"))
        self.tc_verified = sum(1 for w in self.would_be if "verification" in w)
        # Runaway guard: at most max_events events per window of `window` collisions of the run, counted by the
        # kernel across calls (the windows of earlier versions' fixed chunks), so the stop does not depend on chunks.
        self.window = settings.chunk_collisions or max(MIN_FIRST_CHUNK, self.n // 4)
        self.max_events = settings.max_events_per_chunk or runaway_event_cap(self.window, self.n, self.expected)
        cells = int(round(engine.box / engine.s))  # cells per side
        if settings.max_events_per_chunk is None and cells <= SMALL_BOX_CELLS:
            # a small box leaves the homogeneous state soon (its disks move in lanes that rarely collide) and is
            # cheap to follow: every disk may cross the whole box SMALL_BOX_TRAVERSALS times per collision
            self.max_events = max(self.max_events, self.window * SMALL_BOX_TRAVERSALS * self.n * cells)
        self._temperatures_at, self._temperatures = None, (math.nan, math.nan)
        self.sample(force=True)

    def _sample_due(self) -> int:
        """Collision count of the next planned energy sample."""
        return int(math.ceil(self.next_sample * self.n / 2.0))

    def sample(self, force: bool = False) -> None:
        """Record ``(time, collisions, cpp, T_tr, T_rot)`` if a planned sample is due (or ``force``).

        Only planned samples move the plan on, so an extra sample (the end of a run, an interruption) leaves the
        later samples where an uninterrupted run has them.
        """
        c = self.engine.collisions
        due = c >= self._sample_due()
        if due:
            self.next_sample = _next_sample(2.0 * c / self.n)
        if not (due or force) or (self.series["collisions"] and self.series["collisions"][-1] == c):
            return
        t_tr, t_rot = self.temperatures()
        for k, v in zip(SERIES, (self.engine.time, c, 2.0 * c / self.n, t_tr, t_rot, self.engine.tc_elastic)):
            self.series[k].append(v)

    def temperatures(self) -> tuple[float, float]:
        """The engine's ``(T_tr, T_rot)`` (:meth:`Engine.temperatures`), computed once per engine state: the energy
        sample, a structure snapshot and the progress report of one chunk end share it (~50 us of numpy at N = 1024,
        at each of the ~2000 chunk ends of a 10^7-collision run). The state is told by the engine object (a splice
        makes a new one), its event and collision counts (velocities change only at collisions) and its velocity scale
        (a rescaling, which may come without an event)."""
        e = self.engine
        key = (e, int(e.counters[mbk.C_EVENTS]), e.collisions, e.scale)
        if self._temperatures_at != key:
            self._temperatures_at, self._temperatures = key, e.temperatures()
        return self._temperatures

    def save(self) -> None:
        if self.checkpoint is not None:
            save_checkpoint(self.checkpoint, self.engine, self.series, self.next_sample, self.false_alarms,
                            self.wall_before + _time.perf_counter() - self.started, self.extra_state())
            self.last_saved = _time.perf_counter()

    def extra_state(self) -> dict:
        """The driver's state beyond the engine and the energy series, for the checkpoint."""
        arrays = {f"{name[:-len('.csv')]}__{col}": np.asarray(v) for name, table in
                  snapshot_tables(self.snapshots).items() for col, v in table.items()}
        return {"meta": {"would_be": self.would_be, "would_be_count": self.would_be_count,
                         "passed_counts": self.passed_counts}, "arrays": arrays}

    def take_snapshot(self) -> None:
        """Measure the structure if the next planned snapshot is due (exactly at its collision count)."""
        e = self.engine
        if not self.snapshot_plan or e.collisions < self.snapshot_plan[0]:
            return
        self.snapshot_plan.pop(0)
        self.snapshots.append(measure(len(self.snapshots), e.collisions, self.n, e.time, self.temperatures(),
                                      e.tc_elastic, e.state(), self.settings.cluster_gap))

    def _verify(self, trigger: dict, events: dict, splice: bool = False) -> ClusterVerification:
        """The extended-precision verdict on ``trigger`` (plain rule), from the older kept engine copy: the whole
        box in double-double (the isolated cluster with the TC model, whose runs are never spliced). With
        ``splice``, a false alarm of the whole box replaces the engine by one from the resolved double-double
        state (:meth:`_splice`)."""
        started = _time.perf_counter()
        try:
            verification, state = verify_trigger_spliced(
                self.keeper.source(), events, trigger, self.engine.params, gap_threshold=self.settings.gap_threshold,
                verify_gap=self.settings.verify_gap, deadline=self.deadline,
                engine="cluster" if self.engine.tc.active else "box")
        finally:
            self.verify_seconds += _time.perf_counter() - started
        if splice and state is not None:
            self._splice(state, verification)
        elif splice and verification.verdict == "false_alarm":
            self.unspliced = (set(cascade_disks(events, trigger["i"], trigger["j"])), int(trigger["collision"]))
        return verification

    @staticmethod
    def _near(record, disks: set, trigger: dict) -> bool:
        """True if ``record`` ``(disks, collision)`` shares a disk with ``disks`` within LOOKBACK collisions."""
        return (record is not None and int(trigger["collision"]) - record[1] <= LOOKBACK
                and bool(record[0] & disks))

    def _same_cascade(self, trigger: dict, events: dict) -> bool:
        """True if ``trigger`` belongs to the last false alarm that could not be spliced (decided on the isolated
        cluster): its cascade shares a disk with that one's and it comes within LOOKBACK collisions of it."""
        return self._near(self.unspliced, set(cascade_disks(events, trigger["i"], trigger["j"])), trigger)

    def _splice(self, state: ManyBodyState, verification: ClusterVerification) -> None:
        """Continue the run from the whole box's resolved double-double state rounded to float64: a new engine
        from it (fresh predictions, clock origin at its time), carrying the run's counters; its collision count
        is the extraction's plus the double-double collisions. The engine copies start again from it."""
        old = self.engine
        new = Engine(state, old.params, ring=self.settings.keep_events, rescale=self.settings.rescale,
                     tc=old.tc)
        for c in (mbk.C_EVENTS, mbk.C_CROSSINGS, mbk.C_INVALID, mbk.C_REORIGINS, mbk.C_RESCALES):
            new.counters[c] = old.counters[c]
        new.counters[mbk.C_COLLISIONS] = verification.start_collision + 1 + verification.collisions
        new.counters[mbk.C_WINDOW_START] = new.counters[mbk.C_EVENTS]
        new.clock[mbk.F_WORST_CONTACT] = old.clock[mbk.F_WORST_CONTACT]
        self.engine = new
        self.splices += 1
        self.keeper.copies = []  # the next chunk starts from a copy of the spliced engine

    def _judge_trigger(self) -> Status:
        """A raw trigger. Without the verification: confirmed (or ``stop_on_false_alarm``) stops the run, else it
        is recorded and passed. With it: the trigger is verified (every one, at most MAX_VERIFICATIONS per run;
        with the TC model unconfirmed ones only up to PASSED_VERIFY_MAX); a verified collapse stops the run,
        anything else - a verified false alarm, an undecided verdict, an unverified trigger - is recorded and the
        run goes on (from the float64 state: the false alarm's cascade is then followed on in float64). With the TC
        model a confirmed trigger is a would-be collapse: recorded, and the run goes on; the first TC_VERIFY_MAX
        are verified."""
        trigger = self.engine.trigger()
        events = self.engine.events()
        confirmation = confirm_trigger(events, trigger["i"], trigger["j"])
        verify = self.keeper is not None
        if confirmation.confirmed and self.engine.tc.active:
            self.would_be_count += 1
            if len(self.would_be) < WOULD_BE_KEEP:
                check = verify and self.tc_verified < TC_VERIFY_MAX
                self.tc_verified += check
                entry = {**trigger, "reason": confirmation.reason}
                if check:
                    entry.update(_verification_fields(self._verify(trigger, events)))
                self.would_be.append(entry)
            return Status.RUNNING
        if not verify:
            if confirmation.confirmed or self.settings.stop_on_false_alarm:
                self.trigger, self.confirmation = trigger, confirmation
                return Status.COLLAPSED
            self._pass(trigger, confirmation, None)
            return Status.RUNNING
        if self._same_cascade(trigger, events):
            # a float64 trigger inside a cascade already verified a false alarm but not spliced (decided on the
            # isolated cluster below the double-double floor): the same extraction again would give the same
            # verdict, so it is only counted
            self._pass(trigger, confirmation, None, "same_cascade")
            return Status.RUNNING
        within = self.verified_count < MAX_VERIFICATIONS
        check = within and (confirmation.confirmed or not self.engine.tc.active
                            or self.passed_verified < PASSED_VERIFY_MAX)
        if not check:
            self._pass(trigger, confirmation, None, "unverified" if confirmation.confirmed or not within
                       else "criterion")
            return Status.RUNNING
        self.verified_count += 1
        self.passed_verified += not confirmation.confirmed
        verification = self._verify(trigger, events, splice=not self.engine.tc.active)
        if verification.verdict == "real" and not self.engine.tc.active:  # with TC no trigger stops the run
            self.trigger, self.confirmation, self.verification = trigger, confirmation, verification
            return Status.COLLAPSED
        self._pass(trigger, confirmation, verification)
        return Status.RUNNING

    def _pass(self, trigger: dict, confirmation, verification: Optional[ClusterVerification],
              word: Optional[str] = None) -> None:
        """Record a trigger the run goes on past: in full among the first PASSED_KEEP, always in the counts
        (``word``: the verdict, or 'unverified' / 'criterion' for one not verified)."""
        word = verification.verdict if verification is not None else (word or "criterion")
        self.passed_counts[word] = self.passed_counts.get(word, 0) + 1
        if len(self.false_alarms) >= PASSED_KEEP:
            return
        entry = {**trigger, "reason": confirmation.reason, "confirmed": bool(confirmation.confirmed)}
        if verification is not None:
            entry.update(_verification_fields(verification))
            self.verifications.append((int(trigger["collision"]), verification))
        elif word == "unverified":
            entry["verification"] = "unverified"
        self.false_alarms.append(entry)

    def step(self, budget: int) -> tuple[Status, int]:
        """One kernel call of at most ``budget`` collisions, ending at the next planned sample."""
        before = self.engine.collisions
        todo = min(int(budget), self._sample_due() - before)
        if self.snapshot_plan:
            todo = min(todo, self.snapshot_plan[0] - before)
        if self.keeper is not None:
            self.keeper.offer(self.engine)  # copies at fixed collision counts: chunks end at the next one
            todo = min(todo, self.keeper.next_due - before)
        todo = max(1, todo)
        code = self.engine.run_chunk(todo, self.max_events, self.settings.gap_threshold, self.window)
        status = Status.from_code(code)
        self.sample()
        self.take_snapshot()
        if status is Status.COLLAPSED:
            try:
                status = self._judge_trigger()
            except VerificationStopped:  # --max-wall passed while verifying: undecided, the run stops at its cap
                self.stopped_verifying = self.engine.trigger()
                status = Status.WALL_TIME
        if status is Status.RUNNING and self.should_stop is not None and self.should_stop():
            status = Status.INTERRUPTED
        if self.checkpoint is not None and _time.perf_counter() - self.last_saved > CHECKPOINT_INTERVAL:
            self.save()
        return status, self.engine.collisions - before

    def report(self, _done: int, elapsed: float) -> Progress:
        """The observer's :class:`~collapsecli.core.run.Progress` (collisions of the whole run, physical units)."""
        e = self.engine
        t_tr, t_rot = self.temperatures()
        c = e.collisions
        return Progress("collisions", c, None, "coll", elapsed, {
            "collisions": c, "collisions_per_particle": 2.0 * c / self.n, "time": e.time, "t_tr": t_tr,
            "t_rot": t_rot, "collisions_per_second": (c - self.collisions_before) / max(elapsed, 1e-9),
            "passed_over_triggers": len(self.false_alarms)})

    def _detail(self, status: Status) -> str:
        """The part of the message that says where and why the run stopped."""
        e = self.engine
        if status is Status.WALL_TIME and self.stopped_verifying is not None:
            return (f" while verifying the trigger at collision {self.stopped_verifying['collision']:,} (left "
                    f"undecided)")
        if status is Status.MAX_COLLISIONS:
            return f" ({e.collisions} collisions, {2.0 * e.collisions / self.n:.6g} per disk)"
        if status is Status.PRECISION_LOST:
            why = e.precision_reason()
            return f" ({why}; worst contact gap {e.worst_contact_gap:.3g})" if why else ""
        if status is Status.MAX_EVENTS:
            return (f" ({self.max_events} events in one chunk of at most {self.window} collisions, more "
                    f"than {RUNAWAY_FACTOR:g} x the {self.expected:.3g} cell crossings per collision of a "
                    f"homogeneous gas at this density; {e.counts()['crossings']} crossings so far)")
        return ""

    def result(self, status: Status) -> ManyBodyResult:
        e, wall = self.engine, _time.perf_counter() - self.started
        final, events = e.state(), e.events()
        line = collapse_line(final, events, anchor=None if self.trigger is None else self.trigger["j"])
        verdict = NO_COLLAPSE
        message = status.message + self._detail(status)
        verified = self.keeper is not None
        if status is Status.COLLAPSED and verified:
            verdict = VERIFIED_COLLAPSE
            message = (f"verified collapse: {self.verification.reason}; the criterion (float64 separation test) "
                       f"fired at collision {self.trigger['collision']:,}: {self.confirmation.reason}")
        elif status is Status.COLLAPSED:
            verdict = CONFIRMED_COLLAPSE if self.confirmation.confirmed else CRITERION_FALSE_ALARM
            message += f"; {self.confirmation.reason}"
        elif verified and (self.passed_counts.get("undecided") or self.passed_counts.get("unverified")
                           or self.stopped_verifying is not None):
            verdict = UNDECIDED
        if self.passed_counts or self.false_alarms:
            counts = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in sorted(self.passed_counts.items()))
            message += (f"; {sum(self.passed_counts.values()) or len(self.false_alarms)} trigger(s) passed over"
                        + (f" ({counts})" if counts else ""))
            if verified and self.passed_counts.get("false_alarm"):
                message += (f"; {self.splices} verified false alarm(s) spliced: the run went on from the whole box's "
                            f"double-double state, rounded to float64 once the cascade was resolved again")
                if self.passed_counts["false_alarm"] > self.splices:
                    message += (f"; after {self.passed_counts['false_alarm'] - self.splices} decided on the isolated "
                                f"cluster the run went on from its float64 state")
        missed = [c for c in self.snapshot_plan if c > e.collisions]
        if missed:
            message += (f"; {len(missed)} snapshot(s) asked for were not reached (the run ended at "
                        f"{2.0 * e.collisions / self.n:.6g} collisions per disk)")
        if e.tc.active:
            share = e.tc_elastic / e.collisions if e.collisions else 0.0
            message += (f"; the TC model (t_c = {e.tc.contact_time:g}, {e.tc.tangential}) made {e.tc_elastic} "
                        f"collisions elastic ({100.0 * share:.3g}% of all) and passed "
                        f"{self.would_be_count} would-be collapse(s) (confirmed triggers)")
        return ManyBodyResult(
            status=status, message=message, verdict=verdict, params=e.params, settings=self.settings, n=self.n,
            nu=final.nu, box=e.box, collisions=e.collisions, collisions_per_particle=2.0 * e.collisions / self.n,
            time=e.time, trigger=self.trigger, confirmation=self.confirmation, false_alarms=self.false_alarms,
            state=final, events=events, energy={k: np.asarray(v) for k, v in self.series.items()
                                                if e.tc.active or k != "tc_elastic"}, line=line,
            counts=e.counts(), worst_contact_gap=e.worst_contact_gap, wall_time=wall,
            collisions_per_second=(e.collisions - self.collisions_before) / max(wall - self.verify_seconds, 1e-9),
            tc=e.tc, snapshots_missed=tuple(int(c) for c in self.snapshot_plan if c > e.collisions),
            tc_elastic=e.tc_elastic,
            would_be=tuple(self.would_be), would_be_count=self.would_be_count, snapshots=tuple(self.snapshots),
            verification=self.verification, verify_seconds=self.verify_seconds,
            passed_counts=dict(self.passed_counts), verifications=tuple(self.verifications), splices=self.splices)


def _verification_fields(v: ClusterVerification) -> dict:
    """The figures of a verification kept in a trigger's record (JSON-safe scalars)."""
    return {"verification": v.verdict, "verification_reason": v.reason, "verify_status": v.status,
            "verify_collisions": int(v.collisions), "verify_min_gap": float(v.min_gap), "verify_disks": int(v.disks),
            "verify_work": int(v.work)}


def _restored_snapshots(restored: Checkpoint) -> list:
    """The snapshots a checkpoint carries (its ``extra`` arrays ``<table>__<column>``)."""
    arrays = {} if restored.extra is None else restored.extra.get("arrays", {})
    tables: dict = {}
    for key, value in arrays.items():
        table, _, column = key.partition("__")
        if column:
            tables.setdefault(f"{table}.csv", {})[column] = value
    return snapshots_from_tables(tables, restored.box) if "snapshots.csv" in tables else []


def simulate(params: CollisionParams, state: Optional[ManyBodyState], settings: RunSettings = RunSettings(), *,
             observer: Optional[Callable[[Progress], None]] = None,
             should_stop: Optional[Callable[[], bool]] = None, checkpoint=None,
             restored: Optional[Checkpoint] = None) -> ManyBodyResult:
    """Run the event-driven simulation of ``state`` under ``params`` until a stop condition; see the module doc.

    After each chunk the observer gets a :class:`~collapsecli.core.run.Progress` (``done`` = collisions; fields
    ``collisions_per_particle, time, t_tr, t_rot, collisions_per_second, false_alarms``) and the energy series its
    planned samples (dense early, then about 1% apart in collisions per disk). A raw trigger of the separation
    criterion is checked by :func:`confirm_trigger`: confirmed -> stop 'collapsed'; not confirmed -> recorded as a
    false alarm and the run goes on (or stops, with ``stop_on_false_alarm``). KeyboardInterrupt or
    ``should_stop()`` end the run with status 'interrupted', keeping everything computed.

    ``checkpoint`` (a file path): the engine's full state is saved there (:func:`save_checkpoint`, atomic) every
    :data:`CHECKPOINT_INTERVAL` wall seconds at a chunk boundary, at every stop and on interruption.
    ``restored`` (a :class:`Checkpoint`; ``params`` and ``state`` are then taken from it) continues a saved run bit
    for bit - :func:`resume`. The collision caps count from the start of the original run.
    """
    if restored is not None:
        engine = Engine.restore(restored)
    else:
        engine = Engine(state, params, ring=settings.keep_events, rescale=settings.rescale, tc=settings.tc_model)
    check_snapshots(settings, engine.n)
    run = _Run(engine, settings, should_stop=should_stop, checkpoint=checkpoint, restored=restored)
    cap = settings.collision_cap(engine.n)
    remaining = MAX_COLLISIONS_CAP if cap is None else cap - engine.collisions
    outcome = run_chunked(run.step, cap=remaining, chunk=run.window, max_wall=settings.max_wall_time,
                          observer=observer, report=run.report,
                          target_seconds=None if settings.chunk_collisions else CHUNK_SECONDS)
    status = outcome.status
    run.sample(force=True)
    try:
        run.save()
    except KeyboardInterrupt:  # a second Ctrl-C while saving: the previous checkpoint stays (atomic replace)
        status = Status.INTERRUPTED
    return run.result(status)


def resume(path, settings: RunSettings = RunSettings(), *, observer: Optional[Callable[[Progress], None]] = None,
           should_stop: Optional[Callable[[], bool]] = None) -> ManyBodyResult:
    """Continue the run saved in the checkpoint file ``path`` bit for bit, saving new checkpoints to it.

    The physics (r, eta, I, the TC model, all engine arrays - the last-collision times of the TC model among
    them -, clock, velocity scale, time origin, counters, event queue) comes from the checkpoint; the stop
    conditions and the snapshot plan from ``settings`` (caps count from the start of the original run, so
    a run cut at N collisions and resumed with ``max_collisions = 2N`` ends exactly as one run of 2N collisions).
    The ring buffer keeps its saved length (``settings.keep_events`` is not applied).
    Unlike :func:`~collapsecli.io.scenes.read_state` + :func:`simulate` (a *new* run from a configuration: fresh
    predictions, clock, time origin and velocity scale), this is the same run.
    """
    saved = load_checkpoint(path)
    return simulate(saved.params, None, settings, observer=observer, should_stop=should_stop, checkpoint=path,
                    restored=saved)
