"""hybrid_casadi: statics, kinematics and inverse kinematics of hybrid tendon + magnetic
ball-chain continuum robots (Pittiglio et al.), with the tube's Cosserat equations and the
chain's magnetic energy in one CasADi/IPOPT problem."""

from .params import MU0, Chain, Environment, Magnet, PointLoad, Problem, Tendon, Tube
from .problem import load_problem
from .validation import ProblemError

__all__ = ["MU0", "Chain", "Environment", "Magnet", "PointLoad", "Problem", "ProblemError",
           "Tendon", "Tube", "load_problem"]
__version__ = "0.1.0"
