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
import time
from collections.abc import Mapping, Sequence

from .params import Problem
from .results import ForwardResult, IKResult, Result, WorkspaceResult
from .validation import ProblemError

MODELS = ("closed-form", "sequential", "coupled")
"""The model names accepted by every solve."""


def check_model(model: str, allowed: Sequence[str] = MODELS) -> str:
    """Return ``model`` if it is one of ``allowed``, else raise `ProblemError` (one line)."""
    if model not in allowed:
        raise ProblemError(f"model {model!r}: expected one of {', '.join(allowed)}")
    return model


def validate_problem(problem: Problem) -> Problem:
    """Check a `Problem` exactly as a problem file is checked; return it unchanged.

    Every solve calls this at its entry, so parameters built in Python (e.g.
    ``dataclasses.replace(problem.tube, length=-0.1)``) fail with the same one-line
    `ProblemError` as the file would, instead of a solver error.

    Examples
    --------
    >>> import dataclasses, hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml")
    >>> bad = dataclasses.replace(p, tube=dataclasses.replace(p.tube, length=-0.1))
    >>> hc.forward(bad)
    Traceback (most recent call last):
    ...
    hybrid_casadi.validation.ProblemError: problems/paper.toml: tube.length: must be > 0, got -0.1
    """
    if not isinstance(problem, Problem):
        raise ProblemError(f"expected a hybrid_casadi.Problem (from load_problem), got {type(problem).__name__}")
    from .document import to_document
    from .validation import check_consistency, validate_document

    source = getattr(problem, "source", None) or "<python>"
    doc = to_document(problem)
    validate_document(doc, source)
    check_consistency(doc, source)
    return problem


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
                   warm: bool = False, seed: int = 0) -> dict:
    """The ``forward`` JSON object (plain dict) of one solve; see `forward`."""
    check_model(model)
    validate_problem(problem)
    if model == "closed-form":
        from .closedform import forward_result

        return forward_result(problem)
    from .statics import forward_result

    return forward_result(problem, model=model, starts=starts, warm=warm, seed=seed)


def forward(problem: Problem, model: str = "sequential", *, starts: int | None = None,
            warm: bool = False, seed: int = 0) -> ForwardResult:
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
    seed : int
        Seeds the random starts 2..K of ``starts`` (start 1 is the closed-form one), so a
        multi-start run is reproducible; recorded as ``solver.seed``.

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
    return ForwardResult(forward_object(problem, model, starts=starts, warm=warm, seed=seed))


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
    validate_problem(problem)
    if model == "closed-form":
        from .closedform import ik_result

        return IKResult(ik_result(problem, goal, direction))
    from .ik import ik_result

    return IKResult(ik_result(problem, goal, direction, model=model, place_magnet=place_magnet, warm=warm,
                              free=free))


def dexterity(problem: Problem, target, plane: str = "both", directions: int = 24,
              model: str = "sequential", free=None, *, what_if: bool = False, **options):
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
    what_if : bool
        Then, for every unmet direction, what it would take (`hybrid_casadi.what_if`: the
        direction solved again under each change, one at a time: field x1.5 and x2, the
        magnet closer, 3 more balls, tension x2), stored as the entry's
        ``what_it_would_take`` and counted per plane in ``what_it_would_take``.
    **options
        ``max_cold``, ``both_ways``, ``mirrors``, ``cold_budget``, ``cold_directions`` of
        `dexterity_search.solve_circle`.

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

    doc = dexterity_document(problem, target, plane, directions, model, free, **options)
    if what_if:
        from . import what_if as wi

        t0 = time.perf_counter()
        doc["what_it_would_take"] = {}
        for pl in doc["summary"]:
            entries = [e for e in doc["directions"] if e["plane"] == pl]
            doc["what_it_would_take"][pl] = {"unmet": sum(e["status"] != "solved" for e in entries),
                                            "met_with": wi.attach(problem, target, entries, model, free)}
        doc["what_it_would_take"]["seconds"] = time.perf_counter() - t0
    return DexterityResult(doc)


