"""``collapse probability``: Monte Carlo collapse probabilities of three disks over (r, eta) (paper Figs. 4, 5)."""

from __future__ import annotations

import contextlib
import math
import signal
from typing import Annotated, Optional

import numpy as np
import typer

from collapsecli.cli.common import (FormatOption, OutOption, OutputFormat, QuietOption, Session, VerboseOption,
                                    parse_values)
from collapsecli.core import monte_carlo as mc
from collapsecli.core.backend import (DEFAULT_CONNECT_TIMEOUT, MAX_CONNECT_TIMEOUT, MAX_WORKERS,
                                      check_backend_options, open_backend)
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.kernels.monte_carlo import THETA_BIN_DEG, THETA_BINS, collision_bin_edges
from collapsecli.kernels.status import COLLAPSED, FLEW_APART, MAX_COLLISIONS, PRECISION_LOST

HELP = f"""Collapse probability of three rough inelastic disks by Monte Carlo (paper Figs. 4 and 5).

Each trial: three disks (radius 1, mass 1) with centres uniform in a square of side L = sqrt(3 pi / nu),
the whole configuration redrawn if any pair overlaps; velocities normal (mean 0, variance 1 per component);
spins normal (mean 0, variance 1/I; not drawn for eta = 1); then the centre-of-mass frame. The float64
three-body engine runs until the disks fly apart, collapse (gap of the next colliding pair below --gap right
after a collision), lose precision or reach --max-collisions. p = collapses / trials with a Wilson 95%
interval (for no collapse: its upper bound).

--r and --eta take a value, a list 0.1,0.2 or an inclusive range START:STOP:STEP; every (r, eta) pair is run.
Trials run in chunks of --chunk-size with independent seeded streams, so the counts depend only on (--seed,
--trials, --chunk-size): identical on 1 process, N processes or a dask cluster (--scheduler tcp://HOST:PORT).
With --out DIR every finished chunk is appended to DIR/{mc.CHECKPOINT_NAME}; after an interruption (Ctrl-C,
SIGTERM, a kill) --resume continues to the same counts (a torn last line is re-run; any other line that is not a
consistent chunk record of this run is refused, naming the line). Files: probability.csv, theta_hist.csv,
collisions_hist.csv, fig4_probability.png, fig5_theta.png, metadata.json (verification.csv with --verify).
"""

RValues = Annotated[str, typer.Option("--r", help="Normal restitution(s) r in [0, 1]: 0.1, 0.1,0.2 or 0.05:0.3:0.05.")]
EtaValues = Annotated[str, typer.Option("--eta", help="Tangential restitution(s) eta in [-1, 1] (1: smooth, "
                                        "no spin); list or range like --r.")]
IOption = Annotated[str, typer.Option("--I", help="Moment of inertia about the centre / (m R^2), > 0, or a body "
                                      "name: paper (1.5, the paper's value), disk (0.5), sphere (0.4), ring (1.0).")]
TrialsOption = Annotated[str, typer.Option("--trials", help="Trials per (r, eta) point, 1 <= trials <= 1e15; "
                                           "1e7 notation accepted.")]


