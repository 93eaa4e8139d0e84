"""The sequential model (tube first, then the chain on it) against an independent reference.

Reference (none of the package's numerics; `hybrid_casadi.reference.chain`):

* the tube alone, solved by the package's tube model on the same grid (zero point loads at
  the inside balls' arc lengths put those on nodes), must equal the sequential model's tube
  (the chain cannot load it there) to 1e-9 m, and the sequential model's inside balls must
  sit on its centreline nodes at s = L - k d;
* the chain's equilibrium is re-found by an unconstrained minimisation of
  U = U_e + U_b + U_g written with numpy (point dipoles, mu0 = 4e-7 pi, mu = Br V / mu0,
  the external magnet a point dipole of moment mu_e * direction), parametrised by two
  spherical angles per extended link (each extended ball = previous + d * unit vector) and
  two per dipole (inside balls' too). Gradients by complex step (exact to rounding),
  BFGS then a Newton polish on a finite-difference Hessian of the exact gradient; the
  minimum is checked positive definite. Started from the package's solution perturbed and
  from the straight closed-form chain (along the external field at the tube tip).

The reference is `hybrid_casadi.reference.chain` (also used by `test_hybrid.py`, `test_physics.py`
and `scripts/bench_hybrid.py`).
Measured errors are printed (`pytest -s`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers import LITERAL, PAPER, TENSIONS, problem

from hybrid_casadi.params import PointLoad
from hybrid_casadi.reference.chain import ChainMin, ChainRef, straight_start
from hybrid_casadi.statics import forward_result


def package_start(ref: ChainRef, res, rng, scale=0.05):
    """The package's solution, returned as frames plus a random angle perturbation."""
    P = np.asarray(res["balls"])
    links = np.diff(P[ref.n_in - 1:], axis=0)
    x0 = scale * rng.normal(size=2 * ref.n_ext + 2 * ref.n_all)
    return links, np.asarray(res["dipoles"]), x0


def tube_alone(prob):
    """The tube without the chain, on the same grid (zero point loads at the ball stations)."""
    L, d = prob.tube.length, prob.chain.ball_diameter
    n_in = prob.chain.inside_balls
    loads = tuple(PointLoad(L - k * d) for k in range(n_in - 1, 0, -1))
    return forward_result(replace(prob, chain=None, loads=loads), "tube")


def node_frames(res):
    """(s, points (n,3)) of a result's centreline."""
    c = np.asarray(res["centerline"])
    return c[:, 0], c[:, 1:]


