"""``hybrid-casadi workspace``: the dexterous workspace angle ranges (paper section IV)."""

from __future__ import annotations

from . import EXIT_OK, add_common, add_parser, add_plot, check_plot_path, emit

EXAMPLES = [
    "hybrid-casadi workspace problems/paper.toml --json",
    "hybrid-casadi workspace problems/paper.toml --plot workspace.png",
]


def register(sub) -> None:
    w = add_parser(sub, "workspace", "dexterous workspace angle ranges (closed form, paper section IV)",
                   EXAMPLES)
    add_common(w, models=False)
    add_plot(w, "alpha_M(r) and beta_M(r)")


def run(args) -> int:
    from .. import api
    from ..report import summarize_workspace

    check_plot_path(args.plot)
    problem = api.load_problem(args.problem, args.overrides)
    result = api.workspace(problem)
    emit(result, args.json, summarize_workspace)
    if args.plot:
        from ..plots import plot_workspace, use_file_backend

        use_file_backend()
        plot_workspace(problem, args.plot)
    return EXIT_OK
