"""Dexterity on the mechanics model: a circle of approach directions at one target, solved
as a continuation (paper section V-B, Fig. 6; docs/dexterity.md).

`solve_circle` is the unit of work (one target, one plane, K directions, one model and one
set of free inputs; deterministic; the IK NLPs are built once per process, `hybrid_casadi.ik`
caches them). For each requested direction v_a (front plane x-y: (cos a, sin a, 0); side
plane z-x: (sin a, 0, cos a)):

1. **Continuation, both ways round.** Directions are visited in order a_0, a_1, ...; each
   starts from its neighbour's solution (the same NLP structure, its primal point and
   multipliers, through the soft-then-stiff objective continuation of `ik._continuation`).
   A second sweep runs the other way round for the directions still unmet, so a family is
   followed from either side until it ends.
2. **Systematic cold starts**, where no neighbour helps: the (extension, insertion) pairs of
   `ik.rank_extensions` (how well the closed form places the tube tip one chain length
   behind the goal, then the least fold between the tube's tip tangent and v), each with
   the magnet starts of `ik.magnet_starts` (on the chain's axis ahead of the goal, then
   beside it away from the tube).
3. **Mirror images.** The robot (one tendon), gravity along x and the target on the x-z
   plane are symmetric under y -> -y (positions and dipoles mirrored as polar vectors,
   phi -> -phi - 2 theta_t): a solution at angle a gives a start at its mirror direction
   (front plane: -a; side plane: the same a, with the magnet on the other side).

Only a stable forward re-solve within 0.1 mm and 0.5 degree counts (`status` "solved"); an
unmet direction keeps the closest stable pose found, with the reason. Each entry also says
where its family ends (`family_end`): the outcome of the continuation step that left it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import replace

import numpy as np

from . import ik as ikmod
from .params import Problem
from .results import Result
from .solve import ipopt_print_level
from .validation import ProblemError

PLANES = ("front", "side")
LOG = logging.getLogger(__name__)


def direction_of(plane: str, angle: float) -> np.ndarray:
    """Unit approach direction of a plane's angle (rad): front (cos a, sin a, 0), side
    (sin a, 0, cos a) (docs/interface.md, `dexterity`)."""
    if plane == "front":
        return np.array([math.cos(angle), math.sin(angle), 0.0])
    if plane == "side":
        return np.array([math.sin(angle), 0.0, math.cos(angle)])
    raise ProblemError(f"--plane: expected front, side or both, got {plane!r}")


def mirror_inputs(problem: Problem, entry: dict) -> dict:
    """The y -> -y mirror image of a solution's inputs (a start, not a solution)."""
    theta = problem.tube.tendons[0].angle
    m = entry["magnet"]
    return {"tensions": list(entry["tendon_tensions"]), "phi": -entry["base_rotation"] - 2 * theta,
            "insertion": entry["insertion"], "extended_balls": entry["extended_balls"],
            "magnet_position": [m["position"][0], -m["position"][1], m["position"][2]],
            "magnet_direction": [m["direction"][0], -m["direction"][1], m["direction"][2]]}


def _valid(out: dict | None) -> bool:
    return out is not None and out.get("forward") is not None and \
        out["forward"]["status"] == "solved" and bool(out["forward"]["stable"])


def _better(new: dict, old: dict | None) -> bool:
    return old is None or new["status"] == "solved" and old["status"] != "solved" or \
        (old["status"] != "solved" and ikmod._score(new) < ikmod._score(old))


def why_not(problem: Problem, out: dict) -> str:
    """Why a continuation step did not stay on its family: 'stability lost', 'bound hit'
    (which), 'fold contact' (a ball against the tube's end face or rim), or 'not converged'."""
    fwd = out.get("forward") or {}
    contacts = [c for c in fwd.get("active_contacts") or [] if "tube" in str(c) or "tip" in str(c)]
    bounds = ikmod.bounds_active(problem, out)
    if fwd.get("status") == "solved" and fwd.get("stable") is False:
        return "stability lost (the equilibrium that meets the goal is a saddle)"
    if contacts:
        return f"fold contact ({contacts[0]})"
    if bounds:
        return "bound hit: " + "; ".join(bounds)
    if out.get("reason"):
        return "not met: " + out["reason"]
    return "not converged"


