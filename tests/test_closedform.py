"""Closed-form kinematics and workspace (paper sections III-IV; docs/model.md, 'Frames and
conventions', 'Equations and corrections to the paper' and 'Dexterity and workspace').

Expected values are derived here from geometry (an independent forward model built from
rotation matrices and the radius of curvature, hand arithmetic for the workspace angles),
not from the implementation.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hybrid_casadi import closedform as cf
from hybrid_casadi.cli import run
from hybrid_casadi.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper.toml"

L = 0.1016
D = 0.003175
N_EXT = 4
OFFSET = 0.003
THETA = -0.4677


@pytest.fixture(scope="module")
def problem():
    return load_problem(PAPER)


@pytest.fixture(scope="module")
def ei(problem):
    t = problem.tube
    return t.youngs_modulus * math.pi * (t.outer_diameter**4 - t.inner_diameter**4) / 64.0


def _rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def _ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def reference_tip(tension, phi, omega, s, ei):
    """Independent hybrid FK: rho = EI / (F d_t/2), w = rho (1 - cos(l/rho), 0, sin(l/rho))."""
    if tension == 0.0:
        w = np.array([0.0, 0.0, L])
    else:
        rho = ei / (tension * OFFSET)
        w = rho * np.array([1 - math.cos(L / rho), 0.0, math.sin(L / rho)])
    return _rz(phi + THETA) @ w + s * np.asarray(omega) / np.linalg.norm(omega)


# ------------------------------------------------------------------- inverse kinematics
def test_ik_then_fk_reproduces_200_random_goals(problem, ei):
    rng = np.random.default_rng(12345)
    m = 200
    k_lim = min(2.331, problem.ik.max_tension * OFFSET * L / ei)
    f_lim = k_lim * ei / (OFFSET * L)
    tension = rng.uniform(0.0, f_lim, m)
    phi = rng.uniform(-math.pi, math.pi, m)
    omega = rng.normal(size=(m, 3))
    omega /= np.linalg.norm(omega, axis=1, keepdims=True)
    s = rng.uniform(1e-6, 1.0, m) * N_EXT * D
    goals = np.array([reference_tip(*a, ei) for a in zip(tension, phi, omega, s, strict=True)])
    sol = cf.inverse_kinematics(goals, omega, theta_t=THETA, length=L, offset=OFFSET,
                                bending_stiffness=ei, max_tension=problem.ik.max_tension,
                                n=N_EXT, ball_diameter=D, paper_checks=False)
    assert sol.feasible.all()
    assert np.all((sol.chain_length > 0) & (sol.chain_length <= N_EXT * D + 1e-15))
    assert np.all((sol.tension >= 0) & (sol.tension <= problem.ik.max_tension + 1e-12))
    for i in range(m):
        tip = reference_tip(sol.tension[i], sol.phi[i], sol.chain_direction[i],
                            sol.chain_length[i], ei)
        assert np.linalg.norm(tip - goals[i]) < 1e-9
        cosang = np.clip(sol.chain_direction[i] @ omega[i], -1.0, 1.0)
        assert math.acos(cosang) < 1e-9 or np.linalg.norm(sol.chain_direction[i] - omega[i]) < 1e-12
    # and with the vectorised kernel
    tips = cf.forward_kinematics(sol.tension, sol.phi, sol.chain_direction, theta_t=THETA,
                                 length=L, offset=OFFSET, bending_stiffness=ei,
                                 chain_length=sol.chain_length)
    assert np.max(np.linalg.norm(tips - goals, axis=1)) < 1e-9
    # the paper's tension relation (docs/model.md, 'Equations and corrections to the paper'):
    # F = 2 EI (1 - cos k) / (d_t p_ix), p_ix in-plane lateral tip
    k = sol.tension * OFFSET * L / ei
    p_ix = np.hypot(sol.tube_tip[:, 0], sol.tube_tip[:, 1])
    ok = k > 1e-3
    f_notes = 2 * ei * (1 - np.cos(k[ok])) / (2 * OFFSET * p_ix[ok])
    np.testing.assert_allclose(f_notes, sol.tension[ok], rtol=1e-9)


def test_ik_result_solved_for_a_dexterous_goal(problem, ei):
    # inputs: k = 1 rad, phi = 0.3, chain 0.8 n d pointing outward and up (inside the 2 pi band)
    f = 1.0 * ei / (OFFSET * L)
    omega = np.array([math.cos(0.3 + THETA), math.sin(0.3 + THETA), 1.0]) / math.sqrt(2)
    goal = reference_tip(f, 0.3, omega, 0.8 * N_EXT * D, ei)
    r = run_ik(problem, goal, omega)
    assert r["status"] == "solved" and r["reason"] is None
    assert r["position_error"] < 1e-9 and r["direction_error"] < 1e-7
    assert 0 < r["chain_length"] <= N_EXT * D
    assert r["extended_balls_equivalent"] == pytest.approx(r["chain_length"] / D)
    assert r["forward"]["model"] == "closed-form"
    np.testing.assert_allclose(r["field_direction"], omega, atol=1e-12)
    np.testing.assert_allclose(r["tip"], goal, atol=1e-9)
    json.dumps(r)


def run_ik(problem, goal, direction):
    return cf.ik_result(problem, list(goal), list(direction))


def test_unreachable_too_far(problem):
    r_d = 2 * L / math.pi
    # 2 mm beyond r_d + n d: the paper's test rejects it, although the fixed-length tube
    # itself reaches l (1 - cos k)/k > r_d at k = 2.287 (the bound is conservative here)
    r = run_ik(problem, [r_d + N_EXT * D + 0.002, 0.0, 0.06], [1.0, 0.0, 0.0])
    assert r["status"] == "unreachable" and "too far" in r["reason"]
    # 30 mm beyond: genuinely out of reach; closest is at least 30 mm - (0.7245 l - r_d) away
    r = run_ik(problem, [r_d + N_EXT * D + 0.03, 0.0, 0.06], [1.0, 0.0, 0.0])
    assert r["status"] == "unreachable" and "too far" in r["reason"]
    assert r["closest"]["distance"] > 0.03 - (0.7245 * L - r_d)
    json.dumps(r)


def test_unreachable_direction_out_of_range(problem):
    # r = r_d + n d / 2: alpha_M = 2 pi / 3; approaching pointing back at the axis (-x) is out
    r_d = 2 * L / math.pi
    r = run_ik(problem, [r_d + N_EXT * D / 2, 0.0, 0.06], [-1.0, 0.0, 0.0])
    assert r["status"] == "unreachable" and "direction" in r["reason"]
    # in the pi band, pointing inward is out, outward-up is within the bound
    sol = cf.inverse_kinematics([[r_d - D / 2, 0, 0.05]] * 2, [[-1, 0, 0.2], [1, 0, 1]],
                                theta_t=THETA, length=L, offset=OFFSET,
                                bending_stiffness=problem.tube.bending_stiffness,
                                max_tension=problem.ik.max_tension, n=N_EXT, ball_diameter=D)
    assert sol.reason[0] == cf.DIRECTION_OUT_OF_RANGE and sol.reason[1] != cf.DIRECTION_OUT_OF_RANGE


def test_unreachable_fixed_length_tube(problem):
    # on the axis, 30 mm below the straight tip, approaching along +z: the tube would have to
    # be shorter; the paper's angle bound allows it (r = 0), the geometric solve does not
    r = run_ik(problem, [0.0, 0.0, L - 0.03], [0.0, 0.0, 1.0])
    assert r["status"] == "unreachable" and "chain length" in r["reason"]


def test_line_cylinder_roots_are_on_the_cylinder():
    p = np.array([0.03, -0.02, 0.05])
    v = np.array([0.6, 0.3, 0.2])
    rc = 0.05
    lo, hi = cf.line_cylinder_roots(p, v, rc)
    for s in (lo, hi):
        q = p - s * v
        assert math.hypot(q[0], q[1]) == pytest.approx(rc, rel=1e-12)
    mid = p - 0.5 * (lo + hi) * v
    assert math.hypot(mid[0], mid[1]) < rc


# ------------------------------------------------------------------- workspace
def test_dexterous_radius():
    # 20 N at 3 mm with EI = 2.665e-3: k = 20*0.003*0.1016/2.665e-3 = 2.287 > pi/2
    assert cf.dexterous_radius(L, OFFSET, 2.665e-3, 20.0) == pytest.approx(2 * L / math.pi)
    # 5 N: k = 5*0.003*0.1016/2.665e-3 = 0.57186 < pi/2: r_d = l (1 - cos k)/k
    k = 5 * 0.003 * 0.1016 / 2.665e-3
    assert cf.dexterous_radius(L, OFFSET, 2.665e-3, 5.0) == pytest.approx(
        L * (1 - math.cos(k)) / k, rel=1e-12)


def test_workspace_angles_by_hand():
    r_d, n, d = 0.0647, 4, 0.003175
    nd = n * d  # 0.0127
    two_pi, pi = 2 * math.pi, math.pi
    cases = {
        0.0: (two_pi, two_pi),                 # on the axis: our decision, 2 pi
        0.5 * d: (two_pi, two_pi),             # r <= d_c: our decision
        d + 1e-6: (two_pi, two_pi),
        0.03: (two_pi, two_pi),
        r_d - d - 1e-9: (two_pi, two_pi),      # just inside the band's upper edge
        r_d - d: (pi, pi),                     # band edge r_d - d_c: pi
        r_d - d / 2: (pi, pi),
        r_d: (pi, pi),                         # the pi band includes r = r_d (paper)
        # just beyond r_d: alpha -> 2 acos(0) = pi; beta -> 2 acos(nd^2 / (2 r_d nd)) (law of
        # cosines; beta_M is discontinuous at r_d in the paper's statement)
        r_d + 1e-12: (pi, 2 * math.acos(nd / (2 * r_d))),
    }
    # r = r_d + n d / 2: alpha = 2 acos(1/2) = 2 pi / 3;
    # beta: cos(beta/2) = (r^2 + nd^2 - r_d^2) / (2 r nd) with r = 0.07105
    r = r_d + nd / 2
    # = (0.0050481 + 0.00016129 - 0.00418609) / 0.00180467 = 0.0010233 / 0.00180467 = 0.56703
    c = (0.07105**2 + 0.0127**2 - 0.0647**2) / (2 * 0.07105 * 0.0127)
    cases[r] = (2 * pi / 3, 2 * math.acos(c))
    cases[r_d + nd] = (0.0, 0.0)
    cases[r_d + nd + 0.01] = (0.0, 0.0)        # clamped beyond the reach
    for r, (a_exp, b_exp) in cases.items():
        a, b = cf.workspace_angles(r, r_d, n, d)
        assert float(a) == pytest.approx(a_exp, abs=1e-9), r
        assert float(b) == pytest.approx(b_exp, abs=1e-6), r
    assert c == pytest.approx(0.56703, abs=1e-5)
    assert 2 * math.acos(c) == pytest.approx(1.9358, abs=1e-4)  # 2 x 0.9679 rad (110.9 deg)


def test_workspace_result(problem):
    w = cf.workspace_result(problem)
    assert w["r_d"] == pytest.approx(2 * L / math.pi)
    assert w["chain_length"] == pytest.approx(N_EXT * D)
    assert w["dexterous_band"] == pytest.approx([D, 2 * L / math.pi - D])
    assert len(w["r"]) == len(w["alpha_M"]) == len(w["beta_M"])
    json.dumps(w)


# ------------------------------------------------------------------- geometry
def test_zero_tension_is_straight(problem, ei):
    p, rot = cf.tube_tip_cc(0.0, 0.7, THETA, L, OFFSET, ei)
    np.testing.assert_allclose(p, [0, 0, L], atol=1e-15)
    np.testing.assert_allclose(rot, _rz(0.7), atol=1e-15)  # only the base rotation phi
    fwd = cf.forward_result(problem.with_tensions([0.0]))
    pts = np.array(fwd["centerline"])
    np.testing.assert_allclose(pts[:, 1:3], 0.0, atol=1e-15)
    np.testing.assert_allclose(pts[:, 3], pts[:, 0], atol=1e-15)


def test_quarter_circle(ei):
    f = (math.pi / 2) * ei / (OFFSET * L)  # k = F offset l / EI = pi/2
    for phi in (0.0, 1.1):
        p, rot = cf.tube_tip_cc(f, phi, THETA, L, OFFSET, ei)
        rho = 2 * L / math.pi
        a = phi + THETA
        np.testing.assert_allclose(p, [rho * math.cos(a), rho * math.sin(a), rho], atol=1e-14)
        # tangent at the tip is horizontal, in the bending direction
        np.testing.assert_allclose(rot[:, 2], [math.cos(a), math.sin(a), 0.0], atol=1e-14)
        np.testing.assert_allclose(rot, _rz(a) @ _ry(math.pi / 2) @ _rz(-THETA), atol=1e-14)
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-14)


def test_centerline_is_an_arc_of_length_l(problem, ei):
    f = 9.0
    fwd = cf.forward_result(problem.with_tensions([f]))
    pts = np.array(fwd["centerline"])
    assert len(pts) >= 41
    rho = ei / (f * OFFSET)
    a = THETA
    centre = rho * np.array([math.cos(a), math.sin(a), 0.0])
    xyz = pts[:, 1:]
    np.testing.assert_allclose(np.linalg.norm(xyz - centre, axis=1), rho, rtol=1e-12)
    chords = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    arc = np.sum(2 * rho * np.arcsin(chords / (2 * rho)))
    assert arc == pytest.approx(L, rel=1e-12)
    np.testing.assert_allclose(xyz[-1], fwd["tube_tip"], atol=1e-15)


def test_chain_along_dipole_field(problem):
    # straight tube; magnet at (0, 0, 0.2516) with moment +y; at the tube tip r = (0, 0, -0.15):
    # B ~ 3 (m.r^) r^ - m = -m, so the chain points along -y: tip = (0, -n d, l)
    fwd = cf.forward_result(problem)
    np.testing.assert_allclose(fwd["tip_direction"], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(fwd["tip"], [0, -N_EXT * D, L], atol=1e-12)
    balls = np.array(fwd["balls"])
    dip = np.array(fwd["dipoles"])
    assert len(balls) == 10 and len(dip) == 10
    # inside balls on the axis at s = l - k d (proximal first), then the chain
    np.testing.assert_allclose(balls[:6, 2], L - D * np.arange(5, -1, -1), atol=1e-15)
    np.testing.assert_allclose(balls[5], [0, 0, L], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(np.diff(balls, axis=0), axis=1), D, atol=1e-12)
    np.testing.assert_allclose(dip[:6], np.tile([0, 0, 1], (6, 1)), atol=1e-15)  # distal
    np.testing.assert_allclose(dip[6:], np.tile([0, -1, 0], (4, 1)), atol=1e-12)
    # proximal polarity: the column's dipoles point back, the chain goes along -B^
    prox = replace(problem, chain=replace(problem.chain, polarity="proximal"))
    fp = cf.forward_result(prox)
    np.testing.assert_allclose(fp["tip"], [0, N_EXT * D, L], atol=1e-12)
    np.testing.assert_allclose(np.array(fp["dipoles"])[0], [0, 0, -1], atol=1e-15)


def test_forward_kinematics_broadcasts(ei):
    f = np.linspace(0, 15, 6)[:, None]
    phi = np.linspace(-1, 1, 4)[None, :]
    tips = cf.forward_kinematics(f, phi, [0.0, 0.0, 2.0], theta_t=THETA, length=L, offset=OFFSET,
                                 bending_stiffness=ei, chain_length=0.01)
    assert tips.shape == (6, 4, 3)
    for i in range(6):
        for j in range(4):
            np.testing.assert_allclose(tips[i, j], reference_tip(f[i, 0], phi[0, j], [0, 0, 1],
                                                                 0.01, ei), atol=1e-14)


# ------------------------------------------------------------------- command line
CONTRACT = {"model", "status", "tube_tip", "tube_tip_rotation", "centerline", "balls",
            "dipoles", "tip", "tip_direction", "energy", "stable", "active_contacts", "solver"}


def test_cli_forward_json(capsys):
    assert run(["forward", str(PAPER), "--model", "closed-form", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    obj = json.loads(out[0])
    assert CONTRACT <= set(obj)
    assert obj["model"] == "closed-form" and obj["status"] == "solved" and obj["stable"] is None
    assert set(obj["solver"]) >= {"iterations", "seconds", "max_violation", "status"}


def test_cli_workspace_plot(tmp_path, capsys):
    png = tmp_path / "ws.png"
    assert run(["workspace", str(PAPER), "--json", "--plot", str(png)]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["r_d"] == pytest.approx(2 * L / math.pi)
    assert png.stat().st_size > 10_000


def test_cli_ik_unreachable_exit_3():
    proc = subprocess.run(
        [sys.executable, "-m", "hybrid_casadi", "ik", str(PAPER), "--model", "closed-form",
         "--goal", "0.2", "0", "0.05", "--direction", "1", "0", "0", "--json"],
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stderr
    obj = json.loads(proc.stdout)
    assert obj["status"] == "unreachable" and obj["reason"]
    assert "closest" in obj


def test_front_view_range_of_a_telescoping_chain():
    r_d, n, d = 0.0647, 4, 0.003175
    # r = 65.5 mm: tangent length sqrt(0.0655^2 - 0.0647^2) = sqrt(0.00010416) = 10.2 mm <= 12.7
    # mm, so the whole disc r <= r_d is seen from the goal within the reach: beta = 2 asin(r_d/r)
    _, b = cf.workspace_angles(0.0655, r_d, n, d, telescoping=True)
    assert float(b) == pytest.approx(2 * math.asin(0.0647 / 0.0655), abs=1e-12)
    _, b_paper = cf.workspace_angles(0.0655, r_d, n, d)
    assert float(b_paper) < float(b)  # the paper's full-length formula is a lower bound here
    # continuous with the pi band just beyond r_d
    _, b = cf.workspace_angles(r_d + 1e-12, r_d, n, d, telescoping=True)
    assert float(b) == pytest.approx(math.pi, abs=1e-4)
    # r = 75 mm: tangent sqrt(0.075^2 - 0.0647^2) = 37.9 mm > n d: law of cosines as the paper
    a1, b1 = cf.workspace_angles(0.075, r_d, n, d, telescoping=True)
    a2, b2 = cf.workspace_angles(0.075, r_d, n, d)
    assert float(b1) == float(b2) and float(a1) == float(a2)


# ------------------------------------------------------------------- IK: roots on the ends of (0, n d]
# Goals built by construction: a closed-form tube tip at a known tension and phi, plus s* along a
# unit direction. s* = n d is the paper's case (all n balls out), a root on the end of the search
# interval; s* = n d / 2 lies on an interior grid point of the root search; s* = 1e-4 n d just above
# s = 0. The IK may pick another root when there are several: the check is the round trip, and
# that the constructed root is the one returned where it is provably the answer.
F_END = 9.77  # N (issue 9's tension): k = 1.12 rad
SMAX = N_EXT * D


def _kw(problem):
    return dict(theta_t=THETA, length=L, offset=OFFSET,
                bending_stiffness=problem.tube.bending_stiffness)


def _ik(problem, goals, dirs, prefer="tension"):
    return cf.inverse_kinematics(goals, dirs, max_tension=problem.ik.max_tension, n=N_EXT,
                                 ball_diameter=D, paper_checks=False, prefer=prefer,
                                 **_kw(problem))


def _round_trip(problem, sol):
    return cf.forward_kinematics(sol.tension, sol.phi, sol.chain_direction,
                                 chain_length=sol.chain_length, **_kw(problem))


def reference_roots(goal, v, ei, k_lim, smax=SMAX, m=20001):
    """All s in (0, smax] where goal - s v is a tube tip with k <= k_lim (independent of the
    module): the axial condition z = l sin k / k at k = 2 atan2(rho, z) (a tube tip with bending
    angle k lies at polar angle k / 2), sign changes on a fine grid (denser near 0), brentq."""
    from scipy.optimize import brentq

    def h(s):
        p = goal - s * v
        k = 2.0 * math.atan2(math.hypot(p[0], p[1]), p[2])
        return p[2] - (L * math.sin(k) / k if k else L)

    def k_of(s):
        p = goal - s * v
        return 2.0 * math.atan2(math.hypot(p[0], p[1]), p[2])

    grid = np.unique(np.concatenate([np.linspace(0.0, smax, m), np.geomspace(1e-9 * smax, smax, 2000)]))
    hv = np.array([h(s) for s in grid])
    roots = [float(grid[j]) for j in np.flatnonzero(hv == 0)]
    for j in np.flatnonzero(np.signbit(hv[:-1]) != np.signbit(hv[1:])):
        if hv[j] != 0 and hv[j + 1] != 0:
            roots.append(brentq(h, grid[j], grid[j + 1], xtol=1e-16, rtol=1e-15))
    return sorted(s for s in roots if s > 0 and k_of(s) <= k_lim * (1 + 1e-12))


@pytest.mark.parametrize("frac", [1.0, 0.5, 1e-4])
def test_ik_finds_constructed_root_at_end_middle_and_start(problem, ei, frac):
    rng = np.random.default_rng(9)
    phi = np.repeat(np.linspace(-math.pi, math.pi, 6, endpoint=False), 50)
    tension = np.tile([F_END, 0.0, 3.0, 19.9, 9.77, 15.0, 1.0, 9.77, 6.0, 12.0], 30)
    b = rng.normal(size=(phi.size, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    s_star = frac * SMAX
    goals = cf.forward_kinematics(tension, phi, b, chain_length=s_star, **_kw(problem))
    # the closed-form goal agrees with the independent rotation-matrix model
    for i in range(0, phi.size, 37):
        np.testing.assert_allclose(goals[i], reference_tip(tension[i], phi[i], b[i], s_star, ei),
                                   atol=1e-15)
    k_lim = cf.k_max(L, OFFSET, problem.tube.bending_stiffness, problem.ik.max_tension)
    for prefer in ("tension", "extension"):
        sol = _ik(problem, goals, b, prefer)
        assert sol.feasible.all(), (prefer, np.flatnonzero(~sol.feasible))
        assert np.max(np.linalg.norm(_round_trip(problem, sol) - goals, axis=1)) < 1e-9
        assert np.all((sol.chain_length > 0) & (sol.chain_length <= SMAX))
        if frac == 1.0 and prefer == "extension":
            # no root lies beyond n d, so the largest is the constructed one
            np.testing.assert_allclose(sol.chain_length, SMAX, rtol=1e-12, atol=0)
    if frac != 1.0:
        sols = [_ik(problem, goals, b, p) for p in ("tension", "extension")]
        unique = 0
        for i in range(0, phi.size, 5):
            roots = reference_roots(goals[i], b[i], ei, k_lim)
            assert any(abs(r - s_star) < 1e-9 for r in roots), i
            if len(roots) == 1:
                unique += 1
                for sol in sols:
                    assert sol.chain_length[i] == pytest.approx(s_star, rel=1e-6, abs=1e-12), i
                    assert sol.tension[i] == pytest.approx(tension[i], abs=1e-6), i
        assert unique >= 10


def _tip_and_tangents(k, psi):
    """Tube tip p(k, psi) = l ((1 - cos k)/k cos psi, (1 - cos k)/k sin psi, sin k / k) and its
    partial derivatives by k and psi (hand-derived)."""
    a, c = (1 - math.cos(k)) / k, math.sin(k) / k
    da = (k * math.sin(k) - (1 - math.cos(k))) / k**2
    dc = (k * math.cos(k) - math.sin(k)) / k**2
    p = L * np.array([a * math.cos(psi), a * math.sin(psi), c])
    dk = L * np.array([da * math.cos(psi), da * math.sin(psi), dc])
    dpsi = L * np.array([-a * math.sin(psi), a * math.cos(psi), 0.0])
    return p, dk, dpsi


@pytest.mark.parametrize("s_star", [SMAX, 0.5 * SMAX, 0.37 * SMAX, 1e-4 * SMAX])
def test_ik_near_tangent_double_roots(problem, ei, s_star):
    """Lines tangent to the tube-tip surface (a double root at s*) and chords between two tube
    tips 1 um apart (two roots 1 um apart, inside one cell of the root search's grid)."""
    rng = np.random.default_rng(19)
    goals, dirs, pair = [], [], []
    for k in (0.3, 1.117, 2.0):
        for psi in (-2.5, 0.4, 1.9):
            p, dk, dpsi = _tip_and_tangents(k, psi)
            for _ in range(3):
                w = rng.normal(size=2)
                v = w[0] * dk / np.linalg.norm(dk) + w[1] * dpsi / np.linalg.norm(dpsi)
                v /= np.linalg.norm(v)
                goals.append(p + s_star * v)
                dirs.append(v)
                pair.append(None)
                # chord: roots at s* (at p) and s* - delta (at p1)
                p1, _, _ = _tip_and_tangents(k + 1e-6 * w[0] / L, psi + 1e-6 * w[1] / L)
                delta = np.linalg.norm(p1 - p)
                u = (p1 - p) / delta
                if s_star - delta > 0:
                    goals.append(p + s_star * u)
                    dirs.append(u)
                    pair.append(s_star - delta)
    goals, dirs = np.array(goals), np.array(dirs)
    for prefer in ("tension", "extension"):
        sol = _ik(problem, goals, dirs, prefer)
        assert sol.feasible.all(), (prefer, np.flatnonzero(~sol.feasible))
        assert np.max(np.linalg.norm(_round_trip(problem, sol) - goals, axis=1)) < 1e-9
        if s_star == SMAX and prefer == "extension":
            np.testing.assert_allclose(sol.chain_length, SMAX, rtol=1e-9, atol=0)


def test_ik_result_and_cli_solve_a_full_extension_goal(problem):
    # tube tip at 9.77 N, phi = 0, chain of n d pointing outward and up at 45 deg: inside the
    # paper's bounds (the paper checks pass) and solved exactly with l_c = n d
    psi = THETA
    b = np.array([math.cos(psi), math.sin(psi), 1.0]) / math.sqrt(2.0)
    goal = cf.forward_kinematics(F_END, 0.0, b, chain_length=SMAX, **_kw(problem))
    r = cf.ik_result(problem, goal, b)
    assert r["status"] == "solved", r["reason"]
    assert r["position_error"] < 1e-9 and r["direction_error"] < 1e-7
    proc = subprocess.run(
        [sys.executable, "-m", "hybrid_casadi", "ik", str(PAPER), "--model", "closed-form",
         "--goal", *map(repr, goal.tolist()), "--direction", *map(repr, b.tolist()), "--json"],
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    obj = json.loads(proc.stdout)
    assert obj["status"] == "solved" and obj["position_error"] < 1e-9
    assert 0 < obj["chain_length"] <= SMAX
    np.testing.assert_allclose(obj["tip"], goal, atol=1e-9)
