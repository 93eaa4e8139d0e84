"""hybrid_casadi: statics, kinematics and inverse kinematics of hybrid tendon + magnetic
ball-chain continuum robots (Pittiglio et al.), with the tube's Cosserat equations and the
chain's magnetic energy in one CasADi/IPOPT problem.

The public API (see the README's "Python" section)::

    import hybrid_casadi as hc
    problem = hc.load_problem("problems/paper.toml", {"tube.tendons.0.tension": 13.734})
    result = hc.forward(problem, model="coupled")        # ForwardResult
    ik = hc.inverse(problem, result.tip, result.tip_direction)   # IKResult

Importing the package changes no global state (environment variables, thread pools, the
matplotlib backend) and loads neither CasADi's solvers nor matplotlib; the command line sets
its process-wide options where the process starts.
"""

from .api import (
                  MODELS,
                  calibrate,
                  dexterity,
                  export_html,
                  export_vtk,
                  forward,
                  inverse,
                  jacobian,
                  load_problem,
                  propagate_uncertainty,
                  sweep,
                  validate_problem,
                  workspace,
)
from .document import to_document, with_values
from .params import MU0, Chain, Environment, Magnet, PointLoad, Problem, Tendon, Tube
from .results import ForwardResult, IKResult, Result, WorkspaceResult
from .validation import ProblemError

__all__ = ["MODELS", "MU0", "Chain", "Environment", "ForwardResult", "IKResult", "Magnet", "PointLoad",
           "Problem", "ProblemError", "Result", "Tendon", "Tube", "WorkspaceResult", "calibrate", "dexterity",
           "export_html", "export_vtk", "forward", "inverse", "jacobian", "load_problem", "propagate_uncertainty",
           "sweep", "to_document", "validate_problem", "with_values", "workspace"]
__version__ = "0.1.0"
