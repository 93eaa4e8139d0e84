"""What a new user meets (issue 14): complete and consistent outputs, helpful --help,
manifests, reproducible runs, early errors."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import hybrid_casadi as hc
from hybrid_casadi import cli
from hybrid_casadi.document import to_document
from hybrid_casadi.problem import build_problem

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "problems" / "paper.toml")


def _cli(*args, cwd=ROOT, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hybrid_casadi", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=240, **kw)


def _numeric_paths(obj, path=""):
    """Dotted paths (list items collapsed into their list) of every numeric leaf."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numeric_paths(v, f"{path}.{k}" if path else k)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numeric_paths(v, path)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield path


def _missing_units(obj: dict) -> set[str]:
    units = obj["units"]
    missing = set()
    for path in _numeric_paths({k: v for k, v in obj.items() if k != "units"}):
        parts = path.split(".")
        if not any(".".join(parts[:i]) in units for i in range(1, len(parts) + 1)):
            missing.add(path)
    return missing


# ---------------------------------------------------------------- forward objects
@pytest.fixture(scope="module")
def three_models():
    p = hc.load_problem(PAPER, {"tube.tendons.0.tension": 3.924})
    return p, {m: json.loads(hc.forward(p, model=m).to_json()) for m in hc.MODELS}


def test_forward_same_key_set_inputs_units(three_models):
    p, rs = three_models
    keys = {m: set(r) for m, r in rs.items()}
    assert keys["closed-form"] == keys["sequential"] == keys["coupled"], keys
    for sub in ("energy", "solver", "inputs"):
        assert {m: set(r[sub]) for m, r in rs.items()}["closed-form"] == set(rs["coupled"][sub]) \
            == set(rs["sequential"][sub]), sub
    for m, r in rs.items():
        assert r["status"] == "solved", (m, r.get("reason"))
        assert _missing_units(r) == set(), m
        assert r["units"]["inputs.magnet.remanence"] == "T" and r["units"]["inputs.base_rotation"] == "rad"
        inp = r["inputs"]
        assert inp["model"] == m and inp["tendon_tensions"] == [3.924]
        assert inp["magnet"]["position"] == list(p.magnet.position) and inp["field"] == "dipole"
        assert inp["extended_balls"] == p.chain.extended_balls
        # the body frames: one rotation per centreline point, the last the tip frame
        frames = np.array(r["frames"])
        assert frames.shape == (len(r["centerline"]), 3, 3)
        assert np.allclose(frames[-1], r["tube_tip_rotation"], atol=1e-12)
        assert np.allclose(np.einsum("nji,njk->nik", frames, frames), np.eye(3), atol=1e-9)
        assert r["solver"]["build_seconds"] is not None and r["solver"]["solve_seconds"] is not None
    assert rs["closed-form"]["internal_force"] is None and rs["sequential"]["wire_tension"] is None
    n = np.array(rs["coupled"]["internal_force"])
    assert n.shape == (len(rs["coupled"]["centerline"]), 3)


def _tube_with_tip_load(model: str, force, moment, tension=0.0, gravity=(0.0, 0.0, 0.0)):
    p = hc.load_problem(PAPER, {"chain.total_balls": 0, "environment.gravity": list(gravity),
                                "tube.tendons.0.tension": tension})
    doc = to_document(p)
    doc["loads"] = [{"s": p.tube.length, "force": list(force), "moment": list(moment)}]
    return build_problem(doc, "tip_load.toml")


