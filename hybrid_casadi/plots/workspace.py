"""The paper's workspace figure (Fig. 3, section IV) in the one view convention (views.py)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .. import closedform as cf
from .robot import new_figure, save
from .views import label_axes

_BAND = "#cde8cd"


def _wedge(ax, centre, radius, angle, heading, color, **kw):
    """Approach-angle range `angle` (rad) centred on the page direction `heading` (rad,
    counter-clockwise from the page's right), drawn as a wedge or a disk."""
    from matplotlib.patches import Circle, Wedge

    if angle >= 2 * math.pi - 1e-9:
        ax.add_patch(Circle(centre, radius, fc=color, ec="k", lw=0.6, alpha=0.55, **kw))
    elif angle > 1e-9:
        h, a = math.degrees(heading), math.degrees(angle) / 2
        ax.add_patch(Wedge(centre, radius, h - a, h + a, fc=color, ec="k", lw=0.6, alpha=0.55,
                           **kw))
    ax.plot(*centre, "k.", ms=3)


def plot_workspace(problem, path=None, *, axes: Sequence | None = None, dpi: float = 120):
    """The paper's workspace figure for `problem` (lengths in mm).

    (a) side view (z right, x up; the bending plane): the fixed-length tube's reachable
    tip curve for k in [0, k_max], sample tube shapes, the chain's reach from the
    k = pi/2 pose, and wedges of the side-view approach range alpha_M at sample radii
    (centred on +x, the outward radial direction); (b) front view (looking along +z:
    y right, x up): the radii d_c, r_d - d_c, r_d, r_d + n d, wedges of beta_M and the
    law-of-cosines triangle; (c) alpha_M and beta_M against r with the dexterous band
    d_c <= r <= r_d - d_c shaded. The closed form's field is free (section IV), so no
    magnet is drawn.

    Parameters
    ----------
    problem : Problem
    path : str or Path, optional
        Also write the figure there (PNG, PDF, SVG, ...).
    axes : sequence of three Axes, optional
        Draw (a), (b), (c) into these (a notebook's); a new figure otherwise.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Circle, Wedge

    w = cf.workspace_result(problem)
    rb = cf._robot(problem)
    mm = 1e3
    ln, r_d, nd, dc = rb.length * mm, w["r_d"] * mm, w["chain_length"] * mm, rb.d * mm
    kmax = w["k_max"]
    own = axes is None
    if own:
        fig = new_figure(path, figsize=(16, 6.0))
        gs = fig.add_gridspec(1, 3, width_ratios=[1.25, 1.0, 1.2])
        axes = [fig.add_subplot(gs[0, k]) for k in range(3)]
    fig = axes[0].figure
    samples = [0.5 * (r_d - dc), r_d - 0.5 * dc] + [r_d + f * nd for f in (0.25, 0.5, 0.8)]
    edges = [(dc, "d_c"), (r_d - dc, "r_d - d_c"), (r_d, "r_d"), (r_d + nd, "r_d + n d")]

    # ---- (a) side view, bending plane: page (z, x)
    ax = axes[0]
    band = r_d - dc > dc
    if band:
        ax.axhspan(dc, r_d - dc, color=_BAND, zorder=0, label="dexterous band")
    for k in np.linspace(0.0, kmax, 7):
        s = np.linspace(0.0, rb.length, 60)
        p = cf.arc_points(s, k / rb.length, 0.0) * mm
        ax.plot(p[:, 2], p[:, 0], color="0.6", lw=1.0)
    kk = np.linspace(0.0, kmax, 200)
    tips = cf.arc_points(rb.length, kk / rb.length, 0.0) * mm
    ax.plot(tips[:, 2], tips[:, 0], "k-", lw=2, label="tube tip (fixed length)")
    if kmax >= math.pi / 2:
        t90 = cf.arc_points(rb.length, (math.pi / 2) / rb.length, 0.0) * mm
        ax.add_patch(Circle((t90[2], t90[0]), nd, fill=False, ls="--", ec="tab:blue",
                            label="chain reach from k = pi/2"))
    for i, (x, name) in enumerate(edges):
        ax.axhline(x, color="0.4", lw=0.6, ls=":")
        ax.text((1.13 + 0.09 * (i % 2)) * ln, x, name, fontsize=7, ha="left", va="bottom")
    z0 = 0.1 * ln
    for i, x in enumerate(samples):
        a, _ = cf.workspace_angles(x / mm, r_d / mm, rb.n, rb.d)
        _wedge(ax, (z0 + (0.07 * ln if i % 2 else 0.0), x), 0.04 * ln, float(a), math.pi / 2,
               "tab:orange")
    ax.plot([], [], "s", color="tab:orange", alpha=0.6,
            label="alpha_M range at that r (sketch)")
    ax.set(xlim=(-0.05 * ln, 1.32 * ln), ylim=(-0.1 * ln, r_d + nd + 0.12 * ln))
    label_axes(ax, "side", title="(a) side view: alpha_M (x = radial, bending plane)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.13), ncol=2)

    # ---- (b) front view: page (y, x); a world angle t from +x about +z is at page angle
    # pi/2 - t (counter-clockwise from +y, the page's right)
    ax = axes[1]

    def page(x, y):
        return (y, x)

    if band:
        ax.add_patch(Wedge((0, 0), r_d - dc, 0, 360, width=r_d - 2 * dc, fc=_BAND, ec="none",
                           label="dexterous band"))
    for i, (x, name) in enumerate(edges):
        ax.add_patch(Circle((0, 0), x, fill=False, ec="0.4", lw=0.7, ls=":"))
        t = math.pi / 2 - (1.75 + 0.3 * i)
        ax.text(*page(x * math.cos(t), x * math.sin(t)), name, fontsize=7, ha="right",
                va="bottom")
    ax.add_patch(Circle((0, 0), r_d, fill=False, ec="k", lw=1.5, label="r_d"))
    for i, x in enumerate(samples):
        _, b = cf.workspace_angles(x / mm, r_d / mm, rb.n, rb.d)
        t = -0.35 - 0.3 * i  # spread the samples over azimuth: beta_M depends on r only
        _wedge(ax, page(x * math.cos(t), x * math.sin(t)), 0.06 * r_d, float(b),
               math.pi / 2 - t, "tab:purple")
    ax.plot([], [], "s", color="tab:purple", alpha=0.6, label="beta_M range at that r (about e_r)")
    if nd > 0:  # the law-of-cosines triangle at r = r_d + n d / 2, on the +x axis
        rg = r_d + 0.5 * nd
        _, b = cf.workspace_angles(rg / mm, r_d / mm, rb.n, rb.d)
        ang = math.pi - float(b) / 2
        tip = (rg + nd * math.cos(ang), nd * math.sin(ang))
        xs, ys = [0, tip[0], rg, 0], [0, tip[1], 0, 0]
        ax.plot(ys, xs, "-", color="tab:red", lw=1,
                label="r_d^2 = r^2 + (nd)^2 - 2 r nd cos(beta_M/2)")
        for sign in (-1, 1):
            tp = (rg + nd * math.cos(ang), sign * nd * math.sin(ang))
            ax.plot([tp[1], 0], [tp[0], rg], "-", color="tab:blue", lw=2.5)
    ax.plot(0, 0, "k+", ms=10)
    lim = 1.1 * (r_d + nd)
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim))
    label_axes(ax, "front", title="(b) front view: beta_M")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.13), ncol=2)

    # ---- (c) angles against r
    ax = axes[2]
    r = np.asarray(w["r"]) * mm
    if band:
        ax.axvspan(dc, r_d - dc, color=_BAND, label="dexterous band d_c <= r <= r_d - d_c")
    else:
        ax.text(0.5, 0.6, "no dexterous band: r_d - d_c <= d_c", transform=ax.transAxes,
                ha="center", color="tab:red")
    ax.plot(r, np.asarray(w["alpha_M"]) / math.pi, "-", color="tab:orange", lw=2, label="alpha_M")
    ax.plot(r, np.asarray(w["beta_M"]) / math.pi, "--", color="tab:purple", lw=2,
            label="beta_M (paper, chain at full length n d)")
    ax.plot(r, np.asarray(w["beta_M_telescoping"]) / math.pi, ":", color="tab:purple", lw=1.5,
            label="beta_M, telescoping chain (length <= n d)")
    for i, (x, name) in enumerate(edges):
        ax.axvline(x, color="0.4", lw=0.6, ls=":")
        ax.text(x, 2.08 if i % 2 else 1.55, name, rotation=90, fontsize=7, ha="right",
                va="bottom")
    ax.set(xlabel="r, distance of the tip from the tube axis [mm]",
           ylabel="approach-angle range [pi rad]",
           ylim=(-0.05, 2.45), xlim=(0, r[-1]))
    ax.set_title("(c) alpha_M, beta_M against r", fontsize=9)
    ax.set_yticks([0, 0.5, 1, 1.5, 2])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    if own:
        fig.suptitle(f"Dexterous workspace (closed form, section IV): {problem.name}\n"
                     f"l = {ln:.1f} mm, r_d = {r_d:.2f} mm, n d = {nd:.2f} mm "
                     f"(n = {rb.n}, d = {dc:.3f} mm), k_max = {kmax:.3f} rad "
                     f"(F_max = {rb.max_tension:g} N)", fontsize=10)
        fig.tight_layout()
    save(fig, path, dpi)
    return fig
