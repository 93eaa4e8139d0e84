"""Geometry of the external magnet against the solved robot (clearance, overlap).

The external magnet is a solid cylinder whose axis is its dipole direction
(`params.Magnet`). The solved robot is a union of spheres: every ball (radius d/2) and
the tube swept as spheres of radius OD/2 along its centreline, densified between the
collocation nodes (cubic Hermite in the node tangents) so that no gap between two nodes
hides an overlap. The clearance is the least signed distance from the magnet's body to
those spheres: positive when clear, negative (minus the penetration depth) when they
overlap. For a sphere of centre c and radius r and a convex body K the signed distance
sd_K(c) - r is exact in both cases (distance, or the least translation that separates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Spacing of the tube's spheres along the centreline, as a fraction of their radius: two
# spheres of radius R a distance delta apart leave a dip of delta^2 / (8 R) between them
# (0.05 R: 3e-4 R, under 1 micrometre for the paper's 6 mm tube).
TUBE_SPACING = 0.05
MAX_POINTS_PER_INTERVAL = 10_000  # a failed, diverged solve can have km-long intervals


def signed_distance_cylinder(points, centre, axis, radius: float, length: float) -> np.ndarray:
    """Signed Euclidean distance from points to a finite solid circular cylinder.

    With r = p - c, z = r . a and rho = |r - z a|, let dz = |z| - length / 2 and
    dr = rho - radius; then (the exact distance of a capped cylinder)

        sd(p) = |(max(dz, 0), max(dr, 0))| + min(max(dz, dr), 0),

    positive outside, negative inside (minus the distance to the surface), zero on it.

    Parameters
    ----------
    points : array_like, shape (..., 3)
        Query points, m.
    centre : array_like, shape (3,)
        Centre of the cylinder, m.
    axis : array_like, shape (3,)
        Direction of its axis (normalised here).
    radius : float
        Radius, m (diameter / 2).
    length : float
        Length along the axis, m.

    Returns
    -------
    numpy.ndarray, shape (...)
        Signed distances, m.

    Examples
    --------
    A unit-radius cylinder of length 2 along z: its centre (1 inside), a point beyond a
    cap, one beside the mantle, one beyond the rim (sqrt(3^2 + 1^2)):

    >>> d = signed_distance_cylinder([[0, 0, 0], [0, 0, 2], [3, 0, 0], [2, 0, 4]],
    ...                              [0, 0, 0], [0, 0, 1], 1.0, 2.0)
    >>> d.round(6).tolist()
    [-1.0, 1.0, 2.0, 3.162278]
    """
    p = np.asarray(points, dtype=float)
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    r = p - np.asarray(centre, dtype=float)
    z = r @ a
    rho = np.linalg.norm(r - z[..., None] * a, axis=-1)
    dz = np.abs(z) - 0.5 * length
    dr = rho - radius
    outside = np.hypot(np.maximum(dz, 0.0), np.maximum(dr, 0.0))
    return outside + np.minimum(np.maximum(dz, dr), 0.0)


def hermite_centreline(s, positions, tangents, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points along a centreline given at nodes, at most `spacing` apart (chord).

    Each interval is a cubic Hermite curve through its end nodes with the unit tangents
    scaled by the chord |p_{j+1} - p_j|; returns the points (m, 3) and their arc-length
    parameter s (m, linear in the Hermite parameter inside each interval).
    """
    s = np.asarray(s, dtype=float)
    P = np.asarray(positions, dtype=float)
    T = np.asarray(tangents, dtype=float)
    pts, ss = [P[:1]], [s[:1]]
    for j in range(len(s) - 1):
        chord = float(np.linalg.norm(P[j + 1] - P[j]))
        m = max(1, min(math.ceil(chord / spacing), MAX_POINTS_PER_INTERVAL))  # a diverged solve: bounded
        u = np.linspace(0.0, 1.0, m + 1)[1:, None]
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        pts.append(h00 * P[j] + h10 * chord * T[j] + h01 * P[j + 1] + h11 * chord * T[j + 1])
        ss.append(s[j] + u[:, 0] * (s[j + 1] - s[j]))
    return np.concatenate(pts), np.concatenate(ss)


@dataclass(frozen=True)
class Clearance:
    """The least signed distance from the magnet to the robot, and where it occurs."""

    distance: float  # m; negative: overlap depth
    body: str        # "ball i" or "tube"
    s: float | None = None  # m, arc length of the tube's nearest sphere (tube only)
    index: int | None = None  # ball index (proximal first), balls only

    def where(self) -> str:
        return f"ball {self.index}" if self.body == "ball" else f"tube at s = {self.s:.4g} m"


def magnet_clearance(magnet, tube_s, tube_positions, tube_tangents, outer_diameter: float,
                     balls=None, ball_diameter: float = 0.0) -> Clearance:
    """Signed clearance between the magnet's cylinder and the solved robot.

    Parameters
    ----------
    magnet : params.Magnet
        Its position, direction (the cylinder's axis), diameter and length.
    tube_s, tube_positions, tube_tangents : array_like
        Node arc lengths (n,), centreline points (n, 3) and unit tangents (n, 3), m.
    outer_diameter : float
        The tube's outer diameter, m (its spheres have radius OD / 2).
    balls : array_like, shape (k, 3), optional
        Ball centres, m (spheres of radius ball_diameter / 2).

    Returns
    -------
    Clearance
        The least signed distance (m, negative when they overlap) and the nearest body.
    """
    centre, axis = np.asarray(magnet.position, float), np.asarray(magnet.direction, float)
    radius = 0.5 * outer_diameter
    pts, ss = hermite_centreline(tube_s, tube_positions, tube_tangents, TUBE_SPACING * radius)
    sd = signed_distance_cylinder(pts, centre, axis, 0.5 * magnet.diameter, magnet.length) - radius
    j = int(np.argmin(sd))
    best = Clearance(float(sd[j]), "tube", s=float(ss[j]))
    if balls is not None and len(balls):
        sb = signed_distance_cylinder(np.asarray(balls, float), centre, axis, 0.5 * magnet.diameter,
                                      magnet.length) - 0.5 * ball_diameter
        i = int(np.argmin(sb))
        if sb[i] < best.distance:
            best = Clearance(float(sb[i]), "ball", index=i)
    return best
