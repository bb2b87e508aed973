"""The OSQP path: two instances set up once, warm-started, polished; the chain's last resort.

Two instances: a fast one (``osqp_scaling`` Ruiz passes, ``eps``, polishing per
``polish``) for warm-started steps and a robust one (OSQP's default 10 passes,
``min(eps, 1e-3)``, always polished) for cold starts and as a retry. Measured cold
first plan: ~400-1300 iterations with 10 passes, 1000-8000 with one; warm steps: 15
iterations either way, but the per-step matrix update (re-scaling +
refactorisation) costs ~90 us with 10 passes.

Loose ADMM tolerance + polishing: polishing solves the KKT system of the detected
active set exactly, so a polished solution is exact (~1e-10) after ~15
warm-started iterations; when polishing fails the step is re-solved at
``eps_retry``. Termination is checked every ``check_termination`` iterations
(OSQP's default 25) because warm steps converge in ~15.
"""

from __future__ import annotations

import math
import time
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from mpc_acc.controllers.mpc_qp.data import StepData
from mpc_acc.controllers.mpc_qp.options import MpcQpOptions
from mpc_acc.controllers.mpc_qp.paths.banded import BandedPath
from mpc_acc.controllers.mpc_qp.paths.cached_kkt import CachedKktPath
from mpc_acc.controllers.mpc_qp.solution import Solution, SolveStatus, Stage
from mpc_acc.controllers.mpc_qp.warm import SolutionMemory

__all__ = ["OsqpPath"]

FloatArray = npt.NDArray[np.float64]

ROBUST_SCALING = 10  # Ruiz passes of the robust instance (OSQP's default)
ROBUST_EPS = 1e-3  # loosest ADMM tolerance of the robust instance


