"""Probe: what condensing the tube interval by interval costs in derivatives (docs/performance.md,
'The rod condensed interval by interval').

The package's tube (`hybrid_casadi/tube.py`) carries, per interval, the node state (7), two
Gauss stage states (14) and two stage strains (12), with 21 collocation rows. The condensed
alternative keeps the node state and the strains only and maps the node state to the next
one by a fourth-order Magnus step on SE(3) (7 rows):

    x_{j+1} = x_j exp(Omega),  Omega = h/2 (xi_1 + xi_2) + sqrt(3) h^2 / 12 [xi_1, xi_2]

with the SE(3) exponential as power series in |omega|^2 (smooth at zero). It halves the KKT
system, but every row becomes a dense function of 19 unknowns. This script builds both
interval functions (the package's, and the Magnus one defined here) and reports, per
interval, the SX instruction counts of the rows, their Jacobian and the Hessian of the
interval's Lagrangian (the rows weighted by symbolic multipliers, plus the gravity term), and
the Magnus step's local error against an adaptive integration of the same linear strain
field (the ratio per halving of h: 32 for a fifth-order local error).

    PYTHONPATH=. python scripts/probe_condensed.py [--terms 10]
"""

from __future__ import annotations

import argparse
import math

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from hybrid_casadi.rotations import quat_mul, quat_to_rot, quat_to_rot_np
from hybrid_casadi.tube import GAUSS_C, _interval_function


def _series(coefficients, x):
    out = coefficients[-1]
    for c in reversed(coefficients[:-1]):
        out = out * x + c
    return out


def magnus_step(terms: int) -> ca.Function:
    """(x_j (7), W (6 x 2), h) -> x_{j+1}: the condensed interval map."""
    cos_half = [(-1) ** k / (4**k * math.factorial(2 * k)) for k in range(terms)]
    sin_half = [(-1) ** k / (2 ** (2 * k + 1) * math.factorial(2 * k + 1)) for k in range(terms)]
    b1 = [(-1) ** k / math.factorial(2 * k + 2) for k in range(terms)]
    b2 = [(-1) ** k / math.factorial(2 * k + 3) for k in range(terms)]
    x, W, h = ca.SX.sym("x", 7), ca.SX.sym("W", 6, 2), ca.SX.sym("h")
    c1, c2 = GAUSS_C
    w1, w2 = W[:, 0], W[:, 1]
    slope = (w2 - w1) / (c2 - c1)
    w0 = w1 - c1 * slope
    mid = w0 + 0.5 * slope
    bracket = ca.vertcat(ca.cross(w0[3:], slope[:3]) - ca.cross(slope[3:], w0[:3]), ca.cross(w0[3:], slope[3:]))
    om = h * mid + h**2 / 12 * bracket  # = h/2 (xi_1 + xi_2) + sqrt(3) h^2/12 [xi_1, xi_2]
    nu, omega = om[:3], om[3:]
    t2 = ca.dot(omega, omega)
    e = ca.vertcat(_series(cos_half, t2), _series(sin_half, t2) * omega)
    wn = ca.cross(omega, nu)
    v = nu + _series(b1, t2) * wn + _series(b2, t2) * ca.cross(omega, wn)
    out = ca.vertcat(x[:3] + ca.mtimes(quat_to_rot(x[3:]), v), quat_mul(x[3:], e))
    return ca.Function("magnus_step", [x, W, h], [out])


def reference_step(x0, W, h):
    """The step by DOP853 (rtol 1e-13) of p' = R v, R' = R [u]x, strains linear through W."""
    c1, c2 = GAUSS_C

    def rhs(t, y):
        xi = W[:, 0] + (t - c1) / (c2 - c1) * (W[:, 1] - W[:, 0])
        R = y[3:].reshape(3, 3)
        u = xi[3:]
        U = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        return h * np.concatenate([R @ xi[:3], (R @ U).ravel()])

    sol = solve_ivp(rhs, (0.0, 1.0), np.concatenate([x0[:3], quat_to_rot_np(x0[3:]).ravel()]),
                    method="DOP853", rtol=1e-13, atol=1e-15)
    return sol.y[:3, -1], sol.y[3:, -1].reshape(3, 3)


def counts(rows: ca.SX, unknowns: ca.SX, lagrangian: ca.SX, symbols: list) -> tuple[int, int, int]:
    f = ca.Function("rows", symbols, [rows])
    jac = ca.Function("rows_jacobian", symbols, [ca.jacobian(rows, unknowns)])
    hess = ca.Function("lagrangian_hessian", symbols, [ca.hessian(lagrangian, unknowns)[0]])
    return f.n_instructions(), jac.n_instructions(), hess.n_instructions()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--terms", type=int, default=10, help="series terms of the SE(3) exponential")
    args = ap.parse_args()
    # the package's interval (two-stage Gauss collocation), one tendon, gravity on
    gauss = _interval_function(1)
    sym = [ca.SX.sym(gauss.name_in(i), gauss.sparsity_in(i)) for i in range(gauss.n_in())]
    out = gauss(*sym)
    lam = ca.SX.sym("lam", out[0].numel())
    unknowns = ca.vertcat(sym[0], ca.vec(sym[2]), ca.vec(sym[3]), sym[1])  # x_j, Y, W, x_{j+1}
    g_counts = counts(out[0], unknowns, ca.dot(lam, out[0]) + out[3], [*sym, lam])
    # the condensed interval: the rows x_{j+1} - step(x_j, W), gravity at the step's end node
    step = magnus_step(args.terms)
    x, xn, W, h = ca.SX.sym("x", 7), ca.SX.sym("xn", 7), ca.SX.sym("W", 6, 2), ca.SX.sym("h")
    end = step(x, W, h)
    rows = xn - end
    lam7 = ca.SX.sym("lam", 7)
    gravity = ca.dot(ca.DM([0.0, -9.81, 0.0]), 0.5 * (x[:3] + end[:3]))  # a stand-in of the same reach
    m_counts = counts(rows, ca.vertcat(x, ca.vec(W), xn), ca.dot(lam7, rows) + gravity, [x, xn, W, h, lam7])
    print("per interval: unknowns / rows; SX instructions of the rows, their Jacobian, the Lagrangian's Hessian")
    print(f"  Gauss collocation (package): 33 / 21; {g_counts[0]}, {g_counts[1]}, {g_counts[2]}")
    print(f"  condensed (Magnus, {args.terms} series terms): 19 / 7; {m_counts[0]}, {m_counts[1]}, {m_counts[2]}")
    rng = np.random.default_rng(5)
    q0 = rng.normal(size=4)
    x0 = np.concatenate([rng.normal(size=3), q0 / np.linalg.norm(q0)])
    base, slope = rng.normal(size=6), rng.normal(size=6)
    base[2] += 1.0
    errors = []
    for hh in (0.4, 0.2, 0.1):
        Wn = np.stack([base, base + hh * slope], axis=1)
        x1 = np.asarray(step(x0, Wn, hh)).ravel()
        p_ref, R_ref = reference_step(x0, Wn, hh)
        errors.append(max(np.linalg.norm(x1[:3] - p_ref), np.linalg.norm(quat_to_rot_np(x1[3:]) - R_ref)))
    ratios = [a / b for a, b in zip(errors[:-1], errors[1:], strict=True)]
    print("Magnus step, local error at h = 0.4 / 0.2 / 0.1:", ", ".join(f"{e:.2e}" for e in errors),
          "| ratios", ", ".join(f"{r:.1f}" for r in ratios), "(32: fifth order)")


if __name__ == "__main__":
    main()
