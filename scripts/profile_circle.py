"""Where one direction circle's time goes: every IPOPT solve, by caller, kind and outcome.

Solves one circle of the dexterity search (`hybrid_casadi.dexterity_search.solve_circle`, the
mechanics workspace's task) in this process and times every `CompiledNLP.solve` inside it,
recording the function of the IK that made it (a continuation path, the cold objective
continuation, a round trip, ...), its kind (cold; warm with the lean or the exact Hessian;
warm uncapped), its IPOPT iterations and whether it converged. For the warm steps it also
records the start's largest field-row multiplier, which tells a start at a met goal (small)
from one at a closest pose (large; `ik.LEAN_START_MULTIPLIER`). This is how the cost of the
map's unmet directions was found (docs/performance.md, 'Unmet directions').

    python scripts/profile_circle.py [--problem problems/dexterity.toml] --target X Y Z
        [--plane front|side] [--directions 24] [--model sequential] [--free ...]
        [--set KEY=VALUE ...] [--out FILE.json]

Prints the circle's wall time and directions met, then one row per (caller, kind, outcome):
solves, iterations, seconds, ms an iteration; then the lean warm steps by the decade of their
start's multiplier. ``--out`` writes every solve's record (JSON; seconds, iterations). The
first solve of each kind of an NLP structure includes building its IPOPT solver.
The default problem settings are the map's: 10 intervals (``--set solver.nodes=10``).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from hybrid_casadi import dexterity_search as ds
from hybrid_casadi import solve as solvemod
from hybrid_casadi.ik import FREE_NAMES
from hybrid_casadi.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
CALLERS = ("_direction_path", "_continuation", "_round_trip", "_tube_alone_state", "solve_ik", "judge")
"""The functions a solve is attributed to: the innermost of these on its call stack."""
ALL_FREE = ",".join(FREE_NAMES)


def instrument(records: list[dict]):
    """Wrap `CompiledNLP.solve` so that each call appends its record to ``records``; returns
    the original method (to restore)."""
    original = solvemod.CompiledNLP.solve

    def timed(self, x0, p, lbx=None, ubx=None, lam_g0=None, lam_x0=None, capped=True, fast=True,
              max_iter=None, lean=True):
        t0 = time.perf_counter()
        rep = original(self, x0, p, lbx, ubx, lam_g0, lam_x0, capped, fast, max_iter, lean)
        names = [frame.name for frame in traceback.extract_stack()[:-1]]
        caller = next((n for n in reversed(names) if n in CALLERS), names[-1])
        if lam_g0 is None:
            kind = "cold" if max_iter is None else f"cold (cap {max_iter})"
        elif not capped:
            kind = "warm, uncapped"
        else:
            kind = "warm, lean" if lean and self.lean_rows is not None else "warm, exact"
        multiplier = None
        if lam_g0 is not None and self.lean_rows is not None and len(self.lean_rows):
            multiplier = float(np.max(np.abs(np.asarray(lam_g0)[self.lean_rows])))
        records.append({"caller": caller, "kind": kind, "converged": bool(rep.success), "status": rep.status,
                        "iterations": int(rep.iterations), "seconds": time.perf_counter() - t0,
                        "start_multiplier": multiplier})
        return rep

    solvemod.CompiledNLP.solve = timed
    return original


def table(records: list[dict]) -> list[str]:
    """The summary rows: by (caller, kind, outcome), then the lean steps by multiplier decade."""
    groups = collections.defaultdict(lambda: [0, 0, 0.0])
    for r in records:
        g = groups[(r["caller"], r["kind"], "converged" if r["converged"] else "failed")]
        g[0] += 1
        g[1] += max(r["iterations"], 0)
        g[2] += r["seconds"]
    lines = [f"{'caller':<18} {'kind':<16} {'outcome':<10} {'solves':>6} {'iterations':>10} {'s':>8} {'ms/it':>7}"]
    for (caller, kind, outcome), (n, its, sec) in sorted(groups.items(), key=lambda kv: -kv[1][2]):
        lines.append(f"{caller:<18} {kind:<16} {outcome:<10} {n:>6} {its:>10} {sec:>8.1f} "
                     f"{1e3 * sec / max(its, 1):>7.1f}")
    decades = collections.defaultdict(lambda: [0, 0, 0.0])
    for r in records:
        if r["kind"] == "warm, lean" and r["start_multiplier"] is not None:
            m = r["start_multiplier"]
            d = decades[math.floor(math.log10(m)) if m > 0 else -99]
            d[0] += 1
            d[1] += r["converged"]
            d[2] += r["seconds"]
    if decades:
        lines.append("lean warm steps by their start's largest field-row multiplier:")
        for k in sorted(decades):
            n, ok, sec = decades[k]
            lines.append(f"  1e{k:+d}: {n} steps, {ok} converged, {sec:.1f} s")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default=str(ROOT / "problems" / "dexterity.toml"))
    ap.add_argument("--target", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"), help="m")
    ap.add_argument("--plane", choices=ds.PLANES, default="front")
    ap.add_argument("--directions", type=int, default=24)
    ap.add_argument("--model", choices=("sequential", "coupled"), default="sequential")
    ap.add_argument("--free", default=ALL_FREE)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    sets = ["solver.nodes=10", *args.set]
    problem = load_problem(args.problem, sets)
    records: list[dict] = []
    original = instrument(records)
    try:
        t0 = time.perf_counter()
        entries = ds.solve_circle(problem, args.target, args.plane, args.directions, args.model, args.free)
        wall = time.perf_counter() - t0
    finally:
        solvemod.CompiledNLP.solve = original
    met = sum(e["status"] == "solved" for e in entries)
    print(f"circle {args.plane} at {[round(1e3 * c, 2) for c in args.target]} mm: {met}/{len(entries)} met in "
          f"{wall:.1f} s; {len(records)} IPOPT solves, {sum(r['seconds'] for r in records):.1f} s in them")
    print("\n".join(table(records)))
    if args.out:
        args.out.write_text(json.dumps({"wall_seconds": wall, "met": met, "solves": records}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
