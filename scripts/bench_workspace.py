"""Benchmark of the mechanics workspace engine: serial loop vs a Dask LocalCluster.

The same workspace (default: problems/dexterity.toml, the paper's robot with every IK input
free and the exact field, sequential model, 10 collocation intervals, target depth 110 mm,
2 r values x K = 24 directions x 2 planes) is run in one process in turn: the serial loop in
this process, then a LocalCluster of 1 worker and of 2 workers (processes, one thread each,
127.0.0.1). Every engine compiles its NLPs once per process, inside the timed run (the
serial loop first drops this process's caches so that it builds them too). Reports wall
time, IK solves per second, the speed-up against serial and the scaling efficiency
(speed-up / workers), and where a parallel run loses against the ideal: the sum of the task
times (circles and fill tasks) over workers x wall (utilisation), the longest circle task (a
lower bound of the wall time whatever the number of workers) and the cluster start; and checks that every engine met the
same directions. The load average is recorded before and after.

The machine's own ceiling is measured first (``--no-ceiling`` skips it): one IK circle task
(sequential, 8 front directions at (25, 0, 110) mm, NLP builds included) in one process
alone, then the same task in two processes at once. Two processes on two cores are slower
each than one alone where the cores share caches, memory bandwidth or a physical core under
the hypervisor; 2 x (time alone) / (wall of the pair) is the speed-up 2 workers can reach at
most on this machine, and the Dask rows are also given against it.

    python scripts/bench_workspace.py [--model sequential] [--nodes 10] [--directions 24]
        [--r-values 0.0229 0.0548] [--depth 0.110] [--workers 1 2] [--no-serial]
        [--depths Z ...] [--planes front side] [--max-cold N] [--cold-directions N|all]
        [--map] [--r-continuation] [--rounds N] [--out out/bench_workspace.json]

``--rounds N``: the engines run in turn N times (serial, 1 worker, 2 workers, serial, ...).
This machine's speed drifts by up to 1.5x within minutes (docs/performance.md), so one engine
after the other can read a drift as a speed-up or a loss; each round's own speed-ups are
printed, and each engine's row is its fastest round.

``--map``: the whole map's 8 r values (`mech_workspace.default_r_values`); circles are chained
in r (each starts from its neighbour's solutions) with ``--r-continuation``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

ALL_FREE = "tension,rotation,magnet-direction,magnet-position,insertion,extension"
"""`hybrid_casadi.mech_workspace.FREE_NAMES`, written out: importing the package here would
load numpy in the spawned ceiling processes before their one-BLAS-thread setting."""


def _drop_caches() -> None:
    from hybrid_casadi import ik, statics

    ik._CACHE.clear()
    statics._CACHE.clear()


def _ceiling_task(problem_path: str, nodes: int) -> float:
    """One process's share of `parallel_ceiling`: a fixed IK circle task (s)."""
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    import hybrid_casadi as hc
    from hybrid_casadi.dexterity_search import solve_circle

    problem = hc.load_problem(problem_path, [f"solver.nodes={nodes}"])
    t0 = time.perf_counter()
    solve_circle(problem, [0.025, 0.0, 0.110], "front", 8, "sequential", ALL_FREE)
    return time.perf_counter() - t0


