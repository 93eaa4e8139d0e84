"""Closed-form inverse kinematics (paper section III-B), vectorised over goals.

The goal (distal ball centre p_g) and approach direction v_g fix the chain direction; the
unknowns are the extended chain length s* in (0, n d], the bending angle k and the base
rotation phi. The tube tip p_g - s* v_g must lie on the fixed-length tube's tip surface,
one scalar equation in s* (`_residual`), solved by a grid scan with bisection
(`inverse_kinematics`). Reason codes say why a goal is rejected (`REASONS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kernels import _as, _unit, tension_for_angle
from .workspace import approach_angles, dexterous_radius, k_max, workspace_angles

OK, TOO_FAR, DIRECTION_OUT_OF_RANGE, NO_CHAIN_LENGTH, BAD_DIRECTION = 0, 1, 2, 3, 4
"""Reason codes of `inverse_kinematics` (``IKSolution.reason``)."""
REASONS = {
    OK: None,
    TOO_FAR: "goal too far from the axis: r > r_d + n d (paper section III-B)",
    DIRECTION_OUT_OF_RANGE: "approach direction out of range: alpha_g > alpha_M(r) or "
                            "beta_g > beta_M(r) (paper section IV bound)",
    NO_CHAIN_LENGTH: "no chain length l_c in (0, n d] puts the fixed-length tube tip at "
                     "p_g - l_c v_g with bending angle k in [0, k_max]",
    BAD_DIRECTION: "approach direction has zero length",
}
"""One-line explanation of each reason code (None for OK)."""


def line_cylinder_roots(position, direction, radius) -> tuple[np.ndarray, np.ndarray]:
    """Roots s_- <= s_+ of |p_xy - s v_xy|^2 = radius^2, where the line p - s v meets a cylinder.

    The paper's section III-B intersects the line back from the goal with the cylinder of the
    tube tip's radial distance; these are its roots with the sign corrections of docs/model.md,
    'Equations and corrections to the paper' (line-cylinder roots)::

        s = (p.v -+ sqrt((p.v)^2 - (v.v)(|p_xy|^2 - radius^2))) / (v.v)   (dot products over x, y)

    Parameters
    ----------
    position : array_like
        Point p on the line (m), shape (..., 3).
    direction : array_like
        Line direction v, shape (..., 3) (not normalised: s is in units of |v|).
    radius : float or array_like
        Cylinder radius (m), about the z axis.

    Returns
    -------
    s_minus, s_plus : numpy.ndarray
        The roots, shape (...): |p(s)_xy| <= radius for s in [s_-, s_+]; NaN where the line
        misses the cylinder; (-inf, inf) for a line parallel to the axis inside it.

    Examples
    --------
    From (0.03, 0, 0.05) back along +x, the line is inside the cylinder of radius 0.02 m
    for s in [0.01, 0.05]:

    >>> from hybrid_casadi.closedform import line_cylinder_roots
    >>> lo, hi = line_cylinder_roots([0.03, 0.0, 0.05], [1.0, 0.0, 0.0], 0.02)
    >>> round(float(lo), 12), round(float(hi), 12)
    (0.01, 0.05)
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


