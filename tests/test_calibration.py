"""Calibration (hybrid_casadi/calibration.py): recover known parameters from synthetic
measurements made by the model at perturbed parameters (hc.with_values + hc.forward, the
validated public route), with and without 0.5 mm noise."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

import hybrid_casadi as hc
from hybrid_casadi.calibration import calibrate_cases

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper.toml"
E0, G0 = 47.38e6, 34.13e6
TRUE = {"tube.youngs_modulus": 1.1 * E0, "tube.shear_modulus": 0.9 * G0, "tube.tendons.0.angle": -0.4677 + 0.05,
        "magnet.position": [0.003, -0.002, 0.2516 + 0.005], "magnet.remanence": 1.43}
FIVE = ["tube.youngs_modulus", "tube.shear_modulus", "tube.tendons.0.angle", "magnet.position", "magnet.remanence"]


def cases(tensions=(0.0, 3.924, 13.734), directions=([0, 1, 0], [0, -1, 0])):
    return [hc.load_problem(PAPER, {"tube.tendons.0.tension": t, "magnet.direction": d})
            for t in tensions for d in directions]


def synthetic(problems, true: dict, noise: float, seed: int, model="sequential"):
    rng = np.random.default_rng(seed)
    out = []
    for pr in problems:
        r = hc.forward(hc.with_values(pr, true), model=model)
        assert r.solved
        y = np.concatenate([r.balls[pr.chain.inside_balls], r.tip])
        out.append(y + noise * rng.normal(size=6))
    return out


def flat_true(names):
    vals = []
    for n in names:
        if n.startswith("magnet.position["):
            vals.append(TRUE["magnet.position"][int(n[-2])])
        else:
            vals.append(TRUE[n])
    return np.array(vals)


def test_noise_free_recovery_quick():
    """Three parameters, three cases, no noise: recovered to 1e-6 relative."""
    probs = cases(tensions=(0.0, 3.924, 13.734), directions=([0, 1, 0],))
    names = ["tube.youngs_modulus", "tube.tendons.0.angle", "magnet.position[2]"]
    true = {k: TRUE[k] for k in names[:2]} | {"magnet.position": [0.0, 0.0, TRUE["magnet.position"][2]]}
    res = calibrate_cases(probs, synthetic(probs, true, 0.0, 0), names)
    est = np.array(res["estimate"])
    ref = np.array([TRUE[names[0]], TRUE[names[1]], TRUE["magnet.position"][2]])
    print(res["iterations"], res["rms_before"], res["rms_after"], (est - ref) / ref)
    assert res["status"] == "solved"
    assert np.all(np.abs(est - ref) <= 1e-6 * np.abs(ref))
    assert res["rms_before"] > 1e-3 and res["rms_after"] < 1e-9


@pytest.mark.slow
def test_five_parameters_noise_free():
    probs = cases()
    res = calibrate_cases(probs, synthetic(probs, TRUE, 0.0, 0), FIVE)
    est, ref = np.array(res["estimate"]), flat_true(res["fit"])
    print(dict(zip(res["fit"], (est - ref) / ref, strict=True)))
    assert np.all(np.abs(est - ref) <= 1e-6 * np.abs(ref))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_five_parameters_with_noise_within_three_standard_errors(seed):
    """0.5 mm noise on every coordinate: each estimate within 3 standard errors of the truth,
    and the residual sigma estimates the noise."""
    probs = cases(tensions=(0.0, 3.924, 13.734), directions=([0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]))
    res = calibrate_cases(probs, synthetic(probs, TRUE, 5e-4, seed), FIVE)
    est, ref, se = np.array(res["estimate"]), flat_true(res["fit"]), np.array(res["standard_error"])
    z = (est - ref) / se
    print(f"\nseed {seed}: z = {np.round(z, 2).tolist()}, sigma {res['residual_sigma'] * 1e3:.3f} mm")
    assert np.all(np.abs(z) < 3.0)
    assert 0.3e-3 < res["residual_sigma"] < 0.8e-3
    corr = np.asarray(res["correlation"])
    assert np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T)


def test_cli_calibrate_writes_outputs(tmp_path, cli):
    batch = tmp_path / "b.toml"
    batch.write_text(f'base = "{PAPER}"\n[axes]\n"tube.tendons.0.tension" = [0.0, 3.924, 13.734]\n')
    probs = cases(directions=([0, 1, 0],))
    meas = synthetic(probs, {"tube.youngs_modulus": 1.05 * E0}, 0.0, 0)
    with open(tmp_path / "m.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z", "tip_x", "tip_y", "tip_z"])
        for k, y in enumerate(meas):
            w.writerow([k, *map(repr, y.tolist())])
    out = tmp_path / "out"
    res = cli("calibrate", str(batch), "--measured", str(tmp_path / "m.csv"), "--fit", "tube.youngs_modulus",
              "--out", str(out))
    assert res.returncode == 0, res.stderr
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["fit"] == ["tube.youngs_modulus"]
    assert abs(cal["estimate"][0] / (1.05 * E0) - 1) < 1e-6
    assert cal["rms_after"] < 1e-9 < cal["rms_before"]
    doc = tomllib.loads((out / "calibrated.toml").read_text())
    assert abs(doc["tube"]["youngs_modulus"] / (1.05 * E0) - 1) < 1e-6
    again = hc.load_problem(out / "calibrated.toml")
    assert again.chain.total_balls == 10 and again.tube.tendons[0].angle == -0.4677
    assert "After calibration" in (out / "table.md").read_text()
    bad = cli("calibrate", str(batch), "--measured", str(tmp_path / "m.csv"), "--fit", "tube.tendons.0.tension",
              "--out", str(out))
    assert bad.returncode == 2 and "axis of the batch" in bad.stderr


# ---------------------------------------------------------------------- centreline points
def tube_run(pr, values=None, nodes=None):
    """The public forward of a case's tube-only run (the chain removed) at ``values``."""
    over = {"chain.total_balls": 0, "chain.extended_balls": 0}
    if nodes:
        over["solver.nodes"] = nodes
    r = hc.forward(hc.with_values(hc.with_values(pr, values or {}), over))
    assert r.solved
    return np.asarray(r.data["centerline"])  # rows [s, x, y, z], m


