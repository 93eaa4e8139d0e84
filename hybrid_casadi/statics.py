"""Forward statics: build (once per structure), warm-start and solve the NLP of `nlp.py`,
and turn the solution into the `forward` object of docs/interface.md."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from .accuracy import tip_error_estimate
from .nlp import HybridStructure, Mechanics, chain_parameters, structure_for
from .outputs import complete_forward, internal_loads
from .packing import Pack
from .params import Problem
from .rotations import quat_to_rot_np
from .solve import CompiledNLP, SolveReport, hessian_without_rows, ipopt_options, ipopt_print_level
from .stability import (
    StageLayout,
    StructuredTest,
    Undecided,
    dense_reduced_min_eig,
    reduced_hessian_min_eig,
    single_thread,
    sparse_min_eig,
)
from .tube import constant_strain_guess, tube_parameters

_CACHE: dict = {}
# the largest interval count automatic refinement doubles solver.nodes to (docs/accuracy.md)
MAX_REFINED_NODES = 320
# the chain pre-solve converges most reliably with a monotone barrier from mu = 1e-3
# (measured over the paper's cases: 22-38 iterations, against up to 419 adaptive)
_CHAIN_IPOPT = {"ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-3}
# the chain's small NLP is the sequential model's answer (`ForwardModel.sequential_report`):
# its energy is normalised by the tube's EI / L, so a weak chain (gravity only: m g d ~ 4e-6 J
# against 0.03 J) needs a tighter tolerance for its angles (1e-12: ~1e-8 rad) than the one NLP
CHAIN_TOL = 1e-12


class ForwardModel:
    """A compiled forward-statics NLP for one `HybridStructure` (see `nlp` for the models)."""

    def __init__(self, structure: HybridStructure, tol: float = 1e-10, max_iter: int = 500):
        self.structure = st = structure
        self.key = (structure, tol, max_iter)
        t0 = time.perf_counter()
        var, par = Pack("x"), Pack("p")
        mech = Mechanics(st, var, par)
        self.mech = mech
        e_ref = mech.tube.energy_ref
        c = mech.tube.constraints
        eq = ca.vertcat(*mech.eq) if mech.eq else ca.SX(0, 1)
        ineq = ca.vertcat(*mech.ineq) if mech.ineq else ca.SX(0, 1)
        if st.model == "sequential":
            lam = var.add("tube_lam", c.numel())
            y = mech.tube_vector()
            kkt = ca.gradient(mech.energy_tube / e_ref + ca.dot(lam, c), y)
            f = mech.energy_chain / e_ref
            g = ca.vertcat(c, kkt, eq, ineq)
            n_eq = c.numel() + kkt.numel() + eq.numel()
        else:
            f = (mech.energy_tube + mech.energy_chain) / e_ref
            g = ca.vertcat(c, eq, ineq)
            n_eq = c.numel() + eq.numel()
        self.n_tube_rows = c.numel()
        self.eq_rows = slice(g.numel() - ineq.numel() - eq.numel(), g.numel() - ineq.numel())
        self.ineq_rows = slice(g.numel() - ineq.numel(), g.numel())
        lbg = np.zeros(g.numel())
        ubg = np.concatenate([np.zeros(n_eq), np.full(ineq.numel(), np.inf)])
        self.var, self.par = var, par
        x, p = var.vector, par.vector
        self.x_sym, self.p_sym, self.f_sym, self.g_sym = x, p, f, g
        options = ipopt_options(tol, max_iter)
        if st.model == "sequential":
            kkt_rows = slice(self.n_tube_rows, n_eq - eq.numel())
            options["hess_lag_factory"] = lambda: _sequential_hessian(x, p, f, g, kkt_rows)
        # warm re-solves: Newton on the KKT conditions first where the Hessian is exact (the
        # sequential one NLP's leaves out third derivatives, `_sequential_hessian`)
        self.nlp = CompiledNLP(x, p, f, g, lbg, ubg, options, fast=st.model != "sequential")
        n = st.tube.intervals
        tube = mech.tube
        outs = {
            "node_p": ca.horzcat(*[tube.node_position(j) for j in range(n + 1)]),
            "node_q": ca.horzcat(*[tube.node_quaternion(j) for j in range(n + 1)]),
            "min_stretch": ca.mmin(ca.vertcat(*[v[2] for v in tube.stage_v])),
            "tube_elastic": tube.energy_parts["elastic"],
            "tube_tendon": tube.energy_parts["tendon"],
            "tube_gravity": tube.energy_parts["gravity"],
            "tube_loads": tube.energy_parts["loads"],
        }
        if mech.positions:
            outs["balls"] = ca.horzcat(*mech.positions)
            outs["dipoles"] = ca.horzcat(*mech.dipoles)
            outs["field_tip"] = mech.field_at_tip
            for k, v in mech.energy_chain_parts.items():
                outs[k] = v
        if mech.wire_length is not None:
            outs["wire_length"] = mech.wire_length
        self.output_names = list(outs)
        self.outputs = ca.Function("outputs", [x, p], list(outs.values()))
        self._stability = None
        self._chain_nlp = None
        self.presolve_iterations = 0
        self.last: SolveReport | None = None
        self.build_seconds = time.perf_counter() - t0

    # ------------------------------------------------------------------ numeric packing
    def parameters(self, problem: Problem, nodes_s, load_qref=None) -> np.ndarray:
        values = tube_parameters(problem, nodes_s, load_qref)
        if self.mech.positions:
            values.update(chain_parameters(problem))
        return self.par.pack(values)

    def chain_solve(self, x0, p, lam_chain0=None, lam_x0=None, fast: bool = True) -> SolveReport:
        """Minimise the chain energy on the tube of `x0` held fixed: a small NLP over the chain
        variables only (its constraints: the chain rows of the one NLP). Warm from the chain
        multipliers `lam_chain0` when given (Newton on its KKT conditions first,
        `hybrid_casadi.newton`). Returns the small NLP's report."""
        nlp = self.chain_nlp()
        x0 = np.asarray(x0, float)
        return nlp.solve(x0[self._z_idx], np.concatenate([p, x0[self._fixed_idx]]),
                         lam_g0=lam_chain0, lam_x0=lam_x0, fast=fast)

    def chain_newton_root(self, x0, p, lam_chain0):
        """Newton's method alone on the chain NLP's KKT conditions, from the chain variables of
        `x0` and the chain multipliers `lam_chain0` with their active set: (chain variables z,
        multipliers, energy, steps, residual) of an accepted root, or None."""
        nlp = self.chain_nlp()
        x0 = np.asarray(x0, float)
        return nlp.newton_root(x0[self._z_idx], np.concatenate([p, x0[self._fixed_idx]]), lam_chain0)

    def chain_nlp(self) -> CompiledNLP:
        """The chain's small NLP (the chain variables z; parameters [p; the other variables]),
        built on first use."""
        if self._chain_nlp is None:
            mech = self.mech
            z_names = [n for n in ("dipoles", "ext_P", "xi") if n in self.var.blocks]
            self._z_idx = np.concatenate([np.arange(self.var.size)[self.var.slice(n)] for n in z_names])
            fixed = np.setdiff1d(np.arange(self.var.size), self._z_idx)
            xs = self.x_sym
            z = ca.vertcat(*[xs[int(i)] for i in self._z_idx])
            y = ca.vertcat(*[xs[int(i)] for i in fixed])
            self._fixed_idx = fixed
            rows = ca.vertcat(self.g_sym[self.eq_rows], self.g_sym[self.ineq_rows])
            n_eq = self.eq_rows.stop - self.eq_rows.start
            lbg = np.zeros(rows.numel())
            ubg = np.concatenate([np.zeros(n_eq), np.full(rows.numel() - n_eq, np.inf)])
            self._chain_nlp = CompiledNLP(z, ca.vertcat(self.p_sym, y), mech.energy_chain / mech.tube.energy_ref,
                                          rows, lbg, ubg,
                                          ipopt_options(min(self.key[1], CHAIN_TOL), self.key[2], extra=_CHAIN_IPOPT),
                                          fast=True)  # warm: Newton on its KKT conditions first
        return self._chain_nlp

    def presolve_chain(self, x0, p, tube_lam_g):
        """Minimise the chain energy on the tube of `x0` held fixed (`chain_solve`). Returns the
        start and constraint multipliers for the full NLP."""
        x0 = np.asarray(x0, float)
        rep = self.chain_solve(x0, p)
        self.presolve_iterations = rep.iterations
        lam = np.zeros(self.nlp.ng)
        lam[: self.n_tube_rows] = tube_lam_g
        if not rep.success:
            return x0, None
        x = x0.copy()
        x[self._z_idx] = rep.x
        n_eq = self.eq_rows.stop - self.eq_rows.start
        lam[self.eq_rows] = rep.lam_g[:n_eq]
        lam[self.ineq_rows] = rep.lam_g[n_eq:]
        return x, lam

    def sequential_report(self, x0, p, tube_rep: SolveReport, chain_rep: SolveReport) -> SolveReport:
        """The sequential NLP's solution from the tube-alone solution and the chain's minimum on
        that tube (`chain_solve`); exact for this model, whose tube rows (kinematics and the
        tube's own stationarity) fix the tube and its multipliers at the tube-alone solution,
        so that only the chain's minimum on the fixed tube is left (nlp.py, paper eq. 7). The
        multipliers of the tube rows are not computed (zero); the chain rows' are the small NLP's."""
        x = np.asarray(x0, float).copy()
        x[self._z_idx] = chain_rep.x
        x[self.var.slice("tube_lam")] = tube_rep.lam_g
        lam = np.zeros(self.nlp.ng)
        n_eq = self.eq_rows.stop - self.eq_rows.start
        lam[self.eq_rows] = chain_rep.lam_g[:n_eq]
        lam[self.ineq_rows] = chain_rep.lam_g[n_eq:]
        lam_x = np.zeros(self.nlp.nx)
        g = np.asarray(self.nlp.g_function(x, p)).ravel()
        viol = np.maximum(self.nlp.lbg - g, 0) + np.maximum(g - self.nlp.ubg, 0)
        ok = tube_rep.success and chain_rep.success
        rep = SolveReport(x=x, lam_g=lam, lam_x=lam_x, f=chain_rep.f, success=ok,
                          status=chain_rep.status if tube_rep.success else tube_rep.status,
                          iterations=tube_rep.iterations + chain_rep.iterations,
                          seconds=tube_rep.seconds + chain_rep.seconds,
                          max_violation=float(viol.max()) if viol.size else 0.0)
        rep.presolve_iterations = chain_rep.iterations
        rep.chain_lam_g, rep.chain_lam_x = chain_rep.lam_g, chain_rep.lam_x
        return rep

    def folded(self, x, p) -> bool:
        """Is a non-adjacent ball-ball contact active (the chain folded onto itself)?"""
        g = np.asarray(self.nlp.g_function(x, p)).ravel()[self.ineq_rows]
        balls = np.array([lab[0] == "balls" for lab in self.mech.ineq_labels], dtype=bool)
        return bool(np.any(g[balls] < 1e-6)) if balls.size else False

    def evaluate(self, x, p) -> dict:
        vals = self.outputs(x, p)
        return {k: (np.asarray(v).item() if v.numel() == 1 else np.asarray(v))
                for k, v in zip(self.output_names, vals, strict=True)}

    # ------------------------------------------------------------------ stability
    def judge(self, rep: SolveReport, p) -> SolveReport:
        """Attach `stable` and `min_eig` to a report (False / nan when IPOPT failed); the
        eigenvalue, a diagnostic, is computed when first read (`SolveReport.min_eig`)."""
        if rep.success:
            rep.stable, rep.min_eig = self._stability_functions().decide(rep.x, p, rep.lam_g)
        else:
            rep.stable, rep.min_eig = False, float("nan")
        return rep

    def stability(self, x, p, lam_g) -> tuple[bool, float]:
        """Strict local minimum? Smallest eigenvalue of the reduced Hessian of the energy.

        Coupled/tube: the Lagrangian Hessian of the whole problem on the tangent space of
        the equality and active inequality constraints. Sequential: the tube's energy on
        its kinematics and the chain's energy on the chain constraints (tube held).
        """
        return self._stability_functions()(x, p, lam_g)

    def _stability_functions(self) -> _StabilityFunctions:
        if self._stability is None:
            self._stability = _StabilityFunctions(self)
        return self._stability


