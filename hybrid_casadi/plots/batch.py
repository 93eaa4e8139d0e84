"""Figures of a batch run: one case's front/side views, and the summary grid of all cases.

Summary grid: one row per combination of every axis but the last (for the paper's 24
cases: load x chain length = 6 rows), one column pair per value of the last axis (the
4 field directions), each pair = side view (z right, x up) and front view (looking along
+z: y right, x up), the convention of views.py. All side panels share one scale, all
front panels another (mm). Row labels carry the axis values with their units; the legend
explains the marks. Does not import hybrid_casadi.batch (nor matplotlib at import).
"""

from __future__ import annotations

import itertools

import numpy as np

from ..formatting import format_value
from .robot import MM, _data, new_figure, save
from .views import (
    MAGNET_COLOR,
    cylinder_outline,
    draw_magnet,
    get_view,
    magnet_fits,
    vector_name,
)

LOAD_COLORS = ("#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
INSIDE, EXTENDED = "0.8", "#ff9f1c"
# units of the last component of an axis path (SI, as in the problem file)
UNITS = {"tension": "N", "base_rotation": "rad", "length": "m", "offset": "m", "angle": "rad",
         "position": "m", "diameter": "m", "ball_diameter": "m", "outer_diameter": "m",
         "inner_diameter": "m", "remanence": "T", "youngs_modulus": "Pa", "shear_modulus": "Pa",
         "density": "kg/m^3", "ball_mass": "kg", "gravity": "m/s^2", "force": "N",
         "moment": "N m", "s": "m", "base_position": "m"}
NAMES = {"extended_balls": "extended balls", "total_balls": "balls", "direction": "dipole",
         "base_rotation": "base rotation"}


def axis_label(key: str, value) -> str:
    """``("tube.tendons.0.tension", 3.924)`` -> ``"tension = 3.924 N"``; a unit vector as
    ``"magnet dipole +y"``; counts without a unit."""
    last = key.split(".")[-1]
    if last == "direction" and isinstance(value, list | tuple) and len(value) == 3:
        owner = key.split(".")[-2] if "." in key else ""
        return f"{owner + ' ' if owner else ''}dipole {vector_name(value)}"
    unit = UNITS.get(last, "")
    text = format_value(value)
    return f"{NAMES.get(last, last.replace('_', ' '))} = {text}{' ' + unit if unit else ''}"


def plot_case(result, problem, path=None, title: str | None = None, *, axes=None,
              dpi: float = 110):
    """Two panels: the front and side views of one case (`robot.plot_robot` without 3-D).

    Returns the matplotlib Figure; writes it to `path` when given. `axes`: two Axes to draw
    into instead of a new figure.
    """
    from .robot import plot_robot

    r = _data(result)
    own = axes is None
    if own:
        fig = new_figure(path, figsize=(11, 4.6))
        axes = [fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)]
    fig = plot_robot(r, problem, None, axes=axes)
    if r.get("uncertainty"):  # --uncertainty: the 1-sigma ellipses in the front and side views
        factor = max(sigma_factor([r], max(np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()))) for ax in axes[:2])
        for ax, view in zip(axes[:2], ("front", "side"), strict=True):
            draw_sigma_ellipses(ax, r, view, factor)
        axes[1].legend(handles=_sigma_handles(factor), loc="best", fontsize=7, framealpha=0.8)
    if own:
        tip = ", ".join(f"{MM * v:.1f}" for v in r["tip"])
        fig.suptitle(f"{title or problem.name}\n{r.get('model', '')} model "
                     f"({r.get('status', '')}); tip = [{tip}] mm", fontsize=9)
        fig.tight_layout()
    save(fig, path, dpi)
    return fig


class _Magnet:
    def __init__(self, doc: dict) -> None:
        self.position = doc["position"]
        self.direction = doc["direction"]
        self.diameter = float(doc["diameter"])
        self.length = float(doc["length"])


