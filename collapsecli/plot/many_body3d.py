"""Figures of ``collapse many-body --dim 3``: Fig. 6 in 3D (a projection of the cube, the spheres of the last
collisions solid, and a zoom on the collapse line seen face-on in its best-fit plane) and the cooling figure (T_tr,
T_rot against the homogeneous theory; R against R*). Drawing only: the numbers come from
:mod:`collapsecli.core.many_body3d`.
"""

from __future__ import annotations

import numpy as np
from matplotlib.collections import EllipseCollection

from collapsecli.plot import new_figure

#: Above this many spheres the overview shows centres as points instead of outlined circles.
OUTLINE_MAX = 5_000
#: The zoom shows the spheres within this distance (units of R) of the chain, beyond its ends.
ZOOM_RADIUS = 6.0
#: ... and within this distance (units of R) of the chain's best-fit plane (a slab: the zoom stays readable).
ZOOM_SLAB = 3.0


def _circles(ax, xy, *, facecolors="none", edgecolors="0.4", linewidth=0.4, zorder=1):
    if len(xy) == 0:
        return
    ax.add_collection(EllipseCollection(np.full(len(xy), 2.0), np.full(len(xy), 2.0), np.zeros(len(xy)),
                                        units="xy", offsets=np.asarray(xy), offset_transform=ax.transData,
                                        facecolors=facecolors, edgecolors=edgecolors, linewidths=linewidth,
                                        zorder=zorder))


def configuration_figure3d(state, line, *, title: str = ""):
    """Left: the cube projected on (x, y), every sphere (outlined, or a point above OUTLINE_MAX), the last
    collisions' spheres solid red, the chain's in dark red. Right: a zoom on the chain - every sphere within
    ZOOM_RADIUS of it and ZOOM_SLAB of its plane, in the chain's principal axes (best-fit line horizontal,
    best-fit plane the page), circles of radius 1 to scale, the offset off the plane as colour; the chain solid
    red."""
    fig, (ax, zoom) = new_figure(11.0, 5.2, ncols=2)
    pos = state.pos
    if state.n <= OUTLINE_MAX:
        _circles(ax, pos[:, :2])
    else:
        ax.plot(pos[:, 0], pos[:, 1], ",", color="0.6")
    if line.spheres.size:
        wrapped = np.mod(line.pos, state.box)
        _circles(ax, wrapped[:, :2], facecolors="tab:red", edgecolors="tab:red", zorder=2)
        where = {int(s): k for k, s in enumerate(line.spheres)}
        chain = [where[int(s)] for s in line.chain]
        _circles(ax, wrapped[chain, :2], facecolors="darkred", edgecolors="darkred", zorder=3)
        basis = _principal_axes(line.pos[chain] if len(chain) >= 2 else line.pos)
        centre = line.pos[chain].mean(axis=0) if chain else line.pos.mean(axis=0)
        # the zoom: every sphere within ZOOM_RADIUS of the chain's centre (minimum image), in the chain's axes
        d = state.pos - centre
        d -= state.box * np.round(d / state.box)
        near = np.linalg.norm(d, axis=1) < ZOOM_RADIUS + _half_length(d, basis, chain, line, state)
        near &= np.abs(d @ basis[:, 2]) < ZOOM_SLAB  # a slab through the chain's plane
        local = d[near] @ basis
        import matplotlib

        cmap = matplotlib.colormaps["coolwarm"]
        span = max(float(np.abs(local[:, 2]).max()) if local.size else 1.0, 1.0)
        norm = matplotlib.colors.Normalize(-span, span)
        _circles(zoom, local[:, :2], facecolors=cmap(norm(local[:, 2]), alpha=0.35), edgecolors="0.3", zorder=2)
        if chain:
            cl = (line.pos[chain] - centre) @ basis
            _circles(zoom, cl[:, :2], facecolors="tab:red", edgecolors="darkred", zorder=3)
            zoom.plot(cl[:, 0], cl[:, 1], "-", color="k", lw=1.0, zorder=4)
        fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=zoom,
                     label="offset off the chain's best-fit plane (R)")
        if local.size:
            zoom.set_xlim(local[:, 0].min() - 1.5, local[:, 0].max() + 1.5)
            zoom.set_ylim(local[:, 1].min() - 1.5, local[:, 1].max() + 1.5)
    ax.set_xlim(0, state.box)
    ax.set_ylim(0, state.box)
    for a in (ax, zoom):
        a.set_aspect("equal")
    ax.set_xlabel("x (R)")
    ax.set_ylabel("y (R)")
    ax.set_title("cube projected on (x, y); last collisions solid", fontsize=9)
    zoom.set_xlabel("along the best-fit line (R)")
    zoom.set_ylabel("across, in the best-fit plane (R)")
    zoom.set_title(f"zoom on the chain of the last {line.collisions} collisions: straightness {line.straightness:.3f}, bend "
                   f"{line.mean_bend_deg:.1f} deg,\nrms off line {line.line_rms:.3f}, off plane "
                   f"{line.plane_rms:.3f} (diameters)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def _half_length(d, basis, chain, line, state) -> float:
    """Half the chain's extent along its line (0 without a chain)."""
    if len(chain) < 2:
        return 0.0
    along = (line.pos[chain] - line.pos[chain].mean(axis=0)) @ basis[:, 0]
    return float(np.abs(along).max())


def _principal_axes(pts: np.ndarray) -> np.ndarray:
    """Columns: the best-fit line's direction, the in-plane normal to it, the plane's normal (3 x 3)."""
    centred = pts - pts.mean(axis=0)
    if len(pts) < 2:
        return np.eye(3)
    _, evecs = np.linalg.eigh(centred.T @ centred)
    return evecs[:, ::-1]


def energy_figure3d(energy: dict, reference: dict, ratio_theory: float, *, title: str = ""):
    """Left: T_tr and T_rot against time (log-log) with the homogeneous theory. Right: R = T_rot/T_tr against
    collisions per sphere with the theory's R(t) and its fixed point R*."""
    fig, (ax, rx) = new_figure(11.0, 4.6, ncols=2)
    t = np.asarray(energy["time"], dtype=float)
    keep = t > 0
    ax.loglog(t[keep], energy["t_tr"][keep], "-", color="tab:blue", label="T_tr (run)")
    ax.loglog(t[keep], reference["t_tr"][keep], "--", color="tab:blue", lw=0.8, label="T_tr (theory)")
    if np.any(np.asarray(energy["t_rot"]) > 0):
        ax.loglog(t[keep], energy["t_rot"][keep], "-", color="tab:orange", label="T_rot (run)")
        ax.loglog(t[keep], reference["t_rot"][keep], "--", color="tab:orange", lw=0.8, label="T_rot (theory)")
    ax.set_xlabel("time (R / v0)")
    ax.set_ylabel("temperature per degree of freedom")
    ax.legend(fontsize=8)
    cpp = energy["collisions_per_particle"]
    rx.plot(cpp, energy["ratio"], "-", color="k", label="R = T_rot / T_tr (run)")
    with np.errstate(divide="ignore", invalid="ignore"):
        rx.plot(cpp, np.asarray(reference["t_rot"]) / np.asarray(reference["t_tr"]), "--", color="0.5",
                label="R (theory)")
    if ratio_theory == ratio_theory:
        rx.axhline(ratio_theory, color="tab:red", lw=0.8, label=f"R* = {ratio_theory:.4f}")
    rx.set_xlabel("collisions per sphere")
    rx.set_ylabel("R")
    rx.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
