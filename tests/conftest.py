"""Shared fixtures: the repository's paths and a command-line runner (see `helpers`)."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import PROBLEMS, ROOT, run_cli


@pytest.fixture
def repo_root() -> Path:
    """The repository root."""
    return ROOT


@pytest.fixture
def problems_dir() -> Path:
    """The directory of the shipped problem files."""
    return PROBLEMS


@pytest.fixture
def cli():
    """`cli(*args, cwd=ROOT, timeout=300)` runs `python -m hybrid_casadi ARGS...`."""
    return run_cli
