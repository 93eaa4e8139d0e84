"""``hybrid-casadi batch``: every case of a batch file, with Table I when measurements are given."""

from __future__ import annotations

from . import MODELS, add_parser

EXAMPLES = [
    "hybrid-casadi batch problems/experiments_24.toml --out out/exp --workers 2",
    "hybrid-casadi batch problems/experiments_24.toml --out out/exp --measured data/measured_synthetic.csv --plots",
]


def register(sub) -> None:
    b = add_parser(sub, "batch", "run every case of a batch file (the paper's 24 experiments, ...)", EXAMPLES)
    b.add_argument("problem", metavar="BATCH", help="batch file (TOML): base problem, [axes], [set]")
    b.add_argument("--model", choices=MODELS, default="sequential",
                   help="closed-form, sequential (the paper's) or coupled")
    b.add_argument("--out", default="out", metavar="DIR",
                   help="output directory: case_KK.json, cases.csv, manifest.json, ...")
    b.add_argument("--measured", default=None, metavar="CSV",
                   help="measured positions (m; columns case, tube_tip_proxy_x/y/z, tip_x/y/z): "
                        "writes errors.csv and table.md (Table I)")
    b.add_argument("--workers", type=int, default=1, metavar="N", help="worker processes")
    b.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                   help="run the cases on Dask: 'local' (a LocalCluster of --workers on 127.0.0.1) or tcp://HOST:PORT")
    b.add_argument("--force", action="store_true", help="recompute finished cases")
    b.add_argument("--plots", action="store_true", help="write each case's front/side view and summary.png")
    b.add_argument("--uncertainty", default=None, metavar="FILE",
                   help="TOML of parameter standard deviations: 1-sigma tip covariance columns in "
                        "cases.csv, ellipses on the --plots figures")
    b.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a key of every case (SI units), e.g. solver.nodes=20; repeatable")
    b.add_argument("--allow-large", action="store_true",
                   help="run a batch of more cases than batch.MAX_CASES")


def run(args) -> int:
    from ..batch import run_batch_cli

    return run_batch_cli(args)
