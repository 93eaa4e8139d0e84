"""A change of the IK search against the code before it: the same mechanics workspace, side by side.

A rule of the direction search (`hybrid_casadi.dexterity_search`, `hybrid_casadi.ik`) changes
which start a direction is met from, and a circle's outcome is chaotic in such changes: one
circle can gain 20 % and the next lose a met direction (docs/performance.md). So a change is
judged on a whole workspace, run with this checkout and with a baseline checkout (``--baseline
DIR``, e.g. ``git worktree add --detach /tmp/base HEAD~1``) at the same time, each a serial
`hybrid-casadi workspace` process on a core of its own (one BLAS thread each), so that both
see the same machine speed (this machine drifts by up to 1.5x within minutes). Reported per
circle task (and fill task): the seconds of each, their ratio and the directions met by each;
then the totals over the tasks both finished, and every direction met by one and not by the
other. A change is worth keeping when it meets every direction the baseline meets.

    python scripts/bench_search_change.py --baseline DIR [--map | --r-values R ...] [--depth 0.110]
        [--model sequential] [--directions 24] [--free ...] [--nodes 10] [--out out/search_change]
        [--timeout SECONDS] [--current-set KEY=VALUE ...]

Output: ``OUT/current/`` and ``OUT/baseline/`` (the two workspace runs: `workspace.json`, the
task files), ``OUT/comparison.json`` (seconds, met angles in deg, per task key) and the table
on stdout. With ``--timeout`` both runs are stopped after that many seconds and the tasks
finished by both are compared (each task file is written when its task ends).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from hybrid_casadi.mech_workspace import FREE_NAMES

ROOT = Path(__file__).resolve().parents[1]


def workspace_command(args, out: Path, side: str = "current") -> list[str]:
    """The `hybrid-casadi workspace` command line of one side (serial: no --workers); the
    current side adds the ``--current-set`` overrides."""
    cmd = [sys.executable, "-m", "hybrid_casadi", "workspace", str(args.problem), "--model", args.model,
           "--depth", str(args.depth), "--directions", str(args.directions), "--free", args.free,
           "--set", f"solver.nodes={args.nodes}", "--out", str(out), "-q"]
    if side == "current":
        for item in args.current_set or ():
            cmd += ["--set", item]
    if not args.map:
        cmd += ["--r-values", *(str(r) for r in args.r_values)]
    return cmd


def read_tasks(run: Path) -> dict[str, dict]:
    """Task key -> {"seconds", "met" (deg)} of a workspace run's finished task files."""
    out = {}
    for f in sorted((run / "tasks").glob("*.json")):
        try:
            result = json.loads(f.read_text())["result"]
        except (OSError, ValueError, KeyError):
            continue  # a file being written when the run was stopped
        met = [round(math.degrees(e["angle"]), 3) for e in result.get("directions", []) if e["status"] == "solved"]
        out[f.stem] = {"seconds": float(result.get("seconds", float("nan"))), "met": met}
    return out


