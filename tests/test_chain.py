"""The sequential model (tube first, then the chain on it) against an independent reference.

Reference (written here, none of the package's numerics):

* the tube alone, solved by the package's tube model on the same grid (zero point loads at
  the inside balls' arc lengths put those on nodes), must equal the sequential model's tube
  (the chain cannot load it there) to 1e-9 m, and the sequential model's inside balls must
  sit on its centreline nodes at s = L - k d;
* the chain's equilibrium is re-found by an unconstrained minimisation of
  U = U_e + U_b + U_g written here with numpy (point dipoles, mu0 = 4e-7 pi, mu = Br V / mu0,
  the external magnet a point dipole of moment mu_e * direction), parametrised by two
  spherical angles per extended link (each extended ball = previous + d * unit vector) and
  two per dipole (inside balls' too). Gradients by complex step (exact to rounding),
  BFGS then a Newton polish on a finite-difference Hessian of the exact gradient; the
  minimum is checked positive definite. Started from the package's solution perturbed and
  from the straight closed-form chain (along the external field at the tube tip).

The helpers are reused by `test_hybrid.py`, `test_physics.py` and `scripts/bench_hybrid.py`.
Measured errors are printed (`pytest -s`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from hybrid_casadi import load_problem
from hybrid_casadi.params import PointLoad
from hybrid_casadi.statics import forward_result

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "problems" / "paper.toml")
LITERAL = str(ROOT / "problems" / "paper_literal.toml")
MU0_REF = 4e-7 * math.pi
TENSIONS = (0.0, 3.924, 13.734)
DIRECTIONS = {"+y": "[0,1,0]", "-y": "[0,-1,0]", "+z": "[0,0,1]", "-z": "[0,0,-1]"}


def problem(path=PAPER, tension=0.0, extended=4, direction="+y", *extra, nodes=20):
    return load_problem(path, [f"tube.tendons.0.tension={tension}",
                               f"chain.extended_balls={extended}",
                               f"magnet.direction={DIRECTIONS.get(direction, direction)}",
                               f"solver.nodes={nodes}", *extra])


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


def package_start(ref: ChainRef, res, rng, scale=0.05):
    """The package's solution, returned as frames plus a random angle perturbation."""
    P = np.asarray(res["balls"])
    links = np.diff(P[ref.n_in - 1:], axis=0)
    x0 = scale * rng.normal(size=2 * ref.n_ext + 2 * ref.n_all)
    return links, np.asarray(res["dipoles"]), x0


def tube_alone(prob):
    """The tube without the chain, on the same grid (zero point loads at the ball stations)."""
    L, d = prob.tube.length, prob.chain.ball_diameter
    n_in = prob.chain.inside_balls
    loads = tuple(PointLoad(L - k * d) for k in range(n_in - 1, 0, -1))
    return forward_result(replace(prob, chain=None, loads=loads), "tube")


def node_frames(res):
    """(s, points (n,3)) of a result's centreline."""
    c = np.asarray(res["centerline"])
    return c[:, 0], c[:, 1:]


