"""The Dask engine (hybrid_casadi.runs) on a real cluster: a ``distributed.LocalCluster`` of 2
worker processes (one thread each) on 127.0.0.1, started and stopped here.

* a small workspace and a small batch give the same results on the cluster as serially;
* a worker killed (SIGKILL) mid-run loses nothing: its tasks are rescheduled;
* a rerun resumes (finished tasks are not recomputed);
* an unreachable scheduler is exit 2 with one line;
* the arcs of met directions against a brute-force count.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import time

import numpy as np
import pytest
from helpers import PROBLEMS, run_cli

import hybrid_casadi as hc
from hybrid_casadi import mech_workspace as mw
from hybrid_casadi.batch import run_batch, solve_case
from hybrid_casadi.runs import DaskEngine, SerialEngine, make_engine
from hybrid_casadi.validation import ProblemError

PAPER = PROBLEMS / "paper.toml"
R_SMALL = [0.01, 0.025, 0.06]  # inside the band, at the paper's 25 mm, near r_d


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster of 2 workers for the module (the kill test runs last)."""
    with DaskEngine("local", 2) as engine:
        assert engine.workers == 2
        yield engine


def _same_points(a: dict, b: dict) -> None:
    """The same met directions (and so arcs) and the same statuses of the met ones. An unmet
    direction's status names how its best attempt ended ("failed": an iteration limit,
    "unreachable": converged away from the goal); the attempts that end at an iteration limit
    are chaotic in the last bits of the arithmetic (BLAS threads differ between the test
    process and a worker), so that name is not compared."""
    assert [(p["r"], p["plane"]) for p in a["points"]] == [(p["r"], p["plane"]) for p in b["points"]]
    for p, q in zip(a["points"], b["points"], strict=True):
        assert [s == "solved" for s in p["statuses"]] == [s == "solved" for s in q["statuses"]]
        assert p["met"] == pytest.approx(q["met"], abs=1e-12)
        assert p["largest_arc"] == q["largest_arc"] and p["met_measure"] == q["met_measure"]
        assert p["closed_form_range"] == q["closed_form_range"]


# ---------------------------------------------------------------------- arcs (pure)
def _brute_arcs(flags):
    """Largest arc by trying every start and length (independent of `arcs`' walk)."""
    k = len(flags)
    best = 0
    for start in range(k):
        for length in range(1, k + 1):
            if all(flags[(start + j) % k] for j in range(length)):
                best = max(best, length)
    return best * 2 * math.pi / k, sum(flags) * 2 * math.pi / k


@pytest.mark.parametrize("k", [4, 5, 8])
def test_arcs_match_brute_force(k):
    for flags in itertools.product([False, True], repeat=k):
        assert mw.arcs(flags) == pytest.approx(_brute_arcs(list(flags)), abs=1e-12)


