"""Reliability of the command line and the batch runner (issue 15): one-line errors instead
of tracebacks, bounded work, strict JSON, prompt and clean interrupts, no orphaned
workers, inputs refused at the door, and an answer at once where one is known.

Real processes (`sys.executable -m hybrid_casadi ...`) for everything the CLI, a signal,
a kill or an orphan decides; the closed-form model wherever the mechanics is not the point.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_casadi import jsonio
from hybrid_casadi.batch import MAX_CASES, load_batch
from hybrid_casadi.problem import load_document, load_problem
from hybrid_casadi.validation import LIMITS, ProblemError, minimum_intervals

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
PAPER = PROBLEMS / "paper.toml"
EXP24 = PROBLEMS / "experiments_24.toml"


def hc(*args, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hybrid_casadi", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT, **kw)


def assert_one_line(res: subprocess.CompletedProcess, code: int, *needles: str) -> str:
    assert res.returncode == code, (res.returncode, res.stderr[-2000:])
    assert "Traceback" not in res.stderr, res.stderr[-2000:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr[-2000:]
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def strict_json(text: str):
    """json.loads that refuses NaN / Infinity tokens (RFC 8259)."""
    def bad(token):
        raise ValueError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=bad)


# ---------------------------------------------------------------------- 2. tracebacks
@pytest.mark.parametrize("nodes", [4, 5])
def test_too_few_nodes_is_one_line_naming_the_real_minimum(nodes):
    # paper: 6 inner balls -> 5 ball centres strictly inside the tube -> 6 segments
    res = hc("forward", PAPER, "--model", "closed-form", "--set", f"solver.nodes={nodes}")
    assert_one_line(res, 2, "solver.nodes", ">= 6")


@pytest.mark.parametrize("overrides", [
    [],
    ["chain.extended_balls=8"],
    ["chain.total_balls=0"],
    ["loads=[{s=0.05, force=[0,0,0.1]}, {s=0.02}, {s=0.05}]"],
    ["loads=[{s=0.1016, force=[0,0,0.1]}, {s=0.0}]", "chain.extended_balls=10"],
    ["loads=[{s=0.1016 }, {s=0.09}]"],  # a load on the last inner ball's centre
])
def test_minimum_nodes_is_what_the_grid_needs(overrides):
    """Reference: tube.make_grid itself (it raises below the minimum) on the breakpoints
    nlp.structure_for uses."""
    from hybrid_casadi.nlp import structure_for
    from hybrid_casadi.tube import make_grid

    doc = load_document(PAPER, [*overrides, "solver.nodes=40"])
    prob = load_problem(PAPER, [*overrides, "solver.nodes=40"])
    L = prob.tube.length
    points = [ld.s for ld in prob.loads]
    if prob.has_chain:
        c = prob.chain
        points += [L - k * c.ball_diameter for k in range(c.inside_balls - 1, -1, -1)]
    need = next(n for n in range(1, 60) if _grid_ok(make_grid, L, n, points))
    assert minimum_intervals(L, points) == need
    if need >= 4:  # the schema's own floor is 4
        with pytest.raises(ProblemError, match="solver.nodes"):
            load_problem(PAPER, [*overrides, f"solver.nodes={need - 1}"])
    ok = load_problem(PAPER, [*overrides, f"solver.nodes={max(need, 4)}"])
    structure_for(ok, "sequential" if ok.has_chain else "tube")  # no exception
    assert doc["solver"]["nodes"] == 40


def _grid_ok(make_grid, L, n, points) -> bool:
    try:
        make_grid(L, n, points)
    except ValueError:
        return False
    return True


@pytest.mark.parametrize("setting, key", [
    ("tube.outer_diameter=1e-300", "tube.outer_diameter"),   # was ZeroDivisionError
    ("tube.tendons.0.tension=1e300", "tube.tendons.0.tension"),  # was OverflowError
    ("tube.youngs_modulus=1e-300", "tube.youngs_modulus"),
    ("magnet.remanence=1e300", "magnet.remanence"),
    ("environment.gravity=[1e300, 0, 0]", "environment.gravity"),
])
def test_absurd_magnitudes_are_refused_in_one_line(setting, key):
    res = hc("forward", PAPER, "--model", "closed-form", "--set", setting)
    assert_one_line(res, 2, key, "validation.LIMITS")


def _edge_settings():
    """Every scalar key of LIMITS that paper.toml has, set to its largest admissible value."""
    doc = load_document(PAPER)
    out = []
    for key, (_lo, hi, _unit) in LIMITS.items():
        parts = key.replace("*", "0").split(".")
        node = doc
        try:
            for part in parts:
                node = node[int(part)] if isinstance(node, list) else node[part]
        except (KeyError, IndexError):
            continue
        if isinstance(node, bool) or not isinstance(node, (int, float)):
            continue
        out.append(f"{key.replace('*', '0')}={type(node)(hi)!r}")
    return out


@pytest.mark.parametrize("setting", _edge_settings())
def test_closed_form_at_every_bound_answers_without_exception(setting):
    """At the edge of LIMITS the closed form either refuses (ProblemError: a relation
    between keys) or answers with finite numbers or a stated failure: never an exception."""
    from hybrid_casadi.closedform import forward_result

    try:
        prob = load_problem(PAPER, [setting])
    except ProblemError:
        return
    result = forward_result(prob)
    text = jsonio.dumps(result)  # strict JSON whatever the numbers
    strict_json(text)


def test_unwritable_out_is_one_line(tmp_path):
    afile = tmp_path / "a_file"
    afile.write_text("x")
    # we run as root: a directory whose parent is a regular file cannot be made at all
    res = hc("batch", EXP24, "--model", "closed-form", "--out", afile / "sub")
    assert_one_line(res, 2, "--out")
    if Path("/proc/self").is_dir():  # exists, but nobody can create a file in it
        res = hc("batch", EXP24, "--model", "closed-form", "--out", "/proc/self")
        assert_one_line(res, 2, "--out")


def test_unwritable_plot_is_one_line(tmp_path):
    afile = tmp_path / "a_file"
    afile.write_text("x")
    res = hc("workspace", PAPER, "--plot", afile / "w.png")
    assert_one_line(res, 2, "cannot write")


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_full_disk_on_stdout_is_one_line_and_nonzero():
    with open("/dev/full", "w") as full:
        res = subprocess.run([sys.executable, "-m", "hybrid_casadi", "forward", PAPER,
                              "--model", "closed-form", "--json"], stdout=full,
                             stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=60)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left" in lines[0], res.stderr


def test_closed_stdout_is_quiet():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written (like `| head -c 0`)
    try:
        res = subprocess.run([sys.executable, "-m", "hybrid_casadi", "forward", PAPER,
                              "--model", "closed-form", "--json"], stdout=w,
                             stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=60)
    finally:
        os.close(w)
    assert res.returncode in (0, 141), res.stderr
    assert res.stderr == "", res.stderr


def test_head_of_the_output_is_quiet():
    res = subprocess.run(f"{sys.executable} -m hybrid_casadi forward {PAPER} --model closed-form "
                         "--json | head -c 10", shell=True, capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert len(res.stdout) == 10 and res.stderr == "", res.stderr


# ---------------------------------------------------------------------- 3. unbounded work
def test_too_many_nodes_refused_at_once():
    t0 = time.perf_counter()
    res = hc("forward", PAPER, "--set", "solver.nodes=10000")
    assert_one_line(res, 2, "solver.nodes", "300")
    assert time.perf_counter() - t0 < 20


def test_too_many_loads_refused_at_once(tmp_path):
    text = PAPER.read_text() + "".join(f"\n[[loads]]\ns = {0.05 + 1e-7 * k}\n"
                                       for k in range(20_000))
    path = tmp_path / "loads.toml"
    path.write_text(text)
    t0 = time.perf_counter()
    res = hc("forward", path)
    assert_one_line(res, 2, "loads", "at most 100")
    assert time.perf_counter() - t0 < 20


def _big_batch(tmp_path, n_axes=10, n_values=10) -> Path:
    # ten distinct axes: tension, 3 magnet position components, 3 gravity, 3 precurvature
    keys = ["tube.tendons.0.tension", "magnet.position.0", "magnet.position.1",
            "environment.gravity.0", "environment.gravity.1", "environment.gravity.2",
            "tube.precurvature.0", "tube.precurvature.1", "tube.precurvature.2",
            "tube.tendons.0.angle"]
    axes = "".join(f'"{k}" = {[float(j) * 1e-3 for j in range(n_values)]}\n' for k in keys[:n_axes])
    path = tmp_path / "big.toml"
    path.write_text(f'base = "{PAPER.as_posix()}"\n[axes]\n{axes}')
    return path


def test_huge_batch_refused_without_allow_large(tmp_path):
    path = _big_batch(tmp_path)  # 10^10 cases
    t0 = time.perf_counter()
    res = hc("batch", path, "--model", "closed-form", "--out", tmp_path / "out")
    assert_one_line(res, 2, "10000000000 cases", "--allow-large")
    assert time.perf_counter() - t0 < 20
    assert not (tmp_path / "out").exists()


def test_huge_batch_enumerates_lazily(tmp_path):
    batch = load_batch(_big_batch(tmp_path), allow_large=True)  # returns at once
    assert len(batch.cases) == 10**10
    last = batch.cases[10**10 - 1]
    assert all(v == 9.0 * 1e-3 for v in last.inputs.values())
    assert batch.name(5) == "case_0000000005"
    # the lazy cases are those of itertools.product, last axis fastest (small batch)
    small = load_batch(_big_batch(tmp_path, n_axes=3, n_values=3))
    ref = list(itertools.product(*small.axes.values()))
    assert [tuple(c.inputs.values()) for c in small.cases] == ref
    assert [c.index for c in small.cases] == list(range(27))
    with pytest.raises(ProblemError, match="allow-large"):
        load_batch(_big_batch(tmp_path, n_axes=5, n_values=7))  # 16807 > MAX_CASES
    assert 7**5 > MAX_CASES


# ---------------------------------------------------------------------- 4. strict JSON
def test_jsonio_dumps_is_strict_and_converts_numpy():
    obj = {"a": float("nan"), "b": [1.0, float("inf"), -float("inf")],
           "c": np.array([[1.5, np.nan], [2.0, 3.0]]), "d": np.float64(np.inf), "e": np.int64(3),
           "f": (np.bool_(True), None, "x"), "g": {1: np.float32(0.5)}}
    out = strict_json(jsonio.dumps(obj))
    assert out == {"a": None, "b": [1.0, None, None], "c": [[1.5, None], [2.0, 3.0]],
                   "d": None, "e": 3, "f": [True, None, "x"], "g": {"1": 0.5}}
    assert jsonio.csv_cell(float("nan")) == "" and jsonio.csv_cell(None) == ""
    assert jsonio.csv_cell(0.1) == "0.1"


def test_cli_emit_writes_strict_json():
    code = ("from hybrid_casadi.commands import emit; from hybrid_casadi import ForwardResult; "
            "emit(ForwardResult({'x': float('nan'), 'y': [float('inf'), 1.0]}), True, None)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert strict_json(res.stdout) == {"x": None, "y": [None, 1.0]}


def test_no_bare_json_dumps_left_in_the_package():
    """Every JSON text (outputs, and the canonical form that hashes a case) comes from jsonio."""
    hits = []
    for path in (ROOT / "hybrid_casadi").rglob("*.py"):
        for line in path.read_text().splitlines():
            if "json.dumps(" in line and path.name != "jsonio.py":
                hits.append((path.name, line.strip()))
    assert hits == [], hits


def test_atomic_writer_mode_and_cleanup(tmp_path, monkeypatch):
    target = tmp_path / "f.json"
    jsonio.write_json(target, {"a": float("nan")})
    assert strict_json(target.read_text()) == {"a": None}
    assert stat.S_IMODE(target.stat().st_mode) == 0o644

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(jsonio.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        jsonio.write_atomic(tmp_path / "g.json", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


def test_measured_absurd_value_refused(tmp_path):
    rows = ["case,tube_tip_proxy_x,tube_tip_proxy_y,tube_tip_proxy_z,tip_x,tip_y,tip_z"]
    rows += [f"{k},0,0,0.1,0,0,0.11" for k in range(24)]
    rows[5] = "4,0,0,1e308,0,0,0.11"
    path = tmp_path / "m.csv"
    path.write_text("\n".join(rows) + "\n")
    res = hc("batch", EXP24, "--model", "closed-form", "--out", tmp_path / "out",
             "--measured", path)
    assert_one_line(res, 2, "line 6", "tube_tip_proxy_z", "10 m")


# ---------------------------------------------------------------------- 5./6. signals
def _start_batch(out: Path, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hybrid_casadi", "batch", EXP24,
                             "--out", out, *map(str, extra)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(predicate, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _children(pid: int) -> list[int]:
    """Live (not zombie) descendants of pid, from /proc."""
    kids, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        for stat_file in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat_file.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == parent and fields[0] != "Z":
                child = int(stat_file.parent.name)
                kids.append(child)
                frontier.append(child)
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _check_outputs(out: Path) -> int:
    cases = sorted(out.glob("case_*.json"))
    for path in cases:
        rec = strict_json(path.read_text())
        assert rec["status"] in ("solved", "failed")
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp")), list(out.iterdir())
    return len(cases)


@pytest.mark.skipif(sys.platform != "linux", reason="signals and /proc: Linux")
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_batch_promptly_and_cleanly(tmp_path, sig, code):
    out = tmp_path / "out"
    proc = _start_batch(out)
    try:
        assert _wait_for(lambda: (out / "case_00.json").exists(), 120), proc.stderr
        time.sleep(0.3)  # inside the next case's solve
        t0 = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=10)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err[-2000:]
    assert elapsed < 5, elapsed
    assert "Traceback" not in err, err[-2000:]
    n = _check_outputs(out)
    assert 1 <= n < 24


@pytest.mark.skipif(sys.platform != "linux", reason="signals and /proc: Linux")
def test_signal_stops_forward_with_130():
    # many random starts on a fine grid: tens of seconds of solves, whatever the machine
    proc = subprocess.Popen([sys.executable, "-m", "hybrid_casadi", "forward", PAPER, "--starts", "100",
                             "--set", "solver.nodes=100", "--json"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(4.0)  # building or solving
    proc.send_signal(signal.SIGINT)
    try:
        outs, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert outs == "" and err.strip() == "interrupted (SIGINT)", err[-2000:]  # not CasADi's echo


def _signal_inside_a_c_call():
    """What CPython does when SIGINT lands while CasADi converts a result (``DM.__array__``):
    the handler's exception comes back as a SystemError whose cause is the interrupt."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(5.0)  # the handler runs here
    except KeyboardInterrupt as exc:
        raise SystemError("<function DM.__array__> returned a result with an exception set") from exc
    raise AssertionError("SIGINT was not delivered")


