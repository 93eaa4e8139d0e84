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
    best, steps, tried = None, [], []

    def consider(out):
        nonlocal best
        tried.append(attempt_summary(problem, out))
        if _better(out, best):
            best = out
        best["_attempts"] = tried
        return out["status"] == "solved"

    for nb in neighbours:  # with "walk_from": a solution at that target (m), walked to this one
        prob_n = _with_extension(problem, nb["extended_balls"])
        out = ikmod._attempt(prob_n, goal, v, model, free, False, 0, from_rep=nb["_rep"],
                             from_dir=nb["direction"], from_goal=nb.get("walk_from"))
        out["start"] = (f"continuation from {math.degrees(nb['angle']):.1f} deg" if nb.get("walk_from") is None
                        else f"{WALKED} ({', '.join(f'{1e3 * c:.1f}' for c in nb['walk_from'])}) mm")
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


SEED_STRIDE = 3
"""In a seeded circle's first sweep the seed start is tried at every SEED_STRIDE-th direction
only (a_0, a_3, ...; the others by continuation from the previous one); the seeds of the
directions still unmet after the sweeps both ways are tried then (`solve_circle`'s
``seed_stride``). A failed seeded coupled attempt costs about 100 s (`_seeded_coupled`'s
homotopy), a continuation step a second: on the coupled front circle at r = 1.6 mm (paper
robot, every input free, exact field) nine seeds at 0-120 deg failed in 900 of the circle's
937 s before the one at 135 deg met and continuation did the rest. The same circle, the two
runs at once on the 2 cores: 244.6 s with a stride of 3 against 501.5 s with 1, 24/24 both
(2026-12-21)."""


SEED_UNMET = False
"""Whether a coupled circle starts a direction from its sequential seed entry when that entry
did not meet the goal (its closest pose). False: those directions get continuation from
their coupled neighbours and the mirror images only, no seeded attempt and no ranked cold
start (`solve_circle`'s ``seed_unmet``). Measured before the rule (2026-12-21): in the coupled
map with insertion (384 directions, docs/workspace.md) and the three coupled dexterity circles
(72), none of the 130 directions whose sequential seed was unmet was met by the coupled
circle's search, from any start (one was met afterwards by the map's fill pass, which walks a
neighbouring circle's solution and does not use seeds), and they took 7577 of the map's 9429 s
of circle task time; the no-insertion map's front circle at r = 1.6 mm (every seed unmet) took
1101 s for 0 of 24 (105 s with the rule, 0 of 24). In the first map with the rule (coupled, no
insertion) 8 directions with an unmet seed were met by continuation or a mirror image."""


CLOSEST_POSE_CONTINUATION = True
"""Whether the continuation around a circle also starts from an unmet direction's closest
pose (an IK point that converged but does not meet its goal: the family ended before it).
False: from an unmet direction only where its IK point meets the goal (a saddle of a family
that may become stable again, or a pose too close to the magnet); a direction whose only
neighbour is a closest pose waits for the gap's ranked cold start, the mirror images and the
continuation from the other side. Measured on the sequential maps (docs/performance.md,
'Unmet directions'): with insertion 0.86x the task time, 328 against 330 of 384 met; without
insertion (the first 12 tasks) 0.56x, 13 against 17 met (a whole 3-direction arc lost). So
it stays True: the continuation through closest poses finds the short arcs of sparse maps."""


SEEDED = "sequential seed"
"""The ``start`` of a coupled attempt begun at its sequential seed entry's inputs: "sequential
seed (met)" or "sequential seed (unmet: its closest pose)"."""


NEIGHBOUR = "neighbouring circle"
"""The ``start`` of an attempt begun at the entry of the same angle of a finished circle at a
nearby target (`solve_circle`'s ``neighbour_entries``: the workspace's continuation in r):
"neighbouring circle (met)" or "neighbouring circle (unmet: its closest pose)"."""


def seed_hint(problem: Problem, entry: dict, source: str = SEEDED) -> dict | None:
    """The start a sequential circle's entry gives the coupled IK at the same direction: its
    inputs (tensions N, phi rad, insertion m, extended balls, magnet pose m), as
    `solve_direction`'s ``hints`` take them; None for a direction no start reached (no pose).

    The coupled model differs from the sequential one only by the chain's load on the tube
    (paper section III: the inside balls in the lumen, the wire's reaction), so a met
    sequential pose is within that load's deflection of a coupled one; an unmet entry's
    closest pose (a saddle or a stable pose off the goal) is a start near a family, which
    `solve_circle` tries only with ``seed_unmet`` (`SEED_UNMET`)."""
    if entry.get("start") is None or entry.get("tip") is None:
        return None
    met = entry["status"] == "solved"
    m = entry["magnet"]
    return {"tensions": list(entry["tendon_tensions"]), "phi": float(entry["base_rotation"]),
            "insertion": float(entry["insertion"]), "extended_balls": int(entry["extended_balls"]),
            "magnet_position": list(m["position"]), "magnet_direction": list(m["direction"]),
            "label": f"{source} ({'met' if met else 'unmet: its closest pose'})"}


def seed_summary(entry: dict) -> dict:
    """The ``seed`` field of a seeded coupled entry: the sequential entry's ``status``, ``start``,
    ``family``, ``position_error`` (m), ``direction_error`` (rad), ``stable`` and ``seconds`` (s)."""
    return {"model": "sequential"} | {k: entry.get(k) for k in ("status", "start", "family", "position_error",
                                                                "direction_error", "stable", "seconds")}


def _with_extension(problem: Problem, n: int) -> Problem:
    return replace(problem, chain=replace(problem.chain, extended_balls=int(n)))


def _cold(problem, goal, v, model, free, hint) -> dict:
    prob_n = _with_extension(problem, hint["extended_balls"])
    hint = _fixed_inputs(problem, free, hint)
    if model == "coupled" and str(hint.get("label", "")).startswith(SEEDED):
        return _seeded_coupled(prob_n, goal, v, free, hint)
    return ikmod._attempt(prob_n, goal, v, model, free, False, 0, hint=hint)


def _fixed_inputs(problem, free, hint) -> dict:
    """The hint with every input that is not free at its problem value."""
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
    return hint


SEED_PULL = (4.0, 3.0, 2.2, 1.6, 1.25, 1.0)
"""Magnet distances (multiples of the seed's distance to the goal, capped at 0.95
ik.magnet_max_distance) of the stages of `_seeded_coupled`, farthest first."""


