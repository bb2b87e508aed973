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
solve the QP. With numba (``ipm_compiled``) the plan and its certificate are one
compiled call (:func:`~mpc_acc.controllers.mpc_qp.kernels.closed_form`: the same
algebra, its sums stage by stage where numpy's dot products sum in BLAS's order,
so the plans agree to rounding).
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from mpc_acc.controllers.mpc_qp import kernels
from mpc_acc.controllers.mpc_qp.certificate import CLOSED_FORM_TOL, certify
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.fastpath import terminal_regulator, terminal_weights
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["ClosedFormPath"]

FloatArray = npt.NDArray[np.float64]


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

    def __init__(self, step: StepData, memory: SolutionMemory, compiled: bool = True) -> None:
        L = step.layout
        self._memory = memory
        self._acc, self._jerk = L.rows("accel"), L.rows("jerk")
        self._slack_rows, self._slack_vars = slice(L.r_slack, L.m), slice(L.isg, L.n)
        self.compiled = bool(compiled and kernels.AVAILABLE)
        self.hits = 0

    def warm_up(self, step: StepData) -> None:
        """Compile, or load from numba's cache, the compiled plan on a step's QP (nothing is recorded)."""
        if self.compiled:
            self._plan(step)

    def _plan(self, step: StepData) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None:
        """The closed-form plan ``(gap, v, a, u)`` of the step if certified, else None."""
        o, N = step.options, step.N
        vl, hs = step.vl, step.hs
        c = step.headway.slope(float(vl[N]) if step.vq != step.vq else step.vq)
        w = terminal_weights(float(hs[-1]), step.T_h, o.w_gap, o.w_v, o.w_a, o.terminal_gain)
        target = (float(step.z_ref[3 * N]), float(vl[N]), float(step.al[N]))
        xl = step.xl
        lb, ub = step.lower, step.upper
        if self.compiled:
            gap, v, a, u = np.empty(N + 1), np.empty(N + 1), np.empty(N + 1), np.empty(N)
            # Python floats throughout, so that an int from a problem file cannot make numba compile
            # another specialisation inside the loop.
            if kernels.closed_form(hs, step.tk, float(step.gap0), float(step.v0), float(step.a0), xl, *target, *w,
                                   float(o.w_u), float(c), lb[self._acc], ub[self._acc], ub[self._jerk],
                                   float(step.tg_plan), float(step.v_set), CLOSED_FORM_TOL, gap, v, a, u) is not None:
                return None
            return gap, v, a, u
        gap, v, a, u = terminal_regulator(hs, step.gap0, step.v0, step.a0, xl[1:] - xl[:-1], target, w, o.w_u, c,
                                          step.tk)
        if not certify(gap, v, a, u, lb[self._acc], ub[self._acc], ub[self._jerk], step.tg_plan, step.v_set):
            return None
        return gap, v, a, u

    def try_solve(self, step: StepData) -> Solution | None:
        """The certified closed-form plan of an approach step, or None."""
        if not step.fast_ok:
            return None
        N, L = step.N, step.layout
        t1 = time.perf_counter()
        plan = self._plan(step)
        if plan is None:
            return None
        gap, v, a, u = plan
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
