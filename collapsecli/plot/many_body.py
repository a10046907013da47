"""Figures of ``collapse many-body``: the Fig. 6 configuration with a zoom on the collapse, the cooling curve
against Haff's law, and the ensemble's collapse fraction against r. Drawing only; the numbers come from
:mod:`collapsecli.core.many_body`.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.collections import EllipseCollection, LineCollection

from collapsecli.plot import new_figure

_EDGE = "0.35"
_FILL = "tab:red"
#: Above this many disks the overview panel of Fig. 6 is a density map (area fraction per bin) instead of every
#: disk outlined: 10^6 outlines take tens of seconds to draw and render as a uniform grey at any resolution. The
#: zoom panel still draws every disk near the collapse, to scale.
OVERVIEW_DISKS_MAX = 20_000
#: The zoom window is capped to hold about this many disks at the mean density (a half side of
#: sqrt(ZOOM_DISKS_MAX pi / nu) / 2): in a gas that has not collapsed the last collisions are spread over the whole
#: box, and a window around all of them would draw every disk. A capped window is centred on the last collision.
ZOOM_DISKS_MAX = 5_000
#: Bins per side of the density map (a bin then holds ~N / 40000 disks: 25 at N = 10^6).
DENSITY_BINS = 200


def _disks(ax, x, y, box, *, facecolors="none", edgecolors=_EDGE, linewidth=0.4, zorder=1, periodic=True):
    """Disks of radius 1 at (x, y) in data units; images of disks that cross an edge of the box too."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    fc = facecolors
    if periodic and x.size:
        xs, ys, keep = [x], [y], [np.arange(x.size)]
        for ox in (-box, 0.0, box):
            for oy in (-box, 0.0, box):
                if ox == 0.0 and oy == 0.0:
                    continue
                sx, sy = x + ox, y + oy
                near = (sx > -1) & (sx < box + 1) & (sy > -1) & (sy < box + 1)
                xs.append(sx[near])
                ys.append(sy[near])
                keep.append(np.flatnonzero(near))
        x = np.concatenate(xs)
        y = np.concatenate(ys)
        idx = np.concatenate(keep)
        if not isinstance(facecolors, str):
            fc = np.asarray(facecolors)[idx]
    coll = EllipseCollection(np.full(x.size, 2.0), np.full(x.size, 2.0), np.zeros(x.size), units="xy",
                             offsets=np.column_stack([x, y]), offset_transform=ax.transData, facecolors=fc,
                             edgecolors=edgecolors, linewidths=linewidth, zorder=zorder)
    ax.add_collection(coll)
    return coll


