"""Solver options study: IPOPT linear solvers and warm-start options, and Fatrop, on the
forward-statics NLPs of the paper robot (20 nodes), cold and warm.

    python scripts/bench_solver_options.py [--repeat 15] [--tension 3.924] [--step 0.2]
                                           [--jit [--jit-levels O0,O1]]

NLPs (`hybrid_casadi.statics.ForwardModel`, built once): the tube alone and the coupled
robot (tube + chain, one NLP; paper.toml). Starts:

* cold: the tube from the constant-strain guess; the coupled NLP from the tube-alone
  solution with the closed-form chain start (`statics.chain_guess`), no multipliers;
* warm: the solution (and multipliers) at ``tension - step`` re-solved at ``tension``
  (a continuation step of a sweep), with the warm-start options of
  `hybrid_casadi.solve.CompiledNLP` (``warm_start_init_point``, bound pushes 1e-9,
  ``mu_init`` 1e-7) or the variant of the row.

Each row: the median wall time of ``--repeat`` solves, IPOPT's iteration count, the ratio of
the median to the default row of the same NLP and start in this run, and the largest
difference of the solution from the default row's (a different local minimum shows up
there). A solver or option the CasADi wheel does not ship is reported as unavailable. For
each NLP and start, a line splits the default's time into CasADi's function evaluations
(IPOPT's ``t_wall_nlp_*`` statistics) and the rest (IPOPT and MUMPS).
``--jit``: instead of the table, CasADi's JIT of each NLP's functions (``jit: True``, the
``shell`` compiler, i.e. the system C compiler, at each optimisation level of
``--jit-levels``, e.g. ``O0,O1`` for ``-O0`` and ``-O1``): the compile time and
the cold and warm solve medians against the SX virtual machine's (the warm solver given the
compiled derivative functions).
Rows ``fatrop``: CasADi's Fatrop plugin with ``structure_detection: "auto"`` (its
stagewise structure found from the NLP's sparsity).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

WARM = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-7,
        "ipopt.warm_start_slack_bound_push": 1e-9}
"""The warm-start options of hybrid_casadi.solve.CompiledNLP (its warm solver)."""

LINEAR = ("mumps", "ma27", "ma57", "ma77", "ma86", "ma97", "pardiso", "spral")
COLD_VARIANTS = {f"linear_solver {ls}": {"ipopt.linear_solver": ls} for ls in LINEAR}
COLD_VARIANTS |= {"mu_strategy monotone": {"ipopt.mu_strategy": "monotone"},
                  "mu_init 1e-3 (monotone)": {"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-3},
                  "nlp_scaling none": {"ipopt.nlp_scaling_method": "none"}}
WARM_VARIANTS = {f"linear_solver {ls}": {**WARM, "ipopt.linear_solver": ls} for ls in ("mumps", "ma27", "ma57")}
WARM_VARIANTS |= {
    "x0 only (no warm_start_init_point)": {},
    "mu_init 1e-5": {**WARM, "ipopt.mu_init": 1e-5},
    "mu_init 1e-9": {**WARM, "ipopt.mu_init": 1e-9},
    "bound pushes 1e-6": {**WARM, "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
                          "ipopt.warm_start_slack_bound_push": 1e-6},
    "bound pushes 1e-12": {**WARM, "ipopt.warm_start_bound_push": 1e-12,
                           "ipopt.warm_start_mult_bound_push": 1e-12, "ipopt.warm_start_slack_bound_push": 1e-12},
    "mu_strategy monotone, mu_init 1e-7": {**WARM, "ipopt.mu_strategy": "monotone"},
}


def setups(tension: float, step: float):
    """(name, nlp dict, base options, lbg, ubg, p, cold start, warm start) of the two NLPs."""
    import hybrid_casadi.statics as statics
    from hybrid_casadi.nlp import HybridStructure, structure_for
    from hybrid_casadi.problem import load_problem
    from hybrid_casadi.tube import constant_strain_guess

    def problem(t):
        return load_problem(ROOT / "problems" / "paper.toml", [f"tube.tendons.0.tension={t!r}", "solver.nodes=20"])

    prob, prev = problem(tension), problem(tension - step)
    structure, nodes_s = structure_for(prob, "coupled")
    out = []
    for name, st in (("tube alone", HybridStructure(structure.tube, "tube")), ("coupled", structure)):
        fm = statics.get_model(st, prob.solver.tolerance, prob.solver.max_iterations)
        model = "coupled" if st.model == "coupled" else "sequential"
        src = prev if st.model == "tube" else prev
        if st.model == "tube":  # a problem without the chain's model: the tube NLP itself
            p_prev, p = fm.parameters(src, nodes_s), fm.parameters(prob, nodes_s)
            x_cold = fm.var.pack(constant_strain_guess(prob, nodes_s))
            rep_prev = fm.nlp.solve(fm.var.pack(constant_strain_guess(src, nodes_s)), p_prev)
        else:
            _, rep_prev, _, _ = statics.solve_forward(src, model, refine=False)
            p = fm.parameters(prob, nodes_s)
            tube_fm = statics.get_model(HybridStructure(structure.tube, "tube"), prob.solver.tolerance,
                                        prob.solver.max_iterations)
            tube = tube_fm.nlp.solve(tube_fm.var.pack(constant_strain_guess(prob, nodes_s)),
                                     tube_fm.parameters(prob, nodes_s))
            values = tube_fm.var.unpack(tube.x)
            values.update(statics.chain_guess(prob, fm, fm.var.pack(values), p))
            x_cold = fm.var.pack(values)
        assert rep_prev.success, f"{name}: the neighbouring solve failed ({rep_prev.status})"
        opts = {k: v for k, v in fm.nlp._options.items() if k != "hess_lag_factory"}
        out.append((name, fm.nlp._nlp, opts, fm.nlp.lbg, fm.nlp.ubg, p, {"x0": x_cold},
                    {"x0": rep_prev.x, "lam_g0": rep_prev.lam_g, "lam_x0": rep_prev.lam_x}))
    return out


PROBE = """
import casadi as ca, sys
x = ca.SX.sym("x", 2)
s = ca.nlpsol("s", "ipopt", {"x": x, "f": (x[0] - 1) ** 2 + (x[1] - 2) ** 2, "g": x[0] + x[1]},
              {"ipopt.linear_solver": sys.argv[1], "ipopt.print_level": 0, "print_time": False,
               "ipopt.sb": "yes", "error_on_fail": False})