@pytest.fixture
def own_signal_handlers():
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    from hybrid_casadi import interrupts

    yield interrupts
    for sig, handler in saved.items():
        signal.signal(sig, handler)
    interrupts._RECEIVED.clear()


@pytest.mark.skipif(not hasattr(signal, "pthread_kill"), reason="POSIX threads")
def test_a_signal_taken_by_another_thread_waits_for_the_deferred_write(tmp_path, own_signal_handlers):
    """A process-directed SIGTERM may land on any thread that does not block it (a worker
    pool's thread); CPython then runs the handler in the main thread at its next bytecode,
    although the main thread blocks the signal in `interrupts.deferred`. The handler must
    wait for the section's end all the same: the write completes, no temporary file is left,
    and `Interrupted` comes at the end of the section (CI once found a '.cases.csv.*.tmp' left
    by a batch stopped with SIGTERM)."""
    import threading

    from hybrid_casadi import jsonio

    interrupts = own_signal_handlers
    interrupts.install()
    go, sent = threading.Event(), threading.Event()

    def other_thread():  # started before the section: SIGTERM is not blocked here
        go.wait(5)
        signal.pthread_kill(threading.get_ident(), signal.SIGTERM)
        sent.set()

    helper = threading.Thread(target=other_thread)
    helper.start()
    reached_end = False
    with pytest.raises(interrupts.Interrupted) as stop:
        with interrupts.deferred():
            go.set()
            assert sent.wait(5)
            for _ in range(100000):  # bytecodes: the handler has run by now
                pass
            jsonio._write(tmp_path / "f.json", "{}\n", 0o644)
            reached_end = True
    helper.join()
    assert reached_end and stop.value.signum == signal.SIGTERM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


