"""`hybrid-casadi batch` (hybrid_casadi.batch): case enumeration, outputs, Table I
arithmetic, input validation, failed cases, resume after a real SIGKILL.

The closed-form model is used wherever the mechanics is not the point; the only
mechanics runs are in the resume test (a 3-case batch, 20 nodes).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import PROBLEMS, ROOT, run_cli

from hybrid_casadi.batch import load_batch, run_batch
from hybrid_casadi.validation import ProblemError

EXP24 = PROBLEMS / "experiments_24.toml"
PAPER = PROBLEMS / "paper.toml"
L_TUBE, D_BALL = 0.1016, 0.003175


def cli(*args, timeout=300) -> subprocess.CompletedProcess:
    return run_cli("batch", *args, timeout=timeout)


def read_csv(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_batch(tmp_path, body: str, name="batch.toml") -> Path:
    p = tmp_path / name
    p.write_text(f'base = "{PAPER.as_posix()}"\n{body}', encoding="utf-8")
    return p


def assert_one_line_error(res: subprocess.CompletedProcess, *needles: str) -> None:
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    for n in needles:
        assert n in lines[0], lines[0]


# ---------------------------------------------------------------------- enumeration
def test_24_cases_in_axis_order_last_axis_fastest():
    batch = load_batch(EXP24)
    loads, lengths = [0.0, 3.924, 13.734], [4, 8]
    dirs = [[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    assert list(batch.axes) == ["tube.tendons.0.tension", "chain.extended_balls",
                                "magnet.direction"]
    assert len(batch.cases) == 24
    for i, load in enumerate(loads):
        for j, n in enumerate(lengths):
            for k, d in enumerate(dirs):
                case = batch.cases[8 * i + 4 * j + k]
                assert case.index == 8 * i + 4 * j + k
                assert case.inputs == {"tube.tendons.0.tension": load,
                                       "chain.extended_balls": n, "magnet.direction": d}
                assert case.doc["tube"]["tendons"][0]["tension"] == load
                assert case.doc["chain"]["extended_balls"] == n
                assert case.doc["magnet"]["direction"] == d
    literal = load_batch(PROBLEMS / "experiments_24_literal.toml")
    assert [c.inputs for c in literal.cases] == [c.inputs for c in batch.cases]
    assert literal.cases[0].doc["tube"]["youngs_modulus"] == pytest.approx(4.10e9)


def test_cli_closed_form_outputs(tmp_path):
    out = tmp_path / "out"
    res = cli(EXP24, "--model", "closed-form", "--out", out)
    assert res.returncode == 0, res.stderr
    rows = read_csv(out / "cases.csv")
    assert list(rows[0]) == ["case", "tube.tendons.0.tension", "chain.extended_balls",
                             "magnet.direction_x", "magnet.direction_y", "magnet.direction_z",
                             "status", "tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z",
                             "tube_tip_x", "tube_tip_y", "tube_tip_z", "tip_x", "tip_y", "tip_z",
                             "tip_direction_x", "tip_direction_y", "tip_direction_z", "stable",
                             "iterations", "seconds", "reason"]
    assert [int(r["case"]) for r in rows] == list(range(24))
    assert [rows[5][f"magnet.direction_{c}"] for c in "xyz"] == ["0", "-1", "0"]
    assert rows[5]["chain.extended_balls"] == "8" and rows[23]["tube.tendons.0.tension"] == "13.734"
    assert all(r["status"] == "solved" for r in rows)
    units = json.loads((out / "cases.units.json").read_text())
    assert units["tip_x"] == "m" and units["seconds"] == "s"
    # per-case JSON: forward object + case inputs; proxy = balls[N - n]
    rec = json.loads((out / "case_07.json").read_text())
    assert rec["case"]["index"] == 7 and rec["case"]["model"] == "closed-form"
    assert rec["case"]["inputs"]["magnet.direction"] == [0, 0, -1]
    assert rec["tube_tip_proxy"] == rec["balls"][10 - 8]
    assert float(rows[7]["tube_tip_proxy_z"]) == rec["tube_tip_proxy"][2]
    assert float(rows[7]["tip_y"]) == rec["tip"][1]
    # straight tube, field +z on the axis: the chain goes straight out of the tip
    rec2 = json.loads((out / "case_02.json").read_text())
    assert rec2["tube_tip_proxy"] == pytest.approx([0, 0, L_TUBE + D_BALL], abs=1e-12)
    assert rec2["tip"] == pytest.approx([0, 0, L_TUBE + 4 * D_BALL], abs=1e-12)
    assert "case" in res.stdout and "tip [mm]" in res.stdout  # the summary table
    assert "114.30" in res.stdout  # case 2's tip in mm


# ---------------------------------------------------------------------- Table I arithmetic
def test_table_one_against_hand_made_measured_file(tmp_path):
    pred = run_batch(EXP24, "closed-form", tmp_path / "pred", progress=False)
    rows = pred["rows"]
    # tube proxy: +2 mm in x on even cases, 4 mm (in 3-4-0 along x, z... here y) on odd
    # tip: 5 mm for the 4-ball cases, 10 mm for the 8-ball cases (3-4-5 triangle in x, y)
    lines = ["case,tube_tip_proxy_x,tube_tip_proxy_y,tube_tip_proxy_z,tip_x,tip_y,tip_z"]
    for r in rows:
        k = int(r["case"])
        px, py, pz = (float(r[f"tube_tip_proxy_{a}"]) for a in "xyz")
        tx, ty, tz = (float(r[f"tip_{a}"]) for a in "xyz")
        if k % 2 == 0:
            px += 0.002
        else:
            py -= 0.004
        s = 1.0 if r["chain.extended_balls"] == "4" else 2.0
        tx, ty = tx + s * 0.003, ty + s * 0.004
        lines.append(",".join(map(repr, [k, px, py, pz, tx, ty, tz])))
    meas = tmp_path / "measured.csv"
    meas.write_text("\n".join(lines) + "\n")
    out = tmp_path / "cmp"
    res = cli(EXP24, "--model", "closed-form", "--out", out, "--measured", meas)
    assert res.returncode == 0, res.stderr
    # hand computation
    tube_mean, tube_max = 3.0, 4.0                      # mm
    tube_pct_mean = 100 * 3.0 / 101.6                   # 2.953 %
    tube_pct_max = 100 * 4.0 / 101.6                    # 3.937 %
    l4, l8 = 101.6 + 4 * 3.175, 101.6 + 8 * 3.175       # 114.3, 127.0 mm
    tot_mean, tot_max = 7.5, 10.0
    tot_pct_mean = (100 * 5 / l4 + 100 * 10 / l8) / 2   # 6.124 %
    tot_pct_max = 100 * 10 / l8                         # 7.874 %
    table = (out / "table.md").read_text()
    assert f"| **Mean Error** | {tube_mean:.1f}mm ({tube_pct_mean:.1f}%) | " \
           f"{tot_mean:.1f}mm ({tot_pct_mean:.1f}%) |" in table
    assert f"| **Max Error**  | {tube_max:.1f}mm ({tube_pct_max:.1f}%) | " \
           f"{tot_max:.1f}mm ({tot_pct_max:.1f}%) |" in table
    assert "3.0mm (3.0%)" in table and "4.0mm (3.9%)" in table
    assert "7.5mm (6.1%)" in table and "10.0mm (7.9%)" in table
    assert "| Tube Model | Total Model |" in table
    err = read_csv(out / "errors.csv")
    assert len(err) == 24
    for e in err:
        k = int(e["case"])
        n = 4 if (k // 4) % 2 == 0 else 8
        tube = 0.002 if k % 2 == 0 else 0.004
        total = 0.005 if n == 4 else 0.010
        assert float(e["tube_error"]) == pytest.approx(tube, abs=1e-12)
        assert float(e["tube_error_pct"]) == pytest.approx(100 * tube / L_TUBE, rel=1e-9)
        assert float(e["total_error"]) == pytest.approx(total, abs=1e-12)
        assert float(e["total_error_pct"]) == pytest.approx(
            100 * total / (L_TUBE + n * D_BALL), rel=1e-9)
    assert json.loads((out / "errors.units.json").read_text())["tube_error_pct"] == "%"
    assert "Mean Error" in res.stdout  # the table is printed too
    assert math.isclose(tube_pct_mean, 2.9527559, rel_tol=1e-6)


# ---------------------------------------------------------------------- bad inputs
MEAS_HEADER = "case,tube_tip_proxy_x,tube_tip_proxy_y,tube_tip_proxy_z,tip_x,tip_y,tip_z"


def _good_rows(n=24):
    return [f"{k},0.01,0.0,0.1,0.01,0.0,0.11" for k in range(n)]


@pytest.mark.parametrize("name, text, needles", [
    ("missing case", [MEAS_HEADER, *_good_rows()[:23]], ["missing case(s) 23"]),
    ("extra case", [MEAS_HEADER, *_good_rows(), "24,0,0,0,0,0,0"], ["line 26", "unknown case"]),
    ("duplicate", [MEAS_HEADER, *_good_rows()[:5], "3,0,0,0,0,0,0", *_good_rows()[5:]],
     ["line 7", "duplicate"]),
    ("non-number", [MEAS_HEADER, *_good_rows()[:3], "3,0.01,abc,0.1,0,0,0", *_good_rows()[4:]],
     ["line 5", "column tube_tip_proxy_y", "'abc'"]),
    ("non-finite", [MEAS_HEADER, "0,nan,0,0,0,0,0", *_good_rows()[1:]],
     ["line 2", "column tube_tip_proxy_x", "not finite"]),
    ("missing column", [MEAS_HEADER.replace(",tip_z", ""),
                        *(r.rsplit(",", 1)[0] for r in _good_rows())], ["line 1", "column tip_z"]),
    ("bad case", [MEAS_HEADER, "zero,0,0,0,0,0,0", *_good_rows()[1:]], ["line 2", "column case"]),
])
def test_bad_measured_file_exits_2_before_solving(tmp_path, name, text, needles):
    meas = tmp_path / "m.csv"
    meas.write_text("\n".join(text) + "\n")
    out = tmp_path / "out"
    res = cli(EXP24, "--model", "closed-form", "--out", out, "--measured", meas)
    assert_one_line_error(res, str(meas), *needles)
    assert not list(out.glob("case_*.json"))  # checked before any case ran


@pytest.mark.parametrize("body, needles", [
    ('bogus = 1\n[axes]\n"tube.tendons.0.tension" = [0.0]\n', ["bogus", "unknown key"]),
    ('[axes]\n"tube.tendons.0.tension" = [0.0]\nbogus = 1\n', ["axes.bogus", "list"]),
    ('[axes]\n"tube.tendons.3.tension" = [0.0]\n', ["axes.tube.tendons.3.tension", "no such key"]),
    ('[axes]\n"chain.extended_ball" = [4]\n', ["axes.chain.extended_ball", "no such key"]),
    ('[axes]\n"chain.extended_balls" = []\n', ["axes.chain.extended_balls", "empty"]),
    ('[axes]\n"chain.extended_balls" = 4\n', ["axes.chain.extended_balls", "list"]),
    ("[axes]\n", ["axes", "non-empty"]),
    ('[axes\n"x" = [1]\n', ["not valid TOML"]),
])
def test_bad_batch_file_raises_problem_error(tmp_path, body, needles):
    path = write_batch(tmp_path, body)
    with pytest.raises(ProblemError) as exc:
        load_batch(path)
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg
    for n in needles:
        assert n in msg, msg


def test_bad_batch_file_cli_exit_2(tmp_path):
    path = write_batch(tmp_path, '[axes]\n"magnet.directions" = [[0, 1, 0]]\n')
    res = cli(path, "--model", "closed-form", "--out", tmp_path / "out")
    assert_one_line_error(res, str(path), "axes.magnet.directions")
    res = cli(tmp_path / "nope.toml", "--model", "closed-form", "--out", tmp_path / "out")
    assert_one_line_error(res, "nope.toml", "cannot read")
    nobase = tmp_path / "nobase.toml"
    nobase.write_text('[axes]\n"chain.extended_balls" = [4]\n')
    assert_one_line_error(cli(nobase, "--out", tmp_path / "o"), "nobase.toml", "base")


# ---------------------------------------------------------------------- failing case
def test_failed_case_recorded_others_finish_exit_1(tmp_path):
    path = write_batch(tmp_path, '[axes]\n"tube.tendons.0.tension" = [3.924, -1.0]\n'
                                 '"magnet.direction" = [[0, 1, 0], [0, 0, 1]]\n')
    out = tmp_path / "out"
    res = cli(path, "--model", "closed-form", "--out", out)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    rows = read_csv(out / "cases.csv")
    assert [r["status"] for r in rows] == ["solved", "solved", "failed", "failed"]
    for r in rows[2:]:
        assert "tension" in r["reason"] and ">= 0" in r["reason"]
        assert r["tip_x"] == ""
    rec = json.loads((out / "case_02.json").read_text())
    assert rec["status"] == "failed" and rec["case"]["inputs"]["tube.tendons.0.tension"] == -1.0
    assert "case 2 failed" in res.stdout
    # a rerun recomputes only the failed cases (the solved ones are reused)
    mtime = (out / "case_00.json").stat().st_mtime_ns
    again = run_batch(path, "closed-form", out, progress=False)
    assert again["reused"] == [0, 1] and again["failed"] == [2, 3]
    assert (out / "case_00.json").stat().st_mtime_ns == mtime


# ---------------------------------------------------------------------- resume / force
def test_resume_skips_same_inputs_and_force_recomputes(tmp_path):
    path = write_batch(tmp_path, '[axes]\n"tube.tendons.0.tension" = [0.0, 13.734]\n')
    out = tmp_path / "out"
    first = run_batch(path, "closed-form", out, progress=False)
    assert first["reused"] == [] and first["solved"] == 2
    stamp = {p.name: p.stat().st_mtime_ns for p in out.glob("case_*.json")}
    second = run_batch(path, "closed-form", out, progress=False)
    assert second["reused"] == [0, 1]
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("case_*.json")} == stamp
    forced = run_batch(path, "closed-form", out, force=True, progress=False)
    assert forced["reused"] == []
    # other inputs (a --set) or another model are not the same case: recomputed
    changed = run_batch(path, "closed-form", out, overrides=["chain.extended_balls=8"],
                        progress=False)
    assert changed["reused"] == []
    meta = json.loads((out / "case_00.json").read_text())["case"]
    assert meta["set"] == ["chain.extended_balls=8"]


def test_two_workers_match_one(tmp_path):
    one = run_batch(EXP24, "closed-form", tmp_path / "w1", progress=False)
    two = run_batch(EXP24, "closed-form", tmp_path / "w2", workers=2, progress=False)
    strip = ("seconds",)
    assert [{k: v for k, v in r.items() if k not in strip} for r in one["rows"]] == \
           [{k: v for k, v in r.items() if k not in strip} for r in two["rows"]]


def test_resume_after_sigkill_mechanics(tmp_path):
    """A real sequential-model batch is SIGKILLed after its first case; the rerun keeps the
    finished cases untouched and its results equal an uninterrupted run's."""
    path = write_batch(tmp_path, '[set]\n"solver.nodes" = 20\n[axes]\n'
                                 '"tube.tendons.0.tension" = [0.0, 3.924, 13.734]\n')
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "hybrid_casadi", "batch", str(path), "--model", "sequential",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    try:
        while not list(out.glob("case_*.json")):
            assert proc.poll() is None, "the batch ended before writing a case"
            assert time.monotonic() < deadline, "no case finished in time"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    finished = sorted(out.glob("case_*.json"))
    if len(finished) == 3:
        pytest.skip("every case finished before the kill landed")
    snapshot = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in finished}
    for p in finished:  # no partial files: every JSON parses and is solved
        assert json.loads(p.read_bytes())["status"] == "solved"
    rows = read_csv(out / "cases.csv")  # the CSV lists the finished ones, the rest pending
    done = {int(p.stem.split("_")[1]) for p in finished}
    listed = {int(r["case"]) for r in rows if r["status"] == "solved"}
    # the case file is written first, then the summary CSV: a kill between the two leaves the
    # CSV one case behind (never ahead: it never claims a case whose file is missing)
    assert listed <= done and len(done - listed) <= 1, (listed, done)
    assert {r["status"] for r in rows if int(r["case"]) not in listed} == {"pending"}
    # rerun: resumes
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    for name, (mtime, data) in snapshot.items():
        p = out / name
        assert p.stat().st_mtime_ns == mtime and p.read_bytes() == data, f"{name} recomputed"
    assert f"{len(done)} reused" in res.stdout
    # an uninterrupted run gives the same numbers
    ref = run_batch(path, "sequential", tmp_path / "ref", progress=False)
    resumed = read_csv(out / "cases.csv")
    assert len(resumed) == 3 and all(r["status"] == "solved" for r in resumed)
    keys = [f"{p}_{a}" for p in ("tip", "tube_tip_proxy") for a in "xyz"]
    for a, b in zip(resumed, ref["rows"], strict=True):
        assert [a[k] for k in keys] == [b[k] for k in keys]


