"""The paper's dexterity demonstration (section V-B, Fig. 6) on the mechanics model: a thin
call of `hybrid_casadi.dexterity` (the `hybrid-casadi dexterity` command), docs/dexterity.md.

Target (0.025, 0, 0.110) m: 25 mm off the main axis, as in the paper, inside the closed
form's dexterous band d_c < r < r_d - d_c (3.2 .. 61.5 mm), at a depth that centres the
insertion range: the tube tip lies one chain length behind the target both for directions
along +z (insertion about 0) and along -z (about 25 mm), within ik.insertion 0 .. 50 mm.

For each model, every input free (the demonstration), then the reduced sets (no insertion;
no extension; magnet fixed at its file position) with `--reduced-directions` directions
per plane. Writes out/dexterity/<model>_<set>/dexterity.json, docs/dexterity_<model>.png
(every input free) and docs/dexterity_summary_<model>.md (the counts).

    python scripts/dexterity_demo.py [--models sequential,coupled] [--directions 24]
                                     [--reduced-directions 8] [--sets all,...] [--max-cold 2] [--tag T]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from pathlib import Path

import hybrid_casadi as hc
from hybrid_casadi.dexterity_search import plot_dexterity

ROOT = Path(__file__).resolve().parents[1]
TARGET = (0.025, 0.0, 0.110)
ALL = "tension,rotation,magnet-direction,magnet-position,insertion,extension"
SETS = {"all": ALL,
        "no-insertion": "tension,rotation,magnet-direction,magnet-position,extension",
        "no-extension": "tension,rotation,magnet-direction,magnet-position,insertion",
        "magnet-fixed": "tension,rotation,magnet-direction,insertion,extension"}


def line(name: str, model: str, doc: dict) -> str:
    cells = []
    for pl, s in doc["summary"].items():
        fams = ", ".join(f"{k} {n}" for k, n in sorted(s["met_by_family"].items())) or "-"
        sw = "; ".join(f"{math.degrees(a):.0f}/{math.degrees(b):.0f}" for a, b in
                       (x["between"] for x in s["switches"])) or "-"
        cells.append(f"{pl} {s['met']}/{s['requested']} ({fams}; switches {sw})")
    return f"| {model} | {name} | " + " | ".join(cells) + f" | {doc['seconds']:.0f} |"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problem", default=str(ROOT / "problems" / "dexterity.toml"))
    ap.add_argument("--models", default="sequential,coupled")
    ap.add_argument("--directions", type=int, default=24)
    ap.add_argument("--reduced-directions", type=int, default=8)
    ap.add_argument("--sets", default=",".join(SETS))
    ap.add_argument("--max-cold", type=int, default=2, help="ranked cold candidates per unmet direction")
    ap.add_argument("--tag", default="", help="suffix of the summary file (docs/dexterity_summary<TAG>.md)")
    ap.add_argument("--out", default=str(ROOT / "out" / "dexterity"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")  # progress on stderr
    problem = hc.load_problem(args.problem)
    rows = ["| model | free inputs | front | side | seconds |", "|---|---|---|---|---|"]
    for model in [m.strip() for m in args.models.split(",") if m.strip()]:
        for name in [s.strip() for s in args.sets.split(",") if s.strip()]:
            k = args.directions if name == "all" else args.reduced_directions
            t0 = time.perf_counter()
            r = hc.dexterity(problem, TARGET, plane="both", directions=k, model=model, free=SETS[name],
                             max_cold=args.max_cold)
            out = Path(args.out) / f"{model}_{name}"
            out.mkdir(parents=True, exist_ok=True)
            (out / "dexterity.json").write_text(r.to_json())
            if name == "all":
                plot_dexterity(r.data, ROOT / "docs" / f"dexterity_{model}.png")
            rows.append(line(name, model, r.data))
            print(rows[-1], f"({time.perf_counter() - t0:.0f} s)", flush=True)
    text = ("# Dexterity demonstration (mechanics model, paper V-B)\n\n"
            f"Target {[1e3 * c for c in TARGET]} mm, problems/dexterity.toml (exact field). "
            "Met = stable forward re-solve within 0.1 mm and 0.5 deg, magnet clearance held. "
            "Switches: consecutive met directions (deg) of different families.\n\n" + "\n".join(rows) + "\n")
    (ROOT / "docs" / f"dexterity_summary{args.tag}.md").write_text(text)
    print(text)
    print(json.dumps({"written": str(args.out)}))


if __name__ == "__main__":
    main()
