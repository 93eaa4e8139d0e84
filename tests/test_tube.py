"""The collocated Cosserat tube (`hybrid_casadi.tube`) against references it did not produce.

* closed forms: the constant-curvature arc of one tendon (with extension), the arc of a
  pure tip moment, the straight compressed tube of two opposite tendons;
* the Euler elastica (elliptic-integral closed form, cross-checked by ODE shooting);
* `hybrid_casadi.reference.shooting.shoot`, an independent shooting solver of the same Rucker-Webster
  equations (general 3D robot, gravity, point loads, precurvature, base rotation), and
  the order of convergence under node refinement;
* bad input (a tension that collapses the tube), in process and through the CLI.

Measured errors are printed (`pytest -s`).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers import PAPER, run_cli
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation
from scipy.special import ellipeinc, ellipkinc

from hybrid_casadi import load_problem
from hybrid_casadi.params import SolverOptions
from hybrid_casadi.reference.shooting import shoot
from hybrid_casadi.rotations import quat_to_rot_np
from hybrid_casadi.statics import forward_result, solve_forward

TUBE = ["chain.total_balls=0"]
NO_GRAVITY = ["environment.gravity=[0,0,0]"]


def tube_problem(*overrides):
    return load_problem(PAPER, [*TUBE, *overrides])


def solve_tube(problem, warm=False):
    """(tip position, tip rotation, node positions (n+1, 3), node s, report) of the tube NLP."""
    fm, rep, p, nodes_s = solve_forward(problem, "tube", warm=warm)
    assert rep.success, rep.status
    out = fm.evaluate(rep.x, p)
    node_p, node_q = out["node_p"], out["node_q"]
    return node_p[:, -1], quat_to_rot_np(node_q[:, -1]), node_p.T, nodes_s, rep


def arc_tip(L, u, v3, base=None):
    """Tip (position, rotation) of a uniform-strain rod: body strains u (per reference length),
    v = v3 e3 (no shear)."""
    base = np.eye(3) if base is None else base
    k = np.linalg.norm(u)
    R = Rotation.from_rotvec(u * L).as_matrix()
    if k == 0:
        return base @ np.array([0.0, 0.0, v3 * L]), base
    axis = u / k
    # p(L) = int_0^L exp([u]x s) v3 e3 ds
    e3 = np.array([0.0, 0.0, 1.0])
    par = axis * (axis @ e3)
    perp = e3 - par
    th = k * L
    p = v3 * (par * L + (np.sin(th) * perp + (1 - np.cos(th)) * np.cross(axis, perp)) / k)
    return base @ p, base @ R


# --------------------------------------------------------------------------- closed forms
def test_single_tendon_arc():
    """One tendon, no gravity: a circular arc of curvature tau r / (EI (1 - tau/EA)) per unit
    deformed length (u = tau r/EI per reference length, stretch 1 - tau/EA)."""
    tau = 3.924
    prob = tube_problem(f"tube.tendons.0.tension={tau}", *NO_GRAVITY, "solver.nodes=20")
    res = forward_result(prob, model="tube")
    assert res["status"] == "solved"
    K = prob.tube.stiffness_diagonal
    L = prob.tube.length
    t = prob.tube.tendons[0]
    u = tau * np.cross([0.0, 0.0, 1.0], t.body_offset) / K[3]
    v3 = 1.0 - tau / K[2]
    kappa_deformed = np.linalg.norm(u) / v3
    assert kappa_deformed == pytest.approx(tau * t.offset / (K[3] * (1 - tau / K[2])), rel=1e-14)
    p_ex, R_ex = arc_tip(L, u, v3)
    tip = np.array(res["tube_tip"])
    err = np.linalg.norm(tip - p_ex) / np.linalg.norm(p_ex)
    rot_err = np.abs(np.array(res["tube_tip_rotation"]) - R_ex).max()
    print(f"\narc (nodes={prob.solver.nodes}): tip rel error {err:.2e}, rotation {rot_err:.2e},"
          f" orthonormality {res['solver']['orthonormality_error']:.1e},"
          f" |q| - 1 {res['solver']['quaternion_norm_error']:.1e}")
    assert err < 1e-9
    assert rot_err < 1e-9
    assert res["solver"]["orthonormality_error"] < 1e-9
    # (the reported orthonormality is of R(q / |q|); the unnormalised |q| is the real test)
    assert res["solver"]["quaternion_norm_error"] < 1e-9
    # the reference solver reproduces the closed form too
    ref = shoot(prob)
    assert np.linalg.norm(ref["tip"] - p_ex) / np.linalg.norm(p_ex) < 1e-11


def test_tip_moment_arc():
    """A pure dead tip moment about body (= world) y bends a straight rod into an arc of
    curvature M/EI (planar: the dead moment stays the body moment)."""
    prob0 = tube_problem("tube.tendons=[]", *NO_GRAVITY, "solver.nodes=20")
    EI, L = prob0.tube.bending_stiffness, prob0.tube.length
    M = 1.2 * EI / L  # 1.2 rad of tip rotation
    prob = tube_problem("tube.tendons=[]", *NO_GRAVITY, "solver.nodes=20",
                        f"loads=[{{s={L!r}, force=[0,0,0], moment=[0,{M!r},0]}}]")
    tip, R, _, _, _ = solve_tube(prob)
    p_ex, R_ex = arc_tip(L, np.array([0.0, M / EI, 0.0]), 1.0)
    err = np.linalg.norm(tip - p_ex)
    print(f"\ntip moment arc (nodes=20): tip error {err:.2e} m,"
          f" rotation {np.abs(R - R_ex).max():.2e}")
    assert err < 1e-8
    assert np.abs(R - R_ex).max() < 1e-8


def test_opposite_tendons_stay_straight():
    """Two opposite tendons with equal tension, no gravity: straight, only compressed."""
    tau = 2.5
    prob = tube_problem("tube.tendons=[{offset=0.003, angle=0.3, tension=2.5},"
                        " {offset=0.003, angle=3.441592653589793, tension=2.5}]",
                        *NO_GRAVITY, "solver.nodes=10")
    tip, R, _, _, _ = solve_tube(prob)
    L, EA = prob.tube.length, prob.tube.stiffness_diagonal[2]
    expected = np.array([0.0, 0.0, L * (1 - 2 * tau / EA)])
    print(f"\nopposite tendons: tip error {np.abs(tip - expected).max():.1e} m,"
          f" compression {L - tip[2]:.3e} m")
    assert np.abs(tip - expected).max() < 1e-12
    assert np.abs(R - np.eye(3)).max() < 1e-10


# --------------------------------------------------------------------------- elastica
def elastica(P_hat):
    """Inextensible cantilever, dead tip load perpendicular to the axis, L = EI = 1, in
    closed form (Bisshopp & Drucker 1945). With phi0 the tip angle, k^2 = (1 + sin phi0)/2
    and sin phi1 = 1/(sqrt(2) k): sqrt(P) = K(k) - F(k, phi1); the tip deflection is
    1 - 2 (E(k) - E(k, phi1))/sqrt(P); the first integral theta'^2 = 2 P (sin phi0 - sin theta)
    gives the axial reach sqrt(2 sin phi0 / P). Returns (deflection, shortening) / L."""
    def parts(phi0):
        m = (1 + math.sin(phi0)) / 2
        return m, math.asin(1 / math.sqrt(2 * m))

    def eq(phi0):
        m, phi1 = parts(phi0)
        return ellipkinc(math.pi / 2, m) - ellipkinc(phi1, m) - math.sqrt(P_hat)

    phi0 = brentq(eq, 1e-9, math.pi / 2 - 1e-12, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    m, phi1 = parts(phi0)
    deflection = 1 - 2 * (ellipeinc(math.pi / 2, m) - ellipeinc(phi1, m)) / math.sqrt(P_hat)
    return deflection, 1 - math.sqrt(2 * math.sin(phi0) / P_hat)


def elastica_ode(P_hat):
    """The same by shooting on theta'' = -P cos(theta), theta(0) = 0, theta'(1) = 0."""
    def f(s, y):
        return [y[1], -P_hat * math.cos(y[0]), math.sin(y[0]), math.cos(y[0])]

    def end(c):
        return solve_ivp(f, (0, 1), [0, c, 0, 0], method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]

    c = brentq(lambda c: end(c)[1], 1e-9, P_hat, xtol=1e-15)
    y = end(c)
    return y[2], 1 - y[3]


