"""The one view convention of every figure, and the drawing primitives it needs.

Two camera planes, as the paper's two orthogonal cameras (section V, Fig. 5), both with the
world's +x (up, against gravity: docs/model.md, 'Frames and conventions') pointing up:

* **front**: looking along +z, the insertion axis, from behind the base. +y is to the
  right, +x up, and -z points out of the page (towards the viewer).
* **side**: z to the right, x up; +y points out of the page (the camera looks along -y).

Both are right-handed views of the world (right x up = towards the viewer). A direction
mostly normal to the page is drawn as a circled dot (towards the viewer) or a circled cross
(away from the viewer), so +y and -y (side view) or -z and +z (front view) are told apart.

This module imports matplotlib only inside its functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXIS_NAMES = "xyz"


@dataclass(frozen=True)
class View:
    """A camera plane: world indices on the page's horizontal (right) and vertical (up) axes.

    ``toward`` is the world unit vector that points out of the page, towards the viewer
    (``right x up``); ``along`` is the direction the camera looks in (``-toward``).
    """

    name: str
    h: int
    v: int
    toward: tuple[float, float, float]

    @property
    def along(self) -> str:
        """The viewing direction as text, e.g. ``"+z"``."""
        k = int(np.argmax(np.abs(self.toward)))
        return ("-" if self.toward[k] > 0 else "+") + AXIS_NAMES[k]

    @property
    def out_of_page(self) -> str:
        """The world axis pointing out of the page, e.g. ``"-z"``."""
        k = int(np.argmax(np.abs(self.toward)))
        return ("+" if self.toward[k] > 0 else "-") + AXIS_NAMES[k]

    @property
    def into_page(self) -> str:
        return self.along

    def project(self, points) -> np.ndarray:
        """(..., 3) world points or vectors -> (..., 2) page coordinates (right, up)."""
        p = np.asarray(points, dtype=float)
        return np.stack([p[..., self.h], p[..., self.v]], axis=-1)

    def depth(self, vector) -> np.ndarray:
        """Component of `vector` (..., 3) towards the viewer (out of the page)."""
        return np.asarray(vector, dtype=float) @ np.asarray(self.toward, dtype=float)

    def note(self) -> str:
        """The small note written on every axes of this view."""
        return (f"view along {self.along}; "
                f"\u2299 = {self.out_of_page} (out of page), \u2297 = {self.into_page}")


VIEWS: dict[str, View] = {
    "front": View("front", h=1, v=0, toward=(0.0, 0.0, -1.0)),
    "side": View("side", h=2, v=0, toward=(0.0, 1.0, 0.0)),
}


def get_view(view: str | View) -> View:
    """The `View` named `view` ("front" or "side")."""
    if isinstance(view, View):
        return view
    try:
        return VIEWS[view]
    except KeyError:
        raise ValueError(f"view: {view!r} is not one of {sorted(VIEWS)}") from None


def label_axes(ax, view: str | View, unit: str = "mm", title: str | None = None,
               note: bool = True, fontsize: float = 8.0, adjustable: str = "box") -> None:
    """Axis labels with units, the up direction, the equal aspect and the view note."""
    v = get_view(view)
    ax.set_xlabel(f"{AXIS_NAMES[v.h]} [{unit}] \u2192", fontsize=fontsize)
    ax.set_ylabel(f"{AXIS_NAMES[v.v]} [{unit}] (up)", fontsize=fontsize)
    if title is not None:
        ax.set_title(title, fontsize=fontsize + 1)
    if note:
        ax.text(0.01, 0.01, v.note(), transform=ax.transAxes, fontsize=max(fontsize - 2.0, 5.0),
                color="0.35", ha="left", va="bottom")
    ax.set_aspect("equal", adjustable=adjustable)


def depth_marker(ax, xy, sign: float, size: float, color="k", lw: float = 0.9,
                 zorder: float = 6, transform=None, fill: str = "white") -> None:
    """A circled dot (sign > 0: towards the viewer) or circled cross (sign < 0), radius `size`
    (`fill`: the circle's face colour, "none" to see through it)."""
    from matplotlib.patches import Circle

    kw = {} if transform is None else {"transform": transform}
    x, y = xy
    ax.add_patch(Circle((x, y), size, fc=fill, ec=color, lw=lw, zorder=zorder, **kw))
    if sign > 0:
        ax.add_patch(Circle((x, y), 0.28 * size, fc=color, ec=color, lw=0, zorder=zorder + 0.1,
                            **kw))
    else:
        c = 0.68 * size
        for dx in (-1, 1):
            ax.plot([x - c, x + c], [y - dx * c, y + dx * c], "-", color=color, lw=lw,
                    zorder=zorder + 0.1, solid_capstyle="butt", **kw)


def direction_glyph(ax, xy, direction, view: str | View, size: float, color="k",
                    lw: float = 1.3, zorder: float = 6, transform=None) -> None:
    """A direction in one view: an arrow of length `size` for its in-page part and, when it
    points mostly through the page (|in-page part| < 0.5), a depth marker as well."""
    v = get_view(view)
    d = np.asarray(direction, float)
    d = d / max(float(np.linalg.norm(d)), 1e-300)
    p = v.project(d)
    kw = {} if transform is None else {"transform": transform}
    if np.linalg.norm(p) >= 0.5 or abs(v.depth(d)) < 1e-9:
        ax.annotate("", xy=(xy[0] + size * p[0], xy[1] + size * p[1]), xytext=xy,
                    xycoords=transform or "data",
                    arrowprops={"arrowstyle": "-|>", "color": color, "lw": lw,
                                "shrinkA": 0, "shrinkB": 0}, zorder=zorder)
    else:
        depth_marker(ax, xy, v.depth(d), 0.35 * size, color=color, zorder=zorder, fill="none",
                     **kw)


def vector_name(direction) -> str:
    """``[0, 1, 0]`` -> ``"+y"``; a general unit vector as ``"[0.00, 0.71, 0.71]"``."""
    d = np.asarray(direction, float)
    k = int(np.argmax(np.abs(d)))
    if np.allclose(np.delete(d, k), 0.0, atol=1e-12) and abs(d[k]) > 0:
        return ("+" if d[k] > 0 else "-") + AXIS_NAMES[k]
    return "[" + ", ".join(f"{c:.2f}" for c in d) + "]"


# ---------------------------------------------------------------------- the external magnet
def cylinder_outline(center, axis, diameter: float, length: float, view: str | View,
                     n: int = 72) -> np.ndarray:
    """Page outline (convex hull, closed (m, 2)) of a cylinder seen in `view`.

    The projection of a cylinder on a plane is the convex hull of its two end circles.
    """
    v = get_view(view)
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = 0.5 * diameter * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))
    c = np.asarray(center, float)
    pts = v.project(np.vstack([c + 0.5 * length * a + ring, c - 0.5 * length * a + ring]))
    hull = _convex_hull(pts)
    return np.vstack([hull, hull[:1]])


