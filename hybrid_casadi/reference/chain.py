"""Independent reference for the ball chain: its energy and an unconstrained minimiser.

Written with numpy/scipy only, none of the package's numerics (only a `Problem`'s numbers
are read), so that it can referee `hybrid_casadi.chain` and the NLPs of `hybrid_casadi.nlp`
(tests/test_chain.py, tests/test_physics.py, tests/test_hybrid.py, scripts/bench_hybrid.py).

* `ChainRef`: the chain's data and energy U = U_e + U_b + U_g (point dipoles,
  mu0 = 4e-7 pi, mu = Br V / mu0, the external magnet a point dipole of moment
  mu_e * direction), and the forces -dU/dP by complex step;
* `ChainMin`: the chain's equilibrium with the inside balls held, by an unconstrained
  minimisation over two spherical angles per extended link (each extended ball = previous
  + d * unit vector) and two per dipole; gradients by complex step (exact to rounding),
  BFGS then a Newton polish on a finite-difference Hessian of the exact gradient;
* `straight_start`: the closed-form start (the chain straight along the field at the tube
  tip).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

MU0_REF = 4e-7 * math.pi


# ---------------------------------------------------------------------------------------
# Independent chain energy (numpy, complex-step safe, batched over a leading axis)
# ---------------------------------------------------------------------------------------
def b_dipole(r, m):
    """Point-dipole field mu0/(4 pi |r|^3) (3 r^ (r^ . m) - m), r and m of shape (..., 3)."""
    r2 = np.sum(r * r, axis=-1)[..., None]
    rm = np.sum(r * m, axis=-1)[..., None]
    return MU0_REF / (4 * np.pi) * (3 * r * rm / r2 - m) / (r2 * np.sqrt(r2))


class ChainRef:
    """The chain's data and energy, read from a `Problem` (only its numbers)."""

    def __init__(self, prob):
        c, m = prob.chain, prob.magnet
        self.d = c.ball_diameter
        self.mu = c.remanence * (math.pi * c.ball_diameter**3 / 6) / MU0_REF
        self.mb = c.ball_mass
        self.g = np.asarray(prob.environment.gravity, float)
        self.n_all, self.n_ext = c.total_balls, c.extended_balls
        self.n_in = self.n_all - self.n_ext
        self.sign = 1.0 if c.polarity == "distal" else -1.0
        self.pe = np.asarray(m.position, float)
        vol_e = math.pi * m.diameter**2 / 4 * m.length
        self.me = m.remanence * vol_e / MU0_REF * np.asarray(m.direction, float)
        self.me = self.me / np.linalg.norm(m.direction)
        if m.field != "dipole":
            raise ValueError("the reference minimiser uses the dipole model of the magnet")
        self.e0 = MU0_REF * self.mu**2 / (4 * np.pi * self.d**3)  # energy scale, J
        self.I, self.J = np.triu_indices(self.n_all, 1)

    def b_ext(self, P):
        return b_dipole(P - self.pe, self.me)

    def parts(self, P, M):
        """Energy parts (J) for positions P and unit dipoles M of shape (..., N, 3)."""
        ue = -self.mu * np.sum(M * self.b_ext(P), axis=(-1, -2))
        ub = -self.mu * np.sum(M[..., self.I, :] * b_dipole(P[..., self.I, :] - P[..., self.J, :],
                                                            self.mu * M[..., self.J, :]),
                               axis=(-1, -2))
        ug = -self.mb * np.sum(P @ self.g, axis=-1)
        return {"magnetic_external": ue, "magnetic_internal": ub, "gravitational": ug}

    def energy(self, P, M):
        return sum(self.parts(P, M).values())

    def forces(self, P, M):
        """-dU/dP_i (N, 3) by complex step: magnetic + gravity force on every ball."""
        n = P.shape[0]
        h = 1e-30
        Z = np.repeat(P[None].astype(complex), 3 * n, axis=0)
        Z.reshape(3 * n, 3 * n)[np.arange(3 * n), np.arange(3 * n)] += 1j * h
        Mz = np.repeat(M[None].astype(complex), 3 * n, axis=0)
        return -(self.energy(Z, Mz).imag / h).reshape(n, 3)


def frame(u):
    """Orthonormal rows (e1, e2, e3) with e1 along u."""
    e1 = np.asarray(u, float) / np.linalg.norm(u)
    helper = np.eye(3)[int(np.argmin(np.abs(e1)))]
    e2 = np.cross(e1, helper)
    e2 /= np.linalg.norm(e2)
    return np.array([e1, e2, np.cross(e1, e2)])


