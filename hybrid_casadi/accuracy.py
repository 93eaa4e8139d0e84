"""Discretisation error estimate of a collocated tube solution (docs/accuracy.md).

The tube NLP (`hybrid_casadi.tube`) integrates the kinematics p' = R v, R' = R [u]x on
each interval with two-stage Gauss-Legendre collocation (order 4), the strains living at
the two Gauss points. The estimate re-integrates every interval's kinematics from the
solved node state with the solved strains, interpolated linearly in s through the two
Gauss points (the collocation's own strain polynomial), by a much more accurate method:
M substeps of the fourth-order Magnus integrator on SE(3) with the exact exponential
(exact for piecewise-constant strains, local error O((h/M)^5) otherwise). The interval's
defect is the gap between the re-integrated end pose and the solved next node,

    dp_j = p_j^exact(s_{j+1}) - p_{j+1},    dθ_j = log(R_j^exact(s_{j+1}) R_{j+1}^T)   (world frame),

and each defect moves the rest of the rod rigidly (the distal strains held), so the tip
moves by

    δp_tip ≈ sum_j [ dp_j + dθ_j x (p_tip - p_{j+1}) ].

The estimate is |δp_tip| (m). It is cheap (numpy, vectorised over the intervals) and
validated against refined solutions in tests/test_discretisation.py.
"""

from __future__ import annotations

import math

import numpy as np

from .rotations import quat_to_rot_np
from .tube import GAUSS_C

MAGNUS_SUBSTEPS = 4
_SQRT3_12 = math.sqrt(3.0) / 12.0


def _skew(w: np.ndarray) -> np.ndarray:
    """(n, 3) -> (n, 3, 3) cross-product matrices."""
    z = np.zeros(w.shape[0])
    return np.stack([np.stack([z, -w[:, 2], w[:, 1]], -1),
                     np.stack([w[:, 2], z, -w[:, 0]], -1),
                     np.stack([-w[:, 1], w[:, 0], z], -1)], -2)


def _exp_se3(w: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact SE(3) exponential of the twists (nu, w) (n, 3 each): (R (n,3,3), p (n,3)).

    R = I + a [w] + b [w]^2, p = (I + b [w] + c [w]^2) nu with t = |w|,
    a = sin t / t, b = (1 - cos t) / t^2, c = (t - sin t) / t^3 (series for small t).
    """
    t = np.linalg.norm(w, axis=1)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    t2 = t * t
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(ts)) / ts**2)
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (ts - np.sin(ts)) / ts**3)
    W = _skew(w)
    W2 = W @ W
    eye = np.eye(3)
    R = eye + a[:, None, None] * W + b[:, None, None] * W2
    V = eye + b[:, None, None] * W + c[:, None, None] * W2
    return R, np.einsum("nij,nj->ni", V, nu)


def _log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors of (n, 3, 3) rotations (accurate near the identity)."""
    cos_t = (np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0
    vee = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], -1)
    s = np.linalg.norm(vee, axis=1)  # sin t
    t = np.arctan2(s, cos_t)
    factor = np.where(s < 1e-300, 1.0, t / np.maximum(s, 1e-300))
    return factor[:, None] * vee


def tip_error_estimate(node_p: np.ndarray, node_q: np.ndarray, stage_w: np.ndarray,
                       nodes_s: np.ndarray, length: float, substeps: int = MAGNUS_SUBSTEPS) -> float:
    """Estimated tip position error (m) of a collocated tube solution (module docstring).

    Parameters
    ----------
    node_p : (3, N + 1) node positions (m), node 0 the base.
    node_q : (4, N + 1) node quaternions.
    stage_w : (6, 2N) strains at the Gauss points, (v, u L) as in the NLP's ``tube_W``.
    nodes_s : (N + 1,) node arc lengths (m).
    length : tube length L (m), the scale of the stored angular strains.
    substeps : Magnus substeps per interval.
    """
    n = len(nodes_s) - 1
    h = np.diff(nodes_s)  # (n,)
    w = np.asarray(stage_w, float).reshape(6, n, 2)  # component, interval, stage
    v1, v2 = w[:3, :, 0].T, w[:3, :, 1].T
    u1, u2 = w[3:, :, 0].T / length, w[3:, :, 1].T / length
    c1, c2 = GAUSS_C
    Rs = quat_to_rot_np(np.asarray(node_q, float).T)  # (n+1, 3, 3)
    P = np.asarray(node_p, float).T  # (n+1, 3)
    R, p = Rs[:-1].copy(), P[:-1].copy()

    def strain(c):  # the collocation's linear strain polynomial at fraction c of the interval
        lam = (c - c1) / (c2 - c1)
        return v1 + lam * (v2 - v1), u1 + lam * (u2 - u1)

    hm = (h / substeps)[:, None]
    for k in range(substeps):
        va, ua = strain((k + c1) / substeps)
        vb, ub = strain((k + c2) / substeps)
        # fourth-order Magnus for g' = g xi (body twist xi = (v, u)):
        # Omega = hm/2 (xi_a + xi_b) + sqrt(3)/12 hm^2 [xi_a, xi_b], se(3) bracket
        w_om = 0.5 * hm * (ua + ub) + _SQRT3_12 * hm**2 * np.cross(ua, ub)
        nu_om = 0.5 * hm * (va + vb) + _SQRT3_12 * hm**2 * (np.cross(ua, vb) - np.cross(ub, va))
        dR, dp = _exp_se3(w_om, nu_om)
        p = p + np.einsum("nij,nj->ni", R, dp)
        R = R @ dR
    dp = p - P[1:]
    dth = _log_so3(R @ np.transpose(Rs[1:], (0, 2, 1)))
    tip = P[-1]
    delta = dp.sum(0) + np.cross(dth, tip - P[1:]).sum(0)
    return float(np.linalg.norm(delta))
