"""Closed-form kinematics and dexterous workspace (paper sections III and IV).

The model makes the paper's two simplifications: the tendon-actuated tube is a constant
curvature arc of fixed length (the tendon acts as a pure tip moment F d_t/2), and the
extended part of the ball chain is a straight segment along the field direction.

Conventions (docs/model.md, 'Frames and conventions'): world frame, tube base at ``base``,
straight tube along +z, tendon side +x. ``phi`` is the rotation of the whole robot about
world z, ``theta_t`` the tendon's angle about body z from body x, which sets the bending
plane. With the bending angle k = kappa l (kappa = F offset / EI)::

    w  = (l / k) (1 - cos k, 0, sin k)          (l, the tube length; w -> (0, 0, l) as k -> 0)
    p  = base + rot_z(phi + theta_t) w           tube tip
    R  = rot_z(phi + theta_t) rot_y(k) rot_z(-theta_t)
    tip = p + l_c omega                          chain tip (distal ball centre)

omega is the unit chain direction: the unit field of the external magnet at the tube tip
for the default ``polarity = "distal"`` (the paper's omega = B^); for ``"proximal"`` the
column's dipoles point back along the chain, so a chain whose dipoles align with B points
along -B^ (docs/model.md, 'Chain physics: polarity branches, contact, buckling'). l_c is the
extended length, n d for n extended balls of diameter d; inverse kinematics treats it as a
continuous unknown in (0, n d] (the chain is telescoping, the tube length fixed).

Layout (magpylib style), one job per module:

* `hybrid_casadi.closedform.kernels`: vectorised numpy kernels that broadcast over arrays of
  configurations and never loop over them in Python (rotations, arcs, `forward_kinematics`,
  `bending_angle` / `tension_for_angle`, `field_direction_at`);
* `hybrid_casadi.closedform.workspace`: the section IV bounds (`k_max`, `dexterous_radius`,
  `workspace_angles`, `approach_angles`);
* `hybrid_casadi.closedform.ik`: `inverse_kinematics`, `line_cylinder_roots`, the reason
  codes;
* `hybrid_casadi.closedform.results`: thin wrappers that take a
  ``hybrid_casadi.params.Problem`` and return the plain-JSON objects printed by the command
  line (`forward_result`, `ik_result`, `workspace_result`).

Every name is re-exported here: use ``from hybrid_casadi import closedform as cf``.

Modelling limits of the closed form (also stated in the results' ``warnings``): precurvature,
gravity, point loads and the chain's reaction on the tube are ignored; the external field
is always the point-dipole model (``magnet.field = "exact"`` is not used here); with several
tendons the forward kinematics superposes their tip moments, the inverse uses tendon 0 only.
"""

from __future__ import annotations

from .ik import (
    BAD_DIRECTION,
    DIRECTION_OUT_OF_RANGE,
    NO_CHAIN_LENGTH,
    OK,
    REASONS,
    TOO_FAR,
    IKSolution,
    inverse_kinematics,
    line_cylinder_roots,
)
from .kernels import (
    arc_points,
    arc_tangents,
    bending_angle,
    field_direction_at,
    forward_kinematics,
    rot_y,
    rot_z,
    tension_for_angle,
    tube_frame,
    tube_tip_cc,
)
from .results import _closest, _robot, forward_result, ik_result, workspace_result
from .workspace import K_PEAK, approach_angles, dexterous_radius, k_max, workspace_angles

__all__ = [
    "BAD_DIRECTION", "DIRECTION_OUT_OF_RANGE", "K_PEAK", "NO_CHAIN_LENGTH", "OK", "REASONS",
    "TOO_FAR", "IKSolution", "_closest", "_robot", "approach_angles", "arc_points",
    "arc_tangents", "bending_angle", "dexterous_radius", "field_direction_at",
    "forward_kinematics", "forward_result", "ik_result", "inverse_kinematics", "k_max",
    "line_cylinder_roots", "rot_y", "rot_z", "tension_for_angle", "tube_frame", "tube_tip_cc",
    "workspace_angles", "workspace_result",
]
