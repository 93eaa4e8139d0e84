"""Warm-start timing of the hybrid forward statics (sequential and coupled, one NLP each)
against a fixed-point alternative (hybrid_casadi/reference/coupled.py: shooting tube + chain minimum,
iterated), on the paper robot at the default node count (problems/paper.toml).

    /tmp/venv/bin/python scripts/bench_hybrid.py [--repeats 12] [--fp-repeats 3]

For each model: one cold solve, then `repeats` warm solves (`solve_forward(warm=True)`)
at small tension perturbations around 3.924 N; reports the median wall time of
`solve_forward` (tube-alone warm solve + hybrid NLP + stability check), of IPOPT itself
(`rep.seconds`), the iterations, and IPOPT's own breakdown (`warm_solver.stats()` t_wall_*).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from hybrid_casadi import load_problem  # noqa: E402
from hybrid_casadi.nlp import HybridStructure  # noqa: E402
from hybrid_casadi.statics import get_model, solve_forward  # noqa: E402

PAPER = str(ROOT / "problems" / "paper.toml")


def prob(tension, extra=()):
    return load_problem(PAPER, [f"tube.tendons.0.tension={tension}", *extra])


def bench_model(model, repeats, extra=()):
    t0 = time.perf_counter()
    fm, rep, p, nodes_s = solve_forward(prob(3.924, extra), model)
    cold = time.perf_counter() - t0
    rows = []
    keys_acc: dict[str, list[float]] = {}
    for i in range(repeats):
        tension = 3.924 + 0.02 * (i + 1) * (-1) ** i
        t0 = time.perf_counter()
        fm, rep, p, nodes_s = solve_forward(prob(tension, extra), model, warm=True)
        wall = time.perf_counter() - t0
        tube_fm = get_model(HybridStructure(fm.structure.tube, "tube"), *fm.key[1:])
        stats = fm.nlp.warm_solver.stats()
        for k, v in stats.items():
            if k.startswith("t_wall_"):
                keys_acc.setdefault(k, []).append(float(v))
        rows.append((wall, rep.seconds, rep.iterations, tube_fm.last.seconds, rep.success))
    med = {k: statistics.median(v) for k, v in keys_acc.items()}
    return cold, rows, med, fm


def bench_fixed_point(repeats):
    from hybrid_casadi.reference.coupled import fixed_point  # the independent coupled reference

    times, its = [], []
    for i in range(repeats):
        tension = 3.924 + 0.02 * (i + 1) * (-1) ** i
        t0 = time.perf_counter()
        fp = fixed_point(prob(tension), tol=1e-9)
        times.append(time.perf_counter() - t0)
        its.append(fp["iterations"])
    return times, its


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=12)
    ap.add_argument("--fp-repeats", type=int, default=3)
    args = ap.parse_args(argv)
    med_wall = {}
    for model in ("sequential", "coupled"):
        cold, rows, med, fm = bench_model(model, args.repeats)
        wall = [r[0] for r in rows]
        ipopt = [r[1] for r in rows]
        its = [r[2] for r in rows]
        tube = [r[3] for r in rows]
        med_wall[model] = statistics.median(wall)
        print(f"\n{model} (paper, {fm.structure.tube.intervals} nodes, {fm.nlp.nx} variables, {fm.nlp.ng} constraints;"
              f" build {fm.build_seconds:.1f} s): cold solve {cold:.2f} s")
        print(f"  warm, median of {len(rows)}: solve_forward {statistics.median(wall) * 1e3:.1f} ms"
              f" (min {min(wall) * 1e3:.1f}), IPOPT {statistics.median(ipopt) * 1e3:.1f} ms,"
              f" iterations median {statistics.median(its):.0f} (range {min(its)}-{max(its)}),"
              f" tube-alone warm solve {statistics.median(tube) * 1e3:.1f} ms,"
              f" all solved: {all(r[4] for r in rows)}")
        other = statistics.median(wall) - statistics.median(ipopt) - statistics.median(tube)
        print(f"  rest of solve_forward (parameters, stability check, packing): {other * 1e3:.1f} ms")
        print("  IPOPT breakdown (median, ms): " + ", ".join(
            f"{k[7:]} {v * 1e3:.1f}" for k, v in sorted(med.items(), key=lambda kv: -kv[1])))
        callbacks = sum(v for k, v in med.items() if k.startswith("t_wall_nlp_"))
        print(f"  IPOPT itself (KKT factorisations with MUMPS, line search, bookkeeping):"
              f" {(statistics.median(ipopt) - callbacks) * 1e3:.1f} ms of"
              f" {statistics.median(ipopt) * 1e3:.1f} ms")
    times, its = bench_fixed_point(args.fp_repeats)
    fp_med = statistics.median(times)
    print(f"\nfixed point (shooting tube + chain minimum, hybrid_casadi/reference/coupled.py), median of"
          f" {len(times)}: {fp_med:.2f} s, iterations {its}")
    print(f"ratios: fixed point / coupled NLP warm = {fp_med / med_wall['coupled']:.0f}x;"
          f" coupled / sequential warm = {med_wall['coupled'] / med_wall['sequential']:.2f}x")
    return 0


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    sys.exit(main())
