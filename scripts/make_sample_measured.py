"""Make ``data/measured_synthetic.csv``: SYNTHETIC "measurements" of the paper's 24 cases.

Not experimental data: the positions are the sequential model's own results for
``problems/experiments_24.toml`` plus Gaussian noise of 0.5 mm per coordinate (seeded), so
that the README's ``batch --measured`` example runs on a fresh clone and Table I shows
sub-millimetre errors. Run from the repository root::

    python scripts/make_sample_measured.py [--out data/measured_synthetic.csv] [--seed 14]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from hybrid_casadi.batch import MEASURED_COLUMNS, run_batch

NOISE = 0.5e-3  # m, standard deviation per coordinate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="data/measured_synthetic.csv")
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--batch", default="problems/experiments_24.toml")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_batch(args.batch, model="sequential", out_dir=tmp, progress=False)
    lines = [",".join(MEASURED_COLUMNS)]  # labelled synthetic by its name and data/README.md
    for k in sorted(summary["records"]):
        rec = summary["records"][k]
        proxy = np.asarray(rec["tube_tip_proxy"]) + rng.normal(0.0, NOISE, 3)
        tip = np.asarray(rec["tip"]) + rng.normal(0.0, NOISE, 3)
        lines.append(",".join([str(k), *(f"{x:.6f}" for x in (*proxy, *tip))]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out} ({len(lines) - 1} cases, synthetic: model + {NOISE * 1e3} mm noise, "
          f"seed {args.seed})")


if __name__ == "__main__":
    main()
