"""Magnetic fields of the external magnet: point dipole and exact finite cylinder.

Every field is written once, as a formula over a small table of elementary operations
(`_NP` for numpy, `_CA` for CasADi), so the numpy and CasADi versions are the same
expression: the numpy functions are vectorised over leading axes, the CasADi ones build
symbolic (SX/MX) or numeric (DM) 3x1 expressions that can be differentiated twice.
All quantities are SI: positions in m, fields in T, moments in A m^2, remanence in T.

Models
------
dipole
    B = mu0 / (4 pi |r|^3) (3 r^ r^T - I) mu (Jackson, *Classical Electrodynamics*, 3rd
    ed., eq. 5.56). Exact outside a uniformly magnetised sphere.
exact
    Axially magnetised finite cylinder (remanence Br, diameter D = 2a, length L = 2b),
    Derby & Olbert, "Cylindrical magnets and ideal solenoids", Am. J. Phys. 78 (2010) 229,
    eqs. (3)-(4), with the generalised complete elliptic integral
    cel(kc, p, c, s) evaluated by Bulirsch's algorithm (Numer. Math. 7 (1965) 78;
    13 (1969) 305) with a fixed number `CEL_ITERATIONS` of Gauss (AGM) steps, so the
    same straight-line code runs on numpy arrays and CasADi expressions.

Accuracy of the dipole model against the exact field
----------------------------------------------------
For the paper's external magnet (N52, D = 76.2 mm, L = 38.1 mm, L/D = 0.5) the
worst-direction relative error of the dipole field, max |B_dip - B_exact| / |B_exact| over
directions from the magnet centre, measured with this module (see
``tests/test_field.py::test_dipole_error_ballpark``), is

=================  ========  =================
distance / D       error     worst direction
=================  ========  =================
1.0                30 %      on the axis
1.5                12 %      on the axis
2.0                6.6 %     on the axis
3.0                2.8 %     on the axis
5.0                1.0 %     on the axis
20                 0.06 %    on the axis
=================  ========  =================

(Br = 1.45 T; the ratio does not depend on Br), as tabulated in docs/model.md,
'The external magnet's field' (30 %, 12 %, 6.6 %, 2.8 %). The relative error of |B| is the same to 3 digits,
because on the axis the two fields are parallel.

Numerical notes on the exact model
----------------------------------
* On the axis (rho = 0) the radial direction is undefined. The field is assembled as
  B = Bz n + (B_rho / rho) (r - z n), with B_rho / rho computed without dividing by rho
  (1 - kc = (1 - kc^2) / (1 + kc), 1 - kc^2 = 4 a rho / (z^2 + (a + rho)^2)). Within
  rho < `AXIS_SERIES_RADIUS` * a, Bz and B_rho / rho are instead the harmonic series
  about the axis (Smythe, *Static and Dynamic Electricity*, 3rd ed., sec. 5.20)::

      Bz       = Bz0 - rho^2 Bz0^(2) / 4 + rho^4 Bz0^(4) / 64
      B_rho/rho = -Bz0^(1) / 2 + rho^2 Bz0^(3) / 16 - rho^4 Bz0^(5) / 384
      Bz0(z)   = Br/2 [f(z + L/2) - f(z - L/2)],  f(u) = u / sqrt(u^2 + a^2)

  which are polynomials in rho^2 = |r - z n|^2, so value, gradient and Hessian are finite
  and accurate on the axis (a plain sqrt(rho^2 + eps^2) regularisation would cost ~1e-7
  relative in the on-axis Hessian through cancellation). The switch is continuous to
  ~1e-16 in value and ~1e-12 (relative) in the Hessian.
* The axial term uses cel(kc, gamma^2, 1, gamma), gamma = (a - rho) / (a + rho), which
  is discontinuous at rho = a (its jump cancels between the two end faces outside the
  magnet) and whose Bulirsch evaluation divides by |gamma|. Near rho = a and outside the
  slab |z| > L/2 the module uses instead Bulirsch's p <= 0 transformation, which gives
  the midpoint continuation R with beta cel = beta R + sign(gamma) sign(z) (pi/4)(a+rho)/a;
  the step cancels in Bz for |z| > L/2, so the field there is exact and smooth across
  rho = a. The transformed branch (whose divisor is |beta_pm| instead of |gamma|) is used
  where |z| > L/2 and |gamma| < min |beta_pm|; the unused branch receives safe inputs
  (if_else / where), so no NaN appears in values or derivatives.
* Accuracy: max relative error against magpylib 6.3 over 1.1 to 5 diameters in all
  directions (on-axis and mid-plane included) is ~4e-13.
* Points inside the magnet are not supported (the formula is the outside field).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import casadi as ca
import numpy as np

from .params import MU0, Magnet

CEL_ITERATIONS = 8
"""Fixed number of Gauss steps in Bulirsch's cel algorithm. Convergence is quadratic:
5 steps give 2e-16 (relative, K(k)) for kc >= 0.1, which covers every point beyond 1.1
diameters of the paper's magnet (kc >= 0.35 there); 8 give 7e-16 down to kc = 1e-12, i.e.
to within 1e-12 a of the rim."""

AXIS_SERIES_RADIUS = 1e-3
"""Within rho < AXIS_SERIES_RADIUS * radius the field is the harmonic series about the axis
(truncated after rho^4: relative error ~1e-18 in value, ~1e-12 in the Hessian)."""

FIELD_MODELS = ("dipole", "exact")

_NP = SimpleNamespace(sqrt=np.sqrt, fabs=np.abs, where=np.where, pi=math.pi)
_CA = SimpleNamespace(sqrt=ca.sqrt, fabs=ca.fabs, where=ca.if_else, pi=math.pi)


# --------------------------------------------------------------------------------------
# complete elliptic integral
# --------------------------------------------------------------------------------------
def _cel_loop(kc, p, c, s, em, qc, kk, iterations, ops):
    """Gauss steps of Bulirsch's cel from a prepared state; returns cel."""
    for _ in range(iterations):
        g = kk / p
        c, s = c + s / p, 2.0 * (s + c * g)
        p = p + g
        em = em + qc
        qc = 2.0 * ops.sqrt(kk)
        kk = em * qc
    return ops.pi / 2.0 * (s + c * em) / (em * (em + p))


