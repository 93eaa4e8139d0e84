"""Limits, symmetries and invariants of the hybrid statics (sequential and coupled models).

(a) a strong uniform field straightens the extended chain along B; (b) no field, no
gravity: the chain continues the straight tube; (c) unmagnetised balls hang straight down;
(d) two balls in a uniform field: closed form (link and both dipoles along B, for any
strength); (e) polarity: flipping every dipole and the magnet is an exact symmetry, and on a
mirror-symmetric robot "proximal" is the mirror image of "distal"; (f) a magnet mirrored in
the bending plane gives the mirrored chain; (g) stability flag and the reported energy vs
an energy recomputed here; (h) the exact cylinder field against magpylib; and (slow) the
paper's 24 configurations solve cold in both models. Measured errors are printed.
"""

from __future__ import annotations

import math
from pathlib import Path

import magpylib
import numpy as np
import pytest
from helpers import DIRECTIONS, LITERAL, PAPER, TENSIONS, problem
from scipy.spatial.transform import Rotation

from hybrid_casadi import load_problem
from hybrid_casadi.reference.chain import ChainRef
from hybrid_casadi.statics import forward_result

NO_G = "environment.gravity=[0,0,0]"
STRAIGHT = "tube.tendons.0.tension=0.0"


def _angle(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def links(res):
    P = np.asarray(res["balls"])
    return np.diff(P, axis=0)


def far_uniform(u, B, R, tip=(0.0, 0.0, 0.1016)):
    """Overrides placing a dipole magnet at distance R along u from `tip`, moment along u,
    so that the field near the tip is B u (on-axis dipole field 2 mu0 m / (4 pi R^3)),
    with gradient 3 B / R."""
    u = np.asarray(u, float) / np.linalg.norm(u)
    m = B * 4 * math.pi * R**3 / (2 * 4e-7 * math.pi)
    vol = math.pi * 0.0762**2 / 4 * 0.0381
    br = m * 4e-7 * math.pi / vol
    pos = np.asarray(tip) + R * u
    pos, u = [float(x) for x in pos], [float(x) for x in u]
    return [f"magnet.position=[{pos[0]!r},{pos[1]!r},{pos[2]!r}]",
            f"magnet.direction=[{u[0]!r},{u[1]!r},{u[2]!r}]", f"magnet.remanence={br!r}"]


# --------------------------------------------------------------------------- (a)
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_strong_uniform_field_straightens_chain_along_B(model):
    """|B| = 20 T (>> the 0.11 T between touching balls), uniform to 3B/R with R = 2 km, at
    45 deg to the straight tube. With one inside ball the closed-form limit is exact: every
    dipole along B and every link along B (a straight head-to-tail line along B, each term
    of U at its minimum; a uniform field exerts no force, so only U_b sets the links)."""
    u = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    prob = problem(PAPER, 0.0, 4, "+y", NO_G, "chain.total_balls=5", *far_uniform(u, 20.0, 2000.0))
    res = forward_result(prob, model)
    assert res["status"] == "solved", res.get("reason")
    b = np.asarray(res["field_at_tube_tip"])
    assert np.linalg.norm(b) == pytest.approx(20.0, rel=1e-2)
    ang_links = [_angle(v, b) for v in links(res)]
    ang_dip = [_angle(m, b) for m in res["dipoles"]]
    print(f"\n(a) {model}, |B| = {np.linalg.norm(b):.2f} T at 45 deg, 1 inside + 4: links vs B"
          f" {np.array(ang_links)} deg, dipoles max {max(ang_dip):.2e} deg")
    assert max(ang_links) < 1.0
    assert max(ang_dip) < 1.0


@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_strong_uniform_field_paper_chain(model):
    """The paper's chain (6 inside balls) in the same 20 T field: the dipoles align, but the
    links are set by U_b alone (no force in a uniform field) and the inside column, whose
    dipoles now sit at 45 deg to their line of centres, pulls the first extended ball off
    B; the deviation decays distally. Not a limit that straightens every link."""
    u = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    prob = problem(PAPER, 0.0, 4, "+y", NO_G, *far_uniform(u, 20.0, 2000.0))
    res = forward_result(prob, model)
    assert res["status"] == "solved", res.get("reason")
    b = np.asarray(res["field_at_tube_tip"])
    n_in = prob.chain.inside_balls
    ang_links = [_angle(v, b) for v in links(res)[n_in - 1:]]
    ang_dip = [_angle(m, b) for m in res["dipoles"]]
    print(f"\n(a') {model}, paper chain: extended links vs B {np.round(ang_links, 4)} deg,"
          f" dipoles max {max(ang_dip):.2e} deg")
    assert max(ang_dip) < 1.0
    assert ang_links[-1] < 0.1 and ang_links[-2] < 1.0
    assert all(a > b for a, b in zip(ang_links[:-1], ang_links[1:], strict=False))


# --------------------------------------------------------------------------- (b)
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_no_field_no_gravity_chain_continues_straight_tube(model):
    prob = problem(PAPER, 0.0, 4, "+y", NO_G, STRAIGHT, "magnet.remanence=0.0")
    res = forward_result(prob, model)
    assert res["status"] == "solved"
    P, M = np.asarray(res["balls"]), np.asarray(res["dipoles"])
    L, d = prob.tube.length, prob.chain.ball_diameter
    n_in = prob.chain.inside_balls
    expect = np.array([[0.0, 0.0, L + (k - n_in + 1) * d] for k in range(prob.chain.total_balls)])
    err = float(np.abs(P - expect).max())
    err_m = float(np.abs(M - [0.0, 0.0, 1.0]).max())
    print(f"\n(b) {model}: balls vs straight line {err:.1e} m, dipoles vs +z {err_m:.1e};"
          f" wire T {res.get('wire_tension') or 0.0:.2e} N")
    assert err < 1e-9
    assert err_m < 1e-8
    assert res["stable"] is True


def test_no_field_no_gravity_on_bent_tube_nearly_along_tip_tangent():
    """On a bent tube the curved inside column bends the free chain slightly (non-adjacent
    dipole pairs): not exactly along the tip tangent, but within a few degrees."""
    prob = problem(PAPER, 3.924, 4, "+y", NO_G, "magnet.remanence=0.0")
    res = forward_result(prob, "sequential")
    t = np.asarray(res["tube_tip_rotation"])[:, 2]
    n_in = prob.chain.inside_balls
    ang = [_angle(v, t) for v in links(res)[n_in - 1:]]
    print(f"\n(b') bent tube: extended links vs tip tangent {np.round(ang, 3)} deg")
    assert max(ang) < 3.0


# --------------------------------------------------------------------------- (c)
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_unmagnetised_chain_hangs_straight_down(model):
    """Zero magnetisation: a pendulum chain of point masses on rigid links; its minimum is
    every link along g. The tube is bent downwards (tendon on -x) so that straight down is
    clear of the tip face and the tube body."""
    prob = problem(PAPER, 3.924, 4, "+y", "tube.tendons.0.angle=3.141592653589793",
                   "chain.remanence=0.0", "magnet.remanence=0.0")
    res = forward_result(prob, model)
    assert res["status"] == "solved", res.get("reason")
    n_in = prob.chain.inside_balls
    g = np.asarray(prob.environment.gravity)
    ang = [_angle(v, g) for v in links(res)[n_in - 1:]]
    t = np.asarray(res["tube_tip_rotation"])[:, 2]
    print(f"\n(c) {model}: tip tangent {np.round(t, 3)}; extended links vs g {np.round(ang, 7)} deg;"
          f" contacts {res['active_contacts']}")
    assert t @ g > 0  # the tip points downwards: hanging is not blocked by the tip face
    # gravity's stiffness m g d ~ 4e-6 J against the NLP's energy scale EI/L ~ 0.03 J:
    # solver tolerance 1e-10 leaves ~1e-6 rad
    assert max(ang) < 1e-4


# --------------------------------------------------------------------------- (d)
@pytest.mark.parametrize("B", [0.005, 0.5])
@pytest.mark.parametrize("psi_deg", [30.0, 70.0])
def test_two_balls_uniform_field_closed_form(B, psi_deg):
    """1 inside + 1 extended ball, no gravity, uniform field B at psi to the straight tube.

    U = -mu B . (m1 + m2) - k [3 (m1.u)(m2.u) - m1.m2],  k = mu0 mu^2 / (4 pi d^3),
    u the link direction. -mu B.m_i >= -mu |B| with equality iff m_i = B^, and the pair term
    >= -2k with equality iff m1 = m2 = +-u: both bounds are attained together at
    m1 = m2 = u = B^, so that is the global minimum for ANY |B| (link angle theta = psi,
    energy -2 mu |B| - 2k). The magnet is far away (gradient 3B/R negligible)."""
    psi = math.radians(psi_deg)
    u = np.array([0.0, math.sin(psi), math.cos(psi)])
    prob = problem(PAPER, 0.0, 1, "+y", NO_G, "chain.total_balls=2",
                   *far_uniform(u, B, 1.0e4))
    res = forward_result(prob, "sequential")
    assert res["status"] == "solved"
    P, M = np.asarray(res["balls"]), np.asarray(res["dipoles"])
    L, d = prob.tube.length, prob.chain.ball_diameter
    theta = _angle(P[1] - P[0], [0.0, 0.0, 1.0])
    ref = ChainRef(prob)
    k = 4e-7 * math.pi * ref.mu**2 / (4 * math.pi * d**3)
    b = np.asarray(res["field_at_tube_tip"])
    # both balls lie on the far dipole's axis: B is along u at each, |B| falls as 1/R^3
    e_expect = -ref.mu * np.linalg.norm(ref.b_ext(P), axis=1).sum() - 2 * k
    e = res["energy"]["magnetic"]
    print(f"\n(d) |B| {B} T, psi {psi_deg}: theta {theta:.6f} deg, dipoles vs B"
          f" {_angle(M[0], b):.1e}/{_angle(M[1], b):.1e} deg, energy {e:.9e} vs {e_expect:.9e} J")
    assert np.abs(P[0] - [0, 0, L]).max() < 1e-12
    assert theta == pytest.approx(psi_deg, abs=1e-4)
    assert _angle(M[0], b) < 1e-4 and _angle(M[1], b) < 1e-4
    assert e == pytest.approx(e_expect, rel=1e-7)
    assert res["stable"] is True


# --------------------------------------------------------------------------- (e)
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_polarity_flip_is_the_magnet_flip(model):
    """Flipping every dipole and the external moment leaves U unchanged: the proximal branch
    with the magnet along +u is the distal branch with -u (same balls, dipoles negated)."""
    prox = forward_result(problem(PAPER, 3.924, 4, "+y", "chain.polarity=\"proximal\""), model)
    dist = forward_result(problem(PAPER, 3.924, 4, "-y"), model)
    dist_same = forward_result(problem(PAPER, 3.924, 4, "+y"), model)
    eb = float(np.abs(np.asarray(prox["balls"]) - np.asarray(dist["balls"])).max())
    em = float(np.abs(np.asarray(prox["dipoles"]) + np.asarray(dist["dipoles"])).max())
    apart = float(np.abs(np.asarray(prox["balls"]) - np.asarray(dist_same["balls"])).max())
    print(f"\n(e) {model}: proximal(+y) vs distal(-y): balls {eb:.1e} m, dipoles (negated) {em:.1e};"
          f" proximal vs distal at the same magnet differ by {apart * 1e3:.2f} mm")
    assert eb < 1e-8 and em < 1e-7
    assert apart > 1e-4  # the branch choice is visible (docs/model.md, 'Chain physics')
    for r in (prox, dist):
        inside = np.asarray(r["dipoles"])[: 6]
        tang = np.diff(np.asarray(r["balls"])[:6], axis=0)
        sign = np.sign(np.sum(inside[1:] * tang, axis=1))
        assert np.all(sign == (1 if r is dist else -1))


def test_polarity_proximal_is_mirror_of_distal_on_symmetric_robot():
    """Straight tube, gravity off, magnet on the axis: the y -> -y mirror maps the +y magnet
    to -y (moments as polar vectors), so proximal(+y) = mirror(distal(+y))."""
    base = [NO_G, STRAIGHT]
    prox = forward_result(problem(PAPER, 0.0, 4, "+y", *base, "chain.polarity=\"proximal\""))
    dist = forward_result(problem(PAPER, 0.0, 4, "+y", *base))
    S = np.diag([1.0, -1.0, 1.0])
    eb = float(np.abs(np.asarray(prox["balls"]) - np.asarray(dist["balls"]) @ S).max())
    em = float(np.abs(np.asarray(prox["dipoles"]) + np.asarray(dist["dipoles"]) @ S).max())
    print(f"\n(e') proximal(+y) vs mirrored distal(+y): balls {eb:.1e} m, dipoles {em:.1e}")
    assert eb < 1e-8 and em < 1e-7


# --------------------------------------------------------------------------- (f)
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_mirror_symmetric_magnet_gives_mirrored_chain(model):
    """Tendon angle 0 (bending in the x-z plane), gravity along x, magnet on the axis:
    the robot is symmetric under y -> -y; the magnet +y <-> -y; chains mirror."""
    sym = ["tube.tendons.0.angle=0.0"]
    a = forward_result(problem(PAPER, 3.924, 4, "+y", *sym), model)
    b = forward_result(problem(PAPER, 3.924, 4, "-y", *sym), model)
    S = np.diag([1.0, -1.0, 1.0])
    eb = float(np.abs(np.asarray(a["balls"]) - np.asarray(b["balls"]) @ S).max())
    em = float(np.abs(np.asarray(a["dipoles"]) - np.asarray(b["dipoles"]) @ S).max())
    et = float(np.abs(np.asarray(a["tube_tip"]) - np.asarray(b["tube_tip"]) @ S).max())
    lateral = float(np.abs(np.asarray(a["balls"])[:, 1]).max())
    print(f"\n(f) {model}: mirror error balls {eb:.1e} m, dipoles {em:.1e}, tube tip {et:.1e} m"
          f" (chain's lateral excursion {lateral * 1e3:.2f} mm)")
    assert lateral > 1e-3
    assert eb < 1e-8 and em < 1e-7 and et < 1e-9


# --------------------------------------------------------------------------- (g)
G_CASES = [(PAPER, 0.0, 4, "+y"), (PAPER, 3.924, 8, "-z"), (PAPER, 13.734, 4, "+z"),
           (LITERAL, 13.734, 8, "-y")]


@pytest.mark.parametrize("model", ["sequential", "coupled"])
@pytest.mark.parametrize("path,tension,extended,direction", G_CASES)
def test_stable_and_energy_recomputed(path, tension, extended, direction, model):
    prob = problem(path, tension, extended, direction)
    res = forward_result(prob, model)
    assert res["status"] == "solved"
    assert res["stable"] is True
    ref = ChainRef(prob)
    P, M = np.asarray(res["balls"]), np.asarray(res["dipoles"])
    assert np.abs(np.linalg.norm(M, axis=1) - 1).max() < 1e-12
    parts = {k: float(v) for k, v in ref.parts(P, M).items()}
    e = res["energy"]
    rel = max(abs(parts["magnetic_external"] + parts["magnetic_internal"] - e["magnetic"])
              / abs(e["magnetic"]),
              abs(parts["magnetic_external"] - e["magnetic_external"]) / abs(e["magnetic_external"]),
              abs(parts["gravitational"] - e["chain_gravitational"]) / abs(e["chain_gravitational"]))
    total_parts = e["elastic"] + e["tendon"] + e["gravitational"] + e["loads"] + e["magnetic"]
    print(f"\n(g) {Path(path).stem} {tension} N {extended} {direction} {model}: stable,"
          f" energy rel. diff {rel:.1e}, min eig {res['solver']['reduced_hessian_min_eigenvalue']}")
    assert rel < 1e-9
    assert e["total"] == pytest.approx(total_parts, rel=1e-12)


# --------------------------------------------------------------------------- (h)
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_exact_field_solves_and_matches_magpylib(model):
    prob = problem(PAPER, 3.924, 4, "+z", "magnet.field=\"exact\"")
    res = forward_result(prob, model)
    assert res["status"] == "solved", res.get("reason")
    m = prob.magnet
    rot, _ = Rotation.align_vectors([m.direction], [[0.0, 0.0, 1.0]])
    cyl = magpylib.magnet.Cylinder(polarization=(0.0, 0.0, m.remanence),
                                   dimension=(m.diameter, m.length), position=m.position,
                                   orientation=rot)
    tip = np.asarray(res["tube_tip"])
    b_ref = cyl.getB(tip)
    b = np.asarray(res["field_at_tube_tip"])
    rel = float(np.linalg.norm(b - b_ref) / np.linalg.norm(b_ref))
    dip = forward_result(problem(PAPER, 3.924, 4, "+z"), model)
    moved = float(np.abs(np.asarray(dip["balls"]) - np.asarray(res["balls"])).max())
    print(f"\n(h) {model}: |B| at tube tip {np.linalg.norm(b) * 1e3:.3f} mT, vs magpylib {rel:.1e};"
          f" exact vs dipole model moves the balls by {moved * 1e3:.3f} mm")
    assert rel < 1e-6


# --------------------------------------------------------------------------- 24 cases
@pytest.mark.slow
@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_paper_24_configurations_solve_cold(model):
    bad, rows = [], []
    for tension in TENSIONS:
        for extended in (4, 8):
            for direction in ("+y", "-y", "+z", "-z"):
                prob = load_problem(PAPER, [f"tube.tendons.0.tension={tension}",
                                            f"chain.extended_balls={extended}",
                                            f"magnet.direction={DIRECTIONS[direction]}"])
                res = forward_result(prob, model)
                rows.append((tension, extended, direction, res["status"], res["stable"],
                             res["solver"]["iterations"], res["active_contacts"]))
                if res["status"] != "solved":
                    bad.append(rows[-1])
    print(f"\n24 configurations, {model}:")
    for r in rows:
        print("  ", r)
    assert not bad, bad
