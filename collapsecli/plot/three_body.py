"""Figure of ``collapse three-body``: the paper's Fig. 2, the collapse sequence on a log scale against collision i.

Draws a :class:`collapsecli.core.three_body.ThreeBodyResult` (or its 3D twin
:class:`collapsecli.core.three_body3d.ThreeBodyResult3D`, which adds |W_c|); the theory lines come from
:meth:`collapsecli.core.three_body.TailFit.theory_lines`. No physics is computed here.
"""

from __future__ import annotations

import math

import numpy as np

from collapsecli.plot import new_figure

#: Marker, colour and label of each quantity (the paper's symbols: filled and open circles, crosses, triangles).
STYLE = {
    "|V^c|": dict(marker="o", color="tab:blue", mfc="tab:blue", label=r"$|V_i^c|$"),
    "|u x n|": dict(marker="o", color="tab:orange", mfc="white", label=r"$|\vec u_i^c\times\vec n_i^c|$"),
    "t_i": dict(marker="x", color="tab:green", mfc="tab:green", label=r"$t_i$ (time since the previous collision)"),
    "d_i": dict(marker="<", color="tab:red", mfc="tab:red", label=r"$d_i$ (spectator gap)"),
    # 3D (three spheres): the out-of-plane contact velocity, against the out-of-plane block's modulus
    "|W_c|": dict(marker="s", color="tab:purple", mfc="white", label=r"$|W_i^c|$ (out-of-plane, 3D)"),
}
THEORY_SYMBOL = {"|V^c|": r"\lambda", "|u x n|": r"\lambda", "t_i": r"r/\lambda^2", "d_i": r"r/\lambda",
                 "|W_c|": r"|\lambda_\perp|"}


def fig2_figure(result, *, title: str | None = None):
    """Fig. 2: |V^c|, |u x n|, t_i and d_i against i (log scale), with the theory slopes through the tail.

    Also marked: the separation threshold (dotted, for d_i) and the fitted collisions (shaded).
    """
    data = result.fig2_series()  # named quantities of the result, not kernel record columns
    fig, ax = new_figure(7.2, 5.2)
    n = len(data["t_i"])
    index = np.arange(n)
    markersize = 5 if n <= 80 else 3
    for name, values in data.items():
        good = np.isfinite(values) & (values > 0)
        style = dict(STYLE[name])
        ax.semilogy(index[good], values[good], ls="none", ms=markersize, mew=1.1, **style)
    fit = result.fit
    if fit is not None:
        ax.axvspan(fit.first - 0.5, fit.last + 0.5, color="0.93", zorder=0, label="fitted tail")
        for name, (ratio, amplitude) in fit.theory_lines(result.sequence).items():
            measured = {q: m for q, m, _ in fit.rows()}[name]
            ax.semilogy(index, amplitude * ratio ** index, "-", color=STYLE[name]["color"], lw=0.9,
                        label=f"theory ${THEORY_SYMBOL[name]}$ = {ratio:.4f} (fit {measured:.4f})")
    threshold = result.settings.gap_threshold
    if threshold > 0 and n:
        ax.axhline(threshold, color="tab:red", ls=":", lw=0.9, label=f"separation threshold {threshold:.0e}")
    positive = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in data.values()]) if n else np.array([1.0])
    if positive.size:
        low, high = positive.min(), positive.max()
        ax.set_ylim(10 ** (math.floor(math.log10(low)) - 0.5), 10 ** (math.ceil(math.log10(high)) + 0.5))
    ax.set_xlim(-0.5, max(n - 0.5, 0.5))
    ax.set_xlabel("collision number $i$")
    ax.set_ylabel("magnitude (units: R = m = 1)")
    p = result.params
    theta = f", final $\\theta$ = {result.theta_deg:.2f}$^\\circ$" if math.isfinite(result.theta_deg) else ""
    ax.set_title(title or (f"three-body collapse: r = {p.r:g}, $\\eta$ = {p.eta:g}, I = {p.I:g}{theta}\n"
                           f"{result.status} after {result.n_collisions} collisions, {result.arithmetic}"),
                 fontsize=10)
    ax.grid(True, which="major", color="0.85", lw=0.5)
    ax.legend(fontsize=7.5, loc="lower left", frameon=True, framealpha=0.9)
    return fig
