"""``hybrid-casadi workspace``: the dexterous workspace angle ranges (paper section IV)."""

from __future__ import annotations

from . import EXIT_OK, add_common, emit


def register(sub) -> None:
    w = sub.add_parser("workspace", help="dexterous workspace angle ranges (paper section IV)")
    add_common(w, models=False)
    w.add_argument("--plot", default=None, metavar="FILE")


def run(args) -> int:
    from .. import api
    from ..report import summarize_workspace

    problem = api.load_problem(args.problem, args.overrides)
    result = api.workspace(problem)
    if args.plot:
        from ..plots import plot_workspace, use_file_backend

        use_file_backend()
        plot_workspace(problem, args.plot)
    emit(result, args.json, summarize_workspace)
    return EXIT_OK
