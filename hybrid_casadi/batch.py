"""`hybrid-casadi batch`: every combination of a batch file's axes, one forward solve each.

Batch file (TOML, contract in docs/interface.md)::

    base = "paper.toml"              # problem file, relative to the batch file
    [axes]                           # every combination is one case, in axis order
    "tube.tendons.0.tension" = [0.0, 3.924, 13.734]
    "chain.extended_balls" = [4, 8]
    "magnet.direction" = [[0,1,0], [0,-1,0], [0,0,1], [0,0,-1]]
    [set]                            # optional: dotted keys applied to every case
    "solver.nodes" = 20

Top-level keys allowed: `base`, `axes`, `set`, `name`, `description`. Each axis path must
exist in the base document (after `[set]` and `--set`); each axis is a non-empty list.
Case `k` is the k-th element (0-based) of the Cartesian product of the axes in file
order, the LAST axis varying fastest. A case's document is the base document with, in
order, the file's `[set]`, the command line's `--set`, and the case's axis values applied.

Outputs in `--out DIR` (SI units: m, s; percentages in %):

- `case_KK.json` (`KK` zero-padded to at least 2 digits, e.g. `case_07.json`): the
  `forward` object of docs/interface.md plus `case` (index, axis inputs, model, overrides, base
  file, SHA-256 of the case document, wall seconds), `tube_tip_proxy` (the proximal
  extended ball's centre, balls[N - n]; null without extended balls) and `lengths`
  (`tube` = l_t, `total` = l_t + n d). A case whose parameters are invalid or whose solve
  raised is a JSON with `status: "failed"` and a `reason`.
- `cases.csv`: one row per case (`pending` for a case not finished yet), columns `case`,
  one per axis (named by the axis path; a vector axis one column per component,
  `PATH_x/_y/_z`), `status`, `tube_tip_proxy_x/y/z`, `tube_tip_x/y/z`, `tip_x/y/z` (m),
  `tip_direction_x/y/z` (unit), `stable` (`true`/`false`, empty when not judged),
  `iterations`, `seconds` (wall time of the case, including the NLP build for the first case
  of a structure), `reason`. Units in `cases.units.json`.
- `manifest.json`: versions, git revision, command line, SHA-256 of the batch, base and
  measured files, start and end time (`hybrid_casadi.manifest`).
- with `--measured CSV`: `errors.csv` (`tube_error`, `total_error` in m,
  `tube_error_pct`, `total_error_pct` in %; units in `errors.units.json`) and `table.md`
  (the paper's Table I).
- with `--plots`: `case_KK.png` (front and side view) and `summary.png` (all cases).

A batch of more than `MAX_CASES` cases is refused unless `allow_large` (`--allow-large`);
cases are enumerated lazily (case k is decoded from k, never a list of all of them).
JSON outputs are strict (non-finite numbers as ``null``), CSV cells of non-finite numbers
are empty. SIGINT/SIGTERM stop the batch after the running case(s): finished cases stay,
worker processes are killed, temporary files removed; workers also die with the parent
(even a SIGKILLed one).

Every case JSON and the CSV are written atomically (temporary file + `os.replace`) as
soon as the case finishes, so a killed batch keeps each finished case; a rerun skips
cases whose JSON says `solved` with the same case document and model (`--force` redoes
them). Failed cases are recomputed on a rerun.
"""

from __future__ import annotations

import copy
import csv
import ctypes
import hashlib
import io
import json
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from . import interrupts
from .formatting import format_value, num
from .jsonio import canonical, write_atomic, write_json
from .problem import apply_override, build_problem, parse_override, read_toml
from .validation import ProblemError

MAX_CASES = 10_000
"""Most cases a batch may have without `allow_large` (at about 1 s per case: 3 hours)."""
PROGRESS_EVERY = 5.0
"""Seconds between progress lines on stderr when it is not a terminal (`hybrid_casadi.log`)."""
MEASURED_LIMIT = 10.0
"""Largest admissible magnitude of a measured coordinate (m)."""

BATCH_KEYS = ("base", "axes", "set", "name", "description")
MEASURED_COLUMNS = ("case", "tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z",
                    "tip_x", "tip_y", "tip_z")
RESULT_COLUMNS = ("status", "tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z",
                  "tube_tip_x", "tube_tip_y", "tube_tip_z", "tip_x", "tip_y", "tip_z",
                  "tip_direction_x", "tip_direction_y", "tip_direction_z", "stable",
                  "iterations", "seconds", "reason")
ERROR_COLUMNS = ("case", "status", "tube_error", "tube_error_pct", "total_error",
                 "total_error_pct", "tube_length", "total_length")
