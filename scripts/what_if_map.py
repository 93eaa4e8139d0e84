"""What it would take to meet the directions a mechanics workspace map, or a dexterity run, left unmet.

Reads a finished ``hybrid-casadi workspace --model ...`` run directory and takes the circles
asked for (``--r`` in m, ``--plane``), or a ``hybrid-casadi dexterity`` output (its directory
or its ``dexterity.json``; the circle of ``--plane`` around its target, ``--r`` not used),
and for every unmet direction of them solves the same
direction again under each change of `hybrid_casadi.what_if.default_relaxations` (a stronger
magnet, the magnet allowed closer, more balls, more tension), one at a time, from the IK's
own starts and then from the map's closest pose (`hybrid_casadi.what_if.what_it_would_take`;
met = the forward re-solve of the found inputs is stable within 0.1 mm and 0.5 deg, with the
magnet's clearance, on the changed problem). Each direction's report is written to
``--out`` (JSON, SI units) as soon as it is done, so an interrupted run keeps what it found.

    python scripts/what_if_map.py RUN_DIR --problem problems/dexterity.toml --set solver.nodes=10 \
        --r 0.0229 0.0335 --plane side [--angles DEG ...] [--max-starts 1] [--out out/what_if_map.json]
    python scripts/what_if_map.py out/dex_coupled_side --problem problems/dexterity.toml \
        --set solver.nodes=10 --plane side --out out/what_if_coupled_side.json

The problem and ``--set`` overrides must be the run's (the run's manifest, or the dexterity
output, records the model, the free inputs and the directions; a dexterity output's problem
is compared with the one given, and a difference is refused).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections import Counter
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="workspace run directory (manifest.json, tasks/), or a dexterity output "
                                "(its directory or dexterity.json)")
    ap.add_argument("--problem", required=True)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--r", type=float, nargs="+", default=None,
                    help="m (the nearest circles of the map; a workspace run only)")
    ap.add_argument("--plane", choices=["front", "side"], default="side")
    ap.add_argument("--max-starts", type=int, default=1, help="cold starts of the IK per change (default 1)")
    ap.add_argument("--angles", type=float, nargs="+", default=None,
                    help="deg: only these unmet directions (default: every unmet one)")
    ap.add_argument("--out", default="out/what_if_map.json")
    args = ap.parse_args()
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import numpy as np

    import hybrid_casadi as hc
    from hybrid_casadi import mech_workspace as mw
    from hybrid_casadi import what_if as wi

    run = Path(args.run)
    problem = hc.load_problem(args.problem, args.overrides)
    circles = list(_dexterity_circle(run, args.plane, problem) if _is_dexterity(run)
                   else _map_circles(run, args.plane, args.r, problem, mw))
    model, free = circles[0][4], circles[0][5]
    report = {"run": str(run), "model": model, "free": free, "plane": args.plane, "max_starts": args.max_starts,
              "circles": [], "units": {"r": "m", "angle": "rad", "position_error": "m", "direction_error": "rad",
                                       "magnet_clearance": "m", "seconds": "s", "target": "m"}}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for r, key, target, entries, _, _ in circles:
        circle = {"r": r, "key": key, "target": target, "met": sum(e["status"] == "solved" for e in entries),
                  "directions": [], "met_with": Counter()}
        report["circles"].append(circle)
        for e in entries:
            if e["status"] == "solved" or (args.angles is not None and not any(
                    abs(math.degrees(e["angle"]) - a) < 1e-6 for a in args.angles)):
                continue
            t0 = time.perf_counter()  # one direction at a time, so each is written as it ends
            circle["met_with"].update(wi.attach(problem, target, [e], model, free, max_starts=args.max_starts))
            tried = e["what_it_would_take"]
            circle["directions"].append({"angle": e["angle"], "reason": e["reason"], "closest": {
                "position_error": e["position_error"], "direction_error": e["direction_error"],
                "stable": e["stable"]}, "what_it_would_take": tried, "seconds": time.perf_counter() - t0})
            met = [t["change"] for t in tried if t["met"]]
            print(f"r {1e3 * r:.1f} mm {args.plane} {math.degrees(e['angle']):5.1f} deg: "
                  f"{', '.join(met) if met else 'no single change'} ({time.perf_counter() - t0:.0f} s)", flush=True)
            out.write_text(json.dumps(report, indent=1, default=lambda o: np.asarray(o).tolist()) + "\n")
        counts = dict(circle["met_with"])
        line = wi.summary_line(counts, len(circle["directions"])) if circle["directions"] else (
            f"no unmet direction selected ({circle['met']} of {len(entries)} met)")
        print(f"r {1e3 * r:.1f} mm {args.plane}: {line}", flush=True)
        out.write_text(json.dumps(report, indent=1, default=lambda o: np.asarray(o).tolist()) + "\n")


def _is_dexterity(run: Path) -> bool:
    return run.suffix == ".json" or (run / "dexterity.json").is_file()


def _dexterity_circle(run: Path, plane: str, problem):
    """The one circle of a dexterity output: (r, key, target, entries, model, free)."""
    from hybrid_casadi.document import to_document

    path = run if run.suffix == ".json" else run / "dexterity.json"
    data = json.loads(path.read_text())
    if json.loads(json.dumps(to_document(problem))) != data["problem"]:
        raise SystemExit(f"error: {path} was solved on another problem than --problem with --set gives")
    entries = [e for e in data["directions"] if e["plane"] == plane]
    if not entries:
        raise SystemExit(f"error: {path} has no {plane}-plane directions")
    target = [float(x) for x in data["target"]]
    yield math.hypot(target[0], target[1]), f"dexterity_{plane}", target, entries, data["model"], data["free"]


def _map_circles(run: Path, plane: str, r_values, problem, mw):
    """The circles of a workspace run nearest to ``r_values``: (r, key, target, entries, model, free)."""
    if not r_values:
        raise SystemExit("error: --r is needed for a workspace run")
    manifest = json.loads((run / "manifest.json").read_text())
    depth = manifest["depths"][0]
    for r_want in r_values:
        r = min(manifest["r"], key=lambda x: abs(x - r_want))
        key = mw._task_key(depth, r, plane)
        entries = json.loads((run / "tasks" / f"{key}.json").read_text())["result"]["directions"]
        yield r, key, mw.target_point(problem, r, depth).tolist(), entries, manifest["model"], manifest["free"]


if __name__ == "__main__":
    main()