def _sequential_hessian(x, p, f, g, kkt_rows: slice) -> ca.Function:
    """Hessian of the Lagrangian of the sequential NLP without the second derivatives of the
    tube's stationarity rows (third derivatives of the tube energy).

    Those rows are square and nonsingular in the tube variables and their multipliers, so
    every tangent direction of the constraints has zero tube components: the dropped terms
    (tube-tube blocks only) change neither the reduced Hessian, nor the primal Newton step,
    nor the inertia IPOPT tests; they only cost symbolic work and fill.
    """
    return hessian_without_rows(x, p, f, g, np.arange(g.numel())[kkt_rows])


class _StabilityFunctions:
    """The second-order test of one `ForwardModel` (`hybrid_casadi.stability`).

    Tube and coupled models: the structured test (`stability.StructuredTest`: a Riccati
    recursion over the intervals and a small dense border for the chain), the dense
    reference `stability.reduced_hessian_min_eig` when it cannot decide. The reported
    eigenvalue (`sparse_min_eig`) is left to be computed when first read. Sequential: the
    tube-alone model's test on its own solution, and the chain's small reduced Hessian (the
    tube held), densely.
    """

    def __init__(self, fm: ForwardModel):
        mech, st = fm.mech, fm.structure
        x, p = fm.x_sym, fm.p_sym
        self.fm = fm
        lam = ca.SX.sym("lam", fm.g_sym.numel())
        # dependent tube variables: node and stage states (the strains are independent)
        self.tube_states = np.concatenate([np.arange(fm.var.size)[fm.var.slice(n)]
                                           for n in ("tube_X", "tube_Y")])
        if st.model == "sequential":
            # the tube's own stability is that of the tube-alone model (same grid)
            self.tube_model = get_model(HybridStructure(st.tube, "tube"), *fm.key[1:])
            self.ny = sum(fm.var.blocks[n][1] for n in mech.tube_var_names)
            self.np_tube = self.tube_model.par.size
            z = mech.chain_vector()
            rows = ca.vertcat(fm.g_sym[fm.eq_rows], fm.g_sym[fm.ineq_rows])
            lam_c = ca.vertcat(lam[fm.eq_rows], lam[fm.ineq_rows])
            lc = fm.f_sym + ca.dot(lam_c, rows)
            self.h_chain = ca.Function("h_chain", [x, p, lam], [ca.hessian(lc, z)[0], ca.jacobian(rows, z)])
            return
        # reuse the solver's own derivative functions (no second build)
        self.hess_l = fm.nlp.solver.get_function("nlp_hess_l")
        self.jac_g = fm.nlp.solver.get_function("nlp_jac_g")
        hr, hc = self.hess_l.sparsity_out(0).get_triplet()
        jr, jc = self.jac_g.sparsity_out(1).get_triplet()
        v = fm.var
        self.layout = lay = StageLayout(st.tube.intervals, v.blocks["tube_X"][0], v.blocks["tube_Y"][0],
                                        v.blocks["tube_W"][0], v.size)
        try:
            self.test = StructuredTest(lay, hr, hc, jr, jc, fm.n_tube_rows)
        except Undecided:
            self.test = None
        # the KKT matrix interval by interval (banded), then the chain's variables and rows
        per = [np.concatenate([lay.stage[j], lay.node[j], v.size + lay.rows[j]]) for j in range(lay.n)]
        self.kkt_order_head = np.concatenate([*per, lay.others])
        # fast evaluation: CasADi writes the nonzeros straight into numpy buffers
        hs, js = self.hess_l.sparsity_out(0), self.jac_g.sparsity_out(1)
        self._h_pattern = tuple(np.asarray(a) for a in hs.get_ccs())
        self._j_pattern = tuple(np.asarray(a) for a in js.get_ccs())
        self._h_nz, self._j_nz = np.zeros(hs.nnz()), np.zeros(js.nnz())
        self._g_out = np.zeros(fm.g_sym.numel())
        self._x_in, self._p_in = np.zeros(fm.var.size), np.zeros(fm.par.size)
        self._lam_in, self._one = np.zeros(fm.g_sym.numel()), np.ones(1)
        self._h_buf, self._h_eval = self.hess_l.buffer()
        for i, arr in enumerate((self._x_in, self._p_in, self._one, self._lam_in)):
            self._h_buf.set_arg(i, memoryview(arr))
        self._h_buf.set_res(0, memoryview(self._h_nz))
        self._j_buf, self._j_eval = self.jac_g.buffer()
        self._j_buf.set_arg(0, memoryview(self._x_in))
        self._j_buf.set_arg(1, memoryview(self._p_in))
        self._j_buf.set_res(0, memoryview(self._g_out))
        self._j_buf.set_res(1, memoryview(self._j_nz))

    def _derivatives(self, x, p, lam_g) -> tuple[np.ndarray, np.ndarray]:
        """Nonzeros (CasADi's column-major order) of the Lagrangian Hessian (upper triangle)
        and of the constraint Jacobian at (x, p, lam_g), copies."""
        self._x_in[:] = x
        self._p_in[:] = p
        self._lam_in[:] = lam_g
        self._h_eval()
        self._j_eval()
        return self._h_nz.copy(), self._j_nz.copy()

    def __call__(self, x, p, lam_g) -> tuple[bool, float]:
        stable, eig = self.decide(x, p, lam_g)
        return stable, float(eig() if callable(eig) else eig)

    def _active_rows(self, x, p, lam_g) -> np.ndarray:
        fm = self.fm
        g = np.asarray(fm.nlp.g_function(x, p)).ravel()
        ineq = np.arange(fm.g_sym.numel())[fm.ineq_rows]
        return ineq[(g[ineq] < 1e-7) & (lam_g[ineq] < -1e-10)] if ineq.size else ineq

    def decide(self, x, p, lam_g):
        """(stable, eigenvalue or a callable computing it)."""
        fm = self.fm
        x, lam_g = np.asarray(x, float), np.asarray(lam_g, float)
        if fm.structure.model == "sequential":
            active_ineq = self._active_rows(x, p, lam_g)
            lam_tube = x[fm.var.slice("tube_lam")]
            tube_stable, e_tube = self.tube_model._stability_functions().decide(
                x[: self.ny], p[: self.np_tube], lam_tube)
            h, j = (np.asarray(ca.DM(a).full()) for a in self.h_chain(x, p, lam_g))  # small, dense
            n_eq = fm.eq_rows.stop - fm.eq_rows.start
            keep = np.concatenate([np.arange(n_eq), n_eq + (active_ineq - fm.ineq_rows.start)]).astype(int)
            e_chain = dense_reduced_min_eig(h, j[keep])
            if not callable(e_tube):
                e = min(e_tube, e_chain)
                return bool(e > 1e-9), e
            return bool(tube_stable and e_chain > 1e-9), lambda: min(e_tube(), e_chain)
        ineq_rows = self._active_rows(x, p, lam_g) if fm.ineq_rows.stop > fm.ineq_rows.start else np.zeros(0, int)
        rows = np.concatenate([np.arange(fm.n_tube_rows, fm.ineq_rows.start), ineq_rows]).astype(int)
        h_nz, j_nz = self._derivatives(x, p, lam_g)
        stable = None
        if self.test is not None:
            try:
                with single_thread():
                    stable = self.test(h_nz, j_nz, rows)
            except Undecided:
                pass

        def matrices():
            import scipy.sparse as sp

            h = sp.csc_matrix((h_nz, self._h_pattern[1], self._h_pattern[0]), shape=(fm.var.size,) * 2)
            h = h + sp.triu(h, 1).T  # upper triangle to full
            keep = np.concatenate([np.arange(fm.n_tube_rows), rows]).astype(int)
            j = sp.csc_matrix((j_nz, self._j_pattern[1], self._j_pattern[0]),
                              shape=(fm.g_sym.numel(), fm.var.size)).tocsr()[keep]
            return h.tocsr(), j

        if stable is None:  # the dense reference decides
            h, j = matrices()
            e = reduced_hessian_min_eig(h, j, self.tube_states, np.arange(fm.n_tube_rows))
            return bool(e > 1e-9), e
        order = np.concatenate([self.kkt_order_head, fm.var.size + fm.n_tube_rows + np.arange(rows.size)])

        def eigenvalue() -> float:
            h, j = matrices()
            try:
                with single_thread():
                    # no `starts` from earlier solves: the reported value must not depend on
                    # the history (a forward call equals the CLI's; a batch's order)
                    return sparse_min_eig(h, j, stable, order)
            except Undecided:
                return reduced_hessian_min_eig(h, j, self.tube_states, np.arange(fm.n_tube_rows))

        return stable, eigenvalue


