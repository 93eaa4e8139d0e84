"""The external magnet's body against the solved robot (`hybrid_casadi.geometry`).

Reference written here: the magnet's cylinder surface sampled densely (mantle, both caps)
in a k-d tree; the distance of a point outside the solid is the distance to its nearest
surface sample (never below the exact distance, above it by at most the sampling's sag),
inside it is minus that; the robot is its ball spheres and the tube as spheres of radius
OD / 2 on a cubic spline through the reported centreline, sampled every 0.05 mm.
"""

from __future__ import annotations

import doctest
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from hybrid_casadi import geometry
from hybrid_casadi.geometry import signed_distance_cylinder
from hybrid_casadi.problem import load_problem
from hybrid_casadi.statics import forward_result

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper.toml"


def surface_samples(centre, axis, radius, length, step):
    """Points on the surface of a closed cylinder, about `step` apart."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    th = np.linspace(0, 2 * np.pi, int(np.ceil(2 * np.pi * radius / step)), endpoint=False)
    z = np.linspace(-length / 2, length / 2, int(np.ceil(length / step)) + 1)
    T, Z = np.meshgrid(th, z)
    mantle = (radius * np.cos(T)[..., None] * e1 + radius * np.sin(T)[..., None] * e2
              + Z[..., None] * a).reshape(-1, 3)
    g = np.arange(-radius, radius + step / 2, step)
    X, Y = np.meshgrid(g, g)
    keep = X**2 + Y**2 <= radius**2
    disc = X[keep][:, None] * e1 + Y[keep][:, None] * e2
    caps = np.concatenate([disc + length / 2 * a, disc - length / 2 * a])
    return np.concatenate([mantle, caps]) + np.asarray(centre, float)


def brute_signed_distance(points, centre, axis, radius, length, step):
    tree = cKDTree(surface_samples(centre, axis, radius, length, step))
    dist, _ = tree.query(np.atleast_2d(points))
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    r = np.atleast_2d(points) - centre
    z = r @ a
    inside = (np.abs(z) <= length / 2) & (np.linalg.norm(r - z[:, None] * a, axis=1) <= radius)
    return np.where(inside, -dist, dist)


def test_doctest():
    assert doctest.testmod(geometry).failed == 0


def test_signed_distance_matches_brute_force():
    rng = np.random.default_rng(3)
    centre, axis, radius, length = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, -0.5]), 0.8, 1.7
    pts = centre + rng.uniform(-1.6, 1.6, size=(600, 3))
    exact = signed_distance_cylinder(pts, centre, axis, radius, length)
    pts, exact = pts[np.abs(exact) > 0.05], exact[np.abs(exact) > 0.05]
    assert (exact < 0).sum() > 20 and (exact > 0).sum() > 200
    step = 0.004
    brute = brute_signed_distance(pts, centre, axis, radius, length, step)
    excess = np.abs(brute) - np.abs(exact)  # the samples are a subset of the surface
    assert np.all(np.sign(brute) == np.sign(exact))
    assert excess.min() > -1e-12
    assert excess.max() < step**2 / (4 * 0.05)
    # vectorised over any leading shape
    assert signed_distance_cylinder(pts.reshape(-1, 1, 3), centre, axis, radius, length).shape == (len(pts), 1)


def robot_samples(res, problem):
    """(centres, radii, labels) of the robot's spheres, the tube on a spline every 0.05 mm."""
    c = np.asarray(res["centerline"])
    spline = CubicSpline(c[:, 0], c[:, 1:])
    s = np.linspace(0.0, problem.tube.length, int(problem.tube.length / 5e-5) + 1)
    centres = [spline(s)]
    radii = [np.full(len(s), problem.tube.outer_diameter / 2)]
    labels = [f"tube at s = {x:.4g} m" for x in s]
    if "balls" in res:
        centres.append(np.asarray(res["balls"]))
        radii.append(np.full(len(res["balls"]), problem.chain.ball_diameter / 2))
        labels += [f"ball {i}" for i in range(len(res["balls"]))]
    return np.concatenate(centres), np.concatenate(radii), labels


def brute_clearance(res, problem, step):
    m = problem.magnet
    centres, radii, labels = robot_samples(res, problem)
    sd = brute_signed_distance(centres, np.asarray(m.position), np.asarray(m.direction),
                               m.diameter / 2, m.length, step) - radii
    i = int(np.argmin(sd))
    return float(sd[i]), labels[i]


def test_bent_robot_overlapping_the_magnet_fails():
    """A small magnet beside the chain of the tube bent by 13.7 N: the straight robot is
    clear of it (the problem loads), the solved one runs into it."""
    sets = ["tube.tendons.0.tension=13.734", "magnet.remanence=0.0", "magnet.diameter=0.02",
            "magnet.length=0.01", "magnet.position=[0.0757, -0.0409, 0.0652]", "magnet.direction=[0, 0, 1]"]
    prob = load_problem(PAPER, sets)
    straight = load_problem(PAPER, [s for s in sets if "tension" not in s])
    straight_res = forward_result(straight, "coupled")
    assert straight_res["status"] == "solved" and straight_res["magnet_clearance"] > 0.01
    res = forward_result(prob, "coupled")
    assert res["status"] == "failed"
    clearance, where = brute_clearance(res, prob, 3e-5)
    print(f"\noverlap: {res['magnet_clearance'] * 1e3:.4f} mm (brute force {clearance * 1e3:.4f} mm, {where});"
          f" reason: {res['reason']}")
    assert res["magnet_clearance"] < -5e-4
    assert abs(res["magnet_clearance"] - clearance) < 2e-6
    m = re.search(r"overlaps the robot by ([0-9.]+) mm \((ball \d+|tube at s = [0-9.e-]+ m)\)", res["reason"])
    assert m, res["reason"]
    assert abs(float(m.group(1)) + res["magnet_clearance"] * 1e3) < 1e-3
    assert m.group(2) == where == "ball 9"
    assert res["solver"]["status"] == "Solve_Succeeded"  # the mechanics solved; the geometry fails it


@pytest.mark.parametrize("sets,nearest", [
    ([], "ball 9"),  # the paper's magnet 150 mm beyond the straight tip, the tube bent by 3.9 N
    (["chain.total_balls=0", "magnet.position=[0.0, 0.07, 0.05]"], "tube"),  # a tube beside it
])
def test_clear_robot_has_the_brute_force_clearance(sets, nearest):
    prob = load_problem(PAPER, ["tube.tendons.0.tension=3.924", *sets])
    res = forward_result(prob, "coupled")
    assert res["status"] == "solved", res.get("reason")
    clearance, where = brute_clearance(res, prob, 2e-4)
    print(f"\nclearance {res['magnet_clearance'] * 1e3:.5f} mm, brute force {clearance * 1e3:.5f} mm ({where})")
    assert res["magnet_clearance"] > 0.005
    assert where.startswith(nearest)
    assert abs(res["magnet_clearance"] - clearance) < 2e-6


def test_no_magnet_no_clearance():
    prob = replace(load_problem(PAPER, ["chain.total_balls=0"]), magnet=None)
    assert forward_result(prob, "coupled")["magnet_clearance"] is None
