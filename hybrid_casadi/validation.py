"""Every input check of a problem file, in one place.

The schema below lists each table, its keys, their kinds and their admissible
values. `validate_document` walks a parsed TOML document and raises
`ProblemError` (one line: file, dotted key, what is wrong) on the first problem;
`check_consistency` then checks relations between keys (inner >= outer diameter,
balls wider than the lumen, a magnet inside the robot, enough collocation intervals
for the breakpoints, ...).

Bounds on magnitudes (`LIMITS`, SI units). A value outside is refused at validation
with the bound in the message: these are far beyond any catheter-scale robot, and they
keep the closed-form and mechanics models away from overflow, division by zero and
runs of minutes and gigabytes.

===============================================  ===================  ==========
key                                              admissible           unit
===============================================  ===================  ==========
tube.length                                      1e-6 .. 10           m
tube.outer_diameter, tube.inner_diameter         1e-6 .. 1 (ID >= 0)  m
tube.youngs_modulus, tube.shear_modulus          1 .. 1e13            Pa
tube.density                                     0 .. 1e5             kg/m^3
tube.precurvature (each component)               |u| <= 1e4           1/m
tube.base_position (each)                        |x| <= 100           m
magnet.position (each; far = a uniform field)    |x| <= 1e4           m
tube.base_rotation, tube.tendons.*.angle         |a| <= 1000          rad
tube.tendons.*.offset                            0 .. 1               m
tube.tendons.*.tension, ik.max_tension           0 .. 1e5             N
tube.tendons (count)                             <= 16
chain.ball_diameter                              1e-6 .. 1            m
chain.ball_mass                                  0 .. 10              kg
chain.remanence                                  0 .. 10              T
magnet.remanence (an equivalent value for a far,  0 .. 1e18            T
  uniform-field source; real magnets < 1.5 T)
chain.total_balls (extended_balls <= total)      0 .. 100
magnet.diameter, magnet.length                   1e-6 .. 10           m
environment.gravity (each component)             |g| <= 1e4           m/s^2
loads (count)                                    <= 100
loads.*.force (each component)                   |F| <= 1e5           N
loads.*.moment (each component)                  |M| <= 1e4           N m
solver.nodes                                     segments .. 300      1
solver.tolerance                                 1e-16 .. 1           1
solver.max_iterations                            1 .. 100000          1
solver.starts                                    1 .. 100             1
solver.print_level                               0 .. 12 (IPOPT's)    1
ik.magnet_min_distance, ik.magnet_max_distance   0 .. 100             m
ik.keepout_point, ik.keepout_sphere_center       |x| <= 100           m
ik.keepout_sphere_radius                         0 .. 100             m
ik.direction_weight                              0 .. 1e6             1
ik.magnet_clearance                              0 .. 100             m
ik.insertion_min <= ik.insertion_max (each)      |x| <= 100           m
ik.extended_balls_min <= ik.extended_balls_max   1 .. 100             1
===============================================  ===================  ==========

`solver.nodes` must be at least the number of segments into which the load points and
the inner balls' centres cut [0, tube.length] (every breakpoint is a node; see
`minimum_intervals`), and at most `MAX_NODES`: 300 intervals already take 26 s and
1.3 GB for one forward solve of the paper's robot (2 cores), 100 take 4 s and 0.34 GB.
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
    "eigenvalue": Key("bool"),  # report solver.reduced_hessian_min_eigenvalue (costs a Lanczos run)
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
    "magnet_clearance": Key("float", False, non_negative),
    "insertion_min": Key("float"),
    "insertion_max": Key("float"),
    "extended_balls_min": Key("int", False, positive),
    "extended_balls_max": Key("int", False, positive),
    "tube_fit": Key("bool"),  # the sequential IK on a fit of the tube (`hybrid_casadi.tube_fit`)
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
MAX_NODES = 300
MAX_LOADS = 100
MAX_TENDONS = 16
MAX_BALLS = 100

# dotted key ("*" = any list index) -> (smallest admissible magnitude of a non-zero value or
# None, largest admissible magnitude, unit); see the table of the module docstring
LIMITS: dict[str, tuple[float | None, float, str]] = {
    "tube.length": (1e-6, 10.0, "m"),
    "tube.outer_diameter": (1e-6, 1.0, "m"),
    "tube.inner_diameter": (None, 1.0, "m"),
    "tube.youngs_modulus": (1.0, 1e13, "Pa"),
    "tube.shear_modulus": (1.0, 1e13, "Pa"),
    "tube.density": (None, 1e5, "kg/m^3"),
    "tube.precurvature": (None, 1e4, "1/m"),
    "tube.base_position": (None, 100.0, "m"),
    "tube.base_rotation": (None, 1000.0, "rad"),
    "tube.tendons.*.offset": (None, 1.0, "m"),
    "tube.tendons.*.angle": (None, 1000.0, "rad"),
    "tube.tendons.*.tension": (None, 1e5, "N"),
    "chain.ball_diameter": (1e-6, 1.0, "m"),
    "chain.ball_mass": (None, 10.0, "kg"),
    "chain.remanence": (None, 10.0, "T"),
    "chain.total_balls": (None, MAX_BALLS, ""),
    "chain.extended_balls": (None, MAX_BALLS, ""),
    "magnet.position": (None, 1e4, "m"),  # far magnets make uniform-field tests
    "magnet.remanence": (None, 1e18, "T"),  # numerical bound: a far "magnet" makes a uniform field
    "magnet.diameter": (1e-6, 10.0, "m"),
    "magnet.length": (1e-6, 10.0, "m"),
    "environment.gravity": (None, 1e4, "m/s^2"),
    "loads.*.s": (None, 10.0, "m"),
    "loads.*.force": (None, 1e5, "N"),
    "loads.*.moment": (None, 1e4, "N m"),
    "solver.nodes": (None, MAX_NODES, ""),
    "solver.tolerance": (1e-16, 1.0, ""),
    "solver.max_iterations": (None, 100_000, ""),
    "solver.starts": (None, 100, ""),
    "solver.print_level": (None, 12, ""),
    "ik.max_tension": (None, 1e5, "N"),
    "ik.magnet_min_distance": (None, 100.0, "m"),
    "ik.magnet_max_distance": (None, 100.0, "m"),
    "ik.keepout_point": (None, 100.0, "m"),
    "ik.keepout_sphere_center": (None, 100.0, "m"),
    "ik.keepout_sphere_radius": (None, 100.0, "m"),
    "ik.direction_weight": (None, 1e6, ""),
    "ik.magnet_clearance": (None, 100.0, "m"),
    "ik.insertion_min": (None, 100.0, "m"),
    "ik.insertion_max": (None, 100.0, "m"),
    "ik.extended_balls_min": (None, MAX_BALLS, ""),
    "ik.extended_balls_max": (None, MAX_BALLS, ""),
}
ARRAY_LIMITS = {"tube.tendons": MAX_TENDONS, "loads": MAX_LOADS}


def _limit_key(dotted: str) -> str:
    return ".".join("*" if part.isdigit() else part for part in dotted.split("."))


def _check_limits(source: str, dotted: str, value) -> None:
    """Refuse a magnitude outside `LIMITS` (one line naming the bound and its unit)."""
    limit = LIMITS.get(_limit_key(dotted))
    if limit is None:
        return
    lo, hi, unit = limit
    unit = f" {unit}" if unit else ""
    for x in value if isinstance(value, list) else [value]:
        if abs(x) > hi:
            raise _fail(source, dotted, f"must be at most {hi:g}{unit} in magnitude "
                                        f"(validation.LIMITS), got {value!r:.60}")
        if lo is not None and x != 0 and abs(x) < lo:
            raise _fail(source, dotted, f"must be at least {lo:g}{unit} in magnitude "
                                        f"(validation.LIMITS), got {value!r:.60}")


def minimum_intervals(length: float, breakpoints) -> int:
    """Fewest collocation intervals that put every breakpoint on a node.

    The breakpoints (load points, inner ball centres; clipped to [0, L]) cut [0, L] into
    segments and each segment needs at least one interval (`tube.make_grid`).
    """
    points = {0.0, float(length), *[min(max(float(b), 0.0), float(length)) for b in breakpoints]}
    return len([p for p in points if 0.0 < p < length]) + 1


def _breakpoints(doc: dict) -> list[float]:
    """The arc lengths that must be nodes (`nlp.structure_for`): loads and inner balls."""
    length = doc["tube"]["length"]
    points = [load["s"] for load in doc.get("loads", [])]
    chain = doc.get("chain")
    if chain and chain.get("total_balls", 0) > 0:
        inside = chain["total_balls"] - chain["extended_balls"]
        points += [length - k * chain["ball_diameter"] for k in range(inside - 1, -1, -1)]
    return points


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
    elif kind == "bool":
        if not isinstance(value, bool):
            raise _fail(source, dotted, f"expected true or false, got {value!r}")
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
            if len(value) > ARRAY_LIMITS[dotted]:
                raise _fail(source, dotted, f"at most {ARRAY_LIMITS[dotted]} entries, "
                                            f"got {len(value)}")
            for i, item in enumerate(value):
                _check_table(source, f"{dotted}.{i}", item, ARRAYS[dotted])
        else:
            _check_value(source, dotted, spec, value)
            if spec.kind in ("float", "int", "vec3"):
                _check_limits(source, dotted, value)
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
    nodes = doc.get("solver", {}).get("nodes", 20)
    need = minimum_intervals(length, _breakpoints(doc))
    if nodes < need:
        raise _fail(source, "solver.nodes",
                    f"must be >= {need} here (the load points and inner balls cut the tube "
                    f"into {need} segments, each needs an interval), got {nodes}")
    ik = doc.get("ik", {})
    lo, hi = ik.get("magnet_min_distance", 0.05), ik.get("magnet_max_distance", 0.30)
    if lo >= hi:
        raise _fail(source, "ik.magnet_min_distance",
                    f"must be < ik.magnet_max_distance ({hi}), got {lo}")
    for low, high, lo_v, hi_v in (("insertion_min", "insertion_max", 0.0, 0.05),
                                  ("extended_balls_min", "extended_balls_max", 1, 10)):
        lo, hi = ik.get(low, lo_v), ik.get(high, hi_v)
        if lo > hi:
            raise _fail(source, f"ik.{low}", f"must be <= ik.{high} ({hi}), got {lo}")
