"""Command line: `hybrid-casadi forward|ik|batch|workspace` (contract in docs/interface.md).

Exit status: 0 done; 1 the solver failed or is inaccurate (the JSON says so); 2 bad input
or an output that cannot be written (one line on stderr, no traceback); 3 the goal is
unreachable; 130 / 143 stopped by SIGINT / SIGTERM (finished batch cases are kept,
temporary files removed); 141 stdout closed early (``| head``), quietly.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import sys

from . import interrupts
from .commands import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, EXIT_UNREACHABLE, MODELS  # noqa: F401
from .jsonio import remove_temporaries
from .validation import ProblemError

EXIT_BROKEN_PIPE = 128 + 13  # as a shell reports a process killed by SIGPIPE


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line with exit status 2."""

    def error(self, message: str):  # noqa: D401
        raise ProblemError(f"{self.prog}: {message}")


COMMANDS = ("forward", "ik", "batch", "workspace", "dexterity", "jacobian", "calibrate")
"""The subcommands, each a module of `hybrid_casadi.commands` with `register` and `run`."""


def _command(name: str):
    return importlib.import_module(f".commands.{name}", __package__)


def _parser() -> argparse.ArgumentParser:
    from . import __version__
    from .commands import EXIT_CODES, HelpFormatter, add_verbosity

    p = _Parser(prog="hybrid-casadi", description=__doc__.splitlines()[0], epilog=EXIT_CODES,
                formatter_class=HelpFormatter)
    p.add_argument("--version", action="version", version=f"hybrid-casadi {__version__}")
    add_verbosity(p)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser,
                           metavar="{" + ",".join(COMMANDS) + "}")
    for name in COMMANDS:
        _command(name).register(sub)
    return p


def run(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the subcommand; returns its exit status (errors raise)."""
    args = _parser().parse_args(argv)
    from .log import setup

    setup(getattr(args, "verbose", 0), getattr(args, "quiet", False))
    return _command(args.command).run(args)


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


def _restore_stderr(stderr) -> None:
    """Put back the stderr that `main` wrapped, after writing out what the wrapper held."""
    try:
        sys.stderr.flush()
    except (OSError, ValueError):  # a closed or broken stderr: nothing more to say
        pass
    sys.stderr = stderr


def _interrupted(exc: KeyboardInterrupt) -> int:
    """Say which signal stopped the run (`main` then removes temporary files); the exit
    status, 128 + the signal number."""
    signum = getattr(exc, "signum", None) or interrupts.received() or int(signal.SIGINT)
    print(f"interrupted ({signal.Signals(signum).name})", file=sys.stderr)
    return 128 + signum


def main(argv: list[str] | None = None) -> int:
    """Run the CLI and exit: one line on stderr for every expected failure, no traceback."""
    _process_setup()
    interrupts.install()
    stderr, sys.stderr = sys.stderr, interrupts.CasadiEchoFilter(sys.stderr)  # one line when stopped
    try:
        code = run(argv)
        interrupts.check()  # a signal CasADi swallowed still stops the run
        sys.stdout.flush()
    except ProblemError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        code = _interrupted(exc)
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
    except Exception as exc:  # a signal inside a C call (CasADi) comes back as a SystemError
        try:
            interrupts.reraise_if_interrupt(exc)
        except KeyboardInterrupt as stop:
            code = _interrupted(stop)
        else:
            raise
    finally:
        remove_temporaries()
        _restore_stderr(stderr)
    sys.exit(code)