def _install_sigterm():
    """Turn SIGTERM into KeyboardInterrupt for the duration of the run (the core then keeps what finished)."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
        return signal.signal(signal.SIGTERM, handler)
    return None


def probability_command(
    r: RValues = "0.1",
    eta: EtaValues = "0.05",
    inertia: IOption = "1.5",
    trials: TrialsOption = "1e5",
    nu: Annotated[float, typer.Option("--nu", help=f"Area fraction of the placement square, 0 < nu <= "
                                      f"{mc.NU_MAX:g}; side L = sqrt(3 pi / nu).")] = mc.DEFAULT_NU,
    gap: Annotated[float, typer.Option("--gap", "--threshold", help="Separation criterion: collapse if the gap of the next "
                                       "colliding pair is below this (units of R) right after a collision; "
                                       f"{mc.MIN_GAP:g} <= gap < 1.")] = mc.DEFAULT_GAP,
    max_collisions: Annotated[str, typer.Option("--max-collisions", help="Collision cap per trial, "
                                                "1 <= max-collisions <= 1e9.")] = str(mc.DEFAULT_MAX_COLLISIONS),
    seed: Annotated[int, typer.Option("--seed", help="Root seed of the chunk streams, 0 <= seed <= "
                                      "2^63 - 1; recorded in metadata.json.")] = 0,
    chunk_size: Annotated[str, typer.Option("--chunk-size", help="Trials per chunk (one random stream and one "
                                            "checkpoint line each), 1 <= chunk-size <= 1e9.")] = str(
        mc.DEFAULT_CHUNK_SIZE),
    workers: Annotated[Optional[int], typer.Option("--workers", help="Local worker processes, 1 <= workers <= "
                                                   f"{MAX_WORKERS} (default: all cores; 1 runs in this "
                                                   "process).")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", help="Run the chunks on a dask.distributed "
                                                     "cluster at tcp://HOST:PORT instead of local workers.")] = None,
    connect_timeout: Annotated[float, typer.Option("--connect-timeout", help="Seconds to wait for the dask "
                                                   "scheduler (connection and handshake), 0 < connect-timeout "
                                                   f"<= {MAX_CONNECT_TIMEOUT:g}.")] = DEFAULT_CONNECT_TIMEOUT,
    resume: Annotated[bool, typer.Option("--resume", help="Continue from the checkpoint in --out, reusing every "
                                         "finished chunk.")] = False,
    verify: Annotated[bool, typer.Option("--verify", help="Re-run candidate collapses in extended precision "
                                         "(mpmath) with a deeper threshold; report real and false collapses.")] = False,
    verify_max: Annotated[str, typer.Option("--verify-max", help="Candidate collapses per point kept and, with "
                                            "--verify, re-run (the first by trial number), "
                                            "0 <= verify-max <= 1e6.")] = str(mc.DEFAULT_VERIFY_MAX),
    verify_digits: Annotated[int, typer.Option("--verify-digits", help="Decimal digits of the extended-precision "
                                               "runs, 20 <= verify-digits <= 10000.")] = mc.DEFAULT_VERIFY_DIGITS,
    verify_gap: Annotated[float, typer.Option("--verify-gap", help="Collapse threshold of the extended-precision "
                                              "runs (below --gap).")] = mc.DEFAULT_VERIFY_GAP,
    out: OutOption = None,
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    points = _points(r, eta, inertia)
    # Every count is checked against its documented range here, before anything runs or is written.
    run = mc.ProbabilityRun(points=points, trials=mc.parse_count("trials", trials, *mc.TRIALS_RANGE), seed=seed,
                            chunk_size=mc.parse_count("chunk-size", chunk_size, *mc.CHUNK_SIZE_RANGE),
                            recipe=mc.TrialRecipe(nu=nu, gap=gap, max_collisions=mc.parse_count(
                                "max-collisions", max_collisions, *mc.MAX_COLLISIONS_RANGE)),
                            verify=verify, verify_max=mc.parse_count("verify-max", verify_max, *mc.VERIFY_MAX_RANGE),
                            verify_digits=verify_digits, verify_gap=verify_gap)
    if resume and out is None:
        raise ParameterError("resume", True, "--resume together with --out DIR (the checkpoint lives there)")
    check_backend_options(workers, scheduler, connect_timeout)  # before anything is written
    session = Session("probability", fmt=fmt, out=out, quiet=quiet, verbose=verbose)
    checkpoint = session.path(mc.CHECKPOINT_NAME)

    previous = _install_sigterm()
    try:
        with open_backend(workers=workers, scheduler=scheduler, connect_timeout=connect_timeout,
                          preload=("collapsecli.core.monte_carlo",)) as backend:
            session.detail(f"back-end: {backend.describe()}")
            result = _run_with_progress(session, run, backend, checkpoint, resume)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)

    _report(session, result)
    if result.status == mc.INTERRUPTED:
        session.info(f"[yellow]{result.message}[/yellow]")
        raise typer.Exit(130)


def _points(r_text: str, eta_text: str, inertia: str) -> tuple:
    rs = parse_values(r_text, "r")
    etas = parse_values(eta_text, "eta")
    points = []
    seen = set()
    for r in rs:
        for eta in etas:
            key = (float(r), float(eta))
            if key in seen:
                continue
            seen.add(key)
            points.append(CollisionParams(float(r), float(eta), inertia))
    return tuple(points)


def _run_with_progress(session: Session, run: mc.ProbabilityRun, backend, checkpoint, resume: bool):
    total = run.trials * len(run.points)
    bars = {}

    with contextlib.ExitStack() as stack:
        def observer(progress: mc.Progress):
            if progress.phase == "trials":
                if "trials" not in bars:
                    label = "trials" + (f" ({progress.resumed:,} resumed)" if progress.resumed else "")
                    bars["trials"] = (stack.enter_context(session.progress(label, total - progress.resumed,
                                                                           "trials")), [progress.resumed])
                advance, seen = bars["trials"]
                advance(progress.done - seen[0])
                seen[0] = progress.done
            else:
                if "verify" not in bars:
                    bars["verify"] = (stack.enter_context(session.progress("verifying", progress.total, "runs")),
                                      [0])
                advance, seen = bars["verify"]
                advance(progress.done - seen[0])
                seen[0] = progress.done

        return mc.estimate_probabilities(run, backend, checkpoint=checkpoint, resume=resume, observer=observer)


def probability_columns(points) -> dict:
    """Columns of probability.csv (one row per (r, eta) point)."""
    cols = {name: [] for name in (
        "r", "eta", "I", "trials", "collapses", "p", "p_low", "p_high", "flew_apart", "max_collisions",
        "precision_lost", "mean_collisions", "checked", "real", "false_alarms", "undecided", "verified_collapses",
        "p_verified", "p_verified_low", "p_verified_high", "complete")}
    for p in points:
        for name, value in (("r", p.r), ("eta", p.eta), ("I", p.I), ("trials", p.trials),
                            ("collapses", p.collapsed), ("p", p.p), ("p_low", p.p_low), ("p_high", p.p_high),
                            ("flew_apart", p.flew_apart), ("max_collisions", p.max_collisions),
                            ("precision_lost", p.precision_lost), ("mean_collisions", p.mean_collisions),
                            ("checked", p.checked), ("real", p.real), ("false_alarms", p.false_alarms),
                            ("undecided", p.undecided), ("verified_collapses", p.verified_collapses),
                            ("p_verified", p.p_verified), ("p_verified_low", p.p_verified_low),
                            ("p_verified_high", p.p_verified_high), ("complete", p.complete)):
            cols[name].append(value)
    return cols


def theta_columns(points) -> dict:
    """Columns of theta_hist.csv: collapses per 10-degree bin of theta, per point."""
    cols = {name: [] for name in ("r", "eta", "theta_lo_deg", "theta_hi_deg", "collapses", "trials", "p")}
    for p in points:
        for b in range(THETA_BINS):
            count = int(p.theta_hist[b])
            for name, value in (("r", p.r), ("eta", p.eta), ("theta_lo_deg", b * THETA_BIN_DEG),
                                ("theta_hi_deg", (b + 1) * THETA_BIN_DEG), ("collapses", count),
                                ("trials", p.trials), ("p", count / p.trials if p.trials else math.nan)):
                cols[name].append(value)
    return cols


def collision_columns(points) -> dict:
    """Columns of collisions_hist.csv: trials per bin of the collision count, by outcome (non-empty bins)."""
    edges = collision_bin_edges()
    upper = np.append(edges[1:], np.iinfo(np.int64).max)
    names = ("flew_apart", "collapsed", "max_collisions", "precision_lost")
    index = (FLEW_APART, COLLAPSED, MAX_COLLISIONS, PRECISION_LOST)
    cols = {name: [] for name in ("r", "eta", "collisions_lo", "collisions_hi", *names, "all")}
    for p in points:
        hist = np.asarray(p.collision_hist)
        total = hist.sum(axis=0)
        for b in np.flatnonzero(total):
            cols["r"].append(p.r)
            cols["eta"].append(p.eta)
            cols["collisions_lo"].append(int(edges[b]))
            cols["collisions_hi"].append(int(upper[b]) - 1)  # inclusive
            for name, code in zip(names, index):
                cols[name].append(int(hist[code, b]))
            cols["all"].append(int(total[b]))
    return cols


def verification_columns(points) -> dict:
    cols = {name: [] for name in ("r", "eta", "trial", "verdict", "status", "collisions", "min_gap")}
    for p in points:
        for v in p.verifications:
            for name, value in (("r", p.r), ("eta", p.eta), ("trial", v.trial), ("verdict", v.verdict),
                                ("status", v.status), ("collisions", v.collisions), ("min_gap", v.min_gap)):
                cols[name].append(value)
    return cols


def _sci(x: float) -> str:
    return "nan" if not math.isfinite(x) else ("0" if x == 0 else f"{x:.3g}")


def _report(session: Session, result: mc.ProbabilityResult) -> None:
    from collapsecli.plot.probability import figure4, figure5

    points = result.points
    run = result.run
    verified = run.verify and result.status == mc.COMPLETED
    header = ("r", "eta", "collapses", "p", "95% CI")
    if verified:
        header += ("real", "p real")
    rows = []
    for p in points:
        interval = f"{_sci(p.p_low)}..{_sci(p.p_high)}" if p.collapsed else f"< {_sci(p.p_high)}"
        row = (f"{p.r:g}", f"{p.eta:g}", f"{p.collapsed:,}", _sci(p.p), interval)
        if verified:
            row += (f"{p.real}/{p.checked}", _sci(p.p_verified))
        rows.append(row)
    rate = result.trials_per_second
    trials = sorted({p.trials for p in points})
    per_point = f"{trials[0]:,}" if len(trials) == 1 else f"{trials[0]:,}..{trials[-1]:,}"
    session.table(f"Collapse probability, {per_point} trials per point (I = {points[0].I:g}, nu = "
                  f"{run.recipe.nu:g}, gap < {run.recipe.gap:g}, seed {run.seed})"
                  + ("; real = verified/checked candidates" if verified else ""), rows, header)
    session.info(f"{result.trials_computed:,} trials in {result.seconds:.2f} s"
                 + (f" ({rate:,.0f} trials/s" if math.isfinite(rate) else " (")
                 + f", {result.backend.get('workers')} worker(s), {result.backend.get('backend')})"
                 + (f"; {result.trials_resumed:,} trials from the checkpoint" if result.trials_resumed else "")
                 + (f"; verification {result.verify_seconds:.1f} s" if verified else ""))

    columns = probability_columns(points)
    session.emit(columns)
    session.write_csv("probability.csv", columns)
    session.write_csv("theta_hist.csv", theta_columns(points))
    session.write_csv("collisions_hist.csv", collision_columns(points))
    if verified:
        session.write_csv("verification.csv", verification_columns(points))
    if session.out is not None:
        session.save_figure("fig4_probability.png", figure4(points))
        if verified:
            session.save_figure("fig4_probability_verified.png", figure4(points, verified=True))
        session.save_figure("fig5_theta.png", figure5(points))
    parameters = {
        "r": sorted({p.r for p in points}), "eta": sorted({p.eta for p in points}), "I": points[0].I,
        "trials": run.trials, "nu": run.recipe.nu, "side_L": run.recipe.side, "gap": run.recipe.gap,
        "max_collisions": run.recipe.max_collisions, "chunk_size": run.chunk_size, "verify": run.verify,
        "verify_max": run.verify_max, "verify_digits": run.verify_digits, "verify_gap": run.verify_gap,
        "recipe": "centres uniform in a square of side sqrt(3 pi/nu), redrawn on overlap; v ~ N(0,1) per "
                  "component; spins ~ N(0, 1/I) (none for eta = 1); centre-of-mass frame",
    }
    session.write_metadata(parameters, seed=run.seed, status=result.status, message=result.message,
                           timings={"trials": result.seconds, "verify": result.verify_seconds},
                           extra={"backend": result.backend, "trials_computed": result.trials_computed,
                                  "trials_resumed": result.trials_resumed,
                                  "trials_per_second": result.trials_per_second,
                                  "checkpoint": mc.CHECKPOINT_NAME if session.out is not None else None})


probability_command.__doc__ = HELP