def solve_direction(problem: Problem, goal, v, model: str, free: frozenset[str],
                    hints=(), neighbours=(), max_cold: int = 2) -> tuple[dict, list]:
    """One direction: warm starts from `neighbours` (solved entries with their reports),
    then the `hints` (input dicts), then up to `max_cold` ranked cold candidates (each with
    both magnet starts). Returns the best attempt and the list of continuation outcomes."""
    best, steps = None, []

    def consider(out):
        nonlocal best
        if _better(out, best):
            best = out
        return out["status"] == "solved"

    for nb in neighbours:
        prob_n = _with_extension(problem, nb["extended_balls"])
        out = ikmod._attempt(prob_n, goal, v, model, free, False, 0, from_rep=nb["_rep"],
                             from_dir=nb["direction"])
        out["start"] = f"continuation from {math.degrees(nb['angle']):.1f} deg"
        steps.append((nb["angle"], out))
        if consider(out):
            return best, steps
    for hint in hints:
        out = _cold(problem, goal, v, model, free, hint)
        out["start"] = hint.get("label", "hint")
        if consider(out):
            return best, steps
    if max_cold > 0:
        ranked = ikmod.rank_extensions(problem, goal, v, free)
        for cand in ranked[:max_cold]:
            for j, mag in enumerate(ikmod.magnet_starts(problem, goal, v, cand["tube_tip"])):
                if "magnet-position" not in free and j > 0:
                    break
                hint = dict(cand) | (mag if "magnet-position" in free else {
                    "magnet_position": list(problem.magnet.position),
                    "magnet_direction": list(problem.magnet.direction)})
                out = _cold(problem, goal, v, model, free, hint)
                out["start"] = (f"cold: {cand['extended_balls']} balls, insertion "
                                f"{1e3 * cand['insertion']:.1f} mm, magnet {'ahead' if j == 0 else 'beside'}")
                if consider(out):
                    return best, steps
    return best, steps


def _with_extension(problem: Problem, n: int) -> Problem:
    return replace(problem, chain=replace(problem.chain, extended_balls=int(n)))


def _cold(problem, goal, v, model, free, hint) -> dict:
    prob_n = _with_extension(problem, hint["extended_balls"])
    if "magnet-direction" not in free or "magnet-position" not in free:
        hint = dict(hint)
        if "magnet-position" not in free:
            hint["magnet_position"] = list(problem.magnet.position)
        if "magnet-direction" not in free:
            hint["magnet_direction"] = list(problem.magnet.direction)
    if "insertion" not in free:
        hint = dict(hint) | {"insertion": 0.0}
    if "tension" not in free:
        hint = dict(hint) | {"tensions": [t.tension for t in problem.tube.tendons]}
    if "rotation" not in free:
        hint = dict(hint) | {"phi": problem.tube.base_rotation}
    return ikmod._attempt(prob_n, goal, v, model, free, False, 0, hint=hint)


def _entry(plane: str, angle: float, v, out: dict, seconds: float) -> dict:
    """One entry of dexterity.json's "directions" (docs/interface.md), SI units."""
    fwd = out.get("forward") or {}
    e = {"plane": plane, "angle": float(angle), "direction": [float(c) for c in v],
         "status": out["status"], "reason": out.get("reason"),
         "tendon_tensions": out["tendon_tensions"], "base_rotation": out["base_rotation"],
         "insertion": out["insertion"], "extended_balls": out["extended_balls"],
         "magnet": out["magnet"], "magnet_clearance": out.get("magnet_clearance"),
         "tip": out["tip"], "tip_direction": out["tip_direction"],
         "position_error": out["position_error"], "direction_error": out["direction_error"],
         "stable": out["stable"], "family": out.get("family"),
         "balls": fwd.get("balls"), "dipoles": fwd.get("dipoles"),
         "tube_tip": fwd.get("tube_tip"), "centerline": fwd.get("centerline"),
         "warnings": out.get("warnings", []), "start": out.get("start"),
         "seconds": float(seconds), "family_end": None}
    return e


