"""Shared paths, the paper's test configurations and a command-line runner for the tests.

A plain module (not a test file): tests import it directly (`tests` is on pytest's
`pythonpath`, see pyproject.toml).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from hybrid_casadi import load_problem

ROOT = Path(__file__).resolve().parents[1]
"""The repository root."""
PROBLEMS = ROOT / "problems"
"""The shipped problem files."""
PAPER = str(PROBLEMS / "paper.toml")
LITERAL = str(PROBLEMS / "paper_literal.toml")
TENSIONS = (0.0, 3.924, 13.734)
"""The experiments' tendon loads, N (0, 0.4 and 1.4 kg)."""
DIRECTIONS = {"+y": "[0,1,0]", "-y": "[0,-1,0]", "+z": "[0,0,1]", "-z": "[0,0,-1]"}
"""The experiments' magnet dipole directions, as `--set` values."""


def problem(path=PAPER, tension=0.0, extended=4, direction="+y", *extra, nodes=20):
    """One of the paper's configurations (tendon tension N, extended balls, magnet direction)."""
    return load_problem(path, [f"tube.tendons.0.tension={tension}",
                               f"chain.extended_balls={extended}",
                               f"magnet.direction={DIRECTIONS.get(direction, direction)}",
                               f"solver.nodes={nodes}", *extra])


def run_cli(*args, cwd=ROOT, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run `python -m hybrid_casadi ARGS...` in a subprocess (text output captured)."""
    return subprocess.run([sys.executable, "-m", "hybrid_casadi", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout)