def get_model(structure: HybridStructure, tol: float, max_iter: int) -> ForwardModel:
    key = (structure, tol, max_iter)
    if key not in _CACHE:
        _CACHE[key] = ForwardModel(structure, tol, max_iter)
    return _CACHE[key]


# ---------------------------------------------------------------------- initial guesses
def chain_guess(problem: Problem, fm: ForwardModel, tube_x: np.ndarray, p: np.ndarray,
                rng: np.random.Generator | None = None) -> dict:
    """Closed-form start: inside dipoles along the tangent (sign by polarity), the extended
    chain straight along the field at the tube tip, folded sideways when the field points
    back into the tube (docs/model.md, 'Equations and corrections to the paper')."""
    st = fm.structure
    c = problem.chain
    out = fm.evaluate(tube_x, p)
    node_p, node_q = out["node_p"], out["node_q"]
    sign = 1.0 if c.polarity == "distal" else -1.0
    tip = node_p[:, -1]
    R_tip = quat_to_rot_np(node_q[:, -1])
    t_tip = R_tip[:, 2]
    b = np.asarray(out["field_tip"]).ravel()
    # no field: the chain continues the tube; else it points along sign * B^
    omega = sign * b / np.linalg.norm(b) if np.linalg.norm(b) > 1e-12 else t_tip.copy()
    if rng is not None:
        omega = omega + 0.8 * rng.normal(size=3)
        omega /= np.linalg.norm(omega)
    along = float(omega @ t_tip)
    if along < 0.2:  # the straight chain would run back into the tube: start it sideways
        side = omega - along * t_tip
        if np.linalg.norm(side) < 1e-3:
            side = R_tip[:, 0]
        side /= np.linalg.norm(side)
        omega = side * np.sqrt(1 - 0.2**2) + 0.2 * t_tip
    dip = []
    for node in st.ball_nodes:
        dip.append(sign * quat_to_rot_np(node_q[:, node])[:, 2])
    L, d = problem.tube.length, c.ball_diameter
    ext = []
    for j in range(1, st.extended_balls + 1):
        step = j * d if st.inside_balls else (j - 0.5) * d
        ext.append((tip + step * omega) / L)
        dip.append(sign * omega)
    values = {"dipoles": np.array(dip).ravel(), "ext_P": np.array(ext).ravel()}
    if "xi" in fm.var.blocks:
        values["xi"] = np.zeros(st.inside_balls)
    return values


