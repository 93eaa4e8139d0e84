"""Every docstring example of the package runs (numpydoc ``Examples`` sections as doctests).

Run from the repository root's point of view: the examples read ``problems/*.toml``.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
from pathlib import Path

import pytest

import hybrid_casadi

ROOT = Path(__file__).resolve().parents[1]
MODULES = sorted(m.name for m in pkgutil.walk_packages(hybrid_casadi.__path__, "hybrid_casadi.")
                 if not m.name.endswith("__main__"))


@pytest.mark.parametrize("name", ["hybrid_casadi", *MODULES])
def test_docstring_examples(name, monkeypatch):
    monkeypatch.chdir(ROOT)
    module = importlib.import_module(name)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE | doctest.IGNORE_EXCEPTION_DETAIL
    result = doctest.testmod(module, optionflags=flags, report=True, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_public_functions_have_examples():
    """Every function of the facade documents itself with a runnable example."""
    for name in hybrid_casadi.__all__:
        obj = getattr(hybrid_casadi, name)
        if callable(obj) and not isinstance(obj, type):
            assert obj.__doc__ and "Examples" in obj.__doc__ and ">>>" in obj.__doc__, name
