"""Closed-loop resolved-rate control of the distal ball (issue 13), with model mismatch on purpose.

Plant: the coupled model (the chain loads the tube), re-solved warm at each step (Newton on its
KKT system with the last active set, `sensitivity.kkt_newton`; IPOPT warm when the active set
changes) and judged stable at each step (`ForwardModel.judge`: the plant's stability is part
of its physics). Controller: the sequential model's tip Jacobian d tip / d (tension, base rotation,
insertion) at the commanded inputs, from its equilibrium followed along the commanded inputs
(`sensitivity.sequential_warm_step`: a first-order predictor x + dx dw from the last
Jacobian, Newton on the tube alone's KKT system, then on the chain's with its last active set,
the chain's small NLP by IPOPT when a contact changes) and the KKT sensitivity
(`sensitivity.sensitivity_at`), damped least squares towards the next waypoint:

    du = J^T (J J^T + lambda^2 I)^{-1} (x_goal(k + 1) - x_plant(k))

Paths: a circle of 10 mm diameter in the front plane (x-y) through the start tip, then a 10 mm
line along y. Writes the figure (path, tracking error, inputs, time per step), a JSON summary
and a CSV of every step (units in the column names), and prints the tracking errors and the
loop rates:

    PYTHONPATH=. python scripts/control_demo.py [--steps 30] [--out docs/control_demo.png]
        [--data docs] [--no-predictor] [--no-newton] [--plant-predictor] [--plant-ipopt] [--plain-ipopt]
        [--stability-every N]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import hybrid_casadi as hc  # noqa: E402
from hybrid_casadi import sensitivity as S  # noqa: E402
from hybrid_casadi.solve import SolveReport  # noqa: E402
from hybrid_casadi.statics import discretisation_error, solve_forward  # noqa: E402

NAMES = ["tube.tendons.0.tension", "tube.base_rotation", "insertion"]
UNITS = ["N", "rad", "m"]


class Controller:
    """The sequential model's equilibrium followed along the commanded inputs, and its Jacobian.

    ``predictor``: start each warm step from x + dx dw (`Sensitivity.dx` at the last point);
    ``newton``: the tube and the chain by `sensitivity.tube_newton` and `chain_newton` (else
    IPOPT warm, as `statics.solve_forward(..., warm=True)` does); ``stability_every``:
    judge the model's equilibrium every that many steps (0: only at the start)."""

    def __init__(self, problem, predictor: bool = True, newton: bool = True, stability_every: int = 1):
        self.fm, self.rep, self.p, self.nodes_s = solve_forward(problem, "sequential", refine=False)
        self.predictor, self.newton, self.every = predictor, newton, stability_every
        self.sens = S.sensitivity_at(problem, self.fm, self.rep.x, self.p, self.rep.lam_g, NAMES)
        self.u = np.array([S.value_of(problem, n) for n in NAMES])
        self.steps = self.fallbacks = 0
        self.stable = bool(self.rep.stable)
        self.discretisation = [float(self.rep.discretisation_error)]
        self.timing: dict[str, float] = {}
        self.iterations = (0, 0)

    def jacobian(self) -> np.ndarray:
        """d tip / d inputs (3 x 3, SI) at the current point."""
        return self.sens.matrix[:3]

    def move_to(self, problem, u: np.ndarray) -> None:
        """Follow the equilibrium to the inputs ``u`` (``problem`` carries them), then its Jacobian."""
        t = {}
        t0 = time.perf_counter()
        du = u - self.u
        start = self.rep.x + self.sens.dx @ du if self.predictor else self.rep.x
        out = S.sequential_warm_step(problem, self.fm, self.nodes_s, self.rep, start, newton=self.newton)
        t1 = time.perf_counter()
        t["ctrl_solve"] = t1 - t0
        if out is None:  # a warm step failed: the full cold sequence
            self.fallbacks += 1
            self.fm, self.rep, self.p, self.nodes_s = solve_forward(problem, "sequential", refine=False)
            self.iterations = (-1, -1)
        else:
            self.rep, self.p, *self.iterations = out
        self.steps += 1
        t2 = time.perf_counter()
        if self.every and self.steps % self.every == 0:
            self.fm.judge(self.rep, self.p)
            self.stable = self.stable and bool(self.rep.stable)
        t3 = time.perf_counter()
        t["ctrl_stability"] = t3 - t2
        self.sens = S.sensitivity_at(problem, self.fm, self.rep.x, self.p, self.rep.lam_g, NAMES)
        t["ctrl_jacobian"] = time.perf_counter() - t3
        self.u = u.copy()
        self.timing = t

    def finish(self) -> None:
        self.discretisation.append(float(discretisation_error(self.fm, self.rep.x, self.p, self.nodes_s)))


