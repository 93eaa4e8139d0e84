"""Probe: the sequential IK on a tabulated tube, warm along a direction circle (docs/performance.md,
'The sequential IK on a tabulated tube').

In the sequential model the chain cannot load the tube, so the tube's node states are a
function of the tendon tension and the base rotation alone (gravity is not along the axis),
and the insertion only translates them. The package's IK NLP (`hybrid_casadi.ik.IKModel`)
carries that equilibrium as constraints (1080 of its 1266 KKT rows at 10 intervals). This
probe builds the package's IK NLP for `problems/dexterity.toml` (exact field, 10 intervals,
every input free but the extension, which the package's own circle search picks at the first
direction), drops the tube's rows and replaces its node states by a surrogate: the tube alone
on the IK's grid, solved in the base frame on a (tension, rotation) grid, and either
interpolated by cubic B-splines (CasADi `interpolant`) or, with ``--poly D_TAU D_PHI``, fitted
by Chebyshev polynomials of the tension times a Fourier series of the rotation (least squares
on Chebyshev points; its error checked at points between the samples); rotated about z by
the rotation and moved by the insertion. The fit is substituted into the rows, or with
``--lifted`` the node states stay unknowns tied to it by rows X - S = 0 (then the warm steps'
lean Hessian leaves out the field's curvature only, as in the package's NLP). The outer NLP
keeps everything else of the IK (the chain's equilibrium rows, the goal objective, the
proximal term, the magnet's region and keep-outs, the lean Hessian of the warm steps).

From the package IK's solution at the first direction, each next direction of the
24-direction front circle at (25, 0, 110) mm is one warm continuation step
(`ik._direction_path`, no cold fallback) of the package's NLP and of the surrogate one, from
their own previous solutions; the circle is walked twice and the second pass timed (the
first builds the solvers). Each surrogate solution is checked by the package's forward
re-solve of its inputs (the round trip: tip within 0.1 mm and 0.5 deg, stable). Reported: the
table's cost, the fit's error, per NLP the IPOPT solves, iterations and time an iteration,
the warm steps' median and rate, one evaluation of the constraint Jacobian and of the lean
Hessian, and the round trips.

    PYTHONPATH=. python scripts/probe_tube_surrogate.py [--tensions 25] [--rotations 24]
        [--poly 16 4] [--lifted] [--own-start] [--directions 24] [--no-exact-retry] [--verbose]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np

from hybrid_casadi import dexterity_search as ds
from hybrid_casadi import ik as ikmod
from hybrid_casadi import tube_fit
from hybrid_casadi.nlp import HybridStructure, structure_for
from hybrid_casadi.problem import load_problem
from hybrid_casadi.rotations import quat_mul, quat_to_rot, rot_z_np
from hybrid_casadi.solve import CompiledNLP, ipopt_options
from hybrid_casadi.statics import _solve_tube_alone, forward_result, get_model

ROOT = Path(__file__).resolve().parents[1]
FREE = "tension,rotation,magnet-direction,magnet-position,insertion"
TARGET = np.array([0.025, 0.0, 0.110])


def tube_table(problem, tensions, rotations):
    """Tube node states 1..n in the base frame (p / L, q) on the IK's grid, (len(tensions), len(rotations), 7 n)."""
    L = problem.tube.length
    at_origin = replace(problem, tube=replace(problem.tube, base_position=(0.0, 0.0, 0.0)))
    # the tube alone on the IK's grid (the sequential model's: the ball stations are nodes); the
    # grid does not depend on the tension or the rotation
    structure, nodes_s = structure_for(at_origin, "sequential")
    opts = problem.solver
    tube_fm = get_model(HybridStructure(structure.tube, "tube"), opts.tolerance, opts.max_iterations)
    out = None
    for a, phi in enumerate(rotations):
        for k, tau in enumerate(tensions):
            prob = ikmod.with_inputs(at_origin, [float(tau)], float(phi), np.asarray(problem.magnet.direction, float))
            rep, p = _solve_tube_alone(prob, tube_fm, nodes_s, True)
            assert rep.success, (tau, phi, rep.status)
            ev = tube_fm.evaluate(rep.x, p)
            node_p, node_q = ev["node_p"][:, 1:], ev["node_q"][:, 1:]
            qz_inv = np.array([math.cos(phi / 2), 0.0, 0.0, -math.sin(phi / 2)])
            loc_p = rot_z_np(-phi) @ node_p / L
            loc_q = np.stack([np.asarray(quat_mul(qz_inv, node_q[:, j])).ravel() for j in range(node_q.shape[1])],
                             axis=1)
            if out is None:
                out = np.zeros((len(tensions), len(rotations), 7 * node_p.shape[1]))
            out[k, a] = np.concatenate([loc_p, loc_q]).T.ravel()  # node by node (p/L, q)
    return out


