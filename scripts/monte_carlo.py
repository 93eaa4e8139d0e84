"""Monte-Carlo check of the linear uncertainty propagation (issue 13), on a local Dask cluster.

For each case (paper.toml at the given tendon tensions) and each scale of the standard
deviations, the 1-sigma ellipsoid of the tip and of the tube-tip proxy by linear propagation
(J diag(sigma^2) J^T, `hybrid_casadi.uncertainty.propagate`) against the sample covariance of
``--samples`` forward solves at independently drawn parameters, run as Dask tasks on a
``distributed.LocalCluster`` of ``--workers`` processes (127.0.0.1 only) that this script
starts and stops (`hybrid_casadi.runs.DaskEngine`).

    PYTHONPATH=. python scripts/monte_carlo.py [--workers 2] [--samples 500] [--scales 1,3,10]
        [--tensions 3.924,13.734] [--json out/monte_carlo.json]

Printed per row: the semi-axes (mm, ascending) of both, and the ratio Monte Carlo / linear of
each axis; the axes below 5 % of the largest are marked (*): there the first-order term is so
small that the second-order one dominates (docs/sensitivity.md).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from datetime import UTC, datetime
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import hybrid_casadi as hc  # noqa: E402
from hybrid_casadi.runs import DaskEngine  # noqa: E402
from hybrid_casadi.uncertainty import monte_carlo  # noqa: E402

BASE = {"tube.youngs_modulus": 1.0e6, "tube.tendons.0.angle": 0.01, "magnet.position": 5e-4,
        "magnet.remanence": 0.01}
"""The scale-1 standard deviations (SI): Pa, rad, m per component, T."""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="Dask worker processes of the local cluster")
    ap.add_argument("--samples", type=int, default=500)
    ap.add_argument("--scales", default="1,3,10", help="multipliers of the standard deviations")
    ap.add_argument("--tensions", default="3.924,13.734", help="tendon tensions of the cases (N)")
    ap.add_argument("--model", default="sequential", choices=("sequential", "coupled"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None, metavar="FILE", help="also write the results there")
    args = ap.parse_args()
    scales = [float(x) for x in args.scales.split(",")]
    tensions = [float(x) for x in args.tensions.split(",")]
    print(f"scale-1 sigmas: {BASE}; {args.samples} samples per row, {args.model} model")
    rows = []
    t0 = time.perf_counter()
    with DaskEngine("local", args.workers) as engine:
        print(f"Dask LocalCluster: {engine.workers} workers on 127.0.0.1")
        for tension in tensions:
            problem = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": tension})
            for scale in scales:
                sigmas = {k: v * scale for k, v in BASE.items()}
                lin = hc.propagate_uncertainty(problem, sigmas, model=args.model)
                t1 = time.perf_counter()
                mc = monte_carlo(problem, sigmas, args.model, args.samples, args.seed, engine=engine)
                seconds = time.perf_counter() - t1
                for key in ("tip", "tube_tip_proxy"):
                    a = np.asarray(lin[key]["semi_axes"])
                    b = np.asarray(mc[key]["semi_axes"]) if mc[key] else np.full(3, np.nan)
                    ratio = b / a
                    small = a < 0.05 * a.max()
                    big = ratio[~small]
                    rows.append({"tension": tension, "scale": scale, "output": key, "linear_mm": (a * 1e3).tolist(),
                                 "monte_carlo_mm": (b * 1e3).tolist(), "ratio": ratio.tolist(),
                                 "small_axes": small.tolist(), "worst_large_axis_error": float(np.max(np.abs(big - 1))),
                                 "solved": mc["solved"], "samples": args.samples, "seconds": seconds})
                    marks = ["*" if s else "" for s in small]
                    print(f"{tension:7.3f} N  x{scale:<4g} {key:15s} linear "
                          f"{', '.join(f'{v:.4f}' for v in a * 1e3)} mm | MC "
                          f"{', '.join(f'{v:.4f}' for v in b * 1e3)} mm | ratio "
                          f"{', '.join(f'{r:.3f}{m}' for r, m in zip(ratio, marks, strict=True))} | "
                          f"large axes within {100 * np.max(np.abs(big - 1)):.1f} % | "
                          f"{mc['solved']}/{args.samples} solved, {seconds:.1f} s")
    total = time.perf_counter() - t0
    print(f"total {total:.1f} s (cluster started and stopped by this script)")
    if args.json:
        out = {"date": datetime.now(UTC).strftime("%Y-%m-%d"), "sigmas_scale_1": BASE,
               "model": args.model, "seed": args.seed, "workers": args.workers, "rows": rows, "seconds": total}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