def solve_circle(problem: Problem, target, plane: str, directions: int, model: str = "sequential",
                 free=None, *, max_cold: int = 2, both_ways: bool = True,
                 mirrors: bool = True) -> list[dict]:
    """Solve K approach directions around one plane's circle at ``target`` (one task).

    Parameters
    ----------
    problem : Problem
        The robot, magnet and ``[ik]`` bounds (its inputs start the inputs that are not
        free); the caller chooses ``magnet.field`` ("exact" near the robot).
    target : (3,) array_like
        The goal for the distal ball's centre, m.
    plane : {"front", "side"}
        Front: directions (cos a, sin a, 0); side: (sin a, 0, cos a), a = 2 pi k / K.
    directions : int
        K >= 1.
    model : {"sequential", "coupled"}
    free : str or iterable of str, optional
        Free inputs (`hybrid_casadi.ik.FREE_NAMES`); default tension, rotation,
        magnet-direction.
    max_cold : int
        Ranked cold (extension, insertion) candidates per direction where no neighbour helps.
    both_ways, mirrors : bool
        The backward sweep and the mirror-image starts (see the module docstring).

    Returns
    -------
    list of dict
        One entry of dexterity.json's "directions" per angle, in angle order (m, rad, N);
        ``family_end`` says, for a solved entry whose neighbour is not on its family, why
        the continuation stopped there.
    """
    if model not in ("sequential", "coupled"):
        raise ProblemError(f"dexterity: --model must be sequential or coupled, got {model!r}")
    if not isinstance(directions, int | np.integer) or directions < 1:
        raise ProblemError(f"dexterity: --directions must be a positive integer, got {directions!r}")
    free = ikmod.parse_free(free)
    goal = np.asarray(target, float)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise ProblemError("dexterity: --target needs three finite numbers (m)")
    K = int(directions)
    angles = [2 * math.pi * k / K for k in range(K)]
    vs = [direction_of(plane, a) for a in angles]
    best: list[dict | None] = [None] * K
    steps: dict[int, list] = {k: [] for k in range(K)}
    seconds = [0.0] * K

    def record(k, out, st, dt):
        seconds[k] += dt
        steps[k].extend(st)
        if out is not None and _better(out, best[k]):
            out["angle"] = angles[k]
            best[k] = out
        if out is not None:
            LOG.info("%s %s %.1f deg: %s (%s, %.1f s)", model, plane, math.degrees(angles[k]), out["status"],
                     out.get("start"), dt)

    def solved(k):
        return best[k] is not None and best[k]["status"] == "solved"

    def neighbour(j):
        b = best[j % K]
        if b is None or not _valid(b) or b["status"] != "solved" or "_rep" not in b:
            return []
        return [b]

    with ipopt_print_level(problem.solver.print_level):
        outside = ikmod.outside_reach(problem, goal, free)
        if outside is not None:
            raise ProblemError(f"dexterity: --target: {outside}")
        # sweep 1: a_0, a_1, ...: from the previous direction, else cold
        for k in range(K):
            t0 = time.perf_counter()
            out, st = solve_direction(problem, goal, vs[k], model, free, neighbours=neighbour(k - 1),
                                      max_cold=max(1, max_cold))
            record(k, out, st, time.perf_counter() - t0)
        for _ in range(2):  # sweeps the other way (and again if the mirrors found more)
            changed = False
            if both_ways:
                for k in range(K - 1, -1, -1):
                    if solved(k) or not neighbour(k + 1):
                        continue
                    t0 = time.perf_counter()
                    out, st = solve_direction(problem, goal, vs[k], model, free,
                                              neighbours=neighbour(k + 1), max_cold=0)
                    record(k, out, st, time.perf_counter() - t0)
                    changed |= solved(k)
                for k in range(K):  # and forwards once more from what the backward sweep found
                    if solved(k) or not neighbour(k - 1):
                        continue
                    t0 = time.perf_counter()
                    out, st = solve_direction(problem, goal, vs[k], model, free,
                                              neighbours=neighbour(k - 1), max_cold=0)
                    record(k, out, st, time.perf_counter() - t0)
                    changed |= solved(k)
            if mirrors and goal[1] == 0.0 and len(problem.tube.tendons) == 1:
                for k in range(K):
                    if solved(k):
                        continue
                    src = [(-k) % K] if plane == "front" else [(k - 1) % K, (k + 1) % K]
                    hints = [mirror_inputs(problem, best[j]) | {"label": f"mirror of {math.degrees(angles[j]):.1f} deg"}
                             for j in src if solved(j)]
                    if not hints:
                        continue
                    t0 = time.perf_counter()
                    out, st = solve_direction(problem, goal, vs[k], model, free, hints=hints, max_cold=0)
                    record(k, out, st, time.perf_counter() - t0)
                    changed |= solved(k)
            if not changed:
                break
    entries = []
    for k in range(K):
        out = best[k]
        e = _entry(plane, angles[k], vs[k], out, seconds[k])
        entries.append(e)
    _family_ends(problem, entries, steps, angles)
    return entries


