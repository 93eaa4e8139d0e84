"""The public Python API: load a problem, solve it forward or inverse, sweep it.

Every model dispatch of the package is here (the CLI, the batch and the scripts call these
functions), so a model name means the same everywhere:

* ``"closed-form"``: the paper's constant-curvature tube and straight chain (section III);
* ``"sequential"``: the paper's mechanics model (section II): the tube's Cosserat rod solved
  alone, then the chain's energy minimised on it, both in one NLP;
* ``"coupled"``: one energy minimisation of tube, tendons, pusher wire and chain, so the chain
  also loads the tube.

The solvers are imported on first use, so ``import hybrid_casadi`` stays light and changes
no global state.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence

from .params import Problem
from .results import ForwardResult, IKResult, WorkspaceResult
from .validation import ProblemError

MODELS = ("closed-form", "sequential", "coupled")
"""The model names accepted by every solve."""


def check_model(model: str, allowed: Sequence[str] = MODELS) -> str:
    """Return ``model`` if it is one of ``allowed``, else raise `ProblemError` (one line)."""
    if model not in allowed:
        raise ProblemError(f"model {model!r}: expected one of {', '.join(allowed)}")
    return model


def load_problem(path, overrides: Sequence[str] | Mapping[str, object] = ()) -> Problem:
    """Read, override and validate a problem file (TOML, SI units).

    Parameters
    ----------
    path : str or Path
        The problem file.
    overrides : sequence of ``"PATH=VALUE"`` strings, or a mapping of dotted keys to values
        The ``--set`` overrides, e.g. ``["tube.tendons.0.tension=3.924"]`` or
        ``{"magnet.direction": [0, 0, -1]}``.

    Returns
    -------
    Problem
        The immutable, validated problem. A bad file or value raises `ProblemError` with one
        line naming the file and the key.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 13.734})
    >>> p.tube.tendons[0].tension, p.chain.extended_balls
    (13.734, 4)
    """
    from .problem import load_problem as _load

    if isinstance(overrides, Mapping):
        from .document import with_values

        return with_values(_load(path), overrides)
    return _load(path, list(overrides))


def forward_object(problem: Problem, model: str = "sequential", *, starts: int | None = None,
                   warm: bool = False) -> dict:
    """The ``forward`` JSON object (plain dict) of one solve; see `forward`."""
    check_model(model)
    if model == "closed-form":
        from .closedform import forward_result

        return forward_result(problem)
    from .statics import forward_result

    return forward_result(problem, model=model, starts=starts, warm=warm)


def forward(problem: Problem, model: str = "sequential", *, starts: int | None = None,
            warm: bool = False) -> ForwardResult:
    """Forward statics (mechanics models) or kinematics (closed form) of a problem.

    Parameters
    ----------
    problem : Problem
        From `load_problem` (or `with_values`).
    model : {"sequential", "coupled", "closed-form"}
        See the module docstring; ``"sequential"`` is the paper's model.
    starts : int, optional
        Keep the lowest-energy admissible minimum of this many starts (default
        ``solver.starts``).
    warm : bool
        Start from the last solution of the same structure (fast re-solves along a path).

    Returns
    -------
    ForwardResult
        ``tip``, ``tube_tip`` (m), ``balls``, ``stable``, ... and ``to_json()``. A solver
        failure is a result with ``status == "failed"`` and a ``reason``, not an exception.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", ["tube.tendons.0.tension=13.734"])
    >>> r = hc.forward(p, model="coupled")
    >>> r.status, r.stable, r.balls.shape
    ('solved', True, (10, 3))
    >>> print(f"bent by {abs(r.tube_tip[0]) * 1e3:.0f} mm")  # doctest: +SKIP
    bent by 63 mm
    >>> hc.forward(p, model="closed-form").tip.round(4).tolist()  # doctest: +ELLIPSIS
    [...]
    """
    return ForwardResult(forward_object(problem, model, starts=starts, warm=warm))


def inverse(problem: Problem, goal, direction, model: str = "sequential", *,
            place_magnet: bool = False, warm: bool = False, free=None) -> IKResult:
    """Inverse kinematics: the inputs that put the distal ball at ``goal`` along ``direction``.

    Parameters
    ----------
    problem : Problem
        The robot; its inputs (tensions, base rotation, magnet) are the start and the fixed
        values of what is not solved for.
    goal : (3,) array_like
        Distal ball centre, m, world frame.
    direction : (3,) array_like
        Approach direction of the last chain link (normalised here).
    model : {"sequential", "coupled", "closed-form"}
    place_magnet : bool
        Also choose the external magnet's position (within the ``[ik]`` region).
    warm : bool
        Try the last solution of the same structure first (paths of goals).
    free : str or iterable of str, optional
        The inputs to solve for (mechanics models): ``tension``, ``rotation``,
        ``magnet-direction`` (the default set), ``magnet-position`` (= ``place_magnet``),
        ``insertion`` (the base moved along world z, ``ik.insertion_min .. max``, m) and
        ``extension`` (the number of extended balls); the others keep their problem values.

    Returns
    -------
    IKResult
        ``status`` is ``solved`` only when a forward re-solve from the found inputs is stable
        and reproduces the goal within 0.1 mm and 0.5 degree (closed form: exactly);
        ``unreachable`` gives the closest pose and the reason.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml")
    >>> fk = hc.forward(p.with_tensions([9.0]), model="closed-form")
    >>> ik = hc.inverse(p, fk.tip, fk.tip_direction, model="closed-form")
    >>> ik.status, round(float(ik.tendon_tensions[0]), 6), ik.position_error < 1e-9
    ('solved', 9.0, True)
    """
    check_model(model)
    if model == "closed-form":
        from .closedform import ik_result

        return IKResult(ik_result(problem, goal, direction))
    from .ik import ik_result

    return IKResult(ik_result(problem, goal, direction, model=model, place_magnet=place_magnet, warm=warm,
                              free=free))


def dexterity(problem: Problem, target, plane: str = "both", directions: int = 24,
              model: str = "sequential", free=None, **options):
    """A target approached from every direction of the front and/or side circle (paper V-B).

    Each plane's K directions are solved as a continuation around the circle, both ways,
    with ranked cold starts and mirror images where no neighbour helps
    (`hybrid_casadi.dexterity_search`, docs/dexterity.md). Only a stable forward re-solve
    within 0.1 mm and 0.5 degree counts as met.

    Parameters
    ----------
    problem : Problem
        The robot, the magnet (use ``magnet.field = "exact"`` when it comes close) and the
        ``[ik]`` bounds.
    target : (3,) array_like
        The distal ball's goal, m.
    plane : {"both", "front", "side"}
        Front: directions (cos a, sin a, 0); side: (sin a, 0, cos a).
    directions : int
        Directions per plane, a = 2 pi k / K.
    model : {"sequential", "coupled"}
    free : str or iterable of str, optional
        Free inputs as in `inverse` (the demonstration frees all six).
    **options
        ``max_cold``, ``both_ways``, ``mirrors`` of `dexterity_search.solve_circle`.

    Returns
    -------
    DexterityResult
        ``directions`` (one dict per requested direction, the entries of dexterity.json),
        ``summary`` (met counts per plane and family, the family switches), ``to_json()``.

    Examples
    --------
    Skipped in the doctests: a circle takes minutes (cold IK solves with NLP builds).

    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/dexterity.toml")
    >>> free = "tension,rotation,magnet-direction,magnet-position,insertion,extension"
    >>> r = hc.dexterity(p, [0.025, 0.0, 0.110], plane="front", directions=24, free=free)  # doctest: +SKIP
    >>> r.summary["front"]["requested"], len(r.met("front")) <= 24  # doctest: +SKIP
    (24, True)
    """
    check_model(model, ("sequential", "coupled"))
    from .dexterity_search import DexterityResult, dexterity_document

    return DexterityResult(dexterity_document(problem, target, plane, directions, model, free, **options))


def workspace(problem: Problem) -> WorkspaceResult:
    """The paper's dexterous workspace (section IV): alpha_M(r), beta_M(r) of the closed form.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> w = hc.workspace(hc.load_problem("problems/paper.toml"))
    >>> print(f"r_d = {w.r_d * 1e3:.1f} mm, band {w.dexterous_band.round(4).tolist()} m")
    r_d = 64.7 mm, band [0.0032, 0.0615] m
    """
    from .closedform import workspace_result

    return WorkspaceResult(workspace_result(problem))


def _scalar(value):
    """numpy scalars and arrays as plain Python values (for documents and JSON)."""
    return value.tolist() if hasattr(value, "tolist") else value


def sweep(problem: Problem, axes: Mapping[str, Sequence], model: str = "sequential",
          *, warm: bool = True) -> list[ForwardResult]:
    """Forward solves over every combination of the ``axes`` values (last axis fastest).

    Parameters
    ----------
    problem : Problem
        The base problem.
    axes : mapping of dotted key to a sequence of values
        As in a batch file's ``[axes]`` table, e.g. ``{"tube.tendons.0.tension": [0, 5, 10]}``.
    model : {"sequential", "coupled", "closed-form"}
    warm : bool
        Start each mechanics solve from the previous one (continuation along the sweep).

    Returns
    -------
    list of ForwardResult
        One per combination, in order; each result's ``data["case"]["inputs"]`` holds its
        axis values (as in a batch's case files).

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", ["chain.total_balls=0"])
    >>> rs = hc.sweep(p, {"tube.tendons.0.tension": [0.0, 2.0, 4.0, 6.0, 8.0]})
    >>> [r.status for r in rs]
    ['solved', 'solved', 'solved', 'solved', 'solved']
    >>> bool(all(a.tube_tip[0] < b.tube_tip[0] for a, b in zip(rs, rs[1:])))  # bends towards +x
    True
    """
    from .document import with_values

    check_model(model)
    keys = list(axes)
    results = []
    for combo in itertools.product(*([_scalar(v) for v in axes[k]] for k in keys)):
        values = dict(zip(keys, combo, strict=True))
        case = with_values(problem, values)
        data = forward_object(case, model, warm=warm and model != "closed-form")
        data["case"] = {"index": len(results), "inputs": values, "model": model}
        results.append(ForwardResult(data))
    return results
