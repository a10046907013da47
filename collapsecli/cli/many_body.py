"""``collapse many-body``: event-driven simulation of N rough inelastic disks until inelastic collapse (Sec. V).

One run (a single r and ``--seeds 1``): the Fig. 6 figure, state.csv, events.csv, energy.csv, cooling figure,
summary. An ensemble (several r values and/or ``--seeds K``): the fraction of runs that collapse against r, on
local worker processes or a dask cluster (``--scheduler``).

The command is options -> a frozen :class:`ManyBodyJob` -> one core call (:func:`collapsecli.core.many_body.
simulate`, :func:`~collapsecli.core.many_body.resume` or :func:`~collapsecli.core.many_body.ensemble`) ->
:func:`collapsecli.cli.common.run_command`, which writes the result's tables, figures and metadata.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional

import typer

from collapsecli import io
from collapsecli.cli.common import (DimOption, FormatOption, OutOption, OutputFormat, QuietOption, SeedOption,
                                    Session, OptionConflict, VerboseOption, count_value, dim_value, parse_values,
                                    refuse_typed, run_command, seed_value, typed_options)
from collapsecli.cli.ensemble_outputs import SEEDS_RANGE, WORKERS_RANGE, ensemble_outputs
from collapsecli.core import many_body as mb
from collapsecli.core.errors import ParameterError, RunError
from collapsecli.core.params import CollisionParams, inertia_coefficient
from collapsecli.core.run import Progress
from collapsecli.io.scenes import BOX_FROM_NU, read_state_and_box_source

#: Every file this command can write into --out (an earlier run's copy that this run does not write is removed).
OUTPUT_FILES = ("state.csv", "events.csv", "energy.csv", "summary.json", "fig6.png", "cooling.png", "ensemble.csv",
                "ensemble_runs.csv", "ensemble.png", "checkpoint.npz", "state.npz",
                # with --tc / --snapshots (the TC model and the structure of the cooling gas)
                "clusters.csv", "structure_factor.csv", "vorticity.csv", "snapshots.csv", "snapshot_states.csv",
                "cooling_log.png", "ratio.png", "snapshots.png", "structure_factor.png")

#: Ranges of the count options (as the help states them; the core checks them again).
MAX_COLLISIONS_RANGE = (1, 10**15)
EVENTS_RANGE = (200, 10**7)

# -- options -----------------------------------------------------------------------------------------------------
NOption = Annotated[str, typer.Option("--n", metavar="INTEGER",
                                      help="Number of disks, 2 <= n <= about 1e7 at nu = 0.22 (the bound "
                                      "follows from memory per disk; ignored with --state).")]
ROption = Annotated[str, typer.Option("--r", help="Normal restitution 0 <= r <= 1; a list or range "
                                      "(0.5,0.6 or 0.5:0.8:0.05) runs an ensemble.")]
EtaOption = Annotated[float, typer.Option("--eta", help="Tangential restitution -1 <= eta <= 1 "
                                          "(1 smooth: no spins; -1 perfectly rough).")]
InertiaOption = Annotated[str, typer.Option("--I", help="Moment of inertia about the centre / (m R^2), or a body: "
                                            "paper (1.5, default), disk (0.5), sphere (0.4), ring (1.0).")]
NuOption = Annotated[float, typer.Option("--nu", help="Area fraction of the disks, 0 < nu < pi/4.")]
GapOption = Annotated[float, typer.Option("--gap", "--threshold", help="Separation criterion: collapse when right "
                                          "after a collision the next pair's gap is below this (units of R), "
                                          "1e-14 <= gap <= 1.")]
MaxCollisionsOption = Annotated[Optional[str], typer.Option("--max-collisions", metavar="INTEGER",
                                                            help="Cap on collisions, "
                                                            "1 <= max-collisions <= 1e15.")]
MaxCppOption = Annotated[float, typer.Option("--max-cpp", help="Cap on collisions per disk (2 C / N), > 0; "
                                             "0: none.")]
MaxWallOption = Annotated[Optional[float], typer.Option("--max-wall", help="Cap on wall time per run, seconds, "
                                                        "max-wall > 0.")]
EventsOption = Annotated[str, typer.Option("--events", metavar="INTEGER", help="Last collisions kept in events.csv, "
                                           "200 <= events <= 1e7.")]
StateOption = Annotated[Optional[Path], typer.Option(
    "--state", help="Start a NEW run from a configuration state.csv (x, y, vx, vy, omega) or state.npz (the same "
    "arrays; what a run of more than 100,000 disks writes): fresh predictions, "
    "clock and counters, so it does not repeat the run that wrote it; the box side comes from the file's box "
    "column, else from metadata.json beside it (its n must match), else from --nu (with a warning). '-' reads "
    "standard input. To continue a run, use --resume.")]
ResumeOption = Annotated[bool, typer.Option(
    "--resume", help="Continue the run saved in --out DIR (checkpoint.npz: every engine array, clock, velocity "
    "scale, time origin, counters, event queue; written every 30 s, at the end and on Ctrl-C / SIGTERM) bit for "
    "bit: r, eta, I and the scene come from the checkpoint, the caps from this command line and count from the "
    "run's start (N collisions, then --resume --max-collisions 2N = 2N in one go).")]
PlacementOption = Annotated[str, typer.Option("--placement", help="Initial positions: 'random' (random sequential "
                                              "addition, nu <= 0.45) or 'lattice' (jiggled square lattice).")]
RescaleOption = Annotated[bool, typer.Option("--rescale/--no-rescale", help="Rescale the velocities of a cooling "
                                             "system by powers of two (exact; the factor is recorded).")]
FalseAlarmOption = Annotated[bool, typer.Option("--stop-on-false-alarm", help="Criterion only (with --no-verify): "
                                                "stop at the first raw trigger even if it is not confirmed.")]
SeedsOption = Annotated[str, typer.Option("--seeds", metavar="INTEGER",
                                          help="Runs per r value (ensemble), 1 <= seeds <= 1e6.")]
WorkersOption = Annotated[Optional[str], typer.Option("--workers", metavar="INTEGER",
                                                      help="Local worker processes for an ensemble "
                                                      "(default: all cores), 1 <= workers <= 1024.")]
SchedulerOption = Annotated[Optional[str], typer.Option("--scheduler", help="dask.distributed scheduler "
                                                        "tcp://HOST:PORT for an ensemble.")]
TcOption = Annotated[float, typer.Option(
    "--tc", help="TC model (Luding & McNamara, Granular Matter 1998): contact duration t_c >= 0 in run time units "
    "(R = 1, initial <v_x^2> = 1; kept in physical time under rescaling). A collision is elastic if either disk "
    "collided less than t_c before; both disks' last-collision times are stamped at every collision. The "
    "separation criterion and its confirmation still run, but a confirmed collapse is recorded and the run goes on "
    "to its caps. The share of elastic collisions goes to energy.csv (tc_share) and the summary. 0 (default): the "
    "plain model, bit for bit. A single run only.")]
TcTangentialOption = Annotated[str, typer.Option(
    "--tc-tangential", help="Tangential coefficient of a TC-elastic collision (its normal one is r = 1): 'smooth' "
    "(default, eta = +1: spins unchanged, so TC moves no energy between translation and rotation and does not bias "
    "T_rot/T_tr) or 'rough' (eta = -1, perfectly rough and elastic, as DynamO does).")]
SnapshotsOption = Annotated[Optional[str], typer.Option(
    "--snapshots", help="Collisions per disk at which to measure the structure (a list or range, e.g. "
    "10,100,1000 or 100:1000:100), each > 0 and within --max-cpp: cluster sizes (clusters.csv), structure factor "
    "(structure_factor.csv), coarse vorticity (vorticity.csv), one row each in snapshots.csv, the disks in "
    "snapshot_states.csv; figures snapshots.png and structure_factor.png.")]
ClusterGapOption = Annotated[float, typer.Option(
    "--cluster-gap", help="Two disks belong to one cluster when their surface gap is below this (units of R), > 0.")]
VerifyOption = Annotated[bool, typer.Option(
    "--verify/--no-verify", help="Verify triggers in extended precision (default on): every confirmed trigger and "
    "the first 5 unconfirmed ones (at most 50 per run). The cascade's disks and their neighbours, taken from a "
    "float64 re-run where the cascade first fell below 1e-8, are continued in double-double (mpmath below 1e-28) "
    "to --verify-gap: verified collapse (it goes on geometrically; the run stops), false alarm (it separates; the "
    "run goes on) or undecided (a work cap, stated; the run goes on). Caps count work, never seconds. With --tc the "
    "first 3 would-be collapses (under the plain rule). Summary keys verdict (verified first), criterion_verdict, "
    "verified_verdict, verify_*, passed_*; --no-verify: the criterion alone stops the run.")]
VerifyGapOption = Annotated[float, typer.Option(
    "--verify-gap", help="Depth a verified collapse must reach (units of R), "
    f"{mb.MIN_VERIFY_GAP:g} <= verify-gap < --gap.")]


@dataclass(frozen=True)
class ManyBodyJob:
    """What one ``collapse many-body`` asks for, validated: the physics, the scene, the run settings, the
    back-end of an ensemble, and ``parameters`` (the record of the options for ``metadata.json``)."""

    r_values: tuple
    eta: float
    inertia: float
    n: int
    nu: float
    seed: int
    settings: mb.RunSettings
    placement: str
    state: Optional[Path]
    resume: bool
    seeds: int
    workers: Optional[int]
    scheduler: Optional[str]
    parameters: dict

    @property
    def is_ensemble(self) -> bool:
        return len(self.r_values) > 1 or self.seeds > 1


def _settings(threshold, max_collisions, max_cpp, max_wall, events, rescale, stop_on_false_alarm, tc=0.0,
              tc_tangential=mb.DEFAULT_TC_TANGENTIAL, snapshots=None, cluster_gap=mb.CLUSTER_GAP, verify=True,
              verify_gap=mb.DEFAULT_VERIFY_GAP):
    if max_cpp is not None and max_cpp == max_cpp and max_cpp < 0:  # nan is left to RunSettings ("finite")
        raise ParameterError("max_cpp", max_cpp, "max_cpp > 0, or 0 for no cap")
    return mb.RunSettings(gap_threshold=threshold, max_collisions=max_collisions,
                          max_collisions_per_particle=None if max_cpp == 0 else max_cpp,
                          max_wall_time=max_wall, keep_events=events, rescale=rescale,
                          stop_on_false_alarm=stop_on_false_alarm, tc=tc, tc_tangential=tc_tangential,
                          snapshots=() if snapshots is None else tuple(parse_values(snapshots, "snapshots")),
                          cluster_gap=cluster_gap, verify=verify, verify_gap=verify_gap)


def _check_modes(job: ManyBodyJob, out) -> None:
    """--state, --resume and an ensemble exclude one another; --resume needs --out."""
    if job.resume and out is None:
        raise OptionConflict("--resume", "needs --out DIR (the checkpoint lives there)")
    if job.resume and job.state is not None:
        raise ParameterError("state", str(job.state), "either --state (a new run) or --resume (the same run), not "
                                                      "both")
    if job.is_ensemble and job.state is not None:
        raise ParameterError("state", str(job.state), "a single run (one r value, --seeds 1)")
    if job.is_ensemble and job.resume:
        raise OptionConflict("--resume", "continues a single run (one --r value, --seeds 1), not an ensemble "
                             "(an ensemble is not checkpointed: run it again)")
    if job.is_ensemble and job.settings.snapshots:
        raise ParameterError("snapshots", list(job.settings.snapshots), "a single run (one r value, --seeds 1)")
    if job.is_ensemble and job.settings.tc > 0:
        raise ParameterError("tc", job.settings.tc, "0 for an ensemble (it counts collapses, which --tc passes "
                                                     "over); --tc needs a single run")


def _job(n, r, eta, inertia, nu, seed, settings: mb.RunSettings, placement, state, resume, seeds, workers,
         scheduler, out) -> ManyBodyJob:
    """The validated job (ParameterError, exit 2, before any work or output)."""
    r_values = tuple(float(v) for v in parse_values(r, "r"))
    placement = placement.strip().lower()  # choices ignore case, like --I and --format
    inertia = inertia_coefficient(inertia)
    CollisionParams(r_values[0], eta, inertia)
    if seeds < 1:
        raise ParameterError("seeds", seeds, "seeds >= 1")
    if state is None:
        if mb.max_disks(mb.check_area_fraction(nu)) < 2:  # a box so large that no gas fits the memory budget
            raise ParameterError("nu", nu, f"0 < nu < {math.pi / 4:.6g} and large enough for {n} disks in the "
                                 "memory budget", "the cell grid of the box grows as N / nu")
        mb.check_disk_count(n, nu)
    s = settings
    parameters = {"n": n, "r": list(r_values), "eta": eta, "I": inertia, "nu": nu, "gap_threshold": s.gap_threshold,
                  "max_collisions": s.max_collisions, "max_cpp": s.max_collisions_per_particle or 0.0,
                  "max_wall": s.max_wall_time, "events": s.keep_events, "placement": placement,
                  "rescale": s.rescale, "stop_on_false_alarm": s.stop_on_false_alarm,
                  "state": None if state is None else str(state), "tc": s.tc, "tc_tangential": s.tc_tangential,
                  "snapshots": list(s.snapshots), "cluster_gap": s.cluster_gap, "verify": s.verify,
                  "verify_gap": s.verify_gap if s.verify else None}
    job = ManyBodyJob(r_values, eta, inertia, n, nu, seed, settings, placement, state, resume, seeds, workers,
                      scheduler, parameters)
    _check_modes(job, out)
    return job


def many_body_command(n: NOption = "1024", r: ROption = "0.7", eta: EtaOption = 0.3, inertia: InertiaOption = "paper",
                      nu: NuOption = mb.DEFAULT_NU, seed: SeedOption = "0", threshold: GapOption = mb.DEFAULT_THRESHOLD,
                      max_collisions: MaxCollisionsOption = None, max_cpp: MaxCppOption = 1e5,
                      max_wall: MaxWallOption = None, events: EventsOption = "1000", state: StateOption = None,
                      resume: ResumeOption = False, placement: PlacementOption = "random",
                      rescale: RescaleOption = True, stop_on_false_alarm: FalseAlarmOption = False,
                      seeds: SeedsOption = "1", workers: WorkersOption = None, scheduler: SchedulerOption = None,
                      tc: TcOption = 0.0, tc_tangential: TcTangentialOption = mb.DEFAULT_TC_TANGENTIAL,
                      snapshots: SnapshotsOption = None, cluster_gap: ClusterGapOption = mb.CLUSTER_GAP,
                      verify: VerifyOption = True, verify_gap: VerifyGapOption = mb.DEFAULT_VERIFY_GAP,
                      out: OutOption = None, fmt: FormatOption = OutputFormat.table, quiet: QuietOption = False,
                      verbose: VerboseOption = False, dim: DimOption = "2"):
    """Event-driven many-body simulation of rough inelastic disks in a periodic box until inelastic collapse.

    Units: disk radius R = 1, mass 1, initial temperature <v_x^2> = 1. Writes (with --out) fig6.png, state.csv,
    events.csv, energy.csv, cooling.png, summary.json, checkpoint.npz and metadata.json; an ensemble writes
    ensemble.csv, ensemble_runs.csv and ensemble.png. Above 100,000 disks the final state is state.npz (binary
    float64 arrays x, y, vx, vy, omega; numpy.load or --state read it) instead of state.csv; above 20,000 disks
    Fig. 6 shows the box as a density map beside the zoom.

    --state FILE starts a new run from a configuration; --resume continues the run saved in --out bit for bit.

    --dim 3: N rough spheres (--I default sphere, 0.4; --nu volume fraction, default 0.2, <= 0.3 for placement
    random (random sequential addition), < pi/6 for lattice (a jiggled simple cubic lattice that the run melts))
    in a periodic cube of side (4 pi N / (3 nu))^(1/3); state files x, y, z, vx, vy, vz, wx, wy, wz. A single run:
    each criterion trigger is verified by the whole cube in double-double (--no-verify: the criterion's verdict
    only; docs/many_body_3d.md).
    """
    if dim_value(dim) == 3:  # the 3D gas has its own module (cli/many_body3d.py)
        options = {k: v for k, v in locals().items() if k != "dim"}
        from collapsecli.cli.many_body3d import many_body3d_command

        return many_body3d_command(**options, other_files=OUTPUT_FILES)
    session = Session("many-body", fmt, out, quiet, verbose, writes=OUTPUT_FILES)
    # counts and seeds through the one shared parser (1e5 notation, ranges named in the message)
    n, seed, seeds = count_value(n, "n", 2), seed_value(seed), count_value(seeds, "seeds", *SEEDS_RANGE)
    max_collisions = count_value(max_collisions, "max-collisions", *MAX_COLLISIONS_RANGE)
    events, workers = count_value(events, "events", *EVENTS_RANGE), count_value(workers, "workers", *WORKERS_RANGE)
    if not verify:  # an option of the verification only: typed with --no-verify it would be ignored
        refuse_typed({"verify_gap": ("verify_gap", verify_gap)},
                     "not with --no-verify (it sets the verification, which --no-verify turns off)")
    settings = _settings(threshold, max_collisions, max_cpp, max_wall, events, rescale, stop_on_false_alarm, tc,
                         tc_tangential, snapshots, cluster_gap, verify, verify_gap)
    job = _job(n, r, eta, inertia, nu, seed, settings, placement, state, resume, seeds, workers, scheduler, out)
    if resume:  # the physics and the scene come from the checkpoint: a typed value would be ignored
        refuse_typed({"n": ("n", n), "r": ("r", r), "eta": ("eta", eta), "inertia": ("I", inertia), "nu": ("nu", nu),
                      "seed": ("seed", seed), "placement": ("placement", placement), "tc": ("tc", tc),
                      "tc_tangential": ("tc-tangential", tc_tangential)},
                     "not with --resume: the run continues with the value in its checkpoint")
    if job.is_ensemble:
        _ensemble(session, job)
    else:
        _single(session, job)


# -- a single run ------------------------------------------------------------------------------------------------
def _start(job: ManyBodyJob, out) -> tuple:
    """``(params, scene, saved checkpoint, parameters)`` of a single run: a new scene, a state file or a
    checkpoint."""
    parameters = dict(job.parameters)
    if job.resume:
        saved = mb.load_checkpoint(Path(out) / mb.CHECKPOINT_NAME)
        p = saved.params
        parameters.update({"r": [p.r], "eta": p.eta, "I": p.I, "resume": True, "n": saved.n, "box_side": saved.box,
                           "tc": saved.tc.contact_time, "tc_tangential": saved.tc.tangential})
        mb.check_snapshots(job.settings, saved.n)
        return p, None, saved, parameters
    params = CollisionParams(job.r_values[0], job.eta, job.inertia)
    if job.state is not None:
        scene, box_from = read_state_and_box_source(job.state, nu=job.nu)
        parameters["box_from"] = box_from
    else:
        scene = mb.initial_state(job.n, job.nu, seed=job.seed, inertia=job.inertia, rotating=params.rotating,
                                 placement=job.placement)
    parameters.update({"n": scene.n, "box_side": scene.box})
    mb.check_snapshots(job.settings, scene.n)
    return params, scene, None, parameters


def _progress_text(p: Progress) -> str:
    return f"{p.collisions_per_particle:,.1f} coll/disk  T_tr {p.t_tr:.3g}  T_rot {p.t_rot:.3g}"


def _single(session: Session, job: ManyBodyJob) -> None:
    params, scene, saved, parameters = _start(job, session.out)
    if parameters.get("box_from") == BOX_FROM_NU and "nu" not in typed_options(["nu"]):
        session.warn(f"{job.state} records no box side (no 'box' column, no metadata.json beside it): it runs in the "
                     f"box of --nu {job.nu:g}, side {scene.box:.6g}; give --nu if that is not its box")
    checkpoint = session.path(mb.CHECKPOINT_NAME)

    def run():
        with session.observer(f"many-body N={parameters['n']}", None, unit="coll", fields=_progress_text) as observe:
            result = mb.simulate(params, scene, job.settings, observer=observe, checkpoint=checkpoint,
                                 restored=saved)
        if checkpoint is not None:
            session.files.append(mb.CHECKPOINT_NAME)
        return _Reported(result)

    def extra(result):
        return {"box_side": result.box, "verdict": result.verdict,
                "timings_s": {"run": result.wall_time, "total": time.perf_counter() - session.started}}

    run_command(session, run, parameters=parameters, report=_report_single, figures=_single_figures, stdout="summary",
         seed=job.seed, extra_metadata=extra,
         timings=("wall_time_s", "collisions_per_second", "verify_seconds", "verify_seconds_total"))


#: Keys of the summary that describe the line of a collapse (renamed for a run that did not collapse).
LINE_KEYS = ("line_straightness", "line_transverse_rms_diameters", "line_mean_bend_deg")


def _collapsed(result) -> bool:
    """A collapse by the run's own standard: verified (default) or, with --no-verify, a confirmed trigger."""
    return result.verdict in (mb.VERIFIED_COLLAPSE, mb.CONFIRMED_COLLAPSE)


