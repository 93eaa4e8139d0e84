"""What it would take to meet a direction the dexterity search did not (docs/dexterity.md,
'What it would take').

For an unmet direction the search reports the closest stable pose it found and why it
stopped there (`hybrid_casadi.dexterity_search.classify_miss`). That says what limits the
robot, not what would lift the limit. Here each candidate change of the design or of the
operator's bounds (`Relaxation`: a stronger magnet, a magnet allowed closer, more balls,
more tendon tension) is applied to the problem, and the same direction is solved again with
the mechanics IK (`hybrid_casadi.ik.ik_result`'s own starts, then the search's closest
pose as one more start). A change
*works* when the forward re-solve of the found inputs is a stable equilibrium within 0.1 mm
and 0.5 degree of the goal, with the magnet's clearance, under the changed problem: the
same test as a met direction (`hybrid_casadi.ik.ik_result`'s round trip).

The changes are one at a time, so a direction that needs two of them shows none working;
the list is data (`default_relaxations`), and a caller may pass its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from . import interrupts
from .params import Problem

MAX_EXTENSIONS = 2
"""Extension counts (best ranked, `hybrid_casadi.ik.rank_extensions`) a change is tried with
from the IK's own starts, besides the closest pose's own count: with every input free the
IK would otherwise try every count of 1-10, a cold structure each (minutes a change)."""


@dataclass(frozen=True)
class Relaxation:
    """One change of the problem: ``apply(problem) -> problem`` and the extensions (number
    of extended balls) to start from, given the closest pose's count ``n``."""

    name: str
    description: str
    apply: Callable[[Problem], Problem]
    extensions: Callable[[Problem, int], Sequence[int]] = lambda problem, n: (n,)


def _field(factor: float) -> Relaxation:
    def apply(p: Problem) -> Problem:
        return replace(p, magnet=replace(p.magnet, remanence=p.magnet.remanence * factor))

    return Relaxation(f"field x{factor:g}",
                      f"the external magnet's moment x{factor:g} (remanence x{factor:g} at the same size: "
                      f"every field and gradient x{factor:g} at the same pose)", apply)


def _closer() -> Relaxation:
    def apply(p: Problem) -> Problem:
        ik = p.ik
        return replace(p, ik=replace(ik, magnet_min_distance=0.5 * ik.magnet_min_distance,
                                     magnet_clearance=min(ik.magnet_clearance, 0.001)))

    return Relaxation("magnet closer", "ik.magnet_min_distance halved and ik.magnet_clearance 1 mm "
                      "(the magnet's cylinder may come within 1 mm of the robot)", apply)


def _nodes_for(p: Problem) -> int:
    """Collocation intervals the problem needs at its fewest extended balls (every inner ball
    and load point on a node, `hybrid_casadi.validation.minimum_intervals`), at least its own."""
    from .validation import minimum_intervals

    L, c = p.tube.length, p.chain
    inside = c.total_balls - min(c.extended_balls, p.ik.extended_balls_min)
    points = [load.s for load in p.loads] + [L - k * c.ball_diameter for k in range(inside)]
    return max(p.solver.nodes, minimum_intervals(L, points))


def _more_balls(extra: int) -> Relaxation:
    def apply(p: Problem) -> Problem:
        c = p.chain
        more = replace(p, chain=replace(c, total_balls=c.total_balls + extra),
                       ik=replace(p.ik, extended_balls_max=p.ik.extended_balls_max + extra))
        return replace(more, solver=replace(more.solver, nodes=_nodes_for(more)))

    def extensions(p: Problem, n: int) -> Sequence[int]:
        return tuple(sorted({n, min(n + extra, p.ik.extended_balls_max)}))

    return Relaxation(f"{extra} more balls", f"chain.total_balls and ik.extended_balls_max + {extra} (solver.nodes "
                      f"raised where the longer inner chain needs more intervals); starts at the closest pose's "
                      f"extension and {extra} balls more", apply, extensions)


def _tension(factor: float) -> Relaxation:
    def apply(p: Problem) -> Problem:
        return replace(p, ik=replace(p.ik, max_tension=p.ik.max_tension * factor))

    return Relaxation(f"tension x{factor:g}", f"ik.max_tension x{factor:g}", apply)


def default_relaxations() -> list[Relaxation]:
    """Field x1.5 and x2, the magnet closer, 3 more balls, tension x2 (in this order)."""
    return [_field(1.5), _field(2.0), _closer(), _more_balls(3), _tension(2.0)]


def start_of(problem: Problem, entry: dict) -> dict | None:
    """The closest pose of a dexterity.json entry as IK start inputs (None: no pose), the
    same inputs a coupled circle's sequential seed gives (`dexterity_search.seed_hint`)."""
    from .dexterity_search import seed_hint

    hint = seed_hint(problem, entry)
    if hint is not None:
        hint.pop("label")
    return hint


