"""Throughput of the closed-form forward kinematics (hybrid_casadi.closedform).

Vectorised `forward_kinematics` over 10^6 random configurations (tension, phi, field
direction, chain length), against a plain Python loop (math module, one configuration at a
time) over 10^4 configurations, in the same run. Also times the vectorised inverse
kinematics. Usage: python scripts/bench_closedform.py [--n 1000000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from hybrid_casadi import closedform as cf
from hybrid_casadi.problem import load_problem

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper.toml"


def loop_fk(tension, phi, omega, s, theta_t, length, offset, ei):
    """Reference: one configuration at a time, plain Python + math."""
    out = []
    for f, p, w, c in zip(tension, phi, omega, s, strict=True):
        k = f * offset * length / ei
        if k == 0.0:
            lat, ax = 0.0, length
        else:
            lat, ax = length * (1 - math.cos(k)) / k, length * math.sin(k) / k
        psi = p + theta_t
        nrm = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        out.append((math.cos(psi) * lat + c * w[0] / nrm, math.sin(psi) * lat + c * w[1] / nrm,
                    ax + c * w[2] / nrm))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--loop-n", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    pr = load_problem(PAPER)
    t0 = pr.tube.tendons[0]
    kw = dict(theta_t=t0.angle, length=pr.tube.length, offset=t0.offset,
              bending_stiffness=pr.tube.bending_stiffness)
    rng = np.random.default_rng(0)
    n = args.n
    tension = rng.uniform(0.0, pr.ik.max_tension, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    omega = rng.normal(size=(n, 3))
    s = rng.uniform(0.0, 1.0, n) * pr.chain.extended_balls * pr.chain.ball_diameter

    cf.forward_kinematics(tension[:1000], phi[:1000], omega[:1000], chain_length=s[:1000], **kw)
    best = math.inf
    for _ in range(args.repeat):
        t = time.perf_counter()
        tips = cf.forward_kinematics(tension, phi, omega, chain_length=s, **kw)
        best = min(best, time.perf_counter() - t)
    vec_rate = n / best
    best1 = math.inf
    for _ in range(args.repeat):
        t = time.perf_counter()
        cf.forward_kinematics(tension, phi, omega, chain_length=s, threads=1, **kw)
        best1 = min(best1, time.perf_counter() - t)

    m = args.loop_n
    om_list = omega[:m].tolist()
    t = time.perf_counter()
    ref = loop_fk(tension[:m].tolist(), phi[:m].tolist(), om_list, s[:m].tolist(), **{
        "theta_t": kw["theta_t"], "length": kw["length"], "offset": kw["offset"],
        "ei": kw["bending_stiffness"]})
    loop_s = time.perf_counter() - t
    loop_rate = m / loop_s
    err = np.max(np.abs(np.asarray(ref) - tips[:m]))

    # inverse kinematics: goals from the forward model (paper checks off, all reachable)
    mi = 20_000
    kmax = cf.k_max(kw["length"], kw["offset"], kw["bending_stiffness"], pr.ik.max_tension)
    ti = rng.uniform(0.0, 1.0, mi) * cf.tension_for_angle(kmax, kw["length"], kw["offset"],
                                                         kw["bending_stiffness"])
    wi = omega[:mi] / np.linalg.norm(omega[:mi], axis=1, keepdims=True)
    goals = cf.forward_kinematics(ti, phi[:mi], wi, chain_length=s[:mi] + 1e-9, **kw)
    t = time.perf_counter()
    sol = cf.inverse_kinematics(goals, wi, max_tension=pr.ik.max_tension,
                                n=pr.chain.extended_balls, ball_diameter=pr.chain.ball_diameter,
                                paper_checks=False, **kw)
    ik_s = time.perf_counter() - t
    back = cf.forward_kinematics(sol.tension, sol.phi, sol.chain_direction,
                                 chain_length=sol.chain_length, **kw)
    ik_err = np.nanmax(np.linalg.norm(back - goals, axis=1))

    print(f"forward_kinematics, vectorised : {n:>9,d} configurations, best of {args.repeat}: "
          f"{best * 1e3:8.1f} ms  -> {vec_rate / 1e6:7.2f} M configurations/s")
    print(f"  same, one thread             : {n:>9,d} configurations, best of {args.repeat}: "
          f"{best1 * 1e3:8.1f} ms  -> {n / best1 / 1e6:7.2f} M configurations/s")
    print(f"plain Python loop (baseline)   : {m:>9,d} configurations:            "
          f"{loop_s * 1e3:8.1f} ms  -> {loop_rate / 1e6:7.3f} M configurations/s")
    print(f"speed-up vectorised / loop     : {vec_rate / loop_rate:7.1f} x   "
          f"(max |difference| {err:.1e} m)")
    print(f"inverse_kinematics, vectorised : {mi:>9,d} goals: {ik_s * 1e3:8.1f} ms -> "
          f"{mi / ik_s / 1e3:7.1f} k goals/s, solved {int(sol.feasible.sum())}/{mi}, "
          f"max round-trip error {ik_err:.1e} m")


if __name__ == "__main__":
    main()
