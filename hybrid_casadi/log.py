"""Logging of the command line: ``-q`` / ``-v`` set the level of the ``hybrid_casadi`` logger.

Results go to stdout (a summary or ``--json``); everything else a run says (progress, hints,
where files went) is a log record on stderr: INFO by default, WARNING and above with ``-q``,
DEBUG with ``-v``. `Progress` writes a progress line every few seconds when stderr is not a
terminal (a batch under nohup or a cluster scheduler; on a terminal tqdm draws a bar).
"""

from __future__ import annotations

import logging
import sys
import time

LOGGER = logging.getLogger("hybrid_casadi")


def setup(verbose: int = 0, quiet: bool = False) -> None:
    """Send the package's log records to stderr at the level of ``-q`` / ``-v`` (CLI only)."""
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 0 else logging.INFO)
    LOGGER.setLevel(level)
    if not any(getattr(h, "_hybrid_casadi", False) for h in LOGGER.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        handler._hybrid_casadi = True  # type: ignore[attr-defined]
        LOGGER.addHandler(handler)
    LOGGER.propagate = False


class Progress:
    """Periodic progress lines (``batch: 7/24 cases done, 1 failed, 12.3 s``) at INFO level.

    Parameters
    ----------
    total : int
        Number of cases.
    done : int
        Cases already finished (reused).
    every : float
        Seconds between lines (the first after ``every`` seconds; the last at `close`).
    enabled : bool
        False: silent (e.g. stderr is a terminal and a bar is drawn instead).
    """

    def __init__(self, total: int, done: int = 0, every: float = 5.0, enabled: bool = True,
                 label: str = "batch") -> None:
        self.total, self.done, self.failed = total, done, 0
        self.every, self.enabled, self.label = every, enabled, label
        self.t0 = self.last = time.monotonic()

    def update(self, failed: bool = False) -> None:
        """One more case finished (``failed``: it did not solve)."""
        self.done += 1
        self.failed += int(failed)
        now = time.monotonic()
        if self.enabled and now - self.last >= self.every:
            self.last = now
            self._line(now)

    def close(self) -> None:
        """The final line."""
        if self.enabled:
            self._line(time.monotonic())

    def _line(self, now: float) -> None:
        LOGGER.info("%s: %d/%d cases done, %d failed, %.1f s", self.label, self.done, self.total,
                    self.failed, now - self.t0)
