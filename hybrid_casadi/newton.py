"""Newton's method on the KKT conditions of an NLP with its active set held fixed: the fast
path of warm re-solves (`CompiledNLP.solve`, ``fast=True``).

Near a known KKT point (x, lambda) of min f(x; p) s.t. lbg <= g(x; p) <= ubg whose active set
A does not change, the solution for a nearby p is the root of the square system

    F(x, lambda; p) = [ grad_x f + J^T lambda ;
                        a_i (g_i - b_i) - (1 - a_i) lambda_i ]  = 0,

a_i = 1 for an equality or active row (b_i its bound), a_i = 0 for an inactive inequality
(lambda_i = 0): the KKT conditions with the active rows as equalities (Nocedal & Wright 2006,
section 12.3). Newton's method on F converges quadratically from a close start; each step is
one factorisation of dF/d(x, lambda). Two implementations:

* `KKTNewton` (dense, NLPs up to `MAX_SIZE` variables + rows: the sequential model's chain
  NLP, 42 unknowns and 61 rows for the paper's robot, 0.1 ms a step);
* `SparseKKTNewton` (the tube's collocation and the coupled model: 1100-1200 KKT unknowns):
  the solver's own Hessian and constraint Jacobian, the KKT matrix of the held rows in a
  reverse Cuthill-McKee order (banded along the tube, the chain's block at its end, built
  once per active set) factorised by SuperLU without further ordering, the factorisation
  reused within a solve for chord steps while each step cuts the residual a hundredfold (a general sparse LU with
  its own ordering was no faster than IPOPT's warm start, docs/performance.md).

A Newton root is accepted only if it is a KKT point of the NLP with the same active set:
residual below `RESIDUAL_TOL`, every inactive inequality within its bounds, every active
one's multiplier of the sign of its bound (CasADi's convention: lambda <= 0 on a lower
bound, >= 0 on an upper one), at most `MAX_STEPS` steps. Otherwise the caller falls back to
IPOPT. Second-order conditions are not part of this check: the forward statics judges every
equilibrium's stability afterwards (`hybrid_casadi.statics.ForwardModel.judge`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .stability import single_thread

MAX_SIZE = 400
"""Largest KKT system (variables + rows) the dense fast path is built for."""
MAX_STEPS = 8
RESIDUAL_TOL = 1e-12
"""Largest |F| entry of an accepted root (the NLPs here are scaled to O(1) energies)."""
FEASIBILITY_TOL = 1e-12
ACTIVE_LAMBDA = 1e-10
"""An inequality of the warm start with |lambda| above this is held active."""
CHORD_RATIO = 0.01
"""`SparseKKTNewton` keeps a solve's factorisation (a chord step) while each step cuts the
residual at least this much; a fresh factorisation converges quadratically (at 0.1, chord
steps were seen creeping at about 0.07 a step)."""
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


class SparseKKTNewton:
    """The sparse Newton fast path of one `CompiledNLP` whose inequalities are all of the form
    g >= lbg (the forward statics' contacts): the solver's own derivative functions evaluated
    in place, the held rows' KKT matrix [[H, J_A^T], [J_A, 0]] in a reverse Cuthill-McKee
    order built once per active set, a solve's factorisation reused for its chord steps."""

    def __init__(self, nlp):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import reverse_cuthill_mckee

        self._sp, self._rcm = sp, reverse_cuthill_mckee
        solver = nlp.solver
        self.lbg = nlp.lbg
        self.ineq = np.flatnonzero(nlp.lbg != nlp.ubg)
        self.usable = bool(np.all(np.isinf(nlp.ubg[self.ineq]))) if self.ineq.size else True
        self.eq = np.flatnonzero(nlp.lbg == nlp.ubg)
        hess, jac, grad = (solver.get_function(n) for n in ("nlp_hess_l", "nlp_jac_g", "nlp_grad_f"))
        nx, ng = nlp.nx, nlp.ng
        self.nx, self.ng = nx, ng
        hs, js = hess.sparsity_out(0), jac.sparsity_out(1)
        h_col, h_row = (np.asarray(a) for a in hs.get_ccs())
        self.j_col, self.j_row = (np.asarray(a) for a in js.get_ccs())
        self.h_nz, self.j_nz = np.zeros(hs.nnz()), np.zeros(js.nnz())
        self.g, self.grad_f, self.f = np.zeros(ng), np.zeros(nx), np.zeros(1)
        self.x_in, self.p_in, self.lam_in = np.zeros(nx), np.zeros(hess.nnz_in(1)), np.zeros(ng)
        self._one = np.ones(1)
        self._h_buf, self._h_eval = hess.buffer()
        for i, a in enumerate((self.x_in, self.p_in, self._one, self.lam_in)):
            self._h_buf.set_arg(i, memoryview(a))
        self._h_buf.set_res(0, memoryview(self.h_nz))
        self._j_buf, self._j_eval = jac.buffer()
        self._g_buf, self._g_eval = grad.buffer()
        for buf in (self._j_buf, self._g_buf):
            buf.set_arg(0, memoryview(self.x_in))
            buf.set_arg(1, memoryview(self.p_in))
        self._j_buf.set_res(0, memoryview(self.g))
        self._j_buf.set_res(1, memoryview(self.j_nz))
        self._g_buf.set_res(0, memoryview(self.f))
        self._g_buf.set_res(1, memoryview(self.grad_f))
        self.h_rc = (h_row, np.repeat(np.arange(nx), np.diff(h_col)))
        self.j_rc = (self.j_row, np.repeat(np.arange(nx), np.diff(self.j_col)))
        self.layouts: dict = {}
        self.lu = None  # (active-set key, SuperLU, permutation) of the current solve

    def _residual_parts(self, x, p):
        """g, grad f, f and the constraint Jacobian J (CSC) at (x, p)."""
        self.x_in[:] = x
        self.p_in[:] = p
        self._j_eval()
        self._g_eval()
        J = self._sp.csc_matrix((self.j_nz, self.j_row, self.j_col), shape=(self.ng, self.nx))
        return self.g.copy(), self.grad_f.copy(), float(self.f[0]), J

    def _layout(self, held: np.ndarray) -> tuple:
        """(permutation, gather map, CSC indices, indptr) of the held rows' KKT matrix."""
        key = held.tobytes()
        if key not in self.layouts:
            sp, nx = self._sp, self.nx
            where = -np.ones(self.ng, dtype=int)
            where[held] = np.arange(held.size)
            hr, hc = self.h_rc
            off = hr != hc
            jr, jc = self.j_rc
            sel = where[jr] >= 0
            nh = hr.size
            src_h, src_j = np.arange(nh), nh + np.flatnonzero(sel)
            rows = np.concatenate([hr, hc[off], nx + where[jr[sel]], jc[sel]])
            cols = np.concatenate([hc, hr[off], jc[sel], nx + where[jr[sel]]])
            data = np.concatenate([src_h, src_h[off], src_j, src_j]).astype(float) + 1.0
            n = nx + held.size
            K = sp.csc_matrix((data, (rows, cols)), shape=(n, n))
            perm = self._rcm(K.tocsr(), symmetric_mode=True)
            Kp = K[perm][:, perm].tocsc()
            Kp.sort_indices()
            self.layouts[key] = (perm, Kp.data.astype(np.int64) - 1, Kp.indices.copy(), Kp.indptr.copy())
        return self.layouts[key]

    def _factorise(self, x, p, lam, held: np.ndarray) -> None:
        import scipy.sparse.linalg as spla

        perm, gather, indices, indptr = self._layout(held)
        self.x_in[:] = x
        self.p_in[:] = p
        self.lam_in[:] = lam
        self._h_eval()
        self._j_eval()
        src = np.concatenate([self.h_nz, self.j_nz])
        n = self.nx + held.size
        K = self._sp.csc_matrix((src[gather], indices, indptr), shape=(n, n))
        self.lu = (held.tobytes(), spla.splu(K, permc_spec="NATURAL"), perm)

    def solve(self, x0, lam0, p, tol: float = RESIDUAL_TOL, max_steps: int = 10):
        """Newton from (x0, lam0) at p with lam0's active set (every equality row, and the
        inequality rows with lambda < 0: closed contacts g >= lbg; the others get lambda = 0).
        Returns (x, lam_g, f, steps, residual) for an accepted root (open rows feasible, closed
        ones pushing), or None (no convergence, or the active set changed)."""
        if not self.usable:
            return None
        with single_thread():
            return self._solve(np.array(x0, float), np.array(lam0, float), np.asarray(p, float), tol, max_steps)

    def _solve(self, x, lam, p, tol, max_steps):
        # no factorisation carried over from an earlier call: the root depends on (x0, lam0, p)
        # alone, to the last bit (a batch's files must not depend on the order of its cases)
        self.lu = None
        closed = self.ineq[lam[self.ineq] < -ACTIVE_LAMBDA]
        opened = np.setdiff1d(self.ineq, closed)
        lam[opened] = 0.0
        held = np.sort(np.concatenate([self.eq, closed])).astype(int)
        key = held.tobytes()
        nx = self.nx
        last, fresh = math.inf, False
        for step_count in range(max_steps + 1):
            g, grad_f, f, J = self._residual_parts(x, p)
            F = np.concatenate([grad_f + J.T @ lam, g[held] - self.lbg[held]])
            r = float(np.max(np.abs(F)))
            if not math.isfinite(r):
                return None
            if r <= tol:
                if np.any(g[opened] < self.lbg[opened] - FEASIBILITY_TOL) or np.any(lam[closed] > 0.0):
                    return None  # a contact opens or closes: the active set changed
                return x, lam, f, step_count, r
            if step_count == max_steps or (fresh and r > 0.5 * last):
                return None  # not converging even with a fresh factorisation
            if self.lu is None or self.lu[0] != key or r > CHORD_RATIO * last:
                try:
                    self._factorise(x, p, lam, held)
                except RuntimeError:
                    self.lu = None
                    return None
                fresh = True
            else:
                fresh = False
            last = r
            _, lu, perm = self.lu
            step = np.empty(nx + held.size)
            step[perm] = lu.solve(-F[perm])
            x = x + step[:nx]
            lam[held] += step[nx:]
        return None  # pragma: no cover - the loop returns