# ---------------------------------------------------------------------- warm continuation
def _by_inputs(out: Path) -> dict:
    """Per-case JSON (timings and the case number dropped) and CSV rows, keyed by the inputs."""
    def strip(obj):
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items()
                    if not k.endswith("seconds") and k not in ("index", "document_sha256")}
        return [strip(v) for v in obj] if isinstance(obj, list) else obj

    recs = {json.dumps(r["case"]["inputs"], sort_keys=True): strip(r)
            for r in (json.loads(p.read_text()) for p in out.glob("case_*.json"))}
    rows = {}
    for row in read_csv(out / "cases.csv"):
        row.pop("case"), row.pop("seconds")
        rows[tuple(sorted((k, v) for k, v in row.items() if k.startswith(("tube.", "magnet.")))) ] = row
    return {"json": recs, "csv": rows}


def test_warm_batch_results_do_not_depend_on_the_case_order(tmp_path):
    """The same warm (continuation) batch with its axis values shuffled: every case's JSON and
    CSV row equal bit for bit (up to timings and case numbers); the CSV keeps the file order."""
    body = ('[set]\n"solver.nodes" = 12\n[axes]\n"tube.tendons.0.tension" = {t}\n'
            '"magnet.direction" = {d}\n')
    a = write_batch(tmp_path, body.format(t="[0.0, 1.0, 2.0]", d="[[0, 1, 0], [0, 0, 1]]"), "a.toml")
    b = write_batch(tmp_path, body.format(t="[2.0, 0.0, 1.0]", d="[[0, 0, 1], [0, 1, 0]]"), "b.toml")
    ra = run_batch(a, "coupled", tmp_path / "a", progress=False, warm=True)
    rb = run_batch(b, "coupled", tmp_path / "b", progress=False, warm=True)
    assert ra["solved"] == rb["solved"] == 6
    assert [r["tube.tendons.0.tension"] for r in read_csv(tmp_path / "b" / "cases.csv")] == \
        ["2.0", "2.0", "0.0", "0.0", "1.0", "1.0"]  # rows in the file's order
    assert _by_inputs(tmp_path / "a") == _by_inputs(tmp_path / "b")
    # whole segments per worker: two workers give the same files
    run_batch(b, "coupled", tmp_path / "w2", progress=False, warm=True, workers=2)
    assert _by_inputs(tmp_path / "w2") == _by_inputs(tmp_path / "b")