# ---------------------------------------------------------------------- solving
def solve_forward(problem: Problem, model: str = "sequential", starts: int | None = None,
                  warm: bool = False, seed: int = 0,
                  refine: bool = True) -> tuple[ForwardModel, SolveReport, np.ndarray, np.ndarray]:
    """Solve forward statics; returns (model, report, parameter vector, node arc lengths).

    Every solve carries its discretisation error estimate (`discretisation_error`, m, the
    estimated tube-tip position error, docs/accuracy.md) as ``report.discretisation_error``
    and its interval count as ``report.nodes``. With `refine`, a successful solve whose
    estimate exceeds ``solver.discretisation_tolerance`` is repeated on twice the intervals
    (a new grid, started as a first solve of that grid would be: cold, or warm from that
    grid's own last solution) on ``nodes * 2**k`` intervals, k >= 1 predicted from the
    order-4 convergence (`refinement_doublings`), up to ``MAX_REFINED_NODES`` (or
    ``solver.nodes`` if larger); the returned tuple belongs to the last grid solved.
    """
    tol = problem.solver.discretisation_tolerance
    bound = max(MAX_REFINED_NODES, problem.solver.nodes)
    current = problem
    while True:
        fm, rep, p, nodes_s = _solve_on_grid(current, model, starts, warm, seed)
        rep.discretisation_error = discretisation_error(fm, rep.x, p, nodes_s)
        rep.nodes = current.solver.nodes
        nodes = current.solver.nodes
        if not refine or not rep.success or rep.discretisation_error <= tol or 2 * nodes > bound:
            return fm, rep, p, nodes_s
        k = refinement_doublings(rep.discretisation_error, tol)
        while k > 1 and nodes * 2**k > bound:
            k -= 1
        current = replace(current, solver=replace(current.solver, nodes=nodes * 2**k))


