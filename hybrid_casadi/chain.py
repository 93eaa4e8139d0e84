"""Potential energy of the magnetic ball chain (paper eq. 6) as CasADi expressions.

    U_e = - sum_i mu m_i . B_ext(p_i)                      (external magnet)
    U_b = - sum_{i<j} mu m_i . B(p_i - p_j, mu m_j)        (every pair of balls)
    U_g = - sum_i m_b g . p_i                              (g is the gravitational acceleration)

with the point-dipole field B(r, mu) = mu0/(4 pi |r|^3) (3 r^ r^T - I) mu, exact for
uniformly magnetised spheres. m_i are unit dipole directions (fixed strength mu).
"""

from __future__ import annotations

import casadi as ca

from .params import MU0


def pair_energy(pi, pj, mi, mj, mu: float | ca.SX):
    """-mu m_i . B(p_i - p_j, mu m_j) = -(mu0 mu^2 / 4 pi r^3) [3 (m_i.r^)(m_j.r^) - m_i.m_j]."""
    r = pi - pj
    r2 = ca.dot(r, r)
    r1 = ca.sqrt(r2)
    return -(MU0 / (4 * ca.pi)) * mu**2 * (3 * ca.dot(mi, r) * ca.dot(mj, r) / r2 - ca.dot(mi, mj)) / (r2 * r1)


def chain_energy(positions, dipoles, mu, ball_mass, gravity, external_field):
    """Energy parts of the chain.

    positions, dipoles : lists of 3x1 CasADi expressions (ball centres, unit dipoles)
    external_field : callable p -> B_ext(p) (3x1 CasADi expression)
    Returns a dict {"magnetic_external", "magnetic_internal", "gravitational"} in J.
    """
    n = len(positions)
    u_ext = 0
    for p, m in zip(positions, dipoles, strict=True):
        u_ext -= mu * ca.dot(m, external_field(p))
    u_int = 0
    for i in range(n):
        for j in range(i + 1, n):
            u_int += pair_energy(positions[i], positions[j], dipoles[i], dipoles[j], mu)
    u_g = 0
    for p in positions:
        u_g -= ball_mass * ca.dot(gravity, p)
    return {"magnetic_external": u_ext, "magnetic_internal": u_int, "gravitational": u_g}
