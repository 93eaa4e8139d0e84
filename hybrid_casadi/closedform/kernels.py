"""Vectorised numpy kernels of the closed-form model (paper section III).

Rotations, the constant-curvature arc (bending angle k = kappa l with kappa = F offset / EI,
the tendon acting as a pure tip moment), the tendon tension for a bending angle, the hybrid
forward kinematics tip = p + l_c omega and the unit field direction of the external magnet.
Every kernel broadcasts over arrays of configurations and never loops over them in Python.

Conventions (docs/model.md, 'Frames and conventions'): world frame, tube base at ``base``,
straight tube along +z, tendon side +x; ``phi`` rotates the whole robot about world z and
``theta_t`` is the tendon's angle about body z from body x (it sets the bending plane)::

    w   = (l / k) (1 - cos k, 0, sin k)        (l, the tube length; w -> (0, 0, l) as k -> 0)
    p   = base + rot_z(phi + theta_t) w         tube tip
    R   = rot_z(phi + theta_t) rot_y(k) rot_z(-theta_t)
    tip = p + l_c omega                         chain tip (distal ball centre)
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..field import dipole_field


def _as(x) -> np.ndarray:
    """x as a float array."""
    return np.asarray(x, dtype=float)


def _unit(v) -> np.ndarray:
    """v / |v| along the last axis; zero where |v| = 0."""
    v = _as(v)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def rot_z(angle) -> np.ndarray:
    """Rotation matrices about z.

    Parameters
    ----------
    angle : array_like
        Rotation angle (rad), any shape (...).

    Returns
    -------
    numpy.ndarray
        Rotation matrices, shape (..., 3, 3).
    """
    a = _as(angle)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)]
    return np.stack(rows, -2)


def rot_y(angle) -> np.ndarray:
    """Rotation matrices about y.

    Parameters
    ----------
    angle : array_like
        Rotation angle (rad), any shape (...).

    Returns
    -------
    numpy.ndarray
        Rotation matrices, shape (..., 3, 3).
    """
    a = _as(angle)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)]
    return np.stack(rows, -2)


def _arc_factors(k):
    """((1 - cos k)/k, sin k / k), smooth through k = 0 (half-angle form, no cancellation)."""
    h = 0.5 * k
    sh, ch = np.sin(h), np.cos(h)
    sinc = np.divide(sh, h, out=np.ones_like(sh), where=h != 0)
    return sh * sinc, ch * sinc


def bending_angle(tension, length, offset, bending_stiffness) -> np.ndarray:
    """Total bending angle k = kappa l of the constant-curvature tube (paper section III-A).

    The tendon acts as a pure tip moment F offset, so kappa = F offset / EI.

    Parameters
    ----------
    tension : array_like
        Tendon tension F (N), any shape.
    length : float
        Tube length l (m).
    offset : float
        Tendon offset from the centreline (m), d_t / 2.
    bending_stiffness : float
        EI (N m^2).

    Returns
    -------
    numpy.ndarray
        k (rad), the shape of ``tension``.
    """
    return _as(tension) * offset * length / bending_stiffness


def tension_for_angle(k, length, offset, bending_stiffness) -> np.ndarray:
    """Tendon tension for a bending angle, the inverse of `bending_angle`: F = EI k / (offset l).

    Equals the paper's tension F = 2 EI (1 - cos k) / (d_t p_ix) of section III-B with
    d_t = 2 offset and p_ix = l (1 - cos k) / k the in-plane lateral tip coordinate
    (docs/model.md, 'Equations and corrections to the paper': tendon force for constant
    curvature).

    Parameters
    ----------
    k : array_like
        Bending angle (rad), any shape.
    length : float
        Tube length l (m).
    offset : float
        Tendon offset from the centreline (m), d_t / 2.
    bending_stiffness : float
        EI (N m^2).

    Returns
    -------
    numpy.ndarray
        F (N), the shape of ``k``.
    """
    return _as(k) * bending_stiffness / (offset * length)


def arc_points(s, k_per_length, psi, base=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Points of a constant-curvature arc (the tube's centreline) at arc lengths s.

    Parameters
    ----------
    s : array_like
        Arc length from the base (m).
    k_per_length : array_like
        Curvature kappa (1/m).
    psi : array_like
        Angle of the bending plane about world z (rad), psi = phi + theta_t.
    base : array_like, optional
        Base position (m), shape (3,).

    Returns
    -------
    numpy.ndarray
        Points (m), shape (..., 3) with ``...`` the broadcast shape of s, k_per_length, psi.
    """
    s, kap, psi = np.broadcast_arrays(_as(s), _as(k_per_length), _as(psi))
    a, b = _arc_factors(kap * s)
    lat = s * a
    return _as(base) + np.stack([np.cos(psi) * lat, np.sin(psi) * lat, s * b], -1)


