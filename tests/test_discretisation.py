"""The discretisation error estimate (`hybrid_casadi.accuracy`, docs/accuracy.md) against the
true tip error, and the automatic grid refinement of `statics.solve_forward`.

True error: the tip of the same problem solved on 160 intervals (or by the independent
shooting solver `hybrid_casadi.reference.shooting.shoot`) minus the tip on the grid tested; at 160
intervals the order-4 method is 4^4-8^4 times more accurate than on 10-40, far below the
factor-10 band checked. Cases: the paper's tube alone (gravity on), precurvature 0 to
1000 1/m, tendon tensions up to 3x the paper's 13.734 N, point forces and a dead moment,
and the sequential and coupled hybrid models. Measured numbers are printed
(`pytest -s`); docs/accuracy.md tabulates them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_casadi import cli, load_problem, statics
from hybrid_casadi.accuracy import tip_error_estimate
from hybrid_casadi.reference.shooting import shoot  # noqa: E402
from hybrid_casadi.statics import discretisation_error, forward_result, solve_forward
from hybrid_casadi.validation import ProblemError

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "problems" / "paper.toml")
TUBE = ["chain.total_balls=0"]
REF_NODES = 160
ISSUE = ["tube.precurvature=[1000,0,0]"]  # issue 15: 16 turns
TIP_LOAD = "loads=[{s=0.1016, force=[0,0.3,0], moment=[0,0,0]}]"
MID_LOAD = "loads=[{s=0.05, force=[0.5,0.3,0], moment=[0,0,0]}]"

# (name, overrides, intervals tested)
CASES = [
    ("precurvature 1000 1/m", ISSUE, 20),
    ("precurvature 1000 1/m", ISSUE, 40),
    ("precurvature 300 1/m", ["tube.precurvature=[300,0,0]"], 20),
    ("precurvature (0,100,20) 1/m", ["tube.precurvature=[0,100,20]"], 20),
    ("tension 3.924 N", ["tube.tendons.0.tension=3.924"], 20),
    ("tension 13.734 N", ["tube.tendons.0.tension=13.734"], 20),
    ("tension 41.2 N (3x)", ["tube.tendons.0.tension=41.202"], 20),
    ("tension 41.2 N (3x)", ["tube.tendons.0.tension=41.202"], 10),
    ("tension 3.924 N + tip force 0.3 N", ["tube.tendons.0.tension=3.924", TIP_LOAD], 20),
    ("mid-length force 0.58 N", [MID_LOAD], 20),
    ("precurvature 30 1/m + 13.734 N", ["tube.precurvature=[30,0,0]", "tube.tendons.0.tension=13.734"], 20),
    ("precurvature 100 1/m + 41.2 N + tip force",
     ["tube.precurvature=[0,100,0]", "tube.tendons.0.tension=41.202", TIP_LOAD], 20),
    ("tip moment 0.02 N m + 13.734 N",
     ["tube.tendons.0.tension=13.734", "loads=[{s=0.1016, force=[0,0,0], moment=[0,0.02,0]}]"], 20),
]


def tube_problem(*overrides, nodes=None):
    extra = [f"solver.nodes={nodes}"] if nodes else []
    return load_problem(PAPER, [*TUBE, *overrides, *extra])


def solve_fixed(problem, model="tube"):
    """(tube tip, discretisation estimate, report, nodes_s) on the problem's own grid."""
    fm, rep, p, nodes_s = solve_forward(problem, model, refine=False)
    assert rep.success, rep.status
    return fm.evaluate(rep.x, p)["node_p"][:, -1], rep.discretisation_error, rep, nodes_s


def within_factor_10(estimate: float, true: float) -> bool:
    return (estimate < 1e-12 and true < 1e-12) or (true / 10 <= estimate <= 10 * true)


@pytest.mark.parametrize(("name", "overrides", "nodes"), CASES, ids=[f"{c[0]}@{c[2]}" for c in CASES])
def test_estimate_brackets_true_tip_error(name, overrides, nodes):
    tip, est, _, _ = solve_fixed(tube_problem(*overrides, nodes=nodes))
    ref, _, _, _ = solve_fixed(tube_problem(*overrides, nodes=REF_NODES))
    true = float(np.linalg.norm(tip - ref))
    print(f"\n{name}, {nodes} intervals: true {true:.2e} m, estimate {est:.2e} m, ratio {est / true:.2f}")
    assert within_factor_10(est, true)


def test_estimate_against_shooting():
    """The same bracket with the independent shooting solver as the truth (3x tension, 10 intervals)."""
    prob = tube_problem("tube.tendons.0.tension=41.202", TIP_LOAD, nodes=10)
    tip, est, _, _ = solve_fixed(prob)
    true = float(np.linalg.norm(tip - shoot(prob)["tip"]))
    print(f"\nvs shooting: true {true:.2e} m, estimate {est:.2e} m")
    assert true > 1e-8  # a real discretisation error, far above the shooting's 1e-12
    assert within_factor_10(est, true)


