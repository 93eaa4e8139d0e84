"""Exports of a solved robot for visualisation tools: VTK PolyData and an interactive HTML view.

* `export_vtk`: legacy ASCII VTK (``# vtk DataFile Version 3.0``, ``DATASET POLYDATA``),
  written directly (no vtk dependency), readable by ParaView, VisIt, PyVista, meshio. Points
  are the tube's centreline nodes then the ball centres (m, world frame); cells are one
  polyline (the centreline), one polyline through the ball centres (the chain) and one
  vertex per ball; point data: ``radius`` (m; the tube's outer radius, the ball radius),
  ``kind`` (0 tube, 1 ball inside the tube, 2 extended ball), ``arc_length`` (m, s of the
  centreline node; -1 for balls) and the vector ``dipole`` (unit ball dipole; 0 on the tube).
  In ParaView a Glyph filter (Sphere, scale by ``radius``, factor 2) draws the balls.
* `export_html`: a self-contained interactive 3-D view (plotly, the optional extra
  ``hybrid_casadi[viz]``): the tube, the balls as spheres of their true size, their dipoles,
  and the external magnet's cylinder at its position; x up as in every figure. The forward
  JSON object is embedded in the page (``<script type="application/json"
  id="hybrid-casadi-result">``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..jsonio import dumps
from ..validation import ProblemError

VTK_KINDS = {"tube": 0, "inside": 1, "extended": 2}


def _data(result) -> dict:
    return getattr(result, "data", result)


def _check_path(path, suffix: str) -> Path:
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise ProblemError(f"export: {p}: the file name must end in {suffix}")
    if not p.parent.exists() and str(p.parent) not in ("", "."):
        raise ProblemError(f"export: {p}: directory {p.parent} does not exist")
    return p


def _geometry(result, problem) -> dict:
    """Centreline, balls, dipoles (m), radii (m) and kinds of a forward result."""
    r = _data(result)
    if not r.get("centerline"):
        raise ProblemError(f"export: the result has no centreline (status {r.get('status')!r})")
    cl = np.asarray(r["centerline"], float)
    balls = np.asarray(r.get("balls") or np.zeros((0, 3)), float).reshape(-1, 3)
    dip = np.asarray(r.get("dipoles") or np.zeros((0, 3)), float).reshape(-1, 3)
    if problem is not None:
        tube_r = 0.5 * problem.tube.outer_diameter
        ball_r = 0.5 * problem.chain.ball_diameter if problem.chain is not None else 0.0
        n_in = problem.chain.inside_balls if problem.chain is not None else 0
    else:  # neighbouring balls touch: their typical spacing is the diameter
        tube_r = 0.0
        ball_r = (0.5 * float(np.median(np.linalg.norm(np.diff(balls, axis=0), axis=1)))
                  if len(balls) > 1 else 0.0)
        n_in = 0
    kinds = [VTK_KINDS["inside"] if k < n_in else VTK_KINDS["extended"] for k in range(len(balls))]
    return {"s": cl[:, 0], "centerline": cl[:, 1:], "balls": balls, "dipoles": dip,
            "tube_radius": tube_r, "ball_radius": ball_r, "ball_kinds": kinds}


def export_vtk(result, path, problem=None) -> Path:
    """Write a solved robot as a legacy ASCII VTK PolyData file (see the module docstring).

    Parameters
    ----------
    result : ForwardResult or dict
        A `forward` result (any model).
    path : str or Path
        The file, ending in ``.vtk``.
    problem : Problem, optional
        For the tube's outer radius, the ball radius and which balls are inside the tube.
        Without it the tube's radius is written as 0, the ball radius as half the median
        distance between neighbouring ball centres (touching balls) and every ball as
        extended.

    Returns
    -------
    Path
        The file written.
    """
    p = _check_path(path, ".vtk")
    g = _geometry(result, problem)
    r = _data(result)
    cl, balls = g["centerline"], g["balls"]
    nc, nb = len(cl), len(balls)
    pts = np.vstack([cl, balls])
    lines = [list(range(nc))] + ([list(range(nc, nc + nb))] if nb > 1 else [])
    out = ["# vtk DataFile Version 3.0",
           f"hybrid_casadi robot: {r.get('model', '')} model, {r.get('status', '')} (m)",
           "ASCII", "DATASET POLYDATA", f"POINTS {len(pts)} double"]
    out += [" ".join(repr(float(c)) for c in q) for q in pts]
    if nb:
        out.append(f"VERTICES {nb} {2 * nb}")
        out += [f"1 {nc + k}" for k in range(nb)]
    out.append(f"LINES {len(lines)} {sum(len(x) + 1 for x in lines)}")
    out += [" ".join(map(str, [len(x)] + x)) for x in lines]
    radius = [g["tube_radius"]] * nc + [g["ball_radius"]] * nb
    kind = [VTK_KINDS["tube"]] * nc + g["ball_kinds"]
    s = list(g["s"]) + [-1.0] * nb
    dip = np.vstack([np.zeros((nc, 3)), g["dipoles"] if nb else np.zeros((0, 3))])
    out.append(f"POINT_DATA {len(pts)}")
    out += ["SCALARS radius double 1", "LOOKUP_TABLE default"] + [repr(float(x)) for x in radius]
    out += ["SCALARS kind int 1", "LOOKUP_TABLE default"] + [str(int(x)) for x in kind]
    out += ["SCALARS arc_length double 1", "LOOKUP_TABLE default"] + [repr(float(x)) for x in s]
    out += ["VECTORS dipole double"] + [" ".join(repr(float(c)) for c in q) for q in dip]
    p.write_text("\n".join(out) + "\n", encoding="ascii")
    return p


# ---------------------------------------------------------------------- interactive HTML
def _sphere(center, radius, n: int = 12):
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    x = center[0] + radius * np.cos(u) * np.sin(v)
    y = center[1] + radius * np.sin(u) * np.sin(v)
    z = center[2] + radius * np.cos(v)
    return x, y, z


def _cylinder(center, axis, diameter, length, n: int = 40):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    t = np.linspace(0, 2 * np.pi, n)
    h = np.array([-0.5, 0.5]) * length
    ring = 0.5 * diameter * (np.outer(np.cos(t), e1) + np.outer(np.sin(t), e2))
    pts = np.asarray(center, float)[None, None, :] + h[:, None, None] * a + ring[None, :, :]
    return pts[..., 0], pts[..., 1], pts[..., 2]


def _lists(a) -> list:
    """Plain lists (plotly writes them as JSON numbers, not base64 typed arrays)."""
    return np.round(np.asarray(a, float), 6).tolist()


def export_html(result, problem, path) -> Path:
    """Write an interactive 3-D view of a solved robot as a self-contained HTML page.

    Needs plotly (``pip install "hybrid_casadi[viz]"``). Lengths in mm; x is up, as in
    every figure (views.py). The tube is a thick line, the balls spheres of their true size
    (grey inside the tube, orange extended), the ball dipoles cones, the external magnet its
    cylinder at its position (north face dark). The forward JSON object is embedded.

    Parameters
    ----------
    result : ForwardResult or dict
        A `forward` result (any model).
    problem : Problem
        The problem it was solved for.
    path : str or Path
        The file, ending in ``.html``.

    Returns
    -------
    Path
        The file written.
    """
    p = _check_path(path, ".html")
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise ProblemError('export: the HTML view needs plotly: pip install "hybrid_casadi[viz]"'
                           ) from None
    r = _data(result)
    g = _geometry(result, problem)
    mm = 1e3
    cl = g["centerline"] * mm
    traces = [go.Scatter3d(x=_lists(cl[:, 0]), y=_lists(cl[:, 1]), z=_lists(cl[:, 2]),
                           mode="lines", line={"width": 10, "color": "#1f77b4"}, name="tube",
                           hovertemplate="x %{x:.2f} mm<br>y %{y:.2f} mm<br>z %{z:.2f} mm")]
    for k, b in enumerate(g["balls"] * mm):
        inside = g["ball_kinds"][k] == VTK_KINDS["inside"]
        x, y, z = _sphere(b, g["ball_radius"] * mm)
        col = "#bbbbbb" if inside else "#ff9f1c"
        traces.append(go.Surface(x=_lists(x), y=_lists(y), z=_lists(z), showscale=False,
                                 colorscale=[[0, col], [1, col]], name=f"ball {k}",
                                 showlegend=False, hoverinfo="name"))
    if len(g["balls"]):
        b = g["balls"] * mm
        d = g["dipoles"]
        traces.append(go.Scatter3d(x=_lists(b[:, 0]), y=_lists(b[:, 1]), z=_lists(b[:, 2]),
                                   mode="markers", marker={"size": 2, "color": "black"},
                                   name="ball centres"))
        traces.append(go.Cone(x=_lists(b[:, 0]), y=_lists(b[:, 1]), z=_lists(b[:, 2]),
                              u=_lists(d[:, 0]), v=_lists(d[:, 1]), w=_lists(d[:, 2]),
                              sizemode="absolute", sizeref=0.8 * g["ball_radius"] * mm,
                              anchor="tail", showscale=False, colorscale=[[0, "crimson"],
                                                                          [1, "crimson"]],
                              name="ball dipoles"))
    m = problem.magnet if (problem is not None and len(g["balls"])) else None
    if m is not None:
        x, y, z = _cylinder(np.asarray(m.position) * mm, m.direction, m.diameter * mm,
                            m.length * mm)
        traces.append(go.Surface(x=_lists(x), y=_lists(y), z=_lists(z), showscale=False,
                                 opacity=0.35, colorscale=[[0, "purple"], [1, "purple"]],
                                 name="external magnet", hoverinfo="name"))
        c = np.asarray(m.position) * mm
        d = np.asarray(m.direction, float) / np.linalg.norm(m.direction)
        traces.append(go.Cone(x=[float(c[0])], y=[float(c[1])], z=[float(c[2])],
                              u=_lists([d[0]]), v=_lists([d[1]]), w=_lists([d[2]]),
                              sizemode="absolute", sizeref=0.5 * m.length * mm, anchor="center",
                              showscale=False, colorscale=[[0, "purple"], [1, "purple"]],
                              name="magnet dipole"))
    title = (f"{getattr(problem, 'name', '')}: {r.get('model', '')} model "
             f"({r.get('status', '')}); tip = ["
             + ", ".join(f"{mm * c:.1f}" for c in r.get("tip") or []) + "] mm")
    fig = go.Figure(traces)
    fig.update_layout(
        title={"text": title, "font": {"size": 14}},
        scene={"xaxis_title": "x [mm] (up)", "yaxis_title": "y [mm]", "zaxis_title": "z [mm]",
               "aspectmode": "data",
               "camera": {"up": {"x": 1, "y": 0, "z": 0}, "eye": {"x": 0.6, "y": 1.6, "z": 0.9}}},
        margin={"l": 0, "r": 0, "t": 40, "b": 0}, legend={"x": 0.01, "y": 0.98})
    html = fig.to_html(full_html=True, include_plotlyjs=True)
    payload = dumps(r).replace("</", "<\\/")
    html = html.replace("</body>", '<script type="application/json" id="hybrid-casadi-result">'
                        + payload + "</script>\n</body>", 1)
    p.write_text(html, encoding="utf-8")
    return p


def embedded_result(html: str) -> dict:
    """The forward JSON object embedded in an `export_html` page."""
    tag = '<script type="application/json" id="hybrid-casadi-result">'
    start = html.index(tag) + len(tag)
    return json.loads(html[start:html.index("</script>", start)].replace("<\\/", "</"))


EXPORT_SUFFIXES = (".vtk", ".html")


def check_export_path(path) -> Path:
    """`forward --export FILE`: a ``.vtk`` or ``.html`` file in an existing directory
    (checked before the solve; a `ProblemError` otherwise)."""
    p = Path(path)
    if p.suffix.lower() not in EXPORT_SUFFIXES:
        raise ProblemError(f"--export: {p}: the file name must end in .vtk (VTK PolyData) or "
                           ".html (interactive 3-D view)")
    return _check_path(p, p.suffix.lower())


def export(result, problem, path) -> Path:
    """Write `result` as VTK or HTML, by the extension of `path`."""
    p = check_export_path(path)
    if p.suffix.lower() == ".vtk":
        return export_vtk(result, p, problem)
    return export_html(result, problem, p)