def arc_tangents(s, k_per_length, psi) -> np.ndarray:
    """Unit tangents of the constant-curvature arc of `arc_points`.

    Parameters
    ----------
    s : array_like
        Arc length from the base (m).
    k_per_length : array_like
        Curvature kappa (1/m).
    psi : array_like
        Angle of the bending plane about world z (rad).

    Returns
    -------
    numpy.ndarray
        Unit tangents, shape (..., 3) (broadcast shape of the arguments).
    """
    s, kap, psi = np.broadcast_arrays(_as(s), _as(k_per_length), _as(psi))
    th = kap * s
    return np.stack([np.cos(psi) * np.sin(th), np.sin(psi) * np.sin(th), np.cos(th)], -1)


def tube_frame(k, phi, theta_t) -> np.ndarray:
    """Tube tip frame R = rot_z(phi + theta_t) rot_y(k) rot_z(-theta_t).

    Parameters
    ----------
    k : array_like
        Bending angle (rad).
    phi : array_like
        Base rotation about world z (rad).
    theta_t : array_like
        Tendon angle about body z from body x (rad).

    Returns
    -------
    numpy.ndarray
        Rotation matrices, shape (..., 3, 3); column 2 is the tip tangent.
    """
    k, phi, theta_t = np.broadcast_arrays(_as(k), _as(phi), _as(theta_t))
    return rot_z(phi + theta_t) @ rot_y(k) @ rot_z(-theta_t)


