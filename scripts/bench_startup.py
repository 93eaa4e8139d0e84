"""Cold start-up of a CLI process against a bare ``python -c "import casadi, numpy"``.

    python scripts/bench_startup.py [--repeat 7] [--problem problems/paper.toml]
                                    [--cases bare forward forward-nocache ...]

Each measurement is a fresh subprocess timed from outside (interpreter start to exit);
the table gives the median and min over ``--repeat`` runs and the ratio of the median to
the bare import's median in the same run (issue 10's target: 1.5x). Rows:

* ``bare``: ``python -c "import casadi, numpy"`` (the baseline);
* ``import``: ``python -c "import hybrid_casadi"``;
* ``scipy``: the bare import plus the scipy modules the forward path imports (``scipy.sparse``,
  ``scipy.linalg``, ``scipy.sparse.linalg``: the stability test): the floor of a forward
  process before anything is built;
* ``forward``: ``python -m hybrid_casadi forward PROBLEM`` (the default, sequential model);
* ``forward-coupled``: the same with ``--model coupled``;
* ``closed-form``: the same with ``--model closed-form`` (no NLP);
* ``ik-place-magnet``: ``python -m hybrid_casadi ik PROBLEM --model sequential --place-magnet``
  with the exact field, for a reachable goal (`ik_goal`: the forward solve at 3 N with the
  magnet at (30, 20, 200) mm; the IK starts the magnet from the file's position).

Bytecode: the runs use a temporary ``PYTHONPYCACHEPREFIX`` with writing allowed (a first
run fills it), so the package's modules load from .pyc as in an installed package even when
the environment sets ``PYTHONDONTWRITEBYTECODE`` (which would recompile every module,
about 40 ms, on each start).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ("bare", "import", "scipy", "forward", "forward-coupled", "closed-form", "ik-place-magnet")
EXACT = 'magnet.field="exact"'


def ik_goal(problem: str) -> tuple[list[float], list[float]]:
    """A reachable goal for the ``ik-place-magnet`` row: the sequential forward solve at 3 N
    with the magnet at (30, 20, 200) mm, exact field (tip, m; tip direction)."""
    import hybrid_casadi as hc

    p = hc.load_problem(problem, [EXACT, "tube.tendons.0.tension=3.0", "magnet.position=[0.03,0.02,0.2]"])
    r = hc.forward(p, model="sequential")
    return [float(x) for x in r.tip], [float(x) for x in r.tip_direction]


def command(case: str, problem: str, goal=None) -> list[str]:
    if case == "bare":
        return [sys.executable, "-c", "import casadi, numpy"]
    if case == "import":
        return [sys.executable, "-c", "import hybrid_casadi"]
    if case == "scipy":
        return [sys.executable, "-c", "import casadi, numpy, scipy.sparse, scipy.linalg, scipy.sparse.linalg"]
    if case == "ik-place-magnet":
        tip, direction = goal
        return [sys.executable, "-m", "hybrid_casadi", "ik", problem, "--model", "sequential", "--set", EXACT,
                "--place-magnet", "--goal", *map(repr, tip), "--direction", *map(repr, direction)]
    extra = {"forward-coupled": ["--model", "coupled"], "closed-form": ["--model", "closed-form"]}.get(case, [])
    return [sys.executable, "-m", "hybrid_casadi", "forward", problem, *extra]


def timed(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {res.returncode}: {res.stderr.strip()[-300:]}")
    return wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "paper.toml"))
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--build", action="store_true", help="time the NLP builds in this process")
    args = ap.parse_args(argv)
    if args.build:
        return bench_build(args.problem, args.repeat)
    tmp = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    try:
        env = dict(os.environ)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(tmp / "pyc")
        goal = ik_goal(args.problem) if "ik-place-magnet" in args.cases else None
        for case in args.cases:  # fill the bytecode once
            timed(command(case, args.problem, goal), env)
        results: dict[str, list[float]] = {c: [] for c in args.cases}
        for _ in range(args.repeat):  # interleaved, so a change in the machine's load hits every row
            for case in args.cases:
                results[case].append(timed(command(case, args.problem, goal), env))
        base = statistics.median(results["bare"]) if "bare" in results else float("nan")
        print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, {args.repeat} runs each; "
              f"problem {args.problem}")
        print(f"{'case':<20} {'median [s]':>10} {'min [s]':>8} {'ratio to bare':>14}")
        for case, walls in results.items():
            med = statistics.median(walls)
            print(f"{case:<20} {med:10.3f} {min(walls):8.3f} {med / base:14.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def _median_ms(fn, repeat: int) -> float:
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(walls)


def bench_build(problem_path: str, repeat: int) -> int:
    """The forward call's NLP builds, plain against from a (serialised) cache; see the docstring."""
    import casadi as ca

    import hybrid_casadi.statics as statics
    from hybrid_casadi.nlp import HybridStructure, structure_for
    from hybrid_casadi.problem import load_problem

    problem = load_problem(problem_path)
    built: list[tuple[str, dict, dict]] = []
    plain = ca.nlpsol

    def recording(name, plugin, nlp, opts):
        built.append((name, nlp, dict(opts)))
        return plain(name, plugin, nlp, opts)

    ca.nlpsol = recording
    try:
        t0 = time.perf_counter()
        statics.forward_result(problem, "sequential")
        first = time.perf_counter() - t0
    finally:
        ca.nlpsol = plain
    t0 = time.perf_counter()
    statics.forward_result(problem, "sequential")
    second = time.perf_counter() - t0
    print(f"forward_result: first call {1e3 * first:.1f} ms (builds), second {1e3 * second:.1f} ms "
          f"(ratio {first / second:.1f})")
    structure, nodes_s = structure_for(problem, "sequential")
    for model in ("sequential", "tube"):
        st = structure if model == "sequential" else HybridStructure(structure.tube, "tube")
        ms = _median_ms(lambda st=st: statics.ForwardModel(st, 1e-10, 500), repeat)
        print(f"ForwardModel({model}) SX graph construction: {ms:.1f} ms")
    print(f"{'NLP':<8} {'nx':>4} {'nlpsol [ms]':>12} {'deserialise [ms]':>17} {'nlpsol given [ms]':>18} "
          f"{'cached/plain':>13} {'entry [MB]':>11}")
    names = ("nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
    for name, nlp, opts in built:
        opts = {k: v for k, v in opts.items() if k != "hess_lag_factory"}
        solver = plain(name, "ipopt", nlp, opts)
        blobs = [solver.get_function(fn).serialize() for fn in names]
        t_plain = _median_ms(lambda nlp=nlp, opts=opts: plain("a", "ipopt", nlp, opts), repeat)
        t_deser = _median_ms(lambda blobs=blobs: [ca.Function.deserialize(b) for b in blobs], repeat)
        loaded = (ca.Function.deserialize(b) for b in blobs)
        given = {**opts, **dict(zip(("grad_f", "jac_g", "hess_lag"), loaded, strict=True))}
        t_given = _median_ms(lambda nlp=nlp, given=given: plain("b", "ipopt", nlp, given), repeat)
        mb = sum(len(b) for b in blobs) / 1e6
        print(f"{name:<8} {solver.size1_in(0):>4} {t_plain:12.1f} {t_deser:17.1f} {t_given:18.1f} "
              f"{(t_deser + t_given) / t_plain:13.2f} {mb:11.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
