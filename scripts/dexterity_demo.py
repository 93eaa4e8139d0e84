"""The paper's dexterity demonstration (section V-B, Fig. 6) on the mechanics model: a thin
call of `hybrid_casadi.dexterity` (the `hybrid-casadi dexterity` command), docs/dexterity.md.

Target (0.025, 0, 0.110) m: 25 mm off the main axis, as in the paper, inside the closed
form's dexterous band d_c < r < r_d - d_c (3.2 .. 61.5 mm), at a depth that centres the
insertion range: the tube tip lies one chain length behind the target both for directions
along +z (insertion about 0) and along -z (about 25 mm), within ik.insertion 0 .. 50 mm.

Input sets (``--sets``): ``all`` (every input free), ``paper`` (the paper's inputs: tension,
rotation, magnet direction; the magnet at its file position), ``paper+position`` (the
magnet placed too), ``no-insertion``, ``no-extension``, ``magnet-fixed``. Each (model, set,
plane) is written as soon as it is done, out/dexterity/<model>_<set>_<plane>.json (a
dexterity.json of one plane), and both planes merged into <model>_<set>.json; with
``--figure`` the merged document of ``all`` is drawn to docs/dexterity_<model>.png.
Coupled circles are seeded from the sequential circle (``--seed-model none`` switches it
off, ``--seed-cold`` adds the ranked coupled cold starts where the seed is unmet);
``--nodes N`` sets solver.nodes (the workspace maps use 10).
``--second-look`` runs `dexterity_search.second_look` on the unmet directions.
``--second-look-of FILE`` re-examines an existing dexterity.json instead of solving.

    python scripts/dexterity_demo.py [--models sequential,coupled] [--sets all,paper] [--planes front,side]
                                     [--directions 24] [--max-cold 2] [--cold-budget S] [--second-look]
                                     [--figure]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import replace
from pathlib import Path

import hybrid_casadi as hc
from hybrid_casadi import dexterity_search as ds
from hybrid_casadi.jsonio import write_json

ROOT = Path(__file__).resolve().parents[1]
TARGET = (0.025, 0.0, 0.110)
ALL = "tension,rotation,magnet-direction,magnet-position,insertion,extension"
SETS = {"all": ALL,
        "paper": "tension,rotation,magnet-direction",
        "paper+position": "tension,rotation,magnet-direction,magnet-position",
        "no-insertion": "tension,rotation,magnet-direction,magnet-position,extension",
        "no-extension": "tension,rotation,magnet-direction,magnet-position,insertion",
        "magnet-fixed": "tension,rotation,magnet-direction,insertion,extension"}


def line(name: str, model: str, doc: dict) -> str:
    """One row of the summary table: met / requested per plane, families, switches, seconds."""
    cells = []
    for pl, s in doc["summary"].items():
        fams = ", ".join(f"{k} {n}" for k, n in sorted(s["met_by_family"].items())) or "-"
        sw = "; ".join(f"{math.degrees(a):.0f}/{math.degrees(b):.0f}" for a, b in
                       (x["between"] for x in s["switches"])) or "-"
        cells.append(f"{pl} {s['met']}/{s['requested']} ({fams}; switches {sw})")
    return f"| {model} | {name} | " + " | ".join(cells) + f" | {doc['seconds']:.0f} |"


def merge(docs: list[dict]) -> dict:
    """Plane documents of one (model, set) -> one dexterity.json document."""
    out = dict(docs[0])
    out["planes"] = [p for d in docs for p in d["planes"]]
    out["directions"] = [e for d in docs for e in d["directions"]]
    out["summary"] = {p: s for d in docs for p, s in d["summary"].items()}
    out["seconds"] = sum(d["seconds"] for d in docs)
    return out


def report(paths) -> str:
    """Markdown rows of finished runs: per plane met / requested, the met angles (deg), families,
    switches, the unmet directions' second-look categories, the magnet clearance range (mm),
    the time of the circle and its warm continuation steps (s)."""
    rows = ["| run | plane | met | met angles (deg) | families | switches (deg) | unmet: category | "
            "clearance (mm) | circle (s) | met by continuation: median s per direction |", "|---" * 10 + "|"]
    for path in paths:
        doc = json.loads(Path(path).read_text())
        for pl in doc["planes"]:
            es = [e for e in doc["directions"] if e["plane"] == pl]
            met = [e for e in es if e["status"] == "solved"]
            s = ds.circle_summary(es)
            angles = ", ".join(f"{math.degrees(e['angle']):.0f}" for e in met) or "-"
            fams = ", ".join(f"{k} {n}" for k, n in sorted(s["met_by_family"].items())) or "-"
            sw = "; ".join(f"{math.degrees(a):.0f}/{math.degrees(b):.0f}" for a, b in
                           (x["between"] for x in s["switches"])) or "-"
            cats: dict[str, int] = {}
            for e in es:
                if e["status"] != "solved":
                    c = (e.get("second_look") or {}).get("category", "not examined")
                    cats[c] = cats.get(c, 0) + 1
            unmet = ", ".join(f"{c} {n}" for c, n in sorted(cats.items())) or "-"
            cl = [e["magnet_clearance"] for e in met if e.get("magnet_clearance") is not None]
            clr = f"{1e3 * min(cl):.1f}-{1e3 * max(cl):.1f}" if cl else "-"
            warm = sorted(e["seconds"] for e in met if str(e.get("start", "")).startswith("continuation"))
            w = f"{warm[len(warm) // 2]:.2f}" if warm else "-"
            secs = sum(e["seconds"] for e in es)
            rows.append(f"| {Path(path).stem} | {pl} | {len(met)}/{len(es)} | {angles} | {fams} | {sw} | {unmet} | "
                        f"{clr} | {secs:.0f} | {w} |")
    return "\n".join(rows)


def reach_table(problem, directions: int) -> str:
    """Markdown: per input set and plane, the directions the closed form reaches (the tube
    tip within `dexterity_search.REACH_RESIDUAL` of its place one straight chain length behind
    the target for some allowed extension and insertion, `ik.rank_extensions`): the geometric
    part of what each input adds, before any magnet or stability question."""
    from hybrid_casadi import ik as ikmod

    rows = ["| free inputs | " + " | ".join(f"{pl}: reached by the closed form" for pl in ds.PLANES) + " |",
            "|---|---|---|"]
    for name, free in SETS.items():
        fr = ikmod.parse_free(free)
        cells = []
        for pl in ds.PLANES:
            ok = []
            for k in range(directions):
                a = 2 * math.pi * k / directions
                res = min(c["residual"] for c in ikmod.rank_extensions(problem, TARGET, ds.direction_of(pl, a), fr))
                if res <= ds.REACH_RESIDUAL:
                    ok.append(round(math.degrees(a)))
            cells.append(f"{len(ok)}/{directions} ({', '.join(map(str, ok)) or '-'})")
        rows.append(f"| {name} ({free}) | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def second_look_of(path: Path, problem, max_attempts: int = ds.SECOND_LOOK_ATTEMPTS, angles=None) -> dict:
    """`dexterity_search.second_look` over an existing document's unmet directions (in place)."""
    doc = json.loads(path.read_text())
    t0 = time.perf_counter()
    for pl in doc["planes"]:
        es = [e for e in doc["directions"] if e["plane"] == pl]
        ds.second_look(problem, doc["target"], es, doc["model"], doc["free"], max_attempts=max_attempts,
                       angles=angles)
        doc["summary"][pl] = ds.circle_summary(es)
    doc["second_look_seconds"] = time.perf_counter() - t0
    return doc


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problem", default=str(ROOT / "problems" / "dexterity.toml"))
    ap.add_argument("--models", default="sequential,coupled")
    ap.add_argument("--sets", default="all,paper,paper+position")
    ap.add_argument("--planes", default="front,side")
    ap.add_argument("--directions", type=int, default=24)
    ap.add_argument("--max-cold", type=int, default=2, help="ranked cold candidates per unmet direction")
    ap.add_argument("--cold-budget", type=float, default=None, metavar="S",
                    help="seconds per circle after which no more ranked cold starts (coupled)")
    ap.add_argument("--seed-model", default="sequential", choices=("sequential", "none"),
                    help="coupled circles: seed every direction from the sequential circle (default), or not")
    ap.add_argument("--seed-cold", action="store_true",
                    help="seeded coupled circles: also the ranked cold starts where the seed is unmet")
    ap.add_argument("--nodes", type=int, default=None, help="solver.nodes (collocation intervals; file: 20)")
    ap.add_argument("--second-look", action="store_true", help="second_look at the unmet directions")
    ap.add_argument("--second-look-of", default=None, metavar="JSON", help="re-examine a dexterity.json")
    ap.add_argument("--figure", action="store_true", help="draw docs/dexterity_<model>.png from the set 'all'")
    ap.add_argument("--second-look-attempts", type=int, default=ds.SECOND_LOOK_ATTEMPTS, metavar="N",
                    help="new starts per unmet direction (0: classify the search's attempts only)")
    ap.add_argument("--second-look-angles", default=None, metavar="DEG,...",
                    help="new starts only at these directions (the others are classified)")
    ap.add_argument("--reach", action="store_true", help="markdown: directions the closed form reaches per set")
    ap.add_argument("--report", nargs="+", default=None, metavar="JSON", help="markdown table of finished runs")
    ap.add_argument("--out", default=str(ROOT / "out" / "dexterity"))
    args = ap.parse_args(argv)
    if args.report:
        print(report(args.report))
        return
    if args.reach:
        print(reach_table(hc.load_problem(args.problem), args.directions))
        return
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")  # progress on stderr
    problem = hc.load_problem(args.problem)
    if args.nodes is not None:
        problem = replace(problem, solver=replace(problem.solver, nodes=args.nodes))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.second_look_of:
        src = Path(args.second_look_of)
        angles = None if args.second_look_angles is None else \
            [math.radians(float(a)) for a in args.second_look_angles.split(",")]
        doc = second_look_of(src, problem, args.second_look_attempts, angles)
        dst = src.with_name(src.stem + "_second_look.json")
        write_json(dst, doc)
        print(line(",".join(doc["free"]), doc["model"], doc), f"(second look {doc['second_look_seconds']:.0f} s)")
        print(json.dumps({"written": str(dst)}))
        return
    rows = ["| model | free inputs | " + " | ".join(args.planes.split(",")) + " | seconds |",
            "|---|---|" + "---|" * len(args.planes.split(",")) + "---|"]
    for model in [m.strip() for m in args.models.split(",") if m.strip()]:
        for name in [s.strip() for s in args.sets.split(",") if s.strip()]:
            docs = []
            for pl in [p.strip() for p in args.planes.split(",") if p.strip()]:
                r = hc.dexterity(problem, TARGET, plane=pl, directions=args.directions, model=model,
                                 free=SETS[name], max_cold=args.max_cold, second_look_on=args.second_look,
                                 cold_budget=args.cold_budget,
                                 seed_model=None if args.seed_model == "none" else args.seed_model,
                                 seed_cold=args.seed_cold)
                write_json(out / f"{model}_{name}_{pl}.json", r.data)
                docs.append(r.data)
                print(line(name, model, r.data), flush=True)
            doc = merge(docs)
            write_json(out / f"{model}_{name}.json", doc)
            if args.figure and name == "all":
                ds.plot_dexterity(doc, ROOT / "docs" / f"dexterity_{model}.png")
            rows.append(line(name, model, doc))
            print(rows[-1], flush=True)
    print("\n".join(rows))
    print(json.dumps({"written": str(out)}))


if __name__ == "__main__":
    main()