def cel(kc, p, c, s, iterations=CEL_ITERATIONS, ops=_NP):
    r"""Generalised complete elliptic integral, Bulirsch's algorithm, fixed iteration count.

    .. math::

        \mathrm{cel}(k_c, p, c, s) = \int_0^{\pi/2}
        \frac{c \cos^2\varphi + s \sin^2\varphi}
             {(\cos^2\varphi + p \sin^2\varphi)\sqrt{\cos^2\varphi + k_c^2 \sin^2\varphi}}
        \, d\varphi

    Parameters
    ----------
    kc : array_like or casadi expression
        Complementary modulus, 0 < kc.
    p : array_like or casadi expression
        Must be > 0 (the p <= 0 branch is not needed by this module).
    c, s : array_like or casadi expression
        Numerator coefficients.
    iterations : int
        Number of Gauss (AGM) steps; the error decreases quadratically.
    ops : namespace
        `_NP` (numpy) or `_CA` (CasADi) elementary operations.

    Returns
    -------
    Same type as the inputs.

    References
    ----------
    R. Bulirsch, Numerical calculation of elliptic integrals and elliptic functions III,
    Numer. Math. 13 (1969) 305-315; DLMF 19.2.11. K(k) = cel(kc, 1, 1, 1),
    E(k) = cel(kc, 1, 1, kc^2), kc = sqrt(1 - k^2).
    """
    p = ops.sqrt(p)
    s = s / p
    qc = ops.fabs(kc)
    return _cel_loop(kc, p, c, s, 1.0, qc, qc, iterations, ops)


# --------------------------------------------------------------------------------------
# dipole
# --------------------------------------------------------------------------------------
def dipole_field(r, moment):
    r"""Field of a point dipole, numpy, vectorised.

    .. math:: \mathbf B = \frac{\mu_0}{4\pi |\mathbf r|^3}
              \left(3 \hat{\mathbf r}\hat{\mathbf r}^T - I\right) \boldsymbol\mu

    Parameters
    ----------
    r : array_like, shape (..., 3)
        Field points relative to the dipole, m (r != 0).
    moment : array_like, shape (3,) or (..., 3)
        Dipole moment, A m^2.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Flux density, T.

    References
    ----------
    J. D. Jackson, Classical Electrodynamics, 3rd ed. (1999), eq. (5.56).
    """
    r = np.asarray(r, dtype=float)
    m = np.asarray(moment, dtype=float)
    r2 = np.sum(r * r, axis=-1, keepdims=True)
    rm = np.sum(r * m, axis=-1, keepdims=True)
    rn = np.sqrt(r2)
    return MU0 / (4.0 * math.pi) * (3.0 * rm * r / (r2 * r2 * rn) - m / (r2 * rn))


