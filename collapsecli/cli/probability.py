"""``collapse probability``: Monte Carlo collapse probabilities of three disks over (r, eta) (paper Figs. 4, 5).

Options -> a frozen :class:`collapsecli.core.monte_carlo.ProbabilityRun` -> one core call
(:func:`~collapsecli.core.monte_carlo.estimate_probabilities`) -> :func:`collapsecli.cli.common.run_command`, which
writes the result's tables, the figures and metadata.json. Signals are handled once, by :mod:`collapsecli.cli.signals`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from typing import Annotated, Optional

import typer

from collapsecli.cli.common import (FormatOption, OutOption, OutputFormat, QuietOption, Session, VerboseOption,
                                    OptionConflict, count_value, dim_value, parse_values, refuse_typed,
                                    run_command)
from collapsecli.core import monte_carlo as mc
from collapsecli.core.backend import (DEFAULT_CONNECT_TIMEOUT, MAX_CONNECT_TIMEOUT, MAX_WORKERS,
                                      check_backend_options, open_backend)
from collapsecli.core.precision import FLOAT64_GAP_LIMIT
from collapsecli.core.errors import ParameterError
from collapsecli.core.run import Status

#: Every file this command can write into --out (an earlier run's copy that this run does not write is removed).
OUTPUT_FILES = ("probability.csv", "theta_hist.csv", "collisions_hist.csv", "verification.csv",
                "fig4_probability.png", "fig4_probability_verified.png", "fig5_theta.png")

HELP = f"""Collapse probability of three rough inelastic disks by Monte Carlo (paper Figs. 4 and 5).

Each trial: three disks (radius 1, mass 1) with centres uniform in a square of side L = sqrt(3 pi / nu),
the whole configuration redrawn if any pair overlaps; velocities normal (mean 0, variance 1 per component);
spins normal (mean 0, variance 1/I; not drawn for eta = 1); then the centre-of-mass frame. The float64
three-body engine runs until the disks fly apart, collapse (gap of the next colliding pair below --gap right
after a collision), lose precision or reach --max-collisions. p = collapses / trials with a Wilson 95%
interval (for no collapse: its upper bound).

Every candidate collapse is then verified (--no-verify: criterion only): re-run from its exact initial
condition in compiled double-double down to --verify-gap (climbing to compiled triple-double at 1e-40, then to
mpmath at 1e-60, only when its tail has not settled), and classified by the attractor it falls into: real (the tail follows the linear theory at its frozen
angle, which says collapse, and keeps approaching), deep transient (past --verify-gap, but the theory there
forbids collapse, e.g. a near-tie of eigenvalue moduli, or the mode mix will separate), false alarm (the disks
fly apart) or undecided (a cap, or no settled tail; never counted). p_verified counts the real collapses,
p_deep the deep transients, each with its Wilson interval.