def test_warm_segments_split_over_workers_by_structure():
    """Whole segments, in order; one structure per worker while there are as many structures
    as workers; a single structure split at a segment boundary near half its cases."""
    from hybrid_casadi.batch import _partition_segments

    segs = [[0, 8, 16], [1, 9, 17], [4, 12, 20], [5, 13, 21]]
    keys = ["four", "four", "eight", "eight"]
    plan = _partition_segments(segs, keys, 2)
    assert sorted(plan) == [[0, 8, 16, 1, 9, 17], [4, 12, 20, 5, 13, 21]]
    one = _partition_segments(segs[:2] + [[2, 10], [3]], ["k"] * 4, 2)
    assert sorted(one) == [[0, 8, 16, 1, 9, 17], [2, 10, 3]]
    assert _partition_segments(segs, keys, 1) == [[0, 8, 16, 1, 9, 17, 4, 12, 20, 5, 13, 21]]


def test_warm_segments_keep_compiled_nlps_apart(tmp_path):
    """A numeric axis that changes the compiled NLP (the solver tolerance) is not a warm step:
    each NLP's cases start from their own neighbours only."""
    from hybrid_casadi.batch import _warm_segments

    path = write_batch(tmp_path, '[set]\n"solver.tolerance" = 1e-10\n[axes]\n"solver.tolerance" = [1e-10, 1e-9]\n'
                                 '"tube.tendons.0.tension" = [0.0, 1.0]\n')
    batch = load_batch(path)
    segs, keys = _warm_segments(batch, list(range(4)), "coupled", str(batch.base_path))
    assert sorted(map(sorted, segs)) == [[0, 1], [2, 3]] and keys[0] != keys[1]
