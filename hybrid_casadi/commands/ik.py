"""``hybrid-casadi ik``: inverse kinematics (closed form or mechanics, optionally placing the magnet)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK, EXIT_UNREACHABLE, add_common, emit


def register(sub) -> None:
    k = sub.add_parser("ik", help="inverse kinematics")
    add_common(k)
    k.add_argument("--goal", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"))
    k.add_argument("--direction", type=float, nargs=3, required=True, metavar=("VX", "VY", "VZ"))
    k.add_argument("--place-magnet", action="store_true", help="also choose the magnet position")
    k.add_argument("--free", default=None, metavar="NAMES",
                   help="inputs to solve for, comma-separated: tension, rotation, magnet-direction (the "
                        "default set), magnet-position, insertion, extension")


def run(args) -> int:
    from .. import api
    from ..report import summarize_ik

    problem = api.load_problem(args.problem, args.overrides)
    result = api.inverse(problem, args.goal, args.direction, model=args.model, place_magnet=args.place_magnet,
                         free=args.free)
    emit(result, args.json, summarize_ik)
    return {"solved": EXIT_OK, "unreachable": EXIT_UNREACHABLE}.get(result.status, EXIT_FAILED)
