"""``collapse tradeoff``: speed against accuracy of the project's methods, measured on this machine."""

from __future__ import annotations

import math
import os
import platform
import time
from typing import Annotated, Optional

import typer

from collapsecli.cli.common import (FormatOption, OutOption, OutputFormat, QuietOption, Session, VerboseOption,
                                    run_command, seed_value)
from collapsecli.studies import tradeoff as to

#: Every file this command can write into --out (an earlier run's copy that this run does not write is removed).
OUTPUT_FILES = ("summary.csv", "validity.csv", "region.csv", "region_boundaries.csv", "monte_carlo.csv",
                "monte_carlo_criterion.csv", "many_body.csv", "many_body_runs.csv", "precision.csv", "precision.png",
                "region.png", "monte_carlo.png", "many_body.png")

HELP = f"""Speed against accuracy: measure each method on this machine and chart cost against accuracy or reach.

Charts (--charts, comma-separated; default all):

precision: three-body collapse from the eigenmode (Fig. 2 case r=0.1, eta=0.05, theta=84.8, I=1.5, and a
nonrotating case) in each arithmetic (numba float64 kernel, float64 twin, compiled double-double, mpmath
20/30/50/100 digits), criterion off so each run goes until its arithmetic gives out: time per collision against the smallest gap
followed within {to.FAITHFUL_RTOL:g} relative of a {to.REFERENCE_DIGITS}-digit reference, and against the error of
the fitted lambda.

region: bisection tolerance and scan resolution of the collapse region against wall time and the error of the
r-boundaries against a 50-digit mpmath bisection.

monte-carlo: trials against wall time and the 95% interval width; separation threshold against the
probability verified in extended precision.

many-body: separation threshold 1e-9 .. 1e-16 against the collapse verdicts of Fig. 6 runs (N=1024, r=0.7,
eta=0.3), and the trigger gaps below what float64 positions resolve.

--budget S limits each chart to about S seconds (finished points are kept; status 'wall_time').
--quick: small versions of the charts, under a minute in total.
With --out DIR: CHART.csv and CHART.png per chart (plus region_boundaries.csv, monte_carlo_criterion.csv,
many_body_runs.csv), summary.csv, validity.csv (where each method is valid, read off the measurements) and
metadata.json (timings, machine, load). Timings are of one process on this
machine under its current load.
"""


def tradeoff_command(
    charts: Annotated[str, typer.Option("--charts", help="Charts to measure, comma-separated: "
                                        + ", ".join(to.CHARTS) + ".")] = ",".join(to.CHARTS),
    quick: Annotated[bool, typer.Option("--quick", help="Small versions of the charts (under a minute in "
                                        "total).")] = False,
    budget: Annotated[Optional[float], typer.Option("--budget", help="Time budget per chart in seconds (default: "
                                                    f"{to.QUICK_BUDGET_S:g} with --quick, {to.FULL_BUDGET_S:g} "
                                                    "otherwise).")] = None,
    seed: Annotated[str, typer.Option("--seed", metavar="INTEGER", help="Seed of the Monte Carlo and many-body "
                                      "initial conditions, 0 <= seed <= 2^63 - 1.")] = "0",
    out: OutOption = None,
    fmt: FormatOption = OutputFormat.table,
    quiet: QuietOption = False,
    verbose: VerboseOption = False,
):
    settings = to.TradeoffSettings(charts=tuple(c for c in charts.split(",") if c.strip()), quick=quick,
                                   budget_s=budget, seed=seed_value(seed))
    session = Session("tradeoff", fmt=fmt, out=out, quiet=quiet, verbose=verbose, writes=OUTPUT_FILES)
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    session.info(f"measuring {', '.join(settings.charts)} ({'quick, ' if quick else ''}budget {settings.budget:g} s "
                 f"per chart; load average {load[0]:.2f} on {os.cpu_count()} cores)")
    stdout = {OutputFormat.csv: "summary.csv", OutputFormat.json: "summary"}.get(fmt)
    run_command(session, lambda: to.run_tradeoff(settings, observer=_observer(session)),
                parameters=settings.parameters(), report=_report, figures=_figures, stdout=stdout,
                seed=settings.seed, extra_metadata=lambda result: _metadata(session, result, load))


