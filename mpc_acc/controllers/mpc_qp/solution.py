"""What a solve path returns, its status, and the protocol every path follows.

The paths of :class:`~mpc_acc.controllers.mpc_qp.controller.MpcQpController` are
tried in order (:mod:`mpc_acc.controllers.mpc_qp.paths`); each one's
``try_solve(step)`` returns a :class:`Solution` when it answers the step (solved
or, for the last path, failed) and None to pass it on. Every exact path answers
only with the QP's optimum (:mod:`~mpc_acc.controllers.mpc_qp.certificate`).
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, ClassVar, NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.mpc_qp.stage import Stage

if TYPE_CHECKING:
    from mpc_acc.controllers.mpc_qp.data import StepData

__all__ = ["Solution", "SolvePath", "SolveStatus", "Stage"]

FloatArray = npt.NDArray[np.float64]


class SolveStatus(StrEnum):
    """Which path answered a step (str-valued: these are the strings ``simulate`` counts).

    OSQP's own status text (``"maximum iterations reached"``, ...) is reported as
    it comes when OSQP does not solve; :attr:`OSQP` is its ``"solved"``.
    """

    CLOSED_FORM = "solved (closed form)"
    PARAMETRIC = "solved (parametric KKT)"
    BANDED = "solved (banded KKT)"
    BANDED_SOFT = "solved (banded KKT, soft rows)"
    """The banded exact solve of an active set with time-gap or set-speed rows."""
    CACHED_KKT = "solved (cached KKT)"
    OSQP = "solved"
    """OSQP solved it (a qpsolvers backend that solves reports this too)."""
    FAILED = "failed"
    """A qpsolvers backend found no solution."""
    UNSOLVED = "unsolved"
    """No OSQP instance ran."""
    IPM = "solved (interior point)"
    """The banded interior-point method converged (``solver = "ipm"``)."""
    IPM_CAP = "interior point: iteration cap"
    """It ran into ``ipm_max_iter`` without converging."""
    IPM_NUMERICAL = "interior point: numerical failure"
    """A singular Newton system or a non-finite step."""
    DEADLINE = "deadline"
    """No path answered within the step's time budget (``step_budget``): the controller's fallback acts."""


class Solution(NamedTuple):
    """A path's answer for one step.

    Attributes
    ----------
    status : str
        A :class:`SolveStatus`, or OSQP's status text when it failed.
    ok : bool
        Whether the arrays are the QP's solution (finite).
    z : ndarray or None
        The primal in absolute coordinates (at least states and jerks; the slacks
        may be missing), None when not ok.
    v_l, a_l : ndarray or None
        Predicted leader speed and acceleration, when the path computed them itself
        (the parametric path skips the step's prediction); None: the step's.
    iterations : int or None
        Solver iterations (0 for the direct paths), None when unknown.
    solve_time_s : float
        Time spent in the path [s].
    """

    status: str
    ok: bool
    z: FloatArray | None
    v_l: FloatArray | None
    a_l: FloatArray | None
    iterations: int | None
    solve_time_s: float


class SolvePath(Protocol):
    """One way to solve a step's QP."""

    stage: ClassVar[Stage]
    """What of the step must be built before :meth:`try_solve`."""

    hits: int
    """Steps this path answered."""

    def try_solve(self, step: StepData) -> Solution | None:
        """The step's solution, or None to leave it to the next path."""
        ...
