"""Closed-form kinematics and dexterous workspace (paper sections III and IV, NOTES 2, 4, 5).

The model makes the paper's two simplifications: the tendon-actuated tube is a constant
curvature arc of fixed length (the tendon acts as a pure tip moment F d_t/2), and the
extended part of the ball chain is a straight segment along the field direction.

Conventions (NOTES 4): world frame, tube base at ``base``, straight tube along +z, tendon
side +x. ``phi`` is the rotation of the whole robot about world z, ``theta_t`` the tendon's
angle about body z from body x, which sets the bending plane. With the bending angle
k = kappa l (kappa = F offset / EI)::

    w  = (l / k) (1 - cos k, 0, sin k)          (l, the tube length; w -> (0, 0, l) as k -> 0)
    p  = base + rot_z(phi + theta_t) w           tube tip
    R  = rot_z(phi + theta_t) rot_y(k) rot_z(-theta_t)
    tip = p + l_c omega                          chain tip (distal ball centre)

omega is the unit chain direction: the unit field of the external magnet at the tube tip
for the default ``polarity = "distal"`` (the paper's omega = B^); for ``"proximal"`` the
column's dipoles point back along the chain, so a chain whose dipoles align with B points
along -B^ (NOTES 5, mirror-image branch). l_c is the extended length, n d for n extended
balls of diameter d; inverse kinematics treats it as a continuous unknown in (0, n d]
(the chain is telescoping, the tube length fixed).

Layout (magpylib style): vectorised numpy kernels that broadcast over arrays of
configurations and never loop over them in Python, plus thin wrappers that take a
``hybrid_casadi.params.Problem`` and return the plain-JSON objects of INTERFACE.md
(``forward_result``, ``ik_result``, ``workspace_result``).

Modelling limits of the closed form (also stated in the results' ``warnings``): precurvature,
gravity, point loads and the chain's reaction on the tube are ignored; the external field
is always the point-dipole model (``magnet.field = "exact"`` is not used here); with several
tendons the forward kinematics superposes their tip moments, the inverse uses tendon 0 only.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from .field import dipole_field

K_PEAK = 2.331122370414423
"""Bending angle (rad) where the lateral tip offset l (1 - cos k) / k peaks (k sin k = 1 - cos k).

Beyond it the lateral offset decreases again, so k would be ambiguous from p_ix (NOTES 5)."""

# reason codes of `inverse_kinematics`
OK, TOO_FAR, DIRECTION_OUT_OF_RANGE, NO_CHAIN_LENGTH, BAD_DIRECTION = 0, 1, 2, 3, 4
REASONS = {
    OK: None,
    TOO_FAR: "goal too far from the axis: r > r_d + n d (paper section III-B)",
    DIRECTION_OUT_OF_RANGE: "approach direction out of range: alpha_g > alpha_M(r) or "
                            "beta_g > beta_M(r) (paper section IV bound)",
    NO_CHAIN_LENGTH: "no chain length l_c in (0, n d] puts the fixed-length tube tip at "
                     "p_g - l_c v_g with bending angle k in [0, k_max]",
    BAD_DIRECTION: "approach direction has zero length",
}


# --------------------------------------------------------------------------- helpers
def _as(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _unit(v) -> np.ndarray:
    v = _as(v)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def rot_z(angle) -> np.ndarray:
    """Rotation matrices about z, shape (..., 3, 3)."""
    a = _as(angle)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)]
    return np.stack(rows, -2)


def rot_y(angle) -> np.ndarray:
    """Rotation matrices about y, shape (..., 3, 3)."""
    a = _as(angle)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)]
    return np.stack(rows, -2)


def _arc_factors(k):
    """((1 - cos k)/k, sin k / k), smooth through k = 0 (half-angle form, no cancellation)."""
    h = 0.5 * k
    sh, ch = np.sin(h), np.cos(h)
    sinc = np.divide(sh, h, out=np.ones_like(sh), where=h != 0)
    return sh * sinc, ch * sinc


# --------------------------------------------------------------------------- tube
def bending_angle(tension, length, offset, bending_stiffness) -> np.ndarray:
    """Total bending angle k = kappa l, kappa = F offset / EI (tendon as a pure tip moment), rad."""
    return _as(tension) * offset * length / bending_stiffness


def tension_for_angle(k, length, offset, bending_stiffness) -> np.ndarray:
    """Inverse of `bending_angle`: F = EI k / (offset l), N.

    Equals the paper's (NOTES 2) F = 2 EI (1 - cos k) / (d_t p_ix) with d_t = 2 offset and
    p_ix = l (1 - cos k) / k the in-plane lateral tip coordinate.
    """
    return _as(k) * bending_stiffness / (offset * length)


def arc_points(s, k_per_length, psi, base=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Points of a constant-curvature arc at arc lengths s, (..., 3).

    k_per_length : curvature kappa (1/m); psi = phi + theta_t : the bending plane's angle
    about world z. All arguments broadcast.
    """
    s, kap, psi = np.broadcast_arrays(_as(s), _as(k_per_length), _as(psi))
    a, b = _arc_factors(kap * s)
    lat = s * a
    return _as(base) + np.stack([np.cos(psi) * lat, np.sin(psi) * lat, s * b], -1)


def arc_tangents(s, k_per_length, psi) -> np.ndarray:
    """Unit tangents of the arc at arc lengths s, (..., 3)."""
    s, kap, psi = np.broadcast_arrays(_as(s), _as(k_per_length), _as(psi))
    th = kap * s
    return np.stack([np.cos(psi) * np.sin(th), np.sin(psi) * np.sin(th), np.cos(th)], -1)