def spherical(frames, a, b):
    """Unit vectors cos a cos b e1 + cos a sin b e2 + sin a e3 (batched over leading axes)."""
    ca_, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    return ((ca_ * cb)[..., None] * frames[:, 0] + (ca_ * sb)[..., None] * frames[:, 1]
            + sa[..., None] * frames[:, 2])


class ChainMin:
    """Unconstrained minimisation of the chain energy with the inside balls held."""

    def __init__(self, ref: ChainRef, P_in, link_dirs, dipoles):
        self.ref = ref
        self.P_in = np.asarray(P_in, float)
        self.set_frames(link_dirs, dipoles)

    def set_frames(self, link_dirs, dipoles):
        self.Fl = np.array([frame(u) for u in link_dirs]).reshape(-1, 3, 3)
        self.Fd = np.array([frame(u) for u in dipoles])

    def config(self, x):
        """x (..., 2 n_ext + 2 N) -> positions (..., N, 3), dipoles (..., N, 3)."""
        r = self.ref
        ne, n = r.n_ext, r.n_all
        x = np.asarray(x)
        links = spherical(self.Fl, x[..., :ne], x[..., ne:2 * ne])
        M = spherical(self.Fd, x[..., 2 * ne:2 * ne + n], x[..., 2 * ne + n:])
        base = np.broadcast_to(self.P_in, (*x.shape[:-1], *self.P_in.shape))
        ext = self.P_in[-1] + r.d * np.cumsum(links, axis=-2)
        return np.concatenate([base, ext], axis=-2), M

    def f(self, x):
        return self.ref.energy(*self.config(x)) / self.ref.e0

    def grad(self, x):
        h = 1e-30
        nx = x.size
        X = x[None].astype(complex) + 1j * h * np.eye(nx)
        return self.f(X).imag / h

    def hess(self, x, h=1e-6):
        nx = x.size
        H = np.array([(self.grad(x + h * e) - self.grad(x - h * e)) / (2 * h) for e in np.eye(nx)])
        return 0.5 * (H + H.T)

    def solve(self, x0):
        nx = 2 * self.ref.n_ext + 2 * self.ref.n_all
        x0 = np.zeros(nx) if x0 is None else np.asarray(x0, float)
        res = minimize(lambda x: (self.f(x), self.grad(x)), x0, jac=True, method="BFGS",
                       options={"gtol": 1e-9, "maxiter": 5000})
        # re-centre the angles at the solution, then Newton on the exact gradient
        P, M = self.config(res.x)
        links = np.diff(np.concatenate([self.P_in[-1:], P[self.ref.n_in:]]), axis=0)
        self.set_frames(links, M)
        x = np.zeros(nx)
        for _ in range(30):
            g = self.grad(x)
            H = self.hess(x)
            dx = -np.linalg.solve(H, g)
            x = x + dx
            if np.abs(dx).max() < 1e-14:
                break
        g = self.grad(x)
        eig = np.linalg.eigvalsh(self.hess(x))
        P, M = self.config(x)
        return {"balls": P, "dipoles": M, "grad": float(np.abs(g).max()),
                "min_eig": float(eig[0]), "energy": float(self.ref.energy(P, M)),
                "bfgs_iterations": int(res.nit)}


def straight_start(ref: ChainRef, tip, tangent, n_in_tangents):
    """Closed-form start: extended chain straight along the external field at the tube tip,
    inside dipoles along the local tangent, all signed by the polarity. Where that chain would
    run back into the tube (omega . t < 0.2) it is laid sideways (the unconstrained energy
    is unbounded below once non-adjacent balls overlap, docs/model.md 'Chain physics')."""
    b = ref.b_ext(np.asarray(tip, float))
    omega = ref.sign * b / np.linalg.norm(b)
    t = np.asarray(tangent, float)
    along = float(omega @ t)
    if along < 0.2:  # the straight chain would run back into the tube: lay it sideways
        side = omega - along * t
        omega = side / np.linalg.norm(side) * math.sqrt(1 - 0.2**2) + 0.2 * t
    links = [omega] * ref.n_ext
    dips = [ref.sign * np.asarray(t, float) for t in n_in_tangents] + [omega] * ref.n_ext
    return links, dips
