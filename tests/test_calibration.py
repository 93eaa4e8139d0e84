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