class OsqpPath:
    """Warm-started OSQP (fast instance, then the robust one).

    Parameters
    ----------
    step : StepData
        The controller's per-step QP (its values at set-up are OSQP's initial data).
    memory : SolutionMemory
        The last solution (the warm start; this path records its answers there).
    options : MpcQpOptions
        OSQP's settings.
    kkt : CachedKktPath or None
        Seeded with OSQP's active set once P and A have stayed the same for two
        solves (never on every step of an approach, where they change each step).
    banded : BandedPath or None
        Active sets it can hold are left to it (no KKT factorisation for them).

    Attributes
    ----------
    instances : list
        The ``osqp.OSQP`` objects (fast, robust).
    matrix_updates : int
        Solves that had to send new P or A values (each re-scales and refactorises).
    hits : int
        Steps answered (solved).
    """

    stage: ClassVar[Stage] = Stage.MATRICES
    status: ClassVar[SolveStatus] = SolveStatus.OSQP

    def __init__(self, step: StepData, memory: SolutionMemory, options: MpcQpOptions,
                 kkt: CachedKktPath | None, banded: BandedPath | None) -> None:
        import osqp

        self._memory = memory
        self._kkt = kkt
        self._banded = banded
        self._eps_retry = options.eps_retry
        self._max_iter = options.max_iter
        L = step.layout
        P = sp.csc_matrix((step.P_vals[L.P_order], L.P.indices, L.P.indptr), shape=L.P.shape)
        A = sp.csc_matrix((step.A_vals[L.A_order], L.A.indices, L.A.indptr), shape=L.A.shape)
        o = options
        self.instances: list[Any] = []
        self._A_set: list[float] = []  # grid key (T_h) of the A values each instance holds
        self._P_set: list[FloatArray] = []  # P values each instance holds
        self._eps_set: list[float] = []  # ADMM tolerance of each polishing instance (0: no retry)
        self.inf = 1e30
        for scaling, eps, polish in ((o.osqp_scaling, o.eps, o.polish), (ROBUST_SCALING, min(o.eps, ROBUST_EPS), True)):
            solver = osqp.OSQP()
            solver.setup(
                P, step.q, A, step.lower, step.upper,
                eps_abs=eps, eps_rel=eps, max_iter=o.max_iter, polishing=polish,
                warm_starting=True, verbose=False, check_termination=o.check_termination,
                scaling=scaling, rho=o.rho, sigma=o.sigma, alpha=o.alpha,
                adaptive_rho=o.adaptive_rho, adaptive_rho_interval=o.adaptive_rho_interval,
                polish_refine_iter=o.polish_refine_iter,
            )
            self.instances.append(solver)
            self._eps_set.append(eps if polish else 0.0)
            self._A_set.append(step.A_key)
            self._P_set.append(P.data.copy())
            self.inf = float(solver.constant("OSQP_INFTY"))
            self._time_limit_status = int(solver.constant("OSQP_TIME_LIMIT_REACHED"))
        self.matrix_updates = 0
        self.hits = 0

    def run(self, which: int) -> tuple[int, str, int, int, FloatArray, FloatArray]:
        """Run instance ``which`` on its current data.

        Returns (status_val, status, iterations, status_polish, x, y). The compiled
        solver object is called directly: the Python wrapper's ``solve`` copies every
        info field into a namespace and ``update`` re-reads constants (~15 us a step).
        """
        core = self.instances[which]._solver
        core.solve()
        info = core.info
        sol = core.solution
        return (int(info.status_val), str(info.status), int(info.iter), int(info.status_polish),
                np.array(sol.x, dtype=float), np.array(sol.y, dtype=float))

    def try_solve(self, step: StepData) -> Solution:
        """OSQP's answer for the step (solved or not: this path is the last)."""
        mem = self._memory
        key, Ax, Px = step.T_h, step.Ax, step.Px
        order = (1,) if mem.primal is None else (0, 1)
        x_ws, y_ws = mem.warm_start(step)
        it = 0
        elapsed = 0.0
        x: FloatArray | None = None
        status: str = SolveStatus.UNSOLVED
        ok = False
        inf = self.inf
        lb = np.maximum(step.lbd, -inf)
        ub = np.minimum(step.ubd, inf)
        deadline = step.deadline
        for which in order:
            t1 = time.perf_counter()
            solver = self.instances[which]
            core = solver._solver
            if deadline != math.inf:
                # The step's budget: what is left of it is OSQP's time limit (0 means none to OSQP).
                left = deadline - t1
                if left <= 0.0:
                    status = SolveStatus.DEADLINE
                    break
                solver.update_settings(time_limit=left)
            core.update_data_vec(q=None, l=lb, u=ub)
            # Matrix values only when they changed: every update re-scales and refactorises
            # the KKT system. After an arrival (grid fixed) with a constant-speed leader
            # neither P nor A changes.
            new_A = self._A_set[which] != key
            # Px comes from a cache, so an unchanged P is usually the very same array.
            new_P = self._P_set[which] is not Px and not np.array_equal(self._P_set[which], Px)
            if new_A or new_P:
                core.update_data_mat(P_x=Px if new_P else None, P_i=None, A_x=Ax if new_A else None, A_i=None)
                self.matrix_updates += 1
                self._A_set[which] = key
                self._P_set[which] = Px
            core.warm_start(x_ws, y_ws)
            sv, status, its, spol, xs, ys = self.run(which)
            it += its
            if self._eps_set[which] and sv in (1, 2) and spol != 1:
                # Polishing failed: the ADMM point is only eps-accurate; tighten and continue
                # from it. OSQP's solve() does not reset its info (only the data updates and
                # setup do), so a retry that runs into max_iter still reports the first
                # solve's "solved": it is judged by its iterations and residuals instead. Not
                # converged, it is kept only if it reduced both residuals, else the
                # eps-accurate point is used.
                eps = self._eps_retry
                res0 = (core.info.prim_res, core.info.dual_res)
                solver.update_settings(eps_abs=eps, eps_rel=eps)
                retry = self.run(which)
                solver.update_settings(eps_abs=self._eps_set[which], eps_rel=self._eps_set[which])
                it += retry[2]
                converged = retry[0] in (1, 2) and retry[2] < self._max_iter
                if converged or (core.info.prim_res <= res0[0] and core.info.dual_res <= res0[1]):
                    sv, status, its, spol, xs, ys = retry
            elapsed += time.perf_counter() - t1
            # 1 = solved; 2 = solved inaccurate (max_iter hit but residuals acceptable).
            ok = sv in (1, 2) and math.isfinite(float(xs.sum()))  # NaN/inf propagate to the sum
            if sv == self._time_limit_status:
                status = SolveStatus.DEADLINE
                break
            if ok:
                x = xs
                stable = mem.stable
                if (self._kkt is not None and stable is not None and stable[0] == key and stable[1] is Px
                        and not (self._banded is not None and self._banded.representable(ys))):
                    self._kkt.build(step, lb, ub, ys)
                mem.stable = (key, Px)
                break
        if x is None:
            return Solution(status, False, None, None, None, it, elapsed)
        self.hits += 1
        z = x + step.z_ref
        mem.record(z, ys, step.t0, step.uniform)
        return Solution(SolveStatus.OSQP if status == SolveStatus.OSQP else status, True, z, None, None, it, elapsed)
