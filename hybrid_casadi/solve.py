"""Thin wrapper around a compiled IPOPT `nlpsol` with warm starts and a uniform report."""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}

WARM_MAX_ITER = 30
"""Iteration cap of a warm re-solve (forward statics). A warm start is worth having only when
it beats a cold solve, and a cold solve of the one NLP after its pre-solves takes about 25
iterations (the paper's 24 cases: median 25); a warm solve that needs more has failed at its
job, and the callers fall back to a cold start. (Was 100: a failed warm start then cost up to
100 iterations, 0.3-3.9 s, before the fallback.)"""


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
    opts = {
        "ipopt.tol": tol,
        "ipopt.acceptable_tol": max(1e3 * tol, 1e-8),
        "ipopt.constr_viol_tol": 1e-12,
        "ipopt.max_iter": max_iter,
        "ipopt.print_level": print_level,
        "ipopt.sb": "yes",
        "ipopt.linear_solver": "mumps",
        "ipopt.mu_strategy": "adaptive",
        "print_time": False,
        "error_on_fail": False,
    }
    if extra:
        opts.update(extra)
    return opts


class CompiledNLP:
    """An IPOPT solver built once for a structure; `solve` warm-starts from the last solution.

    The IPOPT solvers (and their derivative functions) are built on first use (`solver`,
    `warm_solver`): a model whose answer comes another way (the sequential model's tube and
    chain solves, `hybrid_casadi.statics`) never pays for them. `g_function` is always there.
    """

    def __init__(self, x, p, f, g, lbg, ubg, options: dict, warm_max_iter: int | None = WARM_MAX_ITER):
        t0 = time.perf_counter()
        self.nx, self.ng = x.numel(), g.numel()
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self._nlp = {"x": x, "p": p, "f": f, "g": g}
        self._options = options
        self._warm_max_iter = warm_max_iter
        self._solver = self._warm_solver = None
        self.g_function = ca.Function("g", [x, p], [g])
        self.build_seconds = time.perf_counter() - t0

    @property
    def solver(self):
        """The cold IPOPT solver (built on first use)."""
        if self._solver is None:
            t0 = time.perf_counter()
            options = dict(self._options)
            factory = options.pop("hess_lag_factory", None)  # a Hessian function built only now
            if factory is not None:
                options["hess_lag"] = factory()
            self._solver = ca.nlpsol("solver", "ipopt", self._nlp, options)
            self.build_seconds += time.perf_counter() - t0
        return self._solver

    @property
    def warm_solver(self):
        """The warm-start IPOPT solver (built on first use; shares the cold one's derivatives)."""
        if self._warm_solver is None:
            cold = self.solver
            t0 = time.perf_counter()
            warm = dict(self._options)
            warm.pop("hess_lag_factory", None)
            # the warm solver shares the derivative functions of the first (no second derivation)
            warm.update({"grad_f": cold.get_function("nlp_grad_f"), "jac_g": cold.get_function("nlp_jac_g"),
                         "hess_lag": cold.get_function("nlp_hess_l")})
            # forward statics: a warm start that needs more than WARM_MAX_ITER iterations has
            # failed and the callers fall back to a cold start (None keeps the cold solver's limit)
            if self._warm_max_iter is not None:
                warm["ipopt.max_iter"] = min(int(self._options.get("ipopt.max_iter", 500)), self._warm_max_iter)
            warm.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                         "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-7,
                         "ipopt.warm_start_slack_bound_push": 1e-9})
            self._warm_solver = ca.nlpsol("solver_warm", "ipopt", self._nlp, warm)
            self.build_seconds += time.perf_counter() - t0
        return self._warm_solver

    def solve(self, x0, p, lbx=None, ubx=None, lam_g0=None, lam_x0=None) -> SolveReport:
        args = {"x0": x0, "p": p, "lbg": self.lbg, "ubg": self.ubg}
        if lbx is not None:
            args["lbx"], args["ubx"] = lbx, ubx
        solver = self.solver
        if lam_g0 is not None:
            args["lam_g0"] = lam_g0
            args["lam_x0"] = lam_x0 if lam_x0 is not None else np.zeros(self.nx)
            solver = self.warm_solver
        t0 = time.perf_counter()
        sol = solver(**args)
        seconds = time.perf_counter() - t0
        stats = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        viol = np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0)
        if lbx is not None:
            viol_x = np.maximum(np.asarray(lbx) - x, 0) + np.maximum(x - np.asarray(ubx), 0)
            viol = np.concatenate([viol, viol_x])
        return SolveReport(
            x=x,
            lam_g=np.asarray(sol["lam_g"]).ravel(),
            lam_x=np.asarray(sol["lam_x"]).ravel(),
            f=float(sol["f"]),
            success=stats["return_status"] in SUCCESS,
            status=stats["return_status"],
            iterations=int(stats.get("iter_count", -1)),
            seconds=seconds,
            max_violation=float(viol.max()) if viol.size else 0.0,
        )
