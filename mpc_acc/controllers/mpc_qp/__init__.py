"""mpc-qp: the minimum-jerk receding-horizon QP (see :mod:`~mpc_acc.controllers.mpc_qp.controller`).

=============== ===============================================================
module          concept
=============== ===============================================================
controller      :class:`MpcQpController`: the closed loop (arrival, leader memory, fallback)
options         :class:`MpcQpOptions`: typed option groups
layout          :class:`QpLayout`: variables, named row blocks, sparsity of P and A
data            :class:`StepData`: the per-step values (grid, bounds, P and A values)
warm            the last solution (warm start, active set)
solution        :class:`SolveStatus`, :class:`Solution`, the :class:`SolvePath` protocol
chain           the solve chain
lane            the steady lane: a parametric step decided and recorded in one pass
paths           one module per solve path
certificate     the optimality checks and their tolerances
fastpath        the closed-form terminal regulator (math)
parametric      the parametric form of a banded solve (math)
plan            :class:`Plan`
=============== ===============================================================
"""

from mpc_acc.controllers.common.prediction import leader_prediction
from mpc_acc.controllers.mpc_qp.controller import MpcQpController
from mpc_acc.controllers.mpc_qp.layout import QpLayout
from mpc_acc.controllers.mpc_qp.options import MpcQpOptions
from mpc_acc.controllers.mpc_qp.plan import Plan
from mpc_acc.controllers.mpc_qp.solution import Solution, SolvePath, SolveStatus

__all__ = [
           "MpcQpController",
           "MpcQpOptions",
           "Plan",
           "QpLayout",
           "Solution",
           "SolvePath",
           "SolveStatus",
           "leader_prediction",
]
