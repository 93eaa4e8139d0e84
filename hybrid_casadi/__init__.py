"""hybrid_casadi: statics, kinematics and inverse kinematics of hybrid tendon + magnetic
ball-chain continuum robots (Pittiglio et al.), with the tube's Cosserat equations and the
chain's magnetic energy in one CasADi/IPOPT problem."""

import os as _os

# The dense and sparse systems here are small (a few hundred to a few thousand unknowns):
# BLAS/OpenMP threads only add overhead, and on a loaded machine they are ruinous
# (a 500 x 500 eigh: 16 ms single-threaded, seconds multi-threaded). Parallelism is by
# process (`batch --workers`). Set before numpy loads; `stability` also limits at run time.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from .params import MU0, Chain, Environment, Magnet, PointLoad, Problem, Tendon, Tube  # noqa: E402
from .problem import load_problem  # noqa: E402
from .validation import ProblemError  # noqa: E402

__all__ = ["MU0", "Chain", "Environment", "Magnet", "PointLoad", "Problem", "ProblemError",
           "Tendon", "Tube", "load_problem"]
__version__ = "0.1.0"