def dipole_field_ca(r, moment):
    r"""Field of a point dipole as a CasADi expression (same formula as `dipole_field`).

    .. math:: \mathbf B = \frac{\mu_0}{4\pi}\left(\frac{3 (\mathbf r\cdot\boldsymbol\mu)
              \mathbf r}{|\mathbf r|^5} - \frac{\boldsymbol\mu}{|\mathbf r|^3}\right)

    Parameters
    ----------
    r, moment : casadi SX, MX or DM, 3x1
        Field point relative to the dipole (m) and dipole moment (A m^2).

    Returns
    -------
    casadi expression, 3x1
        Flux density, T; smooth (C-infinity) for r != 0.
    """
    r2 = ca.dot(r, r)
    rn = ca.sqrt(r2)
    k = MU0 / (4.0 * math.pi)
    return k * (3.0 * ca.dot(r, moment) * r / (r2 * r2 * rn) - moment / (r2 * rn))


# --------------------------------------------------------------------------------------
# exact cylinder
# --------------------------------------------------------------------------------------
def _axis_derivatives(u, a, ops):
    """f(u) = u / sqrt(u^2 + a^2) and its first five derivatives (on-axis field of a face)."""
    q = u * u + a * a
    a2 = a * a
    w = 1.0 / ops.sqrt(q)
    w2 = w * w
    f0 = u * w
    f1 = a2 * w * w2
    f2 = -3.0 * a2 * u * w * w2 * w2
    f3 = 3.0 * a2 * (4.0 * u * u - a2) * w * w2 * w2 * w2
    f4 = 15.0 * a2 * u * (3.0 * a2 - 4.0 * u * u) * w * w2**4
    f5 = 45.0 * a2 * (8.0 * u**4 - 12.0 * a2 * u * u + a2 * a2) * w * w2**5
    return f0, f1, f2, f3, f4, f5


