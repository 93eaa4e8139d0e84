"""Problem files: read TOML, apply `--set PATH=VALUE` overrides, validate, build `Problem`.

The file format is the contract of docs/interface.md. All checks live in
`hybrid_casadi.validation`; this module only parses and converts.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

from .params import (
    Chain,
    Environment,
    IKOptions,
    Magnet,
    PointLoad,
    Problem,
    SolverOptions,
    Tendon,
    Tube,
)
from .validation import ProblemError, check_consistency, validate_document


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file; any failure becomes a one-line `ProblemError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(f"{path}: cannot read file ({exc.__class__.__name__}: {exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ProblemError(f"{path}: not valid TOML (arrays or tables nested too deeply)") from None


def parse_override(text: str, source: str = "--set") -> tuple[str, object]:
    """Split `PATH=VALUE`, VALUE being a TOML value (`3.9`, `[0,1,0]`, `"exact"`)."""
    if "=" not in text:
        raise ProblemError(f"{source}: {text!r}: expected PATH=VALUE")
    path, raw = text.split("=", 1)
    path = path.strip()
    raw = raw.strip()
    try:
        if len(raw.splitlines()) > 1:  # one value, not a smuggled TOML document
            raise tomllib.TOMLDecodeError("more than one line")
        value = tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        # a bare word is taken as a string (e.g. --set magnet.field=exact)
        if raw.isidentifier():
            value = raw
        else:
            raise ProblemError(f"{source}: {path}: {raw!r} is not a TOML value") from None
    return path, value


def apply_override(doc: dict, path: str, value, source: str = "--set") -> None:
    """Set a dotted key (list items by index, `tube.tendons.0.tension`) in a document."""
    parts = path.split(".")
    if not all(parts):
        raise ProblemError(f"{source}: {path!r}: empty key in the dotted path")
    node = doc
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ProblemError(f"{source}: {where}: no such list item")
            node = node[int(part)]
        else:
            if part not in node:
                node[part] = {}
            node = node[part]
        if not isinstance(node, (dict, list)):
            raise ProblemError(f"{source}: {where}: is a value, not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ProblemError(f"{source}: {path}: no such list item")
        node[int(last)] = value
    else:
        node[last] = value


def _vec(x, default=(0.0, 0.0, 0.0)) -> tuple[float, float, float]:
    x = default if x is None else x
    return (float(x[0]), float(x[1]), float(x[2]))


def build_problem(doc: dict, source: str = "<memory>") -> Problem:
    """Validate a parsed document and convert it into an immutable `Problem`."""
    validate_document(doc, source)
    check_consistency(doc, source)
    t = doc["tube"]
    tendons = tuple(
        Tendon(float(d["offset"]), float(d.get("angle", 0.0)), float(d.get("tension", 0.0)))
        for d in t.get("tendons", [])
    )
    tube = Tube(
        length=float(t["length"]),
        outer_diameter=float(t["outer_diameter"]),
        inner_diameter=float(t.get("inner_diameter", 0.0)),
        youngs_modulus=float(t["youngs_modulus"]),
        shear_modulus=float(t["shear_modulus"]),
        density=float(t.get("density", 0.0)),
        precurvature=_vec(t.get("precurvature")),
        base_position=_vec(t.get("base_position")),
        base_rotation=float(t.get("base_rotation", 0.0)),
        tendons=tendons,
    )
    chain = None
    if "chain" in doc and doc["chain"].get("total_balls", 0) > 0:
        c = doc["chain"]
        chain = Chain(
            ball_diameter=float(c["ball_diameter"]),
            ball_mass=float(c["ball_mass"]),
            remanence=float(c["remanence"]),
            total_balls=int(c["total_balls"]),
            extended_balls=int(c["extended_balls"]),
            polarity=c.get("polarity", "distal"),
            pusher=c.get("pusher", "tip"),
        )
    magnet = None
    if "magnet" in doc:
        m = doc["magnet"]
        direction = _vec(m["direction"])
        norm = math.hypot(*direction)  # no overflow/underflow for huge or tiny components
        magnet = Magnet(
            position=_vec(m["position"]),
            direction=tuple(c / norm for c in direction),
            remanence=float(m["remanence"]),
            diameter=float(m["diameter"]),
            length=float(m["length"]),
            field=m.get("field", "dipole"),
        )
    env = Environment(gravity=_vec(doc.get("environment", {}).get("gravity"), (-9.81, 0.0, 0.0)))
    loads = tuple(
        PointLoad(float(d["s"]), _vec(d.get("force")), _vec(d.get("moment")))
        for d in doc.get("loads", [])
    )
    s = doc.get("solver", {})
    solver = SolverOptions(**{k: s[k] for k in s})
    ik_doc = dict(doc.get("ik", {}))
    for key in ("keepout_normal", "keepout_point", "keepout_sphere_center"):
        if key in ik_doc:
            ik_doc[key] = _vec(ik_doc[key])
    ik = IKOptions(**ik_doc)
    return Problem(
        name=str(doc.get("name", Path(source).stem)),
        tube=tube,
        chain=chain,
        magnet=magnet,
        environment=env,
        loads=loads,
        solver=solver,
        ik=ik,
        source=str(source),
    )


def load_document(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> dict:
    """Read a problem file and apply overrides, without validating."""
    doc = read_toml(path)
    doc = copy.deepcopy(doc)
    source = f"{path}: --set"  # an override's error names the file it was applied to
    for text in overrides:
        key, value = parse_override(text, source)
        apply_override(doc, key, value, source)
    return doc


def load_problem(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Problem:
    """Read, override, validate and build a problem. Raises `ProblemError` on bad input."""
    return build_problem(load_document(path, overrides), str(path))