def refinement_doublings(estimate: float, tolerance: float) -> int:
    """How many times to double the intervals so that an order-4 error estimate falls below
    the tolerance with a 20 % margin: the smallest k >= 1 with estimate / 16^k <= tolerance / 1.2^4.
    One doubling when the estimate is not finite."""
    if not math.isfinite(estimate):
        return 1
    return max(1, math.ceil(math.log2(1.2 * (estimate / tolerance) ** 0.25)))


def discretisation_error(fm: ForwardModel, x, p, nodes_s) -> float:
    """Estimated tube-tip position error (m) of the collocated solution x (docs/accuracy.md):
    each interval re-integrated from its solved node state with its solved strains, the
    defects carried to the tip (`hybrid_casadi.accuracy.tip_error_estimate`)."""
    out = fm.evaluate(x, p)
    w = np.asarray(x, float)[fm.var.slice("tube_W")].reshape(-1, 6).T
    length = float(np.asarray(p)[fm.par.slice("tube_length")][0])
    return tip_error_estimate(out["node_p"], out["node_q"], w, nodes_s, length)


def _solve_on_grid(problem: Problem, model: str, starts: int | None, warm: bool,
                   seed: int) -> tuple[ForwardModel, SolveReport, np.ndarray, np.ndarray]:
    """One forward solve on the grid of ``problem.solver.nodes`` intervals (no refinement)."""
    model_eff = model if problem.has_chain else "tube"
    structure, nodes_s = structure_for(problem, model_eff)
    opts = problem.solver
    fm = get_model(structure, opts.tolerance, opts.max_iterations)
    tube_fm = get_model(HybridStructure(structure.tube, "tube"), opts.tolerance, opts.max_iterations)
    load_qref = None
    if model_eff == "sequential" and not any(structure.tube.load_moments):
        return _solve_sequential(problem, fm, tube_fm, nodes_s, starts, warm, seed)
    if (warm and model_eff != "tube" and not any(structure.tube.load_moments)
            and fm.last is not None and fm.last.success):
        # warm start of the whole problem from its last solution: no tube pre-solve needed
        p = fm.parameters(problem, nodes_s)
        rep = fm.nlp.solve(fm.last.x, p, lam_g0=fm.last.lam_g, lam_x0=fm.last.lam_x)
        if rep.success:
            fm.judge(rep, p)
            fm.last = rep
            return fm, rep, p, nodes_s
    # 1. the tube alone (warm from its last solution when asked, else constant strain)
    tube_rep, p_tube = _solve_tube_alone(problem, tube_fm, nodes_s, warm)
    has_moments = any(structure.tube.load_moments)
    if model_eff == "tube":
        rep = tube_rep
        for _ in range(30 if has_moments else 0):  # dead moments: re-solve with q_ref = q
            load_qref = _load_qref(tube_fm, rep.x, p_tube, structure)
            p_tube = tube_fm.parameters(problem, nodes_s, load_qref)
            new = tube_fm.nlp.solve(rep.x, p_tube, lam_g0=rep.lam_g, lam_x0=rep.lam_x)
            moved = np.max(np.abs(new.x - rep.x))
            rep = new
            if moved < 1e-13:
                break
        tube_fm.last = rep
        return tube_fm, rep, p_tube, nodes_s
    # 2. the chain on the tube-alone shape (a small NLP), then the hybrid problem, one NLP,
    #    started there: the final equilibrium is always that of the one NLP
    p = fm.parameters(problem, nodes_s, load_qref)
    tube_values = tube_fm.var.unpack(tube_rep.x)
    x_tube = fm.var.pack(tube_values)
    n_starts = max(1, starts or problem.solver.starts)
    best = None
    for k in range(n_starts):
        rng = None if k == 0 else np.random.default_rng(seed + k)
        values = dict(tube_values)
        values.update(chain_guess(problem, fm, x_tube, p, rng))
        if model_eff == "sequential":
            values["tube_lam"] = tube_rep.lam_g
        x0 = fm.var.pack(values)
        x0, lam_g0 = fm.presolve_chain(x0, p, tube_rep.lam_g)
        rep = fm.nlp.solve(x0, p, lam_g0=lam_g0, capped=False)  # part of the cold sequence
        rep.presolve_iterations = fm.presolve_iterations
        if not rep.success or fm.folded(rep.x, p):
            # the pre-solved start failed or folded the chain into a non-adjacent contact:
            # also solve from the plain closed-form start and keep the better minimum
            plain = fm.nlp.solve(fm.var.pack(values), p)
            if plain.success and (not rep.success or plain.f < rep.f - 1e-12):
                rep = plain
        for _ in range(30 if has_moments else 0):  # dead moments: re-solve with q_ref = q
            p = fm.parameters(problem, nodes_s, _load_qref(fm, rep.x, p, structure))
            new = fm.nlp.solve(rep.x, p, lam_g0=rep.lam_g, lam_x0=rep.lam_x)
            moved, rep = np.max(np.abs(new.x - rep.x)), new
            if moved < 1e-13:
                break
        fm.judge(rep, p)
        if best is None or _better(rep, best):
            best = rep
    fm.last = best
    return fm, best, p, nodes_s


