"""Closed-form vs sequential vs coupled over the 24 experimental cases (paper section V-A).

    python scripts/compare_models.py [--batch problems/experiments_24.toml] [--out out/compare]
                                     [--workers N] [--force]

Runs the batch once per model (programmatically, `hybrid_casadi.batch.run_batch`, into
OUT/<model>/; finished cases are reused on a rerun unless --force) and writes
OUT/compare.csv: per case the axis values, each model's status, and the distances (mm)
between the models' tube-tip proxies (proximal extended ball) and tips (distal ball):
coupled - sequential (what the chain's load on the tube does) and sequential - closed-form
(what the Cosserat tube and the chain's energy minimum change over constant curvature and
a straight chain along the field). Then prints a short paragraph of what it shows.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hybrid_casadi.batch import format_value, load_batch, run_batch  # noqa: E402

MODELS = ("closed-form", "sequential", "coupled")
PAIRS = (("coupled", "sequential"), ("sequential", "closed-form"))


def _point(rec, key):
    v = (rec or {}).get(key)
    return v if rec and rec.get("status") == "solved" and v else None


def _mm(a, b):
    return None if a is None or b is None else 1e3 * math.dist(a, b)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default=str(ROOT / "problems" / "experiments_24.toml"))
    ap.add_argument("--out", default=str(ROOT / "out" / "compare"))
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    batch = load_batch(args.batch)
    runs = {}
    for model in MODELS:
        s = run_batch(args.batch, model, out / model, workers=args.workers, force=args.force,
                      progress=True)
        runs[model] = s
        print(f"{model:12s}: {s['solved']}/{s['cases']} solved, {s['seconds']:.1f} s "
              f"({len(s['reused'])} reused)", file=sys.stderr)
    cols = ["case", *batch.axes, *(f"status_{m}" for m in MODELS)]
    for a, b in PAIRS:
        tag = f"{a}_minus_{b}".replace("-", "_")
        cols += [f"tip_{tag}_mm", f"tube_tip_proxy_{tag}_mm",
                 *(f"tip_{tag}_{ax}_mm" for ax in "xyz")]
    rows = []
    for case in batch.cases:
        recs = {m: runs[m]["records"].get(case.index) for m in MODELS}
        row = {"case": case.index, **{k: format_value(v) for k, v in case.inputs.items()}}
        for m in MODELS:
            row[f"status_{m}"] = (recs[m] or {}).get("status", "missing")
        for a, b in PAIRS:
            tag = f"{a}_minus_{b}".replace("-", "_")
            ta, tb = _point(recs[a], "tip"), _point(recs[b], "tip")
            row[f"tip_{tag}_mm"] = _mm(ta, tb)
            row[f"tube_tip_proxy_{tag}_mm"] = _mm(_point(recs[a], "tube_tip_proxy"),
                                                  _point(recs[b], "tube_tip_proxy"))
            for i, ax in enumerate("xyz"):
                row[f"tip_{tag}_{ax}_mm"] = (None if ta is None or tb is None
                                             else 1e3 * (ta[i] - tb[i]))
        rows.append(row)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "compare.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    print(f"wrote {out / 'compare.csv'}\n")
    print(paragraph(batch, rows))
    return 0


def paragraph(batch, rows) -> str:
    def stats(key):
        vals = [(r[key], r["case"]) for r in rows if r[key] is not None]
        if not vals:
            return None
        mean = sum(v for v, _ in vals) / len(vals)
        top = sorted(vals, reverse=True)[:3]
        return mean, top, len(vals)

    def label(k):
        c = batch.cases[k].inputs
        inputs = ", ".join(f"{key.split('.')[-1]}={format_value(v)}" for key, v in c.items())
        return f"case {k} ({inputs})"

    parts = []
    for a, b in PAIRS:
        tag = f"{a}_minus_{b}".replace("-", "_")
        st, sp = stats(f"tip_{tag}_mm"), stats(f"tube_tip_proxy_{tag}_mm")
        if st is None:
            parts.append(f"{a} vs {b}: no case solved by both.")
            continue
        mean, top, n = st
        text = (f"{a} vs {b} ({n} cases): the tip moves by {mean:.2f} mm on average, at most "
                f"{top[0][0]:.2f} mm in {label(top[0][1])}")
        if len(top) > 1:
            text += "; next " + ", ".join(f"{label(k)} {v:.2f} mm" for v, k in top[1:])
        if sp is not None:
            text += (f". The tube-tip proxy moves {sp[0]:.2f} mm on average, at most "
                     f"{sp[1][0][0]:.2f} mm ({label(sp[1][0][1])})")
        parts.append(text + ".")
    return "\n".join(parts)


if __name__ == "__main__":
    sys.exit(main())