def _labelled_summary(result) -> dict:
    """``result.summary()``; for a run without a confirmed collapse the collapse-line statistics are renamed
    ``last_collisions_*``: they then describe the disks of the last collisions, not a collapse (issue 16 class 9)."""
    summary = result.summary()
    if _collapsed(result):
        return summary
    return {(f"last_collisions_{k}" if k in LINE_KEYS else k): v for k, v in summary.items()}


class _Reported:
    """A many-body result as the command reports it: the result itself, with :func:`_labelled_summary`."""

    def __init__(self, result):
        self._result = result

    def __getattr__(self, name):
        return getattr(self._result, name)

    def summary(self) -> dict:
        return _labelled_summary(self._result)


def _summary_rows(result) -> list:
    line = result.line
    of = "" if _collapsed(result) else "last collisions' "  # no collapse: the line of the last collisions
    rows = [("status", result.status), ("verdict", result.verdict), ("collisions", f"{result.collisions:,}"),
            ("collisions per disk", f"{result.collisions_per_particle:.6g}"), ("time", f"{result.time:.6g}"),
            ("distinct disks in the last 200 collisions", line.disks.size),
            (f"disks in the {of or 'collapse '}cluster / line", f"{line.cluster.size} / {line.chain.size}"),
            (f"{of}line straightness (end-to-end / contour)", f"{line.straightness:.3f}"),
            (f"{of}line transverse rms / diameter", f"{line.transverse_rms:.3f}"),
            (f"{of}line mean bend angle (deg)", f"{line.mean_bend_deg:.1f}"),
            ("triggers passed over", _passed_text(result)),
            ("collisions / s", f"{result.collisions_per_second:,.0f}"),
            ("velocity scale (power of 2)", f"{result.counts['velocity_scale']:g}")]
    if result.tc.active:
        rows.append(("TC model (t_c, tangential)", f"{result.tc.contact_time:g}, {result.tc.tangential}"))
        rows.append(("TC-elastic collisions (share)", f"{result.tc_elastic:,} ({100.0 * result.tc_share:.3g}%)"))
        rows.append(("would-be collapses passed (confirmed triggers)", f"{result.would_be_count:,}"))
    if result.trigger is not None:
        t = result.trigger
        v = result.verification
        rows.insert(2, ("verification", "off (--no-verify)" if v is None else f"{v.word}: {v.reason}"))
        rows.insert(3, ("criterion (float64): raw trigger", f"collision {t['collision']:,}, disks {t['i']} and "
                                                          f"{t['j']}, gap {t['gap']:.3g}"))
        rows.insert(4, ("criterion (float64): confirmation", f"{result.criterion_verdict}: "
                                                             f"{result.confirmation.reason}"))
    return rows


