"""``hybrid-casadi dexterity``: a target approached from every direction of a plane's circle on
the mechanics model (paper section V-B, Fig. 6; docs/dexterity.md)."""

from __future__ import annotations

from pathlib import Path

from . import EXIT_OK, EXIT_UNREACHABLE, add_common


def register(sub) -> None:
    d = sub.add_parser("dexterity", help="approach a target from every direction of a circle (paper V-B)")
    add_common(d, models=False)
    d.add_argument("--model", choices=("sequential", "coupled"), default="sequential")
    d.add_argument("--target", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"))
    d.add_argument("--plane", choices=("front", "side", "both"), default="both")
    d.add_argument("--directions", type=int, default=24, metavar="K", help="directions per plane")
    d.add_argument("--free", default=None, metavar="NAMES",
                   help="free inputs, comma-separated (tension,rotation,magnet-direction,"
                        "magnet-position,insertion,extension); default the first three")
    d.add_argument("--out", default="out/dexterity", metavar="DIR")
    d.add_argument("--plot", default=None, metavar="FILE")


def run(args) -> int:
    from .. import api
    from ..jsonio import write_json
    from ..validation import ProblemError

    if args.directions < 1:
        raise ProblemError(f"dexterity: --directions must be >= 1, got {args.directions}")
    problem = api.load_problem(args.problem, args.overrides)
    result = api.dexterity(problem, args.target, plane=args.plane, directions=args.directions,
                           model=args.model, free=args.free)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "dexterity.json", result.data)
    if args.plot:
        from ..dexterity_search import plot_dexterity

        plot_dexterity(result.data, args.plot)
    if args.json:
        print(result.to_json())
    else:
        print(result.summary_text())
        print(f"wrote {out / 'dexterity.json'}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK if all(s["met"] == s["requested"] for s in result.data["summary"].values()) \
        else EXIT_UNREACHABLE
