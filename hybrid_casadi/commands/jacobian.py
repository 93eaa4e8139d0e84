"""``hybrid-casadi jacobian``: d(tip, tip_direction, tube_tip_proxy)/d(inputs, parameters) at the
solved equilibrium (`hybrid_casadi.sensitivity`, docs/sensitivity.md)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK


def register(sub) -> None:
    j = sub.add_parser("jacobian", help="tip sensitivities from the NLP (implicit function theorem)")
    j.add_argument("problem", help="problem file (TOML)")
    j.add_argument("--model", choices=("sequential", "coupled"), default="sequential")
    j.add_argument("--wrt", default=None, metavar="NAMES",
                   help="comma-separated dotted keys (default: the inputs: tension, tube.base_rotation, "
                        "insertion, magnet.position, magnet.direction)")
    j.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    j.add_argument("--json", action="store_true", help="print the result as one JSON object")


def summary(data: dict) -> str:
    lines = [f"jacobian ({data['model']} model): {data['status']}"]
    if data.get("reason"):
        lines.append(f"reason: {data['reason']}")
    if not data["matrix"]:
        return "\n".join(lines)
    wrt = data["wrt"]
    width = max(len(w) for w in data["outputs"])
    lines.append(" " * width + "  " + "  ".join(f"{k:>11d}" for k in range(len(wrt))))
    for name, row in zip(data["outputs"], data["matrix"], strict=True):
        lines.append(name.ljust(width) + "  " + "  ".join(f"{v:11.4e}" for v in row))
    lines += [f"column {k}: {w}" for k, w in enumerate(wrt)]
    if data.get("active_contacts"):
        lines.append(f"held contacts: {data['active_contacts']}")
    if data.get("weakly_active_contacts"):
        lines.append(f"contacts at a switch (treated as open): {data['weakly_active_contacts']}")
    return "\n".join(lines)


def run(args) -> int:
    from .. import api

    problem = api.load_problem(args.problem, args.overrides)
    result = api.jacobian(problem, model=args.model, wrt=args.wrt)
    print(result.to_json() if args.json else summary(result.data))
    return EXIT_OK if result.solved else EXIT_FAILED