def tube_tip_cc(tension, phi, theta_t, length, offset, bending_stiffness,
                base=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """Constant-curvature tube tip: position p and frame R (paper section III-A).

    Parameters
    ----------
    tension : array_like
        Tendon tension (N).
    phi : array_like
        Base rotation about world z (rad).
    theta_t : array_like
        Tendon angle about body z (rad). tension, phi and theta_t broadcast.
    length : float
        Tube length (m).
    offset : float
        Tendon offset (m), d_t / 2.
    bending_stiffness : float
        EI (N m^2).
    base : array_like, optional
        Base position (m), shape (3,).

    Returns
    -------
    p : numpy.ndarray
        Tube tip (m), shape (..., 3).
    R : numpy.ndarray
        Tip frame (`tube_frame`), shape (..., 3, 3).
    """
    k = bending_angle(tension, length, offset, bending_stiffness)
    k, phi, theta_t = np.broadcast_arrays(k, _as(phi), _as(theta_t))
    p = arc_points(length, k / length, phi + theta_t, base)
    return p, tube_frame(k, phi, theta_t)


_BLOCK = 8192
"""Configurations per block of `forward_kinematics` (keeps the temporaries in cache)."""


def _fk_block(t, phi, b, c, out, c_k, theta_t, length, polarity_sign, base):
    """Chain tips of one block (flat 1-D inputs, b (m, 3)) written into out (m, 3)."""
    h = t * (0.5 * c_k)                      # half the bending angle
    sh = np.sin(h)
    ch = np.cos(h)
    sinc = np.divide(sh, h, out=np.ones_like(h), where=h != 0)
    sinc *= length                           # l sin(h) / h
    sh *= sinc                               # lateral:  l (1 - cos k) / k
    ch *= sinc                               # axial:    l sin k / k
    psi = phi + theta_t
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    scale = bx * bx
    scale += by * by
    scale += bz * bz
    np.sqrt(scale, out=scale)
    np.divide(c, scale, out=scale)
    if polarity_sign != 1.0:
        scale *= polarity_sign
    x = np.cos(psi)
    x *= sh
    x += base[0]
    out[:, 0] = x
    np.multiply(scale, bx, out=x)
    out[:, 0] += x
    y = np.sin(psi, out=psi)
    y *= sh
    y += base[1]
    out[:, 1] = y
    np.multiply(scale, by, out=y)
    out[:, 1] += y
    ch += base[2]
    out[:, 2] = ch
    np.multiply(scale, bz, out=ch)
    out[:, 2] += ch


def forward_kinematics(tension, phi, field_direction, *, theta_t, length, offset,
                       bending_stiffness, chain_length, base=(0.0, 0.0, 0.0),
                       polarity_sign=1.0, threads=None) -> np.ndarray:
    """Chain tip (distal ball centre) of the closed-form hybrid model, tip = p + l_c omega.

    The tube is a constant-curvature arc of fixed length and the extended chain a straight
    segment along omega = polarity_sign B^ (paper section III; docs/model.md, 'Equations and
    corrections to the paper': hybrid FK chain direction). Vectorised numpy over blocks of
    `_BLOCK` configurations (no Python loop over configurations); large inputs use a thread
    per core (numpy releases the GIL).

    Parameters
    ----------
    tension : array_like
        Tendon tension (N), shape (...).
    phi : array_like
        Base rotation about world z (rad), shape (...).
    field_direction : array_like
        Field direction B at the chain, shape (..., 3); normalised here.
    theta_t : float
        Tendon angle about body z (rad).
    length : float
        Tube length (m).
    offset : float
        Tendon offset (m).
    bending_stiffness : float
        EI (N m^2).
    chain_length : array_like
        Extended chain length l_c (m), shape (...): n d for n extended balls, 0 for a tube
        alone.
    base : array_like, optional
        Base position (m), shape (3,).
    polarity_sign : float, optional
        +1 for ``chain.polarity = "distal"`` (omega = B^), -1 for ``"proximal"``
        (omega = -B^; docs/model.md, 'Chain physics: polarity branches, contact, buckling').
    threads : int or None, optional
        Worker threads for large inputs; None uses one per core, 1 turns threading off.

    Returns
    -------
    numpy.ndarray
        Chain tips (m), shape (..., 3): the broadcast shape of tension, phi,
        field_direction[..., 0] and chain_length.

    Examples
    --------
    A straight tube (no tension) of 0.1 m with a 10 mm chain along the field, +y:

    >>> from hybrid_casadi.closedform import forward_kinematics
    >>> tip = forward_kinematics(0.0, 0.0, [0.0, 2.0, 0.0], theta_t=0.0, length=0.1,
    ...                          offset=0.003, bending_stiffness=2.7e-3, chain_length=0.01)
    >>> [round(float(x), 12) for x in tip]
    [0.0, 0.01, 0.1]

    Bent by pi/2 in the x-z plane (F = EI (pi/2) / (offset l)), the tube tip is at
    (2 l / pi, 0, 2 l / pi); it broadcasts over tensions:

    >>> import math
    >>> f = 2.7e-3 * (math.pi / 2) / (0.003 * 0.1)
    >>> tips = forward_kinematics([0.0, f], 0.0, [1.0, 0.0, 0.0], theta_t=0.0, length=0.1,
    ...                           offset=0.003, bending_stiffness=2.7e-3, chain_length=0.0)
    >>> tips.shape
    (2, 3)
    >>> [round(float(x), 12) for x in tips[1] * math.pi / 0.2]
    [1.0, 0.0, 1.0]
    """
    b = _as(field_direction)
    shape = np.broadcast_shapes(np.shape(tension), np.shape(phi), b.shape[:-1],
                                np.shape(chain_length))
    m = math.prod(shape)

    def flat(x):
        return np.ascontiguousarray(np.broadcast_to(_as(x), shape)).reshape(-1)

    t, p, c = flat(tension), flat(phi), flat(chain_length)
    b = np.ascontiguousarray(np.broadcast_to(b, shape + (3,))).reshape(-1, 3)
    out = np.empty((m, 3))
    args = (offset * length / bending_stiffness, float(theta_t), float(length),
            float(polarity_sign), _as(base))
    starts = range(0, m, _BLOCK)

    def work(i):
        j = min(i + _BLOCK, m)
        _fk_block(t[i:j], p[i:j], b[i:j], c[i:j], out[i:j], *args)

    n_threads = (os.cpu_count() or 1) if threads is None else threads
    if n_threads > 1 and m >= 8 * _BLOCK:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(work, starts))
    else:
        for i in starts:
            work(i)
    return out.reshape(shape + (3,))


def field_direction_at(points, magnet_position, magnet_moment) -> np.ndarray:
    """Unit point-dipole field direction B^ of the external magnet (paper section III).

    Parameters
    ----------
    points : array_like
        Evaluation points (m), shape (..., 3).
    magnet_position : array_like
        Magnet centre (m), shape (3,).
    magnet_moment : array_like
        Magnet dipole moment (A m^2), shape (3,).

    Returns
    -------
    numpy.ndarray
        Unit field directions, shape (..., 3); zero where the field vanishes.
    """
    return _unit(dipole_field(_as(points) - _as(magnet_position), magnet_moment))
