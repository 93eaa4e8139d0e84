"""Probe: IPOPT (MUMPS) against Fatrop on one stagewise rod NLP, warm along a circle of goals.

Not the package's NLP. `hybrid_casadi/nlp.py` orders its unknowns by kind, which CasADi's
Fatrop interface cannot take (docs/performance.md, 'Fatrop'); before a stagewise rewrite of
`nlp.py` and `ik.py` this measures what Fatrop's stage-by-stage factorisation buys on an NLP
of the same kind and size, written stagewise: a Cosserat rod (inextensible, unshearable,
Rucker & Webster 2011 without tendons; the paper robot's tube, 100 mm, gravity along -y)
shot interval by interval with RK4, the state per node y = (p, q, n, m, F) (position m,
unit quaternion, internal force N, internal moment N m, and the tip force F, an input carried
as a constant state, as the IK's inputs would be), the base pose fixed, n(L) = F, m(L) = 0,
and the goal a stiff penalty on the tip position with a small regularisation of F (an IK of
the tip force). Each solver takes a cold solve at the first goal, then warm steps (the last
solution and multipliers) along 24 goals on a circle of 10 mm radius; reported per solver:
the warm median (ms), the median iterations, the time per iteration and the part of it spent
outside the NLP's functions (the solver's own linear algebra and logic: each solve's wall
time less CasADi's `t_wall_nlp_*` statistics), and the largest difference of the two
solvers' solutions.

    PYTHONPATH=. python scripts/probe_fatrop.py [--stages 10 40 80] [--substeps 1]
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

LENGTH = 0.1  # m
RADIUS = 0.0007  # m, a solid rod of the tube's outer radius
YOUNG = 50e9  # Pa
DENSITY = 2000.0  # kg/m^3
NY = 16  # p(3), q(4), n(3), m(3), F(3)


def _rod_rhs(y: ca.SX) -> ca.SX:
    """d y / d s of the rod (Rucker & Webster 2011, eqs. 1-4, v = e3, u = K^-1 R^T m)."""
    inertia = np.pi * RADIUS**4 / 4
    stiffness = np.diag([YOUNG * inertia, YOUNG * inertia, YOUNG / 2.6 * 2 * inertia])
    weight = np.array([0.0, -9.81 * DENSITY * np.pi * RADIUS**2, 0.0])  # N/m
    q, n, m = y[3:7], y[7:10], y[10:13]
    w, x, yq, z = q[0], q[1], q[2], q[3]
    rot = ca.vertcat(ca.horzcat(1 - 2 * (yq * yq + z * z), 2 * (x * yq - w * z), 2 * (x * z + w * yq)),
                     ca.horzcat(2 * (x * yq + w * z), 1 - 2 * (x * x + z * z), 2 * (yq * z - w * x)),
                     ca.horzcat(2 * (x * z - w * yq), 2 * (yq * z + w * x), 1 - 2 * (x * x + yq * yq)))
    u = ca.mtimes(np.linalg.inv(stiffness), ca.mtimes(rot.T, m))
    dp = rot[:, 2]
    omega = ca.vertcat(ca.horzcat(0, -u[0], -u[1], -u[2]), ca.horzcat(u[0], 0, u[2], -u[1]),
                       ca.horzcat(u[1], -u[2], 0, u[0]), ca.horzcat(u[2], u[1], -u[0], 0))
    return ca.vertcat(dp, 0.5 * ca.mtimes(omega, q), -weight, -ca.cross(dp, n), ca.DM.zeros(3))


def stagewise_nlp(stages: int, substeps: int) -> tuple[dict, list[bool]]:
    """The NLP (unknowns and rows stage by stage, as Fatrop's structure detection needs) and
    the equality flag of every row."""
    ys = ca.SX.sym("y", NY)
    h = LENGTH / stages / substeps
    yk = ys
    for _ in range(substeps):
        k1 = _rod_rhs(yk)
        k2 = _rod_rhs(yk + h / 2 * k1)
        k3 = _rod_rhs(yk + h / 2 * k2)
        k4 = _rod_rhs(yk + h * k3)
        yk = yk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function("step", [ys], [yk])
    goal = ca.SX.sym("goal", 3)
    y = [ca.SX.sym(f"y{k}", NY) for k in range(stages + 1)]
    rows = [y[0][0:7] - ca.DM([0, 0, 0, 1, 0, 0, 0])]  # the base pose
    rows += [y[k + 1] - step(y[k]) for k in range(stages)]  # gap closing, stage k to k + 1
    rows += [y[stages][7:10] - y[stages][13:16], y[stages][10:13]]  # n(L) = F, m(L) = 0
    g = ca.vertcat(*rows)
    f = 1e4 * ca.sumsqr(y[stages][0:3] - goal) + 1e-2 * ca.sumsqr(y[stages][13:16])
    return {"x": ca.vertcat(*y), "p": goal, "f": f, "g": g}, [True] * int(g.numel())


def warm_circle(solver, x0: np.ndarray, goals: list[np.ndarray]) -> dict:
    """A cold solve at goals[0], then warm steps along the rest: timings and the last solution."""
    sol = solver(x0=x0, p=goals[0], lbg=0, ubg=0)
    x, lam = np.array(sol["x"]).ravel(), np.array(sol["lam_g"]).ravel()
    wall, iters, own, ok = [], [], [], True
    for goal in goals[1:]:
        t0 = time.perf_counter()
        sol = solver(x0=x, lam_g0=lam, p=goal, lbg=0, ubg=0)
        wall.append(time.perf_counter() - t0)
        st = solver.stats()
        iters.append(st["iter_count"])
        evaluations = sum(v for k, v in st.items() if k.startswith("t_wall_nlp"))
        own.append((wall[-1] - evaluations) / max(st["iter_count"], 1))
        ok &= bool(st["success"])
        x, lam = np.array(sol["x"]).ravel(), np.array(sol["lam_g"]).ravel()
    return {"median_ms": 1e3 * float(np.median(wall)), "iterations": float(np.median(iters)),
            "ms_per_iteration": 1e3 * sum(wall) / max(sum(iters), 1),
            "own_ms_per_iteration": 1e3 * float(np.median(own)), "all_converged": ok, "x": x}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stages", type=int, nargs="+", default=[10, 40, 80], help="shooting intervals")
    ap.add_argument("--substeps", type=int, default=1, help="RK4 steps per interval")
    args = ap.parse_args(argv)
    goals = [np.array([0.01 * np.cos(a), 0.01 * np.sin(a), 0.099]) for a in np.linspace(0, 2 * np.pi, 25)[:-1]]
    for stages in args.stages:
        nlp, equality = stagewise_nlp(stages, args.substeps)
        x0 = np.zeros((stages + 1, NY))
        x0[:, 2], x0[:, 3] = np.linspace(0, LENGTH, stages + 1), 1.0
        solvers = {
            "ipopt": ca.nlpsol("ipopt", "ipopt", nlp, {
                "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-7, "ipopt.warm_start_bound_push": 1e-9}),
            # CasADi 3.8's Fatrop interface has no warm_start_init_point option
            "fatrop": ca.nlpsol("fatrop", "fatrop", nlp, {
                "print_time": False, "structure_detection": "auto", "equality": equality,
                "fatrop.print_level": 0, "fatrop.tol": 1e-10, "fatrop.mu_init": 1e-7}),
        }
        n_x, n_g = int(nlp["x"].numel()), int(nlp["g"].numel())
        out = {name: warm_circle(s, x0.ravel(), goals) for name, s in solvers.items()}
        for name, r in out.items():
            print(f"{name:6s} {stages:3d} stages ({n_x} unknowns, {n_g} rows): warm median {r['median_ms']:.1f} ms, "
                  f"{r['iterations']:.0f} iterations, {r['ms_per_iteration']:.2f} ms an iteration, "
                  f"{r['own_ms_per_iteration']:.2f} ms of it outside the NLP functions; "
                  f"all converged: {r['all_converged']}")
        diff = float(np.max(np.abs(out["ipopt"]["x"] - out["fatrop"]["x"])))
        print(f"       largest difference of the two solutions: {diff:.1e}")


if __name__ == "__main__":
    main()
