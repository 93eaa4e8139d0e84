"""Closed-form results for a `hybrid_casadi.params.Problem`: the ``forward``, ``ik`` and
``workspace`` JSON objects that ``hybrid-casadi forward|ik|workspace --model closed-form --json``
prints.

Thin wrappers: they read the robot's scalars from the problem (`_robot`), call the kernels of
`hybrid_casadi.closedform.kernels`, `.ik` and `.workspace`, and build plain-JSON dicts (SI
units). Modelling limits of the closed form (also stated in the results' ``warnings``):
precurvature, gravity, point loads and the chain's reaction on the tube are ignored; the
external field is always the point-dipole model (``magnet.field = "exact"`` is not used here);
with several tendons the forward kinematics superposes their tip moments, the inverse uses
tendon 0 only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..field import dipole_field
from ..outputs import complete_forward, complete_ik
from .ik import DIRECTION_OUT_OF_RANGE, REASONS, inverse_kinematics
from .kernels import (
    _arc_factors,
    _unit,
    arc_points,
    arc_tangents,
    field_direction_at,
    tension_for_angle,
    tube_frame,
)
from .workspace import dexterous_radius, k_max, workspace_angles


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
    """The closed-form robot scalars of `problem` (tendon 0; zeros for a missing chain)."""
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
    """The closed form's modelling limits that apply to `problem`, one line each."""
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
    """Nested lists of Python floats (JSON)."""
    return np.asarray(x, dtype=float).tolist()


def forward_result(problem, *, tensions=None, base_rotation=None, field_direction=None,
                   chain_length=None, points=41) -> dict:
    """The ``forward`` JSON object of the closed-form model (paper section III).

    With a chain length that is not a whole number of balls, the column keeps its spacing d:
    the distal ball sits at l_c along omega from the tube tip, the balls with column
    coordinate c = l_c - j d > 0 on the chain, the others on the centreline at s = l + c
    (straight behind the base if s < 0). Ball numbering: docs/model.md, 'Ball numbering and
    the tube-tip proxy'.

    Parameters
    ----------
    problem : hybrid_casadi.params.Problem
        The robot, magnet and environment.
    tensions : sequence of float, optional
        Tendon tensions (N), one per tendon; default the problem's.
    base_rotation : float, optional
        phi (rad); default the problem's.
    field_direction : array_like, optional
        Unit field at the chain, shape (3,); default the magnet's dipole field at the tube
        tip, or the tube tangent without a magnet or with zero field.
    chain_length : float, optional
        Extended chain length l_c (m); default n d.
    points : int, optional
        Centreline samples.

    Returns
    -------
    dict
        Plain JSON: ``tube_tip`` (m), ``tube_tip_rotation``, ``centerline`` ([s, x, y, z], m),
        ``balls`` (m), ``dipoles`` (unit), ``tip`` (m), ``tip_direction`` (unit), ``energy``
        (J), ``chain_length`` (m), ``field_direction`` (unit), ``inputs``, ``warnings``,
        ``solver``; ``stable`` is None (the closed form has no stability test).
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
        # the body frames of the arc at the centreline points (the tip frame at s = L)
        "frames": _floats(tube_frame(k * s_line / rb.length, phi, theta)),
        "internal_force": None, "internal_moment": None,  # the closed form has no mechanics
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
    seconds = time.perf_counter() - t0
    out["solver"] = {"iterations": 0, "seconds": seconds, "max_violation": 0.0, "status": "closed form",
                     "build_seconds": 0.0, "solve_seconds": seconds}
    return complete_forward(out, problem, "closed-form")


def _closest(problem, goal, v) -> dict:
    """Closest reachable tip with the requested direction v (unit), numpy only.

    A grid over (k, psi, l_c), then a few zoomed grids around the best point. Returns a dict
    with its ``tip`` (m), ``distance`` to the goal (m) and inputs (``tendon_tensions`` N,
    ``base_rotation`` rad, ``field_direction``, ``chain_length`` m,
    ``extended_balls_equivalent``).
    """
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
    """The ``ik`` JSON object of the closed-form model (paper section III-B).

    Parameters
    ----------
    problem : hybrid_casadi.params.Problem
        The robot; it needs a ball chain.
    goal : array_like
        Goal, the distal ball centre (m), three finite numbers.
    direction : array_like
        Approach direction, three finite numbers, not all zero (normalised here).
    paper_checks, prefer
        See `inverse_kinematics`.

    Returns
    -------
    dict
        Plain JSON. ``status`` "solved" or "unreachable" (with ``reason``, ``reason_code``
        and ``closest``: the nearest tip the model reaches with the requested direction, and
        its inputs). ``chain_length`` is s* (m), ``extended_balls_equivalent`` s* / d,
        ``tendon_tensions`` (N), ``base_rotation`` (rad), ``bending_angle`` (rad). The errors
        ``position_error`` (m) and ``direction_error`` (rad) are those of a closed-form
        forward re-run (``forward``) from the found inputs.

    Raises
    ------
    hybrid_casadi.validation.ProblemError
        For a goal or direction that is not three finite numbers, or a zero direction.
    """
    from ..validation import ProblemError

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
    return complete_ik(out, problem)


def workspace_result(problem, points=241) -> dict:
    """The ``workspace`` JSON object: the paper's section IV dexterous workspace.

    See `workspace_angles` for where each formula is only a bound (docs/model.md, 'Dexterity
    and workspace').

    Parameters
    ----------
    problem : hybrid_casadi.params.Problem
        The robot.
    points : int, optional
        Samples of the r grid.

    Returns
    -------
    dict
        Plain JSON: ``r_d`` (m), ``chain_length`` n d (m), ``dexterous_band`` [d_c, r_d - d_c]
        (m), ``k_max`` (rad), ``max_tension`` (N), ``r`` grid (m, 0 .. 1.1 (r_d + n d)),
        ``alpha_M``, ``beta_M`` and ``beta_M_telescoping`` (rad) on it, ``units``, ``notes``,
        ``warnings``.
    """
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
        "notes": ["alpha_M, beta_M are the paper's section IV bounds (docs/model.md, 'Equations "
                  "and corrections to the paper'); r <= d_c is "
                  "given 2 pi; reachability with the fixed-length tube is decided by ik",
                  "beta_M_telescoping: front-view range with a chain of length <= n d "
                  "(the paper's beta_M assumes exactly n d and is a lower bound near r_d)"],
        "warnings": _warnings(problem),
    }
