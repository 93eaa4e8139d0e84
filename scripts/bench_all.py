"""Every benchmark behind the README's performance table, in one run, one after the other.

The README's table is kept true by rerunning this script and copying its numbers (one run,
one date). Each benchmark runs as a subprocess of its own (``OPENBLAS_NUM_THREADS=1``), its
output written to ``OUT/NAME.log`` as it goes; ``OUT/summary.json`` records the date, the git
revision, the wall time of each benchmark and the load average before and after it (the
ratios in each log are to baselines run in the same process or the same script run, so a
shared machine moves them less than the absolute times).

    python scripts/bench_all.py [--out out/bench_all] [--only NAME ...] [--skip NAME ...]
        [--compare DIR]    # bench_calls.py's "previous code" rows: another checkout's directory

Benchmarks (NAME: the script and its arguments):

* ``closedform``: bench_closedform.py (10^6 configurations against a Python loop);
* ``calls``: bench_calls.py --processes [--compare DIR] (warm forward calls, stability, sweeps,
  warm IK path, the cold CLI process and the 24-case batch);
* ``startup``: bench_startup.py --repeat 3 (cold processes, with ``ik --place-magnet``);
* ``batch``: bench_batch.py --models sequential coupled --workers 1 2 --warm cold;
* ``ik``: bench_ik.py (random cold goals and a warm path, both models);
* ``ik_circle``: bench_ik.py --circle 24 (the circle search, sequential and coupled);
* ``jacobian``: bench_jacobian.py;
* ``control``: control_demo.py (the figure and its data written to OUT, not docs/);
* ``workspace``: bench_workspace.py (the machine's ceiling, serial, Dask 1 and 2 workers);
* ``map``: bench_workspace.py --map --workers 2 --no-ceiling (the whole sequential map with
  insertion and its fill pass, serially, then on 2 Dask workers: the issue's scaling measure;
  about 35 minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def benchmarks(out: Path, compare: str | None) -> dict[str, list[str]]:
    py = sys.executable
    s = str(ROOT / "scripts")
    calls = [py, f"{s}/bench_calls.py", "--processes", "--json", str(out / "calls.json")]
    if compare:
        calls += ["--compare", compare]
    return {
        "closedform": [py, f"{s}/bench_closedform.py"],
        "calls": calls,
        "startup": [py, f"{s}/bench_startup.py", "--repeat", "3"],
        "batch": [py, f"{s}/bench_batch.py", "--models", "sequential", "coupled", "--workers", "1", "2",
                  "--warm", "cold"],
        "ik": [py, f"{s}/bench_ik.py"],
        "ik_circle": [py, f"{s}/bench_ik.py", "--circle", "24"],
        "jacobian": [py, f"{s}/bench_jacobian.py"],
        "control": [py, f"{s}/control_demo.py", "--out", str(out / "control_demo.png"), "--data", str(out)],
        "workspace": [py, f"{s}/bench_workspace.py", "--out", str(out / "bench_workspace.json")],
        "map": [py, f"{s}/bench_workspace.py", "--map", "--workers", "2", "--no-ceiling",
                "--out", str(out / "bench_workspace_map.json")],
    }


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_all")
    ap.add_argument("--only", nargs="+", default=None, help="run only these benchmarks")
    ap.add_argument("--skip", nargs="+", default=[], help="leave these out")
    ap.add_argument("--compare", default=None, help="bench_calls.py --compare DIR")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    table = benchmarks(out, args.compare)
    names = [n for n in (args.only or table) if n not in args.skip]
    unknown = [n for n in names if n not in table]
    if unknown:
        raise SystemExit(f"error: unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(table)}")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    summary = {"date": datetime.now(UTC).isoformat(timespec="seconds"), "git": git_revision(),
               "cpus": os.cpu_count(), "runs": {}, "units": {"seconds": "s"}}
    failed = 0
    for name in names:
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        with open(out / f"{name}.log", "w") as log:
            rc = subprocess.run(table[name], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT).returncode
        seconds = time.perf_counter() - t0
        failed += rc != 0
        summary["runs"][name] = {"command": table[name], "exit": rc, "seconds": round(seconds, 1),
                                 "load_before": round(load0, 2), "load_after": round(os.getloadavg()[0], 2)}
        print(f"{name}: exit {rc}, {seconds:.0f} s (load {load0:.1f} -> {os.getloadavg()[0]:.1f}); "
              f"{out / (name + '.log')}", flush=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