@pytest.mark.parametrize("P_hat", [1.0, 10.0])
def test_elastica_references_agree(P_hat):
    assert elastica(P_hat) == pytest.approx(elastica_ode(P_hat), rel=1e-10)


def test_elastica_table_values():
    """Bisshopp & Drucker's table at P L^2/EI = 1: deflection 0.3017, reach 0.9436."""
    d, s = elastica(1.0)
    assert d == pytest.approx(0.30172, abs=2e-5)
    assert 1 - s == pytest.approx(0.94356, abs=2e-5)


def test_euler_elastica():
    """Slender solid steel rod (L = 1 m, OD 5 mm), dead tip load perpendicular to the
    undeformed axis, P L^2/EI = 1, 2, 5, 10: tip deflection and shortening to 4 significant
    digits (shear/extension are O(P/GA) ~ 1e-5 here)."""
    rod = ["tube.length=1.0", "tube.outer_diameter=0.005", "tube.inner_diameter=0.0",
           "tube.youngs_modulus=200e9", "tube.shear_modulus=80e9", "tube.density=0.0",
           "tube.tendons=[]", *NO_GRAVITY, "solver.nodes=20"]
    EI = tube_problem(*rod).tube.bending_stiffness
    rows = []
    for P_hat in (1.0, 2.0, 5.0, 10.0):
        P = P_hat * EI
        prob = tube_problem(*rod, f"loads=[{{s=1.0, force=[{P!r},0,0], moment=[0,0,0]}}]")
        tip, _, _, _, _ = solve_tube(prob, warm=P_hat > 1.0)  # continuation in the load
        x_ex, short_ex = elastica(P_hat)
        ex, es = abs(tip[0] - x_ex) / x_ex, abs((1 - tip[2]) - short_ex) / short_ex
        rows.append((P_hat, tip[0], x_ex, ex, 1 - tip[2], short_ex, es))
    # the residual differences are the model's shear and extension, not discretisation:
    # the shearable, extensible reference agrees far better
    ref = shoot(prob)
    model_err = np.abs(tip - ref["tip"]).max()
    print("\nPL^2/EI  deflection (NLP, elastica, rel err)   shortening (NLP, elastica, rel err)")
    for r in rows:
        print(f"{r[0]:6.1f}  {r[1]:.6f} {r[2]:.6f} {r[3]:.1e}    {r[4]:.6f} {r[5]:.6f} {r[6]:.1e}")
    print(f"P L^2/EI = 10: NLP vs shearable/extensible shooting {model_err:.1e} m; shooting vs"
          f" elastica {abs(ref['tip'][0] - rows[-1][2]) / rows[-1][2]:.1e} (rel, deflection)")
    for r in rows:
        assert r[3] < 5e-5 and r[6] < 5e-5
    assert model_err < 2e-6  # 20-node discretisation (order 4) at the strongest load


