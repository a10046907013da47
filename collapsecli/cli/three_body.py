"""``collapse three-body``: exact event-driven dynamics of three rough inelastic disks (paper Fig. 2).

Options -> frozen :class:`~collapsecli.core.params.CollisionParams`, :class:`~collapsecli.core.three_body.Scene` and
:class:`~collapsecli.core.three_body.RunSettings` -> one :func:`~collapsecli.core.three_body.run_three_body` call
through :func:`~collapsecli.cli.common.run_command` (files, metadata, exit code by status).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from collapsecli.cli.common import (FormatOption, OutOption, OutputFormat, QuietOption, Session, VerboseOption,
                                    count_value, dim_value, run_command, seed_value, write_json_file)
from collapsecli.core import precision
from collapsecli.core import three_body as tb
from collapsecli.core import three_body3d as tb3
from collapsecli.core import trials
from collapsecli.core.errors import ParameterError
from collapsecli.core.params import CollisionParams
from collapsecli.io.scenes import load_scene, load_scene3d

#: Every file this command can write into --out (an earlier run's copy that this run does not write is removed).
OUTPUT_FILES = ("sequence.csv", "ratios.csv", "summary.json", "fig2.png")

HELP = f"""Three rough inelastic disks in free space, event by event, until they collapse or fly apart (Fig. 2).

