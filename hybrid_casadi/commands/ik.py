"""``hybrid-casadi ik``: inverse kinematics (closed form or mechanics, optionally placing the magnet)."""

from __future__ import annotations

import math

from . import EXIT_FAILED, EXIT_OK, EXIT_UNREACHABLE, add_common, add_parser, emit

EXAMPLES = [
    "hybrid-casadi ik problems/paper.toml --model closed-form --goal 0.03 -0.03 0.095 --direction 0 -1 0.3",
    "hybrid-casadi ik problems/paper.toml --model sequential --place-magnet --goal 0.03 -0.03 0.095 "
    "--direction 0 -1 0.3",
]
FAR = 10.0
"""A goal more than FAR robot lengths from the base gets a hint about units."""


def register(sub) -> None:
    k = add_parser(sub, "ik", "inverse kinematics: the inputs that put the distal ball at a goal", EXAMPLES)
    add_common(k)
    k.add_argument("--goal", type=float, nargs=3, required=True, metavar=("X_M", "Y_M", "Z_M"),
                   help="the distal ball's centre, m, world frame")
    k.add_argument("--direction", type=float, nargs=3, required=True, metavar=("VX", "VY", "VZ"),
                   help="approach direction of the last chain link (any length, normalised)")
    k.add_argument("--place-magnet", action="store_true",
                   help="also choose the magnet position (within the [ik] region of the file)")
    k.add_argument("--free", default=None, metavar="NAMES",
                   help="inputs to solve for, comma-separated: tension, rotation, magnet-direction (the "
                        "default set), magnet-position, insertion, extension")


def units_hint(problem, goal) -> str | None:
    """A hint when the goal lies more than `FAR` robot lengths from the base (units?)."""
    chain = problem.chain
    length = problem.tube.length + (chain.extended_balls * chain.ball_diameter if chain else 0.0)
    dist = math.dist(goal, problem.tube.base_position)
    if dist <= FAR * length:
        return None
    return (f"hint: the goal is {dist:.4g} m from the base, {dist / length:.0f} times the robot's "
            f"length ({length:.4g} m); --goal is in metres (e.g. 30 mm is 0.03)")


def run(args) -> int:
    from .. import api
    from ..log import LOGGER
    from ..report import summarize_ik

    problem = api.load_problem(args.problem, args.overrides)
    hint = units_hint(problem, args.goal)
    if hint:
        LOGGER.warning(hint)
    result = api.inverse(problem, args.goal, args.direction, model=args.model, place_magnet=args.place_magnet,
                         free=args.free)
    if hint and result.status != "solved":
        result.data["warnings"] = [*(result.data.get("warnings") or []), hint]
    emit(result, args.json, lambda r: summarize_ik(r, placed=args.place_magnet))
    return {"solved": EXIT_OK, "unreachable": EXIT_UNREACHABLE}.get(result.status, EXIT_FAILED)