SEED_FAILED_HOLD = "skip"
"""What `_seeded_coupled` does at a stage whose held-magnet solve does not converge
(`ik.converged_point`): "stop" ends the homotopy there; "skip" goes on to the next stage from
the last held solve that converged (no release at the failed one; with none, it stops);
"continue" (the code before 2026-12-21) releases there and starts the next stage from it.
The last stage is released whatever its held solve did (as before: the attempt's last chance)."""
SEED_RELEASE_FALLBACK_LAST_ONLY = True
"""`_seeded_coupled` releases the magnet warm only (no cold-type continuation after a failed
warm release, `ik._direction_path`'s ``cold_fallback``) at every stage but the last."""


def _seeded_coupled(problem: Problem, goal, v, free: frozenset[str], hint: dict) -> dict:
    """A coupled IK attempt started at a sequential solution's inputs (``hint``), through a
    homotopy in the magnet's distance (`SEED_PULL`).

    The coupled model adds the chain's load on the tube (paper section III). With the magnet
    a few centimetres from the chain that load is large: at a sequential front-view pose
    (magnet 33 mm from the goal, exact field) no coupled equilibrium is found from the
    sequential state at the same inputs, and the coupled tip is 6 mm off with the magnet 4
    times as far, 34 mm off at 3 times. So: the magnet is moved away from the goal along
    the line through its seed position, the coupled forward statics is solved there from the
    sequential state (the load is small there), the coupled IK (the magnet held) is solved
    from that equilibrium, and then warm (`ik.solve_ik`'s ``from_rep``) at each nearer
    magnet distance back to the seed's. With the magnet free, it is released at each stage
    (farthest first; a capped warm step from the held solve, `ik._direction_path`: the
    uncapped warm release of `ik.RELEASE_WARM` ran into its 300 iterations at the first
    stage of the coupled front circle at (25, 0, 110) mm, 2026-12-21), and the first
    released pose that is met (stable, within 0.1 mm and 0.5 deg) is returned; else the best
    attempt (`ik.attempt_result`). Every stage's IK point meets the goal as well as it can (a
    least-squares objective), so a stage need not.

    A held solve that does not converge is not released and the next stage starts from the
    last held solve that did, and a failed warm release is redone by the cold-type
    continuation only at the last stage (`_magnet_homotopy`). Instrumented on the coupled
    front circle at (25, 0, 110) mm (2026-12-21, CPU time): the five seeded attempts took
    21-86 s each, most of it in releases at far stages that ended in the continuation's soft
    stage (150 iterations, 7-9 s each) and in held solves continued from a failed one; the
    met releases were warm ones at a nearer stage (0.2-2 s). With both rules 5.7-14 s each,
    the circle 67 s against 210 s, 24/24 both; the side circle 345 s, 18/24 (the code before:
    18/24 in 807 s and 20/24 in 1297 s of wall time in two runs, 2026-12-21).
    """
    goal = np.asarray(goal, float)
    ik = problem.ik
    mpos = np.asarray(hint["magnet_position"], float)
    d = float(np.linalg.norm(mpos - goal))
    u = (mpos - goal) / d if d > 0 else np.array([0.0, 0.0, 1.0])
    dists = []
    for f in SEED_PULL:
        dist = min(f * d, 0.95 * ik.magnet_max_distance) if f > 1 else d
        if not dists or dist < dists[-1] - 1e-9:
            dists.append(dist)
    stages = [goal + dist * u for dist in dists]
    return _magnet_homotopy(problem, goal, v, free, hint, stages, _coupled_start(problem, hint, stages[0]))


def _coupled_start(problem: Problem, hint: dict, magnet_position) -> dict:
    """The coupled IK's start at the homotopy's farthest stage (`_seeded_coupled`): the
    coupled equilibrium at the seed's inputs with the magnet at ``magnet_position``, solved
    from the sequential one there, as named IK variable blocks."""
    from .statics import get_model, solve_forward, structure_for

    L = problem.tube.length
    first = ikmod.with_inputs(ikmod._hinted(problem, hint | {"magnet_position": list(magnet_position)}),
                              hint["tensions"], hint["phi"], hint["magnet_direction"], magnet_position,
                              hint["insertion"])
    fm_s, rep_s, _, _ = solve_forward(first, "sequential", refine=False)
    st, nodes_s = structure_for(first, "coupled")
    fm = get_model(st, first.solver.tolerance, first.solver.max_iterations)
    pf = fm.parameters(first, nodes_s)
    seq = fm_s.var.unpack(rep_s.x)
    rep_f = fm.nlp.solve(fm.var.pack({k: x for k, x in seq.items() if k in fm.var.blocks}), pf, capped=False)
    values = fm.var.unpack(rep_f.x)
    n_c = fm.n_tube_rows
    values |= {"ik_tension": list(hint["tensions"]), "ik_phi": [float(hint["phi"])],
               "ik_magnet_direction": np.asarray(hint["magnet_direction"], float),
               "ik_magnet_position": np.asarray(magnet_position, float) / L,
               "ik_insertion": [float(hint["insertion"]) / L],
               "ik_lambda": np.concatenate([rep_f.lam_g[:n_c], rep_f.lam_g[fm.eq_rows]])}
    return values


