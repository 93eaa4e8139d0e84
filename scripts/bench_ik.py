"""Benchmark of the mechanics IK (hybrid_casadi/ik.py) on problems/paper.toml.

Per model (sequential, coupled):
* build: the first IK call of the structure (NLP construction + first solve), reported apart;
* cold: 20 seeded random reachable goals (random inputs -> stable forward solve -> goal),
  each from the closed-form guess: `solve_ik` time (the NLP only) and `ik_result` time (with
  the forward round trip), success rate (status solved);
* warm: a path of 30 nearby goals (forward solves of slowly varying inputs), solved in order
  with warm=True: `solve_ik(..., warm=True)` and `ik_result(..., warm=True)` timed separately.

* circle (``--circle K``): the circle search of hybrid_casadi/dexterity_search.py
  (`solve_circle`: continuation both ways, ranked cold starts, mirror images) on
  problems/dexterity.toml (exact field, every input free, 10 intervals) at the target
  (25, 0, 110) mm, front plane: the warm IK solves (continuation from a neighbour), the
  seeded coupled homotopy's stages (held and released magnet, from the sequential circle's
  entry) and the cold ones timed apart, per model (a coupled circle solves its sequential
  seed circle first), the circle's wall time and met count; run twice from cleared
  caches, first a baseline with one switch off, then with it on (``--against``: ``full-tube``,
  the default: the sequential IK on the tube's equilibrium rows against its fit, the problem
  key ``ik.tube_fit``; ``exact-hessian``: the warm steps with the exact Hessian against the
  lean one, `ik.LEAN_WARM_HESSIAN`), and the ratios; each solves the circle twice, the second
  time with the NLPs built (a workspace worker's case).

    python scripts/bench_ik.py [--models sequential,coupled] [--goals 20] [--path 30] [--circle K]
        [--against full-tube|exact-hessian]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hybrid_casadi.ik import ik_result, solve_ik, with_inputs
from hybrid_casadi.problem import load_problem
from hybrid_casadi.statics import forward_result

ROOT = Path(__file__).resolve().parents[1]


def random_goals(problem, model, count, seed):
    rng = np.random.default_rng(seed)
    goals = []
    while len(goals) < count:
        t = rng.uniform(0.0, 12.0)
        phi = rng.uniform(-math.pi, math.pi)
        m = rng.normal(size=3)
        f = forward_result(with_inputs(problem, [t], phi, m / np.linalg.norm(m)), model)
        if f["status"] == "solved" and f["stable"]:
            goals.append((np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
    return goals


def path_goals(problem, model, count):
    """Slowly varying inputs: tension 3 -> 9 N, phi 0 -> 0.8 rad, the magnet direction
    turning 60 deg about x from +y; consecutive goals are about 1 mm apart."""
    goals = []
    for s in np.linspace(0.0, 1.0, count):
        a = math.radians(60.0) * s
        m = (0.0, math.cos(a), math.sin(a))
        f = forward_result(with_inputs(problem, [3.0 + 6.0 * s], 0.8 * s, m), model)
        if f["status"] == "solved" and f["stable"]:
            goals.append((np.asarray(f["tip"]), np.asarray(f["tip_direction"])))
    return goals


def _timed(fn, *a, **k):
    t0 = time.perf_counter()
    out = fn(*a, **k)
    return out, time.perf_counter() - t0


def bench(problem, model, n_goals, n_path, seed):
    print(f"\n=== {model} ===")
    goals = random_goals(problem, model, n_goals + 1, seed)
    (r, t_build) = _timed(ik_result, problem, *goals[0], model=model)
    print(f"build + first ik_result: {t_build:.2f} s (status {r['status']})")

    t_nlp, t_full, ok, iters = [], [], 0, []
    for g, v in goals[1:]:
        (_, rep, *_), t = _timed(solve_ik, problem, g, v, model, warm=False)
        t_nlp.append(t)
        iters.append(rep.iterations if hasattr(rep, "iterations") else rep.as_dict()["iterations"])
        r, t = _timed(ik_result, problem, g, v, model=model, warm=False)
        t_full.append(t)
        ok += r["status"] == "solved"
    print(f"cold ({len(t_full)} random reachable goals, closed-form guess):")
    print(f"  solve_ik  median {statistics.median(t_nlp):.3f} s, mean {statistics.mean(t_nlp):.3f} s,"
          f" max {max(t_nlp):.2f} s -> {len(t_nlp) / sum(t_nlp):.1f} solves/s;"
          f" iterations median {statistics.median(iters):.0f}")
    print(f"  ik_result median {statistics.median(t_full):.3f} s, mean {statistics.mean(t_full):.3f} s,"
          f" max {max(t_full):.2f} s -> {len(t_full) / sum(t_full):.1f} solves/s")
    print(f"  success {ok}/{len(t_full)} solved")

    path = path_goals(problem, model, n_path)
    step = [1e3 * np.linalg.norm(a[0] - b[0]) for a, b in zip(path[:-1], path[1:], strict=True)]
    print(f"warm path ({len(path)} goals, step {statistics.mean(step):.2f} mm mean):")
    ik_result(problem, *path[0], model=model)  # the path start, from the closed form
    t_nlp, iters, ok_nlp = [], [], 0
    for g, v in path[1:]:
        (_, rep, *_), t = _timed(solve_ik, problem, g, v, model, warm=True)
        t_nlp.append(t)
        iters.append(rep.as_dict()["iterations"])
        ok_nlp += bool(rep.success)
    ik_result(problem, *path[0], model=model)
    t_full, ok = [], 0
    for g, v in path[1:]:
        r, t = _timed(ik_result, problem, g, v, model=model, warm=True)
        t_full.append(t)
        ok += r["status"] == "solved"
    print(f"  solve_ik(warm)  median {1e3 * statistics.median(t_nlp):.1f} ms, mean "
          f"{1e3 * statistics.mean(t_nlp):.1f} ms -> {len(t_nlp) / sum(t_nlp):.1f} solves/s;"
          f" IPOPT success {ok_nlp}/{len(t_nlp)}, iterations median {statistics.median(iters):.0f}")
    print(f"  ik_result(warm) median {1e3 * statistics.median(t_full):.1f} ms, mean "
          f"{1e3 * statistics.mean(t_full):.1f} ms -> {len(t_full) / sum(t_full):.1f} solves/s;"
          f" solved {ok}/{len(t_full)}")
    rate = len(t_nlp) / sum(t_nlp)
    print(f"  goal >= 20 warm solves/s: {'met' if rate >= 20 else 'NOT met'} ({rate:.1f})")


BASELINES = {
    "full-tube": (("set", "ik.tube_fit"), "the tube's equilibrium rows in the sequential IK (ik.tube_fit = false)",
                  "the fitted tube (ik.tube_fit = true)"),
    "exact-hessian": (("module", "LEAN_WARM_HESSIAN"), "the exact Hessian in the warm steps", "the lean Hessian"),
}
"""``--against``: the switch the baseline run turns off (a problem key, or a `hybrid_casadi.ik`
constant) and the two labels."""


def bench_circle(model: str, K: int, field: str = "exact", nodes: int = 10, against: str = "full-tube") -> dict:
    """The circle search with one switch on against a baseline with it off (``against``,
    `BASELINES`: the sequential IK on a fit of the tube, ``ik.tube_fit``, against the tube's own
    rows; or the warm steps with the lean Hessian, `ik.LEAN_WARM_HESSIAN`, against the exact
    one), the baseline first, both in the same process from cleared caches, each solving the
    circle twice (`_circle_run`; the second time with the NLPs built, a workspace worker's
    case). Returns the runs' summaries."""
    from hybrid_casadi import ik as ikmod
    from hybrid_casadi import mech_workspace, statics, tube_fit

    (kind, switch), off_label, on_label = BASELINES[against]
    default = getattr(ikmod, switch) if kind == "module" else None
    runs = {}
    try:
        for on in (False, True):
            ikmod._CACHE.clear()
            statics._CACHE.clear()
            tube_fit._FITS.clear()
            extra = []
            if kind == "module":
                setattr(ikmod, switch, on)
            else:
                extra = [f"{switch}={'true' if on else 'false'}"]
            for rnd in ("first circle: builds included", "the same circle again: caches warm"):
                print(f"--- {on_label if on else off_label}; {rnd}")
                mech_workspace._reset_warm_state()  # as between a worker's tasks
                runs[on, rnd[:5]] = _circle_run(model, K, field, nodes, extra)
    finally:
        if kind == "module":
            setattr(ikmod, switch, default)
    for rnd in ("first", "the s"):
        off, on = runs[False, rnd], runs[True, rnd]
        if off["warm_median"] and on["warm_median"]:
            print(f"  {on_label} / baseline, {'first circle' if rnd == 'first' else 'again'}: warm IK solve median "
                  f"{on['warm_median'] / off['warm_median']:.2f}, warm rate {on['warm_rate'] / off['warm_rate']:.2f}x, "
                  f"circle wall time {on['wall'] / off['wall']:.2f}")
    return runs