def polynomial_fit(table, tensions, turn, tmax, d_tau, d_phi):
    """Least-squares coefficients (basis, outputs) of the table in `tube_fit.basis`."""
    rows = [np.array(tube_fit.basis(t, ph, tmax, (d_tau, d_phi)), float) for t in tensions for ph in turn]
    A = np.array(rows)
    Y = table.reshape(len(tensions) * len(turn), -1)
    coef, *_ = np.linalg.lstsq(A, Y, rcond=None)
    return coef


def surrogate_nlp(ikm, table, tensions, rotations, poly=None, lifted=False):
    """The package IK NLP with the tube's rows dropped and its node states replaced by the table
    (B-splines), or by ``poly`` = (coefficients, tmax, d_tau, d_phi) of `polynomial_fit`; ``lifted``:
    the node states stay unknowns with rows X - S = 0 (so the lean Hessian leaves out the field's
    curvature only, as in the package's NLP, and keeps the fit's)."""
    d = ikm.nlp._nlp
    x, p, f, g = d["x"], d["p"], d["f"], d["g"]
    var = ikm.var
    n = ikm.structure.hybrid.tube.intervals
    tau = x[var.slice("ik_tension")][0]
    phi = x[var.slice("ik_phi")][0]
    ins = x[var.slice("ik_insertion")][0]
    if poly is None:
        # CasADi: the outputs innermost, then the first grid dimension, then the second
        flat = np.transpose(table, (1, 0, 2)).reshape(-1)
        spline = ca.interpolant("tube_table", "bspline", [list(tensions), list(rotations)], flat)
        k, a = len(tensions) // 3, len(rotations) // 2
        check = np.asarray(spline(ca.DM([tensions[k], rotations[a]]))).ravel()
        assert np.abs(check - table[k, a]).max() < 1e-12, np.abs(check - table[k, a]).max()
        local = spline(ca.vertcat(tau, phi))
    else:
        coef, tmax, d_tau, d_phi = poly
        local = ca.mtimes(ca.DM(coef.T), ca.vertcat(*tube_fit.basis(tau, phi, tmax, (d_tau, d_phi), ca)))
    base_p = p[ikm.par.slice("ik_base_position")]
    qz = ca.vertcat(ca.cos(phi / 2), 0, 0, ca.sin(phi / 2))
    Rz = quat_to_rot(qz)
    states = []
    for j in range(n):
        lp, lq = local[7 * j:7 * j + 3], local[7 * j + 3:7 * j + 7]
        states.append(ca.vertcat(base_p + ca.vertcat(0, 0, ins) + ca.mtimes(Rz, lp), quat_mul(qz, lq)))
    X = x[var.slice("tube_X")]
    sub = ca.vertcat(*states)
    # the rows to keep: all but the tube's kinematics and the tube's stationarity
    nc = ikm.mech.tube.constraints.numel()
    neq = ca.vertcat(*ikm.mech.eq).numel()
    ny = ikm.mech.tube_vector().numel()
    keep = np.r_[nc:nc + neq, nc + neq + ny:g.numel()]
    if lifted:  # the node states stay unknowns, tied to the fit by rows X - S(tau, phi, ins) = 0
        outer = [b for b in var.blocks if (not b.startswith("tube_") or b == "tube_X") and b != "ik_lambda_tube"]
        g2 = ca.vertcat(X - sub, g[keep.tolist()])
        f2 = f
        lbg = np.concatenate([np.zeros(X.numel()), ikm.nlp.lbg[keep]])
        ubg = np.concatenate([np.zeros(X.numel()), ikm.nlp.ubg[keep]])
    else:
        outer = [b for b in var.blocks if not b.startswith("tube_") and b != "ik_lambda_tube"]
        g2 = ca.substitute(g[keep.tolist()], X, sub)
        f2 = ca.substitute(f, X, sub)
        lbg, ubg = ikm.nlp.lbg[keep], ikm.nlp.ubg[keep]
    x2 = ca.vertcat(*[x[var.slice(b)] for b in outer])
    assert not ca.depends_on(g2, ca.vertcat(*[x[var.slice(b)] for b in var.blocks if b not in outer]))
    mdir = x[var.slice("ik_magnet_direction")]
    n_eq = int(np.sum(ubg == lbg))
    field = np.unique(np.asarray(ca.jacobian_sparsity(g2[:n_eq], mdir).row(), dtype=int))
    nlp = CompiledNLP(x2, p, f2, g2, lbg, ubg, ipopt_options(1e-10, 300), warm_max_iter=ikmod.PATH_MAX_ITER,
                      lean_rows=field)
    index = np.concatenate([np.arange(var.size)[var.slice(b)] for b in outer])
    return nlp, index, keep, ca.Function("surrogate_states", [x, p], [sub])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tensions", type=int, default=25)
    ap.add_argument("--rotations", type=int, default=24, help="grid points over one turn (periodic)")
    ap.add_argument("--directions", type=int, default=24)
    ap.add_argument("--verbose", action="store_true")
    ap.add_argument("--no-exact-retry", action="store_true",
                    help="no retry of a failed lean step with the exact Hessian (`ik.EXACT_RETRY`), both NLPs")
    ap.add_argument("--lifted", action="store_true", help="the node states as unknowns tied to the fit by rows")
    ap.add_argument("--own-start", action="store_true",
                    help="start the surrogate's path from its own solution at the first direction (solved warm "
                         "from the package's point) instead of the package's point itself")
    ap.add_argument("--poly", type=int, nargs=2, metavar=("D_TAU", "D_PHI"),
                    help="a Chebyshev x Fourier fit of these degrees instead of B-splines")
    args = ap.parse_args()
    problem = load_problem(ROOT / "problems" / "dexterity.toml", ['magnet.field="exact"', "solver.nodes=10"])
    if args.no_exact_retry:
        ikmod.EXACT_RETRY = False
    angles = [2 * math.pi * k / args.directions for k in range(args.directions)]
    dirs = [ds.direction_of("front", a) for a in angles]
    # the start: the package's own circle search (every input free) at direction 0, its
    # extension kept, then the IK of this probe's free inputs from that pose
    t0 = time.perf_counter()
    entries = ds.solve_circle(problem, TARGET, "front", args.directions, "sequential", FREE + ",extension")
    met = sum(e["status"] == "solved" for e in entries)
    hint = ds.seed_hint(problem, entries[0])
    problem = ikmod.with_inputs(problem, hint["tensions"], hint["phi"], hint["magnet_direction"],
                                hint["magnet_position"], extended_balls=hint["extended_balls"])
    ikm, rep0, inputs0, p0, nodes_s, _ = ikmod.solve_ik(problem, TARGET, dirs[0], "sequential", free=FREE,
                                                        hint=hint)
    state = "converged" if ikmod.converged_point(rep0) else "FAILED"
    print(f"package circle search: {met}/{args.directions} met in {time.perf_counter() - t0:.1f} s; "
          f"direction 0 with {hint['extended_balls']} balls: IK {state}, "
          f"tension {inputs0['tensions']}, phi {inputs0['phi']:.3f}")
    lbx, ubx = ikm.bounds(problem, TARGET, ikmod.parse_free(FREE, False))
    tmax = problem.ik.max_tension
    if args.poly:  # Chebyshev points in the tension
        tensions = tube_fit.chebyshev_points(args.tensions, tmax)
    else:
        tensions = np.linspace(0.0, tmax, args.tensions)
    phi0 = float(inputs0["phi"])
    M = args.rotations
    turn = phi0 + 2 * math.pi * np.arange(M) / M  # one turn from the start
    t0 = time.perf_counter()
    period = tube_table(problem, tensions, turn)
    t_table = time.perf_counter() - t0
    print(f"table: {args.tensions} x {M} tube solves in {t_table:.1f} s")
    # the shape is 2 pi-periodic in the rotation: copies cover phi0 -+ 2 pi and a margin
    ks = np.arange(-M - 3, M + 4)
    rotations = phi0 + 2 * math.pi * ks / M
    table = period[:, ks % M, :]
    poly = None
    if args.poly:
        coef = polynomial_fit(period, tensions, turn, tmax, *args.poly)
        # the fit's error at points between the samples (mid-tensions, mid-rotations)
        mid_t = 0.5 * (tensions[:-1] + tensions[1:])[::4]
        mid_r = (turn + math.pi / M)[::6]
        probe = tube_table(problem, mid_t, mid_r)
        B = np.array([tube_fit.basis(t, ph, tmax, tuple(args.poly)) for t in mid_t for ph in mid_r])
        err = np.abs(B @ coef - probe.reshape(len(mid_t) * len(mid_r), -1)).max()
        print(f"Chebyshev x Fourier fit, degrees {args.poly}: {coef.shape[0]} basis functions; "
              f"largest error between the samples {err:.1e} (scaled by L: {err * problem.tube.length:.1e} m)")
        poly = (coef, tmax, *args.poly)
    t0 = time.perf_counter()
    snlp, index, keep, states = surrogate_nlp(ikm, table, tensions, rotations, poly, args.lifted)
    print(f"surrogate NLP: {snlp.nx} unknowns, {snlp.ng} rows (package: {ikm.nlp.nx}, {ikm.nlp.ng}); "
          f"built in {time.perf_counter() - t0:.1f} s")
    slbx, subx = lbx[index], ubx[index]
    slbx[0], subx[0] = 0.0, tmax  # tension within the table
    # the surrogate's start: the package's solution, its multipliers of the kept rows
    lam0 = np.concatenate([np.zeros(snlp.ng - keep.size), rep0.lam_g[keep]])  # the fit's rows (lifted) first
    srep = type(rep0)(x=rep0.x[index], lam_g=lam0, lam_x=rep0.lam_x[index], f=rep0.f, success=True,
                      status="start", iterations=0, seconds=0.0, max_violation=0.0)
    ig = ikm.par.slice("ik_goal_direction").start

    class Surrogate:  # what `ik._direction_path` needs of an IK model, for the surrogate NLP
        par, nlp = ikm.par, snlp

        @staticmethod
        def anchored(pp, xs, weight=ikmod.PROX_WEIGHT):
            xfull = np.array(rep0.x)
            xfull[index] = xs
            return ikm.anchored(pp, xfull, weight)

    solves = {"package": [0, 0, 0.0], "surrogate": [0, 0, 0.0]}  # solves, iterations, seconds

    def counted(name, nlp):
        real = nlp.solve

        def solve(*a, **k):
            t0 = time.perf_counter()
            rep = real(*a, **k)
            solves[name][0] += 1
            solves[name][1] += rep.iterations
            solves[name][2] += time.perf_counter() - t0
            return rep
        nlp.solve = solve

    if args.own_start:  # the surrogate's own solution at direction 0, from the mapped point
        own = snlp.solve(srep.x, ikm.anchored(p0, rep0.x), slbx, subx, lam_g0=srep.lam_g, lam_x0=srep.lam_x,
                         capped=False)
        print(f"surrogate's own start at direction 0: {own.status}, {own.iterations} iterations")
        if own.success:
            srep = own
    counted("package", ikm.nlp)
    counted("surrogate", snlp)
    for _ in range(2):  # the second pass is timed: the first builds the solvers
        pt, st_, it_p, it_s, trips = [], [], [], [], []
        solves.update({"package": [0, 0, 0.0], "surrogate": [0, 0, 0.0]})
        prep, srep_end = _circle(args, ikm, Surrogate, problem, p0, ig, dirs, (lbx, ubx), (slbx, subx), index,
                                 states, rep0, srep, (pt, st_, it_p, it_s, trips))
    srep = srep_end
    for name, (ns, ni, sec) in solves.items():
        print(f"{name}: {ns} IPOPT solves, {ni} iterations, {1e3 * sec / max(ni, 1):.2f} ms an iteration")
    xfull = np.array(prep.x)
    xfull[index] = srep.x
    pk = np.array(p0, float)
    pk[ig:ig + 3] = dirs[-1]
    _report(ikm, snlp, prep, srep, pk, xfull, pt, st_, it_p, it_s, trips)