def _draw_small(ax, rec: dict, view: str, color: str, ball_d: float, n_inside: int) -> None:
    from matplotlib.patches import Circle

    v = get_view(view)
    cl = v.project(np.asarray(rec["centerline"])[:, 1:] * MM)
    ax.plot(cl[:, 0], cl[:, 1], "-", color=color, lw=3.5, alpha=0.45, solid_capstyle="round")
    ax.plot(cl[:, 0], cl[:, 1], "-", color=color, lw=0.8)
    balls = v.project(np.asarray(rec.get("balls") or np.zeros((0, 3))) * MM)
    r = 0.5 * ball_d * MM
    for k, b in enumerate(balls):
        inside = k < n_inside
        ax.add_patch(Circle(b, r, fc=INSIDE if inside else EXTENDED,
                            ec="0.5" if inside else "k", lw=0.4, zorder=3))
    if len(balls) > n_inside:  # the extended chain as a line too, so it reads at small size
        ext = balls[max(n_inside - 1, 0):]
        ax.plot(ext[:, 0], ext[:, 1], "-", color="#e07a00", lw=1.0, zorder=4)


SIGMA_COLORS = {"tip": "k", "tube_tip_proxy": "#e6007e"}
SIGMA_LABELS = {"tip": "tip", "tube_tip_proxy": "tube-tip proxy"}
_NICE = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)


def covariance_ellipse(cov2, center, factor: float = 1.0, **kw):
    """The 1-sigma ellipse of a 2x2 covariance block (m^2) at ``center`` (mm), its axes
    multiplied by ``factor``, as a matplotlib `Ellipse` (mm).

    The semi-axes are the square roots of the eigenvalues of the block (the projection of the
    3-D 1-sigma ellipsoid of J Sigma J^T onto the view's plane, `hybrid_casadi.uncertainty`;
    the marginal covariance of the two page coordinates), the orientation that of the
    eigenvector of the larger one.
    """
    from matplotlib.patches import Ellipse

    w, v = np.linalg.eigh(np.asarray(cov2, float))
    w = np.sqrt(np.maximum(w, 0.0)) * MM * factor
    angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))  # the major axis (largest eigenvalue)
    return Ellipse(tuple(np.asarray(center, float)), width=2 * w[1], height=2 * w[0], angle=angle, **kw)


def _sigma_parts(rec: dict):
    """(key, 3x3 covariance m^2, centre m) of the tip and tube-tip proxy of a record."""
    unc = rec.get("uncertainty") or {}
    centres = {"tip": rec.get("tip"), "tube_tip_proxy": rec.get("tube_tip_proxy")}
    for key in ("tip", "tube_tip_proxy"):
        part = unc.get(key)
        if part and centres[key] is not None:
            yield key, np.asarray(part["covariance"], float), np.asarray(centres[key], float)


def sigma_factor(records, span_mm: float, typical: float = 0.03, largest: float = 0.15) -> int:
    """The scale-up of the 1-sigma ellipses (stated in the legend), from 1, 2, 5, 10, ...: the
    smallest that makes the median over the records of the largest semi-axis at least
    ``typical`` of the panel's span (mm), but not so large that the largest semi-axis of all
    exceeds ``largest`` of it; 1 when the ellipses are already that large."""
    big = [float(np.sqrt(max(np.linalg.eigvalsh(c).max(), 0.0))) * MM
           for rec in records for _, c, _ in _sigma_parts(rec)]
    big = [b for b in big if b > 0.0]
    if not big:
        return 1
    need = next((f for f in _NICE if f * np.median(big) >= typical * span_mm), _NICE[-1])
    cap = max((f for f in _NICE if f * max(big) <= largest * span_mm), default=1)
    return int(min(need, cap))


def draw_sigma_ellipses(ax, rec: dict, view: str, factor: float = 1.0) -> list:
    """Draw a record's 1-sigma ellipses (tip, tube-tip proxy; `covariance_ellipse`) in one view."""
    v = get_view(view)
    out = []
    for key, cov, centre in _sigma_parts(rec):
        idx = [v.h, v.v]
        e = covariance_ellipse(cov[np.ix_(idx, idx)], v.project(centre * MM), factor, fc="none",
                               ec=SIGMA_COLORS[key], lw=0.9, zorder=6, gid=f"sigma_{key}")
        ax.add_patch(e)
        out.append(e)
    return out


