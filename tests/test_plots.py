"""Figures and exports (hybrid_casadi/plots/): the view convention, the magnet, notebooks,
the VTK and HTML files. Every figure here is drawn from closed-form results (milliseconds)."""

from __future__ import annotations

import copy
import json
import math
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure

import hybrid_casadi as hc
from hybrid_casadi.closedform import forward_result
from hybrid_casadi.plots import plot_robot, plot_view, plot_workspace
from hybrid_casadi.plots.batch import axis_label, plot_case, plot_summary
from hybrid_casadi.plots.views import MAGNET_COLOR, VIEWS, cylinder_outline, draw_magnet

PAPER = str(ROOT / "problems" / "paper.toml")


@pytest.fixture(scope="module")
def bent():
    p = hc.load_problem(PAPER, ["tube.tendons.0.tension=13.734", "chain.extended_balls=8"])
    return p, hc.forward(p, model="closed-form")


def _display(ax, x, y):
    return ax.transData.transform((x, y))


# ---------------------------------------------------------------------- the convention
def test_views_are_right_handed_and_x_is_up():
    e = np.eye(3)
    for name, v in VIEWS.items():
        right, up = e[v.h], e[v.v]
        assert np.allclose(up, [1, 0, 0]), name  # x up in every view
        assert np.allclose(np.cross(right, up), v.toward), name  # right x up = out of page
    assert VIEWS["front"].along == "+z" and VIEWS["front"].h == 1  # paper's front camera
    assert VIEWS["side"].h == 2 and VIEWS["side"].out_of_page == "+y"


@pytest.mark.parametrize("view, point, moves", [("front", (0.02, 0, 0), "up"),
                                                 ("front", (0, 0.02, 0), "right"),
                                                 ("side", (0.02, 0, 0), "up"),
                                                 ("side", (0, 0, 0.02), "right")])
def test_a_world_direction_plots_where_the_convention_says(bent, view, point, moves):
    p, _ = bent
    res = {"centerline": [[0, 0, 0, 0], [0.02, *point]], "tip": list(point), "status": "solved"}
    fig = plot_view(res, p, view, ax=Figure().add_subplot())
    ax = fig.axes[0]
    o, q = _display(ax, 0, 0), _display(ax, *ax.lines[0].get_data()[0][1:],
                                        *ax.lines[0].get_data()[1][1:])
    d = q - o
    if moves == "up":
        assert d[1] > 10 and abs(d[0]) < 1e-6, d
    else:
        assert d[0] > 10 and abs(d[1]) < 1e-6, d
    horiz = {"front": "y", "side": "z"}[view]
    assert ax.get_xlabel().startswith(f"{horiz} [mm]") and ax.get_ylabel() == "x [mm] (up)"
    notes = [t.get_text() for t in ax.texts]
    assert any(f"view along {VIEWS[view].along}" in t for t in notes), notes


def test_cylinder_outline_is_the_projection_of_the_cylinder():
    """Support function of the outline = that of the cylinder: |w.a| L/2 + R sqrt(1-(w.a)^2)."""
    a = np.array([0.3, -0.5, 0.8])
    a /= np.linalg.norm(a)
    c, dia, length = np.array([5.0, -2.0, 40.0]), 30.0, 12.0
    for name, v in VIEWS.items():
        out = cylinder_outline(c, a, dia, length, v, n=720)
        for t in np.linspace(0, 2 * np.pi, 13):
            w2 = np.array([math.cos(t), math.sin(t)])
            w3 = np.zeros(3)
            w3[v.h], w3[v.v] = w2
            expect = w3 @ c + abs(w3 @ a) * length / 2 + dia / 2 * math.sqrt(1 - (w3 @ a) ** 2)
            assert (out @ w2).max() == pytest.approx(expect, abs=2e-3), (name, t)


# ---------------------------------------------------------------------- the magnet
def _magnet_draw(p, direction, view):
    import dataclasses

    m = dataclasses.replace(p.magnet, direction=direction)
    ax = Figure().add_subplot()
    c = VIEWS[view].project(np.asarray(m.position) * 1e3)  # a robot box around the magnet
    ax.set_xlim(c[0] - 80, c[0] + 80)
    ax.set_ylim(c[1] - 80, c[1] + 80)
    box = np.array([c - 60.0, c + 60.0])
    fitted = draw_magnet(ax, m, view, box)
    return ax, fitted