def tube_frame(k, phi, theta_t) -> np.ndarray:
    """Tip frame R = rot_z(phi + theta_t) rot_y(k) rot_z(-theta_t), (..., 3, 3)."""
    k, phi, theta_t = np.broadcast_arrays(_as(k), _as(phi), _as(theta_t))
    return rot_z(phi + theta_t) @ rot_y(k) @ rot_z(-theta_t)


def tube_tip_cc(tension, phi, theta_t, length, offset, bending_stiffness,
                base=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Constant-curvature tube tip: position p (..., 3) and frame R (..., 3, 3).

    tension (N), phi (rad), theta_t (rad) broadcast; length (m), offset (m, d_t / 2) and
    bending_stiffness (EI, N m^2) are scalars; base (3,) m.
    """
    k = bending_angle(tension, length, offset, bending_stiffness)
    k, phi, theta_t = np.broadcast_arrays(k, _as(phi), _as(theta_t))
    p = arc_points(length, k / length, phi + theta_t, base)
    return p, tube_frame(k, phi, theta_t)


_BLOCK = 8192
"""Configurations per block of `forward_kinematics` (keeps the temporaries in cache)."""


def _fk_block(t, phi, b, c, out, c_k, theta_t, length, polarity_sign, base):
    """Chain tips of one block (flat 1-D inputs, b (m, 3)) written into out (m, 3)."""
    h = t * (0.5 * c_k)                      # half the bending angle
    sh = np.sin(h)
    ch = np.cos(h)
    sinc = np.divide(sh, h, out=np.ones_like(h), where=h != 0)
    sinc *= length                           # l sin(h) / h
    sh *= sinc                               # lateral:  l (1 - cos k) / k
    ch *= sinc                               # axial:    l sin k / k
    psi = phi + theta_t
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    scale = bx * bx
    scale += by * by
    scale += bz * bz
    np.sqrt(scale, out=scale)
    np.divide(c, scale, out=scale)
    if polarity_sign != 1.0:
        scale *= polarity_sign
    x = np.cos(psi)
    x *= sh
    x += base[0]
    out[:, 0] = x
    np.multiply(scale, bx, out=x)
    out[:, 0] += x
    y = np.sin(psi, out=psi)
    y *= sh
    y += base[1]
    out[:, 1] = y
    np.multiply(scale, by, out=y)
    out[:, 1] += y
    ch += base[2]
    out[:, 2] = ch
    np.multiply(scale, bz, out=ch)
    out[:, 2] += ch


def forward_kinematics(tension, phi, field_direction, *, theta_t, length, offset,
                       bending_stiffness, chain_length, base=(0.0, 0.0, 0.0),
                       polarity_sign=1.0, threads=None) -> np.ndarray:
    """Chain tip (distal ball centre) of the closed-form hybrid model, (..., 3), m.

    tension (...) N, phi (...) rad, field_direction (..., 3) (normalised here; the chain
    direction is polarity_sign * B^), chain_length (...) m (n d for n extended balls; 0 for
    a tube alone); they broadcast. theta_t (rad), length (m), offset (m), bending_stiffness
    (N m^2) are scalars. Vectorised numpy over blocks of `_BLOCK` configurations (no Python
    loop over configurations); large inputs use a thread per core (numpy releases the GIL),
    ``threads=1`` turns that off.
    """
    b = _as(field_direction)
    shape = np.broadcast_shapes(np.shape(tension), np.shape(phi), b.shape[:-1],
                                np.shape(chain_length))
    m = math.prod(shape)

    def flat(x):
        return np.ascontiguousarray(np.broadcast_to(_as(x), shape)).reshape(-1)

    t, p, c = flat(tension), flat(phi), flat(chain_length)
    b = np.ascontiguousarray(np.broadcast_to(b, shape + (3,))).reshape(-1, 3)
    out = np.empty((m, 3))
    args = (offset * length / bending_stiffness, float(theta_t), float(length),
            float(polarity_sign), _as(base))
    starts = range(0, m, _BLOCK)

    def work(i):
        j = min(i + _BLOCK, m)
        _fk_block(t[i:j], p[i:j], b[i:j], c[i:j], out[i:j], *args)

    n_threads = (os.cpu_count() or 1) if threads is None else threads
    if n_threads > 1 and m >= 8 * _BLOCK:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(work, starts))
    else:
        for i in starts:
            work(i)
    return out.reshape(shape + (3,))


def field_direction_at(points, magnet_position, magnet_moment) -> np.ndarray:
    """Unit dipole field direction of the external magnet at points (..., 3)."""
    return _unit(dipole_field(_as(points) - _as(magnet_position), magnet_moment))


# --------------------------------------------------------------------------- workspace
def k_max(length, offset, bending_stiffness, max_tension) -> float:
    """Largest usable bending angle: min(K_PEAK, max_tension offset l / EI), rad."""
    return float(min(K_PEAK, max_tension * offset * length / bending_stiffness))


def dexterous_radius(length, offset, bending_stiffness, max_tension) -> float:
    """r_d of section IV, m.

    The radius of curvature of the tube when its tip is deflected by pi/2 (r_d = 2 l / pi),
    if max_tension reaches k >= pi/2; otherwise the largest radial deflection
    l (1 - cos k_max) / k_max (the tube's reach at the largest tension). With k_max > pi/2 the
    tube reaches up to l (1 - cos k)/k at k = min(k_max, 2.331) (up to 0.724 l), beyond r_d:
    r_d is the paper's definition, not the tube's full reach.
    """
    k = max_tension * offset * length / bending_stiffness
    if k >= 0.5 * math.pi:
        return 2.0 * length / math.pi
    if k <= 0.0:
        return 0.0
    return length * (1.0 - math.cos(k)) / k


def workspace_angles(r, r_d, n, d_c, telescoping=False) -> tuple[np.ndarray, np.ndarray]:
    """Approach-angle ranges alpha_M(r) (side view, x-z) and beta_M(r) (front view, x-y), rad.

    r : radial distance of the tip (distal ball centre) from the tube axis, m (broadcasts);
    r_d : `dexterous_radius`; n : extended balls; d_c : ball diameter (m). The paper's
    statement (section IV, NOTES 2 and 5):

    * r < r_d - d_c: 2 pi (full dexterity). The paper states the band as d_c < r < r_d - d_c
      and is silent for r <= d_c; we also give 2 pi there (close to the axis the chain can
      point anywhere in the free-space model; the paper's lower edge d_c is not a
      geometric limit of the model, which ignores the tube as an obstacle).
    * r_d - d_c <= r <= r_d: pi (the chain cannot point back towards the axis).
    * r > r_d: alpha_M = 2 acos((r - r_d) / (n d_c)) (right triangle, side view) and
      beta_M = 2 acos(-(r_d^2 - r^2 - n^2 d_c^2) / (2 r n d_c)) (law of cosines, front view),
      the acos arguments clamped to [-1, 1], so both are 0 for r >= r_d + n d_c.

    These are bounds, not exact sets: the thresholds r_d - d_c and r_d use one ball diameter
    where the same geometry suggests r_d - n d_c (NOTES 5); the r > r_d formulas assume the
    tube tip sits on the circle r = r_d, and the 2 pi region assumes the tube tip can be
    placed anywhere, which a fixed-length tube cannot do (its tip lies on a surface). The
    geometric solve of `inverse_kinematics` decides actual reachability.

    beta_M for r > r_d assumes the chain is extended to its full length n d_c. With tube tips
    anywhere in the disc r <= r_d and a telescoping chain of length <= n d_c, the front-view
    range is 2 asin(r_d / r) wherever sqrt(r^2 - r_d^2) <= n d_c (the tangent from the goal to
    the disc is short enough) and the law of cosines only beyond; the paper's beta_M is then
    a lower bound near r_d (it is discontinuous there: pi -> 2 acos(n d_c / (2 r_d))).
    ``telescoping=True`` returns that range instead (alpha_M is the same in both readings).
    """
    r = _as(r)
    nd = n * d_c
    alpha = np.where(r < r_d - d_c, 2.0 * math.pi, math.pi)
    beta = alpha.copy()
    far = r > r_d
    if nd > 0:
        with np.errstate(divide="ignore", invalid="ignore"):
            ca = np.clip((r - r_d) / nd, -1.0, 1.0)
            cb = np.clip(-(r_d**2 - r**2 - nd**2) / (2.0 * r * nd), -1.0, 1.0)
        alpha = np.where(far, 2.0 * np.arccos(ca), alpha)
        beta = np.where(far, 2.0 * np.arccos(cb), beta)
        if telescoping:
            with np.errstate(divide="ignore", invalid="ignore"):
                tangent = np.sqrt(np.maximum(r**2 - r_d**2, 0.0)) <= nd
                b_tan = 2.0 * np.arcsin(np.clip(r_d / r, -1.0, 1.0))
            beta = np.where(far & tangent, b_tan, beta)
    else:
        alpha = np.where(far, 0.0, alpha)
        beta = np.where(far, 0.0, beta)
    return alpha, beta


def approach_angles(position, direction, base=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Goal approach angles (alpha_g, beta_g), rad, comparable with `workspace_angles`.

    In the goal's cylindrical frame (e_r outward radial from the tube axis, e_t tangential,
    e_z): alpha_g = 2 |atan2(v.e_z, v.e_r)| (side view, the plane of e_r and e_z) and
    beta_g = 2 |atan2(v.e_t, v.e_r)| (front view), i.e. twice the angle of the approach
    direction from the outward radial direction in each view, so that alpha_g <= alpha_M
    means v lies inside the cone of half-angle alpha_M / 2 about e_r. (The paper's
    arctan(v.e2 / |v x e2|) is ambiguous about the frame; this is the reading under which its
    alpha_M / beta_M triangles make sense.) On the axis (r = 0), e_r = x is used.
    """
    q = _as(position) - _as(base)
    v = _as(direction)
    rxy = np.hypot(q[..., 0], q[..., 1])
    cx = np.divide(q[..., 0], rxy, out=np.ones_like(rxy), where=rxy > 0)
    cy = np.divide(q[..., 1], rxy, out=np.zeros_like(rxy), where=rxy > 0)
    vr = v[..., 0] * cx + v[..., 1] * cy
    vt = -v[..., 0] * cy + v[..., 1] * cx
    return 2.0 * np.abs(np.arctan2(v[..., 2], vr)), 2.0 * np.abs(np.arctan2(vt, vr))


def line_cylinder_roots(position, direction, radius) -> tuple[np.ndarray, np.ndarray]:
    """Roots s_- <= s_+ of |p_xy - s v_xy|^2 = radius^2 (NOTES 2's corrected roots).

    s = (p.v -+ sqrt((p.v)^2 - (v.v)(|p_xy|^2 - radius^2))) / (v.v), dot products over x, y.
    |p(s)_xy| <= radius for s in [s_-, s_+]; NaN where the line misses the cylinder;
    (-inf, inf) for a line parallel to the axis inside it.
    """
    p, v = _as(position), _as(direction)
    pv = p[..., 0] * v[..., 0] + p[..., 1] * v[..., 1]
    vv = v[..., 0] ** 2 + v[..., 1] ** 2
    pp = p[..., 0] ** 2 + p[..., 1] ** 2
    disc = pv**2 - vv * (pp - radius**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        lo, hi = (pv - sq) / vv, (pv + sq) / vv
    par = vv == 0
    inside = pp <= radius**2
    lo = np.where(par, np.where(inside, -np.inf, np.nan), lo)
    hi = np.where(par, np.where(inside, np.inf, np.nan), hi)
    return lo, hi


# --------------------------------------------------------------------------- inverse
@dataclass(frozen=True)
class IKSolution:
    """Arrays over the goals (shape of the goals without the last axis).

    tension (N), phi (rad, in (-pi, pi]), chain_direction (unit, = v_g), chain_length (m, the
    s* of the paper), bending_angle k (rad), tube_tip (m), feasible (bool), reason (int code,
    see `REASONS`). Entries of infeasible goals are NaN.
    """

    tension: np.ndarray
    phi: np.ndarray
    chain_direction: np.ndarray
    chain_length: np.ndarray
    bending_angle: np.ndarray
    tube_tip: np.ndarray
    feasible: np.ndarray
    reason: np.ndarray


def _residual(s, q, v, length):
    """g(s) = |p_i| - l sinc(gamma), gamma = polar angle of p_i = q - s v from the z axis.

    A constant-curvature tip with bending angle k lies at distance l sin(k/2)/(k/2) from the
    base, at polar angle k/2 from the axis: g = 0 iff p_i is a tube tip, with k = 2 gamma.
    """
    p = q - s[..., None] * v
    rho = np.hypot(p[..., 0], p[..., 1])
    gam = np.arctan2(rho, p[..., 2])
    sinc = np.divide(np.sin(gam), gam, out=np.ones_like(gam), where=gam != 0)
    return np.sqrt(rho**2 + p[..., 2] ** 2) - length * sinc, gam, p


def _golden_min(f, a, b, iterations=80):
    """Vectorised golden-section search for a minimiser of f on [a, b] (elementwise)."""
    invphi = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = a.copy(), b.copy()
    c, d = b - invphi * (b - a), a + invphi * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        left = fc < fd
        b = np.where(left, d, b)
        a = np.where(left, a, c)
        c_new = np.where(left, b - invphi * (b - a), d)
        d_new = np.where(left, c, a + invphi * (b - a))
        c, d = c_new, d_new
        fc, fd = f(c), f(d)
    return 0.5 * (a + b)


def _brackets(g, sg, residual, tol):
    """Candidate brackets [lo, hi] for the roots of the residual g on (rows, grid points).

    g (t, G+1) holds the residual at the grid sg (G+1,). Three kinds of candidates, each a row
    index ``gi`` with ``lo <= hi``:

    * cells with a sign change (or an exact zero on their right end);
    * grid points with ``|g| <= tol``, as zero-width brackets: a root on a grid point, in
      particular on the end points s = 0 and s = n d (the paper's case of all n balls out),
      whose rounded residual has either sign and so may show no sign change (``tol`` is a
      rounding level, well below the acceptance test, so that a root just beside a grid
      point is bisected instead);
    * local minima of |g| without a sign change next to them, the two end points included
      (there the one neighbour decides): a near-tangent pair of roots, or a double root,
      inside a cell. The extremum xe of g over the neighbouring cells is found by golden
      section (`_golden_min`), and [a, xe], [xe, b], [xe, xe] are returned: if g crosses zero
      there both sides are brackets, if it only touches zero the extremum is the root.

    ``residual(x, rows)`` evaluates g at x for the given rows. Candidates without a root are
    rejected later by the residual test of `inverse_kinematics`.
    """
    t, npts = g.shape
    neg = np.signbit(g)
    a = np.abs(g)
    change = (neg[:, :-1] != neg[:, 1:]) | (g[:, 1:] == 0)
    gi, cj = np.nonzero(change)
    lo, hi = [sg[cj]], [sg[cj + 1]]
    gz, jz = np.nonzero(a <= tol)
    gis = [gi, gz]
    lo.append(sg[jz])
    hi.append(sg[jz])
    big = np.full((t, 1), np.inf)
    a_left = np.concatenate([big, a[:, :-1]], axis=1)
    a_right = np.concatenate([a[:, 1:], big], axis=1)
    n_left = np.concatenate([neg[:, :1], neg[:, :-1]], axis=1)
    n_right = np.concatenate([neg[:, 1:], neg[:, -1:]], axis=1)
    is_min = (a <= a_left) & (a <= a_right) & (n_left == neg) & (n_right == neg)
    gm, jm = np.nonzero(is_min)
    if gm.size:
        left = sg[np.maximum(jm - 1, 0)]
        right = sg[np.minimum(jm + 1, npts - 1)]
        sgn = np.where(neg[gm, jm], -1.0, 1.0)
        xe = _golden_min(lambda x: sgn * residual(x, gm), left, right)
        gis += [gm, gm, gm]
        lo += [left, xe, xe]
        hi += [xe, right, xe]
    return np.concatenate(gis), np.concatenate(lo), np.concatenate(hi)


def inverse_kinematics(goal, direction, *, theta_t, length, offset, bending_stiffness,
                       max_tension, n, ball_diameter, base=(0.0, 0.0, 0.0),
                       paper_checks=True, prefer="tension", grid=128) -> IKSolution:
    """Closed-form inverse kinematics (paper III-B with NOTES 2), vectorised over goals.

    goal (..., 3) m: distal ball centre; direction (..., 3): approach direction v_g (normalised
    here), which is also the chain direction. Unknowns: the bending angle k in [0, k_max]
    (k_max = min(2.331, max_tension offset l / EI)), the extended chain length
    s* in (0, n d], and phi. The fixed-length tube tip must be exactly p_i = p_g - s* v_g,
    i.e. (radial and axial conditions) |p_i,xy| = l (1 - cos k)/k and p_i,z = l sin k / k.
    Both reduce to one scalar equation in s (see `_residual`): it is bracketed on a grid of
    ``grid`` cells over (0, n d] and each bracket is bisected to machine precision. Then
    phi = atan2(p_iy, p_ix) - theta_t and F = EI k / (offset l).

    ``paper_checks`` first applies the paper's feasibility tests (r <= r_d + n d and
    alpha_g <= alpha_M(r), beta_g <= beta_M(r)); these are bounds and may reject a goal the
    geometric solve reaches (or pass one it does not; then reason NO_CHAIN_LENGTH).
    ``prefer`` picks among several roots: "tension" (smallest k, least tendon tension) or
    "extension" (largest s*, most chain extended).
    """
    q = _as(goal) - _as(base)
    v_raw = _as(direction)
    shape = np.broadcast_shapes(q.shape, v_raw.shape)[:-1]
    q = np.broadcast_to(q, shape + (3,)).reshape(-1, 3)
    v_raw = np.broadcast_to(v_raw, shape + (3,)).reshape(-1, 3)
    v = _unit(v_raw)
    m = q.shape[0]
    smax = n * ball_diameter
    kmax = k_max(length, offset, bending_stiffness, max_tension)
    reason = np.zeros(m, dtype=int)
    reason[np.linalg.norm(v_raw, axis=-1) == 0] = BAD_DIRECTION
    if paper_checks:
        r_d = dexterous_radius(length, offset, bending_stiffness, max_tension)
        r = np.hypot(q[:, 0], q[:, 1])
        a_m, b_m = workspace_angles(r, r_d, n, ball_diameter)
        a_g, b_g = approach_angles(q, v)
        tol = 1e-12
        bad_dir = (a_g > a_m + tol) | (b_g > b_m + tol)
        reason[(reason == OK) & (r > r_d + smax + tol)] = TOO_FAR
        reason[(reason == OK) & bad_dir] = DIRECTION_OUT_OF_RANGE

    s_best = np.full(m, np.nan)
    gam_best = np.full(m, np.nan)
    tol_res = 1e-12 * max(length, 1.0)  # m: accepted residual = distance of the re-run tip to the goal
    todo = np.flatnonzero(reason == OK)
    if smax > 0 and todo.size:
        sg = np.linspace(0.0, smax, grid + 1)
        g, _, _ = _residual(np.broadcast_to(sg, (todo.size, grid + 1)), q[todo, None, :],
                            v[todo, None, :], length)
        gi, lo, hi = _brackets(g, sg, lambda x, rows: _residual(x, q[todo[rows]], v[todo[rows]],
                                                                length)[0], 1e-3 * tol_res)
        qc, vc = q[todo[gi]], v[todo[gi]]
        wide = np.flatnonzero(lo < hi)  # zero-width candidates need no bisection
        lo_w, hi_w, qw, vw = lo[wide], hi[wide], qc[wide], vc[wide]
        neg_lo = np.signbit(_residual(lo_w, qw, vw, length)[0])
        for _ in range(64):
            mid = 0.5 * (lo_w + hi_w)
            gm, _, _ = _residual(mid, qw, vw, length)
            same = np.signbit(gm) == neg_lo
            lo_w = np.where(same, mid, lo_w)
            hi_w = np.where(same, hi_w, mid)
        lo[wide], hi[wide] = lo_w, hi_w
        # take the end with the smaller residual
        glo, gam_lo, _ = _residual(lo, qc, vc, length)
        ghi, gam_hi, _ = _residual(hi, qc, vc, length)
        use_hi = np.abs(ghi) <= np.abs(glo)
        sc = np.where(use_hi, hi, lo)
        gc = np.where(use_hi, gam_hi, gam_lo)
        ok = (sc > 0) & (2.0 * gc <= kmax * (1 + 1e-12) + 1e-15) & (np.minimum(
            np.abs(glo), np.abs(ghi)) <= tol_res)
        key = 2.0 * gc if prefer == "tension" else -sc
        key = np.where(ok, key, np.inf)
        # per goal: the candidate with the smallest key
        order = np.lexsort((key, gi))
        gi_o, key_o = gi[order], key[order]
        first = np.ones(gi_o.size, dtype=bool)
        first[1:] = gi_o[1:] != gi_o[:-1]
        sel = order[first & np.isfinite(key_o)]
        s_best[todo[gi[sel]]] = sc[sel]
        gam_best[todo[gi[sel]]] = gc[sel]
    reason[(reason == OK) & np.isnan(s_best)] = NO_CHAIN_LENGTH
    feasible = reason == OK
    s_best = np.where(feasible, s_best, np.nan)
    p_i = q - s_best[:, None] * v
    k = np.where(feasible, 2.0 * gam_best, np.nan)
    phi = np.arctan2(p_i[:, 1], p_i[:, 0]) - theta_t
    phi = np.angle(np.exp(1j * phi))  # wrap to (-pi, pi]
    tension = tension_for_angle(k, length, offset, bending_stiffness)
    return IKSolution(
        tension=tension.reshape(shape),
        phi=phi.reshape(shape),
        chain_direction=np.where(feasible[:, None], v, np.nan).reshape(shape + (3,)),
        chain_length=s_best.reshape(shape),
        bending_angle=k.reshape(shape),
        tube_tip=(p_i + _as(base)).reshape(shape + (3,)),
        feasible=feasible.reshape(shape),
        reason=reason.reshape(shape),
    )


# --------------------------------------------------------------------------- Problem wrappers
@dataclass(frozen=True)
class _Robot:
    """The scalars the kernels need, read from a Problem."""

    length: float
    ei: float
    offset: float
    theta_t: float
    phi: float
    base: np.ndarray
    n: int
    total: int
    d: float
    polarity_sign: float
    max_tension: float


def _robot(problem) -> _Robot:
    tube, chain = problem.tube, problem.chain
    has_chain = problem.has_chain
    t0 = tube.tendons[0] if tube.tendons else None
    return _Robot(
        length=tube.length, ei=tube.bending_stiffness,
        offset=t0.offset if t0 else 1.0, theta_t=t0.angle if t0 else 0.0,
        phi=tube.base_rotation, base=np.asarray(tube.base_position, dtype=float),
        n=chain.extended_balls if has_chain else 0, total=chain.total_balls if has_chain else 0,
        d=chain.ball_diameter if has_chain else 0.0,
        polarity_sign=-1.0 if has_chain and chain.polarity == "proximal" else 1.0,
        max_tension=problem.ik.max_tension if t0 else 0.0,
    )


def _warnings(problem) -> list[str]:
    out = []
    if any(abs(c) > 0 for c in problem.tube.precurvature):
        out.append("closed form ignores tube.precurvature")
    if len(problem.tube.tendons) > 1:
        out.append("closed form: forward superposes the tendons' tip moments; "
                   "ik uses tendon 0 only")
    if problem.magnet is not None and problem.magnet.field != "dipole":
        out.append("closed form uses the point-dipole field of the magnet")
    return out


def _bending(problem, tensions):
    """Bending angle k and bending-plane angle theta of the superposed tendon tip moments."""
    tube = problem.tube
    if not tube.tendons:
        return 0.0, 0.0
    tensions = [t.tension for t in tube.tendons] if tensions is None else list(tensions)
    # moment of a tendon at r = o (cos a, sin a) pulling with F: F o (-sin a, cos a, 0) (body frame)
    ux = -sum(f * t.offset * math.sin(t.angle) for f, t in zip(tensions, tube.tendons, strict=True))
    uy = sum(f * t.offset * math.cos(t.angle) for f, t in zip(tensions, tube.tendons, strict=True))
    mag = math.hypot(ux, uy)
    if mag == 0.0:
        return 0.0, tube.tendons[0].angle
    return mag * tube.length / tube.bending_stiffness, math.atan2(-ux, uy)


def _floats(x):
    return np.asarray(x, dtype=float).tolist()


def forward_result(problem, *, tensions=None, base_rotation=None, field_direction=None,
                   chain_length=None, points=41) -> dict:
    """INTERFACE.md ``forward`` object of the closed-form model.

    Optional overrides (used by `ik_result`): tensions (N, one per tendon), base_rotation
    (rad), field_direction (unit field at the chain; default: the magnet's dipole field at the
    tube tip, or the tube tangent without a magnet or with zero field), chain_length (m,
    default n d). With a chain length that is not a whole number of balls, the column keeps
    its spacing d: the distal ball sits at l_c along omega from the tube tip, the balls with
    column coordinate c = l_c - j d > 0 on the chain, the others on the centreline at
    s = l + c (straight behind the base if s < 0).
    """
    t0 = time.perf_counter()
    rb = _robot(problem)
    phi = rb.phi if base_rotation is None else float(base_rotation)
    k, theta = _bending(problem, tensions)
    kap = k / rb.length
    psi = phi + theta
    s_line = np.linspace(0.0, rb.length, points)
    cl = arc_points(s_line, kap, psi, rb.base)
    tip_p = cl[-1]
    R = tube_frame(k, phi, theta)
    tangent = R[:, 2]
    out = {
        "model": "closed-form", "status": "solved",
        "tube_tip": _floats(tip_p), "tube_tip_rotation": _floats(R),
        "centerline": [[float(s), *map(float, p)] for s, p in zip(s_line, cl, strict=True)],
    }
    energy = {"elastic": 0.5 * problem.tube.bending_stiffness * kap**2 * rb.length}
    g = np.asarray(problem.environment.gravity, dtype=float)
    s_fine = np.linspace(0.0, rb.length, 401)
    zg = arc_points(s_fine, kap, psi, rb.base) @ g
    energy["gravitational"] = -problem.tube.mass_per_length * float(
        np.sum(0.5 * (zg[1:] + zg[:-1])) * (s_fine[1] - s_fine[0]))
    omega = tangent
    if problem.has_chain:
        chain, magnet = problem.chain, problem.magnet
        if field_direction is not None:
            bhat = _unit(field_direction)
        elif magnet is not None:
            bhat = field_direction_at(tip_p, magnet.position, magnet.moment_vector)
        else:
            bhat = np.zeros(3)
        if not np.any(bhat):
            bhat = rb.polarity_sign * tangent
        omega = rb.polarity_sign * bhat
        lc = rb.n * rb.d if chain_length is None else float(chain_length)
        c = lc - rb.d * np.arange(rb.total - 1, -1, -1)  # column coordinate, proximal first
        outside = c > 0
        s_in = rb.length + np.minimum(c, 0.0)
        on_arc = arc_points(np.maximum(s_in, 0.0), kap, psi, rb.base)
        behind = rb.base + np.outer(np.minimum(s_in, 0.0), [0.0, 0.0, 1.0])
        inside_p = np.where((s_in < 0)[:, None], behind, on_arc)
        balls = np.where(outside[:, None], tip_p + np.outer(c, omega), inside_p)
        tang = arc_tangents(np.maximum(s_in, 0.0), kap, psi)
        dip = np.where(outside[:, None], bhat, rb.polarity_sign * tang)
        out["balls"], out["dipoles"] = _floats(balls), _floats(dip)
        out["tip"], out["tip_direction"] = _floats(balls[-1]), _floats(omega)
        mu = chain.dipole_moment * dip
        e_ext = 0.0
        if magnet is not None:
            e_ext = -float(np.sum(mu * dipole_field(balls - np.asarray(magnet.position),
                                                     magnet.moment_vector)))
        i, j = np.triu_indices(len(balls), 1)
        gap = np.linalg.norm(balls[i] - balls[j], axis=-1)
        if np.any(gap < chain.ball_diameter * (1 - 1e-9)):
            # the straight chain along the field runs back through the column: balls overlap,
            # the dipole energy is undefined there (the closed form ignores contact)
            e_int = None
            out.setdefault("warnings", []).append(
                "the straight chain overlaps other balls (field pointing back into the tube): "
                "inter-ball energy undefined, reported as null")
        else:
            e_int = -float(np.sum(mu[i] * dipole_field(balls[i] - balls[j], mu[j])))
        energy.update(magnetic=None if e_int is None else e_ext + e_int, magnetic_external=e_ext,
                      magnetic_internal=e_int)
        energy["gravitational"] -= chain.ball_mass * float(np.sum(balls @ g))
        out["chain_length"] = lc
        out["field_direction"] = _floats(bhat)
    else:
        out["tip"], out["tip_direction"] = _floats(tip_p), _floats(tangent)
    out["energy"] = {key: None if val is None else float(val) for key, val in energy.items()}
    out["stable"] = None
    out["active_contacts"] = []
    out["inputs"] = {"tendon_tensions": [float(t.tension) for t in problem.tube.tendons]
                     if tensions is None else [float(x) for x in tensions],
                     "base_rotation": float(phi), "bending_angle": float(k)}
    out["warnings"] = _warnings(problem) + out.get("warnings", [])
    out["solver"] = {"iterations": 0, "seconds": time.perf_counter() - t0,
                     "max_violation": 0.0, "status": "closed form"}
    return out


def _closest(problem, goal, v) -> dict:
    """Cheap closest reachable tip with the requested direction: a grid over (k, psi, l_c),
    then a few zoomed grids around the best point (numpy only). Returns its inputs and its
    distance to the goal."""
    rb = _robot(problem)
    kmax = k_max(rb.length, rb.offset, rb.ei, rb.max_tension)
    smax = rb.n * rb.d
    q = np.asarray(goal, dtype=float) - rb.base

    def tip(k, psi, s):
        a, b = _arc_factors(k)
        return np.stack([np.cos(psi) * rb.length * a + s * v[0],
                         np.sin(psi) * rb.length * a + s * v[1], rb.length * b + s * v[2]], -1)

    lo = np.array([0.0, -np.pi, 0.0])
    hi = np.array([kmax, np.pi, smax])
    span = hi - lo
    axes = [np.linspace(0, kmax, 41), np.linspace(-np.pi, np.pi, 73), np.linspace(0, smax, 11)]
    for _ in range(12):
        kk, pp, ss = np.meshgrid(*axes, indexing="ij")
        dist = np.linalg.norm(tip(kk, pp, ss) - q, axis=-1)
        i = np.unravel_index(np.argmin(dist), dist.shape)
        x = np.array([kk[i], pp[i], ss[i]])
        span = span / 4.0
        axes = [np.linspace(max(x[j] - span[j], lo[j]) if j != 1 else x[j] - span[j],
                            min(x[j] + span[j], hi[j]) if j != 1 else x[j] + span[j], 11)
                for j in range(3)]
    k, psi, s = (float(c) for c in x)
    tension = 0.0
    if problem.tube.tendons:
        tension = float(tension_for_angle(k, rb.length, rb.offset, rb.ei))
    phi = float(np.angle(np.exp(1j * (psi - rb.theta_t))))
    p = tip(k, psi, s) + rb.base
    return {"tip": _floats(p), "tip_direction": _floats(v),
            "distance": float(np.linalg.norm(p - goal)),
            "tendon_tensions": [tension] + [0.0] * (len(problem.tube.tendons) - 1),
            "base_rotation": phi, "field_direction": _floats(rb.polarity_sign * v),
            "chain_length": s, "extended_balls_equivalent": s / rb.d if rb.d else 0.0}


def ik_result(problem, goal, direction, *, paper_checks=True, prefer="tension") -> dict:
    """INTERFACE.md ``ik`` object of the closed-form model.

    status "solved" or "unreachable" (with ``reason`` and ``closest``: the nearest tip the
    model reaches with the requested direction, and its inputs). chain_length is s* (m) and
    extended_balls_equivalent s* / d. The errors are those of a closed-form forward re-run
    (``forward``) from the found inputs. See `inverse_kinematics` for ``paper_checks``/``prefer``.
    """
    from .validation import ProblemError

    t0 = time.perf_counter()
    goal = np.asarray(goal, dtype=float)
    v = np.asarray(direction, dtype=float)
    if goal.shape != (3,) or v.shape != (3,) or not np.all(np.isfinite(goal)) or not np.all(
            np.isfinite(v)):
        raise ProblemError("ik: --goal and --direction need three finite numbers each")
    if not np.any(v):
        raise ProblemError("ik: --direction must not be the zero vector")
    v = v / np.linalg.norm(v)
    rb = _robot(problem)
    out = {"model": "closed-form", "status": "unreachable", "reason": None,
           "tendon_tensions": None, "base_rotation": None, "field_direction": None,
           "chain_length": None, "extended_balls_equivalent": None, "tip": None,
           "tip_direction": None, "position_error": None, "direction_error": None,
           "forward": None, "goal": _floats(goal), "direction": _floats(v),
           "warnings": _warnings(problem)}
    if not problem.has_chain:
        out["reason"] = "no ball chain: the closed-form inverse kinematics needs the chain"
        out["closest"] = None
    else:
        sol = inverse_kinematics(goal, v, theta_t=rb.theta_t, length=rb.length, offset=rb.offset,
                                 bending_stiffness=rb.ei, max_tension=rb.max_tension, n=rb.n,
                                 ball_diameter=rb.d, base=rb.base, paper_checks=paper_checks,
                                 prefer=prefer)
        if bool(sol.feasible):
            tensions = [float(sol.tension)] + [0.0] * (len(problem.tube.tendons) - 1)
            fwd = forward_result(problem, tensions=tensions, base_rotation=float(sol.phi),
                                 field_direction=rb.polarity_sign * v,
                                 chain_length=float(sol.chain_length))
            tip = np.asarray(fwd["tip"])
            tdir = np.asarray(fwd["tip_direction"])
            out.update(status="solved", tendon_tensions=tensions, base_rotation=float(sol.phi),
                       field_direction=_floats(rb.polarity_sign * v),
                       chain_length=float(sol.chain_length),
                       extended_balls_equivalent=float(sol.chain_length) / rb.d,
                       bending_angle=float(sol.bending_angle), tip=_floats(tip),
                       tip_direction=_floats(tdir),
                       position_error=float(np.linalg.norm(tip - goal)),
                       direction_error=float(np.arccos(np.clip(tdir @ v, -1.0, 1.0))),
                       forward=fwd)
        else:
            code = int(sol.reason)
            out["reason"] = REASONS[code]
            out["reason_code"] = code
            closest = _closest(problem, goal, v)
            if code == DIRECTION_OUT_OF_RANGE and closest["distance"] < 1e-9:
                out["reason"] += ("; note: the fixed-length geometric solve does reach it "
                                  "(closest distance 0), the paper's bound is conservative here")
            out["closest"] = closest
    out["solver"] = {"iterations": 0, "seconds": time.perf_counter() - t0,
                     "max_violation": 0.0, "status": "closed form"}
    return out


def workspace_result(problem, points=241) -> dict:
    """Section IV workspace: r_d (m), chain_length n d (m), dexterous_band [d_c, r_d - d_c] (m),
    r grid (m, 0 .. 1.1 (r_d + n d)), alpha_M and beta_M (rad) on it. See `workspace_angles`
    for where each formula is only a bound."""
    rb = _robot(problem)
    r_d = dexterous_radius(rb.length, rb.offset, rb.ei, rb.max_tension)
    nd = rb.n * rb.d
    r = np.linspace(0.0, 1.1 * (r_d + nd), points)
    a, b = workspace_angles(r, r_d, rb.n, rb.d)
    _, b_tel = workspace_angles(r, r_d, rb.n, rb.d, telescoping=True)
    return {
        "model": "closed-form",
        "r_d": r_d, "chain_length": nd, "dexterous_band": [rb.d, r_d - rb.d],
        "k_max": k_max(rb.length, rb.offset, rb.ei, rb.max_tension) if problem.tube.tendons
        else 0.0,
        "max_tension": rb.max_tension,
        "dexterous_band_empty": bool(r_d - rb.d <= rb.d),
        "r": _floats(r), "alpha_M": _floats(a), "beta_M": _floats(b),
        "beta_M_telescoping": _floats(b_tel),
        "units": {"r_d": "m", "chain_length": "m", "dexterous_band": "m", "r": "m",
                  "alpha_M": "rad", "beta_M": "rad", "beta_M_telescoping": "rad",
                  "k_max": "rad", "max_tension": "N"},
        "notes": ["alpha_M, beta_M are the paper's section IV bounds (NOTES 2, 5); r <= d_c is "
                  "given 2 pi; reachability with the fixed-length tube is decided by ik",
                  "beta_M_telescoping: front-view range with a chain of length <= n d "
                  "(the paper's beta_M assumes exactly n d and is a lower bound near r_d)"],
        "warnings": _warnings(problem),
    }
