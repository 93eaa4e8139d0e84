"""Inverse kinematics on the mechanics model (hybrid_casadi/ik.py, docs/interface.md `ik`).

Goals are made reachable by construction: random inputs (tendon tension, base rotation,
magnet direction, and for magnet placement the magnet's position) are solved forward, and
the forward tip and last-link direction become the IK goal. The IK must then reproduce
that goal (checked on its own forward re-solve, `position_error` / `direction_error`)
with a stable equilibrium. Goals outside the workspace must never come back "solved".
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from helpers import PROBLEMS, run_cli

from hybrid_casadi.ik import ik_result, with_inputs
from hybrid_casadi.problem import load_problem
from hybrid_casadi.statics import forward_result

PAPER = PROBLEMS / "paper.toml"

POS_TOL = 1e-4  # m
DIR_TOL = math.radians(0.5)
SEED = 20240611


@pytest.fixture(scope="module")
def problem():
    p = load_problem(PAPER)
    return replace(p, solver=replace(p.solver, nodes=20))


def reachable_goals(problem, model, count, seed=SEED, place_magnet=False):
    """`count` (inputs, goal, direction) from stable forward solves of seeded random inputs:
    tension U[0, 12] N, phi U[-pi, pi], magnet direction uniform on the sphere and, with
    `place_magnet`, the magnet 0.12 to 0.20 m from the tube's straight tip, ahead of it."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(4 * count):
        t = float(rng.uniform(0.0, 12.0))
        phi = float(rng.uniform(-math.pi, math.pi))
        m = rng.normal(size=3)
        m /= np.linalg.norm(m)
        pos = None
        if place_magnet:
            u = rng.normal(size=3)
            u[2] = abs(u[2]) + 1.0  # in front of the tube (+z)
            u /= np.linalg.norm(u)
            pos = np.array([0.0, 0.0, problem.tube.length]) + rng.uniform(0.12, 0.20) * u
        q = with_inputs(problem, [t], phi, m, pos)
        f = forward_result(q, model)
        if f["status"] != "solved" or not f["stable"]:
            continue
        out.append(({"tension": t, "phi": phi, "magnet_direction": m.tolist(),
                     "magnet_position": None if pos is None else pos.tolist()},
                    np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
        if len(out) == count:
            return out
    raise AssertionError(f"only {len(out)} stable forward solves out of {4 * count} draws")


def _check_round_trips(problem, model, goals, place_magnet=False, warm=False, region=None):
    """Run the IK along the goal set; collect every failure into one message."""
    bad = []
    for k, (inputs, goal, v) in enumerate(goals):
        r = ik_result(problem, goal, v, model=model, place_magnet=place_magnet, warm=warm)
        problems = []
        if r["status"] != "solved":
            problems.append(f"status {r['status']} ({r['reason']})")
        if not r["position_error"] < POS_TOL:
            problems.append(f"position error {1e3 * r['position_error']:.4f} mm")
        if not r["direction_error"] < DIR_TOL:
            problems.append(f"direction error {math.degrees(r['direction_error']):.3f} deg")
        if r["stable"] is not True:
            problems.append(f"stable {r['stable']}")
        # the reported errors are those of the reported forward object
        assert np.linalg.norm(np.asarray(r["forward"]["tip"]) - goal) == pytest.approx(
            r["position_error"], abs=1e-12)
        assert 0 <= r["tendon_tensions"][0] <= problem.ik.max_tension + 1e-9
        assert np.linalg.norm(r["magnet"]["direction"]) == pytest.approx(1.0, abs=1e-9)
        if region is not None:
            problems += region(r, goal)
        if problems:
            bad.append(f"goal {k} {np.round(goal, 5).tolist()} dir {np.round(v, 4).tolist()} "
                       f"from inputs {inputs}: " + "; ".join(problems))
    assert not bad, f"{len(bad)}/{len(goals)} reachable goals not reproduced:\n" + "\n".join(bad)


# ---------------------------------------------------------------------- round trips
def test_round_trip_sequential(problem):
    _check_round_trips(problem, "sequential", reachable_goals(problem, "sequential", 20))


def test_round_trip_coupled(problem):
    _check_round_trips(problem, "coupled", reachable_goals(problem, "coupled", 8))


@pytest.mark.slow
def test_round_trip_coupled_full(problem):
    _check_round_trips(problem, "coupled", reachable_goals(problem, "coupled", 20, seed=SEED + 1))


def _placement_problem(problem):
    """The paper problem with a keep-out half-space: the magnet stays beyond z = 0.12 m."""
    ik = replace(problem.ik, keepout_normal=(0.0, 0.0, 1.0), keepout_point=(0.0, 0.0, 0.12),
                 magnet_min_distance=0.05, magnet_max_distance=0.30)
    return replace(problem, ik=ik)


def _in_region(ik):
    def check(r, goal):
        p_m = np.asarray(r["magnet"]["position"])
        d = np.linalg.norm(p_m - goal)
        out = []
        if not ik.magnet_min_distance - 1e-6 <= d <= ik.magnet_max_distance + 1e-6:
            out.append(f"magnet {d:.4f} m from the goal, outside "
                       f"[{ik.magnet_min_distance}, {ik.magnet_max_distance}]")
        side = float((p_m - np.asarray(ik.keepout_point)) @ np.asarray(ik.keepout_normal))
        if side < -1e-6:
            out.append(f"magnet in the keep-out half-space ({side:.4f} m)")
        return out
    return check


@pytest.mark.slow  # 30 s: the quick subset (-m "not slow") stays under 3 minutes; the full suite runs it
def test_round_trip_place_magnet(problem):
    pp = _placement_problem(problem)
    goals = reachable_goals(pp, "sequential", 3, seed=SEED + 2, place_magnet=True)
    _check_round_trips(pp, "sequential", goals, place_magnet=True, region=_in_region(pp.ik))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_round_trip_place_magnet_more(problem, model):
    """12 seeded reachable placed-magnet goals per model. (Coupled: goal 5 of the 12 was met only
    at a saddle from every start, a known regression from the body-aware keep-out until the
    placed magnet was released warm from its held solve, `ik.RELEASE_WARM`, 2026-12-21.)"""
    pp = _placement_problem(problem)
    goals = reachable_goals(pp, model, 12, seed=SEED + 3, place_magnet=True)
    _check_round_trips(pp, model, goals, place_magnet=True, region=_in_region(pp.ik))


# ---------------------------------------------------------------------- unreachable
@pytest.mark.parametrize("goal, direction", [
    ((0.5, 0.0, 0.1), (1.0, 0.0, 0.0)),      # 0.5 m off the axis
    pytest.param((0.0, 0.0, -0.05), (0.0, 0.0, -1.0), marks=pytest.mark.slow),  # behind the base
])
def test_unreachable_goal_not_solved(problem, goal, direction):
    r = ik_result(problem, goal, direction, model="sequential")
    assert r["status"] in ("unreachable", "failed")
    assert r["reason"]
    assert r["position_error"] > 0.01
    assert "closest" in r


@pytest.mark.parametrize("field", ["dipole", "exact"])
def test_field_rows_multipliers_tell_a_met_goal_from_a_closest_pose(problem, field):
    """A met goal and a closest pose of the IK (``_ik_met``: `dexterity_search`'s continuation
    starts). The field rows' multipliers are the objective's sensitivity to the chain's
    equilibrium: they vanish where the goal is met (only the small tension term is left) and are large at a
    closest pose, where the lean Hessian (`ik.LEAN_WARM_HESSIAN`) is then far from the exact
    one. `ik.LEAN_START_MULTIPLIER` must lie well between the two (it picks the warm steps'
    Hessian from the start's multipliers)."""
    from hybrid_casadi import ik as ikmod

    prob = replace(problem, magnet=replace(problem.magnet, field=field))
    (_, goal, v), = reachable_goals(prob, "sequential", 1, seed=SEED + 3)
    turned = np.array([v[0], v[1], v[2] - 1.5])  # the same tip, a direction the inputs cannot give
    turned /= np.linalg.norm(turned)
    sizes = {}
    for label, d in (("met", v), ("closest", turned)):
        ikm, rep, inputs, p, _, sol = ikmod.solve_ik(prob, goal, d, "sequential")
        r = ikmod.attempt_result(prob, goal, d, "sequential", ikmod.parse_free(), ikm, rep, inputs, p, sol)
        assert ikmod.converged_point(rep), label
        assert (r["status"] == "solved") == (label == "met"), (label, r["reason"])
        assert r["_ik_met"] == (label == "met")  # the IK's own point meets the goal (or not)
        lam = np.asarray(rep.lam_g)
        sizes[label] = float(np.max(np.abs(lam[ikm.nlp.lean_rows])))
        h_exact = np.array(ikm.nlp.solver.get_function("nlp_hess_l")(rep.x, p, 1.0, lam).full())
        h_lean = np.array(ikm.nlp.lean_hessian()(rep.x, p, 1.0, lam).full())
        gap = np.linalg.norm(h_exact - h_lean) / np.linalg.norm(h_exact)
        assert (gap < 1e-6) if label == "met" else (gap > 1e-2), (label, gap)
    assert sizes["met"] < 1e-2 * ikmod.LEAN_START_MULTIPLIER < 1e-4 * sizes["closest"], sizes


def _cli(*args):
    return run_cli("ik", PAPER, *args)


def test_cli_unreachable_exit_3():
    proc = _cli("--goal", "0.5", "0", "0.1", "--direction", "1", "0", "0", "--json")
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "unreachable"
    assert out["reason"]
    assert out["model"] == "sequential"


def test_cli_closed_form_unreachable_exit_3():
    proc = _cli("--goal", "0.5", "0", "0.1", "--direction", "1", "0", "0",
                "--model", "closed-form", "--json")
    assert proc.returncode == 3, proc.stderr
    out = json.loads(proc.stdout)
    assert out["status"] == "unreachable"
    assert out["reason"]


@pytest.mark.parametrize("model", ["sequential", "closed-form"])
def test_cli_zero_direction_exit_2(model):
    proc = _cli("--goal", "0.02", "0", "0.1", "--direction", "0", "0", "0", "--model", model,
                "--json")
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr


@pytest.mark.parametrize("model, field, fit", [("sequential", "exact", False), ("sequential", "exact", True),
                                             ("coupled", "dipole", False)])
def test_field_rows_are_the_stationarity_rows_the_magnet_moves(model, field, fit):
    """`IKModel.field_rows` (the rows whose curvature the warm steps' lean Hessian leaves out,
    `ik.LEAN_WARM_HESSIAN`) against a numerical reference: the equality rows (but the magnet
    direction's unit-norm row) whose value changes when the magnet direction alone is moved,
    at a perturbed cold start of the IK. They are the chain's stationarity rows: as many as its
    variables feel the field."""
    from hybrid_casadi import ik as ikmod

    prob = load_problem(PROBLEMS / "dexterity.toml", [f'magnet.field="{field}"', "solver.nodes=6",
                                                      f"ik.tube_fit={str(fit).lower()}"])
    st, nodes_s = ikmod.ik_structure(prob, model, True, True)
    assert st.tube_fit is fit
    ikm = ikmod.get_ik_model(st, prob)
    goal, v = np.array([0.025, 0.0, 0.110]), np.array([0.0, 0.0, 1.0])
    p = ikm.parameters(prob, nodes_s, goal, v)
    x = ikmod._initial_point(ikm, prob, goal, v, model, 0, None)
    x = x + 1e-3 * np.random.default_rng(3).normal(size=x.size)  # a generic point: no special zeros
    g0 = np.asarray(ikm.nlp.g_function(x, p)).ravel()
    moved = np.zeros(g0.size, dtype=bool)
    for j in range(3):
        xj = x.copy()
        xj[ikm.var.slice("ik_magnet_direction").start + j] += 1e-3
        moved |= np.abs(np.asarray(ikm.nlp.g_function(xj, p)).ravel() - g0) > 1e-12 * (1 + np.abs(g0))
    n_eq = int(np.sum(np.isfinite(ikm.nlp.ubg) & (ikm.nlp.lbg == ikm.nlp.ubg)))
    reference = np.flatnonzero(moved[:n_eq - 1])  # the last equality row: |m|^2 = 1
    np.testing.assert_array_equal(ikm.field_rows, reference)
    assert ikm.nlp.lean_rows is not None and np.array_equal(ikm.nlp.lean_rows, ikm.field_rows)
    assert 0 < reference.size < n_eq / (2 if ikm.structure.tube_fit else 4)  # the fitted tube has no rows of its own


@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_round_trip_whose_warm_start_fails_finds_the_forward_equilibrium(problem, model, monkeypatch):
    """The forward re-solve of an IK solution (`ik._round_trip`) starts warm at the IK's
    mechanical state; when that start does not converge, a cold solve from the same state
    follows. Either way the result must be an equilibrium of the forward model for the found
    inputs. Reference: a separate forward call of the same inputs (their equilibrium is
    unique here). The IK's state is the equilibrium of other inputs (3 N more tension, the
    magnet turned), and the warm start is made to fail."""
    from hybrid_casadi import ik as ikmod
    from hybrid_casadi.statics import solve_forward

    found = with_inputs(problem, [4.0], 0.3, [0.0, 0.6, 0.8])
    other = with_inputs(problem, [7.0], 0.3, [0.6, 0.0, 0.8])
    fm, rep, _, _ = solve_forward(other, model, refine=False)
    sol = fm.var.unpack(rep.x)
    n_c = fm.n_tube_rows
    if model == "coupled":
        sol["ik_lambda"] = np.concatenate([rep.lam_g[:n_c], rep.lam_g[fm.eq_rows]])
    else:
        sol["ik_lambda_tube"], sol["ik_mu_chain"] = rep.lam_g[:n_c], rep.lam_g[fm.eq_rows]
    reference = forward_result(found, model)
    assert reference["status"] == "solved" and reference["stable"]

    solve = type(fm.nlp).solve
    calls = []

    def failing_warm(self, x0, p, *args, **kw):
        out = solve(self, x0, p, *args, **kw)
        if self is fm.nlp:
            warm = kw.get("lam_g0") is not None
            calls.append("warm" if warm else "cold")
            if warm:
                return replace(out, success=False, status="Maximum_Iterations_Exceeded")
        return out

    monkeypatch.setattr(type(fm.nlp), "solve", failing_warm)
    out = ikmod._round_trip(found, model, None, sol)
    assert calls == ["warm", "cold"]
    assert out["status"] == "solved" and out["stable"]
    assert np.linalg.norm(np.subtract(out["tip"], reference["tip"])) < 1e-8
    assert np.degrees(np.arccos(min(1.0, float(np.dot(out["tip_direction"], reference["tip_direction"]))))) < 1e-5