def _passed_text(result) -> str:
    """How many triggers the run went on past, by verdict."""
    counts = result.passed_counts or {}
    if not counts:
        return str(len(result.false_alarms))
    words = {"false_alarm": "verified false alarm", "undecided": "undecided", "unverified": "not verified (cap)",
             "criterion": "unconfirmed, not verified", "same_cascade": "in an unspliced false alarm's cascade"}
    return f"{sum(counts.values())} (" + ", ".join(f"{v} {words.get(k, k)}" for k, v in sorted(counts.items())) + ")"


def _report_single(session: Session, result) -> None:
    """The summary table and message on stderr; ``summary.json`` (with the false alarms) into --out."""
    p = result.params
    session.table(f"many-body: N={result.n}, r={p.r:g}, eta={p.eta:g}, I={p.I:g}, nu={result.nu:.4g}",
                  _summary_rows(result))
    session.info(result.message)
    if result.snapshots_missed:
        asked = ", ".join(f"{2.0 * c / result.n:g}" for c in result.snapshots_missed)
        session.warn(f"--snapshots {asked} (collisions per disk) not taken: the run ended at "
                     f"{result.collisions_per_particle:.6g} collisions per disk")
    if session.out is not None:
        io.write_json(session.path("summary.json"), {**result.summary(),
                                                     "passed_over_trigger_list": result.false_alarms})
        session.files.append("summary.json")


