"""Tests of hybrid_casadi.field against independent references.

References: magpylib's cylinder (its own cel implementation), the closed-form on-axis field
of a cylinder, Maxwell's equations outside the magnet (div B = curl B = 0), the dipole
limit far away, and the closed-form on-axis dipole field.

The dipole model's worst-direction error against the exact field of the paper's magnet
(D = 76.2 mm, L = 38.1 mm), measured by `test_dipole_error_ballpark`: 30 % at 1 D,
12 % at 1.5 D, 6.6 % at 2 D, 2.8 % at 3 D (docs/model.md, 'The external magnet's field').
"""

from __future__ import annotations

import math

import casadi as ca
import magpylib
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation
from scipy.special import ellipe, ellipkm1

from hybrid_casadi import field as F
from hybrid_casadi.params import MU0, Magnet

BR, D, L = 1.45, 0.0762, 0.0381  # the paper's N52 cylinder
A, HALF = D / 2, L / 2

DIRECTIONS = [
    np.array([0.0, 0.0, 1.0]),
    np.array([1.0, 0.0, 0.0]),
    np.array([0.0, -1.0, 0.0]),
    np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]),
    np.array([-0.7, 0.1, -0.2]) / np.linalg.norm([-0.7, 0.1, -0.2]),
]


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp(n):
    e = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e) < 1e-3:
        e = np.cross(n, [0.0, 1.0, 0.0])
    return _unit(e)


def _shell_points(rng, count, rmin=1.1 * D, rmax=5 * D):
    return _unit(rng.normal(size=(count, 3))) * rng.uniform(rmin, rmax, size=(count, 1))


def _magpylib_B(points, direction, remanence=BR, diameter=D, length=L):
    rot, _ = Rotation.align_vectors([direction], [[0.0, 0.0, 1.0]])
    mag = magpylib.magnet.Cylinder(
        polarization=(0.0, 0.0, remanence), dimension=(diameter, length), orientation=rot
    )
    return mag.getB(points)


def _rel(b, ref):
    return np.linalg.norm(b - ref, axis=-1) / np.linalg.norm(ref, axis=-1)


def _axis_field(z, remanence=BR, diameter=D, length=L):
    """Closed-form on-axis field of a cylinder, Bz(z) = Br/2 [...]."""
    r, h = diameter / 2, length / 2
    return remanence / 2 * ((z + h) / np.hypot(z + h, r) - (z - h) / np.hypot(z - h, r))


# --------------------------------------------------------------------------------------
# cel and the exact cylinder vs independent references
# --------------------------------------------------------------------------------------
def test_cel_matches_scipy_elliptic_integrals():
    kc = np.logspace(-12, 0, 200)
    m1 = kc**2  # complementary parameter 1 - k^2
    np.testing.assert_allclose(F.cel(kc, 1.0, 1.0, 1.0), ellipkm1(m1), rtol=2e-15)
    np.testing.assert_allclose(F.cel(kc, 1.0, 1.0, kc**2), ellipe(1 - m1), rtol=2e-15)
    # Pi(n, k) = cel(kc, 1 - n, 1, 1), against quadrature
    for kci, n in [(0.3, 0.5), (0.8, -0.2), (0.05, 0.9)]:
        ref = quad(lambda t, kci=kci, n=n: 1 / ((1 - n * math.sin(t) ** 2)
                   * math.sqrt(1 - (1 - kci**2) * math.sin(t) ** 2)), 0, math.pi / 2,
                   epsabs=0, epsrel=1e-13)[0]
        assert F.cel(kci, 1 - n, 1.0, 1.0) == pytest.approx(ref, rel=1e-12)


