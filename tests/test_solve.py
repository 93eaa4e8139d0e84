"""The IPOPT wrapper's warm re-solves: a failed warm start is detected early (after
`WARM_MAX_ITER` iterations, about a cold solve's count, not 100) and the forward solve falls
back to a cold start whose answer equals an independent cold solve."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import hybrid_casadi as hc
from hybrid_casadi import solve

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper.toml"


def test_failed_warm_start_costs_at_most_the_cap_then_falls_back(monkeypatch):
    calls = []
    original = solve.CompiledNLP.solve

    def recording(self, x0, p, lbx=None, ubx=None, lam_g0=None, lam_x0=None, capped=True, fast=True):
        rep = original(self, x0, p, lbx, ubx, lam_g0, lam_x0, capped, fast)
        calls.append((lam_g0 is not None and capped, rep.iterations, rep.success))
        return rep

    base = hc.load_problem(PAPER, {"tube.tendons.0.tension": 13.734, "magnet.direction": [0, 0, 1]})
    far = hc.with_values(base, {"tube.tendons.0.tension": 0.0, "magnet.direction": [0, 0, -1]})
    cold = hc.forward(far, model="coupled")  # reference: a cold solve
    hc.forward(base, model="coupled")
    monkeypatch.setattr(solve.CompiledNLP, "solve", recording)
    warm = hc.forward(far, model="coupled", warm=True)  # warm from a far-away solution
    warm_calls = [c for c in calls if c[0]]
    assert warm_calls and all(it <= solve.WARM_MAX_ITER for _, it, _ in warm_calls)
    assert any(not ok for _, _, ok in warm_calls), "the warm start was expected to fail here"
    assert warm.solved and cold.solved
    np.testing.assert_allclose(warm.balls, cold.balls, atol=1e-9)


def _lean_nlp(lean_rows):
    """min (x0 - 1)^2 + 3 x1^2 x2 + x2^2  s.t.  x0 x1 = 0.5,  sin(x2) + x0^2 = 1.2 (hand-made)."""
    import casadi as ca

    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 0)
    f = (x[0] - 1) ** 2 + 3 * x[1] ** 2 * x[2] + x[2] ** 2
    g = ca.vertcat(x[0] * x[1] - 0.5, ca.sin(x[2]) + x[0] ** 2 - 1.2)
    return solve.CompiledNLP(x, p, f, g, np.zeros(2), np.zeros(2), solve.ipopt_options(1e-12, 200),
                             lean_rows=lean_rows)


def test_lean_hessian_leaves_out_exactly_the_chosen_rows_curvature():
    """`CompiledNLP.lean_hessian` against the Hessian derived by hand: sigma grad^2 f +
    lambda_0 grad^2 g_0, with row 1's curvature (lambda_1 [[2, 0, 0], [0, 0, 0], [0, 0, -sin x2]])
    left out."""
    nlp = _lean_nlp([1])
    x, sigma, lam = np.array([0.7, -0.4, 0.3]), 1.7, np.array([0.9, -2.3])
    h = np.array(nlp.lean_hessian()(x, [], sigma, lam).full())
    x0, x1, x2 = x
    ref = sigma * np.array([[2.0, 0, 0], [0, 6 * x2, 6 * x1], [0, 6 * x1, 2.0]])
    ref += lam[0] * np.array([[0, 1.0, 0], [1.0, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(h, np.triu(ref), atol=1e-14)
    # and the exact Hessian is the lean one plus row 1's curvature
    full = _lean_nlp(None)
    h_full = np.array(full.solver.get_function("nlp_hess_l")(x, [], sigma, lam).full())
    np.testing.assert_allclose(np.triu(h_full), np.triu(ref + lam[1] * np.diag([2.0, 0, -math.sin(x2)])),
                               atol=1e-14)


def test_capped_warm_solve_with_a_lean_hessian_meets_the_exact_kkt_point():
    """The lean Hessian changes IPOPT's steps, not the KKT conditions: a capped warm solve
    from a perturbed start lands on the exact-Hessian solution."""
    exact = _lean_nlp(None)
    ref = exact.solve(np.array([0.8, 0.6, 0.4]), [])
    assert ref.success
    lean = _lean_nlp([0, 1])
    start = ref.x + np.array([0.05, -0.03, 0.04])
    rep = lean.solve(start, [], lam_g0=ref.lam_g * 1.3)
    assert rep.success, rep.status
    assert lean.warm_solver.get_function("nlp_hess_l").name() == "nlp_hess_l_lean"
    assert lean.solver.get_function("nlp_hess_l").name() == "nlp_hess_l"  # cold solves: exact
    np.testing.assert_allclose(rep.x, ref.x, atol=1e-9)
    np.testing.assert_allclose(rep.lam_g, ref.lam_g, atol=1e-7)


def test_a_capped_warm_solve_can_take_the_exact_hessian():
    """``lean=False``: the capped warm solve of an NLP with lean rows runs with the exact
    Hessian (the cold solver's function), keeps the warm cap, lands on the same KKT point as
    the lean one, and is a solver of its own (the lean warm solver is unchanged)."""
    ref = _lean_nlp(None).solve(np.array([0.8, 0.6, 0.4]), [])
    nlp = _lean_nlp([0, 1])
    start = ref.x + np.array([0.05, -0.03, 0.04])
    exact = nlp.solve(start, [], lam_g0=ref.lam_g * 1.3, lean=False)
    assert exact.success, exact.status
    solver = nlp._get("warm_exact")
    assert solver.get_function("nlp_hess_l").name() == "nlp_hess_l"
    assert nlp.warm_solver.get_function("nlp_hess_l").name() == "nlp_hess_l_lean"
    np.testing.assert_allclose(exact.x, ref.x, atol=1e-9)
    short = nlp.solve(np.array([2.0, 1.0, 1.0]), [], lam_g0=np.zeros(2), lean=False)
    assert short.iterations <= solve.WARM_MAX_ITER


def test_idle_variables_are_left_out_and_the_answers_are_full_vectors():
    """``idle``: the hand-made NLP of `_lean_nlp` with two extra variables in neither f nor g,
    placed between the others. Solved cold and warm (with bounds on the others and lam_x), its
    answers are full vectors with 0 at the idle entries, and the others are the 3-variable
    NLP's solution; an idle variable that appears in the rows is refused."""
    import casadi as ca
    import pytest

    ref = _lean_nlp(None).solve(np.array([0.8, 0.6, 0.4]), [])
    x = ca.SX.sym("x", 5)
    p = ca.SX.sym("p", 0)
    a, b, c = x[0], x[2], x[4]  # the idle ones: x[1], x[3]
    f = (a - 1) ** 2 + 3 * b ** 2 * c + c ** 2
    g = ca.vertcat(a * b - 0.5, ca.sin(c) + a ** 2 - 1.2)
    nlp = solve.CompiledNLP(x, p, f, g, np.zeros(2), np.zeros(2), solve.ipopt_options(1e-12, 200), idle=[1, 3])
    assert nlp.nx == 5
    cold = nlp.solve(np.array([0.8, 7.0, 0.6, -3.0, 0.4]), [])
    assert cold.success and cold.x.shape == (5,) and cold.lam_x.shape == (5,)
    np.testing.assert_allclose(cold.x[[0, 2, 4]], ref.x, atol=1e-9)
    assert cold.x[1] == 0.0 and cold.x[3] == 0.0
    lbx, ubx = np.full(5, -10.0), np.full(5, 10.0)
    warm = nlp.solve(cold.x + 0.02, [], lbx, ubx, lam_g0=cold.lam_g, lam_x0=cold.lam_x)
    assert warm.success
    np.testing.assert_allclose(warm.x[[0, 2, 4]], ref.x, atol=1e-9)
    np.testing.assert_allclose(np.asarray(nlp.g_function(warm.x, [])).ravel(), 0.0, atol=1e-9)
    with pytest.raises(ValueError, match="idle"):
        solve.CompiledNLP(x, p, f, g + x[1], np.zeros(2), np.zeros(2), solve.ipopt_options(), idle=[1, 3])


def test_a_solve_with_its_own_iteration_limit_stops_there_and_shares_the_derivatives():
    """``max_iter``: the cold solve of the hand-made NLP from (2, 1, 1) needs more than 2
    IPOPT iterations; capped at 2 it stops there (IPOPT's status says so), the uncapped one
    still converges to the same KKT point as before, and the capped solver reuses the cold
    solver's Hessian function (no second build)."""
    nlp = _lean_nlp(None)
    start = np.array([2.0, 1.0, 1.0])
    ref = nlp.solve(start, [])
    assert ref.success and ref.iterations > 2
    short = nlp.solve(start, [], max_iter=2)
    assert not short.success and short.status == "Maximum_Iterations_Exceeded" and short.iterations == 2
    again = nlp.solve(start, [])
    np.testing.assert_allclose(again.x, ref.x, atol=1e-12)
    assert again.iterations == ref.iterations
    capped = nlp._get("cold", None, 2)
    assert capped.get_function("nlp_hess_l") is not None
    assert capped.get_function("nlp_hess_l").name() == nlp.solver.get_function("nlp_hess_l").name()
    # a warm solve with its own limit: the multipliers start it, the limit is the one given
    w = nlp.solve(start, [], lam_g0=ref.lam_g, capped=False, max_iter=1)
    assert w.iterations <= 1 and not w.success


def test_a_nan_during_a_solve_prints_nothing_at_print_level_0(capfd):
    """IPOPT recovers from a NaN in a trial point by cutting the step; CasADi's "NaN detected"
    warning for it would otherwise fill a long run's stderr (one line per evaluation). Raised
    print levels (-v, solver.print_level) keep it."""
    import casadi as ca

    x = ca.SX.sym("x", 1)
    p = ca.SX.sym("p", 0)
    f = ca.sqrt(x[0]) - x[0]  # NaN for x < 0: the start and the first trial points
    quiet = solve.CompiledNLP(x, p, f, ca.SX(0, 1), np.zeros(0), np.zeros(0), solve.ipopt_options(1e-10, 50))
    quiet.solve(np.array([-1.0]), np.zeros(0))
    assert "NaN detected" not in capfd.readouterr().err
    with solve.ipopt_print_level(1):  # as -v does
        quiet.solve(np.array([-1.0]), np.zeros(0))
    seen = capfd.readouterr()
    assert "NaN detected" in seen.out + seen.err