def _cylinder_local(rho2, z, remanence, radius, half_length, ops):
    """(Bz, B_rho / rho) of an axially magnetised cylinder in its own frame.

    rho2 = rho^2, z axial coordinate; all SI. Derby & Olbert (2010), eqs. (3)-(4), with
    B0 = Br / pi; within rho < `AXIS_SERIES_RADIUS` * a the axisymmetric harmonic series
    about the axis is used instead.
    """
    a = radius
    zp = z + half_length
    zm = z - half_length
    near = rho2 < (AXIS_SERIES_RADIUS * a) ** 2

    # --- near the axis: Bz(rho, z) = sum_k (-1)^k (rho/2)^(2k) / (k!)^2 Bz0^(2k)(z) ------
    # Bz0(z) = Br/2 [f(z+) - f(z-)], f(u) = u / sqrt(u^2 + a^2); B_rho follows from div B = 0.
    dp = _axis_derivatives(zp, a, ops)
    dm = _axis_derivatives(zm, a, ops)
    d0, d1, d2, d3, d4, d5 = (0.5 * remanence * (fp - fm) for fp, fm in zip(dp, dm, strict=True))
    bz_series = d0 - rho2 / 4.0 * d2 + rho2 * rho2 / 64.0 * d4
    bro_series = -d1 / 2.0 + rho2 / 16.0 * d3 - rho2 * rho2 / 384.0 * d5

    # --- elsewhere: the exact formula (rho kept >= the series radius: no NaN anywhere) ----
    rho = ops.sqrt(ops.where(near, (AXIS_SERIES_RADIUS * a) ** 2, rho2))
    apr = a + rho
    gamma = (a - rho) / apr
    b0 = remanence / ops.pi

    def face(zz):
        d2 = zz * zz + apr * apr  # z_pm^2 + (a + rho)^2
        d = ops.sqrt(d2)
        kc = ops.sqrt((zz * zz + (a - rho) ** 2) / d2)
        alpha = a / d
        beta = zz / d
        return d2, kc, alpha, beta

    d2p, kcp, alp, bep = face(zp)
    d2m, kcm, alm, bem = face(zm)

    # --- radial: B_rho = B0 [alpha+ cel(k+,1,1,-1) - alpha- cel(k-,1,1,-1)] ----------
    # First Gauss step done by hand: (c, s) = (0, -2 (1 - kc)), then cel is linear in
    # (1 - kc) = 4 a rho / (d2 (1 + kc)); divide by rho analytically.
    def radial_over_rho(d2, kc):
        omk_over_rho = 4.0 * a / (d2 * (1.0 + kc))
        em = 1.0 + kc
        qc = 2.0 * ops.sqrt(kc)
        g_unit = _cel_loop(kc, 1.0 + kc, 0.0, -2.0, em, qc, em * qc, CEL_ITERATIONS - 1, ops)
        return omk_over_rho * g_unit

    brho_over_rho = b0 * (alp * radial_over_rho(d2p, kcp) - alm * radial_over_rho(d2m, kcm))

    # --- axial: Bz = B0 a/(a+rho) [beta+ cel(k+,g^2,1,g) - beta- cel(k-,g^2,1,g)] -------
    abs_g = ops.fabs(gamma)
    abs_bp = ops.fabs(bep)
    abs_bm = ops.fabs(bem)
    use_r = (zp * zm > 0) * (abs_g < abs_bp) * (abs_g < abs_bm)  # outside slab, near rho=a

    # branch P (p > 0 form of Bulirsch): p = |gamma|, s = sign(gamma); safe inputs if unused
    g_p = ops.where(use_r, 1.0, gamma)
    ag_p = ops.where(use_r, 1.0, abs_g)

    def axial_p(kc):
        return _cel_loop(kc, ag_p, 1.0, g_p / ag_p, 1.0, kc, kc, CEL_ITERATIONS, ops)

    bz_p = bep * axial_p(kcp) - bem * axial_p(kcm)

    # branch R (Bulirsch's p <= 0 transformation, p -> |beta|): midpoint continuation
    g_r = ops.where(use_r, gamma, 0.0)

    def axial_r(kc, beta, abs_b, d2):
        ab = ops.where(use_r, abs_b, 1.0)
        c = 1.0 / (1.0 + g_r)
        s = -g_r * (2.0 * a * apr / d2) / ((1.0 + g_r) ** 2 * ab) + ab * c
        return beta * _cel_loop(kc, ab, c, s, 1.0, kc, kc, CEL_ITERATIONS, ops)

    bz_r = axial_r(kcp, bep, abs_bp, d2p) - axial_r(kcm, bem, abs_bm, d2m)

    bz = b0 * a / apr * ops.where(use_r, bz_r, bz_p)
    return ops.where(near, bz_series, bz), ops.where(near, bro_series, brho_over_rho)


