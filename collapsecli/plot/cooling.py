"""Figures of a cooling many-body run past collapse (``--tc``, ``--snapshots``): the cooling curves on log axes with
the Haff and kinetic-theory lines, the ratio R = T_rot / T_tr against collisions per disk, snapshots coloured by
spin, and the structure factor at several times. Drawing only; every number comes from
:mod:`collapsecli.core.many_body` (``ManyBodyResult.cooling_curves``, the :class:`~collapsecli.core.many_body.
structure.Snapshot` objects).
"""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.collections import EllipseCollection

from collapsecli.plot import new_figure

_TR, _ROT = "tab:blue", "tab:orange"


def cooling_log_figure(curves: dict, *, title: str = ""):
    """T_tr and T_rot against time (log-log) with the kinetic theory and Haff's law; and against collisions per
    disk (semi-log) with the theory in collisions."""
    fig, (ax, bx) = new_figure(11.0, 4.4, ncols=2)
    t = curves["time"] - curves["time"][0] if curves["time"].size else curves["time"]
    good = t > 0
    ax.loglog(t[good], curves["t_tr"][good], "-", color=_TR, label="T_tr (simulation)")
    ax.loglog(t[good], curves["theory_t_tr"][good], ":", color=_TR, lw=1.2, label="T_tr kinetic theory")
    ax.loglog(t[good], curves["haff_t_tr"][good], "--", color="0.3", lw=1, label="Haff's law (t^-2)")
    if curves["rotating"]:
        ax.loglog(t[good], curves["t_rot"][good], "-", color=_ROT, label="T_rot (simulation)")
        ax.loglog(t[good], curves["theory_t_rot"][good], ":", color=_ROT, lw=1.2, label="T_rot kinetic theory")
    ax.set_xlabel("time / (R / v0)")
    ax.set_ylabel("temperature / T0")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    c = curves["cpp"]
    bx.semilogy(c, curves["t_tr"], "-", color=_TR, label="T_tr")
    bx.semilogy(c, curves["theory_cpp_t_tr"], ":", color=_TR, lw=1.2, label="T_tr kinetic theory")
    if curves["rotating"]:
        bx.semilogy(c, curves["t_rot"], "-", color=_ROT, label="T_rot")
        bx.semilogy(c, curves["theory_cpp_t_rot"], ":", color=_ROT, lw=1.2, label="T_rot kinetic theory")
    data = np.concatenate([curves["t_tr"], curves["t_rot"] if curves["rotating"] else curves["t_tr"]])
    data = data[data > 0]
    if data.size:  # the theory in collisions falls by many decades once the gas clusters: keep the data in view
        bx.set_ylim(data.min() / 30.0, data.max() * 3.0)
    bx.set_xlabel("collisions per disk")
    bx.set_ylabel("temperature / T0")
    bx.legend(fontsize=8)
    return fig


def ratio_figure(curves: dict, *, title: str = ""):
    """R = T_rot / T_tr against collisions per disk, the kinetic theory's R(tau) and its limit R*; the TC share of
    collisions on a second axis (with --tc)."""
    fig, ax = new_figure(7.0, 4.4)
    c = curves["cpp"]
    ax.plot(c, curves["ratio"], "-", color="tab:green", label="R = T_rot / T_tr (simulation)")
    ax.plot(c, curves["theory_ratio"], ":", color="k", lw=1.2, label="kinetic theory R(tau)")
    if np.isfinite(curves["r_star"]):
        ax.axhline(curves["r_star"], color="0.5", lw=0.8, ls="--", label=f"R* = {curves['r_star']:.3g}")
    ax.set_xscale("symlog", linthresh=10.0)
    ax.set_xlabel("collisions per disk tau")
    ax.set_ylabel("T_rot / T_tr")
    ax.set_title(title, fontsize=10)
    if curves["tc_share"] is not None and np.any(curves["tc_share"] > 0):
        bx = ax.twinx()
        bx.semilogy(c, np.where(curves["tc_share"] > 0, curves["tc_share"], np.nan), ".", ms=2, color="tab:red",
                    label="TC-elastic share")
        bx.set_ylabel("share of TC-elastic collisions", color="tab:red")
        bx.legend(fontsize=8, loc="lower right")
    ax.legend(fontsize=8, loc="upper left")
    return fig


def snapshots_figure(snapshots, *, title: str = "", panels: int = 4):
    """The configuration at up to ``panels`` snapshots (evenly picked), disks coloured by spin omega / omega_rms."""
    picks = list(snapshots)
    if len(picks) > panels:
        picks = [picks[int(round(k))] for k in np.linspace(0, len(picks) - 1, panels)]
    fig, axes = new_figure(4.2 * len(picks), 4.6, ncols=len(picks), squeeze=False)
    for ax, snap in zip(axes[0], picks):
        s = snap.state
        w = np.asarray(s.omega, dtype=float)
        scale = float(np.sqrt(np.mean(w * w))) or 1.0
        coll = EllipseCollection(np.full(s.n, 2.0), np.full(s.n, 2.0), np.zeros(s.n), units="xy",
                                 offsets=np.column_stack([s.x, s.y]), offset_transform=ax.transData,
                                 cmap="coolwarm", linewidths=0)
        coll.set_array(w / scale)
        coll.set_clim(-2.5, 2.5)
        ax.add_collection(coll)
        ax.set_xlim(0, s.box)
        ax.set_ylim(0, s.box)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"tau = {snap.collisions_per_particle:.4g}, largest cluster {snap.largest_cluster_share:.2%}",
                     fontsize=9)
    fig.colorbar(coll, ax=axes[0].tolist(), shrink=0.8, label="spin / rms spin")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def structure_factor_figure(snapshots, *, title: str = ""):
    """S(k) of each snapshot (log-log), the ideal gas S = 1 for reference."""
    fig, ax = new_figure(6.4, 4.4)
    colours = iter(np.linspace(0.1, 0.9, max(len(snapshots), 1)))
    cmap = matplotlib.colormaps["viridis"]
    for snap in snapshots:
        ax.loglog(snap.k, snap.s_k, "-", lw=1, color=cmap(next(colours)),
                  label=f"tau = {snap.collisions_per_particle:.4g}")
    ax.axhline(1.0, color="0.5", lw=0.8, ls="--", label="ideal gas")
    ax.set_xlabel("k R")
    ax.set_ylabel("S(k)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return fig
