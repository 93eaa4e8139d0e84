"""Thin wrapper around a compiled IPOPT `nlpsol` with warm starts and a uniform report."""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import interrupts
from .newton import MAX_SIZE, STATUS, KKTNewton, SparseKKTNewton

SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level", STATUS}

WARM_MAX_ITER = 30
"""Iteration cap of a warm re-solve (forward statics). A warm start is worth having only when
it beats a cold solve, and a cold solve of the one NLP after its pre-solves takes about 25
iterations (the paper's 24 cases: median 25); a warm solve that needs more has failed at its
job, and the callers fall back to a cold start. (Was 100: a failed warm start then cost up to
100 iterations, 0.3-3.9 s, before the fallback.)"""
WARM_MIN_REFINEMENT_STEPS = 0
"""IPOPT's ``min_refinement_steps`` in the capped warm solvers (IPOPT's default 1: every
search direction gets at least one step of iterative refinement). With 0 a step is refined
only when its residual is not already small (IPOPT's ``residual_ratio_max``). The 27 warm IK
steps of a 24-direction circle (sequential, exact field, 10 intervals), replayed five times
interleaved on a loaded machine: 0.92x the time, the same 244 iterations, the solutions the
same to 8e-14 (2026-12-21, docs/performance.md). Not in the uncapped warm solver, the second
stage of a cold IK solve and the release of a held magnet: there it changed which of the 12
coupled placed-magnet round trips of tests/test_ik.py were met (11 of 12; a long path from a
far start is chaotic in such changes)."""


@dataclass
class SolveReport:
    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    f: float
    success: bool
    status: str
    iterations: int
    seconds: float
    max_violation: float

    stable: bool | None = None
    """Strict local minimum (`hybrid_casadi.statics.ForwardModel.judge`); None: not judged."""

    @property
    def min_eig(self) -> float:
        """Smallest eigenvalue of the reduced Hessian relative to the largest (a diagnostic;
        computed on first access when the judge left it pending)."""
        value = self.__dict__.get("_min_eig", float("nan"))
        if callable(value):
            value = self.__dict__["_min_eig"] = float(value())
        return value

    @min_eig.setter
    def min_eig(self, value) -> None:
        """A number, or a callable computing it when first read."""
        self.__dict__["_min_eig"] = value

    def as_dict(self) -> dict:
        return {"status": self.status, "iterations": int(self.iterations),
                "seconds": float(self.seconds), "max_violation": float(self.max_violation)}


def ipopt_options(tol: float = 1e-10, max_iter: int = 500, print_level: int = 0, extra=None) -> dict:
    """IPOPT's options for every NLP of the package (CasADi `nlpsol` option names).

    ``show_eval_warnings`` follows the print level: IPOPT recovers from a NaN at a trial point
    by cutting the step, and CasADi's warning for each such evaluation would otherwise fill
    a long run's stderr; with a raised print level (``-v``, ``solver.print_level``) they show.
    """
    opts = {
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": max(1e3 * tol, 1e-8),
        "ipopt.constr_viol_tol": 1e-12,
        "ipopt.max_iter": max_iter,
        "ipopt.sb": "yes",
        "ipopt.linear_solver": "mumps",
        "ipopt.mu_strategy": "adaptive",
        "print_time": False,
        "error_on_fail": False,
        **print_level_options(print_level),
    }
    if extra:
        opts.update(extra)
    return opts


def print_level_options(level: int) -> dict:
    """IPOPT's print level and CasADi's evaluation warnings, which follow it (`ipopt_options`)."""
    return {"ipopt.print_level": int(level), "show_eval_warnings": int(level) > 0}


_PRINT_LEVEL = [0]


@contextlib.contextmanager
def ipopt_print_level(level: int) -> Iterator[None]:
    """IPOPT's `print_level` (0..12, `solver.print_level`) for the solves inside the block.

    IPOPT's output goes to stderr, so stdout stays the result (``--json`` parses)."""
    _PRINT_LEVEL.append(int(level))
    try:
        yield
    finally:
        _PRINT_LEVEL.pop()


