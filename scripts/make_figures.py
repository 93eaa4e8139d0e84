"""Regenerate the README's figures (docs/*.png) and the after images of docs/figures/.

    python scripts/make_figures.py [--dpi 100]

The robot: paper.toml, coupled model, 1.4 kg, 8 balls, dipole +y; the workspace of
paper.toml; the 24 experiments (sequential model, run into out/figures_exp24).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import hybrid_casadi as hc
from hybrid_casadi.batch import load_batch, run_batch
from hybrid_casadi.plots import plot_robot, plot_workspace, use_file_backend
from hybrid_casadi.plots_batch import plot_summary

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dpi", type=float, default=100)
    args = ap.parse_args()
    use_file_backend()
    docs, after = ROOT / "docs", ROOT / "docs" / "figures"
    after.mkdir(parents=True, exist_ok=True)
    p = hc.load_problem(ROOT / "problems" / "paper.toml",
                        ["tube.tendons.0.tension=13.734", "chain.extended_balls=8"])
    r = hc.forward(p, model="coupled")
    ws = hc.load_problem(ROOT / "problems" / "paper.toml")
    out = ROOT / "out" / "figures_exp24"
    run_batch(ROOT / "problems" / "experiments_24.toml", model="sequential", out_dir=out,
              progress=False, echo=False)
    b = load_batch(ROOT / "problems" / "experiments_24.toml")
    recs = {c.index: json.loads((out / f"{b.name(c.index)}.json").read_text()) for c in b.cases}
    for folder, suffix, dpi in ((docs, "", args.dpi), (after, "_after", 80)):
        plot_robot(r, p, folder / f"robot_coupled{suffix}.png", dpi=dpi)
        plot_workspace(ws, folder / f"workspace{suffix}.png", dpi=dpi)
        name = "batch_summary_sequential" if not suffix else "batch_summary_after"
        plot_summary(b, recs, folder / f"{name}.png", "sequential", dpi=dpi)


if __name__ == "__main__":
    main()