def _solve_tube_alone(problem: Problem, tube_fm: ForwardModel, nodes_s, warm: bool) -> tuple[SolveReport, np.ndarray]:
    """The tube alone on the grid: warm from its last solution when asked (and that succeeded),
    else (or when the warm start fails) from the constant-strain guess. Returns the report and
    the parameter vector; the report becomes ``tube_fm.last``."""
    p_tube = tube_fm.parameters(problem, nodes_s)
    tube_rep = None
    if warm and tube_fm.last is not None and tube_fm.last.success:
        tube_rep = tube_fm.nlp.solve(tube_fm.last.x, p_tube, lam_g0=tube_fm.last.lam_g,
                                     lam_x0=tube_fm.last.lam_x)
    if tube_rep is None or not tube_rep.success:
        x0 = tube_fm.var.pack(constant_strain_guess(problem, nodes_s))
        tube_rep = tube_fm.nlp.solve(x0, p_tube)
    tube_fm.last = tube_rep
    return tube_rep, p_tube


def _solve_sequential(problem: Problem, fm: ForwardModel, tube_fm: ForwardModel, nodes_s, starts, warm: bool,
                      seed: int) -> tuple[ForwardModel, SolveReport, np.ndarray, np.ndarray]:
    """The sequential model without its one NLP: the tube alone, then the chain's minimum on
    that tube (`ForwardModel.sequential_report`, exact for this model). A start whose chain
    solve fails or folds the chain is solved as before (`_solve_on_grid`'s one NLP, from the
    pre-solved and from the plain start)."""
    tube_rep, p_tube = _solve_tube_alone(problem, tube_fm, nodes_s, warm)
    p = fm.parameters(problem, nodes_s)
    tube_values = tube_fm.var.unpack(tube_rep.x)
    x_tube = fm.var.pack(tube_values)
    last = fm.last if (warm and fm.last is not None and fm.last.success
                       and getattr(fm.last, "chain_lam_g", None) is not None) else None
    best = None
    for k in range(max(1, starts or problem.solver.starts)):
        rng = None if k == 0 else np.random.default_rng(seed + k)
        values = dict(tube_values)
        values.update(chain_guess(problem, fm, x_tube, p, rng))
        values["tube_lam"] = tube_rep.lam_g
        x0 = fm.var.pack(values)
        chain_rep = None
        if k == 0 and last is not None:  # warm: the last chain state and multipliers,
            xw = x0.copy()  # carried rigidly with the tube's tip (its constraints stay satisfied)
            xw[fm._z_idx] = _carried_chain(fm, last.x, x0, p)[fm._z_idx]
            chain_rep = fm.chain_solve(xw, p, lam_chain0=last.chain_lam_g, lam_x0=last.chain_lam_x)
            if chain_rep.success:
                x0 = xw
        if chain_rep is None or not chain_rep.success:
            chain_rep = fm.chain_solve(x0, p)
        rep = fm.sequential_report(x0, p, tube_rep, chain_rep)
        if not rep.success or fm.folded(rep.x, p):
            # as the one NLP did: also solve it from the plain start, keep the better minimum
            x1, lam_g0 = (rep.x, rep.lam_g) if rep.success else (x0, None)
            full = fm.nlp.solve(x1, p, lam_g0=lam_g0)
            plain = fm.nlp.solve(x0, p)
            for cand in (full, plain):
                if cand.success and (not rep.success or cand.f < rep.f - 1e-12):
                    cand.presolve_iterations = chain_rep.iterations
                    rep = cand
        fm.judge(rep, p)
        if best is None or _better(rep, best):
            best = rep
    fm.last = best
    return fm, best, p, nodes_s


