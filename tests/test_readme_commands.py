"""Every shell command of the README runs as written (issue 14).

The README's ```bash blocks are extracted; each ``hybrid-casadi ...`` or ``python ...``
command (``&&`` chains split; ``pip`` and ``pytest`` lines skipped: they install and test the
package itself) is run in a temporary copy of ``problems/``, ``data/`` and ``scripts/`` with
this checkout on PYTHONPATH (``hybrid-casadi`` becomes ``python -m hybrid_casadi``). A command
with a placeholder (``X Y Z``, ``VX VY VZ``) is skipped, and so is one the README itself marks
``# long run`` (minutes of IK solves: the dexterity demonstration; its parts are tested in
tests/test_dexterity.py and tests/test_ik.py). The batch, calibration and mechanics-workspace
commands are marked slow; everything else runs in the quick suite.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LONG_RUN = "# long run"
PLACEHOLDERS = {"X", "Y", "Z", "VX", "VY", "VZ", "FILE", "DIR", "PROBLEM", "BATCH", "K", "N", "R",
                "tcp://SCHEDULER:8786"}


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for cmd in block.replace("\\\n", " ").splitlines():
            for part in cmd.split("&&"):
                part = " ".join(part.split())
                if part.startswith(("hybrid-casadi ", "python ")) and " pip " not in f" {part} " \
                        and "pytest" not in part:
                    cmds.append(part)
    return cmds


COMMANDS = readme_commands()


def test_the_readme_has_runnable_commands():
    assert any(c.startswith("hybrid-casadi forward") for c in COMMANDS)
    assert any("--measured data/measured_synthetic.csv" in c for c in COMMANDS)
    assert (ROOT / "data" / "measured_synthetic.csv").is_file()


def _param(cmd: str):
    slow = cmd.startswith(("hybrid-casadi batch", "hybrid-casadi calibrate")) or (
        cmd.startswith("hybrid-casadi workspace") and "--model" in cmd)  # many solves
    return pytest.param(cmd, marks=[pytest.mark.slow] if slow else [], id=cmd[:70])


@pytest.mark.parametrize("cmd", [_param(c) for c in COMMANDS])
def test_readme_command_runs(cmd, tmp_path):
    argv = shlex.split(cmd, comments=True)  # a trailing "# ..." is a comment
    if PLACEHOLDERS & set(argv):
        pytest.skip("placeholder arguments")
    if LONG_RUN in cmd:
        pytest.skip("the README marks it a long run (minutes of IK solves)")
    for sub in ("problems", "data", "scripts"):
        shutil.copytree(ROOT / sub, tmp_path / sub)
    if argv[0] == "hybrid-casadi":
        argv = [sys.executable, "-m", "hybrid_casadi", *argv[1:]]
    elif argv[0] == "python":
        argv = [sys.executable, *argv[1:]]
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    res = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, f"{cmd}\nexit {res.returncode}\n{res.stderr[-2000:]}"
    assert "Traceback" not in res.stderr
    if "--plot" in argv:
        assert (tmp_path / argv[argv.index("--plot") + 1]).stat().st_size > 0
    if "--out" in argv:
        assert (tmp_path / argv[argv.index("--out") + 1] / "manifest.json").is_file()
