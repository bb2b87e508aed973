"""The cached-KKT path: an exact solve with the sparse factorisation of OSQP's last active set.

For active sets the banded system cannot hold (an active time-gap or set-speed
row): once P and A have stayed the same for two OSQP solves, the KKT system of
the active set of OSQP's dual is factorised (SuperLU) and kept while P and A do
not change. A later step is then two triangular solves; the candidate is
accepted only if every row is within its bounds and the active rows'
multipliers have the optimal sign (:mod:`~mpc_acc.controllers.mpc_qp.certificate`):
it is then the QP's solution, exact to rounding.
"""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from mpc_acc.controllers.mpc_qp.certificate import active_from_dual, feasible, row_violations, wrong_signs
from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["CachedKktPath"]

FloatArray = npt.NDArray[np.float64]

_REGULARISATION = 1e-12
"""A tiny negative (2,2) block keeps the factorisation defined should two active rows be
dependent; its effect (1e-12 times the multipliers) is far below the sign tolerance."""


class CachedKktPath:
    """The factorised KKT system of the last OSQP active set (``options.kkt_cache``).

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
    builds : int
        Factorisations made.
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.CACHED_KKT

    def __init__(self, step: StepData, memory: SolutionMemory) -> None:
        self._step = step
        self._memory = memory
        self._n, self._m = step.layout.n, step.layout.m
        # (A key, Px, rows, lower, upper, LU) of the active set factorised last.
        self._kkt: tuple[float, FloatArray, npt.NDArray[np.intp], Any, Any, Any] | None = None
        self.hits = 0
        self.builds = 0

    def try_solve(self, step: StepData) -> Solution | None:
        """The step's optimum from the cached factorisation, or None unless it is still optimal."""
        mem = self._memory
        if mem.primal is None:
            return None
        t0 = time.perf_counter()
        k = self._kkt
        key, Px, lb, ub = step.T_h, step.Px, step.lbd, step.ubd
        if k is None or k[0] != key or k[1] is not Px:
            return None
        _, _, rows, lower, upper, lu = k
        rhs = np.concatenate((-step.q, np.where(upper, ub[rows], lb[rows])))
        sol = lu.solve(rhs)
        if not math.isfinite(float(sol.sum())):
            return None
        x = sol[:self._n]
        lam = sol[self._n:]
        if not feasible(*row_violations(step.matvec_A(x), lb, ub)) or wrong_signs(lam, lower, upper).any():
            return None
        y = np.zeros(self._m)
        y[rows] = lam
        self.hits += 1
        z = x + step.z_ref
        mem.record(z, y, step.t0, step.uniform)
        mem.stable = (key, Px)
        return Solution(SolveStatus.CACHED_KKT, True, z, None, None, 0, time.perf_counter() - t0)

    def build(self, step: StepData, lb: FloatArray, ub: FloatArray, y: FloatArray) -> None:
        """Factorise the KKT system of the active set of OSQP's dual ``y`` for this step's P and A.

        ``y`` is exact when polished, else ``eps_retry``-accurate, hence
        :data:`~mpc_acc.controllers.mpc_qp.certificate.ACTIVE_TOL`. A wrong guess is
        harmless: :meth:`try_solve` rejects it.
        """
        from scipy.sparse.linalg import splu

        eq = lb == ub
        lo, up = active_from_dual(y)
        lower = ~eq & lo
        upper = ~eq & up
        rows = np.flatnonzero(eq | lower | upper)
        Pu = step.P_matrix(step.Px)
        Pf = Pu + sp.triu(Pu, 1, format="csc").T
        AS = sp.csr_matrix(step.A)[rows]
        K = sp.bmat([[Pf, AS.T], [AS, -_REGULARISATION * sp.eye(rows.size)]], format="csc")
        try:
            lu = splu(K)
        except RuntimeError:  # singular: leave it to OSQP
            self._kkt = None
            return
        self.builds += 1
        self._kkt = (step.T_h, step.Px, rows, lower[rows], upper[rows], lu)
