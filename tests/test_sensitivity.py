"""Sensitivities (hybrid_casadi/sensitivity.py): every Jacobian column against central finite
differences of forward solves, both models, with and without an active contact.

The reference solves use a separate IPOPT instance of the same NLP with IPOPT's "acceptable"
termination switched off and a tolerance of 1e-12 (the production solver may stop at its
acceptable level, 1e-8, which is noise at these step sizes); each is warm-started from the
base solution so that it stays on the same equilibrium branch.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import hybrid_casadi as hc
from hybrid_casadi import sensitivity as S
from hybrid_casadi.solve import CompiledNLP, ipopt_options
from hybrid_casadi.statics import solve_forward
from hybrid_casadi.validation import ProblemError

PAPER = "problems/paper.toml"
BENT = {"tube.tendons.0.tension": 3.924}
# a weakly magnetised chain hanging from the straight tube onto its rounded end: the first
# extended ball's tube-end contact is active with a nonzero multiplier (a stable equilibrium)
CONTACT = {"chain.remanence": 0.02, "magnet.remanence": 0.3}
ALL = ("tension,tube.base_rotation,insertion,magnet.position,magnet.direction,tube.youngs_modulus,"
       "tube.shear_modulus,tube.precurvature,tube.tendons.0.angle,tube.tendons.0.offset,"
       "chain.remanence,magnet.remanence")


class Reference:
    """Tight forward solves of one problem's NLP (warm from the base solution)."""

    def __init__(self, problem, model):
        fm, rep, p, nodes_s = solve_forward(problem, model)
        assert rep.success
        self.problem, self.fm, self.nodes_s = problem, fm, nodes_s
        s = fm.nlp.solver
        opts = ipopt_options(1e-12, 200, extra={"ipopt.acceptable_iter": 0, "grad_f": s.get_function("nlp_grad_f"),
                                                "jac_g": s.get_function("nlp_jac_g"),
                                                "hess_lag": s.get_function("nlp_hess_l"),
                                                "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-9,
                                                "ipopt.warm_start_bound_push": 1e-12,
                                                "ipopt.warm_start_mult_bound_push": 1e-12,
                                                "ipopt.warm_start_slack_bound_push": 1e-12})
        self.nlp = CompiledNLP(fm.x_sym, fm.p_sym, fm.f_sym, fm.g_sym, fm.nlp.lbg, fm.nlp.ubg, opts, None)
        self.base = self.solve_p(p, rep.x, rep.lam_g)
        self.p = p

    def solve_p(self, p, x0, lam0):
        rep = self.nlp.solver(x0=x0, p=p, lbg=self.nlp.lbg, ubg=self.nlp.ubg, lam_g0=lam0)
        # "search direction too small": converged to round-off (IPOPT's own wording)
        assert self.nlp.solver.stats()["return_status"] in ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small")
        g = np.asarray(rep["g"]).ravel()
        assert np.max(np.maximum(self.nlp.lbg - g, 0) + np.maximum(g - self.nlp.ubg, 0)) < 1e-11
        return np.asarray(rep["x"]).ravel(), np.asarray(rep["lam_g"]).ravel()

    def outputs(self, x, p):
        return np.asarray(S._functions(self.fm).out(x, p)[0]).ravel()

    def fd_column(self, name, rel=1e-4):
        v = S.value_of(self.problem, name)
        scale = max(abs(v), 1.0 if name.endswith("tension") else 1e-2)
        h = rel * scale
        ys = []
        for sign in (1, -1):
            pr = S.with_parameters(self.problem, {name: v + sign * h})
            p = self.fm.parameters(pr, self.nodes_s)
            x, _ = self.solve_p(p, *self.base)
            ys.append(self.outputs(x, p))
        return (ys[0] - ys[1]) / (2 * h), scale


def check_columns(ref: Reference, names: str, tol=1e-5):
    """Relative error of each column; a column that is zero by symmetry (|J s| < 1e-9 m) must
    match to the FD's own noise (1e-9 m per parameter scale s)."""
    names = S.expand_names(ref.problem, names)
    sens = S.sensitivity_at(ref.problem, ref.fm, ref.base[0], ref.p, ref.base[1], names)
    worst = []
    for j, name in enumerate(names):
        fd, scale = ref.fd_column(name)
        J = sens.matrix[:, j]
        err = np.linalg.norm(fd - J)
        ok = err <= tol * np.linalg.norm(J) or err * scale < 1e-9
        worst.append((name, float(err / max(np.linalg.norm(J), 1e-300)), bool(ok)))
    print("\n" + "\n".join(f"  {n:26s} rel err {e:.1e}" for n, e, _ in worst))
    assert all(ok for *_, ok in worst), [w for w in worst if not w[2]]
    return sens