# --------------------------------------------------------------------------- shooting
ROBOT = [
    "tube.tendons=[{offset=0.003, angle=-0.4677, tension=2.0},"
    " {offset=0.003, angle=1.7, tension=1.2}, {offset=0.0025, angle=3.6, tension=0.7}]",
    "loads=[{s=0.0508, force=[0.02,-0.03,0.01], moment=[0,0,0]},"
    " {s=0.1016, force=[0,0.05,0], moment=[0,0,0]}]",
    "tube.precurvature=[1.5,-0.8,0.3]",
    "tube.base_rotation=0.6",
]  # gravity on (paper default, -9.81 x)


@pytest.fixture(scope="module")
def robot_reference():
    """The shooting solution, output at the default grid (loads on nodes, uniform between)."""
    prob = tube_problem(*ROBOT)
    L = prob.tube.length
    half = prob.solver.nodes // 2 + 1
    grid = np.concatenate([np.linspace(0, L / 2, half), np.linspace(L / 2, L, half)[1:]])
    ref = shoot(prob, s_eval=grid)
    assert ref["residual"] < 1e-12
    return ref


def test_reference_shooting_force_unknowns_agree():
    """Shooting on (N(0), M(0)) gives the same tip as shooting on M(0) alone."""
    prob = tube_problem("tube.tendons.0.tension=3.924", *NO_GRAVITY,
                        "loads=[{s=0.1016, force=[0,0.05,0], moment=[0,0,0]}]")
    a, b = shoot(prob), shoot(prob, shoot_force=True)
    assert np.abs(a["tip"] - b["tip"]).max() < 1e-14


