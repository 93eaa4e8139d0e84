"""Effect of the warm re-solve iteration cap (`hybrid_casadi.solve.WARM_MAX_ITER`) on the
24-case batch run as a warm continuation (`run_batch(..., warm=True)`).

    python scripts/bench_warm_cap.py [--batch problems/experiments_24.toml] [--caps 100 30]

For each model and cap (the first cap is the baseline, 100 = the old value), one batch in
this process after a warm-up batch (NLP builds excluded): wall seconds, IPOPT iterations in
all, warm solves that hit the cap (and then fell back to a cold start), and the ratio of the
wall time to the baseline's. Case results are checked to agree across caps (1e-9 m).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import hybrid_casadi.solve as solve
from hybrid_casadi.batch import run_batch

ROOT = Path(__file__).resolve().parents[1]


def _counting():
    """Wrap CompiledNLP.solve to count iterations and capped warm solves."""
    counts = {"iterations": 0, "capped": 0, "warm": 0}
    original = solve.CompiledNLP.solve

    def counted(self, x0, p, lbx=None, ubx=None, lam_g0=None, lam_x0=None, capped=True):
        rep = original(self, x0, p, lbx, ubx, lam_g0, lam_x0, capped)
        counts["iterations"] += rep.iterations
        if lam_g0 is not None and capped:
            counts["warm"] += 1
            counts["capped"] += rep.status == "Maximum_Iterations_Exceeded"
        return rep

    solve.CompiledNLP.solve = counted
    return counts, original


def run(batch: str, model: str, cap: int) -> dict:
    solve.CompiledNLP.__init__.__defaults__ = (cap,)
    import hybrid_casadi.statics as statics

    statics._CACHE.clear()  # rebuild with this cap
    with tempfile.TemporaryDirectory() as warmup:
        run_batch(batch, model, warmup, progress=False, warm=True)
    counts, original = _counting()
    try:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            summary = run_batch(batch, model, out, progress=False, warm=True)
            wall = time.perf_counter() - t0
            tips = {p.name: json.loads(p.read_text()).get("tip") for p in Path(out).glob("case_*.json")}
    finally:
        solve.CompiledNLP.solve = original
    failed = summary["failed"]
    failed = len(failed) if isinstance(failed, list | tuple | set) else failed
    return {"wall": wall, "failed": failed, "tips": tips, **counts}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default=str(ROOT / "problems" / "experiments_24.toml"))
    ap.add_argument("--models", nargs="+", default=["sequential", "coupled"])
    ap.add_argument("--caps", nargs="+", type=int, default=[100, solve.WARM_MAX_ITER])
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"{'model':<11} {'cap':>4} {'wall s':>7} {'ratio':>6} {'iterations':>10} {'warm':>5} {'capped':>6} "
          f"{'failed':>6}")
    for model in args.models:
        base = None
        for cap in args.caps:
            r = run(args.batch, model, cap)
            if base is None:
                base = r
            worst = max((sum((a - b) ** 2 for a, b in zip(r["tips"][k], base["tips"][k], strict=True)) ** 0.5
                         for k in r["tips"] if r["tips"][k] and base["tips"].get(k)), default=0.0)
            print(f"{model:<11} {cap:>4} {r['wall']:7.2f} {r['wall'] / base['wall']:6.2f} {r['iterations']:>10} "
                  f"{r['warm']:>5} {r['capped']:>6} {r['failed']:>6}   max tip change vs baseline {worst:.1e} m")


if __name__ == "__main__":
    main()