Disks of radius 1 and mass 1 (2D, scalar spins), centre-of-mass frame. Each collision follows eq. (1):
u_n' = -r u_n, u_t' = eta u_t. A run stops with a status: collapsed (right after a collision the next
colliding pair's gap is below --gap), flew_apart (no collision can ever happen again), max_collisions,
or precision_lost (the arithmetic no longer resolves the gaps: use more --digits; exit code 1).

Scenes (one of): --theta DEG (default 84.8): disks 1 and 2 next to disk 0 at angle theta, velocities on the
dominant eigenmode of the linear recursion (--off-mode starts off it, --spectator-gap sets the
spectator's initial gap);
--scene FILE: a JSON or CSV file with x, y, vx, vy (and the spin omega, alias w) for three disks; --seed S (with --trial N): one
random initial condition drawn exactly as `collapse probability --seed S` draws trial N. A replay takes
every option that changes that run's random stream under the same name: --chunk-size and --nu (and --I, --eta:
spins are drawn only for eta < 1); verification.csv of `collapse probability --verify` gives the full line.

Arithmetic (--digits, the precision ladder): float64 (default; --gap down to {precision.FLOAT64_GAP_LIMIT:g}),
dd (compiled double-double, ~32 digits, --gap down to {precision.DD_GAP_LIMIT:g}; default --gap
{precision.DD_THRESHOLD:g}) or mpmath with --digits N (16..300), which follows the collapse far deeper; the
default threshold then scales down to 1e-(N-4) ({precision.FLOAT64_THRESHOLD:g} in float64). --digits auto picks
the cheapest of these that resolves --gap (alias --threshold) and, if a run loses precision, re-runs it from
its initial condition one rung up; the summary's "rungs" lists the rungs used.

3D (--dim 3): three rough spheres with vector spins (--I default sphere, 0.4), the rule u = v_j - v_i - (w_i + w_j)
x n, u_n' = -r u_n, u_t' = eta u_t, and the same precision ladder (float64, dd, mpmath). --theta starts on the
in-plane eigenmode (the paper's 4x4 with I := q) plus the out-of-plane W mode with relative size --out-of-plane
(default {tb3.DEFAULT_OUT_OF_PLANE:g}); --scene takes x, y, z, vx, vy, vz (and wx, wy, wz); --seed/--trial replay a trial
of `collapse probability --dim 3`. sequence.csv gains W_c, the out-of-plane contact velocity (u.z of the centres'
plane), and the tail fit sets |W_c| beside the out-of-plane block's modulus.

Output: a summary on stderr (status, collisions, the fitted tail ratios of |V|, |u x n|, t_i, d_i next to the
theory's lambda, lambda, r/lambda^2, r/lambda, final theta); with --out DIR: sequence.csv (one row per
collision), summary.json, ratios.csv, fig2.png, metadata.json. --format csv|json puts the sequence (csv) or
the summary with the sequence (json) on stdout.
"""

#: The eigenmode scene's angle when no scene option is given: the paper's Fig. 2 (theta = 84.8 degrees).
DEFAULT_THETA = 84.8
#: Runs expected to take more than a moment get a progress bar: mpmath (~1e4 collisions/s) or a large cap.
PROGRESS_MIN_CAP = 10**6


def three_body_command(
    r: Annotated[float, typer.Option("--r", help="Normal restitution r, 0 <= r <= 1.")] = 0.1,
    eta: Annotated[float, typer.Option("--eta", help="Tangential restitution eta, -1 <= eta <= 1 (1: smooth, no "
                                       "spin; -1: perfectly rough).")] = 0.05,
    inertia: Annotated[Optional[str], typer.Option("--I", help="Moment of inertia about the centre / (m R^2), > 0, "
                                                   "or a body name: paper (1.5, the paper's value), disk (0.5), "
                                                   "sphere (0.4), ring (1.0) (default: 1.5 in 2D, sphere in "
                                                   "3D).")] = None,
    theta: Annotated[Optional[float], typer.Option("--theta", help="Eigenmode scene: angle at the central disk in "
                                                   "degrees, 0 <= theta < 120 (default: 84.8 when no --scene or "
                                                   "--seed is given).")] = None,
    spectator_gap: Annotated[Optional[float], typer.Option("--spectator-gap", help="Eigenmode scene: initial gap "
                                                           "of the spectator (units of R), 0 < spectator-gap <= 1 "
                                                           f"(default {tb.EIGENMODE_GAP:g}).")] = None,
    off_mode: Annotated[Optional[float], typer.Option("--off-mode", help="Eigenmode scene: add this amount (0..10) of "
                                                      "a fixed unit direction orthogonal to the eigenmode, to watch "
                                                      "the approach to it (default 0).")] = None,
    out_of_plane: Annotated[Optional[float], typer.Option("--out-of-plane", help="Eigenmode scene, --dim 3: size of "
                                                          "the out-of-plane (W) mode relative to the in-plane one, "
                                                          f"0..{tb3.OUT_OF_PLANE_MAX:g} (default "
                                                          f"{tb3.DEFAULT_OUT_OF_PLANE:g}).")] = None,
    scene_file: Annotated[Optional[Path], typer.Option("--scene", help="Scene file (JSON or CSV) with x, y, vx, vy "
                                                       "and optionally the spin omega (alias w) of three disks; '-' "
                                                       "reads standard input.")] = None,
    seed: Annotated[Optional[str], typer.Option("--seed", metavar="INTEGER", help="Scene of a Monte Carlo trial: "
                                                "the root seed of `collapse probability`, 0 <= seed <= 2^63 - 1.")]
    = None,
    trial: Annotated[Optional[str], typer.Option("--trial", metavar="INTEGER", help="With --seed: the trial number "
                                                 "(0-based) of that run, 0 <= trial < 1e15 (default 0).")] = None,
    chunk_size: Annotated[Optional[str], typer.Option("--chunk-size", metavar="INTEGER", help="With --seed: the "
                                                      "--chunk-size of that probability run, 1 <= chunk-size <= 1e9 "
                                                      f"(default {trials.DEFAULT_CHUNK_SIZE}).")] = None,
    nu: Annotated[Optional[float], typer.Option("--nu", help="With --seed: the --nu of that probability run, "
                                                f"0 < nu <= {trials.NU_MAX:g} (default {trials.DEFAULT_NU:g}).")]
    = None,
    stream: Annotated[Optional[str], typer.Option("--stream", help="With --seed (2D): the random stream of that "
                                                  f"probability run, {' or '.join(trials.STREAMS)} (default "
                                                  f"{trials.STREAM}; runs of collapse <= 0.2.0 drew "
                                                  f"{trials.STREAM_V1}).")] = None,
    gap_threshold: Annotated[Optional[float], typer.Option(
        "--gap", "--threshold", help="Separation criterion: collapse if the gap of the next colliding pair is below "
        "this (units of R) right after a collision; 0 disables it (default: "
        f"{precision.FLOAT64_THRESHOLD:g} in float64, 1e-(N-4) with N digits).")] = None,
    digits: Annotated[str, typer.Option("--digits", help="Arithmetic: float64, dd (double-double), auto (the "
                                        "cheapest that resolves --gap; climbs on precision loss) or the number of "
                                        "decimal digits of mpmath (16..300).")] = "float64",
    max_collisions: Annotated[str, typer.Option("--max-collisions", metavar="INTEGER", help="Collision cap, "
                                                "1 <= max-collisions <= 1e15.")] = str(tb.DEFAULT_MAX_COLLISIONS),
    dim: Annotated[str, typer.Option("--dim", metavar="2|3", help="Dimension: 2 (disks, the paper) or 3 (spheres "
                                     "with vector spins).")] = "2",
    out: OutOption = None,
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    dim = dim_value(dim)
    params = CollisionParams(r, eta, inertia if inertia is not None else ("sphere" if dim == 3 else "1.5"))
    chosen_digits, gap_threshold, climb = precision.resolve_ladder(digits, gap_threshold)
    max_collisions = count_value(max_collisions, "max-collisions", *tb.MAX_COLLISIONS_RANGE)
    if dim == 3:
        if off_mode is not None:
            raise ParameterError("off-mode", off_mode, "only with --dim 2", "in 3D use --out-of-plane")
        if stream is not None:
            raise ParameterError("stream", stream, "only with --dim 2", "the 3D recipe has one stream")
        scene = _scene3d(params, theta, spectator_gap, out_of_plane, scene_file, seed, trial, chunk_size, nu)
    else:
        if out_of_plane is not None:
            raise ParameterError("out-of-plane", out_of_plane, "only with --dim 3", "a 2D scene has no z axis")
        scene = _scene(params, theta, spectator_gap, off_mode, scene_file, seed, trial, chunk_size, nu, stream)
    settings = tb.RunSettings(gap_threshold=gap_threshold, max_collisions=max_collisions, digits=chosen_digits,
                              climb=climb)
    session = Session("three-body", fmt=fmt, out=out, quiet=quiet, verbose=verbose, writes=OUTPUT_FILES)
    _warn_below_floor(session, settings)
    run_parameters = tb3.run_parameters3d if dim == 3 else tb.run_parameters
    run_command(session, lambda: _run(session, params, scene, settings),
                parameters=run_parameters(params, scene, settings), report=_outputs, figures=_figures,
                stdout="sequence.csv" if fmt is OutputFormat.csv else None, seed=scene.info.get("seed"),
                extra_metadata=lambda result: {"timings_s": {"run": result.elapsed_s,
                                                             "total": _elapsed(session)}})


three_body_command.__doc__ = HELP


def _check_scene_options(theta, scene_file, seed, belongs) -> None:
    """One scene kind at most, and no option of another kind (``belongs``: (name, value, kind) triples)."""
    given = [name for name, value in (("theta", theta), ("scene", scene_file), ("seed", seed)) if value is not None]
    if len(given) > 1:
        raise ParameterError(given[1], {"theta": theta, "scene": scene_file, "seed": seed}[given[1]],
                             "one scene: --theta, --scene or --seed", f"--{given[0]} is given too")
    kind = given[0] if given else "theta"
    for name, value, needs in belongs:
        if value is not None and kind != needs:
            what = ("the eigenmode scene (--theta, the default), not --" + kind if needs == "theta"
                    else "--seed S (the trial of a probability run)")
            raise ParameterError(name, value, f"only with {what}", "it would be ignored")


def _scene(params, theta, gap, off_mode, scene_file, seed, trial, chunk_size, nu, stream=None) -> tb.Scene:
    """The one scene the options ask for. An option of another scene kind is refused (it would be ignored):
    --spectator-gap/--off-mode belong to the eigenmode scene, --trial/--chunk-size/--nu to --seed."""
    _check_scene_options(theta, scene_file, seed, (("spectator-gap", gap, "theta"), ("off-mode", off_mode, "theta"),
                                                   ("trial", trial, "seed"), ("chunk-size", chunk_size, "seed"),
                                                   ("nu", nu, "seed"), ("stream", stream, "seed")))
    if scene_file is not None:
        return load_scene(scene_file)
    if seed is not None:
        return tb.seeded_scene(seed_value(seed), params, count_value(trial or 0, "trial", *trials.TRIAL_RANGE),
                               nu=nu, chunk_size=count_value(chunk_size, "chunk-size", *trials.CHUNK_SIZE_RANGE),
                               stream=stream)
    return tb.eigenmode_scene(params, DEFAULT_THETA if theta is None else theta,
                              gap=tb.EIGENMODE_GAP if gap is None else gap,
                              off_mode=0.0 if off_mode is None else off_mode)


def _scene3d(params, theta, gap, out_of_plane, scene_file, seed, trial, chunk_size, nu) -> tb3.Scene3D:
    """The one 3D scene the options ask for (the rules of :func:`_scene`)."""
    _check_scene_options(theta, scene_file, seed, (("spectator-gap", gap, "theta"),
                                                   ("out-of-plane", out_of_plane, "theta"), ("trial", trial, "seed"),
                                                   ("chunk-size", chunk_size, "seed"), ("nu", nu, "seed")))
    if scene_file is not None:
        return load_scene3d(scene_file)
    if seed is not None:
        from collapsecli.core import trials3d

        return trials3d.seeded_scene3d(seed_value(seed), params,
                                       count_value(trial or 0, "trial", *trials.TRIAL_RANGE), nu=nu,
                                       chunk_size=count_value(chunk_size, "chunk-size", *trials.CHUNK_SIZE_RANGE))
    return tb3.eigenmode_scene3d(params, DEFAULT_THETA if theta is None else theta,
                                 gap=tb.EIGENMODE_GAP if gap is None else gap,
                                 out_of_plane=tb3.DEFAULT_OUT_OF_PLANE if out_of_plane is None else out_of_plane)


def _warn_below_floor(session: Session, settings: tb.RunSettings) -> None:
    floor = precision.resolution_floor(settings.digits)
    if 0 < settings.gap_threshold < floor:
        session.info(f"[yellow]warning: --gap {settings.gap_threshold:g} is below what {settings.arithmetic} "
                     f"resolves (~{floor:.0e}); the run will stop precision_lost first. Try --digits auto.[/yellow]")


def _elapsed(session: Session) -> float:
    return time.perf_counter() - session.started


def _run(session: Session, params, scene, settings) -> tb.ThreeBodyResult:
    run = tb3.run_three_body3d if isinstance(scene, tb3.Scene3D) else tb.run_three_body
    if settings.engine == "kernel" and settings.max_collisions < PROGRESS_MIN_CAP:
        return run(params, scene, settings)
    with session.observer("collisions", None, "collisions",
                          fields=lambda p: "" if math.isnan(p.next_gap) else f"next gap {p.next_gap:.1e}") as seen:
        return run(params, scene, settings, seen)


def _figures(result: tb.ThreeBodyResult):
    from collapsecli.plot.three_body import fig2_figure

    yield "fig2.png", fig2_figure(result)


def _outputs(session: Session, result: tb.ThreeBodyResult) -> None:
    """summary.json into --out, the people's summary on stderr, and ``--format json`` on stdout."""
    summary = result.summary()
    write_json_file(session, "summary.json", summary)
    _report(session, result, summary)
    if session.fmt is OutputFormat.json:
        columns = result.columns()
        names = list(columns)
        session.emit_object({**summary, "sequence": [dict(zip(names, row)) for row in
                                                     zip(*(list(columns[n]) for n in names))]})


def _g(x, digits: int = 6) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


#: Decimal places shown for a fitted ratio: down to ten times its resolution bound (the last digit shown is then
#: resolved), between these bounds.
FIT_PLACES = (2, 10)


def _fit_row(fit, name: str, measured: float, theory: float) -> tuple:
    """One row of the tail table: the measured ratio to the places its resolution allows, the theory to as many."""
    if math.isnan(measured):
        return name, "-", "-" if math.isnan(theory) else f"{theory:.{FIT_PLACES[1]}f}", "-", "-"
    resolved = fit.resolved(name)
    places = FIT_PLACES[1]
    if math.isfinite(resolved) and resolved > 0:
        places = min(max(FIT_PLACES[0], math.floor(-math.log10(10 * resolved))), FIT_PLACES[1])
    return (name, f"{measured:.{places}f}", "-" if math.isnan(theory) else f"{theory:.{places}f}",
            _deviation(measured - theory, resolved), f"±{resolved:.1e}" if math.isfinite(resolved) else "-")


def _deviation(deviation: float, resolved: float) -> str:
    """``measured - theory`` as shown: the number, or that the arithmetic does not resolve it."""
    if math.isnan(deviation):
        return "-"
    return "below resolution" if abs(deviation) <= resolved else f"{deviation:+.2e}"


def _report(session: Session, result: tb.ThreeBodyResult, summary: dict) -> None:
    p = result.params
    rows = [("status", result.status), ("message", result.message), ("collisions", f"{result.n_collisions:,}"),
            ("arithmetic", result.arithmetic), ("separation threshold", _g(result.settings.gap_threshold, 3)),
            ("scene", f"{result.scene.kind} " + ", ".join(f"{k} = {v:g}" for k, v in result.scene.info.items()
                                                           if isinstance(v, (int, float)))),
            ("central disk", result.central), ("final theta (deg)", _g(result.theta_deg, 8)),
            ("last next-pair gap", _g(summary["last_next_gap"], 3)),
            ("energy initial -> final", f"{result.energy_initial:.6g} -> {result.energy_final:.6g}"),
            ("time (s)", f"{result.elapsed_s:.3g}")]
    dim = " (3D spheres)" if isinstance(result, tb3.ThreeBodyResult3D) else ""
    if dim:
        rows = [("central sphere", value) if name == "central disk" else (name, value) for name, value in rows]
        rows.append(("centre-of-mass drift", _g(result.centre_of_mass_drift, 3)))
    session.table(f"three-body run{dim}: r = {p.r:g}, eta = {p.eta:g}, I = {p.I:g}", rows)
    fit = result.fit
    if fit is not None:
        fit_rows = [_fit_row(fit, q, m, t) for q, m, t in fit.rows()]
        note = "" if math.isfinite(fit.tangential_theory) else " (|u x n| at eta = 1: decoupled modes +-1)"
        body = "sphere" if dim else "disk"
        session.table(f"tail ratios per collision, i = {fit.first}..{fit.last} around {body} {fit.central}, "
                      f"theory at theta = {fit.theta_deg:.4f} deg ({fit.theory.verdict}){note}", fit_rows,
                      ("quantity", "measured", "theory", "measured - theory", "resolved to"))
    else:
        session.info("no collapse tail to fit (fewer than "
                     f"{2 * tb.MIN_FIT_POINTS} collisions alternating around one disk)")
    if result.status == "precision_lost":
        session.info("[yellow]precision lost: the sequence above is valid up to the last row; use --digits N "
                     "(e.g. 50) to follow the collapse further.[/yellow]")