def workspace(problem: Problem, model: str = "closed-form", *, r_values=None, depths=None,
              directions: int = 24, free=None, scheduler: str | None = None, workers: int = 1,
              out=None, force: bool = False, r_continuation: bool = False, cold_directions="default",
              fill: bool = True):
    """The dexterous workspace: alpha_M(r), beta_M(r) (paper section IV, Fig. 3(c)).

    Parameters
    ----------
    problem : Problem
    model : {"closed-form", "sequential", "coupled"}
        ``"closed-form"``: the paper's closed-form ranges (a `WorkspaceResult`). A mechanics
        model: for each target (r from the axis, at each depth) the circle of ``directions``
        approach directions is solved by inverse kinematics in the front and the side plane
        (`hybrid_casadi.mech_workspace.compute`), on the engine chosen by ``scheduler`` /
        ``workers`` (serial, a local Dask cluster, or ``"tcp://HOST:PORT"``); returns a
        `Result` whose data is ``workspace.json`` (met angles, largest arc, met measure and
        the closed form's range per r and plane, rad; r and depth in m).
    r_values, depths, directions, free, out, force
        As the ``workspace --model`` options (m; ``out`` the run directory, resumable).
    r_continuation : bool
        Each circle starts from its neighbour in r (``--r-continuation``; default False).
    cold_directions : int or None
        ``--cold-directions`` (default `hybrid_casadi.mech_workspace.DEFAULT_COLD_DIRECTIONS`;
        None: every unmet direction).
    fill : bool
        The fill pass: unmet directions walked from the met ones of the neighbouring r
        (default True; ``--no-fill`` switches it off).

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> w = hc.workspace(hc.load_problem("problems/paper.toml"))
    >>> print(f"r_d = {w.r_d * 1e3:.1f} mm, band {w.dexterous_band.round(4).tolist()} m")
    r_d = 64.7 mm, band [0.0032, 0.0615] m
    """
    check_model(model)
    if model == "closed-form":
        from .closedform import workspace_result

        return WorkspaceResult(workspace_result(problem))
    from . import mech_workspace
    from .runs import make_engine

    with make_engine(scheduler, workers) as engine:
        doc = mech_workspace.compute(problem, model, r_values=r_values, depths=depths, directions=directions,
                                     free=free, engine=engine, out=out, force=force, r_continuation=r_continuation,
                                     fill=fill,
                                     cold_directions=(mech_workspace.DEFAULT_COLD_DIRECTIONS
                                                      if cold_directions == "default" else cold_directions))
    return Result(doc)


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


def export_vtk(result: ForwardResult | dict, path, problem: Problem | None = None):
    """Write a solved robot for VTK tools (ParaView, PyVista): legacy ASCII PolyData.

    The centreline as a polyline and the ball centres as vertices (and a polyline), with
    point data ``radius`` (m), ``kind`` (0 tube, 1 ball inside, 2 extended ball),
    ``arc_length`` (m) and the vector ``dipole``; world frame, m. No vtk dependency
    (`hybrid_casadi.plots.export`).

    Parameters
    ----------
    result : ForwardResult or dict
        A `forward` result (any model).
    path : str or Path
        The file, ending in ``.vtk``.
    problem : Problem, optional
        For the tube and ball radii and which balls are inside the tube (without it: tube
        radius 0, ball radius half the median ball spacing, every ball extended).

    Returns
    -------
    pathlib.Path
        The file written.

    Examples
    --------
    >>> import tempfile, pathlib, hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", ["tube.tendons.0.tension=13.734"])
    >>> r = hc.forward(p, model="closed-form")
    >>> f = hc.export_vtk(r, pathlib.Path(tempfile.mkdtemp()) / "robot.vtk", problem=p)
    >>> f.read_text().splitlines()[:5]
    ['# vtk DataFile Version 3.0', 'hybrid_casadi robot: closed-form model, solved (m)',
     'ASCII', 'DATASET POLYDATA', 'POINTS 51 double']
    """
    from .plots.export import export_vtk as _export

    return _export(result, path, problem)


def export_html(result: ForwardResult | dict, problem: Problem, path):
    """Write an interactive 3-D view of a solved robot as one self-contained HTML page.

    Tube, balls at their true size, dipoles and the external magnet's cylinder at its
    position, x up as in every figure; the forward JSON object is embedded. Needs plotly,
    the optional extra: ``pip install "hybrid_casadi[viz]"`` (without it a one-line
    `ProblemError` says so).

    Parameters
    ----------
    result : ForwardResult or dict
        A `forward` result (any model).
    problem : Problem
        The problem it was solved for.
    path : str or Path
        The file, ending in ``.html``.

    Returns
    -------
    pathlib.Path
        The file written.

    Examples
    --------
    >>> import tempfile, pathlib, hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", ["tube.tendons.0.tension=13.734"])
    >>> r = hc.forward(p, model="closed-form")
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "robot.html"
    >>> # skipped: needs the optional extra (plotly)
    >>> hc.export_html(r, p, out).name  # doctest: +SKIP
    'robot.html'
    """
    from .plots.export import export_html as _export

    return _export(result, problem, path)


