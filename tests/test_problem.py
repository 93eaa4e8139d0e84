"""Building a `Problem`: derived quantities by hand arithmetic, overrides, immutability."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import PROBLEMS

from hybrid_casadi import params
from hybrid_casadi.problem import apply_override, load_document, load_problem, parse_override
from hybrid_casadi.validation import ProblemError

PAPER = PROBLEMS / "paper.toml"
LITERAL = PAPER.with_name("paper_literal.toml")


@pytest.fixture(scope="module")
def paper() -> params.Problem:
    return load_problem(PAPER)


# --- derived quantities -------------------------------------------------------------------

def test_area_and_second_moment_of_the_6_by_3_5_mm_annulus(paper):
    od, idia = 0.006, 0.0035
    # A = pi (36e-6 - 12.25e-6) / 4 = pi 23.75e-6 / 4
    assert paper.tube.area == pytest.approx(math.pi * 23.75e-6 / 4, rel=1e-12)
    assert paper.tube.area == pytest.approx(1.86532e-5, rel=1e-5)
    # I = pi (1296e-12 - 150.0625e-12) / 64 = pi 1145.9375e-12 / 64
    assert paper.tube.second_moment == pytest.approx(math.pi * 1145.9375e-12 / 64, rel=1e-12)
    assert paper.tube.second_moment == pytest.approx(5.6250e-11, rel=1e-4)
    assert paper.tube.polar_moment == pytest.approx(2 * math.pi * (od**4 - idia**4) / 64)


def test_bending_stiffness_of_paper_toml(paper):
    # EI = 47.38e6 Pa * 5.6250e-11 m^4 = 2.665e-3 N m^2
    assert paper.tube.bending_stiffness == pytest.approx(2.665e-3, rel=1e-3)
    literal = load_problem(LITERAL)
    assert literal.tube.bending_stiffness == pytest.approx(4.10e9 * 5.6250e-11, rel=1e-4)


def test_stiffness_diagonal(paper):
    e, g = 47.38e6, 34.13e6
    a, i = math.pi * 23.75e-6 / 4, math.pi * 1145.9375e-12 / 64
    k = paper.tube.stiffness_diagonal
    assert k.shape == (6,)
    np.testing.assert_allclose(k, [g * a, g * a, e * a, e * i, e * i, g * 2 * i], rtol=1e-12)
    assert k[3] == pytest.approx(2.665e-3, rel=1e-3)


def test_mass_per_length(paper):
    assert paper.tube.mass_per_length == pytest.approx(1320.0 * math.pi * 23.75e-6 / 4)


def test_ball_dipole_moment(paper):
    # V = pi d^3 / 6 = 1.6758e-8 m^3; mu = 1.32 V / (4 pi 1e-7) = 0.0176 A m^2
    volume = math.pi * 0.003175**3 / 6
    assert params.sphere_volume(0.003175) == pytest.approx(volume)
    assert volume == pytest.approx(1.6758e-8, rel=1e-4)
    assert paper.chain.dipole_moment == pytest.approx(1.32 * volume / (4e-7 * math.pi), rel=1e-12)
    assert paper.chain.dipole_moment == pytest.approx(0.0176, rel=2e-3)
    assert paper.chain.inside_balls == 6


def test_magnet_moment(paper):
    # V = pi 0.0762^2 / 4 * 0.0381 = 1.7375e-4 m^3; mu_e = 1.48 V / mu0 = 204.6 A m^2
    volume = math.pi * 0.0762**2 / 4 * 0.0381
    assert params.cylinder_volume(0.0762, 0.0381) == pytest.approx(volume)
    assert paper.magnet.dipole_moment == pytest.approx(204.6, rel=1e-3)
    np.testing.assert_allclose(paper.magnet.moment_vector, [0.0, paper.magnet.dipole_moment, 0.0])


def test_mu0():
    assert params.MU0 == pytest.approx(1.2566370614e-6, rel=1e-10)


def test_tendon_body_offset(paper):
    r = paper.tube.tendons[0].body_offset
    np.testing.assert_allclose(r, [0.003 * math.cos(-0.4677), 0.003 * math.sin(-0.4677), 0.0])
    assert np.linalg.norm(r) == pytest.approx(0.003)


def test_paper_values_and_defaults(paper):
    assert paper.name == "paper (self-consistent)"
    assert paper.source == str(PAPER)
    assert paper.tube.length == 0.1016
    assert paper.environment.gravity == (-9.81, 0.0, 0.0)
    assert paper.solver.nodes == 20
    assert paper.ik.magnet_max_distance == 0.30
    assert paper.loads == ()
    assert paper.has_chain and paper.chain.polarity == "distal"
    assert paper.magnet.field == "dipole"
    for vec in (paper.tube.precurvature, paper.tube.base_position, paper.magnet.position):
        assert isinstance(vec, tuple) and len(vec) == 3
        assert all(isinstance(c, float) for c in vec)


# --- overrides --------------------------------------------------------------------------------

def test_override_scalar_by_dotted_path():
    problem = load_problem(PAPER, ["tube.length=0.12", "chain.extended_balls=8"])
    assert problem.tube.length == 0.12
    assert problem.chain.extended_balls == 8
    assert problem.chain.inside_balls == 2


def test_override_list_item_by_index():
    problem = load_problem(PAPER, ["tube.tendons.0.tension=3.924"])
    assert problem.tube.tendons[0].tension == 3.924
    np.testing.assert_array_equal(problem.tube.tensions, [3.924])
    problem = load_problem(PAPER, ["tube.base_position.2=0.01"])
    assert problem.tube.base_position == (0.0, 0.0, 0.01)


def test_override_vectors_strings_and_new_keys():
    problem = load_problem(PAPER, ["magnet.direction=[0,-1,0]", 'magnet.field="exact"',
                                   "chain.polarity=proximal", "solver.nodes=60"])
    assert problem.magnet.direction == (0.0, -1.0, 0.0)
    assert problem.magnet.field == "exact"
    assert problem.chain.polarity == "proximal"
    assert problem.solver.nodes == 60
    problem = load_problem(PAPER, ["loads=[{s = 0.05, force = [0, 0.1, 0]}]"])
    assert problem.loads == (params.PointLoad(0.05, (0.0, 0.1, 0.0), (0.0, 0.0, 0.0)),)


def test_overrides_apply_in_order_and_do_not_touch_the_file():
    before = PAPER.read_text(encoding="utf-8")
    problem = load_problem(PAPER, ["tube.length=0.2", "tube.length=0.15"])
    assert problem.tube.length == 0.15
    assert PAPER.read_text(encoding="utf-8") == before
    assert load_problem(PAPER).tube.length == 0.1016


def test_parse_override_values():
    assert parse_override("a.b=3.924") == ("a.b", 3.924)
    assert parse_override("a.b = 4") == ("a.b", 4)
    assert parse_override("a=[0, 1, 0]") == ("a", [0, 1, 0])
    assert parse_override('a="exact"') == ("a", "exact")
    assert parse_override("a=exact") == ("a", "exact")
    assert parse_override("a=true") == ("a", True)
    assert parse_override('a="x=y"') == ("a", "x=y")  # the first "=" splits
    with pytest.raises(ProblemError):
        parse_override("a=[1,")


def test_apply_override_errors_and_creation():
    doc = load_document(PAPER)
    apply_override(doc, "solver.tolerance", 1e-8)
    assert doc["solver"]["tolerance"] == 1e-8
    apply_override(doc, "loads", [])
    apply_override(doc, "new.table.key", 1)  # creates tables; validation rejects it later
    assert doc["new"] == {"table": {"key": 1}}
    for path in ("tube.tendons.1.tension", "tube.tendons.x.tension", "tube.length.x"):
        with pytest.raises(ProblemError, match=r"tube\."):
            apply_override(doc, path, 1.0)


# --- immutability and normalisation -------------------------------------------------------

@pytest.mark.parametrize("cls", [params.Problem, params.Tube, params.Tendon, params.Chain,
                                 params.Magnet, params.PointLoad, params.Environment,
                                 params.SolverOptions, params.IKOptions])
def test_parameter_classes_are_frozen_dataclasses(cls):
    assert dataclasses.is_dataclass(cls)
    assert cls.__dataclass_params__.frozen


def test_problem_is_immutable(paper):
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.tube.length = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.magnet = None  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.tube.tendons[0].tension = 1.0  # type: ignore[misc]
    assert isinstance(paper.tube.tendons, tuple)
    assert isinstance(paper.loads, tuple)
    hash(paper.tube.tendons[0])


def test_with_tensions_returns_a_new_problem(paper):
    loaded = paper.with_tensions([13.734])
    assert loaded.tube.tendons[0].tension == 13.734
    assert paper.tube.tendons[0].tension == 0.0
    assert loaded.tube.length == paper.tube.length
    with pytest.raises(ValueError):
        paper.with_tensions([1.0, 2.0])


@pytest.mark.parametrize("given, expected", [
    ("[0,1,0]", (0.0, 1.0, 0.0)),
    ("[0,0,-1]", (0.0, 0.0, -1.0)),
    ("[0,3,4]", (0.0, 0.6, 0.8)),
    ("[1e-200,0,0]", (1.0, 0.0, 0.0)),
    ("[1e300,1e300,0]", (math.sqrt(0.5), math.sqrt(0.5), 0.0)),
    ("[2,2,2]", (3**-0.5,) * 3),
])
def test_magnet_direction_normalised_on_load(given, expected):
    problem = load_problem(PAPER, [f"magnet.direction={given}"])
    assert problem.magnet.direction == pytest.approx(expected, rel=1e-12)
    assert math.hypot(*problem.magnet.direction) == pytest.approx(1.0, rel=1e-12)


def test_tube_alone():
    problem = load_problem(PAPER, ["chain.total_balls=0", "chain.extended_balls=0"])
    assert problem.chain is None and not problem.has_chain
    assert problem.magnet is not None  # kept, unused
