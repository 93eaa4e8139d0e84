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


class _Model:
    """The cases of a batch as functions of delta: residuals and their exact Jacobian."""

    def __init__(self, problems: list[Problem], measured: list[np.ndarray], names: list[str], model: str):
        from .sensitivity import expand_names, value_of

        self.problems, self.measured, self.model = problems, measured, model
        for pr in problems:
            if not (pr.has_chain and pr.chain.extended_balls):
                raise ProblemError("calibrate: every case needs extended balls (the measured tube-tip proxy)")
        self.names = expand_names(problems[0], names)
        self.base = [np.array([value_of(pr, n) for n in self.names]) for pr in problems]
        self.last: list = [None] * len(problems)
        self._cache: tuple | None = None
        self.solves = 0

    def evaluate(self, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
        if self._cache is not None and np.array_equal(self._cache[0], delta):
            return self._cache[1:]
        from .sensitivity import sensitivity_at, with_parameters
        from .statics import solve_forward

        res, jac, fwd = [], [], []
        for k, pr in enumerate(self.problems):
            case = with_parameters(pr, dict(zip(self.names, self.base[k] + delta, strict=True)))
            from .statics import get_model  # noqa: F401 - the model cache solve_forward uses

            warm = self.last[k] is not None
            if warm:
                fm0, rep0 = self.last[k]
                fm0.last = rep0
            fm, rep, p, nodes_s = solve_forward(case, self.model, warm=warm)
            self.solves += 1
            if not rep.success:
                raise ProblemError(f"calibrate: case {k} failed to solve at {self._text(delta)} "
                                   f"({rep.status})")
            self.last[k] = (fm, rep)
            sens = sensitivity_at(case, fm, rep.x, p, rep.lam_g, self.names)
            y = sens.values
            res.append(np.concatenate([y[6:9], y[0:3]]) - self.measured[k])
            jac.append(np.vstack([sens.matrix[6:9], sens.matrix[0:3]]))
            fwd.append((fm, rep, p, nodes_s, case))
        out = (np.concatenate(res), np.vstack(jac), fwd)
        self._cache = (delta.copy(), *out)
        return out

    def _text(self, delta) -> str:
        return ", ".join(f"{n} = {v:.6g}" for n, v in zip(self.names, self.base[0] + delta, strict=True))


def calibrate_cases(problems: list[Problem], measured: list[np.ndarray], fit, model: str = "sequential",
                    max_nfev: int = 50) -> dict:
    """Fit parameters (names as `sensitivity.expand_names`) to measured [proxy, tip] (6 per case, m).

    Returns the ``calibration.json`` object (docs/interface.md) plus ``problems`` (the cases
    at the estimate, not JSON) and ``records`` (before/after: tube_tip_proxy and tip per case).
    """
    from scipy.optimize import least_squares

    if model not in ("sequential", "coupled"):
        raise ProblemError(f"--model: {model!r}: calibration needs a mechanics model (sequential or coupled)")
    t0 = time.perf_counter()
    m = _Model(problems, [np.asarray(v, float) for v in measured], fit, model)
    n = len(m.names)
    n_res = 6 * len(problems)
    if n_res <= n:
        raise ProblemError(f"calibrate: {n} parameters from {n_res} measured coordinates: need more cases")
    scale = np.array([_scale(nm, v) for nm, v in zip(m.names, m.base[0], strict=True)])
    lo, hi = np.array([[*_bounds(problems[0], nm, v)] for nm, v in zip(m.names, m.base[0], strict=True)]).T
    lo_d, hi_d = (lo - m.base[0]) / scale, (hi - m.base[0]) / scale
    r0, _, fwd0 = m.evaluate(np.zeros(n))
    before = [_record(f) for f in fwd0]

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
        "iterations": int(sol.nfev),
        "jacobian_evaluations": int(sol.njev or 0),
        "forward_solves": m.solves,
        "status": "solved" if sol.success else "failed",
        "message": str(sol.message),
        "model": model,
        "seconds": time.perf_counter() - t0,
        "problems": [f[4] for f in fwd],
        "records": {"before": before, "after": [_record(f) for f in fwd]},
    }


def _unit(problem, name):
    from .sensitivity import unit_of

    return unit_of(problem, name)


def _record(f) -> dict:
    from .statics import result_object

    fm, rep, p, nodes_s, case = f
    res = result_object(case, "sequential", fm, rep, p, nodes_s, 0.0)
    n_in = case.chain.inside_balls
    return {"status": res["status"], "tip": res["tip"], "tube_tip_proxy": res["balls"][n_in],
            "lengths": {"tube": case.tube.length,
                        "total": case.tube.length + case.chain.extended_balls * case.chain.ball_diameter}}


def calibrate_batch(batch_path, measured_path, fit, model: str = "sequential", out_dir=None,
                    overrides=()) -> dict:
    """`hybrid-casadi calibrate`: fit a batch's parameters to a measured CSV; writes
    ``calibration.json``, ``calibrated.toml`` and ``table.md`` into ``out_dir`` when given."""
    from .batch import error_rows, load_batch, load_measured, table_markdown, table_one
    from .manifest import Manifest
    from .problem import build_problem

    manifest = Manifest(files=[batch_path, measured_path])
    batch = load_batch(batch_path, list(overrides))
    meas = load_measured(measured_path, len(batch.cases))
    problems, measured = [], []
    for case in batch.cases:
        problems.append(build_problem(copy.deepcopy(case.doc), str(batch.base_path)))
        row = meas[case.index]
        measured.append([row[c] for c in ("tube_tip_proxy_x", "tube_tip_proxy_y", "tube_tip_proxy_z",
                                          "tip_x", "tip_y", "tip_z")])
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
    result = calibrate_cases(problems, measured, names, model)
    tables = {}
    for when in ("before", "after"):
        recs = {k: r for k, r in enumerate(result["records"][when])}
        tables[when] = table_markdown(table_one(error_rows(batch, recs, meas)), model, batch)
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
