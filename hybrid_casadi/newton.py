"""Newton's method on the KKT conditions of a small NLP with its active set held fixed: the
fast path of warm re-solves (`CompiledNLP.solve`, ``fast=True``).

Near a known KKT point (x, lambda) of min f(x; p) s.t. lbg <= g(x; p) <= ubg whose active set
A does not change, the solution for a nearby p is the root of the square system

    F(x, lambda; p) = [ grad_x f + J^T lambda ;
                        a_i (g_i - b_i) - (1 - a_i) lambda_i ]  = 0,

a_i = 1 for an equality or active row (b_i its bound), a_i = 0 for an inactive inequality
(lambda_i = 0): the KKT conditions with the active rows as equalities (Nocedal & Wright 2006,
section 12.3). Newton's method on F converges quadratically from a close start; each step is
one dense factorisation of dF/d(x, lambda), which is cheap only for small NLPs (the chain's
NLP of the sequential model: 42 unknowns and 61 rows for the paper's robot, 0.1 ms a step).
For the tube's collocation (1080 KKT unknowns) the measured sparse variants were no faster
than IPOPT's own warm start (docs/performance.md), so large NLPs do not use this path.

A Newton root is accepted only if it is a KKT point of the NLP with the same active set:
residual below `RESIDUAL_TOL`, every inactive inequality within its bounds, every active
one's multiplier of the sign of its bound (CasADi's convention: lambda <= 0 on a lower
bound, >= 0 on an upper one), at most `MAX_STEPS` steps. Otherwise the caller falls back to
IPOPT. Second-order conditions are not part of this check: the forward statics judges every
equilibrium's stability afterwards (`hybrid_casadi.statics.ForwardModel.judge`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .stability import single_thread

MAX_SIZE = 400
"""Largest KKT system (variables + rows) the dense fast path is built for."""
MAX_STEPS = 8
RESIDUAL_TOL = 1e-13
"""Largest |F| entry of an accepted root (the NLPs here are scaled to O(1) energies)."""
FEASIBILITY_TOL = 1e-12
ACTIVE_LAMBDA = 1e-10
"""An inequality of the warm start with |lambda| above this is held active."""
STATUS = "Newton_Converged"
"""`SolveReport.status` of a fast-path solve (counts as success)."""


class KKTNewton:
    """The dense Newton fast path of one NLP (x, p, f, g, lbg, ubg), built once.

    Examples
    --------
    >>> import casadi as ca, numpy as np
    >>> x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    >>> newton = KKTNewton(x, p, ca.sumsqr(x - p), x[0] + x[1], np.array([1.0]), np.array([np.inf]))
    >>> x, lam, f, steps, res = newton.solve(np.array([0.6, 0.6]), np.array([0.0]), 2.0)
    >>> np.round(x, 12).tolist(), steps              # x0 + x1 >= 1 stays inactive at p = 2
    ([2.0, 2.0], 1)
    >>> newton.solve(np.array([0.5, 0.5]), np.array([-0.2]), 0.9)   # held active, it would pull
    >>> x, lam, f, steps, res = newton.solve(np.array([0.5, 0.5]), np.array([-0.2]), 0.3)
    >>> np.round(x, 12).tolist(), round(float(lam[0]), 12)  # active at p = 0.3: x = 1/2, lambda = -0.4
    ([0.5, 0.5], -0.4)
    """

    def __init__(self, x, p, f, g, lbg, ubg):
        self.nx, self.ng = x.numel(), g.numel()
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self.equality = self.lbg == self.ubg
        lam = ca.SX.sym("lam", self.ng)
        active = ca.SX.sym("active", self.ng)
        bound = ca.SX.sym("bound", self.ng)
        residual = ca.vertcat(ca.gradient(f + ca.dot(lam, g), x), active * (g - bound) - (1 - active) * lam)
        z = ca.vertcat(x, lam)
        self._fk = ca.Function("kkt_newton", [z, p, active, bound],
                               [residual, ca.densify(ca.jacobian(residual, z)), g, f])
        # evaluation straight into numpy buffers (no DM conversions: 0.35 ms a step)
        nz, npar = z.numel(), p.numel()
        self._in = [np.zeros(nz), np.zeros(npar), np.zeros(self.ng), np.zeros(self.ng)]
        self._out = [np.zeros(nz), np.zeros(nz * nz), np.zeros(self.ng), np.zeros(1)]
        self._buf, self._eval = self._fk.buffer()
        for i, arr in enumerate(self._in):
            self._buf.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._out):
            self._buf.set_res(i, memoryview(arr))
        self._nz = nz

    def solve(self, x0, lam0, p):
        """Newton from (x0, lam0) at parameters p with the active set of lam0; returns
        (x, lam_g, f, steps, residual) for an accepted root, or None (the caller falls back).
        LAPACK runs on one thread (a 100 x 100 solve: 0.1 ms; multithreaded on a loaded
        machine, 25 ms)."""
        with single_thread():
            return self._solve(x0, lam0, p)

    def _solve(self, x0, lam0, p):
        x0, lam0 = np.asarray(x0, float), np.asarray(lam0, float)
        upper = lam0 > ACTIVE_LAMBDA
        active = self.equality | (np.abs(lam0) > ACTIVE_LAMBDA)
        bound = np.where(upper, self.ubg, self.lbg)
        bound = np.where(np.isfinite(bound), bound, 0.0)
        a = active.astype(float)
        z = np.concatenate([x0, np.where(active, lam0, 0.0)])
        res = np.inf
        self._in[1][:] = np.asarray(p, float).ravel()
        self._in[2][:], self._in[3][:] = a, bound
        r, g = self._out[0], self._out[2]
        for step in range(MAX_STEPS + 1):
            self._in[0][:] = z
            self._eval()
            res = float(np.abs(r).max()) if r.size else 0.0
            if not np.isfinite(res):
                return None
            if res <= RESIDUAL_TOL:
                break
            if step == MAX_STEPS:
                return None
            try:  # the Jacobian, column-major
                z = z - np.linalg.solve(self._out[1].reshape(self._nz, self._nz, order="F"), r)
            except np.linalg.LinAlgError:
                return None
        x, lam = z[:self.nx].copy(), z[self.nx:].copy()
        free = ~active
        if np.any(g[free] < self.lbg[free] - FEASIBILITY_TOL) or np.any(g[free] > self.ubg[free] + FEASIBILITY_TOL):
            return None  # an inactive inequality crossed its bound: the active set changed
        held = active & ~self.equality
        lower = held & ~upper
        if np.any(lam[lower] > ACTIVE_LAMBDA) or np.any(lam[held & upper] < -ACTIVE_LAMBDA):
            return None  # a held contact pulls: it opens, the active set changed
        return x, lam, float(self._out[3][0]), step, res