CASES_UNITS = {"tube_tip_proxy_x": "m", "tube_tip_proxy_y": "m", "tube_tip_proxy_z": "m",
               "tube_tip_x": "m", "tube_tip_y": "m", "tube_tip_z": "m",
               "tip_x": "m", "tip_y": "m", "tip_z": "m", "tip_direction_x": "1", "tip_direction_y": "1",
               "tip_direction_z": "1", "stable": "true/false (empty: not judged)",
               "iterations": "1", "seconds": "s",
               "axes": "SI, as in the problem file (N, m, T, ...)",
               "*_sigma_x/y/z": "m (with --uncertainty)", "*_cov_xy/xz/yz": "m^2 (with --uncertainty)"}
ERRORS_UNITS = {"tube_error": "m", "total_error": "m", "tube_error_pct": "%",
                "total_error_pct": "%", "tube_length": "m", "total_length": "m"}


# ---------------------------------------------------------------------- batch file
@dataclass
class Case:
    index: int
    inputs: dict            # axis path -> value
    doc: dict               # the full case document (base + overrides + axis values)
    sha: str                # SHA-256 of the case document (canonical JSON)


class Cases(Sequence):
    """The cases of a batch, made on demand: case k is the k-th element of the Cartesian
    product of the axes (last axis fastest), decoded from k in mixed radix."""

    def __init__(self, base: dict, axes: dict, source: str) -> None:
        self.base, self.axes, self.source = base, axes, source
        self.sizes = [len(v) for v in axes.values()]
        self.count = math.prod(self.sizes)

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(self.count))]
        if index < 0:
            index += self.count
        if not 0 <= index < self.count:
            raise IndexError(index)
        combo, rest = [], index
        for size in reversed(self.sizes):
            rest, k = divmod(rest, size)
            combo.append(k)
        doc = copy.deepcopy(self.base)
        inputs = {}
        for (key, values), k in zip(self.axes.items(), reversed(combo), strict=True):
            apply_override(doc, key, copy.deepcopy(values[k]), f"{self.source}: axes")
            inputs[key] = values[k]
        sha = hashlib.sha256(_canonical(doc).encode()).hexdigest()
        return Case(index, inputs, doc, sha)

    def __iter__(self) -> Iterator[Case]:
        for index in range(self.count):
            yield self[index]


@dataclass
class Batch:
    path: Path
    base_path: Path
    axes: dict              # axis path -> list of values (file order)
    overrides: list = field(default_factory=list)  # "[set]" and --set, as PATH=VALUE text
    cases: Sequence = field(default_factory=list)

    @property
    def width(self) -> int:
        return max(2, len(str(max(len(self.cases) - 1, 0))))

    def name(self, index: int) -> str:
        return f"case_{index:0{self.width}d}"


def _has_path(doc, path: str) -> bool:
    node = doc
    for part in path.split("."):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                return False
            node = node[int(part)]
        elif isinstance(node, dict):
            if part not in node:
                return False
            node = node[part]
        else:
            return False
    return True


def _canonical(obj) -> str:
    # the identity of a case document (hash input only, never an output file)
    return canonical(obj)


def load_batch(path, overrides=(), allow_large: bool = False) -> Batch:
    """Read and validate a batch file; its cases are made lazily (`Cases`).

    Raises `ProblemError`, also for more than `MAX_CASES` cases unless `allow_large`."""
    path = Path(path)
    raw = read_toml(path)
    for key in raw:
        if key not in BATCH_KEYS:
            raise ProblemError(f"{path}: {key}: unknown key "
                               f"(expected one of {', '.join(BATCH_KEYS)})")
    if "base" not in raw:
        raise ProblemError(f"{path}: base: missing (the problem file the cases start from)")
    if not isinstance(raw["base"], str) or not raw["base"]:
        raise ProblemError(f"{path}: base: must be a file name (string)")
    base_path = (path.parent / raw["base"]).resolve() if not Path(raw["base"]).is_absolute() \
        else Path(raw["base"])
    if not base_path.is_file():
        raise ProblemError(f"{path}: base: {raw['base']!r}: no such file ({base_path})")
    base = read_toml(base_path)
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        raise ProblemError(f"{path}: set: must be a table of dotted keys")
    texts = []
    for key, value in sets.items():
        if isinstance(value, dict):
            raise ProblemError(f"{path}: set.{key}: must be a value "
                               "(quote dotted keys: \"a.b\" = 1)")
        apply_override(base, key, value, f"{path}: set")
        texts.append(f"{key}={_canonical(value)}")
    for text in overrides:
        key, value = parse_override(text, f"{path}: --set")
        apply_override(base, key, value, f"{path}: --set")
        texts.append(text)
    axes = raw.get("axes")
    if axes is None:
        raise ProblemError(f"{path}: axes: missing (a table of dotted key = list of values)")
    if not isinstance(axes, dict) or not axes:
        raise ProblemError(f"{path}: axes: must be a non-empty table "
                           "of dotted key = list of values")
    for key, values in axes.items():
        if isinstance(values, dict):
            raise ProblemError(f"{path}: axes.{key}: must be a list of values "
                               f"(quote a dotted path: \"{key}.…\" = [...])")
        if not isinstance(values, list):
            raise ProblemError(f"{path}: axes.{key}: must be a list of values")
        if not values:
            raise ProblemError(f"{path}: axes.{key}: empty list (no cases)")
        if not _has_path(base, key):
            raise ProblemError(f"{path}: axes.{key}: no such key in the base file {base_path.name}")
    count = math.prod(len(v) for v in axes.values())
    if count > MAX_CASES and not allow_large:
        sizes = " x ".join(str(len(v)) for v in axes.values())
        raise ProblemError(f"{path}: axes: {sizes} = {count} cases, more than {MAX_CASES} "
                           "(batch.MAX_CASES); pass --allow-large to run them anyway")
    # the base itself (with the overrides) must be a valid problem: a bad base is bad input
    build_problem(copy.deepcopy(base), f"{base_path}")
    batch = Batch(path=path, base_path=base_path, axes=dict(axes), overrides=texts)
    batch.cases = Cases(base, batch.axes, str(path))
    if count:  # an axis value that cannot be applied is bad input, found on the first case
        batch.cases[0]
    return batch