def test_magnet_outline_and_dipole_markers_tell_the_sign(bent):
    p, _ = bent
    # front view, dipole +z (into the page: a cross) and -z (out of the page: a dot)
    ax_in, fit_in = _magnet_draw(p, (0.0, 0.0, 1.0), "front")
    ax_out, fit_out = _magnet_draw(p, (0.0, 0.0, -1.0), "front")
    assert fit_in and fit_out
    outline = ax_in.patches[0].get_xy()
    assert np.ptp(outline, 0) == pytest.approx([76.2, 76.2], abs=0.1)  # seen end-on: D x D
    assert len(ax_in.lines) == len(ax_out.lines) + 2  # the cross's two strokes

    def dots(ax):  # filled discs of the magnet's colour
        return [q for q in ax.patches if hasattr(q, "radius") and q.get_fill()
                and q.get_facecolor()[3] > 0 and np.allclose(q.get_facecolor()[:3],
                                                             to_rgb(MAGNET_COLOR))]

    assert len(dots(ax_out)) == 1 and not dots(ax_in)
    # front view, dipole +y: in the page, the cylinder seen from its side, L wide and D high
    ax_y, fit_y = _magnet_draw(p, (0.0, 1.0, 0.0), "front")
    assert fit_y and np.ptp(ax_y.patches[0].get_xy(), 0) == pytest.approx([38.1, 76.2], abs=0.1)
    # side view: +y is out of the page (dot), -y into it (cross)
    ax_py, fit_py = _magnet_draw(p, (0.0, 1.0, 0.0), "side")
    ax_my, _ = _magnet_draw(p, (0.0, -1.0, 0.0), "side")
    assert fit_py
    assert len(ax_my.lines) == len(ax_py.lines) + 2


def test_magnet_off_the_panel_is_an_arrow_with_its_distance(bent):
    p, r = bent
    fig = plot_view(r, p, "side", ax=Figure().add_subplot())
    texts = " ".join(t.get_text() for t in fig.axes[0].texts)
    dist = np.linalg.norm(np.asarray(p.magnet.position) - r.tip) * 1e3
    assert f"magnet {dist:.0f} mm" in texts and "dipole +y" in texts, texts
    assert fig.axes[0].get_xlim()[1] < 150  # the robot keeps the panel, not the magnet at 252 mm


# ---------------------------------------------------------------------- notebooks and files
def test_plot_functions_return_the_figure_and_draw_into_given_axes(bent):
    p, r = bent
    fig = Figure()
    axes = [fig.add_subplot(1, 3, 1), fig.add_subplot(1, 3, 2),
            fig.add_subplot(1, 3, 3, projection="3d")]
    assert plot_robot(r, p, axes=axes) is fig
    assert plot_robot(r.data, p) is not None  # a dict works too
    fig2 = Figure()
    axes2 = [fig2.add_subplot(1, 3, k) for k in (1, 2, 3)]
    assert plot_workspace(p, axes=axes2) is fig2
    assert axes2[0].get_ylabel() == "x [mm] (up)" and axes2[1].get_xlabel().startswith("y [mm]")
    fig3 = Figure()
    assert plot_case(r, p, axes=[fig3.add_subplot(1, 2, 1), fig3.add_subplot(1, 2, 2)]) is fig3
    ax = Figure().add_subplot()
    assert plot_view(r, p, "front", ax=ax) is ax.figure


def test_files_without_pyplot_and_import_without_matplotlib(tmp_path):
    code = ("import sys, hybrid_casadi as hc, hybrid_casadi.plots, hybrid_casadi.plots.export\n"
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported on import'\n"
            "from hybrid_casadi.plots import plot_robot\n"
            f"p = hc.load_problem({PAPER!r}, ['tube.tendons.0.tension=3.924'])\n"
            "fig = plot_robot(hc.forward(p, model='closed-form'), p, sys.argv[1])\n"
            "print(type(fig).__name__, 'matplotlib.pyplot' in sys.modules)\n")
    out = tmp_path / "r.png"
    res = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["Figure", "False"]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_batch_summary_units_in_row_labels_and_a_legend():
    from hybrid_casadi.batch import load_batch
    from hybrid_casadi.problem import build_problem

    assert axis_label("tube.tendons.0.tension", 3.924) == "tension = 3.924 N"
    assert axis_label("chain.extended_balls", 4) == "extended balls = 4"
    assert axis_label("magnet.direction", [0, -1, 0]) == "magnet dipole -y"
    b = load_batch(ROOT / "problems" / "experiments_24.toml")
    recs = {c.index: forward_result(build_problem(copy.deepcopy(c.doc), str(b.base_path)))
            for c in b.cases}
    fig = plot_summary(b, recs, None, "closed-form", fig=Figure())
    labels = [a.get_ylabel() for a in fig.axes if a.get_ylabel()]
    assert labels[2].startswith("tension = 3.924 N\nextended balls = 4"), labels
    assert fig.legends and "purple" not in fig._suptitle.get_text()
    ticks = [t for t in fig.axes[-1].get_xticklabels() if t.get_text()]
    assert ticks and min(t.get_fontsize() for t in ticks) >= 7
    titles = [a.get_title() for a in fig.axes[:8]]
    assert titles[0].startswith("magnet dipole +y") and "along -y" in titles[0]
    assert "along +z" in titles[1]


