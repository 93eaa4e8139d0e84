"""The sequential IK's fitted tube (hybrid_casadi/tube_fit.py, the problem key ``ik.tube_fit``).

The fit of the tube's node states in (tension, rotation) is checked against tube solves at
points it was not built from, in the world frame with a base offset and an insertion (so the
rotation about z and the translation are checked too); the IK on the fit is checked by round
trips on the tube's own equations, beside the IK on the tube's rows, and by a direction
circle of the dexterity search. Where the fit cannot serve (two tendons, a fit
outside its tolerance) the IK keeps the tube's rows.
"""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from helpers import PROBLEMS

from hybrid_casadi import ik as ikmod
from hybrid_casadi import tube_fit
from hybrid_casadi.nlp import HybridStructure, structure_for
from hybrid_casadi.problem import load_problem
from hybrid_casadi.statics import _solve_tube_alone, forward_result, get_model


@pytest.fixture(scope="module")
def problem():
    return load_problem(PROBLEMS / "dexterity.toml", ['magnet.field="exact"', "solver.nodes=8", "ik.tube_fit=true"])


def test_fit_against_tube_solves_between_its_samples(problem):
    """At random (tension, rotation, insertion) with the base moved off the origin, the fit's
    world node states (`tube_fit.fitted_node_states`, the CasADi rows of the IK) against the
    tube solved alone there: within `FIT_TOLERANCE` (m) and its quaternion share."""
    moved = replace(problem, tube=replace(problem.tube, base_position=(0.004, -0.003, 0.012)))
    hs, nodes_s = structure_for(moved, "sequential")
    fit = tube_fit.fit_for(moved, hs, nodes_s)
    assert fit is not None and fit.error <= tube_fit.FIT_TOLERANCE
    n, L = hs.tube.intervals, moved.tube.length
    coef = ca.SX.sym("c", *fit.coefficients.shape)
    tau, phi, ins = ca.SX.sym("tau"), ca.SX.sym("phi"), ca.SX.sym("ins")
    base = ca.DM(moved.tube.base_position) / L + ca.vertcat(0, 0, ins)
    rows = ca.Function("fit", [coef, tau, phi, ins],
                       [tube_fit.fitted_node_states(coef, tau, phi, base, n, fit.max_tension)])
    tube_fm = get_model(HybridStructure(hs.tube, "tube"), moved.solver.tolerance, moved.solver.max_iterations)
    rng = np.random.default_rng(11)
    for _ in range(6):
        t, ph, dz = rng.uniform(0, fit.max_tension), rng.uniform(-2 * math.pi, 2 * math.pi), rng.uniform(-0.02, 0.02)
        at = ikmod.with_inputs(moved, [t], ph, moved.magnet.direction, insertion=dz)
        rep, p = _solve_tube_alone(at, tube_fm, nodes_s, False)
        assert rep.success
        ev = tube_fm.evaluate(rep.x, p)
        solved = np.concatenate([np.asarray(ev["node_p"])[:, 1:] / L, np.asarray(ev["node_q"])[:, 1:]]).T
        got = np.asarray(rows(fit.coefficients, t, ph, dz / L)).reshape(n, 7)
        assert np.abs(got[:, :3] - solved[:, :3]).max() * L < tube_fit.FIT_TOLERANCE, (t, ph)
        assert np.abs(got[:, 3:] - solved[:, 3:]).max() < tube_fit.FIT_TOLERANCE / L, (t, ph)


