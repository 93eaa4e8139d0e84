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


EXIT_CODES = """exit status:
  0    done
  1    the solver failed or is inaccurate (the JSON says why)
  2    bad input or an output that cannot be written (one line on stderr)
  3    the goal is unreachable (ik; the JSON gives the closest pose)
  130  interrupted (Ctrl-C), 143 terminated; 141 stdout closed early (| head)

SI units everywhere: m, N, N m, Pa, kg, T, rad, s."""

PLOT_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")
"""File extensions `--plot` accepts (matplotlib's writers)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Each option's default shown after its help (when it has a meaningful one: not for
    flags, required or empty options); the epilog's examples kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("%(default)" in text or default is None or default is False or default == []
                or default is argparse.SUPPRESS
                or action.required or not action.option_strings
                or isinstance(action, (argparse._StoreTrueAction, argparse._CountAction))):
            return text
        return text + " (default: %(default)s)"


def add_parser(sub, name: str, help: str, examples: list[str]) -> argparse.ArgumentParser:
    """A subcommand parser with defaults shown, two examples and the exit codes in its epilog,
    and ``-q`` / ``-v``."""
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples) + "\n\n" + EXIT_CODES
    q = sub.add_parser(name, help=help, description=help[:1].upper() + help[1:] + ".",
                       epilog=epilog, formatter_class=HelpFormatter)
    add_verbosity(q, argparse.SUPPRESS)
    return q


def add_verbosity(q: argparse.ArgumentParser, default=None) -> None:
    """``-q`` / ``-v`` (on the main parser and, suppressed defaults, on each subcommand)."""
    q.add_argument("-q", "--quiet", action="store_true",
                   default=False if default is None else default,
                   help="only warnings and errors on stderr (no progress lines)")
    q.add_argument("-v", "--verbose", action="count", default=0 if default is None else default,
                   help="more detail on stderr (debug log)")


def add_common(q: argparse.ArgumentParser, models: bool | tuple[str, ...] = True) -> None:
    """The arguments every problem command takes: PROBLEM, --model, --set, --json.

    ``models``: True for every model, a tuple for a subset (e.g. the mechanics models), False
    for none."""
    q.add_argument("problem", metavar="PROBLEM", help="problem file (TOML, SI units)")
    if models:
        choices = MODELS if models is True else tuple(models)
        described = {"closed-form": "closed-form: paper section III",
                     "sequential": "sequential: the paper's mechanics (the chain does not load the tube)",
                     "coupled": "coupled: the full model"}
        q.add_argument("--model", choices=choices, default="sequential",
                       help="; ".join(described[m] for m in choices))
    q.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                   help="override a key (SI units), e.g. tube.tendons.0.tension=3.924 (N); repeatable")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")


def add_plot(q: argparse.ArgumentParser, what: str) -> None:
    """``--plot FILE``, its extension one of `PLOT_FORMATS`."""
    q.add_argument("--plot", default=None, metavar="FILE",
                   help=f"write {what} to FILE ({', '.join(PLOT_FORMATS[:4])}, ...), "
                        "checked before the solve, drawn after the result is printed")


def check_plot_path(path: str | None) -> None:
    """Reject a `--plot` path before any solve: unknown extension or a missing / unwritable
    directory (`ProblemError`, one line, exit 2)."""
    if not path:
        return
    import os
    from pathlib import Path

    from ..validation import ProblemError

    p = Path(path)
    ext = p.suffix.lower().lstrip(".")
    if ext not in PLOT_FORMATS:
        raise ProblemError(f"--plot {path}: the file name must end in one of "
                           f"{', '.join('.' + e for e in PLOT_FORMATS)}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ProblemError(f"--plot {path}: cannot write there: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ProblemError(f"--plot {path}: cannot write there: directory {parent} is not writable")
    if p.is_dir():
        raise ProblemError(f"--plot {path}: is a directory")


def emit(result, as_json: bool, summary) -> None:
    """Print a result object: its JSON (exactly `Result.to_json`) or the one-screen summary,
    and flush, so the result is out before any plotting starts."""
    import sys

    print(result.to_json() if as_json else summary(result.data))
    sys.stdout.flush()
