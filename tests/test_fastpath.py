"""Fast paths of the forward statics agree with the one NLP they replace.

The sequential model is solved as the tube alone plus the chain's minimum on that tube
(`statics.ForwardModel.sequential_report`); the one sequential NLP (tube kinematics, the
tube's stationarity rows, the chain) is solved here from the same start, as the package did
before, and the two equilibria must agree to the solver's tolerance, on cases of the paper's
24 experiments (problems/experiments_24.toml) and on perturbed neighbours, cold and warm.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_casadi.batch import load_batch
from hybrid_casadi.nlp import HybridStructure, structure_for
from hybrid_casadi.problem import build_problem
from hybrid_casadi.statics import chain_guess, get_model, solve_forward

ROOT = Path(__file__).resolve().parents[1]
CASES = load_batch(ROOT / "problems" / "experiments_24.toml").cases


def one_nlp(problem, fm, p):
    """The sequential model's one NLP from the pre-solved closed-form start (the old path)."""
    tube_fm = get_model(HybridStructure(fm.structure.tube, "tube"), *fm.key[1:])
    tv = tube_fm.var.unpack(tube_fm.last.x)
    values = dict(tv)
    values.update(chain_guess(problem, fm, fm.var.pack(tv), p))
    values["tube_lam"] = tube_fm.last.lam_g
    x0, lam = fm.presolve_chain(fm.var.pack(values), p, tube_fm.last.lam_g)
    return fm.nlp.solve(x0, p, lam_g0=lam)


@pytest.mark.parametrize("index", [0, 5, 9, 14, 20, 23])
def test_sequential_split_equals_one_nlp(index):
    problem = build_problem(CASES[index].doc)
    fm, rep, p, _ = solve_forward(problem, "sequential", refine=False)
    ref = one_nlp(problem, fm, p)
    assert rep.success and ref.success
    a, b = fm.evaluate(rep.x, p), fm.evaluate(ref.x, p)
    err = max(np.abs(a["balls"] - b["balls"]).max(), np.abs(a["node_p"] - b["node_p"]).max())
    print(f"\ncase {index}: split vs one NLP {err:.1e} m; energies {rep.f:.12f} {ref.f:.12f}")
    assert err < 1e-8  # m: both solved to tolerance 1e-10 (scaled); measured <= 2.5e-9
    assert rep.f == pytest.approx(ref.f, rel=1e-9, abs=1e-12)
    assert rep.max_violation < 1e-8
    fm.judge(ref, p)
    assert rep.stable is ref.stable is True


def test_sequential_warm_neighbours_equal_cold():
    """Perturbed neighbours of one case, warm in order, against cold solves of each."""
    doc = CASES[9].doc
    base = build_problem(doc)
    tau = base.tube.tendons[0].tension
    warm_tips, cold_tips = [], []
    solve_forward(base, "sequential", refine=False)
    for k, d in enumerate((0.01, -0.02, 0.05, 0.1)):
        doc_k = {**doc, "tube": {**doc["tube"], "tendons": [dict(doc["tube"]["tendons"][0], tension=tau + d)]}}
        pk = build_problem(doc_k)
        fm, rep, p, _ = solve_forward(pk, "sequential", warm=True, refine=False)
        assert rep.success and rep.stable
        if k:
            assert rep.presolve_iterations < 25  # the chain started warm
        warm_tips.append(fm.evaluate(rep.x, p)["balls"][:, -1])
        fm.last = None
        fm2, rep2, p2, _ = solve_forward(pk, "sequential", refine=False)
        cold_tips.append(fm2.evaluate(rep2.x, p2)["balls"][:, -1])
    assert np.abs(np.array(warm_tips) - np.array(cold_tips)).max() < 1e-8


def _neighbour(doc, d_tension, d_magnet):
    """The case with its first tendon's tension and the magnet's x position moved a little."""
    tendons = [dict(t) for t in doc["tube"]["tendons"]]
    tendons[0]["tension"] = tendons[0]["tension"] + d_tension
    out = {**doc, "tube": {**doc["tube"], "tendons": tendons}}
    if "magnet" in doc:
        pos = list(doc["magnet"]["position"])
        pos[0] += d_magnet
        out["magnet"] = {**doc["magnet"], "position": pos}
    return out


def _ipopt_twins(problem, model, tol=1e-12):
    """The models a tight IPOPT-only reference needs: for each NLP of ``model`` on
    ``problem``'s grid (the tube alone, the chain's NLP, the one NLP), its twin at tolerance
    ``tol`` with the Newton fast path off. Returns (default models, twins) by role."""
    structure, _ = structure_for(problem, model)
    opts = problem.solver
    roles = {"tube": HybridStructure(structure.tube, "tube"), "model": structure}
    base = {k: get_model(st, opts.tolerance, opts.max_iterations) for k, st in roles.items()}
    twin = {k: get_model(st, tol, opts.max_iterations) for k, st in roles.items()}
    for fm in twin.values():
        fm.nlp.fast = False
        if model == "sequential" and fm.structure.model == "sequential":
            fm.chain_nlp().fast = False
    return base, twin


@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_newton_fast_path_equals_ipopt_on_the_24_cases_and_neighbours(model):
    """The warm solves' Newton fast path (hybrid_casadi/newton.py: the KKT conditions with the
    start's active set; sequential: the tube alone (sparse) and the chain's NLP (dense);
    coupled: the whole NLP (sparse)) against IPOPT alone from the same warm start at a 100
    times tighter tolerance, on the 24 cases' neighbours (tension + 0.05 N and the magnet
    0.5 mm along x; then + 0.15 N, -1 mm): every ball and the tube to 1e-10 m, and most warm
    solves taken by the fast path (a test that cannot pass by always falling back). (The
    reference starts where the fast path did: a cold start may find another stable
    equilibrium, e.g. case 7 coupled at +0.15 N, 40 mm away with a lower energy.)"""
    used, worst = 0, 0.0
    for case in CASES:
        solve_forward(build_problem(case.doc), model, refine=False)  # the warm start
        for dt, dm in ((0.05, 5e-4), (0.15, -1e-3)):
            pk = build_problem(_neighbour(case.doc, dt, dm))
            base, twin = _ipopt_twins(pk, model)
            for k in base:  # the twins start from the same solutions
                twin[k].last = base[k].last
            fm, rep, p, _ = solve_forward(pk, model, warm=True, refine=False)
            tight = replace(pk, solver=replace(pk.solver, tolerance=1e-12))
            fm2, ref, p2, _ = solve_forward(tight, model, warm=True, refine=False)
            assert ref.status != "Newton_Converged" and ref.success and rep.success
            a, b = fm.evaluate(rep.x, p), fm2.evaluate(ref.x, p2)
            err = max(np.abs(a["balls"] - b["balls"]).max(), np.abs(a["node_p"] - b["node_p"]).max())
            if rep.status == "Newton_Converged":
                used += 1
                worst = max(worst, err)
            # the fast path to 1e-10 m; a warm IPOPT fallback to its own accuracy at tolerance
            # 1e-10 (up to 1.3e-10 m measured on a weakly held chain)
            limit = 1e-10 if rep.status == "Newton_Converged" else 1e-9
            assert err < limit, (case.index, dt, err, rep.status)
            assert rep.stable is ref.stable
    print(f"\n{model}: Newton fast path taken in {used} of {2 * len(CASES)} warm solves; "
          f"worst fast-path difference {worst:.1e} m")
    assert used >= len(CASES)