def _reachable_goals(prob, count, seed):
    """Goals reachable by construction: forward solves of seeded tensions, rotations, magnet
    directions and insertions (stable ones)."""
    rng = np.random.default_rng(seed)
    goals = []
    while len(goals) < count:
        m = rng.normal(size=3)
        at = ikmod.with_inputs(prob, [rng.uniform(1, 10)], rng.uniform(-math.pi, math.pi), m / np.linalg.norm(m),
                               insertion=rng.uniform(0.005, 0.03))
        f = forward_result(at, "sequential")
        if f["status"] == "solved" and f["stable"]:
            goals.append((np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
    return goals


def test_fitted_ik_meets_the_goals_of_the_full_ik():
    """Goals reachable by construction on the paper robot, the IK with the insertion free: on
    the fitted tube (``ik.tube_fit = true``) 8 goals, on the tube's rows 3 of them; every one
    met on its forward re-solve (the round trip, the tube's own equations); the fitted NLP
    carries no tube multipliers and fewer than half the rows."""
    free = "tension,rotation,magnet-direction,insertion"
    goals = _reachable_goals(load_problem(PROBLEMS / "paper.toml", ["solver.nodes=10"]), 8, 5)
    models = {}
    for fitted, some in ((True, goals), (False, goals[:3])):
        prob = load_problem(PROBLEMS / "paper.toml", ["solver.nodes=10", f"ik.tube_fit={str(fitted).lower()}"])
        bad = []
        for k, (goal, v) in enumerate(some):
            r = ikmod.ik_result(prob, goal, v, "sequential", free=free)
            if not (r["status"] == "solved" and r["position_error"] < ikmod.POSITION_TOL
                    and r["direction_error"] < ikmod.DIRECTION_TOL and r["stable"]):
                bad.append(f"goal {k}: {r['status']} ({r['reason']})")
        assert not bad, f"fitted {fitted}: " + "; ".join(bad)
        st, _ = ikmod.ik_structure(prob, "sequential", False, True)
        assert st.tube_fit is fitted
        models[fitted] = ikmod.get_ik_model(st, prob)
    assert "ik_lambda_tube" not in models[True].var.blocks
    assert models[True].nlp.ng < models[False].nlp.ng / 2


@pytest.mark.slow
def test_a_direction_circle_on_the_fitted_tube():
    """The dexterity search on the fitted tube: an 8-direction front circle at (25, 0, 110) mm
    with every input free (exact field) is met all round, each entry confirmed by its round
    trip (solved means within 0.1 mm and 0.5 deg on the tube's own equations, stable), the
    magnet clear of the robot."""
    from hybrid_casadi import dexterity_search as ds

    prob = load_problem(PROBLEMS / "dexterity.toml", ['magnet.field="exact"', "solver.nodes=10", "ik.tube_fit=true"])
    entries = ds.solve_circle(prob, [0.025, 0.0, 0.110], "front", 8, "sequential",
                              "tension,rotation,magnet-direction,magnet-position,insertion,extension")
    assert [e["status"] for e in entries] == ["solved"] * 8, [e.get("reason") for e in entries]
    for e in entries:
        assert e["position_error"] < ikmod.POSITION_TOL and e["direction_error"] < ikmod.DIRECTION_TOL
        assert e["stable"] is True and e["magnet_clearance"] >= prob.ik.magnet_clearance - 1e-6


def test_two_tendons_keep_the_tube_rows(problem):
    """The fit is of one tension: a second tendon keeps the tube's equilibrium rows."""
    t = problem.tube.tendons[0]
    two = replace(problem, tube=replace(problem.tube, tendons=(t, replace(t, angle=t.angle + math.pi / 2))))
    hs, nodes_s = structure_for(two, "sequential")
    assert tube_fit.fit_for(two, hs, nodes_s) is None
    st, _ = ikmod.ik_structure(two, "sequential", False)
    assert not st.tube_fit


def test_a_fit_outside_its_tolerance_is_not_used(problem, monkeypatch):
    """A fit whose error at its check points exceeds `FIT_TOLERANCE` is not used (the IK keeps
    the tube's rows), and the measured error it carries is the real one: a tolerance below
    it rejects it."""
    prob = replace(problem, solver=replace(problem.solver, nodes=7))
    hs, nodes_s = structure_for(prob, "sequential")
    fit = tube_fit.build_fit(prob, hs, nodes_s)
    assert 0 < fit.error <= tube_fit.FIT_TOLERANCE
    monkeypatch.setattr(tube_fit, "FIT_TOLERANCE", 0.5 * fit.error)
    monkeypatch.setattr(tube_fit, "_FITS", {})
    assert tube_fit.fit_for(prob, hs, nodes_s) is None
    st, _ = ikmod.ik_structure(prob, "sequential", False)
    assert not st.tube_fit
    # and a coarse fit's error is seen: degree 2 in the tension misses the tendon's bending
    coarse = tube_fit.build_fit(prob, hs, nodes_s, degrees=(2, 1))
    assert coarse.error > 1e3 * fit.error
