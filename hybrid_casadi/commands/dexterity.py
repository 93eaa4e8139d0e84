"""``hybrid-casadi dexterity``: a target approached from every direction of a plane's circle on
the mechanics model (paper section V-B, Fig. 6; docs/dexterity.md)."""

from __future__ import annotations

from pathlib import Path

from . import EXIT_OK, EXIT_UNREACHABLE, add_common, add_parser, add_plot, check_plot_path

EXAMPLES = [
    "hybrid-casadi dexterity problems/dexterity.toml --target 0.025 0 0.11 --plane front --directions 8 "
    "--out out/dex --plot out/dex/dexterity.png",
    "hybrid-casadi dexterity problems/dexterity.toml --target 0.025 0 0.11 --directions 24 --model coupled "
    "--free tension,rotation,magnet-direction,magnet-position,insertion,extension --out out/dex_full",
]


def register(sub) -> None:
    d = add_parser(sub, "dexterity", "approach a target from every direction of a circle (paper V-B)", EXAMPLES)
    add_common(d, models=("sequential", "coupled"))
    d.add_argument("--target", type=float, nargs=3, required=True, metavar=("X_M", "Y_M", "Z_M"),
                   help="the target for the distal ball's centre, m, world frame")
    d.add_argument("--plane", choices=("front", "side", "both"), default="both",
                   help="front: directions (cos a, sin a, 0); side: (sin a, 0, cos a)")
    d.add_argument("--directions", type=int, default=24, metavar="K", help="directions per plane")
    d.add_argument("--free", default=None, metavar="NAMES",
                   help="free inputs, comma-separated (tension,rotation,magnet-direction,"
                        "magnet-position,insertion,extension); default the first three")
    d.add_argument("--out", default="out/dexterity", metavar="DIR", help="writes dexterity.json there")
    add_plot(d, "the met configurations per plane (like the paper's Fig. 6)")
    d.add_argument("--what-if", dest="what_if", action="store_true",
                   help="then solve every unmet direction again under one change at a time (field x1.5, x2, "
                        "magnet closer, 3 more balls, tension x2): what it would take")


def run(args) -> int:
    from .. import api
    from ..jsonio import write_json
    from ..validation import ProblemError

    if args.directions < 1:
        raise ProblemError(f"dexterity: --directions must be >= 1, got {args.directions}")
    out = Path(args.out)
    try:  # the run directory first: a --plot inside it is then a writable place
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ProblemError(f"--out: {out}: cannot create directory ({exc})") from None
    check_plot_path(args.plot)
    problem = api.load_problem(args.problem, args.overrides)
    result = api.dexterity(problem, args.target, plane=args.plane, directions=args.directions,
                           model=args.model, free=args.free, what_if=args.what_if)
    write_json(out / "dexterity.json", result.data)
    if args.plot:
        from ..dexterity_search import plot_dexterity

        plot_dexterity(result.data, args.plot)
    if args.json:
        print(result.to_json())
    else:
        print(result.summary_text())
        wit = result.data.get("what_it_would_take")
        if wit:
            from ..what_if import summary_line

            for pl, w in wit.items():
                if pl != "seconds":
                    print(f"{pl}: " + summary_line(w["met_with"], w["unmet"]))
        print(f"wrote {out / 'dexterity.json'}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK if all(s["met"] == s["requested"] for s in result.data["summary"].values()) \
        else EXIT_UNREACHABLE
