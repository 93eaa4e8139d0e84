"""Benchmark of the mechanics workspace engine: serial loop vs a Dask LocalCluster.

The same workspace (default: the paper's robot, sequential model, 4 r values x K = 6
directions x 2 planes, 6 collocation intervals to keep it short on a shared machine) is run
in one process in turn: the serial loop in this process, then a LocalCluster of 1 worker and
of 2 workers (processes, one thread each, 127.0.0.1). Every engine compiles its NLPs once
per process, inside the timed run. Reports wall time, IK solves per second, the speed-up
against serial and the scaling efficiency (speed-up / workers), and checks that every
engine met the same directions.

    python scripts/bench_workspace.py [--model sequential] [--nodes 6] [--directions 6]
        [--r-values 0.01 0.025 0.05 0.07] [--workers 1 2] [--out out/bench_workspace.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default=str(Path(__file__).resolve().parents[1] / "problems" / "paper.toml"))
    ap.add_argument("--model", default="sequential")
    ap.add_argument("--nodes", type=int, default=6)
    ap.add_argument("--directions", type=int, default=6)
    ap.add_argument("--r-values", type=float, nargs="+", default=[0.01, 0.025, 0.05, 0.07])
    ap.add_argument("--free", default=None)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", default="out/bench_workspace.json")
    args = ap.parse_args()
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    import hybrid_casadi as hc
    from hybrid_casadi import mech_workspace as mw
    from hybrid_casadi.runs import DaskEngine, SerialEngine

    problem = hc.load_problem(args.problem, [f"solver.nodes={args.nodes}"])
    kw = {"r_values": args.r_values, "directions": args.directions, "free": args.free}
    rows, met = [], {}
    runs = [("serial", None)] + [(f"dask x{n}", n) for n in args.workers]
    for name, n in runs:
        t0 = time.perf_counter()
        if n is None:
            doc = mw.compute(problem, args.model, engine=SerialEngine(), **kw)
            startup = 0.0
        else:
            with DaskEngine("local", n) as engine:
                startup = time.perf_counter() - t0
                doc = mw.compute(problem, args.model, engine=engine, **kw)
        run = doc["run"]
        met[name] = [p["statuses"] for p in doc["points"]]
        rows.append({"engine": name, "workers": n or 1, "seconds": run["seconds"], "cluster_start_seconds": startup,
                     "solves": run["solves"], "solves_per_second": run["solves_per_second"],
                     "nlp_builds": run["nlp_builds"]})
        print(f"{name:10s} {run['seconds']:7.1f} s  {run['solves_per_second']:.3f} solves/s "
              f"(cluster start {startup:.1f} s, NLP builds per process {run['nlp_builds']})", flush=True)
    base = rows[0]["seconds"]
    for r in rows:
        r["speedup"] = base / r["seconds"]
        r["efficiency"] = r["speedup"] / r["workers"]
    same = all(v == met["serial"] for v in met.values())
    out = {"problem": args.problem, "model": args.model, "nodes": args.nodes, "directions": args.directions,
           "r_values": args.r_values, "free": args.free, "cpus": os.cpu_count(), "same_statuses": same,
           "rows": rows, "units": {"seconds": "s", "solves_per_second": "1/s"}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print("\n| engine | workers | wall s | IK solves/s | speed-up | efficiency |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['engine']} | {r['workers']} | {r['seconds']:.1f} | {r['solves_per_second']:.3f} | "
              f"{r['speedup']:.2f} | {r['efficiency']:.2f} |")
    print(f"\nsame met directions on every engine: {same}; {os.cpu_count()} CPUs (shared)")


if __name__ == "__main__":
    main()
