"""Command line: `hybrid-casadi forward|ik|batch|workspace` (contract in docs/interface.md).

Exit status: 0 done; 1 the solver failed or is inaccurate (the JSON says so); 2 bad input
or an output that cannot be written (one line on stderr, no traceback); 3 the goal is
unreachable; 130 / 143 stopped by SIGINT / SIGTERM (finished batch cases are kept,
temporary files removed); 141 stdout closed early (``| head``), quietly.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import sys

from . import interrupts
from .jsonio import remove_temporaries
from .validation import LIMITS, ProblemError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_UNREACHABLE = 0, 1, 2, 3
EXIT_BROKEN_PIPE = 128 + 13  # as a shell reports a process killed by SIGPIPE
MODELS = ("closed-form", "sequential", "coupled")


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line with exit status 2."""

    def error(self, message: str):  # noqa: D401
        raise ProblemError(f"{self.prog}: {message}")


def _starts(text: str) -> int:
    """`--starts K`: an integer 1 .. 100, like the file key `solver.starts`."""
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    hi = int(LIMITS["solver.starts"][1])
    if not 1 <= k <= hi:
        raise argparse.ArgumentTypeError(f"must be >= 1 and <= {hi} (as solver.starts), got {k}")
    return k


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hybrid-casadi", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def common(q, models=True):
        q.add_argument("problem", help="problem file (TOML)")
        if models:
            q.add_argument("--model", choices=MODELS, default="sequential")
        q.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE",
                       help="override a key, e.g. tube.tendons.0.tension=3.924")
        q.add_argument("--json", action="store_true", help="print the result as one JSON object")

    f = sub.add_parser("forward", help="forward statics / kinematics")
    common(f)
    f.add_argument("--starts", type=_starts, default=None, help="keep the lowest-energy minimum of K starts")
    f.add_argument("--plot", default=None, metavar="FILE", help="front, side and 3-D views")

    k = sub.add_parser("ik", help="inverse kinematics")
    common(k)
    k.add_argument("--goal", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"))
    k.add_argument("--direction", type=float, nargs=3, required=True, metavar=("VX", "VY", "VZ"))
    k.add_argument("--place-magnet", action="store_true", help="also choose the magnet position")

    b = sub.add_parser("batch", help="run every case of a batch file")
    b.add_argument("problem", metavar="BATCH", help="batch file (TOML)")
    b.add_argument("--model", choices=MODELS, default="sequential")
    b.add_argument("--out", default="out", metavar="DIR")
    b.add_argument("--measured", default=None, metavar="CSV")
    b.add_argument("--workers", type=int, default=1)
    b.add_argument("--force", action="store_true", help="recompute finished cases")
    b.add_argument("--plots", action="store_true", help="write each case's front/side view")
    b.add_argument("--set", dest="overrides", action="append", default=[], metavar="PATH=VALUE")
    b.add_argument("--allow-large", action="store_true",
                   help="run a batch of more cases than batch.MAX_CASES")

    w = sub.add_parser("workspace", help="dexterous workspace angle ranges (paper section IV)")
    common(w, models=False)
    w.add_argument("--plot", default=None, metavar="FILE")
    return p


def _emit(result, as_json: bool, summary) -> None:
    """Print a result object: its JSON (exactly `Result.to_json`) or the one-screen summary."""
    print(result.to_json() if as_json else summary(result.data))


def run(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from . import api

    if args.command == "batch":
        from .batch import run_batch_cli

        return run_batch_cli(args)

    problem = api.load_problem(args.problem, args.overrides)
    if args.command == "workspace":
        from .report import summarize_workspace

        result = api.workspace(problem)
        if args.plot:
            from .plots import plot_workspace

            plot_workspace(problem, args.plot)
        _emit(result, args.json, summarize_workspace)
        return EXIT_OK

    if args.command == "forward":
        from .report import summarize_forward

        result = api.forward(problem, model=args.model, starts=args.starts)
        if args.plot:
            from .plots import plot_robot

            plot_robot(result.data, problem, args.plot)
        _emit(result, args.json, summarize_forward)
        return EXIT_OK if result.solved else EXIT_FAILED

    if args.command == "ik":
        from .report import summarize_ik

        result = api.inverse(problem, args.goal, args.direction, model=args.model,
                             place_magnet=args.place_magnet)
        _emit(result, args.json, summarize_ik)
        return {"solved": EXIT_OK, "unreachable": EXIT_UNREACHABLE}.get(result.status, EXIT_FAILED)
    raise AssertionError(args.command)


def _process_setup() -> None:
    """Process-wide settings, made where a process starts (never on import).

    The linear systems here are small (hundreds to thousands of unknowns): BLAS/OpenMP
    threads only add overhead, and on a loaded machine they are ruinous (a 500 x 500 eigh:
    16 ms single-threaded, seconds multi-threaded). Parallelism is by process (batch
    workers inherit the environment variables).
    """
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's last flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Run the CLI and exit: one line on stderr for every expected failure, no traceback."""
    _process_setup()
    interrupts.install()
    try:
        code = run(argv)
        interrupts.check()  # a signal CasADi swallowed still stops the run
        sys.stdout.flush()
    except ProblemError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        remove_temporaries()
        signum = getattr(exc, "signum", None) or interrupts.received() or 2
        print(f"interrupted ({signal.Signals(signum).name})", file=sys.stderr)
        code = 128 + signum
    except BrokenPipeError:  # the reader went away (| head): stop quietly
        _silence_stdout()
        code = EXIT_BROKEN_PIPE
    except OSError as exc:  # a full disk, an unwritable --out or --plot, a closed stdout
        if exc.errno == errno.EPIPE:
            _silence_stdout()
            code = EXIT_BROKEN_PIPE
        else:
            where = f" {exc.filename}" if exc.filename else " (stdout)"
            print(f"error: cannot write{where}: {exc.strerror or exc}", file=sys.stderr)
            _silence_stdout()
            code = EXIT_BAD_INPUT
    finally:
        remove_temporaries()
    sys.exit(code)