# --------------------------------------------------------------------------------------
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("direction", DIRECTIONS, ids=lambda n: np.array2string(n, precision=2))
def test_cylinder_matches_magpylib(direction):
    rng = np.random.default_rng(20240611)
    s = np.linspace(1.1, 5.0, 12)[:, None] * D
    e = _perp(direction)
    pts = np.vstack([
        _shell_points(rng, 250),
        s * direction, -s * direction,                     # on the axis
        s * e, -s * _unit(np.cross(direction, e)),         # mid-plane
        s * _unit(direction + e),                          # diagonal
    ])
    err = _rel(F.cylinder_field(pts, direction, BR, D, L), _magpylib_B(pts, direction))
    assert err.max() < 1e-4          # the specification
    assert err.max() < 1e-9          # what the implementation achieves (~4e-13)


def test_cylinder_other_shapes_match_magpylib():
    rng = np.random.default_rng(7)
    for diameter, length in [(0.01, 0.05), (0.02, 0.002), (0.03, 0.03)]:
        n = _unit(rng.normal(size=3))
        size = max(diameter, length)
        pts = _shell_points(rng, 100, 1.1 * size, 5 * size)
        b = F.cylinder_field(pts, n, 1.2, diameter, length)
        assert _rel(b, _magpylib_B(pts, n, 1.2, diameter, length)).max() < 1e-9


@pytest.mark.parametrize("direction", DIRECTIONS[:4], ids=lambda n: np.array2string(n, precision=2))
def test_cylinder_on_axis_closed_form(direction):
    z = np.concatenate([np.linspace(-5, -0.26, 30), np.linspace(0.26, 5, 30), [20.0]]) * D
    b = F.cylinder_field(z[:, None] * direction, direction, BR, D, L)
    ref = _axis_field(z)[:, None] * direction
    np.testing.assert_allclose(b, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())


def test_cylinder_across_rho_equal_radius():
    """rho = a outside the end faces: the cel(kc, gamma^2, 1, gamma) branch point."""
    n = np.array([0.0, 0.0, 1.0])
    rhos = A * (1 + np.array([-1e-3, -1e-9, -1e-15, 0.0, 1e-15, 1e-9, 1e-3]))
    pts = np.array([[r * math.cos(0.4), r * math.sin(0.4), z] for r in rhos for z in (0.09, -0.2)])
    b = F.cylinder_field(pts, n, BR, D, L)
    assert np.all(np.isfinite(b))
    assert _rel(b, _magpylib_B(pts, n)).max() < 1e-12
    x = ca.SX.sym("x", 3)
    bx = F.cylinder_field_ca(x, n, BR, D, L)
    fun = ca.Function("f", [x], [bx, ca.jacobian(bx, x), ca.hessian(bx[2], x)[0]])
    jac = [np.array(fun([A, 0.0, 0.09])[1]), np.array(fun([A * (1 + 1e-9), 0.0, 0.09])[1])]
    assert all(np.all(np.isfinite(np.array(v))) for v in fun([A, 0.0, 0.09]))
    np.testing.assert_allclose(jac[0], jac[1], rtol=0, atol=1e-6 * np.abs(jac[0]).max())