def _single_figures(result):
    from collapsecli.plot import many_body as plot_mb

    p = result.params
    title = f"N = {result.n}, r = {p.r:g}, eta = {p.eta:g}, I = {p.I:g}, nu = {result.nu:.3g}: {result.verdict}"
    if result.trigger is not None and result.settings.verify:
        title += f"\ncriterion (float64 separation test): {result.criterion_verdict}"
    yield "fig6.png", plot_mb.configuration_figure(result.state, result.line, result.events, title=title)
    yield "cooling.png", plot_mb.energy_figure(result.energy, result.cooling_reference, title=title)
    yield from _cooling_figures(result, title)


def _cooling_figures(result, title):
    """The figures of a run past collapse (--tc) or with --snapshots (plot/cooling.py)."""
    if not (result.tc.active or result.snapshots):
        return
    from collapsecli.plot import cooling as plot_cooling

    yield "cooling_log.png", plot_cooling.cooling_log_figure(result.cooling_curves, title=title)
    yield "ratio.png", plot_cooling.ratio_figure(result.cooling_curves, title=title)
    if result.snapshots:
        yield "snapshots.png", plot_cooling.snapshots_figure(result.snapshots, title=title)
        yield "structure_factor.png", plot_cooling.structure_factor_figure(result.snapshots, title=title)