class Plant:
    """The coupled model re-solved warm at each step (Newton, else IPOPT) and judged stable at each step.

    ``predictor``: start from x + (dx dw) on the variables the coupled model shares with the
    sequential one (the tube and the chain's dipoles and extended balls), with the
    controller's dx: the sequential model's sensitivity, a cheap approximation of the plant's
    (measured: IPOPT takes 3 iterations with it or without, so it is off by default).
    ``newton``: first `sensitivity.kkt_newton` (the whole coupled KKT system with the last
    active set held), IPOPT when it declines (an active-set change, no convergence);
    ``step_options``: IPOPT with `sensitivity.STEP_IPOPT` (`sensitivity.step_solve`)."""

    def __init__(self, problem, predictor: bool = False, step_options: bool = True, newton: bool = True):
        self.fm, self.rep, self.p, self.nodes_s = solve_forward(problem, "coupled", refine=False)
        self.predictor, self.step_options, self.newton = predictor, step_options, newton
        self.newton_declined = 0
        self.timing: dict[str, float] = {}
        self.fallbacks = 0
        self.stable_steps = 0
        self.discretisation = [float(self.rep.discretisation_error)]
        self.shared = None
        self.iterations = 0

    def tip(self) -> np.ndarray:
        return S.output_values(self.fm, self.rep.x, self.p)[:3]

    def move_to(self, problem, du: np.ndarray, ctrl: Controller) -> float:
        """Apply the inputs of ``problem`` (``du``: the change); returns the seconds taken."""
        t0 = time.perf_counter()
        fm, last = self.fm, self.rep
        if self.shared is None:  # the blocks both models have at the same place
            self.shared = np.concatenate([np.arange(fm.var.size)[fm.var.slice(n)]
                                          for n, b in fm.var.blocks.items() if ctrl.fm.var.blocks.get(n) == b])
        x0 = last.x.copy()
        if self.predictor:
            x0[self.shared] += ctrl.sens.dx[self.shared] @ du
        p = fm.parameters(problem, self.nodes_s)
        rep = None
        if self.newton:  # Newton on the coupled KKT system, the last active set held
            out = S.kkt_newton(fm, x0, p, last.lam_g)
            if out is not None:
                x, lam, steps, residual = out
                rep = SolveReport(x=x, lam_g=lam, lam_x=np.zeros_like(x), f=float("nan"), success=True,
                                  status="Newton", iterations=steps, seconds=0.0, max_violation=residual)
            else:
                self.newton_declined += 1
        if rep is None and self.step_options:  # IPOPT warm with `sensitivity.STEP_IPOPT`
            rep = S.step_solve(fm.nlp, x0, p, last.lam_g, last.lam_x)
        elif rep is None:
            rep = fm.nlp.solve(x0, p, lam_g0=last.lam_g, lam_x0=last.lam_x)
        t1 = time.perf_counter()
        if rep.success:
            fm.judge(rep, p)
        else:  # the warm start failed: solve_forward's own warm path, then cold
            self.fallbacks += 1
            self.fm, rep, p, self.nodes_s = solve_forward(problem, "coupled", warm=True, refine=False)
        self.rep, self.p, self.iterations = rep, p, rep.iterations
        self.stable_steps += bool(rep.stable)
        t2 = time.perf_counter()
        self.timing = {"plant_solve": t1 - t0, "plant_stability": t2 - t1}
        return t2 - t0

    def finish(self) -> None:
        self.discretisation.append(float(discretisation_error(self.fm, self.rep.x, self.p, self.nodes_s)))


