"""Closed-loop tip control (scripts/control_demo.py) and its warm steps (hybrid_casadi/sensitivity.py).

The loop's plant tip is checked against independent cold coupled forward solves at the
inputs the controller commanded; the controller's Newton steps (`tube_newton`, `chain_newton`
in `sequential_warm_step`) against IPOPT on the same NLPs and a cold sequential solve.
"""

from __future__ import annotations

import copy
import importlib.util

import numpy as np
import pytest
from helpers import ROOT

import hybrid_casadi as hc
from hybrid_casadi import sensitivity as S
from hybrid_casadi.statics import solve_forward

PAPER = "problems/paper.toml"
BENT = {"tube.tendons.0.tension": 3.924}
# the first extended ball rests on the tube's rounded end (a strictly active contact,
# tests/test_sensitivity.py)
CONTACT = {"chain.remanence": 0.02, "magnet.remanence": 0.3}


@pytest.fixture(scope="module")
def demo():
    spec = importlib.util.spec_from_file_location("control_demo", ROOT / "scripts" / "control_demo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def bent():
    problem = hc.load_problem(ROOT / PAPER, BENT)
    return problem, np.asarray(hc.forward(problem, model="coupled").tip)


def _cold_tip(demo, problem, inputs) -> np.ndarray:
    """The coupled model's tip at the inputs, solved cold with validation and refinement."""
    pr = S.with_parameters(problem, dict(zip(demo.NAMES, inputs, strict=True)))
    res = hc.forward(pr, model="coupled")
    assert res.status == "solved" and res.stable
    return np.asarray(res.tip)


def test_line_tracking_error_is_the_plants_own(demo, bent):
    """10 steps of the 10 mm line: every step's plant tip is the coupled model's equilibrium
    at the commanded inputs (a cold forward solve reproduces the last one to 1e-8 m), and
    the recorded tracking error is |tip - goal| of those solves."""
    problem, start = bent
    path = demo.paths(start, 10)["line"]
    r = demo.run(path, problem)
    rows = r["rows"]
    assert len(rows) == 10
    assert r["plant"].fallbacks == 0 and r["ctrl"].fallbacks == 0
    assert all(row["plant_stable"] for row in rows) and r["ctrl"].stable
    for row in (rows[4], rows[-1]):
        tip = _cold_tip(demo, problem, row["inputs"])
        assert np.linalg.norm(tip - row["tip"]) < 1e-8
        assert abs(np.linalg.norm(tip - row["goal"]) - row["error"]) < 1e-8
    errors = np.array([row["error"] for row in rows])
    # the waypoints are 1.1 mm apart: each step misses its waypoint by the model mismatch (the
    # sequential Jacobian is about 10 % off the coupled plant's here), not by a lag
    step = np.linalg.norm(path[1] - path[0])
    assert errors.max() < 0.15 * step
    moved = np.linalg.norm(rows[-1]["tip"] - start)
    assert abs(moved - 10e-3) < 1e-4  # the tip went the whole line


def test_feedback_shrinks_the_error(demo, bent):
    """A fixed goal 2.2 mm away: the sequential model's Jacobian is a few per cent off the
    coupled plant's, so each step cuts the error by that factor (at least 5 times here)
    until the solves' accuracy; the end state is the coupled equilibrium at the goal."""
    problem, start = bent
    goal = start + np.array([1e-3, 2e-3, 0.0])
    r = demo.run(np.tile(goal, (8, 1)), problem)
    errors = np.array([row["error"] for row in r["rows"]])
    assert errors[0] < 0.15 * np.linalg.norm(goal - start)
    for a, b in zip(errors[:-1], errors[1:], strict=True):
        assert b < 0.2 * a or a < 1e-10
    assert errors[-1] < 1e-9
    tip = _cold_tip(demo, problem, r["rows"][-1]["inputs"])
    assert np.linalg.norm(tip - goal) < 1e-8


def _moved(problem, du):
    names = ["tube.tendons.0.tension", "tube.base_rotation", "insertion"]
    u = np.array([S.value_of(problem, n) for n in names])
    return S.with_parameters(problem, dict(zip(names, u + du, strict=True))), names


@pytest.mark.parametrize("overrides", [BENT, CONTACT], ids=["free", "contact"])
def test_newton_warm_step_equals_ipopt(overrides):
    """`sequential_warm_step` by Newton (from the first-order predictor) equals IPOPT warm on
    the tube alone and the chain's NLP, and a cold sequential solve, at a moved input."""
    problem = hc.load_problem(ROOT / PAPER, overrides)
    fm, rep, p, nodes_s = solve_forward(problem, "sequential", refine=False)
    du = np.array([0.05, 0.01, 5e-4])
    moved, names = _moved(problem, du)
    sens = S.sensitivity_at(problem, fm, rep.x, p, rep.lam_g, names)
    newton = S.sequential_warm_step(moved, fm, nodes_s, rep, rep.x + sens.dx @ du)
    ipopt = S.sequential_warm_step(moved, fm, nodes_s, rep, newton=False)
    assert newton is not None and ipopt is not None
    (a, pa, tube_steps, chain_steps), (b, pb, _, _) = newton, ipopt
    assert tube_steps <= 5 and chain_steps <= 5
    np.testing.assert_array_equal(pa, pb)
    assert np.max(np.abs(a.x - b.x)) < 1e-8
    _, cold, pc, _ = solve_forward(moved, "sequential", refine=False)
    tip_a, tip_c = S.output_values(fm, a.x, pa)[:3], S.output_values(fm, cold.x, pc)[:3]
    assert np.linalg.norm(tip_a - tip_c) < 1e-9
    # the same point: the tube's KKT residual of IPOPT's answer is at its tolerance
    assert a.max_violation < 1e-10


def test_tube_newton_converges_quadratically_from_the_predictor():
    """From the last solution the residual is the input change's (first order); from x + dx dw
    it is second order: hundreds of times smaller, and Newton needs fewer steps."""
    problem = hc.load_problem(ROOT / PAPER, BENT)
    fm, rep, p, nodes_s = solve_forward(problem, "sequential", refine=False)
    du = np.array([0.02, 0.004, 2e-4])
    moved, names = _moved(problem, du)
    sens = S.sensitivity_at(problem, fm, rep.x, p, rep.lam_g, names)
    fn = S._sequential_functions(fm)
    p_tube = fn.tfm.parameters(moved, nodes_s)
    nt = S._cached(S._TUBE_NEWTON, fm, S._TubeNewton)
    residual = {}
    for name, x0 in (("last", rep.x), ("predicted", rep.x + sens.dx @ du)):
        residual[name] = np.max(np.abs(nt.residual(x0[:fn.ny], p_tube, x0[fn.lam_slice])[0]))
        nt.lu = None  # each from a fresh factorisation
        y, mu, steps, r = S.tube_newton(fm, x0[:fn.ny], x0[fn.lam_slice], p_tube)
        residual[name + " steps"] = steps
        assert r <= S.NEWTON_TOL
    assert residual["predicted"] < residual["last"] / 100
    assert residual["predicted steps"] < residual["last steps"]


def test_chain_newton_hands_a_contact_change_to_ipopt():
    """A closed contact released from the held active set (its multiplier set to zero):
    Newton's point has the ball inside the tube's end (g < 0), so `chain_newton` declines and
    `sequential_warm_step` solves the chain's NLP by IPOPT, which closes the contact again."""
    problem = hc.load_problem(ROOT / PAPER, CONTACT)
    fm, rep, p, nodes_s = solve_forward(problem, "sequential", refine=False)
    n_eq = S._sequential_functions(fm).n_eq
    assert S.chain_newton(fm, rep.x, p, rep.chain_lam_g) is not None
    released = rep.chain_lam_g.copy()
    released[n_eq:] = 0.0
    assert S.chain_newton(fm, rep.x, p, released) is None
    last = copy.copy(rep)  # the model's own last report stays as it is
    last.lam_g = rep.lam_g.copy()
    last.lam_g[fm.ineq_rows] = 0.0
    out = S.sequential_warm_step(problem, fm, nodes_s, last)
    assert out is not None and out[0].status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")  # IPOPT's
    sens = S.sensitivity_at(problem, fm, out[0].x, out[1], out[0].lam_g, ["tube.tendons.0.tension"])
    assert sens.active == [("tube_end", 6, 20)]


@pytest.mark.parametrize("overrides", [BENT, CONTACT], ids=["free", "contact"])
def test_coupled_kkt_newton_equals_ipopt(overrides):
    """`kkt_newton` on the coupled model's KKT system, warm from the last solution at a moved
    input, lands on IPOPT's warm solution (to IPOPT's accuracy: its barrier keeps a closed
    contact about 1e-9 m open) and, in contact, keeps the contact closed."""
    problem = hc.load_problem(ROOT / PAPER, overrides)
    fm, rep, p, nodes_s = solve_forward(problem, "coupled", refine=False)
    moved, _ = _moved(problem, np.array([0.05, 0.01, 5e-4]))
    pm = fm.parameters(moved, nodes_s)
    out = S.kkt_newton(fm, rep.x, pm, rep.lam_g)
    assert out is not None
    x, lam, steps, residual = out
    assert residual <= S.NEWTON_TOL and steps <= 10
    ref = S.step_solve(fm.nlp, rep.x, pm, rep.lam_g, rep.lam_x)
    assert ref.success
    tip, tip_ref = S.output_values(fm, x, pm)[:3], S.output_values(fm, ref.x, pm)[:3]
    assert np.linalg.norm(tip - tip_ref) < 1e-8
    g = np.asarray(fm.nlp.g_function(x, pm)).ravel()
    assert np.max(np.abs(g[:fm.ineq_rows.start])) < 1e-12  # the equality rows hold
    assert np.min(g[fm.ineq_rows]) > -1e-12  # no contact penetrated
    closed = np.flatnonzero(lam[fm.ineq_rows] < 0)
    assert closed.size == (1 if overrides is CONTACT else 0)


def test_coupled_kkt_newton_declines_a_contact_change():
    """The ball on the tube's end released from the held set: Newton's equilibrium would put
    it inside the tube (g < 0), so `kkt_newton` returns None (IPOPT's turn)."""
    problem = hc.load_problem(ROOT / PAPER, CONTACT)
    fm, rep, p, nodes_s = solve_forward(problem, "coupled", refine=False)
    assert S.kkt_newton(fm, rep.x, p, rep.lam_g) is not None
    released = rep.lam_g.copy()
    released[fm.ineq_rows] = 0.0
    assert S.kkt_newton(fm, rep.x, p, released) is None


def test_loop_through_a_contact_change(demo):
    """The weak chain on the tube's end, bent by 1 N, around a 12-step circle: the ball lifts off
    the tube's end and lands again. The plant's Newton declines at the switches (IPOPT takes
    those steps), nothing falls back to a cold solve, the plant stays stable, and cold coupled
    solves at the commanded inputs reproduce the plant's tip with and without the contact."""
    problem = hc.load_problem(ROOT / PAPER, {**CONTACT, "tube.tendons.0.tension": 1.0})
    start = np.asarray(hc.forward(problem, model="coupled").tip)
    path = demo.paths(start, 12)["circle"]
    closed = []
    plant_move = demo.Plant.move_to

    def move_to(self, pr, du, ctrl):
        seconds = plant_move(self, pr, du, ctrl)
        lam = self.rep.lam_g[self.fm.ineq_rows]
        closed.append(bool(np.any(lam < -1e-9)))
        return seconds

    demo.Plant.move_to = move_to
    try:
        r = demo.run(path, problem)
    finally:
        demo.Plant.move_to = plant_move
    assert True in closed and False in closed  # the contact opened and closed again
    assert r["plant"].newton_declined >= 1
    assert r["plant"].fallbacks == 0 and r["ctrl"].fallbacks == 0
    assert all(row["plant_stable"] for row in r["rows"])
    opened = closed.index(False)
    for row in (r["rows"][opened], r["rows"][-1]):
        tip = _cold_tip(demo, problem, row["inputs"])
        assert np.linalg.norm(tip - row["tip"]) < 1e-8