def test_free_and_planes_validated():
    with pytest.raises(ProblemError, match="--free"):
        mw.parse_free("tension,warp")
    with pytest.raises(ProblemError, match="--free"):
        mw.parse_free(" , ")
    v = [mw.plane_direction("side", a) for a in mw.circle_angles(4)]
    assert np.allclose(v, [[0, 0, 1], [1, 0, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-15)


def test_rank_extensions_goal_on_the_axis_of_a_straight_tube():
    """r = d / 2, side plane, 30 deg: one ball along v puts the tube tip at r = 1e-19 m, below
    the bracket of the curvature root (it raised, and the whole circle task failed). The
    candidate must be the (almost) straight tube: no tension, the tip on the axis."""
    from hybrid_casadi import ik

    p = hc.load_problem(PROBLEMS / "dexterity.toml")
    free = ik.parse_free("tension,rotation,magnet-direction,magnet-position,insertion,extension")
    t = mw.target_point(p, p.chain.ball_diameter / 2, mw.default_depth(p))
    for deg in (30.0, 150.0):
        v = mw.plane_direction("side", math.radians(deg))
        one = next(c for c in ik.rank_extensions(p, t, v, free) if c["extended_balls"] == 1)
        q = t - p.chain.ball_diameter * v
        assert abs(q[0]) < 1e-15 and one["tensions"][0] < 1e-9
        assert np.allclose(one["tube_tip"][:2], q[:2], atol=1e-12)


def test_longest_first_order(tmp_path):
    """Timed circles of an earlier run go longest first, a never-timed one counts as the
    longest; untimed circles outside the closed-form band before those inside."""
    from hybrid_casadi.runs import TaskStore

    p = hc.load_problem(PAPER)
    specs = [(f"t{i}", "fp", (), 0.1, r, "front") for i, r in enumerate([0.01, 0.02, 0.09, 0.03])]
    assert [s[0] for s in mw.longest_first(specs, p)] == ["t2", "t0", "t1", "t3"]  # 0.09 m: beyond r_d
    store = TaskStore(tmp_path, "workspace")
    for key, sec in (("t0", 5.0), ("t1", 50.0), ("t3", 20.0)):
        store.save(key, "old", {"status": "done", "seconds": sec})
    assert [s[0] for s in mw.longest_first(specs, p, store)] == ["t2", "t1", "t3", "t0"]  # t2 ties t1, outside


def test_geometric_circle_against_a_hand_built_reach():
    """On the axis below the straight tube's tip (r = 0, z = L + insertion - 2 d for a
    2-ball chain): +z is reached (straight tube, 2 balls ahead, insertion free); -z too, by
    a straight tube inserted further, but only with the chain folded back 180 deg at the tip:
    not within the fold limit. Without insertion a target 6 balls beyond the straight
    tube's tip is reached along +z (at most 10 balls), with at most 2 balls it is not."""
    p = hc.load_problem(PROBLEMS / "dexterity.toml")
    L, d = p.tube.length, p.chain.ball_diameter
    allfree = ("tension", "rotation", "magnet-direction", "magnet-position", "insertion", "extension")
    reach, folded = mw.geometric_circle(p, [0.0, 0.0, L + 0.01 + 2 * d], "side", 4, allfree)
    assert reach[0] and folded[0] and reach[2] and not folded[2]  # angle 0: v = +z; 180 deg: v = -z
    noins = tuple(n for n in allfree if n != "insertion")
    assert mw.geometric_circle(p, [0.0, 0.0, L + 6 * d], "side", 4, noins)[0][0]
    two = hc.load_problem(PROBLEMS / "dexterity.toml", ["ik.extended_balls_max=2"])
    assert not mw.geometric_circle(two, [0.0, 0.0, L + 6 * d], "side", 4, noins)[0][0]


# ---------------------------------------------------------------------- same results
def test_local_workers_keep_glibcs_own_memory_trimming(cluster):
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536 (memory back to the OS
    early); on the IK's allocation-heavy solves that cost 10-14 % of a circle task's time (two
    pairs of runs at once, 2026-12-21), so the local cluster's workers do without it (and keep
    one BLAS thread each)."""
    env = cluster.client.run(lambda: {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_",
                                                                   "OPENBLAS_NUM_THREADS")})
    assert len(env) == 2
    for worker_env in env.values():
        assert worker_env == {"MALLOC_TRIM_THRESHOLD_": None, "OPENBLAS_NUM_THREADS": "1"}


def test_workspace_on_cluster_matches_serial(cluster, tmp_path):
    """3 r x 8 directions x 2 planes (closed-form circles: exact, so 'identical' is exact)."""
    p = hc.load_problem(PAPER)
    serial = mw.compute(p, "closed-form", R_SMALL, directions=8, engine=SerialEngine())
    dask = mw.compute(p, "closed-form", R_SMALL, directions=8, engine=cluster, out=tmp_path)
    _same_points(serial, dask)
    assert dask["run"]["computed"] == 6 and dask["run"]["workers"] == 2
    # the closed form's own check: at 25 mm (inside the band) its range is the full circle
    assert all(q["closed_form_range"] == pytest.approx(2 * math.pi) for q in dask["points"] if q["r"] < 0.05)
    # a met direction of the closed-form circle is an exact closed-form IK solution
    met = next(q for q in dask["points"] if q["met"])
    target = mw.target_point(p, met["r"], dask["depth"])
    ik = hc.inverse(p, target, mw.plane_direction(met["plane"], met["met"][0]), model="closed-form")
    assert ik.position_error < 1e-9
    written = json.loads((tmp_path / "workspace.json").read_text())
    assert written["points"] == json.loads(json.dumps(dask["points"]))
    rows = (tmp_path / "workspace.csv").read_text().splitlines()
    assert rows[0].startswith("depth,r,plane,directions,met_count") and len(rows) == 7


def _small_batch(tmp_path, values, model_axis="tube.tendons.0.tension", nodes=8):
    body = (f'base = "{PAPER.as_posix()}"\n[axes]\n"{model_axis}" = {values}\n'
            f'"magnet.direction" = [[0, 1, 0], [0, 0, -1]]\n[set]\n"solver.nodes" = {nodes}\n')
    path = tmp_path / "small.toml"
    path.write_text(body, encoding="utf-8")
    return path


def test_batch_on_cluster_matches_serial(cluster, tmp_path):
    batch = _small_batch(tmp_path, [0.0, 6.0])
    serial = run_batch(batch, "sequential", tmp_path / "serial", progress=False)
    dask = run_batch(batch, "sequential", tmp_path / "dask", progress=False,
                     scheduler=cluster.cluster.scheduler_address)
    assert serial["solved"] == dask["solved"] == 4
    for k in range(4):
        a, b = serial["records"][k], dask["records"][k]
        assert np.allclose(a["tip"], b["tip"], atol=1e-9) and np.allclose(a["balls"], b["balls"], atol=1e-9)
    # a rerun on the cluster reuses every case
    again = run_batch(batch, "sequential", tmp_path / "dask", progress=False,
                      scheduler=cluster.cluster.scheduler_address)
    assert again["reused"] == [0, 1, 2, 3]


# ---------------------------------------------------------------------- resume
def test_resume_recomputes_nothing_finished(cluster, tmp_path):
    p = hc.load_problem(PAPER)
    first = mw.compute(p, "closed-form", R_SMALL, directions=8, engine=cluster, out=tmp_path)
    files = sorted((tmp_path / "tasks").glob("*.json"))
    assert len(files) == 6 and first["run"]["computed"] == 6
    stamps = {f: f.stat().st_mtime_ns for f in files}
    time.sleep(0.05)
    second = mw.compute(p, "closed-form", R_SMALL, directions=8, engine=cluster, out=tmp_path)
    assert second["run"]["computed"] == 0 and second["run"]["reused"] == 6
    assert {f: f.stat().st_mtime_ns for f in files} == stamps  # nothing rewritten
    _same_points(first, second)
    # one task lost, one task's inputs changed (another problem): exactly those rerun
    files[0].unlink()
    partial = mw.compute(p, "closed-form", R_SMALL, directions=8, out=tmp_path, stored_only=True)
    assert partial["run"]["computed"] == 0 and not (tmp_path / "tasks" / files[0].name).exists()
    assert [q["task"]["status"] for q in partial["points"]].count("not run") == 1
    third = mw.compute(p, "closed-form", R_SMALL, directions=8, engine=SerialEngine(), out=tmp_path)
    assert third["run"]["computed"] == 1
    moved = hc.load_problem(PAPER, ["chain.extended_balls=5"])
    fourth = mw.compute(moved, "closed-form", R_SMALL, directions=8, out=tmp_path)
    assert fourth["run"]["computed"] == 6
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert len(manifest["tasks"]) == 6 and all(t["status"] == "done" for t in manifest["tasks"].values())


# ---------------------------------------------------------------------- tasks that start from another's result
def _add_prev(x, prev=None):
    return x + (0 if prev is None else prev)


CHAIN = [("a", (1,)), ("b", (2,), "a"), ("c", (3,), "b"), ("d", (4,)), ("e", (5,), "a")]


def test_tasks_after_others_get_their_results_serial_and_on_the_cluster(cluster):
    """``(key, args, after)``: the task runs with the result of ``after`` appended, on both
    engines (b = 2 + a, c = 3 + b, e = 5 + a); a task after one not earlier in the stream is
    refused."""
    want = {"a": 1, "b": 3, "c": 6, "d": 4, "e": 6}
    assert dict(SerialEngine().run(_add_prev, CHAIN)) == want
    assert dict(cluster.run(_add_prev, CHAIN)) == want
    with pytest.raises(ValueError, match="not an earlier task"):
        list(SerialEngine().run(_add_prev, [("b", (2,), "a"), ("a", (1,))]))


def test_workspace_circles_start_from_their_neighbour_in_r(monkeypatch, tmp_path):
    """The continuation in r: out from the r nearest the closed-form band's middle (34 mm for
    the paper's robot, band 3.2-61.5 mm), each circle gets its neighbour's finished result
    (stubbed circles record which), per plane; on a rerun after losing the head's file only
    the head is recomputed and its dependents, stored, are reused; by default
    (``r_continuation=False``) every circle starts on its own."""
    p = hc.load_problem(PAPER)
    got = {}

    def stub(problem, target, plane, directions, model, free, max_cold, cold_directions, neighbour=None):
        got[(round(target[0], 4), plane)] = None if neighbour is None else neighbour["r"]
        entries = [{"status": "solved", "angle": a} for a in mw.circle_angles(directions)]
        return {"status": "done", "directions": entries, "seconds": 0.0, "r": round(target[0], 4)}

    monkeypatch.setattr(mw, "circle_task", stub)
    r = [0.001, 0.012, 0.044, 0.034, 0.055]
    mw.compute(p, "sequential", r, directions=4, out=tmp_path, r_continuation=True)
    for plane in mw.PLANES:
        assert {x: got[(x, plane)] for x in r} == {0.034: None, 0.044: 0.034, 0.055: 0.044,
                                                 0.012: 0.034, 0.001: 0.012}
    (tmp_path / "tasks" / f"{mw._task_key(mw.default_depth(p), 0.034, 'front')}.json").unlink()
    got.clear()
    again = mw.compute(p, "sequential", r, directions=4, out=tmp_path, r_continuation=True)
    assert list(got) == [(0.034, "front")] and again["run"]["computed"] == 1
    got.clear()
    mw.compute(p, "sequential", r, directions=4)
    assert len(got) == 10 and all(v is None for v in got.values())


def test_fill_pass_gets_the_neighbours_in_r_and_resumes(monkeypatch, tmp_path):
    """The fill pass: once the circles are done, a circle with an unmet direction that a
    neighbouring circle in r (same plane) meets gets a fill task with those neighbours,
    nearest first; a circle next to one the round changed gets the next round; the entries
    replace the circle's in workspace.json; a rerun reuses every fill task (and
    ``stored_only`` reports them); ``fill=False`` runs none. Stubbed circles at r = 10, 20,
    35 mm: direction 0 is met only at 10 mm, direction 1 nowhere; round 1 fills 20 mm from
    10 mm, round 2 fills 35 mm from 20 mm."""
    p = hc.load_problem(PAPER)
    calls = []

    def circle(problem, target, plane, directions, model, free, max_cold, cold_directions, neighbour=None):
        r = round(target[0], 4)
        entries = [{"status": "solved" if k > 1 or (k == 0 and r == 0.01) else "unreachable", "angle": a}
                   for k, a in enumerate(mw.circle_angles(directions))]
        return {"status": "done", "directions": entries, "seconds": 0.0}

    def fill(problem, target, plane, res, neighbours, model, free):
        calls.append((float(round(target[0], 4)), plane, [float(round(t[0], 4)) for t, _ in neighbours]))
        met0 = any(r["directions"][0]["status"] == "solved" for _, r in neighbours)
        entries = [dict(e, status="solved") if k == 0 and met0 else e for k, e in enumerate(res["directions"])]
        return {"status": "done", "directions": entries, "seconds": 0.0,
                "fill": {"filled": [0.0] if met0 else [], "spread": [], "tried": 1, "seconds": 0.0}}

    monkeypatch.setattr(mw, "circle_task", circle)
    monkeypatch.setattr(mw, "fill_task", fill)
    r = [0.01, 0.02, 0.035]
    doc = mw.compute(p, "sequential", r, directions=4, out=tmp_path)
    for plane in mw.PLANES:
        assert [c for c in calls if c[1] == plane] == [(0.02, plane, [0.01, 0.035]), (0.035, plane, [0.02])]
    by = {(q["r"], q["plane"]): q for q in doc["points"]}
    assert by[0.02, "front"]["statuses"] == ["solved", "unreachable", "solved", "solved"]
    assert by[0.035, "side"]["statuses"][0] == "solved" and by[0.01, "front"]["fill"] is None
    assert by[0.035, "front"]["fill"]["filled"] == [0.0] and by[0.035, "front"]["fill"]["rounds"] == 1
    assert doc["run"]["fill_tasks"] == 4 and doc["run"]["fill_computed"] == 4
    written = json.loads((tmp_path / "workspace.json").read_text())
    assert written["points"] == json.loads(json.dumps(doc["points"]))
    assert sorted(f.name for f in (tmp_path / "tasks").glob("*fill*")) == sorted(
        f"{mw._task_key(mw.default_depth(p), x, plane)}_fill{n}.json"
        for x, n in ((0.02, ""), (0.035, "2")) for plane in mw.PLANES)
    calls.clear()
    again = mw.compute(p, "sequential", r, directions=4, out=tmp_path)
    assert calls == [] and again["run"]["computed"] == 0 and again["run"]["fill_computed"] == 0
    assert again["points"] == doc["points"]
    stored = mw.compute(p, "sequential", r, directions=4, out=tmp_path, stored_only=True)  # the filled map
    assert calls == [] and [q["statuses"] for q in stored["points"]] == [q["statuses"] for q in doc["points"]]
    plain = mw.compute(p, "sequential", r, directions=4, fill=False)
    assert calls == [] and all(q["fill"] is None for q in plain["points"])
    assert {(q["r"], q["plane"]): q["statuses"][0] for q in plain["points"]}[0.02, "front"] == "unreachable"


# ---------------------------------------------------------------------- unreachable scheduler
def test_unreachable_scheduler_is_one_line_exit_2(tmp_path, monkeypatch):
    monkeypatch.setenv("HYBRID_CASADI_CONNECT_TIMEOUT", "1")
    t0 = time.perf_counter()
    res = run_cli("workspace", PAPER, "--model", "sequential", "--scheduler", "tcp://127.0.0.1:9",
                  "--out", tmp_path, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "tcp://127.0.0.1:9" in lines[0] and "no Dask scheduler reachable" in lines[0]
    assert time.perf_counter() - t0 < 60
    res = run_cli("batch", PROBLEMS / "experiments_24.toml", "--scheduler", "nonsense", "--out", tmp_path)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    with pytest.raises(ProblemError, match="--workers"):
        make_engine(None, 0)


def test_closed_form_workspace_cli_unchanged_and_mech_options_need_model():
    res = run_cli("workspace", PAPER, "--json")
    assert res.returncode == 0
    assert json.loads(res.stdout) == json.loads(hc.workspace(hc.load_problem(PAPER)).to_json())
    res = run_cli("workspace", PAPER, "--model", "closed-form", "--directions", "8")
    assert res.returncode == 2 and "--directions needs --model" in res.stderr


# ---------------------------------------------------------------------- mechanics on the cluster
@pytest.mark.slow
def test_mechanics_workspace_on_cluster_matches_serial_and_builds_once(cluster, tmp_path):
    """Sequential IK circles (6 nodes, K = 4, one r, both planes, one ranked cold start per
    direction): the same statuses and errors on the cluster as serially; each worker
    compiles its NLPs only once."""
    p = hc.load_problem(PAPER, ["solver.nodes=6"])
    kw = {"r_values": [0.025], "directions": 4, "max_cold": 1, "cold_directions": None}  # every direction tried
    serial = mw.compute(p, "sequential", engine=SerialEngine(), **kw)
    dask = mw.compute(p, "sequential", engine=cluster, out=tmp_path, **kw)
    _same_points(serial, dask)
    for name in ("position_error", "direction_error"):
        a = [e[name] for f in sorted((tmp_path / "tasks").glob("*.json"))
             for e in json.loads(f.read_text())["result"]["directions"]]
        assert all(x is not None for x in a)
    # rerun with force on the same workers: their caches hold every structure now
    again = mw.compute(p, "sequential", engine=cluster, out=tmp_path, force=True, **kw)
    assert sum(again["run"]["nlp_builds"].values()) == 0
    _same_points(serial, again)


def test_killed_worker_loses_no_result(cluster, tmp_path):
    """SIGKILL one worker process at the first result with a worker busy: every case still arrives (the
    scheduler reschedules the dead worker's tasks), equal to the serial results."""
    batch = _small_batch(tmp_path, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])  # the batch test's structure
    from hybrid_casadi.batch import load_batch

    b = load_batch(batch)
    tasks = [(f"case{c.index}", ((c.index, c.doc, "sequential",
                                  {"inputs": c.inputs, "set": [], "base": str(b.base_path), "sha": c.sha}),))
             for c in b.cases]
    serial = dict(SerialEngine().run(solve_case, tasks))
    pids = cluster.worker_pids()
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    got, killed = {}, None
    for key, record in cluster.run(solve_case, tasks):
        got[key] = record
        if killed is None and len(got) < len(tasks) - 1:  # kill a worker that is running a task now
            busy = [w for w, keys in cluster.client.processing().items() if keys and w in pids]
            if busy:  # (with warm caches both may be between tasks at a result: try at the next)
                killed = pids[busy[0]]
                os.kill(killed, signal.SIGKILL)
    assert killed is not None, "no worker was busy at any result: the run is too short to test"
    assert sorted(got) == sorted(serial)
    for key, record in got.items():
        assert record["status"] == "solved", record.get("reason")
        assert np.allclose(record["tip"], serial[key]["tip"], atol=1e-9)
    assert killed not in cluster.worker_pids().values()  # it really died (a nanny restarted it)


