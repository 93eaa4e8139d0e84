"""The keys every `forward` object carries, whatever the model (docs/interface.md).

`complete_forward` is applied by each model's result builder (`statics.result_object`,
`closedform.forward_result`) as its last step, so the closed form, the sequential and the
coupled model give the same key set: a key whose meaning does not exist for a model is
``null`` (e.g. ``internal_force`` of the closed form, ``wire_tension`` of the sequential
model). It adds

* ``inputs``: what produced the result (tendon tensions N, base rotation rad, the magnet's
  pose, remanence T and field model, the chain's extension, the model);
* ``units``: the unit of every numeric key, by dotted path (``"energy.elastic": "J"``), plus
  the kinds ``length``, ``energy``, ``force``, ``time`` of earlier versions.

`internal_loads` turns the collocation's multipliers into the internal force n(s) and moment
m(s) at the nodes (see its docstring for the derivation).
"""

from __future__ import annotations

import numpy as np

FORWARD_KEYS = (
    "model", "status", "reason", "tube_tip", "tube_tip_rotation", "centerline", "frames",
    "internal_force", "internal_moment", "balls", "dipoles", "tip", "tip_direction", "energy",
    "stable", "active_contacts", "field_at_tube_tip", "field_direction", "chain_length",
    "wire_tension", "wire_length", "protrusion", "magnet_clearance", "warnings", "inputs",
    "solver", "units",
)
"""Top-level keys of every `forward` object with a ball chain (a tube alone has no
``balls`` / ``dipoles``, as before)."""

ENERGY_KEYS = ("elastic", "tendon", "gravitational", "loads", "magnetic", "magnetic_external",
               "magnetic_internal", "chain_gravitational", "total")
SOLVER_KEYS = ("status", "iterations", "seconds", "build_seconds", "solve_seconds", "max_violation",
               "ipopt_seconds", "chain_presolve_iterations", "orthonormality_error",
               "quaternion_norm_error", "discretisation_error", "discretisation_tolerance", "nodes",
               "reduced_hessian_min_eigenvalue", "seed")

FORWARD_UNITS = {
    # kinds (kept from earlier versions)
    "length": "m", "energy": "J", "force": "N", "moment": "N m", "time": "s", "angle": "rad",
    "field": "T",
    # keys
    "tube_tip": "m", "tube_tip_rotation": "1", "centerline": "m", "frames": "1",
    "internal_force": "N", "internal_moment": "N m", "balls": "m", "dipoles": "1", "tip": "m",
    "tip_direction": "1", "active_contacts": "1 (ball index)", "field_at_tube_tip": "T",
    "field_direction": "1", "chain_length": "m", "wire_tension": "N", "wire_length": "m",
    "protrusion": "m", "magnet_clearance": "m", "tube_tip_proxy": "m",
    "energy.elastic": "J", "energy.tendon": "J", "energy.gravitational": "J", "energy.loads": "J",
    "energy.magnetic": "J", "energy.magnetic_external": "J", "energy.magnetic_internal": "J",
    "energy.chain_gravitational": "J", "energy.total": "J",
    "inputs.tendon_tensions": "N", "inputs.base_rotation": "rad", "inputs.base_position": "m",
    "inputs.bending_angle": "rad", "inputs.extended_balls": "1", "inputs.total_balls": "1",
    "inputs.chain_length": "m", "inputs.magnet.position": "m", "inputs.magnet.direction": "1",
    "inputs.magnet.remanence": "T", "inputs.magnet.diameter": "m", "inputs.magnet.length": "m",
    "inputs.gravity": "m/s^2",
    "solver.iterations": "1", "solver.seconds": "s", "solver.ipopt_seconds": "s",
    "solver.build_seconds": "s", "solver.solve_seconds": "s",
    "solver.max_violation": "1 (scaled residual)", "solver.chain_presolve_iterations": "1",
    "solver.orthonormality_error": "1", "solver.quaternion_norm_error": "1",
    "solver.discretisation_error": "m", "solver.discretisation_tolerance": "m", "solver.nodes": "1",
    "solver.reduced_hessian_min_eigenvalue": "1 (scaled by E I / L)", "solver.seed": "1",
    "lengths.tube": "m", "lengths.total": "m", "lengths.extended_balls": "1",
    "case.index": "1", "case.seconds": "s",
}
"""Unit of every numeric key of a `forward` object (and of a batch case file), by dotted path;
list items share their list's unit."""


