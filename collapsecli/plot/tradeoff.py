"""Figures of ``collapse tradeoff``: cost on one axis, accuracy or reach on the other, one point per method/setting.

Each function takes a chart result of :mod:`collapsecli.studies.tradeoff` and returns a matplotlib figure; no physics here.
"""

from __future__ import annotations

import math

import numpy as np

from collapsecli.plot import new_figure

_CASE_STYLE = {"fig2": ("o", "tab:blue", "Fig. 2 case (r=0.1, eta=0.05, theta=84.8)"),
               "nonrotating": ("s", "tab:orange", "nonrotating (r=0.04, eta=1, theta=20)")}
_ARITH_COLOURS = {"float64 kernel": "black", "float64 twin": "tab:gray", "mpmath 20": "tab:green",
                  "mpmath 30": "tab:olive", "mpmath 50": "tab:purple", "mpmath 100": "tab:red"}


def _finite(values) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    return a[np.isfinite(a) & (a > 0)]


def precision_figure(result):
    """Two panels: time per collision against (a) the depth followed faithfully, (b) the lambda error.

    Colour = arithmetic, marker = case; in (a) a filled marker is the faithful depth and the hollow one above it
    the gap the run reached before it stopped (precision_lost), joined by a thin line.
    """
    from matplotlib.lines import Line2D

    fig, (ax1, ax2) = new_figure(12.0, 5.8, ncols=2)
    arithmetics = list(dict.fromkeys(p.arithmetic for p in result.points))
    for p in result.points:
        marker = _CASE_STYLE.get(p.case, ("^", None, p.case))[0]
        colour = _ARITH_COLOURS.get(p.arithmetic, "tab:cyan")
        t = p.seconds_per_collision
        ax1.plot([t, t], [p.faithful_gap, p.final_gap], color=colour, lw=0.8, alpha=0.6)
        ax1.plot(t, p.faithful_gap, marker=marker, color=colour, ms=9, ls="none")
        ax1.plot(t, p.final_gap, marker=marker, color=colour, ms=8, mfc="none", ls="none")
        if p.lambda_error > 0:
            ax2.plot(t, p.lambda_error, marker=marker, color=colour, ms=9, ls="none")
    for ax in (ax1, ax2):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("engine time per collision (s, one core of this machine)")
        ax.grid(True, which="major", alpha=0.3)
    ax1.set_yticks([10.0 ** -k for k in range(0, 106, 15)])
    ax1.invert_yaxis()
    ax1.set_ylabel("gap of the colliding pair (units of R; deeper is up)")
    ax1.set_title(f"reach: filled = followed within {result.rtol:g} of the reference,\n"
                  "hollow = reached before precision_lost", fontsize=10)
    ax2.set_ylabel("|fitted lambda of |V^c| - linear-theory lambda|")
    ax2.set_title("accuracy of the fitted ratio lambda (deeper runs see frozen normals)", fontsize=10)
    handles = [Line2D([], [], color=_ARITH_COLOURS.get(a, "tab:cyan"), marker="o", ls="none", ms=8, label=a)
               for a in arithmetics]
    cases = list(dict.fromkeys(p.case for p in result.points))
    handles += [Line2D([], [], color="black", marker=_CASE_STYLE.get(c, ("^", None, c))[0], ls="none", ms=8,
                       mfc="white", label=_CASE_STYLE.get(c, (None, None, c))[2]) for c in cases]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    return fig


