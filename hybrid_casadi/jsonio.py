"""Strict JSON (RFC 8259) and atomic file writes for every output of the package.

JSON has no NaN or infinity: `dumps` writes a non-finite float as ``null`` (a failed
solve's residuals, an empty mean), turns numpy scalars and arrays into plain numbers and
lists, and then calls ``json.dumps(..., allow_nan=False)``, so a bare ``NaN`` token can
never reach a file or stdout. `csv_cell` is the CSV counterpart (non-finite -> empty cell).

`write_atomic` writes a file through a temporary file in the same directory and
``os.replace``: a reader sees the old file or the new one, never half of one. The
temporary file is removed on any exception; SIGINT/SIGTERM are held back while a file
is written (`interrupts.deferred`), and `remove_temporaries` removes any left over.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .interrupts import deferred

_LIVE_TEMPS: set[str] = set()


def sanitize(obj: Any) -> Any:
    """A copy of `obj` made of JSON types only; non-finite floats become None."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, np.bool_):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.ndarray):
        return sanitize(obj.tolist())
    if isinstance(obj, np.generic):
        return sanitize(obj.item())
    if isinstance(obj, dict):
        return {str(k): sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitize(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def dumps(obj: Any, **kwargs: Any) -> str:
    """`json.dumps` of `sanitize(obj)` with ``allow_nan=False``: always strict JSON."""
    return json.dumps(sanitize(obj), allow_nan=False, **kwargs)


def canonical(obj: Any) -> str:
    """The canonical JSON text of `obj` for hashing (sorted keys, no spaces; numpy values as
    plain numbers, anything else not JSON by its ``str``): equal data, equal text."""
    return json.dumps(sanitize(obj), sort_keys=True, separators=(",", ":"), default=str)


def csv_cell(x: Any) -> str:
    """A number for a CSV cell: ``repr`` of a finite float, empty for None/NaN/inf."""
    if x is None:
        return ""
    v = float(x)
    return repr(v) if math.isfinite(v) else ""


def write_atomic(path: str | Path, text: str, mode: int = 0o644) -> None:
    """Write `text` to `path` atomically (temporary file + ``os.replace``), file mode `mode`.

    The temporary file ``.NAME.*.tmp`` lives in the target's directory and is removed on
    any exception; an ``OSError`` (unwritable directory, full disk) propagates.
    """
    path = Path(path)
    with deferred():  # a signal waits until the file is complete or removed
        _write(path, text, mode)


def _write(path: Path, text: str, mode: int) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    _LIVE_TEMPS.add(tmp)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fchmod(fh.fileno(), mode)
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    finally:
        _LIVE_TEMPS.discard(tmp)


def write_json(path: str | Path, obj: Any, indent: int | None = 1) -> None:
    """Strict JSON of `obj` (see `dumps`), newline-terminated, written with `write_atomic`."""
    write_atomic(path, dumps(obj, indent=indent) + "\n")


def remove_temporaries() -> None:
    """Remove the temporary files of writes cut short (a signal between two bytecodes)."""
    for tmp in list(_LIVE_TEMPS):
        try:
            os.unlink(tmp)
        except OSError:
            pass
        _LIVE_TEMPS.discard(tmp)
