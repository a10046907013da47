"""Figures of ``collapse probability``: Fig. 4 (log10 p over r and eta) and Fig. 5 (p against theta for several r).

They draw :class:`collapsecli.core.monte_carlo.PointResult` values (theta bins from the result's named edges,
intervals from :func:`collapsecli.core.stats.wilson_interval`); no physics is computed here.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import BoundaryNorm, ListedColormap
from matplotlib.patches import Rectangle

from collapsecli.core.monte_carlo import THETA_EDGES_DEG
from collapsecli.core.stats import wilson_interval
from collapsecli.plot import new_figure

#: Annotate the cells of Fig. 4 with their values when the grid has at most this many cells.
MAX_ANNOTATED_CELLS = 120


def _edges(values: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centre values (midpoints; the outer cells as wide as their neighbours)."""
    if values.size == 1:
        half = 0.05 if values[0] == 0 else abs(values[0]) * 0.1
        return np.array([values[0] - half, values[0] + half])
    mid = (values[1:] + values[:-1]) / 2
    return np.concatenate([[values[0] - (mid[0] - values[0])], mid, [values[-1] + (values[-1] - mid[-1])]])


def _cells(points, verified: bool):
    """Sorted r and eta values and, per (eta, r) cell, p (nan: not computed), its 95 % upper bound and trials."""
    rs = np.array(sorted({p.r for p in points}))
    etas = np.array(sorted({p.eta for p in points}))
    grid = np.full((etas.size, rs.size), np.nan)
    upper = np.full((etas.size, rs.size), np.nan)  # shown for empty cells
    trials = np.zeros((etas.size, rs.size), dtype=np.int64)
    for p in points:
        i, j = int(np.searchsorted(etas, p.eta)), int(np.searchsorted(rs, p.r))
        grid[i, j] = p.p_verified if verified else p.p
        upper[i, j] = p.p_verified_high if verified else p.p_high
        trials[i, j] = p.trials
    return rs, etas, grid, upper, trials


def _decade_range(*grids):
    """(lo, hi): the decades spanned by the positive values of the grids, or None."""
    positive = np.concatenate([g[np.isfinite(g) & (g > 0)] for g in grids])
    if not positive.size:
        return None
    lo = math.floor(math.log10(positive.min()))
    return lo, max(math.ceil(math.log10(positive.max())), lo + 1)


def _decades(fig, ax, grid, r_edges, eta_edges, span=None, bar: bool = True):
    """Grey cells, one level per decade of p (over ``span``, default the grid's own), and their colour bar;
    returns the decade range (lo, hi) or None."""
    span = span or _decade_range(grid)
    if span is None:
        return None
    lo, hi = span
    levels = np.arange(lo, hi + 1)
    n = levels.size - 1
    # Darker = more probable; the lightest decade is still visibly grey so that "zero" (white) stands out.
    greys = [str(g) for g in np.linspace(0.85, 0.1, n)] if n > 1 else ["0.5"]
    cmap = ListedColormap(greys)
    norm = BoundaryNorm(levels, cmap.N)
    with np.errstate(divide="ignore", invalid="ignore"):
        logp = np.where(grid > 0, np.log10(grid), np.nan)
    mesh = ax.pcolormesh(r_edges, eta_edges, np.ma.masked_invalid(logp), cmap=cmap, norm=norm,
                         edgecolors="0.6", linewidth=0.4)
    if bar:
        colour_bar = fig.colorbar(mesh, ax=ax, ticks=levels)
        colour_bar.ax.set_yticklabels([f"$10^{{{int(k)}}}$" for k in levels])
        colour_bar.set_label("collapse probability p (one grey level per decade)")
    return lo, hi


def _mark_empty_cells(ax, grid, r_edges, eta_edges) -> None:
    """Hatch the cells without a collapse; outline, dotted, the cells not computed."""
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            value = grid[i, j]
            x0, x1, y0, y1 = r_edges[j], r_edges[j + 1], eta_edges[i], eta_edges[i + 1]
            if np.isfinite(value) and value == 0:
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="white", edgecolor="0.6",
                                       hatch="///", linewidth=0.4))
            elif not np.isfinite(value):
                ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="none", edgecolor="0.8",
                                       linestyle=":", linewidth=0.4))


def _annotate(ax, rs, etas, grid, upper, decades) -> None:
    """Write each computed cell's p (or, for none, its upper bound); white on the darker half of the decades."""
    for i, eta in enumerate(etas):
        for j, r in enumerate(rs):
            value = grid[i, j]
            if not np.isfinite(value):
                continue
            text = (f"0\n(< {upper[i, j]:.0e})" if value == 0 else f"{value:.1e}").replace("e-0", "e-")
            dark = value > 0 and decades is not None and math.log10(value) > (decades[0] + decades[1]) / 2
            ax.text(r, eta, text, ha="center", va="center", fontsize=7 if grid.size > 40 else 9,
                    color="white" if dark else "black")


