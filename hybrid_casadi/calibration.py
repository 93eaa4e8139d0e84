"""Calibration: least squares of model parameters to measured ball positions (docs/sensitivity.md).

For a batch (`hybrid_casadi.batch`) with a measured CSV (the ``--measured`` format: per case the
tube-tip proxy, i.e. the proximal extended ball's centre, and the distal ball's centre, m),
find the change delta of the chosen parameters w (applied to every case: w_k = w_k^0 + delta,
so a batch axis keeps its spread) that minimises

    S(delta) = sum_k |proxy_k(delta) - proxy_k^meas|^2 + |tip_k(delta) - tip_k^meas|^2

with `scipy.optimize.least_squares` (trust-region reflective, bounds from physics), the
residual Jacobian exact from the NLP's parametric sensitivity (`hybrid_casadi.sensitivity`).
Each case is re-solved warm from its own previous solution.

Statistics (Gauss-Newton, e.g. Seber & Wild 1989, section 2.1): with J the residual Jacobian
at the estimate, m residuals and n parameters, s^2 = S / (m - n) and Cov = s^2 (J^T J)^{-1};
the standard errors are sqrt(diag Cov), the correlation Cov_ij / (se_i se_j).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from .params import Problem
from .validation import ProblemError

DIRECTIONS_PER_CASE = ("tube_tip_proxy", "tip")


def _bounds(problem: Problem, name: str, value: float) -> tuple[float, float]:
    """Physical bounds of a parameter's value (SI)."""
    if name in ("tube.youngs_modulus", "tube.shear_modulus"):
        return 1e-3 * value, 1e3 * value
    if name in ("chain.remanence", "magnet.remanence"):
        return 0.0, 2.0  # T: no permanent magnet exceeds about 1.5 T
    if name.endswith(".offset"):
        return 0.0, 0.5 * problem.tube.outer_diameter
    if name.endswith(".tension"):
        return 0.0, math.inf
    if name.startswith("magnet.position") or name == "insertion" or name.startswith("tube.base_position"):
        return value - 0.1, value + 0.1
    return -math.inf, math.inf


def _scale(name: str, value: float) -> float:
    if name.endswith("angle") or name.endswith("rotation") or "direction" in name:
        return 0.1
    if name.startswith("magnet.position") or name == "insertion" or "base_position" in name:
        return 0.01
    if "precurvature" in name:
        return 1.0
    return abs(value) if value else 1.0


# ---------------------------------------------------------------------- centreline points
CENTRELINE_COLUMNS = ("centreline_s", "centreline_x", "centreline_y", "centreline_z")
"""Optional columns of a calibrate ``--measured`` CSV: a point of a tube-only run's centreline
at arc length s from the base (m) and its position (m)."""


def tube_only(problem: Problem) -> Problem:
    """The tube-only run of a case: the same tube, tendons and base with the ball chain removed
    (the magnet does not act on the tube)."""
    if problem.chain is None or not problem.has_chain:
        return problem
    return dataclasses.replace(problem, chain=dataclasses.replace(problem.chain, total_balls=0, extended_balls=0))


class _CentrelineFunctions:
    """The collocated centreline's points of a tube model (node j, its two Gauss stages, ...,
    node n: 3n + 1 points) and their Jacobians with respect to the NLP variables and
    parameters (built once per model)."""

    def __init__(self, fm):
        import casadi as ca

        tube = fm.mech.tube
        n = fm.structure.tube.intervals
        pts = []
        for j in range(n):
            pts += [tube.node_position(j), tube.stage_p[2 * j], tube.stage_p[2 * j + 1]]
        pts.append(tube.node_position(n))
        flat = ca.vertcat(*pts)
        self.fn = ca.Function("centreline_points", [fm.x_sym, fm.p_sym],
                              [flat, ca.jacobian(flat, fm.x_sym), ca.jacobian(flat, fm.p_sym)])


_CENTRELINE: dict = {}


