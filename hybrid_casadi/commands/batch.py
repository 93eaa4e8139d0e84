"""``hybrid-casadi batch``: every case of a batch file, with Table I when measurements are given."""

from __future__ import annotations

from . import MODELS


def register(sub) -> None:
    b = sub.add_parser("batch", help="run every case of a batch file")
    b.add_argument("problem", metavar="BATCH", help="batch file (TOML)")
    b.add_argument("--model", choices=MODELS, default="sequential")
    b.add_argument("--out", default="out", metavar="DIR")
    b.add_argument("--measured", default=None, metavar="CSV")
    b.add_argument("--workers", type=int, default=1)
    b.add_argument("--scheduler", default=None, metavar="ADDRESS|local",
                   help="run the cases on Dask: 'local' (LocalCluster of --workers) or tcp://HOST:PORT")
    b.add_argument("--force", action="store_true", help="recompute finished cases")
    b.add_argument("--plots", action="store_true", help="write each case's front/side view")
    b.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    b.add_argument("--allow-large", action="store_true",
                   help="run a batch of more cases than batch.MAX_CASES")


def run(args) -> int:
    from ..batch import run_batch_cli

    return run_batch_cli(args)
