"""Inverse kinematics on the mechanics model, including magnet placement (paper III-B,
design card "solve inverse kinematics including magnet placement").

Unknowns (the free inputs, `FREE_NAMES`; the default is the first three): the tendon
tensions (0 <= tau <= ik.max_tension), the base rotation phi, the external magnet's unit
dipole direction, its position (``magnet-position`` or ``place_magnet``, kept in the
allowed region of the ``[ik]`` table and clear of the robot, see `keepout_body`), the
insertion (the robot's base moved along world z, ik.insertion_min .. ik.insertion_max;
the magnet stays where it is in the world) and the extension (the number of extended
balls, an integer: one NLP structure per count, solved in the order `rank_extensions`
gives, stopping at the first that meets the goal; otherwise the closest stable pose of
all counts is reported). An input that is not free keeps its problem-file value (bounds
lower = upper). The mechanical equilibrium is written as
constraints of the same NLP, not as an inner minimisation:

* coupled:    grad_x [U_tube + U_chain + lambda^T h(x)] = 0,  h(x) = 0
* sequential: grad_y [U_tube + lambda^T c(y)] = 0, c(y) = 0 (the tube alone) and
              grad_z [U_chain + mu^T h_c(y, z)] = 0, h_c = 0 (the chain on that tube)

with h the tube kinematics and chain equalities (unit dipoles, touching balls, wire). With
``ik.tube_fit`` (a one-tendon tube, sequential) the tube's rows are replaced by X - X^fit(tau,
phi, insertion) = 0 on its node states (`hybrid_casadi.tube_fit`; the tube alone then gives the
round trip its start).
The non-penetration inequalities are kept as plain constraints (an equilibrium with an
active non-adjacent contact is not sought here); the round trip re-checks everything.

Objective (dimensionless): (|tip - p_g| / 0.1 mm)^2 + w (1 - v . v_g) / (1 - cos 0.5 deg)
+ a small regularisation: least tension (sum (tau / tau_max)^2) or the magnet as far from
the goal as allowed (-(|p_m - p_g| / d_max)^2). The goal is thus a stiff penalty whose
residual is reported; a reachable goal is met exactly up to the regularisation. A warm
continuation step (`_direction_path`) adds a proximal term, `PROX_WEIGHT` times the squared
change of phi, the magnet pose and the insertion from the step's start: it makes the solution
isolated where the goal leaves a family of inputs (docs/dexterity.md, 'Continuation').

Initial guess: the closed-form IK (section III-B), turned into a magnet direction that
makes that field at the tube tip, then a forward solve from those inputs.
After the solve a forward re-solve from the found inputs (the round trip) gives
`position_error`, `direction_error` and stability; only a stable, reproducing solution
within 0.1 mm and 0.5 deg is `solved`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from . import closedform as cf
from . import tube_fit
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
FREE_NAMES = ("tension", "rotation", "magnet-direction", "magnet-position", "insertion", "extension")
"""The inputs inverse kinematics may solve for (``--free``, docs/interface.md)."""
DEFAULT_FREE = ("tension", "rotation", "magnet-direction")
KEEPOUT_POWER = 8
"""Exponent P of the smooth keep-out body around the magnet (`keepout_body`)."""
PROX_WEIGHT = 1e-6
"""Weight of the proximal term of the IK objective: sum ((u - u_start) / scale)^2 over phi (rad),
the magnet direction, the magnet position and the insertion (/ L, scale `PROX_POSITION_SCALE`).
Everything free, the goal (5 conditions) leaves a family of inputs: without it the KKT matrix
is singular along that family and every warm step creeps (IPOPT: 40-300 iterations)."""
PROX_POSITION_SCALE = 0.1
"""Positions are variables / L; 0.1 of the tube length (1 cm for the paper's robot)."""
LEAN_WARM_HESSIAN = True
"""The warm continuation steps (`_direction_path`) solve with a Lagrangian Hessian that leaves
out the second derivatives of the stationarity rows holding the external field
(`IKModel.field_rows`, `solve.CompiledNLP.lean_hessian`). Those rows are the inner
equilibrium's gradient, so their curvature is the field's third derivatives: 1.0 million of
the exact Hessian's 1.01 million instructions with the exact field (45 thousand left). Their
multipliers are the objective's sensitivity to the equilibrium, which vanishes where the goal
is met (only the 1e-4 tension and 1e-6 proximal terms remain), so near a met goal the
approximation is the exact Hessian and IPOPT's local convergence stays fast; the KKT
conditions, hence the points accepted, are unchanged. A step that fails is halved
(`PATH_HALVINGS`), then redone by the exact-Hessian continuation. Paper robot, exact field, a
24-direction circle's 27 warm steps: 8.6 against 15.2 ms an iteration, 232 against 221
iterations, the same solutions to 4e-7 (scaled variables); `scripts/bench_ik.py --circle 24`:
warm solves' median 46 against 79 ms (2026-12-20). Not for cold solves (no met goal, the
multipliers are not small: 2.7 times the iterations, docs/performance.md)."""
FIT_IDLE_BLOCKS = ("tube_Y", "tube_W")
"""The tube's stage unknowns, in no row of a fitted-tube IK: left out of IPOPT's problem
(`solve.CompiledNLP`'s ``idle``; 0 in its answers)."""


def parse_free(free=None, place_magnet: bool = False) -> frozenset[str]:
    """The set of free inputs from ``--free NAMES`` (a comma-separated string or names).

    ``None`` is the default set (tension, rotation, magnet-direction); ``place_magnet``
    adds ``magnet-position``. An unknown name raises `ProblemError` (one line)."""
    if free is None:
        names = set(DEFAULT_FREE)
    elif isinstance(free, str):
        names = {n.strip() for n in free.split(",") if n.strip()}
    else:
        names = {str(n).strip() for n in free}
    unknown = sorted(names - set(FREE_NAMES))
    if unknown:
        raise ProblemError(f"--free: unknown input(s) {', '.join(unknown)}; expected names from "
                           f"{', '.join(FREE_NAMES)}")
    if place_magnet:
        names.add("magnet-position")
    return frozenset(names)


def keepout_body(point, magnet_position, axis, radius, half_length, delta):
    """Smooth, conservative keep-out of the magnet's cylinder (CasADi or numpy).

    g(p) = ((rho^2 / A^2)^(P/2) + (z^2 / B^2)^(P/2))^(1/P) - 1 >= 0, with z = (p - c) . a,
    rho^2 = |p - c|^2 - z^2, A = 2^(1/P) (R + delta), B = 2^(1/P) (H + delta), P = 8.

    The body g < 0 contains the box rho <= R + delta, |z| <= H + delta (its corner has
    g = 0), which contains every point within delta of the cylinder (radius R, half length
    H): so g(p) >= 0 implies a signed distance from p to the cylinder of at least delta.
    It is smooth away from the magnet's centre and overestimates the cylinder by at most
    the factor 2^(1/8) = 1.09 of R + delta and H + delta (docs/dexterity.md).
    """
    a = axis / _norm(axis)
    rel = point - magnet_position
    z = _dot(rel, a)
    rho2 = _dot(rel, rel) - z * z
    f = 2.0 ** (1.0 / KEEPOUT_POWER)
    A, B = f * (radius + delta), f * (half_length + delta)
    h = KEEPOUT_POWER // 2
    return ((rho2 / A**2) ** h + (z * z / B**2) ** h) ** (1.0 / KEEPOUT_POWER) - 1.0


def _symbolic(*xs) -> bool:
    return any(isinstance(x, ca.SX | ca.MX) for x in xs)


def _norm(v):
    return ca.norm_2(v) if _symbolic(v) else float(np.linalg.norm(v))


def _dot(a, b):
    return ca.dot(a, b) if _symbolic(a, b) else float(np.dot(np.ravel(a), np.ravel(b)))


@dataclass(frozen=True)
class IKStructure:
    hybrid: HybridStructure
    place_magnet: bool
    regularization: str
    keepout_plane: bool
    keepout_sphere: bool
    insertion: bool = False
    clearance: bool = False  # the body-aware keep-out (with place_magnet)
    tube_fit: bool = False  # the sequential tube as a fit of (tension, rotation) (`ik.tube_fit`)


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
            mpos_var = var.add("ik_magnet_position", 3)
            mpos = mpos_var * par.add("ik_length_scale", 1)
        else:
            mpos = par.add("magnet_position", 3)
        base_p = par.add("ik_base_position", 3)  # / L
        if st.insertion:  # the base moved along world z, / L
            ins_var = var.add("ik_insertion", 1)
            base_p = base_p + ca.vertcat(0, 0, ins_var)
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
        elif st.tube_fit:  # the tube's node states tied to its fit; its stage unknowns are in no row
            n_fit = 7 * hs.tube.intervals
            fit_coef = ca.reshape(par.add("ik_tube_fit", tube_fit.basis_size() * n_fit), tube_fit.basis_size(), n_fit)
            fitted = tube_fit.fitted_node_states(fit_coef, tension[0], phi, base_p, hs.tube.intervals,
                                                 par.add("ik_tube_fit_range", 1))
            mu = var.add("ik_mu_chain", eq.numel())
            kkt = ca.gradient(mech.energy_chain / e_ref + ca.dot(mu, eq), z)
            g_eq = [ca.vec(tube.X) - fitted, eq, kkt]
        else:
            lam_t = var.add("ik_lambda_tube", c.numel())
            mu = var.add("ik_mu_chain", eq.numel())
            kkt_t = ca.gradient(mech.energy_tube / e_ref + ca.dot(lam_t, c), y)
            kkt_c = ca.gradient(mech.energy_chain / e_ref + ca.dot(mu, eq), z)
            kkt = ca.vertcat(kkt_t, kkt_c)
            g_eq = [c, eq, kkt_t, kkt_c]
        # the stationarity rows that hold the external field (they depend on the magnet's
        # direction): their curvature is the field's third derivatives (with the exact field,
        # nearly all of the Lagrangian Hessian's work), left out of the warm steps' Hessian
        # (`LEAN_WARM_HESSIAN`)
        first_kkt = sum(int(b.numel()) for b in g_eq) - int(kkt.numel())
        field_rows = first_kkt + np.asarray(ca.jacobian_sparsity(kkt, mdir).row(), dtype=int)
        self.field_rows = np.unique(field_rows)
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
        # proximal term (`PROX_WEIGHT`): the inputs the goal leaves free (the magnet pose, phi
        # and insertion trade off) are held near the start's values `ik_prox_ref`
        prox_u = [phi, mdir]
        if st.place_magnet:
            prox_u.append(mpos_var / PROX_POSITION_SCALE)
        if st.insertion:
            prox_u.append(ins_var / PROX_POSITION_SCALE)
        prox_u = ca.vertcat(*prox_u)
        prox_ref = par.add("ik_prox_ref", prox_u.numel())
        self.prox_blocks = [b for b in ("ik_phi", "ik_magnet_direction", "ik_magnet_position", "ik_insertion")
                            if b in var.blocks]
        f += par.add("ik_prox_weight", 1) * ca.sumsqr(prox_u - prox_ref)
        g_in = list(mech.ineq)
        if st.place_magnet:
            dist2 = ca.sumsqr(mpos - goal)
            g_in.append(dist2 / region[0] ** 2 - 1)  # >= min distance
            g_in.append(1 - dist2 / region[1] ** 2)  # <= max distance
            if st.keepout_plane:
                g_in.append(ca.dot(mpos - region[2:5], region[5:8]))
            if st.keepout_sphere:
                g_in.append(ca.sumsqr(mpos - region[8:11]) / region[11] ** 2 - 1)
            if st.clearance:  # every tube node and extended ball clear of the magnet's body
                cl = par.add("ik_clearance", 4)  # R, H, delta_tube, delta_ball (m)
                for j in range(hs.tube.intervals + 1):
                    g_in.append(keepout_body(tube.node_position(j), mpos, mdir, cl[0], cl[1], cl[2]))
                for q in P[hs.inside_balls:]:
                    g_in.append(keepout_body(q, mpos, mdir, cl[0], cl[1], cl[3]))
        geq = ca.vertcat(*g_eq)
        gin = ca.vertcat(*g_in) if g_in else ca.SX(0, 1)
        g = ca.vertcat(geq, gin)
        idle_index = None  # with the fitted tube its stage unknowns are in no row: out of IPOPT's problem
        if st.tube_fit:
            idle_index = np.concatenate([np.arange(var.size)[var.slice(b)] for b in FIT_IDLE_BLOCKS])
        lbg = np.zeros(g.numel())
        ubg = np.concatenate([np.zeros(geq.numel()), np.full(gin.numel(), np.inf)])
        self.var, self.par = var, par
        # the dexterity continuation's small warm steps stop early (PATH_MAX_ITER, the capped
        # warm solver) and fall back to a cold-solver continuation; every other warm solve
        # (the continuation's second stage, a warm start from the last goal) passes
        # capped=False and keeps the full limit
        self.nlp = CompiledNLP(var.vector, par.vector, f, g, lbg, ubg, ipopt_options(tol, max_iter),
                               warm_max_iter=PATH_MAX_ITER,
                               lean_rows=self.field_rows if LEAN_WARM_HESSIAN else None,
                               idle=idle_index)
        self.field_at_tip = ca.Function("field_tip", [var.vector, par.vector], [mech.field_at_tip])
        self.tip_function = ca.Function("tip", [var.vector, par.vector], [tip, tip_dir])
        self.last = None
        self.build_seconds = time.perf_counter() - t0

    def bounds(self, problem: Problem, goal, free: frozenset[str] = frozenset(DEFAULT_FREE)):
        nt = self.structure.hybrid.tube.tendons
        L = problem.tube.length
        lo = {"ik_tension": np.zeros(nt), "ik_phi": [-4 * math.pi], "ik_magnet_direction": -np.ones(3)}
        hi = {"ik_tension": np.full(nt, problem.ik.max_tension), "ik_phi": [4 * math.pi],
              "ik_magnet_direction": np.ones(3)}
        if "tension" not in free:  # an input that is not free keeps its value
            lo["ik_tension"] = hi["ik_tension"] = [t.tension for t in problem.tube.tendons]
        if "rotation" not in free:
            lo["ik_phi"] = hi["ik_phi"] = [problem.tube.base_rotation]
        if "magnet-direction" not in free:
            d = np.asarray(problem.magnet.direction, float)
            lo["ik_magnet_direction"] = hi["ik_magnet_direction"] = d / np.linalg.norm(d)
        if self.structure.insertion:
            lo["ik_insertion"] = [problem.ik.insertion_min / L]
            hi["ik_insertion"] = [problem.ik.insertion_max / L]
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
        # the tube between nodes: every centreline point is within half the longest interval
        # (arc length, the stretch is ~1e-5) of a node, so the node spheres are inflated by it
        h = 0.5 * float(np.max(np.diff(nodes_s))) * (1 + 1e-3)
        values["ik_clearance"] = [0.5 * problem.magnet.diameter, 0.5 * problem.magnet.length,
                                  ik.magnet_clearance + 0.5 * problem.tube.outer_diameter + h,
                                  ik.magnet_clearance + 0.5 * problem.chain.ball_diameter]
        values["ik_prox_weight"] = [0.0]  # on in warm continuation steps only (`anchored`)
        if self.structure.tube_fit:
            fit = tube_fit.fit_for(problem, self.structure.hybrid, nodes_s)
            if fit is None:
                raise RuntimeError("the tube fit of this structure cannot serve this problem")
            values["ik_tube_fit"] = fit.coefficients.T  # packed column-major: (basis, 7 n)
            values["ik_tube_fit_range"] = [fit.max_tension]
        return self.par.pack(values)

    def anchored(self, p, x, weight: float = PROX_WEIGHT) -> np.ndarray:
        """``p`` with the proximal term (`PROX_WEIGHT`) on, its reference the inputs of ``x``."""
        x = np.asarray(x, float)
        ref = [x[self.var.slice(b)] / (PROX_POSITION_SCALE if b in ("ik_magnet_position", "ik_insertion") else 1.0)
               for b in self.prox_blocks]
        out = np.array(p, dtype=float)
        out[self.par.slice("ik_prox_ref")] = np.concatenate(ref)
        out[self.par.slice("ik_prox_weight")] = weight
        return out


def ik_structure(problem: Problem, model: str, place_magnet: bool,
                 insertion: bool = False) -> tuple[IKStructure, np.ndarray]:
    hs, nodes_s = structure_for(problem, model)
    ik = problem.ik
    # ``ik.tube_fit``: the sequential IK of a one-tendon tube carries the tube as a fit of the
    # tension and the rotation (`hybrid_casadi.tube_fit`: node states tied to it by 7 n rows)
    # instead of its equilibrium rows, when the fit is within `tube_fit.FIT_TOLERANCE`
    fitted = ik.tube_fit and tube_fit.fit_for(problem, hs, nodes_s) is not None
    return IKStructure(hs, place_magnet, ik.regularization, ik.keepout_normal is not None,
                       ik.keepout_sphere_center is not None and ik.keepout_sphere_radius > 0,
                       insertion, place_magnet, fitted), nodes_s


def get_ik_model(st: IKStructure, problem: Problem) -> IKModel:
    key = (st, problem.solver.tolerance)
    if key not in _CACHE:
        _CACHE[key] = IKModel(st, problem.solver.tolerance)
    return _CACHE[key]


# ---------------------------------------------------------------------- helpers
def with_inputs(problem: Problem, tensions, phi, magnet_direction, magnet_position=None,
                insertion: float = 0.0, extended_balls: int | None = None) -> Problem:
    """A copy of the problem with the IK inputs applied (``insertion``, m, moves the base
    along world z; ``extended_balls`` sets the chain's extension)."""
    p = problem.with_tensions(tensions)
    base = np.asarray(p.tube.base_position, float) + np.array([0.0, 0.0, float(insertion)])
    p = replace(p, tube=replace(p.tube, base_rotation=float(phi),
                                base_position=tuple(float(c) for c in base)))
    if extended_balls is not None:
        p = replace(p, chain=replace(p.chain, extended_balls=int(extended_balls)))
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


# ---------------------------------------------------------------------- starts
FOLD_MAX = math.radians(84.0)
"""About the largest fold of the chain against the tube's tip tangent seen in the mechanics."""


def extension_counts(problem: Problem, free: frozenset[str]) -> list[int]:
    """The extended-ball counts the IK may use: the problem's, or with ``extension`` free
    ik.extended_balls_min .. ik.extended_balls_max (at most chain.total_balls)."""
    if "extension" not in free:
        return [problem.chain.extended_balls]
    hi = min(problem.ik.extended_balls_max, problem.chain.total_balls)
    counts = list(range(max(1, problem.ik.extended_balls_min), hi + 1))
    if not counts:
        raise ProblemError(f"{problem.source}: ik.extended_balls_min: no count between "
                           f"{problem.ik.extended_balls_min} and min(ik.extended_balls_max, "
                           f"chain.total_balls) = {hi}")
    return counts


def rank_extensions(problem: Problem, goal, goal_dir, free: frozenset[str]) -> list[dict]:
    """Candidate (extension, insertion) pairs, best first (paper III-B, insertion added).

    For n extended balls the straight chain puts the tube tip at q = p_g - n d v. The
    constant-curvature tube reaches it when |q_xy - b_xy| = l (1 - cos k) / k for some
    k <= k_max, and then needs the insertion z_q - b_z - l sin k / k (free within the
    ik.insertion bounds, else 0). Each candidate gives the closed-form inputs (tension
    for k on tendon 0, phi = atan2(q_y, q_x) - theta_t, insertion), its `residual` (m, how far
    the tube tip misses q) and its `fold` (rad, the angle between the tube's tip tangent
    and v that the magnet must bend the chain through). Sorted by residual (in 1 mm steps),
    then whether the fold exceeds `FOLD_MAX`, then the count closest to the problem's
    chain.extended_balls (the operator's nominal extension: one or two balls out are hard to
    hold stably, see docs/dexterity.md), then the fold."""
    from scipy.optimize import brentq

    from .closedform.workspace import k_max

    rb = cf._robot(problem)
    L = rb.length
    kmax = k_max(L, rb.offset, rb.ei, rb.max_tension)
    goal, v = np.asarray(goal, float), np.asarray(goal_dir, float)
    v = v / np.linalg.norm(v)

    def lateral(k):
        return L * (1 - math.cos(k)) / k if k > 1e-12 else 0.5 * L * k

    ins_free = "insertion" in free
    out = []
    for n in extension_counts(problem, free):
        q = goal - n * rb.d * v - rb.base
        r = math.hypot(q[0], q[1])
        if r >= lateral(kmax):
            k, res_r = kmax, r - lateral(kmax)
        else:
            k, res_r = (brentq(lambda kk, r=r: lateral(kk) - r, 1e-12, kmax) if r > lateral(1e-12) else 2 * r / L), 0.0
        axial = L * math.sin(k) / k if k > 1e-12 else L
        need = q[2] - axial
        ins = float(np.clip(need, problem.ik.insertion_min, problem.ik.insertion_max)) if ins_free else 0.0
        res = math.hypot(res_r, need - ins)
        psi = math.atan2(q[1], q[0]) if r > 0 else problem.tube.base_rotation + rb.theta_t
        t = np.array([math.sin(k) * math.cos(psi), math.sin(k) * math.sin(psi), math.cos(k)])
        fold = math.acos(float(np.clip(t @ v, -1.0, 1.0)))
        nt = len(problem.tube.tendons)
        tension = min(float(k * rb.ei / (rb.offset * L)), problem.ik.max_tension)
        out.append({"extended_balls": n, "insertion": ins, "residual": res, "fold": fold,
                    "tensions": [tension] + [0.0] * (nt - 1), "phi": psi - rb.theta_t,
                    "tube_tip": (rb.base + np.array([r * math.cos(psi), r * math.sin(psi), axial + ins])
                                 if r > 0 else rb.base + np.array([0, 0, L + ins])).tolist()})
    n0 = problem.chain.extended_balls
    out.sort(key=lambda c: (round(c["residual"] * 1e3), c["fold"] > FOLD_MAX,
                            abs(c["extended_balls"] - n0), c["fold"]))
    return out


def magnet_starts(problem: Problem, goal, goal_dir, tube_tip) -> list[dict]:
    """Magnet poses to start from: on the chain's axis ahead of the goal (field along m,
    the strongest) and beside the goal away from the tube (field along -m), at 1.2 times
    ik.magnet_min_distance, with the dipole making the field at the goal point along v."""
    goal, v = np.asarray(goal, float), np.asarray(goal_dir, float)
    sign = -1.0 if problem.chain.polarity == "proximal" else 1.0
    dist = 1.2 * max(problem.ik.magnet_min_distance, 0.5 * math.hypot(problem.magnet.diameter,
                                                                       problem.magnet.length) + 0.01)
    dist = min(dist, 0.5 * (problem.ik.magnet_min_distance + problem.ik.magnet_max_distance))
    away = goal - np.asarray(tube_tip, float)
    away -= (away @ v) * v
    if np.linalg.norm(away) < 1e-9:
        away = np.cross(v, [0.0, 1.0, 0.0]) if abs(v[1]) < 0.9 else np.cross(v, [1.0, 0.0, 0.0])
    away /= np.linalg.norm(away)
    return [{"magnet_position": (goal + dist * v).tolist(), "magnet_direction": (sign * v).tolist()},
            {"magnet_position": (goal + dist * away).tolist(), "magnet_direction": (-sign * v).tolist()}]


# ---------------------------------------------------------------------- solve
def solve_ik(problem: Problem, goal, goal_dir, model: str = "sequential",
             place_magnet: bool = False, warm: bool = False, start: int = 0, initial: dict | None = None,
             *, free=None, hint: dict | None = None, from_rep=None, from_dir=None, from_goal=None,
             hold_magnet: bool = False, release=None, path_fallback: bool | None = None):
    """Solve the IK NLP; returns (ik model, report, inputs dict, parameters, nodes, solution).

    `warm` starts from the last solution of the same structure; otherwise, or when that
    fails, the cold start `start` (see `START_VARIANTS`) is used, or `initial` (named
    variable blocks, e.g. another IK model's solution) when given, or `hint` (inputs:
    tensions, phi, insertion, magnet_position, magnet_direction) through a forward solve.
    `from_rep` (a `SolveReport` of the same structure, e.g. a neighbouring direction's)
    is a warm start, walked from its goal direction `from_dir` to `goal_dir` and, with
    ``from_goal`` (m), from its goal to ``goal`` (`_direction_path`; ``path_fallback``: its
    ``cold_fallback``). ``free`` is the
    set of free inputs (`parse_free`; ``place_magnet`` adds magnet-position); ``hold_magnet``
    keeps a placed magnet at ``problem.magnet.position`` (its bounds closed). ``release`` (the
    report of a held-magnet solve of the same structure and goal) starts the solve warm from
    that point, with its multipliers and the proximal term anchored there (`RELEASE_WARM`);
    when that fails, the cold continuation starts from its point."""
    if not problem.has_chain or problem.magnet is None:
        raise ProblemError(f"{problem.source}: chain: inverse kinematics on the mechanics model "
                           "needs a ball chain and a magnet")
    if not problem.tube.tendons:
        raise ProblemError(f"{problem.source}: tube.tendons: inverse kinematics needs a tendon")
    if problem.chain.extended_balls < 1:
        raise ProblemError(f"{problem.source}: chain.extended_balls: inverse kinematics needs at "
                           "least one extended ball")
    free = parse_free(free, place_magnet)
    place_magnet = "magnet-position" in free
    goal = np.asarray(goal, float)
    goal_dir = np.asarray(goal_dir, float)
    goal_dir = goal_dir / np.linalg.norm(goal_dir)
    st, nodes_s = ik_structure(problem, model, place_magnet, "insertion" in free)
    ikm = get_ik_model(st, problem)
    p = ikm.parameters(problem, nodes_s, goal, goal_dir)
    lbx, ubx = ikm.bounds(problem, goal, free)
    if hold_magnet and place_magnet:
        held = ikm.var.slice("ik_magnet_position")
        lbx[held] = ubx[held] = np.asarray(problem.magnet.position, float) / problem.tube.length
    rep = None
    if from_rep is not None:
        rep = _direction_path(ikm, p, lbx, ubx, from_rep, from_dir, goal_dir, from_goal, path_fallback)
    elif warm and ikm.last is not None:
        rep = ikm.nlp.solve(ikm.last.x, ikm.anchored(p, ikm.last.x), lbx, ubx, lam_g0=ikm.last.lam_g,
                            lam_x0=ikm.last.lam_x,
                            capped=False)
    elif release is not None:
        rep = ikm.nlp.solve(release.x, ikm.anchored(p, release.x), lbx, ubx, lam_g0=release.lam_g,
                            lam_x0=release.lam_x, capped=False)
        if not converged_point(rep):
            initial = ikm.var.unpack(release.x)
    if from_rep is None and (rep is None or not converged_point(rep)):  # cold, or a failed warm start
        if initial is not None:
            values = dict(initial)
            values.setdefault("ik_magnet_position", np.asarray(problem.magnet.position) / problem.tube.length)
            x0 = ikm.var.pack({k: v for k, v in values.items() if k in ikm.var.blocks})
        else:
            x0 = _initial_point(ikm, problem, goal, goal_dir, model, start, hint)
        rep = _continuation(ikm, p, lbx, ubx, np.clip(x0, lbx, ubx))
    sol = ikm.var.unpack(rep.x)
    L = problem.tube.length
    inputs = {"tensions": sol["ik_tension"], "phi": float(sol["ik_phi"][0]),
              "magnet_direction": sol["ik_magnet_direction"] / np.linalg.norm(sol["ik_magnet_direction"]),
              "magnet_position": sol["ik_magnet_position"] * L if place_magnet
              else np.asarray(problem.magnet.position),
              "insertion": float(sol["ik_insertion"][0]) * L if st.insertion else 0.0,
              "extended_balls": problem.chain.extended_balls}
    inputs["field_direction"] = np.asarray(ikm.field_at_tip(rep.x, p)).ravel()
    inputs["field_direction"] /= np.linalg.norm(inputs["field_direction"])
    ikm.last = rep
    return ikm, rep, inputs, p, nodes_s, sol


def converged_point(rep) -> bool:
    """An IK solve ended at a point worth judging: IPOPT converged, or its search direction
    became too small at a feasible point (max violation < 1e-9: IPOPT's way of saying it
    cannot improve further; the forward re-solve decides whether that point is a solution)."""
    return bool(rep.success or (rep.status == "Search_Direction_Becomes_Too_Small" and rep.max_violation < 1e-9))


CONTINUATION = ((5e-3, math.radians(10.0)), (POSITION_TOL, DIRECTION_TOL))
"""Objective scales (m, rad) of the cold IK solve: a soft goal first, then the real one."""


SOFT_STAGE_MAX_ITER = 150
"""Iteration limit of the cold IK's first (soft) stage (`_continuation`); a soft stage that
ends without converging ends the cold solve (its report is returned, the stiff stage is not
run). Measured on 100 cold-type IK solves of three circles of the mechanics workspace (depth
95 mm, every input free, exact field, 2026-12-21): the soft stage converged in 67, 7 of them after more
than 150 iterations, none of which led to a met direction; it ran to the former limit (300)
in 31, none of which led to a met direction either (the one met direction among their
attempts came through the fixed-magnet structure that `_attempt` tries next), and the stiff
stage after them took 2-16 s each. See docs/performance.md, "Cold IK: a short soft stage"."""


def _continuation(ikm: IKModel, p, lbx, ubx, x0, warm=None):
    """Cold IK: first with soft objective scales (the closed-form start can be centimetres
    off, and a stiff penalty then drives IPOPT into poor steps), then warm at the real ones.
    ``warm``: a neighbouring solution's report, whose multipliers start the first stage. The
    soft stage stops after `SOFT_STAGE_MAX_ITER` iterations; when it fails, so does the cold
    solve (its report is returned)."""
    i = ikm.par.slice("ik_weights").start
    rep = warm
    for stage, (pos_scale, dir_scale) in enumerate(CONTINUATION):
        pk = np.array(p, dtype=float)
        pk[i + 4], pk[i + 5] = pos_scale, dir_scale
        cap = SOFT_STAGE_MAX_ITER if stage == 0 else None
        if rep is None:
            rep = ikm.nlp.solve(x0, pk, lbx, ubx, max_iter=cap)
        else:
            rep = ikm.nlp.solve(rep.x, pk, lbx, ubx, lam_g0=rep.lam_g, lam_x0=rep.lam_x, capped=False, max_iter=cap)
        if stage == 0 and not converged_point(rep):
            break
    return rep


PATH_MAX_ITER = 40
"""Iteration cap of one warm step of `_direction_path` before its fallback."""
PATH_STEP = math.radians(15.0)
"""Largest change of the goal direction per warm step of `_direction_path`. With the proximal
term (`PROX_WEIGHT`) a 15 deg step takes 5-12 iterations (the paper robot, every input free,
exact field); 45 deg steps fail, 5 deg steps cost 3 times as much per degree (2026-12-15)."""


def great_circle(a, b) -> tuple[Callable[[float], np.ndarray], float]:
    """The great circle from ``a`` to ``b``: (t -> the unit direction at fraction t in [0, 1]
    (slerp), the angle between them, rad); opposite directions turn through a perpendicular
    (the axis least along ``a``).

    Examples
    --------
    >>> import math
    >>> import numpy as np
    >>> at, angle = great_circle(np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    >>> np.round(at(0.5) * np.sqrt(2), 12).tolist(), at(1.0).tolist(), round(math.degrees(angle), 9)
    ([1.0, 1.0, 0.0], [0.0, 1.0, 0.0], 90.0)
    """
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    angle = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    if angle > math.pi - 1e-6:  # opposite: any great circle; one through a perpendicular w
        e = np.eye(3)[int(np.argmin(np.abs(a)))]
        w = np.cross(a, e) / np.linalg.norm(np.cross(a, e))

        def at(t):
            u = b if t >= 1.0 else math.cos(t * angle) * a + math.sin(t * angle) * w
            return u / np.linalg.norm(u)
    elif angle > 1e-12:
        def at(t):
            u = (math.sin((1 - t) * angle) * a + math.sin(t * angle) * b) / math.sin(angle)
            return u / np.linalg.norm(u)
    else:
        def at(t):
            return b.copy()
    return at, angle


def direction_steps(a, b, max_step: float = PATH_STEP, min_steps: int = 1) -> list[np.ndarray]:
    """Unit directions from ``a`` (excluded) to ``b`` (included) along a great circle
    (`great_circle`), in equal steps of at most ``max_step`` (rad) and at least ``min_steps``
    of them.

    Examples
    --------
    >>> import numpy as np
    >>> steps = direction_steps(np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.radians(15))
    >>> len(steps), np.allclose(steps[-1], [0, 1, 0])
    (6, True)
    >>> len(direction_steps(np.array([1.0, 0, 0]), np.array([1.0, 0, 0]), min_steps=3))
    3
    """
    at, angle = great_circle(a, b)
    steps = max(1, int(min_steps), math.ceil(angle / max_step))
    return [at(k / steps) for k in range(1, steps + 1)]


GOAL_STEP = 1e-3
"""m: largest move of the goal per warm step of `_direction_path` when it also walks the goal
(``from_goal``: a neighbouring target's solution, the mechanics workspace's fill pass). On the
paper's robot (every input free, exact field) an 11-step walk over 10.6 mm took 1.7-2 s."""


EXACT_RETRY = True
"""A warm step of `_direction_path` whose lean-Hessian solve (`LEAN_WARM_HESSIAN`) fails is
retried once with the exact Hessian (the same step, start and iteration cap) before it is
halved. Where the goal is not met during the step the field rows' multipliers are not small
and the lean Hessian can stall: on the coupled front circle at (25, 0, 110) mm (every input
free, exact field) 24 of its 59 lean warm steps ran into the 40-iteration cap (and 21 of them
into a 150-iteration one); replayed with the exact Hessian, 15 of those 24 converged, in 1-30
iterations (2026-12-21, docs/performance.md)."""


LEAN_START_MULTIPLIER = 1.0
"""A warm step of `_direction_path` uses the lean Hessian only when the largest multiplier of
the field rows at its start is at most this (objective units per unit of the rows), else the
exact one at once. Those multipliers vanish at a met goal and the lean Hessian is then the
exact one (`LEAN_WARM_HESSIAN`); at a closest pose they are large and it stalls. Paper robot,
every input free, exact field, 10 intervals (2026-12-21): the multipliers at the warm steps'
starts were 2e-7 to 4e-2 (69 steps) or 2.8 to 5e5 (119; all but two above 9e3); of the
119 lean steps started above 1, 118 ran into their cap (40 iterations, 0.6-0.9 s each), and
their exact retries (the same step from the same point) converged in 81; 86 s of the 275 s
of the front circle at r = 76.1 mm went to those lean solves (`tests/test_ik.py`: 3e-5 against 1.4e5 on the paper's
robot, both field models)."""


PATH_HALVINGS = 2
"""A warm step of `_direction_path` that fails is retried from the last point reached with
half the step, at most this many times (15 -> 7.5 -> 3.75 deg), before the cold-type
continuation (`_continuation`) from that point."""
PATH_COLD_FALLBACK = True
"""Whether a warm step that fails at the smallest step is redone by `_continuation`.
Measured (2026-12-20, sequential, every input free, exact field, 10 intervals; one run each,
two at a time on the 2 cores), directions met / seconds on three circles of the map, front
r = 65.5 mm, side 33.5 mm, side 22.9 mm: no halving, fallback (the code before) 9/219, 11/181,
0/81; halvings and fallback 19/150, 11/208, 0/274; halvings, no fallback 19/82, 4/84, 0/166;
neither 19/95, 0/27, 0/205. A circle's outcome is chaotic in such changes (which of its cold
starts land on a stable family, 2-16 s each, 90 % of a circle's time); the fallback stays."""


def _lean_start(ikm: IKModel, rep) -> bool:
    """Whether a warm step from ``rep`` takes the lean Hessian: its field rows' multipliers
    are small (`LEAN_START_MULTIPLIER`; unknown multipliers: yes)."""
    rows, lam = ikm.nlp.lean_rows, getattr(rep, "lam_g", None)
    if rows is None or lam is None or len(rows) == 0:
        return True
    return float(np.max(np.abs(np.asarray(lam)[rows]))) <= LEAN_START_MULTIPLIER


def _direction_path(ikm: IKModel, p, lbx, ubx, rep, from_dir, goal_dir, from_goal=None, cold_fallback=None):
    """Warm continuation from a neighbouring solution: the goal direction is turned from
    `from_dir` to `goal_dir` in steps of at most `PATH_STEP` (great-circle) and, with
    ``from_goal`` (that solution's goal, m), the goal moved on the straight line from it to the
    goal of ``p`` in steps of at most `GOAL_STEP`, together; each step a warm IPOPT solve at
    the real objective scales from the previous primal-dual point (at most `PATH_MAX_ITER`
    iterations; with the lean Hessian where the start's multipliers allow it, `LEAN_START_MULTIPLIER`,
    retried with the exact one when it fails, `EXACT_RETRY`).
    A step that fails is halved (unless the goal and its direction stay put), at most
    `PATH_HALVINGS` times (step-size control
    of a continuation: a family is followed in smaller steps where it bends), then redone by
    `_continuation` (soft, then real objective scales) from the last point reached
    (``cold_fallback``, default `PATH_COLD_FALLBACK`; False: the failed step's report is
    returned)."""
    i = ikm.par.slice("ik_goal_direction").start
    ig = ikm.par.slice("ik_goal").start
    goal = np.array(p[ig:ig + 3], dtype=float)
    a = np.asarray(goal_dir, float) if from_dir is None else np.asarray(from_dir, float)
    walk = 0 if from_goal is None else math.ceil(float(np.linalg.norm(goal - np.asarray(from_goal))) / GOAL_STEP)
    at, angle = great_circle(a, goal_dir)
    n = max(1, walk, math.ceil(angle / PATH_STEP))

    def params(t):
        pk = np.array(p, dtype=float)
        pk[i:i + 3] = at(t)
        if from_goal is not None:
            pk[ig:ig + 3] = np.asarray(from_goal, float) + (goal - np.asarray(from_goal, float)) * t
        return pk

    # a path whose parameters do not move (the same goal and direction: only the bounds or the
    # anchor differ from the start's problem) has no smaller step to try: halving would solve
    # the same NLP again from the same point
    fixed = walk == 0 and angle < 1e-12
    t, step, halvings = 0.0, 1.0 / n, (PATH_HALVINGS if fixed else 0)
    while t < 1.0 - 1e-12:
        t_next = min(1.0, t + step)
        pk = params(t_next)
        lean = _lean_start(ikm, rep)
        new = ikm.nlp.solve(rep.x, ikm.anchored(pk, rep.x), lbx, ubx, lam_g0=rep.lam_g,
                            lam_x0=rep.lam_x, lean=lean)  # capped
        if not new.success and lean and EXACT_RETRY and ikm.nlp.lean_rows is not None:
            new = ikm.nlp.solve(rep.x, ikm.anchored(pk, rep.x), lbx, ubx, lam_g0=rep.lam_g,
                                lam_x0=rep.lam_x, lean=False)  # the same step, the exact Hessian
        if not new.success:
            if halvings < PATH_HALVINGS:
                halvings += 1
                step /= 2.0
                continue
            if not (PATH_COLD_FALLBACK if cold_fallback is None else cold_fallback):
                return new
            new = _continuation(ikm, pk, lbx, ubx, rep.x)  # soft-then-stiff from the last point
            if not new.success:
                return new
        rep, t = new, t_next
    return rep


START_VARIANTS = (
    "closed-form IK (least tension), field at the tube tip along the goal direction",
    "closed-form IK (longest chain), field along the goal direction",
    "closed-form IK (least tension), field along the line from the tube tip to the goal",
    "closed-form IK (least tension), the opposite magnet direction",
)
"""Cold starts tried in turn by `ik_result` until one reproduces the goal."""


def _initial_point(ikm: IKModel, problem, goal, goal_dir, model, variant: int = 0,
                   hint: dict | None = None) -> np.ndarray:
    L = problem.tube.length
    if hint is not None:
        guess = {"tensions": list(hint["tensions"]), "phi": float(hint["phi"])}
        ins = float(hint.get("insertion", 0.0))
        mpos = np.asarray(hint.get("magnet_position", problem.magnet.position), float)
        mdir = np.asarray(hint.get("magnet_direction", problem.magnet.direction), float)
        mdir = mdir / np.linalg.norm(mdir)
    else:
        ins = 0.0
        if ikm.structure.insertion:  # the closed form's insertion for this extension
            free = frozenset({"insertion"})
            ins = rank_extensions(problem, goal, goal_dir, free)[0]["insertion"]
        moved = with_inputs(problem, [t.tension for t in problem.tube.tendons], problem.tube.base_rotation,
                            problem.magnet.direction, insertion=ins)
        guess = closed_form_guess(moved, goal, goal_dir, "extension" if variant == 1 else "tension")
        tube_tip = np.asarray(cf.forward_result(moved, tensions=guess["tensions"],
                                                base_rotation=guess["phi"])["tube_tip"])
        field = guess["field_direction"]
        if variant == 2 and np.linalg.norm(np.asarray(goal) - tube_tip) > 1e-6:
            field = (np.asarray(goal) - tube_tip) / np.linalg.norm(np.asarray(goal) - tube_tip)
        mpos = np.asarray(problem.magnet.position, float)
        mdir = magnet_direction_for_field(mpos, tube_tip, field)
        if problem.chain.polarity == "proximal":
            mdir = -mdir
        if variant == 3:
            mdir = -mdir
    start = with_inputs(problem, guess["tensions"], guess["phi"], mdir, mpos, insertion=ins)
    fm, rep, p, _ = solve_forward(start, model, refine=False)  # the IK NLP keeps this grid
    values = fm.var.unpack(rep.x)
    values["ik_tension"] = guess["tensions"]
    values["ik_phi"] = [guess["phi"]]
    values["ik_magnet_direction"] = mdir
    values["ik_magnet_position"] = mpos / L
    values["ik_insertion"] = [ins / L]
    n_c = ikm.mech.tube.constraints.numel()
    lam = rep.lam_g
    if model == "coupled":
        values["ik_lambda"] = np.concatenate([lam[:n_c], lam[fm.eq_rows]])
    else:
        values["ik_lambda_tube"] = values.get("tube_lam", lam[:n_c])
        values["ik_mu_chain"] = lam[fm.eq_rows]
    return ikm.var.pack(values)


def ik_result(problem: Problem, goal, direction, model: str = "sequential",
              place_magnet: bool = False, warm: bool = False, max_starts: int | None = None,
              free=None, max_extensions: int | None = None) -> dict:
    """The `ik` object of docs/interface.md: solve, then re-solve forward from the found inputs.

    The cold starts of `START_VARIANTS` are tried in turn (after the warm start, with
    `warm`) until one reproduces the goal; otherwise the attempt closest to the goal is
    reported as unreachable (or failed), with the reasons. ``free`` (names of
    `FREE_NAMES`, default tension, rotation, magnet-direction; ``place_magnet`` adds
    magnet-position): with ``extension``, each count of `rank_extensions` in turn (a
    structure each) from the first start until one is solved, then the two best-ranked
    counts from the other starts (``max_extensions``: only that many best-ranked counts);
    with ``insertion`` the closed form's insertion for that count starts the solve."""
    from . import statics
    from .outputs import complete_ik

    t0 = time.perf_counter()
    built = set(_CACHE), set(statics._CACHE)

    def done(out: dict) -> dict:
        build = (sum(m.build_seconds for k, m in _CACHE.items() if k not in built[0])
                 + sum(m.build_seconds for k, m in statics._CACHE.items() if k not in built[1]))
        return complete_ik(out, problem, build)

    free = parse_free(free, place_magnet)
    goal = np.asarray(goal, float)
    v = np.asarray(direction, float)
    if not (np.all(np.isfinite(goal)) and np.all(np.isfinite(v))) or not np.any(v):
        raise ProblemError("ik: --goal and --direction need three finite numbers each, "
                           "the direction non-zero")
    v = v / np.linalg.norm(v)
    outside = outside_reach(problem, goal, free) if problem.has_chain and problem.magnet else None
    if outside is not None:  # known before any solve: answer at once
        return done(_unreachable_at_once(problem, goal, v, model, outside, time.perf_counter() - t0))
    if problem.has_chain and problem.magnet is not None and problem.tube.tendons:
        counts = [c["extended_balls"] for c in rank_extensions(problem, goal, v, free)]
        if max_extensions is not None:
            counts = counts[:max(1, int(max_extensions))]
    else:
        counts = [None]  # solve_ik names what is missing
    n_starts = len(START_VARIANTS) if max_starts is None else max(1, max_starts)
    plans = ([(True, 0)] if warm else []) + [(False, k) for k in range(n_starts)]
    if len(counts) > 1:  # every count from the first start, then the best two from the others
        rounds = [(n, plans[:1 + warm]) for n in counts] + [(n, plans[1 + warm:]) for n in counts[:2]]
    else:
        rounds = [(counts[0], plans)]
    best, tried = None, 0
    with ipopt_print_level(problem.solver.print_level):
        for n, n_plans in rounds:
            prob_n = problem if n is None else replace(problem, chain=replace(problem.chain, extended_balls=n))
            for use_warm, start in n_plans:
                tried += 1
                out = _attempt(prob_n, goal, v, model, free, use_warm, start)
                out["start"] = "warm" if use_warm else START_VARIANTS[start]
                if best is None or out["status"] == "solved" or _score(out) < _score(best):
                    best = out
                if out["status"] == "solved":
                    break
            if best["status"] == "solved":
                break
    best.pop("_rep", None)
    best.pop("_ik_met", None)
    best["solver"]["seconds"] = time.perf_counter() - t0
    best["attempts"] = tried
    if best["status"] != "solved":
        best["reason"] = _unreachable_reason(problem, goal, v, best)
    return done(best)


def outside_reach(problem: Problem, goal, free: frozenset[str] = frozenset()) -> str | None:
    """Why no pose of the robot can put its tip at `goal`, or None when that is not known.

    Two necessary conditions, in the base frame (origin at tube.base_position, moved along
    z by the insertion when it is free; the base rotation is about z and changes neither
    distance used here):

    * the tip is at most the tube length plus the extended chain, L + n d (the tube's
      axial stretch is well below the 1e-3 margin allowed), from the base (n: the
      largest count allowed with ``extension`` free);
    * the tip cannot lie in the tube's own body at the base, nor behind the base on its
      axis: the cylinder of radius OD/2 about the axis for z < OD/2 (the tube leaves the
      clamp straight along +z and the robot cannot pass through its own material).
    """
    tube = problem.tube
    chain = problem.chain
    n = max(extension_counts(problem, free)) if problem.has_chain else 0
    n_d = n * chain.ball_diameter if problem.has_chain else 0.0
    reach = tube.length + n_d
    rel = np.asarray(goal, float) - np.asarray(tube.base_position, float)
    lo, hi = (problem.ik.insertion_min, problem.ik.insertion_max) if "insertion" in free else (0.0, 0.0)
    near = rel - np.array([0.0, 0.0, float(np.clip(rel[2], lo, hi))])  # the closest base
    dist = float(np.linalg.norm(near))
    if dist > reach * (1 + 1e-3) + POSITION_TOL:
        return (f"the goal is {dist:.4g} m from the base, farther than the robot reaches "
                f"(tube length + n d = {reach:.4g} m)")
    rho, z = float(math.hypot(rel[0], rel[1])), float(rel[2] - lo)  # the base least inserted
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
            "insertion": None, "extended_balls": problem.chain.extended_balls if problem.chain else None,
            "magnet": {"position": list(problem.magnet.position) if problem.magnet else None,
                       "direction": list(problem.magnet.direction) if problem.magnet else None},
            "magnet_clearance": None, "family": None,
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


def family(fwd: dict, problem: Problem) -> str | None:
    """``chain_up`` / ``chain_down`` of a solved pose (docs/dexterity.md, 'Families').

    b is the normal of the tube's bending plane, e_z x t_tip normalised (t_tip: the tube's
    tip tangent; for a tube within 1e-3 rad of straight, e_z x u with u the world direction
    of the most tensioned tendon, towards which the tube bends). With v the last chain link,
    s = (t_tip x v) . b: ``chain_up`` when s > 0 (the chain turns on in the sense the tube
    bends, towards the inside of the bend), ``chain_down`` when s < 0 (it turns back), None
    when |s| < sin(0.5 deg) (the chain continues the tube's tangent: the switch)."""
    if fwd is None or fwd.get("tube_tip_rotation") is None or fwd.get("tip_direction") is None:
        return None
    t = np.asarray(fwd["tube_tip_rotation"], float)[:, 2]
    v = np.asarray(fwd["tip_direction"], float)
    b = np.cross([0.0, 0.0, 1.0], t)
    if np.linalg.norm(b) < 1e-3:
        tendons = problem.tube.tendons
        k = int(np.argmax([td.tension for td in tendons]))
        ang = tendons[k].angle + problem.tube.base_rotation
        b = np.cross([0.0, 0.0, 1.0], [math.cos(ang), math.sin(ang), 0.0])
    b /= np.linalg.norm(b)
    s = float(np.cross(t, v) @ b)
    if abs(s) < math.sin(DIRECTION_TOL):
        return None
    return "chain_up" if s > 0 else "chain_down"


RELEASE_WARM = True
"""A placed-magnet attempt (`_attempt`) releases the magnet warm from its held solve (the same
structure: the held point meets the goal as well as it can with the magnet there), with the
stiff objective and the proximal term; the cold continuation only when that fails. Before,
the release was a cold continuation from the held point, whose soft stage moves away from it:
re-solving a met map entry from its own inputs failed that way (front circle at 12.2 mm,
90 deg: the held solve 26 iterations, then the released soft stage ran into its limit)."""


def _attempt(problem, goal, v, model, free, warm, start, hint=None, from_rep=None, from_dir=None,
             from_goal=None) -> dict:
    place_magnet = "magnet-position" in free
    initial = release = None
    if place_magnet and not warm and from_rep is None:
        # the magnet stays put first (a well-posed start), then it is released: held by its
        # bounds in the same NLP (no second structure to build: 3 s with the exact field), or,
        # when that start fails, solved in the structure without magnet placement
        held = problem if hint is None else _hinted(problem, hint)
        _, rep_h, *_, fixed_sol = solve_ik(held, goal, v, model, False, False, start, free=free, hint=hint,
                                           hold_magnet=True)
        if not converged_point(rep_h):
            *_, fixed_sol = solve_ik(held, goal, v, model, False, False, start,
                                     free=free - {"magnet-position"}, hint=hint)
        elif RELEASE_WARM:
            release = rep_h
        initial = fixed_sol
    ikm, rep, inputs, p, nodes_s, sol = solve_ik(problem, goal, v, model, False, warm, start, initial,
                                                 free=free, hint=hint, from_rep=from_rep, from_dir=from_dir,
                                                 from_goal=from_goal, release=release)
    out = attempt_result(problem, goal, v, model, free, ikm, rep, inputs, p, sol)
    out["_rep"] = rep  # the IK's own solution (warm starts of neighbours); not JSON
    return out


def _hinted(problem: Problem, hint: dict) -> Problem:
    """The problem with a hint's magnet pose (the fixed-magnet pre-solve keeps it)."""
    mag = replace(problem.magnet, position=tuple(float(c) for c in hint["magnet_position"]),
                  direction=tuple(float(c) for c in hint["magnet_direction"]))
    return replace(problem, magnet=mag)


def attempt_result(problem, goal, v, model, free, ikm, rep, inputs, p, sol) -> dict:
    """The `ik` object of one IK solve: its forward re-solve, errors, clearance, family."""
    place_magnet = "magnet-position" in free
    found = with_inputs(problem, inputs["tensions"], inputs["phi"], inputs["magnet_direction"],
                        inputs["magnet_position"] if place_magnet else None, inputs["insertion"])
    fwd = _round_trip(found, model, ikm, sol)
    ik_tip, ik_tdir = (np.asarray(a).ravel() for a in ikm.tip_function(rep.x, p))
    if fwd["status"] == "solved":
        tip, tdir = np.asarray(fwd["tip"]), np.asarray(fwd["tip_direction"])
    else:  # no equilibrium from there: report where the IK itself put the tip
        tip, tdir = ik_tip, ik_tdir
    pos_err = float(np.linalg.norm(tip - goal))
    dir_err = float(np.arccos(np.clip(tdir @ v, -1.0, 1.0)))
    problems = []
    converged = converged_point(rep)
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
    clearance = fwd.get("magnet_clearance")
    if place_magnet and clearance is not None and clearance < problem.ik.magnet_clearance - 1e-6:
        problems.append(f"magnet clearance {1e3 * clearance:.3f} mm < ik.magnet_clearance "
                        f"{1e3 * problem.ik.magnet_clearance:.3f} mm")
    if problems:
        status = "unreachable" if converged and fwd["status"] == "solved" and fwd["stable"] else "failed"
    else:
        status = "solved"
    warnings = []
    if place_magnet and problem.magnet.field == "dipole" and fwd.get("balls"):
        near = float(np.min(np.linalg.norm(np.asarray(fwd["balls"]) - inputs["magnet_position"], axis=1)))
        if near < 2 * problem.magnet.diameter:
            warnings.append(f"the placed magnet's centre is {1e3 * near:.1f} mm from a ball, within 2 "
                            f"magnet diameters: the point dipole is 12-30 % off there; use "
                            "magnet.field = \"exact\"")
    out = {
        "model": model,
        "status": status,
        "reason": "; ".join(problems) if problems else None,
        "free": sorted(free),
        "goal": goal.tolist(),
        "direction": v.tolist(),
        "tendon_tensions": [float(t) for t in inputs["tensions"]],
        "base_rotation": float(inputs["phi"]),
        "insertion": float(inputs["insertion"]),
        "extended_balls": int(inputs["extended_balls"]),
        "field_direction": inputs["field_direction"].tolist(),
        "magnet": {"position": [float(c) for c in inputs["magnet_position"]],
                   "direction": [float(c) for c in inputs["magnet_direction"]]},
        "magnet_clearance": clearance,
        "family": family(fwd, found) if fwd["status"] == "solved" else None,
        "tip": tip.tolist(),
        "tip_direction": tdir.tolist(),
        "position_error": pos_err,
        "direction_error": dir_err,
        "stable": fwd.get("stable"),
        "warnings": warnings,
        "forward": fwd,
        "solver": rep.as_dict() | {"ipopt_seconds": rep.seconds, "objective": rep.f},
        "units": {"length": "m", "angle": "rad", "force": "N", "insertion": "m",
                  "magnet_clearance": "m"},
    }
    if status != "solved":
        out["closest"] = {"tip": tip.tolist(), "tip_direction": tdir.tolist(),
                          "distance": pos_err, "direction_error": dir_err}
    # whether the IK's own point meets the goal (a solution, or a saddle or a pose too close to
    # the magnet on a family of such points), not a closest pose; not JSON
    out["_ik_met"] = bool(converged and np.linalg.norm(ik_tip - goal) <= POSITION_TOL
                          and np.arccos(np.clip(ik_tdir @ v, -1.0, 1.0)) <= DIRECTION_TOL)
    return out


def _unreachable_reason(problem, goal, v, out) -> str:
    """The attempt's problems plus what bounds the goal: closed form, tensions, magnet region."""
    reasons = [out["reason"]] if out.get("reason") else []
    cfr = cf.ik_result(problem, goal, v)
    if cfr["status"] != "solved":
        reasons.append(f"closed form (base and extension as in the file): {cfr['reason']}")
    reasons.extend(bounds_active(problem, out))
    reasons.append(f"best of {out['attempts']} starts")
    return "; ".join(reasons)


def bounds_active(problem: Problem, out: dict, tol: float = 1e-6) -> list[str]:
    """The input bounds an IK result sits on (tendons, insertion, magnet distance, clearance)."""
    ik = problem.ik
    reasons = []
    at = [f"tendon {i} at {'zero' if t < tol else 'ik.max_tension'}"
          for i, t in enumerate(out["tendon_tensions"]) if t < tol or t > ik.max_tension - tol]
    if at:
        reasons.append("bounds active: " + ", ".join(at))
    if "insertion" in out.get("free", ()):
        ins = out["insertion"]
        if ins < ik.insertion_min + tol or ins > ik.insertion_max - tol:
            reasons.append(f"insertion at its bound ({ins:.4g} m)")
    if out["magnet"]["position"] != list(problem.magnet.position):
        dist = float(np.linalg.norm(np.asarray(out["magnet"]["position"]) - goal_of(out)))
        reasons.append(f"magnet region: distance to goal {dist:.3f} m (allowed {ik.magnet_min_distance}"
                       f" to {ik.magnet_max_distance} m)")
        cl = out.get("magnet_clearance")
        if cl is not None and cl < ik.magnet_clearance + 2e-3:
            reasons.append(f"magnet clearance {1e3 * cl:.2f} mm (at its keep-out)")
    return reasons


def goal_of(out: dict) -> np.ndarray:
    return np.asarray(out["goal"], float)


def _round_trip(found: Problem, model: str, ikm: IKModel, sol: dict) -> dict:
    """Forward statics from the found inputs, started at the IK's mechanical state: an
    energy minimisation, so a saddle or a non-equilibrium moves away and is caught."""
    st, nodes_s = structure_for(found, model)
    fm = get_model(st, found.solver.tolerance, found.solver.max_iterations)
    p = fm.parameters(found, nodes_s)
    values = {k: v for k, v in sol.items() if k in fm.var.blocks}
    if model == "sequential" and "ik_lambda_tube" not in sol:
        # the IK carried a fit of the tube (``ik.tube_fit``): its stage states and multipliers from
        # the tube alone
        values.update(_tube_alone_state(found, st, nodes_s))
    elif model == "sequential":
        values["tube_lam"] = sol["ik_lambda_tube"]
    x0 = fm.var.pack(values)
    # multipliers of the IK's equilibrium conditions are those of the forward problem
    lam = np.zeros(fm.nlp.ng)
    n_c = fm.n_tube_rows
    if model == "coupled":
        lam[:n_c] = sol["ik_lambda"][:n_c]
        lam[fm.eq_rows] = sol["ik_lambda"][n_c:]
    else:
        lam[:n_c] = values.get("tube_lam", 0.0)
        lam[fm.eq_rows] = sol["ik_mu_chain"]
    t0 = time.perf_counter()
    rep = fm.nlp.solve(x0, p, lam_g0=lam)
    if not rep.success:  # not an equilibrium IPOPT can confirm from there: a plain solve
        rep = fm.nlp.solve(x0, p)
    fm.judge(rep, p)
    return result_object(found, model, fm, rep, p, nodes_s, time.perf_counter() - t0)


def _tube_alone_state(found: Problem, st: HybridStructure, nodes_s) -> dict:
    """The tube solved alone at the found inputs (`statics`; warm from its last solve): its
    variable blocks and, as ``tube_lam``, its multipliers. Empty when that solve fails (the
    round trip then starts from the IK's node states alone)."""
    from .statics import _solve_tube_alone

    tube_fm = tube_fit.tube_model(found, st)
    rep, _ = _solve_tube_alone(found, tube_fm, nodes_s, True)
    if not rep.success:
        return {}
    return tube_fm.var.unpack(rep.x) | {"tube_lam": np.asarray(rep.lam_g, float)}