def configuration_figure(state, line, events, *, title: str = "", zoom_margin: float = 6.0):
    """Fig. 6: all disks to scale in the box, the disks of the last collisions filled, and a zoom on them.

    ``state``: :class:`ManyBodyState`; ``line``: :class:`CollapseLine`; ``events``: recorded collisions (columns).
    In the zoom the disks are coloured by how many of the last collisions they took part in, and each of those
    collisions is drawn as a segment between the two centres (the collapse line).
    """
    fig, (ax, az) = new_figure(12.0, 6.8, ncols=2, gridspec_kw={"width_ratios": [1, 1]})
    box = state.box
    n = state.n
    if n <= OVERVIEW_DISKS_MAX:
        lw = 0.5 if n <= 4096 else 0.15
        _disks(ax, state.x, state.y, box, linewidth=lw)
        _disks(ax, np.mod(line.x, box), np.mod(line.y, box), box, facecolors=_FILL, edgecolors=_FILL,
               linewidth=lw, zorder=2)
        note = ""
    else:
        _density_map(fig, ax, state)
        ax.plot(np.mod(line.x, box), np.mod(line.y, box), "o", ms=3, color=_FILL, zorder=2)
        note = f"\ndensity map (N > {OVERVIEW_DISKS_MAX:,}); red: disks of the last collisions"
    ax.set_xlim(0, box)
    ax.set_ylim(0, box)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title((title or f"{n} disks, box side {box:.4g} R") + note, fontsize=10 if not note else 9)
    if line.disks.size == 0:
        az.set_axis_off()
        return fig
    cx, cy = float(np.mean(line.x)), float(np.mean(line.y))
    half = max(np.ptp(line.x), np.ptp(line.y)) / 2 + zoom_margin
    half_max = math.sqrt(ZOOM_DISKS_MAX * math.pi / state.nu) / 2
    capped = half > half_max
    if capped:  # spread-out last collisions (no collapse): a window of ~ZOOM_DISKS_MAX disks at the last one
        last = np.flatnonzero(line.disks == int(np.asarray(events["j"])[-1])) if len(events["j"]) else []
        k = int(last[0]) if len(last) else 0
        cx, cy, half = float(line.x[k]), float(line.y[k]), half_max
    # zoom frame on the overview (wrapped into the box)
    fx, fy = (cx - half) % box, (cy - half) % box
    for ox in (0.0, -box):
        for oy in (0.0, -box):
            ax.add_patch(_rectangle(fx + ox, fy + oy, 2 * half))
    # zoom: every disk whose nearest image lies in the window
    dx = state.x - cx
    dy = state.y - cy
    dx -= box * np.round(dx / box)
    dy -= box * np.round(dy / box)
    near = (np.abs(dx) < half + 1) & (np.abs(dy) < half + 1)
    _disks(az, cx + dx[near], cy + dy[near], box, linewidth=0.8, periodic=False)
    ev_i = np.asarray(events["i"], dtype=np.int64)[-line.collisions:]
    ev_j = np.asarray(events["j"], dtype=np.int64)[-line.collisions:]
    counts = np.array([np.sum(ev_i == d) + np.sum(ev_j == d) for d in line.disks])
    cmap = _cmap()
    colours = cmap(0.25 + 0.75 * counts / max(counts.max(), 1))
    _disks(az, line.x, line.y, box, facecolors=colours, edgecolors="0.1", linewidth=0.8, zorder=2, periodic=False)
    pos = {int(d): (line.x[k], line.y[k]) for k, d in enumerate(line.disks)}
    segs = [(pos[int(a)], pos[int(b)]) for a, b in zip(ev_i, ev_j) if int(a) in pos and int(b) in pos]
    az.add_collection(LineCollection(segs, colors="k", linewidths=0.8, zorder=3))
    if line.chain.size >= 2:
        chain = np.array([pos[int(d)] for d in line.chain])
        az.plot(chain[:, 0], chain[:, 1], "-", color="tab:blue", lw=2.2, alpha=0.8, zorder=4,
                label=f"collapse line ({line.chain.size} disks)")
        az.legend(loc="upper right", fontsize=8)
    az.set_xlim(cx - half, cx + half)
    az.set_ylim(cy - half, cy + half)
    az.set_aspect("equal")
    az.set_xlabel("x / R")
    az.set_ylabel("y / R")
    where = (f"the {line.disks.size} disks of the last {line.collisions} collisions" if not capped else
             f"{2 * half:.0f} R around the last collision (the last {line.collisions} are spread wider)")
    az.set_title(f"zoom: {where} (darker: more of them)\nblack: colliding pairs; line straightness "
                 f"{line.straightness:.2f}, mean bend {line.mean_bend_deg:.0f} deg", fontsize=8.5)
    return fig


def _density_map(fig, ax, state) -> None:
    """The overview as the local area fraction: disk centres counted in DENSITY_BINS^2 square bins of the box,
    times pi R^2 / bin area (so a uniform gas shows nu everywhere; clusters stand out)."""
    box = state.box
    counts, _, _ = np.histogram2d(np.mod(state.x, box), np.mod(state.y, box), bins=DENSITY_BINS,
                                  range=[[0.0, box], [0.0, box]])
    fraction = counts.T * np.pi / (box / DENSITY_BINS) ** 2
    image = ax.imshow(fraction, origin="lower", extent=(0.0, box, 0.0, box), cmap="Greys", interpolation="nearest",
                      vmin=0.0, zorder=0)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.02, label="area fraction (disk centres per bin x pi R^2)")


def _rectangle(x, y, side):
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), side, side, fill=False, edgecolor="tab:blue", linewidth=1.0, zorder=3)


def _cmap():
    import matplotlib

    return matplotlib.colormaps["Reds"]


