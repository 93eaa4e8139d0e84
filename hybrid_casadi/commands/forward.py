"""``hybrid-casadi forward``: forward statics (mechanics models) or kinematics (closed form)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK, add_common, emit, starts_count


def register(sub) -> None:
    f = sub.add_parser("forward", help="forward statics / kinematics")
    add_common(f)
    f.add_argument("--starts", type=starts_count, default=None, help="keep the lowest-energy minimum of K starts")
    f.add_argument("--plot", default=None, metavar="FILE", help="front, side and 3-D views")
    f.add_argument("--uncertainty", default=None, metavar="FILE",
                   help="TOML of parameter standard deviations: adds the tip's 1-sigma covariance")


def run(args) -> int:
    from .. import api
    from ..report import summarize_forward

    problem = api.load_problem(args.problem, args.overrides)
    result = api.forward(problem, model=args.model, starts=args.starts)
    if args.uncertainty:  # linear propagation at the same (deterministic) equilibrium
        if args.model == "closed-form":
            from ..validation import ProblemError

            raise ProblemError("--uncertainty: needs a mechanics model (sequential or coupled)")
        result.data["uncertainty"] = api.propagate_uncertainty(problem, args.uncertainty, args.model)
    if args.plot:
        from ..plots import plot_robot

        plot_robot(result.data, problem, args.plot)
    emit(result, args.json, summarize_forward)
    return EXIT_OK if result.solved else EXIT_FAILED