def run(path: np.ndarray, problem, damping: float = 1e-3, predictor: bool = True, newton: bool = True,
        stability_every: int = 1, plant_predictor: bool = False, step_options: bool = True,
        plant_newton: bool = True) -> dict:
    """Track ``path`` (n x 3, m) from ``problem``'s inputs; every step's record (SI units).
    ``predictor``, ``newton``, ``stability_every``: the `Controller`'s; ``plant_predictor``,
    ``step_options``, ``plant_newton``: the `Plant`'s."""
    plant = Plant(problem, plant_predictor, step_options, plant_newton)
    ctrl = Controller(problem, predictor, newton, stability_every)
    u = ctrl.u.copy()
    rows = []
    for k, goal in enumerate(path):
        x = plant.tip()
        c0, t0 = time.thread_time(), time.perf_counter()
        J = ctrl.jacobian()
        du = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), goal - x)
        u_new = u + du
        u_new[0] = max(u_new[0], 0.0)  # a tendon only pulls
        pr = S.with_parameters(problem, dict(zip(NAMES, u_new, strict=True)))
        t_law = time.perf_counter() - t0
        c1 = time.thread_time()
        t_plant = plant.move_to(pr, u_new - u, ctrl)
        c2 = time.thread_time()
        ctrl.move_to(pr, u_new)
        c3 = time.thread_time()
        u = u_new
        tip = plant.tip()
        t = ctrl.timing
        rows.append({"step": k, "goal": goal.copy(), "tip": tip, "inputs": u.copy(),
                     "error": float(np.linalg.norm(tip - goal)),
                     "t_law": t_law, "t_plant": t_plant, **t, **plant.timing,
                     "t_ctrl": t_law + sum(t.values()),
                     "cpu_ctrl": (c1 - c0) + (c3 - c2), "cpu_plant": c2 - c1,
                     "plant_iterations": plant.iterations, "plant_method": plant.rep.status,
                     "plant_stable": bool(plant.rep.stable),
                     "ctrl_tube_iterations": ctrl.iterations[0], "ctrl_chain_iterations": ctrl.iterations[1]})
    plant.finish()
    ctrl.finish()
    return {"rows": rows, "plant": plant, "ctrl": ctrl, "path": path}


def summary(name: str, r: dict) -> dict:
    rows = r["rows"][1:]  # the first step builds the Newton functions
    mean = {k: float(np.mean([row[k] for row in rows])) for k in
            ("t_law", "ctrl_solve", "ctrl_stability", "ctrl_jacobian", "t_ctrl", "t_plant",
             "plant_solve", "plant_stability", "cpu_ctrl", "cpu_plant", "plant_iterations", "ctrl_tube_iterations",
             "ctrl_chain_iterations")}
    err = np.array([row["error"] for row in r["rows"]])
    plant, ctrl = r["plant"], r["ctrl"]
    return {
        "path": name, "steps": len(r["rows"]),
        "tracking_error_mean_m": float(err.mean()), "tracking_error_max_m": float(err.max()),
        "tracking_error_last_m": float(err[-1]),
        "controller_seconds_per_step": mean["t_ctrl"],
        "controller_steps_per_second": 1.0 / mean["t_ctrl"],
        "controller_breakdown_seconds": {k: mean[k] for k in ("t_law", "ctrl_solve", "ctrl_stability",
                                                              "ctrl_jacobian")},
        "plant_seconds_per_step": mean["t_plant"],
        "plant_breakdown_seconds": {k: mean[k] for k in ("plant_solve", "plant_stability")},
        "loop_steps_per_second": 1.0 / (mean["t_ctrl"] + mean["t_plant"]),
        "cpu_seconds_per_step": {"controller": mean["cpu_ctrl"], "plant": mean["cpu_plant"]},
        "plant_iterations_mean": mean["plant_iterations"],
        "controller_tube_iterations_mean": mean["ctrl_tube_iterations"],
        "controller_chain_iterations_mean": mean["ctrl_chain_iterations"],
        "plant_stable_every_step": plant.stable_steps == len(r["rows"]),
        "controller_stable": ctrl.stable,
        "fallbacks": {"plant": plant.fallbacks, "controller": ctrl.fallbacks},
        "plant_newton_declined_steps": plant.newton_declined,
        "discretisation_error_m": {"plant": plant.discretisation, "controller": ctrl.discretisation},
        "final_inputs": dict(zip([f"{n} [{u}]" for n, u in zip(NAMES, UNITS, strict=True)],
                                 map(float, r["rows"][-1]["inputs"]), strict=True)),
        "final_plant_tip_m": [float(v) for v in r["rows"][-1]["tip"]],
    }


