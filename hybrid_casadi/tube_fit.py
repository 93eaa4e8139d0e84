"""The sequential model's tube as a fitted function of its inputs, for the inverse kinematics.

In the sequential model the chain cannot load the tube (paper III-A: the tube is solved
first, the chain on its tip), so the tube's equilibrium on a grid is a function of the
tendon tension tau and the base rotation phi alone (gravity is not along the base's z axis,
so phi matters), and the insertion only translates it along world z. For a one-tendon tube
the node states X_j = (p_j / L, q_j), j = 1..n, in the base frame are fitted by a tensor
product of Chebyshev polynomials T_k of the tension on [0, tau_max] and a Fourier series of
the rotation,

    X_j^base(tau, phi) = sum_{k <= D_tau} sum_m c_{k m j} T_k(2 tau / tau_max - 1) F_m(phi),
    F = (1, cos phi, sin phi, ..., cos D_phi phi, sin D_phi phi),

interpolating the tube solved alone (`statics`, the package's collocation on the IK's grid)
at the Chebyshev points of the tension times equally spaced rotations, and checked against
more tube solves between those samples (`build_fit`, `FIT_TOLERANCE`). In the world frame

    p_j = p_base + (0, 0, insertion) + R_z(phi) L X_j^base[:3],   q_j = q_z(phi) * X_j^base[3:].

`ik.IKModel` (``IKStructure.tube_fit``) then replaces the tube's 1000-odd equilibrium rows
by the 7 n rows X_j - X_j^fit(tau, phi, insertion) = 0: the node states stay unknowns, so
the warm steps' lean Hessian leaves out only the external field's curvature, as with the
tube's rows. The answer is still judged by the forward re-solve of the found inputs (the
round trip, with the tube's own equations), never by the fit. docs/performance.md, 'The
sequential IK on a fitted tube', has the measurements.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from .nlp import HybridStructure
from .params import Problem
from .rotations import quat_mul, quat_to_rot, rot_z_np

DEGREES = (12, 3)
"""Degrees (D_tau, D_phi) of the fit: 13 Chebyshev points of the tension times 7 rotations,
91 tube solves and 24 more to check it (0.9 s on `problems/dexterity.toml`'s 10-interval IK
grid). Between the samples the fit is within 3.6e-10 m (quaternions 2.3e-9) of the tube
solves there; degrees (16, 4) give 3.1e-12 m in twice the time and cost the IK's derivatives
0.3 ms an iteration more, (12, 2) 4.6e-8 m (the rotation's degree bounds it; 2026-12-21)."""

FIT_TOLERANCE = 1e-9
"""Largest position error (m) of the fit at the check points for it to be used; otherwise the
IK keeps the tube's equilibrium rows. A thousandth of a micrometre: the forward re-solve of an
IK answer then starts within that of its own equilibrium."""

_FITS: dict = {}


@dataclass(frozen=True)
class TubeFit:
    """A fit of the tube's node states (base frame; positions / L, quaternions).

    ``coefficients`` (number of basis functions, 7 n) multiply `basis`; ``max_tension`` (N)
    is the tension range's end; ``error`` (m) the largest position error at the check points,
    ``quaternion_error`` the largest quaternion error there; ``seconds`` the time to build it."""

    coefficients: np.ndarray
    max_tension: float
    degrees: tuple[int, int]
    error: float
    quaternion_error: float
    seconds: float
    samples: int


def basis(tau, phi, max_tension: float, degrees=DEGREES, lib=np) -> list:
    """The tensor-product basis T_k(2 tau / tau_max - 1) F_m(phi), the tension's index slowest.

    Examples
    --------
    >>> len(basis(1.0, 0.3, 4.0, (2, 1)))
    9
    """
    d_tau, d_phi = degrees
    t = 2 * tau / max_tension - 1
    cheb = [1 + 0 * t, t]
    for _ in range(2, d_tau + 1):
        cheb.append(2 * t * cheb[-1] - cheb[-2])
    fourier = [1 + 0 * phi]
    for m in range(1, d_phi + 1):
        fourier += [lib.cos(m * phi), lib.sin(m * phi)]
    return [a * b for a in cheb[: d_tau + 1] for b in fourier]


def chebyshev_points(count: int, max_tension: float) -> np.ndarray:
    """The Chebyshev points of the first kind on [0, max_tension], ascending (N).

    Examples
    --------
    >>> chebyshev_points(3, 2.0).round(4)
    array([0.134, 1.   , 1.866])
    """
    return max_tension * (1 - np.cos(np.pi * (np.arange(count) + 0.5) / count)) / 2


def fit_range(problem: Problem) -> float:
    """The tension range's end (N): the IK's bound, or the file's tension if that is larger
    (a tension that is not free keeps its file value)."""
    return max(problem.ik.max_tension, *(t.tension for t in problem.tube.tendons))


def _at_origin(problem: Problem) -> Problem:
    return replace(problem, tube=replace(problem.tube, base_position=(0.0, 0.0, 0.0), base_rotation=0.0))


def tube_model(problem: Problem, structure: HybridStructure):
    """The forward model of the structure's tube alone (`statics.get_model`, cached)."""
    from .statics import get_model

    opts = problem.solver
    return get_model(HybridStructure(structure.tube, "tube"), opts.tolerance, opts.max_iterations)


def sample_states(problem: Problem, structure: HybridStructure, nodes_s, tensions, rotations) -> np.ndarray:
    """The tube alone on the grid at every (tension, rotation): node states 1..n in the base
    frame, (len(tensions), len(rotations), 7 n), node by node (p / L, q). Each solve starts warm
    from the one before (the tensions swept up and down in turn), the first one cold, so the
    samples do not depend on what the process solved before. Raises RuntimeError when a tube
    solve fails."""
    from .statics import _solve_tube_alone

    at_origin = _at_origin(problem)
    tube_fm = tube_model(problem, structure)
    kept, tube_fm.last = tube_fm.last, None
    L = problem.tube.length
    out = np.zeros((len(tensions), len(rotations), 7 * structure.tube.intervals))
    try:
        for a, phi in enumerate(rotations):
            order = range(len(tensions)) if a % 2 == 0 else range(len(tensions) - 1, -1, -1)
            for k in order:
                prob = at_origin.with_tensions([float(tensions[k])])
                prob = replace(prob, tube=replace(prob.tube, base_rotation=float(phi)))
                rep, p = _solve_tube_alone(prob, tube_fm, nodes_s, True)
                if not rep.success:
                    raise RuntimeError(f"the tube alone at tension {tensions[k]:.4g} N, rotation {phi:.4g} rad: "
                                       f"IPOPT {rep.status}")
                ev = tube_fm.evaluate(rep.x, p)
                node_p, node_q = np.asarray(ev["node_p"])[:, 1:], np.asarray(ev["node_q"])[:, 1:]
                qz_inv = np.array([math.cos(phi / 2), 0.0, 0.0, -math.sin(phi / 2)])
                local_p = rot_z_np(-phi) @ node_p / L
                local_q = np.stack([np.asarray(quat_mul(qz_inv, node_q[:, j])).ravel()
                                    for j in range(node_q.shape[1])], axis=1)
                out[k, a] = np.concatenate([local_p, local_q]).T.ravel()
    finally:
        tube_fm.last = kept
    return out


def _check_error(fit_values: np.ndarray, solved: np.ndarray, length: float) -> tuple[float, float]:
    diff = (fit_values - solved).reshape(-1, 7)
    return float(np.abs(diff[:, :3]).max() * length), float(np.abs(diff[:, 3:]).max())


def build_fit(problem: Problem, structure: HybridStructure, nodes_s, degrees=DEGREES) -> TubeFit:
    """Fit the tube's node states on the grid (`sample_states` at the interpolation points,
    then its error at points between them: every other midpoint of the tensions times the
    rotations' midpoints). Raises RuntimeError when a tube solve fails."""
    t0 = time.perf_counter()
    tmax = fit_range(problem)
    d_tau, d_phi = degrees
    tensions = chebyshev_points(d_tau + 1, tmax)
    rotations = 2 * math.pi * np.arange(2 * d_phi + 1) / (2 * d_phi + 1)
    table = sample_states(problem, structure, nodes_s, tensions, rotations)
    A = np.array([basis(t, ph, tmax, degrees) for t in tensions for ph in rotations], float)
    coef = np.linalg.solve(A, table.reshape(len(tensions) * len(rotations), -1))
    mid_t = (0.5 * (tensions[:-1] + tensions[1:]))[::2]
    mid_r = (rotations + math.pi / len(rotations))[::2]
    check = sample_states(problem, structure, nodes_s, mid_t, mid_r)
    B = np.array([basis(t, ph, tmax, degrees) for t in mid_t for ph in mid_r], float)
    err_p, err_q = _check_error(B @ coef, check.reshape(len(mid_t) * len(mid_r), -1), problem.tube.length)
    return TubeFit(coef, tmax, tuple(degrees), err_p, err_q, time.perf_counter() - t0,
                   table.shape[0] * table.shape[1] + check.shape[0] * check.shape[1])


def _key(problem: Problem, structure: HybridStructure, nodes_s) -> tuple:
    """What the fit depends on: the tube model's parameters at the origin (tension 0, rotation 0),
    the grid and the tension range."""
    tube_fm = tube_model(problem, structure)
    p = tube_fm.parameters(_at_origin(problem).with_tensions([0.0]), nodes_s)
    return structure.tube, np.asarray(p, float).tobytes(), np.asarray(nodes_s, float).tobytes(), fit_range(problem)


def fit_for(problem: Problem, structure: HybridStructure, nodes_s) -> TubeFit | None:
    """The tube fit of this problem's tube on this grid (built once, then cached), or None
    when it cannot serve: not one tendon, a tube solve failed, or its error at the check
    points exceeds `FIT_TOLERANCE`.

    Examples
    --------
    >>> from hybrid_casadi.nlp import structure_for
    >>> from hybrid_casadi.problem import load_problem
    >>> p = load_problem("problems/paper.toml", ["solver.nodes=10"])
    >>> hs, nodes_s = structure_for(p, "sequential")
    >>> fit = fit_for(p, hs, nodes_s)
    >>> bool(fit.error < FIT_TOLERANCE), fit.coefficients.shape   # m; (basis, 7 x 10 node states)
    (True, (91, 70))
    """
    if structure.model != "sequential" or structure.tube.tendons != 1:
        return None
    key = _key(problem, structure, nodes_s)
    if key not in _FITS:
        try:
            fit = build_fit(problem, structure, nodes_s)
        except RuntimeError:
            fit = None
        _FITS[key] = fit if fit is not None and fit.error <= FIT_TOLERANCE and fit.quaternion_error <= \
            FIT_TOLERANCE / problem.tube.length else None
    return _FITS[key]


def fitted_node_states(coefficients, tau, phi, base_position, intervals: int, max_tension, degrees=DEGREES):
    """CasADi: the fit's world node states 1..n, node by node (p / L, q), 7 n x 1.

    ``coefficients`` is (number of basis functions, 7 n) (a parameter of the NLP),
    ``base_position`` the base's position / L with the insertion added."""
    local = ca.mtimes(coefficients.T, ca.vertcat(*basis(tau, phi, max_tension, degrees, ca)))
    qz = ca.vertcat(ca.cos(phi / 2), 0, 0, ca.sin(phi / 2))
    Rz = quat_to_rot(qz)
    states = []
    for j in range(intervals):
        lp, lq = local[7 * j:7 * j + 3], local[7 * j + 3:7 * j + 7]
        states.append(ca.vertcat(base_position + ca.mtimes(Rz, lp), quat_mul(qz, lq)))
    return ca.vertcat(*states)


def basis_size(degrees=DEGREES) -> int:
    """The number of basis functions, (D_tau + 1)(2 D_phi + 1)."""
    return (degrees[0] + 1) * (2 * degrees[1] + 1)