@pytest.mark.slow
def test_workers_joining_a_running_cluster_get_tasks():
    """A cluster that grows mid-run is used at once: a LocalCluster of 1 worker runs 0.6 s
    sleep tasks; after the first result a second worker joins (`LocalCluster.scale`), and the
    tasks submitted from then on run two at a time (their [start, end] intervals overlap, on
    two processes). With the thread count taken only at the start, they would run one by one."""

    def nap(i):
        import os as _os
        import time as _time

        t0 = _time.time()
        _time.sleep(0.6)
        return {"i": i, "start": t0, "end": _time.time(), "pid": _os.getpid()}

    with DaskEngine("local", 1) as engine:
        engine.RECOUNT_SECONDS = 0.0  # count at every completion (the default throttles RPCs)
        got = []
        for _key, rec in engine.run(nap, [(f"t{i}", (i,)) for i in range(8)]):
            got.append(rec)
            if len(got) == 1:
                engine.cluster.scale(2)
                engine.client.wait_for_workers(2, timeout=60)
    assert sorted(r["i"] for r in got) == list(range(8))
    later = sorted(got[2:], key=lambda r: r["start"])
    overlaps = [a for a, b in zip(later, later[1:], strict=False) if b["start"] < a["end"] - 0.1]
    assert overlaps, "no two tasks ran at once after the second worker joined"
    assert len({r["pid"] for r in later}) == 2