def centreline_data(probs, true, noise, seed, every=2):
    """Synthetic centreline points: every ``every``-th node of each case's tube-only run."""
    rng = np.random.default_rng(seed)
    out = []
    for k, pr in enumerate(probs):
        for s, *xyz in tube_run(pr, true)[1::every]:
            out.append((k, s, (np.asarray(xyz) + noise * rng.normal(size=3)).tolist()))
    return out


def test_centreline_interpolation_and_its_jacobian():
    """The interpolated collocated centreline between the nodes against a tube-only run on four
    times the intervals (whose nodes include the coarse grid's midpoints), and its Jacobian
    d(point)/dE against central differences of re-solves."""
    from hybrid_casadi.calibration import centreline_points, tube_only
    from hybrid_casadi.sensitivity import kkt_sensitivity, parameter_derivative, with_parameters
    from hybrid_casadi.statics import solve_forward

    case = hc.load_problem(PAPER, {"tube.tendons.0.tension": 13.734})
    pr = tube_only(case)
    fm, rep, p, nodes_s = solve_forward(pr, "sequential")
    mid = 0.5 * (nodes_s[:-1] + nodes_s[1:])
    pts, _ = centreline_points(fm, rep.x, p, nodes_s, mid)
    fine = tube_run(case, nodes=4 * pr.solver.nodes)
    ref = np.array([fine[np.argmin(np.abs(fine[:, 0] - s)), 1:] for s in mid])
    assert np.allclose(fine[np.argmin(np.abs(fine[:, 0] - mid[3])), 0], mid[3], atol=1e-12)
    err = np.abs(pts - ref).max()
    chord = np.abs(0.5 * (np.asarray(fine[::4, 1:])[:-1] + np.asarray(fine[::4, 1:])[1:]) - ref).max()
    print(f"\ninterpolation error {err:.2e} m (the chord midpoint's: {chord:.2e} m)")
    assert err < 2e-6 and err < 0.02 * chord
    at_nodes, _ = centreline_points(fm, rep.x, p, nodes_s, nodes_s)
    assert np.allclose(at_nodes, fm.evaluate(rep.x, p)["node_p"].T, atol=1e-15)
    names = ["tube.youngs_modulus"]
    D = parameter_derivative(pr, fm, names)
    dx = kkt_sensitivity(fm, rep.x, p, rep.lam_g, D)[0]
    s = np.array([0.3, 0.77, 0.999]) * pr.tube.length
    _, J = centreline_points(fm, rep.x, p, nodes_s, s, dx, D)
    h = 1e-4 * E0
    ys = []
    for sign in (1, -1):
        q = with_parameters(pr, {"tube.youngs_modulus": E0 + sign * h})
        f2, r2, p2, n2 = solve_forward(q, "sequential")
        ys.append(centreline_points(f2, r2.x, p2, n2, s)[0])
    fd = (ys[0] - ys[1]) / (2 * h)
    assert np.abs(fd - J[:, :, 0]).max() < 1e-4 * np.abs(J).max()


