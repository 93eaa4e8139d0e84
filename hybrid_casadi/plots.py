"""Figures (matplotlib, Agg backend): the workspace figure of the paper (Fig. 3)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Wedge  # noqa: E402

from . import closedform as cf  # noqa: E402

_BAND = "#cde8cd"


def _wedge(ax, centre, radius, angle, heading, color, **kw):
    """Approach-angle range `angle` (rad) centred on `heading` (rad), drawn as a wedge or disk."""
    if angle >= 2 * math.pi - 1e-9:
        ax.add_patch(Circle(centre, radius, fc=color, ec="k", lw=0.6, alpha=0.55, **kw))
    elif angle > 1e-9:
        h, a = math.degrees(heading), math.degrees(angle) / 2
        ax.add_patch(Wedge(centre, radius, h - a, h + a, fc=color, ec="k", lw=0.6, alpha=0.55,
                           **kw))
    ax.plot(*centre, "k.", ms=3)


def plot_workspace(problem, path) -> None:
    """The paper's workspace figure for `problem`, written to `path` (PNG, ...).

    (a) side view in the bending plane (x-z): the fixed-length tube's reachable tip curve
    for k in [0, k_max], sample tube shapes, the chain's reach from the k = pi/2 pose, and
    wedges of the side-view approach range alpha_M at sample radii (centred on +x, the
    outward radial direction); (b) front view (x-y): the radii d_c, r_d - d_c, r_d,
    r_d + n d, wedges of beta_M and the law-of-cosines triangle; (c) alpha_M and beta_M
    against r with the dexterous band d_c <= r <= r_d - d_c shaded. Lengths in mm.
    """
    w = cf.workspace_result(problem)
    rb = cf._robot(problem)
    mm = 1e3
    ln, r_d, nd, dc = rb.length * mm, w["r_d"] * mm, w["chain_length"] * mm, rb.d * mm
    kmax = w["k_max"]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.6),
                             gridspec_kw={"width_ratios": [1.0, 1.15, 1.3]})
    fig.suptitle(f"Dexterous workspace (closed form, section IV): {problem.name}\n"
                 f"l = {ln:.1f} mm, r_d = {r_d:.2f} mm, n d = {nd:.2f} mm "
                 f"(n = {rb.n}, d = {dc:.3f} mm), k_max = {kmax:.3f} rad "
                 f"(F_max = {rb.max_tension:g} N)", fontsize=10)
    samples = [0.5 * (r_d - dc), r_d - 0.5 * dc] + [r_d + f * nd for f in (0.25, 0.5, 0.8)]
    edges = [(dc, "d_c"), (r_d - dc, "r_d - d_c"), (r_d, "r_d"), (r_d + nd, "r_d + n d")]

    # ---- (a) side view, bending plane
    ax = axes[0]
    band = r_d - dc > dc
    if band:
        ax.axvspan(dc, r_d - dc, color=_BAND, zorder=0, label="dexterous band")
    for k in np.linspace(0.0, kmax, 7):
        s = np.linspace(0.0, rb.length, 60)
        p = cf.arc_points(s, k / rb.length, 0.0) * mm
        ax.plot(p[:, 0], p[:, 2], color="0.6", lw=1.0)
    kk = np.linspace(0.0, kmax, 200)
    tips = cf.arc_points(rb.length, kk / rb.length, 0.0) * mm
    ax.plot(tips[:, 0], tips[:, 2], "k-", lw=2, label="tube tip (fixed length)")
    if kmax >= math.pi / 2:
        t90 = cf.arc_points(rb.length, (math.pi / 2) / rb.length, 0.0) * mm
        ax.add_patch(Circle((t90[0], t90[2]), nd, fill=False, ls="--", ec="tab:blue",
                            label="chain reach from k = pi/2"))
    for i, (x, name) in enumerate(edges):
        ax.axvline(x, color="0.4", lw=0.6, ls=":")
        ax.text(x, (0.93 + 0.1 * (i % 2)) * ln, name, rotation=90, fontsize=7, ha="right",
                va="bottom")
    z0 = 0.1 * ln
    for i, x in enumerate(samples):
        a, _ = cf.workspace_angles(x / mm, r_d / mm, rb.n, rb.d)
        _wedge(ax, (x, z0 + (0.07 * ln if i % 2 else 0.0)), 0.04 * ln, float(a), 0.0, "tab:orange")
    ax.plot([], [], "s", color="tab:orange", alpha=0.6,
            label="alpha_M range at that r (sketch)")
    ax.set(xlabel="x (radial, bending plane), mm", ylabel="z (axial), mm",
           title="(a) side view: alpha_M", xlim=(-0.1 * ln, r_d + nd + 0.12 * ln),
           ylim=(-0.05 * ln, 1.2 * ln))
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=2)

    # ---- (b) front view
    ax = axes[1]
    if band:
        ax.add_patch(Wedge((0, 0), r_d - dc, 0, 360, width=r_d - 2 * dc, fc=_BAND, ec="none",
                           label="dexterous band"))
    for i, (x, name) in enumerate(edges):
        ax.add_patch(Circle((0, 0), x, fill=False, ec="0.4", lw=0.7, ls=":"))
        t = 1.75 + 0.3 * i
        ax.text(x * math.cos(t), x * math.sin(t), name, fontsize=7, ha="right", va="bottom")
    ax.add_patch(Circle((0, 0), r_d, fill=False, ec="k", lw=1.5, label="r_d"))
    for i, x in enumerate(samples):
        _, b = cf.workspace_angles(x / mm, r_d / mm, rb.n, rb.d)
        t = -0.35 - 0.3 * i  # spread the samples over azimuth: beta_M depends on r only
        _wedge(ax, (x * math.cos(t), x * math.sin(t)), 0.06 * r_d, float(b), t, "tab:purple")
    ax.plot([], [], "s", color="tab:purple", alpha=0.6, label="beta_M range at that r (about e_r)")
    if nd > 0:  # the law-of-cosines triangle at r = r_d + n d / 2
        rg = r_d + 0.5 * nd
        _, b = cf.workspace_angles(rg / mm, r_d / mm, rb.n, rb.d)
        ang = math.pi - float(b) / 2
        tip = (rg + nd * math.cos(ang), nd * math.sin(ang))
        ax.plot([0, tip[0], rg, 0], [0, tip[1], 0, 0], "-", color="tab:red", lw=1,
                label="r_d^2 = r^2 + (nd)^2 - 2 r nd cos(beta_M/2)")
        for sign in (-1, 1):
            tp = (rg + nd * math.cos(ang), sign * nd * math.sin(ang))
            ax.plot([tp[0], rg], [tp[1], 0], "-", color="tab:blue", lw=2.5)
    ax.plot(0, 0, "k+", ms=10)
    lim = 1.1 * (r_d + nd)
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), xlabel="x, mm", ylabel="y, mm",
           title="(b) front view: beta_M")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=2)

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
    ax.set(xlabel="r (distance of the tip from the tube axis), mm", ylabel="angle range / pi",
           ylim=(-0.05, 2.45), xlim=(0, r[-1]), title="(c) alpha_M, beta_M against r")
    ax.set_yticks([0, 0.5, 1, 1.5, 2])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


# ---------------------------------------------------------------------- robot views
_VIEWS = {"front": (0, 1, "x [mm]", "y [mm]", "front view (x-y, along the insertion axis)"),
          "side": (2, 0, "z [mm]", "x [mm]", "side view (z-x)")}


def _draw_view(ax, result: dict, problem, view: str, label: str | None = None, color="C0",
               alpha: float = 1.0, magnet: bool = True) -> None:
    """One robot drawn in one camera plane: tube as a thick line, balls as circles with
    dipole arrows, and the external magnet's direction."""
    i, j, xl, yl, title = _VIEWS[view]
    cl = np.asarray(result["centerline"])[:, 1:] * 1e3
    ax.plot(cl[:, i], cl[:, j], "-", color=color, lw=4.0, alpha=0.35 * alpha, solid_capstyle="round")
    ax.plot(cl[:, i], cl[:, j], "-", color=color, lw=1.0, alpha=alpha, label=label)
    if result.get("balls"):
        balls = np.asarray(result["balls"]) * 1e3
        dip = np.asarray(result["dipoles"])
        r = problem.chain.ball_diameter * 1e3 / 2
        n_in = problem.chain.inside_balls
        for k, (b, m) in enumerate(zip(balls, dip, strict=True)):
            face = "0.85" if k < n_in else color
            ax.add_patch(Circle((b[i], b[j]), r, fc=face, ec="k", lw=0.5, alpha=0.8 * alpha))
            ax.arrow(b[i], b[j], 0.8 * r * m[i], 0.8 * r * m[j], width=0.08, head_width=0.5,
                     length_includes_head=True, color="crimson", alpha=alpha)
    if magnet and problem.magnet is not None and result.get("balls"):
        d = np.asarray(problem.magnet.direction)[[i, j]]
        base = np.array([0.12, 0.85])
        if np.linalg.norm(d) > 1e-9:
            ax.annotate("", xy=base + 0.09 * d, xytext=base - 0.0 * d, xycoords="axes fraction",
                        arrowprops={"arrowstyle": "-|>", "color": "purple", "lw": 1.5})
        else:
            ax.plot(*base, "o", color="purple", transform=ax.transAxes, ms=6, mfc="none")
        ax.text(base[0], base[1] - 0.1, "magnet dipole\n(projected)", fontsize=6, color="purple",
                transform=ax.transAxes, ha="center")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")