def _magnet_homotopy(problem: Problem, goal, v, free: frozenset[str], hint: dict, stages, values: dict) -> dict:
    """The stages of `_seeded_coupled`: at each magnet position of ``stages`` (farthest
    first) the coupled IK with the magnet held (the first from ``values``, `_coupled_start`;
    then warm from the stage before), and with the magnet free its release from there; the
    first met release is returned, else the best attempt. A held solve that does not converge
    is not released (but at the last stage), and the next stage starts from the last one that
    did (`SEED_FAILED_HOLD`);
    only the last stage's release falls back to a cold-type continuation
    (`SEED_RELEASE_FALLBACK_LAST_ONLY`)."""
    if SEED_FAILED_HOLD not in ("skip", "stop", "continue"):
        raise ValueError(f"SEED_FAILED_HOLD: {SEED_FAILED_HOLD!r}: expected 'skip', 'stop' or 'continue'")

    def at(pos):
        return ikmod._hinted(problem, hint | {"magnet_position": list(pos)})

    rep, best, good = None, None, None  # good: the last held solve that converged
    for j, pos in enumerate(stages):
        held = at(pos)
        start = good if SEED_FAILED_HOLD == "skip" else rep
        if start is None:
            ikm, rep, inputs, p, _, sol = ikmod.solve_ik(held, goal, v, "coupled", free=free, initial=values,
                                                         hold_magnet=True)
        else:
            ikm, rep, inputs, p, _, sol = ikmod.solve_ik(held, goal, v, "coupled", free=free, from_rep=start,
                                                         from_dir=v, hold_magnet=True)
        last = j == len(stages) - 1
        if ikmod.converged_point(rep):
            good = rep
        elif SEED_FAILED_HOLD != "continue" and not last:
            if SEED_FAILED_HOLD == "skip" and good is not None:
                continue
            if best is None:  # nothing judged yet: this stage's point is the attempt's result
                out = ikmod.attempt_result(held, goal, v, "coupled", free, ikm, rep, inputs, p, sol) | {"_rep": rep}
                best = out
            break
        if "magnet-position" in free:  # released from this stage: the farthest met one is kept
            fallback = None if last or not SEED_RELEASE_FALLBACK_LAST_ONLY else False
            ikm, rel, inputs, p, _, sol = ikmod.solve_ik(held, goal, v, "coupled", free=free, from_rep=rep,
                                                         from_dir=v, path_fallback=fallback)
            out = ikmod.attempt_result(held, goal, v, "coupled", free, ikm, rel, inputs, p, sol) | {"_rep": rel}
        elif last:
            out = ikmod.attempt_result(held, goal, v, "coupled", free, ikm, rep, inputs, p, sol) | {"_rep": rep}
        else:
            continue
        if _better(out, best):
            best = out
        if best["status"] == "solved":
            break
    return best


def _not_tried(problem: Problem, v) -> dict:
    """The stand-in attempt of a direction no start reached (the cold-start budget spent)."""
    return {"status": "failed", "reason": "not tried", "tendon_tensions": [t.tension for t in problem.tube.tendons],
            "base_rotation": problem.tube.base_rotation, "insertion": 0.0,
            "extended_balls": problem.chain.extended_balls,
            "magnet": {"position": list(problem.magnet.position), "direction": list(problem.magnet.direction)},
            "magnet_clearance": None, "tip": None, "tip_direction": None, "position_error": None,
            "direction_error": None, "stable": None, "family": None, "warnings": [], "start": None}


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
         "seconds": float(seconds), "family_end": None,
         "solver_status": (out.get("solver") or {}).get("status"), "second_look": None, "seed": None}
    return e


def beyond_reach_circle(problem: Problem, target, plane: str, directions: int, model: str = "sequential",
                        free=None) -> list[dict] | None:
    """The entries of a circle whose target no pose of the robot reaches (`ik.outside_reach`:
    farther from every base than the tube and the longest chain, or inside the tube at its
    base): every direction unreachable with that reason and the closed form's closest pose,
    no solve. None when the target is not ruled out (the mechanics workspace's circles there
    are solved by `solve_circle`, which refuses such a target)."""
    free = ikmod.parse_free(free)
    goal = np.asarray(target, float)
    why = ikmod.outside_reach(problem, goal, free)
    if why is None:
        return None
    out = []
    for k in range(int(directions)):
        a = 2 * math.pi * k / int(directions)
        v = direction_of(plane, a)
        e = _entry(plane, a, v, ikmod._unreachable_at_once(problem, goal, v, model, why, 0.0), 0.0)
        e["attempts"] = []
        out.append(e)
    return out


