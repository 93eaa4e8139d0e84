"""Dexterous-workspace demonstration (paper section V-B), simulated.

Target: on the tube's main axis displaced 25 mm upwards (+x is up, docs/model.md 'Frames and conventions'), i.e.
(0.025, 0, z_t), r = 25 mm inside the paper's dexterous band d < r < r_d - d (r_d = 64.7 mm
for 90 deg bending). z_t = 95.0 mm: the constant-curvature tube tip with 25 mm lateral
deflection is at z = l sin k / k = 97.38 mm (k = 0.5026 rad), but a target ON that tip
surface is degenerate for the closed form (it returns s* = 0: the bare tube tip "approaches
from any direction"). 2.4 mm inside that surface the chain must be extended and the closed
form has genuine solutions (5 front-view and 6 side-view directions of 12 with 4 balls);
`--z 0.09738` reproduces the on-surface target.

Approach directions: 12 around the full circle in the front-view plane (x-y,
v = (cos a, sin a, 0)) and in the side-view plane (x-z, v = (cos a, 0, sin a)). For each:
* closed form (section III-B, chain length free in (0, n d]);
* mechanics IK with the magnet fixed at its problem-file position (field model of the file);
* mechanics IK with the magnet placed (--place-magnet) in the [ik] region of
  problems/dexterity.toml, with the exact cylinder field (the magnet comes close: see
  docs/model.md, 'The external magnet's field').

Writes out/dexterity/{results.json, table.csv, table.md, summary.md, dexterity.png}.

    python scripts/dexterity_demo.py [--models sequential,coupled] [--plot-only]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

from hybrid_casadi import closedform as cf  # noqa: E402
from hybrid_casadi.ik import ik_result  # noqa: E402
from hybrid_casadi.plots import _draw_view  # noqa: E402
from hybrid_casadi.problem import load_problem  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "dexterity"
ANGLES = np.arange(0, 360, 30)
PLANES = {"front": lambda a: (math.cos(a), math.sin(a), 0.0),
          "side": lambda a: (math.cos(a), 0.0, math.sin(a))}
POS_TOL_MM, DIR_TOL_DEG = 0.1, 0.5
STARTS = 1  # cold IK starts per goal (`--starts`); more find more, at a multiple of the time


def target_z(length: float, lateral: float = 0.025) -> float:
    k = brentq(lambda k: length * (1 - math.cos(k)) / k - lateral, 1e-6, 2.33)
    return length * math.sin(k) / k


def plane_angle(plane: str, v) -> float:
    """In-plane angle of a direction (deg, [0, 360)): front atan2(y, x), side atan2(z, x)."""
    v = np.asarray(v, float)
    j = 1 if plane == "front" else 2
    return math.degrees(math.atan2(v[j], v[0])) % 360.0


def out_of_plane_deg(plane: str, v) -> float:
    v = np.asarray(v, float) / np.linalg.norm(v)
    j = 2 if plane == "front" else 1
    return math.degrees(math.asin(min(1.0, abs(v[j]))))


def row_from(plane, a_deg, method, model, r, goal, seconds):
    row = {"plane": plane, "requested_deg": float(a_deg), "method": method, "model": model,
           "status": r["status"], "reached_deg": None, "out_of_plane_deg": None,
           "direction_error_deg": None, "position_error_mm": None, "magnet_distance_mm": None,
           "tension_N": None, "phi_deg": None, "seconds": round(seconds, 2),
           "reason": (r.get("reason") or "")[:200]}
    if r.get("tip_direction") is not None:
        row["reached_deg"] = round(plane_angle(plane, r["tip_direction"]), 2)
        row["out_of_plane_deg"] = round(out_of_plane_deg(plane, r["tip_direction"]), 2)
    if r.get("direction_error") is not None:
        row["direction_error_deg"] = round(math.degrees(r["direction_error"]), 3)
        row["position_error_mm"] = round(1e3 * r["position_error"], 3)
    if r.get("magnet"):
        row["magnet_distance_mm"] = round(1e3 * float(np.linalg.norm(
            np.asarray(r["magnet"]["position"]) - goal)), 1)
    if r.get("tendon_tensions") is not None:
        row["tension_N"] = round(float(r["tendon_tensions"][0]), 3)
        row["phi_deg"] = round(math.degrees(float(r["base_rotation"])), 1)
    return row


def solve_all(problem, models, goal):
    exact = replace(problem, magnet=replace(problem.magnet, field="exact"))
    rows, fwd = [], {}
    for plane, vec in PLANES.items():
        for a in ANGLES:
            v = vec(math.radians(a))
            t0 = time.perf_counter()
            r = cf.ik_result(problem, goal, v, paper_checks=False)
            rows.append(row_from(plane, a, "closed-form", "closed-form", r, goal,
                                 time.perf_counter() - t0))
            if r["status"] == "solved":
                fwd[(plane, int(a), "closed-form", "closed-form")] = r["forward"]
            for model in models:
                for method, prob, place in (("fixed magnet", problem, False),
                                            ("placed magnet (exact field)", exact, True)):
                    t0 = time.perf_counter()
                    r = ik_result(prob, goal, v, model=model, place_magnet=place, max_starts=STARTS)
                    row = row_from(plane, a, method, model, r, goal, time.perf_counter() - t0)
                    rows.append(row)
                    fwd[(plane, int(a), method, model)] = r["forward"]
                    print(f"{plane:5s} {a:3d} {method:28s} {model:10s} {row['status']:11s} "
                          f"reached {row['reached_deg']} deg, pos err {row['position_error_mm']} mm,"
                          f" dir err {row['direction_error_deg']} deg, magnet "
                          f"{row['magnet_distance_mm']} mm ({row['seconds']} s)", flush=True)
    return rows, fwd


def mark_degenerate(rows, fwd):
    """The closed form may return s* = 0 (no chain extended) when the target lies on the
    tube's tip surface: the 'approach direction' of a zero-length chain is arbitrary, so such
    a solution is reported as degenerate and not counted as met (a closedform.py issue:
    its docstring says s* in (0, n d])."""
    for r in rows:
        f = fwd.get((r["plane"], int(r["requested_deg"]), r["method"], r["model"]))
        if r["method"] == "closed-form" and f is not None:
            r["chain_mm"] = round(1e3 * float(f.get("chain_length") or 0.0), 3)
            if r["status"] == "solved" and r["chain_mm"] < 1e-6:
                r["status"] = "degenerate (s*=0)"
        else:
            r.setdefault("chain_mm", None)


def write_tables(rows, goal):
    OUT.mkdir(parents=True, exist_ok=True)
    keys = list(rows[0]) + [k for k in ("chain_mm",) if k not in rows[0]]
    with open(OUT / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    def fmt(x):
        return "" if x is None else (f"{x:g}" if isinstance(x, float) else str(x))

    cols = ["plane", "requested_deg", "method", "model", "status", "chain_mm", "reached_deg",
            "out_of_plane_deg", "direction_error_deg", "position_error_mm",
            "magnet_distance_mm", "tension_N", "phi_deg"]
    lines = [f"Target {np.round(np.asarray(goal) * 1e3, 2).tolist()} mm. Directions: front "
             "v = (cos a, sin a, 0), side v = (cos a, 0, sin a). Errors are those of a forward "
             "re-solve from the found inputs; magnet distance is centre to target.", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    (OUT / "table.md").write_text("\n".join(lines) + "\n")


def _solved(row):
    return row["status"] == "solved"


def _near(row, pos_mm=2.0):
    return row["position_error_mm"] is not None and row["position_error_mm"] <= pos_mm


def figure(problem, rows, fwd, goal, models):
    methods = [("closed-form", "closed-form")] + [
        (m, model) for model in models for m in ("fixed magnet", "placed magnet (exact field)")]
    fig, axes = plt.subplots(2, len(methods), figsize=(4.6 * len(methods), 9.0), squeeze=False)
    cmap = plt.get_cmap("hsv")
    for i, plane in enumerate(PLANES):
        for j, (method, model) in enumerate(methods):
            ax = axes[i, j]
            sel = [r for r in rows if r["plane"] == plane and r["method"] == method
                   and r["model"] == model]
            n_ok = 0
            for r in sel:  # unmet but stable and within 2 mm: faint grey, for context
                f = fwd.get((plane, int(r["requested_deg"]), method, model))
                if f is not None and not _solved(r) and _near(r) and f.get("stable"):
                    _draw_view(ax, f, problem, plane, color="0.55", alpha=0.25, magnet=False)
            for r in sel:
                f = fwd.get((plane, int(r["requested_deg"]), method, model))
                if f is None or not _solved(r):
                    continue
                n_ok += 1
                _draw_view(ax, f, problem, plane, color=cmap(r["requested_deg"] / 360.0),
                           alpha=0.8, magnet=False)
            gi, gj = (0, 1) if plane == "front" else (2, 0)
            g = np.asarray(goal) * 1e3
            for r in sel:  # requested directions: arrows into the target, green when met
                a = math.radians(r["requested_deg"])
                v = np.asarray(PLANES[plane](a))[[gi, gj]]
                c = "green" if _solved(r) else "0.6"
                tail = g[[gi, gj]] - 14 * v
                ax.annotate("", xy=tail + 9 * v, xytext=tail,
                            arrowprops={"arrowstyle": "-|>", "color": c, "lw": 1.0,
                                        "mutation_scale": 7})
            ax.plot(g[gi], g[gj], "*", ms=14, mfc="gold", mec="k", zorder=10)
            # the straight tube and its base, for reference
            ax.plot([0, 0] if plane == "front" else [0, problem.tube.length * 1e3],
                    [0, 0], "k+", ms=8)
            ax.set_title(f"{plane} view, {method}\n({model}): {n_ok}/{len(sel)} directions met",
                         fontsize=9)
            if plane == "front":
                ax.set_xlim(-45, 60)
                ax.set_ylim(-55, 55)
            else:
                ax.set_xlim(-5, 125)
                ax.set_ylim(-30, 75)
            ax.set_aspect("equal", adjustable="box")
            ax.grid(alpha=0.3)
    fig.suptitle("Simulated dexterity demonstration (paper V-B): target (gold star) 25 mm above "
                 "the axis; arrows = requested approach directions (green = met within 0.1 mm / "
                 "0.5 deg)\ncolour = requested angle; faint grey = not met but stable and within "
                 "2 mm; closed form: s* = 0 (degenerate, no chain) not counted", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT / "dexterity.png", dpi=130)
    plt.close(fig)


def summarize(rows, models, goal):
    def count(plane, method, model, pred):
        sel = [r for r in rows if r["plane"] == plane and r["method"] == method
               and r["model"] == model]
        ok = [int(r["requested_deg"]) for r in sel if pred(r)]
        return ok, len(sel)

    out = ["# Dexterity demonstration (simulated, paper V-B)", "",
           f"Target ({1e3 * goal[0]:.1f}, {1e3 * goal[1]:.1f}, {1e3 * goal[2]:.2f}) mm, "
           "12 approach directions per plane. 'met' = solved (forward re-solve within 0.1 mm "
           "and 0.5 deg, stable).", ""]
    for plane in PLANES:
        for method, model in [("closed-form", "closed-form")] + [
                (m, mo) for mo in models for m in ("fixed magnet", "placed magnet (exact field)")]:
            ok, n = count(plane, method, model, _solved)
            near, _ = count(plane, method, model, _near)
            out.append(f"- {plane} view, {method} ({model}): {len(ok)}/{n} met "
                       f"({', '.join(map(str, ok)) or 'none'} deg); within 2 mm: {len(near)}/{n}")
    return out


# Interpretation of the default run (z_t = 95 mm, sequential, problems/dexterity.toml);
# the counts above it in summary.md are recomputed on every run.
PARAGRAPH = """\
## What the mechanics reaches, and why not the rest