def plot_robot(result: dict, problem, path) -> None:
    """Front view, side view and 3-D view of a `forward` result (lengths in mm)."""
    fig = plt.figure(figsize=(13, 4.4))
    ax1 = fig.add_subplot(1, 3, 1)
    ax2 = fig.add_subplot(1, 3, 2)
    ax3 = fig.add_subplot(1, 3, 3, projection="3d")
    _draw_view(ax1, result, problem, "front")
    _draw_view(ax2, result, problem, "side")
    cl = np.asarray(result["centerline"])[:, 1:] * 1e3
    ax3.plot(cl[:, 2], cl[:, 1], cl[:, 0], "C0-", lw=3)
    if result.get("balls"):
        balls = np.asarray(result["balls"]) * 1e3
        dip = np.asarray(result["dipoles"])
        ax3.scatter(balls[:, 2], balls[:, 1], balls[:, 0], s=30, c="C1", edgecolors="k", depthshade=False)
        ax3.quiver(balls[:, 2], balls[:, 1], balls[:, 0], dip[:, 2], dip[:, 1], dip[:, 0],
                   length=2.5, color="crimson")
    if problem.magnet is not None and result.get("balls"):
        tip = np.asarray(result["tip"]) * 1e3
        md = np.asarray(problem.magnet.direction)
        ax3.quiver([tip[2]], [tip[1]], [tip[0]], [md[2]], [md[1]], [md[0]], length=15,
                   color="purple")
        ax3.text(tip[2], tip[1], tip[0] + 4, "magnet dipole dir.", color="purple", fontsize=6)
    ax3.set_xlabel("z [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("x [mm] (up)")
    ax3.set_title("3-D", fontsize=9)
    pts = np.vstack([cl, np.asarray(result.get("balls", cl)) * 1e3])
    mid, span = pts.mean(0), max(np.ptp(pts, 0).max(), 20.0) / 2 + 5
    ax3.set_xlim(mid[2] - span, mid[2] + span)
    ax3.set_ylim(mid[1] - span, mid[1] + span)
    ax3.set_zlim(mid[0] - span, mid[0] + span)
    status = result.get("status", "")
    fig.suptitle(f"{problem.name}: {result.get('model', '')} model ({status}); "
                 f"tip = [{', '.join(f'{1e3 * v:.1f}' for v in result['tip'])}] mm", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
