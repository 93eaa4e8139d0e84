"""A `Problem` as a problem-file document, and changes to a problem by dotted keys.

The document is the TOML-equivalent dict that `hybrid_casadi.problem.build_problem` reads:
tables ``tube`` (with the list ``tendons``), ``chain``, ``magnet``, ``environment``,
``loads``, ``solver`` and ``ik``, every value in SI units (m, N, Pa, kg, T, rad). Going
through the document is how a problem changed from Python is validated exactly like a file
(one-line `ProblemError` for a bad value).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping

from .params import Problem
from .problem import apply_override, build_problem


def _plain(value):
    """Tuples to lists and dataclasses to dicts, recursively; None-valued keys dropped."""
    if dataclasses.is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if getattr(value, f.name) is not None}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def to_document(problem: Problem) -> dict:
    """The problem-file document of a `Problem` (plain dicts, lists, floats; SI units).

    ``build_problem(to_document(p))`` gives back an equal problem (apart from ``source``).

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml")
    >>> doc = hc.to_document(p)
    >>> doc["tube"]["length"], doc["chain"]["total_balls"]
    (0.1016, 10)
    """
    doc = _plain(problem)
    doc.pop("source", None)
    if problem.chain is None:
        doc.pop("chain", None)
    if problem.magnet is None:
        doc.pop("magnet", None)
    return doc


def with_values(problem: Problem, values: Mapping[str, object]) -> Problem:
    """A copy of ``problem`` with dotted keys set, validated like a problem file.

    Keys are the dotted paths of ``--set`` (``tube.tendons.0.tension``, ``magnet.direction``,
    ``chain.extended_balls``, ...); values in SI units. Raises `ProblemError` (one line,
    naming the key) for an unknown key or a bad value.

    Examples
    --------
    >>> import hybrid_casadi as hc
    >>> p = hc.load_problem("problems/paper.toml")
    >>> q = hc.with_values(p, {"tube.tendons.0.tension": 3.924, "chain.extended_balls": 8})
    >>> q.tube.tendons[0].tension, q.chain.extended_balls
    (3.924, 8)
    >>> hc.with_values(p, {"tube.length": -0.1})
    Traceback (most recent call last):
    ...
    hybrid_casadi.validation.ProblemError: ...tube.length...
    """
    doc = copy.deepcopy(to_document(problem))
    source = f"{problem.source}: with_values"
    for key, value in values.items():
        apply_override(doc, str(key), _plain(value), source)
    rebuilt = build_problem(doc, source)
    return dataclasses.replace(rebuilt, source=problem.source, name=problem.name)
