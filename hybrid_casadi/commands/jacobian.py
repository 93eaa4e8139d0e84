"""``hybrid-casadi jacobian``: d(tip, tip_direction, tube_tip_proxy)/d(inputs, parameters) at the
solved equilibrium (`hybrid_casadi.sensitivity`, docs/sensitivity.md)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK, add_common, add_parser

EXAMPLES = [
    "hybrid-casadi jacobian problems/paper.toml --model coupled --set tube.tendons.0.tension=3.924 --json",
    "hybrid-casadi jacobian problems/paper.toml --wrt tube.youngs_modulus,magnet.position[2]",
]


def register(sub) -> None:
    j = add_parser(sub, "jacobian", "tip sensitivities from the NLP (implicit function theorem)", EXAMPLES)
    add_common(j, models=("sequential", "coupled"))
    j.add_argument("--wrt", default=None, metavar="NAMES",
                   help="comma-separated dotted keys, SI units (default: the inputs: each tension [N], "
                        "tube.base_rotation [rad], insertion [m], magnet.position [m], magnet.direction [1])")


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