# --------------------------------------------------------------------------------------
# CasADi == numpy
# --------------------------------------------------------------------------------------
def test_casadi_equals_numpy():
    rng = np.random.default_rng(3)
    pts = np.vstack([
        _shell_points(rng, 40, 0.6 * D, 6 * D),
        [[0.0, 0.0, 0.1], [1e-7, 0.0, -0.09], [A, 0.0, 0.1], [0.1, 0.0, HALF]],
    ])
    r, n, m = ca.SX.sym("r", 3), ca.SX.sym("n", 3), ca.SX.sym("m", 3)
    br, dia, ln = ca.SX.sym("br"), ca.SX.sym("d"), ca.SX.sym("l")
    cyl = ca.Function("cyl", [r, n, br, dia, ln], [F.cylinder_field_ca(r, n, br, dia, ln)])
    dip = ca.Function("dip", [r, m], [F.dipole_field_ca(r, m)])
    for p in pts:
        direction = DIRECTIONS[3] if p[0] else DIRECTIONS[0]
        moment = 200.0 * _unit(rng.normal(size=3))
        b_np = F.cylinder_field(p, direction, BR, D, L)
        b_ca = np.array(cyl(p, direction, BR, D, L)).ravel()
        assert np.linalg.norm(b_ca - b_np) <= 1e-12 * np.linalg.norm(b_np)
        d_np = F.dipole_field(p, moment)
        d_ca = np.array(dip(p, moment)).ravel()
        assert np.linalg.norm(d_ca - d_np) <= 1e-12 * np.linalg.norm(d_np)
    # MX graphs give the same numbers
    rx, nx = ca.MX.sym("r", 3), ca.MX.sym("n", 3)
    cyl_mx = ca.Function("cyl_mx", [rx, nx], [F.cylinder_field_ca(rx, nx, BR, D, L)])
    for p in pts[-4:]:
        np.testing.assert_allclose(np.array(cyl_mx(p, DIRECTIONS[0])).ravel(),
                                   F.cylinder_field(p, DIRECTIONS[0], BR, D, L), rtol=1e-12)
    # DM / plain-array inputs give the same numbers too
    p = pts[0]
    b_dm = np.array(F.cylinder_field_ca(ca.DM(p), ca.DM(DIRECTIONS[3]), BR, D, L)).ravel()
    np.testing.assert_allclose(b_dm, F.cylinder_field(p, DIRECTIONS[3], BR, D, L), rtol=1e-13)


def test_numpy_broadcasting():
    rng = np.random.default_rng(5)
    pts = _shell_points(rng, 24).reshape(2, 3, 4, 3)
    b = F.cylinder_field(pts, DIRECTIONS[3], BR, D, L)
    assert b.shape == pts.shape
    np.testing.assert_allclose(b[1, 2, 3], F.cylinder_field(pts[1, 2, 3], DIRECTIONS[3], BR, D, L))
    moments = rng.normal(size=pts.shape)
    bd = F.dipole_field(pts, moments)
    np.testing.assert_allclose(bd[0, 1, 2], F.dipole_field(pts[0, 1, 2], moments[0, 1, 2]))


# --------------------------------------------------------------------------------------
# physics consistency
# --------------------------------------------------------------------------------------
def _div_curl_worst(field_fun, points):
    x = ca.SX.sym("x", 3)
    jac = ca.Function("j", [x], [ca.jacobian(field_fun(x), x)])
    worst = 0.0
    for p in points:
        j = np.array(jac(p))
        scale = np.linalg.norm(j)
        worst = max(worst, abs(np.trace(j)) / scale, np.abs(j - j.T).max() / scale)
    return worst


def test_div_and_curl_vanish():
    rng = np.random.default_rng(11)
    pts = np.vstack([_shell_points(rng, 40, 0.7 * D, 6 * D), [[0, 0, 0.1], [0.1, 0, 0]]])
    n = ca.DM(DIRECTIONS[3])
    assert _div_curl_worst(lambda x: F.cylinder_field_ca(x, ca.DM([0, 0, 1]), BR, D, L), pts) < 1e-8
    assert _div_curl_worst(lambda x: F.cylinder_field_ca(x, n, BR, D, L), pts) < 1e-8
    assert _div_curl_worst(lambda x: F.dipole_field_ca(x, 200.0 * n), pts) < 1e-8


def test_cylinder_tends_to_dipole():
    rng = np.random.default_rng(13)
    mag = Magnet(position=(0.0, 0.0, 0.0), direction=tuple(DIRECTIONS[3]), remanence=BR,
                 diameter=D, length=L)
    pts = _shell_points(rng, 100, 20 * D, 20 * D)
    err = _rel(F.dipole_field(pts, mag.moment_vector),
               F.cylinder_field(pts, mag.direction, BR, D, L))
    assert err.max() < 1e-3
    far = _shell_points(rng, 20, 200 * D, 200 * D)  # error ~ (D / r)^2
    err_far = _rel(F.dipole_field(far, mag.moment_vector),
                   F.cylinder_field(far, mag.direction, BR, D, L))
    assert err_far.max() < 1e-5


