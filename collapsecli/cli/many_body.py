"""``collapse many-body``: event-driven simulation of N rough inelastic disks until inelastic collapse (Sec. V).

One run (a single r and ``--seeds 1``): the Fig. 6 figure, state.csv, events.csv, energy.csv, cooling figure,
summary. An ensemble (several r values and/or ``--seeds K``): the fraction of runs that collapse against r, on
local worker processes or a dask cluster (``--scheduler``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
import typer

from collapsecli import io
from collapsecli.cli.common import (FormatOption, OutOption, OutputFormat, QuietOption, SeedOption, Session,
                                    VerboseOption, parse_values)
from collapsecli.core import many_body as mb
from collapsecli.core.errors import ParameterError, RunError
from collapsecli.core.params import CollisionParams, check_range, inertia_coefficient


def _settings(threshold, max_collisions, max_cpp, max_wall, events, rescale, stop_on_false_alarm):
    if max_cpp is not None and max_cpp == max_cpp and max_cpp < 0:  # nan is left to RunSettings ("finite")
        raise ParameterError("max_cpp", max_cpp, "max_cpp > 0, or 0 for no cap")
    return mb.RunSettings(threshold=threshold, max_collisions=max_collisions,
                          max_collisions_per_particle=None if max_cpp == 0 else max_cpp,
                          max_wall_time=max_wall, keep_events=events, rescale=rescale,
                          stop_on_false_alarm=stop_on_false_alarm)


def many_body_command(
    n: Annotated[int, typer.Option("--n", help="Number of disks, 2 <= n <= about 1e7 at nu = 0.22 (the bound follows "
                                  "from memory per disk; ignored with --state).")] = 1024,
    r: Annotated[str, typer.Option("--r", help="Normal restitution 0 <= r <= 1; a list or range "
                                   "(0.5,0.6 or 0.5:0.8:0.05) runs an ensemble.")] = "0.7",
    eta: Annotated[float, typer.Option("--eta", help="Tangential restitution -1 <= eta <= 1 "
                                       "(1 smooth: no spins; -1 perfectly rough).")] = 0.3,
    inertia: Annotated[str, typer.Option("--I", help="Moment of inertia about the centre / (m R^2), or a body: "
                                         "paper (1.5, default), disk (0.5), sphere (0.4), ring (1.0).")] = "paper",
    nu: Annotated[float, typer.Option("--nu", help="Area fraction of the disks.")] = mb.DEFAULT_NU,
    seed: SeedOption = 0,
    threshold: Annotated[float, typer.Option("--gap", "--threshold", help="Separation criterion: collapse when right after "
                                             "a collision the next pair's gap is below this (units of R).")]
    = mb.DEFAULT_THRESHOLD,
    max_collisions: Annotated[Optional[int], typer.Option("--max-collisions", help="Cap on collisions, "
                                                              "1 <= max-collisions <= 1e15.")] = None,
    max_cpp: Annotated[float, typer.Option("--max-cpp", help="Cap on collisions per disk (2 C / N), > 0; "
                                        "0: none.")]
    = 1e5,
    max_wall: Annotated[Optional[float], typer.Option("--max-wall", help="Cap on wall time per run, seconds.")]
    = None,
    events: Annotated[int, typer.Option("--events", help="Last collisions kept in events.csv, "
                                          "200 <= events <= 1e7.")] = 1000,
    state: Annotated[Optional[Path], typer.Option("--state", help="Start a NEW run from a configuration "
                                                  "state.csv (x, y, vx, vy, omega): fresh predictions, clock and "
                                                  "counters, so it does not repeat the run that wrote it; the box "
                                                  "side comes from metadata.json beside it (its n must match), "
                                                  "else from --nu. To continue a run, use --resume.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run saved in --out DIR "
                                         "(checkpoint.npz: every engine array, clock, velocity scale, time origin, "
                                         "counters, event queue; written every 30 s, at the end and on Ctrl-C / "
                                         "SIGTERM) bit for bit: r, eta, I and the scene come from the checkpoint, "
                                         "the caps from this command line and count from the run's start "
                                         "(N collisions, then --resume --max-collisions 2N = 2N in one go).")]
    = False,
    placement: Annotated[str, typer.Option("--placement", help="Initial positions: 'random' (random sequential "
                                           "addition, nu <= 0.45) or 'lattice' (jiggled square lattice).")]
    = "random",
    rescale: Annotated[bool, typer.Option("--rescale/--no-rescale", help="Rescale the velocities of a cooling "
                                          "system by powers of two (exact; the factor is recorded).")] = True,
    stop_on_false_alarm: Annotated[bool, typer.Option("--stop-on-false-alarm", help="Stop at the first raw "
                                                      "trigger even if it is not confirmed.")] = False,
    seeds: Annotated[int, typer.Option("--seeds", help="Runs per r value (ensemble), "
                                          "1 <= seeds <= 1e6.")] = 1,
    workers: Annotated[Optional[int], typer.Option("--workers", help="Local worker processes for an ensemble "
                                                   "(default: all cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="dask.distributed scheduler "
                                                     "tcp://HOST:PORT for an ensemble.")] = None,
    out: OutOption = None,
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    """Event-driven many-body simulation of rough inelastic disks in a periodic box until inelastic collapse.

    Units: disk radius R = 1, mass 1, initial temperature <v_x^2> = 1. Writes (with --out) fig6.png, state.csv,
    events.csv, energy.csv, cooling.png, summary.json, checkpoint.npz and metadata.json; an ensemble writes
    ensemble.csv, ensemble_runs.csv and ensemble.png.

    --state FILE starts a new run from a configuration; --resume continues the run saved in --out bit for bit.
    """
    session = Session("many-body", fmt, out, quiet, verbose)
    r_values = parse_values(r, "r")
    I_value = inertia_coefficient(inertia)
    CollisionParams(float(r_values[0]), eta, I_value)  # validate before any work
    if seeds < 1:
        raise ParameterError("seeds", seeds, "seeds >= 1")
    if state is None:
        mb.check_disk_count(n, check_range("nu", nu, 0.0, math.pi / 4, lo_open=True, hi_open=True))
    settings = _settings(threshold, max_collisions, max_cpp, max_wall, events, rescale, stop_on_false_alarm)
    parameters = {"n": n, "r": [float(v) for v in r_values], "eta": eta, "I": I_value, "nu": nu,
                  "threshold": threshold, "max_collisions": max_collisions, "max_cpp": max_cpp,
                  "max_wall": max_wall, "events": events, "placement": placement, "rescale": rescale,
                  "stop_on_false_alarm": stop_on_false_alarm, "state": None if state is None else str(state)}
    if resume and out is None:
        raise ParameterError("resume", True, "--resume together with --out DIR (the checkpoint lives there)")
    if resume and state is not None:
        raise ParameterError("state", str(state), "either --state (a new run) or --resume (the same run), not both")
    if len(r_values) > 1 or seeds > 1:
        if state is not None:
            raise ParameterError("state", str(state), "a single run (one r value, --seeds 1)")
        if resume:
            raise ParameterError("resume", True, "a single run (one r value, --seeds 1)")
        _ensemble(session, r_values, eta, I_value, n, nu, seeds, seed, settings, placement, workers, scheduler,
                  parameters)
        return
    params = CollisionParams(float(r_values[0]), eta, I_value)
    saved = None
    if resume:
        saved = mb.load_checkpoint(Path(out) / mb.CHECKPOINT_NAME)
        params = saved.params
        n_disks, box = saved.arrays["P"].shape[0], saved.box
        parameters.update({"r": [params.r], "eta": params.eta, "I": params.I, "resume": True})
    else:
        if state is not None:
            scene = mb.read_state(state, nu=nu)
        else:
            scene = mb.initial_state(n, nu, seed=seed, inertia=I_value, rotating=params.rotating,
                                     placement=placement)
        n_disks, box = scene.n, scene.box
    parameters.update({"n": n_disks, "box_side": box})
    checkpoint = session.path(mb.CHECKPOINT_NAME)
    with session.progress(f"many-body N={n_disks}", None, unit="coll") as advance:
        last = [None]

        def observer(p: mb.Progress):
            if last[0] is None:  # a resumed run starts at its saved count
                last[0] = 0 if saved is None else int(saved.series["collisions"][-1])
            advance(p.collisions - last[0], description=(
                f"N={n_disks} {p.collisions_per_particle:,.1f} coll/disk  T_tr {p.t_tr:.3g}  T_rot {p.t_rot:.3g}"))
            last[0] = p.collisions

        if saved is not None:
            result = mb.simulate(params, None, settings, observer=observer, checkpoint=checkpoint, restored=saved)
        else:
            result = mb.simulate(params, scene, settings, observer=observer, checkpoint=checkpoint)
    if checkpoint is not None:
        session.files.append(mb.CHECKPOINT_NAME)
    summary = result.summary()
    rows = [("status", result.status), ("verdict", result.verdict), ("collisions", f"{result.collisions:,}"),
            ("collisions per disk", f"{result.collisions_per_particle:.6g}"), ("time", f"{result.time:.6g}"),
            ("distinct disks in the last 200 collisions", result.line.disks.size),
            ("disks in the collapse cluster / line", f"{result.line.cluster.size} / {result.line.chain.size}"),
            ("line straightness (end-to-end / contour)", f"{result.line.straightness:.3f}"),
            ("line transverse rms / diameter", f"{result.line.transverse_rms:.3f}"),
            ("line mean bend angle (deg)", f"{result.line.mean_bend_deg:.1f}"),
            ("unconfirmed triggers passed over", len(result.false_alarms)),
            ("collisions / s", f"{result.collisions_per_second:,.0f}"),
            ("velocity scale (power of 2)", f"{result.counts['velocity_scale']:g}")]
    if result.trigger is not None:
        rows.insert(2, ("raw trigger", f"collision {result.trigger['collision']:,}, disks {result.trigger['i']} "
                                       f"and {result.trigger['j']}, gap {result.trigger['gap']:.3g}"))
        rows.insert(3, ("confirmation", result.confirmation.reason))
    session.table(f"many-body: N={result.n}, r={params.r:g}, eta={params.eta:g}, I={params.I:g}, nu={result.nu:.4g}",
                  rows)
    session.info(result.message)
    session.emit_object(summary)
    result = _write_outputs(session, result, lambda res: _write_single(session, res, params, parameters, seed))
    if result.status in ("precision_lost", "max_events"):
        raise RunError(result.message)
    if result.status == "interrupted":
        raise typer.Exit(130)


def _write_single(session, result, params, parameters, seed):
    """The files of a single run into --out (nothing without --out)."""
    if session.out is None:
        return
    summary = result.summary()
    from collapsecli.plot import many_body as plot_mb

    energy = result.energy
    ref_tr, ref_rot = mb.homogeneous_cooling(params, result.nu, float(energy["t_tr"][0]),
                                             float(energy["t_rot"][0]), energy["time"] - energy["time"][0])
    session.write_csv("state.csv", result.state.columns())
    session.write_csv("events.csv", result.events)
    session.write_csv("energy.csv", {**energy, "t_tr_homogeneous": ref_tr, "t_rot_homogeneous": ref_rot})
    io.write_json(session.path("summary.json"), {**summary, "false_alarm_list": result.false_alarms})
    session.files.append("summary.json")
    title = (f"N = {result.n}, r = {params.r:g}, eta = {params.eta:g}, I = {params.I:g}, nu = {result.nu:.3g}: "
             f"{result.verdict}")
    session.save_figure("fig6.png", plot_mb.configuration_figure(result.state, result.line, result.events,
                                                                  title=title))
    session.save_figure("cooling.png", plot_mb.energy_figure(
        energy, {"time": energy["time"], "t_tr": ref_tr, "t_rot": ref_rot}, title=title))
    session.write_metadata(parameters, seed=seed, status=result.status, message=result.message,
                           timings={"run": result.wall_time},
                           extra={"box_side": result.box, "verdict": result.verdict, "summary": summary})


def _write_outputs(session, result, write):
    """Write the outputs; a Ctrl-C / SIGTERM while writing marks the result interrupted and writes them again.

    The CLI's signal handler raises only for the first signal and holds off the next ones, so the second pass
    completes: the folder never ends without its metadata.json because the signal came during the figures.
    """
    try:
        write(result)
    except KeyboardInterrupt:
        result = replace(result, status="interrupted",
                         message=result.message + "; interrupted while writing the outputs (the runs had ended)")
        write(result)
    return result


def _ensemble(session, r_values, eta, I_value, n, nu, seeds, seed, settings, placement, workers, scheduler,
              parameters):
    mb.check_ensemble(r_values, eta, I_value, n, nu, seeds=seeds, workers=workers, scheduler=scheduler)
    total = len(r_values) * seeds
    with session.progress(f"many-body ensemble N={n}", total, unit="runs") as advance:
        result = mb.ensemble(r_values, eta, I_value, n, nu, seeds=seeds, seed=seed, settings=settings,
                             placement=placement, workers=workers, scheduler=scheduler,
                             observer=lambda done, tot, member: advance(1))
    rows = [(f"{r:g}", int(k), int(c), int(cap), int(u), f"{f:.3f} +- {e:.3f}", f"[{lo:.3f}, {hi:.3f}]")
            for r, k, c, cap, u, f, e, lo, hi in zip(result.r, result.runs, result.collapsed, result.capped,
                                                     result.undecided, result.fraction, result.stderr,
                                                     result.ci_low, result.ci_high)]
    session.table(f"many-body ensemble: N={n}, eta={eta:g}, I={I_value:g}, nu={nu:g}, {seeds} runs per r "
                  "(fraction collapsing within the collision cap, over decided runs)", rows,
                  header=("r", "decided", "collapsed", "capped", "undecided", "fraction", "95% interval"))
    session.info(result.message)
    session.emit(result.columns())

    def write(res):
        if session.out is None:
            return
        from collapsecli.plot import many_body as plot_mb

        session.write_csv("ensemble.csv", res.columns())
        if res.members:
            session.write_csv("ensemble_runs.csv", io.rows_to_columns(res.members))
        session.save_figure("ensemble.png", plot_mb.ensemble_figure(
            res, title=f"N = {n}, eta = {eta:g}, I = {I_value:g}, nu = {nu:g}, {seeds} runs per r"))
        session.write_metadata(parameters, seed=seed, status=res.status, message=res.message,
                               extra={"seeds": seeds, "workers": workers, "scheduler": scheduler})

    result = _write_outputs(session, result, write)
    if result.status == "interrupted":
        raise typer.Exit(130)