def test_e_from_centreline_points_noise_free():
    """Tube-only centreline points (no tip rows) made at E + 10 %: E recovered to 1e-6."""
    probs = cases(tensions=(3.924, 13.734), directions=([0, 1, 0],))
    true = {"tube.youngs_modulus": 1.1 * E0}
    res = calibrate_cases(probs, [None] * len(probs), ["tube.youngs_modulus"],
                          centreline=centreline_data(probs, true, 0.0, 0, every=4))
    print(res["estimate"], res["rms_before"], res["rms_after"], res["centreline_points"])
    assert res["status"] == "solved" and res["centreline_points"] == 10
    assert abs(res["estimate"][0] / (1.1 * E0) - 1) < 1e-6
    assert res["rms_after"] < 1e-9 < 1e-4 < res["rms_before"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_e_from_noisy_centreline_points_within_three_standard_errors(seed):
    probs = cases(tensions=(3.924, 13.734), directions=([0, 1, 0],))
    true = {"tube.youngs_modulus": 0.9 * E0}
    res = calibrate_cases(probs, [None] * len(probs), ["tube.youngs_modulus"],
                          centreline=centreline_data(probs, true, 5e-4, seed))
    z = (res["estimate"][0] - 0.9 * E0) / res["standard_error"][0]
    print(f"\nseed {seed}: E {res['estimate'][0]:.5g} +- {res['standard_error'][0]:.3g}, z = {z:.2f}, "
          f"sigma {res['residual_sigma'] * 1e3:.3f} mm")
    assert abs(z) < 3.0 and 0.3e-3 < res["residual_sigma"] < 0.8e-3


def test_cli_calibrate_with_centreline_rows_and_malformed_rows(tmp_path, cli):
    batch = tmp_path / "b.toml"
    batch.write_text(f'base = "{PAPER}"\n[axes]\n"tube.tendons.0.tension" = [3.924, 13.734]\n')
    probs = cases(tensions=(3.924, 13.734), directions=([0, 1, 0],))
    true = {"tube.youngs_modulus": 1.05 * E0}
    tips = synthetic(probs, true, 0.0, 0)
    pts = centreline_data(probs, true, 0.0, 0, every=5)
    head = ["case", "tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z", "tip_x", "tip_y", "tip_z",
            "centreline_s", "centreline_x", "centreline_y", "centreline_z"]
    rows = [[k, *map(repr, y.tolist()), "", "", "", ""] for k, y in enumerate(tips)]
    rows += [[k, "", "", "", "", "", "", repr(float(s)), *map(repr, xyz)] for k, s, xyz in pts]

    def write(name, body):
        with open(tmp_path / name, "w", newline="") as fh:
            csv.writer(fh).writerows([head, *body])
        return str(tmp_path / name)

    out = tmp_path / "out"
    res = cli("calibrate", str(batch), "--measured", write("m.csv", rows), "--fit", "tube.youngs_modulus",
              "--out", str(out))
    assert res.returncode == 0, res.stderr
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["centreline_points"] == len(pts) and cal["measured_coordinates"] == 12 + 3 * len(pts)
    assert abs(cal["estimate"][0] / (1.05 * E0) - 1) < 1e-6
    assert "After calibration" in (out / "table.md").read_text()
    n_tip = len(tips)
    bad_rows = [
        (rows[:n_tip + 1] + [[0, "", "", "", "", "", "", "0.05", "0.0", "x", "0.05"]], "column centreline_y: 'x'"),
        (rows[:n_tip + 1] + [[1, "", "", "", "", "", "", "0.05", "0.0", "", "0.05"]], "centreline_y: empty"),
        (rows[:n_tip + 1] + [[0, *rows[0][1:7], "0.05", "0.0", "0.0", "0.05"]], "either a case's tip row"),
        (rows[:n_tip + 1] + [[0, "", "", "", "", "", "", "-0.01", "0.0", "0.0", "0.05"]], "must be >= 0"),
        (rows[:n_tip + 1] + [[0, "", "", "", "", "", "", "5.0", "0.0", "0.0", "0.05"]], "beyond the tube's length"),
        (rows[:n_tip + 1] + [[7, "", "", "", "", "", "", "0.05", "0.0", "0.0", "0.05"]], "unknown case"),
    ]
    bad_line = n_tip + 3  # the header, the tip rows, one good centreline row, then the bad one
    from hybrid_casadi.calibration import calibrate_batch
    from hybrid_casadi.validation import ProblemError

    for body, words in bad_rows[:-1]:  # in process (the CLI's exit 2 and one line: below)
        with pytest.raises(ProblemError) as info:
            calibrate_batch(batch, write("bad.csv", body), "tube.youngs_modulus")
        msg = str(info.value)
        assert f"line {bad_line}" in msg and words in msg and "\n" not in msg, (words, msg)
    bad = cli("calibrate", str(batch), "--measured", write("bad.csv", bad_rows[-1][0]), "--fit",
              "tube.youngs_modulus", "--out", str(out))
    assert bad.returncode == 2 and bad_rows[-1][1] in bad.stderr and f"line {bad_line}" in bad.stderr
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
