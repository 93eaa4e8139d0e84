"""The coupled model (one NLP: tube + chain + lumen + pusher wire) against an independent
fixed-point iteration written here.

Reference model (the same physics as `hybrid_casadi.nlp`'s docstring states, derived here
from each body's equilibrium, not from the package's KKT system):

* inside ball k (proximal first) sits in a frictionless lumen at P_k = p(s_k) + d xi_k t(s_k),
  s_k = L - (n_in - 1 - k) d, t = R e3 (the ball slides along the tangent line of its station);
* consecutive balls touch: |P_k - P_{k-1}| = d fixes xi_k given xi_{k-1};
* the pusher wire has the fixed length s_0 and holds ball 0: int_0^{s_0} |p'| ds + d xi_0 = s_0
  (`chain.pusher = "fixed_wire"`; the "tip" convention is checked in `test_pusher`);
* f_i = -dU/dP_i (magnetic + gravity, U the independent energy of `test_chain`) is the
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

Iterate: tube by `reference_shooting.shoot` with these loads -> xi from the wire and
contact geometry -> chain minimum (`test_chain.ChainMin`) -> loads, until nothing moves.
Measured errors are printed (`pytest -s`).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_casadi.statics import forward_result

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reference_shooting import shoot  # noqa: E402
from test_chain import LITERAL, PAPER, ChainMin, ChainRef, problem, straight_start  # noqa: E402


def _unit(v):
    return v / np.linalg.norm(v)


def inside_positions(p, t, d, xi0):
    """Inside ball centres from the station points p (n,3), tangents t (n,3) and xi_0."""
    xi = [xi0]
    P = [p[0] + d * xi0 * t[0]]
    for k in range(1, len(p)):
        a = p[k] - P[-1]
        at = float(a @ t[k])
        x = (-at + np.sqrt(at * at - a @ a + d * d)) / d
        xi.append(x)
        P.append(p[k] + d * x * t[k])
    return np.array(P), np.array(xi)


def column_loads(ref: ChainRef, P, M, t):
    """(G_k (n_in, 3), T, F_X): the tube's point loads, the wire tension, the extended push."""
    n_in = ref.n_in
    f = ref.forces(P, M)
    F_X = f[n_in:].sum(axis=0)
    G = np.zeros((n_in, 3))
    carry = F_X.copy()
    T = None
    for k in range(n_in - 1, -1, -1):
        tot = f[k] + carry
        if k > 0:
            e = _unit(P[k] - P[k - 1])
            c = -float(t[k] @ tot) / float(t[k] @ e)
            G[k] = tot + c * e
            carry = -c * e
        else:
            T = float(t[0] @ tot)
            G[0] = tot
    return G, T, F_X


def fixed_point(prob, tol=1e-9, relax=1.0, max_iter=80, verbose=False):
    """The independent coupled equilibrium. Returns dict(balls, dipoles, tube_tip, T, ...)."""
    ref = ChainRef(prob)
    L, d, n_in = prob.tube.length, ref.d, ref.n_in
    s_in = np.array([L - k * d for k in range(n_in - 1, -1, -1)])
    s_w = float(s_in[0])
    s_eval = np.unique(np.concatenate([np.linspace(0.0, s_w, 1201), s_in, [L]]))
    i_in = [int(np.argmin(np.abs(s_eval - s))) for s in s_in]
    i_w = i_in[0]
    G = np.zeros((n_in, 3))
    Mom = np.zeros((n_in, 3))
    T = 0.0
    chain, frames = None, None
    history = []
    t0 = time.perf_counter()
    for it in range(max_iter):
        loads = [(float(s), G[k], Mom[k]) for k, s in enumerate(s_in)]
        # no warm `guess`: started at the solution, MINPACK's hybr can stall ("not making
        # good progress") and shoot() then falls back to a 10x dearer load continuation
        sh = shoot(prob, extra_point_loads=loads, wire=(s_w, T) if T != 0.0 else None,
                   s_eval=s_eval, rtol=1e-11, atol=1e-13)
        p, R = sh["p"], sh["R"]
        arc = float(np.sum(np.linalg.norm(np.diff(p[: i_w + 1], axis=0), axis=1)))
        xi0 = (s_w - arc) / d
        t = R[i_in][:, :, 2]
        P_in, xi = inside_positions(p[i_in], t, d, xi0)
        if frames is None:
            frames = straight_start(ref, sh["tip"], sh["tip_R"][:, 2], list(t))
        cm = ChainMin(ref, P_in, *frames)
        chain = cm.solve(None)
        P, M = chain["balls"], chain["dipoles"]
        frames = (np.diff(P[n_in - 1:], axis=0), M)
        G_new, T_new, F_X = column_loads(ref, P, M, t)
        Mom_new = np.cross(d * xi[:, None] * t, G_new)
        change = max(np.abs(G_new - G).max(), abs(T_new - T), np.abs(Mom_new - Mom).max() / d)
        history.append((it, change, sh["tip"].copy()))
        if verbose:
            print(f"   it {it}: load change {change:.2e} N, tip {sh['tip']}")
        G = relax * G_new + (1 - relax) * G
        Mom = relax * Mom_new + (1 - relax) * Mom
        T = relax * T_new + (1 - relax) * T
        if change < tol:
            break
    else:
        raise RuntimeError(f"fixed point did not converge: {history[-3:]}")
    return {"balls": P, "dipoles": M, "tube_tip": sh["tip"], "T": T_new, "xi": xi,
            "F_X": F_X, "iterations": it + 1, "seconds": time.perf_counter() - t0,
            "grad": chain["grad"], "min_eig": chain["min_eig"], "loads": G}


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
    pytest.param(LITERAL, 3.924, 4, "-y", id="literal-3.924-4--y"),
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
    assert diffs[1.0][0] > 1e-4  # the coupling is not small on the soft tube (NOTES 5)
    assert diffs[1000.0][0] < 2e-3 * diffs[1.0][0] + 1e-8
    assert diffs[1000.0][1] < 2e-3 * diffs[1.0][1] + 1e-8