def region_figure(result):
    """Wall time on the timing grid against the largest boundary error, one line per scan resolution."""
    fig, ax = new_figure(7.5, 5.6)
    scans = sorted({s.scan for s in result.settings})
    colours = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
    n_boundaries = len(result.boundaries)
    for k, scan in enumerate(scans):
        pts = sorted((s for s in result.settings if s.scan == scan), key=lambda s: -s.tol)
        c = colours[k % len(colours)]
        missed = max((s.missed for s in pts), default=0)
        label = f"scan {scan} cells" + (f" (misses {missed} of {n_boundaries} boundaries)" if missed else "")
        ax.plot([s.wall_s for s in pts], [s.max_error for s in pts], marker="o", color=c, label=label)
        if k == 0:
            for s in pts:
                ax.annotate(f"tol {s.tol:.0e}", (s.wall_s, s.max_error), textcoords="offset points", xytext=(6, -2),
                            fontsize=8)
    grid = result.settings[0].grid_points if result.settings else 0
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import NullFormatter

    walls = [st.wall_s for st in result.settings]
    if walls:
        lo, hi = min(walls) / 1.5, max(walls) * 1.5
        ticks = [m * 10.0 ** e for e in range(-6, 4) for m in (1, 2, 5) if lo <= m * 10.0 ** e <= hi]
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{t:g}" for t in ticks])
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(f"wall time of a {grid}-point (eta, theta) grid (s, median of interleaved repeats)")
    ax.set_ylabel("largest |r_boundary - 50-digit mpmath| at the probes")
    ax.set_title(f"collapse region (I = {result.I:g}): tolerance / scan against time and error")
    ax.grid(True, which="major", alpha=0.3)
    fig.legend(loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    return fig


def monte_carlo_figure(result):
    """(a) trials against wall time and CI width; (b) criterion threshold against criterion and verified p."""
    fig, (ax1, ax2) = new_figure(12.0, 5.0, ncols=2)
    tr = result.trials
    if tr:
        ax1.plot([p.wall_s for p in tr], [p.ci_width for p in tr], marker="o", color="tab:blue")
        for p in tr:
            ax1.annotate(f"{p.trials:,} trials", (p.wall_s, p.ci_width), textcoords="offset points", xytext=(6, 4),
                         fontsize=8)
        ax1.set_xscale("log")
        ax1.set_yscale("log")
        ax1.margins(x=0.25, y=0.1)
    ax1.set_xlabel("wall time (s, one process, this machine)")
    ax1.set_ylabel("width of the Wilson 95% interval of p")
    ax1.set_title(f"Monte Carlo cost (r={result.params.r:g}, eta={result.params.eta:g}, I={result.params.I:g})")
    ax1.grid(True, which="major", alpha=0.3)
    cr = result.criterion
    if cr:
        g = np.array([p.gap_threshold for p in cr])
        p = np.array([p.p for p in cr])
        err = np.array([[q.p - q.p_low for q in cr], [q.p_high - q.p for q in cr]])
        ax2.errorbar(g, p, yerr=err, marker="o", capsize=3, color="tab:blue", label="separation criterion")
        pv = np.array([q.p_verified for q in cr])
        errv = np.array([[q.p_verified - q.p_verified_low for q in cr], [q.p_verified_high - q.p_verified for q in cr]])
        ax2.errorbar(g * 1.15, pv, yerr=errv, marker="s", capsize=3, color="tab:red",
                     label=f"verified ({result.verify_digits} digits, gap {result.verify_gap:g})")
        for n, q in enumerate(cr):
            note = f"{q.false_alarms}/{q.checked} false\n{q.precision_lost} prec. lost"
            ax2.annotate(note, (q.gap_threshold, q.p_high), textcoords="offset points", xytext=(0, 6 + 18 * (n % 2)),
                         fontsize=7, ha="center")
        ax2.set_xscale("log")
        ax2.invert_xaxis()
        top = max(float(np.nanmax([q.p_high for q in cr])), float(np.nanmax(pv + errv[1])))
        ax2.set_ylim(0, 1.45 * top)
        ax2.margins(x=0.1)
        ax2.legend(fontsize=8, loc="lower left")
    ax2.set_xlabel("separation threshold (gap, units of R)")
    ax2.set_ylabel("collapse probability")
    ax2.set_title(f"criterion against verified probability ({cr[0].trials:,} trials each)" if cr else "criterion")
    ax2.grid(True, which="major", alpha=0.3)
    return fig


def many_body_figure(result):
    """(a) threshold against the verdicts; (b) the gap of the triggering pair against the threshold."""
    fig, (ax1, ax2) = new_figure(12.0, 5.0, ncols=2)
    _verdict_bars(ax1, result)
    _trigger_gaps(ax2, result)
    return fig


def _verdict_bars(ax1, result) -> None:
    """Bars per threshold: confirmed, raw triggers, no collapse, false alarms (and other stops stacked)."""
    pts = result.points
    th = np.array([p.gap_threshold for p in pts])
    if pts:
        width = 0.2
        x = np.arange(len(pts))
        confirmed = np.array([p.confirmed for p in pts])
        raw = np.array([p.raw_triggers for p in pts])
        other = np.array([p.other_status for p in pts])
        none = np.array([p.runs for p in pts]) - confirmed - raw - other
        ax1.bar(x - 1.5 * width, confirmed, width, label="confirmed collapse", color="tab:red")
        ax1.bar(x - 0.5 * width, raw, width, label="raw trigger, unconfirmed (threshold refused by the engine)",
                color="mistyrose", edgecolor="tab:red", hatch="//")
        ax1.bar(x + 0.5 * width, none, width, label="no collapse (cap reached)", color="tab:gray")
        ax1.bar(x + 1.5 * width, [p.false_alarms for p in pts], width, label="false alarms passed over",
                color="tab:orange")
        if other.any():
            ax1.bar(x - 1.5 * width, other, width, bottom=confirmed, label="other stop (precision_lost, ...)",
                    color="black")
        ax1.set_xticks(x)
        ax1.set_xticklabels([f"{t:.0e}" + ("" if p.accepted else "*") for t, p in zip(th, pts)], rotation=30)
        ax1.legend(fontsize=7, loc="upper left")
        ax1.set_ylim(0, 1.45 * max(1, int(np.max([p.runs for p in pts])), int(np.max([p.false_alarms for p in pts]))))
    ax1.set_xlabel("separation threshold (units of R; * = below the engine's minimum, raw engine)")
    ax1.set_ylabel(f"runs (of {pts[0].runs if pts else 0}) / alarms")
    ax1.set_title(f"many-body verdicts (N={result.n}, r={result.params.r:g}, eta={result.params.eta:g}, "
                  f"nu={result.nu:g})")
    ax1.grid(True, axis="y", alpha=0.3)


def _trigger_gaps(ax2, result) -> None:
    """The triggering pair's gap against the threshold, with gap = threshold and the float64 resolution."""
    th = np.array([p.gap_threshold for p in result.points])
    runs = [r for r in result.runs if math.isfinite(r.trigger_gap)]
    if runs:
        t = np.array([r.gap_threshold for r in runs])
        g = np.array([r.trigger_gap for r in runs])
        pos = g > 0
        acc = np.array([r.accepted for r in runs])
        ax2.plot(t[pos & acc], g[pos & acc], "o", color="tab:red", label="trigger gap (confirmed collapse)")
        if (pos & ~acc).any():
            ax2.plot(t[pos & ~acc], g[pos & ~acc], "o", mfc="none", color="tab:red", label="trigger gap (raw engine)")
        if (~pos).any():
            ax2.plot(t[~pos], np.full((~pos).sum(), t.min() / 10), "v", color="black",
                     label="trigger gap <= 0 (plotted at the bottom)")
    lo = float(th.min()) if th.size else 1e-16
    hi = float(th.max()) if th.size else 1e-9
    line = np.array([lo / 3, hi * 3])
    ax2.plot(line, line, "k--", lw=0.8, label="gap = threshold")
    ax2.axhline(result.resolution, color="tab:purple", lw=1.0,
                label=f"float64 resolution of cell-local positions (~{result.resolution:.0e})")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    ax2.invert_xaxis()
    ax2.set_xlabel("separation threshold (units of R)")
    ax2.set_ylabel("gap of the pair that triggered (units of R)")
    ax2.set_title("float64 breakdown: triggers below the resolution are noise")
    ax2.grid(True, which="major", alpha=0.3)
    ax2.legend(fontsize=8, loc="upper right")