def compare(current: dict, baseline: dict) -> dict:
    """Per task both finished: seconds, ratio, met counts and the directions met by one only."""
    rows, lost, gained = [], [], []
    for key in sorted(set(current) & set(baseline)):
        c, b = current[key], baseline[key]
        only_b = sorted(set(b["met"]) - set(c["met"]))
        only_c = sorted(set(c["met"]) - set(b["met"]))
        lost += [(key, a) for a in only_b]
        gained += [(key, a) for a in only_c]
        rows.append({"task": key, "baseline_seconds": b["seconds"], "current_seconds": c["seconds"],
                     "ratio": c["seconds"] / b["seconds"] if b["seconds"] > 0 else None,
                     "baseline_met": len(b["met"]), "current_met": len(c["met"]),
                     "met_only_baseline_deg": only_b, "met_only_current_deg": only_c})
    tb = sum(r["baseline_seconds"] for r in rows)
    tc = sum(r["current_seconds"] for r in rows)
    return {"tasks": rows, "baseline_seconds": tb, "current_seconds": tc,
            "ratio": tc / tb if tb > 0 else None, "lost": lost, "gained": gained,
            "only_baseline_finished": sorted(set(baseline) - set(current)),
            "only_current_finished": sorted(set(current) - set(baseline)),
            "units": {"seconds": "s", "met_only_baseline_deg": "deg", "met_only_current_deg": "deg"}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="a checkout of the code to compare against")
    ap.add_argument("--problem", default=str(ROOT / "problems" / "dexterity.toml"))
    ap.add_argument("--model", default="sequential")
    ap.add_argument("--depth", type=float, default=0.110, help="m")
    ap.add_argument("--r-values", type=float, nargs="+", default=[0.0122, 0.0229], help="m")
    ap.add_argument("--map", action="store_true", help="the map's 8 default r values (overrides --r-values)")
    ap.add_argument("--directions", type=int, default=24)
    ap.add_argument("--free", default=",".join(FREE_NAMES))
    ap.add_argument("--nodes", type=int, default=10)
    ap.add_argument("--out", default="out/search_change")
    ap.add_argument("--timeout", type=float, default=None, help="s: stop both runs then, compare what both finished")
    ap.add_argument("--current-set", action="append", metavar="KEY=VALUE",
                    help="a problem override of the current side only (repeatable), e.g. ik.tube_fit=true with "
                         "a baseline checkout of the same code: the switch judged alone")
    args = ap.parse_args()
    baseline = Path(args.baseline).resolve()
    if not (baseline / "hybrid_casadi" / "__init__.py").is_file():
        ap.error(f"--baseline: {baseline} is not a checkout of this package (no hybrid_casadi/__init__.py)")
    if baseline == ROOT:
        ap.error("--baseline: that is this checkout; make one of the older code (git worktree add)")
    out = Path(args.out)
    procs = {}
    t0 = time.perf_counter()
    for side, code in (("current", ROOT), ("baseline", baseline)):
        run = out / side
        env = dict(os.environ, PYTHONPATH=str(code), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                   MKL_NUM_THREADS="1")
        run.mkdir(parents=True, exist_ok=True)
        log = open(out / f"{side}.log", "w")
        procs[side] = (subprocess.Popen(workspace_command(args, run, side), cwd=code, env=env, stdout=log,
                                        stderr=subprocess.STDOUT), log)
    status = {}
    for side, (proc, log) in procs.items():
        try:
            left = None if args.timeout is None else max(1.0, args.timeout - (time.perf_counter() - t0))
            status[side] = proc.wait(timeout=left)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            status[side] = "stopped"
        log.close()
    wall = time.perf_counter() - t0
    doc = compare(read_tasks(out / "current"), read_tasks(out / "baseline"))
    doc.update({"wall_seconds": wall, "exit": status, "baseline_checkout": str(baseline),
                "command": workspace_command(args, Path("OUT")),
                "baseline_command": workspace_command(args, Path("OUT"), "baseline")})
    (out / "comparison.json").write_text(json.dumps(doc, indent=1))
    print(f"{'task':42s} {'baseline s':>10s} {'current s':>10s} {'ratio':>6s}  met (baseline / current)")
    for r in doc["tasks"]:
        diff = ""
        if r["met_only_baseline_deg"] or r["met_only_current_deg"]:
            diff = f"  lost {r['met_only_baseline_deg']} gained {r['met_only_current_deg']} deg"
        ratio = f"{r['ratio']:6.2f}" if r["ratio"] is not None else "     -"
        print(f"{r['task']:42s} {r['baseline_seconds']:10.1f} {r['current_seconds']:10.1f} {ratio}  "
              f"{r['baseline_met']:2d} / {r['current_met']:2d}{diff}")
    ratio = f"{doc['ratio']:.3f}" if doc["ratio"] is not None else "-"
    print(f"tasks finished by both: {len(doc['tasks'])}; task time baseline {doc['baseline_seconds']:.1f} s, "
          f"current {doc['current_seconds']:.1f} s (ratio {ratio}); directions lost {len(doc['lost'])}, "
          f"gained {len(doc['gained'])}; wall {wall:.0f} s; exit {status}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