def _carried_chain(fm: ForwardModel, x_old, x_new, p) -> np.ndarray:
    """`x_old`'s chain variables moved rigidly with the tube's tip from `x_old` to `x_new`:
    the extended balls (positions / L) about the tip, every dipole rotated by the tip's
    rotation (the start of a warm chain solve, `_solve_sequential`)."""
    out_old, out_new = fm.evaluate(x_old, p), fm.evaluate(x_new, p)
    R_old, R_new = quat_to_rot_np(out_old["node_q"][:, -1]), quat_to_rot_np(out_new["node_q"][:, -1])
    tip_old, tip_new = out_old["node_p"][:, -1], out_new["node_p"][:, -1]
    dR = R_new @ R_old.T
    L = float(np.asarray(p)[fm.par.slice("tube_length")][0])
    x = np.asarray(x_old, float).copy()
    dip = x[fm.var.slice("dipoles")].reshape(-1, 3)
    x[fm.var.slice("dipoles")] = (dip @ dR.T).ravel()
    if "ext_P" in fm.var.blocks and fm.var.blocks["ext_P"][1]:
        ext = x[fm.var.slice("ext_P")].reshape(-1, 3) * L
        x[fm.var.slice("ext_P")] = ((tip_new + (ext - tip_old) @ dR.T) / L).ravel()
    return x


def _contact_label(label: tuple) -> list:
    """[i, j] for two balls; [i, "tube_node_k"], [i, "tube_end"] or [i, "tube_tip_face"] for a
    ball and the tube."""
    kind, ball, other = label
    if kind == "balls":
        return [ball, other]
    return [ball, {"tube": f"tube_node_{other}", "tube_end": "tube_end", "tip_face": "tube_tip_face"}[kind]]


def _better(a: SolveReport, b: SolveReport) -> bool:
    ka = (a.success and a.stable, a.success, -a.f)
    kb = (b.success and b.stable, b.success, -b.f)
    return ka > kb


def _load_qref(fm: ForwardModel, x, p, structure) -> np.ndarray:
    node_q = fm.evaluate(x, p)["node_q"]
    return np.concatenate([node_q[:, j] for j in structure.tube.load_nodes])


# ---------------------------------------------------------------------- result object
def forward_result(problem: Problem, model: str = "sequential", starts: int | None = None,
                   warm: bool = False, seed: int = 0) -> dict:
    """Solve and return the `forward` object of docs/interface.md (plain JSON types).
    ``seed`` seeds the random starts 2..K of ``starts`` (start 1 is the closed-form one)."""
    t0 = time.perf_counter()
    built = set(_CACHE)
    with ipopt_print_level(problem.solver.print_level):
        fm, rep, p, nodes_s = solve_forward(problem, model, starts, warm, seed=int(seed))
    seconds = time.perf_counter() - t0
    build = sum(m.build_seconds for k, m in _CACHE.items() if k not in built)
    result = result_object(problem, model, fm, rep, p, nodes_s, seconds)
    result["solver"]["build_seconds"] = float(build)
    result["solver"]["solve_seconds"] = float(max(seconds - build, 0.0))
    result["solver"]["seed"] = int(seed)
    return result


def _accuracy(problem: Problem, fm: ForwardModel, rep: SolveReport, p, nodes_s) -> tuple[dict, str | None]:
    """The solver fields of the discretisation check and, when the estimate exceeds
    ``solver.discretisation_tolerance``, the reason for status ``inaccurate``
    (docs/accuracy.md). Solves that did not go through `solve_forward` are estimated here."""
    est = getattr(rep, "discretisation_error", None)
    if est is None:
        est = rep.discretisation_error = discretisation_error(fm, rep.x, p, nodes_s)
    nodes = len(nodes_s) - 1
    tol = problem.solver.discretisation_tolerance
    fields = {"discretisation_error": float(est) if math.isfinite(est) else None,  # null: not finite
              "discretisation_tolerance": float(tol), "nodes": int(nodes)}
    if est <= tol:
        return fields, None
    bound = max(MAX_REFINED_NODES, problem.solver.nodes)
    why = (f"automatic refinement stops at {bound}" if 2 * nodes > bound
           else "this solve is not refined: raise solver.nodes")
    return fields, (f"discretisation error estimate {est:.2e} m > solver.discretisation_tolerance "
                    f"{tol:.1e} m at {nodes} intervals ({why})")


