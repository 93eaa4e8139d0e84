"""SIGINT / SIGTERM: stop a run promptly and cleanly, whatever IPOPT does with the signal.

CasADi runs IPOPT with its own interrupt handling: a ``KeyboardInterrupt`` raised while
a solve is in C++ is swallowed (the solve simply returns, or IPOPT keeps iterating), so
Ctrl-C alone cannot be relied on. `install` therefore sets Python handlers that record
the signal (and raise `Interrupted` once, for the Python code between solves), and
`check` re-raises it after every NLP solve and between batch cases: a run stops within
one solve. The CLI turns `Interrupted` into exit status 128 + signal number (130 for
SIGINT, 143 for SIGTERM) after removing temporary files, and its stderr goes through
`CasadiEchoFilter`, which drops CasADi's echo of the signal, so that an interrupted run
says so in one line.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

_RECEIVED: list[int] = []
SIGNALS = (signal.SIGINT, signal.SIGTERM)
_DEFERRING = [0]  # depth of `deferred` sections in the main thread
_HELD = [False]  # a first signal arrived inside one: `Interrupted` is raised at its end


class Interrupted(KeyboardInterrupt):
    """A run stopped by a signal; `signum` is the signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        """128 + the signal number, as a shell reports a process killed by it."""
        return 128 + self.signum


def _handler(signum: int, frame) -> None:  # noqa: ARG001 - signal handler signature
    first = not _RECEIVED
    _RECEIVED.append(signum)
    if first and _DEFERRING[0]:  # inside a `deferred` section: at its end
        _HELD[0] = True
    elif first:
        raise Interrupted(signum)


def install() -> None:
    """Handle SIGINT and SIGTERM with `_handler` (main thread only)."""
    _RECEIVED.clear()
    _HELD[0] = False
    for sig in SIGNALS:
        signal.signal(sig, _handler)


def received() -> int | None:
    """The first signal received since `install`, or None."""
    return _RECEIVED[0] if _RECEIVED else None


def reraise_if_interrupt(exc: BaseException) -> None:
    """Re-raise a signal that ``exc`` stands for; return if ``exc`` is a failure of its own.

    A ``KeyboardInterrupt`` raised by a signal handler while CPython is inside a C call
    (a CasADi function's result converted by ``DM.__array__``) comes back as a
    ``SystemError`` ("returned a result with an exception set") with the interrupt as its
    cause. Code that catches ``Exception`` to keep a batch or a workspace going calls this
    first, so the signal stops the run instead of being written down as a failed case:
    `Interrupted` if a signal arrived since `install`, else the ``KeyboardInterrupt``
    found in the chain of causes (Ctrl-C in a Python session without `install`).

    Examples
    --------
    >>> def casadi_call_hit_by_ctrl_c():
    ...     try:
    ...         raise KeyboardInterrupt
    ...     except KeyboardInterrupt as inner:
    ...         raise SystemError("returned a result with an exception set") from inner
    >>> try:
    ...     try:
    ...         casadi_call_hit_by_ctrl_c()
    ...     except Exception as exc:  # a batch's "a case must never stop the batch"
    ...         reraise_if_interrupt(exc)
    ...         print("failed case")
    ... except KeyboardInterrupt:
    ...     print("stopped")
    stopped
    """
    if _RECEIVED:
        raise Interrupted(_RECEIVED[0]) from exc
    seen: BaseException | None = exc
    for _ in range(32):  # a chain of causes, cut short if it loops
        if seen is None:
            return
        if isinstance(seen, KeyboardInterrupt):
            raise seen
        seen = seen.__cause__ or seen.__context__


def check() -> None:
    """Raise `Interrupted` if a signal arrived (even one CasADi swallowed)."""
    if _RECEIVED:
        raise Interrupted(_RECEIVED[0])


class CasadiEchoFilter:
    r"""A text stream that passes everything to ``stream`` but CasADi's echo of a signal.

    CasADi reports a ``KeyboardInterrupt`` that reached it inside IPOPT as a warning line,
    ``CasADi - <date> <time> WARNING("KeyboardInterruptException") [<source>:<line>]``,
    written to Python's ``sys.stderr`` in many small pieces; the run's own
    "interrupted (SIGINT)" follows. Text that cannot start such a line is passed on at once
    (error lines, progress bars' carriage returns); a CasADi line is held until its newline
    and dropped if it is that echo. Other attributes are the stream's.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> err = CasadiEchoFilter(out)
    >>> for piece in ['CasADi - ', '2026', '-12-21 16:59:54', ' WARNING("', 'KeyboardInterruptException',
    ...               '") [', '.../casadi/interfaces/ipopt/ipopt_nlp.cpp:132', ']\n']:
    ...     _ = err.write(piece)
    >>> _ = err.write("interrupted (SIGINT)\n")
    >>> _ = err.write("CasADi - 2026-12-21 WARNING('other')\n")
    >>> print(out.getvalue(), end="")
    interrupted (SIGINT)
    CasADi - 2026-12-21 WARNING('other')
    """

    PREFIX = "CasADi - "
    ECHO = 'WARNING("KeyboardInterruptException")'

    def __init__(self, stream) -> None:
        self._stream = stream
        self._held = ""

    def write(self, text: str) -> int:
        *lines, rest = (self._held + text).split("\n")
        for line in lines:  # complete lines: all but the echo
            if not (line.startswith(self.PREFIX) and self.ECHO in line):
                self._stream.write(line + "\n")
        could_be_casadi = rest.startswith(self.PREFIX) or self.PREFIX.startswith(rest)
        self._held = rest if could_be_casadi else ""
        if not could_be_casadi:  # a progress bar, the start of an error line: at once
            self._stream.write(rest)
        return len(text)

    def flush(self) -> None:
        if self._held:
            self._stream.write(self._held)
            self._held = ""
        self._stream.flush()

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM for a short critical section (a file write) until it ends.

    The signals are blocked in this thread, so one sent to it is delivered, and its handler
    runs, when the section ends. A process-directed signal may instead land on another
    thread that does not block it (a worker pool's); CPython then runs the handler in the
    main thread at its next bytecode, inside the section: in the main thread `_handler`
    records it there and `Interrupted` is raised when the (outermost) section ends.
    """
    main = threading.current_thread() is threading.main_thread()
    masks = hasattr(signal, "pthread_sigmask")
    old = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS) if masks else None
    _DEFERRING[0] += main
    try:
        yield
    finally:
        _DEFERRING[0] -= main
        if masks:  # a signal blocked meanwhile is delivered now (and its handler raises)
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    if main and not _DEFERRING[0] and _HELD[0]:
        _HELD[0] = False
        raise Interrupted(_RECEIVED[0])