def test_dipole_on_axis():
    mu, z = 123.0, np.array([0.05, 0.2, -0.3])
    n = DIRECTIONS[4]
    b = F.dipole_field(z[:, None] * n, mu * n)
    np.testing.assert_allclose(b, (MU0 * 2 * mu / (4 * math.pi * np.abs(z) ** 3))[:, None] * n,
                               rtol=1e-14)
    # and in the mid-plane: B = -mu0 mu / (4 pi r^3)
    e = _perp(n)
    np.testing.assert_allclose(F.dipole_field(0.1 * e, mu * n), -MU0 * mu / (4e-3 * math.pi) * n,
                               rtol=1e-14)


@pytest.mark.parametrize("direction", [DIRECTIONS[0], DIRECTIONS[3]],
                         ids=lambda n: np.array2string(n, precision=2))
def test_on_axis_value_gradient_hessian(direction):
    """Exactly on the axis: finite, and consistent with Laplace's equation about the axis."""
    x = ca.SX.sym("x", 3)
    b = F.cylinder_field_ca(x, direction, BR, D, L)
    bn = ca.dot(b, ca.DM(direction))  # axial component
    fun = ca.Function("f", [x], [b, ca.jacobian(b, x), ca.hessian(bn, x)[0],
                                 ca.hessian(b[0] + 0.3 * b[1] - 0.5 * b[2], x)[0]])
    e = _perp(direction)
    for z in (0.09, 0.15, -0.3):
        val, jac, hes, hes2 = (np.array(v) for v in fun(z * direction))
        assert all(np.all(np.isfinite(v)) for v in (val, jac, hes, hes2))
        np.testing.assert_allclose(val.ravel(), _axis_field(z) * direction, rtol=1e-13)
        # d2 Bz/dz2 = Bz0'', and in the plane normal to the axis d2 Bz/de2 = -Bz0''/2
        h = 1e-4
        bz2 = (_axis_field(z + h) - 2 * _axis_field(z) + _axis_field(z - h)) / h**2
        assert direction @ hes @ direction == pytest.approx(bz2, rel=1e-5)
        assert e @ hes @ e == pytest.approx(-0.5 * (direction @ hes @ direction), rel=1e-10)
        # the jacobian on the axis is symmetric and traceless
        assert abs(np.trace(jac)) < 1e-12 * np.linalg.norm(jac)


def test_axis_series_switch_is_continuous():
    """Value, jacobian and Hessian just inside and outside the series radius agree."""
    x = ca.SX.sym("x", 3)
    b = F.cylinder_field_ca(x, DIRECTIONS[0], BR, D, L)
    fun = ca.Function("f", [x], [b, ca.jacobian(b, x), ca.hessian(b[0] + b[2], x)[0]])
    rs = F.AXIS_SERIES_RADIUS * A
    inside = [np.array(v) for v in fun([rs * (1 - 1e-12), 0.0, 0.1])]
    outside = [np.array(v) for v in fun([rs * (1 + 1e-12), 0.0, 0.1])]
    for vin, vout, tol in zip(inside, outside, (1e-13, 1e-12, 1e-10), strict=True):
        assert np.abs(vin - vout).max() <= tol * np.abs(vout).max()


