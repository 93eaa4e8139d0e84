"""Wall time of the whole 24-case batch per model and worker count, NLP build included.

    python scripts/bench_batch.py [--batch problems/experiments_24.toml | --sweep 20] [--models ...]
                                  [--workers 1 2] [--warm cold warm] [--repeat 1]

``--sweep N`` runs a generated batch instead: paper.toml with N tendon tensions from 0 to
13.734 N (the fine sweep a warm continuation is made for).

Each measurement is a fresh subprocess `python -m hybrid_casadi batch BATCH --model M
--workers W --out TMPDIR --force`, timed from outside (interpreter start, imports, NLP
builds, all solves, file writing); "warm" rows run the same batch through
`run_batch(..., warm=True)` in a fresh interpreter (the CLI has no warm option).
Also reports the sum of the per-case wall seconds from cases.csv (the first case of each
structure includes its NLP build) and the load average, since the machine may be shared.
Prints a table.
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_once(batch, model, workers, keep=None, warm=False) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        if keep is not None:  # keep the outputs (e.g. for scripts/compare_models.py)
            tmp = str(Path(keep) / f"{model}_w{workers}{'_warm' if warm else ''}")
        cmd = [sys.executable, "-m", "hybrid_casadi", "batch", str(batch), "--model", model,
               "--workers", str(workers), "--out", tmp, "--force"]
        if warm:  # the CLI has no --warm: same run through the API, in a fresh interpreter
            cmd = [sys.executable, "-c",
                   "import sys; from hybrid_casadi.batch import run_batch; "
                   f"s = run_batch({str(batch)!r}, {model!r}, {tmp!r}, workers={workers}, "
                   "force=True, progress=False, warm=True, echo=True); "
                   "sys.exit(1 if s['failed'] else 0)"]
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        rows = list(csv.DictReader(open(Path(tmp) / "cases.csv", newline=""))) \
            if (Path(tmp) / "cases.csv").exists() else []
    secs = sorted(float(r["seconds"]) for r in rows if r["seconds"])
    return {"wall": wall, "rc": res.returncode, "load": load,
            "solved": sum(r["status"] == "solved" for r in rows), "cases": len(rows),
            "case_sum": sum(secs), "case_median": secs[len(secs) // 2] if secs else float("nan"),
            "case_max": secs[-1] if secs else float("nan"),
            "stderr": res.stderr.strip().splitlines()[-1:] if res.returncode not in (0, 1) else []}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default=str(ROOT / "problems" / "experiments_24.toml"))
    ap.add_argument("--sweep", type=int, default=0, metavar="N",
                    help="a generated batch: N tensions 0..13.734 N on paper.toml")
    ap.add_argument("--models", nargs="+", default=["closed-form", "sequential", "coupled"])
    ap.add_argument("--workers", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--warm", nargs="+", choices=["cold", "warm"], default=["cold", "warm"],
                    help="cold: warm=False per case (the CLI, order-independent results); "
                         "warm: each case warm-started from the previous one of its structure")
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="write each run into DIR/MODEL_wW instead of a temporary directory")
    args = ap.parse_args(argv)
    if args.sweep:
        tmpdir = tempfile.mkdtemp(prefix="bench_sweep_")
        values = ", ".join(repr(round(13.734 * k / max(args.sweep - 1, 1), 6)) for k in range(args.sweep))
        args.batch = str(Path(tmpdir) / f"sweep_{args.sweep}.toml")
        Path(args.batch).write_text(f'base = "{(ROOT / "problems" / "paper.toml").as_posix()}"\n'
                                    f'[axes]\n"tube.tendons.0.tension" = [{values}]\n', encoding="utf-8")
    try:
        return _table(args)
    finally:
        if args.sweep:
            shutil.rmtree(Path(args.batch).parent, ignore_errors=True)


def _table(args) -> int:
    print(f"batch {args.batch}; {os.cpu_count()} CPUs; each row = fresh subprocess, --force")
    head = (f"{'model':12s} {'start':5s} {'workers':>7s} {'wall [s]':>9s} {'solved':>7s} {'sum case [s]':>13s} "
            f"{'median case [s]':>16s} {'max case [s]':>13s} {'load avg':>9s}")
    print(head)
    print("-" * len(head))
    for model in args.models:
        for start, w in ((s, w) for s in args.warm for w in args.workers):
            if start == "warm" and model == "closed-form":
                continue
            for _ in range(args.repeat):
                r = run_once(args.batch, model, w, args.keep, start == "warm")
                print(f"{model:12s} {start:5s} {w:7d} {r['wall']:9.2f} {r['solved']:>3d}/{r['cases']:<3d} "
                      f"{r['case_sum']:13.2f} {r['case_median']:16.3f} {r['case_max']:13.2f} "
                      f"{r['load']:9.2f}"
                      + (f"  rc={r['rc']} {r['stderr']}" if r["stderr"] else ""), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