def solve_circle(problem: Problem, target, plane: str, directions: int, model: str = "sequential",
                 free=None, *, max_cold: int = 2, both_ways: bool = True,
                 mirrors: bool = True, second_look_on: bool = False,
                 cold_budget: float | None = None, cold_directions: int | None = None,
                 seed_model: str | None = "sequential", seed_cold: bool = False,
                 neighbour_entries: list[dict] | None = None, seed_stride: int = SEED_STRIDE,
                 seed_unmet: bool | None = None) -> list[dict]:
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
    second_look_on : bool
        Then `second_look` at the directions still unmet (more starts, each miss classified).
    cold_budget : float, optional
        Seconds: once the circle has taken this long, no further ranked cold starts (after
        the first direction's) are tried; the continuation and mirror starts still are. The
        directions left are reported with the closest pose found and "cold starts skipped:
        budget spent" in their reason (for the slow coupled model).
    cold_directions : int, optional
        At most this many directions of the circle get ranked cold starts (the first
        direction's included); the others are reached by continuation and mirror starts or
        reported with the closest pose found and "cold starts skipped" in their reason. Unlike
        ``cold_budget`` the result does not depend on the machine's speed (the mechanics
        workspace's ``--cold-directions``: a miss costs 20-70 s of cold starts, a continuation
        step 0.1-1 s).
    seed_model : {"sequential", None}
        For ``model="coupled"`` only: first solve the same circle on the sequential model
        (the same options; it differs from the coupled one only by the chain's load on the
        tube, paper section III), then start every coupled direction from that circle's
        entry at the same angle (`seed_hint`: its inputs, met or, when unmet and with
        ``seed_unmet``, its closest pose) before any ranked cold start; ``None``: no seed. See `SEEDED` below and
        docs/dexterity.md, "Coupled circles seeded from the sequential one".
    seed_cold : bool
        With a seed: also try the ranked coupled cold starts at directions the seed did
        not meet (off by default: the seed circle already tried them on the sequential
        model, and a coupled cold start costs minutes). Directions without a seed pose
        (its cold starts skipped by the budget) get them either way.
    seed_stride : int
        With a seed: the first sweep tries the seed at directions k with k % seed_stride == 0
        only, the others by continuation; a direction still unmet after the sweeps both ways
        then gets its seed (`SEED_STRIDE`; 1: every direction's seed in the first sweep).
    seed_unmet : bool, optional
        With a seed: also start the directions whose seed entry did not meet the goal from
        its closest pose (default `SEED_UNMET`, False: those get continuation and mirror
        starts only, no ranked cold start, and their reason says so).
    neighbour_entries : list of dict, optional
        The K entries of a finished circle of the same plane at a nearby target (the
        mechanics workspace's continuation in r, `hybrid_casadi.mech_workspace.compute`):
        where the search would make a ranked cold start (the first direction, the middle of
        an unmet gap), it first starts from that circle's entry at the same angle
        (`seed_hint`: its inputs, met or its closest pose; labelled `NEIGHBOUR`), once per
        direction; the ranked cold starts follow where that fails (within
        ``cold_directions``).

    Returns
    -------
    list of dict
        One entry of dexterity.json's "directions" per angle, in angle order (m, rad, N);
        ``family_end`` says, for a solved entry whose neighbour is not on its family, why
        the continuation stopped there; ``seed`` (null without a seed) the sequential seed
        entry at that angle (`seed_summary`).
    """
    if model not in ("sequential", "coupled"):
        raise ProblemError(f"dexterity: --model must be sequential or coupled, got {model!r}")
    if seed_model not in (None, "sequential"):
        raise ProblemError(f"dexterity: seed_model must be 'sequential' or None, got {seed_model!r}")
    if not isinstance(directions, int | np.integer) or directions < 1:
        raise ProblemError(f"dexterity: --directions must be a positive integer, got {directions!r}")
    if not isinstance(seed_stride, int | np.integer) or seed_stride < 1:
        raise ProblemError(f"dexterity: seed_stride must be a positive integer, got {seed_stride!r}")
    if cold_directions is not None and (not isinstance(cold_directions, int | np.integer) or cold_directions < 1):
        raise ProblemError(f"--cold-directions must be a positive integer, got {cold_directions!r}")
    free = ikmod.parse_free(free)
    goal = np.asarray(target, float)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise ProblemError("dexterity: --target needs three finite numbers (m)")
    K = int(directions)
    seeds: list[dict | None] = [None] * K
    seed_skipped: set[int] = set()  # unmet seed entries not tried (`SEED_UNMET`)
    seed_entries: list[dict] | None = None
    if model == "coupled" and seed_model is not None:
        seed_entries = solve_circle(problem, goal, plane, K, seed_model, free, max_cold=max_cold,
                                    both_ways=both_ways, mirrors=mirrors, cold_budget=cold_budget,
                                    cold_directions=cold_directions, seed_model=None)
        seeds = [seed_hint(problem, e) for e in seed_entries]
        if not (SEED_UNMET if seed_unmet is None else seed_unmet):
            for k, e in enumerate(seed_entries):
                if seeds[k] is not None and e["status"] != "solved":
                    seeds[k] = None
                    seed_skipped.add(k)
        LOG.info("%s seed of the coupled %s circle: %d/%d met (%.1f s)", seed_model, plane,
                 sum(e["status"] == "solved" for e in seed_entries), K, sum(e["seconds"] for e in seed_entries))
    near: list[dict | None] = [None] * K
    if neighbour_entries is not None:
        if len(neighbour_entries) != K:
            raise ProblemError(f"dexterity: neighbour_entries: {len(neighbour_entries)} entries for "
                               f"{K} directions")
        near = [seed_hint(problem, e, NEIGHBOUR) for e in neighbour_entries]
    angles = [2 * math.pi * k / K for k in range(K)]
    vs = [direction_of(plane, a) for a in angles]
    best: list[dict | None] = [None] * K
    steps: dict[int, list] = {k: [] for k in range(K)}
    seconds = [0.0] * K
    tried: list[list] = [[] for _ in range(K)]

    def record(k, out, st, dt):
        seconds[k] += dt
        steps[k].extend(st)
        if out is not None:
            tried[k].extend(out.pop("_attempts", []))
        keep_path(k, [out] + [o for _, o in st])
        if out is not None and _better(out, best[k]):
            out["angle"] = angles[k]
            best[k] = out
        if out is not None:
            LOG.info("%s %s %.1f deg: %s (%s, %.1f s)", model, plane, math.degrees(angles[k]), out["status"],
                     out.get("start"), dt)

    t_circle = time.perf_counter()
    skipped: set[int] = set()
    path: list[dict | None] = [None] * K  # the last converged IK point at each direction
    cold_done = [False] * K

    def out_of_cold() -> str | None:
        """Why no further ranked cold starts are tried (None: they are)."""
        if cold_budget is not None and time.perf_counter() - t_circle > cold_budget:
            return f"budget {cold_budget:g} s spent"
        if cold_directions is not None and cold_tried[0] >= cold_directions:
            return f"{cold_directions} cold direction{'s' if cold_directions > 1 else ''} tried"
        return None

    skip_why: list[str] = []
    cold_tried = [0]  # directions that got ranked cold starts (`cold_directions`)

    def keep_path(k, outs):
        pts = [o for o in outs if o is not None and "_rep" in o and o["_rep"].success
               and (o.get("forward") or {}).get("status") == "solved"]
        if pts:
            o = min(pts, key=ikmod._score)
            path[k] = {"_rep": o["_rep"], "direction": o["direction"], "extended_balls": o["extended_balls"],
                       "angle": angles[k], "ik_met": o.get("_ik_met", True)}

    def through(j):
        """A start for continuing from direction j: its solution, else its converged IK point
        (where that meets the goal, unless `CLOSEST_POSE_CONTINUATION`)."""
        j %= K
        nb = neighbour(j)
        if nb:
            return nb
        return [path[j]] if path[j] is not None and (CLOSEST_POSE_CONTINUATION or path[j]["ik_met"]) else []

    def closest_pose_only(j):
        """Direction j has a converged IK point, but only a closest pose (`through` skips it)."""
        j %= K
        return not solved(j) and path[j] is not None and not through(j)

    mirrored: set = set()
    deferred: set[int] = set()  # directions whose seed the first sweep left for later (seed_stride)

    continued: set[tuple[int, int]] = set()  # (direction, id of the start's IK point) tried
    kept_alive: list = []  # the IK points of `continued` (their ids stay theirs)

    def untried(k, srcs):
        """The continuation starts in ``srcs`` not yet tried at direction k: the warm IK from
        the same IK point to the same goal is deterministic, so a repeat (a later sweep, the
        other way round, a spread) would only redo the same IPOPT iterations (in the 2026-12-15
        map 314 of 1097 attempts were repeats)."""
        fresh = []
        for s in srcs:
            key = (k % K, id(s["_rep"]))
            if key not in continued:
                continued.add(key)
                kept_alive.append(s["_rep"])
                fresh.append(s)
        return fresh

    def gap(k):
        """Steps from direction k to the nearest solved direction (K when none is)."""
        d = [min((k - j) % K, (j - k) % K) for j in range(K) if solved(j)]
        return min(d) if d else K

    def spread(k):
        """Continue from a new solution at k both ways through the unmet directions."""
        for side in (+1, -1):
            j = k
            while not solved((j + side) % K) and (j + side) % K != k and through(j):
                src = untried(j + side, through(j))
                j = (j + side) % K
                if not src:
                    continue
                t0 = time.perf_counter()
                out, st = solve_direction(problem, goal, vs[j], model, free, neighbours=src, max_cold=0)
                record(j, out, st, time.perf_counter() - t0)

    def attempt(k, **starts) -> bool:
        """`solve_direction` at k with ``starts``; a new solution is continued both ways
        (`spread`). Returns whether k is solved now."""
        t0 = time.perf_counter()
        out, st = solve_direction(problem, goal, vs[k], model, free, **starts)
        record(k, out, st, time.perf_counter() - t0)
        if solved(k):
            spread(k)
        return solved(k)

    def sweep(order, side) -> bool:
        """Continuation over the unmet directions in ``order``, each from direction k + side."""
        changed = False
        for k in order:
            if solved(k):
                continue
            src = untried(k, through(k + side))
            if not src:
                continue
            # a new solution is continued both ways at once: a sweep in one direction would
            # leave the other neighbour to a cold start
            changed |= attempt(k, neighbours=src, max_cold=0)
        return changed

    def solved(k):
        return best[k] is not None and best[k]["status"] == "solved"

    def take_near(k):
        """The neighbouring circle's start at direction k, once (it stands in for a ranked
        cold start: the first direction's, and before those of a gap's middle)."""
        h, near[k] = near[k], None
        return h

    def neighbour(j):
        b = best[j % K]
        if b is None or not _valid(b) or b["status"] != "solved" or "_rep" not in b:
            return []
        return [b]

    with ipopt_print_level(problem.solver.print_level):
        outside = ikmod.outside_reach(problem, goal, free)
        if outside is not None:
            raise ProblemError(f"dexterity: --target: {outside}")
        # sweep 1: a_0, a_1, ...: continued from the previous direction's IK point (met or
        # not, as long as the IK converged there: a family may pass through saddles and
        # become stable again); cold only where there is nothing to continue from
        # with a seed (coupled), every direction also starts from its seed entry when the
        # continuation does not meet it, and the seed takes the place of the ranked cold
        # starts (they follow only with seed_cold, or where there is no seed pose); a
        # neighbouring circle's entry is tried where a ranked cold start would be (a
        # direction with nothing to continue from, a gap's middle), before those
        for k in range(K):
            t0 = time.perf_counter()
            src = untried(k, through(k - 1))
            seed_k = seeds[k]
            if seed_k is not None and k % seed_stride:  # its seed after the sweeps, if still unmet
                deferred.add(k)
                seed_k = None
                cold_done[k] = not seed_cold
                if not src:
                    continue
            if not src and seed_k is None and k > 0 and closest_pose_only(k - 1):
                continue  # a closest pose before it: the gap's ranked cold start, mirrors, the other side
            hints = [h for h in (seed_k, None if src else take_near(k)) if h is not None]
            if k in seed_skipped and not seed_cold and not src and not hints:
                cold_done[k] = True  # an unmet seed and nothing to continue from: left to the sweeps
                continue
            why = out_of_cold() if not src and not hints and k > 0 else None
            if why:
                skipped.add(k)
                skip_why.append(why)
                continue
            cold_tried[0] += not src and not hints
            out, st = solve_direction(problem, goal, vs[k], model, free, neighbours=src, hints=hints,
                                      max_cold=0 if src or hints else max(1, max_cold))
            record(k, out, st, time.perf_counter() - t0)
            cold_done[k] = ((not src and not hints) or bool(seeds[k] is not None and not seed_cold)
                            or (k in seed_skipped and not seed_cold))
        for _ in range(2):  # sweeps the other way (and again if the mirrors found more)
            changed = False
            if both_ways:
                changed |= sweep(range(K - 1, -1, -1), +1)
                changed |= sweep(range(K), -1)  # and forwards again from what that found
            for k in sorted(deferred):  # the seeds the first sweep left out, where still unmet
                deferred.discard(k)
                if not solved(k):
                    changed |= attempt(k, hints=[seeds[k]], max_cold=0)
            # mirror images of solved directions (cheap, often on a family), then the ranked
            # cold starts where nothing met the goal; each new solution is continued both
            # ways through the unmet directions next to it
            if mirrors and goal[1] == 0.0 and len(problem.tube.tendons) == 1:
                for k in range(K):
                    if solved(k):
                        continue
                    src = [(-k) % K] if plane == "front" else [(k - 1) % K, (k + 1) % K]
                    hints = [mirror_inputs(problem, best[j]) | {"label": f"mirror of {math.degrees(angles[j]):.1f} deg"}
                             for j in src if solved(j) and (j, k) not in mirrored]
                    mirrored.update((j, k) for j in src)
                    if hints:
                        changed |= attempt(k, hints=hints, max_cold=0)
            while True:  # the unmet direction farthest from every solved one first (a gap's middle)
                todo = [k for k in range(K) if not solved(k) and not cold_done[k]]
                if not todo:
                    break
                k = max(todo, key=lambda k: (gap(k), -k))
                near_k = take_near(k)
                if near_k is not None and attempt(k, hints=[near_k], max_cold=0):  # no cold start spent
                    changed = True
                    continue
                why = out_of_cold()
                if why:  # no ranked cold start here (the others still get their neighbour's start)
                    cold_done[k] = True
                    skipped.add(k)
                    skip_why.append(why)
                    continue
                cold_done[k] = True
                cold_tried[0] += 1
                skipped.discard(k)
                changed |= attempt(k, max_cold=max(1, max_cold))
            if not changed:
                break
    entries = []
    for k in range(K):
        out = best[k] if best[k] is not None else _not_tried(problem, vs[k])
        e = _entry(plane, angles[k], vs[k], out, seconds[k])
        e["attempts"] = tried[k]
        if k in skipped and e["status"] != "solved":
            e["reason"] = "; ".join(filter(None, [e["reason"], f"cold starts skipped: {skip_why[-1]}"]))
        if seed_entries is not None:
            e["seed"] = seed_summary(seed_entries[k])
            if e["status"] != "solved" and k in seed_skipped:
                e["reason"] = "; ".join(filter(None, [e["reason"], f"its {seed_model} seed did not meet the goal: "
                                                      "the seed and the ranked cold starts not tried (SEED_UNMET)"]))
            if e["status"] != "solved" and seeds[k] is not None and not seed_cold and k not in skipped:
                e["reason"] = "; ".join(filter(None, [e["reason"], "ranked cold starts not tried: seeded from the "
                                                      f"{seed_model} circle (seed_cold)"]))
        entries.append(e)
    if second_look_on:
        with ipopt_print_level(problem.solver.print_level):
            second_look(problem, goal, entries, model, free, max_cold=max(1, max_cold))
    _family_ends(problem, entries, steps, angles)
    return entries


# ---------------------------------------------------------------------- the fill pass
WALKED = "walked from the target"
"""Start label of a direction met by walking a neighbouring target's solution (`fill_circle`)."""


def fill_circle(problem: Problem, target, plane: str, entries: list[dict], neighbours, model: str = "sequential",
                free=None) -> tuple[list[dict], dict]:
    """Fill a solved circle's unmet directions from the circles of nearby targets (the
    mechanics workspace's fill pass, `hybrid_casadi.mech_workspace.compute`).

    A family of equilibria moves continuously with the target, but a circle's own search
    finds it only if one of its few cold starts lands on it (the side circles of the paper's
    robot met 0-14 of 24 in a map and 18-23 of 24 alone, a few micrometres of target apart).
    For each unmet direction k whose entry is met in a neighbouring circle (nearest first):
    that entry's inputs are solved again at its own target (an IK from its exact solution,
    `solve_direction`'s hint), then the goal is walked to ``target`` in steps of at most
    `ik.GOAL_STEP` (warm IK steps, `ik._direction_path` with ``from_goal``), and the end point
    re-solved forward as every attempt is (stable, within 0.1 mm and 0.5 degree, clearance).
    A direction met this way is continued round the circle both ways through the unmet
    directions next to it (one failed step ends a side). Where nothing is met the entry is
    left as it was.

    Parameters
    ----------
    problem : Problem
    target : (3,) array_like
        This circle's target, m.
    plane : {"front", "side"}
    entries : list of dict
        This circle's entries (`solve_circle`, K of them).
    neighbours : sequence of (target, entries)
        The circles of the same plane and K at nearby targets (m), nearest first.
    model, free
        As for `solve_circle`.

    Returns
    -------
    (list of dict, dict)
        The entries (the filled ones replaced: start "walked from the target (x, y, z) mm"
        or "continuation from ... deg", ``seconds`` the fill's time at that direction) and
        a report: ``filled`` (angles, rad, met by walking), ``spread`` (angles met by
        continuation from those), ``tried`` (walks started), ``seconds``.
    """
    free = ikmod.parse_free(free)
    goal = np.asarray(target, float)
    K = len(entries)
    out_entries = list(entries)
    vs = [direction_of(plane, e["angle"]) for e in entries]
    alive: dict[int, dict] = {}  # k -> a met attempt of this pass, with its IK point
    report = {"filled": [], "spread": [], "tried": 0, "seconds": 0.0}
    if ikmod.outside_reach(problem, goal, free) is not None:
        return out_entries, report  # no pose reaches the target (`beyond_reach_circle`)
    t_fill = time.perf_counter()

    def met(k):
        return out_entries[k]["status"] == "solved"

    def take(k, out, seconds, how):
        e = _entry(plane, entries[k]["angle"], vs[k], out, entries[k]["seconds"] + seconds)
        e["attempts"] = list(entries[k].get("attempts") or []) + out.pop("_attempts", [])
        out_entries[k] = e
        alive[k] = out
        report[how].append(float(entries[k]["angle"]))

    def spread(k):
        for side in (+1, -1):
            j = k
            while not met((j + side) % K) and (j + side) % K != k:
                nxt = (j + side) % K
                src = {"_rep": alive[j]["_rep"], "direction": alive[j]["direction"],
                       "extended_balls": alive[j]["extended_balls"], "angle": entries[j]["angle"]}
                t0 = time.perf_counter()
                out, _ = solve_direction(problem, goal, vs[nxt], model, free, neighbours=[src], max_cold=0)
                if out is None or out["status"] != "solved":
                    break
                take(nxt, out, time.perf_counter() - t0, "spread")
                j = nxt

    with ipopt_print_level(problem.solver.print_level):
        for k in range(K):
            if met(k):
                continue
            for nb_target, nb_entries in neighbours:
                if met(k):
                    break
                if len(nb_entries) != K or nb_entries[k]["status"] != "solved":
                    continue
                report["tried"] += 1
                t0 = time.perf_counter()
                nb_goal = np.asarray(nb_target, float)
                hint = seed_hint(problem, nb_entries[k], WALKED)
                there, _ = solve_direction(problem, nb_goal, vs[k], model, free, hints=[hint], max_cold=0)
                if there is None or "_rep" not in there or not there["_rep"].success:
                    continue
                src = {"_rep": there["_rep"], "direction": vs[k], "extended_balls": there["extended_balls"],
                       "angle": entries[k]["angle"], "walk_from": nb_goal}
                out, _ = solve_direction(problem, goal, vs[k], model, free, neighbours=[src], max_cold=0)
                if out is not None and out["status"] == "solved":
                    take(k, out, time.perf_counter() - t0, "filled")
                    spread(k)
    report["seconds"] = time.perf_counter() - t_fill
    return out_entries, report


# ---------------------------------------------------------------------- the second look
SECOND_LOOK_COLD = 2
"""Ranked cold candidates the second look tries beyond the search's ``max_cold``."""
SECOND_LOOK_ATTEMPTS = 8
"""At most this many second-look starts per unmet direction (mirrors, neighbours, cold)."""
REACH_RESIDUAL = 1e-3
"""m: the closed form's tube tip misses its place one chain length behind the goal by more
than this for every allowed (extension, insertion): the direction is outside its reach."""


def bounds_at(problem: Problem, out: dict, tol: float = 1e-4) -> list[str]:
    """The input bounds an attempt sits on (within ``tol``, m or N): a tendon at
    ik.max_tension (or at zero when the rotation is not free: with phi free a tendon at
    zero is only a straight tube), the insertion at ik.insertion_min/max, the placed
    magnet's distance to the goal at ik.magnet_min/max_distance, or its clearance within
    0.5 mm of ik.magnet_clearance."""
    ik = problem.ik
    free = set(out.get("free") or ())
    at = []
    for i, t in enumerate(out.get("tendon_tensions") or []):
        if t > ik.max_tension - tol:
            at.append(f"tendon {i} at ik.max_tension {ik.max_tension:g} N")
        elif t < tol and "rotation" not in free and "tension" in free:
            at.append(f"tendon {i} at zero")
    ins = out.get("insertion")
    if "insertion" in free and ins is not None:
        if ins < ik.insertion_min + tol:
            at.append(f"insertion at ik.insertion_min {ik.insertion_min:g} m")
        elif ins > ik.insertion_max - tol:
            at.append(f"insertion at ik.insertion_max {ik.insertion_max:g} m")
    if "magnet-position" in free and out.get("goal") is not None and (out.get("magnet") or {}).get("position"):
        dist = float(np.linalg.norm(np.asarray(out["magnet"]["position"], float) - np.asarray(out["goal"], float)))
        if dist < ik.magnet_min_distance + tol:
            at.append(f"magnet at ik.magnet_min_distance {ik.magnet_min_distance:g} m from the goal")
        elif dist > ik.magnet_max_distance - tol:
            at.append(f"magnet at ik.magnet_max_distance {ik.magnet_max_distance:g} m from the goal")
        cl = out.get("magnet_clearance")
        if cl is not None and cl < ik.magnet_clearance + 5e-4:
            at.append(f"magnet clearance {1e3 * cl:.2f} mm, at ik.magnet_clearance {1e3 * ik.magnet_clearance:g} mm")
    return at


def attempt_summary(problem: Problem, out: dict, start: str | None = None) -> dict:
    """One attempt as the second look records it (SI units): the start, status, IPOPT status
    and iterations, the errors of the forward re-solve (m, rad), stability, the bounds active."""
    fwd = out.get("forward") or {}
    solver = out.get("solver") or {}
    return {"start": start if start is not None else out.get("start"), "status": out["status"],
            "ipopt": solver.get("status"),
            "iterations": solver.get("iterations"), "position_error": out["position_error"],
            "direction_error": out["direction_error"], "stable": out.get("stable"),
            "forward": fwd.get("status"), "extended_balls": out.get("extended_balls"),
            "insertion": out.get("insertion"), "magnet_clearance": out.get("magnet_clearance"),
            "bounds": bounds_at(problem, out)}


def classify_miss(problem: Problem, goal, v, free, attempts: list[dict], reason: str | None) -> dict:
    """Why a direction is not met, from every attempt made at it (`attempt_summary` dicts)
    and the search's own reason, in this order of precedence:

    * ``outside reach``: `ik.outside_reach`, or the closed form (`ik.rank_extensions`) misses
      the tube tip's place one chain length behind the goal by more than `REACH_RESIDUAL`
      for every allowed extension and insertion;
    * ``saddle only``: an attempt met the goal within 0.1 mm / 0.5 deg on a converged forward
      re-solve, but the equilibrium is unstable, and no stable attempt met it;
    * ``bound active``: the closest stable converged attempt sits on an input bound (which:
      tendon tension, insertion, magnet distance or clearance);
    * ``iteration limit``: every attempt stopped on IPOPT's iteration limit (or another
      non-convergence): a limit of the search, not a shown limit of the robot;
    * ``local minimum``: a converged stable pose away from the goal, no bound active.
    """
    outside = ikmod.outside_reach(problem, goal, free)
    ranked = ikmod.rank_extensions(problem, goal, v, free)
    closest_cf = min(c["residual"] for c in ranked)
    saddles = [a for a in attempts if a["forward"] == "solved" and a["stable"] is False
               and a["position_error"] < ikmod.POSITION_TOL and a["direction_error"] < ikmod.DIRECTION_TOL]
    stable = [a for a in attempts if a["forward"] == "solved" and a["stable"] is True
              and a["ipopt"] not in ("Maximum_Iterations_Exceeded",)]
    not_conv = [a for a in attempts if a["ipopt"] in ("Maximum_Iterations_Exceeded", "Restoration_Failed",
                                                      "Infeasible_Problem_Detected", "Error_In_Step_Computation")
                or a["forward"] != "solved"]
    best_stable = min(stable, key=lambda a: 1e3 * a["position_error"] + math.degrees(a["direction_error"]),
                      default=None)
    facts = {"n_attempts": len(attempts), "saddles_meeting_goal": len(saddles),
             "iteration_limit": sum(a["ipopt"] == "Maximum_Iterations_Exceeded" for a in attempts),
             "not_converged": len(not_conv), "closed_form_residual": closest_cf,
             "closest_stable": None if best_stable is None else
             {k: best_stable[k] for k in ("start", "position_error", "direction_error", "bounds",
                                          "extended_balls", "insertion", "magnet_clearance")}}
    if outside is not None:
        cat, why = "outside reach", outside
    elif closest_cf > REACH_RESIDUAL:
        cat, why = "outside reach", (f"the closed form puts the tube tip at best {1e3 * closest_cf:.1f} mm from "
                                     "its place one chain length behind the goal (every allowed extension and "
                                     "insertion)")
    elif saddles:
        cat, why = "saddle only", (f"{len(saddles)} attempt(s) meet the goal at an unstable equilibrium; "
                                   "no stable one does")
    elif best_stable is not None and best_stable["bounds"]:
        cat, why = "bound active", "; ".join(best_stable["bounds"])
    elif attempts and len(not_conv) == len(attempts):
        cat, why = "iteration limit", (f"every attempt ({len(attempts)}) stopped without converging "
                                       f"({facts['iteration_limit']} on the iteration limit)")
    elif best_stable is not None:
        cat, why = "local minimum", (f"converged stable poses only away from the goal (closest "
                                     f"{1e3 * best_stable['position_error']:.1f} mm, "
                                     f"{math.degrees(best_stable['direction_error']):.1f} deg)")
    else:
        cat, why = "not converged", reason or "no attempt converged"
    return {"category": cat, "why": why} | facts


def second_look(problem: Problem, target, entries: list[dict], model: str, free, *,
                max_cold: int = 2, extra_cold: int = SECOND_LOOK_COLD,
                max_attempts: int = SECOND_LOOK_ATTEMPTS, angles=None) -> list[dict]:
    """A checked second look at the unmet directions of one plane's circle (in place).

    For each unmet entry, new starts, stopping at the first that meets the goal:

    1. the mirror images (y -> -y, `mirror_inputs`) of the solved directions nearest to its
       mirror direction (front: -a and its two neighbours; side: the nearest solved
       direction on each side), the ones the search already tried left out;
    2. the inputs of the nearest solved direction on each side, unmirrored (a cold solve
       that holds the magnet at that pose, then releases it: another route than the
       continuation, which the search tried from the immediate neighbours);
    3. the ranked cold (extension, insertion) candidates ``max_cold`` .. ``max_cold +
       extra_cold - 1`` that the search did not try, each with both magnet starts.

    At most ``max_attempts`` starts per direction, in that order (0: only classify the
    search's own attempts; ``angles``, rad: new starts only at these directions). Every attempt is recorded
    (`attempt_summary`) and the miss classified (`classify_miss`) over these and the
    search's own attempts (the entry's ``attempts``).
    A direction met here is replaced by the new solution (``start`` says which); every
    entry examined gets ``second_look``: ``{"met": bool, "category", "why", "attempts",
    ...}`` (m, rad). Returns the reports of the examined entries.
    """
    free = ikmod.parse_free(free)
    goal = np.asarray(target, float)
    K = len(entries)
    plane = entries[0]["plane"] if entries else "front"
    solved = [e["status"] == "solved" for e in entries]
    symmetric = goal[1] == 0.0 and len(problem.tube.tendons) == 1
    reports = []

    def nearest(k, side, count=1, skip=0):
        out, j = [], k
        for _ in range(K - 1):
            j = (j + side) % K
            if solved[j]:
                if skip:
                    skip -= 1
                else:
                    out.append(j)
                if len(out) == count:
                    break
        return out

    for k, e in enumerate(entries):
        if solved[k]:
            continue
        n_try = max_attempts if angles is None or any(abs(math.remainder(e["angle"] - a, 2 * math.pi)) < 1e-6
                                                      for a in angles) else 0
        t0 = time.perf_counter()
        v = np.asarray(e["direction"], float)
        starts: list[tuple[str, dict]] = []
        if symmetric:
            if plane == "front":
                m = (-k) % K
                src = [j for j in ((m - 1) % K, (m + 1) % K) if solved[j]]  # the search tried m itself
                src += [j for j in nearest(m, -1, 1) + nearest(m, 1, 1) if j not in src and j != m]
            else:  # the search tried the immediate neighbours' mirrors
                src = [j for j in nearest(k, -1) + nearest(k, 1) if (j - k) % K not in (1, K - 1)]
            for j in dict.fromkeys(src):
                starts.append((f"second look: mirror of {math.degrees(entries[j]['angle']):.1f} deg",
                               mirror_inputs(problem, entries[j])))
        for j in dict.fromkeys(nearest(k, -1) + nearest(k, 1)):
            nb = entries[j]
            starts.append((f"second look: inputs of {math.degrees(nb['angle']):.1f} deg",
                           {"tensions": list(nb["tendon_tensions"]), "phi": nb["base_rotation"],
                            "insertion": nb["insertion"], "extended_balls": nb["extended_balls"],
                            "magnet_position": list(nb["magnet"]["position"]),
                            "magnet_direction": list(nb["magnet"]["direction"])}))
        ranked = ikmod.rank_extensions(problem, goal, v, free)
        for cand in ranked[max_cold:max_cold + extra_cold]:
            for j, mag in enumerate(ikmod.magnet_starts(problem, goal, v, cand["tube_tip"])):
                if "magnet-position" not in free and j > 0:
                    break
                starts.append((f"second look: cold rank {ranked.index(cand) + 1}: {cand['extended_balls']} balls, "
                               f"insertion {1e3 * cand['insertion']:.1f} mm, magnet "
                               f"{'ahead' if j == 0 else 'beside'}", dict(cand) | mag))
        attempts, found = [], None
        for label, hint in starts[:n_try]:
            try:
                out = _cold(problem, goal, v, model, free, hint)
            except ProblemError as exc:  # a start the structure cannot take (bounds): recorded
                attempts.append({"start": label, "status": "failed", "ipopt": str(exc), "iterations": None,
                                 "position_error": None, "direction_error": None, "stable": None,
                                 "forward": None, "extended_balls": hint.get("extended_balls"),
                                 "insertion": hint.get("insertion"), "magnet_clearance": None, "bounds": []})
                continue
            out["start"] = label
            attempts.append(attempt_summary(problem, out, label))
            LOG.info("%s %s %.1f deg: %s (%s)", model, plane, math.degrees(e["angle"]), out["status"], label)
            if out["status"] == "solved":
                found = out
                break
        seconds = time.perf_counter() - t0
        before = {"status": e["status"], "reason": e["reason"], "position_error": e["position_error"],
                  "direction_error": e["direction_error"], "start": e["start"]}
        if found is not None:
            new = _entry(plane, e["angle"], v, found, e["seconds"] + seconds)
            new["attempts"] = list(e.get("attempts") or []) + attempts
            new["seed"] = e.get("seed")
            entries[k].clear()
            entries[k].update(new)
            solved[k] = True
            report = {"met": True, "category": "met on the second look", "why": found["start"]}
        else:
            report = {"met": False} | classify_miss(problem, goal, v, free, list(e.get("attempts") or []) + attempts,
                                                    e["reason"])
        report |= {"attempts": attempts, "before": before, "seconds": seconds}
        entries[k]["second_look"] = report
        reports.append(report)
    return reports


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


AT_SWITCH = "at_switch"
"""The ``met_by_family`` key counting met poses without a family (``family`` null: the chain
continues the tube's tangent within 0.5 deg, `hybrid_casadi.ik.family`)."""


def circle_summary(entries: list[dict]) -> dict:
    """Counts of a circle: met directions, per family (`AT_SWITCH` for those without one),
    and the switches between families (the angles between two consecutive met directions of
    different families)."""
    met = [e for e in entries if e["status"] == "solved"]
    fams: dict[str, int] = {}
    for e in met:  # a pose whose chain continues the tube's tangent has no family: at_switch
        key = e["family"] or AT_SWITCH
        fams[key] = fams.get(key, 0) + 1
    switches = []
    K = len(entries)
    for k in range(K):
        a, b = entries[k], entries[(k + 1) % K]
        if a["status"] == b["status"] == "solved" and a["family"] != b["family"] and K > 1:
            switches.append({"between": [a["angle"], b["angle"]], "families": [a["family"], b["family"]]})
    out = {"requested": K, "met": len(met), "met_by_family": fams, "switches": switches}
    if entries and all(e.get("seed") is not None for e in entries):  # a seeded coupled circle
        out["seed_met"] = sum(e["seed"]["status"] == "solved" for e in entries)
    return out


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


def plot_dexterity(doc: dict, path=None, **kw):
    """The dexterity figure (Fig. 6 of the paper, simulated) in the views.py convention:
    `hybrid_casadi.plots.dexterity.plot_dexterity` (returns the Figure)."""
    from .plots.dexterity import plot_dexterity as plot

    return plot(doc, path, **kw)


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
            seed = f"; sequential seed {s['seed_met']}/{s['requested']} met" if "seed_met" in s else ""
            lines.append(f"  {pl}: {s['met']}/{s['requested']} met ({fams}); family switches: {sw}{seed}")
        return "\n".join(lines)
