"""Assembly of the hybrid robot's statics as one NLP (paper section II, design card).

One symbolic `Mechanics` object holds the collocated tube (`tube.TubeCollocation`), the
ball chain's variables, energy and constraints, and the external magnet's pose. The
models differ only in how they are put together:

* ``tube``       : min U_tube                     s.t. tube kinematics
* ``coupled``    : min U_tube + U_chain           s.t. tube kinematics, chain constraints
                   (the KKT conditions are the equilibrium of every body: the inside
                   balls load the tube through the frictionless lumen, the pusher wire
                   as a zero-offset tendon, the extended chain at the tip)
* ``sequential`` : min U_chain s.t. grad_y (U_tube + lambda^T c) = 0, c = 0 (the tube's
                   own equilibrium as constraints: the chain cannot load it), chain
                   constraints, inside balls fixed on the tube (paper eq. 7)

Chain geometry (docs/model.md, 'Ball numbering and the tube-tip proxy'): the N - n
inside balls sit on the centreline at s = L - k d (k = 0 is the tip), listed proximal
first; the n extended balls follow, each touching the previous one. Coupled: each inside
ball may slide along the lumen (P = p(s_k) + d xi_k t(s_k), s_k on a node); consecutive
balls touch. The pusher (docs/model.md, 'The pusher wire convention'), one equality row
whose multiplier is the wire's axial force (positive when it pulls):

* ``fixed_wire``: the wire keeps its unloaded length s_p and holds the proximal ball,
  int_0^{s_p} |v| ds + d xi_p = s_p; the wire acts on the tube as a zero-offset tendon.
  An axially compressed tube then pushes the column out of the tip.
* ``tip`` (default): the operator feeds the wire until the most distal inside ball's
  centre is at the tube tip in the loaded state, xi_{N-n-1} = 0 (its node is s = L). The
  wire's length, int_0^{s_p} |v| ds + d xi_p, is a result. The row's multiplier is the
  axial force that holds the column at the tip; it reacts on the tube at the tip rather
  than along the lumen, which changes the tube's axial force (not its bending moment) by
  that force: a tip shift of about T L / (E A), micrometres here.

Non-adjacent balls never interpenetrate; extended balls stay clear of the tube's body.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .chain import chain_energy
from .packing import Pack
from .params import Problem
from .tube import TubeCollocation, TubeStructure, make_grid

MODELS = ("tube", "sequential", "coupled")
PUSHERS = ("tip", "fixed_wire")


@dataclass(frozen=True)
class HybridStructure:
    """Everything that fixes the symbolic structure of the NLP (the cache key)."""

    tube: TubeStructure
    model: str
    total_balls: int = 0
    extended_balls: int = 0
    ball_nodes: tuple[int, ...] = ()
    clearance_nodes: tuple[int, ...] = ()
    field: str = "dipole"
    pusher: str = "tip"  # coupled only (the sequential model has no wire): see `PUSHERS`

    @property
    def inside_balls(self) -> int:
        return self.total_balls - self.extended_balls


def structure_for(problem: Problem, model: str) -> tuple[HybridStructure, np.ndarray]:
    """The NLP structure and the node arc lengths for a problem and a model."""
    if model not in MODELS:
        raise ValueError(model)
    tube = problem.tube
    L = tube.length
    has_chain = problem.has_chain and model != "tube"
    ball_s: list[float] = []
    if has_chain:
        c = problem.chain
        ball_s = [L - k * c.ball_diameter for k in range(c.inside_balls - 1, -1, -1)]
    load_s = [ld.s for ld in problem.loads]
    nodes_s, index = make_grid(L, problem.solver.nodes, [*load_s, *ball_s])
    load_nodes = tuple(index[: len(load_s)])
    ball_nodes = tuple(index[len(load_s):])
    moments = tuple(bool(np.any(np.asarray(ld.moment) != 0.0)) for ld in problem.loads)
    ts = TubeStructure(problem.solver.nodes, len(tube.tendons), load_nodes, moments)
    if not has_chain:
        return HybridStructure(ts, "tube"), nodes_s
    c = problem.chain
    od = tube.outer_diameter
    reach = c.extended_balls * c.ball_diameter + od
    clearance = tuple(
        j for j in range(len(nodes_s))
        if L - reach <= nodes_s[j] <= L - 0.5 * (od + c.ball_diameter)
    ) if c.extended_balls else ()
    field = problem.magnet.field if problem.magnet else "dipole"
    pusher = c.pusher if model == "coupled" else HybridStructure.pusher
    return HybridStructure(ts, model, c.total_balls, c.extended_balls, ball_nodes, clearance,
                           field, pusher), nodes_s


def external_field_function(model: str, position, direction, moment, remanence, diameter, length):
    """p -> B_ext(p) of the external magnet (dipole or exact finite cylinder), CasADi."""
    from .field import cylinder_field_ca, dipole_field_ca

    if model == "exact":
        return lambda p: cylinder_field_ca(p - position, direction, remanence, diameter, length)
    return lambda p: dipole_field_ca(p - position, moment * direction)


class Mechanics:
    """The symbolic mechanics of one structure: variables, energies, constraints, outputs.

    `inputs` may supply symbols for the actuation (tensions, base state, magnet position
    and direction) so that inverse kinematics can make them NLP variables; by default
    they are parameters.
    """

    def __init__(self, structure: HybridStructure, var: Pack, par: Pack, inputs: dict | None = None):
        inputs = inputs or {}
        st = structure
        self.structure = st
        self.var, self.par = var, par
        self.tube = tube = TubeCollocation(st.tube, var, par, inputs.get("tension"), inputs.get("base"))
        self.tube_var_names = ("tube_X", "tube_Y", "tube_W")
        self.eq: list = []  # chain equality constraints (= 0)
        self.ineq: list = []  # chain inequality constraints (>= 0)
        self.ineq_labels: list[tuple] = []
        self.positions: list = []
        self.dipoles: list = []
        self.energy_chain_parts: dict = {}
        self.wire_index = None  # the pusher's row in `eq` (its multiplier: the wire's force)
        self.wire_length = None  # int_0^{s_p} |v| ds + d xi_p, m (coupled, inside balls)
        L = tube.L
        if st.model == "tube" or st.total_balls == 0:
            self.energy_chain = 0
            return
        n_in, n_ext, n_all = st.inside_balls, st.extended_balls, st.total_balls
        self.d = d = par.add("ball_diameter", 1)
        self.mu = mu = par.add("ball_moment", 1)
        self.m_ball = par.add("ball_mass", 1)
        self.od = par.add("tube_outer_diameter", 1)
        self.mag_pos = inputs["magnet_position"] if "magnet_position" in inputs else par.add("magnet_position", 3)
        self.mag_dir = inputs["magnet_direction"] if "magnet_direction" in inputs else par.add("magnet_direction", 3)
        mag = par.add("magnet_props", 4)  # moment, remanence, diameter, length
        field = external_field_function(st.field, self.mag_pos, self.mag_dir, mag[0], mag[1], mag[2], mag[3])

        dip = ca.reshape(var.add("dipoles", 3 * n_all), 3, n_all)
        ext = ca.reshape(var.add("ext_P", 3 * n_ext), 3, n_ext) if n_ext else ca.SX(3, 0)
        xi = var.add("xi", n_in) if (st.model == "coupled" and n_in) else None
        for k, node in enumerate(st.ball_nodes):
            p = tube.node_position(node)
            if xi is not None:
                p = p + d * xi[k] * tube.node_tangent(node)
            self.positions.append(p)
        for j in range(n_ext):
            self.positions.append(L * ext[:, j])
        self.dipoles = [dip[:, i] for i in range(n_all)]
        # constraints (scaled to O(1))
        for m in self.dipoles:
            self.eq.append(ca.dot(m, m) - 1)
        P = self.positions
        if st.model == "coupled" and n_in:
            for k in range(n_in - 1):
                r = P[k + 1] - P[k]
                self.eq.append(ca.dot(r, r) / d**2 - 1)
            self.wire_length = tube.arc_length_integral_of_stretch(st.ball_nodes[0]) + d * xi[0]
            self.wire_index = len(self.eq)
            if st.pusher == "fixed_wire":  # the unloaded length s_p (a parameter)
                self.eq.append((self.wire_length - par.add("wire_length", 1)) / d)
            elif st.pusher == "tip":  # the distal inside ball's centre at the tip node
                self.eq.append(xi[n_in - 1])
            else:
                raise ValueError(f"pusher {st.pusher!r} is not one of {PUSHERS}")
        tip = tube.node_position(st.tube.intervals)
        tangent = tube.node_tangent(st.tube.intervals)
        for j in range(n_ext):
            i = n_in + j
            if i == 0:  # no inside ball: the first ball sits against the wire end at the tip
                r = P[0] - tip
                self.eq.append(ca.dot(r, r) / (0.5 * d) ** 2 - 1)
            else:
                r = P[i] - P[i - 1]
                self.eq.append(ca.dot(r, r) / d**2 - 1)
        for i in range(n_all):
            for j in range(max(i + 2, n_in), n_all):
                r = P[j] - P[i]
                self.ineq.append(ca.dot(r, r) / d**2 - 1)
                self.ineq_labels.append(("balls", i, j))
        if n_ext:
            self.ineq.append(ca.dot(P[n_in] - tip, tangent) / d)
            self.ineq_labels.append(("tip_face", n_in, st.tube.intervals))
            # the tube's body as spheres of radius OD/2: at the nodes up to (OD + d)/2 before
            # the tip, and one centred OD/2 behind the tip (its front touches the tip face), so
            # that a ball beyond the tip face is free while one folded back beside the end of
            # the tube, or through its rim, is not. Extended ball centres stay (OD + d)/2 away.
            clear = 0.5 * (self.od + d)
            tip_body = tip - 0.5 * self.od * tangent
            for j in range(n_ext):
                for node in st.clearance_nodes:
                    r = P[n_in + j] - tube.node_position(node)
                    self.ineq.append(ca.dot(r, r) / clear**2 - 1)
                    self.ineq_labels.append(("tube", n_in + j, node))
                r = P[n_in + j] - tip_body
                self.ineq.append(ca.dot(r, r) / clear**2 - 1)
                self.ineq_labels.append(("tube_end", n_in + j, st.tube.intervals))
        self.energy_chain_parts = chain_energy(P, self.dipoles, mu, self.m_ball, tube.g, field)
        self.energy_chain = sum(self.energy_chain_parts.values())
        self.field_at_tip = field(tip)

    @property
    def energy_tube(self):
        return self.tube.energy

    def tube_vector(self) -> ca.SX:
        return ca.vertcat(*[self._block(n) for n in self.tube_var_names])

    def chain_vector(self) -> ca.SX:
        names = [n for n in ("dipoles", "ext_P", "xi") if n in self.var.blocks]
        return ca.vertcat(*[self._block(n) for n in names]) if names else ca.SX(0, 1)

    def _block(self, name: str) -> ca.SX:
        return self.var.vector[self.var.slice(name)]


def chain_parameters(problem: Problem) -> dict:
    """Numeric values of the chain and magnet parameter blocks.

    ``wire_length`` (m, used by ``fixed_wire`` only) is the unloaded arc length of the
    proximal inside ball's station, s_p = L - (N - n - 1) d.
    """
    c, m = problem.chain, problem.magnet
    return {
        "wire_length": problem.tube.length - (c.inside_balls - 1) * c.ball_diameter,
        "ball_diameter": c.ball_diameter,
        "ball_moment": c.dipole_moment,
        "ball_mass": c.ball_mass,
        "tube_outer_diameter": problem.tube.outer_diameter,
        "magnet_position": np.asarray(m.position),
        "magnet_direction": np.asarray(m.direction),
        "magnet_props": np.array([m.dipole_moment, m.remanence, m.diameter, m.length]),
    }