def _sigma_handles(factor: float) -> list:
    from matplotlib.lines import Line2D

    scale = "" if factor == 1 else f", axes x{factor:g}"
    return [Line2D([], [], ls="", marker="o", mfc="none", mec=SIGMA_COLORS[k], ms=7,
                   label=f"{SIGMA_LABELS[k]} 1-sigma, linear propagation{scale}") for k in SIGMA_COLORS]


def _legend(fig, first_key, first_vals, sigma: float | None = None) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    h = [Line2D([], [], color=LOAD_COLORS[k % len(LOAD_COLORS)], lw=3.5, alpha=0.7,
                label=f"tube, {axis_label(first_key, x)}") for k, x in enumerate(first_vals)]
    h += [Line2D([], [], ls="", marker="o", mfc=INSIDE, mec="0.5", ms=6,
                 label="ball inside the tube"),
          Line2D([], [], ls="", marker="o", mfc=EXTENDED, mec="k", ms=6, label="extended ball"),
          Patch(fc="none", ec=MAGNET_COLOR, label="external magnet (cylinder outline, at its "
                "position); arrow / \u2299 \u2297 = its dipole"),
          Line2D([], [], color=MAGNET_COLOR, marker=">", ms=6, lw=1.5,
                 label="magnet off the panel: direction and distance from the tip")]
    if sigma is not None:  # --uncertainty: the 1-sigma ellipses
        h += _sigma_handles(sigma)
    fig.legend(handles=h, loc="upper center", ncol=min(len(h), 5), fontsize=8,
               bbox_to_anchor=(0.5, 0.985 - 0.0), frameon=False)


