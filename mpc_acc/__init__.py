"""mpc-acc: adaptive cruise control on the minimum-jerk driver model.

The closed form (:mod:`mpc_acc.approach.closed_form`), the CasADi collocation OCP
(:mod:`mpc_acc.approach.collocation`) and their verification (:mod:`mpc_acc.approach.verify`)
solve the approach problem of Hiraoka et al. (2005).
"""

from mpc_acc.approach.closed_form import P_MONOTONE, P_STAR, ClosedForm, solve_closed_form
from mpc_acc.approach.collocation import CollocationResult, CollocationSettings, solve_collocation
from mpc_acc.approach.problem import Approach, load_approach
from mpc_acc.approach.trajectory import Trajectory
from mpc_acc.errors import InputError, MpcAccError, ParameterError, ProblemError, SolverError
from mpc_acc.limits import PROFILES, LimitProfile, get_profile

__version__ = "0.1.0"

__all__ = [
    "PROFILES",
    "P_MONOTONE",
    "P_STAR",
    "Approach",
    "ClosedForm",
    "CollocationResult",
    "CollocationSettings",
    "InputError",
    "LimitProfile",
    "MpcAccError",
    "ParameterError",
    "ProblemError",
    "SolverError",
    "Trajectory",
    "__version__",
    "get_profile",
    "load_approach",
    "solve_closed_form",
    "solve_collocation",
]
