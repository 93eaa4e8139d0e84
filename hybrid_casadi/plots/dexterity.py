"""The dexterity figure (paper section V-B, Fig. 6) in the one view convention (views.py).

One panel per plane of a ``dexterity.json`` document (`hybrid_casadi.dexterity_search`):

* **front**: the camera looks along +z (y to the right, x up). A front-plane direction
  a is v = (cos a, sin a, 0): a = 0 points up (+x), a = 90 deg to the right (+y).
* **side**: z to the right, x up (+y towards the viewer). A side-plane direction
  a is v = (sin a, 0, cos a): a = 0 points right (+z, along the insertion axis), 90 deg up.

Every met configuration is overlaid (tube centreline, the extended balls at their true size,
solid for `chain_up`, dashed for `chain_down`), coloured by its requested angle; the magnet
of each met pose is a square at its centre with its dipole (`views.direction_glyph`: an
arrow, or a circled dot / cross where it points through the page). Around the target (gold
star) each requested direction is an arrow pointing into the target (green: met, grey: not),
with the reached tip direction as a black tick. matplotlib is imported inside the function.
"""

from __future__ import annotations

import math

import numpy as np

from .views import MAGNET_COLOR, direction_glyph, get_view, label_axes

MM = 1e3


ZOOM = 30.0
"""mm: half width of the close-up around the target (the requested-direction arrows)."""
ARROW_FROM, ARROW_LENGTH = 28.0, 10.0
"""mm: a requested direction's arrow starts this far from the target, pointing into it (its
head outside the chains of up to about 4 balls)."""


def _panel(ax, doc: dict, plane: str, cmap, zoom: bool = False) -> None:
    """One plane: the overview (robots and magnet poses) or, with ``zoom``, the close-up
    around the target (chains, requested and reached directions)."""
    from matplotlib.patches import Circle

    v = get_view(plane)
    g = v.project(np.asarray(doc["target"], float) * MM)
    es = [e for e in doc["directions"] if e["plane"] == plane]
    met = [e for e in es if e["status"] == "solved"]
    radius = 0.5 * float(doc["problem"]["chain"]["ball_diameter"]) * MM
    pts = [g[None, :]]
    for e in met:
        c = cmap(e["angle"] / (2 * math.pi))
        ls = "--" if e["family"] == "chain_down" else "-"
        if e.get("centerline"):
            cl = v.project(np.asarray(e["centerline"], float)[:, 1:] * MM)
            ax.plot(cl[:, 0], cl[:, 1], ls, color=c, lw=1.1, alpha=0.8)
            pts.append(cl)
        if e.get("balls"):
            balls = v.project(np.asarray(e["balls"], float) * MM)[-int(e["extended_balls"]):]
            for b in balls:
                ax.add_patch(Circle(b, radius, fc=c, ec="k", lw=0.3, alpha=0.6, zorder=3))
            ax.plot(balls[:, 0], balls[:, 1], ls, color=c, lw=0.6, alpha=0.8)
        if zoom:
            continue
        mp = v.project(np.asarray(e["magnet"]["position"], float) * MM)
        ax.plot(mp[0], mp[1], "s", mfc=c, mec=MAGNET_COLOR, ms=5, mew=0.8, zorder=5)
        direction_glyph(ax, mp, e["magnet"]["direction"], v, 9.0, color=c, lw=0.9, zorder=5)
        pts.append(mp[None, :])
    for e in es if zoom else []:
        d = v.project(np.asarray(e["direction"], float))
        tail = g - ARROW_FROM * d
        ax.annotate("", xy=tail + ARROW_LENGTH * d, xytext=tail, zorder=8,
                    arrowprops={"arrowstyle": "-|>", "lw": 1.0, "mutation_scale": 7, "shrinkA": 0,
                                "shrinkB": 0, "color": "green" if e["status"] == "solved" else "0.65"})
        if e["status"] == "solved":
            w = v.project(np.asarray(e["tip_direction"], float))
            ax.plot([g[0] + 3 * w[0], g[0] + 7 * w[0]], [g[1] + 3 * w[1], g[1] + 7 * w[1]], "k-", lw=0.8,
                    zorder=8)
    ax.plot(g[0], g[1], "*", ms=13 if zoom else 9, mfc="gold", mec="k", zorder=10)
    s = doc["summary"][plane]
    if zoom:
        ax.set_xlim(g[0] - ZOOM, g[0] + ZOOM)
        ax.set_ylim(g[1] - ZOOM, g[1] + ZOOM)
        zero = "a = 0 up (+x), 90 deg right (+y)" if plane == "front" else "a = 0 right (+z), 90 deg up (+x)"
        title = (f"{plane} view, close-up: requested directions\n(arrows into the target, green met, grey not;\n"
                 f"{zero}); black ticks: reached")
    else:
        ax.plot(*v.project(np.zeros(3)), "k+", ms=8, zorder=4)  # the base at zero insertion
        allp = np.vstack(pts)
        lo, hi = allp.min(0) - 8.0, allp.max(0) + 8.0
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        fams = ", ".join(f"{k} {n}" for k, n in sorted(s["met_by_family"].items())) or "none"
        title = f"{plane} view: {s['met']}/{s['requested']} directions met ({fams})"
    label_axes(ax, v, "mm", title=title, fontsize=8.0, adjustable="datalim" if not zoom else "box")
    ax.grid(alpha=0.25, lw=0.5)


def plot_dexterity(doc: dict, path=None, *, axes=None, dpi: float = 120):
    """Fig. 6 of the paper, simulated, in the views.py convention (front: along +z, y right,
    x up; side: z right, x up): per plane, every met configuration overlaid, the requested
    vs reached directions and the magnet poses.

    Parameters
    ----------
    doc : dict
        A ``dexterity.json`` document (`dexterity_search.dexterity_document`), or a
        `DexterityResult`.
    path : str or Path, optional
        Write the figure there (png, pdf, svg, ...).
    axes : sequence of matplotlib Axes, optional
        Two per plane (the overviews, then the close-ups around the target) or one per
        plane (close-ups only); a new figure of two rows otherwise.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import colormaps

    from .robot import new_figure, save

    doc = getattr(doc, "data", doc)
    planes = list(doc["planes"])
    if axes is None:
        fig = new_figure(path, figsize=(5.6 * len(planes), 10.4))
        axes = [fig.add_subplot(2, len(planes), k + 1) for k in range(2 * len(planes))]
    else:
        fig = axes[0].figure
    if len(axes) not in (len(planes), 2 * len(planes)):
        raise ValueError(f"plot_dexterity: axes: expected {len(planes)} or {2 * len(planes)}, got {len(axes)}")
    cmap = colormaps["hsv"]
    for k, pl in enumerate(planes):
        if len(axes) == 2 * len(planes):
            _panel(axes[k], doc, pl, cmap)
            _panel(axes[len(planes) + k], doc, pl, cmap, zoom=True)
        else:
            _panel(axes[k], doc, pl, cmap, zoom=True)
    g = np.round(np.asarray(doc["target"]) * MM, 1).tolist()
    fig.suptitle(f"Dexterity at the target {g} mm (gold star), {doc['model']} model, field {doc['field']}\n"
                 f"free: {', '.join(doc['free'])}; met = stable, within 0.1 mm / 0.5 deg\n"
                 "met poses overlaid (solid chain_up, dashed chain_down; colour = requested angle); "
                 "squares: the magnet's centre with its dipole; +: the base at zero insertion", fontsize=8.5)
    fig.subplots_adjust(top=0.88, wspace=0.28, hspace=0.4)
    save(fig, path, dpi)
    return fig