def test_shooting_comparison(robot_reference):
    """3 tendons, gravity, a lateral tip force and a mid-length point load, precurvature,
    phi != 0: the NLP at the default node count matches the shooting reference to 1e-7 m
    (tip) — and the whole centreline and the tip frame."""
    prob = tube_problem(*ROBOT)
    assert prob.solver.nodes == SolverOptions().nodes
    tip, R, node_p, nodes_s, _ = solve_tube(prob)
    assert np.abs(nodes_s - robot_reference["s"]).max() < 1e-15
    err = np.linalg.norm(tip - robot_reference["tip"])
    line = np.abs(node_p - robot_reference["p"]).max()
    rot = np.abs(R - robot_reference["tip_R"]).max()
    print(f"\nshooting vs NLP ({prob.solver.nodes} nodes): tip {err:.2e} m, "
          f"centreline {line:.2e} m, frame {rot:.1e}")
    assert err < 1e-7
    assert line < 1e-7
    assert rot < 1e-6


def _errors(ref, nodes):
    out = []
    for n in nodes:
        tip, *_ = solve_tube(tube_problem(*ROBOT, f"solver.nodes={n}"))
        out.append(float(np.linalg.norm(tip - ref["tip"])))
    return out


def _orders(nodes, errs):
    return [math.log(errs[i] / errs[i + 1]) / math.log(nodes[i + 1] / nodes[i])
            for i in range(len(nodes) - 1)]


def _print_orders(nodes, errs, orders):
    pairs = ", ".join(f"{n}: {e:.2e}" for n, e in zip(nodes, errs, strict=True))
    print("\nnodes/tip error:", pairs, "| orders:", ", ".join(f"{o:.2f}" for o in orders))


def test_convergence_order(robot_reference):
    """Gauss-Legendre (2 stages) is order 4: nodes 10, 20, 40 against the shooting reference."""
    nodes = [10, 20, 40]
    errs = _errors(robot_reference, nodes)
    orders = _orders(nodes, errs)
    _print_orders(nodes, errs, orders)
    assert min(orders) >= 3.5


@pytest.mark.slow
def test_convergence_order_to_80(robot_reference):
    nodes = [10, 20, 40, 80]
    errs = _errors(robot_reference, nodes)
    orders = _orders(nodes, errs)
    _print_orders(nodes, errs, orders)
    assert min(orders) >= 3.5


# --------------------------------------------------------------------------- reference self-checks
def test_reference_wire_compresses_only_up_to_its_end():
    """A zero-offset wire of tension T ending at s_w on a straight, unloaded rod compresses
    [0, s_w] by T/EA and leaves the rest unstrained; negative T stretches."""
    prob = tube_problem("tube.tendons=[]", *NO_GRAVITY)
    L, EA = prob.tube.length, prob.tube.stiffness_diagonal[2]
    for T in (5.0, -3.0):
        ref = shoot(prob, wire=(0.6 * L, T))
        assert ref["tip"] == pytest.approx([0.0, 0.0, L - 0.6 * L * T / EA], abs=1e-15)


def test_reference_tip_moment_is_dead():
    """A dead world moment about the base axis's normal with the base rotated by phi."""
    prob = tube_problem("tube.tendons=[]", *NO_GRAVITY, "tube.base_rotation=0.7")
    EI, L = prob.tube.bending_stiffness, prob.tube.length
    Rz = Rotation.from_rotvec([0, 0, 0.7]).as_matrix()
    M = 0.8 * EI / L
    ref = shoot(prob, tip_moment=Rz @ [0.0, M, 0.0])
    p_ex, R_ex = arc_tip(L, np.array([0.0, M / EI, 0.0]), 1.0, base=Rz)
    assert np.abs(ref["tip"] - p_ex).max() < 1e-13
    assert np.abs(ref["tip_R"] - R_ex).max() < 1e-12


# --------------------------------------------------------------------------- bad input
COLLAPSE = ["tube.tendons.0.tension=1e4", "solver.nodes=5"]


def test_collapsing_tension_fails_with_reason():
    res = forward_result(tube_problem(*COLLAPSE), model="tube")
    assert res["status"] == "failed"
    assert res.get("reason")


def _cli(*sets):
    args = ["forward", PAPER, "--json"]
    for s in sets:
        args += ["--set", s]
    return run_cli(*args)


def test_cli_collapsing_tension_exits_1():
    proc = _cli(*TUBE, *COLLAPSE)
    assert proc.returncode == 1, proc.stderr
    assert json.loads(proc.stdout)["status"] == "failed"


@pytest.mark.slow
def test_cli_collapsing_tension_default_nodes_exits_1():
    proc = _cli(*TUBE, "tube.tendons.0.tension=1e4")
    assert proc.returncode == 1, proc.stderr
    assert json.loads(proc.stdout)["status"] == "failed"
