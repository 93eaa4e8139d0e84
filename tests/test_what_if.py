"""`hybrid_casadi.what_if`: what it would take to meet an unmet direction.

The reference is a goal reachable by construction: a forward solve at a tendon tension above
the IK's bound gives the tip and its direction; with the bound below that tension the goal is
not met (five conditions, four free inputs: the constructed inputs are isolated), and the
change "more tension" must meet it again in a forward re-solve, while a change that does not
touch the limiting bound must not.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from helpers import PROBLEMS

from hybrid_casadi import what_if
from hybrid_casadi.ik import ik_result, with_inputs
from hybrid_casadi.problem import load_problem
from hybrid_casadi.statics import forward_result


@pytest.fixture(scope="module")
def limited():  # a few seconds of IK solves: the test using it is marked slow
    """(problem with ik.max_tension = 4 N, goal, direction, the IK's closest pose as an entry)."""
    p = load_problem(PROBLEMS / "paper.toml")
    p = replace(p, solver=replace(p.solver, nodes=10))
    m = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
    f = forward_result(with_inputs(p, [8.0], 0.3, m), "sequential")
    assert f["status"] == "solved" and f["stable"]
    goal, v = np.asarray(f["tip"]), np.asarray(f["tip_direction"])
    q = replace(p, ik=replace(p.ik, max_tension=4.0))
    out = ik_result(q, goal, v, "sequential", max_starts=1)
    assert out["status"] != "solved"  # the bound holds the tension below the 8 N the goal needs
    assert out["tendon_tensions"][0] == pytest.approx(4.0, abs=1e-6)
    return q, goal, v, out | {"direction": v.tolist()}


@pytest.mark.slow
def test_more_tension_meets_what_the_tension_bound_stopped(limited):
    q, goal, v, entry = limited
    report = what_if.what_it_would_take(q, goal, entry, "sequential", max_starts=1,
                                        relaxations=[what_if._tension(2.5), what_if._field(1.5)])
    by = {t["change"]: t for t in report}
    t = by["tension x2.5"]
    assert t["met"] and t["stable"] is True and t["start"] == "the IK's own starts"
    assert t["position_error"] < 1e-4 and t["direction_error"] < math.radians(0.5)
    assert t["seconds"] > 0
    # a stronger field does not help: in the sequential model the chain does not load the
    # tube, so the tube tip (one chain length behind the goal) still needs the 8 N the bound forbids
    assert by["field x1.5"]["met"] is False


def test_relaxations_change_only_what_they_say():
    p = load_problem(PROBLEMS / "dexterity.toml")
    rel = {r.name: r for r in what_if.default_relaxations()}
    assert list(rel) == ["field x1.5", "field x2", "magnet closer", "3 more balls", "tension x2"]
    f2 = rel["field x2"].apply(p)
    assert f2.magnet.dipole_moment == pytest.approx(2 * p.magnet.dipole_moment, rel=1e-12)
    assert f2.chain == p.chain and f2.ik == p.ik
    mb = rel["3 more balls"].apply(p)
    assert (mb.chain.total_balls, mb.ik.extended_balls_max) == (p.chain.total_balls + 3, p.ik.extended_balls_max + 3)
    assert tuple(rel["3 more balls"].extensions(mb, 9)) == (9, 12)
    cl = rel["magnet closer"].apply(p)
    assert cl.ik.magnet_min_distance == pytest.approx(0.5 * p.ik.magnet_min_distance)
    assert cl.ik.magnet_clearance == pytest.approx(0.001)
    assert rel["tension x2"].apply(p).ik.max_tension == pytest.approx(2 * p.ik.max_tension)


def test_no_pose_no_attempt():
    p = load_problem(PROBLEMS / "dexterity.toml")
    entry = {"status": "failed", "direction": [1.0, 0, 0], "tendon_tensions": None, "magnet": None}
    assert what_if.what_it_would_take(p, [0.025, 0, 0.11], entry) == []
    assert what_if.summary_line({}, 0) == "what it would take: every direction met"


def test_ik_result_tries_only_the_best_ranked_extension_counts(monkeypatch):
    """``max_extensions`` (what a what-if change uses, `what_if.MAX_EXTENSIONS`): with extension
    free, `ik_result` tries only that many counts, the best ranked by `rank_extensions` first;
    without it every ranked count. Stubbed attempts (never met), the real ranking."""
    from hybrid_casadi import ik

    p = load_problem(PROBLEMS / "dexterity.toml")
    free = "tension,rotation,magnet-direction,magnet-position,insertion,extension"
    goal, v = np.array([0.025, 0.0, 0.110]), np.array([1.0, 0.0, 0.0])
    counts = []

    def fake(prob_n, goal, v, model, free, warm, start, **kw):
        counts.append(prob_n.chain.extended_balls)
        return {"status": "unreachable", "forward": {"status": "solved", "stable": True}, "position_error": 0.01,
                "direction_error": 0.1, "solver": {"status": "stub"}, "warnings": [],
                "magnet": {"position": [0.0, 0.0, 0.2], "direction": [0.0, 1.0, 0.0]}}

    monkeypatch.setattr(ik, "_attempt", fake)
    monkeypatch.setattr(ik, "_unreachable_reason", lambda *a: "stub")
    ranked = [c["extended_balls"] for c in ik.rank_extensions(p, goal, v, ik.parse_free(free))]
    assert len(ranked) > 2
    out = ik_result(p, goal, v, free=free, max_starts=1, max_extensions=what_if.MAX_EXTENSIONS)
    assert counts == ranked[:2] and out["attempts"] == 2
    counts.clear()
    ik_result(p, goal, v, free=free, max_starts=1)
    assert counts == ranked


def test_more_balls_raises_the_node_count_the_longer_inner_chain_needs():
    """'3 more balls' on a 10-interval problem (10 balls, at least 1 extended): 13 balls leave
    up to 12 inner ones, whose centres cut the tube into more segments than 10 intervals can
    resolve (`tube.make_grid` refuses; the map's what-if at front 180 deg failed so); the change
    raises solver.nodes to the fewest with which the grid at the fewest extended balls builds."""
    from hybrid_casadi.tube import make_grid

    p = load_problem(PROBLEMS / "dexterity.toml", ["solver.nodes=10"])
    more = next(r for r in what_if.default_relaxations() if r.name == "3 more balls").apply(p)
    L, d = p.tube.length, p.chain.ball_diameter
    inner = more.chain.total_balls - more.ik.extended_balls_min
    breakpoints = [L - k * d for k in range(inner)]
    with pytest.raises(ValueError, match="cannot resolve"):
        make_grid(L, p.solver.nodes, breakpoints)
    make_grid(L, more.solver.nodes, breakpoints)
    with pytest.raises(ValueError, match="cannot resolve"):  # and it is the fewest that do
        make_grid(L, more.solver.nodes - 1, breakpoints)
    assert more.chain.total_balls == p.chain.total_balls + 3
    unchanged = next(r for r in what_if.default_relaxations() if r.name == "3 more balls").apply(
        load_problem(PROBLEMS / "dexterity.toml"))  # 20 intervals already resolve 13 segments
    assert unchanged.solver.nodes == 20