def test_estimate_of_exact_constant_strain_is_zero_and_of_a_wrong_pose_is_its_size():
    """Hand-made inputs: exact constant-curvature node poses give ~0; moving the tip node
    by a known offset gives that offset (the last defect is carried by nothing distal)."""
    L, n, u = 0.1, 8, np.array([0.0, 30.0, 0.0])
    s = np.linspace(0.0, L, n + 1)
    th = u[1] * s
    # arc in the x-z plane about body y: p = (1 - cos th, 0, sin th)/k, R = rot_y(th)
    P = np.stack([(1 - np.cos(th)) / u[1], 0 * s, np.sin(th) / u[1]])
    Q = np.stack([np.cos(th / 2), 0 * s, np.sin(th / 2), 0 * s])
    W = np.tile(np.concatenate([[0.0, 0.0, 1.0], u * L])[:, None], (1, 2 * n))
    assert tip_error_estimate(P, Q, W, s, L) < 1e-15
    P2 = P.copy()
    P2[:, -1] += [3e-6, -4e-6, 0.0]
    assert tip_error_estimate(P2, Q, W, s, L) == pytest.approx(5e-6, rel=1e-9)


def test_estimate_is_cheap():
    """The estimate runs on every solve: its cost per solve (20 intervals), printed, bounded
    generously (the machine is shared)."""
    fm, rep, p, nodes_s = solve_forward(tube_problem("tube.tendons.0.tension=13.734"), "tube", refine=False)
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        discretisation_error(fm, rep.x, p, nodes_s)
        times.append(time.perf_counter() - t0)
    ms = 1e3 * float(np.median(times))
    print(f"\nestimate cost, 20 intervals: {ms:.2f} ms per solve (median of 50)")
    assert ms < 20.0


# --------------------------------------------------------------------------- refinement
@pytest.mark.slow  # 19 s: 320 intervals; the quick subset (-m "not slow") stays under 3 minutes
def test_issue_case_refines_to_a_correct_tip():
    """Issue 15: 16 turns on 20 intervals were 'solved' 15 mm off. Refinement reaches the
    tolerance and the tip agrees with the shooting reference to it."""
    prob = tube_problem(*ISSUE)
    assert prob.solver.nodes == 20 and prob.solver.discretisation_tolerance == 1e-6
    fm, rep, p, nodes_s = solve_forward(prob, "tube")
    tip = fm.evaluate(rep.x, p)["node_p"][:, -1]
    true = float(np.linalg.norm(tip - shoot(prob)["tip"]))
    print(f"\nissue 15 case: {rep.nodes} intervals, estimate {rep.discretisation_error:.2e} m,"
          f" true {true:.2e} m")
    assert rep.success and rep.nodes == len(nodes_s) - 1 == 320
    assert rep.discretisation_error < 1e-6
    assert true < 1e-6
    # warm re-solve on the refined grid (warm from that grid's own last solution)
    fm2, rep2, p2, _ = solve_forward(prob, "tube", warm=True)
    assert rep2.nodes == 320
    assert np.abs(fm2.evaluate(rep2.x, p2)["node_p"][:, -1] - tip).max() < 1e-10


def test_refinement_keeps_load_breakpoints_on_nodes():
    prob = tube_problem("tube.precurvature=[300,0,0]", MID_LOAD)
    fm, rep, p, nodes_s = solve_forward(prob, "tube")
    assert rep.nodes > 20 and rep.discretisation_error < 1e-6
    assert np.min(np.abs(nodes_s - 0.05)) == 0.0


def test_unreachable_tolerance_is_inaccurate(monkeypatch, capsys):
    """At the refinement bound the estimate still above the tolerance: status inaccurate
    with the estimate and a reason; the CLI exits 1."""
    monkeypatch.setattr(statics, "MAX_REFINED_NODES", 40)
    prob = tube_problem(*ISSUE)
    res = forward_result(prob, "tube")
    s = res["solver"]
    print(f"\ninaccurate: {res.get('reason')}")
    assert res["status"] == "inaccurate"
    assert s["nodes"] == 40 and s["discretisation_error"] > 1e-6
    assert "discretisation error estimate" in res["reason"] and "40 intervals" in res["reason"]
    code = cli.run(["forward", PAPER, "--model", "sequential", "--json",
                    *[a for o in (*TUBE, *ISSUE) for a in ("--set", o)]])
    assert code == cli.EXIT_FAILED
    assert '"status": "inaccurate"' in capsys.readouterr().out


def test_default_problem_needs_no_refinement():
    """The paper's problem at 20 intervals: solved there, estimate far below the tolerance."""
    res = forward_result(tube_problem("tube.tendons.0.tension=13.734"), "tube")
    s = res["solver"]
    assert res["status"] == "solved" and s["nodes"] == 20
    assert s["discretisation_error"] < 1e-8
    assert s["discretisation_tolerance"] == 1e-6


def test_tolerance_key_is_validated():
    assert tube_problem("solver.discretisation_tolerance=1e-8").solver.discretisation_tolerance == 1e-8
    for bad in ("0", "-1e-6", '"small"'):
        with pytest.raises(ProblemError, match="discretisation_tolerance"):
            tube_problem(f"solver.discretisation_tolerance={bad}")


# --------------------------------------------------------------------------- hybrid models
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_estimate_in_the_hybrid_models(model):
    """The chain on the tube (3x tension, 8 extended balls, precurvature 60 1/m): the tube-tip
    estimate against the tube tip on 80 intervals."""
    over = ["tube.tendons.0.tension=41.202", "chain.extended_balls=8", "tube.precurvature=[0,60,0]"]
    prob = load_problem(PAPER, [*over, "solver.nodes=10"])
    tip, est, _, _ = solve_fixed(prob, model)
    ref, _, _, _ = solve_fixed(load_problem(PAPER, [*over, "solver.nodes=80"]), model)
    true = float(np.linalg.norm(tip - ref))
    print(f"\n{model}, 10 intervals: true {true:.2e} m, estimate {est:.2e} m")
    assert true > 1e-9
    assert within_factor_10(est, true)