# ---------------------------------------------------------------------- exports
def _read_vtk(text: str) -> dict:
    """A minimal legacy-ASCII PolyData reader (independent of the writer)."""
    tok = text.split("\n")
    assert tok[0].startswith("# vtk DataFile Version") and tok[2] == "ASCII"
    assert tok[3] == "DATASET POLYDATA"
    words = " ".join(tok[4:]).split()
    out: dict = {"point_data": {}}
    i = 0
    while i < len(words):
        w = words[i]
        if w == "POINTS":
            n = int(words[i + 1])
            out["points"] = np.array(words[i + 3:i + 3 + 3 * n], float).reshape(n, 3)
            i += 3 + 3 * n
        elif w in ("LINES", "VERTICES"):
            n, size = int(words[i + 1]), int(words[i + 2])
            flat = list(map(int, words[i + 3:i + 3 + size]))
            cells, k = [], 0
            while k < size:
                cells.append(flat[k + 1:k + 1 + flat[k]])
                k += flat[k] + 1
            assert len(cells) == n
            out[w.lower()] = cells
            i += 3 + size
        elif w == "POINT_DATA":
            npd = int(words[i + 1])
            i += 2
        elif w == "SCALARS":
            name = words[i + 1]
            assert words[i + 4] == "LOOKUP_TABLE"
            out["point_data"][name] = np.array(words[i + 6:i + 6 + npd], float)
            i += 6 + npd
        elif w == "VECTORS":
            out["point_data"][words[i + 1]] = np.array(words[i + 3:i + 3 + 3 * npd],
                                                       float).reshape(npd, 3)
            i += 3 + 3 * npd
        else:
            raise AssertionError(f"unexpected token {w!r}")
    return out


def test_vtk_file_parses_back_to_the_same_points(bent, tmp_path):
    p, r = bent
    f = hc.export_vtk(r, tmp_path / "robot.vtk", problem=p)
    v = _read_vtk(f.read_text())
    cl, balls = r.centerline[:, 1:], r.balls
    nc = len(cl)
    assert np.array_equal(v["points"], np.vstack([cl, balls]))  # repr round trip: exact
    assert v["lines"][0] == list(range(nc))
    assert v["vertices"] == [[nc + k] for k in range(len(balls))]
    rad = v["point_data"]["radius"]
    assert np.all(rad[:nc] == p.tube.outer_diameter / 2)
    assert np.all(rad[nc:] == p.chain.ball_diameter / 2)
    kind = v["point_data"]["kind"]
    assert list(kind[nc:]) == [1] * p.chain.inside_balls + [2] * p.chain.extended_balls
    assert np.allclose(v["point_data"]["dipole"][nc:], r.dipoles)
    assert np.allclose(v["point_data"]["arc_length"][:nc], r.centerline[:, 0])
    # without the problem: the ball radius from the spacing of touching balls (the two inside
    # balls sit on the bent tube: their chord is a little shorter)
    v2 = _read_vtk(hc.export_vtk(r.data, tmp_path / "bare.vtk").read_text())
    assert v2["point_data"]["radius"][nc:] == pytest.approx(p.chain.ball_diameter / 2, rel=1e-9)
    with pytest.raises(hc.ProblemError, match=r"\.vtk"):
        hc.export_vtk(r, tmp_path / "robot.txt")


def test_html_view_holds_the_data_and_renders(bent, tmp_path):
    pytest.importorskip("plotly")
    p, r = bent
    f = hc.export_html(r, p, tmp_path / "robot.html")
    html = f.read_text()
    m = re.search(r'<script type="application/json" id="hybrid-casadi-result">(.*?)</script>',
                  html, re.S)
    assert m and json.loads(m.group(1).replace("<\\/", "</")) == json.loads(r.to_json())
    tip_mm = np.round(r.balls[-1] * 1e3, 6)
    for c in tip_mm:  # the distal ball's centre, mm, as plain numbers in the plot's data
        assert re.search(rf"[\[,]{re.escape(repr(float(c)))}[,\]]", html), c
    assert "x [mm] (up)" in html and "external magnet" in html
    chromium = shutil.which("chromium") or ("/usr/bin/chromium" if
                                             shutil.os.path.exists("/usr/bin/chromium") else None)
    if chromium is None:
        pytest.skip("no chromium on this machine: the HTML is not rendered headless")
    shot = tmp_path / "shot.png"
    res = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                          f"--screenshot={shot}", "--window-size=900,700",
                          "--virtual-time-budget=8000", f.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 10_000, res.stderr[-2000:]


def test_html_without_plotly_is_one_line(bent, tmp_path, monkeypatch):
    p, r = bent
    monkeypatch.setitem(sys.modules, "plotly", None)
    monkeypatch.setitem(sys.modules, "plotly.graph_objects", None)
    with pytest.raises(hc.ProblemError, match=r'hybrid_casadi\[viz\]') as e:
        hc.export_html(r, p, tmp_path / "robot.html")
    assert "\n" not in str(e.value)


def test_forward_export_flag(cli, tmp_path):
    bad = cli("forward", PAPER, "--model", "closed-form", "--export", tmp_path / "r.obj")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and ".vtk" in bad.stderr
    assert bad.stdout == ""  # rejected before the solve
    ok = cli("forward", PAPER, "--model", "closed-form", "--json", "--export", tmp_path / "r.vtk")
    assert ok.returncode == 0, ok.stderr
    v = _read_vtk((tmp_path / "r.vtk").read_text())
    assert np.allclose(v["points"][-1], json.loads(ok.stdout)["tip"])
