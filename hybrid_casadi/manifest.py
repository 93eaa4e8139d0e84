"""``manifest.json``: what produced the files of an output directory (reproducibility).

Every command that writes into a directory (``batch --out``; ``forward`` / ``workspace
--plot``: the plot's directory) writes a manifest there: the package version and git revision
(when the package runs from a git checkout), the CasADi, IPOPT, numpy, scipy and Python
versions, the command line, the SHA-256 of the problem file(s), the random seed, and the start
and end times (UTC, ISO 8601).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import platform
import re
import subprocess
import sys
from pathlib import Path

MANIFEST = "manifest.json"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def git_revision() -> str | None:
    """The git commit of the package's checkout (``+dirty`` with local changes), or None."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict:
    """Versions of the package and of what computes its results."""
    import casadi
    import numpy
    import scipy

    from . import __version__

    ipopt = _ipopt_version()
    return {"hybrid_casadi": __version__, "git_revision": git_revision(), "casadi": casadi.__version__,
            "ipopt": ipopt, "numpy": numpy.__version__, "scipy": scipy.__version__,
            "python": platform.python_version()}


def _ipopt_version() -> str | None:
    """IPOPT's version, from the banner of a one-variable solve (None if it cannot be read)."""
    import os
    import tempfile

    import casadi as ca

    x = ca.SX.sym("x")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "ipopt.out")
        try:
            s = ca.nlpsol("v", "ipopt", {"x": x, "f": x * x},
                          {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                           "ipopt.output_file": path, "ipopt.file_print_level": 5})
            s(x0=1.0)
            text = Path(path).read_text(errors="replace")
        except Exception:  # noqa: BLE001 - a version is optional
            return None
    match = re.search(r"Ipopt version ([0-9][0-9.]*)", text)
    return match.group(1).rstrip(".") if match else None


def sha256_file(path) -> str | None:
    """SHA-256 of a file's bytes (None if it cannot be read)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


class Manifest:
    """Collects a run's provenance; `write` puts ``manifest.json`` into a directory.

    Parameters
    ----------
    files : sequence of path
        The input files (problem, batch, measured CSV): their SHA-256 are recorded.
    seed : int, optional
        The random seed of the run.
    argv : sequence of str, optional
        The command line (default ``sys.argv``).
    """

    def __init__(self, files=(), seed: int | None = None, argv=None) -> None:
        self.started = _now()
        self.argv = list(sys.argv if argv is None else argv)
        self.files = [str(f) for f in files if f is not None]
        self.seed = seed

    def data(self, finished: bool = True) -> dict:
        """The manifest object (``finished`` null while the run goes on)."""
        if not hasattr(self, "_versions"):
            self._versions = versions()
        return {"command": self.argv, "inputs": {f: {"sha256": sha256_file(f)} for f in self.files},
                "seed": self.seed, "started": self.started, "finished": _now() if finished else None,
                "versions": self._versions}

    def write(self, directory, finished: bool = True) -> Path:
        """Write ``DIR/manifest.json`` (atomic, mode 0644); returns its path."""
        from .jsonio import write_json

        path = Path(directory) / MANIFEST
        write_json(path, self.data(finished))
        return path
