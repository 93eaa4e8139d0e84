"""Per-task result files with resume, and a manifest of the run.

Layout under the output directory ``DIR``::

    DIR/tasks/KEY.json    one finished task: {"key", "fingerprint", "result"}
    DIR/manifest.json     {"kind", "tasks": {KEY: {"fingerprint", "status"}}, "engine", ...}

Each task file is written atomically (`hybrid_casadi.jsonio.write_json`: temporary file +
``os.replace``) the moment its result arrives, so an interrupted or killed run keeps every
finished task. A task's *fingerprint* is the SHA-256 of the canonical JSON of everything that
determines its result (the problem document, the target, the plane, the model, ...): a rerun
skips a task whose file holds the same fingerprint (and, by default, a finished status) and
recomputes the others.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any

from ..jsonio import canonical, write_json
from ..validation import ProblemError

_KEY = re.compile(r"^[A-Za-z0-9_.+-]+$")


def fingerprint(obj: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of `obj` (sorted keys, numpy made plain).

    Examples
    --------
    >>> from hybrid_casadi.runs import fingerprint
    >>> fingerprint({"b": 1, "a": [1.0, 2]}) == fingerprint({"a": [1.0, 2], "b": 1})
    True
    """
    text = canonical(obj)
    return hashlib.sha256(text.encode()).hexdigest()


class TaskStore:
    """The result files of one run directory (see the module docstring).

    Parameters
    ----------
    out : path
        The run directory (created).
    kind : str
        What the tasks are (``"workspace"``, ...), recorded in the manifest.
    """

    def __init__(self, out, kind: str) -> None:
        self.out = Path(out)
        self.kind = kind
        self.dir = self.out / "tasks"
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ProblemError(f"--out: {self.out}: cannot create directory ({exc.strerror or exc})") from None

    def path(self, key: str) -> Path:
        if not _KEY.match(key):
            raise ValueError(f"task key {key!r}: letters, digits and _.+- only")
        return self.dir / f"{key}.json"

    def load(self, key: str, fp: str, finished=("solved",)) -> Any | None:
        """The stored result of task `key` if its fingerprint is `fp` and its status is
        one of `finished` (None: any status), else None (the task must be run)."""
        try:
            with open(self.path(key), encoding="utf-8") as fh:
                record = json.load(fh)
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or record.get("fingerprint") != fp:
            return None
        result = record.get("result")
        if finished is not None and isinstance(result, dict) and result.get("status") not in finished:
            return None
        return result

    def previous_seconds(self, key: str) -> float | None:
        """s: the ``seconds`` of task `key`'s stored result whatever its fingerprint (a cost
        estimate for ordering a rerun or a changed run longest-first), None when unknown."""
        try:
            with open(self.path(key), encoding="utf-8") as fh:
                result = json.load(fh).get("result")
        except (OSError, ValueError, AttributeError):
            return None
        seconds = result.get("seconds") if isinstance(result, dict) else None
        return float(seconds) if isinstance(seconds, int | float) else None

    def save(self, key: str, fp: str, result: Any) -> None:
        """Write one task's result atomically."""
        write_json(self.path(key), {"key": key, "fingerprint": fp, "result": result})

    def write_manifest(self, tasks: dict, **extra: Any) -> None:
        """``DIR/manifest.json``: the kind, each task's fingerprint and status, and `extra`."""
        write_json(self.out / "manifest.json", {"kind": self.kind, **extra, "tasks": tasks})