# ---------------------------------------------------------------------- one case
def _proxy_and_lengths(result: dict, problem) -> tuple[list | None, dict]:
    L = problem.tube.length
    chain = problem.chain
    n = chain.extended_balls if chain is not None else 0
    d = chain.ball_diameter if chain is not None else 0.0
    proxy = None
    balls = result.get("balls")
    if chain is not None and n > 0 and balls:
        proxy = list(balls[chain.total_balls - n])
    return proxy, {"tube": L, "total": L + n * d, "extended_balls": n}


def solve_case(task: tuple) -> dict:
    """Solve one case (runs in the parent or in a worker process). Never raises."""
    index, doc, model, meta = task
    t0 = time.perf_counter()
    try:
        problem = build_problem(copy.deepcopy(doc), meta["base"])
    except ProblemError as exc:
        result = {"model": model, "status": "failed", "reason": f"invalid parameters: {exc}"}
    except Exception as exc:  # noqa: BLE001 - a case must never stop the batch
        interrupts.reraise_if_interrupt(exc)  # ... but a signal does
        result = {"model": model, "status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    else:
        try:
            if model == "closed-form":
                from .closedform import forward_result

                result = forward_result(problem)
            else:
                from .statics import forward_result

                result = forward_result(problem, model, warm=bool(meta.get("warm", False)))
            if meta.get("uncertainty") and model != "closed-form" and result.get("status") == "solved":
                from .uncertainty import propagate  # --uncertainty: J Sigma J^T at this case

                result["uncertainty"] = propagate(problem, meta["uncertainty"], model)[0]
            proxy, lengths = _proxy_and_lengths(result, problem)
            result["tube_tip_proxy"] = proxy
            result["lengths"] = lengths
        except Exception as exc:  # noqa: BLE001
            interrupts.reraise_if_interrupt(exc)
            result = {"model": model, "status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    seconds = time.perf_counter() - t0
    result["case"] = {"index": index, "inputs": meta["inputs"], "model": model,
                      "set": meta["set"], "base": meta["base"], "document_sha256": meta["sha"],
                      "seconds": seconds}
    if result.get("status") != "solved" and not result.get("reason"):
        result["reason"] = (result.get("solver") or {}).get("status", "solver failed")
    return result


# ---------------------------------------------------------------------- files
_XYZ = ("x", "y", "z")


def axis_columns(axes: dict) -> list[str]:
    """CSV columns of the axes: a scalar axis is one column named by its path, a vector axis
    one column per component, ``PATH_x``, ``PATH_y``, ``PATH_z`` (``PATH_0``, ... beyond 3)."""
    cols = []
    for key, values in axes.items():
        first = values[0] if len(values) else None
        if isinstance(first, list):
            n = len(first)
            cols += [f"{key}_{_XYZ[i] if n <= 3 else i}" for i in range(n)]
        else:
            cols.append(key)
    return cols


def _axis_cells(inputs: dict) -> dict:
    cells = {}
    for key, v in inputs.items():
        if isinstance(v, list):
            n = len(v)
            cells.update({f"{key}_{_XYZ[i] if n <= 3 else i}": format_value(x) for i, x in enumerate(v)})
        else:
            cells[key] = format_value(v)
    return cells


def csv_row(case: Case, record: dict | None) -> dict:
    row = {"case": case.index}
    row.update(_axis_cells(case.inputs))
    if record is None:
        row.update(dict.fromkeys(RESULT_COLUMNS, ""))
        row["status"] = "pending"
        return row
    solver = record.get("solver") or {}
    stable = record.get("stable")
    row.update({"status": record.get("status", "failed"),
                "stable": "" if stable is None else format_value(bool(stable))})
    for key in ("tube_tip_proxy", "tube_tip", "tip", "tip_direction"):
        v = record.get(key) or [None] * 3
        row.update({f"{key}_{c}": num(x) for c, x in zip(_XYZ, v, strict=True)})
    row.update({
        "iterations": solver.get("iterations", ""),
        "seconds": num(record.get("case", {}).get("seconds")),
        "reason": record.get("reason", ""),
    })
    return row


def _csv_text(columns, rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_cases_csv(out: Path, batch: Batch, records: dict) -> None:
    columns = ["case", *axis_columns(batch.axes), *RESULT_COLUMNS]
    rows = [csv_row(c, records.get(c.index)) for c in batch.cases]
    if any("uncertainty" in r for r in records.values()):  # --uncertainty (m, m^2)
        from .uncertainty import csv_columns

        extra = list(csv_columns(None))
        columns += extra
        for row, c in zip(rows, batch.cases, strict=True):
            vals = csv_columns((records.get(c.index) or {}).get("uncertainty"))
            row.update({k: num(v) if v is not None else "" for k, v in vals.items()})
    write_atomic(out / "cases.csv", _csv_text(columns, rows))


def _matches(record: dict | None, case: Case, model: str) -> bool:
    if not record or record.get("status") != "solved":
        return False
    meta = record.get("case") or {}
    return (meta.get("model") == model and meta.get("document_sha256") == case.sha
            and meta.get("inputs") == case.inputs)


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _current(out: Path, batch: Batch, model: str) -> dict:
    """The finished records on disk that belong to this batch (same case document, model)."""
    records = {}
    for case in batch.cases:
        rec = _read_json(out / f"{batch.name(case.index)}.json")
        meta = (rec or {}).get("case") or {}
        if rec and meta.get("model") == model and meta.get("document_sha256") == case.sha:
            records[case.index] = rec
    return records


# ---------------------------------------------------------------------- measured data
def header_columns(path, header: list[str], need, hint: str) -> dict[str, int]:
    """Column index of each name in ``need`` in a CSV ``header`` (stripped cells). Raises
    `ProblemError` naming line 1 for a missing column (with ``hint`` in parentheses) or a
    repeated one."""
    for col in need:
        if col not in header:
            raise ProblemError(f"{path}: line 1: column {col}: missing ({hint})")
    dup = {h for h in header if header.count(h) > 1}
    if dup:
        raise ProblemError(f"{path}: line 1: column {sorted(dup)[0]}: appears more than once")
    return {c: header.index(c) for c in need}


def csv_reader(path: Path):
    """A `csv.reader` over a UTF-8 file (a BOM allowed); `ProblemError` when it cannot be read."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProblemError(f"{path}: cannot read file ({exc.__class__.__name__}: {exc})") from None
    return csv.reader(io.StringIO(text))


def load_measured(path, n_cases: int) -> dict:
    """Read and validate a measured CSV (metres). Returns case -> {column: float}."""
    path = Path(path)
    reader = csv_reader(path)
    try:
        header = next(reader)
    except StopIteration:
        raise ProblemError(f"{path}: line 1: empty file (expected a header "
                           f"{', '.join(MEASURED_COLUMNS)})") from None
    except csv.Error as exc:
        raise ProblemError(f"{path}: line 1: not valid CSV ({exc})") from None
    header = [h.strip() for h in header]
    where = header_columns(path, header, MEASURED_COLUMNS, f"need {', '.join(MEASURED_COLUMNS)}")
    data: dict = {}
    line_of: dict = {}
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ProblemError(f"{path}: line {line}: {len(row)} fields, "
                                   f"the header has {len(header)}")
            raw_case = row[where["case"]].strip()
            try:
                case = int(raw_case)
            except ValueError:
                raise ProblemError(f"{path}: line {line}: column case: {raw_case!r} is not a case "
                                   "number") from None
            if not 0 <= case < n_cases:
                raise ProblemError(f"{path}: line {line}: column case: {case}: unknown case "
                                   f"(the batch has cases 0..{n_cases - 1})")
            if case in data:
                raise ProblemError(f"{path}: line {line}: column case: {case}: duplicate "
                                   f"(also on line {line_of[case]})")
            values = {}
            for col in MEASURED_COLUMNS[1:]:
                cell = row[where[col]].strip()
                try:
                    v = float(cell)
                except ValueError:
                    raise ProblemError(f"{path}: line {line}: column {col}: {cell!r} is not a "
                                       "number") from None
                if not math.isfinite(v):
                    raise ProblemError(f"{path}: line {line}: column {col}: {cell!r} is not finite")
                if abs(v) > MEASURED_LIMIT:
                    raise ProblemError(f"{path}: line {line}: column {col}: {cell!r}: a measured "
                                       f"coordinate must be at most {MEASURED_LIMIT:g} m in "
                                       "magnitude (metres expected)")
                values[col] = v
            data[case] = values
            line_of[case] = line
    except csv.Error as exc:
        raise ProblemError(f"{path}: line {reader.line_num}: not valid CSV ({exc})") from None
    missing = [k for k in range(n_cases) if k not in data]
    if missing:
        shown = ", ".join(map(str, missing[:8])) + (", ..." if len(missing) > 8 else "")
        raise ProblemError(f"{path}: column case: missing case(s) {shown} "
                           f"({len(missing)} of {n_cases})")
    return data


def _dist(a, b) -> float:
    return math.dist(a, b)


def error_rows(batch: Batch, records: dict, measured: dict) -> list[dict]:
    rows = []
    for case in batch.cases:
        rec = records.get(case.index) or {}
        m = measured[case.index]
        row = {"case": case.index, "status": rec.get("status", "pending")}
        lengths = rec.get("lengths")
        if rec.get("status") == "solved" and lengths and rec.get("tube_tip_proxy"):
            tube = _dist(rec["tube_tip_proxy"], [m["tube_tip_proxy_x"], m["tube_tip_proxy_y"],
                                                 m["tube_tip_proxy_z"]])
            total = _dist(rec["tip"], [m["tip_x"], m["tip_y"], m["tip_z"]])
            row.update(tube_error=tube, tube_error_pct=100.0 * tube / lengths["tube"],
                       total_error=total, total_error_pct=100.0 * total / lengths["total"],
                       tube_length=lengths["tube"], total_length=lengths["total"])
        rows.append(row)
    return rows


def table_one(rows: list[dict]) -> dict:
    """Mean and max of the per-case errors (m) and percentages (%), tube and total model."""
    ok = [r for r in rows if "tube_error" in r]
    out = {"cases": len(ok), "of": len(rows)}
    for key in ("tube_error", "tube_error_pct", "total_error", "total_error_pct"):
        vals = [r[key] for r in ok]
        out[key] = {"mean": sum(vals) / len(vals) if vals else math.nan,
                    "max": max(vals) if vals else math.nan}
    return out


def table_markdown(t: dict, model: str, batch: Batch) -> str:
    def cell(kind, stat):
        return f"{1e3 * t[kind][stat]:.1f}mm ({t[kind + '_pct'][stat]:.1f}%)"

    return (
        f"Table I. Kinematic modeling error ({model} model, {batch.path.name}: "
        f"{t['cases']} of {t['of']} cases solved and compared). Percentage is each case's tip "
        "error normalized by its own length (tube model: tube length; total model: tube "
        "length + n d), then the mean and max over the cases.\n\n"
        "|                | Tube Model | Total Model |\n"
        "|----------------|------------|-------------|\n"
        f"| **Mean Error** | {cell('tube_error', 'mean')} | {cell('total_error', 'mean')} |\n"
        f"| **Max Error**  | {cell('tube_error', 'max')} | {cell('total_error', 'max')} |\n"
    )


def write_errors(out: Path, batch: Batch, records: dict, measured: dict, model: str) -> dict:
    rows = error_rows(batch, records, measured)
    fmt = [{k: (num(v) if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    write_atomic(out / "errors.csv", _csv_text(ERROR_COLUMNS, fmt))
    write_json(out / "errors.units.json", ERRORS_UNITS)
    t = table_one(rows)
    text = table_markdown(t, model, batch)
    write_atomic(out / "table.md", text)
    return {"rows": rows, "table": t, "markdown": text}


# ---------------------------------------------------------------------- summary
def summary_text(batch: Batch, records: dict, reused: set) -> str:
    def vec(v):
        return "-" if not v else "[" + ", ".join(f"{1e3 * x:7.2f}" for x in v) + "]"

    heads = ["case", *batch.axes, "status", "tube-tip proxy [mm]", "tip [mm]", "time [s]"]
    rows = []
    for case in batch.cases:
        rec = records.get(case.index) or {}
        status = rec.get("status", "pending") + (" (reused)" if case.index in reused else "")
        secs = (rec.get("case") or {}).get("seconds")
        rows.append([str(case.index), *(format_value(v) for v in case.inputs.values()), status,
                     vec(rec.get("tube_tip_proxy")), vec(rec.get("tip")),
                     "-" if secs is None else f"{secs:.2f}"])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    for case in batch.cases:
        rec = records.get(case.index) or {}
        if rec.get("status") == "failed":
            lines.append(f"case {case.index} failed: {rec.get('reason', '')}")
    return "\n".join(lines)


# ---------------------------------------------------------------------- scheduling
def _structure_key(case: Case, model: str, source: str):
    """Cases with the same key share one compiled NLP (closed form: no NLP): its structure,
    tolerance and iteration limit (the key of `hybrid_casadi.statics.get_model`)."""
    if model == "closed-form":
        return None
    try:
        from .nlp import structure_for

        problem = build_problem(copy.deepcopy(case.doc), source)
        return (structure_for(problem, model if problem.has_chain else "tube")[0],
                problem.solver.tolerance, problem.solver.max_iterations)
    except Exception as exc:  # noqa: BLE001 - an invalid case fails later, in its own slot
        interrupts.reraise_if_interrupt(exc)
        return "invalid"


def _warm_segments(batch: Batch, todo: list[int], model: str, source: str) -> tuple[list[list[int]], list]:
    """The cases to solve as continuation segments (`continuation.sweep_segments`): grouped by
    NLP structure, each segment a path along the continuous axes, values in ascending order.
    Returns the segments and the structure key of each."""
    from .continuation import sweep_segments

    keys: dict = {}

    def key(index: int):
        if index not in keys:
            keys[index] = _structure_key(batch.cases[index], model, source)
        return keys[index]

    segments = sweep_segments(list(batch.axes.values()), todo, key)
    return segments, [key(seg[0]) for seg in segments]


def _partition_segments(segments: list[list[int]], keys: list, workers: int) -> list[list[int]]:
    """Whole warm segments over workers, each worker's cases in continuation order.

    As `_partition` does for cold cases: the segments of one structure (``keys``, one per
    segment) stay together (one NLP build per worker), the largest structure first; while
    there are fewer groups than workers, the largest is split at the segment boundary nearest
    half its cases."""
    groups: dict = {}
    for seg, k in zip(segments, keys, strict=True):
        groups.setdefault(k, []).append(seg)

    def size(unit):
        return sum(len(seg) for seg in unit)

    units = sorted(groups.values(), key=size, reverse=True)
    while len(units) < workers and units and len(units[0]) > 1:
        big = units.pop(0)
        acc, cut = 0, len(big) - 1
        for i, seg in enumerate(big[:-1]):
            acc += len(seg)
            if acc >= size(big) / 2:
                cut = i + 1
                break
        units += [big[:cut], big[cut:]]
        units.sort(key=size, reverse=True)
    bins: list[list[int]] = [[] for _ in range(min(workers, len(units)))]
    for unit in units:
        min(bins, key=len).extend(k for seg in unit for k in seg)
    return [b for b in bins if b]


def _partition(groups: list[list], workers: int) -> list[list]:
    """Split structure groups over workers (largest first), splitting groups if needed."""
    groups = sorted((g for g in groups if g), key=len, reverse=True)
    while len(groups) < workers and groups and len(groups[0]) > 1:
        big = groups.pop(0)
        half = (len(big) + 1) // 2
        groups += [big[:half], big[half:]]
        groups.sort(key=len, reverse=True)
    bins: list[list] = [[] for _ in range(min(workers, len(groups)))]
    for g in groups:
        min(bins, key=len).extend(g)
    return [sorted(b) for b in bins if b]


def _progress(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, file=sys.stderr, unit="case",
                disable=not (enabled and sys.stderr.isatty()), dynamic_ncols=True)


def _mp_context():
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _worker_init(parent: int) -> None:
    """A batch worker dies with its parent, and leaves signals to it.

    Linux: prctl(PR_SET_PDEATHSIG, SIGKILL) kills the worker when the parent dies, even by
    SIGKILL; everywhere, a watchdog thread polls os.getppid() and exits when the parent has
    gone. Ctrl-C (SIGINT to the whole process group) is ignored: the parent stops the batch
    and terminates the workers; SIGTERM keeps its default action (die).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)

    def watchdog() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watchdog, name="parent-watchdog", daemon=True).start()


def _kill_pools(pools) -> None:
    """Stop worker pools now: cancel queued cases and kill the running workers."""
    for pool in pools:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            try:
                proc.kill()
            except (OSError, ValueError):
                pass
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.join(timeout=2.0)


def run_batch(batch_path, model: str = "sequential", out_dir="out", measured=None, workers: int = 1,
              force: bool = False, plots: bool = False, overrides=(), progress: bool = True,
              warm: bool = False, echo: bool = False, allow_large: bool = False,
              uncertainty=None, scheduler: str | None = None) -> dict:
    """Run a batch programmatically. Returns a summary dict (see `run_batch_cli`).

    Raises `ProblemError` for a bad batch file, `--set`, or measured file (all checked
    before anything is solved). `warm=True` solves the cases as continuation segments
    (`hybrid_casadi.continuation.sweep_segments`): along each continuous axis (numbers, in
    ascending order) every case warm-starts from its solved neighbour, the first case of a
    segment (and every step along a non-numeric axis, e.g. a field direction) starts cold; the
    results depend only on the cases, not on the order of the values in the file, nor on
    ``workers`` (whole segments per worker). On Dask (``scheduler``) every case starts cold. A
    rerun that reuses finished cases starts a segment cold after a reused case. More than
    `MAX_CASES` cases need `allow_large`. ``scheduler`` (``"local"`` or ``tcp://HOST:PORT``)
    runs the cases on Dask (`hybrid_casadi.runs.DaskEngine`; ``workers`` local workers).
    """
    if model not in ("closed-form", "sequential", "coupled"):
        raise ProblemError(f"--model: {model!r}: expected closed-form, sequential or coupled")
    if int(workers) < 1:
        raise ProblemError(f"--workers: {workers}: must be >= 1")
    batch = load_batch(batch_path, list(overrides), allow_large=allow_large)
    meas = load_measured(measured, len(batch.cases)) if measured is not None else None
    if uncertainty is not None:  # a TOML of standard deviations (hybrid_casadi.uncertainty)
        from .uncertainty import load_uncertainty

        uncertainty = load_uncertainty(uncertainty)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ProblemError(f"--out: {out}: cannot create directory ({exc})") from None
    try:
        write_json(out / "cases.units.json", CASES_UNITS)
    except OSError as exc:
        raise ProblemError(f"--out: {out}: cannot write there ({exc.strerror or exc})") from None
    from .log import Progress
    from .manifest import Manifest

    manifest = Manifest(files=[batch_path, batch.base_path, measured])
    manifest.write(out, finished=False)  # a killed batch still says what produced its files
    t_start = time.perf_counter()

    records = {} if force else _current(out, batch, model)
    reused = {k for k, rec in records.items() if rec.get("status") == "solved"}
    records = {k: records[k] for k in reused}
    todo = [c.index for c in batch.cases if c.index not in reused]
    write_cases_csv(out, batch, records)
    source = str(batch.base_path)

    # warm: continuation segments (each case right after its nearest solved neighbour along a
    # continuous axis, the first of a segment cold; hybrid_casadi.continuation.sweep_segments)
    segments, segment_keys = (_warm_segments(batch, todo, model, source) if warm and todo and scheduler is None
                              else ([], []))
    if segments:
        todo = [k for seg in segments for k in seg]
    warm_of = {k: j > 0 for seg in segments for j, k in enumerate(seg)}

    def task(case: Case) -> tuple:
        return (case.index, case.doc, model,
                {"inputs": case.inputs, "set": batch.overrides, "base": source, "sha": case.sha,
                 "warm": warm_of.get(case.index, False), "uncertainty": uncertainty})

    by_index = batch.cases  # case k is batch.cases[k], made on demand
    plotter = _CasePlotter(out, batch) if plots else None
    # under nohup or a scheduler (stderr not a terminal): a line every PROGRESS_EVERY seconds
    lines = Progress(len(batch.cases), len(reused), every=PROGRESS_EVERY,
                     enabled=progress and not sys.stderr.isatty())

    def finish(record: dict) -> None:
        index = record["case"]["index"]
        write_json(out / f"{batch.name(index)}.json", record)
        records[index] = record
        write_cases_csv(out, batch, records)
        lines.update(failed=record.get("status") != "solved")
        if plotter is not None:
            plotter.case(by_index[index], record)
        interrupts.check()  # a signal CasADi swallowed during the case stops the batch here

    n_workers = min(int(workers), max(len(todo), 1))
    if scheduler is not None and todo:
        _run_on_dask(scheduler, int(workers), [task(by_index[i]) for i in todo], finish,
                     _progress(len(batch.cases), len(reused), progress))
    elif n_workers <= 1 or not todo:
        bar = _progress(len(batch.cases), len(reused), progress)
        try:
            for index in todo:
                bar.set_postfix_str(f"case {index}")
                finish(solve_case(task(by_index[index])))
                bar.update(1)
        finally:
            bar.close()
    else:
        if segments:  # whole segments per worker, each in continuation order
            plan = _partition_segments(segments, segment_keys, n_workers)
        else:
            groups: dict = {}
            for index in todo:
                groups.setdefault(_structure_key(by_index[index], model, source), []).append(index)
            plan = _partition(list(groups.values()), n_workers)
        ctx = _mp_context()
        pools = [ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_worker_init,
                                     initargs=(os.getpid(),)) for _ in plan]
        pending = set()
        stopped = True
        try:
            for pool, indices in zip(pools, plan, strict=True):
                pending |= {pool.submit(solve_case, task(by_index[i])) for i in indices}
            bar = _progress(len(batch.cases), len(reused), progress)
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        finish(fut.result())
                        bar.update(1)
            finally:
                bar.close()
            stopped = False
        finally:
            if stopped:  # a signal or an error: do not wait for the running cases
                _kill_pools(pools)
            else:
                for pool in pools:
                    pool.shutdown(wait=True, cancel_futures=True)

    if todo:
        lines.close()
    # rebuild from the per-case files, so the CSV always matches what is on disk
    records = _current(out, batch, model)
    write_cases_csv(out, batch, records)
    wall = time.perf_counter() - t_start
    summary = {
        "batch": str(batch.path), "model": model, "out": str(out), "cases": len(batch.cases),
        "solved": sum(1 for r in records.values() if r.get("status") == "solved"),
        "failed": sorted(k for k, r in records.items() if r.get("status") != "solved"),
        "reused": sorted(reused), "seconds": wall,
        "axes": {k: v for k, v in batch.axes.items()},
        "rows": [csv_row(c, records.get(c.index)) for c in batch.cases],
        "records": records,
    }
    summary["failed"] += [c.index for c in batch.cases if c.index not in records]
    summary["text"] = summary_text(batch, records, reused)
    if meas is not None:
        err = write_errors(out, batch, records, meas, model)
        summary["errors"] = err["rows"]
        summary["table"] = err["table"]
        summary["table_markdown"] = err["markdown"]
    if plots:
        from .plots_batch import plot_summary

        for index in reused:  # reused cases: draw a missing view
            if index in records and not (out / f"{batch.name(index)}.png").exists():
                plotter.case(by_index[index], records[index])

        plot_summary(batch, records, out / "summary.png", model)
        summary["summary_plot"] = str(out / "summary.png")
    manifest.write(out)
    if echo:
        print(summary["text"])
        n_f = len(summary["failed"])
        print(f"\n{len(batch.cases)} cases, {summary['solved']} solved ({len(reused)} reused "
              f"from {out}), {n_f} failed; {model} model; {wall:.1f} s; "
              f"results in {out / 'cases.csv'} (m, s; see cases.units.json)")
        if meas is not None:
            print("\n" + summary["table_markdown"])
    return summary


