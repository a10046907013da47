"""Figure of ``collapse region``: the paper's Fig. 3, the border r_max of the collapse region over (theta, eta).

Draws a :class:`collapsecli.core.region.RegionResult`; no physics is computed here.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import BoundaryNorm
from matplotlib.patches import Patch

from collapsecli.plot import new_figure

#: Contour levels of r_max (the collapse set is [0, r_max) except in the erratum-4 wedge, outlined separately).
LEVELS = np.round(np.arange(0.0, 1.0001, 0.1), 10)
GEOMETRIC_LIMIT_DEG = 120.0
#: r_max in Unicode subscripts: every label is plain text, since the first mathtext label costs ~0.3 s (its parser
#: is built on first use), a tenth of the whole command's time.
R_MAX = "r\u2098\u2090\u2093"
#: Where the two panels and the colour bar sit (fractions of the figure), fitted once to the labels.
FRAME = {"left": 0.105, "right": 0.855, "bottom": 0.075, "top": 0.955, "hspace": 0.08}
COLORBAR = (0.885, 0.13, 0.025, 0.76)  # left, bottom, width, height


def region_figure(result, *, title: str | None = None):
    """Fig. 3: filled contours of r_max(theta, eta), with the nonrotating case (eta = 1) in a strip above.

    Marked: theta > 120 degrees (geometrically prohibited, hatched), the region without collapse (white, incl. the
    small-angle prohibited region at large eta), the critical angle of corrected eq. (11) and the points where the
    collapse set does not start at r = 0 (erratum 4, outlined). For 3D spheres (``result.out_of_plane`` set) the
    region is the in-plane one at I = q, and the points where the out-of-plane pair dominates |u| somewhere in
    their collapse set are outlined too.
    """
    grid = result.grid
    r_max = np.where(result.n_intervals >= 0, result.r_max, np.nan)
    # fixed margins instead of the constrained layout: the same picture, drawn in about half the time
    fig, (top, ax) = new_figure(7.6, 6.6, layout=None, nrows=2, sharex=True,
                                gridspec_kw={"height_ratios": [1, 4.2], **FRAME})
    _draw_nonrotating(top, grid.theta_deg, np.asarray(result.nonrotating_r_max))
    default_title = (f"collapse region of the linear theory, I = {grid.I:g}" if result.out_of_plane is None else
                     f"3D spheres: in-plane collapse region at I = q = {grid.I:g}")
    top.set_title(title or default_title, fontsize=11)
    filled = _draw_rotating(ax, result, r_max)
    bar = fig.colorbar(filled, cax=fig.add_axes(COLORBAR), ticks=LEVELS)
    bar.set_label(f"{R_MAX}: collapse possible for r below (linear theory)")
    if grid.eta.max() >= 1.0:
        ax.axhline(1.0, color="k", ls=":", lw=2.0, clip_on=False)
    _mark_angles(top, ax, result, r_max)
    _legend_and_limits(ax, result)
    return fig


def _draw_nonrotating(top, theta: np.ndarray, nonrot: np.ndarray) -> None:
    """The nonrotating case, eta = 1 (the paper's dotted line), in the strip above."""
    if nonrot.size != theta.size:
        return
    top.plot(theta, nonrot, ":", color="k", lw=1.8, label="nonrotating, η = 1 (k± of eq. 10)")
    top.fill_between(theta, 0, nonrot, color="0.8")
    top.axhline(9 - 4 * math.sqrt(5), color="0.4", lw=0.7, ls="--")
    top.text(theta.min() + 0.01 * np.ptp(theta) + 0.5, 9 - 4 * math.sqrt(5),
             " 9 − 4√5", va="bottom", fontsize=8, color="0.3")
    top.set_ylim(0, max(0.07, 1.25 * float(np.nanmax(nonrot)) if np.any(nonrot > 0) else 0.07))
    top.set_ylabel(R_MAX)
    top.legend(loc="upper right", fontsize=8, frameon=False)


def _draw_rotating(ax, result, r_max: np.ndarray):
    """Filled contours of r_max for eta < 1 (cells for a single row or column); returns the mappable."""
    theta, eta = result.grid.theta_deg, result.grid.eta
    cmap = _cmap()
    norm = BoundaryNorm(LEVELS, cmap.N)
    # eta = 1 is discontinuous (claim iii): it is drawn in the strip above, not interpolated into the contours
    rotating = eta < 1.0
    eta_rot, r_rot = eta[rotating], r_max[rotating]
    r_min_rot = result.r_min[rotating]
    if theta.size < 2 or eta_rot.size < 2:  # a single row or column: draw cells
        return ax.pcolormesh(_edges(theta), _edges(eta), np.ma.masked_where(~(r_max > 0), r_max), cmap=cmap,
                             norm=norm)
    masked = np.ma.masked_where(~(r_rot > 0), r_rot)
    filled = ax.contourf(theta, eta_rot, masked, levels=LEVELS, cmap=cmap, norm=norm)
    lines = ax.contour(theta, eta_rot, masked, levels=LEVELS[1:-1], colors="k", linewidths=0.4)
    ax.clabel(lines, fmt="%.1f", fontsize=7, inline_spacing=2)
    # erratum 4: the collapse set is (r_lo, r_hi) with r_lo > 0
    wedge = np.where(np.isfinite(r_min_rot) & (r_min_rot > 0), 1.0, 0.0)
    if wedge.any():
        ax.contour(theta, eta_rot, wedge, levels=[0.5], colors="m", linewidths=1.2)
    dominated = _out_of_plane_points(result)
    if dominated is not None and dominated[rotating].any():
        ax.contour(theta, eta_rot, dominated[rotating].astype(float), levels=[0.5], colors=OUT_OF_PLANE_COLOUR,
                   linewidths=1.4, linestyles="--")
    return filled


#: Outline of the points where the out-of-plane pair dominates |u| (3D).
OUT_OF_PLANE_COLOUR = "tab:red"


def _out_of_plane_points(result):
    """(n_eta, n_theta) bool: the out-of-plane pair dominates |u| for part of the point's collapse set; None in 2D."""
    oop = result.out_of_plane
    if oop is None:
        return None
    return np.nan_to_num(oop.point_length, nan=0.0) > 0.0


def _mark_angles(top, ax, result, r_max: np.ndarray) -> None:
    """The geometric limit 120 degrees (hatched beyond), the critical angle and the small-angle prohibited region."""
    theta, eta = result.grid.theta_deg, result.grid.eta
    t_lo, t_hi = float(theta.min()), float(theta.max())
    if t_hi > GEOMETRIC_LIMIT_DEG:
        for axis in (top, ax):
            axis.axvspan(GEOMETRIC_LIMIT_DEG, t_hi, facecolor="none", hatch="//", edgecolor="0.55", lw=0)
            axis.axvline(GEOMETRIC_LIMIT_DEG, color="0.3", lw=0.8)
        ax.text((GEOMETRIC_LIMIT_DEG + t_hi) / 2, eta.min() + 0.04 * np.ptp(eta), "θ > 120°\nprohibited",
                ha="center", va="bottom", fontsize=8, color="0.2",
                bbox={"boxstyle": "round", "fc": "white", "ec": "0.6", "alpha": 0.85})
    crit = result.critical_angle_deg
    if np.isfinite(crit) and t_lo <= crit <= t_hi:
        for axis in (top, ax):
            axis.axvline(crit, color="tab:red", lw=1.0, ls="--")
        ax.text(crit + 1.5, eta.min() + 0.30 * np.ptp(eta),
                f"critical angle {crit:.1f}° (eq. 11, corrected):\nfor η → 1 collapse needs θ above it",
                fontsize=8, color="tab:red", va="center")
    # the prohibited region at small angles and large eta: label it where it is
    no_collapse = ~(r_max > 0)
    small = theta <= min(crit if np.isfinite(crit) else 40.0, t_hi)
    upper = (eta >= 0.5) & (eta < 1.0)
    if small.sum() >= 2 and upper.any() and no_collapse[np.ix_(upper, small)].mean() > 0.5:
        ax.text(float(np.mean(theta[small])), 0.72, "prohibited:\nsmall θ,\nlarge η",
                ha="center", va="center", fontsize=8, color="0.25")


def _legend_and_limits(ax, result) -> None:
    theta, eta = result.grid.theta_deg, result.grid.eta
    t_lo, t_hi = float(theta.min()), float(theta.max())
    legend = [Patch(facecolor="white", edgecolor="0.5", label="no collapse for any r")]
    if eta.max() >= 1.0:
        from matplotlib.lines import Line2D

        legend.append(Line2D([], [], color="k", ls=":", lw=2.0, label="η = 1: nonrotating (strip above)"))
    if np.any(np.isfinite(result.r_min) & (result.r_min > 0)):
        legend.append(Patch(facecolor="none", edgecolor="m", label="collapse only for r in (r_lo, r_hi), r_lo > 0"))
    dominated = _out_of_plane_points(result)
    if dominated is not None and dominated.any():
        legend.append(Patch(facecolor="none", edgecolor=OUT_OF_PLANE_COLOUR, ls="--",
                            label="3D: out-of-plane pair dominates |u| for some r"))
    ax.legend(handles=legend, loc="lower left", fontsize=8, framealpha=0.9)
    ax.set_xlabel("θ (degrees)")
    ax.set_ylabel("η (tangential restitution)")
    # a single theta or eta value: show its cell (the pcolormesh edges) instead of a zero-width axis
    if t_hi > t_lo:
        ax.set_xlim(t_lo, t_hi)
    else:
        ax.set_xlim(*_edges(np.array([t_lo]))[[0, -1]])
    if eta.max() > eta.min():
        ax.set_ylim(float(eta.min()), float(eta.max()))
    else:
        ax.set_ylim(*_edges(eta[:1])[[0, -1]])


def _cmap():
    import matplotlib

    return matplotlib.colormaps["viridis"].resampled(LEVELS.size - 1)


def _edges(values: np.ndarray) -> np.ndarray:
    if values.size == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mid = (values[1:] + values[:-1]) / 2
    return np.concatenate([[values[0] - (mid[0] - values[0])], mid, [values[-1] + (values[-1] - mid[-1])]])