def _family_ends(problem: Problem, entries: list[dict], steps: dict, angles) -> None:
    """Mark each solved entry whose next direction (either way) is not solved on the same
    family, with why the continuation step from it failed (`why_not`)."""
    K = len(entries)
    for k, e in enumerate(entries):
        if e["status"] != "solved" or K < 2:
            continue
        ends = []
        for step in (-1, 1):
            j = (k + step) % K
            nb = entries[j]
            if nb["status"] == "solved" and nb["family"] == e["family"]:
                continue
            tried = [out for a, out in steps[j] if a == angles[k]]
            if nb["status"] == "solved":
                why = f"the neighbour at {math.degrees(angles[j]):.1f} deg is {nb['family']}"
            elif tried:
                why = why_not(problem, tried[-1])
            else:
                why = "no continuation step tried"
            ends.append({"towards": float(angles[j]), "why": why})
        e["family_end"] = ends or None


def circle_summary(entries: list[dict]) -> dict:
    """Counts of a circle: met directions, per family, and the switches between families
    (the angles between two consecutive met directions of different families)."""
    met = [e for e in entries if e["status"] == "solved"]
    fams: dict[str, int] = {}
    for e in met:
        fams[str(e["family"])] = fams.get(str(e["family"]), 0) + 1
    switches = []
    K = len(entries)
    for k in range(K):
        a, b = entries[k], entries[(k + 1) % K]
        if a["status"] == b["status"] == "solved" and a["family"] != b["family"] and K > 1:
            switches.append({"between": [a["angle"], b["angle"]], "families": [a["family"], b["family"]]})
    return {"requested": K, "met": len(met), "met_by_family": fams, "switches": switches}


# ---------------------------------------------------------------------- the command's document
def dexterity_document(problem: Problem, target, plane: str = "both", directions: int = 24,
                       model: str = "sequential", free=None, **options) -> dict:
    """The ``dexterity.json`` object (docs/interface.md): every requested direction of the
    plane(s), the counts per plane (`circle_summary`), SI units."""
    from .document import to_document

    planes = PLANES if plane == "both" else (plane,)
    for pl in planes:
        direction_of(pl, 0.0)  # validates the name
    free_set = ikmod.parse_free(free)
    t0 = time.perf_counter()
    entries, summary = [], {}
    for pl in planes:
        es = solve_circle(problem, target, pl, directions, model, free_set, **options)
        entries.extend(es)
        summary[pl] = circle_summary(es)
    return {"target": [float(c) for c in target], "model": model, "free": sorted(free_set),
            "field": problem.magnet.field, "planes": list(planes), "directions_per_plane": int(directions),
            "problem": to_document(problem), "directions": entries, "summary": summary,
            "seconds": time.perf_counter() - t0,
            "units": {"length": "m", "angle": "rad", "force": "N", "insertion": "m",
                      "magnet_clearance": "m", "seconds": "s"}}


