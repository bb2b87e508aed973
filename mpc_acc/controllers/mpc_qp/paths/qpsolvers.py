"""The qpsolvers path: the step's QP solved cold by any qpsolvers backend (``config.solver``).

The whole chain for a solver other than ``"osqp"``: no direct path, so that the
backend always solves the QP (they serve as independent references).
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["QPSOLVERS_OSQP", "QpSolversPath"]

FloatArray = npt.NDArray[np.float64]

QPSOLVERS_OSQP: dict[str, Any] = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 1_000_000, "polishing": True,
                                  "polish_refine_iter": 10, "sigma": 1e-9, "scaling": 1}
"""OSQP's settings through qpsolvers (``solver = "osqp-qpsolvers"``).

Cold ADMM on these QPs (every jerk at its bound, or ``v >= 0`` binding at standstill,
with multipliers up to 6e4 from the N = 10 terminal weights) needs up to ~1e5
iterations; with eps 1e-6 and max_iter 20000, 78 of 600 stop_and_go steps at N = 10
ended "max iterations" or "solved inaccurate", which qpsolvers reports as not found
(fallback: 0.38 m/s^2 in min_accel). One Ruiz pass, eps 1e-5 and max_iter 1e6 terminate
on all of them (at most ~1.2e5 iterations measured); polishing with sigma 1e-9 and 10
refinement passes then makes the point exact for its active set."""


class QpSolversPath:
    """A qpsolvers backend, cold, on the step's QP in deviation form.

    Parameters
    ----------
    step : StepData
        The controller's per-step QP.
    memory : SolutionMemory
        The last solution (its primal is recorded; no dual is known).
    name : str
        The qpsolvers backend (``"osqp"`` is OSQP through qpsolvers).

    Attributes
    ----------
    hits : int
        Steps answered (found).
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.OSQP

    def __init__(self, step: StepData, memory: SolutionMemory, name: str) -> None:
        self._memory = memory
        self.name = name
        self.hits = 0

    def try_solve(self, step: StepData) -> Solution:
        """The backend's answer (found or not: this path is the last)."""
        import qpsolvers

        lb, ub = step.lbd, step.ubd
        Pu = step.P_matrix(step.Px)
        Pfull = (Pu + Pu.T - sp.diags(Pu.diagonal())).tocsc()
        A = sp.csr_matrix(step.A)
        # Equalities to A y = b; each finite side of the other rows to G y <= h.
        eq = (lb == ub) & np.isfinite(lb)
        up = ~eq & np.isfinite(ub) & (ub < 1e20)
        lo = ~eq & np.isfinite(lb) & (lb > -1e20)
        G = sp.vstack([A[up], -A[lo]], format="csc")
        hvec = np.concatenate([ub[up], -lb[lo]])
        prob = qpsolvers.Problem(Pfull, step.q.copy(), G, hvec, sp.csc_matrix(A[eq]), lb[eq].copy())
        kwargs: dict[str, Any] = dict(QPSOLVERS_OSQP) if self.name == "osqp" else {}
        t1 = time.perf_counter()
        sol = qpsolvers.solve_problem(prob, solver=self.name, **kwargs)
        elapsed = time.perf_counter() - t1
        ok = bool(sol.found) and sol.x is not None
        x = np.asarray(sol.x, dtype=float) if ok else None
        if x is None or not np.all(np.isfinite(x)):
            return Solution(SolveStatus.FAILED, False, None, None, None, None, elapsed)
        self.hits += 1
        z = x + step.z_ref
        self._memory.record(z, None, step.t0, step.uniform)
        return Solution(SolveStatus.OSQP, True, z, None, None, None, elapsed)