def test_signal_inside_a_casadi_call_exits_130_in_one_line(monkeypatch, capsys, own_signal_handlers):
    # CI once saw `forward` end with exit 1 and a SystemError traceback after Ctrl-C
    from hybrid_casadi import cli

    monkeypatch.setattr(cli, "run", lambda argv: _signal_inside_a_c_call())
    with pytest.raises(SystemExit) as stop:
        cli.main(["forward", str(PAPER)])
    err = capsys.readouterr().err
    assert stop.value.code == 130, err
    assert err.strip() == "interrupted (SIGINT)", err


@pytest.mark.parametrize("installed", [True, False], ids=["cli-handlers", "python-default"])
def test_signal_inside_a_case_stops_the_batch_not_fails_the_case(monkeypatch, own_signal_handlers, installed):
    # a batch keeps going past a failed case, but a signal is not a failed case
    from hybrid_casadi import batch, statics

    if installed:
        own_signal_handlers.install()
    else:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    monkeypatch.setattr(statics, "forward_result", lambda *a, **k: _signal_inside_a_c_call())
    doc = load_document(PAPER)
    meta = {"inputs": {}, "set": [], "base": str(PAPER), "sha": "0", "warm": False, "uncertainty": None}
    with pytest.raises(KeyboardInterrupt):
        batch.solve_case((0, doc, "sequential", meta))