def hessian_without_rows(x, p, f, g, rows, name: str = "nlp_hess_l") -> ca.Function:
    """IPOPT's ``hess_lag`` without the second derivatives of the rows ``rows`` of ``g``:
    (x, p, sigma, lambda) -> triu(sigma grad^2 f + sum over the other rows i of lambda_i
    grad^2 g_i). The KKT conditions do not involve the Hessian, so the points IPOPT accepts
    are those of the exact one; only its steps change."""
    sigma = type(x).sym("lam_f")
    lam = type(x).sym("lam_g", g.numel())
    keep = [int(i) for i in np.setdiff1d(np.arange(g.numel()), np.asarray(rows, dtype=int))]
    lag = sigma * f + ca.dot(lam[keep], g[keep])
    hess = ca.triu(ca.hessian(lag, x)[0])
    return ca.Function(name, [x, p, sigma, lam], [hess], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


class CompiledNLP:
    """An IPOPT solver built once for a structure; `solve` warm-starts from the last solution.

    The IPOPT solvers (and their derivative functions) are built on first use (`solver`,
    `warm_solver`): a model whose answer comes another way (the sequential model's tube and
    chain solves, `hybrid_casadi.statics`) never pays for them. `g_function` is always there.
    With ``fast`` (NLPs with an exact Hessian, solved without variable bounds) a capped warm
    solve first tries Newton's method on the KKT conditions with the start's active set
    (`hybrid_casadi.newton`: dense up to `newton.MAX_SIZE` unknowns, else sparse), and calls
    IPOPT only when that root is not accepted.

    ``lean_rows`` (indices of rows of ``g``): the capped warm solver's Lagrangian Hessian
    leaves out those rows' second derivatives, sigma grad^2 f + sum over the other rows
    lambda_i grad^2 g_i (`lean_hessian`); the KKT conditions, and so the points IPOPT accepts,
    are the same as with the exact Hessian. Used by the inverse kinematics, whose chain
    equilibrium rows carry the external field's third derivatives (`hybrid_casadi.ik.IKModel`).

    ``idle`` (indices of entries of ``x`` that are in neither ``f`` nor ``g``): left out of
    IPOPT's problem; `solve` still takes and returns full vectors (the idle entries 0). The
    fitted-tube IK's stage unknowns (`hybrid_casadi.tube_fit`).
    """

    def __init__(self, x, p, f, g, lbg, ubg, options: dict, warm_max_iter: int | None = WARM_MAX_ITER,
                 fast: bool = False, lean_rows=None, idle=None):
        t0 = time.perf_counter()
        self.nx, self.ng = x.numel(), g.numel()
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        # ``idle``: entries of x in neither f nor g, left out of IPOPT's problem (`solve` takes
        # and returns full vectors, the idle entries 0)
        self._solved = None
        x_solved = x
        if idle is not None and len(idle):
            if fast:
                raise ValueError("CompiledNLP: idle variables with the Newton fast path")
            self._solved = np.setdiff1d(np.arange(self.nx), np.asarray(idle, dtype=int))
            x_solved = x[self._solved.tolist()]
            if ca.depends_on(ca.vertcat(f, g), x[np.asarray(idle, dtype=int).tolist()]):
                raise ValueError("CompiledNLP: an idle variable appears in the objective or the rows")
        self._nlp = {"x": x_solved, "p": p, "f": f, "g": g}
        self._options = options
        self._warm_max_iter = warm_max_iter
        self._built: dict = {}  # (kind, print level) -> IPOPT solver; kind cold / warm / warm_exact / warm_full
        self.g_function = ca.Function("g", [x, p], [g])
        self.fast = bool(fast)
        self._newton: KKTNewton | SparseKKTNewton | None = None
        self.lean_rows = None if lean_rows is None else np.asarray(lean_rows, dtype=int)
        self.build_seconds = time.perf_counter() - t0

    def _kind_options(self, kind: str, max_iter: int | None = None) -> dict:
        """IPOPT options of the cold solver, the warm one (stops after `WARM_MAX_ITER`; with
        `lean_rows` its Hessian is `lean_hessian`), the capped warm one with the exact Hessian
        (``warm_exact``) or the uncapped warm one; the warm ones, and a solver with its own
        iteration limit ``max_iter``, share the cold solver's derivative functions."""
        options = dict(self._options)
        factory = options.pop("hess_lag_factory", None)  # a Hessian function built only when needed
        if kind == "cold" and max_iter is None:
            if factory is not None:
                options["hess_lag"] = factory()
            return options
        cold = self.solver
        options.update({"grad_f": cold.get_function("nlp_grad_f"), "jac_g": cold.get_function("nlp_jac_g"),
                        "hess_lag": cold.get_function("nlp_hess_l")})
        if kind == "cold":
            options["ipopt.max_iter"] = int(max_iter)
            return options
        options.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                        "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-7,
                        "ipopt.warm_start_slack_bound_push": 1e-9})
        if kind in ("warm", "warm_exact"):  # the capped ones: no forced iterative refinement
            options["ipopt.min_refinement_steps"] = WARM_MIN_REFINEMENT_STEPS
        # forward statics: a warm start that needs more than WARM_MAX_ITER iterations has failed
        # and the callers fall back to a cold start (None keeps the cold solver's limit)
        if kind in ("warm", "warm_exact") and self._warm_max_iter is not None:
            options["ipopt.max_iter"] = min(int(self._options.get("ipopt.max_iter", 500)), self._warm_max_iter)
        if kind == "warm" and self.lean_rows is not None:
            options["hess_lag"] = self.lean_hessian()
        if max_iter is not None:
            options["ipopt.max_iter"] = int(max_iter)
        return options

    def lean_hessian(self) -> ca.Function:
        """The Lagrangian Hessian without the second derivatives of the rows `lean_rows`
        (`hessian_without_rows`; a Gauss-Newton-type approximation in those rows: at a
        solution where their multipliers vanish it is the exact Hessian)."""
        d = self._nlp
        return hessian_without_rows(d["x"], d["p"], d["f"], d["g"], self.lean_rows, "nlp_hess_l_lean")

    def _get(self, kind: str, level: int | None = None, max_iter: int | None = None):
        """The solver of a kind at an IPOPT print level (None: the options' own) and iteration
        limit (None: the kind's own), built once."""
        if kind == "warm_full" and self._warm_max_iter is None:
            kind = "warm"  # the warm solver already keeps the full limit
        key = (kind, level) if max_iter is None else (kind, level, int(max_iter))
        if key not in self._built:
            t0 = time.perf_counter()
            options = self._kind_options(kind, max_iter)
            if level is not None:
                options.update(print_level_options(level))
            name = ("solver" if kind == "cold" else f"solver_{kind}") + ("" if max_iter is None else f"_{max_iter}")
            self._built[key] = ca.nlpsol(name if level is None else f"{name}_{level}", "ipopt", self._nlp, options)
            self.build_seconds += time.perf_counter() - t0
        return self._built[key]

    @property
    def solver(self):
        """The cold IPOPT solver (built on first use)."""
        return self._get("cold")

    @property
    def warm_solver(self):
        """The warm-start IPOPT solver (built on first use; stops after `WARM_MAX_ITER`)."""
        return self._get("warm")

    def solve(self, x0, p, lbx=None, ubx=None, lam_g0=None, lam_x0=None, capped: bool = True,
              fast: bool = True, max_iter: int | None = None, lean: bool = True) -> SolveReport:
        """Solve from ``x0``; with multipliers ``lam_g0`` (and ``lam_x0``) a warm start, which
        stops after `WARM_MAX_ITER` iterations unless ``capped=False`` (a start that is part of
        a cold solve sequence, e.g. after a pre-solve, keeps the full limit), and tries the
        Newton fast path first when the NLP has one (``fast=False``: IPOPT only). ``max_iter``
        sets this solve's iteration limit instead (a solver of its own, built once, sharing
        the derivative functions). ``lean=False``: a capped warm solve with the exact Hessian
        even where the NLP has `lean_rows`."""
        k = self._solved
        if k is not None:  # the solved entries only
            x0 = np.asarray(x0, float)[k]
            if lbx is not None:
                lbx, ubx = np.asarray(lbx, float)[k], np.asarray(ubx, float)[k]
            if lam_x0 is not None:
                lam_x0 = np.asarray(lam_x0, float)[k]
        args = {"x0": x0, "p": p, "lbg": self.lbg, "ubg": self.ubg}
        if lbx is not None:
            args["lbx"], args["ubx"] = lbx, ubx
        kind = "cold"
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
            args["lam_x0"] = lam_x0 if lam_x0 is not None else np.zeros(len(x0) if k is not None else self.nx)
            kind = ("warm" if lean or self.lean_rows is None else "warm_exact") if capped else "warm_full"
        if kind == "warm" and self.fast and fast and lbx is None:
            rep = self._newton_solve(x0, p, lam_g0)
            if rep is not None:
                return rep
        level = _PRINT_LEVEL[-1]
        own = int(self._options.get("ipopt.print_level", 0))
        solver = self._get(kind, None if level == own else level, max_iter)
        t0 = time.perf_counter()
        if level > 0:
            with contextlib.redirect_stdout(sys.stderr):
                sol = solver(**args)
        else:
            sol = solver(**args)
        seconds = time.perf_counter() - t0
        interrupts.check()  # CasADi swallows a KeyboardInterrupt raised inside IPOPT
        stats = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        viol = np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0)
        if lbx is not None:
            viol_x = np.maximum(np.asarray(lbx) - x, 0) + np.maximum(x - np.asarray(ubx), 0)
            viol = np.concatenate([viol, viol_x])
        lam_x = np.asarray(sol["lam_x"]).ravel()
        if k is not None:
            x, lam_x = self._full(x), self._full(lam_x)
        return SolveReport(
            x=x,
            lam_g=np.asarray(sol["lam_g"]).ravel(),
            lam_x=lam_x,
            f=float(sol["f"]),
            success=stats["return_status"] in SUCCESS,
            status=stats["return_status"],
            iterations=int(stats.get("iter_count", -1)),
            seconds=seconds,
            max_violation=float(viol.max()) if viol.size else 0.0,
        )

    def _full(self, solved) -> np.ndarray:
        """A vector over the solved entries as a full one (idle entries 0)."""
        out = np.zeros(self.nx)
        out[self._solved] = solved
        return out

    def newton_root(self, x0, p, lam_g0):
        """Newton's method on the KKT conditions from (x0, lam_g0) with its active set
        (`hybrid_casadi.newton`; built on first use): (x, lam_g, f, steps, residual) of an
        accepted root, or None."""
        return self._newton_engine().solve(x0, lam_g0, p)

    def _newton_engine(self) -> KKTNewton | SparseKKTNewton:
        if self._newton is None:
            t0 = time.perf_counter()
            d = self._nlp
            self._newton = (KKTNewton(d["x"], d["p"], d["f"], d["g"], self.lbg, self.ubg)
                            if self.nx + self.ng <= MAX_SIZE else SparseKKTNewton(self))
            self.build_seconds += time.perf_counter() - t0
        return self._newton

    def _newton_solve(self, x0, p, lam_g0) -> SolveReport | None:
        """The fast path of a warm solve (`newton_root`) as a report; None when not accepted."""
        self._newton_engine()  # built first: the build is not the solve's time
        t0 = time.perf_counter()
        out = self.newton_root(x0, p, lam_g0)
        if out is None:
            return None
        x, lam, f, steps, residual = out
        g = np.asarray(self.g_function(x, p)).ravel()
        viol = np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0)
        rep = SolveReport(x=x, lam_g=lam, lam_x=np.zeros(self.nx), f=f, success=True, status=STATUS,
                          iterations=int(steps), seconds=time.perf_counter() - t0,
                          max_violation=float(viol.max()) if viol.size else 0.0)
        rep.kkt_residual = residual
        return rep