def result_object(problem, model, fm, rep, p, nodes_s, seconds) -> dict:
    out = fm.evaluate(rep.x, p)
    node_p, node_q = out["node_p"], out["node_q"]
    R_tip = quat_to_rot_np(node_q[:, -1])
    qnorm_err = float(np.max(np.abs(np.linalg.norm(node_q, axis=0) - 1.0)))
    Rs = quat_to_rot_np(node_q.T, normalize=False)
    orth_err = float(np.max(np.abs(np.einsum("nji,njk->nik", Rs, Rs) - np.eye(3))))
    reasons = []
    if not rep.success:
        reasons.append(f"IPOPT: {rep.status}, max constraint violation {rep.max_violation:.2e}")
    if float(out["min_stretch"]) <= 0.0:
        reasons.append("the tube collapsed axially (stretch v3 <= 0): the load is beyond its strength")
    if rep.max_violation > 1e-6:
        reasons.append(f"constraint violation {rep.max_violation:.2e} too large")
    accuracy, inaccurate = _accuracy(problem, fm, rep, p, nodes_s)
    if fm.structure.model == "sequential":  # the tube's multipliers are variables there
        costates = fm.var.unpack(rep.x)["tube_lam"]
    else:
        costates = np.asarray(rep.lam_g).ravel()[:fm.n_tube_rows]
    n_int, m_int = internal_loads(costates, node_q, problem.tube.bending_stiffness / problem.tube.length,
                                  problem.tube.length)
    result = {
        "model": model if problem.has_chain else model,
        "status": "failed" if reasons else ("inaccurate" if inaccurate else "solved"),
        "tube_tip": node_p[:, -1].tolist(),
        "tube_tip_rotation": R_tip.tolist(),
        "centerline": [[float(s), *node_p[:, j].tolist()] for j, s in enumerate(nodes_s)],
        "frames": quat_to_rot_np(node_q.T).tolist(),
        "internal_force": n_int.tolist(),
        "internal_moment": m_int.tolist(),
        "tip": node_p[:, -1].tolist(),
        "tip_direction": R_tip[:, 2].tolist(),
        "energy": {
            "elastic": float(out["tube_elastic"]),
            "tendon": float(out["tube_tendon"]),
            "gravitational": float(out["tube_gravity"]),
            "loads": float(out["tube_loads"]),
        },
        "stable": None,
        "active_contacts": [],
        "solver": rep.as_dict() | {"seconds": float(seconds), "ipopt_seconds": float(rep.seconds),
                                   "chain_presolve_iterations": int(getattr(rep, "presolve_iterations", 0)),
                                   "orthonormality_error": orth_err,
                                   "quaternion_norm_error": qnorm_err} | accuracy,
        "units": {"length": "m", "energy": "J", "force": "N", "time": "s"},
    }
    if reasons or inaccurate:
        result["reason"] = "; ".join(reasons or [inaccurate])
    if "balls" in out:
        balls, dip = out["balls"], out["dipoles"]
        dip = dip / np.linalg.norm(dip, axis=0, keepdims=True)
        result["balls"] = balls.T.tolist()
        result["dipoles"] = dip.T.tolist()
        result["tip"] = balls[:, -1].tolist()
        c = problem.chain
        if c.extended_balls:
            link = balls[:, -1] - balls[:, -2] if c.total_balls > 1 else balls[:, -1] - node_p[:, -1]
            result["tip_direction"] = (link / np.linalg.norm(link)).tolist()
        e = result["energy"]
        e["magnetic"] = float(out["magnetic_external"] + out["magnetic_internal"])
        e["magnetic_external"] = float(out["magnetic_external"])
        e["magnetic_internal"] = float(out["magnetic_internal"])
        e["gravitational"] += float(out["gravitational"])
        e["chain_gravitational"] = float(out["gravitational"])
        b = np.asarray(out["field_tip"]).ravel()
        result["field_at_tube_tip"] = b.tolist()
        g = np.asarray(fm.nlp.g_function(rep.x, p)).ravel()
        labels = fm.mech.ineq_labels
        ineq_g = g[fm.ineq_rows]
        result["active_contacts"] = [_contact_label(lab) for lab, val in zip(labels, ineq_g, strict=True)
                                     if val < 1e-6]
        if fm.mech.wire_index is not None:
            row = fm.eq_rows.start + fm.mech.wire_index
            e_ref = problem.tube.bending_stiffness / problem.tube.length
            result["wire_tension"] = float(rep.lam_g[row] * e_ref / c.ball_diameter)
    _pusher_and_clearance(problem, fm, out, nodes_s, result)
    result["energy"]["total"] = float(sum(v for k, v in result["energy"].items()
                                          if k in ("elastic", "tendon", "gravitational", "loads", "magnetic")))
    if rep.success:
        if getattr(rep, "stable", None) is None:
            fm.judge(rep, p)
        result["stable"] = bool(rep.stable)
        # a diagnostic computed on request only (solver.eigenvalue; `stable` never needs it)
        result["solver"]["reduced_hessian_min_eigenvalue"] = (float(rep.min_eig) if problem.solver.eigenvalue
                                                             else None)
    return complete_forward(result, problem, model)


def _pusher_and_clearance(problem: Problem, fm: ForwardModel, out: dict, nodes_s, result: dict) -> None:
    """Add `wire_length`, `protrusion` and `magnet_clearance` (m) to a forward result.

    `protrusion`: how far the most distal inside ball's centre lies beyond the tube tip
    along the tip tangent (0 in the sequential model and with pusher "tip"); `wire_length`:
    the pusher wire's length along the loaded centreline to the proximal inside ball's
    centre (coupled only). Null where the model has no such thing. `magnet_clearance`: the
    least signed distance from the magnet's cylinder to the robot (`geometry`); an overlap
    (negative) fails the result, naming its depth and the body.
    """
    from .geometry import magnet_clearance

    node_p, node_q = out["node_p"], out["node_q"]
    tangents = quat_to_rot_np(node_q.T)[:, :, 2]
    result["wire_length"] = float(out["wire_length"]) if "wire_length" in out else None
    result["protrusion"] = None
    c = problem.chain
    balls = out["balls"].T if "balls" in out else None
    if balls is not None and c.inside_balls:
        result["protrusion"] = float((balls[c.inside_balls - 1] - node_p[:, -1]) @ tangents[-1])
    result["magnet_clearance"] = None
    if problem.magnet is None:
        return
    cl = magnet_clearance(problem.magnet, nodes_s, node_p.T, tangents, problem.tube.outer_diameter,
                          balls, c.ball_diameter if balls is not None else 0.0)
    result["magnet_clearance"] = cl.distance
    if cl.distance < 0.0:
        text = (f"the external magnet overlaps the robot by {-cl.distance * 1e3:.3f} mm "
                f"({cl.where()})")
        result["status"] = "failed"
        result["reason"] = f"{result['reason']}; {text}" if result.get("reason") else text