def test_parameter_derivative_matches_differences_of_the_packing():
    """dp/dw of every name against central differences of ForwardModel.parameters."""
    prob = hc.load_problem(PAPER, {"tube.base_rotation": 0.3, "tube.tendons.0.tension": 2.0,
                                   "magnet.direction": [0.3, 1.0, 0.2]})
    fm, rep, p, nodes_s = solve_forward(prob, "sequential")
    names = S.expand_names(prob, ALL)
    D = S.parameter_derivative(prob, fm, names)
    for j, name in enumerate(names):
        v = S.value_of(prob, name)
        h = 1e-6 * max(abs(v), 1.0)
        fd = (fm.parameters(S.with_parameters(prob, {name: v + h}), nodes_s)
              - fm.parameters(S.with_parameters(prob, {name: v - h}), nodes_s)) / (2 * h)
        assert np.allclose(fd, D[:, j], rtol=1e-6, atol=1e-6 * np.abs(D[:, j]).max() + 1e-12), name


@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_input_columns_match_finite_differences(model):
    ref = Reference(hc.load_problem(PAPER, BENT), model)
    sens = check_columns(ref, "tension,tube.base_rotation,magnet.position[1],magnet.direction[2],"
                              "tube.youngs_modulus,tube.tendons.0.angle")
    assert sens.active == [] and sens.weakly_active == []


def test_contact_columns_match_finite_differences():
    ref = Reference(hc.load_problem(PAPER, CONTACT), "coupled")
    sens = check_columns(ref, "tension,insertion,magnet.position[2],chain.remanence")
    assert sens.active == [("tube_end", 6, 20)]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["sequential", "coupled"])
@pytest.mark.parametrize("case", ["bent", "contact"])
def test_every_column_matches_finite_differences(model, case):
    ref = Reference(hc.load_problem(PAPER, BENT if case == "bent" else CONTACT), model)
    sens = check_columns(ref, ALL)
    assert (sens.active != []) == (case == "contact")


@pytest.mark.parametrize("case", ["bent", "contact"])
def test_sequential_two_step_equals_the_one_nlp_kkt(case):
    """The sequential Jacobian from the tube alone then the chain equals the one-NLP KKT
    solve (the former path, kept as the reference) to 1e-8 relative, every variable of dx
    (tube, its multipliers, chain) and every output column; same active set."""
    prob = hc.load_problem(PAPER, BENT if case == "bent" else CONTACT)
    fm, rep, p, _ = solve_forward(prob, "sequential")
    names = S.expand_names(prob, ALL)
    new = S.sensitivity_at(prob, fm, rep.x, p, rep.lam_g, names)
    ref = S.sensitivity_at(prob, fm, rep.x, p, rep.lam_g, names, one_nlp=True)
    assert new.active == ref.active and new.weakly_active == ref.weakly_active
    assert (new.active != []) == (case == "contact")
    assert np.allclose(new.values, ref.values, rtol=0, atol=1e-15)
    for a, b in ((new.matrix, ref.matrix), (new.dx, ref.dx)):
        scale = np.maximum(np.linalg.norm(b, axis=0), 1e-300)
        assert np.all(np.linalg.norm(a - b, axis=0) <= 1e-8 * scale + 1e-14 * np.abs(b).max())


def test_tube_alone_jacobian():
    """No chain: the outputs are the tube tip and its tangent; E scales the bending."""
    prob = hc.load_problem(PAPER, {"chain.total_balls": 0, "tube.tendons.0.tension": 2.0})
    ref = Reference(prob, "sequential")
    sens = check_columns(ref, "tension,tube.youngs_modulus,tube.precurvature[1]")
    assert sens.outputs[:3] == ["tip[0] [m]", "tip[1] [m]", "tip[2] [m]"] and len(sens.outputs) == 6
    # small deflections: the lateral tip deflection (tendon and gravity) is ~ 1 / E, so
    # E dy/dE = -y (to the deflection's own nonlinearity)
    J = sens.matrix
    print(J[:2, 1] * prob.tube.youngs_modulus, sens.values[:2])
    assert np.allclose(J[:2, 1] * prob.tube.youngs_modulus, -sens.values[:2], rtol=0.05)


def test_names_and_errors():
    prob = hc.load_problem(PAPER)
    assert S.expand_names(prob, "magnet.position,insertion") == [
        "magnet.position[0]", "magnet.position[1]", "magnet.position[2]", "insertion"]
    assert S.default_names(prob)[:3] == ["tube.tendons.0.tension", "tube.base_rotation", "insertion"]
    for bad, words in [("tube.nonsense", "unknown parameter"), ("tube.tendons.3.tension", "1 tendon"),
                       ("magnet.position[5]", "not a vector"), ("insertion,insertion", "more than once")]:
        with pytest.raises(ProblemError, match=words):
            S.expand_names(prob, bad)
    with pytest.raises(ProblemError, match="mechanics model"):
        S.jacobian_object(prob, "closed-form")


def test_cli_jacobian_json(cli):
    res = cli("jacobian", PAPER, "--set", "tube.tendons.0.tension=3.924", "--wrt",
              "tension,magnet.position[1]", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["wrt"] == ["tube.tendons.0.tension [N]", "magnet.position[1] [m]"]
    assert len(out["outputs"]) == 9 and np.asarray(out["matrix"]).shape == (9, 2)
    assert out["forward"]["status"] == "solved"
    bad = cli("jacobian", PAPER, "--wrt", "tube.colour")
    assert bad.returncode == 2 and "unknown parameter" in bad.stderr and "Traceback" not in bad.stderr