@dataclass(frozen=True)
class IKSolution:
    """Result of `inverse_kinematics`: arrays over the goals.

    Each array has the shape of the goals without their last axis (plus a last axis of 3 for
    vectors). Entries of infeasible goals are NaN.

    Attributes
    ----------
    tension : numpy.ndarray
        Tendon tension F (N).
    phi : numpy.ndarray
        Base rotation (rad), in (-pi, pi].
    chain_direction : numpy.ndarray
        Unit chain direction (= v_g), shape (..., 3).
    chain_length : numpy.ndarray
        Extended chain length s* (m), in (0, n d].
    bending_angle : numpy.ndarray
        k (rad).
    tube_tip : numpy.ndarray
        Tube tip p_g - s* v_g (m), shape (..., 3).
    feasible : numpy.ndarray
        bool, True where a solution was found.
    reason : numpy.ndarray
        int reason code (`OK`, `TOO_FAR`, ...; see `REASONS`).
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
    """Closed-form inverse kinematics (paper section III-B), vectorised over goals.

    The approach direction v_g (normalised here) is also the chain direction. Unknowns: the
    bending angle k in [0, k_max] (k_max = min(2.331, max_tension offset l / EI)), the
    extended chain length s* in (0, n d], and phi. The fixed-length tube tip must be exactly p_i = p_g - s* v_g,
    i.e. (radial and axial conditions) |p_i,xy| = l (1 - cos k)/k and p_i,z = l sin k / k.
    Both reduce to one scalar equation in s (see `_residual`; docs/model.md, 'Equations and
    corrections to the paper'): it is scanned on a grid of ``grid`` cells over [0, n d];
    sign changes are bisected to machine precision, roots on grid points (the end point
    s = n d is the paper's case of all n balls out) are taken as they are, and near-tangent
    root pairs inside a cell, the end cells included, are separated at the residual's
    extremum (`_brackets`). A root is accepted where the residual, the distance of the
    re-run tip from the goal, is at most 1e-12 max(l, 1) m. Then
    phi = atan2(p_iy, p_ix) - theta_t and F = EI k / (offset l).

    ``paper_checks`` first applies the paper's feasibility tests (r <= r_d + n d and
    alpha_g <= alpha_M(r), beta_g <= beta_M(r)); these are bounds and may reject a goal the
    geometric solve reaches (or pass one it does not; then reason NO_CHAIN_LENGTH).
    ``prefer`` picks among several roots: "tension" (smallest k, least tendon tension) or
    "extension" (largest s*, most chain extended).

    Parameters
    ----------
    goal : array_like
        Goal p_g, the distal ball centre (m), shape (..., 3).
    direction : array_like
        Approach direction v_g, shape (..., 3); broadcasts with ``goal``.
    theta_t : float
        Tendon angle about body z (rad).
    length : float
        Tube length l (m).
    offset : float
        Tendon offset (m).
    bending_stiffness : float
        EI (N m^2).
    max_tension : float
        Largest tendon tension (N); sets k_max.
    n : int
        Number of extended balls; s* <= n d.
    ball_diameter : float
        d (m).
    base : array_like, optional
        Tube base (m), shape (3,).
    paper_checks : bool, optional
        Apply the paper's workspace bounds before the geometric solve.
    prefer : {"tension", "extension"}, optional
        Which root to return when there are several.
    grid : int, optional
        Cells of the root scan over [0, n d].

    Returns
    -------
    IKSolution
        Arrays over the goals, shape ``goal.shape[:-1]`` (broadcast with ``direction``).

    Examples
    --------
    A goal built by the forward model at 4.5 N and phi = 0.3 rad with all four balls out
    (s* = n d), solved back with the chain fully extended:

    >>> import numpy as np
    >>> from hybrid_casadi.closedform import forward_kinematics, inverse_kinematics
    >>> kw = dict(theta_t=0.0, length=0.1, offset=0.003, bending_stiffness=2.7e-3)
    >>> v = np.array([0.6, 0.0, 0.8])
    >>> goal = forward_kinematics(4.5, 0.3, v, chain_length=4 * 0.003175, **kw)
    >>> sol = inverse_kinematics(goal, v, max_tension=20.0, n=4, ball_diameter=0.003175,
    ...                          paper_checks=False, prefer="extension", **kw)
    >>> bool(sol.feasible), int(sol.reason)
    (True, 0)
    >>> round(float(sol.chain_length), 12), round(float(sol.tension), 9), round(float(sol.phi), 9)
    (0.0127, 4.5, 0.3)
    >>> back = forward_kinematics(sol.tension, sol.phi, sol.chain_direction,
    ...                           chain_length=sol.chain_length, **kw)
    >>> bool(np.linalg.norm(back - goal) < 1e-12)
    True

    A goal below the straight tube's tip, approached along the axis, needs a shorter tube:

    >>> from hybrid_casadi.closedform import NO_CHAIN_LENGTH
    >>> sol = inverse_kinematics([0.0, 0.0, 0.07], [0.0, 0.0, 1.0], max_tension=20.0, n=4,
    ...                          ball_diameter=0.003175, **kw)
    >>> bool(sol.feasible), int(sol.reason) == NO_CHAIN_LENGTH
    (False, True)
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
