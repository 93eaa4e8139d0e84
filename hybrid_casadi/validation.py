"""Every input check of a problem file, in one place.

The schema below lists each table, its keys, their kinds and their admissible
values. `validate_document` walks a parsed TOML document and raises
`ProblemError` (one line: file, dotted key, what is wrong) on the first problem;
`check_consistency` then checks relations between keys (inner >= outer diameter,
balls wider than the lumen, a magnet inside the robot, ...).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


class ProblemError(ValueError):
    """A bad problem file or parameter. The message is one line naming file and key.

    Line breaks (from a quoted key, a file name, an echoed value) are escaped, so the
    CLI's "one line on stderr" promise holds whatever the input.
    """

    def __init__(self, message: object = "") -> None:
        super().__init__("\\n".join(str(message).splitlines()))


@dataclass(frozen=True)
class Key:
    kind: str  # "float", "int", "str", "vec3", "bool"
    required: bool = False
    check: Callable[[Any], str | None] | None = None
    choices: tuple[str, ...] = ()


def positive(x) -> str | None:
    return None if x > 0 else "must be > 0"


def non_negative(x) -> str | None:
    return None if x >= 0 else "must be >= 0"


def nonzero_vector(v) -> str | None:
    return None if math.hypot(*v) > 0 else "must not be the zero vector"


TUBE = {
    "length": Key("float", True, positive),
    "outer_diameter": Key("float", True, positive),
    "inner_diameter": Key("float", False, non_negative),
    "youngs_modulus": Key("float", True, positive),
    "shear_modulus": Key("float", True, positive),
    "density": Key("float", False, non_negative),
    "precurvature": Key("vec3"),
    "base_position": Key("vec3"),
    "base_rotation": Key("float"),
    "tendons": Key("tables"),
}
TENDON = {
    "offset": Key("float", True, non_negative),
    "angle": Key("float", False),
    "tension": Key("float", False,
                   lambda x: None if x >= 0 else "must be >= 0 (a tendon can only pull)"),
}
CHAIN = {
    "ball_diameter": Key("float", True, positive),
    "ball_mass": Key("float", True, non_negative),
    "remanence": Key("float", True, non_negative),
    "total_balls": Key("int", True, non_negative),
    "extended_balls": Key("int", True, non_negative),
    "polarity": Key("str", False, None, ("distal", "proximal")),
    "pusher": Key("str", False, None, ("tip", "fixed_wire")),
}
MAGNET = {
    "position": Key("vec3", True),
    "direction": Key("vec3", True, nonzero_vector),
    "remanence": Key("float", True, non_negative),
    "diameter": Key("float", True, positive),
    "length": Key("float", True, positive),
    "field": Key("str", False, None, ("dipole", "exact")),
}
ENVIRONMENT = {"gravity": Key("vec3")}
LOAD = {
    "s": Key("float", True, non_negative),
    "force": Key("vec3"),
    "moment": Key("vec3"),
}
SOLVER = {
    "nodes": Key("int", False, lambda n: None if n >= 4 else "must be >= 4"),
    "tolerance": Key("float", False, positive),
    "max_iterations": Key("int", False, positive),
    "starts": Key("int", False, positive),
    "print_level": Key("int", False, non_negative),
    "discretisation_tolerance": Key("float", False, positive),  # m (docs/accuracy.md)
}
IK = {
    "max_tension": Key("float", False, positive),
    "magnet_min_distance": Key("float", False, non_negative),
    "magnet_max_distance": Key("float", False, positive),
    "keepout_normal": Key("vec3", False, nonzero_vector),
    "keepout_point": Key("vec3"),
    "keepout_sphere_center": Key("vec3"),
    "keepout_sphere_radius": Key("float", False, non_negative),
    "regularization": Key("str", False, None, ("tension", "far")),
    "direction_weight": Key("float", False, non_negative),
}
TOP = {
    "name": Key("str"),
    "tube": Key("table", True),
    "chain": Key("table"),
    "magnet": Key("table"),
    "environment": Key("table"),
    "loads": Key("tables"),
    "solver": Key("table"),
    "ik": Key("table"),
}
TABLES = {"tube": TUBE, "chain": CHAIN, "magnet": MAGNET, "environment": ENVIRONMENT,
          "solver": SOLVER, "ik": IK}
ARRAYS = {"tube.tendons": TENDON, "loads": LOAD}


def _fail(source: str, key: str, message: str) -> ProblemError:
    return ProblemError(f"{source}: {key}: {message}")


MAX_INT = 2**31 - 1  # the solvers' (IPOPT's) integer range


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_finite(x) -> bool:
    """True for a finite number; a huge TOML integer (no float can hold it) is not finite."""
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def _check_value(source: str, dotted: str, spec: Key, value) -> None:
    kind = spec.kind
    if kind == "float":
        if not _is_number(value):
            raise _fail(source, dotted, f"expected a number, got {value!r}")
        if not _is_finite(value):
            raise _fail(source, dotted, f"must be finite, got {value!r:.60}")
    elif kind == "int":
        if isinstance(value, float) and value.is_integer():
            raise _fail(source, dotted,
                        f"expected an integer, got {value!r} (write it without a point)")
        if not isinstance(value, int) or isinstance(value, bool):
            raise _fail(source, dotted, f"expected an integer, got {value!r}")
        if abs(value) > MAX_INT:
            raise _fail(source, dotted,
                        f"must be at most {MAX_INT} in magnitude, got {value!r:.60}")
    elif kind == "str":
        if not isinstance(value, str):
            raise _fail(source, dotted, f"expected a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            choices = ", ".join(map(repr, spec.choices))
            raise _fail(source, dotted, f"must be one of {choices}, got {value!r}")
    elif kind == "vec3":
        if not isinstance(value, list) or len(value) != 3 or not all(_is_number(c) for c in value):
            raise _fail(source, dotted, f"expected a list of 3 numbers, got {value!r}")
        if not all(_is_finite(c) for c in value):
            raise _fail(source, dotted, f"must be finite, got {value!r:.80}")
    if spec.check is not None:
        message = spec.check(value)
        if message:
            raise _fail(source, dotted, f"{message}, got {value!r}")


def _check_table(source: str, prefix: str, table, schema: dict[str, Key]) -> None:
    if not isinstance(table, dict):
        raise _fail(source, prefix, f"expected a table, got {table!r}")
    for key, value in table.items():
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in schema:
            near = difflib.get_close_matches(key, list(schema), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else f" (valid: {', '.join(schema)})"
            raise _fail(source, dotted, f"unknown key{hint}")
        spec = schema[key]
        if spec.kind == "table":
            _check_table(source, dotted, value, TABLES[dotted])
        elif spec.kind == "tables":
            if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
                raise _fail(source, dotted, "expected an array of tables ([[...]])")
            for i, item in enumerate(value):
                _check_table(source, f"{dotted}.{i}", item, ARRAYS[dotted])
        else:
            _check_value(source, dotted, spec, value)
    for key, spec in schema.items():
        if spec.required and key not in table:
            raise _fail(source, f"{prefix}.{key}" if prefix else key, "missing required key")


def validate_document(doc: dict, source: str) -> None:
    """Check names, kinds and ranges of every key of a parsed problem document."""
    _check_table(source, "", doc, TOP)


def check_consistency(doc: dict, source: str) -> None:
    """Check relations between keys of an already type-checked document."""
    tube = doc["tube"]
    od, idia = tube["outer_diameter"], tube.get("inner_diameter", 0.0)
    length = tube["length"]
    if idia >= od:
        raise _fail(source, "tube.inner_diameter",
                    f"must be smaller than tube.outer_diameter ({od}), got {idia}")
    for i, load in enumerate(doc.get("loads", [])):
        if load["s"] > length:
            raise _fail(source, f"loads.{i}.s",
                        f"must lie in [0, tube.length = {length}], got {load['s']}")
    chain = doc.get("chain")
    if chain and chain["total_balls"] > 0:
        n, total = chain["extended_balls"], chain["total_balls"]
        if n > total:
            raise _fail(source, "chain.extended_balls",
                        f"must be <= chain.total_balls ({total}), got {n}")
        d = chain["ball_diameter"]
        if d > idia:
            raise _fail(source, "chain.ball_diameter",
                        f"balls of {d} m do not fit the lumen (tube.inner_diameter = {idia} m)")
        if (total - n) * d > length + 1e-12:
            raise _fail(source, "chain.total_balls",
                        f"{total - n} inside balls of {d} m do not fit in a tube of {length} m")
        if "magnet" not in doc:
            raise _fail(source, "magnet", "missing required table (needed with a chain)")
        magnet = doc["magnet"]
        # The magnet must lie outside the robot: its centre farther from every point of the
        # straight robot than the magnet's own half diagonal plus the robot's radius.
        base = tube.get("base_position", [0.0, 0.0, 0.0])
        reach = length + n * d
        half_diagonal = 0.5 * math.hypot(magnet["diameter"], magnet["length"])
        pos = magnet["position"]
        rel = [pos[k] - base[k] for k in range(3)]
        dist_axis = math.hypot(rel[0], rel[1])
        if dist_axis < 0.5 * od + half_diagonal and -half_diagonal < rel[2] < reach + half_diagonal:
            raise _fail(source, "magnet.position",
                        f"the magnet at {pos} overlaps the robot (it must be clear of the tube and "
                        f"the extended chain, which reach {reach:.4g} m along +z)")
        closest = math.sqrt(sum(c * c for c in rel))
        if closest < half_diagonal:
            raise _fail(source, "magnet.position", f"the magnet at {pos} is inside the robot")
    ik = doc.get("ik", {})
    lo, hi = ik.get("magnet_min_distance", 0.05), ik.get("magnet_max_distance", 0.30)
    if lo >= hi:
        raise _fail(source, "ik.magnet_min_distance",
                    f"must be < ik.magnet_max_distance ({hi}), got {lo}")
