"""Every call of the speed issue's table, timed in one process, with ratios to baselines run
at the same moment (the machine is shared: absolute times are noisy, ratios less so).

Rows (paper robot, problems/paper.toml, 20 intervals): warm full forward call (tube alone,
sequential, coupled), the stability test alone (the decision; and with the reported
eigenvalue), warm IK along a path, a 20-tension sweep per case (tube alone, sequential,
coupled; warm continuation through `forward_result(warm=True)`), and with ``--processes`` the
24-case sequential batch and a cold CLI forward process (subprocesses, wall clock).
Baselines: the scipy shooting reference (hybrid_casadi/reference/shooting.py) on the same tube
in this process, John Till's C++ figures quoted in the issue (12-15 ms cold, 6 ms warm), and
a bare ``python -c "import casadi, numpy"``.

    python scripts/bench_calls.py [--repeats 15] [--processes] [--json out.json]

Works on any checkout (it only uses the public entry points of hybrid_casadi.statics/ik).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded BLAS (before numpy): steadier timings

import numpy as np  # noqa: E402

from hybrid_casadi.problem import load_problem  # noqa: E402
from hybrid_casadi.reference.shooting import shoot  # noqa: E402
from hybrid_casadi.statics import forward_result, solve_forward  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "problems" / "paper.toml")
TILL_WARM, TILL_COLD = 6e-3, 13.5e-3  # s, the C++ figures (warm 6 ms, cold 12-15 ms)
TUBE = ["chain.total_balls=0"]


def prob(tension: float, extra=()):
    return load_problem(PAPER, [f"tube.tendons.0.tension={tension!r}", *extra])


def median_time(fn, repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def warm_forward(model: str, extra, repeats: int) -> float:
    forward_result(prob(3.924, extra), model)
    k = [0]

    def call():
        k[0] += 1
        forward_result(prob(3.924 + 0.02 * k[0] * (-1) ** k[0], extra), model, warm=True)

    return median_time(call, repeats)


def stability_alone(model: str, extra, repeats: int) -> tuple[float, float]:
    """(the decision, the decision and the reported eigenvalue), on a solved equilibrium."""
    fm, rep, p, _ = solve_forward(prob(3.924, extra), model, refine=False)

    def decision():
        r = fm.judge(rep, p)
        return r.stable

    def both():
        return fm.stability(rep.x, p, rep.lam_g)

    return median_time(decision, repeats), median_time(both, repeats)


def sweep(model: str, extra, cases: int = 20) -> float:
    """Per case: a warm continuation over `cases` tensions (0 -> 13.734 N), after one cold solve."""
    forward_result(prob(0.0, extra), model)
    t0 = time.perf_counter()
    for t in np.linspace(0.0, 13.734, cases):
        forward_result(prob(float(t), extra), model, warm=True)
    return (time.perf_counter() - t0) / cases


def ik_path(model: str, count: int = 12) -> float:
    """Warm IK solves per second along a path of nearby goals (scripts/bench_ik.py's path)."""
    from hybrid_casadi.ik import ik_result, with_inputs

    base = prob(3.0)
    goals = []
    for s in np.linspace(0.0, 1.0, count):
        a = math.radians(60.0) * s
        f = forward_result(with_inputs(base, [3.0 + 6.0 * s], 0.8 * s, (0.0, math.cos(a), math.sin(a))), model)
        if f["status"] == "solved" and f["stable"]:
            goals.append((np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
    ik_result(base, *goals[0], model=model)
    t0 = time.perf_counter()
    for g, v in goals[1:]:
        ik_result(base, g, v, model=model, warm=True)
    return (len(goals) - 1) / (time.perf_counter() - t0)


def shooting_reference(repeats: int) -> float:
    p = prob(3.924, TUBE)
    return median_time(lambda: shoot(p), repeats)


def subprocess_wall(cmd: list[str], repeats: int) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=False, capture_output=True, cwd=ROOT)
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--processes", action="store_true", help="also the subprocess rows (slow)")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--nodes", type=int, nargs="*", default=[80, 320],
                    help="interval counts of the stability scaling rows")
    args = ap.parse_args(argv)
    r = args.repeats
    rows: dict[str, float] = {}
    rows["shooting_reference_s"] = shooting_reference(max(3, r // 3))
    rows["forward_warm_tube_s"] = warm_forward("tube", TUBE, r)
    rows["forward_warm_sequential_s"] = warm_forward("sequential", (), r)
    rows["forward_warm_coupled_s"] = warm_forward("coupled", (), r)
    for model, extra in (("tube", TUBE), ("coupled", ())):
        d, b = stability_alone(model, extra, r)
        rows[f"stability_decision_{model}_s"] = d
        rows[f"stability_with_eigenvalue_{model}_s"] = b
    for nodes in args.nodes:
        d, b = stability_alone("tube", [*TUBE, f"solver.nodes={nodes}"], max(3, r // 3) if nodes < 320 else 2)
        rows[f"stability_decision_tube_{nodes}_s"] = d
        rows[f"stability_with_eigenvalue_tube_{nodes}_s"] = b
    rows["sweep_tube_per_case_s"] = sweep("tube", TUBE)
    rows["sweep_sequential_per_case_s"] = sweep("sequential", ())
    rows["sweep_coupled_per_case_s"] = sweep("coupled", ())
    rows["ik_warm_sequential_per_s"] = ik_path("sequential")
    rows["ik_warm_coupled_per_s"] = ik_path("coupled")
    rows["shooting_reference_again_s"] = shooting_reference(max(3, r // 3))  # drift check
    if args.processes:
        py = sys.executable
        rows["bare_import_s"] = subprocess_wall([py, "-c", "import casadi, numpy"], 5)
        rows["cli_forward_cold_s"] = subprocess_wall([py, "-m", "hybrid_casadi", "forward", PAPER], 5)
        with tempfile.TemporaryDirectory() as tmp:
            rows["batch24_sequential_s"] = subprocess_wall(
                [py, "-m", "hybrid_casadi", "batch", str(ROOT / "problems" / "experiments_24.toml"),
                 "--model", "sequential", "--out", tmp, "--force"], 1)
    ref = 0.5 * (rows["shooting_reference_s"] + rows["shooting_reference_again_s"])
    print(f"{'row':42s} {'value':>10s} {'/shooting':>10s} {'/Till warm':>10s}")
    for k, v in rows.items():
        if k.endswith("_per_s"):
            print(f"{k:42s} {v:10.1f} /s")
        else:
            print(f"{k:42s} {1e3 * v:8.2f}ms {v / ref:10.3f} {v / TILL_WARM:10.3f}")
    if args.processes:
        print(f"cold CLI / bare import: {rows['cli_forward_cold_s'] / rows['bare_import_s']:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
