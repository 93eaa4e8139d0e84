"""Figures of one solved robot: front view, side view and 3-D view (views.py convention).

Every function takes a `forward` result (`ForwardResult` or its JSON dict) and the
`Problem` it was solved for, draws into given axes or a new figure, returns the matplotlib
Figure, and writes it to `path` when one is given. matplotlib is imported inside the
functions only; a figure made for a file is a plain `matplotlib.figure.Figure` (no pyplot,
no window, no global backend change).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .views import MAGNET_COLOR, draw_magnet, get_view, label_axes, vector_name

MM = 1e3
BALL_INSIDE = "0.85"
DIPOLE = "crimson"


def _data(result) -> dict:
    return getattr(result, "data", result)


def use_file_backend() -> None:
    """Select matplotlib's Agg backend (files only, no window): called by the command line
    before it draws; never on import, so a notebook keeps its own backend."""
    import matplotlib

    matplotlib.use("Agg")


def new_figure(path, **kw):
    """A figure for a file (`path` given: pyplot-free, any backend) or for the screen."""
    if path is not None:
        from matplotlib.figure import Figure

        return Figure(**kw)
    import matplotlib.pyplot as plt

    return plt.figure(**kw)


def save(fig, path, dpi: float) -> None:
    """Write `fig` to `path` (format from the extension) when `path` is given."""
    if path is not None:
        fig.savefig(path, dpi=dpi, bbox_inches="tight")


def robot_points(result) -> np.ndarray:
    """(n, 3) world points of the robot (centreline and ball centres), m."""
    r = _data(result)
    pts = [np.asarray(r["centerline"], float)[:, 1:]]
    if r.get("balls"):
        pts.append(np.asarray(r["balls"], float))
    return np.vstack(pts)


def page_box(points_m: np.ndarray, view, pad_mm: float = 0.0) -> np.ndarray:
    """(2, 2) page box [min; max] of world points (m) in `view`, mm, padded by `pad_mm`."""
    p = get_view(view).project(np.asarray(points_m) * MM)
    return np.vstack([p.min(0) - pad_mm, p.max(0) + pad_mm])


def _draw_view(ax, result, problem, view: str, label: str | None = None, color="C0",
               alpha: float = 1.0, magnet: bool = True, note: bool = True,
               fontsize: float = 8.0) -> None:
    """One robot drawn in one camera plane (views.py): the tube as a thick line, balls as
    circles of their true size (grey: inside the tube) with their dipoles (arrows, or a
    circled dot / cross where a dipole points through the page), the external magnet
    (`views.draw_magnet`), axis labels with units and the view note."""
    from matplotlib.patches import Circle

    from .views import depth_marker

    v = get_view(view)
    r = _data(result)
    cl = v.project(np.asarray(r["centerline"], float)[:, 1:] * MM)
    ax.plot(cl[:, 0], cl[:, 1], "-", color=color, lw=4.0, alpha=0.35 * alpha,
            solid_capstyle="round")
    ax.plot(cl[:, 0], cl[:, 1], "-", color=color, lw=1.0, alpha=alpha, label=label)
    if r.get("balls"):
        balls = v.project(np.asarray(r["balls"], float) * MM)
        dip = np.asarray(r["dipoles"], float)
        rad = problem.chain.ball_diameter * MM / 2
        n_in = problem.chain.inside_balls
        for k, (b, m) in enumerate(zip(balls, dip, strict=True)):
            face = BALL_INSIDE if k < n_in else color
            ax.add_patch(Circle(b, rad, fc=face, ec="k", lw=0.5, alpha=0.8 * alpha, zorder=3))
            mp = v.project(m)
            if np.linalg.norm(mp) >= 0.5:
                ax.annotate("", xy=b + 0.75 * rad * mp, xytext=b - 0.75 * rad * mp,
                            arrowprops={"arrowstyle": "-|>", "color": DIPOLE, "lw": 0.9,
                                        "shrinkA": 0, "shrinkB": 0, "mutation_scale": 6,
                                        "alpha": alpha}, zorder=4)
            else:
                depth_marker(ax, b, v.depth(m), 0.55 * rad, color=DIPOLE, lw=0.6, zorder=4)
    label_axes(ax, v, "mm", title=None, note=note, fontsize=fontsize)
    if magnet and problem.magnet is not None and r.get("balls"):
        _fit_limits(ax, robot_points(r), v)
        draw_magnet(ax, problem.magnet, v, page_box(robot_points(r), v), tip=r.get("tip"),
                    fontsize=fontsize - 1, box_points=robot_points(r))


def _fit_limits(ax, points_m, view, pad_mm: float = 8.0, extra=None) -> None:
    """Equal-aspect limits around the robot (and the magnet outline `extra`, (m, 2) mm)."""
    box = page_box(points_m, view, pad_mm)
    if extra is not None:
        box = np.vstack([np.minimum(box[0], extra.min(0) - pad_mm),
                         np.maximum(box[1], extra.max(0) + pad_mm)])
    ax.set_xlim(box[0, 0], box[1, 0])
    ax.set_ylim(box[0, 1], box[1, 1])


def plot_view(result, problem, view: str = "front", ax=None, path=None, *, magnet: bool = True,
              color="C0", dpi: float = 120):
    """One camera view of a solved robot (front: looking along +z, y right, x up; side: z
    right, x up), with the external magnet at its position where it fits.

    Parameters
    ----------
    result : ForwardResult or dict
        A `forward` result (any model).
    problem : Problem
        The problem it was solved for (ball size, inside balls, magnet).
    view : {"front", "side"}
    ax : matplotlib Axes, optional
        Draw into this axes (a notebook's); a new figure otherwise.
    path : str or Path, optional
        Also write the figure there (PNG, PDF, SVG, ...).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = ax.figure if ax is not None else new_figure(path, figsize=(5.2, 4.6))
    if ax is None:
        ax = fig.add_subplot(1, 1, 1)
    _draw_magnet_aware(ax, result, problem, view, magnet=magnet, color=color)
    save(fig, path, dpi)
    return fig


def _draw_magnet_aware(ax, result, problem, view, magnet=True, color="C0", fontsize=8.0,
                       note=True) -> None:
    """`_draw_view` with limits that include the magnet's outline when it fits."""
    from .views import cylinder_outline, magnet_fits

    v = get_view(view)
    r = _data(result)
    _draw_view(ax, r, problem, view, color=color, magnet=False, note=note, fontsize=fontsize)
    pts = robot_points(r)
    extra = None
    if magnet and problem.magnet is not None and r.get("balls"):
        m = problem.magnet
        out = cylinder_outline(np.asarray(m.position) * MM, m.direction, m.diameter * MM,
                               m.length * MM, v)
        if magnet_fits(out, page_box(pts, v)):
            extra = out
    _fit_limits(ax, pts, v, extra=extra)
    if extra is not None:  # headroom for the magnet's label
        y0, y1 = ax.get_ylim()
        ax.set_ylim(y0, y1 + 0.12 * (y1 - y0))
    if magnet and problem.magnet is not None and r.get("balls"):
        draw_magnet(ax, problem.magnet, v, page_box(pts, v), tip=r.get("tip"),
                    fontsize=fontsize - 1, box_points=pts)
    ax.grid(alpha=0.25, lw=0.5)


def plot_robot(result, problem, path=None, *, axes: Sequence | None = None, dpi: float = 120):
    """Front view, side view and 3-D view of a solved robot (lengths in mm).

    Front: looking along +z (y right, x up); side: z right, x up (+y towards the viewer);
    3-D: the same orientation (x up, right-handed). The external magnet is drawn as the
    outline of its cylinder at its position where it fits, as an arrow with its distance
    where it does not. Balls inside the tube are grey; red arrows are the ball dipoles.

    Parameters
    ----------
    result : ForwardResult or dict
        A `forward` result.
    problem : Problem
        The problem it was solved for.
    path : str or Path, optional
        Also write the figure there (PNG, PDF, SVG, ...).
    axes : sequence of Axes, optional
        Two 2-D axes (front, side) and optionally a third with ``projection="3d"``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    r = _data(result)
    if axes is None:
        fig = new_figure(path, figsize=(14, 4.8))
        axes = [fig.add_subplot(1, 3, 1), fig.add_subplot(1, 3, 2),
                fig.add_subplot(1, 3, 3, projection="3d")]
        own = True
    else:
        fig, own = axes[0].figure, False
    _draw_magnet_aware(axes[0], r, problem, "front")
    axes[0].set_title("front view", fontsize=9)
    _draw_magnet_aware(axes[1], r, problem, "side")
    axes[1].set_title("side view", fontsize=9)
    if len(axes) > 2:
        draw_3d(axes[2], r, problem)
    if own:
        status = r.get("status", "")
        tip = ", ".join(f"{MM * c:.1f}" for c in r["tip"])
        field = ""
        if problem.magnet is not None and r.get("balls"):
            field = f"; magnet dipole {vector_name(problem.magnet.direction)}"
        fig.suptitle(f"{problem.name}: {r.get('model', '')} model ({status}); "
                     f"tip = [{tip}] mm{field}", fontsize=10)
        fig.tight_layout()
    save(fig, path, dpi)
    return fig


def draw_3d(ax, result, problem) -> None:
    """3-D view: world z to the right, y towards the viewer, x up (a right-handed frame:
    matplotlib's y axis is drawn reversed because its axes are (z, y, x))."""
    r = _data(result)
    cl = np.asarray(r["centerline"], float)[:, 1:] * MM
    ax.plot(cl[:, 2], cl[:, 1], cl[:, 0], "C0-", lw=3)
    pts = [cl]
    if r.get("balls"):
        balls = np.asarray(r["balls"], float) * MM
        dip = np.asarray(r["dipoles"], float)
        n_in = problem.chain.inside_balls
        col = [BALL_INSIDE if k < n_in else "C0" for k in range(len(balls))]
        ax.scatter(balls[:, 2], balls[:, 1], balls[:, 0], s=25, c=col, edgecolors="k",
                   depthshade=False)
        ax.quiver(balls[:, 2], balls[:, 1], balls[:, 0], dip[:, 2], dip[:, 1], dip[:, 0],
                  length=2.5, color=DIPOLE)
        pts.append(balls)
    pts = np.vstack(pts)
    mid, span = pts.mean(0), max(np.ptp(pts, 0).max(), 20.0) / 2 + 5
    if problem.magnet is not None and r.get("balls"):
        tip = np.asarray(r["tip"]) * MM
        c = np.asarray(problem.magnet.position) * MM
        w = c - tip
        dist = float(np.linalg.norm(w))
        reach = min(dist, 0.6 * span)
        u = w / max(dist, 1e-12)
        ax.quiver([tip[2]], [tip[1]], [tip[0]], [u[2]], [u[1]], [u[0]], length=reach,
                  color=MAGNET_COLOR, lw=1.2, arrow_length_ratio=0.15)
        ax.text2D(0.02, 0.92, f"purple arrow: towards the magnet, {dist:.0f} mm from the tip; "
                  f"dipole {vector_name(problem.magnet.direction)}", transform=ax.transAxes,
                  color=MAGNET_COLOR, fontsize=7)
    ax.set_xlabel("z [mm]", fontsize=8)
    ax.set_ylabel("y [mm]", fontsize=8)
    ax.set_zlabel("x [mm] (up)", fontsize=8)
    ax.set_xlim(mid[2] - span, mid[2] + span)
    ax.set_ylim(mid[1] + span, mid[1] - span)  # reversed: +y towards the viewer
    ax.set_zlim(mid[0] - span, mid[0] + span)
    ax.view_init(elev=18, azim=-62)
    ax.tick_params(labelsize=7)
    ax.set_title("3-D (x up, +y towards the viewer)", fontsize=9)
