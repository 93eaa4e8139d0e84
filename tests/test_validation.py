"""Malformed (and a few valid) problem files, through the real CLI and through `load_problem`.

Every malformed case is a small mutation of problems/paper.toml written back as TOML
into tmp_path (or a bad file / a bad `--set`). Each must exit with status 2 and print
exactly one line on stderr naming the file and the offending dotted key, no traceback;
in-process `load_problem` must raise `ProblemError` with the same kind of message.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import math
import subprocess
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from helpers import PROBLEMS

from hybrid_casadi.problem import load_problem
from hybrid_casadi.validation import ProblemError

PAPER = tomllib.loads((PROBLEMS / "paper.toml").read_text(encoding="utf-8"))
HAS_CLOSED_FORM = importlib.util.find_spec("hybrid_casadi.closedform") is not None


# --- a tiny TOML writer (enough for problem files) ---------------------------------------

def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "_-" for c in k)
    return k if bare else json.dumps(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # 'nan', 'inf', '-inf', '1e-05', '0.1016' are all TOML floats
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dumps(doc: dict) -> str:
    lines: list[str] = []

    def emit(table: dict, prefix: str) -> None:
        for k, v in table.items():
            if not isinstance(v, dict) and not _is_table_array(v):
                lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in table.items():
            name = f"{prefix}.{_key(k)}" if prefix else _key(k)
            if isinstance(v, dict):
                lines.append(f"\n[{name}]")
                emit(v, name)
            elif _is_table_array(v):
                for item in v:
                    lines.append(f"\n[[{name}]]")
                    emit(item, name)

    emit(doc, "")
    return "\n".join(lines) + "\n"


def test_writer_round_trips_paper():
    assert tomllib.loads(dumps(PAPER)) == PAPER
    odd = {"a": [float("nan"), float("inf"), -float("inf")], "t": {"x": [{"y": 1}]}}
    back = tomllib.loads(dumps(odd))
    assert math.isnan(back["a"][0]) and back["a"][1:] == [math.inf, -math.inf]


# --- mutations -----------------------------------------------------------------------------

DELETE = object()


def _parts(path: str) -> list:
    return [int(p) if p.isdigit() else p for p in path.split(".")]


def setting(**changes) -> Callable[[dict], None]:
    """Mutation setting dotted keys (written with '__' for '.') or deleting them (DELETE)."""

    def mutate(doc: dict) -> None:
        for dotted, value in changes.items():
            *parents, last = _parts(dotted.replace("__", "."))
            node = doc
            for p in parents:
                node = node[p]
            if value is DELETE:
                del node[last]
            else:
                node[last] = value

    return mutate


def renaming(dotted: str, new: str) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        *parents, last = _parts(dotted)
        node = doc
        for p in parents:
            node = node[p]
        node[new] = node.pop(last)

    return mutate


@dataclass
class Case:
    id: str
    mutate: Callable[[dict], None] | None = None
    key: str | None = None  # the offending dotted key the message must name
    words: tuple[str, ...] = ()  # further text the message must contain
    overrides: tuple[str, ...] = ()
    file: Callable[[Path], Path] | None = None  # builds a bad file instead of a mutation
    extra: dict = field(default_factory=dict)


def _missing(tmp: Path) -> Path:
    return tmp / "does_not_exist.toml"


def _directory(tmp: Path) -> Path:
    d = tmp / "a_directory.toml"
    d.mkdir()
    return d


def _garbage(tmp: Path) -> Path:
    f = tmp / "garbage.toml"
    f.write_text("this is not [ TOML at all\n= = =\n", encoding="utf-8")
    return f


def _deep(tmp: Path) -> Path:
    f = tmp / "deep.toml"
    f.write_text("name = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    return f


def _binary(tmp: Path) -> Path:
    f = tmp / "binary.toml"
    f.write_bytes(b"\xff\xfe\x00\x81 not utf-8 \xc3\x28")
    return f


TIP = [0.0, 0.0, PAPER["tube"]["length"]]
LOAD = {"force": [0.0, 0.0, 0.0], "moment": [0.0, 0.0, 0.0]}

MALFORMED = [
    # unknown keys and tables (the message suggests the nearest valid key)
    Case("unknown-key", renaming("tube.youngs_modulus", "youngs_modulu"),
         "tube.youngs_modulu", ("unknown key", "youngs_modulus")),
    Case("unknown-tendon-key", renaming("tube.tendons.0.tension", "tensoin"),
         "tube.tendons.0.tensoin", ("unknown key", "'tension'")),
    Case("unknown-chain-key", renaming("chain.polarity", "polarty"),
         "chain.polarty", ("'polarity'",)),
    Case("unknown-table", renaming("magnet", "magnets"), "magnets", ("unknown key", "'magnet'")),
    Case("unknown-top-key", setting(nmae="x"), "nmae", ("'name'",)),
    # wrong kinds
    Case("string-for-number", setting(tube__length="0.1016"), "tube.length", ("number",)),
    Case("bool-for-number", setting(tube__outer_diameter=True), "tube.outer_diameter", ("number",)),
    Case("vec3-of-two", setting(magnet__position=[0.0, 0.25]), "magnet.position", ("3 numbers",)),
    Case("vec3-of-four", setting(tube__precurvature=[0, 0, 0, 0]), "tube.precurvature"),
    Case("vec3-with-string", setting(environment__gravity=["down", 0.0, 0.0]),
         "environment.gravity"),
    Case("vec3-with-bool", setting(tube__base_position=[True, 0.0, 0.0]), "tube.base_position"),
    Case("float-for-int", setting(chain__total_balls=10.5), "chain.total_balls", ("integer",)),
    Case("bool-for-int", setting(solver__nodes=True), "solver.nodes", ("integer",)),
    Case("string-for-string-choice", setting(magnet__field=3), "magnet.field", ("string",)),
    Case("table-is-a-value", setting(tube=3), "tube", ("table",)),
    Case("tendons-not-tables", setting(tube__tendons=3), "tube.tendons", ("array of tables",)),
    # missing required keys / tables
    Case("missing-tube-length", setting(tube__length=DELETE), "tube.length", ("missing",)),
    Case("missing-ball-diameter", setting(chain__ball_diameter=DELETE), "chain.ball_diameter",
         ("missing",)),
    Case("missing-magnet-position", setting(magnet__position=DELETE), "magnet.position",
         ("missing",)),
    Case("missing-tendon-offset", setting(tube__tendons__0__offset=DELETE),
         "tube.tendons.0.offset", ("missing",)),
    Case("missing-tube", setting(tube=DELETE), "tube", ("missing",)),
    Case("chain-without-magnet", setting(magnet=DELETE), "magnet", ("missing", "chain")),
    # non-finite numbers
    Case("nan-modulus", setting(tube__youngs_modulus=math.nan), "tube.youngs_modulus", ("finite",)),
    Case("inf-shear", setting(tube__shear_modulus=math.inf), "tube.shear_modulus", ("finite",)),
    Case("nan-tension", setting(tube__tendons__0__tension=math.nan), "tube.tendons.0.tension",
         ("finite",)),
    Case("inf-in-vec3", setting(magnet__position=[0.0, 0.0, -math.inf]), "magnet.position",
         ("finite",)),
    Case("inf-for-int", setting(chain__extended_balls=math.inf), "chain.extended_balls"),
    Case("int-too-big-for-float", setting(tube__length=10**400), "tube.length", ("finite",)),
    Case("int-too-big-in-vec3", setting(magnet__position=[0, 10**400, 0]), "magnet.position"),
    Case("int-out-of-range", setting(solver__nodes=10**30), "solver.nodes", ("at most",)),
    Case("key-with-newline", setting(**{"tube__odd\nkey": 1.0}), "tube.odd\\nkey",
         ("unknown key",)),
    # ranges
    Case("zero-length", setting(tube__length=0.0), "tube.length", ("> 0",)),
    Case("negative-outer-diameter", setting(tube__outer_diameter=-0.006), "tube.outer_diameter"),
    Case("negative-modulus", setting(tube__youngs_modulus=-1.0), "tube.youngs_modulus"),
    Case("zero-shear-modulus", setting(tube__shear_modulus=0), "tube.shear_modulus"),
    Case("zero-ball-diameter", setting(chain__ball_diameter=0.0), "chain.ball_diameter"),
    Case("zero-magnet-diameter", setting(magnet__diameter=0.0), "magnet.diameter"),
    Case("negative-magnet-length", setting(magnet__length=-0.0381), "magnet.length"),
    Case("negative-density", setting(tube__density=-1.0), "tube.density"),
    Case("negative-inner-diameter", setting(tube__inner_diameter=-0.001), "tube.inner_diameter"),
    Case("inner-equals-outer", setting(tube__inner_diameter=0.006), "tube.inner_diameter",
         ("outer_diameter",)),
    Case("inner-above-outer", setting(tube__inner_diameter=0.007), "tube.inner_diameter"),
    Case("balls-wider-than-lumen", setting(chain__ball_diameter=0.004), "chain.ball_diameter",
         ("lumen",)),
    Case("balls-do-not-fit-in-tube", setting(chain__total_balls=100), "chain.total_balls"),
    Case("negative-tension", setting(tube__tendons__0__tension=-1.0), "tube.tendons.0.tension",
         (">= 0",)),
    Case("extended-above-total", setting(chain__extended_balls=11), "chain.extended_balls",
         ("total_balls",)),
    Case("negative-extended", setting(chain__extended_balls=-1), "chain.extended_balls"),
    Case("fractional-extended", setting(chain__extended_balls=4.5), "chain.extended_balls",
         ("integer",)),
    Case("float-integral-extended", setting(chain__extended_balls=4.0), "chain.extended_balls",
         ("integer",)),
    Case("negative-total-balls", setting(chain__total_balls=-3), "chain.total_balls"),
    Case("zero-direction", setting(magnet__direction=[0.0, 0.0, 0.0]), "magnet.direction",
         ("zero",)),
    Case("magnet-at-tube-tip", setting(magnet__position=TIP), "magnet.position", ("overlaps",)),
    Case("magnet-at-base", setting(magnet__position=[0.0, 0.0, 0.0]), "magnet.position"),
    Case("magnet-at-chain-tip", setting(magnet__position=[0.0, 0.0, 0.13]), "magnet.position"),
    Case("load-beyond-tip", setting(loads=[{"s": 0.2, **LOAD}]), "loads.0.s", ("tube.length",)),
    Case("load-negative-s", setting(loads=[{"s": -0.01, **LOAD}]), "loads.0.s", (">= 0",)),
    Case("load-without-s", setting(loads=[LOAD]), "loads.0.s", ("missing",)),
    Case("second-load-bad", setting(loads=[{"s": 0.05, **LOAD}, {"s": 0.11, **LOAD}]), "loads.1.s"),
    Case("bad-polarity", setting(chain__polarity="middle"), "chain.polarity", ("'distal'",)),
    Case("bad-field", setting(magnet__field="exactly"), "magnet.field", ("'exact'",)),
    Case("ik-min-equals-max", setting(ik__magnet_min_distance=0.3), "ik.magnet_min_distance",
         ("magnet_max_distance",)),
    Case("ik-min-above-max", setting(ik__magnet_max_distance=0.01), "ik.magnet_min_distance"),
    Case("ik-negative-max-tension", setting(ik__max_tension=-1.0), "ik.max_tension"),
    Case("ik-bad-regularization", setting(ik__regularization="none"), "ik.regularization"),
    Case("solver-nodes-too-small", setting(solver__nodes=2), "solver.nodes", (">= 4",)),
    Case("solver-zero-tolerance", setting(solver__tolerance=0.0), "solver.tolerance"),
    Case("name-not-a-string", setting(name=12), "name", ("string",)),
    # unreadable and non-TOML files
    Case("nonexistent-file", file=_missing, words=("cannot read",)),
    Case("directory", file=_directory, words=("cannot read",)),
    Case("garbage-text", file=_garbage, words=("not valid TOML",)),
    Case("not-utf8", file=_binary, words=("cannot read",)),
    Case("nested-too-deeply", file=_deep, words=("not valid TOML",)),
    # bad --set
    Case("set-without-equals", overrides=("tube.length",), key="tube.length",
         words=("--set", "PATH=VALUE")),
    Case("set-bad-value", overrides=("tube.length=1.2.3",), key="tube.length",
         words=("--set", "not a TOML value")),
    Case("set-unclosed-list", overrides=("magnet.direction=[0,1",), key="magnet.direction"),
    Case("set-index-out-of-range", overrides=("tube.tendons.3.tension=1.0",),
         key="tube.tendons.3", words=("--set", "no such list item")),
    Case("set-index-not-a-number", overrides=("tube.tendons.first.tension=1.0",),
         key="tube.tendons.first"),
    Case("set-vec3-index-out-of-range", overrides=("magnet.position.3=1.0",),
         key="magnet.position.3"),
    Case("set-through-a-value", overrides=("tube.length.x=1",), key="tube.length",
         words=("not a table",)),
    Case("set-empty-key", overrides=("tube..length=1",), key="tube..length", words=("empty",)),
    Case("set-word-for-number", overrides=("tube.length=long",), key="tube.length",
         words=("number",)),
    Case("set-nan", overrides=("tube.length=nan",), key="tube.length", words=("finite",)),
    Case("set-smuggled-document", overrides=("tube.length=0.1\nfoo = 1",), key="tube.length",
         words=("not a TOML value",)),
    Case("set-unknown-key", overrides=("tube.lenght=0.1",), key="tube.lenght",
         words=("'length'",)),
    Case("set-bad-field", overrides=("magnet.field=exactly",), key="magnet.field"),
    Case("set-vec3-of-two", overrides=("magnet.direction=[0,1]",), key="magnet.direction"),
]


def _materialise(case: Case, tmp_path: Path) -> Path:
    if case.file is not None:
        return case.file(tmp_path)
    doc = copy.deepcopy(PAPER)
    if case.mutate is not None:
        case.mutate(doc)
    path = tmp_path / f"{case.id}.toml"
    path.write_text(dumps(doc), encoding="utf-8")
    return path


def _cli(path: Path, overrides=(), cwd: Path | None = None) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "hybrid_casadi", "forward", str(path),
            "--model", "closed-form", "--json"]
    for text in overrides:
        argv += ["--set", text]
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=cwd)


def _check_message(message: str, path: Path, case: Case) -> None:
    assert "\n" not in message.strip(), message
    assert "Traceback" not in message
    assert str(path) in message, f"message does not name the file: {message}"
    if case.key is not None:
        assert case.key in message, f"message does not name {case.key!r}: {message}"
    for word in case.words:
        assert word in message, f"{word!r} missing from: {message}"


def test_enough_malformed_cases():
    assert len(MALFORMED) >= 30
    assert len({c.id for c in MALFORMED}) == len(MALFORMED)


@pytest.mark.parametrize("case", MALFORMED, ids=[c.id for c in MALFORMED])
def test_malformed_in_process(case: Case, tmp_path: Path):
    path = _materialise(case, tmp_path)
    with pytest.raises(ProblemError) as info:
        load_problem(path, case.overrides)
    _check_message(str(info.value), path, case)


@pytest.mark.parametrize("case", MALFORMED, ids=[c.id for c in MALFORMED])
def test_malformed_cli(case: Case, tmp_path: Path):
    path = _materialise(case, tmp_path)
    proc = _cli(path, case.overrides, cwd=tmp_path)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    _check_message(lines[0], path, case)


# --- valid variants --------------------------------------------------------------------------

def _no_chain(doc: dict) -> None:
    del doc["chain"]
    del doc["magnet"]


VALID = [
    Case("paper", file=lambda tmp: PROBLEMS / "paper.toml"),
    Case("paper-literal", file=lambda tmp: PROBLEMS / "paper_literal.toml"),
    Case("round-tripped", setting()),
    Case("chain-omitted", setting(chain=DELETE)),
    Case("chain-and-magnet-omitted", _no_chain),
    Case("zero-balls", setting(chain__total_balls=0, chain__extended_balls=0)),
    Case("zero-tendons", setting(tube__tendons=DELETE)),
    Case("empty-tendon-list", setting(tube__tendons=[])),
    Case("solid-rod-no-chain", setting(tube__inner_diameter=0.0, chain=DELETE)),
    Case("all-balls-extended", setting(chain__extended_balls=10)),
    Case("load-at-tip", setting(loads=[{"s": PAPER["tube"]["length"], **LOAD}])),
    Case("load-at-base", setting(loads=[{"s": 0, "force": [0, 1, 0]}])),
    Case("ints-for-floats", setting(tube__density=1320, environment__gravity=[0, 0, 0])),
    Case("set-tension", overrides=("tube.tendons.0.tension=3.924",)),
    Case("set-field-bare", overrides=("magnet.field=exact",)),
    Case("set-field-quoted", overrides=('magnet.field="exact"',)),
    Case("set-direction", overrides=("magnet.direction=[0,0,-1]",)),
    Case("set-unnormalised-direction", overrides=("magnet.direction=[0,3,4]",)),
    Case("set-extended", overrides=("chain.extended_balls=8",)),
    Case("set-vec3-item", overrides=("tube.base_position.2=0.0",)),
]


@pytest.mark.parametrize("case", VALID, ids=[c.id for c in VALID])
def test_valid_in_process(case: Case, tmp_path: Path):
    path = _materialise(case, tmp_path)
    problem = load_problem(path, case.overrides)
    assert problem.tube.length > 0
    if problem.magnet is not None:
        assert math.isclose(math.hypot(*problem.magnet.direction), 1.0, rel_tol=1e-12)
    if case.id == "set-tension":
        assert problem.tube.tendons[0].tension == 3.924
    if case.id.startswith("set-field"):
        assert problem.magnet.field == "exact"
    if case.id == "set-direction":
        assert problem.magnet.direction == (0.0, 0.0, -1.0)
    if case.id == "set-unnormalised-direction":
        assert problem.magnet.direction == pytest.approx((0.0, 0.6, 0.8))
    if case.id in ("chain-omitted", "zero-balls", "chain-and-magnet-omitted"):
        assert not problem.has_chain
    if case.id in ("zero-tendons", "empty-tendon-list"):
        assert problem.tube.tendons == ()


@pytest.mark.skipif(not HAS_CLOSED_FORM, reason="hybrid_casadi.closedform not implemented yet")
@pytest.mark.parametrize("case", VALID, ids=[c.id for c in VALID])
def test_valid_cli(case: Case, tmp_path: Path):
    path = _materialise(case, tmp_path)
    proc = _cli(path, case.overrides, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    result = json.loads(proc.stdout)
    assert result["model"] == "closed-form"
