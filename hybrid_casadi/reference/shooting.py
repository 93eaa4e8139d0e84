"""Independent shooting solver of the Rucker & Webster (2011) tendon-robot equations.

Written without any of `hybrid_casadi`'s numerics (only its `Problem` data is read), so
it can referee the collocated energy minimisation of `hybrid_casadi.tube`.

Formulation (different from the package on purpose)
---------------------------------------------------
State along the reference arc length s: centreline p, rotation R (9 entries, columns are
the body axes) and the *cut resultant* carried by the rod plus every tendon crossing the
cut,

    N(s) = n + sum_i tau_i t_i,        M(s) = m + sum_i tau_i (R r_i) x t_i,

which equals the resultant of all external loads distal of s (moment about p(s)). Its
balance laws are trivial and tendon-free:

    p' = R v,   R' = R [u]x,   N' = -f,   M' = -p' x N - l,

with f = rho A g the self-weight per unit reference length (and l = 0). A dead point load
(F, C) at an interior s_k makes N, M jump by -F, -C going distally. At the tip, N(L) and
M(L) equal the tip loads (the tendons terminate at the tip inside the cut system).

The strains follow from the implicit constitutive relation, solved by Newton at every
right-hand-side evaluation (closed form when no tendon is active):

    K_se (v - e3) + sum_i tau_i th_i = R^T N,
    K_bt (u - u0) + sum_i tau_i r_i x th_i = R^T M,      th_i = (v + u x r_i) / |v + u x r_i|.

A "wire" is a zero-offset tendon (r = 0) of signed tension T terminated at s_w: it is
active (enters the sums above) only for s < s_w; T > 0 pulls its end toward the base.

Shooting: the unknown base resultant M(0) (and N(0) with shoot_force=True; scaled by L/EI, L^2/EI)
is found with `scipy.optimize.root` so that the tip conditions hold; the ODE is
integrated piecewise between load points with DOP853 (rtol 1e-12, atol 1e-14). If the
direct solve fails, the loads are ramped (natural continuation).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root

E3 = np.array([0.0, 0.0, 1.0])


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class _Rod:
    """Constitutive data of the rod and the strain solve."""

    def __init__(self, K, u0, offsets, tensions):
        self.K = np.asarray(K, float)
        self.Kse, self.Kbt = self.K[:3], self.K[3:]
        self.u0 = np.asarray(u0, float)
        self.r = [np.asarray(r, float) for r in offsets]
        self.tau = [float(t) for t in tensions]
        self._guess = None

    def strains(self, nb, mb, extra_r=(), extra_tau=()):
        """(v, u) with K(v-e3, u-u0) + tendon terms = (nb, mb), body frame (Newton)."""
        rs = [*self.r, *extra_r]
        taus = [*self.tau, *extra_tau]
        keep = [i for i, t in enumerate(taus) if t != 0.0]
        v = E3 + nb / self.Kse
        u = self.u0 + mb / self.Kbt
        if not keep:
            return v, u
        r = np.array([rs[i] for i in keep])  # (k, 3)
        t = np.array([taus[i] for i in keep])  # (k,)
        Sr = np.array([_skew(ri) for ri in r])  # (k, 3, 3)
        if self._guess is not None:
            v, u = self._guess
        z = np.concatenate([v, u])
        eye = np.eye(3)
        for _ in range(50):
            v, u = z[:3], z[3:]
            w = v + _cross_rows(u, r)  # (k, 3): v + u x r_i
            nw = np.sqrt(np.einsum("ki,ki->k", w, w))
            th = w / nw[:, None]
            P = (eye - th[:, :, None] * th[:, None, :]) / nw[:, None, None]  # d th / d w
            tP = t[:, None, None] * P
            SP = np.einsum("kij,kjl->kil", Sr, tP)
            moment = np.einsum("kij,kj->i", Sr, t[:, None] * th)  # sum tau_i r_i x th_i
            F = np.concatenate([self.Kse * (v - E3) - nb + t @ th,
                                self.Kbt * (u - self.u0) - mb + moment])
            J = np.diag(self.K)
            J[:3, :3] += tP.sum(0)
            J[:3, 3:] -= np.einsum("kij,kjl->il", tP, Sr)  # dw/du = -[r]x
            J[3:, :3] += SP.sum(0)
            J[3:, 3:] -= np.einsum("kij,kjl->il", SP, Sr)
            dz = np.linalg.solve(J, -F)
            z = z + dz
            if abs(dz[:3]).max() < 1e-15 and abs(dz[3:]).max() < 1e-15 * (1.0 + abs(z[3:]).max()):
                break
        self._guess = (z[:3].copy(), z[3:].copy())
        return z[:3], z[3:]


def _cross_rows(a, b):
    """a x b_k for every row b_k of b."""
    return np.stack([a[1] * b[:, 2] - a[2] * b[:, 1],
                     a[2] * b[:, 0] - a[0] * b[:, 2],
                     a[0] * b[:, 1] - a[1] * b[:, 0]], axis=1)


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1],
                     a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _rhs_factory(rod, f_dist, wire_active, wire_T):
    def rhs(_s, y):
        p_R = y[3:12].reshape(3, 3)
        N, M = y[12:15], y[15:18]
        nb, mb = p_R.T @ N, p_R.T @ M
        if wire_active:
            v, u = rod.strains(nb, mb, (np.zeros(3),), (wire_T,))
        else:
            v, u = rod.strains(nb, mb)
        dp = p_R @ v
        dR = p_R @ _skew(u)
        dN = -f_dist
        dM = -_cross(dp, N)
        return np.concatenate([dp, dR.ravel(), dN, dM])

    return rhs


def rod_from_problem(problem):
    """(length, K, u0, offsets, tensions, rhoA g, base p, base R, loads) of a `Problem`."""
    tube = problem.tube
    phi = tube.base_rotation
    c, s = math.cos(phi), math.sin(phi)
    R0 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return dict(
        length=float(tube.length),
        K=np.asarray(tube.stiffness_diagonal, float),
        u0=np.asarray(tube.precurvature, float),
        offsets=[np.asarray(t.body_offset, float) for t in tube.tendons],
        tensions=[float(t.tension) for t in tube.tendons],
        f_dist=float(tube.mass_per_length) * np.asarray(problem.environment.gravity, float),
        p0=np.asarray(tube.base_position, float),
        R0=R0,
        loads=[(float(ld.s), np.asarray(ld.force, float), np.asarray(ld.moment, float))
               for ld in problem.loads],
    )


def shoot(problem=None, *, extra_point_forces=(), extra_point_loads=(), wire=None,
          tip_force=(0.0, 0.0, 0.0), tip_moment=(0.0, 0.0, 0.0), rod=None,
          rtol=1e-12, atol=1e-14, xtol=1e-13, n_out=201, s_eval=None, guess=None,
          shoot_force=False):
    """Solve the tube statics by shooting.

    problem : a `hybrid_casadi.params.Problem` (tube, gravity and its `loads` are used;
        loads at s >= L are tip loads, loads at s <= 0 act on the clamp and are ignored).
    extra_point_forces : [(s, F_world)] more dead point forces (e.g. balls of a chain).
    extra_point_loads : [(s, F_world, M_world)] more dead point loads.
    wire : (s_w, T) a zero-offset tendon terminated at s_w with signed tension T.
    tip_force, tip_moment : extra dead world loads at the tip.
    n_out, s_eval : output at about n_out uniform points, or exactly at the arc lengths s_eval.
    rod : a dict like `rod_from_problem` returns (instead of `problem`).
    shoot_force : also shoot on the base force N(0) (6 unknowns). By default N(0) is the
        exact statics resultant of the (dead) loads, N(0) = F_tip + sum F_k + f L, and only
        M(0) is shot for (3 unknowns, half the integrations); both give the same answer.

    Returns dict(s, p (n,3), R (n,3,3), tip, tip_R, base_force, base_moment (the resultant
    N(0), M(0) the clamp reacts), residual, nfev).
    """
    d = dict(rod if rod is not None else rod_from_problem(problem))
    L = d["length"]
    loads = list(d["loads"])
    loads += [(float(s), np.asarray(F, float), np.zeros(3)) for s, F in extra_point_forces]
    loads += [(float(s), np.asarray(F, float), np.asarray(C, float))
              for s, F, C in extra_point_loads]
    tipF = np.asarray(tip_force, float).copy()
    tipM = np.asarray(tip_moment, float).copy()
    interior = []
    for s, F, C in loads:
        if s >= L - 1e-15:
            tipF += F
            tipM += C
        elif s > 1e-15:
            interior.append((s, F, C))
    interior.sort(key=lambda t: t[0])
    wire_s, wire_T = (None, 0.0) if wire is None else (float(wire[0]), float(wire[1]))
    breaks = sorted({0.0, L, *[s for s, _, _ in interior],
                     *([wire_s] if wire_s is not None and 0 < wire_s < L else [])})
    EI = d["K"][3]
    scale = np.concatenate([np.full(3, EI / L**2), np.full(3, EI / L)])
    rodc = _Rod(d["K"], d["u0"], d["offsets"], d["tensions"])
    f_dist = d["f_dist"]

    N_exact = tipF + sum((F for _, F, _ in interior), np.zeros(3)) + f_dist * L

    def full(z, lam):
        """Scaled unknowns -> physical base resultant (N(0), M(0))."""
        if shoot_force:
            return z * scale
        return np.concatenate([lam * N_exact, z * scale[3:]])

    def integrate(z, lam=1.0, dense=False):
        """Integrate from the base resultant of the unknowns z with loads scaled by lam."""
        y = np.concatenate([d["p0"], d["R0"].ravel(), full(z, lam)])
        rodc.tau = [lam * t for t in d["tensions"]]
        rodc._guess = None
        ss, ys = [], []
        for a, b in zip(breaks[:-1], breaks[1:], strict=True):
            active = wire_s is not None and a < wire_s - 1e-15
            rhs = _rhs_factory(rodc, lam * f_dist, active, lam * wire_T)
            t_eval = None
            if dense and s_eval is not None:
                se = np.asarray(s_eval, float)
                t_eval = np.unique(np.concatenate([[a, b], se[(se >= a) & (se <= b)]]))
            elif dense:
                t_eval = np.linspace(a, b, max(2, int(round(n_out * (b - a) / L)) + 1))
            sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol, t_eval=t_eval)
            if not sol.success:
                raise RuntimeError(sol.message)
            y = sol.y[:, -1].copy()
            if dense:
                ss.append(sol.t)
                ys.append(sol.y.T)
            for s, F, C in interior:
                if abs(s - b) < 1e-15:
                    y[12:15] -= lam * F
                    y[15:18] -= lam * C
        return y, ss, ys

    def residual(z, lam):
        y, _, _ = integrate(z, lam)
        rm = (y[15:18] - lam * tipM) / scale[3:]
        if not shoot_force:
            return rm
        return np.concatenate([(y[12:15] - lam * tipF) / scale[:3], rm])

    def solve_at(lam, z0):
        # MINPACK's forward-difference step is relative to |x|, which breaks down at unknowns
        # that are zero or tiny (e.g. a moment component of 1e-36): shift them to |x| >= 4.
        shift = 4.0 + np.abs(z0)
        sol = root(lambda x: residual(x - shift, lam), z0 + shift, method="hybr",
                   options={"xtol": xtol})
        sol.x = sol.x - shift
        return sol, float(np.max(np.abs(sol.fun)))

    # straight-rod estimate of the base resultant
    if guess is None:
        M0 = tipM + np.cross(d["R0"] @ E3 * L, tipF)
        for s, F, C in interior:
            M0 = M0 + C + np.cross(d["R0"] @ E3 * s, F)
        M0 = M0 + np.cross(d["R0"] @ E3 * (L / 2), f_dist * L)
        z0 = np.concatenate([N_exact, M0]) / scale
    else:
        z0 = np.asarray(guess, float) / scale
    if not shoot_force:
        z0 = z0[3:]
    nfev = 0
    sol, res = solve_at(1.0, z0)
    nfev += sol.nfev
    if not (sol.success and res < 1e-9):  # natural continuation in the load factor
        z, lam, step = np.zeros_like(z0), 0.0, 0.1
        while lam < 1.0:
            trial = min(1.0, lam + step)
            s_, r_ = solve_at(trial, z)
            nfev += s_.nfev
            if s_.success and r_ < 1e-9:
                lam, z = trial, s_.x
                step = min(0.5, step * 1.5)
            else:
                step /= 2
                if step < 1e-4:
                    raise RuntimeError("shooting continuation failed")
        sol, res = solve_at(1.0, z)
        nfev += sol.nfev
    y, ss, ys = integrate(sol.x, 1.0, dense=True)
    s_all = np.concatenate(ss)
    y_all = np.concatenate(ys)
    keep = np.concatenate([[True], np.diff(s_all) > 0])
    s_all, y_all = s_all[keep], y_all[keep]
    if s_eval is not None:
        pick = [int(np.argmin(np.abs(s_all - x))) for x in s_eval]
        s_all, y_all = s_all[pick], y_all[pick]
    return dict(
        s=s_all,
        p=y_all[:, :3],
        R=y_all[:, 3:12].reshape(-1, 3, 3),
        tip=y[:3].copy(),
        tip_R=y[3:12].reshape(3, 3).copy(),
        base_force=full(sol.x, 1.0)[:3],
        base_moment=full(sol.x, 1.0)[3:],
        residual=float(res),
        nfev=int(nfev),
    )