def plot_dexterity(doc: dict, path) -> None:
    """Fig. 6 of the paper, simulated: per plane, every met configuration overlaid (tube,
    balls, the magnet's centre and dipole), the requested directions (arrows into the target,
    green when met, grey otherwise) and the reached ones (black ticks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    planes = doc["planes"]
    fig, axes = plt.subplots(1, len(planes), figsize=(6.2 * len(planes), 6.0), squeeze=False)
    g = np.asarray(doc["target"]) * 1e3
    views = {"front": (0, 1, "x [mm] (up)", "y [mm]"), "side": (2, 0, "z [mm] (insertion axis)", "x [mm] (up)")}
    cmap = plt.get_cmap("hsv")
    for ax, pl in zip(axes[0], planes, strict=True):
        i, j, xl, yl = views[pl]
        es = [e for e in doc["directions"] if e["plane"] == pl]
        met = [e for e in es if e["status"] == "solved"]
        for e in met:
            c = cmap(e["angle"] / (2 * math.pi))
            ls = "-" if e["family"] != "chain_down" else "--"
            if e.get("centerline"):
                cl = np.asarray(e["centerline"])[:, 1:] * 1e3
                ax.plot(cl[:, i], cl[:, j], ls, color=c, lw=1.2, alpha=0.8)
            if e.get("balls"):
                n_out = e["extended_balls"]
                for b in (np.asarray(e["balls"]) * 1e3)[-n_out:]:
                    ax.add_patch(Circle((b[i], b[j]), 1.5875, fc=c, ec="k", lw=0.3, alpha=0.7))
            mp = np.asarray(e["magnet"]["position"]) * 1e3
            md = np.asarray(e["magnet"]["direction"])
            ax.plot(mp[i], mp[j], "s", color=c, ms=4, alpha=0.8)
            ax.annotate("", xy=(mp[i] + 8 * md[i], mp[j] + 8 * md[j]), xytext=(mp[i], mp[j]),
                        arrowprops={"arrowstyle": "-|>", "color": c, "lw": 0.8})
        for e in es:
            v = np.asarray(e["direction"])[[i, j]]
            tail = g[[i, j]] - 16 * v
            ax.annotate("", xy=tail + 11 * v, xytext=tail,
                        arrowprops={"arrowstyle": "-|>", "color": "green" if e["status"] == "solved" else "0.7",
                                    "lw": 1.0, "mutation_scale": 7})
            if e["status"] == "solved":
                w = np.asarray(e["tip_direction"])[[i, j]]
                ax.plot([g[i] + 3 * w[0], g[i] + 7 * w[0]], [g[j] + 3 * w[1], g[j] + 7 * w[1]], "k-", lw=0.8)
        ax.plot(g[i], g[j], "*", ms=14, mfc="gold", mec="k", zorder=10)
        s = doc["summary"][pl]
        fams = ", ".join(f"{k} {n}" for k, n in sorted(s["met_by_family"].items())) or "none"
        ax.set_title(f"{pl} view: {s['met']}/{s['requested']} directions met ({fams})\n"
                     f"{doc['model']}, field {doc['field']}; solid chain_up, dashed chain_down", fontsize=9)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Dexterity at the target {np.round(g, 1).tolist()} mm (gold star): arrows = requested "
                 "approach directions\n(green: met within 0.1 mm / 0.5 deg, stable; black ticks: reached); "
                 "squares = magnet centres with their dipoles; colour = requested angle", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


class DexterityResult(Result):
    """A dexterity run (``hybrid-casadi dexterity``, ``DIR/dexterity.json``).

    Attributes: ``directions`` (list of dicts, one per requested direction: ``plane``,
    ``angle`` rad, ``status``, the inputs found, ``tip`` m, errors, ``stable``, ``family``);
    ``summary`` (per plane: ``requested``, ``met``, ``met_by_family``, ``switches``).
    """

    @property
    def directions(self) -> list[dict]:
        return self.data["directions"]

    @property
    def summary(self) -> dict:
        return self.data["summary"]

    def met(self, plane: str) -> list[float]:
        """Angles (rad) of the met directions of a plane."""
        return [e["angle"] for e in self.directions if e["plane"] == plane and e["status"] == "solved"]

    def summary_text(self) -> str:
        lines = [f"dexterity at {[round(1e3 * c, 2) for c in self.data['target']]} mm, "
                 f"{self.data['model']}, field {self.data['field']}, free {','.join(self.data['free'])}"]
        for pl, s in self.summary.items():
            fams = ", ".join(f"{k}: {n}" for k, n in sorted(s["met_by_family"].items())) or "none"
            sw = "; ".join(f"{math.degrees(a):.1f}-{math.degrees(b):.1f} deg" for a, b in
                           (x["between"] for x in s["switches"])) or "none"
            lines.append(f"  {pl}: {s['met']}/{s['requested']} met ({fams}); family switches: {sw}")
        return "\n".join(lines)