# --------------------------------------------------------------------------------------
# the dipole model's error (documented in hybrid_casadi/field.py and docs/model.md, 'The external magnet's field')
# --------------------------------------------------------------------------------------
def test_dipole_error_ballpark():
    mag = Magnet(position=(0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0), remanence=BR,
                 diameter=D, length=L)
    theta = np.linspace(0.0, math.pi, 361)
    u = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    expected = {1.0: (0.30, 0.05), 1.5: (0.12, 0.03), 2.0: (0.07, 0.03), 3.0: (0.03, 0.015)}
    for k, (centre, tol) in expected.items():
        pts = k * D * u
        err = _rel(F.dipole_field(pts, mag.moment_vector),
                   F.cylinder_field(pts, mag.direction, BR, D, L)).max()
        assert abs(err - centre) < tol, (k, err)


# --------------------------------------------------------------------------------------
# Magnet convenience functions
# --------------------------------------------------------------------------------------
def test_magnet_field_wrappers():
    rng = np.random.default_rng(17)
    pos, n = np.array([0.01, -0.02, 0.25]), DIRECTIONS[3]
    pts = pos + _shell_points(rng, 10, 1.2 * D, 4 * D)
    x, p, d = ca.SX.sym("x", 3), ca.SX.sym("p", 3), ca.SX.sym("d", 3)
    for model in F.FIELD_MODELS:
        mag = Magnet(position=tuple(pos), direction=tuple(n), remanence=BR, diameter=D,
                     length=L, field=model)
        b_np = F.magnet_field(mag, pts)
        assert b_np.shape == pts.shape
        fun = ca.Function("f", [x, p, d], [F.magnet_field_ca(x, p, d, mag, model)])
        for q, bq in zip(pts, b_np, strict=True):
            np.testing.assert_allclose(np.array(fun(q, pos, n)).ravel(), bq, rtol=1e-12)
    # references: the dipole model uses Br V / mu0 * direction; the exact one magpylib
    mag = Magnet(position=tuple(pos), direction=tuple(n), remanence=BR, diameter=D, length=L)
    mu = BR * math.pi * D**2 / 4 * L / MU0
    np.testing.assert_allclose(F.magnet_field(mag, pts), F.dipole_field(pts - pos, mu * n))
    exact = Magnet(**{**mag.__dict__, "field": "exact"})
    assert _rel(F.magnet_field(exact, pts), _magpylib_B(pts - pos, n)).max() < 1e-9
    # model defaults to magnet.field; unknown models are rejected
    np.testing.assert_allclose(
        np.array(ca.Function("g", [x, p, d], [F.magnet_field_ca(x, p, d, exact)])(
            pts[0], pos, n)).ravel(), F.magnet_field(exact, pts[0]), rtol=1e-12)
    with pytest.raises(ValueError, match="unknown field model"):
        F.magnet_field_ca(x, p, d, mag, "spline")
    with pytest.raises(ValueError, match="unknown field model"):
        F.magnet_field(Magnet(**{**mag.__dict__, "field": "spline"}), pts)


def test_exact_field_differentiable_in_magnet_pose():
    """Gradient w.r.t. magnet position/direction (NLP variables) matches finite differences."""
    mag = Magnet(position=(0.0, 0.0, 0.25), direction=(0.0, 0.0, -1.0), remanence=BR,
                 diameter=D, length=L, field="exact")
    x, p, d = ca.SX.sym("x", 3), ca.SX.sym("p", 3), ca.SX.sym("d", 3)
    b = F.magnet_field_ca(x, p, d, mag)
    v = ca.vertcat(p, d)
    fun = ca.Function("f", [x, v], [b, ca.jacobian(b, v)])
    q = np.array([0.0, 0.0, 0.1016])               # on the magnet's axis
    v0 = np.array([0.0, 0.0, 0.25, 0.0, 0.0, -1.0])
    b0, jac = (np.array(t) for t in fun(q, v0))
    assert np.all(np.isfinite(jac))
    h = 1e-6
    fd = np.column_stack([
        (np.array(fun(q, v0 + h * e)[0]) - np.array(fun(q, v0 - h * e)[0])).ravel() / (2 * h)
        for e in np.eye(6)
    ])
    np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-6 * np.abs(jac).max())
