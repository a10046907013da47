"""``collapse many-body``: event-driven simulation of N rough inelastic disks until inelastic collapse (Sec. V).

One run (a single r and ``--seeds 1``): the Fig. 6 figure, state.csv, events.csv, energy.csv, cooling figure,
summary. An ensemble (several r values and/or ``--seeds K``): the fraction of runs that collapse against r, on
local worker processes or a dask cluster (``--scheduler``).

The command is options -> a frozen :class:`ManyBodyJob` -> one core call (:func:`collapsecli.core.many_body.
simulate`, :func:`~collapsecli.core.many_body.resume` or :func:`~collapsecli.core.many_body.ensemble`) ->
:func:`collapsecli.cli.common.run_command`, which writes the result's tables, figures and metadata.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional

import typer

from collapsecli import io
from collapsecli.cli.common import (FormatOption, OutOption, OutputFormat, QuietOption, SeedOption, Session,
                                    VerboseOption, parse_values, run_command)
from collapsecli.core import many_body as mb
from collapsecli.core.errors import ParameterError, RunError
from collapsecli.core.params import CollisionParams, inertia_coefficient
from collapsecli.core.run import Progress
from collapsecli.io.scenes import read_state

# -- options -----------------------------------------------------------------------------------------------------
NOption = Annotated[int, typer.Option("--n", help="Number of disks, 2 <= n <= about 1e7 at nu = 0.22 (the bound "
                                      "follows from memory per disk; ignored with --state).")]
ROption = Annotated[str, typer.Option("--r", help="Normal restitution 0 <= r <= 1; a list or range "
                                      "(0.5,0.6 or 0.5:0.8:0.05) runs an ensemble.")]
EtaOption = Annotated[float, typer.Option("--eta", help="Tangential restitution -1 <= eta <= 1 "
                                          "(1 smooth: no spins; -1 perfectly rough).")]
InertiaOption = Annotated[str, typer.Option("--I", help="Moment of inertia about the centre / (m R^2), or a body: "
                                            "paper (1.5, default), disk (0.5), sphere (0.4), ring (1.0).")]
NuOption = Annotated[float, typer.Option("--nu", help="Area fraction of the disks.")]
GapOption = Annotated[float, typer.Option("--gap", "--threshold", help="Separation criterion: collapse when right "
                                          "after a collision the next pair's gap is below this (units of R).")]
MaxCollisionsOption = Annotated[Optional[int], typer.Option("--max-collisions", help="Cap on collisions, "
                                                            "1 <= max-collisions <= 1e15.")]
MaxCppOption = Annotated[float, typer.Option("--max-cpp", help="Cap on collisions per disk (2 C / N), > 0; "
                                             "0: none.")]
MaxWallOption = Annotated[Optional[float], typer.Option("--max-wall", help="Cap on wall time per run, seconds.")]
EventsOption = Annotated[int, typer.Option("--events", help="Last collisions kept in events.csv, "
                                           "200 <= events <= 1e7.")]
StateOption = Annotated[Optional[Path], typer.Option(
    "--state", help="Start a NEW run from a configuration state.csv (x, y, vx, vy, omega) or state.npz (the same "
    "arrays; what a run of more than 100,000 disks writes): fresh predictions, "
    "clock and counters, so it does not repeat the run that wrote it; the box side comes from metadata.json "
    "beside it (its n must match), else from --nu. To continue a run, use --resume.")]
ResumeOption = Annotated[bool, typer.Option(
    "--resume", help="Continue the run saved in --out DIR (checkpoint.npz: every engine array, clock, velocity "
    "scale, time origin, counters, event queue; written every 30 s, at the end and on Ctrl-C / SIGTERM) bit for "
    "bit: r, eta, I and the scene come from the checkpoint, the caps from this command line and count from the "
    "run's start (N collisions, then --resume --max-collisions 2N = 2N in one go).")]
PlacementOption = Annotated[str, typer.Option("--placement", help="Initial positions: 'random' (random sequential "
                                              "addition, nu <= 0.45) or 'lattice' (jiggled square lattice).")]
RescaleOption = Annotated[bool, typer.Option("--rescale/--no-rescale", help="Rescale the velocities of a cooling "
                                             "system by powers of two (exact; the factor is recorded).")]
FalseAlarmOption = Annotated[bool, typer.Option("--stop-on-false-alarm", help="Stop at the first raw trigger even "
                                                "if it is not confirmed.")]
SeedsOption = Annotated[int, typer.Option("--seeds", help="Runs per r value (ensemble), 1 <= seeds <= 1e6.")]
WorkersOption = Annotated[Optional[int], typer.Option("--workers", help="Local worker processes for an ensemble "
                                                      "(default: all cores).")]
SchedulerOption = Annotated[Optional[str], typer.Option("--scheduler", help="dask.distributed scheduler "
                                                        "tcp://HOST:PORT for an ensemble.")]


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


def _settings(threshold, max_collisions, max_cpp, max_wall, events, rescale, stop_on_false_alarm):
    if max_cpp is not None and max_cpp == max_cpp and max_cpp < 0:  # nan is left to RunSettings ("finite")
        raise ParameterError("max_cpp", max_cpp, "max_cpp > 0, or 0 for no cap")
    return mb.RunSettings(gap_threshold=threshold, max_collisions=max_collisions,
                          max_collisions_per_particle=None if max_cpp == 0 else max_cpp,
                          max_wall_time=max_wall, keep_events=events, rescale=rescale,
                          stop_on_false_alarm=stop_on_false_alarm)


def _check_modes(job: ManyBodyJob, out) -> None:
    """--state, --resume and an ensemble exclude one another; --resume needs --out."""
    if job.resume and out is None:
        raise ParameterError("resume", True, "--resume together with --out DIR (the checkpoint lives there)")
    if job.resume and job.state is not None:
        raise ParameterError("state", str(job.state), "either --state (a new run) or --resume (the same run), not "
                                                      "both")
    if job.is_ensemble and job.state is not None:
        raise ParameterError("state", str(job.state), "a single run (one r value, --seeds 1)")
    if job.is_ensemble and job.resume:
        raise ParameterError("resume", True, "a single run (one r value, --seeds 1)")


def _job(n, r, eta, inertia, nu, seed, settings: mb.RunSettings, placement, state, resume, seeds, workers,
         scheduler, out) -> ManyBodyJob:
    """The validated job (ParameterError, exit 2, before any work or output)."""
    r_values = tuple(float(v) for v in parse_values(r, "r"))
    inertia = inertia_coefficient(inertia)
    CollisionParams(r_values[0], eta, inertia)
    if seeds < 1:
        raise ParameterError("seeds", seeds, "seeds >= 1")
    if state is None:
        mb.check_disk_count(n, mb.check_area_fraction(nu))
    s = settings
    parameters = {"n": n, "r": list(r_values), "eta": eta, "I": inertia, "nu": nu, "threshold": s.gap_threshold,
                  "max_collisions": s.max_collisions, "max_cpp": s.max_collisions_per_particle or 0.0,
                  "max_wall": s.max_wall_time, "events": s.keep_events, "placement": placement,
                  "rescale": s.rescale, "stop_on_false_alarm": s.stop_on_false_alarm,
                  "state": None if state is None else str(state)}
    job = ManyBodyJob(r_values, eta, inertia, n, nu, seed, settings, placement, state, resume, seeds, workers,
                      scheduler, parameters)
    _check_modes(job, out)
    return job


def many_body_command(n: NOption = 1024, r: ROption = "0.7", eta: EtaOption = 0.3, inertia: InertiaOption = "paper",
                      nu: NuOption = mb.DEFAULT_NU, seed: SeedOption = 0, threshold: GapOption = mb.DEFAULT_THRESHOLD,
                      max_collisions: MaxCollisionsOption = None, max_cpp: MaxCppOption = 1e5,
                      max_wall: MaxWallOption = None, events: EventsOption = 1000, state: StateOption = None,
                      resume: ResumeOption = False, placement: PlacementOption = "random",
                      rescale: RescaleOption = True, stop_on_false_alarm: FalseAlarmOption = False,
                      seeds: SeedsOption = 1, workers: WorkersOption = None, scheduler: SchedulerOption = None,
                      out: OutOption = None, fmt: FormatOption = OutputFormat.table, quiet: QuietOption = False,
                      verbose: VerboseOption = False):
    """Event-driven many-body simulation of rough inelastic disks in a periodic box until inelastic collapse.

    Units: disk radius R = 1, mass 1, initial temperature <v_x^2> = 1. Writes (with --out) fig6.png, state.csv,
    events.csv, energy.csv, cooling.png, summary.json, checkpoint.npz and metadata.json; an ensemble writes
    ensemble.csv, ensemble_runs.csv and ensemble.png. Above 100,000 disks the final state is state.npz (binary
    float64 arrays x, y, vx, vy, omega; numpy.load or --state read it) instead of state.csv; above 20,000 disks
    Fig. 6 shows the box as a density map beside the zoom.

    --state FILE starts a new run from a configuration; --resume continues the run saved in --out bit for bit.
    """
    session = Session("many-body", fmt, out, quiet, verbose)
    settings = _settings(threshold, max_collisions, max_cpp, max_wall, events, rescale, stop_on_false_alarm)
    job = _job(n, r, eta, inertia, nu, seed, settings, placement, state, resume, seeds, workers, scheduler, out)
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
        parameters.update({"r": [p.r], "eta": p.eta, "I": p.I, "resume": True, "n": saved.n, "box_side": saved.box})
        return p, None, saved, parameters
    params = CollisionParams(job.r_values[0], job.eta, job.inertia)
    if job.state is not None:
        scene = read_state(job.state, nu=job.nu)
    else:
        scene = mb.initial_state(job.n, job.nu, seed=job.seed, inertia=job.inertia, rotating=params.rotating,
                                 placement=job.placement)
    parameters.update({"n": scene.n, "box_side": scene.box})
    return params, scene, None, parameters


def _progress_text(p: Progress) -> str:
    return f"{p.collisions_per_particle:,.1f} coll/disk  T_tr {p.t_tr:.3g}  T_rot {p.t_rot:.3g}"


def _single(session: Session, job: ManyBodyJob) -> None:
    params, scene, saved, parameters = _start(job, session.out)
    checkpoint = session.path(mb.CHECKPOINT_NAME)

    def run():
        with session.observer(f"many-body N={parameters['n']}", None, unit="coll", fields=_progress_text) as observe:
            result = mb.simulate(params, scene, job.settings, observer=observe, checkpoint=checkpoint,
                                 restored=saved)
        if checkpoint is not None:
            session.files.append(mb.CHECKPOINT_NAME)
        return result

    def extra(result):
        return {"box_side": result.box, "verdict": result.verdict,
                "timings_s": {"run": result.wall_time, "total": time.perf_counter() - session.started}}

    run_command(session, run, parameters=parameters, report=_report_single, figures=_single_figures, stdout="summary",
         seed=job.seed, extra_metadata=extra)


def _summary_rows(result) -> list:
    line = result.line
    rows = [("status", result.status), ("verdict", result.verdict), ("collisions", f"{result.collisions:,}"),
            ("collisions per disk", f"{result.collisions_per_particle:.6g}"), ("time", f"{result.time:.6g}"),
            ("distinct disks in the last 200 collisions", line.disks.size),
            ("disks in the collapse cluster / line", f"{line.cluster.size} / {line.chain.size}"),
            ("line straightness (end-to-end / contour)", f"{line.straightness:.3f}"),
            ("line transverse rms / diameter", f"{line.transverse_rms:.3f}"),
            ("line mean bend angle (deg)", f"{line.mean_bend_deg:.1f}"),
            ("unconfirmed triggers passed over", len(result.false_alarms)),
            ("collisions / s", f"{result.collisions_per_second:,.0f}"),
            ("velocity scale (power of 2)", f"{result.counts['velocity_scale']:g}")]
    if result.trigger is not None:
        t = result.trigger
        rows.insert(2, ("raw trigger", f"collision {t['collision']:,}, disks {t['i']} and {t['j']}, gap {t['gap']:.3g}"))
        rows.insert(3, ("confirmation", result.confirmation.reason))
    return rows


def _report_single(session: Session, result) -> None:
    """The summary table and message on stderr; ``summary.json`` (with the false alarms) into --out."""
    p = result.params
    session.table(f"many-body: N={result.n}, r={p.r:g}, eta={p.eta:g}, I={p.I:g}, nu={result.nu:.4g}",
                  _summary_rows(result))
    session.info(result.message)
    if session.out is not None:
        io.write_json(session.path("summary.json"), {**result.summary(), "false_alarm_list": result.false_alarms})
        session.files.append("summary.json")


def _single_figures(result):
    from collapsecli.plot import many_body as plot_mb

    p = result.params
    title = f"N = {result.n}, r = {p.r:g}, eta = {p.eta:g}, I = {p.I:g}, nu = {result.nu:.3g}: {result.verdict}"
    yield "fig6.png", plot_mb.configuration_figure(result.state, result.line, result.events, title=title)
    yield "cooling.png", plot_mb.energy_figure(result.energy, result.cooling_reference, title=title)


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

    def report(session, result):
        rows = [(f"{r:g}", int(k), int(c), int(cap), int(u), f"{f:.3f} +- {e:.3f}", f"[{lo:.3f}, {hi:.3f}]")
                for r, k, c, cap, u, f, e, lo, hi in zip(result.r, result.runs, result.collapsed, result.capped,
                                                         result.undecided, result.fraction, result.stderr,
                                                         result.ci_low, result.ci_high)]
        session.table(f"many-body ensemble: N={job.n}, eta={job.eta:g}, I={job.inertia:g}, nu={job.nu:g}, "
                      f"{job.seeds} runs per r (fraction collapsing within the collision cap, over decided runs)",
                      rows, header=("r", "decided", "collapsed", "capped", "undecided", "fraction", "95% interval"))
        session.info(result.message)

    def figures(result):
        from collapsecli.plot import many_body as plot_mb

        yield "ensemble.png", plot_mb.ensemble_figure(result, title=title)

    run_command(session, run, parameters=job.parameters, report=report, figures=figures, stdout="ensemble.csv",
         seed=job.seed, extra_metadata=lambda result: {"seeds": job.seeds, "workers": job.workers,
                                                       "scheduler": job.scheduler})