def jacobian(problem: Problem, model: str = "sequential", wrt=None):
    """Sensitivities of the equilibrium: d(tip, tip_direction, tube_tip_proxy)/d(w).

    From the NLP's KKT system at the solved point (the implicit function theorem; exact to
    round-off, no extra solves), for w among the inputs and the model parameters
    (docs/sensitivity.md).

    Parameters
    ----------
    problem : Problem
    model : {"sequential", "coupled"}
    wrt : str or sequence of str, optional
        Dotted keys (comma-separated text or a list): ``tube.tendons.K.tension`` (or
        ``tension`` for all), ``tube.base_rotation``, ``insertion`` (= ``tube.base_position[2]``),
        ``tube.youngs_modulus``, ``tube.shear_modulus``, ``tube.precurvature``,
        ``tube.tendons.K.angle`` / ``.offset``, ``chain.remanence``, ``magnet.remanence``,
        ``magnet.position``, ``magnet.direction`` (a vector key stands for its three components,
        ``magnet.position[1]`` for one). Default: the actuation inputs.

    Returns
    -------
    JacobianResult
        ``outputs``, ``wrt`` (names with units), ``matrix`` (rows = outputs, SI units),
        ``forward``. A contact that is active with a nonzero force is held closed; one at its
        switch point (zero force) is treated as open and listed in ``weakly_active_contacts``.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 3.924})
    >>> J = hc.jacobian(p, wrt="tension,magnet.position[1]")
    >>> J.wrt
    ['tube.tendons.0.tension [N]', 'magnet.position[1] [m]']
    >>> J.matrix.shape, J.outputs[0]
    ((9, 2), 'tip[0] [m]')
    >>> print(f"{J.column('tube.tendons.0.tension')[0] * 1e3:.2f} mm/N")  # doctest: +SKIP
    2.91 mm/N
    """
    check_model(model, ("sequential", "coupled"))
    from .sensitivity import JacobianResult, jacobian_object

    return JacobianResult(jacobian_object(problem, model, wrt))


def calibrate(batch, measured, fit, model: str = "sequential", *, out=None, overrides: Sequence[str] = ()) -> dict:
    """Least-squares calibration of model parameters to measured ball positions.

    Parameters
    ----------
    batch : str or Path
        A batch file (its cases are the experiments).
    measured : str or Path
        The measured CSV (``case, tube_tip_proxy_x/y/z, tip_x/y/z``, m; the ``batch --measured``
        format).
    fit : str or sequence of str
        Parameter names as `jacobian`'s ``wrt`` (e.g. ``"tube.youngs_modulus,tube.tendons.0.angle"``);
        each is changed by the same amount in every case.
    model : {"sequential", "coupled"}
    out : str or Path, optional
        Write ``calibration.json``, ``calibrated.toml`` and ``table.md`` there.

    Returns
    -------
    dict
        The ``calibration.json`` object: ``fit``, ``estimate``, ``standard_error`` (Gauss-Newton,
        scaled by the residual variance), ``correlation``, ``rms_before``, ``rms_after`` (m),
        ``iterations``, ``status``; plus ``table_before`` / ``table_after`` (Table I, markdown)
        and ``calibrated_problem`` (the base problem document at the estimate).

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> res = hc.calibrate("batches/paper_24.toml", "data/measured.csv",  # doctest: +SKIP
    ...                    "tube.youngs_modulus,tube.tendons.0.angle")
    >>> res["estimate"], res["standard_error"]  # doctest: +SKIP
    """
    check_model(model, ("sequential", "coupled"))
    from .calibration import calibrate_batch

    return calibrate_batch(batch, measured, fit, model, out, overrides)


def propagate_uncertainty(problem: Problem, sigmas, model: str = "sequential") -> dict:
    """1-sigma covariance of the tip and the tube-tip proxy from parameter standard deviations.

    Linear propagation Sigma_y = J diag(sigma^2) J^T with the exact Jacobian (`jacobian`);
    docs/sensitivity.md says where it agrees with Monte Carlo.

    Parameters
    ----------
    problem : Problem
    sigmas : mapping of name to standard deviation (SI), or a path to an ``--uncertainty`` TOML
        Names as `jacobian`'s ``wrt``; a vector key with one number means each component.
    model : {"sequential", "coupled"}

    Returns
    -------
    dict
        ``tip`` and ``tube_tip_proxy``: ``covariance`` (3x3, m^2), ``semi_axes`` (m, ascending),
        ``axes`` (columns), ``sigma_xyz`` (m); ``wrt``, ``sigma``.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 3.924})
    >>> u = hc.propagate_uncertainty(p, {"tube.youngs_modulus": 1e6, "magnet.position": 1e-3})
    >>> len(u["tip"]["semi_axes"]), u["units"]["covariance"]
    (3, 'm^2')
    """
    check_model(model, ("sequential", "coupled"))
    from .uncertainty import load_uncertainty, propagate

    if not isinstance(sigmas, Mapping):
        sigmas = load_uncertainty(sigmas)
    return propagate(problem, dict(sigmas), model)[0]