@pytest.mark.parametrize("model", ["sequential", "coupled"])
def test_internal_loads_tip_boundary_condition_and_base_equilibrium(model):
    """Pure tip load, no tendon tension: n(L) = F, m(L) = M (the tip boundary condition), and the
    base carries the whole load: n(0) = F + rho A g L, m(0) = (p(L) - p(0)) x F + M +
    int (p - p(0)) x rho A g ds (statics of the whole tube, integrated here by the trapezoid
    rule on a second, finer solve)."""
    F, M = np.array([0.01, 0.02, -0.03]), np.array([5e-4, -3e-4, 2e-4])
    g = np.array([-9.81, 0.0, 0.0])
    r = hc.forward(_tube_with_tip_load(model, F, M, gravity=g), model=model)
    assert r.status == "solved"
    n, m = np.array(r["internal_force"]), np.array(r["internal_moment"])
    assert np.allclose(n[-1], F, atol=1e-9) and np.allclose(m[-1], M, atol=1e-10)
    cl = r.centerline
    s, pts = cl[:, 0], cl[:, 1:]
    problem = _tube_with_tip_load(model, F, M, gravity=g)
    w = problem.tube.mass_per_length * g  # N/m
    assert np.allclose(n[0], F + w * problem.tube.length, atol=1e-9)
    # the weight's moment about the base: trapezoid on the solved nodes (O(h^2): 20 intervals)
    arm = np.cross(pts - pts[0], w)
    weight_moment = np.sum(0.5 * (arm[1:] + arm[:-1]) * np.diff(s)[:, None], axis=0)
    expect = np.cross(pts[-1] - pts[0], F) + M + weight_moment
    assert np.allclose(m[0], expect, atol=1e-3 * np.abs(weight_moment).max() + 1e-12)
    # at every node the cut carries exactly the loads distal of it (no gravity here: constant)
    r0 = hc.forward(_tube_with_tip_load(model, F, M), model=model)
    n0, m0 = np.array(r0["internal_force"]), np.array(r0["internal_moment"])
    p0 = r0.centerline[:, 1:]
    assert np.allclose(n0, F, atol=1e-9)
    assert np.allclose(m0, np.cross(p0[-1] - p0, F) + M, atol=1e-9)