(The counts and angles above are computed by this run; this paragraph explains them.)
With a fixed-length tube and n extended balls, even the closed form cannot give the paper's
continuous front-view circle here: the tube tip must sit at p_g - s* v with 0 < s* <= n d on
the tube's tip surface, which only works for directions pointing back towards the axis. (On
the surface itself the closed form returns s* = 0 for every direction it "solves", a degenerate
answer, not counted.) The mechanics does less than the closed form. With the magnet at its
problem-file position (field 5-7 mT at the chain against ~110 mT between touching balls) the
chain barely turns away from the tube tangent, so essentially no direction is met: the chain
does not align with the field as the closed form assumes. Placing the magnet (exact cylinder
field, it comes within 65-70 mm of the target) meets a few directions around "pointing back at
the axis" and comes within 2 mm of several more; for the others the magnet ends on the boundary
of its allowed region and the field it makes there is too weak to bend the column 20-40 deg
away from the tube tangent. Directions with the chain pointing down and back are met only at
saddle points of the energy (reported unstable, hence not solved): the chain would snap to the
other branch. That is the paper's chain-up/chain-down switch seen in the mechanics: the
directions between the two stable families cannot be held by a stable chain. A full circle
would need the chain length (extended_balls) or the tube insertion (base position) as IK inputs,
or a magnet allowed closer than the keep-out region lets it come.
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problem", default=str(ROOT / "problems" / "dexterity.toml"))
    ap.add_argument("--models", default="sequential")
    ap.add_argument("--z", type=float, default=0.095,
                    help="target z (m); default 95 mm, 2.4 mm inside the tube's tip surface")
    ap.add_argument("--plot-only", action="store_true", help="re-plot from results.json")
    ap.add_argument("--starts", type=int, default=1, help="cold IK starts per goal (see ik.START_VARIANTS)")
    args = ap.parse_args(argv)
    global STARTS
    STARTS = max(1, args.starts)
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    problem = load_problem(args.problem)
    problem = replace(problem, solver=replace(problem.solver, nodes=20))
    goal = np.array([0.025, 0.0, args.z])
    OUT.mkdir(parents=True, exist_ok=True)
    if args.plot_only:
        data = json.loads((OUT / "results.json").read_text())
        rows = data["rows"]
        fwd = {tuple(k.split("|")[:1] + [int(k.split("|")[1])] + k.split("|")[2:]): v
               for k, v in data["forward"].items()}
        models = data["models"]
    else:
        t0 = time.perf_counter()
        rows, fwd = solve_all(problem, models, goal)
        print(f"all solves: {time.perf_counter() - t0:.1f} s")
        (OUT / "results.json").write_text(json.dumps({
            "goal": goal.tolist(), "models": models, "rows": rows,
            "forward": {f"{k[0]}|{k[1]}|{k[2]}|{k[3]}": v for k, v in fwd.items()}}))
    mark_degenerate(rows, fwd)
    write_tables(rows, goal)
    figure(problem, rows, fwd, goal, models)
    lines = summarize(rows, models, goal)
    text = "\n".join(lines) + "\n\n" + PARAGRAPH
    (OUT / "summary.md").write_text(text)
    print(text)
    print(f"wrote {OUT}/table.csv, table.md, summary.md, dexterity.png")


if __name__ == "__main__":
    main()
