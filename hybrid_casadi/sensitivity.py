"""Parametric sensitivities of the equilibrium: d(tip, tip_direction, tube_tip_proxy)/d(w).

The equilibrium is the solution of one NLP (`hybrid_casadi.nlp`), min f(x; p) s.t. g(x; p)
= 0 / >= 0, with every input and model parameter w entering through the parameter vector
p = p(w) (`ForwardModel.parameters`). At a solution (x*, lambda*) with the active set A (the
equality rows and the inequality rows with g_i = 0 and lambda_i != 0: strict
complementarity), the KKT residual

    F(x, lambda_A; p) = [ grad_x f + J_A^T lambda_A ;  g_A ] = 0

defines (x, lambda_A) as a smooth function of p wherever its Jacobian K = dF/d(x, lambda_A)
(the KKT matrix [[H, J_A^T], [J_A, 0]]) is nonsingular (the implicit function theorem;
Fiacco 1976, Thm 3.2.2; Nocedal & Wright 2006, section 12): dz/dp = -K^{-1} dF/dp. Here K is
assembled from the solver's own Hessian and constraint Jacobian, factorised once (sparse LU,
`scipy.sparse.linalg.splu`) and solved for all columns; the outputs y(x, p) are chained:
dy/dw = (dy/dx dx/dp + dy/dp) dp/dw.

Sequential model: its NLP carries the tube's stationarity rows grad_y(U_tube + mu^T c) = 0 as
constraints. The solver's Hessian leaves out those rows' second derivatives (third derivatives
of the tube energy, `statics._sequential_hessian`); the same rows are left out of dF/dp here.
This is exact for dx: those rows and the tube kinematics are square and nonsingular in the
tube variables and their multipliers, so they fix the tube part of dx alone, and the left-out
terms only enter the (unused) sensitivity of the tube rows' multipliers.

At a contact change (an inequality with g_i = 0 and lambda_i = 0: weakly active) the solution
is only piecewise smooth: the one-sided derivatives differ. Such a row is treated as inactive
(the derivative for motions that open the contact) and named in ``weakly_active``; an
inequality that is active with a nonzero multiplier is held closed (the derivative for motions
that keep the contact, valid until its multiplier reaches zero). docs/sensitivity.md.

The same KKT systems also move an equilibrium along a path of inputs (a control loop, the
section "warm steps along a path"): Newton's method on them with the active set held
(`tube_newton`, `chain_newton`, `kkt_newton`, `sequential_warm_step`) from a first-order
predictor x + dx dw, IPOPT only when the active set changes (docs/sensitivity.md, closed-loop
tip control).
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .params import MU0, Problem, cylinder_volume, sphere_volume
from .solve import SolveReport
from .stability import to_scipy
from .validation import ProblemError

ACTIVE_G = 1e-7
"""An inequality row (scaled, dimensionless) with g below this is on its bound."""
ACTIVE_LAMBDA = 1e-9
"""... and with |lambda| above this (scaled by the energy unit EI/L) strictly active."""

INPUTS = ("tension", "tube.base_rotation", "insertion", "magnet.position", "magnet.direction")
"""The default `wrt` (every tendon's tension, then these): the actuation inputs."""

_SCALARS = {  # name -> unit
    "tube.base_rotation": "rad",
    "insertion": "m",
    "tube.youngs_modulus": "Pa",
    "tube.shear_modulus": "Pa",
    "chain.remanence": "T",
    "magnet.remanence": "T",
}
_VECTORS = {"tube.base_position": "m", "tube.precurvature": "1/m", "magnet.position": "m",
            "magnet.direction": "1"}
_TENDON = {"tension": "N", "angle": "rad", "offset": "m"}
_TENDON_RE = re.compile(r"^tube\.tendons\.(\d+)\.(tension|angle|offset)$")
_COMPONENT_RE = re.compile(r"^(.+)\[(\d)\]$")


# ---------------------------------------------------------------------- names
def expand_names(problem: Problem, names) -> list[str]:
    """Scalar parameter names from dotted keys (comma-separated text or a sequence).

    A vector key (``magnet.position``) stands for its three components
    (``magnet.position[0]`` ...); ``tension`` for every tendon's tension; ``insertion`` is
    ``tube.base_position[2]`` (the base moved along the insertion axis z). Raises
    `ProblemError` (one line) for an unknown name or one the problem does not have.
    """
    if isinstance(names, str):
        names = [n for n in (s.strip() for s in names.split(",")) if n]
    out: list[str] = []
    n_t = len(problem.tube.tendons)
    for name in names:
        if name == "tension":
            out += [f"tube.tendons.{i}.tension" for i in range(n_t)]
        elif name in _VECTORS:
            out += [f"{name}[{k}]" for k in range(3)]
        else:
            out.append(name)
    for name in out:
        unit_of(problem, name)  # validates
    if len(set(out)) != len(out):
        dup = sorted({n for n in out if out.count(n) > 1})[0]
        raise ProblemError(f"--wrt: {dup}: given more than once")
    if not out:
        raise ProblemError("--wrt: no parameter names given")
    return out


def default_names(problem: Problem) -> list[str]:
    """The actuation inputs: tensions, base rotation, insertion, magnet position and direction."""
    names = ["tension", "tube.base_rotation", "insertion"]
    if problem.magnet is not None and problem.has_chain:
        names += ["magnet.position", "magnet.direction"]
    return expand_names(problem, names)


def unit_of(problem: Problem, name: str) -> str:
    """The SI unit of a scalar parameter name (validating that the problem has it)."""
    m = _TENDON_RE.match(name)
    if m:
        if int(m.group(1)) >= len(problem.tube.tendons):
            raise ProblemError(f"--wrt: {name}: the problem has {len(problem.tube.tendons)} tendon(s)")
        return _TENDON[m.group(2)]
    base = name
    m = _COMPONENT_RE.match(name)
    if m:
        base = m.group(1)
        if base not in _VECTORS or int(m.group(2)) > 2:
            raise ProblemError(f"--wrt: {name}: not a vector parameter component")
        unit = _VECTORS[base]
    elif name in _SCALARS:
        unit = _SCALARS[name]
    else:
        known = ", ".join([*_SCALARS, *_VECTORS, "tension", "tube.tendons.K.tension|angle|offset"])
        raise ProblemError(f"--wrt: {name}: unknown parameter (expected one of {known})")
    if base.startswith("magnet.") and (problem.magnet is None or not problem.has_chain):
        raise ProblemError(f"--wrt: {name}: the problem has no magnet and ball chain")
    if base == "chain.remanence" and not problem.has_chain:
        raise ProblemError(f"--wrt: {name}: the problem has no ball chain")
    return unit


def value_of(problem: Problem, name: str) -> float:
    """The current value (SI) of a scalar parameter name."""
    m = _TENDON_RE.match(name)
    if m:
        return float(getattr(problem.tube.tendons[int(m.group(1))], m.group(2)))
    if name == "insertion":
        return float(problem.tube.base_position[2])
    m = _COMPONENT_RE.match(name)
    if m:
        obj, attr = m.group(1).split(".")
        return float(getattr(getattr(problem, obj), attr)[int(m.group(2))])
    obj, attr = name.split(".")
    return float(getattr(getattr(problem, obj), attr))


def with_parameters(problem: Problem, values: dict) -> Problem:
    """A copy of ``problem`` with scalar parameter names set (no validation: callers keep
    values in their physical range). ``magnet.direction`` is normalised as a problem file is."""
    tube, chain, magnet = problem.tube, problem.chain, problem.magnet
    tendons = list(tube.tendons)
    vec: dict[str, list] = {}
    for name, v in values.items():
        v = float(v)
        m = _TENDON_RE.match(name)
        if m:
            i = int(m.group(1))
            tendons[i] = dataclasses.replace(tendons[i], **{m.group(2): v})
            continue
        if name == "insertion":
            name = "tube.base_position[2]"
        m = _COMPONENT_RE.match(name)
        if m:
            base = m.group(1)
            if base not in vec:
                obj, attr = base.split(".")
                vec[base] = list(getattr(getattr(problem, obj), attr))
            vec[base][int(m.group(2))] = v
            continue
        obj, attr = name.split(".")
        if obj == "tube":
            tube = dataclasses.replace(tube, **{attr: v})
        elif obj == "chain":
            chain = dataclasses.replace(chain, **{attr: v})
        else:
            magnet = dataclasses.replace(magnet, **{attr: v})
    for base, comps in vec.items():
        obj, attr = base.split(".")
        if attr == "direction":
            norm = math.hypot(*comps)
            comps = [c / norm for c in comps]
        if obj == "tube":
            tube = dataclasses.replace(tube, **{attr: tuple(comps)})
        else:
            magnet = dataclasses.replace(magnet, **{attr: tuple(comps)})
    tube = dataclasses.replace(tube, tendons=tuple(tendons))
    return dataclasses.replace(problem, tube=tube, chain=chain, magnet=magnet)


def parameter_derivative(problem: Problem, fm, names: list[str]) -> np.ndarray:
    """dp/dw: the derivative of the NLP parameter vector (`ForwardModel.parameters`) with
    respect to each named parameter, one column each (exact, from `params`' formulas)."""
    par = fm.par
    D = np.zeros((par.size, len(names)))
    tube = problem.tube
    L = tube.length
    a, i2 = tube.area, tube.second_moment

    def put(block, col, values, offset=0):
        if block not in par.blocks:
            return
        s = par.slice(block)
        D[s.start + offset:s.start + offset + len(values), col] += values

    for col, name in enumerate(names):
        m = _TENDON_RE.match(name)
        if m:
            k, attr = int(m.group(1)), m.group(2)
            t = tube.tendons[k]
            if attr == "tension":
                put("tube_tension", col, [1.0], k)
            elif attr == "angle":
                put("tube_offsets", col, [-t.offset * math.sin(t.angle), t.offset * math.cos(t.angle), 0.0], 3 * k)
            else:
                put("tube_offsets", col, [math.cos(t.angle), math.sin(t.angle), 0.0], 3 * k)
            continue
        if name == "insertion":
            name = "tube.base_position[2]"
        m = _COMPONENT_RE.match(name)
        base, k = (m.group(1), int(m.group(2))) if m else (name, 0)
        e = np.eye(3)[k]
        if base == "tube.base_rotation":
            phi = tube.base_rotation
            put("tube_base", col, [-0.5 * math.sin(phi / 2), 0.0, 0.0, 0.5 * math.cos(phi / 2)], 3)
        elif base == "tube.base_position":
            put("tube_base", col, e / L)
        elif base == "tube.youngs_modulus":
            put("tube_K", col, [0.0, 0.0, a, i2, i2, 0.0])
        elif base == "tube.shear_modulus":
            put("tube_K", col, [a, a, 0.0, 0.0, 0.0, 2.0 * i2])
        elif base == "tube.precurvature":
            put("tube_u0", col, e)
        elif base == "chain.remanence":
            put("ball_moment", col, [sphere_volume(problem.chain.ball_diameter) / MU0])
        elif base == "magnet.remanence":
            mg = problem.magnet
            put("magnet_props", col, [cylinder_volume(mg.diameter, mg.length) / MU0, 1.0])
        elif base == "magnet.position":
            put("magnet_position", col, e)
        elif base == "magnet.direction":  # the file's direction is normalised: d -> d / |d|
            d = np.asarray(problem.magnet.direction, float)
            put("magnet_direction", col, e - d * d[k])
        else:  # pragma: no cover - names are validated by unit_of
            raise ProblemError(f"--wrt: {name}: unknown parameter")
    return D


# ---------------------------------------------------------------------- outputs
def output_names(fm) -> list[str]:
    """Names with units of the output rows: tip, tip_direction, tube_tip_proxy (if any)."""
    names = [f"tip[{k}] [m]" for k in range(3)] + [f"tip_direction[{k}] [1]" for k in range(3)]
    st = fm.structure
    if st.extended_balls:
        names += [f"tube_tip_proxy[{k}] [m]" for k in range(3)]
    return names


def _output_expr(fm) -> ca.SX:
    """tip, tip_direction, tube_tip_proxy as in `statics.result_object` (symbolic)."""
    mech, st = fm.mech, fm.structure
    tube = mech.tube
    n = st.tube.intervals
    tube_tip, tangent = tube.node_position(n), tube.node_tangent(n)
    if not mech.positions:
        return ca.vertcat(tube_tip, tangent)
    P = mech.positions
    tip = P[-1]
    direction = tangent
    if st.extended_balls:
        link = P[-1] - P[-2] if st.total_balls > 1 else P[-1] - tube_tip
        direction = link / ca.norm_2(link)
    rows = [tip, direction]
    if st.extended_balls:
        rows.append(P[st.inside_balls])
    return ca.vertcat(*rows)


class _Functions:
    """The compiled derivative functions of one ForwardModel (built once, cached)."""

    def __init__(self, fm):
        x, p, f, g = fm.x_sym, fm.p_sym, fm.f_sym, fm.g_sym
        lam = ca.SX.sym("lam", g.numel())
        keep = np.ones(g.numel(), dtype=bool)
        if fm.structure.model == "sequential":  # the tube's stationarity rows (see module doc)
            c = fm.n_tube_rows
            keep[c:fm.eq_rows.start] = False
        rows = [int(i) for i in np.flatnonzero(keep)]
        lag = f + ca.dot(lam[rows], g[rows])
        grad = ca.gradient(lag, x)
        self.rhs = ca.Function("kkt_dp", [x, p, lam], [ca.jacobian(grad, p), ca.jacobian(g, p)])
        y = _output_expr(fm)
        self.out = ca.Function("out_d", [x, p], [y, ca.jacobian(y, x), ca.jacobian(y, p)])
        self.hess = fm.nlp.solver.get_function("nlp_hess_l")
        self.jac_g = fm.nlp.solver.get_function("nlp_jac_g")
        self.nx, self.ng = x.numel(), g.numel()


_FUNCTIONS: dict = {}


def _functions(fm) -> _Functions:
    key = id(fm)
    entry = _FUNCTIONS.get(key)
    if entry is None or entry[0] is not fm:
        entry = _FUNCTIONS[key] = (fm, _Functions(fm))
    return entry[1]


@dataclass
class Sensitivity:
    """A Jacobian of the outputs at one equilibrium (SI units)."""

    outputs: list[str]
    wrt: list[str]
    matrix: np.ndarray                    # rows = outputs, columns = wrt
    values: np.ndarray                    # the outputs at the point
    active: list = field(default_factory=list)         # strictly active inequality labels
    weakly_active: list = field(default_factory=list)  # g = 0, lambda = 0: a contact switch
    dp: np.ndarray | None = None          # d(NLP parameters)/d(wrt)
    dx: np.ndarray | None = None          # d(NLP variables)/d(wrt)


def kkt_sensitivity(fm, x, p, lam_g, dp_dw: np.ndarray) -> tuple[np.ndarray, list, list]:
    """dx/dw at a KKT point (x, lam_g) of ``fm``'s NLP for parameter directions dp/dw.

    Returns (dx/dw, strictly active inequality labels, weakly active labels). Raises
    `ProblemError` when the KKT matrix is singular (no isolated equilibrium there).
    """
    fn = _functions(fm)
    x, p, lam_g = (np.asarray(a, float).ravel() for a in (x, p, lam_g))
    h = to_scipy(fn.hess(x, p, 1.0, lam_g))
    h = sp.triu(h) + sp.triu(h, 1).T
    jac = to_scipy(fn.jac_g(x, p)[1]).tocsr()
    g = np.asarray(fm.nlp.g_function(x, p)).ravel()
    ineq = np.arange(fn.ng)[fm.ineq_rows]
    on = ineq[g[ineq] < ACTIVE_G] if ineq.size else ineq
    strict = on[np.abs(lam_g[on]) > ACTIVE_LAMBDA]
    weak = np.setdiff1d(on, strict)
    rows = np.concatenate([np.arange(fm.ineq_rows.start), strict]).astype(int)
    ja = jac[rows]
    K = sp.bmat([[h, ja.T], [ja, None]], format="csc")
    lxp, gp = (to_scipy(m) for m in fn.rhs(x, p, lam_g))
    rhs = -np.vstack([lxp @ dp_dw, gp.tocsr()[rows] @ dp_dw])
    try:  # threshold pivoting is faster where it is stable (coupled: 22 ms against 75 ms)
        lu = spla.splu(K, diag_pivot_thresh=0.1) if fm.structure.model != "sequential" else spla.splu(K)
    except RuntimeError:
        lu = None
    try:
        lu = lu or spla.splu(K)
    except RuntimeError as exc:
        raise ProblemError(f"jacobian: the KKT matrix is singular at this equilibrium ({exc})") from None
    sol = lu.solve(rhs)
    if not np.all(np.isfinite(sol)):
        raise ProblemError("jacobian: the KKT matrix is singular at this equilibrium")
    labels = fm.mech.ineq_labels
    start = fm.ineq_rows.start
    return (sol[:fn.nx], [labels[i - start] for i in strict], [labels[i - start] for i in weak])


# ---------------------------------------------------------------------- sequential: tube, then chain
class _Buffered:
    """A CasADi Function evaluated in place: numpy inputs, its sparse outputs' nonzeros written
    into preallocated numpy buffers (`Function.buffer`), returned as scipy CSC matrices on
    their fixed sparsity patterns (built once)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.patterns = []
        for i in range(fn.n_out()):
            s = fn.sparsity_out(i)
            colind, row = s.get_ccs()
            self.patterns.append((np.asarray(row, np.int32), np.asarray(colind, np.int32), s.shape))
        self.buf, self.eval = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[sp.csc_matrix]:
        for buf, a in zip(self.args, args, strict=True):
            buf[:] = a
        self.eval()
        return [sp.csc_matrix((r.copy(), row, col), shape=shape)
                for r, (row, col, shape) in zip(self.res, self.patterns, strict=True)]


class _SequentialFunctions:
    """The two KKT systems of the sequential model (built once per ForwardModel).

    The tube alone (``statics.get_model(HybridStructure(tube, "tube"))``: its variables y are
    the first block of the sequential variables, its parameters the first block of p):
    F_t(y, mu; p_t) = [grad_y (U_t / E_ref + mu^T c) ; c] = 0, K_t = dF_t/d(y, mu) (banded,
    the full symmetric matrix), R_t = dF_t/dp_t. The chain on the fixed tube (the small NLP
    of `ForwardModel.chain_solve`): F_c(z, lambda; p, y) = [grad_z (U_c / E_ref + lambda^T
    g_c) ; g_c] with K_c = dF_c/d(z, lambda) and R_c = dF_c/d(p, y) (the chain's rows g_c:
    the equality and inequality rows of the one NLP).
    """

    def __init__(self, fm):
        from .nlp import HybridStructure
        from .statics import get_model

        self.tfm = tfm = get_model(HybridStructure(fm.structure.tube, "tube"), *fm.key[1:])
        ny, npt = tfm.var.size, tfm.par.size
        for name, (start, n) in tfm.var.blocks.items():  # the shared layout the split relies on
            if fm.var.blocks.get(name) != (start, n):  # pragma: no cover - a layout change
                raise RuntimeError(f"sensitivity: tube block {name} differs between the models")
        if any(fm.par.blocks.get(n) != b for n, b in tfm.par.blocks.items()):  # pragma: no cover
            raise RuntimeError("sensitivity: the tube parameters differ between the models")
        self.ny, self.np_tube = ny, npt
        self.n_c = tfm.g_sym.numel()
        self.lam_slice = fm.var.slice("tube_lam")
        yt, pt = tfm.x_sym, tfm.p_sym
        mu = ca.SX.sym("mu", self.n_c)
        ft = ca.vertcat(ca.gradient(tfm.f_sym + ca.dot(mu, tfm.g_sym), yt), tfm.g_sym)
        self.tube = _Buffered(ca.Function("tube_kkt", [yt, pt, mu],
                                          [ca.jacobian(ft, ca.vertcat(yt, mu)), ca.jacobian(ft, pt)]))
        # K_t is banded along the tube once its unknowns are ordered interval by interval: a
        # reverse Cuthill-McKee order of its (symmetric) pattern, found once; the nonzeros are
        # then gathered straight into the permuted CSC arrays (`tube_matrix`)
        row, col, shape = self.tube.patterns[0]
        pattern = sp.csc_matrix((np.arange(1.0, row.size + 1), row, col), shape=shape)
        self.perm = reverse_cuthill_mckee(pattern.tocsr(), symmetric_mode=True)
        permuted = pattern[self.perm][:, self.perm].tocsc()
        permuted.sort_indices()
        self.k_gather = permuted.data.astype(np.int64) - 1
        self.k_indices, self.k_indptr = permuted.indices.copy(), permuted.indptr.copy()
        xs = fm.x_sym
        z_names = [n for n in ("dipoles", "ext_P", "xi") if n in fm.var.blocks]
        self.z_idx = np.concatenate([np.arange(fm.var.size)[fm.var.slice(n)] for n in z_names])
        z = ca.vertcat(*[xs[int(i)] for i in self.z_idx])
        y = xs[:ny]
        rows = ca.vertcat(fm.g_sym[fm.eq_rows], fm.g_sym[fm.ineq_rows])
        self.n_eq = fm.eq_rows.stop - fm.eq_rows.start
        self.nz = z.numel()
        lam = ca.SX.sym("lam", rows.numel())
        fc = ca.vertcat(ca.gradient(fm.f_sym + ca.dot(lam, rows), z), rows)
        # the chain's energy and rows do not involve the tube's multipliers (tube_lam)
        self.chain = _Buffered(ca.Function("chain_kkt", [xs, fm.p_sym, lam],
                                           [ca.densify(ca.jacobian(fc, ca.vertcat(z, lam))),
                                            ca.jacobian(fc, fm.p_sym), ca.jacobian(fc, y), rows]))
        y_out = _output_expr(fm)
        self.out = _Buffered(ca.Function("out_d", [xs, fm.p_sym], [y_out, ca.jacobian(y_out, xs),
                                                                   ca.jacobian(y_out, fm.p_sym)]))


_SEQUENTIAL: dict = {}


def _sequential_functions(fm) -> _SequentialFunctions:
    entry = _SEQUENTIAL.get(id(fm))
    if entry is None or entry[0] is not fm:
        entry = _SEQUENTIAL[id(fm)] = (fm, _SequentialFunctions(fm))
    return entry[1]


def sequential_sensitivity(fm, x, p, lam_g, dp_dw: np.ndarray) -> tuple[np.ndarray, list, list]:
    """dx/dw of the sequential model in two steps (the model's own structure, nlp.py):

    1. the tube alone, d(y, mu)/dw = -K_t^{-1} R_t dp_t/dw (its own KKT matrix, sparse LU),
       with mu the tube's multipliers (the sequential NLP's ``tube_lam``);
    2. the chain on that tube, d(z, lambda_A)/dw = -K_c^{-1} (R_c,p dp/dw + R_c,y dy/dw) (a
       small dense KKT over the chain variables and the equality / strictly active rows).

    Equal to `kkt_sensitivity` on the one sequential NLP (whose tube rows are square in the
    tube variables and multipliers: they fix dy and dmu alone) and faster: two small systems
    instead of one of both sizes. Returns (dx/dw, strictly active labels, weakly active labels).
    """
    fn = _sequential_functions(fm)
    x, p, lam_g = (np.asarray(a, float).ravel() for a in (x, p, lam_g))
    nw = dp_dw.shape[1]
    dx = np.zeros((x.size, nw))
    # 1. the tube alone
    y, mu = x[:fn.ny], x[fn.lam_slice]
    K_t, R_t = fn.tube(y, p[:fn.np_tube], mu)
    rhs = -(R_t @ dp_dw[:fn.np_tube])
    perm = fn.perm
    K_p = sp.csc_matrix((K_t.data[fn.k_gather], fn.k_indices, fn.k_indptr), shape=K_t.shape)
    try:  # banded: no fill-reducing column order needed (partial pivoting stays in the band)
        sol_p = spla.splu(K_p, permc_spec="NATURAL").solve(rhs[perm])
        sol = np.empty_like(sol_p)
        sol[perm] = sol_p
    except RuntimeError:
        try:
            sol = spla.splu(K_t).solve(rhs)
        except RuntimeError as exc:
            raise ProblemError(f"jacobian: the tube's KKT matrix is singular at this equilibrium ({exc})") from None
    dy = sol[:fn.ny]
    dx[:fn.ny] = dy
    dx[fn.lam_slice] = sol[fn.ny:]
    # 2. the chain on the fixed tube
    lam = np.concatenate([lam_g[fm.eq_rows], lam_g[fm.ineq_rows]])
    K_c, R_p, R_y, g = fn.chain(x, p, lam)
    g = g.toarray().ravel()
    ineq = np.arange(fn.n_eq, g.size)
    on = ineq[g[ineq] < ACTIVE_G]
    strict = on[np.abs(lam[on]) > ACTIVE_LAMBDA]
    weak = np.setdiff1d(on, strict)
    keep = np.concatenate([np.arange(fn.nz + fn.n_eq), fn.nz + strict]).astype(int)
    K = K_c.toarray()[np.ix_(keep, keep)]
    R = (R_p @ dp_dw + R_y @ dy)[keep]
    try:
        sol_c = np.linalg.solve(K, -R)
    except np.linalg.LinAlgError:
        raise ProblemError("jacobian: the chain's KKT matrix is singular at this equilibrium") from None
    if not (np.all(np.isfinite(sol)) and np.all(np.isfinite(sol_c))):
        raise ProblemError("jacobian: the KKT matrix is singular at this equilibrium")
    dx[fn.z_idx] = sol_c[:fn.nz]
    labels = fm.mech.ineq_labels
    return dx, [labels[i - fn.n_eq] for i in strict], [labels[i - fn.n_eq] for i in weak]


def sensitivity_at(problem: Problem, fm, x, p, lam_g, names: list[str], one_nlp: bool = False) -> Sensitivity:
    """The output Jacobian at a solved point of ``fm`` (low level: no solve).

    The sequential model goes through `sequential_sensitivity` (the tube alone, then the
    chain); ``one_nlp=True`` takes `kkt_sensitivity` on its one NLP instead (the reference
    the tests compare against: equal to round-off).
    """
    D = parameter_derivative(problem, fm, names)
    if fm.structure.model == "sequential" and not one_nlp:
        dx, strict, weak = sequential_sensitivity(fm, x, p, lam_g, D)
        y, yx, yp = _sequential_functions(fm).out(x, p)
        y = y.toarray()
    else:
        fn = _functions(fm)
        dx, strict, weak = kkt_sensitivity(fm, x, p, lam_g, D)
        y, yx, yp = fn.out(x, p)
        yx, yp = to_scipy(yx), to_scipy(yp)
    J = yx @ dx + yp @ D
    return Sensitivity(output_names(fm), [f"{n} [{unit_of(problem, n)}]" for n in names], np.asarray(J),
                       np.asarray(y).ravel(), strict, weak, D, dx)


def jacobian_object(problem: Problem, model: str = "sequential", wrt=None) -> dict:
    """Solve forward and return the ``jacobian`` JSON object of docs/interface.md."""
    from .solve import ipopt_print_level
    from .statics import _contact_label, result_object, solve_forward

    if model not in ("sequential", "coupled"):
        raise ProblemError(f"--model: {model!r}: the Jacobian needs a mechanics model "
                           "(sequential or coupled)")
    if any(np.any(np.asarray(ld.moment) != 0.0) for ld in problem.loads):
        raise ProblemError("jacobian: point-load moments are re-solved to a fixed point; "
                           "their sensitivity is not implemented")
    names = default_names(problem) if wrt is None else expand_names(problem, wrt)
    import time

    t0 = time.perf_counter()
    with ipopt_print_level(problem.solver.print_level):
        fm, rep, p, nodes_s = solve_forward(problem, model)
    seconds = time.perf_counter() - t0
    fwd = result_object(problem, model, fm, rep, p, nodes_s, seconds)
    out = {"model": model, "status": fwd["status"], "outputs": [], "wrt": [], "matrix": [],
           "units": {"matrix": "output unit / wrt unit (SI)"}}
    if fwd["status"] == "failed" or not rep.success:
        out["reason"] = fwd.get("reason", "the forward solve failed")
        out["forward"] = fwd
        return out
    t1 = time.perf_counter()
    sens = sensitivity_at(problem, fm, rep.x, p, rep.lam_g, names)
    out.update({"outputs": sens.outputs, "wrt": sens.wrt, "matrix": sens.matrix.tolist(),
                "active_contacts": [_contact_label(lab) for lab in sens.active],
                "weakly_active_contacts": [_contact_label(lab) for lab in sens.weakly_active],
                "seconds": time.perf_counter() - t1, "forward": fwd})
    if fwd.get("reason"):
        out["reason"] = fwd["reason"]
    return out


# ---------------------------------------------------------------------- warm steps along a path
class _Dense:
    """A CasADi Function of dense outputs evaluated in place (`Function.buffer`): numpy inputs,
    numpy outputs (copies; a matrix output reshaped from CasADi's column-major order)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.shapes = [fn.sparsity_out(i).shape for i in range(fn.n_out())]
        if any(fn.nnz_out(i) != r * c for i, (r, c) in enumerate(self.shapes)):  # pragma: no cover
            raise RuntimeError("sensitivity: _Dense needs dense outputs")
        self.buf, self.eval = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        for buf, a in zip(self.args, args, strict=True):
            buf[:] = a
        self.eval()
        return [r.reshape(c, n).T.copy() if c > 1 else r.copy()
                for r, (n, c) in zip(self.res, self.shapes, strict=True)]


def _cached(store: dict, fm, build):
    """``build(fm)``, made once per model and kept in ``store`` (keyed by identity)."""
    entry = store.get(id(fm))
    if entry is None or entry[0] is not fm:
        entry = store[id(fm)] = (fm, build(fm))
    return entry[1]


_OUTPUT_FUNCTIONS: dict = {}


def output_values(fm, x, p) -> np.ndarray:
    """tip, tip_direction and tube_tip_proxy (the rows of `output_names`, SI) at the point
    (x, p) of ``fm``'s NLP: the values `statics.result_object` reports, without the result."""
    fn = _cached(_OUTPUT_FUNCTIONS, fm, lambda m: _Dense(ca.Function("out", [m.x_sym, m.p_sym],
                                                                      [ca.densify(_output_expr(m))])))
    return fn(np.asarray(x, float), np.asarray(p, float))[0]


class _TubeNewton:
    """The tube-alone KKT residual F_t(y, mu; p_t) = [grad_y (U_t / E_ref + mu^T c) ; c] and
    its Jacobian K_t (the matrix of `sequential_sensitivity`, step 1), built once; ``lu``
    keeps the last factorisation (reused by the next call while it converges fast)."""

    def __init__(self, fm):
        fn = _sequential_functions(fm)
        tfm = fn.tfm
        yt, pt = tfm.x_sym, tfm.p_sym
        mu = ca.SX.sym("mu", fn.n_c)
        ft = ca.vertcat(ca.gradient(tfm.f_sym + ca.dot(mu, tfm.g_sym), yt), tfm.g_sym)
        self.residual = _Dense(ca.Function("tube_F", [yt, pt, mu], [ca.densify(ft)]))
        self.matrix = _Buffered(ca.Function("tube_K", [yt, pt, mu], [ca.jacobian(ft, ca.vertcat(yt, mu))]))
        mine, theirs = self.matrix.patterns[0], fn.tube.patterns[0]  # the gather order of K_t
        if not all(np.array_equal(a, b) for a, b in zip(mine[:2], theirs[:2], strict=True)):  # pragma: no cover
            raise RuntimeError("sensitivity: the tube's KKT pattern differs from the sensitivity's")
        self.lu = None


_TUBE_NEWTON: dict = {}

NEWTON_TOL = 1e-12
"""`tube_newton` and `chain_newton` stop when the largest KKT residual (dimensionless: energies
in EI / L, lengths in L) is below this (IPOPT's tolerance here is 1e-10)."""


def tube_newton(fm, y, mu, p_tube, tol: float = NEWTON_TOL,
                max_iter: int = 8) -> tuple[np.ndarray, np.ndarray, int, float] | None:
    """Newton's method on the tube alone's KKT system, F_t(y, mu; p_t) = 0 (the stationarity
    of U_t on the kinematics c = 0, paper eq. 7; `sequential_sensitivity`, step 1).

    ``fm`` is the sequential `ForwardModel`, (y, mu) a start (e.g. the last solution moved
    by its sensitivity, a first-order predictor) and ``p_tube`` the tube's parameter vector.
    The tube alone has only equality constraints, so a Newton step on the KKT system is
    IPOPT's step without the barrier. The banded K_t is factorised as in
    `sequential_sensitivity`; the factorisation of the last call (a nearby point) is reused
    as long as each step cuts the residual at least tenfold (a chord step), else K_t is
    factorised afresh at the current point. Returns (y, mu, steps, max |F_t|), or None when
    the residual does not fall below ``tol`` within ``max_iter`` steps or grows (the caller
    falls back to IPOPT). Newton finds any stationary point: stability is the caller's test.
    """
    fn = _sequential_functions(fm)
    nt = _cached(_TUBE_NEWTON, fm, _TubeNewton)
    z = np.concatenate([np.asarray(y, float), np.asarray(mu, float)])
    ny, perm = fn.ny, fn.perm
    p_tube = np.asarray(p_tube, float)
    last, fresh = math.inf, False
    for it in range(max_iter + 1):
        F = nt.residual(z[:ny], p_tube, z[ny:])[0]
        r = float(np.max(np.abs(F)))
        if not math.isfinite(r):
            return None
        if r <= tol:
            return z[:ny], z[ny:], it, r
        if it == max_iter or (fresh and r > 0.5 * last):
            return None  # not converging even with a fresh factorisation
        if nt.lu is None or r > 0.1 * last:  # refactorise at the current point
            K = nt.matrix(z[:ny], p_tube, z[ny:])[0]
            K_p = sp.csc_matrix((K.data[fn.k_gather], fn.k_indices, fn.k_indptr), shape=K.shape)
            try:
                nt.lu = spla.splu(K_p, permc_spec="NATURAL")
            except RuntimeError:
                nt.lu = None
                return None
            fresh = True
        else:
            fresh = False
        last = r
        step = np.empty_like(z)
        step[perm] = nt.lu.solve(-F[perm])
        z = z + step
    return None  # pragma: no cover - the loop returns


def chain_newton(fm, x, p, lam_chain) -> tuple[np.ndarray, np.ndarray, float, int, float] | None:
    """Newton's method on the chain's KKT system on the fixed tube of ``x`` with the active set
    held: the equality rows and the inequality (contact) rows strictly active in ``lam_chain``
    (the last solution's chain multipliers, [equality rows ; inequality rows], IPOPT's signs:
    lambda < 0 on a closed contact g >= 0) are kept, the others have lambda = 0
    (`statics.ForwardModel.chain_newton_root`, `hybrid_casadi.newton.KKTNewton`).

    At the converged point the held active set is checked as the KKT conditions ask: every
    open contact has g >= 0 and every closed one lambda <= 0; a contact that would open or
    close (the active set changes) returns None, as does no convergence (the caller then
    solves the chain's NLP by IPOPT, which finds the new active set). Returns (chain
    variables z, multipliers lambda, energy U_c / E_ref, steps, max residual) or None.
    """
    return fm.chain_newton_root(x, p, lam_chain)


def kkt_newton(fm, x, p, lam_g) -> tuple[np.ndarray, np.ndarray, int, float] | None:
    """Newton's method on the KKT system of ``fm``'s whole NLP (the coupled model's, or the
    tube's) with the active set of ``lam_g`` held: every equality row and the inequality
    (contact) rows with lambda < 0 (IPOPT's sign for a closed g >= 0); the other rows get
    lambda = 0 (`hybrid_casadi.newton.SparseKKTNewton`: the solver's own derivatives, the KKT
    matrix in a reverse Cuthill-McKee order, chord steps on the last factorisation).

    At convergence the held active set is checked (open contacts g >= 0, closed ones lambda
    <= 0); an active-set change or no convergence returns None (the caller solves by IPOPT).
    Returns (x, lambda_g, steps, max residual) or None. Stability is the caller's test.
    """
    out = fm.nlp.newton_root(x, p, lam_g)
    if out is None:
        return None
    x, lam, _, steps, residual = out
    return x, lam, steps, residual


STEP_IPOPT = {"ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0}
"""IPOPT options of `step_solve` on top of `CompiledNLP`'s warm ones: MUMPS without its
scaling, which a warm step from a converged neighbour does not need (the coupled plant of
scripts/control_demo.py: 3 iterations either way, about 15 % less time, the same answers to
1e-14 m; docs/sensitivity.md)."""

_STEP_SOLVERS: dict = {}


def step_solve(nlp, x0, p, lam_g0, lam_x0) -> SolveReport:
    """One warm IPOPT solve of a `CompiledNLP` for a small step along a path (a control loop):
    its warm options (capped at `solve.WARM_MAX_ITER` iterations) plus `STEP_IPOPT`, its own
    derivative functions, the same `SolveReport`. The solver is built once per NLP."""
    from . import interrupts
    from .solve import SUCCESS

    entry = _STEP_SOLVERS.get(id(nlp))
    if entry is None or entry[0] is not nlp:
        options = nlp._kind_options("warm")
        options.update(STEP_IPOPT)
        entry = _STEP_SOLVERS[id(nlp)] = (nlp, ca.nlpsol("solver_step", "ipopt", nlp._nlp, options))
    solver = entry[1]
    t0 = time.perf_counter()
    sol = solver(x0=x0, p=p, lbg=nlp.lbg, ubg=nlp.ubg, lam_g0=lam_g0, lam_x0=lam_x0)
    seconds = time.perf_counter() - t0
    interrupts.check()  # CasADi swallows a KeyboardInterrupt raised inside IPOPT
    stats = solver.stats()
    g = np.asarray(sol["g"]).ravel()
    viol = np.maximum(nlp.lbg - g, 0) + np.maximum(g - nlp.ubg, 0)
    return SolveReport(x=np.asarray(sol["x"]).ravel(), lam_g=np.asarray(sol["lam_g"]).ravel(),
                       lam_x=np.asarray(sol["lam_x"]).ravel(), f=float(sol["f"]),
                       success=stats["return_status"] in SUCCESS, status=stats["return_status"],
                       iterations=int(stats.get("iter_count", -1)), seconds=seconds,
                       max_violation=float(viol.max()) if viol.size else 0.0)


def sequential_warm_step(problem: Problem, fm, nodes_s, rep, x_start=None,
                         newton: bool = True) -> tuple[SolveReport, np.ndarray, int, int] | None:
    """The sequential equilibrium at ``problem``'s parameters, warm from a solved nearby point.

    ``rep`` is the last report of the sequential ``fm`` (from `statics.solve_forward` or this
    function; its ``lam_g`` carries the chain rows' multipliers), ``x_start`` a start for the NLP variables
    (default ``rep.x``; a first-order predictor ``rep.x + dx dw`` from `Sensitivity.dx`). The
    tube alone is solved by `tube_newton` (``newton=False``: IPOPT warm from the start and its
    multipliers mu), then the chain on it by its small NLP warm from ``rep``'s chain
    multipliers (`ForwardModel.chain_solve`; with ``newton``, first `chain_newton` on the last
    active set, IPOPT only when the active set changes), combined as
    `ForwardModel.sequential_report` does. Returns (report, parameter vector, tube
    iterations, chain iterations) or None when a solve fails (the caller re-solves cold).
    Neither stability nor the discretisation error is judged here (`ForwardModel.judge`,
    `statics.discretisation_error`).
    """
    fn = _sequential_functions(fm)
    tfm = fn.tfm
    x0 = np.array(rep.x if x_start is None else x_start, float)
    p_tube = tfm.parameters(problem, nodes_s)
    p = fm.parameters(problem, nodes_s)
    ny = fn.ny
    if newton:
        out = tube_newton(fm, x0[:ny], x0[fn.lam_slice], p_tube)
        if out is None:
            return None
        y, mu, iterations, residual = out
        tube_rep = SolveReport(x=y, lam_g=mu, lam_x=np.zeros(ny), f=math.nan, success=True,
                               status="Newton", iterations=iterations, seconds=0.0, max_violation=residual)
    else:
        tube_rep = tfm.nlp.solve(x0[:ny], p_tube, lam_g0=x0[fn.lam_slice], lam_x0=np.zeros(ny))
        if not tube_rep.success:
            return None
    x0[:ny] = tube_rep.x
    x0[fn.lam_slice] = tube_rep.lam_g
    # the chain rows' multipliers ([equality ; inequality], as `sequential_report` stores them)
    lam_chain = np.concatenate([rep.lam_g[fm.eq_rows], rep.lam_g[fm.ineq_rows]])
    lam_x_chain = getattr(rep, "chain_lam_x", None)
    # warm: Newton on the chain's KKT conditions with the last active set first, IPOPT when
    # that active set changes (`ForwardModel.chain_solve`); ``newton=False``: IPOPT only
    chain_rep = fm.chain_solve(x0, p, lam_chain0=lam_chain, lam_x0=lam_x_chain, fast=newton)
    if not chain_rep.success:
        return None
    out_rep = fm.sequential_report(x0, p, tube_rep, chain_rep)
    if not out_rep.success or out_rep.max_violation > 1e-8:
        return None
    return out_rep, p, tube_rep.iterations, chain_rep.iterations


# ---------------------------------------------------------------------- result object
from .results import ForwardResult, Result  # noqa: E402 - after the numerics, as in the API


class JacobianResult(Result):
    """A Jacobian (``hybrid-casadi jacobian --json``): ``outputs`` and ``wrt`` (names with
    units), ``matrix`` (rows = outputs, SI units), ``forward`` (the solve it was taken at)."""

    @property
    def outputs(self) -> list[str]:
        return list(self.data["outputs"])

    @property
    def wrt(self) -> list[str]:
        return list(self.data["wrt"])

    @property
    def matrix(self) -> np.ndarray:
        return np.asarray(self.data["matrix"], dtype=float).reshape(len(self.outputs), len(self.wrt))

    @property
    def forward(self) -> ForwardResult:
        return ForwardResult(self.data["forward"])

    def column(self, name: str) -> np.ndarray:
        """The column of one `wrt` name (with or without its unit)."""
        for k, w in enumerate(self.wrt):
            if w == name or w.rsplit(" [", 1)[0] == name:
                return self.matrix[:, k]
        raise KeyError(name)

    def __repr__(self) -> str:
        return f"JacobianResult({self.status!r}, {len(self.outputs)} outputs x {len(self.wrt)} wrt)"
