"""The subcommands of ``hybrid-casadi``: one module each, with ``register(subparsers)`` (its
arguments) and ``run(args) -> int`` (its exit status). `hybrid_casadi.cli` lists them in
``COMMANDS`` and does the process-wide work (signals, errors, exit).

Exit status: 0 done; 1 the solver failed or is inaccurate (the JSON says so); 2 bad input
or an output that cannot be written; 3 the goal is unreachable.
"""

from __future__ import annotations

import argparse

from ..validation import LIMITS

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_UNREACHABLE = 0, 1, 2, 3
MODELS = ("closed-form", "sequential", "coupled")


def starts_count(text: str) -> int:
    """`--starts K`: an integer 1 .. 100, like the file key `solver.starts`."""
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    hi = int(LIMITS["solver.starts"][1])
    if not 1 <= k <= hi:
        raise argparse.ArgumentTypeError(f"must be >= 1 and <= {hi} (as solver.starts), got {k}")
    return k


def add_common(q: argparse.ArgumentParser, models: bool = True) -> None:
    """The arguments every problem command takes: PROBLEM, --model, --set, --json."""
    q.add_argument("problem", help="problem file (TOML)")
    if models:
        q.add_argument("--model", choices=MODELS, default="sequential")
    q.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a key, e.g. tube.tendons.0.tension=3.924")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")


def emit(result, as_json: bool, summary) -> None:
    """Print a result object: its JSON (exactly `Result.to_json`) or the one-screen summary."""
    print(result.to_json() if as_json else summary(result.data))
