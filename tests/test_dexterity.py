"""Inverse kinematics over every input (insertion, extension, magnet pose) and the dexterity
search (hybrid_casadi/ik.py, hybrid_casadi/dexterity_search.py, docs/dexterity.md).

References are independent of the code under test: the exact signed distance of
`geometry.signed_distance_cylinder` for the smooth keep-out, the closed-form forward
kinematics for the ranked (extension, insertion) candidates, the y -> -y mirror symmetry of
the forward statics, and round trips (goals built reachable by construction from seeded
random inputs that include an insertion and an extension other than the file's).
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np
import pytest
from helpers import PROBLEMS, run_cli

from hybrid_casadi import closedform as cf
from hybrid_casadi import dexterity_search as ds
from hybrid_casadi import ik as ikmod
from hybrid_casadi.geometry import signed_distance_cylinder
from hybrid_casadi.ik import ik_result, keepout_body, parse_free, rank_extensions, with_inputs
from hybrid_casadi.problem import load_problem
from hybrid_casadi.statics import forward_result
from hybrid_casadi.validation import ProblemError

PAPER = PROBLEMS / "paper.toml"
POS_TOL, DIR_TOL = 1e-4, math.radians(0.5)
SEED = 20250111
ALL = "tension,rotation,magnet-direction,insertion,extension"


@pytest.fixture(scope="module")
def problem():
    p = load_problem(PAPER)
    return replace(p, solver=replace(p.solver, nodes=20))


# ---------------------------------------------------------------------- pieces
def test_keepout_is_conservative_and_tight():
    """g(p) >= 0 implies the exact signed distance is >= delta; on the axis beyond the cap
    the body overestimates by at most the factor 2^(1/8)."""
    rng = np.random.default_rng(SEED)
    c, a = np.array([0.01, -0.02, 0.2]), rng.normal(size=3)
    a /= np.linalg.norm(a)
    R, H, delta = 0.0381, 0.01905, 0.008
    pts = c + rng.uniform(-0.12, 0.12, size=(20000, 3))
    g = np.array([keepout_body(p, c, a, R, H, delta) for p in pts])
    sd = signed_distance_cylinder(pts, c, a, R, 2 * H)
    assert np.all(sd[g >= 0] >= delta - 1e-12)
    assert np.mean(g >= 0) > 0.5  # and it is not vacuous
    on_axis = c + (2 ** 0.125 * (H + delta) + 1e-9) * a
    assert keepout_body(on_axis, c, a, R, H, delta) >= 0


def test_parse_free():
    assert parse_free(None) == frozenset(ikmod.DEFAULT_FREE)
    assert parse_free("tension, insertion", place_magnet=True) == {"tension", "insertion", "magnet-position"}
    with pytest.raises(ProblemError, match="unknown input"):
        parse_free("tension,wobble")


def test_ranked_candidates_place_the_tube_tip(problem):
    """A candidate with zero residual: the closed-form forward kinematics from its inputs
    (tension, phi, base moved by the insertion) puts the tube tip at p_g - n d v."""
    goal, v = np.array([0.025, 0.0, 0.110]), np.array([0.0, 1.0, 0.0])
    cands = rank_extensions(problem, goal, v, parse_free(ALL))
    assert [c["extended_balls"] for c in cands] != [] and cands[0]["residual"] < 1e-9
    for c in cands:
        if c["residual"] > 1e-9:
            continue
        moved = with_inputs(problem, c["tensions"], c["phi"], problem.magnet.direction,
                            insertion=c["insertion"])
        tt = np.asarray(cf.forward_result(moved)["tube_tip"])
        want = goal - c["extended_balls"] * problem.chain.ball_diameter * v
        assert np.linalg.norm(tt - want) < 1e-9, c
        assert problem.ik.insertion_min <= c["insertion"] <= problem.ik.insertion_max


def test_family_sign():
    """A chain turning on in the tube's bending sense is chain_up, back is chain_down, and
    the mirror image (y -> -y) keeps the family."""
    p = load_problem(PAPER)
    k = 0.6
    R = np.eye(3)
    R[:, 2] = [math.sin(k), 0.0, math.cos(k)]
    up = [math.sin(k + 0.5), 0.0, math.cos(k + 0.5)]
    down = [math.sin(k - 0.5), 0.0, math.cos(k - 0.5)]
    assert ikmod.family({"tube_tip_rotation": R.tolist(), "tip_direction": up}, p) == "chain_up"
    assert ikmod.family({"tube_tip_rotation": R.tolist(), "tip_direction": down}, p) == "chain_down"
    M = np.diag([1.0, -1.0, 1.0])
    Rm = M @ R
    assert ikmod.family({"tube_tip_rotation": Rm.tolist(), "tip_direction": (M @ up).tolist()}, p) == "chain_up"
    assert ikmod.family({"tube_tip_rotation": R.tolist(), "tip_direction": R[:, 2].tolist()}, p) is None


def test_circle_summary_counts_families_and_poses_at_the_switch():
    """Hand-made circle of 6: up, up, (chain along the tube's tangent), down, unmet, down.
    Counts per family with the null family as at_switch; a switch between consecutive met
    directions of different families, the wrap-around (down at 300 deg -> up at 0) included."""
    fams = ["chain_up", "chain_up", None, "chain_down", None, "chain_down"]
    status = ["solved", "solved", "solved", "solved", "unreachable", "solved"]
    entries = [{"angle": math.radians(60 * k), "family": f, "status": s, "seed": None}
               for k, (f, s) in enumerate(zip(fams, status, strict=True))]
    s = ds.circle_summary(entries)
    assert s["met"] == 5
    assert s["met_by_family"] == {"chain_up": 2, ds.AT_SWITCH: 1, "chain_down": 2}
    between = [[round(math.degrees(a)) for a in w["between"]] for w in s["switches"]]
    assert between == [[60, 120], [120, 180], [300, 0]]


def test_mirror_inputs_mirror_the_forward_solve(problem):
    """The y -> -y image of a pose's inputs solves to the mirror image of its tip."""
    entry = {"tendon_tensions": [6.0], "base_rotation": 0.9, "insertion": 0.01, "extended_balls": 4,
             "magnet": {"position": [0.03, 0.05, 0.2], "direction": [0.3, 0.8, -0.5]}}
    m = ds.mirror_inputs(problem, entry)
    a = forward_result(with_inputs(problem, [6.0], 0.9, entry["magnet"]["direction"],
                                   entry["magnet"]["position"], 0.01), "sequential")
    b = forward_result(with_inputs(problem, m["tensions"], m["phi"], m["magnet_direction"],
                                   m["magnet_position"], m["insertion"]), "sequential")
    M = np.diag([1.0, -1.0, 1.0])
    assert np.allclose(M @ np.asarray(a["tip"]), b["tip"], atol=1e-9)
    assert np.allclose(M @ np.asarray(a["tip_direction"]), b["tip_direction"], atol=1e-8)


@pytest.mark.parametrize("b", [(0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.6, 0.0, 0.8), (1.0, 0.0, 0.0)])
def test_direction_steps_great_circle(b):
    """Equal steps of at most 15 deg on the unit sphere, ending exactly at b; opposite
    directions too (the slerp formula divides by sin(angle) = 0 there)."""
    a = np.array([1.0, 0.0, 0.0])
    steps = ikmod.direction_steps(a, np.array(b), math.radians(15.0))
    total = math.acos(float(np.clip(a @ np.array(b), -1, 1)))
    chain = [a, *steps]
    angles = [math.acos(float(np.clip(u @ w, -1, 1))) for u, w in zip(chain[:-1], chain[1:], strict=True)]
    assert all(abs(np.linalg.norm(u) - 1) < 1e-12 for u in steps)
    assert np.allclose(steps[-1], b, atol=1e-12)
    assert max(angles) <= math.radians(15.0) + 1e-12
    assert sum(angles) == pytest.approx(total, abs=1e-9)  # on one great circle: no detour
    assert len(steps) == max(1, math.ceil(total / math.radians(15.0) - 1e-12))


class _StubPath:
    """A stand-in IK model for `ik._direction_path`: parameters [goal (3), goal direction
    (3)], the solution x is the goal direction reached; a warm step converges only when it
    turns the direction by at most ``reach`` (rad) from its start."""

    def __init__(self, reach, exact_reach=None):
        from types import SimpleNamespace

        self.reach, self.exact_reach, self.steps = reach, exact_reach, []
        self.par = SimpleNamespace(slice=lambda name: {"ik_goal": slice(0, 3), "ik_goal_direction": slice(3, 6)}[name])
        # with exact_reach: an NLP with a lean warm Hessian, whose exact-Hessian solves reach that far
        self.nlp = SimpleNamespace(solve=self._solve, lean_rows=None if exact_reach is None else np.arange(1))

    def anchored(self, p, x):
        return p

    def _solve(self, x0, p, lbx, ubx, lam_g0=None, lam_x0=None, capped=True, lean=True):
        from types import SimpleNamespace

        turn = math.acos(float(np.clip(np.asarray(x0) @ p[3:6], -1, 1)))
        ok = turn <= (self.reach if lean else self.exact_reach) + 1e-12
        self.steps.append((turn, ok) if lean else (turn, ok, "exact"))
        return SimpleNamespace(x=np.array(p[3:6]) if ok else np.asarray(x0), lam_g=None, lam_x=None, success=ok)


@pytest.mark.parametrize("reach_deg, cold", [(20.0, False), (8.0, False), (4.0, False), (3.0, True)])
def test_a_failed_warm_step_is_halved_before_the_cold_fallback(monkeypatch, reach_deg, cold):
    """`ik._direction_path`: a 15-degree step the IK cannot make is retried from the last
    point reached with half the step (at most `ik.PATH_HALVINGS` times: 7.5, 3.75 deg), and
    the path ends on the goal direction; only when the smallest step fails does the
    cold-type continuation from that point run."""
    a, b = ds.direction_of("front", 0.0), ds.direction_of("front", math.radians(15.0))
    stub = _StubPath(math.radians(reach_deg))
    fallbacks = []

    def fallback(ikm, pk, lbx, ubx, x0, warm=None):
        from types import SimpleNamespace

        fallbacks.append(np.array(pk[3:6]))
        return SimpleNamespace(x=np.array(pk[3:6]), success=True, lam_g=None, lam_x=None)

    monkeypatch.setattr(ikmod, "_continuation", fallback)
    p = np.concatenate([[0.025, 0.0, 0.11], b])
    rep = ikmod._direction_path(stub, p, None, None, _StubPath(0).nlp.solve(a, np.concatenate([[0, 0, 0], a]), 0, 0),
                                a, b)
    np.testing.assert_allclose(rep.x, b, atol=1e-12)
    taken = [turn for turn, ok in stub.steps if ok]
    assert bool(fallbacks) == cold
    if not cold:
        assert math.fsum(taken) == pytest.approx(math.radians(15.0), abs=1e-9)  # along the great circle
        assert max(taken) <= math.radians(reach_deg) + 1e-12
        expected = math.ceil(math.log2(15.0 / reach_deg)) if reach_deg < 15 else 0  # halvings
        assert sum(not ok for _, ok in stub.steps) == expected
    else:  # 15, 7.5 and 3.75 deg failed; the fallback takes each 3.75-degree step from there
        assert [round(math.degrees(turn), 9) for turn, _ in stub.steps[:3]] == [15.0, 7.5, 3.75]
        assert len(fallbacks) == 4
        np.testing.assert_allclose(fallbacks[-1], b, atol=1e-12)


def test_a_failed_lean_warm_step_is_retried_with_the_exact_hessian(monkeypatch):
    """`ik.EXACT_RETRY`: a 15-degree step whose lean-Hessian solve fails is solved again, the
    same step from the same point, with the exact Hessian before any halving; when that
    converges the path goes on (no halving, no cold fallback); without the retry the step is
    halved."""
    a, b = ds.direction_of("front", 0.0), ds.direction_of("front", math.radians(15.0))
    p = np.concatenate([[0.025, 0.0, 0.11], b])
    start = _StubPath(0).nlp.solve(a, np.concatenate([[0, 0, 0], a]), 0, 0)
    monkeypatch.setattr(ikmod, "_continuation", lambda *a, **k: pytest.fail("no cold fallback expected"))
    stub = _StubPath(math.radians(3.0), exact_reach=math.radians(20.0))
    rep = ikmod._direction_path(stub, p, None, None, start, a, b)
    np.testing.assert_allclose(rep.x, b, atol=1e-12)
    assert [(round(math.degrees(s[0]), 9), *s[1:]) for s in stub.steps] == [(15.0, False), (15.0, True, "exact")]
    monkeypatch.setattr(ikmod, "EXACT_RETRY", False)
    stub = _StubPath(math.radians(4.0), exact_reach=math.radians(20.0))
    rep = ikmod._direction_path(stub, p, None, None, start, a, b)
    np.testing.assert_allclose(rep.x, b, atol=1e-12)
    assert all(len(s) == 2 for s in stub.steps) and sum(not s[1] for s in stub.steps) == 2  # 15, 7.5 failed


@pytest.mark.parametrize("multiplier, expected", [(1e4, [(15.0, True, "exact")]),
                                                    (1e-5, [(15.0, False), (15.0, True, "exact")])])
def test_a_warm_step_from_a_closest_pose_takes_the_exact_hessian_at_once(monkeypatch, multiplier, expected):
    """`ik.LEAN_START_MULTIPLIER`: from a start whose field rows' multipliers are large (a
    closest pose, where the lean Hessian stalls) the step is solved with the exact Hessian
    first, no lean attempt; from a met start (small multipliers) the lean one comes first."""
    from types import SimpleNamespace

    a, b = ds.direction_of("front", 0.0), ds.direction_of("front", math.radians(15.0))
    p = np.concatenate([[0.025, 0.0, 0.11], b])
    start = SimpleNamespace(x=a, lam_g=np.array([multiplier]), lam_x=None, success=True)
    monkeypatch.setattr(ikmod, "_continuation", lambda *a, **k: pytest.fail("no cold fallback expected"))
    stub = _StubPath(math.radians(3.0), exact_reach=math.radians(20.0))
    rep = ikmod._direction_path(stub, p, None, None, start, a, b)
    np.testing.assert_allclose(rep.x, b, atol=1e-12)
    assert [(round(math.degrees(s[0]), 9), *s[1:]) for s in stub.steps] == expected


def test_a_failed_step_whose_goal_stays_put_is_not_halved(monkeypatch):
    """A path from a point of the same goal and direction (the release of a held magnet:
    only the bounds differ) has no smaller step: a failed solve goes to the cold-type
    continuation at once, not through halvings that would solve the same NLP again."""
    a = ds.direction_of("front", 0.0)
    p = np.concatenate([[0.025, 0.0, 0.11], a])
    start = _StubPath(0).nlp.solve(a, np.concatenate([[0, 0, 0], a]), 0, 0)
    stub = _StubPath(-1.0)  # every solve fails
    fallbacks = []

    def fallback(ikm, pk, lbx, ubx, x0, warm=None):
        from types import SimpleNamespace

        fallbacks.append(np.array(pk[3:6]))
        return SimpleNamespace(x=np.array(pk[3:6]), success=True, lam_g=None, lam_x=None)

    monkeypatch.setattr(ikmod, "_continuation", fallback)
    rep = ikmod._direction_path(stub, p, None, None, start, a, a)
    assert rep.success and len(stub.steps) == 1 and len(fallbacks) == 1


def test_a_path_without_cold_fallback_returns_its_failed_step(monkeypatch):
    """``cold_fallback=False`` (the far releases of `dexterity_search._magnet_homotopy`): a
    step that fails at the smallest step ends the path with that failed report; the
    cold-type continuation is not run."""
    a, b = ds.direction_of("front", 0.0), ds.direction_of("front", math.radians(15.0))
    start = _StubPath(0).nlp.solve(a, np.concatenate([[0, 0, 0], a]), 0, 0)
    monkeypatch.setattr(ikmod, "_continuation", lambda *a, **k: pytest.fail("cold fallback ran"))
    rep = ikmod._direction_path(_StubPath(math.radians(1.0)), np.concatenate([[0.025, 0.0, 0.11], b]), None, None,
                                start, a, b, cold_fallback=False)
    assert not rep.success and np.allclose(rep.x, a)


def _homotopy_stubs(monkeypatch, held_ok, release_met):
    """`ik.solve_ik` and `ik.attempt_result` stand-ins for `dexterity_search._magnet_homotopy`:
    stage j's held solve converges when ``held_ok[j]``, its release is met when
    ``release_met[j]``; returns the list of calls (kind, stage, path_fallback, the stage of
    the warm start's report or None)."""
    from types import SimpleNamespace

    calls = []

    def solve_ik(problem, goal, v, model, free=None, initial=None, from_rep=None, from_dir=None,
                 hold_magnet=False, path_fallback=None):
        j = sum(c[0] == "held" for c in calls) - (0 if hold_magnet else 1)
        calls.append(("held" if hold_magnet else "release", j, path_fallback,
                      None if from_rep is None else from_rep.stage))
        ok = held_ok[j] if hold_magnet else True
        rep = SimpleNamespace(success=ok, status="Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded",
                              max_violation=0.0 if ok else 1.0, stage=j, held=hold_magnet)
        return None, rep, {}, None, None, {}

    def attempt_result(held, goal, v, model, free, ikm, rep, inputs, p, sol):
        met = not rep.held and release_met[rep.stage]
        return {"status": "solved" if met else "unreachable", "position_error": 1e-3 / (1 + rep.stage),
                "direction_error": 0.0, "stable": True, "forward": {"status": "solved", "stable": True},
                "stage": rep.stage, "held": rep.held}

    monkeypatch.setattr(ikmod, "solve_ik", solve_ik)
    monkeypatch.setattr(ikmod, "attempt_result", attempt_result)
    monkeypatch.setattr(ikmod, "_hinted", lambda problem, hint: problem)
    return calls


@pytest.mark.parametrize("mode", ["skip", "stop", "continue"])
def test_the_magnet_homotopy_at_a_failed_held_stage(monkeypatch, mode):
    """`_magnet_homotopy` (the stages of a seeded coupled attempt), stage 2 of 4 failing with
    the magnet held: "skip" (the default) releases nowhere there and starts stage 3 from stage
    1's held solve; "stop" ends with the best release so far; "continue" (the code before)
    releases at every stage, each from the one before. Every release but the last is warm
    only (``path_fallback=False``), the last keeps the cold-type fallback; a met release ends
    the homotopy; a first stage that fails is the attempt's result (skip, stop)."""
    monkeypatch.setattr(ds, "SEED_FAILED_HOLD", mode)
    p, goal, v, free = None, np.zeros(3), np.array([0.0, 0.0, 1.0]), frozenset({"magnet-position"})
    stages = [np.array([0.0, 0.0, z]) for z in (0.3, 0.2, 0.1, 0.05)]
    calls = _homotopy_stubs(monkeypatch, [True, True, False, True], [False] * 4)
    out = ds._magnet_homotopy(p, goal, v, free, {}, stages, {})
    head = [("held", 0, None, None), ("release", 0, False, 0), ("held", 1, None, 0), ("release", 1, False, 1),
            ("held", 2, None, 1)]
    if mode == "skip":
        assert calls == head + [("held", 3, None, 1), ("release", 3, None, 3)]
        assert out["stage"] == 3
    elif mode == "stop":
        assert calls == head and out["stage"] == 1 and not out["held"]  # the nearer judged release
    else:
        assert calls == head + [("release", 2, False, 2), ("held", 3, None, 2), ("release", 3, None, 3)]
    calls = _homotopy_stubs(monkeypatch, [True] * 4, [False, False, True, True])
    out = ds._magnet_homotopy(p, goal, v, free, {}, stages, {})
    assert [c[2] for c in calls if c[0] == "release"] == [False, False, False]
    assert out["status"] == "solved" and out["stage"] == 2
    calls = _homotopy_stubs(monkeypatch, [False] * 4, [False] * 4)
    out = ds._magnet_homotopy(p, goal, v, free, {}, stages, {})
    if mode != "continue":
        assert calls == [("held", 0, None, None)] and out["held"] and out["stage"] == 0
    else:
        assert len(calls) == 8


def test_an_unknown_failed_hold_mode_is_refused(monkeypatch):
    monkeypatch.setattr(ds, "SEED_FAILED_HOLD", "skipp")
    with pytest.raises(ValueError, match="SEED_FAILED_HOLD"):
        ds._magnet_homotopy(None, np.zeros(3), np.array([0.0, 0.0, 1.0]), frozenset(), {}, [np.zeros(3)], {})


def test_far_releases_keep_the_fallback_when_asked(monkeypatch):
    """`SEED_RELEASE_FALLBACK_LAST_ONLY` off: every release keeps the cold-type fallback."""
    monkeypatch.setattr(ds, "SEED_RELEASE_FALLBACK_LAST_ONLY", False)
    stages = [np.array([0.0, 0.0, z]) for z in (0.3, 0.2, 0.1)]
    calls = _homotopy_stubs(monkeypatch, [True] * 3, [False] * 3)
    ds._magnet_homotopy(None, np.zeros(3), np.array([0.0, 0.0, 1.0]), frozenset({"magnet-position"}), {}, stages, {})
    assert [c[2] for c in calls if c[0] == "release"] == [None, None, None]


class _StubStages:
    """A stand-in IK model for `ik._continuation` that records each stage's objective scales
    and iteration limit; the soft stage converges when ``soft_ok``."""

    def __init__(self, soft_ok):
        from types import SimpleNamespace

        self.soft_ok, self.calls = soft_ok, []
        self.par = SimpleNamespace(slice=lambda name: slice(0, 6))
        self.nlp = SimpleNamespace(solve=self._solve)

    def _solve(self, x0, p, lbx, ubx, lam_g0=None, lam_x0=None, capped=True, max_iter=None):
        from types import SimpleNamespace

        self.calls.append((float(p[4]), float(p[5]), max_iter, lam_g0 is not None))
        ok = self.soft_ok or len(self.calls) > 1
        return SimpleNamespace(x=np.asarray(x0) + 1.0, lam_g=np.zeros(1), lam_x=np.zeros(1), success=ok,
                               status="Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded")


@pytest.mark.parametrize("soft_ok", [True, False])
def test_a_cold_ik_whose_soft_stage_fails_stops_there(soft_ok):
    """`ik._continuation`: the soft stage (objective scales 5 mm, 10 deg) runs with the limit
    `ik.SOFT_STAGE_MAX_ITER`, the stiff one (0.1 mm, 0.5 deg) warm from it with the solver's
    own limit; when the soft stage fails, its report is the cold solve's and the stiff stage
    is not run."""
    stub = _StubStages(soft_ok)
    rep = ikmod._continuation(stub, np.zeros(6), None, None, np.zeros(2))
    (pos, ang) = ikmod.CONTINUATION[0]
    assert stub.calls[0] == (pos, ang, ikmod.SOFT_STAGE_MAX_ITER, False)
    if soft_ok:
        assert stub.calls[1] == (ikmod.POSITION_TOL, ikmod.DIRECTION_TOL, None, True)
        assert rep.success and np.allclose(rep.x, 2.0)
    else:
        assert len(stub.calls) == 1 and not rep.success and np.allclose(rep.x, 1.0)


@pytest.mark.slow
def test_warm_continuation_everything_free_meets_neighbours():
    """problems/dexterity.toml (every input free, exact field): from one solved front-view
    direction, warm continuation to 90 deg and on to 180 deg round the circle lands on solved,
    stable poses, and the found inputs, solved forward independently, give the goal. (Before the
    proximal term of the warm steps, ik.PROX_WEIGHT, these 15-degree steps crept through
    40-300 IPOPT iterations and most ended unmet.)"""
    problem = load_problem(PROBLEMS / "dexterity.toml")
    free = ikmod.parse_free("tension,rotation,magnet-direction,magnet-position,insertion,extension")
    goal = np.array([0.025, 0.0, 0.110])
    v0 = ds.direction_of("front", 0.0)
    first, _ = ds.solve_direction(problem, goal, v0, "sequential", free, max_cold=3)
    assert first["status"] == "solved"
    prob_n = ds._with_extension(problem, first["extended_balls"])
    rep_prev, v_prev = first["_rep"], v0
    for deg in (90.0, 180.0):
        v = ds.direction_of("front", math.radians(deg))
        ikm, rep, inputs, p, _, sol = ikmod.solve_ik(prob_n, goal, v, "sequential", free=free,
                                                     from_rep=rep_prev, from_dir=v_prev)
        rep_prev, v_prev = rep, v
        r = ikmod.attempt_result(prob_n, goal, v, "sequential", free, ikm, rep, inputs, p, sol)
        assert r["status"] == "solved" and r["stable"] is True, (deg, r.get("reason"))
        # at a met goal the field rows' multipliers are small, so the warm steps' lean Hessian
        # (ik.LEAN_WARM_HESSIAN) is close to the exact one
        lam = np.asarray(rep.lam_g)
        h_exact = np.array(ikm.nlp.solver.get_function("nlp_hess_l")(rep.x, p, 1.0, lam).full())
        h_lean = np.array(ikm.nlp.lean_hessian()(rep.x, p, 1.0, lam).full())
        assert np.linalg.norm(h_exact - h_lean) < 1e-6 * np.linalg.norm(h_exact), deg
        f = forward_result(with_inputs(prob_n, r["tendon_tensions"], r["base_rotation"], r["magnet"]["direction"],
                                       r["magnet"]["position"], r["insertion"], r["extended_balls"]), "sequential")
        assert np.linalg.norm(np.asarray(f["tip"]) - goal) < POS_TOL
        tip_dir = np.asarray(f["tip_direction"])
        assert math.acos(float(np.clip(tip_dir @ v, -1, 1))) < DIR_TOL
        assert f["magnet_clearance"] >= problem.ik.magnet_clearance - 1e-6


# a met pose of the sequential map (2026-12-21): front circle, r = 12.2337 mm, depth 110 mm, 90 deg
MET_POSE = {"angle": math.pi / 2, "status": "solved", "start": "continuation", "tip": [0.0122337, 0.0, 0.110],
            "tendon_tensions": [2.54451216936686], "base_rotation": 0.027086524433469452,
            "insertion": 0.009172772294620811, "extended_balls": 2,
            "magnet": {"position": [0.03775250981918869, 0.062472140481221516, 0.11042738605969099],
                       "direction": [0.963749398571679, 0.22495364785502595, 0.1434676028566881]}}


@pytest.mark.slow
def test_a_met_pose_is_met_again_from_its_own_inputs():
    """The fill pass's walks start by re-solving a neighbouring circle's met entry at its own
    target from its inputs (`ds.seed_hint`). From the inputs of a met pose of the map
    (`MET_POSE`; dexterity.toml, exact field, every input free, 10 intervals) the attempt must
    meet the goal again (it did not while the placed magnet was released by a cold
    continuation: `ik.RELEASE_WARM`), the forward re-solve with the inputs found (independent
    of the IK) puts the tip on the goal, and the magnet stays near where it was."""
    from hybrid_casadi import mech_workspace as mw

    problem = load_problem(PROBLEMS / "dexterity.toml", ["solver.nodes=10"])
    r = float(mw.default_r_values(problem)[1])
    assert r == pytest.approx(0.0122337, abs=1e-7)
    goal, v = mw.target_point(problem, r, 0.110), ds.direction_of("front", MET_POSE["angle"])
    free = parse_free(ALL + ",magnet-position")
    out, _ = ds.solve_direction(problem, goal, v, "sequential", free, hints=[ds.seed_hint(problem, MET_POSE)],
                                max_cold=0)
    assert out["status"] == "solved", out["reason"]
    f = forward_result(with_inputs(ds._with_extension(problem, out["extended_balls"]), out["tendon_tensions"],
                                   out["base_rotation"], out["magnet"]["direction"], out["magnet"]["position"],
                                   out["insertion"], out["extended_balls"]), "sequential")
    assert f["status"] == "solved" and f["stable"]
    assert np.linalg.norm(np.asarray(f["tip"]) - goal) < POS_TOL
    assert math.acos(float(np.clip(np.asarray(f["tip_direction"]) @ v, -1, 1))) < DIR_TOL
    assert np.linalg.norm(np.asarray(out["magnet"]["position"]) - MET_POSE["magnet"]["position"]) < 5e-3


def test_direction_of_planes():
    assert np.allclose(ds.direction_of("front", math.pi / 2), [0, 1, 0])
    assert np.allclose(ds.direction_of("side", math.pi / 2), [1, 0, 0])
    with pytest.raises(ProblemError):
        ds.direction_of("top", 0.0)


# ---------------------------------------------------------------------- round trips
def goals_with_insertion(problem, model, count, seed=SEED, place_magnet=False):
    """Seeded random inputs solved forward: tension U[0, 12] N, phi U[-pi, pi], magnet
    direction uniform, insertion U[5, 45] mm and 2, 3, 5 or 6 extended balls (the file has
    4), with `place_magnet` the magnet 60-110 mm from the straight tube's tip, ahead of it,
    and clear of the robot by at least ik.magnet_clearance + 2 mm."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(4 * count):
        t = float(rng.uniform(0.0, 12.0))
        phi = float(rng.uniform(-math.pi, math.pi))
        m = rng.normal(size=3)
        m /= np.linalg.norm(m)
        ins = float(rng.uniform(0.005, 0.045))
        n = int(rng.choice([2, 3, 5, 6]))
        pos = None
        if place_magnet:
            u = rng.normal(size=3)
            u[2] = abs(u[2]) + 1.5
            u /= np.linalg.norm(u)
            pos = np.array([0.0, 0.0, problem.tube.length + ins]) + rng.uniform(0.06, 0.11) * u
        q = with_inputs(problem, [t], phi, m, pos, ins, n)
        f = forward_result(q, model)
        if f["status"] != "solved" or not f["stable"]:
            continue
        if place_magnet and f["magnet_clearance"] < problem.ik.magnet_clearance + 0.002:
            continue
        out.append(({"tension": t, "phi": phi, "insertion": ins, "extended_balls": n},
                    np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
        if len(out) == count:
            return out
    raise AssertionError(f"only {len(out)} usable forward solves out of {4 * count} draws")


def _round_trips(problem, model, goals, free):
    bad = []
    for k, (inputs, goal, v) in enumerate(goals):
        r = ik_result(problem, goal, v, model=model, free=free)
        msg = []
        if r["status"] != "solved":
            msg.append(f"status {r['status']} ({r['reason']})")
        if not (r["position_error"] < POS_TOL and r["direction_error"] < DIR_TOL and r["stable"] is True):
            msg.append(f"errors {1e3 * r['position_error']:.4f} mm, "
                       f"{math.degrees(r['direction_error']):.3f} deg, stable {r['stable']}")
        # the found inputs, applied independently, give the reported tip
        f = forward_result(with_inputs(problem, r["tendon_tensions"], r["base_rotation"],
                                       r["magnet"]["direction"], r["magnet"]["position"],
                                       r["insertion"], r["extended_balls"]), model)
        if np.linalg.norm(np.asarray(f["tip"]) - goal) > POS_TOL:
            msg.append("an independent forward solve of the found inputs misses the goal")
        if not problem.ik.insertion_min - 1e-9 <= r["insertion"] <= problem.ik.insertion_max + 1e-9:
            msg.append(f"insertion {r['insertion']} outside its bounds")
        if "magnet-position" in free and not r["magnet_clearance"] >= problem.ik.magnet_clearance - 1e-6:
            msg.append(f"magnet clearance {r['magnet_clearance']} m")
        if msg:
            bad.append(f"goal {k} from {inputs}: " + "; ".join(msg))
    assert not bad, f"{len(bad)}/{len(goals)} goals not reproduced:\n" + "\n".join(bad)


def test_round_trip_insertion_extension_quick(problem):
    _round_trips(problem, "sequential", goals_with_insertion(problem, "sequential", 2), ALL)


LONG = pytest.mark.skipif(not os.environ.get("HYBRID_CASADI_LONG_TESTS"),
                          reason="long validation (tens of minutes of IK solves): set HYBRID_CASADI_LONG_TESTS=1")
"""The full-size validations of the dexterity issue: too long for the default suite (8 min
budget), run on request (`HYBRID_CASADI_LONG_TESTS=1 python -m pytest tests/test_dexterity.py`)."""


@pytest.mark.slow
@LONG
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_round_trip_insertion_extension(problem, model):
    """>= 20 seeded goals per model that need an insertion and another extension."""
    _round_trips(problem, model, goals_with_insertion(problem, model, 20, seed=SEED + 1), ALL)


@pytest.mark.slow
@LONG
def test_round_trip_everything_free_with_clearance(problem):
    """The magnet placed too (near the robot, exact field): clearance held in every result."""
    p = replace(problem, magnet=replace(problem.magnet, field="exact"),
                ik=replace(problem.ik, magnet_min_distance=0.04))
    _round_trips(p, "sequential", goals_with_insertion(p, "sequential", 6, SEED + 2, place_magnet=True),
                 ALL + ",magnet-position")


def test_inputs_not_free_keep_their_values(problem):
    """With only the tension free the base rotation and magnet stay as in the file."""
    inputs, goal, v = goals_with_insertion(problem, "sequential", 1, seed=SEED + 3)[0]
    r = ik_result(problem, goal, v, model="sequential", free="tension", max_starts=1)
    assert r["base_rotation"] == problem.tube.base_rotation
    assert r["insertion"] == 0.0 and r["extended_balls"] == problem.chain.extended_balls
    assert r["magnet"]["direction"] == pytest.approx(list(problem.magnet.direction))


# ---------------------------------------------------------------------- command line
def test_cli_bad_free_and_directions_exit_2(tmp_path):
    r = run_cli("ik", str(PAPER), "--goal", "0.02", "0", "0.1", "--direction", "1", "0", "0",
                "--free", "tension,wobble")
    assert r.returncode == 2 and "unknown input" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("dexterity", str(PAPER), "--target", "0.025", "0", "0.11", "--directions", "0",
                "--out", str(tmp_path))
    assert r.returncode == 2 and "Traceback" not in r.stderr


@pytest.mark.slow
def test_cli_dexterity_writes_json_and_plot(tmp_path):
    """One front-view direction with every input free (problems/dexterity.toml, exact field):
    the JSON has the contract's keys, and a solved entry holds the clearance on its re-solve."""
    import json

    plot = tmp_path / "dex.png"
    r = run_cli("dexterity", str(PROBLEMS / "dexterity.toml"), "--target", "0.025", "0", "0.110",
                "--plane", "front", "--directions", "1", "--out", str(tmp_path), "--plot", str(plot),
                "--free", "tension,rotation,magnet-direction,magnet-position,insertion,extension",
                timeout=1200)
    assert r.returncode in (0, 3), r.stderr[-2000:]
    doc = json.loads((tmp_path / "dexterity.json").read_text())
    assert plot.stat().st_size > 0
    for key in ("target", "model", "free", "field", "problem", "directions", "summary"):
        assert key in doc
    (e,) = doc["directions"]
    for key in ("plane", "angle", "direction", "status", "tendon_tensions", "base_rotation", "insertion",
                "extended_balls", "magnet", "tip", "tip_direction", "position_error", "direction_error",
                "stable", "family", "balls", "dipoles"):
        assert key in e, key
    assert doc["summary"]["front"]["requested"] == 1
    if e["status"] == "solved":
        assert e["magnet_clearance"] >= 0.005 - 1e-6
        assert e["position_error"] < POS_TOL and e["direction_error"] < DIR_TOL and e["stable"]


# ---------------------------------------------------------------------- the figure
def _fake_doc(problem):
    """A dexterity.json-like document (no solve): per plane one met direction (angle 0 and
    90 deg) and one unmet, with a straight robot along +z and a magnet at a known pose."""
    from hybrid_casadi.document import to_document

    cl = [[s, 0.0, 0.0, z] for s, z in zip(np.linspace(0, 0.1, 5), np.linspace(0, 0.1, 5), strict=True)]
    entries = []
    for plane in ("front", "side"):
        for deg, status in ((0.0, "solved"), (90.0, "unreachable")):
            a = math.radians(deg)
            v = ds.direction_of(plane, a)
            entries.append({"plane": plane, "angle": a, "direction": v.tolist(), "status": status,
                            "family": "chain_up", "centerline": cl, "extended_balls": 2,
                            "balls": [[0.0, 0.0, 0.102], [0.0, 0.0, 0.105]], "tip_direction": v.tolist(),
                            "magnet": {"position": [0.05, 0.02, 0.15], "direction": [1.0, 0.0, 0.0]}})
    summary = {pl: ds.circle_summary([e for e in entries if e["plane"] == pl]) for pl in ("front", "side")}
    return {"target": [0.025, 0.0, 0.110], "model": "sequential", "field": "exact", "free": ["tension"],
            "planes": ["front", "side"], "problem": to_document(problem), "directions": entries,
            "summary": summary}


def _arrows(ax):
    """(tail, head) page points of the annotation arrows of an axes."""
    out = []
    for t in ax.texts:
        if getattr(t, "arrow_patch", None) is not None:
            out.append((np.asarray(t.xyann, float), np.asarray(t.xy, float)))
    return out


def test_dexterity_figure_follows_the_view_convention(problem, tmp_path):
    """plots/views.py: front = looking along +z, y right, x up; side = z right, x up. The
    requested-direction arrows point into the target: front 0 deg (+x) straight up, front
    90 deg (+y) to the right; side 0 deg (+z) to the right, side 90 deg (+x) up; the magnet's
    square is at its (y, x) / (z, x) page position."""
    from matplotlib.figure import Figure

    from hybrid_casadi.plots.dexterity import plot_dexterity

    doc = _fake_doc(problem)
    fig = Figure()
    axes = [fig.add_subplot(2, 2, k + 1) for k in range(4)]
    assert plot_dexterity(doc, axes=axes) is fig
    over_front, over_side, front, side = axes  # overviews, then close-ups around the target
    for ax in (front, over_front):
        assert ax.get_xlabel().startswith("y [mm]") and ax.get_ylabel().startswith("x [mm]")
    for ax in (side, over_side):
        assert ax.get_xlabel().startswith("z [mm]") and ax.get_ylabel().startswith("x [mm]")
    g_front, g_side = np.array([0.0, 25.0]), np.array([110.0, 25.0])
    expect = {"front": [(g_front, [0, 1]), (g_front, [1, 0])], "side": [(g_side, [1, 0]), (g_side, [0, 1])]}
    for ax, plane in ((front, "front"), (side, "side")):
        arrows = [(t, h) for t, h in _arrows(ax) if np.linalg.norm(h - t) > 5.0]  # the request arrows
        assert len(arrows) == 2
        for (tail, head), (g, d) in zip(arrows, expect[plane], strict=True):
            d = np.asarray(d, float)
            assert np.allclose((head - tail) / np.linalg.norm(head - tail), d, atol=1e-9)
            to_target = g - tail  # on the line into the target, pointing at it, head short of it
            assert np.allclose(to_target / np.linalg.norm(to_target), d, atol=1e-9)
            assert np.linalg.norm(head - tail) < np.linalg.norm(to_target)
    squares = [ln for ln in over_front.lines if ln.get_marker() == "s"]
    assert np.allclose(squares[0].get_xydata()[0], [20.0, 50.0])  # (y, x) mm
    squares = [ln for ln in over_side.lines if ln.get_marker() == "s"]
    assert np.allclose(squares[0].get_xydata()[0], [150.0, 50.0])  # (z, x) mm
    path = tmp_path / "dex.png"
    ds.plot_dexterity(doc, path)
    assert path.stat().st_size > 10_000


# ---------------------------------------------------------------------- the second look
def _att(**kw):
    a = {"start": "s", "status": "unreachable", "ipopt": "Solve_Succeeded", "iterations": 20,
         "position_error": 0.01, "direction_error": 0.2, "stable": True, "forward": "solved",
         "extended_balls": 4, "insertion": 0.01, "magnet_clearance": 0.02, "bounds": []}
    return a | kw


def test_classify_miss_categories():
    """Each category from attempts built to have it; precedence as documented."""
    p, free = _all_free()
    goal, v = np.array([0.025, 0.0, 0.110]), ds.direction_of("front", 0.0)
    c = ds.classify_miss
    saddle = _att(position_error=2e-5, direction_error=1e-3, stable=False)
    assert c(p, goal, v, free, [_att(), saddle], None)["category"] == "saddle only"
    bound = _att(bounds=["insertion at its bound (0.05 m)"])
    r = c(p, goal, v, free, [bound, _att(position_error=0.02)], None)
    assert r["category"] == "bound active" and "insertion" in r["why"]
    assert r["closest_stable"]["position_error"] == 0.01
    it = _att(ipopt="Maximum_Iterations_Exceeded", forward="failed", stable=None)
    r = c(p, goal, v, free, [it, it], None)
    assert r["category"] == "iteration limit" and r["iteration_limit"] == 2
    assert c(p, goal, v, free, [_att(), it], None)["category"] == "local minimum"
    # the closed form's reach: a goal beside the straight tube near its base needs a fold no
    # tube bend reaches (every count's tube-tip place is off the reachable surface)
    far = np.array([0.09, 0.0, 0.02])
    r = c(p, far, ds.direction_of("side", 0.0), parse_free("tension,rotation,magnet-direction"), [saddle], None)
    ranked = rank_extensions(p, far, ds.direction_of("side", 0.0), parse_free("tension,rotation,magnet-direction"))
    assert min(x["residual"] for x in ranked) > ds.REACH_RESIDUAL
    assert r["category"] == "outside reach"


def test_second_look_starts_order_and_replacement(monkeypatch):
    """The second look's starts (stubbed solver): for an unmet front-view direction, first the
    mirror images of the solved directions next to its mirror direction, then the nearest
    solved neighbours' own inputs, then the ranked cold candidates beyond the search's;
    a solved start replaces the entry, an unsolved direction gets a category."""
    p, free = _all_free()
    K = 8
    goal = np.array([0.025, 0.0, 0.110])

    def entry(k, status):
        a = 2 * math.pi * k / K
        return {"plane": "front", "angle": a, "direction": ds.direction_of("front", a).tolist(), "status": status,
                "reason": None if status == "solved" else "x", "tendon_tensions": [float(k)],
                "base_rotation": 0.1 * k, "insertion": 0.001 * k, "extended_balls": 4,
                "magnet": {"position": [0.05, 0.01 * k, 0.15], "direction": [0.0, 1.0, 0.0]},
                "position_error": 0.0, "direction_error": 0.0, "start": "cold", "seconds": 1.0,
                "attempts": [_att(ipopt="Maximum_Iterations_Exceeded", forward="failed")]}

    solved = {0, 1, 5, 6, 7}  # unmet 2, 3, 4; mirror of 3 is 5 (its neighbours 4 unmet, 6 solved)
    entries = [entry(k, "solved" if k in solved else "unreachable") for k in range(K)]
    calls = []

    def fake_cold(problem, g, v, model, fr, hint):
        calls.append(hint)
        k = int(round(math.atan2(v[1], v[0]) / (2 * math.pi / K))) % K
        ok = k == 2 and len([h for h in calls if h is not None]) >= 1 and hint.get("tensions") == [1.0]
        out = {"status": "solved" if ok else "unreachable", "reason": None if ok else "stub",
               "tendon_tensions": [9.0], "base_rotation": 0.0, "insertion": 0.01, "extended_balls": 4,
               "magnet": {"position": [0.0, 0.0, 0.2], "direction": [0.0, 1.0, 0.0]},
               "magnet_clearance": 0.02, "tip": g.tolist(), "tip_direction": list(v),
               "position_error": 0.0 if ok else 0.02, "direction_error": 0.0, "stable": True, "family": "chain_up",
               "forward": {"status": "solved"}, "solver": {"status": "Solve_Succeeded", "iterations": 9},
               "free": sorted(fr), "goal": g.tolist(), "warnings": []}
        return out

    monkeypatch.setattr(ds, "_cold", fake_cold)
    reports = ds.second_look(p, goal, entries, "sequential", free, max_cold=2, extra_cold=1)
    assert len(reports) == 3
    # direction 2: mirror sources next to its mirror 6: 5 and 7 (mirrored), then neighbour 1 (its own
    # inputs, tension 1.0) -> solved by the stub
    k2 = [h for h in calls[:3]]
    mirrors = [ds.mirror_inputs(p, entries[j]) for j in (5, 7)]
    assert k2[0]["phi"] == pytest.approx(mirrors[0]["phi"]) and k2[0]["magnet_position"][1] == -0.05
    assert k2[1]["phi"] == pytest.approx(mirrors[1]["phi"])
    assert k2[2]["tensions"] == [1.0]
    assert entries[2]["status"] == "solved" and entries[2]["second_look"]["met"] is True
    assert "inputs of 45.0 deg" in entries[2]["start"]
    assert entries[2]["tendon_tensions"] == [9.0]
    # directions 3 and 4: every start unsolved; classified (converged, stable, away: a local minimum)
    for k in (3, 4):
        sl = entries[k]["second_look"]
        assert sl["met"] is False and sl["category"] == "local minimum"
        assert sl["attempts"] and sl["attempts"][-1]["start"].startswith("second look: cold rank 3")


def _all_free():
    """problems/dexterity.toml and every IK input free (the magnet placed too): the set-up of
    the stubbed-solver circle and second-look tests."""
    return load_problem(PROBLEMS / "dexterity.toml"), parse_free(ALL + ",magnet-position")


def _front_index(v, K: int) -> int:
    """The index k of a front-plane direction v = (cos a, sin a, 0), a = 2 pi k / K."""
    return int(round(math.atan2(v[1], v[0]) * K / (2 * math.pi))) % K


def _stub_attempt(v, status, stable, start, free, tension: float = 1.0, position_error: float = 0.0) -> dict:
    """An IK attempt as `dexterity_search.solve_direction` returns it, for the stubbed-solver
    tests of the circle search (converged IK point, forward re-solve solved; met or a saddle)."""
    from types import SimpleNamespace

    return {"status": status, "reason": None if status == "solved" else "saddle",
            "forward": {"status": "solved", "stable": stable}, "_rep": SimpleNamespace(success=True),
            "direction": list(v), "extended_balls": 4, "position_error": position_error, "direction_error": 0.0,
            "start": start, "tendon_tensions": [tension], "base_rotation": 0.0, "insertion": 0.01,
            "magnet": {"position": [0.05, 0.0, 0.2], "direction": [0.0, 1.0, 0.0]}, "magnet_clearance": 0.02,
            "tip": [0.025, 0.0, 0.11], "tip_direction": list(v), "stable": stable, "family": "chain_up",
            "warnings": [], "solver": {"status": "Solve_Succeeded", "iterations": 5}, "free": sorted(free),
            "goal": [0.025, 0.0, 0.11]}


def test_circle_continues_through_a_saddle_before_any_cold_start(monkeypatch):
    """The circle's first sweep continues from the previous direction's converged IK point
    even when that point was not met (a saddle): a family may pass through unstable poses and
    become stable again, and a continuation step costs a fraction of a cold start. Stubbed
    solver: 0 deg is met cold, 60 deg only at a saddle, 120..300 deg by continuation; the
    cold starts go to 0 deg first and to 60 deg only after every continuation (not to 120)."""

    p, free = _all_free()
    K = 6
    calls = []

    def out_for(v, status, stable, src):
        return _stub_attempt(v, status, stable, src, free)

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        kind = "continuation" if neighbours else ("hint" if hints else "cold")
        calls.append((k, kind))
        if k == 1:  # only a saddle, from anywhere
            return out_for(v, "unreachable", False, kind), [(0.0, out_for(v, "unreachable", False, kind))]
        if kind == "cold" and k != 0:
            return out_for(v, "unreachable", True, kind) | {"position_error": 0.01}, []
        return out_for(v, "solved", True, kind), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    entries = ds.solve_circle(p, [0.025, 0.0, 0.110], "front", K, "sequential", free)
    assert [e["status"] for e in entries] == ["solved", "unreachable"] + ["solved"] * 4
    assert calls[:K] == [(0, "cold")] + [(k, "continuation") for k in range(1, K)]
    assert (2, "cold") not in calls
    assert calls.index((1, "cold")) > K
    # with the cold-start budget spent at once, 60 deg gets no cold start and says so
    calls.clear()
    entries = ds.solve_circle(p, [0.025, 0.0, 0.110], "front", K, "sequential", free, cold_budget=0.0)
    assert (1, "cold") not in calls and calls[0] == (0, "cold")
    assert entries[1]["status"] == "unreachable" and "budget 0 s spent" in entries[1]["reason"]


@pytest.mark.parametrize("from_closest", [False, True])
def test_circle_does_not_continue_from_a_closest_pose(monkeypatch, from_closest):
    """`dexterity_search.CLOSEST_POSE_CONTINUATION` (off): an unmet direction whose IK point
    does not meet its goal (a closest pose: the family ended before it) is no start for its
    neighbours' continuation, unlike a saddle; the neighbours are reached from the other side.
    Stubbed solver: 0 deg met cold, 60 deg a closest pose from anywhere, every other direction
    met by continuation from a met neighbour and a closest pose when cold."""
    p, free = _all_free()
    K = 6
    starts = []  # (direction, whether a start point is a closest pose)
    monkeypatch.setattr(ds, "CLOSEST_POSE_CONTINUATION", from_closest)

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        starts.extend((k, nb["_rep"].closest) for nb in neighbours)
        kind = "continuation" if neighbours else ("hint" if hints else "cold")
        met = (k == 0 and kind == "cold") or (k != 1 and kind == "continuation")
        out = _stub_attempt(v, "solved" if met else "unreachable", True, kind, free, 1.0, 0.0 if met else 0.01)
        out["_rep"].closest = not met
        out["_ik_met"] = met
        return out, [(0.0, out)] if neighbours else []

    monkeypatch.setattr(ds, "solve_direction", fake)
    entries = ds.solve_circle(p, [0.025, 0.0, 0.110], "front", K, "sequential", free, mirrors=False)
    assert [e["status"] for e in entries] == ["solved", "unreachable"] + ["solved"] * (K - 2)
    assert any(closest for _, closest in starts) == from_closest
    assert (2, from_closest) in starts  # 120 deg reached by continuation all the same (from 180 deg without)


def test_circle_never_repeats_a_continuation_from_the_same_ik_point(monkeypatch):
    """A warm IK from the same IK point to the same goal is deterministic, so the circle's
    sweeps (forwards, backwards, forwards again, the spreads from new solutions) try each
    (direction, start point) pair once. Stubbed solver: only 0 deg is met, every other
    direction converges to a saddle from anywhere (a fresh IK point each time); recorded: the
    start points handed to every continuation (kept alive, so their ids stay theirs)."""

    p, free = _all_free()
    K = 6
    pairs, alive = [], []

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        for nb in neighbours:
            pairs.append((k, id(nb["_rep"])))
            alive.append(nb["_rep"])
        kind = "continuation" if neighbours else ("hint" if hints else "cold")
        met = k == 0 and kind == "cold"
        out = _stub_attempt(v, "solved" if met else "unreachable", met, kind, free)
        return out, [(0.0, out)] if neighbours else []

    monkeypatch.setattr(ds, "solve_direction", fake)
    entries = ds.solve_circle(p, [0.025, 0.0, 0.110], "front", K, "sequential", free, mirrors=False,
                              cold_directions=1)
    assert [e["status"] for e in entries] == ["solved"] + ["unreachable"] * (K - 1)
    assert pairs, "the circle continued from its met direction"
    assert len(pairs) == len(set(pairs)), "a continuation was repeated from the same IK point"
    # every direction was still continued into from both neighbours' points (nothing skipped
    # that had not been tried)
    assert {k for k, _ in pairs} == set(range(1, K))


def test_neighbouring_circle_starts_stand_in_for_cold_starts(monkeypatch):
    """``neighbour_entries`` (the workspace's continuation in r): the entry at the same angle
    of a finished circle is tried where a ranked cold start would be, once per direction:
    the first direction starts from it (no ranked cold start), directions met by continuation
    never use it, and an unmet gap's middle tries it before its ranked cold start. Stubbed
    solver: 0..120 deg met (from the neighbour's start or by continuation), 180-300 deg only
    saddles from anywhere."""

    p, free = _all_free()
    K = 6
    calls = []

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        labels = [h["label"] for h in hints]
        kind = "continuation" if neighbours else (labels[0] if labels else "cold")
        calls.append((k, kind, max_cold))
        met = k in (0, 1, 2)
        return _stub_attempt(v, "solved" if met else "unreachable", met, kind, free), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    near = [_stub_attempt(ds.direction_of("front", 2 * math.pi * k / K), "solved", True, "cold", free)
            | {"plane": "front", "angle": 2 * math.pi * k / K} for k in range(K)]
    entries = ds.solve_circle(p, [0.025, 0.0, 0.110], "front", K, "sequential", free, mirrors=False,
                              neighbour_entries=near)
    assert [e["status"] for e in entries] == ["solved"] * 3 + ["unreachable"] * 3
    assert calls[0] == (0, "neighbouring circle (met)", 0)  # not a ranked cold start
    assert entries[0]["start"] == "neighbouring circle (met)"
    used = [k for k, kind, _ in calls if kind.startswith(ds.NEIGHBOUR)]
    assert len(used) == len(set(used)) and 1 not in used and 2 not in used
    # the unmet gap's middle (240 deg) gets the neighbour's start, then its ranked cold start
    i = calls.index((4, "neighbouring circle (met)", 0))
    assert (4, "cold", 2) in calls[i + 1:]
    with pytest.raises(ProblemError, match="neighbour_entries"):
        ds.solve_circle(p, [0.025, 0.0, 0.110], "front", K, "sequential", free, neighbour_entries=near[:3])


# ---------------------------------------------------------------------- coupled circles seeded from the sequential one
def test_seed_hint_takes_a_sequential_entrys_inputs():
    """A met entry's inputs (and an unmet one's closest pose) become the coupled start, labelled;
    an entry no start reached (no pose) gives none."""
    p = load_problem(PROBLEMS / "dexterity.toml")
    e = {"status": "solved", "start": "cold", "tip": [0.025, 0.0, 0.11], "tendon_tensions": [2.5],
         "base_rotation": 0.4, "insertion": 0.012, "extended_balls": 3,
         "magnet": {"position": [0.06, -0.01, 0.12], "direction": [1.0, 0.0, 0.0]}}
    h = ds.seed_hint(p, e)
    assert h == {"tensions": [2.5], "phi": 0.4, "insertion": 0.012, "extended_balls": 3,
                 "magnet_position": [0.06, -0.01, 0.12], "magnet_direction": [1.0, 0.0, 0.0],
                 "label": "sequential seed (met)"}
    assert ds.seed_hint(p, e | {"status": "unreachable"})["label"] == "sequential seed (unmet: its closest pose)"
    assert ds.seed_hint(p, ds._not_tried(p, [1.0, 0.0, 0.0])) is None


def test_coupled_circle_is_seeded_from_the_sequential_circle(monkeypatch):
    """Stubbed solver, K = 4: the sequential circle is solved first (same options); each coupled
    direction gets its seed entry's inputs as a hint after the continuation and before any
    ranked cold start; no ranked coupled cold start is tried where a seed exists (unless
    seed_cold); the entries carry the seed and the summary its met count; seed_model=None and
    the sequential model itself are not seeded."""

    p, free = _all_free()
    K = 4
    calls = []

    def out_for(v, status, stable, start, tension):
        return _stub_attempt(v, status, stable, start, free, tension, 0.0 if status == "solved" else 0.01)

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = int(round(math.degrees(math.atan2(v[1], v[0])) / 90.0)) % K
        calls.append((model, k, "continuation" if neighbours else "", [h.get("label") for h in hints], max_cold))
        if model == "sequential":  # every direction met, 180 deg only cold; tension = 1 + k marks the seed
            ok = k != 2 or max_cold > 0
            return out_for(v, "solved" if ok else "unreachable", True, "seq", 1.0 + k), []
        seeded = [h for h in hints if h.get("label", "").startswith(ds.SEEDED)]
        if seeded and k in (0, 2):  # the coupled IK meets 0 and 180 deg from their seeds only
            assert seeded[0]["tensions"] == [1.0 + k]
            return out_for(v, "solved", True, seeded[0]["label"], 9.0), []
        return out_for(v, "unreachable", False, "x", 9.0), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    target = [0.025, 0.0, 0.110]
    entries = ds.solve_circle(p, target, "front", K, "coupled", free, seed_stride=1)
    seq = [c for c in calls if c[0] == "sequential"]
    cpl = [c for c in calls if c[0] == "coupled"]
    assert calls.index(cpl[0]) > calls.index(seq[-1])  # the seed circle first
    first = cpl[:K]  # sweep 1: direction k with its seed hint; never a ranked cold start
    assert [c[1] for c in first] == list(range(K))
    assert all(c[3] == ["sequential seed (met)"] and c[4] == 0 for c in first)
    assert first[0][2] == "" and all(c[2] == "continuation" for c in first[1:])
    assert not any(c[4] > 0 for c in cpl)
    assert [e["status"] for e in entries] == ["solved", "unreachable", "solved", "unreachable"]
    assert entries[0]["start"] == entries[2]["start"] == "sequential seed (met)"
    assert all(e["seed"]["model"] == "sequential" and e["seed"]["status"] == "solved" for e in entries)
    assert "ranked cold starts not tried: seeded" in entries[1]["reason"]
    s = ds.circle_summary(entries)
    assert s["met"] == 2 and s["seed_met"] == K
    # seed_cold: the ranked coupled cold starts follow at the unmet directions
    calls.clear()
    ds.solve_circle(p, target, "front", K, "coupled", free, seed_cold=True)
    assert {c[1] for c in calls if c[0] == "coupled" and c[4] > 0} == {1, 3}
    # no seed: no sequential solve, no seed hint, the ranked cold start at the first direction
    calls.clear()
    plain = ds.solve_circle(p, target, "front", K, "coupled", free, seed_model=None)
    assert all(c[0] == "coupled" and not c[3] for c in calls) and calls[0][4] > 0
    assert all(e["seed"] is None for e in plain) and "seed_met" not in ds.circle_summary(plain)
    calls.clear()
    ds.solve_circle(p, target, "front", K, "sequential", free)
    assert all(c[0] == "sequential" for c in calls)
    with pytest.raises(ProblemError, match="seed_model"):
        ds.solve_circle(p, target, "front", K, "coupled", free, seed_model="closed-form")


def test_an_unmet_sequential_seed_is_not_tried_on_the_coupled_model(monkeypatch):
    """Stubbed solver, K = 4: the sequential circle meets 0 and 90 deg and ends at a closest
    pose (a saddle 5 mm off) at 180 and 270 deg. By default (`ds.SEED_UNMET` False) the coupled
    search starts 180 and 270 deg only by continuation from their coupled neighbours (and the
    mirror images), never from those unmet seeds and never by a ranked coupled cold start;
    their entries say why. ``seed_unmet=True`` tries the unmet seeds as before."""

    p, free = _all_free()
    K = 4
    seeded_at, cold = [], []

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        if model == "sequential":
            ok = k in (0, 1)
            return _stub_attempt(v, "solved" if ok else "unreachable", ok, "seq", free, 1.0 + k,
                                 0.0 if ok else 0.005), []
        if max_cold > 0:
            cold.append(k)
        seeded = [h for h in hints if h.get("label", "").startswith(ds.SEEDED)]
        seeded_at.extend([k] * len(seeded))
        ok = k in (0, 1) and bool(seeded or neighbours)
        return _stub_attempt(v, "solved" if ok else "unreachable", ok, "cpl", free, 9.0, 0.0 if ok else 0.01), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    target = [0.025, 0.0, 0.110]
    assert ds.SEED_UNMET is False
    entries = ds.solve_circle(p, target, "front", K, "coupled", free, seed_stride=1)
    assert [e["status"] for e in entries] == ["solved", "solved", "unreachable", "unreachable"]
    assert set(seeded_at) <= {0, 1} and not cold
    for e in entries[2:]:
        assert "its sequential seed did not meet the goal" in e["reason"]
        assert e["seed"]["status"] == "unreachable"
    seeded_at.clear()
    ds.solve_circle(p, target, "front", K, "coupled", free, seed_stride=1, seed_unmet=True)
    assert {2, 3} <= set(seeded_at) and not cold


@pytest.mark.parametrize("only_from_seed", [(), (1,)])
def test_seeds_at_every_third_direction_first_the_rest_after_the_sweeps(monkeypatch, only_from_seed):
    """Stubbed solver, K = 6, every sequential seed met; the coupled IK meets 90 deg (k = 3)
    from its seed and any direction by continuation from a met neighbour, except the
    directions in ``only_from_seed``, met from their own seed only. With `ds.SEED_STRIDE` 3
    the first sweep tries the seeds at k = 0 and 3 alone, continuation carries the circle
    both ways, and a direction still unmet after the sweeps gets its seed then; every
    direction ends met. With seed_stride=1 every direction up to the first met one spends its
    seed in the first sweep."""

    p, free = _all_free()
    K = 6
    seeded_at, met = [], set()

    def out_for(v, status):
        return _stub_attempt(v, status, True, "stub", free, 1.0, 0.0 if status == "solved" else 0.01)

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = int(round(math.degrees(math.atan2(v[1], v[0])) / 60.0)) % K
        if model == "sequential":
            return out_for(v, "solved"), []
        assert max_cold == 0  # seeded: never a ranked coupled cold start
        seeded = [h for h in hints if h.get("label", "").startswith(ds.SEEDED)]
        from_met = any(int(round(nb["angle"] / (2 * math.pi / K))) % K in met for nb in neighbours)
        ok = from_met and k not in only_from_seed  # the continuation first, as solve_direction does
        if not ok and seeded:
            seeded_at.append(k)
            ok = k in (3, *only_from_seed)
        if ok:
            met.add(k)
        return out_for(v, "solved" if ok else "unreachable"), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    target = [0.025, 0.0, 0.110]
    entries = ds.solve_circle(p, target, "front", K, "coupled", free, mirrors=False)
    assert ds.SEED_STRIDE == 3
    assert all(e["status"] == "solved" for e in entries)
    assert seeded_at == [0, 3, *only_from_seed]
    seeded_at.clear()
    met.clear()
    entries = ds.solve_circle(p, target, "front", K, "coupled", free, mirrors=False, seed_stride=1)
    assert all(e["status"] == "solved" for e in entries)
    assert seeded_at == ([0, 1] if only_from_seed else [0, 1, 2, 3])  # up to the first met seed
    with pytest.raises(ProblemError, match="seed_stride"):
        ds.solve_circle(p, target, "front", K, "coupled", free, seed_stride=0)


@pytest.mark.slow
@LONG  # 6 minutes: beyond the suite's 8-minute budget; HYBRID_CASADI_LONG_TESTS=1 runs it
def test_coupled_circle_seeded_meets_at_least_as_many_and_round_trips():
    """problems/dexterity.toml (every input free, exact field) on 8 intervals, K = 4 front-view
    directions, one ranked cold candidate and the cold-start budget spent after the first
    direction (both runs alike): the coupled circle seeded from the sequential one meets at
    least as many directions as without the seed, and at least one; the seeded starts are
    labelled; every met entry is stable within 0.1 mm / 0.5 deg with the clearance held, and
    an independent cold coupled forward solve at its reported inputs reproduces the tip
    (6 min on this machine, 2026-12-15)."""
    p = load_problem(PROBLEMS / "dexterity.toml")
    p = replace(p, solver=replace(p.solver, nodes=8))
    free = ALL + ",magnet-position"
    target = [0.025, 0.0, 0.110]
    opts = {"max_cold": 1, "cold_budget": 0.0}
    seeded = ds.solve_circle(p, target, "front", 4, "coupled", free, **opts)
    plain = ds.solve_circle(p, target, "front", 4, "coupled", free, seed_model=None, **opts)
    met = [e for e in seeded if e["status"] == "solved"]
    n_plain = sum(e["status"] == "solved" for e in plain)
    assert len(met) >= max(1, n_plain), ([e["reason"] for e in seeded], n_plain)
    assert all(e["seed"]["model"] == "sequential" for e in seeded)
    assert any(e["start"].startswith(ds.SEEDED) for e in met)
    goal = np.asarray(target)
    for e in met:
        assert e["position_error"] < POS_TOL and e["direction_error"] < DIR_TOL and e["stable"] is True
        assert e["magnet_clearance"] >= p.ik.magnet_clearance - 1e-6
        f = forward_result(with_inputs(p, e["tendon_tensions"], e["base_rotation"], e["magnet"]["direction"],
                                       e["magnet"]["position"], e["insertion"], e["extended_balls"]), "coupled")
        assert f["status"] == "solved" and f["stable"] is True, (e["angle"], f.get("reason"))
        assert np.linalg.norm(np.asarray(f["tip"]) - goal) < POS_TOL
        tip_dir = np.asarray(f["tip_direction"])
        assert math.acos(float(np.clip(tip_dir @ np.asarray(e["direction"]), -1, 1))) < DIR_TOL


def test_cold_directions_bounds_the_ranked_cold_starts_of_a_circle(monkeypatch):
    """``cold_directions`` (the workspace's ``--cold-directions``) caps how many directions of
    a circle get ranked cold starts, whatever the machine's speed: stubbed solver in which every
    direction but 0 deg is only ever a saddle, so each one asks for a cold start; with no cap
    all K get one, with a cap of 2 exactly two do and the rest say why they got none."""

    p, free = _all_free()
    K = 6
    calls = []

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        kind = "continuation" if neighbours else ("hint" if hints else "cold")
        calls.append((k, kind))
        met = k == 0
        return _stub_attempt(v, "solved" if met else "unreachable", met, kind, free), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    target = [0.025, 0.0, 0.110]
    ds.solve_circle(p, target, "front", K, "sequential", free, mirrors=False)
    assert sorted(k for k, kind in calls if kind == "cold") == list(range(K))
    calls.clear()
    entries = ds.solve_circle(p, target, "front", K, "sequential", free, mirrors=False, cold_directions=2)
    cold = [k for k, kind in calls if kind == "cold"]
    assert len(cold) == 2 and cold[0] == 0
    skipped = [e for k, e in enumerate(entries) if k not in cold]
    assert skipped and all("cold starts skipped: 2 cold directions tried" in e["reason"] for e in skipped)
    with pytest.raises(ProblemError, match="cold-directions"):
        ds.solve_circle(p, target, "front", K, "sequential", free, cold_directions=0)


# ---------------------------------------------------------------------- the fill pass (walked targets)
def test_goal_walk_reaches_a_nearby_goal_built_reachable():
    """`solve_ik(from_rep, from_dir, from_goal)`: a solution at goal A, walked (1 mm steps,
    direction turned together) to goal B, meets B; A and B are forward solves of two input
    sets 0.8 N of tension apart (reachable by construction), and the found inputs, solved
    forward independently, give B and its direction."""
    p = load_problem(PAPER, ["solver.nodes=10"])
    free = ikmod.parse_free(None)
    goals = []
    for t in (3.0, 3.8):
        f = forward_result(with_inputs(p, [t], 0.3, (0.0, 0.8, 0.6)), "sequential")
        assert f["status"] == "solved" and f["stable"]
        goals.append((np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
    (ga, va), (gb, vb) = goals
    assert 2e-3 < np.linalg.norm(gb - ga) < 1e-2  # a walk of several steps
    first = ikmod._attempt(p, ga, va, "sequential", free, False, 0)
    assert first["status"] == "solved"
    steps = []
    real = ikmod.IKModel.anchored

    def count(self, pk, x, *a, **k):
        steps.append(np.array(pk[self.par.slice("ik_goal")]))
        return real(self, pk, x, *a, **k)

    ikmod.IKModel.anchored = count
    try:
        out = ikmod._attempt(p, gb, vb, "sequential", free, False, 0, from_rep=first["_rep"], from_dir=va,
                             from_goal=ga)
    finally:
        ikmod.IKModel.anchored = real
    assert out["status"] == "solved", out["reason"]
    assert len(steps) == math.ceil(np.linalg.norm(gb - ga) / ikmod.GOAL_STEP)
    assert np.max(np.linalg.norm(np.diff(np.array([ga] + steps), axis=0), axis=1)) <= ikmod.GOAL_STEP + 1e-12
    f = forward_result(with_inputs(p, out["tendon_tensions"], out["base_rotation"], out["magnet"]["direction"]),
                       "sequential")
    assert np.linalg.norm(np.asarray(f["tip"]) - gb) < POS_TOL
    assert math.acos(float(np.clip(np.asarray(f["tip_direction"]) @ vb, -1, 1))) < DIR_TOL


def test_fill_circle_walks_neighbours_and_spreads(monkeypatch):
    """`fill_circle` (stubbed solver, K = 6): direction 1 is met by walking the neighbouring
    circle's solution (rebuilt at that circle's target, then walked to this one) and continued
    to 2, where the next step (to 3) fails and that side ends; 5 walks from the second
    neighbour (the first one does not meet it there); 4 is unmet in both neighbours and keeps
    its entry; 0 was met and is not touched."""
    p, free = _all_free()
    K, here, near, far = 6, [0.03, 0.0, 0.11], [0.02, 0.0, 0.11], [0.04, 0.0, 0.11]
    calls = []

    def entry(k, status):
        return {"angle": 2 * math.pi * k / K, "status": status, "seconds": 1.0, "attempts": [],
                "tendon_tensions": [1.0], "base_rotation": 0.0, "insertion": 0.01, "extended_balls": 4,
                "magnet": {"position": [0.05, 0.0, 0.2], "direction": [0.0, 1.0, 0.0]}, "start": "cold",
                "tip": [0.0, 0.0, 0.1], "reason": None if status == "solved" else "x"}

    mine = [entry(0, "solved")] + [entry(k, "unreachable") for k in range(1, K)]
    first = [entry(k, "solved" if k == 1 else "unreachable") for k in range(K)]
    second = [entry(k, "solved" if k in (1, 5) else "unreachable") for k in range(K)]

    def fake(problem, goal, v, model, fr, hints=(), neighbours=(), max_cold=2):
        k = _front_index(v, K)
        at = tuple(np.round(goal, 4))
        kind = "rebuild" if hints else ("walk" if neighbours and neighbours[0].get("walk_from") is not None
                                       else "continuation")
        calls.append((k, kind, at))
        ok = (kind == "rebuild" or (kind == "walk" and at == tuple(here))
              or (kind == "continuation" and k == 2))
        return _stub_attempt(v, "solved" if ok else "unreachable", True, kind, free), []

    monkeypatch.setattr(ds, "solve_direction", fake)
    out, report = ds.fill_circle(p, here, "front", mine, [(near, first), (far, second)], "sequential", free)
    assert [e["status"] for e in out] == ["solved", "solved", "solved", "unreachable", "unreachable", "solved"]
    assert out[0] is mine[0] and out[4] is mine[4]
    assert report["filled"] == pytest.approx([2 * math.pi * k / K for k in (1, 5)])
    assert report["spread"] == pytest.approx([2 * math.pi * 2 / K])
    assert (1, "rebuild", tuple(near)) in calls and (1, "walk", tuple(here)) in calls
    assert (3, "continuation", tuple(here)) in calls and (4, "walk", tuple(here)) not in calls
    assert (5, "rebuild", tuple(far)) in calls and (5, "rebuild", tuple(near)) not in calls
    assert report["tried"] == 2


def test_a_target_beyond_reach_is_a_circle_of_unreachable_directions():
    """A map's circle at a target farther from every base than tube + longest chain (the
    paper's robot without insertion at r = 76 mm, z = 110 mm: 0.1338 m > 0.1333 m) is K
    unreachable directions with that reason and no solve (it was a failed task); a target in
    reach is left to the search (None)."""
    p = load_problem(PROBLEMS / "dexterity.toml")
    free = "tension,rotation,magnet-direction,magnet-position,extension"
    far = [0.0761106, 0.0, 0.110]
    base = np.asarray(p.tube.base_position)
    reach = p.tube.length + p.ik.extended_balls_max * p.chain.ball_diameter
    assert np.linalg.norm(np.asarray(far) - base) > reach * (1 + 1e-3) + POS_TOL  # the independent check
    entries = ds.beyond_reach_circle(p, far, "side", 4, "sequential", free)
    assert [e["status"] for e in entries] == ["unreachable"] * 4
    assert all("farther than the robot reaches" in e["reason"] for e in entries)
    assert [e["angle"] for e in entries] == pytest.approx([0, math.pi / 2, math.pi, 3 * math.pi / 2])
    assert ds.beyond_reach_circle(p, far, "side", 4, "sequential", free + ",insertion") is None


def test_a_continuation_from_a_met_entry_is_not_a_goal_walk(monkeypatch):
    """A circle's continuation starts from its met entries, which carry their own "goal":
    that is no walk (``from_goal`` None, label "continuation from ... deg"); only a
    neighbour with "walk_from" (the fill pass) is walked from that target."""
    p, free = _all_free()
    seen = []

    def fake(problem, goal, v, model, fr, warm, start, hint=None, from_rep=None, from_dir=None, from_goal=None):
        seen.append(from_goal)
        return _stub_attempt(v, "solved", True, "x", free)

    monkeypatch.setattr(ikmod, "_attempt", fake)
    v = ds.direction_of("front", 0.0)
    nb = _stub_attempt(v, "solved", True, "cold", free) | {"angle": math.radians(15.0)}
    out, _ = ds.solve_direction(p, [0.025, 0.0, 0.11], v, "sequential", free, neighbours=[nb], max_cold=0)
    assert seen == [None] and out["start"] == "continuation from 15.0 deg"
    out, _ = ds.solve_direction(p, [0.025, 0.0, 0.11], v, "sequential", free,
                                neighbours=[nb | {"walk_from": [0.015, 0.0, 0.11]}], max_cold=0)
    assert seen[-1] == [0.015, 0.0, 0.11] and out["start"] == f"{ds.WALKED} (15.0, 0.0, 110.0) mm"
