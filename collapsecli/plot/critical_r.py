"""Figure of ``collapse critical-r``: the verified collapse fraction against r (one curve per series) with 95% Wilson
intervals and the critical r, and against N where the series has several sizes at one r. Draws a
:class:`~collapsecli.core.many_body.critical.CriticalResult`; computes nothing."""

from __future__ import annotations

import numpy as np

from collapsecli.plot import new_figure
from collapsecli.plot.many_body import _fraction_bars


def critical_r_figure(result, *, title: str = ""):
    """Left: fraction against r for every series at one N with more than one r, the crossing of 1/2 and its
    interval shaded; right (if a series has several N): fraction against N, one curve per r."""
    series = np.asarray(result.series)
    keys = sorted({(s, int(n)) for s, n in zip(series, result.n)})
    sizes = sorted({s for s in set(series) if len({int(n) for n in result.n[series == s]}) > 1})
    by_r = [(s, n) for s, n in keys if s not in sizes and np.sum((series == s) & (result.n == n)) > 1]
    unit = "spheres" if result.dim == 3 else "disks"
    in_legend = " spheres" if result.dim == 3 else ""  # the 2D figure as it was
    fig, axes = new_figure(11.0 if sizes else 6.4, 4.4, ncols=2 if sizes else 1, squeeze=False)
    ax = axes[0][0]
    crossings = {(c.series, c.n): c for c in result.crossings}
    for s, n in by_r:
        pick = (series == s) & (result.n == n)
        _fraction_bars(ax, result.r[pick], result.fraction[pick], result.ci_low[pick], result.ci_high[pick], "o-",
                       f"{s}, N = {n}{in_legend}")
        c = crossings.get((s, n))
        if c is not None and c.r_c is not None:
            ax.axvspan(c.low, c.high, alpha=0.12, color=ax.lines[-1].get_color() if ax.lines else None)
            ax.axvline(c.r_c, ls=":", color=ax.lines[-1].get_color() if ax.lines else None,
                       label=f"r_c = {c.r_c:.3f} [{c.low:.3f}, {c.high:.3f}]")
    ax.axhline(0.5, color="0.5", lw=0.8)
    ax.set_xlabel("r")
    ax.set_ylabel("runs with a verified collapse within the cap")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    if sizes:
        ax2 = axes[0][1]
        for s in sizes:
            for r in sorted(set(np.round(result.r[series == s], 10))):
                pick = (series == s) & (np.round(result.r, 10) == r)
                order = np.argsort(result.n[pick])
                _fraction_bars(ax2, result.n[pick][order], result.fraction[pick][order],
                               result.ci_low[pick][order], result.ci_high[pick][order], "s-", f"{s}, r = {r:g}")
                for n, f, frozen in zip(result.n[pick], result.fraction[pick], result.frozen[pick]):
                    if frozen:  # small boxes that froze before any trigger: not in the fraction, named here
                        ax2.annotate(f"{int(frozen)} frozen (r = {r:g})", (n, f if np.isfinite(f) else 0.5),
                                     textcoords="offset points", xytext=(6, 6), fontsize=7)
        ax2.set_xscale("log", base=2)
        ax2.set_xlabel(f"N ({unit})")
        ax2.set_ylim(-0.05, 1.05)
        ax2.grid(alpha=0.3)
        if ax2.get_legend_handles_labels()[0]:
            ax2.legend(fontsize=7)
    return fig