s(x0=[0, 0], lbg=-10, ubg=10)
print(s.stats()["return_status"])
"""


def available_linear_solvers() -> dict[str, str]:
    """Which IPOPT linear solvers load in this CasADi wheel: each tried on a 2-variable NLP in
    a subprocess (a missing HSL library makes IPOPT return Invalid_Option; Pardiso without its
    library crashes the process). Returns solver -> "" (available) or why not."""
    import subprocess

    out = {}
    for ls in LINEAR:
        res = subprocess.run([sys.executable, "-c", PROBE, ls], capture_output=True, text=True, timeout=60)
        status = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else ""
        if res.returncode != 0:
            out[ls] = f"the process died (exit {res.returncode})"
        elif status != "Solve_Succeeded":
            out[ls] = f"IPOPT: {status} (library not in the wheel)"
        else:
            out[ls] = ""
    return out


def run(solver, args: dict, repeat: int) -> tuple[float, int, str, np.ndarray]:
    walls = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = solver(**args)
        walls.append(time.perf_counter() - t0)
    stats = solver.stats()
    return statistics.median(walls), int(stats.get("iter_count", -1)), stats["return_status"], \
        np.asarray(sol["x"]).ravel()


def build(plugin: str, nlp: dict, opts: dict):
    try:
        return ca.nlpsol("s", plugin, nlp, opts), ""
    except RuntimeError as exc:
        text = str(exc)
        if "specified structure of A does not correspond" in text:  # Fatrop's structure detection
            return None, ("Fatrop found no stagewise structure (its detection: a constraint depends on "
                          "states of an earlier stage; the NLP is not ordered stage by stage)")
        lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
        return None, lines[-1][-120:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--tension", type=float, default=3.924, help="N")
    ap.add_argument("--step", type=float, default=0.2, help="N, the warm start's tension step")
    ap.add_argument("--jit", action="store_true", help="time CasADi's JIT instead (needs gcc)")
    ap.add_argument("--jit-levels", default="O0,O1", help="gcc optimisation levels for --jit")
    args = ap.parse_args(argv)
    if args.jit:
        return bench_jit(args, [f"-{level.strip().lstrip('-')}" for level in args.jit_levels.split(",")])
    print(f"casadi {ca.__version__}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"paper.toml at {args.tension} N, warm from {args.tension - args.step:g} N; "
          f"median of {args.repeat} solves")
    linear = available_linear_solvers()
    print("IPOPT linear solvers: " + "; ".join(f"{k} {'available' if not v else 'unavailable: ' + v}"
                                             for k, v in linear.items()))
    print(f"nlpsol plugins: fatrop {ca.has_nlpsol('fatrop')}")
    head = (f"{'NLP':<11} {'start':<5} {'variant':<38} {'median [ms]':>11} {'iter':>5} {'ratio':>6} "
            f"{'max |dx|':>9}  status")
    print(head)
    print("-" * len(head))
    for name, nlp, base, lbg, ubg, p, cold, warm in setups(args.tension, args.step):
        for start, variants, x in (("cold", COLD_VARIANTS, cold), ("warm", WARM_VARIANTS, warm)):
            call = {**x, "p": p, "lbg": lbg, "ubg": ubg}
            ref = None
            rows = [("default (hybrid_casadi)", "ipopt", {**base, **(WARM if start == "warm" else {})})]
            rows += [(v, "ipopt", {**base, **o}) for v, o in variants.items()]
            rows.append(("fatrop (structure_detection auto)", "fatrop",
                         {"structure_detection": "auto", "print_time": False, "error_on_fail": False,
                          "fatrop.print_level": 0, "fatrop.tol": base["ipopt.tol"],
                          "fatrop.max_iter": base["ipopt.max_iter"]}))
            built = []
            for variant, plugin, opts in rows:
                if linear.get(opts.get("ipopt.linear_solver", "mumps")):
                    continue  # not in the wheel (listed above)
                if plugin == "fatrop":
                    opts = {**opts, "equality": [bool(a == b) for a, b in zip(lbg, ubg, strict=True)]}
                solver, why = build(plugin, nlp, opts)
                if solver is None:
                    print(f"{name:<11} {start:<5} {variant:<38} {'-':>11} {'-':>5} {'-':>6} {'-':>9}  "
                          f"unavailable: {why}")
                    continue
                built.append((variant, solver, call if plugin == "ipopt" else
                              {k: v for k, v in call.items() if k not in ("lam_x0", "lam_g0")}))
            walls: dict[str, list[float]] = {v: [] for v, _, _ in built}
            last: dict[str, tuple] = {}
            for _ in range(args.repeat):  # interleaved: a change of the machine's load hits every row
                for variant, solver, c in built:
                    try:
                        med, iters, status, xs = run(solver, c, 1)
                    except RuntimeError as exc:
                        last[variant] = (0, f"failed: {str(exc).strip().splitlines()[-1][:80]}", None)
                        continue
                    walls[variant].append(med)
                    last[variant] = (iters, status, xs)
            if built:  # where the default's time goes: CasADi's function evaluations vs IPOPT itself
                solver0, c0 = built[0][1], built[0][2]
                t0 = time.perf_counter()
                solver0(**c0)
                wall0 = time.perf_counter() - t0
                st = solver0.stats()
                evals = {k[len("t_wall_nlp_"):]: v for k, v in st.items() if k.startswith("t_wall_nlp_") and v > 0}
                print(f"{name:<11} {start:<5} default: {1e3 * wall0:.1f} ms, of which function evaluations "
                      f"{1e3 * sum(evals.values()):.1f} ms ("
                      + ", ".join(f"{k} {1e3 * v:.1f}" for k, v in evals.items()) + "); the rest is IPOPT + MUMPS")
            ref = None
            for variant, _, _ in built:
                iters, status, xs = last[variant]
                if not walls[variant]:
                    print(f"{name:<11} {start:<5} {variant:<38} {'-':>11} {'-':>5} {'-':>6} {'-':>9}  {status}")
                    continue
                med = statistics.median(walls[variant])
                if ref is None:
                    ref = (med, xs)
                dx = float(np.max(np.abs(xs - ref[1])))
                print(f"{name:<11} {start:<5} {variant:<38} {1e3 * med:11.2f} {iters:5d} {med / ref[0]:6.2f} "
                      f"{dx:9.1e}  {status}", flush=True)
    return 0


def bench_jit(args, flags: list[str]) -> int:
    """CasADi's JIT of the NLP functions against the SX virtual machine (see the docstring);
    the solves of the two are interleaved, so a change of the machine's load hits both."""
    import shutil
    import tempfile

    if shutil.which("gcc") is None:
        print("jit: no gcc on PATH")
        return 0
    print(f"casadi {ca.__version__}; load average {os.getloadavg()[0]:.2f}; median of {args.repeat} "
          "interleaved solves")
    for name, nlp, base, lbg, ubg, p, cold, warm in setups(args.tension, args.step):
        cargs, wargs = {**cold, "p": p, "lbg": lbg, "ubg": ubg}, {**warm, "p": p, "lbg": lbg, "ubg": ubg}
        vm, vm_warm = ca.nlpsol("v", "ipopt", nlp, base), ca.nlpsol("w", "ipopt", nlp, {**base, **WARM})
        for flag in flags:
            with tempfile.TemporaryDirectory(prefix="bench_jit_") as tmp:
                cwd = os.getcwd()
                os.chdir(tmp)  # the generated C and the shared library
                try:
                    t0 = time.perf_counter()
                    jit = ca.nlpsol("j", "ipopt", nlp, {**base, "jit": True, "compiler": "shell", "jit_cleanup": False,
                                                        "jit_options": {"flags": [flag], "verbose": False}})
                    compile_s = time.perf_counter() - t0
                    jit_warm = ca.nlpsol("jw", "ipopt", nlp, {**base, **WARM, **{
                        opt: jit.get_function(fn) for opt, fn in
                        (("grad_f", "nlp_grad_f"), ("jac_g", "nlp_jac_g"), ("hess_lag", "nlp_hess_l"))}})
                    walls: dict = {k: [] for k in ("vm cold", "vm warm", "jit cold", "jit warm")}
                    xs = {}
                    for _ in range(args.repeat):
                        for key, solver, call in (("vm cold", vm, cargs), ("jit cold", jit, cargs),
                                                  ("vm warm", vm_warm, wargs), ("jit warm", jit_warm, wargs)):
                            wall, iters, _status, x = run(solver, call, 1)
                            walls[key].append(wall)
                            xs[key] = (iters, x)
                    del jit, jit_warm
                finally:
                    os.chdir(cwd)
            med = {k: 1e3 * statistics.median(v) for k, v in walls.items()}
            dx = float(np.max(np.abs(xs["jit cold"][1] - xs["vm cold"][1])))
            print(f"{name}: jit {flag}: compile {compile_s:.1f} s; cold {med['jit cold']:.2f} ms against the VM's "
                  f"{med['vm cold']:.2f} ms ({xs['vm cold'][0]} iterations; "
                  f"ratio {med['jit cold'] / med['vm cold']:.2f}); "
                  f"warm {med['jit warm']:.2f} ms against {med['vm warm']:.2f} ms ({xs['vm warm'][0]} iterations; "
                  f"ratio {med['jit warm'] / med['vm warm']:.2f}); max |dx| {dx:.1e}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
