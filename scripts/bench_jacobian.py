"""Seconds per Jacobian (all columns, KKT sensitivity) against central finite differences of
warm forward solves, in the same run, both models (issue 13). The sequential model's Jacobian
is timed both ways: the tube alone then the chain (`sensitivity.sequential_sensitivity`, the
default) and the KKT matrix of its one NLP (``one_nlp=True``, the former path).

    PYTHONPATH=. python scripts/bench_jacobian.py [--repeat 5]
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

ALL = ("tension,tube.base_rotation,insertion,magnet.position,magnet.direction,tube.youngs_modulus,"
       "tube.shear_modulus,tube.precurvature,tube.tendons.0.angle,tube.tendons.0.offset,"
       "chain.remanence,magnet.remanence")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    prob = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 3.924})
    names = S.expand_names(prob, ALL)
    print(f"{len(names)} columns, 9 outputs, paper.toml at 3.924 N, 20 intervals")
    for model in ("sequential", "coupled"):
        fm, rep, p, nodes_s = solve_forward(prob, model)
        t0 = time.perf_counter()
        S.sensitivity_at(prob, fm, rep.x, p, rep.lam_g, names)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(args.repeat):
            sens = S.sensitivity_at(prob, fm, rep.x, p, rep.lam_g, names)
        kkt = (time.perf_counter() - t0) / args.repeat
        if model == "sequential":
            S.sensitivity_at(prob, fm, rep.x, p, rep.lam_g, names, one_nlp=True)
            t0 = time.perf_counter()
            for _ in range(args.repeat):
                one = S.sensitivity_at(prob, fm, rep.x, p, rep.lam_g, names, one_nlp=True)
            t_one = (time.perf_counter() - t0) / args.repeat
            diff = np.abs(one.matrix - sens.matrix).max() / np.abs(one.matrix).max()
            print(f"{model:10s}: one-NLP KKT Jacobian (former path) {t_one * 1e3:.1f} ms; tube then chain "
                  f"{kkt * 1e3:.2f} ms ({t_one / kkt:.1f}x faster), largest difference {diff:.1e} relative")
        t0 = time.perf_counter()
        fd = np.zeros_like(sens.matrix)
        for j, n in enumerate(names):
            v = S.value_of(prob, n)
            h = 1e-4 * max(abs(v), 1e-2)
            ys = []
            for sign in (1, -1):
                pr = S.with_parameters(prob, {n: v + sign * h})
                q = fm.parameters(pr, nodes_s)
                r = fm.nlp.solve(rep.x, q, lam_g0=rep.lam_g, lam_x0=rep.lam_x)
                ys.append(np.asarray(S._functions(fm).out(r.x, q)[0]).ravel())
            fd[:, j] = (ys[0] - ys[1]) / (2 * h)
        t_fd = time.perf_counter() - t0
        err = np.linalg.norm(fd - sens.matrix, axis=0) / np.maximum(np.linalg.norm(sens.matrix, axis=0), 1e-300)
        print(f"{model:10s}: KKT Jacobian {kkt * 1e3:.2f} ms (first call, building its functions: {first:.2f} s); "
              f"finite differences ({2 * len(names)} warm solves) {t_fd:.2f} s, {t_fd / kkt:.0f}x slower; "
              f"median column difference {np.median(err):.1e} (FD at the production tolerance)")


if __name__ == "__main__":
    main()
