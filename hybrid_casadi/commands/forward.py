"""``hybrid-casadi forward``: forward statics (mechanics models) or kinematics (closed form)."""

from __future__ import annotations

from . import EXIT_FAILED, EXIT_OK, add_common, emit, starts_count


def register(sub) -> None:
    f = sub.add_parser("forward", help="forward statics / kinematics")
    add_common(f)
    f.add_argument("--starts", type=starts_count, default=None, help="keep the lowest-energy minimum of K starts")
    f.add_argument("--plot", default=None, metavar="FILE", help="front, side and 3-D views")
    f.add_argument("--export", default=None, metavar="FILE.vtk|FILE.html",
                   help="the solved robot as VTK PolyData (.vtk) or an interactive 3-D view (.html, "
                        'needs the extra "hybrid_casadi[viz]")')


def run(args) -> int:
    from .. import api
    from ..report import summarize_forward

    problem = api.load_problem(args.problem, args.overrides)
    if args.export:
        from ..plots.export import check_export_path

        check_export_path(args.export)
    result = api.forward(problem, model=args.model, starts=args.starts)
    if args.plot:
        from ..plots import plot_robot, use_file_backend

        use_file_backend()
        plot_robot(result.data, problem, args.plot)
    if args.export and result.data.get("centerline"):
        from ..plots.export import export

        export(result.data, problem, args.export)
    emit(result, args.json, summarize_forward)
    return EXIT_OK if result.solved else EXIT_FAILED
