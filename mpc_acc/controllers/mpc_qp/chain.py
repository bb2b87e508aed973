"""The solve chain: mpc-qp's paths in order, the step's QP built just as far as each needs.

For the OSQP backend the chain is parametric, closed form, banded, banded with
soft rows, cached KKT, OSQP (each one only when its option is on); for a
qpsolvers backend it is that backend alone. The first path that answers wins; a
banded answer (or a soft banded one whose set holds no soft row) also teaches the
parametric path its map. That lesson is only for later steps, so it waits until
the command is out: :meth:`SolveChain.learn` runs it, called by the controller's
``idle()`` between steps, or at the start of the next solve if nobody called it.
"""

from __future__ import annotations

from collections.abc import Sequence

from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.paths import ParametricPath
from mpc_acc.controllers.mpc_qp.solution import Solution, SolvePath, SolveStatus

__all__ = ["SolveChain"]

_BANDED = SolveStatus.BANDED
_BANDED_SOFT = SolveStatus.BANDED_SOFT


class SolveChain:
    """Paths tried in order on one :class:`StepData`.

    Parameters
    ----------
    paths : sequence of SolvePath
        In order; the last one always answers (OSQP or a qpsolvers backend).
    parametric : ParametricPath or None
        The parametric path, if in the chain (it learns from banded answers).
    """

    def __init__(self, paths: Sequence[SolvePath], parametric: ParametricPath | None = None) -> None:
        self.paths = tuple(paths)
        self.parametric = parametric
        self.pending: StepData | None = None
        """The step whose banded answer waits for :meth:`learn` (None: no lesson pending)."""

    def solve(self, step: StepData, searched: tuple[float, int, float, int, float] | None = None) -> Solution:
        """The first answer of the paths for the step (built up to each path's stage).

        A lesson of the last solve still pending (:meth:`learn` not called) is taken
        first, before ``step`` is rebuilt for a new observation... so callers that
        never call :meth:`learn` get the same answers, paying for it here.
        ``searched``: the parametric key whose map search already failed on this
        step's data (the steady lane's ``refused_key``): the parametric path is
        skipped, with the key it would have set.
        """
        skip = None
        if searched is not None and self.parametric is not None:
            step.param_key, skip = searched, self.parametric
        for path in self.paths:
            if path is skip:
                continue
            if step.stage < path.stage:
                step.advance(path.stage)
            sol = path.try_solve(step)
            if sol is not None:
                if self.parametric is not None and (sol.status is _BANDED or sol.status is _BANDED_SOFT):
                    self.pending = step  # a set with soft rows leaves memory.active None: no map
                return sol
        raise AssertionError("the last solve path always answers")  # pragma: no cover

    def learn(self, eager: bool = False) -> bool:
        """Teach the parametric path the last solve's banded answer, if one is pending.

        Must run before the step's QP is rebuilt for the next observation (its data
        are read). ``eager``: build its map now (the answer of a prepared, predicted
        QP), not only once a second solve was answered by the same system. Returns
        whether there was one.
        """
        step, self.pending = self.pending, None
        if step is None or self.parametric is None:
            return False
        self.parametric.learn(step, eager)
        return True
