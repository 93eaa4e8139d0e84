"""The public Python API (`import hybrid_casadi as hc`): results equal the CLI's JSON, the
problem document round trip, validation of problems built in Python, and an import that
changes no global state. References: the CLI run as a separate process, the problem file
itself, and per-case cold solves."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import hybrid_casadi as hc
from hybrid_casadi.problem import build_problem

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper.toml"


def _cli_json(*args, status: int = 0) -> dict:
    out = subprocess.run([sys.executable, "-m", "hybrid_casadi", *map(str, args), "--json"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == status, out.stderr
    return json.loads(out.stdout)


def _without_timing(obj):
    if isinstance(obj, dict):
        return {k: _without_timing(v) for k, v in obj.items() if "seconds" not in k}
    if isinstance(obj, list):
        return [_without_timing(v) for v in obj]
    return obj


@pytest.mark.parametrize("model", ["closed-form", "sequential", "coupled"])
def test_forward_to_json_is_the_cli_json(model):
    sets = ["tube.tendons.0.tension=3.924", "magnet.direction=[0,0,-1]"]
    cli = _cli_json("forward", PAPER, "--model", model, *[a for s in sets for a in ("--set", s)])
    api = json.loads(hc.forward(hc.load_problem(PAPER, sets), model=model).to_json())
    assert _without_timing(api) == _without_timing(cli)


def test_ik_to_json_is_the_cli_json():
    p = hc.load_problem(PAPER)
    fk = hc.forward(p.with_tensions([7.0]), model="closed-form")
    goal, v = fk.tip.tolist(), fk.tip_direction.tolist()
    cli = _cli_json("ik", PAPER, "--model", "closed-form", "--goal", *goal, "--direction", *v)
    api = hc.inverse(p, goal, v, model="closed-form")
    assert _without_timing(json.loads(api.to_json())) == _without_timing(cli)
    assert api.solved and abs(api.tendon_tensions[0] - 7.0) < 1e-9


def test_result_attributes_are_the_json_keys():
    r = hc.forward(hc.load_problem(PAPER), model="sequential")
    d = r.to_dict()
    np.testing.assert_array_equal(r.tip, d["tip"])
    np.testing.assert_array_equal(r.tube_tip_rotation, d["tube_tip_rotation"])
    assert r.balls.shape == (10, 3) and r.centerline.shape[1] == 4
    assert r["status"] == r.status == "solved" and r.stable is d["stable"]
    d["tip"][0] = 1.0  # to_dict is a copy
    assert r.tip[0] != 1.0


@pytest.mark.parametrize("name", ["paper.toml", "paper_literal.toml", "dexterity.toml"])
def test_document_round_trip(name):
    p = hc.load_problem(ROOT / "problems" / name)
    again = build_problem(hc.to_document(p), p.source)
    assert again == p
    # the document is plain TOML-able data
    json.dumps(hc.to_document(p))


def test_with_values_validates_like_a_file():
    p = hc.load_problem(PAPER)
    q = hc.with_values(p, {"tube.tendons.0.tension": 3.924, "magnet.direction": [0, 0, -2]})
    assert q.tube.tendons[0].tension == 3.924 and q.magnet.direction == (0.0, 0.0, -1.0)
    assert p.tube.tendons[0].tension == 0.0  # the original is untouched
    for bad in ({"tube.length": -0.1}, {"tube.no_such_key": 1.0}, {"magnet.field": "exactly"}):
        with pytest.raises(hc.ProblemError) as info:
            hc.with_values(p, bad)
        assert "\n" not in str(info.value) and next(iter(bad)).split(".")[-1] in str(info.value)


def test_load_problem_overrides_as_mapping_or_strings():
    a = hc.load_problem(PAPER, {"chain.extended_balls": 8, "magnet.direction": [0, -1, 0]})
    b = hc.load_problem(PAPER, ["chain.extended_balls=8", "magnet.direction=[0,-1,0]"])
    assert a == b


def test_bad_model_is_a_one_line_error():
    with pytest.raises(hc.ProblemError, match="model 'cosserat'"):
        hc.forward(hc.load_problem(PAPER), model="cosserat")


def test_sweep_matches_separate_cold_solves():
    p = hc.load_problem(PAPER)
    tensions = [0.0, 6.0, 13.734]
    swept = hc.sweep(p, {"tube.tendons.0.tension": tensions, "chain.extended_balls": [4, 8]},
                     model="coupled")
    assert len(swept) == 6
    for r in swept:
        inputs = r["case"]["inputs"]
        cold = hc.forward(hc.with_values(p, inputs), model="coupled")
        assert r.solved and cold.solved
        np.testing.assert_allclose(r.balls, cold.balls, atol=1e-9)
    assert [r["case"]["inputs"]["chain.extended_balls"] for r in swept] == [4, 8] * 3


def test_import_changes_no_global_state():
    code = ("import os, sys; before = dict(os.environ); import hybrid_casadi as hc; "
            "assert dict(os.environ) == before, set(os.environ) ^ set(before); "
            "heavy = [m for m in ('matplotlib', 'casadi', 'magpylib', 'scipy') if m in sys.modules]; "
            "assert not heavy, heavy; print('ok')")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_new_user_script_runs():
    out = subprocess.run([sys.executable, "scripts/example_api.py"], capture_output=True, text=True,
                         cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "ik: solved" in out.stdout and out.stdout.count("solved, stable True") == 6


def test_scripts_use_the_facade_not_the_internals_for_dispatch():
    """The model dispatch lives in one place (`hybrid_casadi.api`)."""
    for path in [ROOT / "hybrid_casadi" / "cli.py", *(ROOT / "hybrid_casadi" / "commands").glob("*.py")]:
        src = path.read_text()
        assert "statics import forward_result" not in src and "closedform import forward_result" not in src
    p = replace(hc.load_problem(PAPER), name="x")
    assert hc.forward(p, model="closed-form").model == "closed-form"


def test_facade_names_are_not_shadowed_by_submodules():
    """Importing every submodule (as the CLI and the doctests do) leaves `hc.inverse`,
    `hc.forward`, ... the API functions: no submodule carries a facade name."""
    import importlib
    import pkgutil
    import types

    for m in pkgutil.walk_packages(hc.__path__, "hybrid_casadi."):
        if not m.name.endswith("__main__"):
            importlib.import_module(m.name)
    shadowed = [n for n in hc.__all__ if isinstance(getattr(hc, n), types.ModuleType)]
    assert not shadowed