# -- an ensemble -------------------------------------------------------------------------------------------------
def _ensemble(session: Session, job: ManyBodyJob) -> None:
    mb.check_ensemble(job.r_values, job.eta, job.inertia, job.n, job.nu, seeds=job.seeds, workers=job.workers,
                      scheduler=job.scheduler)
    total = len(job.r_values) * job.seeds
    title = (f"N = {job.n}, eta = {job.eta:g}, I = {job.inertia:g}, nu = {job.nu:g}, {job.seeds} runs per r")

    def run():
        with session.observer(f"many-body ensemble N={job.n}", total, unit="runs") as observe:
            started = time.perf_counter()
            return mb.ensemble(job.r_values, job.eta, job.inertia, job.n, job.nu, seeds=job.seeds, seed=job.seed,
                               settings=job.settings, placement=job.placement, workers=job.workers,
                               scheduler=job.scheduler, observer=lambda done, tot, member: observe(
                                   Progress("runs", done, tot, "runs", time.perf_counter() - started)))

    report, figures = ensemble_outputs(f"many-body ensemble: N={job.n}, eta={job.eta:g}, I={job.inertia:g}, "
                                       f"nu={job.nu:g}, {job.seeds} runs per r", title)

    run_command(session, run, parameters=job.parameters, report=report, figures=figures, stdout="ensemble.csv",
         seed=job.seed, extra_metadata=lambda result: {"seeds": job.seeds, "workers": job.workers,
                                                       "scheduler": job.scheduler})