def centreline_weights(nodes_s, s) -> tuple[np.ndarray, np.ndarray]:
    """Interpolation of the collocated centreline at arc lengths ``s`` (m).

    In interval j (nodes s_j, s_j+1; h = s_j+1 - s_j) the two-stage Gauss collocation
    (`hybrid_casadi.tube`, an implicit Runge-Kutta method equivalent to collocation) has a
    polynomial solution through the node at s_j, its stages at s_j + c_i h (c = 1/2 -+ sqrt(3)/6)
    and the node at s_j+1 (Hairer, Norsett & Wanner, section II.7); the centreline at s is the
    Lagrange interpolant through these four points. Returns (point indices (m, 4), weights
    (m, 4)) into the 3n + 1 points of `_CentrelineFunctions`.
    """
    from .tube import GAUSS_C

    nodes_s = np.asarray(nodes_s, float)
    s = np.atleast_1d(np.asarray(s, float))
    n = nodes_s.size - 1
    j = np.clip(np.searchsorted(nodes_s, s, side="right") - 1, 0, n - 1)
    t = (s - nodes_s[j]) / (nodes_s[j + 1] - nodes_s[j])
    c = np.array([0.0, GAUSS_C[0], GAUSS_C[1], 1.0])
    w = np.ones((s.size, 4))
    for k in range(4):
        for m in range(4):
            if m != k:
                w[:, k] *= (t - c[m]) / (c[k] - c[m])
    return 3 * j[:, None] + np.arange(4), w


def centreline_points(fm, x, p, nodes_s, s, dx=None, dp=None):
    """The model's centreline at arc lengths ``s`` (m): points (m, 3) in m and, given dx/dw
    and dp/dw (`hybrid_casadi.sensitivity`), their Jacobian (m, 3, len(w)) from the same
    interpolation of d(node and stage positions)/dw (`centreline_weights`)."""
    from .stability import to_scipy

    entry = _CENTRELINE.get(id(fm))
    if entry is None or entry[0] is not fm:
        entry = _CENTRELINE[id(fm)] = (fm, _CentrelineFunctions(fm))
    flat, jx, jp = entry[1].fn(x, p)
    P = np.asarray(flat).reshape(-1, 3)
    idx, w = centreline_weights(nodes_s, s)
    points = np.einsum("mk,mkc->mc", w, P[idx])
    if dx is None:
        return points, None
    dP = (to_scipy(jx) @ dx + to_scipy(jp) @ dp).reshape(-1, 3, dx.shape[1])
    return points, np.einsum("mk,mkcw->mcw", w, dP[idx])


def load_calibration_measured(path, n_cases: int) -> tuple[dict, list]:
    """Read a calibrate ``--measured`` CSV (m). Without the centreline columns it is the
    ``batch --measured`` format (`batch.load_measured`: one tip row per case). With them
    (``centreline_s, centreline_x, centreline_y, centreline_z``) each row is either a case's
    tip row (those four cells empty) or a centreline point of the case's tube-only run (the
    proxy and tip cells empty); tip rows are then optional. Returns (case -> {column: value},
    [(case, s, [x, y, z], line)]). Raises `ProblemError` (one line naming the line) on a
    malformed row."""
    import csv

    from .batch import MEASURED_COLUMNS, MEASURED_LIMIT, csv_reader, header_columns, load_measured

    path = Path(path)
    reader = csv_reader(path)
    try:
        header = [h.strip() for h in next(reader)]
    except (StopIteration, csv.Error):
        return load_measured(path, n_cases), []  # its own message
    present = [c for c in CENTRELINE_COLUMNS if c in header]
    if not present:
        return load_measured(path, n_cases), []
    need = (*MEASURED_COLUMNS, *CENTRELINE_COLUMNS)
    where = header_columns(path, header, need, f"with centreline points the header needs {', '.join(need)}")
    tips: dict = {}
    line_of: dict = {}
    points: list = []

    def number(row, col, line) -> float:
        cell = row[where[col]].strip()
        try:
            v = float(cell)
        except ValueError:
            raise ProblemError(f"{path}: line {line}: column {col}: {cell!r} is not a number") from None
        if not math.isfinite(v):
            raise ProblemError(f"{path}: line {line}: column {col}: {cell!r} is not finite")
        if abs(v) > MEASURED_LIMIT:
            raise ProblemError(f"{path}: line {line}: column {col}: {cell!r}: a measured value must be "
                               f"at most {MEASURED_LIMIT:g} m in magnitude (metres expected)")
        return v

    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise ProblemError(f"{path}: line {line}: {len(row)} fields, the header has {len(header)}")
            raw = row[where["case"]].strip()
            try:
                case = int(raw)
            except ValueError:
                raise ProblemError(f"{path}: line {line}: column case: {raw!r} is not a case number") from None
            if not 0 <= case < n_cases:
                raise ProblemError(f"{path}: line {line}: column case: {case}: unknown case "
                                   f"(the batch has cases 0..{n_cases - 1})")
            tip_filled = [c for c in MEASURED_COLUMNS[1:] if row[where[c]].strip()]
            cl_filled = [c for c in CENTRELINE_COLUMNS if row[where[c]].strip()]
            if tip_filled and cl_filled:
                raise ProblemError(f"{path}: line {line}: both tip columns ({tip_filled[0]}) and centreline "
                                   f"columns ({cl_filled[0]}) filled: a row is either a case's tip row or "
                                   "a centreline point")
            if cl_filled:
                for col in CENTRELINE_COLUMNS:
                    if col not in cl_filled:
                        raise ProblemError(f"{path}: line {line}: column {col}: empty in a centreline row")
                s, *xyz = (number(row, c, line) for c in CENTRELINE_COLUMNS)
                if s < 0:
                    raise ProblemError(f"{path}: line {line}: column centreline_s: {s:g} m: an arc length "
                                       "from the tube's base must be >= 0")
                points.append((case, s, xyz, line))
                continue
            if case in tips:
                raise ProblemError(f"{path}: line {line}: column case: {case}: duplicate tip row "
                                   f"(also on line {line_of[case]})")
            tips[case] = {c: number(row, c, line) for c in MEASURED_COLUMNS[1:]}
            line_of[case] = line
    except csv.Error as exc:
        raise ProblemError(f"{path}: line {reader.line_num}: not valid CSV ({exc})") from None
    if not tips and not points:
        raise ProblemError(f"{path}: no measured rows")
    return tips, points


