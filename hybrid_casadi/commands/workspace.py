"""``hybrid-casadi workspace``: the dexterous workspace (paper section IV).

Without ``--model`` (or with ``--model closed-form``): the closed form's angle ranges
alpha_M(r), beta_M(r), as always. With ``--model sequential|coupled``: the mechanics
workspace of `hybrid_casadi.mech_workspace` (IK over direction circles), run serially or
on Dask (``--scheduler``, ``--workers``), written to ``--out DIR``.
"""

from __future__ import annotations

import argparse

from . import EXIT_FAILED, EXIT_OK, MODELS, add_common, add_parser, add_plot, check_plot_path, emit

EXAMPLES = [
    "hybrid-casadi workspace problems/paper.toml --plot workspace.png",
    "hybrid-casadi workspace problems/paper.toml --model sequential --r-values 0.01 0.03 --directions 8 "
    "--workers 2 --out out/ws",
]

MECH_OPTIONS = ("r_values", "depth", "depths", "directions", "free", "max_cold", "cold_directions", "scheduler",
                "workers", "out", "force", "stored_only", "r_continuation", "no_fill")


def _count(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _count_or_all(text: str) -> int | str:
    return "all" if text.strip().lower() == "all" else _count(text)


def register(sub) -> None:
    w = add_parser(sub, "workspace", "dexterous workspace angle ranges (closed form, paper section IV, or "
                   "the mechanics model's IK circles)", EXAMPLES)
    add_common(w, models=False)
    w.add_argument("--model", choices=MODELS, default=None,
                   help="closed-form (default: the paper's ranges) or a mechanics model (IK circles)")
    add_plot(w, "alpha_M(r) and beta_M(r) (closed form; with a mechanics model beside it)")
    w.add_argument("--r-values", dest="r_values", type=float, nargs="+", default=None, metavar="R",
                   help="distances from the tube axis, m (default: 8 across the band and beyond)")
    depth = w.add_mutually_exclusive_group()
    depth.add_argument("--depth", type=float, default=None, metavar="Z", help="target depth along z, m")
    depth.add_argument("--depths", type=float, nargs="+", default=None, metavar="Z")
    w.add_argument("--directions", type=_count, default=None, metavar="K", help="directions per circle (24)")
    w.add_argument("--free", default=None, metavar="NAMES",
                   help="free IK inputs, comma-separated (default tension,rotation,magnet-direction)")
    w.add_argument("--max-cold", dest="max_cold", type=_count, default=None, metavar="N",
                   help="ranked cold starts per direction that no neighbour reaches (2; fewer: unmet "
                        "directions cost less)")
    w.add_argument("--cold-directions", dest="cold_directions", type=_count_or_all, default=None, metavar="N|all",
                   help="directions per circle that get those cold starts (3; the rest by continuation "
                        "and mirror images; 'all': every unmet direction)")
    w.add_argument("--r-continuation", dest="r_continuation", action="store_true",
                   help="start each circle from its neighbour in r, out from the band's middle "
                        "(default: every circle on its own)")
    w.add_argument("--no-fill", dest="no_fill", action="store_true",
                   help="no fill pass (default: once the circles are done, their unmet directions are walked "
                        "from the met ones of the neighbouring r)")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                   help="Dask: 'local' (a LocalCluster on 127.0.0.1) or tcp://HOST:PORT")
    w.add_argument("--workers", type=_count, default=None, metavar="N",
                   help="worker processes of a local cluster (> 1 implies --scheduler local)")
    w.add_argument("--out", default=None, metavar="DIR", help="run directory (default out/workspace)")
    w.add_argument("--force", action="store_true", help="recompute finished circles")
    w.add_argument("--stored-only", dest="stored_only", action="store_true",
                   help="compute nothing: report (and plot) the circles already in --out")


def run(args) -> int:
    from .. import api
    from ..validation import ProblemError

    if args.model not in (None, "closed-form") and args.plot and args.out:
        from pathlib import Path

        try:  # the run directory is made anyway: a --plot inside it is a writable place
            Path(args.out).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ProblemError(f"--out: {args.out}: cannot create directory ({exc})") from None
    check_plot_path(args.plot)
    problem = api.load_problem(args.problem, args.overrides)
    if args.model in (None, "closed-form"):
        given = [o for o in MECH_OPTIONS if getattr(args, o, None) not in (None, False)]
        if given:
            raise ProblemError(f"workspace: --{given[0].replace('_', '-')} needs --model sequential or coupled")
        from ..report import summarize_workspace

        result = api.workspace(problem)
        emit(result, args.json, summarize_workspace)
        if args.plot:
            from ..plots import plot_workspace, use_file_backend

            use_file_backend()
            plot_workspace(problem, args.plot)
        return EXIT_OK
    return _run_mechanics(problem, args)


def _run_mechanics(problem, args) -> int:
    from .. import mech_workspace as mw
    from ..jsonio import dumps
    from ..runs import make_engine

    depths = args.depths if args.depths is not None else ([args.depth] if args.depth is not None else None)
    free = mw.parse_free(args.free)
    engine = make_engine(args.scheduler, args.workers or 1)
    with engine:
        doc = mw.compute(problem, args.model, r_values=args.r_values, depths=depths,
                         directions=args.directions or 24, free=free, engine=engine,
                         out=args.out or "out/workspace", force=args.force, progress=True,
                         max_cold=mw.DEFAULT_MAX_COLD if args.max_cold is None else args.max_cold,
                         stored_only=args.stored_only, r_continuation=args.r_continuation,
                         fill=not args.no_fill,
                         cold_directions=(mw.DEFAULT_COLD_DIRECTIONS if args.cold_directions is None
                                          else None if args.cold_directions == "all" else args.cold_directions))
    if args.json:
        print(dumps(doc))
    else:
        print(summary(doc, args.out or "out/workspace"))
    if args.plot:
        from ..plots import use_file_backend

        use_file_backend()
        mw.plot(doc, args.plot)
    return EXIT_FAILED if any(p["task"]["status"] != "done" for p in doc["points"]) else EXIT_OK


def summary(doc: dict, out: str) -> str:
    """One screen: per depth, r and plane, the met count, arcs and the closed-form range (deg)."""
    import math

    deg = 180.0 / math.pi
    lines = [f"mechanics workspace ({doc['model']} model, K = {doc['directions']}, free: {', '.join(doc['free'])})",
             f"{'depth mm':>9} {'r mm':>7} {'plane':>5} {'met':>5} {'largest arc':>11} {'measure':>8} "
             f"{'closed form':>11}  (deg)"]
    for p in doc["points"]:
        la = "-" if p["largest_arc"] is None else f"{p['largest_arc'] * deg:.0f}"
        me = "-" if p["met_measure"] is None else f"{p['met_measure'] * deg:.0f}"
        lines.append(f"{1e3 * p['depth']:9.2f} {1e3 * p['r']:7.2f} {p['plane']:>5} "
                     f"{len(p['met']):>2}/{doc['directions']:<2} {la:>11} {me:>8} "
                     f"{p['closed_form_range'] * deg:11.0f}"
                     + ("" if p["task"]["status"] == "done"
                        else f"  task {p['task']['status']}: {p['task']['reason']}"))
    run = doc["run"]
    sps = run["solves_per_second"]
    lines.append(f"{run['tasks']} circles ({run['computed']} computed, {run['reused']} reused) on "
                 f"{run['scheduler']} ({run['workers']} worker(s)), {run['seconds']:.1f} s"
                 + (f", {sps:.2f} IK solves/s" if sps else "")
                 + f"; results in {out}/workspace.json, workspace.csv (m, rad)")
    return "\n".join(lines)