def parallel_ceiling(problem_path: str, nodes: int) -> dict:
    """The same task alone, then in two processes at once, then alone again (fresh processes,
    spawned, so each builds its NLPs as a worker does): times (s) and 2 x alone / pair, the
    largest speed-up 2 workers can have on this machine, with "alone" the faster of the two
    single runs. On 2026-12-21 the pair was faster than a single run in both benchmark runs
    (7.9 s alone against 6.6 s each; then 7.7 s alone, twice, against 7.1 s each): this
    machine's speed drifts (docs/performance.md), so a reading above 2x is that drift, not a
    ceiling."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")

    def alone_once() -> float:
        with ctx.Pool(1) as pool:
            return pool.apply(_ceiling_task, (problem_path, nodes))

    first = alone_once()
    t0 = time.perf_counter()
    with ctx.Pool(2) as pool:
        each = pool.starmap(_ceiling_task, [(problem_path, nodes)] * 2)
    pair = time.perf_counter() - t0
    alone = min(first, alone_once())
    return {"alone_seconds": alone, "alone_first_seconds": first, "pair_seconds": each, "pair_wall_seconds": pair,
            "ceiling_speedup": 2 * alone / max(each), "slowdown_each": max(each) / alone}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default=str(Path(__file__).resolve().parents[1] / "problems" / "dexterity.toml"))
    ap.add_argument("--model", default="sequential")
    ap.add_argument("--nodes", type=int, default=10)
    ap.add_argument("--directions", type=int, default=24)
    ap.add_argument("--r-values", type=float, nargs="+", default=[0.0229, 0.0548])
    ap.add_argument("--depth", type=float, default=0.110, help="m")
    ap.add_argument("--depths", type=float, nargs="+", default=None, help="m (several depths: more tasks)")
    ap.add_argument("--planes", nargs="+", default=["front", "side"], choices=["front", "side"])
    ap.add_argument("--free", default=ALL_FREE)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--max-cold", type=int, default=None, help="ranked cold starts per direction (default 2)")
    ap.add_argument("--cold-directions", default=None, help="directions per circle with cold starts (3, or all)")
    ap.add_argument("--no-serial", action="store_true", help="skip the serial loop (speed-ups then vs 1 worker)")
    ap.add_argument("--map", action="store_true", help="the 8 default r values of the map (overrides --r-values)")
    ap.add_argument("--r-continuation", action="store_true",
                    help="each circle started from its neighbour in r (mech_workspace.compute's r_continuation)")
    ap.add_argument("--out", default="out/bench_workspace.json")
    ap.add_argument("--no-ceiling", action="store_true", help="skip the machine's two-process ceiling")
    ap.add_argument("--rounds", type=int, default=1,
                    help="run the engines in turn this many times (serial, 1, 2 workers, serial, ...): "
                         "each engine's fastest round is its row, and each round's own speed-ups are reported")
    args = ap.parse_args()
    if args.rounds < 1:
        ap.error(f"--rounds: {args.rounds}: must be >= 1")
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)
    import hybrid_casadi as hc
    from hybrid_casadi import mech_workspace as mw
    from hybrid_casadi.runs import DaskEngine, SerialEngine

    problem = hc.load_problem(args.problem, [f"solver.nodes={args.nodes}"])
    if args.map:
        args.r_values = [float(r) for r in mw.default_r_values(problem)]
    kw = {"r_values": args.r_values, "directions": args.directions, "free": args.free,
          "depths": args.depths or [args.depth], "planes": args.planes,
          "r_continuation": args.r_continuation}
    if args.max_cold is not None:
        kw["max_cold"] = args.max_cold
    if args.cold_directions is not None:
        kw["cold_directions"] = None if args.cold_directions == "all" else int(args.cold_directions)
    ceiling = None
    if not args.no_ceiling:
        ceiling = parallel_ceiling(args.problem, args.nodes)
        print(f"machine ceiling: one task alone {ceiling['alone_seconds']:.1f} s (the faster of two runs; "
              f"the first {ceiling['alone_first_seconds']:.1f} s), two at once "
              f"{max(ceiling['pair_seconds']):.1f} s each (x{ceiling['slowdown_each']:.2f}): 2 workers reach "
              f"at most {ceiling['ceiling_speedup']:.2f}x", flush=True)
    rows, met = [], {}
    engines = ([] if args.no_serial else [("serial", None)]) + [(f"dask x{n}", n) for n in args.workers]
    runs = [(name, n, k) for k in range(args.rounds) for name, n in engines]
    load_before = os.getloadavg()
    for name, n, round_no in runs:
        t0 = time.perf_counter()
        if n is None:
            _drop_caches()
            doc = mw.compute(problem, args.model, engine=SerialEngine(), **kw)
            startup = 0.0
        else:
            with DaskEngine("local", n) as engine:
                startup = time.perf_counter() - t0
                doc = mw.compute(problem, args.model, engine=engine, **kw)
        run = doc["run"]
        tasks = [p["task"]["seconds"] or 0.0 for p in doc["points"]]
        fill_seconds = sum((p.get("fill") or {}).get("task_seconds", 0.0) for p in doc["points"])
        met[(name, round_no)] = [p["statuses"] for p in doc["points"]]
        workers = n or 1
        rows.append({"engine": name, "round": round_no, "workers": workers, "seconds": run["seconds"],
                     "cluster_start_seconds": startup,
                     "solves": run["solves"], "solves_per_second": run["solves_per_second"],
                     "nlp_builds": run["nlp_builds"], "task_seconds": tasks, "fill_task_seconds": fill_seconds,
                     "utilisation": (sum(tasks) + fill_seconds) / (workers * run["seconds"]),
                     "longest_task": max(tasks),
                     "met": sum(len(p["met"]) for p in doc["points"]), "load": os.getloadavg()})
        print(f"{name:10s} (round {round_no + 1}) {run['seconds']:7.1f} s  {run['solves_per_second']:.3f} solves/s, "
              f"met {rows[-1]['met']}/{run['solves']}, utilisation {rows[-1]['utilisation']:.2f}, "
              f"longest task {max(tasks):.1f} s (cluster start {startup:.1f} s, NLP builds per process "
              f"{run['nlp_builds']}), load {os.getloadavg()[0]:.1f}", flush=True)
    # each round's own speed-ups (against its own first engine), then each engine's fastest round
    by_round: dict = {}
    for r in rows:
        by_round.setdefault(r["round"], []).append(r)
    round_speedups = []
    for _, rs in sorted(by_round.items()):
        ref = rs[0]["seconds"] * rs[0]["workers"] if args.no_serial else rs[0]["seconds"]
        round_speedups.append({r["engine"]: ref / r["seconds"] for r in rs})
    all_rows = rows
    rows = [min((r for r in all_rows if r["engine"] == name), key=lambda r: r["seconds"]) for name, _ in engines]
    base = rows[0]["seconds"] * rows[0]["workers"] if args.no_serial else rows[0]["seconds"]
    for r in rows:
        r["speedup"] = base / r["seconds"]
        r["efficiency"] = r["speedup"] / r["workers"]
        if ceiling is not None and r["workers"] == 2:
            r["of_ceiling"] = r["speedup"] / ceiling["ceiling_speedup"]
    first = next(iter(met.values()))
    same = all(v == first for v in met.values())
    out = {"problem": args.problem, "model": args.model, "nodes": args.nodes, "directions": args.directions,
           "r_values": args.r_values, "depths": args.depths or [args.depth], "planes": args.planes,
           "free": args.free, "cpus": os.cpu_count(), "r_continuation": args.r_continuation,
           "same_statuses": same, "ceiling": ceiling, "load_before": load_before,
           "load_after": os.getloadavg(), "rows": rows, "rounds": args.rounds, "all_rows": all_rows,
           "round_speedups": round_speedups,
           "units": {"seconds": "s", "solves_per_second": "1/s", "depths": "m", "r_values": "m"}}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print("\n| engine | workers | wall s | IK solves/s | speed-up | efficiency | utilisation | longest task s |\n"
          "|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['engine']} | {r['workers']} | {r['seconds']:.1f} | {r['solves_per_second']:.3f} | "
              f"{r['speedup']:.2f} | {r['efficiency']:.2f} | {r['utilisation']:.2f} | {r['longest_task']:.1f} |")
    if len(round_speedups) > 1:
        print("\nspeed-ups within each round (the engines run in turn): "
              + "; ".join(f"round {k + 1}: " + ", ".join(f"{e} {v:.2f}x" for e, v in rs.items())
                          for k, rs in enumerate(round_speedups)))
    if ceiling is not None:
        print(f"\nmachine ceiling of 2 workers: {ceiling['ceiling_speedup']:.2f}x; "
              + "; ".join(f"{r['engine']} {r['of_ceiling']:.2f} of it" for r in rows if "of_ceiling" in r))
    print(f"\nsame met directions on every engine: {same}; {os.cpu_count()} CPUs; load average "
          f"{load_before[0]:.1f} before, {os.getloadavg()[0]:.1f} after")


if __name__ == "__main__":
    main()