@pytest.mark.parametrize("installed", [True, False], ids=["cli-handlers", "python-default"])
def test_signal_inside_a_circle_stops_the_workspace_not_fails_the_task(monkeypatch, own_signal_handlers,
                                                                          installed):
    from hybrid_casadi import dexterity_search, mech_workspace

    if installed:
        own_signal_handlers.install()
    else:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    monkeypatch.setattr(dexterity_search, "beyond_reach_circle", lambda *a, **k: _signal_inside_a_c_call())
    with pytest.raises(KeyboardInterrupt):
        mech_workspace.circle_task(load_problem(PAPER), (0.0, 0.0, 0.11), "front", 4, "sequential",
                                   ("tension", "rotation", "magnet-direction"))


def test_signal_inside_a_serial_engine_task_stops_the_run(own_signal_handlers):
    from hybrid_casadi.runs.engines import SerialEngine

    own_signal_handlers.install()
    done = []
    with pytest.raises(KeyboardInterrupt):
        for key, result in SerialEngine().run(lambda k: _signal_inside_a_c_call() if k == "b" else k,
                                              [("a", ("a",)), ("b", ("b",)), ("c", ("c",))]):
            done.append((key, result))
    assert done == [("a", "a")]


def test_casadi_echo_filter_passes_everything_but_the_echo_at_once():
    import io

    from hybrid_casadi.interrupts import CasadiEchoFilter

    out = io.StringIO()
    err = CasadiEchoFilter(out)
    err.write("\r 40%|####      | 4/10")  # a progress bar: no newline, shown at once
    assert out.getvalue() == "\r 40%|####      | 4/10"
    err.write("C")  # could start a CasADi line: held ...
    assert out.getvalue().endswith("4/10")
    err.write("annot write out/x.json\n")  # ... until it cannot
    assert out.getvalue() == "\r 40%|####      | 4/10Cannot write out/x.json\n"
    err.write('CasADi - 2026-12-21 17:00:00 WARNING("KeyboardInterruptException") [ipopt_nlp.cpp:114]\nerror: ')
    err.write("x\n")
    assert out.getvalue().endswith("4/10Cannot write out/x.json\nerror: x\n")
    err.write("CasADi - half a line")
    err.flush()  # held text is written when the stream is flushed
    assert out.getvalue().endswith("error: x\nCasADi - half a line")
    assert err.encoding == out.encoding and not err.isatty()