def paths(start: np.ndarray, steps: int) -> dict[str, np.ndarray]:
    """The circle (10 mm diameter, front plane x-y, through the start) and the 10 mm line along y (m)."""
    th = np.linspace(0, 2 * np.pi, steps + 1)[1:]
    circle = start + 5e-3 * np.stack([np.cos(th) - 1, np.sin(th), 0 * th], 1)
    line = start + np.stack([0 * th, np.linspace(0, 10e-3, steps), 0 * th], 1)
    return {"circle": circle, "line": line}


def write_csv(path: Path, results: dict) -> None:
    cols = (["path", "step"] + [f"goal_{c} [m]" for c in "xyz"] + [f"tip_{c} [m]" for c in "xyz"]
            + [f"{n} [{u}]" for n, u in zip(NAMES, UNITS, strict=True)]
            + ["error [m]", "controller [s]", "controller_solve [s]", "controller_stability [s]",
               "controller_jacobian [s]", "plant [s]", "plant_solve [s]", "plant_stability [s]", "plant_method",
               "plant_iterations", "plant_stable",
               "controller_tube_newton_steps", "controller_chain_newton_or_ipopt_iterations"])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for name, r in results.items():
            for row in r["rows"]:
                w.writerow([name, row["step"], *row["goal"], *row["tip"], *row["inputs"], row["error"],
                            row["t_ctrl"], row["ctrl_solve"], row["ctrl_stability"], row["ctrl_jacobian"],
                            row["t_plant"], row["plant_solve"], row["plant_stability"], row["plant_method"],
                            row["plant_iterations"], int(row["plant_stable"]),
                            row["ctrl_tube_iterations"], row["ctrl_chain_iterations"]])


