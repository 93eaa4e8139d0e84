"""The structured second-order test (hybrid_casadi/stability.py) against references written here.

(a) a dense eigen-decomposition of Q^T H Q (Q an orthonormal basis of the active constraints'
null space, scipy's SVD) on solved equilibria of the tube and the coupled hybrid; H is shifted
by -c I so that the smallest eigenvalue crosses zero, where the structured decision must flip
(the eigenvalues of the shifted pencil are exactly lambda_i - c); (b) known equilibria: a
straight rod under a compressive tip load below and beyond Euler's buckling load
pi^2 EI / (4 L^2); (c) the reported eigenvalue (sparse Lanczos) against the dense value.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from helpers import PAPER

from hybrid_casadi import load_problem
from hybrid_casadi.stability import (
    StageLayout,
    StructuredTest,
    dense_reduced_min_eig,
    reduced_hessian_min_eig,
    sparse_min_eig,
)
from hybrid_casadi.statics import forward_result, solve_forward
from hybrid_casadi.validation import ProblemError

NO_GRAVITY = "environment.gravity=[0,0,0]"


def kkt_parts(problem, model):
    """A solved equilibrium's full Lagrangian Hessian, the active constraints' Jacobian and
    the structures the structured test needs (its own patterns, built here)."""
    fm, rep, p, _ = solve_forward(problem, model, refine=False)
    assert rep.success
    hess = fm.nlp.solver.get_function("nlp_hess_l")
    jac = fm.nlp.solver.get_function("nlp_jac_g")
    h = sp.csc_matrix(hess(rep.x, p, 1.0, rep.lam_g).sparse())
    H = (h + sp.triu(h, 1).T).toarray()
    J = np.asarray(jac(rep.x, p)[1].sparse().toarray())
    g = np.asarray(fm.nlp.g_function(rep.x, p)).ravel()
    ineq = np.arange(g.size)[fm.ineq_rows]
    active = ineq[(g[ineq] < 1e-7) & (rep.lam_g[ineq] < -1e-10)]
    rows = np.concatenate([np.arange(fm.n_tube_rows, fm.ineq_rows.start), active]).astype(int)
    v = fm.var
    lay = StageLayout(fm.structure.tube.intervals, v.blocks["tube_X"][0], v.blocks["tube_Y"][0],
                      v.blocks["tube_W"][0], v.size)
    return fm, rep, H, J, rows, lay


def dense_min_eig(H, Ja):
    """Smallest eigenvalue of H on null(Ja), absolute (orthonormal basis by SVD)."""
    Q = sla.null_space(Ja, rcond=1e-12)
    return float(np.linalg.eigvalsh(Q.T @ H @ Q)[0]), Q


def structured(H, J, rows, lay, n_tube_rows):
    """The structured decision on dense H, J (every diagonal entry in the pattern)."""
    Ht = sp.triu(sp.coo_matrix(H + 0.0 * np.eye(H.shape[0])), format="coo")
    Ht = sp.coo_matrix((np.append(Ht.data, np.zeros(H.shape[0])),
                        (np.append(Ht.row, np.arange(H.shape[0])), np.append(Ht.col, np.arange(H.shape[0])))),
                       shape=H.shape).tocsc()
    Ht.sum_duplicates()
    Ht = Ht.tocoo()
    Jc = sp.coo_matrix(J)
    test = StructuredTest(lay, Ht.row, Ht.col, Jc.row, Jc.col, n_tube_rows)
    return test(Ht.data, Jc.data, rows)


CASES = [
    ("tube", ["chain.total_balls=0", "tube.tendons.0.tension=3.924", "solver.nodes=6"]),
    ("tube", ["chain.total_balls=0", "tube.tendons.0.tension=13.734", "solver.nodes=8",
              "loads=[{s=0.05, force=[0.1,0.2,-0.3], moment=[0,0.01,0]}]"]),
    ("coupled", ["tube.tendons.0.tension=3.924", "solver.nodes=8"]),
    ("coupled", ["tube.tendons.0.tension=13.734", "solver.nodes=10", "magnet.direction=[0,-1,0]"]),
]


@pytest.mark.parametrize(("model", "overrides"), CASES)
def test_decision_flips_where_the_dense_eigenvalue_crosses_zero(model, overrides):
    fm, rep, H, J, rows, lay = kkt_parts(load_problem(PAPER, overrides), model)
    keep = np.concatenate([np.arange(fm.n_tube_rows), rows])
    lam_min, _ = dense_min_eig(H, J[keep])
    scale = np.abs(H).max()
    print(f"\n{model} {overrides[1:]}: dense lambda_min {lam_min:.3e} (|H| max {scale:.2e})")
    assert lam_min > 0  # solved equilibria of the paper robot are stable
    assert structured(H, J, rows, lay, fm.n_tube_rows) is True
    for c, expect in ((0.5, True), (0.9, True), (1.1, False), (2.0, False), (30.0, False)):
        Hc = H - c * lam_min * np.eye(H.shape[0])
        ref, _ = dense_min_eig(Hc, J[keep])
        assert (ref > 0) is expect
        assert structured(Hc, J, rows, lay, fm.n_tube_rows) is expect, (c, ref)


def euler_rod(load_factor: float, nodes: int = 10):
    rod = ["chain.total_balls=0", "tube.length=1.0", "tube.outer_diameter=0.005", "tube.inner_diameter=0.0",
           "tube.youngs_modulus=200e9", "tube.shear_modulus=80e9", "tube.density=0.0",
           "tube.tendons=[]", NO_GRAVITY, f"solver.nodes={nodes}", "solver.eigenvalue=true"]
    EI = load_problem(PAPER, rod).tube.bending_stiffness
    P = load_factor * math.pi**2 * EI / 4.0  # cantilever: P_cr = pi^2 EI / (4 L^2), L = 1 m
    prob = load_problem(PAPER, [*rod, f"loads=[{{s=1.0, force=[0,0,{-P!r}], moment=[0,0,0]}}]"])
    return replace(prob, magnet=None)  # no magnet: the 1 m rod would pass through the paper's


@pytest.mark.parametrize(("factor", "stable"), [(0.5, True), (0.95, True), (1.1, False), (3.0, False)])
def test_straight_rod_under_axial_load_buckles_beyond_euler(factor, stable):
    res = forward_result(euler_rod(factor), "tube")
    assert res["status"] in ("solved", "inaccurate")
    assert abs(res["tube_tip"][0]) < 1e-9 and abs(res["tube_tip"][1]) < 1e-9  # the straight branch
    assert res["stable"] is stable
    assert (res["solver"]["reduced_hessian_min_eigenvalue"] > 0) is stable


def test_eigenvalue_reported_on_request_only():
    """The diagnostic eigenvalue is null unless ``solver.eigenvalue = true``; the decision is
    the same either way, and a non-boolean value is a one-line input error."""
    plain = load_problem(PAPER, ["chain.total_balls=0", NO_GRAVITY])
    asked = load_problem(PAPER, ["chain.total_balls=0", NO_GRAVITY, "solver.eigenvalue=true"])
    a, b = forward_result(plain, "tube"), forward_result(asked, "tube")
    assert a["solver"]["reduced_hessian_min_eigenvalue"] is None
    assert b["solver"]["reduced_hessian_min_eigenvalue"] > 0
    assert a["stable"] is b["stable"] is True
    with pytest.raises(ProblemError, match="solver.eigenvalue.*true or false"):
        load_problem(PAPER, ["solver.eigenvalue=1"])


@pytest.mark.parametrize(("model", "overrides"), CASES[:3])
def test_reported_eigenvalue_matches_dense_reference(model, overrides):
    fm, rep, H, J, rows, lay = kkt_parts(load_problem(PAPER, overrides), model)
    keep = np.concatenate([np.arange(fm.n_tube_rows), rows])
    tube_states = np.concatenate([np.arange(fm.var.size)[fm.var.slice(n)] for n in ("tube_X", "tube_Y")])
    dense = reduced_hessian_min_eig(H, J[keep], tube_states, np.arange(fm.n_tube_rows))
    lam_min, Q = dense_min_eig(H, J[keep])
    ev = np.linalg.eigvalsh(Q.T @ H @ Q)
    assert dense == pytest.approx(lam_min / np.abs(ev).max(), rel=1e-6)  # the same quantity
    fast = sparse_min_eig(sp.csr_matrix(H), sp.csr_matrix(J[keep]), True)
    assert fast == pytest.approx(dense, rel=1e-2)  # the scale (largest |eigenvalue|) to ~1e-3
    assert fm.judge(rep, fm.parameters(load_problem(PAPER, overrides), solve_forward(
        load_problem(PAPER, overrides), model, refine=False)[3])).min_eig == pytest.approx(dense, rel=1e-2)
    neg = sparse_min_eig(sp.csr_matrix(H - 2 * lam_min * np.eye(H.shape[0])), sp.csr_matrix(J[keep]), False)
    assert neg == pytest.approx(-lam_min / (np.abs(ev - 2 * lam_min).max()), rel=1e-2)


@pytest.mark.parametrize("seed", range(6))
def test_dense_numpy_test_equals_scipy_reference(seed):
    """The numpy-only reduced-Hessian eigenvalue (the sequential chain block's) against the
    scipy reference on random indefinite problems with dependent rows and a zero tangent space."""
    rng = np.random.default_rng(seed)
    n, m = 12, [0, 3, 5, 11, 12, 4][seed]
    A = rng.normal(size=(n, n))
    H = A + A.T + (3.0 if seed % 2 else -1.0) * np.eye(n)
    J = rng.normal(size=(m, n))
    if m >= 4:
        J[-1] = J[0] + 2 * J[1]  # a dependent row
    ref = reduced_hessian_min_eig(H, J, [], [])
    assert dense_reduced_min_eig(H, J) == pytest.approx(ref, rel=1e-9, abs=1e-12)
