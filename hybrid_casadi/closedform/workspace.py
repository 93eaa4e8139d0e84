"""The paper's dexterous workspace (section IV): r_d, alpha_M(r), beta_M(r).

The usable bending range k_max, the dexterous radius r_d, the approach-angle ranges of the
extended chain at a radial distance r and the approach angles of a goal to compare with them.
These are the paper's bounds, not exact reachable sets (docs/model.md, 'Equations and
corrections to the paper': workspace angles and their validity; and 'Dexterity and
workspace'); `hybrid_casadi.closedform.inverse_kinematics` decides actual reachability.
"""

from __future__ import annotations

import math

import numpy as np

from .kernels import _as

K_PEAK = 2.331122370414423
"""Bending angle (rad) where the lateral tip offset l (1 - cos k) / k peaks (k sin k = 1 - cos k).

Beyond it the lateral offset decreases again, so k would be ambiguous from p_ix
(docs/model.md, 'Equations and corrections to the paper': workspace angles and their
validity)."""


def k_max(length, offset, bending_stiffness, max_tension) -> float:
    """Largest usable bending angle k_max = min(K_PEAK, max_tension offset l / EI).

    Parameters
    ----------
    length : float
        Tube length l (m).
    offset : float
        Tendon offset (m).
    bending_stiffness : float
        EI (N m^2).
    max_tension : float
        Largest tendon tension (N).

    Returns
    -------
    float
        k_max (rad).
    """
    return float(min(K_PEAK, max_tension * offset * length / bending_stiffness))


def dexterous_radius(length, offset, bending_stiffness, max_tension) -> float:
    """Dexterous radius r_d of the paper's section IV.

    The radius of curvature of the tube when its tip is deflected by pi/2 (r_d = 2 l / pi),
    if max_tension reaches k >= pi/2; otherwise the largest radial deflection
    l (1 - cos k_max) / k_max (the tube's reach at the largest tension). With k_max > pi/2 the
    tube reaches up to l (1 - cos k)/k at k = min(k_max, 2.331) (up to 0.724 l), beyond r_d:
    r_d is the paper's definition, not the tube's full reach (docs/model.md, 'Dexterity and
    workspace').

    Parameters
    ----------
    length : float
        Tube length l (m).
    offset : float
        Tendon offset (m).
    bending_stiffness : float
        EI (N m^2).
    max_tension : float
        Largest tendon tension (N).

    Returns
    -------
    float
        r_d (m).

    Examples
    --------
    Enough tension for k >= pi/2 (here k = 20 * 0.003 * 0.1 / 2.7e-3 = 2.22 rad):
    r_d = 2 l / pi.

    >>> import math
    >>> from hybrid_casadi.closedform import dexterous_radius
    >>> r_d = dexterous_radius(0.1, 0.003, 2.7e-3, 20.0)
    >>> round(r_d * math.pi / 0.1, 12)
    2.0

    Without it, the lateral deflection at the largest tension (k = 0.5 rad here):

    >>> k = 4.5 * 0.003 * 0.1 / 2.7e-3
    >>> round(dexterous_radius(0.1, 0.003, 2.7e-3, 4.5) - 0.1 * (1 - math.cos(k)) / k, 15)
    0.0
    """
    k = max_tension * offset * length / bending_stiffness
    if k >= 0.5 * math.pi:
        return 2.0 * length / math.pi
    if k <= 0.0:
        return 0.0
    return length * (1.0 - math.cos(k)) / k