3D (--dim 3), recipe "three-spheres-cube": three unit spheres (moment --I, default sphere 0.4) with centres
uniform in a cube of side L = (4 pi / nu)^(1/3) (nu a volume fraction), the configuration redrawn on any
overlap; velocities N(0, 1) per component; spins N(0, 1/q) per component (none for eta = 1); then the
centre-of-mass frame, free space, the 3D float64 engine and the same separation criterion. Candidates are
verified on the same ladder (double-double, then mpmath), the attractor judged by the in-plane block of the
linear theory (the paper's 4x4 with I := q), which alone decides whether a collapse can happen.

--r and --eta take a value, a list 0.1,0.2 or an inclusive range START:STOP:STEP; every (r, eta) pair is run.
Trials run in chunks of --chunk-size with independent seeded streams, so the counts depend only on (--seed,
--trials, --chunk-size): identical on 1 process, N processes or a dask cluster (--scheduler tcp://HOST:PORT).
With --out DIR every finished chunk is appended to DIR/{mc.CHECKPOINT_NAME}; after an interruption (Ctrl-C,
SIGTERM, a kill) --resume continues to the same counts (a torn last line is re-run; any other line that is not a
consistent chunk record of this run is refused, naming the line). Files: probability.csv, theta_hist.csv,
collisions_hist.csv, verification.csv (one row per candidate, with the command that replays it),
fig4_probability.png (with its verified twin fig4_probability_verified.png), fig5_theta.png, metadata.json.
"""

RValues = Annotated[str, typer.Option("--r", help="Normal restitution(s) r in [0, 1]: 0.1, 0.1,0.2 or 0.05:0.3:0.05.")]
EtaValues = Annotated[str, typer.Option("--eta", help="Tangential restitution(s) eta in [-1, 1] (1: smooth, "
                                        "no spin); list or range like --r.")]
IOption = Annotated[Optional[str], typer.Option("--I", help="Moment of inertia about the centre / (m R^2), > 0, or a "
                                                "body name: paper (1.5, the paper's value), disk (0.5), sphere "
                                                "(0.4), ring (1.0) (default: 1.5 in 2D, sphere in 3D).")]
DimOption = Annotated[str, typer.Option("--dim", metavar="2|3", help="Dimension: 2 (disks, the paper) or 3 "
                                        "(spheres, recipe three-spheres-cube).")]
TrialsOption = Annotated[str, typer.Option("--trials", help="Trials per (r, eta) point, 1 <= trials <= 1e15; "
                                           "1e7 notation accepted.")]
NuOption = Annotated[float, typer.Option("--nu", help=f"Area fraction of the placement square, 0 < nu <= "
                                         f"{mc.NU_MAX:g}; side L = sqrt(3 pi / nu) (3D: volume fraction of the "
                                         "cube, L = (4 pi / nu)^(1/3)).")]
GapOption = Annotated[float, typer.Option("--gap", "--threshold", help="Separation criterion: collapse if the gap "
                                          "of the next colliding pair is below this (units of R) right after a "
                                          f"collision; {mc.MIN_GAP:g} <= gap < 1.")]
MaxCollisionsOption = Annotated[str, typer.Option("--max-collisions", help="Collision cap per trial, "
                                                  "1 <= max-collisions <= 1e9.")]
SeedOption = Annotated[str, typer.Option("--seed", metavar="INTEGER",
                                         help="Root seed of the chunk streams, 0 <= seed <= 2^63 - 1; "
                                         "recorded in metadata.json.")]
ChunkSizeOption = Annotated[str, typer.Option("--chunk-size", help="Trials per chunk (one random stream and one "
                                              "checkpoint line each), 1 <= chunk-size <= 1e9.")]
StreamOption = Annotated[Optional[str], typer.Option("--stream", help="Random stream of the trials (2D): "
                                                     f"{' or '.join(mc.STREAMS)} (default {mc.STREAM}; the same law "
                                                     f"of the initial condition; {mc.STREAM_V1} replays runs of "
                                                     "collapse <= 0.2.0); recorded in metadata.json.")]
WorkersOption = Annotated[Optional[str], typer.Option("--workers", metavar="INTEGER",
                                                      help=f"Local workers (threads of this process), 1 <= "
                                                      f"workers <= {MAX_WORKERS} (default: all cores; 1 runs "
                                                      "serially).")]
SchedulerOption = Annotated[Optional[str], typer.Option("--scheduler", help="Run the chunks on a dask.distributed "
                                                        "cluster at tcp://HOST:PORT instead of local workers.")]
ConnectTimeoutOption = Annotated[float, typer.Option("--connect-timeout", help="Seconds to wait for the dask "
                                                     "scheduler (connection and handshake), 0 < connect-timeout "
                                                     f"<= {MAX_CONNECT_TIMEOUT:g}.")]
ResumeOption = Annotated[bool, typer.Option("--resume", help="Continue from the checkpoint in --out, reusing every "
                                            "finished chunk.")]
VerifyOption = Annotated[bool, typer.Option("--verify/--no-verify", help="Verify every candidate collapse on the "
                                            "precision ladder (default), or report the criterion only.")]
VerifyMaxOption = Annotated[str, typer.Option("--verify-max", help="Candidates verified per chunk (the first by "
                                              "trial number; p_verified then scales by the real share): 'all' "
                                              f"or 0 <= verify-max <= 1e9.")]
VerifyDigitsOption = Annotated[str, typer.Option("--verify-digits", help="Decimal digits of the mpmath climb: "
                                                 f"'auto' (enough for its depth) or {mc.default_climb_digits()} <= "
                                                 f"verify-digits <= {mc.VERIFY_DIGITS_RANGE[1]} (what the climb to "
                                                 f"{mc.DEFAULT_CLIMB_GAP:g} needs; a deeper --verify-gap needs more).")]
VerifyGapOption = Annotated[float, typer.Option("--verify-gap", help="Threshold of the first verification rung "
                                                f"(double-double down to 1e-28, mpmath below), {mc.MIN_VERIFY_GAP:g} "
                                                "<= verify-gap < --gap.")]


def probability_command(
    r: RValues = "0.1", eta: EtaValues = "0.05", inertia: IOption = None, trials: TrialsOption = "1e5",
    nu: NuOption = mc.DEFAULT_NU, gap: GapOption = mc.DEFAULT_GAP,
    max_collisions: MaxCollisionsOption = str(mc.DEFAULT_MAX_COLLISIONS), seed: SeedOption = "0",
    chunk_size: ChunkSizeOption = str(mc.DEFAULT_CHUNK_SIZE), stream: StreamOption = None,
    workers: WorkersOption = None,
    scheduler: SchedulerOption = None, connect_timeout: ConnectTimeoutOption = DEFAULT_CONNECT_TIMEOUT,
    resume: ResumeOption = False, verify: VerifyOption = True, verify_max: VerifyMaxOption = "all",
    verify_digits: VerifyDigitsOption = "auto", verify_gap: VerifyGapOption = mc.DEFAULT_VERIFY_GAP,
    dim: DimOption = "2", out: OutOption = None, fmt: FormatOption = OutputFormat.table, quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    # Every option is checked against its documented range here, before anything runs or is written.
    dim = dim_value(dim)
    if dim == 3:
        from collapsecli.core.trials3d import TrialRecipe3D

        if stream is not None:
            raise ParameterError("stream", stream, "only with --dim 2", "the 3D recipe has one stream")
        recipe = TrialRecipe3D(nu=nu, gap_threshold=gap, max_collisions=max_collisions)
    else:
        recipe = mc.TrialRecipe(nu=nu, gap_threshold=gap, max_collisions=max_collisions,
                                stream=mc.STREAM if stream is None else stream)
    inertia = inertia if inertia is not None else ("sphere" if dim == 3 else "1.5")
    run = mc.ProbabilityRun.grid(parse_values(r, "r"), parse_values(eta, "eta"), inertia, trials=trials, seed=seed,
                                 chunk_size=chunk_size, recipe=recipe, verify=verify, verify_max=verify_max,
                                 verify_digits=verify_digits, verify_gap=verify_gap)
    if resume and out is None:
        raise OptionConflict("--resume", "needs --out DIR (the checkpoint lives there)")
    if not verify:  # options of the verification only: typed with --no-verify they would be ignored
        refuse_typed({"verify_digits": ("verify_digits", verify_digits), "verify_gap": ("verify_gap", verify_gap)},
                     "not with --no-verify (they set the verification, which --no-verify turns off)")
    workers = count_value(workers, "workers", 1, MAX_WORKERS)  # the shared count parser (1e0 notation too)
    check_backend_options(workers, scheduler, connect_timeout)
    session = Session("probability", fmt=fmt, out=out, quiet=quiet, verbose=verbose, writes=OUTPUT_FILES)
    if 0 < recipe.gap_threshold < FLOAT64_GAP_LIMIT:  # the validity table: float64 resolves gaps down to 1e-13
        session.warn(f"--gap {recipe.gap_threshold:g} is below the {FLOAT64_GAP_LIMIT:g} that float64 resolves: "
                     "trials that lose precision are undecided; p's interval counts them as 0 and as 1")
    checkpoint = session.path(mc.CHECKPOINT_NAME)
    if resume and not checkpoint.is_file():  # a script may always pass --resume: say that this run starts afresh
        session.warn(f"--resume: no checkpoint {mc.CHECKPOINT_NAME} in {out}; starting a new run")

    def compute() -> mc.ProbabilityResult:
        # local workers are threads: the trials and their verification run in nogil kernels, and a thread needs
        # no process start, imports or kernel load of its own (issue 23: 2 processes gave 1.16x of one)
        with open_backend(workers=workers, scheduler=scheduler, connect_timeout=connect_timeout,
                          threads=True) as backend:
            session.detail(f"back-end: {backend.describe()}")
            with _progress_bars(session) as observer:
                return mc.estimate_probabilities(run, backend, checkpoint=checkpoint, resume=resume,
                                                 observer=observer)

    run_command(session, compute, parameters=run.parameters(), report=_report, figures=_figures,
                stdout="probability.csv", seed=run.seed, extra_metadata=lambda result: _metadata(session, result))


@contextlib.contextmanager
def _progress_bars(session: Session):
    """An observer drawing one bar per phase: trials (those loaded from the checkpoint left out), then verification."""
    with contextlib.ExitStack() as stack:
        bars = {}

        def observe(progress: mc.Progress) -> None:
            resumed = progress.resumed if progress.phase == "trials" else 0
            if progress.phase not in bars:
                label = "trials" + (f" ({resumed:,} resumed)" if resumed else "")
                bars[progress.phase] = stack.enter_context(session.observer(label, progress.total - resumed,
                                                                            progress.unit))
            bars[progress.phase](dataclasses.replace(progress, done=progress.done - resumed,
                                                     total=progress.total - resumed))

        yield observe


def _sci(x: float) -> str:
    return "nan" if not math.isfinite(x) else ("0" if x == 0 else f"{x:#.3g}")  # 3 digits, zeros kept


def _report(session: Session, result: mc.ProbabilityResult) -> None:
    """The summary tables (the criterion's, then the verified one; each fits 80 columns) and the speed on stderr."""
    points, run, verified = result.points, result.run, result.verified
    rows, checks = [], []
    for p in points:
        interval = f"{_sci(p.p_low)}..{_sci(p.p_high)}" if p.collapsed else f"< {_sci(p.p_high)}"
        rows.append((f"{p.r:g}", f"{p.eta:g}", f"{p.collapsed:,}", _sci(p.p), interval))
        if verified:
            sampled = f" of {p.checked:,}" if p.checked < p.collapsed else ""
            v_interval = (f"{_sci(p.p_verified_low)}..{_sci(p.p_verified_high)}" if p.real
                          else f"< {_sci(p.p_verified_high)}")
            checks.append((f"{p.r:g}", f"{p.eta:g}", f"{p.real:,}{sampled}", f"{p.deep_transients:,}",
                           f"{p.false_alarms:,}", f"{p.undecided:,}", _sci(p.p_verified), v_interval))
    trials = sorted({p.trials for p in points})
    per_point = f"{trials[0]:,}" if len(trials) == 1 else f"{trials[0]:,}..{trials[-1]:,}"
    bodies = "three spheres, " if getattr(run.recipe, "dim", 2) == 3 else ""
    session.table(f"Collapse probability, {bodies}{per_point} trials per point (I = {run.I:g}, nu = {run.recipe.nu:g}, "
                  f"gap < {run.recipe.gap_threshold:g}, seed {run.seed})", rows,
                  ("r", "eta", "collapses", "p", "95% CI"))
    if verified:
        which = ("Every candidate" if run.verify_max is None else
                 f"The first {run.verify_max:,} candidates of each chunk (p verified scaled by their real share)")
        session.table(f"{which} verified on the precision ladder: real, deep transient, false alarm, "
                      "undecided (p_deep in probability.csv)", checks,
                      ("r", "eta", "real", "deep", "false", "undec", "p verified", "95% CI"))
    for p in points:
        if p.undecided_trials:
            session.warn(f"r = {p.r:g}, eta = {p.eta:g}: {p.undecided_trials:,} of {p.trials:,} trials undecided "
                         f"({p.precision_lost:,} precision_lost, {p.max_collisions:,} at --max-collisions): no "
                         "evidence either way; the 95% CI counts them as non-collapses (low end) and as collapses "
                         "(high end); probability.csv: undecided_trials")
    rate = result.trials_per_second
    session.info(f"{result.trials_computed:,} trials in {result.seconds:.2f} s"
                 + (f" ({rate:,.0f} trials/s" if math.isfinite(rate) else " (")
                 + f", {result.backend.get('workers')} worker(s), {result.backend.get('backend')})"
                 + (f"; {result.trials_resumed:,} trials from the checkpoint" if result.trials_resumed else "")
                 + (f"; verification {result.verify_seconds:.1f} s of worker time" if verified else ""))
    if result.status is Status.INTERRUPTED:
        session.info(f"[yellow]{result.message}[/yellow]")


def _figures(result: mc.ProbabilityResult):
    """Fig. 4 (and its verified twin) and Fig. 5, for --out."""
    from collapsecli.plot.probability import figure4, figure5

    yield "fig4_probability.png", figure4(result.points)
    if result.verified:
        yield "fig4_probability_verified.png", figure4(result.points, verified=True)
    yield "fig5_theta.png", figure5(result.points, verified=result.verified)


def _metadata(session: Session, result: mc.ProbabilityResult) -> dict:
    """The keys metadata.json has beside the common ones: back-end, speed, checkpoint, phase timings."""
    summary = result.summary()
    return {**{key: summary[key] for key in ("backend", "trials_computed", "trials_resumed", "trials_per_second")},
            "checkpoint": mc.CHECKPOINT_NAME if session.out is not None else None,
            "timings_s": {"trials": result.seconds, "verify": result.verify_seconds,
                          "total": time.perf_counter() - session.started}}


probability_command.__doc__ = HELP