def plot_summary(batch, records: dict, path=None, model: str = "", *, fig=None,
                 dpi: float = 100):
    """Small multiples of every case: rows = all axes but the last, columns = last axis.

    Parameters
    ----------
    batch : hybrid_casadi.batch.Batch
        The batch (its axes, cases and case documents).
    records : dict
        Case index -> the case's `forward` object (a failed case shows its status).
    path : str or Path, optional
        Also write the figure there.
    model : str
        Named in the title.
    fig : matplotlib Figure or SubFigure, optional
        Draw into it instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure (or the given `fig`)
    """
    from matplotlib.ticker import MaxNLocator

    axes_items = list(batch.axes.items())
    last_key, last_vals = axes_items[-1]
    row_keys = [k for k, _ in axes_items[:-1]]
    row_combos = list(itertools.product(*(v for _, v in axes_items[:-1]))) or [()]
    n_rows, n_cols = len(row_combos), len(last_vals)
    by_inputs = {case.index: case for case in batch.cases}
    # common limits per view over all solved cases (and the magnets where they fit)
    pts = [np.vstack([np.asarray(r["centerline"])[:, 1:], np.asarray(r.get("balls") or
                                                                      np.zeros((0, 3)))]) * MM
           for r in records.values() if r.get("status") == "solved" and "centerline" in r]
    allp = np.vstack(pts) if pts else np.zeros((1, 3))
    pad = 6.0
    lims, boxes = {}, {}
    magnets = [(case.doc.get("magnet") or None) for case in batch.cases]
    for name in ("side", "front"):
        v = get_view(name)
        p = v.project(allp)
        box = np.vstack([p.min(0), p.max(0)])
        boxes[name] = box
        lo, hi = box[0] - pad, box[1] + pad
        for m in magnets:
            if m is None or not batch.cases[0].doc.get("chain"):
                continue
            mg = _Magnet(m)
            out = cylinder_outline(np.asarray(mg.position) * MM, mg.direction, mg.diameter * MM,
                                   mg.length * MM, v)
            if magnet_fits(out, box):
                lo, hi = np.minimum(lo, out.min(0) - pad), np.maximum(hi, out.max(0) + pad)
        lims[name] = ((lo[0], hi[0]), (lo[1], hi[1]))
    # x is up in both views: one vertical range, so a row reads across
    up = (min(lims["side"][1][0], lims["front"][1][0]), max(lims["side"][1][1], lims["front"][1][1]))
    lims = {k: (h, up) for k, (h, _) in lims.items()}
    w_side = np.ptp(lims["side"][0]) / max(np.ptp(lims["side"][1]), 1e-9)
    w_front = np.ptp(lims["front"][0]) / max(np.ptp(lims["front"][1]), 1e-9)
    cell_h = 2.1
    # --uncertainty: one scale-up of the 1-sigma ellipses for every panel
    sigma = None
    if any(r.get("uncertainty") for r in records.values()):
        span = max(max(np.ptp(lims[k][0]), np.ptp(lims[k][1])) for k in lims)
        sigma = sigma_factor([r for r in records.values() if r.get("status") == "solved"], span)
    own = fig is None
    if own:
        fig = new_figure(path, figsize=(n_cols * cell_h * (w_side + w_front) + 1.8,
                                        n_rows * cell_h + 2.2))
    top = 1.0 - 1.1 / (n_rows * cell_h + 2.2)
    gs = fig.add_gridspec(n_rows, 2 * n_cols, width_ratios=[w_side, w_front] * n_cols,
                          wspace=0.06, hspace=0.1, left=0.085, right=0.995, top=top,
                          bottom=0.5 / (n_rows * cell_h + 2.2))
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
            mdoc = doc.get("magnet") if chain else None
            for v, view in enumerate(("side", "front")):
                ax = fig.add_subplot(gs[r, 2 * c + v])
                ax.set_xlim(*lims[view][0])
                ax.set_ylim(*lims[view][1])
                ax.set_aspect("equal")
                ax.xaxis.set_major_locator(MaxNLocator(4, integer=True))
                ax.yaxis.set_major_locator(MaxNLocator(4, integer=True))
                ax.tick_params(labelsize=7, length=2.5, pad=1.5)
                ax.grid(True, lw=0.3, alpha=0.5)
                solved = rec.get("status") == "solved" and "centerline" in rec
                if solved:
                    _draw_small(ax, rec, view, color, ball_d, n_inside)
                    if sigma is not None:
                        draw_sigma_ellipses(ax, rec, view, sigma)
                else:
                    ax.text(0.5, 0.5, rec.get("status", "pending"), ha="center", va="center",
                            transform=ax.transAxes, color="crimson", fontsize=8)
                if mdoc is not None:
                    draw_magnet(ax, _Magnet(mdoc), view, boxes[view],
                                tip=rec.get("tip") if solved else None, fontsize=6.5,
                                detail=False, box_points=allp / MM)
                ax.text(0.98, 0.97, f"#{index}" if v == 0 else "", ha="right", va="top",
                        fontsize=7, transform=ax.transAxes, color="0.3")
                if r == 0:
                    head = axis_label(last_key, value) if v == 0 else ""
                    sub = ("side view" if view == "side" else "front view") + \
                        f" (along {get_view(view).along})"
                    ax.set_title(f"{head}\n{sub}", fontsize=8, loc="center")
                if r == n_rows - 1:
                    ax.set_xlabel(f"{'zy'[v]} [mm] \u2192", fontsize=7.5, labelpad=1)
                if c == 0 and v == 0:
                    lab = "\n".join(axis_label(k, x) for k, x in zip(row_keys, combo, strict=True))
                    ax.set_ylabel(f"{lab}\nx [mm] (up)", fontsize=8, labelpad=2)
                if not (c == 0 and v == 0):
                    ax.set_yticklabels([])
                if r != n_rows - 1:
                    ax.set_xticklabels([])
    # the title and the legend, also in a given figure
    n_ok = sum(1 for x in records.values() if x.get("status") == "solved")
    fig.suptitle(f"{batch.path.name}: {model} model, {n_ok} of {len(batch.cases)} cases "
                 "solved (side: z right, x up, +y towards the viewer; front: looking along "
                 "+z, y right, x up)", fontsize=10, y=0.997)
    if first_key:
        _legend(fig, first_key, first_vals, sigma)
    save(fig, path, dpi)
    return fig