def cylinder_field(r, direction, remanence, diameter, length):
    r"""Exact field of an axially magnetised cylinder, numpy, vectorised.

    With n the unit axis, z = r . n, rho = |r - z n|, a = D/2, b = L/2, z_pm = z pm b,
    B0 = Br / pi (Derby & Olbert 2010, eqs. 3-4):

    .. math::

        \alpha_\pm = \frac{a}{\sqrt{z_\pm^2 + (\rho+a)^2}},\quad
        \beta_\pm = \frac{z_\pm}{\sqrt{z_\pm^2 + (\rho+a)^2}},\quad
        \gamma = \frac{a-\rho}{a+\rho},\quad
        k_\pm = \sqrt{\frac{z_\pm^2 + (a-\rho)^2}{z_\pm^2 + (a+\rho)^2}}

        B_\rho = B_0 \left[\alpha_+ \mathrm{cel}(k_+, 1, 1, -1)
                 - \alpha_- \mathrm{cel}(k_-, 1, 1, -1)\right]

        B_z = \frac{B_0 a}{a+\rho} \left[\beta_+ \mathrm{cel}(k_+, \gamma^2, 1, \gamma)
              - \beta_- \mathrm{cel}(k_-, \gamma^2, 1, \gamma)\right]

        \mathbf B = B_z \mathbf n + \frac{B_\rho}{\rho} (\mathbf r - z \mathbf n)

    Parameters
    ----------
    r : array_like, shape (..., 3)
        Field points relative to the magnet centre, world frame, m. Outside the magnet.
    direction : array_like, shape (3,)
        Magnetisation (= symmetry axis) direction; normalised here.
    remanence : float
        Br, T (polarisation J = Br along `direction`).
    diameter, length : float
        Magnet dimensions, m.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Flux density, T, world frame.

    References
    ----------
    N. Derby, S. Olbert, Am. J. Phys. 78 (2010) 229-235; R. Bulirsch, Numer. Math. 13
    (1969) 305-315. See the module docstring for the on-axis and rho = a treatment.
    """
    r = np.asarray(r, dtype=float)
    n = np.asarray(direction, dtype=float)
    n = n / np.linalg.norm(n)
    z = r @ n
    perp = r - z[..., None] * n
    rho2 = np.sum(perp * perp, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        bz, bro = _cylinder_local(rho2, z, remanence, 0.5 * diameter, 0.5 * length, _NP)
    return bz[..., None] * n + bro[..., None] * perp


def cylinder_field_ca(r, direction, remanence, diameter, length):
    """Exact field of an axially magnetised cylinder as a CasADi expression.

    Same formula and code as `cylinder_field` (see there for the equations).

    Parameters
    ----------
    r : casadi SX, MX or DM, 3x1
        Field point relative to the magnet centre, world frame, m.
    direction : casadi 3x1 or array_like (3,)
        Magnetisation direction; normalised here (may be symbolic, must be nonzero).
    remanence, diameter, length : float or casadi scalar
        Br (T), D (m), L (m).

    Returns
    -------
    casadi expression, 3x1
        Flux density, T. Smooth outside the magnet, including on its axis.
    """
    if not isinstance(direction, (ca.SX, ca.MX, ca.DM)):
        direction = ca.DM(np.asarray(direction, dtype=float).reshape(3, 1))
    if not isinstance(r, (ca.SX, ca.MX, ca.DM)):
        r = ca.DM(np.asarray(r, dtype=float).reshape(3, 1))
    n = direction / ca.norm_2(direction)
    z = ca.dot(r, n)
    perp = r - z * n
    rho2 = ca.dot(perp, perp)
    bz, bro = _cylinder_local(rho2, z, remanence, 0.5 * diameter, 0.5 * length, _CA)
    return bz * n + bro * perp


# --------------------------------------------------------------------------------------
# Magnet convenience
# --------------------------------------------------------------------------------------
def magnet_field(magnet: Magnet, points):
    """Field of a `hybrid_casadi.params.Magnet` at world points, numpy.

    Parameters
    ----------
    magnet : Magnet
        Uses position, direction, remanence, diameter, length and `field`
        ("dipole": moment `magnet.moment_vector`; "exact": finite cylinder).
    points : array_like, shape (..., 3)
        World points, m.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Flux density, T.
    """
    r = np.asarray(points, dtype=float) - np.asarray(magnet.position, dtype=float)
    if magnet.field == "dipole":
        return dipole_field(r, magnet.moment_vector)
    if magnet.field == "exact":
        return cylinder_field(r, magnet.direction, magnet.remanence, magnet.diameter, magnet.length)
    raise ValueError(f"unknown field model {magnet.field!r}; expected one of {FIELD_MODELS}")


def magnet_field_ca(points_3x1, position, direction, magnet: Magnet, model: str | None = None):
    """Field of the external magnet at a point, CasADi.

    Parameters
    ----------
    points_3x1 : casadi 3x1
        World point, m.
    position, direction : casadi 3x1
        Magnet centre (m) and unit magnetisation direction; may be NLP variables.
    magnet : Magnet
        Supplies remanence, diameter, length (and the default model).
    model : {"dipole", "exact"}, optional
        Field model; defaults to ``magnet.field``. For "dipole" the moment is
        ``magnet.dipole_moment * direction``.

    Returns
    -------
    casadi expression, 3x1
        Flux density, T.
    """
    model = magnet.field if model is None else model
    r = points_3x1 - position
    if model == "dipole":
        return dipole_field_ca(r, magnet.dipole_moment * direction)
    if model == "exact":
        return cylinder_field_ca(r, direction, magnet.remanence, magnet.diameter, magnet.length)
    raise ValueError(f"unknown field model {model!r}; expected one of {FIELD_MODELS}")
