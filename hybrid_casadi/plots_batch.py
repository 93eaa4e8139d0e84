"""Figures of a batch run: one case's front/side views, and the summary grid of all cases.

Summary grid: one row per combination of every axis but the last (for the paper's 24
cases: load x chain length = 6 rows), one column pair per value of the last axis (the
4 field directions), each pair = side view (z right, x up) and front view (y right,
x up: looking along +z, the insertion axis, from behind the base).
The tube is the thick line, balls inside the tube are grey, extended balls orange; the
purple arrow is the magnet's dipole direction projected on the view plane. All side
panels share one scale, all front panels another (mm).
"""

from __future__ import annotations

import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from .formatting import format_value  # noqa: E402

LOAD_COLORS = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
# (horizontal, vertical) world components of each small-multiple view; x is up in both
_VIEW = {"side": (2, 0, "z [mm]", "x [mm]"), "front": (1, 0, "y [mm]", "x [mm]")}


def plot_case(result: dict, problem, path, title: str | None = None) -> None:
    """Two panels: the front and side views of one case (plots._draw_view)."""
    from .plots import _draw_view

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    _draw_view(axes[0], result, problem, "front")
    _draw_view(axes[1], result, problem, "side")
    tip = ", ".join(f"{1e3 * v:.1f}" for v in result["tip"])
    fig.suptitle(f"{title or problem.name}\n{result.get('model', '')} model "
                 f"({result.get('status', '')}); tip = [{tip}] mm", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_small(ax, rec: dict, view: str, color: str, ball_d: float, n_inside: int,
                magnet_dir) -> None:
    i, j, _, _ = _VIEW[view]
    cl = np.asarray(rec["centerline"])[:, 1:] * 1e3
    ax.plot(cl[:, i], cl[:, j], "-", color=color, lw=3.5, alpha=0.45, solid_capstyle="round")
    ax.plot(cl[:, i], cl[:, j], "-", color=color, lw=0.8)
    balls = np.asarray(rec.get("balls") or np.zeros((0, 3))) * 1e3
    r = 0.5 * ball_d * 1e3
    for k, b in enumerate(balls):
        inside = k < n_inside
        ax.add_patch(Circle((b[i], b[j]), r, fc="0.8" if inside else "#ff9f1c",
                            ec="0.5" if inside else "k", lw=0.4, zorder=3))
    if len(balls) > n_inside:  # the extended chain as a line too, so it reads at small size
        ext = balls[max(n_inside - 1, 0):]
        ax.plot(ext[:, i], ext[:, j], "-", color="#e07a00", lw=1.0, zorder=4)
    if magnet_dir is not None:
        d = np.asarray(magnet_dir, float)[[i, j]]
        base = np.array([0.17, 0.17])
        if np.linalg.norm(d) > 1e-9:
            ax.annotate("", xy=base + 0.13 * d, xytext=base, xycoords="axes fraction",
                        arrowprops={"arrowstyle": "-|>", "color": "purple", "lw": 1.2})
        else:
            ax.plot(*base, "o", color="purple", ms=4, mfc="none", transform=ax.transAxes)


def _label(v) -> str:
    return format_value(v)


def plot_summary(batch, records: dict, path, model: str = "") -> None:
    """Small multiples of every case: rows = all axes but the last, columns = last axis."""
    axes_items = list(batch.axes.items())
    last_key, last_vals = axes_items[-1]
    row_keys = [k for k, _ in axes_items[:-1]]
    row_combos = list(itertools.product(*(v for _, v in axes_items[:-1]))) or [()]
    n_rows, n_cols = len(row_combos), len(last_vals)
    by_inputs = {}
    for case in batch.cases:
        by_inputs[case.index] = case
    # common limits per view over all solved cases
    pts = [np.vstack([np.asarray(r["centerline"])[:, 1:], np.asarray(r.get("balls") or
                                                                      np.zeros((0, 3)))]) * 1e3
           for r in records.values() if r.get("status") == "solved" and "centerline" in r]
    allp = np.vstack(pts) if pts else np.zeros((1, 3))
    pad = 6.0
    lims = {}
    for view, (i, j, _, _) in _VIEW.items():
        lims[view] = ((allp[:, i].min() - pad, allp[:, i].max() + pad),
                      (allp[:, j].min() - pad, allp[:, j].max() + pad))
    w_side = np.ptp(lims["side"][0]) / max(np.ptp(lims["side"][1]), 1e-9)
    w_front = np.ptp(lims["front"][0]) / max(np.ptp(lims["front"][1]), 1e-9)
    cell_h = 1.9
    fig = plt.figure(figsize=(n_cols * cell_h * (w_side + w_front) + 1.5, n_rows * cell_h + 1.6))
    gs = fig.add_gridspec(n_rows, 2 * n_cols, width_ratios=[w_side, w_front] * n_cols,
                          wspace=0.08, hspace=0.12, left=0.07, right=0.995, top=0.9, bottom=0.05)
    first_key = row_keys[0] if row_keys else None
    first_vals = list(batch.axes[first_key]) if first_key else []
    for r, combo in enumerate(row_combos):
        color = LOAD_COLORS[first_vals.index(combo[0]) % len(LOAD_COLORS)] if combo else "C0"
        for c, value in enumerate(last_vals):
            index = r * n_cols + c
            case = by_inputs[index]
            rec = records.get(index) or {}
            doc = case.doc
            chain = doc.get("chain", {})
            n_inside = int(chain.get("total_balls", 0)) - int(chain.get("extended_balls", 0))
            ball_d = float(chain.get("ball_diameter", 0.0))
            mdir = (doc.get("magnet") or {}).get("direction")
            for v, view in enumerate(("side", "front")):
                ax = fig.add_subplot(gs[r, 2 * c + v])
                ax.set_xlim(*lims[view][0])
                ax.set_ylim(*lims[view][1])
                ax.set_aspect("equal")
                ax.tick_params(labelsize=5, length=2, pad=1)
                ax.grid(True, lw=0.3, alpha=0.5)
                if rec.get("status") == "solved" and "centerline" in rec:
                    _draw_small(ax, rec, view, color, ball_d, n_inside, mdir)
                else:
                    ax.text(0.5, 0.5, rec.get("status", "pending"), ha="center", va="center",
                            transform=ax.transAxes, color="crimson", fontsize=8)
                ax.text(0.98, 0.96, f"#{index}" if v == 0 else view, ha="right", va="top",
                        fontsize=6, transform=ax.transAxes, color="0.3")
                if r == 0:
                    ax.set_title(f"{last_key} = {_label(value)}\n{view} view" if v == 0
                                 else f"\n{view} view", fontsize=7)
                if r == n_rows - 1:
                    ax.set_xlabel(_VIEW[view][2], fontsize=6, labelpad=1)
                if c == 0 and v == 0:
                    lab = "\n".join(f"{k.split('.')[-1]} = {_label(x)}"
                                    for k, x in zip(row_keys, combo, strict=True))
                    ax.set_ylabel(f"{lab}\nx [mm] (up)", fontsize=6.5, labelpad=1)
                if not (c == 0 and v == 0):
                    ax.set_yticklabels([])
                if r != n_rows - 1:
                    ax.set_xticklabels([])
    n_ok = sum(1 for x in records.values() if x.get("status") == "solved")
    fig.suptitle(f"{batch.path.name}: {model} model, {n_ok} of {len(batch.cases)} cases solved. "
                 "Tube: thick line (colour = first axis); grey: balls inside the tube; orange: "
                 "extended chain; purple arrow: magnet dipole direction (projected)",
                 fontsize=8.5)
    fig.savefig(path, dpi=110)
    plt.close(fig)