def energy_figure(energy: dict, reference: dict, *, title: str = ""):
    """Translational and rotational temperature against time (log-log), with the homogeneous-cooling reference.

    ``energy``: columns time, t_tr, t_rot (and collisions_per_particle); ``reference``: columns time, t_tr, t_rot
    from :func:`collapsecli.core.many_body.homogeneous_cooling` (Haff's law for smooth disks).
    """
    fig, (ax, bx) = new_figure(11.0, 4.4, ncols=2)
    t = np.asarray(energy["time"])
    good = t > 0
    ax.loglog(t[good], np.asarray(energy["t_tr"])[good], "-", color="tab:blue", label="T_tr (simulation)")
    ax.loglog(reference["time"][good], reference["t_tr"][good], "--", color="tab:blue", lw=1,
              label="T_tr homogeneous cooling (Haff)")
    if np.any(np.asarray(energy["t_rot"]) > 0):
        ax.loglog(t[good], np.asarray(energy["t_rot"])[good], "-", color="tab:orange", label="T_rot (simulation)")
        ax.loglog(reference["time"][good], reference["t_rot"][good], "--", color="tab:orange", lw=1,
                  label="T_rot homogeneous cooling")
    ax.set_xlabel("time / (R / v0)")
    ax.set_ylabel("temperature / T0")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    cpp = np.asarray(energy["collisions_per_particle"])
    ratio = np.asarray(energy["t_tr"]) / np.maximum(reference["t_tr"], 1e-300)
    bx.semilogy(cpp, np.asarray(energy["t_tr"]), color="tab:blue", label="T_tr")
    if np.any(np.asarray(energy["t_rot"]) > 0):
        bx.semilogy(cpp, np.asarray(energy["t_rot"]), color="tab:orange", label="T_rot")
    bx2 = bx.twinx()
    bx2.plot(cpp, ratio, color="0.4", lw=0.8, label="T_tr / Haff")
    bx2.set_ylabel("T_tr / homogeneous cooling", color="0.4")
    bx.set_xlabel("collisions per disk")
    bx.set_ylabel("temperature / T0")
    bx.legend(fontsize=8, loc="upper right")
    return fig


def ensemble_figure(result, *, title: str = ""):
    """Fraction of runs that collapse within the cap against r, with 95% Wilson intervals: the verified fraction
    (or, without the verification, the criterion's) and, beside it, the criterion's, labelled as such."""
    fig, ax = new_figure(6.0, 4.2)
    verified = getattr(result, "outcome", "criterion") == "verified"
    # The Wilson bounds bracket the fraction; clip round-off anyway. r values without a decided run are left out.
    ok = np.isfinite(result.fraction)
    _fraction_bars(ax, result.r, result.fraction, result.ci_low, result.ci_high, "o-",
                   "verified collapses within the cap (extended precision; 95% Wilson)" if verified else
                   "confirmed collapses within the cap (float64 criterion; 95% Wilson)")
    if verified and result.criterion_fraction is not None:
        _fraction_bars(ax, result.r, result.criterion_fraction, result.criterion_ci_low, result.criterion_ci_high,
                       "s--", "criterion: a trigger confirmed in float64 (not verified)", alpha=0.6)
    if not ok.any():
        ax.text(0.5, 0.5, "no decided run", transform=ax.transAxes, ha="center", va="center")
    if ax.get_legend_handles_labels()[0]:  # nothing drawn (no decided run): no legend, and no warning on stderr
        ax.legend(fontsize=8)
    ax.set_xlabel("r")
    ax.set_ylabel("fraction of runs that collapse within the cap")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    return fig


def _fraction_bars(ax, r, fraction, low, high, fmt: str, label: str, alpha: float = 1.0) -> None:
    """Fractions with their (clipped) interval bars at the finite entries."""
    good = np.isfinite(np.asarray(fraction, dtype=float))
    if not good.any():
        return
    f = np.asarray(fraction, dtype=float)[good]
    err = np.vstack([np.maximum(f - np.asarray(low)[good], 0.0), np.maximum(np.asarray(high)[good] - f, 0.0)])
    ax.errorbar(np.asarray(r)[good], f, yerr=err, fmt=fmt, capsize=3, label=label, alpha=alpha)