def test_a_plain_system_error_in_a_case_is_still_a_failed_case(monkeypatch, own_signal_handlers):
    from hybrid_casadi import batch, statics

    own_signal_handlers.install()

    def broken(*a, **k):
        raise SystemError("a real failure")

    monkeypatch.setattr(statics, "forward_result", broken)
    meta = {"inputs": {}, "set": [], "base": str(PAPER), "sha": "0", "warm": False, "uncertainty": None}
    rec = batch.solve_case((0, load_document(PAPER), "sequential", meta))
    assert rec["status"] == "failed" and "a real failure" in rec["reason"]


@pytest.mark.skipif(sys.platform != "linux", reason="signals and /proc: Linux")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_workers_die_with_the_batch(tmp_path, sig):
    out = tmp_path / "out"
    proc = _start_batch(out, "--workers", "2")
    try:
        assert _wait_for(lambda: len(_children(proc.pid)) >= 2, 60)
        kids = _children(proc.pid)
        time.sleep(1.0)
        proc.send_signal(sig)
        proc.communicate(timeout=10)
        assert _wait_for(lambda: not any(_alive(k) for k in kids), 5), \
            [k for k in kids if _alive(k)]
    finally:
        if proc.poll() is None:
            proc.kill()
        for k in _children(proc.pid):
            os.kill(k, signal.SIGKILL)
    if sig == signal.SIGTERM:
        assert proc.returncode == 143
        _check_outputs(out)


