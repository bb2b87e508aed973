"""mpc-qp's solve paths, one module each, tried in this order (fastest first).

=================== ============== =====================================================
path                stage needed   answers
=================== ============== =====================================================
parametric          grid           steady following: a recurring banded solve, one mat-vec
closed form         bounds         an approach with no active inequality
banded              matrices       the guessed active set of the bound rows, exactly
banded, soft rows   matrices       the guessed active set of every row (slacks free), exactly
cached KKT          matrices       OSQP's last active set (with soft rows), exactly
interior point      matrices       everything else (the last resort, ``solver = "ipm"``, default)
OSQP                matrices       everything else (the last resort, ``solver = "osqp"``)
qpsolvers           matrices       every step, cold (any other backend)
=================== ============== =====================================================

Each has ``stage``, ``hits`` and ``try_solve(step) -> Solution | None``
(:class:`~mpc_acc.controllers.mpc_qp.solution.SolvePath`).
"""

from mpc_acc.controllers.mpc_qp.paths.banded import BandedPath
from mpc_acc.controllers.mpc_qp.paths.banded_soft import BandedSoftPath
from mpc_acc.controllers.mpc_qp.paths.cached_kkt import CachedKktPath
from mpc_acc.controllers.mpc_qp.paths.closed_form import ClosedFormPath
from mpc_acc.controllers.mpc_qp.paths.ipm import IpmPath
from mpc_acc.controllers.mpc_qp.paths.osqp import OsqpPath
from mpc_acc.controllers.mpc_qp.paths.parametric import ParametricPath
from mpc_acc.controllers.mpc_qp.paths.qpsolvers import QpSolversPath

__all__ = ["BandedPath", "BandedSoftPath", "CachedKktPath", "ClosedFormPath", "IpmPath", "OsqpPath", "ParametricPath",
           "QpSolversPath"]