class _Model:
    """The cases of a batch as functions of delta: residuals and their exact Jacobian.

    Residuals, m: per case with a tip row, model - measured of [tube_tip_proxy, tip] (6); per
    centreline point of a case's tube-only run (`tube_only`), the model's centreline at the
    point's arc length (`centreline_points`) - the measured point (3: their distance squared
    enters the sum)."""

    def __init__(self, problems: list[Problem], measured: list, names: list[str], model: str,
                 centreline=()):
        from .sensitivity import expand_names, value_of

        self.problems, self.measured, self.model = problems, measured, model
        for k, pr in enumerate(problems):
            if measured[k] is not None and not (pr.has_chain and pr.chain.extended_balls):
                raise ProblemError(f"calibrate: case {k}: a tip row needs extended balls (the measured "
                                   "tube-tip proxy)")
        self.names = expand_names(problems[0], names)
        self.base = [np.array([value_of(pr, n) for n in self.names]) for pr in problems]
        self.points: dict = {}
        for case, s_m, xyz, *_ in centreline:
            self.points.setdefault(int(case), ([], []))
            self.points[int(case)][0].append(float(s_m))
            self.points[int(case)][1].append(xyz)
        self.points = {k: (np.array(a), np.array(b, float)) for k, (a, b) in sorted(self.points.items())}
        self.last: list = [None] * len(problems)
        self.last_tube: list = [None] * len(problems)
        self._cache: tuple | None = None
        self.solves = 0

    @property
    def n_residuals(self) -> int:
        return 6 * sum(m is not None for m in self.measured) + 3 * sum(len(v[0]) for v in self.points.values())

    def evaluate(self, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        if self._cache is not None and np.array_equal(self._cache[0], delta):
            return self._cache[1:]
        from .sensitivity import sensitivity_at, with_parameters

        res, jac, fwd = [], [], []
        for k, pr in enumerate(self.problems):
            case = with_parameters(pr, dict(zip(self.names, self.base[k] + delta, strict=True)))
            if self.measured[k] is not None:
                fm, rep, p, nodes_s = self._solve(case, self.last, k, f"case {k}", delta)
                sens = sensitivity_at(case, fm, rep.x, p, rep.lam_g, self.names)
                y = sens.values
                res.append(np.concatenate([y[6:9], y[0:3]]) - self.measured[k])
                jac.append(np.vstack([sens.matrix[6:9], sens.matrix[0:3]]))
                fwd.append((fm, rep, p, nodes_s, case, k))
            if k in self.points:
                r, j = self._centreline(k, case, delta)
                res.append(r)
                jac.append(j)
        out = (np.concatenate(res), np.vstack(jac), fwd)
        self._cache = (delta.copy(), *out)
        return out

    def _solve(self, problem: Problem, store, k: int, what: str, delta):
        """Forward solve of ``problem``, warm from ``store[k]`` (this case's last solution, kept
        there: `store` is ``last`` or ``last_tube``); a failure is a one-line `ProblemError`."""
        from .statics import solve_forward

        prev = store[k]
        if prev is not None:
            prev[0].last = prev[1]
        fm, rep, p, nodes_s = solve_forward(problem, self.model, warm=prev is not None)
        self.solves += 1
        if not rep.success:
            raise ProblemError(f"calibrate: {what} failed to solve at {self._text(delta)} ({rep.status})")
        store[k] = (fm, rep)
        return fm, rep, p, nodes_s

    def _centreline(self, k: int, case: Problem, delta) -> tuple[np.ndarray, np.ndarray]:
        """Residuals (model - measured, m) and Jacobian of case k's centreline points."""
        from .sensitivity import kkt_sensitivity, parameter_derivative

        tube = tube_only(case)
        fm, rep, p, nodes_s = self._solve(tube, self.last_tube, k, f"case {k}'s tube-only run", delta)
        D = parameter_derivative(tube, fm, self.names)  # the chain's and magnet's columns are zero
        dx = kkt_sensitivity(fm, rep.x, p, rep.lam_g, D)[0]
        s_m, xyz = self.points[k]
        pts, J = centreline_points(fm, rep.x, p, nodes_s, s_m, dx, D)
        return (pts - xyz).ravel(), J.reshape(-1, len(self.names))

    def _text(self, delta) -> str:
        return ", ".join(f"{n} = {v:.6g}" for n, v in zip(self.names, self.base[0] + delta, strict=True))


def calibrate_cases(problems: list[Problem], measured: list, fit, model: str = "sequential",
                    max_nfev: int = 50, centreline=()) -> dict:
    """Fit parameters (names as `sensitivity.expand_names`) to measured [proxy, tip] (6 per case, m;
    None for a case without a tip row) and centreline points of the cases' tube-only runs
    (``centreline``: (case, s, [x, y, z]) in m, `load_calibration_measured`).

    Returns the ``calibration.json`` object (docs/interface.md) plus ``problems`` (the cases
    at the estimate, not JSON) and ``records`` (before/after: case index -> tube_tip_proxy and
    tip, for the cases with a tip row).
    """
    from scipy.optimize import least_squares

    if model not in ("sequential", "coupled"):
        raise ProblemError(f"--model: {model!r}: calibration needs a mechanics model (sequential or coupled)")
    t0 = time.perf_counter()
    m = _Model(problems, [None if v is None else np.asarray(v, float) for v in measured], fit, model,
               centreline)
    n = len(m.names)
    n_res = m.n_residuals
    if n_res <= n:
        raise ProblemError(f"calibrate: {n} parameters from {n_res} measured coordinates: need more cases")
    scale = np.array([_scale(nm, v) for nm, v in zip(m.names, m.base[0], strict=True)])
    lo, hi = np.array([[*_bounds(problems[0], nm, v)] for nm, v in zip(m.names, m.base[0], strict=True)]).T
    lo_d, hi_d = (lo - m.base[0]) / scale, (hi - m.base[0]) / scale
    r0, _, fwd0 = m.evaluate(np.zeros(n))
    before = {f[5]: _record(f) for f in fwd0}

    def fun(z):
        return m.evaluate(z * scale)[0]

    def jac(z):
        return m.evaluate(z * scale)[1] * scale

    sol = least_squares(fun, np.zeros(n), jac=jac, bounds=(lo_d, hi_d), method="trf", x_scale=1.0,
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=max_nfev)
    delta = sol.x * scale
    r, J, fwd = m.evaluate(delta)
    dof = n_res - n
    s2 = float(r @ r) / dof
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((n, n), np.nan)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    from .sensitivity import with_parameters

    return {
        "fit": m.names,
        "units": {nm: _unit(problems[0], nm) for nm in m.names},
        "initial": m.base[0].tolist(),
        "estimate": (m.base[0] + delta).tolist(),
        "change": delta.tolist(),
        "standard_error": se.tolist(),
        "correlation": corr.tolist(),
        "rms_before": float(np.sqrt(np.mean(r0**2))),
        "rms_after": float(np.sqrt(np.mean(r**2))),
        "residual_sigma": float(math.sqrt(s2)),
        "measured_coordinates": n_res,
        "centreline_points": int(sum(len(v[0]) for v in m.points.values())),
        "iterations": int(sol.nfev),
        "jacobian_evaluations": int(sol.njev or 0),
        "forward_solves": m.solves,
        "status": "solved" if sol.success else "failed",
        "message": str(sol.message),
        "model": model,
        "seconds": time.perf_counter() - t0,
        "problems": [with_parameters(pr, dict(zip(m.names, m.base[k] + delta, strict=True)))
                     for k, pr in enumerate(problems)],
        "records": {"before": before, "after": {f[5]: _record(f) for f in fwd}},
    }


def _unit(problem, name):
    from .sensitivity import unit_of

    return unit_of(problem, name)


def _record(f) -> dict:
    from .statics import result_object

    fm, rep, p, nodes_s, case, _ = f
    res = result_object(case, "sequential", fm, rep, p, nodes_s, 0.0)
    n_in = case.chain.inside_balls
    return {"status": res["status"], "tip": res["tip"], "tube_tip_proxy": res["balls"][n_in],
            "lengths": {"tube": case.tube.length,
                        "total": case.tube.length + case.chain.extended_balls * case.chain.ball_diameter}}


def calibrate_batch(batch_path, measured_path, fit, model: str = "sequential", out_dir=None,
                    overrides=()) -> dict:
    """`hybrid-casadi calibrate`: fit a batch's parameters to a measured CSV; writes
    ``calibration.json``, ``calibrated.toml`` and ``table.md`` into ``out_dir`` when given."""
    from .batch import error_rows, load_batch, table_markdown, table_one
    from .manifest import Manifest
    from .problem import build_problem

    manifest = Manifest(files=[batch_path, measured_path])
    batch = load_batch(batch_path, list(overrides))
    meas, points = load_calibration_measured(measured_path, len(batch.cases))
    problems, measured = [], []
    for case in batch.cases:
        problems.append(build_problem(copy.deepcopy(case.doc), str(batch.base_path)))
        row = meas.get(case.index)
        measured.append(None if row is None else
                        [row[c] for c in ("tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z",
                                          "tip_x", "tip_y", "tip_z")])
    for case, s_m, _, line in points:
        length = problems[case].tube.length
        if s_m > length * (1 + 1e-12):
            raise ProblemError(f"{measured_path}: line {line}: column centreline_s: {s_m:g} m: beyond the "
                               f"tube's length ({length:g} m) of case {case}")
    names = fit
    axis_keys = set(batch.axes)
    from .sensitivity import expand_names

    for nm in expand_names(problems[0], names):
        key = nm.split("[")[0]
        if nm == "insertion":
            key = "tube.base_position"
        if key in axis_keys:
            raise ProblemError(f"--fit: {nm}: is an axis of the batch (varied by the experiment); "
                               "fit a parameter the cases share")
    result = calibrate_cases(problems, measured, names, model, centreline=points)
    tables = {}
    for when in ("before", "after"):
        if len(meas) == len(batch.cases):
            tables[when] = table_markdown(table_one(error_rows(batch, result["records"][when], meas)), model, batch)
        else:
            tables[when] = (f"(no Table I: it needs a tip row for every case; the measured file has "
                            f"{len(meas)} of {len(batch.cases)})\n")
    result["table_before"], result["table_after"] = tables["before"], tables["after"]
    base = build_problem_doc(batch, result)
    result["calibrated_problem"] = base
    if out_dir is not None:
        from .jsonio import write_atomic, write_json

        out = Path(out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ProblemError(f"--out: {out}: cannot create directory ({exc})") from None
        write_json(out / "calibration.json", public(result))
        write_atomic(out / "calibrated.toml", toml_text(base, f"calibrated from {batch.path.name} "
                                                              f"({model} model), see calibration.json"))
        write_atomic(out / "table.md", "Before calibration\n\n" + tables["before"]
                     + "\nAfter calibration\n\n" + tables["after"])
        manifest.write(out)
    return result


def public(result: dict) -> dict:
    """The JSON fields of a calibration result (no Problem objects)."""
    return {k: v for k, v in result.items() if k not in ("problems", "records", "calibrated_problem")}


def build_problem_doc(batch, result: dict) -> dict:
    """The batch's base problem document with the fitted change applied (before the axes)."""
    from .document import to_document
    from .problem import build_problem
    from .sensitivity import value_of, with_parameters

    base_doc = copy.deepcopy(batch.cases.base)
    base = build_problem(copy.deepcopy(base_doc), str(batch.base_path))
    values = {nm: value_of(base, nm) + d for nm, d in zip(result["fit"], result["change"], strict=True)}
    return to_document(with_parameters(base, values))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def toml_text(doc: dict, comment: str = "") -> str:
    """A problem document as TOML (scalars first, then tables, arrays of tables)."""
    lines = [f"# {comment}"] if comment else []
    for k, v in doc.items():
        if not isinstance(v, dict | list) or (isinstance(v, list) and not any(isinstance(x, dict) for x in v)):
            lines.append(f"{k} = {_toml_value(v)}")

    def table(prefix: str, d: dict):
        lines.append(f"\n[{prefix}]")
        subs = []
        for k, v in d.items():
            if isinstance(v, dict):
                subs.append((k, v))
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                subs.append((k, v))
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in subs:
            if isinstance(v, dict):
                table(f"{prefix}.{k}", v)
            else:
                for item in v:
                    lines.append(f"\n[[{prefix}.{k}]]")
                    lines.extend(f"{a} = {_toml_value(b)}" for a, b in item.items())

    for k, v in doc.items():
        if isinstance(v, dict):
            table(k, v)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{a} = {_toml_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"
