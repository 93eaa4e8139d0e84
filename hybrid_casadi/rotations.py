"""Unit-quaternion helpers, q = (w, x, y, z), for CasADi expressions and numpy arrays."""

from __future__ import annotations

import casadi as ca
import numpy as np


def quat_mul(a, b):
    """Hamilton product a * b (CasADi)."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return ca.vertcat(
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_derivative(q, u):
    """dq/ds = 1/2 q * (0, u): the quaternion form of R' = R [u]x (body-frame angular strain u)."""
    return 0.5 * quat_mul(q, ca.vertcat(0, u[0], u[1], u[2]))


def quat_to_rot(q):
    """Rotation matrix of a unit quaternion (CasADi); columns are the body axes in the world."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_to_rot_np(q: np.ndarray, normalize: bool = True) -> np.ndarray:
    """Rotation matrices of (..., 4) quaternions (normalised first unless `normalize` is
    False: then the matrix is the one the NLP uses, orthonormal only if |q| = 1)."""
    q = np.asarray(q, dtype=float)
    if normalize:
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def rot_to_quat_np(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0 branch where possible) of a rotation matrix (Shepperd's method)."""
    r = np.asarray(r, dtype=float)
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def rot_z_np(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def expm_twist_np(u: np.ndarray, v: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact pose after arc length s of a rod with constant body strains (u, v):
    R = exp(s [u]x) (Rodrigues), p = (s I + (1 - cos t)/|u|^2 [u]x + (t - sin t)/|u|^3 [u]x^2) v,
    t = s |u| (series near |u| = 0)."""
    w = np.linalg.norm(u)
    U = skew_np(u)
    t = s * w
    if t < 1e-6:
        a, b = s - s * t**2 / 6, s**2 / 2 - s**2 * t**2 / 24
        c = s**3 / 6 - s**3 * t**2 / 120
        R = np.eye(3) + s * U + 0.5 * s**2 * U @ U
    else:
        a, b, c = np.sin(t) / w, (1 - np.cos(t)) / w**2, (t - np.sin(t)) / w**3
        R = np.eye(3) + a * U + b * U @ U
    p = (s * np.eye(3) + b * U + c * U @ U) @ v
    return R, p


def skew_np(u: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