def forward_inputs(problem, model: str) -> dict:
    """The inputs that produced a forward result (SI units; see `FORWARD_UNITS`)."""
    tube, chain, magnet = problem.tube, problem.chain, problem.magnet
    has_chain = bool(problem.has_chain)
    return {
        "model": model,
        "tendon_tensions": [float(t.tension) for t in tube.tendons],
        "base_rotation": float(tube.base_rotation),
        "base_position": [float(x) for x in tube.base_position],
        "bending_angle": None,
        "extended_balls": int(chain.extended_balls) if has_chain else 0,
        "total_balls": int(chain.total_balls) if has_chain else 0,
        "chain_length": float(chain.extended_balls * chain.ball_diameter) if has_chain else 0.0,
        "magnet": None if magnet is None else {
            "position": [float(x) for x in magnet.position],
            "direction": [float(x) for x in magnet.direction],
            "remanence": float(magnet.remanence), "diameter": float(magnet.diameter),
            "length": float(magnet.length)},
        "field": None if magnet is None else str(magnet.field),
        "gravity": [float(x) for x in problem.environment.gravity],
    }


def complete_forward(result: dict, problem, model: str) -> dict:
    """Give a forward object the common key set (missing keys ``null``), ``inputs`` and ``units``.

    Keys the builder set are kept (the closed form's own ``inputs`` entries, e.g. the tensions
    an IK found, win over the problem's). Returns ``result`` (modified in place).
    """
    inputs = forward_inputs(problem, model)
    inputs.update(result.get("inputs") or {})
    result["inputs"] = inputs
    for key in FORWARD_KEYS:
        if key in ("balls", "dipoles") and not problem.has_chain:
            continue
        result.setdefault(key, None)
    if result.get("warnings") is None:
        result["warnings"] = []
    for key, keys in (("energy", ENERGY_KEYS), ("solver", SOLVER_KEYS)):
        if isinstance(result.get(key), dict):
            for sub in keys:
                if sub in ("magnetic", "magnetic_external", "magnetic_internal",
                           "chain_gravitational") and not problem.has_chain:
                    continue
                result[key].setdefault(sub, None)
    units = dict(FORWARD_UNITS)
    units.update(result.get("units") or {})
    result["units"] = units
    return result


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of quaternions (w, x, y, z), row-wise for (n, 4) arrays."""
    aw, av = a[..., :1], a[..., 1:]
    bw, bv = b[..., :1], b[..., 1:]
    w = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    v = aw * bv + bw * av + np.cross(av, bv)
    return np.concatenate([w, v], axis=-1)


def internal_loads(costates: np.ndarray, node_q: np.ndarray, energy_ref: float,
                   length: float) -> tuple[np.ndarray, np.ndarray]:
    """Internal force n(s) and moment m(s) (world frame, about p(s)) at the nodes, from the
    multipliers of the tube's collocation constraints.

    Derivation (`hybrid_casadi.tube`): the NLP minimises U / E_ref, E_ref = E I / L, over the
    node states X_j = (p_j / L, q_j) subject to, on each interval j, the two stage residuals
    Y_i - (X_j + h sum a_ik f_k) and the continuity residual X_{j+1} - (X_j + h sum b_k f_k),
    with the Lagrangian U / E_ref + lambda . g. The node X_{j+1} enters only the continuity
    residual of interval j (coefficient +1), the next interval's three residuals (-1 each) and
    the point loads -F . p - M . theta. Stationarity in X_{j+1} therefore says the continuity
    multiplier lambda_j (7 values) is the co-state of the node: its position part is the
    force transmitted across the cut just proximal of node j+1, n = lambda_p E_ref / L, and
    for a small world rotation dq = 1/2 (0, dtheta) q its quaternion part mu does the work
    E_ref mu . dq = m . dtheta, i.e. m = E_ref / 2 vec(mu q*). At the tip node this gives
    n(L) = F, m(L) = M, the tip loads; at the base node (a parameter) the co-state is the sum
    of interval 0's three multipliers. Because the tendon term of U is the tendon's length,
    the multipliers are the loads carried by the tube and its tendons cut together at s:
    the external loads distal of s (docs/model.md, 'Equations and corrections to the
    paper'); the tube material's own force is n - sum_i tau_i t_i(s), its moment
    m - sum_i (R r_i) x tau_i t_i(s).

    Parameters
    ----------
    costates : (21 N,) array
        Multipliers of the tube's collocation constraints (interval by interval: stage 1,
        stage 2, continuity; each (p / L, q)), for the objective scaled by ``energy_ref``.
    node_q : (4, N + 1) array
        Node quaternions (w, x, y, z), base first.
    energy_ref : float
        E I / L (J), the NLP's energy scale.
    length : float
        Tube length L (m), the position scale.

    Returns
    -------
    n, m : (N + 1, 3) arrays
        N and N m, world frame, base first.
    """
    lam = np.asarray(costates, dtype=float).reshape(-1, 3, 7)  # (interval, group, state)
    nodal = np.concatenate([lam[:1].sum(axis=1), lam[:, 2, :]], axis=0)  # (N + 1, 7)
    n = nodal[:, :3] * energy_ref / length
    q = np.asarray(node_q, dtype=float).T
    q_conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    m = 0.5 * energy_ref * _quat_mul(nodal[:, 3:], q_conj)[:, 1:]
    return n, m


IK_KEYS = (
    "model", "status", "reason", "goal", "direction", "tendon_tensions", "base_rotation",
    "field_direction", "magnet", "chain_length", "extended_balls_equivalent", "bending_angle",
    "tip", "tip_direction", "position_error", "direction_error", "stable", "forward", "closest",
    "attempts", "warnings", "solver", "units", "insertion", "extended_balls", "magnet_clearance", "family",
)
"""Top-level keys of every `ik` object (closed form and mechanics; ``null`` where a model has
no such thing)."""

IK_UNITS = {
    "length": "m", "angle": "rad", "force": "N", "time": "s",
    "goal": "m", "direction": "1", "tendon_tensions": "N", "base_rotation": "rad",
    "field_direction": "1", "magnet.position": "m", "magnet.direction": "1", "chain_length": "m",
    "extended_balls_equivalent": "1", "bending_angle": "rad", "tip": "m", "tip_direction": "1",
    "position_error": "m", "direction_error": "rad", "closest.tip": "m",
    "closest.tip_direction": "1", "closest.distance": "m", "closest.direction_error": "rad",
    "closest.tension": "N", "closest.base_rotation": "rad", "closest.bending_angle": "rad",
    "closest.chain_length": "m", "closest.tendon_tensions": "N", "closest.field_direction": "1",
    "closest.extended_balls_equivalent": "1", "attempts": "1", "reason_code": "1",
    "solver.iterations": "1", "solver.seconds": "s", "solver.ipopt_seconds": "s",
    "solver.build_seconds": "s", "solver.solve_seconds": "s",
    "solver.max_violation": "1 (scaled residual)", "solver.objective": "1 (scaled)",
    "forward": "see the forward object's own units",
    "insertion": "m", "extended_balls": "1", "magnet_clearance": "m",
    "family": "chain_up / chain_down (docs/dexterity.md)",
}
"""Unit of every numeric key of an `ik` object, by dotted path."""


def complete_ik(result: dict, problem, build_seconds: float = 0.0) -> dict:
    """Give an ik object the common key set (missing keys ``null``), the magnet it used and
    ``units``; ``solver.build_seconds`` / ``solve_seconds`` split its time. In place."""
    for key in IK_KEYS:
        result.setdefault(key, None)
    if result["magnet"] is None:
        m = problem.magnet
        result["magnet"] = {"position": None if m is None else [float(x) for x in m.position],
                            "direction": None if m is None else [float(x) for x in m.direction]}
    if result["warnings"] is None:
        result["warnings"] = []
    solver = result["solver"]
    if isinstance(solver, dict):
        total = float(solver.get("seconds") or 0.0)
        solver["build_seconds"] = float(build_seconds)
        solver["solve_seconds"] = max(total - float(build_seconds), 0.0)
    units = dict(IK_UNITS)
    units.update(result.get("units") or {})
    result["units"] = units
    return result