def _circle_run(model: str, K: int, field: str, nodes: int, extra=()) -> dict:
    """The circle search itself (`dexterity_search.solve_circle`, the unit of a dexterity run
    and of a workspace task) at (25, 0, 110) mm, front plane, every input free: each IK NLP
    solve timed by model and kind: warm (a continuation step from a neighbour's solution,
    `solve_ik` with ``from_rep``), seeded (a stage of the coupled homotopy from the sequential
    circle's entry, `dexterity_search._seeded_coupled`, warm or not) or cold (from a start);
    and the circle's wall time and met count; ``extra``: more ``--set`` overrides. Returns the
    wall time, the met count, and the median (s) and rate (per s) of ``model``'s warm steps."""
    from hybrid_casadi import dexterity_search as ds
    from hybrid_casadi import ik as ikmod

    problem = load_problem(ROOT / "problems" / "dexterity.toml",
                           [f'magnet.field="{field}"', f"solver.nodes={nodes}", *extra])
    free = "tension,rotation,magnet-direction,magnet-position,insertion,extension"
    goal = [0.025, 0.0, 0.110]
    times: dict[tuple[str, str], list[float]] = {}
    ok: dict[tuple[str, str], int] = {}
    real, real_seeded = ikmod.solve_ik, ds._seeded_coupled
    inside_seeded = [0]  # > 0 while the coupled homotopy from a sequential entry runs

    def seeded_marked(*a, **k):
        inside_seeded[0] += 1
        try:
            return real_seeded(*a, **k)
        finally:
            inside_seeded[0] -= 1

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = real(*a, **k)
        kind = "seeded" if inside_seeded[0] else "warm" if k.get("from_rep") is not None else "cold"
        key = (a[3] if len(a) > 3 else k.get("model", "sequential"), kind)
        times.setdefault(key, []).append(time.perf_counter() - t0)
        ok[key] = ok.get(key, 0) + bool(ikmod.converged_point(out[1]))  # IPOPT's success, or a feasible point
        return out

    ikmod.solve_ik, ds._seeded_coupled = timed, seeded_marked
    try:
        t0 = time.perf_counter()
        entries = ds.solve_circle(problem, goal, "front", K, model, free)
        wall = time.perf_counter() - t0
    finally:
        ikmod.solve_ik, ds._seeded_coupled = real, real_seeded
    met = sum(e["status"] == "solved" for e in entries)
    print(f"{model}, {field} field, {nodes} intervals: circle of {K} front-view directions at {goal} m")
    print(f"  met {met}/{K} in {wall:.1f} s wall ({K / wall:.2f} directions/s, NLP builds included)")
    for key in sorted(times, key=lambda m_k: (m_k[0] != model, ("warm", "seeded", "cold").index(m_k[1]))):
        t = times[key]
        print(f"  {key[0]} {key[1]} IK solves: {len(t)} ({ok[key]} converged), median "
              f"{1e3 * statistics.median(t):.0f} ms, total {sum(t):.1f} s -> {len(t) / sum(t):.1f} per s")
    warm = times.get((model, "warm"))
    if not warm:
        return {"wall": wall, "met": met, "warm_median": None, "warm_rate": None}
    rate = len(warm) / sum(warm)
    print(f"  goal >= 20 warm IK solves/s ({model} continuation steps): {'met' if rate >= 20 else 'NOT met'} "
          f"({rate:.1f})")
    return {"wall": wall, "met": met, "warm_median": statistics.median(warm), "warm_rate": rate}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problem", default=str(ROOT / "problems" / "paper.toml"))
    ap.add_argument("--models", default="sequential,coupled")
    ap.add_argument("--goals", type=int, default=20)
    ap.add_argument("--path", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--circle", type=int, default=0, metavar="K", help="benchmark the dexterity continuation")
    ap.add_argument("--field", default="exact", choices=("exact", "dipole"), help="with --circle")
    ap.add_argument("--against", default="full-tube", choices=sorted(BASELINES),
                    help="with --circle: the baseline run's switch (default: the tube's rows instead of its fit)")
    args = ap.parse_args(argv)
    if args.circle:
        for model in [m.strip() for m in args.models.split(",") if m.strip()]:
            bench_circle(model, args.circle, args.field, against=args.against)
        return
    problem = load_problem(args.problem)
    problem = replace(problem, solver=replace(problem.solver, nodes=20))
    for model in [m.strip() for m in args.models.split(",") if m.strip()]:
        bench(problem, model, args.goals, args.path, args.seed)


if __name__ == "__main__":
    main()