def _run_on_dask(scheduler: str, workers: int, tasks: list[tuple], finish, bar) -> None:
    """The cases on a Dask cluster (`hybrid_casadi.runs`), each finished as it arrives; a case
    Dask gives up on (its worker died too often) is recorded as failed with the reason."""
    from .runs import DaskEngine

    meta = {f"case{t[0]}": t for t in tasks}

    def lost(key: str, message: str) -> dict:
        index, _doc, model, m = meta[key]
        return {"model": model, "status": "failed", "reason": f"Dask: {message}",
                "case": {"index": index, "inputs": m["inputs"], "model": model, "set": m["set"],
                         "base": m["base"], "document_sha256": m["sha"], "seconds": None}}

    try:
        with DaskEngine(scheduler, workers) as engine:
            for _key, record in engine.run(solve_case, [(k, (t,)) for k, t in meta.items()], on_error=lost):
                finish(record)
                bar.update(1)
    finally:
        bar.close()


class _CasePlotter:
    """Per-case front/side PNG, drawn in the parent as each case finishes."""

    def __init__(self, out: Path, batch: Batch):
        self.out, self.batch = out, batch

    def case(self, case: Case, record: dict) -> None:
        if record.get("status") != "solved" or "centerline" not in record:
            return
        from .plots_batch import plot_case

        problem = build_problem(copy.deepcopy(case.doc), str(self.batch.base_path))
        plot_case(record, problem, self.out / f"{self.batch.name(case.index)}.png",
                  title=f"case {case.index}: " + ", ".join(
                      f"{k} = {format_value(v)}" for k, v in case.inputs.items()))


def run_batch_cli(args) -> int:
    """`hybrid-casadi batch`: 0 all cases solved, 1 some failed (ProblemError -> 2 in cli)."""
    summary = run_batch(args.problem, model=args.model, out_dir=args.out, measured=args.measured,
                        workers=args.workers, force=args.force, plots=args.plots,
                        overrides=tuple(args.overrides or ()), progress=True, echo=True,
                        allow_large=bool(getattr(args, "allow_large", False)),
                        uncertainty=getattr(args, "uncertainty", None),
                        scheduler=getattr(args, "scheduler", None))
    return 1 if summary["failed"] else 0
