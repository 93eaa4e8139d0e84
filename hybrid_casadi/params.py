"""Immutable, typed parameter objects of a hybrid robot problem (SI units).

All derived quantities (areas, second moments, stiffnesses, dipole moments) are
computed here and only here, so every model reads the same numbers.

The data flow of the package is one way::

    problem file -> problem.load_problem -> Problem (this module) -> NLP -> result
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

MU0 = 4e-7 * math.pi
"""Vacuum permeability, T m / A (the value the magnet data sheets use)."""

Vec3 = tuple[float, float, float]


def sphere_volume(diameter: float) -> float:
    """Volume of a sphere of the given diameter, m^3."""
    return math.pi * diameter**3 / 6.0


def cylinder_volume(diameter: float, length: float) -> float:
    """Volume of a cylinder, m^3."""
    return math.pi * diameter**2 / 4.0 * length


def dipole_moment(remanence: float, volume: float) -> float:
    """Magnitude of the dipole moment of a uniformly magnetised body, mu = Br V / mu0 (A m^2)."""
    return remanence * volume / MU0


@dataclass(frozen=True)
class Tendon:
    """A straight tendon routed parallel to the centreline, terminated at the tip.

    offset : m, distance from the centreline; angle : rad about body z from body x;
    tension : N.
    """

    offset: float
    angle: float
    tension: float

    @property
    def body_offset(self) -> np.ndarray:
        """Tendon position in the cross-section, body frame, m (r_i of Rucker & Webster 2011)."""
        return np.array([self.offset * math.cos(self.angle), self.offset * math.sin(self.angle), 0.0])


@dataclass(frozen=True)
class Tube:
    """The tendon-actuated tube (paper section II-A)."""

    length: float
    outer_diameter: float
    inner_diameter: float
    youngs_modulus: float
    shear_modulus: float
    density: float
    precurvature: Vec3 = (0.0, 0.0, 0.0)
    base_position: Vec3 = (0.0, 0.0, 0.0)
    base_rotation: float = 0.0
    tendons: tuple[Tendon, ...] = ()

    @property
    def area(self) -> float:
        """Cross-section area A = pi (OD^2 - ID^2) / 4, m^2."""
        return math.pi * (self.outer_diameter**2 - self.inner_diameter**2) / 4.0

    @property
    def second_moment(self) -> float:
        """Second moment of area I = pi (OD^4 - ID^4) / 64, m^4."""
        return math.pi * (self.outer_diameter**4 - self.inner_diameter**4) / 64.0

    @property
    def polar_moment(self) -> float:
        """Polar moment of area J = 2 I (circular annulus), m^4."""
        return 2.0 * self.second_moment

    @property
    def bending_stiffness(self) -> float:
        """EI, N m^2."""
        return self.youngs_modulus * self.second_moment

    @property
    def stiffness_diagonal(self) -> np.ndarray:
        """Diagonal of K = diag(GA, GA, EA, EI, EI, GJ) for (v, u) (Rucker & Webster 2011)."""
        e, g, a, i = self.youngs_modulus, self.shear_modulus, self.area, self.second_moment
        return np.array([g * a, g * a, e * a, e * i, e * i, g * 2.0 * i])

    @property
    def mass_per_length(self) -> float:
        """rho A, kg/m."""
        return self.density * self.area

    @property
    def tensions(self) -> np.ndarray:
        return np.array([t.tension for t in self.tendons], dtype=float)


@dataclass(frozen=True)
class Chain:
    """The telescoping chain of permanent-magnet spheres (paper section II-B)."""

    ball_diameter: float
    ball_mass: float
    remanence: float
    total_balls: int
    extended_balls: int
    polarity: str = "distal"
    pusher: str = "tip"  # "tip" | "fixed_wire": the pusher wire convention (coupled model, `nlp`)

    @property
    def inside_balls(self) -> int:
        return self.total_balls - self.extended_balls

    @property
    def dipole_moment(self) -> float:
        """mu = Br V / mu0 with V the sphere volume, A m^2 (about 0.0176 for the paper's balls)."""
        return dipole_moment(self.remanence, sphere_volume(self.ball_diameter))


@dataclass(frozen=True)
class Magnet:
    """The external permanent magnet, an axially magnetised cylinder."""

    position: Vec3
    direction: Vec3
    remanence: float
    diameter: float
    length: float
    field: str = "dipole"

    @property
    def dipole_moment(self) -> float:
        """mu_e = Br V / mu0 with V the cylinder volume, A m^2 (204.6 for the paper's N52)."""
        return dipole_moment(self.remanence, cylinder_volume(self.diameter, self.length))

    @property
    def moment_vector(self) -> np.ndarray:
        return self.dipole_moment * np.asarray(self.direction, dtype=float)


@dataclass(frozen=True)
class PointLoad:
    """A dead point load on the tube: force (N) and moment (N m), world frame, at arc length s (m)."""

    s: float
    force: Vec3 = (0.0, 0.0, 0.0)
    moment: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Environment:
    gravity: Vec3 = (-9.81, 0.0, 0.0)


@dataclass(frozen=True)
class SolverOptions:
    nodes: int = 20
    tolerance: float = 1e-10
    max_iterations: int = 500
    starts: int = 1
    print_level: int = 0
    discretisation_tolerance: float = 1e-6  # m, tip error estimate (docs/accuracy.md)
    eigenvalue: bool = False
    """Report ``solver.reduced_hessian_min_eigenvalue`` (a diagnostic: a sparse LU and a
    Lanczos run, 40-60 % of a warm forward call); ``stable`` is decided either way."""


@dataclass(frozen=True)
class IKOptions:
    """Bounds and choices of inverse kinematics (`[ik]` table)."""

    max_tension: float = 20.0
    magnet_min_distance: float = 0.05
    magnet_max_distance: float = 0.30
    keepout_normal: Vec3 | None = None
    keepout_point: Vec3 = (0.0, 0.0, 0.0)
    keepout_sphere_center: Vec3 | None = None
    keepout_sphere_radius: float = 0.0
    regularization: str = "tension"
    direction_weight: float = 1.0
    magnet_clearance: float = 0.005  # m, magnet cylinder to robot surface (magnet-position free)
    insertion_min: float = 0.0  # m, base moved along world z (insertion free)
    insertion_max: float = 0.05  # m
    extended_balls_min: int = 1  # extension free
    extended_balls_max: int = 10
    tube_fit: bool = False  # sequential IK: the tube as a fit of (tension, rotation) (`hybrid_casadi.tube_fit`)


@dataclass(frozen=True)
class Problem:
    """A complete, validated problem. Built by `hybrid_casadi.problem.load_problem`."""

    name: str
    tube: Tube
    chain: Chain | None
    magnet: Magnet | None
    environment: Environment = field(default_factory=Environment)
    loads: tuple[PointLoad, ...] = ()
    solver: SolverOptions = field(default_factory=SolverOptions)
    ik: IKOptions = field(default_factory=IKOptions)
    source: str = "<memory>"

    @property
    def has_chain(self) -> bool:
        return self.chain is not None and self.chain.total_balls > 0

    def with_tensions(self, tensions) -> Problem:
        tendons = tuple(
            replace(t, tension=float(x)) for t, x in zip(self.tube.tendons, tensions, strict=True)
        )
        return replace(self, tube=replace(self.tube, tendons=tendons))
