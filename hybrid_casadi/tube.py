"""The tendon-actuated tube as a collocated Cosserat rod (Rucker & Webster 2011; paper II-A).

Formulation
-----------
The rod's state along arc length s is the centreline position p(s) and orientation
R(s) (unit quaternion q), with body-frame strains v (shear/extension) and u
(bending/torsion) as the free fields:

    p' = R v,      q' = 1/2 q * (0, u)                                    (kinematics)

The static equilibrium is the minimum of the total potential energy

    U = int_0^L [ 1/2 (v - e3)^T K_se (v - e3) + 1/2 (u - u0)^T K_bt (u - u0)
                  + sum_i tau_i |v + u x r_i|  -  rho A g . p ] ds
        - sum_k F_k . p(s_k)  -  sum_k M_k . theta_k

with K = diag(GA, GA, EA, EI, EI, GJ). The tendon term is the work of a frictionless
tendon of tension tau_i routed at body offset r_i and terminated at the tip: its
length in the robot is int |p_t'| ds with p_t' = R (v + u x r_i). The stationarity
(KKT) conditions of this problem are exactly Rucker & Webster's equations: the
multipliers of the kinematic constraints are the internal force and moment, and the
tendon term reproduces both the distributed tendon load and its tip load (docs/model.md,
'Equations and corrections to the paper': the rod plus tendon cut at s carries only the external loads distal of s).

Dead world-frame point moments are not conservative for finite rotations; they enter
as the potential -M . 2 vec(q q_ref^*), whose gradient at q = q_ref is the dead moment;
`hybrid_casadi.nlp` re-solves with q_ref = q until it stops moving (only when a
moment is present).

Discretisation
--------------
Two-stage Gauss-Legendre collocation (order 4) on each interval; the strains live at
the Gauss points, the energy is integrated with the same Gauss weights. Gauss
collocation preserves quadratic invariants, so |q| = 1 holds to solver tolerance
with no extra constraint. Interval lengths are NLP parameters; point loads and the
inside balls fall on nodes (see `make_grid`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .packing import Pack
from .params import Problem
from .rotations import (
    expm_twist_np,
    quat_derivative,
    quat_mul,
    quat_to_rot,
    rot_to_quat_np,
    rot_z_np,
)

GAUSS_C = (0.5 - math.sqrt(3) / 6, 0.5 + math.sqrt(3) / 6)
GAUSS_A = ((0.25, 0.25 - math.sqrt(3) / 6), (0.25 + math.sqrt(3) / 6, 0.25))
GAUSS_B = (0.5, 0.5)
E3 = np.array([0.0, 0.0, 1.0])


def make_grid(length: float, intervals: int, breakpoints) -> tuple[np.ndarray, list[int]]:
    """Node arc lengths (intervals + 1) with every breakpoint on a node.

    The breakpoints split [0, L] into segments; intervals are shared among segments in
    proportion to their length (at least one each) and spaced uniformly inside each.
    Returns the node arc lengths and the node index of each breakpoint (input order).
    """
    points = sorted({0.0, length, *[min(max(b, 0.0), length) for b in breakpoints]})
    cuts = [p for p in points if 0.0 < p < length]
    edges = [0.0, *cuts, length]
    seg = np.diff(edges)
    if intervals < len(seg):
        raise ValueError(f"{intervals} intervals cannot resolve {len(seg)} segments")
    counts = np.maximum(1, np.floor(seg / length * intervals).astype(int))
    while counts.sum() < intervals:  # give the remaining intervals to the coarsest segments
        counts[np.argmax(seg / counts)] += 1
    while counts.sum() > intervals:
        i = np.argmin(np.where(counts > 1, seg / counts, np.inf))
        counts[i] -= 1
    nodes = [0.0]
    for a, b, c in zip(edges[:-1], edges[1:], counts, strict=True):
        nodes.extend(np.linspace(a, b, c + 1)[1:])
    nodes = np.array(nodes)
    nodes[-1] = length
    index = [int(np.argmin(np.abs(nodes - min(max(b, 0.0), length)))) for b in breakpoints]
    return nodes, index


@dataclass(frozen=True)
class TubeStructure:
    """What fixes the symbolic structure of the tube NLP (everything else is a parameter)."""

    intervals: int
    tendons: int
    load_nodes: tuple[int, ...]
    load_moments: tuple[bool, ...]


class TubeCollocation:
    """Symbolic tube block: variables, parameters, kinematic constraints and energy.

    Variables (scaled): node states X_j = (p/L, q) for j = 1..N, stage states Y, and the
    stage strains W = (v, u L). The base state X_0 is a parameter.
    """

    def __init__(self, structure: TubeStructure, var: Pack, par: Pack, tension=None, base=None):
        self.structure = st = structure
        n = st.intervals
        self.var, self.par = var, par
        X = ca.reshape(var.add("tube_X", 7 * n), 7, n)
        Y = ca.reshape(var.add("tube_Y", 14 * n), 7, 2 * n)
        W = ca.reshape(var.add("tube_W", 12 * n), 6, 2 * n)
        self.L = par.add("tube_length", 1)
        self.h = par.add("tube_h", n)  # interval lengths / L
        # the inputs (tendon tensions, base pose) are parameters, or symbols given by the caller
        self.base = par.add("tube_base", 7) if base is None else base  # (p/L, q)
        self.K = par.add("tube_K", 6)
        self.u0 = par.add("tube_u0", 3)
        self.offsets = ca.reshape(par.add("tube_offsets", 3 * st.tendons), 3, st.tendons) \
            if st.tendons else ca.SX(3, 0)
        if tension is not None:
            self.tension = tension
        else:
            self.tension = par.add("tube_tension", st.tendons) if st.tendons else ca.SX(0, 1)
        self.rhoA = par.add("tube_rhoA", 1)
        self.g = par.add("gravity", 3)
        nl = len(st.load_nodes)
        self.load_F = ca.reshape(par.add("load_F", 3 * nl), 3, nl) if nl else ca.SX(3, 0)
        self.load_M = ca.reshape(par.add("load_M", 3 * nl), 3, nl) if nl else ca.SX(3, 0)
        self.load_qref = ca.reshape(par.add("load_qref", 4 * nl), 4, nl) if nl else ca.SX(4, 0)
        self.X, self.Y, self.W = X, Y, W
        L = self.L
        self.energy_ref = self.K[3] / L  # EI / L, J

        cons, elastic, tendon, gravity = [], 0, 0, 0
        self.stage_p, self.stage_v = [], []
        interval = _interval_function(st.tendons)
        for j in range(n):
            xj = self.base if j == 0 else X[:, j - 1]
            out = interval(xj, X[:, j], Y[:, 2 * j:2 * j + 2], W[:, 2 * j:2 * j + 2], self.h[j], L, self.K,
                           self.u0, self.offsets, self.tension, self.rhoA, self.g)
            cons.append(out[0])
            elastic += out[1]
            tendon += out[2]
            gravity += out[3]
            for i in range(2):
                self.stage_p.append(L * Y[:3, 2 * j + i])
                self.stage_v.append(W[:3, 2 * j + i])
        loads = 0
        for k, node in enumerate(st.load_nodes):
            loads -= ca.dot(self.load_F[:, k], self.node_position(node))
            if st.load_moments[k]:
                rel = quat_mul(self.node_quaternion(node), _conj(self.load_qref[:, k]))
                loads -= ca.dot(self.load_M[:, k], 2 * rel[1:])
        self.constraints = ca.vertcat(*cons)
        self.energy_parts = {"elastic": elastic, "tendon": tendon, "gravity": gravity, "loads": loads}
        self.energy = elastic + tendon + gravity + loads

    # ---- accessors (node 0 is the base) -------------------------------------------
    def node_state(self, j: int):
        return self.base if j == 0 else self.X[:, j - 1]

    def node_position(self, j: int):
        return self.L * self.node_state(j)[:3]

    def node_quaternion(self, j: int):
        return self.node_state(j)[3:]

    def node_rotation(self, j: int):
        return quat_to_rot(self.node_quaternion(j))

    def node_tangent(self, j: int):
        return ca.mtimes(self.node_rotation(j), ca.DM(E3))

    def arc_length_integral_of_stretch(self, upto_node: int):
        """int_0^{s_j} |v| ds: the length of a zero-offset wire along the centreline up to node j."""
        total = 0
        for j in range(upto_node):
            for i in range(2):
                total += GAUSS_B[i] * self.h[j] * self.L * ca.norm_2(self.stage_v[2 * j + i])
        return total


@functools.cache
def _interval_function(tendons: int) -> ca.Function:
    """One collocation interval as a CasADi function (inlined when called on SX symbols).

    Inputs: start state x_j = (p/L, q), end state x_{j+1}, stage states Y (7x2), stage
    strains W = (v, u L) (6x2), h (interval / L), L, K, u0, tendon offsets (3 x n), tensions,
    rho A, g. Outputs: the 21 collocation residuals (two stages, one continuity), and the
    interval's elastic, tendon and gravity energies (Gauss quadrature).
    """
    xj, xn = ca.SX.sym("xj", 7), ca.SX.sym("xn", 7)
    Y, W = ca.SX.sym("Y", 7, 2), ca.SX.sym("W", 6, 2)
    h, L, K, u0 = ca.SX.sym("h"), ca.SX.sym("L"), ca.SX.sym("K", 6), ca.SX.sym("u0", 3)
    offsets, tension = ca.SX.sym("r", 3, tendons), ca.SX.sym("tau", tendons)
    rhoA, g = ca.SX.sym("rhoA"), ca.SX.sym("g", 3)
    f, cons = [], []
    elastic, tendon, gravity = 0, 0, 0
    for i in range(2):
        y, w = Y[:, i], W[:, i]
        v, u = w[:3], w[3:] / L
        f.append(ca.vertcat(ca.mtimes(quat_to_rot(y[3:]), v), L * quat_derivative(y[3:], u)))
    for i in range(2):
        cons.append(Y[:, i] - (xj + h * (GAUSS_A[i][0] * f[0] + GAUSS_A[i][1] * f[1])))
    cons.append(xn - (xj + h * (GAUSS_B[0] * f[0] + GAUSS_B[1] * f[1])))
    for i in range(2):
        y, w = Y[:, i], W[:, i]
        v, u = w[:3], w[3:] / L
        dv, du = v - ca.DM(E3), u - u0
        weight = GAUSS_B[i] * h * L
        elastic += weight * 0.5 * (ca.dot(K[:3] * dv, dv) + ca.dot(K[3:] * du, du))
        for t in range(tendons):
            tendon += weight * tension[t] * ca.norm_2(v + ca.cross(u, offsets[:, t]))
        gravity -= weight * rhoA * ca.dot(g, L * y[:3])
    return ca.Function("interval", [xj, xn, Y, W, h, L, K, u0, offsets, tension, rhoA, g],
                       [ca.vertcat(*cons), elastic, tendon, gravity])


def _conj(q):
    return ca.vertcat(q[0], -q[1], -q[2], -q[3])


# ---- numeric side: parameters and initial guesses -----------------------------------
def tube_parameters(problem: Problem, nodes_s: np.ndarray, load_qref=None) -> dict:
    """Numeric values of the tube's parameter blocks for a problem on a given grid."""
    tube = problem.tube
    L = tube.length
    qb = base_quaternion(problem)
    values = {
        "tube_length": L,
        "tube_h": np.diff(nodes_s) / L,
        "tube_base": np.concatenate([np.asarray(tube.base_position) / L, qb]),
        "tube_K": tube.stiffness_diagonal,
        "tube_u0": np.asarray(tube.precurvature),
        "tube_rhoA": tube.mass_per_length,
        "gravity": np.asarray(problem.environment.gravity),
    }
    if tube.tendons:
        values["tube_offsets"] = np.stack([t.body_offset for t in tube.tendons], 1).T.ravel()
        values["tube_tension"] = tube.tensions
    if problem.loads:
        values["load_F"] = np.array([ld.force for ld in problem.loads]).ravel()
        values["load_M"] = np.array([ld.moment for ld in problem.loads]).ravel()
        if load_qref is None:
            load_qref = np.tile([1.0, 0.0, 0.0, 0.0], len(problem.loads))
        values["load_qref"] = np.ravel(load_qref)
    return values