tradeoff_command.__doc__ = HELP


def _g(x) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3g}"


def _observer(session: Session):
    """Progress of the study on stderr: a line per chart, a line per point with --verbose."""
    current = [""]

    def observer(label: str) -> None:
        chart = label.split(":")[0]
        if chart != current[0]:
            current[0] = chart
            session.info(f"[bold]{chart}[/bold] ...")
        session.detail(f"  {label}")

    return observer


def _metadata(session: Session, result: to.TradeoffResult, load) -> dict:
    """The study's own metadata: chart timings, each chart's status, the machine and its load at the start."""
    return {"timings_s": {**result.timings, "total": time.perf_counter() - session.started},
            "chart_status": result.chart_status(),
            "machine": {"cpu_count": os.cpu_count(), "load_average_at_start": list(load),
                        "processor": platform.processor(), "python": platform.python_version()}}


def _figures(result: to.TradeoffResult):
    from collapsecli.plot import tradeoff as plots

    if result.precision is not None and result.precision.points:
        yield "precision.png", plots.precision_figure(result.precision)
    if result.region is not None and result.region.settings:
        yield "region.png", plots.region_figure(result.region)
    if result.monte_carlo is not None and (result.monte_carlo.trials or result.monte_carlo.criterion):
        yield "monte_carlo.png", plots.monte_carlo_figure(result.monte_carlo)
    if result.many_body is not None and result.many_body.points:
        yield "many_body.png", plots.many_body_figure(result.many_body)


def _g(x) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3g}"


def _report(session: Session, result: to.TradeoffResult) -> None:
    if result.precision is not None:
        session.table("three-body precision (criterion off; runs go until the arithmetic gives out)",
                      [(p.case, p.arithmetic, p.status, p.collisions, _g(p.seconds_per_collision),
                        p.faithful_collisions, _g(p.faithful_gap), _g(p.final_gap), _g(p.lambda_error))
                       for p in result.precision.points],
                      ("case", "arithmetic", "status", "collisions", "s/collision", "faithful", "faithful gap",
                       "reached gap", "|lambda err|"))
    if result.region is not None:
        points = result.region.settings[0].grid_points if result.region.settings else 0
        session.table("collapse region (boundary errors vs 50-digit mpmath)",
                      [(f"{s.tol:g}", s.scan, _g(s.wall_s), f"{s.found}/{s.found + s.missed}", _g(s.max_error))
                       for s in result.region.settings],
                      ("tol", "scan", f"wall s ({points} pts)", "found", "max error"))
    if result.monte_carlo is not None:
        _report_monte_carlo(session, result.monte_carlo)
    if result.many_body is not None:
        mb = result.many_body
        session.table(f"many-body verdicts (N={mb.n}; float64 resolves gaps down to ~{mb.resolution:.0e})",
                      [(f"{m.gap_threshold:g}" + ("" if m.accepted else " (raw)"), m.runs, m.confirmed, m.raw_triggers,
                        m.false_alarms, m.unresolved_triggers, _g(m.median_cpp), m.statuses) for m in mb.points],
                      ("threshold", "runs", "confirmed", "raw triggers", "false alarms", "unresolved",
                       "median coll./disk", "statuses"))
    validity = result.validity_rows()
    session.table("where each method is valid (validity.csv)", list(zip(*validity.values())),
                  ("method", "valid", "evidence"))
    colour = "green" if result.status == to.COMPLETED else "yellow"
    session.info(f"[{colour}]{result.status}[/{colour}]: {result.message}")


def _report_monte_carlo(session: Session, mc) -> None:
    session.table("Monte Carlo: trials", [(t.trials, _g(t.wall_s), t.collapsed, _g(t.p), _g(t.ci_width))
                                          for t in mc.trials],
                  ("trials", "wall s", "collapsed", "p", "CI width"))
    session.table("Monte Carlo: criterion vs verified",
                  [(f"{c.gap_threshold:g}", c.trials, c.collapsed, c.precision_lost, _g(c.p), f"{c.real}/{c.checked}",
                    c.false_alarms, _g(c.p_verified), _g(c.verify_s)) for c in mc.criterion],
                  ("gap", "trials", "collapsed", "prec. lost", "p", "real/checked", "false", "p verified",
                   "verify s"))