def _log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (angle < pi)."""
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return angle * w / (2 * np.sin(angle))


def test_internal_loads_with_tendon_only_match_the_tendon_termination_load():
    """Tendon tension only (no external load, no gravity): the tube and tendon cut together
    carry nothing, n = m = 0 at every node, so the tube material's own load at the tip is the
    tendon termination load, n_rod(L) = -tau t(L), m_rod(L) = -(R r_i) x tau t(L). Checked
    against the constitutive law evaluated on the solved shape, independently: the uniform
    curvature u = log(R(0)^T R(L)) / L gives m_rod = R K_bt u, and the arc's length (chords of
    a circle corrected exactly) gives the stretch v3, so n_rod . t = EA (v3 - 1)."""
    tau = 5.0
    p = _tube_with_tip_load("coupled", [0, 0, 0], [0, 0, 0], tension=tau)
    r = hc.forward(p, model="coupled")
    n, m = np.array(r["internal_force"]), np.array(r["internal_moment"])
    assert np.abs(n).max() < 1e-9 and np.abs(m).max() < 1e-10
    frames, pts = np.array(r["frames"]), r.centerline[:, 1:]
    R_L, t_L = frames[-1], frames[-1][:, 2]
    r_i = np.asarray(p.tube.tendons[0].body_offset)
    K = np.asarray(p.tube.stiffness_diagonal)
    L = p.tube.length
    n_rod = n[-1] - tau * t_L
    m_rod = m[-1] - np.cross(R_L @ r_i, tau * t_L)
    u = _log_so3(frames[0].T @ R_L) / L  # body-frame curvature, uniform here
    assert np.allclose(m_rod, R_L @ (K[3:] * u), rtol=1e-6, atol=1e-12)
    dtheta = np.array([np.linalg.norm(_log_so3(a.T @ b)) for a, b in zip(frames[:-1], frames[1:], strict=True)])
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.sum(chords * (dtheta / 2) / np.sin(dtheta / 2))
    assert n_rod @ t_L == pytest.approx(K[2] * (arc / L - 1.0), rel=1e-6)


# ---------------------------------------------------------------- ik objects
def test_ik_same_key_set_and_units():
    p = hc.load_problem(PAPER)
    fk = hc.forward(p.with_tensions([9.0]), model="closed-form")
    a = json.loads(hc.inverse(p, fk.tip, fk.tip_direction, model="closed-form").to_json())
    far = json.loads(hc.inverse(p, [0.0, 0.0, 5.0], [0, 0, 1], model="sequential").to_json())
    assert set(a) == set(far)
    assert a["status"] == "solved" and far["status"] == "unreachable"
    for obj in (a, far):
        assert _missing_units(obj) == set()
    assert a["magnet"]["position"] == list(p.magnet.position)


# ---------------------------------------------------------------- Python-built parameters
def test_python_built_parameters_are_validated_like_a_file():
    p = hc.load_problem(PAPER)
    bad = dataclasses.replace(p, tube=dataclasses.replace(p.tube, length=-0.1))
    for model in hc.MODELS:
        with pytest.raises(hc.ProblemError) as exc:
            hc.forward(bad, model=model)
        assert "tube.length" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(hc.ProblemError):
        hc.inverse(bad, [0, 0, 0.1], [0, 0, 1], model="closed-form")


# ---------------------------------------------------------------- command line
SUBCOMMANDS = cli.COMMANDS  # every subcommand, including those added later


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_help_shows_defaults_units_examples_and_exit_codes(name):
    res = _cli(name, "--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())  # argparse wraps lines anywhere
    assert "examples:" in text and "exit status:" in text
    assert "(default: " in text or name == "workspace"  # workspace has no option with a default
    assert text.count(f"hybrid-casadi {name} ") >= 2  # two examples
    assert "(default: None)" not in text and "(default: False)" not in text
    if name != "batch":
        assert "(default: sequential)" in text or name == "workspace"
    assert "SI units" in text
    if name == "ik":
        assert "X_M Y_M Z_M" in text and ", m, world frame" in text
    if name == "batch":
        assert "(default: out)" in text and "(default: 1)" in text


def test_version():
    res = _cli("--version")
    assert res.returncode == 0 and res.stdout.strip() == f"hybrid-casadi {hc.__version__}"


@pytest.mark.parametrize("plot, what", [("robot.txt", "must end in"), ("no/such/dir/robot.png", "does not exist")])
def test_bad_plot_path_rejected_before_the_solve(plot, what, tmp_path):
    res = _cli("forward", PAPER, "--model", "coupled", "--plot", str(tmp_path / plot))
    assert res.returncode == 2 and res.stdout == ""
    assert what in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_far_goal_gets_a_units_hint():
    res = _cli("ik", PAPER, "--model", "closed-form", "--goal", "30", "-30", "95", "--direction", "0", "-1", "0.3")
    assert res.returncode == 3
    assert "hint:" in res.stderr and "metres" in res.stderr and "times the robot's length" in res.stderr
    near = _cli("ik", PAPER, "--model", "closed-form", "--goal", "0.03", "-0.03", "0.095",
                "--direction", "0", "-1", "0.3")
    assert near.returncode == 0 and "hint" not in near.stderr + near.stdout


def test_ik_summary_prints_the_chosen_magnet_pose_and_timing():
    from hybrid_casadi.report import summarize_ik

    p = hc.load_problem(PAPER)
    r = hc.inverse(p, [0.03, -0.03, 0.095], [0, -1, 0.3], model="closed-form").data
    r["magnet"] = {"position": [0.01, -0.02, 0.2], "direction": [0.0, 1.0, 0.0]}
    text = summarize_ik(r, placed=True)
    assert "magnet (chosen)" in text and "10.000" in text and "-20.000" in text and "200.000" in text
    assert "build " in text and "solve " in text


def test_forward_summary_splits_build_and_solve():
    res = _cli("forward", PAPER, "--model", "sequential", "--set", "chain.total_balls=0")
    assert res.returncode == 0
    line = next(ln for ln in res.stdout.splitlines() if ln.strip().startswith("time"))
    assert "build " in line and "(NLP, once per structure)" in line and "solve " in line and "IPOPT" in line


def test_seed_makes_multistart_reproducible_and_is_recorded():
    p = hc.load_problem(PAPER, {"tube.tendons.0.tension": 3.924})
    a = hc.forward(p, model="sequential", starts=2, seed=7)
    b = hc.forward(p, model="sequential", starts=2, seed=7)
    assert a["solver"]["seed"] == 7 and np.array_equal(a.tip, b.tip)


def test_batch_outputs_manifest_columns_modes_and_progress(tmp_path):
    import csv
    import hashlib

    out = tmp_path / "exp"
    batch = ROOT / "problems" / "experiments_24.toml"
    res = _cli("batch", str(batch), "--model", "closed-form", "--out", str(out),
               "--measured", str(ROOT / "data" / "measured_synthetic.csv"))
    assert res.returncode == 0, res.stderr
    assert "batch: 24/24 cases done, 0 failed" in res.stderr  # stderr is not a terminal here
    man = json.loads((out / "manifest.json").read_text())
    assert man["command"][1:3] == ["batch", str(batch)]
    assert man["inputs"][str(batch)]["sha256"] == hashlib.sha256(batch.read_bytes()).hexdigest()
    v = man["versions"]
    assert v["hybrid_casadi"] == hc.__version__ and v["casadi"] and v["numpy"] == np.__version__
    assert v["ipopt"] and v["ipopt"][0].isdigit()
    assert man["started"] <= man["finished"]
    for f in out.iterdir():
        assert f.stat().st_mode & 0o777 == 0o644, f
    with open(out / "cases.csv") as fh:
        rows = list(csv.DictReader(fh))
    r = rows[2]
    assert [r[f"magnet.direction_{c}"] for c in "xyz"] == ["0", "0", "1"]
    assert not any(cell.startswith("[") for row in rows for cell in row.values())
    assert r["stable"] == ""  # the closed form has no stability test
    case = json.loads((out / "case_02.json").read_text())
    assert float(r["tube_tip_x"]) == pytest.approx(case["tube_tip"][0], abs=1e-12)
    assert [float(r[f"tip_direction_{c}"]) for c in "xyz"] == pytest.approx(case["tip_direction"], abs=1e-12)
    units = json.loads((out / "cases.units.json").read_text())
    assert units["tube_tip_x"] == "m" and units["tip_direction_x"] == "1"
    quiet = _cli("batch", str(batch), "--model", "closed-form", "--out", str(out), "-q")
    assert quiet.returncode == 0 and "cases done" not in quiet.stderr


def test_closed_pipe_exits_quietly():
    cmd = (f"{sys.executable} -m hybrid_casadi forward {PAPER} --model closed-form --json | head -c 20")
    res = subprocess.run(cmd, shell=True, cwd=ROOT, capture_output=True, text=True, timeout=120,
                         env=dict(os.environ))
    assert res.stdout.startswith("{") and res.stderr == ""


def test_forward_command_loads_no_plotting_field_or_cluster_modules():
    """The `forward` command path (no --plot) in a fresh interpreter: the result printed, and
    matplotlib, magpylib, dask/distributed, tqdm, scipy (a third of the start-up: the stability
    decision needs none of it) and the batch machinery never imported."""
    heavy = ("matplotlib", "magpylib", "dask", "distributed", "tqdm", "scipy", "hybrid_casadi.batch",
             "hybrid_casadi.plots", "hybrid_casadi.ik")
    code = ("import sys, runpy\n"
            f"sys.argv = ['hybrid_casadi', 'forward', {PAPER!r}, '--json']\n"
            "try:\n    runpy.run_module('hybrid_casadi', run_name='__main__')\n"
            "except SystemExit as exc:\n    assert not exc.code, exc.code\n"
            f"loaded = sorted(m for m in sys.modules if m.split('.')[0] in {heavy!r}[:6] or m in {heavy!r})\n"
            "print('LOADED', loaded, file=sys.stderr)\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["status"] == "solved"
    assert "LOADED []" in res.stderr, res.stderr.strip().splitlines()[-1]