#: Files ``collapse critical-r`` writes into its folder.
CRITICAL_OUTPUT_FILES = ("critical_r.csv", "critical_r.png")


def critical_r_command(
    folder: Annotated[Path, typer.Argument(help="Output of examples/critical_r_ensemble.sh: SERIES/nN_rR/"
                                           "ensemble_runs.csv, one ensemble per point.")],
    out: OutOption = None,
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
):
    """The paper's critical r, verified (Sec. V): from the ensembles of FOLDER, the fraction of runs with a verified
    collapse within the cap per series, N and r, with 95% Wilson intervals, and the r where it crosses 1/2 (linear
    between neighbouring r; interval where the Wilson band crosses 1/2). Small boxes that froze into one cluster
    before any trigger, and runs left undecided, are counted apart. Writes critical_r.csv, critical_r.png and
    metadata.json into --out (default: FOLDER). The N = 1024 points of the rotating series also serve the size
    series (fraction against N); a series 'size_X' borrows the points of series X. 3D folders
    (examples/critical_r_3d.sh, rows with dim = 3) are read the same way and labelled in spheres."""
    import csv

    root = Path(folder)
    if not root.is_dir():
        raise ParameterError("folder", str(folder), "a folder written by examples/critical_r_ensemble.sh")
    rows = []
    for path in sorted(root.glob("*/n*_r*/ensemble_runs.csv")):
        series, point = path.parent.parent.name, path.parent.name
        n = int(point[1:].split("_r")[0])
        with open(path, newline="") as handle:
            rows += [{**row, "series": series, "n": n} for row in csv.DictReader(handle)]
    if not rows:
        raise ParameterError("folder", str(folder), "holds no SERIES/nN_rR/ensemble_runs.csv")
    dims = {int(float(row.get("dim") or 2)) for row in rows}  # 2D ensembles write no dim column
    if len(dims) > 1:
        raise ParameterError("folder", str(folder), "ensembles of one dimension (it holds 2D and 3D ones)")
    # a size series borrows its base series' points at its r values: 'size' the rotating one's (2D), 'size_X' X's
    for name in sorted({row["series"] for row in rows if row["series"] == "size" or row["series"].startswith("size_")}):
        base = "rotating" if name == "size" else name[len("size_"):]
        own = [row for row in rows if row["series"] == name]
        sizes, own_n = {round(float(row["r"]), 10) for row in own}, {int(row["n"]) for row in own}
        rows += [{**row, "series": name} for row in rows if row["series"] == base
                 and round(float(row["r"]), 10) in sizes and int(row["n"]) not in own_n]
    session = Session("critical-r", fmt=fmt, out=root if out is None else out, quiet=quiet,
                      writes=CRITICAL_OUTPUT_FILES)

    def report(session, result):
        table = [(s, int(n), f"{r:g}", int(k), int(c), f"{f:.3f}", f"[{lo:.3f}, {hi:.3f}]", int(fz), int(u))
                 for s, n, r, k, c, f, lo, hi, fz, u in zip(result.series, result.n, result.r, result.runs,
                                                            result.collapsed, result.fraction, result.ci_low,
                                                            result.ci_high, result.frozen, result.undecided)]
        session.table("verified collapses within the cap (fraction over decided runs, 95% Wilson interval)", table,
                      header=("series", "N", "r", "decided", "collapsed", "fraction", "95% interval", "frozen",
                              "undecided"))
        for c in result.crossings:
            session.info(f"{c.series} N={c.n}: {c.note}")
        session.info(f"wall time of the runs {result.wall_time.sum():.0f} s, of it verifying "
                     f"{result.verify_time.sum():.0f} s ({100 * result.verify_time.sum() / max(result.wall_time.sum(), 1e-9):.0f}%)")

    def figures(result):
        from collapsecli.plot import critical_r as plot_critical

        what = "rough spheres in 3D" if result.dim == 3 else "Sec. V"
        yield "critical_r.png", plot_critical.critical_r_figure(
            result, title=f"{what}: runs with a verified collapse within the cap (95% Wilson intervals)")

    run_command(session, lambda: mb.critical_r(rows, dim=dims.pop()), parameters={"folder": str(root)}, report=report,
                figures=figures, stdout={OutputFormat.csv: "critical_r.csv", OutputFormat.json: "summary"}.get(fmt))
