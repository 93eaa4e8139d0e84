"""Closed-loop resolved-rate control of the distal ball (issue 13), with model mismatch on purpose.

Plant: the coupled model (the chain loads the tube), solved warm at each step. Controller: the
sequential model's tip Jacobian d tip / d (tension, base rotation, insertion) at the commanded
inputs (a warm sequential solve + the KKT sensitivity, `hybrid_casadi.sensitivity`), damped
least squares towards the next waypoint:

    du = J^T (J J^T + lambda^2 I)^{-1} (x_goal(k + 1) - x_plant(k))

Paths: a circle of 10 mm diameter in the front plane (x-y) around the start tip, then a 10 mm
line along y. Writes docs/control_demo.png and prints the tracking errors and the loop rate.

    PYTHONPATH=. python scripts/control_demo.py [--steps 40] [--out docs/control_demo.png]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import hybrid_casadi as hc  # noqa: E402
from hybrid_casadi import sensitivity as S  # noqa: E402
from hybrid_casadi.statics import solve_forward  # noqa: E402

NAMES = ["tube.tendons.0.tension", "tube.base_rotation", "insertion"]


class Model:
    """One model solved warm along a path (raw warm IPOPT re-solves of the same NLP)."""

    def __init__(self, problem, model):
        self.model = model
        self.fm, self.rep, p, self.nodes_s = solve_forward(problem, model, refine=False)

    def solve(self, problem):
        p = self.fm.parameters(problem, self.nodes_s)
        rep = self.fm.nlp.solve(self.rep.x, p, lam_g0=self.rep.lam_g, lam_x0=self.rep.lam_x)
        if not rep.success:  # fall back to the full cold sequence
            self.fm, rep, p, self.nodes_s = solve_forward(problem, self.model, refine=False)
        self.rep, self.p = rep, p
        return rep

    def tip(self):
        return np.asarray(S._functions(self.fm).out(self.rep.x, self.p)[0]).ravel()[:3]

    def jacobian(self, problem):
        return S.sensitivity_at(problem, self.fm, self.rep.x, self.p, self.rep.lam_g, NAMES).matrix[:3]


def run(path: np.ndarray, problem, damping: float = 1e-3) -> dict:
    plant, ctrl = Model(problem, "coupled"), Model(problem, "sequential")
    u = np.array([S.value_of(problem, n) for n in NAMES])
    tips, inputs, errors, t_ctrl, t_plant = [], [], [], [], []
    pr = problem
    plant.solve(pr)
    for goal in path:
        x = plant.tip()
        t0 = time.perf_counter()
        ctrl.solve(pr)
        J = ctrl.jacobian(pr)
        du = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), goal - x)
        t_ctrl.append(time.perf_counter() - t0)
        u = u + du
        u[0] = max(u[0], 0.0)  # a tendon only pulls
        pr = S.with_parameters(problem, dict(zip(NAMES, u, strict=True)))
        t0 = time.perf_counter()
        plant.solve(pr)
        t_plant.append(time.perf_counter() - t0)
        tips.append(plant.tip())
        inputs.append(u.copy())
        errors.append(float(np.linalg.norm(tips[-1] - goal)))
    return {"tips": np.array(tips), "inputs": np.array(inputs), "errors": np.array(errors),
            "t_ctrl": np.array(t_ctrl), "t_plant": np.array(t_plant)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--out", default="docs/control_demo.png")
    args = ap.parse_args()
    problem = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 3.924})
    start = hc.forward(problem, model="coupled").tip
    th = np.linspace(0, 2 * np.pi, args.steps + 1)[1:]
    circle = start + 5e-3 * np.stack([np.cos(th) - 1, np.sin(th), 0 * th], 1)
    line = start + np.stack([0 * th, np.linspace(0, 10e-3, args.steps), 0 * th], 1)
    results = {}
    for name, path in (("circle", circle), ("line", line)):
        r = run(path, problem)
        results[name] = (path, r)
        per = r["t_ctrl"][1:].mean() if len(r["t_ctrl"]) > 1 else r["t_ctrl"].mean()
        print(f"{name}: tracking error mean {r['errors'].mean() * 1e3:.3f} mm, max {r['errors'].max() * 1e3:.3f} mm, "
              f"last {r['errors'][-1] * 1e3:.3f} mm; controller (sequential warm solve + Jacobian) "
              f"{per * 1e3:.1f} ms/step = {1 / per:.1f} steps/s; plant (coupled warm solve) "
              f"{r['t_plant'][1:].mean() * 1e3:.1f} ms/step; loop {1 / (per + r['t_plant'][1:].mean()):.1f} steps/s")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 3, figsize=(13, 7))
    for row, (name, (path, r)) in enumerate(results.items()):
        ax[row, 0].plot(path[:, 0] * 1e3, path[:, 1] * 1e3, "k--", label="goal")
        ax[row, 0].plot(r["tips"][:, 0] * 1e3, r["tips"][:, 1] * 1e3, "o-", ms=3, label="plant (coupled)")
        ax[row, 0].set(xlabel="x [mm]", ylabel="y [mm]", title=f"{name}: front plane", aspect="equal")
        ax[row, 0].legend(fontsize=8)
        ax[row, 1].semilogy(r["errors"] * 1e3)
        ax[row, 1].set(xlabel="step", ylabel="|tip - goal| [mm]", title="tracking error")
        for k, (nm, unit) in enumerate(zip(NAMES, ("N", "rad", "m"), strict=True)):
            v = r["inputs"][:, k]
            ax[row, 2].plot((v - v[0]) / (np.ptp(v) or 1), label=f"{nm} ({np.ptp(v):.3g} {unit} range)")
        ax[row, 2].set(xlabel="step", ylabel="input, normalised change", title="inputs")
        ax[row, 2].legend(fontsize=7)
    fig.suptitle("resolved-rate control: sequential-model Jacobian, coupled-model plant")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
