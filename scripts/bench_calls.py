"""Every call of the speed issue's table, timed in one process, with ratios to baselines run
at the same moment (the machine is shared: absolute times are noisy, ratios less so).

Rows (paper robot, problems/paper.toml, 20 intervals): warm full forward call (tube alone,
sequential, coupled; `forward_result(warm=True)` on prepared problems), the stability test
alone (the decision `judge`, and with the reported eigenvalue), its scaling to 80 and 300
intervals, a 20-tension sweep per case (warm continuation), warm IK along a path, and with
``--processes`` a cold CLI forward process and the 24-case sequential batch (subprocesses).

Baselines: the scipy shooting reference (hybrid_casadi/reference/shooting.py) on the same tube
in this process; John Till's C++ figures quoted in the issue (12-15 ms cold, 6 ms warm); a bare
``python -c "import casadi, numpy"``; and with ``--compare DIR`` another checkout of this
repository (DIR holds its ``hybrid_casadi`` package), imported in this same process under
another name and timed row by row alternately with this one (``A/B`` = this / that).

    python scripts/bench_calls.py [--repeats 11] [--processes] [--compare DIR] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded BLAS (before numpy): steadier timings

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "problems" / "paper.toml")
TILL_WARM, TILL_COLD = 6e-3, 13.5e-3  # s, the C++ figures (warm 6 ms, cold 12-15 ms)
TUBE = ["chain.total_balls=0"]


def package(name: str) -> SimpleNamespace:
    """The entry points of one copy of the package (this one: ``hybrid_casadi``)."""
    statics = importlib.import_module(f"{name}.statics")
    problem = importlib.import_module(f"{name}.problem")
    ik = importlib.import_module(f"{name}.ik")
    shooting = importlib.import_module(f"{name}.reference.shooting")
    return SimpleNamespace(name=name, statics=statics, load=problem.load_problem, ik=ik, shoot=shooting.shoot)


def baseline_package(directory: str) -> SimpleNamespace:
    """Another checkout's package, copied under the name ``hybrid_casadi_baseline``."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_calls_"))
    shutil.copytree(Path(directory) / "hybrid_casadi", tmp / "hybrid_casadi_baseline")
    sys.path.insert(0, str(tmp))
    return package("hybrid_casadi_baseline")


def prob(pkg, tension: float, extra=()):
    return pkg.load(PAPER, [f"tube.tendons.0.tension={tension!r}", *extra])


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


# ---------------------------------------------------------------------- rows: each returns a
# function of a package that performs one measurement and returns seconds (or a rate)
def row_forward_warm(model: str, extra):
    def run(pkg):
        fr = pkg.statics.forward_result
        problems = [prob(pkg, 3.924 + 0.02 * k * (-1) ** k, extra) for k in range(6)]
        fr(problems[0], model)
        return statistics.median(timed(lambda q=q: fr(q, model, warm=True)) for q in problems[1:])
    return run


def row_stability(model: str, extra, eigenvalue: bool):
    cache: dict = {}

    def run(pkg):
        if pkg.name not in cache:
            cache[pkg.name] = pkg.statics.solve_forward(prob(pkg, 3.924, extra), model, refine=False)
        fm, rep, p, _ = cache[pkg.name]
        if eigenvalue:
            return timed(lambda: fm.stability(rep.x, p, rep.lam_g))
        return timed(lambda: fm.judge(rep, p))
    return run


def row_sweep(model: str, extra, cases: int = 20):
    def run(pkg):
        fr = pkg.statics.forward_result
        problems = [prob(pkg, float(t), extra) for t in np.linspace(0.0, 13.734, cases)]
        fr(problems[0], model)
        return sum(timed(lambda q=q: fr(q, model, warm=True)) for q in problems) / cases
    return run


