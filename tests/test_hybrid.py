"""The coupled model (one NLP: tube + chain + lumen + pusher wire) against an independent
fixed-point iteration (`hybrid_casadi.reference.coupled.fixed_point`).

Reference model (the same physics as `hybrid_casadi.nlp`'s docstring states, derived there
from each body's equilibrium, not from the package's KKT system):

* inside ball k (proximal first) sits in a frictionless lumen at P_k = p(s_k) + d xi_k t(s_k),
  s_k = L - (n_in - 1 - k) d, t = R e3 (the ball slides along the tangent line of its station);
* consecutive balls touch: |P_k - P_{k-1}| = d fixes xi_k given xi_{k-1};
* the pusher wire has the fixed length s_0 and holds ball 0: int_0^{s_0} |p'| ds + d xi_0 = s_0
  (`chain.pusher = "fixed_wire"`; the "tip" convention is checked in `test_pusher`);
* f_i = -dU/dP_i (magnetic + gravity, U the independent energy of `reference.chain`) is the
  force on ball i; the extended chain (free, rigid links, in equilibrium with the inside
  balls held) pushes the distal inside ball with the sum F_X of the forces on its balls;
* column, from the distal inside ball back: with c_k e_k the force of ball k-1 on ball k
  (e_k = unit(P_k - P_{k-1})) and carry_k the force of ball k+1 (F_X for the last), the
  lumen can only push normally, so t_k . (f_k + carry_k + c_k e_k) = 0 gives c_k; at
  ball 0 the wire's pull -T t_0 closes it: T = t_0 . (f_0 + carry_0) (T > 0 pulls back);
* the tube gets, at each station, the ball's total non-lumen force
  G_k = f_k + carry_k + c_k e_k (the lumen reaction; for k = 0 plus the axial T t_0),
  applied at P_k (a moment (d xi_k t_k) x G_k about p(s_k)), and the wire as a zero-offset
  tendon of tension T terminated at s_0 (`shoot(wire=(s_0, T))`). The axial T t_0 at s_0
  cancels the wire's termination pull, so the tube is loaded by the normal lumen
  reactions and the wire's distributed pressure only, as it should be: the wire's
  tension is reacted at the handle.

Iterate: tube by `reference.shooting.shoot` with these loads -> xi from the wire and
contact geometry -> chain minimum (`reference.chain.ChainMin`) -> loads, until nothing moves.
Measured errors are printed (`pytest -s`).
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import LITERAL, PAPER, problem

from hybrid_casadi.reference.coupled import fixed_point
from hybrid_casadi.statics import forward_result


def compare(prob, label, tol_ball=1e-6, tol_T=None):
    res = forward_result(prob, "coupled")
    assert res["status"] == "solved", res.get("reason")
    assert res["active_contacts"] == [], "the reference has no contact constraints"
    fp = fixed_point(prob)
    e_ball = float(np.abs(np.asarray(res["balls"]) - fp["balls"]).max())
    e_tip = float(np.abs(np.asarray(res["tube_tip"]) - fp["tube_tip"]).max())
    e_T = abs(res["wire_tension"] - fp["T"])
    print(f"\n{label}: fixed point {fp['iterations']} it ({fp['seconds']:.1f} s); balls {e_ball:.2e} m,"
          f" tube tip {e_tip:.2e} m; wire T NLP {res['wire_tension'] * 1e3:.4f} mN vs"
          f" reference {fp['T'] * 1e3:.4f} mN (diff {e_T:.1e} N); xi {np.round(fp['xi'], 4)}")
    assert fp["min_eig"] > 0
    assert e_ball < tol_ball
    assert e_tip < tol_ball
    assert e_T < (tol_T if tol_T is not None else 1e-4 * max(abs(fp["T"]), 1e-2))
    return res, fp


SLOW = pytest.mark.slow
FIXED_POINT_CASES = [
    pytest.param(LITERAL, 3.924, 4, "-y", id="literal-3.924-4--y", marks=SLOW),  # paper-3.924 stays quick
    pytest.param(LITERAL, 13.734, 8, "+y", id="literal-13.734-8-+y", marks=SLOW),
    pytest.param(LITERAL, 0.0, 4, "+z", id="literal-0.0-4-+z", marks=SLOW),
    pytest.param(PAPER, 3.924, 4, "+y", id="paper-3.924-4-+y"),
    pytest.param(PAPER, 13.734, 8, "+z", id="paper-13.734-8-+z", marks=SLOW),
    pytest.param(PAPER, 0.0, 8, "-y", id="paper-0.0-8--y", marks=SLOW),
]


@pytest.mark.parametrize("path,tension,extended,direction", FIXED_POINT_CASES)
def test_coupled_matches_fixed_point(path, tension, extended, direction):
    """Stiff (literal) and soft (paper) tubes: the coupled NLP equals the fixed point."""
    prob = problem(path, tension, extended, direction, "chain.pusher=fixed_wire", nodes=40)
    compare(prob, f"{'literal' if path == LITERAL else 'paper'} {tension} N, {extended} ext, {direction}")


def test_coupled_on_very_stiff_tube_equals_sequential():
    """E x 1000: the chain cannot deflect the tube, so coupled -> sequential."""
    diffs = {}
    for scale in (1.0, 1000.0):
        prob = problem(PAPER, 3.924, 4, "+y", f"tube.youngs_modulus={47.38e6 * scale}",
                       f"tube.shear_modulus={34.13e6 * scale}")
        seq = forward_result(prob, "sequential")
        cpl = forward_result(prob, "coupled")
        assert seq["status"] == cpl["status"] == "solved"
        diffs[scale] = (float(np.abs(np.asarray(seq["balls"]) - np.asarray(cpl["balls"])).max()),
                        float(np.abs(np.asarray(seq["tube_tip"]) - np.asarray(cpl["tube_tip"])).max()))
    print(f"\ncoupled - sequential: soft tube balls {diffs[1.0][0]:.2e} m / tip {diffs[1.0][1]:.2e} m;"
          f" E x 1000: balls {diffs[1000.0][0]:.2e} m / tip {diffs[1000.0][1]:.2e} m")
    assert diffs[1.0][0] > 1e-4  # the coupling is not small on the soft tube (docs/model.md, 'Chain physics')
    assert diffs[1000.0][0] < 2e-3 * diffs[1.0][0] + 1e-8
    assert diffs[1000.0][1] < 2e-3 * diffs[1.0][1] + 1e-8