# ---------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------
def check_sequential(prob, rng, label=""):
    seq = forward_result(prob, "sequential")
    assert seq["status"] == "solved", seq.get("reason")
    assert seq["active_contacts"] == [], "reference is unconstrained; pick an inactive case"
    alone = tube_alone(prob)
    s_seq, p_seq = node_frames(seq)
    s_alone, p_alone = node_frames(alone)
    assert np.abs(s_seq - s_alone).max() < 1e-15
    tube_err = float(np.abs(p_seq - p_alone).max())
    assert tube_err < 1e-9
    assert np.abs(np.asarray(seq["tube_tip_rotation"])
                  - np.asarray(alone["tube_tip_rotation"])).max() < 1e-9

    ref = ChainRef(prob)
    L, d = prob.tube.length, ref.d
    balls = np.asarray(seq["balls"])
    # inside balls on the tube-alone centreline nodes at s = L - k d, proximal first
    idx = [int(np.argmin(np.abs(s_alone - (L - k * d)))) for k in range(ref.n_in - 1, -1, -1)]
    assert np.abs(s_alone[idx] - [L - k * d for k in range(ref.n_in - 1, -1, -1)]).max() < 1e-12
    on_line = float(np.abs(balls[: ref.n_in] - p_alone[idx]).max())
    assert on_line < 1e-9
    P_in = p_alone[idx]

    errs = {}
    # (1) the package's solution, perturbed
    links, dips, x0 = package_start(ref, seq, rng)
    sol = ChainMin(ref, P_in, links, dips).solve(x0)
    errs["perturbed"] = sol
    # (2) the straight closed-form chain
    tang = np.diff(p_alone, axis=0)  # node tangent: from the returned rotation at the tip,
    tip_R = np.asarray(alone["tube_tip_rotation"])  # chord directions inside (start only)
    t_in = [tang[max(j - 1, 0)] / np.linalg.norm(tang[max(j - 1, 0)]) for j in idx]
    links, dips = straight_start(ref, p_alone[-1], tip_R[:, 2], t_in)
    sol2 = ChainMin(ref, P_in, links, dips).solve(None)
    errs["straight"] = sol2
    out = []
    for name, s in errs.items():
        e_ball = float(np.abs(s["balls"] - balls).max())
        e_dip = float(np.abs(s["dipoles"] - np.asarray(seq["dipoles"])).max())
        e_en = abs(s["energy"] - (seq["energy"]["magnetic"] + seq["energy"]["chain_gravitational"]))
        out.append((name, e_ball, e_dip, e_en, s["grad"], s["min_eig"]))
    print(f"\n{label}: tube vs tube-alone {tube_err:.1e} m, inside on nodes {on_line:.1e} m")
    for name, e_ball, e_dip, e_en, g, eig in out:
        print(f"   start {name:9s}: balls {e_ball:.2e} m, dipoles {e_dip:.2e}, energy {e_en:.1e} J,"
              f" |grad| {g:.1e}, min eig {eig:.2e}")
    for name, s in errs.items():
        P = s["balls"]
        gap = min(np.linalg.norm(P[j] - P[i]) for i in range(ref.n_all)
                  for j in range(i + 2, ref.n_all))
        assert gap > d, (name, "non-adjacent overlap")
    for name, e_ball, e_dip, _, g, eig in out:
        assert g < 1e-9, name
        assert eig > 0, name
        assert e_ball < 1e-7, (name, e_ball)
        assert e_dip < 1e-5, (name, e_dip)
    return seq, out


FAST = [(0.0, 4, "+y"), (3.924, 8, "+z"), (13.734, 4, "-y"), (13.734, 8, "+y")]
FULL = [(t, n, dr) for t in TENSIONS for n in (4, 8) for dr in ("+y", "+z")]


@pytest.mark.parametrize("tension,extended,direction", FAST)
def test_sequential_matches_independent_chain_minimum(tension, extended, direction):
    prob = problem(PAPER, tension, extended, direction)
    check_sequential(prob, np.random.default_rng(1), f"paper {tension} N, {extended} ext, {direction}")


@pytest.mark.slow
@pytest.mark.parametrize("tension,extended,direction",
                         [c for c in FULL if c not in FAST])
def test_sequential_matches_independent_chain_minimum_grid(tension, extended, direction):
    prob = problem(PAPER, tension, extended, direction)
    check_sequential(prob, np.random.default_rng(2), f"paper {tension} N, {extended} ext, {direction}")


def test_sequential_literal_precurved_tube():
    """The stiff precurved tube, one case: the same reference."""
    prob = problem(LITERAL, 3.924, 4, "-y")
    check_sequential(prob, np.random.default_rng(3), "literal 3.924 N, 4 ext, -y")


def test_reference_energy_matches_package_formula():
    """The reference energy of the package's returned balls/dipoles equals the reported parts
    (a check of the reference itself as much as of the package)."""
    prob = problem(PAPER, 3.924, 4, "+y")
    seq = forward_result(prob, "sequential")
    ref = ChainRef(prob)
    parts = ref.parts(np.asarray(seq["balls"]), np.asarray(seq["dipoles"]))
    for k in ("magnetic_external", "magnetic_internal"):
        assert float(parts[k]) == pytest.approx(seq["energy"][k], rel=1e-9)
    assert float(parts["gravitational"]) == pytest.approx(seq["energy"]["chain_gravitational"],
                                                          rel=1e-9)