def plot(results: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 4, figsize=(17, 7.5))
    for row, (name, r) in enumerate(results.items()):
        path = r["path"]
        tips = np.array([x["tip"] for x in r["rows"]])
        inputs = np.array([x["inputs"] for x in r["rows"]])
        a = ax[row, 0]
        a.plot(path[:, 0] * 1e3, path[:, 1] * 1e3, "k--", label="goal")
        a.plot(tips[:, 0] * 1e3, tips[:, 1] * 1e3, "o-", ms=3, label="plant (coupled)")
        both = np.vstack([path, tips])[:, :2] * 1e3
        centre, half = 0.5 * (both.max(0) + both.min(0)), 0.5 * np.ptp(both, axis=0).max() + 0.6
        a.set(xlabel="x [mm]", ylabel="y [mm]", title=f"{name}: front plane", aspect="equal",
              xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half))
        a.legend(fontsize=8)
        ax[row, 1].plot([x["error"] * 1e3 for x in r["rows"]], "o-", ms=3)
        ax[row, 1].set(xlabel="step", ylabel="|tip - goal| [mm]", title="tracking error (plant tip)", ylim=(0, None))
        for k, (nm, unit) in enumerate(zip(NAMES, UNITS, strict=True)):
            v = inputs[:, k]
            ax[row, 2].plot((v - v[0]) / (np.ptp(v) or 1), label=f"{nm} ({np.ptp(v):.3g} {unit} range)")
        ax[row, 2].set(xlabel="step", ylabel="input, normalised change", title="inputs")
        ax[row, 2].legend(fontsize=7)
        a = ax[row, 3]
        steps = np.arange(len(r["rows"]))
        parts = [("ctrl_solve", "controller: warm solve"), ("ctrl_stability", "controller: stability"),
                 ("ctrl_jacobian", "controller: Jacobian"), ("plant_solve", "plant: warm solve"),
                 ("plant_stability", "plant: stability")]
        bottom = np.zeros(len(steps))
        for key, label in parts:
            v = np.array([x[key] for x in r["rows"]]) * 1e3
            a.bar(steps, v, bottom=bottom, label=label, width=0.8)
            bottom += v
        a.axhline(10.0, color="k", lw=0.8, ls=":", label="10 ms (100 steps/s)")
        a.set(xlabel="step", ylabel="time [ms]",
              title=f"time per step, wall clock\n(load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)",
              ylim=(0, np.percentile(bottom, 90) * 1.3))
        a.legend(fontsize=7)
    fig.suptitle("resolved-rate control: sequential-model Jacobian (controller), coupled-model plant")
    fig.tight_layout()
    fig.savefig(out, dpi=100)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--out", default="docs/control_demo.png", help="the figure")
    ap.add_argument("--data", default="docs", help="directory for control_demo.json and control_demo.csv")
    ap.add_argument("--no-predictor", action="store_true",
                    help="the controller's warm steps from the last solution, not x + dx dw")
    ap.add_argument("--no-newton", action="store_true",
                    help="the controller's tube and chain by IPOPT warm, not Newton")
    ap.add_argument("--plant-predictor", action="store_true",
                    help="the plant's warm solves from x + dx dw (the controller's dx)")
    ap.add_argument("--plant-ipopt", action="store_true",
                    help="the plant's warm solves by IPOPT alone, not Newton first")
    ap.add_argument("--plain-ipopt", action="store_true",
                    help="the plant's warm solves without sensitivity.STEP_IPOPT")
    ap.add_argument("--stability-every", type=int, default=1,
                    help="judge the controller's equilibrium every N steps (0: only at the start)")
    args = ap.parse_args()
    if args.steps < 2:
        ap.error(f"--steps {args.steps}: at least 2 steps per path")
    if args.stability_every < 0:
        ap.error(f"--stability-every {args.stability_every}: 0 (only at the start) or a positive step count")
    problem = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 3.924})
    start = hc.forward(problem, model="coupled").tip
    results, summaries = {}, []
    for name, path in paths(np.asarray(start), args.steps).items():
        r = run(path, problem, predictor=not args.no_predictor, newton=not args.no_newton,
                stability_every=args.stability_every, plant_predictor=args.plant_predictor,
                step_options=not args.plain_ipopt, plant_newton=not args.plant_ipopt)
        results[name] = r
        s = summary(name, r)
        summaries.append(s)
        b = s["controller_breakdown_seconds"]
        print(f"{name}: tracking error mean {s['tracking_error_mean_m'] * 1e3:.3f} mm, max "
              f"{s['tracking_error_max_m'] * 1e3:.3f} mm, last {s['tracking_error_last_m'] * 1e3:.3f} mm; "
              f"controller {s['controller_seconds_per_step'] * 1e3:.2f} ms/step = "
              f"{s['controller_steps_per_second']:.0f} steps/s (solve {b['ctrl_solve'] * 1e3:.2f}, stability "
              f"{b['ctrl_stability'] * 1e3:.2f}, Jacobian {b['ctrl_jacobian'] * 1e3:.2f} ms; tube Newton "
              f"{s['controller_tube_iterations_mean']:.1f}, chain Newton {s['controller_chain_iterations_mean']:.1f} "
              f"iterations); plant {s['plant_seconds_per_step'] * 1e3:.2f} ms/step (solve "
              f"{s['plant_breakdown_seconds']['plant_solve'] * 1e3:.2f}, stability "
              f"{s['plant_breakdown_seconds']['plant_stability'] * 1e3:.2f} ms) "
              f"({s['plant_iterations_mean']:.1f} Newton / IPOPT iterations, Newton declined "
              f"{s['plant_newton_declined_steps']} times); loop "
              f"{s['loop_steps_per_second']:.0f} steps/s; CPU time controller "
              f"{s['cpu_seconds_per_step']['controller'] * 1e3:.2f} ms, plant "
              f"{s['cpu_seconds_per_step']['plant'] * 1e3:.2f} ms per step; fallbacks {s['fallbacks']}")
    plot(results, args.out)
    print(f"wrote {args.out}")
    if args.data:
        d = Path(args.data)
        d.mkdir(parents=True, exist_ok=True)
        meta = {"units": {"length": "m", "time": "s", "inputs": dict(zip(NAMES, UNITS, strict=True)),
                          "clocks": "*_seconds_per_step and *_breakdown_seconds: wall clock; "
                                    "cpu_seconds_per_step: this thread's CPU time; means over steps 1.."},
                "damping": 1e-3, "controller_predictor": not args.no_predictor,
                "controller_newton": not args.no_newton, "plant_predictor": args.plant_predictor,
                "plant_newton": not args.plant_ipopt, "plant_step_ipopt_options": not args.plain_ipopt,
                "stability_every": args.stability_every,
                "load_average_1min": os.getloadavg()[0], "cpu_count": os.cpu_count(),
                "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "paths": summaries}
        (d / "control_demo.json").write_text(json.dumps(meta, indent=1))
        write_csv(d / "control_demo.csv", results)
        print(f"wrote {d / 'control_demo.json'} and {d / 'control_demo.csv'}")


if __name__ == "__main__":
    main()
