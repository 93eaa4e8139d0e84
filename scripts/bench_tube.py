"""Benchmark of the tube NLP (problems/paper.toml, tube alone, one tendon at 3.924 N).

For 20, 40 and 80 nodes: NLP build time on a fresh structure, a cold solve (constant-
strain start), warm re-solves after +-1 % tension changes (median of many), the same
tube by the independent shooting reference (hybrid_casadi/reference/shooting.py) and the tip
difference, and where the warm IPOPT time goes (CasADi function evaluations versus the
rest: linear algebra and IPOPT's own work).

    python scripts/bench_tube.py [--repeats 20] [--nodes 20 40 80]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded BLAS (before numpy): steadier timings

import numpy as np  # noqa: E402

from hybrid_casadi import load_problem  # noqa: E402
from hybrid_casadi.reference.shooting import shoot  # noqa: E402
from hybrid_casadi.statics import solve_forward  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "problems" / "paper.toml")
TAU = 3.924
EVAL_KEYS = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l", "nlp_grad")


def problem(nodes: int, tension: float = TAU):
    return load_problem(PAPER, ["chain.total_balls=0", f"tube.tendons.0.tension={tension!r}",
                                f"solver.nodes={nodes}"])


def tip_of(fm, rep, p):
    return fm.evaluate(rep.x, p)["node_p"][:, -1]


def timing_keys(stats: dict) -> dict:
    return {k: float(v) for k, v in stats.items() if "t_wall" in k}


def bench(nodes: int, repeats: int) -> dict:
    row: dict = {"nodes": nodes}
    prob = problem(nodes)
    t0 = time.perf_counter()
    fm, rep, p, _ = solve_forward(prob, "tube")  # fresh structure: build + cold solve
    row["first_wall"] = time.perf_counter() - t0
    row["build"] = fm.build_seconds
    # cold solves on the built model (constant-strain initial guess), median of 5
    cold_wall, cold_ipopt = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        fm, rep, p, _ = solve_forward(prob, "tube")
        cold_wall.append(time.perf_counter() - t0)
        cold_ipopt.append(rep.seconds)
    row["cold_wall"] = statistics.median(cold_wall)
    row["cold_ipopt"] = statistics.median(cold_ipopt)
    row["cold_iter"] = rep.iterations
    tip_nlp = tip_of(fm, rep, p)
    # warm re-solves, alternating +-1 %
    ipopt, wall, iters, acc = [], [], [], {}
    for k in range(repeats):
        tension = TAU * (1.01 if k % 2 == 0 else 0.99)
        pk = problem(nodes, tension)
        t0 = time.perf_counter()
        fm, rep, p, _ = solve_forward(pk, "tube", warm=True)
        wall.append(time.perf_counter() - t0)
        assert rep.success, rep.status
        ipopt.append(rep.seconds)
        iters.append(rep.iterations)
        stats = timing_keys(fm.nlp.warm_solver.stats())
        # CasADi 3.8 has no t_wall_total: the solver call's wall time (rep.seconds) is the total
        stats.setdefault("t_wall_total", rep.seconds)
        for key, v in stats.items():
            acc[key] = acc.get(key, 0.0) + v
    row["warm_ipopt"] = statistics.median(ipopt)
    row["warm_wall"] = statistics.median(wall)
    row["warm_iter"] = statistics.median(iters)
    row["timing"] = {k: v / repeats for k, v in acc.items()}
    # shooting reference, cold (straight-rod guess) and warm (previous base moment)
    t0 = time.perf_counter()
    ref = shoot(prob)
    row["shoot_cold"] = time.perf_counter() - t0
    row["tip_diff"] = float(np.linalg.norm(ref["tip"] - tip_nlp))
    shots = []
    for k in range(min(repeats, 6)):
        tension = TAU * (1.01 if k % 2 == 0 else 0.99)
        t0 = time.perf_counter()
        guess = np.concatenate([ref["base_force"], ref["base_moment"]])
        shoot(problem(nodes, tension), guess=guess)
        shots.append(time.perf_counter() - t0)
    row["shoot_warm"] = statistics.median(shots)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--nodes", type=int, nargs="+", default=[20, 40, 80])
    args = ap.parse_args(argv)
    rows = [bench(n, max(args.repeats, 1)) for n in args.nodes]

    print("\nTube alone, paper.toml, tension 3.924 N (+-1 % for warm re-solves); times in ms")
    head = (f"{'nodes':>5} {'build':>7} {'cold ipopt':>10} {'it':>3} {'cold wall':>9} "
            f"{'warm ipopt':>10} {'it':>3} {'warm wall':>9} {'shoot cold':>10} {'shoot warm':>10} "
            f"{'shoot/warm':>10} {'|tip diff| m':>12}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['nodes']:>5} {1e3 * r['build']:7.0f} {1e3 * r['cold_ipopt']:10.1f} "
              f"{r['cold_iter']:3d} {1e3 * r['cold_wall']:9.1f} {1e3 * r['warm_ipopt']:10.2f} "
              f"{r['warm_iter']:3.0f} {1e3 * r['warm_wall']:9.2f} {1e3 * r['shoot_cold']:10.0f} "
              f"{1e3 * r['shoot_warm']:10.0f} {r['shoot_warm'] / r['warm_wall']:10.0f}x "
              f"{r['tip_diff']:12.1e}")
    print("(shoot/warm: warm shooting wall time / warm NLP wall time)")

    print("\nWarm IPOPT time breakdown (mean per solve, ms), from warm_solver.stats():")
    keys = sorted(rows[0]["timing"])
    print("  t_wall keys:", ", ".join(keys), "(t_wall_total = rep.seconds when CasADi lacks it)")
    head = (f"{'nodes':>5} {'total':>8} {'f+g+grad+jac+hess':>18} {'hess_l':>7} {'jac_g':>7} "
            f"{'rest (linsol+ipopt)':>20} {'eval share':>10}")
    print(head)
    print("-" * len(head))
    for r in rows:
        t = r["timing"]
        total = t.get("t_wall_total", float("nan"))
        evals = sum(v for k, v in t.items() if k.replace("t_wall_", "") in EVAL_KEYS)
        hess, jac = t.get("t_wall_nlp_hess_l", 0.0), t.get("t_wall_nlp_jac_g", 0.0)
        print(f"{r['nodes']:>5} {1e3 * total:8.2f} {1e3 * evals:18.2f} {1e3 * hess:7.2f} "
              f"{1e3 * jac:7.2f} {1e3 * (total - evals):20.2f} {evals / total:10.0%}")


if __name__ == "__main__":
    main()
