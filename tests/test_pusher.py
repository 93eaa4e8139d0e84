"""The pusher wire convention `chain.pusher` (coupled model; docs/model.md, 'The pusher wire
convention').

* "fixed_wire" must reproduce the coupled results of the 24 paper cases recorded before the
  convention existed: tests/data/coupled_fixed_wire_24.json, written at commit
  6ba72ddaa1ae092dd8eaee0bcf236b5fbc6d84f3 (the wire of fixed, unloaded length).
* "fixed_wire", independently of the NLP's wire row: the wire's length measured on the
  solved centreline (a cubic spline through the reported nodes, arc length by quadrature,
  plus the proximal ball's offset along the tangent) is the unloaded s_p = L - (N - n - 1) d,
  and the column sticks out of the tip by the tube's axial shortening L - int_0^L |p'| ds.
* "tip": the most distal inside ball's centre is the tube tip (1e-9 m); and the solution is
  the fixed-wire equilibrium at the wire length it reports, up to the load path of the
  holding force T (at the tip rather than along the lumen): the tube's axial force differs
  by T, so the column sits T L / (E A) off the tip and the tube tips differ by at most that.
"""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.interpolate import CubicSpline

from hybrid_casadi.batch import load_batch
from hybrid_casadi.problem import build_problem, load_problem
from hybrid_casadi.statics import forward_result, result_object, solve_forward
from hybrid_casadi.validation import ProblemError

ROOT = Path(__file__).resolve().parents[1]
BATCH = ROOT / "problems" / "experiments_24.toml"
PAPER = ROOT / "problems" / "paper.toml"
FIXTURE = json.loads((Path(__file__).parent / "data" / "coupled_fixed_wire_24.json").read_text())


def case_problem(index: int, pusher: str):
    case = load_batch(BATCH).cases[index]
    doc = copy.deepcopy(case.doc)
    doc["chain"]["pusher"] = pusher
    return build_problem(doc, str(BATCH))


def solved(problem, model="coupled"):
    res = forward_result(problem, model)
    assert res["status"] == "solved", res.get("reason")
    return res


def centreline_spline(res):
    c = np.asarray(res["centerline"])
    return c[:, 0], CubicSpline(c[:, 0], c[:, 1:])


def loaded_arc(spline, a: float, b: float) -> float:
    if b <= a:
        return 0.0
    d = spline.derivative()
    return quad(lambda s: float(np.linalg.norm(d(s))), a, b, limit=200, epsabs=1e-13)[0]


def check_fixed_wire(index: int):
    prob = case_problem(index, "fixed_wire")
    res = solved(prob)
    ref = FIXTURE["cases"][index]
    assert ref["index"] == index and ref["status"] == "solved"
    for key in ("tip", "tube_tip"):
        assert np.abs(np.asarray(res[key]) - ref[key]).max() < 1e-9, key
    n_in = prob.chain.inside_balls
    proxy = res["balls"][n_in]  # the first extended ball (batch.py's tube-tip proxy)
    assert np.abs(np.asarray(proxy) - ref["tube_tip_proxy"]).max() < 1e-9
    assert abs(res["wire_tension"] - ref["wire_tension"]) < 1e-9
    # independent: the wire's length on the solved centreline, and the protrusion
    L, d = prob.tube.length, prob.chain.ball_diameter
    s_p = L - (n_in - 1) * d
    s, sp = centreline_spline(res)
    P0 = np.asarray(res["balls"][0])
    t0 = sp(s_p, 1) / np.linalg.norm(sp(s_p, 1))
    wire = loaded_arc(sp, 0.0, s_p) + float((P0 - sp(s_p)) @ t0)
    assert abs(wire - s_p) < 1e-5
    assert abs(res["wire_length"] - s_p) < 1e-12
    shortening = L - loaded_arc(sp, 0.0, L)
    assert abs(res["protrusion"] - shortening) < 1e-5
    tip_t = np.asarray(res["tube_tip_rotation"])[:, 2]
    along = float((np.asarray(res["balls"][n_in - 1]) - res["tube_tip"]) @ tip_t)
    assert abs(along - res["protrusion"]) < 1e-12
    return res, wire - s_p, res["protrusion"] - shortening


