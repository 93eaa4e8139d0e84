"""The dexterous workspace of the mechanics model: met approach directions against r.

The paper's Fig. 3(c) gives alpha_M(r) (side view) and beta_M(r) (front view) from the
closed form (section IV, `hybrid_casadi.closedform.workspace_angles`). Here the same ranges
come from inverse kinematics on the mechanics model (section II): for each target point
p = (x_b + r, y_b, z) (r from the tube's axis, at depth z, in the x-z plane, the tendon's
bending plane once the free base rotation phi turns it there), the circle of K approach
directions is solved in the front plane (x-y, v = (cos a, sin a, 0)) and in the side plane
(z-x, v = (sin a, 0, cos a)), a = 2 pi k / K, k = 0 .. K-1 (the planes of
``dexterity.json``, docs/interface.md). A direction is *met* when the IK's forward re-solve
is a stable equilibrium within 0.1 mm and 0.5 degree of the goal (status ``solved``).

Per point and plane (each direction stands for an arc of 2 pi / K):

* ``largest_arc`` (rad): the longest run of consecutive met directions around the circle,
  times 2 pi / K: the mechanics counterpart of the closed form's connected range;
* ``met_measure`` (rad): the number of met directions times 2 pi / K;
* ``closed_form_range`` (rad): the closed form's beta_M(r) (front) or alpha_M(r) (side).

One task is one (depth, r, plane) circle, solved as a continuation (each direction warm-
started from its neighbour) by `hybrid_casadi.dexterity_search.solve_circle`; tasks run on an engine of
`hybrid_casadi.runs` (serial or Dask) and each result is stored as it arrives, so a rerun
resumes. With ``r_continuation`` the circles of one depth and plane are also a continuation
in r (`chain_predecessors`): each starts from the solutions of its neighbour in r, out from
the middle of the closed form's dexterous band, and runs after it.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import interrupts
from .jsonio import csv_cell, write_atomic, write_json
from .params import Problem
from .validation import ProblemError

PLANES = ("front", "side")
FREE_NAMES = ("tension", "rotation", "magnet-direction", "magnet-position", "insertion", "extension")
DEFAULT_FREE = ("tension", "rotation", "magnet-direction")
MECH_MODELS = ("sequential", "coupled")
DEFAULT_MAX_COLD = 2
"""Ranked cold (extension, insertion) candidates per direction that no neighbour reaches
(`hybrid_casadi.dexterity_search.solve_circle`'s ``max_cold``; at least 1 in its first sweep)."""
DEFAULT_COLD_DIRECTIONS = 3
"""Directions per circle that get ranked cold starts (``--cold-directions``; the first one's
included; `hybrid_casadi.dexterity_search.solve_circle`'s ``cold_directions``). The rest of a
circle is reached by continuation and mirror images: on the paper's robot an unmet direction
costs 20-70 s of cold starts and a continuation step 0.1-1 s (docs/workspace.md)."""
TASK_VERSION = 9
"""Part of every task's fingerprint: bump it when a task's result would change (2: coupled
seeds, --cold-directions; 3: continuation in r; 4: halved warm steps, lean Hessian; 5: the
cold IK's short soft stage; 6: the placed magnet released warm from its held solve; 7: a
failed lean warm step retried with the exact Hessian, no halving of a step whose goal stays
put, warm solves without forced iterative refinement; 8: that only in the capped warm
solves; 9: a warm step from a closest pose solved with the exact Hessian at once)."""

UNITS = {"r": "m", "depth": "m", "angle": "rad", "met": "rad", "largest_arc": "rad",
         "geometric_met": "rad", "geometric_fold_met": "rad",
         "met_measure": "rad", "closed_form_range": "rad", "seconds": "s",
         "position_error": "m", "direction_error": "rad"}


# ---------------------------------------------------------------------- inputs
def parse_free(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """The ``--free`` names (comma-separated or a sequence) in canonical order.

    Examples
    --------
    >>> from hybrid_casadi.mech_workspace import parse_free
    >>> parse_free("magnet-position,tension,rotation,magnet-direction")
    ('tension', 'rotation', 'magnet-direction', 'magnet-position')
    """
    if text is None:
        return DEFAULT_FREE
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    bad = [n for n in names if n not in FREE_NAMES]
    if bad or not names:
        raise ProblemError(f"--free: {','.join(bad) or repr(text)}: expected names from "
                           f"{', '.join(FREE_NAMES)}")
    return tuple(n for n in FREE_NAMES if n in names)


def plane_direction(plane: str, angle: float) -> np.ndarray:
    """Unit approach direction of angle `angle` (rad) in `plane`: front (cos a, sin a, 0),
    side (sin a, 0, cos a) (docs/interface.md, ``dexterity.json``)."""
    if plane == "front":
        return np.array([math.cos(angle), math.sin(angle), 0.0])
    if plane == "side":
        return np.array([math.sin(angle), 0.0, math.cos(angle)])
    raise ProblemError(f"plane {plane!r}: expected front or side")


def circle_angles(directions: int) -> np.ndarray:
    """The K angles 2 pi k / K (rad), k = 0 .. K-1."""
    return 2.0 * math.pi * np.arange(int(directions)) / int(directions)


def target_point(problem: Problem, r: float, depth: float) -> np.ndarray:
    """The target (m) at distance `r` from the tube's axis, depth `depth` (world z), in x-z."""
    b = problem.tube.base_position
    return np.array([b[0] + float(r), b[1], float(depth)])


def default_depth(problem: Problem) -> float:
    """Default target depth (m): the base plus 0.935 tube lengths along z (95.0 mm for the
    paper's 101.6 mm tube: just inside the tip surface of a 25 mm deflection, as in the
    paper's demonstration, section V-B, so that the chain must be extended)."""
    return float(problem.tube.base_position[2] + 0.935 * problem.tube.length)


def default_r_values(problem: Problem, count: int = 8) -> np.ndarray:
    """`count` radii (m) from d_c / 2 to r_d + 0.9 n d: inside the band, across it and beyond."""
    from .closedform import workspace_result

    w = workspace_result(problem, points=3)
    d = problem.chain.ball_diameter
    return np.linspace(0.5 * d, w["r_d"] + 0.9 * w["chain_length"], count)


def closed_form_ranges(problem: Problem, r) -> tuple[np.ndarray, np.ndarray]:
    """(alpha_M(r), beta_M(r)) of the closed form (rad; side and front view, paper IV)."""
    from .closedform import workspace_angles, workspace_result

    w = workspace_result(problem, points=3)
    return workspace_angles(np.asarray(r, float), w["r_d"], problem.chain.extended_balls,
                            problem.chain.ball_diameter)


# ---------------------------------------------------------------------- per-direction solvers
def _entry(plane: str, angle: float, v, r: dict, problem: Problem) -> dict:
    """One ``dexterity.json`` "directions" entry from an ``ik`` object."""
    fwd = r.get("forward") or {}
    return {
        "plane": plane, "angle": float(angle), "direction": [float(c) for c in v],
        "status": r["status"], "reason": r.get("reason"),
        "tendon_tensions": r.get("tendon_tensions"), "base_rotation": r.get("base_rotation"),
        "insertion": 0.0, "extended_balls": problem.chain.extended_balls,
        "magnet": r.get("magnet"), "tip": r.get("tip"), "tip_direction": r.get("tip_direction"),
        "position_error": r.get("position_error"), "direction_error": r.get("direction_error"),
        "stable": r.get("stable"), "family": None,
        "balls": fwd.get("balls"), "dipoles": fwd.get("dipoles"),
        "seconds": (r.get("solver") or {}).get("seconds"),
    }


def closed_form_circle(problem: Problem, target, plane: str, directions: int, model: str = "closed-form",
                       free: Sequence[str] = DEFAULT_FREE) -> list[dict]:
    """The circle with the closed form's geometric IK (section III-B, no paper bound):
    cheap and exact, the reference of the engine tests. A solution with no chain extended
    (s* = 0) is not counted as met: a zero-length chain has no approach direction."""
    from .closedform import ik_result

    out = []
    for a in circle_angles(directions):
        v = plane_direction(plane, a)
        r = ik_result(problem, target, v, paper_checks=False)
        if r["status"] == "solved" and (r.get("chain_length") or 0.0) < 1e-9:
            r = dict(r, status="unreachable", reason="degenerate: s* = 0 (no chain extended)")
        out.append(_entry(plane, a, v, r, problem))
    return out


def _reset_warm_state() -> None:
    """Forget the last solution of every cached NLP, so a circle's result does not depend
    on which circle this process solved before (serial and Dask runs agree)."""
    from . import ik, statics

    for cache in (ik._CACHE, statics._CACHE):
        for m in cache.values():
            if hasattr(m, "last"):
                m.last = None


def _nlp_count() -> int:
    from . import ik, statics

    return len(ik._CACHE) + len(statics._CACHE)


_THREADS_LIMITED = False


def _limit_threads() -> None:
    """One BLAS/OpenMP thread in this (worker) process, as the CLI does (cli._process_setup)."""
    global _THREADS_LIMITED
    if not _THREADS_LIMITED:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)
        _THREADS_LIMITED = True


def circle_task(problem: Problem, target, plane: str, directions: int, model: str,
                free: Sequence[str], max_cold: int = DEFAULT_MAX_COLD,
                cold_directions: int | None = DEFAULT_COLD_DIRECTIONS, neighbour: dict | None = None) -> dict:
    """One workspace task (runs in a worker): a whole direction circle. Never raises.

    ``neighbour``: the finished task of the same plane at the neighbouring r (the continuation
    in r, `chain_predecessors`); its entries start this circle's directions
    (`hybrid_casadi.dexterity_search.solve_circle`'s ``neighbour_entries``). A neighbour that
    failed, or has another number of directions, is ignored (the circle starts cold).

    Returns ``{"status": "done", "directions": [...], "seconds", "worker": {"pid",
    "nlp_builds", "nlp_cached"}}`` (``nlp_builds``: NLPs this task compiled, 0 when the
    worker's caches already held its structures), or ``{"status": "failed", "reason"}``.
    """
    _limit_threads()
    t0 = time.perf_counter()
    before = _nlp_count()
    try:
        if model == "closed-form":
            entries = closed_form_circle(problem, target, plane, directions)
        else:
            _reset_warm_state()
            from .dexterity_search import beyond_reach_circle, solve_circle

            near = (neighbour or {}).get("directions") if (neighbour or {}).get("status") == "done" else None
            entries = beyond_reach_circle(problem, target, plane, directions, model, tuple(free))
            if entries is None:  # a target beyond reach is a finished circle of unreachable directions
                entries = solve_circle(problem, target, plane, directions, model, tuple(free), max_cold=max_cold,
                                       cold_directions=cold_directions,
                                       neighbour_entries=near if near and len(near) == directions else None)
    except Exception as exc:  # noqa: BLE001 - a task reports, the run goes on
        interrupts.reraise_if_interrupt(exc)  # ... but a signal stops it
        return {"status": "failed", "reason": " ".join(f"{type(exc).__name__}: {exc}".split()),
                "seconds": time.perf_counter() - t0}
    after = _nlp_count()
    return {"status": "done", "directions": entries, "seconds": time.perf_counter() - t0,
            "worker": {"pid": os.getpid(), "nlp_builds": after - before, "nlp_cached": after}}


FILL_VERSION = 2
"""Version of the fill pass's tasks (`fill_task`), part of their fingerprints (2: the walks'
re-solve at the neighbour's target releases the magnet warm, `ik.RELEASE_WARM`)."""


def fill_task(problem: Problem, target, plane: str, circle: dict, neighbours: list, model: str,
              free: Sequence[str]) -> dict:
    """One fill task (runs in a worker): a finished circle's unmet directions walked from the
    met ones of its neighbours in r (`hybrid_casadi.dexterity_search.fill_circle`). Never raises.

    ``circle``: the circle task's result; ``neighbours``: (target m, circle task result) of
    the same plane, nearest first. Returns ``{"status": "done", "directions": [...], "fill":
    {"filled", "spread", "tried", "seconds"}, "seconds", "worker"}`` or ``{"status":
    "failed", "reason"}``."""
    _limit_threads()
    t0 = time.perf_counter()
    before = _nlp_count()
    try:
        _reset_warm_state()
        from .dexterity_search import fill_circle

        nbs = [(t, r["directions"]) for t, r in neighbours if r.get("status") == "done" and r.get("directions")]
        entries, report = fill_circle(problem, target, plane, circle["directions"], nbs, model, tuple(free))
    except Exception as exc:  # noqa: BLE001 - a task reports, the run goes on
        interrupts.reraise_if_interrupt(exc)  # ... but a signal stops it
        return {"status": "failed", "reason": " ".join(f"{type(exc).__name__}: {exc}".split()),
                "seconds": time.perf_counter() - t0}
    after = _nlp_count()
    return {"status": "done", "directions": entries, "fill": report, "seconds": time.perf_counter() - t0,
            "worker": {"pid": os.getpid(), "nlp_builds": after - before, "nlp_cached": after}}


FILL_ROUNDS = 3
"""At most this many fill rounds: a round's new solutions start the next round's walks into the
circles next to them (on the paper's robot's side view a circle filled 0 -> 18 of 24 offers
directions its own neighbours miss)."""


def fill_candidates(results: dict, by_place: dict, depths, r_values, planes, changed=None) -> list:
    """The fill tasks of one round: per circle with an unmet direction that a neighbour in r
    (same depth and plane) meets, and (``changed``: the circles whose entries the last round
    changed; None: the first round) one such neighbour among those, ``(circle key, [neighbour
    keys, nearest first])``."""
    out = []
    n = len(r_values)
    for zi in range(len(depths)):
        for plane in planes:
            for i in range(n):
                key = by_place[zi, i, plane][0]
                res = results.get(key) or {}
                if res.get("status") != "done":
                    continue
                nbs = [by_place[zi, j, plane][0] for j in sorted((i - 1, i + 1), key=lambda j: (
                    abs(r_values[j] - r_values[i]) if 0 <= j < n else math.inf, j)) if 0 <= j < n]
                nbs = [k for k in nbs if (results.get(k) or {}).get("status") == "done"]
                mine = res["directions"]

                def offers(k, mine=mine):
                    theirs = results[k]["directions"]
                    return len(theirs) == len(mine) and any(
                        e["status"] != "solved" and theirs[a]["status"] == "solved" for a, e in enumerate(mine))

                if any(offers(k) and (changed is None or k in changed) for k in nbs):
                    out.append((key, nbs))
    return out


@dataclass(frozen=True)
class _MapRun:
    """What the fill pass needs of a map run (`compute`'s state, passed to `_fill_rounds`)."""

    engine: object
    problem: Problem
    model: str
    free: tuple
    specs: list  # (task key, fingerprint, args, depth, r, plane) per circle
    by_place: dict  # (depth index, r index, plane) -> the circle's spec
    depths: list
    r_values: list
    planes: tuple
    store: object  # TaskStore or None
    force: bool
    stored_only: bool


def _fill_rounds(run: _MapRun, results: dict, reused: list, bar) -> tuple[dict, int, dict]:
    """The fill pass (`compute`'s ``fill``): up to `FILL_ROUNDS` rounds of `fill_task`s, all
    tasks of a round at once; round n's task of circle KEY is ``KEY_fill`` (n = 1) or
    ``KEY_filln``, its fingerprint that of the circle's and its neighbours' current results
    (``run.stored_only``: only the fill tasks already in the store, nothing computed). Keys of
    the fill tasks taken from the store are appended to ``reused``.
    Returns (circle key -> its last fill result, with the rounds' reports merged; fill tasks
    computed; fill task key -> its ``fingerprint`` and ``status``, the manifest's entries)."""
    from .runs import fingerprint

    store = run.store
    current = dict(results)
    cur_fp = {s[0]: s[1] for s in run.specs}
    args_of = {s[0]: s[2] for s in run.specs}
    fills: dict = {}
    fill_fp: dict = {}  # fill task key -> its fingerprint
    finished: dict = {}  # fill task key -> {"fingerprint", "status"}
    computed = 0
    changed = None
    for rnd in range(1, FILL_ROUNDS + 1):
        todo, got = [], {}
        for ckey, nbs in fill_candidates(current, run.by_place, run.depths, run.r_values, run.planes, changed):
            fkey = f"{ckey}_fill" if rnd == 1 else f"{ckey}_fill{rnd}"
            fp = fingerprint({"fill": FILL_VERSION, "circle": cur_fp[ckey], "neighbours": [cur_fp[k] for k in nbs]})
            fill_fp[fkey] = fp
            res = None if store is None or run.force else store.load(fkey, fp, finished=("done",))
            if res is not None:
                got[ckey] = (fkey, res)
                reused.append(fkey)
            else:
                todo.append((fkey, ckey, nbs))
        tasks = [(fkey, (run.problem, args_of[ckey][1], args_of[ckey][2], current[ckey],
                         [(args_of[k][1], current[k]) for k in nbs], run.model, run.free))
                 for fkey, ckey, nbs in todo if not run.stored_only]
        circle_of = {fkey: ckey for fkey, ckey, _ in todo}
        bar.total = (bar.total or 0) + len(tasks)
        for fkey, res in run.engine.run(fill_task, tasks):
            got[circle_of[fkey]] = (fkey, res)
            if store is not None:
                store.save(fkey, fill_fp[fkey], res)
            bar.set_postfix_str(fkey)
            bar.update(1)
        computed += len(tasks)
        changed = set()
        for ckey, (fkey, res) in got.items():
            finished[fkey] = {"fingerprint": fill_fp[fkey], "status": res.get("status")}
            if res.get("status") != "done":
                continue  # a failed fill task leaves the circle as it was
            before = fills.get(ckey, {}).get("fill") or {"filled": [], "spread": [], "tried": 0, "seconds": 0.0,
                                                         "task_seconds": 0.0, "rounds": 0}
            rep = res["fill"]
            merged = {"filled": before["filled"] + rep["filled"], "spread": before["spread"] + rep["spread"],
                      "tried": before["tried"] + rep["tried"], "seconds": before["seconds"] + rep["seconds"],
                      "task_seconds": before["task_seconds"] + (res.get("seconds") or 0.0),
                      "rounds": before["rounds"] + 1}
            fills[ckey] = dict(res, fill=merged)
            if rep["filled"] or rep["spread"]:
                current[ckey] = res
                cur_fp[ckey] = fill_fp[fkey]
                changed.add(ckey)
        if not changed:
            break
    return fills, computed, finished


def geometric_circle(problem: Problem, target, plane: str, directions: int,
                     free: Sequence[str]) -> tuple[list[bool], list[bool]]:
    """Which directions of a circle the straight-chain geometry reaches (a cheap reference).

    For each direction v and extension n (within the ``[ik]`` bounds when ``extension`` is
    free, else the file's count), `hybrid_casadi.ik.rank_extensions` puts the tube tip at
    p - n d v and asks whether the constant-curvature tube (curvature up to the one of
    ``ik.max_tension``, paper section III-B) reaches it, with the insertion within its
    bounds when ``insertion`` is free, else none. Returns two lists of flags: reached within
    0.1 mm, and reached with a fold (angle between the tube's tip tangent and v) of at most
    `hybrid_casadi.ik.FOLD_MAX` (84 deg, about the largest the mechanics holds at the tube end).
    The mechanics can do better (its chain bends, its tube is not a constant-curvature arc)
    or worse (field too weak, saddle equilibria, magnet clearance); see docs/workspace.md.
    """
    from . import ik

    f = ik.parse_free(tuple(free))
    reach, folded = [], []
    for a in circle_angles(directions):
        cands = ik.rank_extensions(problem, target, plane_direction(plane, a), f)
        ok = [c for c in cands if c["residual"] < 1e-4]
        reach.append(bool(ok))
        folded.append(any(c["fold"] <= ik.FOLD_MAX for c in ok))
    return reach, folded


# ---------------------------------------------------------------------- arcs
def arcs(met: Sequence[bool]) -> tuple[float, float]:
    """(largest_arc, met_measure) in rad of K equally spaced directions flagged `met`.

    Each direction stands for an arc of 2 pi / K; the largest arc is the longest circular
    run of consecutive met directions.

    Examples
    --------
    >>> from hybrid_casadi.mech_workspace import arcs
    >>> import math
    >>> [round(x / math.pi, 3) for x in arcs([True, False, True, True, False, False, True, True])]
    [0.75, 1.25]
    """
    flags = [bool(m) for m in met]
    k = len(flags)
    if k == 0:
        return 0.0, 0.0
    step = 2.0 * math.pi / k
    if all(flags):
        return 2.0 * math.pi, 2.0 * math.pi
    start = flags.index(False)  # walk from an unmet direction: runs do not wrap
    best = run = 0
    for i in range(1, k + 1):
        run = run + 1 if flags[(start + i) % k] else 0
        best = max(best, run)
    return best * step, sum(flags) * step


# ---------------------------------------------------------------------- the run
def _task_key(depth: float, r: float, plane: str) -> str:
    return f"z{1e3 * depth:.4f}mm_r{1e3 * r:.4f}mm_{plane}"


def chain_head(problem: Problem, r_values) -> int:
    """Index of the r where the continuation in r starts: the one nearest the middle of the
    closed form's dexterous band d < r < r_d - d (paper section IV: there every direction is
    reachable, so a cold start is most likely to find a family), else the median r."""
    r = np.asarray(r_values, float)
    try:
        from .closedform import workspace_result

        lo, hi = workspace_result(problem, points=3)["dexterous_band"]
        if hi > lo:
            return int(np.argmin(np.abs(r - 0.5 * (lo + hi))))
    except Exception:  # noqa: BLE001 - only where to start
        pass
    return int(np.argsort(r)[(len(r) - 1) // 2])


def chain_predecessors(problem: Problem, r_values) -> list[int | None]:
    """For each r, the index of the r whose circle (same depth and plane) starts it, or None.

    The continuation in r: the circles of one depth and plane form two chains out from
    `chain_head`, in increasing r and in decreasing r; each circle's directions start from the
    solutions of the circle before it in its chain (a family moves continuously with the
    target), so only the head needs ranked cold starts for its first direction, and the
    result of every circle is still deterministic (it depends on its chain only, not on the
    engine or on which task finished first).

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml")
    >>> chain_predecessors(p, [0.001, 0.012, 0.023, 0.034, 0.044, 0.055])
    [1, 2, 3, None, 3, 4]
    """
    r = np.asarray(r_values, float)
    head = chain_head(problem, r)
    order = np.argsort(r, kind="stable")
    pos = int(np.flatnonzero(order == head)[0])
    pred: list[int | None] = [None] * len(r)
    for j in range(len(order)):
        if j < pos:
            pred[int(order[j])] = int(order[j + 1])
        elif j > pos:
            pred[int(order[j])] = int(order[j - 1])
    return pred


def _with_predecessors_first(todo: list, pred_key: dict) -> list:
    """``todo`` (in its cost order) with each task after the task it starts from, when that
    one is also to be computed (the order `hybrid_casadi.runs.ReadyQueue` needs)."""
    keys = {s[0] for s in todo}
    out, placed, rest = [], set(), list(todo)
    while rest:
        left = []
        for s in rest:
            before = pred_key.get(s[0])
            if before is None or before not in keys or before in placed:
                out.append(s)
                placed.add(s[0])
            else:
                left.append(s)
        if len(left) == len(rest):  # pragma: no cover - the chains have no cycles
            raise RuntimeError("workspace: circular task order")
        rest = left
    return out


def compute(problem: Problem, model: str = "sequential", r_values=None, depths=None, directions: int = 24,
            free: Sequence[str] | str | None = None, engine=None, out=None, force: bool = False,
            progress: bool = False, planes: Sequence[str] = PLANES, max_cold: int = DEFAULT_MAX_COLD,
            stored_only: bool = False, cold_directions: int | None = DEFAULT_COLD_DIRECTIONS,
            r_continuation: bool = False, fill: bool = True) -> dict:
    """The mechanics dexterous workspace (``workspace --model``): met direction arcs against r.

    Parameters
    ----------
    problem : Problem
        The robot (needs a chain, a tendon and a magnet).
    model : {"sequential", "coupled", "closed-form"}
        The IK model of each direction; ``"closed-form"`` uses the closed form's geometric IK
        (a cheap exact reference, not the CLI's closed-form ranges).
    r_values : sequence of float, optional
        Distances from the tube's axis (m); default `default_r_values` (8 values).
    depths : sequence of float, optional
        Target depths along world z (m); default `default_depth`.
    directions : int
        K, directions per circle (>= 4).
    free : str or sequence, optional
        The ``--free`` names (default tension, rotation, magnet-direction).
    engine : hybrid_casadi.runs.Engine, optional
        Where the tasks run (default `SerialEngine`).
    out : path, optional
        Run directory: ``tasks/*.json`` as they arrive, ``manifest.json``, ``workspace.json``,
        ``workspace.csv``, ``workspace.units.json``. A rerun skips tasks already there with
        the same inputs (``force`` recomputes).
    progress : bool
        A progress bar on stderr (when it is a terminal).
    planes : sequence of {"front", "side"}
    max_cold : int
        Ranked cold candidates per direction no neighbour reaches (``--max-cold``; each
        costs one or two cold IK solves, the price of an unmet direction).
    cold_directions : int or None
        Directions per circle that get those cold starts (``--cold-directions``, default
        `DEFAULT_COLD_DIRECTIONS`; None: every unmet one). The others are reached by
        continuation and mirror images or reported unmet with "cold starts skipped" in their
        reason; the result does not depend on the machine's speed.
    stored_only : bool
        Compute nothing: report the circles already in ``out`` (``--stored-only``; e.g. of a
        run still going on in another process), the others with task status ``"not run"``.
    r_continuation : bool
        ``--r-continuation``: start each circle from the solutions of its neighbour in r
        (`chain_predecessors`; the circles of a chain then run one after another). Default
        False: every circle on its own, all at once. Measured on the paper's robot
        (docs/workspace.md): the neighbour's start often lands on a saddle family at the new
        r, and the in-band front circles took 10-20 times as long as on their own.
    fill : bool
        The fill pass (``--no-fill`` switches it off): once every circle is done, each circle
        with an unmet direction that a neighbouring circle in r meets gets a fill task
        (`fill_task`, all of a round at once): those solutions walked to its target in 1 mm
        steps and continued round the circle (`hybrid_casadi.dexterity_search.fill_circle`);
        the circles next to one it changed get another round (`FILL_ROUNDS`). The entries
        replace the circle's; ``points[].fill`` reports what the rounds met.

    Returns
    -------
    dict
        The ``workspace.json`` object: ``model``, ``free``, ``depth`` (m; the first depth),
        ``depths`` (m), ``directions`` (K), ``points`` (per depth, r and plane: ``r``,
        ``depth`` m, ``plane``, ``met`` (angles of the met directions, rad), ``largest_arc``,
        ``met_measure``, ``closed_form_range`` (rad), ``geometric_met`` and
        ``geometric_fold_met`` (rad: the directions the straight-chain geometry reaches,
        `geometric_circle`; mechanics models only), ``statuses``, ``task``, ``fill``: null
        or the fill rounds' ``filled``/``spread`` angles (rad), ``tried``, ``seconds``,
        ``task_seconds``, ``rounds``), ``closed_form``
        (``r`` m, ``alpha_M``, ``beta_M`` rad on a fine grid), ``run`` (engine, tasks
        computed and reused, wall ``seconds``, ``solves``, ``solves_per_second``), ``units``.

    Examples
    --------
    Closed-form circles (exact, milliseconds): well inside the band the geometric IK meets
    only directions that leave the tube tip on its fixed-length surface:

    >>> import hybrid_casadi as hc
    >>> from hybrid_casadi.mech_workspace import compute
    >>> w = compute(hc.load_problem("problems/paper.toml"), "closed-form", [0.025], directions=8)
    >>> [(p["plane"], len(p["met"])) for p in w["points"]]  # doctest: +SKIP
    [('front', 3), ('side', 3)]
    >>> w["points"][0]["closed_form_range"] > 6.28
    True
    """
    from .runs import SerialEngine, TaskStore, fingerprint

    if model not in (*MECH_MODELS, "closed-form"):
        raise ProblemError(f"--model: {model!r}: expected sequential, coupled or closed-form")
    if not problem.has_chain or problem.magnet is None or not problem.tube.tendons:
        raise ProblemError(f"{problem.source}: the mechanics workspace needs a tendon, a ball chain "
                           "and a magnet")
    free = parse_free(free)
    directions = int(directions)
    max_cold = int(max_cold)
    if not 1 <= max_cold <= 10:
        raise ProblemError(f"--max-cold: {max_cold}: must be >= 1 and <= 10")
    if cold_directions is not None:
        if isinstance(cold_directions, bool) or int(cold_directions) != cold_directions or cold_directions < 1:
            raise ProblemError(f"--cold-directions: {cold_directions}: must be a positive integer or 'all'")
        cold_directions = int(cold_directions)
    if not 4 <= directions <= 720:
        raise ProblemError(f"--directions: {directions}: must be >= 4 and <= 720")
    r_values = default_r_values(problem) if r_values is None else np.asarray(r_values, float).ravel()
    depths = [default_depth(problem)] if depths is None else [float(z) for z in np.ravel(depths)]
    if len(r_values) == 0 or not np.all(np.isfinite(r_values)) or np.any(r_values < 0):
        raise ProblemError("--r-values: need finite distances >= 0 (m)")
    if not depths or not all(math.isfinite(z) for z in depths):
        raise ProblemError("--depth/--depths: need finite depths (m)")
    for plane in planes:
        plane_direction(plane, 0.0)
    from .document import to_document

    doc = to_document(problem)
    seed_fp = {}  # the coupled circles' seeded search (the sequential tasks do not depend on it)
    if model == "coupled":
        from . import dexterity_search as ds

        seed_fp = {"seed_stride": ds.SEED_STRIDE, "seed_failed_hold": ds.SEED_FAILED_HOLD,
                   "seed_release_fallback_last_only": ds.SEED_RELEASE_FALLBACK_LAST_ONLY}
        if not ds.SEED_UNMET:  # (absent where unmet seeds are tried: the tasks before the rule)
            seed_fp["seed_unmet"] = False
    by_place = {}  # (depth index, r index, plane) -> (key, fingerprint, args, depth, r, plane)
    chained = r_continuation and model in MECH_MODELS
    pred = chain_predecessors(problem, r_values) if chained else [None] * len(r_values)
    pred_key: dict[str, str] = {}  # task -> the task whose circle starts it
    for zi, z in enumerate(depths):
        for plane in planes:
            fps: dict[int, str] = {}

            def fp_of(i, z=z, plane=plane, fps=fps):  # a circle's fingerprint includes its chain's
                if i not in fps:
                    before = None if pred[i] is None else fp_of(pred[i])
                    fps[i] = fingerprint({"version": TASK_VERSION, "problem": doc,
                                          "target": target_point(problem, r_values[i], z), "plane": plane,
                                          "directions": directions, "model": model, "free": list(free)}
                                         | ({} if max_cold == DEFAULT_MAX_COLD else {"max_cold": max_cold})
                                         | {"cold_directions": cold_directions}
                                         | seed_fp
                                         | ({} if before is None else {"starts_from": before}))
                return fps[i]

            for i, r in enumerate(r_values):
                key = _task_key(z, r, plane)
                if pred[i] is not None:
                    pred_key[key] = _task_key(z, r_values[pred[i]], plane)
                by_place[zi, i, plane] = (key, fp_of(i), (problem, target_point(problem, r, z), plane, directions,
                                                          model, free, max_cold, cold_directions), z, float(r), plane)
    specs = [by_place[zi, i, plane] for zi in range(len(depths)) for i in range(len(r_values)) for plane in planes]
    store = TaskStore(out, "workspace") if out is not None else None
    results: dict = {}
    reused = []
    if store is not None and not force:
        for key, fp, *_ in specs:
            res = store.load(key, fp, finished=("done",))
            if res is not None:
                results[key] = res
                reused.append(key)
    todo = _with_predecessors_first(longest_first([s for s in specs if s[0] not in results], problem, store),
                                    pred_key)
    if stored_only:  # report what a (running or interrupted) run has finished, compute nothing
        for s in todo:
            results[s[0]] = {"status": "not run", "reason": "not in the run directory yet"}
        todo = []
    engine = engine or SerialEngine()
    fps = {s[0]: s[1] for s in specs}
    t0 = time.perf_counter()
    bar = _progress(len(specs), len(reused), progress)
    fills: dict = {}  # circle key -> its last fill task's result (`_fill_rounds`)
    computed_fills, fill_fps = 0, {}
    try:
        def task(s):  # started from its neighbour's stored result, or after that task
            before = pred_key.get(s[0])
            if before is None:
                return s[0], s[2]
            if before in results:
                return s[0], (*s[2], results[before])
            return s[0], s[2], before

        for key, res in engine.run(circle_task, [task(s) for s in todo]):
            results[key] = res
            if store is not None:
                store.save(key, fps[key], res)
            bar.set_postfix_str(key)
            bar.update(1)
        if fill and model in MECH_MODELS:
            run = _MapRun(engine, problem, model, tuple(free), specs, by_place, list(depths), list(r_values),
                          tuple(planes), store, force, stored_only)
            fills, computed_fills, fill_fps = _fill_rounds(run, results, reused, bar)
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    doc_out = _document(problem, model, free, depths, directions, specs, results, r_values, fills)
    doc_out["max_cold"] = max_cold
    doc_out["cold_directions"] = cold_directions
    solves = sum(len(results[s[0]].get("directions") or []) for s in todo if s[0] in results)
    doc_out["run"] = {**engine.describe(), "tasks": len(specs), "computed": len(todo), "reused": len(reused),
                      "fill_tasks": len(fills), "fill_computed": computed_fills,
                      "seconds": wall, "solves": solves,
                      "solves_per_second": solves / wall if wall > 0 and solves else None,
                      "nlp_builds": {str(p): n for p, n in _builds(results, todo).items()}}
    if store is not None and not stored_only:  # a report of a running run leaves its manifest alone
        tasks_done = {s[0]: {"fingerprint": s[1], "status": results.get(s[0], {}).get("status"),
                             "file": f"tasks/{s[0]}.json"} for s in specs}
        tasks_done |= {fkey: t | {"file": f"tasks/{fkey}.json"} for fkey, t in fill_fps.items()}
        store.write_manifest(tasks_done,
                             model=model, free=list(free), directions=directions, depths=depths,
                             r=[float(r) for r in r_values], run=doc_out["run"])
    if store is not None:
        write_outputs(Path(out), doc_out)
    return doc_out


def longest_first(specs: list, problem: Problem, store=None) -> list:
    """The tasks in decreasing order of their expected cost (longest-processing-time first,
    the classic list-scheduling rule: with K tasks of very unequal length on W workers the
    run ends at most (4/3 - 1/(3W)) times the best possible instead of up to twice).

    The cost of a circle is its ``seconds`` from an earlier run in the same store, when
    there is one (any inputs; a circle never timed counts as the longest timed one); among
    equal costs circles whose r lies outside the closed form's dexterous band come first:
    their unmet directions each cost cold starts, while a met circle is mostly cheap warm
    continuation steps. Ties keep the given order. The result of
    a task does not depend on the order (each circle starts from no process state,
    `_reset_warm_state`, and from its neighbour in r only when `chain_predecessors` says so:
    `compute` then runs it after that one, whatever this order).
    """
    lo, hi = None, None
    try:
        from .closedform import workspace_result

        lo, hi = workspace_result(problem, points=3)["dexterous_band"]
    except Exception:  # noqa: BLE001 - only an ordering hint
        pass

    prev = {s[0]: store.previous_seconds(s[0]) for s in specs} if store is not None else {}
    known = [t for t in prev.values() if t is not None]
    unknown = max(known) if known else 0.0  # a circle never timed may be long: early

    def cost(item):
        i, spec = item
        seconds = prev.get(spec[0])
        outside = lo is not None and not lo < spec[4] < hi
        return (-(unknown if seconds is None else seconds), 0 if outside else 1, i)

    return [s for _, s in sorted(enumerate(specs), key=cost)]


def _builds(results: dict, todo) -> dict:
    """NLPs compiled per worker process (pid) during this run."""
    out: dict = {}
    for s in todo:
        w = results.get(s[0], {}).get("worker")
        if w:
            out[w["pid"]] = out.get(w["pid"], 0) + int(w["nlp_builds"])
    return out


def _progress(total: int, initial: int, enabled: bool):
    import sys

    from tqdm import tqdm

    return tqdm(total=total, initial=initial, file=sys.stderr, unit="circle",
                disable=not (enabled and sys.stderr.isatty()), dynamic_ncols=True)


def _document(problem, model, free, depths, directions, specs, results, r_values, fills=None) -> dict:
    alpha, beta = closed_form_ranges(problem, r_values)
    cf_range = {}
    for i, r in enumerate(r_values):
        cf_range[("front", float(r))] = float(beta[i])
        cf_range[("side", float(r))] = float(alpha[i])
    geo = {}
    if model in MECH_MODELS:
        for _key, _fp, args, z, r, plane in specs:
            geo[(z, r, plane)] = geometric_circle(problem, args[1], plane, directions, free)
    points = []
    for key, _fp, _args, z, r, plane in specs:
        geo.setdefault((z, r, plane), ([False] * directions, [False] * directions))
        res = results.get(key) or {"status": "failed", "reason": "no result"}
        filled = (fills or {}).get(key)
        if filled is not None and filled.get("status") != "done":
            filled = None  # a failed fill task leaves the circle as it was
        entries = (filled or res).get("directions") or []
        met_flags = [e["status"] == "solved" for e in entries]
        largest, measure = arcs(met_flags) if entries else (None, None)
        angles = circle_angles(directions)
        reach, folded = geo[(z, r, plane)]
        points.append({
            "r": r, "depth": z, "plane": plane,
            "met": [e["angle"] for e in entries if e["status"] == "solved"],
            "largest_arc": largest, "met_measure": measure,
            "closed_form_range": cf_range[(plane, r)],
            "geometric_met": [float(a) for a, ok in zip(angles, reach, strict=True) if ok],
            "geometric_fold_met": [float(a) for a, ok in zip(angles, folded, strict=True) if ok],
            "statuses": [e["status"] for e in entries],
            "task": {"key": key, "status": res.get("status"), "reason": res.get("reason"),
                     "seconds": res.get("seconds")},
            "fill": None if filled is None else filled["fill"],
        })
    grid = np.linspace(0.0, float(max(np.max(r_values) * 1.1, 1e-6)), 241)
    ga, gb = closed_form_ranges(problem, grid)
    from .closedform import workspace_result

    w = workspace_result(problem, points=3)
    return {"model": model, "free": list(free), "depth": depths[0], "depths": depths, "directions": directions,
            "target_plane": "x-z (r along world x from the tube axis)", "points": points,
            "closed_form": {"r": grid.tolist(), "alpha_M": ga.tolist(), "beta_M": gb.tolist(),
                            "r_d": w["r_d"], "dexterous_band": w["dexterous_band"],
                            "chain_length": w["chain_length"]},
            "units": UNITS}


CSV_COLUMNS = ("depth", "r", "plane", "directions", "met_count", "largest_arc", "met_measure",
               "closed_form_range", "task_status", "geometric_count", "geometric_fold_count")


def write_outputs(out: Path, doc: dict) -> None:
    """``workspace.json``, ``workspace.csv`` (one row per point and plane) and its units."""
    write_json(out / "workspace.json", doc)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for p in doc["points"]:
        w.writerow([csv_cell(p["depth"]), csv_cell(p["r"]), p["plane"], doc["directions"], len(p["met"]),
                    csv_cell(p["largest_arc"]), csv_cell(p["met_measure"]), csv_cell(p["closed_form_range"]),
                    p["task"]["status"], len(p.get("geometric_met", [])), len(p.get("geometric_fold_met", []))])
    write_atomic(out / "workspace.csv", buf.getvalue())
    write_json(out / "workspace.units.json", {"depth": "m", "r": "m", "directions": "1", "met_count": "1",
                                              "largest_arc": "rad", "met_measure": "rad",
                                              "closed_form_range": "rad", "task_status": "",
                                              "geometric_count": "1", "geometric_fold_count": "1"})


# ---------------------------------------------------------------------- figure
def plot(doc: dict, path, title: str | None = None) -> None:
    """Fig. 3(c) with the mechanics: the closed form's alpha_M(r) (side) and beta_M(r)
    (front) as lines, the mechanics' largest arc (filled) and met measure (open markers)
    per r, and the measure the straight-chain geometry reaches (`geometric_circle`, grey
    triangles: all, and within the fold limit); one panel per plane, the dexterous band
    d_c < r < r_d - d_c shaded. mm and deg."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cf = doc["closed_form"]
    g = np.asarray(cf["r"]) * 1e3
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2), sharey=True)
    for ax, plane, key in ((axes[0], "side", "alpha_M"), (axes[1], "front", "beta_M")):
        lo, hi = cf["dexterous_band"]
        if hi > lo:
            ax.axvspan(lo * 1e3, hi * 1e3, color="#cde8cd", zorder=0, label="dexterous band (closed form)")
        ax.plot(g, np.degrees(cf[key]), "k-", lw=1.5,  # one legend for both panels
                label="closed form: alpha_M(r) side, beta_M(r) front")
        for j, z in enumerate(doc["depths"]):
            pts = sorted((p for p in doc["points"] if p["plane"] == plane and p["depth"] == z), key=lambda p: p["r"])
            r = np.array([p["r"] for p in pts]) * 1e3
            la = np.array([np.nan if p["largest_arc"] is None else p["largest_arc"] for p in pts])
            me = np.array([np.nan if p["met_measure"] is None else p["met_measure"] for p in pts])
            tag = f" (z = {1e3 * z:.1f} mm)" if len(doc["depths"]) > 1 else ""
            ax.plot(r, np.degrees(la), "o-", color=f"C{j}", label=f"{doc['model']}: largest arc{tag}")
            ax.plot(r, np.degrees(me), "s--", mfc="none", color=f"C{j}", label=f"{doc['model']}: met measure{tag}")
            if pts and "geometric_met" in pts[0]:
                step = 360.0 / doc["directions"]
                ax.plot(r, [step * len(p["geometric_met"]) for p in pts], "^:", color="0.55", mfc="none",
                        label=f"straight-chain geometry{tag}")
                ax.plot(r, [step * len(p["geometric_fold_met"]) for p in pts], "v:", color="0.35", mfc="none",
                        label=f"geometry, fold <= 84 deg{tag}")
        ax.set_xlabel("r, distance from the tube axis (mm)")
        ax.set_title(f"{plane} view ({'z-x' if plane == 'side' else 'x-y'} plane)")
        ax.set_yticks([0, 90, 180, 270, 360])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("approach-angle range (deg)")
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(title or (f"Dexterous workspace: closed form vs {doc['model']} model, K = {doc['directions']}, "
                           f"free: {', '.join(doc['free'])}"), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
