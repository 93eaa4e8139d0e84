"""Uncertainty of predictions: linear propagation of parameter standard deviations.

Given independent parameter standard deviations sigma_w (an ``--uncertainty`` TOML file), the
1-sigma covariance of an output y (the tip, the tube-tip proxy) is, to first order,

    Sigma_y = J diag(sigma_w^2) J^T,     J = dy/dw (`hybrid_casadi.sensitivity`)

(the delta method; e.g. JCGM 100:2008, "GUM", section 5.1.2). Its 1-sigma ellipsoid has the
semi-axes sqrt(eig Sigma_y). It holds while y(w) is close to linear over a few sigma: it
fails near a contact switch, a fold of the equilibrium (stability lost), and for sigmas large
enough that the chain's direction turns far (docs/sensitivity.md, where the Monte-Carlo check
is reported).

The file::

    # standard deviations, SI units (same names as `jacobian --wrt`)
    "tube.youngs_modulus" = 2.0e6        # Pa
    "tube.tendons.0.angle" = 0.02        # rad
    "magnet.position" = [0.001, 0.001, 0.001]   # m, per component (or one number for all three)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .params import Problem
from .validation import ProblemError


def load_uncertainty(path) -> dict[str, float]:
    """Read an ``--uncertainty`` TOML: names (as ``jacobian --wrt``) to standard deviations (SI)."""
    from .problem import read_toml

    raw = read_toml(Path(path))
    return parse_uncertainty(raw, str(path))


def parse_uncertainty(raw: dict, source: str = "uncertainty") -> dict[str, float]:
    out: dict[str, float] = {}
    for key, value in raw.items():
        if isinstance(value, dict):
            raise ProblemError(f"{source}: {key}: must be a number or a list of 3 (quote dotted keys)")
        values = value if isinstance(value, list) else [value]
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ProblemError(f"{source}: {key}: {v!r}: a standard deviation must be a finite number >= 0")
        if isinstance(value, list):
            if len(value) != 3:
                raise ProblemError(f"{source}: {key}: a list must have 3 components, got {len(value)}")
            for k, v in enumerate(value):
                out[f"{key}[{k}]"] = float(v)
        else:
            out[key] = float(value)
    if not out:
        raise ProblemError(f"{source}: no standard deviations given")
    return out


def _expand(problem: Problem, sigmas: dict[str, float]) -> tuple[list[str], np.ndarray]:
    """Scalar names and their sigmas (a vector key without [k] means each component)."""
    from .sensitivity import expand_names

    names, sig = [], []
    for key, s in sigmas.items():
        for n in expand_names(problem, [key]):
            names.append(n)
            sig.append(s)
    if len(set(names)) != len(names):
        raise ProblemError("uncertainty: a parameter is given more than once")
    return names, np.array(sig)


def propagate(problem: Problem, sigmas: dict[str, float], model: str = "sequential",
              jacobian: dict | None = None) -> dict:
    """The ``uncertainty`` object of a forward result: 1-sigma covariances (m^2) of the tip and
    the tube-tip proxy, their ellipsoid semi-axes (m, ascending) and axes (columns)."""
    from .sensitivity import jacobian_object

    names, sig = _expand(problem, sigmas)
    jac = jacobian if jacobian is not None else jacobian_object(problem, model, names)
    out = {"wrt": jac.get("wrt", []), "sigma": sig.tolist(), "units": {"covariance": "m^2", "semi_axes": "m"}}
    if not jac.get("matrix"):
        out["status"] = "failed"
        out["reason"] = jac.get("reason", "the forward solve failed")
        return out, jac
    J = np.asarray(jac["matrix"])
    rows = {"tip": slice(0, 3), "tube_tip_proxy": slice(6, 9)}
    for key, sl in rows.items():
        if J.shape[0] < sl.stop:
            out[key] = None
            continue
        cov = covariance(J[sl], sig)
        w, v = np.linalg.eigh(cov)
        out[key] = {"covariance": cov.tolist(), "semi_axes": np.sqrt(np.maximum(w, 0.0)).tolist(),
                    "axes": v.tolist(), "sigma_xyz": np.sqrt(np.diag(cov)).tolist()}
    out["status"] = "solved"
    return out, jac


def covariance(J: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """J diag(sigma^2) J^T."""
    Js = J * sigma
    return Js @ Js.T


def csv_columns(unc: dict | None) -> dict:
    """Columns for ``cases.csv``: ``tip_sigma_x/y/z``, ``tip_cov_xy/xz/yz`` (m, m^2) and the
    same for ``tube_tip_proxy``; empty when there is no result."""
    cols = {}
    for key in ("tip", "tube_tip_proxy"):
        part = (unc or {}).get(key) if unc else None
        names = [f"{key}_sigma_{a}" for a in "xyz"] + [f"{key}_cov_{a}" for a in ("xy", "xz", "yz")]
        if not part:
            cols.update(dict.fromkeys(names, None))
            continue
        c = np.asarray(part["covariance"])
        vals = [*np.sqrt(np.diag(c)), c[0, 1], c[0, 2], c[1, 2]]
        cols.update({n: float(v) for n, v in zip(names, vals, strict=True)})
    return cols


# ---------------------------------------------------------------------- Monte Carlo
def _mc_worker(problem, model, names, base_values, draws) -> list:
    """Solve a chunk of perturbed problems (one Dask task, or a loop in this process); each
    solve is warm from the process's previous one. Returns [tip, tube_tip_proxy] (m, 6 numbers;
    the proxy nan without extended balls) or None (failed) per draw."""
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from .sensitivity import with_parameters
    from .statics import result_object, solve_forward

    out = []
    for d in draws:
        pr = with_parameters(problem, dict(zip(names, base_values + d, strict=True)))
        fm, rep, p, nodes_s = solve_forward(pr, model, warm=True)
        if not rep.success:
            out.append(None)
            continue
        res = result_object(pr, model, fm, rep, p, nodes_s, 0.0)
        if res["status"] == "failed":
            out.append(None)
            continue
        proxy = res["balls"][pr.chain.inside_balls] if pr.has_chain and pr.chain.extended_balls else [math.nan] * 3
        out.append([*res["tip"], *proxy])
    return out


def monte_carlo(problem: Problem, sigmas: dict[str, float], model: str = "sequential", samples: int = 500,
                seed: int = 0, workers: int = 2, scheduler: str | None = "local", per_task: int = 10,
                engine=None) -> dict:
    """Sample the parameters (independent normals), solve each forward, and return the sample
    covariance of the tip and the tube-tip proxy (m^2) with its ellipsoid semi-axes (m).

    The samples run as Dask tasks (`hybrid_casadi.runs.DaskEngine`) of ``per_task`` samples
    each: ``scheduler="local"`` (the default) starts a ``distributed.LocalCluster`` of
    ``workers`` single-threaded worker processes listening on 127.0.0.1 only and stops it at
    the end; an address (``tcp://HOST:PORT``) uses an existing cluster; ``scheduler=None`` with
    ``workers=1`` runs them in this process (`SerialEngine`, the reference). ``engine``: an
    open `Engine` to use instead (left open). Within a worker process each solve is warm from
    that process's previous one. The draws depend only on ``seed``; results are put back in
    draw order (``values``: one row [tip, tube_tip_proxy] per draw, None when it failed).
    """
    from .runs.engines import make_engine
    from .sensitivity import value_of

    names, sig = _expand(problem, sigmas)
    base = np.array([value_of(problem, n) for n in names])
    draws = np.random.default_rng(seed).normal(size=(samples, len(names))) * sig
    per_task = max(1, int(per_task))
    tasks = [(f"mc-{i}", (problem, model, names, base, draws[i:i + per_task]))
             for i in range(0, samples, per_task)]
    own = engine is None
    if own:
        engine = make_engine(scheduler, workers) if scheduler is not None else make_engine(None, workers)
    try:
        described = engine.describe()
        parts = {}
        for key, part in engine.run(_mc_worker, tasks,
                                    on_error=lambda key, msg: [None] * len(tasks[int(key[3:]) // per_task][1][4])):
            parts[int(key[3:])] = part
    finally:
        if own:
            engine.close()
    ys = [y for i in sorted(parts) for y in parts[i]]
    ok = np.array([y for y in ys if y is not None], float).reshape(-1, 6)
    out = {"samples": samples, "solved": int(len(ok)), "seed": seed, "engine": described, "values": ys,
           "units": {"covariance": "m^2", "semi_axes": "m", "mean": "m"}}
    for key, sl in (("tip", slice(0, 3)), ("tube_tip_proxy", slice(3, 6))):
        if len(ok) < 2 or not np.all(np.isfinite(ok[:, sl])):
            out[key] = None
            continue
        cov = np.cov(ok[:, sl].T)
        w, v = np.linalg.eigh(cov)
        out[key] = {"covariance": cov.tolist(), "semi_axes": np.sqrt(np.maximum(w, 0)).tolist(),
                    "axes": v.tolist(), "mean": ok[:, sl].mean(0).tolist()}
    return out