def _circle(args, ikm, Surrogate, problem, p0, ig, dirs, bounds, surrogate_bounds, index, states,
            prep, srep, out):
    """One pass along the circle from (prep, srep), both NLPs step by step; the timings go to
    ``out`` = (package times, surrogate times, their iterations, round trips). Returns the last
    converged (package, surrogate) reports."""
    lbx, ubx = bounds
    slbx, subx = surrogate_bounds
    pt, st_, it_p, it_s, trips = out
    for k in range(1, args.directions):
        pk = np.array(p0, float)
        pk[ig:ig + 3] = dirs[k]
        # the package's warm continuation step (`ik._direction_path`: the lean Hessian, the exact
        # one on failure, halved steps; no cold fallback), then the surrogate's, the same way
        t0 = time.perf_counter()
        new = ikmod._direction_path(ikm, pk, lbx, ubx, prep, dirs[k - 1], dirs[k], cold_fallback=False)
        pt.append(time.perf_counter() - t0)
        it_p.append(new.iterations)
        if args.verbose:
            print(f"  step {k}: package {new.status} {new.iterations}", flush=True)
        if new.success:
            prep = new
        t0 = time.perf_counter()
        snew = ikmod._direction_path(Surrogate, pk, slbx, subx, srep, dirs[k - 1], dirs[k], cold_fallback=False)
        st_.append(time.perf_counter() - t0)
        it_s.append(snew.iterations)
        if args.verbose:
            xs = np.array(prep.x)
            xs[index] = srep.x if not snew.success else snew.x
            tab = np.asarray(states(prep.x, ikm.anchored(pk, prep.x))).ravel()
            exact = prep.x[ikm.var.slice("tube_X")]
            du = {b: np.round(xs[ikm.var.slice(b)] - prep.x[ikm.var.slice(b)], 5).tolist()
                  for b in ("ik_tension", "ik_phi", "ik_insertion", "ik_magnet_position")}
            print(f"  step {k}: surrogate {snew.status} {snew.iterations}; table error at the package's "
                  f"solution {np.abs(tab - exact).max():.1e} (scaled); inputs surrogate - package {du}", flush=True)
        if not snew.success:
            trips.append((k, "surrogate step failed: " + snew.status))
            continue
        srep = snew
        xs = np.array(prep.x)
        xs[index] = snew.x
        trips.append((k, _round_trip(problem, ikm, xs, dirs[k])))
    return prep, srep