def base_quaternion(problem: Problem) -> np.ndarray:
    """The base orientation: rotation by phi = tube.base_rotation about world z."""
    phi = problem.tube.base_rotation
    return np.array([math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2)])


def constant_strain_guess(problem: Problem, nodes_s: np.ndarray) -> dict:
    """Initial guess: the uniform-strain (constant-curvature) rod the tendons alone would give.

    u = u0 + sum_i tau_i (e3 x r_i) / EI, v = e3 (1 - sum tau / EA); the kinematics are
    integrated exactly (matrix exponential of the constant twist).
    """
    tube = problem.tube
    L = tube.length
    K = tube.stiffness_diagonal
    u = np.asarray(tube.precurvature, dtype=float).copy()
    total = 0.0
    for t in tube.tendons:
        u += t.tension * np.cross(E3, t.body_offset) / K[3]
        total += t.tension
    v = E3 * (1.0 - total / K[2])
    R0 = rot_z_np(tube.base_rotation)
    p0 = np.asarray(tube.base_position, dtype=float)

    def state(s):
        R, p = expm_twist_np(u, v, s)
        return np.concatenate([(p0 + R0 @ p) / L, rot_to_quat_np(R0 @ R)])

    n = len(nodes_s) - 1
    X = np.zeros((7, n))
    Y = np.zeros((7, 2 * n))
    W = np.zeros((6, 2 * n))
    for j in range(n):
        X[:, j] = state(nodes_s[j + 1])
        for i in range(2):
            s = nodes_s[j] + GAUSS_C[i] * (nodes_s[j + 1] - nodes_s[j])
            Y[:, 2 * j + i] = state(s)
            W[:, 2 * j + i] = np.concatenate([v, u * L])
    _fix_quaternion_signs(X, Y)
    return {"tube_X": X.T.ravel(), "tube_Y": Y.T.ravel(), "tube_W": W.T.ravel()}


def _fix_quaternion_signs(X, Y):
    """Keep the quaternion path continuous (q and -q are the same rotation)."""
    prev = None
    for j in range(X.shape[1]):
        for col in (Y[:, 2 * j], Y[:, 2 * j + 1], X[:, j]):
            if prev is not None and np.dot(col[3:], prev) < 0:
                col[3:] *= -1
            prev = col[3:].copy()
