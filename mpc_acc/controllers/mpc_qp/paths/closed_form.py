"""The closed-form path: the approach plan without a solver when no inequality binds (``options.fast_path``).

While the arrival is the horizon end only the last stage is tracked and, without
active inequalities, the QP is a terminal regulator whose optimum is the stage
mean of a quadratic jerk polynomial
(:func:`~mpc_acc.controllers.mpc_qp.fastpath.terminal_regulator`, the
piecewise-constant-jerk counterpart of Eq. 14). If that plan satisfies every row
of the QP (:func:`~mpc_acc.controllers.mpc_qp.certificate.certify`: acceleration,
jerk, ``v >= 0``, time gap and set speed at the stage ends, where the
piecewise-linear acceleration takes its extremes) it is the QP's unique optimum,
and no solver is called. OSQP backend only, so that the qpsolvers backends always
solve the QP.
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from mpc_acc.controllers.mpc_qp.certificate import certify
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.fastpath import terminal_regulator, terminal_weights
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["ClosedFormPath"]


class ClosedFormPath:
    """The terminal regulator in closed form, certified.

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    memory : SolutionMemory
        The last solution (this path records its answers there).

    Attributes
    ----------
    hits : int
        Steps answered.
    """

    stage: ClassVar[Stage] = Stage.BOUNDS
    status: ClassVar[SolveStatus] = SolveStatus.CLOSED_FORM

    def __init__(self, step: StepData, memory: SolutionMemory) -> None:
        L = step.layout
        self._memory = memory
        self._acc, self._jerk = L.rows("accel"), L.rows("jerk")
        self._slack_rows, self._slack_vars = slice(L.r_slack, L.m), slice(L.isg, L.n)
        self.hits = 0

    def try_solve(self, step: StepData) -> Solution | None:
        """The certified closed-form plan of an approach step, or None."""
        if not step.fast_ok:
            return None
        o, N, L = step.options, step.N, step.layout
        t1 = time.perf_counter()
        vl, al, hs = step.vl, step.al, step.hs
        c = step.headway.slope(float(vl[N]) if step.vq != step.vq else step.vq)
        w = terminal_weights(float(hs[-1]), step.T_h, o.w_gap, o.w_v, o.w_a, o.terminal_gain)
        target = (float(step.z_ref[3 * N]), float(vl[N]), float(al[N]))
        xl = step.xl
        gap, v, a, u = terminal_regulator(hs, step.gap0, step.v0, step.a0, xl[1:] - xl[:-1], target, w, o.w_u, c,
                                          step.tk)
        lb, ub = step.lower, step.upper
        if not certify(gap, v, a, u, lb[self._acc], ub[self._acc], ub[self._jerk], step.tg_plan, step.v_set):
            return None
        nx = 3 * (N + 1)
        z = np.zeros(L.n)
        z[0:nx:3], z[1:nx:3], z[2:nx:3] = gap, v, a
        z[L.iu:L.iu + N] = u
        # Dual for the next step: no bound active (the banded guess), slack bounds at their
        # multiplier -slack_lin; the dynamics multipliers are left at zero (OSQP warm start).
        y = np.zeros(L.m)
        y[self._slack_rows] = -step.q[self._slack_vars]
        mem = self._memory
        mem.record(z, y, step.t0, step.uniform)
        mem.active, mem.stable = mem.empty, None
        self.hits += 1
        return Solution(SolveStatus.CLOSED_FORM, True, z, None, None, 0, time.perf_counter() - t1)