def what_it_would_take(problem: Problem, target, entry: dict, model: str = "sequential", free=None,
                       relaxations: Sequence[Relaxation] | None = None,
                       max_starts: int | None = None, max_extensions: int | None = MAX_EXTENSIONS) -> list[dict]:
    """Solve an unmet direction again under each change of ``relaxations``.

    Parameters
    ----------
    problem : Problem
        The problem the search ran on.
    target : (3,) array_like
        The goal of the distal ball's centre, m.
    entry : dict
        The direction's dexterity.json entry (``direction`` and its closest pose).
    model : {"sequential", "coupled"}
    free : str or iterable of str, optional
        The free inputs of the search (`hybrid_casadi.ik.parse_free`).
    relaxations : sequence of Relaxation, optional
        Default `default_relaxations`.
    max_starts : int, optional
        Cold starts of `hybrid_casadi.ik.ik_result` per change (default: all of them).
    max_extensions : int, optional
        With ``extension`` free: the best-ranked extension counts `hybrid_casadi.ik.ik_result`
        tries per change (default `MAX_EXTENSIONS`; None: all of them, up to 10 structures).

    Returns
    -------
    list of dict
        Per change: ``change``, ``description``, ``met`` (bool), ``status``, ``reason``, ``start``,
        ``position_error`` (m), ``direction_error`` (rad), ``stable``, ``extended_balls``,
        ``magnet_clearance`` (m), ``seconds`` (s). Empty when the entry has no pose to start from.

    Examples
    --------
    Skipped in the doctests (IK solves, seconds each):

    >>> import hybrid_casadi as hc                                         # doctest: +SKIP
    >>> r = hc.dexterity(p, target, plane="side", directions=24, free=free, what_if=True)  # doctest: +SKIP
    >>> [(t["change"], t["met"]) for t in r.directions[7]["what_it_would_take"]]  # doctest: +SKIP
    [('field x1.5', False), ('field x2', True), ...]
    """
    from . import ik as ikmod
    from .dexterity_search import solve_direction

    start = start_of(problem, entry)
    if start is None:
        return []
    free_set = ikmod.parse_free(free)
    goal = np.asarray(target, float)
    v = np.asarray(entry["direction"], float)
    report = []
    for rel in default_relaxations() if relaxations is None else relaxations:
        t0 = time.perf_counter()
        relaxed = rel.apply(problem)
        try:  # the IK's own starts on the changed problem, then the closest pose found before
            out = ikmod.ik_result(relaxed, goal, v, model, free=free_set, max_starts=max_starts,
                                  max_extensions=max_extensions)
            out["start"] = "the IK's own starts"
            if out["status"] != "solved":
                hints = [start | {"extended_balls": int(n), "label": f"what if {rel.name}: from the closest pose"
                                  + ("" if n == start["extended_balls"] else f", {n} balls")}
                         for n in rel.extensions(relaxed, start["extended_balls"])]
                out2, _ = solve_direction(relaxed, goal, v, model, free_set, hints=hints, max_cold=0)
                if out2 is not None and (out2["status"] == "solved" or out["position_error"] is None):
                    out = out2
        except Exception as exc:  # noqa: BLE001 - one change failing is a result, not an abort
            interrupts.reraise_if_interrupt(exc)
            out = {"status": "failed", "reason": " ".join(f"{type(exc).__name__}: {exc}".split())}
        report.append({"change": rel.name, "description": rel.description, "met": out["status"] == "solved",
                       "status": out["status"], "reason": out.get("reason"), "start": out.get("start"),
                       "position_error": out.get("position_error"), "direction_error": out.get("direction_error"),
                       "stable": out.get("stable"), "extended_balls": out.get("extended_balls"),
                       "magnet_clearance": out.get("magnet_clearance"), "seconds": time.perf_counter() - t0})
    return report


def attach(problem: Problem, target, entries: list[dict], model: str = "sequential", free=None,
           relaxations: Sequence[Relaxation] | None = None, max_starts: int | None = None) -> dict:
    """`what_it_would_take` for every unmet entry, stored as its ``what_it_would_take``;
    returns the count of directions each change makes met (``{change: count}``)."""
    counts: dict[str, int] = {}
    for e in entries:
        if e["status"] == "solved":
            continue
        e["what_it_would_take"] = what_it_would_take(problem, target, e, model, free, relaxations, max_starts)
        for t in e["what_it_would_take"]:
            counts[t["change"]] = counts.get(t["change"], 0) + int(t["met"])
    return counts


def summary_line(counts: dict[str, int], unmet: int) -> str:
    """One line: of the unmet directions, how many each change makes met."""
    if not unmet:
        return "what it would take: every direction met"
    parts = ", ".join(f"{name} {n}" for name, n in counts.items())
    return f"what it would take (of {unmet} unmet, met with one change): {parts or 'no pose to start from'}"


__all__ = ["Relaxation", "attach", "default_relaxations", "start_of", "summary_line", "what_it_would_take"]