def _panel(fig, ax, points, verified: bool, span, bar: bool):
    """One Fig. 4 panel on ``ax``; returns the trials per cell."""
    rs, etas, grid, upper, trials = _cells(points, verified)
    r_edges, eta_edges = _edges(rs), _edges(etas)
    decades = _decades(fig, ax, grid, r_edges, eta_edges, span=span, bar=bar)
    _mark_empty_cells(ax, grid, r_edges, eta_edges)
    if grid.size <= MAX_ANNOTATED_CELLS // (2 if span else 1):
        _annotate(ax, rs, etas, grid, upper, decades)
    ax.set_xlim(r_edges[0], r_edges[-1])
    ax.set_ylim(eta_edges[0], eta_edges[-1])
    ax.set_xticks(rs)
    ax.set_yticks(etas)
    ax.set_xlabel("normal restitution r")
    ax.set_ylabel("tangential restitution η")
    return int(trials.max()) if trials.size else 0


def _inertia_label(points) -> str:
    """'I = 1.5' for the moment of inertia shared by the sweep (a 3D sweep's q), or their list; '' for none."""
    values = sorted({p.I for p in points})
    return "I = " + ", ".join(f"{v:g}" for v in values) if values else ""


def figure4(points, *, title: str | None = None, verified: bool = False):
    """Fig. 4: collapse probability over (r, eta), one grey level per decade of p; zero counts hatched.

    ``verified``: the verified twin: the separation criterion's ``p`` (left) and ``p_verified`` (right, real
    collapses only) side by side on the same grid and the same grey scale. The title names the sweep's I.
    """
    if not verified:
        fig, ax = new_figure(7.2, 5.4)
        n_trials = _panel(fig, ax, points, False, None, True)
        ax.set_title(title or f"Collapse probability (separation criterion), {_inertia_label(points)}, "
                     f"{n_trials:.3g} trials per cell\n"
                     "one grey level per decade; hatched: no collapse (95 % upper bound in brackets)", fontsize=10)
        return fig
    fig, ax = new_figure(13.0, 5.4)
    ax.remove()
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    span = _decade_range(_cells(points, False)[2], _cells(points, True)[2])
    n_trials = _panel(fig, left, points, False, span, False)
    _panel(fig, right, points, True, span, True)
    left.set_title("separation criterion (gap 1e-12)", fontsize=10)
    right.set_title("verified: real collapses only", fontsize=10)
    fig.suptitle(title or f"Collapse probability, {_inertia_label(points)}, {n_trials:.3g} trials per cell: "
                 "criterion and verified; one grey "
                 "level per decade, hatched: none (95 % upper bound)", fontsize=10)
    return fig


def figure5(points, *, eta: float | None = None, title: str | None = None, verified: bool = False):
    """Fig. 5: collapses per trial in 10-degree bins of theta, one line per r at one eta (Wilson 95 % bars).

    ``eta``: the eta to draw (default: the value of the sweep nearest the paper's 0.2). ``verified``: draw the
    real collapses (filled markers, solid) and the false alarms (open markers, dashed) separately, from the
    verified candidates' trigger angles.
    """
    etas = sorted({p.eta for p in points})
    if eta is None:
        eta = min(etas, key=lambda e: (abs(e - 0.2), e))
    chosen = sorted((p for p in points if p.eta == eta), key=lambda p: p.r)
    edges = np.asarray(THETA_EDGES_DEG)
    centres = (edges[:-1] + edges[1:]) / 2
    width = edges[1] - edges[0]
    fig, ax = new_figure(6.8, 4.8)
    markers = "osD^vP*X<>h"
    drawn = 0
    for k, p in enumerate(chosen):
        series = ([("real", p.theta_hist_real, "-", None), ("false alarms", p.theta_hist_false, "--", "none")]
                  if verified and p.theta_hist_real is not None else [("collapses", p.theta_hist, "-", None)])
        colour = f"C{k % 10}"
        for name, counts, style, face in series:
            counts = np.asarray(counts)
            if p.trials == 0 or counts.sum() == 0:
                continue
            prob = counts / p.trials
            low, high = wilson_interval(counts, p.trials)
            shown = counts > 0
            ax.errorbar(centres[shown], prob[shown], yerr=[prob[shown] - low[shown], high[shown] - prob[shown]],
                        marker=markers[k % len(markers)], markersize=5, capsize=2, linewidth=1.2, linestyle=style,
                        color=colour, markerfacecolor=face, label=f"r = {p.r:g}: {int(counts.sum())} {name}")
            drawn += 1
    ax.set_yscale("log")
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xticks(np.arange(edges[0], edges[-1] + 1, 2 * width))
    ax.set_xlabel("θ at the central disk or sphere at collapse (degrees; 10° bins)")
    ax.set_ylabel("events per trial in the bin" if verified else "collapses per trial in the bin")
    n_trials = max((p.trials for p in chosen), default=0)
    ax.set_title(title or f"Collapse probability against θ, η = {eta:g}, I = {chosen[0].I:g} "
                 f"({n_trials:.3g} trials per r)" if chosen else "no data", fontsize=10)
    if drawn:
        ax.legend(fontsize=8, loc="best")
    else:
        ax.text(0.5, 0.5, "no collapses at this η", transform=ax.transAxes, ha="center", va="center")
    ax.grid(True, which="both", alpha=0.3)
    return fig
