"""``hybrid-casadi forward``: forward statics (mechanics models) or kinematics (closed form)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK, add_common, add_parser, add_plot, check_plot_path, emit, starts_count

EXAMPLES = [
    "hybrid-casadi forward problems/paper.toml --model coupled --set tube.tendons.0.tension=13.734 --json",
    "hybrid-casadi forward problems/paper.toml --model closed-form --plot robot.png",
]


def register(sub) -> None:
    f = add_parser(sub, "forward", "forward statics / kinematics of one problem", EXAMPLES)
    add_common(f)
    f.add_argument("--starts", type=starts_count, default=None, metavar="K",
                   help="keep the lowest-energy minimum of K starts (default: solver.starts of the file)")
    f.add_argument("--seed", type=int, default=0, metavar="N",
                   help="seed of the random starts 2..K of --starts (reproducible runs)")
    add_plot(f, "the front, side and 3-D views")
    f.add_argument("--export", default=None, metavar="FILE.vtk|FILE.html",
                   help="the solved robot as VTK PolyData (.vtk) or an interactive 3-D view (.html, "
                        'needs the extra "hybrid_casadi[viz]")')
    f.add_argument("--uncertainty", default=None, metavar="FILE",
                   help="TOML of parameter standard deviations: adds the tip's 1-sigma covariance")


def run(args) -> int:
    from .. import api
    from ..report import summarize_forward

    check_plot_path(args.plot)
    problem = api.load_problem(args.problem, args.overrides)
    if args.export:
        from ..plots.export import check_export_path

        check_export_path(args.export)
    if args.uncertainty and args.model == "closed-form":
        from ..validation import ProblemError

        raise ProblemError("--uncertainty: needs a mechanics model (sequential or coupled)")
    result = api.forward(problem, model=args.model, starts=args.starts, seed=args.seed)
    if args.uncertainty:  # linear propagation at the same (deterministic) equilibrium
        result.data["uncertainty"] = api.propagate_uncertainty(problem, args.uncertainty, args.model)
    emit(result, args.json, summarize_forward)  # printed before any plotting
    if args.plot:
        from ..plots import plot_robot, use_file_backend

        use_file_backend()
        plot_robot(result.data, problem, args.plot)
    if args.export and result.data.get("centerline"):
        from ..plots.export import export

        export(result.data, problem, args.export)
    return EXIT_OK if result.solved else EXIT_FAILED