def check_tip(index: int):
    prob = case_problem(index, "tip")
    res = solved(prob)
    n_in = prob.chain.inside_balls
    gap = float(np.linalg.norm(np.asarray(res["balls"][n_in - 1]) - res["tube_tip"]))
    assert gap < 1e-9
    assert abs(res["protrusion"]) < 1e-9
    assert res["stable"] is True
    # the fixed-wire equilibrium at the wire length "tip" reports
    fixed = replace(prob, chain=replace(prob.chain, pusher="fixed_wire"))
    fm, rep, p, nodes_s = solve_forward(fixed, "coupled")
    p[fm.par.slice("wire_length")] = res["wire_length"]
    rep = fm.nlp.solve(rep.x, p, lam_g0=rep.lam_g)
    other = result_object(fixed, "coupled", fm, rep, p, nodes_s, 0.0)
    assert other["status"] == "solved"
    T = res["wire_tension"]
    shift = T * prob.tube.length / (prob.tube.youngs_modulus * prob.tube.area)
    assert abs(other["protrusion"] - shift) < 0.02 * abs(shift) + 1e-9
    assert abs(other["wire_tension"] - T) < 1e-3 * abs(T) + 1e-7
    # the tube tip moves by the axial shift; the chain's end also turns a little with it
    assert np.abs(np.asarray(other["tube_tip"]) - res["tube_tip"]).max() < 1.05 * abs(shift) + 1e-9
    assert np.abs(np.asarray(other["tip"]) - res["tip"]).max() < 2.0 * abs(shift) + 1e-9
    return res, gap, shift


def test_fixed_wire_reproduces_the_24_recorded_cases_and_keeps_its_length():
    worst = {"wire": 0.0, "protrusion": 0.0, "max_protrusion": 0.0}
    for index in range(24):
        res, e_wire, e_prot = check_fixed_wire(index)
        worst["wire"] = max(worst["wire"], abs(e_wire))
        worst["protrusion"] = max(worst["protrusion"], abs(e_prot))
        worst["max_protrusion"] = max(worst["max_protrusion"], abs(res["protrusion"]))
    print("\nfixed_wire, 24 cases, worst:", {k: f"{v:.2e} m" for k, v in worst.items()})


def test_tip_puts_the_distal_inside_ball_at_the_tube_tip_in_the_24_cases():
    worst = {"gap": 0.0, "shift": 0.0}
    for index in range(24):
        _, gap, shift = check_tip(index)
        worst["gap"] = max(worst["gap"], gap)
        worst["shift"] = max(worst["shift"], abs(shift))
    print("\ntip, 24 cases, worst:", {k: f"{v:.2e} m" for k, v in worst.items()})


def test_high_tension_fixed_wire_pushes_the_column_out_by_the_shortening():
    """13.7 N on E = 47.38 MPa: about 1.6 mm out with the fixed wire, none with "tip"."""
    res = {m: solved(case_problem(22, m)) for m in ("fixed_wire", "tip")}
    tension = 13.734
    prob = case_problem(22, "tip")
    strain = tension / (prob.tube.youngs_modulus * prob.tube.area)
    assert 1.4e-3 < res["fixed_wire"]["protrusion"] < 1.7e-3
    assert abs(res["fixed_wire"]["protrusion"] - strain * prob.tube.length) < 0.1 * strain * prob.tube.length
    assert abs(res["tip"]["protrusion"]) < 1e-9
    # the wire is shorter by the same amount in the loaded state
    assert abs(res["fixed_wire"]["wire_length"] - res["tip"]["wire_length"]
               - res["fixed_wire"]["protrusion"]) < 2e-5


def test_sequential_and_tube_alone_report_nulls():
    prob = load_problem(PAPER, ["tube.tendons.0.tension=3.924", "chain.pusher=fixed_wire"])
    seq = solved(prob, "sequential")
    assert seq["wire_length"] is None and seq["wire_tension"] is None
    assert abs(seq["protrusion"]) < 1e-12  # the inside balls sit on their stations
    again = solved(load_problem(PAPER, ["tube.tendons.0.tension=3.924"]), "sequential")
    assert np.abs(np.asarray(again["balls"]) - seq["balls"]).max() == 0.0  # the key has no effect
    tube = solved(load_problem(PAPER, ["chain.total_balls=0"]), "coupled")
    assert tube["wire_length"] is None and tube["protrusion"] is None


def test_no_inside_ball_has_no_pusher():
    res = solved(load_problem(PAPER, ["chain.extended_balls=10", "tube.tendons.0.tension=3.924"]))
    assert res["wire_length"] is None and res["protrusion"] is None and res["wire_tension"] is None


def test_bad_pusher_is_a_one_line_error():
    with pytest.raises(ProblemError, match=r"chain\.pusher: must be one of 'tip', 'fixed_wire'"):
        load_problem(PAPER, ["chain.pusher=wire"])
    out = subprocess.run([sys.executable, "-m", "hybrid_casadi", "forward", str(PAPER), "--model", "coupled",
                          "--set", "chain.pusher=\"fixed\"", "--json"], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stdout == "" and len(out.stderr.strip().splitlines()) == 1
    assert "chain.pusher" in out.stderr and "Traceback" not in out.stderr