def _convex_hull(p: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain, counter-clockwise (2-D points)."""
    pts = sorted(set(map(tuple, np.round(p, 12))))
    if len(pts) < 3:
        return np.asarray(pts)

    def half(seq):
        out: list = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.asarray(lower[:-1] + upper[:-1])


def magnet_fits(outline: np.ndarray, box: np.ndarray, factor: float = 2.0) -> bool:
    """Whether drawing the magnet's `outline` keeps the robot legible: the union of the
    robot's page box `box` ((2, 2): min row, max row) and the outline spans at most
    `factor` times the robot's box along each page axis (each span at least 40 mm)."""
    lo = np.minimum(box[0], outline.min(0))
    hi = np.maximum(box[1], outline.max(0))
    span = np.maximum(box[1] - box[0], 40.0)
    return bool(np.all(hi - lo <= factor * span))


MAGNET_COLOR = "purple"


def draw_magnet(ax, magnet, view: str | View, box, tip=None, scale: float = 1e3,
                factor: float = 2.0, fontsize: float = 7.0, detail: bool = True,
                box_points=None) -> bool:
    """The external magnet in one view, in page units of `scale` (mm by default).

    Drawn at its position as the outline of its cylinder (the axis along its dipole
    direction) with the dipole as an arrow or a depth marker at its centre, when that fits
    next to the robot (`magnet_fits` with the robot's page box `box`, (2, 2)); otherwise an
    arrow at the edge of the axes pointing at the magnet, labelled with its distance from
    `tip` (the robot's tip, m) and its dipole direction. Call after the axes limits are set.
    The outline is dashed when the magnet's centre is farther from the viewer than every
    point of `box_points` (the robot's world points, m): the robot hides it.
    Returns True when the outline was drawn.
    """
    from matplotlib.patches import Polygon

    v = get_view(view)
    c = np.asarray(magnet.position, float) * scale
    d = np.asarray(magnet.direction, float)
    d = d / np.linalg.norm(d)
    outline = cylinder_outline(c, d, magnet.diameter * scale, magnet.length * scale, v)
    name = vector_name(d)
    if magnet_fits(outline, np.asarray(box, float), factor):
        depth = v.depth(c / scale) - float(np.max(v.depth(np.asarray(box_points, float))))\
            if box_points is not None else 0.0
        ax.add_patch(Polygon(outline, closed=True, fill=False, ec=MAGNET_COLOR, lw=1.2,
                             ls="--" if depth < 0 else "-", zorder=1))
        # the north face, where the dipole points out of the magnet
        north = cylinder_outline(c + 0.5 * magnet.length * scale * d, d, magnet.diameter * scale,
                                 1e-9, v)
        ax.plot(north[:, 0], north[:, 1], "-", color=MAGNET_COLOR, lw=0.5, alpha=0.6, zorder=1)
        cc = v.project(c)
        direction_glyph(ax, cc, d, v, 0.35 * magnet.length * scale if v.project(d) @ v.project(d)
                        > 0.25 else 0.35 * magnet.diameter * scale, color=MAGNET_COLOR, zorder=2)
        if detail:
            where = "behind the robot" if depth < 0 else "in front"
            ax.text(cc[0], outline[:, 1].max(), f"magnet, dipole {name}\n"
                    f"({where}: {AXIS_NAMES[int(np.argmax(np.abs(v.toward)))]} = "
                    f"{c[int(np.argmax(np.abs(v.toward)))]:.0f} mm)",
                    ha="center", va="bottom", fontsize=fontsize, color=MAGNET_COLOR)
        return True
    # off the axes: an arrow at the edge towards the magnet's centre (compact: low right)
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    cf = np.array([((v.project(c)[0]) - x0) / (x1 - x0), (v.project(c)[1] - y0) / (y1 - y0)])
    anchor = np.array([0.5, 0.5]) if detail else np.array([0.86, 0.1])
    u = cf - anchor  # axes-fraction direction
    if np.linalg.norm(u) < 1e-12:
        u = np.array([1.0, 0.0])
    if detail:
        u = u / np.abs(u).max()  # onto the unit box's edge
        head, tail = anchor + 0.46 * u, anchor + 0.34 * u
    else:
        u = u / np.linalg.norm(u)
        head, tail = anchor + 0.1 * u, anchor - 0.06 * u
    ax.annotate("", xy=head, xytext=tail, xycoords="axes fraction",
                arrowprops={"arrowstyle": "-|>", "color": MAGNET_COLOR, "lw": 1.6}, zorder=7)
    text = "magnet" if detail else ""
    if tip is not None:
        dist = float(np.linalg.norm(np.asarray(magnet.position, float) - np.asarray(tip, float)))
        text += f" {dist * 1e3:.0f} mm\nfrom tip" if detail else f"{dist * 1e3:.0f} mm"
    if detail:
        ha = "right" if u[0] > 0.3 else ("left" if u[0] < -0.3 else "center")
        va = "top" if u[1] > 0.3 else "bottom"
        pos = (tail[0], tail[1] - 0.03 if va == "top" else tail[1] + 0.03)
        text += f", dipole {name}"
    else:
        ha, va, pos = "center", "bottom", (anchor[0], anchor[1] + 0.04)
    ax.text(*pos, text, transform=ax.transAxes, fontsize=fontsize, color=MAGNET_COLOR, ha=ha,
            va=va, zorder=0.5)
    return False