# ---------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------
def check_sequential(prob, rng, label=""):
    seq = forward_result(prob, "sequential")
    assert seq["status"] == "solved", seq.get("reason")
    assert seq["active_contacts"] == [], "reference is unconstrained; pick an inactive case"
    alone = tube_alone(prob)
    s_seq, p_seq = node_frames(seq)
    s_alone, p_alone = node_frames(alone)
    assert np.abs(s_seq - s_alone).max() < 1e-15
    tube_err = float(np.abs(p_seq - p_alone).max())
    assert tube_err < 1e-9
    assert np.abs(np.asarray(seq["tube_tip_rotation"])
                  - np.asarray(alone["tube_tip_rotation"])).max() < 1e-9

    ref = ChainRef(prob)
    L, d = prob.tube.length, ref.d
    balls = np.asarray(seq["balls"])
    # inside balls on the tube-alone centreline nodes at s = L - k d, proximal first
    idx = [int(np.argmin(np.abs(s_alone - (L - k * d)))) for k in range(ref.n_in - 1, -1, -1)]
    assert np.abs(s_alone[idx] - [L - k * d for k in range(ref.n_in - 1, -1, -1)]).max() < 1e-12
    on_line = float(np.abs(balls[: ref.n_in] - p_alone[idx]).max())
    assert on_line < 1e-9
    P_in = p_alone[idx]

    errs = {}
    # (1) the package's solution, perturbed
    links, dips, x0 = package_start(ref, seq, rng)
    sol = ChainMin(ref, P_in, links, dips).solve(x0)
    errs["perturbed"] = sol
    # (2) the straight closed-form chain
    tang = np.diff(p_alone, axis=0)  # node tangent: from the returned rotation at the tip,
    tip_R = np.asarray(alone["tube_tip_rotation"])  # chord directions inside (start only)
    t_in = [tang[max(j - 1, 0)] / np.linalg.norm(tang[max(j - 1, 0)]) for j in idx]
    links, dips = straight_start(ref, p_alone[-1], tip_R[:, 2], t_in)
    sol2 = ChainMin(ref, P_in, links, dips).solve(None)
    errs["straight"] = sol2
    out = []
    for name, s in errs.items():
        e_ball = float(np.abs(s["balls"] - balls).max())
        e_dip = float(np.abs(s["dipoles"] - np.asarray(seq["dipoles"])).max())
        e_en = abs(s["energy"] - (seq["energy"]["magnetic"] + seq["energy"]["chain_gravitational"]))
        out.append((name, e_ball, e_dip, e_en, s["grad"], s["min_eig"]))
    print(f"\n{label}: tube vs tube-alone {tube_err:.1e} m, inside on nodes {on_line:.1e} m")
    for name, e_ball, e_dip, e_en, g, eig in out:
        print(f"   start {name:9s}: balls {e_ball:.2e} m, dipoles {e_dip:.2e}, energy {e_en:.1e} J,"
              f" |grad| {g:.1e}, min eig {eig:.2e}")
    for name, s in errs.items():
        P = s["balls"]
        gap = min(np.linalg.norm(P[j] - P[i]) for i in range(ref.n_all)
                  for j in range(i + 2, ref.n_all))
        assert gap > d, (name, "non-adjacent overlap")
    for name, e_ball, e_dip, _, g, eig in out:
        assert g < 1e-9, name
        assert eig > 0, name
        assert e_ball < 1e-7, (name, e_ball)
        assert e_dip < 1e-5, (name, e_dip)
    return seq, out


FAST = [(0.0, 4, "+y"), (3.924, 8, "+z"), (13.734, 4, "-y"), (13.734, 8, "+y")]
FULL = [(t, n, dr) for t in TENSIONS for n in (4, 8) for dr in ("+y", "+z")]


@pytest.mark.parametrize("tension,extended,direction", FAST)
def test_sequential_matches_independent_chain_minimum(tension, extended, direction):
    prob = problem(PAPER, tension, extended, direction)
    check_sequential(prob, np.random.default_rng(1), f"paper {tension} N, {extended} ext, {direction}")


@pytest.mark.slow
@pytest.mark.parametrize("tension,extended,direction",
                         [c for c in FULL if c not in FAST])
def test_sequential_matches_independent_chain_minimum_grid(tension, extended, direction):
    prob = problem(PAPER, tension, extended, direction)
    check_sequential(prob, np.random.default_rng(2), f"paper {tension} N, {extended} ext, {direction}")


def test_sequential_literal_precurved_tube():
    """The stiff precurved tube, one case: the same reference."""
    prob = problem(LITERAL, 3.924, 4, "-y")
    check_sequential(prob, np.random.default_rng(3), "literal 3.924 N, 4 ext, -y")


def test_reference_energy_matches_package_formula():
    """The reference energy of the package's returned balls/dipoles equals the reported parts
    (a check of the reference itself as much as of the package)."""
    prob = problem(PAPER, 3.924, 4, "+y")
    seq = forward_result(prob, "sequential")
    ref = ChainRef(prob)
    parts = ref.parts(np.asarray(seq["balls"]), np.asarray(seq["dipoles"]))
    for k in ("magnetic_external", "magnetic_internal"):
        assert float(parts[k]) == pytest.approx(seq["energy"][k], rel=1e-9)
    assert float(parts["gravitational"]) == pytest.approx(seq["energy"]["chain_gravitational"],
                                                          rel=1e-9)
