"""Effect of the warm re-solve iteration cap (`hybrid_casadi.solve.WARM_MAX_ITER`) on the
24-case batch run as a warm continuation (`run_batch(..., warm=True)`).

    python scripts/bench_warm_cap.py [--batch problems/experiments_24.toml] [--caps 100 30]

For each model, first the same batch cold (``warm=False``, the CLI's default: the baseline
row), then per cap one warm batch (continuation segments, `hybrid_casadi.batch.run_batch`);
each in this process after a warm-up batch (NLP builds excluded): wall seconds, IPOPT
iterations in all, warm solves that hit the cap (and then fell back to a cold start), the
ratio of the wall time to the cold baseline's, and the largest tip change from it.
``--repeat R`` runs every row R times, interleaved, and reports the median wall time.
``--index-order`` adds, per cap, the warm batch as it was before the continuation segments
(every case warm from the one before it, in case-index order: rows ``CAP*``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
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


def run(batch: str, model: str, cap: int | None, index_order: bool = False) -> dict:
    """One batch (cap None: cold) after a warm-up batch with the same cap (builds excluded);
    `index_order`: one warm segment in case-index order (the batch before sweep_segments)."""
    import hybrid_casadi.batch as hb

    segments = hb._warm_segments
    if index_order:
        hb._warm_segments = lambda _batch, todo, _model, _source: ([sorted(todo)], [None])
    try:
        return _run(batch, model, cap)
    finally:
        hb._warm_segments = segments


def _run(batch: str, model: str, cap: int | None) -> dict:
    warm = cap is not None
    solve.CompiledNLP.__init__.__defaults__ = (cap if warm else solve.WARM_MAX_ITER,)
    import hybrid_casadi.statics as statics

    statics._CACHE.clear()  # rebuild with this cap
    with tempfile.TemporaryDirectory() as warmup:
        run_batch(batch, model, warmup, progress=False, warm=warm)
    counts, original = _counting()
    try:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            summary = run_batch(batch, model, out, progress=False, warm=warm)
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
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--index-order", action="store_true")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}; {args.batch}")
    print(f"{'model':<11} {'cap':>4} {'wall s':>7} {'ratio':>6} {'iterations':>10} {'warm':>5} {'capped':>6} "
          f"{'failed':>6}")
    for model in args.models:
        rows: dict = {}
        for _ in range(args.repeat):
            for cap in [None, *args.caps]:
                rows.setdefault(cap, []).append(run(args.batch, model, cap))
                if cap is not None and args.index_order:
                    rows.setdefault(f"{cap}*", []).append(run(args.batch, model, cap, index_order=True))
        base = rows[None][0]
        base_wall = statistics.median(x["wall"] for x in rows[None])
        for cap, rs in rows.items():
            r = rs[0]
            wall = statistics.median(x["wall"] for x in rs)
            worst = max((sum((a - b) ** 2 for a, b in zip(r["tips"][k], base["tips"][k], strict=True)) ** 0.5
                         for k in r["tips"] if r["tips"][k] and base["tips"].get(k)), default=0.0)
            print(f"{model:<11} {'cold' if cap is None else cap:>4} {wall:7.2f} {wall / base_wall:6.2f} "
                  f"{r['iterations']:>10} {r['warm']:>5} {r['capped']:>6} {r['failed']:>6}   "
                  f"max tip change vs cold {worst:.1e} m", flush=True)


if __name__ == "__main__":
    main()