def workspace_angles(r, r_d, n, d_c, telescoping=False) -> tuple[np.ndarray, np.ndarray]:
    """Approach-angle ranges alpha_M(r) (side view, x-z) and beta_M(r) (front view, x-y).

    The paper's statement (section IV; docs/model.md, 'Equations and corrections to the
    paper': workspace angles and their validity):

    * r < r_d - d_c: 2 pi (full dexterity). The paper states the band as d_c < r < r_d - d_c
      and is silent for r <= d_c; we also give 2 pi there (close to the axis the chain can
      point anywhere in the free-space model; the paper's lower edge d_c is not a
      geometric limit of the model, which ignores the tube as an obstacle).
    * r_d - d_c <= r <= r_d: pi (the chain cannot point back towards the axis).
    * r > r_d: alpha_M = 2 acos((r - r_d) / (n d_c)) (right triangle, side view) and
      beta_M = 2 acos(-(r_d^2 - r^2 - n^2 d_c^2) / (2 r n d_c)) (law of cosines, front view),
      the acos arguments clamped to [-1, 1], so both are 0 for r >= r_d + n d_c.

    These are bounds, not exact sets: the thresholds r_d - d_c and r_d use one ball diameter
    where the same geometry suggests r_d - n d_c; the r > r_d formulas assume the
    tube tip sits on the circle r = r_d, and the 2 pi region assumes the tube tip can be
    placed anywhere, which a fixed-length tube cannot do (its tip lies on a surface). The
    geometric solve of `inverse_kinematics` decides actual reachability.

    beta_M for r > r_d assumes the chain is extended to its full length n d_c. With tube tips
    anywhere in the disc r <= r_d and a telescoping chain of length <= n d_c, the front-view
    range is 2 asin(r_d / r) wherever sqrt(r^2 - r_d^2) <= n d_c (the tangent from the goal to
    the disc is short enough) and the law of cosines only beyond; the paper's beta_M is then
    a lower bound near r_d (it is discontinuous there: pi -> 2 acos(n d_c / (2 r_d))).
    ``telescoping=True`` returns that range instead (alpha_M is the same in both readings).

    Parameters
    ----------
    r : array_like
        Radial distance of the tip (distal ball centre) from the tube axis (m), any shape.
    r_d : float
        Dexterous radius (m), `dexterous_radius`.
    n : int
        Number of extended balls.
    d_c : float
        Ball diameter (m).
    telescoping : bool, optional
        Return the front-view range of a chain of length <= n d_c (see above) as beta_M.

    Returns
    -------
    alpha_M : numpy.ndarray
        Side-view range (rad), the shape of ``r``.
    beta_M : numpy.ndarray
        Front-view range (rad), the shape of ``r``.

    Examples
    --------
    With r_d = 64.7 mm and 4 balls of 3.175 mm: full dexterity well inside, pi in the band
    next to r_d, 2 acos(1/2) = 2 pi / 3 side view half way out, nothing beyond r_d + n d:

    >>> import math
    >>> from hybrid_casadi.closedform import workspace_angles
    >>> a, b = workspace_angles([0.03, 0.064, 0.0647 + 2 * 0.003175, 0.08], 0.0647, 4, 0.003175)
    >>> [round(float(x) / math.pi, 6) for x in a]
    [2.0, 1.0, 0.666667, 0.0]
    >>> [round(float(x) / math.pi, 6) for x in b[[0, 1, 3]]]
    [2.0, 1.0, 0.0]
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
    """Approach angles (alpha_g, beta_g) of a goal, comparable with `workspace_angles`.

    In the goal's cylindrical frame (e_r outward radial from the tube axis, e_t tangential,
    e_z): alpha_g = 2 |atan2(v.e_z, v.e_r)| (side view, the plane of e_r and e_z) and
    beta_g = 2 |atan2(v.e_t, v.e_r)| (front view), i.e. twice the angle of the approach
    direction from the outward radial direction in each view, so that alpha_g <= alpha_M
    means v lies inside the cone of half-angle alpha_M / 2 about e_r. (The paper's
    arctan(v.e2 / |v x e2|) is ambiguous about the frame; this is the reading under which its
    alpha_M / beta_M triangles make sense.) On the axis (r = 0), e_r = x is used.

    Parameters
    ----------
    position : array_like
        Goal (distal ball centre) (m), shape (..., 3).
    direction : array_like
        Approach direction v (unit), shape (..., 3).
    base : array_like, optional
        Tube base (m), shape (3,); the tube axis is the z axis through it.

    Returns
    -------
    alpha_g : numpy.ndarray
        Side-view approach angle (rad), shape (...).
    beta_g : numpy.ndarray
        Front-view approach angle (rad), shape (...).
    """
    q = _as(position) - _as(base)
    v = _as(direction)
    rxy = np.hypot(q[..., 0], q[..., 1])
    cx = np.divide(q[..., 0], rxy, out=np.ones_like(rxy), where=rxy > 0)
    cy = np.divide(q[..., 1], rxy, out=np.zeros_like(rxy), where=rxy > 0)
    vr = v[..., 0] * cx + v[..., 1] * cy
    vt = -v[..., 0] * cy + v[..., 1] * cx
    return 2.0 * np.abs(np.arctan2(v[..., 2], vr)), 2.0 * np.abs(np.arctan2(vt, vr))