def row_ik(model: str, count: int = 10):
    cache: dict = {}

    def run(pkg):
        ik = pkg.ik
        base = prob(pkg, 3.0)
        if pkg.name not in cache:
            goals = []
            for s in np.linspace(0.0, 1.0, count):
                a = math.radians(60.0) * s
                q = ik.with_inputs(base, [3.0 + 6.0 * s], 0.8 * s, (0.0, math.cos(a), math.sin(a)))
                f = pkg.statics.forward_result(q, model)
                if f["status"] == "solved" and f["stable"]:
                    goals.append((np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
            cache[pkg.name] = goals
        goals = cache[pkg.name]
        ik.ik_result(base, *goals[0], model=model)
        total = sum(timed(lambda g=g, v=v: ik.ik_result(base, g, v, model=model, warm=True)) for g, v in goals[1:])
        return (len(goals) - 1) / total
    return run


def row_shooting(pkg):
    q = prob(pkg, 3.924, TUBE)
    return timed(lambda: pkg.shoot(q))


def subprocess_wall(cmd: list[str], pythonpath: str) -> float:
    env = dict(os.environ, PYTHONPATH=pythonpath)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=False, capture_output=True, cwd=pythonpath, env=env)  # -m: the cwd comes first
    return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--processes", action="store_true", help="also the subprocess rows (slow)")
    ap.add_argument("--compare", help="directory of another checkout (holds hybrid_casadi/)")
    ap.add_argument("--nodes", type=int, nargs="*", default=[80, 300],
                    help="interval counts of the stability scaling rows")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    pkgs = [package("hybrid_casadi")]
    if args.compare:
        pkgs.append(baseline_package(args.compare))
    r = args.repeats
    rows = [
        ("shooting_reference", row_shooting, max(3, r // 2)),
        ("forward_warm_tube", row_forward_warm("tube", TUBE), r),
        ("forward_warm_sequential", row_forward_warm("sequential", ()), r),
        ("forward_warm_coupled", row_forward_warm("coupled", ()), r),
        ("stability_decision_tube", row_stability("tube", TUBE, False), r),
        ("stability_with_eigenvalue_tube", row_stability("tube", TUBE, True), r),
        ("stability_decision_coupled", row_stability("coupled", (), False), r),
        ("stability_with_eigenvalue_coupled", row_stability("coupled", (), True), r),
    ]
    for nodes in args.nodes:
        extra = [*TUBE, f"solver.nodes={nodes}"]
        k = 3 if nodes < 300 else 1
        rows.append((f"stability_decision_tube_{nodes}", row_stability("tube", extra, False), k))
        rows.append((f"stability_with_eigenvalue_tube_{nodes}", row_stability("tube", extra, True), k))
    rows += [
        ("sweep_tube_per_case", row_sweep("tube", TUBE), 3),
        ("sweep_sequential_per_case", row_sweep("sequential", ()), 3),
        ("sweep_coupled_per_case", row_sweep("coupled", ()), 3),
        ("ik_warm_sequential_per_s", row_ik("sequential"), 2),
        ("ik_warm_coupled_per_s", row_ik("coupled"), 2),
    ]
    results: dict = {}
    for name, fn, k in rows:
        for pkg in pkgs:  # warm-up (builds)
            fn(pkg)
        samples: dict = {pkg.name: [] for pkg in pkgs}
        for _ in range(k):  # alternate: both copies see the same moment of the machine
            for pkg in pkgs:
                samples[pkg.name].append(fn(pkg))
        results[name] = {n: statistics.median(v) for n, v in samples.items()}
        print(name, {n: round(v, 6) for n, v in results[name].items()}, flush=True)
    if args.processes:
        py = sys.executable
        paths = {"hybrid_casadi": str(ROOT)}
        if args.compare:
            paths["hybrid_casadi_baseline"] = str(Path(args.compare).resolve())
        cmds = {"bare_import": [py, "-c", "import casadi, numpy"],
                "cli_forward_cold": [py, "-m", "hybrid_casadi", "forward", PAPER]}
        for name, cmd in cmds.items():
            samples = {n: [] for n in paths}
            for _ in range(5):
                for n, path in paths.items():
                    samples[n].append(subprocess_wall(cmd, path))
            results[name] = {n: statistics.median(v) for n, v in samples.items()}
        with tempfile.TemporaryDirectory() as tmp:
            batch = [py, "-m", "hybrid_casadi", "batch", str(ROOT / "problems" / "experiments_24.toml"),
                     "--model", "sequential", "--out", tmp, "--force"]
            results["batch24_sequential"] = {n: subprocess_wall(batch, path) for n, path in paths.items()}
    ref = results["shooting_reference"]["hybrid_casadi"]
    cols = [p.name for p in pkgs]
    print(f"\n{'row':40s} " + " ".join(f"{c[:22]:>22s}" for c in cols)
          + f" {'/shooting':>9s} {'/Till 6ms':>9s}" + (" {:>7s}".format("A/B") if len(cols) > 1 else ""))
    for name, vals in results.items():
        a = vals["hybrid_casadi"]
        unit = "/s" if name.endswith("_per_s") else "ms"
        cells = " ".join(f"{(v if unit == '/s' else 1e3 * v):20.2f}{unit}" for v in vals.values())
        extra = "" if unit == "/s" else f" {a / ref:9.3f} {a / TILL_WARM:9.2f}"
        ab = f" {a / vals[cols[1]]:7.3f}" if len(cols) > 1 and cols[1] in vals else ""
        print(f"{name:40s} {cells}{extra}{ab}")
    if "cli_forward_cold" in results:
        bare = results["bare_import"]["hybrid_casadi"]
        print("cold CLI / bare import: " + ", ".join(f"{n} {v / bare:.2f}"
                                                     for n, v in results["cli_forward_cold"].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