def _report(ikm, snlp, prep, srep, pk, xfull, pt, st_, it_p, it_s, trips):
    for name, t, it in (("package", pt, it_p), ("surrogate", st_, it_s)):
        print(f"{name}: {len(t)} warm steps, median {1e3 * statistics.median(t):.1f} ms, "
              f"{len(t) / sum(t):.1f} per s, iterations median {statistics.median(it):.0f}; "
              f"the {len(t) - 3} fastest: {1e3 * sum(sorted(t)[:-3]) / (len(t) - 3):.1f} ms a step on average")
    for name, nlp, rep, pp in (("package", ikm.nlp, prep, ikm.anchored(pk, prep.x)),
                               ("surrogate", snlp, srep, ikm.anchored(pk, xfull))):
        jac = nlp.solver.get_function("nlp_jac_g")
        hess = nlp.lean_hessian()
        lam = np.asarray(rep.lam_g, float)
        times = {}
        for label, fn, fargs in (("constraint Jacobian", jac, (rep.x, pp)),
                                 ("lean Hessian", hess, (rep.x, pp, 1.0, lam))):
            t0 = time.perf_counter()
            for _ in range(20):
                fn(*fargs)
            times[label] = (time.perf_counter() - t0) / 20
        print(f"{name}: " + ", ".join(f"{k} {1e3 * v:.2f} ms" for k, v in times.items()) + " an evaluation")
    ok = sum(1 for _, r in trips if isinstance(r, dict) and r["ok"])
    print(f"surrogate round trips within 0.1 mm and 0.5 deg, stable: {ok}/{len(trips)}")
    for k, r in trips:
        if not (isinstance(r, dict) and r["ok"]):
            print(f"  direction {k}: {r}")
    worst = max((r["position_error"] for _, r in trips if isinstance(r, dict)), default=float("nan"))
    print(f"  worst round-trip position error {worst:.2e} m")


def _round_trip(problem, ikm, x, v):
    """The package's forward re-solve of the inputs in x (sequential)."""
    var, L = ikm.var, problem.tube.length
    tau = x[var.slice("ik_tension")]
    phi = float(x[var.slice("ik_phi")][0])
    mdir = x[var.slice("ik_magnet_direction")]
    mpos = x[var.slice("ik_magnet_position")] * L
    ins = float(x[var.slice("ik_insertion")][0]) * L
    moved = ikmod.with_inputs(problem, list(tau), phi, mdir, mpos, insertion=ins)
    r = forward_result(moved, "sequential")
    tip = np.asarray(r["tip"])
    pe = float(np.linalg.norm(tip - TARGET))
    de = math.acos(max(-1.0, min(1.0, float(np.dot(r["tip_direction"], v)))))
    return {"ok": r["status"] == "solved" and r["stable"] and pe < ikmod.POSITION_TOL and de < ikmod.DIRECTION_TOL,
            "position_error": pe, "direction_error_deg": math.degrees(de), "stable": r["stable"]}


if __name__ == "__main__":
    main()
