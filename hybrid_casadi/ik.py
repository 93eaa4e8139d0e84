"""Inverse kinematics on the mechanics model, including magnet placement (paper III-B,
design card "solve inverse kinematics including magnet placement").

Unknowns: the tendon tensions (0 <= tau <= ik.max_tension), the base rotation phi, the
external magnet's unit dipole direction and, with ``place_magnet``, its position (kept
in the allowed region of the ``[ik]`` table). The mechanical equilibrium is written as
constraints of the same NLP, not as an inner minimisation:

* coupled:    grad_x [U_tube + U_chain + lambda^T h(x)] = 0,  h(x) = 0
* sequential: grad_y [U_tube + lambda^T c(y)] = 0, c(y) = 0 (the tube alone) and
              grad_z [U_chain + mu^T h_c(y, z)] = 0, h_c = 0 (the chain on that tube)

with h the tube kinematics and chain equalities (unit dipoles, touching balls, wire).
The non-penetration inequalities are kept as plain constraints (an equilibrium with an
active non-adjacent contact is not sought here); the round trip re-checks everything.

Objective (dimensionless): (|tip - p_g| / 0.1 mm)^2 + w (1 - v . v_g) / (1 - cos 0.5 deg)
+ a small regularisation: least tension (sum (tau / tau_max)^2) or the magnet as far from
the goal as allowed (-(|p_m - p_g| / d_max)^2). The goal is thus a stiff penalty whose
residual is reported; a reachable goal is met exactly up to the regularisation.

Initial guess: the closed-form IK (section III-B), turned into a magnet direction that
makes that field at the tube tip, then a forward solve from those inputs.
After the solve a forward re-solve from the found inputs (the round trip) gives
`position_error`, `direction_error` and stability; only a stable, reproducing solution
within 0.1 mm and 0.5 deg is `solved`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from . import closedform as cf
from .nlp import HybridStructure, Mechanics, chain_parameters, structure_for
from .packing import Pack
from .params import Problem
from .solve import CompiledNLP, ipopt_options, ipopt_print_level
from .statics import get_model, result_object, solve_forward
from .tube import tube_parameters
from .validation import ProblemError

POSITION_TOL = 1e-4  # m
DIRECTION_TOL = math.radians(0.5)
_CACHE: dict = {}


@dataclass(frozen=True)
class IKStructure:
    hybrid: HybridStructure
    place_magnet: bool
    regularization: str
    keepout_plane: bool
    keepout_sphere: bool


class IKModel:
    """The compiled IK NLP for one structure."""

    def __init__(self, st: IKStructure, tol: float = 1e-10, max_iter: int = 300):
        t0 = time.perf_counter()
        hs = st.hybrid
        self.structure = st
        var, par = Pack("x"), Pack("p")
        nt = hs.tube.tendons
        tension = var.add("ik_tension", nt)
        phi = var.add("ik_phi", 1)
        mdir = var.add("ik_magnet_direction", 3)
        if st.place_magnet:  # scaled by the tube length like every position variable
            mpos = var.add("ik_magnet_position", 3) * par.add("ik_length_scale", 1)
        else:
            mpos = par.add("magnet_position", 3)
        base_p = par.add("ik_base_position", 3)  # / L
        base = ca.vertcat(base_p, ca.cos(phi / 2), 0, 0, ca.sin(phi / 2))
        mech = Mechanics(hs, var, par, {"tension": tension, "base": base,
                                        "magnet_direction": mdir, "magnet_position": mpos})
        self.mech = mech
        tube = mech.tube
        e_ref = tube.energy_ref
        c = tube.constraints
        eq = ca.vertcat(*mech.eq)
        y, z = mech.tube_vector(), mech.chain_vector()
        if hs.model == "coupled":
            h = ca.vertcat(c, eq)
            lam = var.add("ik_lambda", h.numel())
            lag = (mech.energy_tube + mech.energy_chain) / e_ref + ca.dot(lam, h)
            kkt = ca.gradient(lag, ca.vertcat(y, z))
            g_eq = [h, kkt]
        else:
            lam_t = var.add("ik_lambda_tube", c.numel())
            mu = var.add("ik_mu_chain", eq.numel())
            kkt_t = ca.gradient(mech.energy_tube / e_ref + ca.dot(lam_t, c), y)
            kkt_c = ca.gradient(mech.energy_chain / e_ref + ca.dot(mu, eq), z)
            g_eq = [c, eq, kkt_t, kkt_c]
        g_eq.append(ca.dot(mdir, mdir) - 1)
        goal = par.add("ik_goal", 3)
        goal_dir = par.add("ik_goal_direction", 3)
        weights = par.add("ik_weights", 6)  # direction weight, regularisation, tau_max, d_max, scales
        region = par.add("ik_region", 12)  # dmin, dmax, plane point(3), normal(3), sphere c(3), r
        P = mech.positions
        tip = P[-1]
        link = P[-1] - P[-2] if len(P) > 1 else tip - tube.node_position(hs.tube.intervals)
        tip_dir = link / ca.norm_2(link)
        # weights[4], weights[5]: position (m) and direction (rad) scales of the objective
        f = ca.sumsqr(tip - goal) / weights[4] ** 2
        f += weights[0] * (1 - ca.dot(tip_dir, goal_dir)) / (1 - ca.cos(weights[5]))
        if st.regularization == "far" and st.place_magnet:
            f -= weights[1] * ca.sumsqr(mpos - goal) / weights[3] ** 2
        else:
            f += weights[1] * ca.sumsqr(tension) / weights[2] ** 2
        g_in = list(mech.ineq)
        if st.place_magnet:
            dist2 = ca.sumsqr(mpos - goal)
            g_in.append(dist2 / region[0] ** 2 - 1)  # >= min distance
            g_in.append(1 - dist2 / region[1] ** 2)  # <= max distance
            if st.keepout_plane:
                g_in.append(ca.dot(mpos - region[2:5], region[5:8]))
            if st.keepout_sphere:
                g_in.append(ca.sumsqr(mpos - region[8:11]) / region[11] ** 2 - 1)
        geq = ca.vertcat(*g_eq)
        gin = ca.vertcat(*g_in) if g_in else ca.SX(0, 1)
        g = ca.vertcat(geq, gin)
        lbg = np.zeros(g.numel())
        ubg = np.concatenate([np.zeros(geq.numel()), np.full(gin.numel(), np.inf)])
        self.var, self.par = var, par
        # the continuation's second stage runs on the warm solver: keep the full iteration limit
        self.nlp = CompiledNLP(var.vector, par.vector, f, g, lbg, ubg, ipopt_options(tol, max_iter),
                               warm_max_iter=None)
        self.field_at_tip = ca.Function("field_tip", [var.vector, par.vector], [mech.field_at_tip])
        self.tip_function = ca.Function("tip", [var.vector, par.vector], [tip, tip_dir])
        self.last = None
        self.build_seconds = time.perf_counter() - t0

    def bounds(self, problem: Problem, goal):
        nt = self.structure.hybrid.tube.tendons
        lo = {"ik_tension": np.zeros(nt), "ik_phi": [-4 * math.pi], "ik_magnet_direction": -np.ones(3)}
        hi = {"ik_tension": np.full(nt, problem.ik.max_tension), "ik_phi": [4 * math.pi],
              "ik_magnet_direction": np.ones(3)}
        if self.structure.place_magnet:  # a box around the allowed shell
            L, dmax = problem.tube.length, problem.ik.magnet_max_distance
            lo["ik_magnet_position"] = (np.asarray(goal) - dmax) / L
            hi["ik_magnet_position"] = (np.asarray(goal) + dmax) / L
        return self.var.pack(lo, default=-np.inf), self.var.pack(hi, default=np.inf)

    def parameters(self, problem: Problem, nodes_s, goal, goal_dir) -> np.ndarray:
        values = tube_parameters(problem, nodes_s)
        values.update(chain_parameters(problem))
        ik = problem.ik
        values["ik_base_position"] = np.asarray(problem.tube.base_position) / problem.tube.length
        values["ik_length_scale"] = problem.tube.length
        values["ik_goal"] = goal
        values["ik_goal_direction"] = goal_dir
        values["ik_weights"] = [ik.direction_weight, 1e-4, ik.max_tension, ik.magnet_max_distance,
                                POSITION_TOL, DIRECTION_TOL]
        normal = np.asarray(ik.keepout_normal if ik.keepout_normal is not None else (0, 0, 1.0))
        centre = ik.keepout_sphere_center if ik.keepout_sphere_center is not None else (0, 0, 0)
        values["ik_region"] = [ik.magnet_min_distance, ik.magnet_max_distance,
                               *ik.keepout_point, *(normal / np.linalg.norm(normal)),
                               *centre, max(ik.keepout_sphere_radius, 1e-9)]
        return self.par.pack(values)


def ik_structure(problem: Problem, model: str, place_magnet: bool) -> tuple[IKStructure, np.ndarray]:
    hs, nodes_s = structure_for(problem, model)
    ik = problem.ik
    return IKStructure(hs, place_magnet, ik.regularization, ik.keepout_normal is not None,
                       ik.keepout_sphere_center is not None and ik.keepout_sphere_radius > 0), nodes_s


def get_ik_model(st: IKStructure, problem: Problem) -> IKModel:
    key = (st, problem.solver.tolerance)
    if key not in _CACHE:
        _CACHE[key] = IKModel(st, problem.solver.tolerance)
    return _CACHE[key]


# ---------------------------------------------------------------------- helpers
def with_inputs(problem: Problem, tensions, phi, magnet_direction, magnet_position=None) -> Problem:
    """A copy of the problem with the IK inputs applied."""
    p = problem.with_tensions(tensions)
    p = replace(p, tube=replace(p.tube, base_rotation=float(phi)))
    d = np.asarray(magnet_direction, float)
    d = d / np.linalg.norm(d)
    mag = replace(p.magnet, direction=tuple(float(v) for v in d))
    if magnet_position is not None:
        mag = replace(mag, position=tuple(float(v) for v in magnet_position))
    return replace(p, magnet=mag)


def magnet_direction_for_field(magnet_position, point, field_direction) -> np.ndarray:
    """Dipole direction m^ making the field at `point` point along `field_direction`:
    B ~ (3 r^ r^T - I) m, whose inverse is (3/2 r^ r^T - I)."""
    r = np.asarray(point, float) - np.asarray(magnet_position, float)
    r /= np.linalg.norm(r)
    m = (1.5 * np.outer(r, r) - np.eye(3)) @ np.asarray(field_direction, float)
    return m / np.linalg.norm(m)


def closed_form_guess(problem: Problem, goal, goal_dir, prefer: str = "tension") -> dict:
    """Inputs from the closed-form IK (or its closest pose when it has no exact solution)."""
    rb = cf._robot(problem)
    sol = cf.inverse_kinematics(goal, goal_dir, theta_t=rb.theta_t, length=rb.length,
                                offset=rb.offset, bending_stiffness=rb.ei,
                                max_tension=rb.max_tension, n=rb.n, ball_diameter=rb.d,
                                base=rb.base, paper_checks=False, prefer=prefer)
    nt = len(problem.tube.tendons)
    if bool(sol.feasible):
        tensions = [float(sol.tension)] + [0.0] * (nt - 1)
        phi = float(sol.phi)
    else:
        close = cf._closest(problem, goal, goal_dir)
        tensions, phi = close["tendon_tensions"], close["base_rotation"]
    return {"tensions": tensions[:nt], "phi": phi, "field_direction": np.asarray(goal_dir, float)}


# ---------------------------------------------------------------------- solve
def solve_ik(problem: Problem, goal, goal_dir, model: str = "sequential",
             place_magnet: bool = False, warm: bool = False, start: int = 0, initial: dict | None = None):
    """Solve the IK NLP; returns (ik model, report, inputs dict, parameters, nodes, solution).

    `warm` starts from the last solution of the same structure; otherwise, or when that
    fails, the cold start `start` (see `START_VARIANTS`) is used, or `initial` (named
    variable blocks, e.g. another IK model's solution) when given."""
    if not problem.has_chain or problem.magnet is None:
        raise ProblemError(f"{problem.source}: chain: inverse kinematics on the mechanics model "
                           "needs a ball chain and a magnet")
    if not problem.tube.tendons:
        raise ProblemError(f"{problem.source}: tube.tendons: inverse kinematics needs a tendon")
    if problem.chain.extended_balls < 1:
        raise ProblemError(f"{problem.source}: chain.extended_balls: inverse kinematics needs at "
                           "least one extended ball")
    goal = np.asarray(goal, float)
    goal_dir = np.asarray(goal_dir, float)
    goal_dir = goal_dir / np.linalg.norm(goal_dir)
    st, nodes_s = ik_structure(problem, model, place_magnet)
    ikm = get_ik_model(st, problem)
    p = ikm.parameters(problem, nodes_s, goal, goal_dir)
    lbx, ubx = ikm.bounds(problem, goal)
    rep = None
    if warm and ikm.last is not None:
        rep = ikm.nlp.solve(ikm.last.x, p, lbx, ubx, lam_g0=ikm.last.lam_g, lam_x0=ikm.last.lam_x)
    if rep is None or not rep.success:  # cold, or a failed warm start: from the closed form
        if initial is not None:
            values = dict(initial)
            values.setdefault("ik_magnet_position", np.asarray(problem.magnet.position) / problem.tube.length)
            x0 = ikm.var.pack({k: v for k, v in values.items() if k in ikm.var.blocks})
        else:
            x0 = _initial_point(ikm, problem, goal, goal_dir, model, start)
        rep = _continuation(ikm, p, lbx, ubx, x0)
    sol = ikm.var.unpack(rep.x)
    inputs = {"tensions": sol["ik_tension"], "phi": float(sol["ik_phi"][0]),
              "magnet_direction": sol["ik_magnet_direction"] / np.linalg.norm(sol["ik_magnet_direction"]),
              "magnet_position": sol["ik_magnet_position"] * problem.tube.length if place_magnet
              else np.asarray(problem.magnet.position)}
    inputs["field_direction"] = np.asarray(ikm.field_at_tip(rep.x, p)).ravel()
    inputs["field_direction"] /= np.linalg.norm(inputs["field_direction"])
    ikm.last = rep
    return ikm, rep, inputs, p, nodes_s, sol


CONTINUATION = ((5e-3, math.radians(10.0)), (POSITION_TOL, DIRECTION_TOL))
"""Objective scales (m, rad) of the cold IK solve: a soft goal first, then the real one."""


def _continuation(ikm: IKModel, p, lbx, ubx, x0):
    """Cold IK: first with soft objective scales (the closed-form start can be centimetres
    off, and a stiff penalty then drives IPOPT into poor steps), then warm at the real ones."""
    i = ikm.par.slice("ik_weights").start
    rep = None
    for pos_scale, dir_scale in CONTINUATION:
        pk = np.array(p, dtype=float)
        pk[i + 4], pk[i + 5] = pos_scale, dir_scale
        if rep is None:
            rep = ikm.nlp.solve(x0, pk, lbx, ubx)
        else:
            rep = ikm.nlp.solve(rep.x, pk, lbx, ubx, lam_g0=rep.lam_g, lam_x0=rep.lam_x)
    return rep


START_VARIANTS = (
    "closed-form IK (least tension), field at the tube tip along the goal direction",
    "closed-form IK (longest chain), field along the goal direction",
    "closed-form IK (least tension), field along the line from the tube tip to the goal",
    "closed-form IK (least tension), the opposite magnet direction",
)
"""Cold starts tried in turn by `ik_result` until one reproduces the goal."""


def _initial_point(ikm: IKModel, problem, goal, goal_dir, model, variant: int = 0) -> np.ndarray:
    guess = closed_form_guess(problem, goal, goal_dir, "extension" if variant == 1 else "tension")
    tube_tip = np.asarray(cf.forward_result(problem, tensions=guess["tensions"],
                                            base_rotation=guess["phi"])["tube_tip"])
    field = guess["field_direction"]
    if variant == 2 and np.linalg.norm(np.asarray(goal) - tube_tip) > 1e-6:
        field = (np.asarray(goal) - tube_tip) / np.linalg.norm(np.asarray(goal) - tube_tip)
    mdir = magnet_direction_for_field(problem.magnet.position, tube_tip, field)
    if problem.chain.polarity == "proximal":
        mdir = -mdir
    if variant == 3:
        mdir = -mdir
    start = with_inputs(problem, guess["tensions"], guess["phi"], mdir)
    fm, rep, p, _ = solve_forward(start, model, refine=False)  # the IK NLP keeps this grid
    values = fm.var.unpack(rep.x)
    values["ik_tension"] = guess["tensions"]
    values["ik_phi"] = [guess["phi"]]
    values["ik_magnet_direction"] = mdir
    values["ik_magnet_position"] = np.asarray(problem.magnet.position) / problem.tube.length
    n_c = ikm.mech.tube.constraints.numel()
    lam = rep.lam_g
    if model == "coupled":
        values["ik_lambda"] = np.concatenate([lam[:n_c], lam[fm.eq_rows]])
    else:
        values["ik_lambda_tube"] = values.get("tube_lam", lam[:n_c])
        values["ik_mu_chain"] = lam[fm.eq_rows]
    return ikm.var.pack(values)


def ik_result(problem: Problem, goal, direction, model: str = "sequential",
              place_magnet: bool = False, warm: bool = False, max_starts: int | None = None) -> dict:
    """The `ik` object of docs/interface.md: solve, then re-solve forward from the found inputs.

    The cold starts of `START_VARIANTS` are tried in turn (after the warm start, with
    `warm`) until one reproduces the goal; otherwise the attempt closest to the goal is
    reported as unreachable (or failed), with the reasons."""
    from . import statics
    from .outputs import complete_ik

    t0 = time.perf_counter()
    built = set(_CACHE), set(statics._CACHE)

    def done(out: dict) -> dict:
        build = (sum(m.build_seconds for k, m in _CACHE.items() if k not in built[0])
                 + sum(m.build_seconds for k, m in statics._CACHE.items() if k not in built[1]))
        return complete_ik(out, problem, build)

    goal = np.asarray(goal, float)
    v = np.asarray(direction, float)
    if not (np.all(np.isfinite(goal)) and np.all(np.isfinite(v))) or not np.any(v):
        raise ProblemError("ik: --goal and --direction need three finite numbers each, "
                           "the direction non-zero")
    v = v / np.linalg.norm(v)
    outside = outside_reach(problem, goal) if problem.has_chain and problem.magnet else None
    if outside is not None:  # known before any solve: answer at once
        return done(_unreachable_at_once(problem, goal, v, model, outside, time.perf_counter() - t0))
    n_starts = len(START_VARIANTS) if max_starts is None else max(1, max_starts)
    plans = ([(True, 0)] if warm else []) + [(False, k) for k in range(n_starts)]
    best, tried = None, 0
    with ipopt_print_level(problem.solver.print_level):
        for use_warm, start in plans:
            tried += 1
            out = _attempt(problem, goal, v, model, place_magnet, use_warm, start)
            out["start"] = "warm" if use_warm else START_VARIANTS[start]
            if best is None or out["status"] == "solved" or _score(out) < _score(best):
                best = out
            if out["status"] == "solved":
                break
    best["solver"]["seconds"] = time.perf_counter() - t0
    best["attempts"] = tried
    if best["status"] != "solved":
        best["reason"] = _unreachable_reason(problem, goal, v, best)
    return done(best)


def outside_reach(problem: Problem, goal) -> str | None:
    """Why no pose of the robot can put its tip at `goal`, or None when that is not known.

    Two necessary conditions, in the base frame (origin at tube.base_position; the base
    rotation is about z and changes neither distance used here):

    * the tip is at most the tube length plus the extended chain, L + n d (the tube's
      axial stretch is well below the 1e-3 margin allowed), from the base;
    * the tip cannot lie in the tube's own body at the base, nor behind the base on its
      axis: the cylinder of radius OD/2 about the axis for z < OD/2 (the tube leaves the
      clamp straight along +z and the robot cannot pass through its own material).
    """
    tube = problem.tube
    chain = problem.chain
    n_d = chain.extended_balls * chain.ball_diameter if problem.has_chain else 0.0
    reach = tube.length + n_d
    rel = np.asarray(goal, float) - np.asarray(tube.base_position, float)
    dist = float(np.linalg.norm(rel))
    if dist > reach * (1 + 1e-3) + POSITION_TOL:
        return (f"the goal is {dist:.4g} m from the base, farther than the robot reaches "
                f"(tube length + n d = {reach:.4g} m)")
    rho, z = float(math.hypot(rel[0], rel[1])), float(rel[2])
    r = 0.5 * tube.outer_diameter
    if rho < r and z < r:
        where = "behind the base on its axis" if z < 0 else "inside the tube's own body at the base"
        return (f"the goal is {where} ({1e3 * rho:.3g} mm from the axis, {1e3 * z:.3g} mm along "
                f"it; the tube of radius {1e3 * r:.3g} mm leaves its base along +z)")
    return None


def _unreachable_at_once(problem: Problem, goal, v, model: str, reason: str, seconds: float) -> dict:
    """The `ik` object of a goal `outside_reach` rules out: no mechanics solve; the closest
    pose is the closed form's (`closedform._closest`: the nearest tip it reaches with the
    requested direction), and its distance is the position error."""
    closest = cf._closest(problem, goal, v) | {"model": "closed-form"}
    return {"model": model, "status": "unreachable", "reason": reason,
            "goal": goal.tolist(), "direction": v.tolist(),
            "tendon_tensions": closest["tendon_tensions"], "base_rotation": closest["base_rotation"],
            "field_direction": closest["field_direction"],
            "magnet": {"position": list(problem.magnet.position) if problem.magnet else None,
                       "direction": list(problem.magnet.direction) if problem.magnet else None},
            "tip": closest["tip"], "tip_direction": closest["tip_direction"],
            "position_error": closest["distance"], "direction_error": 0.0,
            "stable": None, "forward": None, "closest": closest, "attempts": 0,
            "solver": {"status": "not solved (outside the reachable set)", "iterations": 0,
                       "seconds": seconds, "max_violation": None},
            "units": {"length": "m", "angle": "rad", "force": "N"}}


def _score(out: dict) -> float:
    """How far an attempt is from the goal (mm + deg), valid attempts first."""
    valid = out["forward"]["status"] == "solved" and bool(out["forward"]["stable"])
    return (0.0 if valid else 1e6) + 1e3 * out["position_error"] + math.degrees(out["direction_error"])


def _attempt(problem, goal, v, model, place_magnet, warm, start) -> dict:
    initial = None
    if place_magnet and not warm:
        # the magnet stays put first (a well-posed start), then it is released
        *_, fixed_sol = solve_ik(problem, goal, v, model, False, False, start)
        initial = fixed_sol
    ikm, rep, inputs, p, nodes_s, sol = solve_ik(problem, goal, v, model, place_magnet, warm, start, initial)
    found = with_inputs(problem, inputs["tensions"], inputs["phi"], inputs["magnet_direction"],
                        inputs["magnet_position"] if place_magnet else None)
    fwd = _round_trip(found, model, ikm, sol)
    if fwd["status"] == "solved":
        tip, tdir = np.asarray(fwd["tip"]), np.asarray(fwd["tip_direction"])
    else:  # no equilibrium from there: report where the IK itself put the tip
        tip, tdir = (np.asarray(a).ravel() for a in ikm.tip_function(rep.x, p))
    pos_err = float(np.linalg.norm(tip - goal))
    dir_err = float(np.arccos(np.clip(tdir @ v, -1.0, 1.0)))
    problems = []
    # a search direction too small at a feasible point is IPOPT's way of saying it cannot
    # improve further; the round trip decides whether that point is a solution
    converged = rep.success or (rep.status == "Search_Direction_Becomes_Too_Small" and rep.max_violation < 1e-9)
    if not converged:
        problems.append(f"IPOPT: {rep.status} (max constraint violation {rep.max_violation:.2e})")
    if fwd["status"] != "solved":
        problems.append(f"forward re-solve failed: {fwd.get('reason')}")
    elif not fwd["stable"]:
        problems.append("the equilibrium found is not a stable minimum")
    if pos_err > POSITION_TOL:
        problems.append(f"position residual {1e3 * pos_err:.3f} mm > {1e3 * POSITION_TOL:.1f} mm")
    if dir_err > DIRECTION_TOL:
        problems.append(f"direction residual {math.degrees(dir_err):.3f} deg > {math.degrees(DIRECTION_TOL):.1f} deg")
    if problems:
        status = "unreachable" if converged and fwd["status"] == "solved" and fwd["stable"] else "failed"
    else:
        status = "solved"
    out = {
        "model": model,
        "status": status,
        "reason": "; ".join(problems) if problems else None,
        "goal": goal.tolist(),
        "direction": v.tolist(),
        "tendon_tensions": [float(t) for t in inputs["tensions"]],
        "base_rotation": float(inputs["phi"]),
        "field_direction": inputs["field_direction"].tolist(),
        "magnet": {"position": [float(c) for c in inputs["magnet_position"]],
                   "direction": [float(c) for c in inputs["magnet_direction"]]},
        "tip": tip.tolist(),
        "tip_direction": tdir.tolist(),
        "position_error": pos_err,
        "direction_error": dir_err,
        "stable": fwd.get("stable"),
        "forward": fwd,
        "solver": rep.as_dict() | {"ipopt_seconds": rep.seconds, "objective": rep.f},
        "units": {"length": "m", "angle": "rad", "force": "N"},
    }
    if status != "solved":
        out["closest"] = {"tip": tip.tolist(), "tip_direction": tdir.tolist(),
                          "distance": pos_err, "direction_error": dir_err}
    return out


def _unreachable_reason(problem, goal, v, out) -> str:
    """The attempt's problems plus what bounds the goal: closed form, tensions, magnet region."""
    reasons = [out["reason"]] if out.get("reason") else []
    cfr = cf.ik_result(problem, goal, v)
    if cfr["status"] != "solved":
        reasons.append(f"closed form: {cfr['reason']}")
    at_bound = [f"tendon {i} at {'zero' if t < 1e-6 else 'ik.max_tension'}"
                for i, t in enumerate(out["tendon_tensions"]) if t < 1e-6 or t > problem.ik.max_tension - 1e-6]
    if at_bound:
        reasons.append("bounds active: " + ", ".join(at_bound))
    if out["magnet"]["position"] != list(problem.magnet.position):
        dist = np.linalg.norm(np.asarray(out["magnet"]["position"]) - goal)
        reasons.append(f"magnet region: distance to goal {dist:.3f} m (allowed {problem.ik.magnet_min_distance}"
                       f" to {problem.ik.magnet_max_distance} m)")
    reasons.append(f"best of {out['attempts']} starts")
    return "; ".join(reasons)


def _round_trip(found: Problem, model: str, ikm: IKModel, sol: dict) -> dict:
    """Forward statics from the found inputs, started at the IK's mechanical state: an
    energy minimisation, so a saddle or a non-equilibrium moves away and is caught."""
    st, nodes_s = structure_for(found, model)
    fm = get_model(st, found.solver.tolerance, found.solver.max_iterations)
    p = fm.parameters(found, nodes_s)
    values = {k: v for k, v in sol.items() if k in fm.var.blocks}
    if model == "sequential":
        values["tube_lam"] = sol["ik_lambda_tube"]
    x0 = fm.var.pack(values)
    # multipliers of the IK's equilibrium conditions are those of the forward problem
    lam = np.zeros(fm.nlp.ng)
    n_c = fm.n_tube_rows
    if model == "coupled":
        lam[:n_c] = sol["ik_lambda"][:n_c]
        lam[fm.eq_rows] = sol["ik_lambda"][n_c:]
    else:
        lam[:n_c] = sol["ik_lambda_tube"]
        lam[fm.eq_rows] = sol["ik_mu_chain"]
    t0 = time.perf_counter()
    rep = fm.nlp.solve(x0, p, lam_g0=lam)
    if not rep.success:  # not an equilibrium IPOPT can confirm from there: a plain solve
        rep = fm.nlp.solve(x0, p)
    fm.judge(rep, p)
    return result_object(found, model, fm, rep, p, nodes_s, time.perf_counter() - t0)