# ---------------------------------------------------------------------- 7. inputs
@pytest.mark.parametrize("starts", ["0", "-1", "101", "two"])
def test_starts_flag_refused_like_the_file_key(starts):
    res = hc("forward", PAPER, "--model", "closed-form", "--starts", starts)
    assert_one_line(res, 2, "--starts")


def test_print_level_reaches_ipopt_on_stderr():
    res = hc("forward", PAPER, "--set", "solver.print_level=5", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    assert strict_json(res.stdout)["status"] == "solved"
    assert "Number of Iterations" in res.stderr  # IPOPT's own summary, print_level >= 3
    quiet = hc("forward", PAPER, "--json")
    assert "Number of Iterations" not in quiet.stderr + quiet.stdout


# ---------------------------------------------------------------------- 8. known answers
@pytest.mark.parametrize("goal, words", [
    ((0, 0, 0), "inside the tube's own body"),
    ((0, 0, -0.01), "behind the base"),
    ((0.3, 0, 0.1), "farther than the robot reaches"),
])
def test_ik_outside_reach_exits_3_at_once(goal, words):
    t0 = time.perf_counter()
    res = hc("ik", PAPER, "--goal", *goal, "--direction", 0, 0, 1, "--json")
    assert res.returncode == 3, res.stderr[-2000:]
    assert time.perf_counter() - t0 < 15
    out = strict_json(res.stdout)
    assert out["status"] == "unreachable" and words in out["reason"]


def test_outside_reach_never_refuses_a_pose_the_robot_reaches():
    """Reference: tips of the closed-form model over tensions and base rotations, and the
    straight robot's own tip, must all pass the necessary conditions."""
    from hybrid_casadi.closedform import forward_result
    from hybrid_casadi.ik import outside_reach

    prob = load_problem(PAPER)
    L, nd = prob.tube.length, prob.chain.extended_balls * prob.chain.ball_diameter
    assert outside_reach(prob, (0.0, 0.0, L + nd)) is None
    assert outside_reach(prob, (0.0, 0.0, 1.01 * (L + nd))) is not None
    rng = np.random.default_rng(3)
    for _ in range(40):
        tau, phi = rng.uniform(0, 20), rng.uniform(-math.pi, math.pi)
        r = forward_result(prob, tensions=[tau], base_rotation=phi)
        for point in (r["tip"], r["tube_tip"]):
            assert outside_reach(prob, point) is None, (tau, phi, point)


# ---------------------------------------------------------------------- layout
def test_plots_batch_does_not_import_batch():
    code = ("import sys, hybrid_casadi.plots_batch, hybrid_casadi.formatting; "
            "print('hybrid_casadi.batch' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert res.stdout.strip() == "False", res.stderr
