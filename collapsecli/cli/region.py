"""``collapse region``: the collapse region of the linear three-body theory over (eta, theta) (paper Fig. 3)."""

from __future__ import annotations

import math
import time
from typing import Annotated, Optional

import typer

from collapsecli.cli.common import (DEFAULT_INERTIA, DimOption, FormatOption, OutOption, OutputFormat, QuietOption,
                                    Session, VerboseOption, count_value, dim_value, grid_values, run_command)
from collapsecli.core import region as rg
from collapsecli.core.params import inertia_coefficient
from collapsecli.core.run import Progress

#: Every file this command can write into --out (an earlier run's copy that this run does not write is removed).
OUTPUT_FILES = ("region.csv", "fig3_region.png")
#: Ranges of the count options, as the help states them (the core checks them again).
SCAN_RANGE = (2, 10**6)
CHUNK_RANGE = (1, 10**7)

_TEXT = f"""Where collapse is possible in the linear theory: every interval of r in [0, 1], on a grid of (eta, theta).

For each (eta, theta) the restitution r is scanned on --scan equal cells of [0, 1] and every change of the verdict
(dominant eigenvalue real, unique in modulus, in (0, 1), lambda^3 > r) is refined by bisection to --tol. Each
interval is reported with the condition failing at each end: lambda^3=r, negative_takes_over,
complex_takes_over, double_root (the dominant root merges into a complex pair), modulus_tie, or the domain ends
r=0 / r=1. theta beyond 120 degrees is geometrically prohibited; it is computed as a formal continuation (as in
the paper's Fig. 3) and flagged (column allowed). Intervals narrower than 1/--scan can be missed.

Files with --out DIR: region.csv (long format: eta, theta_deg, interval, r_lo, r_hi, lo_condition,
hi_condition, allowed; points without collapse as one row with interval -1 and NaN ends), fig3_region.png,
metadata.json. --format csv|json puts the long table on stdout.

--dim 3 (spheres, --I is q, default sphere = 0.4): the collapse condition of three spheres is the in-plane one, so
the region is the one above at I = q (same scan). region.csv adds out_of_plane_abs (|lambda| of the dominant
out-of-plane eigenvalue, independent of r), out_of_plane_dominant and out_of_plane_dominant_length: the length of r
inside the interval where that modulus exceeds every in-plane one, i.e. where W = u.z, not the normal velocities,
sets the decay of |u| (bisected to --tol). The summary gives its fraction of the collapse region (r-lengths summed
over the points with theta <= 120 and eta < 1); the figure outlines the points where it happens.
"""
# one paragraph per blank-line block (typer re-wraps them to the terminal)
HELP = "\n\n".join(" ".join(block.split()) for block in _TEXT.split("\n\n"))


def region_command(
    inertia: Annotated[Optional[str], typer.Option(
        "--I", show_default=False, help="Moment of inertia about the centre / (m R^2), > 0, or a body name: paper "
        "(1.5, the paper's value), disk (0.5), sphere (0.4), ring (1.0). Default: 1.5 with --dim 2, sphere (0.4) "
        "with --dim 3 (q of the spheres).")] = None,
    eta: Annotated[str, typer.Option("--eta", help="eta values in [-1, 1]: list or range START:STOP:STEP.")]
    = "-1:1:0.01",
    theta: Annotated[str, typer.Option("--theta", help="theta values in degrees, 0..180 (beyond 120: prohibited, "
                                       "continued formally): list or range.")] = "0:180:1",
    tol: Annotated[float, typer.Option("--tol", help="Tolerance of the interval ends in r, 1e-15 <= tol <= 0.1.")] = rg.DEFAULT_TOL,
    scan: Annotated[str, typer.Option("--scan", metavar="INTEGER",
                                      help="Scan cells over r in [0, 1] before refinement, "
                                     "2 <= scan <= 1e6.")]
    = str(rg.DEFAULT_SCAN),
    chunk: Annotated[str, typer.Option("--chunk", metavar="INTEGER", help="Grid points per compiled call (memory "
                                       "and progress step), 1 <= chunk <= 1e7.")] = str(rg.DEFAULT_CHUNK),
    dim: DimOption = "2",
    out: OutOption = None,
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    dim = dim_value(dim)
    inertia = DEFAULT_INERTIA[dim] if inertia is None else inertia
    grid = rg.RegionGrid(grid_values(eta, "eta"), grid_values(theta, "theta"), inertia_coefficient(inertia),
                         tol=tol, scan=count_value(scan, "scan", *SCAN_RANGE),
                         chunk=count_value(chunk, "chunk", *CHUNK_RANGE))
    session = Session("region", fmt=fmt, out=out, quiet=quiet, verbose=verbose, writes=OUTPUT_FILES)
    parameters = grid.as_dict() if dim == 2 else {**grid.as_dict(), "dim": 3, "model": rg.MODEL_3D.format(q=grid.I)}
    run_command(session, lambda: _run(session, grid, dim), parameters=parameters, report=_report,
                figures=_figures, stdout=None if fmt is OutputFormat.table else "region.csv",
                extra_metadata=lambda result: {"timings_s": {"region": result.elapsed_s,
                                                             "total": time.perf_counter() - session.started}})


region_command.__doc__ = HELP


def _run(session: Session, grid: rg.RegionGrid, dim: int) -> rg.RegionResult:
    """The one core call (the 2D region, or the 3D one: in-plane at I = q plus the out-of-plane dominance), with a
    progress bar of grid points."""
    started = time.perf_counter()
    with session.observer("grid points", grid.size, "points") as observe:
        def observer(done: int, total: int) -> None:
            observe(Progress("points", done, total, "points", time.perf_counter() - started))

        compute = rg.collapse_region if dim == 2 else rg.collapse_region_3d
        return compute(grid, observer=observer)


def _figures(result: rg.RegionResult):
    from collapsecli.plot.region import region_figure

    yield "fig3_region.png", region_figure(result)


def _report(session: Session, result: rg.RegionResult) -> None:
    grid, summary = result.grid, result.summary()
    rows = [("grid", f"{grid.eta.size} eta x {grid.theta_deg.size} theta = {grid.size} points, I = {grid.I:g}")]
    if result.out_of_plane is not None:
        fraction = summary["out_of_plane_dominant_fraction"]
        rows += [("model", summary["model"]),
                 ("out-of-plane pair dominates |u|",
                  f"{'-' if math.isnan(fraction) else f'{100 * fraction:.3g}%'} of the collapse region (r-length, "
                  f"theta <= 120, eta < 1); at {summary['out_of_plane_dominant_points']} grid points")]
    rows += [
        ("points with collapse", f"{summary['with_collapse']} of {summary['computed']} computed"),
        ("intervals", f"{summary['intervals']} ({summary['intervals_with_r_lo_above_0']} with r_lo > 0)"),
        ("largest r_max (theta <= 120)", f"{summary['max_r_max_theta_le_120']:.6g}"),
        ("critical angle (eq. 11 corrected)",
         "none (I <= 1)" if math.isnan(result.critical_angle_deg) else f"{result.critical_angle_deg:.4f} deg"),
        ("nonrotating r_max at theta = min", f"{result.nonrotating_r_max[0]:.6g}"),
        ("tolerance / scan", f"{grid.tol:g} in r / {grid.scan} cells"),
        ("time", f"{result.elapsed_s:.2f} s"),
        ("status", f"{result.status}" + (f" ({result.problem})" if result.problem else "")
         + f": {result.message}")]
    rows += [(f"ends: {name}", str(n)) for name, n in sorted(summary["condition_counts"].items())]
    session.table("collapse region", rows)
